"""What :func:`needlebend.experiments.evaluation.evaluate` returns: one frozen row type per protocol; SI units.

The protocols and their statistics are described in
:mod:`needlebend.experiments.evaluation`; trial statistics are
:class:`needlebend.experiments.metrics.TrialStatistics` (mean, σ with ddof = 1,
σ/√n, n over the insertions whose identification succeeded).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .metrics import PathErrors, TrialStatistics

if TYPE_CHECKING:  # the settings live with the protocols
    from .evaluation_settings import EvaluationSettings

__all__ = [
    "BASELINE_METHODS",
    "COMPARISON_COLUMNS",
    "SHAPE_METHODS",
    "COMPARISON_METHODS",
    "ComparisonRow",
    "Evaluation",
    "Failure",
    "Fig11",
    "Fig11Insertion",
    "Fig12",
    "Fig12Row",
    "Fig13",
    "Fig13Row",
    "Table2",
    "ShapeRow",
    "Skipped",
    "ThresholdDepth",
    "Transfer",
    "TransferRow",
    "VirtualSensorCurves",
    "VirtualSensorRow",
]


@dataclass(frozen=True)
class Failure:
    """A failed identification, counted, not hidden.

    Attributes
    ----------
    protocol : str
        "fig11", "fig12", "transfer" or "comparison".
    insertion : str
    reason : str
    sampled_depth : float or None
        m, where the protocol sweeps it.
    method : str or None
        The comparison's method key.
    """

    protocol: str
    insertion: str
    reason: str
    sampled_depth: float | None = None
    method: str | None = None


@dataclass(frozen=True, eq=False)
class Fig11Insertion:
    """One insertion of Fig. 11: (k0, k1) from the one image at D and the whole predicted path (NaN if it failed).

    Attributes
    ----------
    id : str
    k0, k1 : float
    depth, reference, predicted, measured : ndarray
        Frame depths and deflections, m.
    observation : (float, float) or None
        (depth, deflection) used, m.
    stiffness : ndarray or None
        K + T_k of every joint, N·m/rad (Rossa et al. eq. 7).
    errors : PathErrors
    """

    id: str
    k0: float
    k1: float
    depth: np.ndarray
    reference: np.ndarray
    predicted: np.ndarray
    measured: np.ndarray
    observation: tuple | None
    stiffness: np.ndarray | None
    errors: PathErrors


@dataclass(frozen=True, eq=False)
class Fig11:
    """Rossa et al. Fig. 11: one image at D per insertion; signed error mean ± σ over insertions on the first one's depths."""

    sampled_depth: float
    insertions: tuple
    depth: np.ndarray
    mean_error: np.ndarray
    std_error: np.ndarray
    joint_arc_from_tip: np.ndarray
    #: The joints ever in tissue (weight w_k > 0 at ``tissue_depth``); the others carry only K, never T.
    joints_in_tissue: np.ndarray | None = None
    #: The deepest insertion depth of the dataset (at most the needle length), m.
    tissue_depth: float = math.nan


@dataclass(frozen=True)
class Fig12Row:
    """One sampled depth D of Fig. 12: ε_v, ε_d and the error at the final depth over the insertions, m;
    ε_v of the two baselines (:mod:`needlebend.experiments.baselines`) from the same image."""

    sampled_depth: float
    max_error: TrialStatistics
    mean_error: TrialStatistics
    end_error: TrialStatistics
    arc_max_error: TrialStatistics
    power_max_error: TrialStatistics

    @property
    def n(self) -> int:
        """Insertions whose identification succeeded."""
        return self.max_error.n


@dataclass(frozen=True)
class ThresholdDepth:
    """The smallest D from which on ``criterion`` ("max_error" = ε_v or "mean_error" = ε_d) stays below ``threshold``."""

    criterion: str
    threshold: float
    depth: float
    fraction_of_final: float

    @property
    def label(self) -> str:
        sym = {"max_error": "ε_v", "mean_error": "ε_d"}[self.criterion]
        return f"{sym} < {self.threshold * 1e3:g} mm"


@dataclass(frozen=True)
class Fig12:
    """Rossa et al. Fig. 12: error against the depth of the sampled data point."""

    rows: tuple
    thresholds: tuple
    final_depth: float

    def depth_below(self, criterion: str, threshold: float) -> float:
        """:attr:`ThresholdDepth.depth` for that criterion and threshold (NaN if it was not computed)."""
        for t in self.thresholds:
            if t.criterion == criterion and abs(t.threshold - threshold) <= 1e-12:
                return t.depth
        return math.nan


@dataclass(frozen=True)
class Table2:
    """Rossa et al. Table II over the sweep's D >= ``min_sampled_depth`` and all insertions; errors in m."""

    k0: TrialStatistics
    k1: TrialStatistics
    max_error: TrialStatistics
    mean_error: TrialStatistics
    end_error: TrialStatistics
    min_sampled_depth: float


@dataclass(frozen=True)
class TransferRow:
    """One later insertion predicted from the first one's calibration (Rossa et al. §VII)."""

    id: str
    errors: PathErrors


@dataclass(frozen=True)
class Transfer:
    """Rossa et al. §VII: calibrate on the first insertion, predict the later ones with no data of their own."""

    calibrated_on: str
    k0: float
    k1: float
    rows: tuple
    max_error: TrialStatistics
    mean_error: TrialStatistics
    end_error: TrialStatistics


@dataclass(frozen=True, eq=False)
class Fig13Row:
    """One needle of Rossa et al. Fig. 13: (k0, k1) from its own frame at the frame depth, its predicted path (m)."""

    id: str
    k0: float
    k1: float
    depth: np.ndarray
    reference: np.ndarray
    predicted: np.ndarray
    errors: PathErrors


@dataclass(frozen=True)
class Fig13:
    """Rossa et al. §VII as the paper ran it: per needle one frame at ``frame_depth`` (m) and the biological
    tissue's Q (``tip_load``, N, Table I), predicting that needle's deflection at every depth."""

    frame_depth: float
    tip_load: float
    rows: tuple
    max_error: TrialStatistics
    mean_error: TrialStatistics
    end_error: TrialStatistics


@dataclass(frozen=True, eq=False)
class VirtualSensorCurves:
    """Lehmann et al. Fig. 3: mean over insertions of the reference and of each load model's estimated tip
    deflection, m, on the first insertion's depths (NaN where no insertion has a value)."""

    depth: np.ndarray
    reference: np.ndarray
    estimates: tuple  # load models 1, 2, 3
    n: int


@dataclass(frozen=True)
class VirtualSensorRow:
    """Lehmann et al. Table I: one load model at one depth (m) over the insertions."""

    model: int
    depth: float
    mae: float
    mean_abs_deflection: float
    standard_error: float
    n: int


#: The estimators side by side (module docstring), by key.
COMPARISON_METHODS = {
    "a": "pattern search (k0, k1), one image at D",
    "b": "k0 alone (root) from one image at D, k1 from the previous insertion",
    "c": "least squares (k0, k1), fixed-probe frames z_p <= d <= D",
    "d": "least squares (k0, k1), tip frames 10 mm <= d <= D",
    "e": "virtual sensor, model 3 (force/torque only)",
    "f": "baseline: circular arc through the entry and the tip at D",
    "g": "baseline: power law from the tip at D, exponent from the other insertions",
}

#: The estimators of the baselines table, all insertions, one image at D.
BASELINE_METHODS = {
    "lumped": "lumped model, pattern search (k0, k1) on the image at D (Fig. 11)",
    "arc": "circular arc through the entry and the tip at D",
    "power law": "power law from the tip at D, exponent from the other insertions",
}

#: The estimators of the shapes table: those of :data:`BASELINE_METHODS` and the lumped model fitted to a whole shape.
SHAPE_METHODS = dict(BASELINE_METHODS, **{
    "lumped, shape": "lumped model, least squares (k0, k1) on every point of the measured shape nearest D",
})

#: Error columns of the comparison (:class:`PathErrors` fields).
COMPARISON_COLUMNS = ("past_mean", "future_mean", "end", "max")


@dataclass(frozen=True)
class ComparisonRow:
    """One estimator over insertions 2…n; ``best`` names the columns where it has the smallest mean."""

    method: str
    label: str
    n: int
    past_mean: TrialStatistics
    future_mean: TrialStatistics
    end: TrialStatistics
    max: TrialStatistics
    best: frozenset = frozenset()


@dataclass(frozen=True)
class ShapeRow:
    """One estimator on every measured shape: per-shape RMS, max and tip distance (m) over the shapes."""

    method: str
    label: str
    n: int
    rms: TrialStatistics
    max: TrialStatistics
    tip: TrialStatistics


@dataclass(frozen=True)
class Skipped:
    """A protocol that did not run, and why (one insertion, no force columns, too few depths, ...)."""

    protocol: str
    reason: str


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Everything :func:`evaluate` computed; SI units.

    Attributes
    ----------
    dataset_name : str
    settings : EvaluationSettings
    tip_load : float
        Q used, N; ``tip_load_source`` says where it came from.
    tip_load_source : str
    tip_load_std : float
        Trial σ of Q from the thin-sample recordings (NaN otherwise), N.
    reference : str
        'truth' or 'measured'.
    fig11 : Fig11
    fig12 : Fig12
    table2 : Table2
    transfer : Transfer
    virtual_sensor : tuple of VirtualSensorRow
    comparison : tuple of ComparisonRow
    failures : tuple of Failure
    measurement : tuple of MeasurementRow
    baselines : tuple of ComparisonRow
        :data:`BASELINE_METHODS` over all insertions at D, split at D.
    shapes : tuple of ShapeRow
        Predicted against measured shapes (empty without shape files).
    shape_out_of_plane_rms : float
        RMS distance of the measured 3-D shape points from their bending plane, m (NaN without).
    skipped : tuple of Skipped
    virtual_sensor_curves : VirtualSensorCurves or None
        Lehmann et al. Fig. 3 (None without force/moment columns).
    fig13 : Fig13 or None
        Rossa et al. §VII as the paper ran it (None when the final depth is not past the frame depth).
    """

    dataset_name: str
    settings: EvaluationSettings
    tip_load: float
    tip_load_source: str
    tip_load_std: float
    reference: str
    fig11: Fig11
    fig12: Fig12
    table2: Table2
    transfer: Transfer
    virtual_sensor: tuple
    comparison: tuple
    failures: tuple = ()
    measurement: tuple = field(default_factory=tuple)
    baselines: tuple = ()
    shapes: tuple = ()
    shape_out_of_plane_rms: float = math.nan
    skipped: tuple = ()
    virtual_sensor_curves: VirtualSensorCurves | None = None
    fig13: Fig13 | None = None

    def settings_dict(self) -> dict:
        return asdict(self.settings)

    def skipped_reason(self, protocol: str) -> str:
        """Why ``protocol`` did not run ("" if it ran)."""
        return next((k.reason for k in self.skipped if k.protocol == protocol), "")

    def failures_of(self, protocol: str) -> tuple:
        """The :class:`Failure` rows of one protocol."""
        return tuple(f for f in self.failures if f.protocol == protocol)


