"""identify_fixed_plane: (k0, k1) from a probe held at a fixed plane (shaft offsets)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needlebend.model.identification import identify, identify_fixed_plane, shaft_at_plane
from needlebend.model.lumped import LumpedModel
from needlebend.experiments.presets import PRESETS

PRESET = PRESETS["biological"]
MODEL = LumpedModel(PRESET.needle, 50)
Q = PRESET.tip_load
PLANE = 0.040


def frames(k0, k1, deepest=0.140, step=0.002):
    d = np.arange(PLANE, deepest + 1e-9, step)
    return np.column_stack([d, shaft_at_plane(MODEL, Q, k0, k1, d, PLANE)])


@pytest.mark.parametrize("k0, k1", [(5.0, 1.2), (300.0, 2.0), (0.5, 0.6)])
def test_round_trip_k0_and_k1(k0, k1):
    obs = frames(k0, k1)
    r = identify_fixed_plane(MODEL, Q, PLANE, obs)
    assert r.method == "fixed-plane-least-squares" and r.converged and not r.ill_conditioned
    assert r.k0 == pytest.approx(k0, rel=1e-4) and r.k1 == pytest.approx(k1, abs=1e-4)
    assert r.residuals.shape == (len(obs),) and r.residual_rms < 1e-9
    np.testing.assert_allclose(r.observations, obs)
    np.testing.assert_allclose(r.tip_path([0.08, 0.14]), MODEL.tip_deflection(np.array([0.08, 0.14]), Q, k0, k1),
                               rtol=1e-4)


def test_round_trip_k0_with_k1_given_and_a_start():
    obs = frames(20.0, 1.5, deepest=0.080)
    r = identify_fixed_plane(MODEL, Q, PLANE, obs, k1=1.5)
    assert r.k0 == pytest.approx(20.0, rel=1e-4) and r.k1 == 1.5
    r2 = identify_fixed_plane(MODEL, Q, PLANE, obs, start=(3.0, 1.0))
    assert r2.k0 == pytest.approx(20.0, rel=1e-4) and r2.k1 == pytest.approx(1.5, abs=1e-4)


def test_crossing_is_a_tip_observation():
    # at d = plane the shaft offset at the plane is the tip deflection: same k0 as identify's root solve
    k1 = 1.3
    tip = float(MODEL.tip_deflection(PLANE, Q, 10.0, k1))
    assert shaft_at_plane(MODEL, Q, 10.0, k1, [PLANE], PLANE)[0] == pytest.approx(tip, rel=1e-9)
    r = identify_fixed_plane(MODEL, Q, PLANE, [(PLANE, tip)], k1=k1)
    assert r.k0 == pytest.approx(identify(MODEL, Q, [(PLANE, tip)], k1=k1).k0, rel=1e-6)
    assert r.k0 == pytest.approx(10.0, rel=1e-4)
    # one observation cannot fix both parameters
    assert identify_fixed_plane(MODEL, Q, PLANE, [(PLANE, tip)]).ill_conditioned


def test_noisy_offsets_stay_close():
    rng = np.random.default_rng(3)
    obs = frames(5.0, 1.2)
    obs[:, 1] += rng.normal(0.0, 0.05e-3, len(obs))
    r = identify_fixed_plane(MODEL, Q, PLANE, obs)
    true = MODEL.tip_deflection(np.array([0.14]), Q, 5.0, 1.2)
    assert abs(r.tip_path([0.14])[0] - true[0]) < 0.3e-3


def test_shaft_is_nan_before_the_plane():
    assert math.isnan(shaft_at_plane(MODEL, Q, 5.0, 1.2, [0.03], PLANE)[0])


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        (dict(tip_load=0.0), "tip_load"),
        (dict(tip_load=math.nan), "tip_load"),
        (dict(plane_depth=0.0), "plane_depth"),
        (dict(plane_depth=0.5), "plane_depth"),
        (dict(plane_depth=math.inf), "plane_depth"),
        (dict(observations=[]), "observations"),
        (dict(observations="abc"), "observations"),
        (dict(observations=[(0.030, 1e-3)]), "insertion depth"),
        (dict(observations=[(0.050, 1e-3), (0.300, 1e-3)]), "observation 2"),
        (dict(observations=[(0.050, math.nan)]), "shaft offset"),
        (dict(k1=20.0), "k1"),
        (dict(k1_bounds=(2.0, 1.0)), "k1_bounds"),
        (dict(start=(0.0, 1.0)), "start[0]"),
        (dict(start=(1.0, math.nan)), "start[1]"),
    ],
)
def test_bad_input_names_the_field(kwargs, needle):
    args = dict(model=MODEL, tip_load=Q, plane_depth=PLANE, observations=frames(5.0, 1.2, deepest=0.06))
    args.update(kwargs)
    with pytest.raises(ValueError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        identify_fixed_plane(**args)
