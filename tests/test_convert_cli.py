"""``warpvol convert`` (issue #20 item 2): DICOM and NIfTI to OME-Zarr, values and geometry exactly,
checks before any reading, and the store then read by ``info`` and ``render``."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

from test_cli import assert_one_line_error, run  # noqa: E402

import warpvol as wv  # noqa: E402


def _same(vol, ref):
    assert vol.dtype == ref.dtype and np.array_equal(vol.data, ref.data)
    for name in ("spacing", "origin", "direction"):
        assert np.array_equal(getattr(vol, name), getattr(ref, name)), name


def test_convert_dicom_round_trip(tmp_path, capsys):
    out = tmp_path / "head.ome.zarr"
    code, text, err = run(capsys, "convert", wv.sample_path(), out, "--chunks", "32", "--no-progress")
    assert code == 0, err
    assert "levels     3 (OME-Zarr 0.5)" in text and f"wrote {out.resolve()}" in text
    ms = wv.load(out)
    assert ms.modality == "CT" and all(ms.has_stored_ranges(k) for k in range(len(ms)))
    assert ms.levels[0].shard_shape == (28, 128, 128)  # 4 chunks of 32, clipped to the volume
    _same(ms.to_volume(0), wv.load(wv.sample_path()))
    code, text, _ = run(capsys, "info", out)
    assert code == 0 and "  2: 32 × 32 × 14" in text


def test_convert_nifti_with_oblique_direction(tmp_path, capsys):
    nib = pytest.importorskip("nibabel")
    data = np.random.default_rng(4).integers(-100, 900, (21, 18, 11)).astype(np.int16)  # x, y, z on disk
    c, s = np.cos(0.4), np.sin(0.4)
    affine = np.array([[0.8 * c, -0.7 * s, 0.0, 10.0], [0.8 * s, 0.7 * c, 0.0, -5.0], [0.0, 0.0, 2.5, 30.0],
                       [0.0, 0.0, 0.0, 1.0]])
    src = tmp_path / "oblique.nii.gz"
    nib.save(nib.Nifti1Image(data, affine), src)
    ref = wv.load(src)
    assert not np.allclose(ref.direction, np.eye(3))
    out = tmp_path / "oblique.ome.zarr"
    code, _, err = run(capsys, "convert", src, out, "--ome-version", "0.4", "--levels", "2", "--chunks", "8",
                       "--no-progress")
    assert code == 0, err
    ms = wv.load(out)
    assert len(ms) == 2 and ms.metadata["ome_zarr_version"] == "0.4"
    _same(ms.to_volume(0), ref)


def test_convert_checks_before_reading(tmp_path, capsys):
    code, _, err = run(capsys, "convert", tmp_path / "missing", tmp_path / "x.nii")
    assert_one_line_error(code, err, "must end in .zarr")  # the output, before the missing input
    (tmp_path / "taken.ome.zarr").mkdir()
    (tmp_path / "taken.ome.zarr" / "zarr.json").write_text("{}")
    code, _, err = run(capsys, "convert", wv.sample_path(), tmp_path / "taken.ome.zarr")
    assert_one_line_error(code, err, "exists", "--overwrite")
    code, _, err = run(capsys, "convert", tmp_path / "missing", tmp_path / "y.ome.zarr")
    assert_one_line_error(code, err, "no such file or folder")
    code, _, err = run(capsys, "convert", wv.sample_path(), tmp_path / "z.ome.zarr", "--levels", "0")
    assert_one_line_error(code, err, "--levels", "'0'")
    assert not (tmp_path / "y.ome.zarr").exists() and not (tmp_path / "z.ome.zarr").exists()


def test_render_a_converted_store(tmp_path, capsys):
    out = tmp_path / "head.ome.zarr"
    assert run(capsys, "convert", wv.sample_path(), out, "--levels", "1", "--no-progress")[0] == 0
    png = tmp_path / "head.png"
    code, text, err = run(capsys, "render", out, "-o", png, "--size", "32", "24", "--device", "cpu")
    assert code == 0, err
    assert png.exists() and "MultiscaleVolume(levels=1, dims=(128, 128, 28)" in text  # its level 0, in core


@pytest.mark.parametrize("version", ["0.5", "0.4"])
def test_overwrite_removes_only_a_zarr_store(tmp_path, capsys, version):
    """Issue #29 item 12: ``--overwrite`` deleted the user's own files kept inside the store folder.
    A store is replaced only when every entry in it is a zarr node's metadata or chunk."""
    out = tmp_path / "head.ome.zarr"
    args = ("convert", wv.sample_path(), out, "--levels", "2", "--chunks", "16", "--ome-version", version,
            "--no-progress")
    assert run(capsys, *args)[0] == 0
    mine = {out / "notes.txt": "mine", out / "0" / "seg.nii.gz": "labels", out / "analysis" / "run1.csv": "1,2"}
    for path, text in mine.items():
        path.parent.mkdir(exist_ok=True)
        path.write_text(text)
    code, _, err = run(capsys, *args, "--overwrite")
    assert_one_line_error(code, err, "not part of its zarr store", "notes.txt", "analysis", "seg.nii.gz",
                          "move them out")
    assert all(path.read_text() == text for path, text in mine.items())  # nothing removed
    assert wv.load(out).shape == (28, 128, 128)  # the store itself untouched
    for path in mine:
        path.unlink()
    (out / "analysis").rmdir()
    code, text, err = run(capsys, *args[:3], "--levels", "1", *args[5:], "--overwrite")
    assert code == 0, err
    assert len(wv.load(out)) == 1 and not list(tmp_path.glob("*.partial"))


def test_foreign_entries_reads_every_chunk_key_encoding(tmp_path):
    from warpvol.io.zarr_tree import foreign_entries  # noqa: PLC0415

    zarr = pytest.importorskip("zarr")
    for fmt, enc in ((3, {"name": "default", "separator": "/"}), (3, {"name": "default", "separator": "."}),
                     (3, {"name": "v2", "separator": "."}), (2, None)):
        root = tmp_path / f"s{fmt}{enc and enc['name']}{enc and enc['separator']}.zarr"
        g = zarr.open_group(str(root), mode="w", zarr_format=fmt)
        kw = {} if enc is None else {"chunk_key_encoding": enc}
        g.create_array("a/b", shape=(4, 4), chunks=(2, 2), dtype="u1", **kw)[...] = 1
        assert foreign_entries(root) == [], root
        (root / "a" / "b" / "README").write_text("x")
        assert foreign_entries(root) == [root / "a" / "b" / "README"]
    plain = tmp_path / "plain.zarr"
    plain.mkdir()
    (plain / "notes.txt").write_text("mine")
    assert foreign_entries(plain) is None  # not a store at all
