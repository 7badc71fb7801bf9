r"""Lumped needle model: rigid links and torsional springs (Rossa et al., §II–III).

The needle of length L is cut into ``n`` rigid links of length ℓ = L/n joined by
torsional springs. Joints are material points: joint ``k`` (k = 1 … n, counted
from the tip) sits at arc length s_k = k·ℓ from the tip; joint ``n`` is the
clamp at the needle base. In tissue, a joint's spring is the needle's own
stiffness plus the tissue term of eq. (11),

.. math:: T_k = k_0\,s_k^{k_1}, \qquad s_k = \ell\,(n - i + 1) \text{ for the paper's base-counted } i,

and joints outside the tissue are rigid. Every joint's compliance is written as

.. math:: c_k(d) = \frac{w_k(d)}{K + T_k}, \qquad K = \frac{EI\,n}{L}\ \text{(eq. 9)},

with a weight :math:`w_k(d)\in[0,1]` that says how much of the beam the joint
stands for at insertion depth ``d``. The scheme chooses the weights:

``"paper"``
    The paper: joint k stands for the link distal to it, ``w_k = clip(d/ℓ − k + 1, 0, 1)``.
    At grid depths d = mℓ this is exactly eqs. (9)–(12) (joints n−m+1 … n of the
    paper flexible, all with K + T_i). It is a rectangle rule of the beam's
    compliance, so it converges as O(1/n): 3 % too much deflection at n = 50.
``"hencky"`` (default)
    A Hencky bar chain: joint k stands for the half-links on either side of it
    (hat-function weights, ``w_k = ∫_0^d hat_k(s) ds / ℓ``), so the clamp joint
    counts half a link. It is a trapezoid rule of the beam's compliance and
    converges as O(1/n²): 0.02 % at n = 50.

Between grid depths both weightings change linearly (paper) or quadratically
(hencky) with depth, so the tip deflection is a continuous function of depth:
a joint becomes flexible progressively as the entry point sweeps across the
link it closes, instead of the paper's staircase.

Follower load and the backward sweep
------------------------------------
The tip load Q stays perpendicular to the last link (eq. 10). Its moment about
joint k is Q times the projection of the lever arm (tip − joint k) on the tip
link's direction, which involves only the angles ψ_j of links j ≤ k relative
to the tip link:

.. math:: \tau_k = Q \sum_{j=1}^{k} \ell\cos\psi_j, \qquad
          \theta_k = c_k\,\tau_k, \qquad \psi_{k+1} = \psi_k + \theta_k,\ \psi_1 = 0.

So one sweep from the tip to the clamp gives every joint angle explicitly, with
no iteration (eq. 12 solved exactly, large angles included). The clamp fixes the
absolute tip angle Θ = ψ_{n+1}, and the tip sits at
``e^{iΘ} Σ ℓ e^{−iψ_j}`` from the clamp. Because s_k, K and T_k do not depend on
the depth, the sweep is the same for every depth up to the partly flexible
joints at the entry point: the whole tip path costs one sweep.

Coordinates: ``axial`` is measured from the needle base (clamp) along the unbent
needle, the tissue surface is at ``axial = L − d``; ``lateral`` is positive in
the direction of the tip load. SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._checks import check_finite, check_in_range, check_nonnegative, check_range_array
from . import kernel as _kernel
from . import sweep_kernel as _sk
from .needle import Needle

__all__ = [
    "LumpedModel",
    "Shape",
    "SCHEMES",
    "radius_of_curvature",
    "solve_equilibrium_generic",
]

SCHEMES = ("hencky", "paper")
MAX_DEAD_LOAD = 1e3  # largest dimensionless free-space load |P|·L²/EI accepted
MAX_TIP_LOAD = 1e3  # largest dimensionless follower tip load |Q|·L²/EI accepted
K1_RANGE = (-10.0, 10.0)  # tissue exponent k1 accepted (the paper's values lie in 1.2 … 3.2)
N_LINKS_RANGE = (2, 100_000)  # number of rigid links accepted
_GRID_SNAP = 1e-9  # depths within this many links of a joint are snapped onto it
_ENTRY: dict = {}  # compiled entry points of the hot kernels (model.kernel.entry_point)


@dataclass(frozen=True, eq=False)
class Shape:
    """Equilibrium shape of the needle.

    Attributes
    ----------
    axial : ndarray, shape (n + 1,)
        Positions of the clamp, the joints and the tip along the unbent needle
        axis, m from the needle base; index 0 is the clamp, index -1 the tip.
    lateral : ndarray, shape (n + 1,)
        Lateral positions of the same points, m, positive along the load.
    insertion_depth : float
        Inserted length d, m (the needle length for free space).
    tip_angle : float
        Absolute angle of the last link, rad.
    """

    axial: np.ndarray
    lateral: np.ndarray
    insertion_depth: float
    tip_angle: float

    @property
    def tip_deflection(self) -> float:
        """Lateral tip position, m."""
        return float(self.lateral[-1])

    def radius_of_curvature(self, method: str = "circle") -> np.ndarray:
        """Radius of curvature at the joints, m; see :func:`radius_of_curvature` (eq. 13)."""
        return radius_of_curvature(self.axial, self.lateral, method)


@dataclass(frozen=True)
class LumpedModel:
    """Lumped needle–tissue model.

    Parameters
    ----------
    needle : Needle
        The needle (length, EI).
    n_links : int
        Number of rigid links n (the paper uses 50).
    scheme : {"hencky", "paper"}
        Joint weighting, see the module docstring. ``"paper"`` reproduces the
        paper exactly at grid depths; ``"hencky"`` is ~100× closer to the
        continuous beam at n = 50.
    """

    needle: Needle
    n_links: int = 50
    scheme: str = "hencky"
    # A memo of derived values (s_k^k1 per k1, evaluators per (depth, k1), ...): a new dict for each instance
    # (dataclasses.replace and unpickling make their own), left out of ==, hash and repr.
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        lo, hi = N_LINKS_RANGE
        if not isinstance(self.n_links, (int, np.integer)) or isinstance(self.n_links, bool) or not lo <= self.n_links <= hi:
            raise ValueError(f"n_links must be an integer in [{lo}, {hi}] (got {self.n_links!r})")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {list(SCHEMES)} (got {self.scheme!r})")

    # ------------------------------------------------------------------ geometry
    @property
    def link_length(self) -> float:
        """Link length ℓ = L/n, m."""
        return self.needle.length / self.n_links

    @property
    def _s(self) -> np.ndarray:
        """s_k = kℓ, m (k = 1 … n), made afresh (~1 µs): needed only where a memo of :attr:`_cache` is made."""
        return self.link_length * np.arange(1, self.n_links + 1)

    @property
    def joint_stiffness(self) -> float:
        """Needle joint stiffness K = EI·n/L, N·m/rad (eq. 9)."""
        k = self._cache.get("joint_stiffness")
        if k is None:
            k = self._cache["joint_stiffness"] = self.needle.flexural_rigidity / self.link_length
        return k

    @property
    def joint_arc_from_tip(self) -> np.ndarray:
        """Arc length s_k = kℓ from each joint to the tip, m (k = 1 … n)."""
        return self._s

    def tissue_stiffness(self, k0: float, k1: float) -> np.ndarray:
        """Tissue joint stiffness T_k = k0·s_k^k1, N·m/rad (eq. 11), k = 1 … n.

        ``k0`` is in N·m^(1−k1)/rad, ``k1`` is dimensionless.
        """
        k0 = check_nonnegative("k0", k0, "N·m^(1-k1)/rad")
        k1 = check_in_range("k1", k1, *K1_RANGE, closed_low=True)
        return k0 * self._s**k1

    def joint_weights(self, depth) -> np.ndarray:
        """Share w_k(d) ∈ [0, 1] of a link that joint k stands for at depth d.

        Parameters
        ----------
        depth : float or array_like, m

        Returns
        -------
        ndarray, shape depth.shape + (n,)
        """
        x = self._depth_in_links(depth)[..., None]
        k = np.arange(1, self.n_links + 1)
        return _weight(self.scheme, x - k)

    # ------------------------------------------------------------------ in tissue
    def tip_deflection(self, depth, tip_load: float, k0: float, k1: float):
        """Tip deflection at one or many insertion depths.

        Parameters
        ----------
        depth : float or array_like
            Insertion depth d, m, in [0, L].
        tip_load : float
            Follower tip load Q, N, perpendicular to the last link (eq. 10).
        k0 : float
            Tissue stiffness coefficient, N·m^(1−k1)/rad (eq. 11), >= 0.
        k1 : float
            Tissue stiffness exponent (eq. 11).

        Returns
        -------
        float or ndarray
            Lateral tip position, m, positive along Q; same shape as ``depth``.
        """
        if type(depth) is float or np.ndim(depth) == 0:
            if _kernel.active(self.n_links):
                fast = self._fast_scalar(depth, tip_load, k0, k1)
                if fast is not None:
                    return fast
            return self.depth_evaluator(depth, k1)(tip_load, k0)
        if type(depth) is np.ndarray and depth.ndim == 1 and depth.dtype == np.float64 and _kernel.active(self.n_links):
            fast = self._fast_path(depth, tip_load, k0, k1)
            if fast is not None:
                return fast
        x = self._depth_in_links(depth)
        defl = self._tip_path(np.atleast_1d(x), tip_load, k0, k1)[0]
        return defl.reshape(np.shape(depth))

    @property
    def max_tip_load(self) -> float:
        """Largest |Q| accepted, N: ``MAX_TIP_LOAD``·EI/L² (beyond it the needle would curl up on itself)."""
        limit = self._cache.get("max_tip_load")
        if limit is None:
            limit = self._cache["max_tip_load"] = MAX_TIP_LOAD * self.needle.flexural_rigidity / self.needle.length**2
        return limit

    def check_tip_load(self, tip_load) -> float:
        """``tip_load`` (N) as a float, or ValueError unless |Q| <= :attr:`max_tip_load` (the one place of this rule)."""
        return _check_tip_load(tip_load, self.max_tip_load)

    _check_tip_load = check_tip_load

    @property
    def max_dead_load(self) -> float:
        """Largest |P| of :meth:`free_space_deflection`, N: ``MAX_DEAD_LOAD``·EI/L²."""
        return MAX_DEAD_LOAD * self.needle.flexural_rigidity / self.needle.length**2

    def depth_evaluator(self, depth: float, k1: float):
        """A fast scalar function ``(tip_load, k0) -> tip deflection`` at one depth.

        Precomputes the joint weights and s_k^k1 of the joints that are
        flexible at ``depth`` (m), so that each call is one backward sweep (a
        compiled one where the work pays for it, else over plain floats, a
        few µs at n = 50): the inner loop of identification. Evaluators are
        kept per (depth, k1) on the model (they are immutable).
        """
        key = (depth, k1)
        try:
            ev = self._cache.get(key)
        except TypeError:  # unhashable input: the checks below say what is wrong
            ev, key = None, None
        if ev is not None:
            return ev
        x = self._scalar_depth_in_links(depth)
        k1 = check_in_range("k1", k1, *K1_RANGE, closed_low=True)
        n_tail = 1 if self.scheme == "paper" else 2
        full = min(max(math.floor(x) - (n_tail - 1), 0), self.n_links)
        tail = [_weight_scalar(self.scheme, x - k) for k in range(full + 1, min(full + n_tail, self.n_links) + 1)]
        while tail and tail[-1] == 0.0:
            tail.pop()
        reach = full + len(tail)
        weights = np.array([1.0] * full + tail)
        s_pow = self._s[:reach] ** k1
        ev = _DepthEvaluator(
            weights.tolist(), s_pow.tolist(), self.joint_stiffness, self.link_length, self.max_tip_load, weights, s_pow,
        )
        if key is not None:
            self._remember(key, ev)
        return ev

    def _remember(self, key, value) -> None:
        if len(self._cache) >= 4096:  # a bounded memo: start afresh rather than grow without end
            self._cache.clear()
        self._cache[key] = value

    def _s_pow(self, k1: float) -> np.ndarray:
        """s_k^k1 for every joint, kept per k1."""
        key = ("s_pow", k1)
        sp = self._cache.get(key)
        if sp is None:
            sp = self._s ** k1
            self._remember(key, sp)
        return sp

    def _fast_scalar(self, depth, tip_load, k0, k1):
        """One tip deflection by the compiled kernel when every input is plainly valid; None to take the checked path."""
        try:
            d, q, k0, k1 = float(depth), float(tip_load), float(k0), float(k1)
        except (TypeError, ValueError):
            return None
        cache = self._cache
        limit = cache.get("max_tip_load") or self.max_tip_load
        if not (0.0 <= d <= self.needle.length and -limit <= q <= limit and 0.0 <= k0 < math.inf
                and K1_RANGE[0] <= k1 <= K1_RANGE[1]):
            return None  # the checked path raises the one-line error
        x = d / self.link_length
        r = round(x)
        if abs(x - r) < _GRID_SNAP:
            x = float(r)
        sp = cache.get(("s_pow", k1))
        if sp is None:
            sp = self._s_pow(k1)
        args = (x, self.scheme == "paper", sp, self.joint_stiffness, self.link_length, q, k0)
        run = _ENTRY.get("tip_at")
        if run is None:
            run = _ENTRY["tip_at"] = _kernel.entry_point(_sk.tip_at, *args)
        return run(*args)

    def _fast_path(self, depth: np.ndarray, tip_load, k0, k1):
        """Tip deflections at many depths by the compiled kernel when every input is plainly valid, else None."""
        try:
            q, k0, k1 = float(tip_load), float(k0), float(k1)
        except (TypeError, ValueError):
            return None
        limit = self.max_tip_load
        if not (depth.size and 0.0 <= depth.min() and depth.max() <= self.needle.length and -limit <= q <= limit
                and 0.0 <= k0 < math.inf and K1_RANGE[0] <= k1 <= K1_RANGE[1]):
            return None  # (NaN fails too) the checked path raises the one-line error
        lateral, axial = np.empty(depth.size), np.empty(depth.size)
        _sk.tip_path(depth / self.link_length, self.scheme == "paper", self._s_pow(k1), self.joint_stiffness, k0, q,
                     self.link_length, lateral, axial)
        return lateral

    def tip_path(self, depths, tip_load: float, k0: float, k1: float) -> tuple[np.ndarray, np.ndarray]:
        """Tip positions (axial from the base, lateral), m, at many depths in one sweep."""
        x = np.atleast_1d(self._depth_in_links(depths))
        lat, ax = self._tip_path(x, tip_load, k0, k1)
        return ax, lat

    def shape(self, depth: float, tip_load: float, k0: float, k1: float) -> Shape:
        """Equilibrium shape at insertion depth ``depth`` (m); see :class:`Shape`."""
        x = float(self._depth_in_links(depth))
        c = self._compliance(k0, k1) * _weight(self.scheme, x - np.arange(1, self.n_links + 1))
        psi = _sweep_angles(c, self._check_tip_load(tip_load), self.link_length, "follower", 0.0)
        return self._shape_from_angles(psi, x * self.link_length)

    # ------------------------------------------------------------------ free space
    def free_space_deflection(self, load: float) -> Shape:
        """Cantilever under a dead tip load of fixed direction (a hung mass).

        The whole needle is flexible (all joints at their in-air weight for
        d = L, no tissue) and the load keeps the direction normal to the unbent
        needle (Rossa et al. §II, Fig. 3). Large deflections are solved exactly by
        shooting on the tip angle: for a trial tip angle the torques follow
        from a sweep from the tip (eq. 1–3) and the clamp condition Θ_0 = 0 is
        met by a bracketed root solve (the tip angle lies in (−π/2, π/2)).

        Parameters
        ----------
        load : float
            Load, N, along +lateral (use m·g for a hung mass m); |load|·L²/EI
            at most 1000 (the tip then hangs within 0.3 rad of vertical).

        Returns
        -------
        Shape
            ``tip_deflection`` in m, ``tip_angle`` in rad.
        """
        load = check_finite("load", load)
        c = np.full(self.n_links, 1.0 / self.joint_stiffness) * _weight(
            self.scheme, self.n_links - np.arange(1, self.n_links + 1)
        )
        ell = self.link_length

        def clamp_angle(alpha):
            return alpha - _sweep_angles(c, load, ell, "dead", alpha)[-1]

        limit = self.max_dead_load
        if abs(load) > limit:
            raise ValueError(
                f"load must be in [-{limit:.4g}, {limit:.4g}] N for this needle (|P|·L²/EI <= {MAX_DEAD_LOAD:g})"
            )
        alpha = 0.0
        if load != 0.0:
            # the physical root is the one nearest to ±π/2: scan down from there, then refine
            # (for large loads the shooting function also has roots where links wrap round)
            grid = math.copysign(1.0, load) * np.linspace(math.pi / 2, 0.0, 257)
            values = [clamp_angle(a) for a in grid]
            j = next(i for i in range(1, len(grid)) if values[i] == 0.0 or (values[i] > 0) != (values[0] > 0))
            from scipy import optimize  # imported where used: ``import needlebend`` stays light

            alpha = optimize.brentq(clamp_angle, grid[j], grid[j - 1], xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
        psi = _sweep_angles(c, load, ell, "dead", alpha)
        return self._shape_from_angles(psi, self.needle.length)

    # ------------------------------------------------------------------ internals
    def _depth_in_links(self, depth):
        d = check_range_array("depth", depth, 0.0, self.needle.length, "m")
        x = d / self.link_length
        r = np.round(x)
        return np.where(np.abs(x - r) < _GRID_SNAP, r, x)

    def _scalar_depth_in_links(self, depth) -> float:
        """Scalar version of :meth:`_depth_in_links` (no array overhead)."""
        try:
            d = float(depth)
        except (TypeError, ValueError):
            raise ValueError(f"depth must be a number in [0, {self.needle.length:g}] m (got {depth!r})") from None
        if not (math.isfinite(d) and 0.0 <= d <= self.needle.length):
            raise ValueError(f"depth must be in [0, {self.needle.length:g}] m (got {depth!r})")
        x = d / self.link_length
        r = round(x)
        return float(r) if abs(x - r) < _GRID_SNAP else x

    def _compliance(self, k0, k1) -> np.ndarray:
        """Full-weight joint compliances 1/(K + T_k), rad/(N·m)."""
        return 1.0 / (self.joint_stiffness + self.tissue_stiffness(k0, k1))

    def _tip_path(self, x: np.ndarray, tip_load, k0, k1):
        """Lateral and axial tip position at depths x (in links), one sweep."""
        q = self._check_tip_load(tip_load)
        n, ell = self.n_links, self.link_length
        c_full = self._compliance(k0, k1)
        if x.size == 0:
            return np.empty(0), np.empty(0)
        if _kernel.active(n + 4 * x.size):
            lateral, axial = np.empty(x.size), np.empty(x.size)
            _sk.tip_path(np.array(x, dtype=float).ravel(), self.scheme == "paper", self._s_pow(float(k1)),
                         self.joint_stiffness, float(k0), q, ell, lateral, axial)
            return lateral.reshape(x.shape), axial.reshape(x.shape)
        return self._tip_path_python(x, q, c_full)

    def _tip_path_python(self, x: np.ndarray, q: float, c_full: np.ndarray):
        """The reference (numpy) version of :meth:`_tip_path`."""
        n, ell = self.n_links, self.link_length
        # joints whose weight is 1 at depth x: the shared prefix of the sweep
        n_tail = 1 if self.scheme == "paper" else 2
        full = np.clip(np.floor(x).astype(int) - (n_tail - 1), 0, n)
        p_max = int(full.max())
        psi_pre, arm_pre, side_pre = _prefix_sweep(c_full[:p_max], q, ell)
        psi = psi_pre[full]
        arm = arm_pre[full]
        side = side_pre[full]
        reach = full.copy()
        for t in range(1, n_tail + 1):
            k = full + t  # 1-based joint index of this tail joint
            ok = k <= n
            kk = np.minimum(k, n)
            w = np.where(ok, _weight(self.scheme, x - kk), 0.0)
            cos_p, sin_p = np.cos(psi), np.sin(psi)
            arm = np.where(ok, arm + ell * cos_p, arm)
            side = np.where(ok, side - ell * sin_p, side)
            psi = psi + q * arm * w * c_full[kk - 1]
            reach = np.where(ok, kk, reach)
        # links beyond `reach` are straight along the axis
        lateral = np.sin(psi) * arm + np.cos(psi) * side
        axial = (n - reach) * ell + np.cos(psi) * arm - np.sin(psi) * side
        return lateral, axial

    def _shape_from_angles(self, psi: np.ndarray, depth: float) -> Shape:
        """Joint positions from the relative link angles ψ_1 … ψ_{n+1}."""
        ell = self.link_length
        theta_tip = psi[-1]
        absolute = theta_tip - psi[:-1]  # absolute angle of links 1 … n (from the tip)
        # walk from the clamp (link n) to the tip (link 1)
        du = ell * np.cos(absolute[::-1])
        dv = ell * np.sin(absolute[::-1])
        axial = np.concatenate([[0.0], np.cumsum(du)])
        lateral = np.concatenate([[0.0], np.cumsum(dv)])
        return Shape(axial, lateral, float(depth), float(theta_tip))


def _check_tip_load(tip_load, limit: float) -> float:
    """``tip_load`` as a float, or ValueError unless |Q| <= ``limit`` (N)."""
    q = check_finite("tip_load", tip_load)
    if abs(q) > limit:
        raise ValueError(
            f"tip_load must be in [-{limit:.4g}, {limit:.4g}] N for this needle (|Q|·L²/EI <= {MAX_TIP_LOAD:g}; got {q:g})"
        )
    return q


@dataclass(frozen=True, eq=False)
class _DepthEvaluator:
    """Tip deflection at a fixed depth as a function of (Q, k0): eq. (11)–(12) sweep.

    ``weights``/``s_pow_k1`` as floats for the Python reference sweep
    (:meth:`raw_python`), ``w_arr``/``sp_arr`` the same as arrays for the
    compiled one (:func:`needlebend.model.sweep_kernel.sweep`).
    """

    weights: list
    s_pow_k1: list
    stiffness: float
    ell: float
    max_tip_load: float
    w_arr: np.ndarray
    sp_arr: np.ndarray

    def __call__(self, tip_load: float, k0: float) -> float:
        q = _check_tip_load(tip_load, self.max_tip_load)
        k0 = check_nonnegative("k0", k0, "N·m^(1-k1)/rad")
        return self.raw(q, k0)

    def raw(self, q: float, k0: float) -> float:
        """As ``__call__`` without input checks (for solvers): the compiled sweep where it pays, else the reference."""
        if _kernel.active(len(self.weights)):
            return _sk.sweep(self.w_arr, self.sp_arr, self.stiffness, self.ell, q, k0)
        return self.raw_python(q, k0)

    def raw_python(self, q: float, k0: float) -> float:
        """The pure-Python backward sweep: the reference the compiled kernel is tested against."""
        psi = arm = side = 0.0
        ell, stiff = self.ell, self.stiffness
        cos, sin = math.cos, math.sin
        for w, sp in zip(self.weights, self.s_pow_k1):
            arm += ell * cos(psi)
            side -= ell * sin(psi)
            psi += q * arm * w / (stiff + k0 * sp)
        return sin(psi) * arm + cos(psi) * side


def _weight_scalar(scheme: str, tau: float) -> float:
    """:func:`_weight` for one float."""
    a = min(max(tau + 1.0, 0.0), 1.0)
    if scheme == "paper":
        return a
    b = min(max(tau, 0.0), 1.0)
    return 0.5 * a * a + b - 0.5 * b * b


def _weight(scheme: str, tau):
    """Joint weight as a function of τ = d/ℓ − k (depth past joint k, in links)."""
    tau = np.asarray(tau, dtype=float)
    if scheme == "paper":
        return np.clip(tau + 1.0, 0.0, 1.0)
    # hencky: integral of the hat function of half-width 1 centred on the joint
    a = np.clip(tau + 1.0, 0.0, 1.0)
    b = np.clip(tau, 0.0, 1.0)
    return 0.5 * a * a + b - 0.5 * b * b


def _prefix_sweep(c: np.ndarray, q: float, ell: float):
    """Backward sweep with full weights; states before joint 1 … after joint p.

    Returns arrays of length p + 1: the relative angle ψ of the next link, the
    lever arm Σ ℓ cos ψ_j and the side sum −Σ ℓ sin ψ_j over links already passed.
    """
    psi_out, arm_out, side_out = [0.0], [0.0], [0.0]
    psi = arm = side = 0.0
    cos, sin = math.cos, math.sin
    for cq in (q * c).tolist():
        arm += ell * cos(psi)
        side -= ell * sin(psi)
        psi += cq * arm
        psi_out.append(psi)
        arm_out.append(arm)
        side_out.append(side)
    return np.array(psi_out), np.array(arm_out), np.array(side_out)


def _sweep_angles(c: np.ndarray, load: float, ell: float, kind: str, tip_angle: float) -> np.ndarray:
    """Relative link angles ψ_1 … ψ_{n+1} from one sweep from the tip.

    ``kind="follower"``: load normal to the last link (eq. 10), the lever arm is
    projected on the tip link. ``kind="dead"``: load of fixed direction normal to
    the unbent needle, the lever arm is projected on the unbent axis, which
    needs the absolute tip angle ``tip_angle``.
    """
    n = len(c)
    psi = np.zeros(n + 1)
    arm = 0.0
    cos = math.cos
    cq = (load * c).tolist()
    follower = kind == "follower"
    for k in range(n):
        arm += ell * (cos(psi[k]) if follower else cos(tip_angle - psi[k]))
        psi[k + 1] = psi[k] + cq[k] * arm
    return psi


def radius_of_curvature(axial, lateral, method: str = "circle") -> np.ndarray:
    """Radius of curvature at the interior points of a polyline, m.

    Parameters
    ----------
    axial, lateral : array_like, shape (m,)
        Point coordinates u, v in m, m >= 3.
    method : {"circle", "paper"}
        ``"circle"`` (default): the radius of the circle through each point and
        its two neighbours, |a||b||c| / (2|(P_i − P_{i−1}) × (P_{i+1} − P_{i−1})|).
        Exact for points on a circle whatever their spacing; for the lumped
        chain (links ℓ, joint turn θ) it is ℓ / (2 sin(θ/2)).
        ``"paper"``: eq. (13) as printed, ρ_i = [1 + (Δv/Δu)²]^{3/2} /
        |(v_{i+1} − 2v_i + v_{i−1}) / (u_i − u_{i−1})²|. It assumes points evenly
        spaced in u and uses a one-sided slope, so it is only O(h) accurate
        where the slope is not zero, and on points evenly spaced in arc length
        (the needle's joints) it tends to R/cos²φ at slope angle φ, not R.

    Returns
    -------
    ndarray, shape (m − 2,)
        ``inf`` where the three points are collinear.
    """
    u = np.asarray(axial, dtype=float)
    v = np.asarray(lateral, dtype=float)
    if u.shape != v.shape or u.ndim != 1 or u.size < 3:
        raise ValueError("axial and lateral must be 1-D arrays of the same length >= 3")
    if method == "paper":
        du = u[1:-1] - u[:-2]
        slope = (v[1:-1] - v[:-2]) / du
        second = (v[2:] - 2 * v[1:-1] + v[:-2]) / du**2
        with np.errstate(divide="ignore"):
            return (1 + slope**2) ** 1.5 / np.abs(second)
    if method != "circle":
        raise ValueError(f"method must be 'circle' or 'paper' (got {method!r})")
    au, av = u[1:-1] - u[:-2], v[1:-1] - v[:-2]  # P_i − P_{i−1}
    bu, bv = u[2:] - u[1:-1], v[2:] - v[1:-1]  # P_{i+1} − P_i
    cu, cv = u[2:] - u[:-2], v[2:] - v[:-2]  # P_{i+1} − P_{i−1}
    cross = np.abs(au * cv - av * cu)
    with np.errstate(divide="ignore"):
        return np.hypot(au, av) * np.hypot(bu, bv) * np.hypot(cu, cv) / (2.0 * cross)


def solve_equilibrium_generic(
    model: LumpedModel,
    depth: float,
    load: float,
    k0: float = 0.0,
    k1: float = 1.0,
    kind: str = "follower",
) -> np.ndarray:
    """Joint angles from a generic nonlinear solve of the full joint system.

    The paper's "iterative" calculation, kept as a test oracle and benchmark
    baseline: the n equations θ_i·(K + T_i)/w_i = τ_i(θ) with the torques from
    the base-frame Jacobian, eqs. (1)–(4), (10), (12), solved together by
    MINPACK's hybrid method (:func:`scipy.optimize.root`). Nothing of the
    backward sweep is used.

    Parameters
    ----------
    model : LumpedModel
    depth : float
        Insertion depth, m (ignored for ``kind="dead"``: free space, d = L).
    load : float
        Tip load, N.
    k0, k1 : float
        Tissue parameters (eq. 11); ignored for ``kind="dead"``.
    kind : {"follower", "dead"}

    Returns
    -------
    ndarray, shape (n,)
        Relative joint angles θ_i, rad, counted from the base as in the paper
        (θ_1 at the clamp, θ_n at the joint next to the tip).
    """
    n, ell = model.n_links, model.link_length
    if kind == "dead":
        x = float(n)
        c = np.full(n, 1.0 / model.joint_stiffness)
    else:
        x = float(model._depth_in_links(depth))
        c = model._compliance(k0, k1)
    c_base = (c * _weight(model.scheme, x - np.arange(1, n + 1)))[::-1]  # the paper's order, i = 1 … n

    def torques(theta):
        absolute = np.cumsum(theta)  # Θ_j = Σ_{p≤j} θ_p
        if kind == "follower":
            fu, fv = load * np.sin(absolute[-1]), -load * np.cos(absolute[-1])  # eq. (10), sign flipped below
            fu, fv = -fu, -fv  # load along +lateral
        else:
            fu, fv = 0.0, load
        cos_tail = np.cumsum((ell * np.cos(absolute))[::-1])[::-1]  # Σ_{j≥i} ℓ cos Θ_j
        sin_tail = np.cumsum((ell * np.sin(absolute))[::-1])[::-1]
        return fv * cos_tail - fu * sin_tail  # eq. (2)–(3)

    theta = np.zeros(n)
    # load stepping (continuation) from the unloaded needle: robust for large angles
    for fraction in (0.25, 0.5, 0.75, 1.0):

        def residual(th, f=fraction):
            return th - f * c_base * torques(th)

        from scipy import optimize

        sol = optimize.root(residual, theta, method="hybr", tol=1e-14)
        if not sol.success and np.max(np.abs(residual(sol.x))) > 1e-12:
            raise RuntimeError(f"generic solve did not converge: {sol.message}")
        theta = sol.x
    return theta


def shape_from_joint_angles(model: LumpedModel, theta_base: np.ndarray, depth: float) -> Shape:
    """Shape from paper-ordered joint angles θ_1 … θ_n (eq. 4)."""
    absolute = np.cumsum(theta_base)
    ell = model.link_length
    axial = np.concatenate([[0.0], np.cumsum(ell * np.cos(absolute))])
    lateral = np.concatenate([[0.0], np.cumsum(ell * np.sin(absolute))])
    return Shape(axial, lateral, float(depth), float(absolute[-1]))
