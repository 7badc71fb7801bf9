r"""Where the image data are: a user's region of interest, the scan region of an ultrasound frame.

Real B-mode frames show the ultrasound data inside a black (or dark grey)
margin: a rectangle for a linear probe, a sector for a convex one. The margin
holds burnt-in text, a depth scale, focus and orientation marks, and its
border with the data is the longest, straightest, highest-contrast edge of
the frame -- exactly what a line detector fits first. So the segmentation
works only inside the scan region and ignores a band along its border.

:func:`check_roi`
    A user's ``roi=(x0, y0, x1, y1)`` (pixels, x1 and y1 exclusive): inside
    the image, not empty, at least :data:`MIN_ROI_PX` on each side.
:func:`find_scan_region`
    Automatic detection. The margin level ``m`` is the median of the
    frame's outermost pixels (when at least 30 % of them lie within ``d / 2``
    of it, with ``d`` = 4 % of the 1st-99th percentile range; else there is
    no margin and the region is the whole image). Pixels differing from ``m``
    by more than ``d``, or whose 5 x 5 neighbourhood spans more than ``d``
    (speckle, as opposed to the flat margin), are data. The data mask is
    opened over 9 px (text and tick marks fall away), closed over 3 px
    (speckle nulls), its largest connected piece kept and its convex hull
    filled row by row and column by column (both scan-region shapes are
    convex: this is their hull; dark water or shadow inside the region stays in it). The hull filling >= 92 % of its bounding box is a
    rectangle, else a sector (the hull itself); a region covering >= 97 % of
    the frame means there is no margin (a camera frame, a cropped export).
    The work is done on the frame subsampled to about 160 rows.
:func:`check_tracking_window`
    The transverse tracker's window (10 needle radii) must fit the image
    and span at least :data:`MIN_ROI_PX`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

__all__ = ["ScanRegion", "MIN_ROI_PX", "border_distance", "check_roi", "find_scan_region", "region_from_roi", "check_tracking_window", "track_in_roi"]

#: Smallest side of a region of interest, px.
MIN_ROI_PX = 5

KINDS = ("rectangle", "sector", "image", "roi")


@dataclass(frozen=True)
class ScanRegion:
    """The part of an image holding ultrasound data.

    Attributes
    ----------
    kind : {"rectangle", "sector", "image", "roi"}
        Detected rectangle or sector, the whole image (no margin found), or
        a user's ROI.
    bbox_px : (x0, y0, x1, y1)
        Bounding box, px (x1, y1 exclusive).
    mask : (rows, cols) bool array
        The region (not copied: do not change it).
    """

    kind: str
    bbox_px: tuple[int, int, int, int]
    mask: np.ndarray

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)} (got {self.kind!r})")
        m = self.mask
        if not (isinstance(m, np.ndarray) and m.dtype == bool and m.ndim == 2):
            raise ValueError(f"mask must be a 2-D bool array (got {getattr(m, 'dtype', type(m).__name__)}); "
                             "pass np.asarray(mask, dtype=bool)")

    def distance_to_border(self) -> np.ndarray:
        """Distance of every pixel inside the region to its border, px (0 outside)."""
        x0, y0, x1, y1 = self.bbox_px
        rows, cols = self.mask.shape
        if self.kind != "sector":
            yy = np.arange(rows, dtype=np.float32)[:, None]
            xx = np.arange(cols, dtype=np.float32)[None, :]
            d = np.minimum(np.minimum(xx - x0 + 1, x1 - xx), np.minimum(yy - y0 + 1, y1 - yy))
            return np.where(self.mask, np.maximum(d, 0.0), 0.0).astype(np.float32)
        return ndi.distance_transform_edt(np.pad(self.mask, 1)).astype(np.float32)[1:-1, 1:-1]


def border_distance(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance of every pixel of ``mask`` to the nearest pixel outside it or outside the array.

    ``scipy.ndimage.distance_transform_edt`` of the mask padded with one
    False pixel; for a full mask (a rectangular region cut to its box) the
    same integers in closed form.
    """
    m = np.asarray(mask, dtype=bool)
    if m.all():
        rows, cols = m.shape
        r = np.arange(rows, dtype=float)
        c = np.arange(cols, dtype=float)
        return np.minimum(np.minimum(r + 1, rows - r)[:, None], np.minimum(c + 1, cols - c)[None, :])
    return ndi.distance_transform_edt(np.pad(m, 1))[1:-1, 1:-1]


def check_roi(roi, shape) -> tuple[int, int, int, int]:
    """``roi`` = (x0, y0, x1, y1) as ints, or ValueError naming the ROI and the image size.

    Pixels, x1 and y1 exclusive; ``shape`` is the image's (rows, cols).
    """
    rows, cols = (int(v) for v in shape[:2])
    size = f"the {cols}x{rows} px image"
    try:
        vals = [float(v) for v in roi]
    except (TypeError, ValueError):
        raise ValueError(f"roi must be (x0, y0, x1, y1) pixels (got {roi!r}) for {size}") from None
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"roi must be four finite numbers x0, y0, x1, y1 (got {roi!r}) for {size}")
    x0, y0, x1, y1 = (int(round(v)) for v in vals)
    shown = f"roi ({x0}, {y0}, {x1}, {y1})"
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"{shown} is empty: it needs x0 < x1 and y0 < y1 (in {size})")
    if x0 < 0 or y0 < 0 or x1 > cols or y1 > rows:
        raise ValueError(f"{shown} is outside {size}: it needs 0 <= x0 < x1 <= {cols} and 0 <= y0 < y1 <= {rows}")
    if x1 - x0 < MIN_ROI_PX or y1 - y0 < MIN_ROI_PX:
        raise ValueError(f"{shown} is {x1 - x0}x{y1 - y0} px, under {MIN_ROI_PX} px on a side (in {size})")
    return x0, y0, x1, y1


def region_from_roi(roi, shape) -> ScanRegion:
    """The :class:`ScanRegion` of a checked user ROI."""
    x0, y0, x1, y1 = check_roi(roi, shape)
    mask = np.zeros(shape[:2], dtype=bool)
    mask[y0:y1, x0:x1] = True
    return ScanRegion("roi", (x0, y0, x1, y1), mask)


def find_scan_region(image, *, min_fraction: float = 0.05) -> ScanRegion:
    """The scan region of a B-mode frame (module docstring).

    Raises
    ------
    ValueError
        When no area brighter than the margin covers ``min_fraction`` of the
        image ("no scan region found ... give roi").
    """
    img = np.asarray(image)
    rows, cols = img.shape
    step = max(1, int(min(rows, cols) // 160))
    small = np.ascontiguousarray(img[::step, ::step], dtype=np.float32)
    lo, hi = np.percentile(small, [1.0, 99.0])
    if hi <= lo:
        raise ValueError(f"no scan region found in the {cols}x{rows} px image (it is flat); give roi=(x0, y0, x1, y1)")
    delta = 0.04 * (hi - lo)
    edge = np.concatenate([small[0], small[-1], small[:, 0], small[:, -1]])
    margin = float(np.median(edge))
    if np.mean(np.abs(edge - margin) <= 0.5 * delta) < 0.3:  # the frame's edge is not a flat margin
        return ScanRegion("image", (0, 0, cols, rows), np.ones((rows, cols), dtype=bool))
    spread = _extreme3(small, np.maximum) - _extreme3(small, np.minimum)
    data = (np.abs(small - margin) > delta) | (spread > delta)
    data = _box(_box(data, 9, np.logical_and), 9, np.logical_or)  # opening: text, ticks go
    data = _box(data, 3, np.logical_and)  # undo the 3 x 3 spread's one-pixel growth
    labels, n = ndi.label(data)
    if n == 0:
        raise ValueError(f"no scan region found in the {cols}x{rows} px image; give roi=(x0, y0, x1, y1)")
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    biggest = labels == int(np.argmax(sizes))
    if biggest.sum() < min_fraction * small.size:
        raise ValueError(
            f"no scan region found in the {cols}x{rows} px image (no area brighter than the margin covers "
            f"{100 * min_fraction:g} % of it); give roi=(x0, y0, x1, y1)"
        )
    hull = _fill_convex(biggest)
    rr, cc = np.flatnonzero(hull.any(axis=1)), np.flatnonzero(hull.any(axis=0))
    y0, y1 = int(rr[0]) * step, min(int(rr[-1] + 1) * step, rows)
    x0, x1 = int(cc[0]) * step, min(int(cc[-1] + 1) * step, cols)
    box_area = (rr[-1] - rr[0] + 1) * (cc[-1] - cc[0] + 1)
    if hull.sum() >= 0.97 * small.size:
        return ScanRegion("image", (0, 0, cols, rows), np.ones((rows, cols), dtype=bool))
    if hull.sum() >= 0.92 * box_area:
        mask = np.zeros((rows, cols), dtype=bool)
        mask[y0:y1, x0:x1] = True
        return ScanRegion("rectangle", (x0, y0, x1, y1), mask)
    full = np.repeat(np.repeat(hull, step, axis=0), step, axis=1)[:rows, :cols]
    mask = np.zeros((rows, cols), dtype=bool)
    mask[: full.shape[0], : full.shape[1]] = full
    return ScanRegion("sector", (x0, y0, x1, y1), mask)


def _fill_convex(mask: np.ndarray) -> np.ndarray:
    """``mask`` filled between its first and last pixel of every row, then of every column.

    For the convex shapes of a scan region this is its convex hull (dark water
    or shadow inside the region is filled) at a fraction of the cost.
    """

    def filled(m, axis):  # between the first and the last True along axis (argmax: the first True)
        n = m.shape[axis]
        first = np.expand_dims(np.argmax(m, axis=axis), axis)
        last = n - 1 - np.expand_dims(np.argmax(np.flip(m, axis), axis=axis), axis)
        idx = np.expand_dims(np.arange(n), 1 - axis)
        return (idx >= first) & (idx <= last) & m.any(axis=axis, keepdims=True)

    rows = filled(mask, 1)
    return filled(rows, 0) | rows


def _extreme3(img: np.ndarray, op) -> np.ndarray:
    """``op`` (np.maximum or np.minimum) over each 3 x 3 neighbourhood, the edge pixel repeated outside.

    What ``scipy.ndimage.maximum_filter(img, 3)`` / ``minimum_filter`` give
    (their "reflect" border repeats the edge pixel at distance one), by
    shifted slices: a few times faster on the frame's small copy.
    """
    out = img.copy()
    op(out[1:], img[:-1], out=out[1:])
    op(out[:-1], img[1:], out=out[:-1])
    rows = out.copy()
    op(out[:, 1:], rows[:, :-1], out=out[:, 1:])
    op(out[:, :-1], rows[:, 1:], out=out[:, :-1])
    return out


def _box(mask: np.ndarray, size: int, op) -> np.ndarray:
    """Erosion (``op`` = np.logical_and) or dilation (np.logical_or) of a bool mask by a ``size`` x ``size`` square.

    Outside the mask counts as False (``scipy.ndimage.minimum_filter`` /
    ``maximum_filter`` with ``mode="constant"`` on 0/1, ``size`` odd), by
    shifted slices along each axis in turn.
    """
    half = size // 2
    out = mask
    for axis in (0, 1):
        src = np.moveaxis(out, axis, 0)
        n = src.shape[0]
        res = src.copy()
        for k in range(1, half + 1):
            if k >= n:  # the window reaches past both ends: outside is False
                if op is np.logical_and:
                    res[:] = False
                break
            op(res[k:], src[:-k], out=res[k:])
            op(res[:-k], src[k:], out=res[:-k])
            if op is np.logical_and:
                res[:k] = False
                res[-k:] = False
        out = np.moveaxis(res, 0, axis)
    return np.ascontiguousarray(out)


def check_tracking_window(needle_radius_m: float, pixel_spacing_m, shape) -> tuple[int, int]:
    """The transverse tracker's window (10 needle radii) must fit in the image and span >= MIN_ROI_PX.

    Returns the window's (width, height) in px; raises ValueError naming the
    window, the image size and the parameters to check.
    """
    from .transverse import roi_half_size_px

    rows, cols = shape[:2]
    half = roi_half_size_px(needle_radius_m, pixel_spacing_m)
    wx, wy = (2 * int(v) + 1 for v in half)
    sx, sy = (float(v) for v in np.broadcast_to(np.asarray(pixel_spacing_m, dtype=float), (2,)))
    if wx > cols or wy > rows:
        raise ValueError(
            f"the tracking window (10 needle radii = {wx}x{wy} px) is larger than the {cols}x{rows} px image: "
            "check pixel_spacing_m and needle_radius_m"
        )
    width = 10.0 * needle_radius_m / max(sx, sy)
    if width < MIN_ROI_PX:
        raise ValueError(
            f"the tracking window (10 needle radii) is {width:.1f} px, under {MIN_ROI_PX} px: "
            "check pixel_spacing_m and needle_radius_m"
        )
    return wx, wy


def track_in_roi(frames, pixel_spacing_m, roi, *, needle_radius_m: float = 0.635e-3, start_px=None, origin_m=(0.0, 0.0), **kwargs):
    """:func:`.transverse.track` on the frames cut to ``roi`` (before any filtering).

    Positions in metres keep the full frame's origin; the pixel results
    (``x_px``, ``y_px``, ``roi_px``) are given in full-frame pixels.
    ``start_px`` is in full-frame pixels and must lie inside the ROI; other
    keywords go to :func:`~.transverse.track`.
    """
    import dataclasses

    from .transverse import track

    arr = np.asarray(frames)
    if arr.ndim == 2:
        arr = arr[None]
    x0, y0, x1, y1 = check_roi(roi, arr.shape[-2:])
    check_tracking_window(needle_radius_m, pixel_spacing_m, (y1 - y0, x1 - x0))
    sx, sy = (float(v) for v in np.broadcast_to(np.asarray(pixel_spacing_m, dtype=float), (2,)))
    start = None
    if start_px is not None:
        sxp, syp = (float(v) for v in start_px)
        if not (x0 <= sxp <= x1 - 1 and y0 <= syp <= y1 - 1):
            raise ValueError(f"start_px ({sxp:g}, {syp:g}) is outside the roi ({x0}, {y0}, {x1}, {y1})")
        start = (sxp - x0, syp - y0)
    org = (float(origin_m[0]) + x0 * sx, float(origin_m[1]) + y0 * sy)
    res = track(arr[:, y0:y1, x0:x1], pixel_spacing_m, needle_radius_m, start_px=start, origin_m=org, **kwargs)
    shift = np.array([x0, y0, x0, y0])
    return dataclasses.replace(
        res, x_px=res.x_px + x0, y_px=res.y_px + y0, roi_px=res.roi_px + shift, origin_m=np.asarray(origin_m, dtype=float)
    )


def sector_apex(mask: np.ndarray) -> tuple[float, float] | None:
    """(row, col) where a sector's two straight side edges meet (the convex probe's beams fan out from it).

    Fitted by least squares to the first and the last column of ``mask``
    in the middle half of its rows (the side edges there, clear of the
    arcs at the top and the bottom). None when the sides are (nearly)
    parallel, the region is too small, or they meet below its top (not
    a sector: the beams run along the rows' normal, down the columns).
    """
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size < 8:
        return None
    r = rows[(rows >= rows[0] + 0.25 * rows.size) & (rows <= rows[0] + 0.75 * rows.size)].astype(float)
    left = np.argmax(mask[r.astype(int)], axis=1).astype(float)
    right = mask.shape[1] - 1 - np.argmax(mask[r.astype(int), ::-1], axis=1).astype(float)
    (bl, al), (br, ar) = np.polyfit(r, left, 1), np.polyfit(r, right, 1)  # col = a + b row
    if bl - br >= -1e-3:  # the sides do not widen downwards
        return None
    row = (al - ar) / (br - bl)
    if row > rows[0]:
        return None
    return float(row), float(al + bl * row)
