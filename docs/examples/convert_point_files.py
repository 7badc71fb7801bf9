"""Convert a folder of per-depth 3-D point files (a stereo camera, a tracker) into a needlebend dataset.

The lab's folder holds one sub-folder per insertion and in it one text file per insertion depth,
named by the depth in mm, each line one point ``x y z`` of the needle in mm::

    points/01/075.txt  points/01/080.txt  ...  points/02/075.txt ...  points/reference.txt

``reference.txt`` (optional) holds points of the straight needle before the insertion: the
reference axis is fitted to it; without it, set ``METADATA["axis"]``. Run::

    python docs/examples/convert_point_files.py POINTS OUT [--force]

then ``needlebend check OUT`` and ``needlebend evaluate OUT --out REPORT``. To try it without lab
data, ``--make-example POINTS`` first writes such a folder: three insertions of a 90 mm, 0.9 mm steel
needle bending in a tilted plane, shapes at 75–90 mm, from the lumped model with small noise.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from needlebend import LumpedModel, Needle
from needlebend.experiments.convert import convert_point_files

#: Edit for the lab: the needle, the tissue and its tip load, what measured the shapes.
METADATA = {
    "name": "stereo-camera shapes, 90 mm needle",
    "needle": {"length_mm": 90.0, "outer_radius_mm": 0.45, "inner_radius_mm": 0.0, "youngs_modulus_gpa": 200.0},
    "tissue": {"name": "phantom", "tip_load_n": 0.8},
    "measurement": {"source": "camera", "instrument": "stereo-camera"},
    "shapes": {"instrument": "stereo-camera", "planarity_tolerance_mm": 0.5},
}


def make_example(points: Path, seed: int = 1) -> Path:
    """Write an example points folder (module docstring); returns it."""
    rng = np.random.default_rng(seed)
    nd = METADATA["needle"]
    needle = Needle(nd["length_mm"] * 1e-3, nd["youngs_modulus_gpa"] * 1e9, nd["outer_radius_mm"] * 1e-3, 0.0)
    model = LumpedModel(needle, 50)
    entry = np.array([12.0, -4.0, 250.0])  # mm, in the cameras' frame
    u = np.array([0.1, 0.2, -1.0]) / np.linalg.norm([0.1, 0.2, -1.0])
    n = np.cross(u, [1.0, 0.0, 0.0])
    n /= np.linalg.norm(n)
    points.mkdir(parents=True, exist_ok=True)
    ref = entry + np.outer(np.linspace(-40.0, 0.0, 15), u) + rng.normal(0, 0.02, (15, 3))
    np.savetxt(points / "reference.txt", ref, fmt="%.4f", header="straight needle before insertion, x y z mm")
    for k in range(3):
        folder = points / f"{k + 1:02d}"
        folder.mkdir(exist_ok=True)
        k0 = 1500.0 * (1.0 + 0.2 * k)
        for d_mm in (75.0, 80.0, 85.0, 90.0):
            d = d_mm * 1e-3
            sh = model.shape(d, METADATA["tissue"]["tip_load_n"], k0, 1.2)
            x = np.linspace(0.0, d, 30)
            v = np.interp(x + needle.length - d, sh.axial, sh.lateral)
            p = entry + np.outer(x * 1e3, u) + np.outer(v * 1e3, n) + rng.normal(0, 0.03, (30, 3))
            np.savetxt(folder / f"{d_mm:05.1f}.txt", p, fmt="%.4f", header=f"insertion {k + 1}, depth {d_mm:g} mm, x y z mm")
    return points


def main(argv: list[str]) -> None:
    if len(argv) == 2 and argv[0] == "--make-example":
        print(f"example points written to {make_example(Path(argv[1]))}")
        return
    if len(argv) not in (2, 3) or (len(argv) == 3 and argv[2] != "--force"):
        raise SystemExit(__doc__)
    out = convert_point_files(Path(argv[0]), Path(argv[1]), METADATA, force=len(argv) == 3)
    print(f"dataset written to {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
