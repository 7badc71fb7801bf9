"""Input checks shared by the library and the CLI.

Every check raises :class:`ValueError` with one line that names the field and
the allowed range, so the CLI can print it as is.
"""

from __future__ import annotations

import math

import numpy as np


def _shown(value) -> str:
    """``value`` for an error message: numbers as plain numbers (not ``np.float64(...)``)."""
    if isinstance(value, (bool, np.bool_)):
        return repr(value)
    if isinstance(value, (int, float, np.integer, np.floating)):
        return f"{float(value):g}"
    return repr(value)


def _as_float(name: str, value, want: str = "") -> float:
    """``value`` as a finite float; the error names the allowed values ``want`` (e.g. "> 0 m")."""
    what = f"a number {want}" if want else "a number"
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {what} (got {_shown(value)})") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be {'finite' if not want else 'a finite number ' + want} (got {_shown(value)})")
    return x


class LengthError(ValueError):
    """A one-line :class:`ValueError` whose lengths the caller can say in its own unit.

    ``template`` names the lengths as ``{name}`` fields and the unit as
    ``{unit}``; ``str(error)`` says them in m, :meth:`say` in any unit (the CLI
    says mm, with its flag names put in by :func:`needlebend.cli.common.reword`).
    """

    def __init__(self, template: str, **lengths: float):
        self.template, self.lengths = template, lengths
        super().__init__(self.say())

    def say(self, scale: float = 1.0, unit: str = "m") -> str:
        """The message with every length times ``scale``, in ``unit`` (6 significant digits)."""
        return self.template.format(unit=unit, **{k: f"{v * scale:g}" for k, v in self.lengths.items()})


def check_positive(name: str, value, unit: str = "") -> float:
    """Return ``value`` as a float, or raise if it is not finite and > 0."""
    x = _as_float(name, value, f"> 0{' ' + unit if unit else ''}")
    if x <= 0:
        raise ValueError(f"{name} must be > 0{' ' + unit if unit else ''} (got {_shown(value)})")
    return x


def check_in_range(name: str, value, lo: float, hi: float, unit: str = "", closed_low: bool = False) -> float:
    """Return ``value`` as a float, or raise unless lo < value <= hi (lo <= value if ``closed_low``)."""
    u = f" {unit}" if unit else ""
    want = f"in {'[' if closed_low else '('}{lo:g}, {hi:g}]{u}"
    x = _as_float(name, value, want)
    if not ((x >= lo if closed_low else x > lo) and x <= hi):
        raise ValueError(f"{name} must be {want} (got {_shown(value)})")
    return x


def check_nonnegative(name: str, value, unit: str = "") -> float:
    """Return ``value`` as a float, or raise if it is not finite and >= 0."""
    x = _as_float(name, value, f">= 0{' ' + unit if unit else ''}")
    if x < 0:
        raise ValueError(f"{name} must be >= 0{' ' + unit if unit else ''} (got {_shown(value)})")
    return x


def check_finite(name: str, value) -> float:
    """Return ``value`` as a float, or raise if it is not finite."""
    return _as_float(name, value)


def check_range_array(name: str, values, lo: float, hi: float, unit: str = "") -> np.ndarray:
    """Return ``values`` as a float array, or raise unless every entry is in [lo, hi]."""
    arr = np.asarray(values, dtype=float)
    u = f" {unit}" if unit else ""
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, in [{lo:g}, {hi:g}]{u}")
    if arr.size and (arr.min() < lo or arr.max() > hi):
        bad = arr[(arr < lo) | (arr > hi)].flat[0]
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}]{u} (got {bad:g})")
    return arr


def readonly(values, dtype=None) -> np.ndarray:
    """``values`` as a read-only array view (the caller's own array stays writeable).

    The one way the frozen dataclasses' factories make their array fields.
    """
    v = np.asarray(values, dtype=dtype).view()
    v.setflags(write=False)
    return v


def check_readonly_array(name: str, value, kind: str, ndim: int, make: str) -> None:
    """ValueError unless ``value`` is a read-only ndarray of dtype kind ``kind`` ("f", "b"; "" any) and ``ndim`` dims.

    For the ``__post_init__`` of a frozen dataclass that validates and never
    rewrites itself: the error says which factory ``make`` normalises the input.
    """
    if not (isinstance(value, np.ndarray) and (not kind or value.dtype.kind == kind) and value.ndim == ndim
            and not value.flags.writeable):
        kinds = {"": "", "f": " float", "b": " bool"}
        got = f"a writeable {value.dtype} array" if isinstance(value, np.ndarray) and value.flags.writeable else (
            f"{value.dtype} array of {value.ndim} dims" if isinstance(value, np.ndarray) else type(value).__name__)
        raise ValueError(f"{name} must be a read-only {ndim}-D{kinds.get(kind, ' ' + kind)} array (got {got}); "
                         f"build with {make}")


def check_output_folder(name: str, path, *, force: bool = False, create: bool = True, inputs=()):
    """Return ``path`` as a :class:`~pathlib.Path` to a folder that exists, after checking it may be written into.

    The one rule for every output folder: a new folder, or an empty one, or
    any existing folder with ``force=True``; never a file, never one of the
    ``inputs`` (e.g. the dataset being read) or a folder inside one. With ``create`` the
    folder (and its parents) is created here, before any work.

    Raises
    ------
    ValueError
        ``path`` is empty (``""`` is not a folder name), or is or lies inside one of ``inputs``.
    FileExistsError
        ``path`` is a file, or a folder that is not empty and ``force`` is False.
    OSError
        The folder cannot be created.
    """
    from pathlib import Path

    if str(path).strip() == "":
        raise ValueError(f"{name} must be a folder path (got {str(path)!r})")
    out = Path(path)
    for src in inputs:
        there, it = Path(src).resolve(), out.resolve()
        if it == there or there in it.parents:
            raise ValueError(f"{name} {str(path)!r} must not be the input dataset {str(src)!r} or a folder inside it")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{name} {str(path)!r} exists and is not a folder")
    if out.is_dir() and not force and any(out.iterdir()):
        raise FileExistsError(f"{name} {str(path)!r} exists and is not empty; pass force=True to write into it")
    if create:
        out.mkdir(parents=True, exist_ok=True)
    return out
