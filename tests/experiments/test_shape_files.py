"""Shape files of a dataset: 2-D and 3-D points per depth, the reference axis, and every malformed file."""

from __future__ import annotations

import numpy as np
import pytest

from needlebend import LumpedModel, Needle
from needlebend.experiments import dataset

NEEDLE = Needle(0.09, 200e9, 0.45e-3, 0.0)  # the 90 mm, 0.9 mm steel needle of a stereo-camera lab
META = {
    "name": "shapes",
    "needle": {"length_mm": 90.0, "outer_radius_mm": 0.45, "inner_radius_mm": 0.0, "youngs_modulus_gpa": 200.0},
    "tissue": {"name": "phantom", "tip_load_n": 0.8},
    "measurement": {"source": "camera", "instrument": "stereo-camera"},
    "shapes": {"instrument": "stereo-camera"},
}
DEPTHS_MM = (75.0, 80.0, 85.0, 90.0)


def model_shapes(depths_mm=DEPTHS_MM, k0=2000.0, k1=1.2, q=0.8, n_points=25):
    """(depth, tissue axial, lateral) of the lumped model's shaft inside the tissue, m."""
    m = LumpedModel(NEEDLE, 50)
    out = []
    for d_mm in depths_mm:
        d = d_mm * 1e-3
        sh = m.shape(d, q, k0, k1)
        x = np.linspace(0.0, d, n_points)
        out.append((d, x, np.interp(x + NEEDLE.length - d, sh.axial, sh.lateral)))
    return out


def in_3d(shapes, entry, u, n):
    rows = []
    for d, x, v in shapes:
        p = entry + np.outer(x, u) + np.outer(v, n)
        rows += [(d * 1e3, *(pi * 1e3)) for pi in p]
    a = np.array(rows)
    return {"depth_mm": a[:, 0], "x_mm": a[:, 1], "y_mm": a[:, 2], "z_mm": a[:, 3]}


def _frame(rng):
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    n = np.cross(u, rng.normal(size=3))
    return u, n / np.linalg.norm(n)


def _table(shapes):
    d = np.array([s[0] for s in shapes]) * 1e3
    tip = np.array([s[2][-1] for s in shapes]) * 1e3
    return {"depth_mm": d, "tip_deflection_mm": tip}


def write(root, cols, meta=None, shapes=None):
    shapes = shapes or model_shapes()
    return dataset.write(root, meta or META, [dataset.InsertionTable("01", _table(shapes), shapes=cols)], force=True)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_3d_shapes_in_a_random_bending_plane_come_back_in_the_plane(tmp_path, seed):
    rng = np.random.default_rng(seed)
    u, n = _frame(rng)
    entry = rng.normal(size=3) * 0.05
    truth = model_shapes()
    meta = dict(META, axis={"entry_mm": list(entry * 1e3), "direction": list(u * 7.0)})
    ds = dataset.load(write(tmp_path / "e", in_3d(truth, entry, u, n), meta))
    got = ds.insertions[0].shapes
    assert [s.depth for s in got] == pytest.approx([d * 1e-3 for d in DEPTHS_MM])
    for s, (d, x, v) in zip(got, truth):
        assert s.axial == pytest.approx(x, abs=1e-9) and s.lateral == pytest.approx(v, abs=1e-9)
        assert np.max(np.abs(s.out_of_plane)) < 1e-9 and s.tip_lateral == pytest.approx(v[-1], abs=1e-9)
    assert ds.axis is not None and ds.axis.dim == 3 and ds.instrument == "stereo-camera"


def test_2d_shapes_in_the_axis_frame_and_in_an_image(tmp_path):
    truth = model_shapes(n_points=7)
    rows = [(d * 1e3, xi * 1e3, vi * 1e3) for d, x, v in truth for xi, vi in zip(x, v)]
    a = np.array(rows)
    ds = dataset.load(write(tmp_path / "a", {"depth_mm": a[:, 0], "axial_mm": a[:, 1], "lateral_mm": a[:, 2]}))
    assert ds.insertions[0].shapes[2].lateral == pytest.approx(truth[2][2], abs=1e-10)  # 9 significant digits in the file
    # an image whose rows grow downwards, the needle entering at (10, 5) mm heading along +x: lateral is +y... or -y
    meta = dict(META, axis={"entry_mm": [10.0, 5.0], "direction": [1.0, 0.0]})
    img = {"depth_mm": a[:, 0], "x_mm": 10.0 + a[:, 1], "y_mm": 5.0 - a[:, 2]}
    ds = dataset.load(write(tmp_path / "b", img, meta))
    s = ds.insertions[0].shapes[3]
    assert s.lateral == pytest.approx(truth[3][2], abs=1e-10)  # 9 significant digits in the file  # the side the needle bends to is positive


def _cols_3d(**change):
    rng = np.random.default_rng(0)
    u, n = _frame(rng)
    cols = in_3d(model_shapes(), np.zeros(3), u, n)
    return cols, dict(META, axis={"entry_mm": [0.0, 0.0, 0.0], "direction": list(u)}), u, n


def _problem(root, cols, meta):
    with pytest.raises(dataset.DatasetError) as exc:
        write(root, cols, meta)
    return exc.value.problems[0]


def test_bad_shape_files_are_one_problem_each_with_row_and_column(tmp_path):
    cols, meta, u, n = _cols_3d()
    k = len(cols["depth_mm"])
    cases = []
    c = {key: v.copy() for key, v in cols.items()}
    c["x_mm"][30] = np.nan  # written as an empty cell
    cases.append((c, meta, "must be a number (got '')", 32, "x_mm"))
    c = {key: v[list(range(25)) + [25, 26]] for key, v in cols.items()}  # the second shape has 2 points
    cases.append((c, meta, "a shape needs at least 3 points (got 2 at depth 80 mm)", 27, "depth_mm"))
    c = {key: v.copy() for key, v in cols.items()}
    c["depth_mm"][50:75], c["depth_mm"][25:50] = cols["depth_mm"][25:50], cols["depth_mm"][50:75]
    cases.append((c, meta, "must not go backwards", 52, "depth_mm"))
    c = {key: v.copy() for key, v in cols.items()}
    c["x_mm"][10:13] += 60.0 * u[0]
    c["y_mm"][10:13] += 60.0 * u[1]
    c["z_mm"][10:13] += 60.0 * u[2]
    cases.append((c, meta, "beyond the needle at depth 75 mm", 12, None))
    c = {key: v.copy() for key, v in cols.items()}
    w = np.cross(u, n)
    bump = np.where(np.arange(k) % 2 == 0, 1.0, -1.0) * np.where((np.arange(k) >= 50) & (np.arange(k) < 75), 2.0, 0.0)
    for j, key in enumerate(("x_mm", "y_mm", "z_mm")):
        c[key] = c[key] + bump * w[j]
    planar = len(cases)
    cases.append((c, meta, "is not planar", 52, None))  # the bumped shape (or, the common plane tilted by it, another)
    cases.append((cols, dict(META), "need a 3-D axis (entry_mm, direction) in metadata.json (got none)", 1, None))
    cases.append((cols, dict(META, axis={"entry_mm": [0.0, 0.0], "direction": [1.0, 0.0]}), "(got 2-D)", 1, None))
    c = {key: v.copy() for key, v in cols.items()}
    c["depth_mm"][:25] = 95.0
    cases.append((c, meta, "must be in (0, 90] mm, the needle length (got 95)", 2, "depth_mm"))
    for j, (c, m, text, row, column) in enumerate(cases):
        p = _problem(tmp_path / f"e{j}", c, m)
        if j == planar:
            assert p.file == "shapes/01.csv" and text in p.message and p.row in (2, 27, 52, 77), p
            continue
        assert p.file == "shapes/01.csv" and text in p.message and (p.row, p.column) == (row, column), (j, p)


def test_axis_block_is_checked(tmp_path):
    cols, meta, _, _ = _cols_3d()
    for axis, text in (({"entry_mm": [0, 0, 0], "direction": [1, 0]}, "must have as many coordinates as entry_mm"),
                       ({"entry_mm": [0, 0, 0], "direction": [0, 0, 0]}, "must be a non-zero vector"),
                       ({"entry_mm": [0, 0, 0]}, "is required but missing")):
        p = _problem(tmp_path / "e", cols, dict(meta, axis=axis))
        assert p.file == "metadata.json" and text in p.message, p
