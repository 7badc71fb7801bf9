"""The ``needlebend`` command line: every command, ``--json``, and every bad-input class.

Most calls go in-process through the console entry point ``needlebend.cli.main``
(true exit code and stderr, no interpreter start-up); a few run the installed
console script / ``python -m needlebend.cli`` in a subprocess. Expected values
come from the Python API, never from the CLI itself.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from needlebend import LumpedModel, Needle, identify, reachable_deflection
from needlebend.cli import main

GRAVITY = 9.80665
NEEDLE_18G = Needle.from_gauge(18, 0.2)  # what --gauge 18 --length-mm 200 means
from needlebend.model.needle import PAPER_NEEDLE  # noqa: E402  explicit radii of the paper
EXPLICIT = ["--r-out-mm", "0.635", "--r-in-mm", "0.5", "--youngs-gpa", "200"]
G18 = ["--gauge", "18", "--length-mm", "200"]
Q = 1.47
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CONSOLE_SCRIPT = Path(sys.executable).with_name("needlebend")

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def run(capsys, *args):
    """Run the console entry point in-process: (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else code), out, err


def run_json(capsys, *args):
    code, out, err = run(capsys, *args, "--json")
    assert code == 0, err
    assert out.strip().count("\n") == 0, "--json must print one line"
    return json.loads(out)


def assert_usage_error(capsys, args, option):
    """Exit 2, nothing on stdout, exactly one stderr line 'error: …' naming ``option``."""
    code, out, err = run(capsys, *args)
    assert code == 2, (code, out, err)
    assert "Traceback" not in out + err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error:"), err
    assert option in lines[0], err
    assert out == ""
    return lines[0]


def model_of(needle=NEEDLE_18G, n_links=50, scheme="hencky"):
    return LumpedModel(needle, n_links, scheme)


# ---------------------------------------------------------------------- free-space
def test_free_space_json_matches_api(capsys):
    obj = run_json(capsys, "free-space", *G18, "--load-n", "0.49")
    assert set(obj) == {"tip_deflection_mm", "tip_angle_rad"}
    shape = LumpedModel(NEEDLE_18G).free_space_deflection(0.49)  # the library defaults
    assert obj["tip_deflection_mm"] == pytest.approx(shape.tip_deflection * 1e3, rel=1e-12)
    assert obj["tip_angle_rad"] == pytest.approx(shape.tip_angle, rel=1e-12)
    assert obj["tip_deflection_mm"] > 0 and obj["tip_angle_rad"] > 0  # positive along the load


def test_free_space_mass(capsys):
    obj = run_json(capsys, "free-space", *G18, "--mass-g", "50")
    shape = model_of().free_space_deflection(0.050 * GRAVITY)
    assert obj["tip_deflection_mm"] == pytest.approx(shape.tip_deflection * 1e3, rel=1e-12)
    assert obj == run_json(capsys, "free-space", *G18, "--load-n", repr(0.050 * GRAVITY))


def test_free_space_explicit_radii_equal_the_paper_needle(capsys):
    obj = run_json(capsys, "free-space", "--length-mm", "200", *EXPLICIT, "--load-n", "0.49")
    shape = model_of(PAPER_NEEDLE).free_space_deflection(0.49)
    assert obj["tip_deflection_mm"] == pytest.approx(shape.tip_deflection * 1e3, rel=1e-12)
    # stainless is the default material: 200 GPa without --youngs-gpa
    assert obj == run_json(capsys, "free-space", "--r-out-mm", "0.635", "--r-in-mm", "0.5", "--load-n", "0.49")
    # and it is a different needle from the regular-wall 18 G gauge
    assert obj != run_json(capsys, "free-space", *G18, "--load-n", "0.49")


def test_free_space_n_links_and_scheme(capsys):
    obj = run_json(capsys, "free-space", *G18, "--load-n", "0.49", "--n-links", "20", "--scheme", "paper")
    shape = model_of(n_links=20, scheme="paper").free_space_deflection(0.49)
    assert obj["tip_deflection_mm"] == pytest.approx(shape.tip_deflection * 1e3, rel=1e-12)
    default = run_json(capsys, "free-space", *G18, "--load-n", "0.49")
    assert abs(obj["tip_deflection_mm"] - default["tip_deflection_mm"]) > 1e-3


def test_free_space_table(capsys):
    code, out, err = run(capsys, "free-space", *G18, "--load-n", "0.49")
    assert code == 0 and err == ""
    shape = model_of().free_space_deflection(0.49)
    assert f"{shape.tip_deflection * 1e3:.4f}" in out


# ---------------------------------------------------------------------- predict
def test_predict_range_json_matches_api(capsys):
    k0, k1 = 1500.0, 1.5
    obj = run_json(capsys, "predict", *G18, "--tip-load-n", Q, "--k0", k0, "--k1", k1, "--depths-mm", "0:140:5")
    assert set(obj) == {"depths_mm", "tip_deflection_mm"}
    depths = np.array(obj["depths_mm"])
    np.testing.assert_allclose(depths, np.arange(0, 141, 5), atol=1e-9)  # stop included: 29 depths
    assert len(depths) == 29 and depths[-1] == pytest.approx(140.0)
    expected = model_of().tip_deflection(depths / 1e3, Q, k0, k1) * 1e3
    np.testing.assert_allclose(obj["tip_deflection_mm"], expected, rtol=0, atol=1e-6)
    assert obj["tip_deflection_mm"][0] == 0.0
    assert np.all(np.diff(obj["tip_deflection_mm"]) > 0)


def test_predict_comma_list_scheme_links_and_radii(capsys):
    k0, k1 = 400.0, 2.1
    obj = run_json(
        capsys, "predict", "--length-mm", "200", *EXPLICIT, "--tip-load-n", Q, "--k0", k0, "--k1", k1,
        "--depths-mm", "30,61.3,140", "--n-links", "80", "--scheme", "paper",
    )
    assert obj["depths_mm"] == [30.0, 61.3, 140.0]
    expected = model_of(PAPER_NEEDLE, 80, "paper").tip_deflection(np.array([0.03, 0.0613, 0.14]), Q, k0, k1) * 1e3
    np.testing.assert_allclose(obj["tip_deflection_mm"], expected, rtol=0, atol=1e-6)


def test_predict_default_depths_and_uneven_range(capsys):
    obj = run_json(capsys, "predict", *G18, "--tip-load-n", Q, "--k0", "100", "--k1", "1")
    np.testing.assert_allclose(obj["depths_mm"], np.arange(0, 141, 5), atol=1e-9)
    obj = run_json(capsys, "predict", *G18, "--tip-load-n", Q, "--k0", "100", "--k1", "1", "--depths-mm", "10:50:15")
    np.testing.assert_allclose(obj["depths_mm"], [10, 25, 40], atol=1e-9)  # stop not on the grid: not added
    obj = run_json(capsys, "predict", *G18, "--tip-load-n", Q, "--k0", "100", "--k1", "1", "--depths-mm", "0:0.3:0.1")
    np.testing.assert_allclose(obj["depths_mm"], [0, 0.1, 0.2, 0.3], atol=1e-9)


def test_predict_table(capsys):
    code, out, err = run(capsys, "predict", *G18, "--tip-load-n", Q, "--k0", "1500", "--k1", "1.5", "--depths-mm", "0,70,140")
    assert code == 0 and err == ""
    v140 = model_of().tip_deflection(0.14, Q, 1500.0, 1.5) * 1e3
    assert "140.0" in out and f"{v140:.3f}" in out


def test_predict_range_ending_at_the_needle_length(capsys):
    obj = run_json(
        capsys, "predict", "--gauge", "18", "--length-mm", "110", "--tip-load-n", Q, "--k0", "100", "--k1", "1",
        "--depths-mm", "0:110:1.1",
    )
    assert len(obj["depths_mm"]) == 101 and obj["depths_mm"][-1] == pytest.approx(110.0)


# ---------------------------------------------------------------------- identify
IDENTIFY_KEYS = {"depths_mm", "tip_deflection_mm", "k0", "k1", "residual_mm"}


def _check_identify_json(obj, result, depths_mm):
    assert IDENTIFY_KEYS <= set(obj)
    np.testing.assert_allclose(obj["depths_mm"], depths_mm, atol=1e-9)
    assert obj["k0"] == pytest.approx(result.k0, rel=1e-9)
    assert obj["k1"] == pytest.approx(result.k1, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(obj["tip_deflection_mm"], result.tip_path(np.asarray(depths_mm) / 1e3) * 1e3, atol=1e-6)
    assert obj["residual_mm"] == pytest.approx(result.residual_rms * 1e3, rel=1e-6, abs=1e-12)


def test_identify_root_matches_api(capsys):
    model = model_of()
    k0, k1 = 1500.0, 1.5
    v80 = round(model.tip_deflection(0.08, Q, k0, k1) * 1e3, 6)  # what an operator would type, mm
    obj = run_json(capsys, "identify", *G18, "--tip-load-n", Q, "--observe", f"80:{v80}", "--k1", k1)
    result = identify(model, Q, [(0.08, v80 / 1e3)], k1=k1)
    _check_identify_json(obj, result, np.arange(0, 141, 5))
    assert obj["method"] == "root"
    assert obj["k0"] == pytest.approx(k0, rel=1e-4)  # the typed observation is rounded to 1 nm
    assert obj["residual_mm"] < 1e-9


def test_identify_pattern_search_band_and_predict_range(capsys):
    model = model_of()
    obj = run_json(
        capsys, "identify", *G18, "--tip-load-n", Q, "--observe", "80:3.2", "--predict-to-mm", "100", "--step-mm", "10",
    )
    result = identify(model, Q, [(0.08, 3.2e-3)])
    _check_identify_json(obj, result, np.arange(0, 101, 10))
    assert obj["method"] == "pattern-search"
    if "band_low_mm" in obj:  # the band is part of the answer for one observation with k1 free
        lo, hi = result.tip_path_band(np.arange(0, 101, 10) / 1e3)
        np.testing.assert_allclose(obj["band_low_mm"], lo * 1e3, atol=1e-6)
        np.testing.assert_allclose(obj["band_high_mm"], hi * 1e3, atol=1e-6)


def test_identify_least_squares_several_observations(capsys):
    model = model_of(PAPER_NEEDLE, 50, "paper")
    k0, k1 = 800.0, 1.8
    obs = [(d, model.tip_deflection(d / 1e3, Q, k0, k1) * 1e3) for d in (40.0, 80.0, 120.0)]
    args = ["identify", "--length-mm", "200", *EXPLICIT, "--scheme", "paper", "--tip-load-n", Q]
    for d, v in obs:
        args += ["--observe", f"{d:g}:{v!r}"]
    obj = run_json(capsys, *args)
    result = identify(model, Q, [(d / 1e3, v / 1e3) for d, v in obs])
    _check_identify_json(obj, result, np.arange(0, 141, 5))
    assert obj["method"] == "least-squares"
    assert obj["k0"] == pytest.approx(k0, rel=1e-4) and obj["k1"] == pytest.approx(k1, rel=1e-4)


@pytest.mark.parametrize("method", ["root", "pattern-search", "least-squares"])
def test_identify_method_option(capsys, method):
    model = model_of(n_links=30)
    obj = run_json(capsys, "identify", *G18, "--n-links", "30", "--tip-load-n", Q, "--observe", "60:1.5", "--k1", "1.5",
                   "--method", method)
    assert obj["method"] == method
    result = identify(model, Q, [(0.06, 1.5e-3)], k1=1.5, method=method)
    _check_identify_json(obj, result, np.arange(0, 141, 5))


def test_identify_table(capsys):
    code, out, err = run(capsys, "identify", *G18, "--tip-load-n", Q, "--observe", "80:3.2", "--k1", "1.5")
    assert code == 0 and err == ""
    result = identify(model_of(), Q, [(0.08, 3.2e-3)], k1=1.5)
    assert "root" in out and f"{result.k0:.6g}" in out


def test_identify_plot_and_force(capsys, tmp_path):
    target = tmp_path / "path.png"
    args = ["identify", *G18, "--tip-load-n", Q, "--observe", "80:3.2", "--plot", target]
    obj = run_json(capsys, *args)
    assert target.read_bytes().startswith(PNG_MAGIC)
    assert obj.get("plot", str(target)) == str(target)
    target.write_bytes(b"old")
    code, out, err = run(capsys, *args, "--force")
    assert code == 0, err
    assert target.read_bytes().startswith(PNG_MAGIC)
    svg = tmp_path / "path.svg"
    assert run(capsys, *args[:-1], svg)[0] == 0
    assert b"<svg" in svg.read_bytes()


def test_identify_plot_into_new_directory(capsys, tmp_path):
    target = tmp_path / "new" / "dir" / "path.png"
    code, out, err = run(capsys, "identify", *G18, "--tip-load-n", Q, "--observe", "80:3.2", "--plot", target)
    assert (code == 0 and target.exists()) or (code == 2 and len(err.splitlines()) == 1 and "--plot" in err)


def test_identify_short_needle_without_predict_to(capsys):
    obj = run_json(capsys, "identify", "--gauge", "18", "--length-mm", "100", "--tip-load-n", "1", "--observe", "50:0.5")
    assert obj["depths_mm"][-1] <= 100.0


def test_identify_predict_to_the_needle_length(capsys):
    obj = run_json(capsys, "identify", "--gauge", "18", "--length-mm", "110", "--tip-load-n", Q, "--observe", "50:0.5",
                   "--k1", "1.5", "--predict-to-mm", "110", "--step-mm", "2.2")
    assert obj["depths_mm"][-1] == pytest.approx(110.0)


# ---------------------------------------------------------------------- demo
def _demo_example():
    return json.loads(resources.files("needlebend").joinpath("data/demo.json").read_text())


def test_demo_writes_plot_in_new_directory(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "demo", "--plot", "tmp/demo.png")
    assert code == 0, err
    assert (tmp_path / "tmp" / "demo.png").read_bytes().startswith(PNG_MAGIC)
    assert "k0" in out


def test_demo_json_matches_api(capsys, tmp_path):
    obj = run_json(capsys, "demo", "--plot", tmp_path / "demo.png")
    for key in ("depths_mm", "tip_deflection_mm"):
        assert key in obj
    ex = _demo_example()
    nd = ex["needle"]
    needle = Needle(nd["length_mm"] / 1e3, nd["youngs_gpa"] * 1e9, nd["r_out_mm"] / 1e3, nd["r_in_mm"] / 1e3)
    model = LumpedModel(needle, ex["n_links"], ex["scheme"])
    observation = [(ex["observation"]["depth_mm"] / 1e3, ex["observation"]["tip_deflection_mm"] / 1e3)]
    with_k1 = identify(model, ex["tip_load_n"], observation, k1=ex["k1_from_earlier_insertion"])
    depths = np.array(obj["depths_mm"])
    assert depths[0] == 0 and depths[-1] == pytest.approx(ex["predict_to_mm"])
    np.testing.assert_allclose(obj["tip_deflection_mm"], with_k1.tip_path(depths / 1e3) * 1e3, atol=1e-6)
    if "root_with_k1" in obj:
        assert obj["root_with_k1"]["k0"] == pytest.approx(with_k1.k0, rel=1e-9)
    # the bundled observation is the reference path at its depth (rounded to 1 µm): the
    # prediction with k1 known follows the reference path within a few µm
    ref = ex["reference_path"]
    pred = with_k1.tip_path(np.array(ref["depths_mm"]) / 1e3) * 1e3
    assert np.max(np.abs(pred - np.array(ref["tip_deflection_mm"]))) < 0.01


def test_demo_refuses_to_overwrite(capsys, tmp_path):
    target = tmp_path / "demo.png"
    target.write_bytes(b"keep me")
    before = target.stat().st_mtime_ns
    assert_usage_error(capsys, ["demo", "--plot", target], "--plot")
    assert target.read_bytes() == b"keep me" and target.stat().st_mtime_ns == before
    code, _, err = run(capsys, "demo", "--plot", target, "--force")
    assert code == 0, err
    assert target.read_bytes().startswith(PNG_MAGIC)


# ---------------------------------------------------------------------- bad input
FS = ["free-space", *G18]
PR = ["predict", *G18, "--tip-load-n", Q, "--k0", "100", "--k1", "1.5"]
ID = ["identify", *G18, "--tip-load-n", Q]

BAD_INPUT = {
    # negative or zero lengths, loads and moduli
    "length negative": (["free-space", "--gauge", "18", "--length-mm", "-5", "--load-n", "0.49"], "--length-mm"),
    "length zero": (["free-space", "--gauge", "18", "--length-mm", "0", "--load-n", "0.49"], "--length-mm"),
    "r_out negative": (["free-space", "--r-out-mm", "-0.5", "--load-n", "1"], "--r-out-mm"),
    "r_out zero": (["free-space", "--r-out-mm", "0", "--load-n", "1"], "--r-out-mm"),
    "r_in negative": (["free-space", "--r-out-mm", "0.5", "--r-in-mm", "-0.1", "--load-n", "1"], "--r-in-mm"),
    "modulus zero": ([*FS, "--youngs-gpa", "0", "--load-n", "1"], "--youngs-gpa"),
    "load negative": ([*FS, "--load-n", "-1"], "--load-n"),
    "load zero": ([*FS, "--load-n", "0"], "--load-n"),
    "mass zero": ([*FS, "--mass-g", "0"], "--mass-g"),
    "tip load zero": (["predict", *G18, "--tip-load-n", "0", "--k0", "100", "--k1", "1.5"], "--tip-load-n"),
    "k0 negative": (["predict", *G18, "--tip-load-n", Q, "--k0", "-1", "--k1", "1.5"], "--k0"),
    "step zero": ([*ID, "--observe", "80:3.2", "--step-mm", "0"], "--step-mm"),
    "predict-to zero": ([*ID, "--observe", "80:3.2", "--predict-to-mm", "0"], "--predict-to-mm"),
    # r_in >= r_out
    "r_in equal r_out": (["free-space", "--r-out-mm", "0.5", "--r-in-mm", "0.5", "--load-n", "1"], "--r-in-mm"),
    "r_in above r_out": (["free-space", "--r-out-mm", "0.5", "--r-in-mm", "0.6", "--load-n", "1"], "--r-in-mm"),
    # depth beyond the needle length (or not inside it)
    "depths range beyond": ([*PR, "--depths-mm", "0:250:5"], "--depths-mm"),
    "depths list beyond": ([*PR, "--depths-mm", "10,201"], "--depths-mm"),
    "depths negative": ([*PR, "--depths-mm", "10,-5"], "--depths-mm"),
    "observe beyond": ([*ID, "--observe", "250:3"], "--observe"),
    "observe at zero": ([*ID, "--observe", "0:3"], "--observe"),
    "observe negative": ([*ID, "--observe", "-5:3"], "--observe"),
    "predict-to beyond": ([*ID, "--observe", "80:3.2", "--predict-to-mm", "300"], "--predict-to-mm"),
    # non-finite numbers
    "length nan": (["free-space", "--gauge", "18", "--length-mm", "nan", "--load-n", "1"], "--length-mm"),
    "length inf": (["free-space", "--gauge", "18", "--length-mm", "inf", "--load-n", "1"], "--length-mm"),
    "load nan": ([*FS, "--load-n", "nan"], "--load-n"),
    "load inf": ([*FS, "--load-n", "inf"], "--load-n"),
    "mass nan": ([*FS, "--mass-g", "nan"], "--mass-g"),
    "modulus nan": ([*FS, "--youngs-gpa", "nan", "--load-n", "1"], "--youngs-gpa"),
    "r_out inf": (["free-space", "--r-out-mm", "inf", "--load-n", "1"], "--r-out-mm"),
    "r_in nan": (["free-space", "--r-out-mm", "0.5", "--r-in-mm", "nan", "--load-n", "1"], "--r-in-mm"),
    "tip load nan": (["predict", *G18, "--tip-load-n", "nan", "--k0", "100", "--k1", "1.5"], "--tip-load-n"),
    "k0 nan": (["predict", *G18, "--tip-load-n", Q, "--k0", "nan", "--k1", "1.5"], "--k0"),
    "k1 inf": (["predict", *G18, "--tip-load-n", Q, "--k0", "100", "--k1", "inf"], "--k1"),
    "k1 nan identify": ([*ID, "--observe", "80:3.2", "--k1", "nan"], "--k1"),
    "observe nan": ([*ID, "--observe", "80:nan"], "--observe"),
    "observe inf": ([*ID, "--observe", "inf:3"], "--observe"),
    "depths nan": ([*PR, "--depths-mm", "0:nan:5"], "--depths-mm"),
    "depths inf": ([*PR, "--depths-mm", "10,inf"], "--depths-mm"),
    "predict-to nan": ([*ID, "--observe", "80:3.2", "--predict-to-mm", "nan"], "--predict-to-mm"),
    # malformed --observe
    "observe one number": ([*ID, "--observe", "80"], "--observe"),
    "observe words": ([*ID, "--observe", "a:b"], "--observe"),
    "observe three numbers": ([*ID, "--observe", "80:3:1"], "--observe"),
    "observe empty part": ([*ID, "--observe", "80:"], "--observe"),
    "observe empty": ([*ID, "--observe", ""], "--observe"),
    # malformed --depths-mm
    "depths two parts": ([*PR, "--depths-mm", "0:140"], "--depths-mm"),
    "depths words": ([*PR, "--depths-mm", "a:b:c"], "--depths-mm"),
    "depths list word": ([*PR, "--depths-mm", "10,x"], "--depths-mm"),
    "depths list hole": ([*PR, "--depths-mm", "10,,20"], "--depths-mm"),
    "depths step zero": ([*PR, "--depths-mm", "0:140:0"], "--depths-mm"),
    "depths step negative": ([*PR, "--depths-mm", "0:140:-5"], "--depths-mm"),
    "depths backwards": ([*PR, "--depths-mm", "140:0:5"], "--depths-mm"),
    "depths empty": ([*PR, "--depths-mm", ""], "--depths-mm"),
    "depths too many": ([*PR, "--depths-mm", "0:140:1e-9"], "--depths-mm"),
    # needle selection
    "gauge unknown": (["free-space", "--gauge", "99", "--load-n", "1"], "--gauge"),
    "gauge too coarse": (["free-space", "--gauge", "10", "--load-n", "1"], "--gauge"),
    "gauge and radius": (["free-space", "--gauge", "18", "--r-out-mm", "0.6", "--load-n", "1"], "--gauge"),
    "no needle": (["free-space", "--load-n", "1"], "--gauge"),
    "n-links one": ([*FS, "--load-n", "1", "--n-links", "1"], "--n-links"),
    "scheme unknown": ([*FS, "--load-n", "1", "--scheme", "euler"], "--scheme"),
    "method unknown": ([*ID, "--observe", "80:3.2", "--method", "newton"], "--method"),
    "root without k1": ([*ID, "--observe", "80:3.2", "--method", "root"], "method"),
    # missing required options
    "free-space no load": ([*FS], "--load-n"),
    "free-space both loads": ([*FS, "--load-n", "1", "--mass-g", "3"], "--load-n"),
    "predict no tip load": (["predict", *G18, "--k0", "100", "--k1", "1.5"], "--tip-load-n"),
    "predict no k0": (["predict", *G18, "--tip-load-n", Q, "--k1", "1.5"], "--k0"),
    "predict no k1": (["predict", *G18, "--tip-load-n", Q, "--k0", "100"], "--k1"),
    "identify no observe": ([*ID], "--observe"),
    "identify no tip load": (["identify", *G18, "--observe", "80:3.2"], "--tip-load-n"),
    # a non-number for a number option
    "load word": ([*FS, "--load-n", "abc"], "--load-n"),
    "gauge word": (["free-space", "--gauge", "abc", "--load-n", "1"], "--gauge"),
    "k0 word": (["predict", *G18, "--tip-load-n", Q, "--k0", "x", "--k1", "1.5"], "--k0"),
    "n-links fraction": ([*FS, "--load-n", "1", "--n-links", "2.5"], "--n-links"),
    "length word": (["free-space", "--gauge", "18", "--length-mm", "long", "--load-n", "1"], "--length-mm"),
    # unsupported plot suffix
    "plot txt": ([*ID, "--observe", "80:3.2", "--plot", "out.txt"], "--plot"),
    "plot no suffix": ([*ID, "--observe", "80:3.2", "--plot", "out"], "--plot"),
    "demo plot jpg": (["demo", "--plot", "demo.jpg"], "--plot"),
    # unknown command / option
    "unknown option": ([*FS, "--load-n", "1", "--bogus"], "--bogus"),
    "unknown command": (["bend-it"], "bend-it"),
}


@pytest.mark.parametrize("args, option", list(BAD_INPUT.values()), ids=list(BAD_INPUT))
def test_bad_input_exits_2_with_one_line(capsys, tmp_path, monkeypatch, args, option):
    monkeypatch.chdir(tmp_path)  # no stray files from the plot cases
    assert_usage_error(capsys, args, option)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("observe", ["80:500", "80:12.05", "80:0", "80:-3"])
def test_unreachable_observation_states_the_range(capsys, observe):
    line = assert_usage_error(capsys, [*ID, "--observe", observe], "--observe")
    reach_mm = reachable_deflection(model_of(), Q, 0.08) * 1e3
    assert any(math.isclose(float(x), reach_mm, rel_tol=5e-3) for x in _NUMBER.findall(line)), line


def test_unreachable_second_observation(capsys):
    assert_usage_error(capsys, [*ID, "--observe", "60:1.5", "--observe", "100:90"], "--observe")


def test_existing_plot_is_left_unchanged(capsys, tmp_path):
    target = tmp_path / "keep.png"
    target.write_bytes(b"precious")
    before = target.stat().st_mtime_ns
    assert_usage_error(capsys, [*ID, "--observe", "80:3.2", "--plot", target], "--plot")
    assert target.read_bytes() == b"precious" and target.stat().st_mtime_ns == before


def test_gauge_with_too_large_bore_names_the_option(capsys):
    assert_usage_error(capsys, [*FS, "--r-in-mm", "0.7", "--load-n", "1"], "--r-in-mm")


def test_identify_tiny_step_names_step_option(capsys):
    assert_usage_error(capsys, [*ID, "--observe", "80:3.2", "--step-mm", "1e-9"], "--step-mm")


def test_vanishing_radius_is_a_usage_error(capsys):
    code, out, err = run(capsys, "free-space", "--r-out-mm", "1e-300", "--load-n", "1")
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("error:")


# ---------------------------------------------------------------------- real processes
def _proc(*args):
    env = dict(os.environ, COLUMNS="120")
    return subprocess.run([*map(str, args)], capture_output=True, text=True, timeout=60, env=env)


@pytest.mark.skipif(not CONSOLE_SCRIPT.exists(), reason="console script not installed next to the interpreter")
def test_console_script_free_space_json():
    proc = _proc(CONSOLE_SCRIPT, "free-space", *G18, "--load-n", "0.49", "--json")
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)
    assert set(obj) == {"tip_deflection_mm", "tip_angle_rad"}
    assert obj["tip_deflection_mm"] == pytest.approx(model_of().free_space_deflection(0.49).tip_deflection * 1e3, rel=1e-12)


@pytest.mark.parametrize(
    "args, option",
    [
        (["identify", *G18, "--tip-load-n", Q, "--observe", "80"], "--observe"),
        (["identify", *G18, "--tip-load-n", Q, "--observe", "80:500"], "--observe"),
        (["free-space", "--r-out-mm", "0.5", "--r-in-mm", "0.6", "--load-n", "1"], "--r-in-mm"),
        (["predict", *G18, "--tip-load-n", Q, "--k0", "nan", "--k1", "1"], "--k0"),
    ],
    ids=["malformed-observe", "unreachable", "r_in>=r_out", "nan"],
)
def test_module_bad_input_in_a_real_process(args, option):
    proc = _proc(sys.executable, "-m", "needlebend.cli", *args)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and option in lines[0], proc.stderr
    assert proc.stdout == ""


def test_module_identify_json_in_a_real_process(tmp_path):
    target = tmp_path / "fig.png"
    proc = _proc(sys.executable, "-m", "needlebend.cli", "identify", *G18, "--tip-load-n", Q, "--observe", "80:3.2",
                 "--k1", "1.5", "--plot", target, "--json")
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)
    assert obj["k0"] == pytest.approx(identify(model_of(), Q, [(0.08, 3.2e-3)], k1=1.5).k0, rel=1e-9)
    assert target.read_bytes().startswith(PNG_MAGIC)


@pytest.mark.parametrize(
    "argv, option",
    [
        (["free-space", "--gauge", "18", "--mass-g", "1e300"], "--mass-g"),
        (["free-space", "--gauge", "18", "--length-mm", "1e300", "--load-n", "1"], "--length-mm"),
        (["free-space", "--r-out-mm", "60", "--load-n", "1"], "--r-out-mm"),
        (["free-space", "--gauge", "18", "--youngs-gpa", "1e9", "--load-n", "1"], "--youngs-gpa"),
        (["predict", "--gauge", "18", "--tip-load-n", "1", "--k0", "1", "--k1", "-1e300"], "--k1"),
        (["identify", "--gauge", "18", "--tip-load-n", "1", "--observe", "50:0.5", "--k1", "11"], "--k1"),
        (["predict", "--gauge", "18", "--tip-load-n", "1e9", "--k0", "0", "--k1", "1.5"], "--tip-load-n"),
        (["identify", "--gauge", "18", "--tip-load-n", "600", "--observe", "60:1.5"], "--tip-load-n"),
    ],
)
def test_out_of_range_magnitudes_are_usage_errors(capsys, argv, option):
    assert_usage_error(capsys, argv, option)


@pytest.mark.parametrize(
    "argv, option",
    [
        (["demo", "--plot", "{f}/d.png"], "--plot"),
        (["demo-chain", "--plot", "{f}/c.png"], "--plot"),
        (["demo-chain", "--dataset", "{f}/ds"], "--dataset"),
        (["identify", *G18, "--tip-load-n", "1.47", "--observe", "60:1.5", "--plot", "{f}/x.png"], "--plot"),
        (["virtual-sensor", "{data}/ft_uniform.csv", "--model", "3", *G18, "--out", "{f}/o.csv"], "--out"),
        (["virtual-sensor", "{data}/ft_uniform.csv", "--model", "3", *G18, "--plot", "{f}/o.png"], "--plot"),
        (["simulate", "--preset", "gelatin", "--insertions", "1", "--out", "{f}/s"], "--out"),
    ],
)
def test_an_output_under_a_regular_file_is_refused_before_any_work(capsys, tmp_path, argv, option):
    """The output's folder cannot be made (a part of the path is a file): one line, exit 2, nothing run."""
    blocker = tmp_path / "afile"
    blocker.write_text("not a folder")
    data = Path(__file__).resolve().parents[2] / "docs" / "data"
    args = [a.format(f=blocker, data=data) for a in argv]
    assert_usage_error(capsys, args, option)
    assert blocker.read_text() == "not a folder"


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux's /dev/full")
def test_a_full_disk_is_one_line_not_a_traceback(capsys):
    data = Path(__file__).resolve().parents[2] / "docs" / "data"
    code, out, err = run(capsys, "virtual-sensor", data / "ft_uniform.csv", "--model", "3", *G18, "--out", "/dev/full", "--force")
    assert code == 2, (code, out, err)
    assert "Traceback" not in err and len(err.splitlines()) == 1
    assert err.startswith("error: ") and "No space left on device" in err


def test_identify_interval_from_the_deflection_sd(capsys):
    """--deflection-sd-mm adds the interval of the path; JSON and table agree with the library."""
    args = ["identify", *G18, "--tip-load-n", Q, "--observe", "60:1.5", "--k1", "1.5", "--step-mm", "20",
            "--deflection-sd-mm", "0.05", "--coverage", "0.9"]
    obj = run_json(capsys, *args)
    res = identify(model_of(), Q, [(0.06, 1.5e-3)], k1=1.5)
    lo, hi = res.tip_path_interval(np.array(obj["depths_mm"]) / 1e3, 0.05e-3, 0.9)
    np.testing.assert_allclose(obj["interval_low_mm"], lo * 1e3, atol=1e-6)
    np.testing.assert_allclose(obj["interval_high_mm"], hi * 1e3, atol=1e-6)
    assert obj["deflection_sd_mm"] == 0.05 and obj["coverage"] == 0.9
    code, out, err = run(capsys, *args)
    assert code == 0, err
    assert "90 % low (mm)" in out and "90 % high (mm)" in out and "SD 0.05 mm" in out


def test_identify_interval_is_drawn(capsys, tmp_path):
    target = tmp_path / "interval.png"
    code, _, err = run(capsys, "identify", *G18, "--tip-load-n", Q, "--observe", "40:0.7", "--observe", "60:1.5",
                       "--observe", "80:2.6", "--deflection-sd-mm", "0.05", "--plot", target)
    assert code == 0, err
    assert target.read_bytes().startswith(PNG_MAGIC)


@pytest.mark.parametrize(
    "extra, option",
    [(["--deflection-sd-mm", "0"], "--deflection-sd-mm"), (["--deflection-sd-mm", "nan"], "--deflection-sd-mm"),
     (["--deflection-sd-mm", "0.05", "--coverage", "1"], "--coverage")],
)
def test_identify_interval_bad_input(capsys, extra, option):
    assert_usage_error(capsys, ["identify", *G18, "--tip-load-n", Q, "--observe", "60:1.5", *extra], option)


def test_identify_k1_mesh_scale_moves_the_stopping_point(capsys):
    model = model_of()
    base = ["identify", *G18, "--tip-load-n", Q, "--observe", "60:1.592"]
    objs = {s: run_json(capsys, *base, "--k1-mesh-scale", s) for s in (0.25, 2.0)}
    for s, obj in objs.items():
        result = identify(model, Q, [(0.06, 1.592e-3)], k1_mesh_scale=s)
        assert obj["k1"] == pytest.approx(result.k1, abs=1e-12) and obj["k0"] == pytest.approx(result.k0, rel=1e-12)
        assert abs(model.tip_deflection(0.06, Q, obj["k0"], obj["k1"]) - 1.592e-3) <= 1e-5 * 1.592e-3
    assert abs(objs[0.25]["k1"] - objs[2.0]["k1"]) > 0.1
    assert run_json(capsys, *base)["k1"] == objs[0.25]["k1"]  # the default is 0.25
    assert_usage_error(capsys, [*base, "--k1-mesh-scale", "0"], "--k1-mesh-scale")
    assert_usage_error(capsys, [*base, "--k1-mesh-scale", "5"], "--k1-mesh-scale")
