"""CLI commands of the model (Rossa et al.): ``free-space``, ``predict``, ``identify``, ``demo``.

:func:`register` adds them to the main ``needlebend`` group. They parse, call
the library (:mod:`needlebend.model`) and print; every limit is the library's
(the tip-load and dead-load bounds, the observations any k0 reaches), re-worded
here with the command's flags and units.
"""

from __future__ import annotations

import math

import click
import numpy as np

from ..model.identification import DEFAULT_K1_MESH_SCALE, MAX_K1_MESH_SCALE, METHODS
from ..model.lumped import K1_RANGE, MAX_DEAD_LOAD, SCHEMES
from .common import (
    Number,
    build_needle,
    emit_json,
    library,
    n_links_option,
    needle_options,
    output_file,
    parse_pair,
)
from .observations import identify_observation_options, identify_observations, observation_json, observation_lines

__all__ = ["register", "parse_depths_mm", "build_model"]

STANDARD_GRAVITY = 9.80665  # m/s², for --mass-g
MAX_DEPTHS = 100_000


# ---------------------------------------------------------------------- parsing
def parse_depths_mm(text: str, length_mm: float, name: str = "--depths-mm") -> np.ndarray:
    """Parse ``start:stop:step`` (stop included) or ``a,b,c`` into depths, mm."""
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not all(math.isfinite(p) for p in parts):
                raise click.UsageError(f"{name} must be finite (got {text!r})")
            if step <= 0 or stop < start:
                raise click.UsageError(f"{name} START:STOP:STEP needs STEP > 0 and STOP >= START (got {text!r})")
            count = math.floor((stop - start) / step + 1e-9) + 1
            if count > MAX_DEPTHS:
                raise click.UsageError(f"{name} must give at most {MAX_DEPTHS} depths (got {count})")
            depths = start + step * np.arange(count)
            # rounding (1.1 * 100 = 110.00000000000001) must not push the last depth past STOP
            depths[np.abs(depths - stop) <= 1e-9 * max(abs(stop), step)] = stop
            depths = np.minimum(depths, stop)
        else:
            depths = np.array([float(p) for p in text.split(",")])
    except ValueError:
        raise click.UsageError(f"{name} must be START:STOP:STEP or a comma-separated list of mm (got {text!r})") from None
    if not np.all(np.isfinite(depths)):
        raise click.UsageError(f"{name} must be finite (got {text!r})")
    bad = depths[(depths < 0) | (depths > length_mm)]
    if bad.size:
        raise click.UsageError(f"{name} must be in [0, {length_mm:g}] mm, the needle length (got {bad[0]:g})")
    return depths


def _model_options(f):
    """The needle options plus --n-links, --scheme and --json."""
    f = click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")(f)
    f = click.option("--scheme", type=click.Choice(SCHEMES), default="hencky", show_default=True,
                     help="Joint weighting: hencky (closest to the continuous beam) or paper (Rossa et al. exactly).")(f)
    f = n_links_option(f)
    return needle_options(f)


def build_model(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material, n_links, scheme):
    """The model from the command's options (mm, GPa in; SI out)."""
    from ..model.lumped import LumpedModel

    needle = build_needle(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material)
    return library(lambda: LumpedModel(needle, n_links, scheme), {"n_links": "--n-links"})


def tip_load_option(model, tip_load_n: float) -> float:
    """--tip-load-n checked against the model's one bound (:meth:`LumpedModel.check_tip_load`), N."""
    return library(lambda: model.check_tip_load(tip_load_n), {"tip_load": "--tip-load-n"})


def _round(values, digits=6):
    return [round(float(v), digits) for v in np.atleast_1d(values)]


_TIP_LOAD = click.option("--tip-load-n", type=Number(positive=True, unit="N"), required=True,
                         help="Transverse tip load Q, N (Rossa et al. §V-C).")
_K1 = Number(*K1_RANGE, closed_low=True)


# ---------------------------------------------------------------------- commands
@click.command("free-space")
@_model_options
@click.option("--load-n", type=Number(positive=True, unit="N"), help="Tip load normal to the unbent needle, N.")
@click.option("--mass-g", type=Number(positive=True, unit="g"), help="Hung mass, g (load = m·g).")
def free_space(load_n, mass_g, as_json, **needle_opts):
    """Tip deflection of the needle in air under a hung mass (Rossa et al. §II, Fig. 3)."""
    from rich.console import Console
    from rich.table import Table

    model = build_model(**needle_opts)
    if (load_n is None) == (mass_g is None):
        raise click.UsageError("give exactly one of --load-n or --mass-g")
    load = load_n if load_n is not None else mass_g * 1e-3 * STANDARD_GRAVITY
    if mass_g is not None and load > model.max_dead_load:
        raise click.UsageError(f"--mass-g must be in (0, {model.max_dead_load * 1e3 / STANDARD_GRAVITY:.4g}] g "
                               f"for this needle (P·L²/EI <= {MAX_DEAD_LOAD:g})")
    shape = library(lambda: model.free_space_deflection(load), {"load": "--load-n"})
    if as_json:
        emit_json({"tip_deflection_mm": shape.tip_deflection * 1e3, "tip_angle_rad": shape.tip_angle})
        return
    table = Table(title="Needle in free space (dead tip load)")
    for col in ("load (N)", "tip deflection (mm)", "tip angle (rad)", "tip angle (deg)"):
        table.add_column(col, justify="right")
    table.add_row(
        f"{load:.4g}", f"{shape.tip_deflection * 1e3:.4f}", f"{shape.tip_angle:.5f}", f"{math.degrees(shape.tip_angle):.3f}"
    )
    Console().print(table)


@click.command()
@_model_options
@_TIP_LOAD
@click.option("--k0", type=Number(nonneg=True), required=True, help="Tissue coefficient k0, N·m^(1-k1)/rad (eq. 11).")
@click.option("--k1", type=_K1, required=True, help="Tissue exponent k1 (eq. 11).")
@click.option("--depths-mm", default="0:140:5", show_default=True, help="START:STOP:STEP (stop included) or a,b,c, mm.")
def predict(tip_load_n, k0, k1, depths_mm, as_json, **needle_opts):
    """Predicted tip deflection against insertion depth for known k0, k1."""
    model = build_model(**needle_opts)
    q = tip_load_option(model, tip_load_n)
    depths = parse_depths_mm(depths_mm, needle_opts["length_mm"])
    defl = model.tip_deflection(depths / 1e3, q, k0, k1) * 1e3
    if as_json:
        emit_json({"depths_mm": _round(depths), "tip_deflection_mm": _round(defl)})
        return
    from rich.console import Console

    Console().print(_path_table(f"Predicted tip path (Q = {q:g} N, k0 = {k0:g}, k1 = {k1:g})", depths, defl))


def _path_table(title, depths, defl, band=None, interval=None):
    from rich.table import Table

    table = Table(title=title)
    table.add_column("depth (mm)", justify="right")
    table.add_column("tip deflection (mm)", justify="right")
    if band is not None:
        table.add_column("band low (mm)", justify="right")
        table.add_column("band high (mm)", justify="right")
    if interval is not None:
        pct = f"{100 * interval[3]:g} %"
        table.add_column(f"{pct} low (mm)", justify="right")
        table.add_column(f"{pct} high (mm)", justify="right")
    for j, (d, v) in enumerate(zip(depths, defl)):
        row = [f"{d:.1f}", f"{v:.3f}"]
        if band is not None:
            row += [f"{band[0][j]:.3f}", f"{band[1][j]:.3f}"]
        if interval is not None:
            row += [f"{interval[0][j]:.3f}", f"{interval[1][j]:.3f}"]
        table.add_row(*row)
    if interval is not None:
        table.caption = f"interval: each observed deflection with SD {interval[2]:g} mm"
    return table


def _identify(model, q, observe, obs_mm, k1, method, k1_mesh_scale):
    """:func:`needlebend.identify` on the --observe pairs; a refused observation is said with its flag, in mm."""
    from ..model.identification import ObservationError, identify

    try:
        return identify(model, q, [(d / 1e3, v / 1e3) for d, v in obs_mm], k1=k1, method=method,
                        k1_mesh_scale=k1_mesh_scale)
    except ObservationError as exc:
        d, v = obs_mm[exc.index]
        if exc.field == "depth":
            raise click.UsageError(f"--observe depth must be in (0, {exc.high * 1e3:g}] mm (got {d:g})") from None
        raise click.UsageError(
            f"--observe {observe[exc.index]}: deflection must be in (0, {exc.high * 1e3:.4g}) mm, "
            f"the range any k0 >= 0 reaches at {d:g} mm"
        ) from None
    except ValueError as exc:
        raise click.UsageError(str(exc).splitlines()[0]) from None


@click.command("identify")
@_model_options
@click.option("--tip-load-n", type=Number(positive=True, unit="N"),
              help="Transverse tip load Q, N (Rossa et al. §V-C); with --from/--shape fitted when not given.")
@click.option("--observe", "observe", multiple=True, help="DEPTH_MM:DEFLECTION_MM; repeatable.")
@identify_observation_options
@click.option("--k1", type=_K1, help="Known tissue exponent k1 (then only k0 is fitted).")
@click.option("--method", type=click.Choice(METHODS), default="auto", show_default=True,
              help="auto: root (one observation, k1 given), pattern-search (one, k1 free), least-squares (several).")
@click.option("--k1-mesh-scale", type=Number(0.0, MAX_K1_MESH_SCALE), default=DEFAULT_K1_MESH_SCALE, show_default=True,
              help="Pattern search, k1 free: k1 step per unit mesh (log10 k0 steps 1); sets where on the "
                   "one-observation solution curve it stops, so the k1 it reports (docs/method.md §7).")
@click.option("--predict-to-mm", type=Number(positive=True, unit="mm"),
              help="Predict the path to this depth, mm [default: 140 or the needle length].")
@click.option("--step-mm", type=Number(positive=True, unit="mm"), default=5.0, show_default=True,
              help="Depth step of the predicted path, mm.")
@click.option("--deflection-sd-mm", type=Number(0.0, 100.0, unit="mm"),
              help="SD of each observed deflection, mm: adds the interval of the predicted path it implies.")
@click.option("--coverage", type=Number(0.0, 1.0, open_high=True), default=0.95, show_default=True,
              help="Coverage of that interval, in (0, 1).")
@click.option("--plot", type=str, help="Write a figure of the path (.png, .svg, .pdf).")
@click.option("--force", is_flag=True, help="Replace an existing --plot file.")
def identify_cmd(tip_load_n, observe, k1, method, k1_mesh_scale, predict_to_mm, step_mm, deflection_sd_mm, coverage, plot, force, as_json,
                 from_path, use_depth_mm, plane_depth_mm, shape_path, axis_entry, axis_direction, reference_shape,
                 planarity_tolerance_mm, fit_tilt, **needle_opts):
    """Identify k0, k1 (and Q) from observed deflections, tracked frames or shapes, and predict the tip path."""
    model = build_model(**needle_opts)
    files = from_path is not None or shape_path is not None
    if files == bool(observe):
        raise click.UsageError("give the observations by --observe, or by --from and/or --shape (one of the two)")
    if not files and tip_load_n is None:
        raise click.UsageError("--tip-load-n is required with --observe")
    if shape_path is not None and plot is not None:
        raise click.UsageError("--plot draws tip observations; with --shape use --json (the residual of every point)")
    length_mm = needle_opts["length_mm"]
    if predict_to_mm is None:
        predict_to_mm = min(140.0, length_mm)
    if predict_to_mm / step_mm > MAX_DEPTHS:
        raise click.UsageError(f"--step-mm must be >= {predict_to_mm / MAX_DEPTHS:g} mm (at most {MAX_DEPTHS} depths; got {step_mm:g})")
    if predict_to_mm > length_mm:
        raise click.UsageError(f"--predict-to-mm must be in (0, {length_mm:g}] mm, the needle length (got {predict_to_mm:g})")
    out = output_file("--plot", plot, force)
    depths = parse_depths_mm(f"0:{predict_to_mm!r}:{step_mm!r}", length_mm, name="--predict-to-mm/--step-mm")
    planar = None
    if files:  # the observation-set fit (cli/observations.py)
        result, planar = identify_observations(
            model, tip_load_n, k1, from_path=from_path, use_depth_mm=use_depth_mm, plane_depth_mm=plane_depth_mm,
            shape_path=shape_path, axis_entry=axis_entry, axis_direction=axis_direction,
            reference_shape=reference_shape, planarity_tolerance_mm=planarity_tolerance_mm, fit_tilt=fit_tilt,
            deflection_sd_mm=deflection_sd_mm)
        if deflection_sd_mm is None and result.details.observation_set.has_sd:
            deflection_sd_mm = result.details.observation_set.observations[0].sd * 1e3
    else:
        q = tip_load_option(model, tip_load_n)
        obs_mm = [parse_pair("--observe", o, ":", "DEPTH_MM:DEFLECTION_MM, e.g. 80:3.2") for o in observe]
        result = _identify(model, q, observe, obs_mm, k1, method, k1_mesh_scale)
    interval = None
    if deflection_sd_mm is not None:
        lo, hi = result.tip_path_interval(depths / 1e3, deflection_sd_mm / 1e3, coverage)
        interval = (lo * 1e3, hi * 1e3, deflection_sd_mm, coverage)
    _report(result, depths, as_json, out, title="Identified from the observations", interval=interval, planar=planar)


def _report_json(result, depths_mm, defl, band, interval, plot_path) -> dict:
    obj = {
        "depths_mm": _round(depths_mm),
        "tip_deflection_mm": _round(defl),
        "k0": result.k0,
        "k1": result.k1,
        "residual_mm": result.residual_rms * 1e3,
        "residuals_mm": _round(result.residuals * 1e3, 9),
        "method": result.method,
        "iterations": result.iterations,
        "time_s": result.time_s,
        "ill_conditioned": result.ill_conditioned,
    }
    if band is not None:
        obj["band_low_mm"], obj["band_high_mm"] = _round(band[0]), _round(band[1])
        obj["family_k1"], obj["family_k0"] = result.family_k1.tolist(), result.family_k0.tolist()
    if interval is not None:
        obj["interval_low_mm"], obj["interval_high_mm"] = interval[0], interval[1]  # infinite values: null
        obj["deflection_sd_mm"], obj["coverage"] = interval[2], interval[3]
    if plot_path is not None:
        obj["plot"] = str(plot_path)
    return obj


def _report(result, depths_mm, as_json, plot_path, title, reference=None, interval=None, planar=None):
    """Print an identification and its predicted path (and an interval, mm); optionally plot it."""
    defl = result.tip_path(depths_mm / 1e3) * 1e3
    band = None
    if result.family_k1 is not None:
        lo, hi = result.tip_path_band(depths_mm / 1e3)
        band = (lo * 1e3, hi * 1e3)
    if plot_path is not None:
        from ..plotting import plot_identification

        sd = None if interval is None else interval[2] / 1e3
        plot_identification(result, plot_path, depths_mm, reference=reference, deflection_sd=sd,
                            coverage=0.95 if interval is None else interval[3])
    if as_json:
        obj = _report_json(result, depths_mm, defl, band, interval, plot_path)
        if result.details is not None:
            obj.update(observation_json(result, planar))
        emit_json(obj)
        return
    from rich.console import Console
    from rich.table import Table

    console = Console()
    summary = Table(title=title, show_header=False)
    summary.add_column("", style="bold")
    summary.add_column("")
    summary.add_row("method", result.method)
    for label, text in observation_lines(result, planar) if result.details is not None else ():
        summary.add_row(label, text)
    summary.add_row("k0 (N·m^(1-k1)/rad)", f"{result.k0:.6g}")
    summary.add_row("k1", f"{result.k1:.6g}")
    summary.add_row("rms residual (mm)", f"{result.residual_rms * 1e3:.3g}")
    summary.add_row("iterations / evaluations", f"{result.iterations} / {result.evaluations}")
    summary.add_row("time (ms)", f"{result.time_s * 1e3:.3f}")
    if result.ill_conditioned:
        summary.add_row(
            "[yellow]note[/yellow]",
            "[yellow]the observations cannot determine both k0 and k1; see the band[/yellow]"
            if band is not None
            else f"[yellow]ill-conditioned fit (condition number {result.condition_number:.3g})[/yellow]",
        )
    console.print(summary)
    console.print(_path_table("Predicted tip path", depths_mm, defl, band, interval))
    if plot_path is not None:
        console.print(f"figure written to {plot_path}")


@click.command()
@click.option("--plot", type=str, default="needlebend-demo.png", show_default=True, help="Figure to write.")
@click.option("--force", is_flag=True, help="Replace an existing --plot file.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def demo(plot, force, as_json):
    """Run the whole method on the bundled example and write a figure."""
    from ..model.example import load_example, run_example

    example = load_example()
    out = output_file("--plot", plot, force)
    depths = parse_depths_mm(f"0:{example.predict_to_mm}:10", example.model.needle.length * 1e3)
    run = run_example(example)
    paper_like, with_k1 = run.pattern_search, run.with_k1
    d_obs, v_obs = example.observation
    if as_json:
        band_lo, band_hi = paper_like.tip_path_band(depths / 1e3)
        emit_json(
            {
                "observation": {"depth_mm": d_obs * 1e3, "tip_deflection_mm": v_obs * 1e3},
                "pattern_search": {"k0": paper_like.k0, "k1": paper_like.k1},
                "root_with_k1": {"k0": with_k1.k0, "k1": with_k1.k1},
                "depths_mm": _round(depths),
                "tip_deflection_mm": _round(with_k1.tip_path(depths / 1e3) * 1e3),
                "band_low_mm": _round(band_lo * 1e3),
                "band_high_mm": _round(band_hi * 1e3),
            }
        )
    else:
        from rich.console import Console

        console = Console()
        console.print(
            f"[bold]{example.description}[/bold]\n"
            f"observed: {v_obs * 1e3:.3f} mm at {d_obs * 1e3:g} mm depth, Q = {example.tip_load:g} N"
        )
        _report(paper_like, depths, False, None, title="1. k0 and k1 from the one observation (the paper's pattern search)")
        _report(with_k1, depths, False, None, title=f"2. k0 alone, k1 = {with_k1.k1:g} from an earlier insertion")
        console.print(f"reference path: max |error| of prediction 2 = {run.max_reference_error * 1e3:.4f} mm")
    if out is not None:
        from ..plotting import plot_identification

        reference = (example.reference_depths * 1e3, example.reference_deflection * 1e3)
        plot_identification(paper_like, out, depths, reference=reference, with_k1=with_k1)
        if not as_json:
            from rich.console import Console

            Console().print(f"figure written to {out}")


def register(group: click.Group) -> None:
    """Add ``free-space``, ``predict``, ``identify`` and ``demo`` to ``group``."""
    for cmd in (free_space, predict, identify_cmd, demo):
        group.add_command(cmd)
