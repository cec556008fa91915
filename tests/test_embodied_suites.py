"""A suite is one module plus one registry line: a toy suite written in this file runs through the engine.

The toy: a point on a line must reach a goal. Its state is (position, goal); the frame shows both as bright
columns, so a frozen encoder could see them. Its expert is exact. The engine must train, roll out, score, write
resumable records, compare with the state ceiling, and refuse what it refuses for the shipped suites."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from spa_lite.embodied import suites
from spa_lite.embodied.cortexbench_eval import (SuiteEvalConfig, compare, config_factory, run_suite,
                                                suite_config)
from spa_lite.embodied.budgets import Budget
from spa_lite.embodied.suites import Suite, get_suite

HORIZON = 12


class ToyEnv:
    def __init__(self, task, horizon=HORIZON):
        self.horizon = horizon

    def reset(self, seed):
        rng = np.random.default_rng(seed)
        self.pos, self.goal, self.t = float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), 0
        return self._obs()

    def _obs(self):
        return np.array([self.pos, self.goal], dtype=np.float32)

    def step(self, a):
        self.pos = float(np.clip(self.pos + 0.25 * float(np.clip(a[0], -1, 1)), -1, 1))
        self.t += 1
        return self._obs(), -abs(self.pos - self.goal), self.t >= self.horizon, {}

    def render(self, size):
        img = np.zeros((size, size, 3), np.uint8)
        for v, ch in ((self.pos, 0), (self.goal, 1)):
            img[:, int((v + 1) / 2 * (size - 1)), ch] = 255
        return img

    def success(self):
        return abs(self.pos - self.goal) < 0.15

    def close(self):
        pass


def _demos(cfg, task, size, root, progress, experts):
    out = []
    for k in range(cfg.demos):
        env, seed = ToyEnv(task), 1_000_000 + cfg.demo_seed * 1000 + k
        s, frames, states, actions, done = env.reset(seed), [], [], [], False
        while not done:
            a = np.array([np.clip((env.goal - env.pos) / 0.25, -1, 1)], dtype=np.float32)
            if size is not None:
                frames.append(env.render(size))
            states.append(s)
            actions.append(a)
            s, _, done, _ = env.step(a)
        d = {"episode_seed": seed, "actions": np.stack(actions), "state": np.stack(states), "success": env.success()}
        if size is not None:
            d["frames"] = np.stack(frames)
        out.append(d)
    return out


def toy_suite() -> Suite:
    return Suite(
        name="toy", benchmark="toy", label="toy-lite", tasks=("reach",), runnable=("reach",),
        resolve=lambda t: {"reach": "reach"}[t], horizon=lambda t: HORIZON, proprio_dim=lambda t: 0,
        make_env=lambda task, horizon: ToyEnv(task, horizon), expert_id=lambda task, experts: "exact-v1",
        demos=_demos, demo_path=lambda cfg, task, size, root, experts: Path(root) / f"toy_{task}_{size}_{cfg.demos}.npz",
        demo_summary=lambda demos: {"n": len(demos)}, score_name="success %",
        episode_outcome=lambda env, ret: {"success": bool(env.success()), "score": 100.0 * bool(env.success())},
        episode_columns=("success",), raw=lambda eps: f"{100 * np.mean([e['success'] for e in eps]):.1f}",
        budgets={"smoke": Budget("smoke", tasks=("reach",), demos=20, episodes=8, seeds=(100, 200), epochs=60,
                                 eval_every=0, score="last", purpose="the toy's")},
        defaults={"episodes": 8, "batch_size": 64})


@pytest.fixture
def toy():
    suites.register("toy", toy_suite)
    yield
    suites.unregister("toy")


def test_registry_lists_the_shipped_suites_and_refuses_unknown_ones(toy):
    assert {"dmc", "adroit", "trifinger", "toy"} <= set(suites.suite_names())
    with pytest.raises(ValueError, match="suite='nope'"):
        get_suite("nope")
    with pytest.raises(ValueError, match="shipped suite"):
        suites.register("dmc", toy_suite)


def test_the_toy_runs_through_the_engine_and_resumes(toy, tmp_path):
    cfg = suite_config("toy", "smoke", obs_mode="state", workers=1)
    assert cfg.episodes == 8 and cfg.batch_size == 64 and cfg.budget == "smoke"
    df = run_suite(cfg, tmp_path / "m", demo_root=tmp_path, progress=False)
    assert list(df.task) == ["reach", "reach"] and set(df.benchmark) == {"toy"}
    # the state policy learns the exact expert: well above what a random walk reaches
    assert df.value.mean() >= 50
    pairs = sorted(p.name for p in (tmp_path / "m" / "pairs").iterdir())
    assert pairs == ["reach__seed100.json", "reach__seed200.json"]
    before = (tmp_path / "m" / "pairs" / pairs[0]).read_text()
    again = run_suite(cfg, tmp_path / "m", demo_root=tmp_path, progress=False)  # resumes: nothing rewritten
    assert again.equals(df) and (tmp_path / "m" / "pairs" / pairs[0]).read_text() == before
    with pytest.raises(ValueError, match="from different parameters"):
        run_suite(dataclasses.replace(cfg, lr=5e-4), tmp_path / "m", demo_root=tmp_path, progress=False)


def test_the_toy_comparison_has_its_ceiling_and_paired_intervals(toy, tmp_path):
    s = compare("toy", ["control:pixels8"], tmp_path / "cmp", "smoke", demo_root=tmp_path, progress=False, workers=1)
    assert set(s["mean"]) == {"control-pixels8", "state-oracle"} and s["suite"] == "toy-lite"
    d = s["intervals"]["differences"][0]
    assert {d["a"], d["b"]} == {"control-pixels8", "state-oracle"} and "verdict" in d
    assert json.loads((tmp_path / "cmp" / "result.json").read_text())["budget"] == "smoke"


@pytest.mark.parametrize("suite,cls_path", [("dmc", "dmc_eval.DMCEvalConfig"), ("adroit", "adroit_eval.AdroitEvalConfig"),
                                            ("trifinger", "trifinger_eval.TriFingerEvalConfig")])
def test_the_generic_config_is_the_suites_own(suite, cls_path):
    """Built from the registry, a shipped suite's config equals its own class's, so its records' hashes do."""
    import importlib

    mod, name = cls_path.split(".")
    cls = getattr(importlib.import_module(f"spa_lite.embodied.{mod}"), name)
    for budget in get_suite(suite).budgets:
        a = suite_config(suite, budget, obs_mode="state")
        b = cls.from_budget(budget, obs_mode="state")
        assert dataclasses.asdict(a) == dataclasses.asdict(b) and a.pair_params() == b.pair_params()
    assert dataclasses.asdict(config_factory(suite)(obs_mode="state")) == dataclasses.asdict(cls(obs_mode="state"))
    assert isinstance(config_factory(suite)(obs_mode="state"), SuiteEvalConfig)


def test_every_suite_is_in_the_one_registry_with_its_engine(toy):
    """Meta-World, Kitchen and the diffusion policy are named suites of the same registry as the CortexBench ones;
    each resolves to an engine whose config class holds the suite's sizes."""
    names = suites.suite_names()
    assert names[:6] == ("metaworld", "dmc", "adroit", "trifinger", "kitchen", "diffusion") and "toy" in names
    assert suites.cortexbench_names() == ("dmc", "adroit", "trifinger", "toy")
    engines = {n: suites.get_engine(n).engine for n in ("metaworld", "kitchen", "diffusion", "toy")}
    assert engines == {"metaworld": "spa_lite.embodied.runner", "kitchen": "spa_lite.embodied.kitchen_eval",
                       "diffusion": "spa_lite.embodied.diffusion", "toy": "spa_lite.embodied.cortexbench_eval"}
    assert suites.get_engine("metaworld").config().__name__ == "EmbodiedConfig"
    assert suites.get_engine("toy").config() is SuiteEvalConfig
    with pytest.raises(ValueError, match=r"suite='kitchen' runs its own engine \(spa_lite.embodied.kitchen_eval\)"):
        get_suite("kitchen")
    with pytest.raises(ValueError, match="suite='metaworld' runs its own engine"):
        SuiteEvalConfig(suite="metaworld")
    # one line each, without building a suite (no simulator imported for --help)
    assert suites.describe("dmc").startswith("DMControl, CortexBench's protocol")
    assert suites.describe("toy") == "the toy suite"


def test_a_suite_with_its_own_engine_is_one_registration(tmp_path):
    """A suite whose engine is its own (as Meta-World's and Kitchen's) registers an Engine; ``spa-lite eval``
    then parses its sizes against its config class, refuses the sizes it lacks, and calls its comparison."""
    from spa_lite.embodied import eval_cli
    from spa_lite.embodied.suites.base import Engine

    @dataclasses.dataclass
    class OwnConfig:
        tasks: list | None = None
        episodes: int = 3

    calls = []

    def own():
        """A suite with an engine of its own."""
        return Engine("own", lambda: OwnConfig, lambda *a, **kw: calls.append((a, kw)), "tests")

    suites.register("own", own)
    try:
        assert suites.describe("own") == "A suite with an engine of its own."
        assert "own" not in suites.cortexbench_names()
        out = eval_cli.run("own", eval_cli.parse(["own", "--episodes", "5", "--out", str(tmp_path / "o")])[1])
        (encoders, folder, budget, ceiling, _, _), kw = calls[0]
        assert folder == out == tmp_path / "o" and budget == "default" and kw["episodes"] == 5
        with pytest.raises(ValueError, match="--demos=4 is not a size of suite 'own'; allowed: --tasks, --episodes"):
            eval_cli.run("own", eval_cli.parse(["own", "--demos", "4", "--out", str(tmp_path / "p")])[1])
    finally:
        suites.unregister("own")


def test_the_own_engine_suites_dispatch_to_their_comparisons(monkeypatch, tmp_path):
    """``spa-lite eval metaworld|kitchen|diffusion`` call Meta-World's, Kitchen's and the diffusion policy's own
    comparison with the encoders, folder, budget, ceiling and sizes; Meta-World's smoke budget runs its quick task."""
    from spa_lite.embodied import compare, diffusion, eval_cli, kitchen_eval
    from spa_lite.embodied.suites.metaworld import SMOKE_TASK

    calls = {}

    def spy(name):
        def run(encoders, out, budget="default", *a, **kw):
            calls[name] = (list(encoders), Path(out), budget, kw)
        return run

    monkeypatch.setattr(compare, "run_comparison", spy("metaworld"))
    monkeypatch.setattr(kitchen_eval, "run_kitchen_comparison", spy("kitchen"))
    monkeypatch.setattr(diffusion, "run_dp_comparison", spy("diffusion"))
    for suite, argv in (("metaworld", ["--budget", "smoke"]), ("kitchen", ["--episodes", "3", "--no-ceiling"]),
                        ("diffusion", ["--tasks", "reach", "--episodes", "2"])):
        out = tmp_path / suite
        eval_cli.run(suite, eval_cli.parse([suite, "--encoder", "random:tiny", "--out", str(out), *argv])[1])
        encoders, folder, budget, kw = calls[suite]
        assert encoders == ["random:tiny"] and folder == out, suite
    assert calls["metaworld"][2] == "smoke" and calls["metaworld"][3]["tasks"] == SMOKE_TASK
    assert calls["kitchen"][3]["episodes"] == 3 and calls["kitchen"][3]["ceiling"] is False
    assert calls["diffusion"][3]["tasks"] == "reach" and calls["diffusion"][3]["ceiling"] is True


def test_a_cortexbench_suite_runs_under_its_registry_name(tmp_path):
    """A Suite registered under another name than its own runs under the registry's name; an unknown name is
    refused listing the CortexBench engine's suites only."""
    suites.register("toy2", toy_suite)
    try:
        eng = suites.get_engine("toy2")
        assert eng.name == "toy2"
        s = eng.compare(["control:pixels8"], tmp_path / "c", "smoke", False, tmp_path, False, workers=1)
        assert set(s["mean"]) == {"control-pixels8"}
        with pytest.raises(ValueError, match=r"suite='nosuch'.*dmc.*toy2") as e:
            get_suite("nosuch")
        assert "kitchen" not in str(e.value) and "metaworld" not in str(e.value)
    finally:
        suites.unregister("toy2")
