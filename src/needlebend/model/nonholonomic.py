r"""Nonholonomic (constant-curvature) needle model: the simplest baseline for steering.

Webster et al. (2006) model a bevel-tip needle as a nonholonomic system: the
tip moves along its own heading and turns at a constant curvature κ towards
the bevel, whatever the shaft does (a bicycle or unicycle model; the planar
case is a unicycle, κ = 1/r). A 180° bevel rotation reverses the turn;
duty-cycled spinning (Minhas et al. 2007) spends a fraction α of the advance
spinning, which averages the turn away and leaves κ(1 − α).

Planar and for small heading angles (the presets' tips turn by < 0.1 rad over
140 mm, where sin θ and θ differ by 0.2 %), the tip path y(d) at insertion
depth d obeys y'' = ±κ(1 − α), y(0) = y'(0) = 0, so with flips at depths
f_1 < f_2 < …

.. math:: y(d) = \kappa (1-\alpha) \Bigl[\tfrac{d^2}{2} - 2\sum_i (-1)^{i+1} \tfrac{(d - f_i)_+^2}{2}\Bigr].

The curvature is parameterised like the path-memory model
(:mod:`needlebend.model.path_memory`) so that both are identified the same way
and can be compared: ``k0`` is an equivalent foundation modulus k (N/m²) and
κ = Q/(EI·β), β = (k/4EI)^{1/4}, the curvature the path-memory model (and the
ground-truth simulator) settle to deep in a uniform tissue. Everything this
model leaves out is the transient: the first millimetres where the tip load
builds up and the tissue does not yet hold the needle, and the boundary layer
of a few millimetres after each flip. SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import check_in_range, check_nonnegative, check_range_array
from ._bevel import DepthEvaluator, check_duty_cycle, check_model_flips, grid, steady_curvature
from .needle import Needle

__all__ = ["NonholonomicModel"]


@dataclass(frozen=True)
class NonholonomicModel:
    """Constant tip-path curvature (module docstring).

    Parameters
    ----------
    needle : Needle
    step : float
        Grid spacing of :meth:`path`, m (the path itself is exact at any depth).
    flips : tuple of float
        Insertion depths of 180° bevel rotations, m, strictly increasing (a
        tuple of floats: ``tuple(float(v) for v in flips)``).
    duty_cycle : float
        Fraction of the insertion spent spinning, in [0, 1): scales κ by 1 − duty.

    Notes
    -----
    ``k0`` is the equivalent foundation modulus (N/m²) that sets κ; ``k1`` is
    accepted (the :class:`~needlebend.model.identification.Identification`
    interface) and not used.
    """

    needle: Needle
    step: float = 0.5e-3
    flips: tuple = ()
    duty_cycle: float = 0.0

    def __post_init__(self):
        check_in_range("step", self.step, 0.0, self.needle.length / 4.0, "m")
        check_model_flips(self.flips, self.needle.length)
        check_duty_cycle(self.duty_cycle)

    @property
    def joint_stiffness(self) -> float:
        """EI/step, N·m/rad (the scale the shared identification starts from)."""
        return self.needle.flexural_rigidity / self.step

    def curvature(self, tip_load: float, k0: float) -> float:
        """κ = Q/(EI·β), 1/m (signed with Q); +inf·sign(Q) for k0 = 0 (no tissue holds the tip)."""
        q = check_in_range("tip_load", tip_load, -1e3, 1e3, "N")
        k = check_nonnegative("k0", k0, "N/m²")
        if k == 0.0:
            return math.copysign(math.inf, q) if q else 0.0
        return steady_curvature(q, k, self.needle.flexural_rigidity)

    def _profile(self, d: np.ndarray) -> np.ndarray:
        """d²/2 − 2 Σ (−1)^{i+1} (d − f_i)_+²/2, times (1 − duty), m²."""
        out = 0.5 * d * d
        sign = 1.0
        for f in self.flips:
            out = out - sign * np.maximum(d - f, 0.0) ** 2
            sign = -sign
        return out * (1.0 - self.duty_cycle)

    def tip_deflection(self, depth, tip_load: float, k0: float, k1: float = 0.0):
        """Tip deflection (m) at insertion depths ``depth`` (m, in [0, L]); see the module docstring."""
        d = check_range_array("depth", depth, 0.0, self.needle.length, "m")
        kappa = self.curvature(tip_load, k0)
        prof = self._profile(d)
        with np.errstate(invalid="ignore"):
            out = np.where(prof == 0.0, 0.0, kappa * prof)
        return float(out) if np.ndim(depth) == 0 else out.reshape(np.shape(depth))

    def path(self, depth: float, tip_load: float, k0: float, k1: float = 0.0):
        """Tip path on the grid 0, step, … up to ``depth``: (insertion depths, tip deflections), m."""
        x = grid(self, depth)
        return x, self.tip_deflection(x, tip_load, k0)

    def flip_effect(self, x, tip_load: float, k0: float, flip_depth: float, side: float, *, response=None,
                    k1: float = 0.0) -> np.ndarray:
        """Change of the tip deflection (m) at depths ``x`` made by a flip at ``flip_depth`` from bevel ``side`` (±1).

        ``response`` and ``k1`` are accepted for the interface of the path-memory model and not needed.
        """
        u = np.maximum(np.asarray(x, dtype=float) - flip_depth, 0.0)
        return -side * self.curvature(tip_load, k0) * (1.0 - self.duty_cycle) * u * u

    def depth_evaluator(self, depth: float, k1: float = 0.0):
        """A scalar function ``(tip_load, k0) -> tip deflection`` at one depth (with ``.raw``)."""
        return DepthEvaluator(self, float(depth))

    def shaft_at_plane(self, depths, plane_depth: float, tip_load: float, k0: float, k1: float = 0.0) -> np.ndarray:
        """Shaft offset (m) at tissue depth ``plane_depth``: the shaft follows the tip's path (NaN before it)."""
        d = np.atleast_1d(np.asarray(depths, dtype=float))
        at = float(self.tip_deflection(float(plane_depth), tip_load, k0))
        return np.where(d >= plane_depth - 1e-12, at, np.nan)
