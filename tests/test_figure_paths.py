"""$SPA_LITE_FIGURES_ROOT: figures addressed to the repository's figures/ go elsewhere (make test's
notebook run), every other path is kept; the notebooks' figures show inline and nbval's sanitizer maps
the redirected paths back."""
import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from nbval.plugin import get_sanitize_patterns  # noqa: E402

from spa_lite.plots import save_figure  # noqa: E402
from spa_lite.utils.paths import FIGURES_DIR, FIGURES_ROOT_ENV, REPO_ROOT, figure_path, figures_root  # noqa: E402

NOTEBOOKS = sorted((REPO_ROOT / "notebooks").glob("*.ipynb"))


def test_figure_path_is_unchanged_without_the_variable(monkeypatch, tmp_path):
    monkeypatch.delenv(FIGURES_ROOT_ENV, raising=False)
    assert figures_root() == FIGURES_DIR
    assert figure_path(FIGURES_DIR / "a.png") == FIGURES_DIR / "a.png"
    assert figure_path("rel/x") == Path("rel/x")


def test_the_variable_moves_only_paths_under_figures(monkeypatch, tmp_path):
    monkeypatch.setenv(FIGURES_ROOT_ENV, str(tmp_path / "figs"))
    assert figure_path(FIGURES_DIR / "study" / "a.png") == tmp_path / "figs" / "study" / "a.png"
    assert figure_path(REPO_ROOT / "results" / "x" / "figures" / "a") == REPO_ROOT / "results" / "x" / "figures" / "a"
    assert figure_path(tmp_path / "b") == tmp_path / "b"
    monkeypatch.setenv(FIGURES_ROOT_ENV, "results/nbval/figures")  # relative: from the repository root
    assert figures_root() == REPO_ROOT / "results" / "nbval" / "figures"


def test_save_figure_writes_where_the_variable_says(monkeypatch, tmp_path):
    monkeypatch.setenv(FIGURES_ROOT_ENV, str(tmp_path))
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    paths = save_figure(fig, FIGURES_DIR / "test_redirect_probe")
    plt.close(fig)
    assert paths == [tmp_path / "test_redirect_probe.png", tmp_path / "test_redirect_probe.pdf"]
    assert all(p.stat().st_size > 0 for p in paths)
    assert not (FIGURES_DIR / "test_redirect_probe.png").exists()


def test_sanitizer_maps_redirected_figure_paths_back():
    rules = get_sanitize_patterns((REPO_ROOT / "tests" / "nbval_sanitize.cfg").read_text())  # nbval's reader

    def clean(s):
        for rx, rep in rules:
            s = re.sub(rx, rep, s)
        return s

    for committed, tested in [("figures/probe_errors.png", "results/nbval/figures/probe_errors.png"),
                              (f"PosixPath('{REPO_ROOT}/figures/a.pdf')", f"PosixPath('{REPO_ROOT}/results/nbval/figures/a.pdf')")]:
        assert clean(committed) == clean(tested)
    assert clean("results/02_camera_pose_probe/x.json") != clean("figures/x.json")


def test_notebooks_show_figures_inline_and_do_not_force_agg():
    for nb in NOTEBOOKS:
        cells = [c for c in json.loads(nb.read_text())["cells"] if c["cell_type"] == "code"]
        src = ["".join(c["source"]) for c in cells]
        assert not any('matplotlib.use("Agg")' in s for s in src), nb.name
        assert any(line.strip() == "%matplotlib inline" for s in src for line in s.splitlines()), nb.name
