"""CLI pieces for observation sets: ``identify --from/--shape``, ``track-us --csv``, ``segment --csv``.

The options are added to the existing commands by the decorators here; the
work is the library's (:mod:`needlebend.model.observation_files`,
:mod:`needlebend.model.fit`, :mod:`needlebend.imaging.frames`,
:mod:`needlebend.imaging.deflection`). Flags and columns say their units
(mm); a refused input is one line ``error: ...`` with exit code 2.
"""

from __future__ import annotations

import math
from pathlib import Path

import click

from .common import Number, library

__all__ = [
    "identify_observation_options",
    "identify_observations",
    "observation_json",
    "observation_lines",
    "track_us_csv_options",
    "tracked_output",
    "segment_csv_options",
    "segment_output",
]


class Vector(click.ParamType):
    """``X,Y`` or ``X,Y,Z``: ``n`` finite numbers separated by commas (a point or a direction)."""

    def __init__(self, n: int):
        self.n = n
        self.name = "x,y" if n == 2 else "x,y,z"

    def convert(self, value, param, ctx):
        if isinstance(value, (list, tuple)):
            return list(value)
        return _vector(max(param.opts, key=len) if param is not None else "value", value, self.n)


def _vector(name: str, text, n: int):
    """``X,Y[,Z]`` as ``n`` finite numbers, or None."""
    if text is None or isinstance(text, list):
        return text
    try:
        vals = [float(p) for p in str(text).split(",")]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        what = "X,Y" if n == 2 else "X,Y,Z"
        raise click.UsageError(f"{name} must be {what}, {n} finite numbers (got {text!r})")
    return vals


def _read(option: str, path) -> Path:
    p = Path(path)
    if not p.is_file():
        raise click.UsageError(f"{option} {str(p)!r}: no such file")
    return p


# ---------------------------------------------------------------------- identify
def identify_observation_options(f):
    """``--from``, ``--use-depth-mm``, ``--plane-depth-mm``, ``--shape``, the axis options and ``--fit-tilt``."""
    opts = [
        click.option("--from", "from_path", type=click.Path(dir_okay=False, path_type=Path),
                     help="Tracked frames CSV (track-us --csv): depth_mm, deflection_mm[, sd_mm]."),
        click.option("--use-depth-mm", type=Number(positive=True, unit="mm"),
                     help="With --from: only the frame nearest this depth (the papers' one image)."),
        click.option("--plane-depth-mm", type=Number(positive=True, unit="mm"),
                     help="With --from: the probe was held at this tissue depth (shaft offsets in that plane)."),
        click.option("--shape", "shape_path", type=click.Path(dir_okay=False, path_type=Path),
                     help="Shapes CSV: depth_mm, axial_mm, lateral_mm (axis frame) or depth_mm, x_mm, y_mm, z_mm."),
        click.option("--axis-entry-mm", "axis_entry", type=Vector(3), help="3-D shapes: entry point of the insertion axis, X,Y,Z mm."),
        click.option("--axis-direction", type=Vector(3), help="3-D shapes: insertion direction, X,Y,Z."),
        click.option("--reference-shape", type=click.Path(dir_okay=False, path_type=Path),
                     help="3-D shapes: CSV x_mm, y_mm, z_mm of the straight needle; the axis is fitted to it."),
        click.option("--planarity-tolerance-mm", type=Number(positive=True, unit="mm"), default=0.5, show_default=True,
                     help="3-D shapes: largest RMS distance from the bending plane."),
        click.option("--fit-tilt", is_flag=True, help="Fit a small tilt of the reference axis (|t| <= 5 deg)."),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def _axis(shape_path, axis_entry, axis_direction, reference_shape):
    from ..model.observation_files import read_reference_axis
    from ..model.observations import ReferenceAxis

    entry = _vector("--axis-entry-mm", axis_entry, 3)
    direction = _vector("--axis-direction", axis_direction, 3)
    if (entry is None) != (direction is None) and reference_shape is None:
        raise click.UsageError("--axis-entry-mm and --axis-direction go together")
    if reference_shape is not None:
        ref = _read("--reference-shape", reference_shape)
        e = None if entry is None else [v * 1e-3 for v in entry]
        return library(lambda: read_reference_axis(ref, entry=e)).axis
    if entry is None:
        return None
    return library(lambda: ReferenceAxis.make([v * 1e-3 for v in entry], direction), {"direction": "--axis-direction"})


def identify_observations(model, tip_load_n, k1, *, from_path, use_depth_mm, plane_depth_mm, shape_path, axis_entry,
                          axis_direction, reference_shape, planarity_tolerance_mm, fit_tilt, deflection_sd_mm):
    """The observation set of ``--from``/``--shape`` fitted (:func:`needlebend.model.fit.fit_observations`)."""
    from ..model.fit import fit_observations
    from ..model.observation_files import read_shapes, read_tracked
    from ..model.observations import ObservationSet

    if from_path is None and (use_depth_mm is not None or plane_depth_mm is not None):
        raise click.UsageError("--use-depth-mm and --plane-depth-mm go with --from")
    if shape_path is None and (axis_entry or axis_direction or reference_shape):
        raise click.UsageError("--axis-entry-mm, --axis-direction and --reference-shape go with --shape")
    sd = None if deflection_sd_mm is None else deflection_sd_mm * 1e-3
    parts = []
    if from_path is not None:
        src = _read("--from", from_path)
        parts += library(lambda: read_tracked(
            src, sd=sd, plane_depth=None if plane_depth_mm is None else plane_depth_mm * 1e-3,
            use_depth=None if use_depth_mm is None else use_depth_mm * 1e-3,
        )).observations
    planar = None
    if shape_path is not None:
        src = _read("--shape", shape_path)
        axis = _axis(shape_path, axis_entry, axis_direction, reference_shape)
        shapes, planar = library(lambda: read_shapes(src, axis=axis, sd=sd, tolerance=planarity_tolerance_mm * 1e-3))
        parts += shapes.observations
    obs = library(lambda: ObservationSet(tuple(parts), axis=None if planar is None else planar.axis))
    q = None
    if tip_load_n is not None:
        q = library(lambda: model.check_tip_load(tip_load_n), {"tip_load": "--tip-load-n"})
    return library(lambda: fit_observations(model, obs, tip_load=q, k1=k1, fit_tilt=fit_tilt),
                   {"tip_load": "--tip-load-n", "k1": "--k1"}), planar


def observation_lines(result, planar=None) -> list[tuple[str, str]]:
    """(label, text) rows for the summary of an observation-set fit."""
    det = result.details
    rows = [("tip load Q (N)", f"{result.tip_load:.6g}" + (" (fitted)" if det.tip_load_fitted else " (given)")),
            ("identifiability", det.verdict)]
    if det.tilt_fitted:
        deepest = float(max(det.observation_set.depths))
        rows.append(("axis tilt", f"{math.degrees(det.tilt):+.3f} deg (moves the axis {det.tilt_shift(deepest) * 1e3:+.3f} mm "
                                  f"at {deepest * 1e3:g} mm)"))
    if planar is not None and planar.normal is not None:
        rows.append(("out of the bending plane", f"{planar.out_of_plane_rms * 1e3:.3g} mm RMS, max {planar.out_of_plane_max * 1e3:.3g} mm"))
    if not result.converged:
        rows.append(("[yellow]note[/yellow]", "[yellow]not converged (see identifiability)[/yellow]"))
    return rows


def observation_json(result, planar=None) -> dict:
    """Extra JSON keys of an observation-set fit."""
    det = result.details
    out = {
        "tip_load_n": result.tip_load,
        "tip_load_fitted": det.tip_load_fitted,
        "converged": result.converged,
        "condition_number": result.condition_number,
        "verdict": det.verdict,
        "parameter_sd": det.parameter_sd,
        "observations": len(det.observation_set),
        "points": det.observation_set.n_points,
    }
    if det.tilt_fitted:
        out["axis_tilt_deg"] = math.degrees(det.tilt)
    if planar is not None and planar.normal is not None:
        out["out_of_plane_rms_mm"] = planar.out_of_plane_rms * 1e3
    return out


# ---------------------------------------------------------------------- track-us
def track_us_csv_options(f):
    """``--csv``, ``--depth-transform``, ``--depth-direction``."""
    f = click.option("--depth-direction", type=Vector(3), help="Insertion direction in the transform's frame, X,Y,Z (default: fitted to the travel).")(f)
    f = click.option("--depth-transform", help="PLUS transform giving the depth, e.g. NeedleToReference (default: the first known name in the file).")(f)
    f = click.option("--csv", "csv_path", type=click.Path(dir_okay=False, path_type=Path),
                     help="Write one row per frame: frame, time_s, depth_mm, deflection_mm, confidence, ...")(f)
    return f


def tracked_output(seq, result, csv_out, depth_transform, depth_direction):
    """The frames' depths and signed deflections (:func:`needlebend.imaging.frames.tracked_frames`); the CSV written.

    ``csv_out`` is the --csv path already checked by ``output_file`` (or None). Depths are required
    (errors exit 2) when asked for by --csv or --depth-transform; otherwise a missing depth is a note.
    """
    from ..imaging.frames import tracked_frames

    direction = _vector("--depth-direction", depth_direction, 3)
    strict = csv_out is not None or depth_transform is not None
    frames = library(lambda: tracked_frames(seq, result, transform=depth_transform, direction=direction, strict=strict),
                     {"transform": "--depth-transform", "direction": "--depth-direction"})
    if csv_out is not None:
        csv_out.write_text(frames.to_csv())
    return frames


# ---------------------------------------------------------------------- segment
def segment_csv_options(f):
    """``--csv``, ``--depth-mm``, ``--insertion-direction``, ``--reference-image``."""
    f = click.option("--reference-image", type=click.Path(dir_okay=False, path_type=Path),
                     help="An image of the straight needle (same view): the unbent axis is fitted to it.")(f)
    f = click.option("--insertion-direction", type=Vector(2), help="Insertion direction in the image, X,Y (default: the tangent at the entry).")(f)
    f = click.option("--depth-mm", type=Number(positive=True, unit="mm"), help="Insertion depth of this image: adds depth_mm to --csv.")(f)
    f = click.option("--csv", "csv_path", type=click.Path(dir_okay=False, path_type=Path),
                     help="Write the shaft points: [depth_mm,] axial_mm, lateral_mm, x_mm, y_mm (from the unbent axis).")(f)
    return f


def segment_output(seg, h, origin, csv_out, depth_mm, insertion_direction, reference_seg=None):
    """The shaft's deflection from the unbent axis (:func:`needlebend.imaging.deflection.shaft_deflection`); the CSV written.

    ``csv_out`` is the --csv path already checked by ``output_file`` (or None); ``reference_seg`` the
    segmentation of ``--reference-image`` (the caller segments it like the image).
    """
    from ..imaging.deflection import axis_from_segmentation, shaft_deflection
    from ..model.observation_files import format_shape

    direction = _vector("--insertion-direction", insertion_direction, 2)
    axis = None
    if reference_seg is not None:
        axis = library(lambda: axis_from_segmentation(reference_seg, h, origin=origin)).axis
    shaft = library(lambda: shaft_deflection(seg, h, origin=origin, axis=axis, direction=direction),
                    {"direction": "--insertion-direction"})
    if csv_out is not None:
        depth = None if depth_mm is None else depth_mm * 1e-3
        csv_out.write_text(format_shape(shaft.axial, shaft.lateral, depth_m=depth, x_m=shaft.x, y_m=shaft.y))
    return shaft
