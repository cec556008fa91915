"""Which pixels and patches of two views see the same visible 3D point, and how well features find them.

Conventions (written once, here; the cameras are :mod:`spa_lite.data.cameras`'):

- **Pixels.** Pixel (row i, column j) has its centre at continuous coordinates
  (u, v) = (j + 0.5, i + 0.5); depth is z-depth (0 = no depth); OpenCV camera axes.
- **Visible in view b.** A world point X projects into b at (u, v) with depth z; it is visible in b
  when z > 0, (u, v) lies inside the image, b's depth D at the pixel *containing* (u, v)
  (floor) is valid and |D − z| ≤ ``depth_tol`` · z (relative depth test).
- **Patch grid.** A feature map [D, h, w] of an H×W view has patches of p = H / h pixels (H and W
  must be the same multiple p of h and w); patch (r, c) covers rows r·p … r·p + p − 1 and columns
  c·p … c·p + p − 1; its flat id is r·w + c.
- **Corresponding patch** (a → b, for :func:`patch_matching_accuracy`). A *query* is a patch
  (r, c) of view a, represented by its centre pixel (row r·p + p // 2, column c·p + p // 2; for
  even p the pixel just below-right of the patch's geometric centre). That pixel's centre is
  back-projected with a's depth (it must be valid) and projected into b; if the point is visible
  in b, the *target* is the patch of b that contains the projected point,
  (⌊v / p⌋, ⌊u / p⌋). Patches whose centre pixel has no depth or is hidden in b are no queries.
- **Retrieval.** The candidates are *all* h·w patches of view b (patches without depth too: an
  encoder does not know which patches are empty), so chance is 1 / (h·w). A query scores
  1 / |T| when the target is among the T candidates tied at the highest similarity to the query's
  feature, else 0 — the expected top-1 accuracy with ties broken uniformly at random, so a
  constant feature scores exactly chance. Similarity is the cosine (default) or the negative
  Euclidean distance (``"l2"``) of the features, centred by default (the mean over all views'
  patches subtracted, as in the consistency score; centring does not change ``"l2"``).
- **Consistency score** (:func:`consistency_score`, the number beside Fig. 5's pictures). For
  ordered view pairs (a, b), ``points_per_pair`` pixels of a with valid depth are drawn, kept
  where visible in b; ``matched`` is the mean cosine similarity of the (centred, bilinearly
  sampled at patch resolution) features at these pixel pairs, ``random`` the same for the
  a-pixels paired with random valid pixels of b; ``difference = matched − random``.
"""
from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F

from spa_lite.probe.geometry import rigid_inverse
from spa_lite.utils.validate import check_choice, check_range

Similarity = Literal["cosine", "l2"]
SIMILARITIES = ("cosine", "l2")


def backproject(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor) -> torch.Tensor:
    """World points [V, H, W, 3] of z-depth maps [V, H, W] (pixel centres at integer + 0.5)."""
    v, h, w = depth.shape
    i, j = torch.meshgrid(torch.arange(h, device=depth.device, dtype=depth.dtype) + 0.5,
                          torch.arange(w, device=depth.device, dtype=depth.dtype) + 0.5, indexing="ij")
    pix = torch.stack([j, i, torch.ones_like(i)], dim=-1)  # [H, W, 3] (u, v, 1)
    rays = torch.einsum("vij,hwj->vhwi", torch.linalg.inv(K.to(depth.dtype)), pix)  # [V, H, W, 3], z = 1
    pc = rays * depth[..., None]
    r, t = cam2world[:, :3, :3].to(depth.dtype), cam2world[:, :3, 3].to(depth.dtype)
    return torch.einsum("vij,vhwj->vhwi", r, pc) + t[:, None, None]


def project(points: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """World points [M, 3] → continuous pixel coordinates (u, v) [M, 2] and z-depth [M] in one camera."""
    w2c = rigid_inverse(cam2world.to(points.dtype))
    pc = points @ w2c[:3, :3].T + w2c[:3, 3]  # [M, 3]
    z = pc[:, 2]
    uv = (pc @ K.to(points.dtype).T)[:, :2] / z.clamp_min(1e-9)[:, None]
    return uv, z


def visible_in(uv: torch.Tensor, z: torch.Tensor, depth_b: torch.Tensor, depth_tol: float) -> torch.Tensor:
    """[M] bool: projected points (uv [M, 2], z [M]) pass view b's depth test (module docstring)."""
    h, w = depth_b.shape
    jb, ib = uv[:, 0].floor().long(), uv[:, 1].floor().long()
    inside = (z > 0) & (jb >= 0) & (jb < w) & (ib >= 0) & (ib < h)
    d_b = depth_b[ib.clamp(0, h - 1), jb.clamp(0, w - 1)]
    return inside & (d_b > 0) & ((d_b - z).abs() <= depth_tol * z)


def correspondences(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor, a: int, b: int, n: int,
                    depth_tol: float = 0.05, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """Pixel pairs (a → b) that are the same visible 3D point, and random valid pixels of b.

    Returns ``uv_a``, ``uv_b`` (matched, [M, 2]), ``uv_rand`` ([M, 2], random valid pixels of b),
    continuous pixel coordinates (pixel centres at integer + 0.5).
    """
    _, h, w = depth.shape
    dev = depth.device
    valid_a = (depth[a] > 0).flatten().nonzero().squeeze(1)
    valid_b = (depth[b] > 0).flatten().nonzero().squeeze(1)
    empty = depth.new_zeros(0, 2)
    if len(valid_a) == 0 or len(valid_b) == 0:
        return {"uv_a": empty, "uv_b": empty, "uv_rand": empty}
    pick = valid_a[torch.randint(len(valid_a), (n,), generator=generator).to(dev)]  # [n] flat ids
    ia, ja = pick // w, pick % w
    pts = backproject(depth[a:a + 1], K[a:a + 1], cam2world[a:a + 1])[0][ia, ja]  # [n, 3]
    uv_b, z_b = project(pts, K[b], cam2world[b])
    visible = visible_in(uv_b, z_b, depth[b], depth_tol)
    uv_a = torch.stack([ja, ia], dim=-1).to(depth.dtype) + 0.5
    m = int(visible.sum())
    rand = valid_b[torch.randint(len(valid_b), (m,), generator=generator).to(dev)]
    uv_rand = torch.stack([rand % w, rand // w], dim=-1).to(depth.dtype) + 0.5
    return {"uv_a": uv_a[visible], "uv_b": uv_b[visible], "uv_rand": uv_rand}


def _check_views(features: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor) -> None:
    if features.ndim != 4 or depth.ndim != 3 or features.shape[0] != depth.shape[0]:
        raise ValueError(f"features must be [V, D, h, w] and depth [V, H, W] with the same V; got "
                         f"{tuple(features.shape)} and {tuple(depth.shape)}")
    v = features.shape[0]
    if v < 2:
        raise ValueError(f"views={v}: the consistency score and patch matching need at least 2 views")
    if K.shape != (v, 3, 3) or cam2world.shape != (v, 4, 4):
        raise ValueError(f"K must be [{v}, 3, 3] and cam2world [{v}, 4, 4]; got {tuple(K.shape)} and "
                         f"{tuple(cam2world.shape)}")


def pixel_pairs(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor, points_per_pair: int = 512,
                depth_tol: float = 0.05, seed: int = 0) -> dict[str, torch.Tensor]:
    """Matched and random pixel pairs over all ordered view pairs, concatenated (float64).

    Returns ``view_a``, ``view_b`` [M] and ``uv_a``, ``uv_b``, ``uv_rand`` [M, 2]. Depends only on
    the geometry and ``seed``, so every feature scored on it is scored on the same pairs.
    """
    check_range("points_per_pair", points_per_pair, 1, integer=True)
    check_range("depth_tol", depth_tol, 0.0, lo_inclusive=False)
    d, k, c = depth.double(), K.double(), cam2world.double()
    gen = torch.Generator(device="cpu").manual_seed(seed)
    out: dict[str, list] = {"view_a": [], "view_b": [], "uv_a": [], "uv_b": [], "uv_rand": []}
    v = depth.shape[0]
    for a in range(v):
        for b in range(v):
            if a == b:
                continue
            cor = correspondences(d, k, c, a, b, points_per_pair, depth_tol=depth_tol, generator=gen)
            m = len(cor["uv_a"])
            out["view_a"].append(torch.full((m,), a, dtype=torch.long))
            out["view_b"].append(torch.full((m,), b, dtype=torch.long))
            for key in ("uv_a", "uv_b", "uv_rand"):
                out[key].append(cor[key])
    return {key: torch.cat(vals) if vals else d.new_zeros(0, 2) for key, vals in out.items()}


def sample_features(fmap: torch.Tensor, uv: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """Bilinear features [M, D] of a map [D, h, w] covering an H×W image at pixel coordinates uv [M, 2].

    A map cell's centre sits at the centre of the image region it covers, hence ``align_corners=False``.
    """
    h_img, w_img = image_hw
    grid = torch.stack([uv[:, 0] / w_img * 2 - 1, uv[:, 1] / h_img * 2 - 1], dim=-1).to(fmap.dtype)  # [M, 2]
    out = F.grid_sample(fmap[None], grid[None, None], mode="bilinear", padding_mode="border", align_corners=False)
    return out[0, :, 0].T  # [M, D]


def _centred(features: torch.Tensor, center: bool) -> torch.Tensor:
    f = features.double()
    return f - f.mean(dim=(0, 2, 3), keepdim=True) if center else f


def consistency_rows(features: torch.Tensor, pairs: dict[str, torch.Tensor], image_hw: tuple[int, int],
                     center: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Per pixel pair: cosine of the matched features [M] and of the random pair [M] (float64)."""
    f = _centred(features, center)
    matched = torch.zeros(len(pairs["view_a"]), dtype=torch.float64)
    rand = torch.zeros_like(matched)
    for a in pairs["view_a"].unique().tolist():
        for b in pairs["view_b"].unique().tolist():
            sel = ((pairs["view_a"] == a) & (pairs["view_b"] == b)).nonzero().squeeze(1)
            if len(sel) == 0:
                continue
            fa = sample_features(f[a], pairs["uv_a"][sel], image_hw)
            matched[sel] = F.cosine_similarity(fa, sample_features(f[b], pairs["uv_b"][sel], image_hw), dim=-1)
            rand[sel] = F.cosine_similarity(fa, sample_features(f[b], pairs["uv_rand"][sel], image_hw), dim=-1)
    return matched, rand


def consistency_score(features: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor,
                      points_per_pair: int = 512, depth_tol: float = 0.05, center: bool = True,
                      seed: int = 0) -> dict:
    """Multi-view consistency of feature maps [V, D, h, w] of views with depth [V, H, W], K, cam2world.

    See the module docstring. Returns ``matched``, ``random``, ``difference``, ``ratio`` (None when
    random ≤ 0, where a ratio means nothing) and ``n_matched``.
    """
    _check_views(features, depth, K, cam2world)
    pairs = pixel_pairs(depth, K, cam2world, points_per_pair, depth_tol, seed)
    if len(pairs["view_a"]) == 0:
        raise ValueError("no pixel of any view is visible in another view: cannot score consistency")
    matched, rand = consistency_rows(features, pairs, tuple(depth.shape[-2:]), center)
    mm, rr = float(matched.mean()), float(rand.mean())
    return {"matched": mm, "random": rr, "difference": mm - rr, "ratio": mm / rr if rr > 0 else None,
            "n_matched": len(matched)}


def patch_size_of(grid: tuple[int, int], image_hw: tuple[int, int]) -> int:
    """Pixels per patch side p of an h×w grid over an H×W image (H = p·h and W = p·w, else ValueError)."""
    (h, w), (hh, ww) = grid, image_hw
    if h < 1 or w < 1 or hh % h or ww % w or hh // h != ww // w:
        raise ValueError(f"feature grid {h}x{w} does not tile the {hh}x{ww} depth map into square patches; "
                         f"allowed: H and W the same integer multiple of h and w")
    return hh // h


def patch_pairs(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor, grid: tuple[int, int],
                depth_tol: float = 0.05) -> dict[str, torch.Tensor]:
    """Query patches and their corresponding patches over all ordered view pairs (module docstring).

    Returns ``view_a``, ``view_b``, ``query`` (flat patch id in a), ``target`` (flat patch id in b),
    all [Q] long, and ``candidates`` (h·w, a 0-d tensor). Depends only on the geometry and the grid.
    """
    check_range("depth_tol", depth_tol, 0.0, lo_inclusive=False)
    v, hh, ww = depth.shape
    h, w = grid
    p = patch_size_of((h, w), (hh, ww))
    d, k, c = depth.double(), K.double(), cam2world.double()
    rows = torch.arange(h) * p + p // 2  # [h] centre-pixel rows
    cols = torch.arange(w) * p + p // 2  # [w]
    ci, cj = torch.meshgrid(rows, cols, indexing="ij")  # [h, w]
    flat = torch.arange(h * w)
    world = backproject(d, k, c)[:, ci, cj].reshape(v, h * w, 3)  # [V, h·w, 3] centre-pixel points
    valid = (d[:, ci, cj] > 0).reshape(v, h * w)  # [V, h·w]
    out: dict[str, list] = {"view_a": [], "view_b": [], "query": [], "target": []}
    for a in range(v):
        for b in range(v):
            if a == b:
                continue
            uv, z = project(world[a], k[b], c[b])
            ok = valid[a] & visible_in(uv, z, d[b], depth_tol)
            target = (uv[:, 1].floor().long() // p).clamp(0, h - 1) * w + (uv[:, 0].floor().long() // p).clamp(0, w - 1)
            m = int(ok.sum())
            out["view_a"].append(torch.full((m,), a, dtype=torch.long))
            out["view_b"].append(torch.full((m,), b, dtype=torch.long))
            out["query"].append(flat[ok])
            out["target"].append(target[ok])
    res = {key: torch.cat(vals) if vals else torch.zeros(0, dtype=torch.long) for key, vals in out.items()}
    res["candidates"] = torch.tensor(h * w)
    return res


def matching_rows(features: torch.Tensor, patches: dict[str, torch.Tensor], center: bool = True,
                  similarity: Similarity = "cosine") -> torch.Tensor:
    """Per query: expected top-1 hit (1 / ties if the target is among the best, else 0), [Q] float64."""
    check_choice("similarity", similarity, SIMILARITIES)
    v, dim, h, w = features.shape
    if int(patches["candidates"]) != h * w:
        raise ValueError(f"patch pairs were built for {int(patches['candidates'])} patches per view, the features "
                         f"have a {h}x{w} grid; allowed: the same grid")
    f = _centred(features, center).reshape(v, dim, h * w).transpose(1, 2)  # [V, h·w, D]
    scores = torch.zeros(len(patches["query"]), dtype=torch.float64)
    for a in patches["view_a"].unique().tolist():
        for b in patches["view_b"].unique().tolist():
            sel = ((patches["view_a"] == a) & (patches["view_b"] == b)).nonzero().squeeze(1)
            if len(sel) == 0:
                continue
            q = f[a][patches["query"][sel]]  # [n, D]
            if similarity == "cosine":
                sim = F.cosine_similarity(q[:, None], f[b][None], dim=-1)  # [n, h·w]
            else:
                sim = -torch.cdist(q, f[b])  # [n, h·w]
            best = sim.max(dim=1, keepdim=True).values
            tied = sim >= best - 1e-9 * best.abs().clamp_min(1.0)  # [n, h·w]
            hit = tied.gather(1, patches["target"][sel, None]).squeeze(1)
            scores[sel] = hit.double() / tied.sum(1).double()
    return scores


def patch_matching_accuracy(features: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor,
                            depth_tol: float = 0.05, center: bool = True, similarity: Similarity = "cosine") -> dict:
    """Top-1 retrieval accuracy of corresponding patches (module docstring) of feature maps [V, D, h, w].

    Returns ``accuracy`` (mean over queries), ``chance`` (1 / candidates), ``n_queries``, ``candidates``.
    """
    _check_views(features, depth, K, cam2world)
    patches = patch_pairs(depth, K, cam2world, tuple(features.shape[-2:]), depth_tol)
    if len(patches["query"]) == 0:
        raise ValueError("no patch centre of any view is visible in another view: cannot score patch matching")
    hits = matching_rows(features, patches, center, similarity)
    n = int(patches["candidates"])
    return {"accuracy": float(hits.mean()), "chance": 1.0 / n, "n_queries": len(hits), "candidates": n}


__all__ = ["backproject", "project", "visible_in", "correspondences", "pixel_pairs", "sample_features",
           "consistency_rows", "consistency_score", "patch_size_of", "patch_pairs", "matching_rows",
           "patch_matching_accuracy", "SIMILARITIES"]
