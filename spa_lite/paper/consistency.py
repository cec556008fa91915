"""The reproducibility report: every number the paper prints against its recomputation.

Each printed number becomes a :class:`Check` holding the value recomputed under every candidate
convention (e.g. sample vs population std). A candidate either comes from the per-task data
(``inputs`` empty) or reads other printed cells, named by their report keys in
``Check.inputs`` — so the report knows what every recomputed value rests on. The checks
themselves are built in :mod:`spa_lite.paper.checks`.

:func:`evaluate` decides, **per group** (one table and one quantity, e.g. "tab:main-comparison
std"), a single alternative convention — the one that reproduces most cells of the group — so
that no convention is tuned per method. A candidate may *reproduce* a printed number only if
it is not circular (it reads none of the numbers the checked statement itself prints or
quotes) and every printed cell it reads is itself reproduced (cells the report does not check,
such as the rows of a table with no per-task data, are the finest data there are). Status:

* ``reproduced`` — the default convention gives the printed value within the rounding of the
  printed digits (tolerance = half a unit of the last printed digit, plus the rounding of any
  printed inputs);
* ``reproduced_with_convention`` — the group's alternative convention does (or truncation
  instead of rounding of the default value does), named in ``convention``;
* ``consistent_with_printed`` — only a candidate that may not reproduce matches: one computed
  from printed numbers that the data contradict, or from the numbers the statement quotes
  (``finding`` says which, and what the per-task data give);
* ``not_reproducible`` — nothing matches; ``closest`` is the nearest value over all candidates.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

# the record of one check, shared with spa_lite.paper.checks (which builds them); re-exported here
from spa_lite.paper.check_record import Check, Key, decimals_of  # noqa: F401

STATUSES = ("reproduced", "reproduced_with_convention", "consistent_with_printed", "not_reproducible")
REPRODUCED = ("reproduced", "reproduced_with_convention")


def _split(value):
    """A candidate is a value or ``(value, input_tol)``: recomputed from printed (rounded)
    inputs, whose rounding can move the result by up to ``input_tol``."""
    return value if isinstance(value, tuple) else (value, 0.0)


def _match(value, printed, decimals) -> bool:
    value, extra = _split(value)
    if decimals is None:
        return value == printed
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return False
    return abs(float(value) - float(printed)) <= 0.5 * 10.0 ** -decimals + extra + 1e-9


def _truncates(value, printed, decimals) -> bool:
    value = _split(value)[0]
    if decimals is None or value is None or not np.isfinite(value):
        return False
    f = 10.0 ** decimals
    return abs(math.floor(float(value) * f + 1e-9) / f - float(printed)) < 1e-9


def _label(key: Key) -> str:
    table, quantity, method, cell = key
    return f"{table} {method} {cell} ({quantity})"


def _fmt(value, decimals) -> str:
    value = _split(value)[0]
    if decimals is None or not isinstance(value, (int, float, np.floating)) or not np.isfinite(value):
        return str(value)
    return f"{float(value):.{decimals}f}"


def _group_order(checks: list[Check], by_key: dict) -> list[tuple]:
    """Groups in an order where every printed cell a candidate reads is evaluated first."""
    groups: dict[tuple, list[Check]] = {}
    for c in checks:
        groups.setdefault((c.table, c.quantity), []).append(c)
    deps: dict[tuple, set] = {g: set() for g in groups}
    for c in checks:
        g = (c.table, c.quantity)
        for conv, keys in c.inputs.items():
            if conv not in c.candidates:
                raise ValueError(f"inputs of check {c.key}: convention {conv!r} is not a candidate "
                                 f"({sorted(c.candidates)})")
            for k in keys:
                if k in (c.key, *c.quotes):
                    continue  # circular: never reproduces, needs no order
                if k in c.finest:
                    if k in by_key:
                        raise ValueError(f"inputs of check {c.key}: {k} is declared finest but has a check")
                    continue
                if k not in by_key:
                    if (k[0], k[1]) in groups:
                        raise ValueError(f"inputs of check {c.key}: {k} names a kind of cell the "
                                         "report checks, but no check has that key (declare it in finest "
                                         "if the paper prints nothing finer for it)")
                    continue  # a printed cell nothing finer exists for: the data themselves
                if (k[0], k[1]) == g:
                    raise ValueError(f"inputs of check {c.key}: {k} is in the same group")
                deps[g].add((k[0], k[1]))
    order, state = [], {}

    def visit(g, path):
        if state.get(g) == "done":
            return
        if state.get(g) == "open":
            raise ValueError(f"checks: cyclic inputs between groups {path + [g]}")
        state[g] = "open"
        for d in sorted(deps[g]):
            visit(d, path + [g])
        state[g] = "done"
        order.append(g)

    for g in groups:
        visit(g, [])
    return [(g, groups[g]) for g in order]


def evaluate(checks: list[Check]) -> pd.DataFrame:
    """The report: one row per check (in the order given), with the group's single alternative."""
    by_key: dict[Key, Check] = {}
    for c in checks:
        if c.key in by_key:
            raise ValueError(f"checks: duplicate key {c.key}")
        by_key[c.key] = c
    status: dict[Key, str] = {}
    rows: dict[Key, dict] = {}

    def blockers(c: Check, conv: str):
        keys = c.inputs.get(conv, ())
        own = {c.key, *c.quotes}
        return ([k for k in keys if k in own],
                [k for k in keys if k not in own and k in status and status[k] not in REPRODUCED])

    def may_reproduce(c, conv):
        circular, tainted = blockers(c, conv)
        return not circular and not tainted

    for (table, quantity), cs in _group_order(checks, by_key):
        counts: dict[str, int] = {}
        n_inputs: dict[str, int] = {}
        for c in cs:
            for k, v in c.candidates.items():
                n_inputs[k] = n_inputs.get(k, 0) + len(c.inputs.get(k, ()))
                if k != c.default and may_reproduce(c, k) and _match(v, c.printed, c.decimals):
                    counts[k] = counts.get(k, 0) + 1
        # most cells reproduced; then the one resting on fewest printed cells; then by name
        alt = min(counts, key=lambda k: (-counts[k], n_inputs[k], k)) if counts else None
        for c in cs:
            dv = c.candidates.get(c.default)
            ok_default = c.default in c.candidates and may_reproduce(c, c.default)
            finding = ""
            if ok_default and _match(dv, c.printed, c.decimals):
                st, conv = "reproduced", c.default
            elif (alt in c.candidates and may_reproduce(c, alt)
                  and _match(c.candidates[alt], c.printed, c.decimals)):
                st, conv = "reproduced_with_convention", alt
            elif ok_default and _truncates(dv, c.printed, c.decimals):
                st, conv = "reproduced_with_convention", c.default + ", truncated"
            else:
                order = dict.fromkeys([c.default, alt, *c.candidates])  # default, group's alternative, rest
                printed_only = [k for k in order if k in c.candidates and not may_reproduce(c, k)
                                and _match(c.candidates[k], c.printed, c.decimals)]
                if printed_only:
                    st, conv = "consistent_with_printed", printed_only[0]
                    finding = _consistency_finding(c, printed_only, blockers)
                else:
                    st, conv = "not_reproducible", ""
            status[c.key] = st
            used = c.default if st == "not_reproducible" else conv.removesuffix(", truncated")
            closest_k, closest_v = _closest(c)
            tol = None if c.decimals is None else 0.5 * 10.0 ** -c.decimals
            rows[c.key] = dict(
                table=table, quantity=quantity, method=c.method, cell=c.cell, printed=c.printed,
                recomputed=_split(dv)[0], default_convention=c.default, status=st, convention=conv,
                matched=None if st == "not_reproducible" else _split(c.candidates[used])[0],
                basis=_basis(c, used, by_key), closest=closest_v, closest_convention=closest_k,
                tolerance=tol, finding=finding, note=c.note)
    return pd.DataFrame([rows[c.key] for c in checks])


def _basis(c: Check, conv: str, by_key: dict) -> str:
    """What the value under ``conv`` rests on."""
    keys = c.inputs.get(conv, ())
    if conv not in c.candidates:
        return ""
    if not keys:
        return "per-task data"
    if any(k in by_key for k in keys):
        return "checked printed cells"
    return "finest printed cells"  # the table has nothing finer (no per-task data)


def _consistency_finding(c: Check, convs: list[str], blockers) -> str:
    """"consistent with the printed numbers (…), which …; the per-task data give X"."""
    d = c.decimals if not c.decimals else c.decimals + 1  # one digit more than printed
    parts = []
    for conv in convs:
        circular, tainted = blockers(c, conv)
        if circular:
            why = "computed from numbers the statement itself prints or quotes"
        else:
            more = f" and {len(tainted) - 3} more" if len(tainted) > 3 else ""
            why = ("reads printed cells the data do not reproduce: "
                   + "; ".join(_label(k) for k in tainted[:3]) + more)
        parts.append(f"{conv} = {_fmt(c.candidates[conv], d)}, {why}")
    text = "consistent with the printed numbers (" + " | ".join(parts) + ")"
    data = [k for k in [c.default, *c.candidates] if k in c.candidates and not c.inputs.get(k)]
    if data:
        text += f"; the per-task data give {_fmt(c.candidates[data[0]], d)} ({data[0]})"
    return text


def _closest(c: Check):
    if not c.candidates:
        return "", None
    if c.decimals is None:
        for k, v in c.candidates.items():
            if v == c.printed:
                return k, v
        return c.default, c.candidates.get(c.default)
    vals = {k: _split(v)[0] for k, v in c.candidates.items()}
    finite = {k: v for k, v in vals.items() if v is not None and np.isfinite(v)}
    if not finite:
        return "", None
    order = [c.default] + [k for k in finite if k != c.default]  # the default wins ties
    k = min((k for k in order if k in finite), key=lambda k: abs(finite[k] - float(c.printed)))
    return k, finite[k]


def summary(report: pd.DataFrame) -> pd.Series:
    """Count of checks per status (every status present, in :data:`STATUSES` order)."""
    return report["status"].value_counts().reindex(list(STATUSES), fill_value=0)


def summary_line(report: pd.DataFrame) -> str:
    """``checks=N reproduced=… …``: the line the notebook and README quote."""
    return f"checks={len(report)} " + " ".join(f"{k}={v}" for k, v in summary(report).items())


def build_checks(paper_dir=None) -> list[Check]:
    """Every check of the report, from the CSVs under ``paper_dir`` (default: ``data/paper``)."""
    from spa_lite.paper import checks

    return checks.build_checks() if paper_dir is None else checks.build_checks(paper_dir)


def consistency_report(paper_dir=None) -> pd.DataFrame:
    """Build and evaluate every check (see module docstring)."""
    return evaluate(build_checks(paper_dir))
