"""Every example runs headless at a small size on the CPU and writes a PNG worth looking at."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))
W, H = 48, 40


def run_example(script, out, *extra):
    env = dict(os.environ, PYTHONPATH=str(script.parents[1]) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run(
        [sys.executable, str(script), "--headless", "--device", "cpu", "--size", str(W), str(H), "--output",
         str(out), *extra],
        capture_output=True, text=True, timeout=600, env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert str(out.resolve()) in proc.stdout, "an example prints the path of the PNG it wrote"
    return np.asarray(Image.open(out).convert("RGB"), dtype=np.int16)


@pytest.mark.slow
@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.stem)
def test_example_runs_headless(script, tmp_path):
    if script.stem == "distributed_orbit":
        pytest.importorskip("distributed", reason="needs the distributed extra")
    img = run_example(script, tmp_path / f"{script.stem}.png")
    assert img.std() > 2, "the image is not blank"


@pytest.mark.slow
def test_orbit_contact_sheet_holds_distinct_frames(tmp_path):
    script = next(p for p in EXAMPLES if p.stem == "orbit")
    sheet = run_example(script, tmp_path / "orbit.png", "--frames", "4")
    tiles = [sheet[r * H:(r + 1) * H, c * W:(c + 1) * W] for r in range(2) for c in range(2)]
    for i, t in enumerate(tiles):
        assert t.std() > 2, f"frame {i} is blank"
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.abs(tiles[i] - tiles[j]).mean() > 0.5, f"frames {i} and {j} are the same image"


@pytest.mark.slow
def test_labels_example_hides_a_label_in_the_right_tile(tmp_path):
    """Left: the CT with labels 1-3 over it; right: label 2 (soft tissue, red) switched off by a
    table upload. The right tile holds less red than the left and is otherwise the same scene."""
    script = next(p for p in EXAMPLES if p.stem == "labels")
    img = run_example(script, tmp_path / "labels.png")
    left, right = img[:, :W], img[:, W:]
    assert left.std() > 2 and right.std() > 2

    def redness(tile):
        return np.clip(tile[..., 0] - tile[..., 1:].max(axis=-1), 0, None).sum()

    assert redness(right) < 0.8 * redness(left)
    assert np.abs(left - right).mean() > 0.2


@pytest.mark.slow
def test_channels_example_shows_both_channels(tmp_path):
    script = next(p for p in EXAMPLES if p.stem == "channels")
    img = run_example(script, tmp_path / "channels.png")
    for tile in (img[:, :W], img[:, W:]):
        r, g, b = tile[..., 0], tile[..., 1], tile[..., 2]
        assert ((g > r + 20) & (g > b + 20)).sum() > 5, "green channel"
        assert ((r > g + 20) & (b > g + 20)).sum() > 5, "magenta channel"
def test_stream_dicom_converges_and_ends_sharp(tmp_path):
    """The streamed example (issue #20): its strip ends with the converged frame, reached in at most
    three frames, and the first frame (the coarsest level only) is not the last."""
    pytest.importorskip("zarr")
    script = next(p for p in EXAMPLES if p.stem == "stream_dicom")
    out = tmp_path / "stream.png"
    env = dict(os.environ, PYTHONPATH=str(script.parents[1]) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, str(script), "--headless", "--device", "cpu", "--size", str(W), str(H),
                           "--output", str(out)], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert str(out.resolve()) in proc.stdout
    frames = int(proc.stdout.split("converged after ")[1].split()[0])
    assert 1 <= frames <= 3
    strip = np.asarray(Image.open(out).convert("RGB"), dtype=np.int16)
    assert strip.shape[1] == frames * W
    last = strip[:, -W:]
    assert last.std() > 2
    if frames > 1:
        assert np.abs(strip[:, :W] - last).mean() > 0.5


def test_clip_example_cuts_the_right_half_away(tmp_path):
    """examples/clip.py: [plain | plane keeping x <= centre | box]. The plane removes the patient's
    left, the image's right: that half of the second tile goes (nearly) dark, the other stays."""
    script = next(p for p in EXAMPLES if p.stem == "clip")
    img = run_example(script, tmp_path / "clip.png").mean(axis=-1)
    plain, cut, box = (img[:, i * W:(i + 1) * W] for i in range(3))
    half = W // 2
    assert plain[:, half + 4:].mean() > 5 and cut[:, half + 4:].mean() < 0.2 * plain[:, half + 4:].mean()
    assert cut[:, :half - 4].mean() > 0.5 * plain[:, :half - 4].mean()
    assert box.std() > 2 and np.abs(box - plain).mean() > 2


@pytest.mark.slow
def test_slices_example_shows_four_views_two_ways(tmp_path):
    """examples/slices.py: a row of grey (window) slices over a row through the transfer function."""
    script = next(p for p in EXAMPLES if p.stem == "slices")
    img = run_example(script, tmp_path / "slices.png")
    assert img.shape == (2 * H, 4 * W, 3)
    tiles = [img[r * H:(r + 1) * H, c * W:(c + 1) * W] for r in range(2) for c in range(4)]
    for i, t in enumerate(tiles):
        assert t.std() > 2, f"tile {i} is blank"
    grey, colour = np.concatenate(tiles[:4], axis=1), np.concatenate(tiles[4:], axis=1)
    assert np.abs(grey[..., 0] - grey[..., 2]).max() <= 1  # grey levels
    assert np.abs(colour[..., 0] - colour[..., 2]).mean() > 5  # the ct-bone colours


@pytest.mark.slow
def test_mesh_example_shows_the_meshes_in_the_volume(tmp_path):
    """examples/mesh.py: [volume | + red target and blue path | skull mesh + path]."""
    script = next(p for p in EXAMPLES if p.stem == "mesh")
    img = run_example(script, tmp_path / "mesh.png")
    plain, meshes, skull = (img[:, i * W:(i + 1) * W] for i in range(3))

    def red(t):
        return int(np.sum((t[..., 0] > 2 * t[..., 1] + 20) & (t[..., 0] > 60)))

    def blue(t):
        return int(np.sum((t[..., 2] > t[..., 0] + 40) & (t[..., 2] > 80)))

    assert red(meshes) > 3 and red(plain) == 0, (red(meshes), red(plain))
    assert blue(meshes) > 3 and blue(skull) > 3 and blue(plain) == 0
    assert np.abs(skull - plain).mean() > 5  # the opaque skull mesh
