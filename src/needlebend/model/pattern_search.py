"""Generalized pattern search (the optimiser of Rossa et al. Algorithm 1, as MATLAB's ``patternsearch``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PatternSearchResult", "pattern_search"]


@dataclass(frozen=True)
class PatternSearchResult:
    """Result of :func:`pattern_search`."""

    x: np.ndarray
    fun: float
    iterations: int
    evaluations: int
    mesh_size: float
    converged: bool
    message: str


def pattern_search(
    fun,
    x0,
    lower,
    upper,
    scale=None,
    initial_mesh: float = 1.0,
    mesh_tol: float = 1e-6,
    fun_tol: float = 1e-6,
    max_iter: int | None = None,
    max_evals: int | None = None,
    target: float = 0.0,
) -> PatternSearchResult:
    """Generalized pattern search with the 2N positive basis (bounded).

    Each iteration polls x ± Δ·scale_i·e_i in the order +e_1 … +e_N, −e_1 …
    −e_N, stopping at the first point that lowers ``fun`` (opportunistic
    poll). A successful poll moves there and doubles Δ; a failed one halves Δ.
    Trial points outside [lower, upper] are projected onto the bounds.

    Stops when Δ < ``mesh_tol``, when a successful step improves ``fun`` by
    less than ``fun_tol``·(1 + |fun|) while Δ < ``mesh_tol``, when ``fun`` <= ``target``,
    or at ``max_iter`` / ``max_evals`` (100·N and 2000·N by default).

    Parameters
    ----------
    fun : callable
        Objective, ``fun(x) -> float``.
    x0, lower, upper, scale : array_like, shape (N,)
        Start, bounds and per-coordinate mesh scale (default 1).
    """
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    nvar = x.size
    scale = np.ones(nvar) if scale is None else np.asarray(scale, float)
    max_iter = 100 * nvar if max_iter is None else max_iter
    max_evals = 2000 * nvar if max_evals is None else max_evals
    directions = np.vstack([np.eye(nvar), -np.eye(nvar)])
    f = fun(x)
    evals, mesh, message, converged = 1, initial_mesh, "maximum iterations reached", False
    it = 0
    for it in range(1, max_iter + 1):
        if f <= target:
            message, converged = "objective reached its target", True
            break
        improved = False
        for direction in directions:
            trial = np.clip(x + mesh * scale * direction, lower, upper)
            if np.array_equal(trial, x):
                continue
            f_trial = fun(trial)
            evals += 1
            if f_trial < f:
                gain = f - f_trial
                x, f, improved = trial, f_trial, True
                break
            if evals >= max_evals:
                break
        if evals >= max_evals:
            message = "maximum function evaluations reached"
            break
        if improved:
            if mesh < mesh_tol and gain < fun_tol * (1.0 + abs(f)):
                message, converged = "change in objective below tolerance", True
                break
            mesh *= 2.0
        else:
            mesh *= 0.5
            if mesh < mesh_tol:
                message, converged = "mesh size below tolerance", True
                break
    return PatternSearchResult(x, float(f), it, evals, mesh, converged, message)
