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

__all__ = ["RidgePoints", "work_scale", "needle_sigmas", "reduce", "ridge_strength", "ridge_points"]


def work_scale(radius_px: float) -> int:
    """Block-mean factor (1–4) that leaves the needle radius about 1.5–3 px."""
    return int(min(4, max(1, math.floor(radius_px / 1.5))))


def needle_sigmas(radius_px: float) -> tuple[float, ...]:
    """Ridge scales for a needle of ``radius_px``: a bar of half-width r peaks near sigma = r / sqrt(3)
    sharp, wider when blurred (ultrasound PSF, reverberation tail): 0.6 r, r and 1.6 r, at least 1 px."""
    return tuple(sorted({round(max(1.0, f * radius_px), 3) for f in (0.6, 1.0, 1.6)}))


def reduce(image: np.ndarray, factor: int) -> np.ndarray:
    """Block means over ``factor`` x ``factor`` (float32); the trailing partial blocks are dropped."""
    img = np.asarray(image, dtype=np.float32)
    if factor == 1:
        return img
    rows, cols = (s // factor * factor for s in img.shape)
    return img[:rows, :cols].reshape(rows // factor, factor, cols // factor, factor).mean(axis=(1, 3), dtype=np.float32)


def ridge_strength(image: np.ndarray, sigmas, polarities=("bright",)) -> dict:
    """For each polarity: R (max over scales) and the unit normal (n_row, n_col) across the line.

    ``polarities`` any of "bright" (line brighter than around it) and "dark";
    the Hessians are computed once for both. Returns {polarity: (R, n_row,
    n_col)} of float32 arrays; the normal is the eigenvector of the
    eigenvalue used, at the scale that wins.
    """
    from skimage.feature import hessian_matrix

    img = np.asarray(image, dtype=np.float32)
    out = {}
    for pol in polarities:
        out[pol] = [np.zeros(img.shape, dtype=np.float32) for _ in range(4)]  # R, hrr, hrc, hcc
    for s in sigmas:
        hrr, hrc, hcc = (a.astype(np.float32, copy=False) for a in hessian_matrix(img, s, order="rc", use_gaussian_derivatives=False))
        half_tr = 0.5 * (hrr + hcc)
        root = np.sqrt(0.25 * (hrr - hcc) ** 2 + hrc * hrc)
        for pol in polarities:
            # lambda_2 < 0 across a bright line, lambda_1 > 0 across a dark one
            r = np.float32(s * s) * np.maximum(root - half_tr if pol == "bright" else half_tr + root, 0.0)
            best = out[pol]
            win = r > best[0]
            for k, val in enumerate((r, hrr, hrc, hcc)):
                np.copyto(best[k], val, where=win)
    result = {}
    for pol in polarities:
        r, hrr, hrc, hcc = out[pol]
        half_tr = 0.5 * (hrr + hcc)
        root = np.sqrt(0.25 * (hrr - hcc) ** 2 + hrc * hrc)
        lam = half_tr - root if pol == "bright" else half_tr + root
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


def _ridge_centres(strength: np.ndarray, nr: np.ndarray, nc: np.ndarray) -> np.ndarray:
    """Pixels where ``strength`` is > 0 and not below its two neighbours across the line (4 directions)."""
    angle = np.mod(np.arctan2(nr, nc), np.pi)  # in [0, pi)
    q = np.round(angle / (np.pi / 4)).astype(np.int8) % 4  # 0: across columns, 1: diagonal, 2: rows, 3: anti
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
    dev = np.abs(smoothed - ndi.uniform_filter(smoothed, size))
    if mask is not None:
        inner = ndi.minimum_filter(mask.view(np.uint8), size, mode="constant").view(bool)  # windows inside the region
        if np.count_nonzero(inner) > 16:
            return max(1.4826 * float(np.median(dev[inner])), 1e-6)
    return max(1.4826 * float(np.median(dev[::2, ::2])), 1e-6)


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
    centres = _ridge_centres(strength, nr, nc)
    if valid is not None:
        centres &= valid
    rr, cc = np.nonzero(centres)
    smooth_sigma = max(0.5, 0.5 * radius_px)
    if smoothed is None:
        smoothed = ndi.gaussian_filter(work, smooth_sigma)
    if noise is None:
        noise = image_noise(smoothed, radius_px, valid)
    if rr.size == 0:
        return RidgePoints(rr.astype(float), cc.astype(float), np.empty(0), noise)
    d = 2.0 * radius_px + smooth_sigma
    n_r, n_c = nr[rr, cc], nc[rr, cc]
    coords = np.stack([np.r_[rr, rr + d * n_r, rr - d * n_r], np.r_[cc, cc + d * n_c, cc - d * n_c]])
    vals = ndi.map_coordinates(smoothed, coords, order=1, mode="nearest").reshape(3, rr.size)
    sign = 1.0 if polarity == "bright" else -1.0
    contrast = np.minimum(sign * (vals[0] - vals[1]), sign * (vals[0] - vals[2]))
    ev = contrast / noise
    keep = ev >= min_evidence
    return RidgePoints(rr[keep].astype(float), cc[keep].astype(float), ev[keep].astype(float), noise)
