r"""Needle shape files of a dataset: per insertion, 2-D or 3-D points of the needle at each insertion depth.

File (``insertions[].shapes`` in ``metadata.json``, e.g. ``shapes/<id>.csv``)
-----------------------------------------------------------------------------
Comma-separated, one header line, ``#`` comment lines before it, one row per
point; the rows of one shape together, shapes in increasing depth:

==================  ====================================================================
column              meaning
==================  ====================================================================
``depth_mm``        insertion depth of the tip when the shape was measured, mm (0, L]
``axial_mm``,       the point in the frame of the reference axis: tissue depth along the
``lateral_mm``      unbent axis (0 at the entry point) and the offset from it in the
                    bending plane, positive along the tip load (no axis needed), or
``x_mm, y_mm``      the point in an image (a side camera, longitudinal ultrasound):
                    needs a 2-D ``axis`` in the metadata, or
``x_mm, y_mm,``     the point in a 3-D frame (stereo cameras, a tracker, a shape sensor):
``z_mm``            needs a 3-D ``axis``; the shapes of an insertion are reduced to their
                    common bending plane (:func:`needlebend.model.shapes.to_bending_plane`)
==================  ====================================================================

Any number of points per shape, at least 3. The reference axis is the
metadata's ``axis`` (``entry_mm``, ``direction``) or the insertion's own
``axis``. A 3-D shape farther from the bending plane than
``shapes.planarity_tolerance_mm`` (RMS, default 0.5 mm) is a problem, not
silently flattened; points more than 1 mm beyond the tip's depth or behind
the clamp, too few points, non-finite values and depths that go backwards
are problems of the row where they occur.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.observations import AXIAL_TOLERANCE, MIN_SHAPE_POINTS, ReferenceAxis
from ..model.shapes import DEFAULT_PLANARITY_TOLERANCE, to_bending_plane

__all__ = ["POINT_COLUMNS", "MeasuredShape", "axis_of", "read_shapes"]

#: The accepted point columns: in the axis frame, in an image, in 3-D.
POINT_COLUMNS = (("axial_mm", "lateral_mm"), ("x_mm", "y_mm"), ("x_mm", "y_mm", "z_mm"))


@dataclass(frozen=True, eq=False)
class MeasuredShape:
    """One measured needle shape in the bending plane; SI units.

    Attributes
    ----------
    depth : float
        Insertion depth, m.
    axial, lateral : ndarray
        Points in the frame of the reference axis, m (:mod:`needlebend.model.observations`).
    out_of_plane : ndarray
        Distance of each point from the bending plane, m (zeros for 2-D points).
    row : int
        Spreadsheet row of its first point.
    """

    depth: float
    axial: np.ndarray
    lateral: np.ndarray
    out_of_plane: np.ndarray
    row: int

    @property
    def tip_lateral(self) -> float:
        """Lateral position of the deepest point, m: the measured tip deflection."""
        return float(self.lateral[int(np.argmax(self.axial))])


def axis_of(meta: dict, ins: dict) -> ReferenceAxis | None:
    """The reference axis of an insertion (its own, else the dataset's), SI; None if neither gives one."""
    block = ins.get("axis", meta.get("axis"))
    if block is None:
        return None
    return ReferenceAxis.make(np.asarray(block["entry_mm"], dtype=float) * 1e-3, np.asarray(block["direction"], dtype=float))


def _columns(header: list[str]) -> tuple | None:
    for cols in reversed(POINT_COLUMNS):  # x, y, z before x, y
        if all(c in header for c in cols):
            return cols
    return None


def read_shapes(root: Path, rel: str, meta: dict, ins: dict, problem, read_rows) -> tuple[list, list[MeasuredShape] | None]:
    """Problems of one shape file and its shapes (None if it has problems).

    ``problem(file, message, row=None, column=None)`` makes a problem and
    ``read_rows(path, rel)`` reads a table (both from :mod:`.validation`).
    """
    path = root / rel
    if not path.is_file():
        return [problem(rel, "is listed in metadata.json but does not exist")], None
    got = read_rows(path, rel)
    if not isinstance(got, tuple):
        return [got], None
    header, rows, nums, header_line = got
    cols = _columns(header)
    if "depth_mm" not in header or cols is None:
        return [problem(rel, f"must have depth_mm and the points as {' or '.join(', '.join(c) for c in POINT_COLUMNS)} "
                        f"(header has {', '.join(header)})", row=header_line)], None
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        return [problem(rel, "appears more than once in the header", row=header_line, column=dup[0])], None
    axis = axis_of(meta, ins)
    if cols[0] == "x_mm" and (axis is None or axis.dim != len(cols)):
        have = "none" if axis is None else f"{axis.dim}-D"
        return [problem(rel, f"points in {', '.join(cols)} need a {len(cols)}-D axis (entry_mm, direction) in metadata.json "
                        f"(got {have})", row=header_line)], None
    if not rows:
        return [problem(rel, "has no data rows after the header", row=header_line)], None
    idx = [header.index(c) for c in ("depth_mm", *cols)]
    values = np.empty((len(rows), len(idx)))
    for r, (fields, line) in enumerate(zip(rows, nums)):
        if len(fields) != len(header):
            return [problem(rel, f"has {len(fields)} fields, the header {len(header)}", row=line)], None
        for k, i in enumerate(idx):
            text = fields[i].strip()
            try:
                v = float(text)
            except ValueError:
                return [problem(rel, f"must be a number (got {text!r})", row=line, column=header[i])], None
            if not math.isfinite(v):
                return [problem(rel, f"must be finite (got {text!r})", row=line, column=header[i])], None
            values[r, k] = v
    return _shapes(rel, values, np.asarray(nums), cols, axis, meta, problem)


def _shapes(rel, values, lines, cols, axis, meta, problem) -> tuple[list, list | None]:
    length_mm = float(meta["needle"]["length_mm"])
    d = values[:, 0]
    bad = np.flatnonzero((d <= 0) | (d > length_mm))
    if bad.size:
        i = int(bad[0])
        return [problem(rel, f"must be in (0, {length_mm:g}] mm, the needle length (got {d[i]:g})", row=int(lines[i]),
                        column="depth_mm")], None
    back = np.flatnonzero(np.diff(d) < 0)
    if back.size:
        i = int(back[0]) + 1
        return [problem(rel, f"must not go backwards: the rows of one shape together, shapes in increasing depth "
                        f"(got {d[i]:g} after {d[i - 1]:g})", row=int(lines[i]), column="depth_mm")], None
    starts = np.flatnonzero(np.r_[True, np.diff(d) > 0])
    groups = np.split(np.arange(len(d)), starts[1:])
    for g in groups:
        if g.size < MIN_SHAPE_POINTS:
            return [problem(rel, f"a shape needs at least {MIN_SHAPE_POINTS} points (got {g.size} at depth {d[g[0]]:g} mm)",
                            row=int(lines[g[0]]), column="depth_mm")], None
    pts = [values[g, 1:] * 1e-3 for g in groups]
    if cols[0] == "axial_mm":
        axial, lateral = [p[:, 0] for p in pts], [p[:, 1] for p in pts]
        out = [np.zeros(len(p)) for p in pts]
    else:
        tol = meta.get("shapes", {}).get("planarity_tolerance_mm")
        try:
            planar = to_bending_plane(pts, axis, tolerance=DEFAULT_PLANARITY_TOLERANCE if tol is None else tol * 1e-3)
        except ValueError as exc:
            text = str(exc).splitlines()[0]
            m = re.match(r"shape (\d+):? (.*)", text)
            j = int(m.group(1)) - 1 if m else 0
            msg = f"the shape at depth {d[groups[j][0]]:g} mm {m.group(2)}" if m else text
            return [problem(rel, msg, row=int(lines[groups[j][0]]))], None
        axial, lateral, out = list(planar.axial), list(planar.lateral), list(planar.out_of_plane)
    length = length_mm * 1e-3
    shapes = []
    for g, a, v, w in zip(groups, axial, lateral, out):
        depth = float(d[g[0]]) * 1e-3
        far = np.flatnonzero((a > depth + AXIAL_TOLERANCE) | (a < depth - length - AXIAL_TOLERANCE))
        if far.size:
            i = int(g[far[0]])
            return [problem(rel, f"point at axial {a[far[0]] * 1e3:.4g} mm is beyond the needle at depth {depth * 1e3:g} mm "
                            f"(allowed [{(depth - length) * 1e3:g}, {depth * 1e3:g}] mm ± 1 mm)", row=int(lines[i]))], None
        shapes.append(MeasuredShape(depth, np.asarray(a, dtype=float), np.asarray(v, dtype=float), np.asarray(w, dtype=float),
                                    int(lines[g[0]])))
    return [], shapes
