"""``track-us --csv``, ``segment --csv``, ``identify --from / --shape``: round trips and every bad-input class.

Run through the real entry point (:func:`needlebend.cli.app.main`): exit code
and the one ``error: ...`` line on stderr are what a user sees.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from needlebend import LumpedModel
from needlebend.cli.app import main
from needlebend.imaging.io import ImageSequence, write_plus_metafile
from needlebend.imaging.synthetic import LongitudinalScene, TransverseScene, longitudinal_image, transverse_sequence
from needlebend.model.needle import PAPER_NEEDLE

NEEDLE = PAPER_NEEDLE
MODEL = LumpedModel(NEEDLE)
Q, K0, K1 = 2.0, 800.0, 1.5
NEEDLE_ARGS = ["--gauge", "18", "--r-in-mm", "0.5"]  # the paper's 18 G needle, r_in 0.5 mm


def run(capsys, *args):
    """(exit code, stdout, stderr) of ``needlebend ARGS``."""
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def one_error(capsys, *args) -> str:
    code, out, err = run(capsys, *args)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def insertion(tmp_path_factory):
    """A PLUS metafile of an insertion simulated by the lumped model (the probe follows the tip), and its truth."""
    folder = tmp_path_factory.mktemp("plus")
    depths = np.linspace(0.0, 0.12, 25)
    tip = MODEL.tip_deflection(depths, Q, K0, K1)
    h = 0.1e-3
    frames = transverse_sequence(TransverseScene(shape_px=(160, 220), pixel_spacing_m=h),
                                 np.column_stack([6e-3 + tip, np.full(25, 6e-3)]), 0).frames
    rot = Rotation.random(random_state=np.random.default_rng(5)).as_matrix()
    poses = np.tile(np.eye(4), (25, 1, 1))
    poses[:, :3, :3] = rot
    poses[:, :3, 3] = np.array([50.0, -20.0, 300.0]) + np.outer(depths * 1e3, rot[:, 2])
    path = write_plus_metafile(folder / "insertion.mha", ImageSequence.make(
        frames, spacing_m=(h, h), timestamps_s=np.arange(25) * 0.1,
        transforms_mm={"NeedleToReference": poses, "ProbeToReference": poses}))
    return path, depths, tip


def test_track_us_csv_then_identify_from(capsys, insertion, tmp_path):
    path, depths, tip = insertion
    out_csv = tmp_path / "tracked.csv"
    code, out, err = run(capsys, "track-us", path, "--csv", out_csv)
    assert code == 0, err
    assert "depth from NeedleToReference" in out
    rows = list(csv.DictReader(out_csv.open()))
    assert list(rows[0])[:5] == ["frame", "time_s", "depth_mm", "deflection_mm", "confidence"]
    got = np.array([float(r["depth_mm"]) for r in rows])
    assert np.max(np.abs(got - depths * 1e3)) < 0.1  # mm: depth within 0.1 mm of the truth
    # JSON carries the same depth and deflection
    code, out, _ = run(capsys, "track-us", path, "--json")
    frames = json.loads(out)["frames"]
    assert frames[10]["depth_mm"] == pytest.approx(depths[10] * 1e3, abs=0.1)
    assert frames[10]["deflection_mm"] == pytest.approx(tip[10] * 1e3, abs=0.15)
    # all frames: Q and k0 fitted (k1 given)
    code, out, err = run(capsys, "identify", *NEEDLE_ARGS, "--from", out_csv, "--k1", K1, "--deflection-sd-mm", 0.05,
                         "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["method"] == "observations" and obj["tip_load_fitted"]
    assert obj["tip_load_n"] == pytest.approx(Q, rel=0.10)
    assert obj["interval_low_mm"][-1] <= obj["tip_deflection_mm"][-1] <= obj["interval_high_mm"][-1]
    # the papers' one frame: Q must be given, and then k0 follows
    err = one_error(capsys, "identify", *NEEDLE_ARGS, "--from", out_csv, "--use-depth-mm", 60, "--k1", K1)
    assert "fitting the tip load needs observations at two or more depths" in err
    code, out, err = run(capsys, "identify", *NEEDLE_ARGS, "--from", out_csv, "--use-depth-mm", 60, "--k1", K1,
                         "--tip-load-n", Q, "--json")
    assert code == 0, err
    assert json.loads(out)["k0"] == pytest.approx(K0, rel=0.15)


def test_track_us_bad_transform_and_backward_depths(capsys, insertion, tmp_path):
    path, depths, _ = insertion
    err = one_error(capsys, "track-us", path, "--depth-transform", "StylusTipToReference")
    assert err == ("error: --depth-transform 'StylusTipToReference' is not in the file; the file has: "
                   "NeedleToReference, ProbeToReference")
    back = tmp_path / "back.csv"
    back.write_text("frame,depth_mm,deflection_mm\n0,10,0.1\n1,30,0.5\n2,20,0.3\n")
    err = one_error(capsys, "identify", *NEEDLE_ARGS, "--from", back, "--k1", K1)
    assert err.startswith("error: depths go backwards: frame 1 at 30.000 mm, frame 2 at 20.000 mm")


def _shape_rows(depths=(0.08, 0.12), n=20):
    rows = []
    for d in depths:
        sh = MODEL.shape(d, Q, K0, K1)
        a = np.linspace(0.0, d - 1e-3, n)
        v = np.interp(a + NEEDLE.length - d, sh.axial, sh.lateral)
        rows += [(d, ai, vi) for ai, vi in zip(a, v)]
    return rows


def _write(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(f"{c:.6f}" for c in r) + "\n" for r in rows))
    return path


def test_identify_shape_2d_and_3d(capsys, tmp_path):
    rows = _shape_rows()
    p2 = _write(tmp_path / "s2.csv", ["depth_mm", "axial_mm", "lateral_mm"], [(d * 1e3, a * 1e3, v * 1e3) for d, a, v in rows])
    code, out, err = run(capsys, "identify", *NEEDLE_ARGS, "--shape", p2, "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["tip_load_n"] == pytest.approx(Q, rel=1e-3) and obj["k1"] == pytest.approx(K1, abs=1e-3)
    rot = Rotation.random(random_state=np.random.default_rng(8)).as_matrix()
    entry = np.array([10.0, 20.0, -5.0])
    pts = [(d * 1e3, *(entry + rot[:, 0] * a * 1e3 + rot[:, 1] * v * 1e3)) for d, a, v in rows]
    p3 = _write(tmp_path / "s3.csv", ["depth_mm", "x_mm", "y_mm", "z_mm"], pts)
    axis = ["--axis-entry-mm", ",".join(f"{v:.9f}" for v in entry), "--axis-direction", ",".join(f"{v:.12f}" for v in rot[:, 0])]
    code, out, err = run(capsys, "identify", *NEEDLE_ARGS, "--shape", p3, *axis, "--json")
    assert code == 0, err
    assert json.loads(out)["tip_load_n"] == pytest.approx(Q, rel=1e-3)
    ref = _write(tmp_path / "ref.csv", ["x_mm", "y_mm", "z_mm"], [tuple(entry + rot[:, 0] * s) for s in (0, 20, 40, 60)])
    code, out, err = run(capsys, "identify", *NEEDLE_ARGS, "--shape", p3, "--reference-shape", ref)
    assert code == 0, err
    assert "tip load Q (N)" in out and "(fitted)" in out and "out of the bending plane" in out
    err = one_error(capsys, "identify", *NEEDLE_ARGS, "--shape", p3)
    assert "the reference axis is needed" in err
    # non-planar: bend half the points out of the plane by 2 mm
    bent = [(r[0], *(np.array(r[1:]) + (2.0 * rot[:, 2] if i % 2 else 0))) for i, r in enumerate(pts)]
    p4 = _write(tmp_path / "s4.csv", ["depth_mm", "x_mm", "y_mm", "z_mm"], bent)
    err = one_error(capsys, "identify", *NEEDLE_ARGS, "--shape", p4, *axis)
    assert "shape 1 is not planar" in err


def test_identify_shape_bad_input(capsys, tmp_path):
    hdr = ["depth_mm", "axial_mm", "lateral_mm"]
    few = _write(tmp_path / "few.csv", hdr, [(50, 10, 0.1), (50, 20, 0.2)])
    assert "at least 3 points" in one_error(capsys, "identify", *NEEDLE_ARGS, "--shape", few)
    nan = tmp_path / "nan.csv"
    nan.write_text("depth_mm,axial_mm,lateral_mm\n50,10,0.1\n50,20,nan\n50,30,0.3\n")
    assert "must be finite" in one_error(capsys, "identify", *NEEDLE_ARGS, "--shape", nan)
    far = _write(tmp_path / "far.csv", hdr, [(50, 10, 0.1), (50, 20, 0.2), (50, 80, 0.3)])
    assert "beyond the needle" in one_error(capsys, "identify", *NEEDLE_ARGS, "--shape", far)
    assert "give the observations by --observe, or by --from" in one_error(capsys, "identify", *NEEDLE_ARGS)
    assert "--plot draws tip observations" in one_error(capsys, "identify", *NEEDLE_ARGS, "--shape", few, "--plot", tmp_path / "p.png")
    missing = tmp_path / "none.csv"
    assert "no such file" in one_error(capsys, "identify", *NEEDLE_ARGS, "--shape", missing)


def test_segment_csv_is_a_shape_file(capsys, tmp_path):
    import imageio.v3 as iio

    h = 0.2e-3
    sc = LongitudinalScene(shape_px=(300, 400), pixel_spacing_m=h, entry_px=(40.0, 120.0), heading_deg=0.0,
                           curvature_per_m=5.0, inserted_length_m=0.05, noise=0.02)
    img, _ = longitudinal_image(sc, 0)
    image = tmp_path / "needle.png"
    iio.imwrite(image, img)
    shaft = tmp_path / "shaft.csv"
    code, out, err = run(capsys, "segment", image, "--mm-per-px", 0.2, "--entry-px", "40,120", "--inserted-length-mm", 50,
                         "--polarity", "dark", "--csv", shaft, "--depth-mm", 50, "--insertion-direction", "1,0", "--json")
    assert code == 0, err
    obj = json.loads(out)
    exact = (1 - np.cos(5.0 * 0.05)) / 5.0 * 1e3
    assert obj["tip_deflection_mm"] == pytest.approx(exact, abs=0.15) and obj["axis_from"] == "direction"
    rows = list(csv.DictReader(shaft.open()))
    assert list(rows[0]) == ["depth_mm", "axial_mm", "lateral_mm", "x_mm", "y_mm"]
    code, out, err = run(capsys, "identify", *NEEDLE_ARGS, "--shape", shaft, "--k1", K1, "--tip-load-n", 1.0, "--json")
    assert code == 0, err
    assert json.loads(out)["points"] == len(rows)
    err = one_error(capsys, "segment", image, "--mm-per-px", 0.2, "--csv", shaft)
    assert "--csv" in err and "--force" in err
