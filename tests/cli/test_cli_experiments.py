"""CLI: simulate, check, evaluate (and demo-chain, in test_image_measurement.py) — registered on a fresh click group."""

from __future__ import annotations

import json

import click
import pytest
from click.testing import CliRunner

from needlebend.cli import experiments as cli_experiments


@pytest.fixture(scope="module")
def simulated(app, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "ds"
    res = CliRunner().invoke(app, ["simulate", "--preset", "plastisol", "--insertions", "3", "--out", str(out), "--seed", "4"])
    assert res.exit_code == 0, res.output
    return out, res


def _fails(app, args, text):
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    assert text in res.output, res.output
    return res


def test_simulate_writes_a_valid_dataset(app, simulated):
    out, res = simulated
    assert "dataset written to" in res.output and "3/3" in res.output  # the progress bar
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["generator"]["seed"] == 4 and meta["generator"]["preset"] == "plastisol"
    assert len(meta["insertions"]) == 3
    res = CliRunner().invoke(app, ["check", str(out)])
    assert res.exit_code == 0 and "valid (3 insertions" in res.output


def test_simulate_is_reproducible(app, simulated, tmp_path):
    out, _ = simulated
    again = tmp_path / "again"
    CliRunner().invoke(app, ["simulate", "--preset", "plastisol", "--insertions", "1", "--out", str(again), "--seed", "4"])
    assert (out / "insertions" / "01.csv").read_text() == (again / "insertions" / "01.csv").read_text()
    assert (out / "axial" / "01.csv").read_text() == (again / "axial" / "01.csv").read_text()


def test_simulate_never_overwrites_without_force(app, simulated):
    out, _ = simulated
    before = (out / "metadata.json").read_text()
    _fails(app, ["simulate", "--preset", "gelatin", "--insertions", "1", "--out", str(out)], "exists and is not empty; pass --force")
    assert (out / "metadata.json").read_text() == before


@pytest.mark.parametrize(
    "args, text",
    [
        (["simulate", "--preset", "gelatin", "--insertions", "0", "--out", "x"], "--insertions must be in [1, 1000] (got 0)"),
        (["simulate", "--preset", "gelatin", "--out", "x", "--probe-plane-mm", "200"], "--probe-plane-mm must be in [0, 140)"),
        (["simulate", "--preset", "gelatin", "--out", "x", "--seed", "-1"], "--seed must be >= 0"),
        (["simulate", "--preset", "gelatin", "--out", "x", "--seed", "1.5"], "--seed must be an integer >= 0 (got 1.5)"),
        (["simulate", "--preset", "gelatin", "--out", "x", "--us-step-mm", "nan"], "--us-step-mm must be in [0.1, 20] mm (got nan)"),
        (["simulate", "--preset", "jelly", "--out", "x"], "jelly"),
        (["simulate", "--preset", "gelatin", "--out", "x", "--images", "--us-step-mm", "0"], "--us-step-mm must be in [0.1, 20] mm"),
        (["simulate", "--preset", "gelatin", "--out", "x", "--images", "--camera-step-mm", "50"], "--camera-step-mm must be in [0.1, 20]"),
        (["simulate", "--preset", "gelatin", "--out", "x", "--images", "--jobs", "0"], "--jobs must be in [1, 64] (got 0)"),
    ],
)
def test_simulate_bad_input(app, tmp_path, args, text):
    args = [str(tmp_path / a) if a == "x" else a for a in args]
    _fails(app, args, text)
    assert not (tmp_path / "x").exists()


def test_check_reports_every_problem_with_file_row_column(app, simulated, tmp_path):
    out, _ = simulated
    bad = tmp_path / "bad"
    import shutil

    shutil.copytree(out, bad)
    t = bad / "insertions" / "01.csv"
    lines = t.read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[1], "oops", 1)
    t.write_text("\n".join(lines) + "\n")
    (bad / "axial" / "02.csv").unlink()
    res = _fails(app, ["check", str(bad)], "2 problems")
    assert "insertions/01.csv, row 4, column tip_deflection_mm: must be a number (got 'oops')" in res.output
    assert "axial/02.csv: is listed in metadata.json but does not exist" in res.output
    _fails(app, ["check", str(tmp_path / "missing")], "does not exist")


def test_evaluate_writes_the_report_and_records_settings(app, simulated, tmp_path):
    out, _ = simulated
    rep = tmp_path / "rep"
    res = CliRunner().invoke(app, ["evaluate", str(out), "--out", str(rep), "--sweep-mm", "40:140:50"])
    assert res.exit_code == 0, res.output
    assert "report written to" in res.output
    for name in ("report.md", "report.html", "fig11.png", "fig11.svg", "fig12.png", "fig12.svg", "fig12.csv", "table2.csv",
                 "comparison.csv", "table1_virtual_sensor.csv", "settings.json"):
        assert (rep / name).is_file(), name
    settings = json.loads((rep / "settings.json").read_text())
    assert settings["evaluation_settings"]["sweep_step"] == pytest.approx(0.05)
    assert settings["command"].startswith("needlebend evaluate ")
    assert "--sweep-mm 40:140:50" in settings["command"]
    # never over an existing report without --force; with it, replaced
    _fails(app, ["evaluate", str(out), "--out", str(rep)], "exists and is not empty")
    res = CliRunner().invoke(app, ["evaluate", str(out), "--out", str(rep), "--sweep-mm", "140:140:5", "--force"])
    assert res.exit_code == 0, res.output
    assert json.loads((rep / "settings.json").read_text())["evaluation_settings"]["sweep_start"] == pytest.approx(0.14)


@pytest.mark.parametrize(
    "extra, text",
    [
        (["--sampled-depth-mm", "500"], "--sampled-depth-mm must be in (0, 140] mm"),
        (["--sweep-mm", "30-140"], "--sweep-mm must be START:STOP:STEP"),
        (["--sweep-mm", "140:30:5"], "--sweep-mm needs 0 < START <= STOP"),
        (["--sweep-mm", "30:nan:5"], "--sweep-mm must be finite (got '30:nan:5')"),
        (["--sampled-depth-mm", "inf"], "--sampled-depth-mm must be a finite number of mm (got inf)"),
        (["--tip-load-n", "-1"], "--tip-load-n must be in (0, 1000] N"),
        (["--n-links", "1"], "--n-links must be in [2, 100000]"),
        (["--sweep-mm", "30:140:1e-9"], "--sweep-mm STEP must be in [0.11011, inf) mm for 30:140, at most 1000 sampled depths"),
    ],
)
def test_evaluate_bad_options(app, simulated, tmp_path, extra, text):
    out, _ = simulated
    _fails(app, ["evaluate", str(out), "--out", str(tmp_path / "r")] + extra, text)
    assert not (tmp_path / "r").exists()


def test_evaluate_refuses_an_invalid_dataset(app, tmp_path):
    (tmp_path / "d").mkdir()
    _fails(app, ["evaluate", str(tmp_path / "d"), "--out", str(tmp_path / "r")], "metadata.json: is missing")


def test_main_entry_point_prints_one_line_error(simulated, tmp_path, capsys):
    """Through needlebend.cli.main: 'error: …' and exit code 2."""
    from needlebend.cli import app as main_cli

    group = click.Group(commands=dict(main_cli.cli.commands))
    cli_experiments.register(group)
    old = main_cli.cli
    main_cli.cli = group
    try:
        with pytest.raises(SystemExit) as exc:
            main_cli.main(["simulate", "--preset", "gelatin", "--insertions", "0", "--out", str(tmp_path / "x")])
    finally:
        main_cli.cli = old
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --insertions must be in [1, 1000] (got 0)"]


def test_output_folder_is_never_the_input_dataset_or_inside_it(app, simulated, tmp_path):
    """Issue 12 item 23: evaluate D --out D --force, --out D/sub, --out '' are refused and D is unchanged."""
    import os

    out, _ = simulated
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    for target in (str(out), str(out / "report"), os.path.relpath(out)):
        _fails(app, ["evaluate", str(out), "--out", target, "--force"], "must not be the input dataset")
    _fails(app, ["evaluate", str(out), "--out", ""], "--out must be a folder path (got '')")
    _fails(app, ["simulate", "--preset", "gelatin", "--out", ""], "--out must be a folder path (got '')")
    _fails(app, ["demo-chain", "--dataset", " ", "--plot", str(tmp_path / "p.png")], "--dataset must be a folder path")
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_check_and_evaluate_refuse_deeply_nested_metadata(app, tmp_path):
    """Issue 12 item 19: a metadata.json nested 100 000 levels deep is one line with exit 2, not a RecursionError."""
    d = tmp_path / "deep"
    d.mkdir()
    (d / "metadata.json").write_text("[" * 100_000 + "]" * 100_000)
    for args in (["check", str(d)], ["evaluate", str(d), "--out", str(tmp_path / "r")]):
        res = _fails(app, args, "metadata.json: is nested too deeply")
        assert "Traceback" not in res.output and res.exception is None or isinstance(res.exception, SystemExit)


def test_check_and_evaluate_a_90_mm_shape_dataset(app, tmp_path):
    """Issue 13: shapes of a 90 mm needle, one insertion, no force columns: check counts the shapes, evaluate
    reads its depths from the data and says which protocols did not run; settings.json floats are rounded."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from test_evaluation import _shape_lab

    root = _shape_lab(tmp_path / "lab")
    res = CliRunner().invoke(app, ["check", str(root)])
    assert res.exit_code == 0 and "valid (1 insertion, 4 frames, 4 shapes" in res.output, res.output
    res = CliRunner().invoke(app, ["evaluate", str(root), "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    assert "D = 75 mm" in res.output and "not run: transfer, comparison, virtual_sensor" in res.output
    settings = json.loads((tmp_path / "rep" / "settings.json").read_text())
    assert settings["evaluation_settings"]["sweep_depths"] == [0.075, 0.08, 0.085, 0.09]
    assert "one insertion" in settings["not_run"]["transfer"]
    assert "--sampled-depth-mm" not in settings["command"]
