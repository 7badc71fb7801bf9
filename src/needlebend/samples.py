"""Small sample inputs for the README's image commands, built from the project's synthetic generators.

:func:`write_samples` writes, into one folder:

``frames.mha``
    A PLUS sequence metafile of transverse B-mode frames
    (:func:`needlebend.imaging.synthetic.transverse_sequence`, 0.1 mm pixels)
    from a probe following the tip of the papers' 18 G needle during an
    insertion: the needle's cross-section moves sideways by the lumped model's
    tip deflection (Rossa et al.; the bundled example's k0 = 1500, k1 = 1.5,
    Q = 1.47 N). For ``needlebend track-us``.
``cam.png``
    A longitudinal camera image of the needle, dark on bright gel
    (:func:`needlebend.imaging.synthetic.longitudinal_image`: 0.2 mm per pixel,
    entering at pixel (60, 200), 80 mm inserted). For ``needlebend segment``.

Both are synthetic, with known truth; they show how the commands are called,
not how they fare on real images.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._checks import check_output_folder

__all__ = ["SAMPLE_FILES", "SampleFiles", "write_samples"]

#: The files :func:`write_samples` writes.
SAMPLE_FILES = ("frames.mha", "cam.png")

_N_FRAMES = 24
_SHAPE_PX = (240, 320)  # rows, cols of the transverse frames
_SPACING = 0.1e-3  # m
_K0, _K1, _Q = 1500.0, 1.5, 1.47  # the bundled example's tissue and tip load


@dataclass(frozen=True)
class SampleFiles:
    """Where :func:`write_samples` wrote, and the truth of each file.

    Attributes
    ----------
    frames : Path
        The transverse sequence (``frames.mha``).
    frame_centres : ndarray, shape (n, 2)
        True needle centre (x, y) in each frame, m from pixel (0, 0).
    depths : ndarray, shape (n,)
        Insertion depth of each frame, m.
    camera : Path
        The longitudinal camera image (``cam.png``).
    camera_tip_px : ndarray, shape (2,)
        True needle tip (x, y) in the camera image, px.
    """

    frames: Path
    frame_centres: np.ndarray
    depths: np.ndarray
    camera: Path
    camera_tip_px: np.ndarray


def write_samples(folder, *, force: bool = False, seed: int = 1) -> SampleFiles:
    """Write :data:`SAMPLE_FILES` into ``folder`` (a new or empty folder, or any with ``force``).

    Parameters
    ----------
    folder : str or Path
    force : bool
        Write into a folder that is not empty (replacing the sample files).
    seed : int
        Of the random generator (speckle, noise).
    """
    import imageio.v3 as iio

    from .imaging.plus import write_plus_metafile
    from .imaging.sequence import ImageSequence
    from .imaging.synthetic import LongitudinalScene, TransverseScene, longitudinal_image, transverse_sequence
    from .model.lumped import LumpedModel
    from .model.needle import PAPER_NEEDLE

    out = check_output_folder("folder", folder, force=force)
    rng = np.random.default_rng(seed)
    depths = np.linspace(0.02, 0.14, _N_FRAMES)
    deflection = LumpedModel(PAPER_NEEDLE).tip_deflection(depths, _Q, _K0, _K1)
    rows, cols = _SHAPE_PX
    centres = np.column_stack([0.5 * cols * _SPACING - 3e-3 + deflection, np.full(_N_FRAMES, 0.4 * rows * _SPACING)])
    scene = TransverseScene(shape_px=_SHAPE_PX, pixel_spacing_m=_SPACING)
    seq = transverse_sequence(scene, centres, rng)
    frames_path = out / SAMPLE_FILES[0]
    write_plus_metafile(
        frames_path,
        ImageSequence.make(seq.frames, spacing_m=(_SPACING, _SPACING), timestamps_s=np.arange(_N_FRAMES) / 20.0),
        compress=True, overwrite=force,
    )
    image, truth = longitudinal_image(LongitudinalScene(), rng)
    cam_path = out / SAMPLE_FILES[1]
    if cam_path.exists() and not force:
        raise FileExistsError(f"{cam_path} exists; pass force=True to replace it")
    iio.imwrite(cam_path, image)
    return SampleFiles(frames_path, centres, depths, cam_path, np.asarray(truth.tip_px, dtype=float))
