"""The camera frames that ``needlebend simulate --images`` segments, captured with their ``segment`` options.

:func:`camera_frames` simulates gelatin insertions with
:class:`~needlebend.experiments.image_measurement.ImageMeasurement` (the
defaults of ``needlebend simulate --images``: a camera frame every 2 mm) into
a temporary folder and records every call it makes of
:func:`needlebend.imaging.longitudinal.segment`: the dark 96 x 760 px frames,
the given entry, the inserted length, the ROI and the settings, exactly as
the measurement passes them. For the benchmarks (segment_equivalence.py,
imaging.py --section camera-speed); nothing else is changed.
"""

from __future__ import annotations

import contextlib
import tempfile


@contextlib.contextmanager
def _recording(calls: list):
    """``segment`` as the measurement imports it, recording (image, pixel spacing, keyword options) of each call."""
    from needlebend.imaging import longitudinal

    original = longitudinal.segment

    def recorded(image, pixel_spacing_m, **kw):
        calls.append((image.copy(), pixel_spacing_m, dict(kw)))
        return original(image, pixel_spacing_m, **kw)

    longitudinal.segment = recorded
    try:
        yield
    finally:
        longitudinal.segment = original


def camera_frames(insertions: int = 1, seed: int = 1) -> list[tuple]:
    """(image, pixel_spacing_m, options) of every camera frame segmented in ``insertions`` gelatin insertions."""
    from needlebend.experiments.image_measurement import ImageMeasurement
    from needlebend.experiments.presets import PRESETS
    from needlebend.experiments.simulate import simulate_experiment

    preset = PRESETS["gelatin"]
    calls: list = []
    with tempfile.TemporaryDirectory() as tmp, _recording(calls):
        simulate_experiment(preset, insertions, f"{tmp}/data", seed=seed, force=True,
                            measure=ImageMeasurement.for_preset(preset, us_step=1e-3, camera_step=2e-3))
    return calls
