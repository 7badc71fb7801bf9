"""Transverse frames rendered a chunk at a time are the frame-by-frame model's, bit for bit (needlebend.imaging.synthetic).

The oracle is the generator as it was before frames were rendered in chunks, written out here: one frame at a
time, each speckle drawn by its own call, scipy's Gaussian filter, ``np.add.at`` for the splat. Both of today's
paths are held to it -- the numpy / scipy one and the compiled one (numba) -- over scenes with and without
clutter, with dropout and faint frames, centres outside the image and more frames than one chunk holds; the
random generator must be left in the same state. The pieces (the filter, the splat, the chunked draws) are also
checked one by one against scipy and numpy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage as ndi

from needlebend.experiments.image_measurement import TransverseView
from needlebend.imaging import _speckle
from needlebend.imaging import synthetic as syn
from needlebend.imaging._speckle import _gaussian, _speckle_unit, forced
from needlebend.imaging.synthetic import Boundary, Calcification, TransverseScene, transverse_frame, transverse_sequence
from needlebend.model import kernel

PATHS = [False, pytest.param(True, marks=pytest.mark.skipif(not kernel.compiled_available(), reason="numba unavailable"))]


# ---------------------------------------------------------------- the frame-by-frame reference
def _ref_unit(shape, rng):
    parts = rng.standard_normal((2, *shape), dtype=np.float32)
    parts *= np.float32(1.0 / math.sqrt(2.0))
    w = np.empty(shape, dtype=np.complex64)
    w.real, w.imag = parts[0], parts[1]
    return w


def _ref_splat(shape, xs, ys, weights):
    out = np.zeros(shape, dtype=np.result_type(weights.dtype, np.float64))
    x0, y0 = np.floor(xs).astype(int), np.floor(ys).astype(int)
    fx, fy = xs - x0, ys - y0
    for dy, dx, w in ((0, 0, (1 - fy) * (1 - fx)), (0, 1, (1 - fy) * fx), (1, 0, fy * (1 - fx)), (1, 1, fy * fx)):
        r, c = y0 + dy, x0 + dx
        ok = (r >= 0) & (r < shape[0]) & (c >= 0) & (c < shape[1])
        np.add.at(out, (r[ok], c[ok]), (weights * w)[ok])
    return out


def _ref_patch(shape, xs, ys, weights, sig):
    pad = int(math.ceil(4 * max(sig))) + 2
    r0, r1 = max(int(np.floor(ys.min())) - pad, 0), min(int(np.ceil(ys.max())) + pad + 1, shape[0])
    c0, c1 = max(int(np.floor(xs.min())) - pad, 0), min(int(np.ceil(xs.max())) + pad + 1, shape[1])
    if r0 >= r1 or c0 >= c1:
        return None
    p = _ref_splat((r1 - r0, c1 - c0), xs - c0, ys - r0, weights)
    if np.iscomplexobj(p):
        p = ndi.gaussian_filter(p.real, sig, mode="constant") + 1j * ndi.gaussian_filter(p.imag, sig, mode="constant")
    else:
        p = ndi.gaussian_filter(p, sig, mode="constant")
    return (r0, r1, c0, c1), p


def _ref_clutter(scene):
    rows, cols = scene.shape_px
    h, sig = scene.pixel_spacing_m, scene.psf_sigma_px
    field_, echo = np.zeros((rows, cols)), np.ones((rows, cols))

    def add(xs, ys, contrast_db):
        found = _ref_patch((rows, cols), xs, ys, np.ones_like(xs), sig)
        if found is not None and np.abs(found[1]).max() > 0:
            (r0, r1, c0, c1), p = found
            field_[r0:r1, c0:c1] += p * (10.0 ** (contrast_db / 20.0) / np.abs(p).max())

    for b in scene.boundaries:
        xs = np.arange(0, cols, 0.25)
        add(xs, (b.depth_m + b.slope * xs * h) / h, b.contrast_db)
    for c in scene.calcifications:
        rc = c.radius_m / h
        gx, gy = np.meshgrid(np.arange(-rc, rc + 0.25, 0.25), np.arange(-rc, rc + 0.25, 0.25))
        inside = gx**2 + gy**2 <= rc**2
        add(c.x_m / h + gx[inside], c.y_m / h + gy[inside], c.contrast_db)
        echo[(np.arange(rows)[:, None] > c.y_m / h + rc) & (np.abs(np.arange(cols)[None, :] - c.x_m / h) <= rc)] *= c.shadow
    return field_, echo


def _ref_echo_points(scene, centre):
    h = scene.pixel_spacing_m
    r, xc, yc = scene.needle_radius_m / h, centre[0] / h, centre[1] / h
    t_max = math.radians(scene.arc_half_angle_deg)
    t = np.linspace(-t_max, t_max, max(8, int(math.ceil(2 * t_max * r / 0.25))))
    ax, ay, aw = xc + r * np.sin(t), yc - r * np.cos(t), np.exp(-((t / t_max) ** 2))
    spacing_m = scene.reverb_spacing_m if scene.reverb_spacing_m is not None else 2 * scene.needle_radius_m
    lag = 2.0 * math.pi * scene.centre_frequency_hz * 2.0 * spacing_m / scene.sound_speed_m_per_s
    xs, ys, ws = [ax], [ay], [aw.astype(complex)]
    for k in range(1, scene.reverb_count + 1):
        xs.append(ax)
        ys.append(ay + k * (spacing_m / h))
        ws.append(aw * scene.reverb_decay**k * np.exp(-1j * k * lag))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ws)


def _ref_frame(scene, centre, rng, visible, scatterers):
    shape, sig = tuple(scene.shape_px), scene.psf_sigma_px
    fresh = _ref_unit(shape, rng)
    rho = scene.speckle_correlation
    w = fresh if scatterers is None else rho * scatterers + math.sqrt(1.0 - rho * rho) * fresh
    clutter, echo = _ref_clutter(scene)
    tissue = np.sqrt(echo) * w if scene.calcifications else w
    total = np.empty(shape, dtype=np.complex128)
    total.real = ndi.gaussian_filter(tissue.real, sig, output=np.float64)
    total.imag = ndi.gaussian_filter(tissue.imag, sig, output=np.float64)
    total /= _speckle._speckle_rms(sig)
    total += clutter
    if visible > 0:
        xs, ys, ws = _ref_echo_points(scene, centre)
        found = _ref_patch(shape, xs, ys, ws, sig)
        top = 0.0 if found is None else np.abs(found[1]).max()
        if top > 0:
            (r0, r1, c0, c1), p = found
            total[r0:r1, c0:c1] += p * (visible * 10.0 ** (scene.needle_contrast_db / 20.0) / top)
    total += 10.0 ** (scene.noise_floor_db / 20.0) * _ref_unit(shape, rng)
    depth_cm = np.arange(shape[0])[:, None] * scene.pixel_spacing_m * 100.0
    g = np.abs(total) * 10.0 ** (-scene.attenuation_db_per_cm * depth_cm / 20.0)
    grey = 20.0 * np.log10(np.maximum(g, 1e-12)) / scene.dynamic_range_db + scene.tissue_grey
    return np.round(np.clip(grey, 0.0, 1.0) * 255.0).astype(np.uint8), w


# ---------------------------------------------------------------- scenes
def _scenes():
    h = 0.1e-3
    yield "gelatin", TransverseView().scene(False), 23
    yield "biological", TransverseView().scene(True), 23
    yield "clutter", TransverseScene(shape_px=(40, 56), boundaries=(Boundary(3.1e-3, 0.04, 14.0),),
                                     calcifications=(Calcification(1.2e-3, 1.5e-3), Calcification(4.9e-3, 2.2e-3, shadow=0.0)),
                                     reverb_spacing_m=None, attenuation_db_per_cm=1.5, speckle_correlation=0.5), 37
    # a PSF reaching past the image's edge (the mirror folds more than once), no tail, no decorrelation
    yield "wide psf", TransverseScene(shape_px=(16, 20), pixel_spacing_m=h, psf_axial_m=0.6e-3, psf_lateral_m=0.9e-3,
                                      reverb_count=0, speckle_correlation=1.0), 19


def _path(scene, n, seed):
    """Centres crossing the image and leaving it (some far outside), with dropout and faint frames."""
    rows, cols = scene.shape_px
    h = scene.pixel_spacing_m
    t = np.linspace(0.0, 1.0, n)
    centres = np.column_stack([(-0.2 + 1.4 * t) * cols * h, (0.5 + 0.7 * np.sin(7 * t)) * rows * h])
    centres[n // 3] = (-5e-3, 2e-3)  # far outside: no echo in the image
    vis = np.random.default_rng(seed).choice([0.0, 0.3, 1.0], size=n, p=[0.2, 0.2, 0.6])
    vis[0] = 1.0
    return centres, vis


@pytest.mark.parametrize("compiled", PATHS)
@pytest.mark.parametrize("name, scene, n", list(_scenes()), ids=[s[0] for s in _scenes()])
def test_sequence_is_the_frame_by_frame_model_bit_for_bit(name, scene, n, compiled):
    centres, vis = _path(scene, n, 5)
    ra, rb = np.random.default_rng(11), np.random.default_rng(11)
    with forced(compiled):
        seq = transverse_sequence(scene, centres, ra, visible=vis)
    w = None
    for i in range(n):
        want, w = _ref_frame(scene, centres[i], rb, vis[i], w)
        np.testing.assert_array_equal(seq.frames[i], want, err_msg=f"frame {i}")
    assert ra.bit_generator.state == rb.bit_generator.state  # the same draws, the buffered 32-bit half too
    np.testing.assert_array_equal(ra.standard_normal(7, dtype=np.float32), rb.standard_normal(7, dtype=np.float32))
    assert ra.random() == rb.random()
    assert seq.frames.std() > 5 and np.any(vis == 0.0) and np.any(vis == 0.3)


@pytest.mark.parametrize("compiled", PATHS)
def test_frames_chained_by_hand_are_the_reference(compiled):
    scene = TransverseScene(shape_px=(32, 48), calcifications=(Calcification(2e-3, 1.2e-3),))
    ra, rb = np.random.default_rng(3), np.random.default_rng(3)
    wa = wb = None
    with forced(compiled):
        for k, visible in enumerate([1.0, 0.0, 0.3, 1.0]):
            centre = (1.5e-3 + 4e-4 * k, 1.5e-3 - 1e-4 * k)
            a, wa = transverse_frame(scene, centre, ra, visible, wa)
            b, wb = _ref_frame(scene, centre, rb, visible, wb)
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(wa, wb)
        # scatterers of another dtype (complex128) follow numpy's promotion, as before
        a, wa = transverse_frame(scene, (2e-3, 1e-3), ra, 1.0, wb.astype(np.complex128))
        b, wb = _ref_frame(scene, (2e-3, 1e-3), rb, 1.0, wb.astype(np.complex128))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(wa, wb)
    assert wa.dtype == wb.dtype == np.complex128
    assert ra.bit_generator.state == rb.bit_generator.state


# ---------------------------------------------------------------- the pieces
@pytest.mark.parametrize("shape, lead", [((3, 5), (4, 2)), ((16, 17), (1, 2)), ((2, 3), (3,))])
def test_one_draw_of_k_frames_is_k_draws(shape, lead):
    ra, rb = np.random.default_rng(2), np.random.default_rng(2)
    block = _speckle_unit(shape, ra, lead=lead)
    want = np.stack([_ref_unit(shape, rb) for _ in range(int(np.prod(lead)))]).reshape(block.shape)
    np.testing.assert_array_equal(block, want)
    assert ra.bit_generator.state == rb.bit_generator.state  # odd sizes leave half a 64-bit draw buffered


@settings(max_examples=40, deadline=None)
@given(frames=st.integers(1, 3), rows=st.integers(1, 24), cols=st.integers(1, 24), s_r=st.floats(0.2, 9.0),
       s_c=st.floats(0.2, 9.0), mode=st.sampled_from(["reflect", "constant"]),
       dtype=st.sampled_from([np.float32, np.float64, np.complex64, np.complex128]), seed=st.integers(0, 2**16))
def test_gaussian_is_scipys_on_each_frame(frames, rows, cols, s_r, s_c, mode, dtype, seed):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((frames, rows, cols)) * 10.0 ** rng.uniform(-3, 3)
    if np.dtype(dtype).kind == "c":
        x = x + 1j * rng.standard_normal((frames, rows, cols))
    x = x.astype(dtype)
    for compiled in ([False, True] if kernel.compiled_available() else [False]):
        with forced(compiled):
            got = _gaussian(x, (s_r, s_c), mode=mode)
        for k in range(frames):
            if np.iscomplexobj(x):
                want_re = ndi.gaussian_filter(x[k].real, (s_r, s_c), mode=mode, output=np.float64)
                want_im = ndi.gaussian_filter(x[k].imag, (s_r, s_c), mode=mode, output=np.float64)
                np.testing.assert_array_equal(got[k].real, want_re)
                np.testing.assert_array_equal(got[k].imag, want_im)
            else:
                np.testing.assert_array_equal(got[k], ndi.gaussian_filter(x[k], (s_r, s_c), mode=mode, output=np.float64))
        with forced(compiled):
            np.testing.assert_array_equal(_gaussian(x[0], (s_r, s_c), mode=mode), got[0])  # one frame alone


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 60), seed=st.integers(0, 2**16), complex_=st.booleans())
def test_splat_is_add_at_in_order(n, seed, complex_):
    rng = np.random.default_rng(seed)
    xs, ys = rng.uniform(-3, 14, n), rng.uniform(-3, 11, n)  # some points (and corners) outside
    xs[: n // 4] = np.round(xs[: n // 4])  # on the grid: zero shares
    w = rng.standard_normal(n) + (1j * rng.standard_normal(n) if complex_ else 0.0)
    want = _ref_splat((9, 12), xs, ys, w)
    for compiled in ([False, True] if kernel.compiled_available() else [False]):
        with forced(compiled):
            got = syn._splat((9, 12), xs, ys, w)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("compiled", PATHS)
def test_a_chunk_of_many_frames_is_the_reference(compiled):
    """The chunk renderer itself, on a block of frames in either path (numpy renders frame by frame in a sequence)."""
    _, scene, n = list(_scenes())[2]
    centres, vis = _path(scene, 9, 4)
    ra, rb = np.random.default_rng(21), np.random.default_rng(21)
    with forced(compiled):
        first, w = syn._render_chunk(scene, centres[:4], vis[:4], ra, None, compiled)
        rest, _ = syn._render_chunk(scene, centres[4:], vis[4:], ra, w, compiled)
    got = np.concatenate([first, rest])
    w = None
    for i in range(len(centres)):
        want, w = _ref_frame(scene, centres[i], rb, vis[i], w)
        np.testing.assert_array_equal(got[i], want, err_msg=f"frame {i}")
    assert ra.bit_generator.state == rb.bit_generator.state


@pytest.mark.skipif(not kernel.compiled_available(), reason="numba unavailable")
@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_compression_is_numpys(seed):
    """The log compression's compiled passes around numpy's log10 give numpy's grey levels, at the clips and the floor too."""
    scene = TransverseScene(shape_px=(24, 40), attenuation_db_per_cm=3.0, dynamic_range_db=37.0, tissue_grey=0.35)
    rng = np.random.default_rng(seed)
    env = 10.0 ** rng.uniform(-16, 3, (3, 24, 40))  # below the 1e-12 floor, through the range, above the white clip
    env[0, :2] = 0.0
    env[1, 3] = np.float64(1e-12)
    want = syn._compress(scene, env)
    with forced(True):
        got = syn._compress(scene, env.copy(), overwrite=True, compiled=True)
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.uint8 and got.min() == 0 and got.max() == 255
