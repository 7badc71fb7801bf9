"""From a recording to an estimate: the virtual sensor's and the tip load's processing steps, in one place.

The virtual sensor (Lehmann et al.) runs, in this order:

1. **flip** the force and/or moment when the sensor was mounted the other way;
2. **tare**: subtract the mean of the samples before tissue contact
   (:func:`~needlebend.sensing.recordings.remove_tare`); ``tare=None`` (auto)
   tares only when the recording has such samples;
3. **smooth** force and moment with a Savitzky–Golay filter of order 2, as
   Lehmann et al. smooth their data (§IV). On by default: the paper gives no
   window, so the default window spans :data:`SMOOTH_SPAN_S` = 0.1 s of
   samples (:func:`default_smoothing_window`: the odd number of samples
   nearest to 0.1 s × the sample rate, at least order + 3 = 5, at most the
   recording); 0.1 s is 2–6 mm of insertion at the papers' 20–60 mm/s;
4. **estimate** the tip deflection
   (:func:`~needlebend.sensing.virtual_sensor.estimate_tip_deflection`);
5. **compare** with a measured deflection when the recording carries one
   (a column named in :data:`TRUTH_COLUMNS`, mm).

The tip-load identification (Rossa et al. §V-C) runs steps 1–2 on each axial
recording (:func:`prepare_axial`) before
:func:`~needlebend.sensing.tip_load.identify_tip_load`.
SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .._checks import check_nonnegative, check_positive
from .recordings import AxialForceRecording, ForceTorqueRecording, Tare, remove_tare, smooth, tare_skip_note
from .virtual_sensor import VirtualSensorResult, estimate_tip_deflection

__all__ = [
    "SMOOTH_SPAN_S",
    "SMOOTH_ORDER",
    "TRUTH_COLUMNS",
    "TruthError",
    "VirtualSensorRun",
    "default_smoothing_window",
    "tare_auto",
    "check_depth_within",
    "run_virtual_sensor",
    "prepare_axial",
]

#: Time spanned by the default Savitzky–Golay window, s.
SMOOTH_SPAN_S = 0.1
#: Savitzky–Golay polynomial order (Lehmann et al. §IV: order 2).
SMOOTH_ORDER = 2
#: Columns (mm) read as the measured tip deflection, first found wins.
TRUTH_COLUMNS = ("true_deflection_mm", "true_tip_deflection_mm")


def default_smoothing_window(sample_rate: float, n_samples: int, order: int = SMOOTH_ORDER) -> int | None:
    """The default Savitzky–Golay window, samples: odd, nearest to :data:`SMOOTH_SPAN_S` × ``sample_rate``.

    At least ``order + 3`` (a window that smooths) and at most ``n_samples``
    (rounded down to odd); None when the recording is too short to smooth or
    its rate is unknown.
    """
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        return None
    w = max(int(round(SMOOTH_SPAN_S * sample_rate)), order + 3)
    w += 1 - w % 2
    if w > n_samples:
        w = n_samples - (1 - n_samples % 2)
    return w if w > order + 1 else None


def tare_auto(recording, tare: bool | None):
    """Tare by the rule of the commands: ``True`` always, ``False`` never, ``None`` if there are enough pre-contact samples.

    With ``None``, a recording with fewer than ``MIN_TARE_SAMPLES`` samples
    strictly before contact is not tared: the returned Tare has
    ``n_samples=0`` and a ``note`` saying why.

    Returns
    -------
    (recording, Tare or None)
    """
    if tare is False:
        return recording, None
    if tare is None:  # auto: too few samples strictly before contact -> no tare, and a note saying so
        note = tare_skip_note(recording)
        if note is not None:
            return recording, Tare(0.0, 0.0, 0, note)
    return remove_tare(recording)


def check_depth_within(recording: ForceTorqueRecording, needle_length: float) -> None:
    """Refuse a recording that inserts deeper than the needle is long (the error names the row)."""
    over = recording.depth > needle_length * (1 + 1e-12)
    if over.any():
        i = int(np.flatnonzero(over)[0])
        raise ValueError(
            f"depth_mm at row {recording.rows[i]} must be <= the needle length {needle_length * 1e3:g} mm "
            f"(got {recording.depth[i] * 1e3:g})"
        )


@dataclass(frozen=True)
class TruthError:
    """The estimate against a measured tip deflection, over the inserted samples (Lehmann et al. Table I).

    Attributes
    ----------
    column : str
        The recording's column it was read from.
    mean_absolute : float
        MAE = mean |δ − δ̂|, m.
    max_absolute : float
        m.
    final : float
        δ̂ − δ at the last sample, m.
    n_samples : int
    """

    column: str
    mean_absolute: float
    max_absolute: float
    final: float
    n_samples: int


@dataclass(frozen=True, eq=False)
class VirtualSensorRun:
    """Everything :func:`run_virtual_sensor` did.

    Attributes
    ----------
    recording : ForceTorqueRecording
        After flip, tare and smoothing: what the estimate used.
    tare : Tare or None
    window : int or None
        Savitzky–Golay window, samples (None: not smoothed).
    order : int
    result : VirtualSensorResult
    truth : ndarray or None
        Measured tip deflection per sample, m, when the recording carries one.
    truth_error : TruthError or None
    """

    recording: ForceTorqueRecording
    tare: Tare | None
    window: int | None
    order: int
    result: VirtualSensorResult
    truth: np.ndarray | None
    truth_error: TruthError | None


def _truth(recording: ForceTorqueRecording, result: VirtualSensorResult):
    for name in TRUTH_COLUMNS:
        if name in recording.extra:
            truth = np.asarray(recording.extra[name], dtype=float) * 1e-3
            inserted = ~np.asarray(result.not_inserted, dtype=bool)
            err = result.tip_deflection - truth
            if not inserted.any():
                return truth, None
            e = err[inserted]
            return truth, TruthError(name, float(np.mean(np.abs(e))), float(np.max(np.abs(e))), float(err[-1]),
                                     int(inserted.sum()))
    return None, None


def run_virtual_sensor(
    recording: ForceTorqueRecording,
    *,
    model: int,
    needle_length: float,
    flexural_rigidity: float,
    sensor_offset: float = 0.0,
    exact_loads: bool = False,
    min_inserted_length: float = 1e-3,
    flip_force: bool = False,
    flip_moment: bool = False,
    tare: bool | None = None,
    smooth_window: int | str | None = "auto",
    smooth_order: int = SMOOTH_ORDER,
) -> VirtualSensorRun:
    """Flip, tare, smooth and estimate (the module docstring's steps 1–5).

    Parameters
    ----------
    recording : ForceTorqueRecording
    model : {1, 2, 3}
        Load model of Lehmann et al. §II.
    needle_length, flexural_rigidity : float
        L, m, and EI, N·m².
    sensor_offset, exact_loads, min_inserted_length
        As :func:`~needlebend.sensing.virtual_sensor.estimate_tip_deflection`.
    flip_force, flip_moment : bool
        Negate F_R / M_R first.
    tare : bool or None
        See :func:`tare_auto`.
    smooth_window : int, "auto" or None
        Savitzky–Golay window in samples (odd, > ``smooth_order``); "auto":
        :func:`default_smoothing_window`; None or 0: no smoothing.
    smooth_order : int
    """
    check_positive("needle_length", needle_length, "m")
    check_nonnegative("sensor_offset", sensor_offset, "m")
    check_depth_within(recording, needle_length)
    rec = recording
    if flip_force or flip_moment:
        rec = replace(rec, force=-rec.force if flip_force else rec.force, moment=-rec.moment if flip_moment else rec.moment)
    rec, tare_info = tare_auto(rec, tare)
    window = default_smoothing_window(rec.sample_rate, len(rec), smooth_order) if smooth_window == "auto" else smooth_window
    if window:
        if window > len(rec):
            raise ValueError(f"smooth_window must be <= the {len(rec)} samples of the recording (got {window})")
        rec = smooth(rec, window, smooth_order)
    else:
        window = None
    res = estimate_tip_deflection(
        rec.force, rec.moment, rec.depth, model=model, needle_length=needle_length, flexural_rigidity=flexural_rigidity,
        sensor_offset=sensor_offset, exact_loads=exact_loads, min_inserted_length=min_inserted_length,
    )
    truth, truth_error = _truth(rec, res)
    return VirtualSensorRun(rec, tare_info, window, smooth_order, res, truth, truth_error)


def prepare_axial(recording: AxialForceRecording, *, flip_force: bool = False, tare: bool | None = None):
    """Flip and tare one axial-force recording for :func:`~needlebend.sensing.tip_load.identify_tip_load`.

    Returns
    -------
    (AxialForceRecording, Tare or None)
    """
    rec = replace(recording, force=-recording.force) if flip_force else recording
    return tare_auto(rec, tare)
