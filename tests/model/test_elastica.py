"""The continuous elastica oracles themselves, against literature and closed forms."""

from __future__ import annotations

import math

import pytest
from scipy import integrate, optimize

from needlebend.model import elastica as el

from conftest import PAPER_EI

# Large-deflection cantilever, tip load of fixed direction (Bisshopp & Drucker
# 1945; tabulated to five figures e.g. by Mattiasson 1981):
# α = PL²/EI → (v/L, (L − u)/L, tip angle rad).
LITERATURE_DEAD = {
    1.0: (0.30172, 0.05643, 0.46135),
    2.0: (0.49346, 0.16064, 0.78175),
    10.0: (0.81061, 0.55500, 1.43029),
}


@pytest.mark.parametrize("alpha", sorted(LITERATURE_DEAD))
@pytest.mark.parametrize("length", [0.2, 1.0])
def test_dead_load_literature(alpha, length):
    ei = PAPER_EI
    v_ref, du_ref, angle_ref = LITERATURE_DEAD[alpha]
    v, u, angle = el.dead_load_cantilever(alpha * ei / length**2, length, ei)
    assert v / length == pytest.approx(v_ref, abs=5e-5)
    assert 1 - u / length == pytest.approx(du_ref, abs=5e-5)
    assert angle == pytest.approx(angle_ref, abs=5e-5)


@pytest.mark.parametrize("alpha", [1e-6, 1e-4, 1e-3])
def test_dead_load_small_loads_linear(alpha):
    ei, length = PAPER_EI, 0.2
    p = alpha * ei / length**2
    v, u, angle = el.dead_load_cantilever(p, length, ei)
    lin = p * length**3 / (3 * ei)
    assert el.small_deflection(p, length, ei) == pytest.approx(lin, rel=1e-15)
    # the first nonlinear correction is O(α²)
    assert v == pytest.approx(lin, rel=max(1e-9, 0.5 * alpha**2))
    assert angle == pytest.approx(p * length**2 / (2 * ei), rel=max(1e-9, 0.5 * alpha**2))


def test_dead_load_odd_and_zero():
    ei, length = PAPER_EI, 0.2
    p = 3 * ei / length**2
    v, u, a = el.dead_load_cantilever(p, length, ei)
    vm, um, am = el.dead_load_cantilever(-p, length, ei)
    assert vm == pytest.approx(-v, rel=1e-10)
    assert um == pytest.approx(u, rel=1e-10)
    assert am == pytest.approx(-a, rel=1e-10)
    assert el.dead_load_cantilever(0.0, length, ei) == (0.0, length, 0.0)


def _follower_closed_form(load, length, ei):
    """Uniform follower-load cantilever by quadrature of the first integral.

    ψ'' = q cos ψ (q = Q/EI, ψ(0) = ψ'(0) = 0, σ from the tip) integrates to
    ψ'² = 2q sin ψ, so σ(ψ) = ∫ dψ/√(2q sin ψ), the tip-frame lever arm is
    x = √(2 sin ψ / q) and the tip-frame side offset v = ∫ √(sin ψ) dψ/√(2q).
    Substituting ψ = t² removes the endpoint singularity.
    """
    q = load / ei

    def arc(psi_end):
        return integrate.quad(lambda t: 2 * t / math.sqrt(2 * q * math.sin(t * t)) if t > 0 else 2 / math.sqrt(2 * q),
                              0.0, math.sqrt(psi_end), epsabs=0, epsrel=1e-11)[0]

    big = optimize.brentq(lambda p: arc(p) - length, 1e-12, 3.0, xtol=1e-15, rtol=1e-15)
    x = math.sqrt(2 * math.sin(big) / q)
    v = integrate.quad(lambda t: 2 * t * math.sqrt(math.sin(t * t)) / math.sqrt(2 * q), 0.0, math.sqrt(big),
                       epsabs=0, epsrel=1e-11)[0]
    # clamp frame: tip − clamp = e^{iΨ} (x − i v)
    return math.sin(big) * x - math.cos(big) * v, math.cos(big) * x + math.sin(big) * v, big


@pytest.mark.parametrize("load,length", [(1.47, 0.14), (0.3, 0.2), (1.0, 0.05), (2.5, 0.2)])
def test_follower_load_vs_first_integral(load, length):
    ei = PAPER_EI
    lat, ax, ang = el.follower_load_cantilever(load, length, ei)
    lat_ref, ax_ref, ang_ref = _follower_closed_form(load, length, ei)
    assert ang == pytest.approx(ang_ref, rel=1e-8)
    assert lat == pytest.approx(lat_ref, rel=1e-8)
    assert ax == pytest.approx(ax_ref, rel=1e-8)
    # inextensible: the tip cannot be farther from the clamp than the length
    assert math.hypot(lat, ax) <= length * (1 + 1e-12)


@pytest.mark.parametrize("load", [1e-5, 1e-4, -1e-4])
def test_follower_small_loads_linear(load):
    ei, length = PAPER_EI, 0.14
    lat, ax, ang = el.follower_load_cantilever(load, length, ei)
    assert lat == pytest.approx(load * length**3 / (3 * ei), rel=1e-6)
    assert ang == pytest.approx(load * length**2 / (2 * ei), rel=1e-6)
    assert ax == pytest.approx(length, rel=1e-6)


def test_follower_callable_constant_equals_float():
    ei = PAPER_EI
    a = el.follower_load_cantilever(1.47, 0.14, ei)
    b = el.follower_load_cantilever(1.47, 0.14, lambda s: ei + 0.0 * s)
    assert b == pytest.approx(a, rel=1e-12)


@pytest.mark.parametrize("k1", [0.0, 1.0, 2.5])
def test_follower_variable_rigidity_small_load(k1):
    # unit-load method: v = ∫ Q σ² / B(σ) dσ for small loads
    ei, length, q = PAPER_EI, 0.14, 1e-5
    c = 3 * ei / length**k1

    def rig(s):
        return ei + c * s**k1

    expected = integrate.quad(lambda s: q * s * s / rig(s), 0.0, length, epsrel=1e-13)[0]
    lat, _, ang = el.follower_load_cantilever(q, length, rig)
    assert lat == pytest.approx(expected, rel=1e-6)
    assert ang == pytest.approx(integrate.quad(lambda s: q * s / rig(s), 0.0, length, epsrel=1e-13)[0], rel=1e-6)


def test_follower_stiffer_bends_less():
    ei = PAPER_EI
    soft = el.follower_load_cantilever(1.47, 0.14, ei)[0]
    stiff = el.follower_load_cantilever(1.47, 0.14, lambda s: ei * (1 + 10 * s))[0]
    assert 0 < stiff < soft
