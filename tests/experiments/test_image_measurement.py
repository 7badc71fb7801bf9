"""Deflections measured from rendered images (simulate --images) and the frames-to-prediction chain (demo-chain).

Known truth: the simulator's tip path and shaft, stored beside the tracked values. The bounds are
those the image pipeline meets on its own benchmark (docs/imaging.md §4) with some margin; a
tracker that returned zeros, the axis, or a copy of the truth fails them.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from needlebend.experiments import dataset
from needlebend.experiments.chain import image_chain
from needlebend.experiments.evaluation import EvaluationSettings, evaluate
from needlebend.experiments.image_measurement import CameraView, ImageMeasurement, _arc_curvature, frame_reference
from needlebend.experiments.simulate import simulate_experiment
from needlebend.imaging.io import read_sequence
from needlebend.experiments.presets import PRESETS
from needlebend.imaging.transverse import track

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _errors(measured, truth):
    ok = np.isfinite(measured) & np.isfinite(truth)
    return measured[ok] - truth[ok], ok


@pytest.fixture(scope="module")
def camera_ds(tmp_path_factory):
    """One gelatin insertion: camera (tip), following probe, fixed probe at 40 mm; coarse steps to stay fast."""
    root = tmp_path_factory.mktemp("img") / "gelatin"
    m = ImageMeasurement.for_preset(PRESETS["gelatin"], us_step=2e-3, camera_step=4e-3)
    simulate_experiment("gelatin", 1, root, seed=5, measure=m)
    return root, dataset.load(root)


@pytest.fixture(scope="module")
def us_ds(tmp_path_factory):
    """Two biological insertions measured by ultrasound (1 mm frames), fixed probe at 40 mm."""
    root = tmp_path_factory.mktemp("img") / "bio"
    simulate_experiment("biological", 2, root, seed=2, measure=ImageMeasurement.for_preset(PRESETS["biological"]))
    return root, dataset.load(root)


# ---------------------------------------------------------------------- what is written
def test_image_dataset_metadata_and_frames(camera_ds):
    root, ds = camera_ds
    meta = ds.metadata
    assert meta["measurement"]["source"] == "camera" and "segment" in meta["measurement"]["noise_model"]
    im = meta["images"]
    assert set(im) == {"us_image", "probe_image", "camera_image"}
    assert (im["us_image"]["probe"], im["probe_image"]["probe"], im["probe_image"]["plane_depth_mm"]) == ("follow", "fixed", 40.0)
    assert im["camera_image"]["kind"] == "longitudinal" and im["camera_image"]["deflection_column"] == "tip_deflection_mm"
    assert im["us_image"]["deflection_column"] == "us_tip_deflection_mm"
    ins = ds.insertions[0]
    d_mm = np.round(ins.depth * 1e3, 6)
    for col, step, first in (("us_image", 2, 0), ("camera_image", 4, 4)):
        rows = [j for j, p in enumerate(ins.images[col]) if p is not None]
        assert d_mm[rows].tolist() == list(range(first, 141, step)), col
        assert ins.image_frames[col][rows[0]] == 0 and ins.image_frames[col][rows[-1]] == len(rows) - 1
        assert ins.images[col][rows[0]] == root / "images" / "01" / f"{col}.mha"
    # the fixed probe has frames only once the tip has passed its plane
    rows = [j for j, p in enumerate(ins.images["probe_image"]) if p is not None]
    first = np.flatnonzero(np.isfinite(ins.true_probe_deflection))[0]  # the tip reaches the plane
    assert np.all(np.isfinite(ins.true_probe_deflection[rows])) and rows[0] in (first, first + 1)
    assert rows == list(range(rows[0], 141, 2)) and 40 <= d_mm[rows[0]] <= 42
    seq = read_sequence(root / "images" / "01" / "us_image.mha")
    assert seq.n_frames == 71 and seq.shape == (128, 192) and seq.spacing_m == pytest.approx((1e-4, 1e-4))
    assert seq.origin_m == pytest.approx((-4.8e-3, -4.8e-3))  # the unbent axis at (0, 0)
    assert seq.timestamps_s[1] == pytest.approx(0.002 / 0.005)  # depth / 5 mm/s
    pose = seq.transforms_mm["ImageToTissue"]
    with np.load(ins.truth_path) as z:  # the image plane is at the tip: its x in the tissue frame, mm
        tip_x_mm = z["tip_axial_mm"][::2] + z["depth_mm"][::2] - ds.needle.length * 1e3
    assert pose[:, 0, 3] == pytest.approx(tip_x_mm, abs=1e-6)
    assert np.all(pose[:, 0, 3] <= ins.depth[::2] * 1e3 + 1e-9) and pose[-1, 0, 3] > 139.8  # a bent needle reaches less deep
    assert frame_reference("images/01/x.mha", 7) == "images/01/x.mha#7"


def test_tracked_deflections_follow_the_truth(camera_ds, us_ds):
    """Tracked − truth small against deflections of several mm; nearly every frame measured."""
    _, cam = camera_ds
    _, bio = us_ds
    checks = [(cam.insertions[0].tip_deflection, cam.insertions[0].true_tip_deflection, 0.03e-3, 0.15e-3, 0.95),
              (cam.insertions[0].us_tip_deflection, cam.insertions[0].true_tip_deflection, 0.06e-3, 0.25e-3, 0.9),
              (cam.insertions[0].probe_deflection, cam.insertions[0].true_probe_deflection, 0.06e-3, 0.25e-3, 0.9)]
    for ins in bio.insertions:
        checks += [(ins.tip_deflection, ins.true_tip_deflection, 0.06e-3, 0.25e-3, 0.9),
                   (ins.probe_deflection, ins.true_probe_deflection, 0.06e-3, 0.25e-3, 0.9)]
    for measured, truth, median, worst, fraction in checks:
        e, ok = _errors(measured, truth)
        assert ok.sum() >= fraction * np.isfinite(measured).sum() and ok.sum() > 20
        assert np.median(np.abs(e)) < median and np.max(np.abs(e)) < worst
        assert np.any(e != 0)  # measured, not copied
    for ins in bio.insertions:  # 2 % dropout: a few frames lost, most kept
        has = np.array([p is not None for p in ins.images["us_image"]])
        assert has.sum() == ins.depth.size and np.isfinite(ins.tip_deflection[has]).mean() >= 0.9
        assert ins.true_tip_deflection[-1] > 1e-3  # several mm: an error bound of 0.25 mm is a real test
        assert abs(ins.tip_deflection[-1] - ins.true_tip_deflection[-1]) < 0.25e-3


def test_fixed_probe_survives_a_dropout_first_frame(tmp_path):
    """30 % dropout, seed 7: the fixed probe's first frame shows no needle; the track must still lock on the shaft."""
    m = ImageMeasurement.for_preset(PRESETS["biological"], dropout=0.3, us_step=2e-3)
    ins = dataset.load(simulate_experiment("biological", 1, tmp_path / "e", seed=7, measure=m)).insertions[0]
    rows = np.flatnonzero([q is not None for q in ins.images["probe_image"]])
    assert np.isnan(ins.probe_deflection[rows[0]])  # the case under test
    e, ok = _errors(ins.probe_deflection[rows], ins.true_probe_deflection[rows])
    assert ok.mean() > 0.5 and np.max(np.abs(e)) < 0.25e-3


def test_columns_are_what_the_written_frames_give(us_ds):
    """Re-tracking the frames read back from the dataset reproduces tip_deflection_mm exactly."""
    _, ds = us_ds
    ins = ds.insertions[1]
    seq, rows, frames = dataset.image_sequence(ins, "us_image")
    tr = track(seq.frames[frames], seq.spacing_m, ds.needle.outer_radius, start_px=(48.0, 48.0), origin_m=seq.origin_m,
               axis_m=(0.0, 0.0))
    np.testing.assert_allclose(tr.deflection_m[:, 0], ins.tip_deflection[rows], rtol=1e-8, atol=1e-12)
    assert np.isnan(tr.deflection_m[:, 0]).sum() == np.isnan(ins.tip_deflection[rows]).sum()


def test_same_seed_same_insertions_with_and_without_images(camera_ds, tmp_path):
    root, img = camera_ds
    plain = dataset.load(simulate_experiment("gelatin", 1, tmp_path / "plain", seed=5))
    a, b = img.insertions[0], plain.insertions[0]
    for name in ("true_tip_deflection", "true_probe_deflection", "force_y", "moment_x", "axial_force"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.axial.force, b.axial.force)
    assert not np.allclose(a.tip_deflection, b.tip_deflection, equal_nan=True)
    assert plain.metadata["measurement"]["noise_std_mm"] == pytest.approx(0.08) and "images" not in plain.metadata


def test_evaluate_runs_on_image_measured_deflections(us_ds):
    _, ds = us_ds
    ev = evaluate(ds, EvaluationSettings(sweep_start=0.06, sweep_stop=0.14, sweep_step=0.08))
    assert ev.reference == "truth" and not ev.failures_of("fig11")
    rows = {r.column: r for r in ev.measurement}
    assert rows["tip_deflection_mm"].source == "us_image" and rows["probe_deflection_mm"].source == "probe_image"
    assert 0.9 < rows["tip_deflection_mm"].measured / rows["tip_deflection_mm"].expected <= 1.0
    assert rows["tip_deflection_mm"].median < 0.06e-3
    assert all(r.max_error.mean < 2e-3 for r in ev.fig12.rows)
    comp = {r.method: r for r in ev.comparison}
    assert comp["c"].n == 1 and comp["d"].n == 1  # the fixed probe's and the tip's tracked frames were used


# ---------------------------------------------------------------------- pieces and refusals
@pytest.mark.parametrize("y0, heading, kappa", [(0.0, 0.0, 0.5), (1e-4, 0.01, -2.0), (0.0, -0.02, 1e-7)])
def test_arc_curvature_recovers_a_circle(y0, heading, kappa):
    length = 0.12
    y_tip = y0 - (math.cos(heading + kappa * length) - math.cos(heading)) / kappa
    assert _arc_curvature(y0, heading, length, y_tip) == pytest.approx(kappa, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize(
    "kwargs, text",
    [
        ({"tip_source": "laser"}, "tip_source must be 'ultrasound' or 'camera'"),
        ({"us_step": 0.0}, "us_step must be in [0.1, 20] mm"),
        ({"camera_step": 0.05}, "camera_step must be in [0.1, 20] mm"),
        ({"dropout": 1.0}, "dropout must be in [0, 1)"),
    ],
)
def test_image_measurement_refuses_bad_settings(kwargs, text):
    with pytest.raises(ValueError) as exc:
        ImageMeasurement(**kwargs)
    assert text in str(exc.value)


def test_camera_field_of_view_must_reach_the_final_depth(tmp_path):
    m = ImageMeasurement.for_preset(PRESETS["plastisol"], camera=CameraView(shape_px=(96, 400)))
    with pytest.raises(ValueError, match="camera field of view ends at 75.8 mm, before the final depth 140 mm"):
        simulate_experiment("plastisol", 1, tmp_path / "x", measure=m)
    assert not (tmp_path / "x").exists()


def test_image_chain_refusals(us_ds):
    _, ds = us_ds
    with pytest.raises(ValueError, match="column camera_image must be described as a transverse sequence"):
        image_chain(ds, 0, "camera_image")
    with pytest.raises(ValueError, match="insertion must be one of 01, 02"):
        image_chain(ds, "07")
    with pytest.raises(ValueError, match="sampled depth 300 mm: no tracked frame within 2 mm"):
        image_chain(ds, 0, sampled_depth=0.3)


# ---------------------------------------------------------------------- commands
def test_simulate_images_command(app, tmp_path):
    out = tmp_path / "ds"
    res = CliRunner().invoke(app, ["simulate", "--preset", "two-layer", "--insertions", "1", "--out", str(out), "--images",
                                   "--us-step-mm", "2", "--probe-plane-mm", "0"])
    assert res.exit_code == 0, res.output
    assert "deflections measured from images" in res.output
    ds = dataset.load(out)
    assert set(ds.metadata["images"]) == {"us_image"} and ds.metadata["images"]["us_image"]["frame_step_mm"] == 2.0
    assert (out / "images" / "01" / "us_image.mha").is_file()
    res = CliRunner().invoke(app, ["check", str(out)])
    assert res.exit_code == 0 and "valid (1 insertion," in res.output


def test_demo_chain_table_figure_and_json(app, tmp_path):
    plot = tmp_path / "out" / "chain.png"
    keep = tmp_path / "kept"
    res = CliRunner().invoke(app, ["demo-chain", "--plot", str(plot), "--json", "--dataset", str(keep)])
    assert res.exit_code == 0, res.output
    obj = json.loads(res.output)
    assert plot.read_bytes()[:8] == PNG_MAGIC and obj["plot"] == str(plot)
    assert (obj["preset"], obj["seed"], obj["observation_mm"][0], obj["tip_load_n"]) == ("biological", 1, 40.0, 1.473)
    d, truth, pred, err = (np.array(obj[k], dtype=float) for k in ("depths_mm", "true_mm", "predicted_mm", "error_mm"))
    assert d[-1] == 140.0 and d.size == 141
    np.testing.assert_allclose(err, pred - truth, atol=2e-4)
    assert truth[-1] > 2.0  # the truth deflects by millimetres ...
    assert obj["max_abs_error_mm"] < 1.0  # ... and the prediction from the 40 mm frame stays within 1 mm of it
    assert obj["tracking_median_abs_error_mm"] < 0.06 and obj["found_fraction"] > 0.9
    assert obj["timings"]["total_s"] < 60.0
    # the kept dataset is valid and its column is what the chain tracked
    ds = dataset.load(keep)
    col = ds.insertions[0].tip_deflection * 1e3
    tracked = np.array([np.nan if v is None else v for v in obj["tracked_mm"]])
    np.testing.assert_allclose(tracked, col, atol=1e-4)
    # never over an existing figure or a non-empty dataset folder without --force
    before = plot.read_bytes()
    res = CliRunner().invoke(app, ["demo-chain", "--plot", str(plot)])
    assert res.exit_code == 2 and "--plot" in res.output and "pass --force" in res.output
    res = CliRunner().invoke(app, ["demo-chain", "--plot", str(tmp_path / "new.png"), "--dataset", str(keep)])
    assert res.exit_code == 2 and "--dataset" in res.output and "not empty" in res.output
    assert plot.read_bytes() == before and not (tmp_path / "new.png").exists()


def test_demo_chain_prints_the_table(app, tmp_path):
    res = CliRunner().invoke(app, ["demo-chain", "--plot", str(tmp_path / "c.svg"), "--sampled-depth-mm", "60"])
    assert res.exit_code == 0, res.output
    text = res.output
    for head in ("depth (mm)", "truth (mm)", "tracked (mm)", "predicted (mm)", "error (mm)"):
        assert head in text
    assert "60 *" in text and "runtime:" in text and "figure written to" in text
    assert (tmp_path / "c.svg").read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize(
    "args, text",
    [
        (["--sampled-depth-mm", "0"], "--sampled-depth-mm must be in (0, 140] mm"),
        (["--sampled-depth-mm", "nan"], "--sampled-depth-mm must be a finite number of mm (got nan)"),
        (["--plot", "x.txt"], "--plot must end in .png, .svg or .pdf"),
        (["--seed", "-3"], "--seed must be >= 0"),
        (["--preset", "jelly"], "jelly"),
    ],
)
def test_demo_chain_bad_input(app, tmp_path, args, text):
    res = CliRunner().invoke(app, ["demo-chain", "--plot", str(tmp_path / "p.png")] + args)
    assert res.exit_code == 2, res.output
    assert text in res.output, res.output
    assert not (tmp_path / "p.png").exists()


def test_demo_chain_is_registered_on_the_main_command(capsys, tmp_path):
    """Through needlebend.cli.main: registered, and a bad flag is one line 'error: …' with exit code 2."""
    from needlebend.cli import cli, main

    assert "demo-chain" in cli.commands and "demo" in cli.commands
    with pytest.raises(SystemExit) as exc:
        main(["demo-chain", "--sampled-depth-mm", "500", "--plot", str(tmp_path / "p.png")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --sampled-depth-mm must be in (0, 140] mm, the final depth (got 500)"]


# ---------------------------------------------------------------------- the same dataset, however it is run
def test_workers_give_the_same_dataset(tmp_path):
    """Two processes (the images of each insertion as a job with its own child generator) or one: the same files."""
    m = ImageMeasurement.for_preset(PRESETS["gelatin"], us_step=4e-3, camera_step=8e-3)
    one = simulate_experiment("gelatin", 3, tmp_path / "one", seed=3, measure=m)
    done = []
    two = simulate_experiment("gelatin", 3, tmp_path / "two", seed=3, measure=m, workers=2,
                              progress=lambda k, n: done.append((k, n)))
    assert done == [(1, 3), (2, 3), (3, 3)]
    for rel in ("insertions/01.csv", "insertions/02.csv", "insertions/03.csv", "axial/03.csv", "truth/02.npz"):
        assert (one / rel).read_bytes() == (two / rel).read_bytes(), rel
    for ins in ("01", "02", "03"):
        for col in ("us_image", "probe_image", "camera_image"):
            a, b = (read_sequence(r / "images" / ins / f"{col}.mha") for r in (one, two))
            np.testing.assert_array_equal(a.frames, b.frames)
    tips = dataset.load(two).insertions[2].tip_deflection
    assert np.isfinite(tips).sum() > 10  # measured frames, not empty cells


@pytest.mark.parametrize("workers", [0, 65, 1.5, True])
def test_workers_must_be_an_integer_in_range(tmp_path, workers):
    with pytest.raises(ValueError, match=r"workers must be an integer in \[1, 64\]"):
        simulate_experiment("gelatin", 1, tmp_path / "e", workers=workers)
    assert not (tmp_path / "e").exists()


def test_prepare_draws_like_the_measurement_and_defers_the_images(tmp_path):
    """prepare() advances the experiment's generator as a call does; the job writes and measures the same columns."""
    from needlebend.experiments.presets import nominal_tissue
    from needlebend.experiments.simulator import simulate_insertion
    from needlebend.experiments.tip_measurement import MeasurementContext

    p = PRESETS["biological"]
    ins = simulate_insertion(p.needle, nominal_tissue(p), p.depths[::10])
    m = ImageMeasurement.for_preset(p, us_step=10e-3)
    ra, rb = np.random.default_rng(4), np.random.default_rng(4)
    ctx = {k: MeasurementContext("01", tmp_path / k / "images" / "01", tmp_path / k, 0.04) for k in "ab"}
    cols = m(ins, ra, ctx["a"])
    job = m.prepare(ins, rb, ctx["b"])
    assert ra.random() == rb.random()  # the experiment's stream is where the call left it
    assert not (tmp_path / "b").exists()  # nothing rendered yet
    import pickle

    later = pickle.loads(pickle.dumps(job))()  # as a worker process runs it
    assert later.keys() == cols.keys()
    for k in ("tip_deflection_mm", "probe_deflection_mm"):
        np.testing.assert_array_equal(later[k], cols[k])
    assert np.isfinite(cols["tip_deflection_mm"]).sum() >= 10


def test_camera_frames_are_their_own_scan_region():
    """The scan region found in a camera frame is the frame: passed on as the ROI, segment gives the same tip."""
    from needlebend.experiments.image_measurement import _whole_frame
    from needlebend.imaging.longitudinal import SegmentSettings, segment
    from needlebend.imaging.synthetic import LongitudinalScene, longitudinal_image

    cv = CameraView()
    scene = LongitudinalScene(shape_px=cv.shape_px, pixel_spacing_m=cv.pixel_spacing, polarity="dark", entry_px=cv.entry_px,
                              curvature_per_m=1.5, inserted_length_m=0.09, noise=cv.noise)
    img, truth = longitudinal_image(scene, 3)
    roi = _whole_frame(img)
    assert roi == (0, 0, img.shape[1], img.shape[0])
    kw = dict(entry_px=cv.entry_px, inserted_length_m=0.09, polarity="dark", settings=SegmentSettings())
    auto = segment(img, cv.pixel_spacing, **kw)
    given = segment(img, cv.pixel_spacing, roi=roi, scan_region="none", **kw)
    np.testing.assert_array_equal(auto.tip_px, given.tip_px)
    assert np.hypot(*(auto.tip_px - truth.tip_px)) < 1.0
    framed = np.zeros((img.shape[0] + 40, img.shape[1] + 40), dtype=np.uint8)  # a dark margin: a scan region inside
    framed[20:-20, 20:-20] = img
    assert _whole_frame(framed) is None


def test_camera_sequence_is_told_to_the_kernel_tally(tmp_path, monkeypatch):
    """An insertion's camera frames are announced to segment's compiled-kernel tally before the first frame.

    Counted frame by frame only, a worker process of a 10-insertion run (5 insertions) never reached the
    threshold (~1 s of numpy work); announced, two insertions at the default steps pass it, one does not.
    """
    from needlebend.experiments.image_measurement import CAMERA_SEGMENT_S
    from needlebend.experiments.presets import nominal_tissue
    from needlebend.experiments.simulator import simulate_insertion
    from needlebend.experiments.tip_measurement import MeasurementContext
    from needlebend.imaging import segment_kernel

    told = []
    monkeypatch.setattr(segment_kernel, "compiled", lambda n, s: told.append((n, s)) or False)
    p = PRESETS["gelatin"]
    ins = simulate_insertion(p.needle, nominal_tissue(p), p.depths[::10])
    m = ImageMeasurement.for_preset(p, camera_step=10e-3, follow=False)
    cols = m(ins, np.random.default_rng(1), MeasurementContext("01", tmp_path / "images" / "01", tmp_path, None))
    frames = sum(ref is not None for ref in cols["camera_image"])
    assert frames >= 5 and told[0] == (frames, CAMERA_SEGMENT_S)
    per_insertion = round(p.final_depth / ImageMeasurement().camera_step) * CAMERA_SEGMENT_S
    assert per_insertion < 1.0 <= 2 * per_insertion
