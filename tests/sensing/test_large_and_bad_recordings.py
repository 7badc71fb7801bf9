"""Recordings that are large, start in contact, or hold bad values (issue 12 items 3, 19, 21, 23).

Every file is built here; expected values come from the synthetic recordings' known parameters.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import savgol_filter

from needlebend.sensing import recordings as rc
from needlebend.sensing import tip_load as tl
from needlebend.sensing.pipeline import prepare_axial, run_virtual_sensor
from needlebend.sensing.synthetic import synthetic_axial_recording
from needlebend.sensing.virtual_sensor import MAX_SENSOR_OFFSET, estimate_tip_deflection

BETA = math.radians(20.0)


def _write(path, header, rows, extra_lines=()):
    lines = [header] + [",".join(f"{v:.9g}" for v in r) for r in rows]
    for at, line in extra_lines:
        lines.insert(at, line)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _axial_rows(rec):
    return np.column_stack([rec.depth * 1e3, rec.force])


# ---------------------------------------------------------------------- item 3: the tare
def test_recording_starting_in_contact_is_not_tared_by_one_sample(tmp_path):
    rec = synthetic_axial_recording(approach=0.0, noise=0.0, bias=0.0)
    start = int(np.flatnonzero(rec.depth >= 0)[0])
    path = _write(tmp_path / "contact.csv", "depth_mm,axial_force_n", _axial_rows(rec)[start:])
    read = rc.read_axial_force_csv(path)
    assert read.depth[0] == 0.0
    prepared, tare = prepare_axial(read)
    assert tare is not None and tare.n_samples == 0 and "tare skipped" in tare.note
    assert np.array_equal(prepared.force, read.force)  # nothing subtracted
    trial = tl.identify_tip_load([prepared], thickness=0.02, bevel_angle=BETA).trials[0]
    assert trial.axial_force == pytest.approx(0.5, rel=1e-6)
    with pytest.raises(ValueError, match="at least 5 samples before tissue contact"):
        rc.remove_tare(read)


def test_tare_is_the_mean_of_the_samples_strictly_before_contact():
    rec = synthetic_axial_recording(approach=0.003, noise=0.0, bias=0.07)
    pre = rec.depth < 0
    assert pre.sum() >= rc.MIN_TARE_SAMPLES
    rec = rc.AxialForceRecording(depth=rec.depth, force=rec.force + np.where(rec.depth == 0, 5.0, 0.0),
                                 time=rec.time, rows=rec.rows, source="r")
    tared, tare = rc.remove_tare(rec)
    assert tare.n_samples == int(pre.sum())
    assert tare.force == pytest.approx(0.07, rel=1e-12)  # the sample at depth 0 (in contact) is not averaged


# ---------------------------------------------------------------------- item 19: a huge cell
@pytest.mark.parametrize("kind", ["axial", "force-torque"])
def test_a_five_megabyte_cell_is_a_one_line_error_naming_file_and_row(tmp_path, kind):
    if kind == "axial":
        header, reader = "depth_mm,axial_force_n", rc.read_axial_force_csv
        rows = ["-1,0", "0,0.1", "x" * 5_000_000 + ",0.2", "2,0.3"]
    else:
        header, reader = "time_s,depth_mm,force_y_n,moment_x_nm", rc.read_force_torque_csv
        rows = ["0,-1,0,0", "0.001,0,0.1,0", "0.002,1," + "7" * 5_000_000 + "x,0", "0.003,2,0,0"]
    path = tmp_path / "huge.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(ValueError) as info:
        reader(path)
    message = str(info.value)
    assert "\n" not in message and len(message) < 400
    assert str(path) in message and "row 4" in message


# ---------------------------------------------------------------------- item 21: values taken as valid
def test_sensor_offset_beyond_its_range_is_refused():
    f = np.zeros(5)
    with pytest.raises(ValueError, match=rf"sensor_offset must be in \[0, {MAX_SENSOR_OFFSET:g}\] m"):
        estimate_tip_deflection(f, f, np.linspace(0, 0.05, 5), model=3, needle_length=0.2, flexural_rigidity=0.016,
                                sensor_offset=1e305)


@pytest.mark.parametrize("thickness", [0.5, 1e305])
def test_thickness_beyond_the_recording_is_refused(thickness):
    rec = synthetic_axial_recording(noise=0.0)
    with pytest.raises(ValueError, match=r"thickness must be in \(0, [0-9.]+\) mm"):
        tl.identify_trial(rec.depth, rec.force, thickness=thickness, bevel_angle=BETA)


# ---------------------------------------------------------------------- item 23: large recordings
@pytest.mark.parametrize(("n", "window", "order", "deriv"), [(3000, 301, 2, 0), (5000, 1001, 2, 1), (2001, 2001, 3, 0),
                                                              (20000, 4001, 2, 2), (1000, 11, 2, 1)])
def test_fast_savgol_equals_scipys(n, window, order, deriv):
    x = np.cumsum(np.random.default_rng(n).standard_normal(n)) + 3.0
    want = savgol_filter(x, window, order, deriv=deriv, mode="interp")
    assert np.max(np.abs(rc.savgol(x, window, order, deriv=deriv) - want)) <= 1e-12 * np.max(np.abs(want))


def test_fast_and_csv_readers_agree_and_keep_row_numbers(tmp_path):
    rng = np.random.default_rng(3)
    rows = np.column_stack([np.arange(50) / 1e3, np.linspace(-2, 20, 50), rng.normal(0, 1, 50), rng.normal(0, 0.01, 50)])
    header = "time_s,depth_mm,force_y_n,moment_x_nm"
    plain = rc.read_force_torque_csv(_write(tmp_path / "plain.csv", header, rows))
    # a blank and an empty row among the rows send the file down the csv reader's path
    odd = rc.read_force_torque_csv(_write(tmp_path / "odd.csv", header, rows, [(9, ""), (20, ",,,")]))
    assert isinstance(rc._read_table(tmp_path / "plain.csv").cells, np.ndarray)
    assert not isinstance(rc._read_table(tmp_path / "odd.csv").cells, np.ndarray)
    for key in ("time", "depth", "force", "moment"):
        assert np.array_equal(getattr(plain, key), getattr(odd, key))
    assert np.array_equal(plain.rows, np.arange(2, 52))
    assert odd.rows[7] == 9 and odd.rows[8] == 11 and odd.rows[-1] == 53
    bad = rows.copy()
    bad[17, 2] = np.nan
    with pytest.raises(ValueError, match="force_y_n at row 19 must be a finite number"):
        rc.read_force_torque_csv(_write(tmp_path / "nan.csv", header, bad))


def test_a_long_recording_gives_the_tip_load_of_its_parameters(tmp_path):
    # 10⁵ samples over 43 mm: smoothing windows of thousands of samples (the FFT path)
    rec = synthetic_axial_recording(axial_force=0.8, friction_per_length=12.0, noise=0.002, rate=20_000.0, seed=5)
    assert rec.depth.size > 100_000
    path = _write(tmp_path / "long.csv", "depth_mm,axial_force_n", _axial_rows(rec))
    prepared, tare = prepare_axial(rc.read_axial_force_csv(path))
    trial = tl.identify_tip_load([prepared], thickness=0.02, bevel_angle=BETA).trials[0]
    assert trial.axial_force == pytest.approx(0.8, abs=0.01)
    assert abs(trial.exit_depth - 0.02) < 0.25e-3
    assert trial.transverse_load == pytest.approx(0.8 / math.tan(BETA), abs=0.03)


def test_virtual_sensor_on_a_long_recording_runs(tmp_path):
    n = 200_000
    t = np.arange(n) / 1e3
    depth = np.linspace(-5, 120, n)
    force = 0.002 * np.clip(depth, 0, None)
    rows = np.column_stack([t, depth, force, 0.05 * force])
    rec = rc.read_force_torque_csv(_write(tmp_path / "ft.csv", "time_s,depth_mm,force_y_n,moment_x_nm", rows))
    run = run_virtual_sensor(rec, model=3, needle_length=0.2, flexural_rigidity=0.0157)
    assert run.tare is not None and run.tare.n_samples > 0
    assert run.result.tip_deflection.shape == (n,) and np.all(np.isfinite(run.result.tip_deflection))
