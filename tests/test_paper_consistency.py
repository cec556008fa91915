"""The reproducibility report: status logic on hand-made checks, and known facts of the paper."""
import pytest

from spa_lite.paper.consistency import Check, consistency_report, decimals_of, evaluate, summary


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
                                                  "not_reproducible": 1}


def test_input_rounding_widens_tolerance_and_marks_compare_exactly():
    r = evaluate([Check("t", "g", "m", "x", 70.36, 2, {"rows": (70.343, 0.05)}, "rows"),
                  Check("t", "k", "m", "x", "best", None, {"v": "second"}, "v")])
    assert r["status"].tolist() == ["reproduced", "not_reproducible"]
    assert decimals_of("58.7±7.0") == 1 and decimals_of("80") == 0 and decimals_of("0.61") == 2


@pytest.fixture(scope="module")
def report():
    return consistency_report()


def test_report_reproduces_the_bulk_and_flags_known_inconsistencies(report):
    assert set(report["status"]) <= {"reproduced", "reproduced_with_convention", "not_reproducible"}
    key = report.set_index(["table", "quantity", "method", "cell"])["status"]
    main = "tab:main-comparison"
    # SPA's per-benchmark means all reproduce; MoCoV3's DMC (a copy of MVP's rows) does not
    spa = report[(report["table"] == main) & (report["quantity"] == "mean") & (report["method"] == "SPA")]
    assert len(spa) == 13 and (spa["status"] == "reproduced").all()
    assert key[(main, "mean", "MoCoV3", "VC-1 / DMC")] == "not_reproducible"
    assert key[(main, "mean_rank", "InternViT-6B", "Mean Rank")] == "reproduced"
    assert (report[(report["table"] == main) & (report["quantity"] == "mean_sr")]["status"]
            == "not_reproducible").all()
    # Franka Kitchen stds need runs = (seed, view) pairs, the default
    fk = report[(report["quantity"] == "std") & (report["cell"] == "Franka-Kitchen / Franka-Kitchen")]
    assert (fk["status"] == "reproduced").sum() == 8
    assert key[("tab:vitb-compare", "mean_sr", "Voltron-B", "Mean S.R.")] == "not_reproducible"
    pose = report[report["quantity"].str.startswith("pose_")]
    assert len(pose) == 2 and (pose["status"] == "reproduced").all()
    assert (report["status"] == "reproduced").mean() > 0.8
