"""Property-based tests (hypothesis) of the lumped model over random needles.

Loads are drawn as the dimensionless λ = |Q|·L²/EI <= 2.5, so that the tip
angle stays below ~π/2 at every depth: beyond it a follower-loaded cantilever
curls back and "more load, more lateral deflection" stops being true even for
the exact elastica (see ``test_lumped.py``).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from needlebend import LumpedModel, Needle
from needlebend.model import elastica as el

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def needles(draw):
    length = draw(st.floats(0.05, 0.30))
    r_out = draw(st.floats(0.2e-3, 1.0e-3))
    frac = draw(st.floats(0.0, 0.9))
    e = draw(st.sampled_from([200e9, 75e9, 120e9]))
    return Needle(length, e, r_out, frac * r_out)


@st.composite
def cases(draw):
    needle = draw(needles())
    mdl = LumpedModel(needle, n_links=draw(st.integers(5, 80)), scheme=draw(st.sampled_from(["hencky", "paper"])))
    lam = draw(st.floats(1e-4, 2.5))
    q = lam * needle.flexural_rigidity / needle.length**2
    k0 = draw(st.one_of(st.just(0.0), st.floats(-3.0, 5.0).map(lambda x: 10.0**x)))
    k1 = draw(st.floats(0.0, 4.0))
    depth = draw(st.floats(0.0, 1.0)) * needle.length
    return mdl, q, k0, k1, depth


@SETTINGS
@given(cases())
def test_sign_and_odd_in_q(case):
    mdl, q, k0, k1, depth = case
    plus = mdl.tip_deflection(depth, q, k0, k1)
    minus = mdl.tip_deflection(depth, -q, k0, k1)
    assert plus >= 0.0
    assert minus <= 0.0
    assert math.isclose(minus, -plus, rel_tol=1e-13, abs_tol=1e-300)
    if depth > 1e-6 * mdl.needle.length:
        assert plus > 0.0
    assert mdl.tip_deflection(depth, 0.0, k0, k1) == 0.0


@SETTINGS
@given(cases())
def test_tissue_never_increases_deflection(case):
    mdl, q, k0, k1, depth = case
    with_tissue = mdl.tip_deflection(depth, q, k0, k1)
    without = mdl.tip_deflection(depth, q, 0.0, k1)
    assert abs(with_tissue) <= abs(without) * (1 + 1e-12)


@SETTINGS
@given(cases())
def test_deflection_bounded_by_depth_and_tip_inside_length(case):
    mdl, q, k0, k1, depth = case
    v = mdl.tip_deflection(depth, q, k0, k1)
    assert 0.0 <= v <= depth
    ax, lat = mdl.tip_path([depth], q, k0, k1)
    assert ax[0] <= mdl.needle.length * (1 + 1e-14)
    assert math.isclose(lat[0], v, rel_tol=1e-12, abs_tol=1e-300)
    s = mdl.shape(depth, q, k0, k1)
    # inextensible: the tip is at most the needle length from the clamp
    assert math.hypot(s.axial[-1], s.lateral[-1]) <= mdl.needle.length * (1 + 1e-12)
    assert math.isclose(s.tip_deflection, v, rel_tol=1e-12, abs_tol=1e-300)


@SETTINGS
@given(cases(), st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_vectorised_equals_scalar(case, fractions):
    mdl, q, k0, k1, _ = case
    depths = np.array(fractions) * mdl.needle.length
    vec = mdl.tip_deflection(depths, q, k0, k1)
    scal = np.array([mdl.tip_deflection(float(d), q, k0, k1) for d in depths])
    np.testing.assert_allclose(vec, scal, rtol=1e-11, atol=1e-300)
    ax, lat = mdl.tip_path(depths, q, k0, k1)
    np.testing.assert_allclose(lat, scal, rtol=1e-11, atol=1e-300)
    assert np.all(ax <= mdl.needle.length * (1 + 1e-14))


@settings(max_examples=40, deadline=None)
@given(needles(), st.integers(10, 80), st.floats(0.1, 1.0), st.floats(0.05, 2.5))
def test_hencky_error_bound_vs_elastica(needle, n, frac, lam):
    # k0 = 0: the Hencky chain's error is ≈0.5/m² for m = d/ℓ links in tissue
    mdl = LumpedModel(needle, n_links=n, scheme="hencky")
    depth = frac * needle.length
    m_links = depth / mdl.link_length
    assume(m_links >= 2)
    q = lam * needle.flexural_rigidity / needle.length**2
    ref = el.follower_load_cantilever(q, depth, needle.flexural_rigidity)[0]
    err = mdl.tip_deflection(depth, q, 0.0, 1.0) / ref - 1
    assert 0 < err < 1.0 / m_links**2
