r"""Path-memory needle model: the tissue holds the shaft on the path the tip has cut.

The lumped model of Rossa et al. (:mod:`needlebend.model.lumped`) has no memory:
the tissue acts as a joint stiffness that depends only on how deep each joint
is, so its shaft drifts back towards the axis as the tip goes deeper. Here
the tissue is a bed of lateral springs (a Winkler foundation of modulus k,
N/m²) anchored on the *path the tip has cut*, as in the tissue-spring models of
the needle-steering literature (Glozman & Shoham 2007: springs along the
needle; Misra et al. 2010 and Roesthuis et al. 2012: beam on an elastic
foundation; Rossa et al. 2016: lateral springs anchored on the tip's past
positions). The bevel's tip load Q follows the bevel; a 180° rotation of the
bevel at any depth reverses it. Derivation and assumptions: docs/method.md
§8.

Discretisation (quasi-static, planar, small angles, incremental in depth)
------------------------------------------------------------------------
The needle is cut into links of length ℓ (``step``) joined at nodes that are
material points; node j (j = 0 at the tip) is jℓ behind the tip. The
insertion advances ℓ per step, so at step m (insertion depth d = mℓ, tip at
tissue depth x = mℓ) node j sits where the tip was at step m − j, and the
spring of node j pulls it towards that recorded tip position p_{m−j}:

.. math:: f_j = -k\,\ell\,w_j\,(y_j - p_{m-j}),

w_j = 1 inside the tissue, ½ at the node on the surface, 0 at the tip (its
anchor would be the tip itself). Between nodes the needle is an
Euler–Bernoulli beam (Hermite elements, exact for a beam loaded only at its
nodes); the part outside the tissue is one beam element clamped at the base.
The lateral tip force is f_m = s_m r(x) Q (1 − duty) with s_m = ±1 the
bevel's side (a flip changes its sign; within the step that contains a flip
depth its average over the step), r the engagement ramp 3t² − 2t³,
t = x/``engagement_depth``, of the simulator, and ``duty`` the spinning
fraction of duty-cycled insertion. The new tip position is the solution's
tip deflection, y_0 → p_m, and the tip path is the sequence p_0 = 0, p_1, ….

Because everything is linear, the tip's new position is a fixed linear
combination of the tip force and the recorded path:

.. math:: p_m = g_m f_m + \sum_{j \ge 1} c_{m,j}\, p_{m-j}.

Near the surface (while the tip is within ``window``·1/β of it,
β = (k/4EI)^{1/4} the inverse length of the foundation's boundary layer) the
coefficients change with every step; deeper, nodes more than the window
behind the tip are held on the path (the springs there are stretched by
nanometres) and the coefficients are constant: the path is a linear
recurrence, one dot product per step. Steady state in a uniform foundation:
the path is a circle of curvature −2 g f / (ℓ² Σ j² c_j), which tends to
Q/(EI β), eq. (R4) of the simulator, as ℓβ → 0 (tested).

Coordinates: depths are insertion depths (base travel, m), the tip's tissue
depth to first order; ``lateral`` is positive along the unflipped tip load.
SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import lapack, solve_banded

from .._checks import check_in_range, check_nonnegative, check_positive
from ._bevel import DepthEvaluator, check_bevel, grid_tip_deflection, steady_curvature, tip_forces
from .lumped import Shape
from .needle import Needle

__all__ = ["PathMemoryModel"]



@dataclass(frozen=True)
class PathMemoryModel:
    """Needle in a foundation anchored on its cut path (module docstring).

    Parameters
    ----------
    needle : Needle
    step : float
        Link length ℓ = insertion step, m, in (0, L/4]. The default 0.5 mm keeps
        ℓβ <= 0.25 for the presets (1/β >= 2 mm): the tip path is then within
        0.05 mm of the simulator's (tests/model/test_path_memory.py).
    window : float
        How far behind the tip the nodes are solved for, in boundary-layer
        lengths 1/β, in [3, 50].
    engagement_depth : float
        Depth over which the tip load builds up after contact, m, > 0 (as the
        simulator's :class:`~needlebend.experiments.simulator.Tissue`).
    flips : tuple of float
        Insertion depths of 180° bevel rotations, m, strictly increasing (a
        tuple of floats: ``tuple(float(v) for v in flips)``).
    duty_cycle : float
        Fraction of the insertion spent spinning, in [0, 1): scales Q by 1 − duty.
    boundary : float, optional
        Tissue depth (m, in (0, L)) of a layer boundary: the foundation is k0
        above it and k0·e^{k1} below (docs/method.md §10, layered tissue).
        None: one uniform foundation.

    Notes
    -----
    The tissue parameters follow the calling convention of
    :class:`~needlebend.model.lumped.LumpedModel` so that
    :class:`~needlebend.model.identification.Identification` and its
    intervals work unchanged: ``k0`` is the foundation modulus k (N/m²) of
    the first layer and ``k1`` the log-ratio ln(k_below/k0) of the layer
    below ``boundary`` (dimensionless); without a boundary ``k1`` is accepted
    but not used. :meth:`layered_path` takes any number of layers.
    """

    needle: Needle
    step: float = 0.5e-3
    window: float = 5.0
    engagement_depth: float = 3.5e-3
    flips: tuple = ()
    duty_cycle: float = 0.0
    boundary: float | None = None

    def __post_init__(self):
        check_in_range("step", self.step, 0.0, self.needle.length / 4.0, "m")
        check_in_range("window", self.window, 3.0, 50.0, closed_low=True)
        check_bevel(self)
        if self.boundary is not None:
            check_in_range("boundary", self.boundary, 0.0, self.needle.length, "m")

    def moduli(self, k0: float, k1: float = 0.0) -> tuple:
        """Foundation moduli of the layers, N/m²: (k0,), or with a boundary (k0, k0·e^{k1})."""
        k = check_nonnegative("k0", k0, "N/m²")
        if self.boundary is None:
            return (k,)
        return (k, k * math.exp(check_in_range("k1", k1, -30.0, 30.0)))

    # ------------------------------------------------------------------ properties
    @property
    def joint_stiffness(self) -> float:
        """EI/ℓ, N·m/rad: the needle's bending stiffness over one link."""
        return self.needle.flexural_rigidity / self.step

    def steady_curvature(self, tip_load: float, k0: float) -> float:
        """Curvature of the path deep in a uniform foundation, 1/m: Q/(EI·β) (simulator eq. R4)."""
        return steady_curvature(tip_load, k0, self.needle.flexural_rigidity)

    # ------------------------------------------------------------------ forward model
    def tip_deflection(self, depth, tip_load: float, k0: float, k1: float = 0.0):
        """Tip deflection (m) at insertion depths ``depth`` (m, in [0, L]).

        Parameters
        ----------
        depth : float or array_like
        tip_load : float
            Q, N, along +lateral before the first flip.
        k0 : float
            Foundation modulus k, N/m², >= 0 (0: no tissue, a cantilever), of the first layer.
        k1 : float
            ln(k_below/k0) below ``boundary``, in [-30, 30]; not used without a boundary.
        """
        return grid_tip_deflection(self, depth, tip_load, k0, k1)

    def path(self, depth: float, tip_load: float, k0: float, k1: float = 0.0):
        """Tip path on the model's grid up to ``depth``: (insertion depths, tip deflections), m."""
        moduli = self.moduli(k0, k1)
        if self.boundary is not None and moduli[0] > 0.0:
            return self.layered_path(depth, tip_load, moduli, (self.boundary,))
        x, f = tip_forces(self, depth, tip_load)
        k = moduli[0]
        if k == 0.0:  # no tissue: the whole needle is a cantilever
            return x, f * self.needle.length**3 / (3.0 * self.needle.flexural_rigidity)
        return x, _run(self._coefficients(k), f)

    def layered_path(self, depth: float, tip_load: float, moduli, boundaries):
        """Tip path (insertion depths, tip deflections; m) in a foundation piecewise constant in depth.

        Parameters
        ----------
        moduli : sequence of float
            k of each layer, N/m², > 0, from the surface down.
        boundaries : sequence of float
            Tissue depths between the layers, m, strictly increasing in (0, L); one fewer than ``moduli``.

        Each node's spring is the foundation integrated over the length of
        shaft it stands for (its half-links either side; docs/method.md §10), so
        the path is continuous in the boundaries; steps whose springs all lie
        in one layer use that layer's recurrence, the others are solved anew.
        """
        ks = tuple(check_positive("moduli", k, "N/m²") for k in np.atleast_1d(np.asarray(moduli, dtype=float)))
        bs = tuple(float(b) for b in np.atleast_1d(np.asarray(boundaries, dtype=float)))
        if len(bs) != len(ks) - 1:
            raise ValueError(f"boundaries must be one fewer than moduli (got {len(bs)} and {len(ks)})")
        for b in bs:
            check_in_range("boundaries", b, 0.0, self.needle.length, "m")
        if any(b2 <= b1 for b1, b2 in zip(bs, bs[1:])):
            raise ValueError(f"boundaries must be strictly increasing (got {list(bs)})")
        x, f = tip_forces(self, depth, tip_load)
        rows = _layered_rows(self.needle.flexural_rigidity, self.needle.length, self.step, self.window, ks, bs, len(x) - 1)
        return x, _run_rows(rows, f)

    def unit_step_response(self, n_steps: int, tip_load: float, k0: float, k1: float = 0.0) -> np.ndarray:
        """Tip deflection (m) over n_steps + 1 grid steps caused by a lateral tip force ``tip_load`` (N)
        switched on at step 0, deep in the tissue (the constant recurrence, zero history; of the last layer).

        A flip deeper than :meth:`deep_from` changes the path by −2·side times this,
        shifted to the flip (the model is linear); see :mod:`needlebend.model.planning`.
        """
        co = self._coefficients(check_positive("k0", self.moduli(k0, k1)[-1], "N/m²"))
        f = np.full(n_steps + 1, float(tip_load))
        from scipy.signal import lfilter  # here: scipy.signal takes ~0.3 s to import

        return lfilter([co.gain], np.concatenate([[1.0], -co.taps]), f)

    def flip_effect(self, x, tip_load: float, k0: float, flip_depth: float, side: float, *, response=None,
                    k1: float = 0.0) -> np.ndarray:
        """Change of the tip deflection (m) at grid depths ``x`` made by a flip at ``flip_depth`` from bevel ``side`` (±1).

        The model is linear, so a flip adds the response to the change of the
        tip force, −2·side·Q(1 − duty) from the flip on (the step holding the
        flip by the fraction of it past the flip). Deeper than
        :meth:`deep_from` the recurrence is constant and the response is the
        step response shifted to the flip, linearly interpolated between
        grid steps (``response``: a precomputed :meth:`unit_step_response`
        long enough); nearer the surface it is run exactly.
        """
        x = np.asarray(x, dtype=float)
        k = check_positive("k0", k0, "N/m²")
        scale = -2.0 * side * (1.0 - self.duty_cycle)
        if flip_depth >= self.deep_from(k, k1):
            lags = (x - flip_depth) / self.step - 1.0
            n = max(1, math.ceil(float(np.max(lags, initial=0.0))) + 1)
            s = response if response is not None and len(response) > n else self.unit_step_response(n, tip_load, k, k1)
            return scale * np.interp(lags, np.arange(-1, len(s)), np.concatenate([[0.0], s]), left=0.0)
        grid_x, f = tip_forces(self, float(np.max(x, initial=flip_depth)), tip_load)
        past = np.concatenate([[0.0], np.clip((grid_x[1:] - flip_depth) / self.step, 0.0, 1.0)])
        df = scale * np.abs(f) * math.copysign(1.0, tip_load) * past
        if self.boundary is None:
            dp = _run(self._coefficients(k), df)
        else:
            ei, length = self.needle.flexural_rigidity, self.needle.length
            rows = _layered_rows(ei, length, self.step, self.window, self.moduli(k, k1), (self.boundary,), len(df) - 1)
            dp = _run_rows(rows, df)
        return np.interp(x, grid_x, dp)

    def deep_from(self, k0: float, k1: float = 0.0) -> float:
        """Depth (m) beyond which a flip's effect is shift-invariant: the window W·ℓ plus the engagement,
        and with a boundary, past it by the window (the recurrence there is the last layer's)."""
        moduli = self.moduli(check_positive("k0", k0, "N/m²"), k1)
        w = max(self._coefficients(k).n_window for k in moduli)
        own = (self._coefficients(moduli[-1]).n_window + 1) * self.step + self.engagement_depth
        return own if self.boundary is None else max(own, self.boundary + (w + 2) * self.step)

    def _coefficients(self, k: float):
        return _coefficients(self.needle.flexural_rigidity, self.needle.length, self.step, self.window, k)

    def depth_evaluator(self, depth: float, k1: float = 0.0):
        """A scalar function ``(tip_load, k0) -> tip deflection`` at one depth (with ``.raw``)."""
        return DepthEvaluator(self, float(depth))

    # ------------------------------------------------------------------ shapes
    def shape(self, depth: float, tip_load: float, k0: float, k1: float = 0.0) -> Shape:
        """Needle shape at the grid depth at or above ``depth`` (m); see :class:`~needlebend.model.lumped.Shape`.

        The nodes within the window are solved for; behind them the shaft lies
        on the cut path, and outside the tissue it is the beam element from
        the clamp to the surface.
        """
        x, p = self.path(depth, tip_load, k0, k1)
        _, f = tip_forces(self, depth, tip_load)
        m = len(x) - 1
        moduli = self.moduli(max(float(k0), 1e-300), k1)
        layers = _Layers(moduli, () if self.boundary is None else (self.boundary,))
        co = self._coefficients(moduli[layers.index(m * self.step)])
        springs = None if self.boundary is None else layers.springs(m, co.n_window + 1, self.step)
        ys, th = _window_solution(co, p, float(f[-1]), springs)
        ell, length = self.step, self.needle.length
        n_win = len(ys)
        # lateral of nodes j = 0 … m (tip first): solved in the window, the path behind it
        lat = np.concatenate([ys, p[m - n_win::-1]]) if m >= n_win else ys[: m + 1]
        tissue_x = ell * (m - np.arange(len(lat)))
        slope0 = th[-1] if m < n_win else (p[1] - p[0]) / ell
        a = length - m * ell
        s = np.linspace(0.0, 1.0, 21)[:-1]
        h01, h11 = 3 * s**2 - 2 * s**3, s**3 - s**2  # Hermite basis: clamp (0, 0) to the surface node
        out_lat = h01 * lat[-1] + h11 * a * slope0
        axial = np.concatenate([s * a, a + tissue_x[::-1]])
        lateral = np.concatenate([out_lat, lat[::-1]])
        return Shape(axial, lateral, float(m * ell), float(th[0]))

    def shaft_at_plane(self, depths, plane_depth: float, tip_load: float, k0: float, k1: float = 0.0) -> np.ndarray:
        """Lateral shaft offset (m) at tissue depth ``plane_depth`` for each insertion depth (NaN before the tip reaches it).

        Behind the window the shaft lies on the cut path, so this is the tip
        deflection when the tip crossed the plane; within the window the
        springs are stretched by at most about 2Qβ/k (a micrometre for the
        presets), which is neglected.
        """
        d = np.atleast_1d(np.asarray(depths, dtype=float))
        at = float(self.tip_deflection(float(plane_depth), tip_load, k0, k1))
        return np.where(d >= plane_depth - 1e-12, at, np.nan)


# ---------------------------------------------------------------------- numerics
def _element(ei: float, a: float) -> np.ndarray:
    """Hermite beam element stiffness, DOFs (y_a, θ_a, y_b, θ_b), a at the smaller x."""
    return (ei / a**3) * np.array(
        [[12.0, 6 * a, -12.0, 6 * a], [6 * a, 4 * a * a, -6 * a, 2 * a * a],
         [-12.0, -6 * a, 12.0, -6 * a], [6 * a, 2 * a * a, -6 * a, 4 * a * a]]
    )


@dataclass(frozen=True, eq=False)
class _Coefficients:
    """Recurrence p_m = g_m f_m + Σ_j c_{m,j} p_{m−j}: near-surface rows, then the constant deep row."""

    near_gain: np.ndarray  # g_m, m = 1 … W
    near_taps: list  # c_{m, 1 … m}, m = 1 … W
    gain: float  # deep g
    taps: np.ndarray  # deep c_1 … c_{W+1}
    n_window: int  # W
    spring: float  # kℓ
    ell: float
    ei: float
    length: float


@lru_cache(maxsize=64)
def _coefficients(ei: float, length: float, ell: float, window: float, k: float) -> _Coefficients:
    """Recurrence coefficients for foundation modulus k (module docstring).

    At each near-surface step m <= W the system holds nodes 0 … m (node m on
    the surface, the outside element from it to the clamp); deeper it holds
    nodes 0 … W − 1 and node W is held on the path (y = p_{m−W}, slope by the
    central difference of the path). Only the tip row of the inverse is
    needed: the stiffness is symmetric, so one solve A z = e_tip gives it.
    """
    beta_inv = (4.0 * ei / k) ** 0.25
    n_total = int(round(length / ell))
    w = int(min(max(4, math.ceil(window * beta_inv / ell)), n_total - 1))
    ke = _element(ei, ell)
    spring = k * ell
    template = _chain_band(ke, w + 1, spring)
    steps = np.arange(1, w + 1)
    springs = np.where(np.arange(w + 1) < steps[:, None], spring, 0.5 * spring)  # node m on the surface: ½kℓ
    springs[:, 0] = 0.0
    rows = _near_rows(ke, ei, length, ell, steps, springs)
    near_gain = [g for g, _ in rows]
    near_taps = [c for _, c in rows]
    # deep: nodes 0 … W−1 free (node W−1 keeps its element to the fixed node W)
    z = _solve_tip(template[:, : 2 * w].copy())
    taps = np.zeros(w + 1)
    taps[: w - 1] = z[2:2 * w:2] * spring  # nodes 1 … W−1 -> p_{m−1} … p_{m−W+1}
    # coupling of node W−1's DOFs to the fixed node W through the last element (node W at the smaller x)
    kc = ke[2:, :2]  # rows: (y_{W−1}, θ_{W−1}); cols: (y_W, θ_W)
    zc = z[2 * (w - 1):2 * w]
    cy, ct = -(zc @ kc[:, 0]), -(zc @ kc[:, 1])
    taps[w - 1] += cy  # y_W = p_{m−W}
    taps[w - 2] += ct / (2 * ell)  # θ_W = (p_{m−W+1} − p_{m−W−1}) / 2ℓ
    taps[w] -= ct / (2 * ell)
    return _Coefficients(np.array(near_gain), near_taps, float(z[0]), taps, w, spring, ell, ei, length)


def _chain_band(ke: np.ndarray, n_nodes: int, spring: float) -> np.ndarray:
    """Band storage (3 sub-, 3 super-diagonals) of a chain of nodes 0 … n_nodes − 1 (tip first).

    Every node but the tip carries a spring kℓ and an element on both sides
    (as if the chain went on); the tip has one element and no spring.
    :func:`_end_node` turns the last kept node into the chain's real end.
    """
    size = 2 * n_nodes
    ab = np.zeros((7, size))
    first = (2, 3, 0, 1)  # element j (between node j+1: ke[:2], and node j: ke[2:]) holds DOFs 2j + first[r]
    for r in range(4):
        for c in range(4):
            count = (size - max(first[r], first[c]) + 1) // 2  # the elements whose two DOFs are in the chain
            ab[3 + first[r] - first[c], first[c]:first[c] + 2 * count:2] += ke[r, c]
    ab[3, 2::2] += spring  # a scalar, or one per node 1 … n_nodes − 1
    return ab


def _end_node(template: np.ndarray, size: int, ke, block, spring_change) -> np.ndarray:
    """The leading ``size`` DOFs of ``template`` with ``block`` added to the last node's 2×2 block."""
    ab = template[:, :size].copy()
    i = size - 2
    ab[3, i] += block[0, 0] + spring_change
    ab[3, i + 1] += block[1, 1]
    ab[2, i + 1] += block[0, 1]  # A[i, i+1]
    ab[4, i] += block[1, 0]  # A[i+1, i]
    return ab


def _solve_tip(ab: np.ndarray) -> np.ndarray:
    """Solve A z = e_0 (the tip's y) for the symmetric positive definite A in band storage (Cholesky)."""
    rhs = np.zeros(ab.shape[1])
    rhs[0] = 1.0
    _, z, info = _pbsv(ab[:4], rhs, lower=0, overwrite_ab=1, overwrite_b=1)
    if info != 0:
        raise RuntimeError(f"path-memory model: the stiffness matrix is not positive definite (LAPACK info {info})")
    return z


_pbsv = lapack.get_lapack_funcs("pbsv", dtype=np.float64)


def _run(co: _Coefficients, f: np.ndarray) -> np.ndarray:
    """Tip path p_0 … p_n for the tip forces f_0 … f_n (recurrence of the module docstring)."""
    n = len(f) - 1
    p = np.zeros(n + 1)
    w = co.n_window
    near = min(n, w)
    for m in range(1, near + 1):
        p[m] = co.near_gain[m - 1] * f[m] + float(co.near_taps[m - 1] @ p[m - 1::-1][:m])
    if n > w:
        from scipy.signal import lfilter, lfiltic  # here: scipy.signal takes ~0.3 s to import

        a = np.concatenate([[1.0], -co.taps])
        zi = lfiltic([co.gain], a, p[w::-1])
        p[w + 1:] = lfilter([co.gain], a, f[w + 1:], zi=zi)[0]
    return p


def _window_solution(co: _Coefficients, p: np.ndarray, f: float, springs=None):
    """Lateral positions and slopes of the solved nodes at the last step of path ``p`` (tip force f).

    ``springs``: each node's spring (N/m, nodes 0 … W, :meth:`_Layers.springs`); default the uniform kℓ.
    """
    m = len(p) - 1
    if m == 0:
        return np.array([0.0]), np.array([0.0])
    ke = _element(co.ei, co.ell)
    w = co.n_window
    if springs is None:
        springs = np.full(w + 1, co.spring)
        springs[min(m, w)] *= 0.5 if m <= w else 1.0
    sp = np.asarray(springs, dtype=float)
    template = _chain_band(ke, w + 1, sp[1:w + 1])
    if m <= w:
        outside = _element(co.ei, co.length - m * co.ell)[2:, 2:]
        ab = _end_node(template, 2 * (m + 1), ke, -ke[2:, 2:] + outside, 0.0)
        rhs = np.zeros(2 * (m + 1))
        rhs[2:2 * m + 2:2] = sp[1:m + 1] * p[m - 1::-1][:m]
    else:
        ab = template[:, : 2 * w].copy()
        rhs = np.zeros(2 * w)
        rhs[2:2 * w:2] = sp[1:w] * p[m - 1:m - w:-1]
        y_w, t_w = p[m - w], (p[m - w + 1] - p[m - w - 1]) / (2 * co.ell)
        rhs[2 * (w - 1):2 * w] -= ke[2:, :2] @ np.array([y_w, t_w])
    rhs[0] += f
    sol = solve_banded((3, 3), ab, rhs, check_finite=False)
    return sol[0::2], sol[1::2]


# ---------------------------------------------------------------------- layered foundation
class _Layers:
    """A foundation piecewise constant in depth: moduli k_i (N/m²) between boundaries b_i (m)."""

    def __init__(self, moduli, boundaries):
        self.k = np.asarray(moduli, dtype=float)
        self.b = np.concatenate([[0.0], np.asarray(boundaries, dtype=float)])
        self.cum = np.concatenate([[0.0], np.cumsum(self.k[:-1] * np.diff(self.b))])  # ∫_0^{b_i} k

    def index(self, x: float) -> int:
        """Layer holding depth x (m); a boundary belongs to the layer below it."""
        return int(np.searchsorted(self.b, x, side="right") - 1)

    def integral(self, x) -> np.ndarray:
        """∫_0^x k(s) ds, N/m, at depths x >= 0 (m)."""
        x = np.asarray(x, dtype=float)
        i = np.clip(np.searchsorted(self.b, x, side="right") - 1, 0, len(self.k) - 1)
        return self.cum[i] + self.k[i] * (x - self.b[i])

    def springs(self, m, n_nodes: int, ell: float) -> np.ndarray:
        """Spring (N/m) of nodes 0 … n_nodes − 1 at step m (int, or array: one row per step).

        The foundation over each node's half-links: node j is anchored at
        depth a = (m − j)ℓ and stands for [a − ℓ/2, a + ℓ/2] (the surface node
        for [0, ℓ/2], the tip for nothing): kℓ, ½kℓ and 0 in a uniform
        foundation, the weights w_j of the module docstring.
        """
        mm = np.asarray(m)[..., None]
        j = np.arange(n_nodes)
        a = (mm - j) * ell
        lo, hi = np.maximum(a - 0.5 * ell, 0.0), np.maximum(a + 0.5 * ell, 0.0)
        out = np.where((j > 0) & (j <= mm), self.integral(hi) - self.integral(lo), 0.0)
        return out

    def uniform(self, lo, hi) -> np.ndarray:
        """For intervals [lo, hi] (arrays, m): the layer holding all of each, or −1 where a boundary lies strictly inside."""
        lo, hi = np.asarray(lo, dtype=float)[:, None], np.asarray(hi, dtype=float)[:, None]
        inside = np.any((self.b[1:] > lo + 1e-12) & (self.b[1:] < hi - 1e-12), axis=1)
        i = np.searchsorted(self.b, 0.5 * (lo[:, 0] + hi[:, 0]), side="right") - 1
        return np.where(inside, -1, i)


def _general_rows(ke, ei: float, length: float, ell: float, w: int, steps, springs):
    """(g_m, c_m) of each step m in ``steps`` for its node springs (row of ``springs``, nodes 0 … W).

    :func:`_coefficients` for one step at a time: m <= W, nodes 0 … m free,
    node m on the surface with the outside element to the clamp; deeper,
    nodes 0 … W − 1 free, node W held on the path. The deep steps' systems are
    stacked block-diagonally in one band and solved by one Cholesky call.
    """
    steps = np.asarray(steps)
    near = steps <= w
    out = dict(zip(steps[near].tolist(), _near_rows(ke, ei, length, ell, steps[near], springs[near]))) if near.any() else {}
    deep = np.flatnonzero(~near).tolist()
    if not deep:
        return out
    sp = np.asarray([springs[i] for i in deep])
    block = _chain_band(ke, w + 1, 0.0)[:, : 2 * w]
    ab = np.tile(block, (1, len(deep)))
    ab[3].reshape(len(deep), 2 * w)[:, 2::2] += sp[:, 1:w]
    rhs = np.zeros((len(deep), 2 * w))
    rhs[:, 0] = 1.0
    _, z, info = _pbsv(ab[:4], rhs.ravel(), lower=0, overwrite_ab=1, overwrite_b=1)
    if info != 0:
        raise RuntimeError(f"path-memory model: the stiffness matrix is not positive definite (LAPACK info {info})")
    z = z.reshape(len(deep), 2 * w)
    taps = np.zeros((len(deep), w + 1))
    taps[:, : w - 1] = z[:, 2:2 * w:2] * sp[:, 1:w]
    kc = ke[2:, :2]
    zc = z[:, 2 * (w - 1):2 * w]
    cy, ct = -(zc @ kc[:, 0]), -(zc @ kc[:, 1])
    taps[:, w - 1] += cy
    taps[:, w - 2] += ct / (2 * ell)
    taps[:, w] -= ct / (2 * ell)
    for j, i in enumerate(deep):
        out[steps[i]] = (float(z[j, 0]), taps[j])
    return out


def _near_rows(ke, ei: float, length: float, ell: float, steps, springs) -> list:
    """(g_m, c_m) of near-surface steps m (nodes 0 … m free, node m on the surface, the outside element to the clamp).

    ``springs``: one row per step, the springs of nodes 0 … (at least m). The
    systems are padded to the largest with decoupled unit rows, stacked
    block-diagonally in one band and solved by one Cholesky call.
    """
    steps = np.asarray(steps, dtype=int)
    size = 2 * (int(steps.max()) + 1)
    n = len(steps)
    sp = np.zeros((n, size // 2))
    sp[:, : min(springs.shape[1], size // 2)] = springs[:, : size // 2]
    ab = np.tile(_chain_band(ke, size // 2, 0.0)[:4], (1, n))
    diag = ab[3].reshape(n, size)
    diag[:, 2::2] += sp[:, 1:]
    col = np.arange(size)
    pad = col[None, :] >= 2 * (steps[:, None] + 1)
    ab.reshape(4, n, size)[:, pad] = 0.0
    diag[pad] = 1.0
    a = length - steps * ell  # the outside element replaces the chain's element beyond node m
    o = np.arange(n) * size + 2 * steps
    ab[3, o] += ei / a**3 * 12.0 - ke[2, 2]
    ab[3, o + 1] += ei / a**3 * 4.0 * a * a - ke[3, 3]
    ab[2, o + 1] += ei / a**3 * (-6.0 * a) - ke[2, 3]
    rhs = np.zeros((n, size))
    rhs[:, 0] = 1.0
    _, z, info = _pbsv(ab, rhs.ravel(), lower=0, overwrite_ab=1, overwrite_b=1)
    if info != 0:
        raise RuntimeError(f"path-memory model: the stiffness matrix is not positive definite (LAPACK info {info})")
    z = z.reshape(n, size)
    return [(float(z[i, 0]), z[i, 2:2 * m + 2:2] * sp[i, 1:m + 1]) for i, m in enumerate(steps.tolist())]


@lru_cache(maxsize=32)
def _layered_rows(ei: float, length: float, ell: float, window: float, moduli: tuple, boundaries: tuple, n: int):
    """The recurrence of steps 1 … n in a layered foundation: per step ("deep", layer coefficients) or (g, c).

    A step whose springs (the nodes within the widest window W of the layers)
    all lie in one layer uses that layer's uniform row; the others are solved
    with each node's own spring (:meth:`_Layers.springs`, :func:`_general_rows`).
    Two equal layers therefore give the uniform model's path (tested).
    """
    layers = _Layers(moduli, boundaries)
    cos = [_coefficients(ei, length, ell, window, float(k)) for k in moduli]
    w = max(co.n_window for co in cos)
    steps = np.arange(1, n + 1)
    lo = np.where(steps <= w, 0.0, (steps - w + 0.5) * ell)
    layer = layers.uniform(lo, (steps - 0.5) * ell)
    rows, general = [None], []
    for m, i in zip(steps.tolist(), layer.tolist()):
        if i < 0:
            rows.append(None)
            general.append(m)
            continue
        co = cos[i]
        rows.append(("deep", co) if m > co.n_window else (co.near_gain[m - 1], co.near_taps[m - 1]))
    if general:
        solved = _general_rows(_element(ei, ell), ei, length, ell, w, general, layers.springs(np.array(general), w + 1, ell))
        for m in general:
            rows[m] = solved[m]
    return tuple(rows)


def _run_rows(rows, f: np.ndarray) -> np.ndarray:
    """Tip path p_0 … p_n for tip forces f_0 … f_n with the per-step rows of :func:`_layered_rows`.

    Runs of deep rows of one layer are one filter call each (as :func:`_run`).
    """
    n = len(f) - 1
    p = np.zeros(n + 1)
    m = 1
    while m <= n:
        row = rows[m]
        if not isinstance(row[0], str):
            gain, taps = row
            p[m] = gain * f[m] + float(taps @ p[m - 1::-1][: len(taps)])
            m += 1
            continue
        co, end = row[1], m
        while end + 1 <= n and isinstance(rows[end + 1][0], str) and rows[end + 1][1] is co:
            end += 1
        from scipy.signal import lfilter, lfiltic  # here: scipy.signal takes ~0.3 s to import

        a = np.concatenate([[1.0], -co.taps])
        zi = lfiltic([co.gain], a, p[m - 1::-1][: len(co.taps)])
        p[m:end + 1] = lfilter([co.gain], a, f[m:end + 1], zi=zi)[0]
        m = end + 1
    return p
