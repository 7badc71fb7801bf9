"""CSV files of observations: tracked frames (``track-us --csv``) and needle shapes.

Lengths in the files are mm and times s, as the column names say; the
functions return SI (:mod:`.observations`). Empty cells are missing values.

Tracked frames (one row per frame, written by ``needlebend track-us --csv``)
    ``frame, time_s, depth_mm, deflection_mm, confidence`` (and, written by
    ``track-us``, ``found, dx_mm, dy_mm, out_of_plane_mm``). Read: ``depth_mm``
    and ``deflection_mm`` (rows with either empty are left out), optional
    ``sd_mm``. Rows are frames in time order: a depth that falls back is
    refused (:func:`~.observations.check_depths_forward`).
Shapes (one row per point; rows of one shape share ``depth_mm``)
    2-D, in the frame of the unbent axis: ``depth_mm, axial_mm, lateral_mm``
    (axial from the entry point along the axis, lateral positive along the
    tip load). 3-D, in the lab's frame: ``depth_mm, x_mm, y_mm, z_mm``,
    reduced to the bending plane of a given axis
    (:func:`~.shapes.to_bending_plane`). Optional ``sd_mm`` (one value per
    shape).
Straight reference (for :func:`~.axis.fit_axis`)
    ``x_mm, y_mm[, z_mm]``: points along the straight needle, toward the tip.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from .axis import AxisFit, fit_axis
from .observations import Observation, ObservationSet, ReferenceAxis, tracked_observations
from .shapes import DEFAULT_PLANARITY_TOLERANCE, PlanarShapes, shape_observations

__all__ = [
    "TRACKED_COLUMNS",
    "read_table",
    "read_tracked",
    "read_shapes",
    "read_reference_axis",
    "format_tracked",
    "format_shape",
    "nearest_frame",
]

#: Columns ``track-us --csv`` writes, in order.
TRACKED_COLUMNS = ("frame", "time_s", "depth_mm", "deflection_mm", "confidence", "found", "dx_mm", "dy_mm", "out_of_plane_mm")


def read_table(path, required, optional=()) -> dict[str, np.ndarray]:
    """Numeric columns of a CSV file with a header line, as float arrays (empty cells NaN).

    Raises ValueError naming the file and the first missing column (with the
    columns present) or the first cell that is not a number (with its line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ValueError(f"{str(path)!r}: cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{str(path)!r}: not a text CSV file") from None
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise ValueError(f"{str(path)!r} is empty: a header line and rows are expected")
    header = [c.strip() for c in rows[0]]
    for name in required:
        if name not in header:
            raise ValueError(f"{str(path)!r} has no column {name!r}; its columns: {', '.join(header)}")
    if len(rows) < 2:
        raise ValueError(f"{str(path)!r} has a header but no rows")
    out = {}
    for name in list(required) + [c for c in optional if c in header]:
        j = header.index(name)
        col = np.full(len(rows) - 1, np.nan)
        for i, r in enumerate(rows[1:]):
            cell = r[j].strip() if j < len(r) else ""
            if cell == "":
                continue
            try:
                col[i] = float(cell)
            except ValueError:
                raise ValueError(f"{str(path)!r} line {i + 2}, column {name!r}: not a number ({cell!r})") from None
            if not math.isfinite(col[i]):
                raise ValueError(f"{str(path)!r} line {i + 2}, column {name!r}: must be finite (got {cell!r})")
        out[name] = col
    return out


def _one_sd(path, sd_col: np.ndarray | None, what: str) -> float | None:
    if sd_col is None or np.all(np.isnan(sd_col)):
        return None
    vals = np.unique(sd_col[np.isfinite(sd_col)])
    if vals.size != 1 or np.any(np.isnan(sd_col)):
        raise ValueError(f"{str(path)!r}: sd_mm must be one value for {what} (got {', '.join(f'{v:g}' for v in vals)})")
    if not vals[0] > 0:
        raise ValueError(f"{str(path)!r}: sd_mm must be > 0 mm (got {vals[0]:g})")
    return float(vals[0]) * 1e-3


def read_tracked(path, *, sd: float | None = None, plane_depth: float | None = None, use_depth: float | None = None,
                 depth_tolerance: float = 1e-3) -> ObservationSet:
    """Tip (or fixed-plane) observations from a tracked-frames CSV (module docstring).

    Parameters
    ----------
    path : str or Path
    sd : float, optional
        SD of each deflection, m; overrides an ``sd_mm`` column.
    plane_depth : float, optional
        A probe held at this tissue depth, m: the frames are shaft offsets there.
    use_depth : float, optional
        Use only the frame nearest this depth (m), as the papers use one image;
        it must lie within ``depth_tolerance`` (m).
    """
    cols = read_table(path, ("depth_mm", "deflection_mm"), ("sd_mm",))
    d, v = cols["depth_mm"] * 1e-3, cols["deflection_mm"] * 1e-3
    if sd is None:
        sd = _one_sd(path, cols.get("sd_mm"), "all frames")
    obs = tracked_observations(d, v, sd=sd, plane_depth=plane_depth, source=str(path))
    if use_depth is None:
        return obs
    return ObservationSet((nearest_frame(obs, use_depth, depth_tolerance),), source=str(path))


def nearest_frame(obs: ObservationSet, depth: float, tolerance: float = 1e-3) -> Observation:
    """The observation nearest ``depth`` (m); ValueError unless within ``tolerance`` (m)."""
    depths = obs.depths
    j = int(np.argmin(np.abs(depths - depth)))
    if abs(depths[j] - depth) > tolerance:
        raise ValueError(
            f"no frame within {tolerance * 1e3:g} mm of depth {depth * 1e3:g} mm: the frames span "
            f"{depths.min() * 1e3:.3f} to {depths.max() * 1e3:.3f} mm (nearest {depths[j] * 1e3:.3f} mm)"
        )
    return obs.observations[j]


def read_shapes(
    path,
    *,
    axis: ReferenceAxis | None = None,
    sd: float | None = None,
    tolerance: float = DEFAULT_PLANARITY_TOLERANCE,
) -> tuple[ObservationSet, PlanarShapes | None]:
    """Shape observations from a shapes CSV, 2-D (axis frame) or 3-D (lab frame, needs ``axis``).

    Returns the observation set and, for 3-D points, the planar reduction
    (its out-of-plane residual); None for 2-D.
    """
    probe = read_table(path, ("depth_mm",), ("axial_mm", "lateral_mm", "x_mm", "y_mm", "z_mm", "sd_mm"))
    is_2d = "axial_mm" in probe or "lateral_mm" in probe
    if is_2d:
        cols = read_table(path, ("depth_mm", "axial_mm", "lateral_mm"), ("sd_mm",))
        pts = np.column_stack([cols["axial_mm"], cols["lateral_mm"]]) * 1e-3
    else:
        cols = read_table(path, ("depth_mm", "x_mm", "y_mm", "z_mm"), ("sd_mm",))
        pts = np.column_stack([cols["x_mm"], cols["y_mm"], cols["z_mm"]]) * 1e-3
        if axis is None:
            raise ValueError(
                f"{str(path)!r} has 3-D points (x_mm, y_mm, z_mm): the reference axis is needed (give the entry "
                "point and direction, or a straight reference shape)"
            )
        if axis.dim != 3:
            raise ValueError("the reference axis of 3-D points must be 3-D")
    depth = cols["depth_mm"]
    if np.any(np.isnan(depth)):
        raise ValueError(f"{str(path)!r}: depth_mm must be given on every row (line {int(np.flatnonzero(np.isnan(depth))[0]) + 2})")
    groups = [np.flatnonzero(depth == dv) for dv in dict.fromkeys(depth.tolist())]
    sds = [_one_sd(path, cols["sd_mm"][g], f"the shape at {depth[g[0]]:g} mm") if "sd_mm" in cols else None
           for g in groups]
    if sd is not None:
        sds = [sd] * len(groups)
    if is_2d:
        for g in groups:
            if np.any(np.isnan(pts[g])):
                raise ValueError(f"{str(path)!r}: the shape at depth {depth[g[0]]:g} mm has an empty cell")
        obs = tuple(Observation.shape(depth[g[0]] * 1e-3, pts[g, 0], pts[g, 1], s) for g, s in zip(groups, sds))
        return ObservationSet(obs, axis=axis, source=str(path)), None
    if len(set(sds)) > 1:
        raise ValueError(f"{str(path)!r}: sd_mm must be the same for every 3-D shape")
    set_, planar = shape_observations(
        [depth[g[0]] * 1e-3 for g in groups], [pts[g] for g in groups], axis, sd=sds[0], tolerance=tolerance,
        source=str(path),
    )
    return set_, planar


def read_reference_axis(path, *, entry=None) -> AxisFit:
    """The unbent axis fitted to a straight reference shape CSV (``x_mm, y_mm[, z_mm]``)."""
    probe = read_table(path, ("x_mm", "y_mm"), ("z_mm",))
    cols = [probe["x_mm"], probe["y_mm"]] + ([probe["z_mm"]] if "z_mm" in probe else [])
    pts = np.column_stack(cols) * 1e-3
    if np.any(np.isnan(pts)):
        raise ValueError(f"{str(path)!r}: the reference points must have every coordinate")
    return fit_axis(pts, entry=entry)


def format_tracked(frame, time_s, depth_m, deflection_m, confidence, found, dx_m, dy_m, out_of_plane_m) -> str:
    """The tracked-frames CSV text (:data:`TRACKED_COLUMNS`), mm and s; NaN as empty cells."""

    def cell(x, fmt):
        return "" if x is None or not math.isfinite(float(x)) else fmt.format(float(x))

    lines = [",".join(TRACKED_COLUMNS)]
    for row in zip(frame, time_s, depth_m, deflection_m, confidence, found, dx_m, dy_m, out_of_plane_m):
        i, t, d, v, c, f, dx, dy, w = row
        lines.append(",".join([
            str(int(i)), cell(t, "{:.6f}"), cell(d * 1e3, "{:.4f}"), cell(v * 1e3, "{:.4f}"), cell(c, "{:.3f}"),
            "1" if f else "0", cell(dx * 1e3, "{:.4f}"), cell(dy * 1e3, "{:.4f}"), cell(w * 1e3, "{:.4f}"),
        ]))
    return "\n".join(lines) + "\n"


def format_shape(axial_m, lateral_m, *, depth_m: float | None = None, x_m=None, y_m=None) -> str:
    """A 2-D shape CSV text (``depth_mm`` when given, ``axial_mm, lateral_mm``, then ``x_mm, y_mm`` when given).

    With ``depth_m`` it is a shape file :func:`read_shapes` reads (``segment --csv --depth-mm``).
    """
    a = np.asarray(axial_m, dtype=float).reshape(-1)
    v = np.asarray(lateral_m, dtype=float).reshape(-1)
    cols = ([np.full(a.size, depth_m)] if depth_m is not None else []) + [a, v]
    names = (["depth_mm"] if depth_m is not None else []) + ["axial_mm", "lateral_mm"]
    if x_m is not None and y_m is not None:
        cols += [np.asarray(x_m, dtype=float).reshape(-1), np.asarray(y_m, dtype=float).reshape(-1)]
        names += ["x_mm", "y_mm"]
    lines = [",".join(names)]
    for row in zip(*cols):
        lines.append(",".join(f"{float(c) * 1e3:.4f}" for c in row))
    return "\n".join(lines) + "\n"
