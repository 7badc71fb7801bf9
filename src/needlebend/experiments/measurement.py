"""Measured deflections against the truth: how good the dataset's own measurements are.

Where a dataset has the truth (simulations), each measured deflection column
(``tip_deflection_mm``, ``us_tip_deflection_mm``, ``camera_tip_deflection_mm``
against ``true_tip_deflection_mm``; ``probe_deflection_mm`` against
``true_probe_deflection_mm``) is compared over all insertions: frames expected
(those with an image when the metadata's ``images`` block names the column,
else those with a truth), frames measured, and the median, 95th percentile and
maximum of |measured − truth|, the mean (bias) and the RMS of measured − truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dataset import Dataset

__all__ = ["MEASURED_COLUMNS", "MeasurementRow", "measurement_errors"]

#: Measured deflection columns and the truth each is compared with (InsertionData attributes).
MEASURED_COLUMNS = (
    ("tip_deflection_mm", "tip_deflection", "true_tip_deflection"),
    ("us_tip_deflection_mm", "us_tip_deflection", "true_tip_deflection"),
    ("camera_tip_deflection_mm", "camera_tip_deflection", "true_tip_deflection"),
    ("probe_deflection_mm", "probe_deflection", "true_probe_deflection"),
)


@dataclass(frozen=True)
class MeasurementRow:
    """One measured column against its truth over all insertions; lengths in m (NaN when nothing was measured).

    Attributes
    ----------
    column : str
    source : str
        The image column it was measured from, or "".
    expected, measured : int
        Frame counts.
    median, p95, max : float
        Of |measured − truth|.
    bias, rms : float
        Mean and RMS of measured − truth.
    """

    column: str
    source: str
    expected: int
    measured: int
    median: float
    p95: float
    max: float
    bias: float
    rms: float


def measurement_errors(ds: Dataset) -> tuple[MeasurementRow, ...]:
    """One :class:`MeasurementRow` per measured column that has a truth in every insertion (module docstring)."""
    from_images = {v.get("deflection_column"): k for k, v in ds.metadata.get("images", {}).items()}
    out = []
    for column, attr, truth_attr in MEASURED_COLUMNS:
        pairs = [(getattr(ins, attr), getattr(ins, truth_attr), ins) for ins in ds.insertions]
        if any(m is None or t is None for m, t, _ in pairs):
            continue
        source = from_images.get(column, "")
        errs, expected = [], 0
        for m, t, ins in pairs:
            if source and source in ins.images:
                has = np.array([p is not None for p in ins.images[source]]) & np.isfinite(t)
            else:
                has = np.isfinite(t)
            expected += int(has.sum())
            ok = has & np.isfinite(m)
            errs.append(m[ok] - t[ok])
        e = np.concatenate(errs) if errs else np.empty(0)
        a = np.abs(e)
        if a.size:
            stats = (float(np.median(a)), float(np.percentile(a, 95)), float(a.max()), float(e.mean()),
                     float(np.sqrt(np.mean(e * e))))
        else:
            stats = (math.nan,) * 5
        out.append(MeasurementRow(column, source, expected, int(e.size), *stats))
    return tuple(out)
