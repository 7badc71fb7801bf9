"""Force/torque and axial-force recordings: CSV readers, tare, smoothing.

CSV layouts
-----------
Comma-separated, one header line, units in the column names. Lines starting
with ``#`` before the header are comments (e.g. metadata) and are skipped;
blank lines are skipped anywhere.

Force/torque recording (the virtual sensor, Lehmann et al.)::

    time_s,depth_mm,force_y_n,moment_x_nm
    0.000,-5.000,0.0012,0.00003
    0.001,-4.980,0.0009,0.00001
    ...

``time_s``
    Time, s, strictly increasing at a steady rate.
``depth_mm``
    Insertion depth of the tip below the tissue surface, mm (the inserted
    length l_in); <= 0 before the tip touches the tissue.
``force_y_n``
    Lateral force F_R at the sensor origin, N, sign as Lehmann et al. eq. (2).
``moment_x_nm``
    Moment M_R at the sensor origin, N·m, sign as Lehmann et al. eq. (1).

Any further columns (``force_x_n``, ``force_z_n``, ``moment_y_nm`` …) are
kept in :attr:`ForceTorqueRecording.extra`, in their file units.

Axial-force recording (tip-load identification, Rossa et al. §V-C)::

    depth_mm,axial_force_n[,time_s]

``depth_mm`` is measured from the entry surface of the thin sample;
``axial_force_n`` is the insertion force along the needle, N, positive when
it resists the insertion.

Other layouts are read with a column mapping: canonical name → header name,
or → (header name, scale) where ``scale`` converts the file's unit to the
canonical one, e.g. ``{"moment_x_nm": ("Mx [N*mm]", 1e-3)}``.

Errors
------
Every problem raises :class:`ValueError` with one line naming the field, the
row and what was expected, in the form ``<column> at row <r> must be …
(got …)``. Rows are counted as a spreadsheet shows them: the first line of
the file is row 1. Checked: missing column, duplicate header names, a row
with the wrong number of fields, a value that is not a number, NaN or
infinite values, time not strictly increasing, a sample rate that varies
wildly (a step outside [median/``max_rate_ratio``, median·``max_rate_ratio``]),
and values whose unit cannot be right (|force| > ``max_force`` N,
|moment| > ``max_moment`` N·m, |depth| > ``max_depth_mm`` mm: a moment of
1e3 "N·m" is a column in N·mm).

Readers never write; :func:`write_csv` refuses to write over the files it is
told to protect (the CLI protects its inputs). Recordings are frozen;
:func:`remove_tare` and :func:`smooth` return new ones.
"""

from __future__ import annotations

import csv
import io
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

__all__ = [
    "AXIAL_COLUMNS",
    "FORCE_TORQUE_COLUMNS",
    "AxialForceRecording",
    "ForceTorqueRecording",
    "Tare",
    "parse_column_mapping",
    "read_axial_force_csv",
    "read_force_torque_csv",
    "remove_tare",
    "tare_skip_note",
    "MIN_TARE_SAMPLES",
    "savgol",
    "smooth",
    "write_csv",
]

#: Canonical columns of a force/torque recording, all required.
FORCE_TORQUE_COLUMNS = ("time_s", "depth_mm", "force_y_n", "moment_x_nm")
#: Canonical columns of an axial-force recording; ``time_s`` is optional.
AXIAL_COLUMNS = ("depth_mm", "axial_force_n", "time_s")

MAX_FORCE_N = 100.0  # the one bound of a plausible force column, N (also the dataset checks')
MAX_MOMENT_NM = 10.0  # ... and of a moment column, N·m
MAX_DEPTH_MM = 1000.0
MAX_RATE_RATIO = 5.0


@dataclass(frozen=True, eq=False)
class ForceTorqueRecording:
    """A force/torque recording at the needle base, SI units.

    Attributes
    ----------
    time : ndarray
        s.
    depth : ndarray
        Inserted length l_in, m (<= 0 before contact).
    force : ndarray
        F_R, N.
    moment : ndarray
        M_R, N·m.
    rows : ndarray of int
        Spreadsheet row of each sample in the source file (for messages).
    extra : dict
        Further numeric columns, header → values in the file's units.
    source : str
        Where it was read from.
    """

    time: np.ndarray
    depth: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    rows: np.ndarray
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)
    source: str = ""

    def __len__(self) -> int:
        return int(self.time.size)

    @property
    def sample_rate(self) -> float:
        """Median sample rate, Hz."""
        return float(1.0 / np.median(np.diff(self.time))) if len(self) > 1 else math.nan


@dataclass(frozen=True, eq=False)
class AxialForceRecording:
    """An axial insertion-force recording through a thin sample, SI units.

    Attributes
    ----------
    depth : ndarray
        Depth of the tip past the entry surface, m.
    force : ndarray
        Axial force, N, positive against the insertion.
    time : ndarray or None
        s, if the file has ``time_s``.
    rows : ndarray of int
        Spreadsheet row of each sample.
    source : str
    """

    depth: np.ndarray
    force: np.ndarray
    time: np.ndarray | None
    rows: np.ndarray
    source: str = ""

    def __len__(self) -> int:
        return int(self.depth.size)


@dataclass(frozen=True)
class Tare:
    """Bias removed by :func:`remove_tare`: the mean over pre-contact samples.

    Attributes
    ----------
    force : float
        N (lateral for force/torque, axial for axial recordings).
    moment : float
        N·m (0 for axial recordings).
    n_samples : int
        Number of samples averaged (0: no tare was removed, see ``note``).
    note : str
        Why the tare was skipped, when it was (too few samples before contact).
    """

    force: float
    moment: float
    n_samples: int
    note: str = ""


# ---------------------------------------------------------------------- parsing
def parse_column_mapping(items: Sequence[str], allowed: Sequence[str]) -> dict[str, tuple[str, float]]:
    """Parse ``CANONICAL=HEADER`` or ``CANONICAL=HEADER*SCALE`` strings (the CLI's ``--column``).

    Parameters
    ----------
    items : sequence of str
        E.g. ``["moment_x_nm=Mx_Nmm*0.001", "force_y_n=Fy"]``.
    allowed : sequence of str
        Canonical names that may be mapped.

    Returns
    -------
    dict
        canonical → (header, scale).
    """
    out: dict[str, tuple[str, float]] = {}
    for item in items:
        key, sep, rest = item.partition("=")
        key = key.strip()
        if not sep or not rest.strip():
            raise ValueError(f"column mapping must be CANONICAL=HEADER or CANONICAL=HEADER*SCALE (got {item!r})")
        if key not in allowed:
            raise ValueError(f"column mapping name must be one of {', '.join(allowed)} (got {key!r})")
        if key in out:
            raise ValueError(f"column mapping must map {key} once (got it twice: {item!r})")
        header, scale = rest.strip(), 1.0
        head, star, tail = header.rpartition("*")
        if star:
            try:
                scale = float(tail)
            except ValueError:
                raise ValueError(f"column mapping scale must be a number after '*' (got {tail!r} in {item!r})") from None
            if not math.isfinite(scale) or scale == 0:
                raise ValueError(f"column mapping scale must be finite and non-zero (got {tail!r} in {item!r})")
            header = head.strip()
        out[key] = (header, scale)
    return out


def _normalise_mapping(columns, canonical):
    mapping = {name: (name, 1.0) for name in canonical}
    for key, value in (columns or {}).items():
        if key not in canonical:
            raise ValueError(f"columns key must be one of {', '.join(canonical)} (got {key!r})")
        if isinstance(value, str):
            mapping[key] = (value, 1.0)
        else:
            header, scale = value
            scale = float(scale)
            if not math.isfinite(scale) or scale == 0:
                raise ValueError(f"columns scale for {key} must be finite and non-zero (got {scale!r})")
            mapping[key] = (str(header), scale)
    return mapping


class _Table:
    """A CSV file's data: the header, the cells (strings, or floats from the fast path) and their row numbers."""

    def __init__(self, name: str, header: list[str], cells, lines):
        self.name, self.header, self.cells, self.lines = name, header, cells, lines

    def __len__(self) -> int:
        return len(self.cells)

    def strings(self, j: int) -> list[str]:
        if isinstance(self.cells, np.ndarray):
            return [repr(float(v)) for v in self.cells[:, j]]
        return [r[j] for r in self.cells]

    def numbers(self, j: int, label: str) -> np.ndarray:
        """Column j as floats, or a one-line error naming ``label`` and the row."""
        if isinstance(self.cells, np.ndarray):
            return self.cells[:, j].copy()
        cells = self.strings(j)
        try:
            return np.array(cells, dtype=float)
        except ValueError:
            for cell, line in zip(cells, self.lines):
                try:
                    float(cell)
                except ValueError:
                    raise ValueError(f"{label} at row {line} must be a number (got {cell.strip()!r})") from None
            raise  # pragma: no cover


def _read_table(path) -> _Table:
    """Header, data rows and their spreadsheet row numbers.

    A file without quoting, comments or blank rows after the header is read
    by :func:`numpy.loadtxt` (about a second for 10⁶ rows); anything else, or
    a file that path refuses, by the :mod:`csv` reader, which gives the
    precise error (the file and the row).
    """
    p = Path(path)
    name = str(p)
    if not p.is_file():
        raise ValueError(f"recording must be an existing file (got {name!r})")
    try:
        with open(p, newline="", encoding="utf-8-sig") as fh:
            text = fh.read()
    except UnicodeDecodeError as exc:
        raise ValueError(f"{name} must be UTF-8 text (got {exc.reason} at byte {exc.start})") from None
    fast = _fast_table(name, text)
    return fast if fast is not None else _csv_table(name, text)


def _fast_table(name: str, text: str):
    """The :func:`numpy.loadtxt` path of :func:`_read_table`; None when the file needs the csv reader."""
    pos, line_no = 0, 0
    while True:  # the header: the first line that is neither blank nor a comment
        end = text.find("\n", pos)
        line = text[pos:] if end < 0 else text[pos:end]
        line_no += 1
        if line.strip(" \t\r,") and not line.lstrip().startswith("#"):
            break
        if end < 0:
            return None
        pos = end + 1
    if '"' in line or end < 0:
        return None
    body = text[end + 1:].replace("\r\n", "\n").rstrip("\n")
    if not body.strip() or '"' in body or "\n\n" in body:
        return None
    header = [h.strip() for h in line.rstrip("\r").split(",")]
    if len(set(header)) != len(header):
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cells = np.loadtxt(io.StringIO(body), delimiter=",", dtype=float, ndmin=2, comments=None)
    except (ValueError, IndexError):
        return None
    if cells.shape != (body.count("\n") + 1, len(header)):  # every line one row: the row numbers hold
        return None
    return _Table(name, header, cells, np.arange(line_no + 1, line_no + 1 + cells.shape[0]))


def _csv_table(name: str, text: str) -> _Table:
    """The :mod:`csv` path of :func:`_read_table`: every row checked, errors naming the file and row."""
    reader = csv.reader(io.StringIO(text))
    header = None
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        for rec in reader:
            if not rec or all(not cell.strip() for cell in rec):
                continue
            if header is None:
                if rec[0].lstrip().startswith("#"):
                    continue
                header = [h.strip() for h in rec]
                continue
            rows.append(rec)
            lines.append(reader.line_num)
    except csv.Error as exc:  # e.g. a cell beyond the csv module's field size limit
        raise ValueError(f"{name} row {reader.line_num} must be a valid CSV row (got {exc})") from None
    if header is None:
        raise ValueError(f"{name} must have a header line (got an empty file)")
    seen = set()
    for h in header:
        if h in seen:
            raise ValueError(f"{name} header must name each column once (got {h!r} twice)")
        seen.add(h)
    width = len(header)
    for rec, line in zip(rows, lines):
        if len(rec) != width:
            raise ValueError(f"{name} row {line} must have {width} fields like the header (got {len(rec)})")
    return _Table(name, header, rows, lines)


def _column(table: _Table, canonical, file_col, scale, required=True):
    header, lines = table.header, table.lines
    if file_col not in header:
        if not required:
            return None
        mapped = f" (mapped from {canonical})" if file_col != canonical else ""
        raise ValueError(
            f"column {file_col}{mapped} must be in the header of {table.name} (got {', '.join(header) or 'nothing'})"
        )
    j = header.index(file_col)
    values = table.numbers(j, file_col)
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{file_col} at row {lines[i]} must be a finite number (got {table.strings(j)[i].strip()!r})"
        )
    return values * scale


def _check_bound(label, unit, values, lines, limit, hint):
    over = np.abs(values) > limit
    if over.any():
        i = int(np.flatnonzero(over)[0])
        raise ValueError(
            f"{label} at row {lines[i]} must be within ±{limit:g} {unit} (got {values[i]:g}; {hint})"
        )


def _check_time(label, t, lines, max_rate_ratio):
    if t.size < 2:
        return
    dt = np.diff(t)
    nonpos = dt <= 0
    if nonpos.any():
        i = int(np.flatnonzero(nonpos)[0]) + 1
        raise ValueError(f"{label} at row {lines[i]} must increase strictly (got {t[i]:g} after {t[i - 1]:g})")
    med = float(np.median(dt))
    ratio = _check_ratio(max_rate_ratio)
    odd = (dt > med * ratio) | (dt < med / ratio)
    if odd.any():
        i = int(np.flatnonzero(odd)[0]) + 1
        raise ValueError(
            f"{label} at row {lines[i]} must keep a steady sample rate, steps within ×{ratio:g} of the "
            f"median {med:.3g} s (got a step of {dt[i - 1]:.3g} s)"
        )


def _check_ratio(value) -> float:
    r = float(value)
    if not math.isfinite(r) or r <= 1:
        raise ValueError(f"max_rate_ratio must be > 1 (got {value!r})")
    return r


def read_force_torque_csv(
    path,
    *,
    columns: Mapping[str, str | tuple[str, float]] | None = None,
    max_force: float = MAX_FORCE_N,
    max_moment: float = MAX_MOMENT_NM,
    max_depth_mm: float = MAX_DEPTH_MM,
    max_rate_ratio: float = MAX_RATE_RATIO,
) -> ForceTorqueRecording:
    """Read a force/torque recording (layout in the module docstring).

    Parameters
    ----------
    path : str or path-like
    columns : mapping, optional
        Canonical name (``time_s``, ``depth_mm``, ``force_y_n``,
        ``moment_x_nm``) → header name, or → (header name, scale to the
        canonical unit).
    max_force, max_moment, max_depth_mm : float, optional
        Plausibility limits, N, N·m, mm (after scaling).
    max_rate_ratio : float, optional
        Largest allowed ratio of a time step to the median step (> 1).

    Returns
    -------
    ForceTorqueRecording
        In SI units (depth in m).

    Raises
    ------
    ValueError
        One line naming the column and row; see the module docstring.
    """
    mapping = _normalise_mapping(columns, FORCE_TORQUE_COLUMNS)
    table = _read_table(path)
    name, header, lines = table.name, table.header, table.lines
    if not len(table):
        raise ValueError(f"{name} must have at least 2 data rows (got 0)")
    vals = {k: _column(table, k, *mapping[k]) for k in FORCE_TORQUE_COLUMNS}
    if len(table) < 2:
        raise ValueError(f"{name} must have at least 2 data rows (got {len(table)})")
    lab = {k: mapping[k][0] for k in FORCE_TORQUE_COLUMNS}
    _check_time(lab["time_s"], vals["time_s"], lines, max_rate_ratio)
    _check_bound(lab["depth_mm"], "mm", vals["depth_mm"], lines, max_depth_mm, "is the column in mm?")
    _check_bound(lab["force_y_n"], "N", vals["force_y_n"], lines, max_force, "is the column in N?")
    _check_bound(
        lab["moment_x_nm"], "N·m", vals["moment_x_nm"], lines, max_moment,
        "is the column in N·mm? map it with a scale, e.g. moment_x_nm=HEADER*0.001",
    )
    used = {v[0] for v in mapping.values()}
    extra = {}
    for j, h in enumerate(header):
        if h in used:
            continue
        try:
            extra[h] = table.numbers(j, h)
        except ValueError:
            continue  # non-numeric extra columns are not kept
    return ForceTorqueRecording(
        time=vals["time_s"],
        depth=vals["depth_mm"] / 1e3,
        force=vals["force_y_n"],
        moment=vals["moment_x_nm"],
        rows=np.asarray(lines, dtype=np.int64),
        extra=extra,
        source=name,
    )


def read_axial_force_csv(
    path,
    *,
    columns: Mapping[str, str | tuple[str, float]] | None = None,
    max_force: float = MAX_FORCE_N,
    max_depth_mm: float = MAX_DEPTH_MM,
    max_rate_ratio: float = MAX_RATE_RATIO,
) -> AxialForceRecording:
    """Read an axial-force recording: ``depth_mm, axial_force_n`` and optional ``time_s``.

    Parameters
    ----------
    path : str or path-like
    columns : mapping, optional
        As for :func:`read_force_torque_csv`, keys ``depth_mm``,
        ``axial_force_n``, ``time_s``.
    max_force, max_depth_mm, max_rate_ratio : float, optional
        Plausibility limits (N, mm) and the time-step ratio, if time is given.

    Returns
    -------
    AxialForceRecording
        In SI units (depth in m).
    """
    mapping = _normalise_mapping(columns, AXIAL_COLUMNS)
    table = _read_table(path)
    name, lines = table.name, table.lines
    depth = _column(table, "depth_mm", *mapping["depth_mm"])
    force = _column(table, "axial_force_n", *mapping["axial_force_n"])
    time_required = bool(columns and "time_s" in columns)
    time = _column(table, "time_s", *mapping["time_s"], required=time_required)
    if len(table) < 2:
        raise ValueError(f"{name} must have at least 2 data rows (got {len(table)})")
    if time is not None:
        _check_time(mapping["time_s"][0], time, lines, max_rate_ratio)
    _check_bound(mapping["depth_mm"][0], "mm", depth, lines, max_depth_mm, "is the column in mm?")
    _check_bound(mapping["axial_force_n"][0], "N", force, lines, max_force, "is the column in N?")
    return AxialForceRecording(
        depth=depth / 1e3, force=force, time=time, rows=np.asarray(lines, dtype=np.int64), source=name
    )


# ---------------------------------------------------------------------- processing
_FFT_WINDOW = 255  # Savitzky–Golay windows longer than this many samples are applied by FFT convolution
#: Fewest samples strictly before contact that make a tare (else it is skipped, with a note).
MIN_TARE_SAMPLES = 5


def tare_skip_note(recording, *, contact_depth: float = 0.0) -> str | None:
    """Why ``recording`` cannot be tared (a one-line note), or None when it can.

    A tare is the mean of the samples strictly before tissue contact (depth <
    ``contact_depth``, m); fewer than :data:`MIN_TARE_SAMPLES` of them are
    not a bias estimate (a recording that starts at depth 0 is already in
    contact: its first sample carries tissue force).
    """
    cd = float(contact_depth)
    if not math.isfinite(cd):
        raise ValueError(f"contact_depth must be finite (got {contact_depth!r})")
    n = int(np.count_nonzero(recording.depth < cd))
    if n >= MIN_TARE_SAMPLES:
        return None
    return (
        f"tare skipped: {n} sample{'' if n == 1 else 's'} before tissue contact (depth_mm < {cd * 1e3:g}), "
        f"at least {MIN_TARE_SAMPLES} needed"
    )


def remove_tare(recording, *, contact_depth: float = 0.0):
    """Subtract the sensor bias, the mean over the samples strictly before tissue contact.

    Parameters
    ----------
    recording : ForceTorqueRecording or AxialForceRecording
    contact_depth : float, optional
        Samples with depth < this (m) are before contact.

    Returns
    -------
    (recording, Tare)
        A new recording (the input is untouched) and the removed bias.

    Raises
    ------
    ValueError
        If fewer than :data:`MIN_TARE_SAMPLES` samples lie before contact.
    """
    tare_skip_note(recording, contact_depth=contact_depth)  # checks contact_depth
    pre = recording.depth < float(contact_depth)
    n = int(pre.sum())
    if n < MIN_TARE_SAMPLES:
        raise ValueError(
            f"recording must have at least {MIN_TARE_SAMPLES} samples before tissue contact "
            f"(depth_mm < {float(contact_depth) * 1e3:g}) for a tare (got {n} in {recording.source or 'the recording'})"
        )
    f0 = float(recording.force[pre].mean())
    if isinstance(recording, ForceTorqueRecording):
        m0 = float(recording.moment[pre].mean())
        return replace(recording, force=recording.force - f0, moment=recording.moment - m0), Tare(f0, m0, n)
    return replace(recording, force=recording.force - f0), Tare(f0, 0.0, n)


def savgol(values, window: int, order: int = 2, *, deriv: int = 0) -> np.ndarray:
    """Savitzky–Golay smoothing (as :func:`scipy.signal.savgol_filter` with ``mode="interp"``).

    Lehmann et al. smooths its deflection data with a Savitzky–Golay filter of
    order 2. Windows longer than :data:`_FFT_WINDOW` samples are applied by an
    FFT convolution (overlap-add) with the same coefficients and the same
    polynomial fits at the two ends, O(n log w) instead of O(n·w): a 16 000-
    sample window over 10⁶ samples takes a tenth of a second, not minutes.

    Parameters
    ----------
    values : array_like, 1-D
    window : int
        Window length in samples: odd, > order, <= number of samples.
    order : int, optional
        Polynomial order, >= 0.
    deriv : int, optional
        Order of the derivative (per sample), 0 … order.

    Returns
    -------
    ndarray
    """
    x = np.asarray(values, dtype=float)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
        raise ValueError(f"smoothing order must be an integer >= 0 (got {order!r})")
    if (
        isinstance(window, bool)
        or not isinstance(window, (int, np.integer))
        or window % 2 == 0
        or window <= order
        or window > x.size
    ):
        raise ValueError(
            f"smoothing window must be an odd integer > order {order} and <= the {x.size} samples (got {window!r})"
        )
    window, order = int(window), int(order)
    from scipy.signal import oaconvolve, savgol_coeffs, savgol_filter  # here: scipy.signal takes ~0.6 s to import

    if window <= _FFT_WINDOW:
        return savgol_filter(x, window, order, deriv=deriv, mode="interp")

    out = oaconvolve(x, savgol_coeffs(window, order, deriv=deriv), mode="same")
    half = window // 2
    t = np.arange(window, dtype=float)
    for sl, at in ((slice(0, window), slice(0, half)), (slice(x.size - window, x.size), slice(window - half, window))):
        poly = np.polynomial.Polynomial.fit(t, x[sl], order, domain=[0, window - 1], window=[0, window - 1])
        edge = poly.deriv(deriv) if deriv else poly
        out[sl][at] = edge(t[at])
    return out


def smooth(recording, window: int, order: int = 2):
    """A new recording with its force (and moment) smoothed by :func:`savgol`."""
    if isinstance(recording, ForceTorqueRecording):
        return replace(
            recording, force=savgol(recording.force, window, order), moment=savgol(recording.moment, window, order)
        )
    return replace(recording, force=savgol(recording.force, window, order))


def write_csv(path, columns: Mapping[str, np.ndarray], *, protect: Sequence = (), fmt: str = "%.9g") -> Path:
    """Write named columns to a CSV file, never over a protected file.

    Parameters
    ----------
    path : str or path-like
        Output file.
    columns : mapping
        Header → 1-D array, all of one length.
    protect : sequence of paths, optional
        Files that must not be written over (e.g. the inputs).
    fmt : str, optional
        printf format of the numbers.

    Returns
    -------
    Path
    """
    out = Path(path)
    for p in protect:
        p = Path(p)
        if out.resolve() == p.resolve() or (out.exists() and p.exists() and os.path.samefile(out, p)):
            raise ValueError(f"output must not be an input file (got {str(out)!r})")
    names = list(columns)
    data = [np.asarray(columns[k], dtype=float).ravel() for k in names]
    if len({d.size for d in data}) > 1:
        raise ValueError(f"columns must all have one length (got {[d.size for d in data]})")
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(out, np.column_stack(data) if data else np.empty((0, 0)), delimiter=",", header=",".join(names),
               comments="", fmt=fmt)
    return out
