"""The one (task, seed) record store of every embodied evaluation (spa_lite.embodied.engine)."""
import pytest

from spa_lite.embodied.engine import PairStore
from spa_lite.utils.hashing import params_hash


def _record(store, task, **extra):
    return {**store.stamp(task), "row": {"task": task}, **extra}


def test_save_load_and_split(tmp_path):
    st = PairStore(tmp_path, {"a": 1})
    assert st.split("t", [100, 200]) == ({}, [100, 200])
    st.save("t", 100, _record(st, "t", x=1))
    assert st.path("t", 100) == tmp_path / "pairs" / "t__seed100.json"
    done, todo = st.split("t", [100, 200])
    assert todo == [200] and done[("t", 100)]["x"] == 1 and done[("t", 100)]["params_hash"] == params_hash({"a": 1})


def test_other_parameters_stop_the_run(tmp_path):
    PairStore(tmp_path, {"a": 1}).save("t", 100, _record(PairStore(tmp_path, {"a": 1}), "t"))
    with pytest.raises(ValueError, match=r"out_dir=.* holds t__seed100.json from different parameters"):
        PairStore(tmp_path, {"a": 2}).split("t", [100])
    st = PairStore(tmp_path, {"a": 2})
    with pytest.raises(ValueError, match="does not carry this evaluation's params_hash"):
        st.save("t", 200, {"params_hash": "0" * 12})
    assert not st.exists("t", 200)


def test_views_finish_a_seed_only_together(tmp_path):
    st = PairStore(tmp_path, {"a": 1})
    st.save("k", 100, _record(st, "k"), view="left")
    assert st.path("k", 100, "left").name == "k__left__seed100.json"
    assert st.split("k", [100], ["left", "right"]) == ({}, [100])
    st.save("k", 100, _record(st, "k"), view="right")
    done, todo = st.split("k", [100], ["left", "right"])
    assert todo == [] and set(done) == {("k", "left", 100), ("k", "right", 100)}


def test_per_task_parameters(tmp_path):
    """A record depends on its own task's parameters only: adding a task to a finished run resumes it."""
    experts = {"a": "e1"}
    st = PairStore(tmp_path, lambda t: {"expert": experts[t]})
    st.save("a", 100, _record(st, "a"))
    experts["b"] = "e2"
    assert st.split("a", [100])[1] == [] and st.split("b", [100])[1] == [100]
    with pytest.raises(ValueError, match="differ per task"):
        st.params()


@pytest.mark.parametrize("method,encoder", [("random-tiny", "random:tiny"), ("zoo-mae-tiny-2k", "zoo:mae-tiny-2k")])
def test_committed_fig6_records_resume(method, encoder):
    """Fig. 6's committed Meta-World records are found finished by today's parameters (nothing recomputed)."""
    from spa_lite.embodied.runner import EmbodiedConfig
    from spa_lite.utils.paths import REPO_ROOT

    cfg = EmbodiedConfig.from_budget("default", encoder=encoder, tasks="vc1")
    st = PairStore(REPO_ROOT / "data" / "fig6" / "embodied" / method, {**cfg.pair_params(), "size": 64})
    for task in cfg.tasks:
        done, todo = st.split(task, cfg.seeds)
        assert todo == [] and len(done) == len(cfg.seeds)


def test_snapshot_epochs_are_vc1s_periodic_evaluations():
    from spa_lite.embodied.engine import snapshot_epochs

    assert snapshot_epochs(100, 5) == list(range(5, 100, 5)) and 100 not in snapshot_epochs(100, 5)
    assert snapshot_epochs(100, 0) == []
    assert snapshot_epochs(10, 20) == []  # a period past the last epoch: the last epoch only


def test_score_snapshots_picks_the_last_or_the_first_highest_and_seeds_the_episodes():
    from spa_lite.embodied.engine import score_snapshots

    # two seeds; snapshots at epochs 5, 10 and the last (15); the value of a snapshot is set by its state
    trained = [{"policy_config": "cfg", "states": {15: 1.0, 5: 3.0, 10: 3.0}, "losses": [0.5]},
               {"policy_config": "cfg", "states": {15: 2.0, 5: 0.0, 10: 1.0}, "losses": [0.4]}]
    calls = []

    def roll_out(policy_config, state, eps, desc):
        calls.append((state, tuple(eps), desc))
        return [{"ok": state} for _ in eps]

    value = lambda res: sum(r["ok"] for r in res)  # noqa: E731
    last = list(score_snapshots(trained, [100, 200], 2, roll_out, value, "last", "reach"))
    assert [r["seed"] for r in last] == [100, 200]
    assert [c["epoch"] for c in last[0]["curve"]] == [5, 10, 15]  # epoch order, the last epoch last
    assert [r["best"]["epoch"] for r in last] == [15, 15] and [r["best"]["value"] for r in last] == [2.0, 4.0]
    assert calls[0] == (3.0, (100, 101), "reach s100 ep5") and calls[3][1] == (200, 201)  # VC-1's episode seeds
    best = list(score_snapshots(trained, [100, 200], 2, roll_out, value, "max", "reach"))
    assert [r["best"]["epoch"] for r in best] == [5, 15]  # a tie goes to the earlier snapshot
    assert best[0]["best"] is best[0]["curve"][0] and best[1]["best"] is best[1]["curve"][-1]
    assert best[0]["train"] is trained[0]


def test_lazy_pool_starts_no_processes_for_one_worker_or_until_asked(monkeypatch):
    from spa_lite.embodied import engine, rollout

    started = []

    class FakePool:
        def close(self):
            started.append("closed")

        def join(self):
            started.append("joined")

    monkeypatch.setattr(rollout, "make_pool", lambda n: started.append(n) or FakePool())
    with engine.LazyPool(1) as w:
        assert w.get() is None
    with engine.LazyPool(2) as w:
        assert started == []  # nothing until the first unit with work asks
        p = w.get()
        assert w.get() is p and started == [2]
    assert started == [2, "closed", "joined"] and w.pool is None


def _unit_prepare(calls, episodes_of):
    """A fake suite: a tiny real BC dataset, rollouts whose outcome is a function of (epoch kept, episode seed)."""
    import torch

    from spa_lite.embodied.bc import BCConfig
    from spa_lite.embodied.engine import Prepared

    def prepare(task, views):
        calls.append((task, None if views is None else tuple(views)))
        x, y = torch.randn(16, 3, generator=torch.Generator().manual_seed(0)), torch.zeros(16, 2)

        def roll_out(policy_config, policy_state, eps, desc, pool):
            return [{"episode_seed": e, "success": episodes_of(e)} for e in eps]

        def record(r, view):
            return {"row": {"task": task, "view": view, "seed": r["seed"]}, **store_of[0].stamp(task),
                    "scored_epoch": r["best"]["epoch"], "episodes": r["best"]["episodes"]}

        return Prepared(x, y, BCConfig(epochs=4, batch_size=8), [2], roll_out, lambda res: sum(e["success"] for e in res),
                        record, task, f"bc {task}")

    store_of = []
    return prepare, store_of


def test_run_units_writes_a_record_per_view_resumes_and_closes(tmp_path):
    """The one BC loop: a unit with views writes its one training's record under every view; a finished unit
    is read (through ``loaded``) without preparing it again; ``close`` runs even when a unit fails; the timings
    name each run unit."""
    from spa_lite.embodied.engine import run_units

    calls, closed, timings = [], [], {}
    prepare, store_of = _unit_prepare(calls, lambda e: e % 2 == 0)
    store = PairStore(tmp_path, {"a": 1})
    store_of.append(store)
    units = [("t", None), ("k", ["left", "right"])]
    pairs = run_units(store, units, [100, 200], 3, "last", 1, prepare, progress=False,
                      close=lambda: closed.append(1), timings=timings)
    assert set(pairs) == {("t", 100), ("t", 200), ("k", "left", 100), ("k", "right", 100), ("k", "left", 200),
                          ("k", "right", 200)}
    assert pairs[("k", "left", 100)]["row"]["view"] == "left" and pairs[("k", "right", 100)]["row"]["view"] == "right"
    assert pairs[("k", "left", 200)]["episodes"] == pairs[("k", "right", 200)]["episodes"]  # one training, two records
    assert [e["episode_seed"] for e in pairs[("t", 200)]["episodes"]] == [200, 201, 202]
    assert pairs[("t", 100)]["scored_epoch"] == 4 and calls == [("t", None), ("k", ("left", "right"))]
    assert closed == [1] and set(timings) == {"t/prepare_s", "t/bc_s", "k/prepare_s", "k/bc_s"}
    before = {p.name: p.read_text() for p in (tmp_path / "pairs").iterdir()}
    seen = []
    again = run_units(store, units, [100, 200], 3, "last", 1, prepare, progress=False,
                      loaded=lambda k, r: seen.append(k) or r)
    assert again == pairs and len(calls) == 2 and len(seen) == 6  # nothing prepared again, every record loaded
    assert {p.name: p.read_text() for p in (tmp_path / "pairs").iterdir()} == before

    def failing(task, views):
        raise ValueError("demos: too few")

    with pytest.raises(ValueError, match="too few"):
        run_units(store, [("new", None)], [100], 3, "last", 1, failing, progress=False,
                  close=lambda: closed.append(2))
    assert closed == [1, 2]


def test_run_units_scores_the_running_maximum_over_the_kept_snapshots(tmp_path):
    """With score='max' the record holds the first of the best snapshots (here the epoch-2 one, kept by
    ``keep_epochs``), not the last epoch."""
    from spa_lite.embodied.engine import run_units

    calls = []
    prepare, store_of = _unit_prepare(calls, lambda e: True)
    store = PairStore(tmp_path, {"a": 2})
    store_of.append(store)
    pairs = run_units(store, [("t", None)], [100], 2, "max", 1, prepare, progress=False)
    assert pairs[("t", 100)]["scored_epoch"] == 2  # ties: every snapshot succeeds, the first is kept
