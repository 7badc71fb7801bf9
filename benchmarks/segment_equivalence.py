"""Does ``segment`` give the same answers as a reference checkout? (a check for speed-only changes)

Generates frames once (realistic B-mode scenes of every benchmark kind, with
and without a needle, camera frames, float and cropped copies, and the dark
96 x 760 px camera frames that ``needlebend simulate --images`` segments in a
gelatin insertion, with the options it passes: entry, inserted length, dark
polarity, the whole frame as ROI), runs
:func:`needlebend.imaging.longitudinal.segment` on each with several option
sets in this checkout and, in a subprocess, in the reference checkout's
``src``, and compares: the same "no needle" reason, the same polarity and
inlier count, and tip, entry, curve and coefficients within ``--tol`` px;
this checkout both with its numpy expressions and with its compiled kernels.

Run (a reference checkout of main, e.g. ``git worktree add /tmp/ref main``)::

    PYTHONPATH=src .venv/bin/python benchmarks/segment_equivalence.py --reference /tmp/ref/src [--frames 12] [--insertions 1]

Exit code 0 when every case agrees, 1 otherwise (the differing cases are printed).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pickle
import subprocess
import sys
import tempfile

import numpy as np

OPTION_SETS = (
    ("auto", {}),
    ("bright", {"polarity": "bright"}),
    ("entry", {"use_entry": True}),
    ("entry+length", {"use_entry": True, "use_length": True}),
)


def make_cases(n: int, insertions: int = 1) -> list[dict]:
    """Frames with their pixel spacing, entry and inserted length (None for the frames without a needle).

    The camera frames of ``insertions`` simulated gelatin insertions (:mod:`_camera_frames`) carry the
    measurement's own ``segment`` options (``options``), run as they are and with the option sets.
    """
    from _camera_frames import camera_frames

    from needlebend.imaging.synthetic_bmode import Interface, bmode_frame, random_bmode_scene
    from needlebend.imaging.synthetic_camera import CameraScene, camera_frame

    wall = (Interface(0.03, contrast_db=26.0),)
    kinds = (
        dict(contrast_db=20.0),
        dict(contrast_db=10.0),
        dict(probe="convex", interfaces=wall),
        dict(probe="convex", interfaces=wall, contrast_db=10.0),
        dict(contrast_db=10.0, interfaces=wall, blobs=4, water_depth_m=0.003, jpeg_quality=85),
    )
    cases = []
    for k in range(n):
        seed = 2000 + k
        kw = kinds[k % len(kinds)]
        scene = random_bmode_scene(seed, **kw)
        img, truth = bmode_frame(scene, seed)
        base = dict(h=scene.pixel_spacing_m, entry=tuple(truth.entry_px), length=scene.inserted_length_m)
        cases.append(dict(name=f"bmode {seed} {kw}", image=img, **base))
        if k % 3 == 0:
            cases.append(dict(name=f"bmode {seed} float", image=img.astype(np.float64) / 255.0, **base))
        if k % 3 == 1:
            cases.append(dict(name=f"bmode {seed} roi", image=img, roi=(40, 30, 620, 470), **base))
        empty, _ = bmode_frame(random_bmode_scene(seed, needle=False, **kw), seed)
        cases.append(dict(name=f"bmode {seed} no needle", image=empty, h=scene.pixel_spacing_m, entry=None, length=None))
    for k in range(max(2, n // 3)):
        rng = np.random.default_rng(k)
        scene = CameraScene(entry_depth_m=float(rng.uniform(0.02, 0.05)), heading_deg=float(rng.uniform(-5, 5)),
                            curvature_per_m=float(rng.uniform(-4, 4)))
        img, truth = camera_frame(scene, k)
        cases.append(dict(name=f"camera {k}", image=img, h=scene.pixel_spacing_m, entry=tuple(truth.entry_px),
                          length=scene.inserted_length_m))
    for k, (img, h, options) in enumerate(camera_frames(insertions) if insertions > 0 else []):
        cases.append(dict(name=f"simulate camera {k}", image=img, h=h, entry=options["entry_px"],
                          length=options["inserted_length_m"], options=options))
    return cases


def run_cases(cases: list[dict]) -> list[dict]:
    """``segment`` on every case and option set: the result's numbers, or the error's class and message."""
    from needlebend.imaging.longitudinal import segment

    out = []
    for case in cases:
        if "options" in case:  # exactly as the measurement calls it
            out.append(_answer(case, "measurement", lambda: segment(case["image"], case["h"], **case["options"])))
        for label, opts in OPTION_SETS:
            kw = {k: v for k, v in opts.items() if not k.startswith("use_")}
            if opts.get("use_entry"):
                if case["entry"] is None:
                    continue
                kw["entry_px"] = case["entry"]
            if opts.get("use_length"):
                kw["inserted_length_m"] = case["length"]
            if "roi" in case:
                kw["roi"] = case["roi"]
            out.append(_answer(case, label, lambda: segment(case["image"], case["h"], **kw)))
    return out


def _answer(case: dict, label: str, run) -> dict:
    """The numbers of ``run()``'s result, or its error's class and message."""
    try:
        r = run()
    except Exception as exc:  # noqa: BLE001 - any error is an answer to compare
        return dict(case=case["name"], options=label, error=f"{type(exc).__name__}: {exc}")
    return dict(
        case=case["name"], options=label, polarity=r.polarity, method=r.method, inliers=r.inliers,
        tip=r.tip_px, entry=r.entry_px, coefficients=r.coefficients, curve=r.curve_px,
        itip=r.intensity_tip_px, snr=r.snr, confidence=r.confidence,
    )


def compare(ref: list[dict], new: list[dict], tol: float) -> list[str]:
    """Differences between two runs' results, one line each."""
    bad = []
    worst = 0.0
    for a, b in zip(ref, new):
        where = f"{a['case']} [{a['options']}]"
        if ("error" in a) != ("error" in b):
            bad.append(f"{where}: {a.get('error', 'found')} vs {b.get('error', 'found')}")
            continue
        if "error" in a:
            if a["error"] != b["error"]:
                bad.append(f"{where}: {a['error']!r} vs {b['error']!r}")
            continue
        for key in ("polarity", "method", "inliers"):
            if a[key] != b[key]:
                bad.append(f"{where}: {key} {a[key]} vs {b[key]}")
        for key in ("tip", "entry", "coefficients", "curve", "itip", "snr", "confidence"):
            x, y = a[key], b[key]
            if (x is None) != (y is None) or (x is not None and np.shape(x) != np.shape(y)):
                bad.append(f"{where}: {key} shape {np.shape(x)} vs {np.shape(y)}")
                continue
            if x is None:
                continue
            d = float(np.max(np.abs(np.asarray(x, dtype=float) - np.asarray(y, dtype=float)), initial=0.0))
            worst = max(worst, d)
            if d > tol:
                bad.append(f"{where}: {key} differs by {d:.3g}")
    if len(ref) != len(new):
        bad.append(f"{len(ref)} results vs {len(new)}")
    print(f"{len(ref)} results compared; largest difference {worst:.3g} (tolerance {tol:g})")
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", help="the reference checkout's src directory (put on PYTHONPATH in a subprocess)")
    ap.add_argument("--frames", type=int, default=12, help="B-mode scenes (each with a needle-free twin)")
    ap.add_argument("--insertions", type=int, default=1,
                    help="simulated gelatin insertions whose camera frames are cases (0: none)")
    ap.add_argument("--tol", type=float, default=1e-6, help="largest difference in px (and in snr, confidence)")
    ap.add_argument("--run", nargs=2, metavar=("CASES", "OUT"), help=argparse.SUPPRESS)  # the subprocess's job
    args = ap.parse_args()
    if args.run:
        with open(args.run[0], "rb") as fh:
            cases = pickle.load(fh)
        with open(args.run[1], "wb") as fh:
            pickle.dump(run_cases(cases), fh)
        return 0
    if not args.reference:
        ap.error("--reference is required")
    if not os.path.isdir(args.reference):
        ap.error(f"--reference {args.reference!r} is not a directory")
    cases = make_cases(args.frames, args.insertions)
    with tempfile.TemporaryDirectory() as tmp:
        cases_file, ref_file = os.path.join(tmp, "cases.pkl"), os.path.join(tmp, "ref.pkl")
        with open(cases_file, "wb") as fh:
            pickle.dump(cases, fh)
        env = {**os.environ, "PYTHONPATH": os.path.abspath(args.reference)}
        subprocess.run([sys.executable, os.path.abspath(__file__), "--run", cases_file, ref_file], env=env, check=True)
        with open(ref_file, "rb") as fh:
            ref = pickle.load(fh)
    try:  # this checkout's numpy path and its compiled kernels, each against the reference
        from needlebend.imaging.segment_kernel import forced
    except ImportError:  # a checkout without them
        paths = {"this checkout": contextlib.nullcontext}
    else:
        paths = {"numpy path": lambda: forced(False), "compiled kernels": lambda: forced(True)}
    bad = []
    for label, context in paths.items():
        with context():
            new = run_cases(cases)
        print(f"{label}: ", end="")
        bad += [f"{label}: {line}" for line in compare(ref, new, args.tol)]
    for line in bad:
        print(line)
    print("same results" if not bad else f"{len(bad)} differences")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
