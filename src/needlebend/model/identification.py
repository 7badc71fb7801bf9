r"""Identification of the tissue parameters k0, k1 (Rossa et al., §IV, Algorithm 1).

Given the tip load Q and observed tip deflections v_j at insertion depths d_j,
find k0 (N·m^(1−k1)/rad) and k1 of eq. (11) and predict the tip path.

Methods
-------
``"root"`` (k1 given, one observation)
    For moderate loads the deflection falls strictly as k0 grows, from the
    no-tissue deflection v(k0 = 0) down to 0, so k0 follows from one
    observation by a bracketed root solve (Brent) on log k0: exact to solver
    tolerance. At large loads v(k0) is not monotone: then every root is
    bracketed by a scan in log k0 (:mod:`needlebend.model.k0_roots`), the
    largest k0 (the branch that continues the small-load solution) is
    reported and all of them are kept in ``k0_solutions`` with
    ``ambiguous=True``. Observations outside (0, :func:`reachable_deflection`)
    cannot be reached by any k0 >= 0 and are refused.
``"pattern-search"`` (the paper's Algorithm 1)
    A generalized pattern search (GPS, positive basis 2N: poll ±each
    coordinate, opportunistic; expand the mesh ×2 on success, contract ×0.5 on
    failure) on x = (log10 k0, k1) within bounds, minimising eq. (14),
    C = Σ_j |(v̂_j − |v_j|)/v̂_j|. Defaults follow MATLAB's ``psoptimset``:
    initial mesh 1, mesh tolerance 1e-6, function tolerance 1e-6, at most
    100·N iterations. Start: k1 = 1.5 and the k0 for which the tissue term at
    the deepest observation equals the needle's joint stiffness (T = K).
``"fixed-plane-least-squares"`` (:func:`identify_fixed_plane`, in :mod:`.fixed_plane`)
    A probe held at a fixed plane z_p sees the shaft, not the tip: the
    observations are the shaft's lateral offsets at z_p for insertion depths
    d >= z_p. The same trust-region least squares on (log k0, k1), with the
    lumped model's shape interpolated at the plane as the prediction; started
    like ``"least-squares"`` from the crossing observation (the shallowest,
    where the tip is at the plane: a tip observation).
``"least-squares"`` (several observations)
    Trust-region least squares (:func:`scipy.optimize.least_squares`) on
    (log k0, k1) of the residuals v̂_j − v_j (divided by the largest observed
    deflection, so that the tolerances do not depend on its scale), started from the best
    point of a coarse k1 grid (each k1 with its root-solved k0). Reports the
    Jacobian's condition number and flags an ill-conditioned fit.

One observation cannot determine two parameters
-----------------------------------------------
With k1 free, every k1 has exactly one k0 that reproduces a single
observation, so the solutions form a curve k0(k1), all with zero residual.
A pattern search stops at whichever point of that curve it meets first from
its start; the answer depends on the start, not on the data. The result
therefore also carries that curve (``family_k1``, ``family_k0``) and the band
of tip paths it predicts (:meth:`Identification.tip_path_band`): the honest
answer to "how sure is this prediction?". Give k1 (the paper notes it is
constant for a tissue) or several observations to pin both down.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._checks import check_in_range, check_positive
from . import kernel as _kernel
from . import sweep_kernel as _sk
from .k0_roots import is_monotone, k0_roots, max_deflection
from .lumped import K1_RANGE, LumpedModel, Shape
from .pattern_search import PatternSearchResult, pattern_search

if TYPE_CHECKING:
    from .fit import FitDetails

__all__ = [
    "Identification",
    "identify",
    "identify_fixed_plane",
    "shaft_at_plane",
    "reachable_deflection",
    "pattern_search",
    "PatternSearchResult",
    "METHODS",
    "RESULT_METHODS",
    "FIXED_PLANE",
    "ObservationError",
]

#: Every value :attr:`Identification.method` takes (what ran), in one place: the
#: three of :func:`identify`, :func:`identify_fixed_plane`'s,
#: :func:`needlebend.model.fit.fit_observations`'s, and the two of
#: :func:`needlebend.model.path_fit.identify_path` (its ``PATH_METHODS``).
RESULT_METHODS = ("root", "pattern-search", "least-squares", "fixed-plane-least-squares", "observations",
                  "path-least-squares", "fixed-plane-path-least-squares")
#: The fit from shaft offsets at a fixed probe plane (:func:`identify_fixed_plane`).
FIXED_PLANE = RESULT_METHODS[3]
#: The methods fitted to shaft offsets at a fixed plane, not to tip observations.
FIXED_PLANE_METHODS = (FIXED_PLANE, RESULT_METHODS[6])
#: The ``method`` choices of :func:`identify`: ``"auto"`` and its three methods.
METHODS = ("auto", *RESULT_METHODS[:3])


class ObservationError(ValueError):
    """An observation :func:`identify` refuses; the message names it by number, in SI.

    Attributes
    ----------
    index : int
        0-based position of the observation.
    field : {"depth", "deflection"}
        What is wrong with it.
    low, high : float
        The allowed open range of that field, m (for a deflection: along the tip load).
    """

    def __init__(self, message: str, *, index: int, field: str, low: float, high: float):
        super().__init__(message)
        self.index, self.field, self.low, self.high = index, field, low, high
DEFAULT_K1_BOUNDS = (0.0, 4.0)
DEFAULT_K1_MESH_SCALE = 0.25  # pattern search: k1 step per unit mesh (log10 k0 steps 1); picks the stopping point
MAX_K1_MESH_SCALE = 4.0  # one step of 4 spans the default k1 bounds [0, 4]
_LOG10_K0_SPAN = 12.0  # pattern-search / least-squares search ±12 decades about the start
_FAMILY_SIZE = 41
_ROOT_TOL = 1e-9  # largest |residual| / |observation| of a converged root solve
_EXACT_TOL = 1e-5  # the same for a pattern search on one observation (mesh tolerance 1e-6 in log10 k0)


@dataclass(frozen=True, eq=False)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    model : LumpedModel
    tip_load : float
        Q, N.
    k0 : float
        N·m^(1−k1)/rad.
    k1 : float
        Dimensionless.
    observations : ndarray, shape (m, 2)
        (depth, deflection) pairs, m.
    residuals : ndarray, shape (m,)
        Predicted minus observed deflection at each observation, m.
    method : str
        The method that ran.
    iterations, evaluations : int
        Solver iterations and model evaluations.
    time_s : float
        Wall-clock time of the identification, s.
    converged : bool
    ill_conditioned : bool
        True when the data cannot determine the parameters fitted (one
        observation with k1 free, or a least-squares Jacobian with condition
        number above 1e8).
    condition_number : float
        Of the least-squares Jacobian in (log k0, k1); NaN otherwise.
    family_k1, family_k0 : ndarray or None
        For one observation with k1 free: the curve of (k0, k1) pairs that
        reproduce the observation exactly.
    k1_given : bool
        True when k1 was given (only k0 was fitted).
    details : needlebend.model.fit.FitDetails or None
        For ``method="observations"`` (:func:`needlebend.model.fit.fit_observations`):
        the observation set, the fitted tip load and axis tilt, the
        identifiability verdict; ``observations`` then holds one (depth,
        observed lateral) row per point.
    k0_solutions : ndarray or None
        Method ``"root"``: every k0 that reproduces the observation, ascending
        (more than one only at large loads, where v(k0) is not monotone).
    ambiguous : bool
        True when several k0 reproduce the observation; ``k0`` is the largest.
    """

    model: LumpedModel
    tip_load: float
    k0: float
    k1: float
    observations: np.ndarray
    residuals: np.ndarray
    method: str
    iterations: int
    evaluations: int
    time_s: float
    converged: bool
    ill_conditioned: bool = False
    condition_number: float = math.nan
    family_k1: np.ndarray | None = None
    family_k0: np.ndarray | None = None
    k1_given: bool = False
    details: FitDetails | None = None
    k0_solutions: np.ndarray | None = None
    ambiguous: bool = False

    def __post_init__(self):
        if self.method not in RESULT_METHODS:
            raise ValueError(f"method must be one of {list(RESULT_METHODS)} (got {self.method!r})")

    @property
    def from_fixed_plane(self) -> bool:
        """True when fitted to shaft offsets at a fixed plane (:func:`identify_fixed_plane`), not tip observations."""
        return self.method in FIXED_PLANE_METHODS

    @property
    def residual_rms(self) -> float:
        """Root-mean-square residual, m."""
        return float(np.sqrt(np.mean(self.residuals**2)))

    def tip_path(self, depths) -> np.ndarray:
        """Predicted tip deflection (m) at insertion depths ``depths`` (m)."""
        return self.model.tip_deflection(depths, self.tip_load, self.k0, self.k1)

    def shape(self, depth: float) -> Shape:
        """Predicted needle shape at insertion depth ``depth`` (m)."""
        return self.model.shape(depth, self.tip_load, self.k0, self.k1)

    def tip_path_band(self, depths) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest tip deflection (m) over the parameter family.

        Only for one observation with k1 free; every member of the family
        reproduces the observation, so the band is what the data leave open.
        """
        if self.family_k1 is None:
            raise ValueError("tip_path_band needs a one-observation identification with k1 free")
        paths = np.array(
            [self.model.tip_deflection(depths, self.tip_load, k0, k1) for k0, k1 in zip(self.family_k0, self.family_k1)]
        )
        return paths.min(axis=0), paths.max(axis=0)

    def tip_path_interval(self, depths, deflection_sd: float, coverage: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Interval of the predicted tip deflection (m) when each observed deflection has error SD ``deflection_sd``.

        The observation errors are taken as independent and normal with SD
        ``deflection_sd`` (m, > 0); ``coverage`` in (0, 1) is the probability
        the interval holds the model's path at each depth.

        - One observation, k1 given: exact. The fitted k0 is monotone in the
          observed deflection and the path monotone in k0, so the interval is
          the paths identified from the deflection ± z·SD (z the normal
          quantile); beyond the reachable range the limits k0 = 0 and
          k0 → ∞ (no deflection) are used.
        - One observation, k1 free: the same for every member of the
          parameter family, and the envelope: what the data leave open
          (:meth:`tip_path_band`) widened by the measurement error.
        - Several observations: the linearised (delta-method) interval,
          path ± z·σ(d) with σ² = g(d)ᵀ C g(d), C = SD²·(JᵀJ)⁻¹, J and g
          the derivatives of the observed and predicted deflections in
          (log k0[, k1]). Infinite where the fit cannot determine the
          parameters.

        Returns
        -------
        low, high : ndarray
            m, at ``depths``.
        """
        if self.details is not None:  # an observation-set fit: its own delta method (model.fit)
            return self.details.tip_path_interval(self, depths, deflection_sd, coverage)
        if self.from_fixed_plane:
            raise ValueError("tip_path_interval needs tip observations (this fit is from shaft offsets at a fixed plane)")
        sd = check_positive("deflection_sd", deflection_sd, "m")
        p = check_in_range("coverage", coverage, 0.0, 1.0)
        if p >= 1.0:
            raise ValueError(f"coverage must be in (0, 1) (got {coverage!r})")
        from scipy import stats  # imported where used: ``import needlebend`` stays light

        z = float(stats.norm.ppf(0.5 * (1.0 + p)))
        d = np.atleast_1d(np.asarray(depths, dtype=float))
        if len(self.observations) == 1:
            if not self.k1_given and self.family_k1 is None:  # k1 fitted to one number, no family: undetermined
                inf = np.full(np.shape(depths), np.inf)
                return -inf, inf
            k1s = [self.k1] if self.family_k1 is None else list(self.family_k1) + [self.k1]
            depth, defl = self.observations[0]
            paths = [self._path_from(d, depth, defl + dz * z * sd, k1) for k1 in k1s for dz in (-1.0, 1.0)]
            if self.family_k1 is not None:
                paths.append(self.tip_path(d))
            paths = np.array(paths)
            return paths.min(axis=0).reshape(np.shape(depths)), paths.max(axis=0).reshape(np.shape(depths))
        centre = self.tip_path(d)
        half = z * sd * self._linear_sd_factor(d)
        return (centre - half).reshape(np.shape(depths)), (centre + half).reshape(np.shape(depths))

    def _path_from(self, d, depth, defl, k1) -> np.ndarray:
        """Path (m) identified from one (depth, deflection) for ``k1``; the reachable limits beyond its range."""
        q = self.tip_load
        along = defl * math.copysign(1.0, q)
        if along <= 0.0:  # no deflection: k0 -> infinity, the needle stays on its axis
            return np.zeros_like(d)
        if along >= abs(reachable_deflection(self.model, q, depth, k1=k1)):
            return self.model.tip_deflection(d, q, 0.0, k1)
        return self.model.tip_deflection(d, q, _root_k0(self.model, q, depth, defl, k1)[0], k1)

    def _linear_sd_factor(self, d) -> np.ndarray:
        """sqrt(g(d)ᵀ (JᵀJ)⁻¹ g(d)): the path's SD per unit observation SD (delta method)."""
        fitted = [math.log(max(self.k0, 1e-300))] + ([] if self.k1_given else [self.k1])

        def predict(x, depths):
            k1 = self.k1 if self.k1_given else x[1]
            return self.model.tip_deflection(depths, self.tip_load, math.exp(x[0]), k1)

        def jacobian(depths):
            cols = []
            for i in range(len(fitted)):
                step = 1e-6 * max(1.0, abs(fitted[i]))
                up, down = list(fitted), list(fitted)
                up[i] += step
                down[i] -= step
                cols.append((predict(up, depths) - predict(down, depths)) / (2.0 * step))
            return np.column_stack(cols)

        jac = jacobian(self.observations[:, 0])
        grad = jacobian(d)
        try:
            cov = np.linalg.inv(jac.T @ jac)
        except np.linalg.LinAlgError:
            return np.full(d.shape, np.inf)
        var = np.einsum("ij,jk,ik->i", grad, cov, grad)
        if self.ill_conditioned or not np.all(np.isfinite(var)):
            return np.full(d.shape, np.inf)
        return np.sqrt(np.maximum(var, 0.0))


def reachable_deflection(
    model: LumpedModel, tip_load: float, depth: float, *, k1: float | None = None,
    k1_bounds: tuple[float, float] = DEFAULT_K1_BOUNDS,
) -> float:
    """Largest tip deflection (m, signed like the load) any k0 >= 0 can give at ``depth`` (m).

    For moderate loads it is the no-tissue (k0 = 0) deflection, and every
    deflection strictly between 0 and it is reached by exactly one k0 for each
    k1. At large loads the no-tissue needle may curl past its axis while some
    k0 > 0 deflects it further along the load: then it is the maximum over k0
    (:func:`needlebend.model.k0_roots.max_deflection`) for ``k1``, or, with
    ``k1=None``, over 9 values of k1 evenly spaced in ``k1_bounds``.
    """
    q = model.check_tip_load(tip_load)
    if q == 0.0:
        raise ValueError("tip_load must be non-zero (got 0)")
    depth = check_in_range("depth", depth, 0.0, model.needle.length, "m")
    if k1 is not None:
        k1s = [check_in_range("k1", k1, *K1_RANGE, closed_low=True)]
    elif is_monotone(model, q, depth, min(k1_bounds)):  # v(0) is the maximum for every k1 >= 0 alike
        k1s = [max(min(k1_bounds), 0.0)]
    else:
        k1s = np.linspace(*k1_bounds, 9)
    return math.copysign(max(abs(max_deflection(model, q, depth, float(k))) for k in k1s), q)


def identify(
    model: LumpedModel,
    tip_load: float,
    observations,
    k1: float | None = None,
    method: str = "auto",
    k1_bounds: tuple[float, float] = DEFAULT_K1_BOUNDS,
    *,
    k1_mesh_scale: float = DEFAULT_K1_MESH_SCALE,
) -> Identification:
    """Identify the tissue parameters from observed tip deflections.

    Parameters
    ----------
    model : LumpedModel
    tip_load : float
        Transverse tip load Q, N (Rossa et al. §V-C), != 0.
    observations : sequence of (depth, deflection)
        Insertion depths (m, in (0, L]) and observed tip deflections (m, with
        the sign of Q: positive along the load).
    k1 : float, optional
        Known tissue exponent (e.g. from an earlier insertion in the same
        tissue). Only k0 is fitted when given.
    method : {"auto", "root", "pattern-search", "least-squares"}
        ``"auto"``: ``"root"`` for one observation with k1 given,
        ``"pattern-search"`` for one observation with k1 free (the paper's
        method, plus the parameter family), ``"least-squares"`` otherwise.
    k1_bounds : (float, float)
        Search range of k1 for the free-k1 methods and the family.
    k1_mesh_scale : float
        Pattern search with k1 free only: the k1 step per unit mesh, against
        1 for log10 k0 (in (0, 4]; default 0.25). With one observation every
        point of the curve k0(k1) fits exactly, so this step decides where on
        that curve the search stops, and so the k1 it reports (Rossa et al.
        Table II's k1 is such a stopping point) and the path it predicts.
        It does not change how well the observation is met.

    Returns
    -------
    Identification
    """
    import scipy.optimize  # noqa: F401  imported on first use, before the clock starts (time_s is the fit alone)

    started = time.perf_counter()
    q = _check_load(model, tip_load)
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)} (got {method!r})")
    lo, hi = _check_k1_bounds(k1_bounds)
    k1_mesh_scale = check_in_range("k1_mesh_scale", k1_mesh_scale, 0.0, MAX_K1_MESH_SCALE)
    if k1 is not None:
        k1 = check_in_range("k1", k1, *K1_RANGE, closed_low=True)
    obs = _check_observations(model, q, observations, k1, (lo, hi))
    if method == "auto":
        if len(obs) == 1:
            method = "root" if k1 is not None else "pattern-search"
        else:
            method = "least-squares"
    if method == "root":
        if len(obs) != 1 or k1 is None:
            raise ValueError("method 'root' needs exactly one observation and a given k1")
        return _identify_root(model, q, obs, k1, started)
    if method == "pattern-search":
        return _identify_pattern_search(model, q, obs, k1, (lo, hi), started, k1_mesh_scale)
    return _identify_least_squares(model, q, obs, k1, (lo, hi), started)


# ---------------------------------------------------------------------- helpers
def _check_load(model: LumpedModel, tip_load) -> float:
    """Q as a float: non-zero and within the model's bound |Q|·L²/EI <= MAX_TIP_LOAD (one rule, in the model)."""
    q = model.check_tip_load(tip_load)
    if q == 0.0:
        raise ValueError("tip_load must be non-zero (got 0)")
    return q


def _check_k1_bounds(k1_bounds) -> tuple[float, float]:
    if k1_bounds is DEFAULT_K1_BOUNDS:
        return k1_bounds
    lo = check_in_range("k1_bounds[0]", k1_bounds[0], *K1_RANGE, closed_low=True)
    hi = check_in_range("k1_bounds[1]", k1_bounds[1], *K1_RANGE, closed_low=True)
    if not lo < hi:
        raise ValueError(f"k1_bounds must be increasing (got {k1_bounds!r})")
    return lo, hi


def _as_pairs(observations, pair: str) -> np.ndarray:
    """``observations`` as an (m, 2) float array, or a one-line error naming the ``pair`` layout."""
    try:
        obs = np.asarray(observations, dtype=float).reshape(-1, 2)
    except (TypeError, ValueError):
        raise ValueError(f"observations must be a sequence of {pair} pairs") from None
    if len(obs) == 0:
        raise ValueError(f"observations must hold at least one {pair} pair")
    return obs


def _check_observations(model: LumpedModel, q: float, observations, k1, k1_bounds) -> np.ndarray:
    obs = _as_pairs(observations, "(depth_m, deflection_m)")
    length = model.needle.length
    for j, (depth, defl) in enumerate(obs):
        if not (math.isfinite(depth) and 0.0 < depth <= length):
            raise ObservationError(f"observation {j + 1}: depth must be in (0, {length:g}] m (got {depth!r})",
                                   index=j, field="depth", low=0.0, high=length)
        if not math.isfinite(defl):
            raise ValueError(f"observation {j + 1}: deflection must be finite (got {defl!r})")
        reach = reachable_deflection(model, q, depth, k1=k1, k1_bounds=k1_bounds)
        if not 0.0 < defl / math.copysign(1.0, q) < abs(reach):
            raise ObservationError(
                f"observation {j + 1}: deflection at depth {depth:g} m must be in (0, {abs(reach):g}) m "
                f"along the tip load, the range any k0 >= 0 can reach (got {defl:g})",
                index=j, field="deflection", low=0.0, high=abs(reach),
            )
    return obs


def _k0_start(model: LumpedModel, depth: float, k1: float) -> float:
    """k0 for which the tissue term at the entry point equals the joint stiffness."""
    return model.joint_stiffness / depth**k1


def _root_k0(model: LumpedModel, q: float, depth: float, defl: float, k1: float):
    """The largest k0 reproducing one observation for a given k1; (k0, evaluations, iterations, all roots).

    The largest root lies on the branch that continues the small-load
    solution (deflection decreasing to 0 as k0 grows); ValueError when no
    k0 >= 0 reproduces the observation.
    """
    roots, evals, iters = k0_roots(model, q, depth, defl, k1)
    if not roots:
        raise ValueError(f"no k0 >= 0 reproduces deflection {defl:g} m at depth {depth:g} m for k1 = {k1:g}")
    return roots[-1], evals, iters, roots


def _residuals(model, q, obs, k0, k1) -> np.ndarray:
    return model.tip_deflection(obs[:, 0], q, k0, k1) - obs[:, 1]


def _family(model, q, depth, defl, k1_bounds):
    """The (k1, k0) pairs that reproduce one observation, k1 on a grid (k1 values no k0 reaches are left out)."""
    grid = np.linspace(k1_bounds[0], k1_bounds[1], _FAMILY_SIZE)
    if is_monotone(model, q, depth, float(grid[0])) and _kernel.active(_FAMILY_SIZE * 40 * model.n_links):
        weights, _ = _flexible_joints(model, [depth])
        s = np.ascontiguousarray(model.joint_arc_from_tip[: weights.shape[1]])
        k0s = np.empty(grid.size)
        _sk.family_k0(weights[0], s, model.joint_stiffness, model.link_length, q, float(defl), float(depth), grid, k0s)
        found = k0s >= 0.0
        return grid[found], k0s[found]
    k1s, k0s = [], []
    for k1 in np.linspace(k1_bounds[0], k1_bounds[1], _FAMILY_SIZE):
        roots = k0_roots(model, q, depth, defl, float(k1))[0]
        if roots:
            k1s.append(float(k1))
            k0s.append(roots[-1])
    return np.array(k1s), np.array(k0s)


def _identify_root(model, q, obs, k1, started) -> Identification:
    depth, defl = obs[0]
    k0, evals, iters, roots = _root_k0(model, q, depth, defl, k1)
    res = np.array([model.depth_evaluator(depth, k1).raw(q, k0) - defl])
    converged = bool(abs(res[0]) <= _ROOT_TOL * abs(defl))
    return Identification(
        model, q, k0, k1, obs, res, "root", iters, evals, time.perf_counter() - started, converged, k1_given=True,
        k0_solutions=np.array(roots), ambiguous=len(roots) > 1,
    )


def _identify_pattern_search(model, q, obs, k1, k1_bounds, started, k1_mesh_scale) -> Identification:
    deepest = obs[np.argmax(obs[:, 0]), 0]
    evaluators: dict[float, list] = {}

    def predicted(k0, k1_):
        evs = evaluators.get(k1_)
        if evs is None:
            evs = evaluators[k1_] = [model.depth_evaluator(d, k1_).raw for d in obs[:, 0]]
        return [ev(q, k0) for ev in evs]

    observed = np.abs(obs[:, 1]).tolist()

    def cost(x):  # eq. (14), summed over observations; |v̂| so that Q < 0 works alike
        k0, k1_ = 10.0 ** x[0], (x[1] if k1 is None else k1)
        return sum(abs((abs(v) - o) / v) for v, o in zip(predicted(k0, k1_), observed))

    k1_start = min(max(1.5, k1_bounds[0]), k1_bounds[1]) if k1 is None else k1
    log_k0 = math.log10(_k0_start(model, deepest, k1_start))
    if k1 is None:
        x0 = [log_k0, k1_start]
        lower = [log_k0 - _LOG10_K0_SPAN, k1_bounds[0]]
        upper = [log_k0 + _LOG10_K0_SPAN, k1_bounds[1]]
        scale = [1.0, k1_mesh_scale]
    else:
        x0, lower, upper, scale = [log_k0], [log_k0 - _LOG10_K0_SPAN], [log_k0 + _LOG10_K0_SPAN], [1.0]
    if _kernel.active(400 * model.n_links * len(obs)):
        ps = _pattern_search_compiled(model, q, obs, k1, x0, lower, upper, scale)
    else:
        ps = pattern_search(cost, x0, lower, upper, scale=scale)
    k0_hat = 10.0 ** ps.x[0]
    k1_hat = float(ps.x[1]) if k1 is None else k1
    res = _residuals(model, q, obs, k0_hat, k1_hat)
    family_k1 = family_k0 = None
    if k1 is None and len(obs) == 1:
        family_k1, family_k0 = _family(model, q, obs[0, 0], obs[0, 1], k1_bounds)
    # one observation can be met exactly: a search that stopped short of it has not converged
    converged = ps.converged and (len(obs) > 1 or abs(res[0]) <= _EXACT_TOL * abs(obs[0, 1]))
    return Identification(
        model, q, k0_hat, k1_hat, obs, res, "pattern-search", ps.iterations, ps.evaluations,
        time.perf_counter() - started, converged,
        ill_conditioned=(k1 is None and len(np.unique(obs[:, 0])) < 2),
        family_k1=family_k1, family_k0=family_k0, k1_given=k1 is not None,
    )


_PS_MESSAGES = (
    "objective reached its target", "change in objective below tolerance", "mesh size below tolerance",
    "maximum iterations reached", "maximum function evaluations reached",
)


def _flexible_joints(model, depths):
    """Joint weights of each depth (rows padded with zeros) and the number of flexible joints of each."""
    evs = [model.depth_evaluator(float(d), 1.0) for d in depths]
    n_flex = np.array([len(ev.weights) for ev in evs], dtype=np.int64)
    weights = np.zeros((len(evs), max(1, int(n_flex.max()))))
    for row, ev in zip(weights, evs):
        row[: len(ev.weights)] = ev.w_arr
    return weights, n_flex


def _pattern_search_compiled(model, q, obs, k1, x0, lower, upper, scale) -> PatternSearchResult:
    """:func:`pattern_search` on eq. (14) in the compiled kernel (the same polls; see ``sweep_kernel``)."""
    weights, n_flex = _flexible_joints(model, obs[:, 0])
    s = np.ascontiguousarray(model.joint_arc_from_tip[: weights.shape[1]])
    nvar = len(x0)
    x_out = np.empty(nvar)
    f, it, evals, mesh, converged, reason = _sk.pattern_search_eq14(
        weights, s, n_flex, model.joint_stiffness, model.link_length, q, np.abs(obs[:, 1]),
        math.nan if k1 is None else float(k1), np.asarray(x0, float), np.asarray(lower, float), np.asarray(upper, float),
        np.asarray(scale, float), 1.0, 1e-6, 1e-6, 100 * nvar, 2000 * nvar, x_out,
    )
    return PatternSearchResult(x_out, float(f), int(it), int(evals), float(mesh), bool(converged), _PS_MESSAGES[reason])


def _identify_least_squares(model, q, obs, k1, k1_bounds, started) -> Identification:
    deepest = np.argmax(obs[:, 0])
    d_ref, v_ref = obs[deepest]
    evals = 0

    scale = float(np.max(np.abs(obs[:, 1])))  # ordinary least squares, made scale-free for the tolerances

    def residual(x):
        nonlocal evals
        evals += 1
        k1_ = x[1] if k1 is None else k1
        return _residuals(model, q, obs, math.exp(x[0]), k1_) / scale

    # start: best of a coarse k1 grid, each with the k0 that fits the deepest observation
    grid = np.linspace(k1_bounds[0], k1_bounds[1], 9) if k1 is None else np.array([k1])
    starts = []
    for k1_ in grid:
        roots, n_ev, _ = k0_roots(model, q, d_ref, v_ref, float(k1_))
        evals += n_ev
        k0_ = max(roots[-1] if roots else _k0_start(model, d_ref, k1_), 1e-300)
        starts.append((np.sum(_residuals(model, q, obs, k0_, k1_) ** 2), math.log(k0_), k1_))
    _, u0, k1_0 = min(starts)
    k0_hat, k1_hat, sol, cond, ill = _fit_log_k0_k1(residual, u0, k1_0, k1, k1_bounds, obs[:, 0])
    return Identification(
        model, q, k0_hat, k1_hat, obs, _residuals(model, q, obs, k0_hat, k1_hat), "least-squares", int(sol.nfev), evals,
        time.perf_counter() - started, bool(sol.success), ill_conditioned=ill, condition_number=cond,
        k1_given=k1 is not None,
    )


def _fit_log_k0_k1(residual, u0, k1_0, k1, k1_bounds, depths):
    """Trust-region least squares on (log k0[, k1]) from a start; the conditioning verdict.

    Returns k0, k1, the scipy result, the Jacobian's condition number and
    whether the fit is ill-conditioned (condition > 1e8, or fewer distinct
    depths than fitted parameters).
    """
    span = _LOG10_K0_SPAN * math.log(10.0)
    if k1 is None:
        x0, lb, ub = [u0, k1_0], [u0 - span, k1_bounds[0]], [u0 + span, k1_bounds[1]]
    else:
        x0, lb, ub = [u0], [u0 - span], [u0 + span]
    x0 = np.clip(x0, np.nextafter(lb, np.inf), np.nextafter(ub, -np.inf))
    from scipy import optimize

    sol = optimize.least_squares(residual, x0, bounds=(lb, ub), x_scale=1.0, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    k0_hat = math.exp(sol.x[0])
    k1_hat = float(sol.x[1]) if k1 is None else k1
    n_params = 2 if k1 is None else 1
    sv = np.linalg.svd(sol.jac, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if len(sv) == n_params and sv[-1] > 0 else math.inf
    ill = cond > 1e8 or len(np.unique(depths)) < n_params
    return k0_hat, k1_hat, sol, cond, ill


def __getattr__(name):
    """The fixed-probe identification lives in :mod:`.fixed_plane`; its names are still found here (PEP 562)."""
    if name in ("identify_fixed_plane", "shaft_at_plane"):
        from . import fixed_plane

        return getattr(fixed_plane, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
