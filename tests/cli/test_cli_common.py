"""The shared CLI pieces: the number types, library re-wording, JSON rounding, and the one output-folder rule."""

from __future__ import annotations

import json
import math

import click
import pytest
from hypothesis import given
from hypothesis import strategies as st

from needlebend._checks import check_output_folder
from needlebend.cli.common import Integer, Number, json_value, library, plural, reword


def _parse(tp, text):
    @click.command()
    @click.option("--x", type=tp)
    def cmd(x):
        click.echo(repr(x))

    try:
        return cmd.main(["--x", text], standalone_mode=False), None
    except click.UsageError as exc:
        return None, exc.format_message()


@pytest.mark.parametrize(
    ("tp", "text", "message"),
    [
        (Number(positive=True, unit="mm"), "0", "--x must be a finite number > 0 mm (got 0)"),
        (Number(positive=True, unit="mm"), "abc", "--x must be a finite number > 0 mm (got 'abc')"),
        (Number(nonneg=True), "nan", "--x must be a finite number >= 0 (got nan)"),
        (Number(), "inf", "--x must be a finite number (got inf)"),
        (Number(0.0, 90.0, unit="degrees", open_high=True), "90", "--x must be in (0, 90) degrees (got 90)"),
        (Number(1.0, 5.0, closed_low=True), "0.5", "--x must be in [1, 5] (got 0.5)"),
        (Integer(2, 100000), "1", "--x must be in [2, 100000] (got 1)"),
        (Integer(2, 100000), "2.5", "--x must be an integer in [2, 100000] (got 2.5)"),
        (Integer(0), "x", "--x must be an integer >= 0 (got 'x')"),
    ],
)
def test_number_types_refuse_with_one_line_naming_the_flag(tp, text, message):
    _, msg = _parse(tp, text)
    assert msg == message


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300))
def test_number_accepts_exactly_the_range(x):
    tp = Number(-1.0, 2.0, closed_low=True)
    ok = -1.0 <= x <= 2.0
    assert tp.check(x) is ok


def test_numeric_options_show_a_number_type_in_help():
    from needlebend.cli import cli

    for name in ("predict", "identify", "virtual-sensor", "tip-load", "free-space"):
        cmd = cli.commands[name]
        for p in cmd.params:
            if isinstance(p, click.Option) and not p.is_flag:
                assert p.help, f"{name} {p.opts} has no help text"
                if any(s in p.name for s in ("_mm", "_n", "_deg", "_gpa", "_g", "k0", "k1", "n_links", "coverage")):
                    assert isinstance(p.type, (Number, Integer, click.Choice)) or p.name in ("depths_mm",), (name, p.opts, p.type)


def test_library_errors_are_reworded_with_flags():
    def boom():
        raise ValueError("tip_load must be in [-393, 393] N for this needle\nsecond line")

    with pytest.raises(click.UsageError) as exc:
        library(boom, {"tip_load": "--tip-load-n"})
    assert exc.value.format_message() == "--tip-load-n must be in [-393, 393] N for this needle"
    assert reword("x 'd' exists and is not empty; pass force=True to write into it", {"force": "--force"}).endswith(
        "pass --force to write into it")
    assert reword("'out/force' is not empty; pass force=True", {"force=True": "--force"}) == "'out/force' is not empty; pass --force"
    assert reword("no needle (check polarity and the image)", {"polarity": "--polarity"}) == "no needle (check --polarity and the image)"
    assert reword("tip_loads must be ...", {"tip_load": "--tip-load-n"}) == "tip_loads must be ..."  # whole names only


def test_json_floats_are_rounded_and_infinite_values_null():
    import numpy as np

    obj = json_value({"a": 0.1 + 0.2, "b": [np.float64(1 / 3), math.inf], "c": np.array([0.30000000000000004, -math.nan]),
                      "d": True, "e": 3})
    assert json.dumps(obj) == '{"a": 0.3, "b": [0.333333333333333, null], "c": [0.3, null], "d": true, "e": 3}'


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_json_rounding_keeps_15_significant_digits(x):
    y = json_value(x)
    assert y == pytest.approx(x, rel=5e-15, abs=0.0)


def test_plural():
    assert plural(1, "insertion") == "1 insertion"
    assert plural(2, "insertion") == "2 insertions"
    assert plural(0, "frame") == "0 frames"


def test_output_folder_rule(tmp_path):
    new = tmp_path / "a" / "b"
    assert check_output_folder("out", new) == new and new.is_dir()
    assert check_output_folder("out", new) == new  # empty: fine
    (new / "f.txt").write_text("x")
    with pytest.raises(FileExistsError, match="exists and is not empty; pass force=True"):
        check_output_folder("out", new)
    assert check_output_folder("out", new, force=True) == new
    with pytest.raises(FileExistsError, match="exists and is not a folder"):
        check_output_folder("out", new / "f.txt", force=True)
    with pytest.raises(ValueError, match="must be a folder path"):
        check_output_folder("out", "")
    later = tmp_path / "later"
    check_output_folder("out", later, create=False)
    assert not later.exists()


def test_output_folder_is_never_an_input_or_inside_one(tmp_path):
    data = tmp_path / "dataset"
    data.mkdir()
    for target in (data, data / "report", data / "a" / ".." / "b"):
        with pytest.raises(ValueError, match="must not be the input dataset"):
            check_output_folder("out", target, force=True, inputs=(data,))
    assert check_output_folder("out", tmp_path / "report", inputs=(data,)).is_dir()
