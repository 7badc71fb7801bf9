"""Needle geometry, rigidity, gauge table and input validation."""

from __future__ import annotations

import dataclasses
import math

import pytest

from needlebend import Needle
from needlebend.model.needle import GAUGE_DIAMETERS_MM

INCH = 25.4e-3  # m

#: Nominal regular-wall hypodermic tubing (outer, inner diameter) in inches, from
#: the needle gauge comparison chart (Wikipedia, "Needle gauge comparison
#: chart", Birmingham/Stubs gauge). Written in inches on purpose: an independent
#: transcription of the source, not a copy of the package's mm table.
GAUGE_TABLE_INCH = {
    16: (0.065, 0.047),
    17: (0.058, 0.042),
    18: (0.050, 0.033),
    19: (0.042, 0.027),
    20: (0.03575, 0.02375),
    21: (0.03225, 0.02025),
    22: (0.02825, 0.01625),
    23: (0.02525, 0.01325),
    24: (0.02225, 0.01225),
    25: (0.02025, 0.01025),
}


def test_seed_18g_second_moment_and_rigidity(paper_needle):
    # Rossa et al. §II-C: I = π(r2⁴ − r1⁴)/4 = 7.86e-14 m⁴
    expected_i = math.pi * (0.635e-3**4 - 0.5e-3**4) / 4
    assert paper_needle.second_moment == pytest.approx(expected_i, rel=1e-14)
    assert abs(paper_needle.second_moment - 7.861e-14) < 0.0005e-14  # 7.861e-14 to 4 figures
    assert paper_needle.flexural_rigidity == pytest.approx(200e9 * expected_i, rel=1e-14)
    assert paper_needle.flexural_rigidity == pytest.approx(0.015722, rel=1e-4)


def test_seed_solid_wire():
    # Rossa et al. §II-C: solid wire r = 0.5 mm → I = 4.91e-14 m⁴
    wire = Needle(0.226, 200e9, 0.5e-3)
    assert wire.inner_radius == 0.0
    assert wire.second_moment == pytest.approx(math.pi * 0.5e-3**4 / 4, rel=1e-14)
    assert abs(wire.second_moment - 4.91e-14) < 0.005e-14


def test_needle_is_frozen(paper_needle):
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper_needle.length = 0.3  # type: ignore[misc]


@pytest.mark.parametrize("gauge", sorted(GAUGE_TABLE_INCH))
def test_from_gauge_matches_published_chart(gauge):
    od_in, id_in = GAUGE_TABLE_INCH[gauge]
    n = Needle.from_gauge(gauge, length=0.15)
    # the chart's mm columns are rounded to ~1 µm
    assert 2 * n.outer_radius == pytest.approx(od_in * INCH, abs=1.5e-6)
    assert 2 * n.inner_radius == pytest.approx(id_in * INCH, abs=1.5e-6)
    assert n.length == 0.15
    assert n.youngs_modulus == 200e9  # stainless, as in the paper
    assert n.second_moment == pytest.approx(math.pi * (n.outer_radius**4 - n.inner_radius**4) / 4, rel=1e-14)


def test_gauge_table_covers_16_to_25_and_is_ordered():
    assert set(range(16, 26)) <= set(GAUGE_DIAMETERS_MM)
    gauges = sorted(GAUGE_DIAMETERS_MM)
    ods = [GAUGE_DIAMETERS_MM[g][0] for g in gauges]
    assert all(a > b for a, b in zip(ods, ods[1:])), "outer diameter must fall as the gauge rises"
    assert all(0 < i < o for o, i in GAUGE_DIAMETERS_MM.values())


def test_from_gauge_reproduces_seed_needle_with_explicit_bore(paper_needle):
    n = Needle.from_gauge(18, length=0.2, inner_radius=0.5e-3)
    assert n.outer_radius == pytest.approx(0.635e-3, rel=1e-12)
    assert n.second_moment == pytest.approx(paper_needle.second_moment, rel=1e-12)


def test_from_gauge_material():
    steel = Needle.from_gauge(20, length=0.1, material="stainless")
    niti = Needle.from_gauge(20, length=0.1, material="nitinol")
    assert niti.second_moment == steel.second_moment
    assert niti.youngs_modulus < steel.youngs_modulus
    assert niti.flexural_rigidity / steel.flexural_rigidity == pytest.approx(niti.youngs_modulus / 200e9)


@pytest.mark.parametrize("gauge", [15, 26, 0, -18, 18.5, "18", None])
def test_from_gauge_unknown_gauge(gauge):
    with pytest.raises(ValueError, match="gauge"):
        Needle.from_gauge(gauge, length=0.2)


@pytest.mark.parametrize("material", ["titanium", "", "Stainless"])
def test_from_gauge_unknown_material(material):
    with pytest.raises(ValueError, match="material"):
        Needle.from_gauge(18, length=0.2, material=material)


@pytest.mark.parametrize("length", [0.0, -0.1, math.nan, math.inf, -math.inf, "abc", None])
def test_bad_length(length):
    with pytest.raises(ValueError, match="length"):
        Needle(length, 200e9, 0.635e-3, 0.5e-3)


def test_from_gauge_bad_length():
    with pytest.raises(ValueError, match="length"):
        Needle.from_gauge(18, length=0.0)


@pytest.mark.parametrize("e", [0.0, -200e9, math.nan, math.inf])
def test_bad_modulus(e):
    with pytest.raises(ValueError, match="youngs_modulus"):
        Needle(0.2, e, 0.635e-3, 0.5e-3)


@pytest.mark.parametrize("r_out", [0.0, -1e-3, math.nan, math.inf])
def test_bad_outer_radius(r_out):
    with pytest.raises(ValueError, match="outer_radius"):
        Needle(0.2, 200e9, r_out, 0.0)


@pytest.mark.parametrize("r_in", [0.635e-3, 0.7e-3, -1e-4, math.nan, math.inf])
def test_bad_inner_radius(r_in):
    with pytest.raises(ValueError, match="inner_radius"):
        Needle(0.2, 200e9, 0.635e-3, r_in)


def test_from_gauge_bad_inner_radius():
    with pytest.raises(ValueError, match="inner_radius"):
        Needle.from_gauge(18, length=0.2, inner_radius=1.0e-3)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(length=11.0), "length"),
        (dict(outer_radius=1e-300), "outer_radius"),
        (dict(outer_radius=0.06), "outer_radius"),
        (dict(youngs_modulus=1e300), "youngs_modulus"),
    ],
)
def test_implausible_magnitudes_are_refused(kwargs, field):
    args = dict(length=0.2, youngs_modulus=200e9, outer_radius=0.635e-3, inner_radius=0.0) | kwargs
    with pytest.raises(ValueError, match=field):
        Needle(**args)
