r"""The needle curve: a quadratic fitted by sequential RANSAC, and the tip by arc length.

Lehmann et al. §III and Rossa et al. §V-A fit a second-order polynomial to the
needle's candidate pixels with RANSAC. Here the fit is sequential (up to
``max_curves`` curves, each on what the previous ones left), each curve's
inliers are cut to the run that continues without a gap (from the entry
when it is known), and a *judge* decides which curves can be the needle and
how much each one's summed evidence counts (see :func:`fit_needle`).
The tip by arc length solves

.. math::  s(u) = \int_{u_e}^{u} \sqrt{1 + p'(t)^2}\,dt = l_{in} / h

(Lehmann et al. §III) with ``p`` the polynomial in pixels, ``u_e`` the entry
and ``h`` the pixel size.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .segment_kernel import inlier_table


def _numpy_gelsd():
    """numpy's LAPACK least-squares gufunc, the one ``np.linalg.lstsq`` calls, or None.

    A private name of numpy: it is used only if it is there with the signature
    used here and answers a small problem exactly as ``np.linalg.lstsq`` does;
    otherwise :func:`polyfit2` and the recentring's solves call numpy's public
    functions.
    """
    try:
        from numpy.linalg._umath_linalg import lstsq

        a = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
        b = np.array([1.0, 2.5, 2.0])
        rcond = 3 * np.finfo(float).eps
        x = lstsq(a, b[:, None], rcond, signature="ddd->ddid")[0][:, 0]
        return lstsq if np.array_equal(x, np.linalg.lstsq(a, b, rcond)[0]) else None
    except Exception:  # noqa: BLE001 - missing, renamed or another signature: the public functions run
        return None


_GELSD = _numpy_gelsd()

__all__ = ["polyfit2", "QuadraticModel", "Curve", "fit_needle", "arc_length_tip", "arc_table", "border_margin",
           "RANSAC_POINTS", "STOP_PROBABILITY"]


# ------------------------------------------------------------------ model
def _svd_failed(err, flag):
    raise np.linalg.LinAlgError("SVD did not converge in Linear Least Squares")  # np.linalg.lstsq's error


def polyfit2(x, y, w=None) -> np.ndarray:
    """``np.polynomial.polynomial.polyfit(x, y, 2, w=w)`` of 1-D ``x`` and ``y``, bit for bit, at a third of its cost.

    Its own steps without its Python around them: the Vandermonde matrix as
    ``polyvander`` forms it, weighted, its rows scaled by their norms, and
    the one LAPACK call (``gelsd``, numpy's gufunc) that ``np.linalg.lstsq``
    makes with the same ``rcond`` and floating-point error handling; its
    RankWarning too. Anything else (2-D ``y``, mismatched lengths, no gufunc)
    goes to numpy's polyfit.
    """
    x = np.asarray(x) + 0.0
    y = np.asarray(y) + 0.0
    if w is not None:
        w = np.asarray(w) + 0.0
    if (_GELSD is None or x.ndim != 1 or x.size == 0 or y.shape != x.shape or x.dtype != np.float64
            or y.dtype != np.float64 or (w is not None and (w.shape != x.shape or w.dtype != np.float64))):
        return np.polynomial.polynomial.polyfit(x, y, 2, w=w)
    lhs = np.empty((3, x.size))
    lhs[0] = x * 0 + 1
    lhs[1] = x
    lhs[2] = lhs[1] * x
    rhs = y
    if w is not None:
        lhs = lhs * w
        rhs = rhs * w
    rcond = len(x) * np.finfo(x.dtype).eps
    scl = np.sqrt(np.square(lhs).sum(1))
    scl[scl == 0] = 1
    with np.errstate(call=_svd_failed, invalid="call", over="ignore", divide="ignore", under="ignore"):
        c, _, rank, _ = _GELSD(lhs.T / scl, rhs[:, None], rcond, signature="ddd->ddid")
    c = c[:, 0] / scl
    if rank != 3:
        warnings.warn("The fit may be poorly conditioned", np.exceptions.RankWarning, stacklevel=2)
    return c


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
            coef = polyfit2(x, y)  # np.polynomial.polynomial.polyfit(x, y, 2)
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


@dataclass(frozen=True)
class Curve:
    """A fitted curve: its model, inlier indices, the span of ``u`` they cover, the judged score and the raw evidence sum."""

    model: QuadraticModel
    inliers: np.ndarray  # indices into the points
    u_min: float
    u_max: float
    score: float
    evidence: float = 0.0
    support: np.ndarray | None = None  # every inlier of the model, before the cut to one run
    others: tuple = ()  # the other curves the sequential fit found (set on the curve fit_needle returns)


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


def _is_needle(c: Curve, extent, margin, gap, entry_uv, tol) -> bool:
    """Not across the whole image; through (and starting near) the entry when it is known."""
    if margin >= 0 and c.u_min <= margin and c.u_max >= extent - 1 - margin:
        return False
    if entry_uv is not None:
        eu, ev = entry_uv
        if abs(float(c.model(eu)) - ev) > tol:
            return False
        if not (c.u_min - gap <= eu <= c.u_max + gap):
            return False
    return True


def _run_from(u: np.ndarray, start: float, gap: float, lead: float | None = None) -> np.ndarray:
    """Indices of the points reached from ``start`` along ``u`` without a gap > ``gap``.

    With a known entry the needle is what continues from it (points up to one
    gap behind the entry count as at the entry; the first point may lie up to
    ``lead`` from it, default ``gap``); of the two directions the longer chain
    is kept.
    """
    lead = gap if lead is None else max(float(lead), gap)
    best = np.empty(0, dtype=int)
    for sign in (1.0, -1.0):
        d = sign * (u - start)
        order = np.argsort(d)
        order = order[d[order] >= -gap]
        steps = np.diff(np.r_[0.0, np.maximum(d[order], 0.0)])
        limit = np.full(steps.size, gap)
        if limit.size:
            limit[0] = lead
        cut = np.flatnonzero(steps > limit)
        chain = order[: cut[0]] if cut.size else order
        if chain.size > best.size:
            best = chain
    return best


def _parabolas(u3: np.ndarray, v3: np.ndarray):
    """Coefficients (c0, c1, c2) of the parabolas through each row's three points (Lagrange form); NaN if degenerate."""
    x0, x1, x2 = u3.T
    y0, y1, y2 = v3.T
    d01, d02, d12 = x0 - x1, x0 - x2, x1 - x2
    with np.errstate(divide="ignore", invalid="ignore"):
        a0, a1, a2 = y0 / (d01 * d02), -y1 / (d01 * d12), y2 / (d02 * d12)
        c2 = a0 + a1 + a2
        c1 = -(a0 * (x1 + x2) + a1 * (x0 + x2) + a2 * (x0 + x1))
        c0 = a0 * x1 * x2 + a1 * x0 * x2 + a2 * x0 * x1
    return c0, c1, c2


def _draws(rng, n: int, shape, p):
    """``rng.choice(n, size=shape, p=p)``: indices drawn with replacement, index i with probability ``p[i]``.

    By the inverse of the cumulative distribution, as :meth:`numpy.random.Generator.choice` itself draws (the
    same indices and the same stream), without its checks of ``p`` (~20 us a call): ``p`` here is
    non-negative and sums to 1 by construction; ``rng.choice`` itself where it is None or not finite.
    """
    if p is None or not np.isfinite(p).all():
        return rng.choice(n, size=shape, p=p)
    cdf = p.cumsum()
    cdf /= cdf[-1]
    return cdf.searchsorted(rng.random(shape), side="right")


def ransac_batch(u, v, w, trials: int, residual_px: float, rng, entry_uv=None):
    """RANSAC for ``v = p(u)`` with all trials at once; the model of the largest summed weight of inliers.

    The same algorithm as :func:`skimage.measure.ransac` (minimal samples,
    inliers within ``residual_px`` of the first-order normal distance), with
    two differences that the ridge evidence needs: samples are drawn with
    probability proportional to ``w**2`` (a needle's points stand out of
    thousands of speckle ridges by their evidence, not their number), and a model scores the summed ``w`` of
    its inliers rather than their count (an MSAC-like score: a faint
    speckle chain no longer ties with the needle). Vectorised over the
    trials (a (trials, points) residual table) because skimage's loop costs
    ~0.1 ms a trial. With ``entry_uv`` every sample is the entry and two
    drawn points. Returns (QuadraticModel or None, inlier mask).
    """
    n = u.size
    k = 2 if entry_uv is not None else 3
    if n < k:
        return None, np.zeros(n, dtype=bool)
    p = np.asarray(w, dtype=float) ** 2
    p = p / p.sum() if p.sum() > 0 else None
    idx = _draws(rng, n, (int(trials), k), p)
    u3, v3 = u[idx], v[idx]
    if entry_uv is not None:
        u3 = np.column_stack([np.full(len(idx), float(entry_uv[0])), u3])
        v3 = np.column_stack([np.full(len(idx), float(entry_uv[1])), v3])
    c0, c1, c2 = _parabolas(u3, v3)
    ok = np.isfinite(c0) & np.isfinite(c1) & np.isfinite(c2)
    if not np.any(ok):
        return None, np.zeros(n, dtype=bool)
    # centred on the points' mean u so that float32 keeps the precision
    mu = float(np.mean(u))
    ct = c1 + 2.0 * c2 * mu
    c0t = (c0 + mu * (c1 + c2 * mu))[ok, None].astype(np.float32)
    c1t, c2t = ct[ok, None].astype(np.float32), c2[ok, None].astype(np.float32)
    uu = (np.asarray(u, dtype=float) - mu).astype(np.float32)[None, :]
    vv = np.asarray(v, dtype=np.float32)[None, :]
    # |v - p(u)| / sqrt(1 + p'(u)^2) < r  <=>  (v - p(u))^2 < r^2 (1 + p'(u)^2)
    # the table as the 1.0 / 0.0 floats numpy would cast a bool table to for the product: the same BLAS call
    inl = inlier_table(c0t, c1t, c2t, uu, vv, residual_px, dtype=np.float32)
    score = inl @ np.asarray(w, dtype=np.float32)
    best = int(np.argmax(score))
    cb = np.flatnonzero(ok)[best]
    model = QuadraticModel((float(c0[cb]), float(c1[cb]), float(c2[cb])))
    return model, inl[best] != 0


def fit_needle(
    u,
    v,
    w,
    extent: int,
    settings,
    entry_uv=None,
    radius_px: float = 3.0,
    min_score: float = 0.0,
    *,
    judge: Callable[[Curve], float] | None = None,
    residual_px: float | None = None,
    gap_px: float | None = None,
    lead_px: float | None = None,
    refits: dict | None = None,
) -> Curve:
    """Sequential RANSAC; the needle among the curves (module docstring).

    ``u, v, w`` are the candidate points (along and across the needle axis,
    px) and their evidence; ``settings`` a :class:`~.longitudinal.SegmentSettings`.
    ``extent`` is the image size along the needle axis (px). Without a
    ``judge`` a curve is not the needle when its inliers reach both image
    borders along ``u`` (Lehmann et al.'s pipeline as before; with a known
    entry the first curve through it is the needle). A ``judge`` maps each
    curve to a factor in [0, 1] (0: not the needle) that multiplies its summed
    evidence, and the best judged score wins. With a known entry every curve
    passes within ``settings.entry_tolerance_px`` of it and starts there.
    The returned curve's ``others`` are the other curves fitted (walls,
    reverberations, ...), for the caller to judge what lies near the needle.

    The search stops as soon as what is left cannot outscore the best needle
    so far, or ``min_score`` (a needle already found in the other polarity).
    ``residual_px`` overrides ``settings.residual_px`` and ``gap_px`` the
    largest gap along ``u`` within a curve's inliers (default
    ``max(20, 8 radius_px)``); ``lead_px`` the largest distance from a given
    entry to the first inlier (default the gap). ``refits``: a dict shared by
    fits of the same ``u, v`` (the walls' and the needle's), holding the
    least-squares refit of each run (point indices) already fitted. Raises
    ValueError when no curve qualifies.
    """
    # Kept whole (~90 lines): the sequential RANSAC loop, where each round's budget and the points it
    # removes depend on the best curve so far; it reads as one algorithm.
    rng = np.random.default_rng(settings.seed)
    resid = float(settings.residual_px if residual_px is None else residual_px)
    remaining = np.arange(u.size)
    curves: list[Curve] = []
    margin = border_margin(radius_px)
    gap = max(20.0, 8 * radius_px) if gap_px is None else float(gap_px)  # the needle may fade (speckle nulls, echoes)
    lead = gap if lead_px is None else max(float(lead_px), gap)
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
            if judge is None:  # the papers' pipeline: skimage's RANSAC as before
                from skimage.measure import ransac  # here: skimage.measure imports scipy.optimize (~0.25 s)

                model, inl = ransac(
                    (u[sub], v[sub]),
                    model_class,
                    min_samples=min_samples,
                    residual_threshold=resid,
                    max_trials=trials,
                    stop_probability=STOP_PROBABILITY,
                    rng=rng,
                )
            else:
                model, inl = ransac_batch(u[sub], v[sub], w[sub], trials, resid, rng, entry_uv)
        if model is None or inl is None or np.count_nonzero(inl) < settings.min_inliers // step:
            break
        near = model.residuals(u[remaining], v[remaining]) < resid
        idx = remaining[near]
        if idx.size < settings.min_inliers:
            break
        run = idx[_longest_run(u[idx], gap) if entry_uv is None else _run_from(u[idx], entry_uv[0], gap, lead)]
        remaining = remaining[~near]  # (idx removed, the order kept)
        if run.size < settings.min_inliers:
            continue
        key = run.tobytes()
        if refits is None or key not in refits:
            fitted = QuadraticModel.from_estimate(u[run], v[run])
            if refits is not None:
                refits[key] = fitted
        else:
            fitted = refits[key]  # the same points fitted by the other fit of these u, v: the same model
        refit = fitted or model
        evidence = float(w[run].sum())
        curve = Curve(refit, run, float(u[run].min()), float(u[run].max()), evidence, evidence, idx)
        if judge is not None and _is_needle(curve, extent, -1.0, lead, entry_uv, settings.entry_tolerance_px):
            curve = dataclasses.replace(curve, score=evidence * float(judge(curve)))
        curves.append(curve)
        if curve.score > 0 and _is_needle(curve, extent, margin if judge is None else -1.0, lead, entry_uv, settings.entry_tolerance_px):
            best_score = max(best_score, curve.score)
            if entry_uv is not None and judge is None:
                break  # through the known entry, the first qualifying curve is the needle
    ok = [
        c
        for c in curves
        if c.score > 0 and _is_needle(c, extent, margin if judge is None else -1.0, lead, entry_uv, settings.entry_tolerance_px)
    ]
    if not ok:
        if curves:
            raise ValueError(
                "no needle found: every line found crosses the whole image or misses the entry point"
                + (" (check entry_px)" if entry_uv is not None else "")
            )
        raise ValueError("no needle found: too few candidate pixels (check polarity and the image)")
    best = max(ok, key=lambda c: c.score)
    return dataclasses.replace(best, others=tuple(c for c in curves if c is not best))


def arc_table(model: QuadraticModel, u0: float, u1: float, step: float = 0.25):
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
    uu, s = arc_table(model, u_entry, u_end)
    if s[-1] < length_px:
        raise ValueError(
            f"inserted length ({length_px:.0f} px) is longer than the needle curve inside the image "
            f"({s[-1]:.0f} px from the entry): check inserted_length_m and the pixel spacing"
        )
    return float(np.interp(length_px, s, uu))


