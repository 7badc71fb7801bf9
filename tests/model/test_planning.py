"""Path-model identification (round trips) and the flip planner (hits, band, bad input)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from needlebend.experiments.presets import PRESETS, nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.model.nonholonomic import NonholonomicModel
from needlebend.model.path_fit import identify_layered_path, identify_path
from needlebend.model.path_memory import PathMemoryModel
from needlebend.model.planning import plan, predicted_path

NEEDLE = PRESETS["biological"].needle
Q, K = 1.47, 1.08e9
MODELS = [PathMemoryModel(NEEDLE), NonholonomicModel(NEEDLE)]


def _observe(model, depths):
    d = np.asarray(depths)
    return np.column_stack([d, model.tip_deflection(d, Q, K)])


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("flips", [(), (0.03,)])
def test_identify_round_trip(model, flips):
    m = dataclasses.replace(model, flips=flips)
    r = identify_path(m, Q, _observe(m, np.arange(0.01, 0.061, 0.002)))
    assert r.method == "path-least-squares" and r.converged and r.k1_given
    assert r.k0 == pytest.approx(K, rel=1e-6) and r.residual_rms < 1e-12
    one = identify_path(m, Q, _observe(m, [0.04]))
    assert one.k0 == pytest.approx(K, rel=1e-6)


def test_identify_from_a_fixed_plane_and_intervals():
    m = PathMemoryModel(NEEDLE)
    d = np.arange(0.04, 0.141, 0.002)
    obs = np.column_stack([d, m.shaft_at_plane(d, 0.04, Q, K)])
    r = identify_path(m, Q, obs, plane_depth=0.04)
    assert r.method == "fixed-plane-path-least-squares" and r.k0 == pytest.approx(K, rel=1e-6)
    with pytest.raises(ValueError, match="tip observations"):
        r.tip_path_interval([0.1], 1e-4)
    tip = identify_path(m, Q, _observe(m, [0.02, 0.04]))
    lo, hi = tip.tip_path_interval([0.14], 5e-5)
    centre = m.tip_deflection(0.14, Q, K)
    assert lo[0] < centre < hi[0] and hi[0] - lo[0] < 2e-3


def test_identify_bad_input():
    m = PathMemoryModel(NEEDLE)
    with pytest.raises(ValueError, match="tip_load must be non-zero"):
        identify_path(m, 0.0, [(0.04, 1e-4)])
    with pytest.raises(ValueError, match=r"observation 1: depth must be in \(0, 0.2\]"):
        identify_path(m, Q, [(0.0, 1e-4)])
    with pytest.raises(ValueError, match="observation 1: depth must be in \\[plane_depth"):
        identify_path(m, Q, [(0.03, 1e-4)], plane_depth=0.04)


def _ident(model, flips=()):
    m = dataclasses.replace(model, flips=flips)
    return identify_path(m, Q, _observe(m, np.arange(0.01, 0.041, 0.002)))


@pytest.mark.parametrize("model", MODELS)
def test_one_flip_hits_the_target(model):
    r = _ident(model)
    p = plan(r, current_depth=0.03, target_depth=0.14, target_offset=0.5e-3)
    assert len(p.flips) == 1 and 0.03 <= p.flips[0] <= 0.14
    assert abs(p.miss) < 1e-8
    assert predicted_path(r, p.flips, 0.14) == pytest.approx(0.5e-3, abs=1e-8)
    assert p.band[0] < 0.5e-3 < p.band[1]
    # the band's ends: never flip again, and flip now
    assert p.band[1] == pytest.approx(predicted_path(r, (), 0.14), abs=1e-12)
    assert p.band[0] == pytest.approx(predicted_path(r, (0.03,), 0.14), abs=1e-12)


def test_nonholonomic_symmetric_flip_is_analytic():
    r = _ident(NonholonomicModel(NEEDLE))
    p = plan(r, current_depth=0.0, target_depth=0.14, min_spacing=0.0)
    assert p.flips[0] == pytest.approx(0.14 * (1 - 1 / math.sqrt(2)), abs=1e-8)


@pytest.mark.parametrize("model", MODELS)
def test_up_to_three_flips_keep_the_spacing_and_hit(model):
    r = _ident(model)
    one = plan(r, current_depth=0.03, target_depth=0.14, target_offset=1e-3, min_spacing=5e-3)
    p = plan(r, current_depth=0.03, target_depth=0.14, target_offset=1e-3, max_flips=3, min_spacing=5e-3)
    assert 1 <= len(p.flips) <= 3 and abs(p.miss) < 1e-6
    assert all(b - a >= 5e-3 - 1e-9 for a, b in zip(p.flips, p.flips[1:])) and p.flips[0] >= 0.03
    assert predicted_path(r, p.flips, 0.14) == pytest.approx(1e-3, abs=1e-6)

    def rms(pl):
        ahead = pl.depths >= 0.03
        y0 = np.interp(0.03, pl.depths, pl.path)
        line = y0 + (1e-3 - y0) * (pl.depths[ahead] - 0.03) / 0.11
        return np.sqrt(np.mean((pl.path[ahead] - line) ** 2))

    assert rms(p) <= rms(one) + 1e-12


def test_replanning_after_a_flip():
    m = PathMemoryModel(NEEDLE)
    r = _ident(m, flips=(0.035,))
    p = plan(r, current_depth=0.05, target_depth=0.14, target_offset=0.5e-3, min_spacing=10e-3)
    assert p.made_flips == (0.035,) and p.flips[0] >= 0.05 and abs(p.miss) < 1e-8
    shifted = plan(r, current_depth=0.05, target_depth=0.14, target_offset=0.5e-3, tip_offset=0.1e-3)
    assert np.interp(0.05, shifted.depths, shifted.path) == pytest.approx(0.1e-3, abs=1e-12)
    assert abs(shifted.miss) < 1e-8


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.012, 0.09))
def test_any_target_in_the_band_is_hit(frac, current):
    r = _ident(PathMemoryModel(NEEDLE))
    band = plan(r, current_depth=current, target_depth=0.14, nearest=True).band
    goal = band[0] + frac * (band[1] - band[0])
    p = plan(r, current_depth=current, target_depth=0.14, target_offset=goal)
    assert abs(p.miss) < 1e-8


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"target_depth": 0.25}, r"target_depth must be in \(0.04, 0.2\] m"),
        ({"target_depth": 0.03}, r"target_depth must be in \(0.04, 0.2\] m"),
        ({"target_offset": 0.02}, r"target_offset must be in \[.*\] m, the offsets reachable"),
        ({"max_flips": 0}, r"max_flips must be an integer in \[1, 10\]"),
        ({"min_spacing": -1.0}, "min_spacing must be >= 0"),
        ({"current_depth": 0.2}, r"current_depth must be in \[0, 0.2\)"),
    ],
)
def test_bad_plans(kwargs, match):
    r = _ident(PathMemoryModel(NEEDLE))
    args = {"current_depth": 0.04, "target_depth": 0.14, **kwargs}
    with pytest.raises(ValueError, match=match):
        plan(r, **args)


def test_flips_made_too_close_or_ahead():
    r = _ident(PathMemoryModel(NEEDLE), flips=(0.02, 0.025))
    with pytest.raises(ValueError, match="at least min_spacing = 0.01 m apart"):
        plan(r, current_depth=0.04, target_depth=0.14)
    r = _ident(PathMemoryModel(NEEDLE), flips=(0.05,))
    with pytest.raises(ValueError, match="at or before current_depth"):
        plan(r, current_depth=0.04, target_depth=0.14)


def test_plan_needs_a_path_model():
    from needlebend.model.identification import identify
    from needlebend.model.lumped import LumpedModel

    lm = LumpedModel(NEEDLE, 50)
    r = identify(lm, Q, [(0.04, lm.tip_deflection(0.04, Q, 10.0, 1.3))], k1=1.3)
    with pytest.raises(ValueError, match="path model"):
        plan(r, current_depth=0.04, target_depth=0.14)


# ---------------------------------------------------------------------- layered identification
LAYERED = PathMemoryModel(NEEDLE, boundary=0.043)
K1 = math.log(0.3)
DEPTHS = np.arange(0.01, 0.1001, 0.002)


def _layer_obs(depths=DEPTHS):
    return np.column_stack([depths, LAYERED.tip_deflection(depths, Q, K, K1)])


def test_layered_identification_recovers_the_layers():
    given = identify_path(LAYERED, Q, _layer_obs())
    assert given.converged and not given.k1_given and given.model.boundary == 0.043
    assert given.k0 == pytest.approx(K, rel=1e-6) and given.k1 == pytest.approx(K1, abs=1e-6)
    also = identify_layered_path(PathMemoryModel(NEEDLE), Q, _layer_obs(), boundary=0.043)
    assert also.k0 == pytest.approx(K, rel=1e-6) and also.k1 == pytest.approx(K1, abs=1e-6)
    found = identify_layered_path(PathMemoryModel(NEEDLE), Q, _layer_obs())
    assert found.model.boundary == pytest.approx(0.043, abs=0.3e-3)
    assert found.k0 == pytest.approx(K, rel=1e-3) and math.exp(found.k1) == pytest.approx(0.3, rel=1e-2)
    assert found.residual_rms < 1e-8
    # the delta-method interval of the two-parameter fit (k0, k1) holds the path and is finite
    lo, hi = found.tip_path_interval([0.14], 5e-5)
    assert lo[0] < float(found.tip_path(0.14)) < hi[0] and hi[0] - lo[0] < 1e-3


def test_a_uniform_tissue_stays_one_layer():
    obs = _observe(PathMemoryModel(NEEDLE), DEPTHS)
    r = identify_layered_path(PathMemoryModel(NEEDLE), Q, obs)
    assert r.model.boundary is None and r.k1_given and r.k0 == pytest.approx(K, rel=1e-6)
    preset = PRESETS["biological"]  # the simulator's uniform tissue, with the ultrasound noise
    d = np.round(np.arange(0.01, 0.1401, 0.002), 6)
    truth = simulate_insertion(preset.needle, nominal_tissue(preset), d).tip_lateral
    noisy = truth + np.random.default_rng(3).normal(0.0, 0.15e-3, d.size)
    r = identify_layered_path(PathMemoryModel(preset.needle), preset.tip_load, np.column_stack([d, noisy]))
    assert r.model.boundary is None


def test_the_two_layer_tissue_fits_better_with_two_layers():
    preset = PRESETS["two-layer"]
    d = np.round(np.arange(0.01, 0.1401, 0.002), 6)
    obs = np.column_stack([d, simulate_insertion(preset.needle, nominal_tissue(preset), d).tip_lateral])
    one = identify_path(PathMemoryModel(preset.needle), preset.tip_load, obs)
    two = identify_layered_path(PathMemoryModel(preset.needle), preset.tip_load, obs)
    assert two.model.boundary is not None and two.converged
    # measured: 0.0104 mm against 0.0391 mm
    assert two.residual_rms < 0.5 * one.residual_rms


def test_a_fixed_probe_cannot_find_a_boundary():
    m = PathMemoryModel(NEEDLE)
    d = np.arange(0.04, 0.141, 0.002)
    obs = np.column_stack([d, LAYERED.shaft_at_plane(d, 0.04, Q, K, K1)])
    r = identify_layered_path(m, Q, obs, plane_depth=0.04)
    assert r.model.boundary is None and r.method == "fixed-plane-path-least-squares"
    given = identify_layered_path(m, Q, obs, plane_depth=0.04, boundary=0.06)
    assert given.ill_conditioned and not given.converged  # the layer below the plane is never seen


def test_planning_with_layers():
    r = identify_path(LAYERED, Q, _layer_obs(np.arange(0.01, 0.061, 0.002)))
    assert r.k1 == pytest.approx(K1, abs=1e-6)
    band = plan(r, current_depth=0.06, target_depth=0.14, nearest=True).band
    goal = 0.5 * (band[0] + band[1])
    p = plan(r, current_depth=0.06, target_depth=0.14, target_offset=goal)
    assert len(p.flips) == 1 and abs(p.miss) < 1e-8
    assert predicted_path(r, p.flips, 0.14) == pytest.approx(goal, abs=1e-8)
    direct = dataclasses.replace(LAYERED, flips=p.flips).tip_deflection(0.14, Q, r.k0, r.k1)
    assert direct == pytest.approx(goal, abs=1e-8)
    assert band[1] == pytest.approx(LAYERED.tip_deflection(0.14, Q, K, K1), abs=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"search_step": 0.0}, "search_step"), ({"min_observations": 1}, "min_observations"),
     ({"boundary": 0.5}, "boundary must be in")],
)
def test_layered_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        identify_layered_path(PathMemoryModel(NEEDLE), Q, _layer_obs(), **kwargs)


def test_the_plan_from_40mm_is_the_simulators_best_flip():
    # the simulator itself, flipped at depths from 40 mm: the offset at 140 mm is monotone in the flip depth, the
    # best is the earliest flip, short of the axis, and the planner (nearest end of its band) flips there too
    preset = PRESETS["biological"]
    tissue = nominal_tissue(preset)
    d = np.round(np.arange(0.01, 0.0401, 0.002), 6)
    obs = np.column_stack([d, simulate_insertion(preset.needle, tissue, d).tip_lateral])
    fit = identify_path(PathMemoryModel(preset.needle), preset.tip_load, obs)
    p = plan(fit, current_depth=0.04, target_depth=0.14, nearest=True)
    assert p.flips == (0.04,) and p.band[0] > 0.0

    def final(flips):
        return float(simulate_insertion(preset.needle, tissue, [0.14], flips=flips).tip_lateral[-1])

    truth = [final((f,)) for f in (0.04, 0.045, 0.06)] + [final(())]
    assert 0.0 < truth[0] < truth[1] < truth[2] < truth[3]
    assert final((0.04, 0.05)) > truth[0]  # a second flip turns the tip back the way the load bent it
    assert abs(p.predicted_offset - truth[0]) < 0.02e-3  # measured: 0.279 (plan) and 0.295 mm (simulator)
