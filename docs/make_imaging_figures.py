"""Regenerate the figures of docs/imaging.md.

Run: ``.venv/bin/python docs/make_imaging_figures.py`` (writes
docs/img/imaging_transverse.png, docs/img/imaging_longitudinal.png,
docs/img/imaging_generators.png and docs/img/imaging_realistic.png).
Every image is synthetic with a known truth (:mod:`needlebend.imaging.synthetic`,
:mod:`needlebend.imaging.synthetic_bmode`, :mod:`needlebend.imaging.synthetic_camera`).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.patches as patches
from needlebend.plotting import plt  # selects the Agg backend
import numpy as np

from needlebend.imaging.longitudinal import segment
from needlebend.imaging.synthetic import (
    Boundary,
    Calcification,
    Line,
    LongitudinalScene,
    TransverseScene,
    longitudinal_image,
    transverse_sequence,
)
from needlebend.imaging.synthetic_bmode import BModeScene, Interface, bmode_frame, random_bmode_scene
from needlebend.imaging.synthetic_camera import CameraScene, camera_frame
from needlebend.imaging.transverse import track, track_centroid

IMG = Path(__file__).parent / "img"
H, R = 0.1e-3, 0.635e-3


def transverse():
    n = 40
    t = np.linspace(0, 1, n)
    c = np.column_stack([0.030 + 1.5e-3 * t**1.5, 0.020 + 0.6e-3 * t])
    scene = TransverseScene(
        shape_px=(480, 640),
        needle_contrast_db=20.0,
        boundaries=(Boundary(0.023, 0.02, 14.0),),
        calcifications=(Calcification(0.034, 0.0205, contrast_db=20.0),),
    )
    vis = np.ones(n)
    vis[18:25] = 0.0
    seq = transverse_sequence(scene, c, 0, visible=vis)
    start = c[0] / H - [0, R / H]
    tr = track(seq.frames, H, R, start_px=start)
    sd = track_centroid(seq.frames, H, start_px=start)

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), gridspec_kw={"width_ratios": [1.25, 1, 1.3]})
    ax = axes[0]
    ax.imshow(seq.frames[10], cmap="gray", vmin=0, vmax=255, extent=(0, 64, 48, 0))
    ax.set_title("frame 10 (20 dB needle, boundary, calcification)")
    ax.set_xlabel("x mm")
    ax.set_ylabel("depth mm")
    ax.add_patch(patches.Rectangle((25, 14), 15, 12, fill=False, ec="y", lw=1))
    ax = axes[1]
    j = 10
    ax.imshow(seq.frames[j], cmap="gray", vmin=0, vmax=255, extent=(0, 64, 48, 0))
    c0, r0, c1, r1 = tr.roi_px[j]
    ax.add_patch(patches.Rectangle((c0 * 0.1, r0 * 0.1), (c1 - c0) * 0.1, (r1 - r0) * 0.1, fill=False, ec="y", lw=1, label="ROI (10 radii)"))
    ax.plot(c[j, 0] * 1e3, c[j, 1] * 1e3, "c+", ms=12, mew=2, label="truth (centre)")
    ax.plot(tr.x_m[j] * 1e3, tr.y_m[j] * 1e3, "gx", ms=10, mew=2, label="track (top echo + r)")
    ax.plot(sd.x_m[j] * 1e3, sd.y_m[j] * 1e3, "r.", ms=10, label="centroid (Rossa et al.)")
    ax.set_xlim(25, 40)
    ax.set_ylim(26, 14)
    ax.set_title("zoom: ROI, truth and estimates")
    ax.set_xlabel("x mm")
    ax.legend(loc="lower left", fontsize=7)
    ax = axes[2]
    e_tr = np.hypot(tr.x_m - c[:, 0], tr.y_m - c[:, 1]) * 1e3
    e_sd = np.hypot(sd.x_m - c[:, 0], sd.y_m - c[:, 1]) * 1e3
    ax.axvspan(17.5, 24.5, color="0.85", label="needle absent (dropout)")
    ax.semilogy(np.arange(n), e_sd, "r.-", label="centroid (Rossa et al.)")
    ax.semilogy(np.arange(n), np.where(tr.found, e_tr, np.nan), "g.-", label="track (found frames)")
    ax.plot(np.flatnonzero(~tr.found), np.full((~tr.found).sum(), 0.02), "kv", ms=5, label="marked missing")
    ax.set_xlabel("frame")
    ax.set_ylabel("error, mm")
    ax.set_title("localisation error per frame")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(IMG / "imaging_transverse.png", dpi=110)
    plt.close(fig)


def longitudinal():
    cam = LongitudinalScene(
        entry_px=(60.0, 200.0),
        curvature_per_m=3.0,
        inserted_length_m=0.08,
        lines=(Line(40, 0, 40, 479, 6, 1.0), Line(0, 50, 639, 55, 5, 0.9), Line(0, 300, 639, 300, 6, 1.0)),
        noise=0.05,
    )
    us = LongitudinalScene(
        polarity="bright",
        entry_px=(60.0, 220.0),
        curvature_per_m=-3.0,
        inserted_length_m=0.075,
        lines=(Line(0, 400, 639, 385, 4, 0.9),),
        short_echoes=6,
        contrast_db=18.0,
    )
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    for ax, sc, title in ((axes[0], cam, "camera: dark needle, walls, a parallel rail"), (axes[1], us, "ultrasound: bright needle, boundary, echoes")):
        img, truth = longitudinal_image(sc, 1)
        arc = segment(img, sc.pixel_spacing_m, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m)
        ax.imshow(img, cmap="gray", vmin=0, vmax=255)
        ax.plot(arc.curve_px[:, 0], arc.curve_px[:, 1], "c-", lw=1, label="RANSAC quadratic")
        ax.plot(*truth.tip_px, "y+", ms=16, mew=2, label="true tip")
        ax.plot(*arc.tip_px, "rx", ms=10, mew=2, label=f"arc-length tip ({np.hypot(*(arc.tip_px - truth.tip_px)) * 0.2:.2f} mm off)")
        if arc.intensity_tip_px is not None:
            ax.plot(*arc.intensity_tip_px, "go", mfc="none", ms=10, label=f"intensity tip ({np.hypot(*(arc.intensity_tip_px - truth.tip_px)) * 0.2:.2f} mm off)")
        ax.plot(*arc.entry_px, "ys", mfc="none", ms=8, label="entry")
        ax.set_title(title)
        ax.legend(loc="lower right", fontsize=7)
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(IMG / "imaging_longitudinal.png", dpi=110)
    plt.close(fig)


def generators():
    """Side by side: the same needle with one effect of the realistic generators added at a time."""
    base = dict(annotations=False, reverb_count=0, shadow=1.0, shaft_falloff_db=0.0, tip_fade_db=0.0, blur_growth=0.0,
                tgc_residual_db_per_cm=0.0, entry_depth_m=0.01, heading_deg=18.0, curvature_per_m=3.0, inserted_length_m=0.04)
    panels = [
        ("speckle + needle (20 dB), margin", BModeScene(**base)),
        ("+ text, depth scale, focus mark", BModeScene(**{**base, "annotations": True})),
        ("+ reverberation, shadow, fading shaft/tip", BModeScene(**{**base, "reverb_count": 3, "shadow": 0.35, "shaft_falloff_db": 3.0, "tip_fade_db": 3.0})),
        ("+ TGC, depth blur, 10 dB", BModeScene(**{**base, "tgc_residual_db_per_cm": 1.5, "blur_growth": 1.0, "contrast_db": 10.0})),
        ("+ wall, water, blobs", BModeScene(**{**base, "interfaces": (Interface(0.03),), "water_depth_m": 0.003, "blobs": 5})),
        ("convex probe: sector, JPEG", BModeScene(**{**base, "probe": "convex", "annotations": True, "jpeg_quality": 70, "entry_depth_m": 0.006})),
    ]
    fig, axes = plt.subplots(2, 4, figsize=(16, 6.4))
    for ax, (title, scene) in zip(axes.ravel()[:6], panels):
        img, _ = bmode_frame(scene, 3)
        ax.imshow(img, cmap="gray", vmin=0, vmax=255)
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    cams = [("camera: gel block, holder, robot", CameraScene(jpeg_quality=None, light_gradient=0.0, vignette=0.0)),
            ("+ uneven light, reflection, JPEG 60", CameraScene(light_gradient=0.5, vignette=0.4, reflection=0.7, jpeg_quality=60))]
    for ax, (title, scene) in zip(axes.ravel()[6:], cams):
        img, _ = camera_frame(scene, 3)
        ax.imshow(img, cmap="gray", vmin=0, vmax=255)
        ax.set_title(title, fontsize=9)
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(IMG / "imaging_generators.png", dpi=90)
    plt.close(fig)


def realistic():
    """segment (ridge, default) against the papers' pipeline on realistic frames, with the scan region found."""
    cases = [("linear, 20 dB, wall", dict(interfaces=(Interface(0.03),))),
             ("convex, 10 dB, wall, JPEG", dict(probe="convex", contrast_db=10.0, interfaces=(Interface(0.035, contrast_db=28.0),), jpeg_quality=85))]
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.9))
    for ax, (title, kw) in zip(axes, cases):
        scene = random_bmode_scene(11, **kw)
        img, truth = bmode_frame(scene, 11)
        ridge = segment(img, scene.pixel_spacing_m)
        ax.imshow(img, cmap="gray", vmin=0, vmax=255)
        m = ridge.region.mask
        ax.contour(m, levels=[0.5], colors="tab:olive", linewidths=0.8)
        ax.plot(truth.centreline_px[:, 0], truth.centreline_px[:, 1], "y-", lw=3, alpha=0.5, label="true needle")
        ax.plot(ridge.curve_px[:, 0], ridge.curve_px[:, 1], "c-", lw=1.2, label=f"segment (ridge), confidence {ridge.confidence:.2f}")
        ax.plot(*ridge.tip_px, "rx", ms=10, mew=2, label=f"tip ({np.hypot(*(ridge.tip_px - truth.tip_px)):.1f} px off)")
        try:
            paper = segment(img, scene.pixel_spacing_m, method="paper")
            ax.plot(paper.curve_px[:, 0], paper.curve_px[:, 1], "m--", lw=1.2, label="papers' pipeline (method='paper')")
        except ValueError:
            pass
        ax.set_title(f"{title}; olive: scan region found ({ridge.region.kind})", fontsize=9)
        ax.legend(loc="lower right", fontsize=7)
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(IMG / "imaging_realistic.png", dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    IMG.mkdir(exist_ok=True)
    transverse()
    longitudinal()
    generators()
    realistic()
    print("wrote", *(IMG / f"imaging_{n}.png" for n in ("transverse", "longitudinal", "generators", "realistic")))
