r"""Needle segmentation in longitudinal images: a longitudinal ultrasound plane, or a camera behind a phantom.

:func:`segment` finds the needle's centreline -- a second-order polynomial
fitted by RANSAC, as in Lehmann et al. §III (Figs. 4–5) and Rossa et al. §V-A --
and its tip, where the arc length of the fitted curve from the entry point
equals the inserted length known from the insertion robot:

.. math::  s(u) = \int_{u_e}^{u} \sqrt{1 + p'(t)^2}\,dt = l_{in} / h ,

with ``p`` the polynomial in pixels, ``u_e`` the entry and ``h`` the pixel
size; without the inserted length, where the needle's evidence along the
curve ends. Two ways to find the candidate pixels:

``method="ridge"`` (default, :mod:`.segment_ridge`)
    for real frames: only inside the scan region (detected,
    :func:`.region.find_scan_region`, or the user's ``roi``), a multi-scale
    ridge filter tuned to the needle's width with a two-sided contrast test
    (:mod:`.ridge`: a thin line beats a wide band and a step edge), and RANSAC
    curves judged against the region (no curve hugging its border or
    spanning it wall to wall; the one entering at its edge, or at the given
    entry, preferred).
``method="paper"`` (:mod:`.segment_paper`)
    the papers' pipeline as a baseline: contrast stretch, Wiener filter,
    Sobel edges, the filled contour, RANSAC.

The ROI is applied before any filtering (the image is cut to it). "No
needle" is an answer: :class:`NoNeedle` (a ValueError) with the reason, rather
than a border or a wall. The polynomial is ``y(x)`` for a needle along the
rows (``axis="x"``) or ``x(y)`` along the columns (``axis="y"``); by default
``"y"`` only when the given entry lies on the top or bottom border of the
region.

Coordinates: pixel (x, y) = (column, row) of the full image; metres are
``origin + px * h``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import check_in_range
from .needle_fit import QuadraticModel, arc_length_tip, arc_table, border_margin, fit_needle
from .region import ScanRegion, find_scan_region, region_from_roi
from .segment_paper import MIN_SNR, candidate_points, enhance, intensity_tip, paper_curve, wiener
from .segment_ridge import ridge_curve

__all__ = [
    "QuadraticModel",
    "SegmentSettings",
    "Segmentation",
    "NoNeedle",
    "enhance",
    "wiener",
    "candidate_points",
    "fit_needle",
    "arc_length_tip",
    "intensity_tip",
    "border_margin",
    "segment",
    "POLARITIES",
    "METHODS",
    "MIN_SNR",
    "MIN_RADIUS_PX",
]

POLARITIES = ("dark", "bright", "auto")
METHODS = ("ridge", "paper")

#: The needle's radius in pixels must lie in [MIN_RADIUS_PX, min(rows, cols) / 4]: a pixel
#: spacing that makes it smaller or larger is a wrong spacing, and filters sized by it would
#: be empty or unbounded (issue 12: 1e-9 mm/px).
MIN_RADIUS_PX = 0.3


class NoNeedle(ValueError):
    """No needle in the image; ``str()`` says why (a line hugging the border, too faint, ...)."""


# ------------------------------------------------------------------ settings / result
@dataclass(frozen=True)
class SegmentSettings:
    """Tuning of :func:`segment` (module docstring).

    Parameters
    ----------
    needle_radius_m : float
        Outer radius, m; sets the closing, the profile width and the tip run.
    max_width_m : float
        Widest run of candidate pixels across a column still taken as needle, m.
    wiener_size : int
        Wiener window, px (odd).
    edge_percentile : float
        Sobel magnitudes below this percentile are never edges (the Otsu
        threshold of the Sobel image is used when higher).
    residual_px : float
        RANSAC inlier distance, px.
    max_curves : int
        Curves tried by sequential RANSAC.
    min_inliers : int
        Fewest inlier points for a curve.
    min_extent_m : float
        Shortest connected piece of candidate pixels kept (along the needle axis), m.
    entry_tolerance_px : float
        Largest distance from a given entry point to the needle curve, px.
    max_trials : int
        RANSAC trials per curve.
    seed : int
        Seed of RANSAC's random sampling (results are reproducible).

    ``max_width_m``, ``wiener_size`` and ``edge_percentile`` tune the papers'
    pipeline (``method="paper"``) only.
    """

    needle_radius_m: float = 0.635e-3
    max_width_m: float = 3.0e-3
    wiener_size: int = 5
    edge_percentile: float = 90.0
    residual_px: float = 2.0
    max_curves: int = 4
    min_inliers: int = 20
    min_extent_m: float = 3.0e-3
    entry_tolerance_px: float = 8.0
    max_trials: int = 300
    seed: int = 0

    def __post_init__(self):
        check_in_range("needle_radius_m", self.needle_radius_m, 0.0, 0.01, "m")
        check_in_range("max_width_m", self.max_width_m, 0.0, 0.05, "m")
        if int(self.wiener_size) != self.wiener_size or self.wiener_size < 3 or self.wiener_size % 2 == 0:
            raise ValueError(f"wiener_size must be an odd integer >= 3 (got {self.wiener_size!r})")
        check_in_range("edge_percentile", self.edge_percentile, 0.0, 100.0)
        check_in_range("residual_px", self.residual_px, 0.0, 100.0, "px")
        check_in_range("max_curves", self.max_curves, 1, 20, closed_low=True)
        check_in_range("min_inliers", self.min_inliers, 3, 100_000, closed_low=True)
        check_in_range("min_extent_m", self.min_extent_m, 0.0, 1.0, "m", closed_low=True)
        check_in_range("entry_tolerance_px", self.entry_tolerance_px, 0.0, 1000.0, "px")
        check_in_range("max_trials", self.max_trials, 1, 100_000, closed_low=True)


@dataclass(frozen=True)
class Segmentation:
    """Result of :func:`segment` (frozen; new fields go at the end with defaults).

    Attributes
    ----------
    tip_px, entry_px : (2,) arrays
        (x, y) pixels of the full image.
    tip_m, entry_m : (2,) arrays
        ``origin + px * pixel_spacing``, m.
    curve_px : (k, 2) array
        The fitted centreline from the entry to the tip, about one point per pixel.
    coefficients : (3,) array
        ``p(u) = c0 + c1 u + c2 u^2`` in pixels of the full image, ``u`` along ``axis``.
    axis : {"x", "y"}
        ``"x"``: y = p(x); ``"y"``: x = p(y).
    method : {"arc-length", "intensity"}
        How the tip was found.
    polarity : {"dark", "bright"}
        The needle's polarity used.
    length_px : float
        Arc length of ``curve_px``, px.
    inliers : int
        RANSAC inlier points of the needle.
    intensity_tip_px : (2,) array or None
        Where the needle's evidence along the curve ends (also computed when
        the arc length was used, as a cross-check), None if not found.
    snr : float
        How far the needle stands out: the mean contrast of its inliers over
        the image's noise (ridge: two-sided contrast, at least
        ``segment_ridge.MIN_EVIDENCE``; paper: at least ``MIN_SNR``).
    confidence : float
        In [0, 1]: the fraction of the needle's span holding line pixels times
        ``min(1, snr / (2 x the least snr))`` (ridge); paper: ``min(1, snr / (2 MIN_SNR))``.
    evidence : {"ridge", "paper"}
        The candidate method used.
    region : ScanRegion or None
        The scan region (or ROI) searched; None for the paper method without an ROI.
    """

    tip_px: np.ndarray
    tip_m: np.ndarray
    entry_px: np.ndarray
    entry_m: np.ndarray
    curve_px: np.ndarray
    coefficients: np.ndarray
    axis: str
    method: str
    polarity: str
    length_px: float
    inliers: int
    intensity_tip_px: np.ndarray | None
    snr: float
    confidence: float = 1.0
    evidence: str = "ridge"
    region: ScanRegion | None = None


# ------------------------------------------------------------------ segment
def _choose_axis(bbox, entry_px) -> str:
    """"y" when the entry lies on the top or bottom edge of the box (x0, y0, x1, y1), and not on a side."""
    if entry_px is None:
        return "x"
    x, y = entry_px
    x0, y0, x1, y1 = bbox
    m = 0.05
    w, hgt = x1 - x0, y1 - y0
    on_lr = x <= x0 + m * w or x >= x1 - 1 - m * w
    on_tb = y <= y0 + m * hgt or y >= y1 - 1 - m * hgt
    return "y" if on_tb and not on_lr else "x"


def _check_image(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 2 or img.shape[0] < 16 or img.shape[1] < 16:
        raise ValueError(f"image must be 2-D and at least 16x16 px (got shape {img.shape})")
    if not np.issubdtype(img.dtype, np.number) or np.issubdtype(img.dtype, np.complexfloating):
        raise ValueError(f"image must be real numbers (got dtype {img.dtype})")
    if np.issubdtype(img.dtype, np.floating) and not np.all(np.isfinite(img)):
        raise ValueError("image must be finite (NaN or inf pixels found)")
    if img.min() == img.max():
        raise ValueError("image is flat (no contrast): no needle to segment")
    return img


def _check_spacing(pixel_spacing_m, shape, radius_m: float) -> float:
    """The pixel spacing, refused when it puts the needle radius outside [MIN_RADIUS_PX, min side / 4] px."""
    h = check_in_range("pixel spacing", pixel_spacing_m, 0.0, 0.01, "m")
    top = min(shape) / 4.0
    r_px = radius_m / h
    if not (MIN_RADIUS_PX <= r_px <= top):
        lo, hi = radius_m / top, radius_m / MIN_RADIUS_PX
        raise ValueError(
            f"pixel spacing {h:.3g} m makes the needle radius ({radius_m * 1e3:g} mm) {r_px:.3g} px; "
            f"for this {shape[1]}x{shape[0]} px image the spacing must be in [{lo:.3g}, {hi:.3g}] m"
        )
    return h


def _check_entry(entry_px, shape):
    if entry_px is None:
        return None
    rows, cols = shape
    e = np.asarray(entry_px, dtype=float)
    if e.shape != (2,) or not np.all(np.isfinite(e)):
        raise ValueError(f"entry_px must be (x, y) finite pixels (got {entry_px!r})")
    if not (0 <= e[0] <= cols - 1 and 0 <= e[1] <= rows - 1):
        raise ValueError(
            f"entry point must be inside the image, x in [0, {cols - 1}] and y in [0, {rows - 1}] px (got {e[0]:g}, {e[1]:g})"
        )
    return e


def _region(img, roi, method: str, scan_region: str) -> ScanRegion | None:
    """The region searched: the ROI (and the scan region inside it), the detected scan region, or None."""
    if scan_region not in ("auto", "none"):
        raise ValueError(f"scan_region must be 'auto' or 'none' (got {scan_region!r})")
    if roi is not None:
        base = region_from_roi(roi, img.shape)
        if method == "paper" or scan_region == "none":
            return base
        x0, y0, x1, y1 = base.bbox_px
        try:
            inner = find_scan_region(img[y0:y1, x0:x1])
        except ValueError:
            return base
        mask = np.zeros(img.shape, dtype=bool)
        mask[y0:y1, x0:x1] = inner.mask
        ix0, iy0, ix1, iy1 = inner.bbox_px
        return ScanRegion("roi", (x0 + ix0, y0 + iy0, x0 + ix1, y0 + iy1), mask)
    if method == "paper":
        return None
    if scan_region == "none":  # the whole image is searched
        return ScanRegion("image", (0, 0, img.shape[1], img.shape[0]), np.ones(img.shape, dtype=bool))
    return find_scan_region(img)


def segment(
    image,
    pixel_spacing_m,
    entry_px=None,
    inserted_length_m: float | None = None,
    polarity: str = "auto",
    origin_m=(0.0, 0.0),
    axis: str | None = None,
    settings: SegmentSettings = SegmentSettings(),
    *,
    roi=None,
    method: str = "ridge",
    scan_region: str = "auto",
) -> Segmentation:
    """Find the needle and its tip in one longitudinal image (module docstring).

    Parameters
    ----------
    image : (rows, cols) array
        Grey levels (any real dtype).
    pixel_spacing_m : float
        Square pixel size, m, in (0, 10 mm], and such that the needle radius
        is at least ``MIN_RADIUS_PX`` and at most 1/4 of the image's smaller side.
    entry_px : (x, y), optional
        Where the needle enters the tissue, px; must be inside the image (and the ROI).
    inserted_length_m : float, optional
        Inserted length l_in, m; then the tip is found by arc length, else by
        where the needle's evidence ends.
    polarity : {"auto", "dark", "bright"}
    origin_m : (float, float)
        Position of pixel (0, 0), m.
    axis : {"x", "y"}, optional
        Needle along the rows (y = p(x)) or the columns (x = p(y)).
    settings : SegmentSettings
    roi : (x0, y0, x1, y1), optional
        Region of interest, px (x1, y1 exclusive): the image is cut to it
        before any filtering.
    method : {"ridge", "paper"}
        Candidate pixels (module docstring).
    scan_region : {"auto", "none"}
        Detect the scan region (ridge method), or search the whole image / ROI.

    Raises
    ------
    NoNeedle
        No needle (a ValueError; the message says why).
    ValueError
        Bad input (one line naming the parameter), no scan region found, or
        an inserted length beyond the image.
    """
    img = _check_image(image)
    if polarity not in POLARITIES:
        raise ValueError(f"polarity must be one of {', '.join(POLARITIES)} (got {polarity!r})")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)} (got {method!r})")
    h = _check_spacing(pixel_spacing_m, img.shape, settings.needle_radius_m)
    entry = _check_entry(entry_px, img.shape)
    if inserted_length_m is not None:
        check_in_range("inserted length", inserted_length_m, 0.0, 10.0, "m")
    if axis is not None and axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y' (got {axis!r})")
    region = _region(img, roi, method, scan_region)
    x0, y0, x1, y1 = region.bbox_px if region is not None else (0, 0, img.shape[1], img.shape[0])
    if entry is not None and not (x0 <= entry[0] <= x1 - 1 and y0 <= entry[1] <= y1 - 1):
        if roi is not None:
            raise ValueError(f"entry point ({entry[0]:g}, {entry[1]:g}) is outside the region searched ({x0}, {y0}, {x1}, {y1}) px")
        # an entry clicked on (or just off) the detected scan region's edge: the crop grows to hold it
        x0, y0 = min(x0, int(math.floor(entry[0]))), min(y0, int(math.floor(entry[1])))
        x1, y1 = max(x1, int(math.floor(entry[0])) + 1), max(y1, int(math.floor(entry[1])) + 1)
    if axis is None:
        axis = _choose_axis((x0, y0, x1, y1), entry)
    crop = img[y0:y1, x0:x1]
    local = None if entry is None else entry - (x0, y0)
    entry_uv = None if local is None else ((local[0], local[1]) if axis == "x" else (local[1], local[0]))
    if method == "paper":
        curve, pol, work, snr = paper_curve(crop, h, axis, entry_uv, polarity, settings)
        u_entry, direction = _paper_entry(curve, entry_uv, settings.needle_radius_m / h, work.shape[1])
        r_px = settings.needle_radius_m / h
        u_int = intensity_tip(work, curve.model, u_entry, direction, r_px, "x", (curve.u_min, curve.u_max))
        confidence = min(1.0, snr / (2.0 * MIN_SNR))
    else:
        found = ridge_curve(crop, region.mask[y0:y1, x0:x1], h, axis, entry_uv, polarity, settings)
        curve, pol, snr, confidence = found.curve, found.polarity, found.snr, found.confidence
        u_entry, direction, u_int = found.u_entry, found.direction, found.u_tip
    extent = crop.shape[1] if axis == "x" else crop.shape[0]
    return _result(curve, u_entry, direction, u_int, inserted_length_m, h, axis, extent, (x0, y0), origin_m,
                   pol, snr, confidence, method, region)


def _paper_entry(curve, entry_uv, radius_px: float, extent: int):
    """(u_entry, direction) of the paper method: the given entry, else the inlier end nearer an image border."""
    if entry_uv is not None:
        u_entry = float(entry_uv[0])
        return u_entry, (1.0 if abs(curve.u_max - u_entry) >= abs(u_entry - curve.u_min) else -1.0)
    # a needle that reaches the border enters from outside the image: its entry is the border itself
    margin = border_margin(radius_px)
    if curve.u_min <= (extent - 1) - curve.u_max:
        return (0.0 if curve.u_min <= margin else curve.u_min), 1.0
    return (float(extent - 1) if curve.u_max >= extent - 1 - margin else curve.u_max), -1.0


def _result(curve, u_entry, direction, u_int, inserted_length_m, h, axis, extent, offset, origin_m,
            polarity, snr, confidence, method, region) -> Segmentation:
    """The tip (arc length or evidence end) and the result in full-image pixels and metres."""
    model = curve.model
    if inserted_length_m is not None:
        u_tip = arc_length_tip(model, u_entry, direction, inserted_length_m / h, extent)
        tip_method = "arc-length"
    else:
        if u_int is None:
            raise ValueError("no needle tip found along the curve; give inserted_length_m")
        u_tip, tip_method = u_int, "intensity"
    uu, s = arc_table(model, u_entry, u_tip, step=1.0)
    pts_uv = np.column_stack([uu, model(uu)])
    off = np.asarray(offset, dtype=float)
    to_xy = (lambda a: a + off) if axis == "x" else (lambda a: a[..., ::-1] + off)
    # the polynomial in full-image pixels: u' = u + du, v' = v + dv
    du, dv = (off[0], off[1]) if axis == "x" else (off[1], off[0])
    c0, c1, c2 = model.coef
    coef = np.array([c0 - c1 * du + c2 * du * du + dv, c1 - 2.0 * c2 * du, c2])
    origin = np.asarray(origin_m, dtype=float)
    tip = to_xy(np.array([u_tip, float(model(u_tip))]))
    entry = to_xy(np.array([u_entry, float(model(u_entry))]))
    itip = None if u_int is None else to_xy(np.array([u_int, float(model(u_int))]))
    return Segmentation(
        tip_px=tip,
        tip_m=origin + tip * h,
        entry_px=entry,
        entry_m=origin + entry * h,
        curve_px=to_xy(pts_uv),
        coefficients=coef,
        axis=axis,
        method=tip_method,
        polarity=polarity,
        length_px=float(s[-1]),
        inliers=int(curve.inliers.size),
        intensity_tip_px=itip,
        snr=float(snr),
        confidence=float(np.clip(confidence, 0.0, 1.0)),
        evidence=method,
        region=region,
    )
