"""Compiled loops of the transverse tracker's candidate search (:mod:`needlebend.imaging.echoes`).

Four kernels stand for the numpy calls of one search window:

* :func:`percentiles_u8` -- the window's five percentiles (stretch limits,
  quartiles) of a uint8 frame: the order statistics counted in a histogram
  (the values numpy's partition finds) and numpy's linear interpolation with
  its float32 and float64 steps; :func:`box_sum_u8` -- the integer sum of a
  uint8 box, exact, hence the same mean as numpy's float64 sum (the tail).
  Frames of other dtypes keep numpy's percentiles and means.
* :func:`peaks` -- :func:`~needlebend.imaging.echoes._local_maxima` of the
  smoothed window and the test that each maximum's echo box holds candidate
  pixels (the maximum filter of the stretched window, read at the maxima).
  Only comparisons: a box maximum does not depend on the order it is taken
  in, so the box is clipped to the window (scipy's ``mode="nearest"`` repeats
  edge pixels, which never changes a maximum) and computed only at the
  pixels above the threshold. A window all of one value has no peak (every
  pixel equals its box maximum only then).
* :func:`echo_positions` -- :func:`~needlebend.imaging.echoes._echo_position`
  of every candidate: the column means, the climb, the parabola and the
  centroid of the candidate pixels, with numpy's arithmetic: float32 sums of
  fewer than eight terms added in order (numpy's pairwise sum below its block
  of eight), the mean's division in float64 rounded to float32, float32
  comparisons with the threshold rounded to float32 (numpy 2 casts a Python
  float to the array's type), and the centroid's sums by numpy's pairwise
  summation (:func:`_pairwise`: eight accumulators, combined as numpy
  combines them). No fused multiply-adds or reassociation (numba without
  ``fastmath``), so the results equal numpy's bit for bit; where the sums
  would be longer than :func:`_pairwise` reproduces (:func:`fits`), numpy
  runs (tests/imaging/test_echo_kernel.py holds the two to each other).

They run once numba is loaded (:func:`needlebend.model.kernel.active`, or
:func:`forced`), numpy and scipy otherwise.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import kernel as _kernel
from ..model.kernel import jit

__all__ = ["compiled", "forced", "fits", "peaks", "echo_positions", "percentiles_u8", "box_sum_u8"]

#: numpy's time for one window's candidate search, s (the work told to the kernel switch).
_S_PER_WINDOW = 3e-4
#: Longest sum :func:`_pairwise` reproduces (numpy's block: above it numpy splits the sum in halves).
_BLOCK = 128

_switch = _kernel.Switch()
#: ``with forced(True):`` the compiled loops run (where numba is available), ``forced(False)`` numpy; for tests
#: and benchmarks that compare the two.
forced = _switch.forced


def compiled() -> bool:
    """Whether the compiled loops run for the next window (one window's work told to the kernel switch)."""
    return _switch(_S_PER_WINDOW)


def fits(geometry) -> bool:
    """Whether :func:`echo_positions`' sums stay within what it reproduces of numpy for this ``geometry``.

    ``geometry`` is ``_echo_position``'s (half column, half lateral width, band, search): the column means
    add at most 2 half column + 1 < 8 terms, the centroid at most (2 band + 3) rows x (2 half width + 1).
    """
    half_col, half_lat, band, _ = geometry
    width = 2 * half_lat + 1
    return 2 * half_col + 1 < 8 and (int(2 * band) + 3) * width <= _BLOCK


@jit
def _pairwise(a, n):
    """numpy's pairwise sum of ``a[:n]`` (n <= 128) in ``a``'s type: in order below 8, else 8 accumulators."""
    if n < 8:
        res = a[0] - a[0]  # zero of a's type
        for i in range(n):
            res += a[i]
        return res
    r = a[:8].copy()
    i = 8
    stop = n - n % 8
    while i < stop:
        for j in range(8):
            r[j] += a[i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[i]
        i += 1
    return res


@jit
def _box_max(img, r, c, hr, hc):
    rows, cols = img.shape
    m = img[r, c]
    for i in range(max(r - hr, 0), min(r + hr + 1, rows)):
        for j in range(max(c - hc, 0), min(c + hc + 1, cols)):
            if img[i, j] > m:
                m = img[i, j]
    return m


@jit
def _above_neighbours(img, r, c):
    """No pixel of the 3 x 3 box around (r, c) is brighter (the box maximum's cheap first test)."""
    rows, cols = img.shape
    v = img[r, c]
    for i in range(max(r - 1, 0), min(r + 2, rows)):
        for j in range(max(c - 1, 0), min(c + 2, cols)):
            if img[i, j] > v:
                return False
    return True


@jit
def peaks(sm, s, min_distance, threshold, num_peaks, box_h, box_w, thr, max_candidates, out):
    """The candidates' local maxima of ``sm`` (float32) into ``out`` ((k, 2) int64 rows, columns); returns k.

    ``_local_maxima(sm, min_distance, threshold, num_peaks)`` kept where the
    (2 ``box_h`` + 1) x (2 ``box_w`` + 1) maximum of ``s`` is at least ``thr``,
    at most ``max_candidates`` of them; ``threshold`` and ``thr`` are float32.
    """
    rows, cols = sm.shape
    n = rows * cols
    flat = sm.ravel()
    if n > 1:
        same = True
        for k in range(1, n):
            if flat[k] != flat[0]:
                same = False
                break
        if same:
            return 0
    pr = np.empty(n, dtype=np.int64)
    pc = np.empty(n, dtype=np.int64)
    pv = np.empty(n, dtype=np.float32)
    m = 0
    for i in range(rows):
        for j in range(cols):
            v = sm[i, j]
            if v > threshold and (n == 1 or (_above_neighbours(sm, i, j) and v == _box_max(sm, i, j, min_distance,
                                                                                         min_distance))):
                # insertion keeps equal values in raster order (a stable sort, brightest first)
                k = m
                while k > 0 and pv[k - 1] < v:
                    pr[k], pc[k], pv[k] = pr[k - 1], pc[k - 1], pv[k - 1]
                    k -= 1
                pr[k], pc[k], pv[k] = i, j, v
                m += 1
    kept = np.empty(m, dtype=np.int64)
    n_kept = 0
    rejected = np.zeros(m, dtype=np.bool_)
    for i in range(m):
        if n_kept >= num_peaks:
            break
        if rejected[i]:
            continue
        kept[n_kept] = i
        n_kept += 1
        if min_distance > 1:
            for k in range(i + 1, m):
                if max(abs(pr[k] - pr[i]), abs(pc[k] - pc[i])) < min_distance:
                    rejected[k] = True
    k_out = 0
    for q in range(n_kept):
        if k_out >= max_candidates:
            break
        i = kept[q]
        if _box_max(s, pr[i], pc[i], box_h, box_w) >= thr:
            out[k_out, 0] = pr[i]
            out[k_out, 1] = pc[i]
            k_out += 1
    return k_out


@jit
def _column_mean(img, ca, cb, out):
    """``img[:, ca:cb].mean(axis=1)`` (float32, cb - ca < 8) into ``out``."""
    count = np.float64(cb - ca)
    for r in range(img.shape[0]):
        acc = np.float32(0.0)
        for c in range(ca, cb):
            acc += img[r, c]
        out[r] = np.float32(np.float64(acc) / count)


@jit
def echo_positions(roi, s, pk, half_col, half_lat, band, search, thr, out):
    """``_echo_position`` of each candidate ``pk[q]`` (row, column) into ``out[q]`` (lateral centroid, depth).

    ``roi`` and ``s`` are the float32 window and its stretch, ``thr`` the
    threshold as float32; the geometry must pass :func:`fits`.
    """
    n_rows, n_cols = roi.shape
    one_e3 = np.float32(1e-3)
    column = np.empty(n_rows, dtype=np.float32)
    bright = np.empty(n_rows, dtype=np.float32)
    wts = np.zeros(_BLOCK, dtype=np.float32)
    prod = np.empty(_BLOCK, dtype=np.float64)
    colsum = np.empty(n_cols, dtype=np.float32)
    for q in range(pk.shape[0]):
        py, px = pk[q, 0], pk[q, 1]
        ca, cb = max(px - half_col, 0), min(px + half_col + 1, n_cols)
        ra, rb = max(py - search, 0), min(py + search + 1, n_rows)
        _column_mean(roi, ca, cb, column)
        _column_mean(s, ca, cb, bright)
        i = ra
        for k in range(ra + 1, rb):
            if column[k] > column[i]:
                i = k
        top = i
        while top > 0 and bright[top - 1] >= thr:
            top -= 1
        i = top
        while i + 1 < n_rows and column[i + 1] >= column[i]:
            i += 1
        flat = i
        while flat > top and column[flat - 1] == column[i]:
            flat -= 1
        y_peak = float(i)
        if flat < i:
            y_peak = flat + 0.5 * min(i - flat, 2)
        elif 0 < i < n_rows - 1:
            a, b, c = np.float64(column[i - 1]), np.float64(column[i]), np.float64(column[i + 1])
            den = a - 2 * b + c
            if den < 0:
                y_peak = i + 0.5 * (a - c) / den
        ya, yb = max(int(math.floor(y_peak - band)), 0), min(int(math.ceil(y_peak + band)) + 1, n_rows)
        xa, xb = max(px - half_lat, 0), min(px + half_lat + 1, n_cols)
        w = xb - xa
        m = 0
        for r in range(ya, yb):
            for c in range(xa, xb):
                v = s[r, c]
                wts[m] = (v - thr) + one_e3 if v >= thr else np.float32(0.0)
                m += 1
        tot = np.float64(_pairwise(wts, m))
        if tot > 0:
            for c in range(w):
                acc = np.float32(0.0)
                for r in range(yb - ya):
                    acc += wts[r * w + c]
                colsum[c] = acc
            for c in range(w):
                prod[c] = np.float64(colsum[c]) * np.float64(xa + c)
            out[q, 0] = _pairwise(prod, w) / tot
        else:
            out[q, 0] = float(px)
        out[q, 1] = y_peak


@jit
def _kth(hist, k):
    """The ``k``-th smallest (from 0) of the values counted in ``hist``."""
    seen = 0
    for v in range(hist.size):
        seen += hist[v]
        if seen > k:
            return v
    return hist.size - 1


@jit
def percentiles_u8(frame, r0, r1, c0, c1, q, out):
    """``np.percentile(frame[r0:r1, c0:c1].astype(np.float32), 100 q)`` of a uint8 ``frame`` into ``out``; returns the maximum.

    numpy's "linear" method with its arithmetic: the virtual index
    ``(n - 1) q`` in float64, the indices above the last one sent to the last
    (as numpy does, -1, which the weight then sees), the order statistics
    counted instead of partitioned (the same values), and numpy's ``_lerp``:
    ``b - a`` in float32, then ``a + (b - a) t`` or, for ``t >= 0.5``,
    ``b - (b - a)(1 - t)`` in float64. ``q`` holds the float64 quantiles
    ``np.true_divide(percents, 100)``.
    """
    hist = np.zeros(256, dtype=np.int64)
    for r in range(r0, r1):
        for c in range(c0, c1):
            hist[frame[r, c]] += 1
    n = (r1 - r0) * (c1 - c0)
    for k in range(q.size):
        v = np.float64(n - 1) * q[k]
        prev = math.floor(v)
        nxt = prev + 1.0
        if v >= n - 1:
            prev, nxt = -1.0, -1.0
        if v < 0:
            prev, nxt = 0.0, 0.0
        i_prev, i_next = int(prev), int(nxt)
        gamma = v - np.float64(i_prev)
        a = np.float32(_kth(hist, i_prev if i_prev >= 0 else n - 1))
        b = np.float32(_kth(hist, i_next if i_next >= 0 else n - 1))
        diff = b - a
        if gamma >= 0.5:
            out[k] = np.float64(b) - np.float64(diff) * (1.0 - gamma)
        else:
            out[k] = np.float64(a) + np.float64(diff) * gamma
    return _kth(hist, n - 1)


@jit
def box_sum_u8(frame, ya, yb, xa, xb):
    """The sum of ``frame[ya:yb, xa:xb]`` (uint8) as an integer: exact, so equal to numpy's float64 sum of it."""
    total = 0
    for r in range(ya, yb):
        for c in range(xa, xb):
            total += np.int64(frame[r, c])
    return total
