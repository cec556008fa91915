"""Frames of a suite's demonstrations with the simulator's state: the data of the ``sup-state`` positive control.

``sup-state`` (issue 26) is the kit's ViT trained to regress the low-dimensional state behind each frame
of the Meta-World demo distribution — the upper bound for a frozen visual encoder under behaviour
cloning. Its frames come from the scripted experts' demonstrations (:mod:`spa_lite.embodied.demos`) of
the five VC-1 tasks, rendered exactly as the evaluation renders them (camera, size, fast render), on
**demo seed families that no evaluation uses**: training ``seed=7`` (episode seeds 1 070 000 + k),
held out ``seed=8``; the BC demos are ``seed=0`` and the evaluation episodes 100 + e, 200 + e, ….

A sample is ``views`` frames of one episode (evenly spaced, with a per-sample offset), so the
pre-training loop's batch of 2 samples × 4 views is 8 frames, as for the other releases. The state is
the 39-D observation, standardised with the training frames' per-dimension mean and sd (constant
dimensions keep sd 1); a held-out set uses the training set's statistics (``stats=``).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from spa_lite.utils.validate import check_range

TRAIN_SEED, HELDOUT_SEED = 7, 8  # demo seed families of the sup-state control (BC demos are seed 0)


SUITES = ("metaworld", "dmc", "adroit")


class DemoFrames(Dataset):
    """``views`` frames per sample from the demos of ``tasks`` (``demos`` per task, demo seed family ``seed``).

    ``suite="metaworld"`` (default): the scripted experts' demos of the five VC-1 tasks (``camera``, ``horizon``),
    the 39-D observation. ``suite="dmc"``: the shipped SAC experts' demos (camera 0, the protocol's 500 policy
    steps; :func:`spa_lite.embodied.dmc.collect_demos`, cached under ``data/demos``), the flat dm_control state —
    its width differs per task, so a DMC control takes one task (or tasks of one width). ``suite="adroit"``: the
    demo expert's successful episodes (relocate: the DAgger student; ``vil_camera``, the protocol's horizon;
    :func:`spa_lite.embodied.adroit.collect_demos`, cached under ``data/demos``), the full observation (relocate
    39-D, pen 45-D): one task a control."""

    def __init__(self, tasks: Sequence[str] | None = None, demos: int = 3, seed: int = TRAIN_SEED, views: int = 4,
                 stride: int = 1, size: int = 64, camera: str = "top_cap2", horizon: int = 500,
                 stats: tuple[np.ndarray, np.ndarray] | None = None, progress: bool = True,
                 suite: str = "metaworld", root=None) -> None:
        from spa_lite.utils.validate import check_choice

        check_range("demos", demos, 1, integer=True)
        check_range("views", views, 1, integer=True)
        check_range("stride", stride, 1, integer=True)
        check_choice("suite", suite, SUITES)
        self.suite = suite
        self.size, self.views = size, views
        self.episodes = []
        if suite == "metaworld":
            from spa_lite.embodied.demos import DemoConfig, load_demos
            from spa_lite.embodied.tasks import VC1_METAWORLD_TASKS

            self.tasks = list(tasks or VC1_METAWORLD_TASKS)
            for t in self.tasks:
                for d in load_demos(DemoConfig(task=t, n_demos=demos, seed=seed, size=size, camera=camera,
                                               horizon=horizon), progress=progress):
                    self.episodes.append({"task": t, "frames": d["frames"], "obs": d["obs"].astype(np.float32),
                                          "episode_seed": int(d["episode_seed"])})
        else:
            from spa_lite.embodied import adroit, dmc
            from spa_lite.embodied.demos import DEMO_ROOT

            root = DEMO_ROOT if root is None else root
            if suite == "dmc":
                self.tasks = [dmc.resolve_dmc_task(t).name for t in (tasks or ["reacher-easy"])]
                collect = dmc.collect_demos
            else:
                self.tasks = [adroit.resolve_adroit_task(t).name for t in (tasks or ["relocate"])]
                collect = adroit.collect_demos
            for t in self.tasks:
                for d in collect(t, n=demos, size=size, seed=seed, root=root, progress=progress):
                    self.episodes.append({"task": t, "frames": d["frames"], "obs": d["state"].astype(np.float32),
                                          "episode_seed": int(d["episode_seed"])})
            widths = {e["obs"].shape[1] for e in self.episodes}
            if len(widths) > 1:
                raise ValueError(f"tasks={self.tasks!r} have states of widths {sorted(widths)}; allowed: tasks of "
                                 f"one width (one {suite} control per task)")
        if not self.episodes:
            raise ValueError(f"tasks={self.tasks!r}: no demonstrations")
        obs = np.concatenate([e["obs"] for e in self.episodes])
        if stats is None:
            mean, sd = obs.mean(0), obs.std(0)
            sd = np.where(sd > 1e-6, sd, 1.0)
            stats = (mean, sd)
        self.stats = (np.asarray(stats[0], np.float32), np.asarray(stats[1], np.float32))
        # samples: (episode, first frame), frames first, first + stride·k/views·... spread over the episode
        self.samples = []
        for i, e in enumerate(self.episodes):
            t = len(e["frames"])
            span = max(1, t // views)
            for start in range(0, span, stride):
                self.samples.append((i, [min(t - 1, start + k * span) for k in range(views)]))

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, idx: int) -> dict:
        i, frames = self.samples[idx]
        e = self.episodes[i]
        rgb = torch.from_numpy(e["frames"][frames].astype(np.float32) / 255.0).permute(0, 3, 1, 2)  # [V, 3, H, W]
        state = (e["obs"][frames] - self.stats[0]) / self.stats[1]
        return {"rgb": rgb.contiguous(), "state": torch.from_numpy(state.astype(np.float32)),
                "scene_id": f"{e['task']}_{e['episode_seed']}", "family": e["task"]}


__all__ = ["DemoFrames", "TRAIN_SEED", "HELDOUT_SEED", "SUITES"]
