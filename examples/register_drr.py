"""2D/3D registration: recover a CT's pose from two DRRs (AP and lateral) by gradient descent.

    python examples/register_drr.py [CT] --size 64 64 --device cuda:0

The target is a biplanar pair of DRRs of the CT at the true pose; the search starts 10 mm and
10° away (a rigid offset of the patient about the isocentre) and follows the exact pose gradient
of warpvol's adjoint DRR kernels (Adam, coarse-to-fine: half the detector first). It prints the
translation and rotation error per iteration and writes target / start / result / differences.
"""

import argparse
import time

import numpy as np

import warpvol as wv
from warpvol.drr import euler_derivatives, euler_matrix


def geodesic_deg(R):
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


class Biplanar:
    """Two cameras (AP and lateral) through the isocentre; the patient moves by (R_off, delta) about it."""

    def __init__(self, volume, size, device, sod=600.0, sdd=1000.0):
        w, h = size
        self.iso = np.asarray(volume.center, dtype=np.float64)
        fov = 1.1 * float(np.max(volume.index_to_world[:3, :3] @ (np.asarray(volume.dims) - 1.0)))
        self.fov = fov
        delx = fov * sdd / sod / w  # the volume's largest extent across the detector
        kw = dict(sod=sod, sdd=sdd, height=h, width=w, delx=delx)
        # AP: camera z along world +y (LPS: anterior to posterior), image down along -z (feet).
        self.cams = [wv.DetectorCamera.facing(self.iso, rotation=(0.0, -np.pi / 2, 0.0), **kw),
                     wv.DetectorCamera.facing(self.iso, rotation=(np.pi / 2, -np.pi / 2, 0.0), **kw)]
        self.R0 = np.stack([c.matrix for c in self.cams])
        self.t0 = np.stack([np.asarray(c.translation) for c in self.cams])

    def poses(self, p):
        """Per-camera (R, t) with the patient offset p = (rz, rx, ry rad, dx, dy, dz mm) applied:
        world point y goes to R_off (y - iso) + iso + delta, so cameras move by the inverse."""
        Ro = euler_matrix(p[:3])
        R = np.einsum("ab,nbc->nac", Ro.T, self.R0)
        t = (self.t0 - self.iso - p[3:]) @ Ro + self.iso
        return R, t

    def chain(self, p, gR, gt):
        """dL/dp from dL/dR and dL/dt of each camera (the transpose of :meth:`poses`)."""
        Ro = euler_matrix(p[:3])
        dRo = euler_derivatives(p[:3])
        # R = Ro^T R0  -> dL/dRo^T = sum gR R0^T ; t = Ro^T (t0 - iso - d) + iso
        gRoT = np.einsum("nab,ncb->ac", gR, self.R0) + np.einsum("na,nb->ab", gt, self.t0 - self.iso - p[3:])
        grot = np.einsum("jab,ba->j", dRo, gRoT)
        gd = -(gt.sum(axis=0) @ Ro.T)
        return np.concatenate([grot, gd])


def errors(p, p_true):
    dR = euler_matrix(p[:3]) @ euler_matrix(p_true[:3]).T
    return float(np.linalg.norm(p[3:] - p_true[3:])), geodesic_deg(dR)


def register(drr, rig, target, p_start, p_true, iterations, lr_rot=0.01, lr_mm=1.0, log=print):
    p = p_start.copy()
    m, v = np.zeros(6), np.zeros(6)
    b1, b2 = 0.9, 0.99
    lr = np.array([lr_rot] * 3 + [lr_mm] * 3)
    history = []
    for it in range(1, iterations + 1):
        R, t = rig.poses(p)
        img = drr.render_device(rig.cams, R=R, t=t).numpy()
        diff = img - target
        loss = 0.5 * float(np.mean(diff**2))
        g = drr.backward(rig.cams, diff / diff.size, wrt="pose", R=R, t=t)
        grad = rig.chain(p, g["R"], g["t"])
        m = b1 * m + (1 - b1) * grad
        v = b2 * v + (1 - b2) * grad**2
        decay = 0.5 * (1 + np.cos(np.pi * min(it / iterations, 1.0))) * 0.95 + 0.05
        p = p - decay * lr * (m / (1 - b1**it)) / (np.sqrt(v / (1 - b2**it)) + 1e-12)
        e_mm, e_deg = errors(p, p_true)
        history.append((it, loss, e_mm, e_deg))
        log(f"iter {it:3d}  loss {loss:.3e}  translation error {e_mm:6.3f} mm  rotation error {e_deg:6.3f} deg")
    return p, history


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input", nargs="?", default=None, help="a CT (HU); the bundled sample when omitted")
    ap.add_argument("--size", type=int, nargs=2, default=(48, 48), metavar=("W", "H"), help="detector pixels")
    ap.add_argument("--iterations", type=int, default=120)
    ap.add_argument("--device", default=None)
    ap.add_argument("--output", default="register_drr.png")
    ap.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = ap.parse_args(argv)

    volume = wv.load(args.input or wv.sample_path())
    # One sample per smallest voxel edge: enough for registration, half the default work.
    drr = wv.DRR(volume, units="hu", device=args.device, step=float(min(volume.spacing)))
    p_true = np.zeros(6)
    # 10 degrees about a tilted axis, 10 mm along a tilted direction.
    axis = np.array([0.48, 0.6, 0.64]) / np.linalg.norm([0.48, 0.6, 0.64])
    angles = np.radians(10.0) * axis  # small-angle ZXY parameters: made exactly 10 degrees below
    s = 10.0 / geodesic_deg(euler_matrix(angles))
    p_start = np.concatenate([angles * s, 10.0 * np.array([0.6, -0.64, 0.48])])
    e0 = errors(p_start, p_true)
    print(f"start: translation error {e0[0]:.2f} mm, rotation error {e0[1]:.2f} deg")

    w, h = args.size
    t0 = time.perf_counter()
    p = p_start
    n_coarse = args.iterations // 3
    for (sw, sh), iters in (((max(w // 2, 8), max(h // 2, 8)), n_coarse), ((w, h), args.iterations - n_coarse)):
        rig = Biplanar(volume, (sw, sh), drr.device)
        target = drr.render(rig.cams, R=rig.R0, t=rig.t0)
        print(f"-- detector {sw}x{sh}, {iters} iterations")
        p, history = register(drr, rig, target, p, p_true, iters)
    dt = time.perf_counter() - t0
    e_mm, e_deg = errors(p, p_true)
    print(f"final: translation error {e_mm:.3f} mm, rotation error {e_deg:.3f} deg "
          f"({args.iterations} iterations in {dt:.1f} s on {drr.device})")

    rig = Biplanar(volume, (w, h), drr.device)
    target = drr.render(rig.cams, R=rig.R0, t=rig.t0)
    start = drr.render(rig.cams, R=rig.poses(p_start)[0], t=rig.poses(p_start)[1])
    final = drr.render(rig.cams, R=rig.poses(p)[0], t=rig.poses(p)[1])
    top = target.max()
    rows = []
    for k in range(2):  # AP, lateral: target | start | result | |start - target| | |result - target|
        rows.append(np.concatenate([target[k] / top, start[k] / top, final[k] / top,
                                    np.abs(start[k] - target[k]) / top, np.abs(final[k] - target[k]) / top], axis=1))
    sheet = np.clip(np.concatenate(rows, axis=0), 0.0, 1.0)
    rgba = np.concatenate([np.repeat(sheet[..., None], 3, axis=-1), np.ones(sheet.shape + (1,))], axis=-1)
    path = wv.save_png(args.output, rgba.astype(np.float32))
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(rgba.astype(np.float32))
    return e_mm, e_deg


if __name__ == "__main__":
    main()
