"""Empty-space skipping never changes the image, and takes fewer samples."""

import numpy as np
import pytest

import warpvol as wv

MODES = ("block", "chebyshev", "anisotropic")


def sparse_scene(seed, shape=(21, 26, 31)):
    """Random blobs in an empty volume, and a transfer function with a zero-opacity stretch."""
    rng = np.random.default_rng(seed)
    z, y, x = np.indices(shape)
    data = np.zeros(shape, np.float32)
    for _ in range(4):
        c = rng.uniform(0, 1, 3) * shape
        r = rng.uniform(2, 5)
        data += np.exp(-(((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / (2 * r * r))).astype(np.float32)
    data += rng.uniform(0, 0.05, shape).astype(np.float32)  # noise below the opacity threshold
    vol = wv.Volume(data, spacing=rng.uniform(0.6, 1.4, 3), origin=rng.uniform(-3, 3, 3))
    t = float(rng.uniform(0.15, 0.4))
    tf = wv.TransferFunction([(0, (1, 0.5, 0)), (1, (0.2, 0.4, 1))], [(0, 0), (t, 0), (1, 0.8)])
    return vol, tf


def cameras(vol):
    c = np.asarray(vol.center)
    b = np.asarray(vol.bounds).reshape(3, 2)
    far = 3 * vol.length
    return {
        "orbit": wv.Camera.orbit(vol, azimuth=37, elevation=23),
        "axis_x": wv.Camera(position=tuple(c + (far, 0, 0)), focal_point=tuple(c), view_up=(0, 0, 1)),
        "axis_z_parallel": wv.Camera(position=tuple(c + (0, 0, far)), focal_point=tuple(c), view_up=(0, 1, 0),
                                     parallel_projection=True, parallel_scale=0.6 * vol.length),
        # Grazing: looking along a face of the box.
        "grazing": wv.Camera(position=(b[0, 0] - far, c[1], b[2, 1]), focal_point=(b[0, 1], c[1], b[2, 1] - 1e-3),
                             view_up=(0, 0, 1)),
        "inside": wv.Camera(position=tuple(c + 0.1), focal_point=tuple(c + (1, 0.3, 0.2)), view_up=(0, 0, 1),
                            view_angle=100),
    }


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("blending", ["composite", "maximum", "minimum", "additive"])
def test_skipping_is_lossless(device, seed, blending):
    vol, tf = sparse_scene(seed)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=[2, 4, 5][seed])
    for name, cam in cameras(vol).items():
        base = r.render(cam, width=20, height=16, blending=blending, skip="none")
        assert np.isfinite(base).all()
        for mode in MODES:
            img = r.render(cam, width=20, height=16, blending=blending, skip=mode)
            err = np.abs(img - base).max()
            assert err <= 1e-5, f"{blending} {name} skip={mode}: max abs {err}"
    assert base[..., 3].max() > 0 or blending == "minimum"


@pytest.mark.parametrize("seed", range(2))
def test_isosurface_skipping_is_lossless(device, seed):
    vol, tf = sparse_scene(seed + 5)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=4)
    for name, cam in cameras(vol).items():
        base = r.render(cam, width=20, height=16, blending="isosurface", isovalue=[0.5, 0.8], shade=True)
        for mode in MODES:
            img = r.render(cam, width=20, height=16, blending="isosurface", isovalue=[0.5, 0.8], shade=True,
                           skip=mode)
            assert np.abs(img - base).max() <= 1e-5, f"{name} skip={mode}"


def test_skipping_takes_fewer_samples_on_the_bundled_ct(device):
    from warpvol.cli import sample_path

    vol = wv.load(sample_path(), progress=False)
    r = wv.Renderer(vol, "ct-bone", device=device, block_size=4)
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=10)
    steps, samples, images = {}, {}, {}
    for mode in ("none",) + MODES:
        images[mode] = r.render(cam, width=64, height=64, skip=mode, stats=True)
        steps[mode] = r.stats.mean_steps
        samples[mode] = r.stats.mean_samples
    # Steps: lattice positions visited, each a sample or a jump. Every skip mode evaluates
    # the same non-empty samples; the distance maps reach them in fewer jumps.
    assert steps["none"] > steps["block"] > steps["chebyshev"] >= steps["anisotropic"], steps
    for mode in MODES:
        assert samples[mode] == samples["block"] < samples["none"]
        assert np.abs(images[mode] - images["none"]).max() <= 1e-5


def test_transfer_function_change_rebuilds_maps(device):
    vol, tf = sparse_scene(1)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", skip="chebyshev", block_size=4)
    cam = wv.Camera.orbit(vol)
    r.render(cam, width=16, height=16)
    maps = r._skipmaps[4]
    occ_before = maps.occupied.numpy().copy()
    lower = wv.TransferFunction([(0, (1, 1, 1)), (1, (1, 1, 1))], [(0, 0), (0.06, 0), (0.1, 0.5), (1, 0.5)])
    r.set_transfer_function(lower)
    img = r.render(cam, width=16, height=16)
    assert r._skipmaps[4] is maps, "the volume's block min/max are kept"
    assert maps.occupied.numpy().sum() > occ_before.sum()
    assert r.last_tf_update_ms is not None and r.last_tf_update_ms >= 0
    ref = r.render(cam, width=16, height=16, skip="none")
    assert np.abs(img - ref).max() <= 1e-5


def test_auto_skip_picks_per_blending_and_stays_lossless(device):
    """skip="auto" (the default) is Chebyshev for composite and isosurface, none for projections."""
    vol, tf = sparse_scene(5)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact")
    assert r.skip == "auto" and r.block_size == 4
    assert r.config(blending="composite").skip == "chebyshev"
    assert r.config(blending="isosurface", isovalue=0.5).skip == "chebyshev"
    for b in ("maximum", "minimum", "average", "additive"):
        assert r.config(blending=b).skip == "none"
    assert r.config(blending="maximum", skip="block").skip == "block"
    cam = cameras(vol)["orbit"]
    auto = r.render(cam, width=20, height=16, stats=True)
    auto_steps = r.stats.mean_steps
    none = r.render(cam, width=20, height=16, skip="none", stats=True)
    assert np.abs(auto - none).max() <= 1e-5
    assert auto_steps < r.stats.mean_steps  # it did skip
