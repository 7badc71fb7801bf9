"""Regenerate the figures and tables quoted in README.md and docs/method.md.

Run: ``.venv/bin/python docs/make_figures.py`` (writes docs/img/*.png and
prints the convergence table in Markdown).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from needlebend.plotting import plt  # selects the Agg backend
import numpy as np

import needlebend as nb
from needlebend.model import elastica
from needlebend.plotting import plot_free_space_vs_mass, plot_identification, plot_tissue_parameters

IMG = Path(__file__).parent / "img"
NEEDLE = nb.PAPER_NEEDLE  # the paper's 18 G needle, L = 200 mm
EI = NEEDLE.flexural_rigidity
Q = 1.47


def convergence():
    """Relative tip-deflection error against n for both schemes, three cases."""
    ns = np.array([10, 25, 50, 100, 200, 400])
    p_dead = 1.0 * EI / NEEDLE.length**2  # PL²/EI = 1
    dead_exact = elastica.dead_load_cantilever(p_dead, NEEDLE.length, EI)[0]
    follower_exact = elastica.follower_load_cantilever(Q, 0.14, EI)[0]
    # with tissue: keep ℓ·k0 fixed so that every n discretises the same beam, B(s) = EI + ℓk0 s^k1
    lk0, k1 = 4e-3 * 1500.0, 1.5
    tissue_exact = elastica.follower_load_cantilever(Q, 0.14, lambda s: EI + lk0 * s**k1)[0]
    rows = {}
    for scheme in ("paper", "hencky"):
        errs = []
        for n in ns:
            m = nb.LumpedModel(NEEDLE, int(n), scheme)
            errs.append(
                (
                    m.free_space_deflection(p_dead).tip_deflection / dead_exact - 1,
                    m.tip_deflection(0.14, Q, 0.0, 1.0) / follower_exact - 1,
                    m.tip_deflection(0.14, Q, lk0 / m.link_length, k1) / tissue_exact - 1,
                )
            )
        rows[scheme] = np.array(errs)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    labels = ("free space, PL²/EI = 1", "in tissue, k0 = 0, d = 140 mm", "in tissue, ℓ·k0 fixed, d = 140 mm")
    for scheme, style in (("paper", "-o"), ("hencky", "-s")):
        for j, label in enumerate(labels):
            ax.loglog(ns, np.abs(rows[scheme][:, j]), style, color=f"C{j}", ms=4, alpha=0.9,
                      label=f"{scheme}: {label}")
    ax.loglog(ns, 1.5 / ns, "k:", lw=1, label="1/n, 1/n² slopes")
    ax.loglog(ns, 0.5 / ns**2, "k:", lw=1)
    ax.set_xlabel("number of links n")
    ax.set_ylabel("|relative error of tip deflection|")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(IMG / "convergence.png")
    plt.close(fig)
    print("| n | " + " | ".join(f"{s}: {c}" for s in ("paper", "hencky") for c in ("free", "k0=0", "tissue")) + " |")
    print("|---" * 7 + "|")
    for i, n in enumerate(ns):
        cells = [f"{rows[s][i, j] * 100:+.4f} %" for s in ("paper", "hencky") for j in range(3)]
        print(f"| {n} | " + " | ".join(cells) + " |")


def continuity():
    """Tip deflection against depth around a few joints: the paper's staircase vs ours."""
    m = nb.LumpedModel(NEEDLE, 50, "paper")
    ell = m.link_length
    depths = np.linspace(0.1 - 2 * ell, 0.1 + 2 * ell, 400)
    stair = m.tip_deflection(np.floor(depths / ell + 1e-9) * ell, Q, 1500.0, 1.5)
    fig, ax = plt.subplots(figsize=(6.4, 3.2), dpi=120)
    ax.plot(depths * 1e3, stair * 1e3, color="0.5", label="Rossa et al.: joints enter one by one (staircase)")
    for scheme, ls in (("paper", "-"), ("hencky", "--")):
        mm = nb.LumpedModel(NEEDLE, 50, scheme)
        ax.plot(depths * 1e3, mm.tip_deflection(depths, Q, 1500.0, 1.5) * 1e3, ls, label=f"needlebend, scheme {scheme}")
    ax.set_xlabel("insertion depth (mm)")
    ax.set_ylabel("tip deflection (mm)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(IMG / "continuity.png")
    plt.close(fig)


def demo_figure():
    ex = json.loads(resources.files("needlebend").joinpath("data/demo.json").read_text())
    model = nb.LumpedModel(NEEDLE, ex["n_links"], ex["scheme"])
    obs = [(ex["observation"]["depth_mm"] / 1e3, ex["observation"]["tip_deflection_mm"] / 1e3)]
    paper_like = nb.identify(model, ex["tip_load_n"], obs)
    with_k1 = nb.identify(model, ex["tip_load_n"], obs, k1=ex["k1_from_earlier_insertion"])
    ref = ex["reference_path"]
    plot_identification(
        paper_like, IMG / "demo.png", np.arange(0, 141, 10.0),
        reference=(np.array(ref["depths_mm"]), np.array(ref["tip_deflection_mm"])), with_k1=with_k1,
    )


def paper_figures():
    """Rossa et al. Fig. 3 (free space vs hung mass, against the elastica) and Fig. 5 (k0, k1 on the tip path)."""
    fs = plot_free_space_vs_mass(IMG / "free_space_mass.png")
    for scheme, v in fs.lumped.items():
        rel = np.abs(v[1:] / fs.elastica[1:] - 1).max()
        print(f"free space, {fs.n_links} links, scheme {scheme}: max |relative error| vs elastica {rel * 100:.3g} %")
    plot_tissue_parameters(IMG / "tissue_parameters.png")


if __name__ == "__main__":
    IMG.mkdir(exist_ok=True)
    paper_figures()
    convergence()
    continuity()
    demo_figure()
