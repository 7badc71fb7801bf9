"""CLI commands ``virtual-sensor`` and ``tip-load``.

:func:`register` adds both to the main ``needlebend`` group::

    needlebend virtual-sensor RECORDING.csv --model 1|2|3 --gauge 18 --length-mm 200 \\
        --sensor-offset-mm 0 [--smooth WINDOW] [--exact-loads] [--json] [--out result.csv] [--plot fig.png]
    needlebend tip-load AXIAL.csv [AXIAL2.csv ...] --thickness-mm 20 --bevel-deg 20 [--json]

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

import json
import math
from dataclasses import replace
from pathlib import Path

import click
import numpy as np

from .common import PLOT_SUFFIXES, build_needle, needle_options, output_file
from ..sensing.recordings import (
    AXIAL_COLUMNS,
    FORCE_TORQUE_COLUMNS,
    parse_column_mapping,
    read_axial_force_csv,
    read_force_torque_csv,
    remove_tare,
    smooth,
    write_csv,
)
from ..sensing.tip_load import identify_tip_load
from ..sensing.virtual_sensor import MODELS, estimate_tip_deflection

__all__ = ["register", "virtual_sensor_cmd", "tip_load_cmd"]


# ---------------------------------------------------------------------- parsing
def _number(name: str, text, *, unit: str = "", positive: bool = False, nonneg: bool = False) -> float:
    u = f" {unit}" if unit else ""
    want = f"a finite number > 0{u}" if positive else f"a finite number >= 0{u}" if nonneg else f"a finite number of{u}" if u else "a finite number"
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise click.UsageError(f"{name} must be {want} (got {text!r})") from None
    if not math.isfinite(x) or (positive and x <= 0) or (nonneg and x < 0):
        raise click.UsageError(f"{name} must be {want} (got {text!r})")
    return x


def _integer(name: str, text, lo: int, hi: int | None = None) -> int:
    rng = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
    try:
        x = int(str(text).strip())
    except ValueError:
        raise click.UsageError(f"{name} must be an integer {rng} (got {text!r})") from None
    if x < lo or (hi is not None and x > hi):
        raise click.UsageError(f"{name} must be an integer {rng} (got {text!r})")
    return x


def _guard(fn):
    """Run ``fn`` turning library ValueErrors into one-line UsageErrors."""
    try:
        return fn()
    except ValueError as exc:
        raise click.UsageError(str(exc).splitlines()[0]) from None


def _tare(rec, tare: bool | None):
    """Tare ``auto`` (None): only if samples before contact exist."""
    if tare is False:
        return rec, None
    if tare is None and not np.any(rec.depth <= 0):
        return rec, None
    return _guard(lambda: remove_tare(rec))


def _console():
    from rich.console import Console

    return Console()


# ---------------------------------------------------------------------- virtual-sensor
@click.command("virtual-sensor")
@click.argument("recording", metavar="RECORDING.csv")
@click.option("--model", "model", metavar="1|2|3", help="Load model of Lehmann et al. §II (1: two triangles, 2: triangle + tip, 3: uniform + tip).")
@needle_options
@click.option("--sensor-offset-mm", default="0", show_default=True, help="c: needle base to sensor origin, mm.")
@click.option("--smooth", "smooth_window", default=None, metavar="WINDOW", help="Savitzky–Golay window (odd, samples) for force and moment.")
@click.option("--smooth-order", default="2", show_default=True, help="Savitzky–Golay polynomial order.")
@click.option("--exact-loads", is_flag=True, help="Deflection of the distributed loads, not the paper's point loads.")
@click.option("--flip-force", is_flag=True, help="Negate force_y_n (sensor mounted the other way).")
@click.option("--flip-moment", is_flag=True, help="Negate moment_x_nm (sensor mounted the other way).")
@click.option("--tare/--no-tare", default=None, help="Remove the mean of the pre-contact samples (default: if there are any).")
@click.option("--column", "columns", multiple=True, metavar="NAME=HEADER[*SCALE]", help="Map a canonical column to the file's header, with an optional unit scale.")
@click.option("--min-inserted-mm", default="1", show_default=True, help="Below this inserted length the loads are flagged ill-conditioned.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--out", "out_path", default=None, metavar="result.csv", help="Write the per-sample results as CSV.")
@click.option("--plot", "plot_path", default=None, metavar="fig.png", help="Plot force, moment and deflection against depth.")
@click.option("--force", "overwrite", is_flag=True, help="Replace existing --out / --plot files.")
def virtual_sensor_cmd(
    recording, model, gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material, sensor_offset_mm, smooth_window, smooth_order,
    exact_loads, flip_force, flip_moment, tare, columns, min_inserted_mm, as_json, out_path, plot_path, overwrite,
):
    """Tip deflection from the force/torque sensor at the needle base (Lehmann et al.)."""
    if model is None:
        raise click.UsageError("--model must be one of 1, 2, 3 (got nothing)")
    if str(model).strip() not in ("1", "2", "3"):
        raise click.UsageError(f"--model must be one of 1, 2, 3 (got {model!r})")
    m = int(model)
    needle = build_needle(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material)
    c = _number("--sensor-offset-mm", sensor_offset_mm, unit="mm", nonneg=True) / 1e3
    s_min = _number("--min-inserted-mm", min_inserted_mm, unit="mm", positive=True) / 1e3
    order = _integer("--smooth-order", smooth_order, 0, 10)
    window = None if smooth_window is None else _integer("--smooth", smooth_window, 1)
    if window is not None and (window % 2 == 0 or window <= order):
        raise click.UsageError(f"--smooth must be an odd integer > --smooth-order {order} (got {smooth_window!r})")
    mapping = _guard(lambda: parse_column_mapping(columns, FORCE_TORQUE_COLUMNS))
    out = output_file("--out", out_path, overwrite, None, [recording])
    plot = output_file("--plot", plot_path, overwrite, PLOT_SUFFIXES, [recording])
    if out is not None and plot is not None and out.resolve() == plot.resolve():
        raise click.UsageError(f"--plot must differ from --out (got {plot_path!r} for both)")

    rec = _guard(lambda: read_force_torque_csv(recording, columns=mapping))
    L = needle.length
    over = rec.depth > L * (1 + 1e-12)
    if over.any():
        i = int(np.flatnonzero(over)[0])
        label = mapping.get("depth_mm", ("depth_mm", 1.0))[0]
        raise click.UsageError(
            f"{label} at row {rec.rows[i]} must be <= the needle length {L * 1e3:g} mm (got {rec.depth[i] * 1e3:g})"
        )
    if flip_force or flip_moment:
        rec = replace(
            rec,
            force=-rec.force if flip_force else rec.force,
            moment=-rec.moment if flip_moment else rec.moment,
        )
    rec, tare_info = _tare(rec, tare)
    if window is not None:
        if window > len(rec):
            raise click.UsageError(f"--smooth must be <= the {len(rec)} samples of the recording (got {window})")
        rec = _guard(lambda: smooth(rec, window, order))
    res = _guard(
        lambda: estimate_tip_deflection(
            rec.force, rec.moment, rec.depth, model=m, needle_length=L, flexural_rigidity=needle.flexural_rigidity,
            sensor_offset=c, exact_loads=exact_loads, min_inserted_length=s_min,
        )
    )
    defl_mm = res.tip_deflection * 1e3
    n_out = int(res.not_inserted.sum())
    n_ill = int(res.ill_conditioned.sum())
    if out is not None:
        _guard(
            lambda: write_csv(
                out,
                {
                    "time_s": rec.time,
                    "depth_mm": rec.depth * 1e3,
                    "force_y_n": rec.force,
                    "moment_x_nm": rec.moment,
                    "load_1_n": res.load_1,
                    "load_2_n": res.load_2,
                    "position_1_mm": res.position_1 * 1e3,
                    "position_2_mm": res.position_2 * 1e3,
                    "tip_deflection_mm": defl_mm,
                    "flags": res.flags,
                },
                protect=[recording],
            )
        )
    if plot is not None:
        _plot_virtual_sensor(plot, rec, res, m, exact_loads)

    if as_json:
        obj = {
            "model": m,
            "exact_loads": bool(exact_loads),
            "needle": {
                "gauge": gauge,
                "length_mm": L * 1e3,
                "r_out_mm": needle.outer_radius * 1e3,
                "r_in_mm": needle.inner_radius * 1e3,
                "youngs_gpa": needle.youngs_modulus / 1e9,
                "flexural_rigidity_nm2": needle.flexural_rigidity,
            },
            "sensor_offset_mm": c * 1e3,
            "tare": None if tare_info is None else {
                "force_n": tare_info.force, "moment_nm": tare_info.moment, "samples": tare_info.n_samples,
            },
            "smooth": None if window is None else {"window": window, "order": order},
            "flag_counts": {"not_inserted": n_out, "ill_conditioned": n_ill},
            "time_s": rec.time.tolist(),
            "depth_mm": (rec.depth * 1e3).tolist(),
            "tip_deflection_mm": defl_mm.tolist(),
            "load_1_n": res.load_1.tolist(),
            "load_2_n": res.load_2.tolist(),
            "flags": res.flags.tolist(),
        }
        click.echo(json.dumps(obj))
        return
    _print_virtual_sensor(rec, res, m, exact_loads, needle, c, s_min, tare_info, window, order, n_out, n_ill, out, plot)


def _print_virtual_sensor(rec, res, m, exact, needle, c, s_min, tare_info, window, order, n_out, n_ill, out, plot):
    from rich.table import Table

    con = _console()
    head = Table(title=f"virtual sensor — model {m}: {MODELS[m].name}", show_header=False)
    head.add_column("", style="bold")
    head.add_column("")
    head.add_row("deflection of", "distributed loads (exact)" if exact else "point loads at the centroids (seed)")
    head.add_row("needle", f"L = {needle.length * 1e3:g} mm, EI = {needle.flexural_rigidity:.4g} N·m², c = {c * 1e3:g} mm")
    head.add_row("samples", f"{len(rec)} at {rec.sample_rate:.4g} Hz, depth {rec.depth.min() * 1e3:.4g} to {rec.depth.max() * 1e3:.4g} mm")
    head.add_row(
        "tare",
        "none" if tare_info is None
        else f"{tare_info.force:.4g} N, {tare_info.moment:.4g} N·m (mean of {tare_info.n_samples} pre-contact samples)",
    )
    head.add_row("smoothing", "none" if window is None else f"Savitzky–Golay, window {window}, order {order}")
    head.add_row("flagged", f"{n_out} not inserted (δ = 0), {n_ill} with l_in < {s_min * 1e3:g} mm (loads floored)")
    defl = res.tip_deflection * 1e3
    head.add_row("tip deflection", f"{defl[-1]:.3f} mm at the end, max |δ| {np.abs(defl).max():.3f} mm")
    if out is not None:
        head.add_row("written", str(out))
    if plot is not None:
        head.add_row("plot", str(plot))
    con.print(head)

    tab = Table(title="at depth")
    for col in ("depth mm", "F_R N", "M_R N·m", "F_1 N", "F_2 N", "δ mm"):
        tab.add_column(col, justify="right")
    dmax = float(rec.depth.max())
    if dmax > 0:
        for level in np.linspace(0, dmax, 8)[1:]:
            i = int(np.flatnonzero(rec.depth >= level - 1e-12)[0])
            tab.add_row(
                f"{rec.depth[i] * 1e3:.1f}", f"{rec.force[i]:.4f}", f"{rec.moment[i]:.5f}",
                f"{res.load_1[i]:.4f}", f"{res.load_2[i]:.4f}", f"{defl[i]:.3f}",
            )
        con.print(tab)


def _plot_virtual_sensor(path, rec, res, m, exact):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = rec.depth * 1e3
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.plot(d, rec.force, lw=0.8, label="F_R [N]")
    ax1.plot(d, rec.moment * 10, lw=0.8, label="M_R ×10 [N·m]")
    ax1.axhline(0, color="0.7", lw=0.5)
    ax1.set_ylabel("base load")
    ax1.legend(loc="best")
    ax2.plot(d, res.tip_deflection * 1e3, lw=1.0, color="C3")
    ax2.set_ylabel("tip deflection [mm]")
    ax2.set_xlabel("insertion depth [mm]")
    ax2.set_title(f"model {m}, {'exact distributed loads' if exact else 'point loads'}", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------- tip-load
@click.command("tip-load")
@click.argument("recordings", nargs=-1, metavar="AXIAL.csv [AXIAL2.csv ...]")
@click.option("--thickness-mm", default=None, help="Thickness d_1 of the thin sample, mm.")
@click.option("--bevel-deg", default="20", show_default=True, help="Bevel angle β, degrees.")
@click.option("--exit-depth-mm", default=None, help="Exit depth, mm (default: detected from each recording).")
@click.option("--plateau-margin-mm", default=None, help="Plateau starts this far past the exit, mm (default d_1/4).")
@click.option("--flip-force", is_flag=True, help="Negate axial_force_n (compression recorded as negative).")
@click.option("--tare/--no-tare", default=None, help="Remove the mean of the samples before contact (default: if there are any).")
@click.option("--column", "columns", multiple=True, metavar="NAME=HEADER[*SCALE]", help="Map a canonical column to the file's header.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def tip_load_cmd(recordings, thickness_mm, bevel_deg, exit_depth_mm, plateau_margin_mm, flip_force, tare, columns, as_json):
    """Transverse tip load Q from axial force through a thin sample (Rossa et al. §V-C, eq. 15)."""
    if not recordings:
        raise click.UsageError("AXIAL.csv must be given at least once (got no recording)")
    if thickness_mm is None:
        raise click.UsageError("--thickness-mm must be given, the sample thickness in mm (got nothing)")
    d1 = _number("--thickness-mm", thickness_mm, unit="mm", positive=True) / 1e3
    beta_deg = _number("--bevel-deg", bevel_deg, unit="degrees")
    if not 0 < beta_deg < 90:
        raise click.UsageError(f"--bevel-deg must be in (0, 90) degrees (got {bevel_deg!r})")
    exit_d = None if exit_depth_mm is None else _number("--exit-depth-mm", exit_depth_mm, unit="mm", positive=True) / 1e3
    margin = None
    if plateau_margin_mm is not None:
        margin = _number("--plateau-margin-mm", plateau_margin_mm, unit="mm", positive=True) / 1e3
    mapping = _guard(lambda: parse_column_mapping(columns, AXIAL_COLUMNS))
    recs, tares = [], []
    for path in recordings:
        rec = _guard(lambda: read_axial_force_csv(path, columns=mapping))
        if flip_force:
            rec = replace(rec, force=-rec.force)
        rec, t = _tare(rec, tare)
        recs.append(rec)
        tares.append(t)
    summary = _guard(
        lambda: identify_tip_load(
            recs, thickness=d1, bevel_angle=math.radians(beta_deg), exit_depth=exit_d, plateau_margin=margin
        )
    )
    std = summary.transverse_load_std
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
                    "tare_n": None if tr is None else tr.force,
                }
                for t, tr in zip(summary.trials, tares)
            ],
        }
        click.echo(json.dumps(obj))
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
    res = Table(title=f"mean of {summary.n_trials} (Rossa et al. Table I)", show_header=False)
    res.add_column("", style="bold")
    res.add_column("", justify="right")
    res.add_row("friction b [N/mm]", f"{summary.friction_per_length / 1e3:.4f}")
    res.add_row("axial force P [N]", f"{summary.axial_force:.3f}")
    res.add_row("transverse load Q [N]", f"{summary.transverse_load:.3f}")
    res.add_row("Q standard dev. σ [N]", "—" if math.isnan(std) else f"± {std:.3f}")
    con.print(res)


def register(group: click.Group) -> None:
    """Add ``virtual-sensor`` and ``tip-load`` to the main command group."""
    group.add_command(virtual_sensor_cmd)
    group.add_command(tip_load_cmd)
