"""What the live service is told: device names and the needle / tissue / image configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import LengthError, _shown, check_in_range
from ..imaging.transverse import TrackerSettings
from ..model.lumped import K1_RANGE, LumpedModel

__all__ = ["DeviceNames", "LiveConfig"]


def _length_error(template: str, **lengths) -> ValueError:
    """A :class:`LengthError` (the CLI says it in mm); a ``got`` that is no number is shown as it is, in m."""
    got = lengths.get("got")
    if isinstance(got, (int, float)) and not isinstance(got, bool):
        return LengthError(template, **lengths)
    rest = {k: v for k, v in lengths.items() if k != "got"}
    return ValueError(LengthError(template.replace("{got}", repr(got).replace("{", "{{").replace("}", "}}")), **rest).say())


@dataclass(frozen=True)
class DeviceNames:
    """OpenIGTLink device names (PLUS conventions: ``<Frame>To<Frame>``, ``Image_Reference``).

    Attributes
    ----------
    image : str
        Incoming IMAGE (PLUS's default image stream name).
    depth_transform : str
        Incoming TRANSFORM of the needle base; its translation along the
        insertion axis is the depth.
    depth_value : str
        Incoming STRING or NDARRAY with the depth, mm (insertion robot).
    force : str
        Incoming NDARRAY (or STRING of numbers) of base force/torque:
        ``Fx Fy Fz Tx Ty Tz`` in N and N·m.
    bevel : str
        Incoming STRING (``flip``, ``0``, ``180``) or TRANSFORM (the needle's
        roll about the insertion axis): the bevel's rotation state.
    tip_transform, tip_point, path, status, virtual_sensor, planned_path : str
        Outgoing (``planned_path``: the path with the planned flips, with a target).
    """

    image: str = "Image_Reference"
    depth_transform: str = "NeedleToReference"
    depth_value: str = "InsertionDepth"
    force: str = "ForceTorque"
    tip_transform: str = "PredTipToReference"
    tip_point: str = "PredictedTip"
    path: str = "PredictedPath"
    status: str = "NeedlebendStatus"
    virtual_sensor: str = "VirtualSensorTip"
    bevel: str = "BevelRotation"
    planned_path: str = "PlannedPath"

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (isinstance(value, str) and 0 < len(value.encode("utf-8")) <= 20 and value.isprintable()):
                raise ValueError(f"{name}: device name must be 1-20 printable bytes, the OpenIGTLink limit (got {value!r})")


@dataclass(frozen=True)
class LiveConfig:
    """What the live service needs to know about the needle, tissue and images.

    Parameters
    ----------
    model : LumpedModel
    tip_load : float
        Q, N (from the thin-sample experiment, Rossa et al. §V-C).
    k1 : float or None
        Known tissue exponent; None fits it too once two observations exist.
    final_depth : float
        Depth the path is predicted to, m.
    needle_radius : float
        Outer radius, m (sets the tracker's ROI).
    devices : DeviceNames
    axis_px : (float, float) or None
        Unbent axis in the image, pixels (column, row); None: the first
        confident position.
    start_px : (float, float) or None
        Where to look for the needle in the first frame; None: search.
    bend_axis : {"x", "y"}
        Image direction of the deflection (columns or rows).
    bend_sign, insertion_sign : {+1, -1}
    depth_axis : (3,) floats
        Unit direction of the insertion in the depth TRANSFORM's frame; the
        depth is ``dot(t - depth_origin_mm, depth_axis) / 1000``.
    depth_origin_mm : (3,) floats
        Translation of the needle base when the tip is at the surface, mm.
    min_observation_depth : float
        Observations shallower than this are not used for identification, m.
    observation_bin : float
        Observations are averaged in depth bins this wide, m.
    max_observations : int
        Newest bins kept for the fit.
    refit_step : float
        Refit after the depth advanced this much since the last fit, m.
    min_confidence : float
        Tracker confidence below which a frame counts as bad.
    path_step : float
        Depth step of the published path, m.
    queue_frames : int
        Frames waiting for processing; older ones are dropped.
    force_index, moment_index : int
        Entries of the force/torque vector used as F_R and M_R (Lehmann et al.).
    sensor_offset : float
        c, m (Lehmann et al.).
    tracker : TrackerSettings
    probe : {"follow", "fixed"}
        The probe follows the tip, or is held at the plane ``probe_depth``.
    probe_depth : float or None
        Depth of a fixed probe's plane below the tissue surface, m (required
        with ``probe="fixed"``; ``axis_px`` is then required too).
    fixed_model : {"path-memory", "lumped"}
        Model fitted to a fixed probe's shaft offsets: the path-memory model
        (:mod:`needlebend.model.path_memory`, the shaft stays where the tip
        crossed the plane; default: 0.07 mm tip error after 60 mm on a
        simulated insertion against 1.25 mm, docs/live.md) or the lumped model.
    target_depth, target_offset : float
        A target (m): after every refit the flips that bring the tip to the
        lateral ``target_offset`` at ``target_depth`` are planned
        (:mod:`needlebend.live.steering`); None: no target.
    flip_spacing : float
        Least distance between flips, m.
    deflection_sd : float or None
        SD of a tracked deflection, m: the status then carries the 95 %
        interval of the tip at ``final_depth`` that it implies
        (:meth:`~needlebend.Identification.tip_path_interval`; fits from
        tip observations only, not the fixed probe's shaft offsets).
    depth_margin : float
        Depths below ``-depth_margin`` or beyond the needle length are
        refused (frame held, with the reason), m.
    start_motion : float
        Follow mode without ``axis_px``: lateral motion (along the bend
        direction, m) of the tracked point from its first position that
        confirms the automatic start as the needle (it bends as it goes in).
    static_depth : float
        Insertion advance (m) after which a start never confirmed by motion
        is taken for a static echo: the confidence then falls to 0 over
        another half of it, and the frames are held with the reason.
    """

    model: LumpedModel
    tip_load: float
    k1: float | None = None
    final_depth: float = 0.140
    needle_radius: float = 0.635e-3
    devices: DeviceNames = DeviceNames()
    axis_px: tuple | None = None
    start_px: tuple | None = None
    bend_axis: str = "x"
    bend_sign: int = 1
    insertion_sign: int = 1
    depth_axis: tuple = (0.0, 0.0, 1.0)
    depth_origin_mm: tuple = (0.0, 0.0, 0.0)
    min_observation_depth: float = 0.010
    observation_bin: float = 1e-3
    max_observations: int = 200
    refit_step: float = 2e-3
    min_confidence: float = 0.35
    path_step: float = 1e-3
    queue_frames: int = 2
    force_index: int = 1
    moment_index: int = 3
    sensor_offset: float = 0.0
    tracker: TrackerSettings = TrackerSettings()
    probe: str = "follow"
    probe_depth: float | None = None
    deflection_sd: float | None = None
    depth_margin: float = 0.005
    start_motion: float = 0.1e-3
    static_depth: float = 0.030
    fixed_model: str = "path-memory"
    target_depth: float | None = None
    target_offset: float = 0.0
    flip_spacing: float = 10e-3

    def __post_init__(self):
        if self.k1 is not None:
            check_in_range("k1", self.k1, *K1_RANGE, closed_low=True)
        if not math.isfinite(self.tip_load) or self.tip_load == 0:
            raise ValueError(f"tip_load must be finite and non-zero (got {_shown(self.tip_load)})")
        self.model.check_tip_load(self.tip_load)  # the model's bound, |Q| <= max_tip_load
        L = self.model.needle.length
        if not 0 < self.final_depth <= L:
            raise _length_error("final_depth must be in (0, {L}] {unit}, the needle length (got {got})", L=L, got=self.final_depth)
        if self.bend_axis not in ("x", "y"):
            raise ValueError(f"bend_axis must be 'x' or 'y' (got {self.bend_axis!r})")
        for name in ("bend_sign", "insertion_sign"):
            if getattr(self, name) not in (1, -1):
                raise ValueError(f"{name} must be +1 or -1 (got {getattr(self, name)!r})")
        if not 1 <= int(self.queue_frames) <= 100:
            raise ValueError(f"queue_frames must be in [1, 100] (got {self.queue_frames})")
        ax = np.asarray(self.depth_axis, dtype=float)
        if ax.shape != (3,) or not np.isfinite(ax).all() or np.linalg.norm(ax) == 0:
            raise ValueError(f"depth_axis must be a non-zero 3-vector (got {self.depth_axis!r})")
        for name in ("observation_bin", "refit_step", "path_step"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 m (got {getattr(self, name)!r})")
        if self.probe not in ("follow", "fixed"):
            raise ValueError(f"probe must be 'follow' or 'fixed' (got {self.probe!r})")
        if self.probe == "fixed":
            pd = self.probe_depth
            if pd is None:
                raise ValueError("probe_depth is required with probe='fixed'")
            if not (isinstance(pd, (int, float)) and 0 < pd < L):
                raise _length_error("probe_depth must be in (0, {L}) {unit} with a fixed probe (got {got})", L=L, got=pd)
            if self.axis_px is None:
                raise ValueError("axis_px is required with probe='fixed' (the unbent needle position in the image): "
                                 "the needle is already bent when it reaches the plane")
            if self.fixed_model not in ("path-memory", "lumped"):
                raise ValueError(f"fixed_model must be 'path-memory' or 'lumped' (got {self.fixed_model!r})")
        elif self.probe_depth is not None:
            raise ValueError(f"probe_depth needs probe='fixed' (got probe={self.probe!r})")
        if self.target_depth is not None and not (isinstance(self.target_depth, (int, float)) and 0 < self.target_depth <= L):
            raise _length_error("target_depth must be in (0, {L}] {unit}, the needle length (got {got})", L=L,
                              got=self.target_depth)
        if not (math.isfinite(self.target_offset) and abs(self.target_offset) <= L):
            raise _length_error("target_offset must be in [-{L}, {L}] {unit} (got {got})", L=L, got=self.target_offset)
        if not (math.isfinite(self.flip_spacing) and 0 <= self.flip_spacing <= L):
            raise _length_error("flip_spacing must be in [0, {L}] {unit} (got {got})", L=L, got=self.flip_spacing)
        sd = self.deflection_sd
        if sd is not None and not (isinstance(sd, (int, float)) and 0 < sd <= 0.01):
            raise _length_error("deflection_sd must be in (0, {hi}] {unit} (got {got})", hi=0.01, got=sd)
        for name, hi in (("depth_margin", L), ("start_motion", 0.01), ("static_depth", L)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v <= hi):
                raise ValueError(f"{name} must be in (0, {hi:g}] m (got {v!r})")
