"""Control rows of every probe table: what the probe scores without, and with, pose information.

A control is given where an encoder is, as a spec string, and goes through the same pairs,
targets, probe, early stopping and scoring (:func:`spa_lite.probe.run.run_probe`):

- ``control:constant`` — no probe: the MSE-optimal constant (the mean training target). The
  floor a feature must beat to carry any pose information.
- ``control:noise`` — Gaussian noise features (192 per view, fixed per sample and view): the
  probe *must* score like the constant (inside its interval); if it scores better the scoring
  leaks, if worse the probe memorises training pairs (what 100 epochs without early stopping do).
- ``control:pixels8`` — the raw RGB image area-downsampled to 8×8 (192 per view): what the
  pixels alone give; an encoder worse than this has lost pose information pixels carry.
- ``control:pose:<σ>`` — the *true* relative pose of the pair (rotation matrix, 9, and
  translation ÷ the training scale, 3) plus Gaussian noise N(0, σ²) per entry: the probe's
  ceiling at a known information level. Its error must grow with σ and beat the constant by a
  wide margin, else the probe cannot read pose even when it is there.

Noise is drawn from fixed seeds per split (:data:`NOISE_SEEDS`), so a control's features are
the same in every run; the probe seed only changes the probe.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from spa_lite.probe.geometry import relative_pose
from spa_lite.utils.validate import check_choice, check_range

PREFIX = "control:"
KINDS = ("constant", "noise", "pixels8", "pose")
NOISE_DIM = 192  # per view, the tiny ViT's width
PIXEL_SIDE = 8  # pixels8: 8 x 8 x 3 = 192 per view
NOISE_SEEDS = {"train": 0, "heldout": 1}  # feature noise per split (fixed: part of the control)
DEFAULT_CONTROLS = ("constant", "noise", "pixels8", "pose:0.1", "pose:0.3")  # the table


@dataclass(frozen=True)
class Control:
    """A parsed control spec."""

    kind: str  # one of KINDS
    sigma: float = 0.0  # noise sd on the true-pose features (kind "pose")

    @property
    def spec(self) -> str:
        return PREFIX + (f"pose:{self.sigma:g}" if self.kind == "pose" else self.kind)

    @property
    def label(self) -> str:
        return {"constant": "best constant", "noise": "Gaussian noise features",
                "pixels8": "raw pixels 8×8"}.get(self.kind, f"true pose + noise σ={self.sigma:g}")

    @property
    def needs_probe(self) -> bool:
        return self.kind != "constant"

    @property
    def per_view(self) -> bool:
        """True when the control gives each view a feature (paired like an encoder's)."""
        return self.kind in ("noise", "pixels8")


def is_control(spec) -> bool:
    return isinstance(spec, str) and spec.startswith(PREFIX)


def parse_control(spec: str) -> Control:
    """``control:constant|noise|pixels8|pose:<σ>`` (the prefix may be left out) → :class:`Control`."""
    s = str(spec)
    body = s[len(PREFIX):] if s.startswith(PREFIX) else s
    kind, _, arg = body.partition(":")
    check_choice("control", kind, KINDS)
    if kind == "pose":
        try:
            sigma = float(arg)
        except ValueError:
            raise ValueError(f"control={spec!r} needs a noise level, e.g. 'control:pose:0.1'; allowed: "
                             f"pose:<sigma> with sigma >= 0") from None
        if not math.isfinite(sigma):
            raise ValueError(f"control={spec!r}: sigma={sigma} must be finite; allowed: >= 0")
        check_range("sigma", sigma, 0.0)
        return Control("pose", sigma)
    if arg:
        raise ValueError(f"control={spec!r}: {kind!r} takes no argument; allowed: {['control:' + k for k in KINDS[:3]]}"
                         f" or 'control:pose:<sigma>'")
    return Control(kind)


def control_spec(name: str) -> str:
    """The full spec of a short control name (``"pose:0.1"`` → ``"control:pose:0.1"``), validated."""
    return parse_control(name).spec


@torch.no_grad()
def view_features(control: Control, dataset, split: str, progress: bool = True) -> dict:
    """Per-view features of a dataset in :func:`spa_lite.probe.features.extract_features`' format.

    noise: N(0, 1) [S, V, 192]; pixels8: area-downsampled RGB [S, V, 192]; constant / pose:
    a zero placeholder [S, V, 1] (their pair features are made by :func:`pair_features`).
    """
    from spa_lite.utils.progress import progress as tqdm

    check_choice("split", split, list(NOISE_SEEDS))
    if len(dataset) == 0:
        raise ValueError("dataset is empty: nothing to extract features from")
    v = dataset[0]["rgb"].shape[0]
    if v < 2:
        raise ValueError(f"views={v}: the pose probe needs samples with at least 2 views")
    gen = torch.Generator().manual_seed(NOISE_SEEDS[split])
    feats, poses, scenes, view_ids, families = [], [], [], [], []
    for i in tqdm(range(len(dataset)), desc=f"{control.spec} {split}", disable=not progress, leave=False):
        s = dataset[i]
        rgb = s["rgb"].float()  # [V, 3, H, W]
        if control.kind == "noise":
            f = torch.randn(rgb.shape[0], NOISE_DIM, generator=gen)
        elif control.kind == "pixels8":
            f = F.interpolate(rgb, size=(PIXEL_SIDE, PIXEL_SIDE), mode="area").flatten(1)  # [V, 192]
        else:
            f = torch.zeros(rgb.shape[0], 1)
        feats.append(f)
        poses.append(s["cam2world"].float())
        scenes.append(str(s.get("scene_id", i)))
        families.append(s.get("family", "?"))
        vid = s.get("view_ids")
        view_ids.append(torch.as_tensor(vid) if vid is not None else torch.arange(rgb.shape[0]))
    return {"features": torch.stack(feats), "cam2world": torch.stack(poses), "scene_id": scenes,
            "view_ids": torch.stack(view_ids).long(), "family": families}


def pose_features(pose_a: torch.Tensor, pose_b: torch.Tensor, scale: float, sigma: float,
                  generator: torch.Generator) -> torch.Tensor:
    """True relative pose of pairs [P, 4, 4] × 2 as 12 features (R row-major, t / scale) + N(0, σ²): [P, 12]."""
    rel = relative_pose(pose_a.double(), pose_b.double())
    x = torch.cat([rel[:, :3, :3].flatten(1), rel[:, :3, 3] / scale], dim=1).float()  # [P, 12]
    return x + sigma * torch.randn(x.shape, generator=generator)


def pair_features(control: Control, pairs: dict, scale: float, split: str) -> torch.Tensor:
    """The probe input [P, F] of a control's pairs (from :func:`spa_lite.probe.train.make_pairs`)."""
    check_choice("split", split, ["fit", "val", "heldout"])
    if control.per_view:
        return pairs["x"]
    if control.kind == "pose":
        gen = torch.Generator().manual_seed({"fit": 10, "val": 11, "heldout": 12}[split])
        return pose_features(pairs["pose_a"], pairs["pose_b"], scale, control.sigma, gen)
    return pairs["x"]  # constant: never fed to a probe


__all__ = ["Control", "KINDS", "DEFAULT_CONTROLS", "NOISE_DIM", "is_control", "parse_control", "control_spec",
           "view_features", "pose_features", "pair_features"]
