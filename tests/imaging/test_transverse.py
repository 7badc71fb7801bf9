"""Transverse ultrasound tracking on synthetic B-mode frames with a known truth.

Every scene comes from :mod:`needlebend.imaging.synthetic` with a fixed seed;
the truth is the centre of the needle's cross-section. Small frames (about
200 x 240 px at 0.1 mm) keep the file fast: the tracker only looks at its ROI.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from needlebend.imaging.synthetic import Boundary, Calcification, TransverseScene, transverse_frame, transverse_sequence
from needlebend.imaging.transverse import TrackerSettings, find_needle, roi_half_size_px, track, track_centroid

H = 0.1e-3  # pixel, m
R = 0.635e-3  # 18 G radius, m
SHAPE = (200, 240)


def path(n, start=(0.012, 0.008), move=(0.0015, 0.0006)):
    """A smooth deflection path of the needle's centre, m."""
    t = np.linspace(0.0, 1.0, n)
    return np.column_stack([start[0] + move[0] * t**1.5, start[1] + move[1] * t])


def errors_mm(tr, centres):
    return np.hypot(tr.x_m - centres[:, 0], tr.y_m - centres[:, 1]) * 1e3


def top_px(centres):
    """The top echo (upper surface) of the true cross-section, px."""
    return centres / H - [0.0, R / H]


# ---------------------------------------------------------------- accuracy
@pytest.mark.parametrize("seed", [0, 1])
def test_known_truth_accuracy_at_realistic_speckle(seed):
    c = path(30)
    seq = transverse_sequence(TransverseScene(shape_px=SHAPE, needle_contrast_db=20.0), c, seed)
    tr = track(seq.frames, H, R, start_px=top_px(c)[0])
    err = errors_mm(tr, c)
    assert tr.found.all()
    assert np.median(err) <= 0.15
    assert np.percentile(err, 95) <= 0.3
    # the deflection (offset from the unbent axis, here the first frames) is what identification uses
    d_true = c - np.median(c[:5], axis=0)
    d_err = np.hypot(*(tr.deflection_m - d_true).T) * 1e3
    assert np.median(d_err) <= 0.15


def test_locks_on_top_of_tail_not_its_centroid():
    """A long bright comet tail drags the paper's centroid down; the tracker stays on the surface."""
    scene = TransverseScene(shape_px=SHAPE, needle_contrast_db=26.0, reverb_decay=0.92, reverb_count=20)
    c = path(15, move=(0.0005, 0.0))
    seq = transverse_sequence(scene, c, 3)
    start = top_px(c)[0]
    tr = track(seq.frames, H, R, start_px=start)
    centroid = track_centroid(seq.frames, H, start_px=start)
    surface = c[:, 1] - R
    assert np.median(np.abs(tr.y_m - R - surface)) * 1e3 <= 0.15
    assert np.median(centroid.y_m - surface) * 1e3 >= 1.0  # the centroid lies far down the tail


def test_metres_are_origin_plus_pixels_times_spacing():
    c = path(8)
    seq = transverse_sequence(TransverseScene(shape_px=SHAPE), c, 4)
    a = track(seq.frames, H, R, start_px=top_px(c)[0])
    b = track(seq.frames, H, R, start_px=top_px(c)[0], origin_m=(0.01, -0.02))
    np.testing.assert_array_equal(a.x_px, b.x_px)
    np.testing.assert_allclose(b.x_m, 0.01 + b.x_px * H)
    np.testing.assert_allclose(b.y_m, -0.02 + b.y_px * H)
    m = track(seq.frames, H, R, start_m=a.x_m[0:1].tolist() + [a.y_m[0] - R], origin_m=(0.0, 0.0))
    np.testing.assert_allclose(m.x_m, a.x_m, atol=1e-9)


def test_given_axis_defines_the_deflection():
    c = path(6)
    seq = transverse_sequence(TransverseScene(shape_px=SHAPE), c, 5)
    axis = (0.0121, 0.0079)
    tr = track(seq.frames, H, R, start_px=top_px(c)[0], axis_m=axis)
    np.testing.assert_allclose(tr.deflection_m, np.column_stack([tr.x_m - axis[0], tr.y_m - axis[1]]))
    np.testing.assert_allclose(tr.axis_m, axis)


# ---------------------------------------------------------------- robustness
def test_dropout_is_marked_missing_and_reacquired():
    n = 36
    c = path(n)
    vis = np.ones(n)
    vis[12:19] = 0.0  # the needle leaves the image plane
    seq = transverse_sequence(TransverseScene(shape_px=SHAPE), c, 6, visible=vis)
    tr = track(seq.frames, H, R, start_px=top_px(c)[0])
    assert not tr.found[12:19].any()
    assert np.all(np.isnan(tr.x_m[12:19])) and np.all(np.isnan(tr.y_m[12:19]))
    assert tr.found[:12].all()
    assert tr.found[20:].all(), "reacquired within a frame of the needle's return"
    assert np.nanmax(errors_mm(tr, c)) < 0.5
    assert tr.confidence[tr.found].min() > tr.confidence[12:19].max()
    assert tr.loss_rate == pytest.approx(np.mean(~tr.found))


def test_refuses_to_jump_to_a_brighter_calcification():
    """A calcification brighter than the needle, 3.5 mm beside it, while the needle drops out."""
    n = 30
    c = path(n, move=(0.0008, 0.0003))
    calc = Calcification(x_m=c[0, 0] + 3.5e-3, y_m=c[0, 1] + 0.3e-3, contrast_db=24.0)
    vis = np.ones(n)
    vis[10:18] = 0.0
    seq = transverse_sequence(TransverseScene(shape_px=SHAPE, calcifications=(calc,)), c, 7, visible=vis)
    tr = track(seq.frames, H, R, start_px=top_px(c)[0])
    found = tr.found
    assert np.all(errors_mm(tr, c)[found] < 0.5), "never reports the calcification"
    assert not found[10:18].any()
    assert found[19:].all()


def test_bright_boundary_near_the_needle():
    c = path(25)
    scene = TransverseScene(shape_px=SHAPE, boundaries=(Boundary(depth_m=c[0, 1] + 2.5e-3, slope=0.03, contrast_db=14.0),))
    seq = transverse_sequence(scene, c, 8)
    tr = track(seq.frames, H, R, start_px=top_px(c)[0])
    assert tr.found.all()
    assert np.median(errors_mm(tr, c)) <= 0.15


def test_faint_needle_lowers_confidence():
    n = 20
    c = path(n)
    vis = np.ones(n)
    vis[10:] = 10 ** (-6 / 20)  # 6 dB fainter
    seq = transverse_sequence(TransverseScene(shape_px=SHAPE), c, 9, visible=vis)
    tr = track(seq.frames, H, R, start_px=top_px(c)[0])
    assert np.median(tr.confidence[:10]) > np.median(tr.confidence[10:])
    assert np.all((tr.confidence >= 0) & (tr.confidence <= 1))


@pytest.mark.parametrize("seed", [10, 11, 12])
def test_automatic_start_finds_the_needle_not_the_calcification(seed):
    rng = np.random.default_rng(seed)
    centre = (rng.uniform(0.008, 0.016), rng.uniform(0.006, 0.012))
    calc = Calcification(centre[0] + rng.choice([-1, 1]) * rng.uniform(3e-3, 5e-3), centre[1], contrast_db=24.0)
    scene = TransverseScene(shape_px=SHAPE, calcifications=(calc,), boundaries=(Boundary(centre[1] + 3e-3, 0.02),))
    frame, _ = transverse_frame(scene, centre, rng)
    x, y = find_needle(frame, R, H)
    assert math.hypot(x - centre[0] / H, y - (centre[1] - R) / H) < 5.0  # within the ROI's refinement
    tr = track(frame, H, R)
    assert tr.found[0]
    assert math.hypot(tr.x_m[0] - centre[0], tr.y_m[0] - centre[1]) * 1e3 < 0.3


def test_paper_tracker_is_the_plain_centroid():
    """track_centroid: every frame 'found', no gating; it follows clutter where track refuses."""
    n = 20
    c = path(n, move=(0.0003, 0.0))
    calc = Calcification(x_m=c[0, 0] + 2.2e-3, y_m=c[0, 1] - R, contrast_db=24.0)
    vis = np.ones(n)
    vis[5:] = 0.0
    seq = transverse_sequence(TransverseScene(shape_px=SHAPE, calcifications=(calc,)), c, 13, visible=vis)
    centroid = track_centroid(seq.frames, H, start_px=top_px(c)[0])
    assert centroid.found.all() and np.all(centroid.confidence == 1)
    drift = np.hypot(centroid.x_m[-1] - c[-1, 0], centroid.y_m[-1] - c[-1, 1])
    assert drift > 1.5e-3  # the centroid wandered off to the calcification / speckle
    tr = track(seq.frames, H, R, start_px=top_px(c)[0])
    assert not tr.found[6:].any()


# ---------------------------------------------------------------- input checks
@pytest.fixture(scope="module")
def frames():
    c = path(3)
    return transverse_sequence(TransverseScene(shape_px=SHAPE), c, 14).frames


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"pixel_spacing_m": 0.0}, r"pixel spacing x must be in \(0, 0.01\] m"),
        ({"pixel_spacing_m": -1e-4}, "pixel spacing x must be in"),
        ({"pixel_spacing_m": float("nan")}, r"pixel spacing x must be a finite number in \(0, 0.01\] m \(got nan\)"),
        ({"pixel_spacing_m": (1e-4, 1e-4, 1e-4)}, "pixel_spacing_m must be one value or"),
        ({"needle_radius_m": 0.0}, r"needle_radius_m must be in \(0, 0.01\] m"),
        ({"start_px": (500, 10)}, r"start_px must be inside the image, x in \[0, 239\]"),
        ({"start_px": (10, -1)}, "start_px must be inside the image"),
        ({"start_px": (float("nan"), 3)}, "start_px must be"),
        ({"start_px": (10, 10), "start_m": (0.0, 0.0)}, "give start_px or start_m, not both"),
        ({"needle_radius_m": 2e-3}, "ROI of 10 needle radii .* is larger than the image"),
        ({"axis_m": (0.0, float("inf"))}, "axis_m must be"),
        ({"origin_m": (0.0,)}, "origin_m must be"),
    ],
)
def test_bad_input_gives_one_clear_line(frames, kwargs, match):
    args = {"pixel_spacing_m": H, "needle_radius_m": R, "start_px": (120, 70)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match) as exc:
        track(frames, **args)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((0, 10, 10)), r"frames must have shape \(n, rows, cols\)"),
        (np.zeros(10), "frames must have shape"),
        (np.full((1, 20, 20), np.nan), "frames must be finite"),
        (np.zeros((1, 20, 20), dtype=complex), "frames must be real numbers"),
    ],
)
def test_bad_frames(bad, match):
    with pytest.raises(ValueError, match=match):
        track(bad, H, R, start_px=(5, 5))


def test_settings_are_checked():
    with pytest.raises(ValueError, match=r"threshold must be in \(0, 1\]"):
        TrackerSettings(threshold=0.0)
    with pytest.raises(ValueError, match=r"reacquire_growth must be in \[1, 10\]"):
        TrackerSettings(reacquire_growth=0.5)


def test_find_needle_rejects_tiny_or_flat_frames():
    with pytest.raises(ValueError, match="at least 8 needle radii"):
        find_needle(np.zeros((20, 20)), R, H)
    with pytest.raises(ValueError, match="frame is flat"):
        find_needle(np.zeros((100, 100)), R, H)


def test_roi_is_ten_radii():
    np.testing.assert_array_equal(roi_half_size_px(R, H), [32, 32])  # 10 * 6.35 px wide
    np.testing.assert_array_equal(roi_half_size_px(R, (H, 2 * H)), [32, 16])


# ---------------------------------------------------------------- generator
def test_generator_truth_is_where_the_echo_is():
    scene = TransverseScene(shape_px=SHAPE)
    centre = (0.012, 0.010)
    img, _ = transverse_frame(scene, centre, 0)
    top = (int(round(centre[1] / H - R / H)), int(round(centre[0] / H)))
    assert img[top[0] - 1 : top[0] + 2, top[1] - 2 : top[1] + 3].mean() > np.percentile(img, 99)
    blank, _ = transverse_frame(scene, centre, 0, visible=0.0)
    assert blank[top[0] - 1 : top[0] + 2, top[1] - 2 : top[1] + 3].mean() < np.percentile(blank, 99)


def test_calcification_casts_a_shadow():
    calc = Calcification(0.012, 0.006, radius_m=0.5e-3, shadow=0.1)
    img, _ = transverse_frame(TransverseScene(shape_px=SHAPE, calcifications=(calc,)), (0.005, 0.005), 1, visible=0.0)
    col = int(0.012 / H)
    shadow = img[80:180, col - 3 : col + 4].astype(float).mean()
    beside = img[80:180, col + 30 : col + 37].astype(float).mean()
    assert shadow < beside - 20


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"shape_px": (8, 100)}, r"shape_px must be in \[16, 8192\]"),
        ({"pixel_spacing_m": 0.0}, "pixel_spacing_m must be in"),
        ({"speckle_correlation": 1.5}, r"speckle_correlation must be in \[0, 1\]"),
        ({"reverb_decay": -0.1}, "reverb_decay must be in"),
    ],
)
def test_scene_checks(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TransverseScene(**kwargs)


def test_sequence_checks():
    scene = TransverseScene(shape_px=(32, 32))
    with pytest.raises(ValueError, match=r"centres_m must have shape \(n, 2\)"):
        transverse_sequence(scene, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"visible must be in \[0, 1\]"):
        transverse_sequence(scene, np.zeros((2, 2)), visible=[1.0, 2.0])


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("by", [-60, -37, -5, -1, 0, 1, 5, 36, 60])
def test_integer_shift_equals_scipy_nearest(axis, by):
    from scipy import ndimage as ndi

    from needlebend.imaging.transverse import _shifted

    a = np.random.default_rng(abs(by) + 100 * axis).random((37, 53)).astype(np.float32)
    shift = (by, 0) if axis == 0 else (0, by)
    np.testing.assert_array_equal(_shifted(a, by, axis), ndi.shift(a, shift, order=0, mode="nearest"))


# ---------------------------------------------------------------- streaming
def test_streaming_tracker_equals_batch_through_dropout_clutter_and_reacquisition():
    from needlebend.imaging.transverse import Tracker

    n = 30
    c = path(n, move=(0.0008, 0.0003))
    calc = Calcification(x_m=c[0, 0] + 3.5e-3, y_m=c[0, 1] + 0.3e-3, contrast_db=24.0)
    vis = np.ones(n)
    vis[10:18] = 0.0
    scene = TransverseScene(shape_px=SHAPE, calcifications=(calc,),
                            boundaries=(Boundary(depth_m=c[0, 1] + 2.5e-3, slope=0.03, contrast_db=14.0),))
    seq = transverse_sequence(scene, c, 7, visible=vis)
    batch = track(seq.frames, H, R, start_px=top_px(c)[0])
    assert not batch.found[10:18].any() and batch.found[19:].all()
    tracker = Tracker(H, R, start_px=top_px(c)[0])
    points = [tracker.update(f) for f in seq.frames]
    np.testing.assert_array_equal([p.x_px for p in points], batch.x_px)
    np.testing.assert_array_equal([p.y_px for p in points], batch.y_px)
    np.testing.assert_array_equal([p.confidence for p in points], batch.confidence)
    np.testing.assert_array_equal([p.found for p in points], batch.found)
    np.testing.assert_array_equal([p.roi_px for p in points], batch.roi_px)
    # without a start, the first update searches the frame (find_needle) like track()
    auto = Tracker(H, R)
    assert [auto.update(f).x_px for f in seq.frames[:3]] == pytest.approx(track(seq.frames[:3], H, R).x_px.tolist())


def test_streaming_tracker_refuses_a_changed_frame():
    from needlebend.imaging.transverse import Tracker

    c = path(2)
    seq = transverse_sequence(TransverseScene(shape_px=SHAPE), c, 1)
    tracker = Tracker(H, R, start_px=top_px(c)[0])
    tracker.update(seq.frames[0])
    with pytest.raises(ValueError, match="shape"):
        tracker.update(seq.frames[1][:-1])
    with pytest.raises(ValueError, match="2-D"):
        tracker.update(seq.frames)
    with pytest.raises(ValueError, match="finite"):
        tracker.update(np.full(SHAPE, np.nan))
