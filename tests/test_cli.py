"""The command line through its entry point ``warpvol.cli.main([...])``."""

from __future__ import annotations

import numpy as np
import pytest
from test_io import write_slice

import warpvol
from warpvol import cli


def run(capsys, *argv):
    code = cli.main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *fragments):
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warpvol: error: "), err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


def test_version(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.strip() == f"warpvol {warpvol.__version__}"


def test_usage_errors_are_one_line(capsys):
    code, _, err = run(capsys, "info")
    assert_one_line_error(code, err, "path")
    code, _, err = run(capsys, "render", "--resample", "soon")
    assert_one_line_error(code, err, "--resample", "'soon'")


def test_info_npy_with_spacing_and_raw_with_shape(tmp_path, capsys):
    arr = np.arange(2 * 3 * 4, dtype=np.int16).reshape(2, 3, 4)
    np.save(tmp_path / "a.npy", arr)
    code, out, _ = run(capsys, "info", tmp_path / "a.npy", "--spacing", 0.5, 0.75, 2)
    assert code == 0 and "4 × 3 × 2" in out and "0.5 × 0.75 × 2 mm" in out
    arr.tofile(tmp_path / "a.raw")
    code, _, err = run(capsys, "info", tmp_path / "a.raw")
    assert_one_line_error(code, err, "a.raw", "shape=")
    code, out, _ = run(capsys, "info", tmp_path / "a.raw", "--shape", 2, 3, 4, "--dtype", "int16")
    assert code == 0 and "range      0 … 23" in out
    code, _, err = run(capsys, "info", tmp_path / "a.raw", "--shape", 2, 3, 5, "--dtype", "int16")
    assert_one_line_error(code, err, "a.raw", "needs 60")


def _two_series(folder):
    for k in range(3):
        write_slice(folder / f"a{k}.dcm", np.full((2, 3), k, np.int16), (0, 0, k), series_uid="1.2.3.1")
        write_slice(folder / f"b{k}.dcm", np.full((4, 4), 9, np.int16), (0, 0, 2 * k), series_uid="1.2.3.2")


def test_info_series_by_index_and_uid(tmp_path, capsys):
    _two_series(tmp_path)
    code, _, err = run(capsys, "info", tmp_path)
    assert_one_line_error(code, err, "found 2 DICOM series", "1.2.3.1", "1.2.3.2")
    by_uid = run(capsys, "info", tmp_path, "--series", "1.2.3.2")
    by_index = [run(capsys, "info", tmp_path, "--series", i) for i in (0, 1)]
    assert by_uid[0] == 0 and "series     1.2.3.2" in by_uid[1]
    assert {"3 × 2 × 3" in out for _, out, _ in by_index} == {True, False}  # one each: a is 3×2, b is 4×4
    assert by_uid[1] in [out for _, out, _ in by_index]
    code, _, err = run(capsys, "info", tmp_path, "--series", 5)
    assert_one_line_error(code, err, "out of range")


def test_info_resample(tmp_path, capsys):
    for k, z in enumerate([0.0, 1.0, 3.0]):  # uneven gaps
        write_slice(tmp_path / f"{k}.dcm", np.full((2, 2), k, np.int16), (0, 0, z))
    code, _, err = run(capsys, "info", tmp_path)
    assert_one_line_error(code, err, "not on a regular grid", "resample=True")
    code, out, _ = run(capsys, "info", tmp_path, "--resample")
    assert code == 0 and "resampled  yes" in out and "× 1 mm" in out and "2 × 2 × 4" in out
    code, out, _ = run(capsys, "info", tmp_path, "--resample", 0.5)
    assert code == 0 and "× 0.5 mm" in out and "2 × 2 × 7" in out


@pytest.mark.parametrize(
    "output, fragment",
    [("out.jpg", "must end in .png"), ("missing/dir/out.png", "does not exist"), (".", "must end in .png")],
)
def test_render_checks_the_output_before_loading(tmp_path, capsys, monkeypatch, output, fragment):
    monkeypatch.chdir(tmp_path)
    loaded = []
    monkeypatch.setattr(cli, "load_from_args", lambda *a, **k: loaded.append(a))
    code, _, err = run(capsys, "render", tmp_path / "absent.npy", "-o", output)
    assert_one_line_error(code, err, "-o/--output", fragment)
    assert not loaded


def test_render_writes_a_png(tmp_path, capsys):
    vol = np.zeros((4, 4, 4), np.float32)
    vol[1:3, 1:3, 1:3] = 1.0
    np.save(tmp_path / "cube.npy", vol)
    out = tmp_path / "cube.png"
    code, stdout, err = run(capsys, "render", tmp_path / "cube.npy", "-o", out, "--size", 8, 8, "--device", "cpu",
                            "--blending", "maximum")  # fmt: skip
    assert code == 0, err
    assert out.stat().st_size > 0 and "wrote" in stdout
    from PIL import Image

    assert Image.open(out).size == (8, 8)


def test_unexpected_errors_and_ctrl_c_are_one_line(tmp_path, capsys, monkeypatch):
    np.save(tmp_path / "a.npy", np.zeros((2, 2, 2), np.uint8))

    def boom(*args, **kwargs):
        raise KeyError("lut")

    monkeypatch.setattr(cli, "load_from_args", boom)
    code, _, err = run(capsys, "info", tmp_path / "a.npy")
    assert_one_line_error(code, err, "KeyError", "lut")

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "load_from_args", interrupt)
    code, out, err = run(capsys, "info", tmp_path / "a.npy")
    assert code == 130 and err.strip() == "warpvol: interrupted" and out == ""


def test_render_needs_none_of_the_viewer_extras(tmp_path):
    """`pip install . && warpvol render` (the README's first command) has no trame, trame-rca or
    simplejpeg: the command line must build every subcommand's parser and render without them."""
    import subprocess
    import sys

    out = tmp_path / "x.png"
    code = ("import sys\n"
            "for m in ('trame', 'trame_rca', 'trame_server', 'trame_client', 'trame_vuetify', "
            "'trame_color_opacity_editor', 'simplejpeg', 'wslink', 'aiohttp'):\n"
            "    sys.modules[m] = None  # import raises ImportError, as where the extra is not installed\n"
            "from warpvol.cli import main\n"
            f"sys.exit(main(['render', '-o', {str(out)!r}, '--size', '24', '24', '--device', 'cpu']))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert out.stat().st_size > 0
