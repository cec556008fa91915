"""Robust probe fitting and the failed-fit flag (issue 32)."""
import pytest
import torch
import torch.nn as nn

from spa_lite.probe.protocol import PROTOCOLS, fit_status
from spa_lite.probe.run import run_probes
from spa_lite.probe.synthetic import PaintedViews
from spa_lite.probe.tables import paired_differences, probe_table
from spa_lite.probe.train import ProbeConfig, fit_probe, mean_predictor, pair_errors, predict, standardizer

from test_probe import pose_pairs
from spa_lite.probe.geometry import pose_target, translation_scale


@pytest.fixture(scope="module")
def pose_xy():
    a, b = pose_pairs(1024 + 256 + 256, seed=4)
    scale = translation_scale(a[:1024], b[:1024])
    y = pose_target(a, b, scale).float()
    g = torch.Generator().manual_seed(7)
    signal = y + 0.05 * torch.randn(y.shape, generator=g)  # the informative part
    return y, signal


def _fit_error(x, y, seed=0):
    cfg = ProbeConfig(epochs=40)
    xs = {"fit": x[:1024], "val": x[1024:1280], "test": x[1280:]}
    ys = {"fit": y[:1024], "val": y[1024:1280], "test": y[1280:]}
    mu, sd = standardizer(xs["fit"])
    xs = {k: (v - mu) / sd for k, v in xs.items()}
    probe, _ = fit_probe(xs["fit"], ys["fit"], cfg, seed=seed, progress=False, val=(xs["val"], ys["val"]),
                         patience=10, min_epochs=4)
    e = pair_errors(predict(probe, xs["test"]), ys["test"])
    return e["translation_error"].mean().item(), e["rotation_error_rad"].mean().item()


def test_a_large_constant_plus_a_small_signal_fits_as_well_as_the_signal_alone(pose_xy):
    y, signal = pose_xy
    alone = _fit_error(signal, y)
    # the collapse issue 32 measured: a big shared component, the information 1000x smaller
    offset = 50.0 * torch.randn(1, signal.shape[1], generator=torch.Generator().manual_seed(1))
    collapsed = _fit_error(offset + 1e-3 * signal, y)
    const = pair_errors(mean_predictor(y[:1024], 256), y[1280:])
    t0 = const["translation_error"].mean().item()
    assert alone[0] < 0.3 * t0, (alone, t0)
    assert collapsed[0] < alone[0] * 1.25 + 0.02, (collapsed, alone)
    assert collapsed[1] < alone[1] * 1.25 + 0.02, (collapsed, alone)


def test_noise_still_scores_at_the_constant_after_standardising(pose_xy):
    y, _ = pose_xy
    noise = 1e-3 * torch.randn(len(y), 32, generator=torch.Generator().manual_seed(3)) + 5.0
    t, r = _fit_error(noise, y)
    const = pair_errors(mean_predictor(y[:1024], 256), y[1280:])
    t0, r0 = const["translation_error"].mean().item(), const["rotation_error_rad"].mean().item()
    assert t > 0.95 * t0 and r > 0.95 * r0, (t, t0, r, r0)


def test_fit_status_rule():
    const = {"translation_error": 1.0, "rotation_error_deg": 30.0}
    assert fit_status({"translation_error": 0.95, "rotation_error_deg": 29.0}, const)["fit"] == "failed"
    # one metric fitted: the probe learnt something
    assert fit_status({"translation_error": 0.95, "rotation_error_deg": 20.0}, const)["fit"] == "ok"
    assert fit_status({"translation_error": 0.3, "rotation_error_deg": 10.0}, const)["fit"] == "ok"
    s = fit_status({"translation_error": 0.92, "rotation_error_deg": 28.0}, const)
    assert s["ratio"]["translation_error"] == pytest.approx(0.92) and "0.9" in s["rule"]


def test_the_controlled_protocol_standardises_and_chooses_lr_on_validation():
    p = PROTOCOLS["controlled"]
    assert p.standardize and p.patience_after_warmup
    assert len(p.lr_grid) >= 2 and len(p.wd_grid) >= 2
    assert not PROTOCOLS["paper"].standardize and PROTOCOLS["paper"].lr_grid is None
    with pytest.raises(ValueError, match="lr_grid"):
        type(p)("x", val_fraction=0.0, patience=None, view_sampling="window", window_share=0.25, lr_grid=(1e-3,))


class PoseEncoder(nn.Module):
    """A synthetic encoder whose features are a function of the camera (the image's mean colour is not
    enough, so it reads the pose the dataset wrote into the top-left pixels)."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.zeros(1))

    def forward_features(self, img):
        f = img[:, :, 0, :4].flatten(1)  # [B, 12]
        return {"cls": f, "patch_tokens": f[:, None, :].expand(-1, 4, -1).contiguous()}


class ConstantEncoder(nn.Module):
    """Total collapse: the same features for every image; nothing can be fitted."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.ones(8))

    def forward_features(self, img):
        f = self.w.expand(img.shape[0], -1) + 0.0 * img.mean()
        return {"cls": f, "patch_tokens": f[:, None, :].expand(-1, 4, -1).contiguous()}


def _pose_in_first_row(s):
    rgb = s["rgb"].clone()
    c2w = s["cam2world"]
    code = torch.cat([c2w[:, :3, :3].flatten(1), c2w[:, :3, 3] / 3.0], 1)  # [V, 12]
    rgb[:, :, 0, :4] = (0.5 + 0.5 * code.clamp(-1, 1)).reshape(-1, 4, 3).transpose(1, 2)
    return rgb


def PoseViews(scenes, seed):
    """SyntheticViews with each view's camera pose (rotation + centre, scaled to [0, 1]) in its first row."""
    return PaintedViews(_pose_in_first_row, scenes=scenes, views=3, size=32, seed=seed)


def test_failed_fits_are_flagged_and_skipped_by_the_verdicts(tmp_path):
    data = (PoseViews(40, 0), PoseViews(8, 1))
    cfg = ProbeConfig(epochs=30, batch_size=32)
    results = run_probes([PoseEncoder(), ConstantEncoder()], data, tmp_path, controls=["constant", "pixels8"],
                         seeds=1, cfg=cfg, progress=False, n_boot=200)
    fits = {r["encoder"]: r["fit"]["fit"] for r in results}
    assert fits == {"control:constant": "n/a", "control:pixels8": "ok", "PoseEncoder": "ok",
                    "ConstantEncoder": "failed"}, fits
    enc = next(r for r in results if r["encoder"] == "PoseEncoder")
    assert enc["selection"]["chosen"]["lr"] in PROTOCOLS["controlled"].lr_grid
    assert len(enc["selection"]["grid"]) == len(PROTOCOLS["controlled"].lr_grid) * len(PROTOCOLS["controlled"].wd_grid)
    assert enc["collapse"]["cls"]["rankme"] >= 1.0
    collapsed = next(r for r in results if r["encoder"] == "ConstantEncoder")
    assert collapsed["collapse"]["cls"]["variance_share"] < 1e-9 < enc["collapse"]["cls"]["variance_share"]
    table = probe_table(results)
    assert set(table["fit"]) == {"n/a", "failed", "ok"}
    diffs = paired_differences(tmp_path, n_boot=200)
    noise_rows = diffs[(diffs["a"] == "ConstantEncoder") | (diffs["b"] == "ConstantEncoder")]
    assert len(noise_rows) and noise_rows["verdict"].str.startswith("skipped").all()
    assert noise_rows["p_holm"].isna().all()
    kept = diffs[~diffs.index.isin(noise_rows.index)]
    assert kept["p_holm"].notna().all() and (kept["holm_m"] == len(kept)).all()
    # the pose encoder beats the constant, after Holm too
    t = kept[kept["metric"] == "translation_error"].iloc[0]
    assert t["resolved_holm"], t.to_dict()
    # a rerun reuses the selection and the seeds
    again = run_probes([PoseEncoder(), ConstantEncoder()], data, tmp_path, controls=["constant", "pixels8"],
                       seeds=1, cfg=cfg, progress=False, n_boot=200)
    assert [r["translation_error"]["mean"] for r in again] == [r["translation_error"]["mean"] for r in results]
