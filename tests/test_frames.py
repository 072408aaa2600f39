"""8-bit frames, device frames, overlapped read-back and the Euclidean skip mode."""

import numpy as np
import pytest
import warp as wp
from scipy import ndimage

import warpvol as wv

W, H = 24, 20


def scene(seed=3):
    rng = np.random.default_rng(seed)
    z, y, x = np.indices((14, 17, 19))
    data = np.zeros((14, 17, 19), np.float32)
    for _ in range(3):
        c = rng.uniform(0, 1, 3) * data.shape
        data += np.exp(-(((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / 8.0)).astype(np.float32)
    vol = wv.Volume(data, spacing=(0.9, 1.1, 1.3), origin=(1, -2, 3))
    tf = wv.TransferFunction([(0, (1, 0.4, 0)), (1.2, (0.1, 0.5, 1))], [(0, 0), (0.2, 0), (1.2, 0.9)])
    return vol, tf


@pytest.mark.parametrize("blending", wv.BLENDINGS)
@pytest.mark.parametrize("background", [(0.0, 0.0, 0.0), (0.2, 0.5, 1.0), None])
def test_uint8_equals_the_composited_float_frame_within_one_lsb(device, blending, background):
    vol, tf = scene()
    low = wv.TransferFunction([(0, (1, 0.4, 0)), (1.2, (0.1, 0.5, 1))], [(0, 0.9), (1.2, 0.0)])
    cam = wv.Camera.orbit(vol, azimuth=40, elevation=20)
    for tf in (tf, low):  # the mirrored ramp for blendings that see low values (minimum)
        r = wv.Renderer(vol, tf, device=device, width=W, height=H, blending=blending,
                        isovalue=0.5 if wv.march.BLEND_MODES[blending].needs_isovalue else None)
        ref = r.render(cam)
        if ref[..., 3].max() > 0.1 and ref[..., :3].max() > 0.1:
            break
    else:
        raise AssertionError(f"{blending}: the scene must show something")
    got = r.render(cam, pixel="uint8", background=background)
    assert got.shape == (H, W, 4) and got.dtype == np.uint8
    if background is None:
        expected = wv.to_uint8(ref)  # premultiplied RGBA8
    else:
        expected = np.concatenate([wv.to_uint8(wv.composite(ref, background)), np.full((H, W, 1), 255, np.uint8)],
                                  axis=-1)
    assert np.abs(got.astype(int) - expected).max() <= 1


def test_render_device_copies_nothing_and_frames_never_alias(device):
    vol, tf = scene()
    r = wv.Renderer(vol, tf, device=device, width=W, height=H)
    cams = [wv.Camera.orbit(vol, azimuth=a) for a in (0, 90)]
    f0 = r.render_device(cams[0], stats=True)
    assert isinstance(f0, wv.Frame) and isinstance(f0.image, wp.array) and f0.image.device == r.device
    assert r.stats is None, "render_device leaves the host copies alone"
    out = f0.image
    a = r.render_device(cams[0], out=out).numpy()
    b = r.render_device(cams[1], out=out).numpy()
    assert not np.shares_memory(a, b) and np.abs(a - b).max() > 0.01, "a reused buffer hands out copies"
    s = f0.stats
    assert s.samples.shape == (H, W) and s.mean_steps >= s.mean_samples > 0


@pytest.mark.parametrize("skip", ["none", "chebyshev"])
def test_render_replays_its_launch_when_only_the_camera_changes(device, skip, monkeypatch):
    vol, tf = scene()
    cams = [wv.Camera.orbit(vol, azimuth=a, elevation=10) for a in (0, 70, 140, 210)]
    fresh = [wv.Renderer(vol, tf, device=device, width=W, height=H, skip=skip).render(c) for c in cams]
    r = wv.Renderer(vol, tf, device=device, width=W, height=H, skip=skip)
    first = r.render(cams[0])
    launches = []
    real = wp.launch
    monkeypatch.setattr(wp, "launch", lambda *a, **k: launches.append(a) or real(*a, **k))
    frames = [first] + [r.render(c) for c in cams[1:]]
    assert launches == [], "a new camera alone must replay the recorded launch, not record another"
    for k, (got, want) in enumerate(zip(frames, fresh)):
        assert np.array_equal(got, want), f"frame {k}"
    assert not any(np.shares_memory(frames[i], frames[j]) for i in range(4) for j in range(i))
    # a new size still gets its own launch
    assert r.render(cams[0], width=W + 2).shape == (H, W + 2, 4) and len(launches) == 1
    # a replay writes its per-ray counts into the new frame's own stats array
    r.render(cams[0], stats=True)
    r.render(cams[1], stats=True)
    assert len(launches) == 2, "the second frame with stats replays the first's launch"
    want = wv.Renderer(vol, tf, device=device, width=W, height=H, skip=skip)
    want.render(cams[1], stats=True)
    assert np.array_equal(r.stats.steps, want.stats.steps) and np.array_equal(r.stats.samples, want.stats.samples)


def test_render_many_equals_single_renders(device):
    vol, tf = scene()
    for dtype in ("float32", "uint8"):
        r = wv.Renderer(vol, tf, device=device, width=W, height=H, pixel=dtype)
        cams = [wv.Camera.orbit(vol, azimuth=a, elevation=10) for a in range(0, 360, 45)]
        singles = [r.render(c) for c in cams]
        many = list(r.render_many(cams))
        assert len(many) == len(cams)
        for k, (x, y) in enumerate(zip(singles, many)):
            assert np.array_equal(x, y), f"{dtype} frame {k}"
        assert not any(np.shares_memory(many[i], many[j]) for i in range(len(many)) for j in range(i))


def test_render_many_reuses_two_buffers_over_200_frames(device):
    vol, tf = scene()
    r = wv.Renderer(vol, tf, device=device, width=8, height=8, pixel="uint8")
    cams = [wv.Camera.orbit(vol, azimuth=1.8 * k) for k in range(200)]
    bases = set()
    n = 0
    for img in r.render_many(cams, reuse_buffers=True):
        bases.add(img.__array_interface__["data"][0])
        n += 1
    assert n == 200 and len(bases) <= 2, f"{len(bases)} distinct host buffers"
    assert len(r._launches) <= 4, "recorded launches stay bounded"


def test_render_many_refuses_stats_when_called():
    vol, tf = scene()
    r = wv.Renderer(vol, tf, device="cpu")
    with pytest.raises(ValueError, match="render_many does not record stats"):
        r.render_many([wv.Camera.orbit(vol)], stats=True)  # at the call, not at the first frame
    with pytest.raises(ValueError, match="width must be an integer"):
        r.render_many([wv.Camera.orbit(vol)], width=0)


def test_render_many_is_a_generator_as_documented():
    """Issue #19: ``len(r.render_many(...))`` failed where the README suggested a list."""
    import inspect

    vol, tf = scene()
    r = wv.Renderer(vol, tf, device="cpu", width=8, height=8)
    frames = r.render_many([wv.Camera.orbit(vol, azimuth=a) for a in (0, 90, 180)])
    assert inspect.isgenerator(frames)
    with pytest.raises(TypeError):
        len(frames)
    assert len(list(frames)) == 3 and list(frames) == []  # one pass
    assert "returns a generator" in wv.Renderer.render_many.__doc__


@pytest.mark.parametrize("seed", range(4))
def test_euclidean_map_equals_scipy_edt(device, seed):
    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(3, 24, size=3))
    occ = rng.random(shape) < rng.uniform(0.002, 0.05)
    occ.flat[rng.integers(occ.size)] = True
    got = wv.euclidean_distance_map(occ, device=device)
    expected = np.minimum(np.floor(ndimage.distance_transform_edt(~occ)), 255).astype(np.uint8)
    assert got.dtype == np.uint8 and np.array_equal(got, expected)


def test_euclidean_map_saturates_far_away_and_when_empty(device):
    occ = np.zeros((1, 1, 300), bool)
    occ[0, 0, 0] = True
    got = wv.euclidean_distance_map(occ, device=device)
    assert got[0, 0, 10] == 10 and got[0, 0, 299] == 255
    assert np.all(wv.euclidean_distance_map(np.zeros((4, 5, 6), bool), device=device) == 255)
    with pytest.raises(ValueError, match="occupied must be bool or hold only 0 and 1"):
        wv.euclidean_distance_map(np.full((2, 2, 2), 3), device=device)


@pytest.mark.parametrize("blending", [b for b, m in wv.march.BLEND_MODES.items() if m.auto_skip != "none"
                                      or m.occupancy.name == "opacity"])
def test_euclidean_skipping_is_lossless_on_an_analytic_scene(device, blending):
    """Every blending that skips empty space by default, or could (the opacity rule's): the
    projections of the other rules leave nothing to skip in this scene."""
    vol, tf = scene(7)
    iso = {"isovalue": (0.4, 0.7)} if wv.march.BLEND_MODES[blending].needs_isovalue else {}
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", width=W, height=H, blending=blending, **iso)
    for cam in (wv.Camera.orbit(vol, azimuth=33, elevation=21),
                wv.Camera.orbit(vol, azimuth=120, parallel_projection=True)):
        base = r.render(cam, skip="none", stats=True)
        steps_none = r.stats.mean_steps
        img = r.render(cam, skip="euclidean", stats=True)
        assert np.abs(img - base).max() <= 1e-5
        assert r.stats.mean_steps < steps_none, "it did skip"


def test_euclidean_skipping_is_lossless_on_the_bundled_ct(device):
    vol = wv.load(wv.sample_path(), progress=False)
    r = wv.Renderer(vol, "ct-bone", device=device, width=48, height=48)
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=10)
    base = r.render(cam, skip="none", stats=True)
    none_steps = r.stats.mean_steps
    for mode in (name for name, m in wv.march.SKIP_MODES.items() if m.build is not None):
        img = r.render(cam, skip=mode, stats=True)
        assert np.abs(img - base).max() <= 1e-5, mode
        assert r.stats.mean_steps < none_steps, mode
        assert r.stats.mean_lookups < r.stats.mean_steps, f"{mode}: occupied blocks are looked up once"


def test_render_batch_equals_single_renders(device):
    vol, tf = scene()
    r = wv.Renderer(vol, tf, device=device, width=W, height=H)
    cams = [wv.Camera.orbit(vol, azimuth=a, elevation=-10, parallel_projection=a > 100) for a in (0, 70, 140, 210)]
    for kw in ({}, {"pixel": "uint8", "background": (0.1, 0.2, 0.3)}, {"jitter": True, "seed": 5},
               {"blending": "isosurface", "isovalue": 0.5, "shade": True}):
        batch = r.render_batch(cams, **kw)
        assert batch.shape == (len(cams), H, W, 4)
        for k, c in enumerate(cams):
            single = r.render(c, **kw)
            if device != "cpu" and kw.get("blending") == "isosurface":
                # nvcc fuses the two kernels' isosurface refinement and shading into FMAs differently:
                # seen on an H100, at most 2 ulp of 1.0 apart (1.2e-7); every other case is bit for bit
                assert np.abs(batch[k] - single).max() <= 2.4e-7, (kw, k)
            else:
                assert np.array_equal(batch[k], single), (kw, k)
    with pytest.raises(ValueError, match="render_batch records no stats"):
        r.render_batch(cams, stats=True)
