"""Pieces shared by the command-line modules: number checks, output files and the needle options.

Every check raises :class:`click.UsageError` with one line naming the option and
its allowed range; the entry point (:func:`needlebend.cli.main`) prints it as
``error: ...`` and exits with code 2.
"""

from __future__ import annotations

import math
from pathlib import Path

import click

from ..model.needle import GAUGE_DIAMETERS_MM, MATERIAL_MODULI_PA, Needle


def finite(name: str, value: float | None, positive: bool = False, nonneg: bool = False):
    """``value`` unchanged, or a usage error if it is not finite (and > 0 / >= 0)."""
    if value is None:
        return None
    if not math.isfinite(value):
        want = " > 0" if positive else " >= 0" if nonneg else ""
        raise click.UsageError(f"{name} must be a finite number{want} (got {value})")
    if positive and value <= 0:
        raise click.UsageError(f"{name} must be > 0 (got {value:g})")
    if nonneg and value < 0:
        raise click.UsageError(f"{name} must be >= 0 (got {value:g})")
    return value


def in_range(name: str, value, lo: float, hi: float, unit: str = "", closed_low: bool = False):
    """``value`` unchanged, or a usage error unless lo < value <= hi (lo <= value if ``closed_low``)."""
    if value is None:
        return None
    unit = f" {unit}" if unit else ""
    if not (math.isfinite(value) and (value >= lo if closed_low else value > lo) and value <= hi):
        raise click.UsageError(f"{name} must be in {'[' if closed_low else '('}{lo:g}, {hi:g}]{unit} (got {value:g})")
    return value


def needle_options(f):
    """Decorator adding --gauge, --length-mm, --r-out-mm, --r-in-mm, --youngs-gpa, --material."""
    opts = [
        click.option("--gauge", type=int, help=f"Needle gauge, {min(GAUGE_DIAMETERS_MM)}–{max(GAUGE_DIAMETERS_MM)}."),
        click.option("--length-mm", type=float, default=200.0, show_default=True, help="Needle length, mm."),
        click.option("--r-out-mm", type=float, help="Outer radius, mm (instead of --gauge)."),
        click.option("--r-in-mm", type=float, help="Inner radius, mm (0 for a solid wire; default with --gauge: regular wall)."),
        click.option("--youngs-gpa", type=float, help="Young's modulus, GPa (default: the material's)."),
        click.option(
            "--material", type=click.Choice(sorted(MATERIAL_MODULI_PA)), default="stainless", show_default=True
        ),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def build_needle(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material) -> Needle:
    """The needle from :func:`needle_options` (mm, GPa in; SI out)."""
    in_range("--length-mm", length_mm, 0.0, 1e4, "mm")
    in_range("--r-out-mm", r_out_mm, 1e-3, 50.0, "mm", closed_low=True)
    finite("--r-in-mm", r_in_mm, nonneg=True)
    in_range("--youngs-gpa", youngs_gpa, 0.0, 1e4, "GPa")
    if gauge is not None and r_out_mm is not None:
        raise click.UsageError("--gauge and --r-out-mm must not be given together (got both)")
    if gauge is None and r_out_mm is None:
        raise click.UsageError("--gauge (e.g. 18) or --r-out-mm must be given (got neither)")
    if gauge is not None and gauge not in GAUGE_DIAMETERS_MM:
        lo, hi = min(GAUGE_DIAMETERS_MM), max(GAUGE_DIAMETERS_MM)
        raise click.UsageError(f"--gauge must be in [{lo}, {hi}] (got {gauge})")
    length = length_mm / 1e3
    if gauge is not None:
        r_out = GAUGE_DIAMETERS_MM[gauge][0] / 2
        if r_in_mm is not None and r_in_mm >= r_out:
            raise click.UsageError(f"--r-in-mm must be in [0, {r_out:g}) mm, the outer radius of {gauge} G (got {r_in_mm:g})")
        needle = Needle.from_gauge(gauge, length, material, None if r_in_mm is None else r_in_mm / 1e3)
        if youngs_gpa is not None:
            needle = Needle(length, youngs_gpa * 1e9, needle.outer_radius, needle.inner_radius)
        return needle
    r_in = 0.0 if r_in_mm is None else r_in_mm
    if r_in >= r_out_mm:
        raise click.UsageError(f"--r-in-mm must be in [0, --r-out-mm={r_out_mm:g}) mm (got {r_in:g})")
    modulus = MATERIAL_MODULI_PA[material] if youngs_gpa is None else youngs_gpa * 1e9
    return Needle(length, modulus, r_out_mm / 1e3, r_in / 1e3)


#: Figure formats matplotlib writes for every ``--plot``.
PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def output_file(option: str, path, force: bool, suffixes=PLOT_SUFFIXES, inputs=()) -> Path | None:
    """A file the command will write, checked before any work is done (None stays None).

    Refused with one line naming ``option``: a wrong suffix, a directory, one of
    ``inputs`` (never overwritten, even with ``--force``), an existing file
    without ``force``, or a folder that cannot be created (its parents are
    created here).
    """
    if path is None:
        return None
    out = Path(path)
    if suffixes and out.suffix.lower() not in suffixes:
        listed = ", ".join(suffixes[:-1]) + " or " + suffixes[-1] if len(suffixes) > 1 else suffixes[0]
        raise click.UsageError(f"{option} must end in {listed} (got {str(path)!r})")
    if out.is_dir():
        raise click.UsageError(f"{option} must be a file, not a directory (got {str(path)!r})")
    if out.exists() and any(Path(p).exists() and out.resolve() == Path(p).resolve() for p in inputs):
        raise click.UsageError(f"{option} must not be an input file (got {str(path)!r})")
    if out.exists() and not force:
        raise click.UsageError(f"{option} must be a new file, or pass --force to replace it (got existing {str(path)!r})")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = "a part of it is a file" if isinstance(exc, (FileExistsError, NotADirectoryError)) else exc.strerror
        raise click.UsageError(f"{option} must be in a folder that can be created (got {str(path)!r}: {reason})") from None
    return out
