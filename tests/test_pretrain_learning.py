"""Regression: what the volume and the renderer can carry, measured against the trivial baseline.

With raw RGB as the feature maps (``feature_source="rgb"``: the encoder bypassed), SPA's volume,
heads and NeuS renderer must learn colour that beats the per-view-mean baseline within 100 steps on
a small fixed dataset. If this fails, a colour loss that stays at the baseline is the pipeline's
fault, not the encoder's (issue 9).
"""
import pytest

from spa_lite.pretrain import run
from spa_lite.train.heldout import heldout_report
from spa_lite.train.synthetic import SyntheticRooms


@pytest.mark.slow
def test_raw_rgb_features_beat_the_per_view_mean_within_100_steps(tmp_path):
    data = SyntheticRooms(scenes=2, views=3, size=32, seed=0)
    r = run("spa", "tiny", data=data, out=tmp_path / "rgb", steps=100, batch_size=1, img_size=32, grid_x=16,
            grid_y=16, grid_z=8, rays_per_view=64, n_samples=16, n_importance=8, feature_source="rgb",
            semantic_loss=False, augment="none", lr=3e-3, progress=False)
    rep = heldout_report(r, data, novel_view=False, geometry=False, n_boot=200, progress=False)
    v = rep["variants"]
    trained, base = v["trained"]["psnr"]["estimate"], v["per_view_mean"]["psnr"]["estimate"]
    assert trained > base + 1.0, (trained, base)
    # and the colour comes from the image layout, not from a per-view summary
    assert trained > v["mean_features"]["psnr"]["estimate"] + 1.0
