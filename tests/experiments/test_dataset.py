"""Dataset format: schema, validator (every class of malformed dataset), reader, writer, lab example."""

from __future__ import annotations

import json
import runpy
import shutil
from pathlib import Path

import numpy as np
import pytest

from needlebend.experiments import dataset

DOCS_EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "convert_lab_csv.py"

META = {
    "name": "test experiment",
    "needle": {"length_mm": 200.0, "outer_radius_mm": 0.635, "inner_radius_mm": 0.5, "youngs_modulus_gpa": 200.0,
               "bevel_angle_deg": 20.0},
    "tissue": {"name": "gelatin", "layers": [{"name": "gelatin", "start_mm": 0.0}], "tip_load_n": 3.0},
    "final_depth_mm": 140.0,
    "sensor": {"offset_mm": 5.0},
    "measurement": {"source": "camera", "pixel_spacing_mm": 0.2},
    "probe": {"mode": "fixed", "plane_depth_mm": 40.0, "pixel_spacing_mm": [0.1, 0.1]},
    "thin_sample": {"thickness_mm": 20.0},
}


def _table(ins_id="01", n=15):
    d = np.linspace(0.0, 140.0, n)
    return dataset.InsertionTable(
        ins_id,
        {"depth_mm": d, "tip_deflection_mm": 2e-4 * d**2, "true_tip_deflection_mm": 2e-4 * d**2,
         "force_y_n": 0.01 * d / 140, "moment_x_nm": 1e-3 * d / 140, "axial_force_n": 1 + d / 100,
         "probe_deflection_mm": np.where(d >= 40, 0.3, np.nan)},
        axial={"depth_mm": np.linspace(-3, 40, 60), "axial_force_n": np.linspace(0, 1, 60)},
        truth={"depth_mm": d, "axial_mm": np.zeros((n, 3)), "lateral_mm": np.zeros((n, 3))},
    )


@pytest.fixture
def good(tmp_path):
    return dataset.write(tmp_path / "exp", META, [_table("01"), _table("02")])


def _meta(root):
    return json.loads((root / "metadata.json").read_text())


def _set_meta(root, meta):
    (root / "metadata.json").write_text(json.dumps(meta))


def _one(root):
    probs = dataset.validate(root)
    assert len(probs) >= 1, "expected a problem"
    return probs[0]


def _edit_table(root, rel, fn):
    path = root / rel
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


# ---------------------------------------------------------------------- the good case
def test_written_dataset_validates_and_loads_in_si(good):
    assert dataset.validate(good) == []
    d = dataset.load(good)
    assert d.name == "test experiment" and len(d.insertions) == 2
    ins = d.insertions[0]
    assert ins.depth[-1] == pytest.approx(0.140)
    assert ins.tip_deflection[-1] == pytest.approx(2e-4 * 140**2 * 1e-3)
    assert np.isnan(ins.probe_deflection[0]) and ins.probe_deflection[-1] == pytest.approx(0.3e-3)
    assert ins.force_y is not None and ins.axial is not None and ins.truth_path.is_file()
    assert d.needle.flexural_rigidity == pytest.approx(200e9 * np.pi * (0.635e-3**4 - 0.5e-3**4) / 4)
    assert d.sensor_offset == pytest.approx(5e-3)
    assert d.probe_plane_depth == pytest.approx(0.04)
    assert d.bevel_angle == pytest.approx(np.radians(20))
    assert d.final_depth == pytest.approx(0.14)
    assert ins.rows[0] == 2  # spreadsheet rows: the header is row 1
    meta = _meta(good)
    assert meta["format"] == "needlebend-experiment" and meta["units"]["length"] == "mm"


def test_schema_is_shipped_and_valid():
    import jsonschema

    s = dataset.schema()
    jsonschema.Draft202012Validator.check_schema(s)
    assert s["properties"]["format_version"]["const"] == 1


def test_write_never_overwrites_without_force(good):
    with pytest.raises(FileExistsError, match="not empty"):
        dataset.write(good, META, [_table("01")])
    dataset.write(good, META, [_table("01")], force=True)
    assert len(dataset.load(good).insertions) == 1


# ---------------------------------------------------------------------- folder and metadata
def test_missing_folder_file_instead_of_folder_and_missing_metadata(tmp_path):
    p = _one(tmp_path / "nope")
    assert "does not exist" in p.message
    f = tmp_path / "file.txt"
    f.write_text("x")
    assert "must be a folder" in _one(f).message
    (tmp_path / "empty").mkdir()
    p = _one(tmp_path / "empty")
    assert p.file == "metadata.json" and "missing" in p.message


def test_invalid_json_names_line_and_column(good):
    (good / "metadata.json").write_text('{"name": "x",\n  "needle": }')
    p = _one(good)
    assert p.file == "metadata.json" and "not valid JSON" in p.message and "line 2" in p.message


@pytest.mark.parametrize(
    "edit, field, text",
    [
        (lambda m: m["needle"].pop("length_mm"), "needle.length_mm", "is required"),
        (lambda m: m["needle"].__setitem__("length_mm", -5), "needle.length_mm", "must be > 0 (got -5)"),
        (lambda m: m["needle"].__setitem__("length_mm", "200"), "needle.length_mm", "must be of type number"),
        (lambda m: m["needle"].__setitem__("colour", "red"), "needle", "unknown fields"),
        (lambda m: m["measurement"].__setitem__("source", "laser"), "measurement.source", "must be one of"),
        (lambda m: m["probe"].pop("plane_depth_mm"), "probe.plane_depth_mm", "is required"),
        (lambda m: m.__setitem__("format_version", 2), "format_version", "must be one of [1]"),
        (lambda m: m["insertions"][0].__setitem__("table", "insertions/01.txt"), "insertions[0].table", "must match"),
        (lambda m: m["probe"].__setitem__("pixel_spacing_mm", [0.1]), "probe.pixel_spacing_mm", "at least 2 items"),
        (lambda m: m.pop("insertions"), "insertions", "is required"),
    ],
)
def test_schema_violations_name_the_field(good, edit, field, text):
    meta = _meta(good)
    edit(meta)
    _set_meta(good, meta)
    p = _one(good)
    assert p.file == "metadata.json"
    assert p.column == field
    assert text in p.message
    assert str(p).startswith(f"metadata.json, field {field}: ")


@pytest.mark.parametrize(
    "edit, field, text",
    [
        (lambda m: m["needle"].__setitem__("inner_radius_mm", 0.7), "needle.inner_radius_mm", "must be < needle.outer_radius_mm"),
        (lambda m: m["tissue"].__setitem__("layers", [{"name": "a", "start_mm": 0}, {"name": "b", "start_mm": 0}]),
         "tissue.layers[1].start_mm", "must be >"),
        (lambda m: m["tissue"].__setitem__("layers", [{"name": "a", "start_mm": 5}]), "tissue.layers[0].start_mm", "must be 0"),
        (lambda m: m["insertions"][1].__setitem__("id", "01"), "insertions[1].id", "ids must be unique"),
        (lambda m: m["insertions"][0].__setitem__("table", "../elsewhere.csv"), "insertions[0].table", "inside the dataset folder"),
        (lambda m: m.pop("thin_sample"), "thin_sample", "is required when an insertion has an axial_force_table"),
        (lambda m: m["probe"].__setitem__("plane_depth_mm", 300), "probe.plane_depth_mm", "must be <= needle.length_mm"),
        (lambda m: m.__setitem__("final_depth_mm", 250), "final_depth_mm", "must be <= needle.length_mm"),
    ],
)
def test_cross_field_checks(good, edit, field, text):
    meta = _meta(good)
    edit(meta)
    _set_meta(good, meta)
    p = _one(good)
    assert (p.file, p.column) == ("metadata.json", field)
    assert text in p.message


# ---------------------------------------------------------------------- tables
def test_listed_table_missing(good):
    (good / "insertions" / "02.csv").unlink()
    p = _one(good)
    assert p.file == "insertions/02.csv" and "does not exist" in p.message


@pytest.mark.parametrize(
    "fn, row, column, text",
    [
        (lambda L: [L[0].replace("tip_deflection_mm", "tip_mm")] + L[1:], 1, "tip_deflection_mm", "is missing"),
        (lambda L: [L[0].replace("force_y_n", "depth_mm")] + L[1:], 1, "depth_mm", "more than once"),
        (lambda L: L[:3] + [L[3] + ",7"] + L[4:], 4, None, "has 8 fields, the header 7"),
        (lambda L: L[:5] + [L[5].replace(L[5].split(",")[1], "abc", 1)] + L[6:], 6, "tip_deflection_mm", "must be a number (got 'abc')"),
        (lambda L: L[:5] + [L[5].replace(L[5].split(",")[1], "nan", 1)] + L[6:], 6, "tip_deflection_mm", "leave the cell empty"),
        (lambda L: L[:2] + [","+ ",".join(L[2].split(",")[1:])] + L[3:], 3, "depth_mm", "must not be empty"),
        (lambda L: L[:4] + [L[2]] + L[5:], 5, "depth_mm", "must increase strictly"),
        (lambda L: L[:2] + ["-500" + L[2][L[2].index(","):]] + L[3:], 3, "depth_mm", "within the needle length"),
        (lambda L: L[:7] + [L[7].split(",")[0] + ",150" + L[7][L[7].index(",", L[7].index(",") + 1):]] + L[8:], 8,
         "tip_deflection_mm", "is the column in mm?"),
        (lambda L: [L[0]], 1, None, "no data rows"),
        (lambda L: ["# only a comment"], None, None, "no header line"),
    ],
)
def test_table_problems_name_file_row_and_column(good, fn, row, column, text):
    _edit_table(good, "insertions/01.csv", fn)
    p = _one(good)
    assert p.file == "insertions/01.csv"
    assert p.row == row
    assert p.column == column
    assert text in p.message


def test_implausible_force_and_moment_units(good):
    def fn(lines):
        head = lines[0].split(",")
        i = head.index("moment_x_nm")
        f = lines[3].split(",")
        f[i] = "1500"
        return lines[:3] + [",".join(f)] + lines[4:]

    _edit_table(good, "insertions/01.csv", fn)
    p = _one(good)
    assert (p.row, p.column) == (4, "moment_x_nm") and "N·m" in p.message


def test_time_column_must_increase(tmp_path):
    t = _table()
    cols = dict(t.columns)
    cols["time_s"] = np.r_[np.arange(10.0), np.arange(5.0)]
    root = tmp_path / "e"
    with pytest.raises(dataset.DatasetError) as exc:
        dataset.write(root, META, [dataset.InsertionTable("01", cols)])
    p = exc.value.problems[0]
    assert (p.column, p.row) == ("time_s", 12)
    assert "increase strictly" in str(exc.value)


def test_empty_measurements_and_probe_without_fixed_probe(tmp_path):
    t = _table()
    cols = dict(t.columns)
    cols["tip_deflection_mm"] = np.full(15, np.nan)
    with pytest.raises(dataset.DatasetError, match="no measured value in any row"):
        dataset.write(tmp_path / "a", META, [dataset.InsertionTable("01", cols)])
    meta = dict(META, probe={"mode": "follow"})
    with pytest.raises(dataset.DatasetError, match='needs probe.mode "fixed"'):
        dataset.write(tmp_path / "b", meta, [_table()])


def test_image_paths_must_exist_inside_the_folder(tmp_path):
    t = _table(n=3)
    cols = dict(t.columns)
    for k in list(cols):
        cols[k] = np.asarray(cols[k])[:3]
    cols["us_image"] = ["images/01/f0.png", None, "images/01/f2.png"]
    root = tmp_path / "e"
    (root / "images" / "01").mkdir(parents=True)
    _png(root / "images" / "01" / "f0.png")
    with pytest.raises(dataset.DatasetError) as exc:
        dataset.write(root, META, [dataset.InsertionTable("01", cols)], force=True)
    p = exc.value.problems[0]
    assert (p.row, p.column) == (4, "us_image") and "does not exist" in p.message
    (root / "images" / "01" / "f2.png").write_bytes(b"\x89PNG")  # a truncated PNG: found, not readable
    p = _one(root)
    assert (p.row, p.column) == (4, "us_image") and "cannot be read (images/01/f2.png)" in p.message, p.message
    _png(root / "images" / "01" / "f2.png")
    d = dataset.load(root)
    assert d.insertions[0].images["us_image"][1] is None
    assert d.insertions[0].images["us_image"][2] == root / "images/01/f2.png"


def _png(path):
    import imageio.v3 as iio

    iio.imwrite(path, np.zeros((8, 10), dtype=np.uint8), extension=".png")


def _sequence_dataset(root, cells, n_frames=3, meta=None):
    """A three-row dataset whose us_image column names frames of one PLUS metafile with ``n_frames`` frames."""
    from needlebend.imaging.io import ImageSequence, write_plus_metafile

    (root / "images" / "01").mkdir(parents=True, exist_ok=True)
    write_plus_metafile(root / "images" / "01" / "us_image.mha",
                        ImageSequence.make(np.zeros((n_frames, 20, 24), dtype=np.uint8), spacing_m=(1e-4, 1e-4)), overwrite=True)
    t = _table(n=3)
    cols = {k: np.asarray(v)[:3] for k, v in t.columns.items()}
    cols["us_image"] = cells
    return dataset.write(root, meta or META, [dataset.InsertionTable("01", cols)], force=True)


def test_frame_references_into_a_sequence(tmp_path):
    """PATH#FRAME cells: loaded as the file and the frame; image_sequence gives the frames back by row."""
    root = _sequence_dataset(tmp_path / "e", ["images/01/us_image.mha#0", None, "images/01/us_image.mha#2"])
    ins = dataset.load(root).insertions[0]
    assert ins.images["us_image"] == [root / "images/01/us_image.mha", None, root / "images/01/us_image.mha"]
    assert ins.image_frames["us_image"] == [0, None, 2]
    seq, rows, frames = dataset.image_sequence(ins, "us_image")
    assert seq.n_frames == 3 and rows.tolist() == [0, 2] and frames.tolist() == [0, 2]
    with pytest.raises(ValueError, match="column camera_image is missing"):
        dataset.image_sequence(ins, "camera_image")


@pytest.mark.parametrize(
    "cell, text",
    [
        ("images/01/us_image.mha#3", "names frame 3 of images/01/us_image.mha, which has 3 frames (0 to 2)"),
        ("images/01/us_image.mha#x", "must be PATH or PATH#FRAME with FRAME an integer >= 0"),
        ("#2", "must be PATH or PATH#FRAME"),
        ("images/01/other.mha#0", "names an image that does not exist (images/01/other.mha)"),
        ("../us_image.mha#0", "must be a relative path inside the dataset folder"),
    ],
)
def test_bad_frame_references_name_row_and_column(tmp_path, cell, text):
    with pytest.raises(dataset.DatasetError) as exc:
        _sequence_dataset(tmp_path / "e", ["images/01/us_image.mha#0", cell, None])
    p = exc.value.problems[0]
    assert (p.file, p.row, p.column) == ("insertions/01.csv", 3, "us_image")
    assert text in p.message, p.message


_IMAGES = {"us_image": {"kind": "transverse", "probe": "follow", "pixel_spacing_mm": [0.1, 0.1], "axis_mm": [0.0, 0.0],
                        "deflection_column": "tip_deflection_mm", "frame_step_mm": 1.0}}


@pytest.mark.parametrize(
    "edit, field, text",
    [
        (lambda im: im["us_image"].__setitem__("kind", "oblique"), "images.us_image.kind", "must be one of"),
        (lambda im: im["us_image"].pop("pixel_spacing_mm"), "images.us_image.pixel_spacing_mm", "is required"),
        (lambda im: im["us_image"].__setitem__("probe", "fixed"), "images.us_image.plane_depth_mm", "is required"),
        (lambda im: im["us_image"].__setitem__("colour", "grey"), "images.us_image", "unknown fields"),
        (lambda im: im["us_image"].__setitem__("deflection_column", "tip"), "images.us_image.deflection_column", "must match"),
        (lambda im: im.__setitem__("us_frames", dict(im["us_image"])), "images", "must match"),
        (lambda im: im["us_image"].update(probe="fixed", plane_depth_mm=250.0), "images.us_image.plane_depth_mm", "<= needle.length_mm"),
    ],
)
def test_images_block_violations_name_the_field(tmp_path, edit, field, text):
    root = _sequence_dataset(tmp_path / "e", ["images/01/us_image.mha#0", None, None], meta=dict(META, images=_IMAGES))
    assert dataset.validate(root) == []
    meta = _meta(root)
    edit(meta["images"])
    _set_meta(root, meta)
    p = _one(root)
    assert (p.file, p.column) == ("metadata.json", field), str(p)
    assert text in p.message, p.message


def test_bad_axial_table_and_truth(good):
    _edit_table(good, "axial/01.csv", lambda L: L[:4] + [L[4].split(",")[0] + ",x"] + L[5:])
    p = _one(good)
    assert p.file == "axial/01.csv" and p.row == 5 and p.column == "axial_force_n"
    shutil.copy(good / "axial" / "02.csv", good / "axial" / "01.csv")
    (good / "truth" / "02.npz").write_bytes(b"not a zip")
    p = _one(good)
    assert p.file == "truth/02.npz" and "not a readable .npz" in p.message


def test_every_problem_is_reported_and_load_raises(good):
    _edit_table(good, "insertions/01.csv", lambda L: L[:5] + [L[5].replace(L[5].split(",")[1], "abc", 1)] + L[6:])
    (good / "insertions" / "02.csv").unlink()
    probs = dataset.validate(good)
    assert {p.file for p in probs} == {"insertions/01.csv", "insertions/02.csv"}
    with pytest.raises(dataset.DatasetError) as exc:
        dataset.load(good)
    assert "\n" not in str(exc.value) and "and 1 more problems" in str(exc.value)
    assert len(exc.value.problems) == 2


def test_comment_lines_and_extra_columns_are_accepted(good):
    _edit_table(good, "insertions/02.csv", lambda L: ["# exported by the lab", L[0] + ",operator"] + [x + ",A" for x in L[1:]])
    assert dataset.validate(good) == []
    assert dataset.load(good).insertions[1].rows[0] == 3


# ---------------------------------------------------------------------- the documented lab example
def test_lab_csv_conversion_example(tmp_path):
    lab = tmp_path / "lab"
    lab.mkdir()
    for k in (1, 2):
        rows = ["Depth (mm),Tip (mm),Fy (N),Mx (N*mm)"]
        for d in range(0, 141, 5):
            rows.append(f"{d},{0.0002 * d * d * k:.4f},{0.001 * d:.4f},{0.01 * d:.4f}")
        rows.insert(5, rows[4])  # a frame logged twice at one depth
        rows.append("140,NA,0.1,1.0")
        (lab / f"insertion_{k}.csv").write_text("\n".join(rows) + "\n")
    mod = runpy.run_path(str(DOCS_EXAMPLE))
    out = mod["convert"](lab, tmp_path / "exp")
    d = dataset.load(out)
    assert [i.id for i in d.insertions] == ["1", "2"]
    ins = d.insertions[1]
    assert ins.depth.size == 29
    assert ins.moment_x[-1] == pytest.approx(1.4e-3 / 1.0 * 0 + (1.4 + 1.0) / 2 * 1e-3)
    assert ins.tip_deflection[-1] == pytest.approx(0.0002 * 140**2 * 2 * 1e-3, rel=1e-3)
    assert d.sensor_offset == pytest.approx(0.012)


# ---------------------------------------------------------------------- files that look valid and are not
def test_truncated_frame_file_is_a_problem(tmp_path):
    """A PLUS metafile cut short: every frame reference to it parses, the pixel block does not (issue 12 item 21)."""
    root = _sequence_dataset(tmp_path / "e", ["images/01/us_image.mha#0", None, "images/01/us_image.mha#2"])
    f = root / "images" / "01" / "us_image.mha"
    f.write_bytes(f.read_bytes()[:-100])
    probs = dataset.validate(root)
    assert len(probs) == 1, probs  # said once per file, at its first reference
    p = probs[0]
    assert (p.file, p.row, p.column) == ("insertions/01.csv", 2, "us_image")
    assert "cannot be read (images/01/us_image.mha)" in p.message and str(root) not in p.message, p.message
    with pytest.raises(dataset.DatasetError, match="cannot be read"):
        dataset.load(root)


def test_element_data_file_outside_the_dataset_is_a_problem(tmp_path):
    """An .mhd header inside the dataset whose ElementDataFile climbs out of it (issue 12 item 21)."""
    root = _sequence_dataset(tmp_path / "e", ["images/01/us_image.mha#0", None, None])
    pixels = np.zeros((3, 20, 24), dtype=np.uint8)
    (tmp_path / "outside.raw").write_bytes(pixels.tobytes())
    header = ("ObjectType = Image\nNDims = 3\nDimSize = 24 20 3\nElementSpacing = 0.1 0.1 1\n"
              "ElementType = MET_UCHAR\nElementDataFile = ../../../outside.raw\n")
    (root / "images" / "01" / "us_image.mhd").write_text(header)
    _edit_table(root, "insertions/01.csv", lambda lines: [lines[0]] + [ln.replace("us_image.mha", "us_image.mhd") for ln in lines[1:]])
    p = _one(root)
    assert (p.column, p.row) == ("us_image", 2) and "cannot be read (images/01/us_image.mhd)" in p.message, p.message


def test_deeply_nested_metadata_is_one_problem(good):
    """JSON nested 100 000 levels deep: one problem, no RecursionError (issue 12 item 19)."""
    (good / "metadata.json").write_text("[" * 100_000 + "]" * 100_000)
    probs = dataset.validate(good)
    assert len(probs) == 1 and probs[0].file == "metadata.json" and "nested too deeply" in probs[0].message
    # 5 000 levels: parses (json's C parser), but a recursive schema validator would overflow
    (good / "metadata.json").write_text('{"a": ' * 5000 + "null" + "}" * 5000)
    probs = dataset.validate(good)
    assert len(probs) >= 1 and all(p.file == "metadata.json" for p in probs)
