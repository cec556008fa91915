"""Every bad parameter fails at once — before any folder is made — naming parameter, value, allowed."""
from __future__ import annotations

import pytest

from spa_lite.data import build_dataset, parse_mix, resolve_params
from spa_lite.data import render

OK = dict(family="objects", scenes=2, views=2, size=64, seed=0)

CASES = [
    (dict(family="kitchens"), r"family='kitchens'.*allowed.*'metaworld'.*'objects'.*'rooms'.*'tabletop'"),
    (dict(family=None), r"family=None"),
    (dict(size=100), r"size=100 is not a multiple of patch_size=8; allowed: \[64, 72"),
    (dict(size=56), r"size=56 is out of range; allowed: \[64, 224\]"),
    (dict(size=232), r"size=232 is out of range; allowed: \[64, 224\]"),
    (dict(size=96, patch_size=16), r"size=96.*multiple of patch_size=16.*allowed: \[64, 80, 96"),  # 96 ok
    (dict(views=0), r"views=0 is out of range; allowed: \[1, 8\]"),
    (dict(views=9), r"views=9 is out of range; allowed: \[1, 8\]"),
    (dict(views=2.0), r"views=2.0 must be an integer"),
    (dict(scenes=0), r"scenes=0 is out of range; allowed: \[1, inf\)"),
    (dict(frames=5, views=4, interval=2), r"frames=5 is too short.*allowed: frames >= .* = 7"),
    (dict(interval=0), r"interval=0 is out of range"),
    (dict(diversity="medium", family="tabletop"), r"diversity='medium'.*\['low', 'high'\]"),
    (dict(colour="red"), r"\['colour'\] not accepted by \['objects'\]; allowed: \['fovy'\]"),
    (dict(ceiling="yes", family="rooms"), r"ceiling='yes' must be a bool"),
    (dict(tasks=("drawer-open-v9",), family="metaworld"), r"tasks=\['drawer-open-v9'\].*allowed:.*'assembly-v3'"),
    (dict(family=None, mix="rooms:0.5,tabletop:0.6"), r"mix='rooms:0.5,tabletop:0.6' shares sum to 1.1; allowed: a sum of 1"),
    (dict(family=None, mix="rooms:0.5,kitchens:0.5"), r"unknown family 'kitchens'; allowed: \['metaworld'"),
    (dict(family=None, mix="rooms=0.5,tabletop=0.5"), r"mix='rooms=0.5,tabletop=0.5' is malformed"),
    (dict(family=None, mix="rooms:0.5,rooms:0.5"), r"family 'rooms' twice"),
    (dict(family=None, mix="rooms:1.5,tabletop:-0.5"), r"share of 'tabletop' is -0.5"),
    (dict(family="rooms", mix="rooms:1"), r"family='rooms' together with mix"),
    (dict(view_sampling="random"), r"view_sampling='random' is not allowed; choose one of \['interval', 'window'\]"),
    (dict(view_sampling="window", views=4, window=3), r"window=3 is out of range for views=4, frames=32; allowed: \[4, 32\]"),
    (dict(view_sampling="window", window=40, frames=32), r"frames=32 is too short for views=2 and window=40"),
    (dict(view_sampling="window", window=0), r"window=0 is out of range"),
    (dict(view_sampling="window", window=8.5), r"window=8.5 must be an integer"),
    (dict(window=9), r"window=9 is only used with view_sampling='window'"),
    (dict(view_sampling="window", interval=4), r"interval=4 is only used with view_sampling='interval'"),
]


@pytest.mark.parametrize("bad,msg", CASES, ids=[str(c[0]) for c in CASES])
def test_bad_parameter_fails_before_work(bad, msg, tmp_path, monkeypatch):
    if bad == dict(size=96, patch_size=16):  # a valid combination: the check is not just "size % 8"
        assert resolve_params(**(OK | bad))["size"] == 96
        bad = dict(size=88, patch_size=16)
        msg = r"size=88 is not a multiple of patch_size=16; allowed: \[64, 80, 96"
    monkeypatch.setattr(render, "check_gl", lambda: pytest.fail("validation must come before the GL check"))
    with pytest.raises(ValueError, match=msg):
        build_dataset(**(OK | bad), out=tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


def test_mix_accepts_exact_sums_within_tolerance():
    assert parse_mix({"rooms": 0.3333333, "tabletop": 0.3333333, "objects": 0.3333334}) is not None
    with pytest.raises(ValueError, match="sum"):
        parse_mix({"rooms": 0.333, "tabletop": 0.333, "objects": 0.333})


def test_no_gl_is_reported_with_the_fix(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    with pytest.raises(RuntimeError, match=r"MUJOCO_GL='no-such-backend'.*libegl1 libegl-mesa0 libgl1-mesa-dri"):
        build_dataset(**OK, out=tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


def test_default_view_sampling_keeps_existing_dataset_hashes():
    from spa_lite.data.store import params_hash

    p = resolve_params(**OK)
    assert "view_sampling" not in p and "window" not in p
    # hashes of datasets built before the option existed: their folders and caches stay valid
    assert params_hash(p) == "8f95f7b85d"
    assert params_hash(resolve_params(family="objects", scenes=12, views=4, size=64, seed=0)) == "85ad1dcb40"
    assert params_hash(resolve_params(**OK, view_sampling="interval")) == "8f95f7b85d"


def test_window_sampling_is_recorded_in_the_parameters():
    p = resolve_params(family="objects", scenes=4, views=6, size=64, view_sampling="window")
    assert (p["view_sampling"], p["window"], p["frames"], p["interval"]) == ("window", 9, 32, None)  # 90° of 32
    q = resolve_params(family="objects", scenes=4, views=6, size=64, view_sampling="window", window=12)
    from spa_lite.data.store import params_hash

    assert q["window"] == 12 and params_hash(p) != params_hash(q)


def test_window_sampler_draws_distinct_frames_inside_a_window_deterministically():
    import numpy as np

    from spa_lite.data.cameras import select_views_window

    starts = set()
    for seed in range(300):
        ids = select_views_window(np.random.default_rng(seed), frames=32, views=6, window=9)
        again = select_views_window(np.random.default_rng(seed), frames=32, views=6, window=9)
        assert np.array_equal(ids, again) and ids.dtype == np.int64
        assert len(set(ids.tolist())) == 6 and np.all(np.diff(ids) > 0)  # distinct, in trajectory order
        assert ids[0] >= 0 and ids[-1] <= 31 and ids[-1] - ids[0] <= 8  # inside one 9-frame window
        starts.add(int(ids[0]))
    assert starts >= set(range(0, 24))  # every start of a window (0..23) occurs
    spans = {int(np.ptp(select_views_window(np.random.default_rng(s), 32, 2, 9))) for s in range(300)}
    assert spans == set(range(1, 9))  # spacings are random, not a fixed interval


def test_window_sampled_dataset_builds_from_the_cli_and_the_function(tmp_path, monkeypatch):
    from spa_lite.data import load_dataset
    from spa_lite.data.__main__ import main

    monkeypatch.setenv("SPA_LITE_DATA", str(tmp_path))
    kw = dict(family="objects", scenes=2, views=3, size=64, seed=5, frames=16, view_sampling="window", window=5)
    path = build_dataset(**kw, progress=False)
    rc = main(["build", "--family", "objects", "--scenes", "2", "--views", "3", "--size", "64", "--seed", "5",
               "--frames", "16", "--view-sampling", "window", "--window", "5"])
    assert rc == 0 and sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == [path.name]  # same parameters
    ds = load_dataset(path)
    for i in range(len(ds)):
        v = ds[i]["view_ids"].numpy()
        assert len(set(v.tolist())) == 3 and v.max() - v.min() <= 4 and v.max() <= 15
    assert ds.manifest["params"]["view_sampling"] == "window"
    assert main(["build", "--family", "objects", "--view-sampling", "window", "--window", "2", "--views", "3"]) == 2
