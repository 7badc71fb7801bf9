r"""The experiment dataset format: one folder per experiment.

Layout
------
::

    EXPERIMENT/
      metadata.json              needle, tissue, units, sensor offset, probe pose, pixel spacing
      insertions/<id>.csv        one table per insertion (path given in metadata)
      axial/<id>.csv             optional: axial force through a thin sample (tip-load identification)
      truth/<id>.npz             optional: simulated needle shapes (simulated datasets)
      images/<id>/...            optional: image sequences referenced from the tables (metadata ``images``)

``metadata.json`` is validated by the JSON Schema shipped with the package
(``needlebend/data/dataset.schema.json``, :func:`schema`) plus the checks a
schema cannot express (inner radius below the outer one, layers in order,
unique ids, paths inside the folder).

Insertion tables
----------------
Comma-separated, one header line, the unit in every column name; ``#`` lines
before the header are comments. One row per frame, in insertion order:

=========================  ========  =====================================================
column                     required  meaning
=========================  ========  =====================================================
``depth_mm``               yes       insertion depth of the tip, mm, strictly increasing
``tip_deflection_mm``      yes       measured tip deflection, mm, positive along the tip
                                     load; an empty cell where none was measured
``true_tip_deflection_mm`` no        the truth, where known (simulations)
``probe_deflection_mm``    no        shaft offset in the plane of a fixed probe (probe mode
                                     "fixed"), empty before the tip reaches the plane
``true_probe_deflection_mm`` no      its truth, where known (simulations)
``us_tip_deflection_mm``   no        tip deflection from a transverse probe following the tip,
                                     when ``tip_deflection_mm`` comes from another source
``camera_tip_deflection_mm`` no      tip deflection from a longitudinal camera, likewise
``force_y_n``              no        lateral force F_R at the base sensor, N (Lehmann et al. eq. 2)
``moment_x_nm``            no        moment M_R at the sensor origin, N·m (Lehmann et al. eq. 1)
``axial_force_n``          no        axial force at the base, N, positive against insertion
``time_s``                 no        s, strictly increasing
``*_image``                no        the frame's image: a path relative to the folder, or
                                     ``path#k`` for frame k (from 0) of a multi-frame file
=========================  ========  =====================================================

Other columns are kept as they are and ignored. Empty cells mean "not
measured" (not allowed in ``depth_mm``); ``nan`` or ``inf`` are refused.

Image sequences
---------------
The optional ``images`` block of ``metadata.json`` describes each image
column (the key is the column's name): ``kind`` (``transverse`` or
``longitudinal``), for a transverse probe ``probe`` (``follow`` or ``fixed``,
then ``plane_depth_mm``), ``pixel_spacing_mm``, where the unbent needle axis
lies in image coordinates (``axis_mm`` for transverse frames, ``entry_mm``
-- the axis at the tissue surface -- for longitudinal ones; image coordinates
are ``origin_mm + pixel * pixel_spacing_mm``), and ``deflection_column``, the
column measured from these frames. The validator checks that every frame
reference names an existing file and, for PLUS metafiles (``.mha``/``.mhd``),
a frame the file has.

Thin-sample tables use the layout of :mod:`needlebend.sensing.recordings`
(``depth_mm, axial_force_n[, time_s]``) and need ``thin_sample.thickness_mm``.

Problems
--------
:func:`validate` returns every problem it finds as a :class:`Problem` with
the file, the row (as a spreadsheet counts: the header is row 1 after any
comment lines), the column or JSON field, and a one-line message;
:func:`load` raises :class:`DatasetError` listing them. Nothing here writes
into an existing folder unless told to (:func:`write`, ``force``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ..model.needle import Needle
from ..sensing.recordings import AxialForceRecording, read_axial_force_csv

__all__ = [
    "COLUMNS",
    "REQUIRED_COLUMNS",
    "Dataset",
    "DatasetError",
    "InsertionData",
    "InsertionTable",
    "Problem",
    "image_sequence",
    "load",
    "schema",
    "validate",
    "write",
]

FORMAT = "needlebend-experiment"
FORMAT_VERSION = 1
REQUIRED_COLUMNS = ("depth_mm", "tip_deflection_mm")
#: Known columns and whether an empty cell is allowed.
COLUMNS = {
    "depth_mm": False,
    "tip_deflection_mm": True,
    "true_tip_deflection_mm": True,
    "probe_deflection_mm": True,
    "true_probe_deflection_mm": True,
    "us_tip_deflection_mm": True,
    "camera_tip_deflection_mm": True,
    "force_y_n": True,
    "moment_x_nm": True,
    "axial_force_n": True,
    "time_s": True,
}
MAX_FORCE_N = 100.0
MAX_MOMENT_NM = 10.0
#: Deflection columns checked for |value| <= L/2.
DEFLECTION_COLUMNS = ("tip_deflection_mm", "true_tip_deflection_mm", "probe_deflection_mm", "true_probe_deflection_mm",
                      "us_tip_deflection_mm", "camera_tip_deflection_mm")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset.

    Attributes
    ----------
    file : str
        Path relative to the dataset folder (or the folder itself).
    message : str
        One line: what is wrong and what is allowed.
    row : int or None
        Spreadsheet row in a table.
    column : str or None
        Column of a table, or dotted JSON field of the metadata.
    """

    file: str
    message: str
    row: int | None = None
    column: str | None = None

    def __str__(self) -> str:
        where = [self.file]
        if self.row is not None:
            where.append(f"row {self.row}")
        if self.column is not None:
            where.append(("column " if not self.file.endswith(".json") else "field ") + self.column)
        return f"{', '.join(where)}: {self.message}"


class DatasetError(ValueError):
    """A dataset that does not validate; ``problems`` lists every problem, ``str()`` the first."""

    def __init__(self, problems: Sequence[Problem]):
        self.problems = tuple(problems)
        more = f" (and {len(self.problems) - 1} more problems)" if len(self.problems) > 1 else ""
        super().__init__(f"{self.problems[0]}{more}")


@dataclass(frozen=True, eq=False)
class InsertionData:
    """One insertion's table in SI units (NaN where a cell is empty).

    Attributes
    ----------
    id : str
    depth : ndarray
        m.
    tip_deflection : ndarray
        Measured, m.
    true_tip_deflection, probe_deflection, force_y, moment_x, axial_force, time : ndarray or None
        m, m, N, N·m, N, s; None when the column is absent.
    true_probe_deflection, us_tip_deflection, camera_tip_deflection : ndarray or None
        m; None when the column is absent.
    images : dict
        Image column → list of file paths (absolute; None for empty cells).
    image_frames : dict
        Image column → list of frame indices within those files (None for
        empty cells and single-image files).
    axial : AxialForceRecording or None
        The thin-sample recording of this insertion, if any.
    truth_path : Path or None
    rows : ndarray of int
        Spreadsheet row of each frame.
    """

    id: str
    depth: np.ndarray
    tip_deflection: np.ndarray
    true_tip_deflection: np.ndarray | None = None
    probe_deflection: np.ndarray | None = None
    force_y: np.ndarray | None = None
    moment_x: np.ndarray | None = None
    axial_force: np.ndarray | None = None
    time: np.ndarray | None = None
    images: Mapping[str, list] = field(default_factory=dict)
    axial: AxialForceRecording | None = None
    true_probe_deflection: np.ndarray | None = None
    us_tip_deflection: np.ndarray | None = None
    camera_tip_deflection: np.ndarray | None = None
    image_frames: Mapping[str, list] = field(default_factory=dict)
    truth_path: Path | None = None
    rows: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Dataset:
    """A validated experiment.

    Attributes
    ----------
    root : Path
    metadata : dict
        As read from metadata.json.
    needle : Needle
    insertions : tuple of InsertionData
    """

    root: Path
    metadata: dict
    needle: Needle
    insertions: tuple

    @property
    def name(self) -> str:
        return str(self.metadata["name"])

    @property
    def bevel_angle(self) -> float | None:
        """rad, if the metadata gives it."""
        deg = self.metadata["needle"].get("bevel_angle_deg")
        return None if deg is None else math.radians(deg)

    @property
    def sensor_offset(self) -> float:
        """c, m (0 without a sensor block)."""
        return float(self.metadata.get("sensor", {}).get("offset_mm", 0.0)) * 1e-3

    @property
    def probe_plane_depth(self) -> float | None:
        """Depth of a fixed probe's plane, m, or None."""
        probe = self.metadata.get("probe", {})
        if probe.get("mode") != "fixed":
            return None
        return float(probe["plane_depth_mm"]) * 1e-3

    @property
    def final_depth(self) -> float:
        """m: metadata's final_depth_mm, else the deepest frame."""
        if "final_depth_mm" in self.metadata:
            return float(self.metadata["final_depth_mm"]) * 1e-3
        return float(max(ins.depth.max() for ins in self.insertions))


@dataclass(frozen=True, eq=False)
class InsertionTable:
    """What :func:`write` writes for one insertion (file units: mm, N, N·m, s).

    Attributes
    ----------
    id : str
    columns : mapping
        Column name → 1-D array (NaN written as an empty cell); must hold
        ``depth_mm`` and ``tip_deflection_mm``. Image columns (``*_image``)
        hold strings (or None).
    axial : mapping, optional
        ``depth_mm``, ``axial_force_n`` (and ``time_s``) of the thin-sample
        recording.
    truth : mapping, optional
        Arrays saved to ``truth/<id>.npz`` (names with units, e.g. ``lateral_mm``).
    """

    id: str
    columns: Mapping[str, object]
    axial: Mapping[str, np.ndarray] | None = None
    truth: Mapping[str, np.ndarray] | None = None


# ---------------------------------------------------------------------- schema
def schema() -> dict:
    """The JSON Schema of ``metadata.json`` shipped with the package."""
    text = resources.files("needlebend").joinpath("data/dataset.schema.json").read_text(encoding="utf-8")
    return json.loads(text)


def _json_path(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _schema_message(err) -> tuple[str, str]:
    """(field, one-line message) for a jsonschema error."""
    field_ = _json_path(err.absolute_path)
    v, kind = err.validator_value, err.validator
    got = err.instance
    if kind == "required":
        missing = err.message.split("'")[1] if "'" in err.message else err.message
        sub = f"{field_}.{missing}" if err.absolute_path else missing
        return sub, "is required but missing"
    if kind == "additionalProperties":
        return field_, f"has unknown fields ({err.message.split('(')[-1].rstrip(')')}); allowed: {', '.join(sorted(err.schema.get('properties', {})))}"
    if kind == "type":
        return field_, f"must be of type {v} (got {json.dumps(got)})"
    if kind in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
        op = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}[kind]
        return field_, f"must be {op} {v:g} (got {got!r})"
    if kind in ("enum", "const"):
        allowed = v if kind == "enum" else [v]
        return field_, f"must be one of {json.dumps(allowed)} (got {json.dumps(got)})"
    if kind in ("minItems", "maxItems"):
        return field_, f"must have {'at least' if kind == 'minItems' else 'at most'} {v} items (got {len(got)})"
    if kind == "pattern":
        return field_, f"must match {v!r} (got {json.dumps(got)})"
    if kind == "minLength":
        return field_, f"must not be empty (got {json.dumps(got)})"
    return field_, err.message.splitlines()[0]


def _check_metadata(meta) -> list[Problem]:
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema())
    out = []
    for err in sorted(validator.iter_errors(meta), key=lambda e: (list(map(str, e.absolute_path)), e.validator)):
        fld, msg = _schema_message(err)
        out.append(Problem("metadata.json", msg, column=fld))
    if out:
        return out
    nd = meta["needle"]
    if nd["inner_radius_mm"] >= nd["outer_radius_mm"]:
        out.append(Problem("metadata.json", f"must be < needle.outer_radius_mm = {nd['outer_radius_mm']:g} (got {nd['inner_radius_mm']:g})",
                           column="needle.inner_radius_mm"))
    layers = meta["tissue"].get("layers")
    if layers:
        if layers[0]["start_mm"] != 0:
            out.append(Problem("metadata.json", f"must be 0, the tissue surface (got {layers[0]['start_mm']:g})",
                               column="tissue.layers[0].start_mm"))
        for i in range(1, len(layers)):
            if layers[i]["start_mm"] <= layers[i - 1]["start_mm"]:
                out.append(Problem("metadata.json", f"must be > tissue.layers[{i - 1}].start_mm = {layers[i - 1]['start_mm']:g} "
                                   f"(got {layers[i]['start_mm']:g})", column=f"tissue.layers[{i}].start_mm"))
    length = nd["length_mm"]
    probe = meta.get("probe", {})
    if "plane_depth_mm" in probe and probe["plane_depth_mm"] > length:
        out.append(Problem("metadata.json", f"must be <= needle.length_mm = {length:g} (got {probe['plane_depth_mm']:g})",
                           column="probe.plane_depth_mm"))
    if "final_depth_mm" in meta and meta["final_depth_mm"] > length:
        out.append(Problem("metadata.json", f"must be <= needle.length_mm = {length:g} (got {meta['final_depth_mm']:g})",
                           column="final_depth_mm"))
    seen: dict[str, int] = {}
    for i, ins in enumerate(meta["insertions"]):
        if ins["id"] in seen:
            out.append(Problem("metadata.json", f"duplicates insertions[{seen[ins['id']]}].id {ins['id']!r}; ids must be unique",
                               column=f"insertions[{i}].id"))
        seen.setdefault(ins["id"], i)
        for key in ("table", "axial_force_table", "truth"):
            if key in ins and not _inside(ins[key]):
                out.append(Problem("metadata.json", f"must be a relative path inside the dataset folder (got {ins[key]!r})",
                                   column=f"insertions[{i}].{key}"))
    for key, img in meta.get("images", {}).items():
        if img.get("plane_depth_mm", 0.0) > length:
            out.append(Problem("metadata.json", f"must be <= needle.length_mm = {length:g} (got {img['plane_depth_mm']:g})",
                               column=f"images.{key}.plane_depth_mm"))
    if any("axial_force_table" in ins for ins in meta["insertions"]) and "thin_sample" not in meta:
        out.append(Problem("metadata.json", "is required when an insertion has an axial_force_table (thickness_mm of the sample)",
                           column="thin_sample"))
    return out


def _inside(rel: str) -> bool:
    p = Path(rel)
    return not p.is_absolute() and ".." not in p.parts and rel.strip() != ""


# ---------------------------------------------------------------------- tables
def _read_rows(path: Path, rel: str):
    """(header, rows, line numbers) or a Problem."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except UnicodeDecodeError:
        return Problem(rel, "must be UTF-8 text (a CSV table)")
    except OSError as exc:
        return Problem(rel, f"cannot be read ({exc.strerror})")
    i = 0
    while i < len(lines) and (not lines[i].strip() or lines[i].lstrip().startswith("#")):
        i += 1
    if i == len(lines):
        return Problem(rel, "has no header line (expected e.g. depth_mm,tip_deflection_mm,...)")
    header_line = i + 1
    header = [h.strip() for h in next(csv.reader([lines[i]]))]
    rows, nums = [], []
    for j in range(i + 1, len(lines)):
        if not lines[j].strip():
            continue
        rows.append(next(csv.reader([lines[j]])))
        nums.append(j + 1)
    return header, rows, nums, header_line


def _validate_table(root: Path, rel: str, length_mm: float, probe_fixed: bool):
    """Problems of one insertion table, and its parsed columns (file units) if clean."""
    path = root / rel
    if not path.is_file():
        return [Problem(rel, "is listed in metadata.json but does not exist")], None
    got = _read_rows(path, rel)
    if isinstance(got, Problem):
        return [got], None
    header, rows, nums, header_line = got
    probs: list[Problem] = []
    dup = {h for h in header if header.count(h) > 1}
    for h in sorted(dup):
        probs.append(Problem(rel, "appears more than once in the header", row=header_line, column=h))
    for h in REQUIRED_COLUMNS:
        if h not in header:
            probs.append(Problem(rel, f"is missing (required columns: {', '.join(REQUIRED_COLUMNS)}; header has {', '.join(header)})",
                                 row=header_line, column=h))
    if "" in header:
        probs.append(Problem(rel, f"has an empty column name (column {header.index('') + 1})", row=header_line))
    if probs:
        return probs, None
    if not rows:
        return [Problem(rel, "has no data rows after the header", row=header_line)], None
    cols: dict[str, list] = {h: [] for h in header}
    for fields, line in zip(rows, nums):
        if len(fields) != len(header):
            probs.append(Problem(rel, f"has {len(fields)} fields, the header {len(header)}", row=line))
            continue
        for h, text in zip(header, fields):
            cols[h].append((text.strip(), line))
    if probs:
        return probs, None
    values: dict[str, np.ndarray] = {}
    images: dict[str, list] = {}
    counts: dict[str, int | None] = {}
    for h in header:
        if h.endswith("_image"):
            paths = []
            for text, line in cols[h]:
                if text == "":
                    paths.append(None)
                    continue
                file_, frame, why = _split_frame(text)
                if why:
                    probs.append(Problem(rel, why, row=line, column=h))
                elif not _inside(file_):
                    probs.append(Problem(rel, f"must be a relative path inside the dataset folder (got {text!r})", row=line, column=h))
                elif not (root / file_).is_file():
                    probs.append(Problem(rel, f"names an image that does not exist ({file_})", row=line, column=h))
                elif frame is not None:
                    if file_ not in counts:
                        counts[file_] = _metaio_frames(root / file_)
                    have = counts[file_]
                    if have is not None and frame >= have:
                        probs.append(Problem(rel, f"names frame {frame} of {file_}, which has {have} frames (0 to {have - 1})",
                                             row=line, column=h))
                paths.append((file_, frame))
            images[h] = paths
            continue
        known = h in COLUMNS
        arr = np.empty(len(cols[h]))
        for idx, (text, line) in enumerate(cols[h]):
            if text == "":
                if known and not COLUMNS[h]:
                    probs.append(Problem(rel, "must not be empty", row=line, column=h))
                arr[idx] = np.nan
                continue
            try:
                v = float(text)
            except ValueError:
                if known:
                    probs.append(Problem(rel, f"must be a number (got {text!r})", row=line, column=h))
                arr[idx] = np.nan
                continue
            if not math.isfinite(v):
                if known:
                    probs.append(Problem(rel, f"must be finite; leave the cell empty where nothing was measured (got {text!r})",
                                         row=line, column=h))
                v = np.nan
            arr[idx] = v
        values[h] = arr
    lines = np.array(nums)
    d = values["depth_mm"]
    ok = np.isfinite(d)
    bad = np.flatnonzero(ok & ((d < -length_mm) | (d > length_mm)))
    for i in bad[:1]:
        probs.append(Problem(rel, f"must be in [{-length_mm:g}, {length_mm:g}] mm, within the needle length (got {d[i]:g})",
                             row=int(lines[i]), column="depth_mm"))
    steps = np.flatnonzero(np.diff(d) <= 0)
    for i in steps[:1]:
        probs.append(Problem(rel, f"must increase strictly from row to row (got {d[i + 1]:g} after {d[i]:g})",
                             row=int(lines[i + 1]), column="depth_mm"))
    for h in DEFLECTION_COLUMNS:
        if h in values:
            big = np.flatnonzero(np.abs(np.nan_to_num(values[h])) > 0.5 * length_mm)
            for i in big[:1]:
                probs.append(Problem(rel, f"must be within ±{0.5 * length_mm:g} mm, half the needle length (got {values[h][i]:g}); "
                                     "is the column in mm?", row=int(lines[i]), column=h))
    if "probe_deflection_mm" in values and not probe_fixed:
        probs.append(Problem(rel, 'needs probe.mode "fixed" and probe.plane_depth_mm in metadata.json', row=header_line,
                             column="probe_deflection_mm"))
    for h, limit, unit in (("force_y_n", MAX_FORCE_N, "N"), ("axial_force_n", MAX_FORCE_N, "N"), ("moment_x_nm", MAX_MOMENT_NM, "N·m")):
        if h in values:
            big = np.flatnonzero(np.abs(np.nan_to_num(values[h])) > limit)
            for i in big[:1]:
                probs.append(Problem(rel, f"must be within ±{limit:g} {unit} (got {values[h][i]:g}); is the column in {unit}?",
                                     row=int(lines[i]), column=h))
    if "time_s" in values:
        t = values["time_s"]
        tt = np.flatnonzero(np.diff(t) <= 0)
        for i in tt[:1]:
            probs.append(Problem(rel, f"must increase strictly from row to row (got {t[i + 1]:g} after {t[i]:g})",
                                 row=int(lines[i + 1]), column="time_s"))
    if np.all(np.isnan(values["tip_deflection_mm"])):
        probs.append(Problem(rel, "has no measured value in any row", column="tip_deflection_mm"))
    return probs, (values, images, lines)


_FRAME_REF = re.compile(r"^(.*)#(\d+)$")


def _split_frame(text: str) -> tuple[str, int | None, str]:
    """(file, frame index or None, problem) of an image cell ``path`` or ``path#k``."""
    if "#" not in text:
        return text, None, ""
    m = _FRAME_REF.match(text)
    if not m or not m.group(1):
        return text, None, f"must be PATH or PATH#FRAME with FRAME an integer >= 0 (got {text!r})"
    return m.group(1), int(m.group(2)), ""


def _metaio_frames(path: Path) -> int | None:
    """Number of frames of a MetaIO (PLUS) header, from DimSize; None for other files or unreadable headers."""
    if path.suffix.lower() not in (".mha", ".mhd"):
        return None
    try:
        with open(path, "rb") as fh:
            for raw in fh:
                line = raw.decode("latin-1").strip()
                key, _, value = line.partition("=")
                key = key.strip()
                if key == "DimSize":
                    sizes = [int(v) for v in value.split()]
                    return sizes[2] if len(sizes) >= 3 else 1
                if key == "ElementDataFile":
                    return None
    except (OSError, ValueError):
        return None
    return None


def _validate_axial(root: Path, rel: str):
    path = root / rel
    if not path.is_file():
        return [Problem(rel, "is listed in metadata.json but does not exist")], None
    try:
        rec = read_axial_force_csv(path)
    except ValueError as exc:
        text = str(exc).splitlines()[0]
        row = col = None
        m = re.match(r"(\S+) at row (\d+) (.*)", text)
        if m:
            col, row, text = m.group(1), int(m.group(2)), m.group(3)
        return [Problem(rel, text, row=row, column=col)], None
    return [], rec


def _validate_truth(root: Path, rel: str):
    path = root / rel
    if not path.is_file():
        return [Problem(rel, "is listed in metadata.json but does not exist")]
    try:
        with np.load(path) as z:
            missing = [k for k in ("depth_mm", "lateral_mm", "axial_mm") if k not in z.files]
    except Exception as exc:  # noqa: BLE001 - any unreadable archive is a problem of the file
        return [Problem(rel, f"is not a readable .npz archive ({type(exc).__name__})")]
    if missing:
        return [Problem(rel, f"must hold arrays {', '.join(missing)}")]
    return []


def _scan(root) -> tuple[list[Problem], dict | None, list]:
    root = Path(root)
    if not root.exists():
        return [Problem(str(root), "does not exist")], None, []
    if not root.is_dir():
        return [Problem(str(root), "must be a folder (one folder per experiment)")], None, []
    meta_path = root / "metadata.json"
    if not meta_path.is_file():
        return [Problem("metadata.json", "is missing from the dataset folder")], None, []
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        return [Problem("metadata.json", "must be UTF-8 JSON")], None, []
    except json.JSONDecodeError as exc:
        return [Problem("metadata.json", f"is not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")], None, []
    probs = _check_metadata(meta)
    if probs:
        return probs, None, []
    length_mm = float(meta["needle"]["length_mm"])
    fixed = meta.get("probe", {}).get("mode") == "fixed"
    parsed = []
    for ins in meta["insertions"]:
        p, table = _validate_table(root, ins["table"], length_mm, fixed)
        probs += p
        axial = None
        if "axial_force_table" in ins:
            p, axial = _validate_axial(root, ins["axial_force_table"])
            probs += p
        if "truth" in ins:
            probs += _validate_truth(root, ins["truth"])
        parsed.append((ins, table, axial))
    return probs, meta, parsed


def validate(root) -> list[Problem]:
    """Every problem of the dataset folder ``root`` (empty list: it is valid)."""
    return _scan(root)[0]


def load(root) -> Dataset:
    """Validate and read a dataset; SI units inside.

    Raises
    ------
    DatasetError
        Listing every problem (``.problems``); ``str()`` is the first, one line.
    """
    probs, meta, parsed = _scan(root)
    if probs:
        raise DatasetError(probs)
    root = Path(root)
    nd = meta["needle"]
    needle = Needle(nd["length_mm"] * 1e-3, nd["youngs_modulus_gpa"] * 1e9, nd["outer_radius_mm"] * 1e-3, nd["inner_radius_mm"] * 1e-3)
    out = []
    for ins, (values, images, lines), axial in parsed:
        def col(name, scale):
            return values[name] * scale if name in values else None

        out.append(
            InsertionData(
                id=ins["id"],
                depth=values["depth_mm"] * 1e-3,
                tip_deflection=values["tip_deflection_mm"] * 1e-3,
                true_tip_deflection=col("true_tip_deflection_mm", 1e-3),
                probe_deflection=col("probe_deflection_mm", 1e-3),
                force_y=col("force_y_n", 1.0),
                moment_x=col("moment_x_nm", 1.0),
                axial_force=col("axial_force_n", 1.0),
                time=col("time_s", 1.0),
                images={k: [None if p is None else root / p[0] for p in v] for k, v in images.items()},
                axial=axial,
                truth_path=(root / ins["truth"]) if "truth" in ins else None,
                rows=lines,
                true_probe_deflection=col("true_probe_deflection_mm", 1e-3),
                us_tip_deflection=col("us_tip_deflection_mm", 1e-3),
                camera_tip_deflection=col("camera_tip_deflection_mm", 1e-3),
                image_frames={k: [None if p is None else p[1] for p in v] for k, v in images.items()},
            )
        )
    return Dataset(root, meta, needle, tuple(out))


def image_sequence(ins: InsertionData, column: str):
    """The frames an image column refers to, read with :func:`needlebend.imaging.io.read_sequence`.

    Parameters
    ----------
    ins : InsertionData
    column : str
        An image column (``*_image``) whose cells all name frames of one file.

    Returns
    -------
    sequence : needlebend.imaging.io.ImageSequence
    rows : ndarray of int
        Index (in ``ins.depth``) of each referenced frame.
    frames : ndarray of int
        The frame of ``sequence`` each of those rows refers to.

    Raises
    ------
    ValueError
        If the column is absent or empty, or names more than one file.
    """
    from ..imaging.io import read_sequence

    if column not in ins.images:
        raise ValueError(f"insertion {ins.id}: column {column} is missing (image columns: {', '.join(ins.images) or 'none'})")
    paths, frames = ins.images[column], ins.image_frames.get(column, [None] * len(ins.images[column]))
    rows = np.array([j for j, p in enumerate(paths) if p is not None], dtype=int)
    files = {paths[j] for j in rows}
    if not files:
        raise ValueError(f"insertion {ins.id}: column {column} names no image")
    if len(files) > 1:
        raise ValueError(f"insertion {ins.id}: column {column} names {len(files)} files; expected the frames of one sequence")
    seq = read_sequence(files.pop())
    idx = np.array([0 if frames[j] is None else frames[j] for j in rows], dtype=int)
    return seq, rows, idx


# ---------------------------------------------------------------------- writing
def _write_table(path: Path, columns: Mapping[str, object]) -> None:
    names = list(columns)
    data = []
    n = None
    for k in names:
        v = columns[k]
        if k.endswith("_image"):
            arr = ["" if p is None else str(p) for p in v]
        else:
            arr = ["" if not np.isfinite(x) else f"{x:.9g}" for x in np.asarray(v, dtype=float).ravel()]
        if n is not None and len(arr) != n:
            raise ValueError(f"columns must all have one length (column {k} has {len(arr)}, expected {n})")
        n = len(arr)
        data.append(arr)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        for row in zip(*data):
            w.writerow(row)


def write(root, metadata: Mapping, insertions: Sequence[InsertionTable], *, force: bool = False) -> Path:
    """Write an experiment folder and validate it.

    Parameters
    ----------
    root : path
        The folder; it must not exist or be empty unless ``force``.
    metadata : mapping
        metadata.json without ``insertions`` (filled in here from the tables)
        and without ``format``/``format_version``/``units`` (filled in).
    insertions : sequence of InsertionTable
    force : bool
        Write into a non-empty folder, replacing files of the same names.

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    FileExistsError
        If ``root`` is non-empty and not ``force``.
    DatasetError
        If the written dataset does not validate.
    """
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise FileExistsError(f"{root} exists and is not a folder")
    if root.is_dir() and any(root.iterdir()) and not force:
        raise FileExistsError(f"{root} exists and is not empty; pass force=True (--force) to write into it")
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "units": {"length": "mm", "force": "N", "moment": "N*m", "angle": "deg", "time": "s"}}
    meta.update({k: v for k, v in metadata.items() if k != "insertions"})
    listed = []
    for ins in insertions:
        entry = {"id": ins.id, "table": f"insertions/{ins.id}.csv"}
        _write_table(root / entry["table"], ins.columns)
        if ins.axial is not None:
            entry["axial_force_table"] = f"axial/{ins.id}.csv"
            _write_table(root / entry["axial_force_table"], ins.axial)
        if ins.truth is not None:
            entry["truth"] = f"truth/{ins.id}.npz"
            (root / "truth").mkdir(parents=True, exist_ok=True)
            np.savez_compressed(root / entry["truth"], **{k: np.asarray(v) for k, v in ins.truth.items()})
        listed.append(entry)
    meta["insertions"] = listed
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / "metadata.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    os.replace(tmp, root / "metadata.json")
    probs = validate(root)
    if probs:
        raise DatasetError(probs)
    return root
