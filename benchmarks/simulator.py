"""Benchmark of the ground-truth insertion simulator: one 141-depth insertion (0–140 mm at 1 mm) per preset.

Prints the median wall and CPU time per insertion (the machine may be shared:
CPU time is what the process itself spent) against the target of 50 ms, and
writes the figures to ``benchmarks/results.json``.

Run: ``.venv/bin/python benchmarks/simulator.py [--repeats R]``.
"""

from __future__ import annotations

import argparse
import sys

from needlebend.experiments.presets import PRESETS, nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.model import kernel

from _bench import cpu_median_time, machine, median_time, write_results  # noqa: E402 (benchmarks/ is on sys.path)

TARGET = 50e-3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    print(f"kernel: {kernel.kernel_name()}\n")
    print(f"{'preset':14s} {'depths':>6s} {'wall ms':>9s} {'cpu ms':>9s} {'Newton its':>10s}  target")
    rows, ok = [], True
    for name, preset in sorted(PRESETS.items()):
        tissue = nominal_tissue(preset)
        simulate_insertion(preset.needle, tissue, preset.depths[:3])  # compile, or load from the on-disk cache

        def run():
            return simulate_insertion(preset.needle, tissue, preset.depths)

        wall = median_time(run, args.repeats)
        cpu = cpu_median_time(run, args.repeats)
        its = run().newton_iterations
        met = cpu <= TARGET
        ok &= met
        print(f"{name:14s} {len(preset.depths):6d} {wall * 1e3:9.1f} {cpu * 1e3:9.1f} {its:10d}  "
              f"≤ {TARGET * 1e3:g} ms (cpu) {'met' if met else 'MISSED'}")
        rows.append({"task": f"insertion, preset {name}", "depths": len(preset.depths), "median_wall_s": wall,
                     "median_cpu_s": cpu, "newton_iterations": its, "target_s": TARGET,
                     "kernel": kernel.kernel_name()})
    path = write_results("simulator", rows)
    print(f"\nfigures written to {path}")
    print("all targets met" if ok else "SOME TARGETS MISSED")
    return 0


if __name__ == "__main__":
    sys.exit(main())
