r"""The guidance core: one frame, its matrix and depth in; the estimate and the messages to publish out.

No threads, no sockets: :class:`GuidanceCore` is driven by the live service
(:mod:`needlebend.live.service`) and can be driven directly (tests, offline
runs). Per frame, in this order:

1. :meth:`GuidanceCore.process_frame` tracks the needle's cross-section,
   predicts the tip and the path from the current identification and returns
   a :class:`FrameResult` holding the status and the messages to publish;
2. the caller publishes ``result.messages``;
3. :meth:`GuidanceCore.learn` adds the frame's observation and refits when
   due, so a refit never delays the frame that triggered it.

Where an estimate turns into messages: :meth:`GuidanceCore.status` (the
``key=value`` status) and :meth:`GuidanceCore.messages` (TRANSFORM, POINT,
POLYDATA and STRING); extend those two to publish more.

Geometry (module :mod:`needlebend.live.service` explains the set-up): the
tracked centre ``(x, y)`` in pixels is mapped to RAS by the IMAGE's matrix
``M``; depths other than the image plane's are placed along the image normal
``n = M[:3, 2]`` times ``insertion_sign``:
``P(d') = M (axis + v(d')/s, ...) + (d' - d_plane) n``.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pyigtl

from ..imaging.transverse import Tracker
from ..model.identification import Identification, identify, identify_fixed_plane, reachable_deflection
from ..model.path_fit import identify_path
from ..model.path_memory import PathMemoryModel
from .steering import SteeringPlan
from .config import LiveConfig

__all__ = ["FrameResult", "GuidanceCore"]

log = logging.getLogger(__name__)

_PLANE_TOL = 1e-6  # m: a fixed probe's frame counts as at the plane from probe_depth - this
_MOTION_FRAMES = 5  # found frames whose median position is compared for the start's motion
_MOTION_REFERENCE_DEPTH = 2e-3  # m: the reference positions are those of the first 2 mm of insertion


@dataclass
class _Estimate:
    """The current published estimate (mutable, owned by the core)."""

    fit: Identification | None = None
    fit_depth: float = -math.inf
    tip_ras_mm: np.ndarray | None = None
    tip_deflection: float = math.nan
    path_ras_mm: np.ndarray | None = None
    depth: float = math.nan
    final_interval: tuple | None = None  # (low, high) tip deflection at final_depth, m
    planned_ras_mm: np.ndarray | None = None  # the path with the planned flips (with a target)


@dataclass(frozen=True)
class FrameResult:
    """What one frame gave (:meth:`GuidanceCore.process_frame`).

    Attributes
    ----------
    timestamp : float
        The frame's IGTL timestamp, s (the published messages carry it).
    depth : float
        Insertion depth paired with the frame, m (NaN when none).
    found : bool
        The needle was tracked with enough confidence.
    held : bool
        The estimate was not updated by this frame (``reason`` says why).
    waiting : bool
        Fixed probe: the tip has not reached the plane yet.
    confidence : float
        Tracker confidence in [0, 1].
    tracked_deflection : float
        Deflection read from the frame, m (NaN when not found).
    tracked_px : (float, float)
        Tracked centre of the cross-section, pixels (column, row); NaN when
        the tracker found nothing (also set when found below ``min_confidence``).
    reason : str
        Why the frame was held ("" when it was not).
    status : dict
        The published status, ``key: value``.
    messages : tuple
        The pyigtl messages to publish, in order.
    """

    timestamp: float
    depth: float
    found: bool
    held: bool
    waiting: bool
    confidence: float
    tracked_deflection: float
    reason: str
    tracked_px: tuple = (math.nan, math.nan)
    status: dict = field(default_factory=dict)
    messages: tuple = ()


class GuidanceCore:
    """Tracking, identification and prediction for one insertion (module docstring).

    Parameters
    ----------
    config : LiveConfig
    """

    def __init__(self, config: LiveConfig):
        self.config = config
        self.stats = {"frames_processed": 0, "frames_held": 0, "frames_waiting": 0, "refits": 0, "refit_failures": 0}
        self.n_frames = 0
        self.reset()

    def reset(self) -> None:
        """Forget the estimate, the observations and the tracker (a new insertion); the counters go on."""
        config = self.config
        self._est = _Estimate()
        self._axis_px = None if config.axis_px is None else np.asarray(config.axis_px, dtype=float)
        self._tracker: Tracker | None = None
        self._confirmed = False  # the tracker has confidently found the needle at least once
        self._bins: dict[int, list] = {}
        # an automatic start (follow mode, no axis_px) is confirmed by motion (module docstring)
        self.start = "given" if config.axis_px is not None or config.probe == "fixed" else "unconfirmed"
        self._start_depth = math.nan
        self._first_k: list[float] = []  # first found positions along the bend axis, px
        self._recent_k: deque = deque(maxlen=_MOTION_FRAMES)
        self._waiting_obs: list[tuple[float, float]] = []  # observations held until the start is confirmed
        self._history: deque = deque(maxlen=2000)  # (depth, position along the bend axis px) of found frames
        self._fits: deque = deque(maxlen=200)  # (depth, fit) of the refits
        self._still_fit = None  # while the tracked point looks still: the fit from before, and no learning
        self._bevel = (1, (), "")  # (side, flips made m, reason it cannot be used): live.steering.BevelState
        self.steering = None if config.target_depth is None else SteeringPlan(
            config.model.needle, config.tip_load, config.target_depth, config.target_offset, config.flip_spacing)

    @property
    def observations(self) -> list[tuple[float, float]]:
        """The binned (depth, deflection) observations used by the fit, m.

        With a fixed probe: (insertion depth, shaft offset at the plane).
        """
        keys = sorted(self._bins)[-self.config.max_observations:]
        return [(self._bins[k][0] / self._bins[k][2], self._bins[k][1] / self._bins[k][2]) for k in keys]

    @property
    def identification(self) -> Identification | None:
        """The latest identification, or None."""
        return self._est.fit

    # ------------------------------------------------------------ one frame
    def process_frame(self, image: np.ndarray, matrix_mm: np.ndarray, depth: float, timestamp: float,
                      force: tuple[float, float] | None = None, extra_status: dict | None = None,
                      bevel: tuple | None = None) -> FrameResult:
        """Track one frame and build what to publish (the observation waits for :meth:`learn`).

        Parameters
        ----------
        image : (rows, cols) or (1, rows, cols) array
            The frame's pixels.
        matrix_mm : (4, 4) array
            IJK-to-RAS matrix, mm.
        depth : float
            Insertion depth at the frame, m (NaN: none known; the frame is held).
        timestamp : float
            IGTL timestamp carried by the published messages, s.
        force : (F_R, M_R), optional
            Latest base force (N) and moment (N·m) for the virtual sensor (Lehmann et al.).
        extra_status : dict, optional
            More ``key: value`` pairs for the status (e.g. the service's counters).
        bevel : (side, flips, reason), optional
            The bevel's state (:meth:`needlebend.live.steering.BevelState.snapshot`):
            side ±1, flips made (m) and, when the roll is neither 0° nor 180°,
            why frames are held.
        """
        if bevel is not None:
            self._bevel = bevel
        cfg, est = self.config, self._est
        self.n_frames += 1
        reason, waiting = "", False
        defl_meas, conf, found, pos = math.nan, 0.0, False, None
        M = np.asarray(matrix_mm, dtype=float)
        img = np.asarray(image)
        frame = img if img.ndim == 2 else (img.reshape(img.shape[-2:]) if img.ndim == 3 and img.shape[0] == 1 else None)
        sx, sy = (float(np.linalg.norm(M[:3, c])) * 1e-3 for c in (0, 1))
        if frame is None:
            reason = "image is not one 2-D frame"
        elif not np.isfinite(M).all() or not (0 < sx <= 0.01 and 0 < sy <= 0.01):
            reason = "image spacing must be in (0, 10] mm"
        elif not math.isfinite(depth):
            reason = "no insertion depth received yet"
        elif not -cfg.depth_margin <= depth <= cfg.model.needle.length:
            reason = (f"depth {depth * 1e3:.1f} mm is implausible: outside [{-cfg.depth_margin * 1e3:g}, "
                      f"{cfg.model.needle.length * 1e3:g}] mm (the needle length)")
        elif self._bevel[2]:  # a roll neither 0° nor 180°: not modelled
            reason = self._bevel[2]
        elif cfg.probe == "fixed" and depth < cfg.probe_depth - _PLANE_TOL:
            waiting = True
            reason = (f"waiting for the tip to reach the probe plane at {cfg.probe_depth * 1e3:.1f} mm "
                      f"(depth {depth * 1e3:.1f} mm)")
        else:
            try:
                pos, conf = self._track(frame, (sx, sy))
            except ValueError as exc:
                pos, reason = None, f"tracker: {exc}"
            if pos is not None and conf >= cfg.min_confidence and self.start == "unconfirmed":
                conf, reason = self._check_motion(pos, depth, conf, (sx, sy))
            elif pos is not None and conf >= cfg.min_confidence and cfg.probe == "follow":
                conf, reason = self._check_still(pos, depth, conf, (sx, sy))
            if pos is not None and conf >= cfg.min_confidence:
                found = True
                if self._axis_px is None:
                    self._axis_px = pos.copy()
                k = 0 if cfg.bend_axis == "x" else 1
                defl_meas = cfg.bend_sign * (pos[k] - self._axis_px[k]) * (sx, sy)[k]
            elif not reason:
                reason = f"no needle found (confidence {conf:.2f})"
        if found:
            est.depth = depth
            est.tip_deflection, est.tip_ras_mm, est.path_ras_mm = self._predict(M, (sx, sy), depth, defl_meas)
        elif waiting:
            self.stats["frames_waiting"] += 1
        else:
            self.stats["frames_held"] += 1
        self.stats["frames_processed"] += 1
        px = (math.nan, math.nan) if pos is None else (float(pos[0]), float(pos[1]))
        return self._result(timestamp, depth, found, waiting, conf, defl_meas, reason, force, extra_status, px)

    def held_frame(self, timestamp: float, reason: str, extra_status: dict | None = None) -> FrameResult:
        """The answer to a frame that could not be used at all (e.g. undecodable): the estimate held."""
        self.n_frames += 1
        self.stats["frames_held"] += 1
        self.stats["frames_processed"] += 1
        return self._result(timestamp, math.nan, False, False, 0.0, math.nan, reason, None, extra_status)

    def learn(self, result: FrameResult) -> None:
        """Add the frame's observation and refit when due (after its publication).

        While an automatic start is not yet confirmed by motion the
        observations wait; they are used once it is.
        """
        if not result.found or self._still_fit is not None:  # nothing learnt from a point that looks still
            return
        if self.start == "unconfirmed":
            self._waiting_obs.append((result.depth, result.tracked_deflection))
            return
        for d, v in self._waiting_obs:
            self._observe(d, v, refit=False)
        self._waiting_obs = []
        refits = self.stats["refits"]
        if self.config.probe == "fixed":
            self._observe_fixed(result.depth, result.tracked_deflection)
        else:
            self._observe(result.depth, result.tracked_deflection)
        if self.steering is not None and self.stats["refits"] > refits:  # replan after every refit
            plane = self.config.probe_depth if self.config.probe == "fixed" else None
            self.steering.update(self.observations, result.depth, self._bevel[1], plane_depth=plane)

    def step(self, image, matrix_mm, depth: float, timestamp: float, **kw) -> FrameResult:
        """:meth:`process_frame` then :meth:`learn` (for callers that do not publish in between)."""
        result = self.process_frame(image, matrix_mm, depth, timestamp, **kw)
        self.learn(result)
        return result

    def frame_row(self, result: FrameResult, latency: float) -> dict:
        """The recording's ``frames.csv`` row of a processed frame."""
        est = self._est
        tip = est.tip_ras_mm if est.tip_ras_mm is not None else (math.nan,) * 3
        fit = est.fit
        return {
            "frame": self.n_frames, "igtl_timestamp_s": f"{result.timestamp:.6f}", "depth_m": result.depth,
            "tracked_deflection_m": result.tracked_deflection, "confidence": result.confidence,
            "found": int(result.found), "held": int(result.held), "predicted_tip_deflection_m": est.tip_deflection,
            "tip_r_mm": tip[0], "tip_a_mm": tip[1], "tip_s_mm": tip[2], "observations": len(self._bins),
            "residual_rms_m": fit.residual_rms if fit is not None else "", "latency_s": f"{latency:.6f}",
            "reason": result.reason,
        }

    # ------------------------------------------------------------ tracking and prediction
    def _track(self, frame: np.ndarray, spacing) -> tuple[np.ndarray | None, float]:
        """Track one frame with the streaming tracker: (centre px (x, y), confidence).

        One :class:`~needlebend.imaging.transverse.Tracker` serves every frame,
        so its reference, template, jump gate and missed-frame state carry
        over as in the batch :func:`~needlebend.imaging.transverse.track`. It
        is started anew when the frame size or spacing changes, and, until the
        needle has been confidently found once (and no ``start_px`` is given),
        after every frame without it (e.g. a fixed probe before the crossing):
        the next frame is searched whole again.
        """
        cfg, tr = self.config, self._tracker
        if tr is not None and (tr.shape != frame.shape or not np.allclose(tr.spacing, spacing)):
            log.info("frame size or spacing changed: the tracker starts again")
            tr = None
        if tr is None:
            tr = self._tracker = Tracker(spacing, cfg.needle_radius, start_px=cfg.start_px, settings=cfg.tracker)
        p = tr.update(frame)
        confident = p.found and p.confidence >= cfg.min_confidence
        if confident:
            self._confirmed = True
        elif not self._confirmed and cfg.start_px is None:
            self._tracker = None  # never seen the needle yet: search the next frame whole again
        return (np.array([p.x_px, p.y_px]) if p.found else None), p.confidence

    def _predict(self, M: np.ndarray, spacing, depth: float, defl_meas: float):
        """(tip deflection m, tip RAS mm, path RAS mm or None) from the current fit."""
        cfg, est = self.config, self._est
        k = 0 if cfg.bend_axis == "x" else 1
        fit = est.fit
        if fit is not None:
            grid = np.arange(0.0, cfg.final_depth + 0.5 * cfg.path_step, cfg.path_step)
            grid = np.unique(np.clip(np.append(grid, depth), 0.0, cfg.model.needle.length))
            path = fit.tip_path(grid)
            tip = float(np.interp(depth, grid, path))
        else:
            grid, path, tip = None, None, defl_meas
        normal = M[:3, 2]
        if np.linalg.norm(normal) < 1e-12:
            normal = np.cross(M[:3, 0], M[:3, 1])
        normal = cfg.insertion_sign * normal / np.linalg.norm(normal)
        plane = depth if cfg.probe == "follow" else cfg.probe_depth  # depth of the image plane

        def ras(v, d):  # (n,) deflections at (n,) depths -> (n, 3) RAS mm
            px = np.tile(self._axis_px.astype(float), (len(v), 1))
            px[:, k] += cfg.bend_sign * np.asarray(v, dtype=float) / spacing[k]
            return px @ M[:3, :2].T + M[:3, 3] + np.outer(np.asarray(d, dtype=float) - plane, 1e3 * normal)

        tip_ras = ras([tip], [depth])[0]
        path_ras = None if grid is None else ras(path, grid)
        planned = None if self.steering is None else self.steering.path(cfg.path_step)
        est.planned_ras_mm = None if planned is None else ras(planned[1], planned[0])
        return tip, tip_ras, path_ras

    # ------------------------------------------------------------ identification
    def _add_bin(self, depth: float, value: float) -> None:
        b = int(depth // self.config.observation_bin)
        acc = self._bins.setdefault(b, [0.0, 0.0, 0])
        acc[0] += depth
        acc[1] += value
        acc[2] += 1

    def _check_motion(self, pos, depth: float, conf: float, spacing) -> tuple[float, str]:
        """An automatic start is the needle only if it moves as a needle going in does.

        The needle bends as it goes in, so its cross-section moves along the
        bend direction; a static echo (a calcification, a reverberation of the
        probe) does not. The start is confirmed once the median of the last
        :data:`_MOTION_FRAMES` found positions has moved ``start_motion``
        (bend direction, bend sign) from the median of the first ones (at
        most as many, within :data:`_MOTION_REFERENCE_DEPTH` of the first). Until
        then, once the depth has advanced ``static_depth`` beyond the first
        frame, the confidence falls linearly to 0 over another half of it.
        Returns the confidence and the reason ("" when none).
        """
        cfg = self.config
        k = 0 if cfg.bend_axis == "x" else 1
        if not self._first_k:
            self._start_depth = depth
        if len(self._first_k) < _MOTION_FRAMES and depth - self._start_depth <= _MOTION_REFERENCE_DEPTH:
            self._first_k.append(float(pos[k]))
        self._recent_k.append(float(pos[k]))
        moved = cfg.bend_sign * (np.median(self._recent_k) - np.median(self._first_k)) * spacing[k]
        if moved >= cfg.start_motion:
            self.start = "confirmed"
            log.info("start confirmed: the tracked point moved %.2f mm along the bend direction", moved * 1e3)
            return conf, ""
        advance = depth - self._start_depth
        excess = advance - cfg.static_depth
        if excess <= 0:
            return conf, ""
        conf *= max(0.0, 1.0 - excess / (0.5 * cfg.static_depth))
        reason = (f"the tracked point has not moved over {advance * 1e3:.0f} mm of insertion: a static echo, not "
                  "the needle? Give its unbent position (axis_px, --axis-px)")
        return conf, reason

    def _check_still(self, pos, depth: float, conf: float, spacing) -> tuple[float, str]:
        """Follow mode, once the start is known: a tracked point that stays still while the fit says the tip
        moves is not the needle (the tracker slid onto a static echo).

        Over the last ``static_depth`` of insertion the fit in force at its
        start (not the latest one, which has learnt from the still frames)
        predicts the tip to move ``p``; the tracked point moved ``o`` (medians of the first and last
        :data:`_MOTION_FRAMES` positions of that stretch). When ``p`` is at
        least 4 ``start_motion`` and ``o < p / 4``, the confidence is scaled by
        ``4 o / p`` (0 for a point that does not move at all). Returns the
        confidence and the reason ("" when none).
        """
        cfg = self.config
        k = 0 if cfg.bend_axis == "x" else 1
        self._history.append((depth, float(pos[k])))
        fit = self._still_fit or next((f for d, f in reversed(self._fits) if d <= depth - cfg.static_depth), None)
        if fit is None:
            return conf, ""
        window = []
        for d, x in reversed(self._history):
            window.append(x)
            if d <= depth - cfg.static_depth:
                break
        else:
            return conf, ""  # the history does not reach back that far yet
        predicted = abs(float(fit.tip_path(depth)) - float(fit.tip_path(max(depth - cfg.static_depth, 0.0))))
        if predicted < 4 * cfg.start_motion:
            self._still_fit = None
            return conf, ""
        n = min(_MOTION_FRAMES, max(1, len(window) // 2))
        observed = abs(np.median(window[:n]) - np.median(window[-n:])) * spacing[k]
        if observed >= 0.25 * predicted:
            self._still_fit = None
            return conf, ""
        self._still_fit = fit
        conf *= observed / (0.25 * predicted)
        reason = (f"the tracked point moved {observed * 1e3:.2f} mm over the last {cfg.static_depth * 1e3:.0f} mm of "
                  f"insertion while the fit expects {predicted * 1e3:.2f} mm: a static echo, not the needle?")
        return conf, reason

    def _observe(self, depth: float, defl: float, refit: bool = True) -> None:
        """Add an observation and refit when due (and ``refit``)."""
        cfg, est = self.config, self._est
        if depth < cfg.min_observation_depth or depth > cfg.model.needle.length:
            return
        q = cfg.tip_load
        reach = reachable_deflection(cfg.model, q, depth)
        if not 0 < math.copysign(1, q) * defl < 0.98 * abs(reach):
            return  # not reachable by any k0 >= 0 (noise at shallow depth): not an observation
        self._add_bin(depth, defl)
        if not refit or (est.fit is not None and depth - est.fit_depth < cfg.refit_step):
            return
        obs = self.observations
        try:
            est.fit = identify(cfg.model, q, obs, k1=cfg.k1 if cfg.k1 is not None or len(obs) > 1 else None)
            est.fit_depth = depth
            self._fits.append((depth, est.fit))
            self.stats["refits"] += 1
            self._update_interval()
        except ValueError as exc:
            self.stats["refit_failures"] += 1
            log.warning("identification failed: %s", exc)

    def _observe_fixed(self, depth: float, offset: float) -> None:
        """Fixed probe: add a shaft observation (insertion depth, offset at the plane) and refit when due.

        With ``fixed_model="path-memory"`` every fit is :func:`identify_path` of
        the path-memory model on all binned offsets (its shaft stays where the
        tip crossed the plane). With ``"lumped"`` the first fit comes from the
        crossing frame, a tip observation at the plane (:func:`identify`);
        later ones from all binned shaft offsets (:func:`identify_fixed_plane`),
        warm-started from the previous fit.
        """
        cfg, est = self.config, self._est
        plane, q = cfg.probe_depth, cfg.tip_load
        if depth > cfg.model.needle.length:
            return
        depth = max(depth, plane)
        self._add_bin(depth, offset)
        try:
            if cfg.fixed_model == "path-memory":  # the shaft stays on the cut path: every offset is the crossing's
                if est.fit is not None and depth - est.fit_depth < cfg.refit_step:
                    return
                est.fit = identify_path(PathMemoryModel(cfg.model.needle), q, self.observations, plane_depth=plane)
            elif est.fit is None:
                reach = reachable_deflection(cfg.model, q, plane)
                if not 0 < math.copysign(1, q) * offset < 0.98 * abs(reach):
                    return  # the crossing is a tip observation; one out of reach cannot start the fit
                est.fit = identify(cfg.model, q, [(plane, offset)], k1=cfg.k1)
            else:
                if depth - est.fit_depth < cfg.refit_step:
                    return
                obs = self.observations
                if len(obs) < 2:
                    return
                prev = est.fit
                start = (prev.k0, prev.k1) if prev.from_fixed_plane else None
                est.fit = identify_fixed_plane(cfg.model, q, plane, obs, k1=cfg.k1, start=start)
            est.fit_depth = depth
            self.stats["refits"] += 1
            self._update_interval()
        except ValueError as exc:
            self.stats["refit_failures"] += 1
            log.warning("identification failed: %s", exc)

    def _update_interval(self) -> None:
        """The 95 % interval of the final tip from the current fit, when a deflection SD is configured."""
        cfg, est = self.config, self._est
        est.final_interval = None
        if cfg.deflection_sd is None or est.fit.from_fixed_plane:
            return
        lo, hi = est.fit.tip_path_interval(cfg.final_depth, cfg.deflection_sd)
        est.final_interval = (float(lo), float(hi))

    # ------------------------------------------------------------ estimate -> messages
    def _result(self, ts, depth, found, waiting, conf, defl, reason, force, extra_status,
                px=(math.nan, math.nan)) -> FrameResult:
        held = not found
        vs = self._virtual_sensor(force)
        status = self.status(held=held, reason=reason, confidence=conf, waiting=waiting, virtual_sensor=vs)
        if extra_status:
            status.update(extra_status)
        return FrameResult(timestamp=ts, depth=depth, found=found, held=held, waiting=waiting, confidence=conf,
                           tracked_deflection=defl, reason=reason, tracked_px=px, status=status,
                           messages=tuple(self.messages(status, ts, virtual_sensor=vs)))

    def status(self, *, held: bool, reason: str, confidence: float, waiting: bool = False,
               virtual_sensor: float | None = None) -> dict:
        """The status published with every frame: what the estimate rests on."""
        cfg, est = self.config, self._est
        fit = est.fit
        status = {
            "held": int(held),
            "observations": len(self._bins),
            "depth_mm": round(float(est.depth) * 1e3, 3) if math.isfinite(est.depth) else "nan",
            "tip_deflection_mm": round(float(est.tip_deflection) * 1e3, 4) if math.isfinite(est.tip_deflection) else "nan",
            "confidence": round(float(confidence), 3),
            "residual_mm": round(float(fit.residual_rms) * 1e3, 4) if fit is not None else "nan",
            "k0": f"{fit.k0:.6g}" if fit is not None else "nan",
            "k1": f"{fit.k1:.6g}" if fit is not None else "nan",
            "basis": "model" if fit is not None else ("measured" if est.tip_ras_mm is not None else "none"),
        }
        if est.final_interval is not None:
            status["final_depth_mm"] = round(cfg.final_depth * 1e3, 3)
            status["final_tip_mm"] = round(float(fit.tip_path(cfg.final_depth)) * 1e3, 4)
            status["final_low_mm"], status["final_high_mm"] = (
                round(v * 1e3, 4) if math.isfinite(v) else "nan" for v in est.final_interval
            )
        if cfg.probe == "follow":
            status["start"] = self.start
        if cfg.probe == "fixed":
            status["probe_depth_mm"] = round(cfg.probe_depth * 1e3, 3)
            status["waiting"] = int(waiting)
        if self.steering is not None:
            status.update(self.steering.status())
            status["bevel_deg"] = 0 if self._bevel[0] == 1 else 180
            status["flips_made_mm"] = ",".join(f"{v * 1e3:.2f}" for v in self._bevel[1]) or "none"
        if reason:
            status["reason"] = reason.replace(";", ",")
        if virtual_sensor is not None:
            status["virtual_sensor_mm"] = round(virtual_sensor * 1e3, 4)
        return status

    def messages(self, status: dict, ts: float, virtual_sensor: float | None = None) -> list:
        """The messages published for a frame: tip TRANSFORM and POINT, path POLYDATA, virtual sensor, status."""
        est, d = self._est, self.config.devices
        msgs = []
        if est.tip_ras_mm is not None:
            m = np.eye(4)
            m[:3, 3] = est.tip_ras_mm
            msgs.append(pyigtl.TransformMessage(m, timestamp=ts, device_name=d.tip_transform))
            msgs.append(pyigtl.PointMessage(positions=est.tip_ras_mm, names="predicted tip", timestamp=ts,
                                            device_name=d.tip_point))
        if est.path_ras_mm is not None and len(est.path_ras_mm) > 1:
            n = len(est.path_ras_mm)
            lines = np.concatenate([[n], np.arange(n)]).astype(np.uint32)
            msgs.append(pyigtl.PolyDataMessage(points=est.path_ras_mm.astype(np.float32), lines=lines, timestamp=ts,
                                               device_name=d.path))
        if est.planned_ras_mm is not None and len(est.planned_ras_mm) > 1:
            n = len(est.planned_ras_mm)
            lines = np.concatenate([[n], np.arange(n)]).astype(np.uint32)
            msgs.append(pyigtl.PolyDataMessage(points=est.planned_ras_mm.astype(np.float32), lines=lines, timestamp=ts,
                                               device_name=d.planned_path))
        if virtual_sensor is not None:
            msgs.append(pyigtl.StringMessage(f"{virtual_sensor * 1e3:.4f}", timestamp=ts, device_name=d.virtual_sensor))
        text = "; ".join(f"{k}={v}" for k, v in status.items())
        msgs.append(pyigtl.StringMessage(text, timestamp=ts, device_name=d.status))
        return msgs

    def _virtual_sensor(self, force) -> float | None:
        """Lehmann et al.'s virtual-sensor tip deflection from the latest base force/moment, m."""
        if force is None or not math.isfinite(self._est.depth):
            return None
        from ..sensing.virtual_sensor import estimate_tip_deflection

        nd = self.config.model.needle
        r = estimate_tip_deflection(force[0], force[1], self._est.depth, model=1, needle_length=nd.length,
                                    flexural_rigidity=nd.flexural_rigidity, sensor_offset=self.config.sensor_offset)
        return float(np.asarray(r.tip_deflection))
