"""CLI commands ``virtual-sensor`` and ``tip-load``.

:func:`register` adds both to the main ``needlebend`` group::

    needlebend virtual-sensor RECORDING.csv --model 1|2|3 --gauge 18 --length-mm 200 \\
        --sensor-offset-mm 0 [--smooth WINDOW|0] [--exact-loads] [--json] [--out result.csv] [--plot fig.png]
    needlebend tip-load AXIAL.csv [AXIAL2.csv ...] --thickness-mm 20 --bevel-deg 20 [--json] [--plot fig.png]

Lengths are in mm, forces in N and moments in N·m on the command line, as in
the CSV layouts of :mod:`needlebend.sensing.recordings`; everything is SI inside.

Errors
------
Every bad input — options, a malformed or implausible recording, a library
:class:`ValueError` — is raised as :class:`click.UsageError` whose message is
one line ``<field> must be ... (got ...)``; no :class:`ValueError` escapes a
command. ``UsageError.exit_code`` is 2. The main entry point
(:func:`needlebend.cli.main`, ``standalone_mode=False``) prints it as
``error: <message>`` and exits with 2; under plain click standalone mode the
same message appears after click's usage lines.

Outputs (``--out``, ``--plot``) are never written over an input recording, and
an existing output file is replaced only with ``--force``.
"""

from __future__ import annotations

import math
from pathlib import Path

import click

from .common import PLOT_SUFFIXES, Integer, Number, build_needle, emit_json, library, needle_options, output_file

__all__ = ["register", "virtual_sensor_cmd", "tip_load_cmd"]

#: Library parameter names -> this module's flags, for re-worded library errors.
_FLAGS = {
    "smooth_window": "--smooth",
    "smoothing window": "--smooth",
    "smoothing order": "--smooth-order",
    "sensor_offset": "--sensor-offset-mm",
    "min_inserted_length": "--min-inserted-mm",
    "column mapping": "--column",
}


def _console():
    from rich.console import Console

    return Console()


def _mapping(columns, canonical):
    from ..sensing.recordings import parse_column_mapping

    return library(lambda: parse_column_mapping(columns, canonical), _FLAGS)


# ---------------------------------------------------------------------- virtual-sensor
@click.command("virtual-sensor")
@click.argument("recording", metavar="RECORDING.csv")
@click.option("--model", "model", metavar="1|2|3", help="Load model of Lehmann et al. §II (1: two triangles, 2: triangle + tip, 3: uniform + tip).")
@needle_options
@click.option("--sensor-offset-mm", type=Number(0.0, 1000.0, unit="mm", closed_low=True), default=0.0, show_default=True,
              help="c: needle base to sensor origin, mm (at most 1000 mm, the library's 1 m).")
@click.option("--smooth", "smooth_window", type=Integer(0), default=None, metavar="WINDOW",
              help="Savitzky–Golay window (odd, samples) for force and moment; 0: no smoothing "
                   "[default: the odd window nearest to 0.1 s of samples].")
@click.option("--smooth-order", type=Integer(0, 10), default=2, show_default=True, help="Savitzky–Golay polynomial order.")
@click.option("--exact-loads", is_flag=True, help="Deflection of the distributed loads, not the paper's point loads.")
@click.option("--flip-force", is_flag=True, help="Negate force_y_n (sensor mounted the other way).")
@click.option("--flip-moment", is_flag=True, help="Negate moment_x_nm (sensor mounted the other way).")
@click.option("--tare/--no-tare", default=None, help="Remove the mean of the pre-contact samples (default: if there are any).")
@click.option("--column", "columns", multiple=True, metavar="NAME=HEADER[*SCALE]", help="Map a canonical column to the file's header, with an optional unit scale.")
@click.option("--min-inserted-mm", type=Number(positive=True, unit="mm"), default=1.0, show_default=True,
              help="Below this inserted length the loads are flagged ill-conditioned.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--out", "out_path", default=None, metavar="result.csv", help="Write the per-sample results as CSV.")
@click.option("--plot", "plot_path", default=None, metavar="fig.png", help="Plot force, moment and deflection against depth.")
@click.option("--force", "overwrite", is_flag=True, help="Replace existing --out / --plot files.")
def virtual_sensor_cmd(
    recording, model, gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material, sensor_offset_mm, smooth_window, smooth_order,
    exact_loads, flip_force, flip_moment, tare, columns, min_inserted_mm, as_json, out_path, plot_path, overwrite,
):
    """Tip deflection from the force/torque sensor at the needle base (Lehmann et al.).

    Force and moment are tared, smoothed (Savitzky–Golay, order 2, a 0.1 s window by default) and turned into
    the tip deflection; a column true_deflection_mm in the recording is reported against.
    """
    from ..sensing.pipeline import run_virtual_sensor
    from ..sensing.recordings import FORCE_TORQUE_COLUMNS, read_force_torque_csv

    if model is None:
        raise click.UsageError("--model must be one of 1, 2, 3 (got nothing)")
    if str(model).strip() not in ("1", "2", "3"):
        raise click.UsageError(f"--model must be one of 1, 2, 3 (got {model!r})")
    m = int(model)
    needle = build_needle(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material)
    if smooth_window and (smooth_window % 2 == 0 or smooth_window <= smooth_order):
        raise click.UsageError(f"--smooth must be an odd integer > --smooth-order {smooth_order}, or 0 (got {smooth_window!r})")
    mapping = _mapping(columns, FORCE_TORQUE_COLUMNS)
    out = output_file("--out", out_path, overwrite, None, [recording])
    plot = output_file("--plot", plot_path, overwrite, PLOT_SUFFIXES, [recording])
    if out is not None and plot is not None and out.resolve() == plot.resolve():
        raise click.UsageError(f"--plot must differ from --out (got {plot_path!r} for both)")

    rec = library(lambda: read_force_torque_csv(recording, columns=mapping))
    label = mapping.get("depth_mm", ("depth_mm", 1.0))[0]
    run = library(
        lambda: run_virtual_sensor(
            rec, model=m, needle_length=needle.length, flexural_rigidity=needle.flexural_rigidity,
            sensor_offset=sensor_offset_mm / 1e3, exact_loads=exact_loads, min_inserted_length=min_inserted_mm / 1e3,
            flip_force=flip_force, flip_moment=flip_moment, tare=tare,
            smooth_window="auto" if smooth_window is None else smooth_window, smooth_order=smooth_order,
        ),
        {**_FLAGS, "depth_mm": label},
    )
    if out is not None:
        _write_results(out, run, recording)
    if plot is not None:
        from ..plotting import plot_virtual_sensor

        plot_virtual_sensor(plot, run.recording, run.result, model=m, exact_loads=exact_loads, truth=run.truth)
    if as_json:
        emit_json(_virtual_sensor_json(run, m, exact_loads, gauge, needle, sensor_offset_mm))
        return
    _print_virtual_sensor(run, m, exact_loads, needle, sensor_offset_mm / 1e3, min_inserted_mm / 1e3, out, plot)


def _write_results(out, run, recording):
    from ..sensing.recordings import write_csv

    rec, res = run.recording, run.result
    columns = {
        "time_s": rec.time,
        "depth_mm": rec.depth * 1e3,
        "force_y_n": rec.force,
        "moment_x_nm": rec.moment,
        "load_1_n": res.load_1,
        "load_2_n": res.load_2,
        "position_1_mm": res.position_1 * 1e3,
        "position_2_mm": res.position_2 * 1e3,
        "tip_deflection_mm": res.tip_deflection * 1e3,
        "flags": res.flags,
    }
    if run.truth is not None:
        columns["true_deflection_mm"] = run.truth * 1e3
    library(lambda: write_csv(out, columns, protect=[recording]))


def _virtual_sensor_json(run, m, exact_loads, gauge, needle, sensor_offset_mm) -> dict:
    rec, res, t = run.recording, run.result, run.tare
    obj = {
        "model": m,
        "exact_loads": bool(exact_loads),
        "needle": {
            "gauge": gauge,
            "length_mm": needle.length * 1e3,
            "r_out_mm": needle.outer_radius * 1e3,
            "r_in_mm": needle.inner_radius * 1e3,
            "youngs_gpa": needle.youngs_modulus / 1e9,
            "flexural_rigidity_nm2": needle.flexural_rigidity,
        },
        "sensor_offset_mm": sensor_offset_mm,
        "tare": None if t is None or not t.n_samples else {"force_n": t.force, "moment_nm": t.moment, "samples": t.n_samples},
        "smooth": None if run.window is None else {"window": run.window, "order": run.order},
        "flag_counts": {"not_inserted": int(res.not_inserted.sum()), "ill_conditioned": int(res.ill_conditioned.sum())},
        "time_s": rec.time,
        "depth_mm": rec.depth * 1e3,
        "tip_deflection_mm": res.tip_deflection * 1e3,
        "load_1_n": res.load_1,
        "load_2_n": res.load_2,
        "flags": res.flags,
    }
    e = run.truth_error
    if e is not None:
        obj["truth"] = {"column": e.column, "mean_absolute_error_mm": e.mean_absolute * 1e3,
                        "max_absolute_error_mm": e.max_absolute * 1e3, "final_error_mm": e.final * 1e3,
                        "samples": e.n_samples}
    return obj


def _print_virtual_sensor(run, m, exact, needle, c, s_min, out, plot):
    import numpy as np
    from rich.table import Table

    from ..sensing.virtual_sensor import MODELS

    rec, res, tare_info = run.recording, run.result, run.tare
    con = _console()
    head = Table(title=f"virtual sensor — model {m}: {MODELS[m].name}", show_header=False)
    head.add_column("", style="bold")
    head.add_column("")
    head.add_row("deflection of", "distributed loads (exact)" if exact else "point loads at the centroids (Lehmann et al.)")
    head.add_row("needle", f"L = {needle.length * 1e3:g} mm, EI = {needle.flexural_rigidity:.4g} N·m², c = {c * 1e3:g} mm")
    head.add_row("samples", f"{len(rec)} at {rec.sample_rate:.4g} Hz, depth {rec.depth.min() * 1e3:.4g} to {rec.depth.max() * 1e3:.4g} mm")
    head.add_row(
        "tare",
        "none" if tare_info is None else tare_info.note if tare_info.note
        else f"{tare_info.force:.4g} N, {tare_info.moment:.4g} N·m (mean of {tare_info.n_samples} pre-contact samples)",
    )
    smoothing = "none" if run.window is None else f"Savitzky–Golay, window {run.window}, order {run.order}"
    if run.window is not None and rec.sample_rate > 0:
        smoothing += f" ({run.window / rec.sample_rate:.3g} s)"
    head.add_row("smoothing", smoothing)
    n_out, n_ill = int(res.not_inserted.sum()), int(res.ill_conditioned.sum())
    head.add_row("flagged", f"{n_out} not inserted (δ = 0), {n_ill} with l_in < {s_min * 1e3:g} mm (loads floored)")
    defl = res.tip_deflection * 1e3
    head.add_row("tip deflection", f"{defl[-1]:.3f} mm at the end, max |δ| {np.abs(defl).max():.3f} mm")
    e = run.truth_error
    if e is not None:
        head.add_row("measured δ", f"column {e.column} ({e.n_samples} inserted samples)")
        head.add_row("error", f"mean |e| {e.mean_absolute * 1e3:.3f} mm, max {e.max_absolute * 1e3:.3f} mm, "
                              f"{e.final * 1e3:+.3f} mm at the end")
    if out is not None:
        head.add_row("written", str(out))
    if plot is not None:
        head.add_row("plot", str(plot))
    con.print(head)

    tab = Table(title="at depth")
    cols = ["depth mm", "F_R N", "M_R N·m", "F_1 N", "F_2 N", "δ mm"] + (["δ measured mm"] if run.truth is not None else [])
    for col in cols:
        tab.add_column(col, justify="right")
    dmax = float(rec.depth.max())
    if dmax > 0:
        for level in np.linspace(0, dmax, 8)[1:]:
            i = int(np.flatnonzero(rec.depth >= level - 1e-12)[0])
            row = [f"{rec.depth[i] * 1e3:.1f}", f"{rec.force[i]:.4f}", f"{rec.moment[i]:.5f}",
                   f"{res.load_1[i]:.4f}", f"{res.load_2[i]:.4f}", f"{defl[i]:.3f}"]
            if run.truth is not None:
                row.append(f"{run.truth[i] * 1e3:.3f}")
            tab.add_row(*row)
        con.print(tab)


# ---------------------------------------------------------------------- tip-load
@click.command("tip-load")
@click.argument("recordings", nargs=-1, metavar="AXIAL.csv [AXIAL2.csv ...]")
@click.option("--thickness-mm", type=Number(positive=True, unit="mm"), default=None,
              help="Thickness d_1 of the thin sample, mm.")
@click.option("--bevel-deg", type=Number(0.0, 90.0, unit="degrees", open_high=True), default=20.0, show_default=True,
              help="Bevel angle β, degrees.")
@click.option("--exit-depth-mm", type=Number(positive=True, unit="mm"), default=None,
              help="Exit depth, mm (default: detected from each recording).")
@click.option("--plateau-margin-mm", type=Number(positive=True, unit="mm"), default=None,
              help="Plateau starts this far past the exit, mm (default d_1/4).")
@click.option("--flip-force", is_flag=True, help="Negate axial_force_n (compression recorded as negative).")
@click.option("--tare/--no-tare", default=None, help="Remove the mean of the samples before contact (default: if there are any).")
@click.option("--column", "columns", multiple=True, metavar="NAME=HEADER[*SCALE]", help="Map a canonical column to the file's header.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--plot", "plot_path", default=None, metavar="fig.png",
              help="Plot the force curves with the fitted cutting line, exit and plateau (Rossa et al. Fig. 10).")
@click.option("--force", "overwrite", is_flag=True, help="Replace an existing --plot file.")
def tip_load_cmd(recordings, thickness_mm, bevel_deg, exit_depth_mm, plateau_margin_mm, flip_force, tare, columns, as_json,
                 plot_path, overwrite):
    """Transverse tip load Q from axial force through a thin sample (Rossa et al. §V-C, eq. 15)."""
    from ..sensing.pipeline import prepare_axial
    from ..sensing.recordings import AXIAL_COLUMNS, read_axial_force_csv
    from ..sensing.tip_load import identify_tip_load

    if not recordings:
        raise click.UsageError("AXIAL.csv must be given at least once (got no recording)")
    if thickness_mm is None:
        raise click.UsageError("--thickness-mm must be given, the sample thickness in mm (got nothing)")
    d1 = thickness_mm / 1e3
    beta_deg = bevel_deg
    exit_d = None if exit_depth_mm is None else exit_depth_mm / 1e3
    margin = None if plateau_margin_mm is None else plateau_margin_mm / 1e3
    mapping = _mapping(columns, AXIAL_COLUMNS)
    plot = output_file("--plot", plot_path, overwrite, PLOT_SUFFIXES, recordings)
    recs, tares = [], []
    for path in recordings:
        rec = library(lambda: read_axial_force_csv(path, columns=mapping))
        rec, t = library(lambda: prepare_axial(rec, flip_force=flip_force, tare=tare))
        recs.append(rec)
        tares.append(t)
    summary = library(
        lambda: identify_tip_load(
            recs, thickness=d1, bevel_angle=math.radians(beta_deg), exit_depth=exit_d, plateau_margin=margin
        )
    )
    std = summary.transverse_load_std
    if plot is not None:
        from ..plotting import plot_tip_load

        plot_tip_load(plot, recs, summary)
    if as_json:
        obj = {
            "friction_n_per_mm": summary.friction_per_length / 1e3,
            "axial_force_n": summary.axial_force,
            "transverse_load_n": summary.transverse_load,
            "transverse_load_std_n": None if math.isnan(std) else std,
            "n_trials": summary.n_trials,
            "thickness_mm": d1 * 1e3,
            "bevel_deg": beta_deg,
            "trials": [
                {
                    "file": t.source,
                    "exit_depth_mm": t.exit_depth * 1e3,
                    "exit_detected": t.exit_detected,
                    "friction_n_per_mm": t.friction_per_length / 1e3,
                    "plateau_force_n": t.plateau_force,
                    "axial_force_n": t.axial_force,
                    "transverse_load_n": t.transverse_load,
                    "tare_n": None if tr is None or not tr.n_samples else tr.force,
                }
                for t, tr in zip(summary.trials, tares)
            ],
        }
        emit_json(obj)
        return
    from rich.table import Table

    con = _console()
    tab = Table(title=f"tip load — d_1 = {d1 * 1e3:g} mm, β = {beta_deg:g}°")
    for col in ("trial", "exit mm", "b N/mm", "F_2 N", "P N", "Q N"):
        tab.add_column(col, justify="right")
    for t in summary.trials:
        tab.add_row(
            Path(t.source).name, f"{t.exit_depth * 1e3:.2f}{'' if t.exit_detected else ' (given)'}",
            f"{t.friction_per_length / 1e3:.4f}", f"{t.plateau_force:.3f}", f"{t.axial_force:.3f}",
            f"{t.transverse_load:.3f}",
        )
    con.print(tab)
    for path, tr in zip(recordings, tares):
        if tr is not None and tr.note:
            con.print(f"note: {Path(path).name}: {tr.note}")
    res = Table(title=f"mean of {summary.n_trials} (Rossa et al. Table I)", show_header=False)
    res.add_column("", style="bold")
    res.add_column("", justify="right")
    res.add_row("friction b [N/mm]", f"{summary.friction_per_length / 1e3:.4f}")
    res.add_row("axial force P [N]", f"{summary.axial_force:.3f}")
    res.add_row("transverse load Q [N]", f"{summary.transverse_load:.3f}")
    res.add_row("Q standard dev. σ [N]", "—" if math.isnan(std) else f"± {std:.3f}")
    if plot is not None:
        res.add_row("plot", str(plot))
    con.print(res)


def register(group: click.Group) -> None:
    """Add ``virtual-sensor`` and ``tip-load`` to the main command group."""
    group.add_command(virtual_sensor_cmd)
    group.add_command(tip_load_cmd)
