"""Steering in the live service: the bevel's rotation state and the flip plan to a target (issue 14).

* :class:`BevelState` takes the rotation state from incoming messages: a
  STRING ``flip`` (the bevel was turned by 180°), ``0`` or ``180`` (its roll,
  degrees), or a TRANSFORM whose rotation gives the needle's roll about the
  insertion axis. A roll that is neither 0° nor 180° (within
  :data:`ROLL_TOLERANCE_DEG`) cannot be modelled (planar bending): the frames
  are then held with the reason until a valid state arrives. A change of side
  is a flip at the latest insertion depth.
* :class:`SteeringPlan` refits the path-memory model (with the flips made) to
  the guidance's observations after every refit and plans the flips to the
  target with :func:`needlebend.model.planning.plan`; the status carries the
  planned flip depths and the planned path is published as a second POLYDATA.

SI units inside; the status is in mm.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from ..model.path_fit import identify_path
from ..model.path_memory import PathMemoryModel
from ..model.planning import plan

__all__ = ["ROLL_TOLERANCE_DEG", "BevelState", "SteeringPlan", "roll_deg"]

#: Largest departure (degrees) from 0° or 180° accepted as that side.
ROLL_TOLERANCE_DEG = 10.0


def roll_deg(matrix, axis) -> float:
    """Roll (degrees, in (−180, 180]) of a 4×4 TRANSFORM about the insertion ``axis`` (3-vector).

    The roll is the angle, about the axis, of the image of a reference
    direction perpendicular to it (the first of x, y that is not along it).
    """
    m = np.asarray(matrix, dtype=float)
    a = np.asarray(axis, dtype=float)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise ValueError("bevel TRANSFORM must be a finite 4x4 matrix")
    a = a / np.linalg.norm(a)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    ref = ref - a * (ref @ a)
    ref /= np.linalg.norm(ref)
    turned = m[:3, :3] @ ref
    turned = turned - a * (turned @ a)
    if np.linalg.norm(turned) < 1e-9:
        raise ValueError("bevel TRANSFORM turns the reference direction onto the insertion axis: no roll")
    return math.degrees(math.atan2(np.cross(ref, turned) @ a, ref @ turned))


def _side_of(roll: float) -> int | None:
    r = (roll + 180.0) % 360.0 - 180.0
    if abs(r) <= ROLL_TOLERANCE_DEG:
        return 1
    if abs(abs(r) - 180.0) <= ROLL_TOLERANCE_DEG:
        return -1
    return None


class BevelState:
    """The bevel's side (+1 at 0°, −1 at 180°) and the flips made (insertion depths, m). Thread-safe."""

    def __init__(self):
        self._lock = threading.Lock()
        self.side = 1
        self.flips: list[float] = []
        self.reason = ""

    def apply_text(self, text: str, depth: float) -> None:
        """A STRING: ``flip``, or the roll in degrees (``0``, ``180``)."""
        t = text.strip().lower()
        if t == "flip":
            self._set(-self.side, depth, "")
            return
        try:
            roll = float(t.removesuffix("deg").strip())
        except ValueError:
            self._invalid(f"bevel message must be 'flip', 0 or 180 (got {text.strip()[:20]!r})")
            return
        self._roll(roll, depth)

    def apply_transform(self, matrix, axis, depth: float) -> None:
        """A TRANSFORM: the needle's roll about the insertion axis."""
        try:
            roll = roll_deg(matrix, axis)
        except ValueError as exc:
            self._invalid(str(exc))
            return
        self._roll(roll, depth)

    def _roll(self, roll: float, depth: float) -> None:
        side = _side_of(roll) if math.isfinite(roll) else None
        if side is None:
            self._invalid(f"bevel roll must be 0 or 180 deg (within {ROLL_TOLERANCE_DEG:g}; got {roll:.1f} deg)")
            return
        self._set(side, depth, "")

    def _invalid(self, reason: str) -> None:
        with self._lock:
            self.reason = reason

    def _set(self, side: int, depth: float, reason: str) -> None:
        with self._lock:
            if side != self.side:
                if not math.isfinite(depth):
                    self.reason = "bevel turned before any insertion depth was received"
                    return
                d = max(depth, self.flips[-1] + 1e-6) if self.flips else max(depth, 0.0)
                self.flips.append(d)
                self.side = side
            self.reason = reason

    def snapshot(self) -> tuple[int, tuple, str]:
        """(side, flips made, reason) at one instant."""
        with self._lock:
            return self.side, tuple(self.flips), self.reason


class SteeringPlan:
    """The flips that bring the tip to the target, replanned after every refit.

    Parameters
    ----------
    needle : Needle
    tip_load : float
        Q, N, before any flip.
    target_depth, target_offset : float
        m.
    min_spacing : float
        Least distance between flips, m.
    """

    def __init__(self, needle, tip_load: float, target_depth: float, target_offset: float = 0.0,
                 min_spacing: float = 10e-3):
        self.needle, self.tip_load = needle, tip_load
        self.target_depth, self.target_offset, self.min_spacing = target_depth, target_offset, min_spacing
        self.result = None
        self.reason = ""

    def update(self, observations, depth: float, flips_made: tuple, plane_depth: float | None = None) -> None:
        """Refit the path-memory model to ``observations`` and plan from ``depth`` (m).

        ``observations`` are (depth, tip deflection) pairs, m, or with
        ``plane_depth`` a fixed probe's (insertion depth, shaft offset).
        """
        self.result, self.reason = None, ""
        if depth >= self.target_depth:
            self.reason = "target depth reached"
            return
        try:
            model = PathMemoryModel(self.needle, flips=tuple(float(f) for f in flips_made if f <= depth + 1e-9))
            fit = identify_path(model, self.tip_load, observations, plane_depth=plane_depth)
            self.result = plan(fit, current_depth=depth, target_depth=self.target_depth,
                               target_offset=self.target_offset, min_spacing=self.min_spacing)
        except ValueError as exc:
            self.reason = str(exc).splitlines()[0]

    def status(self) -> dict:
        """Status entries (mm): planned flips, predicted offset at the target and miss, or why there is no plan."""
        out = {"target_depth_mm": round(self.target_depth * 1e3, 3), "target_offset_mm": round(self.target_offset * 1e3, 4)}
        p = self.result
        if p is None:
            out["plan"] = self.reason.replace(";", ",") if self.reason else "none yet"
            return out
        out["flips_mm"] = ",".join(f"{v * 1e3:.2f}" for v in p.flips) if p.flips else "none"
        out["target_predicted_mm"] = round(p.predicted_offset * 1e3, 4)
        out["target_miss_mm"] = round(p.miss * 1e3, 4)
        return out

    def path(self, path_step: float):
        """(depths, deflections) of the planned path, m, every ``path_step`` to the target; None without a plan."""
        p = self.result
        if p is None:
            return None
        d = np.arange(0.0, self.target_depth + 0.5 * path_step, path_step)
        d = np.clip(d, 0.0, self.target_depth)
        return d, np.interp(d, p.depths, p.path)
