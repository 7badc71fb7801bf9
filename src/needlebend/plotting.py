"""Figures (matplotlib, Agg backend): kept at the edge, out of the numerics.

This module is the one place that selects matplotlib's backend: figures are
written to files, never shown. Other modules that draw take ``plt`` from here
(``from needlebend.plotting import plt``). Importing it loads matplotlib, so only
the commands that draw import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.constants import g as STANDARD_GRAVITY  # noqa: E402

from .model import elastica  # noqa: E402
from .model.lumped import LumpedModel  # noqa: E402
from .model.needle import PAPER_NEEDLE, Needle  # noqa: E402

if TYPE_CHECKING:
    from .model.identification import Identification
    from .sensing.recordings import ForceTorqueRecording
    from .sensing.virtual_sensor import VirtualSensorResult

__all__ = ["plt", "plot_identification", "plot_tip_load", "plot_virtual_sensor", "plot_free_space_vs_mass",
           "plot_tissue_parameters", "FreeSpaceFigure", "TissueParameterFigure"]


def plot_identification(
    result: Identification,
    path: str | Path,
    depths_mm,
    reference: tuple[np.ndarray, np.ndarray] | None = None,
    with_k1: Identification | None = None,
    deflection_sd: float | None = None,
    coverage: float = 0.95,
) -> Path:
    """Predicted tip path against depth with the observations (and the band).

    Parameters
    ----------
    result : Identification
        Its path is drawn; with a one-observation family, also the band.
    path : str or Path
        Output file (.png, .svg or .pdf).
    depths_mm : array_like
        Depths of the drawn path, mm.
    reference : (depths_mm, deflection_mm), optional
        A reference (measured or true) path to draw for comparison.
    with_k1 : Identification, optional
        A second identification (e.g. with k1 known) to draw beside it.
    deflection_sd : float, optional
        SD of the observed deflections, m: draws the ``coverage`` interval of
        the path it implies (:meth:`Identification.tip_path_interval`).
    coverage : float
        In (0, 1).
    """
    depths_mm = np.asarray(depths_mm, dtype=float)
    fine = np.linspace(0.0, depths_mm.max(), 281)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    if result.family_k1 is not None:
        lo, hi = result.tip_path_band(fine / 1e3)
        ax.fill_between(fine, lo * 1e3, hi * 1e3, color="tab:blue", alpha=0.15,
                        label=f"all (k0, k1) that fit, k1 ∈ [{result.family_k1[0]:g}, {result.family_k1[-1]:g}]")
    if deflection_sd is not None:
        lo, hi = result.tip_path_interval(fine / 1e3, deflection_sd, coverage)
        ax.fill_between(fine, lo * 1e3, hi * 1e3, color="tab:green", alpha=0.2,
                        label=f"{100 * coverage:g} % interval, deflection SD {deflection_sd * 1e3:g} mm")
    ax.plot(fine, result.tip_path(fine / 1e3) * 1e3, color="tab:blue",
            label=f"{result.method}: k0 = {result.k0:.4g}, k1 = {result.k1:.3g}")
    if with_k1 is not None:
        ax.plot(fine, with_k1.tip_path(fine / 1e3) * 1e3, color="tab:orange", ls="--",
                label=f"{with_k1.method}, k1 = {with_k1.k1:g} given: k0 = {with_k1.k0:.4g}")
    if reference is not None:
        ax.plot(reference[0], reference[1], "k:", lw=1.5, label="reference path")
    obs = result.observations
    ax.plot(obs[:, 0] * 1e3, obs[:, 1] * 1e3, "o", color="tab:red", ms=7, label="observed")
    ax.set_xlabel("insertion depth [mm]")
    ax.set_ylabel("tip deflection [mm]")
    ax.set_xlim(0, depths_mm.max())
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_virtual_sensor(
    path: str | Path,
    recording: ForceTorqueRecording,
    result: VirtualSensorResult,
    *,
    model: int,
    exact_loads: bool,
    truth=None,
) -> Path:
    """Base force and moment, and the estimated tip deflection, against depth (Lehmann et al. Fig. 6–7).

    Parameters
    ----------
    path : str or Path
        Output file (.png, .svg or .pdf).
    recording : ForceTorqueRecording
        The (tared, smoothed) recording the estimate was made from.
    result : VirtualSensorResult
        Of :func:`needlebend.sensing.virtual_sensor.estimate_tip_deflection`.
    model : int
        Load model 1, 2 or 3 (for the title).
    exact_loads : bool
        Whether the deflection is of the distributed loads (for the title).
    truth : ndarray, optional
        A measured tip deflection per sample, m, drawn for comparison.
    """
    d = recording.depth * 1e3
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.plot(d, recording.force, lw=0.8, label="F_R [N]")
    ax1.plot(d, recording.moment * 10, lw=0.8, label="M_R ×10 [N·m]")
    ax1.axhline(0, color="0.7", lw=0.5)
    ax1.set_ylabel("base load")
    ax1.legend(loc="best")
    ax2.plot(d, result.tip_deflection * 1e3, lw=1.0, color="C3", label="estimated")
    if truth is not None:
        ax2.plot(d, np.asarray(truth) * 1e3, "k:", lw=1.0, label="measured")
        ax2.legend(loc="best")
    ax2.set_ylabel("tip deflection [mm]")
    ax2.set_xlabel("insertion depth [mm]")
    ax2.set_title(f"model {model}, {'exact distributed loads' if exact_loads else 'point loads'}", fontsize=9)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


# ---------------------------------------------------------------------- tip load and evaluation figures (figs2)
def plot_tip_load(path: str | Path, recordings, summary) -> Path:
    """Axial force against depth with the fitted cutting line, the exit and the plateau (Rossa et al. Fig. 10).

    Per trial: the recorded force, the line P + b·d of eq. (15) over the
    cutting window (dashed beyond it, from the entry to the exit), the exit
    depth (vertical line) and the plateau F_2 from where it is averaged.

    Parameters
    ----------
    path : str or Path
        Output file (.png, .svg or .pdf).
    recordings : sequence of AxialForceRecording
        The (tared) recordings, in the order of ``summary.trials``.
    summary : TipLoadSummary
        Of :func:`needlebend.sensing.tip_load.identify_tip_load`.
    """
    if len(recordings) != summary.n_trials:
        raise ValueError(f"recordings must be one per trial ({summary.n_trials}) (got {len(recordings)})")
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for k, (rec, t) in enumerate(zip(recordings, summary.trials)):
        c = f"C{k % 10}"
        d = np.asarray(rec.depth) * 1e3
        name = Path(t.source).name or f"trial {k + 1}"
        ax.plot(d, rec.force, lw=0.6, color=c, alpha=0.45, label=f"{name}: Q = {t.transverse_load:.3f} N")
        b = t.friction_per_length / 1e3  # N/mm
        whole = np.array([0.0, t.exit_depth * 1e3])
        ax.plot(whole, t.axial_force + b * whole, ls="--", lw=1.0, color=c, zorder=3)
        lo, hi = (x * 1e3 for x in t.cutting_depths)
        cut = np.array([lo, hi])
        ax.plot(cut, t.axial_force + b * cut, lw=2.4, color=c, zorder=4,
                label=f"cutting fit P + b·d: P = {t.axial_force:.3f} N, b = {b:.4f} N/mm")
        ax.axvline(t.exit_depth * 1e3, color=c, ls=":", lw=1.0)
        ax.hlines(t.plateau_force, t.plateau_start * 1e3, d.max(), colors=c, lw=2.4, linestyles="--", zorder=4)
    ax.plot([], [], "k:", lw=1.0, label="exit (tip leaves the sample)")
    ax.plot([], [], "k--", lw=2.4, label="plateau F_2 = b·d_1 (where it is averaged)")
    ax.axhline(0, color="0.7", lw=0.5)
    ax.set_xlabel("insertion depth [mm]")
    ax.set_ylabel("axial force [N]")
    ax.set_title(f"tip load (Rossa et al. Fig. 10): mean Q = {summary.transverse_load:.3f} N "
                 f"over {summary.n_trials} trial{'s' if summary.n_trials > 1 else ''}", fontsize=9)
    ax.grid(alpha=0.3)
    top = max(float(np.max(r.force)) for r in recordings)
    ax.set_ylim(top=1.05 * top + (0.1 + 0.1 * summary.n_trials) * abs(top))  # room for the legend above the curves
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


# ---------------------------------------------------------------------- the model figures of Rossa et al. (figs1)
@dataclass(frozen=True)
class FreeSpaceFigure:
    """What :func:`plot_free_space_vs_mass` drew: hung masses (g) and tip deflections (m) per curve."""

    path: Path
    masses_g: np.ndarray
    elastica: np.ndarray
    lumped: dict  # scheme -> tip deflection per mass, m
    n_links: int


def plot_free_space_vs_mass(
    path: str | Path,
    *,
    needle: Needle = PAPER_NEEDLE,
    masses_g=None,
    n_links: int = 50,
    schemes=("paper", "hencky"),
) -> FreeSpaceFigure:
    """Free-space tip deflection against hung mass: lumped model vs the elastica (Rossa et al. Fig. 3).

    The mass m hangs at the tip (a dead load P = m·g normal to the unbent
    needle, Rossa et al. §II, eqs. 1–3); the lumped model with ``n_links``
    joints (the paper's 50) is drawn beside the exact large-deflection
    elastica (:func:`needlebend.model.elastica.dead_load_cantilever`).

    Parameters
    ----------
    path : str or Path
        Output file (.png, .svg or .pdf).
    needle : Needle
        Default: the papers' 18 G needle.
    masses_g : array_like, optional
        Hung masses, g, >= 0 (default 0 … 100 g in 5 g steps).
    n_links : int
        Number of links of the lumped model.
    schemes : sequence of str
        Joint schemes of the lumped model to draw.
    """
    masses_g = np.arange(0.0, 100.1, 5.0) if masses_g is None else np.asarray(masses_g, dtype=float)
    loads = masses_g * 1e-3 * STANDARD_GRAVITY
    ei, length = needle.flexural_rigidity, needle.length
    exact = np.array([elastica.dead_load_cantilever(p, length, ei)[0] if p > 0 else 0.0 for p in loads])
    lumped = {}
    for scheme in schemes:
        m = LumpedModel(needle, n_links, scheme)
        lumped[scheme] = np.array([m.free_space_deflection(p).tip_deflection if p > 0 else 0.0 for p in loads])
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.plot(masses_g, exact * 1e3, "k-", lw=2.5, alpha=0.35, label="elastica (exact)")
    for (scheme, v), marker in zip(lumped.items(), ("o", "s", "^")):
        ax.plot(masses_g, v * 1e3, marker, ms=4, mfc="none", label=f"lumped model, {n_links} links, scheme {scheme}")
    ax.plot(masses_g, loads * length**3 / (3 * ei) * 1e3, "k:", lw=1, label="linear beam theory, PL³/3EI")
    ax.set_xlabel("hung mass [g]")
    ax.set_ylabel("tip deflection [mm]")
    ax.set_ylim(0, 1.2e3 * max(exact.max(), 1e-6))
    ax.set_title(f"free space, L = {length * 1e3:g} mm, EI = {ei:.4g} N·m²", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return FreeSpaceFigure(out, masses_g, exact, lumped, n_links)


@dataclass(frozen=True)
class TissueParameterFigure:
    """What :func:`plot_tissue_parameters` drew: depths (m) and one tip path (m) per k0 and per k1."""

    path: Path
    depths: np.ndarray
    k0_paths: dict  # k0 -> tip deflection per depth at k1 = k1_fixed
    k1_paths: dict  # k1 -> tip deflection per depth at k0 = k0_fixed
    k0_fixed: float
    k1_fixed: float
    tip_load: float


def plot_tissue_parameters(
    path: str | Path,
    *,
    model: LumpedModel | None = None,
    tip_load: float = 1.0,
    depth: float = 0.14,
    k0s=(250.0, 500.0, 1000.0, 2000.0, 4000.0),
    k1s=(0.5, 1.0, 1.5, 2.0, 2.5),
    k0_fixed: float = 1000.0,
    k1_fixed: float = 1.5,
) -> TissueParameterFigure:
    """Influence of k0 and k1 (eq. 11) on the tip path (after Rossa et al. Fig. 5).

    Two families of tip paths v(d), d in [0, ``depth``], under the follower
    tip load Q (eq. 10; the paper's Fig. 5 uses Q = 1 N, 140 mm, 18 G): left,
    k0 varies at k1 = ``k1_fixed``; right, k1 varies at k0 = ``k0_fixed``. A
    larger k0 stiffens the tissue (less deflection); the tissue term grows as
    s^k1 with the embedded length s < 1 m, so a larger k1 makes it smaller and
    the deflection larger (Rossa et al. §III).

    Parameters
    ----------
    path : str or Path
        Output file (.png, .svg or .pdf).
    model : LumpedModel, optional
        Default: the papers' 18 G needle, 50 links, scheme "hencky".
    tip_load : float
        Q, N.
    depth : float
        Deepest insertion depth drawn, m.
    k0s, k1s : sequence of float
        The two families; k0 in N·m^(1−k1)/rad.
    k0_fixed, k1_fixed : float
        The parameter held while the other varies.
    """
    model = LumpedModel(PAPER_NEEDLE, 50, "hencky") if model is None else model
    depths = np.linspace(0.0, depth, 141)
    k0_paths = {float(k0): model.tip_deflection(depths, tip_load, float(k0), k1_fixed) for k0 in k0s}
    k1_paths = {float(k1): model.tip_deflection(depths, tip_load, k0_fixed, float(k1)) for k1 in k1s}
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(9.0, 3.8), dpi=120, sharey=True)
    for ax, paths, name, fixed in ((ax0, k0_paths, "k0", f"k1 = {k1_fixed:g}"),
                                   (ax1, k1_paths, "k1", f"k0 = {k0_fixed:g} N·m^(1−k1)/rad")):
        for value, v in paths.items():
            ax.plot(depths * 1e3, v * 1e3, label=f"{name} = {value:g}")
        ax.set_title(f"{name} varies, {fixed}", fontsize=9)
        ax.set_xlabel("insertion depth [mm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    ax0.set_ylabel(f"tip deflection [mm], Q = {tip_load:g} N")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return TissueParameterFigure(out, depths, k0_paths, k1_paths, float(k0_fixed), float(k1_fixed), float(tip_load))
