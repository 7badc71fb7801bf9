r"""Identification of the path models (path-memory and nonholonomic) from the observations used today.

The path models (:mod:`needlebend.model.path_memory`,
:mod:`needlebend.model.nonholonomic`) have one tissue parameter, the
foundation modulus k (N/m²; for the nonholonomic model the modulus whose
curvature Q/(EI·β) it uses), identified with the tip load Q given, as
:func:`needlebend.model.identification.identify` does with k1 given:

* **tip observations** (insertion depth, tip deflection), one or many;
* **shaft offsets at a fixed plane** (insertion depth, lateral offset seen by
  a probe held at tissue depth z_p): in a path model the shaft stays on the
  path the tip cut, so every such offset is the tip deflection when the tip
  crossed the plane, and they all measure that one number.

Method: least squares on u = log k of the residuals (predicted − observed,
divided by the largest observed magnitude), Trust Region Reflective
(:func:`scipy.optimize.least_squares`), started from the best point of a
coarse log-k grid. With the bevel flips made so far in the model
(``model.flips``), the same fit works after rotations. The result is an
:class:`~needlebend.model.identification.Identification`: ``k0`` = k,
``k1`` = 0 (not used), ``k1_given`` = True, so its tip path, and for tip
observations its intervals (exact root inversion for one observation, the
delta method for several), work unchanged.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from scipy import optimize

from .._checks import LengthError, check_finite, check_in_range
from .identification import RESULT_METHODS, Identification, _as_pairs

__all__ = ["identify_path", "identify_layered_path", "PATH_METHODS"]

PATH_METHODS = RESULT_METHODS[5:7]  # ("path-least-squares", "fixed-plane-path-least-squares"), listed there
_LOG_K_BOUNDS = (math.log(1e3), math.log(1e15))  # N/m²: far beyond any tissue either side
_K1_BOUND = 12.0  # |ln(k_below/k_above)|: a factor e^12 ≈ 1.6·10⁵ between layers


def identify_path(model, tip_load: float, observations, *, plane_depth: float | None = None) -> Identification:
    """Identify the foundation modulus of a path model.

    Parameters
    ----------
    model : PathMemoryModel or NonholonomicModel
        With the bevel flips made during the observed insertion in ``model.flips``.
        A path-memory model with a ``boundary`` is fitted as two layers
        (k0 and k1 = ln(k_below/k0); see :func:`identify_layered_path`).
    tip_load : float
        Q, N, != 0, along +lateral before the first flip.
    observations : sequence of (depth, value)
        Insertion depths (m, in (0, L]) and tip deflections (m); with
        ``plane_depth``, shaft offsets at that plane (m, insertion depths >=
        the plane).
    plane_depth : float, optional
        Tissue depth of a fixed probe's plane, m, in (0, L).

    Returns
    -------
    Identification
        ``method`` is ``"path-least-squares"`` or ``"fixed-plane-path-least-squares"``.
    """
    started = time.perf_counter()
    q, obs, plane = _checked(model, tip_load, observations, plane_depth)
    if getattr(model, "boundary", None) is not None:
        single = identify_path(replace(model, boundary=None), q, obs, plane_depth=plane)
        return _fit_layers(model, q, obs, plane, (math.log(single.k0), 0.0), started)
    scale = max(float(np.max(np.abs(obs[:, 1]))), 1e-9)
    evals = 0

    def predicted(log_k):
        nonlocal evals
        evals += 1
        k = math.exp(log_k)
        if plane is None:
            return model.tip_deflection(obs[:, 0], q, k)
        return model.shaft_at_plane(obs[:, 0], plane, q, k)

    def residual(x):
        return (predicted(float(x[0])) - obs[:, 1]) / scale

    grid = _start_grid(model, q, obs, plane)
    sse = [float(np.sum(residual([u]) ** 2)) for u in grid]
    u0 = float(grid[int(np.argmin(sse))])
    sol = optimize.least_squares(residual, [u0], bounds=_LOG_K_BOUNDS, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    k_hat = math.exp(float(sol.x[0]))
    jac = np.asarray(sol.jac).ravel()
    ill = not np.any(np.abs(jac) > 1e-9)
    res = predicted(float(sol.x[0])) - obs[:, 1]
    method = PATH_METHODS[0] if plane is None else PATH_METHODS[1]
    at_bound = any(abs(float(sol.x[0]) - b) < 1e-6 for b in _LOG_K_BOUNDS)
    return Identification(
        model, q, k_hat, 0.0, obs, res, method, int(sol.nfev), evals, time.perf_counter() - started,
        bool(sol.success) and not at_bound, ill_conditioned=ill, condition_number=1.0 if not ill else math.inf,
        k1_given=True,
    )


def identify_layered_path(model, tip_load: float, observations, *, plane_depth: float | None = None,
                          boundary: float | None = None, search_step: float = 10e-3,
                          min_observations: int = 4) -> Identification:
    """Identify a path-memory model whose foundation may change at one depth (docs/method.md §10, layers).

    Parameters
    ----------
    model : PathMemoryModel
        Its ``boundary`` is ignored: it is ``boundary`` or searched for.
    tip_load, observations, plane_depth
        As :func:`identify_path`.
    boundary : float, optional
        Tissue depth of the layer boundary, m, in (0, L): fit k0 above it and
        k1 = ln(k_below/k0). None: search for it.
    search_step : float
        Spacing of the boundary depths tried, m, in [0.5 mm, 20 mm].
    min_observations : int
        Least number of observed tip depths on each side of a boundary tried, >= 2.

    Returns
    -------
    Identification
        Of ``model`` with the boundary (``k1`` fitted, ``k1_given`` False), or
        of the one-layer model (``k1_given`` True) when that is the better one
        by the Bayesian information criterion n·ln(SSE/n) + p·ln n
        (p = 1 for one layer; 3 for two: k0, k1 and the boundary when searched,
        2 when given), so that a uniform tissue stays one layer.

    Notes
    -----
    The search profiles the two-layer fit over boundary depths every
    ``search_step`` between the ``min_observations``-th observed tip depth
    from either end, then refines the best by a bounded scalar search within
    one step either side. A fixed probe observes the tip at one depth only
    (the crossing; the shaft in its plane then stays on the cut path), so no
    boundary is searched for from its offsets alone.
    """
    started = time.perf_counter()
    q, obs, plane = _checked(model, tip_load, observations, plane_depth)
    check_in_range("search_step", search_step, 0.5e-3, 20e-3, "m", closed_low=True)
    if isinstance(min_observations, bool) or not isinstance(min_observations, (int, np.integer)) or min_observations < 2:
        raise ValueError(f"min_observations must be an integer >= 2 (got {min_observations!r})")
    base = replace(model, boundary=None)
    single = identify_path(base, q, obs, plane_depth=plane)
    start = (math.log(single.k0), 0.0)
    if boundary is not None:
        b = check_finite("boundary", boundary)
        if not 0.0 < b <= model.needle.length:
            raise LengthError("boundary must be in (0, {length}] {unit} (got {got})", length=model.needle.length, got=b)
        return _fit_layers(replace(model, boundary=b), q, obs, plane, start, started)
    tips = np.unique(obs[:, 0]) if plane is None else np.array([plane])
    if len(tips) < 2 * min_observations:
        return single
    lo, hi = tips[min_observations - 1], tips[-min_observations]
    candidates = np.arange(lo, hi + 1e-12, search_step)
    if candidates.size == 0:
        return single
    fits = {}

    def profile(b):  # SSE of the two-layer fit with the boundary at b, warm-started from the last fit
        b = float(b)
        if b not in fits:
            last = fits[next(reversed(fits))] if fits else None
            x0 = start if last is None else (math.log(last.k0), last.k1)
            fits[b] = _fit_layers(replace(model, boundary=b), q, obs, plane, x0, started, tol=1e-6, max_evaluations=12)
        return float(np.sum(fits[b].residuals ** 2))

    sse = [profile(b) for b in candidates]
    best = float(candidates[int(np.argmin(sse))])
    optimize.minimize_scalar(profile, bounds=(max(lo, best - search_step), min(hi, best + search_step)),
                             method="bounded", options={"xatol": 0.25e-3})  # every boundary tried is in ``fits``
    b_hat = min(fits, key=profile)
    two = _fit_layers(replace(model, boundary=b_hat), q, obs, plane, (math.log(fits[b_hat].k0), fits[b_hat].k1),
                      started)
    n = len(obs)
    floor = n * 1e-18  # (1 nm)² per observation: noise-free data compare by the penalty alone
    bic1 = n * math.log(max(float(np.sum(single.residuals**2)), floor) / n) + math.log(n)
    bic2 = n * math.log(max(float(np.sum(two.residuals**2)), floor) / n) + 3.0 * math.log(n)
    chosen = two if bic2 < bic1 and two.converged else single
    return replace(chosen, time_s=time.perf_counter() - started)


def _fit_layers(model, q: float, obs: np.ndarray, plane, start, started: float, tol: float = 1e-12,
                max_evaluations: int | None = None) -> Identification:
    """Least squares on (log k0, k1) for a path-memory model with a boundary (``tol``: xtol, ftol and gtol).

    Forward differences of relative step 1e-6: the layered recurrence is
    smooth in k1 but carries rounding of about 1e-10 of the deflection, which
    the default step (1.5e-8) would turn into a wrong derivative at k1 = 0.
    """
    scale = max(float(np.max(np.abs(obs[:, 1]))), 1e-9)
    evals = 0

    def predicted(x):
        nonlocal evals
        evals += 1
        k0, k1 = math.exp(float(x[0])), float(x[1])
        if plane is None:
            return model.tip_deflection(obs[:, 0], q, k0, k1)
        return model.shaft_at_plane(obs[:, 0], plane, q, k0, k1)

    lower, upper = (_LOG_K_BOUNDS[0], -_K1_BOUND), (_LOG_K_BOUNDS[1], _K1_BOUND)
    x0 = np.clip(np.asarray(start, dtype=float), np.add(lower, 1e-3), np.subtract(upper, 1e-3))
    sol = optimize.least_squares(lambda x: (predicted(x) - obs[:, 1]) / scale, x0, bounds=(lower, upper),
                                 xtol=tol, ftol=tol, gtol=tol, diff_step=1e-6, max_nfev=max_evaluations)
    jac = np.asarray(sol.jac)
    sv = np.linalg.svd(jac, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    ill = not cond < 1e8
    res = predicted(sol.x) - obs[:, 1]
    at_bound = bool(np.any(np.abs(sol.x - lower) < 1e-6) or np.any(np.abs(sol.x - upper) < 1e-6))
    method = PATH_METHODS[0] if plane is None else PATH_METHODS[1]
    return Identification(
        model, q, math.exp(float(sol.x[0])), float(sol.x[1]), obs, res, method, int(sol.nfev), evals,
        time.perf_counter() - started, bool(sol.success) and not at_bound and not ill, ill_conditioned=ill,
        condition_number=cond, k1_given=False,
    )


def _checked(model, tip_load, observations, plane_depth):
    """(Q, observations array, plane or None), validated as :func:`identify_path` documents."""
    q = check_finite("tip_load", tip_load)
    if q == 0.0:
        raise ValueError("tip_load must be non-zero (got 0)")
    length = model.needle.length
    obs = _as_pairs(observations, "(depth_m, value_m)")
    if plane_depth is not None:
        plane = check_finite("plane_depth", plane_depth)
        if not 0.0 < plane < length:
            raise LengthError("plane_depth must be in (0, {length}) {unit} (got {got})", length=length, got=plane)
        low, what = plane - 1e-12, "[plane_depth, {length}] = [{plane}, {length}]"
    else:
        plane, low, what = None, 0.0, "(0, {length}]"
    for j, (depth, value) in enumerate(obs):
        if not (math.isfinite(depth) and (depth >= low if plane is not None else depth > low) and depth <= length):
            raise LengthError(f"observation {j + 1}: depth must be in {what} {{unit}} (got {{got}})",
                              length=length, plane=math.nan if plane is None else plane, got=float(depth))
        if not math.isfinite(value):
            raise ValueError(f"observation {j + 1}: value must be finite (got {float(value)!r})")
    return q, obs, plane


def _start_grid(model, q: float, obs: np.ndarray, plane) -> np.ndarray:
    """log k values to start from: around the constant-curvature estimate of the deepest observation.

    κ ≈ 2|v|/d² and κ = Q/(EI·β) give k = 4EI·(Q/(EI·κ))⁴; the grid spans
    a factor e^±4 in k (e^±1 in κ) about it, within the bounds.
    """
    ei = model.needle.flexural_rigidity
    j = int(np.argmax(np.abs(obs[:, 1])))
    depth = plane if plane is not None else obs[j, 0]
    kappa = max(2.0 * abs(obs[j, 1]) / depth**2, 1e-6)
    u = math.log(4.0 * ei * (abs(q) / (ei * kappa)) ** 4)
    return np.clip(np.linspace(u - 4.0, u + 4.0, 9), _LOG_K_BOUNDS[0] + 1e-3, _LOG_K_BOUNDS[1] - 1e-3)
