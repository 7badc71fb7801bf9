r"""Realistic longitudinal B-mode frames with a known needle: what real scanner frames have.

A documented image model, not an acoustic field simulation (why: see
docs/imaging.md, "Why no acoustic simulator"). Every effect that broke the
segmentation on real frames has its own parameter (:class:`BModeScene`):

Scan region and screen
    The ultrasound data fill a rectangle (``probe="linear"``) or a sector
    (``probe="convex"``: apex above the image, radii ``sector_radii_m``,
    half-angle ``sector_half_angle_deg``) inside a margin of grey
    ``margin_grey``; the region's borders are long straight high-contrast
    edges. ``annotations`` burns in text, a depth scale with ticks, a focus
    marker and an orientation mark, in the margin as scanners do.
Speckle
    Fully developed: complex circular Gaussian scatterers ``w`` (Rayleigh
    envelope) times ``sqrt(E)`` (the echogenicity), convolved with a Gaussian
    point-spread function of standard deviations ``psf_axial_m`` (depth) and
    ``psf_lateral_m`` (across); the lateral width grows with depth by the factor
    ``1 + blur_growth`` at the bottom (the two filtered fields are blended
    linearly in depth). The envelope is log-compressed,
    ``grey = 20 log10|F| / dynamic_range_db + tissue_grey``, so speckle is
    granular texture correlated over the resolution cell.
Gain
    ``tgc_residual_db_per_cm`` of depth attenuation left after time-gain
    compensation; ``noise_floor_db`` of electronic noise (complex white, before
    the envelope).
Needle
    Enters the scan region at its left edge (``entry_depth_m`` below the
    region's top along that edge), heading ``heading_deg`` below the horizontal,
    bending with constant curvature ``curvature_per_m`` over the visible
    length ``inserted_length_m``. A specular reflector: the band of its outer
    diameter, peak ``contrast_db`` over the speckle RMS at the entry, falling by
    ``shaft_falloff_db`` along the shaft and by ``|cos(angle to the probe
    face)|^angle_power`` with the angle to the beam; the last ``tip_length_m``
    is ``tip_fade_db`` fainter still. ``reverb_count`` reverberation copies every
    ``reverb_spacing_m`` below, each ``reverb_decay`` times the one above; an
    acoustic shadow beyond it along the beam (echogenicity times ``shadow``; down
    the columns, or radially from the apex for a convex probe; it ends where
    the needle ends).
Clutter
    ``interfaces`` (:class:`Interface`): long bright lines across the whole
    region (container walls, skin, fascia, the water surface), brighter and
    longer than the needle, each with ``reverb`` copies at twice its depth
    (the multiple reflection between probe and interface); ``water_depth_m``
    of anechoic water (echogenicity ``water_echo``) above the phantom;
    ``blobs`` bright specular blobs (``blob_contrast_db``).
``needle=False`` draws the same scene without the needle (its truth is kept).

Output
    uint8; ``jpeg_quality`` (None: none) re-encodes through JPEG as screen
    captures are.

Coordinates: pixel (x, y) = (column, row), rows going down; m = px x ``pixel_spacing_m``.
"""

from __future__ import annotations

import io as _io
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from .._checks import check_in_range, check_nonnegative, check_positive
from ._speckle import _db, _speckle_rms, _speckle_unit

__all__ = ["Interface", "BModeScene", "BModeTruth", "bmode_frame", "random_bmode_scene", "burn_in_annotations", "jpeg"]

PROBES = ("linear", "convex")

#: Least distance of a random needle's tip from the scan region's border (:func:`random_bmode_scene`), m.
TIP_CLEARANCE_M = 4e-3


@dataclass(frozen=True)
class Interface:
    """A long bright interface across the scan region: ``y = depth_m + slope * (x - x_mid)`` (m).

    ``contrast_db`` is its filtered peak over the speckle RMS (the needle's
    default is 20 dB: interfaces are brighter), ``thickness_m`` its width,
    ``reverb`` the amplitude of its multiple-reflection copy at twice the
    depth (0: none).
    """

    depth_m: float
    slope: float = 0.0
    contrast_db: float = 26.0
    thickness_m: float = 0.6e-3
    reverb: float = 0.3


@dataclass(frozen=True)
class BModeScene:
    """Parameters of :func:`bmode_frame` (module docstring).

    Lengths in m, angles in degrees, levels in dB; ``region_px`` is the
    rectangle (x0, y0, x1, y1) of a linear probe's scan region (x1, y1
    exclusive); for a convex probe the sector's apex lies
    ``sector_apex_above_m`` above the image's top centre.
    """

    shape_px: tuple[int, int] = (480, 640)
    pixel_spacing_m: float = 0.12e-3
    probe: str = "linear"
    region_px: tuple[int, int, int, int] = (70, 40, 600, 460)
    sector_apex_above_m: float = 0.02
    sector_radii_m: tuple[float, float] = (0.025, 0.075)
    sector_half_angle_deg: float = 30.0
    margin_grey: float = 0.0
    annotations: bool = True
    psf_axial_m: float = 0.12e-3
    psf_lateral_m: float = 0.3e-3
    blur_growth: float = 1.0
    tgc_residual_db_per_cm: float = 1.0
    noise_floor_db: float = -30.0
    dynamic_range_db: float = 50.0
    tissue_grey: float = 0.45
    entry_depth_m: float = 0.008
    heading_deg: float = 15.0
    curvature_per_m: float = 3.0
    inserted_length_m: float = 0.04
    needle_radius_m: float = 0.635e-3
    contrast_db: float = 20.0
    shaft_falloff_db: float = 3.0
    angle_power: float = 1.0
    tip_length_m: float = 2.0e-3
    tip_fade_db: float = 3.0
    reverb_count: int = 3
    reverb_spacing_m: float | None = None
    reverb_decay: float = 0.4
    shadow: float = 0.35
    interfaces: tuple[Interface, ...] = ()
    water_depth_m: float = 0.0
    water_echo: float = 0.02
    blobs: int = 0
    blob_contrast_db: float = 22.0
    jpeg_quality: int | None = None
    needle: bool = True

    def __post_init__(self):
        rows, cols = self.shape_px
        if not (32 <= int(rows) <= 4096 and 32 <= int(cols) <= 4096):
            raise ValueError(f"shape_px must be in [32, 4096] each (got {self.shape_px!r})")
        if self.probe not in PROBES:
            raise ValueError(f"probe must be one of {', '.join(PROBES)} (got {self.probe!r})")
        x0, y0, x1, y1 = self.region_px
        if not (0 <= x0 < x1 <= cols and 0 <= y0 < y1 <= rows and x1 - x0 >= 32 and y1 - y0 >= 32):
            raise ValueError(f"region_px must be x0 < x1 <= {cols}, y0 < y1 <= {rows}, at least 32 px (got {self.region_px!r})")
        check_in_range("pixel_spacing_m", self.pixel_spacing_m, 0.0, 0.005, "m")
        check_positive("sector_apex_above_m", self.sector_apex_above_m, "m")
        r0, r1 = self.sector_radii_m
        if not (0 < r0 < r1):
            raise ValueError(f"sector_radii_m must be 0 < r0 < r1 (got {self.sector_radii_m!r})")
        check_in_range("sector_half_angle_deg", self.sector_half_angle_deg, 5.0, 80.0, "deg")
        check_in_range("margin_grey", self.margin_grey, 0.0, 1.0, closed_low=True)
        check_positive("psf_axial_m", self.psf_axial_m, "m")
        check_positive("psf_lateral_m", self.psf_lateral_m, "m")
        check_nonnegative("blur_growth", self.blur_growth)
        check_nonnegative("tgc_residual_db_per_cm", self.tgc_residual_db_per_cm, "dB/cm")
        check_in_range("dynamic_range_db", self.dynamic_range_db, 0.0, 120.0, "dB")
        check_in_range("tissue_grey", self.tissue_grey, 0.0, 1.0, closed_low=True)
        check_nonnegative("entry_depth_m", self.entry_depth_m, "m")
        check_in_range("heading_deg", self.heading_deg, -80.0, 80.0, "deg")
        check_in_range("inserted_length_m", self.inserted_length_m, 0.0, 1.0, "m")
        check_in_range("needle_radius_m", self.needle_radius_m, 0.0, 0.01, "m")
        check_in_range("contrast_db", self.contrast_db, -60.0, 80.0, "dB")
        check_nonnegative("shaft_falloff_db", self.shaft_falloff_db, "dB")
        check_nonnegative("angle_power", self.angle_power)
        check_nonnegative("tip_length_m", self.tip_length_m, "m")
        check_nonnegative("tip_fade_db", self.tip_fade_db, "dB")
        check_in_range("reverb_count", self.reverb_count, 0, 20, closed_low=True)
        check_in_range("reverb_decay", self.reverb_decay, 0.0, 1.0, closed_low=True)
        check_in_range("shadow", self.shadow, 0.0, 1.0, closed_low=True)
        check_nonnegative("water_depth_m", self.water_depth_m, "m")
        check_in_range("water_echo", self.water_echo, 0.0, 1.0, closed_low=True)
        check_in_range("blobs", self.blobs, 0, 200, closed_low=True)
        if self.jpeg_quality is not None:
            check_in_range("jpeg_quality", self.jpeg_quality, 1, 100, closed_low=True)


@dataclass(frozen=True)
class BModeTruth:
    """The needle and the scan region of a :func:`bmode_frame`.

    ``centreline_px`` (k, 2) runs from the entry (on the region's edge) to the
    tip, (x, y) px, one point per 0.25 px of arc; ``region_mask`` is the scan
    region (rows, cols) bool.
    """

    entry_px: np.ndarray
    tip_px: np.ndarray
    centreline_px: np.ndarray
    region_mask: np.ndarray
    pixel_spacing_m: float


# ------------------------------------------------------------------ geometry
def _region(scene: BModeScene):
    """Region mask and depth below the probe face (m) for every pixel."""
    rows, cols = scene.shape_px
    h = scene.pixel_spacing_m
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float32)
    if scene.probe == "linear":
        x0, y0, x1, y1 = scene.region_px
        mask = (xx >= x0) & (xx < x1) & (yy >= y0) & (yy < y1)
        depth = np.maximum(yy - y0, 0.0) * h
        return mask, depth
    ax, ay = (cols - 1) / 2.0, -scene.sector_apex_above_m / h
    r = np.hypot(xx - ax, yy - ay)
    theta = np.degrees(np.arctan2(xx - ax, yy - ay))
    r0, r1 = (v / h for v in scene.sector_radii_m)
    mask = (r >= r0) & (r <= r1) & (np.abs(theta) <= scene.sector_half_angle_deg)
    return mask, np.maximum(r - r0, 0.0) * h


def _entry(scene: BModeScene) -> tuple[float, float, float]:
    """Entry point (x, y) px on the region's left edge and the heading there (rad)."""
    h = scene.pixel_spacing_m
    phi = math.radians(scene.heading_deg)
    if scene.probe == "linear":
        x0, y0, _, _ = scene.region_px
        return float(x0), y0 + scene.entry_depth_m / h, phi
    cols = scene.shape_px[1]
    ax, ay = (cols - 1) / 2.0, -scene.sector_apex_above_m / h
    a = math.radians(scene.sector_half_angle_deg)
    r = scene.sector_radii_m[0] / h + scene.entry_depth_m / h
    return ax - r * math.sin(a), ay + r * math.cos(a), phi


def _centreline(scene: BModeScene, step_px: float = 0.25) -> np.ndarray:
    """Constant-curvature arc from the entry, closed form (as :func:`.synthetic.needle_centreline`)."""
    x0, y0, phi0 = _entry(scene)
    h = scene.pixel_spacing_m
    length = scene.inserted_length_m / h
    s = np.linspace(0.0, length, max(2, int(math.ceil(length / step_px)) + 1))
    kappa = scene.curvature_per_m * h
    if abs(kappa * length) < 1e-9:
        return np.column_stack([x0 + s * math.cos(phi0), y0 + s * math.sin(phi0)])
    phi = phi0 + kappa * s
    return np.column_stack([x0 + (np.sin(phi) - math.sin(phi0)) / kappa, y0 - (np.cos(phi) - math.cos(phi0)) / kappa])


def _band(shape, points: np.ndarray, half_width: float):
    """Coverage in [0, 1] of the band around a polyline (anti-aliased, flat ends) and each pixel's point index."""
    rows, cols = shape
    pad = half_width + 2
    c0, c1 = max(int(points[:, 0].min() - pad), 0), min(int(points[:, 0].max() + pad) + 1, cols)
    r0, r1 = max(int(points[:, 1].min() - pad), 0), min(int(points[:, 1].max() + pad) + 1, rows)
    cover = np.zeros(shape)
    index = np.zeros(shape, dtype=int)
    if c0 >= c1 or r0 >= r1:
        return cover, index
    gy, gx = np.mgrid[r0:r1, c0:c1]
    pix = np.column_stack([gx.ravel(), gy.ravel()]).astype(float)
    dist, idx = cKDTree(points).query(pix, distance_upper_bound=half_width + 1.0)
    far = idx >= len(points)
    dist[far], idx[far] = half_width + 1.0, 0
    c = np.clip(half_width + 0.5 - dist, 0.0, 1.0)
    for end, nxt in ((len(points) - 1, len(points) - 2), (0, 1)):
        t = points[end] - points[nxt]
        t /= np.linalg.norm(t)
        along = (pix - points[end]) @ t
        sel = (idx == end) & ~far
        c[sel] *= np.clip(0.5 - along[sel], 0.0, 1.0)
    cover[r0:r1, c0:c1] = c.reshape(gy.shape)
    index[r0:r1, c0:c1] = idx.reshape(gy.shape)
    return cover, index


def _filtered_peak(reflect: np.ndarray, sigma, peak: float) -> np.ndarray:
    """``reflect`` through the PSF, scaled so that its largest value is ``peak``."""
    out = ndi.gaussian_filter(reflect, sigma)
    top = float(out.max())
    return out * (peak / top) if top > 0 else out


# ------------------------------------------------------------------ the frame
def _needle_reflector(scene: BModeScene, centre: np.ndarray, mask: np.ndarray):
    """Needle band with its amplitude along the shaft, its reverberations, and the shadow below it."""
    shape = mask.shape
    h = scene.pixel_spacing_m
    r_px = scene.needle_radius_m / h
    cover, idx = _band(shape, centre, r_px)
    n = len(centre)
    s = np.linspace(0.0, 1.0, n)
    d = np.gradient(centre, axis=0)
    angle = np.arctan2(d[:, 1], d[:, 0])
    amp = 10.0 ** (-scene.shaft_falloff_db * s / 20.0) * np.abs(np.cos(angle)) ** scene.angle_power
    s_px = s * scene.inserted_length_m / h
    amp = np.where(s_px >= s_px[-1] - scene.tip_length_m / h, amp * _db(-scene.tip_fade_db), amp)
    needle = cover * amp[idx]
    reflect = needle.copy()
    spacing = (2 * scene.needle_radius_m if scene.reverb_spacing_m is None else scene.reverb_spacing_m) / h
    for k in range(1, scene.reverb_count + 1):
        reflect += scene.reverb_decay**k * ndi.shift(needle, (k * spacing, 0.0), order=1, mode="constant")
    return reflect * mask, _shadowed(scene, cover > 0.5)


def _shadowed(scene: BModeScene, needle: np.ndarray) -> np.ndarray:
    """Pixels beyond the needle along the beam (down the columns; radially from the apex for a convex probe)."""
    if scene.probe == "linear":
        return np.maximum.accumulate(needle, axis=0) & ~needle
    rows, cols = needle.shape
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float32)
    ax, ay = (cols - 1) / 2.0, -scene.sector_apex_above_m / scene.pixel_spacing_m
    r = np.hypot(xx - ax, yy - ay)
    step = 0.5 / float(r.max())  # half a pixel at the deepest point: every beam sampled
    beam = np.round(np.arctan2(xx - ax, yy - ay) / step).astype(np.int64)
    beam -= beam.min()
    first = np.full(int(beam.max()) + 1, np.inf)
    np.minimum.at(first, beam[needle], r[needle])  # the needle's nearest point on each beam
    return (r > first[beam]) & ~needle


def _interfaces(scene: BModeScene, mask: np.ndarray, sigma) -> np.ndarray:
    rows, cols = mask.shape
    h = scene.pixel_spacing_m
    out = np.zeros(mask.shape)
    xs = np.arange(cols)
    yy = np.arange(rows)[:, None]
    for itf in scene.interfaces:
        top = scene.region_px[1] if scene.probe == "linear" else 0
        y_line = top + (itf.depth_m + itf.slope * (xs - cols / 2.0) * h) / h
        half = 0.5 * itf.thickness_m / h
        band = np.clip(half + 0.5 - np.abs(yy - y_line[None, :]), 0.0, 1.0)
        if itf.reverb > 0:
            y2 = top + 2.0 * (y_line - top)
            band = band + itf.reverb * np.clip(half + 0.5 - np.abs(yy - y2[None, :]), 0.0, 1.0)
        out += _filtered_peak(band * mask, sigma, _db(itf.contrast_db))
    return out


def _blobs(scene: BModeScene, mask: np.ndarray, sigma, rng) -> np.ndarray:
    out = np.zeros(mask.shape)
    if scene.blobs == 0:
        return out
    rr, cc = np.nonzero(mask)
    pick = rng.integers(0, rr.size, scene.blobs)
    h = scene.pixel_spacing_m
    spots = np.zeros(mask.shape)
    for r, c in zip(rr[pick], cc[pick]):
        a, b = rng.uniform(0.3e-3, 1.2e-3) / h, rng.uniform(0.2e-3, 0.6e-3) / h
        r0, r1 = max(int(r - b - 2), 0), min(int(r + b + 3), mask.shape[0])
        c0, c1 = max(int(c - a - 2), 0), min(int(c + a + 3), mask.shape[1])
        gy, gx = np.mgrid[r0:r1, c0:c1]
        spots[r0:r1, c0:c1] = np.maximum(spots[r0:r1, c0:c1], ((gx - c) / a) ** 2 + ((gy - r) / b) ** 2 <= 1.0)
    return _filtered_peak(spots * mask, sigma, _db(scene.blob_contrast_db))


def bmode_frame(scene: BModeScene, rng: np.random.Generator | int | None = None) -> tuple[np.ndarray, BModeTruth]:
    """One longitudinal B-mode frame (uint8, ``scene.shape_px``) and its truth (module docstring)."""
    rng = np.random.default_rng(rng)
    shape = tuple(int(v) for v in scene.shape_px)
    h = scene.pixel_spacing_m
    mask, depth = _region(scene)
    centre = _centreline(scene)
    inside = mask[np.clip(np.round(centre[:, 1]).astype(int), 0, shape[0] - 1), np.clip(np.round(centre[:, 0]).astype(int), 0, shape[1] - 1)]
    if not inside[len(inside) // 10 :].all():
        raise ValueError("the needle leaves the scan region: shorten inserted_length_m or change heading_deg/curvature_per_m")
    sig0 = (scene.psf_axial_m / h, scene.psf_lateral_m / h)
    sig1 = (sig0[0], sig0[1] * (1.0 + scene.blur_growth))
    echo = np.ones(shape)
    if scene.water_depth_m > 0:
        echo[depth < scene.water_depth_m] = scene.water_echo
    reflect, below = _needle_reflector(scene, centre, mask)
    if not scene.needle:
        reflect[:] = 0.0
        below[:] = False
    echo[below] *= scene.shadow
    w = _speckle_unit(shape, rng) * np.sqrt(echo).astype(np.float32)
    coherent = np.zeros(shape)
    peak_needle = None
    fields = []
    for sig in (sig0, sig1):
        f = ndi.gaussian_filter(w.real, sig) + 1j * ndi.gaussian_filter(w.imag, sig)
        f /= _speckle_rms(sig)
        fields.append(f)
        if peak_needle is None:
            needle_f = ndi.gaussian_filter(reflect, sig)
            peak_needle = float(needle_f.max())
    frac = np.clip(depth / max(float(depth[mask].max()), 1e-12), 0.0, 1.0)
    speckle = fields[0] * (1.0 - frac) + fields[1] * frac
    mid = (sig0[0], 0.5 * (sig0[1] + sig1[1]))
    coherent = ndi.gaussian_filter(reflect, mid) * (_db(scene.contrast_db) / max(peak_needle, 1e-12))
    coherent += _interfaces(scene, mask, mid)
    coherent += _blobs(scene, mask, mid, rng)
    noise = _db(scene.noise_floor_db) * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / math.sqrt(2.0)
    env = np.abs(speckle + coherent + noise) * 10.0 ** (-scene.tgc_residual_db_per_cm * depth * 100.0 / 20.0)
    grey = np.clip(20.0 * np.log10(np.maximum(env, 1e-12)) / scene.dynamic_range_db + scene.tissue_grey, 0.0, 1.0)
    grey[~mask] = scene.margin_grey
    img = np.round(grey * 255.0).astype(np.uint8)
    if scene.annotations:
        img = burn_in_annotations(img, mask, h)
    if scene.jpeg_quality is not None:
        img = jpeg(img, scene.jpeg_quality)
    truth = BModeTruth(centre[0].copy(), centre[-1].copy(), centre, mask, h)
    return img, truth


# ------------------------------------------------------------------ screen and file
def burn_in_annotations(img: np.ndarray, mask: np.ndarray, pixel_spacing_m: float) -> np.ndarray:
    """Scanner text, a depth scale with ticks, a focus marker and an orientation mark in the margin."""
    from PIL import Image, ImageDraw

    rows, cols = img.shape
    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    rr, cc = np.nonzero(mask)
    top, bottom, left, right = int(rr.min()), int(rr.max()), int(cc.min()), int(cc.max())
    white = 235
    draw.text((4, 2), "L12-5  12.0MHz  GAIN 52  DR 60", fill=white)
    draw.text((4, rows - 14), f"D {(bottom - top) * pixel_spacing_m * 100:.1f}cm  FR 28Hz", fill=white)
    draw.ellipse((left - 2, max(top - 14, 0), left + 6, max(top - 6, 8)), fill=white)  # orientation mark
    x_scale = min(right + 8, cols - 8)
    step = int(round(5e-3 / pixel_spacing_m))  # a tick every 5 mm, long every 10 mm
    for k, y in enumerate(range(top, bottom + 1, max(step, 2))):
        draw.line((x_scale, y, x_scale + (6 if k % 2 == 0 else 3), y), fill=white)
    yf = top + (bottom - top) // 3
    draw.polygon([(x_scale - 2, yf), (x_scale - 7, yf - 4), (x_scale - 7, yf + 4)], fill=white)  # focus
    out = np.asarray(pil).copy()
    out[mask] = img[mask]  # burnt in outside the data only
    return out


def jpeg(img: np.ndarray, quality: int) -> np.ndarray:
    """``img`` encoded as JPEG of ``quality`` (1-100) and decoded again."""
    from PIL import Image

    buf = _io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=int(quality))
    buf.seek(0)
    return np.asarray(Image.open(buf).convert(img.ndim == 2 and "L" or "RGB")).copy()


def random_bmode_scene(rng: np.random.Generator | int | None = None, **overrides) -> BModeScene:
    """A scene with a random needle (entry depth, heading, curvature, length) inside the default region.

    ``overrides`` set any :class:`BModeScene` field; the needle is drawn
    until it stays inside the scan region with its tip at least
    ``TIP_CLEARANCE_M`` from the region's border (a tip at the edge of the
    field of view cannot be told from a needle leaving it).
    """
    rng = np.random.default_rng(rng)
    for _ in range(200):
        needle = dict(
            entry_depth_m=rng.uniform(0.004, 0.02),
            heading_deg=rng.uniform(5.0, 30.0),
            curvature_per_m=rng.uniform(-4.0, 6.0),
            inserted_length_m=rng.uniform(0.02, 0.045),
        )
        needle.update({k: v for k, v in overrides.items() if k in needle})
        scene = BModeScene(**{**overrides, **needle})
        mask, _ = _region(scene)
        c = _centreline(scene, step_px=2.0)
        r = np.round(c[:, 1]).astype(int)
        k = np.round(c[:, 0]).astype(int)
        ok = (r >= 0) & (r < mask.shape[0]) & (k >= 0) & (k < mask.shape[1])
        if ok.all() and mask[r[1:], k[1:]].all():
            clearance = ndi.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1][r[-1], k[-1]] * scene.pixel_spacing_m
            if clearance >= TIP_CLEARANCE_M:
                return scene
    raise ValueError("no needle fits inside the scan region with these overrides")
