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

:func:`transverse_sequence` renders its frames a chunk at a time: one draw
from the generator for the chunk (the numbers each frame would draw, in the
same order), the scatterers' recurrence frame by frame, and once numba is
loaded the compiled speckle filter of :mod:`._speckle` (scipy's arithmetic).
Each frame is the one :func:`transverse_frame` alone would make, bit for bit,
and the generator is left where frame-by-frame rendering leaves it
(tests/imaging/test_synthetic_sequence.py holds both to the frame-by-frame model).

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

from .._checks import check_in_range, check_nonnegative, check_positive
from ._speckle import (_add_noise, _compiled, _db, _gain_floor, _gaussian, _grey_levels, _speckle_rms, _speckle_unit,
                       _splat_plane, _tissue_frames, _weights)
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
    """Bilinear splat of weighted (real or complex) sub-pixel points (x = column, y = row) into an image.

    Each pixel sums its shares in the order of the corners (top left, top
    right, bottom left, bottom right), point by point within each: one
    ``bincount`` (a sequential sum) in that order.
    """
    dtype = np.result_type(weights.dtype, np.float64)
    if _compiled(xs.size) and xs.dtype == ys.dtype == np.float64 and weights.dtype in (np.float64, np.complex128):
        out = np.zeros(shape, dtype=dtype)
        if dtype == np.complex128:
            _splat_plane(xs, ys, weights.real, out.real)
            _splat_plane(xs, ys, weights.imag, out.imag)
        else:
            _splat_plane(xs, ys, weights, out)
        return out
    x0 = np.floor(xs).astype(int)
    y0 = np.floor(ys).astype(int)
    fx, fy = xs - x0, ys - y0
    index, values = [], []
    for dy, dx, w in ((0, 0, (1 - fy) * (1 - fx)), (0, 1, (1 - fy) * fx), (1, 0, fy * (1 - fx)), (1, 1, fy * fx)):
        r, c = y0 + dy, x0 + dx
        ok = (r >= 0) & (r < shape[0]) & (c >= 0) & (c < shape[1])
        index.append(r[ok] * shape[1] + c[ok])
        values.append((weights * w)[ok])
    index, values = np.concatenate(index), np.concatenate(values)
    size = shape[0] * shape[1]
    if np.iscomplexobj(values):
        out = np.empty(shape, dtype=dtype)
        out.real = np.bincount(index, weights=values.real, minlength=size).reshape(shape)
        out.imag = np.bincount(index, weights=values.imag, minlength=size).reshape(shape)
        return out
    return np.bincount(index, weights=values.astype(np.float64), minlength=size).reshape(shape).astype(dtype, copy=False)


def _reflector_patch(shape, xs, ys, weights, sigma_px):
    """The points' bounding patch (r0, r1, c0, c1) and ``G * R`` in it, or None when no patch is inside the image.

    Filtering is done in the patch only (the PSF is local), with zeros outside it.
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
    return (r0, r1, c0, c1), _gaussian(patch, sigma_px, mode="constant")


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


@functools.lru_cache(maxsize=16)
def _needle_echo_shape(scene: TransverseScene):
    """What the needle echo's points share in every frame: offsets from the centre (px) and amplitudes (read-only).

    (r sin t, r cos t) of the arc, the row offsets k * spacing of the tail's
    copies (k = 1 .. reverb_count), and the amplitudes of the arc and its copies.
    """
    h = scene.pixel_spacing_m
    r = scene.needle_radius_m / h
    t_max = math.radians(scene.arc_half_angle_deg)
    n = max(8, int(math.ceil(2 * t_max * r / 0.25)))
    t = np.linspace(-t_max, t_max, n)
    aw = np.exp(-((t / t_max) ** 2))
    spacing_m = scene.reverb_spacing_m if scene.reverb_spacing_m is not None else 2 * scene.needle_radius_m
    spacing = spacing_m / h
    # each reverberation travels 2*spacing further: its phase lags by 2*pi*f0*(2*spacing/c)
    lag = 2.0 * math.pi * scene.centre_frequency_hz * 2.0 * spacing_m / scene.sound_speed_m_per_s
    ws = [aw.astype(complex)] + [aw * scene.reverb_decay**k * np.exp(-1j * k * lag) for k in range(1, scene.reverb_count + 1)]
    arrays = (r * np.sin(t), r * np.cos(t), np.array([k * spacing for k in range(1, scene.reverb_count + 1)]),
              np.concatenate(ws))
    for a in arrays:
        a.setflags(write=False)
    return arrays


def _needle_echo_points(scene: TransverseScene, centre_m, visible: float):
    """Sub-pixel points (x, y in px) and amplitudes of the needle's arc and tail.

    The arc ``(x_c + r sin t, y_c - r cos t)``, then each copy of the tail
    ``k * spacing`` below it.
    """
    h = scene.pixel_spacing_m
    xc, yc = centre_m[0] / h, centre_m[1] / h
    r_sin, r_cos, below, ws = _needle_echo_shape(scene)
    ax, ay = xc + r_sin, yc - r_cos
    ys = np.empty((below.size + 1, ax.size))
    ys[0] = ay
    np.add(ay[None, :], below[:, None], out=ys[1:])
    return np.tile(ax, below.size + 1), ys.ravel(), ws, visible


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


def _compress(scene: TransverseScene, env: np.ndarray, *, overwrite: bool = False, compiled: bool = False) -> np.ndarray:
    """Log compression to uint8: round(255 clip(20 log10(max(env gain, 1e-12)) / range + grey, 0, 1)).

    In place on one float64 copy, or on ``env`` itself with ``overwrite``
    (the same operations in the same order as the expression); ``compiled``
    (``env`` (k, rows, cols) float64, overwritten): the steps before and
    after numpy's log10 in one compiled pass each (the same numbers).
    """
    if compiled and overwrite and env.ndim == 3 and env.dtype == np.float64 and env.flags.c_contiguous:
        _gain_floor(env, _scene_constants(scene)[2], 1e-12)
        np.log10(env, out=env)
        out = np.empty(env.shape, dtype=np.uint8)
        _grey_levels(env, float(scene.dynamic_range_db), float(scene.tissue_grey), out)
        return out
    g = np.multiply(env, _scene_constants(scene)[2], out=env if overwrite else None)
    np.maximum(g, 1e-12, out=g)
    np.log10(g, out=g)
    g *= 20.0
    g /= scene.dynamic_range_db
    g += scene.tissue_grey
    np.clip(g, 0.0, 1.0, out=g)
    g *= 255.0
    np.round(g, out=g)
    return g.astype(np.uint8)


#: Pixels of a chunk of frames rendered together by the compiled speckle (its arrays take ~40 bytes a pixel: ~5 MB;
#: measured: 4-8 frames of 128 x 192 px render faster than 1 or 16, whose arrays leave the cache).
_CHUNK_PX = 1 << 17

#: Most frames in a chunk.
_CHUNK_FRAMES = 8


def _tissue_numpy(scene: TransverseScene, unit: np.ndarray, scatterers):
    """Filtered speckle over its RMS, (k, rows, cols) complex128, and the last frame's scatterers (numpy and scipy).

    ``unit`` (k, 2, rows, cols) complex64 holds each frame's fresh scatterers
    and noise; ``scatterers`` are the previous frame's (None: the first
    frame's are fresh). The scatterers' recurrence runs frame by frame, the
    rest on the whole block.
    """
    fresh = unit[:, 0]
    rho = scene.speckle_correlation
    renew = math.sqrt(1.0 - rho * rho)
    w = fresh[0] if scatterers is None else rho * scatterers + renew * fresh[0]
    _, sqrt_echo, _, rms = _scene_constants(scene)
    tissue = np.empty(fresh.shape, dtype=np.result_type(sqrt_echo, w) if scene.calcifications else w.dtype)
    renewed = renew * fresh[1:]
    for i in range(len(fresh)):
        if i:
            w = rho * w + renewed[i - 1]
        # (without the all-ones echogenicity: the same numbers, one pass fewer)
        tissue[i] = sqrt_echo * w if scene.calcifications else w
    total = _gaussian(tissue, scene.psf_sigma_px)
    total /= rms
    return total, w


def _tissue_compiled(scene: TransverseScene, draws: np.ndarray, scatterers):
    """:func:`_tissue_numpy` and the clutter, from the raw draws (k, 2, 2, rows, cols) float32, compiled (the same numbers)."""
    k, _, _, rows, cols = draws.shape
    rho = scene.speckle_correlation
    w = np.empty((2, rows, cols), dtype=np.float32)
    if scatterers is not None:
        w[0], w[1] = scatterers.real, scatterers.imag
    clutter, sqrt_echo, _, rms = _scene_constants(scene)
    sig = scene.psf_sigma_px
    total = np.empty((k, rows, cols), dtype=np.complex128)
    _tissue_frames(draws, np.float32(1.0 / math.sqrt(2.0)), w, scatterers is not None, np.float32(rho),
                   np.float32(math.sqrt(1.0 - rho * rho)), sqrt_echo, bool(scene.calcifications), _weights(sig[0]),
                   _weights(sig[1]), 1.0 / (rms + 0.0 * 0.0), clutter, bool(scene.boundaries or scene.calcifications),
                   total.view(np.float64).reshape(k, rows, 2 * cols))
    last = np.empty((rows, cols), dtype=np.complex64)
    last.real, last.imag = w[0], w[1]
    return total, last


def _render_chunk(scene: TransverseScene, centres, visible: np.ndarray, rng, scatterers, compiled: bool):
    """Consecutive frames (uint8, (k, rows, cols)) and the last one's scatterers (complex).

    The model of the module docstring for ``k`` frames at once, each term
    computed as one frame alone would (the same operations in the same order
    on each pixel): the random numbers of all ``k`` frames are drawn in one
    call, in the order the frames use them (each frame's fresh scatterers,
    then its noise). ``centres`` (k, 2) m (an array or a list of pairs);
    ``scatterers`` are the previous frame's (None: the first frame's are
    fresh). ``compiled``: the compiled speckle (:mod:`._speckle`) runs,
    where the previous scatterers are complex64 (or None).
    """
    k = len(centres)
    shape = tuple(int(s) for s in scene.shape_px)
    sig = scene.psf_sigma_px
    compiled = compiled and (scatterers is None or (isinstance(scatterers, np.ndarray)
                                                    and scatterers.dtype == np.complex64 and scatterers.shape == shape))
    if compiled:
        draws = rng.standard_normal((k, 2, 2, *shape), dtype=np.float32)  # as _speckle_unit(shape, rng, (k, 2)) draws
        total, w = _tissue_compiled(scene, draws, scatterers)
    else:
        unit = _speckle_unit(shape, rng, lead=(k, 2))  # [:, 0] fresh scatterers, [:, 1] noise
        total, w = _tissue_numpy(scene, unit, scatterers)
        if scene.boundaries or scene.calcifications:
            total += _scene_constants(scene)[0]
    peak = _db(scene.needle_contrast_db)
    for i in np.flatnonzero(visible > 0):
        xs, ys, ws, vis = _needle_echo_points(scene, centres[i], float(visible[i]))
        found = _reflector_patch(shape, xs, ys, ws, sig)
        top = 0.0 if found is None else np.abs(found[1]).max()
        if top > 0:
            (r0, r1, c0, c1), patch = found
            total[i, r0:r1, c0:c1] += patch * (vis * peak / top)
    if compiled:
        _add_noise(total.view(np.float64).reshape(k, shape[0], 2 * shape[1]), draws, np.float32(1.0 / math.sqrt(2.0)),
                   np.float32(_db(scene.noise_floor_db)))
    else:
        total += _db(scene.noise_floor_db) * unit[:, 1]
    return _compress(scene, np.abs(total), overwrite=True, compiled=compiled), w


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
    rows, cols = scene.shape_px
    frames, w = _render_chunk(scene, [centre_m], np.array([visible], dtype=float), rng, scatterers,
                              _compiled(2 * int(rows) * int(cols)))
    return frames[0], w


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
    pixels = int(scene.shape_px[0]) * int(scene.shape_px[1])
    chunk = max(1, min(_CHUNK_FRAMES, _CHUNK_PX // pixels))
    w, i = None, 0
    while i < len(centres):
        compiled = _compiled(2 * pixels * min(chunk, len(centres) - i))
        j = min(len(centres), i + (chunk if compiled else 1))  # numpy frame by frame: its passes stay in the cache
        frames[i:j], w = _render_chunk(scene, centres[i:j], vis[i:j], rng, w, compiled)
        i = j
    return TransverseSequence(frames, centres.copy(), vis.copy(), scene.pixel_spacing_m)
