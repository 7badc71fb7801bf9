"""CLI: ``needlebend plan`` (identify a path model, plan the bevel flips; one-line errors with exit 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from needlebend.cli import main
from needlebend.experiments.presets import PRESETS
from needlebend.model.path_fit import identify_path
from needlebend.model.path_memory import PathMemoryModel
from needlebend.model.planning import plan

G18 = ["--gauge", "18", "--length-mm", "200"]
OBS = ["--observe", "20:0.06", "--observe", "30:0.14", "--observe", "40:0.25"]


def run(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return (0 if exc.value.code is None else exc.value.code), out, err


def test_plan_json_matches_the_library(capsys):
    code, out, err = run(capsys, "plan", *G18, "--tip-load-n", "1.47", *OBS, "--target-depth-mm", "140",
                         "--target-offset-mm", "0.5", "--json")
    assert code == 0, err
    obj = json.loads(out)
    from needlebend.model.needle import Needle

    needle = Needle.from_gauge(18, 0.2)
    ident = identify_path(PathMemoryModel(needle), 1.47, np.array([[20, 0.06], [30, 0.14], [40, 0.25]]) / 1e3)
    p = plan(ident, current_depth=0.04, target_depth=0.14, target_offset=0.5e-3)
    assert obj["flips_mm"] == [round(p.flips[0] * 1e3, 4)]
    assert obj["predicted_offset_mm"] == pytest.approx(0.5, abs=1e-4) and obj["current_depth_mm"] == 40.0
    assert obj["band_mm"][0] < 0.5 < obj["band_mm"][1]


def test_plan_table_and_options(capsys):
    code, out, err = run(capsys, "plan", *G18, "--tip-load-n", "1.47", *OBS, "--target-depth-mm", "140",
                         "--target-offset-mm", "0.5", "--max-flips", "3", "--min-spacing-mm", "5",
                         "--model", "nonholonomic")
    assert code == 0, err
    assert "flip the bevel at" in out and "nonholonomic" in out
    code, out, err = run(capsys, "plan", *G18, "--tip-load-n", "1.47", "--observe", "40:0.25", "--observe", "60:0.25",
                         "--probe-depth-mm", "40", "--flip-mm", "45", "--current-depth-mm", "60",
                         "--target-depth-mm", "140", "--target-offset-mm", "0.6", "--json")
    assert code == 0, err
    assert json.loads(out)["made_flips_mm"] == [45.0]


#: The one-line errors, exactly: the flag and its range in the flag's units (mm), never the planner's metres.
BAD = [
    (["--target-depth-mm", "240"], "--target-depth-mm must be in (40, 200] mm (got 240)"),
    (["--target-depth-mm", "30"], "--target-depth-mm must be in (40, 200] mm (got 30)"),
    (["--target-depth-mm", "140", "--current-depth-mm", "250"],
     "--current-depth-mm must be in [0, 200) mm, before the needle's end (got 250)"),
    (["--target-depth-mm", "140", "--flip-mm", "10", "--flip-mm", "15"],
     "--flip-mm values must be at least --min-spacing-mm = 10 mm apart (got 10 and 15 mm)"),
    (["--target-depth-mm", "140", "--flip-mm", "45"],
     "--flip-mm must be at or before --current-depth-mm = 40 mm (got 45 mm)"),
    (["--target-depth-mm", "140", "--observe", "40:x"], "--observe must be DEPTH_MM:OFFSET_MM, e.g. 40:0.9 (got '40:x')"),
    (["--target-depth-mm", "140", "--max-flips", "0"], "--max-flips must be in [1, 10] (got 0)"),
    (["--target-depth-mm", "140", "--min-spacing-mm", "-1"], "--min-spacing-mm must be a finite number >= 0 mm (got -1)"),
    (["--target-depth-mm", "nan"], "--target-depth-mm must be a finite number of mm (got nan)"),
]


@pytest.mark.parametrize("extra, text", BAD)
def test_plan_bad_input_is_one_line_exit_2(capsys, extra, text):
    code, out, err = run(capsys, "plan", *G18, "--tip-load-n", "1.47", *OBS, *extra)
    assert code == 2 and out == ""
    assert err == f"error: {text}\n"


def test_plan_unreachable_target_says_the_band_in_mm(capsys):
    """The band in the message is the library's band (m) said in mm, to the digits shown."""
    from needlebend.model.needle import Needle

    ident = identify_path(PathMemoryModel(Needle.from_gauge(18, 0.2)), 1.47,
                          np.array([[20, 0.06], [30, 0.14], [40, 0.25]]) / 1e3)
    lo, hi = plan(ident, current_depth=0.04, target_depth=0.14, target_offset=0.0, nearest=True).band
    code, out, err = run(capsys, "plan", *G18, "--tip-load-n", "1.47", *OBS, "--target-depth-mm", "140",
                         "--target-offset-mm", "9")
    assert code == 2 and out == ""
    assert err == (f"error: --target-offset-mm must be in [{lo * 1e3:g}, {hi * 1e3:g}] mm, the offsets reachable at "
                   "--target-depth-mm = 140 mm with at most 1 flip(s) from 40 mm (got 9)\n")
    assert 0.1 < lo * 1e3 < hi * 1e3 < 9


#: Tip deflections of the path-memory model itself with a layer boundary at 50 mm, k below = k0·e^1.5 (printed to 0.1 µm).
LAYERED = ["--observe", "10:0.0298", "--observe", "20:0.0799", "--observe", "30:0.1487", "--observe", "40:0.2362",
           "--observe", "50:0.3424", "--observe", "60:0.4636", "--observe", "70:0.5978", "--observe", "80:0.7449",
           "--observe", "90:0.9050", "--observe", "100:1.0779"]


def test_plan_two_layers_finds_the_boundary_and_both_moduli(capsys):
    args = ["plan", *G18, "--tip-load-n", "1.47", *LAYERED, "--target-depth-mm", "140", "--target-offset-mm", "1.75"]
    code, out, err = run(capsys, *args, "--layers", "two", "--json")
    assert code == 0, err
    two = json.loads(out)
    (top, below) = two["layers"]
    assert top["from_mm"] == 0.0 and below["from_mm"] == pytest.approx(50.0, abs=1.0)
    assert below["foundation_modulus_n_per_m2"] / top["foundation_modulus_n_per_m2"] == pytest.approx(np.exp(1.5), rel=0.05)
    assert two["miss_mm"] == pytest.approx(0.0, abs=1e-3)
    code, out, err = run(capsys, *args, "--json")  # one layer: a different (wrong) stiffness deep down, another flip
    one = json.loads(out)
    assert len(one["layers"]) == 1 and abs(one["flips_mm"][0] - two["flips_mm"][0]) > 1.0
    code, out, err = run(capsys, *args, "--layers", "two", "--boundary-mm", "50", "--json")
    assert code == 0 and json.loads(out)["layers"][1]["from_mm"] == 50.0


@pytest.mark.parametrize("extra, text", [
    (["--boundary-mm", "50"], "--boundary-mm needs --layers two (got --layers one)"),
    (["--layers", "two", "--boundary-mm", "500"], "--boundary-mm must be in (0, 200] mm (got 500)"),
    (["--layers", "two", "--model", "nonholonomic"], "--layers two needs --model path-memory (got --model nonholonomic)"),
    (["--observe", "500:1"], "--observe no. 4: depth must be in (0, 200] mm (got 500)"),
    (["--probe-depth-mm", "300"], "--probe-depth-mm must be in (0, 200) mm (got 300)"),
    (["--probe-depth-mm", "35"], "--observe no. 1: depth must be in [--probe-depth-mm, 200] = [35, 200] mm (got 20)"),
])
def test_plan_fit_errors_are_said_in_mm_with_the_flags(capsys, extra, text):
    code, out, err = run(capsys, "plan", *G18, "--tip-load-n", "1.47", *OBS, "--target-depth-mm", "140", *extra)
    assert (code, out, err) == (2, "", f"error: {text}\n")
