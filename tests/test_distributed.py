"""warpvol.distributed on a CPU LocalCluster: sort-last equals the single-process render, movies
equal Renderer.render_many, slabs read only their bricks, faults, bad set-ups (issue #21)."""

import os
import re
import signal
import sys

import numpy as np
import pytest

import warpvol as wv
from warpvol.distributed.decompose import (Slab, apron_for, brick_indices, kd_decompose, occupied_bricks,
                                           visibility_order)
from warpvol.distributed.sources import brick_ranges_of, level_of_volume

distributed = pytest.importorskip("distributed", reason="needs the distributed extra: pip install 'warpvol[distributed]'")
pytest.importorskip("dask.array")

W, H = 40, 36


def _volume():
    z, y, x = np.mgrid[0:40, 0:36, 0:32].astype(np.float32)
    data = np.sin(x / 5.0) + np.cos(y / 4.0) + np.sin(z / 6.0)
    data[:, :, :6] = -3.0  # an empty band: occupancy is not uniform
    return wv.Volume(data.astype(np.float32), spacing=(1.0, 1.1, 0.9), origin=(3.0, -2.0, 1.0))


#: Light enough that every slab shows through the ones in front of it.
COLORS = [(-3, (0.1, 0.2, 1.0)), (0, (0.9, 0.9, 0.3)), (3, (1.0, 0.3, 0.0))]
TF = wv.TransferFunction(COLORS, [(-3, 0.0), (-1, 0.0), (0, 0.03), (3, 0.12)])


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=3, threads_per_worker=1, processes=True, dashboard_address=None)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def volume():
    return _volume()


def _cameras_around_planes(vol, tree):
    """Per split plane: an eye just on each side of it inside the volume (looking at the centre),
    and views along the split axis from both ends (perspective and parallel)."""
    i2w = vol.index_to_world
    centre = np.asarray(vol.center)
    cams = [wv.Camera.orbit(vol, azimuth=37, elevation=20)]
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, Slab):
            continue
        stack += [node.low, node.high]
        mid = (np.asarray(vol.dims) - 1) / 2.0
        for side in (-0.75, 0.75):
            p = mid.copy()
            p[node.axis] = node.plane + side
            p[(node.axis + 1) % 3] += 3.3  # off the centre line, so rays cross the plane obliquely
            eye = (i2w @ np.append(p, 1.0))[:3]
            cams.append(wv.Camera(position=tuple(eye), focal_point=tuple(centre), view_up=_up(eye - centre),
                                  view_angle=70.0))
        axis_dir = i2w[:3, node.axis]
        for sign in (-1.0, 1.0):
            eye = centre + sign * 3.0 * vol.length * axis_dir / np.linalg.norm(axis_dir)
            for par in (False, True):
                cams.append(wv.Camera(position=tuple(eye), focal_point=tuple(centre), view_up=_up(eye - centre),
                                      parallel_projection=par))
    return cams


def _up(d):
    d = d / np.linalg.norm(d)
    return (0.0, 0.0, 1.0) if abs(d[2]) < 0.9 else (0.0, 1.0, 0.0)


def _reference(vol, **kw):
    return wv.Renderer(vol, TF, device="cpu", interpolation="exact", width=W, height=H, **kw)


# -- decomposition (no cluster) ---------------------------------------------------------------------
def test_kd_slabs_partition_the_bricks_and_balance_the_occupied_ones(volume):
    level = level_of_volume(volume, 8)
    occ = occupied_bricks(brick_ranges_of(volume.data, level.chunk_shape), TF)
    assert 0 < occ.sum() < occ.size, "the test volume has empty bricks"
    for P in (2, 3, 4, 5):
        _, slabs = kd_decompose(level, occ, P, apron_for(True))
        owner = np.full(level.grid_shape, -1)
        for sl in slabs:
            for b in brick_indices(sl):
                assert owner[b] == -1, f"brick {b} in two slabs"
                owner[b] = sl.index
        assert (owner >= 0).all(), "every brick belongs to a slab"
        counts = [sl.occupied for sl in slabs]
        assert sum(counts) == occ.sum()
        # Balanced to within one brick layer of the largest slab cross-section.
        assert max(counts) - min(counts) <= max(np.prod(level.grid_shape) // level.grid_shape[i] for i in range(3))
        by_count = [sl.nbricks for sl in slabs]
        assert min(counts) > 0 and max(counts) / max(min(counts), 1) < 2.2, (counts, by_count)


def test_kd_split_cuts_where_the_occupied_bricks_are():
    level = level_of_volume(wv.Volume(np.zeros((8, 8, 64), np.float32)), 8)
    occ = np.zeros(level.grid_shape, bool)
    occ[..., 6:] = True  # only the last quarter along x is visible
    root, slabs = kd_decompose(level, occ, 2, 2)
    assert root.axis == 0 and root.plane == 56, "the cut balances occupied bricks, not all bricks"
    assert [sl.occupied for sl in slabs] == [1, 1]


def test_visibility_order_follows_the_eye(volume):
    level = level_of_volume(volume, 8)
    root, _ = kd_decompose(level, np.ones(level.grid_shape, bool), 2, 2)
    w2i = volume.world_to_index
    i2w = volume.index_to_world
    for side, first in ((-5.0, 0), (5.0, 1)):
        p = (np.asarray(volume.dims) - 1) / 2.0
        p[root.axis] = root.plane + side
        cam = wv.Camera(position=tuple((i2w @ np.append(p, 1))[:3]), focal_point=tuple(volume.center))
        assert visibility_order(root, cam, w2i)[0] == first


def test_too_many_parts_for_the_bricks():
    level = level_of_volume(wv.Volume(np.zeros((16, 16, 16), np.float32)), 8)
    with pytest.raises(ValueError, match=r"cannot split 8 bricks .* into 9 slabs"):
        kd_decompose(level, np.ones(level.grid_shape, bool), 9, 2)


def test_slab_kernel_is_left_out_elsewhere():
    assert "slab clipping" in wv.RenderConfig().left_out()
    assert "slab clipping" not in wv.RenderConfig(interpolation="exact", slab=True).left_out()
    with pytest.raises(ValueError, match="slab render samples with interpolation='exact'"):
        wv.RenderConfig(slab=True)


@pytest.mark.parametrize("jitter", [False, True])
def test_every_sample_belongs_to_exactly_one_slab(jitter):
    """Per pixel, the lattice steps the slabs march add up to the whole ray's, also where samples
    fall exactly on the split planes (unit spacing, step 0.5, axis-aligned parallel rays from integer
    positions) and for eyes inside the volume."""
    from warpvol.distributed.worker import SlabRenderer, over

    z, y, x = np.mgrid[0:24, 0:20, 0:32].astype(np.float32)
    vol = wv.Volume((np.sin(x / 4.0) + np.cos(y / 3.0) + np.sin(z / 5.0)).astype(np.float32))
    s = wv.RenderSettings(width=24, height=20, interpolation="exact", early_termination=None, skip="none",
                          shade=True, stats=True, jitter=jitter, seed=7)
    whole = wv.Renderer(vol, TF, device="cpu", settings=s)
    level = level_of_volume(vol, 8)
    centre = np.asarray(vol.center)
    cams = [wv.Camera(position=(-40.0, 9.0, 11.0), focal_point=(16.0, 9.0, 11.0), parallel_projection=True,
                      parallel_scale=13.0),
            wv.Camera(position=(15.0, 60.0, 12.0), focal_point=(15.0, 0.0, 12.0), view_up=(0, 0, 1),
                      parallel_projection=True, parallel_scale=13.0),
            wv.Camera(position=(16.0, 8.0, 8.0), focal_point=tuple(centre + (5.0, 3.0, 7.0)), view_angle=100.0),
            wv.Camera.orbit(vol, azimuth=33, elevation=-21)]
    for P in (2, 3, 4):
        root, slabs = kd_decompose(level, np.ones(level.grid_shape, bool), P, apron_for(True))
        srs = [SlabRenderer(level, sl, vol.data[tuple(slice(a, b) for a, b in zip(sl.read_start, sl.read_stop))],
                            "cpu") for sl in slabs]
        for cam in cams:
            want = whole.render(cam)
            total = whole.stats.steps
            assert total.max() > 0
            parts = [sr.render(cam, s.replace(stats=False), TF, stats=True) for sr in srs]
            np.testing.assert_array_equal(sum(p[1][..., 2] for p in parts), total)
            images = {i: p[0] for i, p in enumerate(parts)}

            def reduce(node):
                return images[node] if isinstance(node, int) else over(reduce(node[0]), reduce(node[1]))

            assert np.abs(reduce(visibility_order(root, cam, vol.world_to_index)) - want).max() <= 1e-6


# -- sort-last on the cluster ---------------------------------------------------------------------
@pytest.mark.parametrize("P, shade", [(2, False), (2, True), (3, True), (4, True)])
def test_sort_last_equals_single_process(client, volume, P, shade):
    dr = wv_distributed().DistributedRenderer(client, volume, TF, parts=P, brick=8, width=W, height=H,
                                              early_termination=None, shade=shade)
    assert len(dr.slabs) == P
    ref = _reference(volume, early_termination=None, shade=shade)
    cams = _cameras_around_planes(volume, dr.tree)
    worst = 0.0
    for cam, got in zip(cams, dr.render_many(cams)):
        want = ref.render(cam)
        assert want[..., 3].max() > 0.2 and want[..., 3].min() < 0.95, "a view that shows several slabs"
        worst = max(worst, float(np.abs(got - want).max()))
    assert worst <= 1e-6, worst


@pytest.mark.parametrize("cut", ["planes", "box"])
def test_clipped_sort_last_equals_the_clipped_single_process(client, volume, cut):
    """Clip planes and a crop box cut every slab's rays as they cut the whole volume's."""
    c = np.asarray(volume.center)
    clip = dict(clip_planes=[(tuple(c), (0.4, 1.0, 0.2)), (tuple(c + (2.0, 0, 0)), (-1.0, 0.1, 0.0))]) \
        if cut == "planes" else dict(crop_box=wv.CropBox(center=tuple(c + 1.0), half_size=(5.0, 4.0, 6.0),
                                                          axes=((0.8, 0.6, 0.0), (-0.6, 0.8, 0.0), (0.0, 0.0, 1.0))))
    dr = wv_distributed().DistributedRenderer(client, volume, TF, parts=3, brick=8, width=W, height=H,
                                              early_termination=None, shade=True, **clip)
    ref = _reference(volume, early_termination=None, shade=True, **clip)
    whole = _reference(volume, early_termination=None, shade=True)
    cams = _cameras_around_planes(volume, dr.tree)
    worst = 0.0
    for cam, got in zip(cams, dr.render_many(cams)):
        want = ref.render(cam)
        worst = max(worst, float(np.abs(got - want).max()))
    assert np.abs(ref.render(cams[0]) - whole.render(cams[0])).max() > 0.05, "the cut shows"
    assert worst <= 1e-6, worst


def test_sort_last_with_meshes_equals_the_single_process(client, volume):
    """A mesh ends every slab's rays where it ends the whole volume's, and the one slab that owns
    the hit draws the mesh's colour under its partial: once in the picture, not once per slab."""
    c = np.asarray(volume.center)
    tri = wv.Mesh(np.array([c + (-9.0, -8.0, 0.5), c + (9.0, -7.0, -0.5), c + (0.5, 9.0, 0.2)]),
                  np.array([[0, 1, 2]]), color=(1.0, 0.3, 0.1))
    far = wv.Mesh(np.array([c + (-20.0, -20.0, 15.0), c + (20.0, -20.0, 15.0), c + (0.0, 20.0, 15.0)]),
                  np.array([[0, 1, 2]]))  # outside the volume: beyond the last slab's face
    kw = dict(width=W, height=H, early_termination=None, shade=True, meshes=[tri, far])
    dr = wv_distributed().DistributedRenderer(client, volume, TF, parts=3, brick=8, **kw)
    ref = _reference(volume, **{k: v for k, v in kw.items() if k not in ("width", "height")})
    plain = _reference(volume, early_termination=None, shade=True)
    cams = _cameras_around_planes(volume, dr.tree)
    worst = 0.0
    for cam, got in zip(cams, dr.render_many(cams)):
        worst = max(worst, float(np.abs(got - ref.render(cam)).max()))
    assert np.abs(ref.render(cams[0]) - plain.render(cams[0])).max() > 0.05, "the meshes show"
    assert worst <= 1e-6, worst


def test_wrong_visibility_order_would_be_seen(client, volume):
    """The equality above can fail: compositing the partials back to front changes the image."""
    from warpvol.distributed.worker import over

    dr = wv_distributed().DistributedRenderer(client, volume, TF, parts=2, brick=8, width=W, height=H,
                                              early_termination=None)
    cam = wv.Camera.orbit(volume, azimuth=90, elevation=10)
    s = dr.frame_settings().replace(skip="none", pixel="float32")
    front, back = visibility_order(dr.tree, cam, volume.world_to_index)
    from warpvol.distributed.worker import render_slab

    parts = {sl.index: client.submit(render_slab, src, dr.level, sl, cam, s, dr.tf, pure=False).result()
             for sl, src in zip(dr.slabs, dr._sources)}
    right, wrong = over(parts[front], parts[back]), over(parts[back], parts[front])
    want = _reference(volume, early_termination=None).render(cam)
    assert np.abs(right - want).max() <= 1e-6
    assert np.abs(wrong - want).max() > 1e-2


def test_sort_last_with_early_termination_within_1_512(client, volume):
    opaque = wv.TransferFunction(COLORS, [(-3, 0.0), (-1, 0.0), (0, 0.5), (3, 0.9)])
    dr = wv_distributed().DistributedRenderer(client, volume, opaque, parts=3, brick=8, width=W, height=H)
    ref = wv.Renderer(volume, opaque, device="cpu", interpolation="exact", width=W, height=H)
    cams = [wv.Camera.orbit(volume, azimuth=a, elevation=e) for a, e in ((0, 0), (120, 30), (250, -40))]
    for cam, got in zip(cams, dr.render_many(cams)):
        want = ref.render(cam)
        assert np.abs(ref.render(cam, early_termination=None) - want).max() > 1e-4, "termination changed pixels"
        assert np.abs(got - want).max() <= 1.0 / 512 + 1e-6


def test_uint8_frames_match(client, volume):
    dr = wv_distributed().DistributedRenderer(client, volume, TF, parts=2, brick=8, width=W, height=H,
                                              early_termination=None, background=(0.2, 0.3, 0.4))
    ref = _reference(volume, early_termination=None, background=(0.2, 0.3, 0.4))
    cam = wv.Camera.orbit(volume, azimuth=30)
    got, want = dr.render(cam, pixel="uint8"), ref.render(cam, pixel="uint8")
    assert got.dtype == np.uint8 and got.shape == want.shape
    assert np.abs(got.astype(int) - want).max() <= 1  # float32 rounding of the over at .5 boundaries


def test_store_slabs_read_only_their_own_bricks(client, volume, tmp_path):
    pytest.importorskip("zarr")
    from warpvol.distributed.sources import clear_read_log, read_log

    store = wv.save_ome_zarr(volume, tmp_path / "v.ome.zarr", chunks=8, levels=1, progress=False)
    client.run(clear_read_log)
    dr = wv_distributed().DistributedRenderer(client, str(store), TF, parts=3, width=W, height=H,
                                              early_termination=None)
    ref = _reference(volume, early_termination=None)
    cams = [wv.Camera.orbit(volume, azimuth=a) for a in (0, 100, 200)]
    for cam, got in zip(cams, dr.render_many(cams)):
        assert np.abs(got - ref.render(cam)).max() <= 1e-6
    logs = client.run(read_log)
    apron = apron_for(True)
    seen = set()
    for addr, reads in logs.items():
        mine = [sl for sl in dr.slabs if dr._owners[sl.index] == addr]
        for _, start, stop in reads:
            slab = next((sl for sl in mine if (sl.read_start, sl.read_stop) == (start, stop)), None)
            assert slab is not None, f"worker {addr} read {start}..{stop}, which is no slab of its own"
            lo = np.multiply(slab.bricks_lo, dr.level.chunk_shape) - apron
            hi = np.multiply(slab.bricks_hi, dr.level.chunk_shape) + apron
            assert (np.asarray(start) >= lo).all() and (np.asarray(stop) <= hi).all(), "bricks plus apron only"
            assert slab.index not in seen, f"slab {slab.index} read twice: it should stay resident"
            seen.add(slab.index)
    assert seen == {sl.index for sl in dr.slabs}
    from warpvol.distributed.worker import resident_keys

    held = lambda: sum(1 for keys in client.run(resident_keys).values() for k in keys if k[1] == dr._sources[0].token)  # noqa: E731
    assert held() == 3
    dr.close()
    assert held() == 0, "close() frees the slabs on the workers"


def test_frame_parallel_from_a_store(client, volume, tmp_path):
    pytest.importorskip("zarr")
    from warpvol.distributed import orbit_frames
    from warpvol.distributed.sources import StoreSource

    store = wv.save_ome_zarr(volume, tmp_path / "f.ome.zarr", chunks=16, levels=1, progress=False)
    cams = wv.orbit_cameras(volume, 3)
    s = wv.RenderSettings(width=W, height=H, pixel="uint8")
    want = list(wv.Renderer(wv.load(store).to_volume(0), TF, device="cpu").render_many(cams, s))
    got = list(orbit_frames(client, StoreSource(store), TF, cams, s, device="cpu"))
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)


def test_dask_array_source(client, volume):
    da = pytest.importorskip("dask.array")
    arr = da.from_array(np.asarray(volume.data), chunks=8)
    dr = wv_distributed().DistributedRenderer(client, arr, TF, parts=2, spacing=tuple(volume.spacing),
                                              origin=tuple(volume.origin), width=W, height=H, early_termination=None)
    cam = wv.Camera.orbit(volume, azimuth=45)
    assert np.abs(dr.render(cam) - _reference(volume, early_termination=None).render(cam)).max() <= 1e-6


# -- movies ---------------------------------------------------------------------------------------
def test_frame_parallel_frames_equal_render_many(client, volume):
    from warpvol.distributed import orbit_frames

    cams = wv.orbit_cameras(volume, 6)
    s = wv.RenderSettings(width=W, height=H, pixel="uint8", shade=True)
    want = list(wv.Renderer(volume, TF, device="cpu").render_many(cams, s))
    got = list(orbit_frames(client, volume, TF, cams, s, device="cpu"))
    assert len(got) == 6
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)


def test_write_orbit_with_client_equals_local(client, volume, tmp_path):
    from PIL import Image, ImageSequence

    kw = dict(frames=4, width=W, height=H, progress=False, device="cpu")
    local = wv.write_orbit(volume, tmp_path / "local.gif", TF, **kw)
    for parallel in ("frames", "sort-last"):
        path = wv.write_orbit(volume, tmp_path / f"{parallel}.gif", TF, client=client, parallel=parallel,
                              **({"interpolation": "exact", "early_termination": None} if parallel == "sort-last"
                                 else {}), **kw)
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(Image.open(path))]
        assert len(frames) == 4
        if parallel == "frames":
            assert path.read_bytes() == local.read_bytes()


def test_cli_orbit_scheduler(client, volume, tmp_path):
    from warpvol import cli

    np.save(tmp_path / "v.npy", np.asarray(volume.data))
    args = ["orbit", str(tmp_path / "v.npy"), "--frames", "3", "--size", str(W), str(H), "--no-progress",
            "--device", "cpu"]
    assert cli.main(args + ["-o", str(tmp_path / "local.gif")]) == 0
    assert cli.main(args + ["-o", str(tmp_path / "dist.gif"), "--scheduler", client.scheduler.address]) == 0
    assert (tmp_path / "dist.gif").read_bytes() == (tmp_path / "local.gif").read_bytes()


def test_cli_orbit_of_a_store_on_a_cluster_asks_for_the_preset_option(client, volume, tmp_path, capsys):
    """Issue 29 item 11: without --preset it asked for "tf (a TransferFunction ...)", a Python
    argument; the command line names its own option, and with it the movie is made."""
    from warpvol import cli

    store = tmp_path / "v.zarr"
    wv.save_ome_zarr(volume, store, chunks=16)
    args = ["orbit", str(store), "--frames", "2", "--size", "16", "16", "--no-progress", "--device", "cpu",
            "-o", str(tmp_path / "s.gif"), "--scheduler", client.scheduler.address]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "needs --preset for a store" in err and "--preset ct-bone" in err and "TransferFunction" not in err, err
    assert cli.main(args + ["--preset", "gray-ramp"]) == 0, capsys.readouterr().err
    assert (tmp_path / "s.gif").stat().st_size > 0


def test_an_unreachable_scheduler_is_said_in_seconds(tmp_path, capsys):
    """Issue 29 item 11: an address nobody listens on took Dask's 30 s connect timeout; now a
    short one, naming the address and how to start a scheduler, before the volume is loaded."""
    import socket
    import time

    from warpvol import cli
    from warpvol.cli import movie as movie_cli

    with socket.socket() as s:  # a free port: connections are refused
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    np.save(tmp_path / "v.npy", np.zeros((4, 4, 4), np.float32))
    t0 = time.perf_counter()
    code = cli.main(["orbit", str(tmp_path / "v.npy"), "--frames", "2", "--size", "8", "8", "--no-progress",
                     "-o", str(tmp_path / "o.gif"), "--scheduler", f"tcp://127.0.0.1:{port}"])
    seconds = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == 2 and not (tmp_path / "o.gif").exists()
    assert f"cannot reach a Dask scheduler at tcp://127.0.0.1:{port} within 5 s" in err, err
    assert "`dask scheduler`" in err and "`dask worker tcp://HOST:8786`" in err
    assert movie_cli.CONNECT_TIMEOUT_S <= 5 and seconds < 15, seconds
    assert cli.main(["orbit", str(tmp_path / "v.npy"), "-o", str(tmp_path / "o.gif"), "--scheduler", "a:::b"]) == 2
    assert "is not a Dask scheduler address" in capsys.readouterr().err


@pytest.mark.slow
def test_killed_worker_mid_orbit_gives_the_same_frames(volume):
    from warpvol.distributed import orbit_frames

    cams = wv.orbit_cameras(volume, 12)
    s = wv.RenderSettings(width=W, height=H, pixel="uint8")
    want = list(wv.Renderer(volume, TF, device="cpu").render_many(cams, s))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as c:
        pids = c.run(os.getpid)
        got = []
        for i, frame in enumerate(orbit_frames(c, volume, TF, cams, s, device="cpu", in_flight=4)):
            got.append(frame)
            if i == 2:  # frames 3..6 are queued or running: the victim holds some of them
                victim = pids[sorted(pids)[0]]
                os.kill(victim, signal.SIGKILL)
        assert len(got) == 12
        assert victim not in c.run(os.getpid).values(), "the worker was killed (its nanny started a new one)"
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w)


@pytest.mark.slow
def test_killed_worker_mid_sort_last_orbit(volume, caplog):
    cams = wv.orbit_cameras(volume, 12)
    ref = _reference(volume, early_termination=None)
    caplog.set_level("WARNING", logger="warpvol")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as c:
        dr = wv_distributed().DistributedRenderer(c, volume, TF, parts=2, brick=8, width=W, height=H,
                                                  early_termination=None)
        pids = c.run(os.getpid)
        got = []
        for i, frame in enumerate(dr.render_many(cams)):
            got.append(frame)
            if i == 2:
                os.kill(pids[dr._owners[0]], signal.SIGKILL)
        assert len(got) == 12
        resent = [r.getMessage() for r in caplog.records if r.name == "warpvol" and "sending" in r.getMessage()]
        assert resent, "frames pinned to the killed worker were sent again"
        for cam, g in zip(cams, got):
            assert np.abs(g - ref.render(cam)).max() <= 1e-6


# -- bad set-ups ------------------------------------------------------------------------------------
def test_no_workers(volume):
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as cl, \
            distributed.Client(cl) as c:
        with pytest.raises(RuntimeError, match="has no workers"):
            wv_distributed().DistributedRenderer(c, volume, TF)


def test_worker_without_warpvol(client, volume):
    victim = sorted(client.scheduler_info(n_workers=-1)["workers"])[0]
    client.run(lambda: (setattr(sys, "_warpvol_hidden", sys.modules["warpvol"]), sys.modules.__setitem__("warpvol", None)),
               workers=[victim])
    try:
        with pytest.raises(RuntimeError, match=rf"worker {victim} .*cannot import warpvol"):
            wv_distributed().DistributedRenderer(client, volume, TF, brick=8)
    finally:
        client.run(lambda: sys.modules.__setitem__("warpvol", sys._warpvol_hidden), workers=[victim])


def test_cuda_asked_on_workers_without_gpu(client, volume):
    import warp as wp

    if wp.get_cuda_device_count():
        pytest.skip("this machine has a GPU")
    with pytest.raises(RuntimeError, match=r"has no device 'cuda'.*sees cpu.*dask-cuda"):
        wv_distributed().DistributedRenderer(client, volume, TF, device="cuda", brick=8)


def test_more_parts_than_bricks(client):
    small = wv.Volume(np.random.default_rng(0).random((16, 16, 16), dtype=np.float32))
    with pytest.raises(ValueError, match="cannot split 1 bricks"):
        wv_distributed().DistributedRenderer(client, small, TF, parts=2, brick=16)


@pytest.mark.parametrize("kw, match", [({"blending": "maximum"}, "blending='composite' only"),
                                       ({"interpolation": "texture"}, "interpolation='exact'"),
                                       ({"stats": True}, "no stats or depth")])
def test_settings_slabs_cannot_render(client, volume, kw, match):
    with pytest.raises(ValueError, match=match):
        wv_distributed().DistributedRenderer(client, volume, TF, brick=8, **kw)


def wv_distributed():
    import warpvol.distributed

    return warpvol.distributed


@pytest.mark.slow
def test_example_distributed_orbit(tmp_path):
    import subprocess
    from pathlib import Path

    from PIL import Image, ImageSequence

    script = Path(__file__).resolve().parents[1] / "examples" / "distributed_orbit.py"
    env = dict(os.environ, PYTHONPATH=str(script.parents[1]) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "d.png"
    proc = subprocess.run([sys.executable, str(script), "--headless", "--device", "cpu", "--size", "48", "40",
                           "--frames", "4", "--output", str(out)], capture_output=True, text=True, timeout=600,
                          env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert str(out.resolve()) in proc.stdout
    img = np.asarray(Image.open(out).convert("RGB"), dtype=np.int16)
    left, right = img[:, :48], img[:, 48:]
    assert img.std() > 2 and np.abs(left - right).max() <= 1, "sort-last beside one process: the same picture"
    gif = out.with_suffix(".gif")
    assert str(gif.resolve()) in proc.stdout
    assert len(list(ImageSequence.Iterator(Image.open(gif)))) == 4


def test_slab_that_does_not_fit_names_the_slab_and_the_device(monkeypatch, volume):
    import warp as wp

    from warpvol.distributed.worker import SlabRenderer

    level = level_of_volume(volume, 8)
    _, slabs = kd_decompose(level, np.ones(level.grid_shape, bool), 2, apron_for(True))
    sl = slabs[1]
    data = volume.data[tuple(slice(a, b) for a, b in zip(sl.read_start, sl.read_stop))]

    def no_memory(*args, **kwargs):
        raise RuntimeError("Failed to allocate 1234 bytes on device 'cpu'")

    monkeypatch.setattr(wp, "array", no_memory)
    with pytest.raises(MemoryError, match=rf"slab 1 \({re.escape(str(sl.read_start))}\.\.{re.escape(str(sl.read_stop))} "
                                          r"voxels .* does not fit on cpu .*use more workers"):
        SlabRenderer(level, sl, data, "cpu")
