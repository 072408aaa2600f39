"""The render-mode registry: what a blend mode or a skip mode is, and the dictionaries of them.

A mode is one file in :mod:`warpvol.modes` that builds one :class:`BlendMode` or
:class:`SkipMode` and registers it (:func:`register_blend`, :func:`register_skip`). The object
carries everything the rest of warpvol needs to know about the mode — its ``wp.func``\\ s for the
kernel skeleton (:mod:`warpvol.march.kernel`), the host-side rule or map builder for empty-space
skipping (:mod:`warpvol.skipmaps`), its float64 NumPy reference (:mod:`warpvol.reference`), what
it supports and what ``skip="auto"`` picks — so names, validation, :class:`~warpvol.RenderConfig`,
the reference, the PyVista comparison and the tests all follow from the registry.

This module is plain Python (no Warp, no NumPy), so anything may import it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

#: Interpolations: hardware texture filtering, or float32 software trilinear from an array.
INTERPOLATIONS = ("texture", "exact")
#: Ray kinds: a :class:`~warpvol.Camera`'s (RGBA frames) or a :class:`~warpvol.DetectorCamera`'s (DRRs).
RAYS = ("camera", "detector")


@dataclass(frozen=True)
class BlendFuncs:
    """What a blend mode's ``build(parts)`` returns: its ray state and ``wp.func``\\ s.

    * ``state``: a ``wp.struct`` with the ray's running state (a mode that stops rays has an
      int ``done``; one that ``inspects_empty`` also has ``refuse`` and ``extra``);
    * ``init() -> State``;
    * ``sample(st, v, p, dstep, view, t, vol, rp, pp, lut) -> State``: one sample of value ``v``
      at index position ``p`` (``t``: its distance in mm along the ray, float64);
    * ``finish(st, n, pp, lut) -> wp.vec4``: the pixel as premultiplied RGBA (``n``: the ray's
      lattice samples, 0 for a ray that misses the volume);
    * ``empty(st, p_in, p_out, has_out, vol, pp) -> State`` (``inspects_empty`` modes only): the
      ray is about to jump from the sample at ``p_in`` over empty blocks to the last skipped
      sample ``p_out`` (the same one unless ``has_out``); set ``st.refuse`` to sample instead.
    """

    state: type
    init: object
    sample: object
    finish: object
    empty: object = None


@dataclass(frozen=True)
class AdjointFuncs:
    """What a blend mode's ``adjoint(parts, wrt)`` returns: its ``wp.func``\\ s for the adjoint
    skeleton (:mod:`warpvol.march.adjoint`), which re-marches the forward's lattice.

    * ``state``: a ``wp.struct`` with an int ``live`` (0: no gradient reaches this pixel, the
      ray is not marched), an int ``done`` (the forward stopped here) and a float ``dv``;
    * ``init(px, g, pp) -> State``: from the forward's pixel ``px`` and ``g = dL/d(pixel)``;
    * ``sample(st, v, p, pp, lut, grad_lut) -> State``: one sample of value ``v``: set ``st.dv``
      to dL/d(v) (the skeleton chains it to the voxels and the pose) and add the mode's own
      gradients (the table's, into ``grad_lut``, when ``"tf"`` is in ``wrt``).
    """

    state: type
    init: object
    sample: object


@dataclass(frozen=True)
class SkipFuncs:
    """What a skip mode's ``build(cfg)`` returns.

    * ``setup(maps, dstep) -> int``: per-ray context (the octant, for the anisotropic maps);
    * ``lookup(maps, p, dstep, inv, blk, ctx) -> int``: whole lattice steps from ``p`` (in block
      ``blk``) that are certainly empty, at least 1; 0 when the block is occupied (``inv``: the
      ray's reciprocal step, :func:`warpvol.march.skipping.reciprocal_step`, for
      :func:`~warpvol.march.skipping.jump_steps`). None: no lookups, the ray is only clipped to
      the occupied blocks' box (``skip="box"``).
    """

    setup: object
    lookup: object = None


@dataclass(frozen=True)
class MapBuilder:
    """How the host makes one skip map from block occupancy.

    Attributes:
        name: What :class:`warpvol.skipmaps.SkipMaps` files the built map under; skip modes that
            share a builder share one built map (``"occupied"`` is the occupancy itself).
        build: ``build(occupied) -> wp.array``: on the device, from the uint8 occupancy
            (bz, by, bx), 1 = occupied.
        reference: ``reference(occupied) -> np.ndarray``: the same map from a bool NumPy mask,
            in NumPy only (brute force is fine): the tests hold ``build`` to it exactly.
    """

    name: str
    build: Callable
    reference: Callable


@dataclass(frozen=True)
class BlendMode:
    """One blending: how the samples along a ray become a pixel.

    Attributes:
        name: The name users pass (PyVista's, plus warpvol's own).
        build: ``build(parts) -> BlendFuncs`` for one kernel; ``parts`` has ``cfg`` (the
            :class:`~warpvol.RenderConfig`), ``VolT`` (the volume argument's type) and the
            interpolation's ``value(vol, p, pp)`` and ``gradient(vol, p, pp)`` functions.
        reference: ``reference(ray, settings) -> ndarray (H, W, 4)`` float64 premultiplied RGBA,
            NumPy only: ``ray`` is the reference's :class:`warpvol.reference.RayMarch` (samples,
            exact transfer function, gradients, lighting, all in float64); nothing of the
            kernels may be used (the tests check the function's globals).
        occupancy: The :class:`warpvol.skipmaps.OccupancyRule` saying which blocks cannot
            change this mode's pixels.
        auto_skip: The skip mode ``skip="auto"`` picks.
        lit: Shading applies.
        early_termination: Rays may stop at an opacity threshold.
        gradient_opacity: Gradient-magnitude opacity applies.
        depth: Can report a hit depth per pixel (its state has a float ``t_hit``).
        inspects_empty: The skeleton calls ``empty`` before each jump over empty blocks.
        needs_isovalue: ``RenderSettings`` refuses this blending without ``isovalue``.
        pyvista: The blend mode PyVista draws it with (``add_volume(blending=...)``, or
            ``"isosurface"``), None when VTK has none.
        pyvista_same: VTK's mode means the same thing, so a comparison should agree.
        code_path: What :meth:`RenderConfig.left_out` calls this mode's code in other kernels.
        labels: Draws a label map (:class:`warpvol.LabelMap`) with the volume: its ``sample``
            takes each sample's colour from ``parts.classify``, its reference from ``ray.classify``.
        channels: Combines channels (:class:`warpvol.Channels`): through ``parts.classify`` /
            ``ray.classify`` too, or its own code for ``parts.cfg.channels > 1``.
        rays: ``"camera"``: a :class:`~warpvol.Camera`'s rays, RGBA frames (:data:`BLEND_MODES`);
            ``"detector"``: a :class:`~warpvol.DetectorCamera`'s rays, one float32 per pixel
            (:data:`DRR_MODES`, :class:`warpvol.DRR`).
        adjoint: ``adjoint(parts, wrt) -> AdjointFuncs`` for the gradients ``wrt`` (a frozenset
            of ``"tf"``, ``"volume"``, ``"pose"``), None where the mode has none.
    """

    name: str
    build: Callable
    reference: Callable
    occupancy: object
    auto_skip: str = "none"
    lit: bool = False
    early_termination: bool = False
    gradient_opacity: bool = False
    depth: bool = False
    inspects_empty: bool = False
    needs_isovalue: bool = False
    pyvista: str | None = None
    pyvista_same: bool = False
    code_path: str = ""
    labels: bool = False
    channels: bool = False
    rays: str = "camera"
    adjoint: Callable | None = None

    def __post_init__(self):
        if not self.code_path:
            object.__setattr__(self, "code_path", f"{self.name} blending")
        if self.rays not in RAYS:
            raise ValueError(f"blend mode {self.name!r}: rays must be one of {', '.join(RAYS)}, got {self.rays!r}")


@dataclass(frozen=True)
class SkipMode:
    """One empty-space skipping scheme: how a ray jumps over empty blocks.

    Attributes:
        name: The name users pass.
        build: ``build(cfg) -> SkipFuncs``, or None for no skipping.
        maps: The ``wp.struct`` type of the kernel argument holding its map: fields ``map`` (the
            array ``map_builder`` builds), ``block_size`` (int), ``nblocks`` (``wp.vec3i``,
            x, y, z), ``inv_block`` (float, 1 / block_size) and ``occ_box`` (the occupied
            blocks' box, :func:`warpvol.march.skipping.fill_block_fields`); any struct for a
            mode with no map.
        map_builder: The :class:`MapBuilder` of its map, None for no map.
        code_path: What :meth:`RenderConfig.left_out` calls this mode's code in other kernels.
    """

    name: str
    build: Callable | None
    maps: type
    map_builder: MapBuilder | None = None
    code_path: str = ""

    def __post_init__(self):
        if not self.code_path:
            object.__setattr__(self, "code_path", f"{self.name} skip maps")

    @property
    def needs(self) -> frozenset:
        """Names of the maps :meth:`warpvol.skipmaps.SkipMaps.update` must build for it."""
        return frozenset() if self.map_builder is None else frozenset({self.map_builder.name})


BLEND_MODES: dict[str, BlendMode] = {}
#: The blend modes of detector rays (DRRs): one float32 per pixel, :class:`warpvol.DRR`'s ``output``.
DRR_MODES: dict[str, BlendMode] = {}
SKIP_MODES: dict[str, SkipMode] = {}
#: Every map builder a registered skip mode uses, by name.
MAP_BUILDERS: dict[str, MapBuilder] = {}


def register_blend(mode: BlendMode) -> BlendMode:
    """Add ``mode`` to :data:`BLEND_MODES` (a name may be registered once)."""
    if not isinstance(mode, BlendMode):
        raise TypeError(f"register_blend takes a BlendMode, got {type(mode).__name__}")
    modes = blend_modes(mode.rays)
    if mode.name in modes:
        raise ValueError(f"blend mode {mode.name!r} is already registered")
    modes[mode.name] = mode
    return mode


def blend_modes(rays: str = "camera") -> dict[str, BlendMode]:
    """The registered blend modes of ``rays`` (``"camera"``: :data:`BLEND_MODES`, ``"detector"``:
    :data:`DRR_MODES`)."""
    if rays not in RAYS:
        raise ValueError(f"unknown rays {rays!r}; valid values are {', '.join(RAYS)}")
    return BLEND_MODES if rays == "camera" else DRR_MODES


def register_skip(mode: SkipMode) -> SkipMode:
    """Add ``mode`` to :data:`SKIP_MODES`, and its map builder to :data:`MAP_BUILDERS`."""
    if not isinstance(mode, SkipMode):
        raise TypeError(f"register_skip takes a SkipMode, got {type(mode).__name__}")
    if mode.name in SKIP_MODES:
        raise ValueError(f"skip mode {mode.name!r} is already registered")
    b = mode.map_builder
    if b is not None and MAP_BUILDERS.get(b.name, b) is not b:
        raise ValueError(f"skip mode {mode.name!r}: another map builder is already named {b.name!r}; reuse that "
                         "MapBuilder object (to share its map) or give yours another name")
    SKIP_MODES[mode.name] = mode
    if b is not None:
        MAP_BUILDERS[b.name] = b
    return mode
