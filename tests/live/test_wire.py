"""OpenIGTLink bytes: header, CRC, codecs and the stream parser (no sockets)."""

from __future__ import annotations

import numpy as np
import pytest
import pyigtl
from pyigtl.messages import CRC64

import raw_peer
from needlebend.live import (
    DeviceNames,
    MalformedMessage,
    NdArrayMessage,
    PolyData,
    StreamReader,
    decode_message,
    parse_depth_text,
    parse_host_port,
)
from _scene import config, image_matrix


def decode_all(data: bytes) -> list:
    reader = StreamReader()
    reader.feed(data)
    return [decode_message(f, b) for f, b in reader.messages()]


def test_crc64_of_the_independent_peer_is_the_ecma_check_value():
    assert raw_peer.crc64(b"123456789") == 0x6C40DF5F0B497347  # CRC-64/ECMA-182 check value
    body = bytes(range(256)) * 3
    assert raw_peer.crc64(body) == CRC64(body)


def test_ndarray_round_trip_and_depth_text():
    msg = NdArrayMessage(np.array([1.0, -2.5, 3.0]), timestamp=5.0, device_name="ForceTorque")
    back, = decode_all(msg.pack())
    np.testing.assert_array_equal(back.array, [1.0, -2.5, 3.0])
    assert parse_depth_text("52.5") == pytest.approx(0.0525)
    assert parse_depth_text(" 52.5 mm") == pytest.approx(0.0525)
    assert parse_depth_text("0.05 m") == pytest.approx(0.05)
    with pytest.raises(ValueError):
        parse_depth_text("nan")


def test_polydata_declares_device_and_timestamp():
    pts = np.array([[0, 0, 0], [1, 2, 3], [4, 5, 6]], dtype=np.float32)
    msg = pyigtl.PolyDataMessage(points=pts, lines=np.array([3, 0, 1, 2], dtype=np.uint32), timestamp=12.5,
                                 device_name="PredictedPath")
    pd, = decode_all(msg.pack())
    assert isinstance(pd, PolyData)
    assert pd.device_name == "PredictedPath" and pd.timestamp == pytest.approx(12.5)
    np.testing.assert_allclose(pd.points, pts)
    assert [list(line) for line in pd.lines] == [[0, 1, 2]]


def test_independent_peer_messages_decode_as_sent():
    m = image_matrix(0.03)
    img = (np.arange(12 * 16) % 251).astype(np.uint8).reshape(12, 16)
    data = raw_peer.image(img, m, timestamp=7.25) + raw_peer.depth_transform(0.031, timestamp=7.5)
    data += raw_peer.string("31.0", timestamp=8.0)
    im, tr, st = decode_all(data)
    np.testing.assert_array_equal(im.image.reshape(12, 16), img)
    np.testing.assert_allclose(im.ijk_to_world_matrix, m, atol=1e-5)
    assert im.timestamp == pytest.approx(7.25) and im.device_name == "Image_Reference"
    assert tr.matrix[1, 3] == pytest.approx(31.0) and st.string == "31.0"


def test_bad_header_and_names_are_one_line_errors():
    reader = StreamReader()
    reader.feed(b"\x00\x01" + b"\xff" * 56)
    with pytest.raises(MalformedMessage) as exc:
        list(reader.messages())
    assert exc.value.fatal and "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="20"):
        DeviceNames(image="A" * 21)
    with pytest.raises(ValueError, match="port"):
        parse_host_port("127.0.0.1:99999")
    with pytest.raises(ValueError, match="final_depth"):
        config(final_depth=0.5)


def test_names_are_read_up_to_the_first_nul():
    """Bytes after a name's NUL are padding (the reference library reads such names fine)."""
    data = raw_peer.message("STRING", b"InsertionDepth\0\xff\xfe junk", b"\x00\x03\x00\x0252")
    data += raw_peer.message("STRING\0\x01\x02", "Other", b"\x00\x03\x00\x01x")
    depth, other = decode_all(data)
    assert depth.device_name == "InsertionDepth" and depth.string == "52"
    assert other.device_name == "Other" and other.string == "x"
