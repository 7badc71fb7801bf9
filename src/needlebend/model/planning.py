r"""Steering by bevel rotations: where to flip the bevel so that the tip reaches a target.

Both papers give the reason for estimating the deflection: to correct it by
rotating the bevel 180° during the insertion (Lehmann et al., introduction).
With an identified path model (:mod:`needlebend.model.path_memory` or
:mod:`needlebend.model.nonholonomic`, fitted by
:func:`needlebend.model.path_fit.identify_path`), :func:`plan` answers, at
the current depth c:

* **the flip depths** f_1 < … < f_n (n <= ``max_flips``, at least
  ``min_spacing`` apart, the first at least ``min_spacing`` after the last flip
  already made and not before c) that bring the tip to the lateral
  ``target_offset`` at ``target_depth`` T (default 0: back on the axis);
* **the predicted path** with those flips, and the predicted miss;
* **the reachable band**: the offsets at T that any such flips can reach.

The models are linear in the tip force, so a flip at f from bevel side σ adds
−2σ·R(d − f), R the model's response to the tip force switched on at f
(:meth:`~needlebend.model.path_memory.PathMemoryModel.flip_effect`): the path
for any set of flips is the path with the flips already made plus a sum of
shifted responses, a few microseconds to evaluate. The response grows with
d − f (the force only turns the tip one way), so the final offset moves
monotonically with each flip depth, and the band's ends are "never flip
again" and "flip as early as allowed and never again"; more flips reach
nothing outside it.

* One flip: the final offset is continuous and monotone in f, so the flip
  depth is the root of miss(f) = 0 on [earliest, T] (Brent), unique.
* Up to N flips: among n = 1 … N flips that hit the target, the one whose
  path stays closest (least squares over the grid) to the straight line from
  the current tip to the target, by SLSQP with the hit as an equality
  constraint and the spacing as inequalities: "keep the needle straight".

Replanning: identify again with the newer observations (the flips made so far
in ``model.flips``) and plan from the newer depth; ``tip_offset`` (the
measured tip at c) shifts the predicted path to pass through it. Once a flip
has been made at the band's end, a later flip can only turn the tip back the
way the load first bent it, so replanning cannot bring a tip that falls short
of the axis any closer (benchmarks/steering_reach.py checks this on the
simulator: the truth's best flip from 40 mm is the planner's, within 2 µm).

A layered path-memory fit (:func:`needlebend.model.path_fit.identify_layered_path`,
``k1_given`` False) plans with both layers: its ``k1`` sets the lower one.
SI units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize

from .._checks import LengthError, check_finite, check_nonnegative
from ._bevel import check_flips

__all__ = ["Plan", "plan", "predicted_path"]

MAX_FLIPS = 10


@dataclass(frozen=True, eq=False)
class Plan:
    """Result of :func:`plan`. SI units.

    Attributes
    ----------
    flips : tuple of float
        Planned flip depths (insertion depths), m; empty when none is needed.
    made_flips : tuple of float
        Flips already made (``model.flips``), m.
    current_depth, target_depth, target_offset : float
        m.
    depths, path : ndarray
        The model's grid from 0 to the target depth and the predicted tip
        deflection on it with all flips, m.
    predicted_offset : float
        Predicted tip deflection at the target depth, m.
    miss : float
        predicted_offset − target_offset, m.
    band : (float, float)
        Offsets reachable at the target depth with at most ``max_flips`` flips, m.
    max_flips : int
    min_spacing : float
    time_s : float
        Wall-clock time of the planning, s.
    """

    flips: tuple
    made_flips: tuple
    current_depth: float
    target_depth: float
    target_offset: float
    depths: np.ndarray
    path: np.ndarray
    predicted_offset: float
    miss: float
    band: tuple
    max_flips: int
    min_spacing: float
    time_s: float

    @property
    def all_flips(self) -> tuple:
        """Made and planned flips, m."""
        return self.made_flips + self.flips


class _Problem:
    """The planning problem on the model's grid: path = base + Σ flip responses."""

    def __init__(self, ident, current, target_depth, min_spacing, tip_offset):
        model = ident.model
        self.model, self.q, self.k = model, ident.tip_load, ident.k0
        self.k1 = 0.0 if ident.k1_given else ident.k1  # a layered path-memory fit: ln(k_below/k0)
        self.x, base = model.path(target_depth, self.q, self.k, self.k1)
        self.target_depth = target_depth
        made = model.flips
        self.side = -1.0 if len(made) % 2 else 1.0
        self.earliest = max(current, made[-1] + min_spacing) if made else current
        shift = 0.0 if tip_offset is None else tip_offset - float(np.interp(current, self.x, base))
        self.base = base + shift
        self.response = None
        if hasattr(model, "unit_step_response") and self.k > 0:
            self.response = model.unit_step_response(len(self.x) + 2, self.q, self.k, self.k1)
        self.ahead = self.x >= current - 1e-12
        self.current = current

    def path(self, flips) -> np.ndarray:
        y = self.base.copy()
        side = self.side
        for f in flips:
            y += self.model.flip_effect(self.x, self.q, self.k, f, side, response=self.response, k1=self.k1)
            side = -side
        return y

    def final(self, flips) -> float:
        return float(np.interp(self.target_depth, self.x, self.path(flips)))


def reachable_band(problem: _Problem) -> tuple[float, float]:
    """Lowest and highest offset at the target depth: no further flip, or one flip as early as allowed."""
    none = problem.final(())
    if problem.earliest >= problem.target_depth:
        return none, none
    one = problem.final((problem.earliest,))
    return min(none, one), max(none, one)


def plan(
    identification,
    *,
    current_depth: float,
    target_depth: float,
    target_offset: float = 0.0,
    max_flips: int = 1,
    min_spacing: float = 10e-3,
    tip_offset: float | None = None,
    nearest: bool = False,
) -> Plan:
    """Flip depths that bring the tip to ``target_offset`` at ``target_depth`` (module docstring).

    Parameters
    ----------
    identification : Identification
        Of a path model (:func:`needlebend.model.path_fit.identify_path`);
        ``identification.model.flips`` are the flips already made.
    current_depth : float
        Insertion depth now, m, in [0, L); no flip is planned before it.
    target_depth : float
        m, in (current_depth, L].
    target_offset : float
        Lateral tip offset wanted at the target depth, m (0: on the axis).
    max_flips : int
        At most this many new flips, in [1, 10].
    min_spacing : float
        Least distance between flips (made and planned), m, >= 0.
    tip_offset : float, optional
        Measured tip deflection at ``current_depth``, m: the predicted path is
        shifted to pass through it.
    nearest : bool
        A target outside the reachable band is an error unless this is True;
        then the plan aims at the nearest end of the band (``miss`` says by
        how much it falls short).

    Returns
    -------
    Plan

    Raises
    ------
    ValueError
        A depth out of range, flips already made closer than ``min_spacing``
        or deeper than ``current_depth``, or a target outside the reachable
        band (the message gives the band).
    """
    started = time.perf_counter()
    model = identification.model
    if not hasattr(model, "flip_effect"):
        raise ValueError("plan needs an identification of a path model (path-memory or nonholonomic; see identify_path)")
    length = model.needle.length
    c = check_finite("current_depth", current_depth)
    if not 0.0 <= c < length:
        raise LengthError("current_depth must be in [0, {length}) {unit}, before the needle's end (got {got})",
                          length=length, got=c)
    t = check_finite("target_depth", target_depth)
    if not c < t <= length:
        raise LengthError("target_depth must be in ({c}, {length}] {unit} (got {got})", c=c, length=length, got=t)
    goal = check_finite("target_offset", target_offset)
    if isinstance(max_flips, bool) or not isinstance(max_flips, (int, np.integer)) or not 1 <= max_flips <= MAX_FLIPS:
        raise ValueError(f"max_flips must be an integer in [1, {MAX_FLIPS}] (got {max_flips!r})")
    spacing = check_nonnegative("min_spacing", min_spacing, "m")
    made = model.flips
    for a, b in zip(made, made[1:]):
        if b - a < spacing - 1e-12:
            raise LengthError("flips must be at least min_spacing = {s} {unit} apart (got {a} and {b} {unit})",
                              s=spacing, a=a, b=b)
    if made and made[-1] > c + 1e-12:
        raise LengthError("flips already made must be at or before current_depth = {c} {unit} (got {f} {unit})",
                          c=c, f=made[-1])
    if tip_offset is not None:
        tip_offset = check_finite("tip_offset", tip_offset)
    prob = _Problem(identification, c, t, spacing, tip_offset)
    lo, hi = reachable_band(prob)
    tol = 1e-9 + 1e-9 * max(abs(lo), abs(hi))
    aim = min(max(goal, lo), hi)
    if not lo - tol <= goal <= hi + tol and not nearest:
        raise LengthError(
            "target_offset must be in [{lo}, {hi}] {unit}, the offsets reachable at target_depth = {t} {unit} "
            f"with at most {max_flips} flip(s) from {{earliest}} {{unit}} (got {{goal}})",
            lo=lo, hi=hi, t=t, earliest=prob.earliest, goal=goal,
        )
    flips = _one_flip(prob, aim)
    if max_flips > 1 and flips and flips[0] > prob.earliest + 1e-9:  # at the band's end only one flip reaches it
        flips = _straightest(prob, aim, max_flips, spacing, flips)
    path = prob.path(flips)
    final = float(np.interp(t, prob.x, path))
    return Plan(
        tuple(flips), made, c, t, goal, prob.x, path, final, final - goal, (lo, hi), int(max_flips), spacing,
        time.perf_counter() - started,
    )


def _one_flip(prob: _Problem, goal: float) -> tuple:
    """The flip depth where the final offset is ``goal`` (none if no flip already gets there)."""
    none = prob.final(()) - goal
    if abs(none) <= 1e-12 or prob.earliest >= prob.target_depth:
        return ()
    first = prob.final((prob.earliest,)) - goal
    if first == 0.0:
        return (prob.earliest,)
    f = optimize.brentq(lambda d: prob.final((d,)) - goal, prob.earliest, prob.target_depth, xtol=1e-9, rtol=1e-12)
    return (float(f),)


def _deviation(prob: _Problem, goal: float, flips) -> float:
    """Mean square distance (m²) ahead of the current depth from the straight line to the target."""
    y = prob.path(flips)
    x = prob.x[prob.ahead]
    y0 = float(np.interp(prob.current, prob.x, y))
    line = y0 + (goal - y0) * (x - prob.current) / (prob.target_depth - prob.current)
    return float(np.mean((y[prob.ahead] - line) ** 2))


class _Straightness:
    """Deviation from the straight line and final offset of n flips at a + scale·u, with gradients in u (memoised)."""

    def __init__(self, prob: _Problem, goal: float, a: float, scale: float):
        self.prob, self.goal, self.a, self.scale = prob, goal, a, scale
        x = prob.x[prob.ahead]
        y0 = float(np.interp(prob.current, prob.x, prob.base))  # flips are not before the current depth
        self.line = y0 + (goal - y0) * (x - prob.current) / (prob.target_depth - prob.current)
        self.h = 1e-3 * float(prob.x[1] - prob.x[0])
        self.key, self.value = None, None

    def __call__(self, u):
        key = tuple(np.round(np.asarray(u, dtype=float), 15))
        if key != self.key:
            self.key, self.value = key, self._evaluate(np.asarray(u, dtype=float))
        return self.value

    def _evaluate(self, u):
        prob, h = self.prob, self.h
        y = prob.base.copy()
        grads = []
        side = prob.side
        for f in self.a + self.scale * u:
            eff = lambda d: prob.model.flip_effect(prob.x, prob.q, prob.k, d, side, response=prob.response,  # noqa: E731
                                                   k1=prob.k1)
            y += eff(f)
            grads.append((eff(f + h) - eff(f - h)) * (self.scale / (2.0 * h)))
            side = -side
        r = y[prob.ahead] - self.line
        dev = float(np.mean(r * r))
        d_dev = np.array([2.0 * np.mean(r * g[prob.ahead]) for g in grads])
        final = float(np.interp(prob.target_depth, prob.x, y)) - self.goal
        d_final = np.array([float(np.interp(prob.target_depth, prob.x, g)) for g in grads])
        return dev, d_dev, final, d_final


def _straightest(prob: _Problem, goal: float, max_flips: int, spacing: float, one: tuple) -> tuple:
    """Among 1 … max_flips flips that hit the target, the straightest path (SLSQP from evenly spaced flips)."""
    best, best_dev = one, _deviation(prob, goal, one)
    a, b = prob.earliest, prob.target_depth
    scale = b - a
    for n in range(2, max_flips + 1):
        if (n - 1) * spacing >= b - a:
            break
        free = 1.0 - (n - 1) * spacing / scale
        u0 = (np.arange(n) + 0.5) / n * free + np.arange(n) * spacing / scale
        ev = _Straightness(prob, goal, a, scale)
        dev_s, fin_s = 1e-8, 1e-4  # m², m: scales of the objective and the constraint
        cons = [{"type": "eq", "fun": lambda u: ev(u)[2] / fin_s, "jac": lambda u: ev(u)[3] / fin_s}]
        for i in range(n - 1):
            row = np.zeros(n)
            row[i], row[i + 1] = -1.0, 1.0
            cons.append({"type": "ineq", "fun": lambda u, r=row: r @ u - spacing / scale, "jac": lambda u, r=row: r})
        res = optimize.minimize(lambda u: ev(u)[0] / dev_s, u0, jac=lambda u: ev(u)[1] / dev_s, method="SLSQP",
                                bounds=[(0.0, 1.0)] * n, constraints=cons, options={"ftol": 1e-10, "maxiter": 100})
        cand = tuple(float(v) for v in a + scale * np.clip(res.x, 0.0, 1.0))
        ok = all(q - p >= spacing - 1e-9 for p, q in zip(cand, cand[1:])) and abs(prob.final(cand) - goal) < 1e-6
        if ok and _deviation(prob, goal, cand) < best_dev:
            best, best_dev = cand, _deviation(prob, goal, cand)
    return best


def predicted_path(identification, flips, depths) -> np.ndarray:
    """Tip deflection (m) at ``depths`` (m) of the identified path model with the bevel flipped at ``flips`` (m)."""
    base = identification.model
    model = replace(base, flips=check_flips(tuple(base.flips) + tuple(np.atleast_1d(flips)), base.needle.length))
    k1 = 0.0 if identification.k1_given else identification.k1
    return model.tip_deflection(depths, identification.tip_load, identification.k0, k1)
