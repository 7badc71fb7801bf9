"""Lumped needle model (Rossa et al. §II–III) against independent oracles.

Oracles used here, none of which share code with the backward sweep:

* the continuous elastica (``needlebend.model.elastica``, adaptive ODE integration,
  itself checked against the literature in ``test_elastica.py``);
* a transcription of the paper's eqs. (2)–(4), (9)–(12) in the base frame,
  solved by a Newton iteration written in this file (:func:`paper_equilibrium`);
* the package's generic nonlinear solve of the full joint system
  (``solve_equilibrium_generic``, MINPACK);
* closed-form sums for the small-load (linear) limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from needlebend import LumpedModel, Needle, radius_of_curvature
from needlebend.model import elastica as el
from needlebend.model.lumped import solve_equilibrium_generic, shape_from_joint_angles

from conftest import PAPER_EI, PAPER_LENGTH

SCHEMES = ("paper", "hencky")
NS = (25, 50, 100, 200)
Q_PAPER = 1.47  # N
D_PAPER = 0.140  # m


# ----------------------------------------------------------------------------- oracles
def paper_equilibrium(n, length, ei, m, q, k0, k1, steps=8):
    """Rossa et al. eqs. (2)–(4), (9)–(12) at grid depth d = mℓ, transcribed literally.

    Joints i = 1 … n from the base; joint i at the proximal end of link i;
    Θ_j = Σ_{p≤j} θ_p; F = Q[sin Θ_n, −cos Θ_n] (eq. 10); τ_i = G_i·F with the
    Jacobian of eq. (3); joints n−m+1 … n are flexible with stiffness K + T_i,
    T_i = k0[ℓ(n−i+1)]^k1 (eq. 11), the others rigid. θ_i(K + T_i) = τ_i(θ)
    (eq. 12) is solved by Newton's method with a finite-difference Jacobian and
    load stepping. No small-angle approximation anywhere.

    Returns (u, v): joint positions eq. (4), index 0 the clamp, index n the tip,
    in the paper's sign convention (Q > 0 bends towards −v).
    """
    ell = length / n
    stiff = ei * n / length  # eq. (9)
    i = np.arange(1, n + 1)
    tissue = k0 * (ell * (n - i + 1)) ** k1  # eq. (11)
    flex = np.flatnonzero(i >= n - m + 1)
    kt = stiff + tissue[flex]

    def full(theta_f):
        theta = np.zeros(n)
        theta[flex] = theta_f
        return theta

    def torque(theta, load):
        big = np.cumsum(theta)
        fu, fv = load * math.sin(big[-1]), -load * math.cos(big[-1])  # eq. (10)
        s_tail = np.cumsum(np.sin(big)[::-1])[::-1]  # Σ_{j≥i} sin Θ_j
        c_tail = np.cumsum(np.cos(big)[::-1])[::-1]
        return -ell * s_tail * fu + ell * c_tail * fv  # eqs. (2)–(3)

    def residual(theta_f, load):
        return theta_f * kt - torque(full(theta_f), load)[flex]

    theta_f = np.zeros(flex.size)
    for step in range(1, steps + 1):
        load = q * step / steps
        for _ in range(100):
            r = residual(theta_f, load)
            h = 1e-7
            jac = np.empty((flex.size, flex.size))
            for col in range(flex.size):
                e = np.zeros(flex.size)
                e[col] = h
                jac[:, col] = (residual(theta_f + e, load) - residual(theta_f - e, load)) / (2 * h)
            delta = np.linalg.solve(jac, -r)
            theta_f = theta_f + delta
            if np.max(np.abs(delta)) < 1e-15 * max(1.0, np.max(np.abs(theta_f))):
                break
    assert np.max(np.abs(residual(theta_f, q))) < 1e-13 * max(1.0, abs(q) * length)
    big = np.cumsum(full(theta_f))
    u = np.concatenate([[0.0], np.cumsum(ell * np.cos(big))])  # eq. (4)
    v = np.concatenate([[0.0], np.cumsum(ell * np.sin(big))])
    return u, v


def hencky_weight_reference(depth, k, ell):
    """∫_0^d hat_k(s) ds / ℓ, hat_k the unit hat of half-width ℓ centred on s = kℓ."""

    def hat(s):
        return max(0.0, 1.0 - abs(s - k * ell) / ell)

    if depth <= 0:
        return 0.0
    pts = [p for p in ((k - 1) * ell, k * ell, (k + 1) * ell) if 0 < p < depth]
    return integrate.quad(hat, 0.0, depth, points=pts or None, epsabs=1e-15, epsrel=1e-12)[0] / ell


def model(needle, n=50, scheme="hencky"):
    return LumpedModel(needle, n_links=n, scheme=scheme)


def rel_errors(values, ref):
    return np.array([v / ref - 1.0 for v in values])


# ----------------------------------------------------------------------------- basics
def test_paper_joint_stiffness(paper_needle):
    # Rossa et al. §II-C, eq. (9): K = 3.93 N·m/rad (18 G needle), 2.45 (0.5 mm wire), n = 50
    assert model(paper_needle).joint_stiffness == pytest.approx(3.93, abs=0.005)
    wire = Needle(0.2, 200e9, 0.5e-3)
    assert model(wire).joint_stiffness == pytest.approx(2.45, abs=0.005)
    for n in (2, 7, 50, 333):
        m = model(paper_needle, n)
        assert m.joint_stiffness == pytest.approx(PAPER_EI * n / PAPER_LENGTH, rel=1e-14)
        assert m.link_length == pytest.approx(PAPER_LENGTH / n, rel=1e-15)


@pytest.mark.parametrize("k0,k1", [(0.0, 1.0), (3.0, 1.0), (12.5, 0.0), (0.7, 2.3)])
def test_tissue_stiffness_eq11(paper_needle, k0, k1):
    n = 50
    m = model(paper_needle, n)
    ell = PAPER_LENGTH / n
    t = m.tissue_stiffness(k0, k1)  # indexed from the tip: k = n − i + 1
    for i in range(1, n + 1):  # the paper's base-counted joint i
        assert t[n - i] == pytest.approx(k0 * (ell * (n - i + 1)) ** k1, rel=1e-14, abs=0)
    np.testing.assert_allclose(m.joint_arc_from_tip, ell * np.arange(1, n + 1), rtol=1e-15)


@pytest.mark.parametrize("n", [3, 10, 50])
def test_joint_weights_follow_documented_definitions(paper_needle, n):
    ell = PAPER_LENGTH / n
    depths = np.array([0.0, 0.3 * ell, ell, 1.5 * ell, 2.999 * ell, 0.5 * PAPER_LENGTH, 0.77 * PAPER_LENGTH, PAPER_LENGTH])
    paper = model(paper_needle, n, "paper").joint_weights(depths)
    hencky = model(paper_needle, n, "hencky").joint_weights(depths)
    assert paper.shape == hencky.shape == (depths.size, n)
    for a, d in enumerate(depths):
        for k in range(1, n + 1):
            assert paper[a, k - 1] == pytest.approx(min(1.0, max(0.0, d / ell - k + 1)), abs=1e-12)
            assert hencky[a, k - 1] == pytest.approx(hencky_weight_reference(d, k, ell), abs=1e-10)
    # weights at the paper's grid depths: joints 1 … m full, the hencky clamp joint counts half
    m = 2
    np.testing.assert_allclose(model(paper_needle, n, "paper").joint_weights(m * ell)[: m + 1], [1, 1, 0], atol=1e-12)
    np.testing.assert_allclose(model(paper_needle, n, "hencky").joint_weights(m * ell)[: m + 1], [1, 0.5, 0], atol=1e-12)


# ----------------------------------------------------------------------------- free space
@pytest.mark.parametrize("alpha", [0.5, 1.0, 2.0, 10.0])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_free_space_vs_elastica(paper_needle, alpha, scheme):
    load = alpha * PAPER_EI / PAPER_LENGTH**2
    v_ref, u_ref, a_ref = el.dead_load_cantilever(load, PAPER_LENGTH, PAPER_EI)
    shape = model(paper_needle, 50, scheme).free_space_deflection(load)
    err = shape.tip_deflection / v_ref - 1
    if scheme == "hencky":
        assert abs(err) < 1e-3
        assert shape.tip_angle == pytest.approx(a_ref, rel=1e-3)
        assert shape.axial[-1] == pytest.approx(u_ref, rel=1e-3)
    else:
        assert 0 < err < 0.05  # rectangle rule: too compliant by ~1/n
    assert shape.insertion_depth == PAPER_LENGTH
    np.testing.assert_allclose(np.hypot(np.diff(shape.axial), np.diff(shape.lateral)), PAPER_LENGTH / 50, rtol=1e-12)


@pytest.mark.parametrize("scheme,order", [("paper", 1), ("hencky", 2)])
@pytest.mark.parametrize("alpha", [1.0, 2.0, 10.0])
def test_free_space_convergence_order(paper_needle, scheme, order, alpha):
    load = alpha * PAPER_EI / PAPER_LENGTH**2
    v_ref = el.dead_load_cantilever(load, PAPER_LENGTH, PAPER_EI)[0]
    errs = rel_errors([model(paper_needle, n, scheme).free_space_deflection(load).tip_deflection for n in NS], v_ref)
    assert np.all(errs > 0)
    ratios = errs[:-1] / errs[1:]
    np.testing.assert_allclose(ratios, 2.0**order, rtol=0.06)


@pytest.mark.parametrize("n", [5, 50, 200])
def test_free_space_small_load_exact_sums(paper_needle, n):
    # linear limit: v = (Pℓ³/EI) Σ w_k k²; paper Σ_{k≤n} k², hencky the same with the clamp at ½
    load = 1e-7
    lin = load * PAPER_LENGTH**3 / (3 * PAPER_EI)
    paper = model(paper_needle, n, "paper").free_space_deflection(load).tip_deflection
    hencky = model(paper_needle, n, "hencky").free_space_deflection(load).tip_deflection
    assert paper == pytest.approx(lin * (1 + 1.5 / n + 0.5 / n**2), rel=1e-9)
    assert hencky == pytest.approx(lin * (1 + 0.5 / n**2), rel=1e-9)
    assert el.small_deflection(load, PAPER_LENGTH, PAPER_EI) == pytest.approx(lin, rel=1e-15)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("alpha", [0.3, 2.0, 8.0])
def test_free_space_sweep_vs_generic_solve(paper_needle, scheme, alpha):
    m = model(paper_needle, 50, scheme)
    load = alpha * PAPER_EI / PAPER_LENGTH**2
    sweep = m.free_space_deflection(load)
    theta = solve_equilibrium_generic(m, PAPER_LENGTH, load, kind="dead")
    generic = shape_from_joint_angles(m, theta, PAPER_LENGTH)
    assert sweep.tip_deflection == pytest.approx(generic.tip_deflection, rel=1e-9)
    assert sweep.tip_angle == pytest.approx(generic.tip_angle, rel=1e-9)
    np.testing.assert_allclose(sweep.lateral, generic.lateral, rtol=0, atol=1e-9 * abs(generic.tip_deflection))
    np.testing.assert_allclose(sweep.axial, generic.axial, rtol=0, atol=1e-9 * PAPER_LENGTH)


def test_free_space_odd_and_zero(paper_needle):
    m = model(paper_needle)
    up = m.free_space_deflection(0.49)
    down = m.free_space_deflection(-0.49)
    assert down.tip_deflection == pytest.approx(-up.tip_deflection, rel=1e-12)
    zero = m.free_space_deflection(0.0)
    assert zero.tip_deflection == 0.0 and zero.tip_angle == 0.0
    np.testing.assert_allclose(zero.axial, np.linspace(0, PAPER_LENGTH, 51), rtol=1e-13)


def test_free_space_bad_load(paper_needle):
    for bad in (math.nan, math.inf, -math.inf, "x"):
        with pytest.raises(ValueError, match="load"):
            model(paper_needle).free_space_deflection(bad)


def test_tip_load_beyond_the_limit_is_refused(paper_needle):
    """|Q|·L²/EI <= MAX_TIP_LOAD in every entry that takes a tip load; the limit itself is accepted."""
    from needlebend.model.lumped import MAX_TIP_LOAD

    m = model(paper_needle)
    limit = MAX_TIP_LOAD * PAPER_EI / PAPER_LENGTH**2
    assert m.max_tip_load == pytest.approx(limit, rel=1e-12)
    for q in (1.001 * limit, -1.001 * limit):
        for call in (
            lambda: m.tip_deflection(0.1, q, 1e3, 1.5),
            lambda: m.tip_deflection([0.05, 0.1], q, 1e3, 1.5),
            lambda: m.tip_path([0.05, 0.1], q, 1e3, 1.5),
            lambda: m.shape(0.1, q, 1e3, 1.5),
            lambda: m.depth_evaluator(0.1, 1.5)(q, 1e3),
        ):
            with pytest.raises(ValueError, match=r"tip_load must be in \[-"):
                call()
    assert np.isfinite(m.tip_deflection(0.1, limit, 1e3, 1.5))


# ----------------------------------------------------------------------------- tissue, k0 = 0
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("depth,q", [(0.14, 1.47), (0.1403, 1.47), (0.05, 0.8), (0.2, -1.0)])
def test_no_tissue_vs_follower_elastica_convergence(paper_needle, scheme, depth, q):
    order = 1 if scheme == "paper" else 2
    ref = el.follower_load_cantilever(q, depth, PAPER_EI)[0]
    errs = rel_errors([model(paper_needle, n, scheme).tip_deflection(depth, q, 0.0, 1.0) for n in NS], ref)
    assert np.all(errs > 0)
    np.testing.assert_allclose(errs[:-1] / errs[1:], 2.0**order, rtol=0.06)


def test_paper_case_paper_error_and_hencky_error(paper_needle):
    # 18 G, L = 200 mm, n = 50, Q = 1.47 N, d = 140 mm: issue #2 quotes ≈3.6 % for the paper's scheme
    ref = el.follower_load_cantilever(Q_PAPER, D_PAPER, PAPER_EI)[0]
    paper = model(paper_needle, 50, "paper").tip_deflection(D_PAPER, Q_PAPER, 0.0, 1.0)
    hencky = model(paper_needle, 50, "hencky").tip_deflection(D_PAPER, Q_PAPER, 0.0, 1.0)
    assert 0.03 < paper / ref - 1 < 0.045
    assert abs(hencky / ref - 1) < 1e-3


@pytest.mark.parametrize("scheme", SCHEMES)
def test_no_tissue_tip_position_and_angle_vs_elastica(paper_needle, scheme):
    lat_ref, ax_ref, ang_ref = el.follower_load_cantilever(Q_PAPER, D_PAPER, PAPER_EI)
    ang_err, ax_err = [], []
    for n in NS:
        m = model(paper_needle, n, scheme)
        s = m.shape(D_PAPER, Q_PAPER, 0.0, 1.0)
        ax, lat = m.tip_path([D_PAPER], Q_PAPER, 0.0, 1.0)
        ang_err.append(s.tip_angle / ang_ref - 1)
        ax_err.append(abs(ax[0] - (PAPER_LENGTH - D_PAPER) - ax_ref))
    ang_err, ax_err = np.abs(ang_err), np.array(ax_err)
    if scheme == "paper":
        np.testing.assert_allclose(ang_err[:-1] / ang_err[1:], 2.0, rtol=0.06)
    else:  # the tip angle (a trapezoid sum of M/EI) converges even faster than O(1/n²)
        assert ang_err[0] < 1e-4
        assert np.all(ang_err[:-1] / ang_err[1:] > 3.9)
    assert np.all(np.diff(ax_err) < 0)
    assert ax_err[-1] < (5e-3 if scheme == "paper" else 1e-5) * D_PAPER


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("m_grid", [1, 3, 20, 50])
def test_no_tissue_small_load_exact_sums(paper_needle, scheme, m_grid):
    n, q = 50, 1e-7
    ell = PAPER_LENGTH / n
    sum_k2 = m_grid * (m_grid + 1) * (2 * m_grid + 1) / 6
    if scheme == "hencky":
        sum_k2 -= m_grid**2 / 2
    v = model(paper_needle, n, scheme).tip_deflection(m_grid * ell, q, 0.0, 1.0)
    assert v == pytest.approx(q * ell**3 / PAPER_EI * sum_k2, rel=1e-9)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("depth", [0.0123, 0.0777, 0.14, 0.2])
def test_small_load_with_tissue_matches_linear_sum(paper_needle, scheme, depth):
    # linear limit of eq. (12): v = Q Σ_k w_k (kℓ)² / (K + k0 (kℓ)^k1), weights from their definition
    n, q, k0, k1 = 40, 1e-7, 25.0, 1.7
    ell = PAPER_LENGTH / n
    big_k = PAPER_EI * n / PAPER_LENGTH
    total = 0.0
    for k in range(1, n + 1):
        w = min(1.0, max(0.0, depth / ell - k + 1)) if scheme == "paper" else hencky_weight_reference(depth, k, ell)
        total += w * (k * ell) ** 2 / (big_k + k0 * (k * ell) ** k1)
    v = model(paper_needle, n, scheme).tip_deflection(depth, q, k0, k1)
    assert v == pytest.approx(q * total, rel=1e-8)


# ----------------------------------------------------------------------------- tissue, continuum limit
@pytest.mark.parametrize("k1", [0.0, 1.0, 1.5, 2.0, 3.0])
@pytest.mark.parametrize("depth", [0.14, 0.1403])
def test_tissue_continuum_limit(paper_needle, k1, depth):
    # with ℓ·k0 held fixed the chain tends to a beam of rigidity B(s) = EI + ℓ k0 s^k1
    c = 2 * PAPER_EI / depth**k1  # ℓ·k0, fixed as n grows: B = 3 EI at the entry point

    def rigidity(s):
        return PAPER_EI + c * s**k1

    ref = el.follower_load_cantilever(Q_PAPER, depth, rigidity)[0]
    for scheme, order in (("hencky", 2), ("paper", 1)):
        vals = []
        for n in NS:
            m = model(paper_needle, n, scheme)
            vals.append(m.tip_deflection(depth, Q_PAPER, c / m.link_length, k1))
        errs = rel_errors(vals, ref)
        np.testing.assert_allclose(errs[:-1] / errs[1:], 2.0**order, rtol=0.06)
        if scheme == "hencky":
            assert abs(errs[1]) < 1e-3


# ----------------------------------------------------------------------------- sweep vs oracles
CASES = [
    # depth, Q, k0, k1
    (0.140, 1.47, 0.0, 1.0),
    (0.140, 1.47, 40.0, 1.5),
    (0.1234, 1.47, 3.0, 0.5),
    (0.2, -0.8, 1000.0, 2.5),
    (0.004, 3.0, 5.0, 0.0),
    (0.0812, 0.3, 1.0, 1.0),
    (0.0573, 2.2, 200.0, 3.7),
    (0.19999, 5.0, 0.01, 1.0),
]


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("depth,q,k0,k1", CASES)
def test_sweep_vs_generic_solve(paper_needle, scheme, depth, q, k0, k1):
    m = model(paper_needle, 50, scheme)
    theta = solve_equilibrium_generic(m, depth, q, k0, k1)
    generic = shape_from_joint_angles(m, theta, depth)
    tip = m.tip_deflection(depth, q, k0, k1)
    assert tip == pytest.approx(generic.tip_deflection, rel=1e-9)
    shape = m.shape(depth, q, k0, k1)
    assert shape.tip_deflection == pytest.approx(tip, rel=1e-12)
    assert shape.tip_angle == pytest.approx(generic.tip_angle, rel=1e-9)
    np.testing.assert_allclose(shape.lateral, generic.lateral, rtol=0, atol=1e-9 * abs(tip))
    np.testing.assert_allclose(shape.axial, generic.axial, rtol=0, atol=1e-9 * PAPER_LENGTH)
    ax, lat = m.tip_path([depth], q, k0, k1)
    assert lat[0] == pytest.approx(tip, rel=1e-12)
    assert ax[0] == pytest.approx(shape.axial[-1], rel=1e-12)


@pytest.mark.parametrize("n,m_grid", [(50, 1), (50, 2), (50, 17), (50, 35), (50, 50), (12, 7)])
@pytest.mark.parametrize("q,k0,k1", [(1.47, 0.0, 1.0), (1.47, 20.0, 0.7), (-0.5, 500.0, 1.8), (3.0, 2.0, 2.0)])
def test_paper_scheme_is_seed_at_grid_depths(paper_needle, n, m_grid, q, k0, k1):
    ell = PAPER_LENGTH / n
    u, v = paper_equilibrium(n, PAPER_LENGTH, PAPER_EI, m_grid, q, k0, k1)
    mdl = model(paper_needle, n, "paper")
    depth = m_grid * ell
    # the package reports lateral positive along Q; the paper's eq. (10) pushes towards −v
    assert mdl.tip_deflection(depth, q, k0, k1) == pytest.approx(-v[-1], rel=1e-9)
    shape = mdl.shape(depth, q, k0, k1)
    np.testing.assert_allclose(shape.lateral, -v, rtol=0, atol=1e-9 * abs(v[-1]))
    np.testing.assert_allclose(shape.axial, u, rtol=0, atol=1e-10 * PAPER_LENGTH)
    # the depth as produced by float arithmetic lands on the grid as well
    depth_float = PAPER_LENGTH * m_grid / n
    assert mdl.tip_deflection(depth_float, q, k0, k1) == pytest.approx(-v[-1], rel=1e-9)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_shape_geometry(paper_needle, scheme):
    n = 50
    ell = PAPER_LENGTH / n
    m = model(paper_needle, n, scheme)
    for depth in (0.0, 0.3 * ell, 0.0333, 0.14, 0.2):
        s = m.shape(depth, Q_PAPER, 10.0, 1.2)
        assert s.axial.shape == s.lateral.shape == (n + 1,)
        assert s.axial[0] == 0.0 and s.lateral[0] == 0.0
        assert s.insertion_depth == pytest.approx(depth)
        np.testing.assert_allclose(np.hypot(np.diff(s.axial), np.diff(s.lateral)), ell, rtol=1e-12)
        # points at least one link proximal to the entry point are on the unbent axis
        arc_from_tip = ell * np.arange(n, -1, -1)
        outside = arc_from_tip >= depth + ell - 1e-12
        assert np.all(s.lateral[outside] == 0.0)
        np.testing.assert_allclose(s.axial[outside], PAPER_LENGTH - arc_from_tip[outside], rtol=1e-12)
        assert s.radius_of_curvature().shape == (n - 1,)
    assert m.tip_deflection(0.0, Q_PAPER, 10.0, 1.2) == 0.0


# ----------------------------------------------------------------------------- vectorisation
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k0,k1,q", [(0.0, 1.0, 1.47), (30.0, 1.5, 1.47), (1e4, 3.0, -2.0)])
def test_vectorised_equals_scalar(paper_needle, scheme, k0, k1, q):
    m = model(paper_needle, 50, scheme)
    ell = m.link_length
    depths = np.concatenate([np.linspace(0, PAPER_LENGTH, 97), ell * np.arange(0, 51), ell * (np.arange(0, 50) + 0.5)])
    vec = m.tip_deflection(depths, q, k0, k1)
    scal = np.array([m.tip_deflection(float(d), q, k0, k1) for d in depths])
    assert vec.shape == depths.shape
    np.testing.assert_allclose(vec, scal, rtol=1e-12, atol=1e-18)
    grid = depths[:96].reshape(8, 12)
    np.testing.assert_allclose(m.tip_deflection(grid, q, k0, k1), scal[:96].reshape(8, 12), rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(m.tip_deflection(list(depths[:5]), q, k0, k1), scal[:5], rtol=1e-12, atol=1e-18)
    ax, lat = m.tip_path(depths, q, k0, k1)
    np.testing.assert_allclose(lat, scal, rtol=1e-12, atol=1e-18)
    for d, a, la in zip(depths[::7], ax[::7], lat[::7]):
        s = m.shape(float(d), q, k0, k1)
        assert a == pytest.approx(s.axial[-1], rel=1e-12)
        assert la == pytest.approx(s.lateral[-1], rel=1e-12, abs=1e-18)
        assert a <= PAPER_LENGTH * (1 + 1e-15)


# ----------------------------------------------------------------------------- continuity
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k0,k1", [(0.0, 1.0), (50.0, 1.5)])
def test_continuous_in_depth(paper_needle, scheme, k0, k1):
    m = model(paper_needle, 50, scheme)
    ell = m.link_length
    joints = ell * np.arange(1, 50)
    # relative criterion from one link on (below, f ∝ d³ makes any smooth f fail it)
    probes = np.concatenate([joints, joints + 0.5 * ell, [0.0731, 0.1111]])
    for d in probes:
        f = m.tip_deflection(d, Q_PAPER, k0, k1)
        for dd in (d + 1e-9, d - 1e-9):
            g = m.tip_deflection(dd, Q_PAPER, k0, k1)
            assert abs(g - f) < 1e-6 * abs(f), (d, dd, f, g)
        # the vectorised path too
        fv, up, down = m.tip_deflection(np.array([d, d + 1e-9, d - 1e-9]), Q_PAPER, k0, k1)
        assert abs(up - fv) < 1e-6 * abs(fv) and abs(down - fv) < 1e-6 * abs(fv)
    # at the full length only the left neighbour exists
    f = m.tip_deflection(PAPER_LENGTH, Q_PAPER, k0, k1)
    assert abs(m.tip_deflection(PAPER_LENGTH - 1e-9, Q_PAPER, k0, k1) - f) < 1e-6 * f
    # within the first link: tends to 0 with the depth
    f_ell = m.tip_deflection(ell, Q_PAPER, k0, k1)
    for d in (0.5 * ell, 0.25 * ell):
        f, g = m.tip_deflection(d, Q_PAPER, k0, k1), m.tip_deflection(d + 1e-9, Q_PAPER, k0, k1)
        assert 0 < f < f_ell and abs(g - f) < 1e-6 * f_ell
    assert 0 < m.tip_deflection(1e-9, Q_PAPER, k0, k1) < 1e-6 * f_ell


@pytest.mark.parametrize("scheme", SCHEMES)
def test_no_staircase(paper_needle, scheme):
    # fine sweep: the steepest step is bounded by the slope over the last link, as
    # for a smooth increasing function; a staircase would put all growth at joints
    m = model(paper_needle, 50, scheme)
    ell = m.link_length
    h = ell / 40
    depths = np.arange(0, D_PAPER + h / 2, h)
    v = m.tip_deflection(depths, Q_PAPER, 0.0, 1.0)
    steps = np.diff(v)
    slope_end = (v[-1] - m.tip_deflection(D_PAPER - ell, Q_PAPER, 0.0, 1.0)) / ell
    assert np.all(steps > 0)
    assert steps.max() < 1.5 * slope_end * h
    # strictly between the neighbouring grid values at every midpoint
    for j in range(1, 35):
        lo, mid, hi = m.tip_deflection(np.array([j, j + 0.5, j + 1]) * ell, Q_PAPER, 0.0, 1.0)
        assert lo < mid < hi


# ----------------------------------------------------------------------------- monotonicity
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("depth", [0.03, 0.14, 0.2])
def test_monotone_in_k0(paper_needle, scheme, depth):
    m = model(paper_needle, 50, scheme)
    for k1 in (0.0, 1.0, 2.5):
        k0s = np.concatenate([[0.0], np.logspace(-3, 5, 33)])
        v = np.array([m.tip_deflection(depth, Q_PAPER, k0, k1) for k0 in k0s])
        assert np.all(v > 0)
        assert np.all(np.diff(v) < 0)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k0,k1", [(0.0, 1.0), (5.0, 1.0), (300.0, 2.0)])
def test_monotone_in_depth_and_load(paper_needle, scheme, k0, k1):
    m = model(paper_needle, 50, scheme)
    depths = np.linspace(0, PAPER_LENGTH, 401)
    v = m.tip_deflection(depths, Q_PAPER, k0, k1)
    assert v[0] == 0.0
    assert np.all(np.diff(v) > 0)
    # in Q: while the tip angle stays below ~π/2 (Q d²/EI <= 3). Beyond, the follower-loaded
    # needle curls back and the lateral tip position falls with Q -- so does the elastica's.
    for d in (0.02, 0.14, 0.2):
        loads = np.linspace(1e-3, 3.0 * PAPER_EI / d**2, 25)
        vq = [m.tip_deflection(d, q, k0, k1) for q in loads]
        assert np.all(np.diff(vq) > 0)


def test_lateral_falls_with_q_once_curled_like_the_elastica(paper_needle):
    # not a defect: the continuous follower-load cantilever does the same (tip angle > π/2)
    m = model(paper_needle, 200, "hencky")
    ref = [el.follower_load_cantilever(q, 0.2, PAPER_EI)[0] for q in (2.0, 3.0)]
    got = [m.tip_deflection(0.2, q, 0.0, 1.0) for q in (2.0, 3.0)]
    assert ref[1] < ref[0] and got[1] < got[0]
    np.testing.assert_allclose(got, ref, rtol=1e-3)


# ----------------------------------------------------------------------------- radius of curvature
def _circle_even_u(radius, h, u0, u1):
    u = np.arange(u0, u1 + h / 2, h)
    return u, radius - np.sqrt(radius**2 - u**2)


def test_radius_of_curvature_circle_bottom_second_order():
    # eq. (13) on a circle sampled at even u: where the slope vanishes the error is O(h²)
    radius = 0.1
    errs = []
    for h in (4e-3, 2e-3, 1e-3, 5e-4):
        u, v = _circle_even_u(radius, h, -0.02, 0.02)
        rho = radius_of_curvature(u, v, method="paper")
        centre = int(np.argmin(np.abs(u[1:-1])))
        assert abs(u[1:-1][centre]) < 1e-12
        errs.append(abs(rho[centre] / radius - 1))
    errs = np.array(errs)
    assert errs[-1] < 1e-4
    np.testing.assert_allclose(errs[:-1] / errs[1:], 4.0, rtol=0.05)


def test_radius_of_curvature_circle_converges():
    # away from zero slope eq. (13)'s one-sided slope makes the error O(h), still → 0
    radius = 0.1
    errs = []
    for h in (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4):
        u, v = _circle_even_u(radius, h, 0.0, 0.06)
        rho = radius_of_curvature(u, v, method="paper")
        errs.append(np.max(np.abs(rho / radius - 1)))
    errs = np.array(errs)
    assert errs[-1] < 5e-3
    np.testing.assert_allclose(errs[:-1] / errs[1:], 2.0, rtol=0.1)


def test_radius_of_curvature_seed_formula_is_first_order_off_the_bottom():
    # the paper's eq. (13) is only O(h) where the slope is not zero: errors halve, not quarter
    radius = 0.1
    errs = []
    for h in (2e-3, 1e-3, 5e-4):
        u, v = _circle_even_u(radius, h, 0.0, 0.06)
        errs.append(np.max(np.abs(radius_of_curvature(u, v, method="paper") / radius - 1)))
    assert 1.7 < errs[0] / errs[1] < 2.3 and 1.7 < errs[1] / errs[2] < 2.3


def test_radius_of_curvature_seed_formula_biased_on_equal_arc_points():
    # on points at equal arc length (how the joints lie) eq. (13) tends to R/cos²(φ), not R
    radius = 0.1
    phi = np.arange(0.0, 0.9, 1e-3)
    rho = radius_of_curvature(radius * np.sin(phi), radius * (1 - np.cos(phi)), method="paper")
    np.testing.assert_allclose(rho, radius / np.cos(phi[1:-1]) ** 2, rtol=5e-3)


@pytest.mark.parametrize("h", [2e-3, 1e-3, 5e-4])
def test_radius_of_curvature_circle_method_exact_on_circles(h):
    # the default (circle through three points) is exact whatever the spacing
    radius = 0.1
    u, v = _circle_even_u(radius, h, -0.02, 0.06)
    np.testing.assert_allclose(radius_of_curvature(u, v), radius, rtol=1e-9)
    phi = np.cumsum(np.random.default_rng(3).uniform(1e-3, 2e-2, 60))
    rho = radius_of_curvature(radius * np.sin(phi), radius * (1 - np.cos(phi)))
    np.testing.assert_allclose(rho, radius, rtol=1e-9)


def test_radius_of_curvature_of_chain_is_link_over_turn(paper_needle):
    # for the lumped chain the circle through three joints has radius ℓ / (2 sin(θ/2))
    m = model(paper_needle, 50, "hencky")
    s = m.shape(0.14, Q_PAPER, 1500.0, 1.5)
    link_angles = np.arctan2(np.diff(s.lateral), np.diff(s.axial))
    turn = np.diff(link_angles)
    rho = s.radius_of_curvature()
    flexible = turn > 0
    np.testing.assert_allclose(rho[flexible], m.link_length / (2 * np.sin(turn[flexible] / 2)), rtol=1e-7)
    with pytest.raises(ValueError, match="method"):
        s.radius_of_curvature("spline")


def test_radius_of_curvature_straight_and_validation():
    u = np.linspace(0, 0.1, 11)
    assert np.all(np.isinf(radius_of_curvature(u, 0.0 * u)))
    # a slanted line: the second difference is zero up to rounding
    assert np.all(radius_of_curvature(u, 0.3 * u + 0.01) > 1e9)
    with pytest.raises(ValueError):
        radius_of_curvature([0.0, 1.0], [0.0, 0.0])
    with pytest.raises(ValueError):
        radius_of_curvature([0.0, 1.0, 2.0], [0.0, 0.0])


def test_shape_radius_of_curvature_straight_outside_tissue(paper_needle):
    m = model(paper_needle, 50, "paper")
    s = m.shape(0.1, Q_PAPER, 0.0, 1.0)
    rho = s.radius_of_curvature()
    np.testing.assert_array_equal(rho, radius_of_curvature(s.axial, s.lateral))
    assert np.all(np.isinf(rho[:20]))  # the first 25 links are rigid and on the axis
    assert np.all(np.isfinite(rho[-20:])) and np.all(rho[-20:] > 0)


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("bad", [-1e-3, 0.2 + 1e-6, math.nan, math.inf, -math.inf])
def test_bad_depth(paper_needle, bad):
    m = model(paper_needle)
    for call in (
        lambda d: m.tip_deflection(d, Q_PAPER, 1.0, 1.0),
        lambda d: m.tip_deflection(np.array([0.1, d]), Q_PAPER, 1.0, 1.0),
        lambda d: m.tip_path([0.05, d], Q_PAPER, 1.0, 1.0),
        lambda d: m.shape(d, Q_PAPER, 1.0, 1.0),
        lambda d: m.depth_evaluator(d, 1.0),
    ):
        with pytest.raises(ValueError, match="depth"):
            call(bad)


@pytest.mark.parametrize("bad", [-1e-9, -5.0, math.nan, math.inf])
def test_bad_k0(paper_needle, bad):
    m = model(paper_needle)
    with pytest.raises(ValueError, match="k0"):
        m.tip_deflection(0.1, Q_PAPER, bad, 1.0)
    with pytest.raises(ValueError, match="k0"):
        m.tip_deflection(np.array([0.1, 0.12]), Q_PAPER, bad, 1.0)
    with pytest.raises(ValueError, match="k0"):
        m.shape(0.1, Q_PAPER, bad, 1.0)
    with pytest.raises(ValueError, match="k0"):
        m.depth_evaluator(0.1, 1.0)(Q_PAPER, bad)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_bad_tip_load_and_k1(paper_needle, bad):
    m = model(paper_needle)
    with pytest.raises(ValueError, match="tip_load"):
        m.tip_deflection(0.1, bad, 1.0, 1.0)
    with pytest.raises(ValueError, match="tip_load"):
        m.tip_deflection(np.array([0.1]), bad, 1.0, 1.0)
    with pytest.raises(ValueError, match="tip_load"):
        m.shape(0.1, bad, 1.0, 1.0)
    with pytest.raises(ValueError, match="k1"):
        m.tip_deflection(0.1, Q_PAPER, 1.0, bad)
    with pytest.raises(ValueError, match="k1"):
        m.tip_deflection(np.array([0.1]), Q_PAPER, 1.0, bad)


@pytest.mark.parametrize("n", [1, 0, -5, 2.5, 50.0, True, "50", None, 100_001])
def test_bad_n_links(paper_needle, n):
    with pytest.raises(ValueError, match="n_links"):
        LumpedModel(paper_needle, n_links=n)


@pytest.mark.parametrize("scheme", ["midpoint", "", "Paper", None])
def test_bad_scheme(paper_needle, scheme):
    with pytest.raises(ValueError, match="scheme"):
        LumpedModel(paper_needle, scheme=scheme)


def test_good_edge_inputs(paper_needle):
    m = LumpedModel(paper_needle, n_links=np.int64(2))
    assert m.tip_deflection(PAPER_LENGTH, Q_PAPER, 0.0, 1.0) > 0
    assert m.tip_deflection(0.0, Q_PAPER, 0.0, 1.0) == 0.0
    assert LumpedModel(paper_needle).scheme == "hencky"
    assert LumpedModel(paper_needle).n_links == 50


def test_dead_load_beyond_limit_is_refused(paper_needle):
    m = model(paper_needle, 50, "hencky")
    limit = 1e3 * paper_needle.flexural_rigidity / paper_needle.length**2
    assert m.free_space_deflection(0.99 * limit).tip_angle < math.pi / 2
    with pytest.raises(ValueError, match="load must be in"):
        m.free_space_deflection(1.01 * limit)


@pytest.mark.parametrize("k1", [-10.5, 10.5, math.inf])
def test_k1_outside_its_range_is_refused(paper_needle, k1):
    m = model(paper_needle, 50, "hencky")
    with pytest.raises(ValueError, match="k1"):
        m.tip_deflection(0.1, Q_PAPER, 1.0, k1)
    with pytest.raises(ValueError, match="k1"):
        m.tip_deflection(np.array([0.1, 0.12]), Q_PAPER, 1.0, k1)


def test_empty_depth_array_gives_empty_path(paper_needle):
    m = model(paper_needle, 50, "hencky")
    assert m.tip_deflection(np.array([]), Q_PAPER, 1.0, 1.0).shape == (0,)
    axial, lateral = m.tip_path([], Q_PAPER, 1.0, 1.0)
    assert axial.shape == lateral.shape == (0,)
    with pytest.raises(ValueError, match="k0"):
        m.tip_deflection(np.array([]), Q_PAPER, -1.0, 1.0)
