"""MAE baseline: patch layout, exact mask ratio, loss on masked patches only, learning."""
import pytest
import torch

from spa_lite.model.encoder import build_encoder
from spa_lite.model.mae import MAEConfig, MAEModel, patchify, unpatchify
from spa_lite.utils.config import with_overrides


def _model(mask_ratio=0.75, **kw):
    enc = build_encoder("tiny", seed=0, img_size=32)
    return MAEModel(enc, with_overrides(MAEConfig(), {"mask_ratio": mask_ratio, **kw}, "MAE config"))


def test_patchify_layout_and_inverse():
    p, h, w = 4, 8, 12
    img = torch.arange(3 * h * w, dtype=torch.float32).reshape(1, 3, h, w)
    x = patchify(img, p)  # [1, N, P*P*3]
    assert x.shape == (1, (h // p) * (w // p), p * p * 3)
    gw = w // p
    for row, col, pi, qi, c in [(0, 0, 0, 0, 0), (1, 2, 3, 1, 2), (0, 1, 2, 3, 1)]:
        n = row * gw + col
        assert x[0, n, (pi * p + qi) * 3 + c] == img[0, c, row * p + pi, col * p + qi]
    assert torch.equal(unpatchify(x, p, h // p, w // p), img)


@pytest.mark.parametrize("ratio", [0.25, 0.5, 0.75, 0.9])
def test_realised_mask_ratio_is_exact(ratio):
    m = _model(mask_ratio=ratio)
    batch = {"rgb": torch.rand(2, 3, 3, 32, 32)}  # 16 patches per view
    out = m(batch, generator=torch.Generator().manual_seed(0))
    n_masked = 16 - max(1, round(16 * (1 - ratio)))
    assert out["metric/mask_ratio"].item() == pytest.approx(n_masked / 16, abs=0)


def test_the_mask_ratio_is_the_mae_configs():
    enc = build_encoder("tiny", seed=0, img_size=32)
    m = MAEModel(enc, MAEConfig(mask_ratio=0.75))
    out = m({"rgb": torch.rand(1, 2, 3, 32, 32)})
    assert out["metric/mask_ratio"].item() == 0.75


def test_loss_is_on_masked_patches_only():
    m = _model(norm_pix_loss=False)
    captured = {}
    orig = m.encoder.forward_encoder

    def spy(*a, **k):
        captured.update(orig(*a, **k))
        return captured

    m.encoder.forward_encoder = spy
    m.forward_decoder = lambda cls, tok, gh, gw: torch.zeros(tok.shape[0], tok.shape[1], 8 * 8 * 3)
    rgb = torch.rand(2, 2, 3, 32, 32)
    out = m({"rgb": rgb}, generator=torch.Generator().manual_seed(3))
    target = patchify(rgb.flatten(0, 1), 8)
    per_patch = (target ** 2).mean(-1)  # prediction is zero
    mask = captured["mask"]
    expected = (per_patch * mask).sum() / mask.sum()
    assert out["loss"].item() == pytest.approx(expected.item(), rel=1e-6)
    assert abs(out["loss"].item() - per_patch.mean().item()) > 1e-4  # not the all-patch mean


def test_bad_configs_raise():
    with pytest.raises(ValueError, match="mask_ratio"):
        MAEConfig(mask_ratio=1.0)
    with pytest.raises(ValueError, match="decoder_embed_dim"):
        MAEConfig(decoder_embed_dim=130, decoder_num_heads=4)
    with pytest.raises(ValueError, match="unknown MAE config key 'decoder_width'.*did you mean"):
        with_overrides(MAEConfig(), {"decoder_width": 3}, "MAE config")
    with pytest.raises(ValueError, match="mask_ratio"):
        MAEConfig(mask_ratio=0.0)  # nothing masked: no loss


def test_reconstruct_pastes_visible_patches():
    m = _model()
    img = torch.rand(2, 3, 32, 32)
    rec = m.reconstruct(img, generator=torch.Generator().manual_seed(0))
    keep = rec["mask"] == 0  # [B, 1, H, W]
    assert rec["pred"].shape == img.shape
    assert torch.equal(rec["pred"][keep.expand_as(img)], img[keep.expand_as(img)])
    assert rec["mask"].mean().item() == pytest.approx(0.75)
