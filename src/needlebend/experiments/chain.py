r"""One insertion from frames to a prediction: the ``demo-chain`` of the CLI, as library functions.

:func:`image_chain` runs transverse frames → tracked deflection →
identification from the one frame at the sampled depth → predicted path, on
an insertion of a dataset. :func:`demo_chain` simulates that insertion first
(the ground-truth simulator renders the frames and writes a one-insertion
dataset), runs :func:`image_chain` and, if asked, draws the figure; its
:class:`DemoChain` carries everything the command prints, with the timings of
each step. (k0, k1) come from Rossa et al.'s pattern search (Algorithm 1,
eq. 14) on the one tracked deflection; Q from the tissue's Table I value.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._checks import check_in_range
from ..model.identification import Identification, identify
from ..model.lumped import LumpedModel
from .dataset import Dataset, image_sequence, load
from .presets import PRESETS, Preset

__all__ = ["ChainResult", "DemoChain", "demo_chain", "image_chain"]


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
    identification: Identification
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

    @property
    def tracking_error(self) -> np.ndarray:
        """Tracked minus true deflection, m (NaN where not found)."""
        return self.tracked - self.truth


def _insertion(ds: Dataset, insertion: int | str):
    if isinstance(insertion, str):
        found = [i for i in ds.insertions if i.id == insertion]
        if not found:
            raise ValueError(f"insertion must be one of {', '.join(i.id for i in ds.insertions)} (got {insertion!r})")
        return found[0]
    if not 0 <= insertion < len(ds.insertions):
        raise ValueError(f"insertion must be in [0, {len(ds.insertions) - 1}] (got {insertion})")
    return ds.insertions[insertion]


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
    from ..imaging.transverse import track

    ins = _insertion(ds, insertion)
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


# ---------------------------------------------------------------------- the demo: simulate, then the chain
#: Step names of :attr:`DemoChain.timings`, in order, with their printed labels.
DEMO_STEPS = (("simulate_render_write_s", "simulate + render + write"), ("read_frames_s", "read"), ("track_s", "track"),
              ("identify_predict_s", "identify + predict"), ("figure_s", "figure"))


@dataclass(frozen=True, eq=False)
class DemoChain:
    """What :func:`demo_chain` did; SI units.

    Attributes
    ----------
    preset : Preset
    seed : int
        Seed of the random generator.
    result : ChainResult
    us_step : float
        Spacing of the transverse frames, m.
    timings : dict
        Seconds per step (:data:`DEMO_STEPS`) and ``total_s``.
    plot : Path or None
        The figure written.
    dataset : Path or None
        Where the one-insertion dataset was kept.
    """

    preset: Preset
    seed: int
    result: ChainResult
    us_step: float
    timings: dict
    plot: Path | None
    dataset: Path | None

    @property
    def shown(self) -> np.ndarray:
        """Indices of the frames a summary table shows: every 10 mm and the frame used."""
        d_mm = self.result.depth * 1e3
        on_grid = np.abs(d_mm / 10.0 - np.round(d_mm / 10.0)) < 1e-6
        return np.flatnonzero(on_grid | (np.abs(self.result.depth - self.result.observation[0]) < 1e-9))

    def as_dict(self) -> dict:
        """Every number in mm (names say so), seconds and plain types; for JSON."""
        r = self.result

        def mm(a):
            return [None if not np.isfinite(v) else round(float(v), 4) for v in np.asarray(a) * 1e3]

        err = r.error * 1e3
        return {
            "preset": self.preset.name, "seed": self.seed, "tip_load_n": r.tip_load, "insertion": r.insertion,
            "observation_mm": [r.observation[0] * 1e3, r.observation[1] * 1e3], "k0": r.identification.k0,
            "k1": r.identification.k1, "depths_mm": mm(r.depth), "true_mm": mm(r.truth), "tracked_mm": mm(r.tracked),
            "predicted_mm": mm(r.predicted), "error_mm": mm(r.error),
            "max_abs_error_mm": float(np.nanmax(np.abs(err))), "error_at_final_mm": float(err[-1]),
            "tracking_median_abs_error_mm": float(np.nanmedian(np.abs(r.tracking_error * 1e3))),
            "found_fraction": r.found_fraction, "frames": int(r.depth.size), "timings": dict(self.timings),
            "plot": str(self.plot) if self.plot is not None else None,
            "dataset": str(self.dataset) if self.dataset is not None else None,
        }


def demo_chain(preset: str | Preset = "biological", *, seed: int = 1, sampled_depth: float = 0.040,
               plot: Path | None = None, keep: Path | None = None, force: bool = False) -> DemoChain:
    """Simulate one insertion with transverse frames, then :func:`image_chain` on it (module docstring).

    Parameters
    ----------
    preset : str or Preset
        Tissue (:data:`needlebend.experiments.presets.PRESETS`).
    seed : int
        Seed of the random generator, >= 0.
    sampled_depth : float
        Depth of the one frame used, m, in (0, final depth].
    plot : Path, optional
        Figure to write (its suffix picks the format); the caller has checked it may be written.
    keep : Path, optional
        Folder to keep the one-insertion dataset in (else a temporary folder).
    force : bool
        Write into a non-empty ``keep`` folder.

    Returns
    -------
    DemoChain

    Raises
    ------
    ValueError
        A parameter out of range, or no usable frame near ``sampled_depth`` (one line).
    """
    from .report import plot_chain
    from .simulate import ImageMeasurement, simulate_experiment

    started = time.perf_counter()
    p = PRESETS[preset] if isinstance(preset, str) else preset
    check_in_range("sampled_depth", sampled_depth, 0.0, p.final_depth, "m (the final depth)")
    if seed < 0:
        raise ValueError(f"seed must be >= 0 (got {seed})")
    measure = ImageMeasurement.for_preset(p, tip_source="ultrasound")
    with tempfile.TemporaryDirectory(prefix="needlebend-chain-") as tmp:
        root = Path(keep) if keep is not None else Path(tmp) / "experiment"
        t0 = time.perf_counter()
        simulate_experiment(p, 1, root, seed=seed, force=force, probe_plane_depth=None, measure=measure)
        t1 = time.perf_counter()
        r = image_chain(load(root), 0, "us_image", sampled_depth)
        t2 = time.perf_counter()
        if plot is not None:
            plot = Path(plot)
            plot.parent.mkdir(parents=True, exist_ok=True)
            plot_chain(r, plot, title=f"{p.name}, seed {seed}: one frame at {r.observation[0] * 1e3:g} mm → path to "
                                      f"{p.final_depth * 1e3:g} mm")
    t3 = time.perf_counter()
    timings = {"simulate_render_write_s": t1 - t0, "read_frames_s": r.timings["read"], "track_s": r.timings["track"],
               "identify_predict_s": r.timings["identify"], "figure_s": t3 - t2, "total_s": t3 - started}
    return DemoChain(p, seed, r, measure.us_step, timings, plot, Path(keep) if keep is not None else None)
