"""Benchmark of the lumped model and identification, against a naive baseline.

The naive baseline is the paper's way: every model evaluation is a generic
nonlinear solve of the full joint system (MINPACK hybrid,
``solve_equilibrium_generic``) and k0 is found by a scalar root search around
it. Both run here, in the same process, on the same inputs.

Run: ``make bench`` or ``.venv/bin/python benchmarks/lumped.py [--quick]``.
Prints medians over repeats; the figures depend on the machine (printed first).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from scipy import optimize

import needlebend as nb
from needlebend.model.lumped import shape_from_joint_angles, solve_equilibrium_generic

from _bench import machine, median_time  # noqa: E402 (benchmarks/ is on sys.path)

Q, K0, K1 = 1.47, 1500.0, 1.5
DEPTH = 0.14
OBS_DEPTH = 0.06






def naive_deflection(model, depth, k0):
    theta = solve_equilibrium_generic(model, depth, Q, k0, K1)
    return shape_from_joint_angles(model, theta, depth).tip_deflection


def naive_identify(model, depth, observed):
    def gap(u):
        return naive_deflection(model, depth, math.exp(u)) - observed

    u = optimize.brentq(gap, math.log(K0) - 5, math.log(K0) + 5, xtol=1e-10)
    return math.exp(u)


def naive_pattern_search(model, depth, observed):
    def cost(x):
        v = naive_deflection(model, depth, 10 ** x[0])
        return abs((v - observed) / v)

    # same search as identify(method="pattern-search") but with k1 fixed at its start so that
    # the baseline stays affordable; the comparison below is per evaluation as well as total
    start = math.log10(model.joint_stiffness / depth**1.5)
    return nb.identification.pattern_search(cost, [start], [start - 12], [start + 12])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (for a smoke run)")
    args = ap.parse_args(argv)
    r_fast, r_slow = (20, 3) if args.quick else (200, 7)

    needle = nb.PAPER_NEEDLE
    model = nb.LumpedModel(needle, 50, "hencky")
    observed = model.tip_deflection(OBS_DEPTH, Q, K0, K1)
    path_depths = np.arange(0, 141) / 1e3

    print(f"machine: {machine()}")
    print(f"needle: the paper's 18 G, L = 200 mm, n = 50, scheme hencky; Q = {Q} N, k0 = {K0}, k1 = {K1}\n")
    rows = []

    t = median_time(lambda: model.tip_deflection(DEPTH, Q, K0, K1), r_fast, 50)
    tn = median_time(lambda: naive_deflection(model, DEPTH, K0), r_slow)
    rows.append(("one tip deflection at 140 mm", t, tn, None))

    t = median_time(lambda: model.tip_deflection(path_depths, Q, K0, K1), r_fast, 10)
    tn = median_time(lambda: [naive_deflection(model, d, K0) for d in path_depths[1:]], max(3, r_slow // 2))
    rows.append(("tip path 0–140 mm, 1 mm steps", t, tn, 0.5e-3))

    t = median_time(lambda: nb.identify(model, Q, [(OBS_DEPTH, observed)], k1=K1), r_fast, 10)
    tn = median_time(lambda: naive_identify(model, OBS_DEPTH, observed), max(3, r_slow // 2))
    rows.append(("identify from 1 observation (k1 given)", t, tn, 0.2e-3))

    t = median_time(lambda: nb.identify(model, Q, [(OBS_DEPTH, observed)], method="pattern-search"), max(5, r_fast // 10))
    t1 = median_time(lambda: nb.identify(model, Q, [(OBS_DEPTH, observed)], k1=K1, method="pattern-search"), max(5, r_fast // 10))
    tn = median_time(lambda: naive_pattern_search(model, OBS_DEPTH, observed), 3)
    rows.append(("pattern search (k0, k1) + family", t, None, None))
    rows.append(("pattern search (k0 alone)", t1, tn, None))

    print(f"{'task':42s} {'needlebend':>12s} {'naive':>12s} {'speed-up':>9s}  target")
    ok = True
    for name, t, tn, target in rows:
        speed = f"{tn / t:8.0f}×" if tn else " " * 9
        naive = f"{tn * 1e3:9.2f} ms" if tn else " " * 12
        verdict = ""
        if target is not None:
            passed = t <= target
            ok &= passed
            verdict = f"≤ {target * 1e3:g} ms {'met' if passed else 'MISSED'}"
        if name.startswith("identify"):
            passed = tn / t >= 100
            ok &= passed
            verdict += f"; ≥ 100× {'met' if passed else 'MISSED'}"
        print(f"{name:42s} {t * 1e3:9.4f} ms {naive} {speed}  {verdict}")

    print("\nscaling of one evaluation (tip deflection at 140 mm) with n:")
    base = None
    for n in (50, 200, 1000):
        m = nb.LumpedModel(needle, n, "hencky")
        t = median_time(lambda: m.tip_deflection(DEPTH, Q, K0 * n / 50, K1), r_fast // 2, 10)
        base = base or t / n
        print(f"  n = {n:5d}: {t * 1e6:9.1f} µs   ({t / n * 1e9:6.1f} ns per link, ×{t / n / base:4.2f} of n = 50)")
    print("\nall targets met" if ok else "\nSOME TARGETS MISSED")
    return 0


if __name__ == "__main__":
    sys.exit(main())
