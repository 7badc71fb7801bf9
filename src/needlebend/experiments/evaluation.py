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
``fig11``
    Sampled depth D (80 mm): per insertion, identify (k0, k1) from the one
    measured deflection at D by the paper's pattern search (Algorithm 1, eq. 14),
    predict the whole path (past and future), error versus depth; the mean and
    standard deviation of the error over the insertions; the identified
    needle–tissue stiffness K + T_k along the needle.
``fig12``
    D swept over 30 … 140 mm (5 mm steps): per D, ε_v, ε_d, ε_end with their
    standard deviations over insertions; the smallest D from which on ε_v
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
    (e) the virtual sensor, model 3 (no image at all).
    Errors split into the past (0 < d <= D) and the future (D < d <= d_end),
    and at d_end; the best method per column is marked.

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
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import optimize

from .dataset import Dataset
from ..model.identification import identify
from ..model.lumped import LumpedModel
from .metrics import table_one
from ..sensing.recordings import savgol
from ..sensing.tip_load import identify_tip_load
from ..sensing.virtual_sensor import estimate_tip_deflection

__all__ = [
    "ChainResult",
    "EvaluationSettings",
    "Evaluation",
    "PathErrors",
    "errors_of_path",
    "evaluate",
    "image_chain",
    "measurement_errors",
    "min_depth_below",
    "reference_of",
]


@dataclass(frozen=True)
class EvaluationSettings:
    """Settings of :func:`evaluate` (all recorded in the report).

    Attributes
    ----------
    sampled_depth : float
        D of Fig. 11 and of the comparison, m.
    sweep_start, sweep_stop, sweep_step : float
        Fig. 12's sampled depths, m.
    table2_min_depth : float
        Table II averages over sampled depths >= this, m.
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
        Frames used by least-squares calibrations start here, m.
    smoothing_window : int
        Savitzky–Golay window (frames) for the virtual sensor's force and moment; 1 for none.
    table1_depths : tuple of float
        Lehmann et al. Table I depths, m.
    """

    sampled_depth: float = 0.080
    sweep_start: float = 0.030
    sweep_stop: float = 0.140
    sweep_step: float = 0.005
    table2_min_depth: float = 0.050
    n_links: int = 50
    scheme: str = "hencky"
    reference: str = "auto"
    tip_load: float | None = None
    thresholds: tuple = (2e-3, 1e-3)
    observation_window: float = 2e-3
    calibration_min_depth: float = 0.010
    smoothing_window: int = 9
    table1_depths: tuple = (0.060, 0.120)

    def __post_init__(self):
        if self.reference not in ("auto", "truth", "measured"):
            raise ValueError(f"reference must be 'auto', 'truth' or 'measured' (got {self.reference!r})")
        for name in ("sampled_depth", "sweep_start", "sweep_stop", "sweep_step"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0 m (got {v!r})")
        if self.sweep_stop < self.sweep_start:
            raise ValueError(f"sweep_stop must be >= sweep_start (got {self.sweep_stop:g} < {self.sweep_start:g})")
        if self.smoothing_window < 1 or (self.smoothing_window > 1 and self.smoothing_window % 2 == 0):
            raise ValueError(f"smoothing_window must be 1 or an odd integer >= 3 (got {self.smoothing_window!r})")

    @property
    def sweep(self) -> np.ndarray:
        n = int(math.floor((self.sweep_stop - self.sweep_start) / self.sweep_step + 1e-9))
        return self.sweep_start + self.sweep_step * np.arange(n + 1)


@dataclass(frozen=True)
class PathErrors:
    """Errors of one predicted path against the reference, m (module docstring).

    Attributes
    ----------
    max, mean, end : float
        ε_max, ε_mean, ε_end.
    past_mean, future_mean : float
        Mean |e| over 0 < d <= D and D < d <= d_end (NaN if empty).
    """

    max: float
    mean: float
    end: float
    past_mean: float = math.nan
    future_mean: float = math.nan


def errors_of_path(predicted, reference, depth, final_depth: float, split: float | None = None) -> PathErrors:
    """ε_max, ε_mean, ε_end (and past/future means) over frames 0 < d <= final_depth.

    Frames where either array is NaN are left out; ε_end is taken at the
    deepest frame <= final_depth with a reference.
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

    NaN values count as not below.
    """
    d = np.asarray(depths, dtype=float)
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v) & (v < threshold)
    if not ok[-1]:
        return math.nan
    j = len(ok) - 1
    while j > 0 and ok[j - 1]:
        j -= 1
    return float(d[j])


def reference_of(ins, mode: str) -> tuple[np.ndarray, str]:
    """The reference deflection of an insertion and which it is ('truth' or 'measured')."""
    if mode in ("auto", "truth") and ins.true_tip_deflection is not None:
        return ins.true_tip_deflection, "truth"
    if mode == "truth":
        raise ValueError(f"insertion {ins.id}: reference 'truth' needs the column true_tip_deflection_mm")
    return ins.tip_deflection, "measured"


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": math.nan, "std": math.nan, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else math.nan, "n": int(v.size)}


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Everything :func:`evaluate` computed; SI units; tables as lists of row dicts.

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
    depths : ndarray
        Frame depths of the first insertion, m (every insertion has its own in ``fig11``).
    fig11 : dict
    fig12 : dict
    table2 : dict
    transfer : dict
    virtual_sensor : list of dict
    comparison : list of dict
    failures : dict
        Failed identifications per protocol.
    measurement : list of dict
        Measured deflections against the truth (:func:`measurement_errors`).
    """

    dataset_name: str
    settings: EvaluationSettings
    tip_load: float
    tip_load_source: str
    tip_load_std: float
    reference: str
    fig11: dict
    fig12: dict
    table2: dict
    transfer: dict
    virtual_sensor: list
    comparison: list
    failures: dict = field(default_factory=dict)
    measurement: list = field(default_factory=list)

    def settings_dict(self) -> dict:
        return asdict(self.settings)


# ---------------------------------------------------------------------- pieces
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
        raise ValueError("the tip load is unknown: give it (--tip-load-n), tissue.tip_load_n in metadata.json, "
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


def _one_image(model, q, ins, depth, window, k1=None):
    obs = _observation(ins, depth, window)
    if obs is None:
        return None, "no measured frame near the sampled depth"
    try:
        if k1 is None:
            return identify(model, q, [obs], method="pattern-search"), ""
        return identify(model, q, [obs], k1=k1, method="root"), ""
    except ValueError as exc:
        return None, str(exc).splitlines()[0]


def _calibrate(model, q, ins, min_depth, max_depth=math.inf):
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


def _shaft_at_plane(model: LumpedModel, q, k0, k1, depths, plane):
    """Lumped model's lateral shaft position at tissue depth ``plane`` for each insertion depth."""
    L = model.needle.length
    out = np.empty(len(depths))
    for j, d in enumerate(depths):
        sh = model.shape(float(d), q, k0, k1)
        out[j] = np.interp(L - d + plane, sh.axial, sh.lateral)
    return out


def _fixed_probe_fit(model, q, ins, plane, max_depth, start):
    """(k0, k1) by least squares on a fixed probe's shaft offsets, frames plane <= d <= max_depth."""
    if ins.probe_deflection is None or plane is None:
        return None, "no fixed-probe frames"
    d, p = ins.depth, ins.probe_deflection
    sel = np.isfinite(p) & (d >= plane) & (d <= max_depth + 1e-12)
    if sel.sum() < 3:
        return None, "fewer than three fixed-probe frames"
    dd, pp = d[sel], p[sel]
    scale = max(float(np.max(np.abs(pp))), 1e-6)

    def residual(x):
        return (_shaft_at_plane(model, q, math.exp(x[0]), x[1], dd, plane) - pp) / scale

    x0 = [math.log(max(start[0], 1e-300)), start[1]]
    try:
        sol = optimize.least_squares(residual, x0, bounds=([x0[0] - 20.0, 0.0], [x0[0] + 20.0, 4.0]), xtol=1e-10, ftol=1e-10)
    except ValueError as exc:
        return None, str(exc).splitlines()[0]
    return (math.exp(sol.x[0]), float(sol.x[1])), ""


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


#: Measured deflection columns and the truth each is compared with (InsertionData attributes).
MEASURED_COLUMNS = (
    ("tip_deflection_mm", "tip_deflection", "true_tip_deflection"),
    ("us_tip_deflection_mm", "us_tip_deflection", "true_tip_deflection"),
    ("camera_tip_deflection_mm", "camera_tip_deflection", "true_tip_deflection"),
    ("probe_deflection_mm", "probe_deflection", "true_probe_deflection"),
)


def measurement_errors(ds: Dataset) -> list[dict]:
    """Measured deflections against the truth, per column over all insertions (module docstring).

    Returns
    -------
    list of dict
        One row per measured column that has a truth in every insertion:
        ``column``, ``source`` (the image column it was measured from, or ""),
        ``expected``, ``measured`` (frame counts), ``median``, ``p95``,
        ``max``, ``bias``, ``rms`` (m; NaN when nothing was measured).
    """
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
        nan = math.nan
        out.append({"column": column, "source": source, "expected": expected, "measured": int(e.size),
                    "median": float(np.median(a)) if a.size else nan, "p95": float(np.percentile(a, 95)) if a.size else nan,
                    "max": float(a.max()) if a.size else nan, "bias": float(e.mean()) if a.size else nan,
                    "rms": float(np.sqrt(np.mean(e * e))) if a.size else nan})
    return out


# ---------------------------------------------------------------------- one insertion, frames to prediction
@dataclass(frozen=True, eq=False)
class ChainResult:
    """The chain of :func:`image_chain` for one insertion; SI units.

    Attributes
    ----------
    insertion : str
    depth : ndarray
        Depths of the frames, m.
    truth, tracked, predicted : ndarray
        True, tracked (NaN where the needle was not found) and predicted tip deflection, m.
    observation : (float, float)
        (depth, tracked deflection) used for the identification, m.
    identification : Identification
    tip_load : float
        Q, N.
    frame : ndarray
        The frame at the observation.
    frame_spacing, frame_origin : (float, float)
        Its pixel spacing and the position of pixel (0, 0), m.
    frame_tracked, frame_truth : (float, float)
        Tracked and true needle centre in that frame, m (image coordinates).
    found_fraction : float
        Frames in which the tracker found the needle.
    timings : dict
        Seconds per step ("read", "track", "identify").
    """

    insertion: str
    depth: np.ndarray
    truth: np.ndarray
    tracked: np.ndarray
    predicted: np.ndarray
    observation: tuple
    identification: object
    tip_load: float
    frame: np.ndarray
    frame_spacing: tuple
    frame_origin: tuple
    frame_tracked: tuple
    frame_truth: tuple
    found_fraction: float
    timings: dict

    @property
    def error(self) -> np.ndarray:
        """Predicted minus true deflection, m."""
        return self.predicted - self.truth


def image_chain(ds: Dataset, insertion: int | str = 0, column: str = "us_image", sampled_depth: float = 0.040,
                tip_load: float | None = None, k1: float | None = None, n_links: int = 50, scheme: str = "hencky",
                window: float = 2e-3) -> ChainResult:
    """Transverse frames → tracked deflection → identification from one frame → predicted path, for one insertion.

    The frames of ``column`` (a transverse sequence described in the metadata's
    ``images`` block) are read back from the dataset and tracked with
    :func:`needlebend.imaging.transverse.track` from the unbent axis (``axis_mm``);
    the lateral offset is the tip deflection. (k0, k1) are identified from the
    tracked deflection at ``sampled_depth`` (the nearest tracked frame within
    ``window``) by the paper's pattern search, or k0 alone when ``k1`` is
    given; the path is predicted at every frame depth and compared with the
    truth ``true_tip_deflection_mm``.

    Parameters
    ----------
    ds : Dataset
    insertion : int or str
        Index or id.
    column : str
    sampled_depth : float
        m.
    tip_load : float, optional
        Q, N; default the metadata's ``tissue.tip_load_n`` (Rossa et al. Table I for the presets).
    k1 : float, optional
    n_links : int
    scheme : str
    window : float
        m.

    Returns
    -------
    ChainResult

    Raises
    ------
    ValueError
        No such insertion or column, no truth, no tracked frame near the
        sampled depth, or an unreachable observation (one line, naming it).
    """
    import time

    from .dataset import image_sequence
    from ..imaging.transverse import track

    if isinstance(insertion, str):
        found = [i for i in ds.insertions if i.id == insertion]
        if not found:
            raise ValueError(f"insertion must be one of {', '.join(i.id for i in ds.insertions)} (got {insertion!r})")
        ins = found[0]
    else:
        if not 0 <= insertion < len(ds.insertions):
            raise ValueError(f"insertion must be in [0, {len(ds.insertions) - 1}] (got {insertion})")
        ins = ds.insertions[insertion]
    if ins.true_tip_deflection is None:
        raise ValueError(f"insertion {ins.id}: the chain needs the column true_tip_deflection_mm")
    info = ds.metadata.get("images", {}).get(column)
    if info is None or info.get("kind") != "transverse":
        raise ValueError(f"column {column} must be described as a transverse sequence in metadata.json images")
    q = float(ds.metadata["tissue"].get("tip_load_n", math.nan)) if tip_load is None else float(tip_load)
    if not (math.isfinite(q) and q > 0):
        raise ValueError("tip load must be > 0 N: give it or set tissue.tip_load_n in metadata.json")
    t0 = time.perf_counter()
    seq, rows, frames = image_sequence(ins, column)
    spacing = seq.spacing_m or tuple(v * 1e-3 for v in info["pixel_spacing_mm"])
    axis = tuple(v * 1e-3 for v in info.get("axis_mm", (0.0, 0.0)))
    t1 = time.perf_counter()
    stack = seq.frames[frames]
    start_px = ((axis[0] - seq.origin_m[0]) / spacing[0], (axis[1] - seq.origin_m[1]) / spacing[1])
    tr = track(stack, spacing, ds.needle.outer_radius, start_px=start_px, origin_m=seq.origin_m, axis_m=axis)
    t2 = time.perf_counter()
    depth = ins.depth[rows]
    tracked = tr.deflection_m[:, 0]
    truth = ins.true_tip_deflection[rows]
    ok = np.isfinite(tracked) & (np.abs(depth - sampled_depth) <= window + 1e-12)
    if not ok.any():
        raise ValueError(f"sampled depth {sampled_depth * 1e3:g} mm: no tracked frame within {window * 1e3:g} mm")
    j = np.flatnonzero(ok)[np.argmin(np.abs(depth[ok] - sampled_depth))]
    obs = (float(depth[j]), float(tracked[j]))
    model = LumpedModel(ds.needle, n_links=n_links, scheme=scheme)
    res = identify(model, q, [obs], k1=k1, method="pattern-search" if k1 is None else "root")
    predicted = res.tip_path(np.clip(depth, 0.0, ds.needle.length))
    t3 = time.perf_counter()
    return ChainResult(
        insertion=ins.id, depth=depth, truth=truth, tracked=tracked, predicted=predicted, observation=obs,
        identification=res, tip_load=q, frame=np.asarray(stack[j]), frame_spacing=tuple(spacing),
        frame_origin=tuple(seq.origin_m), frame_tracked=(float(tr.x_m[j]), float(tr.y_m[j])),
        frame_truth=(axis[0] + float(truth[j]), axis[1]), found_fraction=float(np.mean(tr.found)),
        timings={"read": t1 - t0, "track": t2 - t1, "identify": t3 - t2},
    )


# ---------------------------------------------------------------------- the protocol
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
    st = settings or EvaluationSettings()
    model = LumpedModel(ds.needle, n_links=st.n_links, scheme=st.scheme)
    q, q_source, q_std = _tip_load(ds, st)
    d_end = ds.final_depth
    inserts = ds.insertions
    refs = [reference_of(ins, st.reference) for ins in inserts]
    ref_kind = refs[0][1]
    sweep = st.sweep[st.sweep <= d_end + 1e-12]
    total = len(inserts) * (len(sweep) + 3) + max(len(inserts) - 1, 0)
    done = 0
    failures: dict[str, list] = {"fig11": [], "fig12": [], "transfer": [], "comparison": []}

    def tick():
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    # ---- Fig. 11
    D = st.sampled_depth
    f11 = []
    for ins, (ref, _) in zip(inserts, refs):
        res, why = _one_image(model, q, ins, D, st.observation_window)
        if res is None:
            failures["fig11"].append({"insertion": ins.id, "reason": why})
            f11.append({"id": ins.id, "k0": math.nan, "k1": math.nan, "predicted": np.full(ins.depth.shape, np.nan),
                        "reference": ref, "depth": ins.depth, "errors": errors_of_path(np.nan * ref, ref, ins.depth, d_end)})
        else:
            pred = res.tip_path(np.clip(ins.depth, 0.0, ds.needle.length))
            f11.append({"id": ins.id, "k0": res.k0, "k1": res.k1, "predicted": pred, "reference": ref, "depth": ins.depth,
                        "observation": tuple(res.observations[0]), "measured": ins.tip_deflection,
                        "stiffness": model.joint_stiffness + model.tissue_stiffness(res.k0, res.k1),
                        "errors": errors_of_path(pred, ref, ins.depth, d_end)})
        tick()
    grid = inserts[0].depth
    signed = []
    for row in f11:
        e = row["predicted"] - row["reference"]
        signed.append(np.interp(grid, row["depth"], e, left=np.nan, right=np.nan))
    signed = np.array(signed)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # depths where every reference is missing stay NaN
        mean_err = np.nanmean(signed, axis=0) if np.isfinite(signed).any() else np.full(grid.shape, np.nan)
        std_err = np.nanstd(signed, axis=0, ddof=1) if len(f11) > 1 else np.full(grid.shape, np.nan)
    fig11 = {"sampled_depth": D, "insertions": f11, "depth": grid, "mean_error": mean_err, "std_error": std_err,
             "joint_arc_from_tip": model.joint_arc_from_tip}

    # ---- Fig. 12 and Table II
    rows12 = []
    per = {"k0": [], "k1": [], "max": [], "mean": [], "end": []}
    for D_ in sweep:
        mx, mn, en = [], [], []
        for ins, (ref, _) in zip(inserts, refs):
            res, why = _one_image(model, q, ins, float(D_), st.observation_window)
            if res is None:
                failures["fig12"].append({"insertion": ins.id, "sampled_depth": float(D_), "reason": why})
                mx.append(math.nan), mn.append(math.nan), en.append(math.nan)
            else:
                er = errors_of_path(res.tip_path(np.clip(ins.depth, 0.0, ds.needle.length)), ref, ins.depth, d_end)
                mx.append(er.max), mn.append(er.mean), en.append(er.end)
                if D_ >= st.table2_min_depth - 1e-12:
                    for key, val in (("k0", res.k0), ("k1", res.k1), ("max", er.max), ("mean", er.mean), ("end", er.end)):
                        per[key].append(val)
            tick()
        smx, smn, sen = _stats(mx), _stats(mn), _stats(en)
        rows12.append({"sampled_depth": float(D_), "max_error": smx["mean"], "max_error_std": smx["std"],
                       "mean_error": smn["mean"], "mean_error_std": smn["std"], "end_error": sen["mean"],
                       "end_error_std": sen["std"], "n": smx["n"]})
    ds_ = np.array([r["sampled_depth"] for r in rows12])
    minimum = {}
    for thr in st.thresholds:
        for key in ("max_error", "mean_error"):
            v = min_depth_below(ds_, [r[key] for r in rows12], thr) if rows12 else math.nan
            minimum[f"{key}<{thr * 1e3:g}mm"] = {"depth": v, "fraction_of_final": v / d_end if math.isfinite(v) else math.nan}
    fig12 = {"rows": rows12, "minimum_depth": minimum, "final_depth": d_end}
    table2 = {key: _stats(vals) for key, vals in per.items()}
    table2["min_sampled_depth"] = st.table2_min_depth

    # ---- §VII transfer, and k1 of each previous insertion
    calib = []
    for ins in inserts:
        res, why = _calibrate(model, q, ins, st.calibration_min_depth)
        calib.append(res)
        if res is None:
            failures["transfer"].append({"insertion": ins.id, "reason": f"calibration: {why}"})
        tick()
    transfer_rows = []
    base = calib[0]
    if base is not None:
        for ins, (ref, _) in list(zip(inserts, refs))[1:]:
            er = errors_of_path(base.tip_path(np.clip(ins.depth, 0.0, ds.needle.length)), ref, ins.depth, d_end)
            transfer_rows.append({"id": ins.id, "max_error": er.max, "mean_error": er.mean, "end_error": er.end})
    transfer = {"calibrated_on": inserts[0].id, "k0": base.k0 if base else math.nan, "k1": base.k1 if base else math.nan,
                "rows": transfer_rows,
                "summary": {k: _stats([r[k] for r in transfer_rows]) for k in ("max_error", "mean_error", "end_error")}}

    # ---- Lehmann et al. Table I
    vs_rows = []
    vs_est = {m: [] for m in (1, 2, 3)}
    for ins, (ref, _) in zip(inserts, refs):
        for m in (1, 2, 3):
            vs_est[m].append(_virtual_sensor(ds, ins, m, st.smoothing_window))
        tick()
    if all(e is not None for e in vs_est[1]):
        for at in st.table1_depths:
            if at > d_end + 1e-12:
                continue
            for m in (1, 2, 3):
                # frames without a reference (dropouts of a measured reference) are left out
                keep = [np.isfinite(r) & np.isfinite(e) for (r, _), e in zip(refs, vs_est[m])]
                ent = table_one([e[k] for e, k in zip(vs_est[m], keep)], [r[k] for (r, _), k in zip(refs, keep)],
                                [i.depth[k] for i, k in zip(inserts, keep)], at)
                vs_rows.append({"model": m, "depth": at, "mae": ent.mae, "mean_abs_deflection": ent.mean_abs_deflection,
                                "standard_error": ent.standard_error, "n": ent.n_trials})

    # ---- side-by-side comparison on insertions 2..n
    plane = ds.probe_plane_depth
    methods = {
        "a": "pattern search (k0, k1), one image at D",
        "b": "k0 alone (root) from one image at D, k1 from the previous insertion",
        "c": "least squares (k0, k1), fixed-probe frames z_p <= d <= D",
        "d": "least squares (k0, k1), tip frames 10 mm <= d <= D",
        "e": "virtual sensor, model 3 (force/torque only)",
    }
    errs = {k: [] for k in methods}
    for t in range(1, len(inserts)):
        ins, ref = inserts[t], refs[t][0]
        depth = np.clip(ins.depth, 0.0, ds.needle.length)
        res_a, why = _one_image(model, q, ins, D, st.observation_window)
        errs["a"].append(errors_of_path(res_a.tip_path(depth), ref, ins.depth, d_end, D) if res_a else None)
        if res_a is None:
            failures["comparison"].append({"insertion": ins.id, "method": "a", "reason": why})
        prev = calib[t - 1]
        res_b, why = (_one_image(model, q, ins, D, st.observation_window, k1=prev.k1) if prev else (None, "no earlier calibration"))
        errs["b"].append(errors_of_path(res_b.tip_path(depth), ref, ins.depth, d_end, D) if res_b else None)
        if res_b is None:
            failures["comparison"].append({"insertion": ins.id, "method": "b", "reason": why})
        start = (res_a.k0, res_a.k1) if res_a else (prev.k0, prev.k1) if prev else (1.0, 1.5)
        fit_c, why = _fixed_probe_fit(model, q, ins, plane, D, start)
        if fit_c is not None:
            errs["c"].append(errors_of_path(model.tip_deflection(depth, q, *fit_c), ref, ins.depth, d_end, D))
        else:
            errs["c"].append(None)
            failures["comparison"].append({"insertion": ins.id, "method": "c", "reason": why})
        res_d, why = _calibrate(model, q, ins, st.calibration_min_depth, D)
        errs["d"].append(errors_of_path(res_d.tip_path(depth), ref, ins.depth, d_end, D) if res_d else None)
        if res_d is None:
            failures["comparison"].append({"insertion": ins.id, "method": "d", "reason": why})
        vs = vs_est[3][t]
        errs["e"].append(errors_of_path(vs, ref, ins.depth, d_end, D) if vs is not None else None)
        if vs is None:
            failures["comparison"].append({"insertion": ins.id, "method": "e", "reason": "no force/moment columns"})
        tick()
    comparison = []
    for key, label in methods.items():
        got = [e for e in errs[key] if e is not None]
        row = {"method": key, "label": label, "n": len(got)}
        for col in ("past_mean", "future_mean", "end", "max"):
            s = _stats([getattr(e, col) for e in got])
            row[col], row[col + "_std"] = s["mean"], s["std"]
        comparison.append(row)
    for col in ("past_mean", "future_mean", "end", "max"):
        vals = [r[col] if r["n"] else math.inf for r in comparison]
        best = int(np.nanargmin(vals)) if any(np.isfinite(vals)) else None
        for i, r in enumerate(comparison):
            r[col + "_best"] = i == best
    return Evaluation(ds.name, st, q, q_source, q_std, ref_kind, fig11, fig12, table2, transfer, vs_rows, comparison,
                      {k: v for k, v in failures.items() if v}, measurement_errors(ds))
