"""The session recording: a folder written by a background thread, and its reader."""

from __future__ import annotations

import csv
import logging
import math
import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._checks import check_output_folder
from ..imaging.io import ImageSequence, write_plus_metafile

__all__ = ["Recorder", "Session", "read_session"]

log = logging.getLogger(__name__)


class Recorder:
    """Session folder written by a background thread, flushed after every entry.

    Nothing received or published goes missing without a row that says so:
    every row is queued (the live path never blocks on the disk); when the
    writer falls behind by ``max_pending_images`` frames, a received frame is
    recorded as its ``in IMAGE`` row with ``not recorded: ...`` instead of its
    pixels, and if ever ``max_rows`` rows wait, further rows are counted and a
    ``lost`` row with their number is written as soon as the writer catches
    up (and at :meth:`close`).

    Parameters
    ----------
    folder : path
        Created; must not exist or be empty (nothing is overwritten):
        :func:`needlebend._checks.check_output_folder` raises FileExistsError otherwise.
    record_images : bool
        Write each received IMAGE as ``images/NNNNNN.mha``.
    max_pending_images : int
        Frames waiting to be written, at most.
    max_rows : int
        Entries waiting to be written, at most.
    """

    MESSAGE_COLUMNS = ("wall_time_s", "direction", "type", "device", "igtl_timestamp_s", "payload")
    FRAME_COLUMNS = (
        "frame", "wall_time_s", "igtl_timestamp_s", "depth_m", "tracked_deflection_m", "confidence", "found", "held",
        "predicted_tip_deflection_m", "tip_r_mm", "tip_a_mm", "tip_s_mm", "observations", "residual_rms_m", "latency_s",
        "reason",
    )

    def __init__(self, folder, record_images: bool = True, max_pending_images: int = 64, max_rows: int = 1_000_000):
        self.folder = Path(folder)
        check_output_folder("session folder", self.folder, create=False)  # new or empty: the one rule
        (self.folder / "images").mkdir(parents=True, exist_ok=True)
        self.record_images = record_images
        self.max_pending_images = int(max_pending_images)
        self.max_rows = int(max_rows)
        self._q: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._pending_images = 0
        self._lost_unwritten = 0
        self.lost = 0  # rows that could not be queued (each counted in a ``lost`` row)
        self.images_not_recorded = 0
        self.images = 0
        self._msg_f = open(self.folder / "messages.csv", "w", newline="")
        self._frm_f = open(self.folder / "frames.csv", "w", newline="")
        self._msg = csv.writer(self._msg_f)
        self._frm = csv.writer(self._frm_f)
        self._msg.writerow(self.MESSAGE_COLUMNS)
        self._frm.writerow(self.FRAME_COLUMNS)
        self._msg_f.flush()
        self._frm_f.flush()
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    def _put(self, item) -> None:
        if self._q.qsize() >= self.max_rows:
            with self._lock:
                self.lost += 1
                self._lost_unwritten += 1
            return
        self._q.put(item)

    def message(self, direction: str, mtype: str, device: str, igtl_ts: float, payload: str) -> None:
        self._put(("m", (f"{time.time():.6f}", direction, mtype, device, f"{igtl_ts:.6f}", payload)))

    def image(self, device: str, igtl_ts: float, frame: np.ndarray, matrix_mm: np.ndarray) -> None:
        if not self.record_images:
            self.message("in", "IMAGE", device, igtl_ts, "not recorded")
            return
        with self._lock:
            behind = self._pending_images >= self.max_pending_images
            if behind:
                self.images_not_recorded += 1
            else:
                self._pending_images += 1
        if behind:
            self.message("in", "IMAGE", device, igtl_ts,
                         f"not recorded: the recorder is {self.max_pending_images} frames behind")
            return
        self._put(("i", (device, igtl_ts, frame, matrix_mm, time.time())))

    def frame(self, row: dict) -> None:
        self._put(("f", tuple(row.get(c, "") for c in self.FRAME_COLUMNS)))

    def close(self, timeout: float = 30.0) -> None:
        """Write what is queued and close the files (no temporary image file is left)."""
        self._q.put(None)
        self._thread.join(timeout)
        self._write_lost()
        self._msg_f.close()
        self._frm_f.close()
        for part in (self.folder / "images").glob(".*.part.mha"):
            part.unlink(missing_ok=True)

    def _write_lost(self) -> None:
        with self._lock:
            n, self._lost_unwritten = self._lost_unwritten, 0
        if n:
            self._msg.writerow((f"{time.time():.6f}", "lost", "ROWS", "", "", f"{n} rows not recorded: the recorder "
                                                                             "was behind"))
            self._msg_f.flush()

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            kind, data = item
            try:
                if kind == "m":
                    self._msg.writerow(data)
                    self._msg_f.flush()
                elif kind == "f":
                    self._frm.writerow(data)
                    self._frm_f.flush()
                else:
                    with self._lock:
                        self._pending_images -= 1
                    try:
                        self._write_image(*data)
                    except (OSError, ValueError) as exc:  # the row says so
                        self._msg.writerow((f"{data[4]:.6f}", "in", "IMAGE", data[0], f"{data[1]:.6f}",
                                            f"not recorded: {exc}"))
                        self._msg_f.flush()
                        raise
                if self._lost_unwritten:
                    self._write_lost()
            except (OSError, ValueError) as exc:  # a full disk must not stop the live path
                log.error("recording failed: %s", exc)

    def _write_image(self, device, igtl_ts, frame, matrix_mm, wall) -> None:
        name = f"{self.images:06d}.mha"
        self.images += 1
        sx = float(np.linalg.norm(matrix_mm[:3, 0])) * 1e-3
        sy = float(np.linalg.norm(matrix_mm[:3, 1])) * 1e-3
        spacing = (sx, sy) if 0 < sx <= 0.01 and 0 < sy <= 0.01 else None
        seq = ImageSequence.make(
            frames=np.asarray(frame)[None],
            spacing_m=spacing,
            timestamps_s=np.array([igtl_ts]),
            transforms_mm={"ImageToReference": np.asarray(matrix_mm, dtype=float)[None]},
            fields={"UltrasoundImageOrientation": "MF"},
        )
        tmp = self.folder / "images" / f".{name}.part.mha"
        write_plus_metafile(tmp, seq, overwrite=True)
        os.replace(tmp, self.folder / "images" / name)
        self._msg.writerow((f"{wall:.6f}", "in", "IMAGE", device, f"{igtl_ts:.6f}", f"images/{name}"))
        self._msg_f.flush()


@dataclass(frozen=True)
class Session:
    """A recorded session read back by :func:`read_session`.

    Attributes
    ----------
    messages : list of dict
        The rows of ``messages.csv`` (strings), in order.
    frames : list of dict
        The rows of ``frames.csv`` (numbers as floats where they parse).
    images : list of Path
        The whole image files, in order.
    """

    folder: Path
    messages: list
    frames: list
    images: list

    def column(self, name: str) -> np.ndarray:
        """One numeric column of ``frames.csv`` (NaN where empty)."""
        out = []
        for r in self.frames:
            try:
                out.append(float(r[name]))
            except (TypeError, ValueError):
                out.append(math.nan)
        return np.asarray(out)


def _read_csv_rows(path: Path) -> list:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return []
    head, body = rows[0], rows[1:]
    # a killed writer can leave a last line cut short: keep only whole rows
    return [dict(zip(head, r)) for r in body if len(r) == len(head)]


def read_session(folder) -> Session:
    """Read a session folder (also one left by a killed service).

    Raises
    ------
    ValueError
        If the folder has no ``messages.csv``.
    """
    folder = Path(folder)
    if not (folder / "messages.csv").exists():
        raise ValueError(f"{str(folder)!r} is not a needlebend session (no messages.csv)")
    images = sorted(p for p in (folder / "images").glob("[0-9]*.mha"))
    return Session(folder, _read_csv_rows(folder / "messages.csv"), _read_csv_rows(folder / "frames.csv"), images)


