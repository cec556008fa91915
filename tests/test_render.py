"""Renderer: trilinear grids, SDF gradients, SH basis, NeuS alpha/weights, rays, samplers, sphere renders."""
import math

import pytest
import torch
import torch.nn.functional as F

from spa_lite.losses import eikonal_loss
from spa_lite.render.grid import normalize_points, sample_sdf_with_grad, sample_volume
from spa_lite.render.neus import RenderConfig, Sharpness, neus_alpha, neus_weights, render_in_chunks, render_rays
from spa_lite.render.rays import gather_pixels, ray_box, rays_from_pixels, sample_pixels
from spa_lite.render.samplers import neus_importance, sample_pdf, uniform_samples
from spa_lite.render.sh import C0, sh_basis, sh_color


def box(lo=-1.0, hi=1.0, b=1):
    return torch.tensor([[[lo] * 3, [hi] * 3]]).expand(b, 2, 3).clone()


def sphere_volume(n=(32, 32, 32), radius=0.5, lo=-1.0, hi=1.0):
    """Exact SDF of a sphere at the origin sampled at voxel centres [1, 1, X, Y, Z]."""
    axes = [lo + (torch.arange(k, dtype=torch.float64) + 0.5) * (hi - lo) / k for k in n]
    x, y, z = torch.meshgrid(*axes, indexing="ij")
    return ((x * x + y * y + z * z).sqrt() - radius).float()[None, None]


# -- grid ------------------------------------------------------------------------------------
def test_voxel_centres_return_voxel_values_and_axis_order_is_x_y_z():
    vol = torch.arange(4 * 3 * 2, dtype=torch.float32).reshape(1, 1, 4, 3, 2)
    bounds = torch.tensor([[[0.0, 0.0, 0.0], [4.0, 3.0, 2.0]]])  # unit voxels
    idx = torch.tensor([[i, j, k] for i in range(4) for j in range(3) for k in range(2)], dtype=torch.float32)
    got = sample_volume(vol, (idx + 0.5)[None], bounds)[0, :, 0]
    assert torch.allclose(got, vol.flatten(), atol=1e-5)  # centres min + (i + 0.5)·size ↔ align_corners=False
    assert torch.allclose(normalize_points(torch.tensor([[[0.0, 0.0, 0.0]]]), bounds), -torch.ones(1, 1, 3))


def test_hand_trilinear_matches_stock_grid_sample_inside_and_outside():
    torch.manual_seed(0)
    vol = torch.randn(2, 1, 5, 6, 7, dtype=torch.float64)
    bounds = torch.tensor([[[-1.0, -2.0, 0.0], [1.0, 1.0, 3.0]], [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]], dtype=torch.float64)
    pts = bounds[:, None, 0] + torch.rand(2, 500, 3, dtype=torch.float64) * 1.4 * (bounds[:, 1] - bounds[:, 0])[:, None] \
        - 0.2 * (bounds[:, 1] - bounds[:, 0])[:, None]  # some points outside the box
    v_hand, _ = sample_sdf_with_grad(vol, pts, bounds, mode="analytic")
    assert torch.allclose(v_hand, sample_volume(vol, pts, bounds)[..., 0], atol=1e-10)


def test_analytic_sdf_gradient_matches_autograd_and_finite_differences():
    torch.manual_seed(1)
    vol = torch.randn(1, 1, 6, 5, 4, dtype=torch.float64, requires_grad=True)
    bounds = torch.tensor([[[-1.0, -1.0, -0.5], [1.0, 2.0, 0.5]]], dtype=torch.float64)
    frac = torch.rand(1, 300, 3, dtype=torch.float64) * 1.3 - 0.15  # ~20% of points clamp at a border
    pts = bounds[:, None, 0] + frac * (bounds[:, 1] - bounds[:, 0])[:, None]
    v_a, g_a = sample_sdf_with_grad(vol, pts, bounds, mode="analytic")
    v_b, g_b = sample_sdf_with_grad(vol, pts, bounds, mode="autograd")
    assert torch.allclose(v_a, v_b, atol=1e-10) and torch.allclose(g_a, g_b, atol=1e-8)
    eps = 1e-6
    for axis in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[axis] = eps
        fd = (sample_volume(vol, pts + e, bounds) - sample_volume(vol, pts - e, bounds))[..., 0] / (2 * eps)
        assert torch.allclose(g_a[..., axis], fd.detach(), atol=1e-5)
    outside = (frac < 0) | (frac > 1)
    assert outside.any() and (g_a[outside] == 0).all()  # clamped axes have zero gradient
    # the eikonal loss trains the volume the same way through both gradients (double backward)
    ga = torch.autograd.grad(eikonal_loss(g_a[:, :, None], torch.ones(1, 300, dtype=torch.bool)), vol)[0]
    gb = torch.autograd.grad(eikonal_loss(g_b[:, :, None], torch.ones(1, 300, dtype=torch.bool)), vol)[0]
    assert ga.abs().sum() > 0 and torch.allclose(ga, gb, atol=1e-8)


def test_eikonal_is_zero_for_a_distance_field_and_its_gradient_reaches_the_volume():
    vol = sphere_volume((40, 40, 40)).requires_grad_(True)
    bounds = box()
    g = torch.Generator().manual_seed(0)
    d = F.normalize(torch.randn(1, 2000, 3, generator=g), dim=-1)
    r = 0.3 + 0.5 * torch.rand(1, 2000, 1, generator=g)  # away from the kink at the centre
    _, grad = sample_sdf_with_grad(vol, d * r, bounds)
    mask = torch.ones(1, 2000, dtype=torch.bool)
    loss = eikonal_loss(grad[:, :, None], mask)
    assert loss.item() < 2e-3
    wrong = eikonal_loss(sample_sdf_with_grad(2 * vol, d * r, bounds)[1][:, :, None], mask)
    assert wrong.item() > 0.9  # |∇(2s)| = 2 → (2 − 1)² = 1
    wrong.backward()
    assert vol.grad is not None and vol.grad.abs().sum() > 0


# -- SH --------------------------------------------------------------------------------------
def test_sh_basis_known_values_and_orthonormality():
    z = torch.tensor([[0.0, 0.0, 1.0]])
    y = sh_basis(z, 3)[0]
    assert abs(y[0].item() - 0.28209479) < 1e-7 and abs(C0 - 0.28209479177387814) < 1e-15
    assert abs(y[2].item() - 0.48860251) < 1e-7  # Y_1^0(z) = sqrt(3 / 4π) z
    assert abs(y[6].item() - 0.31539157 * 2) < 1e-6  # Y_2^0 = sqrt(5/16π)(3z² − 1)
    # quadrature on a Fibonacci sphere: (4π / N) Σ Y_i Y_j ≈ δ_ij
    n = 20000
    i = torch.arange(n, dtype=torch.float64) + 0.5
    zc = 1 - 2 * i / n
    phi = math.pi * (1 + 5 ** 0.5) * i
    rho = (1 - zc * zc).sqrt()
    dirs = torch.stack([rho * phi.cos(), rho * phi.sin(), zc], -1)
    basis = sh_basis(dirs, 3)  # [N, 16]
    gram = basis.t() @ basis * (4 * math.pi / n)
    assert torch.allclose(gram, torch.eye(16, dtype=torch.float64), atol=1e-3)


def test_color_depends_on_view_direction_only_through_higher_degrees():
    coeffs = torch.zeros(2, 27)
    coeffs[:, 1:9] = 1.5  # red channel, l ≥ 1 only
    dirs = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    c = sh_color(coeffs, dirs, 2, "sh")
    assert (c[0, 0] - c[1, 0]).abs() > 0.05 and torch.allclose(c[:, 1:], torch.full((2, 2), 0.5))
    vi = sh_color(coeffs, dirs, 2, "view_independent")
    assert torch.allclose(vi[0], vi[1])
    dc = torch.zeros(2, 27)
    dc[:, 0] = 2.0
    assert torch.allclose(sh_color(dc, dirs, 2)[0], sh_color(dc, dirs, 2)[1])  # l = 0 is isotropic
    assert torch.allclose(sh_color(dc, dirs, 2)[0, 0], torch.sigmoid(torch.tensor(2.0 * C0)))
    with pytest.raises(ValueError, match="color_mode"):
        sh_color(coeffs, dirs, 2, "rgb")


# -- NeuS ------------------------------------------------------------------------------------
def test_neus_alpha_and_weights_match_the_formula_on_hand_made_values():
    sdf = torch.tensor([0.3, 0.1, -0.1, -0.2])
    s = torch.tensor(10.0)
    phi = torch.sigmoid(sdf * s)
    expect = ((phi[:-1] - phi[1:]) / phi[:-1]).clamp(min=0)
    alpha = neus_alpha(sdf, s)
    assert torch.allclose(alpha, expect, atol=1e-4)
    w = neus_weights(alpha)
    a = alpha.tolist()
    assert torch.allclose(w, torch.tensor([a[0], (1 - a[0]) * a[1], (1 - a[0]) * (1 - a[1]) * a[2]]), atol=1e-5)
    assert (neus_alpha(torch.tensor([0.1, 0.3]), s) == 0).all()  # leaving a surface: clamped to 0
    deep = neus_alpha(torch.tensor([-5.0, -6.0, -7.0]), torch.tensor(500.0))  # Φ ≈ 0: 0/0 without epsilons
    assert torch.isfinite(deep).all() and ((deep >= 0) & (deep <= 1)).all()
    sharp = Sharpness(20.0)
    assert abs(sharp().item() - 20.0) < 1e-4


def camera_rays(n=16, fov=0.8, dist=2.5, b=1):
    """Pinhole camera at (0, 0, -dist) looking along +z at the origin; every pixel."""
    f = n / 2 / math.tan(fov / 2)
    K = torch.tensor([[f, 0, n / 2], [0, f, n / 2], [0, 0, 1.0]])[None, None].expand(b, 1, 3, 3)
    c2w = torch.eye(4)
    c2w[2, 3] = -dist
    c2w = c2w[None, None].expand(b, 1, 4, 4)
    pix = torch.arange(n * n)[None, None].expand(b, 1, -1)
    depth = torch.ones(b, 1, n, n)
    return rays_from_pixels(pix, n, K, c2w, depth, box(b=b), near_min=0.1), K, c2w


def test_sphere_sdf_renders_its_analytic_depth_within_a_voxel():
    vol = sphere_volume((32, 32, 32), radius=0.5)
    rays, _, _ = camera_rays()
    cfg = RenderConfig(n_samples=64, n_importance=32)
    sh = torch.zeros(1, 27, 32, 32, 32)
    out = render_rays(vol, sh, None, box(), rays, torch.tensor(300.0), cfg, need_grad=False)
    o, d = rays.origins[0], rays.directions[0]
    bq = (o * d).sum(-1)
    disc = bq ** 2 - ((o * o).sum(-1) - 0.25)
    hit = disc > 0.02  # clearly hitting rays
    t_true = -bq - disc.clamp(min=0).sqrt()
    assert hit.sum() > 20 and (~hit).sum() > 20
    err = (out["depth"][0][hit] - t_true[hit]).abs()
    assert err.max() < 2.0 / 32  # within one voxel
    assert (out["acc"][0][hit] > 0.95).all()
    assert (out["acc"][0][disc < -0.05] < 0.05).all()  # clear misses stay transparent


def test_chunked_render_equals_full_render():
    vol = sphere_volume((16, 16, 16))
    rays, _, _ = camera_rays(n=8)
    sh = torch.randn(1, 27, 16, 16, 16)
    cfg = RenderConfig(n_samples=16, n_importance=8)

    def fn(r):
        return render_rays(vol, sh, None, box(), r, torch.tensor(50.0), cfg, need_grad=False)

    full = fn(rays)
    parts = render_in_chunks(fn, rays, chunk=10)
    assert torch.allclose(parts["rgb"], full["rgb"], atol=1e-6) and torch.allclose(parts["depth"], full["depth"], atol=1e-6)


# -- rays and samplers -----------------------------------------------------------------------
def test_ray_box_near_far_and_near_floor():
    o = torch.tensor([[[0.0, 0.0, -3.0], [0.0, 0.0, 0.0], [5.0, 5.0, -3.0]]])
    d = torch.tensor([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]])
    near, far, hit = ray_box(o, d, box(), near_min=0.1)
    assert torch.allclose(near[0, :2], torch.tensor([2.0, 0.1])) and torch.allclose(far[0, :2], torch.tensor([4.0, 1.0]))
    assert hit[0].tolist() == [True, True, False]


def test_rays_from_pixels_geometry_and_depth_conversion():
    rays, K, c2w = camera_rays(n=8, dist=2.0)
    assert torch.allclose(rays.directions.norm(dim=-1), torch.ones(1, 64))
    centre = (rays.pixels[0, :, 0] == 4) & (rays.pixels[0, :, 1] == 4)  # pixel (4, 4): u = v = 4.5
    u = rays.origins[0] + rays.directions[0] * rays.z_to_ray[0, :, None]  # one unit of z-depth along the ray
    assert torch.allclose(u[:, 2], torch.full((64,), -1.0), atol=1e-6)
    uv = (u + torch.tensor([0.0, 0.0, 2.0])) @ K[0, 0].t()
    assert torch.allclose(uv[centre, :2], torch.tensor([[4.5, 4.5]]), atol=1e-5)
    assert torch.allclose(rays.depth, rays.z_to_ray)  # depth maps of 1 m z-depth


def test_sample_pixels_prefers_valid_depth_and_gather_reads_them():
    depth = torch.zeros(2, 3, 8, 8)
    depth[:, :, 2:6, 2:6] = 1.0  # 16 valid pixels per view
    idx = sample_pixels(depth, 10, torch.Generator().manual_seed(0))
    assert (depth.reshape(2, 3, 64).gather(2, idx) > 0).all() and idx.unique(dim=-1).shape[-1] == 10
    idx = sample_pixels(depth, 20, torch.Generator().manual_seed(0))  # more rays than valid pixels
    assert (depth.reshape(2, 3, 64).gather(2, idx) > 0).sum(-1).eq(16).all()
    with pytest.raises(ValueError, match="rays_per_view"):
        sample_pixels(depth, 65)
    images = torch.arange(2 * 3 * 2 * 64, dtype=torch.float32).reshape(2, 3, 2, 8, 8)
    K = torch.eye(3).expand(2, 3, 3, 3)
    rays = rays_from_pixels(idx, 8, K, torch.eye(4).expand(2, 3, 4, 4), depth, box(b=2))
    vals = gather_pixels(images, rays)  # [B, R, 2]
    b, r = 1, 25
    v, (row, col) = rays.view_index[b, r].item(), rays.pixels[b, r].tolist()
    assert torch.equal(vals[b, r], images[b, v, :, row, col])


def test_uniform_and_importance_samples():
    near, far = torch.zeros(1, 4), torch.full((1, 4), 2.0)
    t = uniform_samples(near, far, 8)
    assert torch.allclose(t[0, 0], (torch.arange(8) + 0.5) / 4)
    tj = uniform_samples(near, far, 8, jitter=True, generator=torch.Generator().manual_seed(0))
    assert ((tj >= 0) & (tj <= 2)).all() and (tj.diff(dim=-1) > -1e-6).all()

    def sdf_fn(tt):  # a wall at t = 1.3
        return 1.3 - tt

    t2 = neus_importance(t, sdf_fn, 16, steps=2)
    assert t2.shape == (1, 4, 24) and (t2.diff(dim=-1) >= 0).all()
    near_wall = ((t2 - 1.3).abs() < 0.125).sum(-1)  # uniform bins of 0.25 would hold 1 sample here
    assert (near_wall >= 12).all()
    w = torch.zeros(1, 1, 7)
    w[..., 3] = 1.0
    s = sample_pdf(t[:, :1], w, 5)
    assert ((s >= t[0, 0, 3]) & (s <= t[0, 0, 4])).all()
