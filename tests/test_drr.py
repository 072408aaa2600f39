"""DRR forward and gradients (warpvol.drr) against independent float64 code.

Forward: the float64 NumPy reference (warpvol/drr/reference.py, same discrete sum, no shared
code) and closed-form path lengths through a box and a ball. Gradients: float64 central
differences of the reference, for all six pose parameters and for the voxel values, with and
without empty-space skipping. Memory: what the backward pass allocates, by size.
"""

import numpy as np
import pytest
from alloc_count import count_allocations

import warpvol as wv
from warpvol.drr import DRR, DetectorCamera, euler_derivatives, euler_matrix, hu_to_mu
from warpvol.drr.reference import drr_reference


def random_volume(rng, shape=(18, 20, 16)):
    """Random mu (1/mm) inside, zero on a 2-voxel border: air around the object, so samples
    entering or leaving the box add nothing (the pose gradient ignores that discrete event)."""
    v = np.zeros(shape)
    v[2:-2, 2:-2, 2:-2] = rng.uniform(0.0, 0.05, tuple(s - 4 for s in shape))
    v[2:-2, 2:-2, 2:-2] *= rng.uniform(size=v[2:-2, 2:-2, 2:-2].shape) < 0.7  # some air inside too
    return v


def scene(rng, parallel, device, skip="none", output="line_integral", shape=(18, 20, 16)):
    v = random_volume(rng, shape)
    d = DRR(v.astype(np.float32), units="mu", spacing=(1.1, 0.9, 1.0), origin=(-3.0, 2.0, 1.0), skip=skip,
            output=output, step=0.4, device=device, block_size=2)
    rot = tuple(rng.uniform(-0.5, 0.5, 3))
    if parallel:
        cam = DetectorCamera(sdd=120.0, height=16, width=18, delx=1.3, dely=1.1, rotation=rot, parallel=True,
                             translation=tuple(d.volume.center + rng.uniform(-1, 1, 3)), pivot=30.0, x0=0.4)
    else:
        cam = DetectorCamera.facing(d.volume.center + rng.uniform(-1, 1, 3), sod=60.0, sdd=120.0, height=16,
                                    width=18, delx=2.5, rotation=rot, x0=1.0, y0=-2.0)
    return v, d, cam


def reference(d, v, cam, output=None):
    return drr_reference(v, cam, d.step, d.volume.world_to_index, d.volume.origin, output or d.output)


@pytest.mark.parametrize("parallel", [False, True], ids=["cone", "parallel"])
@pytest.mark.parametrize("skip", ["none", "chebyshev"])
def test_forward_matches_float64_reference(device, parallel, skip):
    rng = np.random.default_rng(3)
    for _ in range(2):
        v, d, cam = scene(rng, parallel, device, skip)
        img = d.render(cam)
        ref = reference(d, v, cam)
        assert ref.max() > 0.2  # the rays cross the object
        np.testing.assert_allclose(img, ref, atol=2e-6 * ref.max(), rtol=1e-5)


def test_skipping_changes_nothing(device):
    """Skipped samples lie in blocks where mu is 0: the sums and the pose gradient are the same."""
    rng = np.random.default_rng(4)
    v, d, cam = scene(rng, False, device, "none")
    skipper = DRR(d.volume, units="mu", step=d.step, skip="chebyshev", block_size=2, device=device)
    np.testing.assert_array_equal(skipper.render(cam), d.render(cam))
    w = rng.normal(size=(cam.height, cam.width))
    np.testing.assert_allclose(skipper.backward(cam, w)["pose"], d.backward(cam, w)["pose"], rtol=1e-6)


def soft_box_mu(shape, lo, hi, mu):
    v = np.zeros(shape)
    v[lo[2]:hi[2] + 1, lo[1]:hi[1] + 1, lo[0]:hi[0] + 1] = mu
    return v


def slab_chord(o, d, lo, hi):
    """Closed-form length of the segment of the ray o + s d (s >= 0, |d| = 1) inside the box."""
    with np.errstate(divide="ignore"):
        ta, tb = (lo - o) / d, (hi - o) / d
    t0 = np.maximum(np.minimum(ta, tb).max(axis=-1), 0.0)
    t1 = np.maximum(ta, tb).min(axis=-1)
    return np.maximum(t1 - t0, 0.0)


@pytest.mark.parametrize("parallel", [False, True], ids=["cone", "parallel"])
def test_box_closed_form(device, parallel):
    """A box of voxels lo..hi at mu, trilinear: a ray crossing its faces (away from its edges)
    sees mu times the chord of the box lo - 0.5 .. hi + 0.5 (each face ramp integrates to half a
    voxel each side). Spacing 1 mm, origin 0, so index = world."""
    shape, lo, hi, mu = (40, 40, 40), np.array([10, 12, 8]), np.array([27, 25, 30]), 0.02
    v = soft_box_mu(shape, lo, hi, mu)
    d = DRR(v.astype(np.float32), units="mu", spacing=(1.0, 1.0, 1.0), step=0.05, device=device)
    centre = (lo + hi) / 2.0
    cam = DetectorCamera.facing(centre, sod=200.0, sdd=400.0, height=24, delx=1.2, rotation=(0.2, 0.1, 0.15),
                                parallel=parallel)
    img = d.render(cam)
    o, dirs = cam.rays()
    blo, bhi = lo - 0.5, hi + 0.5
    chord = mu * slab_chord(o, dirs, blo, bhi)
    # Rays clear of the box's edges by more than a voxel on the entry and exit faces.
    clear = np.ones(chord.shape, bool)
    for s in (slab_chord(o, dirs, blo + 1.0, bhi - 1.0), slab_chord(o, dirs, blo - 1.0, bhi + 1.0)):
        clear &= np.abs(mu * s - chord) < mu * 2.5 / np.max(np.abs(dirs), axis=-1)
    inner = slab_chord(o, dirs, blo + 1.5, bhi - 1.5) > 0
    sel = clear & inner
    assert sel.sum() > 50
    # The Riemann sum of a piecewise-linear profile errs by at most step * (slope jump) per kink.
    np.testing.assert_allclose(img[sel], chord[sel], rtol=0, atol=mu * 4 * 0.05 * 2)
    assert np.abs(img[sel] - chord[sel]).max() < 0.01 * chord[sel].max()


@pytest.mark.parametrize("parallel", [False, True], ids=["cone", "parallel"])
def test_a_ray_ends_at_its_detector_pixel(device, parallel):
    """Issue 29 item 5: a uniform 20³ box of mu = 0.02 (1 mm voxels), the principal ray along
    +z, the detector plane half-way through the box: the line integral runs from the box's face
    to the detector (mu * 9.5 mm = 0.19), not through the whole chord (0.38). Exact up to the
    lattice's end points (a sample at each end): within 2 mu step."""
    mu, step = 0.02, 0.01
    d = DRR(np.full((20, 20, 20), mu, np.float32), units="mu", spacing=(1.0, 1.0, 1.0), step=step, device=device)
    # source (or source plane) 30.25 mm before the face z = 0, detector plane at z = 9.5
    cam = DetectorCamera(sdd=39.75, height=3, width=3, delx=0.5, parallel=parallel, translation=(9.5, 9.5, -30.25))
    img = d.render(cam)
    np.testing.assert_allclose(img[1, 1], 0.19, atol=2 * mu * step)
    o, dirs = cam.rays()
    ends = o + dirs * cam.ray_lengths()[..., None]
    np.testing.assert_allclose(ends[..., 2], 9.5)  # every ray ends on the detector plane
    exact = mu * np.linalg.norm(ends - (o - dirs * (o[..., 2:] + 0.0) / dirs[..., 2:]), axis=-1)  # face z=0 → pixel
    np.testing.assert_allclose(img, exact, atol=2 * mu * step)
    # The adjoint marches the same samples: dL/dmu for L = I (one pixel) sums to I / mu, nothing
    # past the detector (voxel planes z >= 11 lie beyond the last sample's trilinear reach).
    w = np.zeros((3, 3))
    w[1, 1] = 1.0
    g = d.backward(cam, w, wrt="volume")["volume"]
    np.testing.assert_allclose(g.sum(), img[1, 1] / mu, rtol=1e-4)  # float32 sums of ~950 samples
    assert np.all(g[11:] == 0.0) and g[:10].min() >= 0.0 and g[9].sum() > 0
    np.testing.assert_allclose(reference(d, d.mu.numpy(), cam), img, rtol=1e-4)
    tr = DRR(d.volume, units="mu", step=step, output="transmission", device=device).render(cam)
    np.testing.assert_allclose(tr, np.exp(-img), rtol=1e-5)


def test_the_attenuation_blend_mode_integrates_what_lies_ahead_of_the_eye(device):
    """The Renderer's ``attenuation`` mode has no detector: a ray runs from the eye to where it
    leaves the volume. The same uniform box (alpha 0.02 per mm), the eye outside (the whole
    chord, 19 mm) and at its centre (9.5 mm ahead): exact within the lattice's two end samples."""
    import warpvol as wv

    mu, step = 0.02, 0.01
    vol = wv.Volume(np.ones((20, 20, 20), np.float32))
    tf = wv.TransferFunction([(0, (1, 1, 1)), (2, (1, 1, 1))], [(0, mu), (2, mu)], opacity_unit_distance=1.0)
    r = wv.Renderer(vol, tf, device=device, settings=wv.RenderSettings(blending="attenuation", step=step, width=3,
                                                                        height=3))
    for eye_z, length in ((-30.0, 19.0), (9.5, 9.5)):
        img = r.render(wv.Camera(position=(9.5, 9.5, eye_z), focal_point=(9.5, 9.5, 40.0), view_up=(0, 1, 0),
                                 view_angle=5.0))
        line = -np.log1p(-img[1, 1, 0].astype(np.float64))
        assert abs(line - mu * length) <= 2 * mu * step + 1e-5, (eye_z, line)


def test_detector_inside_the_volume_gradients_match_the_reference(device):
    """The pose and volume adjoints with the detector cutting the object: against float64
    central differences of the reference (which ends each ray at its pixel too)."""
    rng = np.random.default_rng(31)
    v = random_volume(rng)
    d = DRR(v.astype(np.float32), units="mu", spacing=(1.1, 0.9, 1.0), origin=(-3.0, 2.0, 1.0), step=0.4,
            device=device)
    cam = DetectorCamera.facing(d.volume.center + rng.uniform(-1, 1, 3), sod=60.0, sdd=60.0, height=12, width=14,
                                delx=1.0, rotation=tuple(rng.uniform(-0.3, 0.3, 3)))
    far = DetectorCamera.facing(d.volume.center, sod=60.0, sdd=120.0, height=12, width=14, delx=2.0,
                                rotation=cam.rotation)  # the same rays through the whole object
    img, whole = d.render(cam), d.render(far)
    assert 0.3 * whole.max() < img.max() and np.mean(img) < 0.8 * np.mean(whole)  # the detector cuts it
    np.testing.assert_allclose(img, reference(d, v, cam), atol=2e-6 * img.max(), rtol=1e-5)
    w = rng.normal(size=(cam.height, cam.width))
    assert_rel(d.backward(cam, w, wrt="pose")["pose"][0], pose_fd(d, v, cam, w, "line_integral"))
    gv = d.backward(cam, w, wrt="volume")["volume"]
    L = lambda vol: float((w * reference(d, vol, cam)).sum())  # noqa: E731
    for _ in range(3):
        dv = rng.normal(size=v.shape)
        fd = (L(v + 1e-4 * dv) - L(v - 1e-4 * dv)) / 2e-4
        assert abs(float((gv * dv).sum()) - fd) <= 1e-3 * abs(fd)


def ball_mu(n, radius, mu, sub=4):
    """Partial-volume ball: each voxel holds mu times the fraction of it inside (sub³ samples)."""
    c = (n - 1) / 2.0
    off = (np.arange(sub) + 0.5) / sub - 0.5
    g = np.arange(n, dtype=np.float64)
    acc = np.zeros((n, n, n))
    for dz in off:
        for dy in off:
            for dx in off:
                z, y, x = np.meshgrid(g + dz, g + dy, g + dx, indexing="ij")
                acc += ((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2) <= radius**2
    return mu * acc / sub**3, np.array([c, c, c])


@pytest.mark.parametrize("parallel", [False, True], ids=["cone", "parallel"])
def test_ball_closed_form(device, parallel):
    """mu * 2 sqrt(r² - b²) for a ray at distance b from the centre of a ball of radius r.
    Voxelised (partial volume) and interpolated, the ball's edge blurs by about a voxel: rays
    with b < 0.8 r are held to 1.5 % of the central chord."""
    n, r, mu = 36, 13.0, 0.02
    v, c = ball_mu(n, r, mu)
    d = DRR(v.astype(np.float32), units="mu", spacing=(1.0, 1.0, 1.0), step=0.1, device=device)
    cam = DetectorCamera.facing(c, sod=150.0, sdd=300.0, height=20, delx=2.0 if not parallel else 1.3,
                                rotation=(0.3, -0.4, 0.2), parallel=parallel)
    img = d.render(cam)
    o, dirs = cam.rays()
    b = np.linalg.norm(np.cross(c - o, dirs), axis=-1)
    chord = mu * 2 * np.sqrt(np.maximum(r**2 - b**2, 0.0))
    sel = b < 0.8 * r
    assert sel.sum() > 40
    assert np.abs(img[sel] - chord[sel]).max() < 0.015 * 2 * r * mu
    # Outside the ball's blurred edge, nothing.
    assert np.all(img[b > r + 2.0] == 0.0)  # partial voxels reach r + 0.87, trilinear one more


def pose_fd(d, v, cam, w, output):
    L = lambda c: float((w * reference(d, v, c, output)).sum())  # noqa: E731
    out = np.empty(6)
    for j in range(6):
        # Tiny steps: the trilinear field has kinks on voxel planes, and with ~10^4 samples a
        # 1e-6 rad step moves some sample across one (its derivative jumps there).
        h = 1e-8 if j < 3 else 1e-7  # rad, mm
        e = np.zeros(6)
        e[j] = h
        out[j] = (L(cam.with_pose(cam.pose + e)) - L(cam.with_pose(cam.pose - e))) / (2 * h)
    return out


def assert_rel(g, fd, tol=1e-3):
    """Every component within tol of the float64 central difference, relative to the largest."""
    scale = np.abs(fd).max()
    assert scale > 0
    assert np.all(np.abs(g - fd) <= tol * scale), (g, fd)


@pytest.mark.parametrize("parallel", [False, True], ids=["cone", "parallel"])
@pytest.mark.parametrize("skip", ["none", "chebyshev"])
@pytest.mark.parametrize("output", ["line_integral", "transmission"])
def test_pose_gradient_central_differences(device, parallel, skip, output):
    rng = np.random.default_rng(10 + parallel + 2 * (skip == "none"))
    for _ in range(2):
        v, d, cam = scene(rng, parallel, device, skip, output)
        w = rng.normal(size=(cam.height, cam.width))
        g = d.backward(cam, w, wrt="pose")
        assert_rel(g["pose"][0], pose_fd(d, v, cam, w, output))


@pytest.mark.parametrize("parallel", [False, True], ids=["cone", "parallel"])
@pytest.mark.parametrize("output", ["line_integral", "transmission"])
def test_volume_gradient(device, parallel, output):
    """Directional derivatives along random directions (float64 central differences), and single
    voxels, of L = sum(w * image). The volume gradient marches every sample even when the
    renderer skips (air voxels get gradient too)."""
    rng = np.random.default_rng(20 + parallel)
    v, d, cam = scene(rng, parallel, device, "chebyshev", output)
    w = rng.normal(size=(cam.height, cam.width))
    gv = d.backward(cam, w, wrt="volume")["volume"]
    L = lambda vol: float((w * reference(d, vol, cam, output)).sum())  # noqa: E731
    h = 1e-4
    dirs = [rng.normal(size=v.shape) for _ in range(3)]
    for k in range(6):  # single voxels on the rays' paths, inside and in the air border
        e = np.zeros(v.shape)
        e[tuple(rng.integers(1, np.array(v.shape) - 1))] = 1.0
        dirs.append(e)
    for dv in dirs:
        fd = (L(v + h * dv) - L(v - h * dv)) / (2 * h)
        got = float((gv * dv).sum())
        assert abs(got - fd) <= 1e-3 * max(abs(fd), np.abs(gv).max() * np.abs(dv).sum() * 1e-2), (got, fd)
    assert np.abs(gv[:2]).max() > 0  # the air border gets gradient


def test_pose_and_volume_together_and_batches(device):
    rng = np.random.default_rng(7)
    v, d, cam = scene(rng, False, device, "chebyshev")
    cams = [cam, cam.with_pose(cam.pose + np.array([0.05, -0.02, 0.01, 1.0, -0.5, 2.0]))]
    imgs = d.render(cams)
    for i, c in enumerate(cams):
        np.testing.assert_array_equal(imgs[i], d.render(c))
    w = rng.normal(size=imgs.shape)
    both = d.backward(cams, w, wrt=("pose", "volume"))
    for i, c in enumerate(cams):
        one = d.backward(c, w[i], wrt="pose")
        np.testing.assert_allclose(both["pose"][i], one["pose"][0], rtol=1e-6, atol=1e-9)
    vol = d.backward(cams[0], w[0], wrt="volume")["volume"] + d.backward(cams[1], w[1], wrt="volume")["volume"]
    np.testing.assert_allclose(both["volume"], vol, rtol=1e-5, atol=1e-6)


def test_backward_memory_is_pixels_not_samples(device, monkeypatch):
    """Every array the backward pass allocates, by size: O(pixels) (+ the volume gradient when
    asked for), the same at a 10x finer step (10x more samples)."""
    rng = np.random.default_rng(8)
    v, d, cam = scene(rng, False, device, "chebyshev", "transmission")
    w = rng.normal(size=(cam.height, cam.width))
    d.backward(cam, w, wrt=("pose", "volume"))  # kernels and skip map built outside the count
    sizes = count_allocations(monkeypatch)  # every wp.array made from here on, by size

    def allocated(step, wrt):
        sizes.clear()
        d.step = step
        d.backward(cam, w, wrt=wrt)
        return sum(sizes)

    pixels = cam.height * cam.width
    coarse, fine = allocated(0.4, "pose"), allocated(0.04, "pose")
    assert coarse >= 4 * pixels  # the count sees the upstream gradient's upload
    assert coarse == fine
    # upstream gradient + forward image (float32 each), the views, 12 float64 per view; on CUDA each
    # result read back to the host is a second array of its size (seen on an H100: 2 x the volume)
    copies = 1 if device == "cpu" else 2
    assert coarse <= 2 * 4 * pixels + copies * 4096
    with_volume = allocated(0.04, ("pose", "volume"))
    assert with_volume <= coarse + copies * 4 * v.size + 4096


def test_refusals():
    d = DRR(np.zeros((4, 4, 4), np.float32), units="mu")
    cam = DetectorCamera(sdd=100.0, height=4, delx=1.0, translation=(1.5, 1.5, -50.0))
    with pytest.raises(ValueError, match="wrt must name one or more of pose, volume"):
        d.backward(cam, np.zeros((4, 4)), wrt="transfer_function")
    with pytest.raises(ValueError, match=r"grad_image must be \(1, 4, 4\)"):
        d.backward(cam, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="sdd must be a positive number of mm"):
        DetectorCamera(sdd=-1.0, height=4, delx=1.0)
    with pytest.raises(ValueError, match="unknown rotation convention 'XYZ'"):
        DetectorCamera(sdd=1.0, height=4, delx=1.0, convention="XYZ")
    with pytest.raises(ValueError, match="units must be 'hu' or 'mu'"):
        DRR(np.zeros((4, 4, 4), np.float32), units="HU")
    with pytest.raises(ValueError, match="at least 2 voxels on every axis"):
        DRR(np.zeros((1, 4, 4), np.float32))
    with pytest.raises(ValueError, match="march it without skipping"):
        from warpvol.march.adjoint import adjoint_kernel

        adjoint_kernel(d.config("chebyshev"), "volume")


def test_geometry_conventions():
    """Identity pose: the source at the origin looking along +z, columns along +x, rows along +y;
    the principal point shifts the detector; ZXY is Rz @ Rx @ Ry, and its derivatives are."""
    cam = DetectorCamera(sdd=100.0, height=2, width=3, delx=2.0, dely=1.0, x0=0.5, y0=-0.25)
    o, d = cam.rays()
    assert np.allclose(o, 0.0)
    u = np.array([-2.0, 0.0, 2.0]) + 0.5
    vv = np.array([-0.5, 0.5]) - 0.25
    expect = np.stack(np.broadcast_arrays(u[None, :], vv[:, None], 100.0), axis=-1)
    np.testing.assert_allclose(d, expect / np.linalg.norm(expect, axis=-1, keepdims=True))
    a, b, c = 0.3, -0.7, 1.1
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    Ry = np.array([[np.cos(c), 0, np.sin(c)], [0, 1, 0], [-np.sin(c), 0, np.cos(c)]])
    np.testing.assert_allclose(euler_matrix((a, b, c)), Rz @ Rx @ Ry, atol=1e-15)
    dR = euler_derivatives((a, b, c))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-6
        fd = (euler_matrix(np.array((a, b, c)) + e) - euler_matrix(np.array((a, b, c)) - e)) / 2e-6
        np.testing.assert_allclose(dR[j], fd, atol=1e-8)
    iso = DetectorCamera.facing((10.0, 20.0, 30.0), sod=50.0, sdd=100.0, height=2, delx=1.0, rotation=(a, b, c))
    np.testing.assert_allclose(iso.source, np.array([10.0, 20.0, 30.0]) - 50.0 * euler_matrix((a, b, c))[:, 2])


def test_hu_to_mu():
    np.testing.assert_allclose(hu_to_mu([-1000.0, -2000.0, 0.0, 1000.0], mu_water=0.02), [0.0, 0.0, 0.02, 0.04])
    with pytest.raises(ValueError, match="mu_water must be a positive number"):
        hu_to_mu([0.0], mu_water=0.0)


def test_render_grad_dispatch_and_refusal():
    import warpvol as wv

    rng = np.random.default_rng(9)
    v, d, cam = scene(rng, False, "cpu")
    w = rng.normal(size=(cam.height, cam.width))
    np.testing.assert_array_equal(wv.render_grad(d, cam, w)["pose"], d.backward(cam, w)["pose"])
    r = wv.Renderer(v.astype(np.float32), device="cpu", blending="maximum")
    with pytest.raises(NotImplementedError, match=r"gradients of blending='maximum' are not implemented"):
        wv.render_grad(r, wv.Camera(), np.zeros((4, 4, 4)))
    with pytest.raises(NotImplementedError, match="no gradients for a str"):
        wv.render_grad("renderer", wv.Camera(), np.zeros((4, 4, 4)))


def test_docs_page_examples_run():
    """Every python block of docs/drr.md runs (the torch one only where torch is installed):
    the DRR's, from_diffdrr's, the composite DVR gradients', the torch module's."""
    import importlib.util
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "drr.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 4
    ns = {}
    for b in blocks:
        if "import torch" in b and importlib.util.find_spec("torch") is None:
            continue
        exec(compile(b, "docs/drr.md", "exec"), ns)  # noqa: S102
    assert ns["grads"]["pose"].shape == (1, 6)
    assert ns["img_d"].shape == (32, 32) and ns["img_d"].max() > 0  # from_diffdrr's AP view sees the head
    assert ns["vgrads"]["opacity"].shape == (5,) and ns["vgrads"]["pose"].shape == (6,)


@pytest.mark.parametrize("cut", ["planes", "box"])
def test_clip_planes_and_crop_boxes_cut_the_drr_and_its_gradients(device, cut):
    """The DRR's rays take the skeleton's clipped set-up: what the planes or the (oriented) box
    cut away is not in the image, nor in the volume gradient; the float64 reference cuts in world
    space on its own."""
    from warpvol.scene.clip import clip_planes_from, crop_box_from

    rng = np.random.default_rng(31)
    v = random_volume(rng, (18, 20, 16))
    base = dict(units="mu", spacing=(1.1, 0.9, 1.0), origin=(-3.0, 2.0, 1.0), step=0.4, device=device, block_size=2)
    whole = DRR(v.astype(np.float32), **base)
    c = whole.volume.center
    clip = dict(clip_planes=[(tuple(c), (0.3, 1.0, 0.2))]) if cut == "planes" else \
        dict(crop_box=wv.CropBox(center=tuple(c), half_size=(5.0, 4.0, 6.0),
                                 axes=((0.8, 0.6, 0.0), (-0.6, 0.8, 0.0), (0.0, 0.0, 1.0))))
    d = DRR(v.astype(np.float32), skip="chebyshev", **base, **clip)
    cam = DetectorCamera.facing(c, sod=60.0, sdd=120.0, height=16, width=18, delx=2.5, rotation=(0.3, -0.2, 0.1))
    planes, box = clip_planes_from(clip.get("clip_planes", ())), crop_box_from(clip.get("crop_box"))
    ref = drr_reference(v, cam, d.step, d.volume.world_to_index, d.volume.origin, clip_planes=planes, crop_box=box)
    img = d.render(cam)
    assert np.abs(img - whole.render(cam)).max() > 0.1 * ref.max()  # the cut shows
    np.testing.assert_allclose(img, ref, atol=2e-6 * ref.max(), rtol=1e-5)
    np.testing.assert_array_equal(DRR(v.astype(np.float32), skip="none", **base, **clip).render(cam), img)
    w = rng.normal(size=img.shape)
    gv = d.backward(cam, w, wrt="volume")["volume"]
    dv = rng.normal(size=v.shape)
    h = 1e-4
    L = lambda vol: float((w * drr_reference(vol, cam, d.step, d.volume.world_to_index, d.volume.origin,  # noqa: E731
                                             clip_planes=planes, crop_box=box)).sum())
    fd = (L(v + h * dv) - L(v - h * dv)) / (2 * h)
    assert abs(float((gv * dv).sum()) - fd) <= 1e-3 * abs(fd), (float((gv * dv).sum()), fd)
