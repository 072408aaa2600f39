"""warpvol.torch: the autograd wrappers give the adjoint kernels' gradients (held to central
differences in test_drr.py) through torch, for pose parameters and the mu volume."""

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="torch is not installed (pip install warpvol[torch])")

import warpvol.torch as wvt  # noqa: E402
from warpvol.drr import DRR, DetectorCamera, euler_matrix  # noqa: E402
from warpvol.drr.reference import drr_reference  # noqa: E402


def make(rng, output="line_integral", skip="chebyshev"):
    v = np.zeros((16, 18, 16))
    v[2:-2, 2:-2, 2:-2] = rng.uniform(0.0, 0.05, (12, 14, 12))
    kw = dict(units="mu", spacing=(1.0, 1.1, 0.9), step=0.4, output=output, skip=skip, device="cpu")
    return v, kw


def test_euler_zxy_matches_numpy():
    a = torch.tensor([[0.3, -0.7, 1.1], [0.0, 0.2, -0.4]], dtype=torch.float64)
    for i in range(2):
        np.testing.assert_allclose(wvt.euler_zxy(a)[i].numpy(), euler_matrix(a[i].numpy()), atol=1e-14)


@pytest.mark.parametrize("output", ["line_integral", "transmission"])
def test_module_pose_gradients(output):
    rng = np.random.default_rng(0)
    v, kw = make(rng, output)
    m = wvt.DRR(v.astype(np.float32), sdd=120.0, height=12, width=14, delx=2.4, pivot=60.0, **kw)
    centre = torch.tensor(m.renderer.volume.center, dtype=torch.float64)
    rot = torch.tensor([[0.2, -0.3, 0.1], [0.0, 0.4, -0.2]], dtype=torch.float64, requires_grad=True)
    trans = (centre + torch.tensor([[1.0, -0.5, 0.3], [0.0, 0.0, 0.0]], dtype=torch.float64)).requires_grad_(True)
    img = m(rot, trans)
    assert img.shape == (2, 1, 12, 14)
    w = torch.tensor(rng.normal(size=(2, 1, 12, 14)), dtype=torch.float32)
    (img * w).sum().backward()
    for i in range(2):
        cam = m.camera.with_pose(np.concatenate([rot[i].detach().numpy(), trans[i].detach().numpy()]))
        ref = drr_reference(v, cam, m.renderer.step, m.renderer.volume.world_to_index, m.renderer.volume.origin,
                            output)
        np.testing.assert_allclose(img[i, 0].detach().numpy(), ref, rtol=1e-5, atol=1e-6)
        want = m.renderer.backward(cam, w[i, 0].numpy(), wrt="pose")["pose"][0]
        got = np.concatenate([rot.grad[i].numpy(), trans.grad[i].numpy()])
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7 * np.abs(want).max())


def test_module_diffdrr_frame():
    """frame="diffdrr": DiffDRR's pose numbers give from_diffdrr's camera (held to DiffDRR's own rays in
    test_drr_diffdrr_frame.py), and the gradient w.r.t. them is central differences of the float64 reference."""
    from warpvol.drr import from_diffdrr  # noqa: PLC0415

    rng = np.random.default_rng(3)
    v, kw = make(rng)
    geo = dict(sdd=120.0, height=12, width=14, delx=2.4, dely=2.0, x0=1.5, y0=-2.0)
    m = wvt.DRR(v.astype(np.float32), frame="diffdrr", **geo, **kw)
    r = m.renderer
    rot = torch.tensor([[0.2, -0.3, 0.1]], dtype=torch.float64, requires_grad=True)
    trans = torch.tensor([[1.0, 60.0, -0.5]], dtype=torch.float64, requires_grad=True)
    img = m(rot, trans, parameterization="euler_angles", convention="ZXY")
    w = rng.normal(size=(12, 14))
    (img[0, 0] * torch.tensor(w, dtype=torch.float32)).sum().backward()

    def ref(p):
        cam = from_diffdrr(p[:3], p[3:], center=r.volume.center, **geo)
        return drr_reference(v, cam, r.step, r.volume.world_to_index, r.volume.origin)

    p0 = np.concatenate([rot[0].detach().numpy(), trans[0].detach().numpy()])
    np.testing.assert_allclose(img[0, 0].detach().numpy(), ref(p0), rtol=1e-5, atol=1e-6)
    h = np.array([1e-8] * 3 + [1e-7] * 3)  # as test_drr.py: small enough that no sample crosses a voxel plane
    fd = np.array([((ref(p0 + h[j] * e) - ref(p0 - h[j] * e)) * w).sum() / (2 * h[j]) for j, e in enumerate(np.eye(6))])
    got = np.concatenate([rot.grad[0].numpy(), trans.grad[0].numpy()])
    np.testing.assert_allclose(got, fd, atol=1e-3 * np.abs(fd).max())
    with pytest.raises(ValueError, match="frame='diffdrr' has DiffDRR's cone beam"):
        wvt.DRR(v.astype(np.float32), frame="diffdrr", pivot=60.0, **geo, **kw)
    with pytest.raises(ValueError, match="frame must be"):
        wvt.DRR(v.astype(np.float32), frame="itk", **geo, **kw)


def test_volume_gradient_through_torch():
    rng = np.random.default_rng(1)
    v, kw = make(rng, skip="none")
    r = DRR(v.astype(np.float32), **kw)
    cam = DetectorCamera.facing(r.volume.center, sod=60.0, sdd=120.0, height=10, delx=2.5, rotation=(0.1, 0.2, 0.3))
    mu = torch.tensor(v, dtype=torch.float32, requires_grad=True)
    R = torch.tensor(cam.matrix[None])  # float64: the same rays as the NumPy call
    t = torch.tensor(np.asarray(cam.translation)[None])
    img = wvt.drr(r, [cam], R, t, mu)
    w = torch.tensor(rng.normal(size=img.shape), dtype=torch.float32)
    (img * w).sum().backward()
    want = r.backward(cam, w[0].numpy(), wrt="volume")["volume"]
    np.testing.assert_allclose(mu.grad.numpy(), want, rtol=1e-5, atol=1e-7)
    # the adjoint identity <A dv, w> = <dv, A^T w> against the float64 reference
    dv = rng.normal(size=v.shape)
    lin = float((w[0].numpy() * drr_reference(dv, cam, r.step, r.volume.world_to_index, r.volume.origin)).sum())
    assert abs(float((mu.grad.numpy() * dv).sum()) - lin) <= 1e-4 * abs(lin)


def test_refusals():
    rng = np.random.default_rng(2)
    v, kw = make(rng)
    m = wvt.DRR(v.astype(np.float32), sdd=120.0, height=8, delx=2.0, **kw)
    with pytest.raises(ValueError, match="parameterization must be 'euler_angles' or 'matrix'"):
        m(torch.zeros(1, 3), torch.zeros(1, 3), parameterization="quaternion")
    with pytest.raises(ValueError, match="convention must be 'ZXY'"):
        m(torch.zeros(1, 3), torch.zeros(1, 3), convention="XYZ")


def test_composite_tf_gradients_are_the_adjoints():
    """composite_tf's backward gives composite_backward's control-point gradients (held to
    central differences in test_dvr_grad.py), through a torch loss."""
    import warpvol as wv
    from warpvol.dvr_grad import composite_backward, with_values

    rng = np.random.default_rng(5)
    v = np.zeros((12, 12, 12), np.float32)
    v[2:-2, 2:-2, 2:-2] = rng.uniform(0.0, 1.0, (8, 8, 8))
    vol = wv.Volume(v)
    base = wv.TransferFunction([(0.0, (0.2, 0.3, 0.4)), (1.0, (0.9, 0.5, 0.1))], [(0.0, 0.0), (0.5, 0.3), (1.0, 0.6)])
    r = wv.Renderer(vol, base, device="cpu", width=12, height=10, interpolation="exact", shade=False)
    cam = wv.Camera.orbit(vol, azimuth=20.0)
    colors = torch.tensor(base.colors * 0.8, requires_grad=True)
    opac = torch.tensor(base.opacities * 0.9, requires_grad=True)
    W = torch.from_numpy(rng.normal(size=(10, 12, 4)).astype(np.float32))
    img = wvt.composite_tf(r, cam, colors, opac, base=base)
    (img * W).sum().backward()
    tf = with_values(base, colors=colors.detach().numpy(), opacities=opac.detach().numpy())
    r2 = wv.Renderer(vol, tf, device="cpu", width=12, height=10, interpolation="exact", shade=False)
    np.testing.assert_array_equal(img.detach().numpy(), r2.render(cam))
    g = composite_backward(r2, cam, W.numpy(), wrt="tf")
    np.testing.assert_allclose(colors.grad.numpy(), g["color"], rtol=1e-6)
    np.testing.assert_allclose(opac.grad.numpy(), g["opacity"], rtol=1e-6)
    with pytest.raises(ValueError, match="colors must be"):
        wvt.composite_tf(r, cam, colors[:1], opac, base=base)
