"""Identification at large tip loads, where the deflection is not monotone in k0, and the tip-load bound.

Expected values come from the forward model with known parameters; the
monotone-regime bound of :mod:`needlebend.model.k0_roots` is checked on dense scans.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from needlebend import LumpedModel, Needle, identify, reachable_deflection
from needlebend.model.identification import identify_fixed_plane
from needlebend.model.k0_roots import MONOTONE_LOAD, is_monotone, k0_roots
from needlebend.model.needle import PAPER_NEEDLE

MODEL = LumpedModel(PAPER_NEEDLE, n_links=50)
BIG_Q = 25.0  # N: Q·L²/EI ≈ 64, the free needle curls past its axis


def test_identify_refuses_a_tip_load_beyond_the_models_bound():
    limit = MODEL.max_tip_load  # 393 N for this needle
    for call in (
        lambda: identify(MODEL, 600.0, [(0.06, 1e-3)], k1=1.5),
        lambda: identify(MODEL, -600.0, [(0.06, -1e-3)]),
        lambda: identify(MODEL, 600.0, [(0.06, 1e-3), (0.1, 2e-3)]),
        lambda: identify_fixed_plane(MODEL, 600.0, 0.05, [(0.05, 1e-3), (0.08, 2e-3)]),
        lambda: reachable_deflection(MODEL, 600.0, 0.06),
    ):
        with pytest.raises(ValueError, match=f"tip_load must be in \\[-{limit:.4g}, {limit:.4g}\\] N"):
            call()


def test_large_load_root_is_found_where_the_old_method_returned_k0_0():
    # v(0) < 0 here (the free needle curls past its axis); k0 = 100 deflects it by +43 mm
    depth, k0 = 0.2, 100.0
    assert MODEL.tip_deflection(depth, BIG_Q, 0.0, 1.0) < 0
    observed = MODEL.tip_deflection(depth, BIG_Q, k0, 1.0)
    result = identify(MODEL, BIG_Q, [(depth, observed)], k1=1.0)
    assert result.converged
    assert abs(result.residuals[0]) < 1e-9 * observed
    assert result.k0 > 0
    assert np.any(np.abs(result.k0_solutions / k0 - 1.0) < 1e-8)  # the truth is one of the solutions
    for root in result.k0_solutions:  # and every solution reproduces the observation
        assert MODEL.tip_deflection(depth, BIG_Q, root, 1.0) == pytest.approx(observed, rel=1e-9)
    assert result.ambiguous == (len(result.k0_solutions) > 1)
    assert result.k0 == result.k0_solutions[-1]


def test_reachable_deflection_is_the_largest_over_k0_at_large_loads():
    depth = 0.2
    reach = reachable_deflection(MODEL, BIG_Q, depth, k1=1.0)
    scan = [MODEL.tip_deflection(depth, BIG_Q, k0, 1.0) for k0 in np.geomspace(1e-3, 1e7, 2001)]
    assert reach > 0
    assert max(scan) <= reach * (1 + 1e-9)
    assert max(scan) > reach * (1 - 1e-3)
    assert reachable_deflection(MODEL, BIG_Q, depth) >= reach  # k1 free: over a grid of k1
    mirror = reachable_deflection(MODEL, -BIG_Q, depth, k1=1.0)
    assert mirror == pytest.approx(-reach, rel=1e-12)


def test_unreachable_large_load_observation_is_refused_with_a_positive_range():
    depth = 0.2
    reach = reachable_deflection(MODEL, BIG_Q, depth, k1=1.0)
    with pytest.raises(ValueError, match=r"must be in \(0, [0-9.e-]+\) m") as info:
        identify(MODEL, BIG_Q, [(depth, 1.01 * reach)], k1=1.0)
    assert f"{reach:g}" in str(info.value)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    load=st.floats(0.05, 300.0),
    k0=st.floats(1e-2, 1e6),
    k1=st.floats(0.0, 3.0),
    depth=st.floats(0.02, 0.2),
)
def test_converged_means_the_residual_is_within_tolerance(load, k0, k1, depth):
    k0 = float(k0)
    observed = MODEL.tip_deflection(depth, load, k0, k1)
    if not observed > 1e-9:
        return
    result = identify(MODEL, load, [(depth, observed)], k1=k1)
    assert result.converged
    assert abs(result.residuals[0]) <= 1e-9 * observed
    for root in result.k0_solutions:
        assert MODEL.tip_deflection(depth, load, root, k1) == pytest.approx(observed, rel=1e-9)
    # the truth is among the solutions: to 1e-6 in ln k0, or as well as a flat v(k0) lets any method tell
    h = 1e-3
    slope = abs(MODEL.tip_deflection(depth, load, k0 * math.exp(h), k1) - MODEL.tip_deflection(depth, load, k0 * math.exp(-h), k1))
    tol = 1e-6 if slope / (2 * h) > 1e-3 * observed else 1e-2
    assert np.min(np.abs(np.log(result.k0_solutions / k0))) < tol


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    length=st.floats(0.05, 0.3),
    gauge=st.integers(16, 25),
    n_links=st.sampled_from([2, 3, 5, 10, 50]),
    scheme=st.sampled_from(["hencky", "paper"]),
    depth_fraction=st.floats(0.05, 1.0),
    k1=st.floats(0.0, 10.0),
    load_fraction=st.floats(0.01, 1.0),
)
def test_deflection_is_monotone_in_k0_within_the_fast_path_bound(
    length, gauge, n_links, scheme, depth_fraction, k1, load_fraction
):
    needle = Needle.from_gauge(gauge, length)
    model = LumpedModel(needle, n_links=n_links, scheme=scheme)
    depth = depth_fraction * length
    reach = min(depth + model.link_length, length)
    q = load_fraction * (1.0 - 1e-12) * MONOTONE_LOAD * needle.flexural_rigidity / reach**2  # on the bound, not past it by rounding
    assert is_monotone(model, q, depth, k1)
    ev = model.depth_evaluator(depth, k1)
    log_k = math.log(model.joint_stiffness)
    logs = k1 * np.log(model.joint_arc_from_tip)
    grid = np.linspace(log_k - logs.max() - 30, log_k - logs.min() + 30, 1500)
    v = np.array([ev(q, 0.0)] + [ev(q, math.exp(u)) for u in grid])
    assert np.all(np.diff(v) <= 1e-12 * np.abs(v).max())


def test_roots_match_an_independent_dense_scan():
    depth, k1 = 0.14, 1.0
    observed = MODEL.tip_deflection(depth, BIG_Q, 100.0, k1)
    roots, _, _ = k0_roots(MODEL, BIG_Q, depth, observed, k1)
    k0s = np.geomspace(1e-4, 1e9, 20001)
    gap = np.array([MODEL.tip_deflection(depth, BIG_Q, k, k1) for k in k0s]) - observed
    changes = k0s[:-1][np.sign(gap[:-1]) != np.sign(gap[1:])]
    assert len(roots) == len(changes) >= 2
    for found, near in zip(roots, changes):
        assert abs(math.log(found / near)) < math.log(k0s[1] / k0s[0]) * 1.01


def test_pattern_search_at_large_load_is_converged_only_when_it_meets_the_observation():
    depth = 0.2
    observed = MODEL.tip_deflection(depth, BIG_Q, 100.0, 1.0)
    result = identify(MODEL, BIG_Q, [(depth, observed)])
    if result.converged:
        assert abs(result.residuals[0]) <= 1e-5 * observed
    for k0, k1 in zip(result.family_k0, result.family_k1):
        assert MODEL.tip_deflection(depth, BIG_Q, k0, k1) == pytest.approx(observed, rel=1e-8)
