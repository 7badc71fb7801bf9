"""The converter for folders of per-depth 3-D point files, and its documented example (docs/examples)."""

from __future__ import annotations

import runpy
import shutil
from pathlib import Path

import numpy as np
import pytest

from needlebend.experiments import dataset
from needlebend.experiments.convert import convert_point_files, depth_from_name, read_point_file
from needlebend.experiments.evaluation import evaluate

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "convert_point_files.py"


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    mod = runpy.run_path(str(EXAMPLE))
    root = tmp_path_factory.mktemp("points")
    return mod, mod["make_example"](root / "points")


def test_documented_example_converts_validates_and_evaluates(example, tmp_path):
    mod, points = example
    out = convert_point_files(points, tmp_path / "lab", mod["METADATA"])
    ds = dataset.load(out)
    assert [i.id for i in ds.insertions] == ["01", "02", "03"]
    assert ds.metadata["axis"]["source"].startswith("fitted to reference.txt")
    ins = ds.insertions[0]
    assert [s.depth for s in ins.shapes] == pytest.approx([0.075, 0.08, 0.085, 0.09])
    # the table's tip deflection is each shape's deepest point in the bending plane
    assert ins.tip_deflection == pytest.approx([s.tip_lateral for s in ins.shapes])
    assert 0.5e-3 < ins.tip_deflection[-1] < 5e-3
    ev = evaluate(ds)
    assert ev.settings.sampled_depth == pytest.approx(0.075) and len(ev.shapes) == 4 and all(r.n == 12 for r in ev.shapes)
    assert "no force_y_n and moment_x_nm" in ev.skipped_reason("virtual_sensor")
    # the script's command line, as the docs show it
    mod["main"]([str(points), str(tmp_path / "lab2")])
    assert (tmp_path / "lab2" / "shapes" / "02.csv").is_file()


def test_axis_from_the_metadata_instead_of_a_reference(example, tmp_path):
    mod, points = example
    src = tmp_path / "p"
    shutil.copytree(points, src)
    (src / "reference.txt").unlink()
    with pytest.raises(ValueError, match="the reference axis is needed"):
        convert_point_files(src, tmp_path / "x", mod["METADATA"])
    u = np.array([0.1, 0.2, -1.0]) / np.linalg.norm([0.1, 0.2, -1.0])
    meta = dict(mod["METADATA"], axis={"entry_mm": [12.0, -4.0, 250.0], "direction": list(u), "source": "robot"})
    ds = dataset.load(convert_point_files(src, tmp_path / "y", meta))
    assert ds.metadata["axis"]["source"] == "robot" and len(ds.insertions) == 3


def test_point_files_and_names(tmp_path):
    f = tmp_path / "080.5mm.txt"
    f.write_text("# x y z\n1 2 3\n4,5,6\n7;8;9  # a comment\n\n")
    assert read_point_file(f).tolist() == [[1, 2, 3], [4, 5, 6], [7, 8, 9]]
    assert depth_from_name(f) == 80.5 and depth_from_name("depth_75.txt") == 75.0
    for text, msg in (("1 2\n3 4 5\n6 7 8\n", "line 1: must hold one 3-D point x y z (got 2 values)"),
                      ("1 2 x\n", "line 1: must be three numbers"), ("1 2 nan\n", "line 1: must be finite"),
                      ("1 2 3\n", "a shape needs at least 3 points (got 1)")):
        f.write_text(text)
        with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(")", r"\)")):
            read_point_file(f)
    with pytest.raises(ValueError, match="the file name must give the depth in mm"):
        depth_from_name("shape.txt")


def test_bad_folders_are_one_line_naming_the_file(example, tmp_path):
    mod, points = example
    meta = mod["METADATA"]
    with pytest.raises(ValueError, match="holds no point files"):
        (tmp_path / "empty").mkdir()
        shutil.copy(points / "reference.txt", tmp_path / "empty" / "reference.txt")
        convert_point_files(tmp_path / "empty", tmp_path / "o1", meta)
    src = tmp_path / "dup"
    shutil.copytree(points, src)
    shutil.copy(src / "01" / "075.0.txt", src / "01" / "75.txt")
    with pytest.raises(ValueError, match="give one depth \\(75 mm\\)"):
        convert_point_files(src, tmp_path / "o2", meta)
    src = tmp_path / "bent"
    shutil.copytree(points, src)
    p = read_point_file(src / "02" / "085.0.txt")
    p[::2, 0] += 3.0  # points 3 mm either side of the plane: not one bending plane
    p[1::2, 0] -= 3.0
    np.savetxt(src / "02" / "085.0.txt", p)
    with pytest.raises(ValueError, match=r"bent/02/0[789]\d\.0\.txt is not planar"):  # the bumped shape tilts the common plane
        convert_point_files(src, tmp_path / "o3", meta)
    assert not (tmp_path / "o3").exists() or not any((tmp_path / "o3").iterdir())
