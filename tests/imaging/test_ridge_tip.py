"""The tip along the fitted curve (needlebend.imaging.ridge_tip): the change point, and frames where it matters.

The unit tests build evidence profiles whose change point is known; the frame
tests are the cases real frames have and a rule "follow the profile across
gaps, stop below a fraction of the shaft" gets wrong: a wall continuing
beyond the tip at a small angle, a tip much fainter than the shaft.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from needlebend.imaging.longitudinal import segment
from needlebend.imaging import ridge_tip
from needlebend.imaging.region import sector_apex
from needlebend.imaging.ridge_tip import SHADOW_THRESHOLD, TIP_THRESHOLD, TipProfile, change_point
from needlebend.imaging.synthetic_bmode import BModeScene, Interface, bmode_frame, random_bmode_scene


def profile(z, foreign=None, inside=None, along=None, level=None, shadow=None):
    z = np.asarray(z, dtype=float)
    n = z.size
    foreign = np.zeros(n, bool) if foreign is None else np.asarray(foreign)
    inside = np.ones(n, bool) if inside is None else np.asarray(inside)
    along = np.zeros(n, bool) if along is None else np.asarray(along)
    return TipProfile(np.arange(n, dtype=float), z, foreign, ~foreign & inside, inside, along,
                      float(np.median(z)) if level is None else level, shadow)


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


# ---------------------------------------------------------------- the shadow (step 5)
def test_a_shadow_carries_the_tip_over_its_faint_end():
    """Shaft at 6 SDs, the last 15 samples at 1 (the echo lost in the background) with a shadow beneath:
    the tip is the end of the shadow; without it the faint piece is not the needle's."""
    z = np.r_[np.full(50, 6.0), np.full(15, 1.0), np.zeros(40)]
    shadow = np.r_[np.full(65, SHADOW_THRESHOLD + 1.0), np.zeros(40)]
    assert change_point(profile(z, level=6.0, shadow=shadow)) == 64
    assert change_point(profile(z, level=6.0)) == 49


def test_shadow_below_its_threshold_changes_nothing():
    """Shadow evidence under the threshold everywhere (absent, partial, a wall's brightness below): the change
    point is the echo's alone, on random profiles."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        z = np.r_[np.full(40, 5.0), np.zeros(60)] + rng.normal(0.0, 1.5, 100)
        shadow = np.minimum(rng.normal(0.0, 2.0, 100), SHADOW_THRESHOLD - 1e-9)
        assert change_point(profile(z, level=5.0, shadow=shadow)) == change_point(profile(z, level=5.0))


def faint_tips(shadow: float):
    """10 dB needles whose last 3 mm fade by 10 dB more (their echo at about the background's), with the
    generator's shadow of ``shadow`` (1: none)."""
    return [(dataclasses.replace(random_bmode_scene(s, contrast_db=10.0, tip_fade_db=10.0, tip_length_m=3e-3),
                                 shadow=shadow), s) for s in range(8)]


def test_a_faint_tip_is_found_by_its_shadow(monkeypatch):
    """With the shadow cue every tip within 15 px; without it (threshold out of reach) most stop 19-30 px short."""
    err = tip_errors(faint_tips(0.35))
    assert np.all(err <= 15.0), err
    monkeypatch.setattr(ridge_tip, "SHADOW_THRESHOLD", np.inf)
    assert np.mean(tip_errors(faint_tips(0.35)) <= 15.0) <= 4 / 8


def test_no_shadow_gives_the_echo_tip_exactly(monkeypatch):
    """Frames whose needle casts no shadow: the tip is exactly the one found without the cue."""
    def tips():
        out = []
        for scene, s in faint_tips(1.0) + [(dataclasses.replace(random_bmode_scene(s, contrast_db=20.0), shadow=1.0), s)
                                            for s in range(4)]:
            try:
                out.append(segment(bmode_frame(scene, s)[0], scene.pixel_spacing_m).tip_px)
            except ValueError:  # a faint needle without its shadow may be no needle at all: the same both ways
                out.append(np.full(2, np.nan))
        return np.array(out)

    with_cue = tips()
    assert np.count_nonzero(np.isfinite(with_cue[:, 0])) >= 8
    monkeypatch.setattr(ridge_tip, "SHADOW_THRESHOLD", np.inf)
    np.testing.assert_array_equal(with_cue, tips())


def test_sector_apex_from_the_side_edges():
    """The generator's convex region: apex at its centre column, sector_apex_above_m above the top row;
    a rectangle has none."""
    scene = BModeScene(probe="convex")
    from needlebend.imaging.synthetic_bmode import _region

    mask, _ = _region(scene)
    r, c = sector_apex(mask)
    assert abs(c - (scene.shape_px[1] - 1) / 2.0) <= 2.0
    assert abs(r + scene.sector_apex_above_m / scene.pixel_spacing_m) <= 4.0
    assert sector_apex(_region(BModeScene())[0]) is None


def test_the_generators_shadow_follows_the_beam_and_ends_at_the_tip():
    """Every shadowed pixel lies beyond the needle on its beam (a column; a ray from the apex under a convex
    probe), and the shadow reaches the tip's beam but not beyond it."""
    from needlebend.imaging.synthetic_bmode import _centreline, _shadowed

    for probe in ("linear", "convex"):
        scene = BModeScene(probe=probe, curvature_per_m=0.0)
        rows, cols = scene.shape_px
        centre = _centreline(scene)
        yy, xx = np.mgrid[0:rows, 0:cols].astype(float)
        needle = np.zeros((rows, cols), bool)
        for x, y in centre[::2]:
            needle |= np.hypot(xx - x, yy - y) < 3.0
        shade = _shadowed(scene, needle)
        if probe == "linear":
            beam, depth = xx, yy
        else:
            ax, ay = (cols - 1) / 2.0, -scene.sector_apex_above_m / scene.pixel_spacing_m
            beam, depth = np.degrees(np.arctan2(xx - ax, yy - ay)) * 10.0, np.hypot(xx - ax, yy - ay)
        k = np.round(beam).astype(int)
        k -= k.min()
        nearest = np.full(k.max() + 1, np.inf)
        np.minimum.at(nearest, k[needle], depth[needle])
        nearest = np.minimum(nearest, np.minimum(np.r_[np.inf, nearest[:-1]], np.r_[nearest[1:], np.inf]))  # bin edges
        assert shade.any() and np.all(depth[shade] > nearest[k[shade]] - 2.0)  # beyond the needle on its beam (bins ~1 px)
        at_tip = int(round(centre[-1, 1])), int(round(centre[-1, 0]))
        px = 1.0 if probe == "linear" else np.degrees(1.0 / depth[at_tip]) * 10.0  # one px at the tip in beam units
        assert abs(beam[shade].max() - beam[at_tip]) <= 4.0 * px  # up to the tip's beam (its 3 px radius), no further
