"""warpvol's DRR against DiffDRR's forward output on the same CT, detector and pose (docs/drr.md,
"Against DiffDRR").

Both integrate the same mu = hu_to_mu(HU) (DiffDRR's own HU-to-density rescaling is replaced by
writing mu into its ``density`` buffer), through ``from_diffdrr``'s camera for DiffDRR's pose.
What differs is the model of mu between and beyond the voxel centres:

* DiffDRR ``renderer="trilinear"`` is ``grid_sample`` (trilinear, ``align_corners=False``, zero
  padding): trilinear between voxel centres *and* a ramp to 0 over the half voxel outside the
  outer centres. warpvol integrates inside the box of voxel centres, so it equals DiffDRR's
  trilinear on the volume padded with one zero voxel on every face (held to 1e-3 here), and on
  the volume itself wherever the outer voxels are 0.
* The pose gradient of a registration loss agrees with DiffDRR's autograd (trilinear) to ~1 %.
* DiffDRR ``renderer="siddon"`` (its default) integrates the nearest-neighbour volume exactly;
  per pixel it differs from the trilinear integral by up to ~10 % of the maximum on the sample's
  5 mm slices, while the image total agrees to < 0.5 %.

Needs ``pip install diffdrr`` (and torch); /work/venv and CI have neither, and skip.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA, requires_data

pytest.importorskip("torch", reason="torch is not installed (DiffDRR needs it)")
pytest.importorskip("diffdrr", reason="diffdrr is not installed (pip install diffdrr: its own venv, see docs/drr.md)")

import torch  # noqa: E402
from diffdrr.data import read  # noqa: E402
from diffdrr.drr import DRR as DiffDRR  # noqa: E402
from torchio import ScalarImage  # noqa: E402

import warpvol as wv  # noqa: E402
from warpvol.drr import from_diffdrr, hu_to_mu  # noqa: E402

pytestmark = pytest.mark.slow

POSES = [((0.0, 0.0, 0.0), (0.0, 700.0, 0.0)), ((0.2, 0.15, -0.1), (10.0, 700.0, -5.0))]


def diffdrr_image(volume, mu, renderer, rot, trans, geo, **kw):
    t_mu = torch.from_numpy(np.ascontiguousarray(mu.transpose(2, 1, 0)))  # warpvol (z, y, x) -> torchio (x, y, z)
    subject = read(ScalarImage(tensor=t_mu[None], affine=volume.index_to_world), orientation="AP")
    d = DiffDRR(subject, renderer=renderer, **geo)
    d.density = t_mu  # mu itself: a plain line integral, no HU-to-density rescaling
    with torch.no_grad():
        img = d(torch.tensor([rot]), torch.tensor([trans]), parameterization="euler_angles", convention="ZXY", **kw)
    return img[0, 0].double().numpy()


def warpvol_image(volume, mu, rot, trans, geo, center):
    cam = from_diffdrr(rot, trans, center=center, **geo)
    return wv.DRR(volume.with_data(mu), units="mu", step=0.25).render(cam).astype(np.float64)


def pad_zero(volume, mu):
    """The volume with one zero voxel on every face (the same world positions for the old voxels)."""
    origin = volume.index_to_world @ np.array([-1.0, -1.0, -1.0, 1.0])
    return wv.Volume(np.pad(mu, 1), spacing=volume.spacing, origin=origin[:3], direction=volume.direction)


def zero_border(mu):
    m = mu.copy()
    m[[0, -1]] = 0
    m[:, [0, -1]] = 0
    m[:, :, [0, -1]] = 0
    return m


def sample():
    v = wv.load(wv.sample_path())
    return v, hu_to_mu(v.data)


def stats(w, ref):
    d = np.abs(w - ref)
    return d.max() / ref.max(), 10 * np.log10(ref.max() ** 2 / np.mean(d ** 2)), w.sum() / ref.sum()


GEO = dict(sdd=1000.0, height=40, width=44, delx=6.0, dely=6.5, x0=5.0, y0=-3.0)


@pytest.mark.parametrize("rot, trans", POSES)
def test_trilinear_matches(rot, trans):
    vol, mu = sample()
    # DiffDRR's integration step: 4000 points over the rays' span, < 0.3 mm (its default, 500, is coarser)
    ref = diffdrr_image(vol, mu, "trilinear", rot, trans, GEO, n_points=4000)
    padded = pad_zero(vol, mu)
    rel, psnr, _ = stats(warpvol_image(padded, padded.data, rot, trans, GEO, vol.center), ref)
    assert rel < 1e-3 and psnr > 70, (rel, psnr)
    # the same CT with air in its outer voxels: no padding needed
    m0 = zero_border(mu)
    ref0 = diffdrr_image(vol, m0, "trilinear", rot, trans, GEO, n_points=4000)
    rel0, psnr0, _ = stats(warpvol_image(vol, m0, rot, trans, GEO, vol.center), ref0)
    assert rel0 < 1e-3 and psnr0 > 70, (rel0, psnr0)
    # the unpadded CT: its outer slices are tissue (mu up to 0.034/mm), so the half voxel DiffDRR adds shows
    rel_raw, _, _ = stats(warpvol_image(vol, mu, rot, trans, GEO, vol.center), ref)
    assert rel_raw > 10 * rel, "the boundary half voxel should matter for this CT (else the padding test is idle)"


@pytest.mark.parametrize("rot, trans", POSES[1:])
def test_siddon_agrees_in_total(rot, trans):
    vol, mu = sample()
    m0 = zero_border(mu)
    ref = diffdrr_image(vol, m0, "siddon", rot, trans, GEO)
    rel, psnr, total = stats(warpvol_image(vol, m0, rot, trans, GEO, vol.center), ref)
    assert abs(total - 1.0) < 5e-3 and psnr > 30 and rel < 0.2, (rel, psnr, total)


@requires_data(DATA / "dicom" / "ct_head_phantom_512px")
def test_phantom512_trilinear_matches():
    vol = wv.load(DATA / "dicom" / "ct_head_phantom_512px", progress=False)
    mu = hu_to_mu(vol.data)
    geo = dict(sdd=1020.0, height=32, delx=9.0)
    rot, trans = POSES[1]
    ref = diffdrr_image(vol, mu, "trilinear", rot, trans, geo, n_points=3000)
    padded = pad_zero(vol, mu)
    rel, psnr, _ = stats(warpvol_image(padded, padded.data, rot, trans, geo, vol.center), ref)
    assert rel < 2e-3 and psnr > 60, (rel, psnr)


def test_pose_gradient_matches_diffdrr_autograd():
    """The registration loss sum((img - target)²) w.r.t. DiffDRR's six pose numbers: warpvol's adjoint
    (frame="diffdrr"; exact for its float64-checked forward) against DiffDRR's autograd through its
    float32 trilinear renderer. They differentiate slightly different sums (DiffDRR's sample points
    move with the rays' global alpha span), so within 3 % of the largest component."""
    import warpvol.torch as wvt  # noqa: PLC0415

    vol, mu = sample()
    m0 = zero_border(mu)
    t_mu = torch.from_numpy(np.ascontiguousarray(m0.transpose(2, 1, 0)))
    theirs = DiffDRR(read(ScalarImage(tensor=t_mu[None], affine=vol.index_to_world)), renderer="trilinear", **GEO)
    theirs.density = t_mu
    ours = wvt.DRR(vol.with_data(m0), units="mu", step=0.25, frame="diffdrr", device="cpu", **GEO)
    grads = []
    for f, kw, dt in ((theirs, {"n_points": 4000}, torch.float32), (ours, {}, torch.float64)):
        with torch.no_grad():
            target = f(torch.tensor([[0.25, 0.1, -0.05]], dtype=dt), torch.tensor([[14.0, 700.0, -9.0]], dtype=dt),
                       parameterization="euler_angles", convention="ZXY", **kw)
        rot = torch.tensor([POSES[1][0]], dtype=dt, requires_grad=True)
        trans = torch.tensor([POSES[1][1]], dtype=dt, requires_grad=True)
        img = f(rot, trans, parameterization="euler_angles", convention="ZXY", **kw)
        ((img - target) ** 2).sum().backward()
        grads.append(np.concatenate([rot.grad[0].double().numpy(), trans.grad[0].double().numpy()]))
    np.testing.assert_allclose(grads[1], grads[0], atol=0.03 * np.abs(grads[0]).max())
