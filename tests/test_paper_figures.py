"""Rossa et al. Fig. 3 and Fig. 5 as library figures (issue 12, item 24): files written, data checked.

Each plotted array is checked against an independent computation: the
elastica (a different method: the exact large-deflection beam) for Fig. 3,
the lumped model's one-depth evaluation for Fig. 5's paths.
"""

from __future__ import annotations

import numpy as np
import pytest

from needlebend import LumpedModel
from needlebend.model import elastica
from needlebend.model.needle import PAPER_NEEDLE
from needlebend.plotting import plot_free_space_vs_mass, plot_tissue_parameters

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
EI, L = PAPER_NEEDLE.flexural_rigidity, PAPER_NEEDLE.length


def _is_png(path):
    data = path.read_bytes()
    return len(data) > 1000 and data.startswith(PNG_MAGIC)


@pytest.fixture(scope="module")
def free_space(tmp_path_factory):
    return plot_free_space_vs_mass(tmp_path_factory.mktemp("fig") / "fig3.png", masses_g=[0.0, 5.0, 20.0, 50.0, 100.0])


def test_fig3_writes_a_png(free_space):
    assert _is_png(free_space.path)


def test_fig3_elastica_is_linear_theory_at_small_mass_and_below_it_at_large(free_space):
    p = free_space.masses_g * 1e-3 * 9.80665
    linear = p * L**3 / (3 * EI)
    assert free_space.elastica[0] == 0.0
    assert free_space.elastica[1] == pytest.approx(linear[1], rel=2e-3)  # PL²/EI ≈ 0.12: nearly linear
    assert np.all(free_space.elastica[2:] < linear[2:])  # large deflection: the lever arm shortens
    assert free_space.elastica[-1] / L == pytest.approx(elastica.dead_load_cantilever(p[-1], L, EI)[0] / L)


def test_fig3_lumped_meets_the_elastica_within_the_discretisation_error(free_space):
    # documented in docs/method.md: hencky is O(1/n²), paper O(1/n); at n = 50 and PL²/EI <= 2.5
    rel = {s: np.abs(v[1:] / free_space.elastica[1:] - 1) for s, v in free_space.lumped.items()}
    assert rel["hencky"].max() < 1e-3
    assert rel["paper"].max() < 5e-2
    assert rel["hencky"].max() < rel["paper"].max()  # the Hencky chain converges faster
    for v in free_space.lumped.values():
        assert v[0] == 0.0 and np.all(np.diff(v) > 0)


def test_fig5_writes_a_png_and_its_paths_are_the_model_s(tmp_path):
    model = LumpedModel(PAPER_NEEDLE, 50, "hencky")
    fig = plot_tissue_parameters(tmp_path / "fig5.png", model=model, k0s=(500.0, 2000.0), k1s=(1.0, 2.0))
    assert _is_png(fig.path)
    for k0, v in fig.k0_paths.items():
        assert v[-1] == pytest.approx(model.tip_deflection(0.14, 1.0, k0, fig.k1_fixed), rel=1e-12)
    for k1, v in fig.k1_paths.items():
        assert v[70] == pytest.approx(model.tip_deflection(fig.depths[70], 1.0, fig.k0_fixed, k1), rel=1e-12)
    # the paper's reading of Fig. 5: a stiffer tissue (larger k0) deflects less; a larger k1 deflects more
    assert fig.k0_paths[500.0][-1] > fig.k0_paths[2000.0][-1] > 0
    assert fig.k1_paths[2.0][-1] > fig.k1_paths[1.0][-1] > 0
    assert fig.depths[0] == 0.0 and fig.depths[-1] == pytest.approx(0.14)
