r"""The experiment dataset format: one folder per experiment.

Layout
------
::

    EXPERIMENT/
      metadata.json              needle, tissue, units, sensor offset, probe pose, pixel spacing
      insertions/<id>.csv        one table per insertion (path given in metadata)
      axial/<id>.csv             optional: axial force through a thin sample (tip-load identification)
      truth/<id>.npz             optional: simulated needle shapes (simulated datasets)
      shapes/<id>.csv            optional: measured needle shapes, 2-D or 3-D points per depth
                                 (:mod:`needlebend.experiments.shape_files`; the reference ``axis``)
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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._checks import check_output_folder
from ..model.needle import Needle
from ..sensing.recordings import AxialForceRecording
from .validation import COLUMNS, REQUIRED_COLUMNS, DatasetError, Problem, scan, schema

FORMAT = "needlebend-experiment"
FORMAT_VERSION = 1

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
    shapes : tuple of MeasuredShape
        The insertion's measured needle shapes in the bending plane
        (:mod:`needlebend.experiments.shape_files`), in increasing depth; empty without a shape file.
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
    shapes: tuple = ()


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
    def axis(self):
        """The dataset's reference axis (:class:`needlebend.model.observations.ReferenceAxis`, SI), or None."""
        from .shape_files import axis_of

        return axis_of(self.metadata, {})

    @property
    def instrument(self) -> str:
        """The camera or probe kind that measured the tip deflection (metadata ``measurement.instrument``), or ""."""
        return str(self.metadata["measurement"].get("instrument", ""))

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
    shapes : mapping, optional
        Columns of ``shapes/<id>.csv`` (:mod:`needlebend.experiments.shape_files`): ``depth_mm`` and
        ``axial_mm``, ``lateral_mm`` or ``x_mm``, ``y_mm``[, ``z_mm``], one row per point.
    """

    id: str
    columns: Mapping[str, object]
    axial: Mapping[str, np.ndarray] | None = None
    truth: Mapping[str, np.ndarray] | None = None
    shapes: Mapping[str, np.ndarray] | None = None


def validate(root) -> list[Problem]:
    """Every problem of the dataset folder ``root`` (empty list: it is valid)."""
    return scan(root)[0]


def load(root) -> Dataset:
    """Validate and read a dataset; SI units inside.

    Raises
    ------
    DatasetError
        Listing every problem (``.problems``); ``str()`` is the first, one line.
    """
    probs, meta, parsed = scan(root)
    if probs:
        raise DatasetError(probs)
    root = Path(root)
    nd = meta["needle"]
    needle = Needle(nd["length_mm"] * 1e-3, nd["youngs_modulus_gpa"] * 1e9, nd["outer_radius_mm"] * 1e-3, nd["inner_radius_mm"] * 1e-3)
    out = []
    for ins, (values, images, lines), axial, shapes in parsed:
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
                shapes=tuple(shapes) if shapes is not None else (),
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
    root = check_output_folder("root", root, force=force)
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "units": {"length": "mm", "force": "N", "moment": "N*m", "angle": "deg", "time": "s"}}
    meta.update({k: v for k, v in metadata.items() if k != "insertions"})
    listed = []
    for ins in insertions:
        entry = {"id": ins.id, "table": f"insertions/{ins.id}.csv"}
        _write_table(root / entry["table"], ins.columns)
        if ins.axial is not None:
            entry["axial_force_table"] = f"axial/{ins.id}.csv"
            _write_table(root / entry["axial_force_table"], ins.axial)
        if ins.shapes is not None:
            entry["shapes"] = f"shapes/{ins.id}.csv"
            _write_table(root / entry["shapes"], ins.shapes)
        if ins.truth is not None:
            entry["truth"] = f"truth/{ins.id}.npz"
            (root / "truth").mkdir(parents=True, exist_ok=True)
            # uncompressed: zlib saves ~20 % of these floats' bytes and takes ~20 ms an insertion
            np.savez(root / entry["truth"], **{k: np.asarray(v) for k, v in ins.truth.items()})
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
