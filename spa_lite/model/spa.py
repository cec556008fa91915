"""SPAModel: masked ViT → upsampled feature maps → feature volume → heads → NeuS render → losses.

The whole of the paper's Sec. 2 in one module, each step a small swappable part::

    latent, mask = encoder.readout_map(images, mask_ratio)      # [B·V, 2D, H/P, W/P]
    maps = upsampler(latent)                                    # [B·V, C, H, W]
    volume = FeatureVolume(maps, K, cam2world, bounds)          # [B, dim, X, Y, Z]
    sdf, sh, semantic = VolumeHeads(volume)
    rays → render_rays (NeuS) → spa_losses

Frames: the volume is built in metres in the dataset's world frame; rendering and the
depth/SDF losses run in a working frame that divides every length by the sample's mean valid
depth when ``rescale_rays`` is on (the reference code's choice, so that thresholds like
t = 0.05 and near ≥ 0.1 are relative to the scene's scale), and in metres otherwise. The
reported ``metric/depth_rmse`` is always in metres (z-depth); ``metric/depth_abs_rel`` is
scale-free.

Colour parametrisation: the heads' DC SH output is multiplied by ``sh_scale`` = 1/C0 ≈ 3.54 so that
a unit DC output moves the colour logit by 1; the l ≥ 1 outputs keep gain 1 and start at zero
(``sh_scale_terms="dc"``; see model/heads.py for the measured shortcut of scaling all terms).

Scene box and working frame (``bounds_mode``): ``"depth"`` is the paper's dynamic box from the
sample's own depth maps, with rays rescaled by the sample's mean valid depth (reference code);
``"cameras"`` is leak-free: the box spans the views' frusta between a per-family near / far depth
and rays are rescaled by a per-family mean depth, all three from the *training split's* depth
statistics (``depth_stats``, filled in by :func:`spa_lite.pretrain.run`), so a rendered-depth gain
can only come from the images and poses.

Contract: ``forward(batch, generator) -> {"loss", "loss/<name>", "metric/<name>"}``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

import torch
import torch.nn as nn

from spa_lite.losses import (FreeSpaceLoss, FreeSpaceReading, LossConfig, SdfBand, SemanticLossKind, band_threshold,
                             spa_losses)
from spa_lite.model.diagnostics import geometry_diagnostics, view_dependence, voxel_edge
from spa_lite.model.encoder import ViTEncoder
from spa_lite.model.heads import ShScaleTerms, VolumeHeads
from spa_lite.model.teacher import ClassEmbeddingTeacher, TeacherKind, build_teacher, teacher_features_at_rays
from spa_lite.model.upsample import FeatureUpsampler
from spa_lite.model.volume import FeatureVolume, camera_bounds, scene_bounds
from spa_lite.render.neus import RenderConfig, Sharpness, render_in_chunks, render_rays
from spa_lite.render.rays import all_pixel_index, gather_pixels, rays_from_pixels, sample_pixels
from spa_lite.render.sh import C0, ColorMode
from spa_lite.utils.validate import check_choice, check_range


@dataclass
class SPAConfig:
    """SPA pre-training model (defaults = the ``tiny`` CPU sizes; ``spa_lite.configs.PRESETS`` holds the
    paper's). Rendering and the losses are sub-configs (``render``, ``loss``), each field declared once."""

    mask_ratio: float = 0.5  # MAE-style share of masked patches in training (paper 0.5)
    feature_source: Literal["encoder", "rgb"] = "encoder"  # "rgb": raw pixels as the feature maps (a control)
    feature_dim: int = 32  # channels of the upsampled per-view feature maps
    upsample_hidden: int = 64  # channels after the first upsampling layer
    grid_x: int = 32  # X voxels (paper 128)
    grid_y: int = 32  # Y voxels (paper 128)
    grid_z: int = 16  # Z voxels (paper 32)
    volume_dim: int = 32  # channels of the feature volume (reference 64)
    attn_heads: int = 4  # deformable-attention heads (paper 8)
    attn_points: int = 4  # sampling points per head and view (paper 5)
    key_from_values: bool = False  # also q·k(sampled value) in the attention logits (off = Deformable DETR)
    view_variance: bool = False  # add the features' variance across views per voxel (MVS cue; not in the paper)
    bounds_mode: Literal["depth", "cameras"] = "depth"  # box + ray scale from the sample's depth (paper) or leak-free
    bounds_percentile: float = 0.5  # scene box from the p-th..(100-p)-th depth-point percentiles
    bounds_margin: float = 0.1  # box widened by this share of its extent on each side
    depth_stats: dict[str, list[float]] | None = None  # "cameras": family → [near, far, mean] m (train split)
    head_hidden: int = 32  # width of the shallow 3D CNN of the heads
    sdf_init_bias: float = 0.0  # initial SDF output bias
    sh_scale: float = 1.0 / C0  # DC SH coefficient = sh_scale × head output (1/C0: unit DC gain; 1 = raw)
    sh_scale_terms: ShScaleTerms = "dc"  # "dc": gain on DC only, l>=1 start at 0; "all": every term (old)
    semantic_dim: int = 16  # C of the semantic volume = teacher channels (RADIO: 1280)
    teacher: TeacherKind = "class_embedding"  # "class_embedding" (labels; offline default) or "random_conv"
    teacher_seed: int = 0  # seed of the frozen teacher
    num_classes: int = 0  # classes of the class-embedding teacher; 0 = len(spa_lite.data.CLASS_NAMES)
    rays_per_view: int = 256  # rays sampled per view and step (paper 512)
    init_inv_s: float = 20.0  # initial learnable NeuS sharpness s (NeuS: exp(10·0.3))
    near_min: float = 0.1  # smallest ray near distance, working-frame units
    rescale_rays: bool = True  # work in lengths / mean valid depth (reference) instead of metres
    render_chunk: int = 4096  # rays per chunk in render_images
    render: RenderConfig = dataclasses.field(default_factory=RenderConfig)  # ray sampling and shading
    loss: LossConfig = dataclasses.field(default_factory=LossConfig)  # which losses, their weights and bands

    def __post_init__(self) -> None:
        check_range("mask_ratio", self.mask_ratio, 0.0, 1.0, hi_inclusive=False)
        for name in ("feature_dim", "upsample_hidden", "grid_x", "grid_y", "grid_z", "volume_dim", "attn_heads",
                     "attn_points", "head_hidden", "semantic_dim", "rays_per_view", "render_chunk"):
            check_range(name, getattr(self, name), 1, integer=True)
        check_range("num_classes", self.num_classes, 0, integer=True)
        check_range("near_min", self.near_min, 0.0)
        check_range("teacher_seed", self.teacher_seed, 0, integer=True)
        if self.volume_dim % self.attn_heads:
            raise ValueError(f"volume_dim={self.volume_dim} must be divisible by attn_heads={self.attn_heads}")
        check_choice("teacher", self.teacher, ["class_embedding", "random_conv"])
        check_range("init_inv_s", self.init_inv_s, 0.0, lo_inclusive=False)
        check_range("sh_scale", self.sh_scale, 0.0, lo_inclusive=False)
        for name, cls in (("render", RenderConfig), ("loss", LossConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}={getattr(self, name)!r} must be a {cls.__name__}")
        check_range("bounds_percentile", self.bounds_percentile, 0.0, 50.0, hi_inclusive=False)
        check_range("bounds_margin", self.bounds_margin, 0.0)
        check_choice("bounds_mode", self.bounds_mode, ["depth", "cameras"])
        check_choice("feature_source", self.feature_source, ["encoder", "rgb"])
        check_choice("sh_scale_terms", self.sh_scale_terms, ["dc", "all"])
        if self.depth_stats is not None:
            if not isinstance(self.depth_stats, dict) or not self.depth_stats:
                raise ValueError(f"depth_stats={self.depth_stats!r} must be a non-empty dict family → [near, far, mean]")
            for fam, v in self.depth_stats.items():
                ok = isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v)
                if not ok or not (0 < v[0] < v[1] and v[0] <= v[2] <= v[1]):
                    raise ValueError(f"depth_stats[{fam!r}]={v!r} must be [near, far, mean] metres with "
                                     f"0 < near <= mean <= far and near < far")

    @property
    def grid(self) -> tuple[int, int, int]:
        return self.grid_x, self.grid_y, self.grid_z


BATCH_KEYS = ("rgb", "depth", "K", "cam2world")


class SPAModel(nn.Module):
    def __init__(self, encoder: ViTEncoder, cfg: SPAConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or SPAConfig()
        self.encoder = encoder
        d, p = encoder.embed_dim, encoder.patch_size
        self.upsampler = FeatureUpsampler(2 * d, cfg.feature_dim, p, cfg.upsample_hidden)
        value_dim = 3 if cfg.feature_source == "rgb" else cfg.feature_dim  # the rgb control skips the encoder
        self.volume = FeatureVolume(cfg.grid, cfg.volume_dim, value_dim, cfg.attn_heads, cfg.attn_points,
                                    cfg.key_from_values, cfg.view_variance)
        sem_dim = cfg.semantic_dim if cfg.loss.semantic_loss else 0
        self.heads = VolumeHeads(cfg.volume_dim, cfg.head_hidden, cfg.render.l_max, sem_dim, cfg.sdf_init_bias, cfg.sh_scale,
                                 cfg.sh_scale_terms)
        self.sharpness = Sharpness(cfg.init_inv_s)
        self.teacher = None
        if cfg.loss.semantic_loss:
            n_cls = cfg.num_classes
            if n_cls == 0:
                from spa_lite.data.classes import NUM_CLASSES

                n_cls = NUM_CLASSES
            self.teacher = build_teacher(cfg.teacher, cfg.semantic_dim, n_cls, cfg.teacher_seed)
        self.loss_cfg, self.render_cfg = cfg.loss, cfg.render

    def train(self, mode: bool = True) -> "SPAModel":
        super().train(mode)
        if self.teacher is not None:
            self.teacher.eval()  # frozen, always
        return self

    # -- steps -----------------------------------------------------------------------------
    def check_batch(self, batch: dict[str, Any]) -> None:
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise ValueError(f"batch lacks keys {missing}; a batch needs {list(BATCH_KEYS)} (+ 'semantic')")
        rgb = batch["rgb"]
        if rgb.ndim != 5 or rgb.shape[2] != 3:
            raise ValueError(f"batch['rgb'] must be [B, V, 3, H, W], got {tuple(rgb.shape)}")
        b, v, _, h, w = rgb.shape
        if tuple(batch["depth"].shape) != (b, v, h, w):
            raise ValueError(f"batch['depth'] must be [B, V, H, W] = {(b, v, h, w)}, got {tuple(batch['depth'].shape)}")
        if self.teacher is not None and self.teacher.uses_labels and "semantic" not in batch:
            raise ValueError("teacher='class_embedding' needs batch['semantic']")

    def feature_maps(self, rgb: torch.Tensor, mask_ratio: float, generator: torch.Generator | None
                     ) -> torch.Tensor:
        """[B, V, 3, H, W] → upsampled feature maps [B, V, C, H, W] (the images themselves for the
        ``feature_source="rgb"`` control)."""
        if self.cfg.feature_source == "rgb":
            return rgb
        b, v, _, h, w = rgb.shape
        # the read-out concat([patch tokens, CLS]) of encoder.readout_map, without forming it: the
        # upsampler's first conv takes the per-image-constant [CLS] half as one product per image
        o = self.encoder.forward_encoder(rgb.flatten(0, 1), mask_ratio=mask_ratio, generator=generator)
        tok, (gh, gw) = o["patch_tokens"], o["grid"]
        patch_map = tok.transpose(1, 2).reshape(tok.shape[0], tok.shape[2], gh, gw)
        return self.upsampler.forward_split(patch_map, o["cls"]).reshape(b, v, -1, h, w)

    def family_depths(self, batch: dict[str, Any]) -> torch.Tensor:
        """``bounds_mode="cameras"``: [B, 3] = (near, far, mean) metres of each sample's family."""
        stats = self.cfg.depth_stats
        if stats is None:
            raise ValueError("bounds_mode='cameras' needs depth_stats (family → [near, far, mean]); "
                             "spa_lite.pretrain.run fills it from the training split, or pass depth_stats=...")
        b = batch["rgb"].shape[0]
        fams = batch.get("family", ["*"] * b)
        fams = [fams] * b if isinstance(fams, str) else list(fams)
        rows = []
        for f in fams:
            key = f if f in stats else "*" if "*" in stats else None
            if key is None:
                raise ValueError(f"family={f!r} has no entry in depth_stats (known: {sorted(stats)}); "
                                 f"the model was trained on other families")
            rows.append(stats[key])
        return torch.tensor(rows, device=batch["rgb"].device, dtype=batch["K"].dtype)

    def build_volume(self, batch: dict[str, Any], mask_ratio: float, generator: torch.Generator | None = None,
                     maps: torch.Tensor | None = None) -> dict[str, Any]:
        """Volumes and frames of a batch: ``sdf``/``sh``/``semantic`` volumes, ``bounds`` (metres),
        ``scale`` [B] (working frame = metres / scale) and ``seen`` [B, X·Y·Z]. ``maps`` replaces
        the encoder's feature maps (for controls such as the mean-feature ablation)."""
        rgb, depth, K, c2w = (batch[k] for k in BATCH_KEYS)
        if self.cfg.bounds_mode == "cameras":
            fam = self.family_depths(batch)  # [B, 3]
            bounds = camera_bounds(K, c2w, rgb.shape[-2], rgb.shape[-1], fam[:, 0], fam[:, 1], self.cfg.bounds_margin)
            mean = fam[:, 2]
        else:
            bounds = scene_bounds(depth, K, c2w, self.cfg.bounds_percentile, self.cfg.bounds_margin)
            valid = depth > 0
            n = valid.flatten(1).sum(1)
            mean = (depth * valid).flatten(1).sum(1) / n.clamp(min=1)
            mean = torch.where(n > 0, mean, torch.ones_like(mean))
        if maps is None:
            maps = self.feature_maps(rgb, mask_ratio, generator)
        volume, info = self.volume(maps, K, c2w, bounds)
        out = dict(self.heads(volume), bounds=bounds, seen=info["seen"])
        out["scale"] = mean if self.cfg.rescale_rays else torch.ones_like(mean)
        return out

    def forward(self, batch: dict[str, Any], generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        self.check_batch(batch)
        cfg = self.cfg
        rgb, depth, K, c2w = (batch[k] for k in BATCH_KEYS)
        b, v, _, h, w = rgb.shape
        vol = self.build_volume(batch, cfg.mask_ratio if self.training else 0.0, generator)
        scale = vol["scale"]
        pix = sample_pixels(depth, cfg.rays_per_view, generator)  # [B, V, R]
        rays = rays_from_pixels(pix, w, K, c2w, depth, vol["bounds"], scale, cfg.near_min)
        box = vol["bounds"] / scale[:, None, None]
        inv_s = self.sharpness()
        render = render_rays(vol["sdf"], vol["sh"], vol["semantic"], box, rays, inv_s, self.render_cfg,
                             jitter=self.training, generator=generator, need_grad=True)
        voxel = voxel_edge(box, cfg.grid)  # [B], working frame
        target = {"rgb": gather_pixels(rgb, rays), "depth": rays.depth, "valid": rays.valid, "hit": rays.hit,
                  "semantic": None, "voxel": voxel}
        if self.teacher is not None:
            target["semantic"] = teacher_features_at_rays(self.teacher, rgb, batch.get("semantic"), rays)
        out = spa_losses(render, target, self.loss_cfg)
        out.update(self._metrics(render, target, rays, scale, inv_s, vol["seen"]))
        out.update(geometry_diagnostics(render, rays.depth, rays.valid, band_threshold(self.loss_cfg, voxel), voxel))
        if cfg.render.color_mode == "sh":
            out.update(view_dependence(vol["sh"].detach(), box, rays.origins, rays.directions,
                                       render["depth"].detach(), rays.hit, cfg.render.l_max))
        return out

    @torch.no_grad()
    def _metrics(self, render, target, rays, scale, inv_s, seen) -> dict[str, torch.Tensor]:
        hit, valid = target["hit"], target["valid"]
        mse = ((render["rgb"] - target["rgb"]) ** 2).mean(-1)[hit].mean()
        d_hat, d = render["depth"][valid], target["depth"][valid]
        z_err = (d_hat - d) / rays.z_to_ray[valid] * scale[:, None].expand_as(valid)[valid]  # metres, z-depth
        nan = torch.tensor(float("nan"), device=mse.device)
        return {
            "metric/psnr": -10.0 * torch.log10(mse.clamp(min=1e-10)) if hit.any() else nan,
            "metric/depth_abs_rel": ((d_hat - d).abs() / d).mean() if valid.any() else nan,
            "metric/depth_rmse": z_err.pow(2).mean().sqrt() if valid.any() else nan,
            "metric/inv_s": inv_s.detach(),
            "metric/acc": render["acc"][valid].mean() if valid.any() else nan,
            "metric/seen_voxels": seen.float().mean(),
        }

    @torch.no_grad()
    def render_images(self, batch: dict[str, Any], chunk: int | None = None, features: str = "image",
                      source_views: list[int] | None = None, target_views: list[int] | None = None
                      ) -> dict[str, torch.Tensor]:
        """Full-image renders without masking: ``rgb`` [B, V, 3, H, W], ``depth`` [B, V, H, W]
        (z-depth, metres), ``acc`` [B, V, H, W], ``semantic`` [B, V, C, H, W] and, for the
        class-embedding teacher, ``semantic_class`` [B, V, H, W] (nearest class embedding).

        ``features="mean"`` is the mean-feature ablation: every view's feature map replaced by its
        own spatial mean, so the volume sees no image layout (only a per-view summary, the poses
        and — in ``bounds_mode="depth"`` — the depth-derived box). ``source_views`` builds the
        volume from those views only (their images, poses and, for the depth box, depth) and
        still renders every view: the others are novel views. ``target_views`` renders only those
        views (outputs then have ``len(target_views)`` views, in that order).
        """
        self.check_batch(batch)
        if features not in ("image", "mean"):
            raise ValueError(f"features={features!r} is not allowed; choose one of ['image', 'mean']")
        was_training = self.training
        self.eval()
        try:
            rgb = batch["rgb"]
            b, n_views, _, h, w = rgb.shape

            def subset(name: str, views: list[int] | None) -> dict[str, Any]:
                if views is None:
                    return batch
                if not views or any(not 0 <= i < n_views for i in views):
                    raise ValueError(f"{name}={views!r} must be a non-empty list of view indices in [0, {n_views})")
                idx = torch.as_tensor(views, device=rgb.device)
                return {**batch, **{k: batch[k][:, idx] for k in BATCH_KEYS}}

            src, tgt = subset("source_views", source_views), subset("target_views", target_views)
            K, c2w, depth = tgt["K"], tgt["cam2world"], tgt["depth"]
            v = K.shape[1]
            maps = self.feature_maps(src["rgb"], 0.0, None)
            if features == "mean":
                maps = maps.mean(dim=(-2, -1), keepdim=True).expand_as(maps)
            vol = self.build_volume(src, 0.0, maps=maps)
            scale = vol["scale"]
            rays = rays_from_pixels(all_pixel_index(b, v, h, w, rgb.device), w, K, c2w, depth, vol["bounds"],
                                    scale, self.cfg.near_min)
            box = vol["bounds"] / scale[:, None, None]
            inv_s = self.sharpness()

            def fn(r):
                return render_rays(vol["sdf"], vol["sh"], vol["semantic"], box, r, inv_s, self.render_cfg,
                                   need_grad=False)

            out = render_in_chunks(fn, rays, chunk or self.cfg.render_chunk)
            res = {"rgb": out["rgb"].reshape(b, v, h, w, 3).permute(0, 1, 4, 2, 3),
                   "depth": (out["depth"] / rays.z_to_ray * scale[:, None]).reshape(b, v, h, w),
                   "acc": out["acc"].reshape(b, v, h, w), "sdf": vol["sdf"], "bounds": vol["bounds"],
                   "scale": scale}
            if "semantic" in out:
                sem = out["semantic"]
                res["semantic"] = sem.reshape(b, v, h, w, -1).permute(0, 1, 4, 2, 3)
                if isinstance(self.teacher, ClassEmbeddingTeacher):
                    res["semantic_class"] = (sem @ self.teacher.embedding.t()).argmax(-1).reshape(b, v, h, w)
            return res
        finally:
            self.train(was_training)


__all__ = ["SPAConfig", "SPAModel"]
