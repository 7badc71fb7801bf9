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


@pytest.mark.parametrize(
    "extra, text",
    [
        (["--target-depth-mm", "240"], "target_depth must be in (0.04, 0.2] m"),
        (["--target-depth-mm", "30"], "target_depth must be in (0.04, 0.2] m"),
        (["--target-depth-mm", "140", "--target-offset-mm", "9"], "the offsets reachable"),
        (["--target-depth-mm", "140", "--flip-mm", "10", "--flip-mm", "15"], "at least min_spacing"),
        (["--target-depth-mm", "140", "--observe", "40:x"], "--observe must be DEPTH_MM:OFFSET_MM"),
        (["--target-depth-mm", "140", "--max-flips", "0"], "max_flips must be an integer"),
    ],
)
def test_plan_bad_input_is_one_line_exit_2(capsys, extra, text):
    code, out, err = run(capsys, "plan", *G18, "--tip-load-n", "1.47", *OBS, *extra)
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("error:") and text in err, err
