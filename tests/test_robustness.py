"""Numerical stability on stiff and extreme cases, and clear errors on bad input (issue #6).

Every test here is a row of the matrix in ``docs/robustness.md``. Two promises hold for every
render (premultiplied RGBA from :func:`warpvol.render` / :meth:`Renderer.render`):

1. every pixel is finite and in [0, 1], with colour <= alpha (premultiplied);
2. empty-space skipping never changes the image (``exact`` interpolation: max abs <= 1e-5).

The named cases check them where they are most likely to break, against a closed form or the
float64 NumPy reference; the Hypothesis tests at the end check them on random small scenes.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
import warp as wp
from conftest import DEVICES, on_lut_grid
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import warpvol as wv
from warpvol.march.sampling import corrected_alpha
from warpvol.reference import ray_samples, render_reference
from warpvol.conventions import DEFAULT_MAX_SAMPLES

SKIPS = wv.SKIPS  # every registered skip mode, "none" first
W, H = 12, 12


# -- helpers ----------------------------------------------------------------------------------
def assert_valid(img, what=""):
    """Promise 1: finite, in [0, 1], premultiplied (colour never above alpha)."""
    assert np.isfinite(img).all(), f"{what}: non-finite pixels"
    assert img.min() >= 0.0 and img.max() <= 1.0, f"{what}: pixels in [{img.min()}, {img.max()}]"
    assert np.all(img[..., :3] <= img[..., 3:4] + 1e-6), f"{what}: colour above alpha"


def render_every_skip(r: wv.Renderer, cam, *, width=W, height=H, **kw):
    """Render with every skip mode; check promise 1 on each and promise 2 between them."""
    base = r.render(cam, width=width, height=height, skip="none", **kw)
    assert_valid(base, "skip=none")
    for mode in SKIPS[1:]:
        img = r.render(cam, width=width, height=height, skip=mode, **kw)
        assert_valid(img, f"skip={mode}")
        err = float(np.abs(img - base).max())
        assert err <= 1e-5, f"skip={mode} changes the image by {err}"
    return base


def framing_camera(vol, direction=(0.3, -1.0, 0.4), view_angle=40.0, **kw):
    """A perspective camera looking at the volume centre along ``direction``, framing the whole box."""
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    radius = 0.5 * math.dist(*np.asarray(vol.bounds).reshape(3, 2).T) + 0.5 * float(np.max(vol.spacing))
    dist = radius / math.sin(math.radians(view_angle) / 2)
    c = np.asarray(vol.center)
    up = (0, 0, 1) if abs(d[2]) < 0.9 else (0, 1, 0)
    return wv.Camera(position=tuple(c - dist * d), focal_point=tuple(c), view_up=up, view_angle=view_angle, **kw)


def random_volume(seed=0, shape=(8, 9, 10), spacing=(1.0, 1.2, 0.8)):
    rng = np.random.default_rng(seed)
    return wv.Volume(rng.random(shape).astype(np.float32), spacing=spacing, origin=(-2.0, 1.0, 3.0))


#: Transparent below 0.3, opaque-ish above, colour varying: every test scene has visible structure.
#: Kinks on lookup-table entries, so the kernels agree with the exact reference to 1e-4.
TF = on_lut_grid(wv.TransferFunction([(0, (1, 0.2, 0)), (0.5, (0.2, 1, 0.3)), (1, (0, 0.3, 1))],
                                     [(0, 0), (0.3, 0), (0.6, 0.7), (1, 0.9)]))


def white(alpha, lo=0.0, hi=1.0, color=(1.0, 1.0, 1.0)):
    """Constant colour, constant opacity ``alpha`` per mm over [lo, hi]."""
    return wv.TransferFunction([(lo, color), (hi, color)], [(lo, alpha), (hi, alpha)])


# ==============================================================================================
# Stiff numerics
# ==============================================================================================
@wp.kernel
def _corrected_alpha_kernel(a: wp.array(dtype=float), e: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = corrected_alpha(a[i], e[i])


def test_opacity_correction_matches_closed_form(device):
    """1 - (1 - a)^k on the device against float64, for a = 0, tiny, ..., 1 - ulp, 1 and k = 1e-8 ... 1e30."""
    f32 = np.float32
    alphas = np.array([0.0, 1e-38, 1e-30, 1e-12, 1e-7, 1e-5, 1e-4, 2e-4, 1e-3, 0.01, 0.1, 0.5, 0.9, 1 - 1e-4,
                       1 - 1e-6, f32(1) - f32(2**-24), 1.0], dtype=f32)
    exponents = np.array([1e-8, 1e-6, 1e-4, 1e-3, 0.01, 0.1, 0.5, 1, 2, 10, 100, 1e4, 1e30], dtype=f32)
    A, E = (m.ravel() for m in np.meshgrid(alphas, exponents, indexing="ij"))
    out = wp.zeros(A.size, dtype=float, device=device)
    wp.launch(_corrected_alpha_kernel, dim=A.size, device=device,
              inputs=[wp.array(A, dtype=float, device=device), wp.array(E, dtype=float, device=device)], outputs=[out])
    got = out.numpy().astype(np.float64)
    a, k = A.astype(np.float64), E.astype(np.float64)
    with np.errstate(divide="ignore"):
        exact = np.where(a >= 1, 1.0, -np.expm1(k * np.log1p(-a)))
    assert np.isfinite(got).all() and got.min() >= 0.0 and got.max() <= 1.0
    assert np.all(got[a == 0] == 0.0), "alpha 0 stays 0 for every exponent (no 0**0)"
    assert np.all(got[a == 1] == 1.0), "alpha 1 stays 1 for every exponent"
    # A few float32 ulps relative, everywhere (the floor only covers results below float32's range).
    err = np.abs(got - exact)
    bad = err > 1e-6 * exact + 1e-37
    assert not bad.any(), list(zip(A[bad], E[bad], got[bad], exact[bad]))[:5]


def slab_scene(alpha, color=(0.25, 0.5, 1.0)):
    """A constant 1×1×2 volume 1/16 mm thick (dims 1×1×N), seen down -z by parallel rays from 100 mm.

    With a step of 2^-m mm the lattice (anchored at the eye plane) has a sample on both faces,
    so a ray takes exactly ``n = (1/16) / step + 1`` samples (at most one when step >= 1/16).
    """
    vol = wv.Volume(np.full((2, 1, 1), 7.0, np.float32), spacing=(1.0, 1.0, 2.0**-4))
    cam = wv.Camera(position=(0, 0, 100.0), focal_point=(0, 0, 0), view_up=(0, 1, 0), parallel_projection=True,
                    parallel_scale=0.4)  # every pixel centre lies within the ±0.5 mm single-voxel box
    return vol, white(alpha, 0.0, 10.0, color), cam


@pytest.mark.parametrize(
    "alpha, step, rtol",
    [
        (0.999999, 2.0**-14, 1e-5),  # enormous extinction, tiny steps (1025 samples)
        (1.0, 2.0**-14, 0.0),  # alpha exactly 1: opaque from the first sample on, no 0**0
        (1e-7, 2.0**-14, 1e-5),  # tiny alpha, tiny steps
        (0.3, 2.0**-20, 2e-4),  # 65537 samples across 1/16 mm: float32 accumulation, ~n/2 ulps
        (0.5, 6.25, 1e-6),  # step of 100 voxels (1/16 mm each): one sample
        (0.01, 100.0, 1e-6),  # step of 1600 voxels, larger than the whole volume: one sample
        (0.999999, 100.0, 1e-6),
    ],
)
def test_slab_transmittance_closed_form(device, alpha, step, rtol):
    vol, tf, cam = slab_scene(alpha)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact")
    # max_samples: the cap counts the 1.4 mm diagonal of the box; these rays cross only 1/16 mm of it.
    img = render_every_skip(r, cam, width=4, height=4, step=step, early_termination=None, stats=True,
                            max_samples=1 << 22)
    thickness = 2.0**-4
    n = int(math.floor(100.0 / step) - math.ceil((100.0 - thickness) / step) + 1)
    assert np.all(r.stats.samples == n)
    a = float(np.float32(alpha))  # the LUT holds float32
    expected = 1.0 if a >= 1 else -math.expm1(n * step * math.log1p(-a))  # 1 - (1 - a)^(n step / 1 mm)
    assert np.abs(img[..., 3] - expected).max() <= rtol * expected + 1e-12
    np.testing.assert_allclose(img[..., :3], np.array([0.25, 0.5, 1.0]) * img[..., 3:], rtol=1e-6, atol=1e-12)


def test_slab_thick_converges_to_exp_minus_kl(device):
    """As step → 0 the composite of a slab of thickness L is 1 - exp(-k L), k = -ln(1 - a) per mm."""
    vol = wv.Volume(np.full((9, 1, 1), 1.0, np.float32), spacing=(1, 1, 1))  # L = 8 mm
    tf = white(0.2)
    cam = wv.Camera(position=(0, 0, 16.0), focal_point=(0, 0, 0), view_up=(0, 1, 0), parallel_projection=True,
                    parallel_scale=0.4)
    k = -math.log(1 - float(np.float32(0.2)))
    for step in (2.0**-4, 2.0**-8, 2.0**-12):
        img = wv.render(vol, tf, cam, width=2, height=2, step=step, interpolation="exact", device=device,
                        early_termination=None)
        # The lattice holds L/step + 1 samples: the discrete sum overshoots L by one step.
        assert abs(img[..., 3].max() + math.expm1(-k * (8.0 + step))) <= 1e-5
        assert abs(img[..., 3].max() + math.expm1(-k * 8.0)) <= 1.1 * k * step


def test_opacity_one_over_a_range_terminates_rays(device):
    vol = random_volume(1)
    tf = on_lut_grid(wv.TransferFunction([(0, (1, 0.5, 0)), (1, (0, 0.5, 1))], [(0, 0), (0.6, 0), (0.65, 1), (1, 1)]))
    cam = framing_camera(vol)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact")
    img = render_every_skip(r, cam, stats=True)
    ref = render_reference(vol, tf, cam, width=W, height=H)
    assert np.abs(img - ref).max() <= 1e-4
    hit = img[..., 3] == 1.0
    assert hit.sum() > 20, "most rays meet an opaque sample"
    assert np.all(img[..., :3] <= 1.0)
    full = r.render(cam, width=W, height=H, early_termination=None, stats=False)
    assert np.abs(full - img).max() <= 1e-6, "nothing shows through opacity 1"
    # Termination: a ray stops at its first opaque sample, long before the far side.
    r.render(cam, width=W, height=H, stats=True)
    taken = r.stats.samples[hit]
    _, _, n, _ = ray_samples(vol, cam, W, H, r.default_step())
    assert np.all(taken <= n[hit]) and taken.mean() < 0.8 * n[hit].mean()


def test_tiny_step_is_refused_not_run(device):
    """A 1e-4 voxel step on a 64³ volume needs ~1.1e6 samples per ray: refused before launch."""
    vol = wv.Volume(np.zeros((64, 64, 64), np.uint8))
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"step 0\.0001 mm.*max_samples=1048576"):
        wv.render(vol, white(0.5, 0, 255), width=8, height=8, step=1e-4, device=device)
    assert time.perf_counter() - t0 < 10
    assert DEFAULT_MAX_SAMPLES == 1 << 20


def test_sample_cap_counts_single_voxel_axes(device):
    """The cap uses the real longest chord: a 1×1×1 volume is a 1 mm box, not a point."""
    vol = wv.Volume(np.ones((1, 1, 1), np.float32))
    cam = framing_camera(vol)
    with pytest.raises(ValueError, match=r"1\.732 mm diagonal"):
        wv.render(vol, white(0.5), cam, width=4, height=4, step=1e-6, device=device)
    # Raising max_samples lets the same render through, and it stays finite.
    img = wv.render(vol, white(0.5), cam, width=4, height=4, step=1e-3, max_samples=2000, device=device)
    assert_valid(img)
    with pytest.raises(ValueError, match="max_samples=1000"):
        wv.render(vol, white(0.5), cam, width=4, height=4, step=1e-3, max_samples=1000, device=device)


def test_one_step_check_for_the_dvr_and_the_drr(device):
    """The DVR and the DRR refuse the same steps, with the same message: one chord (the box's
    longest diagonal) and one check (conventions.check_step). A step just coarser than the cap
    allows passes both; one just finer is refused by both."""
    from warpvol.conventions import longest_chord
    from warpvol.drr import DRR, DetectorCamera

    data = np.zeros((6, 5, 4), np.float32)
    spacing = (1.3, 0.7, 2.1)
    vol = wv.Volume(data, spacing=spacing)
    r = wv.Renderer(vol, white(0.5), device=device)
    chord = longest_chord(vol.index_to_world, vol.dims)
    assert chord == pytest.approx(r.geometry.chord, rel=0, abs=0)
    ends = np.array([3, 4, 5]) * np.array(spacing)  # voxel centres span (n - 1) * spacing
    assert chord == pytest.approx(np.linalg.norm(ends), rel=1e-12)
    cap = 1000
    ok, bad = chord / (cap - 2) * 1.001, chord / (cap - 2) * 0.999
    cam = DetectorCamera(sdd=100.0, height=2, delx=1.0, translation=(1.5, 1.5, -50.0))
    s = r.settings.replace(width=4, height=4, max_samples=cap)
    assert r.checked_step(s.replace(step=ok)) == ok
    DRR(data, units="mu", spacing=spacing, step=ok, max_samples=cap, device=device).views(cam)
    msg = rf"samples per ray across the {chord:.4g} mm diagonal of the volume, over max_samples={cap}"
    with pytest.raises(ValueError, match=msg):
        r.checked_step(s.replace(step=bad))
    with pytest.raises(ValueError, match=msg):
        DRR(data, units="mu", spacing=spacing, step=bad, max_samples=cap, device=device).views(cam)


def test_step_larger_than_the_volume(device):
    vol = random_volume(2)
    cam = framing_camera(vol)
    r = wv.Renderer(vol, TF, device=device, interpolation="exact")
    for step in (50.0, 1000.0):  # the volume's diagonal is about 15 mm
        img = render_every_skip(r, cam, step=step, stats=True)
        assert r.stats.samples.max() <= 1
        ref = render_reference(vol, TF, cam, width=W, height=H, step=step)
        assert np.abs(img - ref).max() <= 1e-5


# -- geometry ----------------------------------------------------------------------------------
def geometry_cameras(vol):
    c = np.asarray(vol.center)
    b = np.asarray(vol.bounds).reshape(3, 2)
    far = 3 * vol.length
    return {
        "axis_parallel_-z": wv.Camera(position=tuple(c + (0, 0, far)), focal_point=tuple(c), view_up=(0, 1, 0),
                                      parallel_projection=True, parallel_scale=0.6 * vol.length),
        "axis_perspective_-x": wv.Camera(position=tuple(c + (far, 0, 0)), focal_point=tuple(c), view_up=(0, 0, 1)),
        "eye_on_face": wv.Camera(position=(b[0, 0], c[1], c[2]), focal_point=(b[0, 1], c[1], c[2]),
                                 view_up=(0, 0, 1), view_angle=90),
        "eye_on_corner": wv.Camera(position=tuple(b[:, 0]), focal_point=tuple(c), view_up=(0, 0, 1), view_angle=60),
        "inside": wv.Camera(position=tuple(c + 0.1), focal_point=tuple(c + (1, 0.3, 0.2)), view_up=(0, 0, 1),
                            view_angle=100),
        "far_1e6mm_fov_1e-3deg": wv.Camera(position=tuple(c + (0, -1e6, 0)), focal_point=tuple(c),
                                           view_up=(0, 0, 1), view_angle=1e-3),
        "fov_179.9deg": wv.Camera(position=tuple(c), focal_point=tuple(c + (0, 1, 0)), view_up=(0, 0, 1),
                                  view_angle=179.9),
        "parallel_oblique": wv.Camera.orbit(vol, azimuth=30, elevation=20, parallel_projection=True),
    }


@pytest.mark.parametrize("name", list(geometry_cameras(random_volume())))
def test_camera_edge_cases(device, name):
    vol = random_volume(3)
    cam = geometry_cameras(vol)[name]
    r = wv.Renderer(vol, TF, device=device, interpolation="exact", block_size=4)
    img = render_every_skip(r, cam)
    ref = render_reference(vol, TF, cam, width=W, height=H)
    assert ref[..., 3].max() > 0.05, "the camera must see the volume, or the comparison proves nothing"
    assert np.abs(img - ref).max() <= 1e-4


def test_rays_along_the_faces(device):
    """Parallel rays exactly in the planes x = 0, x = 15, y = 0, y = 15 (the box faces) still hit."""
    rng = np.random.default_rng(3)
    data = rng.random((7, 16, 16)).astype(np.float32)
    vol = wv.Volume(data)
    tf = wv.TransferFunction([(0, (1, 1, 1)), (1, (1, 1, 1))], [(0, 0.0), (1, 1.0)])
    c = vol.center
    # One pixel per voxel: pixel (r, c) looks down voxel column (x = c, y = 15 - r), rows/cols 0 and 15 on faces.
    cam = wv.Camera(position=(c[0], c[1], c[2] + 100), focal_point=tuple(c), view_up=(0, 1, 0),
                    parallel_projection=True, parallel_scale=8.0)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=4)
    img = render_every_skip(r, cam, width=16, height=16, blending="maximum", step=0.25)
    expected = data.max(axis=0)[::-1, :]  # the 0.25 mm lattice lands on every voxel centre
    assert np.abs(img[..., 3] - expected).max() <= 1e-5
    for edge in (img[0], img[-1], img[:, 0], img[:, -1]):
        assert np.all(edge[..., 3] > 0)


# -- volumes -----------------------------------------------------------------------------------
def test_single_voxel_closed_form(device):
    """1×1×1: a 1 mm box around one voxel; parallel rays through it take 9 samples of 1/8 mm."""
    vol = wv.Volume(np.full((1, 1, 1), 0.8, np.float32))
    tf = white(0.4, color=(0.2, 0.6, 1.0))
    cam = wv.Camera(position=(0, 0, 8.0), focal_point=(0, 0, 0), view_up=(0, 1, 0), parallel_projection=True,
                    parallel_scale=1.0)  # 4×4 pixel centres at ±0.25, ±0.75 mm: the inner 2×2 hit the box
    r = wv.Renderer(vol, tf, device=device, interpolation="exact")
    img = render_every_skip(r, cam, width=4, height=4, step=0.125, early_termination=None, stats=True)
    assert np.all(r.stats.samples[1:3, 1:3] == 9)
    a = float(np.float32(0.4))
    expected = 1 - (1 - a) ** (9 * 0.125)
    inner = np.zeros((4, 4), bool)
    inner[1:3, 1:3] = True
    np.testing.assert_allclose(img[inner][:, 3], expected, rtol=1e-6)
    np.testing.assert_allclose(img[inner][:, :3], np.tile([0.2 * expected, 0.6 * expected, expected], (4, 1)),
                               rtol=1e-6)
    assert np.all(img[~inner] == 0)


@pytest.mark.parametrize(
    "shape, block_size",
    [
        ((1, 1, 1), 8),
        ((9, 1, 1), 4),  # dims 1×1×9
        ((1, 1, 9), 4),  # dims 9×1×1
        ((1, 7, 1), 2),  # dims 1×7×1
        ((13, 7, 11), 4),  # not divisible by the block size
        ((13, 7, 11), 5),
        ((5, 6, 7), 16),  # one block larger than the volume
    ],
    ids=lambda v: "x".join(map(str, v[::-1])) if isinstance(v, tuple) else f"B{v}",
)
def test_degenerate_and_odd_shapes(device, shape, block_size):
    vol = wv.Volume(np.random.default_rng(4).random(shape).astype(np.float32))
    cam = framing_camera(vol)
    r = wv.Renderer(vol, TF, device=device, interpolation="exact", block_size=block_size)
    img = render_every_skip(r, cam)
    ref = render_reference(vol, TF, cam, width=W, height=H)
    assert ref[..., 3].max() > 0.05
    assert np.abs(img - ref).max() <= 1e-4


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_spacing_extremes_are_scale_invariant(device, scale):
    """Spacing 1e-3 mm or 1e3 mm, with the camera, step and opacity unit scaled alike: the same image."""
    def scene(s):
        vol = wv.Volume(np.random.default_rng(5).random((6, 7, 8)).astype(np.float32),
                        spacing=np.array([1.0, 1.2, 0.8]) * s, origin=np.array([3.0, -2.0, 1.0]) * s)
        tf = on_lut_grid(wv.TransferFunction([(0, (1, 0.2, 0)), (1, (0, 0.3, 1))], [(0, 0), (0.3, 0), (1, 0.9)],
                                             opacity_unit_distance=s))
        return vol, tf, wv.Camera.orbit(vol, azimuth=30, elevation=20)

    base_vol, base_tf, base_cam = scene(1.0)
    vol, tf, cam = scene(scale)
    for shade in (False, True):
        want = wv.render(base_vol, base_tf, base_cam, width=W, height=H, device=device, interpolation="exact",
                         shade=shade)
        r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=4)
        got = render_every_skip(r, cam, shade=shade)
        assert want[..., 3].max() > 0.05
        assert np.abs(got - want).max() <= 1e-5
        assert np.abs(got - render_reference(vol, tf, cam, width=W, height=H, shade=shade)).max() <= 1e-4


@pytest.mark.parametrize("spacing", [(1.0, 1.0, 100.0), (100.0, 1.0, 1.0), (0.1, 10.0, 0.1)],
                         ids=["long_z", "long_x", "long_y"])
def test_spacing_ratio_1_to_100(device, spacing):
    vol = wv.Volume(np.random.default_rng(6).random((8, 8, 8)).astype(np.float32), spacing=spacing)
    k = int(np.argmax(spacing))
    long_axis = np.eye(3)[k]
    cross = float(np.delete(vol.extent_mm, k).max())  # the needle's width
    c = np.asarray(vol.center)
    up = (0, 1, 0) if k == 2 else (0, 0, 1)
    far = 2 * vol.length
    cams = {
        "down_the_long_axis": wv.Camera(position=tuple(c + far * long_axis), focal_point=tuple(c), view_up=up,
                                        parallel_projection=True, parallel_scale=0.6 * cross),
        "oblique": wv.Camera(position=tuple(c + far * np.array([1.0, 1.1, 1.2])), focal_point=tuple(c),
                             view_up=(0, 0, 1), parallel_projection=True, parallel_scale=cross),
    }
    r = wv.Renderer(vol, TF, device=device, interpolation="exact", block_size=4)
    for name, cam in cams.items():
        img = render_every_skip(r, cam, shade=True)
        ref = render_reference(vol, TF, cam, width=W, height=H, shade=True)
        assert ref[..., 3].max() > 0.05, name
        assert np.abs(img - ref).max() <= 1e-4, name


# -- transfer functions and flat data ----------------------------------------------------------
@pytest.mark.parametrize("interpolation", ["exact", "texture"])
def test_constant_volume_shades_flat(device, interpolation):
    """Zero gradient: shading multiplies the colour by ambient + diffuse, no specular, no noise."""
    vol = wv.Volume(np.full((6, 7, 8), 180, np.uint8))
    tf = wv.TransferFunction([(0, (0.2, 0.6, 1.0)), (255, (0.2, 0.6, 1.0))], [(0, 0.3), (255, 0.3)])
    cam = framing_camera(vol)
    r = wv.Renderer(vol, tf, device=device, interpolation=interpolation)
    lit = dict(shade=True, ambient=0.2, diffuse=0.5, specular=0.8)
    plain = r.render(cam, width=W, height=H)
    shaded = r.render(cam, width=W, height=H, **lit)
    assert plain[..., 3].max() > 0.5
    np.testing.assert_allclose(shaded[..., 3], plain[..., 3], atol=1e-6)
    np.testing.assert_allclose(shaded[..., :3], 0.7 * plain[..., :3], atol=1e-6)
    if interpolation == "exact":
        render_every_skip(r, cam, **lit)


def test_bright_lighting_is_clamped(device):
    """ambient + diffuse + specular = 3: the lit colour of each sample is clamped to [0, 1]."""
    vol = random_volume(7)
    cam = framing_camera(vol)
    lit = dict(shade=True, ambient=1.0, diffuse=1.0, specular=1.0, specular_power=2.0)
    r = wv.Renderer(vol, TF, device=device, interpolation="exact")
    img = render_every_skip(r, cam, **lit)
    assert np.abs(img - render_reference(vol, TF, cam, width=W, height=H, **lit)).max() <= 1e-4
    assert img[..., :3].max() > 0.9


def test_all_transparent_transfer_function_skips_every_ray(device):
    vol = random_volume(8)
    cam = framing_camera(vol)
    hit = ray_samples(vol, cam, W, H, 0.5 * float(np.min(vol.spacing)))[2] > 0
    assert 20 < hit.sum() < hit.size
    r = wv.Renderer(vol, white(0.0), device=device, interpolation="exact", block_size=4)
    for mode in SKIPS:
        img = r.render(cam, width=W, height=H, skip=mode, stats=True)
        assert np.all(img == 0), mode
        s = r.stats
        if mode == "none":
            assert np.all((s.samples > 0) == hit), "every ray that crosses the box samples it"
            continue
        assert s.samples.max() == 0, f"skip={mode}: every sample is skipped"
        # No block is occupied, so the occupied blocks' box is empty and every ray leaves before
        # its loop (march.skipping.occupied_range): no step, no lookup (before 0.3: one jump each).
        assert s.lookups.max() == 0 and s.steps.max() == 0, f"skip={mode}: rays leave before the loop"


def test_all_opaque_transfer_function(device):
    vol = random_volume(9)
    cam = framing_camera(vol)
    r = wv.Renderer(vol, white(1.0, color=(0.3, 0.6, 0.9)), device=device, interpolation="exact")
    img = render_every_skip(r, cam, stats=True)
    hit = ray_samples(vol, cam, W, H, r.default_step())[2] > 0
    assert np.all(img[..., 3][hit] == 1.0) and np.all(img[~hit] == 0)
    np.testing.assert_allclose(img[hit][:, :3], np.tile([0.3, 0.6, 0.9], (hit.sum(), 1)), rtol=1e-6)
    assert np.all(r.stats.samples == hit), "the first sample is opaque and ends the ray"


# -- extreme values ----------------------------------------------------------------------------
F32_MAX = float(np.finfo(np.float32).max)
EXTREMES = {"int16": (np.int16, -32768, 32767), "uint16": (np.uint16, 0, 65535),
            "float32": (np.float32, -1e38, 1e38), "float32_max": (np.float32, -F32_MAX, F32_MAX),
            "float32_tiny": (np.float32, 1e-30, 2e-30)}
#: Every registered blending, and each lit one shaded too.
BLENDS = [(b, {}) for b in wv.BLENDINGS] + [(b, {"shade": True}) for b, m in wv.march.BLEND_MODES.items() if m.lit]


@pytest.mark.parametrize("dtype", list(EXTREMES))
def test_extreme_values(device, dtype):
    """Voxels at the ends of their type's range (float32: ±1e38, ±3.4e38, and a 1e-30 wide range),
    every blending against the reference."""
    dt, lo, hi = EXTREMES[dtype]
    lo, hi = float(dt(lo)), float(dt(hi))  # control points at the voxels' own (float32-rounded) values
    rng = np.random.default_rng(10)
    vol = wv.Volume(rng.choice(np.array([lo, hi], dtype=dt), size=(6, 7, 8)))
    assert vol.dtype == dt
    mid = 0.5 * lo + 0.5 * hi
    # The opacity kink on a table entry (entry 2047 or 2048, next to mid): table == control points.
    tf = on_lut_grid(wv.TransferFunction([(lo, (1, 0, 0)), (hi, (0, 0, 1))], [(lo, 0.0), (mid, 0.2), (hi, 0.9)]))
    cam = framing_camera(vol)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=4)
    for blending, extra in BLENDS:
        kw = dict(blending=blending, **extra)
        if wv.march.BLEND_MODES[blending].needs_isovalue:
            kw["isovalue"] = mid
        img = render_every_skip(r, cam, **kw)
        ref = render_reference(vol, tf, cam, width=W, height=H, **kw)
        assert ref[..., 3].max() > 0.05, blending
        assert np.abs(img - ref).max() <= 1e-4, (blending, extra, np.abs(img - ref).max())
        if blending == "composite":  # the texture path (normalised integer reads) stays valid too
            assert_valid(r.render(cam, width=W, height=H, interpolation="texture", **kw), "texture")


@pytest.mark.parametrize("value", [-F32_MAX, F32_MAX])
def test_projections_of_float32_extremes(device, value):
    """A volume at float32's lowest or highest value: MIP / MinIP land on the table's end."""
    vol = wv.Volume(np.full((4, 5, 6), value, np.float32))
    tf = wv.TransferFunction([(-F32_MAX, (1, 0, 0)), (F32_MAX, (0, 0, 1))],
                             [(-F32_MAX, 0.1), (0.0, 0.2), (F32_MAX, 0.9)])
    cam = framing_camera(vol)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=4)
    for blending in ("maximum", "minimum"):
        img = render_every_skip(r, cam, blending=blending)
        hit = img[..., 3] > 0
        assert hit.sum() > 20
        np.testing.assert_allclose(img[..., 3][hit], 0.1 if value < 0 else 0.9, rtol=1e-6)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "+inf", "-inf"])
def test_non_finite_voxels_are_refused(device, bad):
    data = np.random.default_rng(11).random((4, 5, 6)).astype(np.float32)
    data[1, 2, 3] = bad
    data[2, 2, 2] = bad
    vol = wv.Volume(data)  # a Volume may hold them (value_range ignores them) ...
    assert np.isfinite(vol.value_range).all()
    with pytest.raises(ValueError, match=r"2 NaN or infinite voxels.*nan_to_num"):
        wv.Renderer(vol, TF, device=device)  # ... the renderer refuses them, before any upload
    with pytest.raises(ValueError, match="NaN or infinite"):
        wv.render(vol, TF, width=4, height=4, device=device)
    lo, hi = vol.value_range
    fixed = wv.Volume(np.nan_to_num(data, nan=lo, posinf=hi, neginf=lo))
    assert_valid(wv.render(fixed, TF, width=4, height=4, device=device))


def test_float64_beyond_float32_is_refused():
    with pytest.raises(ValueError, match=r"1e\+300.*float32"):
        wv.Volume(np.full((2, 2, 2), 1e300))
    assert wv.Volume(np.full((2, 2, 2), -1e38)).dtype == np.float32  # in range: converted


def test_over_2_31_voxels_is_refused_without_allocating(device):
    """The int32 guard, on a 2049×1024×1024 uint8 view of one byte (nothing big is allocated)."""
    fake = np.broadcast_to(np.zeros((1, 1, 1), np.uint8), (1024, 1024, 2049))
    assert fake.size > 2**31 - 1 and fake.base.nbytes == 1
    # Volume() would copy the view to make it contiguous; swap it in to reach the renderer's guard.
    vol = wv.Volume(np.zeros((1, 1, 1), np.uint8))
    object.__setattr__(vol, "data", fake)  # bypass the contiguity copy (Volume.data assignment checks it)
    message = r"has 2148532224 voxels, over the 2\*\*31 - 1"
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=message):
        wv.Renderer(vol, TF, device=device)
    with pytest.raises(ValueError, match=message):
        wv.render(vol, device=device)  # before the default transfer function scans 2**31 values
    with pytest.raises(ValueError, match=message):
        wv.occupancy_map(fake, TF, device=device)  # before the 8 GiB float32 copy
    assert time.perf_counter() - t0 < 5


# ==============================================================================================
# Bad input: the API (DICOM rows live in test_io.py, see docs/robustness.md)
# ==============================================================================================
def test_wrong_volume_types_and_shapes():
    with pytest.raises(ValueError, match=r"3-D \(nz, ny, nx\), got shape \(3, 4\)"):
        wv.Volume(np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"got shape \(2, 3, 4, 5\)"):
        wv.Volume(np.zeros((2, 3, 4, 5)))
    with pytest.raises(ValueError, match=r"at least one voxel.*\(0, 4, 4\)"):
        wv.Volume(np.zeros((0, 4, 4)))
    with pytest.raises(TypeError, match="got str"):
        wv.Volume("head.dcm")
    with pytest.raises(TypeError, match="numeric, got dtype complex128"):
        wv.Volume(np.zeros((2, 2, 2), complex))
    # a string is a path to load (an array is a volume: tests/test_inputs.py)
    with pytest.raises(FileNotFoundError, match="head.dcm"):
        wv.render("head.dcm", width=4, height=4, device="cpu")
    with pytest.raises(TypeError, match="Renderer takes a warpvol.Volume, .* got list"):
        wv.Renderer([[[0.0]]])
    vol = random_volume()
    with pytest.raises(TypeError, match="camera must be a warpvol.Camera, got str"):
        wv.render(vol, TF, "front", width=4, height=4, device="cpu")
    with pytest.raises(TypeError, match="tf must be a TransferFunction or a preset name, got int"):
        wv.render(vol, 3, width=4, height=4, device="cpu")


@pytest.mark.parametrize("value", [0, -3, 2.5, 8.0, "8", None, True])
@pytest.mark.parametrize("name", ["width", "height"])
def test_bad_image_size(name, value):
    size = {"width": 4, "height": 4, name: value}
    with pytest.raises(ValueError, match=re.escape(f"{name} must be an integer in 1..2147483647") + ".*" +
                       re.escape(f"got {value!r}")):
        wv.render(random_volume(), TF, device="cpu", **size)


def test_unknown_names_list_the_valid_ones():
    vol = random_volume()
    with pytest.raises(ValueError, match="unknown blending 'mip'; valid values are " + ", ".join(wv.BLENDINGS)):
        wv.render(vol, TF, width=4, height=4, device="cpu", blending="mip")
    valid_skips = "valid values are " + ", ".join(("auto",) + wv.SKIPS)
    with pytest.raises(ValueError, match="unknown skip 'octree'; " + valid_skips):
        wv.render(vol, TF, width=4, height=4, device="cpu", skip="octree")
    with pytest.raises(ValueError, match="unknown skip None; " + valid_skips):
        wv.Renderer(vol, TF, device="cpu", skip=None)
    with pytest.raises(ValueError, match="unknown skip 'fast'; " + valid_skips):
        wv.Renderer(vol, TF, device="cpu").render(width=4, height=4, skip="fast")
    with pytest.raises(ValueError, match="unknown interpolation 'cubic'; valid values are texture, exact"):
        wv.Renderer(vol, TF, device="cpu", interpolation="cubic")
    with pytest.raises(ValueError, match="unknown preset 'ct-foo'; valid presets are ct-bone"):
        wv.render(vol, "ct-foo", width=4, height=4, device="cpu")


@pytest.mark.parametrize("step", [0, -1.0, float("nan"), float("inf"), "fine", True])
def test_bad_step(step):
    with pytest.raises(ValueError, match=re.escape("step must be a finite number in (0, 3.4028235e+38], got ") +
                       re.escape(repr(step))):
        wv.render(random_volume(), TF, width=4, height=4, device="cpu", step=step)


def test_bad_transfer_functions():
    c = [(0, (1, 1, 1)), (1, (1, 1, 1))]
    with pytest.raises(ValueError, match=r"color control point values must be strictly increasing, got \[0.0, 0.0\]"):
        wv.TransferFunction([(0, (1, 1, 1)), (0, (1, 1, 1))], [(0, 0), (1, 1)])
    increasing = r"opacity control point values must be strictly increasing, got \[0.0, 2.0, 1.0\]"
    with pytest.raises(ValueError, match=increasing):
        wv.TransferFunction(c, [(0, 0), (2, 1), (1, 0.5)])
    with pytest.raises(ValueError, match=r"opacity components must lie in \[0, 1\], got 0.0…1.5"):
        wv.TransferFunction(c, [(0, 0), (1, 1.5)])
    with pytest.raises(ValueError, match=r"opacity components must lie in \[0, 1\], got -0.1…1.0"):
        wv.TransferFunction(c, [(0, -0.1), (1, 1)])
    with pytest.raises(ValueError, match=r"color components must lie in \[0, 1\]"):
        wv.TransferFunction([(0, (0, 0, 0)), (1, (2, 1, 1))], [(0, 0), (1, 1)])
    with pytest.raises(ValueError, match="opacity control points must be finite"):
        wv.TransferFunction(c, [(0, float("nan")), (1, 1)])
    components = r"color control points need 3 component\(s\) after the value, got \(0, \(1, 1\)\)"
    with pytest.raises(ValueError, match=components):
        wv.TransferFunction([(0, (1, 1)), (1, (1, 1, 1))], [(0, 0), (1, 1)])
    with pytest.raises(ValueError, match=r"opacity values must lie in \[0, 1\], got 0.0…2.0"):
        wv.TransferFunction.from_pyvista("gray", (0, 1), [0, 2])


def test_transfer_function_beyond_float32_is_refused(device):
    vol = random_volume()
    for points, why in (([(0.0, 0.0), (1e39, 1.0)], r"beyond float32's range of ±3\.4028235e\+38"),
                        ([(1e-38, 0.0), (3e-38, 1.0)], r"too narrow for the float32 lookup.*at least 1\.2e-35")):
        tf = wv.TransferFunction([(v, (1, 1, 1)) for v, _ in points], points)  # fine in float64 ...
        with pytest.raises(ValueError, match=why):
            wv.Renderer(vol, tf, device=device)  # ... refused where float32 takes over
        with pytest.raises(ValueError, match=why):
            wv.occupancy_map(vol, tf, device=device)


def test_bad_cameras():
    with pytest.raises(ValueError, match=r"view_up \(0.0, 0.0, 1.0\) is parallel to the view direction"):
        wv.Camera(position=(0, 0, 5), focal_point=(0, 0, 0), view_up=(0, 0, 1))
    with pytest.raises(ValueError, match=r"view_up \(0.0, 0.0, -3.0\) is parallel"):
        wv.Camera(position=(0, 0, 5), focal_point=(0, 0, 0), view_up=(0, 0, -3))
    with pytest.raises(ValueError, match=r"position equals focal_point \(1.0, 2.0, 3.0\)"):
        wv.Camera(position=(1, 2, 3), focal_point=(1, 2, 3))
    for angle in (0, 180, -5, float("nan")):
        with pytest.raises(ValueError, match=f"view_angle must be in \\(0, 180\\) degrees, got {angle!r}"):
            wv.Camera(view_angle=angle)


@pytest.mark.parametrize("name", ["cuda:99", "tpu", "gpu", 7])
def test_unknown_device(name):
    valid = ", ".join(repr(d.alias) for d in wp.get_devices())
    msg = f"unknown or unavailable device {name!r}; available devices are {valid}"
    with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        wv.Renderer(random_volume(), TF, device=name)
    with pytest.raises(ValueError, match="unknown or unavailable device"):
        wv.render(random_volume(), TF, width=4, height=4, device=name)


# ==============================================================================================
# Property-based: the two promises on random small scenes
# ==============================================================================================
PROPERTY = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

DTYPES = {"uint8": (np.uint8, 0, 255), "int16": (np.int16, -32768, 32767), "uint16": (np.uint16, 0, 65535),
          "float32": (np.float32, -1e38, 1e38)}


@st.composite
def scenes(draw):
    """A volume ≤ 8³ (random, constant, or two extreme levels), a transfer function, a camera."""
    shape = tuple(draw(st.integers(1, 8)) for _ in range(3))
    dt, tmin, tmax = DTYPES[draw(st.sampled_from(list(DTYPES)))]
    kind = draw(st.sampled_from(["random", "constant", "extremes"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if dt == np.float32:
        lo, hi = draw(st.sampled_from([(0.0, 1.0), (-1e3, 3e3), (-1e38, 1e38), (-F32_MAX, F32_MAX), (1e-30, 2e-30)]))
    else:
        lo, hi = float(tmin), float(tmax)
    if kind == "extremes":
        data = rng.choice(np.array([lo, hi]), size=shape)
    elif kind == "constant":
        data = np.full(shape, lo + (hi - lo) * rng.random())
    else:
        data = lo + (hi - lo) * rng.random(shape)
    if dt != np.float32:
        data = np.clip(np.rint(data), tmin, tmax)
    base = draw(st.sampled_from([1e-3, 1.0, 1e3]))
    spacing = base * np.array([draw(st.sampled_from([1.0, 0.5, 3.0, 100.0])) for _ in range(3)])
    vol = wv.Volume(data.astype(dt), spacing=spacing)

    n = draw(st.integers(2, 4))
    values = np.unique(np.clip(np.sort(rng.uniform(-0.2, 1.2, n)) * (hi - lo) + lo, -F32_MAX, F32_MAX))
    if values.size < 2:
        values = np.array([lo, hi])
    alphas = [draw(st.sampled_from([0.0, 1.0, 1e-6, 0.999999, 0.3])) for _ in values]
    colors = [tuple(rng.random(3)) for _ in values]
    unit = base * draw(st.sampled_from([1.0, 1e-2, 1e2]))
    tf = wv.TransferFunction(list(zip(values, colors)), list(zip(values, alphas)), opacity_unit_distance=unit)

    where = draw(st.sampled_from(["orbit", "axis", "inside"]))
    if where == "orbit":
        cam = wv.Camera.orbit(vol, azimuth=draw(st.floats(0, 360)), elevation=draw(st.floats(-80, 80)),
                              zoom=draw(st.floats(0.5, 4.0)), parallel_projection=draw(st.booleans()))
    elif where == "axis":
        axis = np.eye(3)[draw(st.integers(0, 2))] * draw(st.sampled_from([1.0, -1.0]))
        c = np.asarray(vol.center)
        cam = wv.Camera(position=tuple(c + axis * 2 * (vol.length + base)), focal_point=tuple(c),
                        view_up=(0, 1, 0) if axis[2] else (0, 0, 1), parallel_projection=draw(st.booleans()),
                        view_angle=draw(st.sampled_from([1e-3, 30.0, 179.9])))
    else:
        c = np.asarray(vol.center)
        cam = wv.Camera(position=tuple(c), focal_point=tuple(c + (0.3, 1.0, 0.2)), view_up=(0, 0, 1),
                        view_angle=draw(st.sampled_from([30.0, 120.0, 179.9])))
    return vol, tf, cam, (lo, hi)


@st.composite
def options(draw, lohi):
    """Blending and lighting; only the kernel variants the named tests build (each costs a compile)."""
    blending, extra = draw(st.sampled_from(BLENDS))
    kw = dict(blending=blending, **extra)
    if kw.get("shade"):
        kw.update(ambient=draw(st.sampled_from([0.0, 0.1, 1.0])), diffuse=draw(st.sampled_from([0.0, 0.7, 1.0])),
                  specular=draw(st.sampled_from([0.0, 0.2, 1.5])), specular_power=draw(st.sampled_from([1.0, 10.0])))
    if wv.march.BLEND_MODES[blending].needs_isovalue:
        lo, hi = lohi
        kw["isovalue"] = lo + (hi - lo) * draw(st.floats(0.0, 1.0))
    kw["step_factor"] = draw(st.sampled_from([0.25, 0.5, 2.0]))
    return kw


def _render_kw(vol, kw):
    kw = dict(kw)
    kw["step"] = kw.pop("step_factor") * float(np.min(vol.spacing))
    return kw


@pytest.mark.parametrize("device", DEVICES)
@PROPERTY
@given(data=st.data())
def test_property_every_pixel_finite_in_unit_range(device, data):
    vol, tf, cam, lohi = data.draw(scenes())
    kw = _render_kw(vol, data.draw(options(lohi)))
    # Texture only where the named tests build it (composite, skip none): each variant is a compile.
    interpolation = data.draw(st.sampled_from(["texture", "exact"])) if kw["blending"] == "composite" else "exact"
    skip = data.draw(st.sampled_from(SKIPS)) if interpolation == "exact" else "none"
    img = wv.render(vol, tf, cam, width=data.draw(st.integers(1, 12)), height=data.draw(st.integers(1, 12)),
                    device=device, interpolation=interpolation, skip=skip, block_size=data.draw(st.integers(2, 5)),
                    **kw)
    assert_valid(img, f"{interpolation} skip={skip} {kw}")


@pytest.mark.parametrize("device", DEVICES)
@PROPERTY
@given(data=st.data())
def test_property_skipping_never_changes_the_image(device, data):
    vol, tf, cam, lohi = data.draw(scenes())
    kw = _render_kw(vol, data.draw(options(lohi)))
    r = wv.Renderer(vol, tf, device=device, interpolation="exact", block_size=data.draw(st.integers(2, 5)))
    render_every_skip(r, cam, width=data.draw(st.integers(1, 12)), height=data.draw(st.integers(1, 12)), **kw)
