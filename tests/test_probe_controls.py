"""The probe's control rows, intervals over held-out scenes and paired verdicts (issue 10).

One small analytic multi-view dataset (60 training / 20 held-out scenes, 4 views) is probed
once with the controls under the default ``controlled`` protocol (early stopping on the last
6 training scenes); the tests read that run.
"""
import numpy as np
import pytest
import torch

from spa_lite.probe import ProbeConfig, paired_differences, probe_table, run_probes
from spa_lite.probe.controls import parse_control, pose_features
from spa_lite.probe.run import read_pairs
from spa_lite.probe.synthetic import SyntheticViews
from spa_lite.probe.tables import pair_means
from spa_lite.stats import bootstrap_ci

CONTROLS = ["constant", "noise", "pose:0.1", "pose:0.3", "pose:1"]
HELDOUT_SCENES = 20


@pytest.fixture(scope="module")
def control_run(tmp_path_factory):
    data = (SyntheticViews(scenes=60, views=4, size=32, seed=0),
            SyntheticViews(scenes=HELDOUT_SCENES, views=4, size=32, seed=1))
    out = tmp_path_factory.mktemp("controls")
    # a narrower head than Appendix F's 512/256/128 keeps this seconds-fast; the protocol is the same
    cfg = ProbeConfig(epochs=30, batch_size=64, hidden=(128, 64))
    results = run_probes([], data, out, controls=CONTROLS, seeds=1, cfg=cfg, progress=False, n_boot=1000)
    return {r["params"]["control"]: r for r in results}, out


def _iv(result, metric):
    return result["interval"][metric]


@pytest.mark.parametrize("metric", ["translation_error", "rotation_error_deg"])
def test_noise_features_score_like_the_constant_within_its_interval(control_run, metric):
    res, _ = control_run
    const, noise = _iv(res["control:constant"], metric), _iv(res["control:noise"], metric)
    # a probe that beats (or loses to) the constant on pure noise is broken: leakage or memorisation
    assert const["lo"] <= noise["estimate"] <= const["hi"], (noise["estimate"], const)


@pytest.mark.parametrize("metric", ["translation_error", "rotation_error_deg"])
def test_true_pose_beats_the_constant_widely_and_degrades_monotonically_with_sigma(control_run, metric):
    res, out = control_run
    const = _iv(res["control:constant"], metric)["estimate"]
    errs = [_iv(res[f"control:pose:{s}"], metric)["estimate"] for s in ("0.1", "0.3", "1")]
    assert errs[0] < 0.3 * const, (errs, const)  # measured here ≈ 0.1 × the constant
    assert errs[0] < errs[1] < errs[2] < const, (errs, const)
    # the paired verdict says so as well (same held-out pairs, bootstrap over scenes)
    d = paired_differences(read_pairs(out), against=["best constant"], metrics=[metric], n_boot=500)
    row = d[d["a"] == "true pose + noise σ=0.1"].iloc[0]
    assert row["hi"] < 0 and row["verdict"].startswith("true pose + noise σ=0.1 better than best constant")


def test_intervals_resample_heldout_scenes_not_pairs(control_run):
    res, out = control_run
    r = res["control:pose:0.3"]
    iv = r["interval"]["translation_error"]
    assert r["params"]["split"]["heldout_scenes"] == HELDOUT_SCENES
    assert r["params"]["split"]["heldout_pairs"] == HELDOUT_SCENES * 12
    assert iv["n_units"] == HELDOUT_SCENES  # units are scenes (12 correlated pairs each), not the 240 pairs
    frame = read_pairs(out)["true pose + noise σ=0.3"]
    m = pair_means(frame)
    again = bootstrap_ci(m["translation_error"].to_numpy(), groups=m.index.get_level_values("scene_id"),
                         n_boot=1000, seed=0)
    assert again.as_dict() == pytest.approx(iv)
    per_pair = bootstrap_ci(m["translation_error"].to_numpy(), n_boot=1000, seed=0)
    assert per_pair.n_units == HELDOUT_SCENES * 12
    # the point estimate is the held-out mean the per-seed numbers report
    assert iv["estimate"] == pytest.approx(r["translation_error"]["mean"], rel=1e-6)
    # metres are the normalised errors times the training translation scale
    ivm = r["interval"]["translation_error_m"]
    assert ivm["estimate"] == pytest.approx(iv["estimate"] * r["params"]["translation_scale_m"], rel=1e-6)


def test_result_json_carries_splits_protocol_and_train_error(control_run):
    res, _ = control_run
    r = res["control:noise"]
    for key in ("encoder", "translation_error", "rotation_error_deg", "mean_predictor", "params", "environment",
                "interval", "train_error"):
        assert key in r
    sp = r["params"]["split"]
    assert (sp["train_scenes"], sp["val_scenes"], sp["heldout_scenes"]) == (54, 6, 20)  # last 10 % of 60 → val
    assert sp["train_pairs"] == 54 * 12 and sp["val_pairs"] == 6 * 12
    assert r["params"]["protocol"] == "controlled" and r["params"]["pooling"] is None
    assert r["params"]["data_family"] == "synthetic"
    # noise is memorised on the train pairs but early stopping keeps the held-out error at the constant's
    assert r["train_error"]["translation_error"] < r["translation_error"]["mean"]
    assert r["epochs"]["best"][0] < r["epochs"]["run"][0] <= 30


def test_probe_table_puts_controls_first_with_intervals(control_run):
    res, _ = control_run
    t = probe_table(list(res.values())[::-1])
    assert list(t["row"])[:2] == ["best constant", "Gaussian noise features"]
    assert list(t["row"])[2:] == ["true pose + noise σ=0.1", "true pose + noise σ=0.3", "true pose + noise σ=1"]
    assert t["trans. ×10⁻² held-out"].str.match(r"^\d+\.\d \[\d+\.\d, \d+\.\d\]$").all()
    assert set(t["held-out scenes"]) == {HELDOUT_SCENES}


def test_paired_differences_refuse_rows_scored_on_different_pairs(control_run):
    _, out = control_run
    frames = read_pairs(out)
    same = paired_differences({"a": frames["best constant"], "b": frames["best constant"]}, n_boot=200)
    assert (same["difference"] == 0).all() and same["verdict"].str.contains("no difference resolved").all()
    other = frames["Gaussian noise features"].iloc[:-12]  # one held-out scene fewer
    with pytest.raises(ValueError, match="different held-out pairs"):
        paired_differences({"a": frames["best constant"], "b": other})
    with pytest.raises(ValueError, match="against=.*not among the rows"):
        paired_differences(frames, against=["no such row"])
    with pytest.raises(ValueError, match="metrics="):
        paired_differences(frames, metrics=["accuracy"])


def test_pose_features_are_the_relative_pose_plus_noise_of_the_given_sigma():
    a = torch.eye(4).expand(500, 4, 4).double()
    b = a.clone()
    b[:, 0, 3] = 2.0
    g = torch.Generator().manual_seed(0)
    x = pose_features(a, b, scale=2.0, sigma=0.0, generator=g)
    assert torch.allclose(x[0], torch.tensor([1, 0, 0, 0, 1, 0, 0, 0, 1, 1.0, 0, 0]))
    noisy = pose_features(a, b, scale=2.0, sigma=0.3, generator=g)
    assert float((noisy - x).std()) == pytest.approx(0.3, rel=0.05)


@pytest.mark.parametrize("spec,msg", [("control:colour", r"control='colour' is not allowed"),
                                      ("control:pose", r"needs a noise level"),
                                      ("control:pose:-1", r"sigma=-1.0 is out of range"),
                                      ("control:pose:nan", r"must be finite"),
                                      ("control:noise:3", r"'noise' takes no argument")])
def test_bad_control_specs_name_the_parameter(spec, msg):
    with pytest.raises(ValueError, match=msg):
        parse_control(spec)


def test_constant_control_trains_no_probe_and_matches_the_mean_predictor(control_run):
    res, _ = control_run
    r = res["control:constant"]
    assert r["epochs"]["run"] == [0]
    assert r["translation_error"]["mean"] == pytest.approx(r["mean_predictor"]["translation_error"])
    assert np.isclose(r["interval"]["rotation_error_deg"]["estimate"],
                      r["mean_predictor_interval"]["rotation_error_deg"]["estimate"])


def test_control_checks_pass_on_a_working_probe(control_run):
    from spa_lite.probe.tables import control_checks

    res, _ = control_run
    checks = control_checks(list(res.values()))
    assert len(checks) == 6 and checks["passed"].all(), checks
    # and they do fail when a control misbehaves: a "noise" row far below the constant
    broken = {k: dict(v) for k, v in res.items()}
    broken["control:noise"]["interval"] = {m: {**iv, "estimate": 0.0} for m, iv in res["control:noise"]["interval"].items()}
    bad = control_checks(list(broken.values()))
    assert not bad[bad["check"] == "noise ≈ constant"]["passed"].any()
