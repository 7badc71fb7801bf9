"""serve with a target: planned flips in the status, the planned path as a second POLYDATA, the bevel state."""

from __future__ import annotations

import math

import numpy as np
import pyigtl
import pytest

from needlebend.experiments.presets import nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.live import GuidanceCore
from needlebend.live.inputs import Inputs
from needlebend.live.steering import BevelState, roll_deg
from _scene import PRESET, Frames, config, image_matrix


@pytest.fixture(scope="module")
def truth():
    return simulate_insertion(PRESET.needle, nominal_tissue(PRESET), np.arange(0, 41) * 1e-3)


def _rot_z(deg):
    m = np.eye(4)
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    m[:2, :2] = [[c, -s], [s, c]]
    return m


def test_status_carries_the_planned_flips_and_the_planned_path(truth):
    core = GuidanceCore(config(target_depth=0.14, target_offset=0.5e-3))
    frames = Frames()
    for j, d in enumerate(truth.depth):
        r = core.step(frames(truth.tip_lateral[j]), image_matrix(d), d, 1000.0 + 0.2 * j)
    st = r.status
    assert st["target_depth_mm"] == 140.0 and st["bevel_deg"] == 0 and st["flips_made_mm"] == "none"
    assert "flips_mm" in st, st
    flip = float(st["flips_mm"])
    assert 30.0 < flip < 140.0 and abs(st["target_miss_mm"]) < 1e-3
    planned = next(m for m in r.messages if m.device_name == "PlannedPath")
    pts = np.asarray(planned.points, dtype=float)
    assert len(pts) == 141
    # the text of the status STRING says it too
    text = next(m for m in r.messages if m.device_name == "NeedlebendStatus").string
    assert f"flips_mm={st['flips_mm']}" in text


def test_a_target_out_of_reach_says_the_band(truth):
    core = GuidanceCore(config(target_depth=0.14, target_offset=-0.02))
    frames = Frames()
    for j, d in enumerate(truth.depth):
        r = core.step(frames(truth.tip_lateral[j]), image_matrix(d), d, 1000.0 + 0.2 * j)
    assert "the offsets reachable" in r.status["plan"] and "flips_mm" not in r.status
    assert not any(m.device_name == "PlannedPath" for m in r.messages)


def test_a_roll_neither_0_nor_180_holds_the_frames(truth):
    core = GuidanceCore(config(target_depth=0.14))
    bevel = BevelState()
    bevel.apply_text("37", 0.02)
    r = core.process_frame(Frames()(truth.tip_lateral[20]), image_matrix(0.02), 0.02, 1000.0, bevel=bevel.snapshot())
    assert r.held and r.status["held"] == 1 and "bevel roll must be 0 or 180" in r.status["reason"]
    bevel.apply_text("flip", 0.025)
    r = core.process_frame(Frames()(truth.tip_lateral[25]), image_matrix(0.025), 0.025, 1000.2, bevel=bevel.snapshot())
    assert "bevel" not in r.status.get("reason", "")
    assert r.status["bevel_deg"] == 180 and r.status["flips_made_mm"] == "25.00"


def test_bevel_state_from_strings_and_transforms():
    assert roll_deg(_rot_z(0), (0, 0, 1)) == pytest.approx(0.0, abs=1e-12)
    assert abs(roll_deg(_rot_z(180), (0, 0, 1))) == pytest.approx(180.0)
    assert roll_deg(_rot_z(30), (0, 0, 1)) == pytest.approx(30.0)
    b = BevelState()
    b.apply_transform(_rot_z(178), (0, 0, 1), 0.03)
    b.apply_transform(_rot_z(179), (0, 0, 1), 0.031)  # same side: no new flip
    b.apply_text("0", 0.05)
    assert b.snapshot() == (1, (0.03, 0.05), "")
    b.apply_text("sideways", 0.06)
    assert "must be 'flip', 0 or 180" in b.snapshot()[2]
    b.apply_transform(_rot_z(90), (0, 0, 1), 0.06)
    assert "got 90.0 deg" in b.snapshot()[2]


def test_inputs_route_the_bevel_device():
    inputs = Inputs(config())
    inputs.apply(pyigtl.StringMessage("52.0", device_name="InsertionDepth"), "STRING", "InsertionDepth", 0.0)
    inputs.apply(pyigtl.StringMessage("flip", device_name="BevelRotation"), "STRING", "BevelRotation", 0.0)
    side, flips, reason = inputs.bevel.snapshot()
    assert side == -1 and flips == pytest.approx((0.052,)) and reason == ""
    inputs.apply(pyigtl.TransformMessage(_rot_z(0), device_name="BevelRotation"), "TRANSFORM", "BevelRotation", 0.0)
    side, flips, _ = inputs.bevel.snapshot()
    assert side == 1 and len(flips) == 2 and flips[1] > flips[0]
