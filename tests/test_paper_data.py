"""The paper's tables as data: the extraction reproduces the committed CSVs; row counts,
method/task/seed sets and value ranges per scale; real aggregates that must reproduce."""
import numpy as np
import pandas as pd
import pytest

from spa_lite.paper import extract, metrics as M
from spa_lite.paper.latex import parse_cell, rows, table_body
from spa_lite.paper.tables import (MAIN_BENCHMARKS, MAIN_METHODS, PAPER_DIR, TABLE_NAMES, VITB_METHODS,
                                   load_table, per_task_results)

ROWS = {"main_comparison": 150, "vitb_compare": 40, "dataset_ablation": 50, "mr_loss": 40,
        "camera_pose": 20, "spa_mae_radio": 20, "real_world": 40, "abl_neural_rendering": 4,
        "appx_rl": 60, "grasp_accuracy": 5, "dataset_summary": 66, "appx_vc1": 20 * 3 * 14,
        "appx_fk": 5 * 2 * 3 * 9, "appx_mw": 48 * 3 * 9, "appx_rlbench": 71 * 9,
        "appx_libero": 4 * 10 * 3 * 10, "appx_libero90": 90 * 3 * 10}


@pytest.fixture(scope="module")
def extracted():
    return extract.extract_all()


def test_extraction_reproduces_committed_csvs(extracted, tmp_path):
    assert set(extracted) == {f"{n}.csv" for n in TABLE_NAMES if n != "text_claims"}
    for name, df in extracted.items():
        df.to_csv(tmp_path / name, index=False)
        assert (tmp_path / name).read_text() == (PAPER_DIR / name).read_text(), name


@pytest.mark.parametrize("name,n", sorted(ROWS.items()))
def test_row_counts(name, n):
    assert len(load_table(name)) == n


def test_readme_lists_every_file_and_its_source_table():
    readme = (PAPER_DIR / "README.md").read_text()
    for name, (_, label) in extract.TABLES.items():
        assert name in readme and label in readme, name


def test_per_task_sets_of_methods_tasks_seeds():
    vc1 = load_table("appx_vc1")
    assert set(vc1["method"]) == set(MAIN_METHODS) | set(VITB_METHODS) | {"RADIO", "E-RADIO"}
    assert vc1.groupby("suite")["task"].nunique().to_dict() == {"AD": 2, "MW": 5, "DMC": 5, "TF": 2}
    for name in ("appx_vc1", "appx_fk", "appx_mw", "appx_libero", "appx_libero90"):
        assert set(load_table(name)["seed"].dropna()) == {100, 200, 300}, name
    assert load_table("appx_rlbench")["seed"].isna().all()
    assert set(load_table("appx_fk")["view"]) == {"Left", "Right"}
    no6b = set(MAIN_METHODS) - {"InternViT-6B"}
    for name in ("appx_fk", "appx_mw", "appx_rlbench"):
        assert set(load_table(name)["method"]) == no6b, name
    rl = load_table("appx_rlbench")
    assert rl.groupby("suite")["task"].nunique().to_dict() == {"Group 1": 35, "Group 2": 36}
    lib = load_table("appx_libero")
    assert sorted(lib["suite"].unique()) == ["10", "Goal", "Object", "Spatial"]
    long = per_task_results()
    assert long[["benchmark", "suite", "task"]].drop_duplicates().shape[0] == 268
    assert (long.groupby("method").size() == long.groupby("method").size().iloc[0]).all()


def test_value_ranges_and_scales():
    for name in ("appx_vc1", "appx_fk", "appx_mw", "appx_rlbench", "appx_libero", "appx_libero90"):
        v = load_table(name)["value"]
        assert v.notna().all() and v.between(0, 100).all(), name
    vc1 = load_table("appx_vc1")
    thousand = vc1[vc1["scale"] == "0-1000"]
    assert set(thousand["method"]) == {"MAE", "R3M-B"} and set(thousand["suite"]) == {"DMC"}
    raw = thousand["value_raw"].astype(float)
    assert np.allclose(thousand["value"], raw / 10) and (raw > 100).all()
    lib = load_table("appx_libero")
    assert set(lib["scale"]) == {"0-1"} and np.allclose(lib["value"], lib["value_raw"].astype(float) * 100)
    # success counts: 20 LIBERO rollouts → multiples of 5 %; 20 MW rollouts → multiples of 5
    assert np.allclose(lib["value"] % 5, 0)
    assert np.allclose(load_table("appx_mw")["value"] % 5, 0)


def test_typos_are_recorded_with_raw_values():
    vc1 = load_table("appx_vc1")
    r3m = vc1[(vc1["method"] == "R3M-B") & (vc1["seed"] == 200) & (vc1["task"] == "Reach Cube")].iloc[0]
    assert r3m["value_raw"] == "75..62" and r3m["value"] == pytest.approx(75.62) and "malformed" in r3m["note"]
    mae = vc1[(vc1["method"] == "MAE") & (vc1["seed"] == 200) & (vc1["task"] == "Cheetah Run")].iloc[0]
    assert mae["value"] == pytest.approx(49.22) and mae["scale"] == "0-100" and "0-1000 block" in mae["note"]
    main = load_table("main_comparison")
    spa_mw = main[(main["method"] == "SPA") & (main["suite"] == "Meta-World")].iloc[0]
    assert spa_mw["std"] == pytest.approx(1.7) and spa_mw["mark"] == "second"
    assert (main["status"] == "OOM").sum() == 4  # InternViT-6B: RLBench x2, Meta-World, Franka Kitchen


def test_latex_cell_parser():
    c = parse_cell(r"\textbf{60.0$\pm$4.0}")
    assert (c.mean, c.std, c.mark, c.status) == (60.0, 4.0, "best", "ok")
    assert parse_cell(r"\underline{80.1}").mark == "second"
    assert parse_cell("OOM").status == "OOM"
    assert parse_cell("abc").status == "malformed" and parse_cell("abc").mean is None
    r = rows(r"a & \makecell{Relo-\\cate} \\ \midrule 1 & {2 & 3} \\")
    assert r == [["a", r"\makecell{Relo-\\cate}"], ["1", "{2 & 3}"]]
    with pytest.raises(ValueError, match="label='tab:nope'"):
        table_body("", "tab:nope")


def test_main_comparison_spa_means_reproduce_from_appendix():
    """SPA's 13 per-benchmark means and stds in tab:main-comparison, from the per-task tables."""
    long = per_task_results()
    bm = M.benchmark_means(long).set_index(["method", "benchmark", "suite"])
    main = load_table("main_comparison").set_index(["method", "benchmark", "suite"])
    for b, s in MAIN_BENCHMARKS:
        p = main.loc[("SPA", b, s)]
        r = bm.loc[("SPA", b, s)]
        assert abs(r["mean"] - p["value"]) <= 0.05 + 1e-9, (b, s)
        if not pd.isna(p["std"]):
            assert abs(r["std"] - p["std"]) <= 0.05 + 1e-9, (b, s)


def test_mean_rank_and_vitb_aggregates_reproduce():
    long = per_task_results()
    mr = M.mean_rank(long, tie="min", missing="zero")
    assert mr["InternViT-6B"] == pytest.approx(7.57, abs=0.005)
    assert mr["MAE"] == pytest.approx(4.07, abs=0.005)
    vc1 = load_table("appx_vc1")
    sr = M.mean_success_rate(vc1[vc1["method"].isin(VITB_METHODS)])
    assert sr["MAE-B"] == pytest.approx(71.63, abs=0.005) and sr["STP-B"] == pytest.approx(71.92, abs=0.005)
    # the SPA-L VC-1 mean quoted in Sec. 5.2 (77.82)
    assert M.mean_success_rate(vc1[vc1["method"] == "SPA"])["SPA"] == pytest.approx(77.82, abs=0.005)
