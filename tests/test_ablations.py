"""The ablations read like the paper's tables, run on equal budgets, and resume without re-running."""
import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from spa_lite import ablations as A
from spa_lite.paper.tables import load_table

SMALL = dict(steps=2, scenes=4, views=3, size=64)


def _sr_rows(name):
    t = load_table(name)
    return t[t["suite"] == "Mean S.R."]


def test_mask_ratio_points_are_the_paper_rows():
    t = _sr_rows("mr_loss")
    cds = t[t["color_loss"].astype(bool) & t["depth_loss"].astype(bool) & t["semantic_loss"].astype(bool)]
    pts = A.ABLATIONS["mask_ratio"]
    assert [p.settings()["mask_ratio"] for p in pts] == sorted(cds["mask_ratio"].astype(float).unique().tolist())
    assert [p.paper_row for p in pts] == cds.sort_values("mask_ratio")["method"].tolist()
    for p in pts:
        s = p.settings()
        assert s["color_loss"] and s["depth_loss"] and s["semantic_loss"] and s["mix"] == A.BASE_MIX


def test_loss_points_are_the_paper_rows():
    t = _sr_rows("mr_loss")
    half = t[t["mask_ratio"].astype(float) == 0.5]
    want = {r.method: (bool(r.color_loss), bool(r.depth_loss), bool(r.semantic_loss)) for r in half.itertuples()}
    got = {p.paper_row: tuple(p.settings()[f"{c}_loss"] for c in ("color", "depth", "semantic"))
           for p in A.ABLATIONS["loss"]}
    assert got == want
    assert all(p.settings()["mask_ratio"] == 0.5 for p in A.ABLATIONS["loss"])


def test_dataset_points_semantic_off_and_paper_rows_exist():
    from spa_lite.data import resolve_params

    methods = set(_sr_rows("dataset_ablation")["method"])
    pts = {p.name: p for p in A.ABLATIONS["dataset"]}
    for p in pts.values():
        assert p.settings()["semantic_loss"] is False  # "semantic rendering is disabled"
        assert p.paper_row is None or p.paper_row in methods
    low = resolve_params(mix=pts["rooms+tabletop-low"].mix, scenes=6, **dict(pts["rooms+tabletop-low"].data_options))
    high = resolve_params(mix=pts["rooms+tabletop"].mix, scenes=6)
    assert low["options"]["tabletop"]["diversity"] == "low" and high["options"]["tabletop"]["diversity"] == "high"
    assert low["allocation"] == high["allocation"] == {"rooms": 3, "tabletop": 3}
    assert pts["rooms+tabletop-low"].paper_row == "Hypersim + RH20T"


@pytest.mark.parametrize("name", sorted(A.ABLATIONS))
def test_equal_budgets_across_points(name):
    plans = A.plan(name, steps=7, scenes=6, views=3, size=64, seed=3, batch_size=1)
    assert [p["point"].name for p in plans][-2:] == ["MAE", "random"]
    trains = [dataclasses.asdict(p["configs"]["train"]) for p in plans]
    assert all(t == trains[0] for t in trains) and trains[0]["steps"] == 7 and trains[0]["seed"] == 3
    encs = [dataclasses.asdict(p["configs"]["encoder"]) for p in plans]
    assert all(e == encs[0] for e in encs)
    data = [p["data"] for p in plans if p["data"] is not None]
    for d in data:
        assert (d["scenes"], d["views"], d["size"], d["seed"]) == (6, 3, 64, 3)
    from spa_lite.utils.config import get_leaf, leaf_paths

    spa = [{k: get_leaf(p["configs"]["model"], k) for k in leaf_paths(p["configs"]["model"])}
           for p in plans if p["point"].method == "spa"]  # leaf path -> value
    varied = {"mask_ratio", "loss.color_loss", "loss.depth_loss", "loss.semantic_loss"}
    for m in spa:  # SPA points differ only in the ablated fields
        assert {k: v for k, v in m.items() if k not in varied} == {k: v for k, v in spa[0].items() if k not in varied}
    if name == "mask_ratio":
        assert [m["mask_ratio"] for m in spa] == [0.0, 0.25, 0.5, 0.75, 0.95]
        assert [p["configs"]["model"].mask_ratio for p in plans[:5]] == [0.0, 0.25, 0.5, 0.75, 0.95]
    if name == "dataset":
        assert len({json.dumps(p["data"], sort_keys=True) for p in plans if p["data"]}) == 6  # MAE reuses the rooms data
    assert len({p["key"] for p in plans}) == len(plans)


def test_identical_configurations_share_a_run():
    key = {a: {p["point"].name: p["key"] for p in A.plan(a, **SMALL)} for a in A.ABLATIONS}
    assert key["mask_ratio"]["mr0.50-CDS"] == key["loss"]["mr0.50-CDS"]
    assert key["loss"]["mr0.50-CD"] == key["dataset"]["rooms"]  # rooms only, semantic off, mask 0.5
    assert key["mask_ratio"]["MAE"] == key["loss"]["MAE"] == key["dataset"]["MAE"]
    assert key["mask_ratio"]["mr0.50-CDS"] != A.plan("mask_ratio", **{**SMALL, "steps": 3})[2]["key"]


@pytest.mark.parametrize("kw, match", [
    (dict(name="masks"), r"ablation='masks'.*dataset.*loss.*mask_ratio"),
    (dict(name="loss", points=["mr0.00-CDS"]), r"mr0.00-CDS.*allowed.*mr0.50-CS"),
    (dict(name="loss", steps=0), r"steps"),
    (dict(name="loss", views=1), r"views"),
    (dict(name="loss", probe_seeds=0), r"probe_seeds"),
    (dict(name="loss", embodied="yes"), r"embodied='yes'"),
    (dict(name="loss", embodied=True, embodied_options={"encoder": "x"}), r"encoder.*allowed"),
    (dict(name="dataset", scenes=1), r"scenes=1"),
])
def test_bad_input_fails_clearly(tmp_path, kw, match):
    args = {**dict(steps=2, scenes=4, views=3, probe_epochs=1, probe_seeds=1), **kw}
    with pytest.raises(ValueError, match=match):
        A.run_ablation(out_dir=tmp_path, progress=False, **args)
    assert not (tmp_path / "points").exists()  # refused before any work


def test_tiny_run_writes_the_csv_and_resumes_without_rerunning(tmp_path, monkeypatch):
    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data"))
    kw = dict(steps=2, scenes=4, views=3, size=64, probe_epochs=1, probe_seeds=2, probe_scenes=4,
              points=["mr0.50-CDS", "mr0.50-CS", "random"], progress=False)
    df = A.run_ablation("loss", tmp_path / "out", **kw)
    csv = pd.read_csv(tmp_path / "out" / "ablation_loss.csv")
    assert list(csv["point"]) == ["mr0.50-CDS", "mr0.50-CS", "random"] and list(csv.columns) == list(df.columns)
    for col in ("mask_ratio", "color_loss", "depth_loss", "semantic_loss", "trans_err_mean", "trans_err_std",
                "rot_err_deg_mean", "rot_err_deg_std", "pretrain_loss", "heldout_psnr", "embodied_success",
                "paper_mean_sr", "paper_row", "steps", "scenes"):
        assert col in csv.columns
    assert list(csv["depth_loss"]) == [True, False, False]
    assert csv["paper_mean_sr"].iloc[:2].tolist() == [71.18, 71.01] and np.isnan(csv["paper_mean_sr"].iloc[2])
    assert (csv["steps"] == 2).all() and (csv["probe_seeds"] == 2).all()
    assert np.isfinite(csv["trans_err_mean"]).all() and (csv["trans_err_std"] > 0).all()
    assert np.isfinite(csv["pretrain_loss"].iloc[:2]).all() and np.isnan(csv["pretrain_loss"].iloc[2])
    assert csv["run_dir"].nunique() == 3
    assert (tmp_path / "out" / "params.json").is_file() and (tmp_path / "out" / "environment.json").is_file()
    table = A.paper_table(df, "loss")
    assert table.loc["mr0.50-CS", "D."] == "✗" and table.loc["mr0.50-CS", A.PAPER_COL] == "71.01"
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "out" / "points").glob("*.json")}
    assert len(stamps) == 3

    def boom(*a, **k):
        raise AssertionError("a finished point was re-run")

    monkeypatch.setattr(A.pretrain, "run", boom)
    monkeypatch.setattr("spa_lite.probe.run_probe", boom)
    again = A.run_ablation("loss", tmp_path / "out", **kw)
    pd.testing.assert_frame_equal(again, df)
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "out" / "points").glob("*.json")} == stamps
    with pytest.raises(AssertionError, match="re-run"):  # other parameters are a new point, not a stale read
        A.run_ablation("loss", tmp_path / "out", **{**kw, "probe_epochs": 2})


def test_embodied_option_scores_each_point_with_its_own_encoder(tmp_path, monkeypatch):
    import spa_lite.embodied as E

    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data"))
    seen = []

    def fake_run_embodied(cfg, out_dir, progress=True):
        seen.append((cfg.encoder, cfg.method, cfg.tasks, cfg.demos, str(out_dir)))
        return pd.DataFrame({"value": [40.0, 60.0]})

    monkeypatch.setattr(E, "run_embodied", fake_run_embodied)
    with pytest.raises(ValueError, match="demos"):
        A.run_ablation("loss", tmp_path / "bad", embodied=True, embodied_options={"demos": 0}, progress=False)
    df = A.run_ablation("loss", tmp_path / "out", steps=1, scenes=4, views=3, probe_epochs=1, probe_seeds=1,
                        probe_scenes=4, points=["random"], embodied=True, embodied_options={"demos": 3},
                        progress=False)
    assert df["embodied_success"].tolist() == [50.0]
    (enc, method, tasks, demos, out), = seen
    assert enc == df["run_dir"].iloc[0] and method == "random" and demos == 3 and out.startswith(enc)
    assert "ours: Meta-World BC S.R. (%)" in A.paper_table(df, "loss").columns


class _DepthTokens(__import__("torch").nn.Module):
    """Patch tokens that *are* the patch's log-depth (read from the red channel): a positive control that
    must beat random init on the dense depth probe."""

    def forward_features(self, img):
        import torch
        import torch.nn.functional as F

        logd = torch.log((img[:, :1] * 4.0).clamp_min(1e-3))
        tok = F.pixel_unshuffle(logd, 8).flatten(2).transpose(1, 2)
        return {"cls": tok.mean(1), "patch_tokens": tok}


def _depth_in_red(s):
    rgb = s["rgb"].clone()
    rgb[:, 0] = s["depth"] / 4.0
    return rgb


def test_dense_instrument_pairs_every_point_with_random_init_and_draws_the_references(tmp_path, monkeypatch):
    from spa_lite.probe.synthetic import PaintedViews

    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data"))
    dense = (PaintedViews(_depth_in_red, scenes=24, views=2, size=64, seed=0),
             PaintedViews(_depth_in_red, scenes=8, views=2, size=64, seed=1))
    kw = dict(steps=1, scenes=4, views=3, size=64, points=["mr0.50-CDS", "random"], instrument="dense",
              dense_data=dense, dense_options={"epochs": 25}, positive_controls=[_DepthTokens()], n_boot=200,
              progress=False)
    with pytest.raises(ValueError, match="instrument='depth'.*allowed"):
        A.run_ablation("loss", tmp_path / "bad", **{**kw, "instrument": "depth"})
    with pytest.raises(ValueError, match="dense_options.*allowed keys"):
        A.run_ablation("loss", tmp_path / "bad", **{**kw, "dense_options": {"epoch": 3}})
    with pytest.raises(ValueError, match="positive_controls"):
        A.run_ablation("loss", tmp_path / "bad", **{**kw, "positive_controls": [3]})
    assert not (tmp_path / "bad").exists()
    df = A.run_ablation("loss", tmp_path / "out", **kw)
    assert df["trans_err_mean"].isna().all() and (df["probe_seeds"] == 0).all()  # no pose probe was run
    for task, metric in (("normals", "angle_deg"), ("depth", "abs_rel")):
        assert np.isfinite(df[f"{task}_{metric}"]).all()
        assert (df[f"{task}_{metric}_lo"] <= df[f"{task}_{metric}"]).all()
        assert (df[f"{task}_{metric}"] <= df[f"{task}_{metric}_hi"]).all()
    r = df.set_index("point")
    assert r.loc["random", "depth_vs_random"] == 0.0 and r.loc["random", "depth_vs_random_verdict"] == "the baseline itself"
    ref = A.read_reference(tmp_path / "out").set_index("row")
    assert list(ref.index) == ["control:constant", "_DepthTokens"]
    # every row is paired with random init on the same images: the difference is the difference of the means
    diffs = pd.read_csv(tmp_path / "out" / "dense_differences.csv")
    assert len(diffs) == 6 and (diffs["holm_m"] == 6).all()  # (point, constant, control) × (normals, depth)
    assert (diffs[["a", "b"]] == "random").any(axis=1).all()
    pairwise = pd.read_csv(tmp_path / "out" / "dense_pairwise.csv")  # the points among themselves, their own family
    assert len(pairwise) == 2 and set(pairwise[["a", "b"]].values.ravel()) == {"mr0.50-CDS", "random"}
    assert (pairwise["holm_m"] == 2).all()
    d = diffs[(diffs["task"] == "depth") & diffs[["a", "b"]].isin(["_DepthTokens"]).any(axis=1)].iloc[0]
    value = {"random": r.loc["random", "depth_abs_rel"], "_DepthTokens": ref.loc["_DepthTokens", "depth_abs_rel"]}
    assert d["difference"] == pytest.approx(value[d["a"]] - value[d["b"]], abs=1e-9)
    # the row carries Holm's own verdict for its pair with random init (not a re-derived threshold)
    point = diffs[(diffs["task"] == "depth") & diffs[["a", "b"]].isin(["mr0.50-CDS"]).any(axis=1)].iloc[0]
    assert bool(r.loc["mr0.50-CDS", "depth_vs_random_resolved"]) == bool(point["resolved_holm"])
    assert not r.loc["random", "depth_vs_random_resolved"]
    point_minus = r.loc["random", "depth_abs_rel"] - r.loc["mr0.50-CDS", "depth_abs_rel"]
    assert r.loc["mr0.50-CDS", "depth_vs_random"] == pytest.approx(point_minus, abs=1e-9)
    assert r.loc["mr0.50-CDS", "depth_vs_random_lo"] <= r.loc["mr0.50-CDS", "depth_vs_random_hi"]
    table = A.paper_table(df, "loss")
    assert "ours: depth better than random by (Holm p)" in table.columns and table.loc["random"].iloc[-1] == "—"
    fig = A.plot_ablation(df, "loss", reference=A.read_reference(tmp_path / "out"))
    labels = [t.get_text() for t in fig.legends[0].get_texts()]  # one legend for the figure
    assert "_DepthTokens (positive control)" in labels and "constant map (control)" in labels
    # a rerun reads every point and reference back
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "out" / "dense").glob("*/result.json")}
    pd.testing.assert_frame_equal(A.run_ablation("loss", tmp_path / "out", **kw), df)
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "out" / "dense").glob("*/result.json")} == stamps


def test_the_in_ablation_positive_control_shares_the_budget_and_decides_blindness():
    plans = A.plan("mask_ratio", steps=7, scenes=4, views=3, size=64, batch_size=2, controls=True)
    by = {p["point"].name: p for p in plans}
    sup = by["sup-depth"]
    assert sup["point"].method == "sup" and sup["configs"]["model"].target == "depth"
    assert sup["data"] == by["mr0.50-CDS"]["data"]  # the same scenes as every point
    for p in plans:  # the same steps, batch, lr and seed
        t = p["configs"]["train"]
        assert (t.steps, t.batch_size, t.lr, t.seed) == (7, 2, 1e-3, 0)
    assert np.isnan(sup["point"].settings()["mask_ratio"]) and not sup["point"].settings()["depth_loss"]
    assert "sup-depth" not in {p["point"].name for p in A.plan("mask_ratio", 7, 4, 3, 64)}  # off by default
    with pytest.raises(ValueError, match="controls='yes'"):
        A.plan("mask_ratio", 7, 4, 3, 64, controls="yes")
    # the calibration line: seen only when the control beats random init after Holm
    df = pd.DataFrame({"point": ["mr0.50-CDS", "random", "sup-depth"], "method": ["spa", "random", "sup"],
                       "normals_vs_random": [0.1, 0.0, 3.0], "normals_vs_random_p_holm": [0.9, None, 0.01],
                       "normals_vs_random_resolved": [False, False, True],
                       "depth_vs_random": [0.0, 0.0, -0.02], "depth_vs_random_p_holm": [0.9, None, 0.01],
                       "depth_vs_random_resolved": [False, False, True]})
    words = A.dense_calibration(df)
    assert "normals: sees its positive control" in words and "depth: BLIND at this budget" in words
    assert "not calibrated" in A.dense_calibration(df[df["method"] != "sup"])


def test_ablations_sharing_points_share_their_dense_rows(tmp_path, monkeypatch):
    from spa_lite.probe.synthetic import PaintedViews

    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path / "data"))
    dense = (PaintedViews(_depth_in_red, scenes=12, views=2, size=64, seed=0),
             PaintedViews(_depth_in_red, scenes=4, views=2, size=64, seed=1))
    kw = dict(steps=1, scenes=4, views=3, size=64, points=["mr0.50-CDS", "random"], instrument="dense",
              dense_data=dense, dense_options={"epochs": 2}, positive_controls=[], n_boot=100, progress=False,
              dense_dir=tmp_path / "shared", runs_dir=tmp_path / "runs")
    a = A.run_ablation("loss", tmp_path / "loss", **kw)
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "shared").glob("*/result.json")}
    assert len(stamps) == 2 * 2 + 2  # two points and the constant, two readouts each
    b = A.run_ablation("mask_ratio", tmp_path / "mr", **kw)  # mr0.50-CDS and random are the same runs
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "shared").glob("*/result.json")} == stamps
    cols = ["point", "normals_angle_deg", "depth_abs_rel", "normals_vs_random"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    assert (tmp_path / "loss" / "dense_differences.csv").is_file() and (tmp_path / "mr" / "dense_differences.csv").is_file()
