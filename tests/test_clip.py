"""Clip planes and the crop box (issue #23 item 1): kernels against the float64 reference for every
blending, a clipped ball's depth image against its closed form, lossless skipping with clipping on,
host validation, the kernel cache (values are parameters, counts are the key), and PyVista's
mapper clipping planes on the same scene."""

import numpy as np
import pytest
from test_render import W, H, mode_settings, visible_scene
from test_skip_render import MODES, cameras, sparse_scene

import warpvol as wv
from warpvol.march import built_configs
from warpvol.reference import render_reference


def scene_clip(vol, seed):
    """Two random planes through the middle third of the volume and a random oriented box."""
    rng = np.random.default_rng(100 + seed)
    c = np.asarray(vol.center)
    ext = np.asarray(vol.bounds).reshape(3, 2) @ (-1, 1)
    planes = [(tuple(c + rng.uniform(-0.15, 0.15, 3) * ext), tuple(rng.normal(size=3))) for _ in range(2)]
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    box = wv.CropBox(tuple(c + rng.uniform(-0.1, 0.1, 3) * ext), tuple(rng.uniform(0.25, 0.45, 3) * ext), axes=q)
    return planes, box


@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize("blending", wv.BLENDINGS)
def test_clipped_matches_reference(device, seed, blending):
    """Two planes and an oriented box, every registered blending: the kernel is the reference to 1e-4,
    and the cut changes the image (so a kernel that ignored the clip values would fail)."""
    vol, tf, cam, plain = visible_scene(seed, blending)
    planes, box = scene_clip(vol, seed)
    kw = dict(width=W, height=H, clip_planes=planes, crop_box=box, **mode_settings(blending, vol))
    ref = render_reference(vol, tf, cam, **kw)
    got = wv.render(vol, tf, cam, device=device, interpolation="exact", **kw)
    assert np.abs(got - ref).max() <= 1e-4
    assert np.abs(ref - plain).max() > 0.02, "the clip must remove something visible"


def ball(n=32, radius=11.0):
    """|x - centre| sampled on a 1 mm grid: its isosurface at ``radius`` is a sphere."""
    z, y, x = np.indices((n, n, n), dtype=np.float64)
    c = (n - 1) / 2
    return wv.Volume(np.sqrt((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2).astype(np.float32)), np.full(3, c)


@pytest.mark.parametrize("cut", ["plane", "box", "oriented_box"])
def test_clipped_ball_depth_has_closed_form(device, cut):
    """A ball cut by the plane z = h (kept below), looked at straight down with a parallel camera.

    Rays over the cut disc (r² < R² - (h - c)²) enter the ball at the cut, where the field does not
    cross the isovalue, so the first hit is the ball's far (lower) wall, z = c - sqrt(R² - r²);
    the others hit the top of the ball. The depth is the distance from the image plane. The same
    cut as a box (top face at h) and as a box turned about the view axis give the same image."""
    R, h_off = 11.0, 4.0
    vol, c = ball(radius=R)
    h = c[2] + h_off
    far = 100.0
    cam = wv.Camera(position=(c[0], c[1], c[2] + far), focal_point=tuple(c), view_up=(0, 1, 0),
                    parallel_projection=True, parallel_scale=14.0)
    clip = {"plane": dict(clip_planes=[((0, 0, h), (0, 0, -1))]),
            "box": dict(crop_box=(-5, 40, -5, 40, -5, h)),
            "oriented_box": dict(crop_box=wv.CropBox((c[0], c[1], h - 30), (40, 40, 30),
                                                     axes=((0.8, 0.6, 0), (-0.6, 0.8, 0), (0, 0, 1))))}[cut]
    S = 48
    r = wv.Renderer(vol, "gray-ramp", device=device, interpolation="exact")
    img = r.render(cam, width=S, height=S, blending="isosurface", isovalue=R, depth=True, step=0.25, **clip)
    depth = r.depth
    origins, dirs = cam.rays(S, S)
    rho2 = (origins[..., 0] - c[0]) ** 2 + (origins[..., 1] - c[1]) ** 2
    cut_r2 = R * R - h_off * h_off
    inner = rho2 < cut_r2 - 2.0  # a band of about a voxel around the cut's rim is left out
    outer = (rho2 > cut_r2 + 2.0) & (rho2 < R * R - 2.0)
    assert inner.sum() > 300 and outer.sum() > 100
    hit = origins + dirs * np.where(np.isfinite(depth), depth, 0.0)[..., None]
    # On the sphere (the trilinear field's isosurface is within 0.03 mm of it at R = 11 voxels) ...
    assert np.abs(np.linalg.norm(hit - c, axis=-1)[inner | outer] - R).max() < 0.03
    # ... on its far wall under the cut, on its top elsewhere, and never above the cut.
    assert np.all(hit[inner][:, 2] < c[2] - 1.0) and np.all(hit[outer][:, 2] > c[2] + 1.0)
    assert np.all(hit[inner | outer][:, 2] <= h + 1e-3)
    assert np.all(img[rho2 > R * R + 2.0][:, 3] == 0)  # nothing beside the ball


@pytest.mark.parametrize("blending", ["composite", "maximum"])
def test_skipping_is_lossless_with_clipping(device, blending):
    """Every skip mode of the registry gives the skip="none" image with a plane and a box on (1e-5),
    on five cameras (inside, grazing, parallel...); the clip removes part of what is drawn."""
    vol, tf = sparse_scene(1)
    planes, box = scene_clip(vol, 0)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=4, clip_planes=planes[:1],
                    crop_box=box)
    for name, cam in cameras(vol).items():
        plain = r.render(cam, width=20, height=16, blending=blending, skip="none", clip_planes=(), crop_box=None)
        base = r.render(cam, width=20, height=16, blending=blending, skip="none")
        if name == "orbit":
            assert np.abs(plain - base).max() > 0.02
        for skip in MODES:
            got = r.render(cam, width=20, height=16, blending=blending, skip=skip)
            assert np.abs(got - base).max() <= 1e-5, (name, skip)


def test_moving_a_plane_or_the_box_compiles_nothing():
    vol, c = ball(n=12, radius=4.0)
    r = wv.Renderer(vol, "gray-ramp", device="cpu", interpolation="exact", skip="none")
    s = r.settings.replace(width=8, height=8, clip_planes=[(tuple(c), (1, 0, 0))], crop_box=(0, 9, 0, 9, 0, 9))
    first = r.render(settings=s)
    before = len(built_configs())
    moved = r.render(settings=s.replace(clip_planes=[(tuple(c + 2), (1, 1, 0))], crop_box=(2, 9, 0, 7, 1, 9)))
    assert len(built_configs()) == before
    assert np.abs(moved - first).max() > 0.01  # the new values reached the kernel
    cfg = s.config()
    assert (cfg.clip_planes, cfg.crop_box) == (1, True)
    assert cfg == s.replace(clip_planes=[((5, 5, 5), (0, 0, 1))]).config()
    assert cfg != s.replace(clip_planes=[(tuple(c), (1, 0, 0))] * 2).config()
    plain = wv.RenderSettings().config()
    assert {"clip planes", "crop box"} <= set(plain.left_out())
    assert "clip planes" not in cfg.left_out() and "crop box" not in cfg.left_out()


def test_settings_check_clip_values():
    s = wv.RenderSettings(clip_planes=[((0, 0, 0), (0, 0, 2))], crop_box=[0, 1, 0, 2, 0, 3])
    assert s.clip_planes == (wv.ClipPlane((0, 0, 0), (0, 0, 1)),)
    assert s.crop_box == wv.CropBox((0.5, 1.0, 1.5), (0.5, 1.0, 1.5))
    assert s.crop_box.bounds == (0.0, 1.0, 0.0, 2.0, 0.0, 3.0)
    hash(s)
    with pytest.raises(ValueError, match="over the 6"):
        wv.RenderSettings(clip_planes=[((0, 0, 0), (1, 0, 0))] * 7)
    with pytest.raises(ValueError, match="non-zero"):
        wv.RenderSettings(clip_planes=[((0, 0, 0), (0, 0, 0))])
    with pytest.raises(ValueError, match=r"clip_planes=\[\(point, normal\)\]"):
        wv.RenderSettings(clip_planes=((0, 0, 0), (1, 0, 0)))
    with pytest.raises(ValueError, match="3 finite numbers"):
        wv.RenderSettings(clip_planes=[((0, 0, float("nan")), (1, 0, 0))])
    with pytest.raises(ValueError, match="min < max"):
        wv.RenderSettings(crop_box=(0, 1, 2, 1, 0, 1))
    with pytest.raises(ValueError, match="6 finite numbers"):
        wv.RenderSettings(crop_box=(0, 1, 2))
    with pytest.raises(ValueError, match="orthogonal"):
        wv.CropBox((0, 0, 0), (1, 1, 1), axes=((1, 0, 0), (1, 1, 0), (0, 0, 1)))
    with pytest.raises(ValueError, match="half_size"):
        wv.CropBox((0, 0, 0), (1, 0, 1))


@pytest.mark.parametrize("normal, unit", [((1e300, 0, 0), (1, 0, 0)), ((1e-300, 0, 0), (1, 0, 0)),
                                          ((-1e300, 1e300, 0), (-2 ** -0.5, 2 ** -0.5, 0)),
                                          ((0, 5e-324, 0), (0, 1, 0)), ((1e-300, 0, 1e300), (0, 0, 1))])
def test_extreme_clip_normals_keep_their_direction(normal, unit):
    """Issue 29 item 7: (1e300, 0, 0) squared to inf and became (0, 0, 0), clipping nothing;
    (1e-300, 0, 0) squared to 0 and was refused. Both are directions: normalised safely."""
    plane = wv.ClipPlane((0, 0, 0), normal)
    np.testing.assert_allclose(plane.normal, unit, atol=1e-15)
    pts = np.array([unit, np.negative(unit)], dtype=np.float64)
    assert plane.keeps(pts).tolist() == [True, False]  # it clips
    box = wv.CropBox((0, 0, 0), (1, 1, 1), axes=((1e300, 0, 0), (0, 1e-300, 0), (0, 0, -1e300)))
    np.testing.assert_array_equal(box.axes, ((1, 0, 0), (0, 1, 0), (0, 0, -1)))
    with pytest.raises(ValueError, match=r"clip plane normal must be a non-zero vector, got \(0.0, -0.0, 0\)"):
        wv.ClipPlane((0, 0, 0), (0.0, -0.0, 0))
    with pytest.raises(ValueError, match="3 finite numbers"):
        wv.ClipPlane((0, 0, 0), (1e309, 0, 0))  # inf itself stays refused


def test_box_planes_and_contains_agree():
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    box = wv.CropBox((1, 2, 3), (2, 3, 4), axes=q)
    pts = rng.uniform(-6, 10, (2000, 3))
    by_planes = np.all([p.keeps(pts) for p in box.planes()], axis=0)
    np.testing.assert_array_equal(box.contains(pts), by_planes)
    assert 50 < box.contains(pts).sum() < 1950


# ------------------------------------------------------------------------------------------
# PyVista (VTK's GPU ray caster with mapper clipping planes)
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pv():
    pyvista = pytest.importorskip("pyvista")
    try:
        pl = pyvista.Plotter(off_screen=True, window_size=(8, 8))
        pl.add_mesh(pyvista.Sphere())
        pl.screenshot(return_img=True)
        pl.close()
    except Exception as e:  # noqa: BLE001  (any failure to render off-screen means: skip)
        pytest.skip(f"PyVista cannot render off-screen here: {e}")
    return pyvista


@pytest.mark.slow
def test_clip_planes_agree_with_pyvista(pv):
    """Two planes and a box (as VTK's six box planes): VTK's mapper clipping against warpvol, composite,
    64², step 0.5 mm: mean |Δ| ≤ 0.01, |mean Δ| ≤ 0.005, PSNR ≥ 35 dB, under 3 % of pixels off by
    more than 0.05 and none by more than 0.2.

    Measured on llvmpipe (VTK 9.7): mean |Δ| 0.0064, mean Δ -0.0003, PSNR 39.1 dB, 1.9 % of pixels
    over 0.05, max 0.13 (planes alone: mean Δ +0.003; the box alone: -0.0025, max 0.05). The
    plain scene (tests/test_compare.py) differs by 0.0021: a cut face exposes the dense inside,
    where the two renderers' different first samples (VTK steps from the clipped entry point,
    warpvol keeps its eye-anchored lattice) weigh most; the largest differences sit on the cut
    edges, where one renderer's ray keeps a sample the other drops."""
    import vtk
    from test_compare import SCENE_TF, smooth_scene

    from warpvol.image import composite
    from warpvol.metrics import max_abs, mean_abs, psnr

    vol = smooth_scene()
    c = np.asarray(vol.center)
    planes = [wv.ClipPlane(tuple(c + (2, 0, 0)), (-1, 0.2, 0)), wv.ClipPlane(tuple(c - (0, 0, 3)), (0, 0.3, 1))]
    b = np.asarray(vol.bounds)
    box = wv.CropBox.from_bounds(b + np.array([3, -2, 2, -4, 1, -3]))
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20, zoom=1.5)
    kw = dict(width=64, height=64, step=0.5)
    a = composite(wv.Renderer(vol, SCENE_TF, device="cpu", interpolation="exact").render(
        cam, clip_planes=planes, crop_box=box, **kw))
    plain_a = composite(wv.render(vol, SCENE_TF, cam, device="cpu", interpolation="exact", **kw))
    with wv.PyVistaRenderer(vol, SCENE_TF, **kw) as p:
        for plane in (*planes, *box.planes()):
            vp = vtk.vtkPlane()
            vp.SetOrigin(*plane.point)
            vp.SetNormal(*plane.normal)  # VTK's mapper keeps the side the normal points into, as warpvol
            p.mapper.AddClippingPlane(vp)
        bimg = p.render(cam)
    msg = f"mean {mean_abs(a, bimg):.4f} max {max_abs(a, bimg):.4f} psnr {psnr(a, bimg):.1f}"
    assert mean_abs(a, plain_a) > 0.02, "the cut removes something visible"
    d = np.abs(a - bimg).max(axis=-1)
    msg += f" over-0.05 {np.mean(d > 0.05):.3f} bias {np.mean(a - bimg):+.4f}"
    assert mean_abs(a, bimg) <= 0.01, msg
    assert abs(float(np.mean(a - bimg))) <= 0.005, msg
    assert np.mean(d > 0.05) <= 0.03 and d.max() <= 0.2, msg
    assert psnr(a, bimg) >= 35, msg


def test_the_viewer_keeps_the_clip_settings():
    """wv.Viewer(settings=RenderSettings(clip_planes=..., crop_box=...)) and `warpvol view --clip-plane/--crop`
    (test_cli_options) reach every frame the viewer draws."""
    pytest.importorskip("trame")
    vol, c = ball(n=12, radius=4.0)
    s = wv.RenderSettings(clip_planes=[(tuple(c), (1, 0, 0))], crop_box=(0, 9, 0, 9, 0, 9))
    v = wv.Viewer(vol, device="cpu", settings=s)
    for quality in ("interactive", "still", "full"):
        f = v.session.frame_settings(quality)
        assert (f.clip_planes, f.crop_box) == (s.clip_planes, s.crop_box), quality
