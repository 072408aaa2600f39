"""from_diffdrr: the DetectorCamera that casts DiffDRR's rays (no torch, no diffdrr needed).

The reference below is a float64 NumPy transcription of what DiffDRR 0.6.1 does to make its rays
(diffdrr/detector.py ``_initialize_carm`` and ``forward``, diffdrr/pose.py ``convert`` and
``RigidTransform.compose``, diffdrr/data.py's ``reorient`` matrices), kept step by step as DiffDRR
writes it and sharing nothing with warpvol/drr/diffdrr.py. tests/test_diffdrr_compare.py holds
the images to DiffDRR itself where it is installed.
"""

from __future__ import annotations

import numpy as np
import pytest

from warpvol.drr import euler_matrix, from_diffdrr, matrix_to_zxy

REORIENT = {"AP": [[1, 0, 0], [0, 0, -1], [0, 1, 0]], "PA": [[1, 0, 0], [0, 0, 1], [0, 1, 0]], None: np.eye(3)}


def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def diffdrr_rays(rotation, translation, sdd, height, width, delx, dely, x0, y0, orientation, reverse_x_axis):
    """DiffDRR's source (3,) and per-pixel targets (height, width, 3), world = DiffDRR's (centred) frame."""
    h_off = 1.0 if height % 2 else 0.5
    w_off = 1.0 if width % 2 else 0.5
    t = -(np.arange((-height) // 2, height // 2) + h_off)      # torch.arange(-self.height // 2, ...)
    s = -(np.arange((-width) // 2, width // 2) + w_off)
    if not reverse_x_axis:
        s = -s
    coefs = np.array([(ti, si) for ti in t for si in s])          # torch.cartesian_prod(t, s)
    basis = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    target = coefs @ basis + np.array([0.0, 0.0, 1.0])
    calib = np.array([[delx, 0, 0, x0], [0, dely, 0, y0], [0, 0, sdd, 0], [0, 0, 0, 1.0]])
    target = target @ calib[:3, :3].T + calib[:3, 3]
    R = _rot("Z", rotation[0]) @ _rot("X", rotation[1]) @ _rot("Y", rotation[2])   # pytorch3d, "ZXY"
    extrinsic = np.eye(4)
    extrinsic[:3, :3], extrinsic[:3, 3] = R, R @ np.asarray(translation, float)     # convert(): camera_center = R t
    reorient = np.eye(4)
    reorient[:3, :3] = REORIENT[orientation]
    pose = extrinsic @ reorient                                                     # reorient.compose(extrinsic)
    src = pose[:3, :3] @ np.zeros(3) + pose[:3, 3]
    tgt = target @ pose[:3, :3].T + pose[:3, 3]
    return src, tgt.reshape(height, width, 3)


CASES = [("AP", True, 32, 32), ("AP", True, 33, 40), ("PA", False, 20, 17), (None, True, 15, 24)]


@pytest.mark.parametrize("orientation, reverse, height, width", CASES)
def test_from_diffdrr_casts_diffdrr_rays(orientation, reverse, height, width):
    rng = np.random.default_rng(height * width)
    center = np.array([3.0, -40.0, 700.0])
    for _ in range(3):
        rot = rng.uniform(-0.6, 0.6, 3)
        tr = rng.uniform(-50, 50, 3) + np.array([0.0, 800.0, 0.0])
        geo = dict(sdd=1020.0, height=height, width=width, delx=2.5, dely=3.0, x0=rng.uniform(-9, 9),
                   y0=rng.uniform(-9, 9))
        src, tgt = diffdrr_rays(rot, tr, orientation=orientation, reverse_x_axis=reverse, **geo)
        cam = from_diffdrr(rot, tr, orientation=orientation, reverse_x_axis=reverse, center=center, **geo)
        o, d = cam.rays()
        np.testing.assert_allclose(o, np.broadcast_to(src + center, o.shape), atol=1e-9)
        want = tgt - src
        want /= np.linalg.norm(want, axis=-1, keepdims=True)
        np.testing.assert_allclose(d, want, atol=1e-12)
        # the detector pixel itself, not only its direction: sdd along the principal axis
        np.testing.assert_allclose(o + d * (cam.sdd / (d @ (cam.matrix @ [0, 0, 1.0])))[..., None], tgt + center,
                                   atol=1e-9)


def test_mirror_pairs_are_refused_with_the_fix():
    for orientation, reverse in (("AP", False), ("PA", True)):
        with pytest.raises(ValueError, match=r"mirror image.*flip the image's columns"):
            from_diffdrr((0, 0, 0), (0, 800, 0), sdd=1000.0, height=8, delx=1.0, orientation=orientation,
                         reverse_x_axis=reverse)
    with pytest.raises(ValueError, match="orientation must be"):
        from_diffdrr((0, 0, 0), (0, 800, 0), sdd=1000.0, height=8, delx=1.0, orientation="LR")


def test_matrix_to_zxy_round_trip_and_gimbal_lock():
    rng = np.random.default_rng(7)
    for _ in range(20):
        a = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi])
        np.testing.assert_allclose(matrix_to_zxy(euler_matrix(a)), a, atol=1e-12)
    for rx in (np.pi / 2, -np.pi / 2):  # DiffDRR's identity AP pose is here: warpvol rx = -90°
        R = euler_matrix((0.7, rx, -0.2))
        np.testing.assert_allclose(euler_matrix(matrix_to_zxy(R)), R, atol=1e-12)
