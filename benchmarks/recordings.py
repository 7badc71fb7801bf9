"""Benchmark: 10⁶-row recordings from file to result — ``virtual-sensor`` and ``tip-load`` without the CLI's start.

Writes a 10⁶-row force/torque recording and a 10⁶-row axial recording to a
temporary folder, then times reading (:mod:`needlebend.sensing.recordings`)
plus the virtual sensor (:func:`needlebend.sensing.pipeline.run_virtual_sensor`)
and reading plus the tip-load identification (exit detection with its
Savitzky–Golay passes), medians of wall and CPU time, against a target of
about a second each; figures go to ``benchmarks/results.json``.

Run: ``.venv/bin/python benchmarks/recordings.py [--rows N] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from needlebend.sensing.pipeline import prepare_axial, run_virtual_sensor
from needlebend.sensing.recordings import read_axial_force_csv, read_force_torque_csv
from needlebend.sensing.synthetic import PAPER_NEEDLE
from needlebend.sensing.tip_load import identify_tip_load

from _bench import cpu_median_time, machine, median_time, write_results  # noqa: E402 (benchmarks/ is on sys.path)

TARGET = 1.0


def _files(folder: Path, n: int) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    depth = np.linspace(-5.0, 135.0, n)
    force = 0.002 * np.clip(depth, 0, None) + rng.normal(0, 0.01, n)
    ft = folder / "ft.csv"
    np.savetxt(ft, np.column_stack([np.arange(n) / 1e3, depth, force, 0.05 * force]), delimiter=",", fmt="%.6g",
               header="time_s,depth_mm,force_y_n,moment_x_nm", comments="")
    d = np.linspace(-2.0, 60.0, n)
    axial = np.where(d < 0, 0.0, np.where(d < 20, 0.5 + 0.05 * d, 0.3 + 0.01 * d)) + rng.normal(0, 0.005, n)
    ax = folder / "ax.csv"
    np.savetxt(ax, np.column_stack([d, axial]), delimiter=",", fmt="%.6g", header="depth_mm,axial_force_n", comments="")
    return ft, ax


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"machine: {machine()}\n{args.rows} rows per recording, medians of {args.repeats} runs\n")
    with tempfile.TemporaryDirectory() as tmp:
        ft, ax = _files(Path(tmp), args.rows)

        def virtual_sensor():
            rec = read_force_torque_csv(ft)
            return run_virtual_sensor(rec, model=3, needle_length=PAPER_NEEDLE.length,
                                      flexural_rigidity=PAPER_NEEDLE.flexural_rigidity)

        def tip_load():
            rec, _ = prepare_axial(read_axial_force_csv(ax))
            return identify_tip_load([rec], thickness=0.02, bevel_angle=math.radians(20.0))

        rows, ok = [], True
        print(f"{'task':44s} {'wall s':>8s} {'cpu s':>8s}  target")
        for name, fn in (("virtual sensor: read + estimate", virtual_sensor), ("tip load: read + identify", tip_load)):
            wall, cpu = median_time(fn, args.repeats), cpu_median_time(fn, args.repeats)
            met = cpu <= TARGET
            ok &= met
            print(f"{name:44s} {wall:8.2f} {cpu:8.2f}  ≈ {TARGET:g} s (cpu) {'met' if met else 'MISSED'}")
            rows.append({"task": f"{name}, {args.rows} rows", "median_wall_s": wall, "median_cpu_s": cpu,
                         "target_s": TARGET})
    path = write_results("recordings", rows)
    print(f"\nfigures written to {path}")
    print("all targets met" if ok else "SOME TARGETS MISSED")
    return 0


if __name__ == "__main__":
    sys.exit(main())
