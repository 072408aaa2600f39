"""Bad OME-Zarr stores (issue #20 item 7): each gets a StoreError naming the store, the array
path and (for a chunk) its key; "never written" (the fill value, by design) is told from "lost"
by the brick list that save_ome_zarr stores, and ``strict`` chooses what a missing chunk means."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

import zarr  # noqa: E402
from test_omezarr import _memory_copy  # noqa: E402
from zarr_stores import chunk_files, edit_json, foreign_store, group_attrs_file, multiscales  # noqa: E402

import warpvol as wv  # noqa: E402


def _volume():
    data = np.random.default_rng(3).integers(1, 1000, (16, 16, 32)).astype(np.uint16)
    data[:8, :8, :16] = 0  # chunk (0, 0, 0) is never written
    return wv.Volume(data, spacing=(0.5, 0.5, 1.0))


@pytest.fixture(params=["0.5-sharded", "0.5", "0.4"])
def store(request, tmp_path):
    kw = {"0.5-sharded": dict(version="0.5", shards=(16, 16, 32)), "0.5": dict(version="0.5", shards=None),
          "0.4": dict(version="0.4")}[request.param]
    return wv.save_ome_zarr(_volume(), tmp_path / "s.ome.zarr", chunks=(8, 8, 16), progress=False, **kw)


def _chunk(store, index=(1, 1, 1)):
    """The file holding chunk ``index`` of level 0 (its shard's file when sharded)."""
    ms = wv.open_multiscale(store)
    lev = ms.levels[0]
    if lev.shard_shape is not None:
        index = tuple(i * c // s for i, c, s in zip(index, lev.chunk_shape, lev.shard_shape))
    key = ("c/" if ms.metadata["zarr_format"] == 3 else "") + "/".join(map(str, index))  # 0.4: "/" separator
    return store / "0" / key


def _expect(exc, key_part):
    assert exc.value.array_path == "0"
    assert "level 0 (array '0')" in str(exc.value) and "s.ome.zarr" in str(exc.value)
    assert exc.value.chunk_key is not None and key_part in exc.value.chunk_key, exc.value.chunk_key


def test_lost_chunk_is_an_error_never_written_is_not(store):
    path = _chunk(store)
    path.unlink()
    ms = wv.open_multiscale(store)
    assert np.array_equal(ms.read_brick(0, (0, 0, 0)), np.zeros((8, 8, 16), np.uint16))  # never written: fine
    with pytest.raises(wv.StoreError, match="lost") as exc:
        ms.read_brick(0, (1, 1, 1))
    _expect(exc, path.relative_to(store / "0").as_posix())
    with pytest.raises(wv.StoreError, match="lost"):
        ms.to_volume(0)
    # strict=False: Zarr's own reading, the fill value
    assert not wv.open_multiscale(store, strict=False).read_brick(0, (1, 1, 1)).any()


def test_lost_chunk_through_zarr_python(store):
    _chunk(store).unlink()
    ms = wv.open_multiscale(_memory_copy(store))
    with pytest.raises(wv.StoreError, match="lost") as exc:
        ms.read_brick(0, (1, 1, 1), apron=1)
    assert exc.value.array_path == "0" and exc.value.chunk_key


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_damaged_chunk_names_its_key(store, damage):
    path = _chunk(store)
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 2] if damage == "truncated" else b"not a chunk" * 7)
    for ms in (wv.open_multiscale(store), wv.open_multiscale(_memory_copy(store)),
               wv.open_multiscale(store, strict=False)):
        with pytest.raises(wv.StoreError, match="cannot be read or decoded") as exc:
            ms.read_brick(0, (1, 1, 1))
        assert exc.value.array_path == "0" and exc.value.chunk_key
        if ms.levels[0].shard_shape is None:  # (one shard holds the whole level otherwise)
            assert ms.read_brick(0, (0, 1, 0)).shape == (8, 8, 16)  # the other chunks still read


def test_listed_chunk_absent_from_its_shard(tmp_path):
    """A chunk the list says holds data, inside a shard whose index has no such chunk: both readers see it."""
    path = wv.save_ome_zarr(_volume(), tmp_path / "s.ome.zarr", chunks=(8, 8, 16), shards=(16, 16, 32),
                            progress=False)
    written = zarr.open_array(str(path / "warpvol/levels/0/written"), mode="r+")
    flags = written[...]
    flags[0, 0, 0] = True  # claims the empty corner was written
    written[...] = flags
    with pytest.raises(wv.StoreError, match="lost") as exc:
        wv.open_multiscale(path).read_brick(0, (0, 0, 0))
    assert "inner chunk (0, 0, 0)" in exc.value.chunk_key
    with pytest.raises(wv.StoreError, match="reads back as the fill value") as exc:
        wv.open_multiscale(_memory_copy(path)).read_brick(0, (0, 0, 0))
    assert exc.value.chunk_key == "0/c/0/0/0 (inner chunk (0, 0, 0) of the shard)"


def test_strict_without_a_brick_list(tmp_path):
    data = np.arange(8 * 16 * 16, dtype=np.uint16).reshape(8, 16, 16)
    data[:4, :8, :8] = 0
    path = foreign_store(tmp_path / "f.zarr", data, chunks=(4, 8, 8))
    assert not (path / "s0/c/0/0/0").exists()  # zarr did not store the empty chunk
    assert not wv.open_multiscale(path).read_brick(0, (0, 0, 0)).any()  # default: Zarr's fill value
    with pytest.raises(wv.StoreError, match=r"chunk s0/c/0/0/0 missing: with strict=True every chunk") as exc:
        wv.open_multiscale(path, strict=True).read_brick(0, (0, 0, 0))  # strict: every chunk must be there
    assert exc.value.array_path == "s0"
    with pytest.raises(wv.StoreError, match=r"chunk s0/c/0/0/0 missing"):
        wv.open_multiscale(_memory_copy(path), strict=True).read_brick(0, (0, 0, 0))


def test_strict_checks_values_against_the_list(store):
    changed = wv.open_multiscale(store).read_brick(0, (1, 1, 1)) + 1
    ms = wv.open_multiscale(store)
    arr = zarr.open_array(str(store / "0"), mode="r+")
    arr[8:16, 8:16, 16:32] = changed  # a valid chunk, but not what was converted
    assert np.array_equal(wv.open_multiscale(store).read_brick(0, (1, 1, 1)), changed)  # default: not checked
    with pytest.raises(wv.StoreError, match="changed or damaged after conversion"):
        wv.open_multiscale(store, strict=True).read_brick(0, (1, 1, 1))
    assert ms.strict is None


def test_inconsistent_level_shape(store):
    meta = store / "1" / ("zarr.json" if (store / "1" / "zarr.json").exists() else ".zarray")
    edit_json(meta, lambda d: d.update(shape=[16, 8, 18]))
    with pytest.raises(wv.StoreError, match=r"level 1 \(array '1'\): on axis x, shape 18") as exc:
        wv.open_multiscale(store)
    assert exc.value.array_path == "1"


def test_inconsistent_level_scale(store):
    attrs, v3 = group_attrs_file(store)

    def shrink(doc):
        multiscales(doc, v3)["datasets"][1]["coordinateTransformations"][0]["scale"] = [1.0, 0.5, 0.5]
    edit_json(attrs, shrink)
    with pytest.raises(wv.StoreError, match=r"level 1 \(array '1'\): on axis y, shape \d+ at scale 0.5 spans"):
        wv.open_multiscale(store)


def test_level_with_other_dtype(tmp_path):
    path = foreign_store(tmp_path / "f.zarr", np.ones((8, 8, 8), np.uint8), levels=2, chunks=(4, 4, 4))
    edit_json(path / "s1" / "zarr.json", lambda d: d.update(data_type="uint16"))
    with pytest.raises(wv.StoreError, match="level 1 .* dtype uint16, level 0 has uint8"):
        wv.open_multiscale(path)


@pytest.mark.parametrize("lead,name", [((("t", 2),), r"'t' \(time\) has length 2"),
                                       ((("c", 3),), r"'c' \(channel\) has length 3")])
def test_time_and_channel_axes(tmp_path, lead, name):
    path = foreign_store(tmp_path / "f.zarr", np.ones((4, 8, 8), np.uint8), lead=lead)
    with pytest.raises(wv.StoreError, match=name) as exc:
        wv.open_multiscale(path)
    assert exc.value.array_path == "s0" and "not supported yet" in str(exc.value)


def test_not_an_image(tmp_path):
    g = zarr.open_group(str(tmp_path / "plain.zarr"), mode="w")
    g.create_array("0", shape=(4, 4, 4), dtype="uint8")
    with pytest.raises(wv.StoreError, match="not an OME-Zarr image: no 'ome' attribute"):
        wv.open_multiscale(tmp_path / "plain.zarr")
    with pytest.raises(wv.StoreError, match="a zarr array, not an OME-Zarr image group"):
        wv.open_multiscale(tmp_path / "plain.zarr" / "0")
    (tmp_path / "empty.zarr").mkdir()
    with pytest.raises(wv.StoreError, match="not a zarr group"):
        wv.load(tmp_path / "empty.zarr")
    with pytest.raises(FileNotFoundError):
        wv.open_multiscale(tmp_path / "none.zarr")


def test_unsupported_version_and_broken_metadata(tmp_path):
    path = foreign_store(tmp_path / "f.zarr", np.ones((4, 8, 8), np.uint8), version="0.4")
    edit_json(path / ".zattrs", lambda d: d["multiscales"][0].update(version="0.3"))
    with pytest.raises(wv.StoreError, match="version 0.3 on zarr v2 is not supported"):
        wv.open_multiscale(path)
    path = foreign_store(tmp_path / "g.zarr", np.ones((4, 8, 8), np.uint8))
    edit_json(path / "zarr.json", lambda d: d["attributes"]["ome"]["multiscales"][0]["datasets"][0].update(path="x"))
    with pytest.raises(wv.StoreError, match="invalid OME-Zarr 0.5"):
        wv.open_multiscale(path)


def test_bad_warpvol_attribute(store):
    attrs, v3 = group_attrs_file(store)

    def damage(doc):
        (doc["attributes"] if v3 else doc)["warpvol"]["direction"] = [[1, 0, 0], [0, 1, 0], [0, 0, 0]]
    edit_json(attrs, damage)
    with pytest.raises(wv.StoreError, match="'direction' must be an invertible 3x3 matrix"):
        wv.open_multiscale(store)


def test_brick_list_of_the_wrong_shape(tmp_path):
    path = wv.save_ome_zarr(_volume(), tmp_path / "s.ome.zarr", chunks=(8, 8, 16), progress=False)
    g = zarr.open_group(str(path / "warpvol/levels/0"), mode="r+")
    g.create_array("written", shape=(1, 1), dtype=bool, overwrite=True)
    with pytest.raises(wv.StoreError, match=r"brick written array 'warpvol/levels/0/written' has shape \(1, 1\)"):
        wv.open_multiscale(path).read_brick(0, (0, 0, 0))


def test_core_imports_without_zarr(tmp_path):
    """warpvol imports with zarr absent, and OME-Zarr then says how to install it."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['zarr'] = None\n"
            "import warpvol as wv\n"
            "try:\n    wv.open_multiscale('x.ome.zarr')\n"
            "except ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "pip install 'warpvol[zarr]'" in out.stdout
