r"""Realistic camera frames of the papers' setup: a needle in a semi-transparent gel block, seen from the side.

A documented image model (Lehmann et al.'s camera behind the phantom), with a
parameter for each effect real frames show (:class:`CameraScene`):

* the gel block ``gel_px`` (x0, y0, x1, y1) of grey ``gel_grey`` in front of a
  darker background ``background_grey``; its edges are dark lines of
  ``edge_px`` with a bright rim beside them (refraction at the block's faces);
* uneven light: a linear gradient of relative amplitude ``light_gradient``
  along ``light_angle_deg`` times a vignette ``1 - vignette r^2``;
* the needle: dark (``needle_grey``), the band of its outer diameter along a
  constant-curvature centreline that enters the gel at its left face
  (``entry_depth_m`` below the top), with a specular reflection along its
  upper side (a thin bright stripe of ``reflection`` times the gel's grey);
  outside the gel its shaft runs back to the holder;
* the needle holder (a dark block of ``holder_px`` (width, height) where the
  shaft leaves it, ``holder_gap_m`` before the gel) and the robot's arm (a
  grey block above the holder, ``robot=True``);
* Gaussian blur ``blur_px``, additive noise ``noise`` (fraction of full
  scale), and JPEG compression ``jpeg_quality`` (None: none).

The truth is the needle inside the gel: entry on the gel's left face, tip,
centreline (x, y) px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from .._checks import check_in_range, check_nonnegative
from .synthetic_bmode import _band, jpeg
from .synthetic_longitudinal import arc_points

__all__ = ["CameraScene", "CameraTruth", "camera_frame"]


@dataclass(frozen=True)
class CameraScene:
    """Parameters of :func:`camera_frame` (module docstring); lengths m, greys in [0, 1]."""

    shape_px: tuple[int, int] = (480, 640)
    pixel_spacing_m: float = 0.2e-3
    gel_px: tuple[int, int, int, int] = (120, 60, 620, 440)
    gel_grey: float = 0.72
    background_grey: float = 0.28
    edge_px: float = 3.0
    light_gradient: float = 0.3
    light_angle_deg: float = 20.0
    vignette: float = 0.25
    entry_depth_m: float = 0.03
    heading_deg: float = 2.0
    curvature_per_m: float = 3.0
    inserted_length_m: float = 0.06
    needle_radius_m: float = 0.635e-3
    needle_grey: float = 0.18
    reflection: float = 0.5
    holder_px: tuple[int, int] = (50, 36)
    holder_gap_m: float = 0.01
    robot: bool = True
    blur_px: float = 1.0
    noise: float = 0.02
    jpeg_quality: int | None = 85

    def __post_init__(self):
        rows, cols = self.shape_px
        if not (32 <= int(rows) <= 4096 and 32 <= int(cols) <= 4096):
            raise ValueError(f"shape_px must be in [32, 4096] each (got {self.shape_px!r})")
        x0, y0, x1, y1 = self.gel_px
        if not (0 <= x0 < x1 <= cols and 0 <= y0 < y1 <= rows and x1 - x0 >= 32 and y1 - y0 >= 32):
            raise ValueError(f"gel_px must be x0 < x1 <= {cols}, y0 < y1 <= {rows}, at least 32 px (got {self.gel_px!r})")
        check_in_range("pixel_spacing_m", self.pixel_spacing_m, 0.0, 0.005, "m")
        for name in ("gel_grey", "background_grey", "needle_grey", "reflection", "vignette"):
            check_in_range(name, getattr(self, name), 0.0, 1.0, closed_low=True)
        check_in_range("light_gradient", self.light_gradient, 0.0, 0.9, closed_low=True)
        check_nonnegative("edge_px", self.edge_px, "px")
        check_nonnegative("entry_depth_m", self.entry_depth_m, "m")
        check_in_range("heading_deg", self.heading_deg, -80.0, 80.0, "deg")
        check_in_range("inserted_length_m", self.inserted_length_m, 0.0, 1.0, "m")
        check_in_range("needle_radius_m", self.needle_radius_m, 0.0, 0.01, "m")
        check_nonnegative("holder_gap_m", self.holder_gap_m, "m")
        check_nonnegative("blur_px", self.blur_px, "px")
        check_nonnegative("noise", self.noise)
        if self.jpeg_quality is not None:
            check_in_range("jpeg_quality", self.jpeg_quality, 1, 100, closed_low=True)


@dataclass(frozen=True)
class CameraTruth:
    """The needle inside the gel: entry (on the gel's left face), tip and centreline (x, y) px."""

    entry_px: np.ndarray
    tip_px: np.ndarray
    centreline_px: np.ndarray
    pixel_spacing_m: float


def camera_frame(scene: CameraScene, rng: np.random.Generator | int | None = None) -> tuple[np.ndarray, CameraTruth]:
    """One camera frame (uint8) of the needle in the gel and its truth (module docstring)."""
    rng = np.random.default_rng(rng)
    rows, cols = (int(v) for v in scene.shape_px)
    h = scene.pixel_spacing_m
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float32)
    gx0, gy0, gx1, gy1 = scene.gel_px
    gel = (xx >= gx0) & (xx < gx1) & (yy >= gy0) & (yy < gy1)
    img = np.where(gel, scene.gel_grey, scene.background_grey).astype(np.float64)
    # block faces: a dark line with a bright rim inside
    d_edge = np.minimum(np.minimum(np.abs(xx - gx0), np.abs(xx - (gx1 - 1))), np.minimum(np.abs(yy - gy0), np.abs(yy - (gy1 - 1))))
    img = np.where(gel & (d_edge < scene.edge_px), 0.5 * scene.gel_grey, img)
    img = np.where(gel & (d_edge >= scene.edge_px) & (d_edge < 2 * scene.edge_px), np.minimum(1.0, 1.2 * scene.gel_grey), img)
    # the needle: inside the gel from its left face, outside back to the holder
    phi0 = math.radians(scene.heading_deg)
    kappa = scene.curvature_per_m * h
    ex, ey = float(gx0), gy0 + scene.entry_depth_m / h
    inside = arc_points(ex, ey, phi0, kappa, scene.inserted_length_m / h)
    back = scene.holder_gap_m / h
    outside = np.column_stack([ex - np.linspace(back, 0.0, max(2, int(back * 4) + 1)) * math.cos(phi0),
                               ey - np.linspace(back, 0.0, max(2, int(back * 4) + 1)) * math.sin(phi0)])
    r_px = scene.needle_radius_m / h
    band = np.maximum(_band((rows, cols), inside, r_px)[0], _band((rows, cols), outside, r_px)[0])
    img = img * (1.0 - band) + scene.needle_grey * band
    if scene.reflection > 0:  # a thin highlight along the upper side of the shaft
        stripe = _band((rows, cols), inside + np.array([0.0, -0.45 * r_px]), max(0.5, 0.2 * r_px))[0] * band
        img = img + scene.reflection * scene.gel_grey * stripe
    # holder and robot
    hw, hh = scene.holder_px
    hx1 = int(round(ex - back * math.cos(phi0)))
    hyc = int(round(ey - back * math.sin(phi0)))
    img[max(hyc - hh // 2, 0) : min(hyc + hh // 2, rows), max(hx1 - hw, 0) : max(hx1, 0)] = 0.08
    if scene.robot:
        img[max(hyc - hh // 2 - 4 * hh, 0) : max(hyc - hh // 2, 0), max(hx1 - hw // 2 - 20, 0) : max(hx1 - hw // 2 + 20, 0)] = 0.4
    # light, blur, noise, JPEG
    a = math.radians(scene.light_angle_deg)
    u = ((xx - cols / 2) * math.cos(a) + (yy - rows / 2) * math.sin(a)) / max(rows, cols)
    rr = ((xx - cols / 2) / cols) ** 2 + ((yy - rows / 2) / rows) ** 2
    img = img * (1.0 + scene.light_gradient * u) * (1.0 - scene.vignette * rr)
    if scene.blur_px > 0:
        img = ndi.gaussian_filter(img, scene.blur_px)
    img = img + scene.noise * rng.standard_normal((rows, cols))
    out = np.round(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8)
    if scene.jpeg_quality is not None:
        out = jpeg(out, scene.jpeg_quality)
    return out, CameraTruth(inside[0].copy(), inside[-1].copy(), inside, h)
