"""Candidate echoes of a needle's cross-section in one transverse search window.

The detection step of :mod:`needlebend.imaging.transverse` (its module
docstring, steps 1-2; Rossa et al. §V-A, Fig. 8(b)): the paper's imadjust-like
stretch and threshold in the window, then one candidate per bright echo with
its depth at the top of the reverberation tail, its contrast, its tail and a
template-sized patch around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi
from skimage.exposure import rescale_intensity

from . import echo_kernel as _echo_kernel


def _stretch(roi: np.ndarray, saturate: float) -> np.ndarray:
    """imadjust-like stretch: the ``saturate`` tails clipped, mapped to [0, 1]."""
    lo, hi = np.percentile(roi, [100 * saturate, 100 * (1 - saturate)])
    if hi <= lo:
        return np.zeros(roi.shape, dtype=np.float32)
    return rescale_intensity(roi, in_range=(float(lo), float(hi)), out_range=(0.0, 1.0)).astype(np.float32)


# ---------------------------------------------------------------- detection
@dataclass(frozen=True)
class _Candidate:
    x: float  # px, top echo (lateral centroid)
    y: float  # px, top echo depth (not yet + radius)
    contrast: float  # (echo grey - ROI median) / ROI IQR
    tail: float  # (grey 1.5-4 radii below the echo - ROI median) / ROI IQR
    patch: np.ndarray | None  # template-sized patch around the echo


def _template_box(r_px: np.ndarray) -> tuple[int, int, int]:
    """Template half-width, rows above and rows below the top echo, px."""
    return int(max(2, round(2 * r_px[0]))), int(max(2, round(2 * r_px[1]))), int(max(4, round(6 * r_px[1])))


def _patch(frame: np.ndarray, x: float, y: float, box) -> np.ndarray | None:
    hw, up, down = box
    cx, cy = int(round(x)), int(round(y))
    r0, r1, c0, c1 = cy - up, cy + down + 1, cx - hw, cx + hw + 1
    if r0 < 0 or c0 < 0 or r1 > frame.shape[0] or c1 > frame.shape[1]:
        return None
    return frame[r0:r1, c0:c1].astype(np.float32)


def _tail(frame, x: float, y: float, r_px, med: float, spread: float, box_sum=None) -> float:
    """Contrast of the region 1.5–4 radii below an echo (the comet tail; a shadow is negative).

    ``box_sum(frame, ya, yb, xa, xb)``, when given, is the exact integer sum of an integer frame's box: its mean is
    then the same float as numpy's.
    """
    hw = max(1, int(round(0.6 * r_px[0])))
    ya, yb = int(round(y + 1.5 * r_px[1])), int(round(y + 4 * r_px[1])) + 1
    xa, xb = int(round(x)) - hw, int(round(x)) + hw + 1
    ya, yb = max(ya, 0), min(yb, frame.shape[0])
    xa, xb = max(xa, 0), min(xb, frame.shape[1])
    if ya >= yb or xa >= xb:
        return 0.0
    if box_sum is not None:
        return (float(box_sum(frame, ya, yb, xa, xb)) / ((yb - ya) * (xb - xa)) - med) / spread
    return (float(frame[ya:yb, xa:xb].mean()) - med) / spread


def _ncc(a: np.ndarray | None, b: np.ndarray | None) -> float:
    """Normalised cross-correlation of two equal patches (0 if either is missing or flat)."""
    if a is None or b is None or a.shape != b.shape:
        return 0.0
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(float(np.sum(a * a)) * float(np.sum(b * b)))
    return float(np.sum(a * b) / den) if den > 0 else 0.0


def _local_maxima(img: np.ndarray, min_distance: int, threshold: float, num_peaks: int) -> np.ndarray:
    """(k, 2) row, column of the brightest local maxima of ``img``, at least ``min_distance`` apart.

    What :func:`skimage.feature.peak_local_max` returns with these arguments
    and ``exclude_border=False``, without its KD-tree: pixels equal to the
    maximum over their (2 ``min_distance`` + 1)² box (edges repeated) and
    above ``threshold``, brightest first (ties in raster order), each kept
    unless a brighter kept one lies within Chebyshev distance
    < ``min_distance``, at most ``num_peaks`` of them. The windows hold a few
    dozen maxima, so the greedy spacing is a loop over the kept ones
    (tests/imaging/test_echoes.py compares with scikit-image).
    """
    if img.size == 1:  # a single pixel is a peak above the threshold
        peak = img > threshold
    else:
        peak = img == ndi.maximum_filter(img, size=2 * min_distance + 1, mode="nearest")
        if peak.all():  # a flat image has no peak
            return np.empty((0, 2), dtype=np.intp)
        peak &= img > threshold
    rows, cols = np.nonzero(peak)
    order = np.argsort(-img[rows, cols], kind="stable")
    rows, cols = rows[order], cols[order]
    if min_distance <= 1:
        keep = np.arange(min(rows.size, num_peaks))
    else:
        rejected = np.zeros(rows.size, dtype=bool)
        kept = []
        for i in range(rows.size):
            if rejected[i]:
                continue
            kept.append(i)
            if len(kept) >= num_peaks:
                break
            rejected |= np.maximum(np.abs(rows - rows[i]), np.abs(cols - cols[i])) < min_distance
        keep = np.asarray(kept, dtype=np.intp)
    return np.column_stack([rows[keep], cols[keep]])


def _candidates(frame, window, r_px, settings, box, max_candidates: int = 8) -> list[_Candidate]:
    """The paper's stretch and threshold in the window, then one candidate per bright echo.

    ``settings`` is a :class:`~needlebend.imaging.transverse.TrackerSettings`
    (``saturate``, ``threshold``).

    Candidate echoes are the local maxima of the stretched window smoothed
    over an echo-sized box (about 1.2 x 0.5 needle radii) whose box holds
    candidate pixels (stretched value >= threshold), at most
    ``max_candidates`` of them, brightest first. For each:
    the depth is the maximum of the column profile through it (parabola
    through three samples); the lateral position is the centroid of the
    candidate pixels (stretched value >= threshold) in the echo's rows within
    one radius -- the paper's average, restricted to one echo.

    (Written for small windows: one percentile call for the stretch and the
    spread, the local maxima without a KD-tree, the profiles' climbs on
    Python floats; the same numbers as the plain numpy/scikit-image version
    kept in tests/imaging/test_echoes.py.)
    """
    c0, r0, c1, r1 = window
    roi = frame[r0:r1, c0:c1].astype(np.float32)
    if roi.shape[0] < 3 or roi.shape[1] < 3:
        return []
    sat = settings.saturate
    compiled = _echo_kernel.compiled()
    fast_u8 = compiled and frame.dtype == np.uint8
    if fast_u8:
        q = np.empty(5)
        rows, cols = slice(r0, r1).indices(frame.shape[0])[:2], slice(c0, c1).indices(frame.shape[1])[:2]  # roi's
        top = _echo_kernel.percentiles_u8(frame, *rows, *cols, np.true_divide([100 * sat, 100 * (1 - sat), 25, 50, 75], 100), q)
        lo, hi, q25, med, q75 = q
        spread = max(float(q75 - q25), 1e-6 * max(float(top), 1.0), 1e-12)
    else:
        lo, hi, q25, med, q75 = np.percentile(roi, [100 * sat, 100 * (1 - sat), 25, 50, 75])
        spread = max(float(q75 - q25), 1e-6 * max(float(np.abs(roi).max()), 1.0), 1e-12)
    s = _stretched(roi, lo, hi)
    box_w = max(1, int(round(0.6 * r_px[0])))
    box_h = max(1, int(round(0.25 * r_px[1])))
    echo_box = (2 * box_h + 1, 2 * box_w + 1)
    sm = ndi.uniform_filter(s, echo_box, mode="nearest")
    # maxima of the smoothed window, kept where the echo box holds candidate pixels (>= threshold)
    thr = settings.threshold
    geometry = (max(1, int(round(0.2 * r_px[0]))), max(1, int(round(r_px[0]))), max(1.5, 0.25 * r_px[1]),
                max(2, int(round(0.3 * r_px[1]))))
    min_distance, n_peaks = max(1, int(round(0.5 * min(r_px)))), 3 * max_candidates
    if compiled and _echo_kernel.fits(geometry):
        found = np.empty((max_candidates, 2), dtype=np.int64)
        k = _echo_kernel.peaks(sm, s, min_distance, np.float32(0.5 * thr), n_peaks, box_h, box_w, np.float32(thr),
                               max_candidates, found)
        if k == 0:
            return []
        peaks = found[:k]
        at = np.empty((k, 2))
        _echo_kernel.echo_positions(roi, s, peaks, *geometry, np.float32(thr), at)
        positions = at.tolist()
    else:
        peaks = _local_maxima(sm, min_distance, 0.5 * thr, n_peaks)
        if len(peaks) == 0:
            return []
        smax = ndi.maximum_filter(s, echo_box, mode="nearest")
        peaks = peaks[smax[peaks[:, 0], peaks[:, 1]] >= thr][:max_candidates]
        if len(peaks) == 0:
            return []
        positions = [_echo_position(roi, s, py, px, thr, geometry) for py, px in peaks.tolist()]
    rm = ndi.uniform_filter(roi, echo_box, mode="nearest")
    out = []
    for (py, px), (x_local, y_peak) in zip(peaks.tolist(), positions):
        contrast = (float(rm[py, px]) - float(med)) / spread
        x, y = c0 + x_local, r0 + y_peak
        tail = _tail(frame, x, y, r_px, med, spread, _echo_kernel.box_sum_u8 if fast_u8 else None)
        out.append(_Candidate(x, y, contrast, tail, _patch(frame, x, y, box)))
    return out


def _stretched(roi: np.ndarray, lo, hi) -> np.ndarray:
    """:func:`_stretch` with its percentiles given: the same float32 operations as scikit-image's rescale."""
    if hi <= lo:
        return np.zeros(roi.shape, dtype=np.float32)
    lo, hi = float(lo), float(hi)
    s = np.clip(roi, lo, hi)
    s -= lo
    s /= hi - lo
    return s


def _echo_position(roi, s, py: int, px: int, thr: float, geometry) -> tuple[float, float]:
    """(lateral centroid, depth) of the echo at local maximum (py, px) of the window, px in the window."""
    half_col, half_lat, band, search = geometry
    n_rows, n_cols = roi.shape
    ca, cb = max(px - half_col, 0), min(px + half_col + 1, n_cols)
    ra, rb = max(py - search, 0), min(py + search + 1, n_rows)
    column = roi[:, ca:cb].mean(axis=1)
    bright = (s[:, ca:cb].mean(axis=1) >= thr).tolist()
    # climb the bright run above this echo to its top, then take the first maximum below that
    # top: the needle's surface, not a reverberation further down the tail
    i = ra + int(np.argmax(column[ra:rb]))
    profile = column.tolist()  # Python floats: the same comparisons and parabola, no numpy scalars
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
        # a saturated (flat) top: its upper part is the surface echo, the rest is tail
        y_peak = flat + 0.5 * min(i - flat, 2)
    elif 0 < i < n_rows - 1:
        a, b, c = profile[i - 1], profile[i], profile[i + 1]
        den = a - 2 * b + c
        if den < 0:
            y_peak = i + 0.5 * (a - c) / den
    ya, yb = max(int(math.floor(y_peak - band)), 0), min(int(math.ceil(y_peak + band)) + 1, n_rows)
    xa, xb = max(px - half_lat, 0), min(px + half_lat + 1, n_cols)
    patch = s[ya:yb, xa:xb]
    wts = np.where(patch >= thr, patch - thr + 1e-3, 0.0)
    tot = float(wts.sum())
    x_local = float(np.sum(wts.sum(axis=0) * np.arange(xa, xb)) / tot) if tot > 0 else float(px)
    return x_local, y_peak
