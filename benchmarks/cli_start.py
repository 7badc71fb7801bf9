"""CLI start-up: wall time of whole ``needlebend`` processes (issue 15: --version <= 0.15 s, predict <= 0.35 s).

Each command runs ``--repeat`` times as a fresh process; the table shows the
median wall time and the median CPU time (user + system: less sensitive to other
load on the machine than the wall time), with two baselines measured in the same run: the bare
interpreter (``python -c pass``) and the eager start the CLI had before its
imports became lazy (every command module and scipy.stats/optimize imported
up front).

    python benchmarks/cli_start.py [--repeat 15] [--json]

Run from the repository root; the package is imported from ``src/`` (so it
measures the working tree, installed or not).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "needlebend.cli"]

EAGER = ("import needlebend.cli, needlebend.cli.model, needlebend.cli.sensing, needlebend.cli.imaging, "
         "needlebend.cli.experiments, needlebend.cli.live, scipy.stats, scipy.optimize")

CASES = [
    ("python -c pass (interpreter)", [sys.executable, "-c", "pass"], None),
    ("eager start (all commands + scipy, as before)", [sys.executable, "-c", EAGER], None),
    ("needlebend --version", [*CLI, "--version"], 0.15),
    ("needlebend predict ... --json", [*CLI, "predict", "--gauge", "18", "--tip-load-n", "1.47", "--k0", "1500",
                                       "--k1", "1.5", "--json"], 0.35),
    ("needlebend predict ... (table)", [*CLI, "predict", "--gauge", "18", "--tip-load-n", "1.47", "--k0", "1500",
                                        "--k1", "1.5"], 0.35),
    ("needlebend (usage)", [*CLI], None),
    ("needlebend --help", [*CLI, "--help"], None),
]


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def wall(cmd, repeat: int, env) -> tuple[float, float]:
    """Median wall and CPU time of ``cmd`` as a new process, s."""
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = _cpu(), time.perf_counter()
        subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        walls.append(time.perf_counter() - t0)
        cpus.append(_cpu() - c0)
    return statistics.median(walls), statistics.median(cpus)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15, help="runs per command (median taken)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MPLBACKEND="Agg")
    wall(CASES[0][1], 2, env)  # warm the file cache
    rows = [(name, *wall(cmd, args.repeat, env), target) for name, cmd, target in CASES]
    load = os.getloadavg()[0]
    if args.json:
        print(json.dumps({"repeat": args.repeat, "load_average": round(load, 2),
                          "median_wall_s": {n: round(t, 4) for n, t, _, _ in rows},
                          "median_cpu_s": {n: round(c, 4) for n, _, c, _ in rows},
                          "target_wall_s": {n: tg for n, _, _, tg in rows if tg is not None}}))
        return
    print(f"CLI start, medians of {args.repeat} fresh processes ({os.cpu_count()} cores, Python "
          f"{sys.version.split()[0]}, load average {load:.1f})")
    print(f"{'command':48s} {'wall s':>8s} {'CPU s':>8s} {'target':>8s}")
    for name, t, c, target in rows:
        ok = "" if target is None else ("  ok" if t <= target else "  over")
        print(f"{name:48s} {t:8.3f} {c:8.3f} {'' if target is None else f'{target:8.2f}'}{ok}")


if __name__ == "__main__":
    main()
