"""Benchmark: the virtual sensor on a 10-minute 1 kHz recording (600 000 samples).

Prints, for each load model and deflection variant, the median wall time of
:func:`needlebend.sensing.virtual_sensor.estimate_tip_deflection` next to a naive
per-sample Python loop over the same samples (Lehmann et al. eqs. 1–14 written
out with :mod:`math`), measured in the same run, and checks that both agree.

Run:  .venv/bin/python benchmarks/virtual_sensor.py [--samples N] [--repeats R]
"""

from __future__ import annotations

import argparse

import numpy as np

from needlebend.sensing.synthetic import PAPER_NEEDLE
from needlebend.sensing.virtual_sensor import LOAD_SHAPES, MODELS, estimate_tip_deflection

from _bench import median_time, write_results  # noqa: E402 (benchmarks/ is on sys.path)

L = PAPER_NEEDLE.length
EI = PAPER_NEEDLE.flexural_rigidity
C = 0.01
S_MIN = 1e-3


def naive(force, moment, depth, model, exact):
    """One sample at a time: loads from the balances (1)–(2), δ from (8)–(14)."""
    m = MODELS[model]
    a1, a2 = m.centroid_1, m.centroid_2
    w1, b1 = LOAD_SHAPES[m.shape_1]
    w2, b2 = LOAD_SHAPES[m.shape_2]
    if not exact:
        b1, b2 = w1**3, w2**3
    out = []
    for fr, mr, s in zip(force.tolist(), moment.tolist(), depth.tolist()):
        if s <= 0:
            out.append(0.0)
            continue
        l2 = L - (1 - a2) * s
        f1 = (fr * (l2 + C) - mr) / ((a2 - a1) * s)  # eqs. (1)–(2) solved; l_2 − l_1 = (b − a)·l_in
        f2 = f1 - fr
        g1 = (2 * L**3 - 3 * L**2 * w1 * s + b1 * s**3) / (6 * EI)
        g2 = (2 * L**3 - 3 * L**2 * w2 * s + b2 * s**3) / (6 * EI)
        out.append(f2 * g2 - f1 * g1)
    return out




def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=600_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--naive-repeats", type=int, default=3)
    args = ap.parse_args()
    n = args.samples
    rng = np.random.default_rng(0)
    depth = np.linspace(-0.005, 0.135, n)  # approach, then 135 mm of insertion
    force = rng.normal(0.2, 0.05, n)
    moment = rng.normal(0.005, 0.002, n)
    print(f"virtual sensor, {n} samples (a 1 kHz recording of {n / 60e3:.1f} min), median of "
          f"{args.repeats} runs (naive loop: {args.naive_repeats}); numpy {np.__version__}")
    print(f"{'model':>5} {'deflection':>12} {'vectorised ms':>14} {'naive loop ms':>14} {'speed-up':>9} {'max |diff| m':>13}")
    rows = []
    for model in MODELS:
        for exact in (False, True):
            def vec():
                return estimate_tip_deflection(
                    force, moment, depth, model=model, needle_length=L, flexural_rigidity=EI,
                    sensor_offset=C, exact_loads=exact, min_inserted_length=S_MIN,
                )
            t_vec = median_time(vec, args.repeats)
            t_loop = median_time(lambda: naive(force, moment, depth, model, exact), args.naive_repeats)
            diff = float(np.max(np.abs(vec().tip_deflection - np.array(naive(force, moment, depth, model, exact)))))
            label = "exact loads" if exact else "point loads"
            print(f"{model:>5} {label:>12} {t_vec * 1e3:>14.1f} {t_loop * 1e3:>14.1f} {t_loop / t_vec:>8.0f}× {diff:>13.2e}")
            rows.append({"task": f"model {model}, {label}, {n} samples", "median_wall_s": t_vec,
                         "naive_median_wall_s": t_loop, "speed_up": t_loop / t_vec, "max_abs_diff_m": diff})
    print("target: well under 1 s per model for 600 000 samples")
    print(f"figures written to {write_results('virtual_sensor', rows)}")


if __name__ == "__main__":
    main()
