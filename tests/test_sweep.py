"""papermill sweeps: grid expansion, parameter checking, execution, resume."""
import json

import nbformat
import pytest

from spa_lite.sweep import grid_points, parse_assignments, point_name, run_sweep


def _notebook(path):
    nb = nbformat.v4.new_notebook()
    p = nbformat.v4.new_code_cell("x: int = 1  # a number\nout_dir: str = 'out'  # where to write")
    p.metadata["tags"] = ["parameters"]
    body = nbformat.v4.new_code_cell(
        "import json, pathlib\npathlib.Path(out_dir).mkdir(parents=True, exist_ok=True)\n"
        "pathlib.Path(out_dir, 'y.json').write_text(json.dumps({'y': 2 * x}))")
    nb.cells = [p, body]
    nb.metadata["kernelspec"] = {"name": "spa-lite", "display_name": "Python (spa-lite)", "language": "python"}
    nbformat.write(nb, path)
    return path


def test_parse_assignments_types_and_lists():
    g = parse_assignments(["mask_ratio=0.0,0.5", "mix=rooms:0.5,tabletop:0.5", "flag=true",
                           "enc=[\"a\",\"b\"],[\"c\"]"], multi=True)
    assert g["mask_ratio"] == [0.0, 0.5]
    assert g["mix"] == ["rooms:0.5", "tabletop:0.5"]
    assert g["flag"] == [True]
    assert g["enc"] == [["a", "b"], ["c"]]
    assert parse_assignments(["steps=200", "name=spa"], multi=False) == {"steps": 200, "name": "spa"}
    with pytest.raises(ValueError, match="name=value"):
        parse_assignments(["steps"], multi=False)
    with pytest.raises(ValueError, match="not a Python identifier"):
        parse_assignments(["2x=1"], multi=False)


def test_grid_points_is_the_product_with_stable_names():
    pts = grid_points({"b": [1, 2], "a": ["x", "y", "z"]})
    assert len(pts) == 6 and pts[0] == {"a": "x", "b": 1}
    assert point_name({"b": 1, "a": "x/y"}) == "a=x-y__b=1"


def test_sweep_runs_each_point_and_resumes(tmp_path):
    nb = _notebook(tmp_path / "nb.ipynb")
    recs = run_sweep(nb, {"x": [1, 3]}, tmp_path / "sweep", progress=False)
    assert [r["status"] for r in recs] == ["done", "done"]
    for x in (1, 3):
        assert json.loads((tmp_path / "sweep" / f"x={x}" / "y.json").read_text()) == {"y": 2 * x}
        assert (tmp_path / "sweep" / f"x={x}" / "notebook.ipynb").is_file()
    # a rerun skips finished points; a point whose DONE marker is missing runs again
    (tmp_path / "sweep" / "x=3" / "DONE").unlink()
    recs = run_sweep(nb, {"x": [1, 3]}, tmp_path / "sweep", progress=False)
    assert [r["status"] for r in recs] == ["skipped", "done"]


def test_sweep_refuses_undeclared_parameters(tmp_path):
    nb = _notebook(tmp_path / "nb.ipynb")
    with pytest.raises(ValueError, match=r"parameters \['z'\] are not declared"):
        run_sweep(nb, {"z": [1]}, tmp_path / "s", progress=False)
    with pytest.raises(ValueError, match="non-empty list"):
        run_sweep(nb, {"x": []}, tmp_path / "s", progress=False)
    with pytest.raises(ValueError, match="does not exist"):
        run_sweep(tmp_path / "nope.ipynb", {"x": [1]}, tmp_path / "s", progress=False)
