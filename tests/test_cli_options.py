"""Issue #18, one settings path: every option of ``warpvol render``, ``orbit`` and ``view`` lands where
it says (dropping one, e.g. ``--step`` or ``--shade``, fails here) (a RenderSettings field, the start camera, the loader, the command's own use), through the
one set of helpers in warpvol/cli/options.py; and every flag the docs name exists."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import warpvol as wv
from warpvol import cli

ROOT = Path(__file__).resolve().parents[1]

#: Shared options: arguments, and where the value must land ("settings.<field>[,<field>]", "camera",
#: "loader.<keyword>", "tf", "device"). --size is not the viewer's (the page decides).
SHARED = {
    "--preset": (["ct-skin"], "tf", "ct-skin"),
    "--device": (["cpu"], "device", "cpu"),
    "--size": (["40", "30"], "settings.width,height", (40, 30)),
    "--blending": (["maximum"], "settings.blending", "maximum"),
    "--isovalue": (["1", "2", "--blending", "isosurface"], "settings.isovalue,blending", ((1.0, 2.0), "isosurface")),
    "--step": (["0.7"], "settings.step", 0.7),
    "--interpolation": (["exact"], "settings.interpolation", "exact"),
    "--skip": (["block"], "settings.skip", "block"),
    "--shade": ([], "settings.shade", True),
    "--no-shade": ([], "settings.shade", False),
    "--background": (["white"], "settings.background", (1.0, 1.0, 1.0)),
    "--lod-factor": (["0.5"], "settings.lod_factor", 0.5),
    "--clip-plane": (["1", "2", "3", "0", "0", "2", "--clip-plane", "0", "0", "0", "1", "0", "0"], "settings.clip_planes",
                     (wv.ClipPlane((1, 2, 3), (0, 0, 1)), wv.ClipPlane((0, 0, 0), (1, 0, 0)))),
    "--crop": (["0", "1", "0", "2", "0", "3"], "settings.crop_box", wv.CropBox.from_bounds((0, 1, 0, 2, 0, 3))),
    "--azimuth": (["30"], "camera", None),
    "--elevation": (["10"], "camera", None),
    "--zoom": (["1.5"], "camera", None),
    "--series": (["3"], "loader.series", 3),
    "--resample": (["0.5"], "loader.resample", 0.5),
    "--shape": (["2", "3", "4"], "loader.shape", [2, 3, 4]),
    "--dtype": (["int16"], "loader.dtype", "int16"),
    "--spacing": (["1", "2", "3"], "loader.spacing", [1.0, 2.0, 3.0]),
    "--origin": (["4", "5", "6"], "loader.origin", [4.0, 5.0, 6.0]),
    "--verbose": ([], "verbose", None),
}
#: Each command's own options (checked by the command's tests, here only required to exist);
#: --memory-budget (every command's) streams a store: tests/test_streaming_budget.py follows it.
OWN = {"render": {"--output", "--labels", "--as-labels", "--label-colors", "--label-colors-format", "--memory-budget"},
       "orbit": {"--output", "--frames", "--fps", "--no-progress", "--scheduler", "--memory-budget"},
       "view": {"--port", "--host", "--allow-origin", "--allow-open", "--no-browser", "--max-size", "--lossless",
                "--labels", "--as-labels", "--label-colors", "--label-colors-format", "--memory-budget"}}
#: What the commands' own defaults are where the library's are not theirs.
CAMERA_DEFAULTS = {"render": {}, "orbit": {"elevation": 15.0}, "view": {}}


@pytest.fixture(autouse=True)
def _logging_as_it_was():
    """--verbose adds a stderr handler to the warpvol logger and raises Warp's log level: undo it."""
    import logging

    import warp as wp

    log = logging.getLogger("warpvol")
    saved = (list(log.handlers), log.level, wp.config.log_level)
    yield
    log.handlers[:] = saved[0]
    log.setLevel(saved[1])
    wp.config.log_level = saved[2]


def _options(command):
    parser = cli._parser()._subparsers._group_actions[0].choices[command]
    return {o for a in parser._actions if a.dest != "help" for o in a.option_strings if o.startswith("--")}


@pytest.mark.parametrize("command", ["render", "orbit", "view"])
def test_every_option_is_listed(command):
    expected = set(SHARED) | OWN[command]
    if command == "view":
        expected.discard("--size")
    assert _options(command) == expected, _options(command) ^ expected


@pytest.fixture
def recorded(monkeypatch, tmp_path, capsys):
    """Run a command with the loader, the renderer, the movie writer and the viewer replaced by
    recorders; returns what reached them: settings, camera angles, tf, device, loader keywords."""
    import warpvol.io
    import warpvol.movie
    import warpvol.renderer

    volume = wv.Volume(np.zeros((4, 5, 6), np.float32), spacing=(1.0, 1.5, 2.0))
    seen = {}
    monkeypatch.setattr(warpvol.io, "load", lambda path, **kw: seen.setdefault("loader", kw) and volume or volume)

    class Renderer:
        def __init__(self, vol, tf=None, *, device=None, settings=None):
            seen.update(tf=tf, device=device, settings=settings)
            self.device = device or "cpu"
            self.tf = wv.TransferFunction.default_for(vol)

        def render(self, camera=None, settings=None):
            seen["camera"] = camera
            return np.zeros((seen["settings"].height, seen["settings"].width, 4), np.float32)

    monkeypatch.setattr(warpvol.renderer, "Renderer", Renderer)
    monkeypatch.setattr("warp.synchronize_device", lambda *a: None)

    def write_orbit(vol, path, tf=None, *, device=None, settings=None, azimuth=0.0, elevation=15.0, zoom=1.0,
                    **kw):
        seen.update(tf=tf, device=device, settings=settings,
                    camera=wv.Camera.orbit(vol, azimuth=azimuth, elevation=elevation, zoom=zoom))
        return path

    monkeypatch.setattr(warpvol.movie, "write_orbit", write_orbit)

    class Viewer:
        def __init__(self, vol, tf=None, *, device=None, settings=None, **kw):
            seen.update(tf=tf, device=device, settings=settings, camera=wv.Camera.orbit(vol))
            self.camera = seen["camera"]

        def __setattr__(self, name, value):
            if name == "camera":
                seen["camera"] = value
            object.__setattr__(self, name, value)

    monkeypatch.setattr("warpvol.viewer.Viewer", Viewer)
    import warpvol.cli.view as view_cli

    monkeypatch.setattr(view_cli, "_serve", lambda viewer, args: 0)

    def run(command, *argv):
        seen.clear()
        out = {"render": ["-o", str(tmp_path / "o.png")], "orbit": ["-o", str(tmp_path / "o.gif"), "--frames", "2"],
               "view": ["--no-browser"]}[command]
        code = cli.main([command, str(tmp_path / "in.npy"), *out, *argv])
        err = capsys.readouterr().err
        assert code == 0, err
        return dict(seen, volume=volume)

    return run


@pytest.mark.parametrize("command", ["render", "orbit", "view"])
def test_every_shared_option_reaches_its_place(recorded, command):
    plain = recorded(command)
    base = {"orbit": wv.RenderSettings(pixel="uint8")}.get(command, wv.RenderSettings())
    assert plain["settings"] == base, "no options: the library's defaults"
    assert plain["camera"] == wv.Camera.orbit(plain["volume"], **CAMERA_DEFAULTS[command])
    assert plain["tf"] is None and plain["device"] is None
    for flag, (args, where, value) in SHARED.items():
        if flag == "--size" and command == "view":
            continue
        got = recorded(command, flag, *args)
        if where.startswith("settings."):
            names = where.removeprefix("settings.").split(",")
            actual = tuple(getattr(got["settings"], n) for n in names)
            assert actual == (value if len(names) > 1 else (value,)), (command, flag)
            assert got["settings"] == plain["settings"].replace(**dict(zip(names, actual))), (command, flag)
        elif where == "camera":
            angles = dict(CAMERA_DEFAULTS[command], **{flag[2:]: float(args[0])})
            assert got["camera"] == wv.Camera.orbit(got["volume"], **angles), (command, flag)
            assert got["settings"] == plain["settings"], (command, flag)
        elif where.startswith("loader."):
            assert got["loader"][where.removeprefix("loader.")] == value, (command, flag)
            assert got["settings"] == plain["settings"], (command, flag)
        elif where in ("tf", "device"):
            assert got[where] == value, (command, flag)
        elif where == "verbose":  # the details go to stderr through the warpvol logger
            import logging

            assert logging.getLogger("warpvol").isEnabledFor(logging.DEBUG), (command, flag)
            assert got["settings"] == plain["settings"], (command, flag)
            logging.getLogger("warpvol").setLevel(logging.NOTSET)  # as it was for the next option


@pytest.mark.parametrize("command", ["render", "orbit", "view"])
def test_negative_numbers_in_any_notation_are_values(recorded, command, capsys):
    """Issue 29 item 11: argparse took -1e6 for an option ("expected 6 arguments")."""
    got = recorded(command, "--crop", "-1e6", "1e6", "-1E+3", "1e3", "-.5", "0.5", "--clip-plane", "0", "0", "0",
                   "-1e-3", "0", "0", "--azimuth", "-1e2")
    assert got["settings"].crop_box == wv.CropBox.from_bounds((-1e6, 1e6, -1e3, 1e3, -0.5, 0.5))
    assert got["settings"].clip_planes == (wv.ClipPlane((0, 0, 0), (-1, 0, 0)),)
    assert got["camera"] == wv.Camera.orbit(got["volume"], **dict(CAMERA_DEFAULTS[command], azimuth=-100.0))
    assert cli.main([command, "--crop", "-inf", "1", "0", "1", "0", "1"]) == 2
    assert "crop box bounds must be 6 finite numbers" in capsys.readouterr().err


def _documented_flags():
    """(file, command, flag) for every ``warpvol <command> ... --flag`` in the README and docs, and
    every option row of the viewer page's table."""
    found = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = path.read_text()
        for line in text.splitlines():
            for m in re.finditer(r"warpvol (render|orbit|view|info|convert)\b([^`|#]*)", line):
                found += [(path.name, m.group(1), f) for f in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", m.group(2))]
            if path.name == "viewer.md" and line.startswith("| `--"):
                found += [(path.name, "view", f) for f in re.findall(r"`(--[a-z][a-z0-9-]*)", line.split("|")[1])]
    return found


def test_the_docs_name_only_flags_that_exist():
    flags = _documented_flags()
    assert len(flags) > 20  # the search finds the docs' commands at all
    missing = [(f, c, flag) for f, c, flag in flags if flag not in _options(c) | {"--help", "--version"}]
    assert not missing, missing


#: Options of the benchmark scripts the docs may name (python -m bench.…); checked against their parsers.
BENCH = {"bench.run_gpu": "--device --data --out --small --deadline --only",
         "bench.bench_viewer": "--device --scene --data --size --events --stills --edits --interactive-scale --out",
         "bench.report": "--docs", "bench.bench_compile": "--device --out", "bench.bench_texture": "--device --out --size",
         "bench.bench_stream": "--device --tmp --out --small --reps",
         "bench.bench_drr": "--device --data --out --small --size --repeats --batches --scene --isolate --no-diffdrr",
         "bench.bench_distributed": "--size --image --frames --workers --parts --device --scheduler --out",
         "bench.bench_march": "--device --data --out --size --frames --small --baseline --variants --ncu --images"}
#: Options of other tools docs/distributed.md runs (checked against their --help when installed).
EXTERNAL = {("dask", "worker"): "--nworkers --nthreads --scheduler-file",
            ("dask", "scheduler"): "--port --scheduler-file", ("sbatch",): "--gres",
            ("pytest",): "--dist --durations"}  # pytest-xdist's --dist in the README's test command


def test_every_flag_anywhere_in_the_docs_belongs_to_a_warpvol_or_bench_command(capsys):
    import importlib

    known = set().union(*(_options(c) for c in ("render", "orbit", "view", "info", "convert")), {"--version"})
    for module, flags in BENCH.items():
        with pytest.raises(SystemExit):  # each script's own --help lists its options
            importlib.import_module(module).main(["--help"])
        text = capsys.readouterr().out
        for flag in flags.split():
            assert flag in text, (module, flag)
        known |= set(flags.split())
    for command, flags in EXTERNAL.items():
        exe = shutil.which(command[0]) or shutil.which(command[0], path=os.path.dirname(sys.executable))
        if exe and command[0] == "dask":
            text = subprocess.run([exe, *command[1:], "--help"], capture_output=True, text=True, timeout=120).stdout
            for flag in flags.split():
                assert flag in text, (command, flag)
        known |= set(flags.split())
    unknown = {}
    for path in [ROOT / "README.md", ROOT / "bench" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", path.read_text()):
            if flag not in known:
                unknown.setdefault(flag, path.name)
    assert not unknown, unknown
