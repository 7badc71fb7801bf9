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

import numpy as np
from scipy import optimize

from .._checks import check_finite
from .identification import RESULT_METHODS, Identification, _as_pairs

__all__ = ["identify_path", "PATH_METHODS"]

PATH_METHODS = RESULT_METHODS[5:7]  # ("path-least-squares", "fixed-plane-path-least-squares"), listed there
_LOG_K_BOUNDS = (math.log(1e3), math.log(1e15))  # N/m²: far beyond any tissue either side


def identify_path(model, tip_load: float, observations, *, plane_depth: float | None = None) -> Identification:
    """Identify the foundation modulus of a path model.

    Parameters
    ----------
    model : PathMemoryModel or NonholonomicModel
        With the bevel flips made during the observed insertion in ``model.flips``.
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
    q = check_finite("tip_load", tip_load)
    if q == 0.0:
        raise ValueError("tip_load must be non-zero (got 0)")
    length = model.needle.length
    obs = _as_pairs(observations, "(depth_m, value_m)")
    if plane_depth is not None:
        plane = check_finite("plane_depth", plane_depth)
        if not 0.0 < plane < length:
            raise ValueError(f"plane_depth must be in (0, {length:g}) m (got {plane_depth!r})")
        low, what = plane - 1e-12, f"[plane_depth, {length:g}] = [{plane:g}, {length:g}]"
    else:
        plane, low, what = None, 0.0, f"(0, {length:g}]"
    for j, (depth, value) in enumerate(obs):
        if not (math.isfinite(depth) and (depth >= low if plane is not None else depth > low) and depth <= length):
            raise ValueError(f"observation {j + 1}: depth must be in {what} m (got {depth!r})")
        if not math.isfinite(value):
            raise ValueError(f"observation {j + 1}: value must be finite (got {value!r})")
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
