"""Benchmark of needle localisation in images, against the papers' plain methods.

Accuracy on the synthetic generators (known truth) across noise levels, and
speed, each with a naive baseline in the same run:

* transverse -- :func:`needlebend.imaging.transverse.track` against
  :func:`~needlebend.imaging.transverse.track_centroid` (the paper's ROI + stretch +
  threshold + centroid). 640 x 480 frames at 0.1 mm with a bright boundary, a
  calcification as bright as the needle and dropout frames; the noise level
  is the needle-to-speckle contrast (20 dB is the "realistic" level).
  A present frame counts as *lost* when the needle is not found or the error
  exceeds 1 mm; the paper never says "missing", so only the error counts for it.
* longitudinal -- :func:`needlebend.imaging.longitudinal.segment` with
  ``method="paper"`` (the papers' candidates, sequential RANSAC with the
  distractor rules) against the papers' single RANSAC on the same candidate
  points (no distractor rules), both
  taking the tip by arc length from the given entry. 640 x 480 images at
  0.2 mm with container walls / a bright boundary and short echoes; the noise
  level is the camera noise SD or the ultrasound contrast. A *failure* is an
  error or a tip more than 2 mm off.

* realistic longitudinal B-mode -- :func:`~needlebend.imaging.longitudinal.segment`
  (ridge evidence in the detected scan region, the default) against the
  papers' pipeline (``method="paper"``) on frames of
  :mod:`needlebend.imaging.synthetic_bmode` (640 x 480 at 0.12 mm, margin and
  burnt-in text, reverberation, shadow, TGC, depth blur, the needle entering
  at the scan region's edge, fading tip), in five scenes: 20 and 10 dB
  needle contrast, a sector (convex probe) with a wall brighter and longer
  than the needle, and 10 dB with a wall, blobs, water and JPEG. Issue 11's
  targets: the fitted curve within 3 px of the true centre line (median
  distance) in >= 95 % of frames and the tip within 15 px in >= 90 %. Also:
  how often each says "no needle" on the same scenes without one (ridge:
  NoNeedle; paper: any error), and the speed with ``polarity="auto"``
  (target <= 20 ms per 640 x 480 frame), with the paper pipeline timed in
  the same run as the baseline.

* camera frames of ``needlebend simulate --images`` -- :func:`~needlebend.imaging.longitudinal.segment`
  on the 70 dark 96 x 760 px camera frames of one simulated gelatin insertion,
  with the measurement's own options (entry, inserted length, dark polarity,
  the whole frame as ROI; :mod:`_camera_frames`): the median CPU time per
  frame, with the numpy expressions and with the compiled kernels; with
  ``--reference SRC`` the same frames are timed in a subprocess on another
  checkout's ``src`` (e.g. main before a change), alternating with this one,
  as the baseline of the same run.

* transverse frames of ``needlebend simulate --images`` -- :func:`~needlebend.imaging.transverse.track`
  on 120 transverse 128 x 192 px frames of the simulator's view (gelatin and
  biological scene, the needle moving 3 mm), called as the measurement calls
  it: the median CPU time per frame, with the numpy expressions and with the
  compiled loops of :mod:`needlebend.imaging.echo_kernel`; ``--reference SRC``
  times the same frames on another checkout's ``src`` in a subprocess,
  alternating with this one.

Run: ``.venv/bin/python benchmarks/imaging.py [--quick] [--section realistic|segment-speed|camera-speed|track-speed] [--reference SRC]``.
Medians over repeats; the figures depend on the machine (printed first).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from scipy.signal import wiener
from skimage.filters import sobel
from skimage.measure import ransac

from needlebend.imaging.longitudinal import QuadraticModel, SegmentSettings, arc_length_tip, candidate_points, enhance, segment
from needlebend.imaging.synthetic import (
    Boundary,
    Calcification,
    Line,
    LongitudinalScene,
    TransverseScene,
    longitudinal_image,
    transverse_sequence,
)
from needlebend.imaging.synthetic_bmode import Interface, bmode_frame, random_bmode_scene
from needlebend.imaging.transverse import Tracker, track, track_centroid

from _bench import cpu_median_time, machine, median_time  # noqa: E402 (benchmarks/ is on sys.path)

H_US, R = 0.1e-3, 0.635e-3
LOST_MM = 1.0
FAIL_MM = 2.0






def pct(a, q) -> float:
    return float(np.percentile(a, q)) if len(a) else float("nan")


# ---------------------------------------------------------------- transverse
def transverse_case(contrast_db: float, seed: int, n: int, shape):
    rng = np.random.default_rng(seed)
    rows, cols = shape
    x0, y0 = cols * H_US * rng.uniform(0.35, 0.6), rows * H_US * rng.uniform(0.3, 0.5)
    t = np.linspace(0, 1, n)
    centres = np.column_stack([x0 + 1.5e-3 * t**1.5, y0 + 0.6e-3 * t])
    side = rng.choice([-1.0, 1.0])
    scene = TransverseScene(
        shape_px=shape,
        needle_contrast_db=contrast_db,
        boundaries=(Boundary(y0 + 3e-3, 0.02, 14.0),),
        calcifications=(Calcification(x0 + side * 4e-3, y0 + 0.5e-3, contrast_db=contrast_db),),
    )
    vis = np.ones(n)
    a = n // 2
    vis[a : a + max(2, n // 8)] = 0.0
    return transverse_sequence(scene, centres, rng, visible=vis), centres, vis


def transverse_accuracy(levels, seeds, n, shape):
    rows = []
    for db in levels:
        errs = {"robust": [], "seed": []}
        lost = {"robust": 0, "seed": 0}
        present = 0
        false_found = 0
        absent = 0
        for s in seeds:
            seq, c, vis = transverse_case(db, s, n, shape)
            start = c[0] / H_US - [0.0, R / H_US]
            res = {"robust": track(seq.frames, H_US, R, start_px=start), "seed": track_centroid(seq.frames, H_US, start_px=start)}
            on = vis > 0
            present += int(on.sum())
            absent += int((~on).sum())
            for k, tr in res.items():
                e = np.hypot(tr.x_m - c[:, 0], tr.y_m - c[:, 1]) * 1e3
                ok = on & tr.found & (e <= LOST_MM)
                errs[k].extend(e[on & tr.found & np.isfinite(e)].tolist())
                lost[k] += int(on.sum() - ok.sum())
            false_found += int((res["robust"].found & ~on).sum())
        rows.append(
            (
                db,
                np.median(errs["robust"]),
                pct(errs["robust"], 95),
                lost["robust"] / present,
                false_found / max(absent, 1),
                np.median(errs["seed"]),
                pct(errs["seed"], 95),
                lost["seed"] / present,
            )
        )
    return rows


def transverse_speed(repeat: int):
    seq, c, _ = transverse_case(20.0, 99, 30, (480, 640))
    start = c[0] / H_US - [0.0, R / H_US]
    n = seq.frames.shape[0]
    t_robust = median_time(lambda: track(seq.frames, H_US, R, start_px=start), repeat) / n
    t_centroid = median_time(lambda: track_centroid(seq.frames, H_US, start_px=start), repeat) / n
    per_frame = []  # the streaming tracker, one update per frame (what the live service calls)
    for _ in range(repeat):
        tracker = Tracker(H_US, R, start_px=start)
        for f in seq.frames:
            t0 = time.perf_counter()
            tracker.update(f)
            per_frame.append(time.perf_counter() - t0)
    return t_robust * 1e3, t_centroid * 1e3, float(np.median(per_frame)) * 1e3


# ---------------------------------------------------------------- longitudinal
def longitudinal_scene(polarity: str, level: float, seed: int) -> LongitudinalScene:
    rng = np.random.default_rng(seed)
    common = dict(
        shape_px=(480, 640),
        pixel_spacing_m=0.2e-3,
        polarity=polarity,
        entry_px=(60.0, float(rng.uniform(170, 260))),
        heading_deg=float(rng.uniform(-4, 4)),
        curvature_per_m=float(rng.uniform(-4, 4)),
        inserted_length_m=float(rng.uniform(0.06, 0.09)),
    )
    if polarity == "dark":
        walls = (Line(40, 0, 40, 479, 6, 1.0), Line(0, 50, 639, 55, 5, 0.9), Line(0, 440, 639, 430, 5, 0.9))
        return LongitudinalScene(**common, noise=level, lines=walls)
    return LongitudinalScene(**common, contrast_db=level, lines=(Line(0, 400, 639, 385, 4, 0.9),), short_echoes=6)


def naive_segment(img, h, entry_px, length_m, polarity):
    """The papers' pipeline with one plain RANSAC on all candidate points and no distractor rules."""
    st = SegmentSettings()
    x = enhance(img)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = wiener(x, st.wiener_size)
    work = 1.0 - f if polarity == "dark" else f
    u, v, _, _ = candidate_points(work, sobel(f), st.needle_radius_m / h, st.max_width_m / h, st.edge_percentile, st.min_extent_m / h)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model, _ = ransac((u, v), QuadraticModel, min_samples=3, residual_threshold=st.residual_px, max_trials=st.max_trials, rng=0)
    ut = arc_length_tip(model, entry_px[0], 1.0, length_m / h, img.shape[1])
    return np.array([ut, float(model(ut))])


def longitudinal_accuracy(levels_by_polarity, seeds):
    rows = []
    for polarity, levels in levels_by_polarity.items():
        for level in levels:
            err = {"arc": [], "int": [], "naive": []}
            fail = {"arc": 0, "int": 0, "naive": 0}
            for s in seeds:
                sc = longitudinal_scene(polarity, level, s)
                img, truth = longitudinal_image(sc, s)
                h = sc.pixel_spacing_m
                for key in err:
                    try:
                        if key == "arc":
                            tip = segment(img, h, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m, polarity=polarity, method="paper").tip_px
                        elif key == "int":
                            tip = segment(img, h, entry_px=sc.entry_px, polarity=polarity, method="paper").tip_px
                        else:
                            tip = naive_segment(img, h, sc.entry_px, sc.inserted_length_m, polarity)
                    except ValueError:
                        fail[key] += 1
                        continue
                    e = float(np.hypot(*(tip - truth.tip_px))) * h * 1e3
                    if e > FAIL_MM:
                        fail[key] += 1
                    else:
                        err[key].append(e)
            n = len(seeds)
            rows.append(
                (polarity, level)
                + tuple(v for key in ("arc", "int", "naive") for v in (np.median(err[key]) if err[key] else float("nan"), pct(err[key], 95), fail[key] / n))
            )
    return rows


def longitudinal_speed(repeat: int):
    out = {}
    for polarity, level in (("dark", 0.05), ("bright", 18.0)):
        sc = longitudinal_scene(polarity, level, 123)
        img, _ = longitudinal_image(sc, 123)
        h = sc.pixel_spacing_m
        out[polarity] = (
            median_time(lambda: segment(img, h, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m, polarity=polarity,
                                        method="paper"), repeat) * 1e3,
            median_time(lambda: segment(img, h, entry_px=sc.entry_px, inserted_length_m=sc.inserted_length_m, method="paper"), repeat) * 1e3,
            median_time(lambda: naive_segment(img, h, sc.entry_px, sc.inserted_length_m, polarity), repeat) * 1e3,
        )
    return out


# ---------------------------------------------------------------- realistic B-mode
WALL = (Interface(0.03, contrast_db=26.0),)
REALISTIC_SCENES = (
    ("20 dB", dict(contrast_db=20.0)),
    ("10 dB", dict(contrast_db=10.0)),
    ("20 dB sector + wall", dict(probe="convex", interfaces=WALL)),
    ("10 dB sector + wall", dict(probe="convex", interfaces=WALL, contrast_db=10.0)),
    ("10 dB wall+blobs+water+JPEG", dict(contrast_db=10.0, interfaces=WALL, blobs=4, water_depth_m=0.003, jpeg_quality=85)),
)


def _curve_tip_errors(seg, truth):
    from scipy.spatial import cKDTree

    d, _ = cKDTree(truth.centreline_px).query(seg.curve_px)
    return float(np.median(d)), float(np.hypot(*(seg.tip_px - truth.tip_px)))


def realistic_accuracy(n: int, seed0: int = 1000):
    """Rows (scene, ridge curve<=3, tip<=15, ridge+entry curve, tip, paper curve, tip, ridge no-needle, paper no-needle)."""
    rows = []
    for label, kw in REALISTIC_SCENES:
        hits = {k: [] for k in ("ridge", "entry", "paper")}
        said = {"ridge": 0, "paper": 0}
        for k in range(n):
            s = seed0 + k
            scene = random_bmode_scene(s, **kw)
            img, truth = bmode_frame(scene, s)
            for key, opts in (("ridge", {}), ("entry", {"entry_px": tuple(truth.entry_px)}), ("paper", {"method": "paper"})):
                try:
                    hits[key].append(_curve_tip_errors(segment(img, scene.pixel_spacing_m, **opts), truth))
                except ValueError:
                    hits[key].append((np.inf, np.inf))
            empty, _ = bmode_frame(random_bmode_scene(s, needle=False, **kw), s)
            for key, opts in (("ridge", {}), ("paper", {"method": "paper"})):
                try:
                    segment(empty, scene.pixel_spacing_m, **opts)
                except ValueError:
                    said[key] += 1
        row = [label]
        for key in ("ridge", "entry", "paper"):
            e = np.array(hits[key])
            row += [float(np.mean(e[:, 0] <= 3.0)), float(np.mean(e[:, 1] <= 15.0))]
        rows.append(row + [said["ridge"] / n, said["paper"] / n])
    return rows


def realistic_speed(repeat: int) -> dict:
    """Median ms per 640 x 480 realistic frame, polarity auto, wall and CPU: {name: (wall, cpu)}.

    ``ridge`` is segment as one call runs it (the numpy expressions),
    ``ridge compiled`` as a stream of frames runs it once the compiled
    kernels pay (:mod:`needlebend.imaging.segment_kernel`; the same
    results), ``paper`` the papers' pipeline, the baseline of the same run.
    CPU time (this process) beside wall time: on a shared machine the wall
    time counts the other processes too.
    """
    from needlebend.imaging.segment_kernel import forced

    scene = random_bmode_scene(7, interfaces=WALL)
    img, _ = bmode_frame(scene, 7)
    h = scene.pixel_spacing_m
    runs = {
        "ridge": (False, lambda: segment(img, h, polarity="auto")),
        "ridge compiled": (True, lambda: segment(img, h, polarity="auto")),
        "paper": (False, lambda: segment(img, h, polarity="auto", method="paper")),
    }
    out = {}
    for name, (kernels, fn) in runs.items():
        with forced(kernels):
            fn()  # warm: the compiled kernels' first call loads them
            out[name] = (median_time(fn, repeat) * 1e3, cpu_median_time(fn, repeat) * 1e3)
    return out


def print_segment_speed(repeat: int) -> None:
    t = realistic_speed(repeat)
    print(f"Realistic speed, 640x480, polarity auto (median of {repeat}; target <= 20 ms), ms per frame wall / CPU:")
    print(f"  segment (ridge), one call (numpy):              {t['ridge'][0]:6.1f} / {t['ridge'][1]:6.1f}")
    print(f"  segment (ridge), a stream (compiled kernels):   {t['ridge compiled'][0]:6.1f} / {t['ridge compiled'][1]:6.1f}")
    print(f"  papers' pipeline (method='paper'), baseline:    {t['paper'][0]:6.1f} / {t['paper'][1]:6.1f}")


def camera_speed(frames: list, repeat: int) -> dict:
    """Median CPU ms per camera frame over ``frames`` (image, spacing, options), median of ``repeat`` passes:
    {"numpy": ms, "compiled": ms} (the compiled kernels' first call is made before the timing)."""
    from needlebend.imaging.segment_kernel import forced

    def one_pass() -> float:
        times = []
        for img, h, options in frames:
            t0 = time.process_time()
            try:
                segment(img, h, **options)
            except ValueError:  # no needle (the shortest insertions): timed as well
                pass
            times.append(time.process_time() - t0)
        return float(np.median(times))

    out = {}
    for name, kernels in (("numpy", False), ("compiled", True)):
        with forced(kernels):
            one_pass()  # warm
            out[name] = float(np.median([one_pass() for _ in range(repeat)])) * 1e3
    return out


def _camera_speed_child(frames_file: str, repeat: int) -> None:
    """The subprocess of --reference: time the pickled frames on the checkout on PYTHONPATH, print JSON."""
    import json
    import pickle

    with open(frames_file, "rb") as fh:
        frames = pickle.load(fh)
    print(json.dumps(camera_speed(frames, repeat)))


def print_camera_speed(repeat: int, reference: str | None) -> None:
    import json
    import os
    import pickle
    import subprocess
    import sys
    import tempfile

    from _camera_frames import camera_frames

    frames = camera_frames(1)
    runs = {"this checkout": []}
    if reference:
        runs["reference"] = []
    with tempfile.TemporaryDirectory() as tmp:
        frames_file = os.path.join(tmp, "frames.pkl")
        with open(frames_file, "wb") as fh:
            pickle.dump(frames, fh)
        for _ in range(3 if reference else 1):  # alternating, so that a change of load hits both
            runs["this checkout"].append(camera_speed(frames, repeat))
            if reference:
                env = {**os.environ, "PYTHONPATH": os.path.abspath(reference) + os.pathsep + os.path.dirname(__file__)}
                out = subprocess.run([sys.executable, os.path.abspath(__file__), "--camera-child", frames_file, str(repeat)],
                                     env=env, check=True, capture_output=True, text=True).stdout
                runs["reference"].append(json.loads(out.strip().splitlines()[-1]))
    print(f"Camera frames of simulate --images: segment on the {len(frames)} dark 96x760 frames of a gelatin insertion,")
    print(f"CPU ms per frame (median over the frames, median of {repeat} passes{', 3 alternating runs' if reference else ''}):")
    for label, rows in runs.items():
        cells = "   ".join(f"{k} {min(r[k] for r in rows):5.2f}-{max(r[k] for r in rows):5.2f}" for k in ("numpy", "compiled"))
        print(f"  {label:>14}: {cells}")
    if reference:
        for k in ("numpy", "compiled"):
            ratio = np.median([r[k] for r in runs["reference"]]) / np.median([r[k] for r in runs["this checkout"]])
            print(f"  speed-up, {k}: {ratio:.2f}x")


def _track_frames(biological: bool):
    """The 120-frame transverse sequence of the simulator's view (issue 15): frames, spacing, track's options."""
    from needlebend.experiments.image_measurement import TransverseView

    tv = TransverseView()
    scene = tv.scene(biological)
    ps = scene.pixel_spacing_m
    ax, ay = np.array(tv.axis_px) * ps
    centres = np.column_stack([ax + np.linspace(0, 3e-3, 120), np.full(120, ay)])
    frames = transverse_sequence(scene, centres, rng=np.random.default_rng(1)).frames
    return frames, ps, dict(start_px=tuple(tv.axis_px), origin_m=tv.origin, axis_m=(0.0, 0.0))


def track_speed(repeat: int) -> dict:
    """Median CPU ms per frame of track on :func:`_track_frames` (median of ``repeat`` passes), per scene and path.

    The paths are "numpy" and "compiled" (:func:`needlebend.imaging.echo_kernel.forced`; "numpy" only on a
    checkout without that module); each is warmed by one pass first.
    """
    try:
        from needlebend.imaging.echo_kernel import forced
    except ImportError:  # a checkout before the compiled loops: its numpy is the only path
        import contextlib

        paths = {"numpy": contextlib.nullcontext}
    else:
        paths = {"numpy": lambda: forced(False), "compiled": lambda: forced(True)}
    out = {}
    for scene, bio in (("gelatin", False), ("biological", True)):
        frames, ps, options = _track_frames(bio)
        for name, ctx in paths.items():
            with ctx():
                times = []
                for _ in range(repeat + 1):
                    t0 = time.process_time()
                    track(frames, ps, 0.65e-3, **options)
                    times.append((time.process_time() - t0) / len(frames))
            out[f"{scene} {name}"] = float(np.median(times[1:])) * 1e3
    return out


def print_track_speed(repeat: int, reference: str | None) -> None:
    import json
    import os
    import subprocess
    import sys

    runs = {"this checkout": []}
    if reference:
        runs["reference"] = []
    for _ in range(3 if reference else 1):  # alternating, so that a change of load hits both
        runs["this checkout"].append(track_speed(repeat))
        if reference:
            env = {**os.environ, "PYTHONPATH": os.path.abspath(reference) + os.pathsep + os.path.dirname(__file__)}
            out = subprocess.run([sys.executable, os.path.abspath(__file__), "--track-child", str(repeat)],
                                 env=env, check=True, capture_output=True, text=True).stdout
            runs["reference"].append(json.loads(out.strip().splitlines()[-1]))
    print("Transverse frames of simulate --images: track on 120 frames of 128x192 px (the simulator's view, needle")
    print(f"moving 3 mm), CPU ms per frame (median of {repeat} passes{', 3 alternating runs' if reference else ''}):")
    for label, rows in runs.items():
        cells = "   ".join(f"{k} {min(r[k] for r in rows):5.3f}-{max(r[k] for r in rows):5.3f}" for k in rows[0])
        print(f"  {label:>14}: {cells}")
    here = {k: np.median([r[k] for r in runs["this checkout"]]) for k in runs["this checkout"][0]}
    for scene in ("gelatin", "biological"):
        if f"{scene} compiled" in here:
            print(f"  speed-up, {scene}, compiled against numpy (this checkout): {here[f'{scene} numpy'] / here[f'{scene} compiled']:.2f}x")
        if reference:
            ref = np.median([r[f"{scene} numpy"] for r in runs["reference"]])
            best = here.get(f"{scene} compiled", here[f"{scene} numpy"])
            print(f"  speed-up, {scene}, against the reference's numpy: {ref / best:.2f}x")


def print_realistic(quick: bool) -> None:
    n = 8 if quick else 40
    print(f"Realistic longitudinal B-mode: {n} frames of 640x480 px at 0.12 mm per scene (needle entering at the scan")
    print("region's edge; margin, text, reverberation, shadow, TGC). Share of frames with the curve within 3 px / the tip")
    print("within 15 px; 'no needle' = share of the same scenes without a needle where the method says so.")
    print(f"{'scene':>28} | {'ridge curve':>11} {'tip':>5} | {'+entry curve':>12} {'tip':>5} | {'paper curve':>11} {'tip':>5} | {'no needle: ridge':>16} {'paper':>6}")
    for r in realistic_accuracy(n):
        print(f"{r[0]:>28} | {r[1]:>11.0%} {r[2]:>5.0%} | {r[3]:>12.0%} {r[4]:>5.0%} | {r[5]:>11.0%} {r[6]:>5.0%} | {r[7]:>16.0%} {r[8]:>6.0%}")
    print_segment_speed(5 if quick else 15)


# ---------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames and seeds (a smoke run)")
    ap.add_argument("--section", choices=("all", "transverse", "longitudinal", "realistic", "segment-speed", "camera-speed",
                                          "track-speed"),
                    default="all", help="segment-speed: only the realistic frame's segment timing; camera-speed: only the "
                    "camera frames of simulate --images; track-speed: only its transverse frames' tracking")
    ap.add_argument("--reference", help="camera-speed, track-speed: another checkout's src directory, timed alongside as "
                    "the baseline")
    ap.add_argument("--camera-child", nargs=2, metavar=("FRAMES", "REPEAT"), help=argparse.SUPPRESS)
    ap.add_argument("--track-child", metavar="REPEAT", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.camera_child:
        _camera_speed_child(args.camera_child[0], int(args.camera_child[1]))
        return
    if args.track_child:
        import json

        print(json.dumps(track_speed(int(args.track_child))))
        return
    quick = args.quick
    print(machine())
    print()
    if args.section == "segment-speed":
        print_segment_speed(5 if quick else 15)
        return
    if args.section == "camera-speed":
        print_camera_speed(3 if quick else 7, args.reference)
        return
    if args.section == "track-speed":
        print_track_speed(3 if quick else 7, args.reference)
        return
    if args.section in ("all", "realistic"):
        print_realistic(quick)
        print()
    if args.section == "realistic":
        return

    seeds = [0, 1] if quick else [0, 1, 2, 3]
    n = 16 if quick else 40
    shape = (240, 320) if quick else (480, 640)
    levels = [30.0, 20.0, 14.0] if quick else [30.0, 24.0, 20.0, 16.0, 12.0]
    print(f"Transverse accuracy: {len(seeds)} sequences x {n} frames of {shape[1]}x{shape[0]} px per level, 0.1 mm pixels,")
    print("with a boundary, a calcification as bright as the needle and dropout frames. Errors in mm over found present frames.")
    print(f"{'contrast dB':>11} | {'robust median':>13} {'p95':>6} {'loss':>6} {'false+':>6} | {'centroid med':>11} {'p95':>6} {'loss':>6}")
    for r in transverse_accuracy(levels, seeds, n, shape):
        print(f"{r[0]:>11.0f} | {r[1]:>13.3f} {r[2]:>6.3f} {r[3]:>6.1%} {r[4]:>6.1%} | {r[5]:>11.3f} {r[6]:>6.3f} {r[7]:>6.1%}")
    print()

    rep = 3 if quick else 7
    tr, ts, tu = transverse_speed(rep)
    print(f"Transverse speed, 640x480 frames: robust track {tr:.2f} ms/frame; centroid (Rossa et al.) {ts:.2f} ms/frame (median of {rep})")
    print(f"Transverse streaming Tracker.update, 640x480: median {tu:.2f} ms/frame (target <= 2 ms)")
    print()

    lseeds = list(range(3 if quick else 10))
    lv = {"dark": [0.02, 0.1] if quick else [0.02, 0.05, 0.1, 0.2], "bright": [18.0, 10.0] if quick else [24.0, 18.0, 14.0, 10.0]}
    print(f"Longitudinal tip accuracy: {len(lseeds)} images of 640x480 px per level, 0.2 mm pixels, with distractors.")
    print("Level: camera noise SD (dark) or ultrasound contrast dB (bright). Errors in mm; fail = error or > 2 mm.")
    print(f"{'polarity':>8} {'level':>6} | {'arc median':>10} {'p95':>6} {'fail':>5} | {'intensity':>9} {'p95':>6} {'fail':>5} | {'naive':>6} {'p95':>6} {'fail':>5}")
    for r in longitudinal_accuracy(lv, lseeds):
        print(
            f"{r[0]:>8} {r[1]:>6g} | {r[2]:>10.3f} {r[3]:>6.3f} {r[4]:>5.0%} | {r[5]:>9.3f} {r[6]:>6.3f} {r[7]:>5.0%} | {r[8]:>6.3f} {r[9]:>6.3f} {r[10]:>5.0%}"
        )
    print()
    for polarity, (fixed, auto, naive) in longitudinal_speed(rep).items():
        print(
            f"Longitudinal speed, {polarity} 640x480: segment {fixed:.1f} ms (polarity given), {auto:.1f} ms (auto); "
            f"naive single RANSAC {naive:.1f} ms (median of {rep})"
        )


if __name__ == "__main__":
    main()
