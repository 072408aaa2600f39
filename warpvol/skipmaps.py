"""Empty-space skipping maps for ray casting (after Deakin & Knackstedt).

The volume (arrays are (z, y, x)) is split into blocks of ``B³`` voxels, ``nb = ceil(n / B)``
blocks per axis. A sample at continuous voxel index ``p`` (voxel centres at 0 … n-1) lies in
block ``floor(p / B)``; trilinear interpolation there reads voxels ``floor(p)`` and
``floor(p) + 1``, so block ``b`` summarises voxels ``b*B - 1 … (b+1)*B`` (a one-voxel apron on
both sides, clipped to the volume).

Maps, all on the device, block-indexed (bz, by, bx):

* **min/max** (:func:`block_minmax`, float32): the value range of each block and its apron,
  NaN voxels ignored; an all-NaN block has min = +inf > max = -inf (empty).
* **occupancy** (:func:`occupancy_from_minmax`, uint8, 1 = occupied; "block ESS"): whether a
  sample in the block can change the render for the current transfer function and blending.
  It only depends on min/max, so a transfer-function change never re-reads the volume.
* **Chebyshev distance** (:func:`chebyshev_distance_device`, uint8; "CDESS"): the chessboard
  (L∞) distance in blocks to the nearest occupied block, 0 in occupied blocks, saturated at
  255. A ray in a block with distance ``D`` may jump to where it leaves the cube of blocks
  ``b - (D-1) … b + (D-1)``.
* **anisotropic distances** (:func:`anisotropic_distance_device`, uint8, (8, bz, by, bx)): one
  map per ray-direction octant, counting only occupied blocks ahead of the ray. Octant index
  ``o``: bit 0 set = ray direction x < 0, bit 1 = y < 0, bit 2 = z < 0 (``o = 0`` is +x, +y,
  +z). With ``s_a = -1`` where the bit is set and +1 otherwise, map ``o`` at block ``b`` is the
  L∞ distance to the nearest occupied ``c`` with ``s_a * (c_a - b_a) >= 0`` on every axis, so
  all blocks ``b + s ⊙ d`` with ``0 <= d_a < D`` are empty and the ray can jump to where it
  leaves that one-sided cube.

Distances are computed exactly and separably: a 1-D sweep along x, then
``g(y) = min_dy max(|dy|, f(y + dy))`` along y and likewise along z (exact because
``L∞ = min_c max_a |c_a - b_a|``). Saturating at 255 commutes with min and max, so the
intermediate maps saturate too and every search is bounded by 255 steps.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warpvol.march.registry import BLEND_MODES
from warpvol.march.skip import BlockMaps, OctantMaps
from warpvol.transfer import LUT_SIZE, TransferFunction, _check_float32_domain
from warpvol.volume import Volume

#: Occupancy modes (the ``mode`` argument of :func:`occupancy_from_minmax`).
#: OPACITY: occupied iff some LUT entry the block's values can touch has alpha > 0
#: ("composite" and "additive" blending).
OPACITY = wp.constant(0)
#: MAXIMUM: occupied iff max >= window low (``tf.domain[0]``); "maximum" (MIP).
MAXIMUM = wp.constant(1)
#: MINIMUM: occupied iff min <= window high (``tf.domain[1]``); "minimum".
MINIMUM = wp.constant(2)
#: WINDOW: occupied iff the block range meets [lo, hi]; "average" (averages samples in the window).
WINDOW = wp.constant(3)
#: ISO: occupied iff min <= iso <= max for some isovalue (up to 4); "isosurface".
ISO = wp.constant(4)

#: Occupancy rule name (a blend mode's ``occupancy``, see :mod:`warpvol.march.registry`) → mode.
OCCUPANCY_RULES = {"opacity": OPACITY, "maximum": MAXIMUM, "minimum": MINIMUM, "window": WINDOW, "iso": ISO}

#: Blending name → occupancy mode, from the blend-mode registry.
BLENDING_MODES = {name: OCCUPANCY_RULES[mode.occupancy] for name, mode in BLEND_MODES.items()}

#: Block sizes accepted (voxels per block edge).
MIN_BLOCK_SIZE, MAX_BLOCK_SIZE = 2, 16

#: Saturation value of the distance maps (blocks).
DISTANCE_CAP = wp.constant(255)

#: Maximum number of isovalues for ISO mode.
MAX_ISOVALUES = 4

_INT32_MAX = 2**31 - 1


# -- kernels: block min/max -----------------------------------------------------------------
@wp.func
def _apron_lo(b: int, B: int) -> int:
    return wp.max(b * B - 1, 0)


@wp.func
def _apron_hi(b: int, B: int, n: int) -> int:
    return wp.min((b + 1) * B, n - 1)


@wp.kernel
def _block_minmax_kernel(
    values: wp.array3d(dtype=wp.float32),
    B: int,
    bmin: wp.array3d(dtype=wp.float32),
    bmax: wp.array3d(dtype=wp.float32),
):
    bz, by, bx = wp.tid()
    mn = wp.float32(wp.inf)
    mx = wp.float32(-wp.inf)
    for z in range(_apron_lo(bz, B), _apron_hi(bz, B, values.shape[0]) + 1):
        for y in range(_apron_lo(by, B), _apron_hi(by, B, values.shape[1]) + 1):
            for x in range(_apron_lo(bx, B), _apron_hi(bx, B, values.shape[2]) + 1):
                v = values[z, y, x]
                if not wp.isnan(v):
                    if v < mn:
                        mn = v
                    if v > mx:
                        mx = v
    bmin[bz, by, bx] = mn
    bmax[bz, by, bx] = mx


# -- kernels: occupancy ---------------------------------------------------------------------
@wp.func
def _widen(v: float, sign: float) -> float:
    # Normalised-integer texture filtering can land slightly outside the voxel range.
    if wp.isinf(v):
        return v
    return v + sign * 1.0e-6 * wp.max(1.0, wp.abs(v))


@wp.func
def _lut_x(v: float, lo: float, scale: float, n: int) -> float:
    # As the renderer's lookup (march.lut_rgba), including its overflow guard near ±3e38.
    d = v - lo
    u = d * scale
    if wp.isinf(d) and not wp.isinf(v):
        u = v * scale - lo * scale
    return wp.clamp(u, 0.0, float(n - 1))


@wp.func
def _opacity_hit(mn: float, mx: float, lo: float, scale: float, prefix: wp.array(dtype=wp.int32)) -> bool:
    # One LUT entry of margin each side covers rounding in the renderer's index computation.
    n = prefix.shape[0] - 1
    i_lo = wp.clamp(int(wp.floor(_lut_x(mn, lo, scale, n))) - 1, 0, n - 1)
    i_hi = wp.clamp(int(wp.ceil(_lut_x(mx, lo, scale, n))) + 1, 0, n - 1)
    return prefix[i_hi + 1] - prefix[i_lo] > 0


@wp.func
def _iso_hit(mn: float, mx: float, isos: wp.vec4, n_iso: int) -> bool:
    hit = bool(False)
    for i in range(n_iso):
        if isos[i] >= mn and isos[i] <= mx:
            hit = True
    return hit


@wp.kernel
def _occupancy_kernel(
    bmin: wp.array3d(dtype=wp.float32),
    bmax: wp.array3d(dtype=wp.float32),
    mode: int,
    lo: float,
    hi: float,
    scale: float,
    prefix: wp.array(dtype=wp.int32),
    isos: wp.vec4,
    n_iso: int,
    occ: wp.array3d(dtype=wp.uint8),
):
    z, y, x = wp.tid()
    mn = bmin[z, y, x]
    mx = bmax[z, y, x]
    hit = bool(False)
    if mn <= mx:
        if mode == OPACITY:
            hit = _opacity_hit(mn, mx, lo, scale, prefix)
        else:
            a = _widen(mn, -1.0)
            b = _widen(mx, 1.0)
            if mode == MAXIMUM:
                hit = b >= lo
            elif mode == MINIMUM:
                hit = a <= hi
            elif mode == WINDOW:
                hit = b >= lo and a <= hi
            else:
                hit = _iso_hit(a, b, isos, n_iso)
    if hit:
        occ[z, y, x] = wp.uint8(1)
    else:
        occ[z, y, x] = wp.uint8(0)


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


# -- host-side validation -------------------------------------------------------------------
def _check_block_size(block_size) -> int:
    if (
        isinstance(block_size, (bool, np.bool_))
        or not isinstance(block_size, (int, np.integer))
        or not MIN_BLOCK_SIZE <= block_size <= MAX_BLOCK_SIZE
    ):
        raise ValueError(f"block_size must be an int in {MIN_BLOCK_SIZE}..{MAX_BLOCK_SIZE} voxels, got {block_size!r}")
    return int(block_size)


def _check_device_array(name: str, arr, dtype, ndim: int) -> None:
    if not isinstance(arr, wp.array) or arr.dtype != dtype or arr.ndim != ndim:
        got = f"{type(arr).__name__}" if not isinstance(arr, wp.array) else f"{arr.ndim}-D {arr.dtype.__name__}"
        raise TypeError(f"{name} must be a {ndim}-D wp.array of {dtype.__name__}, got {got}")
    if min(arr.shape) < 1:
        raise ValueError(f"{name} must have at least one element on every axis, got shape {arr.shape}")


def occupancy_mode(blending: str) -> int:
    """The occupancy mode for a blending name.

    Args:
        blending: One of ``"composite"``, ``"additive"`` (→ :data:`OPACITY`), ``"maximum"``
            (→ :data:`MAXIMUM`), ``"minimum"`` (→ :data:`MINIMUM`), ``"average"``
            (→ :data:`WINDOW`), ``"isosurface"`` (→ :data:`ISO`).

    Raises:
        ValueError: Unknown blending; the message lists the valid names.
    """
    if not isinstance(blending, str) or blending not in BLENDING_MODES:
        raise ValueError(f"unknown blending {blending!r}; valid blendings are {', '.join(BLENDING_MODES)}")
    return BLENDING_MODES[blending]


def _isovalues(isovalue) -> tuple[wp.vec4, int]:
    """Normalise a float or a list of 1..4 floats to (vec4, count)."""
    if isovalue is None:
        raise ValueError("isosurface blending needs an isovalue (a float or a list of up to 4 floats)")
    vals = np.atleast_1d(np.asarray(isovalue, dtype=np.float64))
    if vals.ndim != 1 or not 1 <= vals.size <= MAX_ISOVALUES or not np.all(np.isfinite(vals)):
        raise ValueError(
            f"isovalue must be a finite float or a list of 1..{MAX_ISOVALUES} finite floats, got {isovalue!r}"
        )
    padded = np.zeros(4, dtype=np.float32)
    padded[: vals.size] = vals
    return wp.vec4(*padded.tolist()), int(vals.size)


def _opacity_prefix(tf: TransferFunction) -> np.ndarray:
    """Exclusive prefix count (length LUT_SIZE + 1, int32) of LUT entries with alpha > 0."""
    nonzero = tf.lut(LUT_SIZE)[:, 3] > 0
    return np.concatenate(([0], np.cumsum(nonzero))).astype(np.int32)


def _upload_values(volume, device) -> wp.array:
    """A Volume, array-like or wp.array as a float32 wp.array3d on ``device``."""
    if isinstance(volume, wp.array):
        device = volume.device if device is None else wp.get_device(device)
        _check_device_array("values", volume, wp.float32, 3)
        return volume if volume.device == device else volume.to(device)
    data = volume.data if isinstance(volume, Volume) else np.asarray(volume)
    if data.ndim != 3 or min(data.shape) < 1:
        raise ValueError(f"volume data must be 3-D (nz, ny, nx) with no empty axis, got shape {data.shape}")
    if data.size > _INT32_MAX:  # checked before the float32 copy, which would be 4 bytes a voxel
        raise ValueError(f"volume of shape {data.shape} has {data.size} voxels, over the 2**31 - 1 that 32-bit "
                         "indexing reaches")
    return wp.array(np.ascontiguousarray(data, dtype=np.float32), dtype=wp.float32, device=wp.get_device(device))


def _mask_to_device(occupied, device) -> wp.array:
    mask = np.asarray(occupied)
    if mask.ndim != 3 or min(mask.shape) < 1:
        raise ValueError(f"occupied must be a 3-D (bz, by, bx) mask with no empty axis, got shape {mask.shape}")
    if mask.dtype != np.bool_:
        if mask.dtype.kind not in "uif" or not np.all((mask == 0) | (mask == 1)):
            raise ValueError(f"occupied must be bool or hold only 0 and 1, got dtype {mask.dtype}, shape {mask.shape}")
    return wp.array(np.ascontiguousarray(mask, dtype=np.uint8), dtype=wp.uint8, device=wp.get_device(device))


# -- device-level API -----------------------------------------------------------------------
def block_minmax(values: wp.array, block_size: int) -> tuple[wp.array, wp.array]:
    """Per-block min and max of the voxels, apron included.

    Args:
        values: Voxel values, wp.array3d of float32, shape (nz, ny, nx), data units.
        block_size: Block edge B in voxels, int in 2..16.

    Returns:
        (bmin, bmax): float32 wp.array3d of shape (ceil(nz/B), ceil(ny/B), ceil(nx/B)) on the
        values' device; block b covers voxels ``b*B - 1 … (b+1)*B`` inclusive per axis, clipped
        to the volume. NaN voxels are ignored; an all-NaN block has min = +inf, max = -inf.

    Raises:
        ValueError: Bad block_size (the value is named).
        TypeError: values is not a 3-D float32 wp.array.
    """
    B = _check_block_size(block_size)
    _check_device_array("values", values, wp.float32, 3)
    shape = tuple(-(-int(n) // B) for n in values.shape)
    bmin = wp.empty(shape, dtype=wp.float32, device=values.device)
    bmax = wp.empty(shape, dtype=wp.float32, device=values.device)
    wp.launch(_block_minmax_kernel, dim=shape, inputs=[values, B, bmin, bmax], device=values.device)
    return bmin, bmax


def occupancy_from_minmax(
    bmin: wp.array,
    bmax: wp.array,
    tf: TransferFunction | None,
    mode: int,
    isovalue=None,
    window=None,
) -> wp.array:
    """Block occupancy (1 = may contribute) from block min/max.

    Args:
        bmin, bmax: float32 wp.array3d (bz, by, bx) from :func:`block_minmax`, data units.
        tf: The transfer function; its LUT (OPACITY) or its domain (lo, hi) (MAXIMUM,
            MINIMUM, WINDOW) decides. May be None for ISO.
        mode: One of :data:`OPACITY`, :data:`MAXIMUM`, :data:`MINIMUM`, :data:`WINDOW`,
            :data:`ISO` (see :func:`occupancy_mode`).
        isovalue: ISO only: a float or a list of up to 4 floats, data units.
        window: WINDOW only: the (lo, hi) data range averaged; ``tf.domain`` when None.

    Returns:
        uint8 wp.array3d (bz, by, bx) on bmin's device, 1 where occupied. Empty blocks
        (min > max) are never occupied. OPACITY keeps one LUT entry of margin each side; the
        other modes widen [min, max] by 1e-6 * max(1, |v|).

    Raises:
        ValueError: Unknown mode, missing or bad isovalue, mismatched shapes.
        TypeError: Wrong array types, or no TransferFunction where the mode needs one.
    """
    _check_device_array("bmin", bmin, wp.float32, 3)
    _check_device_array("bmax", bmax, wp.float32, 3)
    if bmin.shape != bmax.shape or bmin.device != bmax.device:
        raise ValueError(
            f"bmin and bmax must match, got {bmin.shape} on {bmin.device} and {bmax.shape} on {bmax.device}"
        )
    if mode not in BLENDING_MODES.values():
        raise ValueError(f"unknown occupancy mode {mode!r}; valid modes are {sorted(set(BLENDING_MODES.values()))}")
    device = bmin.device
    isos, n_iso = _isovalues(isovalue) if mode == ISO else (wp.vec4(), 0)
    lo, hi, scale = 0.0, 0.0, 0.0
    prefix = np.zeros(1, dtype=np.int32)
    if mode != ISO:
        if not isinstance(tf, TransferFunction):
            raise TypeError(f"tf must be a TransferFunction for mode {mode}, got {type(tf).__name__}")
        lo, hi = _check_float32_domain(tf)
        scale = (LUT_SIZE - 1) / (hi - lo)
        if mode == WINDOW and window is not None:
            lo, hi = float(window[0]), float(window[1])
        if mode == OPACITY:
            prefix = _opacity_prefix(tf)
    occ = wp.empty(bmin.shape, dtype=wp.uint8, device=device)
    wp.launch(
        _occupancy_kernel,
        dim=bmin.shape,
        inputs=[
            bmin,
            bmax,
            int(mode),
            lo,
            hi,
            scale,
            wp.array(prefix, dtype=wp.int32, device=device),
            isos,
            n_iso,
            occ,
        ],
        device=device,
    )
    return occ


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
    _check_device_array("occ", occ, wp.uint8, 3)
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
    _check_device_array("occ", occ, wp.uint8, 3)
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
    _check_device_array("occ", occ, wp.uint8, 3)
    f = wp.empty(occ.shape, dtype=wp.int32, device=occ.device)
    g = wp.empty(occ.shape, dtype=wp.int32, device=occ.device)
    out = wp.empty(occ.shape, dtype=wp.uint8, device=occ.device)
    wp.launch(_edt_pass_x, dim=occ.shape[:2], inputs=[occ, f], device=occ.device)
    wp.launch(_edt_pass_y, dim=occ.shape, inputs=[f, g], device=occ.device)
    wp.launch(_edt_pass_z, dim=occ.shape, inputs=[g, out], device=occ.device)
    return out


class SkipMaps:
    """Skip maps of one volume, rebuilt on the device when the transfer function changes.

    The block min/max are computed once; :meth:`update` derives occupancy and distances from
    them without touching the volume again (only the LUT's 4097-entry prefix is uploaded).

    Args:
        values: The volume: a :class:`~warpvol.volume.Volume`, a (nz, ny, nx) array, or a
            float32 wp.array3d (used in place).
        block_size: Block edge B in voxels, 2..16.
        device: Warp device; the wp.array's own device or Warp's default when None.

    Attributes:
        block_size: B in voxels.
        shape: (bz, by, bx) blocks.
        device: The Warp device everything lives on.
        bmin, bmax: float32 wp.array3d (bz, by, bx), data units.
        occupied: uint8 wp.array3d (bz, by, bx), 1 = occupied; None before :meth:`update`.
        distance: uint8 wp.array3d (bz, by, bx), Chebyshev distance in blocks; None before.
        aniso: uint8 wp.array4d (8, bz, by, bx), per-octant distances (see
            :func:`anisotropic_distance_device`); None unless asked for.
        euclidean: uint8 wp.array3d (bz, by, bx), Euclidean distances rounded down (see
            :func:`euclidean_distance_device`); None unless asked for.
    """

    def __init__(self, values, block_size: int = 4, device=None):
        self.block_size = _check_block_size(block_size)
        self.bmin, self.bmax = block_minmax(_upload_values(values, device), self.block_size)
        self.shape = tuple(int(n) for n in self.bmin.shape)
        self.device = self.bmin.device
        self.occupied = self.distance = self.aniso = self.euclidean = None
        self._structs = {}

    def update(self, tf: TransferFunction | None, blending: str = "composite", isovalue=None,
               anisotropic: bool = False, *, window=None, needs=frozenset({"distance"})):
        """Recompute occupancy and the asked-for distance maps for a transfer function and blending.

        Args:
            tf: The transfer function (may be None for ``"isosurface"``).
            blending: A name accepted by :func:`occupancy_mode`.
            isovalue: For ``"isosurface"``: a float or up to 4 floats, data units.
            anisotropic: Also build the per-octant maps in :attr:`aniso` (same as adding
                ``"aniso"`` to ``needs``).
            window: For ``"average"``: the (lo, hi) data range averaged; ``tf.domain`` if None.
            needs: Which maps to build besides occupancy: a subset of ``{"distance", "aniso",
                "euclidean"}`` (a skip mode's ``needs``).

        Returns:
            self.
        """
        mode = occupancy_mode(blending)
        needs = frozenset(needs) | ({"aniso"} if anisotropic else frozenset())
        self.occupied = occupancy_from_minmax(self.bmin, self.bmax, tf, mode, isovalue, window)
        self.distance = chebyshev_distance_device(self.occupied) if "distance" in needs else None
        self.aniso = anisotropic_distance_device(self.occupied) if "aniso" in needs else None
        self.euclidean = euclidean_distance_device(self.occupied) if "euclidean" in needs else None
        self._structs = {}
        return self

    def struct(self, skip: str):
        """The kernel argument for skip mode ``skip`` (a :mod:`warpvol.march.skip` maps struct)."""
        if skip not in self._structs:
            arr = {"block": self.occupied, "chebyshev": self.distance, "anisotropic": self.aniso,
                   "euclidean": self.euclidean}[skip]
            if arr is None:
                raise RuntimeError(f"skip maps for {skip!r} were not built; call update(..., needs=...) first")
            st = OctantMaps() if skip == "anisotropic" else BlockMaps()
            st.map = arr
            st.block_size = self.block_size
            bz, by, bx = self.shape
            st.nblocks = wp.vec3i(bx, by, bz)
            self._structs[skip] = st
        return self._structs[skip]


# -- NumPy-facing API -----------------------------------------------------------------------
def occupancy_map(
    volume, tf, block_size: int = 4, blending: str = "composite", isovalue=None, device=None
) -> np.ndarray:
    """Block occupancy of a volume for a transfer function and blending.

    Args:
        volume: A :class:`~warpvol.volume.Volume` (or a (nz, ny, nx) array); uploaded as float32.
        tf: The :class:`~warpvol.transfer.TransferFunction` (may be None for ``"isosurface"``).
        block_size: Block edge B in voxels, 2..16.
        blending: ``"composite"``, ``"additive"``, ``"maximum"``, ``"minimum"``, ``"average"``
            or ``"isosurface"``.
        isovalue: Required for ``"isosurface"``: a float or a list of up to 4 floats.
        device: Warp device (Warp's default when None).

    Returns:
        bool ndarray (ceil(nz/B), ceil(ny/B), ceil(nx/B)), True where a sample may contribute.

    Raises:
        ValueError: Unknown blending (valid names listed), bad block size or isovalue.
    """
    mode = occupancy_mode(blending)
    B = _check_block_size(block_size)
    if mode == ISO:
        _isovalues(isovalue)
    bmin, bmax = block_minmax(_upload_values(volume, device), B)
    return occupancy_from_minmax(bmin, bmax, tf, mode, isovalue).numpy().astype(bool)


def chebyshev_distance_map(occupied: np.ndarray, device=None) -> np.ndarray:
    """Chebyshev (L∞) distance in blocks to the nearest occupied block.

    Args:
        occupied: 3-D (bz, by, bx) bool or 0/1 array.
        device: Warp device (Warp's default when None).

    Returns:
        uint8 ndarray (bz, by, bx): 0 where occupied, distance saturated at 255 elsewhere (255
        everywhere when nothing is occupied).
    """
    return chebyshev_distance_device(_mask_to_device(occupied, device)).numpy()


def anisotropic_distance_maps(occupied: np.ndarray, device=None) -> np.ndarray:
    """Per-octant one-sided Chebyshev distances.

    Args:
        occupied: 3-D (bz, by, bx) bool or 0/1 array.
        device: Warp device (Warp's default when None).

    Returns:
        uint8 ndarray (8, bz, by, bx). Octant index ``o``: bit 0 set = ray direction x < 0,
        bit 1 = y < 0, bit 2 = z < 0 (``o = 0`` is +x, +y, +z); see
        :func:`anisotropic_distance_device`.
    """
    return anisotropic_distance_device(_mask_to_device(occupied, device)).numpy()


def euclidean_distance_map(occupied: np.ndarray, device=None) -> np.ndarray:
    """Euclidean distance in blocks to the nearest occupied block, rounded down.

    Args:
        occupied: 3-D (bz, by, bx) bool or 0/1 array.
        device: Warp device (Warp's default when None).

    Returns:
        uint8 ndarray (bz, by, bx): 0 where occupied, ``floor`` of the L2 distance (block
        indices) to the nearest occupied block elsewhere, saturated at 255 (255 everywhere
        when nothing is occupied): ``minimum(floor(scipy.ndimage.distance_transform_edt(~occupied)), 255)``.
    """
    return euclidean_distance_device(_mask_to_device(occupied, device)).numpy()
