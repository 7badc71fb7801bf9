r"""Every k0 that reproduces one observed tip deflection (Rossa et al. §IV, eq. 11–12).

For a given k1, the tip deflection at a fixed depth is a function v(k0) of the
tissue coefficient alone. It tends to the no-tissue deflection v(0) as
k0 → 0 and to 0 as k0 → ∞ (the tissue holds every joint).

Monotone regime
    For moderate loads v(k0) falls strictly from v(0) to 0, so one
    observation in (0, v(0)) is reproduced by exactly one k0, found by a
    bracketed root solve on ln k0. Linearised, v = Q Σ_k c_k s_k² (c_k the
    joint compliances, s_k the arm), strictly decreasing in every c_k; the
    geometric non-linearity breaks this only at large loads. The fast path is
    taken for k1 >= 0 and a dimensionless load ``|Q|·(d + ℓ)²/EI <=``
    :data:`MONOTONE_LOAD` (d the depth, ℓ the link length). The smallest load at
    which a dense scan found v(k0) not monotone (k1 in [0, 10], 2 … 100 links,
    both schemes) was 2.7 (two links) and 4.2 for 8 links or more; the property
    test ``tests/model/test_k0_roots.py`` checks monotonicity below the bound.
Beyond it (large loads, or k1 < 0)
    v(k0) can rise above v(0) and fall again: at Q·L²/EI ≈ 63 the free needle
    curls past its axis (v(0) < 0) while k0 ≈ 100 brings the tip back to a
    positive deflection. Then ln k0 is scanned on a grid over the whole range
    where the tissue matters (from negligible against the needle's joint
    stiffness K to dominating it at every joint), every sign change of
    v − v_obs is bracketed and refined, and all roots are returned.
    The grid is a fixed step of 0.2 in ln k0, not adaptive: with k1 < 0 v(k0)
    can rise above v(0), in places by only a few 1e-6 (relative), and a
    coarser or data-driven grid could step over both roots of such a bump.
    Its values are taken in one batched call (the compiled
    :func:`~needlebend.model.sweep_kernel.sweep_grid`, or its numpy form),
    each the same as one scalar sweep, and kept on the model per
    (Q, depth, k1): they do not depend on the observation, and
    :func:`max_deflection` reads the same grid.

SI units throughout.
"""

from __future__ import annotations

import math

import numpy as np

from . import kernel as _kernel
from . import sweep_kernel as _sk
from .lumped import LumpedModel

__all__ = ["MONOTONE_LOAD", "is_monotone", "k0_roots", "max_deflection"]

#: Dimensionless load |Q|·(d + ℓ)²/EI up to which v(k0) is taken as monotone (for k1 >= 0).
MONOTONE_LOAD = 2.0
_SCAN_STEP = 0.2  # grid step in ln k0 of the scan beyond the monotone regime
_MARGIN = 25.0  # ln of the factor (7e10) by which the tissue is negligible / dominant at the scan's ends
_XTOL = 1e-12  # root tolerance in ln k0
_TOUCH_TOL = 1e-10  # |v − v_obs| / v_obs accepted as a root where v only touches the observation


def is_monotone(model: LumpedModel, tip_load: float, depth: float, k1: float) -> bool:
    """True when v(k0) at ``depth`` (m) is in the monotone regime (see the module docstring)."""
    ell = model.link_length
    reach = min(depth + ell, model.needle.length)
    load = abs(tip_load) * reach**2 / (model.joint_stiffness * ell)  # K·ℓ = EI
    return k1 >= 0.0 and load <= MONOTONE_LOAD


def _scan_span(model: LumpedModel, depth: float, k1: float) -> tuple[float, float]:
    """ln k0 range beyond which the tissue is negligible (low) / dominant (high) at every flexible joint."""
    s = model.joint_arc_from_tip[: max(1, min(model.n_links, math.ceil(depth / model.link_length) + 1))]
    log_t = k1 * np.log(s)  # ln s_k^k1
    log_k = math.log(model.joint_stiffness)
    return log_k - float(log_t.max()) - _MARGIN, log_k - float(log_t.min()) + _MARGIN


def k0_roots(model: LumpedModel, tip_load: float, depth: float, deflection: float, k1: float):
    """Every k0 >= 0 with v(k0) = ``deflection`` at ``depth``, ascending; and the model evaluations used.

    ``deflection`` is in m with the sign of the load; ``k0 = 0`` is a root when
    the no-tissue deflection itself matches to the root tolerance. Returns
    ``(roots, evaluations, iterations)``; ``roots`` is empty when no k0
    reproduces the observation.
    """
    ev = model.depth_evaluator(depth, k1)
    raw = ev.raw
    q, defl = float(tip_load), float(deflection)
    if is_monotone(model, q, depth, k1) and _kernel.active(40 * len(ev.weights)):
        u0 = math.log(model.joint_stiffness / depth**k1)
        k0, evals, iters = _sk.root_k0(ev.w_arr, ev.sp_arr, ev.stiffness, ev.ell, q, defl, u0)
        return ([k0] if k0 >= 0.0 else []), evals, iters
    counter = [0, 0]

    def gap(u):
        counter[0] += 1
        return (raw(q, math.exp(u)) - defl) / defl

    def refine(lo, hi):
        from scipy import optimize  # imported where used: ``import needlebend`` stays light

        u, info = optimize.brentq(gap, lo, hi, xtol=_XTOL, rtol=4 * np.finfo(float).eps, full_output=True)
        counter[1] += info.iterations
        return math.exp(u)

    if is_monotone(model, q, depth, k1):
        roots = _monotone_root(model, gap, depth, k1, refine)
    else:
        grid, values = _scan(model, ev, q, depth, k1)
        counter[0] += grid.size  # the scan's evaluations, whether made now or kept from an earlier call
        roots = _scanned_roots(grid, (values - defl) / defl, gap, refine)
    return roots, counter[0], counter[1]


def _monotone_root(model, gap, depth, k1, refine) -> list:
    """The one root of a decreasing gap(ln k0): bracket by doubling steps from the T = K start, then Brent."""
    u0 = math.log(model.joint_stiffness / depth**k1)
    lo, hi = u0 - 2.3, u0 + 2.3
    g_lo, g_hi = gap(lo), gap(hi)
    step = 4.6
    while g_lo < 0.0:  # deflection too small even with little tissue: less tissue
        hi, g_hi = lo, g_lo
        lo -= step
        step *= 2.0
        if lo < -745.0:  # exp underflows: only k0 = 0 is left
            return [0.0] if abs(gap(-math.inf)) <= 1e-12 else []
        g_lo = gap(lo)
    step = 4.6
    while g_hi > 0.0:  # deflection too large: more tissue
        lo, g_lo = hi, g_hi
        hi += step
        step *= 2.0
        if hi > 709.0:
            return []
        g_hi = gap(hi)
    return [refine(lo, hi)]


def _scan(model: LumpedModel, ev, q: float, depth: float, k1: float) -> tuple[np.ndarray, np.ndarray]:
    """The scan grid in ln k0 and v(e^u) on it, the tip deflection at every grid point (read-only arrays).

    One batched call (the compiled :func:`~needlebend.model.sweep_kernel.sweep_grid`
    where the work pays for it, else its numpy form), each value the same as
    one scalar sweep. The values do not depend on the observation, so they are
    kept on the model per (Q, depth, k1) and shared by :func:`k0_roots` and
    :func:`max_deflection` (an evaluation fits at one depth for many k1, and
    checks its observations' reach first for the same).
    """
    key = ("k0_scan", float(q), float(depth), float(k1))
    hit = model._cache.get(key)
    if hit is not None:
        return hit
    u_lo, u_hi = _scan_span(model, depth, k1)
    grid = np.arange(u_lo, u_hi + _SCAN_STEP, _SCAN_STEP)
    if _kernel.active(grid.size * len(ev.weights)):  # the work the point-by-point scan would tally
        values = np.empty(grid.size)
        _sk.sweep_grid(ev.w_arr, ev.sp_arr, ev.stiffness, ev.ell, q, grid, values)
    else:
        values = _sk.sweep_grid_numpy(ev.w_arr, ev.sp_arr, ev.stiffness, ev.ell, q, grid)
    grid.flags.writeable = values.flags.writeable = False
    model._remember(key, (grid, values))
    return grid, values


def _scanned_roots(grid, values, gap, refine) -> list:
    """Every root of gap(ln k0) from its values on the scan grid: each sign change refined, extrema looked into.

    ``values`` are gap on ``grid``; ``gap`` (scalar) serves the refinement,
    k0 = 0 and the tail beyond the grid.
    """
    roots = []
    g0 = gap(-math.inf)  # k0 = 0
    if abs(g0) <= 1e-12:
        roots.append(0.0)
    ga, gb = values[:-1], values[1:]
    hit = ga == 0.0
    roots.extend(math.exp(grid[i]) for i in np.flatnonzero(hit))
    for i in np.flatnonzero(~hit & (ga * gb < 0.0)).tolist():
        roots.append(refine(float(grid[i]), float(grid[i + 1])))
    # a local extremum of v(k0) near the observation: two roots in one cell, or a touch
    g, before, after = values[1:-1], values[:-2], values[2:]
    extremum = (g * before > 0.0) & (g * after > 0.0) & (np.abs(g) <= np.minimum(np.abs(before), np.abs(after)))
    for i in (np.flatnonzero(extremum) + 1).tolist():
        sign = math.copysign(1.0, values[i])
        a, b = float(grid[i - 1]), float(grid[i + 1])
        from scipy import optimize

        res = optimize.minimize_scalar(lambda u: sign * gap(u), bounds=(a, b), method="bounded", options={"xatol": 1e-12})
        g_ext = sign * res.fun
        if g_ext * values[i] < 0.0:  # the extremum crosses the observation: a root on either side of it
            roots.extend([refine(a, res.x), refine(res.x, b)])
        elif abs(g_ext) <= _TOUCH_TOL:
            roots.append(math.exp(res.x))
    lo, g_lo = float(grid[-1]), float(values[-1])
    if g_lo > 0.0:  # still too much deflection with dominant tissue: the decreasing tail beyond the grid
        step = 4.6
        hi = lo + step
        while hi <= 709.0:
            g_hi = gap(hi)
            if g_hi <= 0.0:
                roots.append(refine(lo, hi))
                break
            lo, step = hi, 2.0 * step
            hi = lo + step
    return sorted(set(roots))


def max_deflection(model: LumpedModel, tip_load: float, depth: float, k1: float) -> float:
    """Largest deflection along the load that any k0 >= 0 gives at ``depth`` (m) for ``k1``, m (signed like Q).

    In the monotone regime it is the no-tissue deflection v(0); beyond it the
    maximum over the scan of ln k0 (see the module docstring), refined by a
    bounded scalar search around the best grid point (kept on the model per
    (Q, depth, k1), like the scan).
    """
    ev = model.depth_evaluator(depth, k1)
    q = float(tip_load)
    if is_monotone(model, q, depth, k1):
        return ev.raw(q, 0.0)
    key = ("k0_max", q, float(depth), float(k1))
    best = model._cache.get(key)
    if best is not None:
        return best
    sign = math.copysign(1.0, q)
    v0 = ev.raw(q, 0.0)
    grid, values = _scan(model, ev, q, depth, k1)
    along = sign * values
    j = int(np.argmax(along))
    best = max(sign * v0, float(along[j]))
    if 0 < j < grid.size - 1:
        from scipy import optimize

        res = optimize.minimize_scalar(
            lambda u: -sign * ev.raw(q, math.exp(u)), bounds=(grid[j - 1], grid[j + 1]), method="bounded",
            options={"xatol": 1e-10},
        )
        best = max(best, -float(res.fun))
    model._remember(key, sign * best)
    return sign * best
