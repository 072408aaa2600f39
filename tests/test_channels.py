"""Several channels in one ray: kernels against the float64 reference for every combine and the
blendings that take channels, lossless skipping on the union of the channels' occupancy."""

import numpy as np
import pytest
from conftest import on_lut_grid

import warpvol as wv
from warpvol.modes.registry import BLEND_MODES, SKIP_MODES
from warpvol.reference import render_reference

W, H = 24, 20
SKIPPING = tuple(name for name, m in SKIP_MODES.items() if m.build is not None)
COLORS = [(1, 0, 1), (0, 1, 0), (0, 0.5, 1), (1, 0.8, 0)]


def channel_scene(seed, n, *, sparse=False, shape=None):
    """``n`` random channels on one random grid, each with its own table (own domain and
    opacity unit), and a random camera. ``sparse``: blobs in empty space, for skipping."""
    rng = np.random.default_rng(seed)
    shape = shape or tuple(int(s) for s in rng.integers(6, 12, size=3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    geo = dict(spacing=rng.uniform(0.6, 1.4, 3), origin=rng.uniform(-4, 4, 3), direction=q * np.sign(np.linalg.det(q)))
    vols, tfs = [], []
    z, y, x = np.indices(shape)
    for k in range(n):
        scale = float(rng.uniform(1, 50))
        if sparse:
            c = rng.uniform(0.2, 0.8, 3) * shape
            data = np.exp(-((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / (2 * 2.5**2)) * scale
        else:
            data = rng.random(shape) * scale
        vols.append(wv.Volume(data.astype(np.float32), **geo))
        cut = float(rng.uniform(0.2, 0.6)) * scale
        tfs.append(on_lut_grid(wv.TransferFunction(
            [(0, (0, 0, 0)), (scale, COLORS[k])], [(0, 0.0), (cut, 0.0), (scale, float(rng.uniform(0.3, 0.9)))],
            opacity_unit_distance=float(rng.uniform(0.5, 2)))))
    cam = wv.Camera.orbit(vols[0], azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)),
                          zoom=float(rng.uniform(0.9, 1.5)), parallel_projection=bool(rng.integers(2)))
    return vols, tfs, cam


# Every combine with composite and maximum, each at another channel count (a kernel each, so
# not the full product); minimum once.
CASES = [("composite", c, n) for c, n in zip(wv.COMBINES, (2, 3, 4))] + \
        [("maximum", c, n) for c, n in zip(wv.COMBINES, (4, 2, 3))] + [("minimum", "additive", 2)]


@pytest.mark.parametrize(("blending", "combine", "n"), CASES)
def test_channels_match_reference(device, n, combine, blending):
    vols, tfs, cam = channel_scene(n * 7 + len(combine), n)
    chs = wv.Channels(vols, tfs, combine=combine)
    if blending == "minimum":  # the minimum projection sees low values: mirror the ramps
        tfs = [on_lut_grid(wv.TransferFunction([(lo, (0, 0, 0)), (hi, (1, 1, 1))], [(lo, 0.7), (hi, 0.0)]))
               for lo, hi in (tf.domain for tf in tfs)]
        chs = chs.with_tfs(tfs)
    ref = render_reference(chs, None, cam, width=W, height=H, blending=blending, shade=blending == "composite")
    assert ref[..., 3].max() > 0.3 and ref[..., :3].max() > 0.1
    got = wv.render(chs, camera=cam, width=W, height=H, blending=blending, device=device, interpolation="exact",
                    shade=blending == "composite")
    assert np.abs(got - ref).max() <= 1e-4


def test_each_channel_counts():
    """Two channels: the image differs from channel 0 alone, and for every combine."""
    vols, tfs, cam = channel_scene(1, 2)
    one = wv.render(vols[0], tfs[0], cam, width=W, height=H)
    imgs = {c: wv.render(wv.Channels(vols, tfs, combine=c), camera=cam, width=W, height=H) for c in wv.COMBINES}
    for c, img in imgs.items():
        assert np.abs(img - one).max() > 0.05, c
    assert np.abs(imgs["additive"] - imgs["max"]).max() > 1e-3


@pytest.mark.parametrize("blending", ["composite", "maximum"])
def test_channel_skipping_is_lossless(device, blending):
    """Skipping on the union of the channels' occupancy: every skip mode equals skip="none", and a
    channel that alone occupies a region is not skipped there (its blob shows)."""
    vols, tfs, cam = channel_scene(4, 3, sparse=True, shape=(20, 22, 18))
    r = wv.Renderer(wv.Channels(vols, tfs), device=device, interpolation="exact", block_size=2)
    base = r.render(cam, width=W, height=H, blending=blending, skip="none", stats=True)
    none_samples = r.stats.mean_samples
    assert base[..., 3].max() > 0.2
    for skip in SKIPPING:
        img = r.render(cam, width=W, height=H, blending=blending, skip=skip, stats=True)
        assert np.abs(img - base).max() <= 1e-5, skip
        if blending == "composite":
            assert r.stats.mean_samples < none_samples, skip
    ref = render_reference(wv.Channels(vols, tfs), None, cam, width=W, height=H, blending=blending)
    assert np.abs(base - ref).max() <= 1e-4


def test_channels_with_a_label_map(device):
    vols, tfs, cam = channel_scene(9, 2, shape=(9, 9, 9))
    labels = np.zeros((9, 9, 9), np.uint8)
    labels[2:5, 2:7, 3:6] = 1
    chs = wv.Channels(vols, tfs, combine="over")
    ref = render_reference(chs, None, cam, labels=labels, width=W, height=H)
    got = wv.render(chs, camera=cam, labels=labels, width=W, height=H, device=device, interpolation="exact")
    assert np.abs(got - ref).max() <= 1e-4  # blocky labels, no sample on a rounding tie at this size


def test_the_cases_cover_every_blending_that_takes_channels():
    assert {b for b, _, _ in CASES} == {n for n, m in BLEND_MODES.items() if m.channels}


def test_channel_config_and_refusals():
    vols, tfs, _ = channel_scene(2, 3, shape=(4, 4, 4))
    r = wv.Renderer(wv.Channels(vols, tfs, combine="max"))
    cfg = r.config()
    assert (cfg.channels, cfg.combine) == (3, "max") and "channels" not in cfg.left_out()
    assert "channels=3" in cfg.key() and "combine=max" in cfg.key()
    with pytest.raises(ValueError, match="cannot combine channels"):
        r.config(blending="average")
    with pytest.raises(ValueError, match="2 to 4"):
        wv.Channels(vols[:1], tfs[:1])
    with pytest.raises(ValueError, match="not on channel 0's grid"):
        wv.Channels([vols[0], np.zeros((4, 4, 5), np.float32)])
    with pytest.raises(ValueError, match="unknown combine"):
        wv.Channels(vols, tfs, combine="sum")
    with pytest.raises(ValueError, match="one transfer function per channel"):
        wv.Channels(vols, tfs[:2])


@pytest.mark.parametrize("origin", [0.0, 1e5])
def test_channels_0_9_voxel_apart_are_refused_at_any_origin(origin):
    """Issue 29 item 8: the grid check is 1e-3 voxel, absolute, not relative to the origin."""
    sp = (0.4, 0.4, 2.0)
    a = wv.Volume(np.zeros((4, 4, 4), np.float32), spacing=sp, origin=(origin, origin, origin))
    def shifted(d):
        return wv.Volume(np.ones((4, 4, 4), np.float32), spacing=sp, origin=(origin, origin, origin + d))

    with pytest.raises(ValueError, match=r"not on channel 0's grid.*up to 0.9 voxel apart"):
        wv.Channels([a, shifted(0.9 * sp[2])])
    assert len(wv.Channels([a, shifted(1e-4 * sp[2])])) == 2


def test_changing_channel_tables_builds_nothing_and_matches_a_fresh_renderer(device):
    from warpvol.march import built_configs

    vols, tfs, cam = channel_scene(5, 3, shape=(10, 10, 10))
    r = wv.Renderer(wv.Channels(vols, tfs), device=device, interpolation="exact")
    r.render(cam, width=W, height=H)
    configs = set(built_configs())
    new = [tfs[2], tfs[0], tfs[1]]
    r.set_channel_transfer_functions(new)
    got = r.render(cam, width=W, height=H)
    assert set(built_configs()) == configs
    fresh = wv.render(wv.Channels(vols, new), camera=cam, width=W, height=H, device=device, interpolation="exact")
    np.testing.assert_array_equal(got, fresh)
    r.set_transfer_function(tfs[0])  # channel 0's alone
    np.testing.assert_array_equal(r.render(cam, width=W, height=H),
                                  wv.render(wv.Channels(vols, [tfs[0], tfs[0], tfs[1]]), camera=cam, width=W,
                                            height=H, device=device, interpolation="exact"))
    with pytest.raises(ValueError, match="give 3 transfer functions"):
        r.set_channel_transfer_functions(tfs[:2])


def test_layers_in_batches_and_streams(device):
    vols, tfs, cam = channel_scene(6, 2, shape=(9, 9, 9))
    labels = (np.indices((9, 9, 9)).sum(axis=0) % 3).astype(np.uint8)
    r = wv.Renderer(wv.Channels(vols, tfs), labels=labels, device=device)
    cams = [cam, wv.Camera.orbit(vols[0], azimuth=90)]
    one = [r.render(c, width=W, height=H) for c in cams]
    batch = r.render_batch(cams, width=W, height=H)
    stream = list(r.render_many(cams, width=W, height=H))
    for k in range(2):
        np.testing.assert_allclose(batch[k], one[k], atol=1e-6)
        np.testing.assert_allclose(stream[k], one[k], atol=1e-6)
