"""CLI commands ``virtual-sensor`` and ``tip-load``: outputs and every bad-input class."""

from __future__ import annotations

import hashlib
import json
import math
import re

import click
import numpy as np
import pytest
from click.testing import CliRunner

from needlebend.sensing import virtual_sensor as vs
from needlebend.cli.sensing import register
from needlebend.model.needle import Needle
from needlebend.sensing.recordings import read_force_torque_csv, remove_tare, write_csv
from needlebend.sensing.synthetic import synthetic_axial_recording, synthetic_recording


@click.group()
def group():
    """Test group standing in for the main ``needlebend`` group."""


register(group)

# our own messages: "<field> must ... (got ...)"; click's own type errors: "Invalid value for '--x': ..."
ONE_LINE = re.compile(r"^(\S.* must .*\(got .*\)|Invalid value for '--[a-z-]+': .*)$")


def ok(args):
    res = CliRunner().invoke(group, [str(a) for a in args])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return res.output


def fail(args) -> str:
    """Bad input: a one-line UsageError (exit code 2), never a traceback."""
    args = [str(a) for a in args]
    res = CliRunner().invoke(group, args, standalone_mode=False)
    exc = res.exception
    assert isinstance(exc, click.UsageError), f"{type(exc).__name__}: {exc}"
    msg = exc.format_message()
    assert exc.exit_code == 2
    assert "\n" not in msg and ONE_LINE.match(msg), msg
    # under click's own standalone handling: exit 2, message shown, no traceback
    res2 = CliRunner().invoke(group, args)
    assert res2.exit_code == 2 and "Traceback" not in res2.output and msg in res2.output
    return msg


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    syn = synthetic_recording(distribution="uniform", final_depth=0.08, seed=4, force_bias=0.01, moment_bias=0.001)
    rec = syn.to_csv(d / "rec.csv")
    axial = []
    for k, p in enumerate([0.50, 0.55, 0.45]):
        a = synthetic_axial_recording(axial_force=p, friction_per_length=10.0, seed=k)
        axial.append(write_csv(d / f"axial{k}.csv", {"depth_mm": a.depth * 1e3, "axial_force_n": a.force, "time_s": a.time}))
    return {"dir": d, "rec": rec, "syn": syn, "axial": axial}


def vs_args(files, *extra):
    return ["virtual-sensor", files["rec"], "--model", "3", "--gauge", "18", "--length-mm", "200",
            "--r-in-mm", "0.5", "--sensor-offset-mm", "0", *extra]


# ---------------------------------------------------------------------- virtual-sensor: outputs
def test_json_matches_library(files):
    out = json.loads(ok(vs_args(files, "--json", "--smooth", "0")))
    assert {"time_s", "depth_mm", "tip_deflection_mm", "load_1_n", "load_2_n", "flags"} <= set(out)
    rec, _ = remove_tare(read_force_torque_csv(files["rec"]))
    ei = Needle.from_gauge(18, 0.2, inner_radius=0.5e-3).flexural_rigidity
    expect = vs.estimate_tip_deflection(rec.force, rec.moment, rec.depth, model=3, needle_length=0.2, flexural_rigidity=ei)
    np.testing.assert_allclose(out["tip_deflection_mm"], expect.tip_deflection * 1e3, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out["load_1_n"], expect.load_1, rtol=1e-12, atol=1e-12)
    assert len(out["time_s"]) == len(out["depth_mm"]) == len(rec)
    assert out["tare"]["samples"] == int(np.sum(rec.depth < 0))  # strictly before contact
    assert out["tare"]["force_n"] == pytest.approx(0.01, abs=2e-3)
    assert out["flag_counts"]["not_inserted"] == int(np.sum(rec.depth <= 0))
    assert out["needle"]["flexural_rigidity_nm2"] == pytest.approx(ei)
    assert out["smooth"] is None


def test_smoothing_is_on_by_default_with_a_window_of_0_1_s(files):
    """Lehmann et al.'s Savitzky–Golay step (order 2) by default; the window is the odd sample count nearest 0.1 s."""
    from scipy.signal import savgol_filter

    out = json.loads(ok(vs_args(files, "--json")))
    rec, _ = remove_tare(read_force_torque_csv(files["rec"]))
    w = int(round(0.1 * rec.sample_rate))
    w += 1 - w % 2
    assert out["smooth"] == {"window": w, "order": 2} and w >= 5
    ei = Needle.from_gauge(18, 0.2, inner_radius=0.5e-3).flexural_rigidity
    f = savgol_filter(rec.force, w, 2, mode="interp")
    m = savgol_filter(rec.moment, w, 2, mode="interp")
    expect = vs.estimate_tip_deflection(f, m, rec.depth, model=3, needle_length=0.2, flexural_rigidity=ei)
    np.testing.assert_allclose(out["tip_deflection_mm"], expect.tip_deflection * 1e3, rtol=1e-12, atol=1e-12)


def test_error_against_the_recordings_truth_column(files):
    """A recording with true_deflection_mm: the JSON and the table report the estimate's error against it."""
    p = files["dir"] / "with_truth.csv"
    syn = files["syn"]
    syn.to_csv(p, with_truth=True)
    args = vs_args(files, "--json")
    args[1] = p
    out = json.loads(ok(args))
    truth = syn.true_deflection * 1e3
    est = np.array(out["tip_deflection_mm"])
    inserted = np.array(out["depth_mm"]) > 0
    e = est[inserted] - truth[inserted]
    assert out["truth"]["column"] == "true_deflection_mm"
    assert out["truth"]["mean_absolute_error_mm"] == pytest.approx(np.mean(np.abs(e)), rel=1e-9)
    assert out["truth"]["max_absolute_error_mm"] == pytest.approx(np.max(np.abs(e)), rel=1e-9)
    assert out["truth"]["final_error_mm"] == pytest.approx(est[-1] - truth[-1], rel=1e-9, abs=1e-12)
    args = vs_args(files)
    args[1] = p
    text = ok(args)
    assert "column true_deflection_mm" in text and f"{out['truth']['mean_absolute_error_mm']:.3f} mm" in text
    # a recording without one says nothing about it
    bare = files["dir"] / "without_truth.csv"
    syn.to_csv(bare, with_truth=False)
    args = vs_args(files, "--json")
    args[1] = bare
    assert "truth" not in json.loads(ok(args))


def test_estimate_tracks_the_truth(files):
    out = json.loads(ok(vs_args(files, "--json", "--smooth", "101", "--exact-loads")))
    truth = files["syn"].true_deflection * 1e3
    err = np.abs(np.array(out["tip_deflection_mm"]) - truth)
    assert err.mean() < 0.3 and out["exact_loads"] is True and out["smooth"] == {"window": 101, "order": 2}


def test_flips_undo_a_flipped_sensor(files):
    p = files["dir"] / "flipped.csv"
    rec = read_force_torque_csv(files["rec"])
    write_csv(p, {"time_s": rec.time, "depth_mm": rec.depth * 1e3, "force_y_n": -rec.force, "moment_x_nm": -rec.moment}, fmt="%.17g")
    a = json.loads(ok(vs_args(files, "--json")))
    args = vs_args(files, "--json", "--flip-force", "--flip-moment")
    args[1] = p
    b = json.loads(ok(args))
    np.testing.assert_allclose(a["tip_deflection_mm"], b["tip_deflection_mm"], atol=1e-12)


def test_no_tare_and_column_mapping(files):
    p = files["dir"] / "other.csv"
    rec = read_force_torque_csv(files["rec"])
    write_csv(p, {"t": rec.time, "z": rec.depth * 1e3, "Fy": rec.force, "Mx_Nmm": rec.moment * 1e3}, fmt="%.17g")
    args = vs_args(files, "--json", "--no-tare", "--column", "time_s=t", "--column", "depth_mm=z",
                   "--column", "force_y_n=Fy", "--column", "moment_x_nm=Mx_Nmm*0.001")
    args[1] = p
    mapped = json.loads(ok(args))
    plain = json.loads(ok(vs_args(files, "--json", "--no-tare")))
    assert mapped["tare"] is None
    np.testing.assert_allclose(mapped["tip_deflection_mm"], plain["tip_deflection_mm"], rtol=1e-8, atol=1e-9)


def test_out_plot_and_table(files, tmp_path):
    src = files["rec"]
    before = hashlib.sha256(src.read_bytes()).hexdigest()
    out, fig = tmp_path / "res.csv", tmp_path / "fig.png"
    text = ok(vs_args(files, "--out", out, "--plot", fig, "--model", "2"))
    assert "virtual sensor — model 2" in text and "at depth" in text and "δ mm" in text
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = out.read_text().splitlines()[0].split(",")
    assert header[:4] == ["time_s", "depth_mm", "force_y_n", "moment_x_nm"] and "tip_deflection_mm" in header
    assert hashlib.sha256(src.read_bytes()).hexdigest() == before
    # an existing output needs --force
    msg = fail(vs_args(files, "--out", out))
    assert "--out must be a new file, or pass --force" in msg
    ok(vs_args(files, "--out", out, "--force"))


# ---------------------------------------------------------------------- virtual-sensor: bad input
@pytest.mark.parametrize(
    ("change", "expect"),
    [
        ({"--model": None}, "--model must be one of 1, 2, 3 (got nothing)"),
        ({"--model": "4"}, "--model must be one of 1, 2, 3 (got '4')"),
        ({"--model": "two"}, "--model must be one of 1, 2, 3 (got 'two')"),
        ({"--gauge": None}, "--gauge (e.g. 18) or --r-out-mm must be given (got neither)"),
        ({"--gauge": "30"}, "--gauge must be in [16, 25] (got 30)"),
        ({"--gauge": "18.5"}, "--gauge must be an integer in [16, 25] (got 18.5)"),
        ({"--length-mm": "-200"}, "--length-mm must be in (0, 10000] mm (got -200)"),
        ({"--length-mm": "abc"}, "--length-mm must be in (0, 10000] mm (got 'abc')"),
        ({"--length-mm": "inf"}, "--length-mm must be in (0, 10000] mm (got inf)"),
        ({"--r-in-mm": "0.65"}, "--r-in-mm must be in [0, 0.635) mm, the outer radius of 18 G (got 0.65)"),
        ({"--r-in-mm": "-1"}, "--r-in-mm must be a finite number >= 0 mm (got -1)"),
        ({"--sensor-offset-mm": "x"}, "--sensor-offset-mm must be in [0, 1000] mm (got 'x')"),
        ({"--sensor-offset-mm": "-5"}, "--sensor-offset-mm must be in [0, 1000] mm (got -5)"),
        ({"--sensor-offset-mm": "1e308"}, "--sensor-offset-mm must be in [0, 1000] mm (got 1e308)"),
        ({"--length-mm": "50"}, "depth_mm at row "),  # the recording goes to 80 mm
    ],
)
def test_virtual_sensor_option_errors(files, change, expect):
    args = vs_args(files)
    for key, value in change.items():
        i = args.index(key)
        if value is None:
            del args[i : i + 2]
        else:
            args[i + 1] = value
    assert expect in fail(args)


@pytest.mark.parametrize(
    ("extra", "expect"),
    [
        (["--material", "gold"], "'--material': 'gold' is not one of 'nitinol', 'stainless'"),
        (["--smooth", "4"], "--smooth must be an odd integer > --smooth-order 2, or 0 (got 4)"),
        (["--smooth", "1"], "--smooth must be an odd integer > --smooth-order 2, or 0 (got 1)"),
        (["--smooth", "abc"], "--smooth must be an integer >= 0 (got 'abc')"),
        (["--smooth", "999999"], "--smooth must be <= the"),
        (["--smooth-order", "-1"], "--smooth-order must be in [0, 10] (got -1)"),
        (["--min-inserted-mm", "0"], "--min-inserted-mm must be a finite number > 0 mm (got 0)"),
        (["--column", "moment_x_nm"], "--column must be CANONICAL=HEADER"),
        (["--column", "torque=Mx"], "--column name must be one of"),
        (["--column", "force_y_n=Fy", "--column", "force_y_n=F2"], "--column must map force_y_n once"),
        (["--column", "moment_x_nm=Mx"], "column Mx (mapped from moment_x_nm) must be in the header"),
        (["--plot", "fig.jpg"], "--plot must end in .png, .svg or .pdf (got 'fig.jpg')"),
    ],
)
def test_virtual_sensor_extra_option_errors(files, extra, expect):
    assert expect in fail(vs_args(files, *extra))


def test_output_over_the_input_is_refused(files):
    src = files["rec"]
    before = src.read_bytes()
    assert "--out must not be an input file" in fail(vs_args(files, "--out", src, "--force"))
    assert "--plot must end in" in fail(vs_args(files, "--plot", src, "--force"))
    assert src.read_bytes() == before


def test_plot_and_out_must_differ(files, tmp_path):
    p = tmp_path / "x.png"
    assert "--plot must differ from --out" in fail(vs_args(files, "--out", p, "--plot", p))


HEAD = "time_s,depth_mm,force_y_n,moment_x_nm\n"


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("time_s,depth_mm,force_y_n\n0,0,0\n0.001,1,0\n", "column moment_x_nm must be in the header"),
        (HEAD + "0,-1,0,0\n0.001,0,nan,0\n0.002,1,0,0\n", "force_y_n at row 3 must be a finite number (got 'nan')"),
        (HEAD + "0,-1,0,0\n0.002,0,0,0\n0.001,1,0,0\n", "time_s at row 4 must increase strictly"),
        (HEAD + "".join(f"{t},0,0,0\n" for t in (0, 0.001, 0.002, 0.003, 0.5)), "time_s at row 6 must keep a steady sample rate"),
        (HEAD + "0,-1,0,0\n0.001,1,0,1000\n", "moment_x_nm at row 3 must be within ±10 N·m (got 1000; is the column in N·mm?"),
        (HEAD + "0,-1,0,0\n0.001,1,0\n", "row 3 must have 4 fields like the header (got 3)"),
        (HEAD + "0,-1,0,0\n0.001,250,0,0\n", "depth_mm at row 3 must be <= the needle length 200 mm (got 250)"),
        ("", "must have a header line (got an empty file)"),
    ],
)
def test_bad_recordings(files, text, expect):
    p = files["dir"] / "bad.csv"
    p.write_text(text)
    args = vs_args(files)
    args[1] = p
    assert expect in fail(args)
    assert p.read_text() == text


def test_missing_recording_and_forced_tare(files):
    args = vs_args(files)
    args[1] = files["dir"] / "nope.csv"
    assert "recording must be an existing file" in fail(args)
    p = files["dir"] / "inside.csv"
    p.write_text(HEAD + "0,1,0,0\n0.001,2,0,0\n0.002,3,0,0\n")
    args[1] = p
    assert "recording must have at least 5 samples before tissue contact (depth_mm < 0) for a tare" in fail([*args, "--tare"])
    out = json.loads(ok([*args, "--json"]))  # auto tare: none possible, none done
    assert out["tare"] is None


# ---------------------------------------------------------------------- tip-load
def test_tip_load_json(files):
    out = json.loads(ok(["tip-load", *files["axial"], "--thickness-mm", "20", "--bevel-deg", "20", "--json"]))
    assert {"friction_n_per_mm", "axial_force_n", "transverse_load_n", "transverse_load_std_n"} <= set(out)
    assert out["axial_force_n"] == pytest.approx(0.5, abs=0.01)
    assert out["friction_n_per_mm"] == pytest.approx(0.01, abs=5e-4)
    q = np.array([t["transverse_load_n"] for t in out["trials"]])
    assert out["transverse_load_n"] == pytest.approx(q.mean())
    assert out["transverse_load_std_n"] == pytest.approx(q.std(ddof=1))
    assert out["n_trials"] == 3 and all(t["exit_detected"] for t in out["trials"])
    assert q.mean() == pytest.approx(0.5 / math.tan(math.radians(20)), rel=0.02)


def test_tip_load_table_single_trial_and_override(files):
    text = ok(["tip-load", files["axial"][0], "--thickness-mm", "20"])
    assert "tip load" in text and "Q standard dev." in text and "—" in text
    out = json.loads(ok(["tip-load", files["axial"][0], "--thickness-mm", "20", "--exit-depth-mm", "20", "--json"]))
    assert out["transverse_load_std_n"] is None
    assert out["trials"][0]["exit_detected"] is False and out["trials"][0]["exit_depth_mm"] == 20


def test_tip_load_flip_force(files):
    p = files["dir"] / "neg.csv"
    a = synthetic_axial_recording(seed=7)
    write_csv(p, {"depth_mm": a.depth * 1e3, "axial_force_n": -a.force})
    assert "axial force must be positive against the insertion" in fail(["tip-load", p, "--thickness-mm", "20"])
    out = json.loads(ok(["tip-load", p, "--thickness-mm", "20", "--flip-force", "--json"]))
    assert out["axial_force_n"] == pytest.approx(0.5, abs=0.01)


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        ([], "AXIAL.csv must be given at least once (got no recording)"),
        (["A"], "--thickness-mm must be given"),
        (["A", "--thickness-mm", "0"], "--thickness-mm must be a finite number > 0 mm (got 0)"),
        (["A", "--thickness-mm", "x"], "--thickness-mm must be a finite number > 0 mm (got 'x')"),
        (["A", "--thickness-mm", "20", "--bevel-deg", "95"], "--bevel-deg must be in (0, 90) degrees (got 95)"),
        (["A", "--thickness-mm", "20", "--bevel-deg", "abc"], "--bevel-deg must be in (0, 90) degrees (got 'abc')"),
        (["A", "--thickness-mm", "20", "--exit-depth-mm", "-3"], "--exit-depth-mm must be a finite number > 0 mm"),
        (["A", "--thickness-mm", "20", "--exit-depth-mm", "500"], "exit depth must be in (0, "),
        (["A", "--thickness-mm", "20", "--plateau-margin-mm", "0"], "--plateau-margin-mm must be a finite number > 0 mm"),
        (["A", "--thickness-mm", "20", "--column", "force=F"], "--column name must be one of"),
        (["nope.csv", "--thickness-mm", "20"], "recording must be an existing file (got 'nope.csv')"),
    ],
)
def test_tip_load_errors(files, args, expect):
    args = [files["axial"][0] if a == "A" else a for a in args]
    assert expect in fail(["tip-load", *args])


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("depth_mm,force\n0,0\n1,1\n", "column axial_force_n must be in the header"),
        ("depth_mm,axial_force_n\n0,0\n1,nan\n", "axial_force_n at row 3 must be a finite number"),
        ("depth_mm,axial_force_n\n0,0\n1,5000\n", "axial_force_n at row 3 must be within ±100 N"),
        ("time_s,depth_mm,axial_force_n\n0,0,0\n0,1,1\n", "time_s at row 3 must increase strictly"),
        (
            "depth_mm,axial_force_n\n" + "".join(f"{d / 10},{0.01 * d / 10}\n" for d in range(400)),
            "axial force must fall clearly when the tip exits",
        ),
    ],
)
def test_tip_load_bad_recordings(files, text, expect):
    p = files["dir"] / "badaxial.csv"
    p.write_text(text)
    assert expect in fail(["tip-load", p, "--thickness-mm", "20"])


def test_tip_load_plot_written_and_never_overwritten_without_force(files):
    fig = files["dir"] / "figs" / "tipload.png"
    args = ["tip-load", *files["axial"], "--thickness-mm", "20", "--plot", fig]
    text = ok(args)
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "plot" in text
    stamp = fig.stat().st_mtime_ns
    assert "--plot must be a new file, or pass --force to replace it" in fail(args)
    assert fig.stat().st_mtime_ns == stamp
    ok([*args, "--force", "--json"])
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "--plot must end in .png, .svg or .pdf" in fail([*args[:-1], files["dir"] / "t.txt"])
