"""The ``needlebend`` command line.

Lengths are in millimetres and loads in newtons on the command line (the flag
names say so); everything is converted to SI at this edge. ``--json`` prints
one JSON object for programs; otherwise rich tables for people.

Bad input exits with code 2 and one line ``error: ...`` naming the field and
the allowed range; a file that cannot be read or written, with one line naming
it and the system's reason; no traceback.
"""

from __future__ import annotations

import json
import math
import sys
from importlib import resources
from pathlib import Path

import click
import numpy as np
from rich.console import Console
from rich.table import Table

from .. import __version__
from ..model.identification import METHODS, identify, reachable_deflection
from ..model.lumped import K1_RANGE, MAX_DEAD_LOAD, MAX_TIP_LOAD, SCHEMES, LumpedModel
from .common import build_needle, finite, in_range, needle_options, output_file
from ..model.needle import Needle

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


def parse_observation(text: str) -> tuple[float, float]:
    """Parse ``DEPTH_MM:DEFLECTION_MM``."""
    try:
        depth, defl = (float(p) for p in text.split(":"))
    except ValueError:
        raise click.UsageError(f"--observe must be DEPTH_MM:DEFLECTION_MM, e.g. 80:3.2 (got {text!r})") from None
    if not (math.isfinite(depth) and math.isfinite(defl)):
        raise click.UsageError(f"--observe must be finite (got {text!r})")
    return depth, defl


def _model_options(f):
    """The needle options plus --n-links, --scheme and --json."""
    f = click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")(f)
    f = click.option("--scheme", type=click.Choice(SCHEMES), default="hencky", show_default=True)(f)
    f = click.option("--n-links", type=int, default=50, show_default=True, help="Number of rigid links.")(f)
    return needle_options(f)


def build_model(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material, n_links, scheme) -> LumpedModel:
    """The model from the command's options (mm, GPa in; SI out)."""
    needle = build_needle(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material)
    if not 2 <= n_links <= 100_000:
        raise click.UsageError(f"--n-links must be in [2, 100000] (got {n_links})")
    return LumpedModel(needle, n_links, scheme)


def tip_load_option(model: LumpedModel, tip_load_n: float) -> float:
    """--tip-load-n checked against the needle's limit (|Q|·L²/EI <= MAX_TIP_LOAD), N."""
    limit = model.max_tip_load
    if not (math.isfinite(tip_load_n) and 0 < tip_load_n <= limit):
        raise click.UsageError(
            f"--tip-load-n must be in (0, {limit:.4g}] N for this needle (Q·L²/EI <= {MAX_TIP_LOAD:g}; got {tip_load_n:g})"
        )
    return tip_load_n


def _emit_json(obj) -> None:
    click.echo(json.dumps(obj))


def _json_floats(values, digits=6):
    """Rounded floats for JSON; infinite values (an undetermined fit) as null."""
    return [round(float(v), digits) if math.isfinite(v) else None for v in np.atleast_1d(values)]


def _round(values, digits=6):
    return [round(float(v), digits) for v in np.atleast_1d(values)]


# ---------------------------------------------------------------------- commands
@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="needlebend")
def cli():
    """Flexible-needle tip deflection: model, identification from one image, prediction.

    Lengths in mm, loads in N, as the flag names say. Deflections are positive
    in the direction of the tip load.
    """


@cli.command("free-space")
@_model_options
@click.option("--load-n", type=float, help="Tip load normal to the unbent needle, N.")
@click.option("--mass-g", type=float, help="Hung mass, g (load = m·g).")
def free_space(load_n, mass_g, as_json, **needle_opts):
    """Tip deflection of the needle in air under a hung mass (Rossa et al. §II, Fig. 3)."""
    model = build_model(**needle_opts)
    if (load_n is None) == (mass_g is None):
        raise click.UsageError("give exactly one of --load-n or --mass-g")
    load = finite("--load-n", load_n, positive=True) if load_n is not None else (
        finite("--mass-g", mass_g, positive=True) * 1e-3 * STANDARD_GRAVITY
    )
    limit = MAX_DEAD_LOAD * model.needle.flexural_rigidity / model.needle.length**2
    if load > limit:
        name, unit, scale = ("--load-n", "N", 1.0) if load_n is not None else ("--mass-g", "g", 1e3 / STANDARD_GRAVITY)
        raise click.UsageError(
            f"{name} must be in (0, {limit * scale:.4g}] {unit} for this needle (P·L²/EI <= {MAX_DEAD_LOAD:g})"
        )
    shape = model.free_space_deflection(load)
    if as_json:
        _emit_json({"tip_deflection_mm": shape.tip_deflection * 1e3, "tip_angle_rad": shape.tip_angle})
        return
    table = Table(title="Needle in free space (dead tip load)")
    for col in ("load (N)", "tip deflection (mm)", "tip angle (rad)", "tip angle (deg)"):
        table.add_column(col, justify="right")
    table.add_row(
        f"{load:.4g}", f"{shape.tip_deflection * 1e3:.4f}", f"{shape.tip_angle:.5f}", f"{math.degrees(shape.tip_angle):.3f}"
    )
    Console().print(table)


@cli.command()
@_model_options
@click.option("--tip-load-n", type=float, required=True, help="Transverse tip load Q, N.")
@click.option("--k0", type=float, required=True, help="Tissue coefficient k0, N·m^(1-k1)/rad (eq. 11).")
@click.option("--k1", type=float, required=True, help="Tissue exponent k1 (eq. 11).")
@click.option("--depths-mm", default="0:140:5", show_default=True, help="START:STOP:STEP (stop included) or a,b,c.")
def predict(tip_load_n, k0, k1, depths_mm, as_json, **needle_opts):
    """Predicted tip deflection against insertion depth for known k0, k1."""
    model = build_model(**needle_opts)
    q = tip_load_option(model, tip_load_n)
    finite("--k0", k0, nonneg=True)
    in_range("--k1", k1, *K1_RANGE, "", closed_low=True)
    depths = parse_depths_mm(depths_mm, needle_opts["length_mm"])
    defl = model.tip_deflection(depths / 1e3, q, k0, k1) * 1e3
    if as_json:
        _emit_json({"depths_mm": _round(depths), "tip_deflection_mm": _round(defl)})
        return
    Console().print(_path_table(f"Predicted tip path (Q = {q:g} N, k0 = {k0:g}, k1 = {k1:g})", depths, defl))


def _path_table(title, depths, defl, band=None, interval=None) -> Table:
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


@cli.command("identify")
@_model_options
@click.option("--tip-load-n", type=float, required=True, help="Transverse tip load Q, N.")
@click.option("--observe", "observe", multiple=True, required=True, help="DEPTH_MM:DEFLECTION_MM; repeatable.")
@click.option("--k1", type=float, help="Known tissue exponent k1 (then only k0 is fitted).")
@click.option("--method", type=click.Choice(METHODS), default="auto", show_default=True)
@click.option("--predict-to-mm", type=float, help="Predict the path to this depth, mm [default: 140 or the needle length].")
@click.option("--step-mm", type=float, default=5.0, show_default=True, help="Depth step of the predicted path.")
@click.option("--deflection-sd-mm", type=float,
              help="SD of each observed deflection, mm: adds the interval of the predicted path it implies.")
@click.option("--coverage", type=float, default=0.95, show_default=True, help="Coverage of that interval, in (0, 1).")
@click.option("--plot", type=str, help="Write a figure of the path (.png, .svg, .pdf).")
@click.option("--force", is_flag=True, help="Replace an existing --plot file.")
def identify_cmd(tip_load_n, observe, k1, method, predict_to_mm, step_mm, deflection_sd_mm, coverage, plot, force, as_json,
                 **needle_opts):
    """Identify k0, k1 from observed deflections and predict the tip path."""
    model = build_model(**needle_opts)
    q = tip_load_option(model, tip_load_n)
    in_range("--k1", k1, *K1_RANGE, "", closed_low=True)
    length_mm = needle_opts["length_mm"]
    if predict_to_mm is None:
        predict_to_mm = min(140.0, length_mm)
    finite("--predict-to-mm", predict_to_mm, positive=True)
    finite("--step-mm", step_mm, positive=True)
    if predict_to_mm / step_mm > MAX_DEPTHS:
        raise click.UsageError(f"--step-mm must be >= {predict_to_mm / MAX_DEPTHS:g} mm (at most {MAX_DEPTHS} depths; got {step_mm:g})")
    if predict_to_mm > length_mm:
        raise click.UsageError(f"--predict-to-mm must be in (0, {length_mm:g}] mm, the needle length (got {predict_to_mm:g})")
    obs_mm = [parse_observation(o) for o in observe]
    for d, v in obs_mm:
        if not 0 < d <= length_mm:
            raise click.UsageError(f"--observe depth must be in (0, {length_mm:g}] mm (got {d:g})")
        reach = reachable_deflection(model, q, d / 1e3) * 1e3
        if not 0 < v < reach:
            raise click.UsageError(
                f"--observe {d:g}:{v:g}: deflection must be in (0, {reach:.4g}) mm, "
                f"the range any k0 >= 0 reaches at {d:g} mm"
            )
    in_range("--deflection-sd-mm", deflection_sd_mm, 0.0, 100.0, "mm")
    if not (math.isfinite(coverage) and 0 < coverage < 1):
        raise click.UsageError(f"--coverage must be in (0, 1) (got {coverage:g})")
    out = output_file("--plot", plot, force)
    result = identify(model, q, [(d / 1e3, v / 1e3) for d, v in obs_mm], k1=k1, method=method)
    depths = parse_depths_mm(f"0:{predict_to_mm!r}:{step_mm!r}", length_mm, name="--predict-to-mm/--step-mm")
    interval = None
    if deflection_sd_mm is not None:
        lo, hi = result.tip_path_interval(depths / 1e3, deflection_sd_mm / 1e3, coverage)
        interval = (lo * 1e3, hi * 1e3, deflection_sd_mm, coverage)
    _report(result, depths, as_json, out, title="Identified from the observations", interval=interval)


def _report(result, depths_mm, as_json, plot_path, title, reference=None, interval=None):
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
            obj["interval_low_mm"], obj["interval_high_mm"] = _json_floats(interval[0]), _json_floats(interval[1])
            obj["deflection_sd_mm"], obj["coverage"] = interval[2], interval[3]
        if plot_path is not None:
            obj["plot"] = str(plot_path)
        _emit_json(obj)
        return
    console = Console()
    summary = Table(title=title, show_header=False)
    summary.add_column("", style="bold")
    summary.add_column("")
    summary.add_row("method", result.method)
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


@cli.command()
@click.option("--plot", type=str, default="needlebend-demo.png", show_default=True, help="Figure to write.")
@click.option("--force", is_flag=True, help="Replace an existing --plot file.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def demo(plot, force, as_json):
    """Run the whole method on the bundled example and write a figure."""
    example = json.loads(resources.files("needlebend").joinpath("data/demo.json").read_text())
    nd = example["needle"]
    needle = Needle(nd["length_mm"] / 1e3, nd["youngs_gpa"] * 1e9, nd["r_out_mm"] / 1e3, nd["r_in_mm"] / 1e3)
    model = LumpedModel(needle, example["n_links"], example["scheme"])
    q = example["tip_load_n"]
    obs = example["observation"]
    out = output_file("--plot", plot, force)
    depths = parse_depths_mm(f"0:{example['predict_to_mm']}:10", nd["length_mm"])
    observation = [(obs["depth_mm"] / 1e3, obs["tip_deflection_mm"] / 1e3)]
    paper_like = identify(model, q, observation)  # k1 free: pattern search + family
    with_k1 = identify(model, q, observation, k1=example["k1_from_earlier_insertion"])
    reference = np.array(example["reference_path"]["tip_deflection_mm"])
    ref_depths = np.array(example["reference_path"]["depths_mm"])
    if as_json:
        _emit_json(
            {
                "observation": obs,
                "pattern_search": {"k0": paper_like.k0, "k1": paper_like.k1},
                "root_with_k1": {"k0": with_k1.k0, "k1": with_k1.k1},
                "depths_mm": _round(depths),
                "tip_deflection_mm": _round(with_k1.tip_path(depths / 1e3) * 1e3),
                "band_low_mm": _round(paper_like.tip_path_band(depths / 1e3)[0] * 1e3),
                "band_high_mm": _round(paper_like.tip_path_band(depths / 1e3)[1] * 1e3),
            }
        )
    else:
        console = Console()
        console.print(
            f"[bold]{example['description']}[/bold]\n"
            f"observed: {obs['tip_deflection_mm']:.3f} mm at {obs['depth_mm']:g} mm depth, Q = {q:g} N"
        )
        _report(paper_like, depths, False, None, title="1. k0 and k1 from the one observation (the paper's pattern search)")
        _report(with_k1, depths, False, None, title=f"2. k0 alone, k1 = {with_k1.k1:g} from an earlier insertion")
        err = with_k1.tip_path(ref_depths / 1e3) * 1e3 - reference
        console.print(f"reference path: max |error| of prediction 2 = {np.max(np.abs(err)):.4f} mm")
    if out is not None:
        from ..plotting import plot_identification

        plot_identification(
            paper_like, out, depths, reference=(ref_depths, reference), with_k1=with_k1,
        )
        if not as_json:
            Console().print(f"figure written to {out}")


# ---------------------------------------------------------------------- further commands
def _register_commands() -> None:
    """Add the commands of the other sections (virtual sensor, tip load, ...)."""
    from . import experiments, imaging, live, plan, sensing

    sensing.register(cli)
    imaging.register(cli)
    experiments.register(cli)
    live.register(cli)
    plan.register(cli)


_register_commands()


# ---------------------------------------------------------------------- entry point
def main(argv: list[str] | None = None) -> int:
    """Console entry point: one-line errors with exit code 2."""
    try:
        rv = cli.main(args=argv, prog_name="needlebend", standalone_mode=False)
    except click.exceptions.UsageError as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(2)
    except click.exceptions.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code if exc.exit_code else 2)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(1)
    except ValueError as exc:
        click.echo(f"error: {str(exc).splitlines()[0]}", err=True)
        sys.exit(2)
    except OSError as exc:  # a file or folder the user named cannot be read or written
        reason = exc.strerror or str(exc).splitlines()[0]
        if isinstance(exc, FileExistsError) and exc.filename and not Path(exc.filename).is_dir():
            reason = "exists and is not a folder"
        click.echo(f"error: {exc.filename}: {reason}" if exc.filename else f"error: {reason}", err=True)
        sys.exit(2)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
