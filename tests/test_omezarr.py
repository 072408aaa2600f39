"""OME-Zarr reading and writing (issue #20 items 1 and 2): exact round trips of values and
geometry, the pyramid against an independent reference, bricks and their min/max, laziness, the
two chunk readers, arrays, and what in-core rendering does with a MultiscaleVolume."""

from __future__ import annotations

import shutil
from itertools import product

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

import zarr  # noqa: E402
from conftest import DATA, requires_data  # noqa: E402
from zarr_stores import chunk_files, foreign_store, rotated_volume  # noqa: E402

import warpvol as wv  # noqa: E402
from warpvol import limits  # noqa: E402

LAYOUTS = {  # name -> save_ome_zarr keywords
    "0.5-sharded": dict(version="0.5", chunks=(8, 8, 16), shards=(16, 16, 32)),
    "0.5": dict(version="0.5", chunks=(8, 8, 16), shards=None),
    "0.4": dict(version="0.4", chunks=(8, 8, 16)),
}


@pytest.fixture(scope="module")
def sample():
    return wv.load(wv.sample_path())


@pytest.fixture(scope="module")
def rotated():
    return rotated_volume()


def _write(vol, tmp_path, layout, **kw):
    return wv.save_ome_zarr(vol, tmp_path / f"v{layout}.ome.zarr", progress=False, **{**LAYOUTS[layout], **kw})


def _memory_copy(path):
    """The store copied into a zarr MemoryStore: read through zarr-python instead of tensorstore."""
    store = zarr.storage.MemoryStore()
    for f in path.rglob("*"):
        if f.is_file():
            zarr.core.sync.sync(store.set(f.relative_to(path).as_posix(),
                                          zarr.core.buffer.default_buffer_prototype().buffer.from_bytes(f.read_bytes())))
    return store


@pytest.fixture(params=["tensorstore", "zarr-python"])
def reader(request):
    """Open a written store through either chunk reader."""
    def open_(path, **kw):
        if request.param == "tensorstore":
            ms = wv.open_multiscale(path, **kw)
            assert type(ms._reader).__name__ == "TensorstoreReader"
        else:
            ms = wv.open_multiscale(_memory_copy(path), **kw)
            assert type(ms._reader).__name__ == "ZarrReader"
        return ms
    return open_


@pytest.mark.parametrize("layout", LAYOUTS)
def test_sample_round_trip_exact(sample, tmp_path, layout, reader):
    ms = reader(_write(sample, tmp_path, layout))
    assert ms.metadata["ome_zarr_version"] == LAYOUTS[layout]["version"]
    vol = ms.to_volume(0)
    assert vol.data.dtype == sample.data.dtype and np.array_equal(vol.data, sample.data)
    for name in ("spacing", "origin", "direction"):
        assert np.array_equal(getattr(vol, name), getattr(sample, name)), name
    assert vol.modality == "CT" and ms.modality == "CT"
    assert vol.metadata["SeriesInstanceUID"] == sample.metadata["SeriesInstanceUID"]
    assert ms.dims == sample.dims and np.array_equal(ms.center, sample.center) and ms.length == sample.length
    assert ms.levels[0].shard_shape == (None if LAYOUTS[layout].get("shards") is None else (16, 16, 32))


def test_rotated_float_round_trip_and_level_geometry(rotated, tmp_path):
    path = _write(rotated, tmp_path, "0.5-sharded")
    ms = wv.load(path)
    back = ms.to_volume(0)
    assert np.array_equal(back.data, rotated.data)
    assert np.array_equal(back.direction, rotated.direction) and np.array_equal(back.origin, rotated.origin)
    assert back.metadata["SeriesDescription"] == "test" and back.metadata["n"] == 3 and "skip" not in back.metadata
    # A mean level's voxel lies at the centre of the level-0 voxels it averages (in world space,
    # through the direction): checked with level 0's own index_to_world, not the reader's formula.
    prev = ms.levels[0]
    for lev in ms.levels[1:]:
        f = np.round(np.asarray(lev.spacing) / np.asarray(prev.spacing)).astype(int)  # x, y, z
        for ijk in [(0, 0, 0), (1, 2, 0), tuple(np.asarray(lev.dims) // 2)]:
            fine = [np.asarray(ijk) * f + d for d in product(*(range(k) for k in f))]
            want = np.mean([(prev.index_to_world @ np.append(p, 1.0))[:3] for p in fine], axis=0)
            got = (lev.index_to_world @ np.append(ijk, 1.0))[:3]
            assert np.allclose(got, want, atol=1e-9), (lev.index, ijk)
        prev = lev


def _reference_mean(data, factors):
    """2× mean with edge repetition for odd sizes, written as explicit loops over output voxels."""
    out_shape = tuple(-(-n // f) for n, f in zip(data.shape, factors))
    out = np.empty(out_shape)
    for idx in product(*(range(n) for n in out_shape)):
        cells = [tuple(min(i * f + d, n - 1) for i, f, d, n in zip(idx, factors, ds, data.shape))
                 for ds in product(*(range(f) for f in factors))]
        out[idx] = np.mean([float(data[c]) for c in cells])
    return out


@pytest.mark.parametrize("dtype", [np.int16, np.uint8, np.float32])
def test_pyramid_is_the_2x_mean(tmp_path, dtype):
    vol = rotated_volume(shape=(9, 12, 15), dtype=dtype)
    ms = wv.load(wv.save_ome_zarr(vol, tmp_path / "p.ome.zarr", chunks=4, progress=False))
    assert ms.metadata["pyramid"] == "mean"
    data = vol.data
    for lev in ms.levels[1:]:
        got = ms.to_volume(lev.index).data
        factors = tuple(int(round(a / b)) for a, b in zip(lev.scale, ms.levels[lev.index - 1].scale))
        want = _reference_mean(data, factors)
        if np.dtype(dtype).kind in "iu":
            assert np.array_equal(got, np.rint(want).astype(dtype))
        else:
            assert np.allclose(got, want, rtol=1e-6)
        assert got.shape == tuple(-(-n // f) for n, f in zip(data.shape, factors))
        data = got


def test_pyramid_decimate_and_anisotropy(sample, tmp_path):
    ms = wv.load(wv.save_ome_zarr(sample, tmp_path / "d.ome.zarr", pyramid="decimate", chunks=32, progress=False))
    # z (5 mm) is not halved while x and y (1.8 mm) are finer than half of it
    assert [lev.shape for lev in ms.levels] == [(28, 128, 128), (28, 64, 64), (14, 32, 32)]
    assert np.array_equal(ms.to_volume(1).data, sample.data[:, ::2, ::2])
    assert np.array_equal(ms.levels[1].translation, ms.levels[0].translation)  # decimation keeps voxel 0
    assert wv.save_ome_zarr(sample, tmp_path / "one.ome.zarr", levels=1, progress=False).exists()
    assert len(wv.load(tmp_path / "one.ome.zarr")) == 1


def test_bricks_apron_and_ranges(rotated, tmp_path, reader):
    ms = reader(_write(rotated, tmp_path, "0.5-sharded"))
    data = rotated.data
    lev = ms.levels[0]
    assert lev.chunk_shape == (8, 8, 16) and lev.grid_shape == (2, 3, 3)
    padded = np.pad(data, [(2, 2 + c) for c in lev.chunk_shape], mode="edge")  # partial bricks at the end too
    written = ms.brick_written(0)
    for b in product(*(range(g) for g in lev.grid_shape)):
        (z0, y0, x0), (z1, y1, x1) = lev.brick_bounds(b)
        assert np.array_equal(ms.read_brick(0, b), data[z0:z1, y0:y1, x0:x1])
        (a0, b0, c0), (a1, b1, c1) = lev.brick_bounds(b, apron=1)
        assert np.array_equal(ms.read_brick(0, b, apron=1), data[a0:a1, b0:b1, c0:c1])
        full = ms.read_brick(0, b, apron=2, pad=True)
        assert full.shape == (12, 12, 20)
        s = [i * c for i, c in zip(b, lev.chunk_shape)]
        assert np.array_equal(full, padded[s[0]:s[0] + 12, s[1]:s[1] + 12, s[2]:s[2] + 20])
        brick = data[z0:z1, y0:y1, x0:x1]
        assert ms.brick_range(0, b) == (float(brick.min()), float(brick.max()))
        assert written[b] == bool(np.any(brick != 0))
    assert not written[0, 0, 0]  # the empty corner was never written ...
    assert ms.has_stored_ranges(0) and ms.value_range == rotated.value_range


def test_never_written_chunk_is_absent_and_reads_as_fill(tmp_path):
    data = np.zeros((16, 16, 16), np.uint16)
    data[8:, 8:, 8:] = 7
    path = wv.save_ome_zarr(wv.Volume(data), tmp_path / "z.ome.zarr", chunks=8, shards=None, levels=1,
                            progress=False)
    assert [p.relative_to(path / "0").as_posix() for p in chunk_files(path)] == ["c/1/1/1"]
    ms = wv.open_multiscale(path, strict=True)
    assert np.array_equal(ms.to_volume(0).data, data)
    assert ms.brick_written(0).sum() == 1 and ms.brick_range(0, (0, 0, 0)) == (0.0, 0.0)


def test_nothing_is_read_until_asked(rotated, tmp_path):
    path = _write(rotated, tmp_path, "0.5-sharded")
    for f in chunk_files(path, "0") + chunk_files(path, "1"):
        f.unlink()
    shutil.rmtree(path / "warpvol")  # the brick arrays too
    ms = wv.open_multiscale(path)  # metadata only: all still there
    assert ms.describe().startswith("levels") and ms.levels[1].shape == (13, 11, 19)
    with pytest.raises(wv.StoreError):
        ms.read_brick(0, (1, 1, 1))  # now the missing brick list is asked for, and missing


def test_foreign_5d_micrometre_store(tmp_path):
    data = np.arange(6 * 10 * 12, dtype=np.uint16).reshape(6, 10, 12)
    path = foreign_store(tmp_path / "f.zarr", data, lead=(("t", 1), ("c", 1)), unit="micrometer",
                         scale=(2.0, 0.5, 0.25), translation=(1.0, 0.0, -4.0), global_scale=(1, 1, 2, 2, 2))
    ms = wv.open_multiscale(path)
    lev = ms.levels[0]
    assert lev.shape == (6, 10, 12) and lev.chunk_shape == (4, 8, 8)
    assert np.allclose(lev.spacing, [0.25 * 2e-3, 0.5 * 2e-3, 2.0 * 2e-3])  # x, y, z in mm
    assert np.allclose(lev.origin, [-8e-3, 0.0, 2e-3])
    assert np.array_equal(ms.read_brick(0, (1, 1, 1)), data[4:, 8:, 8:])
    assert not ms.has_stored_ranges(0) and ms.brick_written(0) is None
    assert ms.brick_range(0, (0, 0, 0)) == (0.0, float(data[:4, :8, :8].max()))  # computed on demand
    assert ms.brick_ranges(0).shape == (2, 2, 2, 2)
    assert np.array_equal(ms.to_volume(0).data, data)


@pytest.mark.parametrize("version", ["0.4", "0.5"])
def test_foreign_pyramid_without_units(tmp_path, version):
    data = np.random.default_rng(1).integers(0, 100, (8, 16, 16)).astype(np.uint8)
    ms = wv.open_multiscale(foreign_store(tmp_path / "g.zarr", data, unit=None, version=version, levels=2))
    assert [lev.path for lev in ms.levels] == ["s0", "s1"]
    assert np.array_equal(ms.to_volume(1).data, data[::2, ::2, ::2])
    assert "no unit" in ms.metadata["notes"][0]


def test_wrapped_arrays(tmp_path):
    data = np.random.default_rng(2).normal(size=(10, 12, 14)).astype(np.float32)
    z = zarr.create_array(str(tmp_path / "a.zarr"), shape=data.shape, chunks=(4, 4, 8), dtype=data.dtype)
    z[...] = data
    ms = wv.open_multiscale(z, spacing=(0.5, 0.5, 1.0))
    assert len(ms) == 1 and ms.levels[0].chunk_shape == (4, 4, 8)
    assert np.array_equal(ms.read_brick(0, (2, 1, 1)), data[8:, 4:8, 8:])
    assert np.array_equal(ms.to_volume(0).spacing, [0.5, 0.5, 1.0])
    with pytest.raises(ValueError, match="carries its own geometry"):
        wv.open_multiscale(tmp_path / "a.zarr", spacing=(1, 1, 1))
    da = pytest.importorskip("dask.array")
    ms = wv.open_multiscale(da.from_array(data, chunks=(5, 6, 7)))
    assert np.array_equal(ms.read_brick(0, (1, 1, 1), apron=1), data[4:, 5:, 6:])
    with pytest.raises(ValueError, match="irregular"):
        wv.open_multiscale(da.from_array(data, chunks=((3, 7), 6, 7)))


def test_load_and_as_volume(sample, tmp_path, monkeypatch):
    path = _write(sample, tmp_path, "0.5-sharded")
    assert isinstance(wv.load(path), wv.MultiscaleVolume)
    lev1 = wv.load(path, level=1)
    assert isinstance(lev1, wv.Volume) and lev1.metadata["level"] == 1 and lev1.shape == (28, 64, 64)
    assert np.array_equal(wv.as_volume(path).data, sample.data)
    assert np.array_equal(wv.as_volume(str(path), level=2).data, wv.load(path).to_volume(2).data)
    with pytest.raises(ValueError, match="apply to OME-Zarr"):
        wv.load(wv.sample_path(), level=1)
    with pytest.raises(ValueError, match="carry their own geometry"):
        wv.load(path, spacing=(1, 1, 1))
    # more than half the memory available: refused with the levels that fit, not read
    monkeypatch.setattr(limits, "_available_memory", lambda: 3 * sample.data.nbytes // 2)
    with pytest.raises(MemoryError, match=r"level 0 of .* more than half the memory available; levels .* level 1 "
                                          r"fits \(to_volume\(1\)"):
        wv.as_volume(wv.load(path), "Renderer")
    z = zarr.create_array(str(tmp_path / "big.zarr"), shape=sample.shape, chunks=(8, 64, 64), dtype=np.int16)
    with pytest.raises(MemoryError, match="open_multiscale"):
        wv.as_volume(z)
    with pytest.raises(MemoryError, match="Volume: the zarr array"):
        wv.Volume(z)
    da = pytest.importorskip("dask.array")
    with pytest.raises(MemoryError, match="the dask array"):
        wv.render(da.zeros(sample.shape, dtype=np.int16, chunks=64))
    monkeypatch.undo()
    assert np.array_equal(wv.as_volume(z).data, np.zeros(sample.shape, np.int16))  # fits: computed whole


def test_render_from_store_equals_in_core(sample, tmp_path):
    path = _write(sample, tmp_path, "0.4")
    cam = wv.Camera.orbit(sample, azimuth=30)
    want = wv.render(sample, "ct-bone", cam, width=48, height=40, device="cpu")
    got = wv.render(wv.load(path), "ct-bone", cam, width=48, height=40, device="cpu")
    assert np.array_equal(got, want) and wv.Camera.orbit(wv.load(path), azimuth=30) == cam


def test_save_refuses_bad_arguments(sample, tmp_path):
    with pytest.raises(ValueError, match="end in .zarr"):
        wv.save_ome_zarr(sample, tmp_path / "x.nii")
    with pytest.raises(ValueError, match="zarr v2"):
        wv.save_ome_zarr(sample, tmp_path / "x.zarr", version="0.4", shards=64)
    with pytest.raises(ValueError, match="multiple of chunks"):
        wv.save_ome_zarr(sample, tmp_path / "x.zarr", chunks=32, shards=48)
    with pytest.raises(ValueError, match="version"):
        wv.save_ome_zarr(sample, tmp_path / "x.zarr", version="0.6")
    with pytest.raises(ValueError, match="at most 8 levels"):
        wv.save_ome_zarr(sample, tmp_path / "x.zarr", levels=9, chunks=32)
    (tmp_path / "keep.zarr").mkdir()
    (tmp_path / "keep.zarr" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not a zarr store"):
        wv.save_ome_zarr(sample, tmp_path / "keep.zarr", overwrite=True)
    assert (tmp_path / "keep.zarr" / "notes.txt").read_text() == "mine"
    path = wv.save_ome_zarr(sample, tmp_path / "s.ome.zarr", levels=1, progress=False)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        wv.save_ome_zarr(sample, path)
    wv.save_ome_zarr(sample.with_data(sample.data[:, :64]), path, levels=1, overwrite=True, progress=False)
    assert wv.load(path).shape == (28, 64, 128)
    assert not list(tmp_path.glob("*.partial"))


def test_progress_callback(sample, tmp_path):
    calls = []
    wv.save_ome_zarr(sample, tmp_path / "p.ome.zarr", chunks=32, progress=lambda *a: calls.append(a))
    assert calls[-1][0] == calls[-1][1] == len(calls) and calls[0][2] == "level 0"


@pytest.mark.slow
@requires_data(DATA / "dicom" / "ct_head_phantom_512px")
@pytest.mark.parametrize("layout", ["0.5-sharded", "0.4"])
def test_phantom_512_round_trip_exact(tmp_path, layout):
    vol = wv.load(DATA / "dicom" / "ct_head_phantom_512px", progress=False)
    kw = {**LAYOUTS[layout], "chunks": 64}
    if kw.get("shards"):
        kw["shards"] = 256
    ms = wv.load(wv.save_ome_zarr(vol, tmp_path / "p.ome.zarr", progress=False, **kw))
    back = ms.to_volume(0)
    assert np.array_equal(back.data, vol.data)
    for name in ("spacing", "origin", "direction"):
        assert np.array_equal(getattr(back, name), getattr(vol, name)), name
    assert ms.value_range == vol.value_range  # from the stored brick ranges, no voxel read
