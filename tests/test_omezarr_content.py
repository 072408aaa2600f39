"""What a store holds is what is drawn (issue #29 items 1, 4, 6): a store edited after conversion
is seen (its stale brick ranges are not trusted), damaged chunks are refused, and pyramid levels
off level 0's place are refused."""

from __future__ import annotations

import os
import re
import warnings

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

import zarr  # noqa: E402
from test_omezarr import _memory_copy  # noqa: E402
from zarr_stores import chunk_files, edit_json, group_attrs_file, multiscales  # noqa: E402

import warpvol as wv  # noqa: E402
from warpvol.streaming import pagetable  # noqa: E402

LAYOUTS = {"0.5-sharded": dict(version="0.5"), "0.5": dict(version="0.5", shards=None), "0.4": dict(version="0.4")}
# Opacity 0 up to 2000: every brick of the converted ball (max 1000) is empty; the edit (2500) is not.
TF = wv.TransferFunction.from_pyvista("gray", clim=(0.0, 3000.0), opacity=[0.0, 0.0, 0.0, 1.0])
SHOW = wv.TransferFunction.from_pyvista("gray", clim=(0.0, 1100.0), opacity="linear")  # the ball itself
KW = dict(width=32, height=32)


def _ball(noise=False):
    z, y, x = np.indices((64, 64, 64))
    data = ((z - 31.5) ** 2 + (y - 31.5) ** 2 + (x - 31.5) ** 2 < 20**2) * 1000
    if noise:
        data = data + np.random.default_rng(1).integers(0, 50, data.shape)
    return wv.Volume(data.astype(np.uint16))


def _edited(tmp_path, layout):
    """The issue's case: a uint16 ball converted with 16³ chunks, then 2500 (above every stored max)
    written into level 0 with zarr-python."""
    store = wv.save_ome_zarr(_ball(), tmp_path / "b.ome.zarr", chunks=16, progress=False, **LAYOUTS[layout])
    arr = zarr.open_array(str(store / "0"), mode="r+")
    arr[34:46, 28:36, 28:36] = 2500
    return store, wv.Volume(np.asarray(arr[...]))


@pytest.mark.parametrize("layout", list(LAYOUTS))
@pytest.mark.parametrize("small_level", [True, False], ids=["ranges-computed", "ranges-unknown"])
def test_an_edit_after_conversion_streams_what_the_store_holds(tmp_path, layout, small_level, monkeypatch):
    store, edited = _edited(tmp_path, layout)
    cam = wv.Camera.orbit(edited)
    want = wv.Renderer(edited, TF, device="cpu", interpolation="exact", **KW).render(cam)
    assert want[..., 3].sum() > 3  # the edit is what this transfer function shows
    if not small_level:  # a level too large to compute ranges for: stale bricks are unknown, never empty
        init = pagetable.PageTable.__init__
        monkeypatch.setattr(pagetable.PageTable, "__init__", lambda self, ms, device: init(self, ms, device, 0))
    ms = wv.open_multiscale(store)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = wv.Renderer(ms, TF, device="cpu", memory_budget="16 MiB", lod_factor=0, **KW)
        got = r.render(cam)
    r.close()
    assert r.coarse_pixels == 0
    assert np.array_equal(got, want)  # (ad0571d: alpha sum 0, the edited bricks skipped as empty)
    assert any(re.search(r"changed or damaged after conversion.*Re-run warpvol convert", str(w.message))
               for w in caught)
    if not small_level:  # nothing was read to recompute ranges: only the bricks the rays wanted
        assert not ms._bricks.computed
    stale = ms.stale_bricks(0)
    if ms.levels[0].shard_shape is None:  # one file per chunk: only the four chunks written are stale
        assert sorted(zip(*np.nonzero(stale))) == [(2, 1, 1), (2, 1, 2), (2, 2, 1), (2, 2, 2)]
    else:
        assert stale.all()  # the one shard file holds every brick
    assert ms.brick_range(0, (2, 1, 1))[1] == 2500  # computed from the data, not the stale record
    assert not ms.stale_bricks(1).any()  # the other levels' files are as converted


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_strict_refuses_an_edited_store(tmp_path, layout):
    store, _ = _edited(tmp_path, layout)
    for ms in (wv.open_multiscale(store, strict=True), wv.open_multiscale(_memory_copy(store), strict=True)):
        with pytest.raises(wv.StoreError, match=r"changed or damaged after conversion.*Re-run warpvol convert") \
                as exc:
            ms.read_brick(0, (0, 0, 0))  # a brick the edit did not touch: the whole store is refused
        assert exc.value.array_path == "0" and exc.value.chunk_key.startswith("0/")


def test_an_unedited_store_has_no_stale_bricks(tmp_path):
    store = wv.save_ome_zarr(_ball(), tmp_path / "b.ome.zarr", chunks=16, shards=None, progress=False)
    for ms in (wv.open_multiscale(store, strict=True), wv.open_multiscale(_memory_copy(store), strict=True)):
        assert not any(ms.stale_bricks(k).any() for k in range(len(ms.levels)))
        assert ms.read_brick(0, (2, 2, 2)).max() == 1000


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_bit_rot_is_refused_not_drawn(tmp_path, layout):
    """64 random bytes in the largest chunk (or shard) file, its size and time kept (as rot keeps
    them): every read of that chunk raises, naming it; the in-core and streamed renders too."""
    vol = _ball(noise=True)
    store = wv.save_ome_zarr(vol, tmp_path / "b.ome.zarr", chunks=16, progress=False, **LAYOUTS[layout])
    path = max(chunk_files(store), key=lambda p: p.stat().st_size)
    st = path.stat()
    blob = bytearray(path.read_bytes())
    blob[len(blob) // 2: len(blob) // 2 + 64] = np.random.default_rng(1).integers(0, 256, 64, np.uint8).tobytes()
    path.write_bytes(bytes(blob))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    name = path.relative_to(store).as_posix()
    with pytest.raises(wv.StoreError, match="cannot be read or decoded") as exc:
        wv.load(store, level=0)
    assert exc.value.chunk_key.startswith(name)
    with pytest.raises(wv.StoreError, match="cannot be read or decoded"):
        wv.render(store, SHOW, device="cpu", **KW)  # in core: level 0 fits
    ms = wv.open_multiscale(store)
    assert not ms.stale_bricks(0).any()  # not an edit: the file's size and time are as recorded
    with pytest.raises(wv.StoreError, match="cannot be read or decoded"):
        wv.Renderer(ms, SHOW, device="cpu", memory_budget="16 MiB", lod_factor=0, **KW).render(wv.Camera.orbit(ms))
    with pytest.raises(wv.StoreError, match="cannot be read or decoded"):
        wv.open_multiscale(_memory_copy(store)).to_volume(0)  # through zarr-python too


def test_a_05_store_carries_the_crc32c_codec(tmp_path):
    store = wv.save_ome_zarr(_ball(), tmp_path / "b.ome.zarr", chunks=16, progress=False)
    meta = (store / "0" / "zarr.json").read_text()
    inner = meta.split('"index_codecs"')[0]  # the chunks' own codecs, before the shard index's
    assert '"crc32c"' in inner


@pytest.mark.parametrize("layout", ["0.5-sharded", "0.4"])
@pytest.mark.parametrize("shift", [40.0, 2.0], ids=["40mm", "one-level-1-voxel"])
def test_a_level_off_level_0s_place_is_refused(tmp_path, layout, shift):
    store = wv.save_ome_zarr(_ball(), tmp_path / "b.ome.zarr", chunks=16, progress=False, **LAYOUTS[layout])
    attrs, v3 = group_attrs_file(store)

    def move(doc):
        t = multiscales(doc, v3)["datasets"][1]["coordinateTransformations"][1]
        t["translation"][2] += shift
    edit_json(attrs, move)
    with pytest.raises(wv.StoreError, match=r"level 1 \(array '1'\): on axis x, its first voxel's lower face") \
            as exc:
        wv.open_multiscale(store)
    assert exc.value.array_path == "1" and "more than half a level-1 voxel" in str(exc.value)


def test_pyramids_as_writers_place_them_open(tmp_path):
    """A mean pyramid (the lower face kept), decimation (translation kept: half a voxel's shift)."""
    for pyramid in ("mean", "decimate"):
        store = wv.save_ome_zarr(_ball(), tmp_path / f"{pyramid}.ome.zarr", chunks=8, pyramid=pyramid,
                                 progress=False)
        assert len(wv.open_multiscale(store).levels) == 4
