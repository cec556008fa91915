"""The dense instrument's budget curve (issue 26, item 7): random init − snapshot per step and probe-set size."""
import json

import numpy as np
import pandas as pd
import pytest

from spa_lite.probe import budget_curve as B


def _row(folder, name, task, angle, fit="ok"):
    d = folder / f"{name.replace(':', '_')}__{task}__dpt"
    d.mkdir(parents=True)
    json.dump({"row": name, "task": task, "head": "dpt", "params": {"control": None}, "fit": {"fit": fit}},
              open(d / "result.json", "w"))
    n = len(angle)
    pd.DataFrame({"row": name, "image": np.arange(n), "scene_id": [f"s{i // 2:03d}" for i in range(n)],
                  "angle_deg": angle}).to_csv(d / "images.csv", index=False)


@pytest.fixture
def root(tmp_path):
    rng = np.random.default_rng(0)
    for folder, n in (("dense", 40), ("dense_1000", 200)):
        base = 33.0 + rng.normal(0, 3, n)  # random init's per-image error
        f = tmp_path / folder
        _row(f, "random:tiny", "normals", base)
        _row(f, "zoo:sup-depth-2k", "normals", base - 0.5 + rng.normal(0, 1.5, n))  # a small gain
        _row(f, "zoo:sup-depth-5k", "normals", base - 6.0 + rng.normal(0, 1.5, n))  # a large gain
        _row(f, "zoo:spa-tiny-5k", "normals", base + np.resize([1.5, -1.5], n))  # none: ±1.5 within each scene
        _row(f, "zoo:mae-tiny-5k", "normals", base + 4.0 + rng.normal(0, 1.5, n), fit="failed")
        _row(f, "someone:else", "normals", base - 9.0)  # not a zoo snapshot: not on the curve
        _row(f, "random:tiny:1", "normals", base + np.resize([0.5, -0.5], n))  # another seed, no difference
    return tmp_path


def test_release_names_parse_to_recipe_and_steps():
    assert B.parse_release("zoo:spa-tiny-2k") == ("spa-tiny", 2000)
    assert B.parse_release("zoo:sup-depth-5k") == ("sup-depth", 5000)
    assert B.parse_release("zoo:spa-tiny-maeinit-2k") is None  # not a curve recipe
    assert B.parse_release("random:tiny") is None and B.parse_release("zoo:spa-tiny") is None
    assert B.parse_release("random:tiny:2") == ("random", 0)  # another random seed: the floor at step 0


def test_curve_is_random_minus_snapshot_with_holm_per_probe_set(root):
    df = B.curve_frame(root, n_boot=500)
    assert set(df["folder"]) == {"dense", "dense_1000"} and "someone:else" not in set(df["label"])
    big = df[df["folder"] == "dense_1000"].set_index(["recipe", "steps"])
    assert big.loc[("sup-depth", 5000), "better_by"] == pytest.approx(6.0, abs=0.4)  # sign: > 0 is better
    assert big.loc[("mae-tiny", 5000), "better_by"] == pytest.approx(-4.0, abs=0.4)
    assert (df["lo"] <= df["better_by"]).all() and (df["better_by"] <= df["hi"]).all()
    # a failed fit takes no part in the correction; Holm counts the others of its own probe set only
    assert big.loc[("mae-tiny", 5000), "failed_fit"] and pd.isna(big.loc[("mae-tiny", 5000), "p_holm"])
    assert (df.groupby("folder")["holm_m"].first() == 4).all()
    floor = big.loc[("random-1", 0)]
    assert floor["label"].startswith("random init, seed 1") and floor["better_by"] == pytest.approx(0.0, abs=1e-9)
    seen = B.first_seen(df).set_index(["folder", "recipe"])["first_seen"]
    # the small gain at 2k steps is seen on 5x the scenes only: more scenes, an earlier budget
    assert seen[("dense_1000", "sup-depth")] == 2000 and seen[("dense", "sup-depth")] == 5000
    assert np.isnan(seen[("dense_1000", "spa-tiny")])
    assert np.isnan(seen[("dense_1000", "mae-tiny")])  # worse than random is never "seen"
    fig = B.plot_curve(df)
    assert fig.axes[0].get_xlabel().startswith("pre-training steps") and "random init" in fig.axes[0].get_ylabel()


def test_a_folder_without_random_init_or_snapshots_is_refused(tmp_path):
    _row(tmp_path / "dense", "zoo:spa-tiny-5k", "normals", np.ones(8))
    with pytest.raises(ValueError, match="random init and zoo snapshots"):
        B.curve_frame(tmp_path)


def test_the_cli_writes_the_csv_and_figure_and_refuses_an_empty_root(root, tmp_path, capsys):
    assert B.main([str(root), "--csv", str(tmp_path / "c.csv"), "--figure", str(tmp_path / "fig")]) == 0
    assert len(pd.read_csv(tmp_path / "c.csv")) == 10 and (tmp_path / "fig.png").is_file()
    assert "first_seen" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    assert B.main([str(tmp_path / "empty")]) == 2 and "no dense probe folder" in capsys.readouterr().err
