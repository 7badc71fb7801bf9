"""What the truth can reach: the best one- and two-flip miss at 140 mm from 40 mm, by the simulator itself (issue 14).

For every insertion of ``benchmarks/steering.py`` (same seed, same tissues
and measurement noise) the ground-truth simulator is run with the bevel
flipped at depths from 40 mm on, and the smallest |tip offset| at 140 mm
found:

* **one flip** at f in [40, 140] mm: the final offset is sampled at f = 40,
  42 and 50 mm and at 140 (no flip); where it changes sign in [40, 140] the
  root is found (Brent, 0.05 mm in f), otherwise the best is the sampled
  end whose |offset| is smallest, and the samples say whether the offset is
  monotone in f there;
* **two flips** (f1, f2 >= f1 + 10 mm): f1 = 40 with f2 = 50 and 100 mm (a
  flip back can only push the tip the way the load first bent it, so it
  cannot help when one flip at 40 mm stays short of the axis; the samples
  check that on the truth);

beside the miss of the flip the planner chooses from the frame at 40 mm
(``steer`` of benchmarks/steering.py: path-memory model identified from tip
observations every 2 mm from 10 mm, ``nearest=True``).

And what a fixed probe at 40 mm cannot see in the two-layer tissue: each
insertion is simulated again with the second layer's tip load set to the
preset's mean (Q̄ = 1.409 N, P = Q̄·tan β; everything else the same draw),
and again with also the random stiffness field set to its mean from 41 mm on.
The probe's view of the two (the shaft where it crosses the 40 mm plane)
differs by micrometres, so any estimator publishes the same tip for both, and
its larger error over the pair is at least half their tip difference: the
lower bound printed, per insertion, over depths after 60 mm.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/steering_reach.py [--insertions 10] [--quick]``
(about 6 simulations of 5 s per insertion; ``--quick``: 3 per tissue).
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import optimize

from dataclasses import replace

from needlebend.experiments.simulator import simulate_insertion

from _bench import machine  # noqa: E402 (benchmarks/ is on sys.path)
from steering import TARGET, insertions, steer  # noqa: E402

START = 0.040


def final(preset, tissue, flips) -> float:
    """Simulated tip offset at the target depth with the bevel flipped at ``flips`` (m)."""
    return float(simulate_insertion(preset.needle, tissue, [TARGET], flips=tuple(flips)).tip_lateral[-1])


def best_one_flip(preset, tissue, none: float):
    """(smallest |offset| with one flip at >= 40 mm, its flip depth, monotone on the samples), m."""
    fs = (START, 0.042, 0.050)
    vals = [final(preset, tissue, (f,)) for f in fs] + [none]
    depths = list(fs) + [TARGET]
    monotone = bool(np.all(np.diff(vals) >= 0) or np.all(np.diff(vals) <= 0))
    for (a, va), (b, vb) in zip(zip(depths, vals), zip(depths[1:], vals[1:])):
        if va == 0.0 or va * vb < 0:
            f = optimize.brentq(lambda d: final(preset, tissue, (d,)), a, b, xtol=5e-5) if va else a
            return abs(final(preset, tissue, (f,))), f, monotone
    j = int(np.argmin(np.abs(vals)))
    return abs(vals[j]), (depths[j] if j < 3 else None), monotone


def unseen_by_a_fixed_probe(preset, tissue, field_too: bool):
    """(max |Δ shaft at the 40 mm plane|, max |Δ tip| / 2 after 60 mm), m, against a twin tissue.

    The twin has the second layer's Q set to its mean and, with ``field_too``,
    the random stiffness field set to its mean (1) from 41 mm on.
    """
    spec = preset.layers[1]
    mean = replace(tissue.layers[1], tip_load=spec.tip_load, axial_tip_force=spec.tip_load * np.tan(preset.bevel_angle))
    other = replace(tissue, layers=(tissue.layers[0], mean))
    if field_too:
        factor = np.where(tissue.modulus_grid >= 0.041 - 1e-12, 1.0, tissue.modulus_factor)
        other = replace(other, modulus_factor=factor)
    depths = np.round(np.arange(0.0, TARGET + 1e-9, 1e-3), 6)
    a, b = (simulate_insertion(preset.needle, t, depths) for t in (tissue, other))
    after = depths >= 0.060 - 1e-9
    seen = np.nanmax(np.abs(a.shaft_lateral_at(START) - b.shaft_lateral_at(START)))
    return float(seen), float(np.max(np.abs(a.tip_lateral - b.tip_lateral)[after]) / 2)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--insertions", type=int, default=10)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--quick", action="store_true", help="3 insertions per tissue")
    args = ap.parse_args()
    n = 3 if args.quick else args.insertions
    print(machine())
    print("per insertion, mm: no flip | truth best one flip (at mm; monotone) | truth two flips (40,50) (40,100) "
          "| planned at 40 mm: flip at, miss")
    rows: dict = {}
    bounds: list = []
    for name, preset, tissue, _, sub in insertions(args.seed, n):
        none = final(preset, tissue, ())
        one, at, mono = best_one_flip(preset, tissue, none)
        two = [abs(final(preset, tissue, (START, f2))) for f2 in (0.050, 0.100)]
        ins0 = simulate_insertion(preset.needle, tissue, np.round(np.arange(0.0, TARGET + 1e-9, 1e-3), 6))
        planned, made = steer(preset, tissue, ins0, np.random.default_rng(sub.integers(2**32)), START)
        where = f"{at * 1e3:.2f}" if at is not None else "none"
        print(f"{name:<11} {abs(none) * 1e3:6.2f} | {one * 1e3:.3f} ({where}; {'yes' if mono else 'NO'}) | "
              f"{two[0] * 1e3:.3f} {two[1] * 1e3:.3f} | {', '.join(f'{f * 1e3:.2f}' for f in made) or 'none'}: "
              f"{planned * 1e3:.3f}", flush=True)
        rows.setdefault(name, []).append((one, min(two), planned))
        if name == "two-layer":
            seen, bound = unseen_by_a_fixed_probe(preset, tissue, False)
            seen2, bound2 = unseen_by_a_fixed_probe(preset, tissue, True)
            print(f"{'':<11} fixed probe twin, Q2 {tissue.layers[1].tip_load:.3f} N -> mean: probe view differs by "
                  f"{seen * 1e3:.4f} mm, bound {bound * 1e3:.3f} mm; and the field below 41 mm -> 1: "
                  f"{seen2 * 1e3:.4f} mm, bound {bound2 * 1e3:.3f} mm", flush=True)
            bounds.append((bound, bound2))
    print("tissue      truth one flip median / max | truth two flips median / max | planned median / max, mm")
    for name, r in list(rows.items()) + [("all", [x for v in rows.values() for x in v])]:
        a = np.array(r) * 1e3
        print(f"{name:<11} {np.median(a[:, 0]):.3f} / {a[:, 0].max():.3f} | {np.median(a[:, 1]):.3f} / "
              f"{a[:, 1].max():.3f} | {np.median(a[:, 2]):.3f} / {a[:, 2].max():.3f}")
    if bounds:
        b = np.array(bounds) * 1e3
        print("two-layer, fixed probe at 40 mm: least max tip error after 60 mm any estimator can have on the pair, "
              f"median / max: {np.median(b[:, 0]):.3f} / {b[:, 0].max():.3f} mm (twin: Q2 at its mean), "
              f"{np.median(b[:, 1]):.3f} / {b[:, 1].max():.3f} mm (twin: Q2 and the field below the plane at their means)")


if __name__ == "__main__":
    main()
