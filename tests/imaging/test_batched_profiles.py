"""The batched cross and side profiles of the ridge segmentation equal the piece-by-piece references bit for bit.

:func:`needlebend.imaging.segment_ridge._centre_offsets` samples every piece
of the curve in one call and fits the dark needle's background lines with
np.polyfit's own steps; :func:`needlebend.imaging.ridge_tip.side_evidence`
samples the centre and both sides at once. Each is compared here with the
plain per-piece (per-offset) computation it replaces, written out below, on
random images, curves and pieces, with numpy's sampling and with the
compiled kernels (and the background lines with and without numpy's stacked
least-squares gufunc).
"""

from __future__ import annotations

import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage as ndi

from needlebend.imaging.needle_fit import QuadraticModel
from needlebend.imaging.ridge_tip import _path, background, side_evidence
from needlebend.imaging.segment_kernel import forced as kernels
from needlebend.imaging.segment_ridge import _centre_offsets, _flank_lines, _Geometry


def reference_offset(crop, model, u_lo, u_hi, axis, radius_px, sign) -> float:
    """One piece's shift, computed on its own (the module's step 5 written out plainly)."""
    r = max(radius_px, 1.0)
    uu = np.arange(u_lo, u_hi + 1e-9, 2.0)
    if uu.size < 3:
        return 0.0
    vv, slope = model(uu), model.slope(uu)
    norm = np.sqrt(1.0 + slope**2)
    nu, nv = -slope / norm, 1.0 / norm
    step = 0.5
    t = np.arange(-3.0 * r, 3.0 * r + 1e-9, step)
    pu = uu[None, :] + t[:, None] * nu[None, :]
    pv = vv[None, :] + t[:, None] * nv[None, :]
    coords = np.stack([pv.ravel(), pu.ravel()]) if axis == "x" else np.stack([pu.ravel(), pv.ravel()])
    vals = ndi.map_coordinates(crop, coords, order=1, mode="nearest")
    prof = sign * vals.reshape(t.size, uu.size).mean(axis=1)
    if sign > 0:
        grad = np.gradient(ndi.gaussian_filter1d(prof, max(1.0, 0.25 * r / step)), step)
        score = np.where((t >= -2.0 * r) & (t <= r), grad, -np.inf)
        j = int(np.argmax(score))
        if not np.isfinite(score[j]):
            return 0.0
        o = float(t[j])
        if 0 < j < t.size - 1 and np.isfinite(score[j - 1]) and np.isfinite(score[j + 1]):
            a, b, c = score[j - 1], score[j], score[j + 1]
            den = a - 2 * b + c
            if den < 0:
                o += step * 0.5 * (a - c) / den
        return float(np.clip(o + r, -r, r)) * float(np.median(norm))
    flank = (np.abs(t) >= 2.0 * r) & (np.abs(t) <= 3.0 * r)
    slope_b, icpt = np.polyfit(t[flank], prof[flank], 1)
    depth = prof - (icpt + slope_b * t)
    core = np.abs(t) <= 1.5 * r
    wgt = np.clip(depth[core], 0.0, None)
    if wgt.sum() <= 0:
        return 0.0
    return float(np.clip(np.sum(wgt * t[core]) / wgt.sum(), -r, r)) * float(np.median(norm))


def needle_image(seed: int, shape, axis: str, model, radius: float, sign: float) -> np.ndarray:
    """A float32 frame with a needle (a band of ``radius`` each side of ``model``, edges anti-aliased) of the given
    polarity in noise, on a sloping light."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[: shape[0], : shape[1]].astype(float)
    u, v = (cols, rows) if axis == "x" else (rows, cols)
    dist = np.abs(v - model(u))
    img = 0.5 + 0.001 * u + sign * 0.3 * np.clip(radius + 0.5 - dist, 0.0, 1.0) + rng.normal(0.0, 0.05, shape)
    return img.astype(np.float32)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10**6), st.sampled_from(["x", "y"]), st.sampled_from([1.0, -1.0]), st.floats(0.6, 5.0),
       st.floats(-0.3, 0.3), st.floats(-8e-4, 8e-4), st.integers(1, 12), st.booleans())
def test_centre_offsets_equal_each_piece_alone(seed, axis, sign, radius, c1, c2, pieces, compiled):
    shape = (70, 260) if axis == "x" else (260, 70)
    extent = shape[1] if axis == "x" else shape[0]
    model = QuadraticModel((35.0 - c1 * extent / 2 - c2 * (extent / 2) ** 2 + np.random.default_rng(seed).normal(0, 2),
                            c1, c2))
    img = needle_image(seed, shape, axis, model, radius, sign)
    edges = np.linspace(5.0 + seed % 7, extent - 6.0 - seed % 5, pieces + 1)
    spans = list(zip(edges[:-1], edges[1:]))
    if seed % 4 == 0:  # a piece too short for three samples among the others
        spans.insert(1, (edges[1], edges[1] + 3.0))
    with kernels(compiled):
        got = _centre_offsets(img, model, spans, axis, radius, sign)
        want = np.array([reference_offset(img, model, a, b, axis, radius, sign) for a, b in spans])
    np.testing.assert_array_equal(got, want)
    assert np.all(np.abs(got) <= max(radius, 1.0) * np.sqrt(1.0 + (abs(c1) + 2 * abs(c2) * extent) ** 2) + 1e-12)


def test_centre_offsets_find_a_shifted_needle():
    """The shift is the needle's offset from the curve (an oracle beside the reference): a dark needle 1 px below
    (in v; along the normal 1 / sqrt(1 + p'^2) of it, stretched back to v by the same factor)."""
    model = QuadraticModel((30.0, 0.05, 0.0))
    img = needle_image(3, (60, 300), "x", QuadraticModel((31.0, 0.05, 0.0)), 3.0, -1.0)
    offs = _centre_offsets(img, model, [(20.0 + 40 * k, 60.0 + 40 * k) for k in range(6)], "x", 3.0, -1.0)
    assert np.all(np.abs(offs - 1.0) < 0.2)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10**6), st.floats(0.6, 8.0), st.integers(1, 40), st.floats(1e-3, 1e3))
def test_flank_lines_equal_np_polyfit(seed, radius, rows, scale):
    rng = np.random.default_rng(seed)
    t = np.arange(-3.0 * radius, 3.0 * radius + 1e-9, 0.5)
    flank = (np.abs(t) >= 2.0 * radius) & (np.abs(t) <= 3.0 * radius)
    prof = (rng.normal(size=(rows, t.size)) * scale + rng.normal() * scale).astype(np.float32)
    prof[0, flank] = 0.0  # an exactly flat background; -0.0 as np.polyfit's "+ 0.0" sees it
    prof[-1, flank] = -0.0
    slopes, icpts = _flank_lines(t[flank], prof[:, flank])
    want = np.array([np.polyfit(t[flank], p[flank], 1) for p in prof])
    np.testing.assert_array_equal(slopes, want[:, 0])
    np.testing.assert_array_equal(icpts, want[:, 1])


@pytest.mark.parametrize("gufunc", [True, False])
def test_flank_lines_with_and_without_numpys_gufunc(monkeypatch, gufunc):
    """The stacked LAPACK call and the row-by-row fallback (numpy without that private gufunc) give np.polyfit's
    values, a NaN profile NaN as np.polyfit does."""
    from needlebend.imaging import segment_ridge

    if not gufunc:
        monkeypatch.setattr(segment_ridge, "_GELSD", None)
    rng = np.random.default_rng(5)
    t = np.arange(-9.0, 9.0 + 1e-9, 0.5)
    flank = np.abs(t) >= 6.0
    prof = rng.normal(size=(7, t.size)).astype(np.float32)
    prof[3, 2] = np.nan
    slopes, icpts = _flank_lines(t[flank], prof[:, flank])
    want = np.array([np.polyfit(t[flank], p[flank], 1) for p in prof])
    np.testing.assert_array_equal(slopes, want[:, 0])
    np.testing.assert_array_equal(icpts, want[:, 1])
    assert np.isnan(slopes[3]) and np.isfinite(np.delete(slopes, 3)).all()


def _geo(f: int, rw: float, axis: str):
    """The working-grid conversions side_evidence uses (segment_ridge._Geometry's)."""
    to_work = lambda p: (np.asarray(p, dtype=float) - 0.5 * (f - 1)) / f  # noqa: E731

    def uv_to_rc(u, v):
        x, y = (u, v) if axis == "x" else (v, u)
        return to_work(y), to_work(x)

    return types.SimpleNamespace(f=f, rw=rw, uv_to_rc=uv_to_rc)


def reference_sides(geo, smoothed, ug, vg, nu, nv, sign, noise, level):
    """Centre and side brightness sampled one offset at a time (before the filters along the path)."""
    d = (2.0 * geo.rw + max(0.5, 0.5 * geo.rw)) * geo.f

    def at(offset):
        r, c = geo.uv_to_rc(ug + offset * nu, vg + offset * nv)
        vals = ndi.map_coordinates(smoothed, np.stack([r.ravel(), c.ravel()]), order=1, mode="nearest").reshape(r.shape)
        return sign * (vals - level) / noise

    centre = at(0.0)
    side = at(-d) if sign > 0 else np.maximum(at(-d), at(d))
    width = max(1, int(round(2.0 * geo.rw)))
    return (ndi.uniform_filter1d(centre - side, width, axis=-1, mode="nearest"),
            ndi.uniform_filter1d(centre, width, axis=-1, mode="nearest"),
            ndi.maximum_filter1d(side, width, axis=-1, mode="nearest"))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10**6), st.sampled_from(["x", "y"]), st.sampled_from([1.0, -1.0]), st.sampled_from([1, 2, 3]),
       st.floats(0.8, 3.0), st.integers(0, 4), st.booleans())
def test_side_evidence_equals_one_offset_at_a_time(seed, axis, sign, f, rw, copies, compiled):
    rng = np.random.default_rng(seed)
    smoothed = ndi.gaussian_filter(rng.random((40, 120)), 1.0).astype(np.float32)
    geo = _geo(f, rw, axis)
    model = QuadraticModel((rng.uniform(10, 30) * f, rng.uniform(-0.2, 0.2), rng.uniform(-1e-3, 1e-3)))
    ug = np.linspace(0.0, 110.0 * f, 90)
    slope = model.slope(ug)
    norm = np.sqrt(1.0 + slope**2)
    nu, nv = -slope / norm, 1.0 / norm
    vg = model(ug)
    if copies:  # shifted copies of the path, as the background statistics use them
        shifts = rng.uniform(-20, 20, copies)
        ug, vg = np.broadcast_to(ug, (copies, ug.size)), vg[None, :] + shifts[:, None]
    with kernels(compiled):
        got = side_evidence(geo, smoothed, ug, vg, nu, nv, sign, 0.03, 0.4)
    contrast, centre, side = reference_sides(geo, smoothed, ug, vg, nu, nv, sign, 0.03, 0.4)
    np.testing.assert_array_equal(got.contrast, contrast)
    np.testing.assert_array_equal(got.centre, centre)
    np.testing.assert_array_equal(got.side, side)


@pytest.mark.parametrize("compiled", [False, True])
def test_side_evidence_of_a_float64_image_is_scipys(compiled):
    """A float64 image takes scipy's path (the compiled samples are for float32 frames): the same values."""
    rng = np.random.default_rng(0)
    smoothed = rng.random((30, 80))
    geo = _geo(1, 1.5, "x")
    ug = np.linspace(0.0, 79.0, 60)
    vg, nu, nv = np.full(60, 15.0), np.zeros(60), np.ones(60)
    with kernels(compiled):
        got = side_evidence(geo, smoothed, ug, vg, nu, nv, -1.0, 0.05, 0.5)
    want = reference_sides(geo, smoothed, ug, vg, nu, nv, -1.0, 0.05, 0.5)
    np.testing.assert_array_equal(got.contrast, want[0])


def reference_background(geo, smoothed, path, sign, noise, level, needle_level):
    """Step 2 of ridge_tip with every shifted copy sampled, also those wholly outside the region."""
    ug, vg, nu, nv = path
    d = (2.0 * geo.rw + max(0.5, 0.5 * geo.rw)) * geo.f
    shifts = d * np.array([side * (3 + 2 * j) for j in range(6) for side in (1.0, -1.0)])
    ug2, vg2 = np.broadcast_to(ug, (shifts.size, ug.size)), vg[None, :] + shifts[:, None]
    r, c = geo.uv_to_rc(ug2, vg2)
    ri, ci = np.round(r).astype(int), np.round(c).astype(int)
    ok = (ri >= 0) & (ri < geo.mask.shape[0]) & (ci >= 0) & (ci < geo.mask.shape[1])
    ok[ok] = geo.dist[ri[ok], ci[ok]] > geo.band_w + d / geo.f
    sides = side_evidence(geo, smoothed, ug2, vg2, nu, nv, sign, noise, level)
    vals = sides.contrast[ok & (sides.side < needle_level)]
    if vals.size < 20:
        return 0.0, 1.0
    med = float(np.median(vals))
    return med, max(1.4826 * float(np.median(np.abs(vals - med))), 1e-6)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6), st.floats(5.0, 90.0), st.sampled_from([1.0, -1.0]), st.booleans())
def test_background_skips_only_copies_wholly_outside(seed, row, sign, compiled):
    """A 96 x 760 camera-like frame, the needle anywhere from the top to the bottom: most copies leave the frame."""
    from needlebend.imaging.longitudinal import SegmentSettings

    rng = np.random.default_rng(seed)
    img = (120 + 30 * rng.random((96, 760))).astype(np.uint8)
    geo = _Geometry(img, np.ones(img.shape, dtype=bool), 0.2e-3, SegmentSettings(), "x")
    smoothed = ndi.gaussian_filter(geo.work, max(0.5, 0.5 * geo.rw))
    model = QuadraticModel((row, rng.uniform(-0.05, 0.05), rng.uniform(-5e-5, 5e-5)))
    path = _path(geo, model, 20.0, 740.0)
    with kernels(compiled):
        got = background(geo, smoothed, path, sign, 3.0, 130.0, 2.0)
        want = reference_background(geo, smoothed, path, sign, 3.0, 130.0, 2.0)
    assert got == want
