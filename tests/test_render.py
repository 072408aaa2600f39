"""Warp kernels against the float64 NumPy reference, and the geometry conventions."""

import numpy as np
import pytest
from conftest import on_lut_grid

import warpvol as wv
from warpvol.march import jitter_offsets
from warpvol.reference import render_reference

W, H = 24, 20


def random_scene(seed, *, shape=None, dtype=np.float32, low_opaque=False):
    """A small random volume with a random direction matrix, transfer function and camera.

    The control points sit on the lookup table's grid (:func:`conftest.on_lut_grid`), so the
    kernels can be held to the reference at 1e-4. ``low_opaque`` mirrors the opacity ramp so
    that low values are the visible ones (for minimum-intensity projection).
    """
    rng = np.random.default_rng(seed)
    shape = shape or tuple(int(n) for n in rng.integers(5, 14, size=3))
    data = rng.random(shape)
    if dtype == np.uint8:
        data = (data * 255).astype(np.uint8)
        scale = 255.0
    else:
        data = data.astype(dtype)
        scale = 1.0
    spacing = rng.uniform(0.5, 1.5, size=3)
    origin = rng.uniform(-5, 5, size=3)
    # A random rotation as direction matrix, so index and world axes differ.
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    direction = q * np.sign(np.linalg.det(q))
    vol = wv.Volume(data, spacing=spacing, origin=origin, direction=direction)
    cuts = np.sort(rng.uniform(0.05, 0.45, size=2)) * scale
    alphas = [0.0, 0.0, float(rng.uniform(0.2, 1.0)), float(rng.uniform(0, 1))]
    if low_opaque:
        alphas = alphas[::-1]
    tf = wv.TransferFunction(
        [(0, (1, 0, 0)), (0.5 * scale, (0, 1, 0)), (scale, (0, 0, 1))],
        list(zip([0, cuts[0], cuts[1], scale], alphas)),
        opacity_unit_distance=float(rng.uniform(0.5, 2.0)),
    )
    tf = on_lut_grid(tf)
    cam = wv.Camera.orbit(vol, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)),
                          zoom=float(rng.uniform(0.8, 1.6)), parallel_projection=bool(rng.integers(2)))
    return vol, tf, cam


def mode_settings(blending, vol):
    """Settings a registered blending needs on a random scene: an isovalue mid-range if it asks."""
    lo, hi = vol.value_range
    return dict(blending=blending, isovalue=0.5 * (lo + hi) if wv.march.BLEND_MODES[blending].needs_isovalue else None)


def visible_scene(seed, blending, **kw):
    """random_scene, with the opacity ramp mirrored when the blending shows nothing of the first
    (the minimum projection sees low values): an empty image would prove nothing."""
    for low_opaque in (False, True):
        vol, tf, cam = random_scene(seed, low_opaque=low_opaque, **kw)
        ref = render_reference(vol, tf, cam, width=W, height=H, **mode_settings(blending, vol))
        if ref[..., 3].max() > 0.05 and ref[..., :3].max() > 0.05:
            return vol, tf, cam, ref
    raise AssertionError(f"{blending}: no visible random scene {seed}")


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("blending", wv.BLENDINGS)
def test_exact_matches_reference(device, seed, blending):
    vol, tf, cam, ref = visible_scene(seed, blending)
    got = wv.render(vol, tf, cam, width=W, height=H, device=device, interpolation="exact",
                    **mode_settings(blending, vol))
    assert got.shape == (H, W, 4) and got.dtype == np.float32
    assert np.abs(got - ref).max() <= 1e-4


def cell_ranges_along_rays(vol, cam, step):
    """Per pixel and lattice sample: the value range (max - min) of the 8 voxels trilinear
    interpolation reads there, (n_max, H, W), 0 beyond a ray's last sample; from the reference's rays."""
    from warpvol.reference import ray_samples

    p0, dstep, n, _ = ray_samples(vol, cam, W, H, step)
    data = vol.data.astype(np.float64)
    size = np.array(vol.dims)  # (nx, ny, nz)
    out = np.zeros((int(n.max()), H, W))
    for i in range(out.shape[0]):
        p = np.clip(p0 + dstep * i, 0, size - 1)
        lo = np.minimum(np.floor(p).astype(int), np.maximum(size - 2, 0))
        hi = np.minimum(lo + 1, size - 1)
        corners = [data[z[..., 2], y[..., 1], x[..., 0]] for x in (lo, hi) for y in (lo, hi) for z in (lo, hi)]
        out[i] = np.where(i < n, np.ptp(corners, axis=0), 0.0)
    return out


@pytest.mark.parametrize("seed", range(3))
def test_texture_matches_reference(device, seed):
    """Texture sampling of a uint8 volume, every pixel within a bound from the sampler's precision.

    Trilinear filtering with weights off by at most eta per axis moves a sample by at most
    3 eta R, R the range of the 8 voxels read: eta = 2^-8 on CUDA (the texture unit's weights
    have 8 fractional bits), 2^-20 on the CPU (Warp's sampler weighs in float32). Compositing is
    affine in each sample's colour and corrected opacity with slopes in [-1, 1] (see
    test_off_grid_composite_differs_by_the_table_only), so a pixel errs by at most
    sum_k (d s_a + s_rgb) 3 eta R_k, with s_a, s_rgb the transfer function's steepest opacity and
    colour slopes and d the corrected opacity's slope; 1e-4 more for what the exact path differs
    by (float32 rounding, as test_exact_matches_reference). Early termination is off: where a ray
    stops is not continuous in its samples.
    """
    from scipy.ndimage import gaussian_filter

    geometry, _, cam = random_scene(seed + 10, shape=(12, 13, 14))
    # Smooth data and gentle slopes, so the bound says something on CUDA too (white noise has R
    # near 255 everywhere; an opacity near 1 makes d large).
    smooth = gaussian_filter(np.random.default_rng(seed).random(geometry.shape), 2.0)
    smooth = (smooth - smooth.min()) / np.ptp(smooth) * 255
    vol = wv.Volume(smooth.astype(np.uint8), spacing=geometry.spacing, origin=geometry.origin,
                    direction=geometry.direction)
    tf = on_lut_grid(wv.TransferFunction([(0, (1, 0, 0)), (128, (0, 1, 0)), (255, (0, 0, 1))],
                                         [(0, 0.0), (60, 0.0), (200, 0.6), (255, 0.6)]))
    got = wv.render(vol, tf, cam, width=W, height=H, device=device, interpolation="texture", early_termination=None)
    ref = render_reference(vol, tf, cam, width=W, height=H, early_termination=None)
    assert ref[..., 3].max() > 0.05
    step = 0.5 * float(np.min(vol.spacing))
    eta = 2.0**-8 if device.startswith("cuda") else 2.0**-20
    expo = step / tf.opacity_unit_distance
    d = expo * (1.0 - tf.opacities.max()) ** min(expo - 1.0, 0.0)
    s_a = np.abs(np.diff(tf.opacities) / np.diff(tf.opacity_values)).max()
    s_rgb = np.abs(np.diff(tf.colors, axis=0) / np.diff(tf.color_values)[:, None]).max()
    bound = (d * s_a + s_rgb) * 3 * eta * cell_ranges_along_rays(vol, cam, step).sum(axis=0) + 1e-4
    err = np.abs(got.astype(np.float64) - ref).max(axis=-1)
    worst = np.unravel_index(np.argmax(err / bound), err.shape)
    assert np.all(err <= bound), (err[worst], bound[worst], worst)
    # The bound means something: under 1e-3 on the CPU; on CUDA it is a worst case (every weight
    # off by 2^-8 the same way, 0.2 at the worst pixel here) that still fails a sampler half a
    # voxel off (an error of R / 2 per sample against 3 R / 256).
    if not device.startswith("cuda"):
        assert bound.max() < 1e-3


def test_shaded_and_jittered_match_reference(device):
    vol, tf, cam = random_scene(21)
    kw = dict(shade=True, ambient=0.2, diffuse=0.6, specular=0.4, specular_power=8.0, light_direction=(1, 2, 3))
    got = wv.render(vol, tf, cam, width=W, height=H, device=device, interpolation="exact", jitter=True, seed=7, **kw)
    ref = render_reference(vol, tf, cam, width=W, height=H, jitter=jitter_offsets(7, H, W, device), **kw)
    assert np.abs(got - ref).max() <= 1e-4
    plain = wv.render(vol, tf, cam, width=W, height=H, device=device, interpolation="exact", **kw)
    assert np.abs(plain - got).max() > 1e-3, "jitter must move the samples"


def test_early_termination_bounds_the_error(device):
    vol, tf, cam = random_scene(5)
    opaque = wv.TransferFunction([(0, (1, 1, 1)), (1, (1, 1, 1))], [(0, 0.9), (1, 0.9)])
    full = wv.render(vol, opaque, cam, width=W, height=H, device=device, interpolation="exact",
                     early_termination=None)
    cut = wv.render(vol, opaque, cam, width=W, height=H, device=device, interpolation="exact",
                    early_termination=0.95)
    ref = render_reference(vol, opaque, cam, width=W, height=H, early_termination=0.95)
    assert np.abs(cut - ref).max() <= 1e-4
    assert cut[..., 3].max() < full[..., 3].max()
    assert np.abs(full - cut).max() <= 0.05 + 1e-6  # what lies behind a 0.95-opaque ray


def test_parallel_mip_down_z_is_max_projection(device):
    rng = np.random.default_rng(3)
    data = rng.random((7, 16, 16)).astype(np.float32)
    vol = wv.Volume(data, spacing=(1, 1, 1))
    tf = wv.TransferFunction([(0, (1, 1, 1)), (1, (1, 1, 1))], [(0, 0.0), (1, 1.0)])
    # Looking down -z with +y up and one pixel per voxel: pixel (r, c) sees voxel column (x=c, y=15-r).
    c = vol.center
    cam = wv.Camera(position=(c[0], c[1], c[2] + 100), focal_point=tuple(c), view_up=(0, 1, 0),
                    parallel_projection=True, parallel_scale=8.0)
    expected = data.max(axis=0)[::-1, :]
    for interpolation in wv.INTERPOLATIONS:
        img = wv.render(vol, tf, cam, width=16, height=16, device=device, blending="maximum",
                        step=0.25, interpolation=interpolation)
        # 1 mm pixels centred on the volume put every ray through a column of voxel centres, and
        # the 0.25 mm lattice (anchored at the eye, 100 mm above) lands on every voxel centre:
        # each pixel's maximum is a voxel's value exactly (interpolation weights 0 or 1, also
        # with 8-bit texture weights), and the linear ramp maps it to itself up to float32
        # rounding in the table lookup (a few ulps). White colour: rgb = alpha (premultiplied).
        assert np.abs(img[..., 3] - expected).max() <= 1e-6, interpolation
        assert np.abs(img[..., :3] - expected[..., None]).max() <= 1e-6, interpolation


def test_camera_rays_follow_pyvista_convention():
    cam = wv.Camera(position=(0, 0, 10), focal_point=(0, 0, 0), view_up=(0, 1, 0), view_angle=90)
    origins, dirs = cam.rays(3, 3)
    assert np.allclose(dirs[1, 1], (0, 0, -1))
    assert dirs[0, 1, 1] > 0, "row 0 is the top of the image (+y)"
    assert dirs[1, 2, 0] > 0, "the last column is on the right (+x when looking down -z with +y up)"
    assert np.allclose(origins, (0, 0, 10))


def test_geometry_matches_vtk_image_data():
    vol = wv.Volume(np.zeros((4, 3, 2), np.int16), spacing=(0.5, 2, 3), origin=(1, 2, 3))
    grid = vol.to_pyvista()
    assert grid.dimensions == (2, 3, 4)
    assert np.allclose(grid.bounds, vol.bounds)
    back = wv.Volume.from_pyvista(grid)
    assert np.array_equal(back.data, vol.data) and np.allclose(back.spacing, vol.spacing)


def test_rays_that_miss_are_transparent(device):
    vol, tf, _ = random_scene(1)
    away = wv.Camera(position=tuple(vol.center + (0, 0, 1000)), focal_point=tuple(vol.center + (0, 0, 2000)),
                     view_up=(0, 1, 0))
    img = wv.render(vol, tf, away, width=8, height=8, device=device)
    assert np.all(img == 0)


def test_unknown_names_list_the_valid_ones():
    vol, tf, _ = random_scene(0)
    with pytest.raises(ValueError, match="composite.*maximum"):
        wv.render(vol, tf, blending="mip", width=4, height=4, device="cpu")
    with pytest.raises(ValueError, match="texture.*exact"):
        wv.render(vol, tf, interpolation="cubic", width=4, height=4, device="cpu")


def test_one_renderer_follows_every_per_frame_argument(device):
    """The renderer caches per-frame parameters between frames; each frame must still match a
    fresh reference render of its own arguments, whatever changed since the last one."""
    vol, tf, cam = random_scene(7)
    r = wv.Renderer(vol, tf, device=device, interpolation="exact")
    frames = [
        dict(),
        dict(shade=True, ambient=0.4),
        dict(shade=True, ambient=0.4, light_direction=[1.0, 0.0, 0.0]),
        dict(shade=True, ambient=0.4, light_direction=np.array([0.0, 1.0, 0.0])),
        dict(step=0.3),
        dict(early_termination=None),
        dict(blending="maximum", window=(0.2, 0.9)),
        dict(blending="maximum"),
    ]
    for kw in frames:
        img = r.render(cam, width=W, height=H, **kw)
        ref = render_reference(vol, tf, cam, width=W, height=H, **kw)
        assert np.abs(img - ref).max() <= 1e-4, kw
    other = wv.TransferFunction([(0, (1, 1, 1)), (1, (1, 1, 1))], [(0, 0.0), (1, 0.8)])
    r.set_transfer_function(other)
    img = r.render(cam, width=W, height=H)
    assert np.abs(img - render_reference(vol, other, cam, width=W, height=H)).max() <= 1e-4


def test_reference_imports_no_renderer_or_kernel_code():
    """The reference is independent: it may share :mod:`warpvol.conventions`, never the kernels.
    Of the modes it reads only the registry, for each mode's NumPy part (which test_modes checks)."""
    import ast
    from pathlib import Path

    import warpvol.reference

    tree = ast.parse(Path(warpvol.reference.__file__).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = "warpvol." * (node.level > 0) + (node.module or "")
            names.add(base)
            names |= {f"{base}.{a.name}".replace("..", ".") for a in node.names}
    names = {n.removeprefix("warpvol.") for n in names}
    banned = [n for n in names if n.split(".")[0] in ("renderer", "march", "skipmaps")
              or (n.startswith("modes") and not n.startswith("modes.registry"))  # the plain-Python registry only
              or (n.startswith("warp") and not n.startswith("warpvol"))]  # nor Warp itself
    assert not banned, banned
    assert "conventions" in names and "settings.RenderSettings" in names


def test_reference_takes_settings_and_keywords_alike():
    vol, tf, cam = random_scene(2)
    s = wv.RenderSettings(width=W, height=H, shade=True, lighting=wv.Lighting(ambient=0.3, direction=(0, 0, 1)))
    a = render_reference(vol, tf, cam, s)
    b = render_reference(vol, tf, cam, width=W, height=H, shade=True, ambient=0.3, light_direction=(0, 0, 1))
    assert a.shape == (H, W, 4) and a.dtype == np.float64 and a[..., 3].max() > 0.05
    np.testing.assert_array_equal(a, b)
    assert np.abs(render_reference(vol, tf, cam, s, ambient=0.9) - a).max() > 1e-3, "kwargs apply over settings"
    with pytest.raises(ValueError, match="unknown blending"):
        render_reference(vol, tf, cam, s, blending="mip")
    with pytest.raises(ValueError, match="jitter_offsets"):
        render_reference(vol, tf, cam, s, jitter=True)
    named = render_reference(vol, "gray-ramp", cam, width=8, height=8)
    ramp = wv.TransferFunction.preset("gray-ramp", value_range=vol.value_range)
    np.testing.assert_array_equal(named, render_reference(vol, ramp, cam, width=8, height=8))
    default = render_reference(vol, None, cam, width=8, height=8)
    np.testing.assert_array_equal(default, render_reference(vol, wv.TransferFunction.default_for(vol), cam,
                                                            width=8, height=8))


#: Kinks off the table's grid (0.3337 * 4095 = 1366.50: a colour kink mid-cell).
OFF_GRID = wv.TransferFunction([(0, (1, 0, 0)), (0.3337, (0, 1, 0)), (1, (0, 0, 1))],
                               [(0, 0.0), (0.2113, 0.0), (0.4519, 0.9), (1, 0.3)])


def table_bound(tf):
    """Largest |table - control points| per channel (r, g, b, alpha), from the table's spacing.

    On a table cell [a, b] of width h holding a kink c, linear interpolation between the entries
    differs from the piecewise-linear function by a tent of height |slope change| (c - a)(b - c) / h
    <= |slope change| h / 4; kinks sharing a cell add, so a channel errs by at most
    h / 4 * sum |slope change| over its kinks.
    """
    lo, hi = tf.domain
    h = (hi - lo) / (wv.LUT_SIZE - 1)
    out = []
    for xs, ys in [(tf.color_values, tf.colors[:, c]) for c in range(3)] + [(tf.opacity_values, tf.opacities)]:
        slopes = np.diff(ys) / np.diff(xs)
        out.append(h / 4 * np.abs(np.diff(slopes)).sum())
    return np.array(out)


@pytest.mark.parametrize("blending", ["maximum", "minimum", "average", "isosurface"])
def test_off_grid_control_points_differ_by_the_table_only(device, blending):
    """Arbitrary control points: the kernels (table) and the reference (exact) differ by at most
    the table's discretisation, :func:`table_bound`.

    These blendings map one value per pixel through the transfer function, so a pixel's
    premultiplied colour rgb * a errs by at most e_rgb + e_a and its alpha by e_a (all in [0, 1]);
    1e-5 more covers float32 rounding (samples, table entries, running mean).
    """
    vol, _, cam = random_scene(4)
    iso = float(OFF_GRID.color_values[1])
    kw = dict(width=W, height=H, blending=blending, isovalue=iso if blending == "isosurface" else None,
              shade=False)  # the table's colour itself, not lit
    got = wv.render(vol, OFF_GRID, cam, device=device, interpolation="exact", **kw)
    ref = render_reference(vol, OFF_GRID, cam, **kw)
    assert ref[..., 3].max() > 0.05
    e = table_bound(OFF_GRID)
    tol = np.append(e[:3] + e[3], e[3]) + 1e-5
    err = np.abs(got - ref).reshape(-1, 4).max(axis=0)
    assert np.all(err <= tol), (err, tol)
    if blending == "isosurface":
        # The colour is the table at the isovalue, a kink mid-cell: the tent's height, not 0.
        lo, hi = OFF_GRID.domain
        lut = OFF_GRID.lut()
        table = [np.interp(iso, np.linspace(lo, hi, wv.LUT_SIZE), lut[:, c]) for c in range(3)]
        tent = np.abs(np.array(table) - OFF_GRID.colors[1])
        assert tent.max() > 1e-4, "the kink must sit off the grid, or this proves nothing"
        hit = (got[..., 3] > 0) & (ref[..., 3] > 0)
        assert hit.sum() > 20
        np.testing.assert_allclose(np.abs(got[hit][:, :3] - ref[hit][:, :3]), np.broadcast_to(tent, (hit.sum(), 3)),
                                   atol=1e-6)
        assert np.all(tent <= e[:3])


def kink_samples(vol, cam, tf, step):
    """Per pixel, how many lattice samples lie within one table cell of a control point (the
    only samples where table and control points can differ), from the reference's own rays."""
    from warpvol.reference import ray_samples, trilinear

    p0, dstep, n, _ = ray_samples(vol, cam, W, H, step)
    lo, hi = tf.domain
    h = (hi - lo) / (wv.LUT_SIZE - 1)
    kinks = np.concatenate([tf.color_values[1:-1], tf.opacity_values[1:-1]])
    count = np.zeros(n.shape)
    for i in range(int(n.max())):
        v = trilinear(vol.data, p0 + dstep * i)
        count += (i < n) & (np.abs(v[..., None] - kinks) < h).any(axis=-1)
    return count


@pytest.mark.parametrize("seed", [4, 7])
def test_off_grid_composite_differs_by_the_table_only(device, seed):
    """Composite with arbitrary control points, bounded per pixel.

    C = sum_k c_k a_k prod_{j<k} (1 - a_j) and A = 1 - prod_k (1 - a_k) are affine in each c_k
    and a_k with partial derivatives in [-1, 1], so a pixel errs by at most sum_k (|da_k| + |dc_k|)
    in colour and sum_k |da_k| in alpha, over the K samples near a kink (elsewhere table and
    control points agree). The step's opacity a = 1 - (1 - alpha)^e has slope at most
    d = e (1 - alpha_max)^min(e - 1, 0) for alpha <= alpha_max, so |da_k| <= d e_alpha, and
    |dc_k| <= e_rgb (:func:`table_bound`). 1e-5 more covers float32 rounding over the ray.
    """
    vol, _, cam = random_scene(seed)
    step = 0.5 * float(np.min(vol.spacing))
    got = wv.render(vol, OFF_GRID, cam, width=W, height=H, device=device, interpolation="exact",
                    early_termination=None)
    ref = render_reference(vol, OFF_GRID, cam, width=W, height=H, early_termination=None)
    assert ref[..., 3].max() > 0.05
    K = kink_samples(vol, cam, OFF_GRID, step)
    assert K.max() >= 1, "some ray must sample near a kink, or this proves nothing"
    e = table_bound(OFF_GRID)
    expo = step / OFF_GRID.opacity_unit_distance
    d = expo * (1.0 - OFF_GRID.opacities.max()) ** min(expo - 1.0, 0.0)
    err = np.abs(got - ref)
    assert np.all(err[..., 3] <= K * d * e[3] + 1e-5)
    assert np.all(err[..., :3] <= K[..., None] * (d * e[3] + e[:3]) + 1e-5)
