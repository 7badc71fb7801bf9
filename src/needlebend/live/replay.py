"""Replay: send a recorded session's received messages to a peer again."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pyigtl

from ..imaging.io import read_plus_metafile
from .link import Link, LinkSpec
from .recording import read_session
from .wire import NdArrayMessage

__all__ = ["replay_session"]


def _message_from_row(row: dict, folder: Path):
    """The pyigtl message for one recorded 'in' row, or None (skipped rows)."""
    t, dev = row["type"], row["device"]
    ts = float(row["igtl_timestamp_s"])
    p = row["payload"]
    if t == "IMAGE":
        if not p.startswith("images/") or not (folder / p).exists():
            return None
        seq = read_plus_metafile(folder / p)
        m = np.asarray(seq.transforms_mm["ImageToReference"][0], dtype=float)
        img = pyigtl.ImageMessage(np.asarray(seq.frames), ijk_to_world_matrix=m, world_coordinate_system="ras",
                                  timestamp=ts, device_name=dev)
        return img
    if t == "TRANSFORM":
        return pyigtl.TransformMessage(np.array([float(v) for v in p.split()]).reshape(4, 4), timestamp=ts, device_name=dev)
    if t == "STRING":
        return pyigtl.StringMessage(p, timestamp=ts, device_name=dev)
    if t == "NDARRAY":
        return NdArrayMessage(np.array([float(v) for v in p.split()]), timestamp=ts, device_name=dev)
    return None


def replay_session(folder, link: LinkSpec, fast: bool = False, connect_timeout: float = 10.0, progress=None) -> int:
    """Send a session's received messages again, at their recorded pace or as fast as possible.

    Parameters
    ----------
    folder : path
        A session folder (:class:`Recorder`).
    link : LinkSpec
        Usually a client to the service or to Slicer.
    fast : bool
        No waiting between messages.
    connect_timeout : float
        s to wait for the connection.
    progress : callable, optional
        ``progress(sent, total)``.

    Returns
    -------
    int
        Messages sent.

    Raises
    ------
    ValueError
        Not a session, or no connection within ``connect_timeout``.
    """
    folder = Path(folder)
    session = read_session(folder)
    rows = [r for r in session.messages if r["direction"] == "in" and r["type"] in ("IMAGE", "TRANSFORM", "STRING", "NDARRAY")]
    rows.sort(key=lambda r: float(r["igtl_timestamp_s"]))
    out = Link(link, lambda *a: None)
    out.start()
    try:
        if not out.wait_connected(connect_timeout):
            raise ValueError(f"no OpenIGTLink peer at {link.host}:{link.port} within {connect_timeout:g} s")
        sent = 0
        t0_wall = time.monotonic()
        t0 = float(rows[0]["igtl_timestamp_s"]) if rows else 0.0
        for r in rows:
            msg = _message_from_row(r, folder)
            if msg is None:
                continue
            if not fast:
                wait = (float(r["igtl_timestamp_s"]) - t0) - (time.monotonic() - t0_wall)
                if wait > 0:
                    time.sleep(wait)
            if not out.send(msg.pack()):
                raise ValueError(f"connection to {link.host}:{link.port} lost after {sent} messages")
            sent += 1
            if progress is not None:
                progress(sent, len(rows))
        return sent
    finally:
        time.sleep(0.05)
        out.stop()
