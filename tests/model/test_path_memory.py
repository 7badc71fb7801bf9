"""Path-memory and nonholonomic models: oracles (eq. R4, constant curvature), the simulator, superposition."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from needlebend.experiments.presets import PRESETS, nominal_tissue
from needlebend.experiments.simulator import Tissue, simulate_insertion, steady_curvature
from needlebend.model.nonholonomic import NonholonomicModel
from needlebend.model.path_memory import PathMemoryModel

NEEDLE = PRESETS["biological"].needle
EI = NEEDLE.flexural_rigidity


class _FlippedTissue(Tissue):
    """A tissue whose tip force reverses each time the tip passes one of ``flip_at`` (m): a bevel rotated 180°."""

    flip_at: tuple = ()

    def tip_forces(self, x_tip):
        q, p = super().tip_forces(x_tip)
        return q * (-1.0) ** sum(x_tip > f for f in self.flip_at), p


def _flipped(tissue, flips):
    t = _FlippedTissue(tissue.layers)
    object.__setattr__(t, "flip_at", tuple(flips))
    return t


@pytest.mark.parametrize("name", ["gelatin", "plastisol", "biological"])
@pytest.mark.parametrize("flips", [(), (0.05,), (0.04, 0.09)])
def test_matches_the_simulator_given_its_parameters(name, flips):
    preset = PRESETS[name]
    tissue = nominal_tissue(preset)
    layer = tissue.layers[0]
    truth = simulate_insertion(preset.needle, _flipped(tissue, flips), preset.depths)
    model = PathMemoryModel(preset.needle, flips=flips)
    y = model.tip_deflection(preset.depths, layer.tip_load, layer.foundation_modulus)
    # measured: <= 0.041 mm (gelatin, no flip); the issue asks for 0.3 mm
    assert np.max(np.abs(y - truth.tip_lateral)) < 0.06e-3


def test_steady_curvature_tends_to_eq_r4():
    q, k = 1.4, 5e8
    errors = []
    for step in (1e-3, 0.5e-3, 0.25e-3):
        m = PathMemoryModel(NEEDLE, step=step)
        co = m._coefficients(k)
        j = np.arange(1, len(co.taps) + 1)
        kappa = -2.0 * co.gain * q / (step**2 * np.sum(j**2 * co.taps))
        errors.append(abs(kappa / steady_curvature(q, k, EI) - 1.0))
    assert errors[-1] < 3e-3 and errors[0] > errors[1] > errors[2]
    # and the path deep in the tissue bends at that curvature
    m = PathMemoryModel(NEEDLE, step=0.25e-3)
    d = np.array([0.10, 0.12, 0.14])
    y = m.tip_deflection(d, q, k)
    second = (y[2] - 2 * y[1] + y[0]) / 0.02**2
    assert second == pytest.approx(steady_curvature(q, k, EI), rel=5e-3)


def test_a_flip_in_stiff_tissue_follows_the_constant_curvature_model():
    # stiff tissue: boundary layer 1/β ~ 0.9 mm, far shorter than the 3.5 mm over which the tip load builds up,
    # so the needle does not pivot at the entry and the path is the constant-curvature one
    q, k, d, t = 1.5, 1e11, 0.05, 0.14
    pm = PathMemoryModel(NEEDLE, step=0.25e-3, flips=(d,))
    kappa = steady_curvature(q, k, EI)
    scale = kappa * t**2 / 2
    expect = kappa * (t**2 / 2 - (t - d) ** 2)
    assert abs(pm.tip_deflection(t, q, k) - expect) < 0.01 * scale
    nh = NonholonomicModel(NEEDLE, flips=(d,))
    assert nh.tip_deflection(t, q, k) == pytest.approx(expect, rel=1e-12)
    # the symmetric case: a flip at T(1 − 1/√2) brings the tip back to the axis
    f = t * (1 - 1 / math.sqrt(2))
    assert abs(NonholonomicModel(NEEDLE, flips=(f,)).tip_deflection(t, q, k)) < 1e-12
    # the turn lags a flip by about the boundary layer: ~2κ(T − f)/β ≈ 0.01 of the scale here
    assert abs(dataclasses.replace(pm, flips=(f,)).tip_deflection(t, q, k)) < 0.02 * scale


@pytest.mark.parametrize("model", [PathMemoryModel(NEEDLE), NonholonomicModel(NEEDLE)])
@pytest.mark.parametrize("flip", [0.006, 0.0123, 0.06, 0.0901])
def test_a_flip_adds_its_response(model, flip):
    q, k = 1.47, 1.08e9
    x, base = model.path(0.14, q, k)
    _, with_flip = dataclasses.replace(model, flips=(flip,)).path(0.14, q, k)
    np.testing.assert_allclose(base + model.flip_effect(x, q, k, flip, 1.0), with_flip, atol=1e-15)
    second = max(flip, 0.03) + 0.02
    two = dataclasses.replace(model, flips=(0.03, second))
    _, y2 = two.path(0.14, q, k)
    eff = model.flip_effect(x, q, k, 0.03, 1.0) + model.flip_effect(x, q, k, second, -1.0)
    np.testing.assert_allclose(base + eff, y2, atol=1e-15)


def test_the_path_is_continuous_in_the_flip_depth():
    m, q, k = PathMemoryModel(NEEDLE), 1.47, 1.08e9
    f = np.linspace(0.050, 0.052, 41)
    ends = np.array([dataclasses.replace(m, flips=(v,)).tip_deflection(0.14, q, k) for v in f])
    steps = np.diff(ends)  # piecewise linear in the flip depth: no jumps, slopes that change by a few per cent
    assert np.all(steps > 0) and steps.max() < 1.05 * steps.min()


def test_duty_cycle_scales_the_path_and_k0_zero_is_a_cantilever():
    q, k = 1.47, 1.08e9
    d = np.linspace(0, 0.14, 15)
    for cls in (PathMemoryModel, NonholonomicModel):
        full = cls(NEEDLE).tip_deflection(d, q, k)
        np.testing.assert_allclose(cls(NEEDLE, duty_cycle=0.6).tip_deflection(d, q, k), 0.4 * full, rtol=1e-12, atol=1e-18)
    free = PathMemoryModel(NEEDLE).tip_deflection(0.1, q, 0.0)
    assert free == pytest.approx(q * NEEDLE.length**3 / (3 * EI))


def test_shape_and_plane_agree_with_the_path():
    m, q, k = PathMemoryModel(NEEDLE), 1.47, 1.08e9
    for depth in (0.004, 0.02, 0.1):
        sh = m.shape(depth, q, k)
        assert sh.tip_deflection == pytest.approx(m.tip_deflection(depth, q, k), abs=1e-10)
        assert sh.axial[-1] == pytest.approx(NEEDLE.length)
    sh = m.shape(0.1, q, k)
    at = np.interp(NEEDLE.length - 0.1 + 0.04, sh.axial, sh.lateral)
    assert m.shaft_at_plane([0.1], 0.04, q, k)[0] == pytest.approx(at, abs=1e-6)
    assert np.isnan(m.shaft_at_plane([0.03], 0.04, q, k)[0])


@pytest.mark.parametrize(
    "kwargs, match",
    [({"flips": (0.05, 0.04)}, "strictly increasing"), ({"flips": (0.3,)}, "flips must be"),
     ({"duty_cycle": 1.0}, "duty_cycle"), ({"step": 0.0}, "step"), ({"window": 1.0}, "window")],
)
def test_bad_model_fields(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PathMemoryModel(NEEDLE, **kwargs)


def test_bad_forward_input():
    m = PathMemoryModel(NEEDLE)
    with pytest.raises(ValueError, match="k0 must be >= 0"):
        m.tip_deflection(0.1, 1.0, -1.0)
    with pytest.raises(ValueError, match="depth must be in"):
        m.tip_deflection(0.3, 1.0, 1e9)
    with pytest.raises(ValueError, match="tip_load"):
        NonholonomicModel(NEEDLE).tip_deflection(0.1, math.nan, 1e9)


# ---------------------------------------------------------------------- layered foundation
@pytest.mark.parametrize("k", [3.44e8, 1.08e9, 2.39e9])
@pytest.mark.parametrize("boundary", [0.003, 0.0101, 0.04, 0.0403])
def test_two_equal_layers_are_one_layer(k, boundary):
    q, d = 1.4, np.linspace(0.0, 0.14, 141)
    one = PathMemoryModel(NEEDLE, flips=(0.05,))
    two = dataclasses.replace(one, boundary=boundary)
    assert np.max(np.abs(two.tip_deflection(d, q, k, 0.0) - one.tip_deflection(d, q, k))) < 1e-12
    _, three = one.layered_path(0.14, q, (k, k, k), (boundary, boundary + 0.0217))
    assert np.max(np.abs(three - one.path(0.14, q, k)[1])) < 1e-12
    sh1, sh2 = one.shape(0.06, q, k), two.shape(0.06, q, k, 0.0)
    assert np.max(np.abs(sh1.lateral - sh2.lateral)) < 1e-12


def test_layers_act_where_the_tip_is_and_the_path_is_continuous_in_the_boundary():
    q, k, b = 1.4, 1e9, 0.05
    m = PathMemoryModel(NEEDLE, boundary=b)
    d = np.linspace(0.0, 0.14, 281)
    stiff, soft = m.tip_deflection(d, q, k, math.log(3.0)), m.tip_deflection(d, q, k, math.log(1 / 3))
    uniform = PathMemoryModel(NEEDLE).tip_deflection(d, q, k)
    above = d <= b
    # causal: above the boundary (and up to the tip reaching it) the lower layer does not matter
    np.testing.assert_allclose(stiff[above], uniform[above], atol=1e-15)
    np.testing.assert_allclose(soft[above], uniform[above], atol=1e-15)
    assert np.all(np.diff(stiff[~above] - uniform[~above]) < 0) and np.all(np.diff(soft[~above] - uniform[~above]) > 0)
    # deep in the lower layer the path bends at that layer's steady curvature (eq. R4)
    fine = PathMemoryModel(NEEDLE, step=0.25e-3, boundary=0.03)
    y = fine.tip_deflection(np.array([0.10, 0.12, 0.14]), q, k, math.log(3.0))
    assert (y[2] - 2 * y[1] + y[0]) / 0.02**2 == pytest.approx(steady_curvature(q, 3 * k, EI), rel=5e-3)
    ends = np.array([dataclasses.replace(m, boundary=v).tip_deflection(0.14, q, k, 1.0) for v in np.linspace(0.05, 0.051, 21)])
    # no jumps: piecewise linear in the boundary depth, slopes within a factor 2 over a grid step
    assert np.all(np.diff(ends) > 0) and np.max(np.diff(ends)) < 2.0 * np.min(np.diff(ends))


@pytest.mark.parametrize("flip", [0.02, 0.047, 0.06, 0.09])
def test_a_flip_adds_its_response_in_layers(flip):
    q, k0, k1 = 1.47, 1e9, math.log(0.4)
    m = PathMemoryModel(NEEDLE, boundary=0.05)
    x, base = m.path(0.14, q, k0, k1)
    _, with_flip = dataclasses.replace(m, flips=(flip,)).path(0.14, q, k0, k1)
    resp = m.unit_step_response(len(x) + 2, q, k0, k1)
    np.testing.assert_allclose(base + m.flip_effect(x, q, k0, flip, 1.0, response=resp, k1=k1), with_flip, atol=1e-15)


def test_bad_layer_input():
    with pytest.raises(ValueError, match="boundary must be in"):
        PathMemoryModel(NEEDLE, boundary=0.3)
    m = PathMemoryModel(NEEDLE, boundary=0.05)
    with pytest.raises(ValueError, match="k1 must be in"):
        m.tip_deflection(0.1, 1.0, 1e9, 40.0)
    with pytest.raises(ValueError, match="one fewer than moduli"):
        m.layered_path(0.1, 1.0, (1e9, 2e9), ())
    with pytest.raises(ValueError, match="strictly increasing"):
        m.layered_path(0.1, 1.0, (1e9, 2e9, 3e9), (0.05, 0.04))
    with pytest.raises(ValueError, match="moduli must be > 0"):
        m.layered_path(0.1, 1.0, (1e9, 0.0), (0.05,))
