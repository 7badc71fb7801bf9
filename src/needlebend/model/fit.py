r"""Identification from an observation set: every point of every observation, weighted.

Rossa et al. (§IV, eq. 14) fit k0, k1 to tip deflections with the tip load Q
measured beforehand in a thin tissue sample; §V-C names the alternative of
fitting Q together with k0 from several images. :func:`fit_observations`
does both, for any mix of tip, fixed-plane and whole-shape observations
(:mod:`.observations`):

.. math:: \min_x \sum_j \sum_{i \in j} \left(\frac{\hat v(a'_{ji}; d_j, x) - v'_{ji}}{\sigma_j}\right)^2,
          \qquad x = (\log|Q|,\ \log k_0,\ k_1,\ t),

where only the parameters not given are fitted (k0 always), v̂(a; d, x) is
the lateral position of the lumped model's shape at insertion depth d_j
interpolated at axial position a (the tip deflection for a tip
observation), σ_j the observation's SD (or, without SDs, the largest observed
|v|, so that the tolerances are scale-free: ordinary least squares), and
(a', v') the observed points in the frame of the axis turned by the tilt t
(:func:`needlebend.model.axis.rotate_frame`; t = 0 unless asked for).
Trust-region least squares (:func:`scipy.optimize.least_squares`) on x,
started from the best point of a coarse (k0, k1) grid with Q scaled to the
data at each point (the deflection is nearly proportional to Q).

Identifiability
---------------
The Jacobian J of the weighted residuals in x at the solution (central
differences) gives the condition number; above 1e8, or with fewer distinct
constraints than parameters, the fit is flagged ill-conditioned and its
prediction interval is infinite. The tip load needs observations at two or
more depths (one tip observation: for every Q there is a k0 reproducing it),
or a shape (its curvature near the tip carries Q/EI); one tip observation
with Q free is refused with ValueError.

Prediction interval (delta method)
----------------------------------
With independent normal errors of SD σ_j on every point, the parameter
covariance is C = (JᵀJ)⁻¹ (J weighted by 1/σ_j) and the tip path's SD at
depth d is sqrt(g(d)ᵀ C g(d)), g the path's derivative in x; the interval is
the path ± z·SD. Without SDs in the data the caller gives one SD for all
points. It covers the error of the parameters fitted from noisy data, not
the model's own error (docs/method.md).

Note on the lumped model's Q
----------------------------
Q fitted here is the load that makes the *lumped model* reproduce the data.
On the independent cut-path simulator (:mod:`needlebend.experiments.simulator`)
it comes out several times smaller than the simulator's bevel load, because
there the tissue balances most of the load within a few millimetres of the
tip (docs/observations.md); it is an effective parameter of the model, to
be compared between insertions, not a force sensor.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from .._checks import check_finite, check_in_range, check_positive
from .axis import MAX_TILT, rotate_frame
from .identification import DEFAULT_K1_BOUNDS, Identification
from .lumped import K1_RANGE, LumpedModel
from .observations import ObservationSet

__all__ = ["FitDetails", "fit_observations", "ILL_CONDITIONED"]

ILL_CONDITIONED = 1e8  # condition number of the weighted Jacobian above which a fit is flagged
_LOG_SPAN = 12.0 * math.log(10.0)  # k0 (and |Q|) searched ±12 decades about the start
_MAX_NFEV = 200  # least-squares iterations (each a few evaluations); well-posed fits take 5-20
_LINEAR_LOAD = 1e-4  # |Q|·L²/EI of the probe load that scales Q to the data (deflection ∝ Q there)


@dataclass(frozen=True, eq=False)
class FitDetails:
    """What :func:`fit_observations` fitted and how well the data determine it.

    Attributes
    ----------
    observation_set : ObservationSet
    parameters : tuple of str
        Names of the fitted coordinates x, from ("log_tip_load", "log_stiffness", "k1",
        "tilt"): log|Q|, log(T(s_ref)/|Q|) with T(s) = k0·s^k1 the tissue
        term of eq. (11) at s_ref (half the deepest depth), k1 and the tilt
        (rad). The stiffness-to-load ratio is nearly independent of Q in the
        data (the shape depends on Q/(K + T)), so the least squares converge
        in a few iterations.
    x : ndarray
        Their values at the solution.
    s_ref : float
        m.
    jacobian : ndarray, shape (n_points, len(parameters))
        Derivative of the predicted (minus observed) lateral positions, m, in x.
    tilt : float
        Fitted axis tilt, rad (0 unless fitted), positive toward +lateral.
    tip_load_fitted, tilt_fitted : bool
    at_bound : tuple of str
        Parameters that ended on a bound of their search range.
    verdict : str
        Identifiability in one line.
    parameter_sd : dict or None
        1-SD uncertainty of ``tip_load`` and ``k0`` (relative), ``k1`` and ``tilt`` (rad) where fitted,
        from the observations' SDs when given, else from the residual
        scatter when there are more points than parameters.
    reduced_chi2 : float
        Σ(residual/σ)²/(n − p) when the SDs are given; NaN otherwise.
    """

    observation_set: ObservationSet
    parameters: tuple
    x: np.ndarray
    s_ref: float
    jacobian: np.ndarray
    tilt: float
    tip_load_fitted: bool
    tilt_fitted: bool
    at_bound: tuple
    verdict: str
    parameter_sd: dict | None
    reduced_chi2: float

    def tilt_shift(self, axial: float) -> float:
        """How far the fitted tilt moves the axis at axial position ``axial`` (m): axial·sin(tilt), m."""
        return float(axial) * math.sin(self.tilt)

    def tip_path_interval(self, result: Identification, depths, deflection_sd, coverage: float = 0.95):
        """Delta-method interval of the tip path (module docstring); see :meth:`Identification.tip_path_interval`.

        ``deflection_sd`` (m) is the SD of every point when the observations
        give none; None when they do.
        """
        p = check_in_range("coverage", coverage, 0.0, 1.0)
        if p >= 1.0:
            raise ValueError(f"coverage must be in (0, 1) (got {coverage!r})")
        obs = self.observation_set
        if obs.has_sd:
            sd = np.concatenate([np.full(o.n_points, o.sd) for o in obs])
        else:
            if deflection_sd is None:
                raise ValueError("deflection_sd is required: the observations give no SD")
            sd = np.full(obs.n_points, check_positive("deflection_sd", deflection_sd, "m"))
        z = float(stats.norm.ppf(0.5 * (1.0 + p)))
        d = np.atleast_1d(np.asarray(depths, dtype=float))
        centre = result.tip_path(d)
        jw = self.jacobian / sd[:, None]
        grad = _path_gradient(result, self, d)
        try:
            cov = np.linalg.inv(jw.T @ jw)
        except np.linalg.LinAlgError:
            cov = None
        if cov is None or result.ill_conditioned:
            inf = np.full(d.shape, np.inf)
            return (-inf).reshape(np.shape(depths)), inf.reshape(np.shape(depths))
        half = z * np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", grad, cov, grad), 0.0))
        return (centre - half).reshape(np.shape(depths)), (centre + half).reshape(np.shape(depths))


def _unpack(names, x, sign, q_given, k1_given, s_ref):
    """(Q, k0, k1, tilt) from the fitted coordinates (see :class:`FitDetails`)."""
    val = dict(zip(names, (float(v) for v in x)))
    q = sign * math.exp(val["log_tip_load"]) if q_given is None else q_given
    k1 = val["k1"] if k1_given is None else k1_given
    k0 = math.exp(val["log_stiffness"] - k1 * math.log(s_ref)) * abs(q)
    return q, k0, float(k1), val.get("tilt", 0.0)


class _Problem:
    """The residual vector of an observation set as a function of x (one place for the prediction)."""

    def __init__(self, model: LumpedModel, obs: ObservationSet, q_given, k1_given, fit_tilt: bool):
        self.model, self.obs = model, obs
        self.q_given, self.k1_given, self.fit_tilt = q_given, k1_given, fit_tilt
        self.length = model.needle.length
        self.axial = np.concatenate([o.axial for o in obs])
        self.lateral = np.concatenate([o.lateral for o in obs])
        kinds = np.concatenate([[o.kind] * o.n_points for o in obs])
        self.tip_idx = np.flatnonzero(kinds == "tip")
        self.tip_depths = np.concatenate([[o.depth] * o.n_points for o in obs])[self.tip_idx]
        self.groups = []  # (depth, point slice) of plane and shape observations
        start = 0
        for o in obs:
            if o.kind != "tip":
                self.groups.append((o.depth, slice(start, start + o.n_points)))
            start += o.n_points
        self.names = tuple(
            n for n, free in (("log_tip_load", q_given is None), ("log_stiffness", True), ("k1", k1_given is None),
                              ("tilt", fit_tilt)) if free
        )
        self.s_ref = 0.5 * float(np.max(obs.depths))
        self.evaluations = 0

    def unpack(self, x, sign: float = 1.0):
        """(Q, k0, k1, tilt) from x = ([log|Q|], log(k0·s_ref^k1/|Q|), [k1], [tilt])."""
        return _unpack(self.names, x, sign, self.q_given, self.k1_given, self.s_ref)

    def misfit(self, q, k0, k1, tilt) -> np.ndarray:
        """Predicted minus observed lateral position of every point, m, in the frame turned by ``tilt``."""
        self.evaluations += 1
        a, v = (self.axial, self.lateral) if tilt == 0.0 else rotate_frame(self.axial, self.lateral, tilt)
        pred = np.empty_like(v)
        if self.tip_idx.size:
            pred[self.tip_idx] = self.model.tip_deflection(self.tip_depths, q, k0, k1)
        for depth, sl in self.groups:
            sh = self.model.shape(depth, q, k0, k1)
            pred[sl] = np.interp(a[sl] + (self.length - depth), sh.axial, sh.lateral)
        return pred - v


def _check_inputs(model, obs, tip_load, k1, k1_bounds):
    if not isinstance(model, LumpedModel):
        raise ValueError(f"model must be a LumpedModel (got {type(model).__name__})")
    if not isinstance(obs, ObservationSet):
        raise ValueError(f"observations must be an ObservationSet (got {type(obs).__name__})")
    obs.check_reach(model.needle.length)
    lo = check_in_range("k1_bounds[0]", k1_bounds[0], *K1_RANGE, closed_low=True)
    hi = check_in_range("k1_bounds[1]", k1_bounds[1], *K1_RANGE, closed_low=True)
    if not lo < hi:
        raise ValueError(f"k1_bounds must be increasing (got {k1_bounds!r})")
    if k1 is not None:
        k1 = check_in_range("k1", k1, *K1_RANGE, closed_low=True)
    if tip_load is not None:
        tip_load = check_finite("tip_load", tip_load)
        if tip_load == 0.0:
            raise ValueError("tip_load must be non-zero (got 0)")
        if abs(tip_load) > model.max_tip_load:
            raise ValueError(f"tip_load must be in [-{model.max_tip_load:.4g}, {model.max_tip_load:.4g}] N for this needle")
    return tip_load, k1, (lo, hi)


def _check_identifiable(obs: ObservationSet, n_params: int, tip_load, k1) -> None:
    has_shape = any(o.kind == "shape" for o in obs)
    if tip_load is None and not has_shape and obs.n_depths < 2:
        raise ValueError(
            f"fitting the tip load needs observations at two or more depths or a shape (got {len(obs)} "
            f"{'observation' if len(obs) == 1 else 'observations'} at one depth, {obs.depths[0] * 1e3:g} mm): "
            "for every tip load some k0 reproduces one tip deflection; give the tip load (Rossa et al. measure "
            "it in a thin tissue sample, §V-C)"
        )
    if obs.n_points < n_params:
        given = [] if tip_load is None else ["tip_load"]
        given += [] if k1 is None else ["k1"]
        raise ValueError(
            f"{n_params} parameters cannot be fitted to {obs.n_points} observed points; give "
            f"{' or '.join(n for n in ('tip_load', 'k1') if n not in given) or 'more observations'}"
        )


def _load_sign(obs: ObservationSet, tip_load) -> float:
    """Sign of the tip load: given, or the side the deepest point of each observation lies on."""
    deep = np.array([o.lateral[-1] for o in obs])
    total = float(np.sum(deep))
    if tip_load is not None:
        if total * tip_load < 0.0:
            raise ValueError(
                f"the observed deflections lie mostly on the side opposite the tip load ({tip_load:g} N): the "
                "lateral positions must be positive along the load (flip the sign of one of them)"
            )
        return math.copysign(1.0, tip_load)
    if total == 0.0:
        raise ValueError("the observations show no deflection: the tip load cannot be fitted")
    return math.copysign(1.0, total)


def fit_observations(
    model: LumpedModel,
    observations: ObservationSet,
    *,
    tip_load: float | None = None,
    k1: float | None = None,
    fit_tilt: bool = False,
    k1_bounds: tuple[float, float] = DEFAULT_K1_BOUNDS,
) -> Identification:
    """Fit k0 (and Q, k1, an axis tilt where not given) to every point of an observation set.

    Parameters
    ----------
    model : LumpedModel
    observations : ObservationSet
        Tip, fixed-plane and shape observations (:mod:`.observations`).
    tip_load : float, optional
        Transverse tip load Q, N (Rossa et al. §V-C). Fitted when not given:
        needs observations at two or more depths, or a shape.
    k1 : float, optional
        Tissue exponent of eq. (11); fitted (within ``k1_bounds``) when not given.
    fit_tilt : bool
        Fit a small tilt (|t| <= 5°) of the reference axis as a nuisance parameter.
    k1_bounds : (float, float)

    Returns
    -------
    Identification
        ``method="observations"``; ``observations`` holds one (depth,
        observed lateral) row per point and ``residuals`` the predicted minus
        observed lateral position of each (m, in the fitted axis's frame);
        ``details`` is a :class:`FitDetails` (the tilt, the verdict, the
        parameter SDs) and :meth:`Identification.tip_path_interval` uses it.

    Raises
    ------
    ValueError
        Observations off the needle, Q free with one tip observation, more
        parameters than points, data on the side opposite a given Q.
    """
    started = time.perf_counter()
    q_given, k1_given, bounds = _check_inputs(model, observations, tip_load, k1, k1_bounds)
    obs = observations
    prob = _Problem(model, obs, q_given, k1_given, bool(fit_tilt))
    _check_identifiable(obs, len(prob.names), q_given, k1_given)
    sign = _load_sign(obs, q_given)
    weights = _weights(obs)
    x0, lb, ub = _start(prob, sign, weights, bounds)

    def residual(x):
        return prob.misfit(*prob.unpack(x, sign)) * weights

    sol = optimize.least_squares(
        residual, x0, bounds=(lb, ub), method="dogbox", xtol=1e-8, ftol=1e-8, gtol=1e-8, max_nfev=_MAX_NFEV
    )
    stopped = sol.status == 0  # the evaluation limit, not a tolerance
    x = sol.x
    q, k0, k1_hat, tilt = prob.unpack(x, sign)
    misfit = prob.misfit(q, k0, k1_hat, tilt)
    jac = np.asarray(sol.jac) / weights[:, None]  # forward differences at the solution, m per unit x
    cond = _condition(jac * weights[:, None])
    at_bound = tuple(n for n, xi, lo, hi in zip(prob.names, x, lb, ub) if min(xi - lo, hi - xi) < 1e-6 * (1.0 + abs(xi)))
    n_pts, n_par = obs.n_points, len(prob.names)
    ill = cond > ILL_CONDITIONED or n_pts < n_par
    chi2 = float(np.sum((misfit * weights) ** 2) / (n_pts - n_par)) if obs.has_sd and n_pts > n_par else math.nan
    psd = _parameter_sd(jac, weights, misfit, obs.has_sd, ill, prob.names, prob.s_ref)
    details = FitDetails(
        obs, prob.names, x.copy(), prob.s_ref, jac, tilt, q_given is None, bool(fit_tilt), at_bound,
        _verdict(prob.names, cond, ill, at_bound, jac * weights[:, None], obs, psd, stopped), psd, chi2,
    )
    rows = np.column_stack([np.concatenate([[o.depth] * o.n_points for o in obs]), prob.lateral])
    return Identification(
        model, q, k0, k1_hat, rows, misfit, "observations", int(sol.nfev), prob.evaluations,
        time.perf_counter() - started, bool(sol.success) and not at_bound and not stopped, ill_conditioned=ill,
        condition_number=cond, k1_given=k1_given is not None, details=details,
    )


def _weights(obs: ObservationSet) -> np.ndarray:
    """1/σ per point: the observations' SDs, or 1/max|v| (ordinary least squares, scale-free)."""
    if obs.has_sd:
        return np.concatenate([np.full(o.n_points, 1.0 / o.sd) for o in obs])
    scale = max(max(float(np.max(np.abs(o.lateral))) for o in obs), 1e-12)
    return np.full(obs.n_points, 1.0 / scale)


def _start(prob: _Problem, sign: float, weights: np.ndarray, k1_bounds):
    """Start and bounds of x: k1 from a 3-point grid (or given), T(s_ref) = K, Q scaled to the data."""
    model = prob.model
    k1s = [prob.k1_given] if prob.k1_given is not None else [float(v) for v in np.linspace(*k1_bounds, 5)[1:4]]
    q_probe = sign * _LINEAR_LOAD * model.max_tip_load
    vw = prob.lateral * weights
    best = None
    for k1_ in k1s:
        k0_ = model.joint_stiffness / prob.s_ref**k1_  # tissue term = joint stiffness at s_ref
        q_ = q_probe if prob.q_given is None else prob.q_given
        pw = (prob.misfit(q_, k0_, k1_, 0.0) + prob.lateral) * weights
        if prob.q_given is None:  # deflection ∝ Q at small loads: the best scale in closed form
            scale = float(pw @ vw) / max(float(pw @ pw), 1e-300)
            q_ = sign * min(max(abs(q_probe * scale), 1e-9 * model.max_tip_load), 0.5 * model.max_tip_load)
            sse = float(vw @ vw) - float(pw @ vw) ** 2 / max(float(pw @ pw), 1e-300)
        else:
            sse = float((pw - vw) @ (pw - vw))
        if best is None or sse < best[0]:
            best = (sse, q_, k0_, k1_)
    _, q0, k00, k10 = best
    lq0 = math.log(abs(q0))
    x0, lb, ub = [], [], []
    if prob.q_given is None:
        top = math.log(model.max_tip_load)
        x0.append(lq0)
        lb.append(top - 2.0 * _LOG_SPAN)
        ub.append(top)
    z0 = math.log(k00) + k10 * math.log(prob.s_ref) - lq0
    x0.append(z0)
    lb.append(z0 - _LOG_SPAN)
    ub.append(z0 + _LOG_SPAN)
    if prob.k1_given is None:
        x0.append(k10)
        lb.append(k1_bounds[0])
        ub.append(k1_bounds[1])
    if prob.fit_tilt:
        x0.append(0.0)
        lb.append(-MAX_TILT)
        ub.append(MAX_TILT)
    lb, ub = np.array(lb), np.array(ub)
    x0 = np.clip(np.array(x0, dtype=float), np.nextafter(lb, np.inf), np.nextafter(ub, -np.inf))
    return x0, lb, ub


def _condition(jw: np.ndarray) -> float:
    sv = np.linalg.svd(jw, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv.size == jw.shape[1] and sv[-1] > 0 else math.inf


def _parameter_sd(jac, weights, misfit, has_sd: bool, ill: bool, names, s_ref) -> dict | None:
    n, p = jac.shape
    if ill or (not has_sd and n <= p):
        return None
    jw = jac * weights[:, None]
    try:
        cov = np.linalg.inv(jw.T @ jw)
    except np.linalg.LinAlgError:
        return None
    if not has_sd:  # σ from the residual scatter (weights are the constant 1/scale)
        cov = cov * float(np.sum((misfit * weights) ** 2)) / (n - p)
    idx = {name: i for i, name in enumerate(names)}
    # log k0 = log_stiffness + log|Q| − k1·log s_ref: its SD by the linear map
    g = np.zeros(p)
    g[idx["log_stiffness"]] = 1.0
    if "log_tip_load" in idx:
        g[idx["log_tip_load"]] = 1.0
    if "k1" in idx:
        g[idx["k1"]] = -math.log(s_ref)
    out = {"k0": float(math.sqrt(max(g @ cov @ g, 0.0)))}
    for key, name in (("tip_load", "log_tip_load"), ("k1", "k1"), ("tilt", "tilt")):
        if name in idx:
            out[key] = float(math.sqrt(max(cov[idx[name], idx[name]], 0.0)))
    return out


_LABELS = {"log_tip_load": "Q", "log_stiffness": "k0", "k1": "k1", "tilt": "axis tilt"}


#: Above these 1-SD uncertainties a fitted parameter is called poorly determined.
POOR_RELATIVE_SD = 0.10  # Q and k0
POOR_K1_SD = 0.1
POOR_TILT_SD = math.radians(0.5)


def _verdict(names, cond, ill, at_bound, jw, obs, psd, stopped) -> str:
    """Identifiability in one line: what is determined, how well, and what is not."""
    fitted = ", ".join(_LABELS[n] for n in names)
    where = f"{obs.n_points} points of {len(obs)} observations at {obs.n_depths} depths"
    if ill:
        worst = ""
        if np.all(np.isfinite(jw)) and jw.shape[0] >= jw.shape[1]:
            _, _, vt = np.linalg.svd(jw, full_matrices=False)
            worst = f"; least determined: {_LABELS[names[int(np.argmax(np.abs(vt[-1])))]]}"
        return f"{fitted} NOT determined by {where} (condition number {cond:.3g}{worst}): give more depths or fix a parameter"
    tail = f"; at the bound of its range: {', '.join(_LABELS[n] for n in at_bound)}" if at_bound else ""
    tail += "; the solver stopped at its evaluation limit" if stopped else ""
    if psd is None:
        return f"{fitted} fitted to {where} (condition number {cond:.3g}; no uncertainty: give SDs or more points){tail}"
    parts, poor = [], []
    for key, label, limit, fmt in (
        ("tip_load", "Q", POOR_RELATIVE_SD, lambda v: f"{100 * v:.2g} %"),
        ("k0", "k0", POOR_RELATIVE_SD, lambda v: f"{100 * v:.2g} %"),
        ("k1", "k1", POOR_K1_SD, lambda v: f"{v:.2g}"),
        ("tilt", "axis tilt", POOR_TILT_SD, lambda v: f"{math.degrees(v):.2g}°"),
    ):
        if key in psd:
            parts.append(f"{label} ± {fmt(psd[key])}")
            if psd[key] > limit:
                poor.append(label)
    state = f"poorly determined: {', '.join(poor)}" if poor else "determined"
    return f"{fitted} {state} by {where} (1 SD: {', '.join(parts)}; condition number {cond:.3g}){tail}"


def _path_gradient(result: Identification, details: FitDetails, d: np.ndarray) -> np.ndarray:
    """Derivative of the predicted tip path (m) at depths d in the fitted x (the tilt does not move it)."""
    model = result.model
    sign = math.copysign(1.0, result.tip_load)
    q_given = None if details.tip_load_fitted else result.tip_load
    k1_given = result.k1 if result.k1_given else None
    names, x = details.parameters, details.x

    def path(xv):
        q, k0, k1, _ = _unpack(names, xv, sign, q_given, k1_given, details.s_ref)
        return model.tip_deflection(d, q, k0, k1)

    cols = []
    for i, name in enumerate(names):
        if name == "tilt":
            cols.append(np.zeros(d.shape))
            continue
        h = 1e-6 * max(1.0, abs(x[i]))
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        if name == "log_tip_load" and up[i] > math.log(model.max_tip_load):  # on the load bound: one-sided
            up[i] = x[i]
        cols.append((path(up) - path(down)) / (up[i] - down[i]))
    return np.column_stack(cols)
