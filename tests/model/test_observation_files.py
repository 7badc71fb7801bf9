"""CSV files of observations (model.observation_files): tracked frames, shapes, the straight reference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from needlebend import LumpedModel
from needlebend.model.fit import fit_observations
from needlebend.model.observation_files import (
    TRACKED_COLUMNS,
    format_tracked,
    read_reference_axis,
    read_shapes,
    read_tracked,
)
from needlebend.model.observations import ReferenceAxis
from needlebend.model.needle import PAPER_NEEDLE

MODEL = LumpedModel(PAPER_NEEDLE)
L = 0.2


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join("" if c is None else f"{c}" for c in r) for r in rows) + "\n")
    return path


def test_tracked_round_trip_through_format_tracked(tmp_path):
    depths = np.array([0.0, 0.02, np.nan, 0.04, 0.06])
    defl = np.array([0.0, 2e-4, 3e-4, np.nan, 1.5e-3])
    text = format_tracked(range(5), [0.0, 0.1, 0.2, 0.3, 0.4], depths, defl, [1, 1, 0.9, 0.2, 1],
                          [True, True, True, False, True], defl, defl * 0, defl * 0)
    assert text.splitlines()[0] == ",".join(TRACKED_COLUMNS)
    path = tmp_path / "tracked.csv"
    path.write_text(text)
    obs = read_tracked(path)
    np.testing.assert_allclose(obs.depths, [0.02, 0.06])  # frame 0 (not inserted) and frames with a gap left out
    assert [o.kind for o in obs] == ["tip", "tip"]
    one = read_tracked(path, use_depth=0.0598)
    assert len(one) == 1 and one.depths[0] == pytest.approx(0.06)
    with pytest.raises(ValueError, match="no frame within 1 mm of depth 50 mm: the frames span 20.000 to 60.000 mm"):
        read_tracked(path, use_depth=0.05)


def test_tracked_errors_name_the_file_and_the_column(tmp_path):
    p = _write(tmp_path / "t.csv", ["frame", "depth_mm"], [[0, 1.0]])
    with pytest.raises(ValueError, match=r"has no column 'deflection_mm'; its columns: frame, depth_mm"):
        read_tracked(p)
    p = _write(tmp_path / "u.csv", ["depth_mm", "deflection_mm"], [[10, 0.1], [20, "abc"]])
    with pytest.raises(ValueError, match=r"line 3, column 'deflection_mm': not a number \('abc'\)"):
        read_tracked(p)
    p = _write(tmp_path / "v.csv", ["depth_mm", "deflection_mm"], [[10, 0.1], [30, 0.5], [20, 0.3]])
    with pytest.raises(ValueError, match="depths go backwards: frame 1 at 30.000 mm, frame 2 at 20.000 mm"):
        read_tracked(p)


def test_shapes_2d_and_3d_files_fit_the_same(tmp_path):
    rows2, rows3 = [], []
    rot = Rotation.random(random_state=np.random.default_rng(9)).as_matrix()
    entry = np.array([10.0, -20.0, 5.0])  # mm
    for d in (0.08, 0.12):
        sh = MODEL.shape(d, 2.0, 800.0, 1.5)
        a = np.linspace(0.0, d - 1e-3, 20)
        v = np.interp(a + L - d, sh.axial, sh.lateral)
        for ai, vi in zip(a, v):
            rows2.append([d * 1e3, ai * 1e3, vi * 1e3])
            x = entry + rot[:, 0] * ai * 1e3 + rot[:, 1] * vi * 1e3
            rows3.append([d * 1e3, *x])
    p2 = _write(tmp_path / "s2.csv", ["depth_mm", "axial_mm", "lateral_mm"], rows2)
    p3 = _write(tmp_path / "s3.csv", ["depth_mm", "x_mm", "y_mm", "z_mm"], rows3)
    obs2, none = read_shapes(p2)
    assert none is None and len(obs2) == 2 and obs2.n_points == 40
    with pytest.raises(ValueError, match="has 3-D points .* the reference axis is needed"):
        read_shapes(p3)
    obs3, planar = read_shapes(p3, axis=ReferenceAxis.make(entry * 1e-3, rot[:, 0]))
    assert planar.out_of_plane_max < 1e-9
    r2 = fit_observations(MODEL, obs2, k1=1.5)
    r3 = fit_observations(MODEL, obs3, k1=1.5)
    assert r2.tip_load == pytest.approx(2.0, rel=1e-5) and r3.tip_load == pytest.approx(2.0, rel=1e-5)
    # the straight reference: points on the axis give it back
    ref = _write(tmp_path / "ref.csv", ["x_mm", "y_mm", "z_mm"], [list(entry + rot[:, 0] * s) for s in (0, 10, 20, 30)])
    fit = read_reference_axis(ref)
    np.testing.assert_allclose(fit.axis.direction, rot[:, 0], atol=1e-9)
    np.testing.assert_allclose(fit.axis.entry, entry * 1e-3, atol=1e-12)


def test_shape_file_errors(tmp_path):
    p = _write(tmp_path / "a.csv", ["depth_mm", "axial_mm", "lateral_mm"], [[50, 1, 0.0], [50, 2, 0.01]])
    with pytest.raises(ValueError, match="at least 3 points"):
        read_shapes(p)
    p = _write(tmp_path / "b.csv", ["depth_mm", "axial_mm", "lateral_mm"], [[50, 1, 0.0], [50, 2, None], [50, 3, 0.1]])
    with pytest.raises(ValueError, match="the shape at depth 50 mm has an empty cell"):
        read_shapes(p)
    p = _write(tmp_path / "c.csv", ["depth_mm", "axial_mm", "lateral_mm", "sd_mm"],
               [[50, 1, 0.0, 0.1], [50, 2, 0.01, 0.2], [50, 3, 0.1, 0.1]])
    with pytest.raises(ValueError, match="sd_mm must be one value for the shape at 50 mm"):
        read_shapes(p)
