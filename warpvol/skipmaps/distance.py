"""Chebyshev, per-octant (anisotropic) and Euclidean distance maps over block occupancy (Warp kernels).

See :mod:`warpvol.skipmaps` for what each map means and how it is computed.
"""

from __future__ import annotations

import warp as wp

from .occupancy import DISTANCE_CAP, check_device_array

# -- kernels: distance maps -----------------------------------------------------------------
# The distance kernels work on (m, bz, by, bx) stacks: m = 1 with symmetric = 1 for the
# two-sided Chebyshev map, m = 8 with symmetric = 0 for the per-octant maps.
@wp.func
def _search_neg(o: int, bit: int, symmetric: int) -> bool:
    return symmetric != 0 or ((o >> bit) & 1) == 1


@wp.func
def _search_pos(o: int, bit: int, symmetric: int) -> bool:
    return symmetric != 0 or ((o >> bit) & 1) == 0


@wp.func
def _step_distance(occupied: bool, d: int) -> int:
    if occupied:
        return 0
    return wp.min(d + 1, DISTANCE_CAP)


@wp.kernel
def _row_pass_x(occ: wp.array3d(dtype=wp.uint8), symmetric: int, f: wp.array4d(dtype=wp.int32)):
    o, z, y = wp.tid()
    nx = occ.shape[2]
    neg = _search_neg(o, 0, symmetric)
    pos = _search_pos(o, 0, symmetric)
    # Forward sweep: nearest occupied block at or before x, the negative side (DISTANCE_CAP = none yet).
    d = int(DISTANCE_CAP)
    for x in range(nx):
        d = _step_distance(occ[z, y, x] != wp.uint8(0), d)
        if neg:
            f[o, z, y, x] = d
        else:
            f[o, z, y, x] = DISTANCE_CAP
    if pos:
        d = int(DISTANCE_CAP)
        for i in range(nx):
            x = nx - 1 - i
            d = _step_distance(occ[z, y, x] != wp.uint8(0), d)
            f[o, z, y, x] = wp.min(f[o, z, y, x], d)


@wp.func
def _line_min_max(
    src: wp.array4d(dtype=wp.int32),
    o: int,
    z: int,
    y: int,
    x: int,
    step: wp.vec3i,
    i: int,
    n: int,
    neg_side: bool,
    pos_side: bool,
) -> int:
    """min over d of max(|d|, src at offset d * step), i = index along step's axis of length n.

    Searches d >= 0 if pos_side and d <= 0 if neg_side; stops once |d| >= best.
    """
    best = src[o, z, y, x]
    d = int(1)
    while d < best:
        fwd_ok = pos_side and i + d < n
        back_ok = neg_side and i - d >= 0
        if not fwd_ok and not back_ok:
            break
        if fwd_ok:
            best = wp.min(best, wp.max(d, src[o, z + d * step[0], y + d * step[1], x + d * step[2]]))
        if back_ok:
            best = wp.min(best, wp.max(d, src[o, z - d * step[0], y - d * step[1], x - d * step[2]]))
        d += 1
    return best


@wp.kernel
def _line_pass_y(src: wp.array4d(dtype=wp.int32), symmetric: int, dst: wp.array4d(dtype=wp.int32)):
    o, z, y, x = wp.tid()
    dst[o, z, y, x] = _line_min_max(
        src, o, z, y, x, wp.vec3i(0, 1, 0), y, src.shape[2], _search_neg(o, 1, symmetric), _search_pos(o, 1, symmetric)
    )


@wp.kernel
def _line_pass_z(src: wp.array4d(dtype=wp.int32), symmetric: int, dst: wp.array4d(dtype=wp.uint8)):
    o, z, y, x = wp.tid()
    best = _line_min_max(
        src, o, z, y, x, wp.vec3i(1, 0, 0), z, src.shape[1], _search_neg(o, 2, symmetric), _search_pos(o, 2, symmetric)
    )
    dst[o, z, y, x] = wp.uint8(best)


# -- kernels: Euclidean distance map --------------------------------------------------------
# Exact and separable (Saito & Toriwaki): squared 1-D distances along x, then
# g(y) = min_y' f(y') + (y - y')^2 along y and likewise along z. Each search walks outwards from
# the block and stops once the offset alone costs more than the best so far.
#: "No occupied block on this line", squared it still leaves room for three axes in int32.
_EDT_FAR = wp.constant(1 << 14)


@wp.kernel
def _edt_pass_x(occ: wp.array3d(dtype=wp.uint8), f: wp.array3d(dtype=wp.int32)):
    z, y = wp.tid()
    nx = occ.shape[2]
    d = int(_EDT_FAR)
    for x in range(nx):
        if occ[z, y, x] != wp.uint8(0):
            d = 0
        else:
            d = wp.min(d + 1, _EDT_FAR)
        f[z, y, x] = d
    d = int(_EDT_FAR)
    for i in range(nx):
        x = nx - 1 - i
        if occ[z, y, x] != wp.uint8(0):
            d = 0
        else:
            d = wp.min(d + 1, _EDT_FAR)
        e = wp.min(f[z, y, x], d)
        f[z, y, x] = e * e


@wp.func
def _edt_line(src: wp.array3d(dtype=wp.int32), z: int, y: int, x: int, step: wp.vec3i, i: int, n: int) -> int:
    """min over d of src(at offset d * step) + d^2, for offsets inside 0..n-1 along the line."""
    best = src[z, y, x]
    d = int(1)
    while d * d < best and (i + d < n or i - d >= 0):
        if i + d < n:
            best = wp.min(best, src[z + d * step[0], y + d * step[1], x + d * step[2]] + d * d)
        if i - d >= 0:
            best = wp.min(best, src[z - d * step[0], y - d * step[1], x - d * step[2]] + d * d)
        d += 1
    return best


@wp.kernel
def _edt_pass_y(src: wp.array3d(dtype=wp.int32), dst: wp.array3d(dtype=wp.int32)):
    z, y, x = wp.tid()
    dst[z, y, x] = _edt_line(src, z, y, x, wp.vec3i(0, 1, 0), y, src.shape[1])


@wp.kernel
def _edt_pass_z(src: wp.array3d(dtype=wp.int32), dst: wp.array3d(dtype=wp.uint8)):
    z, y, x = wp.tid()
    g = _edt_line(src, z, y, x, wp.vec3i(1, 0, 0), z, src.shape[0])
    # floor(sqrt(g)) exactly: float32 sqrt of an integer square is exact; nudge the rest.
    r = int(wp.floor(wp.sqrt(float(g))))
    if (r + 1) * (r + 1) <= g:
        r = r + 1
    if r * r > g:
        r = r - 1
    dst[z, y, x] = wp.uint8(wp.min(r, DISTANCE_CAP))


def _distance_stack(occ: wp.array, m: int, symmetric: int, out: wp.array) -> None:
    """Run the three separable passes into ``out`` (uint8, (m, bz, by, bx))."""
    shape = (m, *occ.shape)
    f = wp.empty(shape, dtype=wp.int32, device=occ.device)
    g = wp.empty(shape, dtype=wp.int32, device=occ.device)
    wp.launch(_row_pass_x, dim=shape[:3], inputs=[occ, symmetric, f], device=occ.device)
    wp.launch(_line_pass_y, dim=shape, inputs=[f, symmetric, g], device=occ.device)
    wp.launch(_line_pass_z, dim=shape, inputs=[g, symmetric, out], device=occ.device)


def chebyshev_distance_device(occ: wp.array) -> wp.array:
    """Chebyshev (L∞) distance in blocks to the nearest occupied block.

    Args:
        occ: uint8 wp.array3d (bz, by, bx), nonzero = occupied.

    Returns:
        uint8 wp.array3d (bz, by, bx) on occ's device: 0 in occupied blocks, else the
        chessboard distance in blocks to the nearest occupied one, saturated at 255 (255 also
        when nothing is occupied).
    """
    check_device_array("occ", occ, wp.uint8, 3)
    out = wp.empty(occ.shape, dtype=wp.uint8, device=occ.device)
    _distance_stack(occ, 1, 1, out.reshape((1, *occ.shape)))
    return out


def anisotropic_distance_device(occ: wp.array) -> wp.array:
    """Per-octant one-sided Chebyshev distances.

    Args:
        occ: uint8 wp.array3d (bz, by, bx), nonzero = occupied.

    Returns:
        uint8 wp.array4d (8, bz, by, bx) on occ's device. Octant index ``o``: bit 0 set = ray
        direction x < 0, bit 1 = y < 0, bit 2 = z < 0 (``o = 0`` is +x, +y, +z). Map ``o`` at
        block ``b`` is the L∞ distance in blocks to the nearest occupied block ``c`` with
        ``s_a * (c_a - b_a) >= 0`` on every axis (``s_a = -1`` where the octant's bit is set,
        else +1); 0 where b is occupied, 255 when saturated or none. So every block
        ``b + s ⊙ d`` with ``0 <= d_a < D`` is empty.
    """
    check_device_array("occ", occ, wp.uint8, 3)
    out = wp.empty((8, *occ.shape), dtype=wp.uint8, device=occ.device)
    _distance_stack(occ, 8, 0, out)
    return out


def euclidean_distance_device(occ: wp.array) -> wp.array:
    """Euclidean distance in blocks to the nearest occupied block, rounded down.

    Args:
        occ: uint8 wp.array3d (bz, by, bx), nonzero = occupied.

    Returns:
        uint8 wp.array3d (bz, by, bx) on occ's device: 0 in occupied blocks, else
        ``floor(|b - c|)`` for the nearest occupied block ``c`` (block indices, L2), saturated
        at 255 (255 also when nothing is occupied). Rounding down keeps every jump it allows safe.
    """
    check_device_array("occ", occ, wp.uint8, 3)
    f = wp.empty(occ.shape, dtype=wp.int32, device=occ.device)
    g = wp.empty(occ.shape, dtype=wp.int32, device=occ.device)
    out = wp.empty(occ.shape, dtype=wp.uint8, device=occ.device)
    wp.launch(_edt_pass_x, dim=occ.shape[:2], inputs=[occ, f], device=occ.device)
    wp.launch(_edt_pass_y, dim=occ.shape, inputs=[f, g], device=occ.device)
    wp.launch(_edt_pass_z, dim=occ.shape, inputs=[g, out], device=occ.device)
    return out
