"""Render modes by name, the way vispy and pygfx register theirs.

A blend mode (:class:`BlendMode`) says how samples along a ray become a pixel; a skip mode
(:class:`SkipMode`) how a ray jumps over empty space. Each is one small definition — its
properties and a ``build`` function that returns the ``wp.func``\\ s the kernel skeleton
(:mod:`warpvol.march.kernel`) composes — registered here by name with :func:`register_blend`
or :func:`register_skip`. Adding a mode touches one place: its definition in
:mod:`warpvol.march.blend` or :mod:`warpvol.march.skip`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

#: Interpolations: hardware texture filtering, or float32 software trilinear from an array.
INTERPOLATIONS = ("texture", "exact")


@dataclass(frozen=True)
class BlendMode:
    """One blending.

    Attributes:
        name: The name users pass (PyVista's, plus ``"isosurface"``).
        build: ``build(parts) -> BlendFuncs``: the mode's ``wp.func``\\ s for one kernel
            (``parts`` holds the config and the sampling functions; see
            :mod:`warpvol.march.blend`).
        occupancy: Which rule makes a skip block empty for this mode (a
            :mod:`warpvol.skipmaps` occupancy-mode name).
        auto_skip: The skip mode ``skip="auto"`` picks (measured on the GPU, docs/benchmarks.md).
        lit: Shading applies (composite, isosurface).
        early_termination: Rays may stop at an opacity threshold.
        gradient_opacity: Gradient-magnitude opacity applies.
        depth: Can report a hit depth per pixel.
        inspects_empty: The mode must see the samples where a ray enters and leaves empty space
            (isosurface crossings), so the skeleton calls its ``empty`` function before a jump.
    """

    name: str
    build: Callable
    occupancy: str
    auto_skip: str = "none"
    lit: bool = False
    early_termination: bool = False
    gradient_opacity: bool = False
    depth: bool = False
    inspects_empty: bool = False


@dataclass(frozen=True)
class SkipMode:
    """One empty-space skipping scheme.

    Attributes:
        name: The name users pass.
        build: ``build(cfg) -> SkipFuncs`` (see :mod:`warpvol.march.skip`), or None for no
            skipping.
        maps: The ``wp.struct`` type of the kernel argument holding its maps (typed per mode).
        needs: What :class:`warpvol.skipmaps.SkipMaps` must build for it: a subset of
            ``{"occupied", "distance", "aniso", "euclidean"}``.
    """

    name: str
    build: Callable | None
    maps: type
    needs: frozenset = frozenset()


BLEND_MODES: dict[str, BlendMode] = {}
SKIP_MODES: dict[str, SkipMode] = {}


def register_blend(mode: BlendMode) -> BlendMode:
    if mode.name in BLEND_MODES:
        raise ValueError(f"blend mode {mode.name!r} is already registered")
    BLEND_MODES[mode.name] = mode
    return mode


def register_skip(mode: SkipMode) -> SkipMode:
    if mode.name in SKIP_MODES:
        raise ValueError(f"skip mode {mode.name!r} is already registered")
    SKIP_MODES[mode.name] = mode
    return mode
