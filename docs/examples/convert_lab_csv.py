"""Convert a plain lab CSV into a needlebend experiment folder.

A lab logs one CSV per insertion in its own layout, e.g. (depth in mm, tip in
mm from the camera, force in N, moment in N·mm, comma-separated)::

    Depth (mm),Tip (mm),Fy (N),Mx (N*mm)
    0.0,0.00,0.001,0.02
    1.0,0.01,0.004,0.35
    ...

This script maps the columns onto the dataset's unit-named columns, converts
N·mm to N·m, writes the metadata (needle, tissue, sensor offset, probe, pixel
spacing) and validates the result. Run::

    python docs/examples/convert_lab_csv.py LAB_FOLDER OUT_FOLDER [--force]

with LAB_FOLDER holding ``insertion_*.csv``; then ``needlebend check OUT_FOLDER``
and ``needlebend evaluate OUT_FOLDER --out REPORT`` (with ``--tip-load-n`` if
the lab has no thin-sample recordings and the metadata gives no tip load).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from needlebend.experiments import dataset

#: lab header → (dataset column, factor from the lab's unit to the dataset's)
COLUMN_MAP = {
    "Depth (mm)": ("depth_mm", 1.0),
    "Tip (mm)": ("tip_deflection_mm", 1.0),
    "Fy (N)": ("force_y_n", 1.0),
    "Mx (N*mm)": ("moment_x_nm", 1e-3),
}

METADATA = {
    "name": "gelatin phantom, lab run 1",
    "description": "Converted from the lab's CSV logs",
    "needle": {"length_mm": 200.0, "outer_radius_mm": 0.635, "inner_radius_mm": 0.5, "youngs_modulus_gpa": 200.0,
               "bevel_angle_deg": 20.0, "gauge": 18},
    "tissue": {"name": "gelatin", "layers": [{"name": "gelatin", "start_mm": 0.0}], "tip_load_n": 3.136, "tip_load_std_n": 0.234},
    "final_depth_mm": 140.0,
    "sensor": {"offset_mm": 12.0, "model": "6-DOF F/T sensor"},
    "measurement": {"source": "camera", "pixel_spacing_mm": 0.2},
    "probe": {"mode": "follow", "pixel_spacing_mm": [0.1, 0.1]},
    "camera": {"pixel_spacing_mm": 0.2, "distance_mm": 300.0},
}


def read_lab_csv(path: Path) -> dict:
    """Columns of one lab file in dataset units; empty or 'NA' cells become NaN."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    missing = [h for h in COLUMN_MAP if rows and h not in rows[0]]
    if not rows or missing:
        raise SystemExit(f"{path}: missing columns {missing or list(COLUMN_MAP)}")
    out = {}
    for lab, (name, factor) in COLUMN_MAP.items():
        vals = [float(r[lab]) if r[lab].strip() not in ("", "NA") else np.nan for r in rows]
        out[name] = np.asarray(vals) * factor
    # the format wants strictly increasing depths: average frames logged at the same depth
    depth, inverse = np.unique(out["depth_mm"], return_inverse=True)
    merged = {"depth_mm": depth}
    for k, v in out.items():
        if k != "depth_mm":
            ok = np.isfinite(v)
            total, count = np.bincount(inverse, np.where(ok, v, 0.0)), np.bincount(inverse, ok)
            merged[k] = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return merged


def convert(lab_folder, out_folder, force: bool = False) -> Path:
    files = sorted(Path(lab_folder).glob("insertion_*.csv"))
    if not files:
        raise SystemExit(f"{lab_folder}: no insertion_*.csv files")
    tables = [dataset.InsertionTable(f.stem.removeprefix("insertion_"), read_lab_csv(f)) for f in files]
    return dataset.write(out_folder, METADATA, tables, force=force)


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4):
        raise SystemExit(__doc__)
    print(convert(sys.argv[1], sys.argv[2], force=sys.argv[3:] == ["--force"]))
