r"""Identification from a probe held at a fixed plane (Rossa et al. §IV, the fixed-probe variant).

``"fixed-plane-least-squares"`` (:func:`identify_fixed_plane`): a probe held
at a fixed plane z_p sees the shaft, not the tip: the observations are the
shaft's lateral offsets at z_p for insertion depths d >= z_p. The same
trust-region least squares on (log k0, k1) as
:func:`needlebend.model.identification.identify`'s ``"least-squares"``, with
the lumped model's shape interpolated at the plane as the prediction;
started from the crossing observation (the shallowest, where the tip is at
the plane: a tip observation).
"""

from __future__ import annotations

import math
import time

import numpy as np

from .._checks import check_finite, check_in_range
from .identification import (
    DEFAULT_K1_BOUNDS,
    FIXED_PLANE,
    Identification,
    _as_pairs,
    _check_k1_bounds,
    _check_load,
    _fit_log_k0_k1,
    _k0_start,
)
from .k0_roots import k0_roots
from .lumped import K1_RANGE, LumpedModel

__all__ = ["identify_fixed_plane", "shaft_at_plane"]


def shaft_at_plane(model: LumpedModel, tip_load: float, k0: float, k1: float, depths, plane_depth: float) -> np.ndarray:
    """Lateral shaft offset (m) at tissue depth ``plane_depth`` (m) for each insertion depth in ``depths`` (m).

    What a transverse probe held at that plane sees: the model's shape at
    insertion depth d, interpolated at axial position L − d + ``plane_depth``
    (the surface is at axial L − d). At d = ``plane_depth`` it is the tip
    deflection. Depths shallower than the plane give NaN (nothing to see).
    """
    length = model.needle.length
    d = np.atleast_1d(np.asarray(depths, dtype=float))
    out = np.full(d.shape, np.nan)
    for j, dj in enumerate(d):
        if dj < plane_depth:
            continue
        sh = model.shape(float(dj), tip_load, k0, k1)
        out[j] = np.interp(length - dj + plane_depth, sh.axial, sh.lateral)
    return out


def _check_plane_observations(model: LumpedModel, plane: float, observations) -> np.ndarray:
    obs = _as_pairs(observations, "(insertion_depth_m, shaft_offset_m)")
    length = model.needle.length
    for j, (depth, off) in enumerate(obs):
        if not (math.isfinite(depth) and plane - 1e-12 <= depth <= length):
            raise ValueError(
                f"observation {j + 1}: insertion depth must be in [plane_depth, {length:g}] = "
                f"[{plane:g}, {length:g}] m, the tip must have reached the plane (got {depth!r})"
            )
        if not math.isfinite(off):
            raise ValueError(f"observation {j + 1}: shaft offset must be finite (got {off!r})")
    obs[:, 0] = np.maximum(obs[:, 0], plane)
    return obs


def identify_fixed_plane(
    model: LumpedModel,
    tip_load: float,
    plane_depth: float,
    observations,
    k1: float | None = None,
    k1_bounds: tuple[float, float] = DEFAULT_K1_BOUNDS,
    start: tuple[float, float] | None = None,
) -> Identification:
    """Identify the tissue parameters from a probe held at a fixed plane.

    Parameters
    ----------
    model : LumpedModel
    tip_load : float
        Transverse tip load Q, N, != 0.
    plane_depth : float
        Depth of the probe's plane below the tissue surface, m, in (0, L).
    observations : sequence of (insertion_depth, shaft_offset)
        Insertion depths (m, in [plane_depth, L]) and the shaft's lateral
        offset seen in the plane (m, with the sign of Q). The shallowest
        observation should be the crossing (depth ≈ plane_depth, the tip in
        the plane): it starts the fit.
    k1 : float, optional
        Known tissue exponent; only k0 is fitted when given.
    k1_bounds : (float, float)
        Search range of k1 when it is fitted.
    start : (k0, k1), optional
        Start point (e.g. the previous fit); default: the k1 grid with each
        k0 root-solved on the crossing observation, as ``"least-squares"``.

    Returns
    -------
    Identification
        ``observations`` are the (insertion depth, shaft offset) pairs and
        ``residuals`` the predicted minus observed shaft offsets;
        ``method="fixed-plane-least-squares"``. :meth:`Identification.tip_path`
        predicts the tip as usual.
    """
    import scipy.optimize  # noqa: F401  imported on first use, before the clock starts (time_s is the fit alone)

    started = time.perf_counter()
    q = _check_load(model, tip_load)
    length = model.needle.length
    plane = check_finite("plane_depth", plane_depth)
    if not 0.0 < plane < length:
        raise ValueError(f"plane_depth must be in (0, {length:g}) m, inside the needle's reach (got {plane_depth!r})")
    obs = _check_plane_observations(model, plane, observations)
    lo, hi = _check_k1_bounds(k1_bounds)
    if k1 is not None:
        k1 = check_in_range("k1", k1, *K1_RANGE, closed_low=True)
    evals = 0
    scale = max(float(np.max(np.abs(obs[:, 1]))), 1e-9)

    def predicted(k0, k1_):
        nonlocal evals
        evals += 1
        return shaft_at_plane(model, q, k0, k1_, obs[:, 0], plane)

    def residual(x):
        k1_ = x[1] if k1 is None else k1
        return (predicted(math.exp(x[0]), k1_) - obs[:, 1]) / scale

    if start is not None:
        k0_s = check_finite("start[0]", start[0])
        k1_s = check_finite("start[1]", start[1]) if k1 is None else k1
        if not k0_s > 0:
            raise ValueError(f"start[0] (k0) must be > 0 (got {start[0]!r})")
        u0, k1_0 = math.log(k0_s), min(max(k1_s, lo), hi)
    else:
        # the crossing observation is a tip observation at the plane: root-solve k0 on it for each k1 of a grid
        d_c, v_c = obs[np.argmin(obs[:, 0])]
        usable = 0.0 < v_c / math.copysign(1.0, q)
        grid = np.linspace(lo, hi, 9) if k1 is None else np.array([k1])
        starts = []
        for k1_ in grid:
            roots = []
            if usable:
                roots, n_ev, _ = k0_roots(model, q, plane, v_c, float(k1_))
                evals += n_ev
            # noise may put the crossing out of reach: then the paper's start (tissue term = joint stiffness)
            k0_ = roots[-1] if roots else _k0_start(model, plane, k1_)
            k0_ = max(k0_, 1e-300)
            sse = float(np.sum(((predicted(k0_, k1_) - obs[:, 1]) / scale) ** 2))
            starts.append((sse, math.log(k0_), k1_))
        _, u0, k1_0 = min(starts)
    k0_hat, k1_hat, sol, cond, ill = _fit_log_k0_k1(residual, u0, k1_0, k1, (lo, hi), obs[:, 0])
    res = predicted(k0_hat, k1_hat) - obs[:, 1]
    return Identification(
        model, q, k0_hat, k1_hat, obs, res, FIXED_PLANE, int(sol.nfev), evals,
        time.perf_counter() - started, bool(sol.success), ill_conditioned=ill, condition_number=cond,
        k1_given=k1 is not None,
    )
