r"""Convert a folder of per-depth point files (one 3-D point per line) into a dataset with shape files.

A stereo-camera or tracker lab often saves one text file per insertion depth,
each line one point of the needle's centreline::

    POINTS/
      01/075.txt     x y z of each point, mm (spaces, tabs, commas or semicolons; '#' comments)
      01/080.txt     the depth is the first number in the file name: 80 mm
      02/075.5mm.txt
      reference.txt  optional: the straight needle before insertion, toward its tip on the surface (the axis)

One sub-folder per insertion (its name is the insertion id), or the files
directly in ``POINTS/`` for one insertion (id ``01``). :func:`convert_point_files`
writes the dataset (:mod:`needlebend.experiments.dataset`): per insertion the
shape file ``shapes/<id>.csv`` (``depth_mm, x_mm, y_mm, z_mm``) and the table
``insertions/<id>.csv`` whose ``tip_deflection_mm`` is the lateral position of
each shape's deepest point in the bending plane through the reference axis
(:func:`needlebend.model.shapes.to_bending_plane`). The axis is the
metadata's ``axis`` (``entry_mm``, ``direction``), or fitted to
``reference.txt`` (:func:`needlebend.model.axis.fit_axis`: points of the
straight needle ordered toward its tip, which touches the tissue surface, so
the entry is its last point unless the metadata gives ``axis.entry_mm``). The written dataset is
validated; every problem names the file and the line.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..model.axis import fit_axis
from ..model.observations import ReferenceAxis
from ..model.shapes import DEFAULT_PLANARITY_TOLERANCE, to_bending_plane
from .dataset import InsertionTable, write

__all__ = ["POINT_SUFFIXES", "convert_point_files", "depth_from_name", "read_point_file"]

#: File name endings read as point files.
POINT_SUFFIXES = (".txt", ".csv", ".xyz", ".dat")
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def read_point_file(path) -> np.ndarray:
    """The 3-D points of one file, mm, shape (k, 3); ValueError naming the file and line for anything else."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read as text ({type(exc).__name__})") from None
    pts = []
    for n, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        fields = [f for f in re.split(r"[\s,;]+", body) if f]
        if len(fields) != 3:
            raise ValueError(f"{path}, line {n}: must hold one 3-D point x y z (got {len(fields)} values)")
        try:
            p = [float(f) for f in fields]
        except ValueError:
            raise ValueError(f"{path}, line {n}: must be three numbers (got {body!r})") from None
        if not all(math.isfinite(v) for v in p):
            raise ValueError(f"{path}, line {n}: must be finite (got {body!r})")
        pts.append(p)
    if len(pts) < 3:
        raise ValueError(f"{path}: a shape needs at least 3 points (got {len(pts)})")
    return np.asarray(pts)


def depth_from_name(path) -> float:
    """The insertion depth in mm: the first number in the file's name (``075.txt``, ``depth_80.5mm.csv``)."""
    m = _NUMBER.search(Path(path).stem)
    if not m:
        raise ValueError(f"{path}: the file name must give the depth in mm, e.g. 075.txt (got {Path(path).name!r})")
    return float(m.group(0))


def _point_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in POINT_SUFFIXES
                  and p.name != "reference.txt")


def _axis(src: Path, metadata: Mapping) -> ReferenceAxis:
    block = metadata.get("axis")
    if block is not None and "direction" in block:
        return ReferenceAxis.make(np.asarray(block["entry_mm"], dtype=float) * 1e-3, np.asarray(block["direction"], dtype=float))
    ref = src / "reference.txt"
    if not ref.is_file():
        raise ValueError(f"{src}: the reference axis is needed: give metadata axis (entry_mm, direction) or a "
                         "reference.txt of the straight needle")
    pts = read_point_file(ref) * 1e-3
    # the straight needle's tip touches the surface: its last point (ordered toward the tip) is the entry
    entry = pts[-1] if block is None else np.asarray(block["entry_mm"], dtype=float) * 1e-3
    return fit_axis(pts, entry=entry).axis


def _insertion(ins_id: str, files: list[Path], axis: ReferenceAxis, tolerance: float) -> InsertionTable:
    depths = np.array([depth_from_name(f) for f in files])
    order = np.argsort(depths, kind="stable")
    files, depths = [files[i] for i in order], depths[order]
    same = np.flatnonzero(np.diff(depths) == 0)
    if same.size:
        raise ValueError(f"{files[same[0]]} and {files[same[0] + 1].name} give one depth ({depths[same[0]]:g} mm)")
    shapes = [read_point_file(f) for f in files]
    try:
        planar = to_bending_plane([s * 1e-3 for s in shapes], axis, tolerance=tolerance)
    except ValueError as exc:
        msg = str(exc).splitlines()[0]
        m = re.match(r"shape (\d+)(.*)", msg)
        raise ValueError(f"{files[int(m.group(1)) - 1]}{m.group(2)}" if m else f"insertion {ins_id}: {msg}") from None
    tips = [float(v[int(np.argmax(a))]) * 1e3 for a, v in zip(planar.axial, planar.lateral)]
    pts = np.vstack(shapes)
    cols = {"depth_mm": np.repeat(depths, [len(s) for s in shapes]), "x_mm": pts[:, 0], "y_mm": pts[:, 1], "z_mm": pts[:, 2]}
    return InsertionTable(ins_id, {"depth_mm": depths, "tip_deflection_mm": np.array(tips)}, shapes=cols)


def convert_point_files(src, out, metadata: Mapping, *, force: bool = False) -> Path:
    """Write a dataset from a folder of per-depth point files (module docstring).

    Parameters
    ----------
    src : path
        The folder of point files (one sub-folder per insertion, or the files of one).
    out : path
        The dataset folder to write; must not exist or be empty unless ``force``.
    metadata : mapping
        ``metadata.json`` without ``insertions`` (filled in): ``name``, ``needle``, ``tissue``,
        ``measurement`` and, unless ``reference.txt`` gives it, ``axis``.
    force : bool

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        No point files, an unreadable file or line, two files of one depth, a non-planar shape (one line, naming
        the file); :class:`needlebend.experiments.dataset.DatasetError` when the written dataset does not validate.
    """
    src = Path(src)
    if not src.is_dir():
        raise ValueError(f"{src}: must be a folder of point files")
    axis = _axis(src, metadata)
    if axis.dim != 3:
        raise ValueError(f"the axis must be 3-D for 3-D points (got {axis.dim} coordinates)")
    groups = {p.name: _point_files(p) for p in sorted(src.iterdir()) if p.is_dir()}
    groups = {k: v for k, v in groups.items() if v} or ({"01": _point_files(src)} if _point_files(src) else {})
    if not groups:
        raise ValueError(f"{src}: holds no point files ({', '.join(POINT_SUFFIXES)}), in it or in sub-folders")
    tol_mm = metadata.get("shapes", {}).get("planarity_tolerance_mm")
    tol = DEFAULT_PLANARITY_TOLERANCE if tol_mm is None else tol_mm * 1e-3
    tables = [_insertion(k, files, axis, tol) for k, files in groups.items()]
    meta = dict(metadata)
    if "direction" not in metadata.get("axis", {}):  # fitted here: recorded, with where it came from
        meta["axis"] = {"entry_mm": [float(v) * 1e3 for v in axis.entry], "direction": [float(v) for v in axis.direction],
                        "source": "fitted to reference.txt (straight needle)"}
    return write(out, meta, tables, force=force)
