"""warpvol.metrics (image metrics) and warpvol.pyvista_compare (warpvol against PyVista's GPU ray caster).

The PyVista tests render off-screen (EGL / OSMesa; llvmpipe on a machine without a GPU) and are
skipped when PyVista is missing or cannot open an off-screen window. Sizes are tiny; nothing here
asserts timings.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import warpvol as wv
from pathlib import Path

from warpvol.metrics import max_abs, mean_abs, metrics, psnr, ssim
from warpvol.pyvista_compare import (
    ComparisonResult,
    PyVistaRenderer,
    apply_camera,
    compare,
    pyvista_blendings,
    pyvista_render,
)

#: The PyVista conventions page (what the harness overrides and what still differs).
PYVISTA_PAGE = Path(__file__).resolve().parents[1] / "docs" / "pyvista.md"
from warpvol.image import composite


# ------------------------------------------------------------------------------------------
# Metrics
# ------------------------------------------------------------------------------------------
def test_psnr_identical_is_inf():
    a = np.random.default_rng(0).random((16, 16, 3))
    assert psnr(a, a) == math.inf


def test_psnr_known_values():
    a = np.zeros((8, 8, 3))
    assert psnr(a, a + 0.1) == pytest.approx(20.0)  # MSE 0.01
    assert psnr(a, a + 0.01) == pytest.approx(40.0)
    assert psnr(a, a + 0.1, peak=10.0) == pytest.approx(40.0)
    b = a.copy()
    b[0, 0, 0] = 1.0  # MSE = 1 / 192
    assert psnr(a, b) == pytest.approx(10 * math.log10(192))


def test_mean_and_max_abs():
    a = np.zeros((4, 4))
    b = np.zeros((4, 4))
    b[1, 2] = -0.5
    b[3, 3] = 0.25
    assert mean_abs(a, b) == pytest.approx(0.75 / 16)
    assert max_abs(a, b) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="shape"):
        mean_abs(a, np.zeros((4, 5)))


def test_ssim_identical_is_one():
    a = np.random.default_rng(1).random((32, 40, 3))
    assert ssim(a, a) == pytest.approx(1.0)
    assert ssim(a[..., 0], a[..., 0]) == pytest.approx(1.0)


def test_ssim_decreases_with_noise():
    rng = np.random.default_rng(2)
    y, x = np.mgrid[0:48, 0:48] / 47.0
    img = np.stack([x, y, 0.5 * (x + y)], axis=-1)
    values = [ssim(img, np.clip(img + rng.normal(0.0, s, img.shape), 0, 1)) for s in (0.0, 0.02, 0.05, 0.1, 0.2)]
    assert values[0] == pytest.approx(1.0)
    assert all(b < a for a, b in zip(values, values[1:])), values


def test_ssim_of_constant_images_has_closed_form():
    # Constant images: variances and covariance vanish, so SSIM = (2 mu_a mu_b + C1) / (mu_a² + mu_b² + C1).
    c1 = 0.01**2
    a = np.full((20, 20), 0.3)
    b = np.full((20, 20), 0.5)
    assert ssim(a, b) == pytest.approx((2 * 0.3 * 0.5 + c1) / (0.3**2 + 0.5**2 + c1))


def test_ssim_needs_room_for_the_window():
    with pytest.raises(ValueError, match="at least 11x11"):
        ssim(np.zeros((8, 8)), np.zeros((8, 8)))


def test_metrics_dict():
    a = np.zeros((16, 16, 3))
    m = metrics(a, a)
    assert set(m) == {"psnr", "ssim", "mean_abs", "max_abs"}
    assert m["psnr"] == math.inf and m["ssim"] == pytest.approx(1.0) and m["max_abs"] == 0.0


def test_orbit_cameras_turn_once_about_the_volume():
    """The one orbit helper: Camera.orbit at evenly spaced azimuths, the last one short of 360°."""
    vol = wv.Volume(np.zeros((4, 5, 6), np.float32), spacing=(1.0, 1.2, 0.8))
    cams = wv.orbit_cameras(vol, 8, azimuth=10, elevation=25, zoom=1.3)
    assert len(cams) == 8
    for k, c in enumerate(cams):
        assert c == wv.Camera.orbit(vol, azimuth=10 + 45 * k, elevation=25, zoom=1.3)
    focal = np.asarray(vol.center)
    offsets = [np.asarray(c.position) - focal for c in cams]
    for c, o in zip(cams, offsets):
        assert np.linalg.norm(o) == pytest.approx(cams[0].distance)
        assert o[2] == pytest.approx(offsets[0][2])  # turned about the volume's up axis (+z)
        assert c.view_angle == cams[0].view_angle and np.allclose(c.focal_point, focal)
    cosines = [np.dot(offsets[k], offsets[(k + 1) % 8]) for k in range(8)]
    assert np.allclose(cosines, cosines[0])  # equal 45° steps, and the last one back to the first
    assert wv.movie.orbit_cameras is wv.orbit_cameras
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="frames must be a positive integer"):
            wv.orbit_cameras(vol, bad)


# ------------------------------------------------------------------------------------------
# PyVista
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


def smooth_scene(n: int = 24, spacing=(1.0, 1.2, 0.8)) -> wv.Volume:
    """Two Gaussian blobs plus a ramp along z (so the field is non-zero on the box faces), float32."""
    sp = np.asarray(spacing)
    z, y, x = np.meshgrid(*[np.arange(n) * s for s in sp[::-1]], indexing="ij")
    ext = (n - 1) * sp

    def blob(c, s):
        c = np.asarray(c) * ext
        return np.exp(-((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) / (2 * s * s))

    d = 0.9 * blob((0.4, 0.45, 0.5), 5.0) + 0.7 * blob((0.7, 0.6, 0.35), 3.5) + 0.25 * z / ext[2]
    return wv.Volume(d.astype(np.float32), spacing=spacing, origin=(3.0, -2.0, 1.0))


SCENE_TF = wv.TransferFunction(
    [(0.0, (0.1, 0.2, 0.9)), (0.5, (0.9, 0.5, 0.1)), (1.0, (1.0, 1.0, 0.8))],
    [(0.0, 0.0), (0.15, 0.02), (0.5, 0.15), (1.0, 0.6)],
    name="test-ramp",
)


def _pair_images(volume, camera, blending, **kw):
    r = wv.Renderer(volume, SCENE_TF, device="cpu", interpolation="exact")
    a = composite(r.render(camera, width=64, height=64, step=0.5, blending=blending, **kw))
    b = pyvista_render(volume, SCENE_TF, camera, width=64, height=64, step=0.5, blending=blending, **kw)
    return a, b


def _not_empty(img):
    assert img.mean() > 0.03 and np.mean(img.max(axis=-1) > 0.05) > 0.2, "image is (nearly) empty"


@pytest.mark.slow
@pytest.mark.parametrize("parallel", [False, True], ids=["perspective", "parallel"])
def test_composite_agrees_with_pyvista(pv, parallel):
    """Composite, same camera / step (0.5 mm) / transfer function: mean |Δ| ≤ 0.006, max |Δ| ≤ 0.05.

    Measured on llvmpipe (VTK 9.7): mean |Δ| 0.0021 (perspective) and 0.0022 (parallel), max
    0.016, PSNR 49.5 dB. What is left is (1) PyVista's 8-bit read-back, a uniform ±0.5/255 error
    worth ≈ 0.001 of mean |Δ| on its own; (2) sample placement: VTK starts each ray one step
    inside the box and steps from there (about half a sample fewer per ray on average), warpvol
    uses a lattice anchored at the eye, which makes warpvol ≈ 0.001 brighter on average here; (3)
    VTK's transfer-function tables (≥ 1024 texel-centred entries over the data range vs warpvol's
    4096 over the TF domain) and early termination at 1 − 1/255 vs 1 − 1/512. The tolerance is
    about three times the measured mean so a GPU OpenGL driver passes too; a wrong opacity unit
    distance, nearest-neighbour interpolation, a moved camera or 8-bit opacities each cost ≥ 0.02.
    """
    vol = smooth_scene()
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20, zoom=1.5, parallel_projection=parallel)
    a, b = _pair_images(vol, cam, "composite")
    _not_empty(a)
    _not_empty(b)
    assert mean_abs(a, b) <= 0.006
    assert max_abs(a, b) <= 0.05
    assert abs(float(np.mean(a - b))) <= 0.003  # no systematic brightness difference
    assert ssim(a, b) >= 0.99


@pytest.mark.slow
@pytest.mark.parametrize("parallel", [False, True], ids=["perspective", "parallel"])
def test_maximum_agrees_with_pyvista(pv, parallel):
    """MIP: mean |Δ| ≤ 0.004, max |Δ| ≤ 0.06.

    Measured: mean |Δ| 0.0009–0.0010, max 0.031 at a few silhouette pixels of the box, where one
    renderer's ray clips a corner the other misses. Both map the maximum through the colour and
    the *uncorrected* opacity (VTK corrects opacity only for composite), premultiplied.
    """
    vol = smooth_scene()
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20, zoom=1.5, parallel_projection=parallel)
    a, b = _pair_images(vol, cam, "maximum")
    assert a.mean() > 0.05 and b.mean() > 0.05
    assert mean_abs(a, b) <= 0.004
    assert max_abs(a, b) <= 0.06


#: VTK's blend-mode constants by the name PyVista uses (``BlendMode.pyvista``).
VTK_BLEND = {"composite": "COMPOSITE_BLEND", "maximum": "MAXIMUM_INTENSITY_BLEND", "minimum": "MINIMUM_INTENSITY_BLEND",
             "average": "AVERAGE_INTENSITY_BLEND", "additive": "ADDITIVE_BLEND", "isosurface": "ISOSURFACE_BLEND"}


@pytest.mark.slow
@pytest.mark.parametrize("blending", pyvista_blendings())
def test_pyvista_gets_the_blend_mode_the_registry_names(pv, blending):
    import vtk

    mode = wv.march.BLEND_MODES[blending]
    iso = {"isovalue": 0.5} if mode.needs_isovalue else {}
    with PyVistaRenderer(smooth_scene(8), SCENE_TF, width=8, height=8, blending=blending, **iso) as r:
        assert r.mapper.GetBlendMode() == getattr(vtk.vtkVolumeMapper, VTK_BLEND[mode.pyvista])


def test_blendings_without_a_vtk_counterpart_are_refused_by_name():
    missing = [b for b, m in wv.march.BLEND_MODES.items() if m.pyvista is None]
    assert "attenuation" in missing
    for blending in missing:
        with pytest.raises(ValueError, match=f"blending '{blending}' has no VTK counterpart"):
            PyVistaRenderer(smooth_scene(4), SCENE_TF, blending=blending)
    assert set(pyvista_blendings(same_only=True)) <= set(pyvista_blendings())


@pytest.mark.slow
@pytest.mark.parametrize("blending", pyvista_blendings(same_only=True))
def test_every_blending_that_means_the_same_agrees_with_pyvista(pv, blending):
    """Each blending whose VTK counterpart means the same (``BlendMode.pyvista_same``): mean |Δ|
    ≤ 0.015, three times the worst measured on llvmpipe (minimum 0.0051, composite 0.0022,
    maximum 0.0010; silhouette pixels differ, see the per-mode tests). The scene's transfer
    function, or its mirror for a blending that sees low values."""
    vol = smooth_scene()
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20, zoom=1.5)
    lo, hi = SCENE_TF.domain
    mirrored = wv.TransferFunction([(lo, (1, 1, 1)), (hi, (0.3, 0.5, 1))], [(lo, 0.9), (hi, 0.0)])
    for tf in (SCENE_TF, mirrored):
        r = wv.Renderer(vol, tf, device="cpu", interpolation="exact")
        a = composite(r.render(cam, width=64, height=64, step=0.5, blending=blending))
        if a.mean() > 0.05:
            break
    b = pyvista_render(vol, tf, cam, width=64, height=64, step=0.5, blending=blending)
    assert a.mean() > 0.05 and b.mean() > 0.05
    assert mean_abs(a, b) <= 0.015


@pytest.mark.slow
def test_shaded_diffuse_agrees_and_specular_is_documented(pv):
    """Shading: with ``specular=0`` the headlight diffuse + ambient terms agree (measured mean |Δ|
    0.0013); with the default specular they do not (0.010), because VTK's headlight specular is
    Phong ``(r·v)^p`` and warpvol's Blinn-Phong ``|n·h|^p`` (listed in docs/pyvista.md)."""
    vol = smooth_scene()
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20, zoom=1.5)
    a, b = _pair_images(vol, cam, "composite", shade=True, specular=0.0)
    _not_empty(b)
    assert mean_abs(a, b) <= 0.005
    a, b = _pair_images(vol, cam, "composite", shade=True)
    assert mean_abs(a, b) > 0.003  # if this starts to agree, update docs/pyvista.md
    assert "Blinn-Phong" in PYVISTA_PAGE.read_text()


@pytest.mark.slow
def test_pyvista_renderer_applies_every_setting(pv):
    vol = smooth_scene(12)
    with PyVistaRenderer(vol, SCENE_TF, width=32, height=24, step=0.3, shade=True, ambient=0.2, diffuse=0.6,
                         specular=0.1, specular_power=7.0) as r:
        prop, mapper = r.actor.GetProperty(), r.mapper
        assert prop.GetInterpolationTypeAsString() == "Linear"
        assert prop.GetScalarOpacityUnitDistance() == pytest.approx(SCENE_TF.opacity_unit_distance)
        assert (prop.GetShade(), prop.GetAmbient(), prop.GetDiffuse(), prop.GetSpecular(), prop.GetSpecularPower()) \
            == (1, pytest.approx(0.2), pytest.approx(0.6), pytest.approx(0.1), pytest.approx(7.0))
        assert not mapper.GetAutoAdjustSampleDistances()
        assert mapper.GetSampleDistance() == pytest.approx(0.3)
        assert mapper.GetImageSampleDistance() == 1.0 and not mapper.GetUseJittering()
        otf, ctf = prop.GetScalarOpacity(), prop.GetRGBTransferFunction()
        assert otf.GetSize() == len(SCENE_TF.opacity_values)
        for i, (v, a) in enumerate(zip(SCENE_TF.opacity_values, SCENE_TF.opacities)):
            node = [0.0] * 4
            otf.GetNodeValue(i, node)
            assert node[:2] == [pytest.approx(v), pytest.approx(a)]
        assert ctf.GetSize() == len(SCENE_TF.color_values)
        assert np.allclose(ctf.GetColor(0.5), SCENE_TF.evaluate(0.5)[:3])
        assert r.value_map is None  # PyVista 0.49 passes float scalars through unchanged
        assert len(r.plotter.renderer.lights) == 1 and r.plotter.renderer.lights[0].is_headlight
        assert r.plotter.scalar_bars is None or len(r.plotter.scalar_bars) == 0
        img = r.render(wv.Camera.orbit(vol))
        assert img.shape == (24, 32, 3) and img.dtype == np.float32
        ms = r.time(wv.orbit_cameras(vol, 3))
        assert len(ms) == 3 and all(t > 0 for t in ms)


@pytest.mark.slow
def test_pyvista_renderer_takes_render_settings(pv):
    """One RenderSettings sets up both renderers; unset lighting is RenderSettings().lighting."""
    vol = smooth_scene(8)
    s = wv.RenderSettings(width=20, height=16, step=0.4, shade=True)
    with PyVistaRenderer(vol, SCENE_TF, s, diffuse=0.5) as r:
        prop, light = r.actor.GetProperty(), wv.RenderSettings().lighting
        assert r.plotter.window_size == [20, 16] and r.mapper.GetSampleDistance() == pytest.approx(0.4)
        assert (prop.GetAmbient(), prop.GetDiffuse(), prop.GetSpecular(), prop.GetSpecularPower()) == (
            pytest.approx(light.ambient), pytest.approx(0.5), pytest.approx(light.specular),
            pytest.approx(light.specular_power))
        assert prop.GetShade() == 1
    with pytest.raises(TypeError, match="unknown render setting"):
        PyVistaRenderer(vol, SCENE_TF, widht=20)


def _camera_state(plotter):
    c = plotter.camera
    return (np.asarray(c.position), np.asarray(c.focal_point), np.asarray(c.up), c.view_angle,
            bool(c.parallel_projection), c.parallel_scale)


def _check_camera(plotter, cam):
    pos, focal, up, angle, parallel, scale = _camera_state(plotter)
    assert np.allclose(pos, cam.position)
    assert np.allclose(focal, cam.focal_point)
    assert np.allclose(up / np.linalg.norm(up), np.asarray(cam.view_up) / np.linalg.norm(cam.view_up))
    assert angle == pytest.approx(cam.view_angle)
    assert parallel == cam.parallel_projection
    if cam.parallel_projection:
        assert scale == pytest.approx(cam.effective_parallel_scale)


CAMERAS = [
    dict(azimuth=30, elevation=20, zoom=1.5),
    dict(azimuth=-70, elevation=5, parallel_projection=True),
    dict(azimuth=200, elevation=-35, zoom=0.8),  # perspective again after a parallel one
]


@pytest.mark.slow
def test_apply_camera_sets_the_plotter_camera_exactly(pv):
    vol = smooth_scene(8)
    pl = pv.Plotter(off_screen=True, window_size=(16, 16))
    pl.add_volume(vol.to_pyvista(), show_scalar_bar=False)
    for kw in CAMERAS:
        cam = wv.Camera.orbit(vol, **kw)
        apply_camera(pl, cam)
        _check_camera(pl, cam)
    pl.screenshot(return_img=True)  # the first render must not reset it
    _check_camera(pl, cam)
    pl.close()


@pytest.mark.slow
def test_camera_apply_to_sets_the_plotter_camera(pv):
    vol = smooth_scene(8)
    pl = pv.Plotter(off_screen=True, window_size=(16, 16))
    for kw in CAMERAS:
        cam = wv.Camera.orbit(vol, **kw)
        cam.apply_to(pl)
        _check_camera(pl, cam)
    pl.close()


@pytest.mark.slow
def test_compare_end_to_end(pv, tmp_path):
    vol = smooth_scene(16)
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20, zoom=1.4)
    res = compare(vol, SCENE_TF, cam, width=32, height=32, step=0.5, device="cpu", frames=2,
                  interpolation="exact")
    assert isinstance(res, ComparisonResult)
    assert res.warpvol_image.shape == res.pyvista_image.shape == (32, 32, 3)
    assert res.metrics["mean_abs"] < 0.01
    assert len(res.warpvol_ms_all) == len(res.pyvista_ms_all) == len(res.warpvol_kernel_ms_all) == 2
    assert res.warpvol_ms > 0 and res.pyvista_ms > 0 and res.speedup > 0
    assert res.settings["step_mm"] == 0.5 and res.settings["interpolation"] == "exact"
    path = res.side_by_side(tmp_path / "cmp.png")
    from PIL import Image

    with Image.open(path) as im:
        assert im.size == (3 * 32 + 8, 32)
    assert "PSNR" in res.summary()
