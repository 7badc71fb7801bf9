"""How often the prediction interval holds the truth of the independent simulator.

Run: ``.venv/bin/python docs/examples/interval_coverage.py`` (about 20 s).

For each tissue preset, eight insertions are drawn with trial-to-trial variability
(:func:`needlebend.experiments.presets.sample_tissue`) and simulated with the ground-truth rod
(:func:`needlebend.experiments.simulator.simulate_insertion`). The tip deflection observed every
5 mm from 20 mm to the last frame used gets normal noise of SD 0.05 mm. k0 and k1 are
fitted by least squares, and the 95 % interval of the path at 140 mm
(:meth:`needlebend.Identification.tip_path_interval`, same SD) is checked against the
simulator's truth. The interval accounts for the measurement error only. Where it
misses, the lumped model's own error (joint stiffness, not a foundation anchored on
the cut path) is larger than the measurement part.
"""

from __future__ import annotations

import numpy as np

from needlebend import LumpedModel, identify
from needlebend.experiments.simulator import simulate_insertion
from needlebend.experiments.presets import PRESETS, sample_tissue

SD = 0.05e-3  # m
DEPTHS = np.arange(0, 141) * 1e-3  # m, 1 mm frames
INSERTIONS = 8


def coverage(preset, last_mm: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    model = LumpedModel(preset.needle, 50)
    inside, errors, widths = [], [], []
    for _ in range(INSERTIONS):
        tissue, _ = sample_tissue(preset, rng)
        truth = simulate_insertion(preset.needle, tissue, DEPTHS).tip_lateral
        frames = slice(20, last_mm + 1, 5)
        observed = truth[frames] + rng.normal(0.0, SD, DEPTHS[frames].size)
        keep = [(d, v) for d, v in zip(DEPTHS[frames], observed) if v > 0]
        try:
            fit = identify(model, preset.tip_load, keep)
        except ValueError:  # a shallow frame's noise put it out of the model's reach
            fit = identify(model, preset.tip_load, keep[1:])
        lo, hi = fit.tip_path_interval(0.14, SD)
        inside.append(lo <= truth[-1] <= hi)
        errors.append(abs(float(fit.tip_path(0.14)) - truth[-1]))
        widths.append(float(hi - lo))
    return np.mean(inside), np.median(errors) * 1e3, np.median(widths) * 1e3


def main() -> None:
    print(f"{INSERTIONS} insertions per tissue, deflection SD {SD * 1e3:g} mm, 95 % interval at 140 mm")
    print(f"{'tissue':>12} {'frames':>10} | {'coverage':>8} {'|error| median':>14} {'width median':>12}")
    for last in (60, 100):
        for name in sorted(PRESETS):
            cov, err, width = coverage(PRESETS[name], last)
            print(f"{name:>12} {f'20–{last} mm':>10} | {cov:>8.0%} {err:>11.3f} mm {width:>9.3f} mm")


if __name__ == "__main__":
    main()
