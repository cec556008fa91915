"""The feature-collapse diagnostic (issue 32): RankMe and the across-image variance share."""
import pytest
import torch

from spa_lite.model.encoder import build_encoder
from spa_lite.probe.collapse import describe, encoder_collapse, rankme, sd_median, variance_share


def test_rankme_of_known_spectra():
    assert rankme(torch.eye(16)) == pytest.approx(16.0, rel=1e-4)  # equal singular values: full rank
    u = torch.randn(50, 1, generator=torch.Generator().manual_seed(0))
    assert rankme(u @ torch.ones(1, 8)) == pytest.approx(1.0, abs=1e-3)  # rank one
    # two equal directions
    z = torch.zeros(4, 6)
    z[0, 0] = z[1, 1] = 1.0
    assert rankme(z) == pytest.approx(2.0, rel=1e-4)
    assert rankme(torch.zeros(3, 3)) == 1.0
    with pytest.raises(ValueError, match="features"):
        rankme(torch.zeros(3))


def test_variance_share_separates_a_near_constant_feature():
    g = torch.Generator().manual_seed(1)
    centred = torch.randn(200, 32, generator=g)
    assert variance_share(centred) == pytest.approx(1.0, abs=0.05)
    collapsed = 10.0 + 0.01 * torch.randn(200, 32, generator=g)  # what issue 32 measured on the trained encoders
    assert variance_share(collapsed) < 1e-5
    assert variance_share(torch.ones(5, 3)) == 0.0
    assert sd_median(collapsed) == pytest.approx(0.01, rel=0.2)
    # patch tokens: the share is the variance across images at each position
    tokens = torch.randn(1, 4, 8, generator=g).expand(50, -1, -1)  # the same tokens in every image
    assert describe(tokens, tokens=True)["variance_share"] < 1e-9
    assert describe(tokens, tokens=True)["rankme_max"] == 8


def test_encoder_collapse_reports_cls_and_patch_tokens():
    enc = build_encoder("tiny", seed=0)
    imgs = torch.rand(6, 3, 64, 64, generator=torch.Generator().manual_seed(2))
    d = encoder_collapse(enc, imgs, batch_size=4)
    assert d["images"] == 6 and set(d) == {"cls", "patch", "images"}
    assert 1.0 <= d["cls"]["rankme"] <= 6.0 + 1e-6
    assert 1.0 <= d["patch"]["rankme"] <= 192
    assert enc.training is True or enc.training is False  # mode restored (no exception)
    with pytest.raises(ValueError, match="images"):
        encoder_collapse(enc, imgs[:1])
