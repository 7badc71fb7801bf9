"""The ridge evidence: Sato's measure (against skimage), and a thin line beats a wide band and a step edge."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage as ndi
from skimage.filters import sato

from needlebend.imaging.ridge import needle_sigmas, reduce, ridge_points, ridge_strength, work_scale


def scene_with_line_band_and_edge(rng, line_contrast=0.25):
    """Rows: a thin bright line (width 4 px), a wide bright band (40 px) of twice its contrast, a step edge of four times."""
    rows, cols = 240, 200
    img = 0.3 + 0.05 * rng.standard_normal((rows, cols))
    img[58:62, :] += line_contrast
    img[110:150, :] += 2 * line_contrast
    img[190:, :] += 4 * line_contrast
    return ndi.gaussian_filter(img, 0.7).astype(np.float32)


def test_sato_measure_matches_skimage():
    """Same measure as skimage.filters.sato (which uses Gaussian-derivative kernels): within a few per cent."""
    rng = np.random.default_rng(0)
    img = ndi.gaussian_filter(rng.random((120, 160)), 2.0).astype(np.float32)
    for pol in ("bright", "dark"):
        ours = ridge_strength(img, (1.5, 2.5), (pol,))[pol][0]
        ref = sato(img, sigmas=(1.5, 2.5), black_ridges=(pol == "dark"), mode="reflect")
        inner = (slice(10, -10), slice(10, -10))
        a, b = ours[inner].ravel(), ref[inner].ravel()
        assert np.corrcoef(a, b)[0, 1] > 0.98
        assert np.median(a[b > np.percentile(b, 90)] / b[b > np.percentile(b, 90)]) == pytest.approx(1.0, abs=0.1)


def test_normal_is_across_the_line():
    img = np.zeros((64, 64), dtype=np.float32)
    rr, cc = np.mgrid[0:64, 0:64]
    d = (cc - 32) * np.cos(np.radians(30)) - (rr - 32) * np.sin(np.radians(30))  # distance from a line at 30 deg
    img += np.exp(-0.5 * (d / 1.5) ** 2).astype(np.float32)
    _, nr, nc = ridge_strength(img, (1.5,), ("bright",))["bright"]
    n = np.array([nr[32, 32], nc[32, 32]])
    expected = np.array([-np.sin(np.radians(30)), np.cos(np.radians(30))])
    assert abs(abs(n @ expected) - 1.0) < 1e-3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_thin_line_beats_wide_band_and_step_edge(seed):
    img = scene_with_line_band_and_edge(np.random.default_rng(seed))
    pts = ridge_points(img, 2.0, "bright", min_evidence=1.0)
    rows = pts.rows
    line = np.abs(rows - 59.5) <= 2
    band = (rows >= 106) & (rows <= 154)
    edge = (rows >= 184) & (rows <= 196)
    assert line.sum() > 0.9 * img.shape[1]  # the line is found along its whole length
    ev_line = np.median(pts.evidence[line])
    # the band's and the edge's ridges (their noise, the band's borders, the edge) stand far less out than the line
    for other in (band, edge):
        if other.any():
            assert np.percentile(pts.evidence[other], 99) < 0.5 * ev_line


def test_dark_line_in_dark_polarity():
    img = 1.0 - scene_with_line_band_and_edge(np.random.default_rng(3))
    pts = ridge_points(img, 2.0, "dark", min_evidence=3.0)
    inner = (pts.rows > 4) & (pts.rows < img.shape[0] - 5)
    on = inner & (np.abs(pts.rows - 59.5) <= 3)
    assert on.sum() > 0.9 * img.shape[1]
    strong = inner & (pts.evidence > 0.5 * np.median(pts.evidence[on]))
    assert np.all(np.abs(pts.rows[strong] - 59.5) <= 3)


def test_work_scale_and_sigmas():
    assert work_scale(1.0) == 1 and work_scale(3.2) == 2 and work_scale(5.3) == 3 and work_scale(50) == 4
    assert needle_sigmas(1.76) == (1.056, 1.76, 2.816)
    assert needle_sigmas(0.5) == (1.0,)
    a = np.arange(36, dtype=float).reshape(6, 6)
    np.testing.assert_allclose(reduce(a, 3), [[7.0, 10.0], [25.0, 28.0]])
