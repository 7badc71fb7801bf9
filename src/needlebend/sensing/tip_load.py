r"""Tip-load identification from axial-force recordings (Rossa et al. §V-C, eq. 15).

A short needle is pushed at constant speed through a thin sample of thickness
d_1. While the tip cuts (0 < d < d_1) the axial force at the base is the
axial cutting force P plus shaft friction b·d; once the tip has left the
sample the cutting force is gone and the force is the friction of the full
thickness, a plateau F_2 = b·d_1. Hence

.. math:: b = F_2 / d_1, \qquad P = F_1(d) - b\,d \quad (15), \qquad Q = P / \tan\beta,

with β the bevel angle and Q the transverse tip load used by the lumped
model. The paper averages several trials and reports the mean P and Q and the
standard deviation σ of Q (its Table I).

Choices made here where the paper is silent
------------------------------------------
* Only the insertion stroke is used: samples up to the deepest one (a
  retraction at the end of a recording is ignored).
* Exit detection (:func:`detect_exit`), in three steps. (1) The steepest
  fall of the force (Savitzky–Golay derivative over max(5 % of d_1, 2 mm) of
  depth, about a bevel length) locates it roughly; the plateau level is the
  median of the second half of the record after it, the cutting phase a
  least-squares line P + b·d through the force before it (up to the peak
  of the smoothed force or a smoothing length before the steepest fall,
  whichever is deeper: without friction that peak is a noise maximum
  anywhere in the cutting phase). (2) A first guess of the exit and of the
  fall's length from where the smoothed force crosses 90 % and 10 % of the
  way down to the plateau. (3) A least-squares fit of the shape of Rossa et al.
  Fig. 10 — a line up to the exit e, a straight fall to the plateau over a
  length ℓ (the bevel passing the exit surface), the plateau after — to the
  samples from the start of that line to the end of the record. The line
  and the plateau level are fitted jointly with e and ℓ (they enter
  linearly and are solved for at each (e, ℓ) of a grid around the guess,
  refined twice), so an error of the line of step (1) does not move the
  exit. On 2000 synthetic records over wide ranges of d_1, P, b (a quarter
  with b = 0), bevel length, rate and noise the exit comes out within
  0.12 mm (95 % within 0.007 mm); the largest errors, at the smallest
  falls, are close to the Cramér–Rao bound. The fall must exceed
  five times the plateau noise, else :class:`ValueError` asks for
  ``exit_depth``, which overrides the detection.
* The plateau is every sample deeper than the end of the fall plus half the
  fall's length (or exit + ``plateau_margin``; exit + d_1/4 when the exit is
  given); F_2 is its mean. b = F_2/d_1 uses the given thickness, as the paper
  does; the detected exit is reported so that a mismatch with d_1 shows.
* P is the mean of F_1(d) − b·d over the cutting window
  ``cutting_window`` = (0.25, 0.9) of the exit depth, which leaves out the
  puncture at the entry and the fall at the exit; its standard deviation
  over the window is reported as a check that P is constant, as assumed.
* The trial spread is the sample standard deviation (ddof = 1); with a
  single trial it is undefined (NaN; ``null`` in the CLI's JSON).

SI units: m, N, N/m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._checks import check_positive
from .recordings import AxialForceRecording, savgol

__all__ = ["TipLoadSummary", "TipLoadTrial", "detect_exit", "identify_tip_load", "identify_trial"]

_DROP_SIGMAS = 5.0
_LOCATE_WINDOW = 2e-3  # m: smoothing to locate the fall, about a bevel length


@dataclass(frozen=True)
class TipLoadTrial:
    """Tip loads identified from one axial-force recording.

    Attributes
    ----------
    friction_per_length : float
        b = F_2/d_1, N/m.
    plateau_force : float
        F_2, N, mean force after the exit.
    exit_depth : float
        Exit depth used, m.
    exit_detected : bool
        False if ``exit_depth`` was given.
    axial_force : float
        P, N (eq. 15, mean over the cutting window).
    axial_force_spread : float
        Standard deviation of F_1(d) − b·d over the cutting window, N.
    transverse_load : float
        Q = P/tan β, N.
    source : str
    plateau_start : float
        Depth from which F_2 is averaged, m.
    cutting_depths : (float, float)
        Depths between which P is averaged (the cutting window), m.
    """

    friction_per_length: float
    plateau_force: float
    exit_depth: float
    exit_detected: bool
    axial_force: float
    axial_force_spread: float
    transverse_load: float
    source: str = ""
    plateau_start: float = math.nan
    cutting_depths: tuple = (math.nan, math.nan)


@dataclass(frozen=True)
class TipLoadSummary:
    """Mean over trials, as Rossa et al. Table I.

    Attributes
    ----------
    friction_per_length : float
        Mean b, N/m.
    axial_force : float
        Mean P, N.
    transverse_load : float
        Mean Q, N.
    transverse_load_std : float
        σ of Q over trials (ddof = 1), N; NaN for one trial.
    trials : tuple of TipLoadTrial
    """

    friction_per_length: float
    axial_force: float
    transverse_load: float
    transverse_load_std: float
    trials: tuple

    @property
    def n_trials(self) -> int:
        return len(self.trials)


def _stroke(depth, force):
    d = np.asarray(depth, dtype=float).ravel()
    f = np.asarray(force, dtype=float).ravel()
    if d.shape != f.shape:
        raise ValueError(f"depth and force must have one length (got {d.size} and {f.size})")
    if d.size < 10:
        raise ValueError(f"axial recording must have at least 10 samples (got {d.size})")
    bad = ~(np.isfinite(d) & np.isfinite(f))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"axial recording must be finite (got depth {d[i]}, force {f[i]} at sample {i})")
    end = int(np.argmax(d)) + 1
    return d[:end], f[:end]


def _window(d, length):
    """Odd Savitzky–Golay window spanning about ``length`` of depth."""
    step = float(np.median(np.abs(np.diff(d)))) if d.size > 1 else 0.0
    n = int(round(length / step)) if step > 0 else 5
    n = max(5, n | 1)
    return min(n, d.size if d.size % 2 else d.size - 1)


@dataclass(frozen=True)
class _Fall:
    exit_depth: float  # where the force starts to fall, m
    fall_end: float  # where it has reached the plateau, m
    fall: float  # size of the fall, N
    noise: float  # robust σ of the plateau, N


def _crossing(d, fs, start, level):
    """First depth at or after index ``start`` where fs drops to ``level`` (interpolated)."""
    below = np.flatnonzero(fs[start:] <= level)
    if below.size == 0:
        return None
    j = start + int(below[0])
    if j == 0 or fs[j - 1] == fs[j]:
        return float(d[j])
    w = (fs[j - 1] - level) / (fs[j - 1] - fs[j])
    return float(d[j - 1] + w * (d[j] - d[j - 1]))


def _detect_fall(d, f, d1) -> _Fall:
    inside = np.flatnonzero(d > 0)
    if inside.size < 5:
        raise ValueError(
            f"axial recording must reach past the entry surface, depth > 0 (got max {d.max() * 1e3:g} mm)"
        )
    # locate the fall with a wide window (about a bevel length), then measure
    # it on a lighter smoothing
    wide = _window(d, max(0.05 * d1, _LOCATE_WINDOW))
    slope = savgol(f, wide, 2, deriv=1)  # per sample: steady depth step
    i_fall = int(inside[np.argmin(slope[inside])])
    win = _window(d, 0.05 * d1)
    fs = savgol(f, win, min(2, win - 1))
    d_fall = float(d[i_fall])
    tail = d >= d_fall + 0.5 * (d[-1] - d_fall)
    if tail.sum() < 5:
        raise ValueError(
            f"axial recording must go on past the exit until the force levels off "
            f"(got {int(tail.sum())} samples after {d_fall * 1e3:.3g} mm)"
        )
    level = float(np.median(f[tail]))
    noise = 1.4826 * float(np.median(np.abs(f[tail] - level)))
    before = np.flatnonzero((d >= d_fall - 0.5 * d1) & (np.arange(d.size) <= i_fall))
    i_pk = int(before[np.argmax(fs[before])])
    # the cutting phase, for the first guess: a least-squares line P + b·d
    # through the raw force, well clear of the fall. Without friction the
    # peak of the smoothed force is a noise maximum anywhere in the cutting
    # phase, so the line runs at least to a smoothing length before the
    # steepest fall, not only to that peak.
    loc = max(0.05 * d1, _LOCATE_WINDOW)
    pre = (d >= max(0.25 * d_fall, d_fall - 0.5 * d1 - loc)) & (d <= max(d[i_pk], d_fall - loc) - 0.5 * loc)
    line = np.polyfit(d[pre], f[pre], 1) if pre.sum() >= 5 else np.array([0.0, float(fs[i_pk])])
    # first guess of the fall from level crossings, from a peak level that is
    # neither the noisy maximum (biased up) nor the line past the corner
    peak = min(float(np.polyval(line, d[i_pk])), float(fs[i_pk]))
    fall = peak - level
    if fall <= _DROP_SIGMAS * max(noise, 1e-12):
        raise ValueError(
            f"axial force must fall clearly when the tip exits, else give the exit depth "
            f"(got a fall of {fall:.3g} N against noise {noise:.3g} N)"
        )
    d90 = _crossing(d, fs, i_pk, level + 0.9 * fall)
    d10 = _crossing(d, fs, i_pk, level + 0.1 * fall)
    if d90 is None or d10 is None:  # pragma: no cover - the tail lies below both levels
        raise ValueError("axial force must fall to the plateau after the exit (got no crossing)")
    span = (d10 - d90) / 8.0  # the 90 %→10 % part is 8/10 of a linear fall
    e0, l0 = d90 - span, max(d10 - d90 + 2 * span, 1e-9)
    # the fit: the cutting phase from where the line above starts (clear of
    # the puncture) to the end of the record, the plateau included
    sel = d >= max(0.25 * e0, e0 - 0.5 * d1 - loc)
    step = float(np.median(np.abs(np.diff(d))))
    e, ell, top, _, bottom = _fit_fall(
        d[sel], f[sel], e0, l0, (e0 - 1.5 * l0, e0 + l0), (max(0.1 * l0, step), 3.0 * l0)
    )
    return _Fall(e, e + ell, top - bottom, noise)


def _fit_fall(x, y, e0, l0, e_range, l_range):
    """Least-squares fit of the shape of Rossa et al. Fig. 10 to the samples (x, y).

    The model is a line a + s·(x − e) up to the exit e, a straight fall from a
    to the plateau level c over [e, e + ℓ], the plateau c after. For given
    (e, ℓ) it is linear in (a, s, c), which are solved for exactly (variable
    projection), so the cutting line is fitted jointly with the corner and not
    fixed beforehand; with prefix sums each (e, ℓ) costs O(1). e and ℓ are
    searched on a grid over ``e_range`` × ``l_range`` (m), then on two
    successively finer grids around the best point. Returns (e, ℓ, a, s, c).
    """
    order = np.argsort(x, kind="stable")
    # scaled coordinates (X = (x − e0)/l0) and levels (y − y_ref) keep the
    # prefix sums well conditioned
    xs = (x[order] - e0) / l0
    y_ref = float(np.median(y))
    ys = y[order] - y_ref
    n = xs.size
    cum = [np.concatenate(([0.0], np.cumsum(v))) for v in (np.ones(n), xs, xs * xs, ys, xs * ys)]
    yy = float(np.sum(ys * ys))

    def sse(es, ls):
        """SSE and (a, s, c) over arrays es, ls (scaled)."""
        i1 = np.searchsorted(xs, es, side="left")
        i2 = np.searchsorted(xs, es + ls, side="left")
        n0, sx, sxx, sy, sxy = (c[i1] for c in cum)
        m, fx, fxx, fy, fxy = (c[i2] - c[i1] for c in cum)
        npl = n - i2
        py = cum[3][n] - cum[3][i2]
        t1 = (fx - m * es) / ls  # Σ t over the fall, t = (x − e)/ℓ
        t2 = (fxx - 2 * es * fx + m * es * es) / (ls * ls)  # Σ t²
        ty = (fxy - es * fy) / ls  # Σ t·y
        g_uu = n0 + m - 2 * t1 + t2
        g_uv = sx - n0 * es
        g_vv = sxx - 2 * es * sx + n0 * es * es
        g_uw = t1 - t2
        g_ww = t2 + npl
        r_u = sy + fy - ty
        r_v = sxy - es * sy
        r_w = ty + py
        # solve [[uu, uv, uw], [uv, vv, 0], [uw, 0, ww]]·(a, s, c) = r by Cramer's rule
        det = g_uu * g_vv * g_ww - g_uv * g_uv * g_ww - g_uw * g_uw * g_vv
        ok = (n0 >= 3) & (npl >= 3) & (det > 1e-12 * np.abs(g_uu * g_vv * g_ww))
        det = np.where(ok, det, 1.0)
        a = (r_u * g_vv * g_ww - g_uv * r_v * g_ww - g_uw * g_vv * r_w) / det
        s = (g_uu * r_v * g_ww - r_u * g_uv * g_ww + g_uw * (g_uv * r_w - g_uw * r_v)) / det
        c = (g_uu * g_vv * r_w - g_uv * g_uv * r_w - g_uw * g_vv * r_u + g_uw * g_uv * r_v) / det
        out = yy - (a * r_u + s * r_v + c * r_w)
        return np.where(ok, out, np.inf), a, s, c

    e_lo, e_hi = ((v - e0) / l0 for v in e_range)
    l_lo, l_hi = (v / l0 for v in l_range)
    l_min = l_lo
    for k, m in enumerate((81, 41, 41)):
        es = np.linspace(e_lo, e_hi, m)[:, None]
        ls = np.linspace(l_lo, l_hi, m)[None, :]
        es, ls = np.broadcast_arrays(es, ls)
        q, a, s, c = sse(es, ls)
        i = np.unravel_index(int(np.argmin(q)), q.shape)
        if not np.isfinite(q[i]):  # pragma: no cover - guarded by the callers' sample counts
            raise ValueError("axial recording must have samples on both sides of the fall (got too few)")
        be, bl = float(es[i]), float(ls[i])
        de, dl = (e_hi - e_lo) / (m - 1), (l_hi - l_lo) / (m - 1)
        e_lo, e_hi = be - 2 * de, be + 2 * de
        l_lo, l_hi = max(bl - 2 * dl, l_min), bl + 2 * dl
    return e0 + be * l0, bl * l0, float(a[i]) + y_ref, float(s[i]) / l0, float(c[i]) + y_ref


def detect_exit(depth, force, *, thickness: float) -> float:
    """Depth at which the tip leaves the sample, from the fall of the axial force.

    Locates the fall of the force (steepest Savitzky–Golay derivative), takes a
    first guess from level crossings and fits the shape of Rossa et al. Fig. 10 —
    cutting line P + b·d, a straight fall over the bevel, plateau — by least
    squares, the line and plateau jointly with the exit depth and the fall's
    length, which are searched on a grid (module docstring).

    Parameters
    ----------
    depth : array_like
        m, from the entry surface, in recording order.
    force : array_like
        Axial force, N.
    thickness : float
        d_1, m; sets the smoothing window.

    Returns
    -------
    float
        Exit depth, m.

    Raises
    ------
    ValueError
        If the force shows no clear fall (less than 5 σ of the plateau noise).
    """
    d1 = check_positive("thickness", thickness, "m")
    d, f = _stroke(depth, force)
    return _detect_fall(d, f, d1).exit_depth


def identify_trial(
    depth,
    force,
    *,
    thickness: float,
    bevel_angle: float,
    exit_depth: float | None = None,
    plateau_margin: float | None = None,
    cutting_window: tuple[float, float] = (0.25, 0.9),
    source: str = "",
) -> TipLoadTrial:
    """b, P and Q from one axial-force recording (Rossa et al. §V-C, eq. 15).

    Parameters
    ----------
    depth : array_like
        Depth of the tip past the entry surface, m.
    force : array_like
        Axial force, N, positive against the insertion (tare removed).
    thickness : float
        d_1, m.
    bevel_angle : float
        β, rad, in (0, π/2).
    exit_depth : float, optional
        Override the detected exit, m.
    plateau_margin : float, optional
        Plateau starts this far past the exit, m. Default: half the detected
        fall's length past its end, or d_1/4 when ``exit_depth`` is given.
    cutting_window : (float, float), optional
        Fractions of the exit depth over which P is averaged.
    source : str, optional
        Name for reports.

    Returns
    -------
    TipLoadTrial
    """
    d1 = check_positive("thickness", thickness, "m")
    beta = float(bevel_angle)
    if not (math.isfinite(beta) and 0 < beta < math.pi / 2):
        raise ValueError(f"bevel angle must be in (0, 90) degrees (got {math.degrees(beta):g})")
    lo, hi = (float(x) for x in cutting_window)
    if not 0 <= lo < hi <= 1:
        raise ValueError(f"cutting_window must be 0 <= lo < hi <= 1 (got {cutting_window!r})")
    d, f = _stroke(depth, force)
    if not d1 < d.max():  # the tip must leave the sample inside the recording, with a plateau after it
        raise ValueError(
            f"thickness must be in (0, {d.max() * 1e3:g}) mm, less than the recording's deepest insertion "
            f"(got {d1 * 1e3:g} mm{' in ' + source if source else ''})"
        )
    in_tissue = f[d > 0]
    if in_tissue.size and float(np.median(in_tissue)) <= 0:
        raise ValueError(
            f"axial force must be positive against the insertion, else flip its sign "
            f"(got a median of {np.median(in_tissue):.3g} N in the sample)"
        )
    fall_end = None
    if exit_depth is None:
        fall = _detect_fall(d, f, d1)
        x_exit, fall_end, detected = fall.exit_depth, fall.fall_end, True
    else:
        x_exit, detected = float(exit_depth), False
        if not (math.isfinite(x_exit) and 0 < x_exit < d.max()):
            raise ValueError(
                f"exit depth must be in (0, {d.max() * 1e3:g}) mm, inside the recording (got {x_exit * 1e3:g} mm)"
            )
    if plateau_margin is not None:
        start = x_exit + check_positive("plateau_margin", plateau_margin, "m")
    elif fall_end is not None:
        start = fall_end + 0.5 * (fall_end - x_exit)
    else:
        start = x_exit + 0.25 * d1
    margin = start - x_exit
    tail = d >= start
    if tail.sum() < 5:
        raise ValueError(
            f"axial recording must go on past the exit ({x_exit * 1e3:.3g} mm) by more than the plateau margin "
            f"{margin * 1e3:.3g} mm (got {int(tail.sum())} samples there)"
        )
    plateau = float(f[tail].mean())
    b = plateau / d1
    cut = (d >= lo * x_exit) & (d <= hi * x_exit)
    if cut.sum() < 3:
        raise ValueError(f"axial recording must have at least 3 samples while the tip cuts (got {int(cut.sum())})")
    p_d = f[cut] - b * d[cut]  # eq. (15)
    p = float(p_d.mean())
    if p <= 0:
        raise ValueError(
            f"axial force P must be > 0 N, with the force positive against the insertion (got {p:.3g} N)"
        )
    return TipLoadTrial(
        friction_per_length=b,
        plateau_force=plateau,
        exit_depth=x_exit,
        exit_detected=detected,
        axial_force=p,
        axial_force_spread=float(p_d.std()),
        transverse_load=p / math.tan(beta),
        source=source,
        plateau_start=float(start),
        cutting_depths=(lo * x_exit, hi * x_exit),
    )


def identify_tip_load(
    recordings: Sequence[AxialForceRecording],
    *,
    thickness: float,
    bevel_angle: float,
    exit_depth: float | None = None,
    plateau_margin: float | None = None,
    cutting_window: tuple[float, float] = (0.25, 0.9),
) -> TipLoadSummary:
    """Tip loads averaged over repeated trials (Rossa et al. Table I).

    Parameters
    ----------
    recordings : sequence of AxialForceRecording
        One per trial (tare removed).
    thickness, bevel_angle, exit_depth, plateau_margin, cutting_window
        As :func:`identify_trial`; ``exit_depth`` applies to every trial.

    Returns
    -------
    TipLoadSummary
    """
    if len(recordings) == 0:
        raise ValueError("recordings must hold at least one trial (got 0)")
    trials = tuple(
        identify_trial(
            r.depth,
            r.force,
            thickness=thickness,
            bevel_angle=bevel_angle,
            exit_depth=exit_depth,
            plateau_margin=plateau_margin,
            cutting_window=cutting_window,
            source=r.source,
        )
        for r in recordings
    )
    q = np.array([t.transverse_load for t in trials])
    return TipLoadSummary(
        friction_per_length=float(np.mean([t.friction_per_length for t in trials])),
        axial_force=float(np.mean([t.axial_force for t in trials])),
        transverse_load=float(q.mean()),
        transverse_load_std=float(q.std(ddof=1)) if q.size > 1 else math.nan,
        trials=trials,
    )
