"""The lumped model's fitted tip load against the independent simulator's bevel load, for the four presets.

For each preset's nominal tissue, the cut-path simulator's shapes at 50, 80,
110 and 140 mm (every 4th point from 10 mm outside the tissue to the tip)
are fitted with Q, k0 and k1 free (``fit_observations``). Prints the
simulator's Q, the fitted Q, their ratio and the RMS misfit. Run::

    python docs/examples/effective_tip_load.py
"""

from __future__ import annotations

import numpy as np

from needlebend.experiments.presets import PAPER_NEEDLE, PRESETS, nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.model.fit import fit_observations
from needlebend.model.lumped import LumpedModel
from needlebend.model.observations import Observation, ObservationSet

DEPTHS = np.array([0.05, 0.08, 0.11, 0.14])


def main() -> None:
    model = LumpedModel(PAPER_NEEDLE)
    length = PAPER_NEEDLE.length
    print(f"{'preset':12s} {'simulator Q (N)':>16s} {'fitted Q (N)':>13s} {'ratio':>6s} {'k1':>6s} {'RMS misfit (mm)':>16s}")
    for name, preset in PRESETS.items():
        ins = simulate_insertion(PAPER_NEEDLE, nominal_tissue(preset), DEPTHS)
        obs = []
        for j, d in enumerate(ins.depth):
            axial = ins.shape_axial[j] - (length - d)
            keep = axial >= -0.01
            obs.append(Observation.shape(d, axial[keep][::4], ins.shape_lateral[j][keep][::4]))
        r = fit_observations(model, ObservationSet(tuple(obs)))
        q_sim = float(ins.tip_load[-1])
        print(f"{name:12s} {q_sim:16.3f} {r.tip_load:13.3f} {q_sim / r.tip_load:6.2f} {r.k1:6.2f} {r.residual_rms * 1e3:16.3f}")


if __name__ == "__main__":
    main()
