"""The generators' shortcuts give what the plain computation gives (needlebend.imaging.synthetic).

The band coverage queries only pixels within reach of the polyline; a transverse scene's shared fields are
computed once and a frame is assembled in place. Oracles: a brute-force coverage over every pixel, the fields
computed afresh, and the transverse model term by term on whole images (the same frames, bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from needlebend.imaging.synthetic_longitudinal import _band_coverage
from needlebend.imaging.synthetic import (Boundary, Calcification, TransverseScene, _clutter_field,
                                          _scene_constants, _speckle_rms, transverse_frame)


def _coverage_brute(shape, points, half_width, flat_end=True):
    """Every pixel against every polyline point (nearest point first in index order, as a KD-tree breaks no ties here)."""
    rows, cols = shape
    gy, gx = np.mgrid[0:rows, 0:cols]
    pix = np.column_stack([gx.ravel(), gy.ravel()]).astype(float)
    d2 = ((pix[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
    idx = np.argmin(d2, axis=1)
    dist = np.sqrt(d2[np.arange(len(pix)), idx])
    cover = np.clip(half_width + 0.5 - dist, 0.0, 1.0)
    if flat_end:
        t = (points[-1] - points[-2]) / np.linalg.norm(points[-1] - points[-2])
        end = idx == len(points) - 1
        cover[end] *= np.clip(0.5 - (pix[end] - points[-1]) @ t, 0.0, 1.0)
        t0 = (points[1] - points[0]) / np.linalg.norm(points[1] - points[0])
        start = idx == 0
        cover[start] *= np.clip(0.5 + (pix[start] - points[0]) @ t0, 0.0, 1.0)
    return cover.reshape(shape)


@settings(max_examples=30, deadline=None)
@given(x0=st.floats(2.0, 30.0), y0=st.floats(2.0, 30.0), angle=st.floats(-3.0, 3.0), bend=st.floats(-0.05, 0.05),
       length=st.floats(3.0, 40.0), half_width=st.floats(0.5, 4.0), flat=st.booleans())
def test_band_coverage_matches_brute_force(x0, y0, angle, bend, length, half_width, flat):
    s = np.arange(0.0, length, 0.25)
    phi = angle + bend * s
    pts = np.column_stack([x0 + np.cumsum(np.cos(phi)) * 0.25, y0 + np.cumsum(np.sin(phi)) * 0.25])
    got = _band_coverage((40, 48), pts, half_width, flat_end=flat)
    want = _coverage_brute((40, 48), pts, half_width, flat_end=flat)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert got.max() > 0 or pts[:, 0].max() < -half_width  # the band is drawn


@pytest.mark.parametrize("clutter", [(), (Boundary(3e-3, 0.05, 12.0),)])
def test_scene_constants_are_the_fields_computed_afresh(clutter):
    scene = TransverseScene(shape_px=(64, 80), boundaries=clutter, calcifications=(Calcification(4e-3, 2e-3),),
                            attenuation_db_per_cm=1.5)
    field_, sqrt_echo, gain, rms = _scene_constants(scene)
    want_field, want_echo = _clutter_field(scene)
    np.testing.assert_array_equal(field_, want_field)
    np.testing.assert_array_equal(sqrt_echo, np.sqrt(want_echo))
    depth_cm = np.arange(64)[:, None] * scene.pixel_spacing_m * 100.0
    np.testing.assert_array_equal(gain, 10.0 ** (-1.5 * depth_cm / 20.0))
    assert rms == _speckle_rms(scene.psf_sigma_px)
    assert np.any(sqrt_echo < 1.0)  # the calcification's shadow is in it
    for a in (field_, sqrt_echo, gain):
        assert not a.flags.writeable  # shared between frames: nobody may change it
    a, _ = transverse_frame(scene, (4e-3, 1e-3), 5)
    b, _ = transverse_frame(scene, (4e-3, 1e-3), 5)
    np.testing.assert_array_equal(a, b)


def _frame_plain(scene, centre_m, rng, visible, scatterers):
    """The transverse model of the module docstring, term by term, each on the whole image (no shortcut)."""
    from scipy import ndimage as ndi

    from needlebend.imaging.synthetic import _db, _needle_echo_points, _normalised_reflector

    shape, sig = scene.shape_px, scene.psf_sigma_px

    def unit():
        re = rng.standard_normal(shape, dtype=np.float32)
        im = rng.standard_normal(shape, dtype=np.float32)
        return (re + 1j * im).astype(np.complex64) * np.float32(1.0 / np.sqrt(2.0))

    fresh = unit()
    rho = scene.speckle_correlation
    w = fresh if scatterers is None else rho * scatterers + math.sqrt(1.0 - rho * rho) * fresh
    clutter, echo = _clutter_field(scene)
    tissue = np.sqrt(echo) * w
    total = (ndi.gaussian_filter(tissue.real, sig) + 1j * ndi.gaussian_filter(tissue.imag, sig)) / _speckle_rms(sig) + clutter
    if visible > 0:
        xs, ys, ws, vis = _needle_echo_points(scene, centre_m, visible)
        total = total + _normalised_reflector(shape, xs, ys, ws, sig, vis * _db(scene.needle_contrast_db))
    env = np.abs(total + _db(scene.noise_floor_db) * unit())
    depth_cm = np.arange(shape[0])[:, None] * scene.pixel_spacing_m * 100.0
    db = 20.0 * np.log10(np.maximum(env * 10.0 ** (-scene.attenuation_db_per_cm * depth_cm / 20.0), 1e-12))
    return np.round(np.clip(db / scene.dynamic_range_db + scene.tissue_grey, 0.0, 1.0) * 255.0).astype(np.uint8), w


@pytest.mark.parametrize("kind", ["plain", "boundary", "calcification"])
def test_transverse_frames_are_the_plain_model_bit_for_bit(kind):
    clutter = {"plain": {}, "boundary": {"boundaries": (Boundary(6e-3, 0.05, 12.0),)},
               "calcification": {"calcifications": (Calcification(3e-3, 2e-3),)}}[kind]
    scene = TransverseScene(shape_px=(96, 128), **clutter)
    ra, rb = np.random.default_rng(8), np.random.default_rng(8)
    wa = wb = None
    for k, visible in enumerate([1.0, 0.0, 0.3, 1.0]):
        centre = (3e-3 + 4e-4 * k, 3e-3 - 1e-4 * k)
        a, wa = transverse_frame(scene, centre, ra, visible, wa)
        b, wb = _frame_plain(scene, centre, rb, visible, wb)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(wa, wb)
    assert a.std() > 5  # speckle, not a flat image
