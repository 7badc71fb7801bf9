"""Pixel overlays (library): colours where the results are, the frame elsewhere, never outside the image."""

from __future__ import annotations

import numpy as np

from needlebend.imaging.longitudinal import segment
from needlebend.imaging.overlays import CURVE, ENTRY, FOUND, REGION, TIP, draw_cross, segmentation_overlay, to_rgb, track_overlay
from needlebend.imaging.synthetic_bmode import bmode_frame, random_bmode_scene
from needlebend.imaging.transverse import track


def test_segmentation_overlay_marks_curve_tip_entry_and_region():
    scene = random_bmode_scene(2)
    img, _ = bmode_frame(scene, 2)
    seg = segment(img, scene.pixel_spacing_m)
    out = segmentation_overlay(img, seg)
    assert out.shape == img.shape + (3,) and out.dtype == np.uint8
    for colour in (CURVE, TIP, ENTRY, REGION):
        assert np.any(np.all(out == colour, axis=-1)), colour
    x, y = np.round(seg.tip_px).astype(int)
    assert tuple(out[y, x]) == TIP
    untouched = np.all(out == img[..., None], axis=-1)
    assert untouched.mean() > 0.95


def test_track_overlay_and_cross_clipping():
    frames = np.random.default_rng(0).integers(0, 40, (2, 120, 160), dtype=np.uint8)
    frames[:, 60:64, 78:84] = 250
    res = track(frames, 1e-4, 0.635e-3, start_px=(80, 61))
    out = track_overlay(frames[0], res, 0, 6.35)
    assert np.any(np.all(out == FOUND, axis=-1))
    img = to_rgb(np.zeros((10, 10)))
    draw_cross(img, -3, 5, 4, (1, 2, 3))  # partly outside: clipped, no error
    assert np.all(img[5, :2] == (1, 2, 3)) and img[:, 5].sum() == 0
