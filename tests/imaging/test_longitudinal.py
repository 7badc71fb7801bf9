"""Longitudinal segmentation: known-truth tips in both polarities, among distractors.

Images come from :func:`needlebend.imaging.synthetic.longitudinal_image`
(a constant-curvature needle with an exact arc length), 300 x 400 px at
0.2 mm/px to keep the file fast. Target: tip error <= 0.5 mm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from skimage.measure import ransac

from needlebend.imaging.longitudinal import (
    QuadraticModel,
    SegmentSettings,
    arc_length_tip,
    fit_needle,
    segment,
)
from needlebend.imaging.synthetic import Line, LongitudinalScene, longitudinal_image, needle_centreline

H = 0.2e-3
SHAPE = (300, 400)
CAMERA_WALLS = (Line(25, 0, 25, 299, 5, 1.0), Line(0, 30, 399, 33, 4, 0.9), Line(0, 270, 399, 262, 4, 0.8))
US_BOUNDARY = (Line(0, 250, 399, 235, 3, 0.9),)


def scene(polarity: str, seed: int, **kw) -> LongitudinalScene:
    rng = np.random.default_rng(seed)
    base = dict(
        shape_px=SHAPE,
        pixel_spacing_m=H,
        polarity=polarity,
        entry_px=(40.0, float(rng.uniform(110, 170))),
        heading_deg=float(rng.uniform(-5, 5)),
        curvature_per_m=float(rng.uniform(-4, 4)),
        inserted_length_m=float(rng.uniform(0.04, 0.06)),
    )
    if polarity == "dark":
        base.update(lines=CAMERA_WALLS, noise=0.04)
    else:
        base.update(lines=US_BOUNDARY, contrast_db=18.0, short_echoes=4)
    base.update(kw)
    return LongitudinalScene(**base)


def tip_error_mm(found_px, truth_px) -> float:
    return float(np.hypot(*(np.asarray(found_px) - truth_px))) * H * 1e3


@pytest.mark.parametrize("polarity", ["dark", "bright"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_arc_length_tip_known_truth(polarity, seed):
    sc = scene(polarity, seed)
    img, truth = longitudinal_image(sc, seed)
    seg = segment(img, H, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m, polarity=polarity)
    assert seg.method == "arc-length"
    assert seg.polarity == polarity
    assert tip_error_mm(seg.tip_px, truth.tip_px) <= 0.5
    assert seg.length_px * H == pytest.approx(sc.inserted_length_m, rel=1e-3)
    # the curve follows the true centreline
    d = np.min(np.hypot(*(seg.curve_px[:, None, :] - truth.centreline_px[None, ::8, :]).transpose(2, 0, 1)), axis=1)
    assert np.median(d) * H * 1e3 < 0.2


@pytest.mark.parametrize("polarity", ["dark", "bright"])
@pytest.mark.parametrize("seed", [3, 4])
def test_intensity_tip_when_length_unknown(polarity, seed):
    sc = scene(polarity, seed)
    img, truth = longitudinal_image(sc, seed)
    seg = segment(img, H, entry_px=sc.entry_px)
    assert seg.method == "intensity"
    assert seg.polarity == polarity, "auto polarity"
    assert tip_error_mm(seg.tip_px, truth.tip_px) <= 0.5


@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_entry_found_without_being_given(polarity):
    sc = scene(polarity, 5, entry_px=(0.0, 150.0))
    img, truth = longitudinal_image(sc, 5)
    seg = segment(img, H, inserted_length_m=sc.inserted_length_m)
    assert abs(seg.entry_px[0] - 0.0) < 3.0
    assert tip_error_mm(seg.tip_px, truth.tip_px) <= 0.5


def test_vertical_needle_axis_y():
    """A needle entering from the top border is fitted as x = p(y)."""
    sc = scene("dark", 6, entry_px=(200.0, 0.0), heading_deg=88.0, lines=(Line(0, 100, 399, 100, 4, 1.0),))
    img, truth = longitudinal_image(sc, 6)
    seg = segment(img, H, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m)
    assert seg.axis == "y"
    assert tip_error_mm(seg.tip_px, truth.tip_px) <= 0.5


def test_noise_blur_and_uneven_light():
    sc = scene("dark", 7, noise=0.12, blur_px=2.0, uneven_light=0.6)
    img, truth = longitudinal_image(sc, 7)
    seg = segment(img, H, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m)
    assert tip_error_mm(seg.tip_px, truth.tip_px) <= 0.5


def test_picks_the_needle_not_a_longer_parallel_line():
    """A long dark line parallel to the needle (a guide rail) with more pixels than the needle."""
    sc = scene("dark", 8, entry_px=(40.0, 140.0), curvature_per_m=3.0, lines=(Line(0, 200, 399, 200, 6, 1.0),))
    img, truth = longitudinal_image(sc, 8)
    seg = segment(img, H, inserted_length_m=sc.inserted_length_m)
    assert tip_error_mm(seg.tip_px, truth.tip_px) <= 0.5


def test_reproducible():
    sc = scene("bright", 9)
    img, _ = longitudinal_image(sc, 9)
    a = segment(img, H, entry_px=sc.entry_px)
    b = segment(img, H, entry_px=sc.entry_px)
    np.testing.assert_array_equal(a.tip_px, b.tip_px)


def test_metres_are_origin_plus_pixels():
    sc = scene("dark", 10)
    img, _ = longitudinal_image(sc, 10)
    seg = segment(img, H, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m, origin_m=(0.01, 0.02))
    np.testing.assert_allclose(seg.tip_m, np.array([0.01, 0.02]) + seg.tip_px * H)


# ---------------------------------------------------------------- the pieces
def test_quadratic_model_exact_through_three_points():
    x = np.array([3.0, 10.0, 40.0])
    y = 2.0 - 0.5 * x + 0.01 * x**2
    m = QuadraticModel.from_estimate(x, y)
    np.testing.assert_allclose(m.coef, [2.0, -0.5, 0.01], atol=1e-12)
    assert QuadraticModel.from_estimate([1.0, 1.0, 2.0], [0.0, 1.0, 2.0]) is None
    # the residual is the (first-order) normal distance
    line = QuadraticModel((0.0, 1.0, 0.0))
    assert line.residuals(np.array([0.0]), np.array([1.0]))[0] == pytest.approx(1 / math.sqrt(2))


def test_arc_length_matches_the_closed_form():
    """s(x) of y = a x^2 from 0: (x q + asinh(2 a x)/(2 a)) / 2 with q = sqrt(1 + 4 a^2 x^2)."""
    a, x = 0.002, 250.0
    q = math.sqrt(1 + 4 * a * a * x * x)
    s = 0.5 * (x * q + math.asinh(2 * a * x) / (2 * a))
    u = arc_length_tip(QuadraticModel((0.0, 0.0, a)), 0.0, 1.0, s, extent=400)
    assert u == pytest.approx(x, abs=1e-3)
    u_back = arc_length_tip(QuadraticModel((0.0, 0.0, a)), 300.0, -1.0, 10.0, extent=400)
    assert u_back < 300.0


def test_arc_length_beyond_the_image_is_an_error():
    with pytest.raises(ValueError, match="inserted length .* longer than the needle curve inside the image"):
        arc_length_tip(QuadraticModel((0.0, 0.0, 0.0)), 0.0, 1.0, 500.0, extent=400)


def test_fit_needle_rejects_a_wall_that_plain_ransac_takes():
    rng = np.random.default_rng(0)
    wall_u = np.arange(0, 400, dtype=float)
    wall_v = 30.0 + 0.2 * rng.standard_normal(wall_u.size)
    needle_u = np.arange(40, 300, dtype=float)
    needle_v = 150 + 0.0004 * (needle_u - 40) ** 2 + 0.2 * rng.standard_normal(needle_u.size)
    clutter_u = rng.uniform(0, 400, 150)
    clutter_v = rng.uniform(0, 300, 150)
    u = np.concatenate([wall_u, needle_u, clutter_u])
    v = np.concatenate([wall_v, needle_v, clutter_v])
    w = np.ones_like(u)
    plain, _ = ransac((u, v), QuadraticModel, min_samples=3, residual_threshold=2.0, max_trials=300, rng=0)
    assert abs(plain(200.0) - 30.0) < 2.0, "the paper's single RANSAC takes the longest line: the wall"
    curve = fit_needle(u, v, w, extent=400, settings=SegmentSettings())
    assert abs(curve.model(200.0) - (150 + 0.0004 * 160**2)) < 1.0
    assert 38 <= curve.u_min <= 45 and 295 <= curve.u_max <= 315


def test_generator_arc_length_is_exact():
    sc = LongitudinalScene(curvature_per_m=8.0, inserted_length_m=0.05, heading_deg=10.0)
    pts = needle_centreline(sc, step_px=0.05)
    length = np.sum(np.hypot(*np.diff(pts, axis=0).T)) * sc.pixel_spacing_m
    assert length == pytest.approx(0.05, rel=1e-6)


# ---------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def camera():
    sc = scene("dark", 11)
    img, _ = longitudinal_image(sc, 11)
    return img, sc


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"pixel_spacing_m": 0.0}, r"pixel spacing must be in \(0, 0.01\] m"),
        ({"pixel_spacing_m": float("nan")}, "pixel spacing must be a finite number in"),
        ({"entry_px": (500.0, 10.0)}, r"entry point must be inside the image, x in \[0, 399\]"),
        ({"entry_px": (1.0, 2.0, 3.0)}, "entry_px must be"),
        ({"inserted_length_m": -0.01}, r"inserted length must be in \(0, 10\] m"),
        ({"inserted_length_m": 0.5}, "inserted length .* longer than the needle curve inside the image"),
        ({"polarity": "grey"}, "polarity must be one of dark, bright, auto"),
        ({"axis": "z"}, "axis must be 'x' or 'y'"),
    ],
)
def test_bad_input_one_line(camera, kwargs, match):
    img, sc = camera
    args = {"pixel_spacing_m": H, "entry_px": sc.entry_px}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match) as exc:
        segment(img, **args)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "img, match",
    [
        (np.zeros((10, 10)), "at least 16x16"),
        (np.zeros((3, 40, 40)), "image must be 2-D"),
        (np.full((40, 40), np.nan), "image must be finite"),
        (np.full((40, 40), 7.0), "image is flat"),
    ],
)
def test_bad_images(img, match):
    with pytest.raises(ValueError, match=match):
        segment(img, H)


def test_no_needle_is_said_so():
    rng = np.random.default_rng(0)
    img = rng.normal(0.5, 0.05, SHAPE)
    with pytest.raises(ValueError, match="no needle found"):
        segment(img, H, polarity="dark")


def test_settings_are_checked():
    with pytest.raises(ValueError, match="wiener_size must be an odd integer"):
        SegmentSettings(wiener_size=4)
    with pytest.raises(ValueError, match="residual_px must be in"):
        SegmentSettings(residual_px=0.0)


@pytest.mark.parametrize("size", [3, 5, 7])
def test_wiener_equals_scipy(size):
    from scipy.signal import wiener as scipy_wiener

    from needlebend.imaging.longitudinal import wiener

    rng = np.random.default_rng(size)
    image = rng.random((61, 83))
    image[20:30, 10:50] = 0.5  # a flat patch: variance below the noise power there
    with np.errstate(divide="ignore", invalid="ignore"):  # scipy divides by the flat patch's zero variance
        expected = scipy_wiener(image, size)
    np.testing.assert_allclose(wiener(image, size), expected, rtol=0, atol=1e-12)


def test_wiener_in_float32_stays_within_float_rounding_of_scipy():
    from scipy.signal import wiener as scipy_wiener

    from needlebend.imaging.longitudinal import wiener

    rng = np.random.default_rng(11)
    image = rng.random((120, 160))
    image[40:60, 20:90] = 0.25
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = scipy_wiener(image, 5)
    out = wiener(image.astype(np.float32), 5)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, expected, rtol=0, atol=2e-6)


def _candidates_reference(filled, contrast, max_width_px, min_extent_px):
    """Step 3 written the slow, obvious way: pieces by find_objects, then a loop over columns."""
    from scipy import ndimage as ndi

    mask = filled & (contrast > 0)
    labels, n = ndi.label(mask, structure=np.ones((3, 3), dtype=bool))
    for k, sl in enumerate(ndi.find_objects(labels), start=1):
        if sl[1].stop - sl[1].start < min_extent_px:
            mask[labels == k] = False
    u, v, w = [], [], []
    for col in range(mask.shape[1]):
        rows = np.flatnonzero(mask[:, col])
        if rows.size == 0:
            continue
        for run in np.split(rows, np.flatnonzero(np.diff(rows) != 1) + 1):
            if run.size > max_width_px:
                continue
            vals = np.maximum(contrast[run, col], 0.0).astype(float)
            centre = float(np.sum(vals * run) / vals.sum()) if vals.sum() > 0 else run[0] + 0.5 * (run.size - 1)
            u.append(col)
            v.append(centre)
            w.append(vals.sum() / run.size)
    return np.array(u, float), np.array(v), np.array(w)


@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_candidate_points_equal_a_per_column_loop(polarity):
    from skimage.filters import sobel

    from needlebend.imaging.segment_paper import _candidates, _filled_contour, _local_contrast, enhance, wiener

    sc = scene(polarity, 12)
    img, _ = longitudinal_image(sc, 12)
    cfg = SegmentSettings()
    f = wiener(enhance(img), cfg.wiener_size)
    r = cfg.needle_radius_m / H
    filled = _filled_contour(sobel(f), r, cfg.edge_percentile)
    contrast = _local_contrast(f, r)
    if polarity == "dark":
        contrast = -contrast
    u, v, w, _ = _candidates(filled, contrast, cfg.max_width_m / H, cfg.min_extent_m / H)
    ru, rv, rw = _candidates_reference(filled, contrast, cfg.max_width_m / H, cfg.min_extent_m / H)
    assert u.size > 100
    np.testing.assert_array_equal(u, ru)
    np.testing.assert_allclose(v, rv, rtol=0, atol=1e-9)
    np.testing.assert_allclose(w, rw, rtol=1e-6, atol=1e-9)


@given(
    w=hnp.arrays(np.float64, st.integers(1, 60), elements=st.floats(0.0, 10.0)),
    fraction=st.floats(0.0, 1.2),
)
def test_fewest_points_over_is_the_smallest_sufficient_set(w, fraction):
    from needlebend.imaging.needle_fit import _fewest_points_over

    score = fraction * float(w.sum())
    k = _fewest_points_over(w, score)
    # running sums of the heaviest weights, added in one order (np.sum's pairwise order can differ
    # from it in the last bit, and the exact case fraction = 1 sits on that bit)
    total = np.concatenate([[0.0], np.cumsum(np.sort(w)[::-1])])
    if k <= w.size:
        assert total[k] > score
        assert total[k - 1] <= score
    else:
        assert k == w.size + 1 and total[-1] <= score


@pytest.mark.parametrize("ratio, m", [(0.5, 2), (0.2, 2), (0.2, 3), (0.05, 3)])
def test_ransac_trials_reach_the_confidence_and_no_fewer(ratio, m):
    from needlebend.imaging.needle_fit import _ransac_trials

    n = _ransac_trials(ratio, m, 0.99)
    miss = lambda k: (1.0 - ratio**m) ** k  # noqa: E731 - chance that k samples all hold an outlier
    assert miss(n) <= 0.01 < miss(n - 1)
    assert _ransac_trials(1.0, m, 0.99) == 1
    assert _ransac_trials(0.0, m, 0.99) >= 10**9


def test_auto_polarity_finds_the_same_tip_as_the_polarity_given():
    """The bounded search of the second polarity (trial budget, weighted samples) changes no answer here."""
    for polarity in ("dark", "bright"):
        for seed in (13, 14, 15):
            sc = scene(polarity, seed)
            img, truth = longitudinal_image(sc, seed)
            given_ = segment(img, H, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m, polarity=polarity)
            auto = segment(img, H, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m)
            assert auto.polarity == polarity
            np.testing.assert_allclose(auto.tip_px, given_.tip_px, atol=1e-9)
            assert tip_error_mm(auto.tip_px, truth.tip_px) <= 0.5


def test_snr_says_how_far_the_needle_stands_out():
    """Reported with every segmentation; at least MIN_SNR, and lower in a noisier image of the same scene."""
    from needlebend.imaging.longitudinal import MIN_SNR

    snrs = []
    for noise in (0.02, 0.08):
        sc = scene("dark", 16, noise=noise)
        img, _ = longitudinal_image(sc, 16)
        seg = segment(img, H, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m, polarity="dark")
        assert seg.snr >= MIN_SNR
        snrs.append(seg.snr)
    assert snrs[1] < snrs[0]
