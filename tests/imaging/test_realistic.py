"""Segmentation on realistic B-mode frames (scan region, walls, reverberation, shadow, text) and "no needle".

Frames from :mod:`needlebend.imaging.synthetic_bmode`; the targets of issue 11
(curve within 3 px of the true centre line, tip within 15 px) on small sets
here, the full sets in benchmarks/imaging.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from needlebend.imaging.longitudinal import NoNeedle, segment
from needlebend.imaging.segment_ridge import MIN_EVIDENCE
from needlebend.imaging.synthetic_bmode import BModeScene, Interface, bmode_frame, random_bmode_scene

WALL = (Interface(0.03, contrast_db=26.0),)


def errors(seg, truth) -> tuple[float, float]:
    """(median distance of the fitted curve to the true centre line, tip distance), px."""
    d, _ = cKDTree(truth.centreline_px).query(seg.curve_px)
    return float(np.median(d)), float(np.hypot(*(seg.tip_px - truth.tip_px)))


def run(seeds, entry=False, **kw):
    out = []
    for s in seeds:
        scene = random_bmode_scene(s, **kw)
        img, truth = bmode_frame(scene, s)
        try:
            seg = segment(img, scene.pixel_spacing_m, entry_px=tuple(truth.entry_px) if entry else None)
        except NoNeedle:
            out.append((math.inf, math.inf))
            continue
        out.append(errors(seg, truth))
    return np.array(out)


@pytest.mark.parametrize(
    "label, kw",
    [
        ("20 dB", dict(contrast_db=20.0)),
        ("10 dB", dict(contrast_db=10.0)),
        ("20 dB sector, wall longer than the needle", dict(probe="convex", interfaces=WALL)),
        ("10 dB wall, blobs, water, JPEG", dict(contrast_db=10.0, interfaces=WALL, blobs=4, water_depth_m=0.003, jpeg_quality=85)),
    ],
)
def test_needle_entering_at_the_border_is_found(label, kw):
    """The curve nearly always; the tip in most frames (a tip just above a wall may run on to it: benchmarks/imaging.py)."""
    res = run(range(100, 108), **kw)
    assert np.mean(res[:, 0] <= 3.0) >= 7 / 8, (label, res)
    assert np.mean(res[:, 1] <= 15.0) >= (5 / 8 if "wall" in label else 6 / 8), (label, res)


def test_given_entry_at_the_border():
    res = run(range(200, 206), entry=True, interfaces=WALL, contrast_db=10.0)
    assert np.mean(res[:, 0] <= 3.0) >= 5 / 6 and np.mean(res[:, 1] <= 15.0) >= 5 / 6, res


def test_paper_baseline_takes_the_border_or_the_wall():
    """Why the ridge method is the default: on these frames the papers' Sobel pipeline fits something else."""
    wrong = 0
    for s in range(300, 304):
        scene = random_bmode_scene(s, interfaces=WALL)
        img, truth = bmode_frame(scene, s)
        try:
            seg = segment(img, scene.pixel_spacing_m, method="paper")
            wrong += errors(seg, truth)[0] > 10.0
        except ValueError:
            wrong += 1
        ridge = segment(img, scene.pixel_spacing_m)
        assert errors(ridge, truth)[0] <= 3.0
    assert wrong >= 3


@pytest.mark.parametrize("probe", ["linear", "convex"])
def test_no_needle_is_said_so_in_95_percent(probe):
    """Frames with walls, blobs, reverberation, text and margins but no needle: 'no needle', not a wall or a border."""
    said = 0
    n = 20
    for s in range(n):
        kw = dict(needle=False, probe=probe, interfaces=WALL if s % 2 else (Interface(0.012, contrast_db=30.0),),
                  blobs=s % 5, water_depth_m=0.002 * (s % 3), jpeg_quality=80 if s % 4 == 0 else None)
        scene = random_bmode_scene(s, **kw)
        img, _ = bmode_frame(scene, s)
        try:
            segment(img, scene.pixel_spacing_m)
        except NoNeedle as exc:
            said += 1
            assert str(exc).startswith("no needle found:") and "\n" not in str(exc)
    assert said >= 0.95 * n


def test_confidence_is_in_range_and_falls_with_contrast():
    conf = {}
    for db in (20.0, 8.0):
        vals = []
        for s in range(400, 404):
            scene = random_bmode_scene(s, contrast_db=db)
            img, _ = bmode_frame(scene, s)
            try:
                seg = segment(img, scene.pixel_spacing_m)
            except NoNeedle:
                vals.append(0.0)
                continue
            assert 0.0 < seg.confidence <= 1.0 and seg.snr >= MIN_EVIDENCE
            vals.append(seg.confidence)
        conf[db] = np.mean(vals)
    assert conf[8.0] < conf[20.0]


def test_arc_length_tip_from_the_border_entry():
    scene = random_bmode_scene(7, interfaces=WALL)
    img, truth = bmode_frame(scene, 7)
    seg = segment(img, scene.pixel_spacing_m, entry_px=tuple(truth.entry_px), inserted_length_m=scene.inserted_length_m)
    assert seg.method == "arc-length"
    assert np.hypot(*(seg.tip_px - truth.tip_px)) <= 6.0


def test_mirrored_frame_needle_from_the_right():
    scene = random_bmode_scene(9)
    img, truth = bmode_frame(scene, 9)
    flipped = np.ascontiguousarray(img[:, ::-1])
    seg = segment(flipped, scene.pixel_spacing_m)
    cols = img.shape[1]
    tip = np.array([cols - 1 - truth.tip_px[0], truth.tip_px[1]])
    assert np.hypot(*(seg.tip_px - tip)) <= 15.0
    assert seg.entry_px[0] > seg.tip_px[0]


# ---------------------------------------------------------------- the generator
def test_generator_truth_is_exact():
    scene = BModeScene(curvature_per_m=5.0, inserted_length_m=0.03)
    _, truth = bmode_frame(scene, 0)
    length = np.sum(np.hypot(*np.diff(truth.centreline_px, axis=0).T)) * scene.pixel_spacing_m
    assert length == pytest.approx(0.03, rel=1e-6)
    assert truth.entry_px[0] == scene.region_px[0]  # on the scan region's left edge


def test_speckle_is_fully_developed():
    """Log-compressed Rayleigh speckle: grey SD = 5.57 dB / dynamic range (the SD of 20 log10 of a Rayleigh variable)."""
    scene = BModeScene(tgc_residual_db_per_cm=0.0, needle=False, annotations=False, noise_floor_db=-80.0, blur_growth=0.0)
    img, truth = bmode_frame(scene, 0)
    patch = img[80:400, 120:560].astype(float)
    expected = (20.0 / math.log(10.0)) * math.pi / math.sqrt(24.0) / scene.dynamic_range_db * 255.0  # 5.57 dB
    assert patch.std() == pytest.approx(expected, rel=0.08)
    # correlated over the resolution cell: neighbouring pixels along the rows correlate, 10 cells away they do not
    a = patch - patch.mean()
    r1 = np.mean(a[:, :-1] * a[:, 1:]) / a.var()
    r10 = np.mean(a[:, :-25] * a[:, 25:]) / a.var()
    assert r1 > 0.5 and abs(r10) < 0.1


def test_effects_have_their_parameters():
    base = BModeScene(annotations=False)
    img, truth = bmode_frame(base, 1)
    assert np.all(img[~truth.region_mask] == 0)  # margin
    grey = bmode_frame(BModeScene(annotations=False, margin_grey=0.1), 1)[0]
    assert np.all(grey[~truth.region_mask] == round(0.1 * 255))
    text = bmode_frame(BModeScene(), 1)[0]
    assert np.any(text[~truth.region_mask] > 200)  # burnt-in text and marks
    np.testing.assert_array_equal(text[truth.region_mask], img[truth.region_mask])
    # the shadow darkens the tissue below the needle
    c = truth.centreline_px[len(truth.centreline_px) // 2]
    below = img[int(c[1]) + 40 : int(c[1]) + 80, int(c[0]) - 10 : int(c[0]) + 10].mean()
    no_shadow = bmode_frame(BModeScene(annotations=False, shadow=1.0), 1)[0]
    assert below < no_shadow[int(c[1]) + 40 : int(c[1]) + 80, int(c[0]) - 10 : int(c[0]) + 10].mean() - 10
    # TGC: deeper is darker
    tgc = bmode_frame(BModeScene(annotations=False, needle=False, tgc_residual_db_per_cm=3.0), 2)[0]
    assert tgc[60:120, 100:560].mean() > tgc[380:440, 100:560].mean() + 20
    # JPEG changes pixels, not the truth
    jp = bmode_frame(BModeScene(annotations=False, jpeg_quality=50), 1)[0]
    assert 0 < np.mean(jp != img) and np.abs(jp.astype(int) - img).mean() < 20
    # the needle's brightness falls along the shaft
    k = len(truth.centreline_px)
    near, far = truth.centreline_px[k // 10], truth.centreline_px[int(k * 0.85)]
    assert img[int(near[1]), int(near[0])] > img[int(far[1]), int(far[0])]


def test_scene_checks():
    with pytest.raises(ValueError, match="probe must be one of linear, convex"):
        BModeScene(probe="phased")
    with pytest.raises(ValueError, match="region_px must be"):
        BModeScene(region_px=(0, 0, 10, 10))
    with pytest.raises(ValueError, match="the needle leaves the scan region"):
        bmode_frame(BModeScene(inserted_length_m=0.2), 0)


# ---------------------------------------------------------------- camera frames
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_camera_frame_needle_in_gel_with_holder_and_jpeg(seed):
    from needlebend.imaging.synthetic_camera import CameraScene, camera_frame

    rng = np.random.default_rng(seed)
    scene = CameraScene(entry_depth_m=float(rng.uniform(0.02, 0.05)), heading_deg=float(rng.uniform(-5, 5)),
                        curvature_per_m=float(rng.uniform(-4, 4)), inserted_length_m=float(rng.uniform(0.04, 0.07)),
                        light_angle_deg=float(rng.uniform(0, 180)))
    img, truth = camera_frame(scene, seed)
    assert truth.entry_px[0] == scene.gel_px[0]
    seg = segment(img, scene.pixel_spacing_m, entry_px=tuple(truth.entry_px), inserted_length_m=scene.inserted_length_m)
    assert seg.polarity == "dark"
    curve, tip = errors(seg, truth)
    assert curve <= 1.0 and tip <= 3.0


def test_camera_effects_have_their_parameters():
    from needlebend.imaging.synthetic_camera import CameraScene, camera_frame

    plain = CameraScene(light_gradient=0.0, vignette=0.0, noise=0.0, jpeg_quality=None, blur_px=0.0, reflection=0.0, robot=False)
    img, truth = camera_frame(plain, 0)
    x0, y0, x1, y1 = plain.gel_px
    assert img[y0 + 20, x0 + 20] == round(plain.gel_grey * 255) and img[5, 5] == round(plain.background_grey * 255)
    c = np.round(truth.centreline_px[len(truth.centreline_px) // 2]).astype(int)
    assert img[c[1], c[0]] == round(plain.needle_grey * 255)
    lit = camera_frame(CameraScene(light_gradient=0.6, light_angle_deg=0.0, vignette=0.0, noise=0.0, jpeg_quality=None), 0)[0]
    assert int(lit[y0 + 30, x1 - 30]) > int(lit[y0 + 30, x0 + 30]) + 30
    shiny = camera_frame(CameraScene(reflection=0.8, noise=0.0, jpeg_quality=None, blur_px=0.0), 0)[0]
    assert shiny[c[1] - 2 : c[1] + 1, c[0]].max() > img[c[1] - 2 : c[1] + 1, c[0]].max()
