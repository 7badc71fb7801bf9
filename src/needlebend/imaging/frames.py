"""Tracked frames: a transverse track joined with the insertion depth of each frame.

What ``track-us --csv`` writes and ``identify --from`` reads
(:mod:`needlebend.model.observation_files`): per frame the time, the
insertion depth from the sequence's PLUS transforms (:mod:`.poses`), the
signed deflection along the bending direction (:mod:`.deflection`) and the
tracker's confidence.

A sequence without transforms (images, video, DICOM) has no depth: the
depths are NaN and :attr:`TrackedFrames.depth_note` says why; a transform
asked for by name must be in the file (ValueError naming the ones it has).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.observation_files import format_tracked
from .deflection import track_deflection
from .poses import DEPTH_TRANSFORMS, insertion_depths

__all__ = ["TrackedFrames", "tracked_frames"]


@dataclass(frozen=True, eq=False)
class TrackedFrames:
    """Per-frame results of a transverse track, SI.

    Attributes
    ----------
    time_s, depth_m, deflection_m, out_of_plane_m, confidence : ndarray, shape (n,)
        NaN where unknown (no timestamps, no valid pose, needle not found).
    found : ndarray of bool
    dx_m, dy_m : ndarray
        Offset from the unbent axis in the image.
    depth_from : str or None
        The transform the depths come from.
    depth_note : str
        Why there are no depths ("" when there are).
    """

    time_s: np.ndarray
    depth_m: np.ndarray
    deflection_m: np.ndarray
    out_of_plane_m: np.ndarray
    confidence: np.ndarray
    found: np.ndarray
    dx_m: np.ndarray
    dy_m: np.ndarray
    depth_from: str | None
    depth_note: str

    def to_csv(self) -> str:
        """The tracked-frames CSV text (``track-us --csv``)."""
        n = len(self.depth_m)
        return format_tracked(
            range(n), self.time_s, self.depth_m, self.deflection_m, self.confidence, self.found, self.dx_m, self.dy_m,
            self.out_of_plane_m,
        )


def tracked_frames(seq, track, *, transform: str | None = None, direction=None, toward=None, strict: bool = True,
                   **depth_options) -> TrackedFrames:
    """Join ``track`` (a :class:`~needlebend.imaging.transverse.Track` of ``seq``'s frames) with the frames' depths.

    Parameters
    ----------
    seq : ImageSequence
    track : Track
    transform : str, optional
        The PLUS transform giving the depth; default the first of
        :data:`~.poses.DEPTH_TRANSFORMS` present (none present: no depths).
    direction, depth_options
        Passed to :func:`~.poses.insertion_depths` (``point_mm``, ``origin_mm``, ``start_depth``, ``max_backstep``).
    toward : (float, float), optional
        Image direction on the side of the tip load (the deflection's sign).
    strict : bool
        True: a depth that cannot be had (a named transform missing, depths
        going backwards, a pose that does not move) raises ValueError.
        False: with no ``transform`` named, the depths are NaN and
        :attr:`TrackedFrames.depth_note` gives the reason (a fixed probe's
        pose is no depth).
    """
    n = seq.n_frames
    if len(track.found) != n:
        raise ValueError(f"the track has {len(track.found)} frames, the sequence {n}")
    depth, name, note = np.full(n, np.nan), None, ""
    present = [t for t in DEPTH_TRANSFORMS if t in seq.transforms_mm]
    if transform is not None or present:
        try:
            dt = insertion_depths(seq.transforms_mm, seq.transform_ok, transform=transform, direction=direction,
                                  **depth_options)
            depth, name = dt.depth_m, dt.transform
        except ValueError as exc:
            if strict or transform is not None:
                raise
            note = f"no depth: {str(exc).splitlines()[0]}"
    elif seq.transforms_mm:
        note = f"no depth: none of the file's transforms ({', '.join(sorted(seq.transforms_mm))}) is a known pose name"
    else:
        note = "no depth: the file has no per-frame transforms"
    td = track_deflection(track.deflection_m, toward=toward)
    times = np.full(n, np.nan) if seq.timestamps_s is None else np.asarray(seq.timestamps_s, dtype=float)
    d = track.deflection_m
    return TrackedFrames(times, depth, td.deflection, td.out_of_plane, np.asarray(track.confidence, dtype=float),
                         np.asarray(track.found, dtype=bool), d[:, 0], d[:, 1], name, note)
