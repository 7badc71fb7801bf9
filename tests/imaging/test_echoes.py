"""Candidate echoes (needlebend.imaging.echoes) equal the plain numpy / scikit-image computation.

``_candidates`` finds its local maxima without scikit-image's KD-tree, takes every percentile in one call and
climbs the column profiles on Python floats. Oracles: scikit-image's ``peak_local_max`` itself, and the
previous implementation of ``_candidates`` kept here as ``_candidates_reference`` (the same candidates, bit for
bit, on many frames and windows: plain speckle, boundaries, calcifications, dropouts, faint and saturated
needles, windows at the image edges, flat windows), with the numpy expressions and with the compiled loops of
``needlebend.imaging.echo_kernel`` (``compiled`` True).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage as ndi
from skimage.exposure import rescale_intensity
from skimage.feature import peak_local_max

from needlebend.imaging.echo_kernel import forced
from needlebend.imaging.echoes import _candidates, _local_maxima, _patch, _tail, _template_box
from needlebend.imaging.synthetic import Boundary, Calcification, TransverseScene, transverse_sequence
from needlebend.imaging.transverse import TrackerSettings


def _stretch_reference(roi, saturate):
    lo, hi = np.percentile(roi, [100 * saturate, 100 * (1 - saturate)])
    if hi <= lo:
        return np.zeros(roi.shape, dtype=np.float32)
    return rescale_intensity(roi, in_range=(float(lo), float(hi)), out_range=(0.0, 1.0)).astype(np.float32)


def _candidates_reference(frame, window, r_px, settings, box, max_candidates=8):
    """The implementation before the small-window rewrite (numpy and scikit-image's peak_local_max)."""
    c0, r0, c1, r1 = window
    roi = frame[r0:r1, c0:c1].astype(np.float32)
    if roi.shape[0] < 3 or roi.shape[1] < 3:
        return []
    q25, med, q75 = np.percentile(roi, [25, 50, 75])
    spread = max(float(q75 - q25), 1e-6 * max(float(np.abs(roi).max()), 1.0), 1e-12)
    s = _stretch_reference(roi, settings.saturate)
    box_w = max(1, int(round(0.6 * r_px[0])))
    box_h = max(1, int(round(0.25 * r_px[1])))
    sm = ndi.uniform_filter(s, (2 * box_h + 1, 2 * box_w + 1), mode="nearest")
    peaks = peak_local_max(sm, min_distance=max(1, int(round(0.5 * min(r_px)))), threshold_abs=0.5 * settings.threshold,
                           num_peaks=3 * max_candidates, exclude_border=False)
    if len(peaks) == 0:
        return []
    smax = ndi.maximum_filter(s, (2 * box_h + 1, 2 * box_w + 1), mode="nearest")
    peaks = peaks[smax[peaks[:, 0], peaks[:, 1]] >= settings.threshold][:max_candidates]
    if len(peaks) == 0:
        return []
    rm = ndi.uniform_filter(roi, (2 * box_h + 1, 2 * box_w + 1), mode="nearest")
    half_col = max(1, int(round(0.2 * r_px[0])))
    half_lat = max(1, int(round(r_px[0])))
    band = max(1.5, 0.25 * r_px[1])
    search = max(2, int(round(0.3 * r_px[1])))
    n_rows, n_cols = roi.shape
    out = []
    for py, px in peaks:
        ca, cb = max(px - half_col, 0), min(px + half_col + 1, n_cols)
        ra, rb = max(py - search, 0), min(py + search + 1, n_rows)
        profile = roi[:, ca:cb].mean(axis=1)
        bright = s[:, ca:cb].mean(axis=1) >= settings.threshold
        i = ra + int(np.argmax(profile[ra:rb]))
        top = i
        while top > 0 and bright[top - 1]:
            top -= 1
        i = top
        while i + 1 < n_rows and profile[i + 1] >= profile[i]:
            i += 1
        flat = i
        while flat > top and profile[flat - 1] == profile[i]:
            flat -= 1
        y_peak = float(i)
        if flat < i:
            y_peak = flat + 0.5 * min(i - flat, 2)
        elif 0 < i < n_rows - 1:
            a, b, c = float(profile[i - 1]), float(profile[i]), float(profile[i + 1])
            den = a - 2 * b + c
            if den < 0:
                y_peak = i + 0.5 * (a - c) / den
        ya, yb = max(int(math.floor(y_peak - band)), 0), min(int(math.ceil(y_peak + band)) + 1, n_rows)
        xa, xb = max(px - half_lat, 0), min(px + half_lat + 1, n_cols)
        patch = s[ya:yb, xa:xb]
        wts = np.where(patch >= settings.threshold, patch - settings.threshold + 1e-3, 0.0)
        tot = float(wts.sum())
        x_local = float(np.sum(wts.sum(axis=0) * np.arange(xa, xb)) / tot) if tot > 0 else float(px)
        contrast = (float(rm[py, px]) - float(med)) / spread
        x, y = c0 + x_local, r0 + y_peak
        out.append((x, y, contrast, _tail(frame, x, y, r_px, med, spread), _patch(frame, x, y, box)))
    return out


def _same(got, want):
    assert len(got) == len(want)
    for c, (x, y, contrast, tail, patch) in zip(got, want):
        assert (c.x, c.y, c.contrast, c.tail) == (x, y, contrast, tail)
        assert (c.patch is None) == (patch is None)
        if patch is not None:
            assert c.patch.dtype == patch.dtype and np.array_equal(c.patch, patch)


def _frames(seed, n, **scene):
    rng = np.random.default_rng(seed)
    sc = TransverseScene(shape_px=(96, 128), pixel_spacing_m=0.1e-3, **scene)
    centres = np.column_stack([np.linspace(2e-3, 10e-3, n), np.full(n, 3e-3) + rng.normal(0, 1e-3, n)])
    visible = rng.choice([0.0, 0.3, 1.0], size=n, p=[0.2, 0.2, 0.6])
    return transverse_sequence(sc, centres, rng=rng, visible=visible).frames


SCENES = [
    {},
    {"boundaries": (Boundary(5e-3, 0.05, 12.0),)},
    {"calcifications": (Calcification(6e-3, 4e-3),), "needle_contrast_db": 30.0},
    {"needle_contrast_db": 40.0},  # saturated tops
]


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("k", range(len(SCENES)))
def test_candidates_equal_the_reference_on_rendered_frames(k, compiled):
    rng = np.random.default_rng(100 + k)
    frames = _frames(k, 12, **SCENES[k])
    st = TrackerSettings()
    n_cands = 0
    for frame in frames:
        for _ in range(6):
            r_px = rng.uniform(3.0, 9.0, size=2)
            box = _template_box(r_px)
            c0, r0 = int(rng.integers(-20, 100)), int(rng.integers(-20, 70))
            w, h = int(rng.integers(3, 70)), int(rng.integers(3, 70))
            window = (max(c0, 0), max(r0, 0), min(c0 + w, 128), min(r0 + h, 96))
            want = _candidates_reference(frame, window, r_px, st, box)
            with forced(compiled):
                got = _candidates(frame, window, r_px, st, box)
            _same(got, want)
            n_cands += len(want)
    assert n_cands > 50  # the windows do hold echoes


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), levels=st.sampled_from([2, 3, 8, 256]), saturate=st.sampled_from([0.0, 0.01, 0.2]),
       threshold=st.sampled_from([0.3, 0.75, 0.95]), r=st.floats(1.0, 10.0), as_float=st.booleans(),
       compiled=st.booleans())
def test_candidates_equal_the_reference_on_random_windows(seed, levels, saturate, threshold, r, as_float, compiled):
    """Quantised noise (ties, plateaus, flat windows), float or uint8 frames, any settings."""
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, levels, size=(40, 50)).astype(np.float64 if as_float else np.uint8)
    if as_float:
        frame = frame * 0.37 - 1.0
    st_ = TrackerSettings(saturate=saturate, threshold=threshold)
    r_px = np.array([r, r * rng.uniform(0.5, 2.0)])
    box = _template_box(r_px)
    window = (int(rng.integers(0, 10)), int(rng.integers(0, 10)), int(rng.integers(30, 51)), int(rng.integers(25, 41)))
    with forced(compiled):
        got = _candidates(frame, window, r_px, st_, box)
    _same(got, _candidates_reference(frame, window, r_px, st_, box))


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), levels=st.sampled_from([1, 2, 4, 1000]), min_distance=st.integers(1, 6),
       num_peaks=st.integers(1, 30), threshold=st.sampled_from([-1.0, 0.2, 0.5]),
       shape=st.tuples(st.integers(1, 40), st.integers(1, 40)))
def test_local_maxima_are_scikit_images(seed, levels, min_distance, num_peaks, threshold, shape):
    rng = np.random.default_rng(seed)
    img = ndi.uniform_filter((rng.integers(0, levels, size=shape) / max(levels - 1, 1)).astype(np.float32), 3)
    want = peak_local_max(img, min_distance=min_distance, threshold_abs=threshold, num_peaks=num_peaks, exclude_border=False)
    got = _local_maxima(img, min_distance, threshold, num_peaks)
    assert got.shape == want.reshape(-1, 2).shape and np.array_equal(got, want.reshape(-1, 2))
