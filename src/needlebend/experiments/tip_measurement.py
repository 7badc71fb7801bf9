r"""How a simulated experiment measures the deflections: the measurement hook and the noise model.

Measurement hook
----------------
The measured deflections come from a *measurement*: a callable
``measure(insertion, rng, context) -> dict`` returning table columns (file
units) — at least ``tip_deflection_mm``, optionally ``probe_deflection_mm``,
further ``*_deflection_mm`` columns and image-path columns ``*_image``. A
measurement may also have a method ``describe(preset, probe_plane_depth) ->
dict`` whose entries replace or add blocks of ``metadata.json`` (e.g.
``measurement``, ``images``). Two measurements are provided:

* :class:`NoisyTipMeasurement` (the default) adds the documented noise to the
  truth (below);
* :class:`ImageMeasurement` (``needlebend simulate --images``) renders image
  sequences from the simulated shapes with :mod:`needlebend.imaging.synthetic`,
  writes them as PLUS sequence metafiles and measures the deflections from
  them with :func:`needlebend.imaging.transverse.track` and
  :func:`needlebend.imaging.longitudinal.segment` (section "Image measurement").

Noise model of :class:`NoisyTipMeasurement`
-------------------------------------------
Per frame, independently: v_meas = round((v_true + ε)/p)·p with
ε ~ N(0, σ²), p the pixel spacing; with probability ``dropout`` the frame
has no measurement (an empty cell). σ, p and the dropout are the preset's
(:class:`needlebend.experiments.presets.MeasurementSpec`): camera σ = 0.08 mm,
p = 0.2 mm; ultrasound σ = 0.15 mm, p = 0.1 mm, 2 % dropout. The fixed
probe is an ultrasound probe: its frames are noisy like ultrasound and empty
before the tip reaches the plane.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .presets import MeasurementSpec
from .simulator import Insertion

__all__ = ["PROBE_SPEC", "MeasurementContext", "NoisyTipMeasurement"]

#: The fixed probe's measurement: an ultrasound probe.
PROBE_SPEC = MeasurementSpec("ultrasound", noise_std=0.15e-3, pixel_spacing=0.1e-3, dropout=0.02)


@dataclass(frozen=True)
class MeasurementContext:
    """What a measurement may need besides the insertion.

    Attributes
    ----------
    insertion_id : str
    image_dir : Path
        Folder for this insertion's frames (created by the measurement if it writes any).
    dataset_root : Path
        Image paths in the returned columns must be relative to this.
    probe_plane_depth : float or None
        m.
    overwrite : bool
        Image files of the same names may be replaced (``simulate --force``).
    """

    insertion_id: str
    image_dir: Path
    dataset_root: Path
    probe_plane_depth: float | None
    overwrite: bool = False


@dataclass(frozen=True)
class NoisyTipMeasurement:
    """Gaussian noise, pixel rounding and dropout on the true deflections (module docstring)."""

    tip: MeasurementSpec
    probe: MeasurementSpec = PROBE_SPEC

    @staticmethod
    def observe(truth, spec: MeasurementSpec, rng: np.random.Generator) -> np.ndarray:
        """Noisy, rounded copy of ``truth`` (m) with NaN for dropped or absent frames."""
        v = np.asarray(truth, dtype=float)
        noisy = v + spec.noise_std * rng.standard_normal(v.shape)
        if spec.pixel_spacing > 0:
            noisy = np.round(noisy / spec.pixel_spacing) * spec.pixel_spacing
        drop = rng.random(v.shape) < spec.dropout
        noisy[drop | ~np.isfinite(v)] = np.nan
        return noisy

    def __call__(self, insertion: Insertion, rng: np.random.Generator, context: MeasurementContext) -> dict:
        cols = {"tip_deflection_mm": self.observe(insertion.tip_lateral, self.tip, rng) * 1e3}
        if context.probe_plane_depth is not None:
            shaft = insertion.shaft_lateral_at(context.probe_plane_depth)
            cols["probe_deflection_mm"] = self.observe(shaft, self.probe, rng) * 1e3
        return cols
