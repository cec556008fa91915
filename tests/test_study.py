"""The study's stages: every parameter they pass is declared by its notebook."""
from pathlib import Path

import pytest

from spa_lite.study import BUDGETS, NOTEBOOKS, STAGES, in_budget, run_study, stage_parameters
from spa_lite.sweep import check_parameters


@pytest.mark.parametrize("budget", BUDGETS)
def test_every_stage_parameter_is_declared_by_its_notebook(budget, tmp_path):
    for stage in [s for s in STAGES if in_budget(s, budget)]:
        params = stage_parameters(stage, budget, tmp_path)
        check_parameters(NOTEBOOKS / stage.notebook, set(params) | {"out_dir", "seed"})


@pytest.mark.parametrize("budget", BUDGETS)
def test_stage_references_resolve_to_the_study_folder(budget, tmp_path):
    probe = next(s for s in STAGES if s.name == "02_camera_pose_probe")
    if budget != "smoke":
        encoders = stage_parameters(probe, budget, tmp_path)["encoders"]
        assert str(tmp_path / "01_pretrain_spa" / "run") in encoders
    runs = [s for s in STAGES if in_budget(s, budget)]
    for s in runs:  # every {out}/<stage> reference names a stage of the same budget that runs before it
        for v in map(str, stage_parameters(s, budget, Path("/X")).values()):
            for t in STAGES:
                if f"/X/{t.name}/" in v + "/":
                    assert t in runs and runs.index(t) < runs.index(s), (budget, s.name, t.name)


def test_the_default_budget_leaves_out_the_long_arms_and_uses_shipped_encoders(tmp_path):
    from spa_lite import zoo

    names = [s.name for s in STAGES if in_budget(s, "default")]
    assert "01_pretrain_spa_cameras" not in names and "01_pretrain_mae_spa" not in names
    assert all(in_budget(s, "full") for s in STAGES)
    with pytest.raises(ValueError, match="not part of budget='default'.*'full'"):
        run_study("default", tmp_path, only=["01_pretrain_mae_spa"])
    probe = next(s for s in STAGES if s.name == "02_camera_pose_probe")
    shipped = set(zoo.list_releases())
    for budget in ("default", "full"):  # every zoo encoder a budget names is shipped
        for e in stage_parameters(probe, budget, tmp_path)["encoders"]:
            if e.startswith("zoo:"):
                assert e[len("zoo:"):] in shipped, (budget, e, sorted(shipped))


def test_bad_budget_and_stage_fail_clearly(tmp_path):
    with pytest.raises(ValueError, match="budget='huge' is not allowed"):
        run_study("huge", tmp_path)
    with pytest.raises(ValueError, match="stage='nope' does not exist"):
        run_study("smoke", tmp_path, only=["nope"])


def test_the_paper_budget_is_the_vit_b_spa_at_the_papers_sizes_on_cuda_with_bf16(tmp_path):
    from spa_lite.configs import make_config
    from spa_lite.study import effective_parameters

    spa = next(s for s in STAGES if s.name == "01_pretrain_spa")
    p = effective_parameters(spa, "paper", tmp_path)
    assert p["preset"] == "vit-b" and p["size"] == 224 and p["options"] == {"train.device": "cuda", "train.bf16": True}
    c = make_config("spa", p["preset"], p["options"])
    assert (c.encoder.img_size, c.encoder.embed_dim, c.encoder.depth) == (224, 768, 12)
    assert c.model.grid == (128, 128, 32) and (c.model.render.n_samples, c.model.render.n_importance) == (72, 24)
    assert c.train.device == "cuda" and c.train.bf16 and c.train.grad_accum == 8


def test_counted_flops_are_linear_in_the_batch_and_grow_with_the_volume():
    from spa_lite.gpu_cost import count_step_flops

    kw = dict(views=2, size=32, img_size=32)
    one, two = (count_step_flops("spa", "tiny", batch_size=b, **kw) for b in (1, 2))
    assert one.total > 0 and two.total == 2 * one.total and two.per_sample == one.per_sample
    assert sum(one.by_op.values()) == one.total and "aten.convolution_backward" in one.by_op  # backward counted
    bigger = count_step_flops("spa", "tiny", batch_size=1, grid_x=64, **kw)  # twice the voxels
    assert bigger.total > one.total
    mae = count_step_flops("mae", "tiny", batch_size=2, **kw)
    assert mae.total == 2 * count_step_flops("mae", "tiny", batch_size=1, **kw).total


def test_gpu_hours_match_a_hand_computation_and_the_estimate_table(capsys):
    import pytest as pt

    from spa_lite.gpu_cost import GPU_PEAK, RECORDED, gpu_hours
    from spa_lite.study import estimate_table, main

    # 1e12 FLOP/sample x 16 samples/step x 1000 steps = 1.6e16 FLOP; H100 at 50 %: 494.5e12 FLOP/s
    assert gpu_hours(1e12, 2, 8, 1000, "h100", 0.5) == pt.approx(1.6e16 / 494.5e12 / 3600)
    assert gpu_hours(1e12, 2, 8, 1000, "a100", 0.5) == pt.approx(gpu_hours(1e12, 2, 8, 1000, "h100", 0.5) * 989 / 312)
    with pt.raises(ValueError, match="gpu='v100' is not allowed"):
        gpu_hours(1e12, 2, 8, 1000, "v100")
    with pt.raises(ValueError, match="mfu=0"):
        gpu_hours(1e12, 2, 8, 1000, "h100", 0)
    t = estimate_table("paper", mfu=0.3)
    spa = t[t["point"] == "01_pretrain_spa seed 0"].iloc[0]
    assert spa["steps"] == 20000 and spa["samples/step"] == 16
    hand = RECORDED["spa"].total * 16 * 20000 / (GPU_PEAK["h100"] * 0.3) / 3600
    assert spa["h100 h @ 30%"] == pt.approx(hand) and 0.1 < hand < 10
    assert len(t) == 6 and set(t["method"]) == {"spa", "mae"}  # SPA x2 seeds, cameras, MAE-init, MAE x2
    assert main(["--budget", "paper", "--estimate"]) == 0
    printed = capsys.readouterr().out
    assert "total GPU-hours" in printed and "h100 989 TFLOP/s" in printed
    assert main(["--budget", "huge", "--estimate"]) == 2  # refused with one line, as every CLI
