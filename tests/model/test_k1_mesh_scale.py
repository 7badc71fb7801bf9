"""The pattern search's k1 mesh scale (issue 12, item 25): it picks the stopping point on the solution curve.

With one observation and k1 free every k1 has one k0 that meets the observation
exactly; the scale of the k1 poll step decides which of them the search reaches.
Expected values come from the forward model, never from the search's own output.
"""

from __future__ import annotations

import numpy as np
import pytest

from needlebend import LumpedModel, identify
from needlebend.model.identification import DEFAULT_K1_MESH_SCALE, MAX_K1_MESH_SCALE
from needlebend.model.k0_roots import k0_roots
from needlebend.model.needle import PAPER_NEEDLE

MODEL = LumpedModel(PAPER_NEEDLE, n_links=50, scheme="hencky")
Q = 1.47
DEPTH, DEFL = 0.06, 1.592e-3  # the bundled demo's one observation
SCALES = (0.25, 0.5, 2.0)


@pytest.fixture(scope="module")
def results():
    return {s: identify(MODEL, Q, [(DEPTH, DEFL)], k1_mesh_scale=s) for s in SCALES}


def test_default_is_the_documented_scale():
    base = identify(MODEL, Q, [(DEPTH, DEFL)])
    same = identify(MODEL, Q, [(DEPTH, DEFL)], k1_mesh_scale=DEFAULT_K1_MESH_SCALE)
    assert DEFAULT_K1_MESH_SCALE == 0.25
    assert (base.k0, base.k1) == (same.k0, same.k1)


def test_scales_stop_at_different_points_of_the_one_observation_family(results):
    k1s = [results[s].k1 for s in SCALES]
    assert len({round(k, 3) for k in k1s}) == len(SCALES), k1s  # three different stopping points
    for s, r in results.items():
        assert r.method == "pattern-search" and r.converged, s
        # each reproduces the observation (to the search's 1e-5 relative tolerance) ...
        assert abs(MODEL.tip_deflection(DEPTH, Q, r.k0, r.k1) - DEFL) <= 1e-5 * DEFL
        # ... and lies on the family: its k0 is the forward model's root for its k1
        roots, _, _ = k0_roots(MODEL, Q, DEPTH, DEFL, r.k1)
        assert r.k0 == pytest.approx(roots[-1], rel=1e-4)
    tips = [MODEL.tip_deflection(0.14, Q, results[s].k0, results[s].k1) for s in SCALES]
    assert np.ptp(tips) > 1e-3  # so the predicted tip at 140 mm differs by more than a millimetre


def test_scale_is_ignored_when_k1_is_given():
    a = identify(MODEL, Q, [(DEPTH, DEFL)], k1=1.5, method="pattern-search", k1_mesh_scale=0.25)
    b = identify(MODEL, Q, [(DEPTH, DEFL)], k1=1.5, method="pattern-search", k1_mesh_scale=2.0)
    assert a.k0 == b.k0 and a.k1 == b.k1 == 1.5


@pytest.mark.parametrize("bad", [0.0, -0.25, MAX_K1_MESH_SCALE * 1.01, float("nan"), "x"])
def test_bad_scale_is_refused_with_one_line(bad):
    with pytest.raises(ValueError, match=r"^k1_mesh_scale must be") as exc:
        identify(MODEL, Q, [(DEPTH, DEFL)], k1_mesh_scale=bad)
    assert "\n" not in str(exc.value)


def test_keyword_only():
    with pytest.raises(TypeError):
        identify(MODEL, Q, [(DEPTH, DEFL)], None, "auto", (0.0, 4.0), 0.5)  # noqa: the scale cannot be positional
