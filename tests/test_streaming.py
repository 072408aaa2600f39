"""Streamed rendering of a MultiscaleVolume (issue #20 items 3-6): the brick pool, page tables,
level of detail and skipping over bricks, held to the in-core renderer and to closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

import warpvol as wv  # noqa: E402
from warpvol.streaming import StreamingRenderer  # noqa: E402
from warpvol.streaming.lod import wanted_level  # noqa: E402
from zarr_stores import level_tagged_store  # noqa: E402

W, H = 40, 32


def blob(shape=(40, 36, 44), seed=0):
    """A smooth bright blob in low noise: the corners are empty under a tf that starts above the noise."""
    rng = np.random.default_rng(seed)
    z, y, x = np.indices(shape)
    c = [(n - 1) / 2 for n in shape]
    r2 = ((z - c[0]) / shape[0]) ** 2 + ((y - c[1]) / shape[1]) ** 2 + ((x - c[2]) / shape[2]) ** 2
    data = 1000 * np.exp(-r2 / 0.03) + rng.integers(0, 50, shape)
    return wv.Volume(data.astype(np.uint16), spacing=(1.0, 1.1, 0.9), origin=(3.0, -4.0, 5.0))


@pytest.fixture(scope="module")
def vol():
    return blob()


@pytest.fixture(scope="module")
def stores(vol, tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    return {
        "0.5-sharded": wv.save_ome_zarr(vol, d / "a.ome.zarr", chunks=8, shards=16, progress=False),
        "0.4": wv.save_ome_zarr(vol, d / "b.ome.zarr", chunks=8, version="0.4", progress=False),
    }


TF = wv.TransferFunction.from_pyvista("viridis", clim=(120.0, 1000.0), opacity=[0.0, 0.0, 0.5, 1.0])
CAM = dict(azimuth=35.0, elevation=20.0)

# Every blending and every skip mode at least once; isosurface with a skip mode exercises the
# empty-run inspection, composite with shading the gradients.
CASES = [
    ("composite", "anisotropic", dict(shade=True)),
    ("composite", "none", dict()),
    ("maximum", "block", dict()),
    ("minimum", "none", dict(tf=wv.TransferFunction.from_pyvista("gray", clim=(0.0, 60.0), opacity="linear"))),
    ("average", "euclidean", dict()),
    ("additive", "chebyshev", dict()),
    ("isosurface", "chebyshev", dict(isovalue=900.0)),
    ("attenuation", "box", dict()),
]


def test_cases_cover_the_registry():
    assert {b for b, _, _ in CASES} == set(wv.BLENDINGS)
    assert {s for _, s, _ in CASES} == set(wv.SKIPS)


@pytest.mark.parametrize("blending, skip, extra", CASES, ids=[f"{b}-{s}" for b, s, _ in CASES])
def test_level0_stream_equals_in_core(vol, stores, blending, skip, extra):
    cam = wv.Camera.orbit(vol, **CAM)
    extra = dict(extra)
    tf = extra.pop("tf", TF)
    kw = dict(width=W, height=H, blending=blending, skip=skip, interpolation="exact", **extra)
    want = wv.Renderer(vol, tf, device="cpu", **kw).render(cam)
    ms = wv.open_multiscale(stores["0.5-sharded"])
    r = wv.Renderer(ms, tf, device="cpu", memory_budget="16 MiB", lod_factor=0, **kw)
    assert isinstance(r, StreamingRenderer)
    got = r.render(cam)
    assert r.coarse_pixels == 0
    if blending != "minimum":  # (the noise floor keeps every brick's minimum below the domain)
        assert r.table.empty[: r.table.offsets[1]].any(), "the test tf should leave some bricks empty"
    assert np.count_nonzero(want) > 0
    assert np.abs(got - want).max() == 0.0
    r.close()


def test_level0_stream_equals_in_core_zarr_v2(vol, stores):
    cam = wv.Camera.orbit(vol, azimuth=-60.0, elevation=-30.0)
    kw = dict(width=W, height=H, skip="none", interpolation="exact")
    want = wv.Renderer(vol, TF, device="cpu", **kw).render(cam)
    ms = wv.open_multiscale(stores["0.4"])
    got = wv.render(ms, TF, cam, device="cpu", memory_budget=1 << 24, lod_factor=0, **kw)
    assert np.abs(got - want).max() == 0.0


def test_converges_in_three_frames_and_respects_the_budget(vol, stores):
    ms = wv.open_multiscale(stores["0.5-sharded"])
    cam = wv.Camera.orbit(vol, **CAM)
    kw = dict(width=W, height=H, skip="none", lod_factor=0)
    full = StreamingRenderer(ms, TF, device="cpu", memory_budget="16 MiB", **kw)
    exact = full.render(cam)
    assert full.frames_to_converge <= 3 and full.coarse_pixels == 0
    level0 = int(np.count_nonzero(full.table.slot_of[: full.table.offsets[1]] >= 0))
    # about half the level-0 working set (plus the coarsest level, kept resident, and a little room)
    slots = max(level0 // 2, 1) + 9
    budget = slots * full.pool.slot_bytes
    half = StreamingRenderer(ms, TF, device="cpu", memory_budget=budget, **kw)
    with pytest.warns(UserWarning, match="not at full detail"):  # and says so (issue #29 item 10)
        img = half.render(cam)
    assert half.pool.nbytes <= budget and half.pool.resident <= half.pool.nslots
    assert half.coarse_pixels > 0  # some pixels drawn from coarser levels
    assert half.frames_to_converge <= 3
    # A still camera: the next frame is the same image and reads nothing.
    before = half.loader.bytes_read
    with pytest.warns(UserWarning, match="not at full detail"):
        again = half.render(cam)
    assert half.frames_to_converge == 1 and half.loader.bytes_read == before
    assert np.array_equal(again, img)
    # coarser, not garbage: close to the full-resolution image
    assert np.abs(img - exact).mean() < 0.05
    full.close()
    half.close()


def test_empty_bricks_are_never_requested(tmp_path):
    vol = blob((80, 72, 88))
    ms = wv.open_multiscale(wv.save_ome_zarr(vol, tmp_path / "s.ome.zarr", chunks=8, progress=False))
    cam = wv.Camera.orbit(vol, **CAM)
    sparse = wv.TransferFunction.from_pyvista("gray", clim=(600.0, 1000.0), opacity=[0.0, 0.0, 0.0, 1.0])
    r = StreamingRenderer(ms, sparse, device="cpu", memory_budget="16 MiB", width=W, height=H, skip="none")
    img = r.render(cam)
    t = r.table
    n0 = int(t.offsets[1])
    assert t.empty[:n0].mean() >= 0.9  # the tf empties at least 90 % of level 0's bricks
    assert np.count_nonzero(img[..., 3]) > 0
    assert r.request_log and not t.empty[r.request_log].any()
    assert all(not t.empty[t.index(k, b)] for k, b in r.loader.log)
    # the empty bricks' data was never read
    read = {t.index(k, b) for k, b in r.loader.log}
    assert read.isdisjoint(np.flatnonzero(t.empty).tolist())
    # A tf edit that empties bricks reads nothing, and changes which bricks are wanted.
    before, was_empty = r.loader.bytes_read, t.empty.copy()
    r.set_transfer_function(wv.TransferFunction.from_pyvista("gray", clim=(900.0, 1000.0), opacity=[0, 0, 0, 1.0]))
    r.render(cam)
    assert r.loader.bytes_read == before
    assert t.empty.sum() > was_empty.sum()
    r.close()


@pytest.mark.parametrize("z", [0.5, 1.0, 1.5, 2.0, 3.9, 4.0, 7.0, 8.0, 100.0])
def test_level_for_a_footprint_is_floor_log2(z):
    spacings = [0.7 * 2**k for k in range(4)]  # an analytic 2x pyramid, four levels
    assert wanted_level(spacings, z * 0.7, 1.0) == min(max(math.floor(math.log2(z)), 0), 3)
    assert wanted_level(spacings, z * 0.7, 0.0) == 0


@pytest.mark.parametrize("z", [1.0, 2.0, 4.0])
def test_kernel_picks_the_level_of_the_footprint(tmp_path, z):
    """Bricks of level k read as the constant 100 k + 1 (the store's data replaced): a maximum
    projection through a parallel camera whose pixel is z level-0 voxels shows level floor(log2 z)."""
    vol, ms, tf = level_tagged_store(tmp_path)
    n = vol.shape[0]
    assert len(ms) == 3
    h = 8
    cam = wv.Camera.orbit(vol, parallel_projection=True)
    cam = wv.Camera(cam.position, cam.focal_point, cam.view_up, parallel_projection=True,
                    parallel_scale=z * h / 2)  # pixel = 2 * scale / h = z mm = z voxels
    kw = dict(width=h, height=h, blending="maximum", skip="none")
    got = StreamingRenderer(ms, tf, device="cpu", memory_budget="4 MiB", **kw).render(cam)
    k = int(math.floor(math.log2(z)))
    const = wv.Volume(np.full((n, n, n), 100 * k + 1, np.uint16))
    want = wv.Renderer(const, tf, device="cpu", interpolation="exact", **kw).render(cam)
    hit = want[..., 3] > 0
    assert hit.any()
    assert np.array_equal(got[hit], want[hit])


def test_in_core_scenes_are_unchanged(vol):
    r = wv.Renderer(vol, TF, device="cpu", width=8, height=8)
    assert type(r) is wv.Renderer


def test_bad_budget_and_sources(vol, stores):
    ms = wv.open_multiscale(stores["0.5-sharded"])
    with pytest.raises(ValueError, match="memory_budget"):
        StreamingRenderer(ms, TF, device="cpu", memory_budget="lots")
    with pytest.raises(ValueError, match="coarsest level"):
        StreamingRenderer(ms, TF, device="cpu", memory_budget=1000)
    with pytest.raises(TypeError, match="MultiscaleVolume"):
        wv.Renderer(vol, TF, device="cpu", memory_budget="1 GiB")
    r = StreamingRenderer(ms, TF, device="cpu", memory_budget="64 MiB")
    # (clip planes and crop boxes stream since issue #30 item 5: tests/test_streaming_scene.py)

def test_texture_settings_sample_the_pool_exactly(vol, stores):
    """There is no texture pool: interpolation="texture" (the CLI's default) streams exactly."""
    ms = wv.open_multiscale(stores["0.5-sharded"])
    cam = wv.Camera.orbit(vol, **CAM)
    kw = dict(width=W, height=H, skip="none", lod_factor=0)
    r = StreamingRenderer(ms, TF, device="cpu", memory_budget="16 MiB", **kw)
    assert np.array_equal(r.render(cam, interpolation="texture"), r.render(cam, interpolation="exact"))
    r.close()


def _sphere_store(path, n=512, radius=60):
    """An n³ uint8 store, zero but for a graded ball (its empty chunks are never written)."""
    data = np.zeros((n, n, n), np.uint8)
    c = np.array([260, 240, 300]) * n // 512
    lo = c - radius
    z, y, x = np.ogrid[-radius:radius, -radius:radius, -radius:radius]
    r2 = (z * z + y * y + x * x).astype(np.int32)
    data[lo[0]:lo[0] + 2 * radius, lo[1]:lo[1] + 2 * radius, lo[2]:lo[2] + 2 * radius] = \
        np.where(r2 < radius * radius, 200 - r2 // (radius * radius // 150), 0).astype(np.uint8)
    out = wv.save_ome_zarr(wv.Volume(data), path, progress=False)
    return out


@pytest.mark.slow
def test_a_volume_larger_than_memory_renders_without_reading_it_all(tmp_path, monkeypatch):
    """512³ uint8 (128 MiB) under a 64 MiB memory cap: it cannot be read whole, yet renders,
    streamed through a 16 MiB pool, reading a small part of the store."""
    path = _sphere_store(tmp_path / "big.ome.zarr")
    import warpvol.limits
    import warpvol.multiscale

    def capped(nbytes):
        return nbytes <= 64 << 20

    monkeypatch.setattr(warpvol.limits, "fits_in_memory", capped)
    monkeypatch.setattr(warpvol.multiscale, "fits_in_memory", capped)
    ms = wv.open_multiscale(path)
    with pytest.raises(MemoryError):
        ms.to_volume(0)
    tf = wv.TransferFunction.from_pyvista("bone", clim=(0.0, 200.0), opacity=[0.0, 0.0, 0.5, 1.0])
    cam = wv.Camera.orbit(ms, azimuth=20.0, elevation=10.0, zoom=3.0)
    kw = dict(width=48, height=48, skip="block", lod_factor=0)
    r = wv.Renderer(ms, tf, device="cpu", memory_budget="16 MiB", **kw)
    assert isinstance(r, StreamingRenderer)
    with pytest.warns(UserWarning, match="not at full detail"):
        img = r.render(cam)
    level0 = ms.levels[0].nbytes
    assert r.pool.nbytes <= 16 << 20
    assert 0 < r.loader.bytes_read < level0 / 4
    assert r.coarse_pixels > 0  # the ball's level-0 bricks do not all fit in 16 MiB
    assert r.frames_to_converge <= 3
    # close to level 1 rendered in core (a 16 MiB level the cap allows)
    want = wv.Renderer(ms.to_volume(1), tf, device="cpu", interpolation="exact", **kw).render(cam)
    assert np.count_nonzero(want[..., 3]) > 100
    assert np.abs(img - want).mean() < 0.02
    r.close()
    # The one-call render streams by itself when level 0 does not fit.
    img2 = wv.render(path, tf, cam, device="cpu", **kw)
    assert img2.shape == (48, 48, 4) and np.count_nonzero(img2[..., 3]) > 100


def _never_fits(monkeypatch):
    import warpvol.limits
    import warpvol.multiscale

    monkeypatch.setattr(warpvol.limits, "fits_in_memory", lambda nbytes: False)
    monkeypatch.setattr(warpvol.multiscale, "fits_in_memory", lambda nbytes: nbytes < 1 << 16)


def test_render_many_and_write_orbit_stream(vol, stores, monkeypatch, tmp_path):
    ms = wv.open_multiscale(stores["0.5-sharded"])
    cams = wv.orbit_cameras(ms, 2)
    kw = dict(width=W, height=H, skip="none", lod_factor=0)
    r = StreamingRenderer(ms, TF, device="cpu", memory_budget="16 MiB", **kw)
    frames = list(r.render_many(cams))
    incore = wv.Renderer(vol, TF, device="cpu", interpolation="exact", **kw)
    for f, c in zip(frames, cams):
        assert np.array_equal(f, incore.render(c))  # every frame converged
    assert np.array_equal(r.render_batch(cams), np.stack(frames))
    r.close()
    _never_fits(monkeypatch)
    assert isinstance(wv.Renderer(ms, TF, device="cpu"), StreamingRenderer)
    out = wv.write_orbit(ms, tmp_path / "o.gif", TF, frames=2, device="cpu", progress=False, width=24, height=16)
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames == 2 and im.size == (24, 16)


def test_cli_renders_a_store_that_does_not_fit(vol, stores, monkeypatch, tmp_path, capsys):
    from warpvol import cli

    _never_fits(monkeypatch)
    out = tmp_path / "o.png"
    code = cli.main(["render", str(stores["0.4"]), "-o", str(out), "--device", "cpu", "--size", "24", "16",
                     "--lod-factor", "0", "--skip", "none"])
    assert code == 0, capsys.readouterr().err
    from PIL import Image

    with Image.open(out) as im:
        assert im.size == (24, 16)
        assert np.asarray(im)[..., :3].any()



@pytest.mark.slow
@pytest.mark.parametrize("layout", ["0.5-sharded", "0.4"])
def test_phantom_512_streamed_equals_in_core(tmp_path, layout):
    """The bundled-data 512×512×140 CT written to OME-Zarr: every blending streamed at level 0
    equals the in-core exact renderer bit for bit (skip modes: each blending's auto choice)."""
    from conftest import DATA

    src = DATA / "dicom" / "ct_head_phantom_512px"
    if not src.exists():
        pytest.skip(f"{src} is not here (shared test data)")
    vol = wv.load(src, progress=False)
    kw = dict(version="0.5", shards=256) if layout == "0.5-sharded" else dict(version="0.4")
    ms = wv.open_multiscale(wv.save_ome_zarr(vol, tmp_path / "p.ome.zarr", chunks=64, progress=False, **kw))
    cam = wv.Camera.orbit(vol, azimuth=30.0, elevation=15.0)
    r_in = wv.Renderer(vol, "ct-bone", device="cpu", interpolation="exact", width=W, height=H)
    r_st = StreamingRenderer(ms, "ct-bone", device="cpu", memory_budget="256 MiB", width=W, height=H, lod_factor=0)
    grey = wv.TransferFunction.from_pyvista("gray", clim=(-1100.0, 100.0), opacity="linear")
    for blending in wv.BLENDINGS:
        extra = dict(isovalue=300.0) if blending == "isosurface" else {}
        tf = grey if blending in ("minimum", "average", "additive") else "ct-bone"  # (ct-bone: soft tissue clear)
        r_in.set_transfer_function(tf)
        r_st.set_transfer_function(tf)
        want = r_in.render(cam, blending=blending, **extra)
        got = r_st.render(cam, blending=blending, **extra)
        assert r_st.coarse_pixels == 0, blending
        assert np.count_nonzero(want) > 0, blending
        assert np.abs(got - want).max() == 0.0, blending
    r_st.close()


def test_viewer_session_refines_a_streamed_volume(vol, stores, monkeypatch):
    """The viewer's Session over a store that does not fit: each still frame shows the bricks that
    arrived since the last, the session asks to be drawn again while they arrive, and ends at the
    converged frame."""
    pytest.importorskip("simplejpeg")
    from warpvol.streaming.dispatch import StreamedVolume, streamed_or_volume
    from warpvol.viewer.session import Session

    _never_fits(monkeypatch)
    shown = streamed_or_volume(wv.open_multiscale(stores["0.5-sharded"]), "Viewer")
    assert isinstance(shown, StreamedVolume)
    s = Session(shown, TF, device="cpu", size=(W, H))
    assert isinstance(s.renderer, StreamingRenderer)
    frames, versions = [], []
    for _ in range(6):
        versions.append(s.version)
        frames.append(s.render("still"))
        if not s.refining():
            break
    assert not s.refining() and 2 <= len(frames) <= 4
    assert versions == sorted(versions) and len(set(versions)) == len(versions)  # each refinement is a new view
    assert not np.array_equal(frames[0], frames[-1])  # the first frame had the coarsest level only
    st = s.frame_settings("still")
    want = StreamingRenderer(wv.open_multiscale(stores["0.5-sharded"]), TF, device="cpu", memory_budget="64 MiB")
    assert np.array_equal(frames[-1], want.render(s.camera, st)[..., :3])


def test_scheduler_draws_again_while_bricks_arrive():
    """FrameScheduler: a session that is still refining (bricks arriving) is drawn again with no
    new request, until it is not."""
    import asyncio

    from warpvol.viewer.scheduler import FrameScheduler

    class Streaming:
        def __init__(self):
            self.version, self.timings, self.rendered, self.left = 0, {}, [], 3

        def interactive(self):
            return False

        def refining(self):
            return self.left > 0

        def frame(self, quality):
            self.rendered.append(quality)
            self.left -= 1  # this frame's bricks arrive while the next renders
            if self.left > 0:
                self.version += 1  # what Session.render does while still refining
            return b"x", {"type": "image/jpeg"}

    async def scenario():
        s = Streaming()
        sched = FrameScheduler(s, settle_s=0.01)
        sched.schedule_render()
        await asyncio.sleep(0.3)
        await sched.close()
        return s

    s = asyncio.run(scenario())
    assert s.rendered == ["still", "still", "still"]  # refined twice, the third is converged: no fourth


def test_a_lost_chunk_raises_through_the_stream(tmp_path):
    """A chunk the brick list says holds data, deleted: the streamed frame raises StoreError
    (read on the prefetch thread, raised on the render thread), never a silently empty brick."""
    vol = blob()
    path = wv.save_ome_zarr(vol, tmp_path / "l.ome.zarr", chunks=8, shards=None, progress=False)
    ms = wv.open_multiscale(path)
    centre = tuple(g // 2 for g in ms.levels[0].grid_shape)
    (path / "0" / "c" / "/".join(map(str, centre))).unlink()
    r = StreamingRenderer(wv.open_multiscale(path), TF, device="cpu", memory_budget="16 MiB", width=W, height=H,
                          skip="none", lod_factor=0)
    with pytest.raises(wv.StoreError, match="lost"):
        r.render(wv.Camera.orbit(vol))
    r.close()


def test_nan_bricks_are_refused_by_name(tmp_path):
    data = blob().data.astype(np.float32)
    data[20, 18, 22] = np.nan
    ms = wv.open_multiscale(wv.save_ome_zarr(wv.Volume(data), tmp_path / "n.ome.zarr", chunks=8, progress=False))
    r = StreamingRenderer(ms, TF, device="cpu", memory_budget="16 MiB", width=W, height=H, skip="none", lod_factor=0)
    with pytest.raises(ValueError, match="NaN or infinite voxels"):
        r.render(wv.Camera.orbit(ms))
    r.close()


def test_widened_ranges_are_the_neighbourhood_min_max():
    ndimage = pytest.importorskip("scipy.ndimage")
    from warpvol.streaming.pagetable import widened_ranges

    r = np.sort(np.random.default_rng(1).normal(size=(5, 4, 6, 2)), axis=-1)
    r[1, 2, 3] = np.nan  # a brick without finite voxels
    lo, hi = widened_ranges(r)
    lo0 = np.where(np.isnan(r[..., 0]), np.inf, r[..., 0])
    hi0 = np.where(np.isnan(r[..., 1]), -np.inf, r[..., 1])
    assert np.array_equal(lo, ndimage.minimum_filter(lo0, size=3, mode="nearest"))
    assert np.array_equal(hi, ndimage.maximum_filter(hi0, size=3, mode="nearest"))


#: docs/large-volumes.md's error table (composite, the 96³ blob at 64²): lod_factor → (mean, 99th
#: percentile) of |RGBA - the level-0 frame|, as published (measured values rounded up).
LOD_ERRORS = {1: (0.0002, 0.003), 2: (0.0005, 0.01), 4: (0.002, 0.04)}


def test_level_of_detail_error_within_the_published_table(tmp_path):
    vol = blob((96, 96, 96))
    ms = wv.open_multiscale(wv.save_ome_zarr(vol, tmp_path / "e.ome.zarr", chunks=16, progress=False))
    cam = wv.Camera.orbit(ms, **CAM)
    r = StreamingRenderer(ms, TF, device="cpu", memory_budget="64 MiB", width=64, height=64, skip="none")
    ref = r.render(cam, lod_factor=0)
    assert np.count_nonzero(ref[..., 3]) > 100
    previous = 0.0
    for lod, (mean, p99) in LOD_ERRORS.items():
        d = np.abs(r.render(cam, lod_factor=lod) - ref)
        assert r.coarse_pixels == 0  # coarser by choice, not for want of bricks
        assert 0 < d.mean() <= mean and np.quantile(d, 0.99) <= p99, (lod, d.mean(), np.quantile(d, 0.99))
        assert d.mean() >= previous  # coarser levels, larger error
        previous = d.mean()
    r.close()
