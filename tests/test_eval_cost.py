"""docs/encoder_costs.md is generated from the budgets it reports (regenerated here and compared), and its
counting rules hold on hand-computed cases."""
from spa_lite import eval_cost


def test_the_cost_page_is_what_the_generator_writes(tmp_path):
    fresh = eval_cost.write_doc(tmp_path / "costs.md").read_text()
    assert fresh == eval_cost.DOC.read_text(), "docs/encoder_costs.md is stale: run python -m spa_lite.eval_cost"


def test_frames_follow_the_budgets():
    from spa_lite.embodied.runner import EmbodiedConfig

    mw = next(f for f in eval_cost.benchmark_frames("paper") if f.benchmark.startswith("Meta-World BC"))
    c = EmbodiedConfig.from_budget("paper", tasks="vc1")
    # 5 tasks x (25 demos + 5 seeds x 20 episodes) x 500 steps, one evaluation (the last epoch)
    assert (c.demos, len(c.seeds), c.episodes, c.horizon) == (25, 5, 20, 500)
    assert mw.demo_frames == 5 * 25 * 500 and mw.rollout_frames == 5 * 5 * 20 * 500
    assert eval_cost._evals(100, 5) == 20 and eval_cost._evals(100, 0) == 1 and eval_cost._evals(None, None) == 1


def test_vit_b_forward_is_its_known_flops():
    flops, size = eval_cost.encoder_flops("timm:vit_base_patch16_224")
    assert size == 224
    assert 34e9 < flops < 36e9  # ViT-B/16 at 224 px: 17.6 GMAC = 35.1 GFLOP (matmuls and convolutions)
