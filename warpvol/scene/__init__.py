"""The scene features a frame draws besides the volume: clip planes and the crop box
(:mod:`~warpvol.scene.clip`), meshes (:mod:`~warpvol.scene.mesh`), label maps and their colour
tables (:mod:`~warpvol.scene.labels`, :mod:`~warpvol.scene.label_colors`), channels
(:mod:`~warpvol.scene.channels`), their device layers (:mod:`~warpvol.scene.layers`), slice
planes (:mod:`~warpvol.scene.slices`) and annotations (:mod:`~warpvol.scene.annotations`).

The host side only: what reads them in a kernel is in :mod:`warpvol.march`. This file imports
nothing, so that ``warpvol.scene.clip`` (which the kernel code reads) does not pull in the rest.
"""
