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

from warpvol.march.skip import BlockMaps, OctantMaps
from warpvol.transfer import TransferFunction

from .distance import anisotropic_distance_device, chebyshev_distance_device, euclidean_distance_device
from .occupancy import (
    BLENDING_MODES,
    DISTANCE_CAP,
    ISO,
    MAX_BLOCK_SIZE,
    MAXIMUM,
    MIN_BLOCK_SIZE,
    MINIMUM,
    OCCUPANCY_RULES,
    OPACITY,
    WINDOW,
    _check_block_size,
    _isovalues,
    _mask_to_device,
    _upload_values,
    block_minmax,
    occupancy_from_minmax,
    occupancy_mode,
)

__all__ = [
    "BLENDING_MODES", "DISTANCE_CAP", "ISO", "MAXIMUM", "MAX_BLOCK_SIZE", "MINIMUM", "MIN_BLOCK_SIZE",
    "OCCUPANCY_RULES", "OPACITY", "WINDOW", "SkipMaps", "anisotropic_distance_device", "anisotropic_distance_maps",
    "block_minmax", "chebyshev_distance_device", "chebyshev_distance_map", "euclidean_distance_device",
    "euclidean_distance_map", "occupancy_from_minmax", "occupancy_map", "occupancy_mode",
]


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
