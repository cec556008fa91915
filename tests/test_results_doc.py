"""docs/results.md and the README's headline block are what spa_lite.results_doc writes from the data."""
import json

import pytest

from spa_lite import results_doc as rd


def test_committed_results_doc_is_generated():
    assert rd.DOC.read_text() == rd.results_markdown(), "docs/results.md is stale: run make results"


def test_readme_headline_is_generated():
    text = rd.README.read_text()
    assert rd.readme_with_headline(text) == text, "README.md's headline block is stale: run make results"
    assert text.count(rd.HEAD_BEGIN) == 1 and text.count(rd.HEAD_END) == 1


def test_readme_without_block_is_refused():
    with pytest.raises(ValueError, match="headline block"):
        rd.readme_with_headline("# a README with no block\n")


def _iv(e, lo, hi):
    return {"estimate": e, "lo": lo, "hi": hi}


def test_both_result_schemas_read_alike(tmp_path):
    """The comparison schema and the CortexBench schema give the same table for the same numbers;
    the share of range is (m - random) / (ceiling - random) by hand."""
    a = tmp_path / "compare"
    a.mkdir()
    methods = {"random-tiny": _iv(20.0, 10.0, 30.0), "zoo-x": _iv(50.0, 40.0, 60.0),
               "state-oracle": _iv(80.0, 70.0, 90.0)}
    diff = [{"a": "random-tiny", "b": "zoo-x", "difference": _iv(-30.0, -40.0, -1e-12), "verdict": "v"}]
    span = _iv(60.0, 45.0, 75.0)  # ceiling − random init, resolved
    (a / "result.json").write_text(json.dumps({
        "budget": {"name": "default"}, "pixel_methods": ["random-tiny", "zoo-x"], "ceiling": "state-oracle",
        "score_rule": "last epoch", "differences": diff,
        "gap_to_ceiling": {"random-tiny": {"difference": span, "verdict": "v"},
                           "zoo-x": {"difference": _iv(30.0, 20.0, 40.0), "verdict": "v"}},
        "methods": {m: {"mean": iv, "tasks": {"t1": iv}} for m, iv in methods.items()}}))
    b = tmp_path / "cortexbench"
    b.mkdir()
    (b / "result.json").write_text(json.dumps({
        "budget": "default", "score": "last epoch", "per_task": {m: {"t1": {"mean": iv["estimate"]}}
                                                                 for m, iv in methods.items()},
        "intervals": {"methods": methods, "differences": diff + [
            {"a": "random-tiny", "b": "state-oracle", "difference": _iv(-60.0, -75.0, -45.0), "verdict": "v"}]}}))
    fa, fb = (rd.comparison_frame(rd.read_comparison(d)) for d in (a, b))
    assert fa.equals(fb)
    row = fa.set_index("method").loc["zoo-x"]
    assert row["share of range"] == "0.50"  # (50 - 20) / (80 - 20)
    # the paired difference is turned round to zoo-x − random init; a bound 1e-12 from 0 touches it
    assert row["− random init [95 %]"] == "30.0 [0.0, 40.0]"
    assert fa.set_index("method").loc["state ceiling", "share of range"] == "-"
    # a ceiling whose paired difference from random init touches 0 leaves no range to share, in either schema
    for d in (a, b):
        cmp = rd.read_comparison(d)
        if "ceiling_gaps" in cmp:
            cmp["ceiling_gaps"]["random-tiny"] = _iv(60.0, -5.0, 70.0)
        else:
            cmp["differences"][-1]["difference"] = _iv(-60.0, -70.0, 5.0)
        shares = rd.comparison_frame(cmp).set_index("method")["share of range"]
        assert shares["zoo-x"] == shares["random-tiny"] == "no range" and shares["state ceiling"] == "-"
        # and where that difference was never recorded, no ratio is printed
        cmp.pop("ceiling_gaps", None)
        cmp["differences"] = diff
        assert rd.comparison_frame(cmp).set_index("method").loc["zoo-x", "share of range"] == "n/a"


def test_neither_schema_is_named(tmp_path):
    (tmp_path / "result.json").write_text(json.dumps({"budget": "default"}))
    with pytest.raises(ValueError, match="folder=.*neither a comparison"):
        rd.read_comparison(tmp_path)


def test_resolved_uses_the_tolerance_and_no_negative_zero():
    assert not rd._resolved(_iv(1.0, 1e-12, 2.0)) and rd._resolved(_iv(1.0, 1e-6, 2.0))
    assert not rd._resolved(_iv(-1.0, -2.0, -1e-12)) and rd._resolved(_iv(-1.0, -2.0, -1e-6))
    assert rd._num(-1e-4) == "0.0" and rd._num(-0.06) == "-0.1" and rd._num(float("nan")) == "-"


def test_every_section_is_written():
    text = rd.results_markdown()
    for head in ("## Which instruments can see", "## The paper's question", "## Embodied comparisons",
                 "## VC-1 means", "## Released encoders", "### Positive controls", "## Experts behind",
                 "## What an evaluation costs"):
        assert head in text, head
    # every shipped release and expert has its row
    for card in (rd.REPO_ROOT / "data" / "encoders").glob("*/card.json"):
        assert f"`{card.parent.name}`" in text, card.parent.name


def test_the_ablation_and_budget_curve_sections_read_their_csvs(tmp_path):
    import pandas as pd

    folder = tmp_path / "data" / "reported" / "ablations" / "dense_loss"
    folder.mkdir(parents=True)
    base = dict(ablation="loss", steps=1000, mix="rooms:1.0", data_options="{}", mask_ratio=0.5, color_loss=True,
                depth_loss=True, semantic_loss=True, paper_mean_sr=float("nan"))
    rows = []
    for point, method, n_vs, n_p in (("mr0.50-CDS", "spa", -0.5, 0.6), ("random", "random", 0.0, None),
                                     ("sup-depth", "sup", 4.0, 0.001)):
        rows.append({**base, "point": point, "method": method, "normals_angle_deg": 30.0, "normals_angle_deg_lo": 29.0,
                     "normals_angle_deg_hi": 31.0, "normals_vs_random": n_vs, "normals_vs_random_lo": n_vs - 1,
                     "normals_vs_random_hi": n_vs + 1, "normals_vs_random_p_holm": n_p,
                     "normals_vs_random_resolved": n_p is not None and n_p < 0.05, "depth_abs_rel": 0.2,
                     "depth_abs_rel_lo": 0.19, "depth_abs_rel_hi": 0.21, "depth_vs_random": 0.0,
                     "depth_vs_random_lo": -0.01, "depth_vs_random_hi": 0.01, "depth_vs_random_p_holm": 0.9 if n_p else None,
                     "depth_vs_random_resolved": False})
    pd.DataFrame(rows).to_csv(folder / "ablation_loss.csv", index=False)
    text = "\n".join(rd.ablations_section(tmp_path))
    assert "normals: sees its positive control; depth: BLIND at this budget (no verdict)" in text
    assert "| sup-depth | ground-truth depth (positive control) |" in text and "4.0 [3.0, 5.0] * (p 0.001)" in text
    assert "-0.5 [-1.5, 0.5] (p 0.600)" in text and "(the baseline)" in text
    assert rd.ablations_section(tmp_path / "nothing") == []
    inst = tmp_path / "data" / "reported" / "instruments"
    inst.mkdir(parents=True)
    pd.DataFrame([{"folder": f, "heldout_scenes": n, "task": "normals", "head": "dpt", "label": "sup-depth (positive control)",
                   "steps": st, "better_by": b, "lo": b - 1, "hi": b + 1, "resolved_holm": b > 2}
                  for f, n in (("dense", 20), ("dense_1000", 100)) for st, b in ((2000, 1.0 if n == 20 else 3.0), (5000, 6.0))]
                 ).to_csv(inst / "budget_curve.csv", index=False)
    text = "\n".join(rd.budget_curve_section(tmp_path))
    assert "| 20 | normals (dpt) | sup-depth (positive control) | 1.0 [0.0, 2.0] | 6.0 [5.0, 7.0] * | 5000 steps |" in text
    assert "| 100 | normals (dpt) | sup-depth (positive control) | 3.0 [2.0, 4.0] * | 6.0 [5.0, 7.0] * | 2000 steps |" in text


def test_the_cli_checks_without_writing_and_refuses_an_unknown_flag(capsys):
    before = rd.DOC.stat().st_mtime_ns
    assert rd.main(["--check"]) == 0 and rd.DOC.stat().st_mtime_ns == before
    assert rd.main(["--nope"]) == 2 and "--nope" in capsys.readouterr().err


def test_vc1_share_of_range_is_hand_computed():
    """(method − random) / (ceiling − random) per suite and over the tasks; none without random init or a ceiling."""
    from spa_lite.results_doc import vc1_share_frame

    def m(mean, ad, dmc):
        return {"paper_mean": {"estimate": mean}, "per_suite": {"adroit": {"mean": ad}, "dmc": {"mean": dmc}}}

    span = {"a": "state-oracle", "b": "random-tiny", "difference": _iv(50.0, 40.0, 60.0),
            "per_suite": {"adroit": _iv(40.0, 20.0, 60.0), "dmc": _iv(0.0, 0.0, 0.0)}}
    v = {"methods": {"random-tiny": m(20.0, 10.0, 5.0), "state-oracle": m(70.0, 50.0, 5.0), "x": m(45.0, 0.0, 9.0)},
         "differences": [span]}
    f = vc1_share_frame(v)
    assert list(f["method"]) == ["x"]
    row = f.iloc[0]
    assert row["Mean S.R. (tasks)"] == "0.50" and row["adroit"] == "-0.25"
    assert row["dmc"] == "no range"  # the suite's ceiling does not resolve from random init (a zero range)
    span["per_suite"]["adroit"] = _iv(40.0, -5.0, 60.0)
    assert vc1_share_frame(v).iloc[0]["adroit"] == "no range"
    v["differences"] = []  # no paired ceiling − random init difference recorded: no ratio printed
    assert set(vc1_share_frame(v).iloc[0].drop("method")) == {"n/a"}
    assert vc1_share_frame({"methods": {"x": m(1, 1, 1), "state-oracle": m(2, 2, 2)}}) is None
