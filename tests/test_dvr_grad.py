"""Composite DVR gradients (warpvol.dvr_grad) against float64 central differences.

The differences are of the float64 NumPy reference (warpvol/reference.py: its own rays, exact
trilinear, the control points evaluated by np.interp, no table, no skipping), not of the kernels.
The control points sit on entries of the kernels' 4096-entry table, so the table is the same
piecewise-linear function and the two differ only by float32 rounding. Errors are measured
against the largest component of each gradient: ``max |g - fd| <= 1e-3 max |fd|``.
Memory: every array the backward allocates, by size.
"""

import numpy as np
import pytest
from alloc_count import count_allocations

import warpvol as wv
from warpvol.dvr_grad import composite_backward, hat_basis, move_camera, with_values
from warpvol.modes.registry import BLEND_MODES
from warpvol.reference import RayMarch, render_reference
from warpvol.settings import RenderSettings
from warpvol.transfer import LUT_SIZE

SPACING = (1.0, 1.1, 0.9)


def on_table(x):
    """The nearest table entry's value (the domain is [0, 1])."""
    return round(x * (LUT_SIZE - 1)) / (LUT_SIZE - 1)


def random_scene(rng, shape, size, parallel=False):
    """Random values in (0, 1) inside a zero border (transparent: samples entering or leaving the
    box add nothing, the event the pose gradient leaves out), and a random table with an opaque
    band and a transparent stretch below 0.25 (empty blocks to skip)."""
    v = np.zeros(shape)
    inner = tuple(s - 4 for s in shape)
    v[2:-2, 2:-2, 2:-2] = rng.uniform(0.0, 1.0, inner) * (rng.uniform(size=inner) < 0.8)
    vol = wv.Volume(v.astype(np.float32), spacing=SPACING, origin=(-2.0, 1.0, 3.0))
    xs = [0.0, on_table(0.25), on_table(rng.uniform(0.35, 0.45)), on_table(rng.uniform(0.55, 0.7)), 1.0]
    color = [(x, tuple(rng.uniform(0.05, 0.95, 3))) for x in xs]
    opacity = [(0.0, 0.0), (xs[1], 0.0), (xs[2], rng.uniform(0.2, 0.5)), (xs[3], rng.uniform(0.5, 0.9)),
               (1.0, rng.uniform(0.2, 0.6))]
    tf = wv.TransferFunction(color, opacity, opacity_unit_distance=rng.uniform(1.0, 3.0))
    cam = wv.Camera.orbit(vol, azimuth=rng.uniform(0, 360), elevation=rng.uniform(-60, 60), zoom=1.2)
    if parallel:
        cam = wv.Camera(cam.position, cam.focal_point, cam.view_up, parallel_projection=True)
    kw = dict(width=size[1], height=size[0], blending="composite", interpolation="exact", shade=False, step=0.45)
    return v, vol, tf, cam, kw


def loss_weights(rng, kw):
    return rng.normal(size=(kw["height"], kw["width"], 4))


def assert_close(g, fd, tol=1e-3):
    g, fd = np.asarray(g), np.asarray(fd)
    scale = np.abs(fd).max()
    assert scale > 0
    assert np.abs(g - fd).max() <= tol * scale, (g, fd)


def reference_loss(W, vol, tf, cam, kw, data=None):
    """sum(W * image) of the float64 reference; ``data`` replaces the voxel values in float64
    (a Volume holds float32, too coarse for the differences' steps)."""
    if data is None:
        return float(np.sum(W * render_reference(vol, tf, cam, **kw)))
    s = RenderSettings.from_kwargs(None, **kw)
    ray = RayMarch(vol, tf, cam, s)
    ray.data = data
    return float(np.sum(W * BLEND_MODES["composite"].reference(ray, s)))


def control_point_differences(W, vol, tf, cam, kw, h=1e-6):
    """Central differences w.r.t. every colour and opacity value (forward ones at opacity 0:
    the gradient there is the one-sided derivative towards opacity)."""
    colors = np.zeros(tf.colors.shape)
    for k in range(colors.shape[0]):
        for ch in range(3):
            c = tf.colors.copy()
            c[k, ch] += h
            up = reference_loss(W, vol, with_values(tf, colors=c), cam, kw)
            c[k, ch] -= 2 * h
            colors[k, ch] = (up - reference_loss(W, vol, with_values(tf, colors=c), cam, kw)) / (2 * h)
    opac = np.zeros(tf.opacities.shape)
    for k in range(opac.size):
        o = tf.opacities.copy()
        one_sided = o[k] == 0.0
        o[k] += h
        up = reference_loss(W, vol, with_values(tf, opacities=o), cam, kw)
        o[k] -= h if one_sided else 2 * h
        opac[k] = (up - reference_loss(W, vol, with_values(tf, opacities=o), cam, kw)) / (h if one_sided else 2 * h)
    return colors, opac


SCENES = [((12, 13, 14), (12, 14)), ((16, 14, 12), (16, 13)), ((14, 15, 16), (14, 15))]


@pytest.mark.parametrize("ert", [None, 0.9], ids=["ert-off", "ert-on"])
@pytest.mark.parametrize("skip", ["none", "chebyshev"])
def test_control_points(device, ert, skip):
    rng = np.random.default_rng(11)
    for shape, size in SCENES:
        v, vol, tf, cam, kw = random_scene(rng, shape, size)
        kw.update(early_termination=ert)
        r = wv.Renderer(vol, tf, device=device, skip=skip, block_size=2, **kw)
        img = r.render(cam)
        np.testing.assert_allclose(img, render_reference(vol, tf, cam, **kw), atol=2e-5)
        if ert is not None:
            assert (img[..., 3] >= ert).any()  # some rays do stop early
        W = loss_weights(rng, kw)
        g = composite_backward(r, cam, W, wrt="tf", image=img)
        colors, opac = control_point_differences(W, vol, tf, cam, kw)
        assert_close(g["color"], colors)
        assert_close(g["opacity"], opac)
        assert g["opacity"][1] != 0.0  # the transparent point at 0.25 gets its one-sided gradient


@pytest.mark.parametrize("ert", [None, 0.9], ids=["ert-off", "ert-on"])
def test_voxel_values(device, ert):
    rng = np.random.default_rng(12)
    for shape, size in SCENES[:2]:
        v, vol, tf, cam, kw = random_scene(rng, shape, size)
        kw.update(early_termination=ert)
        r = wv.Renderer(vol, tf, device=device, skip="chebyshev", block_size=2, **kw)
        W = loss_weights(rng, kw)
        g = composite_backward(r, cam, W, wrt="volume")["volume"]
        assert g.shape == v.shape
        h = 1e-6
        for _ in range(2):  # random directions over every voxel
            D = rng.normal(size=v.shape)
            fd = (reference_loss(W, vol, tf, cam, kw, v + h * D) - reference_loss(W, vol, tf, cam, kw, v - h * D)) / (
                2 * h)
            assert_close(np.sum(g * D), fd)
        big = np.argsort(np.abs(g).ravel())[-3:]  # single voxels, where the gradient is largest
        for flat in big:
            e = np.zeros(v.size)
            e[flat] = 1.0
            e = e.reshape(v.shape)
            fd = (reference_loss(W, vol, tf, cam, kw, v + h * e) - reference_loss(W, vol, tf, cam, kw, v - h * e)) / (
                2 * h)
            assert_close(g.ravel()[flat], fd)


@pytest.mark.parametrize("parallel", [False, True], ids=["perspective", "parallel"])
@pytest.mark.parametrize("skip", ["none", "chebyshev"])
def test_pose(device, parallel, skip):
    rng = np.random.default_rng(13)
    for shape, size in SCENES[:2]:
        v, vol, tf, cam, kw = random_scene(rng, shape, size, parallel)
        kw.update(early_termination=None)
        r = wv.Renderer(vol, tf, device=device, skip=skip, block_size=2, **kw)
        W = loss_weights(rng, kw)
        g = composite_backward(r, cam, W, wrt="pose")["pose"]
        fd = np.zeros(6)
        for k in range(6):
            # 1e-8 rad, 1e-7 mm: larger steps move some of the ~1e4 samples across a voxel plane,
            # where the trilinear derivative jumps (float64 keeps ~1e-7 of these differences)
            h = 1e-8 if k < 3 else 1e-7
            e = np.zeros(6)
            e[k] = h
            fd[k] = (reference_loss(W, vol, tf, move_camera(cam, e), kw)
                     - reference_loss(W, vol, tf, move_camera(cam, -e), kw)) / (2 * h)
        assert_close(g[:3], fd[:3])
        assert_close(g[3:], fd[3:])


@pytest.mark.parametrize("cut", ["plane", "box"])
def test_clip_planes_and_crop_boxes_cut_the_gradient_rays(device, cut):
    """The adjoint marches the forward's clipped rays: the table gradient of a clipped frame is the
    clipped reference's (not the whole ray's, which it was before the adjoint shared the skeleton's
    ray set-up)."""
    rng = np.random.default_rng(21)
    v, vol, tf, cam, kw = random_scene(rng, (14, 15, 16), (14, 15))
    c = np.asarray(vol.center)
    kw.update(early_termination=None, **({"clip_planes": [(tuple(c), (0.3, 1.0, -0.2))]} if cut == "plane" else
                                          {"crop_box": wv.CropBox(center=tuple(c), half_size=(4.0, 5.0, 3.5))}))
    r = wv.Renderer(vol, tf, device=device, **kw)
    img = r.render(cam)
    np.testing.assert_allclose(img, render_reference(vol, tf, cam, **kw), atol=2e-5)
    W = loss_weights(rng, kw)
    g = composite_backward(r, cam, W, wrt="tf", image=img)
    colors, opac = control_point_differences(W, vol, tf, cam, kw)
    assert_close(g["color"], colors)
    assert_close(g["opacity"], opac)


def test_meshes_and_label_maps_are_refused():
    vol = wv.Volume(np.zeros((4, 4, 4), np.float32))
    cam = wv.Camera.orbit(vol)
    W = np.zeros((4, 4, 4))
    r = wv.Renderer(vol, "gray-ramp", interpolation="exact", width=4, height=4, device="cpu")
    mesh = wv.Mesh(np.array([[0.0, 0, 0], [3, 0, 0], [0, 3, 0]]), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="no adjoint for meshes.*meshes=\\(\\)"):
        composite_backward(r, cam, W, wrt="tf", meshes=[mesh])
    rl = wv.Renderer(vol, "gray-ramp", interpolation="exact", width=4, height=4, device="cpu",
                     labels=np.ones((4, 4, 4), np.uint8))
    with pytest.raises(ValueError, match="no adjoint for label maps or channels"):
        composite_backward(rl, cam, W, wrt="tf")


def test_skipping_and_everything_at_once(device):
    """Skip on or off, one launch for all three or one each: the same numbers."""
    rng = np.random.default_rng(14)
    v, vol, tf, cam, kw = random_scene(rng, (14, 14, 14), (14, 14))
    W = loss_weights(rng, kw)
    wrt = ("tf", "volume", "pose")
    a = composite_backward(wv.Renderer(vol, tf, device=device, skip="none", **kw), cam, W, wrt=wrt)
    rs = wv.Renderer(vol, tf, device=device, skip="chebyshev", block_size=2, **kw)
    b = composite_backward(rs, cam, W, wrt=wrt)
    # On the CPU the atomic sums run in one order: bit for bit. On CUDA the threads' atomic adds land
    # in any order (seen on an H100: one table entry of 16384 off by 7e-7 relative): float32 rounding.
    same = np.testing.assert_array_equal if device == "cpu" else (
        lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6 * np.abs(y).max()))
    for key in ("lut", "color", "opacity", "volume"):
        same(a[key], b[key])
    np.testing.assert_allclose(b["pose"], composite_backward(rs, cam, W, wrt="pose")["pose"], rtol=1e-5)
    np.testing.assert_allclose(a["pose"], b["pose"], rtol=1e-5)
    same(wv.render_grad(rs, cam, W, wrt=wrt)["color"], b["color"])


def test_early_termination_changes_the_gradient(device):
    """With ERT the gradient is that of the truncated image: samples behind the stop get none."""
    rng = np.random.default_rng(15)
    v, vol, tf, cam, kw = random_scene(rng, (14, 14, 14), (14, 14))
    W = loss_weights(rng, kw)
    full = composite_backward(wv.Renderer(vol, tf, device=device, early_termination=None, **kw), cam, W,
                              wrt="volume")["volume"]
    cut = composite_backward(wv.Renderer(vol, tf, device=device, early_termination=0.5, **kw), cam, W,
                             wrt="volume")["volume"]
    assert np.count_nonzero(cut) < np.count_nonzero(full)


def test_texture_path_table_gradient(device):
    """The table gradient also runs on the texture (it re-marches the texture the forward read)."""
    rng = np.random.default_rng(16)
    v, vol, tf, cam, kw = random_scene(rng, (12, 12, 12), (12, 12))
    kw.update(interpolation="texture", early_termination=None)
    r = wv.Renderer(vol, tf, device=device, **kw)
    W = loss_weights(rng, kw)
    g = composite_backward(r, cam, W, wrt="tf")
    colors, opac = control_point_differences(W, vol, tf, cam, kw)
    tol = 1e-3 if r.device.is_cpu else 2e-2  # CUDA filters with 8-bit weights; the reference does not
    assert_close(g["color"], colors, tol)
    assert_close(g["opacity"], opac, tol)


def test_refusals():
    vol = wv.Volume(np.zeros((4, 4, 4), np.float32))
    cam = wv.Camera.orbit(vol)
    W = np.zeros((4, 4, 4))
    base = dict(width=4, height=4, device="cpu")
    r = wv.Renderer(vol, "gray-ramp", interpolation="texture", **base)
    with pytest.raises(ValueError, match="exact float32 trilinear path only.*interpolation='exact'"):
        composite_backward(r, cam, W, wrt="volume")
    with pytest.raises(ValueError, match="pose .*interpolation='exact'"):
        wv.render_grad(r, cam, W, wrt="pose")
    r = wv.Renderer(vol, "gray-ramp", interpolation="exact", **base)
    for kwargs, match in ((dict(shade=True), "shade=False"), (dict(jitter=True), "jitter=False"),
                          (dict(gradient_opacity=(0.0, 1.0)), "gradient_opacity=None"),
                          (dict(pixel="uint8"), "pixel='float32'")):
        with pytest.raises(ValueError, match=match):
            composite_backward(r, cam, W, wrt="tf", **kwargs)
    with pytest.raises(NotImplementedError, match="blending='maximum' are not implemented"):
        composite_backward(r, cam, W, wrt="tf", blending="maximum")
    with pytest.raises(ValueError, match="wrt must name one or more of tf, volume, pose"):
        composite_backward(r, cam, W, wrt="opacity")
    with pytest.raises(ValueError, match=r"grad_image must be \(4, 4, 4\) finite numbers"):
        composite_backward(r, cam, np.zeros((4, 4)), wrt="tf")
    with pytest.raises(ValueError, match="NaN or infinite"):
        composite_backward(r, cam, np.full((4, 4, 4), np.nan), wrt="tf")


def test_hat_basis_is_the_table_derivative():
    """d table / d control point value, by differences of TransferFunction.lut itself."""
    rng = np.random.default_rng(17)
    _, _, tf, _, _ = random_scene(rng, (8, 8, 8), (4, 4))
    xs = np.linspace(*tf.domain, LUT_SIZE)
    B = hat_basis(tf.opacity_values, xs)
    for k in range(tf.opacities.size):
        o = tf.opacities.copy()
        o[k] = min(o[k] + 0.25, 1.0)
        diff = with_values(tf, opacities=o).lut()[:, 3].astype(np.float64) - tf.lut()[:, 3]
        np.testing.assert_allclose(diff, B[:, k] * (o[k] - tf.opacities[k]), atol=1e-6)


def test_move_camera_is_rigid():
    cam = wv.Camera((10.0, -3.0, 40.0), (1.0, 2.0, 3.0), (0.0, 0.3, 1.0))
    moved = move_camera(cam, (0.1, -0.2, 0.3, 1.0, 2.0, -3.0))
    o0, d0 = cam.rays(5, 4)
    o1, d1 = moved.rays(5, 4)
    R = wv.dvr_grad.rotation_vector_matrix((0.1, -0.2, 0.3))
    np.testing.assert_allclose(o1, o0 + np.array([1.0, 2.0, -3.0]), atol=1e-12)
    np.testing.assert_allclose(d1, d0 @ R.T, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_backward_memory_is_pixels_not_samples(device, monkeypatch):
    """Every array the backward allocates, by size: O(pixels) + the table (+ the volume
    gradient when asked), the same at a 10x finer step (10x more samples)."""
    rng = np.random.default_rng(18)
    v, vol, tf, cam, kw = random_scene(rng, (14, 14, 14), (14, 14))
    r = wv.Renderer(vol, tf, device=device, **kw)
    W = loss_weights(rng, kw)
    for step in (0.45, 0.045):  # kernels built and the volume uploaded outside the count
        composite_backward(r, cam, W, wrt=("tf", "volume", "pose"), step=step)
    sizes = count_allocations(monkeypatch)  # every wp.array made from here on, by size

    def allocated(step, wrt):
        sizes.clear()
        composite_backward(r, cam, W, wrt=wrt, step=step)
        return sum(sizes)

    pixels = kw["width"] * kw["height"]
    coarse, fine = allocated(0.45, ("tf", "pose")), allocated(0.045, ("tf", "pose"))
    assert coarse >= 16 * pixels  # the count sees the upstream gradient's upload
    assert coarse == fine
    # upstream gradient + forward image (vec4 each), the table gradient (4096 vec4), 6 float64; on
    # CUDA each result read back to the host is a second array of its size (its host copy)
    copies = 1 if device == "cpu" else 2
    assert coarse <= 2 * 16 * pixels + copies * (16 * LUT_SIZE + 64)
    assert allocated(0.045, ("tf", "volume", "pose")) <= coarse + copies * 4 * v.size
