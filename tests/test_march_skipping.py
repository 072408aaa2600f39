"""The march's skip arithmetic against float64 NumPy: the block of a sample, the length of a jump,
the occupied-box range of a ray (warpvol/march/skipping.py). Each fast function must never let a
sample in an occupied block go unsampled, on random and on adversarial (face-exact) input."""

import numpy as np
import pytest
import warp as wp

from warpvol.march.skipping import block_of, jump_steps, occupied_range, reciprocal_step
from warpvol.skipmaps.occupancy import occupied_box, occupied_box_reference


@wp.kernel(enable_backward=False)
def _blocks(p: wp.array(dtype=wp.vec3), bsize: int, inv: float, nb: wp.vec3i, fast: wp.array(dtype=wp.vec3i)):
    i = wp.tid()
    fast[i] = block_of(p[i], bsize, inv, nb)


@wp.kernel(enable_backward=False)
def _jumps(p: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), blk: wp.array(dtype=wp.vec3i), dist: int,
           bsize: int, out: wp.array(dtype=int)):
    i = wp.tid()
    out[i] = jump_steps(p[i], reciprocal_step(d[i]), blk[i], dist, bsize)


@wp.kernel(enable_backward=False)
def _ranges(p0: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), n: int, box: wp.array(dtype=wp.int32),
            bsize: int, nb: wp.vec3i, out: wp.array(dtype=wp.vec2i)):
    i = wp.tid()
    out[i] = occupied_range(p0[i], d[i], reciprocal_step(d[i]), n, box, bsize, nb)


@pytest.mark.parametrize("B", [2, 3, 4, 5, 6, 7, 8, 16])
def test_block_of_is_floor_of_the_division_everywhere(device, B):
    rng = np.random.default_rng(B)
    nb = (9, 7, 5)
    faces = np.arange(0, 10 * B + 1, B, dtype=np.float32)
    p = rng.uniform(-1, 10 * B + 1, (4000, 3)).astype(np.float32)
    p[:1000] = rng.choice(faces, (1000, 3))  # exactly on faces
    p[1000:2000] = np.nextafter(p[:1000], np.float32(-np.inf))  # just below them
    p[2000:3000] = np.nextafter(p[:1000], np.float32(np.inf))  # just above them
    inv = float(np.float32(1) / np.float32(B))
    pa = wp.array(p, dtype=wp.vec3, device=device)
    fast = wp.empty(len(p), dtype=wp.vec3i, device=device)
    wp.launch(_blocks, dim=len(p), inputs=[pa, B, inv, wp.vec3i(*nb), fast], device=device)
    exact = np.clip(np.floor(p.astype(np.float64) / B), 0, np.array(nb) - 1).astype(int)
    np.testing.assert_array_equal(fast.numpy(), exact)


@pytest.mark.parametrize("dist", [1, 2, 5])
def test_a_jump_never_passes_a_sample_outside_the_empty_cube(device, dist):
    rng = np.random.default_rng(dist)
    B, m = 4, 3000
    blk = rng.integers(5, 20, (m, 3))
    p = (blk + rng.uniform(0, 1, (m, 3))) * B
    p[: m // 3, 0] = blk[: m // 3, 0] * B  # on a face
    d = rng.normal(size=(m, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d *= rng.uniform(0.05, 3.0, (m, 1))
    d[: m // 4, 1] = 0.0  # parallel to an axis
    d[m // 4: m // 2, 2] = 1e-35  # nearly so
    p32, d32 = p.astype(np.float32), d.astype(np.float32)
    out = wp.empty(m, dtype=int, device=device)
    wp.launch(_jumps, dim=m, inputs=[wp.array(p32, dtype=wp.vec3, device=device),
                                     wp.array(d32, dtype=wp.vec3, device=device),
                                     wp.array(blk.astype(np.int32), dtype=wp.vec3i, device=device), dist, B, out],
              device=device)
    k = out.numpy()
    assert np.all(k >= 1)
    # Every sample the jump passes over (1 .. k-1 steps on), placed as the kernel places them
    # (float32), lies inside the cube of blocks blk ± (dist - 1).
    for j in range(m):
        steps = np.arange(1, min(k[j], 400), dtype=np.float32)
        q = p32[j] + d32[j] * steps[:, None]
        b = np.floor(q.astype(np.float64) / B)
        assert np.all(np.abs(b - blk[j]) <= dist - 1), (j, k[j])


def test_the_occupied_range_holds_every_occupied_sample(device):
    rng = np.random.default_rng(7)
    B, nb = 4, (6, 8, 10)  # (bz, by, bx)
    occ = np.zeros(nb, bool)
    occ[2:4, 3:6, 4:8] = rng.random((2, 3, 4)) < 0.5
    occ[2, 3, 4] = occ[3, 5, 7] = True
    box = occupied_box(wp.array(occ.astype(np.uint8), dtype=wp.uint8, device=device))
    np.testing.assert_array_equal(box.numpy(), occupied_box_reference(occ))
    m, n = 2000, 160
    p0 = rng.uniform(-5, 45, (m, 3)).astype(np.float32)
    d = rng.normal(size=(m, 3)).astype(np.float32) * 0.5
    aim = rng.uniform((16, 12, 8), (32, 24, 16), (m // 2, 3))  # half aim into the occupied region (x, y, z)
    d[: m // 2] = ((aim - p0[: m // 2]) / rng.uniform(40, 140, (m // 2, 1))).astype(np.float32)
    d[:200, 0] = 0.0
    out = wp.empty(m, dtype=wp.vec2i, device=device)
    wp.launch(_ranges, dim=m, inputs=[wp.array(p0, dtype=wp.vec3, device=device), wp.array(d, dtype=wp.vec3, device=device),
                                      n, box, B, wp.vec3i(nb[2], nb[1], nb[0]), out], device=device)
    rng_ = out.numpy()
    hits = 0
    for j in range(m):
        q = p0[j] + d[j] * np.arange(n, dtype=np.float32)[:, None]
        b = np.clip(np.floor(q.astype(np.float64) / B).astype(int), 0, np.array(nb[::-1]) - 1)
        inside = occ[b[:, 2], b[:, 1], b[:, 0]]
        idx = np.nonzero(inside)[0]
        if idx.size:
            hits += 1
            assert rng_[j, 0] <= idx[0] and idx[-1] < rng_[j, 1], (j, rng_[j], idx[[0, -1]])
        assert 0 <= rng_[j, 0] and rng_[j, 1] <= n
    assert hits > 500


def test_nothing_occupied_is_an_empty_box(device):
    occ = np.zeros((3, 4, 5), np.uint8)
    box = occupied_box(wp.array(occ, dtype=wp.uint8, device=device)).numpy()
    assert box[3] < box[0]
    np.testing.assert_array_equal(box, occupied_box_reference(occ))
