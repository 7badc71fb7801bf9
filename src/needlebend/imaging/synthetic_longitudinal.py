r"""Synthetic longitudinal images with a known truth (camera behind a phantom, or a longitudinal US plane).

The needle's centreline is a circular arc: it enters at ``entry_px`` with
heading ``heading_deg`` and bends with constant curvature
``curvature_per_m`` over ``inserted_length_m`` (exact arc length, so the tip
is known exactly). The needle is the band within ``needle_radius_m`` of the
centreline, cut flat at the tip, anti-aliased over one pixel.

* ``polarity="dark"`` (camera): a dark needle on a bright gel, uneven light
  (a linear gradient times a vignette), Gaussian blur, additive Gaussian noise
  of standard deviation ``noise`` (fraction of full scale), and distractor
  lines (container walls: long dark lines).
* ``polarity="bright"`` (ultrasound): Rayleigh speckle (as in the transverse model of :mod:`needlebend.imaging.synthetic`, isotropic
  PSF ``blur_px``), the needle a bright band ``contrast_db`` above
  the speckle RMS with a fainter reverberation copy (``reverb``) two diameters
  below it, distractor lines
  (long bright tissue boundaries) and short echoes beside the needle.

Coordinates: pixel ``(x, y) = (column, row)``, rows going down (depth); the
centre of pixel (0, 0) is at (0, 0) m. SI units throughout; names ending in
``_px`` are pixels, ``_db`` decibels.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from .._checks import check_in_range, check_nonnegative
from ._band import nearest_vertex
from ._speckle import _db, _gaussian, _speckle_rms, _speckle_unit

__all__ = ["Line", "LongitudinalScene", "LongitudinalTruth", "needle_centreline", "longitudinal_image"]


@dataclass(frozen=True)
class Line:
    """A distractor line segment from ``(x0, y0)`` to ``(x1, y1)`` px.

    ``strength`` in [0, 1] is its contrast relative to the needle's;
    ``width_px`` its full width.
    """

    x0: float
    y0: float
    x1: float
    y1: float
    width_px: float = 4.0
    strength: float = 1.0


@dataclass(frozen=True)
class LongitudinalScene:
    """Parameters of the longitudinal generator (module docstring).

    Parameters
    ----------
    shape_px : (int, int)
        Rows, columns.
    pixel_spacing_m : float
        Square pixel size, m (the CLI's ``--mm-per-px`` / 1000).
    polarity : {"dark", "bright"}
        Dark needle on bright gel (camera) or bright needle on speckle (US).
    entry_px : (float, float)
        Where the needle enters the tissue, (x, y) px.
    heading_deg : float
        Direction of the needle at the entry, degrees from +x towards +y.
    curvature_per_m : float
        Constant curvature of the centreline, 1/m (positive bends towards +y).
    inserted_length_m : float
        Arc length from the entry to the tip, m.
    needle_radius_m : float
        Outer radius, m.
    blur_px : float
        Gaussian blur (camera) or PSF (ultrasound) standard deviation, px.
    noise : float
        Camera: additive Gaussian noise SD, fraction of full scale.
    contrast_db : float
        Ultrasound: needle echo over speckle RMS, dB.
    uneven_light : float
        Camera: relative amplitude of the illumination gradient and vignette.
    lines : tuple of Line
        Distractor lines (walls, boundaries).
    short_echoes : int
        Ultrasound: number of short bright echoes placed beside the needle.
    reverb : float
        Ultrasound: amplitude of the reverberation copy below the needle,
        relative to the needle (0: none).
    """

    shape_px: tuple[int, int] = (480, 640)
    pixel_spacing_m: float = 0.2e-3
    polarity: str = "dark"
    entry_px: tuple[float, float] = (60.0, 200.0)
    heading_deg: float = 0.0
    curvature_per_m: float = 2.5
    inserted_length_m: float = 0.08
    needle_radius_m: float = 0.635e-3
    blur_px: float = 1.0
    noise: float = 0.03
    contrast_db: float = 18.0
    uneven_light: float = 0.3
    lines: tuple[Line, ...] = ()
    short_echoes: int = 0
    reverb: float = 0.4

    def __post_init__(self):
        rows, cols = self.shape_px
        if not (16 <= int(rows) <= 8192 and 16 <= int(cols) <= 8192):
            raise ValueError(f"shape_px must be in [16, 8192] each (got {self.shape_px!r})")
        if self.polarity not in ("dark", "bright"):
            raise ValueError(f"polarity must be 'dark' or 'bright' (got {self.polarity!r})")
        check_in_range("pixel_spacing_m", self.pixel_spacing_m, 0.0, 0.01, "m")
        check_in_range("inserted_length_m", self.inserted_length_m, 0.0, 10.0, "m")
        check_in_range("needle_radius_m", self.needle_radius_m, 0.0, 0.01, "m")
        check_nonnegative("blur_px", self.blur_px, "px")
        check_nonnegative("noise", self.noise)
        check_in_range("uneven_light", self.uneven_light, 0.0, 0.9, closed_low=True)
        check_in_range("reverb", self.reverb, 0.0, 1.0, closed_low=True)


@dataclass(frozen=True)
class LongitudinalTruth:
    """The true needle of a longitudinal image: entry, tip and centreline, px."""

    entry_px: np.ndarray
    tip_px: np.ndarray
    centreline_px: np.ndarray
    pixel_spacing_m: float
    inserted_length_m: float


def needle_centreline(scene: LongitudinalScene, step_px: float = 0.25) -> np.ndarray:
    """Centreline points (x, y) px of the constant-curvature needle, entry to tip.

    The arc of length L with heading phi(s) = phi0 + kappa s is integrated in
    closed form: x = x0 + (sin(phi) - sin(phi0)) / kappa, etc.
    """
    h = scene.pixel_spacing_m
    x0, y0 = scene.entry_px
    return arc_points(x0, y0, math.radians(scene.heading_deg), scene.curvature_per_m * h,
                      scene.inserted_length_m / h, step_px)


def arc_points(x0: float, y0: float, phi0: float, kappa: float, length: float, step: float = 0.25) -> np.ndarray:
    """Points (x, y) of a constant-curvature arc from (x0, y0), heading ``phi0`` (rad), curvature ``kappa``
    (1/px, rows down), of arc length ``length`` px, every ``step`` px or closer (closed form, module docstring)."""
    n = max(2, int(math.ceil(length / step)) + 1)
    s = np.linspace(0.0, length, n)
    if abs(kappa * length) < 1e-9:
        return np.column_stack([x0 + s * math.cos(phi0), y0 + s * math.sin(phi0)])
    phi = phi0 + kappa * s
    x = x0 + (np.sin(phi) - math.sin(phi0)) / kappa
    y = y0 - (np.cos(phi) - math.cos(phi0)) / kappa
    return np.column_stack([x, y])


def _band_coverage(shape, points: np.ndarray, half_width: float, flat_end: bool = True) -> np.ndarray:
    """Fraction in [0, 1] of each pixel inside the band of ``half_width`` px around a polyline.

    Anti-aliased over one pixel; cut flat (perpendicular) at the last point.
    """
    rows, cols = shape
    pad = half_width + 2
    c0 = max(int(np.floor(points[:, 0].min() - pad)), 0)
    c1 = min(int(np.ceil(points[:, 0].max() + pad)) + 1, cols)
    r0 = max(int(np.floor(points[:, 1].min() - pad)), 0)
    r1 = min(int(np.ceil(points[:, 1].max() + pad)) + 1, rows)
    out = np.zeros(shape)
    if c0 >= c1 or r0 >= r1:
        return out
    reach = half_width + 0.5  # pixels farther than this from every point are not covered
    gy, gx = np.mgrid[r0:r1, c0:c1]
    near = _within_rows(points, reach, c0, c1, r0, r1)
    pix = np.column_stack([gx[near], gy[near]]).astype(float)
    # the bounded query skips the pixels beyond reach that remain (dist inf, idx len(points))
    dist, idx = nearest_vertex(points, pix, reach)
    cover = np.clip(half_width + 0.5 - dist, 0.0, 1.0)
    if flat_end:
        tangent = points[-1] - points[-2]
        tangent /= np.linalg.norm(tangent)
        along = (pix - points[-1]) @ tangent
        end = idx == len(points) - 1
        cover[end] *= np.clip(0.5 - along[end], 0.0, 1.0)
        tangent0 = points[1] - points[0]
        tangent0 /= np.linalg.norm(tangent0)
        before = (pix - points[0]) @ tangent0
        start = idx == 0
        cover[start] *= np.clip(0.5 + before[start], 0.0, 1.0)
    box = np.zeros(gy.shape)
    box[near] = cover
    out[r0:r1, c0:c1] = box
    return out


def _within_rows(points: np.ndarray, reach: float, c0: int, c1: int, r0: int, r1: int) -> np.ndarray:
    """Mask of the box rows r0:r1, columns c0:c1 holding every pixel within ``reach`` of a point (and a few more).

    A point within ``reach`` of pixel (c, r) has |x - c| <= reach and |y - r| <= reach: the rows of column c
    outside [min y - reach, max y + reach] over the points with x within reach of c are farther.
    """
    w = c1 - c0
    k = np.clip(np.floor(points[:, 0]).astype(int) - c0, 0, w - 1)  # a point's column (clipped: a superset)
    lo, hi = np.full(w, np.inf), np.full(w, -np.inf)
    np.minimum.at(lo, k, points[:, 1])
    np.maximum.at(hi, k, points[:, 1])
    size = 2 * int(math.ceil(reach)) + 3  # floor(x) within ceil(reach) + 1 of c covers |x - c| <= reach
    lo = ndi.minimum_filter1d(lo, size, mode="constant", cval=np.inf)
    hi = ndi.maximum_filter1d(hi, size, mode="constant", cval=-np.inf)
    r = np.arange(r0, r1)[:, None]
    return (r >= lo[None, :] - reach) & (r <= hi[None, :] + reach)


@functools.lru_cache(maxsize=8)
def _fixed_lines(shape, lines) -> np.ndarray:
    """:func:`_lines_coverage`, kept for the next frame of the same scene (read-only)."""
    out = _lines_coverage(shape, lines)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=8)
def _light(shape, uneven: float, level: float = 1.0) -> np.ndarray:
    """The camera's illumination times ``level``: a linear gradient times a vignette of relative amplitude ``uneven`` (read-only)."""
    rows, cols = shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    light = (1.0 - uneven * xx / cols) * (1.0 - uneven * ((xx / cols - 0.5) ** 2 + (yy / rows - 0.5) ** 2))
    if level != 1.0:
        light = level * light
    light.setflags(write=False)
    return light


def _lines_coverage(shape, lines) -> np.ndarray:
    out = np.zeros(shape)
    for ln in lines:
        length = math.hypot(ln.x1 - ln.x0, ln.y1 - ln.y0)
        n = max(2, int(length / 0.5) + 1)
        pts = np.column_stack([np.linspace(ln.x0, ln.x1, n), np.linspace(ln.y0, ln.y1, n)])
        out = np.maximum(out, ln.strength * _band_coverage(shape, pts, ln.width_px / 2.0, flat_end=False))
    return out


def longitudinal_image(
    scene: LongitudinalScene, rng: np.random.Generator | int | None = None
) -> tuple[np.ndarray, LongitudinalTruth]:
    """A longitudinal image (uint8) of the curved needle and its truth.

    See the module docstring for the model of each polarity.
    """
    rng = np.random.default_rng(rng)
    shape = tuple(int(s) for s in scene.shape_px)
    rows, cols = shape
    h = scene.pixel_spacing_m
    centre = needle_centreline(scene)
    r_px = scene.needle_radius_m / h
    needle = _band_coverage(shape, centre, r_px)
    distract = _fixed_lines(shape, scene.lines)
    if scene.polarity == "dark":
        # 0.8 light (1 - 0.75 max(needle, lines)), blurred, plus noise, to uint8: in place, the same operations
        img = np.maximum(needle, distract)
        img *= 0.75
        np.subtract(1.0, img, out=img)
        img *= _light(shape, scene.uneven_light, 0.8)
        if scene.blur_px > 0:
            img = _gaussian(img, (scene.blur_px, scene.blur_px))  # ndi.gaussian_filter's, bit for bit
        noise = rng.standard_normal(shape)
        noise *= scene.noise
        img += noise
        np.clip(img, 0.0, 1.0, out=img)
        img *= 255.0
        out = np.round(img, out=img).astype(np.uint8)
    else:
        sig = (max(scene.blur_px, 0.5),) * 2
        w = _speckle_unit(shape, rng)
        speckle = ndi.gaussian_filter(w.real, sig) + 1j * ndi.gaussian_filter(w.imag, sig)
        speckle /= _speckle_rms(sig)
        amp = _db(scene.contrast_db)
        # the needle as a thin specular line along its upper wall, plus the band
        reflect = needle.copy()
        if scene.reverb > 0:
            # the next reverberation, one diameter below the lower wall
            reflect += scene.reverb * ndi.shift(needle, (4.0 * r_px, 0.0), order=1, mode="constant")
        reflect += distract
        reflect += _short_echoes(shape, centre, r_px, scene.short_echoes, rng)
        coherent = ndi.gaussian_filter(reflect, sig)
        coherent *= amp / max(ndi.gaussian_filter(needle, sig).max(), 1e-12)
        env = np.abs(speckle + coherent)
        db = 20.0 * np.log10(np.maximum(env, 1e-12))
        grey = np.clip(db / 50.0 + 0.45, 0.0, 1.0)
        out = np.round(grey * 255.0).astype(np.uint8)
    truth = LongitudinalTruth(
        entry_px=centre[0].copy(),
        tip_px=centre[-1].copy(),
        centreline_px=centre,
        pixel_spacing_m=h,
        inserted_length_m=scene.inserted_length_m,
    )
    return out, truth


def _short_echoes(shape, centre, r_px, count, rng) -> np.ndarray:
    """Short bright segments (10–30 px) a few needle widths beside the needle."""
    out = np.zeros(shape)
    if count <= 0:
        return out
    for _ in range(count):
        i = rng.integers(0, len(centre))
        p = centre[i]
        side = rng.choice([-1.0, 1.0])
        offset = side * rng.uniform(4.0, 10.0) * r_px
        length = rng.uniform(10.0, 30.0)
        ang = rng.uniform(-0.4, 0.4)
        x0, y0 = p[0], p[1] + offset
        ln = Line(x0, y0, x0 + length * math.cos(ang), y0 + length * math.sin(ang), width_px=2 * r_px, strength=0.9)
        out = np.maximum(out, _lines_coverage(shape, (ln,)))
    return out
