"""The same scene streamed (issue #30 item 5): clip planes and crop boxes cut a streamed volume's
rays as they cut the in-core one's (the skeleton's clipped ray set-up, warpvol/march/clip.py), so a
clipped streamed frame at ``lod_factor=0`` equals the in-core clipped frame bit for bit, and what
is cut away is never requested or read. (ad0571d refused them: "streamed volumes do not take
clip_planes, crop_box yet".) Opaque meshes end a streamed volume's rays as they end the in-core
one's, so a streamed frame with meshes equals the in-core one too."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("zarr")
pytest.importorskip("tensorstore")
pytest.importorskip("ome_zarr_models")

import warpvol as wv  # noqa: E402
from warpvol.streaming import StreamingRenderer  # noqa: E402

W, H = 40, 32
TF = wv.TransferFunction.from_pyvista("viridis", clim=(120.0, 1000.0), opacity=[0.0, 0.0, 0.5, 1.0])


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from test_streaming import blob

    vol = blob()
    path = wv.save_ome_zarr(vol, tmp_path_factory.mktemp("scene") / "s.ome.zarr", chunks=8, progress=False)
    lo, hi = vol.bounds[0::2], vol.bounds[1::2]  # (x, y, z) min / max, mm
    c = [(a + b) / 2 for a, b in zip(lo, hi)]
    box = wv.CropBox(center=(c[0] + 4.0, c[1], c[2]), half_size=[0.15 * (b - a) for a, b in zip(lo, hi)],
                     axes=((0.8, 0.6, 0.0), (-0.6, 0.8, 0.0), (0.0, 0.0, 1.0)))  # oriented
    planes = [(c, (0.3, 1.0, 0.2)), ((c[0] + 2.0, c[1], c[2]), (-1.0, 0.0, 0.1))]
    return vol, path, planes, box


CASES = [("composite", "none", dict(shade=True)), ("maximum", "block", {}), ("isosurface", "chebyshev",
         dict(isovalue=700.0)), ("average", "anisotropic", {})]


@pytest.mark.parametrize("blending, skip, extra", CASES, ids=[f"{b}-{s}" for b, s, _ in CASES])
@pytest.mark.parametrize("cut", ["planes", "box", "both"])
def test_a_clipped_streamed_frame_equals_the_in_core_one(scene, blending, skip, extra, cut):
    vol, path, planes, box = scene
    clip = dict(clip_planes=planes if cut != "box" else (), crop_box=box if cut != "planes" else None)
    cam = wv.Camera.orbit(vol, azimuth=35.0, elevation=20.0)
    kw = dict(width=W, height=H, blending=blending, skip=skip, interpolation="exact", **extra)
    want = wv.Renderer(vol, TF, device="cpu", **kw).render(cam, **clip)
    whole = wv.Renderer(vol, TF, device="cpu", **kw).render(cam)
    assert np.count_nonzero(want[..., 3]) > 0 and np.abs(want - whole).max() > 0.05  # the cut shows
    r = StreamingRenderer(wv.open_multiscale(path), TF, device="cpu", memory_budget="16 MiB", lod_factor=0, **kw)
    got = r.render(cam, **clip)
    assert r.coarse_pixels == 0
    assert np.array_equal(got, want)
    r.close()


def test_what_a_crop_box_cuts_away_is_never_read(scene):
    vol, path, planes, box = scene
    cam = wv.Camera.orbit(vol, azimuth=35.0, elevation=20.0)
    kw = dict(width=W, height=H, skip="none", lod_factor=0, memory_budget="16 MiB")
    small = wv.CropBox.from_bounds([v for a, b in zip(vol.bounds[0::2], vol.bounds[1::2])
                                    for v in (a + 0.4 * (b - a), b - 0.4 * (b - a))])
    cropped = StreamingRenderer(wv.open_multiscale(path), TF, device="cpu", **kw)
    cropped.render(cam, crop_box=small)
    full = StreamingRenderer(wv.open_multiscale(path), TF, device="cpu", **kw)
    full.render(cam)
    level0 = [b for k, b in cropped.loader.log if k == 0]
    assert 0 < len(level0) < len([b for k, b in full.loader.log if k == 0]) / 2
    ms = cropped.multiscale
    for b in level0:  # every level-0 brick read touches the box (with the one-voxel reach of a sample)
        start, stop = ms.levels[0].brick_bounds(b)
        corners = np.array([[x, y, z] for z in (start[0] - 1, stop[0]) for y in (start[1] - 1, stop[1])
                            for x in (start[2] - 1, stop[2])], dtype=np.float64)
        world = corners @ vol.index_to_world[:3, :3].T + vol.index_to_world[:3, 3]
        lo, hi = world.min(axis=0), world.max(axis=0)
        blo, bhi = np.asarray(small.center) - small.half_size, np.asarray(small.center) + small.half_size
        assert np.all(hi >= blo) and np.all(lo <= bhi), b
    cropped.close()
    full.close()


@pytest.mark.parametrize("with_planes", [False, True])
def test_a_streamed_frame_with_meshes_equals_the_in_core_one(scene, with_planes):
    vol, path, planes, box = scene
    c = np.asarray(vol.center)
    # two triangles through the blob's middle, facing the camera at different depths, one coloured
    tri = wv.Mesh(np.array([c + (-15.0, -12.0, 0.0), c + (15.0, -12.0, 0.0), c + (0.0, 14.0, 3.0)]),
                  np.array([[0, 1, 2]]), color=(1.0, 0.2, 0.1))
    back = wv.Mesh(np.array([c + (-6.0, -6.0, -9.0), c + (8.0, -5.0, -9.0), c + (1.0, 9.0, -8.0)]),
                   np.array([[0, 1, 2]]))
    cam = wv.Camera.orbit(vol, azimuth=35.0, elevation=20.0)
    kw = dict(width=W, height=H, skip="chebyshev", interpolation="exact", shade=True)
    extra = dict(meshes=[tri, back], clip_planes=planes[:1] if with_planes else ())
    want = wv.Renderer(vol, TF, device="cpu", **kw).render(cam, **extra)
    plain = wv.Renderer(vol, TF, device="cpu", **kw).render(cam, clip_planes=extra["clip_planes"])
    assert np.abs(want - plain).max() > 0.05  # the meshes show
    r = StreamingRenderer(wv.open_multiscale(path), TF, device="cpu", memory_budget="16 MiB", lod_factor=0, **kw)
    got = r.render(cam, **extra)
    assert r.coarse_pixels == 0
    assert np.array_equal(got, want)
    r.close()
