"""The non-image inputs of the live service: insertion depth and base force/torque.

:class:`Inputs` applies decoded TRANSFORM / STRING / NDARRAY messages as they
arrive (the link's reader thread) and answers :meth:`Inputs.depth_at` for a
frame (the processing thread); a lock guards the little state it keeps.
"""

from __future__ import annotations

import math
import threading
from collections import deque

import numpy as np

from .config import LiveConfig

__all__ = ["Inputs", "parse_depth_text"]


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
        self._depths: deque = deque(maxlen=64)  # (igtl_timestamp, depth_m)
        self._force: tuple | None = None  # (igtl_timestamp, F_R, M_R)
        self.ignored = 0

    def apply(self, msg, mtype: str, dev: str, ts: float) -> str:
        """Apply a decoded non-image message; returns its payload as text.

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
                self._add_depth(ts, depth)
            else:
                self.ignored += 1
            return payload
        if mtype == "STRING":
            text = msg.string
            if dev == d.depth_value:
                self._add_depth(ts, parse_depth_text(text))
            elif dev == d.force:
                self._set_force(ts, np.array([float(v) for v in text.replace(",", " ").split()]))
            else:
                self.ignored += 1
            return text
        if mtype == "NDARRAY":
            arr = np.asarray(msg.array, dtype=float).ravel()
            if dev == d.depth_value:
                if arr.size < 1 or not math.isfinite(arr[0]):
                    raise ValueError("depth array empty or not finite")
                self._add_depth(ts, float(arr[0]) * 1e-3)
            elif dev == d.force:
                self._set_force(ts, arr)
            else:
                self.ignored += 1
            return " ".join(f"{v:.9g}" for v in arr)
        self.ignored += 1
        return mtype

    def _add_depth(self, ts: float, depth: float) -> None:
        with self._lock:
            self._depths.append((ts, depth))

    def _set_force(self, ts: float, arr: np.ndarray) -> None:
        i, j = self.config.force_index, self.config.moment_index
        if arr.size <= max(i, j) or not np.isfinite(arr[[i, j]]).all():
            raise ValueError(f"force/torque needs finite entries {i} and {j} (got {arr.size} values)")
        with self._lock:
            self._force = (ts, float(arr[i]), float(arr[j]))

    @property
    def force(self) -> tuple[float, float] | None:
        """The latest (F_R, M_R), N and N·m, or None."""
        with self._lock:
            f = self._force
        return None if f is None else (f[1], f[2])

    def depth_at(self, ts: float) -> float:
        """The insertion depth at IGTL time ``ts``, m (NaN before any depth)."""
        with self._lock:
            hist = list(self._depths)
        if not hist:
            return math.nan
        t = np.array([h[0] for h in hist])
        v = np.array([h[1] for h in hist])
        if ts <= t[0] or ts >= t[-1] or len(hist) == 1:
            return float(v[np.argmin(np.abs(t - ts))])
        order = np.argsort(t, kind="stable")
        return float(np.interp(ts, t[order], v[order]))
