"""The study's report: verdicts computed from the stages' own result files, and flipping with them.

Synthetic stage folders are written in the stages' formats (the held-out report through
spa_lite.train.heldout.summarize itself) with a known answer: SPA better than MAE / worse /
no difference; every verdict must follow. The last test writes the stage folders with the real
writers (pre-training, held-out report, probe, embodied comparison) at the smallest sizes."""
import json
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from spa_lite.study import main as study_main  # noqa: E402
from spa_lite.study_report import FINDINGS, build_markdown, status_of, verdicts, write_report  # noqa: E402
from spa_lite.stats import Interval  # noqa: E402

SPA, MAE = "01_pretrain_spa", "01_pretrain_mae"
EXPECTED = {"better": "replicated", "worse": "not replicated", "none": "inconclusive at this budget"}


def _heldout(out: Path, effect: float, rng) -> None:
    from spa_lite.train.heldout import summarize
    from spa_lite.utils.io import atomic_write_json

    rows = []
    for scene in range(10):
        for view in range(3):
            base_psnr, base_rel = 15 + rng.normal(0, 1), 0.3 + rng.normal(0, 0.02)
            noise = 0.05 if effect else 1.0  # no effect: the differences scatter around 0
            for variant, k in (("trained", 1.0), ("mean_features", 0.0), ("per_view_mean", 0.0)):
                sign = (-1) ** (scene + view) if not effect else 1
                rows.append({"run": "r0", "scene_id": f"s{scene}", "sample": scene, "view": view, "variant": variant,
                             "psnr": base_psnr + k * (effect * 2.0 + sign * noise * (variant == "trained")),
                             "depth_abs_rel": base_rel - k * (effect * 0.1 + sign * noise * 0.05 * (variant == "trained"))})
    atomic_write_json(out / SPA / "heldout" / "heldout_report.json", summarize(pd.DataFrame(rows), n_boot=500))


def _probe(out: Path, effect: float, rng) -> None:
    """SPA's error = MAE's − effect (so effect > 0: SPA better), per held-out pair."""
    from spa_lite.utils.io import atomic_write_csv, atomic_write_json

    pairs = [(f"s{s}", a, b) for s in range(12) for a in range(3) for b in range(3) if a != b]
    mae_t = rng.uniform(0.3, 0.6, len(pairs))
    mae_r = rng.uniform(10, 30, len(pairs))
    jitter = np.array([(-1) ** i for i in range(len(pairs))]) * (0.0 if effect else 0.05)
    for name, t, r in ((MAE, mae_t, mae_r), (SPA, mae_t - effect * 0.1 + jitter, mae_r - effect * 5 + 100 * jitter)):
        d = out / "02_camera_pose_probe" / f"abs_{name}_run"
        df = pd.DataFrame({"encoder": f"/x/{name}/run", "seed": 0, "scene_id": [p[0] for p in pairs],
                           "view_a": [p[1] for p in pairs], "view_b": [p[2] for p in pairs],
                           "translation_error": t, "rotation_error_deg": r, "pooling": "cls"})
        atomic_write_csv(d / "pairs.csv", df)
        atomic_write_json(d / "result.json", {"encoder": f"/x/{name}/run", "params": {"pooling": "cls", "control": None}})


def _embodied(out: Path, effect: float, rng) -> None:
    from spa_lite.utils.io import atomic_write_csv

    rows = []
    for task in ("reach", "drawer-open"):
        for seed in (100, 200):
            for e in range(20):
                base = rng.random() < 0.5
                spa = (rng.random() < 0.9) if effect > 0 else (rng.random() < 0.1) if effect < 0 else base
                rows += [{"task": task, "method": m, "seed": seed, "episode": e, "episode_seed": seed + e,
                          "success": int(s), "success_any": int(s), "first_success_step": -1}
                         for m, s in ((SPA, spa if effect else (base if e % 2 else not base)), (MAE, base))]
    atomic_write_csv(out / "04_embodied_eval" / "episodes.csv", pd.DataFrame(rows))
    x = np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    y = {1: 80 - 100 * x, -1: 20 + 100 * x, 0: np.array([50, 30, 70, 70, 30, 50.0])}[int(np.sign(effect))]
    atomic_write_csv(out / "04_embodied_eval" / "fig6_points.csv",
                     pd.DataFrame({"method": [f"m{i}" for i in range(6)], "x": x, "y": y, "metric": "translation_error"}))


def synthetic_study(out: Path, case: str) -> Path:
    effect = {"better": 1.0, "worse": -1.0, "none": 0.0}[case]
    rng = np.random.default_rng(0)
    _heldout(out, effect, rng)
    _probe(out, effect, rng)
    _embodied(out, effect, rng)
    return out


@pytest.mark.parametrize("case", ["better", "worse", "none"])
def test_every_verdict_follows_the_synthetic_numbers(tmp_path, case):
    out = synthetic_study(tmp_path / case, case)
    vs = {v["key"]: v for v in verdicts(out, n_boot=500) if "shipped" not in v["finding"]}
    for f in FINDINGS:
        assert vs[f.key]["status"] == EXPECTED[case], (f.key, vs[f.key])
        if case != "none":  # the effect has the sign of the case times the claimed direction
            assert np.sign(vs[f.key]["estimate"]) == (f.sign if case == "better" else -f.sign), f.key
    # the probe effect is the paired difference SPA − MAE computed by hand here (no jitter: exact)
    if case != "none":
        assert vs["probe_translation"]["estimate"] == pytest.approx(-0.1 * {"better": 1, "worse": -1}[case])
        assert vs["probe_rotation"]["estimate"] == pytest.approx(-5.0 * {"better": 1, "worse": -1}[case])
    for v in vs.values():
        if v["status"] != "not run":
            assert v["lo"] - 1e-9 <= v["estimate"] <= v["hi"] + 1e-9 and v["sources"] and all(Path(s).is_file() for s in v["sources"])


def test_status_rule_is_the_claimed_side_of_the_interval():
    iv = lambda e, lo, hi: Interval(e, lo, hi, 0.95, 10, 100)  # noqa: E731
    assert status_of(iv(-1, -2, -0.5), -1) == "replicated"
    assert status_of(iv(-1, -2, -0.5), +1) == "not replicated"
    assert status_of(iv(1, 0.5, 2), -1) == "not replicated"
    assert status_of(iv(0.1, -0.5, 0.7), +1) == "inconclusive at this budget"
    assert status_of(iv(0.0, 0.0, 0.7), +1) == "inconclusive at this budget"  # 0 on the edge is not excluded
    assert status_of(Interval(-1, -2, -0.5, 0.95, 4, 100), -1) == "inconclusive at this budget"  # too few units


def test_missing_stages_read_not_run_and_the_report_still_writes(tmp_path):
    vs = verdicts(tmp_path)
    assert {v["status"] for v in vs} == {"not run"} and all(v["reason"] for v in vs)
    assert study_main(["report", "--out", str(tmp_path)]) == 0
    md = (tmp_path / "report.md").read_text()
    assert md.count("**not run**") == len(vs) and (tmp_path / "report.html").is_file()
    assert study_main(["report", "--out", str(tmp_path / "nope")]) == 2  # refused with one line


def test_report_lines_links_and_html(tmp_path):
    out = synthetic_study(tmp_path / "s", "better")
    paths = write_report(out, n_boot=500)
    md = paths["md"].read_text()
    lines = [ln for ln in md.splitlines() if ln.startswith("- **") and "shipped" not in ln]
    assert sum("**replicated**" in ln for ln in lines) == len(FINDINGS)
    # beside the study's SPA run, the leak-free arm's card lines: colour from the images, depth not resolved
    free = {x["key"]: x for x in verdicts(out, n_boot=500) if "zoo:spa-tiny-maeinit-leakfree-2k" in x["finding"]}
    assert set(free) == {"controls_mean_features_psnr", "controls_mean_features_depth", "controls_baseline_psnr",
                         "controls_baseline_depth"}
    assert free["controls_mean_features_psnr"]["status"] == "replicated"  # +1.76 [1.40, 2.18] dB
    assert free["controls_mean_features_depth"]["status"] == "inconclusive at this budget"  # +0.054 [-0.024, 0.142]
    assert sum("**not run**" in ln for ln in lines) == 3  # the ablation findings: not stages of the study
    for target in re.findall(r"\]\(([^)]+)\)", md):  # every link resolves, relative to the report
        assert (out / target).exists(), target
    assert "heldout_report.json" in md and "## Environment" in md and "Held-out report" in md
    page = paths["html"].read_text()
    assert page.startswith("<!DOCTYPE html>") and "<table>" in page and "<strong>replicated</strong>" in page
    assert 'href="01_pretrain_spa/heldout/heldout_report.json"' in page
    # deterministic: regenerating gives the same report (but for the environment's time stamp: no study.json here)
    head = lambda text: text.split("## Environment")[0]  # noqa: E731
    assert head(build_markdown(out, n_boot=500)) == head(md)


def test_report_from_stage_folders_written_by_the_real_writers(tmp_path):
    """The study's stage layout, written by the kit's own code at the smallest sizes (no papermill)."""
    from spa_lite.embodied.compare import run_comparison
    from spa_lite.pretrain import run
    from spa_lite.probe import ProbeConfig, run_probes
    from spa_lite.train.heldout import heldout_report
    from spa_lite.train.synthetic import SyntheticRooms

    out = tmp_path / "study"
    data = SyntheticRooms(scenes=2, views=2, size=32, seed=0)
    runs = {m: run(m, "tiny", data=data, out=out / f"01_pretrain_{m}" / "run", steps=1, batch_size=1, img_size=32,
                   progress=False) for m in ("spa", "mae")}
    heldout_report([runs["spa"]], SyntheticRooms(scenes=2, views=2, size=32, seed=5), out=out / SPA / "heldout",
                   max_samples=2, geometry=False, n_boot=200, progress=False)
    pair = (SyntheticRooms(scenes=4, views=3, size=32, seed=0), SyntheticRooms(scenes=3, views=3, size=32, seed=1))
    run_probes([str(runs["spa"]), str(runs["mae"])], pair, out / "02_camera_pose_probe", controls=["constant"],
               seeds=1, cfg=ProbeConfig(epochs=1, batch_size=8), n_boot=200, progress=False)
    run_comparison([str(runs["spa"]), str(runs["mae"])], out / "04_embodied_eval", budget="smoke", ceiling=False,
                   demo_root=tmp_path / "demos", progress=False, n_boot=200, tasks="reach", demos=1, episodes=1,
                   seeds=[100, 200], epochs=1, horizon=60, workers=1, size=32)
    paths = write_report(out, n_boot=200)
    vs = {v["key"]: v for v in verdicts(out, n_boot=200) if "shipped" not in v["finding"]}
    for key in ("probe_translation", "probe_rotation", "embodied", "controls_mean_features_psnr",
                "controls_baseline_depth"):  # 2-3 held-out scenes / 2 episodes: too few units for any claim
        assert vs[key]["status"] == "inconclusive at this budget" and vs[key]["n_units"] < 5, vs[key]
    assert vs["fig6"]["status"] == "not run"  # two encoders: no correlation
    md = paths["md"].read_text()
    assert "Camera-pose probe" in md and "Success rate (%)" in md and "Held-out report" in md
    assert "could not read" not in md
    assert json.loads(json.dumps(vs["embodied"]["sources"]))[0].endswith("04_embodied_eval/episodes.csv")


def test_the_shipped_pair_gets_its_own_verdict_lines_only_where_the_study_measured_it(tmp_path):
    """The probe folders of zoo:spa-tiny-maeinit-2k / zoo:mae-tiny-5k (SPA better by construction) add their own
    probe verdicts beside the study's own pair (here: SPA worse); without them no such line appears."""
    from spa_lite.utils.io import atomic_write_csv, atomic_write_json

    rng = np.random.default_rng(0)
    out = tmp_path / "s"
    _probe(out, -1.0, rng)  # the study's own runs: SPA worse
    assert not any("shipped" in v["finding"] and "leakfree" not in v["finding"] for v in verdicts(out, n_boot=300))
    pairs = [(f"s{s}", a, b) for s in range(12) for a in range(3) for b in range(3) if a != b]
    t = rng.uniform(0.3, 0.6, len(pairs))
    for name, err in (("zoo:mae-tiny-5k", t), ("zoo:spa-tiny-maeinit-2k", t - 0.1)):
        d = out / "02_camera_pose_probe" / name.replace(":", "_")
        atomic_write_csv(d / "pairs.csv", pd.DataFrame({
            "encoder": name, "seed": 0, "scene_id": [p[0] for p in pairs], "view_a": [p[1] for p in pairs],
            "view_b": [p[2] for p in pairs], "translation_error": err, "rotation_error_deg": 20 + 100 * err,
            "pooling": "cls"}))
        atomic_write_json(d / "result.json", {"encoder": name, "params": {"pooling": "cls", "control": None}})
    rows = verdicts(out, n_boot=300)
    v = {(x["key"], "shipped" in x["finding"]): x for x in rows if "leakfree" not in x["finding"]}
    assert v[("probe_translation", False)]["status"] == "not replicated"
    assert v[("probe_translation", True)]["status"] == "replicated"
    assert "zoo:spa-tiny-maeinit-2k − zoo:mae-tiny-5k" in v[("probe_translation", True)]["effect"]
    # the shipped SPA encoder's held-out controls come from its release card (data/encoders/.../card.json)
    from spa_lite.zoo import zoo_dir

    card = json.loads((zoo_dir() / "spa-tiny-maeinit-2k" / "card.json").read_text())["heldout"]["summary"]
    want = card["differences"]["trained − per_view_mean"]["psnr"]
    got = v[("controls_baseline_psnr", True)]
    assert got["estimate"] == pytest.approx(want["estimate"]) and got["lo"] == pytest.approx(want["lo"])
    assert want["lo"] > 0 and got["status"] == "replicated"  # the card: +2.24 [1.11, 3.17] dB
    assert got["sources"][0].endswith("spa-tiny-maeinit-2k/card.json")
    assert v[("controls_baseline_psnr", False)]["status"] == "not run"  # no study SPA run here
    assert v[("embodied", False)]["status"] == "not run"


def test_stage_parameters_come_from_the_study_marker_not_a_notebook_s_own_params_file(tmp_path):
    """Notebook 05 writes the paper report's own params.json into its out_dir, over the study's; the report
    reads the stage's parameters from the DONE marker the study writes after the notebook."""
    from spa_lite.utils.io import atomic_write_json

    out = tmp_path / "s"
    stage = out / "05_paper_figures"
    atomic_write_json(stage / "params.json", {"seed": 0, "std_convention": "population"})  # the notebook's
    atomic_write_json(stage / "DONE", {"params": {"fig_dir": "F", "out_dir": str(stage)}, "environment": {}})
    md = build_markdown(out, n_boot=100)
    section = md.split("### 05_paper_figures")[1].split("###")[0]
    assert '"fig_dir": "F"' in section and "std_convention" not in section
    assert "[DONE](05_paper_figures/DONE)" in section
