r"""Deflections measured from rendered images (``needlebend simulate --images``).

Image measurement (:class:`ImageMeasurement`)
---------------------------------------------
Tissue frame: x along the insertion axis from the surface, y lateral along
the tip load, z out of the bending plane. Three image sequences per
insertion, each one PLUS sequence metafile ``images/<id>/<column>.mha``
(:func:`needlebend.imaging.io.write_plus_metafile`, uncompressed: zlib saves under 20 % on speckle and
camera noise and would cost more time than rendering the frames): per frame
the timestamp (depth / 5 mm/s, nominal: the simulation is quasi-static), an
``ImageToTissue`` transform (the probe or camera pose, mm) and
``ImageStatus``. Table cells name a frame as ``path#k`` (k from 0).

``us_image`` — transverse ultrasound, probe following the tip
    The image plane is x = the tip's axial position; image columns are y,
    rows z (down). The needle's cross-section is drawn at
    (y_tip, 0) by :func:`needlebend.imaging.synthetic.transverse_sequence`
    (20 dB needle contrast, Rayleigh speckle, reverberation tail; in
    biological tissue a fascia 3 mm below the needle), a frame every
    ``us_step`` (1 mm), each frame with probability ``dropout`` (2 %) without
    the needle. :func:`needlebend.imaging.transverse.track`, started at the unbent
    axis, gives the lateral offset from the calibrated axis: the tip
    deflection (``tip_deflection_mm`` for ultrasound-measured tissues, else
    ``us_tip_deflection_mm``). 128 × 192 px at 0.1 mm; the unbent axis at
    pixel (48, 48) (column, row), which is the image origin (0, 0) mm.
``probe_image`` — transverse ultrasound, fixed probe
    The same at the plane x = ``probe_plane_depth`` (40 mm), a frame every
    ``us_step`` from the first depth at which the tip has passed the plane
    (earlier rows have no frame: an empty cell); the needle drawn where the
    shaft crosses the plane; tracked from where the *measured* tip deflection
    was when the tip reached the plane (the shaft stays on the path the tip
    cut; 0, the axis, if no tip was measured by then) -- not from
    :func:`needlebend.imaging.transverse.find_needle`, which locks onto speckle when the
    first frame is a dropout; ``probe_deflection_mm``.
``camera_image`` — longitudinal camera behind a transparent phantom
    Only for camera-measured tissues (the phantoms). Image columns are x,
    rows y (down), 0.2 mm per pixel, 96 × 760 px, the tissue surface on the
    axis at pixel (20, 32), which is the origin (0, 0) mm; a dark container
    wall 2 mm before the surface. A frame every ``camera_step`` (2 mm) from
    ``camera_step`` on. :func:`needlebend.imaging.synthetic.longitudinal_image`
    draws a circular arc only, so each frame's needle is the arc that leaves
    the true surface point with the true heading and reaches the true tip
    lateral position with the true arc length in the tissue (for the
    phantoms' nearly circular cut paths this differs from the simulated shaft
    by < 0.2 mm mid-way, and not at the tip). :func:`needlebend.imaging.longitudinal.segment`
    with the known entry and the inserted length = the depth (as the robot
    reports it) finds the tip: ``tip_deflection_mm``.

Randomness: the images draw from a child of the experiment's generator
(``Generator.spawn``), and the experiment's own stream advances exactly as
under the noise model, so one seed gives the same insertions (tissue, loads,
sensor noise, thin-sample recordings) with and without images; only the
measured columns differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .presets import Preset
from .simulator import Insertion
from .tip_measurement import PROBE_SPEC, MeasurementContext, NoisyTipMeasurement

__all__ = ["FASCIA_BELOW", "FRAME_SPEED", "CameraView", "ImageJob", "ImageMeasurement", "TransverseView", "frame_reference",
           "image_pipeline_available"]


#: Nominal insertion speed for the frames' timestamps, m/s (the simulation is quasi-static).
FRAME_SPEED = 0.005
#: Lateral distance of the fascia drawn below the needle in biological tissue, m.
FASCIA_BELOW = 3.0e-3
#: numpy time of ``segment`` on one camera frame (96 x 760 px), s: sizes the stream told to the kernels' tally.
CAMERA_SEGMENT_S = 8e-3


def frame_reference(path: str, index: int) -> str:
    """Table cell naming frame ``index`` (from 0) of a multi-frame file: ``path#index``."""
    return f"{path}#{int(index)}"


def _on_step(depths: np.ndarray, step: float, start: float = 0.0) -> np.ndarray:
    """Indices of the depths >= ``start`` that are multiples of ``step`` (to 1e-6 of a step)."""
    q = depths / step
    return np.flatnonzero((np.abs(q - np.round(q)) < 1e-6) & (depths >= start - 1e-12))


@dataclass(frozen=True)
class TransverseView:
    """Geometry and scene of the transverse ultrasound frames (module docstring).

    Attributes
    ----------
    shape_px : (int, int)
        Rows (z, down) and columns (y).
    pixel_spacing : float
        Square pixel, m.
    axis_px : (float, float)
        (column, row) of the unbent needle axis: the origin (0, 0) of the image in m.
    needle_contrast_db : float
        The needle echo over the speckle RMS, dB.
    """

    shape_px: tuple = (128, 192)
    pixel_spacing: float = 0.1e-3
    axis_px: tuple = (48.0, 48.0)
    needle_contrast_db: float = 20.0

    @property
    def origin(self) -> tuple[float, float]:
        """Position of pixel (0, 0), m, so that the unbent axis is at (0, 0)."""
        return (-self.axis_px[0] * self.pixel_spacing, -self.axis_px[1] * self.pixel_spacing)

    @property
    def lateral_range(self) -> tuple[float, float]:
        """Lateral positions y (m) inside the image."""
        return (self.origin[0], self.origin[0] + (self.shape_px[1] - 1) * self.pixel_spacing)

    def scene(self, biological: bool):
        """The :class:`needlebend.imaging.synthetic.TransverseScene` (a fascia below the needle in biological tissue)."""
        from ..imaging.synthetic import Boundary, TransverseScene

        h = self.pixel_spacing
        bounds = (Boundary(self.axis_px[1] * h + FASCIA_BELOW, 0.0, 12.0),) if biological else ()
        return TransverseScene(shape_px=tuple(self.shape_px), pixel_spacing_m=h, needle_contrast_db=self.needle_contrast_db,
                               boundaries=bounds)


@dataclass(frozen=True)
class CameraView:
    """Geometry and scene of the longitudinal camera frames (module docstring).

    Attributes
    ----------
    shape_px : (int, int)
        Rows (y, down) and columns (x).
    pixel_spacing : float
        Square pixel, m.
    entry_px : (float, float)
        (column, row) where the unbent axis meets the tissue surface: the origin (0, 0) in m.
    noise : float
        Camera noise SD, fraction of full scale.
    wall_before : float or None
        A dark container wall this far before the surface, m (None: no wall).
    """

    shape_px: tuple = (96, 760)
    pixel_spacing: float = 0.2e-3
    entry_px: tuple = (20.0, 32.0)
    noise: float = 0.03
    wall_before: float | None = 2.0e-3

    @property
    def origin(self) -> tuple[float, float]:
        """Position of pixel (0, 0), m, so that the entry is at (0, 0)."""
        return (-self.entry_px[0] * self.pixel_spacing, -self.entry_px[1] * self.pixel_spacing)

    @property
    def axial_range(self) -> float:
        """Deepest x (m) inside the image."""
        return (self.shape_px[1] - 1 - self.entry_px[0]) * self.pixel_spacing


def _arc_curvature(y0: float, heading: float, length: float, y_tip: float) -> float:
    """Curvature (1/m) of the circular arc from lateral ``y0`` with ``heading`` (rad) that ends at ``y_tip`` after ``length``."""
    from scipy.optimize import brentq

    def end(kappa):
        if abs(kappa * length) < 1e-9:
            return y0 + length * math.sin(heading) + 0.5 * kappa * length**2 * math.cos(heading) - y_tip
        return y0 - (math.cos(heading + kappa * length) - math.cos(heading)) / kappa - y_tip

    lim = 1.0 / length  # at most one radian of bending
    if end(-lim) * end(lim) > 0:
        raise ValueError(f"the needle bends more than one radian over {length * 1e3:g} mm: no camera frame for it")
    return brentq(end, -lim, lim, xtol=1e-12)


def _whole_frame(img: np.ndarray) -> tuple[int, int, int, int] | None:
    """The whole frame as an ROI when its scan region is the whole frame, else None (detect in every frame).

    A camera sees its whole frame: the scan region found in an insertion's first camera frame
    (:func:`needlebend.imaging.region.find_scan_region`, what ``segment`` would detect in each) is the image
    itself, and it is passed on as the ROI instead of being detected again in every frame.
    """
    from ..imaging.region import find_scan_region

    try:
        region = find_scan_region(img)
    except ValueError:
        return None
    rows, cols = img.shape
    if region.bbox_px != (0, 0, cols, rows) or not region.mask.all():
        return None
    return (0, 0, cols, rows)


def _image_to_tissue(kind: str, plane_mm: float = 0.0) -> np.ndarray:
    """4 x 4 ImageToTissue transform (mm): transverse (x_img, y_img) = (y, z) at x = plane; longitudinal identity."""
    if kind == "transverse":
        return np.array([[0.0, 0.0, 1.0, plane_mm], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return np.eye(4)


@dataclass(frozen=True)
class ImageMeasurement:
    """Deflections measured from rendered images (module docstring, "Image measurement").

    Attributes
    ----------
    tip_source : {"ultrasound", "camera"}
        What fills ``tip_deflection_mm``: the following probe or the camera
        (the camera only sees through the transparent phantoms).
    dropout : float
        Probability that an ultrasound frame shows no needle.
    biological : bool
        Draw a fascia below the needle in the ultrasound frames.
    us_step, camera_step : float
        A frame every this much depth, m.
    follow : bool
        Render the following probe also when the camera gives the tip (``us_tip_deflection_mm``).
    transverse : TransverseView
    camera : CameraView
    compress : bool
        zlib-compress the PLUS metafiles (off: the frames are noise-like, zlib keeps over 80 % of their bytes
        and takes a third of a second an insertion, then as long again when the dataset is validated).
    """

    tip_source: str = "ultrasound"
    dropout: float = 0.02
    biological: bool = False
    us_step: float = 1.0e-3
    camera_step: float = 2.0e-3
    follow: bool = True
    transverse: TransverseView = TransverseView()
    camera: CameraView = CameraView()
    compress: bool = False

    def __post_init__(self):
        if self.tip_source not in ("ultrasound", "camera"):
            raise ValueError(f"tip_source must be 'ultrasound' or 'camera' (got {self.tip_source!r})")
        if not (math.isfinite(self.dropout) and 0.0 <= self.dropout < 1.0):
            raise ValueError(f"dropout must be in [0, 1) (got {self.dropout!r})")
        for name in ("us_step", "camera_step"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.1e-3 <= v <= 20e-3):
                raise ValueError(f"{name} must be in [0.1, 20] mm (got {v * 1e3:g} mm)")

    @classmethod
    def for_preset(cls, preset: Preset, **changes) -> "ImageMeasurement":
        """The measurement of a preset: its source (camera or ultrasound), its dropout, a fascia in biological tissue."""
        m = preset.measurement
        kw = {"tip_source": m.source, "dropout": m.dropout if m.source == "ultrasound" else PROBE_SPEC.dropout,
              "biological": m.source == "ultrasound"}
        kw.update(changes)
        return cls(**kw)

    # ------------------------------------------------------------------ metadata
    def describe(self, preset: Preset, probe_plane_depth: float | None) -> dict:
        """Metadata blocks ``measurement`` and ``images`` (checks that the frames can show the needle).

        Raises
        ------
        ValueError
            If the camera's field of view ends before the final depth.
        """
        if self.tip_source == "camera" and self.camera.axial_range < preset.final_depth:
            raise ValueError(f"camera field of view ends at {self.camera.axial_range * 1e3:g} mm, before the final depth "
                             f"{preset.final_depth * 1e3:g} mm (widen CameraView.shape_px)")
        tv, cv = self.transverse, self.camera
        us = {"pixel_spacing_mm": [tv.pixel_spacing * 1e3] * 2, "axis_mm": [0.0, 0.0],
              "origin_mm": [tv.origin[0] * 1e3, tv.origin[1] * 1e3], "size_px": [int(tv.shape_px[1]), int(tv.shape_px[0])],
              "frame_step_mm": self.us_step * 1e3, "format": "PLUS sequence metafile"}
        images = {}
        tip_col = "tip_deflection_mm"
        if self.tip_source == "ultrasound" or self.follow:
            images["us_image"] = {"kind": "transverse", "probe": "follow", **us,
                                  "deflection_column": tip_col if self.tip_source == "ultrasound" else "us_tip_deflection_mm",
                                  "description": "probe following the tip: image plane at the tip; image x = lateral y, image y = z"}
        if probe_plane_depth is not None:
            images["probe_image"] = {"kind": "transverse", "probe": "fixed", "plane_depth_mm": probe_plane_depth * 1e3, **us,
                                     "deflection_column": "probe_deflection_mm",
                                     "description": "fixed probe: image plane at plane_depth_mm; image x = lateral y, image y = z"}
        if self.tip_source == "camera":
            images["camera_image"] = {"kind": "longitudinal", "pixel_spacing_mm": [cv.pixel_spacing * 1e3] * 2, "entry_mm": [0.0, 0.0],
                                      "origin_mm": [cv.origin[0] * 1e3, cv.origin[1] * 1e3],
                                      "size_px": [int(cv.shape_px[1]), int(cv.shape_px[0])], "frame_step_mm": self.camera_step * 1e3,
                                      "format": "PLUS sequence metafile", "deflection_column": tip_col,
                                      "description": "camera behind the phantom: image x = insertion axis x, image y = lateral y"}
        source = images["camera_image" if self.tip_source == "camera" else "us_image"]
        measurement = {
            "source": self.tip_source,
            "pixel_spacing_mm": source["pixel_spacing_mm"][0],
            "dropout": self.dropout if self.tip_source == "ultrasound" else 0.0,
            "noise_model": ("tracked in synthetic transverse B-mode frames (needlebend.imaging.transverse.track), images.us_image"
                            if self.tip_source == "ultrasound" else
                            "segmented in synthetic camera frames (needlebend.imaging.longitudinal.segment), images.camera_image"),
        }
        return {"measurement": measurement, "images": images}

    # ------------------------------------------------------------------ the measurement
    def __call__(self, insertion: Insertion, rng: np.random.Generator, context: MeasurementContext) -> dict:
        return self.prepare(insertion, rng, context)()

    def prepare(self, insertion: Insertion, rng: np.random.Generator, context: MeasurementContext) -> "ImageJob":
        """Draw from ``rng`` what the measurement draws, and return the image work as a job (``job()`` -> columns).

        ``measure(insertion, rng, context)`` is ``prepare(insertion, rng, context)()``. The job holds its own
        child generator, so that jobs may run later or in other processes
        (:func:`needlebend.experiments.simulate.simulate_experiment` with ``workers``) with the same result.
        """
        # the images get their own child stream; the experiment's stream advances exactly as under the
        # default noise model, so that one seed gives the same tissues, loads and sensor noise with or without images
        sub = rng.spawn(1)[0]
        NoisyTipMeasurement(PROBE_SPEC)(insertion, rng, context)
        return ImageJob(self, insertion, sub, context)

    def warm_up(self, *, kernels: bool = True) -> None:
        """Ready this process for the image work: the image modules imported, with ``kernels`` the compiled kernels loaded.

        :func:`needlebend.experiments.simulate.simulate_experiment` calls it with ``kernels=False`` before its
        worker processes fork (they inherit the modules), and each worker runs it as it starts, while the first
        insertion is still being simulated, so that a worker's first insertion runs as fast as the others. With
        ``kernels`` it segments one camera frame and tracks two transverse frames of its own (from a generator
        of its own: nothing of a dataset is drawn); the results are the same with or without it (the compiled
        kernels and the numpy expressions give the same values, ``benchmarks/segment_equivalence.py``).
        """
        from ..imaging.longitudinal import SegmentSettings, segment
        from ..imaging.synthetic import LongitudinalScene, longitudinal_image, transverse_sequence
        from ..imaging.transverse import track
        from ..model import kernel

        if not kernels:
            kernel.preload()  # the simulator imports numba in this process anyway: imported once for every worker
            return
        kernel.load()
        rng = np.random.default_rng(0)
        cv, tv, radius = self.camera, self.transverse, 0.65e-3
        scene = LongitudinalScene(shape_px=tuple(cv.shape_px), pixel_spacing_m=cv.pixel_spacing, polarity="dark",
                                  entry_px=tuple(cv.entry_px), heading_deg=0.0, curvature_per_m=0.5,
                                  inserted_length_m=0.5 * cv.axial_range, needle_radius_m=radius, noise=cv.noise)
        img, _ = longitudinal_image(scene, rng)
        seq = transverse_sequence(tv.scene(self.biological), np.tile(np.array(tv.axis_px, float) * tv.pixel_spacing, (2, 1)), rng=rng)
        try:
            segment(img, cv.pixel_spacing, entry_px=tuple(cv.entry_px), inserted_length_m=scene.inserted_length_m, polarity="dark",
                    origin_m=cv.origin, settings=SegmentSettings(needle_radius_m=radius), roi=(0, 0, img.shape[1], img.shape[0]),
                    scan_region="none")
            track(seq.frames, tv.pixel_spacing, radius, start_px=tuple(tv.axis_px), origin_m=tv.origin, axis_m=(0.0, 0.0))
        except ValueError:  # nothing found in the warm-up frames: the kernels are loaded all the same
            pass

    def measure_images(self, insertion: Insertion, rng: np.random.Generator, context: MeasurementContext) -> dict:
        """Render, write and measure every image sequence of one insertion from the child generator ``rng``."""
        n = insertion.depth.size
        cols: dict = {}
        context.image_dir.mkdir(parents=True, exist_ok=True)
        if self.tip_source == "ultrasound" or self.follow:
            idx = _on_step(insertion.depth, self.us_step)
            defl, refs = self._transverse(insertion, idx, insertion.tip_lateral[idx], insertion.tip_axial[idx]
                                          + insertion.depth[idx] - insertion.needle.length, "us_image", rng, context)
            cols["tip_deflection_mm" if self.tip_source == "ultrasound" else "us_tip_deflection_mm"] = defl
            cols["us_image"] = refs
        if self.tip_source == "camera":
            cols["tip_deflection_mm"], cols["camera_image"] = self._camera(insertion, rng, context)
        if context.probe_plane_depth is not None:
            shaft = insertion.shaft_lateral_at(context.probe_plane_depth)
            idx = np.intersect1d(_on_step(insertion.depth, self.us_step), np.flatnonzero(np.isfinite(shaft)))
            if idx.size:
                # start where the *measured* tip was when it reached the plane: the shaft stays on the cut path
                tip = cols["tip_deflection_mm"]
                seen = np.flatnonzero(np.isfinite(tip[: idx[0] + 1]))
                start = float(tip[seen[-1]]) * 1e-3 if seen.size else 0.0
                defl, refs = self._transverse(insertion, idx, shaft[idx], np.full(idx.size, context.probe_plane_depth),
                                              "probe_image", rng, context, start_lateral=start)
            else:
                defl, refs = np.full(n, np.nan), [None] * n
            cols["probe_deflection_mm"] = defl
            cols["probe_image"] = refs
        return cols

    def _write(self, frames, depths, planes_mm, kind, name, context) -> str:
        from ..imaging.io import ImageSequence, write_plus_metafile

        spacing = self.transverse.pixel_spacing if kind == "transverse" else self.camera.pixel_spacing
        origin = self.transverse.origin if kind == "transverse" else self.camera.origin
        transforms = np.stack([_image_to_tissue(kind, pl) for pl in planes_mm])
        seq = ImageSequence.make(np.asarray(frames), spacing_m=(spacing, spacing), origin_m=origin,
                            timestamps_s=np.asarray(depths) / FRAME_SPEED, transforms_mm={"ImageToTissue": transforms})
        path = context.image_dir / f"{name}.mha"
        write_plus_metafile(path, seq, compress=self.compress, overwrite=context.overwrite)
        return path.relative_to(context.dataset_root).as_posix()

    def _transverse(self, insertion, idx, lateral, plane_x, name, rng, context, start_lateral=0.0):
        """Render, write and track one transverse sequence; (deflection column mm, image column).

        The tracker starts at the lateral offset ``start_lateral`` (m) from the unbent axis.
        """
        from ..imaging.synthetic import transverse_sequence
        from ..imaging.transverse import track

        tv = self.transverse
        h = tv.pixel_spacing
        n = insertion.depth.size
        axis = np.array(tv.axis_px, dtype=float) * h  # axis position in "pixel metres"
        centres = np.column_stack([axis[0] + lateral, np.full(idx.size, axis[1])])
        visible = np.where(rng.random(idx.size) < self.dropout, 0.0, 1.0)
        seq = transverse_sequence(tv.scene(self.biological), centres, rng=rng, visible=visible)
        rel = self._write(seq.frames, insertion.depth[idx], np.asarray(plane_x) * 1e3, "transverse", name, context)
        radius = insertion.needle.outer_radius
        start = (tv.axis_px[0] + start_lateral / h, tv.axis_px[1])
        tr = track(seq.frames, h, radius, start_px=start, origin_m=tv.origin, axis_m=(0.0, 0.0))
        defl = np.full(n, np.nan)
        defl[idx] = tr.deflection_m[:, 0] * 1e3
        refs = [None] * n
        for k, j in enumerate(idx):
            refs[j] = frame_reference(rel, k)
        return defl, refs

    def _camera(self, insertion, rng, context):
        """Render, write and segment the camera sequence; (deflection column mm, image column)."""
        from ..imaging import segment_kernel
        from ..imaging.longitudinal import SegmentSettings, segment
        from ..imaging.synthetic import Line, LongitudinalScene, longitudinal_image

        cv = self.camera
        h = cv.pixel_spacing
        nd = insertion.needle
        n = insertion.depth.size
        idx = _on_step(insertion.depth, self.camera_step, start=self.camera_step)
        lines = ()
        if cv.wall_before is not None:
            col = cv.entry_px[0] - cv.wall_before / h
            lines = (Line(col, 0.0, col, cv.shape_px[0] - 1.0, 4.0, 1.0),)
        settings = SegmentSettings(needle_radius_m=nd.outer_radius)
        # the insertion's frames are a stream of known size: tell the compiled kernels' tally its numpy work
        # up front, so that a process loads them (~0.25 s) from its second insertion on, where they pay
        # (~2 ms a frame); counted only frame by frame, a 10-insertion run would never get there (the workers
        # of simulate_experiment load them as they start: warm_up)
        segment_kernel.compiled(idx.size, CAMERA_SEGMENT_S)
        frames, defl = [], np.full(n, np.nan)
        for j in idx:
            d = float(insertion.depth[j])
            x = insertion.shape_axial[j] + d - nd.length  # tissue frame
            y = insertion.shape_lateral[j]
            s = insertion.shape_arc
            theta = np.arctan2(np.gradient(y, s), np.gradient(x, s))
            y0, th0, s0 = (float(np.interp(0.0, x, a)) for a in (y, theta, s))
            length = float(s[-1] - s0)
            kappa = _arc_curvature(y0, th0, length, float(y[-1]))
            scene = LongitudinalScene(shape_px=tuple(cv.shape_px), pixel_spacing_m=h, polarity="dark",
                                      entry_px=(cv.entry_px[0], cv.entry_px[1] + y0 / h), heading_deg=math.degrees(th0),
                                      curvature_per_m=kappa, inserted_length_m=length, needle_radius_m=nd.outer_radius,
                                      noise=cv.noise, lines=lines)
            img, _ = longitudinal_image(scene, rng)
            if not frames:
                roi = _whole_frame(img)
            frames.append(img)
            try:
                seg = segment(img, h, entry_px=tuple(cv.entry_px), inserted_length_m=d, polarity="dark",
                              origin_m=cv.origin, settings=settings, roi=roi, scan_region="auto" if roi is None else "none")
            except ValueError:  # no needle found (short needles at shallow depths): an empty cell
                continue
            defl[j] = seg.tip_m[1] * 1e3
        refs = [None] * n
        if frames:
            rel = self._write(np.stack(frames), insertion.depth[idx], np.zeros(idx.size), "longitudinal", "camera_image", context)
            for k, j in enumerate(idx):
                refs[j] = frame_reference(rel, k)
        return defl, refs


@dataclass(frozen=True)
class ImageJob:
    """The image work of one insertion (:meth:`ImageMeasurement.prepare`): ``job()`` returns its table columns.

    Picklable (the measurement, the insertion, its own child generator and the context), so that it may run in
    another process with the same result.
    """

    measurement: ImageMeasurement
    insertion: Insertion
    rng: np.random.Generator
    context: MeasurementContext

    def __call__(self) -> dict:
        return self.measurement.measure_images(self.insertion, self.rng, self.context)


#: Modules of the image pipeline (issue 4): a package, or the flat modules it is being built as.
IMAGE_PIPELINE_MODULES = (("needlebend.imaging",), ("needlebend.imaging.synthetic", "needlebend.imaging.transverse"))


def image_pipeline_available() -> bool:
    """True when the image pipeline can be imported (see :data:`IMAGE_PIPELINE_MODULES`)."""
    import importlib.util

    def found(name):
        try:
            return importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):
            return False

    return any(all(found(m) for m in group) for group in IMAGE_PIPELINE_MODULES)
