"""Build (or reuse, or resume) a dataset folder: validation, seeding, the render loop.

Seeding: scene ``i`` of family ``F`` draws from
``numpy.random.SeedSequence(seed, spawn_key=(key(F), i))`` — so scenes and families are
independent streams, and scene ``i`` of ``rooms`` is the same scene in a ``rooms``-only
dataset and in any mix with the same seed and parameters. The scene's stream is split
in two: one for the scene and its trajectory, one for the choice of views.

Per scene, one MuJoCo model and one renderer render the union of the frames its samples
use (App. E.1 view rule, :func:`spa_lite.data.cameras.select_views`), then close.
"""
from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from spa_lite.data import folders, render, store
from spa_lite.data.cameras import intrinsics, select_views, select_views_window
from spa_lite.data.families import FAMILIES, split_options
from spa_lite.data.mix import allocate, parse_mix
from spa_lite.utils.validate import check_choice, check_range
from spa_lite.utils.paths import REPO_ROOT

GENERATOR_VERSION = 1  # bump when scene generation changes: new hash, new folder
SIZE_RANGE = (64, 224)
VIEWS_RANGE = (1, 8)
DEFAULT_FRAMES = 32
VIEW_SAMPLINGS = ("interval", "window")  # App. E.1's fixed interval; distinct random frames in a window


def check_family(name: str, param: str = "family") -> str:
    """A generated family's name or a real folder (``scannet:<dir>``, ``nerfstudio:<dir>``), else ValueError."""
    if folders.is_source(str(name)):
        folders.parse_source(str(name))
        return name
    return check_choice(param, name, sorted(FAMILIES) + [f"{k}:<dir>" for k in folders.FOLDER_KINDS])


def data_root() -> Path:
    """``$SPA_LITE_DATA`` or the repository's ``data/`` folder (independent of the cwd)."""
    env = os.environ.get("SPA_LITE_DATA")
    return Path(env) if env else REPO_ROOT / "data"


def resolve_params(family=None, scenes=8, views=4, size=64, seed=0, mix=None, frames=None,
                   interval=None, samples_per_scene=1, patch_size=8, view_sampling="interval", window=None,
                   **family_options) -> dict:
    """Validate every parameter (no work done) and return the full, JSON-able parameter set.

    ``view_sampling="interval"`` (default, App. E.1) leaves the parameter set exactly as it was
    before the option existed, so existing datasets keep their hash and folder;
    ``"window"`` adds ``view_sampling`` and ``window`` (frames; default ``frames // 4 + 1``,
    a nominal quarter of the trajectory) and records ``interval`` as None.
    """
    if mix is not None:
        if family not in (None, "mix"):
            raise ValueError(f"family={family!r} together with mix={mix!r}; allowed: one of them")
        shares = parse_mix(mix)
    elif folders.is_source(str(family)):
        shares = parse_mix({family: 1.0})
    else:
        check_choice("family", family, sorted(FAMILIES) + [f"{k}:<dir>" for k in folders.FOLDER_KINDS])
        shares = {family: 1.0}
    # real folders (spa_lite.data.folders): their kind names the family, their folder is described
    # (read and checked now, before any work) under params["sources"]
    sources: dict[str, dict] = {}
    for name in [n for n in shares if folders.is_source(n)]:
        kind, root = folders.parse_source(name)
        _SCENES.pop((kind, str(root)), None)  # read afresh here; the build then reuses this read
        sources[kind] = {**folders.describe(kind, root, _folder_scenes(kind, str(root))),
                         "semantic": folders.semantic_note(kind)}
        shares = {(kind if k == name else k): v for k, v in shares.items()}
    generated = [f for f in shares if f not in sources]
    check_range("scenes", scenes, 1, integer=True)
    check_range("views", views, *VIEWS_RANGE, integer=True)
    check_range("patch_size", patch_size, 1, 64, integer=True)
    check_range("size", size, *SIZE_RANGE, integer=True)
    if size % patch_size:
        raise ValueError(f"size={size} is not a multiple of patch_size={patch_size}; allowed: "
                         f"{[s for s in range(SIZE_RANGE[0], SIZE_RANGE[1] + 1) if s % patch_size == 0]}")
    check_range("seed", seed, 0, 2**63 - 1, integer=True)
    check_range("samples_per_scene", samples_per_scene, 1, 64, integer=True)
    fams = list(shares)
    check_choice("view_sampling", view_sampling, VIEW_SAMPLINGS)
    intervals = None
    if view_sampling == "interval":
        if window is not None:
            raise ValueError(f"window={window!r} is only used with view_sampling='window'; allowed: None "
                             f"with view_sampling='interval'")
        intervals = {}
        for f in fams:
            iv = (folders.INTERVALS[f] if f in sources else FAMILIES[f].interval) if interval is None else interval
            check_range("interval", iv, 1, 64, integer=True)
            intervals[f] = iv
        need = (views - 1) * max([intervals[f] for f in generated] or [1]) + 1
    else:
        if interval is not None:
            raise ValueError(f"interval={interval!r} is only used with view_sampling='interval'; allowed: None "
                             f"with view_sampling='window' (the window's size is `window`)")
        if window is not None:
            check_range("window", window, 1, 4096, integer=True)
        need = views if window is None else window
    if frames is None:
        frames = max(DEFAULT_FRAMES, need)
    check_range("frames", frames, 1, 4096, integer=True)
    if frames < need:
        rule = (f"at interval={max(intervals.values())}; allowed: frames >= (views - 1) * interval + 1 = {need}"
                if intervals is not None else f"and window={window}; allowed: frames >= {need}")
        raise ValueError(f"frames={frames} is too short for views={views} {rule}")
    if view_sampling == "window":
        window = max(views, frames // 4 + 1) if window is None else window
        if not views <= window <= frames:
            raise ValueError(f"window={window} is out of range for views={views}, frames={frames}; allowed: "
                             f"[{views}, {frames}] (views distinct frames inside the window)")
    options = split_options(generated, family_options) if generated else {}
    if sources and family_options and not generated:
        raise ValueError(f"family option(s) {sorted(family_options)} apply to generated families only; "
                         f"{sorted(sources)} are folders")
    alloc = allocate(shares, scenes)
    for kind, src in sources.items():  # the first alloc[kind] scenes of the folder, each long enough
        if alloc[kind] > len(src["scenes"]):
            raise ValueError(f"scenes={scenes} gives {kind} {alloc[kind]} scenes but {src['dir']} holds "
                             f"{len(src['scenes'])}; allowed: at most {len(src['scenes'])} {kind} scenes")
        src["scenes"], src["frames"] = src["scenes"][:alloc[kind]], src["frames"][:alloc[kind]]
        need_f = (views - 1) * intervals[kind] + 1 if intervals is not None else max(views, window or views)
        short = [(n, k) for n, k in zip(src["scenes"], src["frames"]) if k < need_f]
        if short:
            rule = f"interval={intervals[kind]}" if intervals is not None else f"window={window}"
            raise ValueError(f"{kind} scene {short[0][0]!r} of {src['dir']} has {short[0][1]} valid frames, too few "
                             f"for views={views} at {rule}; allowed: a scene of at least {need_f} frames, a smaller "
                             f"interval or fewer views")
    name = (family if not folders.is_source(str(family)) else folders.parse_source(family)[0]) if mix is None else "mix"
    params = {
        "generator_version": GENERATOR_VERSION, "name": name,
        "mix": shares, "scenes": scenes, "allocation": alloc, "views": views, "size": size,
        "seed": seed, "frames": frames, "interval": intervals, "samples_per_scene": samples_per_scene,
        "patch_size": patch_size, "options": {f: dataclasses.asdict(o) for f, o in options.items()},
    }
    if sources:  # only then: a generated dataset keeps its hash
        params["sources"] = sources
    if view_sampling != "interval":  # only then: the default keeps every existing dataset's hash
        params.update(view_sampling=view_sampling, window=window)
    return params


def scene_jobs(params: dict) -> list[dict]:
    """One job per scene: family, index, id and the names of its samples (dataset order)."""
    jobs = []
    for fam, n in params["allocation"].items():
        for i in range(n):
            sid = f"{fam}-{i:05d}"
            jobs.append({"family": fam, "index": i, "scene_id": sid,
                         "samples": [f"{sid}-{k:02d}" for k in range(params["samples_per_scene"])]})
    return jobs


def read_folder_scene(params: dict, job: dict) -> list[tuple[str, dict, dict]]:
    """One scene of a real folder (:mod:`spa_lite.data.folders`): its samples' views chosen by the same
    rule as the generated families' over its frames, decoded and resized once → [(name, arrays, meta)]."""
    kind = job["family"]
    src = params["sources"][kind]
    scene, picks = _folder_picks(params, job)
    n, size = len(scene.frames), params["size"]
    ids = sorted({int(t) for p in picks for t in p})
    loaded = dict(zip(ids, folders.load_frames([scene.frames[t] for t in ids], size)))
    out = []
    for name, pick in zip(job["samples"], picks):
        fr = [loaded[int(t)] for t in pick]
        arrays = {"rgb": np.ascontiguousarray(np.stack([f["rgb"] for f in fr]).transpose(0, 3, 1, 2)),
                  "depth": np.stack([f["depth"] for f in fr]).astype(np.float32),
                  "semantic": np.stack([f["semantic"] for f in fr]).astype(np.uint8),
                  "K": np.stack([f["K"] for f in fr]).astype(np.float64),
                  "cam2world": np.stack([scene.frames[int(t)].cam2world for t in pick]).astype(np.float64),
                  "view_ids": np.asarray(pick, dtype=np.int64)}
        out.append((name, arrays, {"family": kind, "scene_id": job["scene_id"], "view_ids": [int(t) for t in pick],
                                   "scene": {"source": kind, "dir": src["dir"], "name": scene.scene_id, "frames": n,
                                             "files": [str(scene.frames[int(t)].rgb) for t in pick]}}))
    return out


def _folder_picks(params: dict, job: dict) -> tuple:
    """The folder scene of ``job`` and its samples' frame ids (the generated families' view rules)."""
    kind = job["family"]
    scene = _folder_scenes(kind, params["sources"][kind]["dir"])[job["index"]]
    ss = np.random.SeedSequence(params["seed"], spawn_key=(folders.KEYS[kind], job["index"]))
    _, view_ss = ss.spawn(2)
    view_rng = np.random.default_rng(view_ss)
    n, views = len(scene.frames), params["views"]
    if params.get("view_sampling", "interval") == "window":
        window = min(params["window"], n)
        picks = [select_views_window(view_rng, n, views, window) for _ in job["samples"]]
    else:
        picks = [select_views(view_rng, n, views, params["interval"][kind]) for _ in job["samples"]]
    return scene, picks


def check_folder_frames(params: dict, jobs: list[dict]) -> None:
    """Every folder frame the build will read opens as an image (header only): before any file is written."""
    for job in jobs:
        if job["family"] not in params.get("sources", {}):
            continue
        scene, picks = _folder_picks(params, job)
        for t in sorted({int(t) for p in picks for t in p}):
            fr = scene.frames[t]
            for path in (fr.rgb, fr.depth, fr.label):
                if path is not None:
                    folders.image_size(path)


_SCENES: dict[tuple[str, str], list] = {}


def _folder_scenes(kind: str, root: str) -> list:
    """The folder's scenes, read once per build (the same order as params["sources"][kind]["scenes"])."""
    key = (kind, root)
    if key not in _SCENES:
        _SCENES[key] = folders.read_scenes(kind, Path(root))
    return _SCENES[key]


def render_scene(params: dict, job: dict) -> list[tuple[str, dict, dict]]:
    """Generate one scene and render its samples → [(name, arrays, meta)]."""
    if job["family"] in params.get("sources", {}):
        return read_folder_scene(params, job)
    fam = FAMILIES[job["family"]]
    ss = np.random.SeedSequence(params["seed"], spawn_key=(fam.key, job["index"]))
    scene_ss, view_ss = ss.spawn(2)
    opts = fam.options(**params["options"][job["family"]])
    frames, views, size = params["frames"], params["views"], params["size"]
    view_rng = np.random.default_rng(view_ss)
    if params.get("view_sampling", "interval") == "window":
        picks = [select_views_window(view_rng, frames, views, params["window"]) for _ in job["samples"]]
    else:
        picks = [select_views(view_rng, frames, views, params["interval"][job["family"]])
                 for _ in job["samples"]]
    scene = fam.make_scene(np.random.default_rng(scene_ss), frames, opts)
    try:
        K = intrinsics(scene.fovy, size)
        rendered = {}
        args = (scene.model, scene.data, scene.geom_class, size, scene.fovy, scene.camera)
        vr = render.cached_renderer(*args) if scene.persistent else render.ViewRenderer(*args)
        try:
            for t in sorted({int(t) for p in picks for t in p}):
                rendered[t] = vr.render(scene.cam2world[t])
        finally:
            if not scene.persistent:
                vr.close()
    finally:
        scene.close()
    out = []
    for name, ids in zip(job["samples"], picks):
        rgb, depth, sem = (np.stack([rendered[int(t)][k] for t in ids]) for k in range(3))
        arrays = {"rgb": np.ascontiguousarray(rgb.transpose(0, 3, 1, 2)),  # [V, 3, H, W] uint8
                  "depth": depth.astype(np.float32),  # [V, H, W]
                  "semantic": sem.astype(np.uint8),  # [V, H, W]
                  "K": np.repeat(K[None], views, axis=0),  # [V, 3, 3]
                  "cam2world": scene.cam2world[ids],  # [V, 4, 4]
                  "view_ids": ids.astype(np.int64)}
        out.append((name, arrays, {"family": job["family"], "scene_id": job["scene_id"],
                                   "view_ids": ids.tolist(), "scene": scene.meta}))
    return out


def build_dataset(family: str | None = None, scenes: int = 8, views: int = 4, size: int = 64,
                  seed: int = 0, out=None, mix=None, *, frames: int | None = None,
                  interval: int | None = None, samples_per_scene: int = 1, patch_size: int = 8,
                  view_sampling: str = "interval", window: int | None = None,
                  progress: bool = True, **family_options) -> Path:
    """Build the dataset (or reuse / resume / repair it) and return its folder.

    Parameters are validated before any work. ``out=None`` → ``data/<family|mix>_<hash>``.
    ``view_sampling``: ``"interval"`` (App. E.1: random start, then every ``interval``-th frame)
    or ``"window"`` (``views`` distinct random frames inside ``window`` consecutive frames; see
    :func:`spa_lite.data.cameras.select_views_window`).
    A folder holding a complete build with the same parameters is returned as is (after a
    checksum pass), an unfinished one is resumed; one holding other parameters, or a non-empty
    folder that is not a dataset (no ``manifest.json``, e.g. a run folder), is refused.
    """
    params = resolve_params(family, scenes, views, size, seed, mix, frames, interval,
                            samples_per_scene, patch_size, view_sampling, window, **family_options)
    h = store.params_hash(params)
    path = Path(out) if out is not None else data_root() / f"{params['name']}_{h}"
    man = store.check_out_folder(path, h)  # refuses another dataset's folder or one that is not a dataset
    if any(f not in params.get("sources", {}) for f in params["allocation"]):
        render.check_gl()
    jobs = scene_jobs(params)
    check_folder_frames(params, jobs)  # an unreadable frame of a real folder fails here, nothing written
    samples_dir = path / "samples"
    status = {}
    if samples_dir.exists():
        status = {n: store.sample_status(samples_dir, n) for j in jobs for n in j["samples"]}
    todo = [j for j in jobs if any(status.get(n) != "ok" for n in j["samples"])]
    if man is not None and man.get("complete") and not todo:
        return path
    manifest = {"format_version": store.FORMAT_VERSION, "params": params, "params_hash": h,
                "allocation": params["allocation"], "complete": False,
                "samples": [{"name": n, "family": j["family"], "scene_id": j["scene_id"]}
                            for j in jobs for n in j["samples"]]}
    store.write_manifest(path, manifest)
    from spa_lite.utils.progress import progress as tqdm

    t0, n_views = time.perf_counter(), 0
    bar = tqdm(todo, desc=f"build {path.name}", unit="scene", disable=not progress)
    try:
        for job in bar:
            for name, arrays, meta in render_scene(params, job):
                store.write_sample(samples_dir, name, arrays, meta)
                n_views += params["views"]
            bar.set_postfix(views_per_s=f"{n_views / max(1e-9, time.perf_counter() - t0):.1f}")
    finally:
        bar.close()
        render.release_cached()  # before the envs whose models they draw
        _SCENES.clear()
        for fam in params["allocation"]:
            if fam in FAMILIES and FAMILIES[fam].release is not None:
                FAMILIES[fam].release()
    from spa_lite.utils.env import environment_info

    manifest.update(complete=True, environment=environment_info())
    store.write_manifest(path, manifest)
    return path


def load_dataset(path, split: str | None = None) -> store.SampleDataset:
    """The torch Dataset of a built folder; ``split`` in {None, "train", "val"}.

    ``val`` holds, per family, the last max(1, round(10 %)) scenes (none for a family
    with a single scene); ``train`` the others. A missing, partial or altered sample
    raises :class:`spa_lite.data.store.CorruptSampleError` (a ``ValueError``).
    """
    return store.SampleDataset(path, split)
