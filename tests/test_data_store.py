"""Determinism, reuse, resume after interruption, corrupt-file handling, splits, mixes, CLI."""
from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

import spa_lite.data.build as build_mod
from spa_lite.data import CLASS_NAMES, CorruptSampleError, allocate, build_dataset, load_dataset, parse_mix, verify
from spa_lite.data import store
from spa_lite.utils.io import read_json

KEYS = ("rgb", "depth", "semantic", "K", "cam2world", "view_ids")


def _arrays(path):
    return [{k: s[k].numpy().tobytes() for k in KEYS} | {"id": s["scene_id"]} for s in load_dataset(path)]


def test_same_seed_same_bytes_all_families(tmp_path):
    mix = "rooms:0.25,tabletop:0.25,objects:0.25,metaworld:0.25"
    a = build_dataset(scenes=4, views=2, size=64, seed=5, mix=mix, out=tmp_path / "a", progress=False)
    b = build_dataset(scenes=4, views=2, size=64, seed=5, mix=mix, out=tmp_path / "b", progress=False)
    c = build_dataset(scenes=4, views=2, size=64, seed=6, mix=mix, out=tmp_path / "c", progress=False)
    xa, xb, xc = _arrays(a), _arrays(b), _arrays(c)
    sha = lambda p: [read_json(f)["sha256"] for f in sorted((p / "samples").glob("*.json"))]
    assert sha(a) == sha(b) != sha(c)  # even the files are byte-identical
    assert [x["id"] for x in xa] == ["rooms-00000", "tabletop-00000", "objects-00000", "metaworld-00000"]
    assert xa == xb
    for sa, sc in zip(xa, xc):  # another seed gives other scenes in every family
        assert sa["rgb"] != sc["rgb"] and sa["cam2world"] != sc["cam2world"]
    # a family's scene i is the same inside a mix and alone (independent seed streams)
    alone = build_dataset(family="objects", scenes=1, views=2, size=64, seed=5, out=tmp_path / "o",
                          progress=False)
    assert _arrays(alone)[0] == xa[2]


def test_sample_dict_contract_and_batching(tmp_path):
    path = build_dataset(family="tabletop", scenes=3, views=3, size=72, seed=0, out=tmp_path / "t",
                         progress=False, diversity="low")
    ds = load_dataset(path)
    s = ds[0]
    assert s["rgb"].shape == (3, 3, 72, 72) and s["rgb"].dtype == torch.float32
    assert 0 <= s["rgb"].min() and s["rgb"].max() <= 1
    assert s["depth"].shape == (3, 72, 72) and s["depth"].dtype == torch.float32 and (s["depth"] >= 0).all()
    assert s["semantic"].dtype == torch.int64 and int(s["semantic"].max()) < len(CLASS_NAMES)
    assert {CLASS_NAMES[i] for i in s["semantic"].unique().tolist()} >= {"table"}
    assert s["K"].shape == (3, 3, 3) and s["cam2world"].shape == (3, 4, 4)
    assert s["family"] == "tabletop" and s["scene_id"] == "tabletop-00000"
    ids = s["view_ids"]
    assert ids.dtype == torch.int64 and (torch.diff(ids) == 2).all()  # tabletop interval 2 (App. E.1)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=2)))
    assert batch["rgb"].shape == (2, 3, 3, 72, 72) and batch["cam2world"].shape == (2, 3, 4, 4)
    # splits: val = last max(1, round(10 %)) scenes of each family
    assert [x["scene_id"] for x in load_dataset(path, split="val")] == ["tabletop-00002"]
    assert len(load_dataset(path, split="train")) == 2
    with pytest.raises(ValueError, match="split"):
        load_dataset(path, split="test")


def test_low_diversity_shares_the_lab(tmp_path):
    low = load_dataset(build_dataset(family="tabletop", scenes=2, views=1, size=64, seed=0,
                                     out=tmp_path / "low", progress=False, diversity="low"))
    high = load_dataset(build_dataset(family="tabletop", scenes=2, views=1, size=64, seed=0,
                                      out=tmp_path / "high", progress=False, diversity="high"))
    tables = lambda ds: [tuple(read_json(ds.path / "samples" / f"{s['name']}.json")["scene"]["table_size"])
                         for s in ds.samples]
    assert len(set(tables(low))) == 1 and len(set(tables(high))) == 2


def test_rebuild_is_skipped_and_other_params_refused(tmp_path, monkeypatch):
    out = tmp_path / "d"
    build_dataset(family="objects", scenes=2, views=2, size=64, seed=0, out=out, progress=False)
    monkeypatch.setattr(build_mod, "render_scene", lambda *a: pytest.fail("re-rendered a complete build"))
    assert build_dataset(family="objects", scenes=2, views=2, size=64, seed=0, out=out, progress=False) == out
    with pytest.raises(ValueError, match="other parameters"):
        build_dataset(family="objects", scenes=3, views=2, size=64, seed=0, out=out, progress=False)


def test_interrupted_build_resumes(tmp_path, monkeypatch):
    out = tmp_path / "d"
    real_write, calls = store.write_sample, []

    def dying_write(folder, name, arrays, meta):
        if len(calls) == 2:
            raise KeyboardInterrupt  # the build is killed after two samples
        calls.append(name)
        real_write(folder, name, arrays, meta)

    monkeypatch.setattr(store, "write_sample", dying_write)
    with pytest.raises(KeyboardInterrupt):
        build_dataset(family="objects", scenes=4, views=2, size=64, seed=1, out=out, progress=False)
    monkeypatch.setattr(store, "write_sample", real_write)
    with pytest.raises(CorruptSampleError, match="unfinished"):
        load_dataset(out)
    assert sorted(verify(out)["ok"]) == sorted(calls)
    rendered = []
    real_render = build_mod.render_scene
    monkeypatch.setattr(build_mod, "render_scene", lambda p, j: rendered.append(j["scene_id"]) or real_render(p, j))
    build_dataset(family="objects", scenes=4, views=2, size=64, seed=1, out=out, progress=False)
    assert rendered == ["objects-00002", "objects-00003"]  # only the missing scenes
    fresh = build_dataset(family="objects", scenes=4, views=2, size=64, seed=1, out=tmp_path / "fresh",
                          progress=False)
    assert _arrays(out) == _arrays(fresh)


def test_corrupt_sample_is_refused_then_repaired(tmp_path):
    out = build_dataset(family="objects", scenes=3, views=2, size=64, seed=2, out=tmp_path / "d", progress=False)
    before = _arrays(out)
    f = out / "samples" / "objects-00001-00.npz"
    blob = f.read_bytes()
    f.write_bytes(blob[: len(blob) // 2])  # truncated (a partial write)
    with pytest.raises(CorruptSampleError, match="missing or partial"):
        load_dataset(out)
    assert verify(out)["corrupt"] == ["objects-00001-00"]
    build_dataset(family="objects", scenes=3, views=2, size=64, seed=2, out=out, progress=False)
    assert _arrays(out) == before
    # same size, altered bytes: found by the checksum when served
    blob = bytearray(f.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    f.write_bytes(bytes(blob))
    ds = load_dataset(out)
    ds[0]
    with pytest.raises(CorruptSampleError, match="sha256"):
        ds[1]
    build_dataset(family="objects", scenes=3, views=2, size=64, seed=2, out=out, progress=False)
    assert _arrays(out) == before


def test_parse_mix_and_largest_remainder():
    assert parse_mix("rooms:0.5, tabletop:0.5") == {"rooms": 0.5, "tabletop": 0.5}
    assert allocate(parse_mix("rooms:0.5,tabletop:0.3,objects:0.2"), 7) == {"rooms": 4, "tabletop": 2, "objects": 1}
    assert allocate({"rooms": 1 / 3, "tabletop": 1 / 3, "objects": 1 / 3}, 10) == {"rooms": 4, "tabletop": 3, "objects": 3}
    rng = np.random.default_rng(0)
    for _ in range(200):
        w = 0.1 + 0.7 * rng.dirichlet(np.ones(3))  # every share ≥ 0.1: no family starves
        n = int(rng.integers(10, 500))
        c = allocate(dict(zip(["rooms", "tabletop", "objects"], w)), n)
        assert sum(c.values()) == n
        assert all(abs(c[f] - wf * n) < 1 for f, wf in zip(["rooms", "tabletop", "objects"], w))
    with pytest.raises(ValueError, match="too few"):
        allocate({"rooms": 0.9, "tabletop": 0.1}, 4)  # tabletop would get no scene


def test_cli_build_info_and_bad_parameter(tmp_path):
    out = tmp_path / "cli"
    run = lambda *a: subprocess.run([sys.executable, "-m", "spa_lite.data", *a], capture_output=True, text=True)
    r = run("build", "--family", "objects", "--scenes", "1", "--views", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    r = run("info", str(out))
    assert r.returncode == 0 and "ok=1 missing=0 corrupt=0" in r.stdout
    # another process, same parameters: the same arrays
    same = build_dataset(family="objects", scenes=1, views=2, size=64, seed=0, out=tmp_path / "same", progress=False)
    assert _arrays(out) == _arrays(same)
    f = next((out / "samples").glob("*.npz"))
    f.write_bytes(f.read_bytes()[:100])
    r = run("info", str(out))
    assert r.returncode == 1 and "corrupt=1" in r.stdout
    r = run("build", "--family", "kitchens", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "family='kitchens'" in r.stderr and "rooms" in r.stderr
    assert not (tmp_path / "x").exists()


def test_metaworld_scene_does_not_depend_on_env_reuse(tmp_path, monkeypatch):
    """Cached Meta-World envs: scene 1 is the same whether its env was used before or is fresh."""
    from spa_lite.data import metaworld_scenes

    kw = dict(family="metaworld", scenes=2, views=2, size=64, seed=4, progress=False, tasks=("hammer-v3",))
    reused = _arrays(build_dataset(**kw, out=tmp_path / "reused"))
    real = metaworld_scenes.make_scene

    def fresh_env_each_time(*a):
        metaworld_scenes.release()
        return real(*a)

    fam = build_mod.FAMILIES["metaworld"]
    monkeypatch.setitem(build_mod.FAMILIES, "metaworld", dataclasses.replace(fam, make_scene=fresh_env_each_time))
    fresh = _arrays(build_dataset(**kw, out=tmp_path / "fresh"))
    assert reused == fresh and reused[0]["rgb"] != reused[1]["rgb"]
