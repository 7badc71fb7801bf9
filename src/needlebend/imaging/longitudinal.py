r"""Needle segmentation in longitudinal images: camera behind a phantom, or a longitudinal US plane.

Lehmann et al. §III (Figs. 4–5) and Rossa et al. §V-A: contrast enhancement, a Wiener
noise filter, Sobel edges, candidate pixels, a RANSAC fit of a second-order
polynomial, and the tip where the arc length of the fitted curve from the
entry point equals the inserted length known from the insertion robot:

.. math::  s(u) = \int_{u_e}^{u} \sqrt{1 + p'(t)^2}\,dt = l_{in} / h ,

with ``p`` the polynomial in pixels, ``u_e`` the entry and ``h`` the pixel
size. Steps, one function each:

1. :func:`enhance` -- imadjust-like stretch (1st–99th percentile to [0, 1],
   :func:`skimage.exposure.rescale_intensity`).
2. the Wiener filter (:func:`wiener`, equal to :func:`scipy.signal.wiener`, 5x5) and :func:`skimage.filters.sobel`; for a
   dark needle (camera) the filtered image is inverted so that the needle is
   bright in both polarities. ``polarity="auto"`` runs steps 3–4 for both and
   keeps the one whose needle curve scores higher.
3. :func:`candidate_points` -- the needle's contour "filled" (Lehmann et al.): Sobel
   edges above a threshold, closed over the needle's width, holes filled, kept
   where brighter than the local background, pieces shorter than
   ``min_extent_m`` dropped; each column's runs of such pixels give one point,
   their centre (runs wider than ``max_width_m`` are blobs or walls across the
   column and are dropped).
4. :func:`fit_needle` -- sequential RANSAC (:func:`skimage.measure.ransac` with
   :class:`QuadraticModel`): up to ``max_curves`` curves, each fitted to what
   the previous ones left. A curve is *not* the needle if its inliers reach
   both image borders along the needle axis (a container wall or another
   line across the image: the needle ends inside it), or, when the entry is
   known, if it misses the entry point or its inliers do not continue from
   it (every RANSAC sample is then a quadratic through the entry and two
   drawn points, and the first curve that qualifies is the needle). Without
   an entry, of the curves that qualify the one with the largest summed
   contrast of its inliers wins (short echoes have few, reverberations are
   fainter). RANSAC's trials see at most ``RANSAC_POINTS`` points, drawn
   without replacement with probability growing with their contrast (heavier
   points likelier, so a trial's inlier count tracks the score); the inliers
   are then counted on all points. Once a needle is found, a curve that could
   still outscore it needs at least k points, k the fewest of the heaviest
   points whose weights sum past its score: the trials are capped at the
   number that draws an all-inlier sample from k of the points left with
   RANSAC's own confidence (0.99), and the search ends when fewer than k
   are left. With ``polarity="auto"`` the second polarity is searched with
   the first one's needle as that bound.
5. The tip: by arc length when the inserted length is known
   (``method="arc-length"``), else where the needle's intensity along the
   fitted curve ends (``method="intensity"``): the first point after which the
   profile stays below half-way between the needle's level and the
   background's for two needle widths.

A curve whose inliers' mean contrast stands less than ``MIN_SNR`` times the
image's contrast noise out is noise, not a needle. Without a given entry,
the entry is the end of the needle's inliers nearer an image border (the
border itself when the inliers reach it). The polynomial is ``y(x)`` for a needle along the rows
(``axis="x"``) or ``x(y)`` for one along the columns (``axis="y"``); by
default ``"y"`` only when the given entry lies on the top or bottom border.

Coordinates: pixel (x, y) = (column, row); metres are ``origin + px * h``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi
from skimage.exposure import rescale_intensity
from skimage.filters import sobel, threshold_otsu
from skimage.measure import ransac

from .._checks import check_in_range

__all__ = [
    "QuadraticModel",
    "SegmentSettings",
    "Segmentation",
    "enhance",
    "candidate_points",
    "fit_needle",
    "arc_length_tip",
    "intensity_tip",
    "segment",
    "POLARITIES",
]

POLARITIES = ("dark", "bright", "auto")


# ------------------------------------------------------------------ model
class QuadraticModel:
    """``y = c0 + c1 x + c2 x^2`` for :func:`skimage.measure.ransac`.

    Residuals are the first-order normal distance ``|y - p(x)| / sqrt(1 + p'(x)^2)``.
    """

    def __init__(self, coef):
        self.coef = np.asarray(coef, dtype=float)

    @staticmethod
    def _three(x0, x1, x2, y0, y1, y2):
        """Coefficients of the parabola through three points (Lagrange form), or None."""
        d01, d02, d12 = x0 - x1, x0 - x2, x1 - x2
        if d01 == 0 or d02 == 0 or d12 == 0:
            return None
        a0, a1, a2 = y0 / (d01 * d02), -y1 / (d01 * d12), y2 / (d02 * d12)
        c2 = a0 + a1 + a2
        c1 = -(a0 * (x1 + x2) + a1 * (x0 + x2) + a2 * (x0 + x1))
        c0 = a0 * x1 * x2 + a1 * x0 * x2 + a2 * x0 * x1
        return (c0, c1, c2)

    @classmethod
    def from_estimate(cls, x, y):
        """Least-squares fit (exact through three points); None if degenerate."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.size == 3:
            coef = cls._three(*x.tolist(), *y.tolist())
            return None if coef is None else cls(coef)
        if x.size < 3 or np.unique(x).size < 3:
            return None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", np.exceptions.RankWarning)
            coef = np.polynomial.polynomial.polyfit(x, y, 2)
        if not np.all(np.isfinite(coef)):
            return None
        return cls(coef)

    def __call__(self, x):
        c = self.coef
        return c[0] + x * (c[1] + c[2] * x)

    def slope(self, x):
        return self.coef[1] + 2.0 * self.coef[2] * x

    def residuals(self, x, y):
        return np.abs(np.asarray(y) - self(np.asarray(x))) / np.sqrt(1.0 + self.slope(np.asarray(x)) ** 2)


def _through(point):
    """A :class:`QuadraticModel` variant that always passes through ``point`` = (u, v).

    RANSAC then samples two points instead of three when the entry is known,
    which makes an all-needle sample far likelier among distractors.
    """
    pu, pv = float(point[0]), float(point[1])

    class QuadraticThroughEntry(QuadraticModel):
        @classmethod
        def from_estimate(cls, x, y):
            if len(x) == 2:
                (x1, x2), (y1, y2) = np.asarray(x, dtype=float).tolist(), np.asarray(y, dtype=float).tolist()
                coef = QuadraticModel._three(pu, x1, x2, pv, y1, y2)
                return None if coef is None else QuadraticModel(coef)
            return QuadraticModel.from_estimate(x, y)

    return QuadraticThroughEntry


# ------------------------------------------------------------------ settings / result
@dataclass(frozen=True)
class SegmentSettings:
    """Tuning of :func:`segment` (module docstring).

    Parameters
    ----------
    needle_radius_m : float
        Outer radius, m; sets the closing, the profile width and the tip run.
    max_width_m : float
        Widest run of candidate pixels across a column still taken as needle, m.
    wiener_size : int
        Wiener window, px (odd).
    edge_percentile : float
        Sobel magnitudes below this percentile are never edges (the Otsu
        threshold of the Sobel image is used when higher).
    residual_px : float
        RANSAC inlier distance, px.
    max_curves : int
        Curves tried by sequential RANSAC.
    min_inliers : int
        Fewest inlier points for a curve.
    min_extent_m : float
        Shortest connected piece of candidate pixels kept (along the needle axis), m.
    entry_tolerance_px : float
        Largest distance from a given entry point to the needle curve, px.
    max_trials : int
        RANSAC trials per curve.
    seed : int
        Seed of RANSAC's random sampling (results are reproducible).
    """

    needle_radius_m: float = 0.635e-3
    max_width_m: float = 3.0e-3
    wiener_size: int = 5
    edge_percentile: float = 90.0
    residual_px: float = 2.0
    max_curves: int = 4
    min_inliers: int = 20
    min_extent_m: float = 3.0e-3
    entry_tolerance_px: float = 8.0
    max_trials: int = 300
    seed: int = 0

    def __post_init__(self):
        check_in_range("needle_radius_m", self.needle_radius_m, 0.0, 0.01, "m")
        check_in_range("max_width_m", self.max_width_m, 0.0, 0.05, "m")
        if int(self.wiener_size) != self.wiener_size or self.wiener_size < 3 or self.wiener_size % 2 == 0:
            raise ValueError(f"wiener_size must be an odd integer >= 3 (got {self.wiener_size!r})")
        check_in_range("edge_percentile", self.edge_percentile, 0.0, 100.0)
        check_in_range("residual_px", self.residual_px, 0.0, 100.0, "px")
        check_in_range("max_curves", self.max_curves, 1, 20, closed_low=True)
        check_in_range("min_inliers", self.min_inliers, 3, 100_000, closed_low=True)
        check_in_range("min_extent_m", self.min_extent_m, 0.0, 1.0, "m", closed_low=True)
        check_in_range("entry_tolerance_px", self.entry_tolerance_px, 0.0, 1000.0, "px")
        check_in_range("max_trials", self.max_trials, 1, 100_000, closed_low=True)


@dataclass(frozen=True)
class Segmentation:
    """Result of :func:`segment`.

    Attributes
    ----------
    tip_px, entry_px : (2,) arrays
        (x, y) pixels.
    tip_m, entry_m : (2,) arrays
        ``origin + px * pixel_spacing``, m.
    curve_px : (k, 2) array
        The fitted centreline from the entry to the tip, about one point per pixel.
    coefficients : (3,) array
        ``p(u) = c0 + c1 u + c2 u^2`` in pixels, ``u`` along ``axis``.
    axis : {"x", "y"}
        ``"x"``: y = p(x); ``"y"``: x = p(y).
    method : {"arc-length", "intensity"}
        How the tip was found.
    polarity : {"dark", "bright"}
        The needle's polarity used.
    length_px : float
        Arc length of ``curve_px``, px.
    inliers : int
        RANSAC inlier points of the needle.
    intensity_tip_px : (2,) array or None
        The intensity method's tip (also computed when the arc length was
        used, as a cross-check), None if no intensity end was found.
    snr : float
        How far the needle stands out: the mean contrast of its inliers over
        the image's contrast noise (at least ``MIN_SNR``; the camera images of
        the benchmark give 15–40, 18 dB ultrasound 3–4).
    """

    tip_px: np.ndarray
    tip_m: np.ndarray
    entry_px: np.ndarray
    entry_m: np.ndarray
    curve_px: np.ndarray
    coefficients: np.ndarray
    axis: str
    method: str
    polarity: str
    length_px: float
    inliers: int
    intensity_tip_px: np.ndarray | None
    snr: float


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


@dataclass(frozen=True)
class _Curve:
    model: QuadraticModel
    inliers: np.ndarray  # indices into the points
    u_min: float
    u_max: float
    score: float


def _longest_run(u: np.ndarray, gap: float) -> np.ndarray:
    """Indices (into sorted order of ``u``) of the longest stretch without a gap > ``gap``."""
    order = np.argsort(u)
    us = u[order]
    cuts = np.flatnonzero(np.diff(us) > gap)
    starts = np.r_[0, cuts + 1]
    ends = np.r_[cuts, us.size - 1]
    k = int(np.argmax(us[ends] - us[starts]))
    return order[starts[k] : ends[k] + 1]


def border_margin(radius_px: float) -> float:
    """Distance from an image border within which a curve "reaches" it, px.

    Filters leave the outermost columns without candidates, so a line across
    the image ends a few pixels short of the border.
    """
    return max(10.0, 4.0 * radius_px)


#: Most points RANSAC's trials see (a contrast-weighted random subset; inliers are counted on all).
RANSAC_POINTS = 600


#: RANSAC's confidence of having drawn one all-inlier sample of the best curve.
STOP_PROBABILITY = 0.99


def _fewest_points_over(w: np.ndarray, score: float) -> int:
    """Fewest points whose weights can sum to more than ``score`` (``w.size + 1`` if none can)."""
    total = np.cumsum(np.sort(w)[::-1])
    return int(np.searchsorted(total, score, side="right")) + 1


def _ransac_trials(inlier_ratio: float, min_samples: int, probability: float) -> int:
    """Trials that draw one all-inlier sample with ``probability`` (the RANSAC formula).

    ``N = log(1 - p) / log(1 - e^m)`` for an inlier ratio ``e`` and samples of ``m`` points,
    the same rule :func:`skimage.measure.ransac` stops by.
    """
    good = min(max(inlier_ratio, 0.0), 1.0) ** min_samples
    if good >= 1.0:
        return 1
    if good <= 0.0:
        return 10**9
    return max(1, int(math.ceil(math.log(1.0 - probability) / math.log1p(-good))))


def _is_needle(c: _Curve, extent, margin, gap, entry_uv, tol) -> bool:
    """Not across the whole image; through (and starting near) the entry when it is known."""
    if c.u_min <= margin and c.u_max >= extent - 1 - margin:
        return False
    if entry_uv is not None:
        eu, ev = entry_uv
        if abs(float(c.model(eu)) - ev) > tol:
            return False
        if not (c.u_min - gap <= eu <= c.u_max + gap):
            return False
    return True


def _run_from(u: np.ndarray, start: float, gap: float) -> np.ndarray:
    """Indices of the points reached from ``start`` along ``u`` without a gap > ``gap``.

    With a known entry the needle is what continues from it (points up to one
    gap behind the entry count as at the entry); of the two directions the
    longer chain is kept.
    """
    best = np.empty(0, dtype=int)
    for sign in (1.0, -1.0):
        d = sign * (u - start)
        order = np.argsort(d)
        order = order[d[order] >= -gap]
        steps = np.diff(np.r_[0.0, np.maximum(d[order], 0.0)])
        cut = np.flatnonzero(steps > gap)
        chain = order[: cut[0]] if cut.size else order
        if chain.size > best.size:
            best = chain
    return best


def fit_needle(
    u, v, w, extent: int, settings: SegmentSettings, entry_uv=None, radius_px: float = 3.0, min_score: float = 0.0
) -> _Curve:
    """Step 4: sequential RANSAC; the needle among the curves (module docstring).

    ``extent`` is the image size along the needle axis (px). The search stops
    as soon as what is left cannot outscore the best needle so far, or
    ``min_score`` (a needle already found in the other polarity). Raises
    ValueError when no curve qualifies.
    """
    rng = np.random.default_rng(settings.seed)
    remaining = np.arange(u.size)
    curves: list[_Curve] = []
    margin = border_margin(radius_px)
    gap = max(20.0, 8 * radius_px)  # the needle may fade over a few mm (speckle nulls, echoes)
    model_class, min_samples = QuadraticModel, 3
    if entry_uv is not None:
        model_class, min_samples = _through(entry_uv), 2

    best_score = float(min_score)
    for _ in range(settings.max_curves):
        if remaining.size < max(settings.min_inliers, 3):
            break
        trials = settings.max_trials
        if best_score > 0.0:
            # a curve that outscores the best needle holds at least k of what is left (the k
            # heaviest points just exceed its score): enough trials to draw an all-inlier
            # sample from such a curve with RANSAC's own confidence, and none if k exceeds it
            k = max(_fewest_points_over(w[remaining], best_score), settings.min_inliers)
            if k > remaining.size:
                break
            trials = min(trials, _ransac_trials(k / remaining.size, min_samples, STOP_PROBABILITY))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # RANSAC's trials on at most RANSAC_POINTS randomly drawn points (a regular stride
            # would alias with the rows of a column: every third point is the same wall); inliers from all
            step = max(1, int(math.ceil(remaining.size / RANSAC_POINTS)))
            if step == 1:
                sub = remaining
            else:  # weighted, without replacement (Efraimidis-Spirakis keys): heavier points likelier
                keys = rng.exponential(size=remaining.size) / np.maximum(w[remaining], 1e-12)
                sub = np.sort(remaining[np.argpartition(keys, RANSAC_POINTS)[:RANSAC_POINTS]])
            model, inl = ransac(
                (u[sub], v[sub]),
                model_class,
                min_samples=min_samples,
                residual_threshold=settings.residual_px,
                max_trials=trials,
                stop_probability=STOP_PROBABILITY,
                rng=rng,
            )
        if model is None or inl is None or np.count_nonzero(inl) < settings.min_inliers // step:
            break
        idx = remaining[model.residuals(u[remaining], v[remaining]) < settings.residual_px]
        if idx.size < settings.min_inliers:
            break
        run = idx[_longest_run(u[idx], gap) if entry_uv is None else _run_from(u[idx], entry_uv[0], gap)]
        remaining = np.setdiff1d(remaining, idx, assume_unique=True)
        if run.size < settings.min_inliers:
            continue
        refit = QuadraticModel.from_estimate(u[run], v[run]) or model
        curve = _Curve(refit, run, float(u[run].min()), float(u[run].max()), float(w[run].sum()))
        curves.append(curve)
        if _is_needle(curve, extent, margin, gap, entry_uv, settings.entry_tolerance_px):
            best_score = max(best_score, curve.score)
            if entry_uv is not None:
                break  # through the known entry, the first qualifying curve is the needle
    ok = [c for c in curves if _is_needle(c, extent, margin, gap, entry_uv, settings.entry_tolerance_px)]
    if not ok:
        if curves:
            raise ValueError(
                "no needle found: every line found crosses the whole image or misses the entry point"
                + (" (check --entry-px)" if entry_uv is not None else "")
            )
        raise ValueError("no needle found: too few candidate pixels (check --polarity and the image)")
    return max(ok, key=lambda c: c.score)


def _arc_table(model: QuadraticModel, u0: float, u1: float, step: float = 0.25):
    """Samples u from u0 towards u1 and the cumulative arc length s(u), px."""
    n = max(2, int(math.ceil(abs(u1 - u0) / step)) + 1)
    uu = np.linspace(u0, u1, n)
    speed = np.sqrt(1.0 + model.slope(uu) ** 2)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.abs(np.diff(uu)))])
    return uu, s


def arc_length_tip(model: QuadraticModel, u_entry: float, direction: float, length_px: float, extent: int) -> float:
    """The ``u`` at which the arc length from ``u_entry`` equals ``length_px`` (Lehmann et al. §III).

    Raises ValueError if that point lies beyond the image (``extent`` px).
    """
    u_end = (extent - 1) if direction > 0 else 0.0
    uu, s = _arc_table(model, u_entry, u_end)
    if s[-1] < length_px:
        raise ValueError(
            f"inserted length ({length_px:.0f} px) is longer than the needle curve inside the image "
            f"({s[-1]:.0f} px from the entry): check --inserted-length-mm and --mm-per-px"
        )
    return float(np.interp(length_px, s, uu))


def intensity_tip(filtered, model: QuadraticModel, u_entry, direction, radius_px, axis, inlier_span) -> float | None:
    """The ``u`` where the needle's intensity along the curve ends (module docstring, step 5)."""
    extent = filtered.shape[1] if axis == "x" else filtered.shape[0]
    u_end = (extent - 1) if direction > 0 else 0.0
    uu, s = _arc_table(model, u_entry, u_end)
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


# ------------------------------------------------------------------ segment
#: Mean contrast of the needle's inliers over the image's contrast noise below
#: which the "needle" is taken for noise.
MIN_SNR = 2.0


def _choose_axis(shape, entry_px) -> str:
    if entry_px is None:
        return "x"
    x, y = entry_px
    rows, cols = shape
    m = 0.05
    on_lr = x <= m * cols or x >= (1 - m) * (cols - 1)
    on_tb = y <= m * rows or y >= (1 - m) * (rows - 1)
    return "y" if on_tb and not on_lr else "x"


def segment(
    image,
    pixel_spacing_m,
    entry_px=None,
    inserted_length_m: float | None = None,
    polarity: str = "auto",
    origin_m=(0.0, 0.0),
    axis: str | None = None,
    settings: SegmentSettings = SegmentSettings(),
) -> Segmentation:
    """Find the needle and its tip in one longitudinal image (module docstring).

    Parameters
    ----------
    image : (rows, cols) array
        Grey levels (any real dtype).
    pixel_spacing_m : float
        Square pixel size, m, in (0, 10 mm].
    entry_px : (x, y), optional
        Where the needle enters the tissue, px; must be inside the image.
    inserted_length_m : float, optional
        Inserted length l_in, m; then the tip is found by arc length, else by
        the intensity end.
    polarity : {"auto", "dark", "bright"}
    origin_m : (float, float)
        Position of pixel (0, 0), m.
    axis : {"x", "y"}, optional
        Needle along the rows (y = p(x)) or the columns (x = p(y)).
    settings : SegmentSettings

    Raises
    ------
    ValueError
        Bad input (one line naming the field), no needle, or an inserted
        length beyond the image.
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.shape[0] < 16 or img.shape[1] < 16:
        raise ValueError(f"image must be 2-D and at least 16x16 px (got shape {img.shape})")
    if not np.issubdtype(img.dtype, np.number) or np.issubdtype(img.dtype, np.complexfloating):
        raise ValueError(f"image must be real numbers (got dtype {img.dtype})")
    if np.issubdtype(img.dtype, np.floating) and not np.all(np.isfinite(img)):
        raise ValueError("image must be finite (NaN or inf pixels found)")
    h = check_in_range("pixel spacing", pixel_spacing_m, 0.0, 0.01, "m")
    rows, cols = img.shape
    if entry_px is not None:
        e = np.asarray(entry_px, dtype=float)
        if e.shape != (2,) or not np.all(np.isfinite(e)):
            raise ValueError(f"entry_px must be (x, y) finite pixels (got {entry_px!r})")
        if not (0 <= e[0] <= cols - 1 and 0 <= e[1] <= rows - 1):
            raise ValueError(
                f"entry point must be inside the image, x in [0, {cols - 1}] and y in [0, {rows - 1}] px (got {e[0]:g}, {e[1]:g})"
            )
        entry_px = e
    if inserted_length_m is not None:
        check_in_range("inserted length", inserted_length_m, 0.0, 10.0, "m")
    if axis is None:
        axis = _choose_axis(img.shape, entry_px)
    if axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y' (got {axis!r})")
    origin = np.asarray(origin_m, dtype=float)

    if polarity not in POLARITIES:
        raise ValueError(f"polarity must be one of {', '.join(POLARITIES)} (got {polarity!r})")
    enhanced = enhance(img)
    filtered = wiener(enhanced, settings.wiener_size)  # float32, as the enhanced image
    edges = sobel(filtered)  # |sobel| is the same for both polarities (wiener(1 - x) = 1 - wiener(x))
    if axis == "y":
        filtered, edges = filtered.T, edges.T
    radius_px = settings.needle_radius_m / h
    extent = filtered.shape[1]
    entry_uv = None
    if entry_px is not None:
        entry_uv = (entry_px[0], entry_px[1]) if axis == "x" else (entry_px[1], entry_px[0])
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
            errors.append("no needle found: too few candidate pixels (check --polarity and the image)")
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
    curve, polarity, work, snr = best
    model = curve.model

    if entry_uv is not None:
        u_entry = float(entry_uv[0])
        direction = 1.0 if abs(curve.u_max - u_entry) >= abs(u_entry - curve.u_min) else -1.0
    else:
        # the end of the inliers nearer an image border is the entry; a needle that reaches
        # the border enters from outside the image: its entry is the border itself
        margin = border_margin(radius_px)
        if curve.u_min <= (extent - 1) - curve.u_max:
            u_entry, direction = (0.0 if curve.u_min <= margin else curve.u_min), 1.0
        else:
            u_entry, direction = (float(extent - 1) if curve.u_max >= extent - 1 - margin else curve.u_max), -1.0

    u_int = intensity_tip(work, model, u_entry, direction, radius_px, "x", (curve.u_min, curve.u_max))
    if inserted_length_m is not None:
        u_tip = arc_length_tip(model, u_entry, direction, inserted_length_m / h, extent)
        method = "arc-length"
    else:
        if u_int is None:
            raise ValueError("no needle tip found along the curve; give --inserted-length-mm")
        u_tip, method = u_int, "intensity"

    uu, s = _arc_table(model, u_entry, u_tip, step=1.0)
    pts_uv = np.column_stack([uu, model(uu)])
    to_xy = (lambda a: a) if axis == "x" else (lambda a: a[..., ::-1])
    curve_px = to_xy(pts_uv)
    tip = to_xy(np.array([u_tip, float(model(u_tip))]))
    entry = to_xy(np.array([u_entry, float(model(u_entry))]))
    itip = None if u_int is None else to_xy(np.array([u_int, float(model(u_int))]))
    return Segmentation(
        tip_px=tip,
        tip_m=origin + tip * h,
        entry_px=entry,
        entry_m=origin + entry * h,
        curve_px=curve_px,
        coefficients=model.coef.copy(),
        axis=axis,
        method=method,
        polarity=polarity,
        length_px=float(s[-1]),
        inliers=int(curve.inliers.size),
        intensity_tip_px=itip,
        snr=float(snr),
    )
