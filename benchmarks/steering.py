"""Steering benchmark on the ground-truth simulator (issue 14): fixed probe, planned flips, speed.

Four tissues (experiments/presets.py), ``--insertions`` insertions each
(seeded), the preset's measurement noise. The estimator knows the needle and
the preset's mean tip load Q̄, not the insertion's draws.

1. Fixed probe at 40 mm, a frame every 2 mm (the crossing frame is a tip
   observation, later frames shaft offsets; ultrasound noise): refit after
   every frame; the error of the published tip (the model's tip at the
   frame's depth) after 60 mm, lumped model (``identify_fixed_plane``, k1
   fitted, today's) against the path-memory model.
2. One flip planned from the frame at 40 mm (tip observations every 2 mm
   from 10 mm, a probe following the tip) to bring the tip back to the axis
   at 140 mm; the simulator then inserts with that flip. Without flip,
   and with replanning every 10 mm (closed loop: identify again, plan the
   next flip again; a second flip is allowed when the first overshoots).
   When the axis is out of reach (the band of the planner), the plan aims
   at the band's nearest end. The same planned from the frame at 30 mm.
3. The path-memory model given the simulator's parameters against the
   simulator, with flips at 50 and 90 mm (single-layer tissues).
4. Speed: the path-memory forward model 0–140 mm at 1 mm (a new k each
   call: nothing cached; and with two layers), planning one and up to three flips.

Items 1 and 2 also run with the layered path-memory model (a boundary
searched for and kept when the BIC prefers it; replanned from 30 mm only:
from 40 mm the first flip is made at once, at the band's end, and nothing is
left to decide). ``benchmarks/steering_reach.py`` gives the truth's best for
item 2.

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/steering.py [--insertions 10] [--quick]`` (about 30 min on 2 shared
cores; ``--quick``: 3 insertions per tissue).
Medians and maxima over insertions; the figures depend on the machine (printed first).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from needlebend.experiments.presets import PRESETS, nominal_tissue, sample_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.experiments.tip_measurement import PROBE_SPEC, NoisyTipMeasurement
from needlebend.model.identification import identify_fixed_plane
from needlebend.model.lumped import LumpedModel
from needlebend.model.path_fit import identify_layered_path, identify_path
from needlebend.model.path_memory import PathMemoryModel
from needlebend.model.planning import plan

from _bench import machine, median_time  # noqa: E402 (benchmarks/ is on sys.path)

PLANE, TARGET = 0.040, 0.140
DEPTHS = np.round(np.arange(0.0, TARGET + 1e-9, 1e-3), 6)


def insertions(seed, n):
    """The benchmark's insertions, n per tissue: (name, preset, tissue, fixed-probe rng, steering rng).

    One seeded generator draws them in order, so every script that uses this
    sees the same insertions and measurement noise for the same seed.
    """
    rng = np.random.default_rng(seed)
    for name, preset in PRESETS.items():
        for _ in range(n):
            tissue, _ = sample_tissue(preset, rng)
            probe = np.random.default_rng(rng.integers(2**32))
            yield name, preset, tissue, probe, np.random.default_rng(rng.integers(2**32))


def simulate(needle, tissue, flips=()):
    """Truth sampled every 1 mm, with the bevel flipped at ``flips`` (m)."""
    return simulate_insertion(needle, tissue, DEPTHS, flips=tuple(flips))


def fixed_probe(preset, ins, rng):
    """Max |published − true| tip after 60 mm, (lumped, path memory, path memory with a boundary searched), m."""
    needle, q = preset.needle, preset.tip_load
    frames = np.round(np.arange(PLANE, TARGET + 1e-9, 2e-3), 6)
    idx = np.searchsorted(DEPTHS, frames - 1e-9)
    truth_tip = ins.tip_lateral[idx]
    shaft = ins.shaft_lateral_at(PLANE)[idx]
    shaft[0] = truth_tip[0]  # the crossing frame: the tip is in the plane
    seen = NoisyTipMeasurement.observe(shaft, PROBE_SPEC, rng)
    lumped, memory = LumpedModel(needle, 50), PathMemoryModel(needle)
    errors = {"lumped": [], "path-memory": [], "layers": []}
    obs, start = [], None
    for d, v, true in zip(frames, seen, truth_tip):
        if math.isfinite(v):
            obs.append((d, v))
        if not obs:
            continue
        o = np.array(obs)
        try:
            fit = identify_fixed_plane(lumped, q, PLANE, o, start=start)
            start = (fit.k0, fit.k1)
            lum = float(fit.tip_path(d))
        except ValueError:
            lum = math.nan
        pm = identify_path(memory, q, o, plane_depth=PLANE)
        lay = identify_layered_path(memory, q, o, plane_depth=PLANE)
        if d >= 0.060 - 1e-9:
            errors["lumped"].append(abs(lum - true))
            errors["path-memory"].append(abs(float(pm.tip_path(d)) - true))
            errors["layers"].append(abs(float(lay.tip_path(d)) - true))
    return max(errors["lumped"]), max(errors["path-memory"]), max(errors["layers"])


def tip_observations(preset, ins, seed, upto):
    """Tip observations every 2 mm from 10 mm to ``upto`` (m) of insertion ``ins``.

    The measurement noise of each depth is drawn once per ``seed`` (over the
    whole 10–140 mm grid), so a replanning sees the same earlier frames again.
    """
    d = np.round(np.arange(0.010, TARGET + 1e-9, 2e-3), 6)
    v = NoisyTipMeasurement.observe(ins.tip_lateral[np.searchsorted(DEPTHS, d - 1e-9)], preset.measurement,
                                    np.random.default_rng(seed))
    ok = np.isfinite(v) & (d <= upto + 1e-9)
    return np.column_stack([d[ok], v[ok]])


def steer(preset, tissue, ins0, rng, plan_at, replan_every=None, layered=False):
    """|Final offset| (m) at 140 mm and the flips made: one flip planned at ``plan_at``.

    With ``replan_every``: closed loop. Every ``replan_every`` m the path
    model is identified again from the observations so far (with the flips
    made) and the next flip planned again; a flip due before the next
    replanning is made. Flips stay at least 10 mm apart. ``layered``: the
    path-memory model with a layer boundary searched for (kept when the BIC
    prefers it, :func:`identify_layered_path`).
    """
    needle, q = preset.needle, preset.tip_load
    seed = int(rng.integers(2**32))
    fit = identify_layered_path if layered else identify_path
    made, now, ins = [], plan_at, ins0
    while True:
        model = PathMemoryModel(needle, flips=tuple(made))
        obs = tip_observations(preset, ins, seed, now)
        p = plan(fit(model, q, obs), current_depth=now, target_depth=TARGET, nearest=True)
        nxt = now + replan_every if replan_every else TARGET
        made += [f for f in p.flips if f <= nxt + 1e-12]
        if nxt >= TARGET - 1e-9:
            break
        now = round(nxt, 6)
        ins = simulate(needle, tissue, made)
    if made:
        ins = simulate(needle, tissue, made)
    return abs(float(ins.tip_lateral[-1])), made


def model_check():
    """Max |path memory − simulator| over 0–140 mm, given the simulator's parameters, flips at 50 and 90 mm, m."""
    out = {}
    for name in ("gelatin", "plastisol", "biological"):
        preset = PRESETS[name]
        tissue = nominal_tissue(preset)
        layer = tissue.layers[0]
        truth = simulate(preset.needle, tissue, (0.05, 0.09))
        y = PathMemoryModel(preset.needle, flips=(0.05, 0.09)).tip_deflection(DEPTHS, layer.tip_load, layer.foundation_modulus)
        out[name] = float(np.max(np.abs(y - truth.tip_lateral)))
    return out


def speed(quick):
    preset = PRESETS["biological"]
    model = PathMemoryModel(preset.needle)
    ks = iter(1.08e9 * (1.0 + 1e-4 * np.arange(1, 100_000)))
    forward = median_time(lambda: model.tip_deflection(DEPTHS, 1.47, next(ks)), 15 if quick else 60)
    cached = median_time(lambda: model.tip_deflection(DEPTHS, 1.47, 1.08e9), 15 if quick else 60)
    layers = PathMemoryModel(preset.needle, boundary=0.040)
    layered = median_time(lambda: layers.tip_deflection(DEPTHS, 1.47, next(ks), -1.0), 15 if quick else 60)
    obs = np.column_stack([[0.02, 0.03, 0.04], model.tip_deflection(np.array([0.02, 0.03, 0.04]), 1.47, 1.08e9)])
    ident = identify_path(model, 1.47, obs)
    one = median_time(lambda: plan(ident, current_depth=0.03, target_depth=TARGET, target_offset=1e-3), 15 if quick else 40)
    three = median_time(
        lambda: plan(ident, current_depth=0.03, target_depth=TARGET, target_offset=1e-3, max_flips=3, min_spacing=5e-3),
        5 if quick else 20,
    )
    return forward, cached, layered, one, three


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--insertions", type=int, default=10)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--quick", action="store_true", help="fewer insertions (3) and repeats")
    args = ap.parse_args()
    n = 3 if args.quick else args.insertions
    print(machine())
    forward, cached, layered, one, three = speed(args.quick)
    print(f"path-memory forward 0-140 mm at 1 mm: {forward * 1e3:.2f} ms (new k), {cached * 1e3:.2f} ms (same k), "
          f"{layered * 1e3:.2f} ms (two layers, new moduli)")
    print(f"plan: one flip {one * 1e3:.2f} ms, up to 3 flips {three * 1e3:.2f} ms")
    for name, err in model_check().items():
        print(f"model vs simulator, flips at 50 and 90 mm, {name}: max |error| {err * 1e3:.3f} mm")
    keys = {
        "lumped": "fixed probe at 40 mm: max |published - true| tip after 60 mm, lumped model",
        "memory": "  ... path-memory model",
        "layers": "  ... path-memory model, layer boundary searched (BIC)",
        "none": "|tip| at 140 mm, no flip",
        "one40": "one flip planned at 40 mm",
        "replan40": "  ... replanned every 10 mm",
        "one30": "one flip planned at 30 mm",
        "replan30": "  ... replanned every 10 mm",
        "layers30": "  ... replanned every 10 mm, layer boundary searched",
    }
    rows = {}
    flips_used = []
    for name, preset, tissue, probe_rng, sub in insertions(args.seed, n):
        per = rows.setdefault(name, {k: [] for k in keys})
        ins0 = simulate(preset.needle, tissue)
        lum, mem, lay = fixed_probe(preset, ins0, probe_rng)
        vals = [lum, mem, lay, abs(ins0.tip_lateral[-1])]
        for at in (0.040, 0.030):
            seed = sub.integers(2**32)  # the same measurements with and without replanning
            vals.append(steer(preset, tissue, ins0, np.random.default_rng(seed), at)[0])
            off, made = steer(preset, tissue, ins0, np.random.default_rng(seed), at, replan_every=0.010)
            vals.append(off)
            flips_used.append(len(made))
            if at == 0.030:  # from 40 mm the first flip is made at once (the band's end): nothing left to decide
                vals.append(steer(preset, tissue, ins0, np.random.default_rng(seed), at, replan_every=0.010,
                                  layered=True)[0])
        for k, v in zip(keys, vals):
            per[k].append(v)
        print(f"  {name} insertion {len(per['none'])}: " + " ".join(f"{v * 1e3:.3f}" for v in vals), flush=True)
    rows["all"] = {k: [v for r in rows.values() for v in r[k]] for k in keys}
    print("median / max over the insertions, mm:", "  ".join(f"{name}" for name in rows))
    for k, label in keys.items():
        cells = "  ".join(f"{np.median(r[k]) * 1e3:.2f} / {np.max(r[k]) * 1e3:.2f}" for r in rows.values())
        print(f"{label:<80} {cells}")
    print(f"no flip, min: {min(rows['all']['none']) * 1e3:.2f} mm")
    print(f"flips made with replanning: {np.bincount(flips_used).tolist()} (insertions with 0, 1, 2, … flips)")


if __name__ == "__main__":
    main()
