"""Malformed image files, each built here: refused with one line naming the file, never expanded or followed.

Issue 12 items 19-22: a zlib bomb in a PLUS metafile, a decompression-bomb PNG,
ElementDataFile outside the header's folder, DimSize that disagrees with the
pixel block, a wrong CompressedDataSize.
"""

from __future__ import annotations

import struct
import warnings
import zlib

import numpy as np
import pytest

from needlebend.imaging.io import MAX_FRAME_PIXELS, ImageSequence, read_sequence, write_plus_metafile


def header(dims: str, extra: str = "", data_file: str = "LOCAL") -> bytes:
    text = (
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        f"{extra}DimSize = {dims}\nElementType = MET_UCHAR\nKinds = domain domain list\n"
        f"ElementDataFile = {data_file}\n"
    )
    return text.encode("latin-1")


def refused(path, match: str) -> str:
    """Read ``path``; it must raise one line naming the file and matching ``match``, without a warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=match) as exc:
            read_sequence(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(path) in msg
    return msg


def zlib_bomb(n_bytes: int, chunk: int = 1 << 20) -> bytes:
    """zlib stream of ``n_bytes`` zeros, built in chunks (never holding the expansion)."""
    c = zlib.compressobj(9)
    zeros = bytes(chunk)
    parts = [c.compress(zeros) for _ in range(n_bytes // chunk)]
    parts.append(c.flush())
    return b"".join(parts)


def test_zlib_bomb_in_a_small_frame_is_refused_without_expanding(tmp_path):
    bomb = zlib_bomb(20000 * 20000)  # 400 MB of zeros in ~400 kB
    p = tmp_path / "bomb.mha"
    p.write_bytes(header("8 8 1", f"CompressedData = True\nCompressedDataSize = {len(bomb)}\n") + bomb)
    refused(p, "expands beyond the 64 bytes DimSize declares")


def test_dimsize_of_a_bomb_is_refused_before_reading(tmp_path):
    p = tmp_path / "huge.mha"
    p.write_bytes(header("20000 20000 1", "CompressedData = True\n") + zlib.compress(b"\0" * 100))
    refused(p, f"larger than the maximum of {MAX_FRAME_PIXELS} pixels")
    p2 = tmp_path / "many.mha"
    p2.write_bytes(header("4096 4096 200") + b"\0" * 10)
    refused(p2, "exceed the maximum of 2 GiB")


@pytest.mark.parametrize("compress", [False, True])
def test_more_frames_than_dimsize_is_refused(tmp_path, compress):
    frames = np.arange(3 * 4 * 5, dtype=np.uint8).reshape(3, 4, 5)
    pixels = frames.tobytes()
    extra = ""
    if compress:
        pixels = zlib.compress(pixels)
        extra = f"CompressedData = True\nCompressedDataSize = {len(pixels)}\n"
    p = tmp_path / "three.mha"
    p.write_bytes(header("5 4 2", extra) + pixels)  # says 2 frames, holds 3
    refused(p, "expands beyond|expected from DimSize")
    p.write_bytes(header("5 4 3", extra) + pixels)  # the honest header reads
    np.testing.assert_array_equal(read_sequence(p).frames, frames)


def test_wrong_compressed_data_size_is_refused(tmp_path):
    pixels = zlib.compress(bytes(range(20)))
    for size in (len(pixels) - 1, len(pixels) + 5, "abc"):
        p = tmp_path / "size.mha"
        p.write_bytes(header("5 4 1", f"CompressedData = True\nCompressedDataSize = {size}\n") + pixels)
        refused(p, "CompressedDataSize")


def test_truncated_or_trailing_compressed_data_is_refused(tmp_path):
    full = zlib.compress(bytes(range(20)))
    p = tmp_path / "cut.mha"
    p.write_bytes(header("5 4 1", "CompressedData = True\n") + full[:-4])
    refused(p, "truncated|corrupt")
    p.write_bytes(header("5 4 1", "CompressedData = True\n") + full + b"junk")
    refused(p, "follow the compressed pixel data")


@pytest.mark.parametrize("kind", ["absolute", "parent", "subfolder", "symlink"])
def test_element_data_file_is_confined_to_the_header_folder(tmp_path, kind):
    outside = tmp_path / "outside.raw"
    outside.write_bytes(bytes(20))
    folder = tmp_path / "dataset"
    folder.mkdir()
    (folder / "sub").mkdir()
    (folder / "sub" / "x.raw").write_bytes(bytes(20))
    name = {"absolute": str(outside), "parent": "../outside.raw", "subfolder": "sub/x.raw", "symlink": "link.raw"}[kind]
    if kind == "symlink":
        (folder / "link.raw").symlink_to(outside)
    p = folder / "frames.mhd"
    p.write_bytes(header("5 4 1", data_file=name))
    refused(p, "ElementDataFile")


def test_element_data_file_beside_the_header_reads(tmp_path):
    seq = ImageSequence.make(np.arange(40, dtype=np.uint8).reshape(2, 4, 5), spacing_m=(1e-4, 1e-4))
    for compress in (False, True):
        path = write_plus_metafile(tmp_path / f"ok{compress}.mhd", seq, compress=compress)
        np.testing.assert_array_equal(read_sequence(path).frames, seq.frames)


def png_header_only(cols: int, rows: int) -> bytes:
    """A PNG whose IHDR declares cols x rows grey pixels and whose IDAT holds one row (a bomb's header)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", cols, rows, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(bytes(cols + 1))) + chunk(b"IEND", b"")


def test_decompression_bomb_png_is_one_line_without_pil_warning(tmp_path):
    p = tmp_path / "bomb.png"
    p.write_bytes(png_header_only(12000, 12000))
    refused(p, "12000x12000 px frame is larger than the maximum")


def test_bomb_tiff_is_refused(tmp_path):
    import tifffile

    p = tmp_path / "big.tif"
    # a real (sparse-free) tiff would need the pixels: a 9000 x 8000 frame is above the cap yet cheap as zeros
    tifffile.imwrite(p, np.zeros((9000, 8000), dtype=np.uint8), compression="zlib")
    refused(p, "larger than the maximum")


@pytest.mark.parametrize(
    "content, match",
    [
        (b"", "header has no ElementDataFile"),
        (b"NDims = 3\nDimSize = a b c\nElementDataFile = LOCAL\n", "bad NDims/DimSize"),
        (b"NDims = 3\nDimSize = 0 4 1\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n", "empty image"),
        (b"NDims = 3\nDimSize = 4 4 1\nElementNumberOfChannels = x\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n", "ElementNumberOfChannels"),
        (b"\xff\xfe\xa8garbage\n", "header has no ElementDataFile"),
    ],
)
def test_garbage_headers_are_one_line(tmp_path, content, match):
    p = tmp_path / "bad.mha"
    p.write_bytes(content)
    refused(p, match)
