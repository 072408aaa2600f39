"""Movies on the CPU: ``warpvol orbit`` and :func:`warpvol.write_orbit` write small MP4 / MOV /
WebM / GIF files that read back with the asked frame count, size and frame rate, show the
rendered frames, and refuse bad outputs before rendering anything."""

import numpy as np
import pytest

import warpvol as wv
from warpvol.cli import main, sample_path
from warpvol.movie import MOVIE_FORMATS, gif_durations, orbit_cameras, write_movie, write_orbit

imageio = pytest.importorskip("imageio")
import imageio.v2 as iio2  # noqa: E402
import imageio.v3 as iio  # noqa: E402

W, H, N = 32, 24, 5
# Mean |decoded - rendered| per channel, 0..255: GIF's palette is exact on these few colours;
# yuv420p halves the chroma resolution and the encoders are lossy (measured ~2-3 at 32x24).
TOLERANCE = {".gif": 1.0, ".mp4": 6.0, ".mov": 6.0, ".webm": 6.0}


@pytest.fixture(scope="module")
def volume():
    return wv.load(sample_path(), progress=False)


@pytest.fixture(scope="module")
def expected(volume):
    """The N orbit frames as rendered, (N, H, W, 3) uint8 on black."""
    r = wv.Renderer(volume, device="cpu", width=W, height=H, pixel="uint8")
    return np.stack([r.render(c)[..., :3] for c in orbit_cameras(volume, N, elevation=15.0)])


def read_movie(path):
    """(frames (n, H, W, 3) uint8, fps) as a player would see them."""
    if path.suffix == ".gif":
        frames = iio.imread(path, index=None, plugin="pillow", mode="RGB")
        meta = iio.immeta(path, plugin="pillow")
        assert meta["loop"] == 0  # loops forever
        return frames, 1000.0 * len(frames) / sum(gif_times(path))
    with iio2.get_reader(path, format="FFMPEG") as reader:
        fps = reader.get_meta_data()["fps"]
        return np.stack(list(reader.iter_data())), fps


def check_movie(path, expected, fps=30.0):
    frames, got_fps = read_movie(path)
    assert frames.shape == (N, H, W, 3)
    if path.suffix == ".gif":  # whole centiseconds: the playing time is within half of one of N / fps
        assert abs(1000.0 * N / got_fps - 1000.0 * N / fps) <= 5.0 + 1e-9
    else:
        assert got_fps == pytest.approx(fps)
    assert all(f.max() > 100 and f.std() > 10 for f in frames), "a frame is blank"
    steps = [np.abs(np.diff(frames[i:i + 2].astype(np.int16), axis=0)).mean() for i in range(N - 1)]
    assert min(steps) > 2.0, f"consecutive frames barely differ: {steps}"  # the camera moves
    err = np.abs(frames.astype(np.int16) - expected).mean(axis=(1, 2, 3))
    assert err.max() < TOLERANCE[path.suffix], f"frames differ from the renders by {err}"


def cli(*args):
    argv = ["orbit", *args, "--frames", N, "--size", W, H, "--device", "cpu", "--no-progress"]
    return main([str(a) for a in argv])


@pytest.mark.parametrize("suffix", sorted(MOVIE_FORMATS))
def test_cli_writes_a_readable_movie(tmp_path, expected, suffix, capsys):
    out = tmp_path / f"orbit{suffix}"
    assert cli("-o", out) == 0
    check_movie(out, expected)
    assert f"wrote {out.resolve()}" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no partial file left


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_write_orbit_from_a_volume(tmp_path, volume, expected, suffix):
    out = write_orbit(volume, tmp_path / f"o{suffix}", frames=N, fps=12, device="cpu", progress=False,
                      width=W, height=H)
    assert out == tmp_path / f"o{suffix}"
    check_movie(out, expected, fps=12)


def test_write_orbit_reuses_a_renderer_and_its_settings(tmp_path, volume, expected):
    r = wv.Renderer(volume, device="cpu", width=W, height=H)  # float32 by default: write_orbit asks uint8
    check_movie(write_orbit(r, tmp_path / "o.mp4", frames=N, progress=False), expected)
    white = write_orbit(r, tmp_path / "w.gif", frames=N, progress=False, background="white")
    frames, _ = read_movie(white)
    assert (frames[:, 0, 0] == 255).all()  # the corner is background
    with pytest.raises(ValueError, match="Renderer itself"):
        write_orbit(r, tmp_path / "x.mp4", "ct-skin", frames=N)


@pytest.mark.parametrize("name", ["orbit.avi", "orbit.png", "orbit", "orbit.mp4.txt"])
def test_bad_suffix_is_refused_listing_the_valid_ones(tmp_path, volume, name, monkeypatch, capsys):
    listed = ".gif, .mov, .mp4, .webm"

    def no_render(*a, **k):
        raise AssertionError("rendered before refusing the output")

    monkeypatch.setattr(wv.Renderer, "render_many", no_render)
    assert cli("-o", tmp_path / name) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("warpvol: error: ") and "\n" not in err and listed in err
    with pytest.raises(ValueError, match=f"valid suffixes are {listed}"):
        write_orbit(volume, tmp_path / name, frames=N, device="cpu", width=W, height=H)
    with pytest.raises(ValueError, match=listed):
        write_movie(tmp_path / name, iter([np.zeros((H, W, 3), np.uint8)]), progress=False)
    assert list(tmp_path.iterdir()) == []


def test_missing_output_folder_is_refused(tmp_path, volume, capsys):
    missing = tmp_path / "no" / "such"
    assert cli("-o", missing / "orbit.mp4") == 2
    assert "warpvol: error: output folder" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_orbit(volume, missing / "orbit.gif", frames=N, device="cpu", width=W, height=H)
    assert not missing.exists()


def test_odd_sizes_refused_for_video_but_not_gif(tmp_path, volume, capsys):
    assert main(["orbit", "-o", str(tmp_path / "o.mp4"), "--size", "33", "24", "--frames", "2"]) == 2
    assert "even width and height" in capsys.readouterr().err
    out = write_orbit(volume, tmp_path / "o.gif", frames=2, device="cpu", progress=False, width=33, height=25)
    assert read_movie(out)[0].shape == (2, 25, 33, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.gif"]


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_write_movie_copies_a_reused_buffer(tmp_path, suffix):
    """render_many(reuse_buffers=True) yields one buffer over and over; each frame must be kept.

    End to end: this checks what lands in the file, not which layer (ours or imageio's) copies.
    """
    buf = np.zeros((H, W, 4), np.uint8)

    def frames():
        for k in range(N):
            buf[..., :3] = 40 * k + 20
            buf[..., 3] = 255
            yield buf

    out = write_movie(tmp_path / f"m{suffix}", frames(), fps=10, progress=False)
    levels = read_movie(out)[0].reshape(N, -1).mean(axis=1)
    np.testing.assert_allclose(levels, 40 * np.arange(N) + 20, atol=3)


def test_gif_keeps_the_playing_time_of_identical_frames(tmp_path):
    """Pillow merges identical consecutive frames (documented in write_movie): time is kept."""
    grey = [np.full((H, W, 3), v, np.uint8) for v in (50, 50, 50, 90)]
    out = write_movie(tmp_path / "m.gif", grey, fps=10, progress=False)
    from PIL import Image  # noqa: PLC0415

    with Image.open(out) as im:
        assert im.n_frames == 2
    assert sum(gif_times(out)) == 400


def test_write_movie_failure_leaves_no_file_and_keeps_the_old_one(tmp_path):
    old = tmp_path / "m.mp4"
    old.write_bytes(b"previous movie")

    def frames():
        yield np.zeros((H, W, 3), np.uint8)
        yield np.zeros((H, W, 3), np.uint8)
        raise RuntimeError("render failed")

    with pytest.raises(RuntimeError, match="render failed"):
        write_movie(old, frames(), progress=False)
    assert old.read_bytes() == b"previous movie"
    assert [p.name for p in tmp_path.iterdir()] == ["m.mp4"]


def test_write_movie_refuses_bad_frames(tmp_path):
    with pytest.raises(ValueError, match="no frames"):
        write_movie(tmp_path / "m.gif", [], progress=False)
    with pytest.raises(ValueError, match="uint8"):
        write_movie(tmp_path / "m.gif", [np.zeros((H, W, 4), np.float32)], progress=False)
    with pytest.raises(ValueError, match="like the first"):
        write_movie(tmp_path / "m.gif", [np.zeros((H, W, 3), np.uint8), np.zeros((H, W + 2, 3), np.uint8)],
                    progress=False)
    with pytest.raises(ValueError, match="fps"):
        write_movie(tmp_path / "m.gif", [np.zeros((H, W, 3), np.uint8)], fps=0, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_write_orbit_refuses_bad_arguments_before_rendering(tmp_path, volume):
    with pytest.raises(ValueError, match="uint8"):
        write_orbit(volume, tmp_path / "o.gif", frames=N, pixel="float32")
    with pytest.raises(ValueError, match="frames must be a positive integer"):
        write_orbit(volume, tmp_path / "o.gif", frames=0, device="cpu")
    with pytest.raises(TypeError, match="write_orbit takes a warpvol.Volume, a path .* got object"):
        write_orbit(object(), tmp_path / "o.gif", frames=N)
    with pytest.raises(TypeError, match="unknown render setting"):
        write_orbit(volume, tmp_path / "o.gif", frames=N, widht=W)
    assert list(tmp_path.iterdir()) == []


def gif_times(path) -> list[int]:
    """Each frame's delay in ms as stored (the Graphic Control Extension's centiseconds x 10)."""
    from PIL import Image  # noqa: PLC0415

    with Image.open(path) as im:
        return [(im.seek(i), im.info["duration"])[1] for i in range(im.n_frames)]


@pytest.mark.parametrize("fps", [30, 24, 12, 50, 7.5])
def test_a_gif_plays_at_its_fps(tmp_path, fps):
    """Issue #29 item 12: 30 fps used to store 30 ms a frame (33.3 fps). GIF delays are whole
    centiseconds, so they alternate (30, 40, 30 ms) and the movie lasts frames / fps."""
    n = 30
    levels = [np.full((H, W, 3), v, np.uint8) for v in range(0, 8 * n, 8)]  # every frame differs
    times = gif_times(write_movie(tmp_path / "m.gif", levels, fps=fps, progress=False))
    assert len(times) == n and all(t % 10 == 0 and t >= 20 for t in times)
    for k in range(1, n + 1):  # after any frame the movie is within 5 ms (half a centisecond) of k / fps
        assert abs(sum(times[:k]) - 1000.0 * k / fps) <= 5.0 + 1e-9, (k, times)
    assert gif_durations(30, 6) == [30, 40, 30, 30, 40, 30]  # ends at round(100 k / 30) cs


def test_a_gif_faster_than_browsers_play_is_refused(tmp_path):
    with pytest.raises(ValueError, match="fps must be at most 50 for a GIF, got 60: browsers play"):
        write_movie(tmp_path / "m.gif", [np.zeros((H, W, 3), np.uint8)], fps=60, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_write_orbit_takes_an_array_as_render_does(tmp_path):
    from PIL import Image

    data = np.zeros((8, 10, 12), np.float32)
    data[2:6, 3:7, 4:8] = 1.0
    path = write_orbit(data, tmp_path / "a.gif", frames=3, width=16, height=16, device="cpu", progress=False)
    with Image.open(path) as im:
        assert im.n_frames == 3 and im.size == (16, 16)
