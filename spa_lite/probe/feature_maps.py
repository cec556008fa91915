"""Feature-map pictures (paper Fig. 5, Finding 7) and two multi-view scores with their controls.

Pictures: every view's patch tokens [V, D, h, w] are projected to 3 channels with *one*
PCA fitted jointly on all views' tokens (so a colour means the same feature direction in
every view), then each channel is scaled robustly: the 1st..99th percentile over all
views maps to [0, 1], values outside are clipped. Component signs are fixed (largest
loading positive) so pictures are reproducible.

Scores (definitions and conventions in :mod:`spa_lite.probe.correspondence`):

- **consistency** = matched − random-pair cosine similarity of centred features at pixels
  that depth and poses say are the same visible 3D point;
- **patch matching** = top-1 retrieval accuracy of the corresponding patch of the other view
  among all its patches, with chance = 1 / (patches per view).

Feature sources: encoders (their patch tokens) and, through the *same* scoring code on the
same patch grid, the controls — ``rgb_pixels`` (each patch's raw pixels, 3·p·p values),
``rgb_mean`` (its mean colour), ``position`` (its image coordinates, identical in every
view) — and the ``oracle`` (each patch's mean world point over its pixels with depth).
``oracle_l2`` is the same oracle retrieved by Euclidean distance: the cosine of centred positions
measures the direction from the scene's centroid, not proximity, so under cosine the oracle is
no ceiling (measured on 6 :class:`~spa_lite.probe.synthetic.SyntheticViews` scenes at 64 px, whose colour
is a smooth view-independent function of the world point: RGB pixels 0.46, the cosine oracle 0.36, the
L2 oracle 0.80); its consistency score equals ``oracle``'s. On the same scenes the consistency score
ranks image position (0.87) above the oracle (0.45): it is confounded, the matching accuracy less so.
Colour and position alone already score: a picture that "paints the same surface the same
colour" and a positive consistency are no evidence of 3D awareness by themselves.

:data:`CLAIM_RULE`: 3D consistency is claimed only above the raw-RGB control — the paired
bootstrap interval (same scenes, same pixel pairs / queries) of *source − RGB control* must lie
above 0 for both RGB controls. Intervals are 95 % percentile intervals of a cluster bootstrap
over scenes (:func:`spa_lite.stats.bootstrap_ci`; all pairs of a scene are resampled together).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from spa_lite.probe.correspondence import (SIMILARITIES, backproject, consistency_rows, consistency_score,
                                           correspondences, matching_rows, patch_matching_accuracy,
                                           patch_pairs, patch_size_of, pixel_pairs, project, sample_features)
from spa_lite.utils.validate import check_choice, check_range

RGB_PIXELS, RGB_MEAN, POSITION = "RGB pixels (control)", "RGB mean colour (control)", "image position (control)"
ORACLE, ORACLE_L2 = "3D position (oracle)", "3D position (oracle, L2 retrieval)"
CONTROLS = {"rgb_pixels": RGB_PIXELS, "rgb_mean": RGB_MEAN, "position": POSITION, "oracle": ORACLE,
            "oracle_l2": ORACLE_L2}
_OWN_SIMILARITY = {"oracle_l2": "l2"}  # sources retrieved with their own similarity, whatever the table's
RGB_CONTROLS = (RGB_PIXELS, RGB_MEAN)
CLAIM_RULE = ("3D consistency is claimed only above the raw-RGB control: the paired 95 % bootstrap interval "
              "(over scenes) of source − RGB control must exclude 0 from above for both RGB controls "
              "(per-patch pixels and mean colour)")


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


def world_point_maps(depth: torch.Tensor, K: torch.Tensor, cam2world: torch.Tensor) -> torch.Tensor:
    """A perfectly 3D-consistent reference "feature": each pixel's world point, [V, 3, H, W]."""
    return backproject(depth.double(), K.double(), cam2world.double()).permute(0, 3, 1, 2).float()


def control_feature_maps(control: str, sample: dict, images: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """A control's (or the oracle's) feature maps [V, D, h, w] on the patch grid ``grid`` = (h, w).

    ``images`` [V, 3, H', W'] are what the encoders see; the oracle uses ``sample``'s depth and poses.
    """
    check_choice("controls", control, list(CONTROLS))
    control = "oracle" if control == "oracle_l2" else control
    h, w = grid
    v = images.shape[0]
    if control == "rgb_pixels":  # [V, 3·p·p, h, w]
        p = patch_size_of(grid, tuple(images.shape[-2:]))
        return F.unfold(images.double(), p, stride=p).reshape(v, -1, h, w).float()
    if control == "rgb_mean":  # [V, 3, h, w]
        return F.adaptive_avg_pool2d(images.double(), grid).float()
    if control == "position":  # patch centres in [-1, 1], [V, 2, h, w]
        y = (torch.arange(h, dtype=torch.float64) + 0.5) / h * 2 - 1
        x = (torch.arange(w, dtype=torch.float64) + 0.5) / w * 2 - 1
        yy, xx = torch.meshgrid(y, x, indexing="ij")
        return torch.stack([xx, yy]).expand(v, 2, h, w).float()
    # oracle: the mean world point of each patch's pixels with depth; a patch without depth gets the
    # mean of all valid points (≈ 0 after centring, i.e. similar to nothing)
    depth = sample["depth"].double()
    p = patch_size_of(grid, tuple(depth.shape[-2:]))
    world = world_point_maps(depth, sample["K"], sample["cam2world"]).double()  # [V, 3, H, W]
    valid = (depth > 0).double()[:, None]  # [V, 1, H, W]
    sums = F.avg_pool2d(world * valid, p) * p * p
    counts = F.avg_pool2d(valid, p) * p * p
    fill = (world * valid).sum(dim=(0, 2, 3)) / valid.sum().clamp_min(1.0)  # [3]
    return torch.where(counts > 0, sums / counts.clamp_min(1.0), fill[None, :, None, None]).float()


def _images(sample: dict, image_size: int | None) -> torch.Tensor:
    images = sample["rgb"]  # [V, 3, H, W]
    if image_size is not None and images.shape[-1] != image_size:
        images = F.interpolate(images, size=(image_size, image_size), mode="bilinear", align_corners=False)
    return images


@dataclass
class Source:
    """A feature source of the table: an encoder, a control or the oracle."""

    name: str  # row name (an encoder spec, or a CONTROLS value)
    kind: str  # encoder | control | oracle
    maps: Callable  # (images [V, 3, H, W], sample, grid (h, w)) → feature maps [V, D, h, w]
    grid: Callable | None = None  # encoders: (H, W) → their patch grid (h, w)
    similarity: str | None = None  # patch-matching similarity if not the table's (oracle_l2: "l2")


def feature_sources(encoders: Sequence, controls: Sequence[str] = ()) -> list[Source]:
    """One :class:`Source` per encoder spec / (name, module) pair, then per control key (in order)."""
    from spa_lite.probe.run import resolve_encoder

    for c in controls:
        check_choice("controls", c, list(CONTROLS))
    out = []
    for e in encoders:
        name, module = (e if isinstance(e, tuple) else (None, e))
        module, spec = resolve_encoder(module)
        out.append(Source(name or spec, "encoder", lambda im, s, g, m=module: patch_feature_maps(m, im),
                          lambda hh, ww, m=module: tuple(m.grid_size(hh, ww))))
    for c in controls:
        out.append(Source(CONTROLS[c], "oracle" if c.startswith("oracle") else "control",
                          lambda im, s, g, c=c: control_feature_maps(c, s, im, g), similarity=_OWN_SIMILARITY.get(c)))
    return out


def _encoder_grid(sources: list[Source], images: torch.Tensor, patch_size: int | None) -> tuple[int, int]:
    """The patch grid of the first encoder, or images / ``patch_size`` when there is none."""
    for src in sources:
        if src.grid is not None:
            return src.grid(images.shape[-2], images.shape[-1])
    if patch_size is None:
        raise ValueError("patch_size=None: without an encoder the controls need a patch_size")
    check_range("patch_size", patch_size, 1, integer=True)
    return images.shape[-2] // patch_size, images.shape[-1] // patch_size


def feature_map_study(encoders: Sequence, sample: dict, points_per_pair: int = 512, depth_tol: float = 0.05,
                      seed: int = 0, image_size: int | None = None, controls: Sequence[str] = (),
                      patch_size: int | None = None, similarity: str = "cosine") -> dict:
    """PCA pictures and both scores of encoders and controls on one multi-view sample (contract dict).

    encoders: specs for :func:`spa_lite.load_encoder` or (name, module) pairs; ``controls``: keys of
    :data:`CONTROLS`, computed on the first encoder's patch grid (or ``patch_size``). Returns
    ``{"maps": name → RGB [V, h, w, 3], "scores": name → {consistency_score keys, accuracy, chance,
    n_queries}, "explained": name → [3], "kinds": name → encoder | control | oracle}``.
    """
    sources = feature_sources(encoders, controls)
    images = _images(sample, image_size)
    grid = _encoder_grid(sources, images, patch_size)
    maps, scores, explained, kinds = {}, {}, {}, {}
    for src in sources:
        name, kind = src.name, src.kind
        fmap = src.maps(images, sample, grid)  # [V, D, h, w]
        maps[name], info = pca_rgb(fmap)
        explained[name] = [round(float(x), 4) for x in info["explained"]]
        kinds[name] = kind
        scores[name] = consistency_score(fmap, sample["depth"], sample["K"], sample["cam2world"],
                                         points_per_pair=points_per_pair, depth_tol=depth_tol, seed=seed)
        scores[name].update(patch_matching_accuracy(fmap, sample["depth"], sample["K"], sample["cam2world"],
                                                    depth_tol=depth_tol, similarity=src.similarity or similarity))
    return {"maps": maps, "scores": scores, "explained": explained, "kinds": kinds}


@dataclass
class ScoreRows:
    """Per-unit scores of every source on the same units: pixel pairs (consistency) and queries (matching)."""

    kinds: dict[str, str]  # source name → encoder | control | oracle
    pair_scene: np.ndarray  # [M] scene id of each pixel pair
    query_scene: np.ndarray  # [Q] scene id of each query patch
    chance: np.ndarray  # [Q] 1 / candidates of each query
    matched: dict[str, np.ndarray] = field(default_factory=dict)  # name → [M] matched cosine
    random: dict[str, np.ndarray] = field(default_factory=dict)  # name → [M] random-pair cosine
    hits: dict[str, np.ndarray] = field(default_factory=dict)  # name → [Q] expected top-1 hit
    samples: int = 0  # samples scored

    def per_sample(self):
        """One row per (source, scene): means of the scene's pairs and queries (pandas)."""
        import pandas as pd

        rows = []
        for name in self.kinds:
            for sc in dict.fromkeys(self.pair_scene.tolist()):
                pm, qm = self.pair_scene == sc, self.query_scene == sc
                rows.append({"source": name, "kind": self.kinds[name], "scene": sc, "n_pixel_pairs": int(pm.sum()),
                             "matched": float(self.matched[name][pm].mean()),
                             "random": float(self.random[name][pm].mean()),
                             "consistency": float((self.matched[name][pm] - self.random[name][pm]).mean()),
                             "n_queries": int(qm.sum()),
                             "accuracy": float(self.hits[name][qm].mean()) if qm.any() else None})
        return pd.DataFrame(rows)


def collect_scores(encoders: Sequence, dataset, samples: int = 4, points_per_pair: int = 512,
                   depth_tol: float = 0.05, seed: int = 0, controls: Sequence[str] = tuple(CONTROLS),
                   image_size: int | None = None, patch_size: int | None = None,
                   similarity: str = "cosine") -> ScoreRows:
    """Both scores of every source on the first ``samples`` samples of a dataset, unit by unit.

    Sample i draws its pixel pairs with seed ``seed + i``; pairs and queries depend only on the
    geometry, so every source is scored on the same units (what makes paired intervals valid).
    All sources must share one patch grid.
    """
    check_range("samples", samples, 1, integer=True)
    check_range("points_per_pair", points_per_pair, 1, integer=True)
    check_range("depth_tol", depth_tol, 0.0, lo_inclusive=False)
    check_choice("similarity", similarity, SIMILARITIES)
    sources = feature_sources(encoders, controls)
    if not sources:
        raise ValueError("encoders=[] and controls=[]: name at least one feature source")
    n = min(samples, len(dataset))
    pair_scene, query_scene, chance = [], [], []
    acc = {key: {src.name: [] for src in sources} for key in ("matched", "random", "hits")}
    for i in range(n):
        s = dataset[i]
        images = _images(s, image_size)
        grid = _encoder_grid(sources, images, patch_size)
        pairs = pixel_pairs(s["depth"], s["K"], s["cam2world"], points_per_pair, depth_tol, seed + i)
        patches = patch_pairs(s["depth"], s["K"], s["cam2world"], grid, depth_tol)
        scene = str(s.get("scene_id", i))
        pair_scene += [scene] * len(pairs["view_a"])
        query_scene += [scene] * len(patches["query"])
        chance += [1.0 / int(patches["candidates"])] * len(patches["query"])
        for src in sources:
            name, fmap = src.name, src.maps(images, s, grid)
            if tuple(fmap.shape[-2:]) != grid:
                raise ValueError(f"encoders: {name!r} has a {tuple(fmap.shape[-2:])} patch grid, the table's "
                                 f"is {grid}; allowed: sources with one patch grid")
            m, r = consistency_rows(fmap, pairs, tuple(s["depth"].shape[-2:]))
            acc["matched"][name].append(m.numpy())
            acc["random"][name].append(r.numpy())
            acc["hits"][name].append(matching_rows(fmap, patches, similarity=src.similarity or similarity).numpy())
    if not pair_scene or not query_scene:
        raise ValueError(f"samples={samples}: no pixel or patch of any view is visible in another view")
    cat = {key: {name: np.concatenate(v) for name, v in d.items()} for key, d in acc.items()}
    return ScoreRows(kinds={src.name: src.kind for src in sources}, pair_scene=np.asarray(pair_scene),
                     query_scene=np.asarray(query_scene), chance=np.asarray(chance), matched=cat["matched"],
                     random=cat["random"], hits=cat["hits"], samples=n)


def summarise_scores(rows: ScoreRows, n_boot: int = 2000, level: float = 0.95, seed: int = 0):
    """The table: one row per source, both scores with cluster-bootstrap intervals over scenes, chance,
    and for non-RGB sources the paired difference to the strongest RGB control and the claim (:data:`CLAIM_RULE`)."""
    import pandas as pd

    from spa_lite.stats import bootstrap_ci, paired_difference

    check_range("n_boot", n_boot, 1, integer=True)
    check_range("level", level, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)
    boot = dict(n_boot=n_boot, level=level, seed=seed)
    diff = {name: rows.matched[name] - rows.random[name] for name in rows.kinds}
    values = {"consistency": (diff, rows.pair_scene), "accuracy": (rows.hits, rows.query_scene)}
    rgb = [n for n in RGB_CONTROLS if n in rows.kinds]
    out = []
    for name, kind in rows.kinds.items():
        rec = {"source": name, "kind": kind}
        for score, (vals, groups) in values.items():
            ci = bootstrap_ci(vals[name], groups, **boot)
            rec.update({score: ci.estimate, f"{score}_lo": ci.lo, f"{score}_hi": ci.hi})
            if score == "consistency":
                rec.update(matched=float(rows.matched[name].mean()), random=float(rows.random[name].mean()))
            else:
                rec["chance"] = float(rows.chance.mean())
        for score, (vals, groups) in values.items():
            rec.update({f"{score}_vs_rgb": None, f"{score}_vs_rgb_lo": None, f"{score}_vs_rgb_hi": None,
                        f"rgb_ref_{score}": None, f"claim_{score}": None})
            if not rgb or name in rgb:
                continue
            ds = {r: paired_difference(vals[name], vals[r], groups, **boot) for r in rgb}
            ref = max(rgb, key=lambda r: float(vals[r].mean()))  # the stronger RGB control on this score
            rec.update({f"{score}_vs_rgb": ds[ref].estimate, f"{score}_vs_rgb_lo": ds[ref].lo,
                        f"{score}_vs_rgb_hi": ds[ref].hi, f"rgb_ref_{score}": ref,
                        f"claim_{score}": bool(all(d.lo > 0 for d in ds.values()))})
        rec.update(samples=rows.samples, scenes=len(np.unique(rows.pair_scene)), n_pixel_pairs=len(rows.pair_scene),
                   n_queries=len(rows.query_scene), level=level)
        out.append(rec)
    return pd.DataFrame(out)


def consistency_table(encoders: Sequence, dataset, samples: int = 4, points_per_pair: int = 512,
                      depth_tol: float = 0.05, seed: int = 0, controls: Sequence[str] = tuple(CONTROLS),
                      n_boot: int = 2000, level: float = 0.95, similarity: str = "cosine"):
    """:func:`collect_scores` then :func:`summarise_scores` (bootstrap seeded by ``seed``): the table."""
    rows = collect_scores(encoders, dataset, samples, points_per_pair, depth_tol, seed, controls,
                          similarity=similarity)
    return summarise_scores(rows, n_boot=n_boot, level=level, seed=seed)


def format_table(table) -> str:
    """Markdown of :func:`summarise_scores`'s table, with the claim rule under it."""
    from spa_lite.probe.run import display_name

    def ci(r, k, signed=False):
        if r[k] is None or r[k] != r[k]:
            return "–"
        f = "{:+.3f}" if signed else "{:.3f}"
        return f"{f.format(r[k])} [{f.format(r[k + '_lo'])}, {f.format(r[k + '_hi'])}]"

    def claim(r, k):
        c = r[f"claim_{k}"]
        return "–" if c is None or c != c else ("yes" if c else "no")  # None / NaN: an RGB control itself

    lvl = int(round(100 * float(table["level"].iloc[0])))
    lines = [f"| source | kind | consistency (matched − random) [{lvl} % CI] | − RGB (paired) | above RGB | "
             f"patch matching top-1 [{lvl} % CI] | − RGB (paired) | above RGB | chance |",
             "|---|---|---|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        lines.append(f"| {display_name(r['source'])} | {r['kind']} | {ci(r, 'consistency')} | "
                     f"{ci(r, 'consistency_vs_rgb', True)} | {claim(r, 'consistency')} | {ci(r, 'accuracy')} | "
                     f"{ci(r, 'accuracy_vs_rgb', True)} | {claim(r, 'accuracy')} | {r['chance']:.4f} |")
    t0 = table.iloc[0]
    lines.append(f"\n{int(t0['scenes'])} scenes, {int(t0['n_pixel_pairs'])} pixel pairs, {int(t0['n_queries'])} "
                 f"query patches; intervals: bootstrap over scenes; '− RGB' against the stronger RGB control. "
                 f"Rule: {CLAIM_RULE}.")
    if int(t0["scenes"]) < 10:
        lines.append(f"Only {int(t0['scenes'])} scenes: a bootstrap over so few units understates the uncertainty.")
    return "\n".join(lines)


def plot_scores(table, title: str | None = None):
    """Both scores per source with their intervals (two panels), chance and the RGB controls marked."""
    import matplotlib.pyplot as plt

    from spa_lite.probe.run import display_name

    colours = {"encoder": "tab:blue", "control": "tab:gray", "oracle": "tab:green"}
    names = [display_name(n) for n in table["source"]]
    y = np.arange(len(table))[::-1]
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 0.45 * len(table) + 1.6), sharey=True)
    panels = (("consistency", "consistency: matched − random cosine"),
              ("accuracy", "patch matching: top-1 accuracy (fraction of queries)"))
    for ax, (k, label) in zip(axes, panels):
        for kind, c in colours.items():
            m = (table["kind"] == kind).to_numpy()
            if m.any():
                est = table.loc[m, k].to_numpy(dtype=float)
                err = np.stack([est - table.loc[m, f"{k}_lo"].to_numpy(dtype=float),
                                table.loc[m, f"{k}_hi"].to_numpy(dtype=float) - est])
                ax.errorbar(est, y[m], xerr=err, fmt="o", color=c, capsize=3, label=kind)
        for r in (n for n in RGB_CONTROLS if n in set(table["source"])):
            ax.axvline(float(table.loc[table["source"] == r, k].iloc[0]), color="tab:gray", ls=":", lw=1)
        if k == "accuracy":
            ax.axvline(float(table["chance"].iloc[0]), color="tab:red", ls="--", lw=1, label="chance")
        ax.set_xlabel(label, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, names, fontsize=8)
    axes[1].legend(fontsize=8, loc="upper right")
    lvl = int(round(100 * float(table["level"].iloc[0])))
    fig.suptitle(title or f"Feature-map scores, {lvl} % intervals over {int(table['scenes'].iloc[0])} scenes "
                 f"(dotted: RGB controls)", fontsize=10)
    fig.tight_layout()
    return fig


def check_parameters(encoders: Sequence, controls: Sequence[str], views: int, scenes: int, score_samples: int,
                     points_per_pair: int, depth_tol: float, similarity: str, n_boot: int, level: float) -> None:
    """Validate notebook 03's parameters before any work (ValueError naming the parameter)."""
    if not isinstance(encoders, (list, tuple)) or not isinstance(controls, (list, tuple)):
        raise ValueError(f"encoders={encoders!r} and controls={controls!r} must be lists")
    if not encoders and not controls:
        raise ValueError("encoders=[] and controls=[]: name at least one feature source")
    for c in controls:
        check_choice("controls", c, list(CONTROLS))
    check_range("views", views, 2, integer=True)
    check_range("scenes", scenes, 1, integer=True)
    check_range("score_samples", score_samples, 1, integer=True)
    check_range("points_per_pair", points_per_pair, 1, integer=True)
    check_range("depth_tol", depth_tol, 0.0, lo_inclusive=False)
    check_choice("similarity", similarity, SIMILARITIES)
    check_range("n_boot", n_boot, 1, integer=True)
    check_range("level", level, 0.0, 1.0, lo_inclusive=False, hi_inclusive=False)


def plot_feature_maps(images: torch.Tensor, maps: dict[str, torch.Tensor], scores: dict[str, dict] | None = None,
                      title: str | None = None):
    """Grid: the RGB views on top, then one row of PCA pictures per source, its scores in the row label.

    images [V, 3, H, W]; maps: name → RGB [V, h, w, 3]. Returns the matplotlib figure.
    """
    import matplotlib.pyplot as plt

    from spa_lite.probe.run import display_name

    v = images.shape[0]
    rows = 1 + len(maps)
    fig, axes = plt.subplots(rows, v, figsize=(1.9 * v + 1.6, 1.9 * rows), squeeze=False)
    for j in range(v):
        axes[0, j].imshow(images[j].permute(1, 2, 0).clamp(0, 1).cpu().numpy())
        axes[0, j].set_title(f"view {j}", fontsize=9)
    axes[0, 0].set_ylabel("RGB input", fontsize=9)
    for i, (name, rgb) in enumerate(maps.items(), start=1):
        for j in range(v):
            axes[i, j].imshow(rgb[j].cpu().numpy(), interpolation="nearest")
        label = display_name(name).replace(" (", "\n(")
        sc = (scores or {}).get(name)
        if sc:
            label += f"\nconsist. {sc['difference']:+.2f}"
            if "accuracy" in sc:
                label += f"\nmatch {sc['accuracy']:.2f} (ch. {sc['chance']:.3f})"
        axes[i, 0].set_ylabel(label, fontsize=7)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


__all__ = ["Source", "consistency_table", "collect_scores", "summarise_scores", "format_table", "ScoreRows",
           "check_parameters", "plot_scores", "feature_sources", "control_feature_maps", "patch_feature_maps",
           "pca_rgb",
           "backproject", "project", "correspondences", "sample_features", "consistency_score",
           "patch_matching_accuracy", "world_point_maps", "plot_feature_maps", "feature_map_study",
           "CONTROLS", "RGB_CONTROLS", "CLAIM_RULE", "ORACLE", "ORACLE_L2", "RGB_PIXELS", "RGB_MEAN", "POSITION"]
