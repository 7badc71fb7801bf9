"""Identification of k0, k1 (Rossa et al. §IV): round trips, pattern search, errors.

Every expected value is computed from the forward model (``LumpedModel``) with
known parameters, never copied from the identification's own output.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re

import numpy as np
import pytest

from needlebend import Identification, LumpedModel, Needle, identify, reachable_deflection
from needlebend.model.identification import METHODS, PatternSearchResult, pattern_search

# The paper's 18 G brachytherapy needle (E = 200 GPa, r_out 0.635 mm, r_in 0.5 mm).
from needlebend.model.needle import PAPER_NEEDLE  # noqa: E402
SCHEMES = ("hencky", "paper")
MODELS = {s: LumpedModel(PAPER_NEEDLE, n_links=50, scheme=s) for s in SCHEMES}
Q = 1.47  # N, the paper's tissue tip load
PREDICT_DEPTH = 0.14  # m
MICRON = 1e-6

# depths on and off the link grid (ℓ = 4 mm): 61.3 mm and 123.4 mm fall between joints
ROOT_DEPTHS = (0.03, 0.0613, 0.1, 0.1234, 0.14)
DEPTH_SETS = (
    (0.04, 0.08, 0.12),
    (0.03, 0.06, 0.09, 0.12, 0.14),
    (0.05, 0.0777, 0.11, 0.135),
)

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _numbers(text: str) -> list[float]:
    return [float(x) for x in _NUMBER.findall(text)]


def _rel(a, b) -> float:
    return abs(a - b) / abs(b)


# ---------------------------------------------------------------------- root (k1 given)
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k0", [10.0, 1e2, 1e3, 1e4, 1e5, 1e6])
@pytest.mark.parametrize("k1", [0.5, 1.23, 2.5, 3.5])
def test_root_round_trip(scheme, k0, k1):
    model = MODELS[scheme]
    truth_140 = model.tip_deflection(PREDICT_DEPTH, Q, k0, k1)
    for depth in ROOT_DEPTHS:
        observed = model.tip_deflection(depth, Q, k0, k1)
        result = identify(model, Q, [(depth, observed)], k1=k1, method="root")
        assert result.method == "root"
        assert result.k1 == k1
        assert _rel(result.k0, k0) < 1e-6, (depth, result.k0)
        assert abs(result.tip_path(PREDICT_DEPTH) - truth_140) < MICRON
        assert result.converged
        assert result.residuals.shape == (1,)
        # the residual is the model's prediction minus the observation
        assert result.residuals[0] == pytest.approx(model.tip_deflection(depth, Q, result.k0, k1) - observed, abs=1e-15)
        assert abs(result.residuals[0]) < 1e-9 * observed


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("depth", [0.001, 0.0061, 0.2])  # inside the first link, off grid, the whole needle
def test_root_round_trip_shallow_and_full_depth(scheme, depth):
    model = MODELS[scheme]
    for k0, k1 in [(1500.0, 1.5), (1e6, 0.5), (10.0, 3.5)]:
        observed = model.tip_deflection(depth, Q, k0, k1)
        result = identify(model, Q, [(depth, observed)], k1=k1)
        assert result.method == "root"
        assert _rel(result.k0, k0) < 1e-6
        assert abs(result.tip_path(PREDICT_DEPTH) - model.tip_deflection(PREDICT_DEPTH, Q, k0, k1)) < MICRON


@pytest.mark.parametrize("scheme", SCHEMES)
def test_root_negative_load_is_the_mirror_image(scheme):
    model = MODELS[scheme]
    k0, k1, depth = 1500.0, 1.5, 0.08
    down = model.tip_deflection(depth, -Q, k0, k1)
    assert down < 0
    result = identify(model, -Q, [(depth, down)], k1=k1)
    assert _rel(result.k0, k0) < 1e-6
    assert result.tip_path(PREDICT_DEPTH) == pytest.approx(model.tip_deflection(PREDICT_DEPTH, -Q, k0, k1), abs=MICRON)


# ---------------------------------------------------------------------- least squares
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize(
    "k0, k1",
    [
        (10.0, 0.7),
        (100.0, 2.2),
        (1000.0, 1.3),
        (1500.0, 1.5),
        (1e4, 3.1),
        (1e5, 2.2),
        (1e6, 3.1),
        (10.0, 3.1),
        (1e5, 0.7),
        (1e6, 0.7),
        (1e6, 1.3),
    ],
)
def test_least_squares_round_trip_recovers_both(scheme, k0, k1):
    # k1 values off the least-squares start grid (0, 0.5, …, 4) so the start is not the answer
    model = MODELS[scheme]
    truth_140 = model.tip_deflection(PREDICT_DEPTH, Q, k0, k1)
    for depths in DEPTH_SETS:
        depths = np.array(depths)
        observed = model.tip_deflection(depths, Q, k0, k1)
        result = identify(model, Q, list(zip(depths, observed)))
        assert result.method == "least-squares"
        assert _rel(result.k0, k0) < 1e-4, (depths, result.k0, result.k1)
        assert _rel(result.k1, k1) < 1e-4, (depths, result.k0, result.k1)
        assert abs(result.tip_path(PREDICT_DEPTH) - truth_140) < MICRON
        assert result.residuals.shape == (len(depths),)
        assert not result.ill_conditioned
        assert math.isfinite(result.condition_number) and result.condition_number < 1e8


@pytest.mark.parametrize("scheme", SCHEMES)
def test_least_squares_with_k1_given_fits_k0_only(scheme):
    model = MODELS[scheme]
    k0, k1 = 2345.0, 1.7
    depths = np.array([0.05, 0.09, 0.13])
    observed = model.tip_deflection(depths, Q, k0, k1)
    result = identify(model, Q, list(zip(depths, observed)), k1=k1)
    assert result.method == "least-squares"
    assert result.k1 == k1
    assert _rel(result.k0, k0) < 1e-6
    assert not result.ill_conditioned


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k0, k1", [(1500.0, 1.5), (300.0, 1.2), (5e4, 2.3)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_least_squares_with_noise(scheme, k0, k1, seed):
    model = MODELS[scheme]
    sigma = 20e-6  # 20 µm measurement noise
    depths = np.array([0.04, 0.065, 0.09, 0.115, 0.14])
    clean = model.tip_deflection(depths, Q, k0, k1)
    noisy = clean + np.random.default_rng(seed).normal(0.0, sigma, depths.size)
    result = identify(model, Q, list(zip(depths, noisy)))
    assert result.method == "least-squares"
    assert result.residuals.shape == (depths.size,)
    np.testing.assert_allclose(result.residuals, model.tip_deflection(depths, Q, result.k0, result.k1) - noisy, atol=1e-15)
    # a least-squares fit cannot be worse than the truth, whose rms residual is the noise
    truth_rms = np.sqrt(np.mean((clean - noisy) ** 2))
    assert result.residual_rms <= truth_rms * (1 + 1e-9)
    assert result.residual_rms < 3 * sigma
    # 20 µm is 0.1–1 % of these deflections: the parameters stay within a few per cent
    assert _rel(result.k0, k0) < 0.25
    assert abs(result.k1 - k1) < 0.1
    assert abs(result.tip_path(PREDICT_DEPTH) - model.tip_deflection(PREDICT_DEPTH, Q, k0, k1)) < 3 * sigma
    assert not result.ill_conditioned


@pytest.mark.parametrize("scheme", SCHEMES)
def test_ill_conditioned_flag(scheme):
    model = MODELS[scheme]
    k0, k1 = 1500.0, 1.5
    v = model.tip_deflection(0.1, Q, k0, k1)
    spread = [(d, model.tip_deflection(d, Q, k0, k1)) for d in (0.04, 0.09, 0.14)]
    assert not identify(model, Q, spread).ill_conditioned
    # the same depth three times cannot separate k0 from k1
    repeated = identify(model, Q, [(0.1, v)] * 3)
    assert repeated.method == "least-squares"
    assert repeated.ill_conditioned
    assert identify(model, Q, [(0.1, v), (0.1, v * 1.001)]).ill_conditioned
    # … but with k1 given one depth is enough
    assert not identify(model, Q, [(0.1, v)] * 3, k1=k1).ill_conditioned
    # one observation forced through least squares with k1 free
    assert identify(model, Q, [(0.1, v)], method="least-squares").ill_conditioned


# ---------------------------------------------------------------------- pattern search
PS_K0 = (10.0, 1e3, 1e5, 1e6)
PS_K1 = (0.7, 1.5, 3.1)
PS_DEPTHS = (0.03, 0.0613, 0.14)
PS_GRID = [(s, k0, k1, d) for s in SCHEMES for k0 in PS_K0 for k1 in PS_K1 for d in PS_DEPTHS]


@functools.lru_cache(maxsize=None)
def _pattern_search_case(scheme, k0, k1, depth):
    model = MODELS[scheme]
    observed = model.tip_deflection(depth, Q, k0, k1)
    return observed, identify(model, Q, [(depth, observed)], method="pattern-search")


def _eq14(model, depth, observed, k0, k1):
    predicted = model.tip_deflection(depth, Q, k0, k1)
    return abs((predicted - observed) / predicted)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k0", PS_K0)
@pytest.mark.parametrize("k1", PS_K1)
def test_pattern_search_free_k1_reproduces_observation(scheme, k0, k1):
    model = MODELS[scheme]
    for depth in PS_DEPTHS:
        observed, result = _pattern_search_case(scheme, k0, k1, depth)
        assert result.method == "pattern-search"
        assert result.converged
        assert result.iterations >= 1 and result.evaluations >= result.iterations
        assert 0.0 <= result.k1 <= 4.0  # default k1_bounds
        assert result.k0 > 0
        assert _eq14(model, depth, observed, result.k0, result.k1) < 5e-5
        assert abs(result.residuals[0]) < 5e-5 * observed
        assert result.ill_conditioned  # one observation, two parameters


def test_pattern_search_free_k1_reproduces_observation_to_1e_6():
    worst = 0.0
    for scheme, k0, k1, depth in PS_GRID:
        observed, result = _pattern_search_case(scheme, k0, k1, depth)
        worst = max(worst, _eq14(MODELS[scheme], depth, observed, result.k0, result.k1))
    assert worst < 1e-6


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k0, k1, depth", [(1500.0, 1.23, 0.06), (1e4, 2.77, 0.05), (200.0, 0.61, 0.09), (1e6, 3.33, 0.12)])
def test_pattern_search_family_and_band(scheme, k0, k1, depth):
    model = MODELS[scheme]
    observed = model.tip_deflection(depth, Q, k0, k1)
    result = identify(model, Q, [(depth, observed)])  # auto: one observation, k1 free
    assert result.method == "pattern-search"
    fk1, fk0 = result.family_k1, result.family_k0
    assert fk1 is not None and fk0 is not None and fk1.shape == fk0.shape and fk1.size >= 10
    assert fk1[0] == pytest.approx(0.0) and fk1[-1] == pytest.approx(4.0)
    assert np.all(np.diff(fk1) > 0)
    for a, b in zip(fk0, fk1):  # every member reproduces the observation
        assert model.tip_deflection(depth, Q, a, b) == pytest.approx(observed, rel=1e-9)
    # arc lengths s < 1 m: s**k1 falls as k1 grows, so the same observation needs a larger k0
    assert np.all(np.diff(fk0) > 0)

    depths = np.linspace(0.0, PAPER_NEEDLE.length, 81)
    lower, upper = result.tip_path_band(depths)
    path = result.tip_path(depths)
    truth = model.tip_deflection(depths, Q, k0, k1)
    slack = 1e-9 * np.abs(truth) + 1e-15
    assert np.all(lower <= upper)
    # the searched point misses the curve by its own residual (pattern-search tolerance), no more
    misfit = 2 * abs(result.residuals[0]) / observed
    path_slack = (misfit + 1e-9) * np.abs(path) + 1e-15
    assert np.all(lower - path_slack <= path) and np.all(path <= upper + path_slack)
    # the true k1 lies inside k1_bounds, so its path lies inside the band
    assert np.all(lower - slack <= truth) and np.all(truth <= upper + slack)
    # the band collapses onto the observation at its depth
    lo_d, hi_d = result.tip_path_band(depth)
    assert lo_d == pytest.approx(observed, rel=1e-9) and hi_d == pytest.approx(observed, rel=1e-9)
    # … and is open away from it
    assert upper[-1] - lower[-1] > 1e-3 * upper[-1]


def test_band_excludes_truth_when_k1_outside_bounds():
    model = MODELS["hencky"]
    k0, k1, depth = 1500.0, 3.0, 0.06
    observed = model.tip_deflection(depth, Q, k0, k1)
    result = identify(model, Q, [(depth, observed)], k1_bounds=(0.0, 1.0))
    assert np.all((result.family_k1 >= 0.0) & (result.family_k1 <= 1.0))
    assert 0.0 <= result.k1 <= 1.0
    depths = np.linspace(0.08, 0.2, 13)
    lower, upper = result.tip_path_band(depths)
    truth = model.tip_deflection(depths, Q, k0, k1)
    assert np.any((truth < lower) | (truth > upper))


@pytest.mark.parametrize("scheme", SCHEMES)
def test_pattern_search_respects_k1_bounds(scheme):
    model = MODELS[scheme]
    observed = model.tip_deflection(0.07, Q, 800.0, 1.9)
    result = identify(model, Q, [(0.07, observed)], method="pattern-search", k1_bounds=(0.5, 2.5))
    assert 0.5 <= result.k1 <= 2.5
    assert result.family_k1[0] == pytest.approx(0.5) and result.family_k1[-1] == pytest.approx(2.5)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize(
    "k0, k1, depth",
    [
        (1000.0, 0.7, 0.03),
        (1000.0, 1.5, 0.14),
        (1e5, 1.5, 0.0613),
        (1e5, 3.1, 0.14),
        (1e6, 0.7, 0.14),
        (10.0, 0.7, 0.1),
        (1000.0, 3.1, 0.14),
    ],
)
def test_pattern_search_with_k1_given_recovers_k0(scheme, k0, k1, depth):
    # all cases here have |d ln v / d ln k0| > 0.15: the observation does determine k0
    model = MODELS[scheme]
    observed = model.tip_deflection(depth, Q, k0, k1)
    result = identify(model, Q, [(depth, observed)], k1=k1, method="pattern-search")
    assert result.method == "pattern-search"
    assert result.k1 == k1
    assert _rel(result.k0, k0) <= 1e-4
    assert not result.ill_conditioned
    assert result.family_k1 is None and result.family_k0 is None
    with pytest.raises(ValueError, match="tip_path_band"):
        result.tip_path_band([0.1])


# ---------------------------------------------------------------------- generic pattern search
def _counting(f):
    points = []

    def wrapped(x):
        points.append(np.array(x, dtype=float))
        return f(x)

    return wrapped, points


def test_pattern_search_shifted_quadratic_to_mesh_tolerance():
    fun, points = _counting(lambda x: (x[0] - 1.3) ** 2 + 3.0 * (x[1] + 0.7) ** 2 + 2.0)
    res = pattern_search(fun, [0.0, 0.0], [-5.0, -5.0], [5.0, 5.0], fun_tol=0.0)
    assert isinstance(res, PatternSearchResult)
    assert res.converged and "mesh" in res.message
    assert res.mesh_size < 1e-6
    np.testing.assert_allclose(res.x, [1.3, -0.7], atol=1e-5)
    assert res.fun == pytest.approx(2.0, abs=1e-9)
    assert res.evaluations == len(points)
    assert res.fun == min((p[0] - 1.3) ** 2 + 3.0 * (p[1] + 0.7) ** 2 + 2.0 for p in points)


def test_pattern_search_shifted_quadratic_with_defaults():
    res = pattern_search(lambda x: (x[0] - 1.3) ** 2 + 3.0 * (x[1] + 0.7) ** 2 + 2.0, [0.0, 0.0], [-5, -5], [5, 5])
    np.testing.assert_allclose(res.x, [1.3, -0.7], atol=1e-5)


def test_pattern_search_respects_bounds():
    fun, points = _counting(lambda x: (x[0] - 10.0) ** 2 + (x[1] - 0.3) ** 2)
    res = pattern_search(fun, [0.0, 0.0], [-1.0, -1.0], [2.0, 2.0], fun_tol=0.0)
    pts = np.array(points)
    assert np.all(pts >= -1.0) and np.all(pts <= 2.0)
    assert res.x[0] == 2.0  # the constrained minimum sits on the bound
    assert res.x[1] == pytest.approx(0.3, abs=1e-5)
    assert res.evaluations == len(points)
    # a start outside the box is projected into it
    res2 = pattern_search(lambda x: (x[0] - 0.3) ** 2, [5.0], [-1.0], [1.0], fun_tol=0.0)
    assert res2.x[0] == pytest.approx(0.3, abs=1e-5)


def test_pattern_search_rosenbrock():
    fun, points = _counting(lambda x: (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2)
    res = pattern_search(fun, [-1.2, 1.0], [-2, -2], [2, 2], fun_tol=0.0, mesh_tol=1e-9, max_iter=100_000, max_evals=10**6)
    assert res.converged
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-5)
    assert res.evaluations == len(points)


def test_pattern_search_scale_and_limits():
    res = pattern_search(lambda x: (x[0] - 0.3) ** 2 + (x[1] - 30) ** 2, [0, 0], [-1, -100], [1, 100], scale=[0.01, 10], fun_tol=0.0)
    np.testing.assert_allclose(res.x, [0.3, 30.0], atol=1e-5)
    capped = pattern_search(lambda x: (x[0] - 0.3) ** 2, [0.0], [-1.0], [1.0], max_evals=5)
    assert not capped.converged and capped.evaluations <= 5
    capped = pattern_search(lambda x: (x[0] - 0.3) ** 2, [0.0], [-1.0], [1.0], max_iter=3)
    assert not capped.converged and capped.iterations == 3
    hit = pattern_search(lambda x: abs(x[0] - 0.25), [0.0], [-1.0], [1.0])  # reaches its target 0
    assert hit.converged and hit.fun == 0.0 and hit.x[0] == 0.25


# ---------------------------------------------------------------------- errors
@pytest.fixture
def model():
    return MODELS["hencky"]


def test_unreachable_deflection_states_the_range(model):
    depth = 0.08
    reach = reachable_deflection(model, Q, depth)
    for too_big in (reach * 1.0001, reach * 10):
        with pytest.raises(ValueError, match="deflection") as exc:
            identify(model, Q, [(depth, too_big)], k1=1.5)
        msg = str(exc.value)
        assert "\n" not in msg
        assert any(math.isclose(x, reach, rel_tol=1e-5) for x in _numbers(msg)), msg
        assert any(x == 0 for x in _numbers(msg)), msg  # lower end of (0, reach)
    with pytest.raises(ValueError, match="deflection"):
        identify(model, Q, [(depth, reach)], k1=1.5)  # the k0 = 0 limit itself is excluded
    for bad in (0.0, -1e-3):
        with pytest.raises(ValueError, match="deflection"):
            identify(model, Q, [(depth, bad)], k1=1.5)
    # the same check guards the free-k1 methods
    with pytest.raises(ValueError, match="deflection"):
        identify(model, Q, [(depth, reach * 2)])
    with pytest.raises(ValueError, match="deflection"):
        identify(model, Q, [(0.05, 1e-4), (depth, reach * 2)])
    # a deflection against the load is unreachable too
    with pytest.raises(ValueError, match="deflection"):
        identify(model, -Q, [(depth, 1e-3)], k1=1.5)


@pytest.mark.parametrize("depth", [0.0, -0.01, 0.2000001, 0.5, math.nan, math.inf])
def test_bad_depth(model, depth):
    with pytest.raises(ValueError, match="depth") as exc:
        identify(model, Q, [(depth, 1e-3)], k1=1.5)
    assert "0.2" in str(exc.value)  # the allowed range (0, L]


@pytest.mark.parametrize("defl", [math.nan, math.inf, -math.inf])
def test_non_finite_deflection(model, defl):
    with pytest.raises(ValueError, match="deflection"):
        identify(model, Q, [(0.08, defl)], k1=1.5)


@pytest.mark.parametrize("observations", [[], np.empty((0, 2)), [(0.1, 1e-3, 5.0)], [("a", "b")]])
def test_bad_observations(model, observations):
    with pytest.raises(ValueError, match="observation"):
        identify(model, Q, observations, k1=1.5)


@pytest.mark.parametrize("load", [0.0, math.nan, math.inf, "x"])
def test_bad_tip_load(model, load):
    with pytest.raises(ValueError, match="tip_load"):
        identify(model, load, [(0.08, 1e-3)], k1=1.5)


def test_bad_method(model):
    with pytest.raises(ValueError, match="method") as exc:
        identify(model, Q, [(0.08, 1e-3)], k1=1.5, method="newton")
    for name in METHODS:
        assert name in str(exc.value)


def test_root_needs_one_observation_and_k1(model):
    with pytest.raises(ValueError, match="root"):
        identify(model, Q, [(0.08, 1e-3)], method="root")
    with pytest.raises(ValueError, match="root"):
        identify(model, Q, [(0.06, 5e-4), (0.08, 1e-3)], k1=1.5, method="root")


@pytest.mark.parametrize("bounds", [(2.0, 1.0), (1.0, 1.0), (0.0, math.nan), (math.inf, 5.0)])
def test_bad_k1_bounds(model, bounds):
    with pytest.raises(ValueError, match="k1_bounds"):
        identify(model, Q, [(0.08, 1e-3)], k1_bounds=bounds)


@pytest.mark.parametrize("k1", [math.nan, math.inf])
def test_non_finite_k1(model, k1):
    with pytest.raises(ValueError, match="k1"):
        identify(model, Q, [(0.08, 1e-3)], k1=k1)


# ---------------------------------------------------------------------- structure
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("k1", [0.5, 1.5, 3.0])
@pytest.mark.parametrize("depth", [0.05, 0.0813, 0.14])
def test_k0_decreases_as_observed_deflection_increases(scheme, k1, depth):
    model = MODELS[scheme]
    reach = reachable_deflection(model, Q, depth)
    k0s = [identify(model, Q, [(depth, f * reach)], k1=k1).k0 for f in np.linspace(0.05, 0.95, 10)]
    assert np.all(np.diff(k0s) < 0), k0s


@pytest.mark.parametrize("scheme", SCHEMES)
def test_reachable_deflection_is_the_no_tissue_deflection(scheme):
    model = MODELS[scheme]
    for depth in (0.001, 0.03, 0.0613, 0.1, 0.14, 0.2):
        reach = reachable_deflection(model, Q, depth)
        for k1 in (0.0, 1.5, 3.5):
            assert reach == pytest.approx(model.tip_deflection(depth, Q, 0.0, k1), rel=1e-12)
        # any tissue lowers it; just below it is still identifiable
        assert model.tip_deflection(depth, Q, 1.0, 1.5) < reach
        assert identify(model, Q, [(depth, 0.999 * reach)], k1=1.5).k0 > 0
    assert reachable_deflection(model, 2 * Q, 0.1) > reachable_deflection(model, Q, 0.1)


def test_result_is_frozen_and_usable(model):
    k0, k1 = 1500.0, 1.5
    observed = model.tip_deflection(0.06, Q, k0, k1)
    result = identify(model, Q, [(0.06, observed)], k1=k1)
    assert isinstance(result, Identification)
    assert dataclasses.is_dataclass(result)
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.k0 = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.method = "x"
    assert result.time_s > 0
    assert result.tip_load == Q and result.model is model
    np.testing.assert_array_equal(result.observations, [[0.06, observed]])
    depths = np.linspace(0.0, 0.14, 15)
    path = result.tip_path(depths)
    assert path.shape == depths.shape
    np.testing.assert_allclose(path, model.tip_deflection(depths, Q, result.k0, k1), rtol=1e-12, atol=1e-18)
    assert np.all(np.diff(path) > 0) and path[0] == 0.0
    shape = result.shape(0.1)
    assert shape.axial.shape == (model.n_links + 1,) == shape.lateral.shape
    assert shape.tip_deflection == pytest.approx(result.tip_path(0.1), rel=1e-9)
    assert shape.insertion_depth == pytest.approx(0.1)
    assert result.residual_rms == pytest.approx(abs(result.residuals[0]))


def test_auto_method_resolution(model):
    k0, k1 = 1500.0, 1.5
    one = [(0.06, model.tip_deflection(0.06, Q, k0, k1))]
    several = [(d, model.tip_deflection(d, Q, k0, k1)) for d in (0.05, 0.1)]
    assert identify(model, Q, one, k1=k1).method == "root"
    assert identify(model, Q, one).method == "pattern-search"
    assert identify(model, Q, several).method == "least-squares"
    assert identify(model, Q, several, k1=k1).method == "least-squares"
    for method in ("root", "pattern-search", "least-squares"):
        r = identify(model, Q, one, k1=k1, method=method)
        assert r.method == method
        assert r.time_s > 0
        assert _rel(r.k0, k0) < 1e-4
    # pattern search may also run on several observations
    r = identify(model, Q, several, method="pattern-search")
    assert r.method == "pattern-search" and r.family_k1 is None and not r.ill_conditioned


# ---------------------------------------------------------------------- prediction intervals
INTERVAL_SD = 0.05e-3  # m, about the transverse tracker's p95 error


def test_interval_one_observation_k1_given_is_the_paths_from_the_shifted_deflection():
    """Exact: the interval's ends are the paths identified from the deflection ± z·SD."""
    model = MODELS["hencky"]
    defl = float(model.tip_deflection(0.06, Q, 1500.0, 1.5))
    res = identify(model, Q, [(0.06, defl)], k1=1.5)
    depths = np.array([0.06, 0.1, 0.14])
    lo, hi = res.tip_path_interval(depths, INTERVAL_SD, coverage=0.95)
    z = 1.959963984540054
    low_fit = identify(model, Q, [(0.06, defl - z * INTERVAL_SD)], k1=1.5).tip_path(depths)
    high_fit = identify(model, Q, [(0.06, defl + z * INTERVAL_SD)], k1=1.5).tip_path(depths)
    np.testing.assert_allclose(lo, low_fit, rtol=1e-9)
    np.testing.assert_allclose(hi, high_fit, rtol=1e-9)
    assert np.all(lo < res.tip_path(depths)) and np.all(res.tip_path(depths) < hi)


def test_interval_one_observation_covers_the_truth_at_its_coverage():
    """Monte Carlo: noisy observations, intervals built around each estimate, truth inside ~95 % of the time."""
    model = MODELS["hencky"]
    truth_obs = float(model.tip_deflection(0.06, Q, 1500.0, 1.5))
    truth_140 = float(model.tip_deflection(0.14, Q, 1500.0, 1.5))
    rng = np.random.default_rng(7)
    n, hits = 1000, 0
    for _ in range(n):
        res = identify(model, Q, [(0.06, truth_obs + rng.normal(0.0, INTERVAL_SD))], k1=1.5)
        lo, hi = res.tip_path_interval(0.14, INTERVAL_SD)
        hits += bool(lo <= truth_140 <= hi)
    assert abs(hits / n - 0.95) < 4 * math.sqrt(0.95 * 0.05 / n)


def test_interval_several_observations_delta_method_coverage():
    model = MODELS["hencky"]
    depths = np.array([0.04, 0.06, 0.08])
    truth = model.tip_deflection(depths, Q, 1500.0, 1.5)
    truth_140 = float(model.tip_deflection(0.14, Q, 1500.0, 1.5))
    rng = np.random.default_rng(8)
    n, hits = 200, 0
    for _ in range(n):
        res = identify(model, Q, list(zip(depths, truth + rng.normal(0.0, INTERVAL_SD, 3))))
        lo, hi = res.tip_path_interval(0.14, INTERVAL_SD)
        hits += bool(lo <= truth_140 <= hi)
    assert 0.88 <= hits / n <= 0.99  # linearised: close to, not exactly, 95 %


def test_interval_shrinks_to_the_path_and_widens_with_the_sd():
    model = MODELS["hencky"]
    depths = np.array([0.04, 0.06, 0.08])
    res = identify(model, Q, list(zip(depths, model.tip_deflection(depths, Q, 800.0, 1.8))))
    d = np.array([0.1, 0.14])
    path = res.tip_path(d)
    widths = [np.subtract(*res.tip_path_interval(d, sd)[::-1]) for sd in (1e-9, 1e-5, 1e-4)]
    np.testing.assert_allclose(widths[1] / widths[0], 1e4, rtol=1e-9)  # linear in the SD (delta method)
    np.testing.assert_allclose(widths[2] / widths[1], 10.0, rtol=1e-9)
    assert np.all(widths[0] < 1e-5 * np.abs(path))
    lo, hi = res.tip_path_interval(d, 1e-5)
    np.testing.assert_allclose(0.5 * (lo + hi), path, rtol=1e-12)


def test_interval_with_k1_free_from_one_observation_contains_the_family_band():
    model = MODELS["hencky"]
    res = identify(model, Q, [(0.06, float(model.tip_deflection(0.06, Q, 1500.0, 1.5)))])
    d = np.array([0.08, 0.14])
    band_lo, band_hi = res.tip_path_band(d)
    lo, hi = res.tip_path_interval(d, INTERVAL_SD)
    assert np.all(lo < band_lo) and np.all(band_hi < hi)


def test_interval_beyond_the_reachable_range_uses_the_limits():
    """An SD so large that deflection - z·SD < 0 and + z·SD > reach: from the axis to the k0 = 0 path."""
    model = MODELS["hencky"]
    defl = float(model.tip_deflection(0.06, Q, 1500.0, 1.5))
    res = identify(model, Q, [(0.06, defl)], k1=1.5)
    lo, hi = res.tip_path_interval([0.1, 0.14], 0.2)
    np.testing.assert_array_equal(lo, [0.0, 0.0])
    np.testing.assert_allclose(hi, model.tip_deflection(np.array([0.1, 0.14]), Q, 0.0, 1.5), rtol=1e-12)


def test_interval_is_infinite_when_the_fit_cannot_determine_the_parameters():
    """One observation, k1 fitted by least squares (no family): nothing bounds the path."""
    res = identify(MODELS["hencky"], Q, [(0.06, 1.5e-3)], method="least-squares")
    lo, hi = res.tip_path_interval([0.1, 0.14], INTERVAL_SD)
    assert np.all(np.isneginf(lo)) and np.all(np.isposinf(hi))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"deflection_sd": 0.0}, "deflection_sd must be > 0 m"),
        ({"deflection_sd": math.nan}, "deflection_sd must be a finite number > 0 m"),
        ({"deflection_sd": 1e-5, "coverage": 1.0}, r"coverage must be in \(0, 1\)"),
        ({"deflection_sd": 1e-5, "coverage": 0.0}, r"coverage must be in \(0, 1\]"),
    ],
)
def test_interval_bad_input(kwargs, match):
    res = identify(MODELS["hencky"], Q, [(0.06, 1.5e-3)], k1=1.5)
    with pytest.raises(ValueError, match=match):
        res.tip_path_interval(0.14, **kwargs)
