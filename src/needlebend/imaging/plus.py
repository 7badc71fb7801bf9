"""PLUS sequence files: MetaIO ``.mha``/``.mhd`` (own reader and writer) and ``.seq.nrrd`` (:mod:`pynrrd`).

See :mod:`.io` for why the metafile has its own parser. The reader trusts
nothing in the file: the pixel block must hold exactly the frames ``DimSize``
declares (no more, no fewer), ``CompressedDataSize`` must be the size of the
compressed block, decompression stops at the declared size (a zlib bomb is
refused, not expanded), ``DimSize`` itself is capped (:data:`.sequence.MAX_FRAME_PIXELS`,
:data:`.sequence.MAX_SEQUENCE_BYTES`), and ``ElementDataFile`` must name a
file in the header's own folder (no absolute path, no ``..``).
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Sequence

import numpy as np

from .sequence import (
    _DTYPE_TO_MET,
    _FRAME_FIELD,
    MET_TYPES,
    METAIO_SUFFIXES,
    ImageSequence,
    _placeholder_spacing,
    _to_grey,
    _unreadable,
    check_size,
)

__all__ = ["read_plus_metafile", "write_plus_metafile", "read_plus_nrrd", "write_plus_nrrd"]


# ------------------------------------------------------------------ PLUS metafile
def _parse_metaio_header(raw: bytes, path: Path) -> tuple[dict[str, str], dict[int, dict[str, str]], int]:
    """Header fields, per-frame fields and the byte offset of the pixel data.

    The header ends with the first line (``\\n``-terminated) whose name is
    ``ElementDataFile``; a line without ``=`` is skipped.
    """
    fields: dict[str, str] = {}
    frames: dict[int, dict[str, str]] = {}
    end = _header_end(raw)
    if end < 0:
        raise _unreadable(path, "header has no ElementDataFile line")
    for line in raw[:end].decode("latin-1").split("\n"):
        name, eq, value = line.partition("=")
        if not eq:
            continue
        name, value = name.strip(), value.strip()
        m = _FRAME_FIELD.match(name) if name.startswith("Seq_Frame") else None
        if m:
            frames.setdefault(int(m.group(1)), {})[m.group(2)] = value
        else:
            fields[name] = value
    return fields, frames, end + 1


def _header_end(raw: bytes) -> int:
    """Index of the ``\\n`` ending the first line named ``ElementDataFile``, or -1."""
    at = raw.find(b"ElementDataFile")
    while at >= 0:
        start, stop = raw.rfind(b"\n", 0, at) + 1, raw.find(b"\n", at)
        if stop < 0:
            return -1
        name, eq, _ = raw[start:stop].decode("latin-1").partition("=")
        if eq and name.strip() == "ElementDataFile":
            return stop
        at = raw.find(b"ElementDataFile", stop)
    return -1


def _frame_layout(kinds: list[str], sizes: list[int], path: Path) -> tuple[int, int, int, int]:
    """cols, rows, n frames, channels from MetaIO/NRRD kinds and sizes."""
    cols = rows = None
    depth, n, channels = 1, 1, 1
    spatial = []
    for kind, size in zip(kinds, sizes):
        k = kind.lower()
        if k == "domain" or k == "space":
            spatial.append(size)
        elif k in ("list", "time"):
            n = size
        elif k in ("vector", "rgb-color", "rgba-color", "3-color", "4-color"):
            channels = size
        else:
            spatial.append(size)
    if len(spatial) < 2:
        raise _unreadable(path, f"needs two image axes (kinds {kinds}, sizes {sizes})")
    cols, rows = spatial[0], spatial[1]
    if len(spatial) > 2:
        depth = int(np.prod(spatial[2:]))
    if depth != 1:
        raise _unreadable(path, f"3-D frames ({cols}x{rows}x{depth}) are not supported; 2-D frames only")
    return cols, rows, n, channels


def read_plus_metafile(path: str | Path) -> ImageSequence:
    """A PLUS sequence metafile: ``.mha`` (header + data) or ``.mhd`` + raw/zraw.

    Reads the MetaIO header (``NDims``, ``DimSize``, ``Kinds``,
    ``ElementType``, ``ElementSpacing``, ``Offset``, ``CompressedData``,
    ``ElementDataFile``) and the per-frame fields ``Seq_FrameNNNN_Timestamp``,
    ``Seq_FrameNNNN_<Name>Transform`` (16 numbers, row-major) with
    ``<Name>TransformStatus``, and ``Seq_FrameNNNN_ImageStatus``.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _unreadable(path, exc.strerror or "cannot open it") from None
    fields, per_frame, offset = _parse_metaio_header(raw, path)
    try:
        ndims = int(fields.get("NDims", "3"))
        sizes = [int(v) for v in fields["DimSize"].split()]
    except (KeyError, ValueError):
        raise _unreadable(path, "missing or bad NDims/DimSize") from None
    kinds = fields.get("Kinds", "").split() or (["domain"] * (ndims - 1) + ["list"] if ndims >= 3 else ["domain", "domain"])
    if len(kinds) != len(sizes):
        kinds = ["domain"] * (len(sizes) - 1) + ["list"] if len(sizes) >= 3 else ["domain"] * len(sizes)
    cols, rows, n, _ = _frame_layout(kinds, sizes, path)
    try:
        channels = int(fields.get("ElementNumberOfChannels", "1"))
    except ValueError:
        raise _unreadable(path, f"bad ElementNumberOfChannels {fields['ElementNumberOfChannels']!r}") from None
    etype = fields.get("ElementType", "")
    if etype not in MET_TYPES:
        raise _unreadable(path, f"unsupported ElementType {etype!r}")
    msb = fields.get("BinaryDataByteOrderMSB", fields.get("ElementByteOrderMSB", "False")).lower() == "true"
    dtype = np.dtype(MET_TYPES[etype]).newbyteorder(">" if msb else "<")
    if fields.get("BinaryData", "True").lower() != "true":
        raise _unreadable(path, "only binary pixel data (BinaryData = True) is supported")
    need = check_size(path, n, rows, cols, channels * dtype.itemsize)
    blob = _data_block(path, fields["ElementDataFile"], raw, offset)
    if fields.get("CompressedData", "False").lower() == "true":
        blob = _inflate(path, blob, fields.get("CompressedDataSize", "").strip(), need)
    if len(blob) != need:
        raise _unreadable(
            path,
            f"pixel data is {len(blob)} bytes, {need} expected from DimSize ({n} frames of {cols}x{rows}, "
            f"{channels * dtype.itemsize} bytes a pixel)",
        )
    arr = np.frombuffer(blob, dtype=dtype).reshape(n, rows, cols, channels).astype(dtype.newbyteorder("="))
    frames = arr[..., 0] if channels == 1 else np.stack([_to_grey(a, str(path)) for a in arr])
    spacing = None
    if "ElementSpacing" in fields:
        sp = [float(v) for v in fields["ElementSpacing"].split()]
        if len(sp) >= 2:
            spacing = _placeholder_spacing(sp[0], sp[1])
    origin = (0.0, 0.0)
    if "Offset" in fields:
        off = [float(v) for v in fields["Offset"].split()]
        if len(off) >= 2:
            origin = (off[0] * 1e-3, off[1] * 1e-3)
    return _with_frame_fields(frames, per_frame, fields, spacing, origin, path, status_key="ImageStatus")


def _data_block(path: Path, data_file: str, raw: bytes, offset: int) -> bytes:
    """The pixel block: after the header (``LOCAL``) or a file in the header's own folder.

    ``ElementDataFile`` may only name a file beside the header: an absolute
    path, a ``..`` or a link leading out of the folder is refused (a dataset
    never reads files outside itself).
    """
    if data_file == "LOCAL":
        return memoryview(raw)[offset:]  # a view: the block is not copied before it is decoded
    name = Path(data_file)
    if not data_file or name.is_absolute() or data_file.startswith(("/", "\\")) or ".." in name.parts or len(name.parts) != 1:
        raise _unreadable(path, f"ElementDataFile {data_file!r} must name a file in the header's own folder")
    folder = path.parent.resolve()
    data_path = (path.parent / name).resolve()
    if data_path.parent != folder:
        raise _unreadable(path, f"ElementDataFile {data_file!r} leads outside the header's folder")
    if not data_path.is_file():
        raise _unreadable(path, f"its data file {data_file!r} is missing")
    return data_path.read_bytes()


def _inflate(path: Path, blob: bytes, declared: str, need: int) -> bytes:
    """zlib-decompress at most ``need`` + 1 bytes: more than DimSize declares is refused, never expanded."""
    if declared:
        try:
            size = int(declared)
        except ValueError:
            raise _unreadable(path, f"bad CompressedDataSize {declared!r}") from None
        if size != len(blob):
            raise _unreadable(path, f"CompressedDataSize is {size} bytes but the compressed block holds {len(blob)}")
    inflater = zlib.decompressobj()
    try:
        out = inflater.decompress(blob, need + 1)
    except zlib.error as exc:
        raise _unreadable(path, f"compressed pixel data is corrupt ({exc})") from None
    if len(out) > need or inflater.unconsumed_tail:
        raise _unreadable(path, f"compressed pixel data expands beyond the {need} bytes DimSize declares")
    if not inflater.eof:
        raise _unreadable(path, f"compressed pixel data is truncated ({len(out)} of {need} bytes)")
    if inflater.unused_data:
        raise _unreadable(path, f"{len(inflater.unused_data)} bytes follow the compressed pixel data")
    return out


def _with_frame_fields(frames, per_frame, fields, spacing, origin, path, status_key) -> ImageSequence:
    n = frames.shape[0]
    ts = None
    if per_frame and all("Timestamp" in per_frame.get(i, {}) for i in range(n)):
        ts = np.array([float(per_frame[i]["Timestamp"]) for i in range(n)])
    names = sorted({k[: -len("Transform")] for f in per_frame.values() for k in f if k.endswith("Transform")})
    transforms, ok = {}, {}
    for name in names:
        m = np.full((n, 4, 4), np.nan)
        st = np.zeros(n, dtype=bool)
        for i in range(n):
            text = per_frame.get(i, {}).get(name + "Transform")
            if text is None:
                continue
            vals = [float(v) for v in text.split()]
            if len(vals) != 16:
                raise _unreadable(path, f"frame {i} {name}Transform has {len(vals)} numbers, 16 expected")
            m[i] = np.reshape(vals, (4, 4))
            st[i] = per_frame[i].get(name + "TransformStatus", "OK").upper() == "OK"
        transforms[name], ok[name] = m, st
    frame_ok = np.array([per_frame.get(i, {}).get(status_key, "OK").upper() == "OK" for i in range(n)])
    keep = {k: v for k, v in fields.items() if k != "ElementDataFile"}
    return ImageSequence.make(
        frames,
        spacing_m=spacing,
        origin_m=origin,
        timestamps_s=ts,
        transforms_mm=transforms,
        transform_ok=ok,
        frame_ok=frame_ok,
        fields=keep,
        source=str(path),
    )


def _format_number(x: float) -> str:
    """Shortest text that reads back as the same float (integers without '.0')."""
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else repr(x)


def _frame_field_lines(seq: ImageSequence, sep: str) -> list[str]:
    lines = []
    for i in range(seq.n_frames):
        tag = f"Seq_Frame{i:04d}_"
        lines.append(f"{tag}FrameNumber{sep}{i}")
        if seq.timestamps_s is not None:
            lines.append(f"{tag}Timestamp{sep}{_format_number(seq.timestamps_s[i])}")
            lines.append(f"{tag}UnfilteredTimestamp{sep}{_format_number(seq.timestamps_s[i])}")
        for name, m in seq.transforms_mm.items():
            if np.all(np.isfinite(m[i])):
                lines.append(f"{tag}{name}Transform{sep}" + " ".join(_format_number(v) for v in m[i].ravel()))
            lines.append(f"{tag}{name}TransformStatus{sep}" + ("OK" if seq.transform_ok[name][i] else "INVALID"))
        lines.append(f"{tag}ImageStatus{sep}" + ("OK" if seq.frame_ok[i] else "INVALID"))
    return lines


def _check_writable(path: Path, overwrite: bool, protect: Sequence[Path] = ()) -> None:
    if path.exists() and not overwrite:
        raise ValueError(f"{str(path)!r} exists; pass overwrite=True to replace it")
    if path.exists() and path.is_dir():
        raise ValueError(f"{str(path)!r} is a directory")
    for p in protect:
        if p.exists() and path.exists() and path.resolve() == p.resolve():
            raise ValueError(f"{str(path)!r} is an input file; it is never overwritten")


def write_plus_metafile(
    path: str | Path, seq: ImageSequence, *, compress: bool = False, overwrite: bool = False
) -> Path:
    """Write ``seq`` as a PLUS sequence metafile (``.mha``, or ``.mhd`` + ``.raw``/``.zraw``).

    Header as PLUS writes it (``ObjectType``, ``NDims = 3``, ``Kinds = domain
    domain list``, ``ElementSpacing`` in mm -- ``1 1 1`` when ``seq`` has no
    spacing --, ``Offset``, ``UltrasoundImageOrientation = MF``) and per
    frame ``FrameNumber``, ``Timestamp``, every transform with its status,
    and ``ImageStatus``. ``compress`` stores the pixels zlib-compressed.

    Returns the header path. Raises ValueError if a target exists (unless
    ``overwrite``) or the suffix is not .mha/.mhd.
    """
    path = Path(path)
    suf = path.suffix.lower()
    if suf not in METAIO_SUFFIXES:
        raise ValueError(f"PLUS metafile name must end in .mha or .mhd (got {str(path)!r})")
    data_path = path.with_suffix(".zraw" if compress else ".raw") if suf == ".mhd" else None
    _check_writable(path, overwrite)
    if data_path is not None:
        _check_writable(data_path, overwrite)
    frames = np.ascontiguousarray(seq.frames)
    key = frames.dtype.newbyteorder("<").str[1:]
    if key not in _DTYPE_TO_MET:
        raise ValueError(f"frames dtype {frames.dtype} has no MetaIO element type (use uint8, int16, uint16, float32, ...)")
    n, rows, cols = frames.shape
    pixels = frames.astype(frames.dtype.newbyteorder("<"), copy=False).tobytes()
    if compress:
        pixels = zlib.compress(pixels)
    sx, sy = (1.0, 1.0) if seq.spacing_m is None else (seq.spacing_m[0] * 1e3, seq.spacing_m[1] * 1e3)
    ox, oy = seq.origin_m[0] * 1e3, seq.origin_m[1] * 1e3
    g = "{:.12g}".format
    head = [
        "ObjectType = Image",
        "NDims = 3",
        "AnatomicalOrientation = RAI",
        "BinaryData = True",
        "BinaryDataByteOrderMSB = False",
        "CenterOfRotation = 0 0 0",
        f"CompressedData = {'True' if compress else 'False'}",
    ]
    if compress:
        head.append(f"CompressedDataSize = {len(pixels)}")
    head += [
        f"DimSize = {cols} {rows} {n}",
        "ElementNumberOfChannels = 1",
        f"ElementSpacing = {g(sx)} {g(sy)} 1",
        f"ElementType = {_DTYPE_TO_MET[key]}",
        "Kinds = domain domain list",
        f"Offset = {g(ox)} {g(oy)} 0",
        "TransformMatrix = 1 0 0 0 1 0 0 0 1",
        f"UltrasoundImageOrientation = {seq.fields.get('UltrasoundImageOrientation', 'MF')}",
        f"UltrasoundImageType = {seq.fields.get('UltrasoundImageType', 'BRIGHTNESS')}",
    ]
    head += _frame_field_lines(seq, " = ")
    head.append(f"ElementDataFile = {'LOCAL' if data_path is None else data_path.name}")
    text = ("\n".join(head) + "\n").encode("latin-1")
    if data_path is None:
        path.write_bytes(text + pixels)
    else:
        data_path.write_bytes(pixels)
        path.write_bytes(text)
    return path


# ------------------------------------------------------------------ PLUS NRRD
def read_plus_nrrd(path: str | Path) -> ImageSequence:
    """A PLUS ``.seq.nrrd`` (or any 2-D + list NRRD) via :mod:`pynrrd`.

    Spacing from the norms of the image axes' ``space directions``, origin
    from ``space origin`` (mm, PLUS's unit); per-frame fields
    ``Seq_FrameNNNN_...:=`` as for the metafile (image status ``Status``).
    """
    import nrrd

    path = Path(path)
    with open(path, "rb") as fh:
        header = nrrd.read_header(fh)
    sizes = [int(v) for v in header["sizes"]]
    detached = header.get("data file", header.get("datafile"))
    if detached is not None:
        _data_block(path, str(detached), b"", 0)  # only a file beside the header; raises otherwise
    item = np.dtype(nrrd.reader._determine_datatype(header)).itemsize if "type" in header else 1
    check_size(path, int(np.prod(sizes[2:])) if len(sizes) > 2 else 1, sizes[1] if len(sizes) > 1 else 1, sizes[0], item)
    data, header = nrrd.read(str(path), index_order="C")
    kinds = [str(k).lower() for k in header.get("kinds", [])]
    if len(kinds) != len(sizes):
        kinds = ["domain"] * (len(sizes) - 1) + ["list"] if len(sizes) >= 3 else ["domain"] * len(sizes)
    cols, rows, n, _ = _frame_layout(kinds, sizes, path)
    # C-order data has the header's axes reversed; put the frame axis first and colour last
    arr = np.asarray(data)
    axes = kinds[::-1]
    frame_axis = next((i for i, k in enumerate(axes) if k in ("list", "time")), None)
    if frame_axis is None:
        arr, axes = arr[None], ["list", *axes]
    else:
        arr = np.moveaxis(arr, frame_axis, 0)
        axes = [axes[frame_axis]] + [k for i, k in enumerate(axes) if i != frame_axis]
    colour = [i for i, k in enumerate(axes) if k not in ("list", "time", "domain", "space")]
    if colour:
        arr = np.moveaxis(arr, colour[0], -1).reshape(n, rows, cols, -1)
        frames = np.stack([_to_grey(a, str(path)) for a in arr])
    else:
        frames = arr.reshape(n, rows, cols)
    spacing = None
    dirs = header.get("space directions")
    if dirs is not None:
        norms = [float(np.linalg.norm(d)) for d in np.asarray(dirs, dtype=float) if np.all(np.isfinite(d))]
        if len(norms) >= 2:
            spacing = _placeholder_spacing(norms[0], norms[1])
    origin = (0.0, 0.0)
    org = header.get("space origin")
    if org is not None and len(org) >= 2 and np.all(np.isfinite(org[:2])):
        origin = (float(org[0]) * 1e-3, float(org[1]) * 1e-3)
    per_frame: dict[int, dict[str, str]] = {}
    fields: dict[str, str] = {}
    for k, v in header.items():
        m = _FRAME_FIELD.match(str(k))
        if m:
            per_frame.setdefault(int(m.group(1)), {})[m.group(2)] = str(v).strip()
        elif isinstance(v, str):
            fields[str(k)] = v
    return _with_frame_fields(frames, per_frame, fields, spacing, origin, path, status_key="Status")


def write_plus_nrrd(path: str | Path, seq: ImageSequence, *, compress: bool = True, overwrite: bool = False) -> Path:
    """Write ``seq`` as a PLUS-style ``.seq.nrrd`` with :mod:`pynrrd` (gzip unless ``compress=False``)."""
    import nrrd

    path = Path(path)
    if not path.name.lower().endswith(".nrrd"):
        raise ValueError(f"NRRD file name must end in .nrrd (got {str(path)!r})")
    _check_writable(path, overwrite)
    n, rows, cols = seq.frames.shape
    sx, sy = (1.0, 1.0) if seq.spacing_m is None else (seq.spacing_m[0] * 1e3, seq.spacing_m[1] * 1e3)
    header = {
        "type": seq.frames.dtype.name,
        "dimension": 3,
        "space dimension": 2,
        "sizes": np.array([cols, rows, n]),
        "kinds": ["domain", "domain", "list"],
        "space directions": np.array([[sx, 0.0], [0.0, sy], [np.nan, np.nan]]),
        "space origin": np.array([seq.origin_m[0] * 1e3, seq.origin_m[1] * 1e3]),
        "encoding": "gzip" if compress else "raw",
        "ultrasound image orientation": seq.fields.get("UltrasoundImageOrientation", "MF"),
        "ultrasound image type": seq.fields.get("UltrasoundImageType", "BRIGHTNESS"),
    }
    for line in _frame_field_lines(seq, ":="):
        k, v = line.split(":=", 1)
        header[k.replace("ImageStatus", "Status")] = v
    nrrd.write(str(path), np.ascontiguousarray(seq.frames), header, index_order="C")
    return path
