"""What a streamed renderer refuses or says about its budget (issue #29 items 3 and 10): a store
whose page table would not fit is refused before anything is allocated, and a frame drawn from
coarser data than wanted because the budget is short is never reported as a full-detail one."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

import warpvol as wv  # noqa: E402
from warpvol.streaming import StreamingRenderer  # noqa: E402

TESTS = Path(__file__).parent
W, H = 40, 32


def test_a_store_declaring_a_billion_bricks_is_refused_before_allocation(tmp_path):
    """65536³ voxels in 64³ chunks, nothing written (a few hundred bytes): 1.2e9 page-table entries.
    In a child process capped at 6 GiB of address space, the renderer refuses it at once with the
    sizes and the fix (ad0571d allocated the table first: a MemoryError here, the OOM killer
    without the cap)."""
    code = textwrap.dedent(f"""
        import resource, sys, time
        resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))
        sys.path.insert(0, {str(TESTS)!r})
        from zarr_stores import declared_store
        import warpvol as wv
        ms = wv.open_multiscale(declared_store(__import__("pathlib").Path({str(tmp_path / "big.ome.zarr")!r})))
        t = time.perf_counter()
        try:
            wv.Renderer(ms, "ct-bone", device="cpu", memory_budget="64 MiB")
        except ValueError as exc:
            print("REFUSED", round(time.perf_counter() - t, 2), exc)
        else:
            print("BUILT")
    """)
    # (no GPU in the child: a CUDA context reserves more address space than the cap)
    env = dict(os.environ, PYTHONPATH=str(TESTS.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               CUDA_VISIBLE_DEVICES="")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("REFUSED"), proc.stdout
    seconds = float(proc.stdout.split()[1])
    assert seconds < 5
    text = proc.stdout
    assert "page table" in text and "1.227e+09 entries" in text and "big.ome.zarr" in text
    assert "--chunks 128" in text and "memory_budget" in text


def test_the_page_table_check_passes_ordinary_stores():
    from warpvol.multiscale import Level
    from warpvol.streaming.pagetable import PageTable

    levels = [Level(index=0, path="0", shape=(1024,) * 3, dtype=np.uint16, chunk_shape=(64,) * 3, shard_shape=None,
                    fill_value=0, scale=(1.0,) * 3, translation=(0.0,) * 3, spacing=(1.0,) * 3, origin=(0.0,) * 3)]
    PageTable.check_size(levels, 64 << 20, "s")  # 4096 bricks: 80 KiB of table
    with pytest.raises(ValueError, match="page table of this store needs 4096 entries"):
        PageTable.check_size(levels, 4096 * 20 - 1, "s")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    from test_streaming import blob

    vol = blob()
    path = wv.save_ome_zarr(vol, tmp_path_factory.mktemp("budget") / "a.ome.zarr", chunks=8, progress=False)
    return vol, path


TF = wv.TransferFunction.from_pyvista("viridis", clim=(120.0, 1000.0), opacity=[0.0, 0.0, 0.5, 1.0])


def test_a_budget_short_of_the_view_is_said_with_the_budget_that_draws_it(store):
    vol, path = store
    ms = wv.open_multiscale(path)
    cam = wv.Camera.orbit(vol, azimuth=35.0, elevation=20.0)
    kw = dict(width=W, height=H, skip="none", lod_factor=0)
    want = wv.Renderer(vol, TF, device="cpu", interpolation="exact", **kw).render(cam)
    small = StreamingRenderer(ms, TF, device="cpu", memory_budget=40 * 3456, **kw)  # 40 slots of 12³ uint16
    with pytest.warns(UserWarning, match=r"not at full detail: \d+ pixels are drawn from coarser levels") as rec:
        img = small.render(cam)
    small.close()
    assert small.coarse_pixels > 0 and not np.array_equal(img, want)
    message = str(rec[0].message)
    assert "a.ome.zarr" in message and "holds 40 bricks" in message
    from warpvol.streaming import StreamBudgetError
    with pytest.raises(StreamBudgetError, match="not at full detail"):
        StreamingRenderer(ms, TF, device="cpu", memory_budget=40 * 3456, **kw).render(cam, strict=True)
    # the budget the message gives draws the full-detail frame, without a word
    need = re.search(r'try memory_budget="(\d+) (KiB|MiB)"', message)
    budget = int(need[1]) << (10 if need[2] == "KiB" else 20)
    enough = StreamingRenderer(ms, TF, device="cpu", memory_budget=budget, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = enough.render(cam, strict=True)
    enough.close()
    assert enough.coarse_pixels == 0 and enough.shortfall() is None
    assert np.array_equal(got, want)


def test_running_out_of_frames_is_not_converged(store):
    vol, path = store
    from warpvol.streaming import StreamBudgetError

    r = StreamingRenderer(wv.open_multiscale(path), TF, device="cpu", memory_budget="16 MiB", width=W, height=H,
                          lod_factor=0)
    with pytest.raises(StreamBudgetError, match="not converged"):
        r.render(wv.Camera.orbit(vol), max_frames=1, strict=True)
    r.close()


def test_stream_dicom_example_ends_at_full_detail_or_says_why(tmp_path):
    """examples/stream_dicom.py: at its default budget the last frame is the full-detail one and
    the script says so; at 512 KiB (ad0571d's default, which drew fragments and reported
    "converged") it exits with the shortfall and the budget it needs."""
    script = TESTS.parent / "examples" / "stream_dicom.py"
    env = dict(os.environ, PYTHONPATH=str(TESTS.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    args = [sys.executable, str(script), "--headless", "--device", "cpu", "--size", "96", "96"]
    t = time.perf_counter()
    ok = subprocess.run(args + ["--output", str(tmp_path / "a.png")], capture_output=True, text=True, timeout=600,
                        env=env)
    assert ok.returncode == 0, ok.stderr[-3000:]
    assert "at full detail" in ok.stdout
    assert re.findall(r"frame \d+: (\d+) pixels from coarser", ok.stdout)[-1] == "0"
    short = subprocess.run(args + ["--budget", "512 KiB", "--output", str(tmp_path / "b.png")], capture_output=True,
                           text=True, timeout=600, env=env)
    assert short.returncode != 0
    assert "not converged at full detail" in short.stderr and "try memory_budget=" in short.stderr
    assert "converged after" not in short.stdout
    assert time.perf_counter() - t < 300


# -- issue #30 item 3: --memory-budget and --lod-factor on render / orbit / view, on any store ----

@pytest.fixture
def made(monkeypatch):
    """Every renderer a command makes, in order."""
    from warpvol.renderer import Renderer

    seen = []
    original = Renderer.__init__
    streamed = StreamingRenderer.__init__

    def record(init):
        def __init__(self, *args, **kwargs):
            seen.append(self)
            init(self, *args, **kwargs)
        return __init__

    monkeypatch.setattr(Renderer, "__init__", record(original))
    monkeypatch.setattr(StreamingRenderer, "__init__", record(streamed))
    return seen


def _run(*argv):
    from warpvol import cli

    return cli.main([str(a) for a in argv])


def _view(monkeypatch, made):
    """``warpvol view`` up to the Viewer, which builds its renderer as the real one does."""
    import warpvol.cli.view as view_cli
    from warpvol.streaming.dispatch import streamed_or_volume

    class Viewer:
        def __init__(self, vol, tf=None, *, device=None, settings=None, **kw):
            self.volume = streamed_or_volume(vol, "Viewer")
            wv.Renderer(self.volume, tf, device=device, settings=settings)

    monkeypatch.setattr("warpvol.viewer.Viewer", Viewer)
    monkeypatch.setattr(view_cli, "_serve", lambda viewer, args: 0)


@pytest.mark.parametrize("command", ["render", "orbit", "view"])
def test_memory_budget_streams_any_store_with_that_pool(store, tmp_path, made, monkeypatch, command, capsys):
    vol, path = store  # 40x36x44 uint16: fits in memory (ad0571d rendered it in core, with no such flag)
    if command == "view":
        pytest.importorskip("trame")
        _view(monkeypatch, made)
    out = {"render": ["-o", tmp_path / "a.png"], "orbit": ["-o", tmp_path / "a.gif", "--frames", "2"],
           "view": ["--no-browser"]}[command]
    size = [] if command == "view" else ["--size", "32", "24"]
    flags = ["--device", "cpu", "--memory-budget", "1 MiB", "--lod-factor", "0.5"]
    assert _run(command, path, *out, *size, *flags) == 0, capsys.readouterr().err
    r = made[-1]
    assert isinstance(r, StreamingRenderer)
    assert r.memory_budget == 1 << 20 and r.pool.nbytes <= 1 << 20
    assert r.settings.lod_factor == 0.5
    made.clear()
    # --lod-factor alone streams a store that fits too, through the default pool
    assert _run(command, path, *out, *size, "--device", "cpu", "--lod-factor", "0") == 0, capsys.readouterr().err
    from warpvol.streaming.budget import default_budget

    r = made[-1]
    assert isinstance(r, StreamingRenderer) and r.memory_budget == default_budget(r.device)
    made.clear()
    # neither: the library's rule (a store that fits renders in core)
    assert _run(command, path, *out, *size, "--device", "cpu") == 0, capsys.readouterr().err
    assert made and not any(isinstance(r, StreamingRenderer) for r in made)


def test_memory_budget_is_refused_for_a_volume_and_a_bad_size(tmp_path, monkeypatch, capsys):
    import warpvol.io

    np.save(tmp_path / "v.npy", np.zeros((4, 5, 6), np.float32))
    monkeypatch.setattr(warpvol.io, "load", lambda *a, **k: pytest.fail("loaded before the options were checked"))
    for command, out in (("render", ["-o", tmp_path / "a.png"]), ("orbit", ["-o", tmp_path / "a.gif"]),
                         ("view", ["--no-browser"])):
        if command == "view" and importlib.util.find_spec("trame") is None:
            continue
        assert _run(command, tmp_path / "v.npy", *out, "--memory-budget", "1 GiB") == 2
        err = capsys.readouterr().err
        assert "--memory-budget streams OME-Zarr stores" in err and "v.npy" in err and "warpvol convert" in err
        assert _run(command, tmp_path / "v.npy", *out, "--memory-budget", "lots") == 2
        assert "--memory-budget 'lots' is not a size" in capsys.readouterr().err


def test_the_memory_budget_help_says_the_library_default():
    from warpvol import cli
    from warpvol.streaming.budget import DEFAULT_BUDGET

    for command in ("render", "orbit", "view"):
        parser = cli._parser()._subparsers._group_actions[0].choices[command]
        action = next(a for a in parser._actions if "--memory-budget" in a.option_strings)
        assert action.default is None and DEFAULT_BUDGET in action.help


def test_memory_budget_and_a_cluster_are_refused_together(store, tmp_path, capsys):
    vol, path = store
    code = _run("orbit", path, "-o", tmp_path / "a.gif", "--scheduler", "tcp://127.0.0.1:9", "--memory-budget", "1 GiB")
    assert code == 2
    assert "--memory-budget streams a store on this machine; --scheduler renders on a Dask cluster" in \
        capsys.readouterr().err


def test_a_streamed_store_refuses_a_label_map_by_name(store, tmp_path, capsys):
    vol, path = store
    np.save(tmp_path / "labels.npy", np.zeros(vol.data.shape, np.uint8))
    code = _run("render", path, "-o", tmp_path / "a.png", "--size", "16", "16", "--device", "cpu", "--lod-factor", "1",
                "--labels", tmp_path / "labels.npy")
    assert code == 2
    assert "--labels cannot be drawn over a streamed store yet" in capsys.readouterr().err
