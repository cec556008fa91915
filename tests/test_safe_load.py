"""No file runs code (issue 29): a pickle whose ``__reduce__`` would run a command is refused, with a
message naming the parameter and the file, at every place a file enters: ``--encoder`` (probe and
embodied CLIs, ``load_encoder``), ``--init-from``, a resumed run's checkpoint, a snapshot's step, the
probe's feature cache, the BC embedding cache and a shipped expert. The payload here would create a
marker file; the tests assert it never appears. The zoo's hashes live in the package's manifest."""
from __future__ import annotations

import json
import pathlib
import shutil

import pytest
import torch

from spa_lite.utils.io import safe_torch_load


class _Payload:
    """Unpickling this calls ``Path.touch(marker)``: any code at all would run the same way."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


@pytest.fixture
def evil(tmp_path):
    """(write(path, **keys) -> path, marker): a torch file holding the payload beside plausible keys."""
    marker = tmp_path / "PWNED"

    def write(path, **keys):
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save({**keys, "payload": _Payload(marker)}, path)
        return path

    return write, marker


def _refused(err: str, what: str, path) -> bool:
    return f"{what}={str(path)!r} is refused" in err and "never runs code" in err


def test_the_payload_runs_under_a_plain_pickle_load(evil, tmp_path):
    """The control: the same file does run its code when loaded with weights_only=False."""
    write, marker = evil
    f = write(tmp_path / "evil.pt")
    torch.load(f, weights_only=False)
    assert marker.exists()


def test_safe_load_refuses_code_and_keeps_tensors_numbers_and_numpy_state(evil, tmp_path):
    import numpy as np

    write, marker = evil
    with pytest.raises(ValueError) as e:
        safe_torch_load(write(tmp_path / "evil.pt"), "encoder")
    assert _refused(str(e.value), "encoder", tmp_path / "evil.pt") and not marker.exists()
    ok = {"w": torch.arange(3.0), "n": 2, "s": "x", "l": [1.5, None], "np": np.random.get_state()}
    torch.save(ok, tmp_path / "ok.pt")
    back = safe_torch_load(tmp_path / "ok.pt")
    assert torch.equal(back["w"], ok["w"]) and back["l"] == [1.5, None] and np.array_equal(back["np"][1], ok["np"][1])
    (tmp_path / "text.pt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match=r"cache='.*text.pt' cannot be read as a torch file"):
        safe_torch_load(tmp_path / "text.pt", "cache")


def test_encoder_spec_is_refused_in_the_library_and_both_clis(evil, tmp_path, capsys):
    import spa_lite
    from spa_lite.data import build_dataset
    from spa_lite.embodied.__main__ import main as embodied_main
    from spa_lite.probe.__main__ import main as probe_main

    write, marker = evil
    f = write(tmp_path / "evil.pt", encoder_config={}, encoder={})
    with pytest.raises(ValueError) as e:
        spa_lite.load_encoder(f)
    assert _refused(str(e.value), "encoder", f)
    run = tmp_path / "run"
    write(run / "checkpoint.pt", encoder_config={}, encoder={})  # a run folder naming its checkpoint
    with pytest.raises(ValueError) as e:
        spa_lite.load_encoder(run)
    assert _refused(str(e.value), "encoder", run / "checkpoint.pt")
    data = build_dataset(family="objects", scenes=2, views=2, size=64, seed=0, out=tmp_path / "objects", progress=False)
    for main, argv in ((probe_main, ["--data", str(data), "--protocol", "paper", "--quiet"]),
                       (embodied_main, ["--budget", "smoke", "--tasks", "button-press-topdown", "--no-ceiling",
                                        "--workers", "1", "--demo-root", str(tmp_path / "demos")])):
        capsys.readouterr()
        assert main(["--encoder", str(f), *argv, "--out", str(tmp_path / "out")]) == 2
        err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(err) == 1 and _refused(err[0], "encoder", f), err
        assert not (tmp_path / "out").exists() and not (tmp_path / "demos").exists()
    assert not marker.exists()


def test_init_from_resume_and_snapshot_step_are_refused(evil, tmp_path, capsys):
    from spa_lite.pretrain import main as pretrain_main
    from spa_lite.train.checkpoint import load_checkpoint, load_weights
    from spa_lite.train.loop import _ckpt_step

    from spa_lite.data import build_dataset

    write, marker = evil
    f = write(tmp_path / "evil.pt", encoder_config={}, encoder={}, model={}, step=1)
    data = build_dataset(family="rooms", scenes=2, views=2, size=64, seed=0, out=tmp_path / "rooms", progress=False)
    capsys.readouterr()
    rc = pretrain_main(["mae-tiny", "--train.init-from", str(f), "--train.steps", "1", "--data", str(data),
                        "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and _refused(err, "init_from", f), err
    assert not (tmp_path / "out").exists()
    for load in (load_checkpoint, load_weights):  # resume (and --resume of a snapshot) and evaluation
        with pytest.raises(ValueError) as e:
            load(f)
        assert _refused(str(e.value), "checkpoint", f)
    assert _ckpt_step(f) == "unknown"
    assert not marker.exists()


def test_a_resumed_run_with_a_replaced_checkpoint_is_refused(evil, tmp_path):
    from spa_lite.pretrain import run
    from spa_lite.train.synthetic import SyntheticRooms

    write, marker = evil
    kw = dict(img_size=32, batch_size=2, ckpt_every=1, progress=False)
    data = SyntheticRooms(scenes=2, views=2, size=32, seed=0)
    out = run("mae", "tiny", data=data, out=tmp_path / "run", steps=1, **kw)
    write(out / "checkpoint.pt", model={}, optimizer={}, scheduler={}, step=1, config={}, rng=[])
    with pytest.raises(ValueError) as e:
        run("mae", "tiny", data=data, out=out, steps=2, **kw)
    assert _refused(str(e.value), "checkpoint", out / "checkpoint.pt") and not marker.exists()


def test_the_feature_and_embedding_caches_are_refused(evil, tmp_path, monkeypatch):
    import numpy as np

    from spa_lite.embodied.bc import demo_embeddings
    from spa_lite.model.encoder import build_encoder, freeze
    from spa_lite.probe import features
    from spa_lite.train.synthetic import SyntheticRooms

    write, marker = evil
    enc = freeze(build_encoder("tiny", seed=0, img_size=32))
    data = SyntheticRooms(scenes=1, views=2, size=32, seed=0)
    cache = tmp_path / "cache"
    features.cached_features(enc, data, "k", cache_dir=cache, progress=False)  # fills the cache
    for f in cache.glob("*.pt"):  # every pooling's file replaced
        write(f)
    with pytest.raises(ValueError) as e:
        features.cached_features(enc, data, "k", cache_dir=cache, progress=False)
    assert "feature cache=" in str(e.value) and "is refused" in str(e.value)
    demos = [{"episode_seed": 0, "frames": np.zeros((2, 32, 32, 3), np.uint8)}]
    emb = write(tmp_path / "emb.pt")
    with pytest.raises(ValueError) as e:
        demo_embeddings(enc, demos, cache=emb, progress=False)
    assert _refused(str(e.value), "embedding cache", emb)
    assert not marker.exists()


def test_a_shipped_expert_file_is_refused(evil, tmp_path):
    from spa_lite.embodied.experts import load_expert

    write, marker = evil
    f = write(tmp_path / "dmc" / "cheetah-run" / "actor.pt", state_dict={}, meta={})
    with pytest.raises(ValueError) as e:
        load_expert("dmc", "cheetah-run", out=tmp_path)
    assert _refused(str(e.value), "expert", f) and not marker.exists()


# ----------------------------------------------------------------------------- the zoo's manifest
def test_the_package_manifest_covers_every_shipped_release_with_its_card_hash():
    from spa_lite import zoo

    manifest = zoo.read_manifest()
    shipped = zoo.list_releases(zoo.default_zoo_dir())
    assert sorted(manifest) == shipped  # no release without a package hash, no stale entry
    for name in shipped:
        card = zoo.read_card(name, zoo.default_zoo_dir())
        assert manifest[name]["sha256"] == card["sha256"] and manifest[name]["size_bytes"] == card["size_bytes"]


def test_a_release_replaced_with_its_card_is_refused_by_the_manifest(tmp_path):
    """Weights and card rewritten together pass the card's check, but not the package's hash."""
    from spa_lite import zoo

    name = zoo.list_releases(zoo.default_zoo_dir())[0]
    root = tmp_path / "encoders"
    shutil.copytree(zoo.default_zoo_dir() / name, root / name)
    w = root / name / zoo.ENCODER_FILE
    state = safe_torch_load(w)
    state["encoder_ema"] = {k: v + 1 if v.is_floating_point() else v for k, v in state["encoder_ema"].items()}
    torch.save(state, w)
    card = json.loads((root / name / zoo.CARD_FILE).read_text())
    card["sha256"] = zoo.sha256_file(w)
    (root / name / zoo.CARD_FILE).write_text(json.dumps(card))
    assert zoo.zoo_path(name, root) == w  # a zoo of the user's own: the card's hash holds
    with pytest.raises(ValueError, match="differs from the package's manifest"):
        zoo.zoo_path(name, root, manifest=zoo.MANIFEST)
    with pytest.raises(ValueError, match="is not in the package's manifest"):
        zoo.zoo_path(name, root, manifest=tmp_path / "empty_manifest.json")


def test_zoo_names_cards_and_listing_name_what_is_wrong(tmp_path, monkeypatch, capsys):
    from spa_lite import zoo

    root = tmp_path / "encoders"
    for n in ("a", "b", "c"):
        (root / n).mkdir(parents=True)
    (root / "a" / zoo.CARD_FILE).write_text('{"name": "a",\n')  # broken JSON
    (root / "b" / zoo.CARD_FILE).write_text(json.dumps({"name": "b", "method": "mae", "step": 1}))  # no sha256
    (root / "c" / zoo.CARD_FILE).write_text(json.dumps({"name": "c", "method": "mae", "step": 1, "sha256": "0" * 64,
                                                        "size_bytes": 1, "cpu_hours": 0.1}))
    with pytest.raises(ValueError, match=r"'.*a/card.json' is not valid JSON"):
        zoo.read_card("a", root)
    with pytest.raises(ValueError, match=r"card '.*b/card.json' lacks \['sha256', 'size_bytes', 'cpu_hours'\]"):
        zoo.read_card("b", root)
    for bad in ("../encoders/c", "..", "c/"):
        with pytest.raises(ValueError, match=rf"encoder='zoo:{bad}' is not a release name; allowed: \['a', 'b', 'c'\]"):
            zoo.zoo_path(bad, root)
    monkeypatch.setenv("SPA_LITE_ZOO", str(root))
    capsys.readouterr()
    assert zoo.main(["list"]) == 1  # the broken releases flagged, the good one listed
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[:2] for line in out] == [["a", "BROKEN"], ["b", "BROKEN"], ["c", "mae"]]
    assert zoo.main(["verify", "b"]) == 2
    assert "lacks ['sha256'" in capsys.readouterr().err


def test_sac_experts_resume_from_tensors_and_arrays_only(tmp_path, monkeypatch):
    """The SAC work folder holds no pickle the kit reads: the model's tensors (SB3's zip, read with
    load_data=False, i.e. without its cloudpickled attributes) and the replay buffer as an npz. A resume
    continues the step count and the buffer; a zip whose tensors carry a payload is refused."""
    import io
    import zipfile

    import numpy as np

    from spa_lite.embodied import experts
    from spa_lite.embodied.dmc import make_gym_env

    monkeypatch.setattr(experts, "CURVE_EPISODES", 1)
    monkeypatch.setattr(experts, "ship", lambda *a, **k: {})  # shipping evaluates 20 episodes; not needed here
    work = tmp_path / "work"
    experts.train("dmc", "reacher-easy", steps=200, eval_every=100, work=work, out=tmp_path / "out", progress=False)
    wd = experts.work_dir("dmc", "reacher-easy", work)
    assert (wd / "replay.npz").is_file() and not (wd / "replay.pkl").exists()
    with np.load(wd / "replay.npz", allow_pickle=False) as z:
        assert int(z["pos"]) == 199 and z["actions"].shape[0] == 199
    env = make_gym_env("reacher-easy", seed=0)
    saved = experts._load_sac(wd / "model.zip", env, 0, 200)
    experts.train("dmc", "reacher-easy", steps=300, eval_every=100, work=work, out=tmp_path / "out", progress=False)
    meta = json.loads((wd / "meta.json").read_text())
    assert meta["steps"] == 300 and meta["resumes"] == 1
    resumed = experts._load_sac(wd / "model.zip", env, 0, 300)
    assert float(resumed.log_ent_coef) == float(saved.log_ent_coef)  # no gradient step before learning_starts
    # a payload inside the zip's tensors
    marker = tmp_path / "PWNED"
    with zipfile.ZipFile(wd / "model.zip") as z:
        files = {n: z.read(n) for n in z.namelist()}
    buf = io.BytesIO()
    torch.save({"x": _Payload(marker)}, buf)
    files["policy.pth"] = buf.getvalue()
    with zipfile.ZipFile(tmp_path / "evil.zip", "w") as z:
        for n, d in files.items():
            z.writestr(n, d)
    with pytest.raises(ValueError, match=r"SAC checkpoint='.*evil.zip' is refused or unreadable.*it names"):
        experts._load_sac(tmp_path / "evil.zip", env, 0, 300)
    assert not marker.exists()
    (wd / "replay.npz").unlink()
    (wd / "replay.pkl").write_bytes(b"old")
    with pytest.raises(ValueError, match="replay.pkl is a pickled replay buffer, which spa-lite no longer reads"):
        experts.train("dmc", "reacher-easy", steps=400, work=work, out=tmp_path / "out", progress=False)
    env.close()
    import gc

    gc.collect()  # free the environments' GL contexts now, not at interpreter exit (EGL is gone by then)


def test_a_gradient_steps_change_is_a_recorded_segment_that_later_resumes_keep(tmp_path, monkeypatch):
    from spa_lite.embodied import experts

    monkeypatch.setattr(experts, "CURVE_EPISODES", 1)
    monkeypatch.setattr(experts, "ship", lambda *a, **k: {})
    work, out = tmp_path / "work", tmp_path / "out"
    with pytest.raises(ValueError, match="gradient_steps=0"):
        experts.train("dmc", "reacher-easy", steps=100, work=work, out=out, progress=False, gradient_steps=0)
    experts.train("dmc", "reacher-easy", steps=100, eval_every=100, work=work, out=out, progress=False)
    wd = experts.work_dir("dmc", "reacher-easy", work)
    assert json.loads((wd / "meta.json").read_text())["segments"] == []
    experts.train("dmc", "reacher-easy", steps=200, eval_every=100, work=work, out=out, progress=False,
                  gradient_steps=2)
    seen = []
    real_learn = experts._load_sac

    def spy(*a, **k):  # the model a plain resume trains
        m = real_learn(*a, **k)
        seen.append(m)
        return m

    monkeypatch.setattr(experts, "_load_sac", spy)
    experts.train("dmc", "reacher-easy", steps=300, eval_every=100, work=work, out=out, progress=False)
    meta = json.loads((wd / "meta.json").read_text())
    assert meta["segments"] == [{"from_step": 100, "gradient_steps": 2}] and meta["steps"] == 300
    assert seen and seen[0].gradient_steps == 2  # the plain resume kept the recorded change
    assert meta["sac"]["gradient_steps"] == experts.SAC_PARAMS["gradient_steps"]  # the run's start, unchanged
