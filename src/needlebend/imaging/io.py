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

from pathlib import Path
from typing import Sequence

import numpy as np

from .plus import read_plus_metafile, read_plus_nrrd, write_plus_metafile, write_plus_nrrd
from .sequence import (
    DICOM_SUFFIXES,
    IMAGE_SUFFIXES,
    MAX_FRAME_PIXELS,
    MAX_SEQUENCE_BYTES,
    METAIO_SUFFIXES,
    NRRD_SUFFIXES,
    TIFF_SUFFIXES,
    VIDEO_SUFFIXES,
    ImageSequence,
    _to_grey,
    _unreadable,
    check_size,
)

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
    "MAX_FRAME_PIXELS",
    "MAX_SEQUENCE_BYTES",
]


# ------------------------------------------------------------------ helpers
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
    return ImageSequence.make(np.stack(frames), source=f"{len(paths)} images from {paths[0].parent}")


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

    import warnings

    from PIL import Image

    with warnings.catch_warnings():  # the size is checked here, against the documented maximum
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        with Image.open(path) as im:  # reads the header only
            cols, rows = im.size
            channels = len(im.getbands())
    check_size(path, 1, rows, cols, channels)
    img = iio.imread(path)
    return ImageSequence.make(_to_grey(img, str(path))[None], source=str(path))


def _read_tiff(path: Path) -> ImageSequence:
    import tifffile

    with tifffile.TiffFile(path) as tif:
        for page in tif.pages:
            shape = page.shape
            check_size(path, len(tif.pages), shape[0], shape[1] if len(shape) > 1 else 1, int(np.prod(shape[2:])) if len(shape) > 2 else 1)
            break
    arr = tifffile.imread(path)
    if arr.ndim == 2:
        arr = arr[None]
    elif arr.ndim == 3 and arr.shape[-1] in (3, 4) and arr.shape[0] > 4:
        arr = _to_grey(arr, str(path))[None]
    elif arr.ndim == 4:
        arr = np.stack([_to_grey(a, str(path)) for a in arr])
    if arr.ndim != 3:
        raise _unreadable(path, f"unsupported TIFF layout {arr.shape}")
    return ImageSequence.make(arr, source=str(path))


def _read_video(path: Path) -> ImageSequence:
    import imageio.v2 as iio2

    reader = iio2.get_reader(path, format="FFMPEG")
    try:
        meta = reader.get_meta_data()
        fps = float(meta.get("fps") or 0.0)
        cols, rows = (int(v) for v in meta.get("size", (1, 1)))
        check_size(path, 1, rows, cols, 3)
        frames = []
        for f in reader:
            frames.append(_to_grey(f, str(path)))
            check_size(path, len(frames), rows, cols, 1)
    finally:
        reader.close()
    if not frames:
        raise _unreadable(path, "no frames")
    ts = np.arange(len(frames)) / fps if fps > 0 else None
    return ImageSequence.make(np.stack(frames), timestamps_s=ts, fields={"fps": f"{fps:g}"}, source=str(path))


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
    check_size(
        path,
        int(getattr(ds, "NumberOfFrames", 1) or 1),
        int(getattr(ds, "Rows", 1) or 1),
        int(getattr(ds, "Columns", 1) or 1),
        int(getattr(ds, "SamplesPerPixel", 1) or 1) * max(1, int(getattr(ds, "BitsAllocated", 8) or 8) // 8),
    )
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
    return ImageSequence.make(arr, spacing_m=spacing, timestamps_s=ts, fields=fields, source=str(path))


