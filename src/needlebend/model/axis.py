r"""The reference axis: fitted from the straight needle, and a small tilt of it.

Deflection is measured from the *unbent insertion axis*: the line the needle
would follow without a tip load, through the entry point along the insertion
direction. Measuring it from a line fitted to the bent needle inside the
tissue shifts it by millimetres (the fitted line leans toward the bend), so
the axis is an explicit part of every observation set
(:class:`~needlebend.model.observations.ReferenceAxis`).

:func:`fit_axis` fits it from a reference shape of the straight needle (a
frame before the insertion, or the needle held in air along the insertion
direction): the total-least-squares line through the points, the principal
direction of their scatter about their centroid, oriented from the first
point to the last (points run toward the tip). The entry point is the
projection of a given entry point on that line (or of the first point).

A residual error of the axis direction shows in the data as a lateral offset
growing linearly with the axial position; :func:`rotate_frame` expresses
points in a frame turned by a small angle so that identification can fit
that tilt as a nuisance parameter (:mod:`.fit`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .observations import ReferenceAxis

__all__ = ["AxisFit", "fit_axis", "rotate_frame", "MAX_TILT"]

#: Largest axis tilt (rad) identification may fit: 5°, a "small" correction.
MAX_TILT = math.radians(5.0)


@dataclass(frozen=True, eq=False)
class AxisFit:
    """Result of :func:`fit_axis`.

    Attributes
    ----------
    axis : ReferenceAxis
    residual_rms, residual_max : float
        Distance of the reference points from the fitted line, m: how
        straight the reference needle was (and the measurement noise).
    length : float
        Extent of the points along the axis, m.
    """

    axis: ReferenceAxis
    residual_rms: float
    residual_max: float
    length: float


def fit_axis(points, *, entry=None) -> AxisFit:
    """Fit the unbent insertion axis to points of the straight needle.

    Parameters
    ----------
    points : array_like, shape (k, 2) or (k, 3)
        Points along the straight needle, m, k >= 2, ordered toward the tip.
    entry : array_like, optional
        The entry point, m; it is projected on the fitted line. Default: the
        projection of the first point.

    Returns
    -------
    AxisFit
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points must be an array of shape (k, 2) or (k, 3) (got {p.shape})")
    if p.shape[0] < 2:
        raise ValueError(f"points must hold at least 2 points of the straight needle (got {p.shape[0]})")
    if not np.all(np.isfinite(p)):
        raise ValueError("points must be finite")
    centre = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - centre, full_matrices=False)
    if sv[0] <= 0.0:
        raise ValueError("points must not all coincide: they give no direction")
    u = vt[0]
    if float((p[-1] - p[0]) @ u) < 0.0:
        u = -u
    a = (p - centre) @ u
    off = p - centre - np.outer(a, u)
    dist = np.linalg.norm(off, axis=1)
    if entry is None:
        e0 = p[0]
    else:
        e0 = np.asarray(entry, dtype=float).reshape(-1)
        if e0.shape != (p.shape[1],) or not np.all(np.isfinite(e0)):
            raise ValueError(f"entry must be {p.shape[1]} finite coordinates (got {entry!r})")
    e = centre + float((e0 - centre) @ u) * u
    return AxisFit(ReferenceAxis.make(e, u), float(np.sqrt(np.mean(dist**2))), float(dist.max()), float(np.ptp(a)))


def rotate_frame(axial, lateral, tilt: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (m) of the reference axis's frame in the frame of an axis turned by ``tilt`` (rad) about the entry.

    ``tilt`` > 0 turns the axis toward +lateral: a point on the turned axis
    at axial a has reference coordinates (a·cos t, a·sin t) and lateral 0 in
    the new frame.
    """
    a = np.asarray(axial, dtype=float)
    v = np.asarray(lateral, dtype=float)
    c, s = math.cos(tilt), math.sin(tilt)
    return a * c + v * s, v * c - a * s
