"""papermill sweeps: grid expansion, parameter checks, local / pool / submitit execution,
failures recorded, resume after a kill, status."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import pytest

from spa_lite import sweep_grid
from spa_lite.sweep import (SlurmOptions, cores, grid_points, main, notebook_parameters, parse_assignments,
                            pid_alive, point_name, point_state, run_sweep, submitit_executor, sweep_status)
from spa_lite.utils.paths import REPO_ROOT

# x < 0 raises; x == 3 waits for the file `hold` (when given); every execution appends a line to runs.txt
_BODY = """\
import json, os, pathlib, time
out = pathlib.Path(out_dir)
out.mkdir(parents=True, exist_ok=True)
with open(out / "runs.txt", "a") as f:
    f.write(f"{os.getpid()}\\n")
(out / "pid").write_text(str(os.getpid()))
if x < 0:
    raise ValueError(f"x={x} must be >= 0")
t0 = time.time()
while x == 3 and hold and not pathlib.Path(hold).exists() and time.time() - t0 < 300:
    time.sleep(0.2)
(out / "y.json").write_text(json.dumps({"y": 2 * x, "omp": os.environ.get("OMP_NUM_THREADS")}))
"""


def _notebook(path):
    nb = nbformat.v4.new_notebook()
    p = nbformat.v4.new_code_cell("x: int = 1  # a number (papermill's parser drops this line); see below\n"
                                  "hold: str = ''  # x == 3 waits for this file\n"
                                  "out_dir: str = 'out'  # where to write")
    p.metadata["tags"] = ["parameters"]
    nb.cells = [p, nbformat.v4.new_code_cell(_BODY)]
    nb.metadata["kernelspec"] = {"name": "spa-lite", "display_name": "Python (spa-lite)", "language": "python"}
    nbformat.write(nb, path)
    return path


def _y(folder):
    return json.loads((Path(folder) / "y.json").read_text())


def _runs(folder):
    return len((Path(folder) / "runs.txt").read_text().split())


def _wait(cond, seconds, what):
    t0 = time.time()
    while not cond():
        if time.time() - t0 > seconds:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def test_parse_assignments_types_and_lists():
    g = parse_assignments(["mask_ratio=0.0,0.5", "mix=rooms:0.5,tabletop:0.5", "flag=true",
                           "enc=[\"a\",\"b\"],[\"c\"]"], multi=True)
    assert g["mask_ratio"] == [0.0, 0.5]
    assert g["mix"] == ["rooms:0.5", "tabletop:0.5"]
    assert g["flag"] == [True]
    assert g["enc"] == [["a", "b"], ["c"]]
    assert parse_assignments(["steps=200", "name=spa"], multi=False) == {"steps": 200, "name": "spa"}
    with pytest.raises(ValueError, match="name=value"):
        parse_assignments(["steps"], multi=False)
    with pytest.raises(ValueError, match="not a Python identifier"):
        parse_assignments(["2x=1"], multi=False)


def test_grid_points_is_the_product_with_stable_names():
    pts = grid_points({"b": [1, 2], "a": ["x", "y", "z"]})
    assert len(pts) == 6 and pts[0] == {"a": "x", "b": 1}
    assert point_name({"b": 1, "a": "x/y"}) == "a=x-y__b=1"


def test_parameters_cell_is_read_whole(tmp_path):
    # papermill's line parser drops a parameter whose comment holds ';' or ')': 01_pretrain's layer_decay
    params = notebook_parameters(_notebook(tmp_path / "nb.ipynb"))
    assert list(params) == ["x", "hold", "out_dir"]
    assert params["x"]["default"] == "1" and params["x"]["inferred_type_name"] == "int"
    assert params["x"]["help"].startswith("a number")
    pre = notebook_parameters(REPO_ROOT / "notebooks" / "01_pretrain.ipynb")
    assert {"layer_decay", "init_from", "heldout_samples"} <= set(pre)


def test_sweep_runs_each_point_and_resumes(tmp_path):
    nb = _notebook(tmp_path / "nb.ipynb")
    out = tmp_path / "sweep"
    (out / "x=3").mkdir(parents=True)
    (out / "x=3" / "go").write_text("")  # x=3 waits for its `hold` file: there already
    recs = run_sweep(nb, {"x": [1, 3]}, out, base={"hold": "{out_dir}/go"}, progress=False)
    assert [r["status"] for r in recs] == ["done", "done"]
    for x in (1, 3):
        folder = out / f"x={x}"
        assert _y(folder)["y"] == 2 * x
        assert json.loads((folder / "params.json").read_text())["params"]["hold"] == str(folder / "go")
        assert (folder / "notebook.ipynb").is_file() and (folder / "DONE").is_file()
        assert not (folder / "RUNNING").exists() and not (folder / "FAILED").exists()
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["totals"] == {"points": 2, "done": 2, "skipped": 0, "failed": 0, "running": 0, "pending": 0}
    # a rerun skips finished points; a point whose DONE marker is missing runs again
    (out / "x=3" / "DONE").unlink()
    recs = run_sweep(nb, {"x": [1, 3]}, out, base={"hold": "{out_dir}/go"}, progress=False)
    assert [r["status"] for r in recs] == ["skipped", "done"]
    assert (_runs(out / "x=1"), _runs(out / "x=3")) == (1, 2)


def test_pool_sweep_records_a_failing_point_and_reruns_only_it(tmp_path, capsys):
    nb = _notebook(tmp_path / "nb.ipynb")
    out = tmp_path / "sweep"
    rc = main([str(nb), "--grid", "x=1,-1", "--jobs", "2", "--out", str(out)])
    assert rc == 1  # a point failed
    printed = capsys.readouterr().out
    assert "1 done" in printed and "1 failed" in printed
    ok, bad = out / "x=1", out / "x=-1"
    # the other point completed, in a worker whose kernel got cores // jobs threads
    assert _y(ok) == {"y": 2, "omp": str(max(1, cores() // 2))}
    assert (ok / "DONE").is_file()
    failed = json.loads((bad / "FAILED").read_text())
    assert "\n" not in failed["error"] and "ValueError: x=-1 must be >= 0" in failed["error"]
    assert not (bad / "DONE").exists() and not (bad / "RUNNING").exists()
    kept = nbformat.read(bad / "notebook.ipynb", as_version=4)  # the executed notebook, error included
    assert any(o.get("ename") == "ValueError" for c in kept.cells if c.cell_type == "code" for o in c.outputs)
    summary = json.loads((out / "sweep.json").read_text())
    assert (summary["totals"]["done"], summary["totals"]["failed"]) == (1, 1)
    assert {r["name"]: r["status"] for r in summary["points"]} == {"x=1": "done", "x=-1": "failed"}
    assert point_state(bad)["state"] == "failed"
    # a rerun retries the failed point only
    recs = run_sweep(nb, {"x": [1, -1]}, out, progress=False)
    assert {r["name"]: r["status"] for r in recs} == {"x=1": "skipped", "x=-1": "failed"}
    assert (_runs(ok), _runs(bad)) == (1, 2)


def test_submitit_local_executor_same_layout_and_resume(tmp_path):
    nb = _notebook(tmp_path / "nb.ipynb")
    out = tmp_path / "sweep"
    recs = run_sweep(nb, {"x": [1, 3]}, out, executor="submitit", slurm=SlurmOptions(cluster="local", time_min=10),
                     progress=False)
    assert [r["status"] for r in recs] == ["done", "done"]
    assert all(r["job_id"] for r in recs)
    for x in (1, 3):
        folder = out / f"x={x}"
        assert _y(folder)["y"] == 2 * x
        assert _y(folder)["omp"] == str(max(1, cores() // 2))  # both points ran at once on this machine
        assert {"notebook.ipynb", "params.json", "DONE"} <= {p.name for p in folder.iterdir()}
        assert not (folder / "RUNNING").exists()
    assert (out / ".submitit").is_dir()  # submitit's job files stay out of the point folders
    jobs_before = sorted(p.name for p in (out / ".submitit").iterdir())
    recs = run_sweep(nb, {"x": [1, 3]}, out, executor="submitit", slurm=SlurmOptions(cluster="local"),
                     progress=False)
    assert [r["status"] for r in recs] == ["skipped", "skipped"]
    assert sorted(p.name for p in (out / ".submitit").iterdir()) == jobs_before  # nothing submitted


def test_slurm_options_reach_the_sbatch_script(tmp_path, monkeypatch):
    from submitit.slurm.slurm import SlurmExecutor

    monkeypatch.setattr(SlurmExecutor, "affinity", classmethod(lambda cls: 1))  # no srun on this machine
    slurm = SlurmOptions(partition="gpu", time_min=600, cpus=8, gpus=1, mem_gb=32.0)
    ex = submitit_executor(slurm, tmp_path, jobs=3, name="sweep-mr")
    text = ex._executor._make_submission_file_text(command="python -m x", uid="0")
    for line in ("--partition=gpu", "--time=600", "--cpus-per-task=8", "--gpus-per-node=1", "--mem=32GB",
                 "--job-name=sweep-mr"):
        assert f"#SBATCH {line}\n" in text
    assert ex._executor.parameters["array_parallelism"] == 3


def _gone(pid: int) -> bool:
    return not pid_alive(pid)


def test_killed_sweep_resumes_without_redoing_the_finished_point(tmp_path, capsys):
    nb = _notebook(tmp_path / "nb.ipynb")
    out, hold = tmp_path / "sweep", tmp_path / "hold"
    cmd = [sys.executable, "-m", "spa_lite.sweep", str(nb), "--grid", "x=1,3", "--set", f"hold={hold}",
           "--out", str(out)]
    with open(tmp_path / "log.txt", "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            _wait(lambda: (out / "x=1" / "DONE").is_file() and (out / "x=3" / "pid").is_file(), 240,
                  "x=1 to finish and x=3 to start")
            assert main(["status", str(out)]) == 1
            lines = capsys.readouterr().out.splitlines()
            assert lines[0].split()[:2] == ["done", "x=1"] and lines[1].split()[:2] == ["running", "x=3"]
            assert lines[-1] == "2 points: 1 done, 1 running, 0 failed, 0 pending"
        finally:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    kernel = int((out / "x=3" / "pid").read_text())
    _wait(lambda: _gone(kernel), 60, "the orphaned kernel to notice its parent is gone")
    st = {p["name"]: p for p in sweep_status(out)}
    assert st["x=1"]["state"] == "done"
    assert st["x=3"]["state"] == "pending" and "interrupted" in st["x=3"]["detail"]
    hold.write_text("go")
    recs = run_sweep(nb, {"x": [1, 3]}, out, base={"hold": str(hold)}, progress=False)
    assert [r["status"] for r in recs] == ["skipped", "done"]
    assert (_runs(out / "x=1"), _runs(out / "x=3")) == (1, 2)  # x=1 ran once only
    assert _y(out / "x=3")["y"] == 6
    assert main(["status", str(out)]) == 0


def test_malformed_grid_fails_before_anything_runs(tmp_path, monkeypatch, capsys):
    nb = _notebook(tmp_path / "nb.ipynb")
    out = tmp_path / "s"

    def check(p):
        if p["x"] > 2:
            raise ValueError(f"x={p['x']} is out of range; allowed: x <= 2")

    monkeypatch.setitem(sweep_grid.VALIDATORS, "nb", check)
    with pytest.raises(ValueError, match=r"grid point 'x=3': x=3 is out of range"):
        run_sweep(nb, {"x": [1, 3]}, out, progress=False)
    assert not out.exists()  # not even the valid first point ran
    # points that write one shared folder may run in turn, never at once
    monkeypatch.setitem(sweep_grid.VALIDATORS, "nb", lambda p: [str(tmp_path / "shared_run")])
    for kw in (dict(jobs=2), dict(executor="submitit", slurm=SlurmOptions(cluster="local"))):
        with pytest.raises(ValueError, match=r"points \['x=1', 'x=2'\] would write .*shared_run at the same time"):
            run_sweep(nb, {"x": [1, 2]}, out, progress=False, **kw)
    monkeypatch.setitem(sweep_grid.VALIDATORS, "nb", check)
    with pytest.raises(ValueError, match=r"parameters \['z'\] are not declared"):
        run_sweep(nb, {"z": [1]}, out, progress=False)
    with pytest.raises(ValueError, match="non-empty list"):
        run_sweep(nb, {"x": []}, out, progress=False)
    with pytest.raises(ValueError, match="same folder name"):
        run_sweep(nb, {"hold": ["a/b", "a-b"]}, out, progress=False)
    with pytest.raises(ValueError, match="does not exist"):
        run_sweep(tmp_path / "nope.ipynb", {"x": [1]}, out, progress=False)
    with pytest.raises(ValueError, match="jobs=0"):
        run_sweep(nb, {"x": [1]}, out, jobs=0, progress=False)
    with pytest.raises(ValueError, match="cluster='pbs'"):
        SlurmOptions(cluster="pbs")
    for argv, msg in [(["--grid", "x="], "--grid x has no values"), (["--grid", "x=1", "--slurm-cpus", "2"],
                                                                      "need --executor submitit")]:
        assert main([str(nb), *argv, "--out", str(out)]) == 2 and msg in capsys.readouterr().err
    assert not out.exists()


def test_validators_accept_the_notebooks_defaults_and_name_a_bad_value(tmp_path):
    # every registered validator still reads its notebook (names drift otherwise) and accepts its defaults
    for stem in sweep_grid.VALIDATORS:
        nb = REPO_ROOT / "notebooks" / f"{stem}.ipynb"
        assert nb.is_file(), stem
        sweep_grid.validate_point(nb, {})
    bad = {"01_pretrain": [({"mask_ratio": 1.5}, "mask_ratio=1.5"), ({"options": {"nope": 1}}, "'nope'"),
                           ({"size": 60}, "size=60"), ({"heldout_seed": 0}, "heldout_seed=0")],
           "00_data_tour": [({"families": ["moon"]}, "families")],
           "02_camera_pose_probe": [({"protocol": "other"}, "protocol"), ({"poolings": ["max"]}, "poolings")],
           "04_embodied_eval": [({"score": "max"}, "eval_every")],
           "06_ablations": [({"ablation": "depth"}, "depth")],
           "07_other_benchmarks": [({"views": ["top_cap2"]}, "views"), ({"budget": "huge"}, "budget"),
                                   ({"dp_tasks": ["fly"]}, "fly"), ({"ceiling": "yes"}, "ceiling")]}
    for stem, cases in bad.items():
        for params, msg in cases:
            with pytest.raises(ValueError, match=msg):
                sweep_grid.validate_point(REPO_ROOT / "notebooks" / f"{stem}.ipynb", params)
    # 06_ablations' points share pre-training runs (the baselines, mr0.50-CDS): refused in parallel
    abl = REPO_ROOT / "notebooks" / "06_ablations.ipynb"
    loss, mr = (set(sweep_grid.validate_point(abl, {"ablation": a})) for a in ("loss", "mask_ratio"))
    assert len(loss & mr) == 3 and loss != mr  # MAE, random, SPA at mask ratio 0.5 with all losses
    with pytest.raises(ValueError, match="would write"):
        run_sweep(abl, {"ablation": ["loss", "mask_ratio"]}, tmp_path / "abl", jobs=2, progress=False)
    assert not (tmp_path / "abl").exists()
    # through the sweep: the first, valid point does not start either
    out = tmp_path / "s"
    with pytest.raises(ValueError, match=r"grid point 'mask_ratio=1.5': mask_ratio=1.5"):
        run_sweep(REPO_ROOT / "notebooks" / "01_pretrain.ipynb", {"mask_ratio": [0.5, 1.5]}, out, progress=False)
    assert not out.exists()
