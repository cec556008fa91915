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
    (dict(scenes=0), r"scenes=0 is out of range; allowed: \[1, inf\]"),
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
