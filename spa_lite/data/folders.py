"""Real posed RGB-D folders as scene sources: ScanNet's exported frames and nerfstudio's ``transforms.json``.

A folder source is a dataset family whose scenes are read, not generated (``scannet:<dir>``,
``nerfstudio:<dir>``, in ``--family`` or in a ``--mix`` beside the generated families). Each scene is a list
of posed frames; a sample's views are chosen by the same rules as the generated families' (App. E.1's
interval, or a window) over the scene's frame indices, and written as the same ``.npz`` samples, so every
tool that takes a dataset folder (pre-training, the probes, the tour) takes a real capture too. The frames
are decoded by a thread pool and resized once, when the dataset is built (the samples are the cache).

Layouts
-------
ScanNet (SensReader's export), one folder per scene (or the folder itself is one scene)::

    <scene>/color/<i>.jpg               RGB (1296x968 in ScanNet; any size)
    <scene>/depth/<i>.png               uint16 depth in millimetres (640x480)
    <scene>/pose/<i>.txt                4x4 camera-to-world, OpenCV axes; ScanNet's -inf poses are skipped, counted
    <scene>/intrinsic/intrinsic_color.txt, intrinsic_depth.txt   4x4 (OpenCV: pixel centres at integers)
    <scene>/label-filt/<i>.png          optional labels (their own ids, not the kit's CLASS_NAMES)

Colour is resized onto the depth frame with its intrinsics rescaled. ``scenes.txt`` (one scene per line)
picks and orders the scenes if present; else every sub-folder with a ``pose/`` folder, sorted.

nerfstudio: ``<scene>/transforms.json`` with ``frames[i].file_path``, ``depth_file_path`` and
``transform_matrix`` (camera-to-world, OpenGL axes: x right, y up, z back), intrinsics shared (top level) or
per frame (``fl_x, fl_y, cx, cy, w, h``), and ``depth_unit_scale_factor`` (metres per depth unit; 1e-3 for
millimetre PNGs, nerfstudio's default).

Conventions, checked: OpenGL → OpenCV by flipping the camera's y and z axes; depth in metres; invalid depth
(0, NaN, inf) is 0 (the kit's "no depth") and never interpolated (nearest resizing); a pose must be a rigid
transform (orthonormal rotation, det +1, last row 0 0 0 1); the kit's intrinsics put pixel centres at
integer + 0.5, so ScanNet's (OpenCV) principal point moves by +0.5 on read and -0.5 on write. Frames are
centre-cropped to a square and resized to the dataset's size. A bad folder fails naming the file and field.
"""
from __future__ import annotations

import hashlib
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FOLDER_KINDS = ("scannet", "nerfstudio")
KEYS = {"scannet": 101, "nerfstudio": 102}  # stable ids in the seed tree (generated families use 1-4)
# default frame interval between a sample's views: ScanNet's frames are 30 Hz video (SPA samples sparsely);
# a nerfstudio capture keeps only its chosen frames
INTERVALS = {"scannet": 10, "nerfstudio": 1}
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])
POSE_TOL = 1e-4
DECODE_WORKERS = 4


@dataclass(frozen=True)
class Frame:
    rgb: Path
    depth: Path
    cam2world: np.ndarray  # [4, 4] OpenCV axes
    K_depth: np.ndarray  # [3, 3] the kit's convention (pixel centres at +0.5), at the depth image's size
    K_color: np.ndarray  # [3, 3] same, at the colour image's size
    depth_scale: float  # metres per stored unit
    label: Path | None = None


@dataclass(frozen=True)
class FolderScene:
    kind: str
    scene_id: str
    root: Path
    frames: tuple[Frame, ...]
    skipped: int  # frames dropped for an invalid (-inf / NaN) pose


def parse_source(text: str) -> tuple[str, Path]:
    """``"scannet:/data/scannet"`` → ("scannet", Path); the folder must exist."""
    kind, sep, rest = str(text).partition(":")
    if kind not in FOLDER_KINDS or not sep or not rest:
        raise ValueError(f"source={text!r} is not a folder source; allowed: {[k + ':<dir>' for k in FOLDER_KINDS]}")
    p = Path(rest).expanduser()
    if not p.is_dir():
        raise ValueError(f"{kind}={rest!r} is not a folder")
    return kind, p.resolve()


def is_source(name: str) -> bool:
    return str(name).partition(":")[0] in FOLDER_KINDS and ":" in str(name)


# ----------------------------------------------------------------------------- small readers
def _matrix(path: Path, field: str) -> np.ndarray:
    try:
        m = np.loadtxt(path, dtype=np.float64)
    except (OSError, ValueError) as e:
        raise ValueError(f"{field} {str(path)!r} cannot be read as a 4x4 matrix: {e}") from None
    if m.shape != (4, 4):
        raise ValueError(f"{field} {str(path)!r} holds a {m.shape} matrix; allowed: 4x4")
    return m


def check_pose(m: np.ndarray, where: str) -> None:
    """A rigid camera-to-world transform, else ValueError naming ``where``."""
    r = m[:3, :3]
    err = float(np.abs(r.T @ r - np.eye(3)).max())
    if err > POSE_TOL or abs(np.linalg.det(r) - 1.0) > POSE_TOL or not np.allclose(m[3], [0, 0, 0, 1], atol=POSE_TOL):
        raise ValueError(f"{where}: the pose is not a rigid transform (|RᵀR - I| = {err:.2e}, det = "
                         f"{np.linalg.det(r):.4f}, last row {m[3].tolist()}); allowed: an orthonormal rotation with "
                         f"det +1 and last row 0 0 0 1 (tolerance {POSE_TOL})")


def image_size(path: Path) -> tuple[int, int]:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return im.size  # (w, h)
    except Exception as e:
        raise ValueError(f"image {str(path)!r} cannot be read: {e}") from None


def read_rgb(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """uint8 [H, W, 3]; resized (bilinear) to ``size`` = (w, h) when given."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            im = im.convert("RGB")
            if size is not None and im.size != tuple(size):
                im = im.resize(tuple(size), Image.BILINEAR)
            return np.asarray(im, dtype=np.uint8).copy()
    except ValueError:
        raise
    except Exception as e:
        raise ValueError(f"rgb {str(path)!r} cannot be read: {e}") from None


def read_depth(path: Path, scale: float) -> np.ndarray:
    """float32 metres [H, W]; invalid (0, NaN, inf, negative) → 0."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            raw = np.asarray(im)
    except Exception as e:
        raise ValueError(f"depth {str(path)!r} cannot be read: {e}") from None
    if raw.ndim != 2:
        raise ValueError(f"depth {str(path)!r} has shape {raw.shape}; allowed: a single-channel image")
    d = raw.astype(np.float64) * scale
    d[~np.isfinite(d) | (d <= 0)] = 0.0
    return d.astype(np.float32)


def read_label(path: Path) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as im:
            lab = np.asarray(im).astype(np.int64)
    except Exception as e:
        raise ValueError(f"label {str(path)!r} cannot be read: {e}") from None
    return np.clip(lab, 0, 255).astype(np.uint8)


def _k3(m4: np.ndarray, shift: float) -> np.ndarray:
    k = m4[:3, :3].astype(np.float64).copy()
    k[0, 2] += shift
    k[1, 2] += shift
    return k


# ----------------------------------------------------------------------------- ScanNet
def _frame_ids(folder: Path, suffix: str) -> list[str]:
    return sorted((p.stem for p in folder.glob(f"*{suffix}")), key=lambda s: (len(s), s))


def scannet_scene_dirs(root: Path) -> list[Path]:
    if (root / "pose").is_dir():
        return [root]
    listed = root / "scenes.txt"
    if listed.is_file():
        names = [n.strip() for n in listed.read_text().splitlines() if n.strip()]
        missing = [n for n in names if not (root / n / "pose").is_dir()]
        if missing:
            raise ValueError(f"scenes.txt {str(listed)!r} lists {missing[:4]} without a pose/ folder")
        return [root / n for n in names]
    dirs = sorted(p for p in root.iterdir() if (p / "pose").is_dir())
    if not dirs:
        raise ValueError(f"scannet={str(root)!r} holds no scene (a folder with color/, depth/, pose/, intrinsic/)")
    return dirs


def read_scannet_scene(d: Path) -> FolderScene:
    for sub in ("color", "depth", "pose", "intrinsic"):
        if not (d / sub).is_dir():
            raise ValueError(f"scannet scene {str(d)!r} has no {sub}/ folder")
    intr = {}
    for which in ("color", "depth"):
        f = d / "intrinsic" / f"intrinsic_{which}.txt"
        if not f.is_file():
            raise ValueError(f"scannet scene {str(d)!r}: intrinsic {str(f)!r} is missing")
        intr[which] = _k3(_matrix(f, "intrinsic"), 0.5)  # OpenCV → pixel centres at +0.5
    ids = {sub: _frame_ids(d / sub, ext) for sub, ext in (("color", ".jpg"), ("depth", ".png"), ("pose", ".txt"))}
    if not ids["pose"]:
        raise ValueError(f"scannet scene {str(d)!r}: pose/ holds no frame")
    for sub in ("color", "depth"):
        if len(ids[sub]) != len(ids["pose"]):
            raise ValueError(f"scannet scene {str(d)!r}: {len(ids[sub])} {sub} frames but {len(ids['pose'])} poses; "
                             f"allowed: one color/<i>.jpg, depth/<i>.png and pose/<i>.txt per frame")
        missing = sorted(set(ids["pose"]) - set(ids[sub]))
        if missing:
            raise ValueError(f"scannet scene {str(d)!r}: frame(s) {missing[:4]} have a pose but no {sub}/ file")
    labels = d / "label-filt"
    frames, skipped = [], 0
    for i in ids["pose"]:
        pose_f = d / "pose" / f"{i}.txt"
        m = _matrix(pose_f, "pose")
        if not np.isfinite(m).all():  # ScanNet marks lost tracking with -inf
            skipped += 1
            continue
        check_pose(m, f"pose {str(pose_f)!r}")
        lab = labels / f"{i}.png"
        frames.append(Frame(d / "color" / f"{i}.jpg", d / "depth" / f"{i}.png", m, intr["depth"], intr["color"],
                            1e-3, lab if lab.is_file() else None))
    if not frames:
        raise ValueError(f"scannet scene {str(d)!r}: every pose is invalid ({skipped} skipped)")
    return FolderScene("scannet", d.name, d, tuple(frames), skipped)


# ----------------------------------------------------------------------------- nerfstudio
_INTR = ("fl_x", "fl_y", "cx", "cy", "w", "h")


def nerfstudio_scene_dirs(root: Path) -> list[Path]:
    if (root / "transforms.json").is_file():
        return [root]
    dirs = sorted(p for p in root.iterdir() if (p / "transforms.json").is_file())
    if not dirs:
        raise ValueError(f"nerfstudio={str(root)!r} holds no transforms.json (itself or in a sub-folder)")
    return dirs


def read_nerfstudio_scene(d: Path) -> FolderScene:
    from spa_lite.utils.io import read_json

    f = d / "transforms.json"
    meta = read_json(f)
    if not isinstance(meta, dict) or not isinstance(meta.get("frames"), list) or not meta["frames"]:
        raise ValueError(f"transforms {str(f)!r} has no 'frames' list")
    scale = float(meta.get("depth_unit_scale_factor", 1e-3))
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"transforms {str(f)!r}: depth_unit_scale_factor={scale!r}; allowed: a positive number")
    frames, skipped = [], 0
    for n, fr in enumerate(meta["frames"]):
        where = f"transforms {str(f)!r} frames[{n}]"
        intr = {k: fr.get(k, meta.get(k)) for k in _INTR}
        missing = [k for k, v in intr.items() if v is None]
        if missing:
            raise ValueError(f"{where}: intrinsic {missing} missing (neither in the frame nor at the top level)")
        for k in ("file_path", "depth_file_path", "transform_matrix"):
            if k not in fr:
                raise ValueError(f"{where}: no {k!r}")
        m = np.asarray(fr["transform_matrix"], dtype=np.float64)
        if m.shape != (4, 4):
            raise ValueError(f"{where}: transform_matrix is {m.shape}; allowed: 4x4")
        if not np.isfinite(m).all():
            skipped += 1
            continue
        check_pose(m, where)
        K = np.array([[intr["fl_x"], 0, intr["cx"]], [0, intr["fl_y"], intr["cy"]], [0, 0, 1]], dtype=np.float64)
        rgb, depth = d / fr["file_path"], d / fr["depth_file_path"]
        for p, k in ((rgb, "file_path"), (depth, "depth_file_path")):
            if not p.is_file():
                raise ValueError(f"{where}: {k} {str(p)!r} is missing")
        # nerfstudio's pixel centres are at +0.5 (its rays start at pixel + 0.5), as the kit's: K as is
        frames.append(Frame(rgb, depth, m @ GL_TO_CV, K, K, scale, None))
    if not frames:
        raise ValueError(f"transforms {str(f)!r}: every transform_matrix is invalid ({skipped} skipped)")
    return FolderScene("nerfstudio", d.name, d, tuple(frames), skipped)


def read_scenes(kind: str, root: Path) -> list[FolderScene]:
    if kind == "scannet":
        return [read_scannet_scene(d) for d in scannet_scene_dirs(root)]
    if kind == "nerfstudio":
        return [read_nerfstudio_scene(d) for d in nerfstudio_scene_dirs(root)]
    raise ValueError(f"kind={kind!r} is not a folder kind; allowed: {list(FOLDER_KINDS)}")


def fingerprint(scenes: list[FolderScene]) -> str:
    """sha256 over every file a dataset reads (relative names, sizes, mtimes' absence): a changed folder is
    another dataset."""
    h = hashlib.sha256()
    for s in scenes:
        for fr in s.frames:
            for p in (fr.rgb, fr.depth, fr.label):
                if p is not None:
                    h.update(f"{p.relative_to(s.root.parent)}:{p.stat().st_size};".encode())
            h.update(np.round(fr.cam2world, 9).tobytes())
    return h.hexdigest()[:16]


def describe(kind: str, root: Path, scenes: list[FolderScene] | None = None) -> dict:
    """What the manifest records of a source: its folder, scenes, frame counts, skipped poses, fingerprint
    (``scenes``: the folder's, when already read)."""
    scenes = read_scenes(kind, root) if scenes is None else scenes
    return {"kind": kind, "dir": str(root), "scenes": [s.scene_id for s in scenes],
            "frames": [len(s.frames) for s in scenes], "skipped_poses": sum(s.skipped for s in scenes),
            "fingerprint": fingerprint(scenes)}


# ----------------------------------------------------------------------------- one frame at the dataset's size
def square_crop_resize(K: np.ndarray, w: int, h: int, size: int) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """The centre square crop (x0, y0, side, side) of a w x h image and K after cropping and resizing to size."""
    side = min(w, h)
    x0, y0 = (w - side) // 2, (h - side) // 2
    k = K.copy()
    k[0, 2] -= x0
    k[1, 2] -= y0
    s = size / side
    k[:2] *= s
    return k, (x0, y0, side, side)


def load_frame(fr: Frame, size: int) -> dict[str, np.ndarray]:
    """rgb uint8 [size, size, 3], depth float32 [size, size] (nearest), semantic uint8, K [3, 3]."""
    from PIL import Image

    depth = read_depth(fr.depth, fr.depth_scale)
    h, w = depth.shape
    cw, ch = image_size(fr.rgb)
    rgb = read_rgb(fr.rgb, (w, h) if (cw, ch) != (w, h) else None)  # colour onto the depth frame
    K, (x0, y0, side, _) = square_crop_resize(fr.K_depth, w, h, size)
    depth = depth[y0:y0 + side, x0:x0 + side]
    rgb = rgb[y0:y0 + side, x0:x0 + side]
    sem = read_label(fr.label)[y0:y0 + side, x0:x0 + side] if fr.label is not None else np.zeros_like(depth, np.uint8)
    if side != size:
        depth = np.asarray(Image.fromarray(depth).resize((size, size), Image.NEAREST))  # never mixes invalid pixels
        rgb = np.asarray(Image.fromarray(rgb).resize((size, size), Image.BILINEAR))
        sem = np.asarray(Image.fromarray(sem).resize((size, size), Image.NEAREST))
    return {"rgb": rgb, "depth": depth.astype(np.float32), "semantic": sem.astype(np.uint8), "K": K}


def load_frames(frames: list[Frame], size: int, workers: int | None = None) -> list[dict]:
    """Decode and resize frames with a thread pool (PIL's decoders release the GIL); ``workers`` None:
    :data:`DECODE_WORKERS`."""
    workers = DECODE_WORKERS if workers is None else workers
    if len(frames) <= 1 or workers <= 1:
        return [load_frame(f, size) for f in frames]
    with ThreadPoolExecutor(max_workers=min(workers, len(frames))) as pool:
        return list(pool.map(lambda f: load_frame(f, size), frames))


# ----------------------------------------------------------------------------- export
def export_dataset(data: str | Path, out: str | Path, fmt: str, progress: bool = True) -> Path:
    """Write a dataset folder's scenes in ``fmt`` ("scannet" or "nerfstudio"): every view the samples use,
    one frame each (by its trajectory index), RGB (ScanNet: JPEG quality 95; nerfstudio: PNG), depth as
    uint16 millimetres, poses as written by the kit (OpenCV; OpenGL in transforms.json), intrinsics of the
    kit's pixel-centre convention converted to the layout's."""
    from PIL import Image

    from spa_lite.data.store import SampleDataset, read_manifest
    from spa_lite.utils.io import atomic_path, atomic_write_json, atomic_write_text
    from spa_lite.utils.progress import progress as tqdm
    from spa_lite.utils.validate import check_choice, check_free_folder

    check_choice("format", fmt, FOLDER_KINDS)
    data = Path(data)
    if read_manifest(data) is None:
        raise ValueError(f"data={str(data)!r} is not a dataset folder (no manifest.json)")
    out = Path(out)
    check_free_folder("out", out, allowed="a new or empty folder")
    ds = SampleDataset(data, None)
    scenes: dict[str, dict[int, dict]] = {}
    for i in tqdm(range(len(ds)), desc=f"export {fmt}", disable=not progress):
        z = ds.raw(i)  # as stored: uint8 rgb, float64 poses and intrinsics
        frames = scenes.setdefault(str(ds.samples[i]["scene_id"]), {})
        for v, t in enumerate(z["view_ids"].tolist()):
            frames.setdefault(int(t), {"rgb": z["rgb"][v].transpose(1, 2, 0), "depth": z["depth"][v],
                                       "semantic": z["semantic"][v], "K": z["K"][v], "cam2world": z["cam2world"][v]})

    def png(path: Path, arr: np.ndarray) -> None:
        with atomic_path(path) as tmp:
            Image.fromarray(arr).save(tmp, format="PNG")

    def depth_png(path: Path, depth) -> None:
        mm = np.round(np.asarray(depth, np.float64) * 1000.0)
        if mm.max(initial=0) > 65535:
            raise ValueError(f"depth of {path.name} exceeds 65.535 m: not storable as uint16 millimetres")
        png(path, mm.astype(np.uint16))

    # ScanNet has one intrinsic per scene; a scene whose frames differ (a folder with per-frame intrinsics) is
    # refused before anything is written, and nerfstudio gets per-frame intrinsics for it
    varying = {sid for sid, fr in scenes.items() if any(not np.array_equal(fr[t]["K"], fr[min(fr)]["K"]) for t in fr)}
    if fmt == "scannet" and varying:
        raise ValueError(f"format='scannet' holds one intrinsic per scene, but scene {sorted(varying)[0]!r} of "
                         f"{str(data)!r} has several; allowed: format='nerfstudio' (per-frame intrinsics)")
    for sid, frames in scenes.items():
        d = out / sid
        ordered = sorted(frames)
        if fmt == "scannet":
            K = np.asarray(frames[ordered[0]]["K"], np.float64)
            k4 = np.eye(4)
            k4[:3, :3] = K
            k4[0, 2] -= 0.5  # the kit's pixel centres (+0.5) → OpenCV's
            k4[1, 2] -= 0.5
            for which in ("color", "depth"):
                atomic_write_text(d / "intrinsic" / f"intrinsic_{which}.txt", _fmt_matrix(k4))
            for t in ordered:
                f = frames[t]
                rgb = f["rgb"]
                with atomic_path(d / "color" / f"{t}.jpg") as tmp:
                    Image.fromarray(np.ascontiguousarray(rgb)).save(tmp, format="JPEG", quality=95)
                depth_png(d / "depth" / f"{t}.png", f["depth"])
                png(d / "label-filt" / f"{t}.png", np.asarray(f["semantic"], np.uint8).astype(np.uint16))
                atomic_write_text(d / "pose" / f"{t}.txt", _fmt_matrix(np.asarray(f["cam2world"], np.float64)))
        else:
            K = np.asarray(frames[ordered[0]]["K"], np.float64)
            h, w = np.asarray(frames[ordered[0]]["depth"]).shape
            items = []
            for t in ordered:
                f = frames[t]
                rgb = f["rgb"]
                png(d / "images" / f"frame_{t:05d}.png", np.ascontiguousarray(rgb))
                depth_png(d / "depth" / f"frame_{t:05d}.png", f["depth"])
                items.append({"file_path": f"images/frame_{t:05d}.png", "depth_file_path": f"depth/frame_{t:05d}.png",
                              "transform_matrix": (np.asarray(f["cam2world"], np.float64) @ GL_TO_CV).tolist(),
                              **(_intrinsics(f["K"]) if sid in varying else {})})
            atomic_write_json(d / "transforms.json", {
                "camera_model": "OPENCV", **({} if sid in varying else _intrinsics(K)), "w": int(w), "h": int(h),
                "depth_unit_scale_factor": 1e-3, "frames": items})
    if fmt == "scannet":
        atomic_write_text(out / "scenes.txt", "\n".join(scenes) + "\n")
    return out


def _intrinsics(K) -> dict[str, float]:
    """nerfstudio's intrinsic fields of a K in the kit's convention (both put pixel centres at +0.5)."""
    K = np.asarray(K, np.float64)
    return {"fl_x": float(K[0, 0]), "fl_y": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2])}


def _fmt_matrix(m: np.ndarray) -> str:
    return "\n".join(" ".join(repr(float(x)) for x in row) for row in m) + "\n"


def semantic_note(kind: str) -> str:
    return ("the folder's own label ids (label-filt, clipped to 0-255), not the kit's CLASS_NAMES" if kind == "scannet"
            else "none (zeros): nerfstudio folders carry no labels")


__all__ = ["FOLDER_KINDS", "Frame", "FolderScene", "parse_source", "is_source", "read_scenes", "read_scannet_scene",
           "read_nerfstudio_scene", "describe", "fingerprint", "load_frame", "load_frames", "export_dataset",
           "check_pose", "square_crop_resize", "INTERVALS", "KEYS", "GL_TO_CV", "semantic_note"]
