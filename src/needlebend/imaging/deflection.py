r"""Deflection from the unbent axis, in mm-free SI, from the image pipeline's results.

* :func:`shaft_deflection` -- a longitudinal image's segmented needle
  (:func:`needlebend.imaging.longitudinal.segment`): every centreline point's
  axial position and lateral offset from the unbent insertion axis, and the
  tip's. The axis is, in order of preference: a given
  :class:`~needlebend.model.observations.ReferenceAxis` (e.g. fitted with
  :func:`needlebend.model.axis.fit_axis` to the straight needle in a
  reference frame, the most faithful), or the entry point (given, default
  the segmentation's) with a given direction, or -- the fallback from one
  image -- the tangent of the fitted centreline at the entry point. (A line
  fitted to the bent shaft inside the tissue is never used: it leans toward
  the bend and shifts the deflection by millimetres.)
* :func:`track_deflection` -- a transverse track
  (:func:`needlebend.imaging.transverse.track`): the signed deflection of
  each frame along the bending direction in the image, the leading direction
  of the (dx, dy) offsets from the unbent axis (the bending plane through
  the axis, :mod:`needlebend.model.shapes`), positive toward the bend.

Lateral signs follow :func:`needlebend.model.shapes.to_bending_plane`:
positive on the side the needle bends to, unless ``toward`` is given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.axis import AxisFit, fit_axis
from ..model.observations import ReferenceAxis
from ..model.shapes import to_bending_plane

__all__ = ["ShaftDeflection", "shaft_deflection", "TrackDeflection", "track_deflection", "axis_from_segmentation"]


@dataclass(frozen=True, eq=False)
class ShaftDeflection:
    """Result of :func:`shaft_deflection`; m.

    Attributes
    ----------
    axial, lateral : ndarray, shape (k,)
        Centreline points from the entry to the tip: position along the axis
        from the entry point and offset from it.
    x, y : ndarray, shape (k,)
        The same points in image metres (``origin + px * spacing``).
    tip_axial, tip_deflection : float
    axis : ReferenceAxis
        The axis used (2-D, image metres).
    axis_from : {"given", "direction", "entry tangent"}
    """

    axial: np.ndarray
    lateral: np.ndarray
    x: np.ndarray
    y: np.ndarray
    tip_axial: float
    tip_deflection: float
    axis: ReferenceAxis
    axis_from: str


def shaft_deflection(
    seg,
    pixel_spacing: float,
    *,
    origin=(0.0, 0.0),
    axis: ReferenceAxis | None = None,
    entry=None,
    direction=None,
    toward=None,
) -> ShaftDeflection:
    """Deflection of the tip and of every centreline point of a :class:`Segmentation` from the unbent axis.

    Parameters
    ----------
    seg : needlebend.imaging.longitudinal.Segmentation
    pixel_spacing : float
        Square pixel size, m (as given to ``segment``).
    origin : (float, float)
        Position of pixel (0, 0), m.
    axis : ReferenceAxis, optional
        The unbent axis in image metres (2-D); overrides ``entry``/``direction``.
    entry : (float, float), optional
        Entry point, m; default the segmentation's ``entry_m``.
    direction : (float, float), optional
        Insertion direction in the image (x, y); default the centreline's tangent at the entry.
    toward : (float, float), optional
        A direction on the side of the tip load: fixes the sign of ``lateral``.
    """
    h = float(pixel_spacing)
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"pixel_spacing must be > 0 m (got {pixel_spacing!r})")
    org = np.asarray(origin, dtype=float).reshape(2)
    pts = org + np.asarray(seg.curve_px, dtype=float) * h
    if len(pts) < 3:
        raise ValueError(f"the segmented centreline has {len(pts)} points; at least 3 are needed")
    if axis is not None:
        if not isinstance(axis, ReferenceAxis) or axis.dim != 2:
            raise ValueError("axis must be a 2-D ReferenceAxis in image metres")
        used, source = axis, "given"
    else:
        e = np.asarray(seg.entry_m if entry is None else entry, dtype=float).reshape(2)
        if direction is not None:
            used, source = ReferenceAxis.make(e, direction), "direction"
        else:
            used, source = ReferenceAxis.make(e, _entry_tangent(seg)), "entry tangent"
    planar = to_bending_plane([pts], used, toward=toward)
    axial, lateral = planar.axial[0], planar.lateral[0]
    return ShaftDeflection(axial, lateral, pts[:, 0], pts[:, 1], float(axial[-1]), float(lateral[-1]), used, source)


def axis_from_segmentation(reference, pixel_spacing: float, *, origin=(0.0, 0.0)) -> AxisFit:
    """The unbent axis fitted to the segmented straight needle of a reference frame (image metres).

    ``reference`` is the :class:`Segmentation` of an image of the straight
    needle (before the insertion, or held along the insertion direction);
    the line through its centreline (:func:`needlebend.model.axis.fit_axis`),
    with the entry point its entry projected on the line. Its
    ``residual_rms`` says how straight the reference needle was.
    """
    h = float(pixel_spacing)
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"pixel_spacing must be > 0 m (got {pixel_spacing!r})")
    org = np.asarray(origin, dtype=float).reshape(2)
    pts = org + np.asarray(reference.curve_px, dtype=float) * h
    return fit_axis(pts, entry=np.asarray(reference.entry_m, dtype=float))


def _entry_tangent(seg) -> np.ndarray:
    """Unit tangent (x, y) of the fitted polynomial p(u) = c0 + c1·u + c2·u² at the entry, toward the tip."""
    c = np.asarray(seg.coefficients, dtype=float)
    u_e = float(seg.entry_px[0] if seg.axis == "x" else seg.entry_px[1])
    slope = c[1] + 2.0 * c[2] * u_e
    t = np.array([1.0, slope]) if seg.axis == "x" else np.array([slope, 1.0])
    if float((np.asarray(seg.tip_px, dtype=float) - np.asarray(seg.entry_px, dtype=float)) @ t) < 0.0:
        t = -t
    return t / np.linalg.norm(t)


@dataclass(frozen=True, eq=False)
class TrackDeflection:
    """Result of :func:`track_deflection`.

    Attributes
    ----------
    deflection : ndarray, shape (n,)
        Signed deflection along the bending direction, m; NaN where not found.
    out_of_plane : ndarray, shape (n,)
        The offset across it, m (what the planar model leaves out).
    direction : ndarray, shape (2,)
        Bending direction in the image (x, y), unit.
    """

    deflection: np.ndarray
    out_of_plane: np.ndarray
    direction: np.ndarray


def track_deflection(deflection_xy, *, toward=None) -> TrackDeflection:
    """Signed deflection per frame from the (dx, dy) offsets (m) of a transverse track.

    Parameters
    ----------
    deflection_xy : array_like, shape (n, 2)
        ``Track.deflection_m``: offset of the needle from the unbent axis per frame, NaN where not found.
    toward : (float, float), optional
        A direction in the image on the side of the tip load: fixes the sign.
    """
    v = np.asarray(deflection_xy, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"deflection_xy must have shape (n, 2) (got {v.shape})")
    ok = np.all(np.isfinite(v), axis=1)
    out = np.full(len(v), np.nan)
    across = np.full(len(v), np.nan)
    if ok.sum() < 1:
        return TrackDeflection(out, across, np.array([1.0, 0.0]))
    # the plane through the axis (normal to the image) that holds the offsets best
    scatter = v[ok].T @ v[ok]
    vals, vecs = np.linalg.eigh(scatter)
    n = vecs[:, int(np.argmax(vals))]
    if toward is not None:
        t = np.asarray(toward, dtype=float).reshape(2)
        sign = 1.0 if float(t @ n) >= 0.0 else -1.0
    else:
        sign = 1.0 if float(np.sum(v[ok] @ n)) >= 0.0 else -1.0
    n = sign * n
    out[ok] = v[ok] @ n
    across[ok] = v[ok] @ np.array([-n[1], n[0]])
    return TrackDeflection(out, across, n)
