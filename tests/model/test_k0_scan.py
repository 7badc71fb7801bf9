"""The batched scan in ln k0 (model.k0_roots beyond the monotone regime) against the point-by-point scan.

The reference below is the scan as it was before the batched kernel: the
same grid, every grid point one scalar sweep (``_DepthEvaluator.raw``) called
from Python, every bracket and extremum found by a Python loop. The library
must give the same roots, the same ambiguity and the same largest deflection
(to 1e-12 relative) on both kernels: the compiled one (numba) and the Python
fallback (``NEEDLEBEND_KERNEL=python``: the numpy form of the batched scan
against the pure-Python sweep).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from needlebend import LumpedModel, Needle, identify, reachable_deflection
from needlebend.model import kernel
from needlebend.model import k0_roots as kr
from needlebend.model import sweep_kernel as sk
from needlebend.model.needle import PAPER_NEEDLE

KERNELS = ("compiled", "python")
CASE = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@contextlib.contextmanager
def running_on(which: str):
    """Run the model on the compiled kernels (numba where installed) or on the Python reference."""
    saved = dict(kernel._state)
    if which == "compiled":
        kernel._state["active"] = True
    else:
        kernel._state["active"], kernel._state["numba"] = False, False
    try:
        yield
    finally:
        kernel._state.clear()
        kernel._state.update(saved)


# ---------------------------------------------------------------------- the point-by-point reference
def _reference_grid(model, depth, k1):
    u_lo, u_hi = kr._scan_span(model, depth, k1)
    return np.arange(u_lo, u_hi + kr._SCAN_STEP, kr._SCAN_STEP).tolist()


def reference_roots(model, q, depth, defl, k1) -> list:
    """Every root of v(k0) = defl beyond the monotone regime, one scalar sweep per grid point."""
    from scipy import optimize

    raw = model.depth_evaluator(depth, k1).raw

    def gap(u):
        return (raw(q, math.exp(u)) - defl) / defl

    def refine(lo, hi):
        return math.exp(optimize.brentq(gap, lo, hi, xtol=kr._XTOL, rtol=4 * np.finfo(float).eps))

    grid = _reference_grid(model, depth, k1)
    values = [gap(u) for u in grid]
    roots = [0.0] if abs(gap(-math.inf)) <= 1e-12 else []
    for a, b, ga, gb in zip(grid, grid[1:], values, values[1:]):
        if ga == 0.0:
            roots.append(math.exp(a))
        elif ga * gb < 0.0:
            roots.append(refine(a, b))
    for i in range(1, len(grid) - 1):
        g = values[i]
        if g * values[i - 1] > 0.0 and g * values[i + 1] > 0.0 and abs(g) <= min(abs(values[i - 1]), abs(values[i + 1])):
            sign = math.copysign(1.0, g)
            a, b = grid[i - 1], grid[i + 1]
            res = optimize.minimize_scalar(lambda u: sign * gap(u), bounds=(a, b), method="bounded",
                                           options={"xatol": 1e-12})
            if sign * res.fun * g < 0.0:
                roots.extend([refine(a, res.x), refine(res.x, b)])
            elif abs(sign * res.fun) <= kr._TOUCH_TOL:
                roots.append(math.exp(res.x))
    lo, g_lo = grid[-1], values[-1]
    if g_lo > 0.0:
        step = 4.6
        hi = lo + step
        while hi <= 709.0:
            if gap(hi) <= 0.0:
                roots.append(refine(lo, hi))
                break
            lo, step = hi, 2.0 * step
            hi = lo + step
    return sorted(set(roots))


def reference_max_deflection(model, q, depth, k1) -> float:
    """The largest deflection along the load over k0 beyond the monotone regime, point by point."""
    from scipy import optimize

    raw = model.depth_evaluator(depth, k1).raw
    sign = math.copysign(1.0, q)
    grid = np.array(_reference_grid(model, depth, k1))
    along = np.array([sign * raw(q, math.exp(u)) for u in grid])
    j = int(np.argmax(along))
    best = max(sign * raw(q, 0.0), float(along[j]))
    if 0 < j < grid.size - 1:
        res = optimize.minimize_scalar(lambda u: -sign * raw(q, math.exp(u)), bounds=(grid[j - 1], grid[j + 1]),
                                       method="bounded", options={"xatol": 1e-10})
        best = max(best, -float(res.fun))
    return sign * best


def _same_roots(found, expected):
    assert len(found) == len(expected), (found, expected)
    for f, e in zip(found, expected):
        assert f == pytest.approx(e, rel=1e-12, abs=0.0)


# ---------------------------------------------------------------------- cases beyond the monotone regime
models = st.builds(
    LumpedModel,
    st.builds(Needle.from_gauge, st.integers(16, 25), st.floats(0.05, 0.3)),
    n_links=st.sampled_from([2, 3, 7, 20, 50]),
    scheme=st.sampled_from(["hencky", "paper"]),
)


def _case(model, depth_fraction, load, k1):
    """(depth, Q) with a load beyond the fast-path bound unless k1 < 0 already leaves it."""
    depth = depth_fraction * model.needle.length
    reach = min(depth + model.link_length, model.needle.length)
    q = load * model.joint_stiffness * model.link_length / reach**2  # |Q|(d + ℓ)²/EI = load
    q = math.copysign(min(abs(q), model.max_tip_load), q)
    return depth, q


@CASE
@given(models, st.floats(0.05, 1.0), st.floats(-60.0, 60.0).filter(lambda x: abs(x) > 0.5), st.floats(-2.0, 4.0),
       st.floats(-4.0, 10.0), st.floats(0.05, 1.2), st.sampled_from(KERNELS))
def test_batched_scan_finds_the_same_roots_and_maximum(model, depth_fraction, load, k1, log_k0, scale, which):
    depth, q = _case(model, depth_fraction, load, k1)
    with running_on(which):
        if kr.is_monotone(model, q, depth, k1):
            return  # the fast path is not the scan's (and is unchanged)
        reach = reference_max_deflection(model, q, depth, k1)
        assert kr.max_deflection(model, q, depth, k1) == pytest.approx(reach, rel=1e-12, abs=0.0)
        raw = model.depth_evaluator(depth, k1).raw
        observed = raw(q, 10.0**log_k0)  # a deflection some k0 reproduces
        beyond = raw(q, math.exp(kr._scan_span(model, depth, k1)[1] + 3.0))  # its k0 past the grid: the tail
        for defl in (observed, scale * reach, (1.0 - 1e-9) * reach, beyond):  # the third: both roots in one cell
            if not defl / math.copysign(1.0, q) > 0.0:
                continue
            expected = reference_roots(model, q, depth, defl, k1)
            roots, evals, _ = kr.k0_roots(model, q, depth, defl, k1)
            _same_roots(roots, expected)
            assert (len(roots) > 1) == (len(expected) > 1)  # the ambiguity flag
            assert evals >= len(_reference_grid(model, depth, k1))
        again, _, _ = kr.k0_roots(model, q, depth, observed, k1)  # from the scan kept on the model
        if observed / math.copysign(1.0, q) > 0.0:
            _same_roots(again, reference_roots(model, q, depth, observed, k1))
        other = -0.5 * q  # kept scans and maxima belong to their own (Q, depth, k1)
        if not kr.is_monotone(model, other, depth, k1):
            reach = reference_max_deflection(model, other, depth, k1)
            assert kr.max_deflection(model, other, depth, k1) == pytest.approx(reach, rel=1e-12, abs=0.0)
            _same_roots(kr.k0_roots(model, other, depth, 0.5 * reach, k1)[0],
                        reference_roots(model, other, depth, 0.5 * reach, k1))


@CASE
@given(st.floats(0.1, 0.2), st.floats(2.0, 4.0), st.floats(-1.0, 4.0), st.floats(0.0, 1.0), st.sampled_from(KERNELS))
def test_identification_beyond_the_bound_is_unchanged(depth, q, k1, fraction, which):
    """The paper's needle under the gelatin and biological loads (2–4 N), as ``evaluate`` runs it."""
    model = LumpedModel(PAPER_NEEDLE, n_links=50)
    with running_on(which):
        if kr.is_monotone(model, q, depth, k1):
            return
        reach = reference_max_deflection(model, q, depth, k1)
        assert reachable_deflection(model, q, depth, k1=k1) == pytest.approx(reach, rel=1e-12, abs=0.0)
        defl = (0.02 + 0.96 * fraction) * reach
        expected = reference_roots(model, q, depth, defl, k1)
        fit = identify(model, q, [(depth, defl)], k1=k1)
        _same_roots(list(fit.k0_solutions), expected)
        assert fit.ambiguous == (len(expected) > 1)
        assert fit.k0 == expected[-1]


@CASE
@given(models, st.floats(0.05, 1.0), st.floats(-1.0, 1.0), st.floats(-2.0, 4.0), st.sampled_from(KERNELS))
def test_batched_sweep_is_the_scalar_sweep_at_every_point(model, depth_fraction, load_fraction, k1, which):
    depth = depth_fraction * model.needle.length
    q = load_fraction * model.max_tip_load
    ev = model.depth_evaluator(depth, k1)
    grid = np.array(_reference_grid(model, depth, k1))
    with running_on(which):
        if which == "compiled":
            values = np.empty(grid.size)
            sk.sweep_grid(ev.w_arr, ev.sp_arr, ev.stiffness, ev.ell, q, grid, values)
        else:
            values = sk.sweep_grid_numpy(ev.w_arr, ev.sp_arr, ev.stiffness, ev.ell, q, grid)
        scalar = np.array([ev.raw(q, math.exp(u)) for u in grid.tolist()])
    scale = max(float(np.abs(scalar).max()), 1e-12 * model.needle.length)
    assert np.max(np.abs(values - scalar)) <= 1e-12 * scale


def test_k1_below_zero_finds_both_roots_of_the_slight_non_monotonicity():
    """k1 < 0 under a gelatin-like load: v(k0) rises above v(0) and falls again."""
    q, depth, k1 = 3.0, 0.14, -2.0  # v rises 0.5 % above v(0)
    for which in KERNELS:
        model = LumpedModel(PAPER_NEEDLE, n_links=50)  # a fresh one: no scan kept from the other kernel
        assert not kr.is_monotone(model, q, depth, k1)
        with running_on(which):
            v0 = model.depth_evaluator(depth, k1).raw(q, 0.0)
            reach = kr.max_deflection(model, q, depth, k1)
            assert reach == pytest.approx(reference_max_deflection(model, q, depth, k1), rel=1e-12, abs=0.0)
            assert reach > v0 * (1.0 + 1e-3), (reach, v0)  # the rise this test is about (0.5 %)
            # between v(0) and the maximum: crossed on the way up and on the way down; just below the
            # maximum both crossings lie in one grid cell, found only by looking into the extremum
            for defl in (0.5 * (v0 + reach), (1.0 - 1e-9) * reach):
                roots, _, _ = kr.k0_roots(model, q, depth, defl, k1)
                expected = reference_roots(model, q, depth, defl, k1)
                _same_roots(roots, expected)
                assert len(roots) >= 2
                for root in roots:
                    assert model.tip_deflection(depth, q, root, k1) == pytest.approx(defl, rel=1e-9)
