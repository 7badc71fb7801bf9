r"""Line evidence for the needle: a multi-scale Hessian ridge filter with a two-sided contrast test.

A needle in a longitudinal image is a *thin* line (bright in ultrasound, dark
in a camera frame) a little wider than its outer diameter. Edges and wide
bands are what a gradient (Sobel) detector finds first on real frames: the
border of the scan region, container walls, the bottom edge. Three steps keep
the line and drop those:

1. Ridge strength (Sato et al. 1998, the measure of
   :func:`skimage.filters.sato` in 2-D): at scale :math:`\sigma` the Hessian
   :math:`H_\sigma` of the image has eigenvalues :math:`\lambda_1 \ge
   \lambda_2`; a bright line has :math:`\lambda_2 \ll 0` across it, so

   .. math::  R(x) = \max_\sigma\ \sigma^2 \max(-\lambda_2(x), 0)

   (:math:`\sigma^2 \max(\lambda_1, 0)` for a dark line), over scales tuned to
   the needle's radius in pixels (:func:`needle_sigmas`). The Hessian comes from
   :func:`skimage.feature.hessian_matrix` (Gaussian smoothing, then finite
   differences: ~10x faster than Gaussian-derivative kernels, same measure
   to a few per cent).
2. Ridge centre: pixels where :math:`R` is a maximum across the line (along
   the eigenvector of :math:`\lambda_2`, quantised to 4 directions).
3. Two-sided contrast: at a ridge centre :math:`p` with unit normal
   :math:`n`, on the smoothed image :math:`I_s`,

   .. math::  c(p) = \min\bigl(I_s(p) - I_s(p + d n),\ I_s(p) - I_s(p - d n)\bigr),

   with :math:`d` two needle radii plus the smoothing. A line stands out on
   *both* sides (:math:`c > 0`); on a step edge one side is as bright as the
   centre (:math:`c \approx 0`), inside a wide band both are. The evidence
   of a pixel is :math:`c` over the image's noise (1.4826 x the median
   absolute deviation of :math:`I_s` from its local mean).

The image is first reduced by block means so that the needle's radius spans
about 1.5–3 px (:func:`work_scale`): the filter's cost falls with the square
of the factor and a needle is still several pixels wide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from . import segment_kernel as _sk

__all__ = ["RidgePoints", "work_scale", "needle_sigmas", "reduce", "ridge_strength", "ridge_points"]


#: numpy's work per pixel and scale of :func:`ridge_strength` after the smoothing, s (sizes the kernels' tally).
_S_PER_PIXEL_SCALE = 2e-8


def work_scale(radius_px: float) -> int:
    """Block-mean factor (1–4) that leaves the needle radius about 1.5–3 px."""
    return int(min(4, max(1, math.floor(radius_px / 1.5))))


def needle_sigmas(radius_px: float) -> tuple[float, ...]:
    """Ridge scales for a needle of ``radius_px``: a bar of half-width r peaks near sigma = r / sqrt(3)
    sharp, wider when blurred (ultrasound PSF, reverberation tail): 0.6 r, r and 1.6 r, at least 1 px."""
    return tuple(sorted({round(max(1.0, f * radius_px), 3) for f in (0.6, 1.0, 1.6)}))


def reduce(image: np.ndarray, factor: int) -> np.ndarray:
    """Block means over ``factor`` x ``factor`` (float32); the trailing partial blocks are dropped.

    8- and 16-bit integer images (B-mode frames, camera frames) are summed
    in integers, over strided views: the sums are exact, so they equal the
    float32 means of the general path bit for bit, ~10x faster.
    """
    src = np.asarray(image)
    if factor == 1:
        return np.asarray(src, dtype=np.float32)
    rows, cols = (s // factor * factor for s in src.shape)
    if np.issubdtype(src.dtype, np.integer) and src.dtype.itemsize <= 2:
        # at most 16 values of |v| < 2**16 a block: every partial sum is exact in int32 and float32
        blocks = src[:rows, :cols]
        total = blocks[::factor, ::factor].astype(np.int32)
        for i in range(factor):
            for j in range(factor):
                if i or j:
                    total += blocks[i::factor, j::factor]
        return total.astype(np.float32) / np.float32(factor * factor)
    img = src.astype(np.float32, copy=False)
    return img[:rows, :cols].reshape(rows // factor, factor, cols // factor, factor).mean(axis=(1, 3), dtype=np.float32)


def _gradient(f: np.ndarray, axis: int) -> np.ndarray:
    """:func:`numpy.gradient` of ``f`` along ``axis`` (unit spacing, first-order edges), the same operations."""
    out = np.empty_like(f)
    g = np.moveaxis(f, axis, 0)
    o = np.moveaxis(out, axis, 0)
    np.subtract(g[2:], g[:-2], out=o[1:-1])
    o[1:-1] /= 2.0
    np.subtract(g[1], g[0], out=o[0])
    np.subtract(g[-1], g[-2], out=o[-1])
    return out


def hessian(image: np.ndarray, sigma: float):
    """(H_rr, H_rc, H_cc) of a float32 image at scale ``sigma``: :func:`skimage.feature.hessian_matrix`.

    Gaussian smoothing (zero outside the image) then finite differences
    (``order="rc"``, ``use_gaussian_derivatives=False``), computed by the
    same operations without its conversions (equal bit for bit; a test
    checks it).
    """
    smooth = ndi.gaussian_filter(image, sigma, mode="constant", cval=0.0, truncate=4.0)
    g_r, g_c = _gradient(smooth, 0), _gradient(smooth, 1)
    return _gradient(g_r, 0), _gradient(g_r, 1), _gradient(g_c, 1)


def ridge_strength(image: np.ndarray, sigmas, polarities=("bright",)) -> dict:
    """For each polarity: R (max over scales) and the unit normal (n_row, n_col) across the line.

    ``polarities`` any of "bright" (line brighter than around it) and "dark";
    the Hessians are computed once for both: the eigenvalues of one Hessian
    serve both polarities. Returns {polarity: (R, n_row, n_col)} of float32
    arrays; the normal is the eigenvector of the eigenvalue used, at the
    first scale where R is largest ((1, 0) where R is 0).
    """
    img = np.asarray(image, dtype=np.float32)
    if min(img.shape) >= 2 and _sk.compiled(img.size * len(sigmas), _S_PER_PIXEL_SCALE):
        return _ridge_strength_compiled(img, sigmas, polarities)
    best = {pol: [np.zeros(img.shape, dtype=np.float32) for _ in range(5)] for pol in polarities}  # R, hrr, hrc, hcc, lam
    for s in sigmas:
        hrr, hrc, hcc = hessian(img, s)
        half_tr = 0.5 * (hrr + hcc)
        diff = hrr - hcc
        root = np.sqrt(0.25 * (diff * diff) + hrc * hrc)
        for pol in polarities:
            # lambda_2 < 0 across a bright line, lambda_1 > 0 across a dark one
            if pol == "bright":
                lam, r = half_tr - root, np.float32(s * s) * np.maximum(root - half_tr, 0.0)
            else:
                lam = half_tr + root
                r = np.float32(s * s) * np.maximum(lam, 0.0)
            kept = best[pol]
            win = r > kept[0]  # the first scale where R is largest (a running strict maximum from 0)
            best[pol] = _select(win, (r, hrr, hrc, hcc, lam), kept)
    result = {}
    for pol in polarities:
        r, hrr, hrc, hcc, lam = best[pol]  # all 0 where R is 0 (no scale won)
        # (H - lam I) n = 0: n = (hrc, lam - hrr) or (lam - hcc, hrc), whichever is longer
        a_r, a_c = hrc, lam - hrr
        b_r, b_c = lam - hcc, hrc
        use_b = (b_r * b_r + b_c * b_c) > (a_r * a_r + a_c * a_c)
        nr = np.where(use_b, b_r, a_r)
        nc = np.where(use_b, b_c, a_c)
        norm = np.sqrt(nr * nr + nc * nc)
        flat = norm <= 0
        norm[flat] = 1.0
        nr, nc = nr / norm, nc / norm
        nr[flat], nc[flat] = 1.0, 0.0
        result[pol] = (r, nr.astype(np.float32, copy=False), nc.astype(np.float32, copy=False))
    return result


def _select(win: np.ndarray, new, old) -> list:
    """``[np.where(win, a, b) for a, b in zip(new, old)]`` for float32 arrays, by bit masks (no branches: 2x faster)."""
    keep_new = win.astype(np.int32)
    np.negative(keep_new, out=keep_new)  # all bits set where win
    keep_old = ~keep_new
    out = []
    for a, b in zip(new, old):
        bits = np.bitwise_and(a.view(np.int32), keep_new)
        bits |= np.bitwise_and(b.view(np.int32), keep_old)
        out.append(bits.view(np.float32))
    return out


def _ridge_strength_compiled(img, sigmas, polarities) -> dict:
    """:func:`ridge_strength` with the per-pixel work in :mod:`.segment_kernel` (the same values)."""
    best = {pol: np.zeros((5,) + img.shape, dtype=np.float32) for pol in polarities}
    for s in sigmas:
        smooth = _sk.gaussian(img, s, mode="constant")
        _sk.scale_update(smooth, np.float32(s * s), best)
    return {pol: (best[pol][0], *_sk.normals(best[pol])) for pol in polarities}


def _direction(nr: np.ndarray, nc: np.ndarray) -> np.ndarray:
    """The normal quantised to 4 directions (int8): 0 across columns, 1 diagonal, 2 across rows, 3 anti-diagonal.

    ``round(mod(atan2(nr, nc), pi) / (pi / 4)) mod 4`` in float32; the angle
    mod pi is formed as numpy's ``np.mod`` forms it for angles in [-pi, pi]
    (adding pi below 0), at a tenth of its cost.
    """
    angle = np.arctan2(nr, nc)
    angle += np.float32(np.pi) * (angle < 0)
    return np.rint(angle / np.float32(np.pi / 4)).astype(np.int8) & 3


def _ridge_centres(strength: np.ndarray, nr: np.ndarray, nc: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
    """Pixels where ``strength`` is > 0 and not below its two neighbours across the line (4 directions).

    ``q``: :func:`_direction` of the normal, when already computed.
    """
    q = _direction(nr, nc) if q is None else q
    p = np.pad(strength, 1, mode="constant")
    c = p[1:-1, 1:-1]
    keep = np.zeros(strength.shape, dtype=bool)
    # (row, col) steps for each direction: along the normal
    for k, (dr, dc) in enumerate(((0, 1), (1, 1), (1, 0), (1, -1))):
        a = p[1 + dr : p.shape[0] - 1 + dr, 1 + dc : p.shape[1] - 1 + dc]
        b = p[1 - dr : p.shape[0] - 1 - dr, 1 - dc : p.shape[1] - 1 - dc]
        keep |= (q == k) & (c >= a) & (c >= b)
    return keep & (strength > 0)


@dataclass(frozen=True)
class RidgePoints:
    """Ridge centres of one polarity in working pixels: rows, columns, evidence (contrast / noise) and the noise."""

    rows: np.ndarray
    cols: np.ndarray
    evidence: np.ndarray
    noise: float


def image_noise(smoothed: np.ndarray, radius_px: float, mask: np.ndarray | None = None) -> float:
    """1.4826 x the median |I_s - local mean| (box of 8 needle radii) inside ``mask``: the contrast of nothing."""
    size = max(3, int(round(8 * radius_px)) | 1)
    dev = _sk.box_deviation(smoothed, size)  # np.abs(smoothed - ndi.uniform_filter(smoothed, size))
    if mask is not None:
        half = size // 2
        if mask.all():  # a rectangle cut to its box: the windows inside it are a box too
            inside = dev[half : mask.shape[0] - half, half : mask.shape[1] - half].ravel()
        else:
            inside = dev[ndi.minimum_filter(mask.view(np.uint8), size, mode="constant").view(bool)]  # windows inside
        if inside.size > 16:
            return max(1.4826 * _sk.median(inside), 1e-6)  # float(np.median(inside))
    return max(1.4826 * _sk.median(dev[::2, ::2]), 1e-6)


def ridge_points(
    work: np.ndarray,
    radius_px: float,
    polarity: str,
    valid: np.ndarray | None = None,
    min_evidence: float = 1.0,
    noise: float | None = None,
    smoothed: np.ndarray | None = None,
    strength=None,
) -> RidgePoints:
    """Steps 1–3 of the module docstring on a working-scale image.

    ``valid`` (bool, same shape) limits the points (the scan region less its
    border band); points with evidence below ``min_evidence`` are dropped.
    ``smoothed`` (the image through a Gaussian of ``max(0.5, radius_px / 2)``)
    ``noise`` and ``strength`` (this polarity's entry of :func:`ridge_strength`)
    are computed when not given.
    """
    if strength is None:
        strength = ridge_strength(work, needle_sigmas(radius_px), (polarity,))[polarity]
    strength, nr, nc = strength
    smooth_sigma = max(0.5, 0.5 * radius_px)
    if smoothed is None:
        smoothed = _sk.gaussian(work, smooth_sigma)  # ndi.gaussian_filter(work, smooth_sigma)
    if noise is None:
        noise = image_noise(smoothed, radius_px, valid)
    d = 2.0 * radius_px + smooth_sigma
    q = _direction(nr, nc)
    found = _sk.centre_samples(strength, q, valid, smoothed, nr, nc, d)  # compiled, or None
    if found is not None:
        rr, cc, vals = found
    else:
        centres = _ridge_centres(strength, nr, nc, q)
        if valid is not None:
            centres &= valid
        rr, cc = np.nonzero(centres)
    if rr.size == 0:
        return RidgePoints(rr.astype(float), cc.astype(float), np.empty(0), noise)
    if found is None:
        n_r, n_c = nr[rr, cc], nc[rr, cc]
        vals = _sk.sample(smoothed, np.r_[rr, rr + d * n_r, rr - d * n_r],
                          np.r_[cc, cc + d * n_c, cc - d * n_c]).reshape(3, rr.size)
    sign = 1.0 if polarity == "bright" else -1.0
    contrast = np.minimum(sign * (vals[0] - vals[1]), sign * (vals[0] - vals[2]))
    ev = contrast / noise
    keep = ev >= min_evidence
    return RidgePoints(rr[keep].astype(float), cc[keep].astype(float), ev[keep].astype(float), noise)
