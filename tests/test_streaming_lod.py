"""Level of detail that settles (issue #30 item 2): a camera moved by less than a brick reads
nothing (the level hysteresis of warpvol/streaming/lod.py and the halo of neighbours read into
free slots), an orbit over a store that fits the pool reads nothing the second time round, a
transfer-function edit that only empties bricks reads nothing, and every streamed frame says
what it read (``frame.stats.bytes_read`` / ``bricks_read``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

import warpvol as wv  # noqa: E402
from warpvol.streaming import StreamingRenderer  # noqa: E402
from warpvol.streaming.lod import HYSTERESIS  # noqa: E402
from zarr_stores import level_tagged_store  # noqa: E402

W, H = 64, 48
#: Low opacity: no ray ends early, so every brick a ray crosses is wanted (a small move that read
#: bricks would be reading for the level choice or the rays' coverage, not for a deeper ray).
TF = wv.TransferFunction.from_pyvista("viridis", clim=(120.0, 1000.0), opacity=[0.0, 0.0, 0.05, 0.1])
BASE = dict(azimuth=35.0, elevation=20.0, zoom=1.0)


@pytest.fixture(scope="module")
def blob_store(tmp_path_factory):
    from test_streaming import blob

    vol = blob((80, 72, 88))
    return vol, wv.save_ome_zarr(vol, tmp_path_factory.mktemp("lod") / "s.ome.zarr", chunks=8, progress=False)


def _renderer(path, **kw):
    # 64 MiB holds every brick of every level: nothing is ever evicted
    kw = dict(dict(width=W, height=H, skip="none", lod_factor=0.6), **kw)
    return StreamingRenderer(wv.open_multiscale(path), TF, device="cpu", memory_budget="64 MiB", **kw)


def _levels_in_use(r) -> np.ndarray:
    used = r.pool.owner[(r.pool.owner >= 0) & (r.pool.last_used == r._frame_no) & ~r.pool.pinned]
    return np.unique(r.table.level_of[used])


SMALL_MOVES = [dict(azimuth=36.0), dict(azimuth=34.0), dict(elevation=21.0), dict(zoom=1.02), dict(zoom=1 / 1.02)]


@pytest.mark.parametrize("move", SMALL_MOVES, ids=lambda m: ",".join(f"{k}={v:.3g}" for k, v in m.items()))
def test_a_small_camera_move_reads_nothing(blob_store, move):
    """ad0571d read bricks again for azimuth + 1°, zoom 1.02 and zoom 1 / 1.02 (up to 21 bricks): the
    samples at a level threshold flipped to a level not resident, and rays grazed bricks next to
    those read. Now nothing is read and the first frame is the converged one, drawn from data
    within the hysteresis band (close to a fresh renderer's frame of the moved camera)."""
    vol, path = blob_store
    r = _renderer(path)
    r.render(wv.Camera.orbit(vol, **BASE))
    assert len(_levels_in_use(r)) >= 2  # the levels' threshold crosses the volume: a move can flip samples
    assert r.pool.resident < r.pool.nslots  # and the pool is not simply full of everything
    before, requests = r.loader.bytes_read, len(r.request_log)
    cam = wv.Camera.orbit(vol, **dict(BASE, **move))
    img = r.render(cam)
    assert r.loader.bytes_read == before and len(r.request_log) == requests
    assert r.frames_to_converge == 1 and r.coarse_pixels == 0
    assert r.bytes_read == 0 and r.bricks_read == 0
    fresh = _renderer(path)
    want = fresh.render(cam)
    assert np.abs(img - want).mean() < 2e-3  # the published lod error at lod_factor 1 is 2e-4 mean
    r.close()
    fresh.close()


def test_an_orbit_over_a_store_that_fits_settles(blob_store):
    """A 12-camera orbit over a store that fits the pool: after the first camera (whose halo fills
    the free slots around what it wants) the cameras read at most a tenth of what it read and
    converge in one frame (ad0571d: six of them read again and took two frames); the second time
    round nothing is read at all."""
    vol, path = blob_store
    r = _renderer(path)
    cams = [wv.Camera.orbit(vol, azimuth=a, elevation=20.0) for a in np.linspace(0.0, 360.0, 12, endpoint=False)]
    first, frames = [], []
    for cam in cams:
        r.render(cam)
        first.append(r.bytes_read)
        frames.append(r.frames_to_converge)
    assert sum(first) == r.loader.bytes_read > 0  # what the frames report is what the loader read
    assert sum(first[1:]) <= first[0] / 10 and max(frames[1:]) == 1, (first, frames)
    read = [r.table.index(k, b) for k, b in r.loader.log]
    assert len(read) == len(set(read))  # no brick read twice
    for cam in cams:
        r.render(cam)
        assert r.frames_to_converge == 1 and r.bytes_read == 0 and r.bricks_read == 0
    assert r.loader.bytes_read == sum(first)
    r.close()


def test_a_tf_edit_that_only_empties_bricks_reads_nothing(blob_store):
    vol, path = blob_store
    r = _renderer(path)
    cam = wv.Camera.orbit(vol, **BASE)
    r.render(cam)
    before, was_empty = r.loader.bytes_read, r.table.empty.copy()
    r.set_transfer_function(wv.TransferFunction.from_pyvista("viridis", clim=(600.0, 1000.0),
                                                             opacity=[0.0, 0.0, 0.05, 0.1]))
    frame = r.render_device(cam)
    assert r.table.empty.sum() > was_empty.sum() and not (was_empty & ~r.table.empty).any()  # only empties
    assert frame.stats.bytes_read == 0 and frame.stats.bricks_read == 0
    r.render(cam)
    assert r.bytes_read == 0 and r.loader.bytes_read == before
    r.close()


def test_each_frame_reports_the_bricks_it_is_the_first_to_draw_with(blob_store):
    vol, path = blob_store
    r = _renderer(path)
    cam = wv.Camera.orbit(vol, **BASE)
    f1 = r.render_device(cam)  # the coarsest level, read before the first launch
    coarsest = r.multiscale.levels[-1].nbricks
    ms, k = r.multiscale, len(r.multiscale) - 1
    top = sum(ms.read_brick(k, b, apron=2, pad=True).nbytes for b in np.ndindex(ms.levels[k].grid_shape))
    assert f1.stats.bricks_read == coarsest and f1.stats.bytes_read == top > 0
    assert r.refining
    r.wait_for_bricks()
    bricks, nbytes = len(r.loader.log), r.loader.bytes_read  # (frame 2's own requests are read after it)
    f2 = r.render_device(cam)
    assert f2.stats.bricks_read == bricks - coarsest > 0
    assert f1.stats.bytes_read + f2.stats.bytes_read == nbytes
    assert f2.bytes_read == f2.stats.bytes_read
    # in core, nothing is read for a frame
    inc = wv.Renderer(vol, TF, device="cpu", width=8, height=8).render_device(cam, stats=True).stats
    assert inc.bytes_read == 0 and inc.bricks_read == 0
    r.close()


@pytest.mark.parametrize("z, kept", [(1.9, True), (1.5, False)])
def test_a_resident_coarser_level_stands_in_inside_the_band_only(tmp_path, z, kept):
    """Bricks of level k read as the constant 100 k + 1. A parallel camera whose pixel is 2
    level-0 voxels draws level 1; zoomed in to z voxels it wants level 0: inside the band
    (z * HYSTERESIS >= 2) the resident level 1 stands in and nothing is read, outside level 0 is
    read and drawn. (ad0571d read level 0 for z = 1.9.)"""
    assert (z * HYSTERESIS >= 2.0) is kept
    vol, ms, tf = level_tagged_store(tmp_path)
    n = vol.shape[0]
    h = 8
    base = wv.Camera.orbit(vol, parallel_projection=True)

    def cam(pixel):
        return wv.Camera(base.position, base.focal_point, base.view_up, parallel_projection=True,
                         parallel_scale=pixel * h / 2)  # pixel = 2 * scale / h voxels

    kw = dict(width=h, height=h, blending="maximum", skip="none")
    r = StreamingRenderer(ms, tf, device="cpu", memory_budget="4 MiB", **kw)
    r.render(cam(2.0))
    read = len(r.loader.log)
    got = r.render(cam(z))
    level = 1 if kept else int(math.floor(math.log2(z)))
    want = wv.Renderer(wv.Volume(np.full((n, n, n), 100 * level + 1, np.uint16)), tf, device="cpu",
                       interpolation="exact", **kw).render(cam(z))
    hit = want[..., 3] > 0
    assert hit.any() and np.array_equal(got[hit], want[hit])
    assert (len(r.loader.log) == read) is kept and r.coarse_pixels == 0
    r.close()


def test_an_interactive_frame_hands_over_at_most_its_brick_budget(blob_store):
    """``render_device(..., max_bricks=N)``: a moving frame draws what is resident and asks for at
    most N bricks (no halo); the budget is not a memory shortfall (no level bias, no warning) and
    ``refining`` stays True until a frame without it has asked for the rest."""
    vol, path = blob_store
    cam = wv.Camera.orbit(vol, **BASE)
    r = _renderer(path)
    r.render_device(cam, max_bricks=3)  # (the coarsest level is read before it, whatever the budget)
    for _ in range(3):
        assert r.refining
        r.wait_for_bricks()
        n = len(r.request_log)
        r.render_device(cam, max_bricks=3)
        assert len(r.request_log) - n <= 3
    assert r.bias == 0 and r.unserved == 0 and r.refining
    got = r.render(cam)  # at rest: converged, the same frame as a fresh renderer's
    want = _renderer(path).render(cam)
    assert r.coarse_pixels == 0 and np.array_equal(got, want)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="max_bricks must be a whole number"):
            r.render_device(cam, max_bricks=bad)
    r.close()
