"""CLI commands ``track-us`` and ``segment``.

:func:`register` adds both to the main ``needlebend`` group::

    needlebend track-us FRAMES... --pixel-spacing-mm 0.1 [--start-px X,Y] [--needle-radius-mm 0.635]
                                  [--roi X0,Y0,X1,Y1] [--json] [--overlay out_dir/] [--force] [--csv ...]
    needlebend segment IMAGE --mm-per-px 0.2 [--entry-px X,Y] [--inserted-length-mm 80]
                             [--polarity dark|bright|auto] [--roi X0,Y0,X1,Y1] [--method ridge|paper]
                             [--scan-region auto|none] [--json] [--overlay out.png] [--force] [--csv ...]

Lengths are mm and positions pixels on the command line (the option names
say so); the library works in metres. The pixel spacing comes from the
option when given, else from the file (DICOM, PLUS metafile, NRRD); one of the
two is required. ``--json`` prints one JSON object (missing frames have
``null`` positions); otherwise rich tables for people. The rules (ROI,
tracking window, "no needle") and the overlays live in the library
(:mod:`needlebend.imaging.region`, :mod:`needlebend.imaging.overlays`); these
commands only parse and print. ``segment`` exits with 1 and the reason when
the image holds no needle (``"found": false`` with ``--json``).

Errors
------
Bad input -- an unreadable file, a spacing out of range, a start or entry
point outside the image, a bad ROI, a tracking window larger than the image, an inserted length
longer than the visible needle -- is raised as :class:`click.UsageError`
with one line naming the option and the allowed range; the main entry point
prints ``error: <message>`` and exits with 2. Overlays never replace an input
file, and replace an existing output only with ``--force``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click
import numpy as np

from .common import Number, emit_json, in_range, library, output_file, parse_numbers, plural, reword
from .observations import segment_csv_options, segment_output, track_us_csv_options, tracked_output

if TYPE_CHECKING:
    from ..imaging.io import ImageSequence

__all__ = ["register", "track_us_cmd", "segment_cmd"]

MAX_SPACING_MM = 10.0
MAX_RADIUS_MM = 10.0
MAX_LENGTH_MM = 10_000.0


#: segment()'s parameter names in its messages -> this command's flags
_SEGMENT_FLAGS = {"entry_px": "--entry-px", "polarity": "--polarity", "inserted_length_m": "--inserted-length-mm",
                  "the pixel spacing": "--mm-per-px"}

# ---------------------------------------------------------------------- parsing
def _pair(name: str, text: str | None) -> tuple[float, float] | None:
    """Parse ``X,Y`` (two finite numbers)."""
    return parse_numbers(name, text, (2,), layout="X,Y in pixels, e.g. 120,80")


def _roi(text: str | None) -> tuple[float, float, float, float] | None:
    """Parse ``--roi X0,Y0,X1,Y1`` (four numbers; the library checks them against the image)."""
    return parse_numbers("--roi", text, (4,), layout="X0,Y0,X1,Y1 in pixels, e.g. 60,40,600,460")


def _spacing_mm(name: str, text: str | None) -> tuple[float, float] | None:
    """Parse ``S`` or ``SX,SY`` in mm, each in (0, 10]."""
    if text is None:
        return None
    try:
        parts = [float(p) for p in text.split(",")]
    except ValueError:
        raise click.UsageError(f"{name} must be a number of mm, or X,Y (got {text!r})") from None
    if len(parts) not in (1, 2):
        raise click.UsageError(f"{name} must be one value or X,Y (got {text!r})")
    for v in parts:
        if not math.isfinite(v) or not (0 < v <= MAX_SPACING_MM):
            raise click.UsageError(f"{name} must be in (0, {MAX_SPACING_MM:g}] mm (got {text!r})")
    return (parts[0], parts[-1])


_in_range = in_range  # the shared check (cli/common.py)


def _read(paths) -> ImageSequence:
    from ..imaging.io import read_sequence

    try:
        return read_sequence([Path(p) for p in paths])
    except ValueError as exc:
        raise click.UsageError(str(exc).splitlines()[0]) from None


def _resolve_spacing_m(option: str, given_mm, seq) -> tuple[tuple[float, float], str]:
    """The spacing (x, y) in m and where it came from ('option' or 'file')."""
    if given_mm is not None:
        if seq.spacing_m is not None:
            file_mm = (seq.spacing_m[0] * 1e3, seq.spacing_m[1] * 1e3)
            if any(abs(a - b) > 0.01 * b for a, b in zip(given_mm, file_mm)):
                click.echo(
                    f"warning: {option} {given_mm[0]:g},{given_mm[1]:g} differs from the file's "
                    f"{file_mm[0]:g},{file_mm[1]:g} mm; using {option}",
                    err=True,
                )
        return (given_mm[0] * 1e-3, given_mm[1] * 1e-3), "option"
    if seq.spacing_m is None:
        raise click.UsageError(f"{option} is required: {seq.source} gives no pixel spacing")
    return seq.spacing_m, "file"


def _echo(table_rows, title, columns, lines=()):
    from rich.console import Console
    from rich.table import Table

    console = Console()
    for line in lines:
        console.print(line)
    table = Table(title=title)
    for c in columns:
        table.add_column(c, justify="right")
    for r in table_rows:
        table.add_row(*r)
    console.print(table)


def _num(x, fmt="{:.3f}"):
    return None if x is None or not math.isfinite(x) else float(fmt.format(x))


# ---------------------------------------------------------------------- track-us
_TRACK_FLAGS = {"start_px": "--start-px"}


def _overlay_targets(overlay_dir, n_frames: int, frames, force: bool) -> list[Path]:
    """The overlay PNGs to write (none without ``--overlay``), checked before any work."""
    if overlay_dir is None:
        return []
    if overlay_dir.exists() and not overlay_dir.is_dir():
        raise click.UsageError(f"--overlay {str(overlay_dir)!r} is a file; give a folder")
    targets = [overlay_dir / f"overlay_{i:04d}.png" for i in range(n_frames)]
    inputs = {Path(p).resolve() for p in frames if Path(p).exists()}
    for t in targets:
        if t.exists() and t.resolve() in inputs:
            raise click.UsageError(f"--overlay would replace the input {str(t)!r}; choose another folder")
    existing = [t for t in targets if t.exists()]
    if existing and not force:
        raise click.UsageError(f"--overlay {str(existing[0])!r} exists; pass --force to replace it")
    return targets


def _track(seq, spacing_m, radius_m, start, roi):
    """:func:`~needlebend.imaging.transverse.track` (or in the ROI), its rules' errors said with the flags."""
    from ..imaging.region import check_tracking_window, track_in_roi
    from ..imaging.transverse import check_start_px, track

    if start is not None:
        library(lambda: check_start_px(start, seq.shape), _TRACK_FLAGS)
    try:
        check_tracking_window(radius_m, spacing_m, seq.shape)
    except ValueError as exc:
        raise click.UsageError(f"{exc} (--pixel-spacing-mm, --needle-radius-mm)") from None
    try:
        if roi is None:
            return track(seq.frames, spacing_m, radius_m, start_px=start, origin_m=seq.origin_m)
        return track_in_roi(seq.frames, spacing_m, roi, needle_radius_m=radius_m, start_px=start, origin_m=seq.origin_m)
    except ValueError as exc:
        raise click.UsageError(f"{seq.source}: {str(exc).splitlines()[0]}") from None


def _track_records(seq, result, tracked) -> list[dict]:
    """One JSON-ready record per frame (mm; None where the needle was not found)."""
    defl = result.deflection_m
    records = []
    for i in range(seq.n_frames):
        f = bool(result.found[i])
        rec = {
            "index": i,
            "x_mm": _num(result.x_m[i] * 1e3) if f else None,
            "y_mm": _num(result.y_m[i] * 1e3) if f else None,
            "found": f,
            "confidence": _num(result.confidence[i]),
            "dx_mm": _num(defl[i, 0] * 1e3) if f else None,
            "dy_mm": _num(defl[i, 1] * 1e3) if f else None,
            "depth_mm": _num(tracked.depth_m[i] * 1e3),
            "deflection_mm": _num(tracked.deflection_m[i] * 1e3),
        }
        if seq.timestamps_s is not None:
            rec["time_s"] = _num(seq.timestamps_s[i], "{:.6f}")
        records.append(rec)
    return records


def _print_track(seq, result, tracked, records, spacing_m, source, csv_out, targets, overlay_dir) -> None:
    """The rich summary lines and the per-frame table."""
    lines = [
        f"[bold]{plural(seq.n_frames, 'frame')}[/bold] from {seq.source}; pixel {spacing_m[0] * 1e3:g} x {spacing_m[1] * 1e3:g} mm ({source});"
        f" needle found in {int(result.found.sum())} of {seq.n_frames}",
        f"unbent axis at x = {result.axis_m[0] * 1e3:.3f} mm, y = {result.axis_m[1] * 1e3:.3f} mm"
        if np.all(np.isfinite(result.axis_m))
        else "unbent axis: not found",
    ]
    lines.append(f"depth from {tracked.depth_from}" if tracked.depth_from else tracked.depth_note)
    if csv_out is not None:
        lines.append(f"frames written to {csv_out}")
    if targets:
        lines.append(f"overlays: {overlay_dir}/overlay_0000.png ... ({len(targets)} files)")
    fmt = lambda v: "—" if v is None else f"{v:.3f}"  # noqa: E731
    rows_out = [
        (str(r["index"]), fmt(r["x_mm"]), fmt(r["y_mm"]), fmt(r["dx_mm"]), fmt(r["dy_mm"]), "yes" if r["found"] else "no", f"{r['confidence']:.2f}")
        for r in records
    ]
    columns = ["frame", "x mm", "y mm", "dx mm", "dy mm", "found", "confidence"]
    if tracked.depth_from:  # depth from the PLUS poses, signed deflection along the bend
        rows_out = [row + (fmt(r["depth_mm"]), fmt(r["deflection_mm"])) for row, r in zip(rows_out, records)]
        columns += ["depth mm", "deflection mm"]
    _echo(rows_out, "needle cross-section per frame", columns, lines)


@click.command("track-us")
@click.argument("frames", nargs=-1, required=True, type=click.Path(dir_okay=True, path_type=Path))
@click.option("--pixel-spacing-mm", "spacing_text", help="Pixel size, mm: S or X,Y (default: from the file).")
@click.option("--start-px", "start_text", help="Needle position in the first frame, X,Y pixels (default: automatic).")
@click.option("--needle-radius-mm", type=Number(0.0, MAX_RADIUS_MM, unit="mm"), default=0.635, show_default=True,
              help="Outer needle radius, mm.")
@click.option("--roi", "roi_text", help="Region of interest X0,Y0,X1,Y1 px (X1, Y1 exclusive): frames are cut to it first.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--overlay", "overlay_dir", type=click.Path(path_type=Path), help="Folder for overlay PNGs (ROI and found point).")
@click.option("--force", is_flag=True, help="Replace existing overlay files (and --csv).")
@track_us_csv_options
def track_us_cmd(frames, spacing_text, start_text, needle_radius_mm, roi_text, as_json, overlay_dir, force, csv_path,
                 depth_transform, depth_direction):
    """Track the needle's cross-section through transverse ultrasound FRAMES (images, video, DICOM, PLUS)."""
    spacing_mm = _spacing_mm("--pixel-spacing-mm", spacing_text)
    start = _pair("--start-px", start_text)
    roi = _roi(roi_text)
    csv_out = output_file("--csv", csv_path, force, (".csv",), frames) if csv_path is not None else None
    seq = _read(frames)
    spacing_m, source = _resolve_spacing_m("--pixel-spacing-mm", spacing_mm, seq)
    radius_m = needle_radius_mm * 1e-3
    targets = _overlay_targets(overlay_dir, seq.n_frames, frames, force)
    result = _track(seq, spacing_m, radius_m, start, roi)
    if targets:
        _write_track_overlays(seq, result, targets, overlay_dir, radius_m / np.asarray(spacing_m))
    tracked = tracked_output(seq, result, csv_out, depth_transform, depth_direction)  # depth, signed deflection
    records = _track_records(seq, result, tracked)
    if as_json:
        emit_json({
            "frames": records,
            "axis_mm": [_num(v * 1e3) for v in result.axis_m],
            "pixel_spacing_mm": [_num(v * 1e3, "{:.6g}") for v in spacing_m],
            "spacing_from": source,
            "found_fraction": _num(float(np.mean(result.found))),
            "source": seq.source,
            "depth_from": tracked.depth_from,
        })
        return
    _print_track(seq, result, tracked, records, spacing_m, source, csv_out, targets, overlay_dir)


def _write_track_overlays(seq, result, targets, folder: Path, r_px):
    import imageio.v3 as iio

    from ..imaging.overlays import track_overlay

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise click.UsageError(f"--overlay {str(folder)!r}: cannot create it ({exc.strerror})") from None
    for i, target in enumerate(targets):
        iio.imwrite(target, track_overlay(seq.frames[i], result, i, float(np.mean(r_px))))


# ---------------------------------------------------------------------- segment
@click.command("segment")
@click.argument("image", type=click.Path(dir_okay=True, path_type=Path))
@click.option("--mm-per-px", "spacing_text", help="Pixel size, mm (square pixels; default: from the file).")
@click.option("--entry-px", "entry_text", help="Where the needle enters the tissue, X,Y pixels.")
@click.option("--inserted-length-mm", type=float, help="Inserted length; the tip is then found by arc length.")
@click.option("--polarity", type=click.Choice(["dark", "bright", "auto"]), default="auto", show_default=True,
              help="Needle darker (camera) or brighter (ultrasound) than its surroundings; auto tries both.")
@click.option("--roi", "roi_text", help="Region of interest X0,Y0,X1,Y1 px (X1, Y1 exclusive): the image is cut to it first.")
@click.option("--method", type=click.Choice(["ridge", "paper"]), default="ridge", show_default=True,
              help="Candidate pixels: ridge filter in the scan region, or the papers' Sobel pipeline (baseline).")
@click.option("--scan-region", type=click.Choice(["auto", "none"]), default="auto", show_default=True,
              help="Detect the ultrasound scan region (ridge method), or search the whole image / ROI.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--overlay", "overlay_path", type=click.Path(path_type=Path), help="PNG with the fitted curve and the tip.")
@click.option("--force", is_flag=True, help="Replace an existing overlay (and --csv).")
@segment_csv_options
def segment_cmd(image, spacing_text, entry_text, inserted_length_mm, polarity, roi_text, method, scan_region, as_json,
                overlay_path, force, csv_path, depth_mm, insertion_direction, reference_image):
    """Segment the needle and find its tip in one longitudinal IMAGE (ultrasound or camera).

    Exit code 1 with the reason when there is no needle in the image (JSON:
    ``"found": false``); 2 for bad input.
    """
    from ..imaging.longitudinal import NoNeedle, segment

    spacing_mm = _spacing_mm("--mm-per-px", spacing_text)
    if spacing_mm is not None and spacing_mm[0] != spacing_mm[1]:
        raise click.UsageError(f"--mm-per-px must be one value (square pixels) (got {spacing_text!r})")
    entry = _pair("--entry-px", entry_text)
    roi = _roi(roi_text)
    _in_range("--inserted-length-mm", inserted_length_mm, 0.0, MAX_LENGTH_MM, "mm")
    if overlay_path is not None:
        output_file("--overlay", overlay_path, force, (".png",), [image])
    csv_out = output_file("--csv", csv_path, force, (".csv",), [image]) if csv_path is not None else None
    seq = _read([image])
    if seq.n_frames != 1:
        raise click.UsageError(f"IMAGE {str(image)!r} has {seq.n_frames} frames; segment takes one image")
    spacing_m, source = _resolve_spacing_m("--mm-per-px", spacing_mm, seq)
    if abs(spacing_m[0] - spacing_m[1]) > 1e-3 * spacing_m[0]:
        raise click.UsageError(
            f"--mm-per-px is required: the file's pixels are not square ({spacing_m[0] * 1e3:g} x {spacing_m[1] * 1e3:g} mm)"
        )
    h = float(spacing_m[0])
    rows, cols = seq.shape
    if entry is not None and not (0 <= entry[0] <= cols - 1 and 0 <= entry[1] <= rows - 1):
        raise click.UsageError(
            f"--entry-px must be inside the image, x in [0, {cols - 1}] and y in [0, {rows - 1}] px (got {entry_text})"
        )
    length_m = None if inserted_length_mm is None else inserted_length_mm * 1e-3
    options = dict(roi=roi, method=method, scan_region=scan_region)
    try:
        seg = segment(seq.frames[0], h, entry_px=entry, inserted_length_m=length_m, polarity=polarity, origin_m=seq.origin_m,
                      **options)
    except NoNeedle as exc:
        reason = reword(str(exc).splitlines()[0], _SEGMENT_FLAGS)
        if as_json:
            emit_json({"found": False, "reason": reason, "confidence": 0.0, "source": str(image)})
        else:
            click.echo(f"{image}: {reason}", err=True)
        raise click.exceptions.Exit(1) from None
    except ValueError as exc:
        raise click.UsageError(f"{image}: {reword(str(exc).splitlines()[0], _SEGMENT_FLAGS)}") from None
    if overlay_path is not None:
        import imageio.v3 as iio

        from ..imaging.overlays import segmentation_overlay

        iio.imwrite(overlay_path, segmentation_overlay(seq.frames[0], seg))
    ref_seg = None
    if reference_image is not None:  # the straight needle, segmented like the image: the unbent axis
        ref = _read([reference_image])
        try:
            ref_seg = segment(ref.frames[0], h, entry_px=entry, polarity=polarity, origin_m=seq.origin_m, **options)
        except ValueError as exc:
            raise click.UsageError(f"--reference-image: {str(exc).splitlines()[0]}") from None
    shaft = segment_output(seg, h, seq.origin_m, csv_out, depth_mm, insertion_direction, ref_seg)
    _print_segmentation(image, seg, shaft, h, source, cols, rows, seq.origin_m, overlay_path, as_json)


def _print_segmentation(image, seg, shaft, h, source, cols, rows, origin_m, overlay_path, as_json):
    region = seg.region
    curve = seg.curve_px[:: max(1, len(seg.curve_px) // 400)]
    if not np.allclose(curve[-1], seg.curve_px[-1]):
        curve = np.vstack([curve, seg.curve_px[-1]])
    out = {
        "found": True,
        "tip_px": [round(float(v), 2) for v in seg.tip_px],
        "tip_mm": [round(float(v) * 1e3, 3) for v in seg.tip_m],
        "curve": [[round(float(x), 2), round(float(y), 2)] for x, y in curve],
        "method": seg.method,
        "evidence": seg.evidence,
        "polarity": seg.polarity,
        "entry_px": [round(float(v), 2) for v in seg.entry_px],
        "length_mm": round(seg.length_px * h * 1e3, 3),
        "mm_per_px": round(h * 1e3, 6),
        "spacing_from": source,
        "inliers": seg.inliers,
        "snr": round(seg.snr, 2),
        "confidence": round(seg.confidence, 3),
        "scan_region": None if region is None else region.kind,
        "region_px": None if region is None else [int(v) for v in region.bbox_px],
        "tip_deflection_mm": round(shaft.tip_deflection * 1e3, 4),
        "axis_from": shaft.axis_from,
    }
    if seg.intensity_tip_px is not None:
        out["intensity_tip_px"] = [round(float(v), 2) for v in seg.intensity_tip_px]
    if as_json:
        emit_json(out)
        return
    where = "" if region is None else f"; searched the {region.kind} {tuple(int(v) for v in region.bbox_px)} px"
    lines = [
        f"[bold]{image}[/bold]: {cols}x{rows} px, {h * 1e3:g} mm/px ({source}){where}",
        f"needle {seg.polarity} ({seg.evidence}), tip by {seg.method}, {seg.inliers} RANSAC inliers, "
        f"{seg.snr:.1f} noise levels out, confidence {seg.confidence:.2f}",
    ]
    if overlay_path is not None:
        lines.append(f"overlay: {overlay_path}")
    rows_out = [
        ("entry", f"{seg.entry_px[0]:.1f}", f"{seg.entry_px[1]:.1f}", f"{seg.entry_m[0] * 1e3:.2f}", f"{seg.entry_m[1] * 1e3:.2f}"),
        ("tip", f"{seg.tip_px[0]:.1f}", f"{seg.tip_px[1]:.1f}", f"{seg.tip_m[0] * 1e3:.2f}", f"{seg.tip_m[1] * 1e3:.2f}"),
    ]
    if seg.intensity_tip_px is not None and seg.method != "intensity":
        ix, iy = seg.intensity_tip_px
        rows_out.append(("tip (intensity check)", f"{ix:.1f}", f"{iy:.1f}", f"{(origin_m[0] + ix * h) * 1e3:.2f}", f"{(origin_m[1] + iy * h) * 1e3:.2f}"))
    rows_out.append(("arc length entry→tip", "", "", f"{seg.length_px * h * 1e3:.2f}", ""))
    rows_out.append((f"tip deflection from the axis ({shaft.axis_from})", "", "", f"{shaft.tip_deflection * 1e3:.3f}", ""))
    _echo(rows_out, "needle", ["point", "x px", "y px", "x mm", "y mm"], lines)


def register(group: click.Group) -> None:
    """Add ``track-us`` and ``segment`` to ``group``."""
    group.add_command(track_us_cmd)
    group.add_command(segment_cmd)


if __name__ == "__main__":  # pragma: no cover
    _g = click.Group("needlebend")
    register(_g)
    _g(sys.argv[1:])
