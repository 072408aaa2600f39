"""Tests for warpvol.io: DICOM series (real scans and synthetic edge cases) and other formats."""

from __future__ import annotations

import gzip
import math
import re
import shutil

import numpy as np
import pydicom
import pytest
from conftest import DATA, requires_data
from pydicom.dataset import Dataset, FileDataset, FileMetaDataset
from pydicom.uid import CTImageStorage, EnhancedCTImageStorage, ExplicitVRLittleEndian, generate_uid

import warpvol as wv
import warpvol.io as wio
from warpvol.io import GeometryError, describe, load
from warpvol.volume import Volume

DICOM = DATA / "dicom"
#: The shared data's ct_head_phantom_128px, byte for byte: the sample warpvol ships, so no skip.
HEAD_128 = wv.sample_path()
HEAD_512 = DICOM / "ct_head_phantom_512px"
BODY_128 = DICOM / "ct_body_128px"
BODY_J2K = DICOM / "ct_body_jpeg2000"
TILTED = DICOM / "ct_head_tilted"
VOLUMES = DATA / "volumes"


# -- helpers ----------------------------------------------------------------------------------
def dicom_files(folder):
    return sorted(p for p in folder.iterdir() if p.is_file() and "LICENSE" not in p.name and p.suffix != ".md")


def reference_stack(folder):
    """Independent oracle: pixel data with rescale, sorted by ImagePositionPatient z (axial series)."""
    slices = []
    for f in dicom_files(folder):
        ds = pydicom.dcmread(f)
        hu = ds.pixel_array.astype(np.float64) * float(ds.RescaleSlope) + float(ds.RescaleIntercept)
        slices.append((float(ds.ImagePositionPatient[2]), hu))
    slices.sort(key=lambda s: s[0])
    return np.array([s[0] for s in slices]), np.stack([s[1] for s in slices])


def copy_series(src, dst, names=None):
    dst.mkdir(exist_ok=True)
    files = dicom_files(src)
    for i, f in enumerate(files):
        shutil.copy(f, dst / (names[i] if names else f.name))
    return files


def _file_dataset(path, sop_class, rows, cols, dtype, series_uid):
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop_class
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = FileDataset(str(path), {}, file_meta=meta, preamble=b"\0" * 128)
    ds.SOPClassUID = sop_class
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID = "1.2.3.4"
    ds.SeriesInstanceUID = series_uid
    ds.SeriesDescription = "synthetic"
    ds.Modality = "CT"
    ds.Rows, ds.Columns = rows, cols
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = ds.BitsStored = 8 * np.dtype(dtype).itemsize
    ds.HighBit = ds.BitsStored - 1
    ds.PixelRepresentation = int(np.dtype(dtype).kind == "i")
    return ds


def write_slice(path, pixels, position, *, orientation=(1, 0, 0, 0, 1, 0), pixel_spacing=(1.0, 1.0),
                series_uid="1.2.3.4.5", slope=None, intercept=None):  # fmt: skip
    """Write a minimal single-frame CT slice; ``pixel_spacing`` is DICOM's (row, column) order."""
    ds = _file_dataset(path, CTImageStorage, *pixels.shape, pixels.dtype, series_uid)
    ds.ImagePositionPatient = [f"{v:.6f}" for v in position]
    ds.ImageOrientationPatient = [f"{v:.8f}" for v in orientation]
    ds.PixelSpacing = list(pixel_spacing)
    if slope is not None:
        ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
    ds.PixelData = np.ascontiguousarray(pixels).tobytes()
    ds.save_as(path, enforce_file_format=True)
    return path


def write_multiframe(path, frames, positions=None, *, pixel_spacing=(0.5, 0.7), spacing_between=2.5):
    """Enhanced CT file; per-frame PlanePositionSequence when ``positions`` is given."""
    ds = _file_dataset(path, EnhancedCTImageStorage, *frames.shape[1:], frames.dtype, "1.2.3.4.6")
    ds.NumberOfFrames = len(frames)
    measures = Dataset()
    measures.PixelSpacing = list(pixel_spacing)
    measures.SliceThickness = spacing_between
    measures.SpacingBetweenSlices = spacing_between
    orientation = Dataset()
    orientation.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    rescale = Dataset()
    rescale.RescaleSlope, rescale.RescaleIntercept, rescale.RescaleType = 1, -1024, "HU"
    shared = Dataset()
    shared.PixelMeasuresSequence = [measures]
    shared.PlaneOrientationSequence = [orientation]
    shared.PixelValueTransformationSequence = [rescale]
    ds.SharedFunctionalGroupsSequence = [shared]
    if positions is not None:
        groups = []
        for p in positions:
            plane = Dataset()
            plane.ImagePositionPatient = list(p)
            group = Dataset()
            group.PlanePositionSequence = [plane]
            groups.append(group)
        ds.PerFrameFunctionalGroupsSequence = groups
    else:
        ds.ImagePositionPatient = [10, 20, 30]
    ds.PixelData = np.ascontiguousarray(frames).tobytes()
    ds.save_as(path, enforce_file_format=True)
    return path


@pytest.fixture(scope="module")
def head512():
    if not HEAD_512.exists():
        pytest.skip(f"test data not found: {HEAD_512}")
    return load(HEAD_512, progress=False)


# -- real DICOM series ------------------------------------------------------------------------
def test_head_512_geometry_values_and_skipped_files(head512):
    vol = head512
    assert vol.shape == (140, 512, 512)
    np.testing.assert_allclose(vol.spacing, (0.4512, 0.4512, 1.0), atol=1e-3)
    assert vol.dtype == np.int16
    assert vol.value_range == (-1024.0, 1033.0)
    assert vol.modality == "CT"
    np.testing.assert_allclose(vol.direction, np.eye(3), atol=1e-9)
    # The folder also holds LICENSE and README.md, which are not DICOM and must be skipped.
    assert {"LICENSE", "README.md"} <= {p.name for p in HEAD_512.iterdir()}
    assert vol.metadata["num_files"] == 140


def test_head_128_matches_independent_reference():
    vol = load(HEAD_128)
    assert vol.shape == (28, 128, 128)
    np.testing.assert_allclose(vol.spacing, (1.804688, 1.804688, 5.0), atol=1e-6)
    z, ref = reference_stack(HEAD_128)
    np.testing.assert_array_equal(vol.data, ref)
    np.testing.assert_allclose(vol.origin[2], z[0])
    assert vol.dtype == np.int16  # uint16 storage with intercept −1024: HU fit int16
    meta = vol.metadata
    assert meta["Modality"] == "CT"
    assert meta["SeriesDescription"].startswith("STD BRAIN 5MM")
    assert meta["TransferSyntaxUID"] == "1.2.840.10008.1.2.1"
    assert meta["num_files"] == 28 and meta["source"] == str(HEAD_128)


def test_slices_sorted_by_position_not_file_name(tmp_path):
    rng = np.random.default_rng(0)
    n = len(dicom_files(HEAD_128))
    names = [f"slice_{i:03d}.dcm" for i in rng.permutation(n)]
    copy_series(HEAD_128, tmp_path / "shuffled", names)
    shuffled = load(tmp_path / "shuffled")
    original = load(HEAD_128)
    np.testing.assert_array_equal(shuffled.data, original.data)
    np.testing.assert_allclose(shuffled.origin, original.origin)
    # The index-k slice sits at origin + k * dz along the normal, which points to +z here.
    positions = sorted(float(pydicom.dcmread(f, stop_before_pixels=True).ImagePositionPatient[2])
                       for f in (tmp_path / "shuffled").iterdir())  # fmt: skip
    assert np.all(np.diff(positions) > 0)
    np.testing.assert_allclose(shuffled.origin[2] + 5.0 * np.arange(n), positions, atol=1e-6)
    assert shuffled.direction[2, 2] == pytest.approx(1.0)


@requires_data(TILTED)
def test_tilted_series_raises_geometry_error():
    with pytest.raises(GeometryError) as err:
        load(TILTED)
    message = str(err.value)
    assert "tilt" in message and "18.5" in message
    assert "1.081" in message and "6.999" in message  # min and max gap in mm
    assert "resample=True" in message
    assert isinstance(err.value, ValueError)


@requires_data(TILTED)
def test_tilted_series_resampled_onto_regular_grid():
    vol = load(TILTED, resample=True)
    np.testing.assert_allclose(vol.direction.T @ vol.direction, np.eye(3), atol=1e-6)
    # k runs along the slice normal, tilted 18.5° from the scanner z axis.
    assert math.degrees(math.acos(vol.direction[2, 2])) == pytest.approx(18.5, abs=0.05)
    np.testing.assert_allclose(vol.spacing, (0.48828, 0.48828, 1.081), atol=1e-3)
    nz, ny, nx = vol.shape
    assert nx == 512 and 512 <= ny <= 650  # in-plane footprint grows by the shear
    assert (nz - 1) * vol.spacing[2] == pytest.approx(144.1, abs=1.5)  # 13×4.0 + 1.08 + 13×7.0 mm
    assert np.all(np.isfinite(vol.data))
    lo, hi = vol.value_range
    assert lo < -900 and hi > 500
    assert vol.metadata["resampled"] is True


def test_resampling_reproduces_an_affine_field_under_tilt_and_uneven_gaps(tmp_path):
    """Linear interpolation is exact for affine functions: a strong check of the shear handling."""
    tilt = math.radians(15.0)
    row, col = np.array([1.0, 0, 0]), np.array([0, math.cos(tilt), -math.sin(tilt)])
    dy, dx = 1.0, 0.8  # DICOM (row, column) pixel spacing
    weights, offset = np.array([2.0, 3.0, -1.5]), 100.0
    ny, nx = 20, 24
    jj, ii = np.mgrid[0:ny, 0:nx]
    for k, z in enumerate([0.0, 2.0, 4.0, 5.0, 8.0, 9.5]):  # uneven steps along the scanner z axis
        pos = np.array([-5.0, -3.0, z])
        world = pos + ii[..., None] * dx * row + jj[..., None] * dy * col
        raw = np.rint((world @ weights + offset) / 0.01).astype(np.uint16)
        write_slice(tmp_path / f"{k}.dcm", raw, pos, orientation=(*row, *col), pixel_spacing=(dy, dx),
                    slope=0.01, intercept=0)  # fmt: skip
    with pytest.raises(GeometryError, match=r"tilt of 15\.00°"):
        load(tmp_path)
    vol = load(tmp_path, resample=True)
    assert vol.dtype == np.float32
    np.testing.assert_allclose(vol.direction[:, 2], np.cross(row, col), atol=1e-6)
    assert vol.spacing[2] == pytest.approx(1.0 * math.cos(tilt), abs=1e-5)  # smallest gap along the normal

    k, j, i = np.indices(vol.shape).reshape(3, -1)
    world = (vol.index_to_world @ np.stack([i, j, k, np.ones_like(i)]).astype(float))[:3].T
    expected = (world @ weights + offset).reshape(vol.shape)
    filled = vol.data == vol.data.min()
    assert filled.mean() < 0.5  # most of the grid lies inside the acquired slab
    np.testing.assert_allclose(vol.data[~filled], expected[~filled], atol=0.02)


def test_missing_slice_is_a_gap_unless_resampled(tmp_path):
    files = copy_series(HEAD_128, tmp_path / "gap")
    z, ref = reference_stack(HEAD_128)
    middle = 14  # z is sorted: remove the file of the 15th slice
    victim = next(
        f for f in files if float(pydicom.dcmread(f, stop_before_pixels=True).ImagePositionPatient[2]) == z[middle]
    )
    (tmp_path / "gap" / victim.name).unlink()
    with pytest.raises(GeometryError, match=r"5\.000 to 10\.000 mm.*resample=True") as err:
        load(tmp_path / "gap")
    # The message names the two slices around the gap.
    name_at = {float(pydicom.dcmread(f, stop_before_pixels=True).ImagePositionPatient[2]): f.name for f in files}
    assert f"10.000 mm between {name_at[z[middle - 1]]} and {name_at[z[middle + 1]]}" in str(err.value)
    vol = load(tmp_path / "gap", resample=True)
    assert vol.shape == (28, 128, 128)
    assert vol.spacing[2] == pytest.approx(5.0)
    keep = np.arange(28) != middle
    np.testing.assert_array_equal(vol.data[keep], ref[keep])
    np.testing.assert_allclose(vol.data[middle], (ref[middle - 1] + ref[middle + 1]) / 2, atol=0.5)


@requires_data(BODY_J2K)
@requires_data(BODY_128)
def test_jpeg2000_decodes_and_matches_the_derived_128px_series():
    big = load(BODY_J2K, progress=False)
    assert big.shape == (20, 512, 512)
    assert big.dtype == np.int16
    assert big.metadata["TransferSyntaxUID"] == "1.2.840.10008.1.2.4.90"
    np.testing.assert_allclose(big.spacing, (0.9765625, 0.9765625, 2.0), atol=1e-6)
    small = load(BODY_128)
    # The README says ct_body_128px is the 4×4 block mean of this series (rounded to integers).
    block_mean = big.data.astype(np.float64).reshape(20, 128, 4, 128, 4).mean(axis=(2, 4))
    np.testing.assert_allclose(block_mean[10], small.data[10], atol=0.5 + 1e-9)
    np.testing.assert_allclose(block_mean, small.data, atol=0.5 + 1e-9)
    lo, hi = big.value_range
    assert lo <= -900 and hi >= 500


@requires_data(BODY_J2K)
@pytest.mark.parametrize("precheck", [True, False], ids=["precheck", "pydicom-error"])
def test_missing_jpeg2000_decoder_names_the_extra(monkeypatch, precheck):
    from pydicom.pixels import get_decoder

    decoder = get_decoder("1.2.840.10008.1.2.4.90")
    if not hasattr(decoder, "_available"):
        pytest.skip("this pydicom keeps its plugins elsewhere")
    monkeypatch.setattr(decoder, "_available", {})  # as if no plugin were installed
    if not precheck:
        monkeypatch.setattr(wio.dicom, "_decoder_missing", lambda uid: False)  # reach pydicom's own error
    with pytest.raises(RuntimeError) as err:
        load(BODY_J2K, progress=False)
    assert "warpvol[dicom-codecs]" in str(err.value)
    assert "JPEG 2000" in str(err.value) and "1.2.840.10008.1.2.4.90" in str(err.value)


# -- DICOM edge cases -------------------------------------------------------------------------
def _second_series(folder, n=20):
    """A generated 20-slice series of its own UID beside the head: 128×128 int16, 2 mm apart."""
    rng = np.random.default_rng(3)
    uid = generate_uid()
    for k in range(n):
        write_slice(folder / f"other_{k:02d}.dcm", rng.integers(-1000, 1000, (128, 128), dtype=np.int16),
                    (0.0, 0.0, 2.0 * k), series_uid=uid)
    return uid


def test_two_series_need_series_argument(tmp_path):
    copy_series(HEAD_128, tmp_path)
    other_uid = _second_series(tmp_path)
    head_uid = str(pydicom.dcmread(dicom_files(HEAD_128)[0], stop_before_pixels=True).SeriesInstanceUID)
    with pytest.raises(ValueError) as err:
        load(tmp_path)
    message = str(err.value)
    assert head_uid in message and other_uid in message and "series=" in message
    assert "28 slices" in message and "20 slices" in message
    assert "STD BRAIN 5MM" in message
    assert load(tmp_path, series=head_uid).shape == (28, 128, 128)
    assert load(tmp_path, series=other_uid).shape == (20, 128, 128)
    by_index = {load(tmp_path, series=i).metadata["SeriesInstanceUID"] for i in (0, 1)}
    assert by_index == {head_uid, other_uid}
    with pytest.raises(ValueError, match=re.escape("1.2.3.999")):
        load(tmp_path, series="1.2.3.999")
    with pytest.raises(ValueError, match="out of range"):
        load(tmp_path, series=2)


def test_duplicate_position_names_both_files(tmp_path):
    files = copy_series(HEAD_128, tmp_path)
    shutil.copy(files[3], tmp_path / "copy_of_slice.dcm")
    with pytest.raises(ValueError, match="share a position") as err:
        load(tmp_path)
    assert "copy_of_slice.dcm" in str(err.value) and files[3].name in str(err.value)


def test_missing_pixel_data_names_the_file(tmp_path):
    files = copy_series(HEAD_128, tmp_path)
    ds = pydicom.dcmread(tmp_path / files[5].name)
    del ds.PixelData
    ds.save_as(tmp_path / files[5].name)
    with pytest.raises(ValueError, match="no PixelData") as err:
        load(tmp_path)
    assert files[5].name in str(err.value)


@pytest.mark.parametrize("keep_bytes", [-1000, 200], ids=["in-pixel-data", "in-header"])
def test_truncated_file_names_the_file(tmp_path, keep_bytes):
    files = copy_series(HEAD_128, tmp_path)
    victim = tmp_path / files[7].name
    blob = victim.read_bytes()
    victim.write_bytes(blob[:keep_bytes])
    with pytest.raises(ValueError, match="truncated") as err:
        load(tmp_path)
    assert victim.name in str(err.value)


def test_slices_of_different_sizes(tmp_path):
    files = copy_series(HEAD_128, tmp_path)
    ds = pydicom.dcmread(tmp_path / files[2].name)
    small = np.ascontiguousarray(ds.pixel_array[::2, ::2])
    ds.Rows, ds.Columns = small.shape
    ds.PixelData = small.tobytes()
    ds.save_as(tmp_path / files[2].name)
    with pytest.raises(ValueError, match="differ in size") as err:
        load(tmp_path)
    assert files[2].name in str(err.value) and "64" in str(err.value)


def test_multiframe_with_per_frame_positions(tmp_path):
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 3000, size=(5, 6, 7), dtype=np.uint16)
    z = np.array([40.0, 30.0, 50.0, 35.0, 45.0])  # out of order on purpose
    path = write_multiframe(tmp_path / "enhanced.dcm", frames, [(1.0, 2.0, zk) for zk in z])
    vol = load(path)
    order = np.argsort(z)
    assert vol.shape == (5, 6, 7)
    np.testing.assert_array_equal(vol.data, frames[order].astype(np.int32) - 1024)
    assert vol.dtype == np.int16
    np.testing.assert_allclose(vol.spacing, (0.7, 0.5, 5.0))  # (column, row) pixel spacing; z from positions
    np.testing.assert_allclose(vol.origin, (1.0, 2.0, 30.0))


def test_multiframe_without_positions_uses_slice_spacing(tmp_path):
    frames = np.arange(3 * 4 * 5, dtype=np.uint16).reshape(3, 4, 5)
    vol = load(write_multiframe(tmp_path / "enhanced.dcm", frames, None, spacing_between=2.5))
    np.testing.assert_array_equal(vol.data, frames.astype(np.int32) - 1024)
    np.testing.assert_allclose(vol.spacing, (0.7, 0.5, 2.5))
    np.testing.assert_allclose(vol.origin, (10, 20, 30))


def test_single_slice_and_pixel_types(tmp_path):
    pixels = np.arange(12, dtype=np.uint8).reshape(3, 4)
    vol = load(write_slice(tmp_path / "one.dcm", pixels, (0, 0, 7)))
    assert vol.shape == (1, 3, 4) and vol.dtype == np.uint8
    np.testing.assert_array_equal(vol.data[0], pixels)
    u16 = np.array([[0, 60000]], dtype=np.uint16)
    assert load(write_slice(tmp_path / "u16.dcm", u16, (0, 0, 0))).dtype == np.uint16
    frac = load(write_slice(tmp_path / "frac.dcm", u16, (0, 0, 0), slope=0.5, intercept=-10))
    assert frac.dtype == np.float32
    np.testing.assert_allclose(frac.data[0], [[-10.0, 29990.0]])
    big = load(write_slice(tmp_path / "big.dcm", u16, (0, 0, 0), slope=1, intercept=-1024))
    assert big.dtype == np.float32  # 60000 − 1024 does not fit int16
    np.testing.assert_array_equal(big.data[0], [[-1024, 58976]])


def test_progress_bar_for_many_files(tmp_path, capsys):
    for k in range(60):
        write_slice(tmp_path / f"{k}.dcm", np.zeros((2, 2), np.int16), (0, 0, k))
    assert load(tmp_path, progress=True).shape == (60, 2, 2)
    assert "Reading DICOM" in capsys.readouterr().err
    load(tmp_path, progress=False)
    assert capsys.readouterr().err == ""


def test_explicit_file_list_and_non_dicom_members(tmp_path):
    paths = [write_slice(tmp_path / f"{k}.dcm", np.full((2, 3), k, np.int16), (0, 0, -k)) for k in range(3)]
    vol = load(paths[::-1])
    np.testing.assert_array_equal(vol.data[:, 0, 0], [2, 1, 0])  # sorted by position along +z
    (tmp_path / "notes.txt").write_text("not DICOM")
    assert load(tmp_path).shape == (3, 2, 3)  # skipped silently in a folder ...
    with pytest.raises(ValueError, match=re.escape("notes.txt")):
        load([*paths, tmp_path / "notes.txt"])  # ... but not when listed explicitly


def test_empty_folder_and_missing_paths(tmp_path):
    (tmp_path / "README").write_text("nothing here")
    with pytest.raises(ValueError, match="no DICOM image files"):
        load(tmp_path)
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "absent")
    with pytest.raises(FileNotFoundError):
        load([tmp_path / "absent.dcm"])


# -- other formats ----------------------------------------------------------------------------
@requires_data(VOLUMES / "HeadMRVolume.mhd")
def test_metaimage():
    vol = load(VOLUMES / "HeadMRVolume.mhd")
    assert vol.dims == (48, 62, 42) and vol.dtype == np.uint8
    np.testing.assert_allclose(vol.spacing, (4.0, 4.0, 4.0))
    assert vol.metadata["source"].endswith("HeadMRVolume.mhd")


@requires_data(VOLUMES / "hydrogen.vti")
def test_vti():
    vol = load(VOLUMES / "hydrogen.vti")
    assert vol.dims == (64, 64, 64) and vol.dtype == np.float32
    np.testing.assert_allclose(vol.spacing, (1.0, 1.0, 1.0))


@requires_data(VOLUMES / "embryo_256x256x256_uint8.npz")
def test_npz_with_spacing():
    vol = load(VOLUMES / "embryo_256x256x256_uint8.npz", spacing=(0.5, 0.5, 1.25), origin=(1, 2, 3))
    assert vol.shape == (256, 256, 256) and vol.dtype == np.uint8
    np.testing.assert_allclose(vol.spacing, (0.5, 0.5, 1.25))
    np.testing.assert_allclose(vol.origin, (1, 2, 3))
    with pytest.raises(ValueError, match="no array 'nope'"):
        load(VOLUMES / "embryo_256x256x256_uint8.npz", key="nope")


@requires_data(VOLUMES / "engine_256x256x128_uint8.raw.gz")
def test_gzip_raw_needs_shape_and_dtype():
    path = VOLUMES / "engine_256x256x128_uint8.raw.gz"
    with pytest.raises(ValueError, match="shape="):
        load(path)
    vol = load(path, shape=(128, 256, 256), dtype="uint8")
    assert vol.dims == (256, 256, 128)
    with gzip.open(path) as fh:
        first_row = np.frombuffer(fh.read(256), np.uint8)
    np.testing.assert_array_equal(vol.data[0, 0], first_row)  # x fastest on disk
    with pytest.raises(ValueError, match="needs"):
        load(path, shape=(128, 256, 255), dtype="uint8")


def test_npy_and_argument_checks(tmp_path):
    arr = np.arange(24, dtype=np.int16).reshape(2, 3, 4)
    np.save(tmp_path / "a.npy", arr)
    vol = load(tmp_path / "a.npy", spacing=(1, 2, 3))
    np.testing.assert_array_equal(vol.data, arr)
    assert vol.dims == (4, 3, 2)
    np.save(tmp_path / "flat.npy", arr.reshape(-1))
    with pytest.raises(ValueError, match="3-D"):
        load(tmp_path / "flat.npy")
    with pytest.raises(ValueError, match="only apply"):
        load(tmp_path / "a.npy", shape=(2, 3, 4))
    (tmp_path / "mesh.stl").write_text("solid")
    with pytest.raises(ValueError, match=r"\.nrrd"):
        load(tmp_path / "mesh.stl")


def test_vti_round_trip_keeps_direction(tmp_path):
    theta = math.radians(30)
    rot = np.array([[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0], [0, 0, 1]])
    data = np.random.default_rng(2).normal(size=(4, 5, 6)).astype(np.float32)
    vol = Volume(data, spacing=(0.5, 0.75, 2.0), origin=(-3, 4, 5), direction=rot)
    grid = vol.to_pyvista()
    grid.save(tmp_path / "v.vti")
    for v in (Volume.from_pyvista(grid), load(tmp_path / "v.vti")):
        np.testing.assert_array_equal(v.data, data)
        np.testing.assert_allclose(v.spacing, vol.spacing)
        np.testing.assert_allclose(v.origin, vol.origin)
        np.testing.assert_allclose(v.direction, rot, atol=1e-12)


def test_nrrd_orientation_and_space_conversion(tmp_path):
    data = np.arange(4 * 5 * 12, dtype=np.int16).reshape(4, 5, 12)
    header = (
        "NRRD0004\ntype: short\ndimension: 3\nspace: right-anterior-superior\nsizes: 12 5 4\n"
        "space directions: (0,2,0) (-3,0,0) (0,0,1.5)\nspace origin: (10,20,30)\nendian: little\n"
        "encoding: gzip\n\n"
    )
    (tmp_path / "v.nrrd").write_bytes(header.encode() + gzip.compress(data.tobytes()))
    vol = load(tmp_path / "v.nrrd")
    np.testing.assert_array_equal(vol.data, data)
    np.testing.assert_allclose(vol.spacing, (2, 3, 1.5))
    # RAS → LPS flips x and y.
    np.testing.assert_allclose(vol.direction, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    np.testing.assert_allclose(vol.origin, (-10, -20, 30))
    # Detached header with plain spacings.
    data.tofile(tmp_path / "v.raw")
    (tmp_path / "v.nhdr").write_text(
        "NRRD0004\ntype: int16\ndimension: 3\nsizes: 12 5 4\nspacings: 1 2 3\nendian: little\n"
        "encoding: raw\ndata file: v.raw\n"
    )
    vol = load(tmp_path / "v.nhdr")
    np.testing.assert_array_equal(vol.data, data)
    np.testing.assert_allclose(vol.spacing, (1, 2, 3))


def test_nifti_qform_becomes_lps_direction(tmp_path):
    import pyvista as pv
    from vtkmodules.vtkCommonMath import vtkMatrix4x4
    from vtkmodules.vtkIOImage import vtkNIFTIImageWriter

    data = np.arange(5 * 6 * 7, dtype=np.int16).reshape(5, 6, 7)
    grid = pv.ImageData(dimensions=(7, 6, 5), spacing=(1, 2, 3))
    grid.point_data["v"] = data.reshape(-1)
    qform, rot, shift = vtkMatrix4x4(), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]), (10, 20, 30)
    for r in range(3):
        for c in range(3):
            qform.SetElement(r, c, rot[r, c])
        qform.SetElement(r, 3, shift[r])
    writer = vtkNIFTIImageWriter()
    writer.SetInputData(grid)
    writer.SetQFormMatrix(qform)
    writer.SetFileName(str(tmp_path / "v.nii.gz"))
    writer.Write()
    vol = load(tmp_path / "v.nii.gz")
    np.testing.assert_array_equal(vol.data, data)
    np.testing.assert_allclose(vol.spacing, (1, 2, 3))
    np.testing.assert_allclose(vol.direction, np.diag([-1, -1, 1]) @ rot, atol=1e-6)
    np.testing.assert_allclose(vol.origin, (-10, -20, 30), atol=1e-6)


# -- describe ---------------------------------------------------------------------------------
def test_describe_lists_dims_dtype_and_series():
    vol = load(HEAD_128)
    text = describe(vol)
    assert "128 × 128 × 28" in text
    assert "int16" in text
    assert "1.805 × 1.805 × 5 mm" in text
    assert vol.metadata["SeriesInstanceUID"] in text
    assert "modality   CT" in text and "896.0 KiB" in text  # 128·128·28 int16


def test_describe_plain_volume():
    text = describe(Volume(np.zeros((2, 3, 4), np.float32)))
    assert "4 × 3 × 2" in text and "float32" in text and "unknown" in text


# -- loader errors point the right way (issue #12) ----------------------------------------------
@pytest.mark.filterwarnings("ignore:Invalid value for VR DS")
def test_nan_image_position_names_the_tag_and_file(tmp_path):
    files = copy_series(HEAD_128, tmp_path)
    ds = pydicom.dcmread(tmp_path / files[3].name)
    ds.ImagePositionPatient = ["nan", "0", "0"]
    ds.save_as(tmp_path / files[3].name)
    with pytest.raises(ValueError, match="ImagePositionPatient") as err:
        load(tmp_path)
    message = str(err.value)
    assert files[3].name in message and "nan" in message and "finite" in message
    assert "spacing" not in message  # it used to blame the volume's z spacing


@pytest.mark.parametrize("content", [b"", bytes(60)], ids=["empty", "zero-preamble"])
def test_damaged_slice_is_reported_before_geometry(tmp_path, content):
    files = copy_series(HEAD_128, tmp_path)
    (tmp_path / files[4].name).write_bytes(content)
    with pytest.raises(ValueError, match="damaged DICOM slice") as err:
        load(tmp_path)
    assert files[4].name in str(err.value)
    assert not isinstance(err.value, GeometryError) and "resample=True" not in str(err.value).split(":")[0]


def test_non_dicom_named_dcm_is_damaged_but_other_files_are_skipped(tmp_path):
    for k in range(3):
        write_slice(tmp_path / f"{k}.dcm", np.full((2, 3), k, np.int16), (0, 0, k))
    (tmp_path / "README.txt").write_text("notes")
    assert load(tmp_path).shape == (3, 2, 3)
    (tmp_path / "9.dcm").write_text("this is not DICOM")
    with pytest.raises(ValueError, match=r"9\.dcm is named \.dcm but has no DICOM header"):
        load(tmp_path)


def test_wrong_rows_tag_is_reported_against_pixel_data_length(tmp_path):
    copy_series(HEAD_128, tmp_path)
    for f in tmp_path.iterdir():
        ds = pydicom.dcmread(f)
        ds.Rows = 127  # every file, so the slices still agree in size
        ds.save_as(f)
    expected = r"Rows 127 × Columns 128 .* needs 32512 bytes of PixelData, but it holds 32768"
    with pytest.raises(ValueError, match=expected):
        load(tmp_path)


# -- readers verify what they read (issue #12) --------------------------------------------------
def _mha_bytes(data, **fields):
    header = {"ObjectType": "Image", "NDims": 3, "DimSize": " ".join(map(str, data.shape[::-1])),
              "ElementType": "MET_SHORT", "ElementSpacing": "1 2 3", **fields}  # fmt: skip
    text = "".join(f"{k} = {v}\n" for k, v in header.items() if v is not None)
    return text.encode()


def test_metaimage_header_problems_are_errors(tmp_path):
    data = np.arange(2 * 3 * 4, dtype=np.int16).reshape(2, 3, 4)
    good = tmp_path / "good.mha"
    good.write_bytes(_mha_bytes(data, ElementDataFile="LOCAL") + data.tobytes())
    np.testing.assert_array_equal(load(good).data, data)
    np.testing.assert_allclose(load(good).spacing, (1, 2, 3))

    short = tmp_path / "short.mha"
    short.write_bytes(_mha_bytes(data, ElementDataFile="LOCAL") + data.tobytes()[:-10])
    with pytest.raises(ValueError, match=r"short\.mha.*needs 48 bytes.*38.*truncated"):
        load(short)
    lying = tmp_path / "lying.mha"
    lying.write_bytes(_mha_bytes(data, DimSize="4 3 3", ElementDataFile="LOCAL") + data.tobytes())
    with pytest.raises(ValueError, match=r"lying\.mha.*DimSize 4 3 3.*72 bytes.*48"):
        load(lying)
    text = tmp_path / "text.mha"
    text.write_text("just some notes\nnothing else\n")
    with pytest.raises(ValueError, match=r"text\.mha is not a valid MetaImage file.*line 1"):
        load(text)
    detached = tmp_path / "detached.mhd"
    detached.write_bytes(_mha_bytes(data, ElementDataFile="detached.raw"))
    with pytest.raises(FileNotFoundError, match=r"detached\.mhd.*ElementDataFile.*detached\.raw.*does not exist"):
        load(detached)
    (tmp_path / "detached.raw").write_bytes(data.tobytes())
    np.testing.assert_array_equal(load(detached).data, data)
    (tmp_path / "detached.raw").write_bytes(data.tobytes()[:20])
    with pytest.raises(ValueError, match=r"detached\.mhd.*needs 48 bytes.*20 in .*detached\.raw"):
        load(detached)


def test_vtk_reader_errors_become_exceptions(tmp_path):
    import pyvista as pv

    grid = pv.ImageData(dimensions=(4, 3, 2))
    grid.point_data["v"] = np.arange(24, dtype=np.float32)
    for suffix in (".vti", ".vtk"):
        path = tmp_path / f"v{suffix}"
        grid.save(path)
        np.testing.assert_array_equal(load(path).data.reshape(-1), grid.point_data["v"])
        blob = path.read_bytes()
        path.write_bytes(blob[: len(blob) * 2 // 3])
        with pytest.raises(ValueError, match=re.escape(str(path))):
            load(path)


def test_truncated_nifti_and_nrrd_gzip_are_errors(tmp_path):
    import nibabel as nib

    data = np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6)  # (z, y, x)
    nib.save(nib.Nifti1Image(data.transpose(2, 1, 0), np.diag([2.0, 3.0, 4.0, 1.0])), tmp_path / "v.nii.gz")
    vol = load(tmp_path / "v.nii.gz")
    np.testing.assert_array_equal(vol.data, data)
    np.testing.assert_allclose(vol.spacing, (2, 3, 4))
    np.testing.assert_allclose(vol.direction, np.diag([-1, -1, 1]))  # RAS → LPS
    blob = (tmp_path / "v.nii.gz").read_bytes()
    for cut in (len(blob) - 3, len(blob) // 2, 30):
        (tmp_path / "cut.nii.gz").write_bytes(blob[:cut])
        with pytest.raises(ValueError, match=r"cut\.nii\.gz.*(ends early|damaged|truncated)"):
            load(tmp_path / "cut.nii.gz")

    header = "NRRD0004\ntype: short\ndimension: 3\nsizes: 6 5 4\nencoding: gzip\nendian: little\n\n"
    body = gzip.compress(data.tobytes())
    (tmp_path / "v.nrrd").write_bytes(header.encode() + body)
    np.testing.assert_array_equal(load(tmp_path / "v.nrrd").data, data)
    for cut in (len(body) - 3, len(body) // 2):
        (tmp_path / "cut.nrrd").write_bytes(header.encode() + body[:cut])
        with pytest.raises(ValueError, match=r"cut\.nrrd"):
            load(tmp_path / "cut.nrrd")


# -- a Volume cannot go stale (issue #12) -------------------------------------------------------
def test_volume_data_is_read_only_and_replaceable():
    source = np.zeros((2, 3, 4), np.float32)
    vol = Volume(source)
    source[0, 0, 0] = 100  # the caller's array was copied
    assert vol.value_range == (0.0, 0.0)
    with pytest.raises(ValueError, match="read-only"):
        vol.data[0, 0, 0] = 5
    bigger = vol.with_data(np.full((2, 3, 4), 7, np.int16))
    assert bigger.value_range == (7.0, 7.0) and vol.value_range == (0.0, 0.0)
    np.testing.assert_array_equal(bigger.spacing, vol.spacing)
    vol = vol.with_data(np.arange(24, dtype=np.float64).reshape(2, 3, 4))  # checked like the constructor's
    assert vol.value_range == (0.0, 23.0) and vol.dtype == np.float32 and not vol.data.flags.writeable
    with pytest.raises(ValueError, match="3-D"):
        vol.with_data(np.zeros((2, 2)))
    frozen = np.frombuffer(bytes(8), np.uint8).reshape(2, 2, 2)
    assert Volume(frozen).data is frozen  # read-only input: no copy
    import copy
    import pickle

    for clone in (copy.deepcopy(vol), pickle.loads(pickle.dumps(vol))):
        np.testing.assert_array_equal(clone.data, vol.data)
        assert not clone.data.flags.writeable and clone.value_range == vol.value_range


def test_loaders_hand_over_read_only_arrays_without_copy(tmp_path):
    arr = np.arange(24, dtype=np.int16).reshape(2, 3, 4)
    np.save(tmp_path / "a.npy", arr)
    vol = load(tmp_path / "a.npy")
    assert not vol.data.flags.writeable
    assert vol.data.base is None or not vol.data.base.flags.writeable


def test_slice_with_another_pixel_type_is_reported(tmp_path):
    for k in range(3):
        write_slice(tmp_path / f"{k}.dcm", np.full((2, 3), -5 + k, np.int16), (0, 0, k))
    ds = pydicom.dcmread(tmp_path / "1.dcm")
    ds.PixelRepresentation = 0  # as if a flipped bit made it unsigned: -4 would read as 65532
    ds.save_as(tmp_path / "1.dcm")
    with pytest.raises(ValueError, match=r"1\.dcm stores pixels differently .*PixelRepresentation 1 vs 0"):
        load(tmp_path)
