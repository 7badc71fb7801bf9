"""The evaluation report: Markdown + HTML, figures as PNG and SVG, tables as CSV.

:func:`write_report` turns an :class:`needlebend.experiments.evaluation.Evaluation` into a
self-contained folder::

    REPORT/
      report.md, report.html      the tables, the figures, the settings
      settings.json               everything needed to repeat the run
      fig11.png/.svg, fig12.png/.svg, comparison.png/.svg
      fig3_virtual_sensor.png/.svg  Lehmann et al. Fig. 3 (only with force/moment columns)
      fig13.png/.svg              Rossa et al. Fig. 13 (only when the insertions go past 40 mm)
      fig11_insertions.csv, fig11_mean_error.csv, fig12.csv, table2.csv,
      transfer.csv, table1_virtual_sensor.csv, comparison.csv, measurement.csv, baselines.csv, shapes.csv

Lengths are written in mm (column names say so). I/O only; no numerics here.
"""

from __future__ import annotations

import csv
import html
import json
import math
import re
from dataclasses import asdict
from pathlib import Path

from ..plotting import plt  # noqa: E402  selects the Agg backend
import numpy as np  # noqa: E402

from markdown_it import MarkdownIt  # noqa: E402
from .._checks import check_output_folder  # noqa: E402

from .evaluation import Evaluation  # noqa: E402
from .evaluation_results import COMPARISON_COLUMNS  # noqa: E402

__all__ = ["REPORT_FILES", "md_cell", "md_code", "md_table", "plot_chain", "write_report"]

REPORT_FILES = (
    "report.md", "report.html", "settings.json", "fig11.png", "fig11.svg", "fig12.png", "fig12.svg",
    "comparison.png", "comparison.svg", "fig11_insertions.csv", "fig11_mean_error.csv", "fig12.csv",
    "table2.csv", "transfer.csv", "table1_virtual_sensor.csv", "comparison.csv", "measurement.csv", "baselines.csv",
    "shapes.csv",
)


def _mm(x) -> float:
    return float(x) * 1e3 if x is not None and math.isfinite(float(x)) else math.nan


def _fmt(x, nd=3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, (int, np.integer)):
        return str(x)
    return f"{x:.{nd}f}"


def _write_csv(path: Path, header, rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow(["" if isinstance(v, float) and not math.isfinite(v) else (f"{v:.6g}" if isinstance(v, float) else v) for v in r])


def _save(fig, out: Path, stem: str) -> None:
    fig.savefig(out / f"{stem}.png", dpi=110)
    fig.savefig(out / f"{stem}.svg")
    plt.close(fig)


def _fig11(ev: Evaluation, out: Path) -> None:
    f = ev.fig11
    rows = [r for r in f.insertions if math.isfinite(r.k0)]
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 10.0), sharex=False)
    ax = axes[0]
    if rows:
        r = rows[0]
        d = r.depth * 1e3
        ax.plot(d, r.measured * 1e3, ".", ms=2, color="0.6", label="measured")
        ax.plot(d, r.reference * 1e3, color="k", lw=1, label=f"reference ({ev.reference})")
        ax.plot(d, r.predicted * 1e3, color="tab:blue", label=f"predicted, k0 = {r.k0:.4g}, k1 = {r.k1:.3g}")
        ax.plot([r.observation[0] * 1e3], [r.observation[1] * 1e3], "o", color="tab:red", label="sampled data point")
        ax.set_title(f"{ev.dataset_name}: insertion {r.id}, sampled depth {f.sampled_depth * 1e3:g} mm", fontsize=9)
        keep = np.ones(f.joint_arc_from_tip.shape, bool) if f.joints_in_tissue is None else f.joints_in_tissue
        axes[1].plot(f.joint_arc_from_tip[keep][::-1] * 1e3, r.stiffness[keep][::-1], ".-", ms=3, color="tab:green")
        axes[1].set_title(f"the {int(keep.sum())} of {keep.size} joints ever in tissue (at the deepest insertion, "
                          f"d = {f.tissue_depth * 1e3:g} mm)", fontsize=8)
        axes[1].set_xlabel("joint distance from the tip (mm)")
        axes[1].set_ylabel("K + T (N·m/rad)")
        axes[2].plot(d, (r.predicted - r.reference) * 1e3, color="tab:purple")
    ax.set_ylabel("tip deflection (mm)")
    ax.legend(fontsize=7)
    axes[2].set_ylabel("error (mm)")
    axes[2].axhline(0, color="0.7", lw=0.8)
    d = f.depth * 1e3
    axes[3].plot(d, f.mean_error * 1e3, color="tab:orange", label="mean over insertions")
    axes[3].fill_between(d, (f.mean_error - f.std_error) * 1e3, (f.mean_error + f.std_error) * 1e3,
                         color="tab:orange", alpha=0.25, label="± standard deviation")
    axes[3].axhline(0, color="0.7", lw=0.8)
    axes[3].set_ylabel("error (mm)")
    axes[3].set_xlabel("insertion depth (mm)")
    axes[3].legend(fontsize=7)
    fig.tight_layout()
    _save(fig, out, "fig11")


def _fig3_virtual_sensor(ev: Evaluation, out: Path) -> bool:
    """Lehmann et al. Fig. 3: mean true (reference) and estimated tip deflection, and their difference, per load model."""
    c = ev.virtual_sensor_curves
    if c is None:
        return False
    d = c.depth * 1e3
    fig, (ax, ax_err) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(d, c.reference * 1e3, color="k", lw=1.5, label=f"δ, reference ({ev.reference})")
    for m, (est, ls) in enumerate(zip(c.estimates, ("--", "-.", "-")), start=1):
        ax.plot(d, est * 1e3, ls=ls, lw=1.0, color=f"C{m}", label=f"δ̂, model {m}")
        ax_err.plot(d, (c.reference - est) * 1e3, ls=ls, lw=1.0, color=f"C{m}", label=f"model {m}")
    ax.set_ylabel("tip deflection (mm)")
    ax.set_title(f"{ev.dataset_name}: virtual sensor, mean of {c.n} insertion{'s' if c.n > 1 else ''} "
                 "(Lehmann et al. Fig. 3)", fontsize=9)
    ax.legend(fontsize=7)
    ax_err.axhline(0, color="0.7", lw=0.8)
    ax_err.set_ylabel("δ − δ̂ (mm)")
    ax_err.set_xlabel("insertion depth (mm)")
    for a in (ax, ax_err):
        a.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, out, "fig3_virtual_sensor")
    return True


def _fig13(ev: Evaluation, out: Path) -> None:
    """Rossa et al. Fig. 13: each needle's reference and its prediction from its own frame at 40 mm."""
    f = ev.fig13
    if f is None or not f.rows:
        return
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for k, r in enumerate(f.rows[:4]):  # the paper shows two needles; up to four stay legible
        c = f"C{k}"
        ax.plot(r.depth * 1e3, r.reference * 1e3, color=c, lw=1.0, ls=":", label=f"needle {r.id}: reference")
        ax.plot(r.depth * 1e3, r.predicted * 1e3, color=c, lw=1.2, label=f"needle {r.id}: predicted")
        ax.plot([f.frame_depth * 1e3], [np.interp(f.frame_depth, r.depth, r.predicted) * 1e3], "o", color=c, ms=4)
    ax.axvline(f.frame_depth * 1e3, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("insertion depth (mm)")
    ax.set_ylabel("tip deflection (mm)")
    ax.set_title(f"{ev.dataset_name}: one frame at {f.frame_depth * 1e3:g} mm per needle, Q = {f.tip_load:g} N "
                 "(Rossa et al. Fig. 13)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, out, "fig13")


def _fig12(ev: Evaluation, out: Path) -> None:
    rows = ev.fig12.rows
    D = np.array([r.sampled_depth for r in rows]) * 1e3
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 8.0), sharex=True)
    for ax, key, label in zip(axes, ("max_error", "mean_error", "end_error"),
                              ("ε_v: average max error", "ε_d: average mean error", "error at the final depth")):
        m = np.array([getattr(r, key).mean for r in rows]) * 1e3
        s = np.array([getattr(r, key).std for r in rows]) * 1e3
        ax.errorbar(D, m, yerr=s, fmt="o-", ms=3, capsize=2, label="lumped model")
        if key == "max_error":  # the baselines from the same image (needlebend.experiments.baselines)
            ax.plot(D, [_mm(r.arc_max_error.mean) for r in rows], "s--", ms=3, color="tab:gray", label="circular arc")
            ax.plot(D, [_mm(r.power_max_error.mean) for r in rows], "^:", ms=3, color="tab:brown", label="power law")
            ax.legend(fontsize=7)
        for thr in ev.settings.thresholds:
            ax.axhline(thr * 1e3, color="0.6", lw=0.8, ls="--")
        ax.set_ylabel(f"{label} (mm)", fontsize=8)
    axes[-1].set_xlabel("depth of the sampled data point (mm)")
    axes[0].set_title(f"{ev.dataset_name}: error vs sampled depth (mean ± std over insertions)", fontsize=9)
    fig.tight_layout()
    _save(fig, out, "fig12")


_COMPARISON_LABELS = {"past_mean": "mean |e|, d <= D", "future_mean": "mean |e|, d > D", "end": "|e| at final depth",
                      "max": "max |e|"}


def _fig_comparison(ev: Evaluation, out: Path) -> None:
    rows = ev.comparison
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    w = 0.18
    x = np.arange(len(rows))
    for i, c in enumerate(COMPARISON_COLUMNS):
        ax.bar(x + (i - 1.5) * w, [_mm(getattr(r, c).mean) for r in rows], w,
               yerr=[_mm(getattr(r, c).std) if r.n > 1 else 0 for r in rows], label=_COMPARISON_LABELS[c], capsize=2)
    ax.set_xticks(x, [f"({r.method})" for r in rows])
    ax.set_ylabel("error (mm)")
    ax.set_title(f"{ev.dataset_name}: estimators side by side, D = {ev.settings.sampled_depth * 1e3:g} mm", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, out, "comparison")


# ---------------------------------------------------------------------- Markdown and HTML
def md_cell(value) -> str:
    """One Markdown table cell: ``|`` escaped (GFM tables split cells there), no line breaks."""
    return str(value).replace("|", "\\|").replace("\n", " ")


def md_code(text: str) -> str:
    """Inline code that survives any backticks in ``text``."""
    fence = "`" * (max((len(r) for r in re.findall("`+", text)), default=0) + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def md_table(header, rows) -> str:
    """A GFM table; every cell escaped with :func:`md_cell` (cells may hold Markdown made by the caller)."""
    n = len(header)
    for r in rows:
        if len(r) != n:
            raise ValueError(f"every table row must have {n} cells, the header's (got {len(r)})")
    out = ["| " + " | ".join(md_cell(h) for h in header) + " |", "|" + "---|" * n]
    out += ["| " + " | ".join(md_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _html(md: str, title: str) -> str:
    """The Markdown report as one HTML page (markdown-it-py, CommonMark with GFM tables; raw HTML off)."""
    body = MarkdownIt("commonmark", {"html": False}).enable("table").render(md)
    return ("<!doctype html>\n<html><head><meta charset='utf-8'>"
            f"<title>{html.escape(title)}</title>\n"
            "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}"
            "img{max-width:100%}pre{white-space:pre-wrap;overflow-wrap:anywhere;background:#f6f6f6;padding:0.5em}"
            "code{overflow-wrap:anywhere}</style></head>\n<body>\n" + body + "</body></html>\n")


def _settings(ev: Evaluation, command: str, dataset_path: str) -> dict:
    from .. import __version__

    fails = [{k: v for k, v in asdict(f).items() if v is not None} for f in ev.failures]
    return {"command": command, "dataset": dataset_path, "dataset_name": ev.dataset_name,
            "evaluation_settings": ev.settings_dict(), "tip_load_n": ev.tip_load, "tip_load_source": ev.tip_load_source,
            "tip_load_std_n": ev.tip_load_std if math.isfinite(ev.tip_load_std) else None, "reference": ev.reference,
            "failures": fails, "not_run": {k.protocol: k.reason for k in ev.skipped}, "needlebend_version": __version__}


def _rounded(obj):
    """Floats to 12 significant digits (0.30000000000000004 -> 0.3) for the JSON the report writes; NaN -> null."""
    if isinstance(obj, float):
        return float(f"{obj:.12g}") if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_rounded(v) for v in obj]
    return obj


def _stat_mm(s) -> list:
    return [_mm(s.mean), _mm(s.std)]


def _table2_rows(ev: Evaluation) -> list:
    t2 = ev.table2
    return [["k0 (N·m^(1-k1)/rad)", t2.k0.mean, t2.k0.std, t2.k0.n],
            ["k1", t2.k1.mean, t2.k1.std, t2.k1.n],
            ["max error (mm)", *_stat_mm(t2.max_error), t2.max_error.n],
            ["mean error (mm)", *_stat_mm(t2.mean_error), t2.mean_error.n],
            ["error at final depth (mm)", *_stat_mm(t2.end_error), t2.end_error.n]]


def _measurement_rows(ev: Evaluation) -> list:
    return [[r.column, r.source, r.expected, r.measured, _mm(r.median), _mm(r.p95), _mm(r.max), _mm(r.bias), _mm(r.rms)]
            for r in ev.measurement]


def _write_csvs(ev: Evaluation, out: Path) -> None:
    f11 = ev.fig11.insertions
    _write_csv(out / "fig11_insertions.csv", ["insertion", "k0", "k1", "max_error_mm", "mean_error_mm", "end_error_mm"],
               [[r.id, r.k0, r.k1, _mm(r.errors.max), _mm(r.errors.mean), _mm(r.errors.end)] for r in f11])
    _write_csv(out / "fig11_mean_error.csv", ["depth_mm", "mean_error_mm", "std_error_mm"],
               [[_mm(d), _mm(m), _mm(s)] for d, m, s in zip(ev.fig11.depth, ev.fig11.mean_error, ev.fig11.std_error)])
    _write_csv(out / "fig12.csv", ["sampled_depth_mm", "max_error_mm", "max_error_std_mm", "mean_error_mm", "mean_error_std_mm",
                                   "end_error_mm", "end_error_std_mm", "insertions", "arc_max_error_mm", "power_law_max_error_mm"],
               [[_mm(r.sampled_depth), *_stat_mm(r.max_error), *_stat_mm(r.mean_error), *_stat_mm(r.end_error), r.n,
                 _mm(r.arc_max_error.mean), _mm(r.power_max_error.mean)] for r in ev.fig12.rows])
    _write_csv(out / "table2.csv", ["quantity", "average", "deviation", "n"], _table2_rows(ev))
    _write_csv(out / "transfer.csv", ["insertion", "max_error_mm", "mean_error_mm", "end_error_mm"],
               [[r.id, _mm(r.errors.max), _mm(r.errors.mean), _mm(r.errors.end)] for r in ev.transfer.rows])
    _write_csv(out / "table1_virtual_sensor.csv", ["model", "depth_mm", "mae_mm", "mean_abs_deflection_mm", "standard_error_mm", "trials"],
               [[r.model, _mm(r.depth), _mm(r.mae), _mm(r.mean_abs_deflection), _mm(r.standard_error), r.n]
                for r in ev.virtual_sensor])
    _write_csv(out / "comparison.csv", ["method", "label", "insertions", "past_mean_error_mm", "past_std_mm", "future_mean_error_mm",
                                        "future_std_mm", "end_error_mm", "end_std_mm", "max_error_mm", "max_std_mm"],
               [[r.method, r.label, r.n, *(v for c in COMPARISON_COLUMNS for v in _stat_mm(getattr(r, c)))]
                for r in ev.comparison])
    _write_csv(out / "baselines.csv", ["method", "label", "insertions", "past_mean_error_mm", "past_std_mm",
                                       "future_mean_error_mm", "future_std_mm", "end_error_mm", "end_std_mm", "max_error_mm",
                                       "max_std_mm"],
               [[r.method, r.label, r.n, *(v for c in COMPARISON_COLUMNS for v in _stat_mm(getattr(r, c)))]
                for r in ev.baselines])
    _write_csv(out / "shapes.csv", ["method", "label", "shapes", "rms_mm", "rms_std_mm", "max_mm", "max_std_mm", "tip_mm",
                                    "tip_std_mm"],
               [[r.method, r.label, r.n, *_stat_mm(r.rms), *_stat_mm(r.max), *_stat_mm(r.tip)] for r in ev.shapes])
    _write_csv(out / "measurement.csv", ["column", "measured_from", "frames_expected", "frames_measured", "median_abs_error_mm",
                                         "p95_abs_error_mm", "max_abs_error_mm", "bias_mm", "rms_error_mm"], _measurement_rows(ev))


def _md_head(ev: Evaluation, command: str) -> list:
    st = ev.settings
    md = [f"# Evaluation report: {ev.dataset_name}", ""]
    md += [f"Tip load Q = {ev.tip_load:.4g} N ({ev.tip_load_source}"
           + (f", trial σ = {ev.tip_load_std:.3g} N" if math.isfinite(ev.tip_load_std) else "") + ")."
           f" Errors are against the **{ev.reference}** tip deflection. Lumped model: n = {st.n_links}, scheme {st.scheme!r}.",
           ""]
    if command:
        md += [f"Repeat with: {md_code(command)}", ""]
    if ev.measurement:
        md += ["## Measured deflections against the truth", "",
               "Over all insertions; *measured from* is the image column the values were tracked or segmented in "
               "(–: not from images in this dataset).", "",
               md_table(["column", "measured from", "frames", "measured", "median |e| (mm)", "p95 |e| (mm)", "max |e| (mm)",
                         "bias (mm)", "RMS (mm)"],
                        [[md_code(r[0]), md_code(r[1]) if r[1] else "–", r[2], r[3]] + [_fmt(v) for v in r[4:]]
                         for r in _measurement_rows(ev)]), ""]
    return md


def _not_run(ev: Evaluation, protocol: str) -> list:
    why = ev.skipped_reason(protocol)
    return [f"*Not run:* {why}.", ""] if why else []


def _cell(r, c) -> str:
    s = getattr(r, c)
    text = f"{_fmt(_mm(s.mean))} ± {_fmt(_mm(s.std))}" if r.n else "–"
    return f"**{text}**" if c in r.best else text


_SPLIT_HEADER = ["mean error d <= D (mm)", "mean error d > D (mm)", "error at final depth (mm)", "max error (mm)"]


def _md_in_tissue(f11) -> str:
    if f11.joints_in_tissue is None:
        return ""
    return (f" The K + T panel shows the {int(f11.joints_in_tissue.sum())} of {f11.joints_in_tissue.size} joints "
            f"ever in tissue, those in at the deepest insertion d = {f11.tissue_depth * 1e3:g} mm; the others "
            "carry only K.")


def _md_fig11_12(ev: Evaluation) -> list:
    f11, f12 = ev.fig11, ev.fig12
    md = ["## Fig. 11 — one image at the sampled depth", "",
          f"Sampled depth D = {f11.sampled_depth * 1e3:g} mm; (k0, k1) by the paper's pattern search.{_md_in_tissue(f11)}",
          "", "![fig11](fig11.png)", "",
          md_table(["insertion", "k0", "k1", "max error (mm)", "mean error (mm)", "error at final depth (mm)"],
                   [[r.id, _fmt(r.k0, 4), _fmt(r.k1, 4), _fmt(_mm(r.errors.max)), _fmt(_mm(r.errors.mean)),
                     _fmt(_mm(r.errors.end))] for r in f11.insertions]), ""]
    md += ["## Baselines — the same image, simpler estimators", "",
           f"Every insertion from its one image at D = {f11.sampled_depth * 1e3:g} mm: the lumped model (as Fig. 11), "
           "a circular arc through the entry and the tip, and a power law whose exponent comes from the other insertions "
           "(`needlebend.experiments.baselines`). **Bold**: the best in the column.", "",
           md_table(["method", "n", *_SPLIT_HEADER],
                    [[r.label, r.n, *(_cell(r, c) for c in COMPARISON_COLUMNS)] for r in ev.baselines]), ""]
    md += ["## Fig. 12 — error versus the depth of the sampled data point", ""]
    if ev.skipped_reason("fig12"):
        return md + _not_run(ev, "fig12")
    md += ["![fig12](fig12.png)", "",
           md_table(["D (mm)", "ε_v (mm)", "σ", "ε_d (mm)", "σ", "error at final depth (mm)", "σ", "n", "ε_v arc (mm)",
                     "ε_v power law (mm)"],
                    [[_fmt(_mm(r.sampled_depth), 1), *(_fmt(v) for v in (*_stat_mm(r.max_error), *_stat_mm(r.mean_error),
                                                                         *_stat_mm(r.end_error))), r.n,
                      _fmt(_mm(r.arc_max_error.mean)), _fmt(_mm(r.power_max_error.mean))] for r in f12.rows]),
           "", "Smallest sampled depth from which on the error stays below the threshold:", "",
           md_table(["criterion", "depth (mm)", "fraction of final depth"],
                    [[t.label, _fmt(_mm(t.depth), 1),
                      _fmt(100 * t.fraction_of_final, 0) + " %" if math.isfinite(t.fraction_of_final) else "–"]
                     for t in f12.thresholds]), ""]
    return md


def _md_table2_transfer(ev: Evaluation) -> list:
    t2, tr = ev.table2, ev.transfer
    md = [f"## Table II — identified parameters and errors (sampled depths >= {t2.min_sampled_depth * 1e3:g} mm)", ""]
    if ev.skipped_reason("table2"):
        md += _not_run(ev, "table2")
    else:
        md += [md_table(["quantity", "average", "deviation", "n"],
                        [[a, _fmt(b, 4), _fmt(c, 4), d] for a, b, c, d in _table2_rows(ev)]), "",
               "k0 is in N·m^(1−k1)/rad for the lumped model's n and scheme (its value is tied to n; see docs/method.md §6).", ""]
    md += [f"## §VII — calibrate on insertion {tr.calibrated_on}, predict the next ones", ""]
    if ev.skipped_reason("transfer"):
        return md + _not_run(ev, "transfer")
    return md + [f"Least squares on every measured frame of insertion {tr.calibrated_on}: k0 = {_fmt(tr.k0, 4)}, "
                 f"k1 = {_fmt(tr.k1, 4)}.", "",
                 md_table(["insertion", "max error (mm)", "mean error (mm)", "error at final depth (mm)"],
                          [[r.id, _fmt(_mm(r.errors.max)), _fmt(_mm(r.errors.mean)), _fmt(_mm(r.errors.end))]
                           for r in tr.rows]), ""]


def _md_fig13(ev: Evaluation) -> list:
    f = ev.fig13
    md = ["## Fig. 13 — §VII as the paper ran it", ""]
    if f is None:
        return md + ["Not run: the insertions' final depth is not past the 40 mm frame.", ""]
    md += [f"Each needle from its own frame at {f.frame_depth * 1e3:g} mm (in vivo, the first point visible in the "
           f"prostate) with Q = {f.tip_load:g} N, the biological tissue's tip load of Rossa et al. Table I, whatever "
           "this dataset's own Q; the prediction covers that same needle's deeper insertion. The section above is "
           "today's variant: it runs what the paper proposes but did not test — calibrate once on the first needle "
           "(every frame, the dataset's Q) and predict later needles with no image of their own. The paper's "
           "protocol answers \"how far does one early image carry this needle\"; the variant answers \"does one "
           "needle's fit carry over to the next\".", ""]
    if f.rows:
        md += ["![fig13](fig13.png)", "",
               md_table(["needle", "k0", "k1", "max error (mm)", "mean error (mm)", "error at final depth (mm)"],
                        [[r.id, _fmt(r.k0, 4), _fmt(r.k1, 4), _fmt(_mm(r.errors.max)), _fmt(_mm(r.errors.mean)),
                          _fmt(_mm(r.errors.end))] for r in f.rows]), "",
               f"Mean ± σ over {f.max_error.n} needles: max error {_fmt(_mm(f.max_error.mean))} ± "
               f"{_fmt(_mm(f.max_error.std))} mm, mean error {_fmt(_mm(f.mean_error.mean))} ± "
               f"{_fmt(_mm(f.mean_error.std))} mm (the paper: below 0.3 mm for its two needles).", ""]
    return md


def _md_shapes(ev: Evaluation) -> list:
    md = ["## Shapes — predicted against measured needle shapes", ""]
    if not ev.shapes:
        return md + _not_run(ev, "shapes")
    plane = (f" The measured points lie {ev.shape_out_of_plane_rms * 1e3:.3f} mm RMS from their bending plane."
             if math.isfinite(ev.shape_out_of_plane_rms) and ev.shape_out_of_plane_rms > 0 else "")
    return md + [f"Per measured shape: RMS and largest lateral distance at the measured points, and the error at the "
                 f"deepest point; each estimator from the one image at D = {ev.settings.sampled_depth * 1e3:g} mm, "
                 f"or fitted to every point of the measured shape nearest D (mean ± σ over the shapes).{plane}", "",
                 md_table(["method", "shapes", "RMS (mm)", "max (mm)", "tip (mm)"],
                          [[r.label, r.n, *(f"{_fmt(_mm(s.mean))} ± {_fmt(_mm(s.std))}" if r.n else "–"
                                            for s in (r.rms, r.max, r.tip))] for r in ev.shapes]), ""]


def _md_others(ev: Evaluation) -> list:
    md = ["## Lehmann et al. Table I — virtual sensor", ""]
    if ev.virtual_sensor:
        md += [md_table(["model", "depth (mm)", "MAE (mm)", "|δ̄| (mm)", "σ/√n (mm)", "n"],
                        [[r.model, _fmt(_mm(r.depth), 0), _fmt(_mm(r.mae)), _fmt(_mm(r.mean_abs_deflection)),
                          _fmt(_mm(r.standard_error)), r.n] for r in ev.virtual_sensor]), ""]
    if ev.virtual_sensor_curves is not None:
        md += ["Mean over the insertions of the reference and of each load model's estimate against depth, "
               "and the difference δ − δ̂ (as Lehmann et al. Fig. 3):", "",
               "![Lehmann et al. Fig. 3: virtual sensor](fig3_virtual_sensor.png)", ""]
    else:
        md += _not_run(ev, "virtual_sensor")
    md += [f"## Side by side (insertions 2…n, D = {ev.settings.sampled_depth * 1e3:g} mm)", ""]
    if ev.skipped_reason("comparison"):
        md += _not_run(ev, "comparison")
    else:
        md += ["**Bold**: the best in the column.", "", "![comparison](comparison.png)", "",
               md_table(["", "method", "n", *_SPLIT_HEADER],
                        [[f"({r.method})", r.label, r.n, *(_cell(r, c) for c in COMPARISON_COLUMNS)]
                         for r in ev.comparison]), ""]
    if ev.failures:
        md += ["## Failed identifications", ""]
        for proto in dict.fromkeys(f.protocol for f in ev.failures):
            got = ev.failures_of(proto)
            first = got[0]
            where = f" at D = {first.sampled_depth * 1e3:g} mm" if first.sampled_depth is not None else ""
            how = f", method ({first.method})" if first.method else ""
            md += [f"- {proto}: {len(got)} — e.g. insertion {first.insertion}{where}{how}: {first.reason}"]
        md += [""]
    return md


def write_report(ev: Evaluation, out, *, force: bool = False, command: str = "", dataset_path: str = "") -> Path:
    """Write the report folder (module docstring).

    Parameters
    ----------
    ev : Evaluation
    out : path
        Folder; must not exist or be empty unless ``force`` (then only the
        report's own files are replaced).
    force : bool
    command : str
        The command line to record.
    dataset_path : str
        Recorded in the settings.

    Returns
    -------
    Path
    """
    out = check_output_folder("out", out, force=force)
    settings = _settings(ev, command, dataset_path)
    settings_text = json.dumps(_rounded(settings), indent=2, default=float)
    (out / "settings.json").write_text(settings_text + "\n", encoding="utf-8")
    _fig11(ev, out)
    _fig12(ev, out)
    _fig_comparison(ev, out)
    _fig3_virtual_sensor(ev, out)
    _fig13(ev, out)
    _write_csvs(ev, out)
    md = _md_head(ev, command) + _md_fig11_12(ev) + _md_table2_transfer(ev) + _md_fig13(ev) + _md_shapes(ev) + _md_others(ev)
    md += ["## Settings", "", "```json", settings_text, "```", ""]
    text = "\n".join(md)
    (out / "report.md").write_text(text, encoding="utf-8")
    (out / "report.html").write_text(_html(text, ev.dataset_name), encoding="utf-8")
    return out


def plot_chain(result, path, title: str = "") -> Path:
    """Figure of :func:`needlebend.experiments.chain.image_chain`: the frame at the sampled depth, the paths, the error.

    Parameters
    ----------
    result : ChainResult
    path : str or Path
        .png, .svg or .pdf.
    title : str

    Returns
    -------
    Path
    """
    r = result
    d = r.depth * 1e3
    fig = plt.figure(figsize=(10.0, 5.2), dpi=110, layout="constrained")
    gs = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.9), height_ratios=(2.2, 1.0))
    ax_f = fig.add_subplot(gs[:, 0])
    rows, cols = r.frame.shape
    sx, sy = r.frame_spacing
    ox, oy = r.frame_origin
    extent = (ox * 1e3 - 0.5 * sx * 1e3, (ox + (cols - 0.5) * sx) * 1e3, (oy + (rows - 0.5) * sy) * 1e3, oy * 1e3 - 0.5 * sy * 1e3)
    ax_f.imshow(r.frame, cmap="gray", extent=extent, vmin=0, vmax=255)
    ax_f.plot([r.frame_truth[0] * 1e3], [r.frame_truth[1] * 1e3], "x", color="tab:green", ms=9, mew=2, label="true centre")
    if np.isfinite(r.frame_tracked[0]):
        ax_f.plot([r.frame_tracked[0] * 1e3], [r.frame_tracked[1] * 1e3], "+", color="tab:red", ms=11, mew=1.5, label="tracked")
    ax_f.axvline(0.0, color="tab:orange", lw=0.8, ls=":", label="unbent axis")
    ax_f.set_xlabel("lateral y (mm)")
    ax_f.set_ylabel("z (mm)")
    ax_f.set_title(f"transverse frame at {r.observation[0] * 1e3:g} mm", fontsize=9)
    ax_f.legend(fontsize=7, loc="lower right")
    ax = fig.add_subplot(gs[0, 1])
    res = r.identification
    if getattr(res, "family_k1", None) is not None:
        lo, hi = res.tip_path_band(np.clip(r.depth, 0.0, None))
        ax.fill_between(d, lo * 1e3, hi * 1e3, color="tab:blue", alpha=0.12, label="every (k0, k1) that fits the one frame")
    ax.plot(d, r.truth * 1e3, color="k", lw=1.2, label="truth (simulator)")
    ax.plot(d, r.tracked * 1e3, ".", ms=3, color="0.55", label="tracked in the frames")
    ax.plot(d, r.predicted * 1e3, color="tab:blue", label=f"predicted: k0 = {res.k0:.4g}, k1 = {res.k1:.3g}")
    ax.plot([r.observation[0] * 1e3], [r.observation[1] * 1e3], "o", color="tab:red", ms=7, label="frame used")
    ax.set_ylabel("tip deflection (mm)")
    ax.set_xlim(0, d.max())
    top = np.nanmax(np.abs(np.concatenate([r.truth, r.predicted]))) * 1e3
    ax.set_ylim(-0.1 * top, 1.6 * top)  # the band may run far above: its top is cut
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title or f"insertion {r.insertion}: Q = {r.tip_load:.4g} N", fontsize=9)
    ax_e = fig.add_subplot(gs[1, 1], sharex=ax)
    ax_e.plot(d, r.error * 1e3, color="tab:purple", label="predicted − truth")
    ax_e.plot(d, (r.tracked - r.truth) * 1e3, ".", ms=2, color="0.55", label="tracked − truth")
    ax_e.axhline(0.0, color="0.7", lw=0.8)
    ax_e.set_xlabel("insertion depth (mm)")
    ax_e.set_ylabel("error (mm)")
    ax_e.grid(alpha=0.3)
    ax_e.legend(fontsize=7, loc="upper left")
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out
