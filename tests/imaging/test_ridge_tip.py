"""The tip along the fitted curve (needlebend.imaging.ridge_tip): the change point, and frames where it matters.

The unit tests build evidence profiles whose change point is known; the frame
tests are the cases real frames have and a rule "follow the profile across
gaps, stop below a fraction of the shaft" gets wrong: a wall continuing
beyond the tip at a small angle, a tip much fainter than the shaft.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from needlebend.imaging.longitudinal import segment
from needlebend.imaging.ridge_tip import TIP_THRESHOLD, TipProfile, change_point
from needlebend.imaging.synthetic_bmode import BModeScene, Interface, bmode_frame, random_bmode_scene


def profile(z, foreign=None, inside=None, along=None, level=None):
    z = np.asarray(z, dtype=float)
    n = z.size
    foreign = np.zeros(n, bool) if foreign is None else np.asarray(foreign)
    inside = np.ones(n, bool) if inside is None else np.asarray(inside)
    along = np.zeros(n, bool) if along is None else np.asarray(along)
    return TipProfile(np.arange(n, dtype=float), z, foreign, ~foreign & inside, inside, along,
                      float(np.median(z)) if level is None else level)


def test_step_is_found_in_noise():
    """A needle at 4 background SDs ending at sample 59, background beyond: the change point within 3 samples."""
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(20):
        z = np.r_[np.full(60, 4.0), np.zeros(80)] + rng.normal(0.0, 1.0, 140)
        errs.append(change_point(profile(z, level=4.0)) - 59)
    assert np.max(np.abs(errs)) <= 3, errs


def test_a_faint_tip_beyond_the_shaft_counts():
    """Shaft at 10 SDs, the last 15 samples at 3.5 (a third of it): the tip is the end of the faint piece."""
    z = np.r_[np.full(50, 10.0), np.full(15, 3.5), np.zeros(40)]
    assert change_point(profile(z, level=10.0)) == 64


def test_a_wall_the_needle_passes_through_does_not_stop_it():
    """Foreign samples (the wall, and where the side above lies on it) in the shaft: the tip is the needle's end."""
    z = np.r_[np.full(30, 4.0), np.full(10, -8.0), np.full(25, 4.0), np.zeros(40)]
    foreign = np.zeros(z.size, bool)
    foreign[30:40] = True
    assert change_point(profile(z, foreign, level=4.0)) == 64


def test_an_interface_along_the_curve_does_not_extend_the_needle():
    z = np.r_[np.full(40, 4.0), np.full(30, 9.0), np.zeros(40)]
    foreign = np.zeros(z.size, bool)
    foreign[40:70] = True
    assert change_point(profile(z, foreign, along=foreign, level=4.0)) == 39
    # a structure crossing the curve: the tip may be anywhere inside it, the middle is reported
    assert change_point(profile(z, foreign, level=4.0)) == pytest.approx(0.5 * (39 + 69))


def test_only_the_region_counts_and_no_evidence_is_none():
    z = np.r_[np.full(60, 4.0), np.zeros(40)]
    inside = np.r_[np.zeros(3, bool), np.ones(37, bool), np.zeros(60, bool)]  # enters at 3, leaves at 40
    assert change_point(profile(z, inside=inside, level=4.0)) == 39
    assert change_point(profile(np.full(50, TIP_THRESHOLD - 0.5), level=0.0)) is None


# ---------------------------------------------------------------- frames
def wall_below_the_tip(seed: int, angle_deg: float, gap_m: float = 1.2e-3) -> BModeScene:
    """A straight needle (heading 12 deg) and a wall across the region ``gap_m`` below its tip, ``angle_deg`` flatter."""
    base = BModeScene(heading_deg=12.0, curvature_per_m=0.0, inserted_length_m=0.03, entry_depth_m=0.008, contrast_db=14.0)
    _, truth = bmode_frame(base, seed)
    h = base.pixel_spacing_m
    slope = math.tan(math.radians(12.0 - angle_deg))
    x_tip, y_tip = truth.tip_px
    depth = (y_tip + gap_m / h - base.region_px[1] - slope * (x_tip - base.shape_px[1] / 2.0)) * h
    return BModeScene(**{**base.__dict__, "interfaces": (Interface(depth, slope=slope, contrast_db=26.0),)})


def tip_errors(scenes_and_seeds, entry: bool = False):
    out = []
    for scene, s in scenes_and_seeds:
        img, truth = bmode_frame(scene, s)
        seg = segment(img, scene.pixel_spacing_m, entry_px=tuple(truth.entry_px) if entry else None)
        out.append(float(np.hypot(*(seg.tip_px - truth.tip_px))))
    return np.array(out)


def test_wall_continuing_beyond_the_tip_at_a_small_angle():
    """The tip 1.2 mm above a wall 10 degrees flatter than the needle: the tip stays at the tip (the previous
    profile rule ran on along the wall by 58-91 px in 5 of these 8 frames)."""
    err = tip_errors((wall_below_the_tip(s, 10.0), s) for s in range(8))
    assert np.all(err <= 15.0), err


def test_wall_continuing_beyond_the_tip_with_the_entry_given():
    """With the entry given every RANSAC curve passes through it: the wall is found without it, weighs nothing in
    the needle's fit and stops the tip (before, 6 of these 8 frames said "no needle": the curves through the
    entry were drawn to the wall)."""
    err = tip_errors(((wall_below_the_tip(s, 10.0), s) for s in range(8)), entry=True)
    assert np.all(err <= 15.0), err


def test_wall_continuing_beyond_the_tip_nearly_parallel():
    """5 degrees: the needle runs close to the wall over a longer stretch before its tip."""
    err = tip_errors((wall_below_the_tip(s, 5.0), s) for s in range(8))
    assert np.mean(err <= 15.0) >= 6 / 8 and np.median(err) <= 15.0, err


def test_tip_much_fainter_than_the_shaft():
    """The last 4 mm 10 dB fainter than the shaft (a third of its amplitude): the tip is found at its end."""
    err = tip_errors((random_bmode_scene(s, contrast_db=20.0, tip_fade_db=10.0, tip_length_m=4e-3), s) for s in range(8))
    assert np.mean(err <= 15.0) >= 7 / 8, err
