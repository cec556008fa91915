"""Real posed RGB-D folders (issue 31): ScanNet's exported frames and nerfstudio's transforms.json read into
the kit's samples. A generated dataset exported to both layouts loads back with its poses and intrinsics
exact and its depth within the PNG's millimetre; the cross-view depth check holds on the loaded folder; a
mix of a generated family and a folder builds with its shares recorded; SPA pre-trains from a folder; the
conventions (OpenGL axes, ScanNet's colour / depth sizes, its -inf poses) are checked on hand-made
folders, and every bad folder is named."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from spa_lite.data import build_dataset
from spa_lite.data.checks import view_agreement
from spa_lite.data.folders import GL_TO_CV, export_dataset, read_scenes, square_crop_resize
from spa_lite.data.store import SampleDataset


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("folders")
    data = build_dataset(family="rooms", scenes=3, views=3, size=64, seed=0, out=root / "rooms", progress=False)
    return root, data


@pytest.fixture(scope="module")
def exported(generated):
    root, data = generated
    return {fmt: export_dataset(data, root / f"export_{fmt}", fmt, progress=False) for fmt in ("scannet", "nerfstudio")}


def _ingest(kind, folder, out, **kw):
    return build_dataset(family=f"{kind}:{folder}", scenes=3, views=3, size=64, seed=0, interval=1, out=out,
                         progress=False, **kw)


@pytest.mark.parametrize("kind", ["scannet", "nerfstudio"])
def test_export_then_load_back_exact_poses_and_intrinsics(generated, exported, tmp_path, kind):
    _, data = generated
    back = _ingest(kind, exported[kind], tmp_path / "back")
    a, b = SampleDataset(data), SampleDataset(back)
    assert len(a) == len(b)
    for i in range(len(a)):
        x, y = a.raw(i), b.raw(i)
        assert np.array_equal(x["cam2world"], y["cam2world"])  # written with repr: exact
        assert np.array_equal(x["K"], y["K"])  # the pixel-centre shift undone exactly
        valid = x["depth"] > 0
        assert np.array_equal(valid, y["depth"] > 0)
        assert np.abs(x["depth"] - y["depth"]).max() <= 0.0005 + 1e-6  # uint16 millimetres
        if kind == "nerfstudio":
            assert np.array_equal(x["rgb"], y["rgb"])  # PNG: lossless
        else:
            assert np.abs(x["rgb"].astype(int) - y["rgb"].astype(int)).mean() < 6  # JPEG q95
            assert np.array_equal(x["semantic"], y["semantic"])  # label-filt
    man = json.loads((back / "manifest.json").read_text())
    src = man["params"]["sources"][kind]
    assert src["dir"] == str(exported[kind].resolve()) and src["skipped_poses"] == 0 and len(src["fingerprint"]) == 16


@pytest.mark.parametrize("kind", ["scannet", "nerfstudio"])
def test_cross_view_depth_agrees_on_the_loaded_folder(exported, tmp_path, kind):
    ds = SampleDataset(_ingest(kind, exported[kind], tmp_path / "back"))
    fractions = [view_agreement(ds[i], 0, 1)[0] for i in range(len(ds))]
    assert min(fractions) > 0.9, fractions  # view A's depth, projected into B, is B's depth


def test_a_mix_of_a_generated_family_and_a_folder_records_its_shares(exported, tmp_path):
    out = build_dataset(mix=f"objects:0.5,scannet:{exported['scannet']}:0.5", scenes=4, views=2, size=64, seed=0,
                        interval=1, out=tmp_path / "mix", progress=False)
    p = json.loads((out / "manifest.json").read_text())["params"]
    assert p["mix"] == {"objects": 0.5, "scannet": 0.5} and p["allocation"] == {"objects": 2, "scannet": 2}
    assert p["sources"]["scannet"]["dir"] == str(exported["scannet"].resolve())
    assert p["sources"]["scannet"]["scenes"] == ["rooms-00000", "rooms-00001"]  # the folder's first two
    fams = {s["family"] for s in SampleDataset(out).samples}
    assert fams == {"objects", "scannet"}
    with pytest.raises(ValueError, match="names two scannet folders"):
        build_dataset(mix=f"scannet:{exported['scannet']}:0.5,scannet:{exported['scannet']}:0.5", scenes=2, views=2,
                      out=tmp_path / "twice", progress=False)


def test_spa_pretrains_from_an_exported_nerfstudio_folder(exported, tmp_path):
    from spa_lite.pretrain import run

    data = _ingest("nerfstudio", exported["nerfstudio"], tmp_path / "ns")
    out = run("spa", "tiny", data=data, out=tmp_path / "spa", steps=2, batch_size=1, progress=False, grid_x=8, grid_y=8,
              grid_z=4, rays_per_view=32, n_samples=8, n_importance=4, bounds_mode="cameras")
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) >= 3 and "loss" in rows[0]
    stats = json.loads((out / "config.json").read_text())["model"]["depth_stats"]
    assert set(stats) == {"nerfstudio"}  # the folder is a family: its own near / far depth


def test_the_pose_probe_takes_a_folder_with_any_family(exported, tmp_path):
    from spa_lite.probe import ProbeConfig, run_probe

    data = _ingest("nerfstudio", exported["nerfstudio"], tmp_path / "ns")
    with pytest.raises(ValueError, match="holds 'nerfstudio' scenes"):
        run_probe("random:tiny", data, tmp_path / "p", seeds=1, cfg=ProbeConfig(epochs=1), protocol="paper",
                  n_boot=100, progress=False)
    res = run_probe("random:tiny", data, tmp_path / "p", seeds=1, cfg=ProbeConfig(epochs=1), protocol="paper",
                    n_boot=100, progress=False, any_family=True)
    assert res["params"]["data_family"] == "nerfstudio"


# ----------------------------------------------------------------------------- the layouts' conventions
def _scannet_scene(root, n=4, color=(1296, 968), depth=(640, 480), seed=0):
    """A ScanNet scene by its real layout and sizes: a camera moving along x in front of a wall 2 m away."""
    rng = np.random.default_rng(seed)
    d = root / "scene0000_00"
    for sub in ("color", "depth", "pose", "intrinsic"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    kd = np.array([[577.6, 0, 319.5, 0], [0, 577.6, 239.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    kc = kd.copy()
    kc[0] *= color[0] / depth[0]
    kc[1] *= color[1] / depth[1]
    np.savetxt(d / "intrinsic" / "intrinsic_depth.txt", kd)
    np.savetxt(d / "intrinsic" / "intrinsic_color.txt", kc)
    for i in range(n):
        Image.fromarray(rng.integers(0, 255, (color[1], color[0], 3), dtype=np.uint8)).save(d / "color" / f"{i}.jpg")
        Image.fromarray(np.full((depth[1], depth[0]), 2000, np.uint16)).save(d / "depth" / f"{i}.png")
        pose = np.eye(4)
        pose[0, 3] = 0.1 * i
        np.savetxt(d / "pose" / f"{i}.txt", pose)
    return d, kd


def test_scannet_colour_onto_depth_square_crop_and_skipped_inf_poses(tmp_path):
    d, kd = _scannet_scene(tmp_path / "scannet", n=5)
    np.savetxt(d / "pose" / "3.txt", np.full((4, 4), -np.inf))  # ScanNet's lost tracking
    (scene,) = read_scenes("scannet", tmp_path / "scannet")
    assert len(scene.frames) == 4 and scene.skipped == 1
    out = build_dataset(family=f"scannet:{tmp_path / 'scannet'}", scenes=1, views=2, size=64, interval=1,
                        out=tmp_path / "ds", progress=False)
    z = SampleDataset(out).raw(0)
    # the depth frame's K (OpenCV → +0.5), the centre 480 x 480 crop, scaled to 64 px
    want, _ = square_crop_resize(np.array([[577.6, 0, 320.0], [0, 577.6, 240.0], [0, 0, 1]]), 640, 480, 64)
    assert np.allclose(z["K"][0], want) and np.allclose(want[0, 2], 32.0) and np.allclose(want[1, 2], 32.0)
    assert z["rgb"].shape == (2, 3, 64, 64) and np.allclose(z["depth"], 2.0)
    man = json.loads((out / "manifest.json").read_text())
    assert man["params"]["sources"]["scannet"]["skipped_poses"] == 1


def test_nerfstudio_opengl_axes_become_opencv(tmp_path):
    """A camera at the origin looking down -z in OpenGL axes looks down +z in the kit's (OpenCV) axes."""
    d = tmp_path / "ns"
    (d / "images").mkdir(parents=True)
    (d / "depth").mkdir()
    frames = []
    for i in range(2):
        Image.fromarray(np.zeros((64, 64, 3), np.uint8)).save(d / "images" / f"{i}.png")
        Image.fromarray(np.full((64, 64), 1500, np.uint16)).save(d / "depth" / f"{i}.png")
        gl = np.eye(4)
        gl[0, 3] = 0.2 * i
        frames.append({"file_path": f"images/{i}.png", "depth_file_path": f"depth/{i}.png",
                       "transform_matrix": gl.tolist()})
    (d / "transforms.json").write_text(json.dumps({"fl_x": 50.0, "fl_y": 50.0, "cx": 32.0, "cy": 32.0, "w": 64, "h": 64,
                                                   "frames": frames}))
    (scene,) = read_scenes("nerfstudio", d)
    c2w = scene.frames[0].cam2world
    assert np.allclose(c2w, GL_TO_CV) and np.allclose(c2w[:3, 2], [0, 0, -1])  # OpenCV's +z (forward) is GL's -z
    z = SampleDataset(build_dataset(family=f"nerfstudio:{d}", scenes=1, views=2, size=64, interval=1,
                                    out=tmp_path / "ds", progress=False)).raw(0)
    assert np.allclose(z["depth"], 1.5)  # depth_unit_scale_factor defaults to 1e-3 (millimetres)


# ----------------------------------------------------------------------------- bad folders, named
def _fresh(exported, tmp_path, kind):
    dst = tmp_path / kind
    shutil.copytree(exported[kind], dst)
    return dst


def test_bad_scannet_folders_are_named(exported, tmp_path):
    base = _fresh(exported, tmp_path, "scannet")
    scene = base / "rooms-00000"
    cases = []
    f = next((scene / "color").glob("*.jpg"))
    f.unlink()  # a missing frame: counts differ
    cases.append((base, r"rooms-00000': 2 color frames but 3 poses"))
    for case, expect in cases:
        with pytest.raises(ValueError, match=expect):
            build_dataset(family=f"scannet:{case}", scenes=3, views=2, interval=1, out=tmp_path / "x", progress=False)
    shutil.rmtree(base)
    base = _fresh(exported, tmp_path, "scannet")
    (base / "rooms-00001" / "intrinsic" / "intrinsic_depth.txt").unlink()
    with pytest.raises(ValueError, match=r"intrinsic '.*rooms-00001/intrinsic/intrinsic_depth.txt' is missing"):
        build_dataset(family=f"scannet:{base}", scenes=3, views=2, interval=1, out=tmp_path / "x", progress=False)
    shutil.rmtree(base)
    base = _fresh(exported, tmp_path, "scannet")
    pose = next((base / "rooms-00002" / "pose").glob("*.txt"))
    m = np.loadtxt(pose)
    m[:3, :3] *= 1.1  # scaled: not a rotation
    np.savetxt(pose, m)
    with pytest.raises(ValueError, match=rf"pose '.*{pose.name}': the pose is not a rigid transform"):
        build_dataset(family=f"scannet:{base}", scenes=3, views=2, interval=1, out=tmp_path / "x", progress=False)
    shutil.rmtree(base)
    base = _fresh(exported, tmp_path, "scannet")
    jpg = sorted((base / "rooms-00000" / "color").glob("*.jpg"))[0]
    jpg.write_bytes(b"not a jpeg")
    with pytest.raises(ValueError, match=rf"image '.*{jpg.name}' cannot be read"):
        build_dataset(family=f"scannet:{base}", scenes=3, views=3, interval=1, out=tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()  # refused before anything is written
    with pytest.raises(ValueError, match=r"gives scannet 5 scenes but .* holds 3"):
        build_dataset(family=f"scannet:{base}", scenes=5, views=2, interval=1, out=tmp_path / "x", progress=False)
    with pytest.raises(ValueError, match=r"has 3 valid frames, too few for views=3 at interval=10"):
        build_dataset(family=f"scannet:{base}", scenes=3, views=3, out=tmp_path / "x", progress=False)
    with pytest.raises(ValueError, match=r"scannet='.*nowhere' is not a folder"):
        build_dataset(family=f"scannet:{tmp_path / 'nowhere'}", scenes=1, out=tmp_path / "x", progress=False)


def test_bad_nerfstudio_folders_are_named(exported, tmp_path):
    base = _fresh(exported, tmp_path, "nerfstudio")
    tf = base / "rooms-00000" / "transforms.json"
    meta = json.loads(tf.read_text())
    del meta["fl_x"]
    tf.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"frames\[0\]: intrinsic \['fl_x'\] missing"):
        build_dataset(family=f"nerfstudio:{base}", scenes=3, views=2, interval=1, out=tmp_path / "x", progress=False)
    meta["fl_x"] = 10.0
    (base / "rooms-00000" / meta["frames"][1]["depth_file_path"]).unlink()
    tf.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"frames\[1\]: depth_file_path '.*' is missing"):
        build_dataset(family=f"nerfstudio:{base}", scenes=3, views=2, interval=1, out=tmp_path / "x", progress=False)
    tf.write_text("{broken")
    with pytest.raises(ValueError, match=r"transforms.json' is not valid JSON"):
        build_dataset(family=f"nerfstudio:{base}", scenes=3, views=2, interval=1, out=tmp_path / "x", progress=False)
    with pytest.raises(ValueError, match="family='pointclouds' is not allowed"):
        build_dataset(family="pointclouds", scenes=1, out=tmp_path / "x", progress=False)


def test_the_dataset_ablation_names_a_folder_mix(exported):
    from spa_lite import ablations

    mix = f"objects:0.5,nerfstudio:{exported['nerfstudio']}:0.5"
    plans = ablations.plan("dataset", 2, 4, 2, 64, mixes={"objects+capture": mix}, baselines=False)
    extra = [p for p in plans if p["point"].name == "objects+capture"]
    assert len(extra) == 1 and extra[0]["data"]["mix"] == mix
    with pytest.raises(ValueError, match="adds rows to ablation='dataset'"):
        ablations.plan("loss", 2, 4, 2, 64, mixes={"x": mix})
    with pytest.raises(ValueError, match="allowed: a new row name"):
        ablations.plan("dataset", 2, 4, 2, 64, mixes={"rooms": mix})


def test_per_frame_intrinsics_export_to_nerfstudio_and_are_refused_by_scannet(exported, tmp_path):
    """A folder whose frames have their own intrinsics: nerfstudio keeps them per frame; ScanNet, with one
    intrinsic per scene, refuses before writing anything."""
    src = _fresh(exported, tmp_path, "nerfstudio")
    for tf in src.glob("*/transforms.json"):
        meta = json.loads(tf.read_text())
        meta["frames"][1]["fl_x"] = meta["fl_x"] * 1.25  # one frame zoomed
        tf.write_text(json.dumps(meta))
    data = _ingest("nerfstudio", src, tmp_path / "ds")
    with pytest.raises(ValueError, match=r"format='scannet' holds one intrinsic per scene, but scene 'nerfstudio-00000'"):
        export_dataset(data, tmp_path / "to_scannet", "scannet", progress=False)
    assert not (tmp_path / "to_scannet").exists()
    back = _ingest("nerfstudio", export_dataset(data, tmp_path / "to_ns", "nerfstudio", progress=False), tmp_path / "back")
    a, b = SampleDataset(data), SampleDataset(back)
    for i in range(len(a)):
        assert np.array_equal(a.raw(i)["K"], b.raw(i)["K"])
    assert not np.array_equal(a.raw(0)["K"][0], a.raw(0)["K"][1])  # the frames do differ
