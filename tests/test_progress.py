"""spa_lite.utils.progress: live bars on a terminal, one plain line per stage elsewhere."""
import io
import re

import pytest

from spa_lite.utils import progress as pg


class _Tty(io.StringIO):
    def isatty(self):
        return True


ESCAPES = re.compile(r"[\r\x1b\b]")


def test_mode_follows_the_stream_and_the_variable(monkeypatch):
    monkeypatch.delenv(pg.MODE_ENV, raising=False)
    assert pg.progress_mode(io.StringIO()) == "lines" and pg.progress_mode(_Tty()) == "bar"
    monkeypatch.setenv(pg.MODE_ENV, "bar")
    assert pg.progress_mode(io.StringIO()) == "bar"
    monkeypatch.setenv(pg.MODE_ENV, "off")
    assert pg.progress_mode(_Tty()) == "off"
    monkeypatch.setenv(pg.MODE_ENV, "fancy")
    with pytest.raises(ValueError, match="SPA_LITE_PROGRESS='fancy'; allowed: auto, bar, lines, off"):
        pg.progress_mode()


def test_lines_mode_writes_one_plain_line_per_kept_bar(monkeypatch):
    monkeypatch.delenv(pg.MODE_ENV, raising=False)
    monkeypatch.delenv(pg.INTERVAL_ENV, raising=False)
    log = io.StringIO()
    outer = pg.progress(range(3), desc="ablation loss", unit="point", file=log)
    for i in outer:
        outer.set_postfix(point=f"p{i}")  # a refresh between heartbeats writes nothing
        inner = pg.progress(total=4, desc="epochs", leave=False, file=log)  # transient: silent
        for _ in range(4):
            inner.update(1)
        inner.close()
    with pg.progress(total=None, desc="build", unit="scene", file=log, dynamic_ncols=True) as bar:
        bar.update(2)
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and not ESCAPES.search(log.getvalue())
    assert lines[0].startswith("ablation loss: 100% 3/3 [") and lines[0].endswith("point=p2]")
    assert lines[1].startswith("build: 2 scene [")


def test_lines_mode_heartbeat_and_resumed_bars(monkeypatch):
    monkeypatch.setenv(pg.MODE_ENV, "lines")
    log = io.StringIO()
    clock = iter(range(0, 1000, 10))  # each tqdm time reading: 10 s later
    bar = pg.progress(range(5, 8), initial=5, total=8, desc="pretrain spa", file=log, mininterval=15)
    bar._time = lambda: float(next(clock))
    for _ in bar:
        pass
    bar.close()
    lines = log.getvalue().splitlines()
    assert lines and lines[-1].startswith("pretrain spa: 100% 8/8")
    assert len(lines) == len(set(lines)) and not ESCAPES.search(log.getvalue())
    with pytest.raises(ValueError, match="SPA_LITE_PROGRESS_INTERVAL"):
        monkeypatch.setenv(pg.INTERVAL_ENV, "0")
        pg.progress(range(2), file=log)


def test_off_and_disable_draw_nothing_but_still_iterate(monkeypatch):
    log = _Tty()
    monkeypatch.setenv(pg.MODE_ENV, "off")
    assert list(pg.progress(range(3), desc="x", file=log)) == [0, 1, 2]
    monkeypatch.setenv(pg.MODE_ENV, "bar")
    assert list(pg.progress(range(3), desc="x", file=log, disable=True)) == [0, 1, 2]
    assert log.getvalue() == ""
    list(pg.progress(range(3), desc="live", file=log))  # bar mode: tqdm's own bar
    assert "live" in log.getvalue() and "\r" in log.getvalue()


def test_tqdm_write_beside_a_line_bar_adds_no_escapes(monkeypatch):
    monkeypatch.setenv(pg.MODE_ENV, "lines")
    log = io.StringIO()
    bar = pg.progress(total=2, desc="sweep", unit="point", file=log)
    bar.update(1)
    bar.write("failed  p1: boom", file=log)  # what spa_lite.sweep does for a failed point
    bar.update(1)
    bar.close()
    assert log.getvalue().splitlines()[0] == "failed  p1: boom"
    assert log.getvalue().splitlines()[1].startswith("sweep: 100% 2/2") and not ESCAPES.search(log.getvalue())


def test_tqdm_delay_mutes_raw_bars_but_not_the_lines(monkeypatch):
    """make test sets TQDM_DELAY so that the library's raw tqdm bars stay out of the notebook outputs;
    the line bars keep their one line per stage."""
    monkeypatch.setenv(pg.MODE_ENV, "lines")
    log = io.StringIO()
    for _ in pg.progress(range(2), desc="stage", file=log, delay=1e9):
        pass
    assert log.getvalue().startswith("stage: 100% 2/2")


@pytest.mark.parametrize("mode, progress, want", [("lines", True, False), ("bar", True, True), ("bar", False, False),
                                                   ("off", True, False)])
def test_papermill_cell_bar_only_where_a_live_bar_belongs(tmp_path, monkeypatch, mode, progress, want):
    """A sweep point or study stage passes papermill a progress bar only in bar mode (a terminal): its
    carriage-return redraws would otherwise land in logs."""
    import papermill as pm

    from spa_lite.sweep import execute_point

    seen = {}
    monkeypatch.setattr(pm, "execute_notebook", lambda *a, **k: seen.update(k))
    monkeypatch.setenv("SPA_LITE_PROGRESS", mode)
    nb = tmp_path / "nb.ipynb"
    nb.write_text("{}")
    assert execute_point(nb, {"x": 1}, tmp_path / "point", kernel="python3", progress=progress) == "done"
    assert seen["progress_bar"] is want
