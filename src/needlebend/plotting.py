"""Figures (matplotlib, Agg backend): kept at the edge, out of the numerics."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .model.identification import Identification  # noqa: E402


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
