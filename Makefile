# spa-lite: the two commands of the README are `make study` and `make test`.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.spa-lite-installed
KERNEL := spa-lite
export MUJOCO_GL ?= egl
# Two cores: keep BLAS and torch from oversubscribing them.
export OMP_NUM_THREADS ?= 2
# Headless CLIs; the notebooks select `%matplotlib inline` themselves, so their figures show anyway.
export MPLBACKEND ?= Agg

# Budget of `make study`: `default` (minutes to an hour on 2 cores) or `smoke` (seconds).
BUDGET ?= default

.PHONY: setup study test lab clean-results bench ablations results

$(STAMP): environment.txt environment-nodeps.txt pyproject.toml scripts/check_system.sh
	bash scripts/check_system.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r environment.txt
	$(PY) -m pip install -q --no-deps -r environment-nodeps.txt
	$(PY) -m pip install -q --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name $(KERNEL) --display-name "Python (spa-lite)" >/dev/null
	touch $(STAMP)

# The fused CPU kernels (spa_lite/kernels): compiled once per machine and source version (a no-op
# when built); a failed build is reported and the PyTorch paths are used.
setup: $(STAMP)
	$(PY) -m spa_lite.kernels build

study: setup
	$(PY) -m spa_lite.study --budget $(BUDGET)

# The notebook run writes its figures under NBVAL_FIGURES (ignored: results/), not into the committed
# figures/ (spa_lite.plots.save_figure honours SPA_LITE_FIGURES_ROOT), so it leaves the work tree clean.
# TQDM_DELAY (tqdm's own "draw after N seconds" default) keeps raw tqdm bars out of the notebooks'
# outputs; spa_lite.utils.progress bars ignore it and write one plain line per stage.
NBVAL_FIGURES ?= results/nbval/figures
NBVAL_ENV ?= SPA_LITE_FIGURES_ROOT=$(NBVAL_FIGURES) TQDM_DELAY=1e9
# The tests run in TEST_WORKERS processes (pytest-xdist; 0 = in this process), a test file per process at a time,
# each process on one BLAS / torch thread so that the workers do not oversubscribe the cores.
TEST_WORKERS ?= 2
XDIST := -n $(TEST_WORKERS) --dist loadfile
test: setup
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -p no:cacheprovider $(XDIST) tests
	$(NBVAL_ENV) OMP_NUM_THREADS=1 $(PY) -m pytest -q -p no:cacheprovider $(XDIST) --nbval --nbval-current-env \
	  --nbval-sanitize-with tests/nbval_sanitize.cfg --nbval-cell-timeout 600 notebooks

# The paper's three ablations (mask ratio, loss components, dataset mix) on equal budgets, scored by the dense
# probes (the instrument that sees) beside the sup-depth positive control trained at the same budget;
# several hours on 2 cores at this budget; resumable (finished points are skipped). The committed run:
# scripts/ablation_runs.py (docs/instruments.md).
ABL_STEPS ?= 1000
ablations: setup
	$(PY) -m spa_lite.sweep notebooks/06_ablations.ipynb --grid ablation=mask_ratio,loss,dataset \
	  --set steps=$(ABL_STEPS) --set scenes=16 --set batch_size=2 --set probe_scenes=200 \
	  --set instrument=dense --set controls=true --set runs_dir=results/ablations/runs \
	  --set fig_dir=results/ablations/figures --out results/ablations

# docs/results.md and the README's headline table, regenerated from the committed results (a test checks them).
results: setup
	$(PY) -m spa_lite.results_doc

lab: setup
	env -u MPLBACKEND $(VENV)/bin/jupyter lab --notebook-dir=notebooks

bench: setup
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean-results:
	rm -rf results
