"""Opaque meshes inside the volume (issue #23 item 2): kernels against the float64 reference (brute-force
ray-triangle tests) for every blending, a sphere mesh inside a box volume against its closed form,
lossless skipping with a mesh, the kernel cache, the Mesh sources (arrays, PolyData, isosurface)
and their checks, and PyVista's own mesh + volume render."""

import numpy as np
import pytest
from test_clip import pv  # noqa: F401  (the off-screen PyVista fixture)
from test_render import W, H, mode_settings, visible_scene
from test_skip_render import MODES, cameras, sparse_scene

import warpvol as wv
from warpvol.march import built_configs
from warpvol.reference import render_reference

pyvista = pytest.importorskip("pyvista")


def scene_meshes(vol, seed):
    """A sphere and a box (quads, triangulated) inside the volume, with different materials."""
    rng = np.random.default_rng(200 + seed)
    c = np.asarray(vol.center)
    ext = np.asarray(vol.bounds).reshape(3, 2) @ (-1, 1)
    r = 0.2 * float(ext.min())
    s = wv.Mesh.from_pyvista(pyvista.Sphere(radius=r, center=c + rng.uniform(-0.1, 0.1, 3) * ext,
                                            theta_resolution=10, phi_resolution=10), color=(1.0, 0.5, 0.1))
    b = wv.Mesh.from_pyvista(pyvista.Cube(center=c + rng.uniform(-0.3, 0.3, 3) * ext, x_length=r, y_length=1.5 * r,
                                          z_length=0.8 * r), color="seagreen", ambient=0.3, specular=0.6)
    return [s, b]


@pytest.mark.parametrize("blending", wv.BLENDINGS)
def test_meshes_match_reference(device, blending):
    """Two meshes and a clip plane in a random scene, every blending: the kernel is the reference to 1e-4,
    and the meshes show (the image differs from the scene without them)."""
    vol, tf, cam, plain = visible_scene(1, blending)
    c = tuple(vol.center)
    kw = dict(width=W, height=H, meshes=scene_meshes(vol, 0), clip_planes=[(c, (0.3, 1.0, 0.2))],
              **mode_settings(blending, vol))
    ref = render_reference(vol, tf, cam, **kw)
    got = wv.render(vol, tf, cam, device=device, interpolation="exact", **kw)
    assert np.abs(got - ref).max() <= 1e-4
    assert np.abs(ref - render_reference(vol, tf, cam, **dict(kw, meshes=()))).max() > 0.05


def test_sphere_in_a_box_has_closed_form(device):
    """A box of constant value (colour Cv, opacity a per mm) holding an unlit sphere mesh of colour Cm,
    seen straight down with a parallel camera, step s. A ray over the sphere samples the lattice from
    the box's top face down to the sphere's top, n samples, so the pixel is A Cv + (1 - A) Cm with
    A = 1 - (1 - a)^(n s); beside the sphere, the whole box: A alone. A sphere mesh of 60 x 60
    facets lies within 0.012 mm of the true sphere; pixels whose hit is that close to a lattice
    sample are left out (which side the sample falls is not the closed form's to say). A second
    sphere above the box hides the volume: there the pixel is its own colour."""
    n, s, a, R = 24, 0.5, 0.04, 6.0
    vol = wv.Volume(np.full((n, n, n), 0.5, np.float32))
    cv, cm, top = np.array([0.2, 0.4, 1.0]), np.array([1.0, 0.5, 0.0]), np.array([0.0, 1.0, 0.0])
    tf = wv.TransferFunction([(0, tuple(cv)), (1, tuple(cv))], [(0, a), (1, a)])
    c = np.full(3, (n - 1) / 2)
    unlit = dict(ambient=1.0, diffuse=0.0, specular=0.0)
    inside = wv.Mesh.from_pyvista(pyvista.Sphere(radius=R, center=c, theta_resolution=60, phi_resolution=60),
                                  color=tuple(cm), **unlit)
    above = wv.Mesh.from_pyvista(pyvista.Sphere(radius=2.0, center=(3.0, 3.0, n + 5.0)), color=tuple(top), **unlit)
    # The eye at z = 200.2: the box faces fall between lattice samples (0.2 and 0.7 steps off), so the
    # sample count does not hang on rounding.
    cam = wv.Camera(position=(c[0], c[1], 200.2), focal_point=tuple(c), view_up=(0, 1, 0),
                    parallel_projection=True, parallel_scale=(n - 1) / 2)
    S = 40
    img = wv.render(vol, tf, cam, device=device, width=S, height=S, step=s, interpolation="exact",
                    early_termination=None, meshes=[inside, above]).astype(np.float64)
    origins, _ = cam.rays(S, S)
    t_face = origins[..., 2] - (n - 1)  # the parameter runs from the image plane, which sits at the eye
    rho2 = (origins[..., 0] - c[0]) ** 2 + (origins[..., 1] - c[1]) ** 2
    t_hit = origins[..., 2] - (c[2] + np.sqrt(np.clip(R * R - rho2, 0, None)))
    over = rho2 < (R - 0.3) ** 2
    beside = (rho2 > (R + 0.3) ** 2) & (np.abs(origins[..., :2] - 3.0).max(axis=-1) > 2.5)
    beside &= np.all((origins[..., :2] > 0.01) & (origins[..., :2] < n - 1.01), axis=-1)
    t_end = np.where(over, t_hit, origins[..., 2])  # beside: the box's bottom face is at z = 0
    frac = t_end / s - np.round(t_end / s)
    clean = np.abs(frac) > 0.03
    k0, k1 = np.ceil(t_face / s), np.floor(t_end / s)
    A = 1.0 - (1.0 - a) ** ((k1 - k0 + 1) * s)
    expected = np.where(over[..., None], A[..., None] * cv + (1 - A[..., None]) * cm, A[..., None] * cv)
    for where in (over & clean, beside & clean):
        assert where.sum() > 100
        np.testing.assert_allclose(img[where][:, :3], expected[where], atol=2e-5)
    np.testing.assert_allclose(img[over][:, 3], 1.0, atol=1e-6)  # an opaque mesh under it
    hidden = np.linalg.norm(origins[..., :2] - 3.0, axis=-1) < 1.5
    assert hidden.sum() >= 4
    np.testing.assert_allclose(img[hidden], np.tile([*top, 1.0], (hidden.sum(), 1)), atol=1e-6)


def test_skipping_is_lossless_with_a_mesh(device):
    vol, tf = sparse_scene(2)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=4, meshes=scene_meshes(vol, 1))
    for name, cam in cameras(vol).items():
        base = r.render(cam, width=20, height=16, skip="none")
        for skip in MODES:
            got = r.render(cam, width=20, height=16, skip=skip)
            assert np.abs(got - base).max() <= 1e-5, (name, skip)


def test_a_new_mesh_compiles_nothing():
    vol = wv.Volume(np.random.default_rng(0).random((10, 11, 12)).astype(np.float32))
    r = wv.Renderer(vol, "gray-ramp", device="cpu", interpolation="exact", skip="none", width=8, height=8)
    one, two = scene_meshes(vol, 0), scene_meshes(vol, 1)
    a = r.render(meshes=one)
    before = len(built_configs())
    b = r.render(meshes=two)
    assert len(built_configs()) == before and np.abs(a - b).max() > 0.01
    assert r.config(meshes=one) == r.config(meshes=two[:1])
    assert r.config(meshes=one).meshes and "meshes" in r.config().left_out()
    np.testing.assert_array_equal(r.render(meshes=one), a)  # back to the first meshes: the same frame


def test_mesh_sources_and_checks():
    cube = wv.Mesh.from_pyvista(pyvista.Cube())  # six quads
    assert cube.n_faces == 12 and cube.faces.dtype == np.int32 and not cube.points.flags.writeable
    np.testing.assert_allclose(np.linalg.norm(cube.normals, axis=1), 1.0)
    s = wv.RenderSettings(meshes=pyvista.Sphere())  # a PolyData is taken as it is
    assert len(s.meshes) == 1 and isinstance(s.meshes[0], wv.Mesh) and s.config().meshes
    z, y, x = np.indices((20, 20, 20), dtype=np.float64)
    ball = wv.Volume(np.sqrt((x - 9.5) ** 2 + (y - 9.5) ** 2 + (z - 9.5) ** 2).astype(np.float32),
                     spacing=(0.5, 0.5, 0.5), origin=(10, 20, 30))
    iso = wv.Mesh.isosurface(ball, 7.0, color="red")
    radius = np.linalg.norm(iso.points - np.asarray(ball.center), axis=1)
    np.testing.assert_allclose(radius, 3.5, atol=0.05)  # 7 voxels of 0.5 mm, in world mm
    with pytest.raises(ValueError, match="no isosurface at 99"):
        wv.Mesh.isosurface(ball, 99.0)
    with pytest.raises(ValueError, match="index vertices 0..2"):
        wv.Mesh(np.eye(3), [[0, 1, 3]])
    with pytest.raises(ValueError, match=r"\(M, 3\) integer"):
        wv.Mesh(np.eye(3), [[0.0, 1.0, 2.0]])
    with pytest.raises(ValueError, match="degenerate"):
        wv.Mesh(np.zeros((3, 3)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="colour name"):
        wv.Mesh(np.eye(3), [[0, 1, 2]], color="no-such-colour")
    with pytest.raises(ValueError, match=r"meshes\[0\] must be a warpvol.Mesh"):
        wv.RenderSettings(meshes=[np.eye(3)])
    with pytest.raises(TypeError, match="extract_surface"):
        wv.Mesh.from_pyvista(pyvista.ImageData(dimensions=(3, 3, 3)))


@pytest.mark.slow
@pytest.mark.parametrize("lit", [False, True], ids=["unlit", "lit"])
def test_mesh_in_volume_agrees_with_pyvista(pv, lit):  # noqa: F811
    """A sphere inside the semi-transparent scene of tests/test_compare.py, drawn by PyVista (add_mesh,
    smooth shading, its GPU volume mapper composites over the opaque geometry's depth) and by warpvol,
    64², step 0.5 mm, perspective: PSNR ≥ 40 dB unlit and ≥ 35 dB lit, mean |Δ| ≤ 0.006 and 0.008.

    Measured on llvmpipe (VTK 9.7): unlit 45.0 dB, mean |Δ| 0.0030; lit (ambient 0.2, diffuse 0.8)
    39.2 dB, mean |Δ| 0.0050: VTK shades per vertex (Gouraud) and warpvol per pixel (normals
    interpolated), and the silhouette pixels are VTK's rasterised triangles against warpvol's ray hits."""
    from test_compare import SCENE_TF, smooth_scene

    from warpvol.image import composite
    from warpvol.metrics import mean_abs, psnr

    vol = smooth_scene()
    sphere = pyvista.Sphere(radius=6, center=np.asarray(vol.center) + (2, 0, 0), theta_resolution=40,
                            phi_resolution=40)
    mat = dict(ambient=0.2, diffuse=0.8, specular=0.0) if lit else dict(ambient=1.0, diffuse=0.0, specular=0.0)
    mesh = wv.Mesh.from_pyvista(sphere, color=(0.9, 0.3, 0.2), specular_power=10, **mat)
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20, zoom=1.5)
    kw = dict(width=64, height=64, step=0.5)
    a = composite(wv.render(vol, SCENE_TF, cam, device="cpu", interpolation="exact", meshes=[mesh], **kw))
    with wv.PyVistaRenderer(vol, SCENE_TF, **kw) as p:
        p.plotter.add_mesh(sphere, color=(0.9, 0.3, 0.2), smooth_shading=True, specular_power=10, **mat)
        b = p.render(cam)
    plain = composite(wv.render(vol, SCENE_TF, cam, device="cpu", interpolation="exact", **kw))
    msg = f"psnr {psnr(a, b):.1f} mean {mean_abs(a, b):.4f}"
    assert np.abs(a - plain).max() > 0.2 and mean_abs(a, plain) > 0.01, "the mesh shows"
    assert psnr(a, b) >= (35 if lit else 40), msg
    assert mean_abs(a, b) <= (0.008 if lit else 0.006), msg


def test_a_camera_batch_draws_what_single_frames_draw():
    """render_batch carries the clip values and the meshes in each camera's ray struct."""
    vol = wv.Volume(np.random.default_rng(0).random((10, 11, 12)).astype(np.float32))
    r = wv.Renderer(vol, "gray-ramp", device="cpu", width=8, height=8)
    cams = [wv.Camera.orbit(vol, azimuth=a) for a in (0, 90)]
    kw = dict(meshes=scene_meshes(vol, 0), clip_planes=[(tuple(vol.center), (1, 0, 0))], crop_box=(0, 9, 0, 8, 1, 9))
    batch = r.render_batch(cams, **kw)
    np.testing.assert_array_equal(batch, np.stack([r.render(c, **kw) for c in cams]))
    assert np.abs(batch - r.render_batch(cams)).max() > 0.05
