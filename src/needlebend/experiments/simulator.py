r"""Ground-truth insertion simulator: a geometrically exact rod in a cut-path foundation.

This is the *reference* the evaluation measures the lumped estimator against,
so it is built on a different and richer mechanical model (no inverse crime):
the tissue is an elastic foundation that resists lateral *displacement* of the
shaft away from the path the tip has cut, not a joint stiffness; the part of
the needle outside the tissue bends; axial tip force and shaft friction load
the needle in compression; nothing is lumped.

Geometry
--------
Tissue frame: ``x`` along the insertion axis, 0 at the tissue surface, > 0 in
the tissue; ``y`` lateral, positive along the transverse tip load Q. The
needle base (the clamp) moves along the axis: at insertion depth ``d`` (the
base travel since the tip touched the surface, as an insertion robot reports
it) the clamp sits at (d − L, 0) with the needle tangent along +x. Shapes are
reported like :class:`needlebend.Shape`: ``axial`` from the clamp along the
unbent axis and ``lateral`` from it.

The rod (planar Kirchhoff rod, inextensible, unshearable)
----------------------------------------------------------
With arc length s ∈ [0, L] from the clamp, tangent angle θ(s), bending moment
m(s) and internal force n(s) = (n_x, n_y) (exerted on [0, s] by [s, L]):

.. math::
    x' = \cos\theta, \quad y' = \sin\theta, \quad EI\,\theta' = m,

    m' = -(\cos\theta\, n_y - \sin\theta\, n_x), \quad n' = -f,

    x(0) = d - L,\ y(0) = 0,\ \theta(0) = 0, \qquad m(L) = 0,\ n(L) = F_{tip}.      (R1)

No small-angle approximation is made: without tissue this is the elastica,
and the tests check it against Bisshopp & Drucker's large-deflection values.

Loads
-----
* **Bevel tip force** (follower by default, i.e. fixed in the tip's frame):

  .. math:: F_{tip} = Q\,(-\sin\theta_L, \cos\theta_L) - P\,(\cos\theta_L, \sin\theta_L),     (R2)

  Q the transverse component, P the axial one (P = Q·tan β for bevel angle β,
  Rossa et al. §V-C), both those of the layer the tip is in and ramped in over
  the first ``engagement_depth`` of the insertion (∝ depth² at contact). ``tip_force="dead"`` keeps
  the direction fixed, F = (−P, Q) (for the beam-column oracle).
* **Cut-path elastic foundation** (Winkler springs, per unit length of shaft
  in the tissue, x > 0):

  .. math:: f_y = -k(x)\,\bigl(y - y_p(x)\bigr),                                  (R3)

  where y_p(x) is the lateral position the tip had when it was at x (the path
  it cut). The springs of the tissue cut during the current step anchor on the
  path interpolated quadratically through the previous tip positions and the
  current one. With
  ``path_memory=False`` the springs anchor on the straight axis, y_p ≡ 0 (the
  classic beam on an elastic foundation, for the Hetényi oracle).
* **Friction**: f = −b(x)·(cos θ, sin θ) per unit length in the tissue, against
  the needle's advance. It and P load the shaft in compression (the
  beam-column effect is part of (R1): n enters the moment balance).
* **Bevel rotations** (``flips``): a 180° rotation of the bevel at insertion
  depth f reverses Q for every step past f; ``duty_cycle`` (spinning for a
  fraction α of the advance, which averages the transverse force away)
  scales Q by 1 − α.

Consequence of (R3): the shaft follows the tip. Away from the tip the springs
hold the needle on its own path; near the tip, over the foundation's length
1/β, β = (k/4EI)^{1/4}, the tip load pushes the needle off it, and the tip
cuts a curved path. For a steady state in a uniform foundation (a long needle
well inside, no compression) the tip sits on the path it cuts, and the
boundary layer u = y − y_p satisfies EI u'''' + k u = 0 with u(0) = 0,
EI(y_p'' + u'') = 0 and EI u''' = Q at the tip: the path is a circle of
curvature

.. math:: \kappa = \frac{Q}{EI\,\beta}.                                            (R4)

(R4) is how the presets' foundation moduli are chosen (:mod:`needlebend.experiments.presets`).

Discretization and solution
---------------------------
(R1) is discretized by the trapezoidal (box) rule, O(h²), on intervals of
L/``n_elements`` refined ``tip_refinement`` times over the last ``tip_zone``
of the needle, where the tip's boundary layer of length 1/β lives (defaults:
190 intervals of 1 mm and 80 of 0.125 mm). The foundation integral over the interval that the tissue
surface crosses uses the exact integral of the linear interpolant over the
covered part (weights a², 2a − a² of the two nodes, a the covered fraction),
so the solution is a continuous function of the depth. The unknowns
(x, y, θ, m, n_x, n_y) at every node give a band system (6 sub- and 7
super-diagonals), solved by Newton's method with an analytic Jacobian; the
residual, the Jacobian and the band LU factorisation are compiled loops
(:mod:`needlebend.experiments.rod_kernel`; numba, or plain Python without it,
much slower). Each step starts from the quadratic extrapolation of the last
three steps' solutions in the depth (the linear one, and plain Newton, are
the fall-backs), factorises the matrix there and keeps it while the updates
shrink at least tenfold (one or two iterations per step); the covered
fractions, the anchors of the newly cut tissue and k(x) are updated at every
iteration, and the anchors' dependence on the tip enters as a rank-one term.
The insertion advances in internal steps of ``step`` (the cut path is
recorded at every step) and results are sampled at the requested depths.

SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from .._checks import check_in_range, check_nonnegative, check_positive
from ..model._bevel import check_flips
from ..model.needle import Needle
from . import rod_kernel as rk

__all__ = [
    "Insertion",
    "Layer",
    "SolverSettings",
    "Tissue",
    "simulate_insertion",
    "steady_curvature",
    "foundation_for_curvature",
]

# ---------------------------------------------------------------------- tissue
@dataclass(frozen=True)
class Layer:
    """One tissue layer, from ``start`` (m below the surface) to the next layer.

    Parameters
    ----------
    start : float
        Depth where the layer begins, m (the first layer starts at 0).
    foundation_modulus : float
        Winkler modulus k, N/m² (lateral force per unit shaft length per unit
        lateral offset from the cut path), >= 0.
    tip_load : float
        Transverse component Q of the bevel tip force while the tip is in this
        layer, N.
    axial_tip_force : float
        Axial component P of the tip force, N, >= 0 (compresses the needle).
    friction : float
        Axial shaft friction b per unit length of shaft in this layer, N/m, >= 0.
    name : str
    """

    start: float
    foundation_modulus: float
    tip_load: float
    axial_tip_force: float = 0.0
    friction: float = 0.0
    name: str = ""

    def __post_init__(self):
        check_nonnegative("start", self.start, "m")
        check_nonnegative("foundation_modulus", self.foundation_modulus, "N/m²")
        check_in_range("tip_load", self.tip_load, -1e3, 1e3, "N")
        check_nonnegative("axial_tip_force", self.axial_tip_force, "N")
        check_nonnegative("friction", self.friction, "N/m")


@dataclass(frozen=True, eq=False)
class Tissue:
    """Layered tissue with an optional lateral-stiffness variation along the depth.

    Parameters
    ----------
    layers : tuple of Layer
        Sorted by ``start``; the first starts at 0 m (a tuple: ``tuple(layers)``).
    transition : float
        Width, m, over which k, b, Q and P blend from one layer to the next
        (a smooth step; a physical interface is never perfectly sharp, and a
        blend keeps the discretization error smooth).
    modulus_grid, modulus_factor : float ndarray, optional
        A multiplicative factor on k, given on increasing depths (m): trial to
        trial inhomogeneity (fat and muscle in biological tissue). Linear
        interpolation, constant beyond the ends. Default 1 everywhere.
    engagement_depth : float
        Depth over which the tip force builds up after contact, m, > 0: the
        bevel face enters the tissue progressively, so the cutting force grows
        with the engaged face area, ∝ depth² at first; a smooth step
        3t² − 2t³ (t = depth/engagement_depth) models it. Default 3.5 mm,
        the bevel length 2·r_out/tan β of an 18 G needle with a 20° bevel.
        (A force that rises faster than ∝ depth² makes the cut-path model
        singular at contact: nothing yet holds the tip laterally.)
    """

    layers: tuple
    transition: float = 1e-3
    modulus_grid: np.ndarray | None = None
    modulus_factor: np.ndarray | None = None
    engagement_depth: float = 3.5e-3

    def __post_init__(self):
        layers = self.layers
        if not isinstance(layers, tuple):
            raise ValueError(f"layers must be a tuple of Layer (got {type(layers).__name__}); pass tuple(layers)")
        if not layers or not all(isinstance(ly, Layer) for ly in layers):
            raise ValueError("layers must be a non-empty tuple of Layer")
        if layers[0].start != 0.0:
            raise ValueError(f"layers[0].start must be 0 m (got {layers[0].start:g})")
        starts = [ly.start for ly in layers]
        if any(b <= a for a, b in zip(starts, starts[1:])):
            raise ValueError(f"layers must start at strictly increasing depths (got {starts})")
        check_positive("transition", self.transition, "m")
        check_positive("engagement_depth", self.engagement_depth, "m")
        if (self.modulus_grid is None) != (self.modulus_factor is None):
            raise ValueError("modulus_grid and modulus_factor must be given together")
        if self.modulus_grid is not None:
            for name in ("modulus_grid", "modulus_factor"):
                v = getattr(self, name)
                if not (isinstance(v, np.ndarray) and v.dtype == np.float64):
                    raise ValueError(f"{name} must be a float ndarray (got {type(v).__name__}); "
                                     f"pass np.asarray({name}, dtype=float)")
            g, f = self.modulus_grid, self.modulus_factor
            if g.ndim != 1 or g.shape != f.shape or g.size < 2 or np.any(np.diff(g) <= 0):
                raise ValueError("modulus_grid must be increasing and of the shape of modulus_factor (>= 2 values)")
            if not (np.all(np.isfinite(f)) and np.all(f > 0)):
                raise ValueError("modulus_factor must be finite and > 0")

    @classmethod
    def homogeneous(cls, foundation_modulus, tip_load, axial_tip_force=0.0, friction=0.0, **kwargs) -> Tissue:
        """One-layer tissue."""
        return cls((Layer(0.0, foundation_modulus, tip_load, axial_tip_force, friction),), **kwargs)

    def _blend(self, x, attr: str):
        """Layer property at depths x (m), smooth steps of width ``transition`` between layers."""
        x = np.asarray(x, dtype=float)
        val = np.full(x.shape, float(getattr(self.layers[0], attr)))
        for prev, ly in zip(self.layers, self.layers[1:]):
            t = np.clip((x - ly.start) / self.transition + 0.5, 0.0, 1.0)
            w = t * t * (3.0 - 2.0 * t)  # C¹ smooth step centred on the interface
            val = val + w * (float(getattr(ly, attr)) - float(getattr(prev, attr)))
        return val

    def foundation_modulus(self, x) -> np.ndarray:
        """k(x), N/m², at depths x (m); the first layer's value above the surface."""
        k = self._blend(x, "foundation_modulus")
        if self.modulus_grid is not None:
            k = k * np.interp(x, self.modulus_grid, self.modulus_factor)
        return k

    def friction(self, x) -> np.ndarray:
        """b(x), N/m."""
        return self._blend(x, "friction")

    def tip_forces(self, x_tip: float) -> tuple[float, float]:
        """(Q, P), N, with the tip at depth ``x_tip`` (m); 0 before contact."""
        t = min(max(x_tip / self.engagement_depth, 0.0), 1.0)
        ramp = t * t * (3.0 - 2.0 * t)
        return (ramp * float(self._blend(x_tip, "tip_load")), ramp * float(self._blend(x_tip, "axial_tip_force")))


# ---------------------------------------------------------------------- settings and result
@dataclass(frozen=True)
class SolverSettings:
    """Discretization and solver settings of :func:`simulate_insertion`.

    Parameters
    ----------
    n_elements : int
        Intervals along the needle outside the tip zone (h = L/n_elements).
    tip_zone : float
        Length, m, next to the tip meshed ``tip_refinement`` times finer: the
        tip's boundary layer of length 1/β (≥ 3 mm in the presets) lives there.
    tip_refinement : int
        Refinement factor of the tip zone (1: uniform mesh).
    step : float
        Largest internal insertion step, m; the cut path is recorded at every step.
    first_step : float
        First internal step after contact, m.
    step_growth : float
        Ratio of successive internal steps until ``step`` is reached (>= 1).
    tolerance : float
        Newton stops when the update of every angle is below this (rad) and
        of every position below this times L; Newton converges quadratically,
        so the error left is of the order of its square.
    max_iterations : int
        Per step; exceeding it raises :class:`RuntimeError`.
    shape_points : int
        Points per reported shape (resampled evenly in arc length).
    """

    n_elements: int = 200
    tip_zone: float = 0.01
    tip_refinement: int = 8
    step: float = 1e-3
    first_step: float = 0.05e-3
    step_growth: float = 1.25
    tolerance: float = 1e-8
    max_iterations: int = 40
    shape_points: int = 201

    def __post_init__(self):
        if not isinstance(self.n_elements, (int, np.integer)) or not 8 <= self.n_elements <= 100_000:
            raise ValueError(f"n_elements must be an integer in [8, 100000] (got {self.n_elements!r})")
        check_in_range("step", self.step, 0.0, 0.05, "m")
        check_nonnegative("tip_zone", self.tip_zone, "m")
        check_in_range("first_step", self.first_step, 0.0, self.step, "m")
        check_in_range("step_growth", self.step_growth, 1.0, 10.0, closed_low=True)
        if not isinstance(self.tip_refinement, (int, np.integer)) or not 1 <= self.tip_refinement <= 1000:
            raise ValueError(f"tip_refinement must be an integer in [1, 1000] (got {self.tip_refinement!r})")
        check_in_range("tolerance", self.tolerance, 0.0, 1e-3)
        if not isinstance(self.max_iterations, (int, np.integer)) or self.max_iterations < 1:
            raise ValueError(f"max_iterations must be an integer >= 1 (got {self.max_iterations!r})")
        if not isinstance(self.shape_points, (int, np.integer)) or self.shape_points < 2:
            raise ValueError(f"shape_points must be an integer >= 2 (got {self.shape_points!r})")


@dataclass(frozen=True, eq=False)
class Insertion:
    """One simulated insertion, sampled at the requested depths. SI units.

    Attributes
    ----------
    depth : ndarray, shape (m,)
        Insertion depth d (base travel), m.
    tip_axial, tip_lateral : ndarray, shape (m,)
        Tip position from the clamp along and across the unbent axis, m; the
        true tip deflection is ``tip_lateral``.
    tip_angle : ndarray, shape (m,)
        θ at the tip, rad.
    shape_arc : ndarray, shape (p,)
        Arc length from the clamp of the shape points, m.
    shape_axial, shape_lateral : ndarray, shape (m, p)
        Needle shape at each depth (clamp first), m.
    base_axial_force : ndarray
        Axial force at the clamp, N, positive against the insertion (P plus
        friction): −n_x(0).
    base_lateral_load : ndarray
        Net lateral load on the needle, n_y(0), N, positive along +y.
    base_moment : ndarray
        Moment of all loads about the clamp, m(0) = EI θ'(0), N·m.
    tip_load, axial_tip_force : ndarray
        Q and P acting at each depth, N.
    path_x, path_y : ndarray
        The cut path: tip positions in the tissue frame at every internal step, m.
    needle : Needle
    tissue : Tissue
    settings : SolverSettings
    newton_iterations : int
        Total Newton iterations over all internal steps.
    """

    depth: np.ndarray
    tip_axial: np.ndarray
    tip_lateral: np.ndarray
    tip_angle: np.ndarray
    shape_arc: np.ndarray
    shape_axial: np.ndarray
    shape_lateral: np.ndarray
    base_axial_force: np.ndarray
    base_lateral_load: np.ndarray
    base_moment: np.ndarray
    tip_load: np.ndarray
    axial_tip_force: np.ndarray
    path_x: np.ndarray
    path_y: np.ndarray
    needle: Needle
    tissue: Tissue
    settings: SolverSettings
    newton_iterations: int = 0

    @property
    def tip_deflection(self) -> np.ndarray:
        """True tip deflection, m (the lateral tip position)."""
        return self.tip_lateral

    def sensor_force(self) -> np.ndarray:
        """Lateral force F_R at a base sensor, N, in Lehmann et al.'s convention (eq. 2).

        F_R = F_1 − F_2 is the net lateral load *against* the bending: −n_y(0).
        """
        return -self.base_lateral_load

    def sensor_moment(self, offset: float = 0.0) -> np.ndarray:
        """Moment M_R at a sensor origin ``offset`` (m) behind the clamp, N·m, Lehmann et al. eq. (1).

        M_R = −(m(0) + c·n_y(0)): the moment of the loads about the sensor
        origin, with the sign of Lehmann et al.'s balance.
        """
        return -(self.base_moment + float(offset) * self.base_lateral_load)

    def shaft_lateral_at(self, tissue_depth: float) -> np.ndarray:
        """Lateral shaft position where it crosses the plane x = ``tissue_depth`` (m), per depth.

        What a transverse probe held fixed at that plane sees. NaN while the
        tip has not reached the plane.
        """
        z = float(tissue_depth)
        out = np.full(self.depth.shape, np.nan)
        for j, d in enumerate(self.depth):
            x = self.shape_axial[j] + (d - self.needle.length)  # tissue frame
            if x[-1] >= z and x[0] <= z:
                out[j] = float(np.interp(z, x, self.shape_lateral[j]))
        return out


# ---------------------------------------------------------------------- closed-form helpers
def steady_curvature(tip_load: float, foundation_modulus: float, flexural_rigidity: float) -> float:
    """Curvature κ = Q/(EI·β), 1/m, of the path cut in a uniform foundation (eq. R4).

    β = (k/4EI)^{1/4}. Valid deep in the tissue, without axial compression.
    """
    beta = (check_positive("foundation_modulus", foundation_modulus, "N/m²") / (4.0 * flexural_rigidity)) ** 0.25
    return float(tip_load) / (flexural_rigidity * beta)


def foundation_for_curvature(tip_load: float, curvature: float, flexural_rigidity: float) -> float:
    """Winkler modulus k, N/m², for which (R4) gives the path curvature ``curvature`` (1/m)."""
    kappa = check_positive("curvature", curvature, "1/m")
    beta = abs(float(tip_load)) / (flexural_rigidity * kappa)
    return 4.0 * flexural_rigidity * beta**4


# ---------------------------------------------------------------------- the solver
def _step_grid(depths: np.ndarray, st: SolverSettings) -> np.ndarray:
    """Internal insertion depths through every requested depth: ``first_step`` at contact,
    growing by ``step_growth`` per step up to ``step``, each interval between requested
    depths cut into equal steps. The first millimetres set the heading the tip keeps for
    the rest of the insertion, so they are resolved finely."""
    out = [0.0]
    h = st.first_step
    for target in depths:
        while target - out[-1] > 1e-12:
            n = max(1, math.ceil((target - out[-1]) / h - 1e-9))
            nxt = out[-1] + (target - out[-1]) / n
            out.append(float(target) if n == 1 else nxt)
            h = min(h * st.step_growth, st.step)
    return np.asarray(out)


def _mesh(length: float, st: SolverSettings) -> np.ndarray:
    """Arc-length nodes from the clamp: spacing L/n_elements, refined ``tip_refinement`` times
    over the last ``tip_zone`` of the needle (where the foundation's boundary layer is)."""
    h0 = length / st.n_elements
    zone = min(st.tip_zone, length)
    n_zone = int(math.ceil(zone / h0 * st.tip_refinement - 1e-9)) if zone > 0 else 0
    n_rest = int(math.ceil((length - zone) / h0 - 1e-9))
    rest = np.linspace(0.0, length - zone, n_rest + 1) if n_rest > 0 else np.array([0.0])
    if n_zone == 0:
        return rest
    return np.concatenate([rest, np.linspace(length - zone, length, n_zone + 1)[1:]])


class _Rod:
    """Discrete rod (R1) on the mesh: its arrays, and Newton's method in :func:`.rod_kernel.newton`."""

    def __init__(self, needle: Needle, tissue: Tissue, settings: SolverSettings, tip_force: str, path_memory: bool):
        self.L = needle.length
        self.ei = needle.flexural_rigidity
        self.st = settings
        self.s = _mesh(self.L, settings)
        self.N = self.s.size - 1
        self.h = np.diff(self.s)
        self.follower = tip_force == "follower"
        self.path_memory = path_memory
        layers = tissue.layers
        self.tissue_args = (
            np.array([ly.start for ly in layers]), np.array([float(ly.foundation_modulus) for ly in layers]),
            np.array([float(ly.friction) for ly in layers]), float(tissue.transition),
            np.empty(0) if tissue.modulus_grid is None else tissue.modulus_grid,
            np.empty(0) if tissue.modulus_factor is None else tissue.modulus_factor,
        )
        size = 6 * (self.N + 1)
        self.work = (
            np.empty((self.N + 1, 6)),  # per-node tissue state
            np.empty(size),  # residual
            np.empty((2 * rk.KL + rk.KU + 1, size), order="F"),  # the Newton matrix in band storage, by column
            np.zeros(size, dtype=np.int64),  # pivots
            np.empty(size),  # the rank-one coupling column, then J⁻¹ of it
            np.empty(size),  # the update
        )

    def solve(self, guesses, x_base, path_x, path_y, q, p):
        """Newton for the clamp at x_base and tip forces q, p, from the first of ``guesses`` that converges.

        Each guess (shape (N+1, 6)) is tried with the kept Newton matrix, then
        with plain Newton. Returns (z, iterations spent).
        """
        spent = 0
        for guess in guesses:
            for reuse in (True, False):
                z = np.array(guess, dtype=float)  # updated in place by the kernel
                it = rk.newton(
                    z, self.h, self.ei, self.L, x_base, q, p, self.follower, path_x, path_y, self.path_memory,
                    *self.tissue_args, self.st.tolerance, self.st.max_iterations, reuse, *self.work,
                )
                if it > 0:
                    return z, spent + it
                spent += self.st.max_iterations
        raise RuntimeError(
            f"insertion simulator: Newton did not converge in {self.st.max_iterations} iterations at clamp x = {x_base:.6g} m"
        )


def _predict(history: list, d: float) -> np.ndarray:
    """The solution at depth d extrapolated from the last (up to three) solutions: Lagrange in the depth.

    The nodes' x moves with the clamp (exactly linear in d); the shape changes
    smoothly, so the quadratic predictor leaves an error of the order of the
    step cubed and Newton needs one or two iterations.
    """
    if len(history) == 1:  # from rest: the clamp moves the needle forward
        guess = history[0][1].copy()
        guess[:, 0] += d - history[0][0]
        return guess
    ds = [h[0] for h in history]
    guess = np.zeros_like(history[-1][1])
    for j, (dj, zj) in enumerate(history):
        weight = 1.0
        for m, dm in enumerate(ds):
            if m != j:
                weight *= (d - dm) / (dj - dm)
        guess += weight * zj
    return guess


def simulate_insertion(
    needle: Needle,
    tissue: Tissue,
    depths,
    *,
    settings: SolverSettings | None = None,
    tip_force: str = "follower",
    path_memory: bool = True,
    flips=(),
    duty_cycle: float = 0.0,
) -> Insertion:
    """Quasi-static insertion of ``needle`` into ``tissue`` (module docstring, eqs. R1–R3).

    Parameters
    ----------
    needle : Needle
    tissue : Tissue
    depths : array_like
        Insertion depths at which to report, m, increasing, in [0, L].
    settings : SolverSettings, optional
    tip_force : {"follower", "dead"}
        Bevel force fixed in the tip's frame (R2), or of fixed direction.
    path_memory : bool
        True: springs anchor on the cut path (R3). False: on the straight axis.
    flips : sequence of float
        Insertion depths (m, strictly increasing, in [0, L]) at which the bevel
        is rotated by 180°: the transverse tip force Q reverses for every step
        past a flip (the internal steps end on each flip depth).
    duty_cycle : float
        Fraction of the advance spent spinning the needle (duty-cycled
        insertion), in [0, 1): a spinning bevel's transverse force averages
        out, so Q is scaled by 1 − duty_cycle.

    Returns
    -------
    Insertion
    """
    # Kept whole (~85 lines): one continuation in depth whose state (shape, contact points, the
    # factorisation kept between steps) passes from each step to the next; split, it would be a
    # bundle of functions passing that state around.
    st = settings or SolverSettings()
    if tip_force not in ("follower", "dead"):
        raise ValueError(f"tip_force must be 'follower' or 'dead' (got {tip_force!r})")
    L = needle.length
    dep = np.atleast_1d(np.asarray(depths, dtype=float))
    if dep.ndim != 1 or dep.size == 0 or not np.all(np.isfinite(dep)):
        raise ValueError("depths must be a non-empty 1-D array of finite depths in m")
    if dep.min() < 0 or dep.max() > L:
        raise ValueError(f"depths must be in [0, {L:g}] m, the needle length (got {dep.min():g} … {dep.max():g})")
    if np.any(np.diff(dep) <= 0):
        raise ValueError("depths must be strictly increasing")
    flips = check_flips(flips, L)
    duty = check_in_range("duty_cycle", duty_cycle, 0.0, 1.0, closed_low=True)
    if duty >= 1.0:
        raise ValueError(f"duty_cycle must be in [0, 1) (got {duty_cycle!r})")
    rod = _Rod(needle, tissue, st, tip_force, path_memory)
    grid = _step_grid(np.union1d(dep, [f for f in flips if f > 0.0]), st)
    # straight needle with the tip at the surface
    z = np.zeros((rod.N + 1, 6))
    z[:, 0] = rod.s - L
    path_x, path_y = [0.0], [0.0]
    want = set(np.searchsorted(grid, dep - 1e-12).tolist())
    out = {k: [] for k in ("ax", "lat", "ang", "sx", "sy", "fa", "fl", "mo", "q", "p")}
    s_out = np.linspace(0.0, L, st.shape_points)
    total_it = 0
    q = p = 0.0
    history: list = []  # the last three solutions and their depths: the predictor of the next step
    for gi, d in enumerate(grid):
        x_base = d - L
        if gi > 0:
            linear = _predict(history[-2:], d)
            # tip forces of the layer the tip reaches in this step (its previous depth plus the advance)
            q, p = tissue.tip_forces(float(linear[-1, 0]))
            q *= (1.0 - duty) * (-1.0) ** sum(d > f + 1e-12 for f in flips)  # the bevel's side
            guesses = (_predict(history, d), linear) if len(history) == 3 else (linear,)
            z, it = rod.solve(guesses, x_base, np.asarray(path_x), np.asarray(path_y), q, p)
            total_it += it
            if z[-1, 0] > path_x[-1]:
                path_x.append(float(z[-1, 0]))
                path_y.append(float(z[-1, 1]))
        history = (history + [(d, z)])[-3:]
        if gi in want:
            x, y, th, m, nx, ny = z.T
            out["ax"].append(x[-1] - x_base)
            out["lat"].append(y[-1])
            out["ang"].append(th[-1])
            out["sx"].append(np.interp(s_out, rod.s, x - x_base))
            out["sy"].append(np.interp(s_out, rod.s, y))
            out["fa"].append(-nx[0])
            out["fl"].append(ny[0])
            out["mo"].append(m[0])
            out["q"].append(q)
            out["p"].append(p)
    a = {k: np.asarray(v) for k, v in out.items()}
    return Insertion(
        depth=dep.copy(),
        tip_axial=a["ax"],
        tip_lateral=a["lat"],
        tip_angle=a["ang"],
        shape_arc=s_out,
        shape_axial=a["sx"],
        shape_lateral=a["sy"],
        base_axial_force=a["fa"],
        base_lateral_load=a["fl"],
        base_moment=a["mo"],
        tip_load=a["q"],
        axial_tip_force=a["p"],
        path_x=np.asarray(path_x),
        path_y=np.asarray(path_y),
        needle=needle,
        tissue=tissue,
        settings=st,
        newton_iterations=total_it,
    )
