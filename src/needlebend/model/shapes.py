r"""Measured needle shapes -> (axial, lateral) points in the bending plane.

A needle bent by a bevel tip load stays in one plane: the plane that holds
the unbent insertion axis and the tip load (Rossa et al., §II: the model is
planar). Shapes measured in 3-D (stereo cameras, an electromagnetic tracker,
a fibre-Bragg shape sensor) are reduced to it here; shapes measured in an
image (a side camera, longitudinal ultrasound) are already in it.

With the axis given as an entry point e and unit direction u (a
:class:`~needlebend.model.observations.ReferenceAxis`), each point p has the
axial position a = (p − e)·u and the radial vector r = p − e − a·u, normal to
the axis. The bending plane is the plane through the axis that is closest to
every point of every shape of the insertion: its in-plane unit normal to the
axis, n, maximises Σ (r·n)², the leading eigenvector of the 2×2 scatter
matrix of the radial vectors (uncentred: the plane must hold the axis).
Then

.. math:: \text{lateral} = r\cdot n, \qquad \text{out of plane} = r\cdot(u\times n).

The out-of-plane residual is reported; a shape farther out of the plane than
a tolerance (RMS) is refused with ValueError rather than silently flattened:
it means a wrong axis, a tracking error, or a needle that is not bending in
one plane (a rotated bevel), and the planar model does not describe it.

Sign: ``lateral`` is positive on the side the needle bends to (the side of
the tip load): n is oriented so that the points' mean lateral position is
positive, unless a ``toward`` direction is given (n·toward > 0).

SI units throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import check_positive
from .observations import Observation, ObservationSet, ReferenceAxis

__all__ = ["PlanarShapes", "to_bending_plane", "shape_observations", "DEFAULT_PLANARITY_TOLERANCE"]

#: Largest RMS distance (m) of a shape's points from the bending plane accepted by default.
DEFAULT_PLANARITY_TOLERANCE = 0.5e-3


@dataclass(frozen=True, eq=False)
class PlanarShapes:
    """Shapes in the bending plane (result of :func:`to_bending_plane`).

    Attributes
    ----------
    axial, lateral : tuple of ndarray
        Per shape, m, in the frame of the axis (see :mod:`.observations`).
    out_of_plane : tuple of ndarray
        Per shape, the signed distance of each point from the bending plane, m
        (zeros for 2-D shapes).
    normal : ndarray or None
        Unit normal of the bending plane (3-D shapes), None for 2-D.
    lateral_direction : ndarray
        Unit vector of +lateral in the lab's frame.
    axis : ReferenceAxis
    """

    axial: tuple
    lateral: tuple
    out_of_plane: tuple
    normal: np.ndarray | None
    lateral_direction: np.ndarray
    axis: ReferenceAxis

    @property
    def out_of_plane_rms(self) -> float:
        """RMS distance of all points from the bending plane, m."""
        w = np.concatenate(self.out_of_plane)
        return float(np.sqrt(np.mean(w**2)))

    @property
    def out_of_plane_max(self) -> float:
        """Largest distance of a point from the bending plane, m."""
        return float(np.max(np.abs(np.concatenate(self.out_of_plane))))


def _points(shape, dim: int, j: int) -> np.ndarray:
    p = np.asarray(shape, dtype=float)
    if p.ndim != 2 or p.shape[1] != dim:
        raise ValueError(f"shape {j + 1}: points must be an array of shape (k, {dim}) (got {p.shape})")
    if p.shape[0] < 3:
        raise ValueError(f"shape {j + 1}: a shape needs at least 3 points (got {p.shape[0]})")
    if not np.all(np.isfinite(p)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
        raise ValueError(f"shape {j + 1}: points must be finite (point {bad + 1} is not)")
    return p


def to_bending_plane(
    shapes,
    axis: ReferenceAxis,
    *,
    tolerance: float = DEFAULT_PLANARITY_TOLERANCE,
    toward=None,
) -> PlanarShapes:
    """(axial, lateral) points of 2-D or 3-D needle shapes in their common bending plane.

    Parameters
    ----------
    shapes : sequence of array_like, each (k, 2) or (k, 3)
        The points of each shape in the lab's frame, m, k >= 3; the
        dimension of ``axis``.
    axis : ReferenceAxis
        The unbent insertion axis in the same frame.
    tolerance : float
        Largest RMS out-of-plane distance of any one shape, m (> 0). A 3-D
        shape beyond it raises ValueError.
    toward : array_like, optional
        A direction on the side of the tip load (e.g. the bevel's): sets the
        sign of ``lateral``; default: the side the needle bends to.

    Returns
    -------
    PlanarShapes
    """
    if not isinstance(axis, ReferenceAxis):
        raise ValueError(f"axis must be a ReferenceAxis (got {type(axis).__name__})")
    tol = check_positive("tolerance", tolerance, "m")
    dim = axis.dim
    pts = [_points(s, dim, j) for j, s in enumerate(shapes)]
    if not pts:
        raise ValueError("shapes must hold at least one shape")
    u, e = axis.direction, axis.entry
    axial = [(p - e) @ u for p in pts]
    if dim == 2:
        n = np.array([-u[1], u[0]])
        lateral = [(p - e) @ n for p in pts]
        sign = _sign(np.concatenate(lateral), n, toward)
        zeros = tuple(np.zeros(len(a)) for a in axial)
        return PlanarShapes(tuple(axial), tuple(sign * v for v in lateral), zeros, None, sign * n, axis)
    b1, b2 = _normal_basis(u)
    radial = [p - e - np.outer(a, u) for p, a in zip(pts, axial)]
    c = np.vstack([np.column_stack([r @ b1, r @ b2]) for r in radial])
    vals, vecs = np.linalg.eigh(c.T @ c)
    lead = vecs[:, np.argmax(vals)]
    n = lead[0] * b1 + lead[1] * b2
    lateral = [r @ n for r in radial]
    sign = _sign(np.concatenate(lateral), n, toward)
    n = sign * n
    normal = np.cross(u, n)
    lateral = [sign * v for v in lateral]
    out = [r @ normal for r in radial]
    for j, w in enumerate(out):
        rms = float(np.sqrt(np.mean(w**2)))
        if rms > tol:
            raise ValueError(
                f"shape {j + 1} is not planar: its points lie {rms * 1e3:.3g} mm RMS (max {np.max(np.abs(w)) * 1e3:.3g} mm) "
                f"from the bending plane through the axis, tolerance {tol * 1e3:g} mm; check the axis, or the needle "
                "did not bend in one plane"
            )
    return PlanarShapes(tuple(axial), tuple(lateral), tuple(out), normal, n, axis)


def _normal_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing u to an orthonormal basis."""
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    b1 = np.cross(u, helper)
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(u, b1)


def _sign(lateral: np.ndarray, n: np.ndarray, toward) -> float:
    if toward is not None:
        t = np.asarray(toward, dtype=float).reshape(-1)
        if t.shape != n.shape or not np.all(np.isfinite(t)) or not np.any(t):
            raise ValueError(f"toward must be a finite non-zero vector of {n.size} coordinates")
        return 1.0 if float(t @ n) >= 0.0 else -1.0
    return 1.0 if float(np.sum(lateral)) >= 0.0 else -1.0


def shape_observations(
    depths,
    shapes,
    axis: ReferenceAxis,
    *,
    sd: float | None = None,
    tolerance: float = DEFAULT_PLANARITY_TOLERANCE,
    toward=None,
    source: str = "",
) -> tuple[ObservationSet, PlanarShapes]:
    """An :class:`ObservationSet` of shapes from raw 2-D or 3-D points, and the planar reduction.

    Parameters
    ----------
    depths : array_like, shape (m,)
        Insertion depth of each shape, m.
    shapes : sequence of m arrays (k, 2) or (k, 3)
        Points of each shape in the lab's frame, m.
    axis : ReferenceAxis
        The unbent insertion axis (given, or :func:`needlebend.model.axis.fit_axis`).
    sd : float, optional
        SD of each point's lateral measurement error, m.
    tolerance, toward
        See :func:`to_bending_plane`.
    """
    d = np.asarray(depths, dtype=float).reshape(-1)
    shapes = list(shapes)
    if d.size != len(shapes):
        raise ValueError(f"depths and shapes must have the same length (got {d.size} and {len(shapes)})")
    planar = to_bending_plane(shapes, axis, tolerance=tolerance, toward=toward)
    obs = tuple(Observation.shape(dj, a, v, sd) for dj, a, v in zip(d, planar.axial, planar.lateral))
    return ObservationSet(obs, axis=axis, source=source), planar
