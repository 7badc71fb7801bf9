r"""Insertion depth per frame from PLUS per-frame transforms.

A PLUS sequence (:mod:`needlebend.imaging.plus`) stores, per frame, the
poses its tracker or robot reported as 4×4 homogeneous transforms with
translations in mm, named ``<From>To<To>`` (``NeedleToReference``,
``StylusTipToReference``, ``ProbeToReference``, ...). The insertion depth of
a frame is how far the tracked point has travelled along the insertion
direction:

.. math:: d_i = (T_i\,p - o)\cdot u + d_0,

with p the tracked point in the transform's *from* frame (default its
origin: the needle hub sensor, the stylus tip, the probe), o the point where
the depth is d_0 (default: the first valid frame's position, d_0 = 0 -- the
tip at the tissue surface), and u the insertion direction in the *to* frame:
given, or fitted as the principal direction of the tracked positions (the
needle travels on a line; total least squares), oriented from the first
frame to the last.

Which transform: with the probe moved with the tip (Rossa et al.: a probe
on a stage following the tip), the probe's pose gives the tip's depth; with
a needle sensor, its pose gives the base travel, which is the model's
insertion depth (the clamp moves with the base). The default takes the
first of :data:`DEPTH_TRANSFORMS` the file holds.

Depths that fall back by more than ``max_backstep`` between valid frames
(a retraction, frames out of order) are refused with ValueError
(:func:`needlebend.model.observations.check_depths_forward`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .._checks import check_finite
from ..model.observations import check_depths_forward

__all__ = ["DepthTrack", "DEPTH_TRANSFORMS", "insertion_depths", "sequence_depths"]

#: Transform names tried, in order, when none is given (PLUS naming, without the ``Transform`` suffix).
DEPTH_TRANSFORMS = (
    "NeedleToReference",
    "NeedleTipToReference",
    "StylusTipToReference",
    "StylusToReference",
    "NeedleToTracker",
    "StylusTipToTracker",
    "ProbeToReference",
    "ProbeToTracker",
)


@dataclass(frozen=True, eq=False)
class DepthTrack:
    """Insertion depth per frame (result of :func:`insertion_depths`).

    Attributes
    ----------
    depth_m : ndarray, shape (n,)
        Insertion depth, m; NaN where the pose is invalid.
    valid : ndarray of bool, shape (n,)
    transform : str
        The transform used.
    direction : ndarray, shape (3,)
        Insertion direction in the transform's *to* frame (unit).
    origin_mm : ndarray, shape (3,)
        The point where the depth is ``start_depth``, mm, in that frame.
    off_axis_rms_m : float
        RMS distance of the tracked positions from the line of insertion, m:
        how straight the travel was (and the tracker's noise).
    """

    depth_m: np.ndarray
    valid: np.ndarray
    transform: str
    direction: np.ndarray
    origin_mm: np.ndarray
    off_axis_rms_m: float


def _pick(transforms: Mapping, name: str | None) -> str:
    present = sorted(transforms)
    listed = ", ".join(present) if present else "none"
    if name is not None:
        if name not in transforms:
            raise ValueError(f"transform {name!r} is not in the file; the file has: {listed}")
        return name
    for candidate in DEPTH_TRANSFORMS:
        if candidate in transforms:
            return candidate
    raise ValueError(
        f"no transform for the insertion depth: the file has: {listed}; give its name "
        f"(looked for {', '.join(DEPTH_TRANSFORMS)})"
    )


def _vector3(name: str, value) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers (got {value!r})")
    return v


def insertion_depths(
    transforms_mm: Mapping[str, np.ndarray],
    transform_ok: Mapping[str, np.ndarray] | None = None,
    *,
    transform: str | None = None,
    point_mm=(0.0, 0.0, 0.0),
    direction=None,
    origin_mm=None,
    start_depth: float = 0.0,
    max_backstep: float = 0.5e-3,
) -> DepthTrack:
    """Insertion depth of every frame from per-frame poses (module docstring).

    Parameters
    ----------
    transforms_mm : mapping name -> (n, 4, 4) array
        PLUS per-frame transforms, translations in mm (``ImageSequence.transforms_mm``).
    transform_ok : mapping name -> (n,) bool array, optional
        Their per-frame status; invalid frames get a NaN depth.
    transform : str, optional
        The transform to use; default: the first of :data:`DEPTH_TRANSFORMS` present.
    point_mm : 3 numbers
        The tracked point in the transform's *from* frame, mm.
    direction : 3 numbers, optional
        Insertion direction in the *to* frame; default: fitted to the travel.
    origin_mm : 3 numbers, optional
        Where the depth is ``start_depth``, mm; default: the first valid frame's point.
    start_depth : float
        Depth at ``origin_mm``, m.
    max_backstep : float
        Largest fall of the depth between valid frames, m.

    Returns
    -------
    DepthTrack
    """
    name = _pick(transforms_mm, transform)
    t = np.asarray(transforms_mm[name], dtype=float)
    if t.ndim != 3 or t.shape[1:] != (4, 4):
        raise ValueError(f"transform {name!r} must have shape (n, 4, 4) (got {t.shape})")
    ok = np.all(np.isfinite(t), axis=(1, 2))
    if transform_ok is not None and name in transform_ok:
        ok &= np.asarray(transform_ok[name], dtype=bool)
    if ok.sum() < 2:
        raise ValueError(f"transform {name!r} is valid in {int(ok.sum())} frames; the depth needs at least 2")
    p = _vector3("point_mm", point_mm)
    pos = np.einsum("nij,j->ni", t[:, :3, :3], p) + t[:, :3, 3]
    good = pos[ok]
    centre = good.mean(axis=0)
    _, sv, vt = np.linalg.svd(good - centre, full_matrices=False)
    if direction is None:
        if sv[0] < 1e-6:
            raise ValueError(f"the tracked point of {name!r} does not move: give the insertion direction")
        u = vt[0]
    else:
        u = _vector3("direction", direction)
        if not np.any(u):
            raise ValueError("direction must be a non-zero vector")
        u = u / np.linalg.norm(u)
    if direction is None and float((good[-1] - good[0]) @ u) < 0.0:
        u = -u
    o = good[0] if origin_mm is None else _vector3("origin_mm", origin_mm)
    d0 = check_finite("start_depth", start_depth)
    depth = np.full(len(t), np.nan)
    depth[ok] = (good - o) @ u * 1e-3 + d0
    off = good - centre - np.outer((good - centre) @ u, u)
    check_depths_forward(depth, max_backstep)
    return DepthTrack(depth, ok, name, u, o, float(np.sqrt(np.mean(np.sum(off**2, axis=1)))) * 1e-3)


def sequence_depths(seq, **options) -> DepthTrack:
    """:func:`insertion_depths` of an :class:`~needlebend.imaging.io.ImageSequence`'s transforms."""
    return insertion_depths(seq.transforms_mm, seq.transform_ok, **options)
