"""Image readers and the PLUS writers: round trips and one-line errors."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from needlebend.imaging.io import (
    ImageSequence,
    read_dicom,
    read_plus_metafile,
    read_sequence,
    write_plus_metafile,
    write_plus_nrrd,
)


def poses(n: int) -> dict[str, np.ndarray]:
    """Two per-frame transforms with distinct rotations and mm translations."""
    rng = np.random.default_rng(1)
    out = {}
    for name in ("ProbeToTracker", "ImageToProbe"):
        m = np.tile(np.eye(4), (n, 1, 1))
        for i in range(n):
            a = rng.uniform(-np.pi, np.pi)
            m[i, :2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
            m[i, :3, 3] = rng.uniform(-200, 200, 3)
        out[name] = m
    return out


@pytest.fixture
def sequence() -> ImageSequence:
    rng = np.random.default_rng(0)
    n = 5
    ok = np.ones(n, dtype=bool)
    ok[3] = False
    return ImageSequence.make(
        frames=rng.integers(0, 256, (n, 24, 32), dtype=np.uint8),
        spacing_m=(0.1e-3, 0.12e-3),
        origin_m=(1.5e-3, -2.25e-3),
        timestamps_s=np.array([0.0, 0.0333, 0.0667, 0.1001, 0.13345678901]),
        transforms_mm=poses(n),
        transform_ok={"ProbeToTracker": ok, "ImageToProbe": np.ones(n, dtype=bool)},
    )


def assert_same(a: ImageSequence, b: ImageSequence):
    np.testing.assert_array_equal(a.frames, b.frames)
    assert a.frames.dtype == b.frames.dtype
    np.testing.assert_allclose(a.spacing_m, b.spacing_m, rtol=1e-12)
    np.testing.assert_allclose(a.origin_m, b.origin_m, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(a.timestamps_s, b.timestamps_s)
    assert set(a.transforms_mm) == set(b.transforms_mm)
    for name in a.transforms_mm:
        np.testing.assert_array_equal(a.transforms_mm[name], b.transforms_mm[name])
        np.testing.assert_array_equal(a.transform_ok[name], b.transform_ok[name])
    np.testing.assert_array_equal(a.frame_ok, b.frame_ok)


# ---------------------------------------------------------------- PLUS round trips
@pytest.mark.parametrize("name, compress", [("seq.mha", False), ("seq.mha", True), ("seq.mhd", False), ("seq.mhd", True)])
def test_plus_metafile_round_trip(tmp_path, sequence, name, compress):
    path = write_plus_metafile(tmp_path / name, sequence, compress=compress)
    back = read_sequence(path)
    assert_same(sequence, back)
    if name.endswith(".mhd"):
        assert (tmp_path / ("seq.zraw" if compress else "seq.raw")).exists()


@pytest.mark.parametrize("compress", [False, True])
def test_plus_nrrd_round_trip(tmp_path, sequence, compress):
    path = write_plus_nrrd(tmp_path / "seq.seq.nrrd", sequence, compress=compress)
    assert_same(sequence, read_sequence(path))


def test_uint16_and_float_frames_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    for dtype in (np.uint16, np.int16, np.float32):
        frames = (rng.random((3, 10, 12)) * 4000).astype(dtype)
        seq = ImageSequence.make(frames, spacing_m=(2e-4, 2e-4))
        back = read_sequence(write_plus_metafile(tmp_path / f"f_{np.dtype(dtype).name}.mha", seq))
        np.testing.assert_array_equal(back.frames, frames)
        assert back.frames.dtype == frames.dtype


def test_reads_a_plus_written_header(tmp_path):
    """A header laid out as PLUS writes it (padded Kinds/DimSize, status fields, no Offset)."""
    rng = np.random.default_rng(3)
    frames = rng.integers(0, 256, (2, 4, 6), dtype=np.uint8)
    head = "\n".join(
        [
            "ObjectType = Image",
            "NDims = 3",
            "AnatomicalOrientation = RAI",
            "BinaryData = True",
            "BinaryDataByteOrderMSB = False",
            "CenterOfRotation = 0 0 0",
            "CompressedData = True",
            f"CompressedDataSize = {len(zlib.compress(frames.tobytes()))}",
            "DimSize = 6 4                     2",
            "ElementSpacing = 1 1 1",
            "Kinds = domain domain              list",
            "ElementType = MET_UCHAR",
            "TransformMatrix = 1 0 0 0 1 0 0 0 1",
            "UltrasoundImageOrientation = MF",
            "UltrasoundImageType = BRIGHTNESS",
            "Seq_Frame0000_FrameNumber = 0",
            "Seq_Frame0000_ProbeToTrackerTransform = 1 0 0 10.5 0 1 0 -3 0 0 1 7 0 0 0 1",
            "Seq_Frame0000_ProbeToTrackerTransformStatus = OK",
            "Seq_Frame0000_Timestamp = 1234.567",
            "Seq_Frame0000_ImageStatus = OK",
            "Seq_Frame0001_FrameNumber = 1",
            "Seq_Frame0001_ProbeToTrackerTransformStatus = INVALID",
            "Seq_Frame0001_Timestamp = 1234.600",
            "Seq_Frame0001_ImageStatus = OK",
            "ElementDataFile = LOCAL",
        ]
    )
    path = tmp_path / "plus.seq.mha"
    path.write_bytes(head.encode() + b"\n" + zlib.compress(frames.tobytes()))
    seq = read_plus_metafile(path)
    np.testing.assert_array_equal(seq.frames, frames)
    assert seq.spacing_m is None, "PLUS's placeholder spacing 1 1 1 is 'not given'"
    np.testing.assert_allclose(seq.timestamps_s, [1234.567, 1234.6])
    np.testing.assert_array_equal(seq.transforms_mm["ProbeToTracker"][0, :3, 3], [10.5, -3, 7])
    assert np.all(np.isnan(seq.transforms_mm["ProbeToTracker"][1]))
    np.testing.assert_array_equal(seq.transform_ok["ProbeToTracker"], [True, False])
    assert seq.fields["UltrasoundImageOrientation"] == "MF"


def test_writer_never_overwrites(tmp_path, sequence):
    path = write_plus_metafile(tmp_path / "a.mha", sequence)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="exists; pass overwrite=True"):
        write_plus_metafile(path, sequence)
    assert path.read_bytes() == before
    write_plus_metafile(path, sequence, overwrite=True)
    with pytest.raises(ValueError, match="must end in .mha or .mhd"):
        write_plus_metafile(tmp_path / "a.png", sequence)
    with pytest.raises(ValueError, match="must end in .nrrd"):
        write_plus_nrrd(tmp_path / "a.mha2", sequence)


def test_invalid_frame_status_round_trips(tmp_path):
    seq = ImageSequence.make(np.zeros((3, 4, 4), np.uint8), frame_ok=[True, False, True])
    np.testing.assert_array_equal(read_sequence(write_plus_metafile(tmp_path / "s.mha", seq)).frame_ok, [True, False, True])


# ---------------------------------------------------------------- DICOM
def _dicom(tmp_path, frames, **attrs):
    from pydicom.dataset import FileMetaDataset, Dataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.3.1"  # US multi-frame
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = meta.MediaStorageSOPClassUID
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = "US"
    ds.set_pixel_data(frames, photometric_interpretation="RGB" if frames.ndim == 4 else "MONOCHROME2", bits_stored=8)
    for k, v in attrs.items():
        setattr(ds, k, v)
    path = tmp_path / "cine.dcm"
    ds.save_as(path, enforce_file_format=True)
    return path


def test_dicom_multiframe_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    frames = rng.integers(0, 256, (4, 20, 30), dtype=np.uint8)
    path = _dicom(tmp_path, frames, PixelSpacing=[0.12, 0.1], FrameTime=33.3)
    seq = read_sequence(path)
    np.testing.assert_array_equal(seq.frames, frames)
    assert seq.spacing_m == pytest.approx((0.1e-3, 0.12e-3))  # (column, row) from DICOM's row\\column
    np.testing.assert_allclose(seq.timestamps_s, np.arange(4) * 0.0333)
    assert seq.fields["Modality"] == "US"


def test_dicom_ultrasound_region_calibration_and_rgb(tmp_path):
    from pydicom.dataset import Dataset

    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, (2, 10, 12, 3), dtype=np.uint8)
    region = Dataset()
    region.PhysicalUnitsXDirection = 3
    region.PhysicalUnitsYDirection = 3
    region.PhysicalDeltaX = 0.008
    region.PhysicalDeltaY = 0.009
    path = _dicom(tmp_path, rgb, SequenceOfUltrasoundRegions=[region], FrameTimeVector=[0, 40])
    seq = read_dicom(path)
    assert seq.frames.shape == (2, 10, 12)
    assert seq.spacing_m == pytest.approx((0.08e-3, 0.09e-3))
    np.testing.assert_allclose(seq.timestamps_s, [0.0, 0.04])


def test_dicom_without_extension_is_recognised(tmp_path):
    frames = np.zeros((1, 8, 8), dtype=np.uint8)
    path = _dicom(tmp_path, frames)
    bare = path.with_suffix("")
    path.rename(bare)
    assert read_sequence(bare).frames.shape == (1, 8, 8)


# ---------------------------------------------------------------- images and video
def test_png_sequence_and_rgb_to_grey(tmp_path):
    import imageio.v3 as iio

    rng = np.random.default_rng(6)
    frames = rng.integers(0, 256, (3, 9, 11), dtype=np.uint8)
    paths = []
    for i, f in enumerate(frames):
        paths.append(tmp_path / f"f{i}.png")
        iio.imwrite(paths[-1], f)
    seq = read_sequence(paths)
    np.testing.assert_array_equal(seq.frames, frames)
    assert seq.spacing_m is None and seq.timestamps_s is None
    rgb = np.repeat(frames[0][..., None], 3, axis=-1)
    iio.imwrite(tmp_path / "rgb.png", rgb)
    np.testing.assert_allclose(read_sequence(tmp_path / "rgb.png").frames[0], frames[0], atol=1)


def test_multipage_tiff(tmp_path):
    import tifffile

    frames = np.arange(3 * 6 * 7, dtype=np.uint16).reshape(3, 6, 7)
    tifffile.imwrite(tmp_path / "stack.tif", frames, photometric="minisblack")
    np.testing.assert_array_equal(read_sequence(tmp_path / "stack.tif").frames, frames)


def test_video_frames_and_timestamps(tmp_path):
    import imageio.v2 as iio2

    frames = np.zeros((6, 64, 80), dtype=np.uint8)
    for i in range(6):
        frames[i, 20:40, 10 + 8 * i : 30 + 8 * i] = 200
    with iio2.get_writer(tmp_path / "clip.mp4", format="FFMPEG", fps=25, quality=10, macro_block_size=16) as w:
        for f in frames:
            w.append_data(f)
    seq = read_sequence(tmp_path / "clip.mp4")
    assert seq.frames.shape == frames.shape
    np.testing.assert_allclose(seq.timestamps_s, np.arange(6) / 25)
    assert np.mean(np.abs(seq.frames.astype(int) - frames)) < 6  # lossy codec


# ---------------------------------------------------------------- errors
def test_errors_are_one_line_and_name_the_file(tmp_path):
    import imageio.v3 as iio

    cases = []
    cases.append((tmp_path / "missing.png", "no such file"))
    (tmp_path / "notes.txt").write_text("hello")
    cases.append((tmp_path / "notes.txt", "unknown format"))
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    cases.append((tmp_path / "broken.png", "cannot read"))
    (tmp_path / "trunc.mha").write_bytes(b"ObjectType = Image\nNDims = 3\nDimSize = 8 8 4\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + b"\0" * 10)
    cases.append((tmp_path / "trunc.mha", "pixel data is 10 bytes, 256 expected"))
    (tmp_path / "nodata.mhd").write_bytes(b"NDims = 3\nDimSize = 8 8 1\nElementType = MET_UCHAR\nElementDataFile = gone.raw\n")
    cases.append((tmp_path / "nodata.mhd", "data file 'gone.raw' is missing"))
    (tmp_path / "type.mha").write_bytes(b"NDims = 3\nDimSize = 2 2 1\nElementType = MET_FANCY\nElementDataFile = LOCAL\n\0\0\0\0")
    cases.append((tmp_path / "type.mha", "unsupported ElementType"))
    (tmp_path / "vol.mha").write_bytes(b"NDims = 4\nDimSize = 2 2 2 1\nKinds = domain domain domain list\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n" + b"\0" * 8)
    cases.append((tmp_path / "vol.mha", "3-D frames"))
    for path, match in cases:
        with pytest.raises(ValueError, match=match) as exc:
            read_sequence(path)
        assert "\n" not in str(exc.value)
        assert path.name in str(exc.value)
    iio.imwrite(tmp_path / "a.png", np.zeros((4, 4), np.uint8))
    iio.imwrite(tmp_path / "b.png", np.zeros((5, 4), np.uint8))
    with pytest.raises(ValueError, match="frames must have one size"):
        read_sequence([tmp_path / "a.png", tmp_path / "b.png"])
    write_plus_metafile(tmp_path / "m.mha", ImageSequence.make(np.zeros((2, 4, 4), np.uint8)))
    with pytest.raises(ValueError, match="has 2 frames: give one multi-frame file alone"):
        read_sequence([tmp_path / "a.png", tmp_path / "m.mha"])
    with pytest.raises(ValueError, match="is a directory"):
        read_sequence(tmp_path)
    with pytest.raises(ValueError, match="no image files given"):
        read_sequence([])


def test_sequence_fields_are_checked_and_read_only():
    with pytest.raises(ValueError, match=r"spacing_m must be \(x, y\) in \(0, 0.01\] m"):
        ImageSequence.make(np.zeros((1, 4, 4)), spacing_m=(0.0, 1e-4))
    with pytest.raises(ValueError, match="timestamps_s must be 2 finite values"):
        ImageSequence.make(np.zeros((2, 4, 4)), timestamps_s=[0.0])
    with pytest.raises(ValueError, match=r"transforms_mm\['A'\] must have shape \(1, 4, 4\)"):
        ImageSequence.make(np.zeros((1, 4, 4)), transforms_mm={"A": np.eye(3)})
    mine = np.zeros((1, 4, 4))
    seq = ImageSequence.make(mine)
    with pytest.raises(ValueError):
        seq.frames[0, 0, 0] = 1.0
    mine[0, 0, 0] = 2.0  # the caller's array stays writeable
