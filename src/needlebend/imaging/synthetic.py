r"""Synthetic needle images with a known truth, for tests, demos and benchmarks.

Two generators, both documented own models (no acoustic field simulation):

Transverse B-mode (the needle's cross-section, Rossa et al. §V-A, Fig. 8b)
-----------------------------------------------------------------------
The image is the log-compressed envelope of a complex baseband field

.. math::  F = G \ast \bigl(\sqrt{E}\,w\bigr) \;+\; G \ast R \;+\; n,

with ``w`` circular complex white Gaussian scatterers (so ``|G * w|`` is
Rayleigh-distributed speckle with the cell size of the point-spread function
``G``, an anisotropic Gaussian: ``psf_axial_m`` along depth, ``psf_lateral_m``
across), ``E`` the tissue echogenicity (1, lowered in the acoustic shadow
below a calcification), ``R`` the coherent (specular) reflectors, and ``n`` the
electronic noise floor. The speckle is scaled to unit RMS; every reflector is
scaled so that its filtered peak stands ``contrast_db`` above that RMS:

* the needle: the upper arc of its circular cross-section,
  ``(x_c + r sin t, y_c - r cos t)`` for ``|t| <= arc_half_angle_deg``, weighted
  ``exp(-(t / t_max)^2)`` (specular reflection returns mostly from the top),
  followed by ``reverb_count`` copies every ``reverb_spacing_m`` below it, each ``reverb_decay`` times the one above: the
  reverberation ("comet") tail of a metal needle. The *truth* is the centre
  ``(x_c, y_c)``; the brightest echo is the top surface ``y_c - r``;
* tissue boundaries: straight bright lines across the image;
* calcifications: bright discs with an acoustic shadow (``E`` times
  ``shadow``) below them and no tail.

Depth attenuation left after time-gain compensation,
``attenuation_db_per_cm``, multiplies the envelope; log compression maps
``20 log10(|F|)`` dB to grey ``(dB / dynamic_range_db + tissue_grey)``, clipped
to [0, 1] and stored as ``uint8``. Between frames the scatterers decorrelate
partially, ``w_k = rho w_{k-1} + sqrt(1 - rho^2) w'`` (``speckle_correlation``).
``pymust`` (the MUST simulator) was timed for this and needs ~30 s for one
plane-wave frame of 5000 scatterers, far too slow for tests and benchmarks.

Longitudinal images (camera behind a phantom, or a longitudinal US plane)
--------------------------------------------------------------------------
The needle's centreline is a circular arc: it enters at ``entry_px`` with
heading ``heading_deg`` and bends with constant curvature
``curvature_per_m`` over ``inserted_length_m`` (exact arc length, so the tip
is known exactly). The needle is the band within ``needle_radius_m`` of the
centreline, cut flat at the tip, anti-aliased over one pixel.

* ``polarity="dark"`` (camera): a dark needle on a bright gel, uneven light
  (a linear gradient times a vignette), Gaussian blur, additive Gaussian noise
  of standard deviation ``noise`` (fraction of full scale), and distractor
  lines (container walls: long dark lines).
* ``polarity="bright"`` (ultrasound): Rayleigh speckle (as above, isotropic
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

from .._checks import check_in_range, check_nonnegative, check_positive

__all__ = [
    "Boundary",
    "Calcification",
    "TransverseScene",
    "TransverseSequence",
    "transverse_frame",
    "transverse_sequence",
    "Line",
    "LongitudinalScene",
    "LongitudinalTruth",
    "needle_centreline",
    "longitudinal_image",
]


# ----------------------------------------------------------------- transverse
@dataclass(frozen=True)
class Boundary:
    """A bright tissue boundary: the line ``y = depth_m + slope * x`` (m).

    ``contrast_db`` is its filtered peak over the speckle RMS.
    """

    depth_m: float
    slope: float = 0.0
    contrast_db: float = 12.0


@dataclass(frozen=True)
class Calcification:
    """A bright compact reflector at ``(x_m, y_m)`` with an acoustic shadow below.

    ``shadow`` is the echogenicity left in the shadow (0 = black, 1 = none).
    """

    x_m: float
    y_m: float
    radius_m: float = 0.3e-3
    contrast_db: float = 20.0
    shadow: float = 0.25


@dataclass(frozen=True)
class TransverseScene:
    """Acquisition and tissue parameters of the transverse B-mode model.

    Parameters
    ----------
    shape_px : (int, int)
        Image rows (depth) and columns (lateral).
    pixel_spacing_m : float
        Square pixel size, m.
    needle_radius_m : float
        Outer radius of the needle, m (18 G: 0.635 mm).
    needle_contrast_db : float
        Filtered peak of the needle's top echo over the speckle RMS, dB.
    arc_half_angle_deg, reverb_count, reverb_spacing_m, reverb_decay
        The needle echo (module docstring); ``reverb_spacing_m=None`` means
        the outer diameter (separate echoes rather than a continuous tail).
    psf_axial_m, psf_lateral_m : float
        Standard deviations of the Gaussian point-spread function, m.
    attenuation_db_per_cm : float
        Residual depth attenuation after TGC, dB/cm.
    noise_floor_db : float
        Electronic noise RMS over the speckle RMS, dB.
    dynamic_range_db, tissue_grey : float
        Log compression: grey = dB / dynamic_range_db + tissue_grey.
    speckle_correlation : float
        Frame-to-frame correlation of the scatterers, in [0, 1].
    centre_frequency_hz, sound_speed_m_per_s : float
        Set the phase lag of each reverberation, 2 pi f0 (2 spacing / c).
    boundaries, calcifications : tuple
        Bright clutter (:class:`Boundary`, :class:`Calcification`).
    """

    shape_px: tuple[int, int] = (480, 640)
    pixel_spacing_m: float = 0.1e-3
    needle_radius_m: float = 0.635e-3
    needle_contrast_db: float = 20.0
    arc_half_angle_deg: float = 35.0
    reverb_count: int = 12
    reverb_spacing_m: float | None = 0.3e-3
    reverb_decay: float = 0.8
    psf_axial_m: float = 0.15e-3
    psf_lateral_m: float = 0.35e-3
    attenuation_db_per_cm: float = 0.5
    noise_floor_db: float = -25.0
    dynamic_range_db: float = 45.0
    tissue_grey: float = 0.4
    speckle_correlation: float = 0.8
    centre_frequency_hz: float = 7.0e6
    sound_speed_m_per_s: float = 1540.0
    boundaries: tuple[Boundary, ...] = ()
    calcifications: tuple[Calcification, ...] = ()

    def __post_init__(self):
        rows, cols = self.shape_px
        if not (16 <= int(rows) <= 8192 and 16 <= int(cols) <= 8192):
            raise ValueError(f"shape_px must be in [16, 8192] each (got {self.shape_px!r})")
        check_in_range("pixel_spacing_m", self.pixel_spacing_m, 0.0, 0.01, "m")
        check_in_range("needle_radius_m", self.needle_radius_m, 0.0, 0.01, "m")
        check_in_range("needle_contrast_db", self.needle_contrast_db, -60.0, 80.0, "dB")
        check_in_range("arc_half_angle_deg", self.arc_half_angle_deg, 0.0, 90.0, "deg")
        check_in_range("reverb_count", self.reverb_count, 0, 100, closed_low=True)
        check_in_range("reverb_decay", self.reverb_decay, 0.0, 1.0, closed_low=True)
        if self.reverb_spacing_m is not None:
            check_in_range("reverb_spacing_m", self.reverb_spacing_m, 0.0, 0.05, "m")
        check_positive("psf_axial_m", self.psf_axial_m, "m")
        check_positive("psf_lateral_m", self.psf_lateral_m, "m")
        check_nonnegative("attenuation_db_per_cm", self.attenuation_db_per_cm, "dB/cm")
        check_in_range("dynamic_range_db", self.dynamic_range_db, 0.0, 120.0, "dB")
        check_in_range("tissue_grey", self.tissue_grey, 0.0, 1.0, closed_low=True)
        check_in_range("speckle_correlation", self.speckle_correlation, 0.0, 1.0, closed_low=True)
        check_in_range("centre_frequency_hz", self.centre_frequency_hz, 0.0, 1e9, "Hz")
        check_in_range("sound_speed_m_per_s", self.sound_speed_m_per_s, 0.0, 1e5, "m/s")

    @property
    def psf_sigma_px(self) -> tuple[float, float]:
        """PSF standard deviations (rows, columns) in pixels."""
        return self.psf_axial_m / self.pixel_spacing_m, self.psf_lateral_m / self.pixel_spacing_m


@dataclass(frozen=True)
class TransverseSequence:
    """Frames of :func:`transverse_sequence` and their truth.

    ``frames`` is (n, rows, cols) uint8; ``centres_m`` (n, 2) the true needle
    centres (x, y) in m; ``visible`` (n,) the needle amplitude factor used
    (0 = dropout); ``pixel_spacing_m`` the square pixel size.
    """

    frames: np.ndarray
    centres_m: np.ndarray
    visible: np.ndarray
    pixel_spacing_m: float

    @property
    def centres_px(self) -> np.ndarray:
        """True centres as (column, row) pixel coordinates."""
        return self.centres_m / self.pixel_spacing_m


def _splat(shape: tuple[int, int], xs: np.ndarray, ys: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Bilinear splat of weighted (real or complex) sub-pixel points (x = column, y = row) into an image."""
    out = np.zeros(shape, dtype=np.result_type(weights.dtype, np.float64))
    x0 = np.floor(xs).astype(int)
    y0 = np.floor(ys).astype(int)
    fx, fy = xs - x0, ys - y0
    for dy, dx, w in ((0, 0, (1 - fy) * (1 - fx)), (0, 1, (1 - fy) * fx), (1, 0, fy * (1 - fx)), (1, 1, fy * fx)):
        r, c = y0 + dy, x0 + dx
        ok = (r >= 0) & (r < shape[0]) & (c >= 0) & (c < shape[1])
        np.add.at(out, (r[ok], c[ok]), (weights * w)[ok])
    return out


def _reflector_patch(shape, xs, ys, weights, sigma_px):
    """The points' bounding patch (r0, r1, c0, c1) and ``G * R`` in it, or None when no patch is inside the image.

    Filtering is done in the patch only (the PSF is local).
    """
    if xs.size == 0:
        return None
    pad = int(math.ceil(4 * max(sigma_px))) + 2
    r0 = max(int(np.floor(ys.min())) - pad, 0)
    r1 = min(int(np.ceil(ys.max())) + pad + 1, shape[0])
    c0 = max(int(np.floor(xs.min())) - pad, 0)
    c1 = min(int(np.ceil(xs.max())) + pad + 1, shape[1])
    if r0 >= r1 or c0 >= c1:
        return None
    patch = _splat((r1 - r0, c1 - c0), xs - c0, ys - r0, weights)
    if np.iscomplexobj(patch):
        patch = ndi.gaussian_filter(patch.real, sigma_px, mode="constant") + 1j * ndi.gaussian_filter(
            patch.imag, sigma_px, mode="constant"
        )
    else:
        patch = ndi.gaussian_filter(patch, sigma_px, mode="constant")
    return (r0, r1, c0, c1), patch


def _normalised_reflector(shape, xs, ys, weights, sigma_px, peak) -> np.ndarray:
    """``G * R`` for point reflectors, scaled so that the filtered peak is ``peak``."""
    out = np.zeros(shape)
    found = _reflector_patch(shape, xs, ys, weights, sigma_px)
    if found is None:
        return out
    (r0, r1, c0, c1), patch = found
    if np.iscomplexobj(patch):
        out = out.astype(complex)
    top = np.abs(patch).max()
    if top > 0:
        out[r0:r1, c0:c1] = patch * (peak / top)
    return out


def _needle_echo_points(scene: TransverseScene, centre_m, visible: float):
    """Sub-pixel points (x, y in px) and amplitudes of the needle's arc and tail."""
    h = scene.pixel_spacing_m
    r = scene.needle_radius_m / h
    xc, yc = centre_m[0] / h, centre_m[1] / h
    t_max = math.radians(scene.arc_half_angle_deg)
    n = max(8, int(math.ceil(2 * t_max * r / 0.25)))
    t = np.linspace(-t_max, t_max, n)
    ax, ay = xc + r * np.sin(t), yc - r * np.cos(t)
    aw = np.exp(-((t / t_max) ** 2))
    spacing_m = scene.reverb_spacing_m if scene.reverb_spacing_m is not None else 2 * scene.needle_radius_m
    spacing = spacing_m / h
    # each reverberation travels 2*spacing further: its phase lags by 2*pi*f0*(2*spacing/c)
    lag = 2.0 * math.pi * scene.centre_frequency_hz * 2.0 * spacing_m / scene.sound_speed_m_per_s
    xs, ys, ws = [ax], [ay], [aw.astype(complex)]
    for k in range(1, scene.reverb_count + 1):
        xs.append(ax)
        ys.append(ay + k * spacing)
        ws.append(aw * scene.reverb_decay**k * np.exp(-1j * k * lag))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ws), visible


def _db(x: float) -> float:
    return 10.0 ** (x / 20.0)


def _clutter_field(scene: TransverseScene) -> tuple[np.ndarray, np.ndarray]:
    """Filtered clutter reflectors and the echogenicity map (shadows)."""
    rows, cols = scene.shape_px
    h = scene.pixel_spacing_m
    sig = scene.psf_sigma_px
    field_ = np.zeros((rows, cols))
    echo = np.ones((rows, cols))
    cgrid = np.arange(cols)
    for b in scene.boundaries:
        xs = np.arange(0, cols, 0.25)
        ys = (b.depth_m + b.slope * xs * h) / h
        field_ += _normalised_reflector((rows, cols), xs, ys, np.ones_like(xs), sig, _db(b.contrast_db))
    for c in scene.calcifications:
        rc = c.radius_m / h
        gx, gy = np.meshgrid(np.arange(-rc, rc + 0.25, 0.25), np.arange(-rc, rc + 0.25, 0.25))
        inside = gx**2 + gy**2 <= rc**2
        xs, ys = c.x_m / h + gx[inside], c.y_m / h + gy[inside]
        field_ += _normalised_reflector((rows, cols), xs, ys, np.ones_like(xs), sig, _db(c.contrast_db))
        below = np.arange(rows)[:, None] > (c.y_m / h + rc)
        across = np.abs(cgrid[None, :] - c.x_m / h) <= rc
        echo[below & across] *= c.shadow
    return field_, echo


def _speckle_unit(shape, rng) -> np.ndarray:
    """Complex white scatterers (unit variance), complex64."""
    parts = rng.standard_normal((2, *shape), dtype=np.float32)  # the real parts, then the imaginary parts
    parts *= np.float32(1.0 / math.sqrt(2.0))
    w = np.empty(shape, dtype=np.complex64)
    w.real = parts[0]
    w.imag = parts[1]
    return w


def _speckle_rms(sigma_px) -> float:
    """RMS of ``G * w`` for unit-variance white ``w``: sqrt(sum g^2)."""
    n = int(math.ceil(5 * max(sigma_px))) * 2 + 1
    d = np.zeros((n, n))
    d[n // 2, n // 2] = 1.0
    g = ndi.gaussian_filter(d, sigma_px, mode="constant")
    return float(np.sqrt(np.sum(g * g)))


@functools.lru_cache(maxsize=16)
def _scene_constants(scene: TransverseScene):
    """What every frame of a scene shares: clutter, sqrt(echogenicity), speckle RMS, depth attenuation (read-only)."""
    clutter, echo = _clutter_field(scene)
    depth_cm = np.arange(scene.shape_px[0])[:, None] * scene.pixel_spacing_m * 100.0
    gain = 10.0 ** (-scene.attenuation_db_per_cm * depth_cm / 20.0)
    arrays = (clutter, np.sqrt(echo), gain)
    for a in arrays:
        a.setflags(write=False)
    return (*arrays, _speckle_rms(scene.psf_sigma_px))


def _compress(scene: TransverseScene, env: np.ndarray) -> np.ndarray:
    """Log compression to uint8: round(255 clip(20 log10(max(env gain, 1e-12)) / range + grey, 0, 1)).

    In place on one float64 copy (the same operations in the same order as the expression).
    """
    g = np.multiply(env, _scene_constants(scene)[2])
    np.maximum(g, 1e-12, out=g)
    np.log10(g, out=g)
    g *= 20.0
    g /= scene.dynamic_range_db
    g += scene.tissue_grey
    np.clip(g, 0.0, 1.0, out=g)
    g *= 255.0
    np.round(g, out=g)
    return g.astype(np.uint8)


def transverse_frame(
    scene: TransverseScene,
    centre_m,
    rng: np.random.Generator | int | None = None,
    visible: float = 1.0,
    scatterers: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One transverse B-mode frame with the needle's centre at ``centre_m`` (x, y in m).

    Parameters
    ----------
    scene : TransverseScene
    centre_m : (float, float)
        True centre of the needle's cross-section, m (may lie outside the image).
    rng : numpy Generator or seed
    visible : float
        Needle echo amplitude factor in [0, 1] (0: out of plane, absent).
    scatterers : complex ndarray, optional
        The previous frame's scatterers, for correlated speckle.

    Returns
    -------
    image : (rows, cols) uint8
    scatterers : complex ndarray, to pass to the next frame.
    """
    rng = np.random.default_rng(rng)
    check_in_range("visible", visible, 0.0, 1.0, closed_low=True)
    shape = tuple(int(s) for s in scene.shape_px)
    sig = scene.psf_sigma_px
    fresh = _speckle_unit(shape, rng)
    if scatterers is None:
        w = fresh
    else:
        rho = scene.speckle_correlation
        w = rho * scatterers + math.sqrt(1.0 - rho * rho) * fresh
    clutter, sqrt_echo, _, rms = _scene_constants(scene)
    # (in place and without the all-ones echogenicity or all-zero clutter: the same numbers, fewer passes)
    tissue = w if not scene.calcifications else sqrt_echo * w
    total = np.empty(shape, dtype=np.complex128)
    total.real = ndi.gaussian_filter(tissue.real, sig, output=np.float64)
    total.imag = ndi.gaussian_filter(tissue.imag, sig, output=np.float64)
    total /= rms
    if scene.boundaries or scene.calcifications:
        total += clutter
    if visible > 0:
        xs, ys, ws, vis = _needle_echo_points(scene, centre_m, visible)
        found = _reflector_patch(shape, xs, ys, ws, sig)
        top = 0.0 if found is None else np.abs(found[1]).max()
        if top > 0:
            (r0, r1, c0, c1), patch = found
            total[r0:r1, c0:c1] += patch * (vis * _db(scene.needle_contrast_db) / top)
    total += _db(scene.noise_floor_db) * _speckle_unit(shape, rng)
    return _compress(scene, np.abs(total)), w


def transverse_sequence(
    scene: TransverseScene,
    centres_m,
    rng: np.random.Generator | int | None = None,
    visible=None,
) -> TransverseSequence:
    """Frames with the needle moving along ``centres_m`` (n, 2) in m.

    ``visible`` is an (n,) array of needle amplitude factors in [0, 1]
    (default all 1); 0 makes a dropout frame (needle absent), 0.3 a faint one.
    """
    rng = np.random.default_rng(rng)
    centres = np.asarray(centres_m, dtype=float)
    if centres.ndim != 2 or centres.shape[1] != 2 or len(centres) == 0:
        raise ValueError(f"centres_m must have shape (n, 2) with n >= 1 (got {centres.shape})")
    if not np.all(np.isfinite(centres)):
        raise ValueError("centres_m must be finite")
    vis = np.ones(len(centres)) if visible is None else np.asarray(visible, dtype=float)
    if vis.shape != (len(centres),):
        raise ValueError(f"visible must have shape ({len(centres)},) (got {vis.shape})")
    if np.any((vis < 0) | (vis > 1)) or not np.all(np.isfinite(vis)):
        raise ValueError("visible must be in [0, 1]")
    frames = np.empty((len(centres), *scene.shape_px), dtype=np.uint8)
    w = None
    for i, (c, v) in enumerate(zip(centres, vis)):
        frames[i], w = transverse_frame(scene, c, rng, float(v), w)
    return TransverseSequence(frames, centres.copy(), vis.copy(), scene.pixel_spacing_m)


# --------------------------------------------------------------- longitudinal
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
    length_px = scene.inserted_length_m / h
    n = max(2, int(math.ceil(length_px / step_px)) + 1)
    s = np.linspace(0.0, length_px, n)
    phi0 = math.radians(scene.heading_deg)
    kappa = scene.curvature_per_m * h  # 1/px
    x0, y0 = scene.entry_px
    if abs(kappa * length_px) < 1e-9:
        return np.column_stack([x0 + s * math.cos(phi0), y0 + s * math.sin(phi0)])
    phi = phi0 + kappa * s
    x = x0 + (np.sin(phi) - math.sin(phi0)) / kappa
    y = y0 - (np.cos(phi) - math.cos(phi0)) / kappa
    return np.column_stack([x, y])


def _band_coverage(shape, points: np.ndarray, half_width: float, flat_end: bool = True) -> np.ndarray:
    """Fraction in [0, 1] of each pixel inside the band of ``half_width`` px around a polyline.

    Anti-aliased over one pixel; cut flat (perpendicular) at the last point.
    """
    from scipy.spatial import cKDTree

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
    dist, idx = cKDTree(points).query(pix, distance_upper_bound=reach)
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
            img = ndi.gaussian_filter(img, scene.blur_px)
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
