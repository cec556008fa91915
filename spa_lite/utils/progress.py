"""Progress bars that suit where their output goes: a live bar on a terminal, plain lines elsewhere.

:func:`progress` takes tqdm's arguments and returns a tqdm-compatible bar (iterate it, ``update``,
``set_postfix``, ``close``, use it as a context manager). What it draws depends on the mode:

``bar``
    tqdm's live bar (``tqdm.auto``: a widget in a notebook that has ipywidgets, else the text bar).
``lines``
    no carriage returns, cursor moves or colour codes: a bar that is kept when done (``leave=True``,
    tqdm's default) writes one plain line when it closes, e.g.
    ``pretrain spa: 100% 8/8 [00:03<00:00, 2.50it/s, loss=0.4100]``, and one more every
    ``$SPA_LITE_PROGRESS_INTERVAL`` seconds (default 60) while it runs; a transient bar
    (``leave=False``: epochs, batches, rollouts inside a stage) writes nothing. So a log file or a
    notebook executed by papermill / nbconvert / nbval gets one line per stage.
``off``
    nothing.

The mode is ``$SPA_LITE_PROGRESS`` (``bar``, ``lines``, ``off``); unset or ``auto``, it is ``bar``
when the output stream (stderr unless ``file=`` says otherwise) is a terminal, else ``lines``.
A Jupyter kernel's stderr is not a terminal, so notebooks get ``lines``; set
``SPA_LITE_PROGRESS=bar`` before starting Jupyter for live bars (they are not meant to be committed).
"""
from __future__ import annotations

import math
import os
import sys
from typing import Any

from tqdm.std import tqdm as _std_tqdm

MODE_ENV = "SPA_LITE_PROGRESS"
INTERVAL_ENV = "SPA_LITE_PROGRESS_INTERVAL"
MODES = ("auto", "bar", "lines", "off")
DEFAULT_INTERVAL_S = 60.0


def progress_mode(file=None) -> str:
    """``bar``, ``lines`` or ``off`` for output going to ``file`` (default: ``sys.stderr``)."""
    mode = os.environ.get(MODE_ENV, "").strip().lower() or "auto"
    if mode not in MODES:
        raise ValueError(f"{MODE_ENV}={mode!r}; allowed: {', '.join(MODES)}")
    if mode != "auto":
        return mode
    stream = sys.stderr if file is None else file
    try:
        tty = bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        tty = False
    return "bar" if tty else "lines"


def _interval() -> float:
    raw = os.environ.get(INTERVAL_ENV, "").strip()
    if not raw:
        return DEFAULT_INTERVAL_S
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{INTERVAL_ENV}={raw!r}; allowed: seconds > 0 (inf: only the closing line)") from None
    if not value > 0:
        raise ValueError(f"{INTERVAL_ENV}={raw!r}; allowed: seconds > 0 (inf: only the closing line)")
    return value


class _Null:
    """Where the line bar's own tqdm drawing goes: nowhere."""

    def write(self, s: str) -> int:
        return len(s)

    def flush(self) -> None:
        pass


class LineProgress(_std_tqdm):
    """tqdm that writes whole lines (see the module docstring): none for a transient bar, else one
    when it closes and at most one per ``mininterval`` seconds while it runs."""

    def __init__(self, *args: Any, file=None, mininterval: float | None = None, **kwargs: Any):
        self._stream = file  # None: sys.stderr at write time (a notebook kernel swaps it)
        self._line_t, self._line_n = -math.inf, None  # when the last line was written, at which count
        kwargs.pop("dynamic_ncols", None)  # no terminal width to follow
        kwargs.pop("delay", None)  # its lines are already sparse; a TQDM_DELAY in the environment must not mute them
        super().__init__(*args, file=_Null(), mininterval=_interval() if mininterval is None else mininterval,
                         dynamic_ncols=False, delay=0, **kwargs)

    def _line(self) -> str:
        d = dict(self.format_dict)
        total = d.get("total")
        known = total is not None and math.isfinite(total) and 0 < total and d["n"] <= total
        lead = "{desc}: " if d.get("prefix") else ""
        d["bar_format"] = lead + ("{percentage:.0f}% {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}{postfix}]"
                                  if known else "{n_fmt} {unit} [{elapsed}, {rate_fmt}{postfix}]")
        d["ncols"] = None
        return self.format_meter(**d).strip()

    def display(self, msg: str | None = None, pos: int | None = None) -> bool:
        closing = self.disable  # tqdm.close sets disable before its last display
        leave = abs(self.pos) == 0 if self.leave is None else self.leave  # tqdm's rule for leave=None
        if msg is not None or not leave:  # clearing, or a transient bar
            return True
        now = self._time()
        if closing:
            if self._line_n == self.n:  # the last heartbeat already said it
                return True
        elif self.n == self.initial or now - max(self._line_t, self.start_t) < self.mininterval:
            return True  # the opening draw, or a refresh (set_postfix, ...) between heartbeats
        stream = sys.stderr if self._stream is None else self._stream
        try:
            stream.write(self._line() + "\n")
            stream.flush()
        except ValueError:  # a closed stream
            pass
        self._line_t, self._line_n = now, self.n
        return True


def progress(iterable=None, *args: Any, disable: bool | None = False, file=None, **kwargs: Any):
    """A progress bar for the current mode (:func:`progress_mode`); tqdm's signature. ``disable=True``
    draws nothing whatever the mode; ``disable=None`` behaves as ``False`` (the mode already decides
    what a non-terminal gets)."""
    mode = "off" if disable else progress_mode(file)
    if mode == "off":
        return _std_tqdm(iterable, *args, disable=True, **kwargs)
    if mode == "lines":
        return LineProgress(iterable, *args, file=file, **kwargs)
    from tqdm.auto import tqdm as auto_tqdm

    return auto_tqdm(iterable, *args, file=file, **kwargs)


__all__ = ["progress", "progress_mode", "LineProgress", "MODE_ENV", "INTERVAL_ENV", "MODES"]
