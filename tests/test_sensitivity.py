"""The sensitivity table (issue 26, item 4): an instrument sees only when its positive control beats random init."""
import pytest
import torch
import torch.nn as nn

from spa_lite.probe.dense import DenseProbeConfig, run_dense_probe
from spa_lite.probe.sensitivity import dense_instruments, question_table, sensitivity_table, write_report

from test_dense_probe import DepthTokens, DepthViews


class NoiseTokens(nn.Module):
    """An encoder whose tokens carry nothing about depth (a fixed random projection of white noise)."""

    def __init__(self, seed=0):
        super().__init__()
        self.w = nn.Parameter(torch.zeros(1))
        self.seed = seed

    def forward_features(self, img):
        g = torch.Generator().manual_seed(self.seed + int(img.shape[0]))
        tok = torch.randn(img.shape[0], 16, 64, generator=g)
        return {"cls": tok.mean(1), "patch_tokens": tok}


class NoisyDepthTokens(DepthTokens):
    """Depth tokens plus fixed noise: informative, less than DepthTokens."""

    def forward_features(self, img):
        out = super().forward_features(img)
        g = torch.Generator().manual_seed(int(img.shape[0]))
        tok = out["patch_tokens"] + 0.5 * torch.randn(out["patch_tokens"].shape, generator=g)
        return {"cls": out["cls"], "patch_tokens": tok}


@pytest.fixture(scope="module")
def data():
    return DepthViews(30, 0), DepthViews(8, 1)


def _run(root, data, rows):
    for name, enc in rows.items():
        run_dense_probe(enc, data, root / "dense" / name.replace(":", "_"), task="depth", cfg=DenseProbeConfig(),
                        name=name, progress=False, n_boot=300)
    return dense_instruments(root / "dense")


def test_an_instrument_sees_when_its_positive_control_beats_random_init(tmp_path, data):
    insts = _run(tmp_path, data, {"zoo:sup-depth-5k": DepthTokens(), "random:tiny": NoiseTokens(),
                                  "zoo:spa-tiny-5k": DepthTokens(), "zoo:mae-tiny-5k": NoisyDepthTokens()})
    sens = sensitivity_table(insts, n_boot=300)
    row = sens.iloc[0]
    assert row["instrument"] == "depth" and row["readout"] == "linear"
    assert row["status"].startswith("seen"), row.to_dict()
    from spa_lite.probe.sensitivity import instrument_status

    assert instrument_status(sens)[("depth", "linear")] == "sees"
    assert row["a_better_by"] > 0 and row["lo"] > 0 and row["resolvable"] > 0
    q = question_table(insts, sens, n_boot=300)
    spa_mae = q[(q["a"] == "zoo:spa-tiny-5k") & (q["b"] == "zoo:mae-tiny-5k")].iloc[0]
    assert "zoo:spa-tiny-5k better" in spa_mae["verdict"] and spa_mae["p_holm"] is not None
    out = write_report(tmp_path, n_boot=300)
    text = (tmp_path / "sensitivity.md").read_text()
    assert "**sees**" in text and "do not edit" in text
    assert len(out["question"]) == len(q)


def test_a_positive_control_that_does_not_beat_random_init_makes_the_instrument_blind(tmp_path, data):
    insts = _run(tmp_path, data, {"zoo:sup-depth-5k": NoiseTokens(2), "random:tiny": NoiseTokens(3),
                                  "zoo:spa-tiny-5k": DepthTokens(), "zoo:mae-tiny-5k": NoiseTokens(1)})
    sens = sensitivity_table(insts, n_boot=300)
    from spa_lite.probe.sensitivity import instrument_status

    assert not sens.iloc[0]["status"].startswith("seen"), sens.iloc[0].to_dict()
    assert instrument_status(sens)[("depth", "linear")] != "sees"
    q = question_table(insts, sens, n_boot=300)
    # even a real difference is given no verdict on a blind instrument
    assert q["verdict"].str.startswith("no verdict").all()


def test_missing_rows_and_folders_are_named(tmp_path, data):
    insts = _run(tmp_path, data, {"random:tiny": NoiseTokens()})
    assert sensitivity_table(insts, n_boot=300).iloc[0]["status"].startswith("not measured")
    from spa_lite.probe.sensitivity import instrument_status

    assert instrument_status(sensitivity_table(insts, n_boot=300))[("depth", "linear")].startswith("not calibrated")
    with pytest.raises(ValueError, match="root="):
        write_report(tmp_path / "nothing")


def test_the_embodied_positive_control_row_is_read_from_a_comparison(tmp_path):
    import json

    from spa_lite.probe.sensitivity import EMBODIED_POSITIVE, embodied_rows

    (pc,) = EMBODIED_POSITIVE["metaworld"]
    diff = {"estimate": -30.0, "lo": -45.0, "hi": -12.0, "level": 0.95, "n_units": 30, "n_boot": 100, "p_value": 0.001}
    iv = {"estimate": 50.0, "lo": 40.0, "hi": 60.0}
    method = {"mean": iv, "tasks": {"assembly": iv, "hammer": iv}}
    summary = {"methods": {pc: method, "random-tiny": method}, "pixel_methods": [pc, "random-tiny"],
               "budget": {"label": "default"},
               "differences": [{"a": "random-tiny", "b": pc, "difference": diff, "resolvable_difference": 20.0}]}
    (tmp_path / "embodied").mkdir()
    (tmp_path / "embodied" / "result.json").write_text(json.dumps(summary))
    rows = embodied_rows(tmp_path / "embodied")
    assert len(rows) == 1 and rows[0]["a"] == pc and rows[0]["resolvable"] == 20.0
    assert rows[0]["a_better_by"] == 30.0 and (rows[0]["lo"], rows[0]["hi"]) == (12.0, 45.0)  # oriented: pc − random
    sens = sensitivity_table([], extra=rows)
    assert sens.iloc[0]["status"] == "seen"
    assert write_report(tmp_path)["sensitivity"].iloc[0]["instrument"] == "metaworld-bc (default budget)"
    # a CortexBench-schema comparison elsewhere, listed in embodied_sources.txt: DMC's row, resolvable from its interval
    dmc = EMBODIED_POSITIVE["dmc"][0]  # reacher-easy's
    spa, mae = "zoo-spa-tiny-maeinit-2k", "zoo-mae-tiny-2k"
    cb = {"per_task": {m: {"reacher-easy": {"mean": 8.0}} for m in (dmc, "random-tiny", spa, mae)},
          "intervals": {"methods": {m: iv for m in (dmc, "random-tiny", spa, mae)},
                        "differences": [{"a": dmc, "b": "random-tiny", "difference": {**diff, "estimate": 7.0,
                                                                                     "lo": 2.0, "hi": 17.0}},
                                        {"a": mae, "b": spa, "difference": {**diff, "estimate": -3.0, "lo": -9.0,
                                                                            "hi": 4.0, "p_value": 0.4}}]},
          "budget": "default"}
    (tmp_path / "dmc_cmp").mkdir()
    (tmp_path / "dmc_cmp" / "result.json").write_text(json.dumps(cb))
    root = tmp_path / "root"
    root.mkdir()
    (root / "embodied_sources.txt").write_text("# more comparisons\n../dmc_cmp\n")
    out = write_report(root)
    (row,) = out["sensitivity"].to_dict("records")
    assert row["instrument"] == "dmc-bc reacher-easy (default budget)" and row["a_better_by"] == 7.0
    # the paper's question on it, the comparison's own interval re-oriented to the question's (a, b)
    (q,) = out["question"].to_dict("records")
    assert (q["a"], q["b"]) == ("zoo:spa-tiny-maeinit-2k", "zoo:mae-tiny-2k") and q["a_better_by"] == 3.0
    assert (q["lo"], q["hi"]) == (-4.0, 9.0) and q["verdict"] == "not resolved after Holm"
    assert row["metric"] == "score (points; 1 tasks: reacher-easy)"
    assert row["resolvable"] == pytest.approx((1.959964 + 0.841621) * 15.0 / (2 * 1.959964), rel=1e-5)
    (root / "embodied_sources.txt").write_text("../nowhere\n")
    with pytest.raises(ValueError, match="nowhere.*not a comparison folder"):
        write_report(root)


def test_the_committed_sensitivity_document_is_what_the_data_gives(tmp_path):
    """data/reported/instruments/sensitivity.md is generated: rerunning the script on the committed data
    must write the same text (no number in it can drift from the rows it reads)."""
    import shutil

    from spa_lite.utils.paths import REPO_ROOT

    src = REPO_ROOT / "data" / "reported" / "instruments"
    dst = tmp_path / "instruments"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("sensitivity.*", "question.csv"))
    for line in (src / "embodied_sources.txt").read_text().splitlines():  # the comparisons it lists, beside it
        line = line.split("#", 1)[0].strip()
        if line:
            shutil.copytree(src / line, dst / line)
    write_report(dst)
    body = lambda p: p.read_text().split("\n", 1)[1]  # noqa: E731  (the first line names the folder)
    assert body(dst / "sensitivity.md") == body(src / "sensitivity.md")


def test_a_dense_folder_named_for_a_budget_is_an_instrument_of_its_own(tmp_path, data):
    from spa_lite.probe.sensitivity import dense_label, instrument_status

    assert dense_label(tmp_path / "dense") is None and dense_label("x/dense_1000") == "1000 scenes"
    assert dense_label("dense_v2") == "v2"
    rows = {"zoo:sup-depth-5k": DepthTokens(), "random:tiny": NoiseTokens()}
    _run(tmp_path, data, rows)
    for name, enc in rows.items():
        run_dense_probe(enc, data, tmp_path / "dense_1000" / name.replace(":", "_"), task="depth",
                        cfg=DenseProbeConfig(), name=name, progress=False, n_boot=300)
    out = write_report(tmp_path, n_boot=300)
    status = instrument_status(out["sensitivity"])
    assert status[("depth", "linear")] == "sees" and status[("depth", "linear (1000 scenes)")] == "sees"
    text = (tmp_path / "sensitivity.md").read_text()
    assert "## Every dense-probe row (1000 scenes)" in text
