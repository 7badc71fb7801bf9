r"""Compiled kernels of the ridge segmentation: its filters, the ridge measure's per-pixel work, the ridge
centres' samples, the noise's median and RANSAC's inlier table.

Each kernel does, pixel by pixel (or trial by point), the same float32
operations in the same order as the numpy expressions it stands for, so its
results equal theirs bit for bit (tests/imaging/test_fast_paths.py checks
it); it only fuses them into one pass. The numpy expressions stay the
reference and run until numba pays for itself: :func:`compiled` asks
:func:`needlebend.model.kernel.active` with the work about to be done (a
one-shot ``needlebend segment`` never loads numba; a stream of frames does
after its first second of work; ``NEEDLEBEND_KERNEL=numba`` forces it,
``=python`` forbids it).

The kernels:

:func:`gaussian`
    scipy's Gaussian filter of a float32 image (the compiled filter of
    :mod:`._speckle`, one axis at a time, rounded to float32 between them).
:func:`box_deviation`
    ``|I - uniform_filter(I)|``, scipy's running sums.
:func:`median`
    numpy's median of float32 values (a radix select).
:func:`centre_samples`
    the ridge centres (:func:`.ridge.ridge_points`) and the bilinear samples
    of the smoothed image at them and across the line.
:func:`scale_update`
    one scale of :func:`.ridge.ridge_strength`: the Hessian of the smoothed
    image by central differences (:func:`numpy.gradient`'s), its eigenvalues
    :math:`\tfrac12(h_{rr} + h_{cc}) \mp \sqrt{\tfrac14(h_{rr} - h_{cc})^2 + h_{rc}^2}`,
    :math:`R = \sigma^2 \max(\mp\lambda, 0)` for each polarity, and where
    :math:`R` beats the best scale so far, that scale's Hessian and
    eigenvalue kept.
:func:`normals`
    the unit eigenvector across the line from the kept Hessian.
:func:`sample`
    bilinear samples of an image (scipy's ``map_coordinates`` of order 1).
:func:`inlier_table`
    RANSAC's trials x points table of :math:`(v - p(u))^2 < r^2 (1 + p'(u)^2)`
    (bool, or the 1.0 / 0.0 floats of its score's matrix product).
"""

from __future__ import annotations


import numpy as np

from ..model import kernel as _kernel
from ..model.kernel import jit

__all__ = ["compiled", "forced", "gaussian", "box_deviation", "median", "centre_samples", "scale_update", "normals", "sample", "inlier_table"]

#: numpy's float32 work per element of the inlier table, s (sizes the tally).
_S_PER_ELEMENT = 3e-9

#: scipy's time per bilinear sample, s (sizes the tally).
_S_PER_SAMPLE = 5e-8

#: scipy's time per pixel of a float32 Gaussian filter (both passes), s (sizes the tally).
_S_PER_GAUSS_PIXEL = 1.3e-8

#: scipy's and numpy's time per pixel of :func:`box_deviation`, s (sizes the tally).
_S_PER_BOX_PIXEL = 1.2e-8

#: numpy's time per element of a median, s (sizes the tally).
_S_PER_MEDIAN_ELEMENT = 8e-9

#: numpy's and scipy's time per pixel of :func:`centre_samples`, s (sizes the tally).
_S_PER_CENTRE_PIXEL = 2e-8

#: Elements per block of the numpy inlier table (two float32 temporaries of this size fit in the L2 cache).
_CHUNK = 32768


_switch = _kernel.Switch(python_loops=True)
#: ``with forced(True):`` the compiled kernels run (without numba, or with ``NEEDLEBEND_KERNEL=python``, their
#: plain-Python loops), ``forced(False)`` the numpy expressions; for tests and benchmarks that compare the two.
forced = _switch.forced


def compiled(elements: float, seconds_each: float) -> bool:
    """Whether the compiled kernels run for ``elements`` items of ``seconds_each`` of numpy work each.

    The work is told to :func:`needlebend.model.kernel.active` in its units
    (:data:`~needlebend.model.kernel.WORK_THRESHOLD` of them is ~1 s), unless
    :func:`forced` decides.
    """
    return _switch(elements * seconds_each)


# ------------------------------------------------------------------ filters
def gaussian(image: np.ndarray, sigma: float, mode: str = "reflect") -> np.ndarray:
    """``scipy.ndimage.gaussian_filter(image, sigma, mode=mode, cval=0, truncate=4)`` of a 2-D image, bit for bit.

    For float32 images (``mode`` "reflect" or "constant") compiled: the
    compiled filter of :mod:`._speckle` (scipy's weights and double sums)
    run one axis at a time, each pass rounded to float32 as scipy stores it
    into its float32 output before the next axis (the other axis' weights
    a single 1, which changes no bit); scipy itself otherwise.
    """
    from scipy import ndimage as ndi

    img = np.asarray(image)
    s = float(sigma)
    if (img.ndim == 2 and img.dtype == np.float32 and mode in ("reflect", "constant") and s > 1e-15
            and compiled(img.size, _S_PER_GAUSS_PIXEL)):
        from ._speckle import _gaussian_planes, _weights

        w, one = _weights(s), np.ones(1)
        reflect = mode == "reflect"
        plane = np.empty((1,) + img.shape)
        _gaussian_planes(np.ascontiguousarray(img)[None], w, one, reflect, plane)  # along the rows (axis 0)
        rows = plane.astype(np.float32)
        _gaussian_planes(rows, one, w, reflect, plane)  # along the columns (axis 1)
        return plane[0].astype(np.float32)
    return ndi.gaussian_filter(img, s, mode=mode, cval=0.0, truncate=4.0)


@jit
def _mirror(i, n):
    """scipy's "reflect" extension: the index in [0, n) that index ``i`` stands for (period 2n)."""
    p = 2 * n
    i = i % p
    return p - 1 - i if i >= n else i


@jit
def _box_deviation(img, size, tmp, out):
    # scipy's uniform_filter1d per axis (rows first; mode "reflect"): a running double sum over the extended
    # line, the first window summed from 0, then += (entering - leaving); each mean = sum / size stored as
    # float32; then numpy's float32 |img - mean|
    rows, cols = img.shape
    h = size // 2
    acc = np.zeros(cols)
    for k in range(size):
        r = _mirror(k - h, rows)
        for c in range(cols):
            acc[c] += np.float64(img[r, c])
    for c in range(cols):
        tmp[0, c] = np.float32(acc[c] / size)
    for i in range(1, rows):
        enter, leave = _mirror(i - 1 + size - h, rows), _mirror(i - 1 - h, rows)
        for c in range(cols):
            acc[c] += np.float64(img[enter, c]) - np.float64(img[leave, c])
            tmp[i, c] = np.float32(acc[c] / size)
    ext = np.empty((cols + size - 1, rows))  # the rows extended, transposed: ext[k] is column k - h
    for i in range(rows):
        for c in range(cols):
            ext[c + h, i] = np.float64(tmp[i, c])
        for k in range(h):  # the reflected ends
            ext[k, i] = np.float64(tmp[i, _mirror(k - h, cols)])
        for k in range(h + cols, cols + size - 1):
            ext[k, i] = np.float64(tmp[i, _mirror(k - h, cols)])
    t = np.zeros(rows)  # the rows' running sums side by side (each still summed in its own order)
    for k in range(size):
        for i in range(rows):
            t[i] += ext[k, i]
    mean = np.empty((cols, rows), dtype=np.float32)
    for i in range(rows):
        mean[0, i] = np.float32(t[i] / size)
    for c in range(1, cols):
        enter, leave = ext[c - 1 + size], ext[c - 1]
        for i in range(rows):
            t[i] += enter[i] - leave[i]
            mean[c, i] = np.float32(t[i] / size)
    for i in range(rows):
        for c in range(cols):
            out[i, c] = abs(img[i, c] - mean[c, i])


def box_deviation(image: np.ndarray, size: int) -> np.ndarray:
    """``np.abs(image - scipy.ndimage.uniform_filter(image, size))`` of a 2-D image, bit for bit.

    Compiled for float32 images (scipy's running double sums, rows then
    columns, each rounded to float32 as scipy stores it); numpy and scipy otherwise.
    """
    img = np.asarray(image)
    size = int(size)
    if img.ndim == 2 and img.dtype == np.float32 and size >= 1 and compiled(img.size, _S_PER_BOX_PIXEL):
        img = np.ascontiguousarray(img)
        tmp, out = np.empty_like(img), np.empty_like(img)
        _box_deviation(img, size, tmp, out)
        return out
    from scipy import ndimage as ndi

    return np.abs(img - ndi.uniform_filter(img, size))


@jit
def _key_float(key):
    """The float32 of a key of :func:`_median_of`."""
    b = key & 0x7FFFFFFF if key & 0x80000000 else (~key) & 0xFFFFFFFF
    return np.array([b], dtype=np.int64).astype(np.uint32).view(np.float32)[0]


@jit
def _median_of(a, bits):
    """numpy's median of the float32 values ``a`` (NaN if any is NaN), as float32.

    The middle order statistics by a radix select on the values' ordered
    bit keys (12, 12 and 8 bits; an order statistic's value does not depend
    on how it is found; -0.0 and 0.0 are equal as numpy compares them), then
    numpy's mean of the middle two for an even count: their float32 sum halved.
    ``bits``: ``a`` viewed as uint32.
    """
    n = a.size
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        x = a[i]
        if x != x:
            return np.float32(np.nan)
        b = np.int64(bits[i])  # the key orders as the floats do (-0.0 just below 0.0)
        keys[i] = (~b) & 0xFFFFFFFF if b & 0x80000000 else b | 0x80000000
    k = n // 2
    rank = k
    prefix, fixed = 0, 0
    for shift, width in ((20, 12), (8, 12), (0, 8)):
        digit = (1 << width) - 1
        counts = np.zeros(digit + 1, dtype=np.int64)
        for key in keys:
            if key & fixed == prefix:
                counts[(key >> shift) & digit] += 1
        d = 0
        while rank >= counts[d]:
            rank -= counts[d]
            d += 1
        prefix |= d << shift
        fixed |= digit << shift
    upper = _key_float(prefix)  # the k-th smallest (from 0)
    if n % 2:
        return upper
    below, lower_key = 0, -1  # the (k - 1)-th: the k-th again if k keys do not lie below it, else the largest below
    for key in keys:
        if key < prefix:
            below += 1
            lower_key = max(lower_key, key)
    lower = upper if below < k else _key_float(lower_key)
    return (lower + upper) / np.float32(2.0)


def median(values: np.ndarray) -> float:
    """``float(np.median(values))`` of a float32 array, compiled (~5x faster); numpy otherwise."""
    v = np.asarray(values)
    if v.dtype == np.float32 and v.size > 0 and compiled(v.size, _S_PER_MEDIAN_ELEMENT):
        flat = np.ascontiguousarray(v).ravel()
        return float(_median_of(flat, flat.view(np.uint32)))
    return float(np.median(v))


# ------------------------------------------------------------------ ridge measure
@jit
def _rows_diff(f, out):
    """numpy.gradient of ``f`` along the rows: central difference / 2 inside, one-sided on the first and last row."""
    rows, cols = f.shape
    two = np.float32(2.0)
    for j in range(cols):
        out[0, j] = f[1, j] - f[0, j]
        out[rows - 1, j] = f[rows - 1, j] - f[rows - 2, j]
    for i in range(1, rows - 1):
        for j in range(cols):
            out[i, j] = (f[i + 1, j] - f[i - 1, j]) / two


@jit
def _cols_diff(f, out):
    """numpy.gradient of ``f`` along the columns."""
    rows, cols = f.shape
    two = np.float32(2.0)
    for i in range(rows):
        out[i, 0] = f[i, 1] - f[i, 0]
        for j in range(1, cols - 1):
            out[i, j] = (f[i, j + 1] - f[i, j - 1]) / two
        out[i, cols - 1] = f[i, cols - 1] - f[i, cols - 2]


@jit
def _scale_update(smooth, s2, bright, best_b, dark, best_d, g_r, g_c, h_rr, h_rc, h_cc):
    """The compiled :func:`scale_update` (``best_*``: (5, rows, cols) float32 of R, hrr, hrc, hcc, lambda)."""
    rows, cols = smooth.shape
    _rows_diff(smooth, g_r)
    _cols_diff(smooth, g_c)
    _rows_diff(g_r, h_rr)
    _cols_diff(g_r, h_rc)
    _cols_diff(g_c, h_cc)
    half = np.float32(0.5)
    quarter = np.float32(0.25)
    zero = np.float32(0.0)
    for i in range(rows):
        for j in range(cols):
            hrr, hrc, hcc = h_rr[i, j], h_rc[i, j], h_cc[i, j]
            half_tr = half * (hrr + hcc)
            diff = hrr - hcc
            root = np.sqrt(quarter * (diff * diff) + hrc * hrc)
            if bright:
                m = root - half_tr
                r = s2 * (m if (m >= zero or m != m) else zero)  # np.maximum(m, 0.0)
                if r > best_b[0, i, j]:
                    best_b[0, i, j] = r
                    best_b[1, i, j] = hrr
                    best_b[2, i, j] = hrc
                    best_b[3, i, j] = hcc
                    best_b[4, i, j] = half_tr - root
            if dark:
                lam = half_tr + root
                r = s2 * (lam if (lam >= zero or lam != lam) else zero)
                if r > best_d[0, i, j]:
                    best_d[0, i, j] = r
                    best_d[1, i, j] = hrr
                    best_d[2, i, j] = hrc
                    best_d[3, i, j] = hcc
                    best_d[4, i, j] = lam


def scale_update(smooth: np.ndarray, s2: np.float32, best: dict) -> None:
    """One scale of the ridge measure (module docstring) on the smoothed float32 image, into ``best``.

    ``best`` maps each polarity ("bright", "dark") to a (5, rows, cols)
    float32 array of R, hrr, hrc, hcc and the eigenvalue used, at the best
    scale so far (zeros at the start). Needs at least 2 x 2 pixels.
    """
    empty = np.zeros((5, 1, 1), dtype=np.float32)
    work = [np.empty_like(smooth) for _ in range(5)]  # g_r, g_c, h_rr, h_rc, h_cc
    _scale_update(smooth, np.float32(s2), "bright" in best, best.get("bright", empty), "dark" in best,
                  best.get("dark", empty), *work)


@jit
def _normals(kept, nr, nc):
    zero = np.float32(0.0)
    one = np.float32(1.0)
    rows, cols = nr.shape
    for i in range(rows):
        for j in range(cols):
            hrr, hrc, hcc, lam = kept[1, i, j], kept[2, i, j], kept[3, i, j], kept[4, i, j]
            a_r, a_c = hrc, lam - hrr
            b_r, b_c = lam - hcc, hrc
            if (b_r * b_r + b_c * b_c) > (a_r * a_r + a_c * a_c):
                x, y = b_r, b_c
            else:
                x, y = a_r, a_c
            norm = np.sqrt(x * x + y * y)
            if norm <= zero:
                nr[i, j] = one
                nc[i, j] = zero
            else:
                nr[i, j] = x / norm
                nc[i, j] = y / norm


def normals(kept: np.ndarray):
    """(n_row, n_col) float32: the unit eigenvector of the kept eigenvalue ((1, 0) where the Hessian is 0)."""
    nr = np.empty(kept.shape[1:], dtype=np.float32)
    nc = np.empty(kept.shape[1:], dtype=np.float32)
    _normals(kept, nr, nc)
    return nr, nc


# ------------------------------------------------------------------ bilinear samples
@jit
def _nearest_index(i, n):
    """scipy.ndimage's neighbour index ``i`` in mode "nearest": clamped to [0, n - 1]."""
    return 0 if i < 0 else (n - 1 if i > n - 1 else i)


@jit
def _bilinear_at(img, r, c):
    # scipy's order-1 spline in mode "nearest": the weights from the coordinate itself (not clamped: a
    # point beyond the edge weighs the edge pixel twice), the two neighbours' indices clamped to the image
    n_r, n_c = img.shape
    fr, fc = np.floor(r), np.floor(c)
    a0 = 1.0 - (r - fr)  # spline weights of order 1: 1 - x, then 1 minus that
    a1 = 1.0 - a0
    b0 = 1.0 - (c - fc)
    b1 = 1.0 - b0
    lo_r, lo_c = min(max(fr, -1.0), np.float64(n_r)), min(max(fc, -1.0), np.float64(n_c))  # int-safe
    i0, j0 = _nearest_index(int(lo_r), n_r), _nearest_index(int(lo_c), n_c)
    i1, j1 = _nearest_index(int(lo_r) + 1, n_r), _nearest_index(int(lo_c) + 1, n_c)
    t = 0.0
    t += (np.float64(img[i0, j0]) * a0) * b0  # the corners in scipy's order, the weights row then column
    t += (np.float64(img[i0, j1]) * a0) * b1
    t += (np.float64(img[i1, j0]) * a1) * b0
    t += (np.float64(img[i1, j1]) * a1) * b1
    return t


@jit
def _bilinear_at_pixel(img, i, j):
    """:func:`_bilinear_at` of a pixel (whole ``i, j`` inside the image): its weights 1, 0 and its indices
    known, the same products and sums (a neighbour's weight 0 still multiplies it: -0.0, NaN)."""
    n_r, n_c = img.shape
    i1, j1 = min(i + 1, n_r - 1), min(j + 1, n_c - 1)
    one, zero = 1.0, 0.0
    t = 0.0
    t += (np.float64(img[i, j]) * one) * one
    t += (np.float64(img[i, j1]) * one) * zero
    t += (np.float64(img[i1, j]) * zero) * one
    t += (np.float64(img[i1, j1]) * zero) * zero
    return t


@jit
def _bilinear(img, rows, cols, out):
    for k in range(rows.size):
        out[k] = _bilinear_at(img, rows[k], cols[k])


def sample(image: np.ndarray, rows, cols) -> np.ndarray:
    """``scipy.ndimage.map_coordinates(image, [rows, cols], order=1, mode="nearest")`` (bilinear, edge clamped).

    Compiled for float32 images (the same double sums as scipy's, bit for
    bit, ~20x faster on a few thousand points); scipy itself otherwise.
    """
    rows = np.ascontiguousarray(rows, dtype=np.float64).ravel()
    cols = np.ascontiguousarray(cols, dtype=np.float64).ravel()
    finite = bool(np.isfinite(rows).all() and np.isfinite(cols).all())  # (NaN has no pixel to read)
    if image.ndim == 2 and image.dtype == np.float32 and finite and compiled(rows.size, _S_PER_SAMPLE):
        out = np.empty(rows.size, dtype=np.float32)
        _bilinear(np.ascontiguousarray(image), rows, cols, out)
        return out
    from scipy import ndimage as ndi

    return ndi.map_coordinates(image, np.stack([rows, cols]), order=1, mode="nearest")


# ------------------------------------------------------------------ ridge centres and their contrast samples
@jit
def _centre_samples(strength, q, valid, has_valid, smoothed, nr, nc, d, d_single, rr, cc, vals):
    """The compiled :func:`centre_samples`; returns the number of centres (-1 at a non-finite sample point)."""
    rows, cols = strength.shape
    zero = np.float32(0.0)
    d32 = np.float32(d)
    n = 0
    for i in range(rows):
        for j in range(cols):
            s = strength[i, j]
            if not s > zero or (has_valid and not valid[i, j]):
                continue
            k = q[i, j]
            if k < 0 or k > 3:  # (a NaN normal's direction: numpy's test of each of the 4 fails)
                continue
            dr, dc = (0, 1) if k == 0 else ((1, 1) if k == 1 else ((1, 0) if k == 2 else (1, -1)))
            ia, ja, ib, jb = i + dr, j + dc, i - dr, j - dc
            a = strength[ia, ja] if (0 <= ia < rows and 0 <= ja < cols) else zero  # np.pad's zeros outside
            b = strength[ib, jb] if (0 <= ib < rows and 0 <= jb < cols) else zero
            if not (s >= a and s >= b):
                continue
            if d_single:  # numpy's float32 product d * n (a Python float d), then int + float32 in double
                o_r, o_c = np.float64(d32 * nr[i, j]), np.float64(d32 * nc[i, j])
            else:
                o_r, o_c = d * np.float64(nr[i, j]), d * np.float64(nc[i, j])
            fi, fj = np.float64(i), np.float64(j)
            r1, c1, r2, c2 = fi + o_r, fj + o_c, fi - o_r, fj - o_c
            if not (np.isfinite(r1) and np.isfinite(c1) and np.isfinite(r2) and np.isfinite(c2)):
                return -1
            rr[n], cc[n] = i, j
            vals[0, n] = _bilinear_at_pixel(smoothed, i, j)
            vals[1, n] = _bilinear_at(smoothed, r1, c1)
            vals[2, n] = _bilinear_at(smoothed, r2, c2)
            n += 1
    return n


def centre_samples(strength, q, valid, smoothed, nr, nc, d):
    """The ridge centres and the smoothed image at them and ``d`` along their normal either way, or None.

    What :func:`.ridge.ridge_points` does in numpy: the centres of
    :func:`.ridge._ridge_centres` (direction ``q``) inside ``valid`` (None:
    everywhere), ``rr, cc = np.nonzero(centres)``, and
    :func:`sample` of ``smoothed`` at ``(rr, cc)``, ``(rr, cc) + d n`` and
    ``(rr, cc) - d n`` (``d * n`` in float32 when numpy forms it so, for a
    Python float ``d``). Returns ``(rr, cc, vals)`` (vals (3, n) float32),
    or None where the compiled kernels do not run (then numpy's way applies).
    """
    arrays = (strength, nr, nc, smoothed)
    if not (all(a.ndim == 2 and a.dtype == np.float32 and a.shape == strength.shape for a in arrays)
            and (valid is None or (valid.dtype == np.bool_ and valid.shape == strength.shape))
            and compiled(strength.size, _S_PER_CENTRE_PIXEL)):
        return None
    size = strength.size
    rr, cc = np.empty(size, dtype=np.intp), np.empty(size, dtype=np.intp)
    vals = np.empty((3, size), dtype=np.float32)
    d_single = np.result_type(d, np.float32) == np.float32
    has_valid = valid is not None
    n = _centre_samples(*(np.ascontiguousarray(a) for a in (strength, q)),
                        np.ascontiguousarray(valid) if has_valid else np.ones((1, 1), dtype=np.bool_), has_valid,
                        *(np.ascontiguousarray(a) for a in (smoothed, nr, nc)), float(d), bool(d_single), rr, cc, vals)
    if n < 0:
        return None
    return rr[:n], cc[:n], vals[:, :n]


# ------------------------------------------------------------------ RANSAC
@jit
def _inlier_table(c0, c1, c2, uu, vv, r2, out):
    two = np.float32(2.0)
    one = np.float32(1.0)
    for t in range(c0.size):
        a0, a1, a2 = c0[t], c1[t], c2[t]
        s2 = two * a2
        for j in range(uu.size):
            u = uu[j]
            d = vv[j] - (a0 + u * (a1 + a2 * u))
            s = s2 * u + a1
            out[t, j] = d * d < r2 * (one + s * s)


def inlier_table(c0: np.ndarray, c1: np.ndarray, c2: np.ndarray, uu: np.ndarray, vv: np.ndarray, residual_px: float,
                 dtype=bool):
    """(trials, points) bool: point j within ``residual_px`` of trial t's parabola (first-order normal distance).

    ``c0, c1, c2`` (trials,) and ``uu, vv`` (points,) float32, ``u`` centred;
    :math:`|v - p(u)| / \\sqrt{1 + p'(u)^2} < r \\iff (v - p(u))^2 < r^2 (1 + p'(u)^2)`.
    ``dtype=np.float32``: the table as 1.0 / 0.0, the very array numpy casts a bool table to
    in ``table @ w`` of a float32 ``w`` (written so directly by the compiled kernel).
    """
    c0, c1, c2 = (np.ascontiguousarray(c, dtype=np.float32).ravel() for c in (c0, c1, c2))
    uu, vv = (np.ascontiguousarray(a, dtype=np.float32).ravel() for a in (uu, vv))
    r2 = np.float32(residual_px * residual_px)
    if compiled(c0.size * uu.size, _S_PER_ELEMENT):
        out = np.empty((c0.size, uu.size), dtype=np.float32 if dtype == np.float32 else bool)
        _inlier_table(c0, c1, c2, uu, vv, r2, out)
        return out
    c0t, c1t, c2t, u, v = c0[:, None], c1[:, None], c2[:, None], uu[None, :], vv[None, :]
    out = np.empty((c0.size, uu.size), dtype=bool)
    rows = max(1, _CHUNK // max(uu.size, 1))  # trials per block: its temporaries stay in the cache
    dv = np.empty((min(rows, c0.size), uu.size), dtype=np.float32)
    bound = np.empty_like(dv)
    for a in range(0, c0.size, rows):
        b = min(c0.size, a + rows)
        d, q = dv[: b - a], bound[: b - a]
        np.multiply(c2t[a:b], u, out=d)  # in place, the same float32 steps as v - (c0t + u * (c1t + c2t * u))
        d += c1t[a:b]
        d *= u
        d += c0t[a:b]
        np.subtract(v, d, out=d)
        d *= d
        np.multiply(np.float32(2.0) * c2t[a:b], u, out=q)
        q += c1t[a:b]
        q *= q
        q += np.float32(1.0)
        q *= r2
        np.less(d, q, out=out[a:b])
    return out.astype(np.float32) if dtype == np.float32 else out
