"""A minimal OpenIGTLink peer on plain sockets, written from the protocol specification.

Independent of pyigtl and of needlebend.live.wire (a second implementation to
test against): its own header packing, CRC-64 (ECMA-182), TRANSFORM, STRING,
NDARRAY and IMAGE bodies, and a reader for the replies. It can do what
well-behaved libraries never do: timestamps of 0, device names with bytes
after the NUL, a server that accepts and drops at once, bursts.

Header (58 bytes, big-endian): version u16, type char[12], device name
char[20], timestamp u64 (seconds in the high 32 bits, 2^-32 s in the low 32),
body size u64, CRC-64 of the body u64.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np

_POLY = 0x42F0E1EBA9EA3693  # ECMA-182, not reflected, initial value 0, no final xor
_MASK = (1 << 64) - 1


def _crc_table():
    table = []
    for byte in range(256):
        crc = byte << 56
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) & _MASK if crc & (1 << 63) else (crc << 1) & _MASK
        table.append(crc)
    return table


_TABLE = _crc_table()


def crc64(data: bytes) -> int:
    crc = 0
    for b in data:
        crc = (_TABLE[((crc >> 56) ^ b) & 0xFF] ^ (crc << 8)) & _MASK
    return crc


def message(mtype: str, device, body: bytes, timestamp: float = 0.0, crc: int | None = None) -> bytes:
    """Header + body. ``device`` may be bytes (sent as given, padded with NULs to 20)."""
    dev = device if isinstance(device, bytes) else device.encode("ascii")
    sec = int(timestamp)
    frac = int(round((timestamp - sec) * 2**32)) & 0xFFFFFFFF
    head = struct.pack(">H12s20sQQQ", 1, mtype.encode("ascii"), dev, (sec << 32) | frac, len(body),
                       crc64(body) if crc is None else crc)
    return head + body


def transform(matrix, device="NeedleToReference", timestamp: float = 0.0) -> bytes:
    """TRANSFORM body: the upper 3x4 of the matrix, column by column, float32."""
    m = np.asarray(matrix, dtype=float)
    vals = [m[r, c] for c in range(4) for r in range(3)]
    return message("TRANSFORM", device, struct.pack(">12f", *vals), timestamp)


def depth_transform(depth_m: float, device="NeedleToReference", timestamp: float = 0.0) -> bytes:
    """The needle base moved ``depth_m`` along +y (the tests' insertion axis), mm on the wire."""
    m = np.eye(4)
    m[1, 3] = depth_m * 1e3
    return transform(m, device, timestamp)


def string(text: str, device="InsertionDepth", timestamp: float = 0.0) -> bytes:
    """STRING body: encoding (3 = US-ASCII), length, bytes."""
    raw = text.encode("ascii")
    return message("STRING", device, struct.pack(">HH", 3, len(raw)) + raw, timestamp)


def image(pixels: np.ndarray, matrix_mm, device="Image_Reference", timestamp: float = 0.0) -> bytes:
    """IMAGE body (version 1) of one uint8 2-D frame in RAS.

    The header's matrix holds the i, j, k axes (direction times spacing) and
    the position of the image *centre*, not of the first pixel.
    """
    px = np.ascontiguousarray(pixels, dtype=np.uint8)
    rows, cols = px.shape
    m = np.asarray(matrix_mm, dtype=float)
    size = (cols, rows, 1)
    centre = m @ np.array([(cols - 1) / 2.0, (rows - 1) / 2.0, 0.0, 1.0])
    head = struct.pack(">HBBBB3H", 1, 1, 3, 1, 1, *size)
    head += struct.pack(">12f", *m[:3, 0], *m[:3, 1], *m[:3, 2], *centre[:3])
    head += struct.pack(">6H", 0, 0, 0, *size)
    return message("IMAGE", device, head + px.tobytes(), timestamp)


class Reply:
    """One received message: type, device, timestamp and body (STRING and TRANSFORM decoded)."""

    def __init__(self, mtype: str, device: str, timestamp: float, body: bytes):
        self.type, self.device, self.timestamp, self.body = mtype, device, timestamp, body

    @property
    def text(self) -> str:
        _enc, n = struct.unpack(">HH", self.body[:4])
        return self.body[4 : 4 + n].decode("utf-8")

    @property
    def status(self) -> dict:
        return dict(kv.split("=", 1) for kv in self.text.split("; "))

    @property
    def translation(self) -> np.ndarray:
        return np.array(struct.unpack(">12f", self.body[:48])[9:12])


class Peer:
    """A client connected to a listening service: send bytes, read replies."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 5.0):
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buf = b""

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def _next(self, deadline: float) -> Reply | None:
        while True:
            if len(self._buf) >= 58:
                _v, mt, dev, stamp, size, crc = struct.unpack(">H12s20sQQQ", self._buf[:58])
                if len(self._buf) >= 58 + size:
                    body = self._buf[58 : 58 + size]
                    self._buf = self._buf[58 + size :]
                    if crc64(body) != crc:
                        raise AssertionError(f"reply {mt!r} has a wrong CRC")
                    name = lambda b: b.split(b"\0", 1)[0].decode("ascii")  # noqa: E731
                    return Reply(name(mt), name(dev), (stamp >> 32) + (stamp & 0xFFFFFFFF) / 2**32, body)
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(1 << 20)
            except (socket.timeout, OSError):
                return None
            if not data:
                return None
            self._buf += data

    def receive(self, device: str, timeout: float = 5.0) -> Reply | None:
        """The next reply from ``device``, or None (timeout or closed)."""
        deadline = time.monotonic() + timeout
        while True:
            r = self._next(deadline)
            if r is None or r.device == device:
                return r

    def closed_by_peer(self, timeout: float = 5.0) -> bool:
        """True when the other side closes within ``timeout`` (replies are read and dropped)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = self.sock.recv(1 << 20)
            except socket.timeout:
                return False
            except OSError:
                return True
            if not data:
                return True
        return False

    def close(self) -> None:
        self.sock.close()


class FlappingServer:
    """A server that accepts every connection and closes it at once (bounded: stops by itself)."""

    def __init__(self, max_seconds: float = 10.0):
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(16)
        self.listener.settimeout(0.05)
        self.port = self.listener.getsockname()[1]
        self.accepted: list[float] = []
        self._stop = threading.Event()
        self._end = time.monotonic() + max_seconds
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set() and time.monotonic() < self._end:
            try:
                conn, _ = self.listener.accept()
            except (socket.timeout, OSError):
                continue
            self.accepted.append(time.monotonic())
            conn.close()

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)
        self.listener.close()
