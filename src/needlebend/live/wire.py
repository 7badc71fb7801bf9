"""OpenIGTLink bytes: the 58-byte header, CRC-64, message codecs and the stream parser (no sockets).

The header (big-endian) is: version u16, type char[12], device name char[20],
timestamp u64 (seconds in the high 32 bits, fraction of a second in the low
32 bits), body size u64 and the CRC-64 (ECMA-182) of the body. Text fields
are NUL-padded; they are read up to their first NUL (what follows a NUL is
padding, whatever its bytes).

:mod:`pyigtl` packs and unpacks IMAGE, TRANSFORM, STRING, POINT and
POSITION; NDARRAY, which pyigtl lacks, is :class:`NdArrayMessage` here, and
POLYDATA is decoded by :func:`decode_polydata` (pyigtl's decoder is
unfinished).
"""

from __future__ import annotations

import dataclasses
import json
import struct
from dataclasses import dataclass

import numpy as np
import pyigtl
from pyigtl.messages import CRC64, MessageBase

__all__ = [
    "HEADER",
    "MAX_BODY_BYTES",
    "MalformedMessage",
    "NdArrayMessage",
    "PolyData",
    "StreamReader",
    "decode_message",
    "decode_polydata",
    "encode_message",
    "parse_header",
    "payload_text",
    "ras_matrix",
]

HEADER = struct.Struct("> H 12s 20s I I Q Q")  # OpenIGTLink header, 58 bytes
MAX_BODY_BYTES = 64 * 1024 * 1024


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
    """A decoded POLYDATA: points (n, 3) and the polylines as index arrays.

    ``device_name`` and ``timestamp`` (s) come from the message header
    (:func:`decode_message` sets them; :func:`decode_polydata` of a bare body
    leaves them empty).
    """

    points: np.ndarray
    lines: list
    device_name: str = ""
    timestamp: float = 0.0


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
    try:  # NUL-terminated text: what follows the first NUL is padding, whatever its bytes
        mtype = mtype.split(b"\0", 1)[0].decode("ascii").rstrip(" \t\r\n")
        dev = dev.split(b"\0", 1)[0].decode("utf-8").rstrip(" \t\r\n")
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
        return dataclasses.replace(pd, device_name=fields["device_name"], timestamp=fields["timestamp"])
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


def ras_matrix(msg) -> np.ndarray:
    """The IMAGE's IJK-to-RAS matrix (mm); LPS images are turned to RAS."""
    m = np.asarray(msg.ijk_to_world_matrix, dtype=float).copy()
    if getattr(msg, "world_coordinate_system", "ras") == "lps":
        m[:2, :] *= -1.0
    return m


def payload_text(m) -> str:
    """A message's content as one line of text (the recording's ``payload`` column)."""
    t = m.message_type
    if t == "TRANSFORM":
        return " ".join(f"{v:.9g}" for v in np.asarray(m.matrix).ravel())
    if t == "POINT":
        return " ".join(f"{v:.6f}" for v in np.asarray(m.positions).ravel())
    if t == "POLYDATA":
        return json.dumps(np.round(np.asarray(m.points, float), 4).tolist())
    if t == "STRING":
        return m.string
    if t == "NDARRAY":
        return " ".join(f"{v:.9g}" for v in np.asarray(m.array, dtype=float).ravel())
    return t
