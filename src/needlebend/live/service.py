r"""Live guidance over OpenIGTLink: track, identify and predict while the needle goes in.

:class:`LiveService` joins a PLUS / 3D Slicer set-up. It receives transverse
ultrasound frames (IMAGE), the insertion depth (a TRANSFORM of the needle
base, or a STRING / NDARRAY from an insertion robot) and, optionally, base
force/torque samples (NDARRAY or STRING); for every frame it tracks the
needle's cross-section (:func:`needlebend.imaging.transverse.track`), adds the tip
deflection to the observations, refits the tissue parameters
(:func:`needlebend.model.identification.identify`) and publishes

=====================  ==========  ====================================================
device (default)       type        content
=====================  ==========  ====================================================
``PredTipToReference``  TRANSFORM   translation = predicted tip, RAS mm; rotation identity
``PredictedTip``       POINT       the same point (Slicer shows it as a fiducial)
``PredictedPath``      POLYDATA    the predicted tip path from depth 0 to the final
                                   depth: points (RAS mm) and one polyline
``NeedlebendStatus``   STRING      what the estimate rests on (``key=value`` pairs)
``VirtualSensorTip``   STRING      the virtual-sensor tip deflection (with force input)
=====================  ==========  ====================================================

Units
-----
SI inside (m, N, N·m, s). On the wire, positions are RAS millimetres because
that is what Slicer and PLUS use: the IMAGE's IJK-to-RAS matrix, TRANSFORM
translations and the published points are mm. A depth STRING or NDARRAY is
read as mm too (what insertion robots report); a value followed by ``m``
(``"0.052 m"``) is taken as metres.

Geometry
--------
By default (``probe="follow"``) the probe follows the tip (the image plane
contains the tip, as in :mod:`needlebend.experiments.simulate`' ``us_image``) and each
frame is an observation of the tip deflection at the current depth. With
``probe="fixed"`` the probe is held at the plane ``probe_depth`` below the
surface (as ``probe_image``): frames before the tip reaches the plane are
ignored (status ``waiting=1``); the crossing frame is a tip observation at
depth ``probe_depth`` and gives the first identification
(:func:`~needlebend.model.identification.identify`: root on k0 with k1 given, else
the paper's pattern search); later frames show the shaft's offset at the
plane while the tip goes deeper and refine the fit
(:func:`~needlebend.model.identification.identify_fixed_plane`). The unbent axis
must then be given (``axis_px``): the needle is already bent when it first
appears. The tracked centre ``(x, y)``
in pixels is mapped to RAS by the IMAGE's matrix ``M``. The unbent axis is
``axis_px`` (given, or the first confidently tracked position: start the
service before the tip bends). The deflection is the offset along the image
column direction (``bend_axis="x"``, the default) or the row direction,
times ``bend_sign`` (+1: the tip load points to +x). Depths other than the
image plane's (the current depth d when following, ``probe_depth`` when
fixed) are placed along the image normal ``n = M[:3, 2]`` (unit), times
``insertion_sign``: ``P(d') = M (axis + v(d')/s, ...) + (d' - d_plane) n``.

Wire handling
-------------
:mod:`pyigtl` packs and unpacks the messages (IMAGE, TRANSFORM, STRING,
POINT, POLYDATA); NDARRAY, which pyigtl lacks, is :class:`NdArrayMessage`
here, and POLYDATA is decoded by :func:`decode_polydata` (pyigtl's decoder is
unfinished). The sockets are this module's own (:class:`Link`), not pyigtl's
``OpenIGTLinkClient``/``Server``, because those keep one message per device
and never notice a peer that closed, reconnect in a tight loop without
back-off, print tracebacks on errors and install process-wide signal
handlers. Here:

* every message's CRC-64 is checked; a bad CRC, an unknown type or a body
  that does not unpack is logged and skipped (the stream stays in step
  because the header gives the body size); an undecodable header or a body
  larger than ``max_body_bytes`` cannot be skipped safely, so the link is
  dropped and reopened;
* a client reconnects with exponential back-off (``backoff_initial_s``
  doubling up to ``backoff_max_s``); a server accepts the next peer;
* frames wait in a queue of ``queue_frames`` (default 2); when a newer one
  arrives the oldest is dropped and counted (``frames_dropped``): never a
  queue without bound;
* a bad frame (undecodable, or no needle found) does not change the
  estimate: the last prediction is published again with ``held=1`` and the
  reason in the status.

Recording
---------
A session folder (:class:`Recorder`) receives, written by its own thread and
flushed after every entry: ``messages.csv`` (every received and published
message: wall time, direction, type, device, IGTL timestamp, payload as
text), ``images/NNNNNN.mha`` (each received frame as a one-frame PLUS
sequence metafile with its ``ImageToReference`` transform, written to a
temporary name and renamed, so a killed process leaves only whole files) and
``frames.csv`` (per processed frame: depth, tracked deflection, confidence,
prediction, latency). :func:`read_session` reads it back, also after a kill.

Prediction timing
-----------------
The prediction published for a frame uses the identification available when
the frame arrives; the frame's own observation enters the refit that runs
right after the publication (at most once per ``refit_step`` of depth), so a
refit never delays the frame that triggered it.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import queue
import select
import socket
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyigtl
from pyigtl.messages import CRC64, MessageBase

from ..model.identification import identify, identify_fixed_plane, reachable_deflection
from ..imaging.io import ImageSequence, read_plus_metafile, write_plus_metafile
from ..model.lumped import LumpedModel
from ..imaging.transverse import TrackerSettings, find_needle, track

__all__ = [
    "DeviceNames",
    "LiveConfig",
    "LinkSpec",
    "Link",
    "LiveService",
    "Recorder",
    "Session",
    "NdArrayMessage",
    "MalformedMessage",
    "StreamReader",
    "decode_message",
    "decode_polydata",
    "encode_message",
    "read_session",
    "replay_session",
    "parse_host_port",
]

log = logging.getLogger(__name__)

HEADER = struct.Struct("> H 12s 20s I I Q Q")  # OpenIGTLink header, 58 bytes
MAX_BODY_BYTES = 64 * 1024 * 1024
_PLANE_TOL = 1e-6  # m: a fixed probe's frame counts as at the plane from probe_depth - this


# ====================================================================== wire
class MalformedMessage(ValueError):
    """A message that cannot be decoded; ``fatal`` when the stream is out of step."""

    def __init__(self, why: str, fatal: bool = False):
        super().__init__(why)
        self.fatal = fatal


class NdArrayMessage(MessageBase):
    """OpenIGTLink NDARRAY (v2): scalar type, dimension, sizes, big-endian data.

    Parameters
    ----------
    array : array_like
        Any shape up to 255 dimensions; int8 … float64.
    timestamp : float, optional
        s since 1970.
    device_name : str, optional
    """

    TYPES = {2: np.int8, 3: np.uint8, 4: np.int16, 5: np.uint16, 6: np.int32, 7: np.uint32, 10: np.float32, 11: np.float64}

    def __init__(self, array=None, timestamp=None, device_name=None):
        MessageBase.__init__(self, timestamp=timestamp, device_name=device_name)
        self._message_type = "NDARRAY"
        self.array = None if array is None else np.asarray(array)
        self._valid_message = True

    def content_asstring(self):
        return f"Array: {self.array}"

    def _pack_content(self):
        a = np.asarray(self.array)
        codes = {np.dtype(v): k for k, v in self.TYPES.items()}
        if a.dtype not in codes:
            a = a.astype(np.float64)
        out = struct.pack("> B B", codes[a.dtype], a.ndim)
        out += struct.pack(f"> {a.ndim}H", *a.shape)
        return out + a.astype(a.dtype.newbyteorder(">")).tobytes()

    def _unpack_content(self, content):
        if len(content) < 2:
            raise ValueError("NDARRAY body too short")
        code, ndim = struct.unpack("> B B", content[:2])
        if code not in self.TYPES:
            raise ValueError(f"NDARRAY scalar type {code} unknown")
        shape = struct.unpack(f"> {ndim}H", content[2 : 2 + 2 * ndim])
        dt = np.dtype(self.TYPES[code]).newbyteorder(">")
        count = int(np.prod(shape)) if ndim else 1
        data = content[2 + 2 * ndim :]
        if len(data) != count * dt.itemsize:
            raise ValueError(f"NDARRAY holds {len(data)} bytes, its sizes need {count * dt.itemsize}")
        self.array = np.frombuffer(data, dtype=dt).reshape(shape).astype(dt.newbyteorder("="))


@dataclass(frozen=True)
class PolyData:
    """A decoded POLYDATA: points (n, 3) and the polylines as index arrays."""

    points: np.ndarray
    lines: list


def decode_polydata(body: bytes) -> PolyData:
    """Points and lines of a POLYDATA body (header version 1; attributes ignored).

    Raises
    ------
    MalformedMessage
        If the sizes do not match the body.
    """
    hdr = struct.Struct("> 10I")
    if len(body) < hdr.size:
        raise MalformedMessage("POLYDATA body too short")
    n_pts, _nv, size_v, n_lines, size_l, _np_, size_p, _ns, size_s, _na = hdr.unpack(body[: hdr.size])
    off = hdr.size
    if len(body) < off + 12 * n_pts + size_v + size_l + size_p + size_s:
        raise MalformedMessage("POLYDATA body shorter than its sizes")
    pts = np.frombuffer(body[off : off + 12 * n_pts], dtype=">f4").reshape(n_pts, 3).astype(float)
    off += 12 * n_pts + size_v
    raw = np.frombuffer(body[off : off + size_l], dtype=">u4").astype(np.int64)
    lines, i = [], 0
    while i < raw.size:
        k = int(raw[i])
        lines.append(raw[i + 1 : i + 1 + k].copy())
        i += k + 1
    return PolyData(pts, lines)


_DECODERS = {
    "IMAGE": pyigtl.ImageMessage,
    "TRANSFORM": pyigtl.TransformMessage,
    "STRING": pyigtl.StringMessage,
    "POINT": pyigtl.PointMessage,
    "POSITION": pyigtl.PositionMessage,
    "NDARRAY": NdArrayMessage,
}


def encode_message(msg: MessageBase) -> bytes:
    """The wire bytes of a pyigtl (or :class:`NdArrayMessage`) message."""
    return msg.pack()


def parse_header(raw: bytes) -> dict:
    """Header fields of one 58-byte OpenIGTLink header.

    Raises
    ------
    MalformedMessage
        (fatal) if the type or device name is not text or the body size is absurd.
    """
    version, mtype, dev, sec, frac, size, crc = HEADER.unpack(raw)
    try:
        mtype = mtype.decode("ascii").rstrip(" \t\r\n\0")
        dev = dev.decode("utf-8").rstrip(" \t\r\n\0")
    except UnicodeDecodeError:
        raise MalformedMessage("header type or device name is not text: stream out of step", fatal=True) from None
    if not mtype or not mtype.isprintable() or not dev.isprintable():
        raise MalformedMessage(f"header type {mtype!r} is not a message type: stream out of step", fatal=True)
    if version not in (1, 2, 3):
        raise MalformedMessage(f"header version {version} unknown: stream out of step", fatal=True)
    if size > MAX_BODY_BYTES:
        raise MalformedMessage(f"body of {size} bytes exceeds {MAX_BODY_BYTES}: stream out of step", fatal=True)
    return {
        "header_version": version,
        "message_type": mtype,
        "device_name": dev,
        "timestamp": sec + frac / 2.0**32,
        "body_size": size,
        "crc": crc,
    }


def decode_message(fields: dict, body: bytes):
    """A message object from header fields and body.

    Returns a pyigtl message, an :class:`NdArrayMessage`, or a
    :class:`PolyData` (POLYDATA) with ``device_name`` and ``timestamp`` set.

    Raises
    ------
    MalformedMessage
        CRC mismatch, unknown type or a body that does not unpack (not fatal).
    """
    if CRC64(body) != fields["crc"]:
        raise MalformedMessage(f"{fields['message_type']} {fields['device_name']!r}: CRC mismatch")
    mtype = fields["message_type"]
    if mtype == "POLYDATA":
        pd = decode_polydata(body if fields["header_version"] < 2 else body[12:])
        object.__setattr__(pd, "device_name", fields["device_name"])  # plain attributes for the caller
        return pd
    cls = _DECODERS.get(mtype)
    if cls is None:
        raise MalformedMessage(f"unknown message type {mtype!r} from {fields['device_name']!r}")
    msg = cls()
    try:
        msg.unpack(fields, body)
    except Exception as exc:  # pyigtl raises struct.error, ValueError, NotImplementedError, ...
        raise MalformedMessage(f"{mtype} {fields['device_name']!r}: body does not unpack ({type(exc).__name__}: {exc})") from None
    if mtype == "IMAGE" and msg.image.ndim not in (2, 3):
        raise MalformedMessage(f"IMAGE {fields['device_name']!r}: vector images are not supported")
    return msg


class StreamReader:
    """Incremental parser of an OpenIGTLink byte stream.

    Feed it bytes; :meth:`messages` yields ``(fields, body)`` for every
    complete message. Raises :class:`MalformedMessage` (fatal) when the stream
    is out of step.
    """

    def __init__(self):
        self._buf = bytearray()
        self._fields = None

    def feed(self, data: bytes) -> None:
        self._buf += data

    def messages(self):
        while True:
            if self._fields is None:
                if len(self._buf) < HEADER.size:
                    return
                self._fields = parse_header(bytes(self._buf[: HEADER.size]))
                del self._buf[: HEADER.size]
            size = self._fields["body_size"]
            if len(self._buf) < size:
                return
            body = bytes(self._buf[:size])
            del self._buf[:size]
            fields, self._fields = self._fields, None
            yield fields, body


# ====================================================================== links
def parse_host_port(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT`` or ``PORT`` as (host, port).

    Raises
    ------
    ValueError
        If the port is not an integer in [0, 65535].
    """
    host, _, port = text.rpartition(":")
    host = host.strip("[]") or default_host
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"address must be HOST:PORT (got {text!r})") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"port must be in [0, 65535] (got {p})")
    return host, p


@dataclass(frozen=True)
class LinkSpec:
    """One OpenIGTLink endpoint.

    Parameters
    ----------
    mode : {"client", "server"}
        Connect to ``host:port`` (PLUS is the server) or listen there.
    host : str
        Default 127.0.0.1 (loopback).
    port : int
        PLUS's default OpenIGTLink port is 18944; 0 lets a server pick one.
    backoff_initial_s, backoff_max_s : float
        Client reconnect delay: doubles from the first to the second.
    """

    mode: str = "client"
    host: str = "127.0.0.1"
    port: int = 18944
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 5.0

    def __post_init__(self):
        if self.mode not in ("client", "server"):
            raise ValueError(f"mode must be 'client' or 'server' (got {self.mode!r})")
        if not 0 <= int(self.port) <= 65535:
            raise ValueError(f"port must be in [0, 65535] (got {self.port})")
        if not 0 < self.backoff_initial_s <= self.backoff_max_s:
            raise ValueError("backoff must satisfy 0 < backoff_initial_s <= backoff_max_s")


class Link:
    """A client or server OpenIGTLink link with its own reader thread.

    Parameters
    ----------
    spec : LinkSpec
    on_message : callable
        ``on_message(fields, body, t_received)`` for every complete message
        (``t_received`` from :func:`time.perf_counter`).
    on_event : callable, optional
        ``on_event(kind, text)`` for "connected", "disconnected", "error".
    """

    def __init__(self, spec: LinkSpec, on_message, on_event=None):
        self.spec = spec
        self._on_message = on_message
        self._on_event = on_event or (lambda kind, text: None)
        self._sock: socket.socket | None = None
        self._listener: socket.socket | None = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.connections = 0
        self.reconnect_delays: list[float] = []
        self.port = spec.port
        if spec.mode == "server":
            ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ls.bind((spec.host, spec.port))
            ls.listen(1)
            ls.settimeout(0.1)
            self._listener = ls
            self.port = ls.getsockname()[1]

    # ------------------------------------------------------------ control
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"igtl-{self.spec.mode}-{self.port}", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._close_peer()
        if self._thread is not None:
            self._thread.join(timeout)
        if self._listener is not None:
            self._listener.close()

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def wait_connected(self, timeout: float) -> bool:
        """True once a peer is connected, False after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._sock is not None:
                return True
            time.sleep(0.005)
        return False

    def send(self, data: bytes) -> bool:
        """Send whole messages; False (nothing sent) when no peer is connected or it fails."""
        sock = self._sock
        if sock is None:
            return False
        try:
            with self._send_lock:
                sock.sendall(data)
            return True
        except OSError as exc:
            self._on_event("error", f"send failed: {exc}")
            self._close_peer()
            return False

    # ------------------------------------------------------------ internals
    def _close_peer(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
            self._on_event("disconnected", f"{self.spec.mode} link on port {self.port}")

    def _open(self) -> socket.socket | None:
        if self.spec.mode == "server":
            try:
                sock, addr = self._listener.accept()
            except (socket.timeout, OSError):
                return None
        else:
            sock = socket.create_connection((self.spec.host, self.spec.port), timeout=1.0)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(None)
        return sock

    def _run(self) -> None:
        delay = self.spec.backoff_initial_s
        while not self._stop.is_set():
            try:
                sock = self._open()
            except OSError:
                self.reconnect_delays.append(delay)
                self._stop.wait(delay)
                delay = min(2 * delay, self.spec.backoff_max_s)
                continue
            if sock is None:
                continue
            delay = self.spec.backoff_initial_s
            self._sock = sock
            self.connections += 1
            self._on_event("connected", f"{self.spec.mode} link on port {self.port}")
            self._read(sock)
            self._close_peer()

    def _read(self, sock: socket.socket) -> None:
        reader = StreamReader()
        while not self._stop.is_set() and self._sock is sock:
            try:
                ready, _, _ = select.select([sock], [], [], 0.1)
                if not ready:
                    continue
                data = sock.recv(1 << 20)
            except (OSError, ValueError):
                return
            if not data:
                return
            reader.feed(data)
            try:
                for fields, body in reader.messages():
                    self._on_message(fields, body, time.perf_counter())
            except MalformedMessage as exc:
                self._on_event("error", f"{exc}; reconnecting")
                return


# ====================================================================== recording
class Recorder:
    """Session folder written by a background thread, flushed after every entry.

    Parameters
    ----------
    folder : path
        Created; must not exist or be empty (nothing is overwritten).
    record_images : bool
        Write each received IMAGE as ``images/NNNNNN.mha``.
    max_queue : int
        Entries waiting to be written; beyond it entries are dropped and
        counted (``dropped``) rather than blocking the live path.
    """

    MESSAGE_COLUMNS = ("wall_time_s", "direction", "type", "device", "igtl_timestamp_s", "payload")
    FRAME_COLUMNS = (
        "frame", "wall_time_s", "igtl_timestamp_s", "depth_m", "tracked_deflection_m", "confidence", "found", "held",
        "predicted_tip_deflection_m", "tip_r_mm", "tip_a_mm", "tip_s_mm", "observations", "residual_rms_m", "latency_s",
        "reason",
    )

    def __init__(self, folder, record_images: bool = True, max_queue: int = 1024):
        self.folder = Path(folder)
        if self.folder.exists() and (not self.folder.is_dir() or any(self.folder.iterdir())):
            raise ValueError(f"session folder {str(self.folder)!r} exists and is not empty; choose a new one")
        (self.folder / "images").mkdir(parents=True, exist_ok=True)
        self.record_images = record_images
        self._q: queue.Queue = queue.Queue(max_queue)
        self.dropped = 0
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
        try:
            self._q.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def message(self, direction: str, mtype: str, device: str, igtl_ts: float, payload: str) -> None:
        self._put(("m", (f"{time.time():.6f}", direction, mtype, device, f"{igtl_ts:.6f}", payload)))

    def image(self, device: str, igtl_ts: float, frame: np.ndarray, matrix_mm: np.ndarray) -> None:
        if not self.record_images:
            self.message("in", "IMAGE", device, igtl_ts, "not recorded")
            return
        self._put(("i", (device, igtl_ts, frame, matrix_mm, time.time())))

    def frame(self, row: dict) -> None:
        self._put(("f", tuple(row.get(c, "") for c in self.FRAME_COLUMNS)))

    def close(self, timeout: float = 30.0) -> None:
        """Write what is queued and close the files."""
        self._put(None)
        self._thread.join(timeout)
        self._msg_f.close()
        self._frm_f.close()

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
                    self._write_image(*data)
            except (OSError, ValueError) as exc:  # a full disk must not stop the live path
                log.error("recording failed: %s", exc)

    def _write_image(self, device, igtl_ts, frame, matrix_mm, wall) -> None:
        name = f"{self.images:06d}.mha"
        self.images += 1
        sx = float(np.linalg.norm(matrix_mm[:3, 0])) * 1e-3
        sy = float(np.linalg.norm(matrix_mm[:3, 1])) * 1e-3
        spacing = (sx, sy) if 0 < sx <= 0.01 and 0 < sy <= 0.01 else None
        seq = ImageSequence(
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


# ====================================================================== service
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
    tip_transform, tip_point, path, status, virtual_sensor : str
        Outgoing.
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

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (isinstance(value, str) and 0 < len(value.encode("utf-8")) <= 20 and value.isprintable()):
                raise ValueError(f"device name {name} must be 1-20 printable bytes, the OpenIGTLink limit (got {value!r})")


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
    deflection_sd : float or None
        SD of a tracked deflection, m: the status then carries the 95 %
        interval of the tip at ``final_depth`` that it implies
        (:meth:`~needlebend.Identification.tip_path_interval`; fits from
        tip observations only, not the fixed probe's shaft offsets).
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

    def __post_init__(self):
        if not math.isfinite(self.tip_load) or self.tip_load == 0:
            raise ValueError(f"tip_load must be finite and non-zero (got {self.tip_load!r})")
        L = self.model.needle.length
        if not 0 < self.final_depth <= L:
            raise ValueError(f"final_depth must be in (0, {L:g}] m, the needle length (got {self.final_depth!r})")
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
            if pd is None or not (isinstance(pd, (int, float)) and 0 < pd < L):
                raise ValueError(f"probe_depth must be in (0, {L:g}) m with a fixed probe (got {pd!r})")
            if self.axis_px is None:
                raise ValueError("axis_px (the unbent needle position in the image) is required with a fixed probe: "
                                 "the needle is already bent when it reaches the plane")
        elif self.probe_depth is not None:
            raise ValueError(f"probe_depth is only for a fixed probe (got {self.probe_depth!r} with probe='follow')")
        sd = self.deflection_sd
        if sd is not None and not (isinstance(sd, (int, float)) and 0 < sd <= 0.01):
            raise ValueError(f"deflection_sd must be in (0, 0.01] m (got {sd!r})")


@dataclass
class _Estimate:
    """The current published estimate (mutable, owned by the processing thread)."""

    fit: object = None
    fit_depth: float = -math.inf
    tip_ras_mm: np.ndarray | None = None
    tip_deflection: float = math.nan
    path_ras_mm: np.ndarray | None = None
    depth: float = math.nan
    final_interval: tuple | None = None  # (low, high) tip deflection at final_depth, m


def _parse_depth_text(text: str) -> float:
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


class LiveService:
    """The live guidance service (module docstring).

    Parameters
    ----------
    config : LiveConfig
    source : LinkSpec
        Where the images, depths and forces come from (and where the
        predictions go when ``sink`` is None).
    sink : LinkSpec, optional
        A second link for the predictions (e.g. a server Slicer connects to).
    session : path, optional
        Session folder to record to (new or empty); None records nothing.
    record_images : bool
        Record the received frames too.

    Notes
    -----
    All state is in the instance; several services can run in one process.
    """

    def __init__(self, config: LiveConfig, source: LinkSpec, sink: LinkSpec | None = None, session=None,
                 record_images: bool = True):
        self.config = config
        self.recorder = Recorder(session, record_images) if session is not None else None
        self._frames: deque = deque()
        self._frames_cv = threading.Condition()
        self._state_lock = threading.Lock()
        self._depths: deque = deque(maxlen=64)  # (igtl_timestamp, depth_m)
        self._force: tuple | None = None  # (igtl_timestamp, F_R, M_R)
        self._stop = threading.Event()
        self.stats = {
            "received": 0, "frames_received": 0, "frames_processed": 0, "frames_dropped": 0, "frames_held": 0,
            "malformed": 0, "unknown": 0, "ignored": 0, "published": 0, "publish_failed": 0, "refits": 0,
            "refit_failures": 0, "connections": 0, "disconnects": 0, "frames_waiting": 0,
        }
        self.latencies: deque = deque(maxlen=100_000)
        self.events: deque = deque(maxlen=1000)
        self._est = _Estimate()
        self._axis_px = None if config.axis_px is None else np.asarray(config.axis_px, dtype=float)
        self._echo_px = None if config.start_px is None else np.asarray(config.start_px, dtype=float)
        self._echo_confirmed = False  # the tracker has confidently found the needle at least once
        self._bins: dict[int, list] = {}
        self._n_frame = 0
        self.source = Link(source, self._on_message, self._on_event)
        self.sink = Link(sink, self._on_sink_message, self._on_event) if sink is not None else None
        self._worker = threading.Thread(target=self._process_loop, name="needlebend-live", daemon=True)

    # ------------------------------------------------------------ control
    def start(self) -> LiveService:
        """Start the links and the processing thread; returns self."""
        self._worker.start()
        self.source.start()
        if self.sink is not None:
            self.sink.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the links, finish the frame in progress and close the recording."""
        self._stop.set()
        with self._frames_cv:
            self._frames_cv.notify_all()
        self.source.stop()
        if self.sink is not None:
            self.sink.stop()
        self._worker.join(timeout)
        if self.recorder is not None:
            self.recorder.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    @property
    def observations(self) -> list[tuple[float, float]]:
        """The binned (depth, deflection) observations used by the fit, m.

        With a fixed probe: (insertion depth, shaft offset at the plane).
        """
        keys = sorted(self._bins)[-self.config.max_observations:]
        return [(self._bins[k][0] / self._bins[k][2], self._bins[k][1] / self._bins[k][2]) for k in keys]

    @property
    def identification(self):
        """The latest identification, or None."""
        return self._est.fit

    # ------------------------------------------------------------ receiving
    def _on_event(self, kind: str, text: str) -> None:
        self.events.append((time.time(), kind, text))
        if kind == "connected":
            self.stats["connections"] += 1
        elif kind == "disconnected":
            self.stats["disconnects"] += 1
        log.info("%s: %s", kind, text)
        if self.recorder is not None:
            self.recorder.message("event", kind.upper(), "", time.time(), text)

    def _on_sink_message(self, fields, body, t):  # Slicer may send back; record, use nothing
        self.stats["ignored"] += 1

    def _malformed(self, why: str, unknown: bool = False) -> None:
        self.stats["unknown" if unknown else "malformed"] += 1
        log.warning("skipped: %s", why)
        if self.recorder is not None:
            self.recorder.message("in", "SKIPPED", "", time.time(), why)

    def _on_message(self, fields: dict, body: bytes, t_received: float) -> None:
        self.stats["received"] += 1
        dev, mtype, ts = fields["device_name"], fields["message_type"], fields["timestamp"]
        d = self.config.devices
        try:
            msg = decode_message(fields, body)
        except MalformedMessage as exc:
            self._malformed(str(exc), unknown=str(exc).startswith("unknown message type"))
            return
        rec = self.recorder
        if mtype == "IMAGE" and dev == d.image:
            self.stats["frames_received"] += 1
            with self._frames_cv:
                self._frames.append((msg, t_received))
                while len(self._frames) > self.config.queue_frames:
                    old, _ = self._frames.popleft()
                    self.stats["frames_dropped"] += 1
                    if rec is not None:
                        rec.message("drop", "IMAGE", dev, old.timestamp, "stale frame dropped")
                self._frames_cv.notify()
            if rec is not None:
                rec.image(dev, ts, msg.image.reshape(msg.image.shape[-2:]), _ras_matrix(msg))
            return
        try:
            payload = self._use(msg, mtype, dev, ts)
        except (ValueError, IndexError, TypeError) as exc:
            self._malformed(f"{mtype} {dev!r}: {exc}")
            return
        if rec is not None:
            rec.message("in", mtype, dev, ts, payload)

    def _use(self, msg, mtype: str, dev: str, ts: float) -> str:
        """Apply a non-image message; returns its payload as text."""
        d, cfg = self.config.devices, self.config
        if mtype == "TRANSFORM":
            m = np.asarray(msg.matrix, dtype=float)
            payload = " ".join(f"{v:.9g}" for v in m.ravel())
            if dev == d.depth_transform:
                if not np.isfinite(m).all():
                    raise ValueError("transform not finite")
                ax = np.asarray(cfg.depth_axis, float)
                depth = float(np.dot(m[:3, 3] - np.asarray(cfg.depth_origin_mm, float), ax / np.linalg.norm(ax))) * 1e-3
                with self._state_lock:
                    self._depths.append((ts, depth))
            else:
                self.stats["ignored"] += 1
            return payload
        if mtype == "STRING":
            text = msg.string
            if dev == d.depth_value:
                depth = _parse_depth_text(text)
                with self._state_lock:
                    self._depths.append((ts, depth))
            elif dev == d.force:
                self._set_force(ts, np.array([float(v) for v in text.replace(",", " ").split()]))
            else:
                self.stats["ignored"] += 1
            return text
        if mtype == "NDARRAY":
            arr = np.asarray(msg.array, dtype=float).ravel()
            if dev == d.depth_value:
                if arr.size < 1 or not math.isfinite(arr[0]):
                    raise ValueError("depth array empty or not finite")
                with self._state_lock:
                    self._depths.append((ts, float(arr[0]) * 1e-3))
            elif dev == d.force:
                self._set_force(ts, arr)
            else:
                self.stats["ignored"] += 1
            return " ".join(f"{v:.9g}" for v in arr)
        self.stats["ignored"] += 1
        return mtype

    def _set_force(self, ts: float, arr: np.ndarray) -> None:
        i, j = self.config.force_index, self.config.moment_index
        if arr.size <= max(i, j) or not np.isfinite(arr[[i, j]]).all():
            raise ValueError(f"force/torque needs finite entries {i} and {j} (got {arr.size} values)")
        with self._state_lock:
            self._force = (ts, float(arr[i]), float(arr[j]))

    def _depth_at(self, ts: float) -> float:
        with self._state_lock:
            hist = list(self._depths)
        if not hist:
            return math.nan
        t = np.array([h[0] for h in hist])
        v = np.array([h[1] for h in hist])
        if ts <= t[0] or ts >= t[-1] or len(hist) == 1:
            return float(v[np.argmin(np.abs(t - ts))])
        order = np.argsort(t, kind="stable")
        return float(np.interp(ts, t[order], v[order]))

    # ------------------------------------------------------------ processing
    def _process_loop(self) -> None:
        while not self._stop.is_set():
            with self._frames_cv:
                while not self._frames and not self._stop.is_set():
                    self._frames_cv.wait(0.1)
                if self._stop.is_set():
                    return
                msg, t_received = self._frames.pop()  # newest
                while self._frames:  # anything older is stale
                    self._frames.popleft()
                    self.stats["frames_dropped"] += 1
            try:
                self._process(msg, t_received)
            except Exception as exc:  # the service must outlive any one frame
                log.exception("frame failed")
                self._on_event("error", f"frame failed: {type(exc).__name__}: {exc}")

    def _process(self, msg, t_received: float) -> None:
        cfg, est = self.config, self._est
        self._n_frame += 1
        depth = self._depth_at(msg.timestamp)
        row = {"frame": self._n_frame, "wall_time_s": f"{time.time():.6f}", "igtl_timestamp_s": f"{msg.timestamp:.6f}",
               "depth_m": depth}
        reason = ""
        waiting = False
        defl_meas, conf, found = math.nan, 0.0, False
        M = _ras_matrix(msg)
        frame = msg.image.reshape(msg.image.shape[-2:]) if msg.image.ndim == 3 and msg.image.shape[0] == 1 else None
        sx, sy = (float(np.linalg.norm(M[:3, c])) * 1e-3 for c in (0, 1))
        if frame is None:
            reason = "image is not one 2-D frame"
        elif not np.isfinite(M).all() or not (0 < sx <= 0.01 and 0 < sy <= 0.01):
            reason = "image spacing must be in (0, 10] mm"
        elif not math.isfinite(depth):
            reason = "no insertion depth received yet"
        elif cfg.probe == "fixed" and depth < cfg.probe_depth - _PLANE_TOL:
            waiting = True
            reason = (f"waiting for the tip to reach the probe plane at {cfg.probe_depth * 1e3:.1f} mm "
                      f"(depth {depth * 1e3:.1f} mm)")
        else:
            try:
                pos, conf = self._track(frame, (sx, sy))
            except ValueError as exc:
                pos, reason = None, f"tracker: {exc}"
            if pos is not None and conf >= cfg.min_confidence:
                found = True
                if self._axis_px is None:
                    self._axis_px = pos.copy()
                k = 0 if cfg.bend_axis == "x" else 1
                defl_meas = cfg.bend_sign * (pos[k] - self._axis_px[k]) * (sx, sy)[k]
            elif not reason:
                reason = f"no needle found (confidence {conf:.2f})"
        held = not found
        if found:
            est.depth = depth
            est.tip_deflection, est.tip_ras_mm, est.path_ras_mm = self._predict(M, (sx, sy), depth, defl_meas)
        elif waiting:
            self.stats["frames_waiting"] += 1
        else:
            self.stats["frames_held"] += 1
        self._publish(held, reason, conf, msg.timestamp, waiting)
        latency = time.perf_counter() - t_received
        self.latencies.append(latency)
        self.stats["frames_processed"] += 1
        if found:
            if cfg.probe == "fixed":
                self._observe_fixed(depth, defl_meas)
            else:
                self._observe(depth, defl_meas)
        if self.recorder is not None:
            tip = est.tip_ras_mm if est.tip_ras_mm is not None else (math.nan,) * 3
            fit = est.fit
            row.update(tracked_deflection_m=defl_meas, confidence=conf, found=int(found), held=int(held),
                       predicted_tip_deflection_m=est.tip_deflection, tip_r_mm=tip[0], tip_a_mm=tip[1], tip_s_mm=tip[2],
                       observations=len(self._bins), residual_rms_m=fit.residual_rms if fit is not None else "",
                       latency_s=f"{latency:.6f}", reason=reason)
            self.recorder.frame(row)

    def _track(self, frame: np.ndarray, spacing) -> tuple[np.ndarray | None, float]:
        """Track one frame from the last echo position: (centre px (x, y), confidence)."""
        cfg = self.config
        if self._echo_px is None:
            self._echo_px = np.asarray(find_needle(frame, cfg.needle_radius, spacing), dtype=float)
        tr = track(frame[None], spacing, cfg.needle_radius, start_px=self._echo_px,
                   axis_m=(0.0, 0.0), settings=cfg.tracker)
        conf = float(tr.confidence[0])
        confident = bool(tr.found[0]) and conf >= cfg.min_confidence
        if not confident and not self._echo_confirmed and cfg.start_px is None:
            self._echo_px = None  # never seen the needle yet (e.g. a fixed probe at the crossing): search again
        if not tr.found[0]:
            return None, conf
        pos = np.array([tr.x_px[0], tr.y_px[0]])
        if confident:
            self._echo_px = pos - np.array([0.0, cfg.needle_radius / spacing[1]])
            self._echo_confirmed = True
        return pos, conf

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

        def ras(v, d):
            p = self._axis_px.astype(float).copy()
            p[k] += cfg.bend_sign * v / spacing[k]
            return (M @ np.array([p[0], p[1], 0.0, 1.0]))[:3] + (d - plane) * 1e3 * normal

        tip_ras = ras(tip, depth)
        path_ras = None if grid is None else np.array([ras(v, d) for v, d in zip(path, grid)])
        return tip, tip_ras, path_ras

    def _observe(self, depth: float, defl: float) -> None:
        """Add an observation and refit when due."""
        cfg, est = self.config, self._est
        if depth < cfg.min_observation_depth or depth > cfg.model.needle.length:
            return
        q = cfg.tip_load
        reach = reachable_deflection(cfg.model, q, depth)
        if not 0 < math.copysign(1, q) * defl < 0.98 * abs(reach):
            return  # not reachable by any k0 >= 0 (noise at shallow depth): not an observation
        b = int(depth // cfg.observation_bin)
        acc = self._bins.setdefault(b, [0.0, 0.0, 0])
        acc[0] += depth
        acc[1] += defl
        acc[2] += 1
        if est.fit is not None and depth - est.fit_depth < cfg.refit_step:
            return
        obs = self.observations
        try:
            est.fit = identify(cfg.model, q, obs, k1=cfg.k1 if cfg.k1 is not None or len(obs) > 1 else None)
            est.fit_depth = depth
            self.stats["refits"] += 1
            self._update_interval()
        except ValueError as exc:
            self.stats["refit_failures"] += 1
            log.warning("identification failed: %s", exc)

    def _observe_fixed(self, depth: float, offset: float) -> None:
        """Fixed probe: add a shaft observation (insertion depth, offset at the plane) and refit when due.

        The first fit comes from the crossing frame, a tip observation at the
        plane (:func:`identify`); later ones from all binned shaft offsets
        (:func:`identify_fixed_plane`), warm-started from the previous fit.
        """
        cfg, est = self.config, self._est
        plane, q = cfg.probe_depth, cfg.tip_load
        if depth > cfg.model.needle.length:
            return
        depth = max(depth, plane)
        b = int(depth // cfg.observation_bin)
        acc = self._bins.setdefault(b, [0.0, 0.0, 0])
        acc[0] += depth
        acc[1] += offset
        acc[2] += 1
        try:
            if est.fit is None:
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
                start = (prev.k0, prev.k1) if prev.method == "fixed-plane-least-squares" else None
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
        if cfg.deflection_sd is None or est.fit.method.startswith("fixed-plane"):
            return
        lo, hi = est.fit.tip_path_interval(cfg.final_depth, cfg.deflection_sd)
        est.final_interval = (float(lo), float(hi))

    # ------------------------------------------------------------ publishing
    def _publish(self, held: bool, reason: str, conf: float, ts: float, waiting: bool = False) -> None:
        cfg, est, d = self.config, self._est, self.config.devices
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
        fit = est.fit
        status = {
            "held": int(held),
            "observations": len(self._bins),
            "depth_mm": round(est.depth * 1e3, 3) if math.isfinite(est.depth) else "nan",
            "tip_deflection_mm": round(est.tip_deflection * 1e3, 4) if math.isfinite(est.tip_deflection) else "nan",
            "confidence": round(conf, 3),
            "residual_mm": round(fit.residual_rms * 1e3, 4) if fit is not None else "nan",
            "k0": f"{fit.k0:.6g}" if fit is not None else "nan",
            "k1": f"{fit.k1:.6g}" if fit is not None else "nan",
            "basis": "model" if fit is not None else ("measured" if est.tip_ras_mm is not None else "none"),
            "dropped": self.stats["frames_dropped"],
        }
        if est.final_interval is not None:
            status["final_depth_mm"] = round(cfg.final_depth * 1e3, 3)
            status["final_tip_mm"] = round(float(fit.tip_path(cfg.final_depth)) * 1e3, 4)
            status["final_low_mm"], status["final_high_mm"] = (
                round(v * 1e3, 4) if math.isfinite(v) else "nan" for v in est.final_interval
            )
        if cfg.probe == "fixed":
            status["probe_depth_mm"] = round(cfg.probe_depth * 1e3, 3)
            status["waiting"] = int(waiting)
        if reason:
            status["reason"] = reason.replace(";", ",")
        vs = self._virtual_sensor()
        if vs is not None:
            status["virtual_sensor_mm"] = round(vs * 1e3, 4)
            msgs.append(pyigtl.StringMessage(f"{vs * 1e3:.4f}", timestamp=ts, device_name=d.virtual_sensor))
        text = "; ".join(f"{k}={v}" for k, v in status.items())
        msgs.append(pyigtl.StringMessage(text, timestamp=ts, device_name=d.status))
        data = b"".join(m.pack() for m in msgs)
        link = self.sink if self.sink is not None else self.source
        if link.send(data):
            self.stats["published"] += len(msgs)
        else:
            self.stats["publish_failed"] += len(msgs)
        if self.recorder is not None:
            for m in msgs:
                self.recorder.message("out", m.message_type, m.device_name, ts, _payload(m))

    def _virtual_sensor(self) -> float | None:
        with self._state_lock:
            force = self._force
        if force is None or not math.isfinite(self._est.depth):
            return None
        from ..sensing.virtual_sensor import estimate_tip_deflection

        nd = self.config.model.needle
        r = estimate_tip_deflection(force[1], force[2], self._est.depth, model=1, needle_length=nd.length,
                                    flexural_rigidity=nd.flexural_rigidity, sensor_offset=self.config.sensor_offset)
        return float(np.asarray(r.tip_deflection))


def _ras_matrix(msg) -> np.ndarray:
    """The IMAGE's IJK-to-RAS matrix (mm); LPS images are turned to RAS."""
    m = np.asarray(msg.ijk_to_world_matrix, dtype=float).copy()
    if getattr(msg, "world_coordinate_system", "ras") == "lps":
        m[:2, :] *= -1.0
    return m


def _payload(m) -> str:
    t = m.message_type
    if t == "TRANSFORM":
        return " ".join(f"{v:.9g}" for v in np.asarray(m.matrix).ravel())
    if t == "POINT":
        return " ".join(f"{v:.6f}" for v in np.asarray(m.positions).ravel())
    if t == "POLYDATA":
        return json.dumps(np.round(np.asarray(m.points, float), 4).tolist())
    if t == "STRING":
        return m.string
    return t


# ====================================================================== replay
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
