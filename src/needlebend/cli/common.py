"""Pieces shared by the command-line modules: number types, library errors, output files, the needle options.

One number-parsing family for every command: :class:`Number` and
:class:`Integer` are click parameter types, so ``--help`` shows FLOAT or
INTEGER and a bad value is refused while the options are parsed. Every refusal
is a :class:`click.UsageError` with one line ``<flag> must be ... (got ...)``;
the entry point (:func:`needlebend.cli.main`) prints it as ``error: ...`` and
exits with code 2.

The library names its own parameters (``tip_load must be ...``);
:func:`library` runs a library call and re-words its one-line
:class:`ValueError` with the command's flag names.

Only click is imported here at module level: the command modules import what
they use, so ``needlebend --version`` starts at once.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import click


# ---------------------------------------------------------------------- numbers
def _shown(value) -> str:
    """A refused value for the message: numbers as typed (``-5``, ``inf``), anything else quoted (``'abc'``)."""
    if isinstance(value, str):
        try:
            float(value)
        except ValueError:
            return repr(value)
        return value.strip()
    return f"{value:g}" if isinstance(value, float) else repr(value)


def _flag(param) -> str:
    if param is None:
        return "value"
    if isinstance(param, click.Option):
        return max(param.opts, key=len)
    return param.human_readable_name


class Number(click.ParamType):
    """A finite float, optionally in a range: ``lo < x <= hi`` (``lo <= x`` if ``closed_low``, ``x < hi`` if ``open_high``).

    ``positive`` is ``lo = 0`` (open), ``nonneg`` is ``lo = 0`` (closed).
    """

    name = "float"

    def __init__(self, lo=None, hi=None, *, unit: str = "", closed_low: bool = False, open_high: bool = False,
                 positive: bool = False, nonneg: bool = False):
        if positive or nonneg:
            lo, closed_low = 0.0, nonneg
        self.lo, self.hi, self.unit = lo, hi, unit
        self.closed_low, self.open_high = closed_low, open_high

    def want(self) -> str:
        """The allowed values, as the error message says them."""
        u = f" {self.unit}" if self.unit else ""
        if self.lo is None and self.hi is None:
            return f"a finite number{' of' + u if u else ''}"
        if self.hi is None:
            return f"a finite number {'>=' if self.closed_low else '>'} {self.lo:g}{u}"
        if self.lo is None:
            return f"a finite number {'<' if self.open_high else '<='} {self.hi:g}{u}"
        return f"in {'[' if self.closed_low else '('}{self.lo:g}, {self.hi:g}{')' if self.open_high else ']'}{u}"

    def check(self, x: float) -> bool:
        if not math.isfinite(x):
            return False
        if self.lo is not None and (x < self.lo or (x == self.lo and not self.closed_low)):
            return False
        return self.hi is None or x < self.hi or (x == self.hi and not self.open_high)

    def convert(self, value, param, ctx):
        try:
            x = float(value)
        except (TypeError, ValueError):
            x = math.nan
        if not self.check(x):
            raise click.UsageError(f"{_flag(param)} must be {self.want()} (got {_shown(value)})", ctx)
        return x


class Integer(click.ParamType):
    """An integer in ``[lo, hi]`` (``hi`` None: no upper bound)."""

    name = "integer"

    def __init__(self, lo: int | None = None, hi: int | None = None):
        self.lo, self.hi = lo, hi

    def convert(self, value, param, ctx):
        if self.lo is not None and self.hi is not None:
            rng = f"in [{self.lo}, {self.hi}]"
        elif self.lo is not None:
            rng = f">= {self.lo}"
        else:
            rng = ""
        try:
            x = value if isinstance(value, int) and not isinstance(value, bool) else int(str(value).strip())
        except ValueError:
            raise click.UsageError(f"{_flag(param)} must be an integer {rng} (got {_shown(value)})".replace("  ", " "),
                                   ctx) from None
        if (self.lo is not None and x < self.lo) or (self.hi is not None and x > self.hi):
            raise click.UsageError(f"{_flag(param)} must be {rng} (got {_shown(value)})", ctx)
        return x


#: Any finite float (the number type of an option without a range of its own).
FLOAT = Number()


def parse_numbers(name: str, text: str | None, counts=(2,), *, layout: str, sep: str = ",") -> tuple[float, ...] | None:
    """``text`` as finite numbers separated by ``sep``, as many as one of ``counts`` (None stays None).

    A usage error names ``name``: ``must be <layout> (got ...)`` when it does not parse or has the
    wrong count, ``must be finite (got ...)`` for NaN or infinity.
    """
    if text is None:
        return None
    try:
        vals = tuple(float(p) for p in text.split(sep))
    except ValueError:
        vals = ()
    if len(vals) not in counts:
        raise click.UsageError(f"{name} must be {layout} (got {text!r})")
    if not all(math.isfinite(v) for v in vals):
        raise click.UsageError(f"{name} must be finite (got {text!r})")
    return vals


def parse_pair(name: str, text: str, sep: str = ":", what: str = "A:B") -> tuple[float, float]:
    """Two finite numbers ``A<sep>B``, or a usage error naming ``name`` and the layout ``what``."""
    return parse_numbers(name, text, (2,), layout=what, sep=sep)


def finite(name: str, value: float | None, positive: bool = False, nonneg: bool = False):
    """``value`` unchanged, or a usage error if it is not finite (and > 0 / >= 0)."""
    if value is None:
        return None
    if not Number(positive=positive, nonneg=nonneg).check(value):
        want = Number(positive=positive, nonneg=nonneg).want()
        raise click.UsageError(f"{name} must be {want} (got {value:g})")
    return value


def in_range(name: str, value, lo: float, hi: float, unit: str = "", closed_low: bool = False):
    """``value`` unchanged, or a usage error unless lo < value <= hi (lo <= value if ``closed_low``)."""
    if value is None:
        return None
    t = Number(lo, hi, unit=unit, closed_low=closed_low)
    if not t.check(value):
        raise click.UsageError(f"{name} must be {t.want()} (got {value:g})")
    return value


# ---------------------------------------------------------------------- library errors
def library(fn, names: dict[str, str] | None = None):
    """Run ``fn()``; a library :class:`ValueError` becomes a one-line usage error.

    ``names`` maps the library's parameter names to the command's flags
    (``{"tip_load": "--tip-load-n"}``): a message that starts with a mapped
    name, or says ``name=...``, is re-worded with the flag.
    """
    try:
        return fn()
    except ValueError as exc:
        raise click.UsageError(reword(str(exc).splitlines()[0], names)) from None


def reword(message: str, names: dict[str, str] | None = None) -> str:
    """``message`` with the library parameter names in ``names`` replaced by their flags.

    Whole words only (``tip_load`` is not ``tip_loads``); ``force=True`` becomes ``--force``.
    """
    for param, flag in (names or {}).items():
        message = re.sub(rf"(?<![\w-]){re.escape(param)}(=True)?(?![\w])", flag, message)
    return message


# ---------------------------------------------------------------------- JSON
def json_value(obj, digits: int = 15):
    """``obj`` ready for JSON: floats to ``digits`` significant digits (0.1 + 0.2 prints 0.3), NaN/inf as null."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, float):
        if not math.isfinite(obj):
            return None
        r = float(f"{obj:.{digits}g}")
        return r if math.isfinite(r) else obj  # rounding up past the largest float keeps the value
    if isinstance(obj, dict):
        return {k: json_value(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_value(v, digits) for v in obj]
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return json_value(obj.tolist(), digits)
    return obj


def emit_json(obj) -> None:
    """Print ``obj`` as one JSON line (floats rounded by :func:`json_value`)."""
    click.echo(json.dumps(json_value(obj)))


def plural(n: int, word: str, many: str | None = None) -> str:
    """``"1 insertion"``, ``"2 insertions"``."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


# ---------------------------------------------------------------------- needle and model options
def needle_options(f):
    """Decorator adding --gauge, --length-mm, --r-out-mm, --r-in-mm, --youngs-gpa, --material."""
    from ..model.needle import GAUGE_DIAMETERS_MM, MATERIAL_MODULI_PA

    lo, hi = min(GAUGE_DIAMETERS_MM), max(GAUGE_DIAMETERS_MM)
    opts = [
        click.option("--gauge", type=Integer(lo, hi), help=f"Needle gauge, {lo}–{hi}."),
        click.option("--length-mm", type=Number(0.0, 1e4, unit="mm"), default=200.0, show_default=True,
                     help="Needle length, mm."),
        click.option("--r-out-mm", type=Number(1e-3, 50.0, unit="mm", closed_low=True),
                     help="Outer radius, mm (instead of --gauge)."),
        click.option("--r-in-mm", type=Number(nonneg=True, unit="mm"),
                     help="Inner radius, mm (0 for a solid wire; default with --gauge: regular wall)."),
        click.option("--youngs-gpa", type=Number(0.0, 1e4, unit="GPa"), help="Young's modulus, GPa (default: the material's)."),
        click.option("--material", type=click.Choice(sorted(MATERIAL_MODULI_PA)), default="stainless", show_default=True,
                     help="Needle material (sets the modulus)."),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def build_needle(gauge, length_mm, r_out_mm, r_in_mm, youngs_gpa, material):
    """The needle from :func:`needle_options` (mm, GPa in; SI out)."""
    from ..model.needle import GAUGE_DIAMETERS_MM, MATERIAL_MODULI_PA, Needle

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


#: The model's n_links range (:data:`needlebend.model.lumped.N_LINKS_RANGE`), as a click type.
def n_links_type() -> Integer:
    from ..model.lumped import N_LINKS_RANGE

    return Integer(*N_LINKS_RANGE)


def n_links_option(f):
    """Decorator adding ``--n-links`` (the model's range)."""
    return click.option("--n-links", type=n_links_type(), default=50, show_default=True,
                        help="Number of rigid links of the lumped model.")(f)


# ---------------------------------------------------------------------- output files and folders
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


def output_folder(option: str, path, force: bool, inputs=()) -> Path:
    """A folder the command will write into, checked and created before any work.

    The rule (a new or empty folder, or ``force``) is
    :func:`needlebend._checks.check_output_folder`; its error is re-worded with ``option`` and ``--force``.
    """
    from .._checks import check_output_folder

    try:
        return check_output_folder(option, path, force=force, inputs=inputs)
    except (FileExistsError, ValueError) as exc:
        raise click.UsageError(reword(str(exc), {"force=True": "--force"})) from None
    except OSError as exc:
        raise click.UsageError(f"{option} {str(path)!r}: cannot create the folder ({exc.strerror or exc})") from None
