"""Block min/max and conservative occupancy (Warp kernels), and the host checks they share.

See :mod:`warpvol.skipmaps` for the block layout and what each map means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from warpvol.conventions import MAX_BLOCK_SIZE, MAX_ISOVALUES, MIN_BLOCK_SIZE
from warpvol.limits import INT32_MAX
from warpvol.log import init_warp
from warpvol.modes.registry import BLEND_MODES
from warpvol.transfer import LUT_SIZE, TransferFunction, check_float32_domain
from warpvol.volume import Volume

#: Occupancy codes: each rule's number (``OccupancyRule.code``), kept as its stable identifier.
#: OPACITY: occupied iff some LUT entry the block's values can touch has alpha > 0.
OPACITY = wp.constant(0)
#: MAXIMUM: occupied iff max >= window low (``tf.domain[0]``).
MAXIMUM = wp.constant(1)
#: MINIMUM: occupied iff min <= window high (``tf.domain[1]``).
MINIMUM = wp.constant(2)
#: WINDOW: occupied iff the block range meets [lo, hi] (``window``, else ``tf.domain``).
WINDOW = wp.constant(3)
#: ISO: occupied iff min <= iso <= max for some isovalue (up to 4).
ISO = wp.constant(4)
#: NONZERO: occupied iff some value of the block (with its apron) is not 0 (the DRR's mu: 0 adds nothing).
NONZERO = wp.constant(5)
#: LABELS: occupied iff a label in [min, max] is visible in the label map's table (labels are
#: exact integers in float32: no margin).
LABELS = wp.constant(6)


#: Saturation value of the distance maps (blocks).
DISTANCE_CAP = wp.constant(255)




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


# Each rule is a function of a block's (min, max) and what the rule reads; the kernel that applies
# it is generated per rule (:func:`occupancy_kernel`), so no kernel holds a chain of rules.
@wp.func
def _opacity_rule(mn: float, mx: float, lo: float, hi: float, scale: float, prefix: wp.array(dtype=wp.int32),
                  isos: wp.vec4, n_iso: int) -> bool:
    # One LUT entry of margin each side covers rounding in the renderer's index computation.
    n = prefix.shape[0] - 1
    i_lo = wp.clamp(int(wp.floor(_lut_x(mn, lo, scale, n))) - 1, 0, n - 1)
    i_hi = wp.clamp(int(wp.ceil(_lut_x(mx, lo, scale, n))) + 1, 0, n - 1)
    return prefix[i_hi + 1] - prefix[i_lo] > 0


@wp.func
def _maximum_rule(mn: float, mx: float, lo: float, hi: float, scale: float, prefix: wp.array(dtype=wp.int32),
                  isos: wp.vec4, n_iso: int) -> bool:
    return _widen(mx, 1.0) >= lo


@wp.func
def _minimum_rule(mn: float, mx: float, lo: float, hi: float, scale: float, prefix: wp.array(dtype=wp.int32),
                  isos: wp.vec4, n_iso: int) -> bool:
    return _widen(mn, -1.0) <= hi


@wp.func
def _window_rule(mn: float, mx: float, lo: float, hi: float, scale: float, prefix: wp.array(dtype=wp.int32),
                 isos: wp.vec4, n_iso: int) -> bool:
    return _widen(mx, 1.0) >= lo and _widen(mn, -1.0) <= hi


@wp.func
def _iso_rule(mn: float, mx: float, lo: float, hi: float, scale: float, prefix: wp.array(dtype=wp.int32),
              isos: wp.vec4, n_iso: int) -> bool:
    a = _widen(mn, -1.0)
    b = _widen(mx, 1.0)
    hit = bool(False)
    for i in range(n_iso):
        if isos[i] >= a and isos[i] <= b:
            hit = True
    return hit


@wp.func
def _nonzero_rule(mn: float, mx: float, lo: float, hi: float, scale: float, prefix: wp.array(dtype=wp.int32),
                  isos: wp.vec4, n_iso: int) -> bool:
    return mn != 0.0 or mx != 0.0


@wp.func
def _labels_rule(mn: float, mx: float, lo: float, hi: float, scale: float, prefix: wp.array(dtype=wp.int32),
                 isos: wp.vec4, n_iso: int) -> bool:
    n = prefix.shape[0] - 1
    i0 = wp.clamp(int(mn), 0, n - 1)
    i1 = wp.clamp(int(mx), 0, n - 1)
    return prefix[i1 + 1] - prefix[i0] > 0


@dataclass(frozen=True)
class OccupancyRule:
    """Which blocks may change a blend mode's pixels: a blend mode's ``occupancy``.

    Attributes:
        name: The rule's name.
        code: Its number (:data:`OPACITY`, :data:`MAXIMUM`, ...), a stable identifier.
        hit: ``hit(mn, mx, lo, hi, scale, prefix, isos, n_iso) -> bool``, a ``wp.func``: whether a
            block with values in [mn, mx] may change the pixel (``lo``, ``hi``: the table's
            domain or the window; ``scale``, ``prefix``: the table position and the prefix count
            of its non-zero opacities; ``isos``, ``n_iso``: the isovalues).
        uses: The render-settings fields besides the transfer function that the rule reads
            (``"window"``, ``"isovalue"``): with the rule they make the skip maps' cache key
            (:attr:`warpvol.RenderSettings.skipping`).
        reads_tf: It reads the transfer function (its domain, and for ``table`` its opacities).
        table: It reads a table's non-zero opacities (``prefix``): the transfer function's, or
            the one given (a label map's, ``LABELS``).
    """

    name: str
    code: int
    hit: object = None
    uses: tuple = ()
    reads_tf: bool = True
    table: bool = False

    def __reduce__(self):
        # By name: settings holding a rule travel to Dask workers, and a wp.func does not pickle.
        return _rule_named, (self.name,)


def _rule_named(name: str) -> OccupancyRule:
    return OCCUPANCY_RULES[name]


#: The rules, by name. OPACITY suits modes that add nothing where the table's alpha is 0
#: (composite, additive, attenuation); the others the projections and isosurfaces; NONZERO the DRR.
OCCUPANCY_RULES = {r.name: r for r in (
    OccupancyRule("opacity", int(OPACITY), _opacity_rule, table=True),
    OccupancyRule("maximum", int(MAXIMUM), _maximum_rule),
    OccupancyRule("minimum", int(MINIMUM), _minimum_rule),
    OccupancyRule("window", int(WINDOW), _window_rule, uses=("window",)),
    OccupancyRule("iso", int(ISO), _iso_rule, uses=("isovalue",), reads_tf=False),
    OccupancyRule("nonzero", int(NONZERO), _nonzero_rule, reads_tf=False),
    OccupancyRule("labels", int(LABELS), _labels_rule, reads_tf=False, table=True),
)}
OPACITY_RULE, MAXIMUM_RULE, MINIMUM_RULE, WINDOW_RULE, ISO_RULE, NONZERO_RULE, LABELS_RULE = OCCUPANCY_RULES.values()
_BY_CODE = {r.code: r for r in OCCUPANCY_RULES.values()}
_KERNELS: dict = {}


def occupancy_kernel(rule: OccupancyRule):
    """The occupancy kernel of ``rule`` (generated once per rule's function; a renderer's
    ``prepare`` builds it with the march kernel of a skipping configuration)."""
    if rule.hit not in _KERNELS:
        hit = rule.hit

        @wp.kernel(enable_backward=False, module="unique")
        def occupancy(bmin: wp.array3d(dtype=wp.float32), bmax: wp.array3d(dtype=wp.float32), lo: float, hi: float,
                      scale: float, prefix: wp.array(dtype=wp.int32), isos: wp.vec4, n_iso: int,
                      occ: wp.array3d(dtype=wp.uint8)):
            z, y, x = wp.tid()
            mn = bmin[z, y, x]
            mx = bmax[z, y, x]
            occupied = bool(False)
            if mn <= mx:  # an all-NaN block (min > max) is empty
                occupied = wp.static(hit)(mn, mx, lo, hi, scale, prefix, isos, n_iso)
            if occupied:
                occ[z, y, x] = wp.uint8(1)
            else:
                occ[z, y, x] = wp.uint8(0)

        _KERNELS[rule.hit] = occupancy
    return _KERNELS[rule.hit]


# -- host-side validation -------------------------------------------------------------------
def check_block_size(block_size) -> int:
    if (
        isinstance(block_size, (bool, np.bool_))
        or not isinstance(block_size, (int, np.integer))
        or not MIN_BLOCK_SIZE <= block_size <= MAX_BLOCK_SIZE
    ):
        raise ValueError(f"block_size must be an int in {MIN_BLOCK_SIZE}..{MAX_BLOCK_SIZE} voxels, got {block_size!r}")
    return int(block_size)


def check_device_array(name: str, arr, dtype, ndim: int) -> None:
    if not isinstance(arr, wp.array) or arr.dtype != dtype or arr.ndim != ndim:
        got = f"{type(arr).__name__}" if not isinstance(arr, wp.array) else f"{arr.ndim}-D {arr.dtype.__name__}"
        raise TypeError(f"{name} must be a {ndim}-D wp.array of {dtype.__name__}, got {got}")
    if min(arr.shape) < 1:
        raise ValueError(f"{name} must have at least one element on every axis, got shape {arr.shape}")


def occupancy_rule(blending: str) -> OccupancyRule:
    """The :class:`OccupancyRule` of a registered blending (its ``BlendMode.occupancy``).

    Raises:
        ValueError: Unknown blending; the message lists the registered ones.
    """
    if not isinstance(blending, str) or blending not in BLEND_MODES:
        raise ValueError(f"unknown blending {blending!r}; valid blendings are {', '.join(BLEND_MODES)}")
    return BLEND_MODES[blending].occupancy


def occupancy_mode(blending: str) -> int:
    """The occupancy code (:data:`OPACITY`, :data:`MAXIMUM`, ...) of a registered blending."""
    return occupancy_rule(blending).code


def isovalue_vec4(isovalue) -> tuple[wp.vec4, int]:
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


def upload_values(volume, device) -> wp.array:
    """A Volume, array-like or wp.array as a float32 wp.array3d on ``device``."""
    init_warp()
    if isinstance(volume, wp.array):
        device = volume.device if device is None else wp.get_device(device)
        check_device_array("values", volume, wp.float32, 3)
        return volume if volume.device == device else volume.to(device)
    data = volume.data if isinstance(volume, Volume) else np.asarray(volume)
    if data.ndim != 3 or min(data.shape) < 1:
        raise ValueError(f"volume data must be 3-D (nz, ny, nx) with no empty axis, got shape {data.shape}")
    if data.size > INT32_MAX:  # checked before the float32 copy, which would be 4 bytes a voxel
        raise ValueError(f"volume of shape {data.shape} has {data.size} voxels, over the 2**31 - 1 that 32-bit "
                         "indexing reaches")
    return wp.array(np.ascontiguousarray(data, dtype=np.float32), dtype=wp.float32, device=wp.get_device(device))


def mask_to_device(occupied, device) -> wp.array:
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
    B = check_block_size(block_size)
    check_device_array("values", values, wp.float32, 3)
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
    visible=None,
) -> wp.array:
    """Block occupancy (1 = may contribute) from block min/max.

    Args:
        bmin, bmax: float32 wp.array3d (bz, by, bx) from :func:`block_minmax`, data units.
        tf: The transfer function; its LUT (OPACITY) or its domain (lo, hi) (MAXIMUM,
            MINIMUM, WINDOW) decides. May be None for ISO and NONZERO.
        mode: An :class:`OccupancyRule`, or its code: :data:`OPACITY`, :data:`MAXIMUM`,
            :data:`MINIMUM`, :data:`WINDOW`, :data:`ISO`, :data:`NONZERO` (see :func:`occupancy_rule`).
        isovalue: ISO only: a float or a list of up to 4 floats, data units.
        window: WINDOW only: the (lo, hi) data range averaged; ``tf.domain`` when None.
        visible: LABELS only: (n,) bool, which labels of the label map's table are visible.

    Returns:
        uint8 wp.array3d (bz, by, bx) on bmin's device, 1 where occupied. Empty blocks
        (min > max) are never occupied. OPACITY keeps one LUT entry of margin each side; the
        other modes widen [min, max] by 1e-6 * max(1, |v|).

    Raises:
        ValueError: Unknown mode, missing or bad isovalue, mismatched shapes.
        TypeError: Wrong array types, or no TransferFunction where the mode needs one.
    """
    check_device_array("bmin", bmin, wp.float32, 3)
    check_device_array("bmax", bmax, wp.float32, 3)
    if bmin.shape != bmax.shape or bmin.device != bmax.device:
        raise ValueError(
            f"bmin and bmax must match, got {bmin.shape} on {bmin.device} and {bmax.shape} on {bmax.device}"
        )
    rule = mode if isinstance(mode, OccupancyRule) else None
    if rule is None:
        if isinstance(mode, bool) or mode not in _BY_CODE:
            raise ValueError(f"unknown occupancy mode {mode!r}; valid modes are {sorted(_BY_CODE)} or an OccupancyRule")
        rule = _BY_CODE[mode]
    if rule.hit is None:
        raise ValueError(f"occupancy rule {rule.name!r} has no hit function")
    device = bmin.device
    isos, n_iso = isovalue_vec4(isovalue) if "isovalue" in rule.uses else (wp.vec4(), 0)
    lo, hi, scale = 0.0, 0.0, 0.0
    prefix = np.zeros(1, dtype=np.int32)
    if rule.reads_tf:
        if not isinstance(tf, TransferFunction):
            raise TypeError(f"tf must be a TransferFunction for the {rule.name!r} rule, got {type(tf).__name__}")
        lo, hi = check_float32_domain(tf)
        scale = (LUT_SIZE - 1) / (hi - lo)
        if "window" in rule.uses and window is not None:
            lo, hi = float(window[0]), float(window[1])
        if rule.table:
            prefix = _opacity_prefix(tf)
    elif rule.table:
        if visible is None:
            raise ValueError(f"the {rule.name!r} rule reads a table of visible entries: pass visible=")
        prefix = np.concatenate(([0], np.cumsum(np.asarray(visible, dtype=bool)))).astype(np.int32)
    occ = wp.empty(bmin.shape, dtype=wp.uint8, device=device)
    wp.launch(occupancy_kernel(rule), dim=bmin.shape,
              inputs=[bmin, bmax, lo, hi, scale, wp.array(prefix, dtype=wp.int32, device=device), isos, n_iso, occ],
              device=device)
    return occ


_BOX_EMPTY = np.array([INT32_MAX, INT32_MAX, INT32_MAX, -1, -1, -1], dtype=np.int32)


@wp.kernel(enable_backward=False)
def _occupied_box_kernel(occ: wp.array3d(dtype=wp.uint8), box: wp.array(dtype=wp.int32)):
    z, y, x = wp.tid()
    if occ[z, y, x] != wp.uint8(0):
        wp.atomic_min(box, 0, x)
        wp.atomic_min(box, 1, y)
        wp.atomic_min(box, 2, z)
        wp.atomic_max(box, 3, x)
        wp.atomic_max(box, 4, y)
        wp.atomic_max(box, 5, z)


def occupied_box(occupied: wp.array, out: wp.array | None = None) -> wp.array:
    """The occupied blocks' bounding box, on the device: int32 (x0, y0, z0, x1, y1, z1), inclusive,
    with x1 < x0 when no block is occupied. The march clips every ray to it before its loop
    (:func:`warpvol.march.skipping.occupied_range`). ``out`` (6 int32 on the same device) is reused:
    a recorded launch keeps its address."""
    if out is None or out.device != occupied.device:
        out = wp.empty(6, dtype=wp.int32, device=occupied.device)
    out.assign(_BOX_EMPTY)
    wp.launch(_occupied_box_kernel, dim=occupied.shape, inputs=[occupied, out], device=occupied.device)
    return out


def occupied_box_reference(occupied) -> np.ndarray:
    """:func:`occupied_box` from a bool NumPy mask (z, y, x), in NumPy only."""
    idx = np.argwhere(np.asarray(occupied, dtype=bool))
    if idx.size == 0:
        return _BOX_EMPTY.copy()
    return np.concatenate([idx.min(axis=0)[::-1], idx.max(axis=0)[::-1]]).astype(np.int32)
