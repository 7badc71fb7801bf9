"""Metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from needlebend.experiments import metrics as mt


def test_mae_and_max_error_hand_values():
    est, truth = [1.0, 2.0, 4.0], [1.0, 1.0, 1.0]
    assert mt.mae(est, truth) == pytest.approx(4.0 / 3.0)
    assert mt.max_error(est, truth) == 3.0
    assert mt.mae([2.0], [2.0]) == 0.0


def test_error_at_depth_is_signed_truth_minus_estimate_interpolated():
    depth = [0.0, 10.0, 20.0, 30.0]
    truth = [0.0, 1.0, 2.0, 3.0]
    est = [0.0, 0.5, 2.5, 3.0]
    # at 15: truth 1.5, estimate 1.5 → 0; at 12.5: truth 1.25, est 1.0 → 0.25
    assert mt.error_at_depth(est, truth, depth, 15.0) == pytest.approx(0.0)
    assert mt.error_at_depth(est, truth, depth, 12.5) == pytest.approx(0.25)
    assert mt.error_at_depth(est, truth, depth, 20.0) == pytest.approx(-0.5)
    assert mt.error_at_depth(est, truth, depth, 0.0) == 0.0


def test_value_at_depth_first_crossing_and_range():
    depth = [0.0, 1.0, 2.0, 1.0, 3.0]  # retraction then re-insertion
    vals = [0.0, 10.0, 20.0, 99.0, 30.0]
    assert mt.value_at_depth(vals, depth, 1.5) == pytest.approx(15.0)
    with pytest.raises(ValueError, match=r"depth must be within the recording, max 3 \(got 4\)"):
        mt.value_at_depth(vals, depth, 4.0)
    with pytest.raises(ValueError, match=r"depth must be within the recording, min 0 \(got -1\)"):
        mt.value_at_depth(vals, depth, -1.0)


def test_mean_and_standard_error_hand_values():
    s = mt.mean_and_standard_error([1.0, 2.0, 3.0])
    assert (s.mean, s.std, s.n) == (2.0, 1.0, 3)
    assert s.standard_error == pytest.approx(1.0 / math.sqrt(3.0))
    one = mt.mean_and_standard_error([4.2])
    assert one.mean == 4.2 and math.isnan(one.std) and math.isnan(one.standard_error)


def test_table_one_hand_values():
    depths = [np.array([0.0, 30.0, 60.0, 90.0])] * 2
    truths = [np.array([0.0, 1.0, 2.0, 3.0]), np.array([0.0, 1.0, 4.0, 5.0])]
    ests = [np.array([0.0, 1.5, 2.0, 0.0]), np.array([0.0, 1.0, 3.0, 5.0])]
    row = mt.table_one(ests, truths, depths, 60.0)
    # samples with 0 < depth <= 60: trial 1 errors 0.5, 0 → 0.25; trial 2: 0, 1 → 0.5
    assert row.mae == pytest.approx(0.375)
    assert row.mean_abs_deflection == pytest.approx(3.0)  # |mean(2, 4)|
    assert row.standard_error == pytest.approx(math.sqrt(2.0) / math.sqrt(2.0))  # σ = √2, n = 2
    assert row.n_trials == 2 and row.depth == 60.0


@pytest.mark.parametrize(
    ("call", "msg"),
    [
        (lambda: mt.mae([1.0, 2.0], [1.0]), "one shape"),
        (lambda: mt.mae([], []), "at least one sample"),
        (lambda: mt.max_error([1.0, math.nan], [1.0, 1.0]), r"estimate must be finite \(got nan at sample 1\)"),
        (lambda: mt.mean_and_standard_error([]), "at least one trial"),
        (lambda: mt.table_one([], [], [], 1.0), "one array per trial"),
        (lambda: mt.table_one([[1.0]], [[1.0]], [[-1.0]], 1.0), r"reach into \(0, 1\]"),
    ],
)
def test_errors(call, msg):
    with pytest.raises(ValueError, match=msg):
        call()


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=50), st.floats(-10, 10))
def test_mae_properties(values, shift):
    x = np.array(values)
    assert mt.mae(x, x) == 0.0
    assert mt.mae(x + shift, x) == pytest.approx(abs(shift), abs=1e-9)
    assert mt.mae(x + shift, x) <= mt.max_error(x + shift, x) + 1e-12
