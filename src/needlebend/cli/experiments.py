"""CLI commands ``simulate``, ``check``, ``evaluate`` and ``demo-chain``.

:func:`register` adds them to the main ``needlebend`` group::

    needlebend simulate --preset gelatin --insertions 10 --out DATASET [--images] [--seed 1] [--force]
    needlebend check DATASET
    needlebend evaluate DATASET --out REPORT/ [--sampled-depth-mm D] [--sweep-mm START:STOP:STEP] [--force]
    needlebend demo-chain [--plot out/chain.png] [--force] [--json] [--preset biological] [--seed 1]
                          [--sampled-depth-mm 40] [--dataset DIR]

Lengths are in mm on the command line (the flag names say so). Bad input
raises :class:`click.UsageError` with a one-line message (the main entry
point prints ``error: …`` and exits 2). ``check`` prints every problem as
``file, row R, column C: message`` and then fails with the count. No output
folder that exists and is not empty is written into without ``--force``.
"""

from __future__ import annotations

import shlex
from pathlib import Path

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ..experiments import dataset as ds_mod
from .common import Integer, Number, emit_json, n_links_type, output_file, output_folder, parse_numbers, plural
from ..experiments.presets import PRESETS

__all__ = ["register", "simulate_cmd", "check_cmd", "evaluate_cmd", "demo_chain_cmd"]


def _progress(console: Console, label: str):
    return Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=console)


_MM = Number(unit="mm")
_STEP_MM = Number(0.1, 20.0, unit="mm", closed_low=True)
_SEED = Integer(0)


def _within(flag: str, value: float | None, allowed: Number, why: str = "") -> float | None:
    """``value`` unchanged, or a usage error ``<flag> must be <allowed><why> (got value)`` (a range known only now)."""
    if value is not None and not allowed.check(value):
        raise click.UsageError(f"{flag} must be {allowed.want()}{why} (got {value:g})")
    return value


def _out_folder(path: str, force: bool, flag: str = "--out", inputs=()) -> Path:
    """The output folder, checked before any work (the one rule: needlebend._checks.check_output_folder)."""
    return output_folder(flag, path, force, inputs=inputs)


@click.command("simulate")
@click.option("--preset", type=click.Choice(sorted(PRESETS)), required=True, help="Tissue preset (Rossa et al.'s four tissues).")
@click.option("--insertions", type=Integer(1, 1000), default=10, show_default=True, help="Number of insertions, 1–1000.")
@click.option("--out", "out", type=str, required=True, help="Dataset folder to create.")
@click.option("--seed", type=_SEED, default=1, show_default=True, help="Seed of the random generator.")
@click.option("--probe-plane-mm", type=_MM, default=40.0, show_default=True,
              help="Depth of the fixed probe's plane, mm (probe_deflection_mm); 0 for none.")
@click.option("--images", is_flag=True,
              help="Render ultrasound (and, for the phantoms, camera) frames and measure the deflections from them.")
@click.option("--us-step-mm", type=_STEP_MM, default=1.0, show_default=True, help="With --images: an ultrasound frame every this many mm.")
@click.option("--camera-step-mm", type=_STEP_MM, default=2.0, show_default=True, help="With --images: a camera frame every this many mm.")
@click.option("--jobs", type=Integer(1, 64), default=2, show_default=True,
              help="With --images: processes rendering and measuring the images, 1–64 (the dataset does not depend on it).")
@click.option("--force", is_flag=True, help="Write into a non-empty --out folder.")
def simulate_cmd(preset, insertions, out, seed, probe_plane_mm, images, us_step_mm, camera_step_mm, jobs, force):
    """Simulate insertions with the ground-truth simulator and write a dataset.

    Without --images the measured deflections are the truth plus the documented noise; with --images they are
    tracked in rendered transverse ultrasound frames (probe following the tip, and the fixed probe) and, for the
    phantoms, segmented in camera frames, written as PLUS sequence metafiles under DATASET/images/.
    """
    from ..experiments.simulate import ImageMeasurement, image_pipeline_available, simulate_experiment

    p = PRESETS[preset]
    _within("--probe-plane-mm", probe_plane_mm,
            Number(0.0, p.final_depth * 1e3, unit="mm", closed_low=True, open_high=True))
    measure = None
    if images:
        if not image_pipeline_available():
            raise click.UsageError("--images needs the image pipeline (needlebend.imaging.synthetic, needlebend.imaging.transverse), "
                                   "which cannot be imported; run without --images")
        measure = ImageMeasurement.for_preset(p, us_step=us_step_mm * 1e-3, camera_step=camera_step_mm * 1e-3)
    folder = _out_folder(out, force)
    console = Console(stderr=True)
    with _progress(console, f"simulating {preset}") as bar:
        task = bar.add_task("insertions", total=insertions)
        try:
            path = simulate_experiment(p, insertions, folder, seed=seed, force=force,
                                       probe_plane_depth=probe_plane_mm * 1e-3 if probe_plane_mm > 0 else None, measure=measure,
                                       progress=lambda done, total: bar.update(task, completed=done), workers=jobs)
        except (ValueError, FileExistsError) as exc:
            raise click.UsageError(str(exc).splitlines()[0]) from None
    how = "deflections measured from images" if images else "deflections from the noise model"
    click.echo(f"dataset written to {path} ({plural(insertions, 'insertion')}, preset {preset}, seed {seed}; {how})")


@click.command("check")
@click.argument("dataset", type=str)
def check_cmd(dataset):
    """Validate a dataset folder; print every problem with file, row and column."""
    problems = ds_mod.validate(dataset)
    if problems:
        for p in problems:
            click.echo(str(p))
        raise click.UsageError(f"{dataset}: {len(problems)} problem{'s' if len(problems) > 1 else ''} (first: {problems[0]})")
    d = ds_mod.load(dataset)
    n_frames = sum(ins.depth.size for ins in d.insertions)
    n_shapes = sum(len(ins.shapes) for ins in d.insertions)
    shapes = f", {plural(n_shapes, 'shape')}" if n_shapes else ""
    click.echo(f"{dataset}: valid ({plural(len(d.insertions), 'insertion')}, {plural(n_frames, 'frame')}{shapes}, "
               f"tissue {d.metadata['tissue']['name']!r})")


@click.command("evaluate")
@click.argument("dataset", type=str)
@click.option("--out", "out", type=str, required=True, help="Report folder to create (not the dataset nor inside it).")
@click.option("--sampled-depth-mm", type=_MM, default=None,
              help="Sampled depth D of Fig. 11, the baselines and the comparison, mm [default: the measured depth nearest "
                   "4/7 of the final depth, 80 mm of 140].")
@click.option("--sweep-mm", type=str, default=None,
              help="Fig. 12 sampled depths START:STOP:STEP, mm [default: 3/14 to 14/14 of the final depth by 1/28, "
                   "30:140:5 for 140 mm, or the measured depths when fewer].")
@click.option("--reference", type=click.Choice(["auto", "truth", "measured"]), default="auto", show_default=True,
              help="Errors against the truth (if the dataset has it) or the measurement.")
@click.option("--tip-load-n", type=Number(0.0, 1000.0, unit="N"), default=None, help="Tip load Q, N (default: from the thin-sample recordings).")
@click.option("--n-links", type=n_links_type(), default=50, show_default=True, help="Number of rigid links of the lumped model.")
@click.option("--scheme", type=click.Choice(["hencky", "paper"]), default="hencky", show_default=True,
              help="Discretisation of the lumped model (docs/method.md).")
@click.option("--force", is_flag=True, help="Replace the report in a non-empty --out folder.")
def evaluate_cmd(dataset, out, sampled_depth_mm, sweep_mm, reference, tip_load_n, n_links, scheme, force):
    """Run the papers' evaluation protocol and write a Markdown + HTML report."""
    from ..experiments.evaluation import MAX_SWEEP_DEPTHS, EvaluationSettings, evaluate
    from ..experiments.report import write_report

    try:
        d = ds_mod.load(dataset)
    except ds_mod.DatasetError as exc:
        raise click.UsageError(f"{dataset}: {exc}") from None
    length_mm = d.needle.length * 1e3
    final_mm = d.final_depth * 1e3
    _within("--sampled-depth-mm", sampled_depth_mm, Number(0.0, final_mm, unit="mm"), ", the final depth")
    sweep = {}
    if sweep_mm is not None:
        a, b, c = parse_numbers("--sweep-mm", sweep_mm, (3,), layout="START:STOP:STEP in mm, e.g. 30:140:5", sep=":")
        if not (0 < a <= b <= length_mm and c > 0):
            raise click.UsageError(f"--sweep-mm needs 0 < START <= STOP <= {length_mm:g} mm and STEP > 0 (got {sweep_mm!r})")
        if (b - a) / c + 1 > MAX_SWEEP_DEPTHS:
            raise click.UsageError(f"--sweep-mm STEP must be in [{(b - a) / (MAX_SWEEP_DEPTHS - 1):g}, inf) mm for {a:g}:{b:g}, "
                                   f"at most {MAX_SWEEP_DEPTHS} sampled depths (got {c:g})")
        sweep = {"sweep_start": a * 1e-3, "sweep_stop": b * 1e-3, "sweep_step": c * 1e-3}
    if reference == "truth" and any(ins.true_tip_deflection is None for ins in d.insertions):
        raise click.UsageError("--reference truth needs the column true_tip_deflection_mm in every insertion table")
    folder = _out_folder(out, force, inputs=(dataset,))
    st = EvaluationSettings(sampled_depth=None if sampled_depth_mm is None else sampled_depth_mm * 1e-3, **sweep,
                            n_links=n_links, scheme=scheme, reference=reference, tip_load=tip_load_n)
    console = Console(stderr=True)
    with _progress(console, "evaluating") as bar:
        task = bar.add_task("work", total=None)
        try:
            ev = evaluate(d, st, progress=lambda done, total: bar.update(task, completed=done, total=total))
        except ValueError as exc:
            raise click.UsageError(str(exc).splitlines()[0]) from None
    command = (f"needlebend evaluate {shlex.quote(dataset)} --out {shlex.quote(out)}"
               + (f" --sampled-depth-mm {sampled_depth_mm:g}" if sampled_depth_mm is not None else "")
               + (f" --sweep-mm {shlex.quote(sweep_mm)}" if sweep_mm is not None else "")
               + f" --reference {reference} --n-links {n_links} --scheme {scheme}"
               + (f" --tip-load-n {tip_load_n:g}" if tip_load_n is not None else "") + (" --force" if force else ""))
    try:
        write_report(ev, folder, force=force, command=command, dataset_path=str(dataset))
    except FileExistsError as exc:
        raise click.UsageError(str(exc)) from None
    below = ev.fig12.depth_below
    click.echo(f"report written to {folder / 'report.md'} (and report.html): Q = {ev.tip_load:.4g} N, reference {ev.reference}, "
               f"D = {ev.settings.sampled_depth * 1e3:g} mm; error < 2 mm from D = {below('max_error', 2e-3) * 1e3:g} mm, "
               f"< 1 mm from D = {below('max_error', 1e-3) * 1e3:g} mm"
               + (f"; not run: {', '.join(k.protocol for k in ev.skipped)}" if ev.skipped else ""))


@click.command("demo-chain")
@click.option("--plot", type=str, default="needlebend-chain.png", show_default=True, help="Figure to write (.png, .svg, .pdf).")
@click.option("--force", is_flag=True, help="Replace an existing --plot file; write into a non-empty --dataset folder.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--preset", type=click.Choice(sorted(PRESETS)), default="biological", show_default=True, help="Tissue preset.")
@click.option("--seed", type=_SEED, default=1, show_default=True, help="Seed of the random generator.")
@click.option("--sampled-depth-mm", type=_MM, default=40.0, show_default=True, help="Depth of the one frame used, mm.")
@click.option("--dataset", "keep", type=str, default=None, help="Keep the generated one-insertion dataset in this folder.")
def demo_chain_cmd(plot, force, as_json, preset, seed, sampled_depth_mm, keep):
    """The whole chain on one simulated insertion: transverse frames → tracked deflection → identification
    from the frame at the sampled depth → predicted path to the final depth against the truth."""
    import numpy as np

    from ..experiments.chain import DEMO_STEPS, demo_chain

    final_mm = PRESETS[preset].final_depth * 1e3
    _within("--sampled-depth-mm", sampled_depth_mm, Number(0.0, final_mm, unit="mm"), ", the final depth")
    out = output_file("--plot", plot, force)
    folder = _out_folder(keep, force, "--dataset") if keep is not None else None
    try:
        run = demo_chain(preset, seed=seed, sampled_depth=sampled_depth_mm * 1e-3, plot=out, keep=folder, force=force)
    except ValueError as exc:
        raise click.UsageError(f"--sampled-depth-mm {sampled_depth_mm:g}: {str(exc).splitlines()[0]}") from None
    if as_json:
        emit_json(run.as_dict())
        return
    from rich.table import Table

    r, res = run.result, run.result.identification
    err, tr_err = r.error * 1e3, r.tracking_error * 1e3
    console = Console()
    console.print(f"[bold]{preset}[/bold], seed {seed}: one simulated insertion, {r.depth.size} transverse frames\n"
                  f"  (probe following the tip, a frame every {run.us_step * 1e3:g} mm)\n"
                  f"tracked: needle found in {100 * r.found_fraction:.0f} % of the frames, "
                  f"error median {np.nanmedian(np.abs(tr_err)):.3f} mm, max {np.nanmax(np.abs(tr_err)):.3f} mm\n"
                  f"identified from the frame at {r.observation[0] * 1e3:g} mm (tracked {r.observation[1] * 1e3:.3f} mm),\n"
                  f"  Q = {r.tip_load:.4g} N (Rossa et al. Table I):\n"
                  f"  the paper's pattern search k0 = {res.k0:.5g}, k1 = {res.k1:.4g}")
    table = Table(title=f"tip deflection, frames → tracked → predicted from one frame ({preset})")
    for c in ("depth (mm)", "truth (mm)", "tracked (mm)", "predicted (mm)", "error (mm)"):
        table.add_column(c, justify="right")

    def f(v):
        return "—" if not np.isfinite(v) else f"{v:.3f}"

    for j in run.shown:
        mark = " *" if abs(r.depth[j] - r.observation[0]) < 1e-9 else ""
        table.add_row(f"{r.depth[j] * 1e3:g}{mark}", f(r.truth[j] * 1e3), f(r.tracked[j] * 1e3), f(r.predicted[j] * 1e3), f(err[j]))
    console.print(table)
    console.print(f"* the frame used. Prediction error over 0–{final_mm:g} mm: max {np.nanmax(np.abs(err)):.3f} mm,\n"
                  f"  at {final_mm:g} mm {err[-1]:+.3f} mm (truth {r.truth[-1] * 1e3:.3f} mm)")
    parts = [f"{label} {run.timings[k]:.2f} s" for k, label in DEMO_STEPS]
    console.print("runtime: " + ", ".join(parts[:3]) + ",\n  " + ", ".join(parts[3:]) + f"; total {run.timings['total_s']:.2f} s")
    if out is not None:
        console.print(f"figure written to {out}")
    if folder is not None:
        console.print(f"dataset kept in {folder} (frames: {folder / 'images' / r.insertion / 'us_image.mha'})")


def register(group: click.Group) -> None:
    """Add ``simulate``, ``check``, ``evaluate`` and ``demo-chain`` to ``group``."""
    group.add_command(simulate_cmd)
    group.add_command(check_cmd)
    group.add_command(evaluate_cmd)
    group.add_command(demo_chain_cmd)
