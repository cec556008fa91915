"""Feature-map pictures (paper Fig. 5, Finding 7) and a multi-view consistency score.

Pictures: every view's patch tokens [V, D, h, w] are projected to 3 channels with *one*
PCA fitted jointly on all views' tokens (so a colour means the same feature direction in
every view), then each channel is scaled robustly: the 1st..99th percentile over all
views maps to [0, 1], values outside are clipped. Component signs are fixed (largest
loading positive) so pictures are reproducible.

Consistency score (a number beside the picture): for ordered view pairs (a, b), pixels of
view a with valid depth are back-projected to 3D (z-depth, pixel centres at integer + 0.5,
as in :mod:`spa_lite.data.cameras`), projected into view b, and kept where they land inside
b and b's depth agrees with the projected depth within ``depth_tol`` (relative) — i.e. the
point is visible in both. ``matched`` is the mean cosine similarity of the features at
these pixel pairs (bilinear at patch resolution), ``random`` the same for the a-pixels
paired with random valid pixels of b. With ``center=True`` (default) the mean feature of
the views is subtracted first, so the common offset every ViT token carries does not make
everything look similar. We report both, ``difference = matched − random`` (the headline)
and ``ratio = matched / random`` (None when random ≤ 0, where a ratio means nothing).
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.probe.geometry import rigid_inverse
from spa_lite.utils.validate import check_range


@torch.no_grad()
def patch_feature_maps(encoder: nn.Module, images: torch.Tensor) -> torch.Tensor:
    """Patch tokens as maps: images [V, 3, H, W] in [0, 1] → [V, D, H/P, W/P] (encoder mode restored)."""
    was_training = encoder.training
    encoder.eval()
    try:
        out = encoder.forward_features(images)
    finally:
        encoder.train(was_training)
    tok = out["patch_tokens"]  # [V, N, D]
    gh, gw = encoder.grid_size(images.shape[-2], images.shape[-1])
    return tok.transpose(1, 2).reshape(tok.shape[0], tok.shape[2], gh, gw)


def pca_rgb(features: torch.Tensor, percentiles: tuple[float, float] = (1.0, 99.0)) -> tuple[torch.Tensor, dict]:
    """Joint PCA of maps [V, D, h, w] → RGB [V, h, w, 3] in [0, 1], plus ``explained`` variance shares [3]."""
    if features.ndim != 4:
        raise ValueError(f"features must be [V, D, h, w], got {tuple(features.shape)}")
    lo_p, hi_p = percentiles
    if not 0.0 <= lo_p < hi_p <= 100.0:
        raise ValueError(f"percentiles={percentiles!r} must satisfy 0 <= low < high <= 100")
    v, d, h, w = features.shape
    x = features.permute(0, 2, 3, 1).reshape(-1, d).double()  # [V·h·w, D]
    x = x - x.mean(0, keepdim=True)
    _, s, vt = torch.linalg.svd(x, full_matrices=False)
    k = min(3, vt.shape[0])
    comps = vt[:k]  # [k, D]
    flip = torch.sign(comps.gather(1, comps.abs().argmax(1, keepdim=True)))  # largest loading positive
    comps = comps * flip
    proj = x @ comps.T  # [V·h·w, k]
    if k < 3:
        proj = torch.cat([proj, proj.new_zeros(proj.shape[0], 3 - k)], dim=1)
    lo = torch.quantile(proj, lo_p / 100.0, dim=0)
    hi = torch.quantile(proj, hi_p / 100.0, dim=0)
    rgb = ((proj - lo) / (hi - lo).clamp_min(1e-12)).clamp(0.0, 1.0)
    var = s ** 2
    explained = (var[:k] / var.sum().clamp_min(1e-30)).float()
    return rgb.reshape(v, h, w, 3).float(), {"explained": explained}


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
    jb, ib = uv_b[:, 0].floor().long(), uv_b[:, 1].floor().long()
    inside = (z_b > 0) & (jb >= 0) & (jb < w) & (ib >= 0) & (ib < h)
    d_b = depth[b][ib.clamp(0, h - 1), jb.clamp(0, w - 1)]
    visible = inside & (d_b > 0) & ((d_b - z_b).abs() <= depth_tol * z_b)
    uv_a = torch.stack([ja, ia], dim=-1).to(depth.dtype) + 0.5
    m = int(visible.sum())
    rand = valid_b[torch.randint(len(valid_b), (m,), generator=generator).to(dev)]
    uv_rand = torch.stack([rand % w, rand // w], dim=-1).to(depth.dtype) + 0.5
    return {"uv_a": uv_a[visible], "uv_b": uv_b[visible], "uv_rand": uv_rand}


def sample_features(fmap: torch.Tensor, uv: torch.Tensor, image_hw: tuple[int, int]) -> torch.Tensor:
    """Bilinear features [M, D] of a map [D, h, w] covering an H×W image at pixel coordinates uv [M, 2].

    A map cell's centre sits at the centre of the image region it covers, hence ``align_corners=False``.
    """
    h_img, w_img = image_hw
    grid = torch.stack([uv[:, 0] / w_img * 2 - 1, uv[:, 1] / h_img * 2 - 1], dim=-1).to(fmap.dtype)  # [M, 2]
    out = F.grid_sample(fmap[None], grid[None, None], mode="bilinear", padding_mode="border", align_corners=False)
    return out[0, :, 0].T  # [M, D]


def consistency_score(features: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor,
                      points_per_pair: int = 512, depth_tol: float = 0.05, center: bool = True,
                      seed: int = 0) -> dict:
    """Multi-view consistency of feature maps [V, D, h, w] of views with depth [V, H, W], K, cam2world.

    See the module docstring. Returns ``matched``, ``random``, ``difference``, ``ratio``, ``n_matched``.
    """
    if features.ndim != 4 or depth.ndim != 3 or features.shape[0] != depth.shape[0]:
        raise ValueError(f"features must be [V, D, h, w] and depth [V, H, W] with the same V; got "
                         f"{tuple(features.shape)} and {tuple(depth.shape)}")
    v = features.shape[0]
    if v < 2:
        raise ValueError(f"views={v}: the consistency score needs at least 2 views")
    check_range("points_per_pair", points_per_pair, 1, integer=True)
    check_range("depth_tol", depth_tol, 0.0, lo_inclusive=False)
    f = features.double()
    if center:
        f = f - f.mean(dim=(0, 2, 3), keepdim=True)
    gen = torch.Generator(device="cpu").manual_seed(seed)
    hw = tuple(depth.shape[-2:])
    matched, rand = [], []
    for a in range(v):
        for b in range(v):
            if a == b:
                continue
            c = correspondences(depth.double(), K.double(), cam2world.double(), a, b, points_per_pair,
                                depth_tol=depth_tol, generator=gen)
            if len(c["uv_a"]) == 0:
                continue
            fa = sample_features(f[a], c["uv_a"], hw)
            matched.append(F.cosine_similarity(fa, sample_features(f[b], c["uv_b"], hw), dim=-1))
            rand.append(F.cosine_similarity(fa, sample_features(f[b], c["uv_rand"], hw), dim=-1))
    if not matched:
        raise ValueError("no pixel of any view is visible in another view: cannot score consistency")
    mm, rr = float(torch.cat(matched).mean()), float(torch.cat(rand).mean())
    return {"matched": mm, "random": rr, "difference": mm - rr, "ratio": mm / rr if rr > 0 else None,
            "n_matched": int(sum(len(m) for m in matched))}


def world_point_maps(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor) -> torch.Tensor:
    """A perfectly 3D-consistent reference "feature": each pixel's world point, [V, 3, H, W]."""
    return backproject(depth.double(), K.double(), cam2world.double()).permute(0, 3, 1, 2).float()


def plot_feature_maps(images: torch.Tensor, maps: dict[str, torch.Tensor], scores: dict[str, dict] | None = None,
                      title: str | None = None):
    """Grid: the RGB views on top, then one row of PCA pictures per encoder, its score in the row label.

    images [V, 3, H, W]; maps: name → RGB [V, h, w, 3]. Returns the matplotlib figure.
    """
    import matplotlib.pyplot as plt

    v = images.shape[0]
    rows = 1 + len(maps)
    fig, axes = plt.subplots(rows, v, figsize=(1.9 * v + 1.2, 1.9 * rows), squeeze=False)
    for j in range(v):
        axes[0, j].imshow(images[j].permute(1, 2, 0).clamp(0, 1).cpu().numpy())
        axes[0, j].set_title(f"view {j}", fontsize=9)
    axes[0, 0].set_ylabel("RGB", fontsize=9)
    for i, (name, rgb) in enumerate(maps.items(), start=1):
        for j in range(v):
            axes[i, j].imshow(rgb[j].cpu().numpy(), interpolation="nearest")
        from spa_lite.probe.run import display_name

        label = display_name(name)
        if scores and name in scores:
            label += f"\nconsist. {scores[name]['difference']:+.2f}"
        axes[i, 0].set_ylabel(label, fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


ORACLE = "3D position (oracle)"


def feature_map_study(encoders: Sequence, sample: dict, points_per_pair: int = 512, depth_tol: float = 0.05,
                      seed: int = 0, image_size: int | None = None, oracle: bool = False) -> dict:
    """PCA pictures and consistency scores of several encoders on one multi-view sample (contract dict).

    encoders: specs for :func:`spa_lite.load_encoder` or (name, module) pairs. ``oracle=True`` adds
    a last row :data:`ORACLE`: each pixel's world point, average-pooled to the last encoder's
    patch grid — what a perfectly 3D-consistent encoder at that resolution would score. Returns
    ``{"maps": name → RGB [V, h, w, 3], "scores": name → score dict, "explained": name → [3]}``.
    """
    from spa_lite.probe.run import resolve_encoder

    images = sample["rgb"]  # [V, 3, H, W]
    if image_size is not None and images.shape[-1] != image_size:
        images = F.interpolate(images, size=(image_size, image_size), mode="bilinear", align_corners=False)
    maps, scores, explained = {}, {}, {}
    for e in encoders:
        name, module = (e if isinstance(e, tuple) else (None, e))
        module, spec = resolve_encoder(module)
        name = name or spec
        fmap = patch_feature_maps(module, images)  # [V, D, h, w]
        maps[name], info = pca_rgb(fmap)
        explained[name] = [round(float(x), 4) for x in info["explained"]]
        scores[name] = consistency_score(fmap, sample["depth"], sample["K"], sample["cam2world"],
                                         points_per_pair=points_per_pair, depth_tol=depth_tol, seed=seed)
    if oracle:
        world = world_point_maps(sample["depth"], sample["K"], sample["cam2world"])  # [V, 3, H, W]
        grid = fmap.shape[-2:] if encoders else world.shape[-2:]
        world = F.adaptive_avg_pool2d(world, grid)
        maps[ORACLE], info = pca_rgb(world)
        explained[ORACLE] = [round(float(x), 4) for x in info["explained"]]
        scores[ORACLE] = consistency_score(world, sample["depth"], sample["K"], sample["cam2world"],
                                           points_per_pair=points_per_pair, depth_tol=depth_tol, seed=seed)
    return {"maps": maps, "scores": scores, "explained": explained}


def consistency_table(encoders: Sequence, dataset, samples: int = 4, points_per_pair: int = 512,
                      depth_tol: float = 0.05, seed: int = 0, oracle: bool = True):
    """Consistency scores averaged over the first ``samples`` samples of a dataset, one row per encoder.

    Columns: encoder, matched, random, difference, ratio (of the means), n_matched, samples.
    """
    import pandas as pd

    from spa_lite.probe.run import resolve_encoder

    check_range("samples", samples, 1, integer=True)
    n = min(samples, len(dataset))
    modules = []
    for e in encoders:
        name, module = (e if isinstance(e, tuple) else (None, e))
        module, spec = resolve_encoder(module)
        modules.append((name or spec, module))
    acc: dict[str, list[dict]] = {}
    for i in range(n):
        out = feature_map_study(modules, dataset[i], points_per_pair=points_per_pair, depth_tol=depth_tol,
                                seed=seed + i, oracle=oracle)
        for name, sc in out["scores"].items():
            acc.setdefault(name, []).append(sc)
    rows = []
    for name, scs in acc.items():
        m = sum(s["matched"] for s in scs) / len(scs)
        r = sum(s["random"] for s in scs) / len(scs)
        rows.append({"encoder": name, "matched": m, "random": r, "difference": m - r,
                     "ratio": m / r if r > 0 else None, "n_matched": sum(s["n_matched"] for s in scs), "samples": n})
    return pd.DataFrame(rows)


__all__ = ["consistency_table", "patch_feature_maps", "pca_rgb", "backproject", "project", "correspondences", "sample_features",
           "consistency_score", "world_point_maps", "plot_feature_maps", "feature_map_study", "ORACLE"]
