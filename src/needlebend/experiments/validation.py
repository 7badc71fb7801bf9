"""Validation of an experiment folder (the format of :mod:`needlebend.experiments.dataset`).

:func:`scan` checks ``metadata.json`` against the JSON Schema shipped with the
package (:func:`schema`) and the rules a schema cannot express, then every
insertion table, thin-sample table, truth archive and referenced image, and
returns every :class:`Problem` with its file, row and column, plus what it
parsed. Nothing here writes.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..sensing.recordings import MAX_FORCE_N, MAX_MOMENT_NM, read_axial_force_csv

__all__ = ["COLUMNS", "DEFLECTION_COLUMNS", "MAX_FORCE_N", "MAX_MOMENT_NM", "REQUIRED_COLUMNS", "DatasetError", "Problem",
           "inside", "scan", "schema"]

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
        for key in ("table", "axial_force_table", "truth", "shapes"):
            if key in ins and not inside(ins[key]):
                out.append(Problem("metadata.json", f"must be a relative path inside the dataset folder (got {ins[key]!r})",
                                   column=f"insertions[{i}].{key}"))
    for key, img in meta.get("images", {}).items():
        if img.get("plane_depth_mm", 0.0) > length:
            out.append(Problem("metadata.json", f"must be <= needle.length_mm = {length:g} (got {img['plane_depth_mm']:g})",
                               column=f"images.{key}.plane_depth_mm"))
    for where, block in [("axis", meta.get("axis"))] + [(f"insertions[{i}].axis", ins.get("axis"))
                                                       for i, ins in enumerate(meta["insertions"])]:
        if block is None:
            continue
        if len(block["entry_mm"]) != len(block["direction"]):
            out.append(Problem("metadata.json", f"must have as many coordinates as entry_mm ({len(block['entry_mm'])}; "
                               f"got {len(block['direction'])})", column=f"{where}.direction"))
        elif not any(block["direction"]):
            out.append(Problem("metadata.json", "must be a non-zero vector (got all zeros)", column=f"{where}.direction"))
    if any("axial_force_table" in ins for ins in meta["insertions"]) and "thin_sample" not in meta:
        out.append(Problem("metadata.json", "is required when an insertion has an axial_force_table (thickness_mm of the sample)",
                           column="thin_sample"))
    return out


def inside(rel: str) -> bool:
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
    counts: dict[str, tuple[int | None, str]] = {}
    for h in header:
        if h.endswith("_image"):
            images[h] = _image_column(root, rel, h, cols[h], counts, probs)
        else:
            values[h] = _number_column(rel, h, cols[h], probs)
    probs += _check_values(rel, values, np.array(nums), header_line, length_mm, probe_fixed)
    return probs, (values, images, np.array(nums))


def _image_column(root: Path, rel: str, h: str, cells, counts: dict, probs: list) -> list:
    """(file, frame) per cell of an image column (None where empty); problems appended to ``probs``."""
    paths = []
    for text, line in cells:
        if text == "":
            paths.append(None)
            continue
        file_, frame, why = _split_frame(text)
        if why:
            probs.append(Problem(rel, why, row=line, column=h))
        elif not inside(file_):
            probs.append(Problem(rel, f"must be a relative path inside the dataset folder (got {text!r})", row=line, column=h))
        elif file_ not in counts and not (root / file_).is_file():  # a file counted is a file
            probs.append(Problem(rel, f"names an image that does not exist ({file_})", row=line, column=h))
        else:
            if file_ not in counts:
                counts[file_] = _image_frames(root, file_)
            have, why = counts[file_]
            if have is None:
                if why:  # said once per file, at its first reference
                    probs.append(Problem(rel, f"names an image that cannot be read ({file_}): {why}", row=line, column=h))
                    counts[file_] = (None, "")
            elif frame is not None and frame >= have:
                probs.append(Problem(rel, f"names frame {frame} of {file_}, which has {have} frames (0 to {have - 1})",
                                     row=line, column=h))
        paths.append((file_, frame))
    return paths


def _number_column(rel: str, h: str, cells, probs: list) -> np.ndarray:
    """A numeric column (NaN for empty cells); problems of known columns appended to ``probs``."""
    known = h in COLUMNS
    arr = np.empty(len(cells))
    for idx, (text, line) in enumerate(cells):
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
    return arr


def _check_values(rel: str, values: dict, lines: np.ndarray, header_line: int, length_mm: float, probe_fixed: bool) -> list:
    """Range, order and unit checks of the parsed columns."""
    probs: list[Problem] = []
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
    return probs




_FRAME_REF = re.compile(r"^(.*)#(\d+)$")


def _split_frame(text: str) -> tuple[str, int | None, str]:
    """(file, frame index or None, problem) of an image cell ``path`` or ``path#k``."""
    if "#" not in text:
        return text, None, ""
    m = _FRAME_REF.match(text)
    if not m or not m.group(1):
        return text, None, f"must be PATH or PATH#FRAME with FRAME an integer >= 0 (got {text!r})"
    return m.group(1), int(m.group(2)), ""


def _image_frames(root: Path, file_: str) -> tuple[int | None, str]:
    """(number of frames, "") of a referenced image file read in full, or (None, why it cannot be read).

    Read with :func:`needlebend.imaging.io.read_sequence`, which refuses a
    truncated or oversized pixel block and a PLUS ``ElementDataFile`` outside
    the header's own folder (so outside the dataset folder too).
    """
    from ..imaging.io import read_sequence

    path = root / file_
    try:
        return int(read_sequence(path).n_frames), ""
    except (ValueError, OSError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return None, text.replace(repr(str(path)), file_).replace(str(path), file_)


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


def scan(root) -> tuple[list[Problem], dict | None, list]:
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
    except RecursionError:
        return [Problem("metadata.json", "is nested too deeply to be read (a metadata file is a few levels deep)")], None, []
    try:
        probs = _check_metadata(meta)
    except RecursionError:
        return [Problem("metadata.json", "is nested too deeply to be validated (a metadata file is a few levels deep)")], None, []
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
        shapes = None
        if "shapes" in ins:
            from .shape_files import read_shapes

            p, shapes = read_shapes(root, ins["shapes"], meta, ins, Problem, _read_rows)
            probs += p
        parsed.append((ins, table, axial, shapes))
    return probs, meta, parsed


