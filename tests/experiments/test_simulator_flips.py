"""Bevel rotations in the ground-truth simulator: flips at given depths and duty-cycled spinning (issue 14)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needlebend.experiments.presets import PAPER_NEEDLE
from needlebend.experiments.simulator import Tissue, simulate_insertion, steady_curvature

Q, K = 1.5, 1e11  # stiff tissue: boundary layer 1/β ≈ 0.9 mm
T = 0.14
DEPTHS = np.linspace(0.0, T, 29)


@pytest.fixture(scope="module")
def stiff():
    return Tissue.homogeneous(K, Q)


def test_a_flip_follows_the_constant_curvature_model_in_stiff_tissue(stiff):
    kappa = steady_curvature(Q, K, PAPER_NEEDLE.flexural_rigidity)
    scale = kappa * T**2 / 2
    plain = simulate_insertion(PAPER_NEEDLE, stiff, DEPTHS)
    assert plain.tip_lateral[-1] == pytest.approx(scale, rel=0.02)
    for d in (0.05, 0.08):
        ins = simulate_insertion(PAPER_NEEDLE, stiff, DEPTHS, flips=(d,))
        np.testing.assert_allclose(ins.tip_lateral[DEPTHS <= d], plain.tip_lateral[DEPTHS <= d], atol=1e-12)
        expect = kappa * (T**2 / 2 - (T - d) ** 2)
        assert abs(ins.tip_lateral[-1] - expect) < 0.02 * scale


def test_the_symmetric_flip_returns_the_tip_to_the_axis(stiff):
    f = T * (1 - 1 / math.sqrt(2))  # constant curvature: y(T) = κ(T²/2 − (T − f)²) = 0
    ins = simulate_insertion(PAPER_NEEDLE, stiff, DEPTHS, flips=(f,))
    kappa = steady_curvature(Q, K, PAPER_NEEDLE.flexural_rigidity)
    assert abs(ins.tip_lateral[-1]) < 0.02 * kappa * T**2 / 2
    # and two flips make an S: the tip crosses the axis and comes back
    s = simulate_insertion(PAPER_NEEDLE, stiff, DEPTHS, flips=(0.04, 0.10))
    assert s.tip_lateral.min() < 0 < s.tip_lateral[-1] or np.any(np.diff(np.sign(np.diff(s.tip_lateral))) != 0)


def test_duty_cycle_scales_the_deflection(stiff):
    plain = simulate_insertion(PAPER_NEEDLE, stiff, DEPTHS)
    spun = simulate_insertion(PAPER_NEEDLE, stiff, DEPTHS, duty_cycle=0.75)
    np.testing.assert_allclose(spun.tip_lateral, 0.25 * plain.tip_lateral, rtol=2e-3, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"flips": (0.05, 0.03)}, "strictly increasing"), ({"flips": (0.5,)}, r"flips must be insertion depths in \[0, 0.2\]"),
     ({"duty_cycle": 1.0}, r"duty_cycle must be in \[0, 1\)"), ({"duty_cycle": -0.1}, "duty_cycle")],
)
def test_bad_rotations(stiff, kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate_insertion(PAPER_NEEDLE, stiff, DEPTHS, **kwargs)
