r"""Reading and writing needle image sequences.

One entry point, :func:`read_sequence`, turns files into an
:class:`ImageSequence` of grey-level frames with what the file says about
pixel spacing, timestamps and poses:

==========================  ===================================  =====================================
files                       reader                               spacing / time / poses from the file
==========================  ===================================  =====================================
``.png .jpg .bmp .gif``     :mod:`imageio` (one frame a file)    none
``.tif .tiff``              :mod:`tifffile` (multi-page = many)  none
``.mp4 .avi .mov .mkv ...``  :mod:`imageio` + ``imageio-ffmpeg``  frame rate -> timestamps
``.dcm`` (or DICM magic)    :mod:`pydicom`, multi-frame too      PixelSpacing or the ultrasound region
                                                                 calibration; FrameTime(Vector)
``.mha .mhd`` (+ raw)       own reader (below)                   ElementSpacing, Offset; per-frame
                                                                 Timestamp, *Transform, ImageStatus
``.nrrd`` (``.seq.nrrd``)   :mod:`pynrrd`                        space directions / origin; the same
                                                                 per-frame fields
==========================  ===================================  =====================================

PLUS sequence metafiles (``.mha``/``.mhd``) are read and written by a small
own parser of the MetaIO text header plus the raw (optionally zlib) pixel
block, because no light, well-kept reader keeps PLUS's per-frame fields
(``Seq_Frame0000_ProbeToTrackerTransform = ...``): SimpleITK / ITK's
MetaImageIO would, but it is a ~50 MB dependency for a text header, and
:mod:`pynrrd` handles the NRRD variant with its key/value pairs.

Conventions
-----------
* Frames are (n, rows, cols) in their stored dtype; colour is converted to
  grey (:func:`skimage.color.rgb2gray`, back to the input's integer range).
* ``spacing_m`` is (x, y): between columns, between rows; ``origin_m`` is the
  position of pixel (0, 0). PLUS writes ``ElementSpacing = 1 1 1`` (and NRRD
  unit space directions) as a placeholder, keeping the calibration in the
  ImageToProbe transform, so spacing (1 mm, 1 mm) in a PLUS file is read as
  *not given* (``None``); a real 1 mm spacing must then be given by the user.
* PLUS transforms stay as in the file, 4x4 homogeneous with translations in
  mm (hence ``transforms_mm``); ``transform_ok`` holds their per-frame
  ``...TransformStatus == OK``. A transform missing in a frame is NaN there
  with status False.
* Images are kept in the stored orientation: PLUS's
  ``UltrasoundImageOrientation`` (e.g. ``MF``) is reported in ``fields``,
  not applied.
"""

from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping, Sequence

import numpy as np

__all__ = [
    "ImageSequence",
    "read_sequence",
    "read_plus_metafile",
    "read_plus_nrrd",
    "read_dicom",
    "write_plus_metafile",
    "write_plus_nrrd",
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".gif")
TIFF_SUFFIXES = (".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".mpg", ".mpeg", ".wmv", ".m4v", ".webm")
METAIO_SUFFIXES = (".mha", ".mhd")
NRRD_SUFFIXES = (".nrrd", ".nhdr")
DICOM_SUFFIXES = (".dcm", ".dicom")

#: MetaIO element types and numpy dtypes (little-endian unless MSB is set).
MET_TYPES = {
    "MET_CHAR": "i1",
    "MET_UCHAR": "u1",
    "MET_SHORT": "i2",
    "MET_USHORT": "u2",
    "MET_INT": "i4",
    "MET_UINT": "u4",
    "MET_LONG": "i4",
    "MET_ULONG": "u4",
    "MET_LONG_LONG": "i8",
    "MET_ULONG_LONG": "u8",
    "MET_FLOAT": "f4",
    "MET_DOUBLE": "f8",
}
_DTYPE_TO_MET = {"u1": "MET_UCHAR", "i1": "MET_CHAR", "u2": "MET_USHORT", "i2": "MET_SHORT",
                 "u4": "MET_UINT", "i4": "MET_INT", "f4": "MET_FLOAT", "f8": "MET_DOUBLE"}

_FRAME_FIELD = re.compile(r"^Seq_Frame(\d+)_(.+)$")


@dataclass(frozen=True)
class ImageSequence:
    """Grey-level frames and what their file says about them.

    Attributes
    ----------
    frames : (n, rows, cols) ndarray
        Read-only; stored dtype.
    spacing_m : (float, float) or None
        (x, y) pixel size in m, None where the file does not give it.
    origin_m : (float, float)
        Position of pixel (0, 0), m.
    timestamps_s : (n,) ndarray or None
        Per-frame time, s.
    transforms_mm : mapping name -> (n, 4, 4) ndarray
        PLUS per-frame transforms (``ProbeToTracker`` for the field
        ``ProbeToTrackerTransform``), translations in mm.
    transform_ok : mapping name -> (n,) bool ndarray
    frame_ok : (n,) bool ndarray
        PLUS ``ImageStatus == OK`` (all True for other formats).
    fields : mapping str -> str
        Other header fields as text (PLUS header, DICOM modality, ...).
    source : str
        What was read.
    """

    frames: np.ndarray
    spacing_m: tuple[float, float] | None = None
    origin_m: tuple[float, float] = (0.0, 0.0)
    timestamps_s: np.ndarray | None = None
    transforms_mm: Mapping[str, np.ndarray] = field(default_factory=dict)
    transform_ok: Mapping[str, np.ndarray] = field(default_factory=dict)
    frame_ok: np.ndarray | None = None
    fields: Mapping[str, str] = field(default_factory=dict)
    source: str = ""

    def __post_init__(self):
        fr = np.asarray(self.frames)
        if fr.ndim == 2:
            fr = fr[None]
        if fr.ndim != 3 or fr.shape[0] < 1:
            raise ValueError(f"frames must have shape (n, rows, cols) (got {fr.shape})")
        fr = _readonly(fr)
        object.__setattr__(self, "frames", fr)
        n = fr.shape[0]
        if self.spacing_m is not None:
            sp = tuple(float(v) for v in self.spacing_m)
            if len(sp) != 2 or not all(math.isfinite(v) and 0 < v <= 0.01 for v in sp):
                raise ValueError(f"spacing_m must be (x, y) in (0, 0.01] m (got {self.spacing_m!r})")
            object.__setattr__(self, "spacing_m", sp)
        org = tuple(float(v) for v in self.origin_m)
        if len(org) != 2 or not all(math.isfinite(v) for v in org):
            raise ValueError(f"origin_m must be (x, y) finite (got {self.origin_m!r})")
        object.__setattr__(self, "origin_m", org)
        if self.timestamps_s is not None:
            ts = np.asarray(self.timestamps_s, dtype=float)
            if ts.shape != (n,) or not np.all(np.isfinite(ts)):
                raise ValueError(f"timestamps_s must be {n} finite values (got shape {ts.shape})")
            object.__setattr__(self, "timestamps_s", _readonly(ts))
        tr = {}
        for name, m in self.transforms_mm.items():
            m = np.asarray(m, dtype=float)
            if m.shape != (n, 4, 4):
                raise ValueError(f"transforms_mm[{name!r}] must have shape ({n}, 4, 4) (got {m.shape})")
            tr[str(name)] = _readonly(m)
        object.__setattr__(self, "transforms_mm", MappingProxyType(tr))
        ok = {}
        for name in tr:
            st = self.transform_ok.get(name)
            st = np.all(np.isfinite(tr[name]), axis=(1, 2)) if st is None else np.asarray(st, dtype=bool)
            if st.shape != (n,):
                raise ValueError(f"transform_ok[{name!r}] must have shape ({n},) (got {st.shape})")
            ok[name] = _readonly(st)
        object.__setattr__(self, "transform_ok", MappingProxyType(ok))
        fo = np.ones(n, dtype=bool) if self.frame_ok is None else np.asarray(self.frame_ok, dtype=bool)
        if fo.shape != (n,):
            raise ValueError(f"frame_ok must have shape ({n},) (got {fo.shape})")
        object.__setattr__(self, "frame_ok", _readonly(fo))
        object.__setattr__(self, "fields", MappingProxyType({str(k): str(v) for k, v in self.fields.items()}))

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of one frame."""
        return int(self.frames.shape[1]), int(self.frames.shape[2])


def _readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view (the caller's own array stays writeable)."""
    v = np.asarray(a).view()
    v.setflags(write=False)
    return v


# ------------------------------------------------------------------ helpers
def _to_grey(img: np.ndarray, name: str) -> np.ndarray:
    """(rows, cols[, channels]) -> (rows, cols), keeping the integer range of the input."""
    a = np.asarray(img)
    if a.ndim == 2:
        return a
    if a.ndim == 3 and a.shape[-1] in (3, 4):
        from skimage.color import rgb2gray

        grey = rgb2gray(a[..., :3].astype(np.float64) / _full_scale(a.dtype))
        if np.issubdtype(a.dtype, np.integer):
            return np.round(grey * _full_scale(a.dtype)).astype(a.dtype)
        return grey
    if a.ndim == 3 and a.shape[-1] in (1, 2):
        return a[..., 0]
    raise ValueError(f"{name}: expected a grey or RGB image (got shape {a.shape})")


def _full_scale(dtype) -> float:
    return float(np.iinfo(dtype).max) if np.issubdtype(dtype, np.integer) else 1.0


def _suffix(path: Path) -> str:
    name = path.name.lower()
    if name.endswith(".seq.nrrd"):
        return ".nrrd"
    return path.suffix.lower()


def _is_dicom(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(132)
    except OSError:
        return False
    return len(head) == 132 and head[128:132] == b"DICM"


def _unreadable(path: Path, why: str) -> ValueError:
    return ValueError(f"cannot read {str(path)!r}: {why}")


def _placeholder_spacing(sx_mm: float, sy_mm: float) -> tuple[float, float] | None:
    """PLUS writes 1 1 1 when it does not know the spacing: read as not given."""
    if sx_mm == 1.0 and sy_mm == 1.0:
        return None
    if not (0 < sx_mm <= 10 and 0 < sy_mm <= 10):
        return None
    return sx_mm * 1e-3, sy_mm * 1e-3


# ------------------------------------------------------------------ entry point
def read_sequence(paths: str | Path | Sequence[str | Path]) -> ImageSequence:
    """Read one file (any supported format, possibly multi-frame) or several single images.

    Parameters
    ----------
    paths : path or sequence of paths
        One multi-frame file (video, DICOM, PLUS metafile, multi-page TIFF)
        or any number of single-image files of the same size, in order.

    Raises
    ------
    ValueError
        One line naming the file: missing, unreadable, unknown format, a
        multi-frame file among several, or frames of different sizes.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("no image files given")
    for p in paths:
        if not p.exists():
            raise ValueError(f"cannot read {str(p)!r}: no such file")
        if p.is_dir():
            raise ValueError(f"cannot read {str(p)!r}: it is a directory")
    if len(paths) == 1:
        return _read_one(paths[0])
    frames = []
    for p in paths:
        seq = _read_one(p)
        if seq.n_frames != 1:
            raise ValueError(f"{str(p)!r} has {seq.n_frames} frames: give one multi-frame file alone, or single images")
        if frames and seq.shape != frames[0].shape:
            raise ValueError(f"{str(p)!r} is {seq.shape[1]}x{seq.shape[0]} px, the first image {frames[0].shape[1]}x{frames[0].shape[0]} px: frames must have one size")
        frames.append(seq.frames[0])
    return ImageSequence(np.stack(frames), source=f"{len(paths)} images from {paths[0].parent}")


def _read_one(path: Path) -> ImageSequence:
    suf = _suffix(path)
    try:
        if suf in METAIO_SUFFIXES:
            return read_plus_metafile(path)
        if suf in NRRD_SUFFIXES:
            return read_plus_nrrd(path)
        if suf in DICOM_SUFFIXES or _is_dicom(path):
            return read_dicom(path)
        if suf in TIFF_SUFFIXES:
            return _read_tiff(path)
        if suf in IMAGE_SUFFIXES:
            return _read_image(path)
        if suf in VIDEO_SUFFIXES:
            return _read_video(path)
    except ValueError:
        raise
    except Exception as exc:  # a reader's own error: one line naming the file
        raise _unreadable(path, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'corrupt file'}") from None
    raise _unreadable(
        path,
        "unknown format (expected PNG/JPEG/BMP, TIFF, video, DICOM, .mha/.mhd or .nrrd)",
    )


def _read_image(path: Path) -> ImageSequence:
    import imageio.v3 as iio

    img = iio.imread(path)
    return ImageSequence(_to_grey(img, str(path))[None], source=str(path))


def _read_tiff(path: Path) -> ImageSequence:
    import tifffile

    arr = tifffile.imread(path)
    if arr.ndim == 2:
        arr = arr[None]
    elif arr.ndim == 3 and arr.shape[-1] in (3, 4) and arr.shape[0] > 4:
        arr = _to_grey(arr, str(path))[None]
    elif arr.ndim == 4:
        arr = np.stack([_to_grey(a, str(path)) for a in arr])
    if arr.ndim != 3:
        raise _unreadable(path, f"unsupported TIFF layout {arr.shape}")
    return ImageSequence(arr, source=str(path))


def _read_video(path: Path) -> ImageSequence:
    import imageio.v2 as iio2

    reader = iio2.get_reader(path, format="FFMPEG")
    try:
        fps = float(reader.get_meta_data().get("fps") or 0.0)
        frames = [_to_grey(f, str(path)) for f in reader]
    finally:
        reader.close()
    if not frames:
        raise _unreadable(path, "no frames")
    ts = np.arange(len(frames)) / fps if fps > 0 else None
    return ImageSequence(np.stack(frames), timestamps_s=ts, fields={"fps": f"{fps:g}"}, source=str(path))


# ------------------------------------------------------------------ DICOM
def read_dicom(path: str | Path) -> ImageSequence:
    """A (multi-frame) DICOM image: frames, spacing, frame times.

    Spacing: ``PixelSpacing`` (mm, row then column), else ``ImagerPixelSpacing``,
    else the first ultrasound region's ``PhysicalDeltaX/Y`` when its units are
    cm (code 3). Times: ``FrameTimeVector`` (ms, increments) or ``FrameTime``
    (ms). RGB/YBR are converted to grey.
    """
    import pydicom

    path = Path(path)
    ds = pydicom.dcmread(path)
    if "PixelData" not in ds:
        raise _unreadable(path, "DICOM without pixel data")
    arr = ds.pixel_array
    n = int(getattr(ds, "NumberOfFrames", 1) or 1)
    spp = int(getattr(ds, "SamplesPerPixel", 1) or 1)
    if spp > 1:
        if n == 1:
            arr = arr[None]
        arr = np.stack([_to_grey(a, str(path)) for a in arr])
    elif n == 1:
        arr = arr[None]
    spacing = None
    if "PixelSpacing" in ds:
        row_mm, col_mm = (float(v) for v in ds.PixelSpacing)
        spacing = (col_mm * 1e-3, row_mm * 1e-3)
    elif "ImagerPixelSpacing" in ds:
        row_mm, col_mm = (float(v) for v in ds.ImagerPixelSpacing)
        spacing = (col_mm * 1e-3, row_mm * 1e-3)
    elif "SequenceOfUltrasoundRegions" in ds and len(ds.SequenceOfUltrasoundRegions):
        reg = ds.SequenceOfUltrasoundRegions[0]
        ux, uy = int(getattr(reg, "PhysicalUnitsXDirection", 0)), int(getattr(reg, "PhysicalUnitsYDirection", 0))
        if ux == 3 and uy == 3:  # cm
            spacing = (abs(float(reg.PhysicalDeltaX)) * 1e-2, abs(float(reg.PhysicalDeltaY)) * 1e-2)
    if spacing is not None and not all(0 < v <= 0.01 for v in spacing):
        spacing = None
    ts = None
    if "FrameTimeVector" in ds and len(ds.FrameTimeVector) == arr.shape[0]:
        ts = np.cumsum([float(v) for v in ds.FrameTimeVector]) * 1e-3
        ts -= ts[0]
    elif "FrameTime" in ds and float(ds.FrameTime) > 0:
        ts = np.arange(arr.shape[0]) * float(ds.FrameTime) * 1e-3
    fields = {k: str(getattr(ds, k)) for k in ("Modality", "Manufacturer", "PhotometricInterpretation") if k in ds}
    return ImageSequence(arr, spacing_m=spacing, timestamps_s=ts, fields=fields, source=str(path))


# ------------------------------------------------------------------ PLUS metafile
def _parse_metaio_header(raw: bytes, path: Path) -> tuple[dict[str, str], dict[int, dict[str, str]], int]:
    """Header fields, per-frame fields and the byte offset of the pixel data."""
    fields: dict[str, str] = {}
    frames: dict[int, dict[str, str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise _unreadable(path, "header has no ElementDataFile line")
        line = raw[pos:end].decode("latin-1").rstrip("\r")
        pos = end + 1
        if "=" not in line:
            if line.strip():
                continue
            continue
        name, value = (part.strip() for part in line.split("=", 1))
        m = _FRAME_FIELD.match(name)
        if m:
            frames.setdefault(int(m.group(1)), {})[m.group(2)] = value
            continue
        fields[name] = value
        if name == "ElementDataFile":
            return fields, frames, pos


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
    raw = path.read_bytes()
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
    channels = int(fields.get("ElementNumberOfChannels", "1"))
    etype = fields.get("ElementType", "")
    if etype not in MET_TYPES:
        raise _unreadable(path, f"unsupported ElementType {etype!r}")
    msb = fields.get("BinaryDataByteOrderMSB", fields.get("ElementByteOrderMSB", "False")).lower() == "true"
    dtype = np.dtype(MET_TYPES[etype]).newbyteorder(">" if msb else "<")
    if fields.get("BinaryData", "True").lower() != "true":
        raise _unreadable(path, "only binary pixel data (BinaryData = True) is supported")
    data_file = fields["ElementDataFile"]
    if data_file == "LOCAL":
        blob = raw[offset:]
    else:
        data_path = path.parent / data_file
        if not data_path.exists():
            raise _unreadable(path, f"its data file {data_file!r} is missing")
        blob = data_path.read_bytes()
    if fields.get("CompressedData", "False").lower() == "true":
        size = fields.get("CompressedDataSize", "").strip()
        if size:
            blob = blob[: int(size)]
        try:
            blob = zlib.decompress(blob)
        except zlib.error as exc:
            raise _unreadable(path, f"compressed pixel data is corrupt ({exc})") from None
    need = n * rows * cols * channels * dtype.itemsize
    if len(blob) < need:
        raise _unreadable(path, f"pixel data is {len(blob)} bytes, {need} expected for {n} frames of {cols}x{rows}")
    arr = np.frombuffer(blob[:need], dtype=dtype).reshape(n, rows, cols, channels).astype(dtype.newbyteorder("="))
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
    return ImageSequence(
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
    data, header = nrrd.read(str(path), index_order="C")
    sizes = [int(v) for v in header["sizes"]]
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
