"""SPAModel end to end: contract outputs, gradients to the encoder, switches, the paper preset's shapes."""
import math

import numpy as np
import pytest
import torch

from spa_lite.data.cameras import intrinsics, look_at
from spa_lite.model.encoder import build_encoder
from spa_lite.configs import PRESETS
from spa_lite.losses import LossConfig
from spa_lite.model.spa import SPAConfig, SPAModel
from spa_lite.render.neus import RenderConfig, render_rays
from spa_lite.utils.config import with_overrides
from spa_lite.render.rays import Rays

SMALL = dict(grid_x=16, grid_y=16, grid_z=8, rays_per_view=64, n_samples=16, n_importance=8, num_classes=4)


def spa_config(**over):
    """The CPU-sized SPAConfig with leaves replaced by path or unique name (spa_lite.utils.config)."""
    return with_overrides(SPAConfig(), over, "SPA config")


def sphere_batch(b=2, v=2, size=32, radius=0.4, seed=0):
    """Analytic scene: a sphere at the origin on black; exact z-depth, colour from the normal."""
    rng = np.random.default_rng(seed)
    rgb, depth, sem, Ks, poses = [], [], [], [], []
    K = intrinsics(50.0, size)
    j, i = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
    d_cam = np.stack([j, i, np.ones_like(j)], -1) @ np.linalg.inv(K).T  # z = 1
    for _ in range(b):
        r_rgb, r_d, r_s, r_p = [], [], [], []
        for _ in range(v):
            az, el = rng.uniform(0, 2 * math.pi), rng.uniform(0.2, 0.8)
            eye = 1.6 * np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])
            c2w = look_at(eye, (0.0, 0.0, 0.0))
            dw = d_cam @ c2w[:3, :3].T  # world direction with unit z-depth
            a = (dw * dw).sum(-1)
            bq = 2 * (dw * eye).sum(-1)
            disc = bq * bq - 4 * a * ((eye * eye).sum() - radius ** 2)
            z = np.where(disc > 0, (-bq - np.sqrt(np.clip(disc, 0, None))) / (2 * a), 0.0)
            normal = (eye + z[..., None] * dw) / radius
            r_rgb.append(np.where(z[..., None] > 0, 0.5 + 0.5 * normal, 0.0).transpose(2, 0, 1))
            r_d.append(z)
            r_s.append((z > 0).astype(np.int64) * (1 + (normal[..., 2] > 0)))
            r_p.append(c2w)
        rgb.append(r_rgb), depth.append(r_d), sem.append(r_s), poses.append(r_p), Ks.append([K] * v)
    f = lambda x, dt=torch.float32: torch.tensor(np.array(x), dtype=dt)  # noqa: E731
    return {"rgb": f(rgb), "depth": f(depth), "semantic": f(sem, torch.int64), "K": f(Ks), "cam2world": f(poses)}


def small_model(seed=0, **over):
    torch.manual_seed(seed)
    return SPAModel(build_encoder("tiny", seed=seed, img_size=32), spa_config(**{**SMALL, **over}))


def test_forward_returns_the_contract_and_is_deterministic():
    batch = sphere_batch()
    model = small_model()
    out = model(batch, generator=torch.Generator().manual_seed(0))
    for k in ("loss", "loss/color", "loss/depth", "loss/semantic", "loss/eikonal", "loss/sdf", "loss/free",
              "metric/psnr", "metric/depth_abs_rel", "metric/depth_rmse"):
        assert k in out and torch.isfinite(out[k]), k
    assert out["loss"].ndim == 0 and out["loss"].requires_grad
    again = model(batch, generator=torch.Generator().manual_seed(0))
    assert all(torch.equal(out[k], again[k]) for k in out)
    other = model(batch, generator=torch.Generator().manual_seed(1))  # other masks and rays
    assert not torch.equal(out["loss"], other["loss"])


def test_gradients_reach_the_encoder_through_the_renderer():
    batch = sphere_batch()
    for term in ("loss/color", "loss/depth", "loss/semantic", "loss/sdf"):
        model = small_model()
        out = model(batch, generator=torch.Generator().manual_seed(0))
        out[term].backward()
        g = model.encoder.blocks[0].attn.qkv.weight.grad
        assert g is not None and g.abs().sum() > 0, term
        assert model.encoder.patch_embed.weight.grad.abs().sum() > 0, term


def test_a_few_steps_on_a_fixed_batch_lower_the_loss():
    batch = sphere_batch(b=1, v=2)
    model = small_model(mask_ratio=0.25)
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=0.0)
    losses = []
    for step in range(12):
        out = model(batch, generator=torch.Generator().manual_seed(step))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(out["loss"].item())
    assert np.mean(losses[-3:]) < 0.8 * np.mean(losses[:3])


def test_switches_and_bad_input_fail_clearly():
    batch = sphere_batch(b=1)
    out = small_model(depth_loss=False, semantic_loss=False)(batch)
    assert "loss/depth" not in out and "loss/semantic" not in out and "loss/color" in out
    with pytest.raises(ValueError, match="at least one rendering loss"):
        spa_config(color_loss=False, depth_loss=False, semantic_loss=False)
    with pytest.raises(ValueError, match="unknown SPA config key 'grid'"):
        spa_config(grid=32)
    with pytest.raises(ValueError, match="loss=.*must be a LossConfig"):
        SPAConfig(loss={"depth_loss": False})
    with pytest.raises(ValueError, match="mask_ratio"):
        SPAConfig(mask_ratio=1.0)
    with pytest.raises(ValueError, match="lambda_free"):
        SPAConfig(loss=LossConfig(lambda_free=-0.5))
    with pytest.raises(ValueError, match="color_mode"):
        SPAConfig(render=RenderConfig(color_mode="rgb"))
    with pytest.raises(ValueError, match="batch lacks"):
        small_model()({"rgb": batch["rgb"]})


def test_render_images_full_views():
    batch = sphere_batch(b=1, v=2)
    model = small_model()
    out = model.render_images(batch, chunk=300)
    assert out["rgb"].shape == (1, 2, 3, 32, 32) and out["depth"].shape == (1, 2, 32, 32)
    assert out["semantic"].shape == (1, 2, 16, 32, 32) and out["semantic_class"].shape == (1, 2, 32, 32)
    assert ((out["rgb"] >= 0) & (out["rgb"] <= 1)).all() and torch.isfinite(out["depth"]).all()
    assert model.training  # mode restored


def test_real_dataset_batch(tmp_path):
    from torch.utils.data import DataLoader

    from spa_lite.data import NUM_CLASSES, build_dataset, load_dataset

    ds = load_dataset(build_dataset(family="objects", scenes=2, views=2, size=64, seed=0, out=tmp_path / "d"))
    batch = next(iter(DataLoader(ds, batch_size=2)))
    model = small_model(num_classes=NUM_CLASSES)
    out = model(batch, generator=torch.Generator().manual_seed(0))
    out["loss"].backward()
    assert torch.isfinite(out["loss"]) and out["metric/depth_abs_rel"] < 10
    assert model.encoder.patch_embed.weight.grad.abs().sum() > 0


def test_paper_preset_with_vit_b_has_the_paper_shapes():
    """Encoder + upsampler run for real at 224 px (one view); volume, heads and rendering run on the
    meta device (shapes only: a real 128×128×32 forward takes minutes and GBs on a 2-core CPU)."""
    cfg = PRESETS["spa-vit-b"].model
    assert (cfg.grid_x, cfg.grid_y, cfg.grid_z, cfg.attn_heads, cfg.attn_points) == (128, 128, 32, 8, 5)
    assert (cfg.rays_per_view, cfg.render.n_samples, cfg.render.n_importance, cfg.volume_dim, cfg.render.l_max) == (512, 72, 24, 64, 2)
    enc = build_encoder("vit-b", seed=0)
    model = SPAModel(enc, cfg)
    with torch.no_grad():
        maps = model.feature_maps(torch.rand(1, 1, 3, 224, 224), 0.5, torch.Generator().manual_seed(0))
    assert maps.shape == (1, 1, 64, 224, 224) and model.upsampler.factors == (4, 4)
    meta = SPAModel(enc, cfg).to("meta")
    with torch.device("meta"):
        K, c2w, bounds = torch.randn(1, 1, 3, 3), torch.randn(1, 1, 4, 4), torch.randn(1, 2, 3)
        vol, info = meta.volume(maps.to("meta"), K, c2w, bounds)
        heads = meta.heads(vol)
        r = cfg.rays_per_view
        rays = Rays(*(torch.randn(1, r, 3),) * 2, torch.rand(1, r), torch.rand(1, r), torch.ones(1, r, dtype=torch.bool),
                    torch.rand(1, r), torch.ones(1, r, dtype=torch.bool), torch.ones(1, r),
                    torch.zeros(1, r, dtype=torch.long), torch.zeros(1, r, 2, dtype=torch.long))
        out = render_rays(heads["sdf"], heads["sh"], heads["semantic"], bounds, rays, meta.sharpness(), meta.render_cfg)
    assert vol.shape == (1, 64, 128, 128, 32) and info["seen"].shape == (1, 128 * 128 * 32)
    assert heads["sdf"].shape[1] == 1 and heads["sh"].shape[1] == 27 and heads["semantic"].shape[1] == 1280
    assert out["t"].shape == (1, 512, 96) and out["rgb"].shape == (1, 512, 3) and out["semantic"].shape == (1, 512, 1280)


def test_teachers_are_frozen_seeded_and_sampled_at_the_ray_pixels():
    from spa_lite.model.teacher import ClassEmbeddingTeacher, RandomConvTeacher, teacher_features_at_rays
    from spa_lite.render.rays import rays_from_pixels, sample_pixels

    t = ClassEmbeddingTeacher(num_classes=5, dim=8, seed=3)
    gram = t.embedding @ t.embedding.t() / 8
    assert torch.allclose(gram, torch.eye(5), atol=1e-5)  # orthonormal directions, unit mean square
    assert torch.equal(t.embedding, ClassEmbeddingTeacher(5, 8, seed=3).embedding)
    assert not torch.equal(t.embedding, ClassEmbeddingTeacher(5, 8, seed=4).embedding)
    with pytest.raises(ValueError, match="num_classes"):
        t.lookup(torch.tensor([5]))
    batch = sphere_batch(b=1, v=2)
    pix = sample_pixels(batch["depth"], 20, torch.Generator().manual_seed(0))
    rays = rays_from_pixels(pix, 32, batch["K"], batch["cam2world"], batch["depth"],
                            torch.tensor([[[-1.0] * 3, [1.0] * 3]]))
    conv = RandomConvTeacher(dim=6, seed=0)
    assert not any(p.requires_grad for p in conv.parameters())
    fmap = conv(batch["rgb"][0])  # [V, 6, H, W]
    got = teacher_features_at_rays(conv, batch["rgb"], None, rays)  # bilinear at pixel centres = the pixel
    v, (row, col) = rays.view_index[0, 7].item(), rays.pixels[0, 7].tolist()
    assert torch.allclose(got[0, 7], fmap[v, :, row, col], atol=1e-5)
    sem = teacher_features_at_rays(t, batch["rgb"], batch["semantic"], rays)
    assert torch.equal(sem[0, 7], t.embedding[batch["semantic"][0, v, row, col]])
    out = small_model(teacher="random_conv", rescale_rays=False)(batch, generator=torch.Generator().manual_seed(0))
    assert torch.isfinite(out["loss"]) and torch.isfinite(out["metric/depth_rmse"])


@pytest.mark.parametrize("rescale", [True, False])
def test_an_exact_sphere_sdf_renders_the_ground_truth_depth_in_metres(rescale):
    """End to end through the frames: scene box, working-frame rescaling, z-depth conversion."""
    from spa_lite.model.volume import voxel_centers

    batch = sphere_batch(b=1, v=2)
    model = small_model(grid_x=32, grid_y=32, grid_z=32, init_inv_s=300.0, rescale_rays=rescale, n_samples=48,
                        n_importance=16, rays_per_view=200)
    build = model.build_volume

    def exact(batch, mask_ratio, generator=None, **kw):
        vol = build(batch, mask_ratio, generator, **kw)
        centres = voxel_centers(vol["bounds"], (32, 32, 32))  # metres
        sdf = (centres.norm(dim=-1) - 0.4) / vol["scale"][:, None]  # working frame
        vol["sdf"] = sdf.reshape(1, 1, 32, 32, 32)
        return vol

    model.build_volume = exact
    out = model.render_images(batch, chunk=1024)
    miss = (batch["depth"] == 0).float()
    hit = torch.nn.functional.max_pool2d(miss, 5, stride=1, padding=2) == 0  # away from the silhouette
    assert hit.sum() > 150
    voxel = (0.8 * 1.2) / 32  # box ≈ sphere diameter + margins
    err = (out["depth"][hit] - batch["depth"][hit]).abs()
    assert err.median() < 0.25 * voxel and err.quantile(0.95) < voxel
    m = model(batch, generator=torch.Generator().manual_seed(0))
    assert m["metric/depth_abs_rel"] < 0.02 and m["metric/depth_rmse"] < 0.1 and m["loss/sdf"] < 0.01  # silhouettes
    # the diagnostics of a true distance field: unit gradient in the band, weight on the surface
    assert 0.95 < m["diag/grad_norm_band"] < 1.05 and m["diag/eik_near"] < 0.05
    assert m["diag/weight_surface"] > 0.8 and m["diag/weight_behind"] < 0.1


def test_sh_gain_scales_only_the_dc_term_and_higher_degrees_start_at_zero():
    from spa_lite.model.heads import VolumeHeads, sh_gain
    from spa_lite.render.sh import C0

    g = sh_gain(2, 1.0 / C0, "dc").reshape(3, 9)
    assert torch.allclose(g[:, 0], torch.full((3,), 1.0 / C0)) and (g[:, 1:] == 1.0).all()
    assert (sh_gain(2, 1.0 / C0, "all") == 1.0 / C0).all()
    torch.manual_seed(0)
    heads = VolumeHeads(8, 8, l_max=2, semantic_dim=0, sh_scale=1.0 / C0, sh_scale_terms="dc")
    sh = heads(torch.randn(1, 8, 4, 4, 4))["sh"].reshape(1, 3, 9, 4, 4, 4)
    assert sh[:, :, 1:].abs().max() == 0.0 and sh[:, :, 0].abs().max() > 0  # view-independent at init
    old = VolumeHeads(8, 8, l_max=2, semantic_dim=0, sh_scale=1.0 / C0, sh_scale_terms="all")
    assert old(torch.randn(1, 8, 4, 4, 4))["sh"].reshape(1, 3, 9, 4, 4, 4)[:, :, 1:].abs().max() > 0


def test_camera_box_mode_uses_no_depth_of_the_sample():
    stats = {"*": [0.8, 2.6, 1.6]}
    model = small_model(bounds_mode="cameras", depth_stats=stats).eval()
    batch = sphere_batch(b=1, v=2)
    a = model.build_volume(batch, 0.0)
    other = dict(batch, depth=batch["depth"] * 0.5 + 0.3)  # another depth map, same images and poses
    b = model.build_volume(other, 0.0)
    assert torch.equal(a["bounds"], b["bounds"]) and torch.equal(a["sdf"], b["sdf"])
    assert torch.allclose(a["scale"], torch.tensor([1.6]))  # the family's mean, not the sample's
    depth_box = small_model().eval().build_volume(batch, 0.0)
    assert not torch.equal(depth_box["bounds"], small_model().eval().build_volume(other, 0.0)["bounds"])
    with pytest.raises(ValueError, match="depth_stats"):
        small_model(bounds_mode="cameras").build_volume(batch, 0.0)
    with pytest.raises(ValueError, match="family='rooms'"):
        small_model(bounds_mode="cameras", depth_stats={"objects": [0.5, 2.0, 1.0]}).build_volume(
            dict(batch, family=["rooms"]), 0.0)
    with pytest.raises(ValueError, match="depth_stats"):
        spa_config(bounds_mode="cameras", depth_stats={"a": [2.0, 1.0, 1.5]})


def test_mean_feature_ablation_sees_no_image_layout_and_rgb_control_sees_pixels():
    model = small_model().eval()
    batch = sphere_batch(b=1, v=2)
    maps = model.feature_maps(batch["rgb"], 0.0, None)  # [1, 2, C, 32, 32]
    perm = torch.randperm(32 * 32, generator=torch.Generator().manual_seed(0))
    shuffled = maps.flatten(-2)[..., perm].reshape(maps.shape)  # same per-view means, another layout
    for m, f in (("image", maps), ("shuffled", shuffled)):
        model.feature_maps = lambda rgb, r, g, f=f: f
        out = model.render_images(batch, chunk=2048, features="mean")
        full = model.render_images(batch, chunk=2048)
        if m == "image":
            ref, ref_full = out, full
    # equal up to float summation order (the mean of a permuted map), while the real model's
    # renders move far more when only the layout changes
    d_mean = max((out[k] - ref[k]).abs().max() for k in ("rgb", "depth"))
    d_full = max((full[k] - ref_full[k]).abs().max() for k in ("rgb", "depth"))
    assert d_mean < 1e-3 and d_full > 20 * d_mean, (d_mean, d_full)
    rgb_ctl = small_model(feature_source="rgb").eval()
    assert rgb_ctl.volume.attn.value_proj.in_channels == 3
    assert torch.equal(rgb_ctl.feature_maps(batch["rgb"], 0.0, None), batch["rgb"])  # the images are the features
    with pytest.raises(ValueError, match="features"):
        model.render_images(batch, features="zero")


def test_source_views_build_the_volume_from_a_subset_and_render_every_view():
    model = small_model(bounds_mode="cameras", depth_stats={"*": [0.8, 2.6, 1.6]}).eval()
    batch = sphere_batch(b=1, v=3)
    sub = model.render_images(batch, chunk=4096, source_views=[0, 1])
    assert sub["rgb"].shape == (1, 3, 3, 32, 32)
    changed = dict(batch, rgb=batch["rgb"].clone())
    changed["rgb"][:, 2] = 1.0 - changed["rgb"][:, 2]  # the novel view's image must not matter
    again = model.render_images(changed, chunk=4096, source_views=[0, 1])
    assert torch.equal(sub["rgb"], again["rgb"]) and torch.equal(sub["depth"], again["depth"])
    only = model.render_images(batch, chunk=4096, source_views=[0, 1], target_views=[2])
    assert only["rgb"].shape == (1, 1, 3, 32, 32)
    assert torch.allclose(only["rgb"][:, 0], sub["rgb"][:, 2], atol=1e-6)  # the same novel view, rendered alone
    with pytest.raises(ValueError, match="source_views"):
        model.render_images(batch, source_views=[5])
    with pytest.raises(ValueError, match="target_views"):
        model.render_images(batch, target_views=[])


def test_feature_maps_equal_the_upsampled_dpt_readout_with_masking():
    """The split [CLS] path of feature_maps is the paper's read-out: upsampler(concat(patch, CLS))."""
    model = small_model()
    rgb = torch.rand(1, 2, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    fast = model.feature_maps(rgb, 0.5, torch.Generator().manual_seed(0))
    latent, _ = model.encoder.readout_map(rgb.flatten(0, 1), mask_ratio=0.5, generator=torch.Generator().manual_seed(0))
    plain = model.upsampler(latent).reshape(fast.shape)
    assert (fast - plain).abs().max() < 1e-5
