"""Error metrics and trial statistics shared by every evaluation.

Errors follow Lehmann et al. (Fig. 3, Table I): the error of an estimate δ̂ against
the truth (measurement) δ is δ − δ̂; MAE = (1/k) Σ |δ_i − δ̂_i| over the k
samples considered. Trial statistics are the mean and the standard error
σ/√n, σ the sample standard deviation (ddof = 1) over n runs.

All functions take plain arrays in any one unit and return plain floats in
the same unit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PathErrors",
    "TableOneEntry",
    "TrialStatistics",
    "error_at_depth",
    "errors_of_path",
    "mae",
    "max_error",
    "mean_and_standard_error",
    "min_depth_below",
    "summarize",
    "table_one",
    "value_at_depth",
]


def _pair(estimate, truth) -> tuple[np.ndarray, np.ndarray]:
    e = np.asarray(estimate, dtype=float)
    t = np.asarray(truth, dtype=float)
    if e.shape != t.shape:
        raise ValueError(f"estimate and truth must have one shape (got {e.shape} and {t.shape})")
    if e.size == 0:
        raise ValueError("estimate and truth must have at least one sample (got 0)")
    for name, a in (("estimate", e), ("truth", t)):
        if not np.all(np.isfinite(a)):
            i = int(np.flatnonzero(~np.isfinite(a.ravel()))[0])
            raise ValueError(f"{name} must be finite (got {a.ravel()[i]} at sample {i})")
    return e, t


def mae(estimate, truth) -> float:
    """Mean absolute error (1/k) Σ |δ_i − δ̂_i| (Lehmann et al., §III)."""
    e, t = _pair(estimate, truth)
    return float(np.mean(np.abs(t - e)))


def max_error(estimate, truth) -> float:
    """Largest absolute error max |δ_i − δ̂_i| (Rossa et al. §VI, ε_v)."""
    e, t = _pair(estimate, truth)
    return float(np.max(np.abs(t - e)))


def value_at_depth(values, depth, at: float) -> float:
    """A signal at the first time the depth reaches ``at``, linearly interpolated.

    Parameters
    ----------
    values, depth : array_like, 1-D, one length
        Samples in recording order.
    at : float
        Depth, in the unit of ``depth``.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If the depth never reaches ``at`` or starts beyond it.
    """
    v = np.asarray(values, dtype=float).ravel()
    d = np.asarray(depth, dtype=float).ravel()
    if v.shape != d.shape or v.size == 0:
        raise ValueError(f"values and depth must be non-empty and of one length (got {v.size} and {d.size})")
    at = float(at)
    if not math.isfinite(at):
        raise ValueError(f"depth must be finite (got {at!r})")
    reached = np.flatnonzero(d >= at)
    if reached.size == 0:
        raise ValueError(f"depth must be within the recording, max {d.max():g} (got {at:g})")
    i = int(reached[0])
    if i == 0:
        if d[0] == at:
            return float(v[0])
        raise ValueError(f"depth must be within the recording, min {d[0]:g} (got {at:g})")
    d0, d1 = d[i - 1], d[i]
    w = (at - d0) / (d1 - d0)
    return float(v[i - 1] + w * (v[i] - v[i - 1]))


def error_at_depth(estimate, truth, depth, at: float) -> float:
    """Signed error δ − δ̂ where the depth first reaches ``at`` (Lehmann et al. Table I)."""
    e, t = _pair(estimate, truth)
    return value_at_depth(t - e, depth, at)


@dataclass(frozen=True)
class TrialStatistics:
    """Mean and spread of one quantity over trials.

    Attributes
    ----------
    mean : float
    std : float
        Sample standard deviation σ (ddof = 1); NaN for one trial.
    standard_error : float
        σ/√n; NaN for one trial.
    n : int
    """

    mean: float
    std: float
    standard_error: float
    n: int


def summarize(values) -> TrialStatistics:
    """Mean, σ (ddof = 1), σ/√n and n over the finite values; NaN statistics and n = 0 when there are none.

    Unlike :func:`mean_and_standard_error` it never raises: a failed trial
    (NaN) is left out and counted by ``n``.
    """
    x = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return TrialStatistics(math.nan, math.nan, math.nan, 0)
    return mean_and_standard_error(x)


def mean_and_standard_error(values) -> TrialStatistics:
    """Mean, σ (ddof = 1) and standard error σ/√n over trials (Lehmann et al. Table I)."""
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("values must hold at least one trial (got 0)")
    if not np.all(np.isfinite(x)):
        i = int(np.flatnonzero(~np.isfinite(x))[0])
        raise ValueError(f"values must be finite (got {x[i]} at trial {i})")
    n = int(x.size)
    if n == 1:
        return TrialStatistics(float(x[0]), math.nan, math.nan, 1)
    sd = float(np.std(x, ddof=1))
    return TrialStatistics(float(x.mean()), sd, sd / math.sqrt(n), n)


@dataclass(frozen=True)
class TableOneEntry:
    """One cell group of Lehmann et al. Table I: a model at one depth over n trials.

    Attributes
    ----------
    depth : float
        The depth.
    mae : float
        Mean over trials of each trial's MAE over the samples with
        0 < depth <= ``depth``.
    mean_abs_deflection : float
        |δ̄|: absolute value of the mean true deflection at ``depth``.
    standard_error : float
        σ/√n of the true deflection at ``depth`` over trials (NaN for one).
    n_trials : int
    """

    depth: float
    mae: float
    mean_abs_deflection: float
    standard_error: float
    n_trials: int


def table_one(estimates: Sequence, truths: Sequence, depths: Sequence, at: float) -> TableOneEntry:
    """Lehmann et al. Table I statistics of one model at one depth over trials.

    Parameters
    ----------
    estimates, truths, depths : sequences of 1-D arrays
        Per trial: estimated and true deflection and the depth, samples in
        recording order.
    at : float
        Depth of the table row (unit of ``depths``).

    Returns
    -------
    TableOneEntry
    """
    if not (len(estimates) == len(truths) == len(depths)) or len(estimates) == 0:
        raise ValueError(
            f"estimates, truths and depths must hold one array per trial, same count "
            f"(got {len(estimates)}, {len(truths)}, {len(depths)})"
        )
    maes, at_depth = [], []
    for e, t, d in zip(estimates, truths, depths):
        e, t = _pair(e, t)
        d = np.asarray(d, dtype=float)
        if d.shape != e.shape:
            raise ValueError(f"depths must match the deflections' shape (got {d.shape} and {e.shape})")
        sel = (d > 0) & (d <= at)
        if not sel.any():
            raise ValueError(f"depth must reach into (0, {at:g}] in every trial (got none in trial {len(maes)})")
        maes.append(mae(e[sel], t[sel]))
        at_depth.append(value_at_depth(t, d, at))
    stats = mean_and_standard_error(at_depth)
    return TableOneEntry(float(at), float(np.mean(maes)), abs(stats.mean), stats.standard_error, stats.n)


# ---------------------------------------------------------------------- one predicted path (Rossa et al. §VI)
@dataclass(frozen=True)
class PathErrors:
    """Errors of one predicted path against the reference (unit of the inputs).

    Attributes
    ----------
    max, mean, end : float
        ε_max = max_d |e(d)|, ε_mean = mean_d |e(d)|, ε_end = |e(d_end)| (Rossa et al. §VI).
    past_mean, future_mean : float
        Mean |e| over 0 < d <= D and D < d <= d_end (NaN if empty or no split).
    """

    max: float
    mean: float
    end: float
    past_mean: float = math.nan
    future_mean: float = math.nan


def errors_of_path(predicted, reference, depth, final_depth: float, split: float | None = None) -> PathErrors:
    """ε_max, ε_mean, ε_end (and past/future means about ``split``) over frames 0 < d <= final_depth.

    Frames where either array is NaN are left out; ε_end is taken at the
    deepest frame <= final_depth with a reference. No frame at all: NaN errors.
    """
    p = np.asarray(predicted, dtype=float)
    r = np.asarray(reference, dtype=float)
    d = np.asarray(depth, dtype=float)
    if not (p.shape == r.shape == d.shape):
        raise ValueError(f"predicted, reference and depth must have one shape (got {p.shape}, {r.shape}, {d.shape})")
    sel = (d > 0) & (d <= final_depth + 1e-12) & np.isfinite(p) & np.isfinite(r)
    if not sel.any():
        nan = math.nan
        return PathErrors(nan, nan, nan, nan, nan)
    e = np.abs(p[sel] - r[sel])
    ds = d[sel]
    past = fut = math.nan
    if split is not None:
        past = float(e[ds <= split].mean()) if np.any(ds <= split) else math.nan
        fut = float(e[ds > split].mean()) if np.any(ds > split) else math.nan
    return PathErrors(float(e.max()), float(e.mean()), float(e[np.argmax(ds)]), past, fut)


def min_depth_below(depths, values, threshold: float) -> float:
    """Smallest sampled depth from which on every value is below ``threshold`` (NaN if none).

    NaN values count as not below (Rossa et al. Fig. 12: the depth from which on the error stays small).
    """
    d = np.asarray(depths, dtype=float)
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return math.nan
    ok = np.isfinite(v) & (v < threshold)
    if not ok[-1]:
        return math.nan
    j = len(ok) - 1
    while j > 0 and ok[j - 1]:
        j -= 1
    return float(d[j])
