"""Write a simulated insertion as a PLUS sequence file with per-frame transforms.

What a lab records with PLUS during an insertion imaged by a transverse probe
that follows the tip (Rossa et al.): ultrasound frames and, per frame, the
poses of the needle (``NeedleToReference``: a sensor on the needle hub) and
of the probe (``ProbeToReference``). Here the insertion is the independent
cut-path simulator's (gelatin preset, 100 mm at 2 mm per frame), the frames
are rendered by the synthetic transverse generator with the needle's
cross-section at the simulated tip deflection, and the poses carry the
insertion depth along a tilted insertion axis in the tracker's frame, with
0.02 mm tracker noise per axis. Run::

    python docs/examples/plus_insertion.py insertion.mha [--force]

then follow docs/observations.md (``needlebend track-us insertion.mha --csv
tracked.csv`` and ``needlebend identify --from tracked.csv ...``). The true
tip deflections are written next to the file (``insertion_truth.csv``) to
compare with.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from needlebend.experiments.presets import PAPER_NEEDLE, PRESETS, nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.imaging.io import ImageSequence, write_plus_metafile
from needlebend.imaging.synthetic import TransverseScene, transverse_sequence

DEPTHS = np.arange(0.0, 0.1001, 0.002)  # m
SPACING = 0.1e-3  # m per pixel
SHAPE = (200, 280)  # rows, cols
NEEDLE_PX = (100.0, 80.0)  # where the unbent needle appears (x, y px)
AXIS = np.array([0.96, 0.20, -0.195])  # insertion direction in the tracker's frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the .mha file to write")
    parser.add_argument("--force", action="store_true", help="replace an existing file")
    args = parser.parse_args()
    truth_path = args.out.with_name(args.out.stem + "_truth.csv")
    for p in (args.out, truth_path):
        if p.exists() and not args.force:
            sys.exit(f"error: {p} exists; pass --force to replace it")
    ins = simulate_insertion(PAPER_NEEDLE, nominal_tissue(PRESETS["gelatin"]), DEPTHS[1:])
    tip = np.concatenate([[0.0], ins.tip_lateral])  # m, along the tip load
    rng = np.random.default_rng(0)
    centres = np.column_stack([NEEDLE_PX[0] * SPACING + tip, np.full(tip.size, NEEDLE_PX[1] * SPACING)])
    scene = TransverseScene(shape_px=SHAPE, pixel_spacing_m=SPACING)
    frames = transverse_sequence(scene, centres, rng).frames
    u = AXIS / np.linalg.norm(AXIS)
    n = DEPTHS.size
    needle = np.tile(np.eye(4), (n, 1, 1))
    needle[:, :3, 3] = np.array([120.0, -40.0, 310.0]) + np.outer(DEPTHS * 1e3, u) + rng.normal(0.0, 0.02, (n, 3))
    probe = needle.copy()
    probe[:, :3, 3] += 200.0 * u  # the probe rides with the tip, a needle length ahead of the hub
    seq = ImageSequence.make(
        frames, spacing_m=(SPACING, SPACING), timestamps_s=np.arange(n) * 0.2,
        transforms_mm={"NeedleToReference": needle, "ProbeToReference": probe},
    )
    write_plus_metafile(args.out, seq, compress=True, overwrite=args.force)
    lines = ["depth_mm,tip_deflection_mm"] + [f"{d * 1e3:.3f},{v * 1e3:.4f}" for d, v in zip(DEPTHS, tip)]
    truth_path.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out} ({n} frames) and {truth_path}")


if __name__ == "__main__":
    main()
