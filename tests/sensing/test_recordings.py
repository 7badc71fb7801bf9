"""CSV readers, validation messages, tare and Savitzky–Golay smoothing."""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from needlebend.sensing import recordings as rc
from needlebend.sensing.synthetic import synthetic_recording

GOOD = """# needle: 18 G, 200 mm
time_s,depth_mm,force_y_n,moment_x_nm,force_z_n
0.000,-1.0,0.010,0.0010,0.5
0.001,-0.5,0.012,0.0012,0.5
0.002,0.0,0.011,0.0011,0.6

0.003,0.5,0.050,0.0020,0.7
0.004,1.0,0.090,0.0030,0.9
"""


def write(tmp_path, text, name="rec.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_documented_layout_in_si(tmp_path):
    rec = rc.read_force_torque_csv(write(tmp_path, GOOD))
    assert len(rec) == 5
    np.testing.assert_allclose(rec.depth, [-1e-3, -0.5e-3, 0.0, 0.5e-3, 1e-3])
    np.testing.assert_allclose(rec.force, [0.010, 0.012, 0.011, 0.050, 0.090])
    np.testing.assert_allclose(rec.moment, [0.0010, 0.0012, 0.0011, 0.0020, 0.0030])
    assert rec.sample_rate == pytest.approx(1000.0)
    # spreadsheet rows: the comment is row 1, the header row 2, the blank line 6 is skipped
    assert rec.rows.tolist() == [3, 4, 5, 7, 8]
    np.testing.assert_allclose(rec.extra["force_z_n"], [0.5, 0.5, 0.6, 0.7, 0.9])


def test_column_mapping_with_scale(tmp_path):
    text = "t,z [mm],Fy,Mx [N*mm]\n0,0,0.1,100\n0.01,1,0.2,200\n0.02,2,0.3,-300\n"
    cols = {"time_s": "t", "depth_mm": "z [mm]", "force_y_n": "Fy", "moment_x_nm": ("Mx [N*mm]", 1e-3)}
    rec = rc.read_force_torque_csv(write(tmp_path, text), columns=cols)
    np.testing.assert_allclose(rec.moment, [0.1, 0.2, -0.3])
    np.testing.assert_allclose(rec.time, [0, 0.01, 0.02])


def test_parse_column_mapping():
    got = rc.parse_column_mapping(["moment_x_nm=Mx_Nmm*0.001", "force_y_n = Fy "], rc.FORCE_TORQUE_COLUMNS)
    assert got == {"moment_x_nm": ("Mx_Nmm", 0.001), "force_y_n": ("Fy", 1.0)}
    with pytest.raises(ValueError, match="column mapping must be CANONICAL=HEADER"):
        rc.parse_column_mapping(["moment_x_nm"], rc.FORCE_TORQUE_COLUMNS)
    with pytest.raises(ValueError, match="column mapping name must be one of"):
        rc.parse_column_mapping(["torque=Mx"], rc.FORCE_TORQUE_COLUMNS)
    with pytest.raises(ValueError, match="column mapping scale must be finite and non-zero"):
        rc.parse_column_mapping(["force_y_n=Fy*0"], rc.FORCE_TORQUE_COLUMNS)
    with pytest.raises(ValueError, match="column mapping scale must be a number"):
        rc.parse_column_mapping(["force_y_n=Fy*abc"], rc.FORCE_TORQUE_COLUMNS)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "time_s,depth_mm,force_y_n\n0,0,0\n0.001,0,0\n",
            r"column moment_x_nm must be in the header of .*rec.csv \(got time_s, depth_mm, force_y_n\)",
        ),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.001,0,abc,0\n",
         r"force_y_n at row 3 must be a number \(got 'abc'\)"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.001,0,0,nan\n0.002,0,0,0\n",
         r"moment_x_nm at row 3 must be a finite number \(got 'nan'\)"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.001,0,,0\n",
         r"force_y_n at row 3 must be a number \(got ''\)"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.002,0,0,0\n0.001,0,0,0\n",
         r"time_s at row 4 must increase strictly \(got 0.001 after 0.002\)"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.001,0,0,0\n0.001,0,0,0\n",
         r"time_s at row 4 must increase strictly"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n" + "".join(f"{t},0,0,0\n" for t in (0, 0.001, 0.002, 0.003, 0.1, 0.101)),
         r"time_s at row 6 must keep a steady sample rate, steps within ×5 of the median 0.001 s \(got a step of 0.097 s\)"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.001,0,0,1000\n",
         r"moment_x_nm at row 3 must be within ±10 N·m \(got 1000; is the column in N·mm\?"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.001,0,500,0\n",
         r"force_y_n at row 3 must be within ±100 N"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.001,5000,0,0\n",
         r"depth_mm at row 3 must be within ±1000 mm"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n0.001,0,0\n",
         r"row 3 must have 4 fields like the header \(got 3\)"),
        ("time_s,depth_mm,force_y_n,force_y_n,moment_x_nm\n0,0,0,0,0\n",
         r"header must name each column once \(got 'force_y_n' twice\)"),
        ("", r"must have a header line \(got an empty file\)"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n", r"must have at least 2 data rows \(got 0\)"),
        ("time_s,depth_mm,force_y_n,moment_x_nm\n0,0,0,0\n", r"must have at least 2 data rows \(got 1\)"),
    ],
)
def test_validation_messages_name_row_and_column(tmp_path, text, message):
    with pytest.raises(ValueError, match=message) as info:
        rc.read_force_torque_csv(write(tmp_path, text))
    assert "\n" not in str(info.value)


def test_missing_file():
    with pytest.raises(ValueError, match=r"recording must be an existing file \(got 'nope.csv'\)"):
        rc.read_force_torque_csv("nope.csv")


def test_mapped_missing_column_says_so(tmp_path):
    with pytest.raises(ValueError, match=r"column Mx \(mapped from moment_x_nm\) must be in the header"):
        rc.read_force_torque_csv(write(tmp_path, GOOD), columns={"moment_x_nm": "Mx"})
    with pytest.raises(ValueError, match="columns key must be one of"):
        rc.read_force_torque_csv(write(tmp_path, GOOD), columns={"torque": "Mx"})


def test_rate_ratio_is_configurable(tmp_path):
    text = "time_s,depth_mm,force_y_n,moment_x_nm\n" + "".join(f"{t},0,0,0\n" for t in (0, 0.001, 0.002, 0.003, 0.006))
    p = write(tmp_path, text)
    rc.read_force_torque_csv(p)  # a step of 3× the median is fine by default
    with pytest.raises(ValueError, match="steady sample rate"):
        rc.read_force_torque_csv(p, max_rate_ratio=2.0)
    with pytest.raises(ValueError, match="max_rate_ratio must be > 1"):
        rc.read_force_torque_csv(p, max_rate_ratio=1.0)


def test_readers_never_modify_the_input(tmp_path):
    p = write(tmp_path, GOOD)
    before = (hashlib.sha256(p.read_bytes()).hexdigest(), os.stat(p).st_mtime_ns)
    rec = rc.read_force_torque_csv(p)
    rc.smooth(rc.remove_tare(rec, contact_depth=0.01)[0], 3, 1)
    assert (hashlib.sha256(p.read_bytes()).hexdigest(), os.stat(p).st_mtime_ns) == before


def test_write_csv_refuses_protected_and_round_trips(tmp_path):
    p = write(tmp_path, GOOD)
    with pytest.raises(ValueError, match="output must not be an input file"):
        rc.write_csv(p, {"a": [1.0]}, protect=[p])
    alias = tmp_path / "sub" / ".." / "rec.csv"
    (tmp_path / "sub").mkdir()
    with pytest.raises(ValueError, match="output must not be an input file"):
        rc.write_csv(alias, {"a": [1.0]}, protect=[p])
    assert p.read_text() == GOOD
    out = rc.write_csv(tmp_path / "o.csv", {"time_s": [0, 0.001], "depth_mm": [0, 1], "force_y_n": [0.1, 0.2], "moment_x_nm": [0, 0.01]})
    rec = rc.read_force_torque_csv(out)
    np.testing.assert_allclose(rec.moment, [0, 0.01])
    with pytest.raises(ValueError, match="columns must all have one length"):
        rc.write_csv(tmp_path / "bad.csv", {"a": [1.0], "b": [1.0, 2.0]})


def test_axial_reader_time_optional(tmp_path):
    rec = rc.read_axial_force_csv(write(tmp_path, "depth_mm,axial_force_n\n0,0\n1,0.2\n2,0.4\n"))
    assert rec.time is None and len(rec) == 3
    np.testing.assert_allclose(rec.depth, [0, 1e-3, 2e-3])
    rec = rc.read_axial_force_csv(write(tmp_path, "time_s,depth_mm,axial_force_n\n0,0,0\n0.1,1,0.2\n0.2,2,0.4\n"))
    np.testing.assert_allclose(rec.time, [0, 0.1, 0.2])
    with pytest.raises(ValueError, match="time_s at row 3 must increase strictly"):
        rc.read_axial_force_csv(write(tmp_path, "time_s,depth_mm,axial_force_n\n0,0,0\n0,1,0.2\n"))
    with pytest.raises(ValueError, match="column axial_force_n must be in the header"):
        rc.read_axial_force_csv(write(tmp_path, "depth_mm,force\n0,0\n1,1\n"))
    with pytest.raises(ValueError, match=r"column T \(mapped from time_s\) must be in the header"):
        rc.read_axial_force_csv(write(tmp_path, "depth_mm,axial_force_n\n0,0\n1,1\n"), columns={"time_s": "T"})
    with pytest.raises(ValueError, match="axial_force_n at row 3 must be within ±100 N"):
        rc.read_axial_force_csv(write(tmp_path, "depth_mm,axial_force_n\n0,0\n1,1000\n"))


def test_tare_removes_the_pre_contact_bias():
    syn = synthetic_recording(force_noise=0.0, moment_noise=0.0, force_bias=0.03, moment_bias=-0.004)
    rec, tare = rc.remove_tare(syn.as_recording())
    assert tare.force == pytest.approx(0.03) and tare.moment == pytest.approx(-0.004)
    assert tare.n_samples == int(np.sum(syn.depth < 0))  # strictly before contact
    np.testing.assert_allclose(rec.force, syn.true_force, atol=1e-12)
    np.testing.assert_allclose(rec.moment, syn.true_moment, atol=1e-12)
    assert syn.force[0] == pytest.approx(0.03)  # the input is untouched


def test_tare_needs_pre_contact_samples(tmp_path):
    rec = rc.read_force_torque_csv(write(tmp_path, "time_s,depth_mm,force_y_n,moment_x_nm\n0,1,0,0\n0.001,2,0,0\n"))
    with pytest.raises(ValueError, match=r"recording must have at least 5 samples before tissue contact \(depth_mm < 0\) for a tare \(got 0 in"):
        rc.remove_tare(rec)
    with pytest.raises(ValueError, match=r"\(depth_mm < 1.5\) for a tare \(got 1 in"):
        rc.remove_tare(rec, contact_depth=1.5e-3)  # one sample is not a bias estimate
    assert "tare skipped: 1 sample before" in rc.tare_skip_note(rec, contact_depth=1.5e-3)


@pytest.mark.parametrize(
    ("window", "order", "n"),
    [(4, 2, 10), (3, 3, 10), (11, 2, 10), (0, 0, 10), (2.0, 1, 10), (True, 0, 10), (5, -1, 10)],
)
def test_savgol_rejects_bad_windows(window, order, n):
    with pytest.raises(ValueError, match="smoothing (window|order) must be"):
        rc.savgol(np.zeros(n), window, order)


@settings(max_examples=40, deadline=None)
@given(
    a=st.floats(-10, 10), b=st.floats(-10, 10), c=st.floats(-10, 10),
    half=st.integers(1, 20), n=st.integers(45, 200),
)
def test_savgol_order_2_keeps_quadratics(a, b, c, half, n):
    x = np.linspace(-1, 1, n)
    y = a + b * x + c * x**2
    np.testing.assert_allclose(rc.savgol(y, 2 * half + 1, 2), y, atol=1e-9)


def test_smoothing_reduces_noise():
    syn = synthetic_recording(force_noise=0.01, moment_noise=1e-3, seed=5)
    sm = rc.smooth(syn.as_recording(), 101, 2)
    assert np.std(sm.force - syn.true_force) < 0.25 * np.std(syn.force - syn.true_force)
    assert np.std(sm.moment - syn.true_moment) < 0.25 * np.std(syn.moment - syn.true_moment)


def test_synthetic_csv_round_trip(tmp_path):
    syn = synthetic_recording(seed=2)
    p = syn.to_csv(tmp_path / "syn.csv")
    rec = rc.read_force_torque_csv(p)
    np.testing.assert_allclose(rec.force, syn.force, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rec.depth, syn.depth, atol=1e-12)
    np.testing.assert_allclose(rec.extra["true_deflection_mm"], syn.true_deflection * 1e3, atol=1e-9)
