"""Evaluation protocol: metrics against hand-computed values, exact recovery, a small end-to-end run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from needlebend import LumpedModel, Needle
from needlebend.model import needle as nb_needle
from needlebend.experiments import dataset
from needlebend.experiments.evaluation import EvaluationSettings, evaluate, reference_of
from needlebend.experiments.measurement import measurement_errors
from needlebend.experiments.metrics import errors_of_path, min_depth_below
from needlebend.experiments.simulate import simulate_experiment
from needlebend.experiments.report import REPORT_FILES, write_report

NEEDLE = nb_needle.PAPER_NEEDLE


# ---------------------------------------------------------------------- metrics by hand
def test_errors_of_path_by_hand():
    pred = [0.0, 1.0, 2.0, 4.0]
    ref = [0.0, 1.5, 1.0, 4.5]
    depth = [0.0, 1.0, 2.0, 3.0]
    e = errors_of_path(pred, ref, depth, 3.0, split=1.5)
    assert e.max == pytest.approx(1.0)
    assert e.mean == pytest.approx(2.0 / 3.0)
    assert e.end == pytest.approx(0.5)
    assert e.past_mean == pytest.approx(0.5)
    assert e.future_mean == pytest.approx(0.75)
    # a missing reference frame is left out; frames past the final depth too
    e = errors_of_path(pred + [9.0], [0.0, 1.5, np.nan, 4.5, 0.0], depth + [4.0], 3.0)
    assert (e.max, e.mean, e.end) == pytest.approx((0.5, 0.5, 0.5))
    assert math.isnan(errors_of_path([1.0], [np.nan], [1.0], 2.0).max)
    with pytest.raises(ValueError, match="one shape"):
        errors_of_path([1.0, 2.0], [1.0], [1.0], 1.0)


def test_min_depth_below_by_hand():
    d = [30, 35, 40, 45, 50]
    assert min_depth_below(d, [3, 1.5, 2.5, 1.9, 1.2], 2.0) == 45
    assert min_depth_below(d, [1, 1, 1, 1, 1], 2.0) == 30
    assert math.isnan(min_depth_below(d, [1, 1, 1, 1, 3], 2.0))
    assert min_depth_below(d, [1, np.nan, 1, 1, 1], 2.0) == 40


def test_reference_choice():
    class I:
        id = "x"
        true_tip_deflection = np.array([1.0])
        tip_deflection = np.array([2.0])

    assert reference_of(I, "auto")[1] == "truth"
    assert reference_of(I, "measured")[1] == "measured"
    I.true_tip_deflection = None
    assert reference_of(I, "auto")[1] == "measured"
    with pytest.raises(ValueError, match="true_tip_deflection_mm"):
        reference_of(I, "truth")


# ---------------------------------------------------------------------- exact recovery (no noise, the estimator's own model)
META = {
    "name": "lumped-model data",
    "needle": {"length_mm": 200.0, "outer_radius_mm": 0.635, "inner_radius_mm": 0.5, "youngs_modulus_gpa": 200.0,
               "bevel_angle_deg": 20.0},
    "tissue": {"name": "synthetic", "tip_load_n": 1.5},
    "final_depth_mm": 140.0,
    "measurement": {"source": "simulated"},
}


def _lumped_dataset(root, k0=900.0, k1=1.3, n=3, negative_at=None):
    model = LumpedModel(NEEDLE, 50)
    d = np.arange(0.0, 141.0, 1.0)
    v = model.tip_deflection(d * 1e-3, 1.5, k0, k1) * 1e3
    tables = []
    for i in range(n):
        vi = v.copy()
        if negative_at is not None and i == 1:
            vi[np.flatnonzero(d == negative_at)] = -0.1
        tables.append(dataset.InsertionTable(f"{i + 1}", {"depth_mm": d, "tip_deflection_mm": vi}))
    return dataset.write(root, META, tables)


def test_protocol_recovers_the_estimators_own_paths(tmp_path):
    root = _lumped_dataset(tmp_path / "e")
    st = EvaluationSettings(sweep_start=0.05, sweep_stop=0.14, sweep_step=0.045)
    ev = evaluate(dataset.load(root), st)
    assert ev.reference == "measured" and ev.tip_load == 1.5 and ev.tip_load_source.startswith("metadata")
    # one observation, both parameters free: the fit reproduces the observation exactly
    for row in ev.fig11.insertions:
        j = int(np.argmin(np.abs(row.depth - 0.08)))
        assert row.predicted[j] == pytest.approx(row.reference[j], rel=1e-6)
    # least squares on all frames recovers (k0, k1) and predicts the other insertions exactly
    assert ev.transfer.k1 == pytest.approx(1.3, rel=1e-5)
    assert ev.transfer.k0 == pytest.approx(900.0, rel=1e-4)
    assert ev.transfer.max_error.mean < 1e-8
    comp = {r.method: r for r in ev.comparison}
    assert comp["b"].max.mean < 1e-8 and comp["d"].max.mean < 1e-8  # k1 known / several frames: exact
    assert comp["c"].n == 0 and comp["e"].n == 0  # no fixed probe, no force columns: not run, reported
    assert ev.virtual_sensor == ()
    assert {f.method for f in ev.failures_of("comparison")} == {"c", "e"}


def test_unreachable_observation_is_counted_not_hidden(tmp_path):
    root = _lumped_dataset(tmp_path / "e", negative_at=80.0)
    ev = evaluate(dataset.load(root), EvaluationSettings(sweep_start=0.08, sweep_stop=0.08, observation_window=0.0))
    assert [f.insertion for f in ev.failures_of("fig11")] == ["2"]
    assert "deflection" in ev.failures_of("fig11")[0].reason
    assert ev.fig12.rows[0].n == 2


def test_tip_load_unknown_is_a_clear_error(tmp_path):
    meta = dict(META, tissue={"name": "x"})
    d = np.arange(0.0, 141.0, 10.0)
    root = dataset.write(tmp_path / "e", meta, [dataset.InsertionTable("1", {"depth_mm": d, "tip_deflection_mm": 1e-4 * d**2})])
    with pytest.raises(ValueError, match="tip load is unknown"):
        evaluate(dataset.load(root))
    ev = evaluate(dataset.load(root), EvaluationSettings(tip_load=2.0, sweep_start=0.1, sweep_stop=0.1))
    assert ev.tip_load_source == "given"


# ---------------------------------------------------------------------- end to end on the simulator
@pytest.fixture(scope="module")
def gelatin(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim") / "gelatin"
    simulate_experiment("gelatin", 3, root, seed=3)
    st = EvaluationSettings(sweep_start=0.03, sweep_stop=0.14, sweep_step=0.022)
    return dataset.load(root), evaluate(dataset.load(root), st)


def test_end_to_end_numbers_within_bounds(gelatin):
    ds, ev = gelatin
    assert ev.reference == "truth"
    assert ev.tip_load == pytest.approx(3.136, rel=0.15)  # from three thin-sample trials
    assert "thin-sample" in ev.tip_load_source
    assert not ev.failures
    rows = ev.fig12.rows
    assert [round(r.sampled_depth * 1e3) for r in rows] == [30, 52, 74, 96, 118, 140]
    assert rows[0].max_error.mean > rows[-1].max_error.mean  # a deeper image predicts better
    assert all(r.max_error.mean < 1.5e-3 for r in rows[1:])
    assert ev.fig12.depth_below("max_error", 2e-3) <= 0.052
    for r in ev.fig11.insertions:
        assert r.errors.max < 1.5e-3
        assert r.errors.mean <= r.errors.max
    t2 = ev.table2
    assert t2.k1.n == 3 * 5 and 0.0 <= t2.k1.mean <= 4.0
    assert t2.max_error.mean < 1.5e-3
    assert len(ev.transfer.rows) == 2 and ev.transfer.max_error.mean < 2e-3
    # Lehmann et al. Table I: three models at 60 and 120 mm, |δ̄| the mean true deflection there
    assert [(r.model, round(r.depth * 1e3)) for r in ev.virtual_sensor] == [(1, 60), (2, 60), (3, 60), (1, 120), (2, 120), (3, 120)]
    truth120 = np.mean([np.interp(0.12, i.depth, i.true_tip_deflection) for i in ds.insertions])
    assert ev.virtual_sensor[-1].mean_abs_deflection == pytest.approx(abs(truth120), rel=1e-9)
    assert all(r.mae < 2e-3 for r in ev.virtual_sensor)
    comp = {r.method: r for r in ev.comparison}
    assert set(comp) == set("abcdefg") and all(r.n == 2 for r in comp.values())
    assert all(r.max.mean < 3e-3 for r in comp.values())
    assert sum("future_mean" in r.best for r in comp.values()) == 1


def test_report_is_written_completely_and_not_over_a_folder(gelatin, tmp_path):
    _, ev = gelatin
    out = write_report(ev, tmp_path / "rep", command="needlebend evaluate X --out rep")
    for name in REPORT_FILES:
        assert (out / name).stat().st_size > 0, name
    md = (out / "report.md").read_text()
    assert "Fig. 12" in md and "Table II" in md and "needlebend evaluate X --out rep" in md
    html = (out / "report.html").read_text()
    assert "<table>" in html and "fig12.png" in html
    fig12 = np.genfromtxt(out / "fig12.csv", delimiter=",", names=True)
    assert fig12["max_error_mm"][0] == pytest.approx(ev.fig12.rows[0].max_error.mean * 1e3, rel=1e-5)
    with pytest.raises(FileExistsError, match="not empty"):
        write_report(ev, out)


def test_measured_reference_with_dropouts_keeps_every_table(tmp_path):
    d = np.arange(0.0, 141.0, 1.0)
    model = LumpedModel(NEEDLE, 50)
    v = model.tip_deflection(d * 1e-3, 1.5, 900.0, 1.3) * 1e3
    v[[60, 100, 120]] = np.nan  # frames where the probe saw nothing
    cols = {"depth_mm": d, "tip_deflection_mm": v, "force_y_n": -0.01 * d / 140, "moment_x_nm": -0.002 * d / 140}
    root = dataset.write(tmp_path / "e", META, [dataset.InsertionTable(str(i), cols) for i in (1, 2)])
    ev = evaluate(dataset.load(root), EvaluationSettings(sweep_start=0.06, sweep_stop=0.12, sweep_step=0.06))
    assert ev.reference == "measured"
    assert len(ev.virtual_sensor) == 6 and all(np.isfinite(r.mae) for r in ev.virtual_sensor)
    # the sampled frames at 60 and 120 mm are missing: the nearest measured frame within 2 mm is used
    assert [r.n for r in ev.fig12.rows] == [2, 2]
    assert not ev.failures_of("fig12")


# ---------------------------------------------------------------------- measured against the truth
def test_measurement_errors_by_hand(tmp_path):
    """Median, p95, max, bias, RMS and the frame counts of measured − truth, hand-computed."""
    d = np.arange(0.0, 5.0)
    truth = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    meas = truth + np.array([0.0, 0.1, -0.2, np.nan, 0.3])  # one frame lost
    probe = np.array([np.nan, np.nan, 0.5, 0.6, 0.7])
    probe_true = np.array([np.nan, np.nan, 0.5, 0.5, 0.5])
    meta = dict(META, probe={"mode": "fixed", "plane_depth_mm": 2.0})
    cols = {"depth_mm": d, "tip_deflection_mm": meas, "true_tip_deflection_mm": truth,
            "probe_deflection_mm": probe, "true_probe_deflection_mm": probe_true}
    root = dataset.write(tmp_path / "e", meta, [dataset.InsertionTable("1", cols)])
    rows = {r.column: r for r in measurement_errors(dataset.load(root))}
    assert set(rows) == {"tip_deflection_mm", "probe_deflection_mm"}  # no us/camera columns: not listed
    tip = rows["tip_deflection_mm"]
    e = np.array([0.0, 0.1, -0.2, 0.3]) * 1e-3
    assert (tip.expected, tip.measured, tip.source) == (5, 4, "")
    assert tip.median == pytest.approx(0.15e-3) and tip.max == pytest.approx(0.3e-3)
    assert tip.p95 == pytest.approx(np.percentile(np.abs(e), 95))
    assert tip.bias == pytest.approx(0.05e-3) and tip.rms == pytest.approx(np.sqrt(np.mean(e**2)))
    pr = rows["probe_deflection_mm"]
    assert (pr.expected, pr.measured) == (3, 3)  # frames before the plane have no truth
    assert pr.max == pytest.approx(0.2e-3) and pr.bias == pytest.approx(0.1e-3)


def test_measurement_errors_count_only_frames_with_an_image(tmp_path):
    """With an images block naming the column, the frames expected are those with an image."""
    d = np.arange(0.0, 4.0)
    (tmp_path / "e" / "images").mkdir(parents=True)
    import imageio.v3 as iio

    iio.imwrite(tmp_path / "e" / "images" / "f.png", np.zeros((8, 10), dtype=np.uint8), extension=".png")
    cols = {"depth_mm": d, "tip_deflection_mm": [np.nan, 1.1, np.nan, np.nan], "true_tip_deflection_mm": [0.0, 1.0, 2.0, 3.0],
            "us_image": [None, "images/f.png", "images/f.png", None]}
    meta = dict(META, images={"us_image": {"kind": "transverse", "probe": "follow", "pixel_spacing_mm": [0.1, 0.1],
                                           "deflection_column": "tip_deflection_mm"}})
    root = dataset.write(tmp_path / "e", meta, [dataset.InsertionTable("1", cols)], force=True)
    (row,) = measurement_errors(dataset.load(root))
    assert (row.source, row.expected, row.measured) == ("us_image", 2, 1)
    assert row.median == pytest.approx(0.1e-3)


# ---------------------------------------------------------------------- the report's tables, read back by parsers
class _Tables:
    """Tables (header cells, body rows of cells) and headings of an HTML page, by html.parser."""

    def __init__(self, text):
        from html.parser import HTMLParser

        self.tables, self.headings = [], []
        outer = self

        class P(HTMLParser):
            cell = None
            heading = None

            def handle_starttag(self, tag, attrs):
                if tag == "table":
                    outer.tables.append({"head": [], "rows": []})
                elif tag == "tr":
                    outer.tables[-1]["rows"].append([])
                elif tag in ("td", "th"):
                    self.cell = ""
                elif tag in ("h1", "h2"):
                    self.heading = ""

            def handle_endtag(self, tag):
                if tag in ("td", "th"):
                    outer.tables[-1]["rows"][-1].append(self.cell.strip())
                    self.cell = None
                elif tag in ("h1", "h2"):
                    outer.headings.append(self.heading)
                    self.heading = None

            def handle_data(self, data):
                if self.cell is not None:
                    self.cell += data
                if self.heading is not None:
                    self.heading += data

        P().feed(text)
        for t in self.tables:
            t["head"], t["rows"] = t["rows"][0], t["rows"][1:]


def test_report_tables_parse_with_one_cell_per_header_cell(gelatin, tmp_path):
    """Issue 12 item 17: '|' inside a header cell, Table I's header, **bold** in a heading, the settings block."""
    from markdown_it import MarkdownIt

    _, ev = gelatin
    out = write_report(ev, tmp_path / "rep", command="needlebend evaluate 'a|b' --out rep")
    page = _Tables((out / "report.html").read_text())
    assert len(page.tables) == 10  # measured, Fig. 11, baselines, Fig. 12 and its thresholds, Table II, §VII, Fig. 13, Table I, side by side
    for t in page.tables:
        assert t["rows"], t["head"]
        for r in t["rows"]:
            assert len(r) == len(t["head"]), (t["head"], r)
    heads = [t["head"] for t in page.tables]
    assert any("median |e| (mm)" in h for h in heads) and any("|δ̄| (mm)" in h for h in heads)
    (table1,) = [t for t in page.tables if "|δ̄| (mm)" in t["head"]]
    assert table1["head"] == ["model", "depth (mm)", "MAE (mm)", "|δ̄| (mm)", "σ/√n (mm)", "n"]
    assert [r[0] for r in table1["rows"]] == ["1", "2", "3"] * 2
    assert not any("**" in h for h in page.headings)
    html_text = (out / "report.html").read_text()
    assert "white-space:pre-wrap" in html_text and "<strong>" in html_text
    # the Markdown itself is read the same way by an independent GFM table parser (markdown-it-py tokens)
    tokens = MarkdownIt("commonmark").enable("table").parse((out / "report.md").read_text())
    n_tables = sum(t.type == "table_open" for t in tokens)
    assert n_tables == len(page.tables)


# ---------------------------------------------------------------------- depths from the data, baselines, shapes
def test_settings_from_a_140_mm_dataset_are_the_papers(tmp_path):
    """Rossa et al.'s D = 80 mm, sweep 30:140:5, Table II from 50 mm; Lehmann et al.'s Table I at 60, 120 mm."""
    from needlebend.experiments.evaluation import settings_for

    st = settings_for(dataset.load(_lumped_dataset(tmp_path / "e", n=1)))
    assert st.sampled_depth == pytest.approx(0.08) and st.table2_min_depth == pytest.approx(0.05)
    assert st.table1_depths == pytest.approx((0.06, 0.12))
    assert st.sweep == pytest.approx(np.arange(30, 141, 5) * 1e-3)
    # a given part of the sweep is kept, the rest from the data
    st = settings_for(dataset.load(_lumped_dataset(tmp_path / "f", n=1)), EvaluationSettings(sweep_start=0.1))
    assert st.sweep == pytest.approx([0.1, 0.105, 0.11, 0.115, 0.12, 0.125, 0.13, 0.135, 0.14])


def test_arc_and_power_law_baselines_by_hand():
    from needlebend.experiments.baselines import arc, power_exponent, power_law, shape_errors

    b = arc(0.08, 0.002)  # R = (0.08² + 0.002²) / 0.004 = 1.601 m
    r = (0.08**2 + 0.002**2) / 0.004
    assert b.lateral([0.0, 0.04, 0.08]) == pytest.approx([0.0, r - math.sqrt(r * r - 0.04**2), 0.002], rel=1e-12)
    assert arc(0.08, -0.002).lateral([0.08])[0] == pytest.approx(-0.002)
    assert math.isnan(arc(0.01, 0.005).lateral([0.2])[0])  # beyond the radius the arc turns back
    assert power_law(0.08, 0.002, 2.0).lateral([-0.01, 0.04, 0.16]) == pytest.approx([0.0, 0.0005, 0.008])
    d = np.array([0.0, 0.02, 0.04, 0.08])
    assert power_exponent(d, 3.0 * d**1.7) == pytest.approx(1.7)
    assert math.isnan(power_exponent([0.02], [0.001]))
    e = shape_errors([1.0, 2.0, 4.0], [0.0, 1.0, 2.0], [1.0, 1.0, 1.0])
    assert (e.rms, e.max, e.tip) == pytest.approx((math.sqrt(10 / 3), 3.0, 3.0))


def test_baselines_on_the_lumped_models_own_data(tmp_path):
    """The lumped model reproduces its own paths; the baselines are scored on the same splits and are worse."""
    ev = evaluate(dataset.load(_lumped_dataset(tmp_path / "e")), EvaluationSettings(sweep_start=0.05, sweep_step=0.045))
    rows = {r.method: r for r in ev.baselines}
    assert set(rows) == {"lumped", "arc", "power law"} and all(r.n == 3 for r in rows.values())
    assert rows["arc"].future_mean.mean > 1e-5 and rows["power law"].future_mean.mean > 0
    comp = {r.method: r for r in ev.comparison}
    assert comp["f"].n == comp["g"].n == 2  # the baselines on the comparison's insertions too
    # one power law exponent from the others: all three insertions are equal, so it is the true path's log slope
    assert all(r.power_max_error.n == 3 for r in ev.fig12.rows)


def _shape_lab(root, n_insertions=1, forces=False):
    """A 90 mm needle measured by a stereo camera at 75–90 mm (3-D shapes in a tilted frame), no truth."""
    from test_shape_files import META as SMETA, in_3d, model_shapes

    u = np.array([0.0, 0.6, 0.8])
    n = np.array([1.0, 0.0, 0.0])
    tables = []
    for i in range(n_insertions):
        truth = model_shapes(k0=2000.0 * (1 + 0.1 * i))
        cols = {"depth_mm": np.array([s[0] for s in truth]) * 1e3, "tip_deflection_mm": np.array([s[2][-1] for s in truth]) * 1e3}
        if forces:
            cols.update(force_y_n=np.full(4, -0.01), moment_x_nm=np.full(4, -0.001))
        tables.append(dataset.InsertionTable(f"{i + 1:02d}", cols, shapes=in_3d(truth, np.zeros(3), u, n)))
    meta = dict(SMETA, axis={"entry_mm": [0.0, 0.0, 0.0], "direction": list(u)})
    return dataset.write(root, meta, tables)


def test_a_90_mm_needle_with_shapes_only_evaluates_and_says_what_did_not_run(tmp_path):
    ds = dataset.load(_shape_lab(tmp_path / "lab"))
    ev = evaluate(ds)
    st = ev.settings
    assert ds.final_depth == pytest.approx(0.09)
    assert st.sampled_depth == pytest.approx(0.075)  # the measured depth nearest 4/7 · 90 = 51 mm
    assert st.sweep == pytest.approx([0.075, 0.08, 0.085, 0.09])  # fewer measured depths than the grid: those
    assert not ev.failures_of("fig11")
    reasons = {k.protocol: k.reason for k in ev.skipped}
    assert "one insertion" in reasons["transfer"] and "one insertion" in reasons["comparison"]
    assert "no force_y_n and moment_x_nm columns" in reasons["virtual_sensor"]
    assert "shapes" not in reasons and "fig12" not in reasons
    # the lumped model's shapes are its own: reproduced from one image up to the one-image ambiguity (µm); the arc is not
    rows = {r.method: r for r in ev.shapes}
    assert rows["lumped"].n == 4 and rows["lumped"].rms.mean < 2e-5 and rows["lumped"].tip.mean < 2e-5
    assert rows["arc"].n == 4 and rows["arc"].rms.mean > rows["lumped"].rms.mean
    assert rows["power law"].n == 0  # one insertion: no exponent from the others
    assert rows["lumped, shape"].n == 4 and rows["lumped, shape"].max.mean < 1e-7  # a whole shape pins (k0, k1)
    assert ev.shape_out_of_plane_rms < 1e-9
    out = write_report(ev, tmp_path / "rep")
    md = (out / "report.md").read_text()
    assert md.count("*Not run:*") >= 3 and "one insertion" in md and "Shapes — predicted against measured" in md
    page = _Tables((out / "report.html").read_text())
    for t in page.tables:
        assert all(len(r) == len(t["head"]) for r in t["rows"])


def test_too_few_depths_is_said(tmp_path):
    d = np.array([0.0, 60.0, 70.0])
    root = dataset.write(tmp_path / "e", META, [dataset.InsertionTable(str(i), {"depth_mm": d, "tip_deflection_mm": 1e-4 * d**2})
                                                for i in (1, 2)])
    ev = evaluate(dataset.load(root), EvaluationSettings(sweep_start=0.07, sweep_stop=0.07, sweep_step=0.005))
    assert "too few depths" in ev.skipped_reason("fig12") and "Fig. 12 needs 2" in ev.skipped_reason("fig12")


def test_virtual_sensor_curves_are_the_mean_over_insertions(gelatin):
    # Lehmann et al. Fig. 3: recomputed here independently from the dataset and the virtual sensor
    from needlebend.sensing.recordings import savgol
    from needlebend.sensing.virtual_sensor import estimate_tip_deflection

    ds, ev = gelatin
    c = ev.virtual_sensor_curves
    assert c is not None and c.n == len(ds.insertions) and len(c.estimates) == 3
    at = 0.1  # m, inside every insertion
    truth = np.mean([np.interp(at, i.depth, i.true_tip_deflection) for i in ds.insertions])
    assert np.interp(at, c.depth, c.reference) == pytest.approx(truth, rel=1e-3)
    w = ev.settings.smoothing_window
    for m in (1, 2, 3):
        est = [estimate_tip_deflection(savgol(i.force_y, w, 2), savgol(i.moment_x, w, 2), i.depth, model=m,
                                       needle_length=ds.needle.length, flexural_rigidity=ds.needle.flexural_rigidity,
                                       sensor_offset=ds.sensor_offset).tip_deflection for i in ds.insertions]
        expect = np.mean([np.interp(at, i.depth, e) for i, e in zip(ds.insertions, est)])
        assert np.interp(at, c.depth, c.estimates[m - 1]) == pytest.approx(expect, rel=1e-3)
    assert np.nanmax(np.abs(c.reference - c.estimates[2])) < 2e-3  # model 3 follows the truth (Table I bound)


def test_fig11_stiffness_only_for_joints_ever_in_tissue(gelatin):
    ds, ev = gelatin
    f = ev.fig11
    deepest = max(i.depth.max() for i in ds.insertions)
    assert f.tissue_depth == pytest.approx(min(deepest, ds.needle.length))
    s = f.joint_arc_from_tip
    ell = ds.needle.length / s.size
    assert f.joints_in_tissue[s < f.tissue_depth - ell].all()  # wholly inside
    assert not f.joints_in_tissue[s > f.tissue_depth + ell].any()  # never reached
    assert 0 < f.joints_in_tissue.sum() < s.size


def test_report_draws_lehmann_fig3_and_says_where_fig11_stops(gelatin, tmp_path):
    _, ev = gelatin
    out = write_report(ev, tmp_path / "rep")
    for name in ("fig3_virtual_sensor.png", "fig3_virtual_sensor.svg"):
        assert (out / name).stat().st_size > 0
    md = (out / "report.md").read_text()
    assert "](fig3_virtual_sensor.png)" in md
    n_in = int(ev.fig11.joints_in_tissue.sum())
    assert f"the {n_in} of {ev.fig11.joints_in_tissue.size} joints ever in tissue" in md
    assert f"d = {ev.fig11.tissue_depth * 1e3:g} mm" in md
    from dataclasses import replace

    bare = write_report(replace(ev, virtual_sensor_curves=None), tmp_path / "bare")
    assert not (bare / "fig3_virtual_sensor.png").exists()
    assert "fig3_virtual_sensor" not in (bare / "report.md").read_text()


def test_fig13_is_each_needle_from_its_own_frame_at_40_mm_with_the_biological_q(gelatin, tmp_path):
    # Rossa et al. §VII as the paper ran it, recomputed by hand with the identification itself
    from needlebend.model.identification import identify

    ds, ev = gelatin
    f = ev.fig13
    assert f.frame_depth == 0.040 and f.tip_load == pytest.approx(1.473)  # Table I, tissue 3
    assert [r.id for r in f.rows] == [i.id for i in ds.insertions]
    model = LumpedModel(ds.needle, n_links=ev.settings.n_links, scheme=ev.settings.scheme)
    ins, row = ds.insertions[1], f.rows[1]
    k = int(np.argmin(np.abs(ins.depth - 0.040)))
    res = identify(model, 1.473, [(ins.depth[k], ins.tip_deflection[k])], method="pattern-search")
    assert (row.k0, row.k1) == pytest.approx((res.k0, res.k1), rel=1e-9)
    np.testing.assert_allclose(row.predicted, res.tip_path(ins.depth), rtol=1e-9, atol=1e-12)
    # the prediction goes through its own frame (to the identification's tolerance)
    assert np.interp(ins.depth[k], ins.depth, row.predicted) == pytest.approx(ins.tip_deflection[k], abs=2e-5)
    out = write_report(ev, tmp_path / "rep13")
    md = (out / "report.md").read_text()
    assert (out / "fig13.png").stat().st_size > 0 and "](fig13.png)" in md
    assert "## Fig. 13" in md and "today's variant" in md and "1.473 N" in md
