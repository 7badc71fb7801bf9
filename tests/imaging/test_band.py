"""The compiled nearest-vertex search answers what scipy's cKDTree answers (needlebend.imaging._band)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from needlebend.imaging import synthetic_longitudinal as sl
from needlebend.imaging._band import nearest_vertex
from needlebend.imaging._speckle import forced
from needlebend.imaging.synthetic import LongitudinalScene, longitudinal_image
from needlebend.model import kernel

pytestmark = pytest.mark.skipif(not kernel.compiled_available(), reason="numba unavailable")


def _pixels_around(points, reach):
    lo = np.floor(points.min(axis=0) - reach - 2)
    hi = np.ceil(points.max(axis=0) + reach + 2)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
    return np.column_stack([gx.ravel(), gy.ravel()]).astype(float)


def _same_answer(points, pix, reach):
    d_tree, i_tree = nearest_vertex(points, pix, reach, compiled=False)
    d_fast, i_fast = nearest_vertex(points, pix, reach, compiled=True)
    n = len(points)
    np.testing.assert_array_equal(d_fast, d_tree)  # inf where none within reach, else the same bits
    for which in (0, n - 1, n):  # the indices the caller reads: an end of the polyline, or none
        np.testing.assert_array_equal(i_fast == which, i_tree == which)
    inner = (i_tree > 0) & (i_tree < n - 1)
    d2 = np.sum((pix[inner] - points[i_fast[inner]]) ** 2, axis=1)
    np.testing.assert_array_equal(np.sqrt(d2), d_tree[inner])  # any other index given is a nearest vertex


@settings(max_examples=60, deadline=None)
@given(phi=st.floats(-1.5, 1.5), kappa=st.floats(-0.02, 0.02), length=st.floats(1.0, 400.0),
       step=st.sampled_from([0.25, 0.5, 1.7]), half_width=st.floats(0.4, 5.0),
       x0=st.floats(0.0, 40.0), y0=st.floats(0.0, 60.0))
def test_arcs_get_the_trees_answer(phi, kappa, length, step, half_width, x0, y0):
    points = sl.arc_points(x0, y0, phi, kappa, length, step)
    reach = half_width + 0.5
    _same_answer(points, _pixels_around(points, reach), reach)


def test_vertical_and_straight_lines_and_ties_at_the_ends():
    # a vertical wall (every vertex at one x), a horizontal line on the pixel grid (ties between vertices),
    # and a pixel exactly between the first two vertices (a tie at an end: the tree answers)
    wall = np.column_stack([np.full(193, 16.0), np.linspace(0.0, 96.0, 193)])
    row = np.column_stack([np.arange(10.0, 60.0, 0.5), np.full(100, 30.0)])
    for points in (wall, row):
        _same_answer(points, _pixels_around(points, 2.5), 2.5)
    tie = np.array([[10.0, 30.0], [11.0, 30.0], [12.0, 30.0]])
    _same_answer(tie, np.array([[10.5, 31.0], [11.5, 30.0], [20.0, 30.0]]), 2.0)


def test_a_pixel_on_the_bound():
    points = np.array([[0.0, 0.0], [1.0, 0.0]])
    pix = np.array([[0.0, 3.0], [-3.0, 0.0], [0.5, 2.9999999999999996]])
    _same_answer(points, pix, 3.0)


def test_camera_frames_equal_with_either_search(monkeypatch):
    scene = LongitudinalScene(shape_px=(96, 760), pixel_spacing_m=0.2e-3, polarity="dark", entry_px=(20.0, 32.0),
                              heading_deg=0.7, curvature_per_m=0.9, inserted_length_m=0.12, needle_radius_m=0.65e-3,
                              noise=0.03)
    frames = []
    for flag in (False, True):
        monkeypatch.setattr(kernel, "active", lambda work=0.0, _flag=flag: _flag)  # the switch the search follows
        with forced(flag):  # and the blur's
            frames.append(longitudinal_image(scene, np.random.default_rng(5))[0])
    np.testing.assert_array_equal(frames[0], frames[1])


def test_the_compiled_search_answers_a_typical_needle_itself():
    from needlebend.imaging import _band

    points = sl.arc_points(20.0, 32.0, 0.01, 0.002, 500.0, 0.25)
    pix = _pixels_around(points, 3.75)
    dist, idx = np.empty(len(pix)), np.empty(len(pix), dtype=np.intp)
    vx, vy = points[:, 0].copy(), points[:, 1].copy()
    order = np.argsort(vx, kind="stable")
    assert _band._search(pix[:, 0].copy(), pix[:, 1].copy(), vx, vy, order, vx[order].copy(), 3.75, dist, idx)
    assert np.isfinite(dist).sum() > 3000  # the band of a 500 px needle, found without the tree
