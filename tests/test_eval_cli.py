"""spa-lite eval: one config tree (tyro) over every embodied suite, the same flags everywhere."""
import pytest

from spa_lite.embodied import eval_cli, suites
from spa_lite.embodied.eval_cli import EvalArgs, adapters, parse, sizes_for


def test_every_suite_has_the_same_flags(capsys):
    flags = ("--encoder", "--readout", "--budget", "--out", "--tasks", "--demos", "--episodes", "--seeds", "--epochs",
             "--eval-every", "--score", "--horizon", "--size", "--history", "--ceiling", "--workers", "--device")
    for suite in ("metaworld", "kitchen", "diffusion", "dmc", "adroit", "trifinger"):
        with pytest.raises(SystemExit) as e:
            parse([suite, "--help"])
        assert e.value.code == 0
        text = " ".join(capsys.readouterr().out.split())
        assert all(f in text for f in flags), (suite, [f for f in flags if f not in text])
        assert "default: cls" in text and "default: default" in text  # defaults shown


def test_encoders_repeat_and_sizes_parse():
    suite, a = parse(["dmc", "--encoder", "zoo:mae-tiny-2k", "--encoder", "random:tiny", "--episodes", "3",
                      "--no-ceiling", "--readout", "grid:2"])
    assert suite == "dmc" and a.encoder == ("zoo:mae-tiny-2k", "random:tiny") and a.episodes == 3
    assert a.ceiling is False and a.readout == "grid:2"
    assert sizes_for("dmc", a) == {"episodes": 3}
    assert parse(["metaworld"])[1].encoder == ()  # none given: random:tiny at run time


def test_a_size_the_suite_lacks_is_refused_naming_it():
    with pytest.raises(ValueError, match=r"--epochs=5 is not a size of suite 'kitchen'; allowed: .*--episodes"):
        sizes_for("kitchen", EvalArgs(epochs=5))
    with pytest.raises(ValueError, match="--history=2 is not a size of suite 'diffusion'"):
        sizes_for("diffusion", EvalArgs(history=2))


def test_usage_errors_are_one_line(capsys):
    assert eval_cli.main(["nosuch"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1
    assert eval_cli.main(["dmc", "--episodes", "x"]) == 2


def test_bad_values_name_the_parameter_before_anything_runs(tmp_path, capsys):
    assert eval_cli.main(["dmc", "--budget", "huge", "--out", str(tmp_path / "o")]) == 2
    assert "budget='huge'" in capsys.readouterr().err and not (tmp_path / "o").exists()
    assert eval_cli.main(["dmc", "--readout", "max", "--out", str(tmp_path / "o")]) == 2
    assert "readout" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_registered_suite_is_a_subcommand(tmp_path, capsys):
    """The toy suite of test_embodied_suites runs end to end through `spa-lite eval toy`."""
    from test_embodied_suites import toy_suite

    suites.register("toy", toy_suite)
    try:
        assert "toy" in adapters()
        code = eval_cli.main(["toy", "--budget", "smoke", "--encoder", "control:pixels8", "--workers", "1",
                              "--out", str(tmp_path / "toy"), "--demo-root", str(tmp_path), "--quiet"])
        out = capsys.readouterr().out
        assert code == 0 and "state ceiling" in out and "control-pixels8" in out
        assert (tmp_path / "toy" / "result.json").is_file()
    finally:
        suites.unregister("toy")


def test_every_embodied_cli_declares_the_shared_flags_once():
    """The five embodied CLIs extend one set of shared flags (cli_flags): same names, types and defaults; the
    diffusion policy re-declares only its one-process default."""
    import dataclasses
    import typing

    from spa_lite.embodied.__main__ import EmbodiedCLIArgs
    from spa_lite.embodied.cli_flags import SHARED_FLAGS, ReadoutFlags, RunFlags, SizeFlags
    from spa_lite.embodied.cortexbench_eval import SuiteCLIArgs
    from spa_lite.embodied.demos import DEMO_ROOT
    from spa_lite.embodied.diffusion import DPCLIArgs
    from spa_lite.embodied.kitchen_eval import KitchenCLIArgs

    base = {f.name: f for b in (ReadoutFlags, SizeFlags, RunFlags) for f in dataclasses.fields(b)}
    assert set(base) == set(SHARED_FLAGS)
    base_hints = {k: v for b in (ReadoutFlags, SizeFlags, RunFlags) for k, v in typing.get_type_hints(b).items()}
    assert base["demo_root"].default == str(DEMO_ROOT)
    for cls in (EvalArgs, EmbodiedCLIArgs, SuiteCLIArgs, KitchenCLIArgs, DPCLIArgs):
        assert issubclass(cls, (ReadoutFlags, SizeFlags, RunFlags)), cls
        fields, hints = {f.name: f for f in dataclasses.fields(cls)}, typing.get_type_hints(cls)
        for name in SHARED_FLAGS:
            assert hints[name] == base_hints[name], (cls, name, hints[name])
            expected = 1 if (cls is DPCLIArgs and name == "workers") else base[name].default
            assert fields[name].default == expected, (cls, name, fields[name].default)
