"""Nothing reports success on failure (issue #16, section 3).

A movie the encoder refused or the disk could not hold is an error and leaves no file; sizes
whose strides Warp cannot hold are refused before anything is allocated; 8-bit frames save as
they are; a Volume cannot change under a Renderer; the command line checks its arguments
before loading or rendering, and Ctrl-C ends it with one line.
"""

from __future__ import annotations

import dataclasses
import errno
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from alloc_count import forbid_allocation

import warpvol as wv
from warpvol import movie, movie_file
from warpvol.cli import main, sample_path

ROOT = Path(__file__).resolve().parents[1]
FRAMES = [np.full((16, 16, 3), 30 * k, np.uint8) for k in range(4)]


def one_line_error(capsys, *fragments):
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warpvol: error: ") and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert "wrote" not in out
    return lines[0]


@pytest.fixture
def no_load(monkeypatch):
    """Fail the test if the command gets as far as reading the volume."""
    loaded = []
    monkeypatch.setattr("warpvol.io.load", lambda *a, **k: loaded.append(a) or pytest.fail("loaded the volume"))
    monkeypatch.setattr("warpvol.cli.load_from_args", lambda *a, **k: loaded.append(a) or pytest.fail("loaded"))
    return loaded


def orbit(tmp_path, *args):
    return main(["orbit", *map(str, args), "--device", "cpu", "--no-progress"])


# -- movies -------------------------------------------------------------------------------
def test_a_size_the_encoder_refuses_is_an_error_before_rendering(tmp_path, capsys, no_load):
    """x264 refuses sides over 16384; it used to leave a 0-byte .mp4 and exit 0."""
    assert orbit(tmp_path, "-o", tmp_path / "o.mp4", "--size", 20000, 2, "--frames", 2) == 2
    one_line_error(capsys, "16384", "20000x2")
    assert orbit(tmp_path, "-o", tmp_path / "o.gif", "--size", 70000, 2, "--frames", 2) == 2
    one_line_error(capsys, "65535")
    assert list(tmp_path.iterdir()) == [] and no_load == []


def test_an_encoder_refusal_found_only_by_encoding_is_an_error_and_leaves_no_file(tmp_path, capsys, monkeypatch):
    """The real x264 refusing the real size, past the size check: the movie is read back."""
    monkeypatch.setitem(getattr(movie_file, "_MAX_SIDE", {}), ".mp4", 10**6)  # let the size reach the encoder
    assert orbit(tmp_path, "-o", tmp_path / "o.mp4", "--size", 20000, 2, "--frames", 2) == 2
    one_line_error(capsys, "o.mp4", "libx264", "refused the movie or the disk is full")
    assert list(tmp_path.iterdir()) == []
    # The mp4 muxer refuses 1e-5 fps (a frame duration it cannot store); imageio reports nothing.
    with pytest.raises(OSError, match="for 4 frames: the encoder refused the movie"):
        movie_file.write_movie(tmp_path / "slow.mp4", FRAMES, fps=1e-5, progress=False)
    assert list(tmp_path.iterdir()) == []


class _FullDisk(movie_file._Writer):
    """The real writer, over a disk that fills after two frames."""

    def __init__(self, path, *args):
        super().__init__(path, *args)
        self.appended = 0

    def append(self, rgb):
        if self.appended == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.appended += 1
        super().append(rgb)


class _CutShort(movie_file._Writer):
    """The real writer whose encoder fails at the end without saying so (imageio ignores
    ffmpeg's exit status): the file is cut to half, as a full disk leaves it."""

    def __init__(self, path, *args):
        super().__init__(path, *args)
        self.file = Path(path)

    def close(self):
        super().close()
        with open(self.file, "r+b") as fh:
            fh.truncate(self.file.stat().st_size // 2)


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
@pytest.mark.parametrize("writer", [_FullDisk, _CutShort])
def test_a_full_disk_is_an_error_and_keeps_the_old_movie(tmp_path, monkeypatch, suffix, writer):
    """_CutShort is the case that used to pass as success; _FullDisk (a write that fails while
    frames are still coming) was already an error and stays one."""
    old = tmp_path / f"m{suffix}"
    old.write_bytes(b"previous movie")
    monkeypatch.setattr(movie_file, "_Writer", writer)
    with pytest.raises(OSError):
        movie_file.write_movie(old, FRAMES, fps=10, progress=False)
    assert old.read_bytes() == b"previous movie" and [p.name for p in tmp_path.iterdir()] == [old.name]


@pytest.mark.skipif(not hasattr(signal, "SIGXFSZ"), reason="needs RLIMIT_FSIZE (POSIX)")
@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_warpvol_orbit_on_a_full_disk_exits_2_and_leaves_nothing(tmp_path, suffix):
    """The command itself, with writes beyond 3000 bytes failing (EFBIG, as ENOSPC would) for
    it and for ffmpeg: it used to print "wrote", exit 0 and leave a cut .mp4 (and a second
    traceback from imageio's GIF plugin)."""
    import resource  # noqa: PLC0415

    def small_disk():
        resource.setrlimit(resource.RLIMIT_FSIZE, (3000, 3000))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a killed process

    # Build the kernels here first: under the limit, compiling them into Warp's cache would fail too.
    warm = tmp_path / "warm.gif"
    movie.write_orbit(wv.load(sample_path(), progress=False), warm, frames=1, width=96, height=96, device="cpu",
                      progress=False)
    warm.unlink()
    out = tmp_path / f"o{suffix}"
    cmd = [sys.executable, "-m", "warpvol.cli", "orbit", "-o", str(out), "--frames", "6", "--size", "96", "96",
           "--device", "cpu", "--no-progress"]
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONDONTWRITEBYTECODE="1")
    p = subprocess.run(cmd, preexec_fn=small_disk, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    lines = [line for line in p.stderr.splitlines() if line.startswith("warpvol:") or "Traceback" in line]
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert len(lines) == 1 and lines[0].startswith("warpvol: error: could not write"), p.stderr
    assert "wrote" not in p.stdout and list(tmp_path.iterdir()) == []


def test_movie_arguments_are_checked_before_loading(tmp_path, capsys, no_load):
    (tmp_path / "folder.mp4").mkdir()
    assert orbit(tmp_path, "-o", tmp_path / "o.mp4", "--frames", 100_000_000) == 2
    one_line_error(capsys, "frames", "100000", "100000000")
    assert orbit(tmp_path, "-o", tmp_path / "o.gif", "--fps", 0.001, "--frames", 2) == 2
    one_line_error(capsys, "fps must be at least 0.0015", "0.001")
    assert orbit(tmp_path, "-o", tmp_path / "folder.mp4", "--frames", 2) == 2
    one_line_error(capsys, "is a folder")
    assert orbit(tmp_path, "-o", tmp_path / "o.gif", "--frames", 20000, "--size", 512, 512) == 2
    one_line_error(capsys, "GiB")
    assert orbit(tmp_path, "-o", tmp_path / "o.mp4", "--background", "blorp", "--frames", 2) == 2
    one_line_error(capsys, "background", "blorp")
    assert orbit(tmp_path, "-o", tmp_path / "o.mp4", "--zoom", 0.1, "--frames", 2) == 2
    one_line_error(capsys, "zoom", "0.1667", "0.1")
    assert no_load == [] and [p.name for p in tmp_path.iterdir()] == ["folder.mp4"]
    vol = wv.Volume(np.zeros((4, 4, 4), np.float32))
    with pytest.raises(ValueError, match="fps must be at least"):  # an OverflowError after rendering, before
        movie.write_orbit(vol, tmp_path / "o.gif", frames=2, fps=0.001, device="cpu", progress=False)
    with pytest.raises(ValueError, match="fps must be at least"):
        movie_file.write_movie(tmp_path / "o.gif", FRAMES, fps=0.001, progress=False)
    assert movie_file.write_movie(tmp_path / "o.gif", FRAMES, fps=0.0016, progress=False).stat().st_size > 0


def test_ctrl_c_ends_the_command_with_one_line_and_status_130(tmp_path):
    code = ("import sys; from warpvol.cli import main; print('ready', flush=True); "
            f"sys.exit(main(['orbit', '-o', {str(tmp_path / 'o.mp4')!r}, '--frames', '5000', '--size', '64', '64', "
            "'--device', 'cpu', '--no-progress']))")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # SIGINT as a terminal leaves it (default): a parent that ignores it (a background job of a
    # non-interactive shell) would pass that on, and the child would render all 5000 frames.
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env, cwd=tmp_path, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert p.stdout.readline().strip() == "ready"
    time.sleep(3.0)  # loading, building the kernel or rendering by now
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, (out, err)
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "warpvol: interrupted", err
    assert "wrote" not in out and list(tmp_path.iterdir()) == []


# -- sizes --------------------------------------------------------------------------------
def test_sizes_beyond_warps_32_bit_strides_are_refused_before_allocating(monkeypatch):
    """render_batch([cam, cam], 11600, 11600): each frame is 2152960000 bytes, so the batch's
    first stride wraps in Warp's int32 strides; it crashed Python or wrote elsewhere."""
    vol = wv.Volume(np.random.default_rng(0).random((6, 6, 6)).astype(np.float32))
    r = wv.Renderer(vol, wv.TransferFunction.preset("gray-ramp"), device="cpu")
    cam = wv.Camera.orbit(vol)
    forbid_allocation(monkeypatch)
    with pytest.raises(ValueError, match=r"render_batch .* 2152960000 bytes .* 2147483647 \(2\*\*31 - 1\)"):
        r.render_batch([cam, cam], width=11600, height=11600)
    with pytest.raises(ValueError, match=r"140000000x2 float32 frame.*2147483647"):
        r.render(cam, width=140_000_000, height=2)
    with pytest.raises(ValueError, match="2147483647"):
        wv.RenderSettings(width=140_000_000, height=2)
    flat = wv.Volume(np.broadcast_to(np.uint8(0), (2, 25000, 25000)))  # 1.25e9 voxels: under 2**31
    with pytest.raises(ValueError, match=r"volume \(25000, 25000, 2\).*2500000000 bytes"):
        wv.Renderer(flat, wv.TransferFunction.preset("gray-ramp"), device="cpu")
    # What Warp can address stays allowed: big frames one at a time, a batch of one.
    wv.RenderSettings(width=11600, height=11600)
    wv.RenderSettings(width=140_000_000, height=2, pixel="uint8")


# -- 8-bit frames -------------------------------------------------------------------------
def test_save_png_takes_float_and_uint8_frames(tmp_path):
    from PIL import Image  # noqa: PLC0415

    rng = np.random.default_rng(1)
    vol = wv.Volume(rng.random((10, 11, 12)).astype(np.float32))
    r = wv.Renderer(vol, wv.TransferFunction.preset("gray-ramp"), device="cpu", width=20, height=16)
    cam = wv.Camera.orbit(vol, azimuth=30)
    bg = (0.2, 0.4, 0.6)
    f = r.render(cam)
    u = r.render(cam, pixel="uint8", background=bg)
    assert 0 < f[..., 3].mean() < 1 and len(np.unique(u)) > 20
    wv.save_png(tmp_path / "f.png", f, background=bg)
    wv.save_png(tmp_path / "u.png", u, background=bg)
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "f.png")), wv.to_uint8(wv.composite(f, bg)))
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "u.png")), u[..., :3])  # exactly the frame
    # Hand-made pixels: an opaque one, and premultiplied RGBA8 kept with its alpha.
    px = np.array([[[10, 20, 30, 255], [50, 25, 0, 100]]], np.uint8)
    wv.save_png(tmp_path / "p.png", px[:, :1], background=(1, 1, 1))
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "p.png")), [[[10, 20, 30]]])
    wv.save_png(tmp_path / "a.png", px, background=None)
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "a.png")), [[[10, 20, 30, 255], [128, 64, 0, 100]]])
    with pytest.raises(ValueError, match="uint16"):
        wv.save_png(tmp_path / "x.png", px.astype(np.uint16))


def test_a_failed_png_write_leaves_no_file(tmp_path, monkeypatch):
    from PIL import Image  # noqa: PLC0415

    def half_then_full(self, fp, *a, **k):
        Path(fp).write_bytes(b"\x89PNG half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Image.Image, "save", half_then_full)
    with pytest.raises(OSError, match="No space left"):
        wv.save_png(tmp_path / "x.png", np.zeros((2, 2, 4), np.float32))
    assert list(tmp_path.iterdir()) == []


# -- an immutable Volume ------------------------------------------------------------------
def test_volume_cannot_change_under_a_renderer_or_after_unpickling():
    vol = wv.Volume(np.arange(64, dtype=np.float32).reshape(4, 4, 4), spacing=(1, 2, 3))
    r = wv.Renderer(vol, wv.TransferFunction.preset("gray-ramp", value_range=vol.value_range), device="cpu",
                    width=8, height=8)
    before = r.render()
    with pytest.raises(dataclasses.FrozenInstanceError, match="with_data"):
        vol.data = np.zeros((4, 4, 4), np.float32)  # the renderer kept drawing the old data
    for name, value in (("spacing", (1, 1, 1)), ("origin", (0, 0, 0)), ("modality", "CT")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(vol, name, value)
    with pytest.raises(ValueError, match="read-only"):
        vol.spacing[0] = 5.0
    np.testing.assert_array_equal(r.render(), before)
    buffers = []
    inband = pickle.dumps(vol, protocol=5, buffer_callback=buffers.append)
    clones = [pickle.loads(pickle.dumps(vol, protocol=p)) for p in (2, 4, 5)]
    clones.append(pickle.loads(inband, buffers=[bytearray(b.raw()) for b in buffers]))  # writable buffers
    for clone in clones:
        assert not clone.data.flags.writeable and not clone.spacing.flags.writeable
        with pytest.raises(dataclasses.FrozenInstanceError):
            clone.data = np.zeros((4, 4, 4), np.float32)
        assert clone.value_range == (0.0, 63.0)
    vol.metadata["note"] = "metadata stays a plain dict"
    new = vol.with_data(vol.data * 2)
    assert new.value_range == (0.0, 126.0) and vol.value_range == (0.0, 63.0)
