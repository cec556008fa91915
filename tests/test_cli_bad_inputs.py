"""Every bad input to the kit's command-line tools: one line naming the parameter, the value and what
is allowed, a non-zero exit without a traceback, before any dataset is built, demo rendered or notebook
executed — and nothing written. One table row per case: (CLI, argv, expected text in the error)."""
from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from spa_lite.utils.paths import REPO_ROOT

NB = REPO_ROOT / "notebooks"


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Tiny real dataset folders (64 px): rooms (another family than the probe's), objects with one
    training scene, a run folder that is not a dataset, and a notebook for the sweep."""
    from spa_lite.data import build_dataset

    root = tmp_path_factory.mktemp("cli_bad_inputs")
    rooms = build_dataset(family="rooms", scenes=2, views=2, size=64, seed=0, out=root / "rooms", progress=False)
    objects = build_dataset(family="objects", scenes=2, views=2, size=64, seed=0, out=root / "objects",
                            progress=False)
    run = root / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    (run / "metrics.csv").write_text("step,loss\n")
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("x: int = 1  # a number\nout_dir: str = 'out'  # where to write")
    cell.metadata["tags"] = ["parameters"]
    nb.cells = [cell, nbformat.v4.new_code_cell("if x < 0:\n    raise ValueError(f'x={x} must be >= 0')")]
    nb.metadata["kernelspec"] = {"name": "spa-lite", "display_name": "Python (spa-lite)", "language": "python"}
    nbformat.write(nb, root / "nb.ipynb")
    (root / "afile").write_text("x")  # an --out that is a file
    # a zoo with a card lacking its sha256 and a broken card; a dataset whose manifest is broken
    zoo = root / "zoo"
    (zoo / "nosha").mkdir(parents=True)
    (zoo / "nosha" / "card.json").write_text(json.dumps({"name": "nosha", "method": "mae", "step": 1}))
    (zoo / "broken").mkdir()
    (zoo / "broken" / "card.json").write_text('{"name": "broken",\n')
    (root / "badman").mkdir()
    (root / "badman" / "manifest.json").write_text('{"params":\n')
    # an encoder checkpoint with the right keys, but an empty state
    import dataclasses

    import torch

    from spa_lite.model.encoder import build_encoder

    torch.save({"encoder_config": dataclasses.asdict(build_encoder("tiny").config), "encoder_ema": {}},
               root / "empty.pt")
    (root / "bin.tex").write_bytes(bytes(range(256)) * 4)
    (root / "notables.tex").write_text("\\documentclass{article}\\begin{document}hi\\end{document}\n")
    return {"rooms": str(rooms), "objects": str(objects), "run": str(run), "nb": str(root / "nb.ipynb"),
            "file": str(root / "afile"), "zoo": str(zoo), "badman": str(root / "badman"),
            "empty": str(root / "empty.pt"), "bintex": str(root / "bin.tex"), "notables": str(root / "notables.tex"),
            "root": root}


def _main(cli: str):
    if cli == "data":
        from spa_lite.data.__main__ import main
    elif cli == "probe":
        from spa_lite.probe.__main__ import main
    elif cli == "embodied":
        from spa_lite.embodied.__main__ import main
    elif cli == "pretrain":
        from spa_lite.pretrain import main
    elif cli == "sweep":
        from spa_lite.sweep import main
    elif cli == "study":
        from spa_lite.study import main
    elif cli == "kitchen":
        from spa_lite.embodied.kitchen_eval import main
    elif cli == "diffusion":
        from spa_lite.embodied.diffusion import main
    elif cli == "dmc":
        from spa_lite.embodied.dmc_eval import main
    elif cli == "resolution":
        from spa_lite.embodied.resolution import main
    elif cli == "paper-extract":
        from spa_lite.paper.extract import main
    elif cli == "zoo":
        from spa_lite.zoo import main
    return main


def _run(cli: str, argv: list[str], capsys) -> tuple[int, list[str]]:
    """Exit status and the non-empty stderr lines of ``main(argv)`` (argparse-style SystemExit included)."""
    capsys.readouterr()
    try:
        rc = _main(cli)(argv)
    except SystemExit as e:
        rc = e.code
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    return rc, err


EMB = ["--budget", "smoke", "--tasks", "button-press-topdown", "--no-ceiling", "--workers", "1",
       "--demo-root", "{tmp}/demos", "--out", "{out}"]
KIT = ["--budget", "smoke", "--workers", "1", "--demo-root", "{tmp}/demos", "--out", "{out}"]
CASES = [
    # 1. a folder that is not a dataset (a run folder) is not written into
    ("data", ["build", "--family", "objects", "--scenes", "1", "--views", "2", "--out", "{run}"],
     "out='{run}' is a non-empty folder that is not a dataset (no manifest.json): it holds config.json, "
     "metrics.csv; allowed: a new or empty folder, or a dataset folder"),
    ("data", ["build", "--family", "objects", "--scenes", "3", "--views", "2", "--out", "{objects}"],
     "holds a dataset built with other parameters"),
    ("data", ["build", "--family", "objects", "--views", "9", "--out", "{out}"], "views=9 is out of range"),
    # 2. a malformed random encoder spec (probe and embodied)
    ("probe", ["--encoder", "random:tiny:abc", "--data", "{objects}", "--out", "{out}", "--quiet"],
     "encoder='random:tiny:abc' is not 'random:<preset>[:<seed>]'"),
    ("embodied", ["--encoder", "random:tiny:abc", *EMB], "encoder='random:tiny:abc' is not 'random:<preset>[:<seed>]'"),
    # 3. a dataset of another family than the protocols' objects (override: --any-family)
    ("probe", ["--encoder", "random:tiny", "--data", "{rooms}", "--out", "{out}", "--quiet"],
     "data='{rooms}' holds 'rooms' scenes; protocol='controlled' is defined on 'objects' scenes"),
    ("probe", ["--encoder", "random:tiny", "--data", "{rooms}", "--out", "{out}", "--quiet", "--protocol", "paper"],
     "allowed: a dataset built with --family objects, or any_family=True (--any-family)"),
    # ... and too few training scenes for early stopping: before any feature is computed
    ("probe", ["--encoder", "random:tiny", "--data", "{objects}", "--out", "{out}", "--quiet"],
     "data='{objects}' with protocol='controlled': training scenes=1 are too few"),
    # 4. a horizon too short for the expert: before any demo is rendered
    ("embodied", [*EMB, "--horizon", "1"],
     "horizon=1: the button-press-topdown expert succeeded (success='final') in only 0 of 8 episodes, so "
     "demos=2 cannot be collected; allowed: a longer horizon (at most 500, VC-1's)"),
    ("embodied", [*EMB, "--horizon", "501"], "horizon=501 is out of range; allowed: [1, 500]"),
    # embodied --size that the encoder does not take: before any demo is rendered
    ("embodied", [*EMB, "--size", "65"],
     "size=65 must be a multiple of the encoder's patch_size=8 (encoder='random:tiny'); allowed: a multiple of 8"),
    # 5. a kernel that is not installed: listed kernels, nothing executed
    ("sweep", ["{nb}", "--grid", "x=1", "--out", "{out}", "--kernel", "nokernel"],
     "kernel='nokernel' is not an installed Jupyter kernel; choose one of ["),
    ("study", ["--budget", "smoke", "--only", "05_paper_figures", "--out", "{out}", "--kernel", "nokernel"],
     "kernel='nokernel' is not an installed Jupyter kernel; choose one of ["),
    # 6. every grid point's values by the library's own checks, before the first dataset
    ("sweep", [str(NB / "01_pretrain.ipynb"), "--set", "steps=-1", "--out", "{out}"],
     "grid point 'default': steps=-1 is out of range; allowed: [1, inf)"),
    ("sweep", [str(NB / "01_pretrain.ipynb"), "--grid", "steps=2,0", "--out", "{out}"],
     "grid point 'steps=0': steps=0 is out of range"),
    ("sweep", [str(NB / "01_pretrain.ipynb"), "--set", 'options={"img_size": 128}', "--out", "{out}"],
     "img_size=128 does not match the dataset's image size 64 px"),
    ("sweep", [str(NB / "02_camera_pose_probe.ipynb"), "--set", "family=rooms", "--out", "{out}"],
     "family='rooms' holds 'rooms' scenes; protocol='controlled' is defined on 'objects' scenes"),
    ("sweep", [str(NB / "02_camera_pose_probe.ipynb"), "--set", "device=gpu", "--out", "{out}"],
     "device='gpu'"),
    ("sweep", [str(NB / "04_embodied_eval.ipynb"), "--set", "device=tpu", "--out", "{out}"], "device='tpu'"),
    ("sweep", [str(NB / "02_camera_pose_probe.ipynb"), "--set", "nope=1", "--out", "{out}"],
     "parameters ['nope'] are not declared by 02_camera_pose_probe.ipynb"),
    # pre-training: the encoder's input side against the data's
    ("pretrain", ["mae-tiny", "--encoder.img-size", "128", "--data", "{rooms}", "--out", "{out}", "--quiet"],
     "img_size=128 does not match the dataset's image size 64 px"),
    ("pretrain", ["mae-tiny", "--train.steps", "0", "--data", "{rooms}", "--out", "{out}", "--quiet"],
     "steps=0 is out of range; allowed: [1, inf)"),
    ("pretrain", ["random-tiny", "--train.steps", "-1", "--out", "{out}"], "steps=-1 is out of range"),
    ("pretrain", ["spa-tiny", "--depth-loss", "--data", "{rooms}", "--out", "{out}"],
     "Perhaps you meant: --model.loss.depth-loss"),  # an old flat flag: the tree's path suggested
    ("pretrain", ["--method", "mae", "--data", "{rooms}", "--out", "{out}"], "name the preset tree first"),
    # Franka Kitchen and Meta-World-DP: names and budgets checked before any env is made or demo rendered
    ("kitchen", [*KIT, "--tasks", "fly"], "task='fly' is not a Franka Kitchen task; allowed: ['slide-door'"),
    ("kitchen", [*KIT, "--views", "top_cap2"], "views='top_cap2' is not allowed; choose one of ['left_cap2'"),
    ("kitchen", [*KIT, "--score", "max"], "score='max' needs eval_every > 0"),
    ("kitchen", [*KIT, "--encoders", "random:tiny:abc"], "encoder='random:tiny:abc' is not"),
    ("kitchen", [*KIT, "--encoders", "random:tiny", "random:tiny"], "duplicate method names"),
    ("diffusion", ["--budget", "smoke", "--tasks", "fly", "--demo-root", "{tmp}/demos", "--out", "{out}"], "fly"),
    ("diffusion", ["--budget", "huge", "--demo-root", "{tmp}/demos", "--out", "{out}"], "budget='huge'"),
    # --- issue 29 ---------------------------------------------------------------------------------------
    # 1. an --out that is a file, or that cannot be created: one line naming --out, before any work
    *[(cli, [*argv, "--out", "{file}"], "out='{file}' is a file, not a folder")
      for cli, argv in (("pretrain", ["mae-tiny", "--data", "{rooms}", "--quiet"]),
                        ("probe", ["--encoder", "random:tiny", "--data", "{objects}", "--quiet"]),
                        ("embodied", ["--budget", "smoke", "--demo-root", "{tmp}/demos"]),
                        ("dmc", ["--budget", "smoke", "--demo-root", "{tmp}/demos"]),
                        ("sweep", ["{nb}", "--grid", "x=1"]),
                        ("study", ["--budget", "smoke", "--only", "05_paper_figures"]),
                        ("kitchen", ["--budget", "smoke", "--demo-root", "{tmp}/demos"]),
                        ("diffusion", ["--budget", "smoke", "--demo-root", "{tmp}/demos"]),
                        ("resolution", ["--budget", "smoke", "--demo-root", "{tmp}/demos"]),
                        ("paper-extract", []))],
    *[(cli, [*argv, "--out", "{file}/sub"], "out='{file}/sub' cannot be created: '{file}' is a file")
      for cli, argv in (("pretrain", ["mae-tiny", "--data", "{rooms}", "--quiet"]),
                        ("probe", ["--encoder", "random:tiny", "--data", "{objects}", "--quiet"]),
                        ("data", ["build", "--family", "objects", "--scenes", "1", "--views", "2"]))],
    # 2. paper-extract: a missing file, a .tex without the paper's tables, a binary file
    ("paper-extract", ["--tex", "{tmp}/none.tex", "--out", "{out}"], "tex='{tmp}/none.tex' is not a file"),
    ("paper-extract", ["--tex", "{notables}", "--out", "{out}"], "label='tab:main-comparison' not found"),
    ("paper-extract", ["--tex", "{bintex}", "--out", "{out}"], "tex='{bintex}' is not a text file"),
    # 3. a zoo card without its sha256 (probe, zoo verify)
    ("probe", ["--encoder", "zoo:nosha", "--data", "{objects}", "--protocol", "paper", "--out", "{out}", "--quiet"],
     "card '{zoo}/nosha/card.json' lacks ['sha256', 'size_bytes', 'cpu_hours']"),
    ("zoo", ["verify", "nosha"], "card '{zoo}/nosha/card.json' lacks ['sha256'"),
    # 4. a broken card.json or dataset manifest.json: the file named
    ("data", ["info", "{badman}"], "'{badman}/manifest.json' is not valid JSON"),
    ("probe", ["--encoder", "random:tiny", "--data", "{badman}", "--out", "{out}", "--quiet"],
     "'{badman}/manifest.json' is not valid JSON"),
    ("probe", ["--encoder", "zoo:broken", "--data", "{objects}", "--protocol", "paper", "--out", "{out}", "--quiet"],
     "'{zoo}/broken/card.json' is not valid JSON"),
    # 5. the right keys, an empty state
    ("probe", ["--encoder", "{empty}", "--data", "{objects}", "--protocol", "paper", "--out", "{out}", "--quiet"],
     "encoder path='{empty}' is not an spa-lite checkpoint: 'encoder_ema' is not a state dict of tensors (empty)"),
    # 6. flags that would be silently changed or ignored
    ("diffusion", ["--encoder", "random:tiny", "--encoders", "random:tiny:1", "--budget", "smoke",
                   "--demo-root", "{tmp}/demos", "--out", "{out}"],
     "encoder='random:tiny' and encoders=['random:tiny:1']: give one of --encoder"),
    ("embodied", [*EMB, "--history", "0"], "history=0 is out of range; allowed: [1, inf)"),
    ("embodied", ["--suite", "trifinger", "--camera", "top_cap2", "--budget", "smoke", "--demo-root", "{tmp}/demos",
                  "--out", "{out}"], "camera='top_cap2' is a Meta-World option; suite='trifinger' runs ['trifinger']"),
    ("embodied", ["--suite", "dmc", "--success", "any", "--budget", "smoke", "--demo-root", "{tmp}/demos",
                  "--out", "{out}"], "success='any' is a Meta-World option"),
    ("sweep", ["{nb}", "--grid", "x=1,2", "--grid", "x=3", "--out", "{out}"], "--grid x is given twice"),
    ("sweep", ["{nb}", "--grid", "x=1,2", "--set", "x=3", "--out", "{out}"],
     "parameters ['x'] are given both by --grid and by --set"),
    # 7. a bad --n-boot before any rollout
    ("embodied", [*EMB, "--n-boot", "0"], "n_boot=0 is out of range; allowed: [1, inf)"),
    ("resolution", ["--budget", "smoke", "--n-boot", "0", "--demo-root", "{tmp}/demos", "--out", "{out}"],
     "n_boot=0 is out of range"),
    # 8. a value of the wrong type, named before the kernel starts
    ("sweep", [str(NB / "02_camera_pose_probe.ipynb"), "--set", "poolings=5", "--out", "{out}"],
     "poolings=5 must be a list (02_camera_pose_probe.ipynb declares poolings: list, got a int)"),
    ("sweep", [str(NB / "02_camera_pose_probe.ipynb"), "--set", "encoders=7", "--out", "{out}"],
     "encoders=7 must be a list"),
    # 9. a non-finite number
    ("pretrain", ["mae-tiny", "--train.lr", "inf", "--data", "{rooms}", "--out", "{out}", "--quiet"],
     "lr=inf must be a finite number"),
    # 10. a zoo name that leaves the zoo
    ("embodied", ["--encoder", "zoo:../encoders/spa-tiny-1k", *EMB[2:]],
     "encoder='zoo:../encoders/spa-tiny-1k' is not a release name"),
]


def _fill(text: str, data: dict, tmp: Path) -> str:
    for key, value in {"out": tmp / "out", "tmp": tmp, **{k: v for k, v in data.items() if k != "root"}}.items():
        text = text.replace("{" + key + "}", str(value))
    return text


@pytest.mark.parametrize("cli,argv,expected", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_bad_input_gives_one_line_and_writes_nothing(cli, argv, expected, data, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data_root"))  # a probe's feature cache would go here
    monkeypatch.setenv("SPA_LITE_ZOO", data["zoo"])  # zoo:<name> resolves in the fixture's zoo
    before = {p: sorted(q.name for q in Path(data[p]).rglob("*")) for p in ("rooms", "objects", "run", "zoo", "root")}
    rc, err = _run(cli, [_fill(a, data, tmp_path) for a in argv], capsys)
    assert rc == 2, (rc, err)
    assert len(err) == 1, err  # one line, no traceback, no usage
    assert "Traceback" not in err[0] and _fill(expected, data, tmp_path) in err[0], err
    assert not (tmp_path / "out").exists()  # no output folder
    assert not (tmp_path / "data_root").exists()  # no dataset built, no feature cache
    assert before == {p: sorted(q.name for q in Path(data[p]).rglob("*")) for p in before}  # inputs untouched
    assert Path(data["file"]).read_text() == "x"


def test_accepted_inputs_the_checks_must_not_refuse(data, tmp_path, capsys):
    # a dataset folder of the same parameters is reused (resume), not refused
    rc, err = _run("data", ["build", "--family", "objects", "--scenes", "2", "--views", "2", "--out", data["objects"]],
                   capsys)
    assert rc == 0, err
    # `random` does not train: no data, no steps needed
    out = tmp_path / "rand"
    rc, err = _run("pretrain", ["random-tiny", "--out", str(out)], capsys)
    assert rc == 0, err
    assert (out / "checkpoint.pt").is_file() and json.loads((out / "config.json").read_text())["method"] == "random"
    # the protocol's own checks accept the notebook's defaults (family objects) and a matching img_size
    from spa_lite import sweep_grid

    sweep_grid.validate_point(NB / "02_camera_pose_probe.ipynb", {})
    sweep_grid.validate_point(NB / "01_pretrain.ipynb", {"options": {"img_size": 64}})
    sweep_grid.validate_point(NB / "01_pretrain.ipynb", {"method": "random", "steps": 0})


def test_probe_records_the_family_and_probes_another_with_the_override(data, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data_root"))
    out = tmp_path / "p"
    rc, err = _run("probe", ["--encoder", "random:tiny", "--data", data["rooms"], "--out", str(out), "--quiet",
                             "--protocol", "paper", "--any-family", "--seeds", "1", "--epochs", "1", "--n-boot", "100"],
                   capsys)
    assert rc == 0, err
    params = json.loads((out / "result.json").read_text())["params"]
    assert params["data_family"] == "rooms" and params["data_params"]["name"] == "rooms"
    assert params["data_params"]["size"] == 64 and params["data_params"]["scenes"] == 2


def test_a_failing_study_stage_is_one_line_with_the_executed_notebook(data, tmp_path, capsys, monkeypatch):
    from spa_lite import study

    monkeypatch.setattr(study, "NOTEBOOKS", Path(data["nb"]).parent)
    monkeypatch.setattr(study, "STAGES", [study.Stage("s1", "nb.ipynb", {"smoke": {"x": -1}})])
    out = tmp_path / "study"
    rc, err = _run("study", ["--budget", "smoke", "--out", str(out)], capsys)
    assert rc == 1
    nb = out / "s1" / "notebook.ipynb"
    # the study's progress lines, then the failure in one line (no traceback)
    assert not any("Traceback" in line for line in err) and err[0] == "[study smoke 1/1] s1", err
    assert err[-1].startswith("python -m spa_lite.study: stage 's1' failed: In ["), err
    assert err[-1].endswith(f"]: ValueError: x=-1 must be >= 0 (executed notebook: {nb})"), err
    assert nb.is_file()  # the executed notebook keeps the whole traceback
    rec = json.loads((out / "study.json").read_text())["stages"][0]
    assert rec["status"] == "failed" and "x=-1 must be >= 0" in rec["error"]


def test_a_bad_study_stage_value_is_refused_before_the_first_stage(data, tmp_path, capsys, monkeypatch):
    from spa_lite import study

    monkeypatch.setattr(study, "STAGES", [
        study.Stage("00_data_tour", "00_data_tour.ipynb", {"smoke": {}}),
        study.Stage("01_pretrain_spa", "01_pretrain.ipynb", {"smoke": {"steps": -1}})])
    monkeypatch.setattr(study, "execute_point", lambda *a, **k: pytest.fail("a stage ran"))
    rc, err = _run("study", ["--budget", "smoke", "--out", str(tmp_path / "out")], capsys)
    assert rc == 2 and len(err) == 1, err
    assert "stage '01_pretrain_spa': steps=-1 is out of range; allowed: [1, inf)" in err[0]
    assert not (tmp_path / "out").exists()


def test_probe_notebook_any_family_overrides_the_family_check():
    """Notebook 02's any_family parameter, checked as the sweep checks a point: rooms is refused unless it is
    set, and it must be a bool."""
    from spa_lite.sweep_grid import validate_point

    nb = NB / "02_camera_pose_probe.ipynb"
    with pytest.raises(ValueError, match="family='rooms' holds 'rooms' scenes.*any_family=True"):
        validate_point(nb, {"family": "rooms"})
    validate_point(nb, {"family": "rooms", "any_family": True})  # no error: probed anyway
    with pytest.raises(ValueError, match="any_family='yes' must be a bool"):
        validate_point(nb, {"family": "rooms", "any_family": "yes"})


def test_the_diffusion_cli_refuses_an_empty_encoders_list(capsys):
    rc, err = _run("diffusion", ["--encoders"], capsys)
    assert rc == 2 and len(err) == 1 and "encoders=[]" in err[0]
