"""Settings of the evaluation (:func:`needlebend.experiments.evaluation.evaluate`), and the depths read from a dataset.

Rossa et al. evaluate 140 mm insertions with the sampled depth D = 80 mm, Fig. 12's sweep
30 … 140 mm by 5 mm and Table II over D >= 50 mm; Lehmann et al.'s Table I is at 60 and 120 mm.
A depth left None here is read from the dataset by :func:`settings_for`: the same fractions of the
dataset's final depth (so a 140 mm dataset gets exactly the papers' depths, a 90 mm one its own),
snapped to the measured depths where the data have fewer than the papers' grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .dataset import Dataset

__all__ = ["MAX_SWEEP_DEPTHS", "EvaluationSettings", "measured_depths", "settings_for"]


#: At most this many sampled depths in Fig. 12's sweep (each costs one pattern search per insertion).
MAX_SWEEP_DEPTHS = 1000


@dataclass(frozen=True)
class EvaluationSettings:
    """Settings of :func:`evaluate` (all recorded in the report); a depth left None is read from the data.

    Attributes
    ----------
    sampled_depth : float or None
        D of Fig. 11, the baselines and the comparison, m; None: the measured depth nearest 4/7 of
        the final depth (80 mm of Rossa et al.'s 140).
    sweep_start, sweep_stop, sweep_step : float or None
        Fig. 12's sampled depths, m (all three or none); None: from 3/14 to 14/14 of the final depth in
        steps of 1/28 (30 … 140 mm by 5 mm for 140 mm), or the measured depths themselves in that range
        when the data have fewer (a few shapes at 75–90 mm).
    sweep_depths : tuple of float
        Explicit sampled depths, m, instead of the range (what the data rule above may choose).
    table2_min_depth : float or None
        Table II averages over sampled depths >= this, m; None: 5/14 of the final depth (50 of 140 mm).
    n_links : int
    scheme : str
        Lumped model (:class:`needlebend.LumpedModel`).
    reference : {"auto", "truth", "measured"}
    tip_load : float or None
        Q, N; None: from the thin-sample recordings, else metadata ``tissue.tip_load_n``.
    thresholds : tuple of float
        Error thresholds of Fig. 12, m.
    observation_window : float
        A missing frame at D is replaced by the nearest measured frame within this, m.
    calibration_min_depth : float
        Frames used by least-squares calibrations (and the power law's exponent) start here, m.
    smoothing_window : int
        Savitzky–Golay window (frames) for the virtual sensor's force and moment; 1 for none.
    table1_depths : tuple of float or None
        Lehmann et al. Table I depths, m; None: 3/7 and 6/7 of the final depth (60 and 120 of 140 mm).
    """

    sampled_depth: float | None = None
    sweep_start: float | None = None
    sweep_stop: float | None = None
    sweep_step: float | None = None
    sweep_depths: tuple = ()
    table2_min_depth: float | None = None
    n_links: int = 50
    scheme: str = "hencky"
    reference: str = "auto"
    tip_load: float | None = None
    thresholds: tuple = (2e-3, 1e-3)
    observation_window: float = 2e-3
    calibration_min_depth: float = 0.010
    smoothing_window: int = 9
    table1_depths: tuple | None = None

    def __post_init__(self):
        if self.reference not in ("auto", "truth", "measured"):
            raise ValueError(f"reference must be 'auto', 'truth' or 'measured' (got {self.reference!r})")
        for name in ("sampled_depth", "sweep_start", "sweep_stop", "sweep_step", "table2_min_depth"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0 m (got {v!r})")
        if all(getattr(self, n) is not None for n in ("sweep_start", "sweep_stop", "sweep_step")):
            if self.sweep_stop < self.sweep_start:
                raise ValueError(f"sweep_stop must be >= sweep_start (got {self.sweep_stop:g} < {self.sweep_start:g})")
            n = (self.sweep_stop - self.sweep_start) / self.sweep_step + 1
            if n > MAX_SWEEP_DEPTHS:
                least = (self.sweep_stop - self.sweep_start) / (MAX_SWEEP_DEPTHS - 1)
                raise ValueError(f"sweep_step must be >= {least:g} m for this sweep, at most {MAX_SWEEP_DEPTHS} sampled depths "
                                 f"(got {self.sweep_step:g})")
        if len(self.sweep_depths) > MAX_SWEEP_DEPTHS or not all(math.isfinite(v) and v > 0 for v in self.sweep_depths):
            raise ValueError(f"sweep_depths must be at most {MAX_SWEEP_DEPTHS} depths > 0 m")
        if self.smoothing_window < 1 or (self.smoothing_window > 1 and self.smoothing_window % 2 == 0):
            raise ValueError(f"smoothing_window must be 1 or an odd integer >= 3 (got {self.smoothing_window!r})")

    @property
    def resolved(self) -> bool:
        """Every depth is set (:func:`settings_for` fills the rest from a dataset)."""
        return (self.sampled_depth is not None and self.table2_min_depth is not None and self.table1_depths is not None
                and (bool(self.sweep_depths) or self.sweep_step is not None))

    @property
    def sweep(self) -> np.ndarray:
        """Fig. 12's sampled depths, m."""
        if self.sweep_depths:
            return np.asarray(self.sweep_depths, dtype=float)
        if self.sweep_step is None:
            raise ValueError("the sweep is read from the data: use settings_for(dataset, settings)")
        n = int(math.floor((self.sweep_stop - self.sweep_start) / self.sweep_step + 1e-9))
        return self.sweep_start + self.sweep_step * np.arange(n + 1)


def measured_depths(ds: Dataset) -> np.ndarray:
    """Depths (m, > 0) with a measured tip deflection in at least one insertion, sorted, to 1 µm."""
    got = [np.round(ins.depth[np.isfinite(ins.tip_deflection) & (ins.depth > 0)], 6) for ins in ds.insertions]
    return np.unique(np.concatenate(got)) if got else np.empty(0)


def settings_for(ds: Dataset, settings: EvaluationSettings | None = None) -> EvaluationSettings:
    """``settings`` with every depth left None read from the dataset (the rules of :class:`EvaluationSettings`).

    The fractions are Rossa et al.'s protocol on their 140 mm insertions (D = 80 mm, the sweep
    30 … 140 mm by 5 mm, Table II from 50 mm) and Lehmann et al.'s Table I depths (60, 120 mm),
    scaled to the dataset's final depth F, so a 140 mm dataset gets exactly the papers' depths.
    """
    st = settings or EvaluationSettings()
    if st.resolved:
        return st
    f = ds.final_depth
    measured = measured_depths(ds)
    measured = measured[measured <= f + 1e-9]
    change: dict = {}
    start, step = round(3.0 * f / 14.0, 6), round(f / 28.0, 6)
    partial = [st.sweep_start, st.sweep_stop, st.sweep_step]
    if not st.sweep_depths and any(v is not None for v in partial):  # the missing ones from the data
        change.update(sweep_start=st.sweep_start if st.sweep_start is not None else start,
                      sweep_stop=st.sweep_stop if st.sweep_stop is not None else f,
                      sweep_step=st.sweep_step if st.sweep_step is not None else step)
    elif not st.sweep_depths:
        grid = start + step * np.arange(int(math.floor((f - start) / step + 1e-9)) + 1)
        in_range = measured[measured >= start - st.observation_window]
        if len(in_range) >= len(grid):
            change.update(sweep_start=start, sweep_stop=float(grid[-1]), sweep_step=step)
        else:  # fewer measured depths than grid points: the measured depths themselves
            change["sweep_depths"] = tuple(float(v) for v in (in_range if len(in_range) else measured))
    if st.sampled_depth is None:
        target = 4.0 * f / 7.0
        change["sampled_depth"] = float(measured[np.argmin(np.abs(measured - target))]) if measured.size else round(target, 6)
    if st.table2_min_depth is None:
        change["table2_min_depth"] = round(5.0 * f / 14.0, 6)
    if st.table1_depths is None:
        change["table1_depths"] = (round(3.0 * f / 7.0, 6), round(6.0 * f / 7.0, 6))
    return replace(st, **change)  # replace() runs the checks of __post_init__ on the completed settings
