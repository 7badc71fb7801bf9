"""What the path models share: the bevel's side along the insertion, the tip-load ramp, the depth grid.

Used by :mod:`needlebend.model.path_memory` and :mod:`needlebend.model.nonholonomic`.
SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import check_in_range, check_positive, check_range_array

__all__ = ["check_flips", "check_model_flips", "check_duty_cycle", "flip_signs", "steady_curvature", "boundary_layer_length"]

_MAX_STEPS = 200_000


def boundary_layer_length(foundation_modulus: float, flexural_rigidity: float) -> float:
    """1/β = (4EI/k)^{1/4}, m: the length over which a foundation of modulus k bends the needle off its path."""
    k = check_positive("foundation_modulus", foundation_modulus, "N/m²")
    return (4.0 * flexural_rigidity / k) ** 0.25


def steady_curvature(tip_load: float, k0: float, flexural_rigidity: float) -> float:
    """Curvature Q/(EI·β), 1/m, of the path cut deep in a uniform foundation of modulus k0 (N/m²)."""
    return float(tip_load) * boundary_layer_length(k0, flexural_rigidity) / flexural_rigidity


def check_flips(flips, length: float, name: str = "flips") -> tuple:
    """``flips`` as a tuple of strictly increasing insertion depths in [0, ``length``] m, or ValueError."""
    try:
        fl = tuple(float(v) for v in np.atleast_1d(np.asarray(flips, dtype=float)))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of insertion depths in m") from None
    for v in fl:
        if not (math.isfinite(v) and 0.0 <= v <= length):
            raise ValueError(f"{name} must be insertion depths in [0, {length:g}] m (got {v!r})")
    if any(b <= a for a, b in zip(fl, fl[1:])):
        raise ValueError(f"{name} must be strictly increasing depths (got {list(fl)})")
    return fl


def flip_signs(edges, flips) -> np.ndarray:
    """Bevel side at grid depths ``edges``: ±1, and within a step that holds a flip its average over the step.

    ``flips`` are insertion depths (m, increasing); the side is +1 up to the
    first flip, −1 up to the second, and so on. Element i > 0 belongs to the
    step (edges[i−1], edges[i]]; element 0 is +1. Averaging over the step makes
    the path a continuous (piecewise linear) function of the flip depths.
    """
    e = np.asarray(edges, dtype=float)
    lo, hi = e[:-1], e[1:]
    side = np.ones(hi.shape)
    sign = 1.0
    for f in flips:
        frac = np.clip((hi - f) / (hi - lo), 0.0, 1.0)  # fraction of each step past this flip
        side = side - 2.0 * sign * frac
        sign = -sign
    return np.concatenate([[1.0], side])


def check_model_flips(flips, length: float) -> None:
    """ValueError unless ``flips`` (a path model's field) is a tuple of floats, valid for :func:`check_flips`.

    The models only validate; :func:`check_flips` makes such a tuple from any sequence.
    """
    if not (isinstance(flips, tuple) and all(isinstance(v, float) for v in flips)):
        raise ValueError(f"flips must be a tuple of floats, insertion depths in m (got {flips!r}); "
                         "pass tuple(float(v) for v in flips)")
    check_flips(flips, length)


def check_duty_cycle(duty_cycle) -> None:
    """ValueError unless ``duty_cycle`` is in [0, 1)."""
    duty = check_in_range("duty_cycle", duty_cycle, 0.0, 1.0, closed_low=True)
    if duty >= 1.0:
        raise ValueError(f"duty_cycle must be in [0, 1) (got {duty_cycle!r})")


def check_bevel(model) -> None:
    """Validate the fields every path model with a load ramp has: engagement_depth, flips, duty_cycle (never writes)."""
    check_positive("engagement_depth", model.engagement_depth, "m")
    check_model_flips(model.flips, model.needle.length)
    check_duty_cycle(model.duty_cycle)


def grid(model, depth: float) -> np.ndarray:
    """Grid depths 0, ℓ, …, up to the first at or beyond ``depth`` (m)."""
    d = check_range_array("depth", depth, 0.0, model.needle.length, "m")
    n = max(1, math.ceil(float(d) / model.step - 1e-9))
    if n > _MAX_STEPS:
        raise ValueError(f"depth / step must be at most {_MAX_STEPS} (got {n}); use a larger step")
    return model.step * np.arange(n + 1)


def tip_forces(model, depth: float, tip_load: float):
    """Grid depths and the lateral tip force at each, N: side × engagement ramp × Q × (1 − duty)."""
    q = check_in_range("tip_load", tip_load, -1e3, 1e3, "N")
    x = grid(model, depth)
    t = np.clip(x / model.engagement_depth, 0.0, 1.0)
    return x, q * (1.0 - model.duty_cycle) * flip_signs(x, model.flips) * (t * t * (3.0 - 2.0 * t))


def grid_tip_deflection(model, depth, tip_load: float, k0: float, k1: float = 0.0):
    """Tip deflection (m) at ``depth`` (float or array, m) from ``model.path`` on its grid (linear in between)."""
    d = check_range_array("depth", depth, 0.0, model.needle.length, "m")
    x, p = model.path(float(np.max(d)) if d.size else 0.0, tip_load, k0, k1)
    out = np.interp(d, x, p)
    return float(out) if np.ndim(depth) == 0 else out.reshape(np.shape(depth))


@dataclass(frozen=True)
class DepthEvaluator:
    """``(tip_load, k0) -> tip deflection`` at one depth, with ``raw`` (the interface of the lumped model's)."""

    model: object
    depth: float

    def __call__(self, tip_load: float, k0: float) -> float:
        return float(self.model.tip_deflection(self.depth, tip_load, k0))

    def raw(self, q: float, k0: float) -> float:
        return float(self.model.tip_deflection(self.depth, q, k0))
