"""Minimal LaTeX ``tabular`` reader for the SPA paper's result tables.

Only what the paper's tables use: rows split on ``\\\\`` and cells on ``&`` at brace depth 0,
rules dropped, ``\\multirow``/``\\multicolumn``/``\\makecell`` unwrapped, and best/second-best
marks (``\\textbf``/``\\underline``) recorded before they are stripped. Every cell keeps its
raw text so that a reader can check each number against the source.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

_RULES = re.compile(r"\\(toprule|midrule|bottomrule)(\[[^\]]*\])?|\\cmidrule(\([^)]*\))?\{[^}]*\}")
_DROP_WITH_ARG = ("citesplit", "citep", "citet", "cite", "vspace", "hspace")
_UNWRAP = ("textit", "small", "rebuttal", "rotatebox", "textbf", "underline", "makecell")
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)$")


def _match_brace(s: str, i: int) -> int:
    """Index of the ``}`` closing the ``{`` at ``s[i]``."""
    depth = 0
    for j in range(i, len(s)):
        if s[j] == "{":
            depth += 1
        elif s[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    raise ValueError(f"unbalanced braces in {s!r}")


def _args(s: str, i: int, n: int) -> tuple[list[str], int]:
    """Read ``n`` brace (or bracket) arguments starting at ``s[i]``; return them and the end."""
    out = []
    for _ in range(n):
        while i < len(s) and s[i] == " ":
            i += 1
        if s[i] == "[":
            k = s.index("]", i)
            out.append(s[i + 1:k])
        else:
            k = _match_brace(s, i)
            out.append(s[i + 1:k])
        i = k + 1
    return out, i


def table_body(tex: str, label: str) -> str:
    """The body of the first ``tabular`` after ``\\label{label}`` (column spec removed)."""
    key = "\\label{" + label + "}"
    at = tex.find(key)
    if at < 0:
        raise ValueError(f"label={label!r} not found in the LaTeX source")
    b = tex.index("\\begin{tabular}", at)
    _, start = _args(tex, b + len("\\begin{tabular}"), 1)
    end = tex.index("\\end{tabular}", start)
    return tex[start:end]


def split_top(s: str, sep: str) -> list[str]:
    """Split ``s`` on ``sep`` at brace depth 0."""
    parts, depth, cur, i = [], 0, [], 0
    while i < len(s):
        if s.startswith(sep, i) and depth == 0:
            parts.append("".join(cur))
            cur = []
            i += len(sep)
            continue
        c = s[i]
        depth += (c == "{") - (c == "}")
        cur.append(c)
        i += 1
    parts.append("".join(cur))
    return parts


def rows(body: str) -> list[list[str]]:
    """Raw cells of each non-empty row (rules removed; cells not yet cleaned)."""
    out = []
    for r in split_top(body, "\\\\"):
        r = _RULES.sub("", r).strip()
        if r:
            out.append([c.strip() for c in split_top(r, "&")])
    return out


def _unwrap_cmd(s: str, cmd: str, keep_arg: int | None, nargs: int) -> str:
    """Replace ``\\cmd{a1}...{an}`` by argument ``keep_arg`` (or nothing if None)."""
    pat = re.compile(r"\\" + cmd + r"(?![A-Za-z])")
    while True:
        m = pat.search(s)
        if not m:
            return s
        args, end = _args(s, m.end(), nargs)
        repl = "" if keep_arg is None else args[keep_arg]
        if cmd == "makecell":  # a hyphenated break joins the word, a plain break is a space
            repl = re.sub(r"-\s*\\\\", "", repl)
            repl = re.sub(r"\s*\\\\\s*", " ", repl)
        s = s[:m.start()] + repl + s[end:]


def clean(cell: str) -> str:
    """Plain text of a cell: commands unwrapped, math ``$\\pm$`` → ``±``, spaces collapsed."""
    s = cell
    for cmd in _DROP_WITH_ARG:
        s = _unwrap_cmd(s, cmd, None, 1)
    s = _unwrap_cmd(s, "multirow", 2, 3)
    s = _unwrap_cmd(s, "multicolumn", 2, 3)
    s = _unwrap_cmd(s, "rotatebox", 1, 2)
    for cmd in _UNWRAP:
        s = _unwrap_cmd(s, cmd, 0, 1)
    s = s.replace("$\\pm$", "±").replace("\\;", " ").replace("\\#", "#").replace("~", " ")
    s = re.sub(r"\$\\(uparrow|downarrow)\$", "", s)
    s = s.replace("{", "").replace("}", "")
    return re.sub(r"\s+", " ", s).strip()


def mark_of(cell: str) -> str:
    """'best' for ``\\textbf``, 'second' for ``\\underline``, else 'none'."""
    if "\\textbf{" in cell:
        return "best"
    if "\\underline{" in cell:
        return "second"
    return "none"


@dataclass
class Cell:
    """One numeric cell: mean (and ± std if printed), its mark, the raw text, and a flag."""

    raw: str  # the cell's LaTeX, unchanged
    text: str  # cleaned text
    mean: float | None  # the number (or the number before ±); None for OOM / empty / malformed
    std: float | None  # the number after ±, if any
    mark: str  # best / second / none
    status: str  # ok / OOM / empty / malformed
    repaired: str | None = None  # for malformed numbers: the reading adopted (see NOTES.md)


def _num(s: str) -> float | None:
    s = s.strip()
    return float(s) if _NUMBER.match(s) else None


def _repair(s: str) -> str | None:
    """Readings for malformed numbers seen in the paper: ``75..62`` → ``75.62``."""
    t = re.sub(r"\.{2,}", ".", s.strip())
    return t if _num(t) is not None and t != s.strip() else None


def parse_cell(cell: str) -> Cell:
    """Parse a result cell such as ``\\textbf{60.0$\\pm$4.0}``, ``OOM`` or ``75..62``."""
    text = clean(cell)
    mark = mark_of(cell)
    if text == "":
        return Cell(cell, text, None, None, mark, "empty")
    if text.upper() == "OOM":
        return Cell(cell, text, None, None, mark, "OOM")
    parts = [p.strip() for p in text.split("±")]
    if len(parts) > 2:
        return Cell(cell, text, None, None, mark, "malformed")
    vals = [_num(p) for p in parts]
    if all(v is not None for v in vals):
        return Cell(cell, text, vals[0], vals[1] if len(vals) == 2 else None, mark, "ok")
    fixed = [p if _num(p) is not None else _repair(p) for p in parts]
    if all(f is not None for f in fixed):
        v = [float(f) for f in fixed]
        return Cell(cell, text, v[0], v[1] if len(v) == 2 else None, mark, "malformed",
                    repaired=" ± ".join(fixed))
    return Cell(cell, text, None, None, mark, "malformed")
