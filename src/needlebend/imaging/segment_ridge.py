r"""The needle in a real longitudinal frame: ridge evidence inside the scan region, judged RANSAC curves.

``segment(..., method="ridge")`` (the default). On real B-mode frames the
papers' Sobel candidates (:mod:`.segment_paper`) are dominated by the scan
region's border, container walls and the bottom line; here:

1. The image is cut to the scan region (:mod:`.region`, or the user's ROI)
   and reduced so that the needle radius spans ~1.5–3 px (:func:`.ridge.work_scale`).
2. Candidate points are ridge centres with a two-sided contrast
   (:mod:`.ridge`) at least :data:`MIN_POINT_EVIDENCE` noise levels, outside a band of
   ``border_band`` px along the region's border (the border is a step edge,
   and a bright line along it -- the bottom edge, a wall against the probe --
   is not a needle).
3. Sequential RANSAC (:func:`.needle_fit.fit_needle`; a curve's inliers are
   cut where a gap along it exceeds ``run_gap`` = max(12, 4 r) px) with a *judge*: a curve
   is rejected when most of its inliers hug the region's border (within
   ``hug`` px) or when it spans the region wall to wall (both ends of its
   run within ``wall_reach`` px of the region's edge along the curve: walls,
   skin, the water surface and fascia cross the whole field of view, the
   needle ends inside it -- so a needle whose tip comes that close to the
   far edge is refused too, unless its entry is given); the same when all the model's inliers, before the cut to
   one run, reach both edges and cover :data:`WALL_COVERAGE` of each stretch
   beyond the run: a wall interrupted by the needle's shadow; not applied to curves through a given entry, which may
   reach across the image). Without a given entry a curve that starts at the region's edge
   (within ``reach``) counts fully and any other 0.6 times (the needle enters
   from outside the field of view). The best judged score wins.
4. No needle when no curve survives, when the needle's mean evidence is
   below :data:`MIN_EVIDENCE` or when its inliers cover less than
   :data:`MIN_COVERAGE` of its span. Confidence:
   ``coverage * min(1, snr / (2 MIN_EVIDENCE))``.
5. The curve is moved across to the needle's centre at full resolution,
   piece by piece, and refitted (:func:`_recentred`, :func:`_centre_offsets`:
   one radius below the upper edge of a bright needle, whose reverberation
   tail and shadow lie below it and pull the ridge filter's centre down; the
   middle of a dark one).
6. The tip without an inserted length (:mod:`.ridge_tip`): the change
   point of the needle's evidence profile along the curve (against the side
   above a bright needle, both sides of a dark one), in SDs of the same
   profile on shifted copies of the curve (the frame's background); samples
   on foreign structure -- a reference side as bright as the needle, a
   bright ridge crossing the curve at more than 15 degrees, another fitted
   curve that spans the region (an interface) -- count for nothing, and an
   interface never extends the needle. The far end of the inliers when the
   evidence never rises above the threshold. With a given entry the
   interfaces are found first, by a sequential fit without it
   (:func:`_walls`), and their points weigh nothing in the fit through the
   entry (every curve of that fit passes through the entry, and a wall's
   points would draw it there).

Without a given entry, a needle whose entry and tip (steps 5-6) lie within
``wall_reach`` of both edges of the region is a wall after all: no needle.

Entry without a given one: on the side of the curve's end nearer to the
region's edge; when that end is within ``snap`` px of it (the border band, a
diameter and a quarter gap), the point where the curve meets the edge, else
where the contrast profile begins (step 6 walked back from the far end).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from .needle_fit import _GELSD, Curve, QuadraticModel, fit_needle, polyfit2  # _GELSD: numpy's lstsq gufunc or None
from .region import border_distance
from .ridge import image_noise, needle_sigmas, reduce, ridge_points, ridge_strength, work_scale
from .ridge_tip import change_point, tip_profile
from .segment_kernel import gaussian, sample

__all__ = ["RidgeCurve", "ridge_curve", "MIN_EVIDENCE", "MIN_COVERAGE"]

#: Least evidence (two-sided contrast over noise) of a candidate point.
MIN_POINT_EVIDENCE = 1.5

#: Mean two-sided contrast of the needle's inliers, in noise levels, below which there is no needle.
MIN_EVIDENCE = 3.0

#: Fraction of the stretches beyond a curve's run (up to the region's edges) that its other inliers must
#: cover for a wall broken by a shadow (the needle's, above it) to count as wall to wall.
WALL_COVERAGE = 0.6

#: Least fraction of the needle's span (its inliers' extent along u, in bins of one working pixel) holding inliers.
MIN_COVERAGE = 0.7


@dataclass(frozen=True)
class RidgeCurve:
    """The needle found by :func:`ridge_curve`, in (u, v) pixels of the cropped image."""

    curve: Curve
    polarity: str
    snr: float
    coverage: float
    confidence: float
    u_entry: float
    direction: float
    u_tip: float | None


class _Geometry:
    """The working grid: scale, region mask and border distance, and pixel <-> working conversions."""

    def __init__(self, img, mask, h, settings, axis):
        self.radius_px = settings.needle_radius_m / h
        self.f = work_scale(self.radius_px)
        self.rw = self.radius_px / self.f
        self.axis = axis
        f = self.f
        self.work = reduce(img, f)
        wr, wc = self.work.shape
        self.mask = np.ascontiguousarray(mask[f // 2 :: f, f // 2 :: f][:wr, :wc])
        self.dist = border_distance(self.mask)
        self.band_w = math.ceil(3.2 * self.rw) + 1  # two widest ridge scales: the border's filter footprint
        self.valid = self.dist > self.band_w
        self.gap = max(20.0, 8.0 * self.radius_px)
        self.run_gap = max(12.0, 4.0 * self.radius_px)
        self.hug = (self.band_w * f) + 2.0 * self.radius_px + 6.0
        self.reach = self.hug + 0.5 * self.gap
        self.wall_reach = self.band_w * f + 0.5 * self.gap
        self.snap = self.band_w * f + 2.0 * self.radius_px + 0.25 * self.gap
        self.extent = img.shape[1] if axis == "x" else img.shape[0]

    def to_px(self, k):
        return self.f * np.asarray(k, dtype=float) + 0.5 * (self.f - 1)

    def to_work(self, p):
        return (np.asarray(p, dtype=float) - 0.5 * (self.f - 1)) / self.f

    def uv_to_rc(self, u, v):
        """Working (row, col) of crop pixels (u, v)."""
        x, y = (u, v) if self.axis == "x" else (v, u)
        return self.to_work(y), self.to_work(x)

    def inside_run(self, model: QuadraticModel, u_mid: float) -> tuple[float, float]:
        """The stretch of ``u`` around ``u_mid`` along which the curve stays inside the region."""
        uu = np.arange(0.0, self.extent, float(self.f))
        r, c = self.uv_to_rc(uu, model(uu))
        ri, ci = np.round(r).astype(int), np.round(c).astype(int)
        ok = (ri >= 0) & (ri < self.mask.shape[0]) & (ci >= 0) & (ci < self.mask.shape[1])
        ok[ok] = self.mask[ri[ok], ci[ok]]
        k = int(np.clip(np.searchsorted(uu, u_mid), 0, uu.size - 1))
        if not ok[k]:
            return float(u_mid), float(u_mid)
        before, after = np.flatnonzero(~ok[:k]), np.flatnonzero(~ok[k + 1 :])
        lo = int(before[-1]) + 1 if before.size else 0  # the run of samples inside around k
        hi = k + int(after[0]) if after.size else uu.size - 1
        return float(uu[lo]), float(uu[hi])


def _judge(geo: _Geometry, border_dist: np.ndarray, u_all: np.ndarray, entry_uv):
    """The factor of a curve (module docstring, step 3)."""

    def judge(curve: Curve) -> float:
        d = border_dist[curve.inliers]
        if np.mean(d < geo.hug) > 0.5:
            return 0.0  # hugs the border
        lo, hi = geo.inside_run(curve.model, 0.5 * (curve.u_min + curve.u_max))
        if entry_uv is None:  # a curve through a given entry is not a wall
            if curve.u_min - lo <= geo.wall_reach and hi - curve.u_max <= geo.wall_reach:
                return 0.0  # wall to wall
            us = u_all[curve.support]
            if us.min() - lo <= geo.wall_reach and hi - us.max() <= geo.wall_reach:
                # the line goes on beyond its run (a wall broken by a shadow), not speckle by chance beyond a tip
                beyond = [(a, b) for a, b in ((lo, curve.u_min - geo.run_gap), (curve.u_max + geo.run_gap, hi)) if b - a > 2 * geo.f]
                covered = [_coverage(us[(us >= a) & (us <= b)], a, b, geo.f) for a, b in beyond]
                if covered and min(covered) >= WALL_COVERAGE:
                    return 0.0  # wall to wall, broken by a shadow (the needle's, above it)
        if entry_uv is None and not (curve.u_min - lo <= geo.reach or hi - curve.u_max <= geo.reach):
            return 0.6
        return 1.0

    return judge


def _coverage(u: np.ndarray, u_from: float, u_to: float, step: float) -> float:
    """Fraction of the bins of ``step`` between ``u_from`` and ``u_to`` holding a point."""
    lo, hi = min(u_from, u_to), max(u_from, u_to)
    n = max(1, int(math.floor((hi - lo) / step)) + 1)
    bins = np.unique(np.clip(((u - lo) / step).astype(int), 0, n - 1))
    return float(bins.size) / n


def _spans(geo: _Geometry, curve: Curve) -> bool:
    """The curve's unbroken run reaches both edges of the region (within ``wall_reach``): an interface."""
    lo, hi = geo.inside_run(curve.model, 0.5 * (curve.u_min + curve.u_max))
    return curve.u_min - lo <= geo.wall_reach and hi - curve.u_max <= geo.wall_reach


def _walls(geo: _Geometry, u, v, w, settings, resid: float, entry_uv, refits: dict | None = None) -> list:
    """Up to two curves that span the region (walls, skin, the water surface), not through the given entry.

    Sequential RANSAC without the entry (through it, every curve fitted
    would pass through the entry and none be a wall); used with a given
    entry to keep a wall from making the needle's curve and to know where it
    crosses the needle (step 6). ``refits``: shared with the needle's fit (:func:`.needle_fit.fit_needle`).
    """
    if u.size < settings.min_inliers:
        return []
    try:
        found = fit_needle(u, v, w, geo.extent, dataclasses.replace(settings, max_curves=2), None, geo.radius_px,
                           judge=lambda c: float(_spans(geo, c)), residual_px=resid, gap_px=geo.run_gap, lead_px=geo.snap,
                           refits=refits)
    except ValueError:  # none spans the region
        return []
    eu, ev = entry_uv
    return [c for c in (found, *found.others) if c.score > 0 and abs(float(c.model(eu)) - ev) > settings.entry_tolerance_px]


def _interfaces(geo: _Geometry, curve: Curve, walls) -> tuple:
    """(model, u_lo, u_hi) of the fitted curves other than the needle that span the region (step 6):
    the sequential fit's other curves, and the ``walls`` found for a given entry (:func:`_walls`)."""
    others = [c for c in curve.others if _spans(geo, c)] + list(walls)
    return tuple((c.model, c.u_min, c.u_max) for c in others)


def _profile_tip(geo, smoothed, normals, curve, u_start, direction, sign, noise, interfaces) -> float | None:
    """Step 6 of the module docstring (:mod:`.ridge_tip`), from ``u_start`` towards the region's edge."""
    u_end = (geo.extent - 1.0) if direction > 0 else 0.0
    if abs(u_end - u_start) < 4:
        return None
    profile = tip_profile(geo, smoothed, normals, curve.model, u_start, u_end, sign, noise, (curve.u_min, curve.u_max), interfaces)
    return change_point(profile)


def _cross_profiles(crop, model: QuadraticModel, grids: list, t: np.ndarray, axis: str, sign: float):
    """Each piece's cross profile ``P(t)`` (rows of a float32 array, in the needle's polarity) and the median
    of ``sqrt(1 + p'(u)^2)`` over its samples ``u`` (``grids``, one array each).

    Consecutive pieces with as many samples are done together, as a (piece, t, u) block: bilinear samples
    are pointwise, and a mean (or median) along the last axis of a C-ordered block is each piece's own, so
    the values are those of each piece done alone.
    """
    prof, stretch = [], []
    for _, group in itertools.groupby(grids, key=len):
        uu = np.stack(list(group))
        vv, slope = model(uu), model.slope(uu)
        norm = np.sqrt(1.0 + slope**2)
        nu, nv = -slope / norm, 1.0 / norm
        pu = uu[:, None, :] + t[None, :, None] * nu[:, None, :]
        pv = vv[:, None, :] + t[None, :, None] * nv[:, None, :]
        vals = sample(crop, pv, pu) if axis == "x" else sample(crop, pu, pv)  # map_coordinates, order 1
        prof.append(sign * vals.reshape(pu.shape).mean(axis=2))
        stretch.append(np.median(norm, axis=1))
    return np.concatenate(prof), np.concatenate(stretch)


def _svd_failed(err, flag):
    raise np.linalg.LinAlgError("SVD did not converge in Linear Least Squares")  # np.linalg.lstsq's error


def _lstsq_each(lhs: np.ndarray, rows: np.ndarray, rcond: float) -> np.ndarray:
    """``np.linalg.lstsq(lhs, row, rcond)[0]`` for each row of ``rows``, bit for bit: (rows, columns of lhs).

    np.linalg.lstsq solves one right-hand side with numpy's LAPACK gufunc
    (``gelsd``); called once over a stack of the same matrix, the gufunc makes
    that very call for each row, without np.linalg.lstsq's ~8 us of Python
    around each (and under the same floating-point error handling). It is
    numpy's private API: where it is not there as expected, np.linalg.lstsq
    row by row.
    """
    b = np.asarray(rows) + 0.0
    if _GELSD is not None and b.ndim == 2 and b.shape[0] > 0:
        try:
            with np.errstate(call=_svd_failed, invalid="call", over="ignore", divide="ignore", under="ignore"):
                x = _GELSD(np.broadcast_to(lhs, (b.shape[0],) + lhs.shape), b.astype(np.float64)[:, :, None], rcond,
                           signature="ddd->ddid")[0]
            return x[:, :, 0]
        except TypeError:  # another signature
            pass
    return np.array([np.linalg.lstsq(lhs, y, rcond)[0] for y in b]).reshape(len(b), lhs.shape[1])


def _flank_lines(x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(slopes, intercepts) of ``np.polyfit(x, row, 1)`` for each row, bit for bit.

    np.polyfit's own steps (the column-scaled Vandermonde matrix, one
    ``lstsq`` per row with its ``rcond``), the matrix built once; a single
    ``lstsq`` of all rows as one right-hand side matrix would solve them
    differently in the last bits.
    """
    x = np.asarray(x) + 0.0
    lhs = np.vander(x, 2)
    scale = np.sqrt((lhs * lhs).sum(axis=0))
    lhs /= scale
    rcond = len(x) * np.finfo(x.dtype).eps
    coef = _lstsq_each(lhs, rows, rcond) / scale
    return coef[:, 0], coef[:, 1]


def _dark_offsets(prof: np.ndarray, t: np.ndarray, r: float) -> np.ndarray:
    """A dark needle's shift per profile row: the centroid, within 1.5 r, of ``P`` below the straight
    background line fitted to its flanks (2 r to 3 r on both sides); 0 without a bump."""
    flank = (np.abs(t) >= 2.0 * r) & (np.abs(t) <= 3.0 * r)
    slope_b, icpt = _flank_lines(t[flank], prof[:, flank])
    depth = prof - (icpt[:, None] + slope_b[:, None] * t[None, :])  # prof is sign * image: the needle is a positive bump
    core = np.abs(t) <= 1.5 * r
    wgt = np.ascontiguousarray(np.clip(depth[:, core], 0.0, None))  # (a mask on the columns may give F order)
    # row by row: a 1-D sum (pairwise) is what each piece's own sum was; numpy's sum along an axis may add
    # in another order
    total = np.array([row.sum() for row in wgt])
    moment = np.array([row.sum() for row in wgt * t[core]])
    with np.errstate(divide="ignore", invalid="ignore"):
        o = np.clip(moment / total, -r, r)
    return np.where(total <= 0, 0.0, o)  # (a NaN profile stays NaN)


def _bright_offset(score: np.ndarray, t: np.ndarray, step: float, r: float) -> float:
    """A bright needle's shift from one profile's masked gradient ``score``: one radius below the steepest
    rise (parabolic peak), within +-r; 0 when there is none."""
    j = int(np.argmax(score))
    if not np.isfinite(score[j]):
        return 0.0
    o = float(t[j])
    if 0 < j < t.size - 1 and np.isfinite(score[j - 1]) and np.isfinite(score[j + 1]):
        a, b, c = score[j - 1], score[j], score[j + 1]
        den = a - 2 * b + c
        if den < 0:
            o += step * 0.5 * (a - c) / den
    return float(np.clip(o + r, -r, r))  # the centre is one radius below the upper edge


def _centre_offsets(crop, model: QuadraticModel, pieces, axis: str, radius_px: float, sign: float) -> np.ndarray:
    """Across-curve shift (px, in v) that centres the curve on the needle, for each piece (u_lo, u_hi).

    The image is averaged along the piece into one cross profile ``P(t)``
    (``t`` along the normal, positive downwards). A bright (ultrasound)
    needle is centred one radius below its upper edge, the steepest rise of
    ``P`` within [-2r, r]: the upper wall's echo is its sharpest feature,
    while reverberations and the shadow lie below it and pull the ridge
    filter's centre down. A dark (camera) needle is symmetric: the centroid,
    within 1.5 r, of ``P`` below the straight background line fitted to its
    flanks (2 r to 3 r on both sides; an uneven light is a slope). The shift
    stays within +-r; 0 for a piece shorter than three samples (one per 2 px).
    """
    r = max(radius_px, 1.0)
    step = 0.5
    t = np.arange(-3.0 * r, 3.0 * r + 1e-9, step)
    grids = [np.arange(a, b + 1e-9, 2.0) for a, b in pieces]
    use = np.flatnonzero([g.size >= 3 for g in grids])
    offs = np.zeros(len(grids))
    if use.size == 0:
        return offs
    prof, stretch = _cross_profiles(crop, model, [grids[i] for i in use], t, axis, sign)
    if sign > 0:
        grad = np.gradient(ndi.gaussian_filter1d(prof, max(1.0, 0.25 * r / step), axis=1), step, axis=1)
        score = np.where((t >= -2.0 * r) & (t <= r), grad, -np.inf)
        o = np.array([_bright_offset(row, t, step, r) for row in score])
    else:
        o = _dark_offsets(prof, t, r)
    offs[use] = o * stretch
    return offs


def _recentred(crop, curve: Curve, axis: str, radius_px: float, sign: float, entry_uv=None) -> QuadraticModel:
    """The curve refitted through the needle's centre found piece by piece (:func:`_centre_offsets`).

    The span of the inliers is cut into pieces of ``max(6 r, 20)`` px; each
    piece's centre is shifted across by its own offset, and the quadratic is
    refitted to the shifted piece centres (pieces whose offset is more than
    ``r`` from the median are dropped), with a given entry weighing as much as
    all the pieces together. Fewer than four pieces (two with a given entry):
    one shift for all.
    """
    model = curve.model
    piece = max(6.0 * radius_px, 20.0)
    n = int((curve.u_max - curve.u_min) // piece)
    if n < (2 if entry_uv is not None else 4):
        c0, c1, c2 = model.coef
        return QuadraticModel((c0 + _centre_offsets(crop, model, [(curve.u_min, curve.u_max)], axis, radius_px, sign)[0], c1, c2))
    edges = np.linspace(curve.u_min, curve.u_max, n + 1)
    mids = 0.5 * (edges[1:] + edges[:-1])
    offs = _centre_offsets(crop, model, list(zip(edges[:-1], edges[1:])), axis, radius_px, sign)
    keep = np.abs(offs - np.median(offs)) <= radius_px
    if keep.sum() < (2 if entry_uv is not None else 3):
        c0, c1, c2 = model.coef
        return QuadraticModel((c0 + float(np.median(offs)), c1, c2))
    uu, vv, ww = mids[keep], model(mids[keep]) + offs[keep], np.ones(int(keep.sum()))
    if entry_uv is not None:  # the given entry is on the needle: it weighs as much as all the pieces
        uu, vv, ww = np.r_[uu, entry_uv[0]], np.r_[vv, entry_uv[1]], np.r_[ww, float(keep.sum())]
    coef = polyfit2(uu, vv, w=np.sqrt(ww))  # np.polynomial.polynomial.polyfit(uu, vv, 2, w=...), bit for bit
    return QuadraticModel(coef) if np.all(np.isfinite(coef)) else model


def _entry_side(geo: _Geometry, curve: Curve, entry_uv):
    """(u_entry, direction): the given entry, else the region's edge next to the nearer end (None when too far)."""
    if entry_uv is not None:
        u_entry = float(entry_uv[0])
        return u_entry, (1.0 if abs(curve.u_max - u_entry) >= abs(u_entry - curve.u_min) else -1.0)
    lo, hi = geo.inside_run(curve.model, 0.5 * (curve.u_min + curve.u_max))
    d_lo, d_hi = curve.u_min - lo, hi - curve.u_max
    if d_lo <= d_hi:
        return (lo if d_lo <= geo.snap else None), 1.0
    return (hi if d_hi <= geo.snap else None), -1.0


def ridge_curve(img, mask, h: float, axis: str, entry_uv, polarity: str, settings) -> RidgeCurve:
    """Steps 1–6 of the module docstring on the cropped image ``img`` and its region ``mask``.

    Raises
    ------
    NoNeedle
        (a ValueError) with the reason, when there is no needle.
    """
    from .longitudinal import NoNeedle

    geo = _Geometry(img, mask, h, settings, axis)  # reduce() sums integer frames exactly
    smoothed = gaussian(geo.work, max(0.5, 0.5 * geo.rw))  # ndi.gaussian_filter's, bit for bit
    noise = image_noise(smoothed, geo.rw, geo.mask)
    tries = ("dark", "bright") if polarity == "auto" else (polarity,)
    resid = max(float(settings.residual_px), 0.8 * geo.f)
    best, reasons = None, []
    strengths = ridge_strength(geo.work, needle_sigmas(geo.rw), tries)
    found = {pol: ridge_points(geo.work, geo.rw, pol, geo.valid, MIN_POINT_EVIDENCE, noise, smoothed=smoothed,
                               strength=strengths[pol]) for pol in tries}
    # the polarity with more evidence first: its needle bounds the other's search (a curve scores at
    # most the evidence of all its points), as in the papers' pipeline
    for pol in sorted(tries, key=lambda p: -float(np.sum(found[p].evidence))):
        pts = found[pol]
        x, y = geo.to_px(pts.cols), geo.to_px(pts.rows)
        u, v = (x, y) if axis == "x" else (y, x)
        if u.size < settings.min_inliers:
            reasons.append(f"too few {pol} line pixels in the scan region")
            continue
        border = geo.dist[pts.rows.astype(int), pts.cols.astype(int)] * geo.f
        floor = best[0].score if best is not None else 0.0
        walls, weight, refits = [], pts.evidence, {}
        if entry_uv is not None:  # a wall's points weigh nothing in the fit through the entry
            walls = _walls(geo, u, v, pts.evidence, settings, resid, entry_uv, refits)
            if walls:
                weight = pts.evidence.copy()
                weight[np.concatenate([c.support for c in walls])] = 0.0
        try:
            curve = fit_needle(u, v, weight, geo.extent, settings, entry_uv, geo.radius_px, min_score=floor,
                               judge=_judge(geo, border, u, entry_uv), residual_px=resid, gap_px=geo.run_gap, lead_px=geo.snap,
                               refits=refits)
        except ValueError:
            reasons.append(f"every {pol} line found hugs the scan region's border or spans it wall to wall"
                           + (" or misses the entry point" if entry_uv is not None else ""))
            continue
        if best is None or curve.score > best[0].score:
            best = (curve, pol, u, pts.evidence, walls)
    if best is None:
        raise NoNeedle("no needle found: " + "; ".join(reasons))
    curve, pol, u, evidence, walls = best
    snr = float(evidence[curve.inliers].sum()) / curve.inliers.size
    u_entry, direction = _entry_side(geo, curve, entry_uv)
    coverage = _coverage(u[curve.inliers], curve.u_min, curve.u_max, geo.f)
    if (curve.u_max - curve.u_min) * h < settings.min_extent_m:
        raise NoNeedle(f"no needle found: the best line is {(curve.u_max - curve.u_min) * h * 1e3:.1f} mm long "
                       f"(needs {settings.min_extent_m * 1e3:g} mm)")
    if snr < MIN_EVIDENCE:
        raise NoNeedle(f"no needle found: the best line stands only {snr:.1f} noise levels out (needs {MIN_EVIDENCE:g})")
    if coverage < MIN_COVERAGE:
        raise NoNeedle(f"no needle found: the best line is broken (line pixels along {100 * coverage:.0f} % of it, "
                       f"needs {100 * MIN_COVERAGE:g} %)")
    sign = 1.0 if pol == "bright" else -1.0
    curve = dataclasses.replace(curve, model=_recentred(np.asarray(img, dtype=np.float32), curve, axis, geo.radius_px, sign, entry_uv))
    normals, interfaces = strengths[pol][1:], _interfaces(geo, curve, walls)
    if u_entry is None:  # the needle starts inside the region: where its profile begins, walking back from the far end
        far = curve.u_max if direction > 0 else curve.u_min
        u_entry = _profile_tip(geo, smoothed, normals, curve, far, -direction, sign, noise, interfaces)
        if u_entry is None:
            u_entry = curve.u_min if direction > 0 else curve.u_max
    u_tip = _profile_tip(geo, smoothed, normals, curve, u_entry, direction, sign, noise, interfaces)
    if u_tip is None:  # the profile never rose above its threshold: the far end of the inliers
        u_tip = curve.u_max if direction > 0 else curve.u_min
    if entry_uv is None:
        lo, hi = geo.inside_run(curve.model, 0.5 * (curve.u_min + curve.u_max))
        if min(u_entry, u_tip) - lo <= geo.wall_reach and hi - max(u_entry, u_tip) <= geo.wall_reach:
            raise NoNeedle("no needle found: the best line, followed to its ends, spans the scan region wall to wall")
    confidence = float(np.clip(coverage, 0.0, 1.0) * min(1.0, snr / (2.0 * MIN_EVIDENCE)))
    return RidgeCurve(curve, pol, float(snr), float(coverage), confidence, float(u_entry), float(direction), u_tip)
