"""One validator per notebook: the notebook's first cell and the sweep call the same check (issue 28)."""
from __future__ import annotations

import json

import pytest

from spa_lite.notebook_checks import VALIDATORS, check_notebook
from spa_lite.sweep_grid import notebook_defaults
from spa_lite.utils.paths import repo_path

NB = repo_path("notebooks")


def _second_cell(stem: str) -> str:
    cells = [c for c in json.loads((NB / f"{stem}.ipynb").read_text())["cells"] if c["cell_type"] == "code"]
    return "".join(cells[1]["source"])


@pytest.mark.parametrize("stem", sorted(VALIDATORS))
def test_each_notebook_calls_its_own_validator_before_any_work(stem):
    src = _second_cell(stem)
    if stem == "06_ablations":  # its validator is the library's own ablations.check_args, called there directly
        assert "ablations.check_args(" in src
        return
    assert f'check_notebook("{stem}", globals())' in src
    # the check comes before the cell's first piece of work
    for work in ("build_dataset(", "comparison_configs(", "kitchen_configs(", "seed_everything("):
        if work in src:
            assert src.index("check_notebook(") < src.index(work), (stem, work)


def test_a_bad_value_is_refused_naming_it_and_a_missing_parameter_is_named():
    p = notebook_defaults(NB / "01_pretrain.ipynb")
    assert check_notebook("01_pretrain", p) == []
    with pytest.raises(ValueError, match="method='bogus'"):
        check_notebook("01_pretrain", {**p, "method": "bogus"})
    with pytest.raises(ValueError, match="heldout_seed"):
        check_notebook("01_pretrain", {**p, "heldout_seed": p["seed"]})
    del p["mix"]
    with pytest.raises(ValueError, match="reads parameter 'mix'"):
        check_notebook("01_pretrain", p)
    q = notebook_defaults(NB / "05_paper_figures.ipynb")
    with pytest.raises(ValueError, match="tie='top'"):
        check_notebook("05_paper_figures", {**q, "tie": "top"})
    assert check_notebook("no_such_notebook", {}) == []  # no validator: nothing to check
