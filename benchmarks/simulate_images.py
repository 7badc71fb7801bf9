"""Benchmark of ``needlebend simulate --images``: 10 insertions rendered, written and measured from their images.

Two parts, both written to ``benchmarks/results.json``:

* the command as a user runs it (a fresh process; wall time and CPU time of
  the process and its workers), ``--jobs 1`` (the baseline: one process) and
  ``--jobs 2`` (the default) in the same run, per preset, against the target
  of 8 s for 10 insertions;
* where the time goes, in this process with one worker: CPU time per
  insertion spent rendering the frames (:mod:`needlebend.imaging.synthetic`),
  measuring them (:func:`needlebend.imaging.transverse.track`,
  :func:`needlebend.imaging.longitudinal.segment`), writing them, and the
  rest (the simulator, the sensor draws, the dataset's tables and validation).
  Both parts run this tree's ``src`` (the command through ``PYTHONPATH``, the
  stages on ``sys.path``), so that two checkouts can be compared in turn;
* rendering (``--section render`` alone): CPU time per transverse frame of a
  240-frame :func:`~needlebend.imaging.synthetic.transverse_sequence` of the
  dataset's scene (128 x 192 px), chunked with the compiled speckle, against
  the frame-by-frame baseline of the same run (:func:`~needlebend.imaging.synthetic.transverse_frame`
  in a loop with numpy and scipy, the generator's way before the chunks;
  the same frames bit for bit).

The machine may be shared: the CPU time is what the processes themselves
spent; the wall time also says how busy the machine was (printed first).

Run: ``.venv/bin/python benchmarks/simulate_images.py [--presets gelatin,biological] [--insertions 10] [--repeats 1]
[--section all|render]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _bench import machine, write_results  # noqa: E402 (benchmarks/ is on sys.path)

TARGET = 8.0
ROOT = Path(__file__).resolve().parent.parent
# the stages are timed in this process: measure this tree's sources, not whichever needlebend is installed
sys.path.insert(0, str(ROOT / "src"))


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_command(preset: str, n: int, jobs: int, out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one ``needlebend simulate --images`` in a fresh process (its workers included)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "needlebend.cli", "simulate", "--preset", preset, "--insertions", str(n), "--out", str(out),
           "--seed", "1", "--images", "--jobs", str(jobs), "--force"]
    c0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, _children_cpu() - c0


def stages(preset: str, n: int, out: Path) -> dict:
    """CPU time per insertion in rendering, measuring, writing and the rest (one process)."""
    from needlebend.experiments import image_measurement as im
    from needlebend.experiments.presets import PRESETS
    from needlebend.experiments.simulate import simulate_experiment
    from needlebend.imaging import longitudinal, synthetic, transverse

    spent = {"render": 0.0, "measure": 0.0, "write": 0.0}
    patched = [(synthetic, "transverse_sequence", "render"), (synthetic, "longitudinal_image", "render"),
               (transverse, "track", "measure"), (longitudinal, "segment", "measure"), (im.ImageMeasurement, "_write", "write")]
    originals = []
    for owner, name, stage in patched:
        fn = getattr(owner, name)
        originals.append((owner, name, fn))

        def timed(*args, _fn=fn, _stage=stage, **kwargs):
            t0 = time.process_time()
            try:
                return _fn(*args, **kwargs)
            finally:
                spent[_stage] += time.process_time() - t0

        setattr(owner, name, timed)
    try:
        c0 = time.process_time()
        simulate_experiment(preset, n, out, seed=1, force=True, measure=im.ImageMeasurement.for_preset(PRESETS[preset]))
        total = time.process_time() - c0
    finally:
        for owner, name, fn in originals:
            setattr(owner, name, fn)
    spent["other"] = total - sum(spent.values())
    return {k: v / n for k, v in spent.items()} | {"total": total / n}


def render_per_frame(biological: bool, repeats: int, n: int = 240) -> dict:
    """Median CPU s per frame: the chunked sequence (compiled speckle) and the frame-by-frame baseline (numpy)."""
    import numpy as np

    from needlebend.experiments.image_measurement import TransverseView
    from needlebend.imaging._speckle import forced
    from needlebend.imaging.synthetic import transverse_frame, transverse_sequence

    scene = TransverseView().scene(biological)
    t = np.linspace(0.0, 1.0, n)
    centres = np.column_stack([4.8e-3 + 3e-3 * t**1.5, np.full(n, 4.8e-3)])  # the needle bending across the image
    visible = np.where(np.random.default_rng(3).random(n) < 0.1, 0.0, 1.0)

    def chunked():
        with forced(True):
            return transverse_sequence(scene, centres, 1, visible=visible).frames

    def frame_by_frame():
        rng, w, out = np.random.default_rng(1), None, []
        with forced(False):
            for c, v in zip(centres, visible):
                f, w = transverse_frame(scene, c, rng, float(v), w)
                out.append(f)
        return np.stack(out)

    same = bool(np.array_equal(chunked(), frame_by_frame()))  # (and the compiled kernels are loaded before timing)
    times = {"chunked": [], "frame_by_frame": []}
    for _ in range(repeats):  # alternated, so that the machine's load falls on both alike
        for name, fn in (("chunked", chunked), ("frame_by_frame", frame_by_frame)):
            c0 = time.process_time()
            fn()
            times[name].append((time.process_time() - c0) / n)
    return {name: statistics.median(v) for name, v in times.items()} | {"same_frames": same}


def print_render(repeats: int, rows: list) -> None:
    print(f"\nCPU time per transverse frame, 128 x 192 px, a 240-frame sequence (median of {repeats})")
    print(f"{'scene':12s} {'chunked us':>11s} {'frame by frame us':>18s} {'speed-up':>9s}  same frames")
    for name, bio in (("gelatin", False), ("biological", True)):
        r = render_per_frame(bio, repeats)
        print(f"{name:12s} {r['chunked'] * 1e6:11.0f} {r['frame_by_frame'] * 1e6:18.0f} "
              f"{r['frame_by_frame'] / r['chunked']:8.2f}x  {'yes' if r['same_frames'] else 'NO'}")
        rows.append({"task": f"transverse frame render, scene {name}, 128x192 px, chunked (compiled speckle)",
                     "median_cpu_s": r["chunked"], "repeats": repeats})
        rows.append({"task": f"transverse frame render, scene {name}, 128x192 px, frame by frame (numpy, baseline)",
                     "median_cpu_s": r["frame_by_frame"], "repeats": repeats, "same_frames": r["same_frames"]})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="gelatin,biological")
    ap.add_argument("--insertions", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--section", choices=("all", "render"), default="all", help="render: only the per-frame rendering")
    args = ap.parse_args(argv)
    presets = [p.strip() for p in args.presets.split(",") if p.strip()]
    print(f"machine: {machine()}")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    rows, ok = [], True
    if args.section == "render":
        print_render(max(args.repeats, 5), rows)
        print(f"\nfigures written to {write_results('simulate_images_render', rows)}")
        return 0
    print(f"simulate --images, {args.insertions} insertions (a fresh process; median of {args.repeats})")
    print(f"{'preset':12s} {'jobs':>4s} {'wall s':>8s} {'cpu s':>8s}  target (wall)")
    with tempfile.TemporaryDirectory() as tmp:
        for preset in presets:
            for jobs in (1, 2):
                runs = [run_command(preset, args.insertions, jobs, Path(tmp) / f"{preset}-{jobs}") for _ in range(args.repeats)]
                wall, cpu = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
                met = wall <= TARGET
                ok &= met or jobs == 1
                print(f"{preset:12s} {jobs:4d} {wall:8.2f} {cpu:8.2f}  "
                      + (f"≤ {TARGET:g} s {'met' if met else 'MISSED'}" if jobs == 2 else "(baseline: one process)"))
                rows.append({"task": f"simulate --images, preset {preset}, {args.insertions} insertions, --jobs {jobs}",
                             "median_wall_s": wall, "median_cpu_s": cpu, "target_s": TARGET if jobs == 2 else None,
                             "repeats": args.repeats})
        print(f"\nCPU time per insertion, one process ({min(args.insertions, 3)} insertions)")
        print(f"{'preset':12s} {'render':>8s} {'measure':>8s} {'write':>8s} {'other':>8s} {'total':>8s}")
        for preset in presets:
            st = stages(preset, min(args.insertions, 3), Path(tmp) / f"{preset}-stages")
            print(f"{preset:12s} " + " ".join(f"{st[k]:8.3f}" for k in ("render", "measure", "write", "other", "total")))
            rows.append({"task": f"simulate --images stages per insertion, preset {preset}",
                         **{f"cpu_{k}_s": v for k, v in st.items()}})
    print_render(max(args.repeats, 5), rows)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    path = write_results("simulate_images", rows)
    print(f"\nfigures written to {path}")
    print("all targets met" if ok else "SOME TARGETS MISSED")
    return 0


if __name__ == "__main__":
    sys.exit(main())
