"""``track-us`` and ``segment``: outputs against the library, overlays, and every bad-input class.

A click group is built here and :func:`needlebend.cli.imaging.register` adds
the commands; :class:`click.testing.CliRunner` runs them. ``run_main`` mimics
the main entry point (``standalone_mode=False``, ``error: <message>``, exit 2)
so that the one-line message itself is checked; ``run`` uses click's
standalone mode (exit code 2, no traceback).
"""

from __future__ import annotations

import json

import click
import imageio.v3 as iio
import numpy as np
import pytest
from click.testing import CliRunner

from needlebend.cli.imaging import register
from needlebend.imaging.io import ImageSequence, write_plus_metafile
from needlebend.imaging.longitudinal import segment
from needlebend.imaging.synthetic import Line, LongitudinalScene, TransverseScene, longitudinal_image, transverse_sequence
from needlebend.imaging.transverse import track

H_US = 0.1e-3
R = 0.635e-3


@pytest.fixture(scope="module")
def group() -> click.Group:
    g = click.Group("needlebend")
    register(g)
    return g


def run(group, *args):
    return CliRunner().invoke(group, [str(a) for a in args])


def run_main(group, *args):
    """(exit code, stdout, one-line error) as ``needlebend.cli.main`` reports them."""
    res = CliRunner().invoke(group, [str(a) for a in args], standalone_mode=False)
    exc = res.exception
    if exc is None:
        return 0, res.output, ""
    if isinstance(exc, click.UsageError):
        return 2, res.output, f"error: {exc.format_message()}"
    if isinstance(exc, ValueError):
        return 2, res.output, f"error: {str(exc).splitlines()[0]}"
    raise exc


def assert_usage_error(group, args, *needles):
    code, _, err = run_main(group, *args)
    assert code == 2, err
    assert "\n" not in err and err.startswith("error: ")
    for n in needles:
        assert n in err, err
    res = run(group, *args)
    assert res.exit_code == 2 and "Traceback" not in res.output


@pytest.fixture(scope="module")
def us(tmp_path_factory):
    """A transverse sequence as a PLUS metafile (spacing in the file) and as PNGs (none)."""
    d = tmp_path_factory.mktemp("us")
    n = 10
    c = np.column_stack([0.012 + np.linspace(0, 0.0008, n), np.full(n, 0.008)])
    seq = transverse_sequence(TransverseScene(shape_px=(160, 200)), c, 0)
    mha = write_plus_metafile(d / "us.mha", ImageSequence.make(seq.frames, spacing_m=(H_US, H_US), timestamps_s=np.arange(n) / 30))
    pngs = []
    for i, f in enumerate(seq.frames):
        pngs.append(d / f"f{i:02d}.png")
        iio.imwrite(pngs[-1], f)
    return {"dir": d, "mha": mha, "pngs": pngs, "frames": seq.frames, "centres": c}


@pytest.fixture(scope="module")
def cam(tmp_path_factory):
    d = tmp_path_factory.mktemp("cam")
    sc = LongitudinalScene(shape_px=(240, 320), entry_px=(30.0, 100.0), inserted_length_m=0.05, lines=(Line(15, 0, 15, 239, 5, 1.0),))
    img, truth = longitudinal_image(sc, 1)
    path = d / "cam.png"
    iio.imwrite(path, img)
    return {"dir": d, "png": path, "img": img, "truth": truth, "scene": sc}


# ---------------------------------------------------------------- track-us
def test_track_us_json_matches_the_library(group, us):
    res = run(group, "track-us", us["mha"], "--json")
    assert res.exit_code == 0, res.output
    assert res.output.strip().count("\n") == 0
    out = json.loads(res.output)
    lib = track(us["frames"], H_US, R)
    assert len(out["frames"]) == 10
    for rec, x, y, f in zip(out["frames"], lib.x_m, lib.y_m, lib.found):
        assert set(rec) >= {"index", "x_mm", "y_mm", "found", "confidence"}
        assert rec["found"] == bool(f)
        assert rec["x_mm"] == pytest.approx(x * 1e3, abs=1e-3)
        assert rec["y_mm"] == pytest.approx(y * 1e3, abs=1e-3)
    assert out["spacing_from"] == "file"
    assert out["frames"][3]["time_s"] == pytest.approx(0.1)
    err = np.hypot(np.array([r["x_mm"] for r in out["frames"]]) - us["centres"][:, 0] * 1e3,
                   np.array([r["y_mm"] for r in out["frames"]]) - us["centres"][:, 1] * 1e3)
    assert np.median(err) < 0.15


def test_track_us_png_list_with_spacing_and_start(group, us):
    start = us["centres"][0] / H_US - [0, R / H_US]
    res = run(group, "track-us", *us["pngs"], "--pixel-spacing-mm", "0.1", "--start-px", f"{start[0]:.1f},{start[1]:.1f}", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["spacing_from"] == "option" and all(r["found"] for r in out["frames"])


def test_track_us_missing_frames_are_null_in_json(group, tmp_path):
    n = 8
    c = np.column_stack([np.full(n, 0.010), np.full(n, 0.008)])
    vis = np.ones(n)
    vis[4:6] = 0
    seq = transverse_sequence(TransverseScene(shape_px=(160, 200)), c, 2, visible=vis)
    path = write_plus_metafile(tmp_path / "drop.mha", ImageSequence.make(seq.frames, spacing_m=(H_US, H_US)))
    out = json.loads(run(group, "track-us", path, "--json").output)
    assert [r["found"] for r in out["frames"]] == [True] * 4 + [False] * 2 + [True] * 2
    assert out["frames"][4]["x_mm"] is None and out["frames"][4]["y_mm"] is None


def test_track_us_table_and_overlays(group, us, tmp_path):
    res = run(group, "track-us", us["mha"], "--overlay", tmp_path / "ov")
    assert res.exit_code == 0, res.output
    assert "needle cross-section per frame" in res.output and "confidence" in res.output
    files = sorted((tmp_path / "ov").glob("overlay_*.png"))
    assert len(files) == 10
    img = iio.imread(files[0])
    assert img.shape == (160, 200, 3)
    assert np.any(np.all(img == (255, 210, 0), axis=-1)), "ROI drawn"
    assert np.any(np.all(img == (0, 255, 80), axis=-1)), "found point drawn"
    # existing overlays are kept unless --force
    before = files[0].read_bytes()
    assert_usage_error(group, ["track-us", us["mha"], "--overlay", tmp_path / "ov"], "--overlay", "exists; pass --force")
    assert files[0].read_bytes() == before
    assert run(group, "track-us", us["mha"], "--overlay", tmp_path / "ov", "--force").exit_code == 0


def test_track_us_overlay_never_replaces_an_input(group, us, tmp_path):
    src = tmp_path / "overlay_0000.png"
    iio.imwrite(src, us["frames"][0])
    assert_usage_error(group, ["track-us", src, "--pixel-spacing-mm", "0.1", "--overlay", tmp_path, "--force"], "would replace the input")
    (tmp_path / "afile").write_text("x")
    assert_usage_error(group, ["track-us", us["mha"], "--overlay", tmp_path / "afile"], "is a file; give a folder")


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--pixel-spacing-mm", "0"], ["--pixel-spacing-mm must be in (0, 10] mm"]),
        (["--pixel-spacing-mm", "-0.1"], ["--pixel-spacing-mm must be in (0, 10] mm"]),
        (["--pixel-spacing-mm", "nan"], ["--pixel-spacing-mm must be in (0, 10] mm"]),
        (["--pixel-spacing-mm", "20"], ["--pixel-spacing-mm must be in (0, 10] mm"]),
        (["--pixel-spacing-mm", "abc"], ["--pixel-spacing-mm must be a number of mm"]),
        (["--pixel-spacing-mm", "0.1,0.1,0.1"], ["--pixel-spacing-mm must be one value or X,Y"]),
        (["--start-px", "1000,10"], ["--start-px must be inside the image, x in [0, 199]"]),
        (["--start-px", "10"], ["--start-px must be X,Y in pixels"]),
        (["--start-px", "inf,3"], ["--start-px must be finite"]),
        (["--needle-radius-mm", "0"], ["--needle-radius-mm must be in (0, 10] mm"]),
        (["--needle-radius-mm", "3"], ["tracking window", "is larger than the 200x160 px image"]),
        (["--needle-radius-mm", "0.01"], ["tracking window (10 needle radii) is 1.0 px, under 5 px"]),
        (["--roi", "0,0,300,100"], ["roi (0, 0, 300, 100) is outside the 200x160 px image"]),
        (["--roi", "10,10,10,100"], ["roi (10, 10, 10, 100) is empty"]),
        (["--roi", "10,10,13,100"], ["under 5 px on a side", "200x160 px image"]),
        (["--roi", "1,2,3"], ["--roi must be X0,Y0,X1,Y1"]),
    ],
)
def test_track_us_bad_input(group, us, extra, needles):
    assert_usage_error(group, ["track-us", us["mha"], *extra], *needles)


def test_track_us_spacing_required_and_files_checked(group, us, tmp_path):
    assert_usage_error(group, ["track-us", *us["pngs"][:2]], "--pixel-spacing-mm is required", "gives no pixel spacing")
    assert_usage_error(group, ["track-us", tmp_path / "nope.mha"], "cannot read", "no such file")
    (tmp_path / "junk.mha").write_bytes(b"garbage without header")
    assert_usage_error(group, ["track-us", tmp_path / "junk.mha"], "cannot read", "junk.mha")
    (tmp_path / "x.xyz").write_text("?")
    assert_usage_error(group, ["track-us", tmp_path / "x.xyz", "--pixel-spacing-mm", "0.1"], "unknown format")
    res = run(group, "track-us")
    assert res.exit_code == 2


def test_track_us_warns_when_the_option_overrides_the_file(group, us):
    res = CliRunner().invoke(group, ["track-us", str(us["mha"]), "--pixel-spacing-mm", "0.2", "--json"])
    assert res.exit_code == 0
    assert "warning: --pixel-spacing-mm 0.2,0.2 differs from the file's 0.1,0.1 mm" in res.output
    out = json.loads(res.output.splitlines()[-1])
    assert out["pixel_spacing_mm"] == [0.2, 0.2]


# ---------------------------------------------------------------- segment
def test_segment_json_matches_the_library(group, cam):
    sc = cam["scene"]
    args = ["segment", cam["png"], "--mm-per-px", "0.2", "--entry-px", "30,100", "--inserted-length-mm", "50", "--json"]
    res = run(group, *args)
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    lib = segment(cam["img"], sc.pixel_spacing_m, entry_px=(30, 100), inserted_length_m=0.05)
    assert out["method"] == "arc-length" and out["polarity"] == "dark"
    np.testing.assert_allclose(out["tip_px"], lib.tip_px, atol=0.01)
    np.testing.assert_allclose(out["tip_mm"], lib.tip_m * 1e3, atol=0.001)
    assert np.hypot(*(np.array(out["tip_px"]) - cam["truth"].tip_px)) * 0.2 < 0.5
    curve = np.array(out["curve"])
    assert curve.shape[1] == 2 and len(curve) > 50
    np.testing.assert_allclose(curve[-1], out["tip_px"], atol=0.02)
    assert out["length_mm"] == pytest.approx(50.0, abs=0.05)


def test_segment_intensity_and_table_and_overlay(group, cam, tmp_path):
    res = run(group, "segment", cam["png"], "--mm-per-px", "0.2", "--polarity", "dark", "--json")
    assert json.loads(res.output)["method"] == "intensity"
    out_png = tmp_path / "seg.png"
    res = run(group, "segment", cam["png"], "--mm-per-px", "0.2", "--overlay", out_png)
    assert res.exit_code == 0, res.output
    assert "tip" in res.output and "intensity" in res.output
    img = iio.imread(out_png)
    assert img.shape == (240, 320, 3) and np.any(np.all(img == (255, 40, 40), axis=-1))
    assert_usage_error(group, ["segment", cam["png"], "--mm-per-px", "0.2", "--overlay", out_png], "pass --force to replace it")
    assert run(group, "segment", cam["png"], "--mm-per-px", "0.2", "--overlay", out_png, "--force").exit_code == 0


def test_segment_overlay_never_replaces_the_image(group, cam):
    before = cam["png"].read_bytes()
    assert_usage_error(group, ["segment", cam["png"], "--mm-per-px", "0.2", "--overlay", cam["png"], "--force"], "must not be an input file")
    assert cam["png"].read_bytes() == before


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--mm-per-px", "0"], ["--mm-per-px must be in (0, 10] mm"]),
        (["--mm-per-px", "x"], ["--mm-per-px must be a number of mm"]),
        (["--mm-per-px", "0.2,0.3"], ["--mm-per-px must be one value (square pixels)"]),
        (["--mm-per-px", "0.2", "--entry-px", "400,10"], ["--entry-px must be inside the image, x in [0, 319]"]),
        (["--mm-per-px", "0.2", "--entry-px", "a,b"], ["--entry-px must be X,Y in pixels"]),
        (["--mm-per-px", "0.2", "--inserted-length-mm", "-5"], ["--inserted-length-mm must be in (0, 10000] mm"]),
        (["--mm-per-px", "0.2", "--entry-px", "30,100", "--inserted-length-mm", "300"], ["inserted length", "longer than the needle curve"]),
        (["--mm-per-px", "0.2", "--overlay", "out.jpg"], ["--overlay must end in .png"]),
        (["--mm-per-px", "0.2", "--polarity", "grey"], ["grey"]),
        ([], ["--mm-per-px is required"]),
    ],
)
def test_segment_bad_input(group, cam, extra, needles):
    assert_usage_error(group, ["segment", cam["png"], *extra], *needles)


def test_segment_rejects_multiframe_and_unreadable(group, us, tmp_path):
    assert_usage_error(group, ["segment", us["mha"]], "has 10 frames; segment takes one image")
    assert_usage_error(group, ["segment", tmp_path / "none.png", "--mm-per-px", "0.2"], "no such file")
    assert_usage_error(group, ["segment", tmp_path, "--mm-per-px", "0.2"], "is a directory")


def test_segment_without_a_needle_exits_1_with_the_reason(group, tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "noise.png"
    iio.imwrite(path, rng.integers(100, 140, (120, 160), dtype=np.uint8))
    res = run(group, "segment", path, "--mm-per-px", "0.2")
    assert res.exit_code == 1 and "no needle" in res.output and "Traceback" not in res.output
    res = run(group, "segment", path, "--mm-per-px", "0.2", "--json")
    assert res.exit_code == 1
    out = json.loads(res.output)
    assert out["found"] is False and "no needle" in out["reason"] and out["confidence"] == 0.0


@pytest.mark.parametrize("mm", ["1e-9", "1e-300", "1e-7", "5"])
def test_segment_absurd_pixel_spacing_is_one_line(group, cam, mm):
    """issue 12: 1e-9 / 1e-300 gave a traceback and 1e-7 ran for more than a minute."""
    assert_usage_error(group, ["segment", cam["png"], "--mm-per-px", mm], str(cam["png"]), "makes the needle radius")


def test_segment_errors_name_the_file(group, tmp_path):
    path = tmp_path / "flat.png"
    iio.imwrite(path, np.full((60, 80), 90, dtype=np.uint8))
    assert_usage_error(group, ["segment", path, "--mm-per-px", "0.2"], str(path), "image is flat")


def test_segment_roi_is_applied_and_checked(group, cam):
    full = json.loads(run(group, "segment", cam["png"], "--mm-per-px", "0.2", "--entry-px", "30,100", "--json").output)
    cut = json.loads(run(group, "segment", cam["png"], "--mm-per-px", "0.2", "--entry-px", "30,100", "--roi", "20,40,320,200", "--json").output)
    assert cut["region_px"][:2] == [20, 40]
    assert np.hypot(*(np.subtract(cut["tip_px"], full["tip_px"]))) < 3.0
    assert_usage_error(group, ["segment", cam["png"], "--mm-per-px", "0.2", "--roi", "0,0,400,100"], "outside the 320x240 px image")
    assert_usage_error(group, ["segment", cam["png"], "--mm-per-px", "0.2", "--roi", "0,0,4,100"], "under 5 px")
    assert_usage_error(group, ["segment", cam["png"], "--mm-per-px", "0.2", "--roi", "50,0,300,200", "--entry-px", "30,100"],
                       "outside the region searched")


def test_segment_paper_method_is_selectable(group, cam):
    out = json.loads(run(group, "segment", cam["png"], "--mm-per-px", "0.2", "--entry-px", "30,100", "--inserted-length-mm", "50",
                         "--method", "paper", "--json").output)
    assert out["evidence"] == "paper"
    truth = cam["truth"]
    assert np.hypot(*(np.subtract(out["tip_px"], truth.tip_px))) < 3.0


def test_track_us_roi_gives_the_same_track(group, us):
    full = json.loads(run(group, "track-us", us["mha"], "--json").output)
    cut = json.loads(run(group, "track-us", us["mha"], "--roi", "40,20,200,150", "--json").output)
    for a, b in zip(full["frames"], cut["frames"]):
        assert a["found"] == b["found"]
        if a["found"]:
            assert abs(a["x_mm"] - b["x_mm"]) < 0.15 and abs(a["y_mm"] - b["y_mm"]) < 0.15


def test_segment_spacing_from_a_plus_file(group, cam, tmp_path):
    path = write_plus_metafile(tmp_path / "one.mha", ImageSequence.make(cam["img"], spacing_m=(0.2e-3, 0.2e-3)))
    out = json.loads(run(group, "segment", path, "--entry-px", "30,100", "--inserted-length-mm", "50", "--json").output)
    assert out["spacing_from"] == "file" and out["mm_per_px"] == pytest.approx(0.2)
