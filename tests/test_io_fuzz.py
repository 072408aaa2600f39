"""Fuzzing the readers: a damaged file either loads exactly as written or raises a clear error.

For every format a small valid file is written, then broken: truncated at fixed points (inside
the header, at its end, inside the data) and at points Hypothesis draws, with header bytes
flipped, with sizes in the header that lie, and with a detached data file dropped. Each variant
must either load EXACTLY the original data and geometry, or raise ``ValueError`` (including
``GeometryError``), ``FileNotFoundError`` or ``RuntimeError`` whose message names the file. Any
other exception, or a volume with other values, fails.

Header flips: text headers (MetaImage, NRRD, .npy, VTK XML) get their high bit flipped, which
no valid header holds, so the flip must be caught or land in an ignored byte. In the binary
headers of NIfTI and DICOM a byte may instead become another valid value (a different pixdim is
a different, valid file), so there the geometry may change but the voxel values may not. A third
property sets any header byte of any format to any other value: the geometry may change, the
values may not.

The Hypothesis tests are marked ``slow`` and draw 25 examples each (about 10 s for the module);
``WARPVOL_FUZZ_EXAMPLES=2000`` runs a longer hunt (a few minutes).
"""

from __future__ import annotations

import gzip
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_io import write_slice

from warpvol.io import GeometryError, load

RNG = np.random.default_rng(12)
DATA = RNG.integers(-1000, 3000, size=(3, 4, 5), dtype=np.int16)  # (z, y, x)
SPACING = (0.5, 0.75, 2.0)
ORIGIN = (1.0, 2.0, 3.0)
#: Examples per format and test; WARPVOL_FUZZ_EXAMPLES raises it for a longer hunt (CI keeps 25).
FUZZ = settings(
    max_examples=int(os.environ.get("WARPVOL_FUZZ_EXAMPLES", "25")),
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
ERRORS = (ValueError, FileNotFoundError, RuntimeError)
# pydicom warns about each damaged value it decodes; damage is what these tests make.
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning:pydicom.valuerep")


@dataclass
class Sample:
    """A valid file (``path``; ``data_file`` when detached), how to load it, and where its header is."""

    path: Path
    header_len: int  # bytes of header at the start of ``path``
    kwargs: dict
    data_file: Path | None = None
    binary_header: bool = False  # flipped bytes may be valid values (NIfTI, DICOM)
    geometry: bool = True  # the file carries spacing/origin (not .npy/.npz/raw)

    def load(self):
        return load(self.path, progress=False, **self.kwargs)


# -- writers: one small valid file per format ---------------------------------------------------
def _mha_header(dims, element_type="MET_SHORT", data_file="LOCAL") -> bytes:
    return (
        f"ObjectType = Image\nNDims = 3\nDimSize = {' '.join(map(str, dims))}\nElementType = {element_type}\n"
        f"ElementSpacing = {' '.join(map(str, SPACING))}\nOffset = {' '.join(map(str, ORIGIN))}\n"
        f"ElementByteOrderMSB = False\nElementDataFile = {data_file}\n"
    ).encode()


def _nrrd_header(sizes, encoding="raw", data_file=None, type_name="short") -> bytes:
    text = (
        f"NRRD0004\ntype: {type_name}\ndimension: 3\nspace: left-posterior-superior\n"
        f"sizes: {' '.join(map(str, sizes))}\n"
        f"space directions: ({SPACING[0]},0,0) (0,{SPACING[1]},0) (0,0,{SPACING[2]})\n"
        f"space origin: ({ORIGIN[0]},{ORIGIN[1]},{ORIGIN[2]})\nendian: little\nencoding: {encoding}\n"
    )
    return (text + (f"data file: {data_file}\n" if data_file else "\n")).encode()


def _nifti(path: Path):
    import nibabel as nib

    # LPS spacing/origin → RAS affine (flip x and y), so the Volume comes back with SPACING/ORIGIN.
    affine = np.diag([-SPACING[0], -SPACING[1], SPACING[2], 1.0])
    affine[:3, 3] = (-ORIGIN[0], -ORIGIN[1], ORIGIN[2])
    img = nib.Nifti1Image(DATA.transpose(2, 1, 0), affine)
    img.header.set_qform(affine, code=1)
    img.header.set_sform(affine, code=1)
    nib.save(img, path)


def make(fmt: str, tmp: Path) -> Sample:
    dims = DATA.shape[::-1]
    if fmt == "mha":
        header = _mha_header(dims)
        (tmp / "v.mha").write_bytes(header + DATA.tobytes())
        return Sample(tmp / "v.mha", len(header), {})
    if fmt == "mhd":
        header = _mha_header(dims, data_file="v.raw")
        (tmp / "v.mhd").write_bytes(header)
        (tmp / "v.raw").write_bytes(DATA.tobytes())
        return Sample(tmp / "v.mhd", len(header), {}, data_file=tmp / "v.raw")
    if fmt in ("nrrd", "nrrd-gzip"):
        encoding = "gzip" if fmt == "nrrd-gzip" else "raw"
        header = _nrrd_header(dims, encoding)
        body = gzip.compress(DATA.tobytes()) if encoding == "gzip" else DATA.tobytes()
        (tmp / "v.nrrd").write_bytes(header + body)
        return Sample(tmp / "v.nrrd", len(header), {})
    if fmt == "nhdr":
        header = _nrrd_header(dims, data_file="v.raw")
        (tmp / "v.nhdr").write_bytes(header)
        (tmp / "v.raw").write_bytes(DATA.tobytes())
        return Sample(tmp / "v.nhdr", len(header), {}, data_file=tmp / "v.raw")
    if fmt in ("nii", "nii.gz"):
        _nifti(tmp / f"v.{fmt}")
        return Sample(tmp / f"v.{fmt}", 352 if fmt == "nii" else 0, {}, binary_header=True)
    if fmt == "npy":
        np.save(tmp / "v.npy", DATA)
        with open(tmp / "v.npy", "rb") as fh:
            np.lib.format.read_magic(fh)
            np.lib.format.read_array_header_1_0(fh)
            header_len = fh.tell()
        return Sample(tmp / "v.npy", header_len, {"spacing": SPACING, "origin": ORIGIN}, geometry=False)
    if fmt == "npz":
        np.savez_compressed(tmp / "v.npz", volume=DATA)
        return Sample(tmp / "v.npz", 0, {"spacing": SPACING, "origin": ORIGIN}, geometry=False)
    if fmt in ("raw", "raw.gz"):
        blob = DATA.tobytes()
        (tmp / f"v.{fmt}").write_bytes(gzip.compress(blob) if fmt == "raw.gz" else blob)
        kwargs = {"shape": DATA.shape, "dtype": "<i2", "spacing": SPACING, "origin": ORIGIN}
        return Sample(tmp / f"v.{fmt}", 0, kwargs, geometry=False)
    if fmt == "vti":
        import pyvista as pv

        grid = pv.ImageData(dimensions=dims, spacing=SPACING, origin=ORIGIN)
        grid.point_data["v"] = DATA.reshape(-1)
        grid.save(tmp / "v.vti")
        blob = (tmp / "v.vti").read_bytes()
        end = blob.find(b"<AppendedData")
        return Sample(tmp / "v.vti", end if end > 0 else len(blob), {})
    if fmt == "dicom":
        write_slice(tmp / "v.dcm", DATA[0], ORIGIN, pixel_spacing=(SPACING[1], SPACING[0]))
        _fix_uids(tmp / "v.dcm", 0, SliceThickness=SPACING[2])  # a single slice's z spacing
        return Sample(tmp / "v.dcm", _dicom_header_len(tmp / "v.dcm"), {}, binary_header=True)
    if fmt == "dicom-series":
        folder = tmp / "series"
        folder.mkdir()
        for k in range(len(DATA)):
            position = (ORIGIN[0], ORIGIN[1], ORIGIN[2] + k * SPACING[2])
            write_slice(folder / f"s{k}.dcm", DATA[k], position, pixel_spacing=(SPACING[1], SPACING[0]))
            _fix_uids(folder / f"s{k}.dcm", k)
        victim = folder / "s1.dcm"
        sample = Sample(folder, _dicom_header_len(victim), {}, binary_header=True)
        sample.data_file = victim  # the slice the mutations damage
        return sample
    raise AssertionError(fmt)


def _fix_uids(path: Path, k: int, **tags) -> None:
    """Same bytes on every run (generated UIDs vary in length), so Hypothesis can replay its draws."""
    import pydicom

    ds = pydicom.dcmread(path)
    ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID = f"1.2.3.4.5.6.{k + 1}"
    for name, value in tags.items():
        setattr(ds, name, value)
    ds.save_as(path)


def _pixel_type_values(blob: bytes) -> list[tuple[int, int]]:
    """Byte ranges of the values of BitsStored, HighBit and PixelRepresentation (US, explicit VR LE)."""
    ranges = []
    for element in (b"\x01\x01", b"\x02\x01", b"\x03\x01"):  # (0028,0101), (0028,0102), (0028,0103)
        at = blob.find(b"\x28\x00" + element + b"US")
        if at >= 0:
            ranges.append((at + 8, at + 10))
    return ranges


def _dicom_header_len(path: Path) -> int:
    """Bytes before the PixelData value (so the flips stay in the header)."""
    blob = path.read_bytes()
    tag = blob.rfind(b"\xe0\x7f\x10\x00")  # (7FE0,0010) little endian
    return tag + 12  # tag, VR "OB"/"OW", 2 reserved bytes, 4-byte length


FORMATS = ["mha", "mhd", "nrrd", "nrrd-gzip", "nhdr", "nii", "nii.gz", "npy", "npz", "raw", "raw.gz",
           "vti", "dicom", "dicom-series"]  # fmt: skip


def expected_data(sample: Sample) -> np.ndarray:
    return DATA[:1] if sample.path.suffix == ".dcm" else DATA


# -- the property -------------------------------------------------------------------------------
def check(sample: Sample, victim: Path, *, geometry_may_change: bool = False) -> str:
    """Load ``sample``: exactly the original, or an allowed error naming ``victim``'s file name."""
    try:
        vol = sample.load()
    except GeometryError as exc:
        # A slice moved by a flipped position: the grid check names the series folder.
        assert victim.name in str(exc) or str(sample.path) in str(exc), f"error names neither: {exc!r}"
        return "error"
    except ERRORS as exc:
        assert victim.name in str(exc), f"error does not name {victim.name}: {exc!r}"
        return "error"
    want = expected_data(sample)
    assert vol.data.dtype == want.dtype and vol.shape == want.shape, f"{victim.name}: got {vol!r}"
    np.testing.assert_array_equal(vol.data, want, err_msg=f"{victim.name} loaded other values")
    if sample.geometry and not geometry_may_change:
        np.testing.assert_allclose(vol.spacing, SPACING, rtol=1e-6, err_msg=victim.name)
        np.testing.assert_allclose(vol.origin, ORIGIN, atol=1e-6, err_msg=victim.name)
        np.testing.assert_allclose(vol.direction, np.eye(3), atol=1e-6, err_msg=victim.name)
    return "loaded"


def _victim(sample: Sample) -> Path:
    """The file whose bytes the mutations change: the detached data file for data cuts of .mhd/.nhdr."""
    return sample.data_file if sample.path.is_dir() else sample.path


@pytest.fixture(params=FORMATS)
def fmt(request):
    return request.param


def test_valid_files_load_exactly(tmp_path, fmt):
    sample = make(fmt, tmp_path)
    assert check(sample, _victim(sample)) == "loaded"


def test_truncation_at_fixed_points(tmp_path, fmt):
    sample = make(fmt, tmp_path)
    victim = _victim(sample)
    blob = victim.read_bytes()
    h = sample.header_len
    cuts = sorted(c for c in {0, 1, h // 2, h - 1, h, h + 1, (h + len(blob)) // 2, len(blob) - 1} if 0 <= c < len(blob))
    outcomes = {}
    for cut in cuts:
        victim.write_bytes(blob[:cut])
        outcomes[cut] = check(sample, victim)
    # Only a cut of a detached header's last newline leaves a complete file; other cuts lose bytes that matter.
    assert all(outcomes[c] == "error" for c in cuts if blob[c:].strip()), outcomes


def test_truncated_detached_data_file(tmp_path):
    for fmt in ("mhd", "nhdr"):
        (tmp_path / fmt).mkdir()
        sample = make(fmt, tmp_path / fmt)
        blob = sample.data_file.read_bytes()
        for cut in (0, 1, len(blob) // 2, len(blob) - 1):
            sample.data_file.write_bytes(blob[:cut])
            with pytest.raises(ValueError) as err:
                sample.load()
            assert sample.path.name in str(err.value) or sample.data_file.name in str(err.value)


def test_dropped_detached_data_file(tmp_path):
    for fmt in ("mhd", "nhdr"):
        (tmp_path / fmt).mkdir()
        sample = make(fmt, tmp_path / fmt)
        sample.data_file.unlink()
        with pytest.raises(FileNotFoundError) as err:
            sample.load()
        assert sample.path.name in str(err.value) and "v.raw" in str(err.value)


@pytest.mark.parametrize(
    "fmt, lie",
    [
        ("mha", lambda d: _mha_header((d[0], d[1], d[2] + 1))),
        ("mha", lambda d: _mha_header((d[0], d[1], d[2] - 1))),
        ("mha", lambda d: _mha_header(d, element_type="MET_INT")),
        ("mha", lambda d: _mha_header(d, element_type="MET_UCHAR")),
        ("nrrd", lambda d: _nrrd_header((d[0], d[1], d[2] + 1))),
        ("nrrd", lambda d: _nrrd_header((d[0], d[1], d[2] - 1))),
        ("nrrd", lambda d: _nrrd_header(d, type_name="int")),
        ("nrrd-gzip", lambda d: _nrrd_header((d[0], d[1], d[2] - 1), "gzip")),
    ],
    ids=["mha-z+1", "mha-z-1", "mha-int", "mha-uchar", "nrrd-z+1", "nrrd-z-1", "nrrd-int", "nrrd-gzip-z-1"],
)
def test_text_header_lies_about_sizes(tmp_path, fmt, lie):
    sample = make(fmt, tmp_path)
    blob = sample.path.read_bytes()
    sample.path.write_bytes(lie(DATA.shape[::-1]) + blob[sample.header_len :])
    with pytest.raises(ValueError, match=sample.path.name.replace(".", r"\.")):
        sample.load()


@pytest.mark.parametrize("fmt", ["nii", "nii.gz"])
@pytest.mark.parametrize("dim, delta", [(3, 1), (3, -1), (1, 1), (4, 1)])
def test_nifti_header_lies_about_sizes(tmp_path, fmt, dim, delta):
    import nibabel as nib

    _nifti(tmp_path / "v.nii")
    blob = bytearray((tmp_path / "v.nii").read_bytes())
    offset = 40 + 2 * dim  # dim[] is int16 at byte 40
    value = int.from_bytes(blob[offset : offset + 2], "little") + delta
    blob[offset : offset + 2] = value.to_bytes(2, "little")
    if dim == 4:
        blob[40:42] = (4).to_bytes(2, "little")  # dim[0] = 4: a 2-frame series where one frame is stored
    path = tmp_path / f"lie.{fmt}"
    path.write_bytes(gzip.compress(bytes(blob)) if fmt == "nii.gz" else bytes(blob))
    if dim < 4:  # the lie is what nibabel reads from the header
        assert nib.load(path).shape[dim - 1] == DATA.shape[::-1][dim - 1] + delta
    with pytest.raises(ValueError, match=path.name.replace(".", r"\.")):
        load(path)


@pytest.mark.parametrize("delta", [1, -1])
def test_npy_and_raw_sizes_that_lie(tmp_path, delta):
    shape = (DATA.shape[0] + delta, *DATA.shape[1:])
    with open(tmp_path / "lie.npy", "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": "<i2", "fortran_order": False, "shape": shape})
        fh.write(DATA.tobytes())
    with pytest.raises(ValueError, match=r"lie\.npy"):
        load(tmp_path / "lie.npy")
    (tmp_path / "v.raw").write_bytes(DATA.tobytes())
    with pytest.raises(ValueError, match=r"v\.raw"):
        load(tmp_path / "v.raw", shape=shape, dtype="<i2")


@pytest.mark.parametrize("delta", [1, -1])
def test_dicom_rows_that_lie(tmp_path, delta):
    import pydicom

    sample = make("dicom-series", tmp_path)
    for f in sample.path.iterdir():
        ds = pydicom.dcmread(f)
        ds.Rows = ds.Rows + delta
        ds.save_as(f)
    with pytest.raises(ValueError, match=r"Rows .* PixelData"):
        sample.load()


# -- Hypothesis: cut and flip anywhere ----------------------------------------------------------
@pytest.mark.slow
@FUZZ
@given(data=st.data())
def test_truncation_anywhere(tmp_path_factory, fmt, data):
    tmp = tmp_path_factory.mktemp(fmt)
    sample = make(fmt, tmp)
    victim = _victim(sample)
    blob = victim.read_bytes()
    cut = data.draw(st.integers(0, len(blob) - 1), label="cut")
    victim.write_bytes(blob[:cut])
    outcome = check(sample, victim)
    assert outcome == "error" or not blob[cut:].strip()  # only a lost trailing newline may still load


@pytest.mark.slow
@FUZZ
@given(data=st.data())
def test_header_byte_flips(tmp_path_factory, fmt, data):
    tmp = tmp_path_factory.mktemp(fmt)
    sample = make(fmt, tmp)
    victim = _victim(sample)
    blob = bytearray(victim.read_bytes())
    if fmt == "raw":
        pytest.skip("a headerless raw file has no header to flip; any byte of it is valid data")
    compressed = fmt in ("npz", "raw.gz", "nii.gz", "nrrd-gzip")
    end = len(blob) if compressed or sample.header_len == 0 else sample.header_len
    if fmt == "nrrd-gzip":
        end = len(blob)  # the text header and the gzip stream (CRC-checked)
    pos = data.draw(st.integers(0, end - 1), label="pos")
    if sample.binary_header or (compressed and pos >= sample.header_len):
        blob[pos] ^= data.draw(st.integers(1, 255), label="xor")
    else:
        blob[pos] ^= 0x80
    victim.write_bytes(bytes(blob))
    # NIfTI and DICOM headers hold geometry as binary or free-form numbers: a flip there can be
    # a valid different file. NIfTI's scl_slope/scl_inter (bytes 112-120) would change the values.
    if fmt == "nii" and 112 <= pos < 120:
        return
    if fmt == "dicom" and any(lo <= pos < hi for lo, hi in _pixel_type_values(victim.read_bytes())):
        return  # a single slice's BitsStored/PixelRepresentation may be any valid value: a different file
    check(sample, victim, geometry_may_change=sample.binary_header)


@pytest.mark.slow
@FUZZ
@given(data=st.data())
def test_any_header_byte_change_never_changes_the_values(tmp_path_factory, fmt, data):
    """Any new value of any header byte: the geometry may change (a valid other header), the values may not."""
    if fmt in ("raw", "npz", "raw.gz", "nii.gz"):
        pytest.skip("no separate header: the byte-flip test covers the whole (CRC-checked) file")
    tmp = tmp_path_factory.mktemp(fmt)
    sample = make(fmt, tmp)
    victim = _victim(sample)
    blob = bytearray(victim.read_bytes())
    pos = data.draw(st.integers(0, sample.header_len - 1), label="pos")
    blob[pos] = data.draw(st.integers(0, 255).filter(lambda b: b != blob[pos]), label="byte")
    victim.write_bytes(bytes(blob))
    if fmt == "nii" and 112 <= pos < 120:
        return  # scl_slope/scl_inter: a new value rescales the data, by design
    if fmt == "dicom" and any(lo <= pos < hi for lo, hi in _pixel_type_values(bytes(blob))):
        return  # a single slice's BitsStored/PixelRepresentation may be any valid value: a different file
    check(sample, victim, geometry_may_change=True)
