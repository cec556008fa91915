"""The study's stages: every parameter they pass is declared by its notebook."""
from pathlib import Path

import pytest

from spa_lite.study import BUDGETS, NOTEBOOKS, STAGES, run_study, stage_parameters
from spa_lite.sweep import check_parameters


@pytest.mark.parametrize("budget", BUDGETS)
def test_every_stage_parameter_is_declared_by_its_notebook(budget, tmp_path):
    for stage in STAGES:
        params = stage_parameters(stage, budget, tmp_path)
        check_parameters(NOTEBOOKS / stage.notebook, set(params) | {"out_dir", "seed"})


def test_stage_references_resolve_to_the_study_folder(tmp_path):
    probe = next(s for s in STAGES if s.name == "02_camera_pose_probe")
    encoders = stage_parameters(probe, "default", tmp_path)["encoders"]
    assert str(tmp_path / "01_pretrain_spa" / "run") in encoders
    produced = {s.name for s in STAGES}
    for s in STAGES:  # every {out}/<stage> reference names a stage that runs before it
        for v in map(str, stage_parameters(s, "default", Path("/X")).values()):
            for name in produced:
                if f"/X/{name}" in v:
                    assert [t.name for t in STAGES].index(name) < [t.name for t in STAGES].index(s.name)


def test_bad_budget_and_stage_fail_clearly(tmp_path):
    with pytest.raises(ValueError, match="budget='huge' is not allowed"):
        run_study("huge", tmp_path)
    with pytest.raises(ValueError, match="stage='nope' does not exist"):
        run_study("smoke", tmp_path, only=["nope"])
