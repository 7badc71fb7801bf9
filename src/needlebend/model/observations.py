r"""Observation sets: what was measured of the needle, at which insertion depths.

Identification (Rossa et al., §IV) fits the lumped model to observations of
the bent needle. The papers observe the tip in one transverse ultrasound image
(Rossa et al.) or a tip path; a lab may also observe the shaft at a fixed
probe plane or whole needle shapes (a side camera, longitudinal ultrasound,
stereo cameras, a shape sensor). All of them are points of the needle's
centreline in the bending plane at a known insertion depth, so one type
covers them:

``"tip"``
    The lateral tip position at insertion depth d (one point).
``"plane"``
    The shaft's lateral offset where it crosses a plane at tissue depth z_p
    (a probe held still): one point at axial position z_p, for d >= z_p.
``"shape"``
    Any number of shaft points (axial, lateral) at insertion depth d.

Coordinates (the frame of the reference axis)
---------------------------------------------
``axial`` is the tissue depth along the unbent insertion axis, m, 0 at the
entry point, > 0 in the tissue (the tip is near ``axial = d``, the clamp at
``axial = d − L``); ``lateral`` is the offset from that axis in the bending
plane, m, positive along the tip load. :class:`ReferenceAxis` records the axis
in the lab's frame (entry point and direction, 2-D image or 3-D tracker
coordinates) so that the numbers can be traced back; :mod:`.axis` fits it
from a reference shape of the straight needle and :mod:`.shapes` turns raw
2-D or 3-D points into (axial, lateral).

Each observation may carry the standard deviation of its lateral
measurement error, m: the least squares weight each of its points by
1/SD² and the prediction interval follows from them (:mod:`.fit`).

SI units throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import check_nonnegative, check_positive, check_readonly_array, readonly

__all__ = ["ReferenceAxis", "Observation", "ObservationSet", "KINDS", "tracked_observations", "check_depths_forward"]

KINDS = ("tip", "plane", "shape")
MIN_SHAPE_POINTS = 3
#: Points may lie this far (m) beyond the tip's depth or behind the clamp: measurement error.
AXIAL_TOLERANCE = 1e-3


@dataclass(frozen=True, eq=False)
class ReferenceAxis:
    """The unbent insertion axis: an entry point and a unit direction, in the lab's frame.

    Build with :meth:`make`, which takes any array_like and any non-zero
    direction; the constructor only checks (read-only float arrays, a unit
    direction).

    Parameters
    ----------
    entry : ndarray, shape (2,) or (3,)
        Where the needle enters the tissue, m (image or tracker coordinates).
    direction : ndarray, same shape
        Unit insertion direction, pointing into the tissue.
    """

    entry: np.ndarray
    direction: np.ndarray

    def __post_init__(self):
        check_readonly_array("entry", self.entry, "f", 1, "ReferenceAxis.make(entry, direction)")
        check_readonly_array("direction", self.direction, "f", 1, "ReferenceAxis.make(entry, direction)")
        e, u = self.entry, self.direction
        if e.size not in (2, 3) or u.shape != e.shape:
            raise ValueError(f"entry and direction must both have 2 or 3 coordinates (got {e.size} and {u.size})")
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(u))):
            raise ValueError("entry and direction must be finite")
        if abs(float(np.linalg.norm(u)) - 1.0) > 1e-12:
            raise ValueError("direction must be a unit vector; build with ReferenceAxis.make(entry, direction), "
                             "which normalises it")

    @classmethod
    def make(cls, entry, direction) -> ReferenceAxis:
        """The axis through ``entry`` along ``direction`` (any non-zero length; normalised here), read-only arrays."""
        e = np.asarray(entry, dtype=float).reshape(-1)
        u = np.asarray(direction, dtype=float).reshape(-1)
        if u.shape == e.shape and np.all(np.isfinite(u)):
            norm = float(np.linalg.norm(u))
            if norm == 0.0:
                raise ValueError("direction must be a non-zero vector")
            u = u / norm
        return cls(readonly(e), readonly(u))

    @property
    def dim(self) -> int:
        """2 (an image) or 3 (a tracker or stereo frame)."""
        return int(self.entry.size)

    def axial(self, points) -> np.ndarray:
        """Axial position (m) of ``points`` (k, dim): their projection on the axis from the entry."""
        p = _as_points(points, self.dim)
        return (p - self.entry) @ self.direction

    def lateral_2d(self, points) -> np.ndarray:
        """Signed offset (m) of 2-D ``points`` from the axis, positive on the side of the normal (−u_y, u_x)."""
        if self.dim != 2:
            raise ValueError("lateral_2d needs a 2-D axis; reduce 3-D points with needlebend.model.shapes")
        p = _as_points(points, 2) - self.entry
        u = self.direction
        return p[:, 1] * u[0] - p[:, 0] * u[1]


def _as_points(points, dim: int) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != dim:
        raise ValueError(f"points must be an array of shape (k, {dim}) (got {p.shape})")
    return p


@dataclass(frozen=True, eq=False)
class Observation:
    """Points of the needle's centreline at one insertion depth (module docstring).

    Build with :meth:`tip`, :meth:`at_plane` or :meth:`shape` rather than directly.

    Attributes
    ----------
    kind : {"tip", "plane", "shape"}
    depth : float
        Insertion depth d (base travel since contact), m, > 0.
    axial : ndarray, shape (k,)
        Axial positions of the points, m (for a tip: ``depth``, nominally).
    lateral : ndarray, shape (k,)
        Observed lateral positions, m, positive along the tip load.
    sd : float or None
        SD of each point's lateral measurement error, m; None: not given.
    """

    kind: str
    depth: float
    axial: np.ndarray
    lateral: np.ndarray
    sd: float | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {list(KINDS)} (got {self.kind!r})")
        d = check_positive("depth", self.depth, "m")
        if not isinstance(self.depth, float):
            raise ValueError(f"depth must be a float, m (got {type(self.depth).__name__}); build with "
                             "Observation.tip, .at_plane or .shape")
        make = "Observation.tip, .at_plane or .shape"
        check_readonly_array("axial", self.axial, "f", 1, make)
        check_readonly_array("lateral", self.lateral, "f", 1, make)
        a, v = self.axial, self.lateral
        if a.shape != v.shape:
            raise ValueError(f"axial and lateral must have the same length (got {a.size} and {v.size})")
        need = MIN_SHAPE_POINTS if self.kind == "shape" else 1
        if self.kind != "shape" and a.size != 1:
            raise ValueError(f"a {self.kind} observation is one point (got {a.size})")
        if a.size < need:
            raise ValueError(f"a shape needs at least {need} points (got {a.size}, at depth {d * 1e3:g} mm)")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(v))):
            bad = int(np.flatnonzero(~(np.isfinite(a) & np.isfinite(v)))[0])
            raise ValueError(f"{self.kind} points must be finite (point {bad + 1} at depth {d * 1e3:g} mm is not)")
        if np.any(np.diff(a) < 0):
            raise ValueError(f"axial must be in increasing order; build with {make}, which sorts the points")
        if self.sd is not None:
            check_positive("sd", self.sd, "m")
            if not isinstance(self.sd, float):
                raise ValueError(f"sd must be a float or None, m (got {type(self.sd).__name__}); build with {make}")

    @classmethod
    def _make(cls, kind: str, depth, axial, lateral, sd) -> Observation:
        """Normalise (float depth and SD, read-only float arrays sorted by axial) and construct."""
        d = check_positive("depth", depth, "m")
        a = np.array(axial, dtype=float).reshape(-1)
        v = np.array(lateral, dtype=float).reshape(-1)
        if a.shape == v.shape:
            order = np.argsort(a, kind="stable")
            a, v = a[order], v[order]
        return cls(kind, d, readonly(a), readonly(v), None if sd is None else check_positive("sd", sd, "m"))

    # ------------------------------------------------------------ constructors
    @classmethod
    def tip(cls, depth: float, deflection: float, sd: float | None = None) -> Observation:
        """The tip's lateral position ``deflection`` (m) at insertion depth ``depth`` (m)."""
        return cls._make("tip", depth, [depth], [deflection], sd)

    @classmethod
    def at_plane(cls, depth: float, plane_depth: float, offset: float, sd: float | None = None) -> Observation:
        """The shaft's offset ``offset`` (m) in the plane at tissue depth ``plane_depth`` (m), tip at ``depth`` >= it."""
        z = check_nonnegative("plane_depth", plane_depth, "m")
        if z > float(depth) + 1e-12:
            raise ValueError(
                f"plane_depth must be <= the insertion depth {float(depth) * 1e3:g} mm: the tip must have reached "
                f"the plane (got {z * 1e3:g} mm)"
            )
        return cls._make("plane", depth, [z], [offset], sd)

    @classmethod
    def shape(cls, depth: float, axial, lateral, sd: float | None = None) -> Observation:
        """Shaft points (``axial``, ``lateral``), m, at insertion depth ``depth`` (m); at least 3."""
        return cls._make("shape", depth, axial, lateral, sd)

    @property
    def n_points(self) -> int:
        return int(self.axial.size)

    def check_reach(self, needle_length: float, tolerance: float = AXIAL_TOLERANCE) -> None:
        """ValueError unless the depth is in (0, L] and every point on the needle: axial in [d − L, d]."""
        length = float(needle_length)
        if self.depth > length:
            raise ValueError(
                f"{self.kind} observation: depth must be in (0, {length * 1e3:g}] mm, the needle length "
                f"(got {self.depth * 1e3:g} mm)"
            )
        if self.kind == "tip":
            return
        lo, hi = self.depth - length - tolerance, self.depth + tolerance
        bad = (self.axial < lo) | (self.axial > hi)
        if np.any(bad):
            x = float(self.axial[np.flatnonzero(bad)[0]])
            raise ValueError(
                f"{self.kind} point at axial {x * 1e3:g} mm is beyond the needle: at depth {self.depth * 1e3:g} mm "
                f"the needle spans axial [{(self.depth - length) * 1e3:g}, {self.depth * 1e3:g}] mm (L = {length * 1e3:g} mm)"
            )


@dataclass(frozen=True, eq=False)
class ObservationSet:
    """Observations of one insertion and the axis they are measured from.

    Parameters
    ----------
    observations : sequence of Observation
        At least one.
    axis : ReferenceAxis, optional
        The unbent insertion axis in the lab's frame that ``axial`` and
        ``lateral`` are measured from (provenance; the coordinates are
        already in its frame).
    source : str
        What the observations came from (a file name, "simulated", ...).
    """

    observations: tuple
    axis: ReferenceAxis | None = None
    source: str = ""

    def __post_init__(self):
        obs = self.observations
        if not isinstance(obs, tuple):
            raise ValueError(f"observations must be a tuple of Observation (got {type(obs).__name__}); pass tuple(...)")
        if not obs:
            raise ValueError("observations must hold at least one observation")
        for o in obs:
            if not isinstance(o, Observation):
                raise ValueError(f"observations must be Observation objects (got {type(o).__name__})")
        given = [o.sd is not None for o in obs]
        if any(given) and not all(given):
            raise ValueError("sd must be given for every observation or for none (weights need every SD)")
        if self.axis is not None and not isinstance(self.axis, ReferenceAxis):
            raise ValueError(f"axis must be a ReferenceAxis (got {type(self.axis).__name__})")

    def __len__(self) -> int:
        return len(self.observations)

    def __iter__(self):
        return iter(self.observations)

    @property
    def depths(self) -> np.ndarray:
        """Insertion depth of each observation, m."""
        return np.array([o.depth for o in self.observations])

    @property
    def n_points(self) -> int:
        return sum(o.n_points for o in self.observations)

    @property
    def n_depths(self) -> int:
        """Number of distinct insertion depths (within 1 µm)."""
        return int(np.unique(np.round(self.depths, 6)).size)

    @property
    def kinds(self) -> tuple:
        return tuple(sorted({o.kind for o in self.observations}))

    @property
    def has_sd(self) -> bool:
        """True when every observation gives its SD."""
        return self.observations[0].sd is not None

    def check_reach(self, needle_length: float) -> None:
        """ValueError naming the first observation not on a needle of this length (m)."""
        for j, o in enumerate(self.observations):
            try:
                o.check_reach(needle_length)
            except ValueError as exc:
                raise ValueError(f"observation {j + 1}: {exc}") from None


def check_depths_forward(depths, max_backstep: float = 0.5e-3) -> None:
    """ValueError if the depth (m) of a frame falls more than ``max_backstep`` (m) below the frame before.

    NaN depths (invalid poses) are skipped; frames are numbered from 0.
    """
    back = check_nonnegative("max_backstep", max_backstep, "m")
    d = np.asarray(depths, dtype=float).reshape(-1)
    keep = np.flatnonzero(np.isfinite(d))
    steps = np.diff(d[keep])
    if steps.size and steps.min() < -back:
        j = int(np.argmin(steps))
        a, b = int(keep[j]), int(keep[j + 1])
        raise ValueError(
            f"depths go backwards: frame {a} at {d[a] * 1e3:.3f} mm, frame {b} at {d[b] * 1e3:.3f} mm "
            f"(more than max_backstep = {back * 1e3:g} mm); the needle was retracted or the frames are out of order"
        )


def tracked_observations(
    depths,
    deflections,
    *,
    sd: float | None = None,
    plane_depth: float | None = None,
    max_backstep: float = 0.5e-3,
    source: str = "",
) -> ObservationSet:
    """Observations from tracked frames (time order): the tip, or the shaft at a fixed plane.

    Parameters
    ----------
    depths, deflections : array_like, shape (n,)
        Insertion depth (m) and lateral deflection (m) per frame; frames with
        a NaN in either (needle not found, pose invalid) are left out.
    sd : float, optional
        SD of each deflection, m.
    plane_depth : float, optional
        A probe held at this tissue depth (m): the frames are shaft offsets
        in that plane (``"plane"``); default: the probe follows the tip
        (``"tip"``, Rossa et al.).
    max_backstep : float
        Largest decrease of the depth from one kept frame to the next, m
        (tracker jitter); a larger one means the needle was retracted or the
        frames are out of order: ValueError.
    """
    d = np.asarray(depths, dtype=float).reshape(-1)
    v = np.asarray(deflections, dtype=float).reshape(-1)
    if d.shape != v.shape:
        raise ValueError(f"depths and deflections must have the same length (got {d.size} and {v.size})")
    keep = np.flatnonzero(np.isfinite(d) & np.isfinite(v))
    if keep.size == 0:
        raise ValueError("no frame has both a depth and a deflection")
    check_depths_forward(d, max_backstep)
    obs = []
    for i in keep:
        if not d[i] > 0.0:
            continue  # before contact: nothing inserted
        if plane_depth is None:
            obs.append(Observation.tip(d[i], v[i], sd))
        elif d[i] >= plane_depth:
            obs.append(Observation.at_plane(d[i], plane_depth, v[i], sd))
    if not obs:
        raise ValueError("no tracked frame is past the tissue surface (all depths <= 0, or short of the plane)")
    return ObservationSet(tuple(obs), source=source)
