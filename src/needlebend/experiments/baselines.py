r"""Baselines beside the lumped model, and shape scores: what the model adds on a lab's own data.

Every evaluation (:mod:`needlebend.experiments.evaluation`) predicts each
insertion from the one measured deflection v_D at the sampled depth D with two
simple geometric estimators as well as with the lumped model, on the same
splits (the frames before and after D, the final depth):

``arc``
    The circular arc through the entry point, tangent to the insertion axis,
    and through the tip (D, v_D): radius R = (D² + v_D²) / (2 v_D) and
    v(d) = R − √(R² − d²) (signed; d ≥ |R|, where the arc turns back, is not
    predicted). The needle follows the path its tip cut, so the arc is both
    the tip path and the shape of the shaft in the tissue.
``power law``
    v(d) = v_D (d / D)^p with the exponent p taken from the *other*
    insertions: the mean over them of the least-squares slope of log v
    against log d on their measured frames (v > 0, d ≥ 10 mm). With one
    insertion there is no other and the baseline is not run.

Depth d is treated as the axial position of the tip (the deflections are
small against the depth). Shapes (:mod:`needlebend.experiments.shape_files`)
are scored per measured shape by the RMS and the largest distance between
the predicted and the measured lateral position at the measured points'
axial positions, and by the tip error (at the deepest measured point). The
lumped model's shape at insertion depth d is :meth:`needlebend.model.identification.Identification.shape`;
outside the tissue (axial < 0) the baselines are straight (on the axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Baseline", "arc", "power_exponent", "power_law", "shape_errors", "ShapeErrors"]


@dataclass(frozen=True)
class Baseline:
    """A tip path (and shape) predicted from one observation (depth, deflection), m.

    Attributes
    ----------
    kind : {"arc", "power law"}
    depth, deflection : float
        The observation, m.
    exponent : float
        p of the power law (NaN for the arc).
    """

    kind: str
    depth: float
    deflection: float
    exponent: float = math.nan

    def lateral(self, axial) -> np.ndarray:
        """Predicted lateral position at tissue depths ``axial`` (m): the tip path, and the shaft."""
        x = np.asarray(axial, dtype=float)
        out = np.zeros(x.shape)
        inside = x > 0
        v_d, d_d = self.deflection, self.depth
        if self.kind == "arc":
            if v_d == 0.0:
                return out
            r = (d_d**2 + v_d**2) / (2.0 * v_d)
            ar = abs(r)
            with np.errstate(invalid="ignore"):
                val = math.copysign(1.0, r) * (ar - np.sqrt(ar**2 - x**2))
            out[inside] = val[inside]
            out[inside & (x >= ar)] = np.nan
            return out
        out[inside] = v_d * (x[inside] / d_d) ** self.exponent
        return out


def arc(depth: float, deflection: float) -> Baseline:
    """The circular arc through the entry, tangent to the axis, and through (depth, deflection)."""
    return Baseline("arc", float(depth), float(deflection))


def power_law(depth: float, deflection: float, exponent: float) -> Baseline:
    """v(d) = deflection · (d / depth)^exponent."""
    return Baseline("power law", float(depth), float(deflection), float(exponent))


def power_exponent(depth, deflection, min_depth: float = 0.010) -> float:
    """Least-squares slope of log v against log d over frames with v > 0 and d >= ``min_depth`` (NaN if < 2)."""
    d = np.asarray(depth, dtype=float)
    v = np.asarray(deflection, dtype=float)
    ok = np.isfinite(d) & np.isfinite(v) & (v > 0) & (d >= min_depth)
    if np.count_nonzero(ok) < 2 or np.ptp(d[ok]) == 0:
        return math.nan
    return float(np.polyfit(np.log(d[ok]), np.log(v[ok]), 1)[0])


@dataclass(frozen=True)
class ShapeErrors:
    """Predicted against measured shape, m: RMS and largest lateral distance over the points, and the tip error."""

    rms: float
    max: float
    tip: float


def shape_errors(predicted_lateral, measured_axial, measured_lateral) -> ShapeErrors:
    """:class:`ShapeErrors` of a prediction at the measured points (NaN predictions are left out)."""
    p = np.asarray(predicted_lateral, dtype=float)
    a = np.asarray(measured_axial, dtype=float)
    m = np.asarray(measured_lateral, dtype=float)
    if not (p.shape == a.shape == m.shape):
        raise ValueError(f"predicted and measured points must have one shape (got {p.shape}, {a.shape}, {m.shape})")
    ok = np.isfinite(p)
    if not ok.any():
        return ShapeErrors(math.nan, math.nan, math.nan)
    e = p[ok] - m[ok]
    tip = int(np.argmax(a))
    return ShapeErrors(float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e))),
                       float(abs(p[tip] - m[tip])) if ok[tip] else math.nan)
