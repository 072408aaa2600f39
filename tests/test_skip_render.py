"""Empty-space skipping never changes the image, and takes fewer samples."""

import numpy as np
import pytest

import warpvol as wv
from warpvol.modes.registry import BLEND_MODES, SKIP_MODES

#: Every registered skip mode that skips (all but "none").
MODES = tuple(name for name, m in SKIP_MODES.items() if m.build is not None)
#: Those that look blocks up (all but "box", which only clips each ray to the occupied blocks' box).
LOOKUPS = tuple(name for name in MODES if SKIP_MODES[name].build(wv.RenderConfig()).lookup is not None)


def mode_kwargs(blending):
    """What a blending needs besides the scene: isovalues where it asks for them."""
    return {"isovalue": [0.5, 0.8], "shade": True} if BLEND_MODES[blending].needs_isovalue else {}


def sparse_scene(seed, shape=(21, 26, 31), inverted=False):
    """Random blobs in an empty volume, and a transfer function with a zero-opacity stretch.

    The table's domain starts above the background noise, so projections skip the empty blocks
    too. ``inverted``: the same scene as holes in a dense volume, with the mirrored transfer
    function (opaque at low values), for blendings that see low values (the minimum projection).
    """
    rng = np.random.default_rng(seed)
    z, y, x = np.indices(shape)
    data = np.zeros(shape, np.float32)
    for _ in range(4):
        c = rng.uniform(0, 1, 3) * shape
        r = rng.uniform(2, 5)
        data += np.exp(-(((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / (2 * r * r))).astype(np.float32)
    data += rng.uniform(0, 0.05, shape).astype(np.float32)  # noise below the opacity threshold
    vol = wv.Volume(1.0 - data if inverted else data, spacing=rng.uniform(0.6, 1.4, 3), origin=rng.uniform(-3, 3, 3))
    t = float(rng.uniform(0.15, 0.4))
    if inverted:
        return vol, wv.TransferFunction([(0, (0.2, 0.4, 1)), (0.9, (1, 0.5, 0))], [(0, 0.8), (1 - t, 0), (0.9, 0)])
    return vol, wv.TransferFunction([(0.1, (1, 0.5, 0)), (1, (0.2, 0.4, 1))], [(0.1, 0), (t, 0), (1, 0.8)])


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


def steps_and_images(r, cam, blending, skips):
    out = {}
    for skip in skips:
        img = r.render(cam, width=20, height=16, blending=blending, skip=skip, stats=True)
        out[skip] = (r.stats.mean_steps, img)
    return out


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("blending", wv.BLENDINGS)
def test_skipping_is_lossless(device, seed, blending):
    """Every skip mode, every blending, five cameras: the image of the plain march, to 1e-5.

    Of the scene and its inverse, the test takes the first on which the blending shows something
    and its occupancy rule leaves blocks to skip, so no blending passes by skipping nothing."""
    iso = BLEND_MODES[blending].needs_isovalue
    for inverted in (False, True):
        vol, tf = sparse_scene(seed + 5 * iso, inverted=inverted)
        r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=[2, 4, 5][seed],
                        **mode_kwargs(blending))
        cams = cameras(vol)
        first = steps_and_images(r, cams["orbit"], blending, ("none", "block"))
        if first["none"][1].max() > 0.05 and first["block"][0] < first["none"][0]:
            break
    else:
        raise AssertionError(f"{blending}: neither scene shows something with blocks to skip")
    for name, cam in cams.items():
        runs = steps_and_images(r, cam, blending, ("none",) + MODES)
        base = runs["none"][1]
        assert np.isfinite(base).all()
        for mode in MODES:
            err = np.abs(runs[mode][1] - base).max()
            assert err <= 1e-5, f"{blending} {name} skip={mode}: max abs {err}"
            assert runs[mode][0] <= runs["none"][0]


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
        if mode in LOOKUPS:
            assert samples[mode] == samples["block"] < samples["none"]
        else:  # the box alone: the samples inside it, empty or not
            assert samples["block"] <= samples[mode] < samples["none"], (mode, samples)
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
    for b, mode in BLEND_MODES.items():
        assert r.config(blending=b, isovalue=0.5 if mode.needs_isovalue else None).skip == mode.auto_skip
    assert r.config(blending="maximum", skip="block").skip == "block"
    cam = cameras(vol)["orbit"]
    auto = r.render(cam, width=20, height=16, stats=True)
    auto_steps = r.stats.mean_steps
    none = r.render(cam, width=20, height=16, skip="none", stats=True)
    assert np.abs(auto - none).max() <= 1e-5
    assert auto_steps < r.stats.mean_steps  # it did skip
