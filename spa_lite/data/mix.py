"""Dataset mixes (``rooms:0.5,tabletop:0.5``) and the deterministic scene allocation."""
from __future__ import annotations

import math

from spa_lite.data.families import FAMILIES


def parse_mix(mix: str | dict) -> dict[str, float]:
    """Parse ``"fam:share,fam:share"`` (or a dict) into ``{family: share}``, validated.

    Shares are positive and sum to 1 within 1e-6; families are known and not repeated. A family may be a
    real folder (:mod:`spa_lite.data.folders`): ``scannet:<dir>:0.5`` / ``nerfstudio:<dir>:0.5``, kept as
    ``"scannet:<absolute dir>"``.
    """
    from spa_lite.data.folders import FOLDER_KINDS, is_source, parse_source

    allowed = sorted(FAMILIES) + [f"{k}:<dir>" for k in FOLDER_KINDS]
    if isinstance(mix, dict):
        items = list(mix.items())
    elif isinstance(mix, str):
        items = []
        for part in mix.split(","):
            part = part.strip()
            if is_source(part):  # kind:<dir>:share: the share after the last colon
                name, sep, share = part.rpartition(":")
            else:
                name, sep, share = part.partition(":")
            try:
                if not sep:
                    raise ValueError
                items.append((name.strip(), float(share)))
            except ValueError:
                raise ValueError(f"mix={mix!r} is malformed at {part!r}; allowed: "
                                 f"'family:share,family:share' with families from {allowed}") from None
    else:
        raise ValueError(f"mix={mix!r} must be a string like 'rooms:0.5,tabletop:0.5' or a dict")
    out: dict[str, float] = {}
    for name, share in items:
        if is_source(name):
            kind, root = parse_source(name)
            if any(k.startswith(f"{kind}:") for k in out):
                raise ValueError(f"mix={mix!r} names two {kind} folders; allowed: one folder of each kind")
            name = f"{kind}:{root}"
        elif name not in FAMILIES:
            raise ValueError(f"mix={mix!r} names unknown family {name!r}; allowed: {allowed}")
        if name in out:
            raise ValueError(f"mix={mix!r} names family {name!r} twice; allowed: each family once")
        if not isinstance(share, (int, float)) or not math.isfinite(share) or share <= 0:
            raise ValueError(f"mix={mix!r}: share of {name!r} is {share!r}; allowed: a number in (0, 1]")
        out[name] = float(share)
    if not out:
        raise ValueError(f"mix={mix!r} is empty; allowed: 'family:share,...' from {allowed}")
    total = sum(out.values())
    if abs(total - 1.0) > 1e-6:
        raise ValueError(f"mix={mix!r} shares sum to {total:.6g}; allowed: a sum of 1 (within 1e-6)")
    return out


def allocate(shares: dict[str, float], scenes: int) -> dict[str, int]:
    """Largest-remainder allocation of ``scenes`` to the mix (ties: the earlier family wins).

    Every family must get at least one scene, else ``ValueError`` (a mix that silently
    drops a family would mislabel an ablation).
    """
    quotas = {f: s * scenes for f, s in shares.items()}
    counts = {f: int(math.floor(q + 1e-9)) for f, q in quotas.items()}
    left = scenes - sum(counts.values())
    order = sorted(shares, key=lambda f: (-(quotas[f] - counts[f]), list(shares).index(f)))
    for f in order[:left]:
        counts[f] += 1
    empty = [f for f, c in counts.items() if c == 0]
    if empty:
        raise ValueError(f"scenes={scenes} is too few for mix {shares}: {empty} would get no scene; "
                         f"allowed: scenes large enough that every family gets at least one")
    return counts
