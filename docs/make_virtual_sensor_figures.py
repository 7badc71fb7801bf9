"""Figures, example data and tables of docs/virtual_sensor.md.

Writes
  docs/img/virtual_sensor_signs.png      sign convention of the three load models
  docs/img/virtual_sensor_synthetic.png  estimates against the truth on synthetic insertions
  docs/data/ft_uniform.csv               a synthetic force/torque recording (CLI examples)
  docs/data/axial_1.csv … axial_3.csv    synthetic axial-force trials (CLI examples)
and prints the Markdown tables quoted in the document (Lehmann et al. Table I form,
and the point-load substitution gap).

Run from the repository root:  MPLBACKEND=Agg .venv/bin/python docs/make_virtual_sensor_figures.py
Everything is seeded; a rerun reproduces the files and numbers.
"""

from __future__ import annotations

from pathlib import Path

from needlebend.plotting import plt  # noqa: E402  selects the Agg backend
import numpy as np  # noqa: E402
from matplotlib.patches import FancyArrowPatch, Rectangle  # noqa: E402

from needlebend.experiments.metrics import table_one  # noqa: E402
from needlebend.sensing.recordings import remove_tare, smooth, write_csv  # noqa: E402
from needlebend.sensing.synthetic import (  # noqa: E402
    PAPER_NEEDLE,
    synthetic_axial_recording,
    synthetic_recording,
)
from needlebend.sensing.virtual_sensor import LOAD_SHAPES, MODELS, estimate_tip_deflection  # noqa: E402

DOCS = Path(__file__).resolve().parent
IMG = DOCS / "img"
DATA = DOCS / "data"
L = PAPER_NEEDLE.length
EI = PAPER_NEEDLE.flexural_rigidity
DISTS = ("uniform", "triangular", "two-triangular", "parabolic")
SMOOTH = 101  # samples at 1 kHz
TRIALS = 3


# ---------------------------------------------------------------------- sign convention
def _arrow(ax, x0, y0, x1, y1, color, lw=1.2, ms=8):
    ax.add_patch(FancyArrowPatch((x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=ms, color=color, lw=lw))


def _density(shape, u):
    """Density over the inserted part, u ∈ [0, 1] from the entry to the tip, peak 1."""
    return {"triangular-entry": 1 - u, "triangular-tip": u, "uniform": np.ones_like(u)}[shape]


def sign_figure(path):
    c, s = 30.0, 110.0  # mm, drawing units
    e = L * 1e3 - s
    tip = L * 1e3
    fig, axes = plt.subplots(3, 1, figsize=(8.6, 7.6))
    for ax, (num, model) in zip(axes, MODELS.items()):
        z = np.linspace(0, tip, 200)

        def bend(x):
            return 14.0 * (np.asarray(x) / tip) ** 2  # exaggerated bending toward +y

        ax.add_patch(Rectangle((e, -14), 40 + s, 46, color="#f3e1c8", zorder=0))
        ax.text(tip + 36, -12, "tissue", fontsize=8, color="#8a6d3b", ha="right")
        ax.plot(z, 0 * z, color="0.75", lw=1, ls="--")
        ax.plot(z, bend(z), color="k", lw=2.2)
        ax.add_patch(Rectangle((-6, -8), 6, 16, hatch="////", fill=False, lw=0.8))
        ax.plot([-c], [0], "s", color="C0", ms=7)
        ax.plot([-c, 0], [0, 0], color="C0", lw=1)
        ax.text(-c, 4, "A", ha="center", color="C0", fontsize=9)
        # F_R > 0 points against the bending (−y); M_R > 0 is the moment such a
        # load has about A: clockwise in this view
        _arrow(ax, -c - 9, 3, -c - 9, -13, "C0")
        ax.text(-c - 12, -12, "F_R > 0", ha="right", color="C0", fontsize=8)
        ax.add_patch(FancyArrowPatch((-c - 3, 10), (-c + 9, 2), connectionstyle="arc3,rad=-0.5",
                                     arrowstyle="-|>", mutation_scale=8, color="C0", lw=1.1))
        ax.text(-c - 4, 12, "M_R > 0", color="C0", fontsize=8, ha="right")
        # tissue loads: F_1 along −y (against), F_2 along +y (along the bending)
        u = np.linspace(0.04, 0.96, 12)
        zz = e + u * s
        if model.shape_1 in ("triangular-entry", "uniform"):
            for x, hh in zip(zz, 9 * _density(model.shape_1, u)):
                if hh > 0.3:
                    _arrow(ax, x, bend(x) + hh + 1.5, x, bend(x) + 1.5, "C3", lw=0.7, ms=5)
        l1 = e + model.centroid_1 * s
        _arrow(ax, l1, bend(l1) + 18, l1, bend(l1) + 2, "C3", lw=2.2, ms=11)
        ax.text(l1 + 2, bend(l1) + 15, f"F_1 at l_1 = l_out + {model.centroid_1:.3g}·l_in", color="C3", fontsize=8)
        if model.shape_2 == "triangular-tip":
            for x, hh in zip(zz, 9 * _density(model.shape_2, u)):
                if hh > 0.3:
                    _arrow(ax, x, bend(x) - hh - 1.5, x, bend(x) - 1.5, "C2", lw=0.7, ms=5)
            l2 = e + model.centroid_2 * s
            label = "F_2 at l_2 = l_out + 0.667·l_in"
        else:
            l2 = tip
            label = "F_2 at the tip, l_2 = L"
        _arrow(ax, l2, bend(l2) - 13, l2, bend(l2) - 2, "C2", lw=2.2, ms=11)
        ax.text(l2 - 3, -12.5, label, color="C2", fontsize=8, ha="right")
        # deflection and lengths
        _arrow(ax, tip + 9, 0, tip + 9, 14.0, "k", lw=1.0, ms=7)
        ax.text(tip + 11, 5, "δ > 0", fontsize=8)
        for x0, x1, lab, col in ((-c, 0, "c", "C0"), (0, e, "l_out", "k"), (e, tip, "l_in", "k")):
            ax.annotate("", (x0, -19), (x1, -19), arrowprops={"arrowstyle": "<->", "lw": 0.7, "color": col})
            ax.text((x0 + x1) / 2, -18, lab, ha="center", fontsize=8, color=col)
        ax.set_title(f"model {num}: {model.name}", fontsize=9, loc="left")
        ax.set_xlim(-c - 45, tip + 40)
        ax.set_ylim(-22, 34)
        ax.set_aspect("equal")
        ax.axis("off")
    fig.text(0.02, 0.01, "+y (up) is the direction of bending; z runs from the base (clamp, z = 0) to the tip.  "
             "F_R = F_1 − F_2,  M_R = F_1(l_1 + c) − F_2(l_2 + c)  (Lehmann et al. eqs. 1–2).", fontsize=8)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)


# ---------------------------------------------------------------------- synthetic evaluation
def trials(distribution):
    """Three insertions at 20 mm/s, 1 kHz, with trial-to-trial variation and sensor noise."""
    rng = np.random.default_rng(100 + DISTS.index(distribution))
    out = []
    for k in range(TRIALS):
        out.append(
            synthetic_recording(
                distribution=distribution,
                tip_load=0.5 * (1 + 0.1 * rng.standard_normal()),
                final_deflection=0.02 * (1 + 0.1 * rng.standard_normal()),
                force_noise=0.005,
                moment_noise=5e-4,
                force_bias=0.02 * rng.standard_normal(),
                moment_bias=0.002 * rng.standard_normal(),
                seed=1000 * DISTS.index(distribution) + k,
            )
        )
    return out


def estimate(rec, model, exact):
    r, _ = remove_tare(rec.as_recording())
    r = smooth(r, SMOOTH, 2)
    return estimate_tip_deflection(
        r.force, r.moment, r.depth, model=model, needle_length=L, flexural_rigidity=EI, exact_loads=exact
    ).tip_deflection


def table_markdown():
    data = {d: trials(d) for d in DISTS}
    est = {
        (d, m, ex): [estimate(r, m, ex) * 1e3 for r in data[d]]
        for d in DISTS for m in MODELS for ex in (False, True)
    }
    lines = []
    head = "| model | deflection | depth | " + " | ".join(f"{d}: MAE | \\|δ̄\\| | σ/√n" for d in DISTS) + " |"
    lines.append(head)
    lines.append("|" + "---|" * (3 + 3 * len(DISTS)))
    for depth in (60.0, 120.0):
        for m in MODELS:
            for ex in (False, True):
                cells = []
                for d in DISTS:
                    row = table_one(
                        est[(d, m, ex)],
                        [r.true_deflection * 1e3 for r in data[d]],
                        [r.depth * 1e3 for r in data[d]],
                        depth,
                    )
                    cells.append(f"{row.mae:.2f} | {row.mean_abs_deflection:.2f} | {row.standard_error:.2f}")
                lines.append(f"| {m} | {'exact' if ex else 'point'} | {depth:.0f} mm | " + " | ".join(cells) + " |")
    return "\n".join(lines), data, est


def gap_markdown(data):
    """How far the paper's point loads are from the distributed loads' own deflection."""
    lines = ["| model | l_in | per N of F_1 | per N of F_2 | on the `uniform`, `triangular`, `two-triangular` insertions (trial 1) |",
             "|---|---|---|---|---|"]
    for m, model in MODELS.items():
        w1, b1 = LOAD_SHAPES[model.shape_1]
        w2, b2 = LOAD_SHAPES[model.shape_2]
        k1, k2 = b1 - w1**3, b2 - w2**3
        for s_mm in (60, 120):
            s = s_mm / 1e3
            per1 = k1 * s**3 / (6 * EI) * 1e3
            per2 = k2 * s**3 / (6 * EI) * 1e3
            cells = []
            for d in ("uniform", "triangular", "two-triangular"):
                r = data[d][0]
                i = int(np.flatnonzero(r.depth * 1e3 >= s_mm - 1e-9)[0])
                p = estimate_tip_deflection(r.true_force[i], r.true_moment[i], r.depth[i], model=m,
                                            needle_length=L, flexural_rigidity=EI)
                x = estimate_tip_deflection(r.true_force[i], r.true_moment[i], r.depth[i], model=m,
                                            needle_length=L, flexural_rigidity=EI, exact_loads=True)
                gap = float(p.tip_deflection - x.tip_deflection) * 1e3
                cells.append(f"{gap:+.2f} mm ({gap / (r.true_deflection[i] * 1e3) * 100:+.0f} %)")
            lines.append(f"| {m} | {s_mm} mm | {per1:.3f} mm | {per2:.3f} mm | " + ", ".join(cells) + " |")
    return "\n".join(lines)


def synthetic_figure(path, data, est):
    fig, axes = plt.subplots(2, len(DISTS), figsize=(12, 5.6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for j, d in enumerate(DISTS):
        r = data[d][0]
        depth = r.depth * 1e3
        truth = r.true_deflection * 1e3
        axes[0, j].plot(depth, truth, color="k", lw=2.2, label="truth")
        for m in MODELS:
            for ex, ls in ((False, "--"), (True, "-")):
                y = est[(d, m, ex)][0]
                axes[0, j].plot(depth, y, ls=ls, lw=0.9, color=f"C{m - 1}", label=f"model {m} {'exact' if ex else 'point'}")
                axes[1, j].plot(depth, truth - y, ls=ls, lw=0.9, color=f"C{m - 1}")
        axes[0, j].set_title(f"tissue load: {d}", fontsize=9)
        axes[1, j].axhline(0, color="0.6", lw=0.5)
        axes[1, j].set_xlabel("insertion depth [mm]")
        axes[1, j].set_ylim(-2, 2)
    axes[0, 0].set_ylabel("tip deflection [mm]")
    axes[1, 0].set_ylabel("δ − δ̂ [mm]")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def example_data():
    DATA.mkdir(parents=True, exist_ok=True)
    r = synthetic_recording(distribution="uniform", rate=200.0, force_bias=0.015, moment_bias=0.001, seed=7)
    r.to_csv(DATA / "ft_uniform.csv")
    for k, (p, b) in enumerate([(1.14, 10.0), (1.09, 10.6), (1.21, 9.6)], start=1):
        a = synthetic_axial_recording(axial_force=p, friction_per_length=b, rate=100.0, noise=0.01, bias=0.02, seed=k)
        write_csv(DATA / f"axial_{k}.csv", {"time_s": a.time, "depth_mm": a.depth * 1e3, "axial_force_n": a.force},
                  fmt="%.6g")


def main():
    IMG.mkdir(parents=True, exist_ok=True)
    sign_figure(IMG / "virtual_sensor_signs.png")
    table, data, est = table_markdown()
    synthetic_figure(IMG / "virtual_sensor_synthetic.png", data, est)
    example_data()
    print("## Table I form (mm)\n")
    print(table)
    print("\n## point-load substitution gap: δ_point − δ_exact\n")
    print(gap_markdown(data))


if __name__ == "__main__":
    main()
