r"""The papers' evaluation protocol on a dataset (:mod:`needlebend.experiments.dataset`).

Everything is computed against a *reference* deflection: the truth when the
dataset has it (``true_tip_deflection_mm``, simulations), the measured
deflection otherwise (as the papers do: their errors are against camera or
ultrasound measurements). The estimator is the lumped model
(:class:`needlebend.LumpedModel`, n = 50 links by default) with the tip load
Q identified from the thin-sample recordings (Rossa et al. §V-C, Table I: the
mean over all the dataset's recordings), or given.

Errors (Rossa et al. §VI)
---------------------
For one insertion and one identification, e(d) = v̂(d) − v_ref(d) over the
frames 0 < d ≤ d_end (d_end the final depth):

.. math::
    ε_{max} = \max_d |e(d)|, \qquad ε_{mean} = \frac{1}{m}\sum_d |e(d)|, \qquad
    ε_{end} = |e(d_{end})|,

and over the T insertions of a tissue the paper's ε_v = (1/T) Σ_t ε_max,t and
ε_d = (1/T) Σ_t ε_mean,t, each with its standard deviation (ddof = 1). (The
the paper's ε_d sums from j = n − i_end to m; we read it as the mean over all
inserted depths, which is what its Fig. 11 row 3 shows.)

The protocols
-------------
Depths come from the data (:mod:`needlebend.experiments.evaluation_settings`):
D = 80 mm, the sweep 30 … 140 mm and Table II from 50 mm are Rossa et al.'s
fractions of their 140 mm final depth, applied to the dataset's own.

``fig11``
    Sampled depth D (80 mm of 140): per insertion, identify (k0, k1) from the one
    measured deflection at D by the paper's pattern search (Algorithm 1, eq. 14),
    predict the whole path (past and future), error versus depth; the mean and
    standard deviation of the error over the insertions; the identified
    needle–tissue stiffness K + T_k along the needle.
``fig12``
    D swept over 30 … 140 mm (5 mm steps; or the measured depths when fewer):
    per D, ε_v, ε_d, ε_end with their standard deviations over insertions,
    and ε_v of the two baselines from the same image; the smallest D from which on ε_v
    (and ε_d) stays below 2 mm and below 1 mm, also as a fraction of d_end.
``table2``
    Over the sweep's D >= 50 mm and all insertions (the paper: "for a depth
    higher than 50 mm"): mean and standard deviation of k0, k1, ε_max,
    ε_mean, ε_end.
``transfer`` (Rossa et al. §VII)
    Calibrate (k0, k1) by least squares on every measured frame of the first
    insertion (d >= 10 mm, v > 0) and predict each later insertion with no
    data of its own.
``virtual_sensor`` (Lehmann et al. Table I)
    Each load model (1–3, the paper's point loads) on the base force and
    moment (Savitzky–Golay smoothed, order 2), per insertion; MAE over
    0 < d <= 60 mm and <= 120 mm, |δ̄| and σ/√n of the reference at that depth
    (:func:`needlebend.experiments.metrics.table_one`).
``comparison``
    On the same insertions (the second onwards, so that an earlier one
    exists), each estimator at the same sampled depth D:
    (a) pattern search on (k0, k1) from the one image at D;
    (b) k0 alone (root) from that image, k1 from the previous insertion's
    least-squares calibration;
    (c) least squares on (k0, k1) from the frames of a fixed probe at plane z_p
    for z_p <= d <= D — the lumped model's shaft position at the plane against
    ``probe_deflection_mm``;
    (d) least squares on the following probe's tip frames 10 mm <= d <= D;
    (e) the virtual sensor, model 3 (no image at all);
    (f), (g) the baselines below from the one image at D.
    Errors split into the past (0 < d <= D) and the future (D < d <= d_end),
    and at d_end; the best method per column is marked.

``baselines``
    Every insertion from its one image at D by the lumped model (as Fig. 11),
    a circular arc through the entry and the tip, and a power law with the
    exponent from the other insertions (:mod:`needlebend.experiments.baselines`),
    errors split at D: what the model adds over simple geometry.
``shapes``
    Where insertions have measured shapes (:mod:`needlebend.experiments.shape_files`):
    per shape, the RMS and largest lateral distance between the predicted and
    measured shaft at the measured points and the tip error, for the same
    three estimators from the one image at D, and for the lumped model fitted
    by least squares to every point of the measured shape nearest D
    (:func:`needlebend.model.fit.fit_observations`, Q known).
``measurement``
    Where the dataset has the truth: each measured deflection column
    (``tip_deflection_mm``, ``us_tip_deflection_mm``, ``camera_tip_deflection_mm``
    against ``true_tip_deflection_mm``; ``probe_deflection_mm`` against
    ``true_probe_deflection_mm``) over all insertions: frames expected (those
    with an image when the metadata's ``images`` block names the column, else
    those with a truth), frames measured, and the median, 95th percentile and
    maximum of |measured − truth|, the mean (bias) and the RMS of
    measured − truth (:func:`measurement_errors`).

A failed identification (an observation that no k0 can reach, e.g. a noisy
deflection <= 0 at a shallow depth; a missing frame) is counted, not hidden:
its errors are NaN and every statistic reports how many insertions it used.
A protocol that cannot run (one insertion, no force/moment columns, too few
depths, no shapes) is listed in :attr:`Evaluation.skipped` with the reason.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..model.fit import fit_observations
from ..model.identification import Identification, identify, identify_fixed_plane
from ..model.lumped import LumpedModel
from ..model.observations import Observation, ObservationSet
from ..sensing.recordings import savgol
from ..sensing.tip_load import identify_tip_load
from ..sensing.virtual_sensor import estimate_tip_deflection
from .dataset import Dataset
from .baselines import Baseline, arc, power_exponent, power_law, shape_errors
from .evaluation_settings import MAX_SWEEP_DEPTHS, EvaluationSettings, measured_depths, settings_for
from . import evaluation_results as _results
from .evaluation_results import (BASELINE_METHODS, COMPARISON_COLUMNS, COMPARISON_METHODS, SHAPE_METHODS, ComparisonRow,
                                 Evaluation, Failure, Fig11, Fig11Insertion, Fig12, Fig12Row, Fig13, Fig13Row, ShapeRow, Skipped, Table2,
                                 ThresholdDepth, Transfer, TransferRow, VirtualSensorCurves, VirtualSensorRow)
from .measurement import measurement_errors
from .presets import PRESETS
from .metrics import PathErrors, errors_of_path, min_depth_below, summarize, table_one

__all__ = [  # the settings and result types are re-exported: one import for a user
    "MAX_SWEEP_DEPTHS", "measured_depths", "settings_for", "EvaluationSettings", *_results.__all__,
    "evaluate", "reference_of",
]


# ---------------------------------------------------------------------- pieces
def reference_of(ins, mode: str) -> tuple[np.ndarray, str]:
    """The reference deflection of an insertion and which it is ('truth' or 'measured')."""
    if mode in ("auto", "truth") and ins.true_tip_deflection is not None:
        return ins.true_tip_deflection, "truth"
    if mode == "truth":
        raise ValueError(f"insertion {ins.id}: reference 'truth' needs the column true_tip_deflection_mm")
    return ins.tip_deflection, "measured"


def _tip_load(ds: Dataset, st: EvaluationSettings) -> tuple[float, str, float]:
    if st.tip_load is not None:
        return float(st.tip_load), "given", math.nan
    recs = [ins.axial for ins in ds.insertions if ins.axial is not None]
    if recs:
        thin = ds.metadata["thin_sample"]
        beta = ds.bevel_angle
        if beta is None:
            raise ValueError("needle.bevel_angle_deg is needed to turn the thin-sample axial force into Q = P/tan β")
        summary = identify_tip_load(recs, thickness=thin["thickness_mm"] * 1e-3, bevel_angle=beta)
        return summary.transverse_load, f"thin-sample recordings ({len(recs)} trials, Rossa et al. eq. 15)", summary.transverse_load_std
    q = ds.metadata["tissue"].get("tip_load_n")
    if q is None:
        raise ValueError("the tip load is unknown: give it (tip_load), tissue.tip_load_n in metadata.json, "
                         "or thin-sample recordings (axial_force_table)")
    return float(q), "metadata tissue.tip_load_n", float(ds.metadata["tissue"].get("tip_load_std_n", math.nan))


def _observation(ins, depth: float, window: float):
    """(depth, measured deflection) of the frame at ``depth`` or the nearest measured one within ``window``."""
    d, v = ins.depth, ins.tip_deflection
    ok = np.isfinite(v) & (np.abs(d - depth) <= window + 1e-12)
    if not ok.any():
        return None
    j = np.flatnonzero(ok)[np.argmin(np.abs(d[ok] - depth))]
    return float(d[j]), float(v[j])


def _one_image(model, q, ins, depth, window, k1=None) -> tuple[Identification | None, str]:
    obs = _observation(ins, depth, window)
    if obs is None:
        return None, "no measured frame near the sampled depth"
    try:
        if k1 is None:
            return identify(model, q, [obs], method="pattern-search"), ""
        return identify(model, q, [obs], k1=k1, method="root"), ""
    except ValueError as exc:
        return None, str(exc).splitlines()[0]


def _calibrate(model, q, ins, min_depth, max_depth=math.inf) -> tuple[Identification | None, str]:
    d, v = ins.depth, ins.tip_deflection
    sel = np.isfinite(v) & (d >= min_depth) & (d <= max_depth + 1e-12) & (v > 0)
    if sel.sum() < 2:
        return None, "fewer than two usable frames"
    reach = model.tip_deflection(d[sel], q, 0.0, 1.0)
    keep = v[sel] < reach
    obs = np.column_stack([d[sel][keep], v[sel][keep]])
    try:
        return identify(model, q, obs, method="least-squares"), ""
    except ValueError as exc:
        return None, str(exc).splitlines()[0]


def _fixed_probe_fit(model, q, ins, plane, max_depth, start) -> tuple[Identification | None, str]:
    """(k0, k1) by least squares on a fixed probe's shaft offsets, frames plane <= d <= max_depth
    (:func:`needlebend.model.identification.identify_fixed_plane`)."""
    if ins.probe_deflection is None or plane is None:
        return None, "no fixed-probe frames"
    d, p = ins.depth, ins.probe_deflection
    sel = np.isfinite(p) & (d >= plane) & (d <= max_depth + 1e-12)
    if sel.sum() < 3:
        return None, "fewer than three fixed-probe frames"
    try:
        return identify_fixed_plane(model, q, plane, np.column_stack([d[sel], p[sel]]), start=start), ""
    except ValueError as exc:
        return None, str(exc).splitlines()[0]


def _virtual_sensor(ds: Dataset, ins, model_number: int, window: int):
    if ins.force_y is None or ins.moment_x is None:
        return None
    f, m = ins.force_y.copy(), ins.moment_x.copy()
    ok = np.isfinite(f) & np.isfinite(m)
    if not ok.all():
        f[~ok] = np.interp(np.flatnonzero(~ok), np.flatnonzero(ok), f[ok])
        m[~ok] = np.interp(np.flatnonzero(~ok), np.flatnonzero(ok), m[ok])
    if window > 1 and f.size >= window:
        f, m = savgol(f, window, 2), savgol(m, window, 2)
    r = estimate_tip_deflection(f, m, ins.depth, model=model_number, needle_length=ds.needle.length,
                                flexural_rigidity=ds.needle.flexural_rigidity, sensor_offset=ds.sensor_offset)
    return r.tip_deflection


@dataclass(frozen=True, eq=False)
class _Context:
    """What every protocol shares: the dataset, the model, Q, the references and the one-image fits by D."""

    ds: Dataset
    settings: EvaluationSettings
    model: LumpedModel
    q: float
    refs: tuple
    fits: dict
    exponents: tuple  # the power law's exponent of each insertion's own frames (NaN if too few)

    @property
    def final_depth(self) -> float:
        return self.ds.final_depth

    def baseline(self, t: int, kind: str, depth: float) -> tuple[Baseline | None, str]:
        """The arc or power law of insertion ``t`` from its one image at ``depth`` (None and why if it cannot be made)."""
        obs = _observation(self.ds.insertions[t], depth, self.settings.observation_window)
        if obs is None:
            return None, "no measured frame near the sampled depth"
        if kind == "arc":
            return arc(*obs), ""
        others = [p for j, p in enumerate(self.exponents) if j != t and math.isfinite(p)]
        if not others:
            why = "one insertion" if len(self.exponents) == 1 else "no other insertion has two frames with v > 0"
            return None, f"{why}: no exponent from the other insertions"
        return power_law(*obs, float(np.mean(others))), ""

    def path(self, res: Identification, ins) -> np.ndarray:
        return res.tip_path(np.clip(ins.depth, 0.0, self.ds.needle.length))

    def one_image(self, depth: float) -> list:
        """Per insertion, (Identification or None, reason) of the pattern search on the one image at ``depth``."""
        return self.fits[_depth_key(depth)]


def _depth_key(depth: float) -> int:
    return int(round(depth * 1e6))  # µm: the sweep's D and the sampled D are one fit when they name one depth


def _one_image_fits(model, q, ds: Dataset, depths, window, tick) -> dict:
    """The pattern search of each insertion at each sampled depth, once per depth (Fig. 11, 12, the comparison)."""
    fits = {}
    for depth in depths:
        key = _depth_key(float(depth))
        if key in fits:
            continue
        row = []
        for ins in ds.insertions:
            row.append(_one_image(model, q, ins, float(depth), window))
            tick()
        fits[key] = row
    return fits


# ---------------------------------------------------------------------- the protocols
def fig11(cx: _Context) -> tuple[Fig11, list]:
    """Rossa et al. Fig. 11 at the sampled depth D (module docstring)."""
    D = cx.settings.sampled_depth
    d_end = cx.final_depth
    rows, failures = [], []
    for ins, (ref, _), (res, why) in zip(cx.ds.insertions, cx.refs, cx.one_image(D)):
        if res is None:
            failures.append(Failure("fig11", ins.id, why))
            nan_path = np.full(ins.depth.shape, np.nan)
            rows.append(Fig11Insertion(ins.id, math.nan, math.nan, ins.depth, ref, nan_path, ins.tip_deflection, None, None,
                                       errors_of_path(nan_path, ref, ins.depth, d_end)))
            continue
        pred = cx.path(res, ins)
        rows.append(Fig11Insertion(ins.id, res.k0, res.k1, ins.depth, ref, pred, ins.tip_deflection,
                                   tuple(res.observations[0]),
                                   cx.model.joint_stiffness + cx.model.tissue_stiffness(res.k0, res.k1),
                                   errors_of_path(pred, ref, ins.depth, d_end)))
    grid = cx.ds.insertions[0].depth
    signed = np.array([np.interp(grid, r.depth, r.predicted - r.reference, left=np.nan, right=np.nan) for r in rows])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # depths where every reference is missing stay NaN
        mean_err = np.nanmean(signed, axis=0) if np.isfinite(signed).any() else np.full(grid.shape, np.nan)
        std_err = np.nanstd(signed, axis=0, ddof=1) if len(rows) > 1 else np.full(grid.shape, np.nan)
    deepest = min(max(float(np.nanmax(i.depth)) for i in cx.ds.insertions), cx.model.needle.length)
    in_tissue = cx.model.joint_weights(deepest) > 0
    return Fig11(D, tuple(rows), grid, mean_err, std_err, cx.model.joint_arc_from_tip, in_tissue, deepest), failures


def _mean_on(grid, curves) -> np.ndarray:
    """Mean over insertions of (depth, value) curves interpolated on ``grid`` (NaN where none has a value)."""
    stack = np.full((len(curves), grid.size), np.nan)
    for row, (d, v) in zip(stack, curves):
        ok = np.isfinite(v)
        if ok.sum() > 1:  # frames without a value (dropouts) are left out, not bridged past the ends
            row[:] = np.interp(grid, d[ok], v[ok], left=np.nan, right=np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # depths where no insertion has a value stay NaN
        return np.nanmean(stack, axis=0)


def virtual_sensor_curves(cx: _Context, est: dict) -> VirtualSensorCurves | None:
    """Lehmann et al. Fig. 3: the mean reference and mean estimate of each load model over the insertions."""
    if not all(e is not None for e in est[1]):
        return None
    grid = cx.ds.insertions[0].depth
    ref = _mean_on(grid, [(i.depth, r) for i, (r, _) in zip(cx.ds.insertions, cx.refs)])
    means = tuple(_mean_on(grid, list(zip((i.depth for i in cx.ds.insertions), est[m]))) for m in (1, 2, 3))
    return VirtualSensorCurves(grid, ref, means, len(cx.ds.insertions))


def _sweep(cx: _Context) -> np.ndarray:
    st = cx.settings
    return st.sweep[st.sweep <= cx.final_depth + 1e-12]


def fig12(cx: _Context) -> tuple[Fig12, list]:
    """Rossa et al. Fig. 12: ε_v, ε_d, ε_end per sampled depth of the sweep; the depths below each threshold."""
    d_end = cx.final_depth
    rows, failures = [], []
    for D in _sweep(cx):
        errs, base = [], {"arc": [], "power law": []}
        for t, (ins, (ref, _), (res, why)) in enumerate(zip(cx.ds.insertions, cx.refs, cx.one_image(float(D)))):
            if res is None:
                failures.append(Failure("fig12", ins.id, why, sampled_depth=float(D)))
                errs.append(PathErrors(math.nan, math.nan, math.nan))
            else:
                errs.append(errors_of_path(cx.path(res, ins), ref, ins.depth, d_end))
            for kind, got in base.items():
                b, _why = cx.baseline(t, kind, float(D))
                got.append(errors_of_path(b.lateral(ins.depth), ref, ins.depth, d_end).max if b else math.nan)
        rows.append(Fig12Row(float(D), summarize([e.max for e in errs]), summarize([e.mean for e in errs]),
                             summarize([e.end for e in errs]), summarize(base["arc"]), summarize(base["power law"])))
    depths = [r.sampled_depth for r in rows]
    thresholds = []
    for thr in cx.settings.thresholds:
        for crit in ("max_error", "mean_error"):
            v = min_depth_below(depths, [getattr(r, crit).mean for r in rows], thr)
            thresholds.append(ThresholdDepth(crit, float(thr), v, v / d_end if math.isfinite(v) else math.nan))
    return Fig12(tuple(rows), tuple(thresholds), d_end), failures


def table2(cx: _Context) -> Table2:
    """Rossa et al. Table II: k0, k1 and the errors over the sweep's D >= ``table2_min_depth``, every insertion."""
    st = cx.settings
    per = {"k0": [], "k1": [], "max": [], "mean": [], "end": []}
    for D in _sweep(cx):
        if D < st.table2_min_depth - 1e-12:
            continue
        for ins, (ref, _), (res, _why) in zip(cx.ds.insertions, cx.refs, cx.one_image(float(D))):
            if res is None:
                continue
            er = errors_of_path(cx.path(res, ins), ref, ins.depth, cx.final_depth)
            for key, val in (("k0", res.k0), ("k1", res.k1), ("max", er.max), ("mean", er.mean), ("end", er.end)):
                per[key].append(val)
    return Table2(summarize(per["k0"]), summarize(per["k1"]), summarize(per["max"]), summarize(per["mean"]),
                  summarize(per["end"]), st.table2_min_depth)


#: Rossa et al. §VII (Fig. 13): one frame per needle at 40 mm (the first point visible in the prostate) ...
PAPER_SVII_FRAME_DEPTH = 0.040
#: ... and Q of the biological tissue (Table I, tissue 3), N, whatever the dataset's own Q.
PAPER_SVII_TIP_LOAD = PRESETS["biological"].layers[0].tip_load


def fig13(cx: _Context) -> tuple[Fig13 | None, list]:
    """Rossa et al. §VII as the paper ran it: each needle from its own frame at 40 mm with the biological Q."""
    if cx.final_depth <= PAPER_SVII_FRAME_DEPTH + 1e-12:
        return None, []
    rows, failures = [], []
    for ins, (ref, _) in zip(cx.ds.insertions, cx.refs):
        res, why = _one_image(cx.model, PAPER_SVII_TIP_LOAD, ins, PAPER_SVII_FRAME_DEPTH, cx.settings.observation_window)
        if res is None:
            failures.append(Failure("fig13", ins.id, why, PAPER_SVII_FRAME_DEPTH))
            continue
        pred = cx.path(res, ins)
        rows.append(Fig13Row(ins.id, res.k0, res.k1, ins.depth, ref, pred,
                             errors_of_path(pred, ref, ins.depth, cx.final_depth)))
    return Fig13(PAPER_SVII_FRAME_DEPTH, PAPER_SVII_TIP_LOAD, tuple(rows), summarize([r.errors.max for r in rows]),
                 summarize([r.errors.mean for r in rows]), summarize([r.errors.end for r in rows])), failures


def calibrations(cx: _Context, tick) -> tuple[list, list]:
    """Least squares on every measured frame of each insertion (for §VII and the comparison's method (b))."""
    out, failures = [], []
    for ins in cx.ds.insertions:
        res, why = _calibrate(cx.model, cx.q, ins, cx.settings.calibration_min_depth)
        out.append(res)
        if res is None:
            failures.append(Failure("transfer", ins.id, f"calibration: {why}"))
        tick()
    return out, failures


def transfer(cx: _Context, calib: list) -> Transfer:
    """Rossa et al. §VII: the first insertion's calibration predicts every later one."""
    base = calib[0]
    rows = []
    if base is not None:
        for ins, (ref, _) in list(zip(cx.ds.insertions, cx.refs))[1:]:
            rows.append(TransferRow(ins.id, errors_of_path(cx.path(base, ins), ref, ins.depth, cx.final_depth)))
    return Transfer(cx.ds.insertions[0].id, base.k0 if base else math.nan, base.k1 if base else math.nan, tuple(rows),
                    summarize([r.errors.max for r in rows]), summarize([r.errors.mean for r in rows]),
                    summarize([r.errors.end for r in rows]))


def virtual_sensor_estimates(cx: _Context, tick) -> dict:
    """Lehmann et al.'s estimate of every insertion for each load model (None without force/moment columns)."""
    est = {m: [] for m in (1, 2, 3)}
    for ins in cx.ds.insertions:
        for m in (1, 2, 3):
            est[m].append(_virtual_sensor(cx.ds, ins, m, cx.settings.smoothing_window))
        tick()
    return est


def virtual_sensor_table(cx: _Context, est: dict) -> tuple:
    """Lehmann et al. Table I rows (empty when a recording has no force/moment columns)."""
    rows = []
    if not all(e is not None for e in est[1]):
        return ()
    for at in cx.settings.table1_depths:
        if at > cx.final_depth + 1e-12:
            continue
        for m in (1, 2, 3):
            # frames without a reference (dropouts of a measured reference) are left out
            keep = [np.isfinite(r) & np.isfinite(e) for (r, _), e in zip(cx.refs, est[m])]
            ent = table_one([e[k] for e, k in zip(est[m], keep)], [r[k] for (r, _), k in zip(cx.refs, keep)],
                            [i.depth[k] for i, k in zip(cx.ds.insertions, keep)], at)
            rows.append(VirtualSensorRow(m, float(at), ent.mae, ent.mean_abs_deflection, ent.standard_error, ent.n_trials))
    return tuple(rows)


def comparison(cx: _Context, calib: list, vs_est: dict, tick) -> tuple[tuple, list]:
    """Every estimator of :data:`COMPARISON_METHODS` on insertions 2…n at the sampled depth D."""
    D = cx.settings.sampled_depth
    d_end = cx.final_depth
    plane = cx.ds.probe_plane_depth
    errs = {k: [] for k in COMPARISON_METHODS}
    failures = []
    fits_a = cx.one_image(D)
    for t in range(1, len(cx.ds.insertions)):
        ins, ref = cx.ds.insertions[t], cx.refs[t][0]
        prev = calib[t - 1]
        res_a, why_a = fits_a[t]
        res_b, why_b = (_one_image(cx.model, cx.q, ins, D, cx.settings.observation_window, k1=prev.k1) if prev
                        else (None, "no earlier calibration"))
        start = (res_a.k0, res_a.k1) if res_a else (prev.k0, prev.k1) if prev else None
        res_c, why_c = _fixed_probe_fit(cx.model, cx.q, ins, plane, D, start)
        res_d, why_d = _calibrate(cx.model, cx.q, ins, cx.settings.calibration_min_depth, D)
        paths = {k: (cx.path(r, ins) if r is not None else None, why)
                 for k, r, why in (("a", res_a, why_a), ("b", res_b, why_b), ("c", res_c, why_c), ("d", res_d, why_d))}
        paths["e"] = (vs_est[3][t], "no force/moment columns")
        for key, kind in (("f", "arc"), ("g", "power law")):
            b, why = cx.baseline(t, kind, D)
            paths[key] = (b.lateral(ins.depth) if b else None, why)
        for key, (path, why) in paths.items():
            errs[key].append(errors_of_path(path, ref, ins.depth, d_end, D) if path is not None else None)
            if path is None:
                failures.append(Failure("comparison", ins.id, why, method=key))
        tick()
    return _rows(COMPARISON_METHODS, errs), failures


def _rows(methods: dict, errs: dict) -> tuple:
    """:class:`ComparisonRow` per method from its :class:`PathErrors` (None: not run), the best per column marked."""
    stats = {}
    for key in methods:
        got = [e for e in errs[key] if e is not None]
        stats[key] = (len(got), {c: summarize([getattr(e, c) for e in got]) for c in COMPARISON_COLUMNS})
    best = {}
    for c in COMPARISON_COLUMNS:
        vals = [s[c].mean if n else math.inf for n, s in stats.values()]
        best[c] = list(stats)[int(np.nanargmin(vals))] if any(np.isfinite(vals)) else None
    return tuple(ComparisonRow(key, label, stats[key][0], **stats[key][1],
                               best=frozenset(c for c in COMPARISON_COLUMNS if best[c] == key))
                 for key, label in methods.items())


def baselines(cx: _Context) -> tuple[tuple, list]:
    """:data:`BASELINE_METHODS` on every insertion from its one image at D, errors split at D."""
    D, d_end = cx.settings.sampled_depth, cx.final_depth
    errs = {k: [] for k in BASELINE_METHODS}
    failures = []
    for t, (ins, (ref, _), (res, _why)) in enumerate(zip(cx.ds.insertions, cx.refs, cx.one_image(D))):
        errs["lumped"].append(errors_of_path(cx.path(res, ins), ref, ins.depth, d_end, D) if res else None)
        for kind in ("arc", "power law"):
            b, why = cx.baseline(t, kind, D)
            errs[kind].append(errors_of_path(b.lateral(ins.depth), ref, ins.depth, d_end, D) if b else None)
            if b is None:
                failures.append(Failure("baselines", ins.id, why, method=kind))
    return _rows(BASELINE_METHODS, errs), failures


def _shape_fit(cx: _Context, ins) -> Identification | None:
    """(k0, k1) by least squares on every point of the insertion's measured shape nearest D (Q known), or None."""
    D = cx.settings.sampled_depth
    sh = min(ins.shapes, key=lambda s: abs(s.depth - D))
    try:
        obs = ObservationSet((Observation.shape(sh.depth, sh.axial, sh.lateral),), source=f"insertion {ins.id}")
        return fit_observations(cx.model, obs, tip_load=cx.q)
    except ValueError:
        return None


def _lumped_shape(res: Identification, sh, length: float) -> np.ndarray:
    pred = res.shape(min(sh.depth, length))
    x = pred.axial - (length - sh.depth)  # the model's axial is from the clamp; the surface is at L - d
    return np.interp(sh.axial, x, pred.lateral)


def shapes(cx: _Context) -> tuple[tuple, float]:
    """Every measured shape against the shapes of :data:`SHAPE_METHODS` (the lumped model from the image at D
    as in Fig. 11, the baselines, and the lumped model fitted to the measured shape nearest D).

    Returns the :class:`ShapeRow` per method and the RMS distance of the measured points from their bending plane (m).
    """
    D, length = cx.settings.sampled_depth, cx.ds.needle.length
    errs = {k: [] for k in SHAPE_METHODS}
    out_of_plane = []
    for t, (ins, (res, _why)) in enumerate(zip(cx.ds.insertions, cx.one_image(D))):
        if not ins.shapes:
            continue
        made = {kind: cx.baseline(t, kind, D)[0] for kind in ("arc", "power law")}
        fitted = _shape_fit(cx, ins)
        for sh in ins.shapes:
            out_of_plane.append(sh.out_of_plane)
            for key, r in (("lumped", res), ("lumped, shape", fitted)):
                if r is not None:
                    errs[key].append(shape_errors(_lumped_shape(r, sh, length), sh.axial, sh.lateral))
            for kind, b in made.items():
                if b is not None:
                    errs[kind].append(shape_errors(b.lateral(sh.axial), sh.axial, sh.lateral))
    rows = tuple(ShapeRow(key, label, len(errs[key]), summarize([e.rms for e in errs[key]]),
                          summarize([e.max for e in errs[key]]), summarize([e.tip for e in errs[key]]))
                 for key, label in SHAPE_METHODS.items())
    w = np.concatenate(out_of_plane) if out_of_plane else np.empty(0)
    return rows, float(np.sqrt(np.mean(w * w))) if w.size else math.nan


# ---------------------------------------------------------------------- all of them
def evaluate(ds: Dataset, settings: EvaluationSettings | None = None, progress=None) -> Evaluation:
    """Run every protocol of the module docstring on a loaded dataset.

    Parameters
    ----------
    ds : Dataset
        From :func:`needlebend.experiments.dataset.load`.
    settings : EvaluationSettings, optional
    progress : callable, optional
        ``progress(done, total)`` after each unit of work.

    Returns
    -------
    Evaluation
    """
    st = settings_for(ds, settings)
    model = LumpedModel(ds.needle, n_links=st.n_links, scheme=st.scheme)
    q, q_source, q_std = _tip_load(ds, st)
    n = len(ds.insertions)
    sweep = st.sweep[st.sweep <= ds.final_depth + 1e-12]
    depths = [st.sampled_depth, *map(float, sweep)]
    total = n * (len({_depth_key(d) for d in depths}) + 2) + max(n - 1, 0)
    done = 0

    def tick():
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    refs = tuple(reference_of(ins, st.reference) for ins in ds.insertions)
    fits = _one_image_fits(model, q, ds, depths, st.observation_window, tick)
    exponents = tuple(power_exponent(i.depth, i.tip_deflection, st.calibration_min_depth) for i in ds.insertions)
    cx = _Context(ds, st, model, q, refs, fits, exponents)
    f11, fail11 = fig11(cx)
    f12, fail12 = fig12(cx)
    t2 = table2(cx)
    calib, fail_tr = calibrations(cx, tick)
    tr = transfer(cx, calib)
    f13, fail13 = fig13(cx)
    vs_est = virtual_sensor_estimates(cx, tick)
    vs_rows = virtual_sensor_table(cx, vs_est)
    vs_curves = virtual_sensor_curves(cx, vs_est)
    comp, fail_cmp = comparison(cx, calib, vs_est, tick)
    base, fail_base = baselines(cx)
    shape_rows, off_plane = shapes(cx)
    meas = measurement_errors(ds)
    skipped = _skipped(cx, f12, t2, calib, vs_rows)
    return Evaluation(ds.name, st, q, q_source, q_std, refs[0][1], f11, f12, t2, tr, vs_rows, comp,
                      tuple(fail11 + fail12 + fail_tr + fail_cmp + fail_base + fail13), meas, base,
                      shape_rows if any(r.n for r in shape_rows) else (), off_plane, skipped, vs_curves, f13)


def _skipped(cx: _Context, f12: Fig12, t2: Table2, calib: list, vs_rows: tuple) -> tuple:
    """Why each protocol that has nothing to show did not run (the report says it instead of an empty table)."""
    ds, st = cx.ds, cx.settings
    out = []
    if len(f12.rows) < 2:
        out.append(Skipped("fig12", f"too few depths: {len(f12.rows)} sampled depth with data up to the final depth "
                                    f"{ds.final_depth * 1e3:g} mm (Fig. 12 needs 2)"))
    if t2.k0.n == 0:
        out.append(Skipped("table2", f"no successful identification at a sampled depth >= {st.table2_min_depth * 1e3:g} mm"))
    if len(ds.insertions) == 1:
        out.append(Skipped("transfer", "one insertion: the calibration on the first has no later insertion to predict"))
        out.append(Skipped("comparison", "one insertion: methods (b) and the baselines' exponent need an earlier or "
                                         "another insertion"))
    elif calib[0] is None:
        out.append(Skipped("transfer", f"the calibration on insertion {ds.insertions[0].id} failed (see the failures)"))
    missing = [i.id for i in ds.insertions if i.force_y is None or i.moment_x is None]
    if missing:
        out.append(Skipped("virtual_sensor", f"no force_y_n and moment_x_nm columns (insertion {', '.join(missing[:5])}"
                                             f"{' …' if len(missing) > 5 else ''})"))
    elif not vs_rows:
        out.append(Skipped("virtual_sensor", "every Table I depth lies beyond the final depth "
                                             f"{ds.final_depth * 1e3:g} mm"))
    if not any(i.shapes for i in ds.insertions):
        out.append(Skipped("shapes", "no shape files (insertions[].shapes in metadata.json)"))
    return tuple(out)
