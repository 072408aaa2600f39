"""Float64 NumPy DRRs: the same discrete line integral as the kernels, from independent code.

The tests hold :class:`~warpvol.drr.DRR` to it (forward), and take float64 central differences
of it for the gradients. It shares no code with the kernels: rays come from
:meth:`DetectorCamera.rays`, positions and trilinear interpolation are written here again.
"""

from __future__ import annotations

import numpy as np


def trilinear64(mu: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of ``mu`` (nz, ny, nx) at index points ``p`` (..., 3) = (x, y, z),
    clamped to the grid, float64."""
    n = np.array(mu.shape[::-1])  # (nx, ny, nz)
    q = np.clip(p, 0.0, n - 1.0)
    i = np.minimum(np.floor(q).astype(np.int64), np.maximum(n - 2, 0))
    f = q - i
    j = np.minimum(i + 1, n - 1)
    out = np.zeros(p.shape[:-1])
    for cz in (0, 1):
        wz = f[..., 2] if cz else 1.0 - f[..., 2]
        iz = j[..., 2] if cz else i[..., 2]
        for cy in (0, 1):
            wy = f[..., 1] if cy else 1.0 - f[..., 1]
            iy = j[..., 1] if cy else i[..., 1]
            for cx in (0, 1):
                wx = f[..., 0] if cx else 1.0 - f[..., 0]
                ix = j[..., 0] if cx else i[..., 0]
                out += wx * wy * wz * mu[iz, iy, ix]
    return out


def drr_reference(mu, camera, step: float, world_to_index: np.ndarray, origin, output: str = "line_integral",
                  clip_planes=(), crop_box=None):
    """(height, width) float64 DRR of ``mu`` (1/mm, (nz, ny, nx)) for a :class:`DetectorCamera`.

    ``world_to_index``: the volume's 4x4 (or its 3x3 linear part); ``origin``: world mm of voxel
    (0, 0, 0). Samples at ``k * step`` mm from each ray's start, k integer, up to its detector
    pixel and inside the box of voxel centres (and inside ``clip_planes`` / ``crop_box``, the
    float64 reference's world-space cut, :func:`warpvol.reference_rays.clip_to_scene`); the line
    integral is ``step`` times their sum.
    """
    mu = np.asarray(mu, dtype=np.float64)
    w2i = np.asarray(world_to_index, dtype=np.float64)[:3, :3]
    o, d = camera.rays()
    oi = (o - np.asarray(origin, dtype=np.float64)) @ w2i.T
    di = d @ w2i.T
    hi = np.array(mu.shape[::-1], dtype=np.float64) - 1.0
    t0 = np.zeros(o.shape[:-1])
    t1 = camera.ray_lengths().copy()  # each ray ends at its detector pixel
    for a in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (0.0 - oi[..., a]) / di[..., a]
            tb = (hi[a] - oi[..., a]) / di[..., a]
        lo_, hi_ = np.minimum(ta, tb), np.maximum(ta, tb)
        par = di[..., a] == 0
        inside = (oi[..., a] >= 0) & (oi[..., a] <= hi[a])
        lo_ = np.where(par, np.where(inside, -np.inf, np.inf), lo_)
        hi_ = np.where(par, np.where(inside, np.inf, -np.inf), hi_)
        t0, t1 = np.maximum(t0, lo_), np.minimum(t1, hi_)
    if clip_planes or crop_box is not None:
        from ..reference_rays import clip_to_scene  # noqa: PLC0415

        t0, t1, _ = clip_to_scene(o, d, t0, t1, clip_planes, crop_box)
    hit = t0 <= t1
    k0 = np.where(hit, np.ceil(np.where(hit, t0, 0) / step), 0)
    k1 = np.where(hit, np.floor(np.where(hit, t1, 0) / step), -1)
    n = np.maximum(k1 - k0 + 1, 0).astype(np.int64)
    acc = np.zeros(o.shape[:-1])
    for i in range(int(n.max(initial=0))):
        live = i < n
        tau = (k0 + i) * step
        p = oi + di * tau[..., None]
        acc += np.where(live, trilinear64(mu, np.where(live[..., None], p, 0.0)), 0.0)
    line = acc * step
    return np.exp(-line) if output == "transmission" else line
