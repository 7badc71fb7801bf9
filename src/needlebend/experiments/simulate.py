r"""Simulated insertion experiments, written in the dataset format.

:func:`simulate_experiment` draws ``n`` insertions from a tissue preset
(:mod:`needlebend.experiments.presets`), runs the ground-truth simulator
(:mod:`needlebend.experiments.simulator`) on each, and writes one experiment folder
(:mod:`needlebend.experiments.dataset`) with, per insertion:

* the true tip path and needle shapes (``truth/<id>.npz``, column
  ``true_tip_deflection_mm``),
* the base force and moment at the sensor, in Lehmann et al.'s convention, and the
  axial force, with sensor noise (``force_y_n``, ``moment_x_nm``,
  ``axial_force_n``),
* an axial-force recording through a thin sample (Rossa et al. §V-C) made with
  the same tip loads, for tip-load identification (``axial/<id>.csv``,
  :func:`needlebend.sensing.synthetic.synthetic_axial_recording`),
* the "measured" tip deflection ``tip_deflection_mm`` and the shaft offset
  seen by a probe held at a fixed plane ``probe_deflection_mm`` (its truth:
  ``true_probe_deflection_mm``), and with :class:`ImageMeasurement` the image
  sequences they were measured in (``images/<id>/*.mha``, columns ``*_image``).

Measurement hook
----------------
The measured deflections come from a *measurement* ``measure(insertion, rng,
context) -> dict`` of table columns; the hook, the default
:class:`NoisyTipMeasurement` and its noise model are described in
:mod:`needlebend.experiments.tip_measurement`, :class:`ImageMeasurement`
(``needlebend simulate --images``) in
:mod:`needlebend.experiments.image_measurement`.

Sensor noise: N(0, 0.005 N) on the forces and N(0, 5·10⁻⁴ N·m) on the
moment (the levels of :mod:`needlebend.sensing.synthetic`).

A frame in which the tracker or the segmentation finds no needle gives an
empty cell. The tracked values are never mixed with the truth; the truth is
kept in ``true_tip_deflection_mm`` and ``true_probe_deflection_mm``.

Everything random comes from one :class:`numpy.random.Generator` seeded by
``seed``: the same seed gives the same dataset.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from .._checks import check_output_folder
from .dataset import InsertionTable, write
from .simulator import SolverSettings, simulate_insertion
from .presets import PRESETS, Preset, sample_tissue
from .tip_measurement import MeasurementContext, NoisyTipMeasurement
from .image_measurement import CameraView, ImageMeasurement, TransverseView, frame_reference, image_pipeline_available
from ..sensing.synthetic import synthetic_axial_recording

__all__ = [  # the measurements are re-exported: ``from needlebend.experiments.simulate import ImageMeasurement`` works
    "FORCE_NOISE",
    "MOMENT_NOISE",
    "CameraView",
    "ImageMeasurement",
    "MeasurementContext",
    "NoisyTipMeasurement",
    "ThinSample",
    "TransverseView",
    "frame_reference",
    "simulate_experiment",
    "image_pipeline_available",
]

FORCE_NOISE = 0.005  # N
MOMENT_NOISE = 5e-4  # N·m


@dataclass(frozen=True)
class ThinSample:
    """The thin-sample experiment of Rossa et al. §V-C.

    Attributes
    ----------
    thickness : float
        d_1, m (the paper does not give it; 20 mm here).
    needle_length : float
        m (the paper shortens the needle to 90 mm).
    speed, rate, noise : float
        m/s, Hz, N.
    """

    thickness: float = 0.020
    needle_length: float = 0.090
    speed: float = 0.005
    rate: float = 200.0
    noise: float = 0.005


def _metadata(preset: Preset, seed, n, probe_plane, thin: ThinSample, settings: SolverSettings, draws) -> dict:
    nd = preset.needle
    layers = [{"name": ly.name, "start_mm": ly.start * 1e3} for ly in preset.layers]
    m = preset.measurement
    return {
        "name": f"{preset.name} (simulated)",
        "description": preset.description,
        "needle": {
            "length_mm": nd.length * 1e3,
            "outer_radius_mm": nd.outer_radius * 1e3,
            "inner_radius_mm": nd.inner_radius * 1e3,
            "youngs_modulus_gpa": nd.youngs_modulus / 1e9,
            "bevel_angle_deg": math.degrees(preset.bevel_angle),
            "gauge": 18,
            "material": "stainless steel",
        },
        "tissue": {
            "name": preset.name,
            "description": preset.description,
            "layers": layers,
            "tip_load_n": preset.tip_load,
            "tip_load_std_n": preset.tip_load_std,
        },
        "final_depth_mm": preset.final_depth * 1e3,
        "sensor": {"offset_mm": 0.0, "model": "simulated 6-DOF force/torque sensor at the needle base"},
        "measurement": {
            "source": m.source,
            "noise_std_mm": m.noise_std * 1e3,
            "pixel_spacing_mm": m.pixel_spacing * 1e3,
            "dropout": m.dropout,
            "noise_model": "truth + N(0, noise_std), rounded to pixel_spacing, dropped with probability dropout (simulated)",
        },
        "probe": (
            {"mode": "fixed", "plane_depth_mm": probe_plane * 1e3, "pixel_spacing_mm": [0.1, 0.1], "origin_mm": [0.0, 0.0], "rotation_deg": 0.0}
            if probe_plane is not None else {"mode": "follow", "pixel_spacing_mm": [0.1, 0.1]}
        ),
        "camera": {"pixel_spacing_mm": 0.2, "distance_mm": 300.0},
        "thin_sample": {"thickness_mm": thin.thickness * 1e3, "needle_length_mm": thin.needle_length * 1e3,
                        "layer": preset.layers[preset.thin_sample_layer].name},
        "generator": {
            "program": "needlebend simulate",
            "version": __version__,
            "preset": preset.name,
            "seed": seed,
            "insertions": n,
            "solver": asdict(settings),
            "thin_sample": asdict(thin),
            "sensor_noise": {"force_n": FORCE_NOISE, "moment_nm": MOMENT_NOISE},
            "draws": draws,
        },
    }


@dataclass(frozen=True)
class _Drawn:
    """One insertion's simulation and every draw from the experiment's generator; the measurement may be pending."""

    ins_id: str
    insertion: object
    measured: object  # the measurement's columns, or a job returning them (``measure.prepare``)
    sensors: dict
    axial: dict
    truth: dict


def _draw_insertion(ins_id: str, preset: Preset, tissue, st: SolverSettings, rng: np.random.Generator, measure,
                    ctx: MeasurementContext, thin_sample: ThinSample, defer: bool) -> _Drawn:
    """Simulate one insertion and make its draws from ``rng`` in a fixed order (the same seed, the same dataset).

    With ``defer`` and a measurement that has ``prepare`` (:meth:`ImageMeasurement.prepare`), the measurement
    makes its draws here and its work is returned as a job, to be run later.
    """
    depths = preset.depths
    ins = simulate_insertion(preset.needle, tissue, depths, settings=st)
    prepare = getattr(measure, "prepare", None) if defer else None
    measured = prepare(ins, rng, ctx) if callable(prepare) else measure(ins, rng, ctx)
    n = depths.size
    sensors = {"force_y_n": ins.sensor_force() + FORCE_NOISE * rng.standard_normal(n),
               "moment_x_nm": ins.sensor_moment(0.0) + MOMENT_NOISE * rng.standard_normal(n),
               "axial_force_n": ins.base_axial_force + FORCE_NOISE * rng.standard_normal(n)}
    thin_layer = tissue.layers[preset.thin_sample_layer]
    axial = synthetic_axial_recording(
        thickness=thin_sample.thickness,
        axial_force=thin_layer.axial_tip_force,
        friction_per_length=thin_layer.friction,
        speed=thin_sample.speed,
        rate=thin_sample.rate,
        noise=thin_sample.noise,
        seed=int(rng.integers(2**32)),
    )
    axial_cols = {"time_s": axial.time, "depth_mm": axial.depth * 1e3, "axial_force_n": axial.force}
    truth = {
        "depth_mm": depths * 1e3,
        "arc_mm": ins.shape_arc * 1e3,
        "axial_mm": ins.shape_axial * 1e3,
        "lateral_mm": ins.shape_lateral * 1e3,
        "tip_axial_mm": ins.tip_axial * 1e3,
        "tip_angle_rad": ins.tip_angle,
        "path_x_mm": ins.path_x * 1e3,
        "path_y_mm": ins.path_y * 1e3,
        "tip_load_n": ins.tip_load,
    }
    return _Drawn(ins_id, ins, measured, sensors, axial_cols, truth)


def _table(drawn: _Drawn, measured: dict, probe_plane_depth) -> InsertionTable:
    """The insertion's table: depth, measured and true deflections, sensors, then the measurement's other columns."""
    ins = drawn.insertion
    measured = dict(measured)
    cols = {"depth_mm": drawn.truth["depth_mm"]}
    cols["tip_deflection_mm"] = measured.pop("tip_deflection_mm")
    cols["true_tip_deflection_mm"] = ins.tip_lateral * 1e3
    if probe_plane_depth is not None:
        cols["true_probe_deflection_mm"] = ins.shaft_lateral_at(probe_plane_depth) * 1e3
    cols.update(drawn.sensors)
    cols.update(measured)
    return InsertionTable(drawn.ins_id, cols, drawn.axial, drawn.truth)


def _run_jobs(drawn_iter, workers: int, progress, total: int, warm_up=None) -> list:
    """(drawn, columns) in order: pending jobs run in ``workers`` processes while the next insertions are drawn.

    The workers start before the first insertion is drawn: ``warm_up(kernels=False)`` (if given) runs here
    first, then ``warm_up()`` in each worker while this process simulates.
    """
    import concurrent.futures as cf
    import multiprocessing as mp

    if warm_up is not None:
        warm_up(kernels=False)

    # fork: the workers start at once with the modules already imported (spawn would import numpy and scipy again)
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    out, futures = [], []
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=warm_up) as pool:
        pool.submit(int)  # starts the workers (all of them under fork), which warm up while the parent simulates
        for drawn in drawn_iter:
            m = drawn.measured
            futures.append((drawn, pool.submit(m) if callable(m) else None))
        for done, (drawn, fut) in enumerate(futures, start=1):
            out.append((drawn, fut.result() if fut is not None else drawn.measured))
            if progress is not None:
                progress(done, total)
    return out


def simulate_experiment(
    preset,
    n_insertions: int,
    out,
    *,
    seed: int | None = 1,
    force: bool = False,
    probe_plane_depth: float | None = 0.040,
    measure: Callable | None = None,
    settings: SolverSettings | None = None,
    thin_sample: ThinSample = ThinSample(),
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
) -> Path:
    """Simulate ``n_insertions`` insertions of a preset and write them as a dataset.

    Parameters
    ----------
    preset : str or Preset
        A key of :data:`needlebend.experiments.presets.PRESETS`, or a preset.
    n_insertions : int
        1 … 1000.
    out : path
        Dataset folder; must not exist or be empty unless ``force``.
    seed : int or None
        Seed of the one :class:`numpy.random.Generator` used.
    force : bool
        Write into a non-empty folder.
    probe_plane_depth : float or None
        Plane of the fixed probe, m below the surface (``probe_deflection_mm``); None for none.
    measure : callable, optional
        The measurement hook (module docstring); default :class:`NoisyTipMeasurement` of the preset;
        :meth:`ImageMeasurement.for_preset` measures from images.
    settings : SolverSettings, optional
    thin_sample : ThinSample
    progress : callable, optional
        Called as ``progress(done, total)`` after each insertion.
    workers : int
        1 … 64 processes for the measurement's work (the images of :class:`ImageMeasurement`), one insertion
        per task, while the next insertions are simulated; 1: everything in this process. The dataset does not
        depend on it (each insertion's images draw from their own child generator).

    Returns
    -------
    Path
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"preset must be one of {', '.join(PRESETS)} (got {preset!r})")
        preset = PRESETS[preset]
    if not isinstance(n_insertions, (int, np.integer)) or isinstance(n_insertions, bool) or not 1 <= n_insertions <= 1000:
        raise ValueError(f"insertions must be an integer in [1, 1000] (got {n_insertions!r})")
    if probe_plane_depth is not None and not 0 < probe_plane_depth < preset.final_depth:
        raise ValueError(f"probe plane depth must be in (0, {preset.final_depth * 1e3:g}) mm (got {probe_plane_depth * 1e3:g})")
    if not isinstance(workers, (int, np.integer)) or isinstance(workers, bool) or not 1 <= workers <= 64:
        raise ValueError(f"workers must be an integer in [1, 64] (got {workers!r})")
    out = check_output_folder("out", out, force=force, create=False)  # created once the inputs are checked
    st = settings or SolverSettings()
    rng = np.random.default_rng(seed)
    measure = measure or NoisyTipMeasurement(preset.measurement)
    describe = getattr(measure, "describe", None)
    blocks = describe(preset, probe_plane_depth) if callable(describe) else {}
    draws = []
    width = max(2, len(str(n_insertions)))
    defer = workers > 1 and callable(getattr(measure, "prepare", None))

    def drawn_insertions():
        for i in range(n_insertions):
            ins_id = f"{i + 1:0{width}d}"
            tissue, drawn = sample_tissue(preset, rng)
            ctx = MeasurementContext(ins_id, out / "images" / ins_id, out, probe_plane_depth, overwrite=force)
            draws.append({"id": ins_id, **drawn})
            yield _draw_insertion(ins_id, preset, tissue, st, rng, measure, ctx, thin_sample, defer)

    if defer:
        done = _run_jobs(drawn_insertions(), min(int(workers), n_insertions), progress, n_insertions,
                         warm_up=getattr(measure, "warm_up", None))
    else:
        done = []
        for k, d in enumerate(drawn_insertions(), start=1):
            done.append((d, d.measured))
            if progress is not None:
                progress(k, n_insertions)
    tables = [_table(d, measured, probe_plane_depth) for d, measured in done]
    meta = _metadata(preset, seed, n_insertions, probe_plane_depth, thin_sample, st, draws)
    meta.update(blocks)
    # the folder was checked above (empty, or force); the measurement may have written images into it since
    return write(out, meta, tables, force=True)
