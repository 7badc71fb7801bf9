"""Virtual sensor (Lehmann et al. §II): closed forms, statics round trips, an
independently solved beam, the l_in -> 0 and pre-contact handling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_bvp

from needlebend.sensing import virtual_sensor as vs
from needlebend.model.needle import PAPER_NEEDLE, Needle
from needlebend.sensing.synthetic import DISTRIBUTIONS, synthetic_recording

L = 0.2
EI = PAPER_NEEDLE.flexural_rigidity  # the paper's 18 G needle
MODEL_NUMBERS = (1, 2, 3)


def run(force, moment, s, model, c=0.0, exact=False, **kw):
    return vs.estimate_tip_deflection(
        force, moment, s, model=model, needle_length=L, flexural_rigidity=EI, sensor_offset=c, exact_loads=exact, **kw
    )


# ---------------------------------------------------------------------- closed forms
def test_seed_needle_second_moment_matches_paper():
    assert EI / 200e9 == pytest.approx(7.86e-14, rel=1e-3)  # Lehmann et al. §III


def test_point_load_hand_value():
    # F = 2 N at a = 0.1 m, L = 0.2 m, EI = 0.02: 2·0.01·0.5/0.12
    assert vs.point_load_tip_deflection(2.0, 0.1, 0.2, 0.02) == pytest.approx(2 * 0.01 * 0.5 / 0.12, rel=1e-15)


def test_point_load_at_tip_is_eq_11():
    assert vs.point_load_tip_deflection(0.7, L, L, EI) == pytest.approx(0.7 * L**3 / (3 * EI), rel=1e-14)


@pytest.mark.parametrize(
    ("shape", "factor"),
    [("uniform", 1 / 8), ("triangular-entry", 1 / 15), ("triangular-tip", 11 / 60), ("point-tip", 1 / 3)],
)
def test_full_length_distributed_loads_are_textbook(shape, factor):
    # uniform q over L: qL⁴/8EI = F L³/8EI; triangles: FL³/15EI, 11FL³/60EI
    f = 1.3
    got = vs.distributed_load_tip_deflection(f, L, L, EI, shape)
    assert got == pytest.approx(factor * f * L**3 / EI, rel=1e-13)


def test_zero_length_distribution_is_a_tip_load():
    for shape in vs.LOAD_SHAPES:
        assert vs.distributed_load_tip_deflection(1.0, 0.0, L, EI, shape) == pytest.approx(L**3 / (3 * EI))


def test_closed_form_input_checks():
    with pytest.raises(ValueError, match=r"position must be in \[0, 0.2\] m, the cantilever \(got 0.3 at sample 0\)"):
        vs.point_load_tip_deflection(1.0, 0.3, L, EI)
    with pytest.raises(ValueError, match="shape must be one of"):
        vs.distributed_load_tip_deflection(1.0, 0.1, L, EI, "sinus")
    with pytest.raises(ValueError, match=r"inserted_length must be in \[0, 0.2\] m, the cantilever \(got -0.1 at sample 0\)"):
        vs.distributed_load_tip_deflection(1.0, -0.1, L, EI, "uniform")
    with pytest.raises(ValueError, match="flexural_rigidity must be > 0"):
        vs.point_load_tip_deflection(1.0, 0.1, L, 0.0)


def test_models_table():
    assert (vs.MODELS[1].centroid_1, vs.MODELS[1].centroid_2) == pytest.approx((1 / 3, 2 / 3))
    assert (vs.MODELS[2].centroid_1, vs.MODELS[2].centroid_2) == pytest.approx((1 / 3, 1.0))
    assert (vs.MODELS[3].centroid_1, vs.MODELS[3].centroid_2) == pytest.approx((1 / 2, 1.0))


@pytest.mark.parametrize("model", MODEL_NUMBERS)
def test_point_variant_is_eqs_8_to_14(model):
    """δ = δ_2 − δ_1 from the textbook point-load formula at l_1, l_2 (eqs. 3–4, 8–14)."""
    s, c = 0.09, 0.015
    f1, f2 = 0.8, 0.45
    fr, mr = vs.base_reaction(f1, f2, s, model=model, needle_length=L, sensor_offset=c)
    m = vs.MODELS[model]
    l1 = (L - s) + m.centroid_1 * s
    l2 = (L - s) + m.centroid_2 * s
    expect = f2 * l2**2 * (3 * L - l2) / (6 * EI) - f1 * l1**2 * (3 * L - l1) / (6 * EI)
    r = run(fr, mr, s, model, c)
    assert float(r.tip_deflection) == pytest.approx(expect, rel=1e-12)
    assert float(r.position_1) == pytest.approx(l1) and float(r.position_2) == pytest.approx(l2)


# ---------------------------------------------------------------------- balances and the paper's sign slip
def test_loads_satisfy_balances_1_and_2():
    rng = np.random.default_rng(3)
    fr, mr = rng.normal(0, 0.3, 50), rng.normal(0, 0.01, 50)
    s = rng.uniform(0.01, L, 50)
    c = 0.02
    for model in MODEL_NUMBERS:
        r = run(fr, mr, s, model, c)
        np.testing.assert_allclose(r.load_1 - r.load_2, fr, atol=1e-12)  # (2)
        np.testing.assert_allclose(r.load_1 * (r.position_1 + c) - r.load_2 * (r.position_2 + c), mr, atol=1e-12)  # (1)


def test_seed_eqs_5_6_read_literally_violate_eq_2_and_are_the_loads_along_y():
    """The paper's (5)–(6) as printed: F_1,t = (F_R(l_2+c) − M_R)/(l_1 − l_2), F_2,t = −F_R − F_1,t."""
    model, s, c = 1, 0.1, 0.01
    f1, f2 = 0.9, 0.4
    fr, mr = vs.base_reaction(f1, f2, s, model=model, needle_length=L, sensor_offset=c)
    l1, l2 = L - s + s / 3, L - s + 2 * s / 3
    paper_f1 = (fr * (l2 + c) - mr) / (l1 - l2)
    seed_f2 = -fr - paper_f1
    # literal reading breaks the force balance (2): F_1 − F_2 = F_R
    assert abs((paper_f1 - seed_f2) - fr) > 0.1
    # they are the loads as components along +y: f_1 = −F_1, f_2 = +F_2
    assert paper_f1 == pytest.approx(-f1, rel=1e-12)
    assert seed_f2 == pytest.approx(f2, rel=1e-12)
    r = run(fr, mr, s, model, c)
    assert float(r.load_1) == pytest.approx(f1, rel=1e-12)
    assert float(r.load_2) == pytest.approx(f2, rel=1e-12)


@settings(max_examples=150, deadline=None)
@given(
    model=st.sampled_from(MODEL_NUMBERS),
    exact=st.booleans(),
    s=st.floats(0.002, L),
    c=st.floats(0.0, 0.05),
    f1=st.floats(-3.0, 3.0),
    f2=st.floats(-3.0, 3.0),
)
def test_round_trip_loads_to_base_to_model(model, exact, s, c, f1, f2):
    """loads → F_R, M_R at A → model → the same loads and the forward deflection."""
    fr, mr = vs.base_reaction(f1, f2, s, model=model, needle_length=L, sensor_offset=c)
    r = run(fr, mr, s, model, c, exact, min_inserted_length=1e-3)
    scale = 1e-12 * (1 + abs(f1) + abs(f2)) * (L / s)
    assert float(r.load_1) == pytest.approx(f1, abs=scale)
    assert float(r.load_2) == pytest.approx(f2, abs=scale)
    fwd = vs.load_tip_deflection(f1, f2, s, model=model, needle_length=L, flexural_rigidity=EI, exact_loads=exact)
    assert float(r.tip_deflection) == pytest.approx(float(fwd), abs=1e-12 * (1 + abs(f1) + abs(f2)))
    assert int(r.flags) == 0


@settings(max_examples=60, deadline=None)
@given(model=st.sampled_from(MODEL_NUMBERS), exact=st.booleans(), k=st.floats(-5, 5), s=st.floats(1e-6, L))
def test_linear_in_force_and_moment(model, exact, k, s):
    a = run(0.3, 0.01, s, model, 0.01, exact)
    b = run(0.3 * k, 0.01 * k, s, model, 0.01, exact)
    assert float(b.tip_deflection) == pytest.approx(k * float(a.tip_deflection), abs=1e-12)


def test_sensor_offset_moves_the_moment_only():
    f1, f2, s = 0.6, 0.5, 0.1
    for model in MODEL_NUMBERS:
        fr0, mr0 = vs.base_reaction(f1, f2, s, model=model, needle_length=L, sensor_offset=0.0)
        fr1, mr1 = vs.base_reaction(f1, f2, s, model=model, needle_length=L, sensor_offset=0.03)
        assert fr0 == fr1
        assert mr1 - mr0 == pytest.approx(0.03 * fr0)
        # using the wrong offset must change the answer (the test can fail)
        good = run(fr1, mr1, s, model, 0.03)
        wrong = run(fr1, mr1, s, model, 0.0)
        assert float(good.load_1) == pytest.approx(f1)
        assert abs(float(wrong.load_1) - f1) > 0.01


# ---------------------------------------------------------------------- exact distributed loads
def _bvp_tip(q, f_tip, s, tol=1e-9):
    """Independent tip deflection: EI v'''' = q on [0, L], clamped at 0, free at L, tip force f_tip.

    Two segments (outside / inside the tissue) mapped onto t ∈ [0, 1] so the
    load's jump at the entry point sits on the segment boundary.
    """
    e = L - s

    def f(t, y):
        z = e + s * t
        return np.vstack([e * y[1], e * y[2], e * y[3], np.zeros_like(t), s * y[5], s * y[6], s * y[7], s * q(z) / EI])

    def bc(ya, yb):
        return np.array(
            [ya[0], ya[1], yb[6], yb[7] + f_tip / EI, yb[0] - ya[4], yb[1] - ya[5], yb[2] - ya[6], yb[3] - ya[7]]
        )

    t = np.linspace(0.0, 1.0, 51)
    sol = solve_bvp(f, bc, t, np.zeros((8, t.size)), tol=tol, max_nodes=100_000)
    assert sol.success, sol.message
    return float(sol.sol(1.0)[4])


def _density(shape, s):
    e = L - s
    return {
        "triangular-entry": lambda z: 2 * (L - z) / s**2,
        "triangular-tip": lambda z: 2 * (z - e) / s**2,
        "uniform": lambda z: np.full_like(z, 1.0 / s),
    }[shape]


@pytest.mark.parametrize("model", MODEL_NUMBERS)
@pytest.mark.parametrize("s", [0.03, 0.12, 0.2])
def test_exact_variant_matches_solve_bvp(model, s):
    """A beam solved numerically under the model's distributed loads has the exact variant's tip deflection."""
    m = vs.MODELS[model]
    f1, f2, c = 0.75, 0.5, 0.01
    d1 = _density(m.shape_1, s)
    if m.shape_2 == "point-tip":
        q = lambda z: -f1 * d1(z)  # noqa: E731  F_1 acts along −y
        f_tip = f2
    else:
        d2 = _density(m.shape_2, s)
        q = lambda z: -f1 * d1(z) + f2 * d2(z)  # noqa: E731
        f_tip = 0.0
    truth = _bvp_tip(q, f_tip, s)
    fr, mr = vs.base_reaction(f1, f2, s, model=model, needle_length=L, sensor_offset=c)
    exact = run(fr, mr, s, model, c, exact=True)
    point = run(fr, mr, s, model, c, exact=False)
    assert float(exact.tip_deflection) == pytest.approx(truth, rel=1e-7, abs=1e-10)
    # and the paper's point-load substitution is measurably different
    assert abs(float(point.tip_deflection) - truth) > 1e-5


@pytest.mark.parametrize("shape", ["triangular-entry", "triangular-tip", "uniform"])
def test_distributed_closed_form_matches_solve_bvp(shape):
    s = 0.08
    truth = _bvp_tip(lambda z: 1.1 * _density(shape, s)(z), 0.0, s)
    assert float(vs.distributed_load_tip_deflection(1.1, s, L, EI, shape)) == pytest.approx(truth, rel=1e-7)


@pytest.mark.parametrize(("shape", "gap"), [("triangular-entry", 14 / 135), ("triangular-tip", 17 / 270), ("uniform", 1 / 8)])
def test_point_substitution_gap_is_jensen_term(shape, gap):
    """exact − point-at-centroid = F (E[w³] − E[w]³)/(6EI) = gap · F s³/(6EI)."""
    s, f = 0.11, 0.9
    e_w = vs.LOAD_SHAPES[shape][0] * s
    exact = vs.distributed_load_tip_deflection(f, s, L, EI, shape)
    point = vs.point_load_tip_deflection(f, L - e_w, L, EI)
    assert exact - point == pytest.approx(gap * f * s**3 / (6 * EI), rel=1e-10)


# ---------------------------------------------------------------------- insertion phase and l_in -> 0
@pytest.mark.parametrize("model", MODEL_NUMBERS)
@pytest.mark.parametrize("exact", [False, True])
def test_before_contact_free_unloaded_needle(model, exact):
    r = run([0.2, -0.1, 0.05], [0.01, 0.02, -0.003], [-0.01, -1e-9, 0.0], model, exact=exact)
    assert np.all(r.tip_deflection == 0.0)
    assert np.all(r.load_1 == 0.0) and np.all(r.load_2 == 0.0)
    assert np.all(r.flags == vs.FLAG_NOT_INSERTED)
    assert r.not_inserted.all() and not r.ill_conditioned.any()


@pytest.mark.parametrize("model", MODEL_NUMBERS)
@pytest.mark.parametrize("exact", [False, True])
def test_tiny_inserted_length_is_finite_flagged_and_continuous(model, exact):
    fr, mr, c = 0.12, 0.03, 0.01
    s = np.array([5e-324, 1e-300, 1e-15, 1e-9, 1e-6, 5e-4, 2e-3])
    with np.errstate(divide="raise", over="raise", invalid="raise"):  # no 1/0, no overflow, no NaN
        r = run(np.full(s.size, fr), np.full(s.size, mr), s, model, c, exact, min_inserted_length=1e-3)
    for arr in (r.tip_deflection, r.load_1, r.load_2, r.position_1, r.position_2):
        assert np.all(np.isfinite(arr))
    assert np.all(r.flags[:-1] == vs.FLAG_ILL_CONDITIONED) and r.flags[-1] == 0
    # the deflection tends to that of a tip force −F_R and a tip couple
    limit = -fr * L**3 / (3 * EI) - (mr - fr * (L + c)) * L**2 / (2 * EI)
    np.testing.assert_allclose(r.tip_deflection[:4], limit, rtol=1e-9)
    assert abs(r.tip_deflection[5] - limit) < 1e-3 * abs(limit) + 1e-6
    # floored loads are bounded by |F_R (l2+c) − M_R| / ((b − a)·min_inserted_length) + |F_R|
    m = vs.MODELS[model]
    bound = (abs(fr) * (L + c) + abs(mr)) / ((m.centroid_2 - m.centroid_1) * 1e-3) + abs(fr)
    assert np.all(np.abs(r.load_1) <= bound) and np.all(np.abs(r.load_2) <= bound)


def test_deflection_exact_for_small_but_unflagged_lengths():
    """Below min_inserted_length only the loads are floored; the deflection keeps the true l_in."""
    fr, mr, s = 0.1, 0.02, 4e-4
    a = run(fr, mr, s, 2, min_inserted_length=1e-3)
    b = run(fr, mr, s, 2, min_inserted_length=1e-4)
    assert int(a.flags) == vs.FLAG_ILL_CONDITIONED and int(b.flags) == 0
    assert float(a.tip_deflection) == float(b.tip_deflection)
    assert float(b.load_1) == pytest.approx(float(a.load_1) * 1e-3 / 4e-4, rel=1e-12)


def test_inserted_length_beyond_needle_raises_with_sample():
    with pytest.raises(ValueError, match=r"inserted_length must be <= the needle length 0.2 m \(got 0.25 m at sample 2\)"):
        run([0, 0, 0], [0, 0, 0], [0.1, 0.2, 0.25], 3)


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"model": 4}, "model must be one of 1, 2, 3"),
        ({"model": "x"}, "model must be one of 1, 2, 3"),
        ({"model": True}, "model must be one of 1, 2, 3"),
        ({"model": 2.5}, "model must be one of 1, 2, 3"),
        ({"needle_length": 0.0}, "needle_length must be > 0"),
        ({"flexural_rigidity": -1.0}, "flexural_rigidity must be > 0"),
        ({"sensor_offset": math.nan}, r"sensor_offset must be a finite number in \[0, 1\] m \(got nan\)"),
        ({"sensor_offset": -0.005}, r"sensor_offset must be in \[0, 1\] m \(got -0.005\)"),
        ({"min_inserted_length": 0.0}, "min_inserted_length must be > 0"),
    ],
)
def test_input_errors(kw, msg):
    args = {"model": 3, "needle_length": L, "flexural_rigidity": EI}
    args.update(kw)
    with pytest.raises(ValueError, match=msg):
        vs.estimate_tip_deflection([0.1], [0.01], [0.05], **args)


def test_non_finite_and_mismatched_samples():
    with pytest.raises(ValueError, match=r"force must be finite \(got nan at sample 1\)"):
        run([0.1, math.nan], [0.0, 0.0], [0.1, 0.1], 1)
    with pytest.raises(ValueError, match="same number of samples"):
        run([0.1, 0.2], [0.0, 0.0, 0.0], [0.1, 0.1], 1)


def test_broadcast_and_shapes():
    r = run(0.1, 0.01, np.linspace(0.01, 0.1, 12).reshape(3, 4), 3)
    assert r.tip_deflection.shape == (3, 4) and r.flags.shape == (3, 4)
    r0 = run(0.1, 0.01, 0.05, 3)
    assert np.ndim(r0.tip_deflection) == 0


# ---------------------------------------------------------------------- synthetic recordings
@pytest.mark.parametrize(("distribution", "model"), [("two-triangular", 1), ("triangular", 2), ("uniform", 3)])
def test_exact_variant_recovers_its_own_distribution(distribution, model):
    rec = synthetic_recording(distribution=distribution, force_noise=0.0, moment_noise=0.0, sensor_offset=0.012)
    r = vs.estimate_tip_deflection(
        rec.force, rec.moment, rec.depth, model=model, needle_length=rec.needle_length,
        flexural_rigidity=rec.flexural_rigidity, sensor_offset=rec.sensor_offset, exact_loads=True,
    )
    np.testing.assert_allclose(r.tip_deflection, rec.true_deflection, atol=1e-12)
    inside = rec.depth > 1e-3
    np.testing.assert_allclose(r.load_1[inside], rec.load_1[inside], rtol=1e-9)
    np.testing.assert_allclose(r.load_2[inside], rec.load_2[inside], rtol=1e-9)


def test_point_variant_is_biased_on_its_own_distribution():
    rec = synthetic_recording(distribution="uniform", force_noise=0.0, moment_noise=0.0)
    r = run(rec.force, rec.moment, rec.depth, 3)
    err = rec.true_deflection - r.tip_deflection
    assert err[-1] < -1e-4  # the point load over-estimates: it misses F_1·s³/(48EI)
    s = rec.depth[-1]
    assert err[-1] == pytest.approx(-rec.load_1[-1] * s**3 / (48 * EI), rel=1e-9)


def test_synthetic_generator_statics():
    for dist in DISTRIBUTIONS:
        rec = synthetic_recording(distribution=dist, force_noise=0.0, moment_noise=0.0, force_bias=0.01, moment_bias=-0.002)
        np.testing.assert_allclose(rec.force - rec.true_force, 0.01)
        np.testing.assert_allclose(rec.moment - rec.true_moment, -0.002)
        np.testing.assert_allclose(rec.true_force, rec.load_1 - rec.load_2, atol=1e-15)
        pre = rec.depth <= 0
        assert pre.any() and np.all(rec.true_deflection[pre] == 0)
        assert rec.true_deflection[-1] == pytest.approx(0.02)
