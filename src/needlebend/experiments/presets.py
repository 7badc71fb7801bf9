r"""Tissue presets patterned on Rossa et al.'s four tissues, and trial-to-trial variability.

Each preset describes a population of insertions of the paper's 18 G
brachytherapy needle (L = 200 mm, E = 200 GPa, r_out = 0.635 mm,
r_in = 0.5 mm, bevel β = 20°) to 140 mm into one tissue; :func:`sample_tissue`
draws one insertion's tissue from it with a seeded :class:`numpy.random.Generator`.

Tip loads
---------
The mean transverse load Q̄ and its trial standard deviation σ_Q are the
the paper's Table I (3.136 ± 0.234, 1.369 ± 0.079, 1.473 ± 0.248 and
1.409 ± 0.318 N); each insertion draws Q ~ N(Q̄, σ_Q) (truncated at
Q̄/4). The axial tip force is P = Q·tan β, as the paper's Q = P/tan β says (its
Table I P values follow from its Q for every tissue but plastisol, where
0.413 N would give Q = 1.135 N).

Foundation moduli
-----------------
With the cut-path foundation of :mod:`needlebend.experiments.simulator` a uniform tissue
makes the tip cut a circle of curvature κ = Q/(EI·β), β = (k/4EI)^{1/4} (R4),
so the deflection at 140 mm scales as Q·k^{-1/4}. The modulus k of each
preset was chosen so that the mean tip deflection at 140 mm of the *nominal*
tissue (Q = Q̄, no variability) is the preset's ``target_deflection``:
5 mm (gelatin), 4 mm (plastisol), 3 mm (biological: the paper's largest
radius of curvature) and 4 mm (two layers) — "a few millimetres", as the
the paper's figures show. :func:`calibrate_foundation` does it (a root solve on
log k, started from (R4) with κ = 2δ/d²), ``python -m needlebend.experiments.presets``
reprints the values, and a test checks that the stored moduli still hit the
targets.

The moduli that come out (3·10⁸–2.4·10⁹ N/m²) are 10⁴–10⁵ times what a Winkler
foundation of the paper's 25–55 kPa phantoms would have (k ≈ E). With
realistic moduli the paper's tip loads would bend the needle tens of
millimetres (k^{-1/4} = 10⁴^{-1/4} → 10× more); the paper's "few mm" and its
Q = P/tan β of a few newtons are consistent only with a much stiffer
effective foundation (or a much smaller effective Q). The presets keep the
the paper's loads and deflections and let k absorb the difference.

Variability (per insertion)
---------------------------
* Q ~ N(Q̄, σ_Q) per layer (the paper's σ), P = Q·tan β.
* k multiplied by a log-normal factor of coefficient of variation
  ``stiffness_cv`` (different phantom batches, temperature).
* Biological tissue: a further log-normal random field along the depth,
  coefficient of variation ``field_cv`` and correlation length
  ``field_correlation`` (fat and muscle layers), from smoothed white noise.
* Friction b multiplied by a log-normal factor of CV 10 %.

Measurement
-----------
The phantoms are measured by a camera (Rossa et al. §V-A: tissues 1–2), the
biological tissues by transverse ultrasound (tissues 3–4). Without images
(the default of ``simulate``) this is a noise model: Gaussian noise of
``noise_std`` on the true tip deflection, rounded to the ``pixel_spacing``,
and for ultrasound a ``dropout`` probability that a frame shows no needle
(an empty cell); see :class:`needlebend.experiments.simulate.NoisyTipMeasurement`.
With ``simulate --images`` the deflections are measured by the image pipeline
on rendered frames instead (docs/experiments.md).

SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .simulator import Layer, SolverSettings, Tissue, foundation_for_curvature, simulate_insertion
from ..model.needle import PAPER_NEEDLE, Needle

__all__ = [
    "PRESETS",
    "PAPER_NEEDLE",
    "BEVEL_ANGLE",
    "LayerSpec",
    "MeasurementSpec",
    "Preset",
    "calibrate_foundation",
    "nominal_tissue",
    "sample_tissue",
]

# PAPER_NEEDLE (re-exported): Rossa et al.'s 18 G needle, defined once in needlebend.model.needle.
#: Rossa et al. §V-C: bevel angle β.
BEVEL_ANGLE = math.radians(20.0)


@dataclass(frozen=True)
class LayerSpec:
    """Nominal properties of one layer and their trial spread.

    Attributes
    ----------
    name : str
    start : float
        m below the surface.
    foundation_modulus : float
        Nominal k, N/m².
    tip_load : float
        Mean Q̄, N (Rossa et al. Table I).
    tip_load_std : float
        Trial standard deviation σ_Q, N (Table I).
    friction : float
        Nominal b, N/m.
    """

    name: str
    start: float
    foundation_modulus: float
    tip_load: float
    tip_load_std: float
    friction: float


@dataclass(frozen=True)
class MeasurementSpec:
    """How the tip deflection is measured (the noise model used until images are simulated).

    Attributes
    ----------
    source : {"camera", "ultrasound"}
    noise_std : float
        Gaussian noise, m.
    pixel_spacing : float
        Measurements are rounded to multiples of this, m.
    dropout : float
        Probability that a frame has no measurement.
    """

    source: str
    noise_std: float
    pixel_spacing: float
    dropout: float = 0.0


@dataclass(frozen=True)
class Preset:
    """A population of insertions into one tissue.

    Attributes
    ----------
    name, description : str
    layers : tuple of LayerSpec
    target_deflection : float
        Mean tip deflection at ``final_depth`` the moduli were calibrated to, m.
    stiffness_cv : float
        Coefficient of variation of the per-insertion factor on k.
    field_cv, field_correlation : float
        Log-normal random field on k along the depth (CV, correlation length m); 0 for none.
    friction_cv : float
    measurement : MeasurementSpec
    thin_sample_layer : int
        Index of the layer whose tip loads the thin-sample experiment measures.
    needle : Needle
    bevel_angle : float
        rad.
    final_depth, depth_step : float
        m.
    """

    name: str
    description: str
    layers: tuple
    target_deflection: float
    stiffness_cv: float
    field_cv: float
    field_correlation: float
    measurement: MeasurementSpec
    thin_sample_layer: int = 0
    friction_cv: float = 0.10
    needle: Needle = PAPER_NEEDLE
    bevel_angle: float = BEVEL_ANGLE
    final_depth: float = 0.140
    depth_step: float = 1e-3

    @property
    def depths(self) -> np.ndarray:
        """Reported depths 0, step, …, final_depth, m."""
        n = int(round(self.final_depth / self.depth_step))
        return np.linspace(0.0, self.final_depth, n + 1)

    @property
    def tip_load(self) -> float:
        """Q̄ of the thin-sample layer (the paper's Table I value of the tissue), N."""
        return self.layers[self.thin_sample_layer].tip_load

    @property
    def tip_load_std(self) -> float:
        """σ_Q of the thin-sample layer, N."""
        return self.layers[self.thin_sample_layer].tip_load_std


_CAMERA = MeasurementSpec("camera", noise_std=0.08e-3, pixel_spacing=0.2e-3)
_ULTRASOUND = MeasurementSpec("ultrasound", noise_std=0.15e-3, pixel_spacing=0.1e-3, dropout=0.02)

# Foundation moduli from calibrate_foundation (python -m needlebend.experiments.presets), N/m².
_K_GELATIN = 2.39e9
_K_PLASTISOL = 3.44e8
_K_BIOLOGICAL = 1.08e9
_K_TWO_LAYER_BIO = 8.57e8

#: The four presets, by name.
PRESETS: dict[str, Preset] = {
    "gelatin": Preset(
        "gelatin",
        "Tissue 1: industrial gelatin (55 kPa), camera measurement",
        (LayerSpec("gelatin", 0.0, _K_GELATIN, 3.136, 0.234, 10.0),),
        target_deflection=5e-3, stiffness_cv=0.05, field_cv=0.0, field_correlation=0.0, measurement=_CAMERA,
    ),
    "plastisol": Preset(
        "plastisol",
        "Tissue 2: plastisol gel (25.5 kPa, four times the friction of gelatin), camera measurement",
        (LayerSpec("plastisol", 0.0, _K_PLASTISOL, 1.369, 0.079, 40.0),),
        target_deflection=4e-3, stiffness_cv=0.05, field_cv=0.0, field_correlation=0.0, measurement=_CAMERA,
    ),
    "biological": Preset(
        "biological",
        "Tissue 3: ex-vivo beef tenderloin (fat and muscle layers), ultrasound measurement",
        (LayerSpec("biological", 0.0, _K_BIOLOGICAL, 1.473, 0.248, 20.0),),
        target_deflection=3e-3, stiffness_cv=0.15, field_cv=0.30, field_correlation=10e-3, measurement=_ULTRASOUND,
    ),
    "two-layer": Preset(
        "two-layer",
        "Tissue 4: 40 mm of gelatin, then beef tenderloin; ultrasound measurement; the thin-sample "
        "tip load (Table I) is that of the biological layer",
        (
            LayerSpec("gelatin", 0.0, _K_GELATIN, 3.136, 0.234, 10.0),
            LayerSpec("biological", 0.040, _K_TWO_LAYER_BIO, 1.409, 0.318, 20.0),
        ),
        target_deflection=4e-3, stiffness_cv=0.15, field_cv=0.30, field_correlation=10e-3,
        measurement=_ULTRASOUND, thin_sample_layer=1,
    ),
}


def _layer(spec: LayerSpec, k: float, q: float, b: float, beta: float) -> Layer:
    return Layer(spec.start, k, q, q * math.tan(beta), b, spec.name)


def nominal_tissue(preset: Preset, moduli=None) -> Tissue:
    """The preset's tissue with every property at its nominal value (Q = Q̄)."""
    ks = [ly.foundation_modulus for ly in preset.layers] if moduli is None else list(moduli)
    return Tissue(tuple(_layer(ly, k, ly.tip_load, ly.friction, preset.bevel_angle) for ly, k in zip(preset.layers, ks)))


def _lognormal(rng: np.random.Generator, cv: float, size=None):
    if cv <= 0:
        return np.ones(size) if size is not None else 1.0
    s2 = math.log1p(cv * cv)
    return np.exp(math.sqrt(s2) * rng.standard_normal(size) - 0.5 * s2)


def sample_tissue(preset: Preset, rng: np.random.Generator) -> tuple[Tissue, dict]:
    """One insertion's tissue drawn from the preset (module docstring, Variability).

    Parameters
    ----------
    preset : Preset
    rng : numpy.random.Generator
        The only source of randomness.

    Returns
    -------
    tissue : Tissue
    draws : dict
        The drawn values (JSON-serialisable, SI): per layer ``tip_load``,
        ``axial_tip_force``, ``foundation_modulus``, ``friction``, and the
        random field's rms log-factor.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator")
    k_factor = float(_lognormal(rng, preset.stiffness_cv))
    layers, draws = [], {"layers": []}
    for spec in preset.layers:
        q = float(rng.normal(spec.tip_load, spec.tip_load_std))
        q = max(q, 0.25 * spec.tip_load)
        b = spec.friction * float(_lognormal(rng, preset.friction_cv))
        k = spec.foundation_modulus * k_factor
        ly = _layer(spec, k, q, b, preset.bevel_angle)
        layers.append(ly)
        draws["layers"].append(
            {"name": spec.name, "start_m": spec.start, "tip_load_n": q, "axial_tip_force_n": ly.axial_tip_force,
             "foundation_modulus_n_per_m2": k, "friction_n_per_m": b}
        )
    grid = factor = None
    if preset.field_cv > 0:
        dx = 0.5e-3
        grid = np.arange(0.0, preset.final_depth + 10 * dx, dx)
        # smoothed white noise: Gaussian kernel, σ_kernel = correlation / 2, unit variance after smoothing
        sig = max(preset.field_correlation / 2.0, dx) / dx
        half = int(math.ceil(4 * sig))
        kern = np.exp(-0.5 * (np.arange(-half, half + 1) / sig) ** 2)
        kern /= math.sqrt(np.sum(kern**2))
        noise = rng.standard_normal(grid.size + 2 * half)
        g = np.convolve(noise, kern, mode="valid")
        s2 = math.log1p(preset.field_cv**2)
        factor = np.exp(math.sqrt(s2) * g - 0.5 * s2)
        draws["field_rms_log"] = float(np.std(np.log(factor)))
    tissue = Tissue(tuple(layers), modulus_grid=grid, modulus_factor=factor)
    return tissue, draws


def calibrate_foundation(preset: Preset, settings: SolverSettings | None = None, tol: float = 2e-3) -> list[float]:
    """Foundation moduli that give the preset's target deflection at its final depth.

    One-layer presets: k by a secant root solve on log k of
    v(140 mm; k) = target, started from (R4) with κ = 2·target/d².
    Multi-layer presets: the earlier layers keep their stored moduli and the
    last layer's modulus is solved for.

    Returns
    -------
    list of float
        N/m², one per layer.
    """
    ks = [ly.foundation_modulus for ly in preset.layers]
    d_end, target = preset.final_depth, preset.target_deflection
    last = preset.layers[-1]
    ei = preset.needle.flexural_rigidity

    def defl(log_k):
        trial = ks[:-1] + [math.exp(log_k)]
        ins = simulate_insertion(preset.needle, nominal_tissue(preset, trial), [d_end], settings=settings)
        return float(ins.tip_lateral[-1])

    u0 = math.log(foundation_for_curvature(last.tip_load, 2.0 * target / d_end**2, ei))
    u1 = u0 + 0.5
    f0, f1 = defl(u0) - target, defl(u1) - target
    for _ in range(30):
        if abs(f1) < tol * target:
            break
        # deflection ∝ k^(-1/4) to first order: a secant step on log k
        u0, u1, f0 = u1, u1 - f1 * (u1 - u0) / (f1 - f0), f1
        f1 = defl(u1) - target
    ks[-1] = math.exp(u1)
    return ks


def _main() -> None:  # pragma: no cover - prints the calibration used for the stored moduli
    for name, preset in PRESETS.items():
        ks = calibrate_foundation(preset)
        print(name, ", ".join(f"{k:.3g}" for k in ks), "N/m²")


if __name__ == "__main__":  # pragma: no cover
    _main()
