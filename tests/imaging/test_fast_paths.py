"""The fast paths of the segmentation equal their references exactly (scipy / numpy / skimage operations).

Speed-only rewrites of the scan-region morphology, the block reduction, the
Hessian, the ridge measure and its direction quantisation, the noise level and
RANSAC's inlier table: each is compared, bit for bit, with the operation it
replaces, on random inputs (hypothesis) and on the edge cases that differ
between formulations (signed zeros, exact axis and diagonal normals, masks
thinner than the window).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy import ndimage as ndi
from skimage.feature import hessian_matrix

from needlebend.imaging import region, ridge
from needlebend.imaging.segment_kernel import forced as kernels

SHAPES = st.tuples(st.integers(1, 30), st.integers(1, 30))


def random_mask(seed: int, shape, blur: float, level: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return ndi.gaussian_filter(rng.random(shape), blur) > level


@settings(max_examples=120, deadline=None)
@given(SHAPES, st.integers(0, 10**6), st.floats(0.3, 3.0), st.floats(0.3, 0.7), st.sampled_from([3, 5, 9]))
def test_box_erosion_dilation_equal_scipy_filters(shape, seed, blur, level, size):
    m = random_mask(seed, shape, blur, level)
    u = m.view(np.uint8)
    np.testing.assert_array_equal(region._box(m, size, np.logical_and), ndi.minimum_filter(u, size, mode="constant").view(bool))
    np.testing.assert_array_equal(region._box(m, size, np.logical_or), ndi.maximum_filter(u, size, mode="constant").view(bool))


@settings(max_examples=80, deadline=None)
@given(SHAPES, st.integers(0, 10**6))
def test_3x3_extremes_equal_scipy_filters(shape, seed):
    img = np.random.default_rng(seed).random(shape).astype(np.float32)
    img[img < 0.2] = 0.2  # ties
    np.testing.assert_array_equal(region._extreme3(img, np.maximum), ndi.maximum_filter(img, 3))
    np.testing.assert_array_equal(region._extreme3(img, np.minimum), ndi.minimum_filter(img, 3))


def _fill_reference(mask):
    def rows_filled(m):
        return np.logical_and(np.logical_or.accumulate(m, axis=1), np.logical_or.accumulate(m[:, ::-1], axis=1)[:, ::-1])

    return rows_filled(rows_filled(mask).T).T | rows_filled(mask)


@settings(max_examples=120, deadline=None)
@given(SHAPES, st.integers(0, 10**6), st.floats(0.3, 3.0), st.floats(0.3, 0.8))
def test_row_column_fill_equals_accumulate_reference(shape, seed, blur, level):
    m = random_mask(seed, shape, blur, level)
    np.testing.assert_array_equal(region._fill_convex(m), _fill_reference(m))


@settings(max_examples=80, deadline=None)
@given(SHAPES, st.integers(0, 10**6), st.booleans())
def test_border_distance_equals_edt(shape, seed, full):
    m = np.ones(shape, dtype=bool) if full else random_mask(seed, shape, 1.0, 0.4)
    ref = ndi.distance_transform_edt(np.pad(m, 1))[1:-1, 1:-1]
    got = region.border_distance(m)
    assert got.dtype == ref.dtype
    np.testing.assert_array_equal(got, ref)


def _reduce_reference(img, factor):
    x = np.asarray(img, dtype=np.float32)
    rows, cols = (s // factor * factor for s in x.shape)
    return x[:rows, :cols].reshape(rows // factor, factor, cols // factor, factor).mean(axis=(1, 3), dtype=np.float32)


@pytest.mark.parametrize("dtype", [np.uint8, np.int8, np.uint16, np.int16])
@pytest.mark.parametrize("factor", [1, 2, 3, 4])
def test_integer_block_means_equal_float_means(dtype, factor):
    info = np.iinfo(dtype)
    img = np.random.default_rng(factor).integers(info.min, info.max, (37, 50), endpoint=True).astype(dtype)
    img[:3, :8] = info.max  # the largest block sums
    got = ridge.reduce(img, factor)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, _reduce_reference(img, factor))


def test_every_block_sum_divides_as_numpy_mean_does():
    # numpy's mean divides the float32 sum by an intp count (in float64, then rounded to float32);
    # the fast path divides in float32: the same for every sum a block of 16-bit values can have
    for n in (4, 9, 16):
        s = np.arange(-(2**15) * n, 2**16 * n + 1, dtype=np.float32)
        via_mean = np.empty_like(s)
        np.true_divide(s, np.intp(n), out=via_mean, casting="unsafe")
        np.testing.assert_array_equal(s / np.float32(n), via_mean)


@settings(max_examples=40, deadline=None)
@given(st.tuples(st.integers(8, 60), st.integers(8, 60)), st.integers(0, 10**6), st.sampled_from([0.7, 1.0, 1.76, 2.8]))
def test_hessian_equals_skimage_bit_for_bit(shape, seed, sigma):
    img = ndi.gaussian_filter(np.random.default_rng(seed).random(shape), 1.0).astype(np.float32)
    for ours, ref in zip(ridge.hessian(img, sigma), hessian_matrix(img, sigma, order="rc", use_gaussian_derivatives=False)):
        assert ours.dtype == ref.dtype == np.float32
        np.testing.assert_array_equal(ours, ref)


def _ridge_strength_reference(img, sigmas, polarities):
    """The measure written plainly: each scale's eigenvalues, the winning scale's Hessian kept by copies."""
    out = {}
    for pol in polarities:
        best = [np.zeros(img.shape, dtype=np.float32) for _ in range(4)]
        for s in sigmas:
            hrr, hrc, hcc = hessian_matrix(img, s, order="rc", use_gaussian_derivatives=False)
            half_tr = 0.5 * (hrr + hcc)
            root = np.sqrt(0.25 * (hrr - hcc) ** 2 + hrc * hrc)
            r = np.float32(s * s) * np.maximum(root - half_tr if pol == "bright" else half_tr + root, 0.0)
            win = r > best[0]
            for k, val in enumerate((r, hrr, hrc, hcc)):
                np.copyto(best[k], val, where=win)
        r, hrr, hrc, hcc = best
        half_tr = 0.5 * (hrr + hcc)
        root = np.sqrt(0.25 * (hrr - hcc) ** 2 + hrc * hrc)
        lam = half_tr - root if pol == "bright" else half_tr + root
        a_r, a_c, b_r, b_c = hrc, lam - hrr, lam - hcc, hrc
        use_b = (b_r * b_r + b_c * b_c) > (a_r * a_r + a_c * a_c)
        nr, nc = np.where(use_b, b_r, a_r), np.where(use_b, b_c, a_c)
        norm = np.sqrt(nr * nr + nc * nc)
        flat = norm <= 0
        norm[flat] = 1.0
        nr, nc = nr / norm, nc / norm
        nr[flat], nc[flat] = 1.0, 0.0
        out[pol] = (r, nr, nc)
    return out


@settings(max_examples=30, deadline=None)
@given(st.tuples(st.integers(8, 70), st.integers(8, 70)), st.integers(0, 10**6), st.floats(0.4, 5.0), st.booleans(),
       st.sampled_from([("bright",), ("dark",), ("dark", "bright")]))
def test_ridge_strength_equals_plain_reference(shape, seed, radius, integer, polarities):
    rng = np.random.default_rng(seed)
    img = ndi.gaussian_filter(rng.random(shape), rng.uniform(0.5, 2.5))
    img = (np.round(255 * img) if integer else img).astype(np.float32)
    img[: shape[0] // 3] = img[0, 0]  # a flat part: R = 0, the normal (1, 0)
    sigmas = ridge.needle_sigmas(radius)
    got, ref = ridge.ridge_strength(img, sigmas, polarities), _ridge_strength_reference(img, sigmas, polarities)
    for pol in polarities:
        for a, b in zip(got[pol], ref[pol]):
            assert a.dtype == b.dtype == np.float32
            np.testing.assert_array_equal(a, b)


def _centres_reference(strength, nr, nc):
    angle = np.mod(np.arctan2(nr, nc), np.pi)
    q = np.round(angle / (np.pi / 4)).astype(np.int8) % 4
    p = np.pad(strength, 1, mode="constant")
    c = p[1:-1, 1:-1]
    keep = np.zeros(strength.shape, dtype=bool)
    for k, (dr, dc) in enumerate(((0, 1), (1, 1), (1, 0), (1, -1))):
        a = p[1 + dr : p.shape[0] - 1 + dr, 1 + dc : p.shape[1] - 1 + dc]
        b = p[1 - dr : p.shape[0] - 1 - dr, 1 - dc : p.shape[1] - 1 - dc]
        keep |= (q == k) & (c >= a) & (c >= b)
    return keep & (strength > 0)


@settings(max_examples=60, deadline=None)
@given(st.tuples(st.integers(2, 50), st.integers(2, 50)), st.integers(0, 10**6))
def test_ridge_centres_equal_np_mod_reference(shape, seed):
    rng = np.random.default_rng(seed)
    strength = (rng.random(shape) * (rng.random(shape) > 0.3)).astype(np.float32)
    ang = rng.uniform(-np.pi, np.pi, shape)
    nr, nc = np.sin(ang).astype(np.float32), np.cos(ang).astype(np.float32)
    special = np.float32(np.sqrt(0.5))
    exact = rng.random(shape) < 0.4  # signed zeros, exact axis and diagonal normals: atan2 of +-0, +-pi, +-pi/4 ...
    nr[exact] = rng.choice(np.array([0.0, -0.0, 1.0, -1.0, special, -special], dtype=np.float32), exact.sum())
    nc[exact] = rng.choice(np.array([0.0, -0.0, 1.0, -1.0, special, -special], dtype=np.float32), exact.sum())
    np.testing.assert_array_equal(ridge._ridge_centres(strength, nr, nc), _centres_reference(strength, nr, nc))


def test_direction_quantisation_at_every_boundary():
    # normals whose angle lies within a few hundred float32 steps of each multiple of pi/8: where rounding decides
    ang = []
    for k in range(-8, 9):
        b = np.float32(k * np.pi / 8)
        step = np.spacing(b) if b else np.float32(1e-30)
        ang.append(b + np.arange(-300, 301, dtype=np.float32) * step)
    ang = np.clip(np.concatenate(ang), -np.float32(np.pi), np.float32(np.pi)).astype(np.float64)
    nr, nc = np.sin(ang).astype(np.float32), np.cos(ang).astype(np.float32)
    nr, nc = np.r_[nr, 0.0, -0.0, 0.0, -0.0].astype(np.float32), np.r_[nc, -1.0, -1.0, 1.0, 1.0].astype(np.float32)
    reference = np.round(np.mod(np.arctan2(nr, nc), np.pi) / (np.pi / 4)).astype(np.int8) % 4
    np.testing.assert_array_equal(ridge._direction(nr, nc), reference)
    assert len(set(reference.tolist())) == 4


@pytest.mark.parametrize("shape, radius", [((140, 176), 1.76), ((40, 30), 2.0), ((12, 50), 1.0), ((9, 9), 3.0)])
def test_noise_of_a_full_region_equals_the_windowed_reference(shape, radius):
    smoothed = ndi.gaussian_filter(np.random.default_rng(0).random(shape), 1.0).astype(np.float32)
    mask = np.ones(shape, dtype=bool)
    size = max(3, int(round(8 * radius)) | 1)
    dev = np.abs(smoothed - ndi.uniform_filter(smoothed, size))
    inner = ndi.minimum_filter(mask.view(np.uint8), size, mode="constant").view(bool)
    ref = 1.4826 * float(np.median(dev[inner])) if inner.sum() > 16 else 1.4826 * float(np.median(dev[::2, ::2]))
    assert ridge.image_noise(smoothed, radius, mask) == max(ref, 1e-6)


def _ransac_reference(u, v, w, trials, residual_px, rng, entry_uv=None):
    """RANSAC's trials with the inlier table written as one expression (what ransac_batch computes in place)."""
    from needlebend.imaging.needle_fit import QuadraticModel, _parabolas

    n = u.size
    k = 2 if entry_uv is not None else 3
    p = np.asarray(w, dtype=float) ** 2
    p = p / p.sum() if p.sum() > 0 else None
    idx = rng.choice(n, size=(int(trials), k), p=p)
    u3, v3 = u[idx], v[idx]
    if entry_uv is not None:
        u3 = np.column_stack([np.full(len(idx), float(entry_uv[0])), u3])
        v3 = np.column_stack([np.full(len(idx), float(entry_uv[1])), v3])
    c0, c1, c2 = _parabolas(u3, v3)
    ok = np.isfinite(c0) & np.isfinite(c1) & np.isfinite(c2)
    if not np.any(ok):
        return None, np.zeros(n, dtype=bool)
    mu = float(np.mean(u))
    ct = c1 + 2.0 * c2 * mu
    c0t = (c0 + mu * (c1 + c2 * mu))[ok, None].astype(np.float32)
    c1t, c2t = ct[ok, None].astype(np.float32), c2[ok, None].astype(np.float32)
    uu = (np.asarray(u, dtype=float) - mu).astype(np.float32)[None, :]
    vv = np.asarray(v, dtype=np.float32)[None, :]
    dv = vv - (c0t + uu * (c1t + c2t * uu))
    slope = c1t + np.float32(2.0) * c2t * uu
    inl = dv * dv < np.float32(residual_px * residual_px) * (1.0 + slope * slope)
    best = int(np.argmax(inl @ np.asarray(w, dtype=np.float32)))
    cb = np.flatnonzero(ok)[best]
    return QuadraticModel((float(c0[cb]), float(c1[cb]), float(c2[cb]))), inl[best]


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6), st.integers(20, 600), st.integers(1, 300), st.floats(0.5, 4.0), st.booleans())
@example(2, 20, 1, 1.0, False)  # one trial, a degenerate sample: no model
def test_ransac_inlier_table_equals_the_plain_expression(seed, n, trials, resid, entry):
    from needlebend.imaging.needle_fit import ransac_batch

    rng = np.random.default_rng(seed)
    u = rng.uniform(0, 520, n)
    line = rng.random(n) < 0.4
    v = np.where(line, 150 + 0.4 * u + 2e-4 * u * u + rng.normal(0, 1, n), rng.uniform(0, 420, n))
    w = rng.uniform(1.5, 6.0, n)
    e = (0.0, 150.0) if entry else None
    m1, i1 = ransac_batch(u, v, w, trials, resid, np.random.default_rng(seed), e)
    m2, i2 = _ransac_reference(u, v, w, trials, resid, np.random.default_rng(seed), e)
    assert (m1 is None) == (m2 is None)
    if m1 is not None:
        np.testing.assert_array_equal(m1.coef, m2.coef)
    np.testing.assert_array_equal(i1, i2)


# ------------------------------------------------------------------ compiled kernels vs the numpy expressions
@settings(max_examples=25, deadline=None)
@given(st.tuples(st.integers(2, 40), st.integers(2, 40)), st.integers(0, 10**6), st.floats(0.4, 4.0),
       st.sampled_from([("bright",), ("dark",), ("dark", "bright")]))
def test_compiled_ridge_strength_equals_numpy(shape, seed, radius, polarities):
    rng = np.random.default_rng(seed)
    img = ndi.gaussian_filter(rng.random(shape), rng.uniform(0.5, 2.0)).astype(np.float32)
    img[: shape[0] // 3] = img[0, 0]  # flat: R = 0, normal (1, 0)
    sigmas = ridge.needle_sigmas(radius)
    with kernels(False):
        ref = ridge.ridge_strength(img, sigmas, polarities)
    with kernels(True):
        got = ridge.ridge_strength(img, sigmas, polarities)
    for pol in polarities:
        for a, b in zip(got[pol], ref[pol]):
            assert a.dtype == b.dtype == np.float32
            np.testing.assert_array_equal(a, b)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 80), st.integers(1, 300), st.floats(0.3, 5.0))
def test_compiled_inlier_table_equals_numpy(seed, trials, n, resid):
    from needlebend.imaging.segment_kernel import inlier_table

    rng = np.random.default_rng(seed)
    c0 = rng.normal(200, 80, (trials, 1)).astype(np.float32)
    c1 = rng.normal(0, 0.5, (trials, 1)).astype(np.float32)
    c2 = rng.normal(0, 2e-3, (trials, 1)).astype(np.float32)
    uu = (rng.uniform(0, 520, (1, n)) - 260).astype(np.float32)
    vv = (c0[0, 0] + c1[0, 0] * uu + c2[0, 0] * uu * uu + rng.normal(0, resid, (1, n))).astype(np.float32)  # near-ties
    with kernels(False):
        ref = inlier_table(c0, c1, c2, uu, vv, resid)
    with kernels(True):
        np.testing.assert_array_equal(inlier_table(c0, c1, c2, uu, vv, resid), ref)


def test_segment_same_with_and_without_compiled_kernels():
    pytest.importorskip("numba")
    from needlebend.imaging.longitudinal import segment
    from needlebend.imaging.synthetic_bmode import Interface, bmode_frame, random_bmode_scene

    for seed, kw in ((7, dict(interfaces=(Interface(0.03, contrast_db=26.0),))), (8, dict(probe="convex", contrast_db=10.0))):
        scene = random_bmode_scene(seed, **kw)
        img, _ = bmode_frame(scene, seed)
        out = []
        for flag in (False, True):
            with kernels(flag):
                r = segment(img, scene.pixel_spacing_m)
            out.append((r.tip_px, r.entry_px, r.coefficients, r.curve_px, r.snr, r.confidence, r.inliers, r.polarity))
        for a, b in zip(*out):
            np.testing.assert_array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(st.tuples(st.integers(1, 40), st.integers(1, 40)), st.integers(0, 10**6), st.integers(1, 300), st.booleans())
def test_bilinear_samples_equal_map_coordinates(shape, seed, n, compiled):
    from needlebend.imaging.segment_kernel import sample

    rng = np.random.default_rng(seed)
    img = (rng.normal(size=shape) * rng.choice([1.0, 100.0, 1e-3])).astype(np.float32)
    rows = rng.uniform(-3, shape[0] + 2, n)
    cols = rng.uniform(-3, shape[1] + 2, n)
    on_grid = rng.random(n) < 0.3  # whole pixels, the last row and column, -0.0: where the edge rules act
    rows[on_grid] = rng.integers(-1, shape[0] + 1, on_grid.sum())
    cols[on_grid] = rng.integers(-1, shape[1] + 1, on_grid.sum())
    rows[0], cols[0] = shape[0] - 1, shape[1] - 1
    if n > 1:
        rows[1], cols[1] = -0.0, shape[1] - 1
    ref = ndi.map_coordinates(img, np.stack([rows, cols]), order=1, mode="nearest")
    with kernels(compiled):
        got = sample(img, rows, cols)
    assert got.dtype == ref.dtype
    np.testing.assert_array_equal(got, ref)


@settings(max_examples=40, deadline=None)
@given(st.tuples(st.integers(1, 40), st.integers(1, 40)), st.integers(0, 10**6))
def test_bilinear_samples_far_outside_equal_map_coordinates(shape, seed):
    """Beyond the edge scipy weighs the edge pixel by the coordinate's own fraction (twice), it does not clamp the
    coordinate: the same value but for the last bit, which decides a float32 tie -- frequent at quarter columns,
    where the other axis's double sum is exact."""
    from needlebend.imaging.segment_kernel import sample

    rng = np.random.default_rng(seed)
    img = ndi.gaussian_filter(rng.random(shape), 1.0).astype(np.float32)
    rows = rng.uniform(-40, shape[0] + 40, 2000)
    cols = np.round(rng.uniform(-40, shape[1] + 40, 2000) * 4) / 4
    swap = rng.random(2000) < 0.5
    rows[swap], cols[swap] = np.round(rows[swap] * 4) / 4, rng.uniform(-40, shape[1] + 40, int(swap.sum()))
    ref = ndi.map_coordinates(img, np.stack([rows, cols]), order=1, mode="nearest")
    with kernels(True):
        got = sample(img, rows, cols)
    np.testing.assert_array_equal(got.view(np.uint32), ref.view(np.uint32))


def test_nan_coordinates_are_left_to_scipy():
    from needlebend.imaging.segment_kernel import sample

    img = np.arange(12, dtype=np.float32).reshape(3, 4)
    rows, cols = np.array([0.5, np.nan, 1.0]), np.array([1.5, 1.0, np.inf])
    ref = ndi.map_coordinates(img, np.stack([rows, cols]), order=1, mode="nearest")
    with kernels(True):
        np.testing.assert_array_equal(sample(img, rows, cols), ref)


def test_one_segment_call_does_not_load_numba():
    # the compiled kernels pay only in a stream: one call (a `needlebend segment`) runs the numpy path
    import os
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys\n"
        "from needlebend.imaging.longitudinal import segment\n"
        "from needlebend.imaging.synthetic_bmode import bmode_frame, random_bmode_scene\n"
        "scene = random_bmode_scene(7)\n"
        "img, _ = bmode_frame(scene, 7)\n"
        "segment(img, scene.pixel_spacing_m)\n"
        "print('numba' in sys.modules)\n"
    )
    src = Path(__file__).resolve().parents[2] / "src"
    env = {k: v for k, v in os.environ.items() if k != "NEEDLEBEND_KERNEL"}
    env["PYTHONPATH"] = str(src) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == "False"


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 700), st.integers(1, 400), st.sampled_from([2, 3]), st.booleans())
def test_ransac_draws_equal_generator_choice(seed, n, trials, k, zeros):
    """RANSAC's weighted draws are Generator.choice's: the same indices, the generator left in the same state."""
    from needlebend.imaging.needle_fit import _draws

    w = np.random.default_rng(seed).random(n) ** 3
    if zeros:
        w[: n // 2] = 0.0  # points that can never be drawn
    p = w**2 / (w**2).sum() if (w**2).sum() > 0 else None
    a, b = np.random.default_rng(seed + 1), np.random.default_rng(seed + 1)
    want = a.choice(n, size=(trials, k), p=p)
    got = _draws(b, n, (trials, k), p)
    np.testing.assert_array_equal(got, want)
    assert got.dtype == want.dtype and a.random() == b.random()


# ------------------------------------------------------------------ compiled filters, median and ridge points
@settings(max_examples=60, deadline=None)
@given(st.tuples(st.integers(1, 40), st.integers(1, 40)), st.integers(0, 10**6), st.floats(0.3, 6.0),
       st.sampled_from(["reflect", "constant"]), st.sampled_from([1.0, 255.0, 1e-3]))
def test_compiled_gaussian_equals_scipy_float32(shape, seed, sigma, mode, scale):
    """scipy rounds each axis' pass to the float32 output before the next: the compiled passes must as well."""
    from needlebend.imaging.segment_kernel import gaussian

    img = (np.random.default_rng(seed).random(shape) * scale).astype(np.float32)
    ref = ndi.gaussian_filter(img, sigma, mode=mode, truncate=4.0)
    for flag in (True, False):
        with kernels(flag):
            got = gaussian(img, sigma, mode)
        assert got.dtype == ref.dtype == np.float32
        np.testing.assert_array_equal(got.view(np.uint32), ref.view(np.uint32))


@settings(max_examples=60, deadline=None)
@given(st.tuples(st.integers(1, 40), st.integers(1, 40)), st.integers(0, 10**6), st.integers(1, 45))
def test_compiled_box_deviation_equals_scipy_uniform_filter(shape, seed, size):
    """Windows longer than the image too: scipy's reflections repeat (period twice the length)."""
    from needlebend.imaging.segment_kernel import box_deviation

    img = ndi.gaussian_filter(np.random.default_rng(seed).random(shape), 1.0).astype(np.float32)
    ref = np.abs(img - ndi.uniform_filter(img, size))
    for flag in (True, False):
        with kernels(flag):
            got = box_deviation(img, size)
        assert got.dtype == ref.dtype
        np.testing.assert_array_equal(got.view(np.uint32), ref.view(np.uint32))


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 3000), st.sampled_from(["random", "ties", "sorted", "tiny", "nan", "zeros", "negative"]))
def test_compiled_median_equals_numpy(seed, n, kind):
    from needlebend.imaging.segment_kernel import median

    rng = np.random.default_rng(seed)
    v = rng.random(n).astype(np.float32)
    if kind == "ties":
        v = rng.integers(0, 4, n).astype(np.float32)
    elif kind == "sorted":
        v = np.sort(v)[:: rng.choice([1, -1])].copy()
    elif kind == "tiny":  # subnormal sums of the middle two
        v = (rng.normal(size=n) * 1e-38).astype(np.float32)
    elif kind == "nan":
        v[rng.integers(0, n)] = np.nan
    elif kind == "zeros":  # -0.0 and 0.0: equal for numpy (the median's sign of zero may be either's)
        v = rng.choice(np.array([-0.0, 0.0, 1.0, -2.0], dtype=np.float32), n)
    elif kind == "negative":
        v = (rng.normal(size=n) * 1e3).astype(np.float32)
    before = v.copy()
    ref = float(np.median(v))
    with kernels(True):
        got = median(v)
    assert got == ref or (np.isnan(got) and np.isnan(ref))
    np.testing.assert_array_equal(v, before)  # the caller's values are left alone


@settings(max_examples=40, deadline=None)
@given(st.tuples(st.integers(2, 40), st.integers(2, 60)), st.integers(0, 10**6), st.floats(0.6, 4.0),
       st.sampled_from(["bright", "dark"]), st.sampled_from(["none", "random", "box"]), st.booleans())
def test_compiled_ridge_points_equal_numpy(shape, seed, radius, polarity, valid_kind, numpy_radius):
    """Centres, their normals' samples and evidence; a numpy float radius makes numpy form d * n in double."""
    rng = np.random.default_rng(seed)
    img = ndi.gaussian_filter(rng.random(shape), rng.uniform(0.5, 2.0)).astype(np.float32)
    img[: shape[0] // 4] = img[0, 0]
    valid = None
    if valid_kind == "random":
        valid = rng.random(shape) < 0.7
    elif valid_kind == "box":
        valid = np.zeros(shape, dtype=bool)
        valid[1:-1, 2:-2] = True
    r = np.float64(radius) if numpy_radius else float(radius)
    out = []
    for flag in (False, True):
        with kernels(flag):
            p = ridge.ridge_points(img, r, polarity, valid, min_evidence=0.2)
        out.append(p)
    a, b = out
    for x, y in ((a.rows, b.rows), (a.cols, b.cols), (a.evidence, b.evidence)):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    assert a.noise == b.noise


def test_compiled_ridge_points_with_nan_normals_fall_back_to_numpy():
    rng = np.random.default_rng(3)
    img = ndi.gaussian_filter(rng.random((20, 30)), 1.0).astype(np.float32)
    img[10] += 2.0  # a bright line: centres along row 10
    strength = ridge.ridge_strength(img, ridge.needle_sigmas(1.5), ("bright",))["bright"]
    nr = strength[1].copy()
    nr[10, 10:20] = np.nan
    assert (strength[0][10, 10:20] > 0).all()
    smoothed = ndi.gaussian_filter(img, 0.75)
    got = []
    for flag in (False, True):
        with kernels(flag), np.errstate(invalid="ignore"):  # (numpy's int8 cast of a NaN direction)
            got.append(ridge.ridge_points(img, 1.5, "bright", None, 0.0, 0.1, smoothed=smoothed,
                                          strength=(strength[0], nr, strength[2])))
    np.testing.assert_array_equal(got[0].rows, got[1].rows)
    np.testing.assert_array_equal(got[0].evidence, got[1].evidence)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 300), st.sampled_from(["spread", "repeated", "one", "int"]), st.booleans())
def test_polyfit2_equals_numpy_polyfit(seed, n, kind, weighted):
    """The quadratic least squares of the needle fits: numpy's polyfit's bits, and its RankWarning."""
    import warnings

    from needlebend.imaging.needle_fit import polyfit2

    rng = np.random.default_rng(seed)
    x = rng.uniform(-300, 300, n)
    if kind == "repeated":  # two or three distinct abscissae: rank deficient
        x = rng.choice(rng.uniform(-300, 300, 3), n)
    elif kind == "one":
        x = np.full(n, 3.0)
    elif kind == "int":
        x = rng.integers(0, 760, n)
    y = rng.normal(size=n) * 100
    w = np.sqrt(rng.random(n) * 10) if weighted else None
    got, want = [], []
    for fn, out in ((lambda: np.polynomial.polynomial.polyfit(x, y, 2, w=w), want), (lambda: polyfit2(x, y, w=w), got)):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out.append(fn())
        out.append([c.category for c in caught])
    assert got[1] == want[1]
    assert got[0].dtype == want[0].dtype
    np.testing.assert_array_equal(got[0].view(np.uint64), want[0].view(np.uint64))


def test_bilinear_sample_at_a_pixel_keeps_signed_zeros_and_nan_neighbours():
    """The centre sample of a ridge point (whole pixel) by its known weights: the same bits as scipy's."""
    img = np.array([[-0.0, 0.0, np.nan], [1.5, -0.0, np.inf], [2.0, -3.0, 0.0]], dtype=np.float32)
    rows, cols = np.repeat(np.arange(3), 3), np.tile(np.arange(3), 3)
    ref = ndi.map_coordinates(img, np.stack([rows, cols]).astype(float), order=1, mode="nearest")
    with kernels(True):
        from needlebend.imaging.segment_kernel import _bilinear_at_pixel

        got = np.array([_bilinear_at_pixel(img, int(r), int(c)) for r, c in zip(rows, cols)], dtype=np.float32)
    np.testing.assert_array_equal(got.view(np.uint32), ref.view(np.uint32))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10**6), st.integers(1, 300), st.integers(1, 700), st.floats(0.3, 5.0), st.booleans())
def test_float_inlier_table_scores_equal_the_bool_tables(seed, trials, n, resid, compiled):
    """RANSAC's scores from the 1.0/0.0 table: bit for bit those numpy computes from the bool table."""
    from needlebend.imaging.segment_kernel import inlier_table

    rng = np.random.default_rng(seed)
    c0 = rng.normal(200, 80, trials).astype(np.float32)
    c1 = rng.normal(0, 0.5, trials).astype(np.float32)
    c2 = rng.normal(0, 2e-3, trials).astype(np.float32)
    uu = (rng.uniform(0, 520, n) - 260).astype(np.float32)
    vv = (c0[0] + c1[0] * uu + c2[0] * uu * uu + rng.normal(0, 3 * resid, n)).astype(np.float32)
    w = rng.uniform(1.5, 6.0, n).astype(np.float32)
    with kernels(compiled):
        table = inlier_table(c0, c1, c2, uu, vv, resid)
        floats = inlier_table(c0, c1, c2, uu, vv, resid, dtype=np.float32)
    assert floats.dtype == np.float32
    np.testing.assert_array_equal(floats != 0, table)
    np.testing.assert_array_equal((floats @ w).view(np.uint32), (table @ w).view(np.uint32))


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10**6))
def test_shared_refits_leave_the_fits_unchanged(seed):
    """The walls' fit and the needle's fit of the same points share their runs' refits: the same curves."""
    from needlebend.imaging.longitudinal import SegmentSettings
    from needlebend.imaging.needle_fit import fit_needle

    rng = np.random.default_rng(seed)
    n = 400
    u = rng.uniform(0, 380, n)
    kind = rng.integers(0, 3, n)  # the needle from the entry, a wall across, speckle
    v = np.where(kind == 0, 30 + 0.1 * u + rng.normal(0, 0.5, n),
                 np.where(kind == 1, 70 + rng.normal(0, 0.5, n), rng.uniform(0, 96, n)))
    u[kind == 0] = rng.uniform(0, 200, int((kind == 0).sum()))
    v[kind == 0] = 30 + 0.1 * u[kind == 0] + rng.normal(0, 0.5, int((kind == 0).sum()))
    w = rng.uniform(1.5, 6.0, n)
    s = SegmentSettings()

    def both(refits):
        walls = fit_needle(u, v, w, 380, s, None, 3.0, judge=lambda c: 1.0, residual_px=2.0, refits=refits)
        needle = fit_needle(u, v, w, 380, s, (0.0, 30.0), 3.0, judge=lambda c: 1.0, residual_px=2.0, refits=refits)
        return walls, needle

    shared = {}
    for a, b in zip(both(None), both(shared)):
        for ca, cb in zip((a, *a.others), (b, *b.others)):
            np.testing.assert_array_equal(ca.model.coef, cb.model.coef)
            np.testing.assert_array_equal(ca.inliers, cb.inliers)
            assert ca.score == cb.score
    assert shared  # the runs were fitted through the dict
