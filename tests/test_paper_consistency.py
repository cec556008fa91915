"""The reproducibility report: status logic on hand-made checks, and known facts of the paper."""
import shutil

import pandas as pd
import pytest

from spa_lite.paper import checks as K
from spa_lite.paper import derive
from spa_lite.paper import metrics as M
from spa_lite.paper.consistency import (REPRODUCED, STATUSES, Check, _split, build_checks, decimals_of,
                                        evaluate, summary, summary_line)
from spa_lite.paper.tables import (MAIN_METHODS, PAPER_DIR, PER_TASK_TABLES, TABLE_NAMES, load_table,
                                   per_task_results)

MAIN = "tab:main-comparison"
KEY = ["table", "quantity", "method", "cell"]


def test_status_logic_one_convention_per_group():
    cs = [  # group g: the alternative "b" reproduces two cells, "c" one
        Check("t", "g", "m1", "x", 1.2, 1, {"a": 1.24, "b": 9.0, "c": 9.0}, "a"),
        Check("t", "g", "m2", "x", 2.0, 1, {"a": 2.3, "b": 2.04, "c": 5.0}, "a"),
        Check("t", "g", "m3", "x", 3.0, 1, {"a": 3.3, "b": 3.01, "c": 7.0}, "a"),
        Check("t", "g", "m4", "x", 4.0, 1, {"a": 4.3, "b": 9.0, "c": 4.0}, "a"),  # only c fits: no per-cell tuning
        Check("t", "g", "m5", "x", 5.0, 1, {"a": 5.09, "b": 9.0, "c": 9.0}, "a"),  # 5.09 → truncation
    ]
    r = evaluate(cs).set_index("method")
    assert r.loc["m1", "status"] == "reproduced"
    assert r.loc["m2", "status"] == "reproduced_with_convention" and r.loc["m2", "convention"] == "b"
    assert r.loc["m4", "status"] == "not_reproducible" and r.loc["m4", "closest"] == 4.0
    assert r.loc["m4", "closest_convention"] == "c"
    assert r.loc["m5", "convention"] == "a, truncated"
    assert r.loc["m1", "tolerance"] == pytest.approx(0.05)
    assert summary(r.reset_index()).to_dict() == {"reproduced": 1, "reproduced_with_convention": 3,
                                                  "consistent_with_printed": 0, "not_reproducible": 1}
    assert summary_line(r.reset_index()) == ("checks=5 reproduced=1 reproduced_with_convention=3 "
                                             "consistent_with_printed=0 not_reproducible=1")


def test_input_rounding_widens_tolerance_and_marks_compare_exactly():
    r = evaluate([Check("t", "g", "m", "x", 70.36, 2, {"rows": (70.343, 0.05)}, "rows"),
                  Check("t", "k", "m", "x", "best", None, {"v": "second"}, "v")])
    assert r["status"].tolist() == ["reproduced", "not_reproducible"]
    assert decimals_of("58.7±7.0") == 1 and decimals_of("80") == 0 and decimals_of("0.61") == 2


def test_a_value_computed_from_printed_numbers_reproduces_only_through_reproduced_cells():
    ok, bad = ("t", "mean", "A", "row"), ("t", "mean", "B", "row")
    quoted = ("text", "claim", "A", "77.82")
    cs = [  # listed before the cells they read: evaluation follows the inputs, not the list
        Check("t", "sr", "A", "S.R.", 5.0, 1, {"per-task": 5.0, "rows": 5.0}, "rows", inputs={"rows": (ok,)}),
        Check("t", "sr", "B", "S.R.", 20.0, 1, {"per-task": 21.0, "rows": 20.0}, "per-task",
              inputs={"rows": (bad,)}),
        Check("text", "increase", "A", "4.16 (73.66 -> 77.82)", 4.16, 2,
              {"per-task": 3.85, "difference": 4.16}, "per-task", inputs={"difference": (quoted,)},
              quotes=(quoted,)),
        Check("t", "self", "A", "x", 7.0, 1, {"itself": 7.0}, "itself",
              inputs={"itself": (("t", "self", "A", "x"),)}),
        Check("t", "mean", "A", "row", 5.0, 1, {"per-task": 5.01}, "per-task"),
        Check("t", "mean", "B", "row", 10.0, 1, {"per-task": 10.3}, "per-task"),
        Check("text", "claim", "A", "77.82", 77.82, 2, {"per-task": 77.82}, "per-task"),
    ]
    r = evaluate(cs).set_index(KEY)
    assert r.loc[("t", "sr", "A", "S.R."), "status"] == "reproduced"
    assert r.loc[("t", "sr", "A", "S.R."), "basis"] == "checked printed cells"
    assert r.loc[ok, "basis"] == "per-task data"
    b = r.loc[("t", "sr", "B", "S.R.")]
    assert b["status"] == "consistent_with_printed" and b["convention"] == "rows"
    assert "t B row (mean)" in b["finding"] and "the per-task data give 21.00" in b["finding"]
    # the quoted 77.82 is reproduced, yet a difference of the statement's own numbers proves nothing
    inc = r.loc[("text", "increase", "A", "4.16 (73.66 -> 77.82)")]
    assert inc["status"] == "consistent_with_printed" and "itself prints or quotes" in inc["finding"]
    assert r.loc[("t", "self", "A", "x"), "status"] == "consistent_with_printed"
    assert r.loc[bad, "status"] == "not_reproducible"


def test_bad_inputs_raise():
    a = Check("t", "mean", "A", "row", 5.0, 1, {"per-task": 5.0}, "per-task")
    with pytest.raises(ValueError, match="duplicate key"):
        evaluate([a, a])
    with pytest.raises(ValueError, match="not a candidate"):
        evaluate([a, Check("t", "sr", "A", "S", 5.0, 1, {"x": 5.0}, "x", inputs={"y": (a.key,)})])
    with pytest.raises(ValueError, match="no check has that key"):  # a typo would pass as data
        evaluate([a, Check("t", "sr", "A", "S", 5.0, 1, {"x": 5.0}, "x",
                           inputs={"x": (("t", "mean", "Z", "row"),)})])
    with pytest.raises(ValueError, match="cyclic"):
        evaluate([Check("t", "p", "A", "x", 1.0, 1, {"q": 1.0}, "q", inputs={"q": (("t", "q", "A", "x"),)}),
                  Check("t", "q", "A", "x", 1.0, 1, {"p": 1.0}, "p", inputs={"p": (("t", "p", "A", "x"),)})])


@pytest.fixture(scope="module")
def built():
    cs = build_checks()
    return cs, evaluate(cs)


@pytest.fixture(scope="module")
def report(built):
    return built[1]


def test_no_check_is_reproduced_from_the_printed_numbers_it_is_checked_against(built):
    """Walk every check: the value that reproduces it reads none of the numbers the statement
    prints or quotes, and every printed cell it reads is itself reproduced — so each chain of
    reproductions ends in the per-task data (or in a table with nothing finer)."""
    cs, report = built
    status = report.set_index(KEY)["status"]
    for c, (_, row) in zip(cs, report.iterrows()):
        assert c.key == tuple(row[KEY])
        if row["status"] not in REPRODUCED:
            continue
        keys = c.inputs.get(row["convention"].removesuffix(", truncated"), ())
        assert not set(keys) & {c.key, *c.quotes}, c.key
        for k in keys:
            assert k not in status or status[k] in REPRODUCED, (c.key, k)
        assert (row["basis"] == "per-task data") == (not keys), c.key


def _perturbed_copy(dst):
    """data/paper with every printed aggregate (value, std, claim, mark) changed; the per-task
    values (appendix tables, the real-world and RL task rows) left as they are."""
    shutil.copytree(PAPER_DIR, dst)
    for name in set(TABLE_NAMES) - set(PER_TASK_TABLES):
        df = pd.read_csv(dst / f"{name}.csv", dtype=str, keep_default_na=False)
        rows = pd.Series(True, index=df.index)
        if name == "real_world":
            rows = df["suite"] == "Mean S.R."
        if name == "appx_rl":
            rows = df["task"] == "Mean"
        for col, shift in (("value", 0.37), ("std", 0.11), ("printed", 0.37)):
            if col in df:
                v = pd.to_numeric(df[col], errors="coerce")
                sel = rows & v.notna()
                df.loc[sel, col] = (v[sel] + shift).map(repr)
        if "mark" in df:
            df.loc[rows, "mark"] = df.loc[rows, "mark"].replace({"best": "second", "second": "best"})
        df.to_csv(dst / f"{name}.csv", index=False)
    return dst


def test_inputs_name_every_printed_cell_a_recomputation_reads(built, tmp_path):
    """A candidate that declares no inputs must not move when every printed aggregate moves:
    the provenance the report rests on is what the code really reads."""
    before = {c.key: c for c in built[0]}
    after = {c.key: c for c in build_checks(_perturbed_copy(tmp_path / "paper"))}
    moved_declared = 0
    for key in before.keys() & after.keys():
        for conv, v in before[key].candidates.items():
            a, b = _split(v)[0], _split(after[key].candidates[conv])[0]
            same = a == b or (pd.isna(a) and pd.isna(b))
            if before[key].inputs.get(conv):
                moved_declared += not same
            else:
                assert same, (key, conv, a, b)
    assert moved_declared > 50  # the perturbation reached the printed-number candidates


def test_main_mean_sr_is_the_per_task_sum_over_168_for_six_methods(report):
    long = per_task_results()
    total = M.task_means(long, missing="zero").groupby("method")["value"].sum()
    main = load_table("main_comparison")
    printed = main[main["suite"] == "Mean S.R."].set_index("method")["value"]
    fits = {m for m in MAIN_METHODS if round(total[m] / 168, 2) == printed[m]}
    six = {"MAE", "DINOV2", "EVA", "InternViT-6B", "MVP", "VC-1"}
    assert fits == six
    assert not {m for m in MAIN_METHODS if round(total[m] / 268, 2) == printed[m]}  # the caption's mean
    implied = total / printed
    table = derive.mean_sr_denominators(long, MAIN_METHODS)
    assert set(table.index[table["sum / 168, rounded = printed"]]) == six
    assert table["implied denominator"].to_dict() == pytest.approx(implied[list(MAIN_METHODS)].to_dict())
    assert implied[list(six)].between(167.98, 168.03).all()
    assert implied["SPA"] == pytest.approx(167.60, abs=0.005)
    assert implied["CLIP"] == pytest.approx(168.17, abs=0.005)
    sr = report[(report["table"] == MAIN) & (report["quantity"] == "mean_sr")].set_index("method")
    rwc = sr[sr["status"] == "reproduced_with_convention"]
    assert set(rwc.index) == six and rwc["convention"].str.startswith("per-task sum / 168").all()
    assert (sr.loc[["SPA", "CLIP", "MoCoV3", "InternViT-300M"], "status"] == "not_reproducible").all()
    assert sr.loc["SPA", "closest"] == pytest.approx(88.42, abs=0.005)
    # MoCoV3 with its copied DMC/TF blocks (= MVP's) replaced by its printed means: 81.68, not 81.67
    assert sr.loc["MoCoV3", "closest"] == pytest.approx(81.678, abs=0.001)
    assert "168.02 with its copied blocks" in sr.loc["MoCoV3", "note"]


def test_copied_blocks_are_mocov3_and_mvp_on_dmc_and_tf():
    cb = K.copied_blocks(per_task_results())
    assert set(zip(cb["method"], cb["suite"])) == {(m, s) for m in ("MoCoV3", "MVP") for s in ("DMC", "TF")}
    assert cb.set_index(["method", "suite"])["n_values"].to_dict()[("MoCoV3", "DMC")] == 15


def test_best_or_second_claim_is_checked_against_the_values(built):
    cs, report = built
    claim = report[report["quantity"].str.startswith("best_or_second_benchmarks")].set_index("quantity")
    values = claim.loc["best_or_second_benchmarks"]
    assert values["printed"] == 11 and values["recomputed"] == 10 and values["status"] == "not_reproducible"
    c = next(c for c in cs if c.quantity == "best_or_second_benchmarks")
    assert c.candidates == {"printed values": 10, "per-task values": 10}
    marks = claim.loc["best_or_second_benchmarks, printed marks"]
    assert marks["matched"] == 11 and marks["status"] == "consistent_with_printed"
    assert "SPA LIBERO / 10 (mark)" in marks["finding"]  # the wrong mark the count leans on


def test_r3m_reach_cube_dropped_reproduces_the_printed_tf_and_mean_sr(report):
    vc1 = load_table("appx_vc1")
    r3m = vc1[vc1["method"] == "R3M-B"]
    assert K.malformed(r3m).sum() == 1
    dropped = K.drop_malformed(r3m)
    tf = M.benchmark_means(dropped).set_index("suite").loc["TF"]
    assert (round(tf["mean"], 2), round(tf["std"], 2)) == (56.18, 7.00)
    assert round(M.mean_success_rate(dropped, missing="drop")["R3M-B"], 2) == 54.37
    repaired = M.benchmark_means(r3m).set_index("suite").loc["TF"]  # 75..62 read as 75.62
    assert (round(repaired["mean"], 2), round(repaired["std"], 2)) == (60.76, 0.96)
    assert round(M.mean_success_rate(r3m)["R3M-B"], 2) == 54.39
    key = report.set_index(KEY)
    for q, cell in (("mean", "VC-1 / TF"), ("std", "VC-1 / TF"), ("mean_sr", "Mean S.R.")):
        row = key.loc[("tab:vitb-compare", q, "R3M-B", cell)]
        assert row["status"] == "reproduced_with_convention" and K.DROPPED in row["convention"]


def test_values_resting_on_unreproduced_printed_rows_are_only_consistent(report):
    rows = {("Sec. 5.2", "vc1_mean_sr_increase", "SPA"): "3.852",
            ("Sec. 5.2", "vc1_mean_sr", "SPA-B"): "73.969",
            ("tab:vitb-compare", "mean_sr", "SPA-B"): "73.969",
            ("tab:spa-mae-radio", "mean_sr", "SPA-B"): "73.969",
            ("tab:spa-mae-radio", "mean_sr", "RADIO"): "66.504"}
    for (table, q, m), per_task in rows.items():
        row = report[(report["table"] == table) & (report["quantity"] == q) & (report["method"] == m)].iloc[0]
        assert row["status"] == "consistent_with_printed", (table, q, m)
        assert f"the per-task data give {per_task}" in row["finding"], row["finding"]
    inc = report[report["quantity"] == "vc1_mean_sr_increase"].iloc[0]
    assert ("difference of the two printed values = 4.160, computed from numbers the statement itself"
            in inc["finding"])
    spa_l = report[(report["quantity"] == "vc1_mean_sr") & (report["method"] == "SPA")].iloc[0]
    assert spa_l["status"] == "reproduced"  # SPA-L's 77.82 from its per-task rows


def test_report_reproduces_the_bulk_and_flags_known_inconsistencies(report):
    assert set(report["status"]) <= set(STATUSES)
    key = report.set_index(KEY)["status"]
    # SPA's per-benchmark means all reproduce; MoCoV3's DMC (a copy of MVP's rows) does not
    spa = report[(report["table"] == MAIN) & (report["quantity"] == "mean") & (report["method"] == "SPA")]
    assert len(spa) == 13 and (spa["status"] == "reproduced").all()
    assert key[(MAIN, "mean", "MoCoV3", "VC-1 / DMC")] == "not_reproducible"
    assert key[(MAIN, "mean_rank", "InternViT-6B", "Mean Rank")] == "reproduced"
    # Franka Kitchen stds need runs = (seed, view) pairs, the default
    fk = report[(report["quantity"] == "std") & (report["cell"] == "Franka-Kitchen / Franka-Kitchen")]
    assert (fk["status"] == "reproduced").sum() == 8
    assert key[("tab:vitb-compare", "mean_sr", "Voltron-B", "Mean S.R.")] == "not_reproducible"
    assert key[("tab:dataset-ablation", "mean_sr", "ScanNet", "Mean S.R.")] == "not_reproducible"
    pose = report[report["quantity"].str.startswith("pose_")]
    assert len(pose) == 2 and (pose["status"] == "reproduced").all()
    assert (report["status"] == "reproduced").mean() > 0.8
    assert report.loc[report["status"] != "not_reproducible", "matched"].notna().all()
