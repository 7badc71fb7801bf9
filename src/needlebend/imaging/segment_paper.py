r"""The papers' candidate pixels (Lehmann et al. §III, Figs. 4–5; Rossa et al. §V-A), kept as a baseline.

``segment(..., method="paper")``. Steps, one function each:

1. :func:`enhance` -- imadjust-like stretch (1st–99th percentile to [0, 1],
   :func:`skimage.exposure.rescale_intensity`).
2. the Wiener filter (:func:`wiener`, equal to :func:`scipy.signal.wiener`, 5x5)
   and :func:`skimage.filters.sobel`; for a dark needle (camera) the filtered
   image is inverted so that the needle is bright in both polarities.
3. :func:`candidate_points` -- the needle's contour "filled" (Lehmann et al.):
   Sobel edges above a threshold, closed over the needle's width, holes
   filled, kept where brighter than the local background, pieces shorter than
   ``min_extent_m`` dropped; each column's runs of such pixels give one point,
   their centre (runs wider than ``max_width_m`` are blobs or walls across the
   column and are dropped).
4. :func:`.needle_fit.fit_needle` without a judge (a curve whose inliers reach
   both image borders is a wall; with a known entry the first curve through
   it is the needle); ``polarity="auto"`` searches the polarity with more
   candidate weight first and bounds the other's search by its needle.
5. The tip without an inserted length: :func:`intensity_tip`, the first point
   after which the intensity profile along the curve stays below half-way
   between the needle's level and the background's for two needle widths.

A curve whose inliers' mean contrast stands less than ``MIN_SNR`` times the
image's contrast noise out is noise, not a needle.

On real B-mode frames the Sobel edges are those of the scan region's border,
walls and bottom line first, which is why ``method="ridge"`` is the default.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage as ndi
from skimage.exposure import rescale_intensity
from skimage.filters import sobel, threshold_otsu

from .needle_fit import QuadraticModel, arc_table, fit_needle

__all__ = ["enhance", "wiener", "candidate_points", "intensity_tip", "paper_curve", "MIN_SNR"]

#: Mean contrast of the needle's inliers over the image's contrast noise below
#: which the "needle" is taken for noise.
MIN_SNR = 2.0


# ------------------------------------------------------------------ steps
def enhance(image: np.ndarray) -> np.ndarray:
    """Step 1: imadjust-like stretch, the 1st–99th percentiles to [0, 1] (float32)."""
    img = np.asarray(image)
    lo, hi = np.percentile(img, [1.0, 99.0])
    if hi <= lo:
        raise ValueError("image is flat (no contrast): no needle to segment")
    out = rescale_intensity(img.astype(np.float32), in_range=(float(lo), float(hi)), out_range=(0.0, 1.0))
    return out.astype(np.float32, copy=False)


def wiener(image: np.ndarray, size: int) -> np.ndarray:
    """Adaptive Wiener noise filter: the same result as :func:`scipy.signal.wiener`.

    Local mean μ and variance σ² over a ``size`` × ``size`` window (zero
    padding at the border, as scipy's 'same' correlation), noise power ν the
    mean of σ²; the output is μ + (1 − ν/σ²)(x − μ) where σ² ≥ ν, else μ.
    scipy computes the window sums with a general N-D correlation (FFT for
    this size); a separable box filter gives the same numbers (the tests check
    agreement to 1e-12 in float64) in about a third of the time. A float32
    image is filtered in float32 (within 2e-6 of float64 on [0, 1] images),
    any other in float64; the result has that dtype.
    """
    x = np.asarray(image)
    x = x.astype(np.float32 if x.dtype == np.float32 else np.float64, copy=False)
    mean = ndi.uniform_filter(x, size, mode="constant", cval=0.0)
    var = ndi.uniform_filter(x * x, size, mode="constant", cval=0.0)
    var -= mean * mean
    noise = x.dtype.type(np.mean(var, dtype=np.float64))
    # gain 1 - ν/σ² where σ² ≥ ν, else 0 (the output is then μ); a zero noise power leaves x as it is
    np.maximum(var, noise, out=var)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(var > 0, 1.0 - noise / var, 1.0).astype(x.dtype, copy=False)
    out = x - mean
    out *= gain
    out += mean
    return out


def candidate_points(
    filtered: np.ndarray,
    edges: np.ndarray,
    radius_px: float,
    max_width_px: float,
    edge_percentile: float,
    min_extent_px: float,
):
    """Step 3: one point per column run of the filled needle contour.

    Edge pixels (Sobel above the larger of its Otsu threshold and the
    ``edge_percentile``) are closed over the needle's radius and the holes of
    the closed contour filled (Lehmann et al.'s "contour filled"); pixels
    brighter than the local mean (a box of 8 radii) are kept, and connected
    pieces shorter than ``min_extent_px`` along the rows (speckle, small
    echoes) are dropped.

    Returns (u, v, weight, noise): column, run centre row (intensity-weighted),
    the run's mean contrast over the local mean (used to score curves and
    polarities), and the image's contrast noise (1.4826 x its median absolute
    value), against which a needle must stand out.
    """
    filled = _filled_contour(edges, radius_px, edge_percentile)
    contrast = _local_contrast(filtered, radius_px)
    return _candidates(filled, contrast, max_width_px, min_extent_px)


def _filled_contour(edges: np.ndarray, radius_px: float, edge_percentile: float) -> np.ndarray:
    """Edge pixels above threshold, closed over the needle radius, holes filled (polarity-free)."""
    sample = edges[::2, ::2]  # thresholds are statistics: a quarter of the pixels is plenty
    thr = max(float(threshold_otsu(sample)), float(np.percentile(sample, edge_percentile)))
    edge = edges > thr
    k = int(math.ceil(radius_px)) | 1  # closing (square, separable) joins the contour's pieces
    closed = ndi.minimum_filter(ndi.maximum_filter(edge.view(np.uint8), k), k).astype(bool)
    return _fill_holes(closed)


def _local_contrast(filtered: np.ndarray, radius_px: float) -> np.ndarray:
    """Intensity over the local mean (a box of 8 needle radii); negate it for the other polarity."""
    size = max(3, int(round(8 * radius_px)) | 1)
    return filtered - ndi.uniform_filter(filtered, size)


def _contrast_noise(contrast: np.ndarray) -> float:
    """The image's contrast noise: 1.4826 x the median absolute contrast (same for both polarities)."""
    return 1.4826 * float(np.median(np.abs(contrast[::2, ::2])))


def _candidates(filled: np.ndarray, contrast: np.ndarray, max_width_px: float, min_extent_px: float, noise=None):
    """Step 3 from the filled contour and the contrast: see :func:`candidate_points`."""
    if noise is None:
        noise = _contrast_noise(contrast)
    mask = filled & (contrast > 0)
    # runs along each column: in the transposed mask, padded with False at each column's
    # ends, a run is a stretch of consecutive flat indices (ordered by column, then row)
    n_rows, n_cols = mask.shape
    stride = n_rows + 2
    mt = np.zeros((n_cols, stride), dtype=bool)
    mt[:, 1:-1] = mask.T
    idx = np.flatnonzero(mt)
    if idx.size == 0:
        return np.empty(0), np.empty(0), np.empty(0), noise
    first = np.r_[0, np.flatnonzero(np.diff(idx) != 1) + 1]
    width = np.diff(np.r_[first, idx.size])
    col_all, row_all = idx // stride, idx % stride - 1
    # a run lies inside one 8-connected piece of the mask: drop the runs of pieces whose
    # extent along the rows is short (speckle, small echoes)
    labels, n = ndi.label(mask, structure=np.ones((3, 3), dtype=bool))
    piece = labels[row_all[first], col_all[first]]
    col = col_all[first]
    lo = np.full(n + 1, n_cols)
    hi = np.full(n + 1, -1)
    np.minimum.at(lo, piece, col)
    np.maximum.at(hi, piece, col)
    long_piece = (hi - lo + 1) >= min_extent_px
    vals = np.maximum(contrast[row_all, col_all], 0.0).astype(np.float64)
    m0 = np.add.reduceat(vals, first)
    m1 = np.add.reduceat(vals * row_all, first)
    keep = (width <= max_width_px) & long_piece[piece]
    first, width, m0, m1 = first[keep], width[keep], m0[keep], m1[keep]
    if first.size == 0:
        return np.empty(0), np.empty(0), np.empty(0), noise
    top = row_all[first].astype(float)
    centre = np.where(m0 > 0, m1 / np.where(m0 > 0, m0, 1.0), top + 0.5 * (width - 1))
    return col_all[first].astype(float), centre, m0 / width, noise


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    """``mask`` with its holes filled: background pieces that do not touch the border.

    Same result as :func:`scipy.ndimage.binary_fill_holes` (4-connected
    background), by one labelling instead of iterated erosions.
    """
    labels, n = ndi.label(~mask)
    if n == 0:
        return mask.copy()
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    outside = np.zeros(n + 1, dtype=bool)
    outside[border] = True
    outside[0] = False
    return mask | ~outside[labels] & (labels > 0)


def intensity_tip(filtered, model: QuadraticModel, u_entry, direction, radius_px, axis, inlier_span) -> float | None:
    """The ``u`` where the needle's intensity along the curve ends (module docstring, step 5)."""
    extent = filtered.shape[1] if axis == "x" else filtered.shape[0]
    u_end = (extent - 1) if direction > 0 else 0.0
    uu, s = arc_table(model, u_entry, u_end)
    if s[-1] < 4:
        return None
    grid = np.arange(0.0, s[-1], 0.5)
    ug = np.interp(grid, s, uu)
    vg = model(ug)
    slope = model.slope(ug)
    norm = np.sqrt(1 + slope**2)
    nu, nv = -slope / norm, 1.0 / norm  # unit normal in (u, v)
    half = max(0.5, 0.5 * radius_px)

    def sample(offset):
        pu, pv = ug + offset * nu, vg + offset * nv
        coords = (pv, pu) if axis == "x" else (pu, pv)
        return ndi.map_coordinates(filtered, coords, order=1, mode="nearest")

    profile = np.mean([sample(o) for o in np.linspace(-half, half, 3)], axis=0)
    bg = np.median(np.concatenate([sample(6 * radius_px), sample(-6 * radius_px)]))
    lo, hi = inlier_span
    near = (ug >= lo) & (ug <= hi) if direction > 0 else (ug <= hi) & (ug >= lo)
    first = np.flatnonzero(near)
    if first.size < 4:
        return None
    level = float(np.median(profile[first[: max(4, first.size // 2)]]))
    thr = 0.5 * (level + float(bg))
    if level <= bg:
        return None
    below = profile < thr
    run = max(4, int(math.ceil(2 * (2 * radius_px) / 0.5)))  # two needle widths, in 0.5 px steps
    start = int(first[0])
    for i in range(start + 1, len(grid)):
        if below[i] and np.all(below[i : i + run]):
            a, b = profile[i - 1], profile[i]
            frac = (a - thr) / (a - b) if a != b else 0.0
            return float(np.interp(grid[i - 1] + frac * 0.5, s, uu))
    return None



def paper_curve(img: np.ndarray, h: float, axis: str, entry_uv, polarity: str, settings):
    """Steps 1–4 on ``img`` (already cropped): (curve, polarity, work image in (u, v) order, snr, noise).

    Raises ValueError (the first reason) when no polarity gives a needle.
    """
    enhanced = enhance(img)
    filtered = wiener(enhanced, settings.wiener_size)  # float32, as the enhanced image
    edges = sobel(filtered)  # |sobel| is the same for both polarities (wiener(1 - x) = 1 - wiener(x))
    if axis == "y":
        filtered, edges = filtered.T, edges.T
    radius_px = settings.needle_radius_m / h
    extent = filtered.shape[1]
    tries = ("dark", "bright") if polarity == "auto" else (polarity,)
    best, errors = None, []
    # the filled contour and |contrast| do not depend on the polarity: compute them once
    filled = _filled_contour(edges, radius_px, settings.edge_percentile)
    contrast = _local_contrast(filtered, radius_px)
    noise = _contrast_noise(contrast)
    candidates = {
        pol: _candidates(filled, -contrast if pol == "dark" else contrast, settings.max_width_m / h, settings.min_extent_m / h, noise)
        for pol in tries
    }
    # with auto, the polarity with more candidate weight first: a needle found there bounds the
    # other polarity's search (a curve scores the weight of its points, so it cannot beat a
    # needle that scores more than all of its own candidates together)
    for pol in sorted(tries, key=lambda p: -float(candidates[p][2].sum())):
        work = 1.0 - filtered if pol == "dark" else filtered
        u, v, w, noise = candidates[pol]
        if u.size < settings.min_inliers:
            errors.append("no needle found: too few candidate pixels (check polarity and the image)")
            continue
        floor = best[0].score if best is not None else 0.0
        if float(w.sum()) <= floor:
            continue
        try:
            curve = fit_needle(u, v, w, extent, settings, entry_uv, radius_px, min_score=floor)
        except ValueError as exc:
            errors.append(str(exc))
            continue
        snr = curve.score / curve.inliers.size / max(noise, 1e-12)
        if snr < MIN_SNR:
            errors.append(f"no needle found: the best curve stands only {snr:.1f} noise levels out (needs {MIN_SNR:g})")
            continue
        if best is None or curve.score > best[0].score:
            best = (curve, pol, work, snr)
    if best is None:
        raise ValueError(errors[0])
    return best
