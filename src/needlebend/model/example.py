"""The bundled worked example (``data/demo.json``): Rossa et al.'s method end to end on one observation.

The example is the papers' 18 G needle with the biological-tissue tip load of
Rossa et al. (Table I) and one transverse-image observation. :func:`run_example`
identifies the tissue twice, as ``needlebend demo`` shows: k0 and k1 together by
the paper's pattern search (Algorithm 1, with the family of (k0, k1) that fit
the one observation equally well), and k0 alone with k1 known from an earlier
insertion (the root method). SI units throughout.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources

import numpy as np

from .identification import Identification, identify
from .lumped import LumpedModel
from .needle import Needle

__all__ = ["WorkedExample", "ExampleResult", "load_example", "run_example"]


@dataclass(frozen=True, eq=False)
class WorkedExample:
    """The inputs of the worked example, SI.

    Attributes
    ----------
    description : str
    model : LumpedModel
    tip_load : float
        Q, N.
    observation : (float, float)
        (depth, tip deflection), m.
    k1_from_earlier_insertion : float
        The tissue exponent of the second identification.
    predict_to_mm : float
        Depth the demo's table reaches, mm (as the file gives it).
    reference_depths, reference_deflection : ndarray
        The reference tip path, m.
    """

    description: str
    model: LumpedModel
    tip_load: float
    observation: tuple[float, float]
    k1_from_earlier_insertion: float
    predict_to_mm: float
    reference_depths: np.ndarray
    reference_deflection: np.ndarray


@dataclass(frozen=True, eq=False)
class ExampleResult:
    """Both identifications of :func:`run_example`.

    Attributes
    ----------
    example : WorkedExample
    pattern_search : Identification
        k0 and k1 from the one observation (k1 free: the paper's pattern search and the family).
    with_k1 : Identification
        k0 alone, k1 given.
    """

    example: WorkedExample
    pattern_search: Identification
    with_k1: Identification

    @property
    def max_reference_error(self) -> float:
        """Largest |error| of the k1-given prediction against the reference path, m."""
        ex = self.example
        return float(np.max(np.abs(self.with_k1.tip_path(ex.reference_depths) - ex.reference_deflection)))


def load_example() -> WorkedExample:
    """Read ``data/demo.json`` (mm and GPa in the file) into SI."""
    raw = json.loads(resources.files("needlebend").joinpath("data/demo.json").read_text())
    nd = raw["needle"]
    needle = Needle(nd["length_mm"] / 1e3, nd["youngs_gpa"] * 1e9, nd["r_out_mm"] / 1e3, nd["r_in_mm"] / 1e3)
    obs = raw["observation"]
    ref = raw["reference_path"]
    return WorkedExample(
        description=raw["description"],
        model=LumpedModel(needle, raw["n_links"], raw["scheme"]),
        tip_load=raw["tip_load_n"],
        observation=(obs["depth_mm"] / 1e3, obs["tip_deflection_mm"] / 1e3),
        k1_from_earlier_insertion=raw["k1_from_earlier_insertion"],
        predict_to_mm=raw["predict_to_mm"],
        reference_depths=np.array(ref["depths_mm"]) / 1e3,
        reference_deflection=np.array(ref["tip_deflection_mm"]) / 1e3,
    )


def run_example(example: WorkedExample | None = None) -> ExampleResult:
    """Identify the example's tissue both ways (pattern search with k1 free; root with k1 given)."""
    ex = load_example() if example is None else example
    obs = [ex.observation]
    return ExampleResult(
        example=ex,
        pattern_search=identify(ex.model, ex.tip_load, obs),
        with_k1=identify(ex.model, ex.tip_load, obs, k1=ex.k1_from_earlier_insertion),
    )
