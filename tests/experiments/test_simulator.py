"""Ground-truth insertion simulator: closed-form oracles, convergence, presets, variability."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from needlebend import Needle
from needlebend.model import elastica as el
from needlebend.experiments.simulator import (
    Layer,
    SolverSettings,
    Tissue,
    foundation_for_curvature,
    simulate_insertion,
    steady_curvature,
)
from needlebend.experiments.presets import PRESETS, calibrate_foundation, nominal_tissue, sample_tissue

from conftest import PAPER_EI, PAPER_LENGTH

NEEDLE = Needle(PAPER_LENGTH, 200e9, 0.635e-3, 0.5e-3)


# ---------------------------------------------------------------------- no tissue: the cantilever
@pytest.mark.parametrize("tip_force", ["dead", "follower"])
def test_no_tissue_small_load_is_pl3_over_3ei(tip_force):
    q = 1e-4 * PAPER_EI / PAPER_LENGTH**2
    ins = simulate_insertion(NEEDLE, Tissue.homogeneous(0.0, q), [0.1, 0.2], tip_force=tip_force)
    lin = q * PAPER_LENGTH**3 / (3 * PAPER_EI)
    assert ins.tip_lateral[-1] == pytest.approx(lin, rel=2e-5)
    assert ins.tip_angle[-1] == pytest.approx(q * PAPER_LENGTH**2 / (2 * PAPER_EI), rel=2e-5)
    # the clamp carries the whole load: base moment Q·L, lateral load Q
    assert ins.base_moment[-1] == pytest.approx(q * PAPER_LENGTH, rel=1e-6)
    assert ins.base_lateral_load[-1] == pytest.approx(q, rel=1e-9)


@pytest.mark.parametrize("alpha", [1.0, 2.0])
def test_no_tissue_large_deflection_matches_the_elastica(alpha):
    """Geometrically exact: Bisshopp & Drucker (dead load) and the follower-load elastica."""
    q = alpha * PAPER_EI / PAPER_LENGTH**2
    tissue = Tissue.homogeneous(0.0, q)
    dead = simulate_insertion(NEEDLE, tissue, [0.2], tip_force="dead")
    v, u, angle = el.dead_load_cantilever(q, PAPER_LENGTH, PAPER_EI)
    assert dead.tip_lateral[-1] == pytest.approx(v, rel=2e-5)
    assert dead.tip_axial[-1] == pytest.approx(u, rel=2e-5)
    assert dead.tip_angle[-1] == pytest.approx(angle, rel=2e-5)
    fol = simulate_insertion(NEEDLE, tissue, [0.2], tip_force="follower")
    vf, uf, af = el.follower_load_cantilever(q, PAPER_LENGTH, PAPER_EI)
    assert fol.tip_lateral[-1] == pytest.approx(vf, rel=2e-5)
    assert fol.tip_angle[-1] == pytest.approx(af, rel=2e-5)
    # a linear beam would be far off here: the test can tell
    assert abs(dead.tip_lateral[-1] - q * PAPER_LENGTH**3 / (3 * PAPER_EI)) > 0.05 * v


def test_beam_column_dead_axial_compression():
    """Cantilever under axial compression P and lateral Q: δ = (Q/P)(tan μL/μ − L), μ = √(P/EI)."""
    p = 0.5 * (math.pi / 2) ** 2 * PAPER_EI / PAPER_LENGTH**2  # half the Euler load
    q = 1e-3
    tissue = Tissue((Layer(0.0, 0.0, q, p, 0.0),))
    ins = simulate_insertion(NEEDLE, tissue, [0.2], tip_force="dead")
    mu = math.sqrt(p / PAPER_EI)
    closed = q / p * (math.tan(mu * PAPER_LENGTH) / mu - PAPER_LENGTH)
    assert ins.tip_lateral[-1] == pytest.approx(closed, rel=2e-4)
    assert closed > 1.5 * q * PAPER_LENGTH**3 / (3 * PAPER_EI)  # compression matters
    assert ins.base_axial_force[-1] == pytest.approx(p, rel=1e-6)


# ---------------------------------------------------------------------- straight foundation: Hetényi
def _hetenyi_partial(q, k, ei, length, depth):
    """Tip deflection and base moment of a clamped beam, free over L − d, on a Winkler
    foundation over the last d, dead tip load q (linear theory, closed-form general solution)."""
    a = length - depth
    beta = (k / (4 * ei)) ** 0.25
    lam = [beta * (1 + 1j), beta * (-1 + 1j)]  # growing (shifted to the tip), decaying

    def basis(x, n):
        """n-th derivative of the four homogeneous solutions at x."""
        g = lam[0] ** n * np.exp(lam[0] * (x - depth))
        h = lam[1] ** n * np.exp(lam[1] * x)
        return np.array([g.real, g.imag, h.real, h.imag])

    # unknowns: c2, c3 (free span w = c2 ξ² + c3 ξ³, ξ = x + a) and the four amplitudes
    free = {0: (a**2, a**3), 1: (2 * a, 3 * a**2), 2: (2.0, 6 * a), 3: (0.0, 6.0)}
    rows, rhs = [], []
    for n in range(4):  # continuity of w, w', w'', w''' at the surface
        rows.append(np.concatenate([free[n], -basis(0.0, n)]))
        rhs.append(0.0)
    rows.append(np.concatenate([[0, 0], basis(depth, 2)]))  # no moment at the tip
    rhs.append(0.0)
    rows.append(np.concatenate([[0, 0], basis(depth, 3)]))  # EI w''' = −Q at the tip
    rhs.append(-q / ei)
    sol = np.linalg.solve(np.array(rows), np.array(rhs))
    tip = float(basis(depth, 0) @ sol[2:])
    return tip, 2 * ei * sol[0]


@pytest.mark.parametrize("k, depth", [(2e5, 0.06), (2e5, 0.14), (5e6, 0.03), (5e6, 0.12)])
def test_straight_foundation_matches_hetenyi_partial_insertion(k, depth):
    q = 1e-3
    ins = simulate_insertion(NEEDLE, Tissue.homogeneous(k, q), [depth], tip_force="dead", path_memory=False,
                             settings=SolverSettings(n_elements=400))
    tip, moment = _hetenyi_partial(q, k, PAPER_EI, PAPER_LENGTH, depth)
    assert ins.tip_lateral[-1] == pytest.approx(tip, rel=2e-3)
    assert ins.base_moment[-1] == pytest.approx(moment, rel=5e-3, abs=1e-3 * q * PAPER_LENGTH)


def test_straight_foundation_semi_infinite_end_load():
    """βd ≫ 1: Hetényi's semi-infinite beam, w(0) = 2Qβ/k, slope 2Qβ²/k."""
    k, q = 1e8, 1e-3
    beta = (k / (4 * PAPER_EI)) ** 0.25
    assert beta * 0.14 > 20
    ins = simulate_insertion(NEEDLE, Tissue.homogeneous(k, q), [0.14], tip_force="dead", path_memory=False)
    assert ins.tip_lateral[-1] == pytest.approx(2 * q * beta / k, rel=2e-3)
    assert ins.tip_angle[-1] == pytest.approx(2 * q * beta**2 / k, rel=2e-3)


# ---------------------------------------------------------------------- the cut path
def test_cut_path_steady_curvature():
    """Deep in a uniform foundation the tip cuts a circle of curvature Q/(EI β) (R4)."""
    k, q = 3e8, 1.0
    ins = simulate_insertion(NEEDLE, Tissue.homogeneous(k, q), np.arange(1, 141) * 1e-3)
    sel = (ins.path_x > 0.06) & (ins.path_x < 0.13)
    curvature = 2 * np.polyfit(ins.path_x[sel], ins.path_y[sel], 2)[0]
    assert curvature == pytest.approx(steady_curvature(q, k, PAPER_EI), rel=0.03)
    assert foundation_for_curvature(q, steady_curvature(q, k, PAPER_EI), PAPER_EI) == pytest.approx(k, rel=1e-12)
    # the shaft follows the tip: the shaft at a plane stays where the tip passed it
    plane = 0.05
    at_plane = ins.shaft_lateral_at(plane)
    assert np.all(np.isnan(at_plane[ins.depth < plane - 1e-3]))
    passed = float(np.interp(plane, ins.path_x, ins.path_y))
    assert at_plane[-1] == pytest.approx(passed, rel=0.02)
    # against the straight foundation, which holds the tip near the axis
    straight = simulate_insertion(NEEDLE, Tissue.homogeneous(k, q), [0.14], path_memory=False)
    assert ins.tip_lateral[-1] > 20 * straight.tip_lateral[-1]


def test_path_is_smooth_in_depth_and_base_statics():
    p = PRESETS["plastisol"]
    t = nominal_tissue(p)
    ins = simulate_insertion(p.needle, t, p.depths)
    v = ins.tip_lateral
    assert np.all(np.diff(v[5:]) > 0)
    second = np.abs(np.diff(v, 2))
    assert second[5:].max() < 2 * np.median(second[10:])  # no jumps as the entry crosses nodes (past the bevel engagement)
    # axial statics: the base carries the tip force's axial part (the follower Q tilts with the tip)
    # plus the friction of the inserted length (slopes are small, cos θ ≈ 1 along the shaft)
    ly = t.layers[0]
    th = ins.tip_angle
    expected = ly.axial_tip_force * np.cos(th) + ly.tip_load * np.sin(th) + ly.friction * ins.depth
    assert ins.base_axial_force[20:] == pytest.approx(expected[20:], rel=2e-3)
    # the virtual-sensor convention: F_R = −n_y(0), M_R(c) = −(m(0) + c n_y(0))
    assert np.array_equal(ins.sensor_force(), -ins.base_lateral_load)
    assert ins.sensor_moment(0.01) == pytest.approx(-(ins.base_moment + 0.01 * ins.base_lateral_load))


def test_discretisation_converged():
    """Default settings within 0.3 % of a solution with half the step and twice the tip resolution."""
    p = PRESETS["gelatin"]
    t = nominal_tissue(p)
    coarse = simulate_insertion(p.needle, t, [0.04, 0.08, 0.14])
    fine = simulate_insertion(p.needle, t, [0.04, 0.08, 0.14],
                              settings=SolverSettings(step=0.5e-3, tip_refinement=16, first_step=0.02e-3))
    assert coarse.tip_lateral == pytest.approx(fine.tip_lateral, rel=3e-3)


def test_speed_140mm_at_1mm_steps():
    p = PRESETS["gelatin"]
    t = nominal_tissue(p)
    simulate_insertion(p.needle, t, p.depths[:5])  # warm up
    start = time.perf_counter()
    simulate_insertion(p.needle, t, p.depths)
    assert time.perf_counter() - start < 2.0  # ~0.3 s on one core; generous for loaded CI machines


# ---------------------------------------------------------------------- presets and variability
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_hit_their_target_deflection(name):
    p = PRESETS[name]
    ins = simulate_insertion(p.needle, nominal_tissue(p), [p.final_depth])
    assert ins.tip_lateral[-1] == pytest.approx(p.target_deflection, rel=0.03)


def test_calibration_recovers_the_stored_modulus():
    p = PRESETS["plastisol"]
    k = calibrate_foundation(p, tol=5e-3)[0]
    assert k == pytest.approx(p.layers[0].foundation_modulus, rel=0.05)


def test_two_layer_tip_load_changes_at_the_interface():
    p = PRESETS["two-layer"]
    ins = simulate_insertion(p.needle, nominal_tissue(p), p.depths)
    assert ins.tip_load[30] == pytest.approx(3.136, rel=1e-9)
    assert ins.tip_load[60] == pytest.approx(1.409, rel=1e-9)
    curv = np.diff(ins.tip_lateral, 2)
    assert curv[15:35].mean() > 1.2 * curv[60:].mean()  # the stiff-loaded gelatin layer bends more


def test_sampling_is_seeded_and_has_no_global_state():
    p = PRESETS["biological"]
    a, da = sample_tissue(p, np.random.default_rng(7))
    np.random.seed(0)
    b, db = sample_tissue(p, np.random.default_rng(7))
    c, dc = sample_tissue(p, np.random.default_rng(8))
    assert da == db and da != dc
    assert np.array_equal(a.modulus_factor, b.modulus_factor)
    qs = [sample_tissue(p, np.random.default_rng(s))[1]["layers"][0]["tip_load_n"] for s in range(200)]
    assert np.mean(qs) == pytest.approx(1.473, abs=0.05)
    assert np.std(qs) == pytest.approx(0.248, rel=0.2)
    f = a.modulus_factor
    assert np.exp(np.std(np.log(f))) - 1 == pytest.approx(0.3, abs=0.15)
    with pytest.raises(TypeError):
        sample_tissue(p, 7)


# ---------------------------------------------------------------------- bad input
def test_bad_input_messages():
    t = Tissue.homogeneous(1e6, 1.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        simulate_insertion(NEEDLE, t, [0.05, 0.04])
    with pytest.raises(ValueError, match=r"depths must be in \[0, 0.2\] m"):
        simulate_insertion(NEEDLE, t, [0.05, 0.3])
    with pytest.raises(ValueError, match="tip_force"):
        simulate_insertion(NEEDLE, t, [0.05], tip_force="sideways")
    with pytest.raises(ValueError, match="foundation_modulus must be >= 0"):
        Layer(0.0, -1.0, 1.0)
    with pytest.raises(ValueError, match=r"layers\[0\].start must be 0"):
        Tissue((Layer(0.01, 1e6, 1.0),))
    with pytest.raises(ValueError, match="strictly increasing depths"):
        Tissue((Layer(0.0, 1e6, 1.0), Layer(0.05, 1e6, 1.0), Layer(0.05, 1e6, 1.0)))
    with pytest.raises(ValueError, match="n_elements"):
        SolverSettings(n_elements=3)
    with pytest.raises(ValueError, match="modulus_factor must be finite and > 0"):
        Tissue((Layer(0.0, 1e6, 1.0),), modulus_grid=np.array([0.0, 1.0]), modulus_factor=np.array([1.0, -1.0]))
