"""Tip-load identification (Rossa et al. §V-C, eq. 15, Table I)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from needlebend.sensing import tip_load as tl
from needlebend.sensing.synthetic import synthetic_axial_recording

BETA = math.radians(20.0)


@pytest.mark.parametrize(("p", "q"), [(1.141, 3.136), (0.536, 1.473), (0.513, 1.409)])
def test_q_from_p_reproduces_seed_table_i(p, q):
    # Tissues 1, 3 and 4 of Rossa et al. Table I. (Tissue 2's P = 0.413 N would give
    # Q = 1.135 N, not the printed 1.369 N: that column is inconsistent in the paper.)
    rec = synthetic_axial_recording(axial_force=p, friction_per_length=8.0, noise=0.0)
    t = tl.identify_trial(rec.depth, rec.force, thickness=0.02, bevel_angle=BETA)
    assert t.transverse_load == pytest.approx(q, abs=1.5e-3)


def test_noise_free_recovery_is_exact():
    rec = synthetic_axial_recording(axial_force=0.8, friction_per_length=12.0, noise=0.0)
    t = tl.identify_trial(rec.depth, rec.force, thickness=0.02, bevel_angle=BETA)
    assert t.friction_per_length == pytest.approx(12.0, rel=1e-12)
    assert t.plateau_force == pytest.approx(0.24, rel=1e-12)
    assert t.axial_force == pytest.approx(0.8, rel=1e-12)
    assert t.axial_force_spread < 1e-12
    assert t.transverse_load == pytest.approx(0.8 / math.tan(BETA), rel=1e-12)
    assert t.exit_detected and abs(t.exit_depth - 0.02) < 0.5e-3


@settings(max_examples=30, deadline=None)
@given(
    p=st.floats(0.1, 3.0), b=st.floats(0.0, 40.0), d1=st.floats(0.008, 0.05),
    seed=st.integers(0, 10_000),
)
@example(p=0.125, b=0.0, d1=0.03125, seed=144)  # exit was 1.16 mm early (fixed cutting line from a noise peak)
def test_recovery_with_noise(p, b, d1, seed):
    rec = synthetic_axial_recording(thickness=d1, axial_force=p, friction_per_length=b, noise=0.005, seed=seed)
    t = tl.identify_trial(rec.depth, rec.force, thickness=d1, bevel_angle=BETA)
    # the sweep in docs/virtual_sensor.md gives at most 0.064 mm over these
    # ranges; a least-squares fit has a spread of 0.036 mm at P = 0.1 N
    assert abs(t.exit_depth - d1) < 0.25e-3
    assert t.axial_force == pytest.approx(p, abs=0.01)
    assert t.friction_per_length == pytest.approx(b, abs=0.01 / d1)


def test_exit_at_low_fall_to_noise_without_friction():
    # Regression: with b = 0 the peak of the smoothed force is a noise maximum
    # early in the cutting phase; the cutting line was fitted over 1.5 mm
    # before it, extrapolated 15 mm with a slope of 1.7 N/m from noise, and
    # held fixed in the corner fit, which put the exit 1.16 mm early.
    rec = synthetic_axial_recording(
        thickness=0.03125, axial_force=0.125, friction_per_length=0.0, noise=0.005, seed=144
    )
    e = tl.detect_exit(rec.depth, rec.force, thickness=0.03125)
    assert abs(e - 0.03125) < 0.1e-3


@pytest.mark.parametrize("d1", [0.008, 0.05])
def test_exit_without_friction_over_seeds(d1):
    # a fall of 20 σ: the Cramér–Rao spread of the exit is about 0.035 mm
    errors = [
        tl.detect_exit(r.depth, r.force, thickness=d1) - d1
        for r in (
            synthetic_axial_recording(thickness=d1, axial_force=0.1, friction_per_length=0.0, noise=0.005, seed=k)
            for k in range(10)
        )
    ]
    assert max(abs(x) for x in errors) < 0.15e-3


def test_exit_override_and_its_range():
    rec = synthetic_axial_recording(noise=0.0)
    t = tl.identify_trial(rec.depth, rec.force, thickness=0.02, bevel_angle=BETA, exit_depth=0.02)
    assert not t.exit_detected and t.exit_depth == 0.02
    assert t.axial_force == pytest.approx(0.5, rel=1e-12)
    with pytest.raises(ValueError, match=r"exit depth must be in \(0, 40 mm\) mm|exit depth must be in \(0, 40\) mm"):
        tl.identify_trial(rec.depth, rec.force, thickness=0.02, bevel_angle=BETA, exit_depth=0.05)


def test_no_exit_in_the_data():
    d = np.linspace(-0.002, 0.03, 400)
    f = 10.0 * np.clip(d, 0, None) + 0.3 * (d > 0) + np.random.default_rng(0).normal(0, 0.005, d.size)
    with pytest.raises(ValueError, match="axial force must fall clearly when the tip exits"):
        tl.identify_trial(d, f, thickness=0.02, bevel_angle=BETA)


def test_plateau_must_exist():
    rec = synthetic_axial_recording(travel_after_exit=0.004, noise=0.0)
    with pytest.raises(ValueError, match="must go on past the exit"):
        tl.identify_trial(rec.depth, rec.force, thickness=0.02, bevel_angle=BETA)


def test_retraction_at_the_end_is_ignored():
    rec = synthetic_axial_recording(noise=0.0)
    d = np.concatenate([rec.depth, rec.depth[::-1][1:200]])
    f = np.concatenate([rec.force, -0.3 * np.ones(199)])
    a = tl.identify_trial(rec.depth, rec.force, thickness=0.02, bevel_angle=BETA)
    b = tl.identify_trial(d, f, thickness=0.02, bevel_angle=BETA)
    assert a == b


def test_negative_force_is_rejected():
    rec = synthetic_axial_recording(noise=0.0)
    for exit_depth in (None, 0.02):
        with pytest.raises(ValueError, match="axial force must be positive against the insertion"):
            tl.identify_trial(rec.depth, -rec.force, thickness=0.02, bevel_angle=BETA, exit_depth=exit_depth)


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"thickness": 0.0}, "thickness must be > 0"),
        ({"bevel_angle": 0.0}, r"bevel angle must be in \(0, 90\) degrees"),
        ({"bevel_angle": math.pi / 2}, r"bevel angle must be in \(0, 90\) degrees"),
        ({"cutting_window": (0.9, 0.2)}, "cutting_window must be"),
        ({"plateau_margin": -1.0}, "plateau_margin must be > 0"),
    ],
)
def test_parameter_errors(kw, msg):
    rec = synthetic_axial_recording(noise=0.0)
    args = {"thickness": 0.02, "bevel_angle": BETA}
    args.update(kw)
    with pytest.raises(ValueError, match=msg):
        tl.identify_trial(rec.depth, rec.force, **args)


def test_short_or_bad_arrays():
    with pytest.raises(ValueError, match="at least 10 samples"):
        tl.identify_trial([0, 1], [0, 1], thickness=0.02, bevel_angle=BETA)
    with pytest.raises(ValueError, match="one length"):
        tl.identify_trial(np.zeros(20), np.zeros(21), thickness=0.02, bevel_angle=BETA)


def test_trials_mean_and_std_as_table_i():
    params = [(1.10, 10.0), (1.20, 11.0), (1.15, 9.0), (1.12, 10.5)]
    recs = [
        replace(synthetic_axial_recording(axial_force=p, friction_per_length=b, noise=0.0), source=f"t{k}.csv")
        for k, (p, b) in enumerate(params)
    ]
    s = tl.identify_tip_load(recs, thickness=0.02, bevel_angle=BETA)
    q = np.array([p for p, _ in params]) / math.tan(BETA)
    assert s.n_trials == 4
    assert s.axial_force == pytest.approx(np.mean([p for p, _ in params]), rel=1e-12)
    assert s.friction_per_length == pytest.approx(np.mean([b for _, b in params]), rel=1e-12)
    assert s.transverse_load == pytest.approx(q.mean(), rel=1e-12)
    assert s.transverse_load_std == pytest.approx(q.std(ddof=1), rel=1e-9)
    assert [t.source for t in s.trials] == ["t0.csv", "t1.csv", "t2.csv", "t3.csv"]
    one = tl.identify_tip_load(recs[:1], thickness=0.02, bevel_angle=BETA)
    assert math.isnan(one.transverse_load_std)
    with pytest.raises(ValueError, match="at least one trial"):
        tl.identify_tip_load([], thickness=0.02, bevel_angle=BETA)


def test_trial_reports_the_windows_it_averaged_over():
    # The windows the trial reports (drawn by ``tip-load --plot``) are the ones its numbers come from:
    # averaging the recording over them again gives F_2 and P back.
    rec = synthetic_axial_recording(axial_force=0.6, friction_per_length=9.0, seed=3)
    t = tl.identify_trial(rec.depth, rec.force, thickness=0.02, bevel_angle=BETA, cutting_window=(0.3, 0.8))
    d, f = np.asarray(rec.depth), np.asarray(rec.force)
    assert t.exit_depth < t.plateau_start < d.max()
    assert np.mean(f[d >= t.plateau_start]) == pytest.approx(t.plateau_force, rel=1e-12)
    lo, hi = t.cutting_depths
    assert (lo, hi) == pytest.approx((0.3 * t.exit_depth, 0.8 * t.exit_depth), rel=1e-12)
    cut = (d >= lo) & (d <= hi)
    assert np.mean(f[cut] - t.friction_per_length * d[cut]) == pytest.approx(t.axial_force, rel=1e-12)
    given_exit = tl.identify_trial(rec.depth, rec.force, thickness=0.02, bevel_angle=BETA, exit_depth=0.021)
    assert given_exit.plateau_start == pytest.approx(0.021 + 0.25 * 0.02, rel=1e-12)
