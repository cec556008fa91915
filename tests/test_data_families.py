"""Each family has the statistics its docstring promises; the view rule of Appendix E.1."""
from __future__ import annotations

import numpy as np
import pytest

from spa_lite.data import CLASS_NAMES, build_dataset, load_dataset
from spa_lite.data.cameras import select_views
from spa_lite.data.families import FAMILIES, split_options


def _angle(Ra, Rb):
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_select_views_follows_appendix_e1():
    rng = np.random.default_rng(0)
    starts = set()
    for _ in range(400):
        ids = select_views(rng, frames=32, views=4, interval=3)
        assert ids.dtype == np.int64 and (np.diff(ids) == 3).all() and 0 <= ids[0] and ids[-1] < 32
        starts.add(int(ids[0]))
    assert starts == set(range(32 - 9))  # every admissible start frame occurs


@pytest.fixture(scope="module")
def family_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("fam")
    return {f: load_dataset(build_dataset(family=f, scenes=3, views=8, size=64, seed=11, out=root / f,
                                          progress=False, frames=32, interval=4))
            for f in FAMILIES}


EXPECTED = {"rooms": {"floor", "wall"}, "tabletop": {"table", "floor"}, "objects": {"object", "turntable"},
            "metaworld": {"robot", "table"}}


@pytest.mark.parametrize("family", list(FAMILIES))
def test_family_classes_and_depths(family, family_data):
    ds = family_data[family]
    classes = set()
    for s in ds:
        classes |= {CLASS_NAMES[c] for c in s["semantic"].unique().tolist()}
        d = s["depth"]
        assert (d > 0).float().mean() > 0.5  # most pixels see geometry
        assert float(d[d > 0].min()) > 0.05
        # every view has a proper rotation and the K of its size
        R = s["cam2world"][:, :3, :3].double()
        assert torch_allclose(R @ R.transpose(1, 2), np.eye(3)) and (np.linalg.det(R.numpy()) > 0.999).all()
        assert np.allclose(s["K"][:, 0, 2].numpy(), 32) and np.allclose(s["K"][:, 1, 2].numpy(), 32)
    assert EXPECTED[family] <= classes, classes
    if family == "rooms":  # room scale: far walls several metres away
        assert max(float(s["depth"].max()) for s in ds) > 3.0


def torch_allclose(a, b, atol=1e-5):
    return np.allclose(a.numpy(), np.broadcast_to(b, a.shape), atol=atol)


def test_objects_orbit_spreads_poses(family_data):
    """Pose-probe data: views of an object scene differ in rotation, elevation and distance."""
    for s in family_data["objects"]:
        T = s["cam2world"].double().numpy()
        centre = np.array([0.0, 0.0, 0.15])
        dist = np.linalg.norm(T[:, :3, 3] - centre, axis=1)
        elev = np.degrees(np.arcsin((T[:, 2, 3] - centre[2]) / dist))
        angles = [_angle(T[a, :3, :3], T[b, :3, :3]) for a in range(8) for b in range(a + 1, 8)]
        assert max(angles) > 90 and np.median(angles) > 30, angles
        assert 0.3 < dist.min() and dist.max() < 1.8 and dist.max() - dist.min() > 0.05
        assert 0 < elev.min() and elev.max() < 75
        # all cameras look at the object: the optical axis passes near the turntable centre
        to_c = centre - T[:, :3, 3]
        cos = np.einsum("vi,vi->v", T[:, :3, 2], to_c) / np.linalg.norm(to_c, axis=1)
        assert (cos > 0.95).all(), cos


def test_metaworld_cameras_see_the_table_from_outside(family_data):
    for s in family_data["metaworld"]:
        T = s["cam2world"].double().numpy()
        assert (T[:, 2, 3] > 0.3).all()  # above the table top (z = 0)
        assert (T[:, 2, 2] < 0).all()  # looking down
        assert (s["semantic"] == CLASS_NAMES.index("table")).float().mean() > 0.1


def test_family_options_are_routed_per_family():
    opts = split_options(["tabletop", "rooms"], {"diversity": "low", "ceiling": False, "fovy": 60.0})
    assert opts["tabletop"].diversity == "low" and opts["rooms"].ceiling is False
    assert opts["tabletop"].fovy == opts["rooms"].fovy == 60.0
