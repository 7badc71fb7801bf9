"""The compiled loops of the candidate search (needlebend.imaging.echo_kernel) equal numpy bit for bit.

Oracles: numpy's own sums for the pairwise summation the kernel reproduces, and whole tracks of
``needlebend.imaging.transverse.track`` with the numpy expressions (``forced(False)``, the reference) against the
compiled loops (``forced(True)``) on the simulator's transverse views: the gelatin and the biological scene,
dropout and faint frames, a needle leaving the window. tests/imaging/test_echoes.py holds both paths of
``_candidates`` to the implementation before the rewrite.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from needlebend.experiments.image_measurement import TransverseView
from needlebend.imaging import echo_kernel
from needlebend.imaging.echo_kernel import _pairwise, fits, forced
from needlebend.imaging.synthetic import transverse_sequence
from needlebend.imaging.transverse import track
from needlebend.model.kernel import compiled_available


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 128), double=st.booleans(), scale=st.sampled_from([1e-3, 1.0, 1e6]),
       python=st.booleans())
def test_pairwise_sum_is_numpys(seed, n, double, scale, python):
    rng = np.random.default_rng(seed)
    a = (rng.standard_normal(n) * scale).astype(np.float64 if double else np.float32)
    fn = _pairwise.py_func if python else _pairwise
    got = fn(a, n)
    assert got == a.sum()  # numba hands a float32 back as a Python float: the same value


def test_fits_bounds_the_sums():
    assert fits((1, 6, 1.625, 2))  # the simulator's transverse view (r = 6.5 px)
    assert not fits((4, 6, 1.625, 2))  # column means of 9 terms: numpy's pairwise block
    assert not fits((1, 12, 5.0, 2))  # a centroid of 13 x 25 terms: more than one block
    assert fits((3, 7, 2.99, 2)) and not fits((3, 7, 3.0, 2))  # at most 8 x 15 = 120 terms, against 9 x 15 = 135


def _sequence(biological, n, seed, span_m, visible=None):
    tv = TransverseView()
    scene = tv.scene(biological)
    ps = scene.pixel_spacing_m
    ax, ay = np.array(tv.axis_px) * ps
    centres = np.column_stack([ax + np.linspace(0, span_m, n), np.full(n, ay)])
    kw = {} if visible is None else {"visible": visible}
    frames = transverse_sequence(scene, centres, rng=np.random.default_rng(seed), **kw).frames
    return frames, ps, tv


CASES = [
    (False, 40, 1, 3e-3, None),
    (True, 40, 2, 3e-3, None),
    (False, 45, 5, 4e-3, np.r_[np.ones(12), np.zeros(6), np.full(12, 0.3), np.ones(15)]),  # dropouts, faint frames
    (True, 45, 7, -4e-3, np.r_[np.ones(8), np.full(20, 0.3), np.zeros(4), np.ones(13)]),
    (False, 30, 3, 12e-3, None),  # the needle leaves the window
    (True, 30, 4, -10e-3, None),
]


@pytest.mark.skipif(not compiled_available(), reason="numba is not available")
@pytest.mark.parametrize("case", range(len(CASES)))
def test_tracks_equal_with_and_without_the_compiled_loops(case, monkeypatch):
    frames, ps, tv = _sequence(*CASES[case])
    kwargs = dict(start_px=tuple(tv.axis_px), origin_m=tv.origin, axis_m=(0.0, 0.0))
    with forced(False):
        want = track(frames, ps, 0.65e-3, **kwargs)
    used = []
    fits_ = echo_kernel.fits  # (not a compiled function: the compilation does not rebind it)
    monkeypatch.setattr(echo_kernel, "fits", lambda g: fits_(g) and (used.append(1) or True))
    with forced(True):
        got = track(frames, ps, 0.65e-3, **kwargs)
    assert len(used) == len(frames)  # every window went through the compiled loops
    for name in want.__dataclass_fields__:
        a, b = getattr(want, name), getattr(got, name)
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name
    assert 0 < want.found.sum()


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), levels=st.sampled_from([1, 2, 5, 256]), rows=st.integers(1, 70),
       cols=st.integers(1, 70), saturate=st.sampled_from([0.0, 0.01, 0.013, 0.2]), python=st.booleans())
def test_percentiles_of_a_uint8_window_are_numpys(seed, levels, rows, cols, saturate, python):
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, levels, size=(80, 80)).astype(np.uint8) + np.uint8(rng.integers(0, 256 - levels + 1))
    r0, c0 = int(rng.integers(0, 80 - rows + 1)), int(rng.integers(0, 80 - cols + 1))
    percents = [100 * saturate, 100 * (1 - saturate), 25, 50, 75]
    roi = frame[r0 : r0 + rows, c0 : c0 + cols].astype(np.float32)
    got = np.empty(5)
    fn = echo_kernel.percentiles_u8.py_func if python else echo_kernel.percentiles_u8
    top = fn(frame, r0, r0 + rows, c0, c0 + cols, np.true_divide(percents, 100), got)
    want = np.percentile(roi, percents)
    assert np.array_equal(got, want) and top == roi.max()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), box=st.tuples(st.integers(0, 30), st.integers(1, 30), st.integers(0, 30), st.integers(1, 30)))
def test_box_sum_gives_numpys_mean(seed, box):
    frame = np.random.default_rng(seed).integers(0, 256, size=(60, 60)).astype(np.uint8)
    ya, h, xa, w = box
    total = echo_kernel.box_sum_u8(frame, ya, ya + h, xa, xa + w)
    assert float(total) / (h * w) == float(frame[ya : ya + h, xa : xa + w].mean())
