"""The needle: geometry and flexural rigidity (Rossa et al., §II-C).

All quantities are SI: metres, pascals, N·m².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._checks import check_in_range

__all__ = ["Needle", "GAUGE_DIAMETERS_MM", "MATERIAL_MODULI_PA", "PAPER_NEEDLE"]

#: Nominal outer and inner diameters (mm) of regular-wall hypodermic tubing by
#: gauge. Outer diameters are the Stubs iron-wire gauge sizes that ISO 9626:2016
#: ("Stainless steel needle tubing for the manufacture of medical devices",
#: Table 1) brackets with its tolerance ranges for each designated metric size;
#: inner diameters are the nominal regular-wall bores of the same tables.
GAUGE_DIAMETERS_MM: dict[int, tuple[float, float]] = {
    16: (1.651, 1.194),
    17: (1.473, 1.067),
    18: (1.270, 0.838),
    19: (1.067, 0.686),
    20: (0.908, 0.603),
    21: (0.819, 0.514),
    22: (0.718, 0.413),
    23: (0.641, 0.337),
    24: (0.565, 0.311),
    25: (0.514, 0.260),
}

#: Young's moduli (Pa) of common needle materials. ``stainless`` is the value the
#: Rossa et al. use for its 18 G brachytherapy needle (200 GPa); ``nitinol`` is the
#: austenite modulus of superelastic NiTi, a linear-elastic approximation only.
MATERIAL_MODULI_PA: dict[str, float] = {
    "stainless": 200e9,
    "nitinol": 75e9,
}


#: Ranges accepted for the needle's fields: wide enough for every medical
#: needle and guide wire, narrow enough that I and EI stay far from
#: floating-point underflow and overflow.
MAX_LENGTH = 10.0  # m
MIN_RADIUS, MAX_RADIUS = 1e-6, 0.05  # m
MAX_MODULUS = 1e13  # Pa


@dataclass(frozen=True)
class Needle:
    """A straight tubular needle.

    Parameters
    ----------
    length : float
        Needle length from the clamp (needle base) to the tip, m, in (0, 10].
    youngs_modulus : float
        Young's modulus E, Pa, in (0, 1e13].
    outer_radius : float
        Outer radius r_out, m, in [1e-6, 0.05].
    inner_radius : float, optional
        Inner (bore) radius r_in, m; 0 for a solid wire. Must be < outer_radius.

    Examples
    --------
    The paper's 18 G brachytherapy needle:

    >>> n = Needle(0.2, 200e9, 0.635e-3, 0.5e-3)
    >>> f"{n.second_moment:.3e}"
    '7.861e-14'
    """

    length: float
    youngs_modulus: float
    outer_radius: float
    inner_radius: float = 0.0

    def __post_init__(self):
        check_in_range("length", self.length, 0.0, MAX_LENGTH, "m")
        check_in_range("youngs_modulus", self.youngs_modulus, 0.0, MAX_MODULUS, "Pa")
        check_in_range("outer_radius", self.outer_radius, MIN_RADIUS, MAX_RADIUS, "m", closed_low=True)
        r_in = float(self.inner_radius)
        if not math.isfinite(r_in) or r_in < 0 or r_in >= self.outer_radius:
            raise ValueError(
                f"inner_radius must be in [0, outer_radius={self.outer_radius:g}) m (got {self.inner_radius!r})"
            )

    @property
    def second_moment(self) -> float:
        """Second moment of area I = π(r_out⁴ − r_in⁴)/4, m⁴ (Rossa et al., §II-C)."""
        return math.pi * (self.outer_radius**4 - self.inner_radius**4) / 4.0

    @property
    def flexural_rigidity(self) -> float:
        """Flexural rigidity EI, N·m²."""
        return self.youngs_modulus * self.second_moment

    @classmethod
    def from_gauge(
        cls,
        gauge: int,
        length: float,
        material: str = "stainless",
        inner_radius: float | None = None,
    ) -> Needle:
        """A needle of a standard gauge.

        Parameters
        ----------
        gauge : int
            Needle gauge, 16–25 (see :data:`GAUGE_DIAMETERS_MM`, which cites
            the source of the diameters: ISO 9626:2016 / Stubs gauge).
        length : float
            Needle length, m.
        material : {"stainless", "nitinol"}
            Selects Young's modulus from :data:`MATERIAL_MODULI_PA`.
        inner_radius : float, optional
            Bore radius, m, overriding the regular-wall bore (thin-wall
            brachytherapy needles have larger bores: the paper's 18 G needle
            has r_in = 0.5 mm).
        """
        if gauge not in GAUGE_DIAMETERS_MM:
            lo, hi = min(GAUGE_DIAMETERS_MM), max(GAUGE_DIAMETERS_MM)
            raise ValueError(f"gauge must be an integer in [{lo}, {hi}] (got {gauge!r})")
        if material not in MATERIAL_MODULI_PA:
            raise ValueError(f"material must be one of {sorted(MATERIAL_MODULI_PA)} (got {material!r})")
        od_mm, id_mm = GAUGE_DIAMETERS_MM[gauge]
        r_in = id_mm / 2e3 if inner_radius is None else inner_radius
        return cls(length, MATERIAL_MODULI_PA[material], od_mm / 2e3, r_in)


#: The 18 G brachytherapy needle of the papers: E = 200 GPa, r_out = 0.635 mm and a
#: thin wall with r_in = 0.5 mm (I = 7.86e-14 m⁴, Rossa et al. §VI-A), L = 200 mm
#: (Lehmann et al. §IV). The one copy of these numbers in the package, tests,
#: benchmarks and docs scripts.
PAPER_NEEDLE = Needle(0.2, 200e9, 0.635e-3, 0.5e-3)
