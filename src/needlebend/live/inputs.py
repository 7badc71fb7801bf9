"""The non-image inputs of the live service: insertion depth and base force/torque.

:class:`Inputs` applies decoded TRANSFORM / STRING / NDARRAY messages as they
arrive (the link's reader thread) and answers :meth:`Inputs.depth_at` for a
frame (the processing thread); a lock guards the little state it keeps.

Pairing a frame with a depth
----------------------------
When the IGTL timestamps can be trusted, the depth at the frame's timestamp is
interpolated from the depth messages' timestamps. They cannot be trusted when
they are 0 (the reference library's default unless the sender sets them),
go backwards, or are more than :data:`CLOCK_TOLERANCE_S` from this computer's
clock at arrival: the frame then gets the latest depth received before it
(by arrival). The rule in force is logged once, and again when it changes.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque

import numpy as np

from .config import LiveConfig
from .steering import BevelState

__all__ = ["CLOCK_TOLERANCE_S", "Inputs", "parse_depth_text"]

log = logging.getLogger(__name__)

#: An IGTL timestamp further than this from the receiving computer's clock (s) is not used for pairing.
CLOCK_TOLERANCE_S = 300.0


def parse_depth_text(text: str) -> float:
    """A depth STRING in mm ("52.3", "52.3 mm") or m ("0.0523 m") → m."""
    t = text.strip().lower()
    scale = 1e-3
    if t.endswith("mm"):
        t = t[:-2]
    elif t.endswith("m"):
        t, scale = t[:-1], 1.0
    value = float(t)
    if not math.isfinite(value):
        raise ValueError("depth not finite")
    return value * scale


class Inputs:
    """Depth history and the latest force/torque sample.

    Parameters
    ----------
    config : LiveConfig
    """

    def __init__(self, config: LiveConfig):
        self.config = config
        self._lock = threading.Lock()
        self._depths: deque = deque(maxlen=64)  # (igtl_timestamp, depth_m, arrival perf_counter, timestamp ok)
        self._force: tuple | None = None  # (igtl_timestamp, F_R, M_R)
        self._last_ts: dict[str, float] = {}  # newest timestamp per stream ("depth", "frame")
        self.ignored = 0
        self.rule: str | None = None  # "timestamp" or "arrival", once a frame has been paired
        self.bevel = BevelState()  # the bevel's rotation state (live.steering), from the ``bevel`` device

    def _stamp_ok(self, stream: str, ts: float) -> tuple[bool, str]:
        """Whether a message's timestamp can be used for pairing, and if not why."""
        prev = self._last_ts.get(stream)
        self._last_ts[stream] = ts if prev is None else max(prev, ts)
        if ts <= 0:
            return False, "IGTL timestamps are 0"
        if prev is not None and ts < prev:
            return False, "IGTL timestamps go backwards"
        off = ts - time.time()
        if abs(off) > CLOCK_TOLERANCE_S:
            return False, f"IGTL timestamps are {off:+.0f} s from this computer's clock"
        return True, ""

    def frame_stamp(self, ts: float) -> tuple[bool, str]:
        """Check a frame's timestamp on arrival (reader thread); pass the result to :meth:`depth_at`."""
        with self._lock:
            return self._stamp_ok("frame", ts)

    def apply(self, msg, mtype: str, dev: str, ts: float, t_arrival: float | None = None) -> str:
        """Apply a decoded non-image message; returns its payload as text.

        ``t_arrival`` is the :func:`time.perf_counter` time it was received (default now).

        Raises
        ------
        ValueError, IndexError, TypeError
            A depth or force message whose content is not usable.
        """
        d, cfg = self.config.devices, self.config
        if mtype == "TRANSFORM":
            m = np.asarray(msg.matrix, dtype=float)
            payload = " ".join(f"{v:.9g}" for v in m.ravel())
            if dev == d.depth_transform:
                if not np.isfinite(m).all():
                    raise ValueError("transform not finite")
                ax = np.asarray(cfg.depth_axis, float)
                depth = float(np.dot(m[:3, 3] - np.asarray(cfg.depth_origin_mm, float), ax / np.linalg.norm(ax))) * 1e-3
                self._add_depth(ts, depth, t_arrival)
            elif dev == d.bevel:
                self.bevel.apply_transform(m, cfg.depth_axis, self.latest_depth)
            else:
                self.ignored += 1
            return payload
        if mtype == "STRING":
            text = msg.string
            if dev == d.depth_value:
                self._add_depth(ts, parse_depth_text(text), t_arrival)
            elif dev == d.force:
                self._set_force(ts, np.array([float(v) for v in text.replace(",", " ").split()]))
            elif dev == d.bevel:
                self.bevel.apply_text(text, self.latest_depth)
            else:
                self.ignored += 1
            return text
        if mtype == "NDARRAY":
            arr = np.asarray(msg.array, dtype=float).ravel()
            if dev == d.depth_value:
                if arr.size < 1 or not math.isfinite(arr[0]):
                    raise ValueError("depth array empty or not finite")
                self._add_depth(ts, float(arr[0]) * 1e-3, t_arrival)
            elif dev == d.force:
                self._set_force(ts, arr)
            else:
                self.ignored += 1
            return " ".join(f"{v:.9g}" for v in arr)
        self.ignored += 1
        return mtype

    def _add_depth(self, ts: float, depth: float, t_arrival: float | None) -> None:
        t = time.perf_counter() if t_arrival is None else t_arrival
        with self._lock:
            ok, why = self._stamp_ok("depth", ts)
            self._depths.append((ts, depth, t, ok, why))

    def _set_force(self, ts: float, arr: np.ndarray) -> None:
        i, j = self.config.force_index, self.config.moment_index
        if arr.size <= max(i, j) or not np.isfinite(arr[[i, j]]).all():
            raise ValueError(f"force/torque needs finite entries {i} and {j} (got {arr.size} values)")
        with self._lock:
            self._force = (ts, float(arr[i]), float(arr[j]))

    @property
    def latest_depth(self) -> float:
        """The latest depth received, m (NaN before any): where a bevel flip is made."""
        with self._lock:
            return float(self._depths[-1][1]) if self._depths else math.nan

    @property
    def force(self) -> tuple[float, float] | None:
        """The latest (F_R, M_R), N and N·m, or None."""
        with self._lock:
            f = self._force
        return None if f is None else (f[1], f[2])

    def depth_at(self, ts: float, t_arrival: float, stamp: tuple[bool, str] = (True, "")) -> float:
        """The insertion depth for a frame, m (NaN before any depth; module docstring for the rule).

        Parameters
        ----------
        ts : float
            The frame's IGTL timestamp, s.
        t_arrival : float
            When it was received (:func:`time.perf_counter`).
        stamp : (bool, str)
            :meth:`frame_stamp` of the frame.
        """
        with self._lock:
            hist = list(self._depths)
        if not hist:
            return math.nan
        bad = [h[4] for h in hist if not h[3]]
        why = (stamp[1] or "the frame's IGTL timestamp is not usable") if not stamp[0] else (bad[-1] if bad else "")
        self._say_rule("arrival" if why else "timestamp", why)
        if why:
            before = [h for h in hist if h[2] <= t_arrival]
            return float(before[-1][1]) if before else math.nan
        t = np.array([h[0] for h in hist])
        v = np.array([h[1] for h in hist])
        if ts <= t[0] or ts >= t[-1] or len(hist) == 1:
            return float(v[np.argmin(np.abs(t - ts))])
        order = np.argsort(t, kind="stable")
        return float(np.interp(ts, t[order], v[order]))

    def _say_rule(self, rule: str, why: str) -> None:
        if rule == self.rule:
            return
        self.rule = rule
        if rule == "arrival":
            log.warning("depth pairing: each frame gets the latest depth received before it (%s)", why)
        else:
            log.info("depth pairing: depth interpolated at each frame's IGTL timestamp")
