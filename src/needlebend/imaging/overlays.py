"""Pixel overlays of the imaging results: RGB uint8 arrays to write as PNG (no plotting library).

* :func:`segmentation_overlay` -- the fitted centreline (cyan), the entry
  (yellow cross), the tip (red cross) and the outline of the region searched
  (grey) on a longitudinal frame.
* :func:`track_overlay` -- one transverse frame with the tracker's window
  (yellow when found, red when not) and the found cross-section (green
  circle and cross).
"""

from __future__ import annotations

import numpy as np

__all__ = ["to_rgb", "draw_cross", "segmentation_overlay", "track_overlay"]

CURVE = (0, 200, 255)
ENTRY = (255, 210, 0)
TIP = (255, 40, 40)
REGION = (150, 150, 150)
FOUND = (0, 255, 80)
WINDOW_FOUND = (255, 210, 0)
WINDOW_MISSED = (255, 60, 60)


def to_rgb(frame: np.ndarray) -> np.ndarray:
    """A grey frame as uint8 RGB (any other dtype stretched to 0-255)."""
    from skimage.exposure import rescale_intensity

    f = np.asarray(frame)
    if f.dtype != np.uint8:
        f = rescale_intensity(f.astype(float), out_range=(0, 255)).astype(np.uint8)
    return np.repeat(f[..., None], 3, axis=-1)


def draw_cross(img: np.ndarray, x: float, y: float, size: int, colour) -> None:
    """A '+' of half-size ``size`` px at (x, y), clipped to the image (in place)."""
    rows, cols = img.shape[:2]
    xi, yi = int(round(x)), int(round(y))
    d = np.arange(-size, size + 1)
    for px, py in ((xi + d, np.full_like(d, yi)), (np.full_like(d, xi), yi + d)):
        ok = (px >= 0) & (px < cols) & (py >= 0) & (py < rows)
        img[py[ok], px[ok]] = colour


def segmentation_overlay(frame: np.ndarray, seg) -> np.ndarray:
    """RGB overlay of a :class:`~.longitudinal.Segmentation` on its frame (module docstring)."""
    img = to_rgb(frame)
    rows, cols = img.shape[:2]
    region = getattr(seg, "region", None)
    if region is not None:
        m = region.mask
        edge = m & ~(np.roll(m, 1, 0) & np.roll(m, -1, 0) & np.roll(m, 1, 1) & np.roll(m, -1, 1))
        img[edge] = REGION
    pts = np.round(seg.curve_px).astype(int)
    ok = (pts[:, 0] >= 0) & (pts[:, 0] < cols) & (pts[:, 1] >= 0) & (pts[:, 1] < rows)
    img[pts[ok, 1], pts[ok, 0]] = CURVE
    draw_cross(img, seg.entry_px[0], seg.entry_px[1], 4, ENTRY)
    draw_cross(img, seg.tip_px[0], seg.tip_px[1], 6, TIP)
    return img


def track_overlay(frame: np.ndarray, result, index: int, radius_px: float) -> np.ndarray:
    """RGB overlay of frame ``index`` of a transverse :class:`~.transverse.Track` (module docstring)."""
    from skimage.draw import circle_perimeter, rectangle_perimeter

    img = to_rgb(frame)
    rows, cols = img.shape[:2]
    c0, r0, c1, r1 = (int(v) for v in result.roi_px[index])
    found = bool(result.found[index])
    rr, cc = rectangle_perimeter((r0, c0), end=(r1 - 1, c1 - 1), shape=(rows, cols), clip=True)
    img[rr, cc] = WINDOW_FOUND if found else WINDOW_MISSED
    if found:
        x, y = float(result.x_px[index]), float(result.y_px[index])
        rad = max(2, int(round(float(radius_px))))
        rr, cc = circle_perimeter(int(round(y)), int(round(x)), rad, shape=(rows, cols))
        img[rr, cc] = FOUND
        draw_cross(img, x, y, 2, FOUND)
    return img
