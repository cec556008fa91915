"""The paired design: every encoder (and the state ceiling, and every image size) sees the same
demonstrations and the same evaluation episodes; the comparison's files say so."""
import json
import os

import numpy as np
import pandas as pd
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from spa_lite.embodied.compare import (CEILING, comparison_configs, comparison_table, difference_table,  # noqa: E402
                                       load_comparison, run_comparison)
from spa_lite.embodied.resolution import resolution_configs, resolution_table, run_resolution  # noqa: E402
from spa_lite.embodied.stats import UNIT, paired_episodes  # noqa: E402

# smallest run that still has expert successes (the reach expert succeeds in 36-55 steps) and a pixel policy
TINY = dict(tasks="reach", demos=1, episodes=1, seeds=[100, 200], epochs=1, horizon=60,
            workers=1, size=32)


def _pairs(out, method):
    return {p.name: json.loads(p.read_text()) for p in sorted((out / method / "pairs").glob("*.json"))}


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    root = tmp_path_factory.mktemp("cmp")
    cmp = run_comparison(["random:tiny", "control:pixels8"], root / "out", budget="smoke",
                         demo_root=root / "demos", progress=False, n_boot=200, **TINY)
    return root, cmp


def test_every_encoder_and_the_ceiling_see_the_same_demos_and_episodes(comparison):
    root, cmp = comparison
    out = root / "out"
    methods = ["random-tiny", "control-pixels8", CEILING]
    assert sorted(set(cmp.episodes["method"])) == sorted(methods)
    pairs = {m: _pairs(out, m) for m in methods}
    ref = pairs["random-tiny"]
    for m in methods[1:]:
        assert pairs[m].keys() == ref.keys()
        for k in ref:
            assert pairs[m][k]["demo_seeds"] == ref[k]["demo_seeds"]  # the same expert demonstrations
            a = [e["episode_seed"] for e in pairs[m][k]["episodes"]]
            assert a == [e["episode_seed"] for e in ref[k]["episodes"]]
            # the same initial state (object and goal positions) for every episode, bit for bit
            np.testing.assert_array_equal([e["obs0"] for e in pairs[m][k]["episodes"]],
                                          [e["obs0"] for e in ref[k]["episodes"]])
    # ... while the encoders really differ (different features of the same demos)
    feats = sorted((root / "demos").glob("*/features_*.pt"))
    assert len(feats) == 2
    units = {m: set(map(tuple, cmp.episodes.loc[cmp.episodes["method"] == m, UNIT].to_numpy())) for m in methods}
    assert all(u == units["random-tiny"] for u in units.values()) and len(units["random-tiny"]) == 2
    assert cmp.summary["paired_design"]["same_demo_seeds"] and cmp.summary["paired_design"]["same_episode_seeds"]
    assert len(paired_episodes(cmp.episodes, "random-tiny", CEILING)) == 2


def test_the_comparison_reports_intervals_differences_ceiling_and_power(comparison):
    root, cmp = comparison
    s = json.loads((root / "out" / "result.json").read_text())
    assert s["pixel_methods"] == ["random-tiny", "control-pixels8"] and s["ceiling"] == CEILING
    assert s["score_rule"] == "last epoch" and s["budget"]["label"].startswith("smoke+")
    assert s["budget"]["trials"] == 2 and "2 trials per task" in s["power"]["line"]
    assert len(s["differences"]) == 1 and "verdict" in s["differences"][0]
    assert set(s["gap_to_ceiling"]) == set(s["pixel_methods"])
    for m, d in s["methods"].items():
        assert d["mean"]["lo"] <= d["mean"]["estimate"] <= d["mean"]["hi"]
        assert d["kind"] == ("ceiling" if m == CEILING else "pixels")
    tab = comparison_table(s)
    assert tab.index[-1].startswith("state ceiling") and (tab["score"] == "last epoch").all()
    assert list(tab["seeds x episodes"]) == ["2 x 1"] * 3
    assert len(difference_table(s)) == 1
    again = load_comparison(root / "out")  # the files round-trip
    assert again.summary["methods"].keys() == s["methods"].keys() and len(again.episodes) == 6
    res = pd.read_csv(root / "out" / "results.csv")
    assert set(res["method"]) == set(s["methods"])


def test_image_sizes_are_compared_on_the_same_episodes(tmp_path):
    kw = {k: v for k, v in TINY.items() if k not in ("size",)}
    s = run_resolution(["random:tiny"], tmp_path / "res", sizes=[32, 48], budget="smoke",
                       demo_root=tmp_path / "demos", progress=False, n_boot=200, **{**kw, "seeds": [100]})
    eps = pd.read_csv(tmp_path / "res" / "episodes.csv")
    assert set(eps["size"]) == {32, 48}
    p = paired_episodes(eps, "random-tiny@48px", "random-tiny@32px")
    assert len(p) == 1
    r32 = json.loads((tmp_path / "res" / "random-tiny@32px" / "result.json").read_text())
    r48 = json.loads((tmp_path / "res" / "random-tiny@48px" / "result.json").read_text())
    assert r32["demo_seeds"] == r48["demo_seeds"] and r32["params"]["size"] == 32 and r48["params"]["size"] == 48
    assert s["choice"]["size"] in (32, 48) and "smallest size" in s["choice"]["rule"]
    tab = resolution_table(s)
    assert list(tab.columns) == ["32px", "48px", "score"] and "pooled: minus 32px" in tab.index


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="encoders="):
        comparison_configs("random:tiny")
    with pytest.raises(ValueError, match="obs_mode='state'"):
        comparison_configs(["random:tiny"], obs_mode="state")
    with pytest.raises(ValueError, match="repeat"):
        comparison_configs(["runs/a/run", "other/a"])  # both would be named "a"
    with pytest.raises(ValueError, match="ceiling="):
        comparison_configs(["random:tiny"], ceiling="yes")
    with pytest.raises(ValueError, match="sizes="):
        resolution_configs(["random:tiny"], sizes=[64])
    with pytest.raises(ValueError, match="size=60 must be a multiple"):
        resolution_configs(["random:tiny"], sizes=[60, 64])
    with pytest.raises(ValueError, match="size=96"):
        resolution_configs(["random:tiny"], size=96)
