"""Benchmark of the lumped model and identification, against a naive baseline.

The naive baseline is the paper's way: every model evaluation is a generic
nonlinear solve of the full joint system (MINPACK hybrid,
``solve_equilibrium_generic``) and k0 is found by a scalar root search around
it. Both run here, in the same process, on the same inputs.

The compiled kernels are loaded first (:func:`needlebend.model.kernel.load`;
``NEEDLEBEND_KERNEL=python`` measures the pure-Python reference instead).

Run: ``make bench`` or ``.venv/bin/python benchmarks/lumped.py [--quick]``.
Prints medians over repeats (wall time, and CPU time beside it: the machine may
be shared) and writes them to ``benchmarks/results.json``; the figures depend
on the machine (printed first).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from scipy import optimize

import needlebend as nb
from needlebend.model import k0_roots as kr
from needlebend.model import kernel
from needlebend.model.identification import pattern_search
from needlebend.model.lumped import shape_from_joint_angles, solve_equilibrium_generic

from _bench import cpu_median_time, machine, median_time, write_results  # noqa: E402 (benchmarks/ is on sys.path)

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
    return pattern_search(cost, [start], [start - 12], [start + 12])


def scan_tasks(model, observed_at):
    """The scan in ln k0 beyond the monotone regime: one batched call against one scalar sweep per grid point.

    Two cases: k1 < 0 at this benchmark's load (never monotone), and
    ``evaluate``'s gelatin load (Q = 3 N at 140 mm: |Q|(d + ℓ)²/EI ≈ 4). The
    scan is made afresh in every call (the memo on the model dropped) unless
    the row says it is kept; the baseline evaluates the same grid point by
    point from Python, as before the batched kernel (alone, and inside
    ``k0_roots``). Returns (name, call, baseline or None) rows.
    """
    def fresh(q, k1):
        model._cache.pop(("k0_scan", q, DEPTH, k1), None)

    def scalar_scan(model_, ev, q, depth, k1):
        u_lo, u_hi = kr._scan_span(model_, depth, k1)
        grid = np.arange(u_lo, u_hi + kr._SCAN_STEP, kr._SCAN_STEP)
        return grid, np.array([ev.raw(q, math.exp(u)) for u in grid.tolist()])

    def batched_scan(ev, q, k1):
        fresh(q, k1)
        return kr._scan(model, ev, q, DEPTH, k1)

    def roots(q, k1, defl, scan):
        fresh(q, k1)
        saved, kr._scan = kr._scan, scan
        try:
            return kr.k0_roots(model, q, DEPTH, defl, k1)
        finally:
            kr._scan = saved

    tasks = []
    batched = kr._scan
    for label, q, k1 in (("k1 = -1", Q, -1.0), ("Q = 3 N, k1 = 2", 3.0, 2.0)):
        ev = model.depth_evaluator(DEPTH, k1)
        defl = observed_at(q, k1)
        assert not kr.is_monotone(model, q, DEPTH, k1)
        assert roots(q, k1, defl, batched)[0] == roots(q, k1, defl, scalar_scan)[0]
        n_grid = batched_scan(ev, q, k1)[0].size
        tasks += [
            (f"scan values alone, {n_grid} points ({label})", lambda ev=ev, q=q, k1=k1: batched_scan(ev, q, k1),
             lambda ev=ev, q=q, k1=k1: scalar_scan(model, ev, q, DEPTH, k1)),
            (f"roots, the scan made ({label})", lambda q=q, k1=k1, d=defl: roots(q, k1, d, batched),
             lambda q=q, k1=k1, d=defl: roots(q, k1, d, scalar_scan)),
            (f"roots, the scan kept ({label})", lambda q=q, k1=k1, d=defl: kr.k0_roots(model, q, DEPTH, d, k1), None),
        ]

    def family_search(scan):  # as evaluate: one observation, k1 free, on a model with no scan kept yet
        fresh_model = nb.LumpedModel(model.needle, model.n_links, model.scheme)
        saved, kr._scan = kr._scan, scan
        try:
            return nb.identify(fresh_model, 3.0, [(DEPTH, observed_at(3.0, 2.0))], method="pattern-search")
        finally:
            kr._scan = saved

    assert np.array_equal(family_search(batched).family_k0, family_search(scalar_scan).family_k0)
    tasks.append(("pattern search + family, Q = 3 N (new model)", lambda: family_search(batched),
                  lambda: family_search(scalar_scan)))
    return tasks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (for a smoke run)")
    args = ap.parse_args(argv)
    r_fast, r_slow = (20, 3) if args.quick else (200, 7)

    kernel.load()
    needle = nb.PAPER_NEEDLE
    model = nb.LumpedModel(needle, 50, "hencky")
    observed = model.tip_deflection(OBS_DEPTH, Q, K0, K1)
    path_depths = np.arange(0, 141) / 1e3
    model.tip_deflection(path_depths, Q, K0, K1)  # compile (or load from the on-disk cache) before timing
    nb.identify(model, Q, [(OBS_DEPTH, observed)])

    print(f"machine: {machine()}")
    print(f"kernel: {kernel.kernel_name()}")
    print(f"needle: the paper's 18 G, L = 200 mm, n = 50, scheme hencky; Q = {Q} N, k0 = {K0}, k1 = {K1}\n")
    m1000 = nb.LumpedModel(needle, 1000, "hencky")
    tasks = [  # name, needlebend call, naive baseline or None, batch size, target s, target speed-up
        ("one tip deflection at 140 mm (n = 50)", lambda: model.tip_deflection(DEPTH, Q, K0, K1),
         lambda: naive_deflection(model, DEPTH, K0), 50, 2e-6, None),
        ("one tip deflection at 140 mm (n = 1000)", lambda: m1000.tip_deflection(DEPTH, Q, K0 * 20, K1), None, 10,
         20e-6, None),
        ("tip path 0–140 mm, 1 mm steps", lambda: model.tip_deflection(path_depths, Q, K0, K1),
         lambda: [naive_deflection(model, d, K0) for d in path_depths[1:]], 10, 20e-6, None),
        ("identify from 1 observation (k1 given)", lambda: nb.identify(model, Q, [(OBS_DEPTH, observed)], k1=K1),
         lambda: naive_identify(model, OBS_DEPTH, observed), 10, 30e-6, 250),
        ("pattern search (k0, k1) + family", lambda: nb.identify(model, Q, [(OBS_DEPTH, observed)],
                                                               method="pattern-search"), None, 1, 1e-3, None),
        ("pattern search (k0 alone)", lambda: nb.identify(model, Q, [(OBS_DEPTH, observed)], k1=K1,
                                                          method="pattern-search"),
         lambda: naive_pattern_search(model, OBS_DEPTH, observed), 1, None, None),
    ]
    print(f"{'task':42s} {'needlebend':>12s} {'(cpu)':>10s} {'naive':>12s} {'speed-up':>9s}  target")
    ok, rows = True, []
    for name, fast, slow, number, target, ratio in tasks:
        t = median_time(fast, r_fast if number > 1 else max(5, r_fast // 10), number)
        tc = cpu_median_time(fast, r_fast if number > 1 else max(5, r_fast // 10), number)
        tn = median_time(slow, max(3, r_slow // 2)) if slow else None
        verdict = []
        if target is not None:
            verdict.append(f"≤ {target * 1e6:g} µs {'met' if t <= target else 'MISSED'}")
            ok &= t <= target
        if ratio is not None:
            verdict.append(f"≥ {ratio}× {'met' if tn / t >= ratio else 'MISSED'}")
            ok &= tn / t >= ratio
        speed = f"{tn / t:8.0f}×" if tn else " " * 9
        naive = f"{tn * 1e3:9.2f} ms" if tn else " " * 12
        print(f"{name:42s} {t * 1e6:9.2f} µs {tc * 1e6:7.2f} µs {naive} {speed}  {'; '.join(verdict)}")
        rows.append({"task": name, "median_wall_s": t, "median_cpu_s": tc, "naive_median_wall_s": tn,
                     "speed_up": tn / t if tn else None, "target_s": target, "target_speed_up": ratio})

    print("\nscaling of one evaluation (tip deflection at 140 mm) with n:")
    base = None
    for n in (50, 200, 1000):
        m = nb.LumpedModel(needle, n, "hencky")
        t = median_time(lambda: m.tip_deflection(DEPTH, Q, K0 * n / 50, K1), r_fast // 2, 10)
        base = base or t / n
        print(f"  n = {n:5d}: {t * 1e6:9.2f} µs   ({t / n * 1e9:6.1f} ns per link, ×{t / n / base:4.2f} of n = 50)")
        rows.append({"task": f"one tip deflection at 140 mm, n = {n}", "median_wall_s": t})
    print("\nk0 roots beyond the monotone regime (k0_roots, n = 50, 140 mm): the scan in ln k0 batched against")
    print("one scalar sweep per grid point (the way before), same run:")
    for name, fast, slow in scan_tasks(model, lambda q, k1: model.tip_deflection(DEPTH, q, K0, k1)):
        t = median_time(fast, r_fast // 2, 5)
        tc = cpu_median_time(fast, r_fast // 2, 5)
        ts = median_time(slow, r_fast // 2, 5) if slow else None
        tsc = cpu_median_time(slow, r_fast // 2, 5) if slow else None
        loop = f"scalar loop {ts * 1e6:8.1f} µs ({tsc * 1e6:8.1f} µs cpu)  ×{tsc / tc:4.1f} in cpu" if ts else ""
        print(f"  {name:46s} {t * 1e6:8.1f} µs ({tc * 1e6:8.1f} µs cpu)  {loop}")
        rows.append({"task": name, "median_wall_s": t, "median_cpu_s": tc, "scalar_loop_median_wall_s": ts,
                     "scalar_loop_median_cpu_s": tsc, "speed_up_over_scalar_loop_cpu": tsc / tc if ts else None})
    path = write_results("lumped", [dict(r, kernel=kernel.kernel_name()) for r in rows])
    print(f"\nfigures written to {path}")
    print("all targets met" if ok else "SOME TARGETS MISSED")
    return 0


if __name__ == "__main__":
    sys.exit(main())
