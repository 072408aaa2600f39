"""Label maps: kernels against the float64 reference, lossless skipping of hidden labels, toggles
that upload a table and compile nothing, colour files, and the label-mode hint."""

from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, on_lut_grid, requires_data

import warpvol as wv
from warpvol.march import built_configs
from warpvol.modes.registry import SKIP_MODES
from warpvol.reference import ray_samples, render_reference

W, H = 24, 20
SKIPPING = tuple(name for name, m in SKIP_MODES.items() if m.build is not None)


def label_scene(seed, n_labels=5, shape=None):
    """A random CT-like volume, blocky random labels on its grid (a random direction matrix too),
    a transfer function on the table's grid and a random camera."""
    rng = np.random.default_rng(seed)
    shape = shape or tuple(int(n) for n in rng.integers(6, 13, size=3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    geo = dict(spacing=rng.uniform(0.6, 1.4, 3), origin=rng.uniform(-4, 4, 3), direction=q * np.sign(np.linalg.det(q)))
    ct = wv.Volume(rng.random(shape).astype(np.float32), **geo)
    coarse = rng.integers(0, n_labels, size=tuple(-(-n // 3) for n in shape))
    labels = np.kron(coarse, np.ones((3, 3, 3), dtype=np.int64))[: shape[0], : shape[1], : shape[2]]
    tf = on_lut_grid(wv.TransferFunction([(0, (1, 0, 0)), (1, (0, 0, 1))], [(0, 0.0), (0.6, 0.0), (1, 0.4)]))
    cam = wv.Camera.orbit(ct, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)),
                          zoom=float(rng.uniform(0.9, 1.5)), parallel_projection=bool(rng.integers(2)))
    lm = wv.LabelMap(wv.Volume(labels.astype(np.uint8), **geo), opacity_unit_distance=float(rng.uniform(1, 4)))
    return ct, lm, tf, cam


def sampled_labels(lm, cam, step, width=W, height=H):
    """Per pixel: the set of labels its lattice samples read (nearest voxel), and whether a sample
    sits within float32 reach of a rounding tie (kernel and reference may then read different voxels)."""
    p0, dstep, n, _ = ray_samples(lm.volume, cam, width, height, step)
    size = np.array(lm.volume.dims)
    seen = np.zeros((height, width, len(lm.table)), dtype=bool)
    tie = np.zeros((height, width), dtype=bool)
    for i in range(int(n.max(initial=0))):
        live = i < n
        p = p0 + dstep * i
        frac = np.abs((p + 0.5) - np.round(p + 0.5))
        tie |= live & np.any((frac < 2e-5) & (p > -0.5) & (p < size - 0.5), axis=-1)
        idx = np.clip(np.floor(p + 0.5).astype(int), 0, size - 1)
        lab = lm.data[idx[..., 2], idx[..., 1], idx[..., 0]]
        r, c = np.nonzero(live)
        seen[r, c, lab[live]] = True
    return seen, tie


def assert_matches(got, ref, tie, tol=1e-4):
    assert np.isfinite(got).all()
    assert tie.mean() < 0.05, "the scene puts too many samples on rounding ties to say anything"
    err = np.abs(got - ref).max(axis=-1)
    assert err[~tie].max() <= tol, f"max abs {err[~tie].max()}"


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("interpolation", ["exact", "texture"])
def test_labels_over_ct_match_reference(device, seed, interpolation):
    ct, lm, tf, cam = label_scene(seed)
    lm = lm.hide(int(seed % 4) + 1)  # one label off, so hidden labels are held to the reference too
    kw = dict(width=W, height=H, shade=bool(seed % 2))
    ref = render_reference(ct, tf, cam, labels=lm, **kw)
    assert ref[..., 3].max() > 0.5
    got = wv.render(ct, tf, cam, labels=lm, device=device, interpolation=interpolation, **kw)
    _, tie = sampled_labels(lm, cam, min(ct.spacing) / 2)
    # The texture path differs from exact trilinear by the sampler's weights (test_render's bound).
    assert_matches(got, ref, tie, 1e-4 if interpolation == "exact" or device == "cpu" else 2e-2)


@pytest.mark.parametrize("seed", range(2))
def test_labels_alone_match_reference(device, seed):
    _, lm, _, cam = label_scene(seed + 10)
    ref = render_reference(lm, None, cam, width=W, height=H)
    got = wv.render(lm, camera=cam, width=W, height=H, device=device, interpolation="exact")
    _, tie = sampled_labels(lm, cam, min(lm.volume.spacing) / 2)
    assert ref[..., 3].max() > 0.5
    assert_matches(got, ref, tie)


def test_labels_alone_look_right_by_hand(device):
    """A cube of label 2 in an empty box, seen along z in parallel projection: the pixels over
    the cube are label 2's colour with the closed-form opacity 1 - (1 - a)^(length / unit)."""
    data = np.zeros((12, 12, 12), np.uint8)
    data[3:9, 3:9, 3:9] = 2
    lm = wv.LabelMap(data, colors={2: (0.2, 0.6, 1.0, 0.3)})
    c = np.asarray(lm.volume.center)
    cam = wv.Camera(position=tuple(c + (0, 0, 40)), focal_point=tuple(c), view_up=(0, 1, 0),
                    parallel_projection=True, parallel_scale=6.0)
    img = wv.render(lm, camera=cam, width=24, height=24, device=device, step=0.5, early_termination=None)
    mid = img[12, 12]
    # Samples 0.5 mm apart whose nearest voxel is in 3..8: z in [2.5, 8.5): 12 samples.
    a = 1 - (1 - 0.3) ** (12 * 0.5)
    np.testing.assert_allclose(mid, [0.2 * a, 0.6 * a, 1.0 * a, a], atol=1e-5)
    assert img[1, 1, 3] == 0.0, "outside the cube nothing is drawn"


@pytest.mark.parametrize("seed", range(2))
def test_hidden_labels_skip_losslessly(device, seed):
    """Every skip mode with labels hidden equals skip="none", and hiding labels leaves fewer samples."""
    ct, lm, _, cam = label_scene(seed + 20, n_labels=6, shape=(20, 22, 18))
    clear = wv.TransferFunction([(0, (0, 0, 0)), (1, (1, 1, 1))], [(0, 0.0), (1, 0.0)])  # only labels show
    r = wv.Renderer(ct, clear, labels=lm.only(2), device=device, interpolation="exact", block_size=2)
    base = r.render(cam, width=W, height=H, skip="none", stats=True)
    none_steps = r.stats.mean_samples
    assert base[..., 3].max() > 0.2
    for skip in SKIPPING:
        img = r.render(cam, width=W, height=H, skip=skip, stats=True)
        assert np.abs(img - base).max() <= 1e-5, skip
        if skip == "box":  # no lookups: the samples inside the visible label's box are all taken
            assert r.stats.mean_samples <= none_steps, skip
        else:
            assert r.stats.mean_samples < none_steps, f"{skip}: hidden labels were sampled"


def test_toggling_a_label_changes_only_its_pixels_and_compiles_nothing(device):
    ct, lm, tf, cam = label_scene(3, shape=(12, 12, 12))
    r = wv.Renderer(ct, tf, labels=lm, device=device, interpolation="exact")
    before = r.render(cam, width=W, height=H)
    configs, table = set(built_configs()), r.layers._label_table
    r.set_labels(lm.hide(2))
    after = r.render(cam, width=W, height=H)
    assert set(built_configs()) == configs, "a label toggle builds no kernel"
    assert r.layers._label_table is table, "the table is uploaded into the same device array"
    seen, tie = sampled_labels(lm, cam, min(ct.spacing) / 2)
    touched = seen[..., 2] | tie
    changed = np.abs(after - before).max(axis=-1) > 1e-6
    assert changed.sum() >= 10, "hiding a label the rays cross changes the image"
    np.testing.assert_array_equal(after[~touched], before[~touched])
    ref = render_reference(ct, tf, cam, labels=lm.hide(2), width=W, height=H)
    assert_matches(after, ref, tie)
    r.set_labels(lm.recolor({1: (1.0, 1.0, 0.0, 0.8)}).show())
    assert set(built_configs()) == configs


def test_a_plain_scene_compiles_as_before():
    cfg = wv.RenderSettings().config()
    assert "label maps" in cfg.left_out() and "channels" in cfg.left_out()
    assert "labels" not in cfg.key() and "channels" not in cfg.key()
    r = wv.Renderer(np.zeros((4, 4, 4), np.float32), "gray-ramp", labels=np.ones((4, 4, 4), np.uint8))
    layered = r.config()
    assert layered.labels == "nearest" and "label maps" not in layered.left_out() and "labels=nearest" in layered.key()
    with pytest.raises(ValueError, match="cannot draw a label map; use composite"):
        r.config(blending="maximum")


def test_bad_label_maps_are_refused():
    with pytest.raises(ValueError, match=r"0\.\.65535"):
        wv.LabelMap(np.full((2, 2, 2), -1))
    with pytest.raises(ValueError, match="whole numbers"):
        wv.LabelMap(np.full((2, 2, 2), 0.5))
    with pytest.raises(ValueError, match="not on the volume's grid"):
        wv.Renderer(np.zeros((4, 4, 4), np.float32), "gray-ramp", labels=np.ones((4, 4, 5), np.uint8))
    r = wv.Renderer(np.zeros((4, 4, 4), np.float32), "gray-ramp", spacing=(2, 1, 3), labels=np.ones((4, 4, 4), np.uint8))
    np.testing.assert_array_equal(r.layers.labels.volume.spacing, r.volume.spacing)  # an array takes its grid
    with pytest.raises(ValueError, match="beyond this map's table"):
        wv.LabelMap(np.ones((2, 2, 2), np.uint8)).hide(7)
    with pytest.raises(ValueError, match="no label map"):
        wv.Renderer(np.zeros((4, 4, 4), np.float32), "gray-ramp").set_labels(np.ones((4, 4, 4), np.uint8))


def test_default_colors_are_tab20_with_transparent_background():
    lm = wv.LabelMap(np.arange(24, dtype=np.uint8).reshape(2, 3, 4))
    t = lm.table
    assert t.shape == (24, 4) and t[0, 3] == 0 and np.all(t[1:, 3] == 1)
    np.testing.assert_allclose(t[1, :3], np.array([0x1F, 0x77, 0xB4]) / 255)  # tab20's first (tab:blue)
    np.testing.assert_array_equal(t[21], t[1])  # 20 colours, then again
    assert lm.labels == tuple(range(24))


SLICER = """# Color table file labels.ctbl
# 3 values
0 background 0 0 0 0
1 tissue 128 174 128 255
4 bone with spaces 241 214 145 128
"""

ITKSNAP = '''################################################
# ITK-SnAP Label Description File
# IDX   -R-  -G-  -B-  -A--  VIS MSH  LABEL
################################################
    0     0    0    0        0  0  0    "Clear Label"
    1   255    0    0        1  1  1    "Label 1"
    2     0  255    0      0.5  0  1    "hidden one"
'''

FREESURFER = """#$Id: FreeSurferColorLUT.txt,v 1.105 2015/07/29 18:20:54 greve Exp $
0   Unknown                                 0   0   0   0
2   Left-Cerebral-White-Matter              245 245 245 0
3   Left-Cerebral-Cortex                    205 62  78  51
"""


def test_read_label_colors_slicer_itksnap_freesurfer(tmp_path):
    (tmp_path / "labels.ctbl").write_text(SLICER)
    (tmp_path / "snap.txt").write_text(ITKSNAP)
    (tmp_path / "lut.txt").write_text(FREESURFER)
    s = wv.read_label_colors(tmp_path / "labels.ctbl")
    assert s.colors == {0: (0, 0, 0, 0), 1: (128 / 255, 174 / 255, 128 / 255, 1.0),
                        4: (241 / 255, 214 / 255, 145 / 255, 128 / 255)}
    assert s.names[4] == "bone with spaces"
    k = wv.read_label_colors(tmp_path / "snap.txt")
    assert k.colors[1] == (1.0, 0.0, 0.0, 1.0) and k.colors[2] == (0.0, 1.0, 0.0, 0.0)  # VIS 0: hidden
    assert k.names == {0: "Clear Label", 1: "Label 1", 2: "hidden one"}
    f = wv.read_label_colors(tmp_path / "lut.txt")
    assert f.colors[2] == (245 / 255, 245 / 255, 245 / 255, 1.0) and f.colors[3][3] == pytest.approx(204 / 255)
    lm = wv.LabelMap(np.array([[[0, 1], [4, 4]]], np.uint8), colors=s)
    np.testing.assert_allclose(lm.table[4], s.colors[4])
    assert lm.names[1] == "tissue" and lm.table.shape == (5, 4)
    np.testing.assert_allclose(lm.table[2], wv.LabelMap(np.ones((1, 1, 3), np.uint8) * 2).table[2])  # default


def test_read_label_colors_names_the_bad_line(tmp_path):
    bad = tmp_path / "bad.ctbl"
    bad.write_text("0 background 0 0 0 0\n1 tissue 128 x 128 255\n")
    with pytest.raises(ValueError, match=r"bad.ctbl:2: green must be a whole number in 0..255, got .x."):
        wv.read_label_colors(bad)
    bad.write_text("0 background 0 0 0\n")
    with pytest.raises(ValueError, match=r"bad.ctbl:1: not a slicer colour line"):
        wv.read_label_colors(bad)
    bad.write_text("1 tissue 300 0 0 255\n")
    with pytest.raises(ValueError, match="0..255"):
        wv.read_label_colors(bad)


FS_BODY = """0   Unknown                      0   0   0   0
2   Left-Cerebral-White-Matter   245 245 245 0
3   Left-Cerebral-Cortex         205 62  78  51  1
"""


def test_freesurfer_tables_follow_freesurfers_reading_and_the_background_is_transparent(tmp_path):
    """Issue 29 item 2: FreeSurfer's 4th column is a transparency (alpha = 255 - t, its
    CTABreadASCII), an optional 7th a tissue type; label 0 is transparent in every format."""
    for header in ("#$Id: FreeSurferColorLUT.txt,v 1.105 2015/07/29 18:20:54 greve Exp $\n",
                   "#No. Label Name:                R   G   B   A\n"):
        (tmp_path / "lut.txt").write_text(header + FS_BODY)
        f = wv.read_label_colors(tmp_path / "lut.txt")
        assert f.colors[0][3] == 0.0, "the background (FreeSurfer's 'Unknown', t = 0) is not an opaque black box"
        assert f.format == "freesurfer"
        assert f.colors[2] == (245 / 255, 245 / 255, 245 / 255, 1.0)
        assert f.colors[3] == (205 / 255, 62 / 255, 78 / 255, pytest.approx(1 - 51 / 255))  # tissue type ignored
        assert f.names[3] == "Left-Cerebral-Cortex"
    assert wv.read_label_colors(tmp_path / "lut.txt", background=None).colors[0][3] == 1.0  # FreeSurfer's own reading
    (tmp_path / "FreeSurferColorLUT.txt").write_text(FS_BODY)  # no header: its name says it
    assert wv.read_label_colors(tmp_path / "FreeSurferColorLUT.txt").colors[2][3] == 1.0
    (tmp_path / "s.ctbl").write_text("0 Background 10 20 30 255\n1 bone 241 214 145 255\n")  # Slicer: opacity
    s = wv.read_label_colors(tmp_path / "s.ctbl")
    assert s.format == "slicer" and s.colors[0] == (10 / 255, 20 / 255, 30 / 255, 0.0) and s.colors[1][3] == 1.0
    (tmp_path / "k.txt").write_text('0 0 0 0 1 1 1 "Clear Label"\n1 255 0 0 1 1 1 "L"\n')
    assert wv.read_label_colors(tmp_path / "k.txt").colors[0][3] == 0.0
    (tmp_path / "k.txt").write_text(ITKSNAP + "    3   9 9 9   1 1 1  unquoted\n")  # its header names the format
    with pytest.raises(ValueError, match=r"k.txt:8: not an ITK-SNAP label line"):
        wv.read_label_colors(tmp_path / "k.txt")


def test_a_colour_table_of_unknown_format_is_refused_not_guessed(tmp_path):
    """Issue 29 item 2: without a header or a telling name, Slicer (opacity) and FreeSurfer
    (transparency) read opposite; the file, the line and the fix are named."""
    (tmp_path / "lut.txt").write_text("# my labels\n" + FS_BODY.replace("  1\n", "\n"))
    with pytest.raises(ValueError, match=r"lut.txt:2: cannot tell whether this colour table is 3D Slicer's or "
                                         r"FreeSurfer's.*format='freesurfer'.*--label-colors-format"):
        wv.read_label_colors(tmp_path / "lut.txt")
    assert wv.read_label_colors(tmp_path / "lut.txt", "freesurfer").colors[2][3] == 1.0
    assert wv.read_label_colors(tmp_path / "lut.txt", "slicer").colors[2][3] == 0.0
    from warpvol import cli

    np.save(tmp_path / "seg.npy", np.ones((4, 4, 4), np.uint8))
    base = [str(tmp_path / "seg.npy"), "--as-labels", "--label-colors", str(tmp_path / "lut.txt"), "--size", "8", "8",
            "--device", "cpu", "-o", str(tmp_path / "o.png")]
    assert cli.main(["render", *base]) == 2
    assert cli.main(["render", *base, "--label-colors-format", "freesurfer"]) == 0


@pytest.mark.parametrize("line, what", [("1 a inf 0 0 255", "red"), ("1 a 0 0 0 1e999", "the opacity"),
                                        ("1 a nan 0 0 255", "red"), ("1 a 12.5 0 0 255", "red"),
                                        ("99999999999999999999999 a 0 0 0 255", "the label")])
def test_a_bad_number_in_a_colour_file_names_the_file_and_line(tmp_path, line, what):
    """Issue 29 item 11: inf, NaN or a fraction gave a bare OverflowError or was truncated."""
    (tmp_path / "c.ctbl").write_text("0 background 0 0 0 0\n" + line + "\n")
    with pytest.raises(ValueError, match=rf"c.ctbl:2: {what} must be a whole number in 0\.\.\d+, got"):
        wv.read_label_colors(tmp_path / "c.ctbl")
    (tmp_path / "k.txt").write_text('1 255 0 0 1e5e5 1 1 "L"\n')
    with pytest.raises(ValueError, match=r"k.txt:1: the opacity A must be a number in 0..1, got '1e5e5'"):
        wv.read_label_colors(tmp_path / "k.txt")


@pytest.mark.parametrize("origin", [0.0, 1e5, -3e6])
def test_the_grid_check_is_in_voxels_whatever_the_origin(origin):
    """Issue 29 item 8: np.allclose's relative tolerance let a label map 0.9 voxel off pass at an
    origin of 1e5 mm. The tolerance is 1e-3 voxel, absolute, whatever the origin."""
    from warpvol.scene.labels import as_label_map

    sp = np.array([0.5, 0.8, 1.2])
    ct = wv.Volume(np.zeros((6, 5, 4), np.float32), spacing=sp, origin=(origin, origin, origin))
    def seg(**kw):
        return wv.Volume(np.ones((6, 5, 4), np.uint8), **{"spacing": sp, "origin": ct.origin, **kw})

    for shift in (0.9, 0.01):
        with pytest.raises(ValueError, match=rf"not on the volume's grid.*up to {shift:g} voxel apart"):
            as_label_map(seg(origin=ct.origin + np.array([0.0, shift * sp[1], 0.0])), ct)
    with pytest.raises(ValueError, match="up to 0.0[0-9]+ voxel apart"):  # 1 % more spacing: 3 voxels * 1 %
        as_label_map(seg(spacing=sp * np.array([1.0, 1.0, 1.01])), ct)
    a = np.radians(2.0)  # a 2° turn about z moves the far corner by about 0.25 voxel
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    with pytest.raises(ValueError, match="voxel apart"):
        as_label_map(seg(direction=rot), ct)
    ok = as_label_map(seg(origin=ct.origin + sp * 1e-4), ct)  # float32 rounding of a header: accepted
    assert ok.volume.shape == ct.shape


def test_label_maps_load_from_nifti(tmp_path):
    nib = pytest.importorskip("nibabel")
    data = np.zeros((6, 5, 4), np.int16)  # nibabel (x, y, z)
    data[1:4, 1:3, 1:3] = 3
    nib.save(nib.Nifti1Image(data, np.diag([2.0, 1.5, 1.0, 1.0])), tmp_path / "seg.nii.gz")
    lm = wv.LabelMap(tmp_path / "seg.nii.gz")
    assert lm.volume.data.dtype == np.uint16 and lm.labels == (0, 3) and lm.volume.dims == (6, 5, 4)


def test_integer_volumes_with_few_values_look_like_labels():
    rng = np.random.default_rng(0)
    assert wv.looks_like_labels(rng.integers(0, 12, (20, 20, 20)).astype(np.uint8))
    assert not wv.looks_like_labels(rng.integers(0, 4000, (20, 20, 20)).astype(np.int16))  # a CT
    assert not wv.looks_like_labels(rng.random((20, 20, 20)).astype(np.float32))
    assert not wv.looks_like_labels(np.zeros((4, 4, 4), np.uint8))  # one value: nothing to label


def test_cli_offers_and_draws_label_maps(tmp_path, capsys):
    from PIL import Image

    from warpvol import cli

    seg = np.zeros((10, 10, 10), np.uint8)
    seg[2:8, 2:8, 2:8] = 1
    seg[4:6, 4:6, 4:9] = 2
    np.save(tmp_path / "seg.npy", seg)
    (tmp_path / "colors.ctbl").write_text("1 skin 255 0 0 255\n2 core 0 0 255 255\n")
    base = ["--size", "16", "16", "--device", "cpu"]
    assert cli.main(["render", str(tmp_path / "seg.npy"), "-o", str(tmp_path / "plain.png"), *base]) == 0
    assert "looks like a label map; --as-labels" in capsys.readouterr().err
    assert cli.main(["render", str(tmp_path / "seg.npy"), "--as-labels", "--label-colors", str(tmp_path / "colors.ctbl"),
                     "-o", str(tmp_path / "labels.png"), *base]) == 0
    assert "looks like" not in capsys.readouterr().err
    img = np.asarray(Image.open(tmp_path / "labels.png").convert("RGB"), dtype=int)
    assert img[8, 8, 0] > 200 and img[8, 8, 1:].max() < 30, "label 1 (red) faces the camera"
    ct = np.full((10, 10, 10), -1000, np.int16)
    np.save(tmp_path / "ct.npy", ct)
    assert cli.main(["render", str(tmp_path / "ct.npy"), "--labels", str(tmp_path / "seg.npy"),
                     "-o", str(tmp_path / "overlay.png"), *base]) == 0
    over = np.asarray(Image.open(tmp_path / "overlay.png").convert("RGB"), dtype=int)
    np.testing.assert_array_equal(over[8, 8], wv.to_uint8(wv.render(wv.LabelMap(seg), width=16, height=16,
                                                                    device="cpu"))[8, 8, :3])
    assert cli.main(["render", str(tmp_path / "ct.npy"), "--label-colors", str(tmp_path / "colors.ctbl"),
                     "-o", str(tmp_path / "x.png"), *base]) == 2
    assert "add --labels PATH or --as-labels" in capsys.readouterr().err


def smooth_ties(lm, cam, step, width=W, height=H, eps=1e-4):
    """Pixels with a sample where the two largest interpolated label weights lie within ``eps``
    (float32 and float64 may pick different labels there)."""
    p0, dstep, n, _ = ray_samples(lm.volume, cam, width, height, step)
    data = lm.data.astype(np.int64)
    nz, ny, nx = data.shape
    tie = np.zeros((height, width), dtype=bool)
    for i in range(int(n.max(initial=0))):
        live = i < n
        p = (p0 + dstep * i)[live]
        corners, weights = [], []
        for c in range(8):
            d = [(c >> a) & 1 for a in range(3)]
            idx, w = [], np.ones(len(p))
            for a, size in enumerate((nx, ny, nz)):
                x = np.clip(p[:, a], 0, size - 1)
                i0 = np.minimum(np.floor(x).astype(int), max(size - 2, 0))
                f = x - i0
                idx.append(np.minimum(i0 + d[a], size - 1))
                w = w * (f if d[a] else 1 - f)
            corners.append(data[idx[2], idx[1], idx[0]])
            weights.append(w)
        corners, weights = np.stack(corners), np.stack(weights)
        totals = np.stack([np.sum(weights * (corners == corners[c]), axis=0) for c in range(8)])
        winner = corners[np.argmax(totals, axis=0), np.arange(len(p))]
        best = totals.max(axis=0)
        other = np.max(np.where(corners != winner, totals, -1), axis=0)  # the runner-up label's weight
        r, c = np.nonzero(live)
        tie[r, c] |= (best - other) < eps
    return tie


@pytest.mark.parametrize("seed", range(2))
def test_smooth_labels_match_reference(device, seed):
    ct, lm, tf, cam = label_scene(seed + 30)
    lm = lm.with_sampling("smooth")
    ref = render_reference(ct, tf, cam, labels=lm, width=W, height=H)
    got = wv.render(ct, tf, cam, labels=lm, width=W, height=H, device=device, interpolation="exact")
    assert wv.Renderer(ct, tf, labels=lm).config().labels == "smooth"
    tie = smooth_ties(lm, cam, min(ct.spacing) / 2)
    assert_matches(got, ref, tie)
    nearest = render_reference(ct, tf, cam, labels=lm.with_sampling("nearest"), width=W, height=H)
    assert np.abs(nearest - ref).max() > 0.05, "smooth boundaries are not the voxel faces"


def test_label_maps_load_from_nrrd(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    data = np.zeros((5, 6, 7), np.uint8)  # pynrrd (x, y, z) with index_order="F"
    data[1:3, 2:5, 3:6] = 4
    nrrd.write(str(tmp_path / "seg.nrrd"), data, {"space": "left-posterior-superior",
                                                  "space directions": np.diag([1.0, 2.0, 0.5]),
                                                  "space origin": [0.0, 0.0, 0.0]})
    lm = wv.LabelMap(tmp_path / "seg.nrrd")
    assert lm.labels == (0, 4) and lm.volume.dims == (5, 6, 7)
    np.testing.assert_allclose(lm.volume.spacing, (1.0, 2.0, 0.5))


def _frog():
    """PyVista's frog tissue segmentation (500×470×136, labels 0-29): the shared data's copy, else
    the one PyVista ships in ``pyvista/examples``."""
    shared = DATA / "volumes" / "frog_tissues.vti"
    if shared.exists():
        return shared
    try:
        import pyvista.examples as pve
    except ImportError:
        return shared
    return Path(pve.__file__).parent / "frog_tissues.vti"


FROG = _frog()


@pytest.mark.slow
@requires_data(FROG)
def test_frog_tissues_render_with_labels_and_skip_losslessly(device):
    """The issue's example: frog_tissues.vti renders one colour per tissue, not a blur; hiding the
    skeleton (13) changes the image and skipping stays lossless."""
    lm = wv.LabelMap(FROG)
    assert wv.looks_like_labels(lm.volume) and len(lm.labels) == 26 and len(lm.table) == 30
    cam = wv.Camera.orbit(lm.volume, elevation=89)
    r = wv.Renderer(lm, device=device)
    img = r.render(cam, width=48, height=40)
    colours = {tuple(c) for c in np.round(img[..., :3][img[..., 3] > 0.99] / img[..., 3:][img[..., 3] > 0.99], 1)}
    assert img[..., 3].max() > 0.99 and len(colours) > 5, "several tissues, each its own colour"
    r.set_labels(lm.hide(13))
    hidden = r.render(cam, width=48, height=40)
    assert np.abs(hidden - img).max() > 0.2
    np.testing.assert_allclose(hidden, r.render(cam, width=48, height=40, skip="none"), atol=1e-5)


def test_the_default_transfer_function_offers_the_label_mode(caplog):
    import logging

    seg = wv.Volume(np.random.default_rng(1).integers(0, 6, (8, 8, 8)).astype(np.uint8))
    with caplog.at_level(logging.INFO, logger="warpvol"):
        wv.TransferFunction.default_for(seg)
    assert any("looks like a label map: wv.LabelMap" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="warpvol"):
        wv.TransferFunction.default_for(wv.Volume(np.random.default_rng(1).random((8, 8, 8)).astype(np.float32)))
    assert not any("label map" in r.getMessage() for r in caplog.records)


def test_a_new_opacity_unit_reaches_the_kernel_and_copies_keep_colours(device):
    ct, lm, tf, cam = label_scene(4, shape=(10, 10, 10))
    lm = lm.recolor({1: (0.3, 0.9, 0.2, 0.4)}).hide(3)
    copy = wv.LabelMap(lm, opacity_unit_distance=7.0)
    np.testing.assert_array_equal(copy.table, lm.table)
    assert copy.hidden == lm.hidden and copy.data is lm.data
    r = wv.Renderer(ct, tf, labels=lm, device=device, interpolation="exact")
    r.render(cam, width=W, height=H)
    r.set_labels(copy)
    got = r.render(cam, width=W, height=H)
    ref = render_reference(ct, tf, cam, labels=copy, width=W, height=H)
    _, tie = sampled_labels(copy, cam, min(ct.spacing) / 2)
    assert_matches(got, ref, tie)


def test_labels_with_a_clip_plane_and_a_mesh_match_reference(device):
    """The scene features of issue #23 together: a label map over a CT, cut by a plane, with an
    opaque tetrahedron inside, against the float64 reference (which clips and meshes its own way)."""
    ct, lm, tf, cam = label_scene(1)
    c = np.asarray(ct.center)
    mesh = wv.Mesh(c + np.array([[0, 0, 0], [3, 0, 0], [0, 3, 0], [0, 0, 3.0]]),
                   np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]), color=(1, 1, 0))
    kw = dict(width=W, height=H, clip_planes=[(tuple(c), (-1, 0.2, 0))], meshes=[mesh])
    ref = render_reference(ct, tf, cam, labels=lm, **kw)
    got = wv.render(ct, tf, cam, labels=lm, device=device, interpolation="exact", **kw)
    _, tie = sampled_labels(lm, cam, min(ct.spacing) / 2)
    assert_matches(got, ref, tie)
    plain = render_reference(ct, tf, cam, labels=lm, width=W, height=H)
    assert np.abs(plain - ref).max() > 0.1, "the plane and the mesh change the picture"
