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
In :mod:`needlebend.imaging.synthetic_longitudinal` (its names are re-exported here).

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
from ._speckle import _db, _speckle_rms, _speckle_unit
from .synthetic_longitudinal import (  # noqa: F401  (re-exported: the generators' one import)
    Line,
    LongitudinalScene,
    LongitudinalTruth,
    longitudinal_image,
    needle_centreline,
)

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
