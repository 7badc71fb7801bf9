"""The compiled lumped-model kernels against the pure-Python reference sweep (to 1e-12), and the kernel switch."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import needlebend
from needlebend import LumpedModel, Needle, identify
from needlebend.model import kernel, sweep_kernel as sk
from needlebend.model import identification as ident
from needlebend.model.k0_roots import is_monotone, k0_roots
from needlebend.model.pattern_search import pattern_search

SRC = Path(__file__).resolve().parents[2] / "src"

needles = st.builds(
    Needle.from_gauge, st.integers(16, 25), st.floats(0.05, 0.3),
)
models = st.builds(
    LumpedModel, needles, n_links=st.sampled_from([2, 3, 7, 50, 200, 1000]), scheme=st.sampled_from(["hencky", "paper"]),
)
CASE = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture
def reference(monkeypatch):
    """Run the model on the Python reference sweep."""
    monkeypatch.setitem(kernel._state, "active", False)
    monkeypatch.setitem(kernel._state, "numba", False)


@pytest.fixture
def compiled(monkeypatch):
    """Run the model on the compiled kernels (numba, or their Python source where numba is missing)."""
    monkeypatch.setitem(kernel._state, "active", True)


def _case(model, depth_fraction, load_fraction, log_k0, k1):
    depth = depth_fraction * model.needle.length
    q = load_fraction * model.max_tip_load
    return depth, q, 10.0**log_k0, k1


@CASE
@given(models, st.floats(0, 1), st.floats(-0.01, 0.01), st.floats(-3, 9), st.floats(-2, 4))
def test_one_tip_deflection_agrees_with_the_reference(model, depth_fraction, load_fraction, log_k0, k1):
    depth, q, k0, k1 = _case(model, depth_fraction, load_fraction, log_k0, k1)
    ev = model.depth_evaluator(depth, k1)
    ref = ev.raw_python(q, k0)
    scale = max(abs(ref), 1e-12 * model.needle.length)
    assert abs(sk.sweep(ev.w_arr, ev.sp_arr, ev.stiffness, ev.ell, q, k0) - ref) <= 1e-12 * scale
    x = model._scalar_depth_in_links(depth)
    fast = sk.tip_at(x, model.scheme == "paper", model._s_pow(k1), model.joint_stiffness, model.link_length, q, k0)
    assert abs(fast - ref) <= 1e-12 * scale


@CASE
@given(models, st.floats(-0.01, 0.01), st.floats(-3, 9), st.floats(-2, 4), st.integers(1, 200))
def test_tip_path_agrees_with_the_reference(model, load_fraction, log_k0, k1, n_depths):
    _, q, k0, k1 = _case(model, 1.0, load_fraction, log_k0, k1)
    depths = np.sort(np.random.default_rng(n_depths).uniform(0, model.needle.length, n_depths))
    depths[0] = 0.0
    x = model._depth_in_links(depths)
    lat_ref, ax_ref = model._tip_path_python(x, q, model._compliance(k0, k1))
    lat, ax = np.empty(x.size), np.empty(x.size)
    sk.tip_path(x.copy(), model.scheme == "paper", model._s_pow(k1), model.joint_stiffness, k0, q, model.link_length,
                lat, ax)
    scale = max(np.abs(lat_ref).max(), 1e-12)
    assert np.max(np.abs(lat - lat_ref)) <= 1e-12 * scale
    assert np.max(np.abs(ax - ax_ref)) <= 1e-12 * model.needle.length


@CASE
@given(models, st.floats(0.1, 1), st.floats(0.0005, 0.004), st.floats(-2, 7), st.floats(0, 4))
def test_root_agrees_with_the_reference(model, depth_fraction, load_fraction, log_k0, k1):
    depth, q, k0, k1 = _case(model, depth_fraction, load_fraction, log_k0, k1)
    ev = model.depth_evaluator(depth, k1)
    observed = ev.raw_python(q, k0)
    if not (observed > 1e-9 * model.needle.length and is_monotone(model, q, depth, k1)):
        return  # the compiled root is the monotone regime's (beyond it every root is scanned for)
    kernel._state["active"], saved = False, kernel._state["active"]
    try:
        ref = k0_roots(model, q, depth, observed, k1)[0]
    finally:
        kernel._state["active"] = saved
    u0 = math.log(model.joint_stiffness / depth**k1)
    found = sk.root_k0(ev.w_arr, ev.sp_arr, ev.stiffness, ev.ell, q, observed, u0)[0]
    assert len(ref) == 1
    assert found == pytest.approx(ref[0], rel=1e-9, abs=1e-300)
    assert ev.raw_python(q, found) == pytest.approx(observed, rel=1e-9)


@pytest.mark.parametrize("k1_given", [None, 1.5])
@pytest.mark.parametrize("depths", [(0.06,), (0.04, 0.09, 0.13)])
def test_pattern_search_takes_the_same_steps_as_the_reference(k1_given, depths, monkeypatch):
    model = LumpedModel(needlebend.PAPER_NEEDLE, 50)
    obs = np.array([(d, model.tip_deflection(d, 1.47, 1500.0, 1.5)) for d in depths])
    monkeypatch.setitem(kernel._state, "active", False)
    monkeypatch.setitem(kernel._state, "numba", False)
    ref = identify(model, 1.47, obs, k1=k1_given, method="pattern-search")
    monkeypatch.setitem(kernel._state, "numba", None)
    monkeypatch.setitem(kernel._state, "active", True)
    fast = identify(model, 1.47, obs, k1=k1_given, method="pattern-search")
    assert fast.evaluations == ref.evaluations and fast.iterations == ref.iterations
    assert fast.k0 == pytest.approx(ref.k0, rel=1e-10)
    assert fast.k1 == pytest.approx(ref.k1, rel=1e-12, abs=1e-12)
    assert fast.converged == ref.converged
    if ref.family_k0 is not None:
        assert np.array_equal(fast.family_k1, ref.family_k1)
        assert np.allclose(fast.family_k0, ref.family_k0, rtol=1e-9)


def test_generic_pattern_search_on_eq14_matches_the_compiled_one():
    """The compiled search is the generic one specialised: both on the same eq. (14) cost agree exactly."""
    model = LumpedModel(needlebend.PAPER_NEEDLE, 50)
    obs = np.array([(0.08, model.tip_deflection(0.08, 1.47, 900.0, 2.0))])
    ev_cache = {}

    def cost(x):
        k1 = float(x[1])
        ev = ev_cache.setdefault(k1, model.depth_evaluator(0.08, k1))
        v = ev.raw_python(1.47, 10.0 ** x[0])
        return abs((abs(v) - abs(obs[0, 1])) / v)

    x0, lo, hi, scale = [2.0, 1.5], [-10.0, 0.0], [14.0, 4.0], [1.0, 0.25]
    ref = pattern_search(cost, x0, lo, hi, scale=scale)
    fast = ident._pattern_search_compiled(model, 1.47, obs, None, x0, lo, hi, scale)
    assert np.allclose(fast.x, ref.x, rtol=0, atol=1e-12)
    assert (fast.evaluations, fast.iterations, fast.message) == (ref.evaluations, ref.iterations, ref.message)


def test_model_results_are_the_same_on_both_kernels(monkeypatch):
    model = LumpedModel(needlebend.PAPER_NEEDLE, 50)
    depths = np.arange(141) / 1e3
    results = []
    for active in (False, True):
        monkeypatch.setitem(kernel._state, "active", active)
        if not active:
            monkeypatch.setitem(kernel._state, "numba", False)
        else:
            monkeypatch.setitem(kernel._state, "numba", None)
        obs = model.tip_deflection(0.06, 1.47, 1500.0, 1.5)
        fit = identify(model, 1.47, [(0.06, obs)], k1=1.5)
        results.append((model.tip_deflection(0.14, 1.47, 1500.0, 1.5), model.tip_deflection(depths, 1.47, 1500.0, 1.5),
                        fit.k0))
    (a1, p1, k1_), (a2, p2, k2_) = results
    assert a2 == pytest.approx(a1, rel=1e-12)
    assert np.allclose(p2, p1, rtol=1e-12, atol=1e-15)
    assert k2_ == pytest.approx(k1_, rel=1e-10)


def test_bad_inputs_still_raise_on_the_compiled_path(compiled):
    model = LumpedModel(needlebend.PAPER_NEEDLE, 50)
    with pytest.raises(ValueError, match="depth must be in"):
        model.tip_deflection(0.3, 1.47, 1500.0, 1.5)
    with pytest.raises(ValueError, match="depth must be"):
        model.tip_deflection(np.array([0.1, np.nan]), 1.47, 1500.0, 1.5)
    with pytest.raises(ValueError, match="tip_load must be in"):
        model.tip_deflection(0.1, 1e6, 1500.0, 1.5)
    with pytest.raises(ValueError, match="k0 must be >= 0"):
        model.tip_deflection(np.array([0.1]), 1.47, -1.0, 1.5)
    with pytest.raises(ValueError, match="k1 must be in"):
        model.tip_deflection(0.1, 1.47, 1500.0, 11.0)


def _run(code: str, **env) -> str:
    full = dict(os.environ, PYTHONPATH=str(SRC), **env)
    return subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, check=True).stdout


def test_kernel_name_and_no_numba_at_import():
    code = ("import sys, needlebend; from needlebend.model import kernel_name; "
            "print(kernel_name()); print('numba' in sys.modules)")
    out = _run(code).split()
    assert out[-1] == "False"  # importing needlebend (and asking the kernel's name) loads no numba
    assert out[0] in ("numba", "python")
    assert _run(code, NEEDLEBEND_KERNEL="python").split()[0] == "python"


def test_the_reference_runs_where_numba_is_disabled():
    code = ("import needlebend as nb; from needlebend.model import kernel; m = nb.LumpedModel(nb.PAPER_NEEDLE); "
            "v = m.tip_deflection(0.06, 1.47, 1500.0, 1.5); r = nb.identify(m, 1.47, [(0.06, v)]); "
            "print(kernel.active(1e9), r.converged, abs(r.residuals[0]) < 1e-8)")
    assert _run(code, NEEDLEBEND_KERNEL="python").split() == ["False", "True", "True"]
