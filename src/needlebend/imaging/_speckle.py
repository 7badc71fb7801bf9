"""Helpers the image generators share (decibels, unit complex speckle, its Gaussian filter) and the compiled loops
of the transverse generator.

The filter :func:`_gaussian` is scipy's ``ndimage.gaussian_filter`` over a
frame's rows and columns (truncated at 4 sigma, ``mode`` "reflect" or
"constant" with 0), with its arithmetic: the kernel weights are scipy's own
(its response to a unit impulse), each pass sums in double precision as
scipy's symmetric correlation does, ``x[i] w[0]`` then
``+ (x[i - j] + x[i + j]) w[j]`` for ``j`` from the radius down to 1, the rows
first. The compiled loops do the same operations in the same order as the
numpy and scipy calls they stand for (no fused multiply-adds, no
reassociation: numba without ``fastmath``), so their results equal those
bit for bit (tests/imaging/test_synthetic_sequence.py checks it):
:func:`_gaussian_planes` the filter, :func:`_tissue_frames` a chunk of
frames' scatterers and filtered speckle, :func:`_add_noise` their noise,
:func:`_splat_plane` the bilinear splat, :func:`_gain_floor` and
:func:`_grey_levels` the log compression around numpy's ``log10``. They run
once numba is loaded (:func:`needlebend.model.kernel.active`, or
:func:`forced`), numpy and scipy otherwise.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import ndimage as ndi

from ..model import kernel as _kernel
from ..model.kernel import jit

__all__: list[str] = []

#: scipy's time to filter one pixel of one plane (both passes), s (sizes the work told to the kernel switch).
_S_PER_PIXEL_PLANE = 1.3e-8


def _db(x: float) -> float:
    return 10.0 ** (x / 20.0)


def _speckle_unit(shape, rng, lead: tuple = ()) -> np.ndarray:
    """Complex white scatterers (unit variance), complex64, of shape ``(*lead, *shape)``.

    For each index of ``lead`` the real parts are drawn, then the imaginary
    parts: one call with ``lead=(k,)`` draws what ``k`` calls without it draw,
    in the same order (numpy fills an array from the generator element by element).
    """
    lead = tuple(lead)
    parts = rng.standard_normal((*lead, 2, *shape), dtype=np.float32)
    unit = np.float32(1.0 / math.sqrt(2.0))
    w = np.empty((*lead, *shape), dtype=np.complex64)
    at = (slice(None),) * len(lead)
    np.multiply(parts[(*at, 0)], unit, out=w.real)
    np.multiply(parts[(*at, 1)], unit, out=w.imag)
    return w


def _speckle_rms(sigma_px) -> float:
    """RMS of ``G * w`` for unit-variance white ``w``: sqrt(sum g^2)."""
    n = int(math.ceil(5 * max(sigma_px))) * 2 + 1
    d = np.zeros((n, n))
    d[n // 2, n // 2] = 1.0
    g = ndi.gaussian_filter(d, sigma_px, mode="constant")
    return float(np.sqrt(np.sum(g * g)))


@functools.lru_cache(maxsize=32)
def _weights(sigma: float) -> np.ndarray:
    """scipy's Gaussian weights for ``sigma`` (px), bit for bit: its filter's response to a unit impulse."""
    radius = int(4.0 * float(sigma) + 0.5)  # scipy's truncate=4.0
    impulse = np.zeros(2 * radius + 1)
    impulse[radius] = 1.0
    w = ndi.gaussian_filter1d(impulse, float(sigma), mode="constant")
    w.setflags(write=False)
    return w


@jit
def _fold(i, n):
    """scipy's "reflect" extension: the index in [0, n) that index ``i`` mirrors (period 2n)."""
    p = 2 * n
    i = i % p
    return p - 1 - i if i >= n else i


@jit
def _rows_pass(src, r, w_rows, reflect, zero_row, acc):
    """Row ``r`` of scipy's pass along the rows of the plane ``src`` (rows, cols), into ``acc`` (cols,) float64."""
    rows, cols = src.shape
    ar = w_rows.size // 2
    xr = src[r]
    w0 = w_rows[ar]
    for m in range(cols):
        acc[m] = np.float64(xr[m]) * w0
    for j in range(ar, 0, -1):
        lo, hi = r - j, r + j
        if reflect:
            a = src[_fold(lo, rows)]
            b = src[_fold(hi, rows)]
        else:
            a = src[lo] if lo >= 0 else zero_row
            b = src[hi] if hi < rows else zero_row
        wj = w_rows[ar - j]
        for m in range(cols):
            acc[m] += (np.float64(a[m]) + np.float64(b[m])) * wj


@jit
def _cols_pass(ext, cols, w_cols, reflect, line):
    """scipy's pass along one row, into ``line``: the row is in ``ext[radius:radius + cols]``, its ends are filled here."""
    ac = w_cols.size // 2
    if reflect:
        for c in range(1, ac + 1):
            ext[ac - c] = ext[ac + _fold(-c, cols)]
            ext[ac + cols - 1 + c] = ext[ac + _fold(cols - 1 + c, cols)]
    else:
        for c in range(ac):
            ext[c] = 0.0
            ext[ac + cols + c] = 0.0
    mid = ext[ac:ac + cols]
    w0 = w_cols[ac]
    for c in range(cols):
        line[c] = mid[c] * w0
    for j in range(ac, 0, -1):
        wj = w_cols[ac - j]
        below = ext[ac - j:ac - j + cols]
        above = ext[ac + j:ac + j + cols]
        for c in range(cols):
            line[c] += (below[c] + above[c]) * wj


@jit
def _gaussian_planes(x, w_rows, w_cols, reflect, out):
    """The compiled filter of :func:`_gaussian`: each plane of ``x`` (planes, rows, cols) into ``out`` (float64)."""
    planes, rows, cols = x.shape
    ac = w_cols.size // 2
    ext = np.empty(cols + 2 * ac)
    row = ext[ac:ac + cols]  # the rows pass writes where the columns pass reads
    zero_row = np.zeros_like(x[0, 0])
    for n in range(planes):
        for r in range(rows):
            _rows_pass(x[n], r, w_rows, reflect, zero_row, row)
            _cols_pass(ext, cols, w_cols, reflect, out[n, r])


@jit
def _tissue_frames(draws, unit, w, has_prev, rho, renew, echo, has_echo, w_rows, w_cols, scale, clutter, has_clutter,
                   out):
    """Frames' filtered speckle, compiled: what :func:`needlebend.imaging.synthetic._tissue_numpy` computes.

    ``draws`` (k, 2, 2, rows, cols) float32: each frame's standard normals
    (fresh real, fresh imaginary, noise real, noise imaginary); ``w``
    (2, rows, cols) float32: the previous frame's scatterers (real,
    imaginary) when ``has_prev``, and on return the last frame's; ``echo``
    (rows, cols) the square root of the echogenicity (when ``has_echo``);
    ``out`` (k, rows, 2 cols) float64, the complex128 result's view. Per
    pixel, in float32: ``f = draw * unit``, ``w = rho w + renew f`` (``f``
    for a first frame); in float64: ``echo w``, scipy's two passes, and
    numpy's complex division by the real RMS, ``(re + im 0) scale`` with
    ``scale = 1 / rms``, then (when ``has_clutter``) numpy's sum with the
    real ``clutter`` (rows, cols), ``(re + clutter, im + 0)``.
    """
    k = draws.shape[0]
    rows, cols = draws.shape[3], draws.shape[4]
    tissue = np.empty((2, rows, cols))
    line = np.empty((2, cols))
    ac = w_cols.size // 2
    ext = np.empty(cols + 2 * ac)
    row = ext[ac:ac + cols]  # the rows pass writes where the columns pass reads
    zero_row = np.zeros(cols)
    for i in range(k):
        fresh = i == 0 and not has_prev
        for p in range(2):
            for r in range(rows):
                d, wr, tr, er = draws[i, 0, p, r], w[p, r], tissue[p, r], echo[r]
                if fresh:
                    for c in range(cols):
                        wr[c] = d[c] * unit
                else:
                    for c in range(cols):
                        wr[c] = rho * wr[c] + renew * (d[c] * unit)
                if has_echo:
                    for c in range(cols):
                        tr[c] = er[c] * np.float64(wr[c])
                else:
                    for c in range(cols):
                        tr[c] = np.float64(wr[c])
        for r in range(rows):
            for p in range(2):
                _rows_pass(tissue[p], r, w_rows, True, zero_row, row)
                _cols_pass(ext, cols, w_cols, True, line[p])
            o, cl = out[i, r], clutter[r]
            for c in range(cols):
                re, im = line[0, c], line[1, c]
                o[2 * c] = (re + im * 0.0) * scale
                o[2 * c + 1] = (im - re * 0.0) * scale
            if has_clutter:
                for c in range(cols):
                    o[2 * c] = o[2 * c] + cl[c]
                    o[2 * c + 1] = o[2 * c + 1] + 0.0


@jit
def _add_noise(out, draws, unit, level):
    """``out`` (k, rows, 2 cols) float64 += each frame's noise, ``(draw * unit) * level`` in float32."""
    k = draws.shape[0]
    rows, cols = draws.shape[3], draws.shape[4]
    for i in range(k):
        for r in range(rows):
            o = out[i, r]
            for c in range(cols):
                o[2 * c] += np.float64((draws[i, 1, 0, r, c] * unit) * level)
                o[2 * c + 1] += np.float64((draws[i, 1, 1, r, c] * unit) * level)


@jit
def _splat_plane(xs, ys, weights, out):
    """``out`` (rows, cols) float64 += the bilinear shares of the points, corner by corner, point by point.

    The corners in the order top left, top right, bottom left, bottom right;
    a share is ``weight * w`` with ``w`` = (1 - fy)(1 - fx), (1 - fy) fx,
    fy (1 - fx), fy fx: the order and the products of ``_splat``'s bincount.
    """
    rows, cols = out.shape
    n = xs.size
    for corner in range(4):
        dy, dx = corner // 2, corner % 2
        for i in range(n):
            x0 = np.floor(xs[i])
            y0 = np.floor(ys[i])
            r, c = int(y0) + dy, int(x0) + dx
            if r < 0 or r >= rows or c < 0 or c >= cols:
                continue
            fx, fy = xs[i] - x0, ys[i] - y0
            if corner == 0:
                w = (1 - fy) * (1 - fx)
            elif corner == 1:
                w = (1 - fy) * fx
            elif corner == 2:
                w = fy * (1 - fx)
            else:
                w = fy * fx
            out[r, c] += weights[i] * w


@jit
def _gain_floor(env, gain, floor):
    """``env`` (k, rows, cols) = max(env gain, floor) in place, ``gain`` (rows, 1): numpy's multiply and maximum."""
    k, rows, cols = env.shape
    for i in range(k):
        for r in range(rows):
            g = gain[r, 0]
            e = env[i, r]
            for c in range(cols):
                v = e[c] * g
                e[c] = v if (v >= floor or v != v) else floor


@jit
def _grey_levels(db, dynamic_range, grey, out):
    """``out`` uint8 = round(255 clip(db 20 / dynamic_range + grey, 0, 1)), numpy's operations in their order."""
    k, rows, cols = db.shape
    for i in range(k):
        for r in range(rows):
            d = db[i, r]
            o = out[i, r]
            for c in range(cols):
                v = ((d[c] * 20.0) / dynamic_range) + grey
                v = min(max(v, 0.0), 1.0)
                o[c] = np.uint8(np.rint(v * 255.0))


_switch = _kernel.Switch()
#: ``with forced(True):`` the compiled loops run (where numba is available), ``forced(False)`` numpy and scipy;
#: for tests and benchmarks that compare the two.
forced = _switch.forced


def _compiled(pixel_planes: int) -> bool:
    """Whether the compiled loops run for filtering ``pixel_planes`` pixels x planes (told to the kernel switch)."""
    return _switch(pixel_planes * _S_PER_PIXEL_PLANE)


def _gaussian(x: np.ndarray, sigma_px, mode: str = "reflect") -> np.ndarray:
    """scipy's ``gaussian_filter(x, sigma_px, mode=mode, output=float64)`` on each frame of ``x``, bit for bit.

    ``x`` is one frame (rows, cols) or a block (frames, rows, cols), real or
    complex (the real and imaginary parts filtered apart, as two scipy calls
    would). ``mode`` is "reflect" or "constant" (zeros outside). Returns
    float64 or complex128 of ``x``'s shape.
    """
    complex_ = np.iscomplexobj(x)
    block = x if x.ndim == 3 else x[None]
    sig = tuple(float(s) for s in sigma_px)
    out = np.empty(block.shape, dtype=np.complex128 if complex_ else np.float64)
    planes = np.concatenate([block.real, block.imag]) if complex_ else block
    if planes.dtype in (np.float32, np.float64) and min(sig) > 1e-15 and _compiled(planes.size):
        filtered = np.empty(planes.shape)
        _gaussian_planes(np.ascontiguousarray(planes), _weights(sig[0]), _weights(sig[1]), mode == "reflect", filtered)
        if not complex_:
            return filtered if x.ndim == 3 else filtered[0]
        n = block.shape[0]
        out.real, out.imag = filtered[:n], filtered[n:]
        return out if x.ndim == 3 else out[0]
    for k in range(block.shape[0]):  # frame by frame: scipy's lines of one frame stay in the cache
        if complex_:
            out[k].real = ndi.gaussian_filter(block[k].real, sig, mode=mode, output=np.float64)
            out[k].imag = ndi.gaussian_filter(block[k].imag, sig, mode=mode, output=np.float64)
        else:
            ndi.gaussian_filter(block[k], sig, mode=mode, output=out[k])
    return out if x.ndim == 3 else out[0]
