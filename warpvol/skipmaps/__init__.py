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

from warpvol.modes.registry import MAP_BUILDERS, SKIP_MODES
from warpvol.transfer import TransferFunction

from warpvol.conventions import DEFAULT_BLOCK_SIZE
from warpvol.march.skipping import fill_block_fields

from .distance import anisotropic_distance_device, chebyshev_distance_device, euclidean_distance_device
from .occupancy import (
    DISTANCE_CAP,
    ISO,
    ISO_RULE,
    LABELS,
    LABELS_RULE,
    MAX_BLOCK_SIZE,
    MAXIMUM,
    MAXIMUM_RULE,
    MIN_BLOCK_SIZE,
    MINIMUM,
    MINIMUM_RULE,
    NONZERO,
    NONZERO_RULE,
    OCCUPANCY_RULES,
    OPACITY,
    OPACITY_RULE,
    WINDOW,
    WINDOW_RULE,
    OccupancyRule,
    block_minmax,
    check_block_size,
    isovalue_vec4,
    mask_to_device,
    occupancy_from_minmax,
    occupied_box,
    occupancy_mode,
    occupancy_rule,
    upload_values,
)

__all__ = [
    "DISTANCE_CAP", "ISO", "ISO_RULE", "LABELS", "LABELS_RULE", "MAXIMUM", "MAXIMUM_RULE", "MAX_BLOCK_SIZE", "MINIMUM", "MINIMUM_RULE",
    "MIN_BLOCK_SIZE", "NONZERO", "NONZERO_RULE", "OCCUPANCY_RULES", "OPACITY", "OPACITY_RULE", "WINDOW",
    "WINDOW_RULE", "OccupancyRule",
    "SkipMaps", "anisotropic_distance_device", "anisotropic_distance_maps", "block_minmax",
    "chebyshev_distance_device", "chebyshev_distance_map", "euclidean_distance_device", "euclidean_distance_map",
    "occupancy_from_minmax", "occupancy_map", "occupancy_mode", "occupancy_rule",
]


class SkipMaps:
    """Skip maps of one volume, rebuilt on the device when the transfer function changes.

    The block min/max are computed once; :meth:`update` derives occupancy and the asked-for maps
    from them without touching the volume again (only the LUT's 4097-entry prefix is uploaded).
    Which maps exist is up to the registered skip modes: each names a
    :class:`~warpvol.modes.registry.MapBuilder`, and modes naming the same builder share its map.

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
        built: The maps of the last :meth:`update`, by builder name (``"occupied"`` included).
        distance, aniso, euclidean, ...: ``built.get(name)`` for every registered builder
            name: the Chebyshev map (bz, by, bx), the per-octant maps (8, bz, by, bx) (see
            :func:`anisotropic_distance_device`), the Euclidean map; None unless built.
    """

    def __init__(self, values, block_size: int = DEFAULT_BLOCK_SIZE, device=None):
        self.block_size = check_block_size(block_size)
        self.bmin, self.bmax = block_minmax(upload_values(values, device), self.block_size)
        self.shape = tuple(int(n) for n in self.bmin.shape)
        self.device = self.bmin.device
        self.occupied = None
        self.occ_box = None  # the occupied blocks' bounding box (occupied_box), made by update
        self.built = {}
        self._structs = {}

    def __getattr__(self, name):
        # Only reached for names that are not attributes: the registered maps' names.
        if name in MAP_BUILDERS:
            return self.__dict__.get("built", {}).get(name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def update(self, tf: TransferFunction | None, blending: str = "composite", isovalue=None,
               anisotropic: bool = False, *, window=None, needs=frozenset({"distance"}), rule=None, extra=None):
        """Recompute occupancy and the asked-for maps for a transfer function and blending.

        Args:
            tf: The transfer function (may be None for the ``"iso"`` rule).
            blending: A registered blending; its occupancy rule decides (unless ``rule``).
            isovalue: For the ``"iso"`` rule: a float or up to 4 floats, data units.
            anisotropic: Also build the per-octant maps (same as adding ``"aniso"`` to ``needs``).
            window: For the ``"window"`` rule: the (lo, hi) data range; ``tf.domain`` if None.
            needs: The maps to build besides occupancy: map-builder names (a skip mode's
                ``needs``) or :class:`~warpvol.modes.registry.MapBuilder` objects.
            rule: An :class:`OccupancyRule` to use instead of the blending's.
            extra: ``extra(occupied) -> occupied``: changes the occupancy before the maps are
                built from it (the scene layers OR in a label map's and other channels',
                :mod:`warpvol.scene.layers`).

        Returns:
            self.
        """
        rule = occupancy_rule(blending) if rule is None else rule
        builders = {}
        for b in set(needs) | ({"aniso"} if anisotropic else set()):
            if isinstance(b, str):
                if b not in MAP_BUILDERS:
                    raise ValueError(f"unknown skip map {b!r}; the registered maps are {', '.join(MAP_BUILDERS)}")
                b = MAP_BUILDERS[b]
            builders[b.name] = b
        self.occupied = occupancy_from_minmax(self.bmin, self.bmax, tf, rule, isovalue, window)
        if extra is not None:
            self.occupied = extra(self.occupied)
        self.occ_box = occupied_box(self.occupied, self.occ_box)
        self.built = {"occupied": self.occupied}
        for name in sorted(set(builders) - {"occupied"}):
            self.built[name] = builders[name].build(self.occupied)
        self._structs = {}
        return self

    def struct(self, skip: str):
        """The kernel argument for skip mode ``skip``: its ``maps`` struct, holding its map."""
        if skip not in self._structs:
            mode = SKIP_MODES[skip]
            arr = self.built.get(mode.map_builder.name) if mode.map_builder is not None else None
            if arr is None:
                raise RuntimeError(f"skip maps for {skip!r} were not built; call update(..., needs=...) first")
            st = mode.maps()
            st.map = arr
            fill_block_fields(st, self.block_size, self.shape, self.occ_box)
            self._structs[skip] = st
        return self._structs[skip]


# -- NumPy-facing API -----------------------------------------------------------------------
def occupancy_map(
    volume, tf, block_size: int = DEFAULT_BLOCK_SIZE, blending: str = "composite", isovalue=None, device=None
) -> np.ndarray:
    """Block occupancy of a volume for a transfer function and blending.

    Args:
        volume: A :class:`~warpvol.volume.Volume` (or a (nz, ny, nx) array); uploaded as float32.
        tf: The :class:`~warpvol.transfer.TransferFunction` (may be None for ``"isosurface"``).
        block_size: Block edge B in voxels, 2..16.
        blending: A registered blending (:data:`warpvol.BLENDINGS`); its occupancy rule decides.
        isovalue: Required for ``"isosurface"``: a float or a list of up to 4 floats.
        device: Warp device (Warp's default when None).

    Returns:
        bool ndarray (ceil(nz/B), ceil(ny/B), ceil(nx/B)), True where a sample may contribute.

    Raises:
        ValueError: Unknown blending (valid names listed), bad block size or isovalue.
    """
    rule = occupancy_rule(blending)
    B = check_block_size(block_size)
    if "isovalue" in rule.uses:  # checked before the pass over the volume
        isovalue_vec4(isovalue)
    bmin, bmax = block_minmax(upload_values(volume, device), B)
    return occupancy_from_minmax(bmin, bmax, tf, rule, isovalue).numpy().astype(bool)


def chebyshev_distance_map(occupied: np.ndarray, device=None) -> np.ndarray:
    """Chebyshev (L∞) distance in blocks to the nearest occupied block.

    Args:
        occupied: 3-D (bz, by, bx) bool or 0/1 array.
        device: Warp device (Warp's default when None).

    Returns:
        uint8 ndarray (bz, by, bx): 0 where occupied, distance saturated at 255 elsewhere (255
        everywhere when nothing is occupied).
    """
    return chebyshev_distance_device(mask_to_device(occupied, device)).numpy()


def anisotropic_distance_maps(occupied: np.ndarray, device=None) -> np.ndarray:
    """Per-octant one-sided Chebyshev distances of ``occupied`` on ``device`` (as
    :func:`chebyshev_distance_map`): uint8 ndarray (8, bz, by, bx). Octant index ``o``: bit 0
    set = ray direction x < 0, bit 1 = y < 0, bit 2 = z < 0 (``o = 0`` is +x, +y, +z); see
    :func:`anisotropic_distance_device`."""
    return anisotropic_distance_device(mask_to_device(occupied, device)).numpy()


def euclidean_distance_map(occupied: np.ndarray, device=None) -> np.ndarray:
    """Euclidean distance in blocks to the nearest occupied block, rounded down, of ``occupied``
    on ``device`` (as :func:`chebyshev_distance_map`): uint8 ndarray (bz, by, bx), 0 where
    occupied, ``floor`` of the L2 distance (block indices) to the nearest occupied block
    elsewhere, saturated at 255 (255 everywhere when nothing is occupied):
    ``minimum(floor(scipy.ndimage.distance_transform_edt(~occupied)), 255)``."""
    return euclidean_distance_device(mask_to_device(occupied, device)).numpy()
