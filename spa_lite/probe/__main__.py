"""CLI: ``python -m spa_lite.probe --encoder RUN --data DIR --seeds 3 --epochs 100 --out OUT``.

``--encoder`` may be repeated or comma-separated to compare encoders in one call (one
folder per encoder and pooling under OUT, plus OUT/summary.csv); a single encoder with one
pooling and no controls writes OUT/result.json and OUT/pairs.csv directly. Reruns skip
finished seeds.

    # the controlled default protocol with its control rows and three poolings
    python -m spa_lite.probe --encoder random:tiny --encoder RUN --data DIR --out OUT \\
        --pooling cls,mean,grid2x2 --controls constant,noise,pixels8,pose:0.1,pose:0.3
    # Appendix F as written
    python -m spa_lite.probe --encoder RUN --data DIR --out OUT --protocol paper
    # the dense 3D probes (depth and normals from patch features; any family, held out by scene)
    python -m spa_lite.probe --task depth,normals --head linear,dpt --encoder random:tiny --data DIR --out OUT
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Annotated

import tyro

from spa_lite.probe.dense import DENSE_CONTROLS, HEADS, TASKS as DENSE_TASKS
from spa_lite.probe.features import POOLINGS
from spa_lite.probe.protocol import DEFAULT_PROTOCOL, PROTOCOLS
from spa_lite.probe.run import run_probe, run_probes
from spa_lite.probe.tables import paired_differences, probe_table
from spa_lite.probe.train import ProbeConfig


def _list(values) -> list[str]:
    return [v.strip() for arg in values for v in arg.split(",") if v.strip()]


@dataclass
class ProbeArgs:
    """Probe frozen encoders: the zero-shot camera-pose probe (``--task pose``, the default) or the dense depth /
    normal probes (``--task depth,normals``), with their control rows and paired scene-bootstrap intervals."""

    data: str
    """dataset folder from spa_lite.data.build_dataset (train/val splits)"""
    out: str
    """output folder"""
    encoder: tuple[str, ...] = ()
    """run folder, checkpoint file, zoo:NAME, timm:NAME or random:<preset>[:<seed>]; repeat or comma-separate"""
    protocol: str = DEFAULT_PROTOCOL
    """controlled (early stopping on the last 10 % of training scenes) or paper (Appendix F, all epochs)"""
    seeds: int = 3
    """number of probe seeds (3, as the paper)"""
    seed: int = 0
    """first probe seed"""
    epochs: int = 100
    """probe epochs (paper: 100; the cap with early stopping)"""
    batch_size: int = 64
    """pairs per step"""
    lr: float = 1e-3
    """OneCycle max learning rate (paper: 1e-3)"""
    pooling: Annotated[tuple[str, ...], tyro.conf.arg(aliases=("--readout",))] = ()
    """readout(s) / feature pooling(s): cls (the paper's; the default), mean, grid2x2, grid:K or attn[:H] (a learned
    attentive pooling of the patch tokens, trained with the probe); repeat or comma-separate"""
    controls: tuple[str, ...] = ()
    """control rows: constant, noise, pixels8, pose:<sigma> (dense: constant, noise, pixels); repeat or comma-separate"""
    image_size: int | None = None
    """resize views to this side before encoding"""
    translation_norm: str = "mean"
    """mean (divide by the training pairs' mean |t|) or none"""
    n_boot: int = 2000
    """bootstrap resamples of held-out scenes (intervals)"""
    device: str = "auto"
    """auto (cuda when available) | cpu | cuda: where the frozen encoder and the probe run"""
    any_family: bool = False
    """probe a dataset of another family than objects (or a mix); the pose protocols are defined on objects
    scenes, so this is refused without the flag"""
    no_cache: bool = False
    """do not read or write the feature cache"""
    task: tuple[str, ...] = ()
    """pose (the camera-pose probe; the default) or the dense probes depth, normals; repeat or comma-separate
    (pose and dense tasks are run separately)"""
    head: tuple[str, ...] = ()
    """the dense probes' head(s): linear (the default), dpt; repeat or comma-separate"""
    quiet: bool = False
    """no progress bars"""


# the help's lists are written out (tyro reads literal docstrings); they must stay the code's
assert set(POOLINGS) >= {"cls", "mean"} and tuple(DENSE_TASKS) == ("depth", "normals") and tuple(HEADS) == ("linear", "dpt")
assert set(PROTOCOLS) == {"controlled", "paper"}


def parse_args(argv=None) -> ProbeArgs | int:
    """The command line as :class:`ProbeArgs` (tyro), or the exit code of a refused one / of ``--help``."""
    from spa_lite.utils.tyro_cli import parse_cli

    args, code = parse_cli(ProbeArgs, argv, prog="python -m spa_lite.probe", description=__doc__,
                           config=(tyro.conf.UseAppendAction,))
    return code if args is None else args


def _dense_main(a, tasks: list[str]) -> int:
    from spa_lite.probe.dense import DenseProbeConfig, dense_table, run_dense_probes

    encoders, heads = _list(a.encoder), _list(a.head) or ["linear"]
    controls = _list(a.controls) or list(DENSE_CONTROLS)
    try:
        if _list(a.pooling):
            raise ValueError(f"pooling={_list(a.pooling)} applies to --task pose only; the dense probes read the patch "
                             f"tokens")
        for c in controls:
            if c not in DENSE_CONTROLS:
                raise ValueError(f"controls={controls}: {c!r} is not a dense-probe control; allowed: {list(DENSE_CONTROLS)}")
        results = run_dense_probes(encoders, a.data, a.out, tasks=tasks, heads=heads, controls=controls,
                                   cfg=DenseProbeConfig(), seed=a.seed, image_size=a.image_size, n_boot=a.n_boot,
                                   progress=not a.quiet)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    import pandas as pd

    with pd.option_context("display.width", 200):
        print(dense_table(results).to_string(index=False))
    return 0


def main(argv=None) -> int:
    from spa_lite.utils.validate import check_out_dir

    a = parse_args(argv)
    if isinstance(a, int):
        return a
    try:
        check_out_dir("out", a.out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    tasks = _list(a.task) or ["pose"]
    bad = [t for t in tasks if t not in ("pose", *DENSE_TASKS)]
    if bad or ("pose" in tasks and len(tasks) > 1):
        print(f"error: task={tasks} not allowed; allowed: pose, or dense tasks from {list(DENSE_TASKS)}", file=sys.stderr)
        return 2
    if tasks != ["pose"]:
        return _dense_main(a, tasks)
    if _list(a.head):
        print(f"error: head={_list(a.head)} applies to the dense tasks {list(DENSE_TASKS)} only", file=sys.stderr)
        return 2
    encoders, poolings, controls = _list(a.encoder), _list(a.pooling) or ["cls"], _list(a.controls)
    try:
        if not encoders and not controls:
            raise ValueError("encoder=[] and controls=[]; allowed: at least one --encoder or --controls")
        cfg = ProbeConfig(epochs=a.epochs, batch_size=a.batch_size, lr=a.lr)
        kw = dict(seeds=a.seeds, seed=a.seed, cfg=cfg, image_size=a.image_size, protocol=a.protocol,
                  translation_norm=a.translation_norm, n_boot=a.n_boot, progress=not a.quiet, device=a.device,
                  any_family=a.any_family)
        if a.no_cache:
            kw["cache_dir"] = None
        if len(encoders) == 1 and len(poolings) == 1 and not controls:
            results = [run_probe(encoders[0], a.data, a.out, pooling=poolings[0], **kw)]
        else:
            results = run_probes(encoders, a.data, a.out, poolings=poolings, controls=controls, **kw)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(probe_table(results).to_string(index=False))
    if len(results) > 1:
        import pandas as pd

        from spa_lite.probe.run import read_pairs

        with pd.option_context("display.max_colwidth", 200):
            diffs = paired_differences(read_pairs(a.out), n_boot=a.n_boot)
            print(diffs[["metric", "verdict", "holm"]].to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
