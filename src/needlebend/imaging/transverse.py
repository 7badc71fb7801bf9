r"""Needle tracking in transverse (axial) ultrasound: the needle's cross-section.

Rossa et al. §V-A, Fig. 8(b): in frame ``j`` a square region of interest (ROI)
ten needle radii wide is centred on the needle position of frame ``j - 1``;
an ``imadjust``-like intensity stretch saturates the tails
(:func:`skimage.exposure.rescale_intensity` between the 1st and 99th
percentiles); a threshold keeps the candidate pixels; the needle is their
centroid. :func:`track_centroid` is exactly that, kept as the baseline.

:func:`track` keeps those steps and adds what clinical images need; it is a
loop over :class:`Tracker`, whose :meth:`Tracker.update` takes one frame at a
time and keeps the state between frames (what the live service calls):

1. *One echo, not all pixels.* The candidates are the local maxima of the
   stretched ROI smoothed over an echo-sized box whose box holds candidate
   pixels; each is scored and one is chosen, so a bright boundary or a
   calcification inside the ROI does not drag the centroid.
2. *The top of the tail.* A metal needle shows its upper surface as the first
   bright echo and a reverberation ("comet") tail below. The centroid of the
   whole blob lies down the tail; for each candidate the tracker climbs the
   column's run of candidate pixels to its top and takes the first maximum
   of the column profile below it (sub-pixel by a parabola through three
   samples), the centroid of the candidate pixels in that echo's rows for the
   lateral position, and reports the centre of the cross-section one needle
   radius deeper. Rossa et al. reads the deflection from the same point ("the
   closest candidate point", Fig. 8b).
3. *Refusing clutter.* A candidate farther than ``max_jump_radii`` radii from
   the prediction is never taken; the others are scored (step 5) by their
   contrast against the needle's running reference, their normalised
   cross-correlation with a running template of the needle's echo and tail
   (speckle has no needle shape), their tail (a calcification as bright as
   the needle has a shadow below it) and their distance to the prediction.
4. *Missing frames and reacquisition.* A frame whose best candidate scores
   below ``min_confidence`` is marked missing (position NaN, ``found`` False).
   While missing, the jump gate grows by ``max_speed_radii`` per frame and
   the search window with it (up to ``max_search_radii``); the needle is
   reacquired when a candidate scores at least ``reacquire_confidence``.
5. *Confidence per frame* in [0, 1]: the product of the ramped contrast,
   template correlation and tail factors and a Gaussian of the distance to
   the prediction (:func:`_score`).
6. *Automatic initialisation*: the most needle-like bright compact spot of
   the first frame (:func:`find_needle`), a box-filter score "bright echo,
   dark above, dark beside, bright tail below".

Pixels are (x, y) = (column, row), rows going down (depth). Positions are
returned in metres: ``origin + pixel * spacing``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from .._checks import check_in_range, check_positive
from .echoes import _candidates, _Candidate, _ncc, _stretch, _template_box

__all__ = [
    "check_start_px",
    "TrackerSettings",
    "Track",
    "TrackPoint",
    "Tracker",
    "find_needle",
    "track",
    "track_centroid",
    "roi_half_size_px",
]


@dataclass(frozen=True)
class TrackerSettings:
    """Tuning of :func:`track` (module docstring, steps 1–5).

    Parameters
    ----------
    roi_radii : float
        ROI width in needle radii (Rossa et al.: 10).
    saturate : float
        Fraction of pixels saturated at each end by the stretch (imadjust: 0.01).
    threshold : float
        Candidate threshold on the stretched ROI, in (0, 1).
    max_jump_radii : float
        Largest accepted move from the predicted position, in needle radii.
    min_confidence : float
        Below this a frame is marked missing.
    reacquire_confidence : float
        Confidence needed to accept the needle again after missing frames.
    reacquire_growth : float
        Growth factor of the search window per missing frame.
    max_search_radii : float
        Largest search window (half-width), in needle radii.
    max_speed_radii : float
        Growth of the jump gate per missing frame, in needle radii.
    template_rate : float
        Weight of a confident frame in the running template and reference.
    axis_frames : int
        Number of first found frames whose median is the unbent axis when it
        is not given.
    """

    roi_radii: float = 10.0
    saturate: float = 0.01
    threshold: float = 0.75
    max_jump_radii: float = 3.0
    min_confidence: float = 0.35
    reacquire_confidence: float = 0.5
    reacquire_growth: float = 1.5
    max_search_radii: float = 20.0
    max_speed_radii: float = 0.2
    template_rate: float = 0.1
    axis_frames: int = 5

    def __post_init__(self):
        check_in_range("roi_radii", self.roi_radii, 2.0, 100.0, closed_low=True)
        check_in_range("saturate", self.saturate, 0.0, 0.2, closed_low=True)
        check_in_range("threshold", self.threshold, 0.0, 1.0)
        check_positive("max_jump_radii", self.max_jump_radii)
        check_in_range("min_confidence", self.min_confidence, 0.0, 1.0, closed_low=True)
        check_in_range("reacquire_confidence", self.reacquire_confidence, 0.0, 1.0, closed_low=True)
        check_in_range("reacquire_growth", self.reacquire_growth, 1.0, 10.0, closed_low=True)
        check_positive("max_search_radii", self.max_search_radii)
        check_in_range("max_speed_radii", self.max_speed_radii, 0.0, 100.0, closed_low=True)
        check_in_range("template_rate", self.template_rate, 0.0, 1.0, closed_low=True)
        check_in_range("axis_frames", self.axis_frames, 1, 10_000, closed_low=True)


@dataclass(frozen=True)
class Track:
    """Result of :func:`track` (or :func:`track_centroid`).

    Attributes
    ----------
    x_m, y_m : (n,) float arrays
        Centre of the needle's cross-section, m (``origin + px * spacing``);
        NaN exactly where ``found`` is False.
    x_px, y_px : (n,) float arrays
        The same in pixels (column, row); NaN where not found.
    found : (n,) bool array
        The needle was located in the frame.
    confidence : (n,) float array
        In [0, 1] (module docstring, step 5).
    roi_px : (n, 4) int array
        Search window of each frame: column0, row0, column1, row1 (exclusive).
    axis_m : (2,) float array
        Position of the unbent needle (given, or the median of the first found
        frames; NaN when no frame was found).
    pixel_spacing_m, origin_m : (2,) float arrays
        (x, y) pixel size and the position of pixel (0, 0), m.
    """

    x_m: np.ndarray
    y_m: np.ndarray
    x_px: np.ndarray
    y_px: np.ndarray
    found: np.ndarray
    confidence: np.ndarray
    roi_px: np.ndarray
    axis_m: np.ndarray
    pixel_spacing_m: np.ndarray
    origin_m: np.ndarray

    def __post_init__(self):
        for name in ("x_m", "y_m", "x_px", "y_px", "found", "confidence", "roi_px", "axis_m"):
            getattr(self, name).setflags(write=False)

    @property
    def deflection_m(self) -> np.ndarray:
        """(n, 2) offset (x, y) of the centre from the unbent axis, m; NaN where not found."""
        return np.column_stack([self.x_m - self.axis_m[0], self.y_m - self.axis_m[1]])

    @property
    def loss_rate(self) -> float:
        """Fraction of frames not found."""
        return float(1.0 - np.mean(self.found)) if self.found.size else 0.0


# ------------------------------------------------------------------ geometry
def _spacing_pair(pixel_spacing_m) -> np.ndarray:
    s = np.atleast_1d(np.asarray(pixel_spacing_m, dtype=float))
    if s.size == 1:
        s = np.repeat(s, 2)
    if s.shape != (2,):
        raise ValueError(f"pixel_spacing_m must be one value or (x, y) (got {pixel_spacing_m!r})")
    for name, v in zip(("pixel spacing x", "pixel spacing y"), s):
        check_in_range(name, v, 0.0, 0.01, "m")
    return s


def roi_half_size_px(needle_radius_m: float, pixel_spacing_m, roi_radii: float = 10.0) -> np.ndarray:
    """Half-width (x, y) in pixels of the ROI ``roi_radii`` needle radii wide."""
    s = _spacing_pair(pixel_spacing_m)
    return np.maximum(np.round(0.5 * roi_radii * needle_radius_m / s), 2).astype(int)


def _window(shape, centre_px, half_px) -> tuple[int, int, int, int]:
    """Clip the window centred at ``centre_px`` (x, y) to the image: (c0, r0, c1, r1)."""
    rows, cols = shape
    cx, cy = int(round(centre_px[0])), int(round(centre_px[1]))
    c0, c1 = max(cx - int(half_px[0]), 0), min(cx + int(half_px[0]) + 1, cols)
    r0, r1 = max(cy - int(half_px[1]), 0), min(cy + int(half_px[1]) + 1, rows)
    return c0, r0, c1, r1


#: Weight of the tail term in :func:`find_needle`: the reverberation tail is what
#: tells a needle from a calcification (shadow below) of the same brightness.
TAIL_WEIGHT = 2.0


def _shifted(a: np.ndarray, by: int, axis: int) -> np.ndarray:
    """``a`` moved ``by`` whole pixels along ``axis``, the edge value repeated into the gap.

    The same as ``scipy.ndimage.shift(a, ..., order=0, mode="nearest")`` for an integer
    shift, by slicing (a quarter of the time).
    """
    out = np.empty_like(a)
    n = a.shape[axis]
    by = max(-n, min(n, by))
    src, dst = [slice(None)] * a.ndim, [slice(None)] * a.ndim
    edge, gap = [slice(None)] * a.ndim, [slice(None)] * a.ndim
    if by >= 0:
        dst[axis], src[axis] = slice(by, None), slice(0, n - by)
        gap[axis], edge[axis] = slice(0, by), slice(0, 1)
    else:
        dst[axis], src[axis] = slice(0, n + by), slice(-by, None)
        gap[axis], edge[axis] = slice(n + by, None), slice(n - 1, n)
    out[tuple(dst)] = a[tuple(src)]
    out[tuple(gap)] = a[tuple(edge)]
    return out


def find_needle(frame: np.ndarray, needle_radius_m: float, pixel_spacing_m) -> tuple[float, float]:
    """The most needle-like bright compact spot of a frame: its top echo (x, y) in px.

    Box-filter score on the stretched frame (module docstring, step 6):
    ``echo - max(above, left, right) + TAIL_WEIGHT (below - median)``, with the echo box
    about one radius wide, "above" one to three radii higher, "left"/"right"
    1.5–3 radii beside it and "below" (the tail) 0.75–2.75 radii deeper.

    Raises
    ------
    ValueError
        If the frame is smaller than the score's boxes or flat.
    """
    s = _spacing_pair(pixel_spacing_m)
    r = needle_radius_m / s  # (x, y) px
    img = np.asarray(frame, dtype=np.float32)
    if img.ndim != 2:
        raise ValueError(f"frame must be 2-D (got shape {img.shape})")
    if img.shape[0] < 8 * r[1] or img.shape[1] < 8 * r[0]:
        raise ValueError(
            f"frame ({img.shape[1]}x{img.shape[0]} px) must be at least 8 needle radii "
            f"({8 * r[0]:.0f}x{8 * r[1]:.0f} px) wide and deep"
        )
    st = _stretch(img, 0.01)
    if not np.any(st):
        raise ValueError("frame is flat: no needle to find")
    we = max(1, int(round(0.6 * r[0])))
    he = max(1, int(round(0.25 * r[1])))
    echo = ndi.uniform_filter(st, (2 * he + 1, 2 * we + 1))
    tall = max(1, int(round(r[1])))
    vert = ndi.uniform_filter(st, (2 * tall + 1, 2 * we + 1))
    side = max(1, int(round(0.75 * r[0])))
    lat = ndi.uniform_filter(st, (2 * he + 1, 2 * side + 1))
    tail = ndi.uniform_filter(st, (int(round(2 * r[1])) + 1, 2 * we + 1))
    dy_above = int(round(2 * r[1]))
    dx_side = int(round(2.25 * r[0]))
    dy_tail = int(round(1.75 * r[1]))
    above = _shifted(vert, dy_above, 0)
    left = _shifted(lat, dx_side, 1)
    right = _shifted(lat, -dx_side, 1)
    below = _shifted(tail, -dy_tail, 0)
    score = echo - np.maximum(np.maximum(above, left), right) + TAIL_WEIGHT * (below - float(np.median(st)))
    margin_r, margin_c = int(math.ceil(3 * r[1])), int(math.ceil(3 * r[0]))
    score[:margin_r, :] = -np.inf
    score[:, :margin_c] = -np.inf
    score[:, -margin_c:] = -np.inf
    score[-max(1, int(math.ceil(r[1]))) :, :] = -np.inf
    iy, ix = np.unravel_index(int(np.argmax(score)), score.shape)
    return float(ix), float(iy)


# ------------------------------------------------------------------ scoring
#: Contrast (in IQRs of the window) that a first detection needs to count as
#: fully confident, and below which it does not count at all: speckle maxima
#: in a window of ten radii reach about 1 IQR.
FIRST_CONTRAST_FULL, FIRST_CONTRAST_MIN = 2.0, 1.0
#: Template correlation mapped to the shape factor: <= NCC_LOW gives 0 (no
#: needle shape: speckle), >= NCC_HIGH gives 1.
NCC_LOW, NCC_HIGH = 0.1, 0.5
#: A needle whose first detection shows a tail brighter than this (IQRs) is
#: expected to keep it: candidates are then weighted by their tail, ramped from
#: 0 (no tail, or a shadow) to half the reference tail (1).
TAIL_MIN = 0.3


#: Only frames at least this confident update the template and references.
UPDATE_CONFIDENCE = 0.5


def _ramp(x: float, lo: float, hi: float) -> float:
    return min(1.0, max(0.0, (x - lo) / (hi - lo)))


def _score(c: _Candidate, d: float, gate: float, ref, ref_tail, template, tracking: bool) -> float:
    """Confidence in [0, 1] that candidate ``c`` is the needle (module docstring, step 5).

    ``strength``: contrast ramped from half the running reference (0) to the
    reference (1); ``shape``: template correlation ramped from NCC_LOW to
    NCC_HIGH; ``tail``: when the needle has a tail (reference above TAIL_MIN),
    the candidate's tail ramped from 0 to half the reference; ``proximity``: a
    Gaussian of the distance to the prediction with SD half the gate (1 while
    reacquiring: the prediction is stale). Before any reference exists the
    contrast ramps from FIRST_CONTRAST_MIN to FIRST_CONTRAST_FULL and the
    other factors count 1.
    """
    if ref is None:
        return _ramp(c.contrast, FIRST_CONTRAST_MIN, FIRST_CONTRAST_FULL)
    strength = _ramp(c.contrast, 0.5 * ref, ref)
    shape = 1.0 if template is None else _ramp(_ncc(c.patch, template), NCC_LOW, NCC_HIGH)
    tail = _ramp(c.tail, 0.0, 0.5 * ref_tail) if ref_tail is not None and ref_tail > TAIL_MIN else 1.0
    proximity = math.exp(-0.5 * (d / (0.5 * gate)) ** 2) if tracking else 1.0
    return strength * shape * tail * proximity


# -------------------------------------------------------------------- track
def _validate_frames(frames) -> np.ndarray:
    arr = np.asarray(frames)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[0] == 0 or arr.shape[1] < 4 or arr.shape[2] < 4:
        raise ValueError(f"frames must have shape (n, rows, cols) with n >= 1, rows, cols >= 4 (got {arr.shape})")
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"frames must be real numbers (got dtype {arr.dtype})")
    if np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(arr)):
        raise ValueError("frames must be finite (NaN or inf pixels found)")
    return arr


def check_start_px(start_px, shape) -> np.ndarray:
    """``start_px`` (x, y) as floats, or ValueError unless it is finite and inside an image of ``shape`` (rows, cols)."""
    p = np.asarray(start_px, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"start_px must be (x, y) finite pixels (got {start_px!r})")
    rows, cols = shape
    if not (0 <= p[0] <= cols - 1 and 0 <= p[1] <= rows - 1):
        raise ValueError(
            f"start_px must be inside the image, x in [0, {cols - 1}] and y in [0, {rows - 1}] px (got {p[0]:g}, {p[1]:g})"
        )
    return p


def _to_m(px: np.ndarray, axis: int, spacing, origin) -> np.ndarray:
    return origin[axis] + px * spacing[axis]


@dataclass(frozen=True)
class TrackPoint:
    """One frame's result of :meth:`Tracker.update`.

    Attributes
    ----------
    x_px, y_px : float
        Centre of the needle's cross-section, pixels (column, row); NaN when
        not found.
    found : bool
    confidence : float
        In [0, 1] (module docstring, step 5).
    roi_px : (int, int, int, int)
        Search window: column0, row0, column1, row1 (exclusive).
    """

    x_px: float
    y_px: float
    found: bool
    confidence: float
    roi_px: tuple


class Tracker:
    """The streaming tracker: :meth:`update` takes one frame and returns its :class:`TrackPoint`.

    It keeps what :func:`track` keeps between frames (module docstring,
    steps 3-5): the predicted echo position, the running contrast and tail
    references, the running template and the count of missed frames (which
    widens the gate and the search window). :func:`track` is a loop over it,
    so a live caller feeding frames one by one gets exactly the batch result.

    Parameters
    ----------
    pixel_spacing_m : float or (float, float)
        Pixel size (x, y), m.
    needle_radius_m : float
        Outer needle radius, m, in (0, 10 mm].
    start_px : (x, y), optional
        Initial position (top echo or centre), pixels; default
        :func:`find_needle` on the first frame.
    settings : TrackerSettings

    Raises
    ------
    ValueError
        Bad spacing or radius; at the first :meth:`update`, a start outside
        the image or an ROI larger than the image.
    """

    def __init__(self, pixel_spacing_m, needle_radius_m: float = 0.635e-3, *, start_px=None,
                 settings: TrackerSettings = TrackerSettings()):
        self.spacing = _spacing_pair(pixel_spacing_m)
        check_in_range("needle_radius_m", needle_radius_m, 0.0, 0.01, "m")
        self.needle_radius_m = float(needle_radius_m)
        self.settings = settings
        self._r_px = needle_radius_m / self.spacing
        self._half = roi_half_size_px(needle_radius_m, self.spacing, settings.roi_radii)
        self._box = _template_box(self._r_px)
        self._jump = settings.max_jump_radii * float(np.mean(self._r_px))
        self._max_half = np.maximum(np.round(settings.max_search_radii * self._r_px), self._half).astype(int)
        self._start = start_px
        self._shape: tuple[int, int] | None = None
        self._pred: np.ndarray | None = None  # predicted top-echo position, px
        self._template: np.ndarray | None = None
        self._ref: float | None = None
        self._ref_tail: float | None = None
        self.missed = 0

    @property
    def shape(self) -> tuple[int, int] | None:
        """(rows, cols) of the frames, once the first one has been seen."""
        return self._shape

    @property
    def acquired(self) -> bool:
        """The needle has been found at least once (the references exist)."""
        return self._ref is not None

    def _first(self, frame: np.ndarray) -> None:
        rows, cols = frame.shape
        half = self._half
        if 2 * half[0] + 1 > cols or 2 * half[1] + 1 > rows:
            raise ValueError(
                f"ROI of {self.settings.roi_radii:g} needle radii ({2 * half[0] + 1}x{2 * half[1] + 1} px) "
                f"is larger than the image ({cols}x{rows} px): check the pixel spacing and needle radius"
            )
        if self._start is None:
            self._pred = np.asarray(find_needle(frame, self.needle_radius_m, self.spacing), dtype=float)
        else:
            self._pred = check_start_px(self._start, (rows, cols)).astype(float)
        self._shape = (rows, cols)

    def update(self, frame) -> TrackPoint:
        """Track the needle in the next frame (a (rows, cols) real array, the same size every time)."""
        arr = np.asarray(frame)
        if arr.ndim != 2:
            raise ValueError(f"frame must be 2-D (rows, cols) (got shape {arr.shape})")
        if self._shape is None:
            return self._update(_validate_frames(arr)[0])
        if arr.shape != self._shape:
            raise ValueError(f"frame must have shape {self._shape} like the first one (got {arr.shape})")
        return self._update(_check_frame(arr))

    def _update(self, frame: np.ndarray) -> TrackPoint:
        """One frame (validated) through steps 1-5 of the module docstring."""
        if self._shape is None:
            self._first(frame)
        st, r_px, missed = self.settings, self._r_px, self.missed
        grow = st.reacquire_growth**missed
        gate = self._jump + missed * st.max_speed_radii * float(np.mean(r_px))
        search = np.minimum(np.maximum(np.round(self._half * grow), math.ceil(gate)), self._max_half).astype(int)
        window = _window(self._shape, self._pred, search)
        best, best_score = None, -1.0
        for c in _candidates(frame, window, r_px, st, self._box):
            d = math.hypot(c.x - self._pred[0], c.y - self._pred[1])
            if d > gate:
                continue
            score = _score(c, d, gate, self._ref, self._ref_tail, self._template, missed == 0)
            if score > best_score:
                best, best_score = c, score
        needed = st.min_confidence if missed == 0 else st.reacquire_confidence
        if best is None or best_score < needed:
            self.missed += 1
            return TrackPoint(math.nan, math.nan, False, min(max(best_score, 0.0), 1.0), window)
        self._pred = np.array([best.x, best.y])
        self.missed = 0
        rate = st.template_rate
        if self._ref is None:
            self._ref, self._ref_tail, self._template = best.contrast, best.tail, best.patch
        elif best_score >= UPDATE_CONFIDENCE:
            self._ref = (1 - rate) * self._ref + rate * best.contrast
            self._ref_tail = (1 - rate) * self._ref_tail + rate * best.tail
            if best.patch is not None:
                self._template = best.patch if self._template is None else (1 - rate) * self._template + rate * best.patch
        return TrackPoint(best.x, best.y + r_px[1], True, min(best_score, 1.0), window)


def _check_frame(arr: np.ndarray) -> np.ndarray:
    """A 2-D frame of the first frame's size: real and finite (the cheap part of :func:`_validate_frames`)."""
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"frames must be real numbers (got dtype {arr.dtype})")
    if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
        raise ValueError("frames must be finite (NaN or inf pixels found)")
    return arr


def track(
    frames,
    pixel_spacing_m,
    needle_radius_m: float = 0.635e-3,
    start_px=None,
    start_m=None,
    origin_m=(0.0, 0.0),
    axis_m=None,
    settings: TrackerSettings = TrackerSettings(),
) -> Track:
    """Track the needle's cross-section through transverse ultrasound frames (a loop over :class:`Tracker`).

    Parameters
    ----------
    frames : (n, rows, cols) or (rows, cols) array
        Grey-level frames (any real dtype).
    pixel_spacing_m : float or (float, float)
        Pixel size (x, y), m.
    needle_radius_m : float
        Outer needle radius, m, in (0, 10 mm]; sets the ROI and the tail offset.
    start_px, start_m : (x, y), optional
        Initial position of the needle (its top echo or centre: the ROI finds
        the echo) in pixels or metres; at most one. Default: :func:`find_needle`
        on the first frame.
    origin_m : (float, float)
        Position of pixel (0, 0), m.
    axis_m : (float, float), optional
        Unbent needle position, m; default the median of the first
        ``settings.axis_frames`` found positions.
    settings : TrackerSettings

    Returns
    -------
    Track

    Raises
    ------
    ValueError
        Bad arrays or spacing, a start outside the image, an ROI larger than
        the image, or no needle found in the first frame for automatic start.
    """
    arr = _validate_frames(frames)
    n = arr.shape[0]
    spacing = _spacing_pair(pixel_spacing_m)
    origin = np.asarray(origin_m, dtype=float)
    if origin.shape != (2,) or not np.all(np.isfinite(origin)):
        raise ValueError(f"origin_m must be (x, y) finite (got {origin_m!r})")
    if start_px is not None and start_m is not None:
        raise ValueError("give start_px or start_m, not both")
    if start_m is not None:
        sm = np.asarray(start_m, dtype=float)
        if sm.shape != (2,):
            raise ValueError(f"start_m must be (x, y) (got {start_m!r})")
        start_px = (sm - origin) / spacing
    tracker = Tracker(spacing, needle_radius_m, start_px=start_px, settings=settings)
    points = [tracker._update(arr[j]) for j in range(n)]
    x_px = np.array([p.x_px for p in points])
    y_px = np.array([p.y_px for p in points])
    found = np.array([p.found for p in points], dtype=bool)
    if axis_m is None:
        idx = np.flatnonzero(found)[: settings.axis_frames]
        if idx.size:
            axis = np.array([np.median(_to_m(x_px[idx], 0, spacing, origin)), np.median(_to_m(y_px[idx], 1, spacing, origin))])
        else:
            axis = np.array([np.nan, np.nan])
    else:
        axis = np.asarray(axis_m, dtype=float)
        if axis.shape != (2,) or not np.all(np.isfinite(axis)):
            raise ValueError(f"axis_m must be (x, y) finite (got {axis_m!r})")
    return Track(
        x_m=_to_m(x_px, 0, spacing, origin),
        y_m=_to_m(y_px, 1, spacing, origin),
        x_px=x_px,
        y_px=y_px,
        found=found,
        confidence=np.array([p.confidence for p in points]),
        roi_px=np.array([p.roi_px for p in points], dtype=int).reshape(n, 4),
        axis_m=axis,
        pixel_spacing_m=spacing,
        origin_m=origin,
    )


def track_centroid(
    frames,
    pixel_spacing_m,
    start_px,
    needle_radius_m: float = 0.635e-3,
    origin_m=(0.0, 0.0),
    threshold: float = 0.75,
    roi_radii: float = 10.0,
) -> Track:
    """The paper's tracker exactly (Rossa et al. §V-A), the baseline for :func:`track`.

    ROI ``roi_radii`` radii wide around the previous position, imadjust-like
    stretch, threshold, centroid of all candidate pixels. No gating, no
    missing frames (every frame is "found", confidence 1), no tail handling:
    the centroid is reported as the needle position.
    """
    arr = _validate_frames(frames)
    n, rows, cols = arr.shape
    spacing = _spacing_pair(pixel_spacing_m)
    origin = np.asarray(origin_m, dtype=float)
    half = roi_half_size_px(needle_radius_m, spacing, roi_radii)
    pred = check_start_px(start_px, (rows, cols))
    x_px, y_px = np.empty(n), np.empty(n)
    rois = np.zeros((n, 4), dtype=int)
    for j in range(n):
        window = _window((rows, cols), pred, half)
        rois[j] = window
        c0, r0, c1, r1 = window
        s = _stretch(arr[j, r0:r1, c0:c1].astype(np.float32), 0.01)
        ys, xs = np.nonzero(s >= threshold)
        if xs.size:
            pred = np.array([c0 + xs.mean(), r0 + ys.mean()])
        x_px[j], y_px[j] = pred
    return Track(
        x_m=_to_m(x_px, 0, spacing, origin),
        y_m=_to_m(y_px, 1, spacing, origin),
        x_px=x_px,
        y_px=y_px,
        found=np.ones(n, dtype=bool),
        confidence=np.ones(n),
        roi_px=rois,
        axis_m=np.array([_to_m(x_px[0], 0, spacing, origin), _to_m(y_px[0], 1, spacing, origin)]),
        pixel_spacing_m=spacing,
        origin_m=origin,
    )
