"""Fixed probe with the path-memory model (the default): the published tip after 60 mm (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

from needlebend.experiments.presets import nominal_tissue
from needlebend.experiments.simulator import simulate_insertion
from needlebend.live import GuidanceCore
from _scene import AXIS_PX, AXIS_R, PRESET, Frames, config, image_matrix

PLANE = 0.040


@pytest.fixture(scope="module")
def truth():
    return simulate_insertion(PRESET.needle, nominal_tissue(PRESET), np.arange(0, 141) * 1e-3)


def test_fixed_probe_path_memory_tip_within_half_mm_after_60mm(truth):
    core = GuidanceCore(config(probe="fixed", probe_depth=PLANE, axis_px=AXIS_PX))
    assert core.config.fixed_model == "path-memory"
    frames = Frames(seed=5)
    shaft = truth.shaft_lateral_at(PLANE)
    errors = []
    for j in range(0, len(truth.depth), 2):  # a frame every 2 mm, as the lumped test
        d = truth.depth[j]
        seen = np.isfinite(shaft[j])
        r = core.step(frames(shaft[j] if seen else 0.0, visible=1.0 if seen else 0.0), image_matrix(PLANE), d,
                      1000.0 + 0.2 * j)
        tip = next((m for m in r.messages if m.device_name == "PredTipToReference"), None)
        if d >= 0.060:
            errors.append(tip.matrix[0, 3] - AXIS_R - truth.tip_lateral[j] * 1e3)
    assert np.max(np.abs(errors)) < 0.5, f"max tip error after 60 mm: {np.max(np.abs(errors)):.3f} mm"
    assert core.identification.method == "fixed-plane-path-least-squares" and core.stats["refits"] > 10
    assert r.status["basis"] == "model" and r.status["k1"] == "0"


def test_fixed_model_must_be_known():
    with pytest.raises(ValueError, match="fixed_model must be"):
        config(probe="fixed", probe_depth=PLANE, axis_px=AXIS_PX, fixed_model="elastica")
