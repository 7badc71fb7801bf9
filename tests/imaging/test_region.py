"""Scan-region detection and ROI rules: the region of real-looking frames, one-line errors naming ROI and image."""

from __future__ import annotations

import numpy as np
import pytest

from needlebend.imaging.longitudinal import segment
from needlebend.imaging.region import (
    MIN_ROI_PX,
    check_roi,
    check_tracking_window,
    find_scan_region,
    region_from_roi,
)
from needlebend.imaging.synthetic import LongitudinalScene, longitudinal_image
from needlebend.imaging.synthetic_bmode import BModeScene, Interface, bmode_frame, random_bmode_scene


def iou(a, b) -> float:
    return float((a & b).sum() / (a | b).sum())


@pytest.mark.parametrize(
    "probe, kind, kw",
    [
        ("linear", "rectangle", {}),
        ("linear", "rectangle", {"margin_grey": 0.08, "jpeg_quality": 70, "water_depth_m": 0.004}),
        ("convex", "sector", {}),
        ("convex", "sector", {"margin_grey": 0.05, "jpeg_quality": 80, "blobs": 5}),
    ],
)
def test_detects_rectangle_and_sector_with_text_and_markers(probe, kind, kw):
    scene = random_bmode_scene(3, probe=probe, interfaces=(Interface(0.03),), **kw)
    img, truth = bmode_frame(scene, 3)
    region = find_scan_region(img)
    assert region.kind == kind
    assert iou(region.mask, truth.region_mask) > (0.97 if kind == "rectangle" else 0.95)
    # the burnt-in text, depth scale and focus marker lie outside the region found
    assert not region.mask[:14, :].any()
    assert not region.mask[-14:, :].any()


def test_no_margin_is_the_whole_image():
    img, _ = longitudinal_image(LongitudinalScene(), 0)  # a camera frame: no margin
    region = find_scan_region(img)
    assert region.kind == "image" and region.mask.all()


def test_no_scan_region_says_so_and_suggests_roi():
    img = np.zeros((200, 300), dtype=np.uint8)
    img[5:15, 5:60] = 255  # only text on black
    with pytest.raises(ValueError, match=r"no scan region found in the 300x200 px image.*give roi=") as exc:
        find_scan_region(img)
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="no scan region found"):
        segment(img, 0.2e-3)


@pytest.mark.parametrize(
    "roi, match",
    [
        ((0, 0, 400, 100), r"roi \(0, 0, 400, 100\) is outside the 300x200 px image"),
        ((-1, 0, 100, 100), "is outside the 300x200 px image"),
        ((50, 50, 50, 120), r"roi \(50, 50, 50, 120\) is empty"),
        ((50, 120, 90, 60), "is empty"),
        ((10, 10, 10 + MIN_ROI_PX - 1, 100), r"under 5 px on a side \(in the 300x200 px image\)"),
        ((1, 2, 3), "four finite numbers"),
        ((0, 0, float("nan"), 10), "four finite numbers"),
        ("abc", "roi must be"),
    ],
)
def test_bad_roi_names_the_roi_and_the_image(roi, match):
    with pytest.raises(ValueError, match=match) as exc:
        check_roi(roi, (200, 300))
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match=match):
        segment(np.random.default_rng(0).random((200, 300)), 0.2e-3, roi=roi)


def test_roi_is_applied_before_filtering():
    """A bright line outside the ROI does not exist for the segmentation; coordinates stay the full image's."""
    scene = random_bmode_scene(5)
    img, truth = bmode_frame(scene, 5)
    x0, y0, x1, y1 = 60, 30, 610, 470
    seg = segment(img, scene.pixel_spacing_m, roi=(x0, y0, x1, y1))
    assert seg.region.kind == "roi"
    sub = segment(np.ascontiguousarray(img[y0:y1, x0:x1]), scene.pixel_spacing_m)
    np.testing.assert_allclose(seg.tip_px, sub.tip_px + (x0, y0), atol=1e-6)
    np.testing.assert_allclose(seg.curve_px, sub.curve_px + (x0, y0), atol=1e-6)
    # the coefficients are those of the full image: p(u) through the curve points
    c = seg.coefficients
    u, v = seg.curve_px[:, 0], seg.curve_px[:, 1]
    np.testing.assert_allclose(c[0] + c[1] * u + c[2] * u * u, v, atol=1e-6)


def test_region_from_roi_and_distance():
    r = region_from_roi((10, 20, 60, 50), (80, 100))
    assert r.mask.sum() == 50 * 30 and r.kind == "roi"
    d = r.distance_to_border()
    assert d[20, 10] == 1 and d[35, 35] == 15 and d[0, 0] == 0


def test_tracking_window_rule_lives_in_the_library():
    with pytest.raises(ValueError, match=r"tracking window \(10 needle radii\) is 1.0 px, under 5 px"):
        check_tracking_window(0.01e-3, 0.1e-3, (160, 200))
    with pytest.raises(ValueError, match="is larger than the 200x160 px image"):
        check_tracking_window(3e-3, 0.1e-3, (160, 200))
    assert check_tracking_window(0.635e-3, 0.1e-3, (160, 200)) == (65, 65)


def test_detection_is_unaffected_by_the_needle_and_walls():
    base = BModeScene(interfaces=(Interface(0.01, contrast_db=30), Interface(0.045)), needle=False)
    a = find_scan_region(bmode_frame(base, 1)[0])
    b = find_scan_region(bmode_frame(BModeScene(interfaces=base.interfaces), 1)[0])
    assert a.bbox_px == b.bbox_px


def test_scan_region_none_searches_the_whole_image():
    # a frame without a margin: detection and "none" both search all of it, and find the same needle
    img, truth = longitudinal_image(LongitudinalScene(polarity="bright", contrast_db=24.0), 0)
    none = segment(img, 0.2e-3, polarity="bright", scan_region="none")
    auto = segment(img, 0.2e-3, polarity="bright")
    assert none.region.kind == "image" and none.region.mask.all()
    np.testing.assert_allclose(none.tip_px, auto.tip_px)
    assert np.hypot(*(none.tip_px - truth.tip_px)) < 15
