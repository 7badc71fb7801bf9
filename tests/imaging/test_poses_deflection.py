"""Insertion depth from PLUS transforms (imaging.poses) and deflection from the unbent axis (imaging.deflection)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from needlebend.experiments.presets import PRESETS, nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.imaging.deflection import shaft_deflection, track_deflection
from needlebend.imaging.io import ImageSequence, read_sequence, write_plus_metafile
from needlebend.imaging.longitudinal import segment
from needlebend.imaging.poses import insertion_depths, sequence_depths
from needlebend.imaging.synthetic import LongitudinalScene, longitudinal_image
from needlebend.model.observations import ReferenceAxis
from needlebend.model.needle import PAPER_NEEDLE

NEEDLE = PAPER_NEEDLE


def _poses(depths_m, rng, noise_mm=0.02, hub_mm=(3.0, -2.0, 10.0)):
    """NeedleToReference per frame: a fixed random orientation, the hub travelling along a random axis."""
    rot = Rotation.random(random_state=rng).as_matrix()
    u = rot @ np.array([0.0, 0.0, 1.0])
    start = rng.uniform(-100, 100, 3)
    t = np.zeros((len(depths_m), 4, 4))
    t[:, :3, :3] = rot
    t[:, 3, 3] = 1.0
    hub = np.asarray(hub_mm)
    t[:, :3, 3] = start - rot @ hub + np.outer(np.asarray(depths_m) * 1e3, u) + rng.normal(0.0, noise_mm, (len(depths_m), 3))
    return t


@pytest.fixture(scope="module")
def simulated_depths():
    ins = simulate_insertion(NEEDLE, nominal_tissue(PRESETS["gelatin"]), np.linspace(0.0, 0.1, 11)[1:])
    return np.concatenate([[0.0], ins.depth])


def test_depth_from_a_plus_sequence_within_0_1_mm(tmp_path, simulated_depths):
    rng = np.random.default_rng(4)
    n = len(simulated_depths)
    poses = _poses(simulated_depths, rng)
    seq = ImageSequence.make(
        np.zeros((n, 16, 16), np.uint8), timestamps_s=np.arange(n) * 0.1,
        transforms_mm={"NeedleToReference": poses, "ProbeToReference": np.tile(np.eye(4), (n, 1, 1))},
    )
    path = write_plus_metafile(tmp_path / "insertion.mha", seq)
    back = read_sequence(path)
    track = sequence_depths(back, point_mm=(3.0, -2.0, 10.0))
    assert track.transform == "NeedleToReference"
    assert np.max(np.abs(track.depth_m - simulated_depths)) < 0.1e-3
    assert track.off_axis_rms_m < 0.05e-3
    # the direction given instead of fitted: the same depths
    given = insertion_depths(back.transforms_mm, point_mm=(3.0, -2.0, 10.0), direction=track.direction * 3.0)
    np.testing.assert_allclose(given.depth_m, track.depth_m, atol=1e-9)


def test_invalid_frames_get_nan_and_origin_sets_the_zero():
    rng = np.random.default_rng(1)
    d = np.linspace(0.0, 0.05, 6)
    poses = _poses(d, rng, noise_mm=0.0, hub_mm=(0, 0, 0))
    ok = np.array([True, True, False, True, True, True])
    track = insertion_depths({"StylusTipToReference": poses}, {"StylusTipToReference": ok}, start_depth=0.01)
    assert track.transform == "StylusTipToReference"
    assert math.isnan(track.depth_m[2]) and not track.valid[2]
    np.testing.assert_allclose(track.depth_m[ok], d[ok] + 0.01, atol=1e-12)


def test_a_missing_transform_is_named_with_the_ones_present():
    t = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match="transform 'NeedleToReference' is not in the file; the file has: ImageToProbe, ProbeToTracker"):
        insertion_depths({"ProbeToTracker": t, "ImageToProbe": t}, transform="NeedleToReference")
    with pytest.raises(ValueError, match="no transform for the insertion depth: the file has: ImageToProbe"):
        insertion_depths({"ImageToProbe": t})


def test_depths_that_go_backwards_are_refused():
    rng = np.random.default_rng(2)
    d = np.array([0.0, 0.01, 0.02, 0.015, 0.03])
    with pytest.raises(ValueError, match="depths go backwards: frame 2 at 20.0\\d+ mm, frame 3 at 15.0\\d+ mm"):
        insertion_depths({"NeedleToReference": _poses(d, rng, noise_mm=0.0)})


def test_a_needle_that_does_not_move_needs_a_direction():
    t = np.tile(np.eye(4), (4, 1, 1))
    with pytest.raises(ValueError, match="does not move: give the insertion direction"):
        insertion_depths({"NeedleToReference": t})


# ---------------------------------------------------------------------- deflection from the axis
def test_shaft_deflection_of_a_segmented_circle_matches_the_truth():
    h, kappa, length = 0.2e-3, 6.0, 0.05
    sc = LongitudinalScene(shape_px=(300, 400), pixel_spacing_m=h, entry_px=(40.0, 120.0), heading_deg=0.0,
                           curvature_per_m=kappa, inserted_length_m=length, noise=0.02)
    img, truth = longitudinal_image(sc, 0)
    seg = segment(img, h, entry_px=sc.entry_px, inserted_length_m=length, polarity="dark")
    exact = (1.0 - math.cos(kappa * length)) / kappa  # lateral of a circle of curvature κ after arc length l
    for kw in ({"direction": (1.0, 0.0)}, {}, {"axis": ReferenceAxis.make(np.array(sc.entry_px) * h, (1.0, 0.0))}):
        sd = shaft_deflection(seg, h, **kw)
        assert sd.tip_deflection == pytest.approx(exact, abs=0.15e-3)
        s = sd.axial
        assert np.max(np.abs(sd.lateral - (1.0 - np.cos(np.arcsin(np.clip(kappa * s, -1, 1)))) / kappa)) < 0.2e-3
    assert shaft_deflection(seg, h).axis_from == "entry tangent"
    # a tilted axis gives a different answer: the axis matters
    tilted = shaft_deflection(seg, h, direction=(math.cos(0.05), math.sin(0.05)))
    assert abs(tilted.tip_deflection - exact) > 1e-3


def test_track_deflection_signs_and_plane():
    rng = np.random.default_rng(0)
    mag = np.linspace(0.0, 3e-3, 20)
    n = np.array([0.6, -0.8])
    v = np.outer(mag, n) + rng.normal(0.0, 1e-5, (20, 2))
    v[5] = np.nan
    td = track_deflection(v)
    assert abs(td.direction @ n) == pytest.approx(1.0, abs=1e-4)
    assert np.nanmax(td.deflection) == pytest.approx(3e-3, abs=5e-5)
    assert math.isnan(td.deflection[5])
    assert np.nanmax(np.abs(td.out_of_plane)) < 5e-5
    flipped = track_deflection(v, toward=-n)
    np.testing.assert_allclose(flipped.deflection, -td.deflection)


# ---------------------------------------------------------------------- tracked frames: sequence -> CSV -> fit
def test_plus_sequence_to_tracked_csv_to_tip_load(tmp_path):
    """Frames of an insertion simulated by the lumped model, PLUS poses, tracked, written, read, fitted: Q back."""
    from needlebend import LumpedModel
    from needlebend.imaging.frames import tracked_frames
    from needlebend.imaging.synthetic import TransverseScene, transverse_sequence
    from needlebend.imaging.transverse import track
    from needlebend.model.fit import fit_observations
    from needlebend.model.observation_files import read_tracked

    model = LumpedModel(NEEDLE)
    depths = np.linspace(0.0, 0.12, 25)
    tip = model.tip_deflection(depths, 2.0, 800.0, 1.5)
    h = 0.1e-3
    scene = TransverseScene(shape_px=(160, 220), pixel_spacing_m=h)
    frames = transverse_sequence(scene, np.column_stack([6e-3 + tip, np.full(25, 6e-3)]), 0).frames
    poses = _poses(depths, np.random.default_rng(3), noise_mm=0.01, hub_mm=(0, 0, 0))  # a stage encoder, not an optical tracker
    seq = read_sequence(write_plus_metafile(tmp_path / "ins.mha", ImageSequence.make(
        frames, spacing_m=(h, h), timestamps_s=np.arange(25) * 0.1, transforms_mm={"NeedleToReference": poses})))
    tr = track(seq.frames, seq.spacing_m, 0.635e-3)
    tf = tracked_frames(seq, tr)
    assert tf.depth_from == "NeedleToReference" and tf.depth_note == ""
    assert np.max(np.abs(tf.depth_m - depths)) < 0.1e-3
    assert np.nanmax(np.abs(tf.deflection_m - tip)) < 0.15e-3  # 1.5 px
    csv_path = tmp_path / "tracked.csv"
    csv_path.write_text(tf.to_csv())
    obs = read_tracked(csv_path, sd=50e-6)  # the tracker's error: about half a pixel
    r = fit_observations(model, obs, k1=1.5)
    # the tracker's sub-pixel error is partly systematic (not the independent noise the SD assumes): 7 % here
    assert abs(r.tip_load / 2.0 - 1.0) < 0.10
    assert r.details.parameter_sd["tip_load"] < 0.05
    one = read_tracked(csv_path, use_depth=0.06)
    with pytest.raises(ValueError, match="fitting the tip load needs observations at two or more depths"):
        fit_observations(model, one, k1=1.5)


def test_tracked_frames_without_transforms_say_why():
    from needlebend.imaging.frames import tracked_frames
    from needlebend.imaging.transverse import Track

    seq = ImageSequence.make(np.zeros((3, 16, 16), np.uint8))
    tr = Track(x_m=np.zeros(3), y_m=np.zeros(3), x_px=np.zeros(3), y_px=np.zeros(3), found=np.ones(3, bool),
               confidence=np.ones(3), roi_px=np.zeros((3, 4), int), axis_m=np.zeros(2), pixel_spacing_m=(1e-4, 1e-4),
               origin_m=(0.0, 0.0))
    tf = tracked_frames(seq, tr)
    assert np.all(np.isnan(tf.depth_m)) and tf.depth_note == "no depth: the file has no per-frame transforms"
    with pytest.raises(ValueError, match="transform 'NeedleToReference' is not in the file; the file has: none"):
        tracked_frames(seq, tr, transform="NeedleToReference")


def test_axis_from_a_reference_frame_of_the_straight_needle():
    from needlebend.imaging.deflection import axis_from_segmentation

    h = 0.2e-3
    straight = LongitudinalScene(shape_px=(300, 400), pixel_spacing_m=h, entry_px=(40.0, 120.0), heading_deg=3.0,
                                 curvature_per_m=0.0, inserted_length_m=0.05, noise=0.02)
    img, _ = longitudinal_image(straight, 1)
    ref = segment(img, h, entry_px=straight.entry_px, inserted_length_m=0.05, polarity="dark")
    fit = axis_from_segmentation(ref, h)
    angle = math.degrees(math.atan2(fit.axis.direction[1], fit.axis.direction[0]))
    assert angle == pytest.approx(3.0, abs=0.1)
    assert fit.residual_rms < 0.05e-3
