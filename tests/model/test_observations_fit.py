"""Observation sets, shapes, the reference axis and the fit over every point (model.observations/shapes/axis/fit).

Expected values come from the forward models (the lumped model with known
parameters, or the independent cut-path simulator), never from the fit's own
output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from needlebend import LumpedModel, identify
from needlebend.experiments.presets import PRESETS, nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.model.axis import fit_axis, rotate_frame
from needlebend.model.fit import fit_observations
from needlebend.model.observations import Observation, ObservationSet, ReferenceAxis, tracked_observations
from needlebend.model.shapes import shape_observations, to_bending_plane
from needlebend.model.needle import PAPER_NEEDLE

NEEDLE = PAPER_NEEDLE
MODEL = LumpedModel(NEEDLE)
L = NEEDLE.length
TRUE = dict(tip_load=2.0, k0=800.0, k1=1.5)
DEPTHS = (0.06, 0.08, 0.10, 0.12, 0.14)


def _model_shape(depth, n_points=50, q=TRUE["tip_load"], k0=TRUE["k0"], k1=TRUE["k1"]):
    """(axial, lateral) of the lumped model's shape at n points, axial in the tissue frame (0 at the entry)."""
    sh = MODEL.shape(depth, q, k0, k1)
    axial = np.linspace(-0.02, depth - 1e-3, n_points)
    return axial, np.interp(axial + L - depth, sh.axial, sh.lateral)


def _embed_3d(axial, lateral, rng, out_of_plane=None):
    """2-D (axial, lateral) points placed in 3-D with a random axis, entry and bending plane; and that axis."""
    rot = Rotation.random(random_state=rng).as_matrix()
    entry = rng.uniform(-0.1, 0.1, 3)
    u, n, w = rot[:, 0], rot[:, 1], rot[:, 2]
    off = np.zeros_like(axial) if out_of_plane is None else out_of_plane
    pts = entry + np.outer(axial, u) + np.outer(lateral, n) + np.outer(off, w)
    return pts, ReferenceAxis.make(entry, u), n


# ---------------------------------------------------------------------- round trips, lumped model as truth
def test_shapes_2d_give_back_q_k0_k1():
    obs = ObservationSet(tuple(Observation.shape(d, *_model_shape(d)) for d in DEPTHS))
    r = fit_observations(MODEL, obs)
    assert r.converged and not r.ill_conditioned
    assert r.tip_load == pytest.approx(TRUE["tip_load"], rel=1e-6)
    assert r.k0 == pytest.approx(TRUE["k0"], rel=1e-5)
    assert r.k1 == pytest.approx(TRUE["k1"], abs=1e-6)
    assert r.residual_rms < 1e-9
    assert r.details.tip_load_fitted and "determined" in r.details.verdict and "NOT" not in r.details.verdict


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shapes_3d_random_plane_give_back_q_k0_k1(seed):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=rng).as_matrix()
    entry = rng.uniform(-0.1, 0.1, 3)
    shapes = []
    for d in DEPTHS:
        a, v = _model_shape(d)
        shapes.append(entry + np.outer(a, rot[:, 0]) + np.outer(v, rot[:, 1]))
    obs, planar = shape_observations(DEPTHS, shapes, ReferenceAxis.make(entry, rot[:, 0]))
    assert planar.out_of_plane_max < 1e-12
    assert abs(planar.lateral_direction @ rot[:, 1]) == pytest.approx(1.0, abs=1e-9)
    r = fit_observations(MODEL, obs)
    assert r.tip_load == pytest.approx(TRUE["tip_load"], rel=1e-6)
    assert r.k0 == pytest.approx(TRUE["k0"], rel=1e-5)
    assert r.k1 == pytest.approx(TRUE["k1"], abs=1e-6)


def test_tip_observations_with_q_given_agree_with_identify():
    """An independent implementation: today's identify() on (depth, deflection) pairs."""
    depths = (0.05, 0.09, 0.13)
    pairs = [(d, MODEL.tip_deflection(d, 1.47, 500.0, 1.8) * (1 + 0.02 * (-1) ** j)) for j, d in enumerate(depths)]
    old = identify(MODEL, 1.47, pairs)
    new = fit_observations(MODEL, ObservationSet(tuple(Observation.tip(d, v) for d, v in pairs)), tip_load=1.47)
    assert new.k0 == pytest.approx(old.k0, rel=1e-5)
    assert new.k1 == pytest.approx(old.k1, abs=1e-5)
    np.testing.assert_allclose(new.residuals, old.residuals, rtol=0, atol=1e-8)  # 10 nm of 0.1 mm residuals


def test_tip_load_within_5_percent_from_three_frames():
    """Three tracked frames of a simulated insertion (the lumped model plus 20 µm noise), k1 given."""
    rng = np.random.default_rng(7)
    depths = np.array([0.06, 0.10, 0.14])
    truth = MODEL.tip_deflection(depths, **TRUE)
    obs = tracked_observations(depths, truth + rng.normal(0.0, 20e-6, 3), sd=20e-6)
    r = fit_observations(MODEL, obs, k1=TRUE["k1"])
    assert r.converged and not r.ill_conditioned
    assert abs(r.tip_load / TRUE["tip_load"] - 1.0) < 0.05
    assert r.details.parameter_sd["tip_load"] < 0.05
    assert "Q, k0 determined" in r.details.verdict


def test_one_frame_refuses_to_fit_the_tip_load():
    obs = ObservationSet((Observation.tip(0.04, 1e-3),))
    with pytest.raises(ValueError, match="fitting the tip load needs observations at two or more depths"):
        fit_observations(MODEL, obs, k1=1.5)
    # with Q given the same frame identifies k0, as today
    r = fit_observations(MODEL, obs, tip_load=1.47, k1=1.5)
    assert MODEL.tip_deflection(0.04, 1.47, r.k0, 1.5) == pytest.approx(1e-3, rel=1e-8)


def test_interval_covers_the_true_path_at_its_nominal_rate():
    """Monte Carlo: Q and k0 fitted from three noisy frames; the 90 % interval at 140 mm holds the truth ~90 % of the time."""
    rng = np.random.default_rng(11)
    depths = np.array([0.05, 0.08, 0.11])
    truth = MODEL.tip_deflection(depths, **TRUE)
    target = MODEL.tip_deflection(0.14, **TRUE)
    sd, hits, runs = 30e-6, 0, 120
    for _ in range(runs):
        obs = tracked_observations(depths, truth + rng.normal(0.0, sd, 3), sd=sd)
        r = fit_observations(MODEL, obs, k1=TRUE["k1"])
        lo, hi = r.tip_path_interval([0.14], None, 0.9)
        hits += bool(lo[0] <= target <= hi[0])
    assert 0.8 <= hits / runs <= 0.98


# ---------------------------------------------------------------------- the independent simulator
@pytest.fixture(scope="module")
def simulated():
    tissue = nominal_tissue(PRESETS["gelatin"])
    return simulate_insertion(NEEDLE, tissue, np.array([0.05, 0.08, 0.11, 0.14]))


def _sim_shapes(ins, rows, stride=4):
    out = []
    for j in rows:
        d = ins.depth[j]
        a = ins.shape_axial[j] - (L - d)  # tissue frame
        keep = a >= -0.01
        out.append((d, a[keep][::stride], ins.shape_lateral[j][keep][::stride]))
    return out


def test_simulator_shapes_2d_and_3d_fit_alike_and_predict_the_held_out_tip(simulated):
    """Simulate -> shapes (2-D; 3-D in a random plane) -> identify -> the simulator's shape and tip at 140 mm.

    The lumped model is not the simulator's physics (no inverse crime), so
    its parameters are not the simulator's: the test asks what a lab needs,
    the simulator's own shapes back and its tip at a depth not fitted.
    """
    fit_rows = _sim_shapes(simulated, [0, 1, 2])
    obs2 = ObservationSet(tuple(Observation.shape(d, a, v) for d, a, v in fit_rows))
    r2 = fit_observations(MODEL, obs2)
    assert r2.converged
    assert r2.residual_rms < 0.05 * np.max(np.abs(np.concatenate([v for _, _, v in fit_rows])))
    tip_true = simulated.tip_lateral[3]
    assert r2.tip_path(0.14) == pytest.approx(tip_true, rel=0.10)
    rng = np.random.default_rng(3)
    rot = Rotation.random(random_state=rng).as_matrix()
    entry = rng.uniform(-0.05, 0.05, 3)
    shapes3 = [entry + np.outer(a, rot[:, 0]) + np.outer(v, rot[:, 2]) for _, a, v in fit_rows]
    obs3, planar = shape_observations([d for d, _, _ in fit_rows], shapes3, ReferenceAxis.make(entry, rot[:, 0]))
    r3 = fit_observations(MODEL, obs3)
    assert planar.out_of_plane_rms < 1e-12
    # the same optimum up to the solver's tolerance in a flat valley; the same prediction
    assert r3.tip_load == pytest.approx(r2.tip_load, rel=1e-3)
    assert r3.k1 == pytest.approx(r2.k1, abs=1e-3)
    assert r3.tip_path(0.14) == pytest.approx(r2.tip_path(0.14), rel=1e-5)
    assert r3.residual_rms == pytest.approx(r2.residual_rms, rel=1e-4)


# ---------------------------------------------------------------------- axis
def test_fit_axis_recovers_a_noisy_straight_needle():
    rng = np.random.default_rng(5)
    u = np.array([0.6, 0.0, 0.8])
    e = np.array([0.01, 0.02, 0.03])
    s = np.linspace(0.0, 0.1, 40)
    pts = e + np.outer(s, u) + rng.normal(0.0, 50e-6, (40, 3))
    fit = fit_axis(pts, entry=e)
    assert np.degrees(math.acos(min(1.0, fit.axis.direction @ u))) < 0.1
    assert np.linalg.norm(fit.axis.entry - e) < 1e-4
    assert 30e-6 < fit.residual_rms < 80e-6
    assert fit_axis(pts[::-1]).axis.direction @ u < 0  # oriented from the first point to the last


def test_axis_tilt_is_fitted_and_reported():
    tilt = math.radians(0.8)
    shapes = []
    for d in DEPTHS[::2]:
        a, v = _model_shape(d)
        # measured from an axis turned by -tilt: the inverse of rotate_frame(tilt)
        c, s = math.cos(tilt), math.sin(tilt)
        shapes.append(Observation.shape(d, a * c - v * s, v * c + a * s))
    obs = ObservationSet(tuple(shapes))
    plain = fit_observations(MODEL, obs)
    tilted = fit_observations(MODEL, obs, fit_tilt=True)
    assert tilted.details.tilt == pytest.approx(tilt, abs=1e-7)
    assert tilted.k0 == pytest.approx(TRUE["k0"], rel=1e-4)
    assert tilted.residual_rms < 1e-8 < plain.residual_rms
    assert tilted.details.tilt_shift(0.14) == pytest.approx(0.14 * math.sin(tilt))
    a2, v2 = rotate_frame(*rotate_frame([0.1], [0.0], -tilt), tilt)
    assert a2[0] == pytest.approx(0.1) and v2[0] == pytest.approx(0.0, abs=1e-15)


# ---------------------------------------------------------------------- bad input
def test_a_shape_needs_three_finite_points_on_the_needle():
    with pytest.raises(ValueError, match="at least 3 points"):
        Observation.shape(0.1, [0.01, 0.02], [0.0, 1e-4])
    with pytest.raises(ValueError, match="must be finite"):
        Observation.shape(0.1, [0.01, 0.02, 0.03], [0.0, np.nan, 1e-4])
    obs = ObservationSet((Observation.shape(0.1, [0.02, 0.05, 0.13], [0.0, 1e-4, 3e-4]),))
    with pytest.raises(ValueError, match="beyond the needle"):
        fit_observations(MODEL, obs, tip_load=1.0)
    obs = ObservationSet((Observation.shape(0.1, [-0.15, 0.05, 0.09], [0.0, 1e-4, 3e-4]),))
    with pytest.raises(ValueError, match=r"beyond the needle: at depth 100 mm the needle spans axial \[-100, 100\] mm"):
        fit_observations(MODEL, obs, tip_load=1.0)
    with pytest.raises(ValueError, match="depth must be in"):
        fit_observations(MODEL, ObservationSet((Observation.tip(0.25, 1e-3),)), tip_load=1.0)


def test_a_non_planar_3d_shape_is_refused_not_flattened():
    rng = np.random.default_rng(2)
    a, v = _model_shape(0.1)
    twist = 2e-3 * np.sin(np.linspace(0, 3 * np.pi, a.size))  # 1.4 mm RMS out of any plane through the axis
    pts, axis, _ = _embed_3d(a, v, rng, out_of_plane=twist)
    with pytest.raises(ValueError, match=r"shape 1 is not planar: its points lie 1\.\d+ mm RMS"):
        to_bending_plane([pts], axis)
    # within a looser tolerance it passes, and the residual is reported
    planar = to_bending_plane([pts], axis, tolerance=5e-3)
    # the best plane turns a little to absorb part of the twist, never more than all of it
    assert 0.8 * np.sqrt(np.mean(twist**2)) < planar.out_of_plane_rms <= np.sqrt(np.mean(twist**2))
    with pytest.raises(ValueError, match="at least 3 points"):
        to_bending_plane([pts[:2]], axis)
    bad = pts.copy()
    bad[4, 1] = np.inf
    with pytest.raises(ValueError, match="point 5 is not"):
        to_bending_plane([bad], axis)


def test_depths_that_go_backwards_are_refused():
    with pytest.raises(ValueError, match="depths go backwards: frame 1 at 40.000 mm, frame 2 at 38.000 mm"):
        tracked_observations([0.02, 0.04, 0.038, 0.05], [1e-4, 2e-4, 2e-4, 3e-4])
    # jitter within max_backstep is kept; frames with NaN are left out
    obs = tracked_observations([0.02, 0.04, 0.0398, np.nan, 0.05], [1e-4, 2e-4, 2e-4, 3e-4, np.nan])
    assert len(obs) == 3


def test_sd_for_every_observation_or_none():
    with pytest.raises(ValueError, match="sd must be given for every observation or for none"):
        ObservationSet((Observation.tip(0.05, 1e-3, 1e-5), Observation.tip(0.08, 2e-3)))


def test_given_load_opposite_the_data_is_refused():
    obs = ObservationSet((Observation.tip(0.05, -1e-3), Observation.tip(0.08, -2e-3)))
    with pytest.raises(ValueError, match="side opposite the tip load"):
        fit_observations(MODEL, obs, tip_load=1.0)
    r = fit_observations(MODEL, obs, k1=1.5)  # Q fitted: its sign from the data
    assert r.tip_load < 0


def test_a_weakly_determined_tip_load_is_called_so():
    """Q = 4 N, k0 = 2000, k1 = 1: shapes that many (Q, k0) pairs fit almost alike, said in the verdict."""
    rng = np.random.default_rng(0)
    obs = []
    for d in DEPTHS:
        a, v = _model_shape(d, q=4.0, k0=2000.0, k1=1.0)
        obs.append(Observation.shape(d, a, v + rng.normal(0.0, 20e-6, a.size), 20e-6))
    r = fit_observations(MODEL, ObservationSet(tuple(obs)))
    sd = r.details.parameter_sd["tip_load"]
    assert sd > 0.1
    assert "poorly determined: Q" in r.details.verdict
    assert abs(math.log(r.tip_load / 4.0)) < 3 * sd  # the truth within 3 SD of the fitted value


def test_fixed_plane_observations_agree_with_identify_fixed_plane():
    """An independent implementation: today's identify_fixed_plane on (insertion depth, shaft offset) pairs."""
    from needlebend.model.identification import identify_fixed_plane, shaft_at_plane

    plane, depths = 0.05, np.array([0.05, 0.07, 0.09, 0.11, 0.13])
    offsets = shaft_at_plane(MODEL, 1.47, 600.0, 1.8, depths, plane)
    old = identify_fixed_plane(MODEL, 1.47, plane, list(zip(depths, offsets)))
    obs = tracked_observations(depths, offsets, plane_depth=plane)
    assert [o.kind for o in obs] == ["plane"] * 5
    new = fit_observations(MODEL, obs, tip_load=1.47)
    for r in (old, new):
        assert r.k0 == pytest.approx(600.0, rel=1e-5)
        assert r.k1 == pytest.approx(1.8, abs=1e-6)


def test_interval_on_the_load_bound_is_computed():
    """Shapes that a huge Q with a huge k0 fit as well (k1 near 0): Q ends on its bound, the interval still comes."""
    rng = np.random.default_rng(0)
    obs = []
    for d in DEPTHS:
        a, v = _model_shape(d, q=1.5, k0=50.0, k1=0.2)
        obs.append(Observation.shape(d, a, v + rng.normal(0.0, 20e-6, a.size), 20e-6))
    r = fit_observations(MODEL, ObservationSet(tuple(obs)), k1=0.2)
    lo, hi = r.tip_path_interval([0.1, 0.14], None)
    path = r.tip_path([0.1, 0.14])
    assert np.all(lo <= path) and np.all(path <= hi)
    if r.details.at_bound:
        assert not r.converged and "at the bound of its range: Q" in r.details.verdict
