r"""The needle's tip along a fitted curve: where the needle's own evidence ends (``method="ridge"``).

On real B-mode frames the tip is often the faintest part of the needle (the
shaft's echo falls along it, with depth and with the angle to the beam), and
past it the curve's extrapolation meets whatever lies there: a container wall
or fascia longer and brighter than the needle, their reverberations, the
needle's own shadow. A threshold relative to the shaft then stops short of a
faint tip, and a rule "follow the profile across gaps" runs on into the next
bright line. Here (:func:`tip_profile`, :func:`change_point`):

1. **Evidence profile** (:func:`side_evidence`). Along the curve, one sample
   per working pixel of arc from the entry to the scan region's edge: the
   smoothed image at the curve minus its value ``d`` (two radii plus the
   smoothing) to the side, over the image's noise, smoothed along over one
   needle diameter. A bright needle is measured against the side above it
   (towards the probe: its reverberations and its shadow lie below), a dark
   one against the nearer in grey of its two sides.
2. **Background statistics** (:func:`background`). The same statistic on
   copies of the curve shifted across by 3, 5, 7, ... times ``d`` (inside the
   region): its median ``m`` and robust SD ``s`` (1.4826 MAD) are the frame's
   background, and the profile becomes ``z = (e - m) / s``. A faint tip
   counts as long as it stands out of the background.
3. **Foreign structure.** A sample is not the needle's, and carries no
   weight, when its reference side is as bright as the needle (the median
   centre brightness over the inliers: a wall above the curve says nothing
   of the needle), or when it is bright (``z > TIP_THRESHOLD``) and either
   as bright as the needle with the ridge there not aligned with the curve
   (the Hessian's eigenvector, :func:`.ridge.ridge_strength`, averaged over a
   diameter, more than ``TIP_ALIGN_DEG`` off: the needle's ridge follows the
   curve, a wall crossing it does not), or within a needle radius plus the
   fit's residual of an *interface*: another fitted curve whose run spans
   the region wall to wall (a wall continuing beyond the tip at a small
   angle is aligned with the curve, but it is a line of its own). Foreign
   runs closer than a diameter are one.
4. **One change point.** With increments ``z - theta`` on the known samples
   (0 on foreign ones and in the border band), ``theta = max(TIP_THRESHOLD,
   TIP_FRACTION x`` the needle's median ``z)``, the tip is where their
   cumulative sum from the entry is largest: the maximum-likelihood change
   point of a mean shift from the needle down to the background. A short
   gap (a speckle null, a wall the needle passes through) is crossed when
   the needle's evidence beyond it outweighs it; background beyond the tip
   only lowers the sum. When foreign samples follow the peak, the tip lies
   somewhere among them and the image cannot say where: along an interface
   within ``TIP_ALIGN_DEG`` of the curve the tip is the peak (the interface,
   not the needle, goes on), across a structure that crosses the curve it is
   the middle of the foreign run (the least worst error).
5. **The needle's shadow** (:func:`shadow_evidence`, bright needles only).
   A metal needle shadows the tissue beyond it along the beam, and the
   shadow ends where the needle ends: a cue to the tip independent of its
   echo, which may have faded into the background there. Along the curve,
   the median over the band ``SHADOW_BAND_RADII`` beyond it along the beam
   (past the needle's lower wall and its reverberations; down the columns,
   or away from the sector's apex, :func:`.region.sector_apex`) of how much
   darker it is than the tissue's mean at the same depth, over the noise,
   averaged over a diameter along; in background SDs from the same
   statistic on copies of the curve shifted up clear of the band. A known
   sample whose shadow evidence reaches ``SHADOW_THRESHOLD`` counts as the
   needle in step 4 (its increment at least ``SHADOW_CREDIT``), however
   faint its echo. Real shadows are partial, fade with depth, and are
   absent when the needle runs nearly along the beam or lies in a bright,
   speckle-poor region: the cue is used only when the shaft itself shadows
   (the median over the inliers' span reaches the threshold), so without a
   shadow the tip is step 4's alone. A wall below the tip is bright, not
   dark (no shadow evidence), and foreign samples stay foreign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from .needle_fit import QuadraticModel, arc_table
from .region import sector_apex
from .segment_kernel import sample

__all__ = ["TIP_THRESHOLD", "TIP_ALIGN_DEG", "SHADOW_THRESHOLD", "TipProfile", "side_evidence", "background",
           "shadow_evidence", "tip_profile", "change_point"]

#: Evidence above the frame's background (in background SDs) that a sample of the needle must exceed on balance.
TIP_THRESHOLD = 1.5

#: Largest angle between the ridge's direction and the curve for a bright sample to be the needle's, degrees.
TIP_ALIGN_DEG = 15.0

#: Fraction of the needle's median evidence the threshold rises to when that is higher (a bright needle's
#: blurred end is not more needle); the tip may be this much fainter than the shaft.
TIP_FRACTION = 0.3

#: Copies of the curve, each side, that sample the frame's background (step 2).
BACKGROUND_COPIES = 6

#: The band below the needle whose darkness is its acoustic shadow (step 5): from and to this many needle
#: radii beyond the curve, along the beam (past the needle's lower wall and its reverberations).
SHADOW_BAND_RADII = (4.0, 12.0)

#: Shadow evidence (background SDs) above which a sample counts as the needle whatever its echo (step 5).
SHADOW_THRESHOLD = 1.5

#: Increment over the threshold a shadowed sample adds to the change point's sum (step 5): it counts as
#: needle, no more (a long shadow does not outweigh the echo's evidence elsewhere).
SHADOW_CREDIT = 0.5


@dataclass(frozen=True)
class TipProfile:
    """Samples along the curve from the start (steps 1–3 and 5).

    ``u``; ``z`` (background SDs); ``foreign`` (step 3); ``known`` (counted:
    not foreign, outside the border band); ``inside`` the region; ``along``:
    on an interface aligned with the curve; ``level``: the needle's median
    ``z`` over its inliers' span; ``shadow``: the shadow evidence (step 5,
    background SDs; None: not measured, as 0 everywhere).
    """

    u: np.ndarray
    z: np.ndarray
    foreign: np.ndarray
    known: np.ndarray
    inside: np.ndarray
    along: np.ndarray
    level: float
    shadow: np.ndarray | None = None


@dataclass(frozen=True)
class _Sides:
    """Along a path, in noise levels and the needle's polarity: the contrast against the reference side
    (smoothed along), the centre's and the reference side's brightness over the frame's level."""

    contrast: np.ndarray
    centre: np.ndarray
    side: np.ndarray


def _path(geo, model: QuadraticModel, u0: float, u1: float):
    """Samples from u0 towards u1, one per working px of arc: u, v and the unit normal (nu, nv) in crop px."""
    uu, s = arc_table(model, u0, u1, step=0.5)
    grid = np.arange(0.0, s[-1] + 1e-9, float(geo.f))
    ug = np.interp(grid, s, uu)
    slope = model.slope(ug)
    norm = np.sqrt(1.0 + slope**2)
    return ug, model(ug), -slope / norm, 1.0 / norm


def _offset(geo) -> float:
    """Distance from the curve to the side samples, crop px: two radii plus the smoothing."""
    return (2.0 * geo.rw + max(0.5, 0.5 * geo.rw)) * geo.f


def side_evidence(geo, smoothed, ug, vg, nu, nv, sign: float, noise: float, level: float) -> _Sides:
    """Step 1 along the samples ``(ug, vg)`` with unit normals ``(nu, nv)`` (arrays, the path along the last axis).

    A bright needle is measured against the side above it (towards the
    probe: its reverberations and its shadow lie below, and under a convex
    probe the shadow fans out beyond the tip), a dark one against the nearer
    in grey of its two sides. Contrast and centre are smoothed along over
    one needle diameter, the side's brightness is its largest value over
    that window (in noise levels over the frame's ``level``, in the needle's
    polarity).
    """
    d = _offset(geo)
    width = max(1, int(round(2.0 * geo.rw)))
    offsets = np.array((0.0, -d) if sign > 0 else (0.0, -d, d))  # the centre, the side above (v grows downwards), below
    offsets = offsets.reshape((-1,) + (1,) * np.ndim(ug))  # along a new first axis
    r, c = geo.uv_to_rc(ug + offsets * nu, vg + offsets * nv)
    at = sign * (sample(smoothed, r, c).reshape(r.shape) - level) / noise  # one call for all: samples are pointwise
    centre = at[0]
    side = at[1] if sign > 0 else np.maximum(at[1], at[2])
    return _Sides(ndi.uniform_filter1d(centre - side, width, axis=-1, mode="nearest"),
                  ndi.uniform_filter1d(centre, width, axis=-1, mode="nearest"),
                  ndi.maximum_filter1d(side, width, axis=-1, mode="nearest"))


def _depth(geo, ug, vg) -> np.ndarray:
    """The region's border distance (working px) at the samples' nearest pixels; -inf off the image."""
    r, c = geo.uv_to_rc(ug, vg)
    ri, ci = np.round(r).astype(int), np.round(c).astype(int)
    ok = (ri >= 0) & (ri < geo.mask.shape[0]) & (ci >= 0) & (ci < geo.mask.shape[1])
    depth = np.full(ri.shape, -np.inf)
    depth[ok] = geo.dist[ri[ok], ci[ok]]
    return depth


def _inside(geo, ug, vg, margin: float) -> np.ndarray:
    """Samples more than ``margin`` working px inside the region."""
    return _depth(geo, ug, vg) > margin


def background(geo, smoothed, path, sign, noise, level, needle_level):
    """Step 2: (median, robust SD) of the contrast on shifted copies of the curve; (0, 1) when too few samples.

    ``path`` is the curve's (u, v, nu, nv) (:func:`_path`); the copies are shifted in ``v`` (the same
    polynomial plus a constant: the same normals). Samples whose reference side is as bright as the needle
    (a wall, the needle itself) are left out.
    """
    ug, vg, nu, nv = path
    d = _offset(geo)
    shifts = d * np.array([side * (3 + 2 * j) for j in range(BACKGROUND_COPIES) for side in (1.0, -1.0)])
    ug2, vg2 = np.broadcast_to(ug, (shifts.size, ug.size)), vg[None, :] + shifts[:, None]
    ok = _inside(geo, ug2, vg2, geo.band_w + d / geo.f)
    kept = np.flatnonzero(ok.any(axis=1))  # a copy wholly outside counts for nothing (each is filtered alone)
    sides = side_evidence(geo, smoothed, ug2[kept], vg2[kept], nu, nv, sign, noise, level)
    vals = sides.contrast[ok[kept] & (sides.side < needle_level)]
    if vals.size < 20:
        return 0.0, 1.0
    med = float(np.median(vals))
    sd = 1.4826 * float(np.median(np.abs(vals - med)))
    return med, max(sd, 1e-6)


def _depth_reference(geo, smoothed, apex, noise, level):
    """Step 5: the tissue's mean brightness at each depth along the beam (working px from the top row, or from the
    sector's apex) over the region, each pixel capped at ``level`` + 3 noise levels (a wall or the needle in a
    row barely moves it); returned with the depth of points ``(r, c)``."""
    capped = np.minimum(smoothed, level + 3.0 * noise)
    if apex is None:  # the rows' means
        count = np.count_nonzero(geo.mask, axis=1)
        have = np.flatnonzero(count > 0)
        if have.size == 0:
            return None
        ref = np.where(geo.mask, capped, 0.0).sum(axis=1)[have] / count[have]
        return lambda r, c: np.interp(r, have, ref)
    rr, cc = np.nonzero(geo.mask)
    if rr.size == 0:
        return None
    vals = capped[rr, cc]
    depth = lambda r, c: np.hypot(r - apex[0], c - apex[1])  # noqa: E731
    k = np.floor(depth(rr, cc)).astype(int)
    k -= k.min()
    count = np.bincount(k)
    ref = np.bincount(k, vals) / np.maximum(count, 1)
    have = np.flatnonzero(count > 0)
    ref = np.interp(np.arange(ref.size), have, ref[have])
    k0 = float(np.floor(depth(rr, cc)).min())
    return lambda r, c: np.interp(depth(r, c) - k0, np.arange(ref.size), ref)


def shadow_evidence(geo, smoothed, ug, vg, reference, apex, noise):
    """Step 5 along the samples ``(ug, vg)`` (arrays, the path along the last axis): (evidence, measurable).

    The evidence is how much darker than the tissue at the same depth
    (``reference``, :func:`_depth_reference`) the band ``SHADOW_BAND_RADII``
    beyond the curve along the beam is (down the columns, or away from the
    sector's ``apex``), in noise levels, averaged over the band and over one
    needle diameter along (seven samples across the band). Measurable: both
    ends of the band lie in the (convex) region.
    """
    r, c = geo.uv_to_rc(ug, vg)
    if apex is None:
        br, bc = np.ones_like(r), np.zeros_like(c)
    else:
        dr, dc = r - apex[0], c - apex[1]
        norm = np.maximum(np.hypot(dr, dc), 1e-9)
        br, bc = dr / norm, dc / norm
    lo, hi = SHADOW_BAND_RADII
    t = np.linspace(lo * geo.rw, hi * geo.rw, 7)
    pr, pc = r[..., None] + t * br[..., None], c[..., None] + t * bc[..., None]
    vals = sample(smoothed, pr, pc).reshape(pr.shape)
    ok = np.ones(r.shape, dtype=bool)
    for k in (0, -1):  # the band's two ends inside: the whole band (the region is convex)
        ri, ci = np.round(pr[..., k]).astype(int), np.round(pc[..., k]).astype(int)
        inside = (ri >= 0) & (ri < geo.mask.shape[0]) & (ci >= 0) & (ci < geo.mask.shape[1])
        inside[inside] = geo.mask[ri[inside], ci[inside]]
        ok &= inside
    dark = np.median(reference(pr, pc) - vals, axis=-1) / noise  # the median: a wall crossing the band is not light
    width = max(1, int(round(2.0 * geo.rw)))
    return ndi.uniform_filter1d(dark, width, axis=-1, mode="nearest"), ok


def _shadow(geo, smoothed, path, noise, level):
    """Step 5: the shadow evidence along the curve in background SDs (the same statistic on copies of the
    curve shifted up, as in step 2, gives its median and robust SD); 0 where the band leaves the region."""
    ug, vg, _, _ = path
    apex = sector_apex(geo.mask)
    reference = _depth_reference(geo, smoothed, apex, noise, level)
    if reference is None:
        return np.zeros(ug.size)
    dark, ok = shadow_evidence(geo, smoothed, ug, vg, reference, apex, noise)
    # copies above the curve, clear of it by the band's length: below the needle its shadow goes on, and
    # nearer above it the needle itself lies in their band
    d = _offset(geo)
    shifts = -(SHADOW_BAND_RADII[1] + 1.0) * geo.radius_px - d * np.arange(2 * BACKGROUND_COPIES)
    step = max(1, ug.size // 100)  # a hundred samples per copy are plenty for two statistics
    ug2 = np.broadcast_to(ug[::step], (shifts.size, ug[::step].size))
    vg2 = vg[None, ::step] + shifts[:, None]
    dark2, ok2 = shadow_evidence(geo, smoothed, ug2, vg2, reference, apex, noise)
    vals = dark2[ok2 & _inside(geo, ug2, vg2, geo.band_w)]
    if vals.size < 20:
        return np.zeros(ug.size)
    med = float(np.median(vals))
    sd = max(1.4826 * float(np.median(np.abs(vals - med))), 1e-6)
    return np.where(ok, (dark - med) / sd, 0.0)


def _aligned(geo, normals, ug, vg, nu, nv) -> np.ndarray:
    """Step 3: the ridge's normal (Hessian eigenvector) within TIP_ALIGN_DEG of the curve's, over one diameter."""
    nr, nc = normals
    r, c = geo.uv_to_rc(ug, vg)
    ri = np.clip(np.round(r).astype(int), 0, nr.shape[0] - 1)
    ci = np.clip(np.round(c).astype(int), 0, nr.shape[1] - 1)
    cr, cc = (nv, nu) if geo.axis == "x" else (nu, nv)  # the curve's normal as (row, col)
    cos = nr[ri, ci] * cr + nc[ri, ci] * cc
    width = max(1, int(round(2.0 * geo.rw)))
    mean_cos2 = ndi.uniform_filter1d(2.0 * cos * cos - 1.0, width, mode="nearest")  # cos 2 Delta: no sign ambiguity
    return mean_cos2 >= math.cos(2.0 * math.radians(TIP_ALIGN_DEG))


def _on_interface(geo, interfaces, model, ug, vg):
    """Step 3: samples within a needle radius (plus the fit's residual) of an interface's inlier stretch,
    and those of them where the interface runs within TIP_ALIGN_DEG of the curve."""
    on = np.zeros(ug.size, dtype=bool)
    along = np.zeros(ug.size, dtype=bool)
    band = geo.radius_px + max(2.0, 0.8 * geo.f)
    heading = np.arctan(model.slope(ug))
    for other, lo, hi in interfaces:
        near = (ug >= lo - geo.run_gap) & (ug <= hi + geo.run_gap) & (other.residuals(ug, vg) <= band)
        on |= near
        along |= near & (np.abs(np.arctan(other.slope(ug)) - heading) < math.radians(TIP_ALIGN_DEG))
    return on, along


def tip_profile(geo, smoothed, normals, model, u0, u1, sign, noise, span, interfaces=()) -> TipProfile:
    """Steps 1–3 and 5 from ``u0`` towards ``u1``.

    ``normals`` are the ridge filter's (n_row, n_col) on the working grid,
    ``span`` the (u_min, u_max) of the needle's inliers (the needle's level
    is their median) and ``interfaces`` the (model, u_lo, u_hi) of other
    curves that span the region.
    """
    path = _path(geo, model, u0, u1)
    ug, vg, nu, nv = path
    valid = geo.valid[::2, ::2]
    level = float(np.median(smoothed[::2, ::2][valid])) if np.any(valid) else float(np.median(smoothed))
    on = (ug >= span[0]) & (ug <= span[1])
    sides = side_evidence(geo, smoothed, ug, vg, nu, nv, sign, noise, level)
    needle_level = float(np.median(sides.centre[on] if np.count_nonzero(on) >= 3 else sides.centre))
    med, sd = background(geo, smoothed, path, sign, noise, level, needle_level)
    z = (sides.contrast - med) / sd
    bright = z > TIP_THRESHOLD
    aligned = _aligned(geo, normals, ug, vg, nu, nv)
    crossing = bright & (sides.centre >= needle_level) & ~aligned
    on_interface, along = _on_interface(geo, interfaces, model, ug, vg)
    interface = bright & on_interface
    foreign = (sides.side >= needle_level) | crossing | interface
    width = max(1, int(round(2.0 * geo.rw)))
    foreign = ndi.binary_closing(np.pad(foreign, width), np.ones(width, dtype=bool))[width:-width]  # one structure, not a few
    depth = _depth(geo, ug, vg)
    known = ~foreign & (depth > geo.band_w)
    zl = z[on & known]
    shadow = _shadow(geo, smoothed, path, noise, level) if sign > 0 else None  # a dark (camera) needle casts none
    if shadow is not None:  # no cue unless the shaft shadows: parallel to the beam, a bright region, no needle
        sl = shadow[on & known & (shadow != 0.0)]
        if sl.size < 3 or float(np.median(sl)) < SHADOW_THRESHOLD:
            shadow = None
    return TipProfile(ug, z, foreign, known, depth > 1.0, interface & along,
                      float(np.median(zl)) if zl.size >= 3 else 0.0, shadow)


def change_point(profile: TipProfile) -> float | None:
    """Step 4: the ``u`` where the summed ``z - threshold`` over known samples (up to leaving the region) peaks.

    The threshold is ``max(TIP_THRESHOLD, TIP_FRACTION x profile.level)``;
    a sample whose ``shadow`` reaches ``SHADOW_THRESHOLD`` adds at least
    ``SHADOW_CREDIT`` (step 5).
    When the peak is followed by foreign samples (the curve runs into a
    structure of its own), the needle may go on inside it: the tip is the
    middle of that stretch when the structure crosses the curve, the peak
    itself when it runs along it (an interface within ``TIP_ALIGN_DEG``: it,
    not the needle, goes on). None when the sum never rises above zero.
    """
    first = np.flatnonzero(profile.inside)
    if first.size == 0:
        return None
    out = np.flatnonzero(~profile.inside[first[0]:])  # the samples before the region's edge do not count
    n = int(first[0] + out[0]) if out.size else profile.u.size
    theta = max(TIP_THRESHOLD, TIP_FRACTION * profile.level)
    inc = profile.z[:n] - theta
    if profile.shadow is not None:  # step 5: a shadowed sample is the needle's, however faint its echo
        inc = np.where(profile.shadow[:n] >= SHADOW_THRESHOLD, np.maximum(inc, SHADOW_CREDIT), inc)
    total = np.cumsum(np.where(profile.known[:n], inc, 0.0))
    k = int(np.argmax(total))  # the first of equal sums: foreign samples after it add nothing
    if total[k] <= 0:
        return None
    j = k
    while j + 1 < n and profile.foreign[j + 1]:
        j += 1
    if j == k or np.any(profile.along[k + 1 : j + 1]):
        return float(profile.u[k])
    return float(0.5 * (profile.u[k] + profile.u[j]))
