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


class RecordingRenderer:
    """Stands in for warpvol.Renderer in `warpvol render`: records what reaches it."""

    seen: dict = {}

    def __init__(self, volume, tf=None, *, device=None, settings=None, **defaults):
        import warp as wp

        settings = warpvol.RenderSettings.from_kwargs(settings, **defaults)
        RecordingRenderer.seen.update(volume=volume, tf=tf, device=device, settings=settings)
        self.settings, self.device = settings, wp.get_device("cpu")
        self.tf = warpvol.TransferFunction.default_for(volume)

    def render(self, camera=None, settings=None, **kwargs):
        RecordingRenderer.seen["camera"] = camera
        s = self.settings.replace(**kwargs) if settings is None else settings
        return np.zeros((s.height, s.width, 4), np.float32)


#: Every option of `warpvol render`, its arguments, and where its value must land: a settings
#: field, the camera, the transfer function, the device, the loader or the output file.
RENDER_FLAGS = {
    "--preset": (["ct-bone"], "tf", "ct-bone"),
    "--blending": (["maximum"], "settings.blending", "maximum"),
    "--isovalue": (["1", "2", "--blending", "isosurface"], "settings.isovalue,blending", ((1.0, 2.0), "isosurface")),
    "--azimuth": (["30"], "camera", None),
    "--elevation": (["10"], "camera", None),
    "--zoom": (["1.5"], "camera", None),
    "--size": (["40", "30"], "settings.width,height", (40, 30)),
    "--device": (["cpu"], "device", "cpu"),
    "--step": (["0.7"], "settings.step", 0.7),
    "--interpolation": (["exact"], "settings.interpolation", "exact"),
    "--skip": (["block"], "settings.skip", "block"),
    "--shade": ([], "settings.shade", True),
    "--no-shade": ([], "settings.shade", False),
    "--verbose": ([], "verbose", None),
    "--background": (["white"], "settings.background", (1.0, 1.0, 1.0)),
    "--series": (["3"], "loader.series", 3),
    "--resample": (["0.5"], "loader.resample", 0.5),
    "--shape": (["2", "3", "4"], "loader.shape", [2, 3, 4]),
    "--dtype": (["int16"], "loader.dtype", "int16"),
    "--spacing": (["1", "2", "3"], "loader.spacing", [1.0, 2.0, 3.0]),
    "--origin": (["4", "5", "6"], "loader.origin", [4.0, 5.0, 6.0]),
    "--output": (["FILE"], "output", None),
}


@pytest.fixture
def recorded_render(tmp_path, monkeypatch, capsys):
    """Run `warpvol render` with a recording renderer and loader; returns what each received."""
    import warpvol.io
    import warpvol.renderer

    volume = warpvol.Volume(np.zeros((4, 5, 6), np.float32), spacing=(1.0, 1.5, 2.0))
    monkeypatch.setattr(warpvol.renderer, "Renderer", RecordingRenderer)
    loaded = {}
    monkeypatch.setattr(warpvol.io, "load", lambda path, **kw: loaded.update(path=path, **kw) or volume)

    def run_render(*argv):
        RecordingRenderer.seen.clear()
        loaded.clear()
        argv = [str(tmp_path / "out.png") if a == "FILE" else a for a in argv]
        code, out, err = run(capsys, "render", tmp_path / "in.npy", *argv)
        assert code == 0, err
        return dict(RecordingRenderer.seen, loader=dict(loaded), volume=volume)

    return run_render


def test_every_render_flag_reaches_the_settings_camera_or_loader(recorded_render, tmp_path):
    """Each option of `warpvol render`, given alone, changes exactly what it names, and the table
    above lists every option the parser has (a new flag needs its line; a dropped one fails)."""
    parser = cli._parser()._subparsers._group_actions[0].choices["render"]
    options = {o for a in parser._actions if a.dest != "help" for o in a.option_strings if o.startswith("--")}
    assert options == set(RENDER_FLAGS), options ^ set(RENDER_FLAGS)

    plain = recorded_render()
    assert plain["settings"] == warpvol.RenderSettings(), "no flags: the library's own defaults"
    assert plain["camera"] == warpvol.Camera.orbit(plain["volume"])
    assert plain["tf"] is None and plain["device"] is None
    assert plain["loader"] == {"path": str(tmp_path / "in.npy"), "series": None, "resample": False,
                               "progress": True}
    for flag, (args, where, value) in RENDER_FLAGS.items():
        got = recorded_render(flag, *args)
        if where.startswith("settings."):
            names = where.removeprefix("settings.").split(",")
            actual = tuple(getattr(got["settings"], n) for n in names)
            assert actual == (value if len(names) > 1 else (value,)), flag
            # Nothing else moved (an isovalue needs the isosurface blending: both are named).
            assert got["settings"] == plain["settings"].replace(**dict(zip(names, actual))), flag
        elif where == "camera":
            angles = {"azimuth": 0.0, "elevation": 0.0, "zoom": 1.0, flag[2:]: float(args[0])}
            assert got["camera"] == warpvol.Camera.orbit(got["volume"], **angles), flag
            assert got["settings"] == plain["settings"], flag
        elif where.startswith("loader."):
            assert got["loader"][where.removeprefix("loader.")] == value, flag
            assert got["settings"] == plain["settings"], flag
        elif where == "output":
            assert (tmp_path / "out.png").exists()
        elif where == "verbose":  # the details go to stderr through the warpvol logger
            import logging

            import warp as wp

            log = logging.getLogger("warpvol")
            assert log.isEnabledFor(logging.DEBUG), flag
            for h in [h for h in log.handlers if getattr(h, "_warpvol", False)]:
                log.removeHandler(h)
            log.setLevel(logging.NOTSET)
            wp.config.log_level = wp.LOG_WARNING
            assert got["settings"] == plain["settings"], flag
        else:
            assert got[where] == value, flag
