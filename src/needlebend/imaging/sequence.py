"""The frames of a needle image sequence and what their file says about them (:class:`ImageSequence`).

Shared by the readers (:mod:`.io`, :mod:`.plus`): the conventions of the
module docstring of :mod:`.io`, the size limits every reader enforces before
it decodes pixels, and the one-line error naming the file.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .._checks import check_readonly_array, readonly

__all__ = ["ImageSequence", "MAX_FRAME_PIXELS", "MAX_SEQUENCE_BYTES", "check_size"]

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

    Build with :meth:`make` (any array_like, a 2-D frame, plain dicts); the
    constructor only checks values that are already final (read-only arrays,
    tuples of floats, read-only mappings) and never rewrites them.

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
    transforms_mm: Mapping[str, np.ndarray] = field(default_factory=lambda: MappingProxyType({}))
    transform_ok: Mapping[str, np.ndarray] = field(default_factory=lambda: MappingProxyType({}))
    frame_ok: np.ndarray | None = None
    fields: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    source: str = ""

    def __post_init__(self):
        """Validate only (the values are final: :meth:`make` normalises them)."""
        check_readonly_array("frames", self.frames, "", 3, _MAKE)
        n = self.frames.shape[0]
        if n < 1:
            raise ValueError(f"frames must have shape (n, rows, cols) (got {self.frames.shape})")
        if self.spacing_m is not None:
            _check_float_pair("spacing_m", self.spacing_m)
            if len(self.spacing_m) != 2 or not all(math.isfinite(v) and 0 < v <= 0.01 for v in self.spacing_m):
                raise ValueError(f"spacing_m must be (x, y) in (0, 0.01] m (got {self.spacing_m!r})")
        _check_float_pair("origin_m", self.origin_m)
        if len(self.origin_m) != 2 or not all(math.isfinite(v) for v in self.origin_m):
            raise ValueError(f"origin_m must be (x, y) finite (got {self.origin_m!r})")
        if self.timestamps_s is not None:
            ts = self.timestamps_s
            if isinstance(ts, np.ndarray) and (ts.shape != (n,) or not np.all(np.isfinite(ts))):
                raise ValueError(f"timestamps_s must be {n} finite values (got shape {ts.shape})")
            check_readonly_array("timestamps_s", ts, "f", 1, _MAKE)
        for name in ("transforms_mm", "transform_ok", "fields"):
            if not isinstance(getattr(self, name), MappingProxyType):
                raise ValueError(f"{name} must be a read-only mapping (got {type(getattr(self, name)).__name__}); "
                                 f"build with {_MAKE}")
        for name, m in self.transforms_mm.items():
            if not isinstance(name, str) or (isinstance(m, np.ndarray) and m.shape != (n, 4, 4)):
                raise ValueError(f"transforms_mm[{name!r}] must have shape ({n}, 4, 4) (got {np.shape(m)})")
            check_readonly_array(f"transforms_mm[{name!r}]", m, "f", 3, _MAKE)
        if set(self.transform_ok) != set(self.transforms_mm):
            raise ValueError(f"transform_ok must have the keys of transforms_mm; build with {_MAKE}")
        for name, st in self.transform_ok.items():
            if isinstance(st, np.ndarray) and st.shape != (n,):
                raise ValueError(f"transform_ok[{name!r}] must have shape ({n},) (got {st.shape})")
            check_readonly_array(f"transform_ok[{name!r}]", st, "b", 1, _MAKE)
        fo = self.frame_ok
        if isinstance(fo, np.ndarray) and fo.shape != (n,):
            raise ValueError(f"frame_ok must have shape ({n},) (got {fo.shape})")
        check_readonly_array("frame_ok", fo, "b", 1, _MAKE)
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in self.fields.items()):
            raise ValueError(f"fields must map str to str; build with {_MAKE}")

    @classmethod
    def make(cls, frames, spacing_m=None, origin_m=(0.0, 0.0), timestamps_s=None, transforms_mm=None,
             transform_ok=None, frame_ok=None, fields=None, source: str = "") -> ImageSequence:
        """An :class:`ImageSequence` from any array_like values (the way to build one).

        Makes every array a read-only view of the stored dtype (``frames``;
        the caller's arrays stay writeable) or of float / bool, one 2-D frame
        a sequence of one, the pairs tuples of floats, the mappings read-only;
        a transform without ``transform_ok`` is OK where it is finite, and
        ``frame_ok`` defaults to all True. The constructor then checks shapes
        and ranges.
        """
        fr = np.asarray(frames)
        if fr.ndim == 2:
            fr = fr[None]
        if fr.ndim != 3 or fr.shape[0] < 1:
            raise ValueError(f"frames must have shape (n, rows, cols) (got {fr.shape})")
        n = fr.shape[0]
        tr = {str(k): readonly(m, float) for k, m in (transforms_mm or {}).items()}
        given = transform_ok or {}
        ok = {}
        for name, m in tr.items():
            st = given.get(name)
            ok[name] = readonly(np.all(np.isfinite(m), axis=(1, 2)) if st is None and m.ndim == 3 else st, bool)
        return cls(
            readonly(fr),
            None if spacing_m is None else _float_pair("spacing_m", spacing_m),
            _float_pair("origin_m", origin_m),
            None if timestamps_s is None else readonly(timestamps_s, float),
            MappingProxyType(tr),
            MappingProxyType(ok),
            readonly(np.ones(n, dtype=bool) if frame_ok is None else frame_ok, bool),
            MappingProxyType({str(k): str(v) for k, v in (fields or {}).items()}),
            source,
        )

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of one frame."""
        return int(self.frames.shape[1]), int(self.frames.shape[2])


_MAKE = "ImageSequence.make(frames, ...)"


def _float_pair(name: str, values) -> tuple:
    """``values`` as a tuple of floats; ValueError unless numbers."""
    try:
        return tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (x, y) numbers (got {values!r})") from None


def _check_float_pair(name: str, values) -> None:
    if not (isinstance(values, tuple) and all(isinstance(v, float) for v in values)):
        raise ValueError(f"{name} must be a tuple of floats, (x, y) m (got {values!r}); build with {_MAKE}")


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


def _unreadable(path: Path, why: str) -> ValueError:
    return ValueError(f"cannot read {str(path)!r}: {why}")


def _placeholder_spacing(sx_mm: float, sy_mm: float) -> tuple[float, float] | None:
    """PLUS writes 1 1 1 when it does not know the spacing: read as not given."""
    if sx_mm == 1.0 and sy_mm == 1.0:
        return None
    if not (0 < sx_mm <= 10 and 0 < sy_mm <= 10):
        return None
    return sx_mm * 1e-3, sy_mm * 1e-3




# ------------------------------------------------------------------ size limits
#: Largest frame any reader decodes, pixels (8192 x 8192): larger is refused before decoding
#: (a 12000 x 12000 PNG is a decompression bomb, not an ultrasound frame).
MAX_FRAME_PIXELS = 8192 * 8192

#: Largest pixel block of one sequence, bytes (2 GiB).
MAX_SEQUENCE_BYTES = 2 * 1024**3


def check_size(path: Path, n_frames: int, rows: int, cols: int, bytes_per_pixel: int = 1) -> int:
    """Refuse a declared size beyond :data:`MAX_FRAME_PIXELS` / :data:`MAX_SEQUENCE_BYTES`; the block size in bytes.

    Called with the size a file *declares* (header, DimSize, DICOM Rows/Columns)
    before any pixel is decoded, so a bomb never expands.
    """
    n_frames, rows, cols, bpp = int(n_frames), int(rows), int(cols), int(bytes_per_pixel)
    if min(n_frames, rows, cols, bpp) < 1:
        raise _unreadable(path, f"declares an empty image ({n_frames} frames of {cols}x{rows} px)")
    if rows * cols > MAX_FRAME_PIXELS:
        raise _unreadable(
            path, f"a {cols}x{rows} px frame is larger than the maximum of {MAX_FRAME_PIXELS} pixels (8192x8192)"
        )
    total = n_frames * rows * cols * bpp
    if total > MAX_SEQUENCE_BYTES:
        raise _unreadable(
            path, f"{n_frames} frames of {cols}x{rows} px ({total / 2**30:.1f} GiB) exceed the maximum of 2 GiB of pixels"
        )
    return total
