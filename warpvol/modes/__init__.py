"""Render modes, one file each, registered by name (the way vispy and napari register theirs).

Blend modes (how the samples along a ray become a pixel): :mod:`.composite`, :mod:`.maximum`,
:mod:`.minimum`, :mod:`.average`, :mod:`.additive`, :mod:`.isosurface`, :mod:`.attenuation`.
Skip modes (how a ray jumps over empty space): :mod:`.none`, :mod:`.box`, :mod:`.block`,
:mod:`.chebyshev`, :mod:`.anisotropic`, :mod:`.euclidean`. DRR modes (detector rays, one float32
per pixel): :mod:`.line_integral`.

Each file builds one :class:`~.registry.BlendMode` or :class:`~.registry.SkipMode` — device
functions, empty-space rule or map builder, NumPy reference, capabilities, ``auto`` choice —
and registers it; everything else (names, validation, kernels, the reference, the PyVista
comparison, the tests) reads the registry. docs/architecture.md shows how to write one.
"""

import importlib
import pkgutil

from . import registry
from .registry import (
    BLEND_MODES,
    DRR_MODES,
    INTERPOLATIONS,
    MAP_BUILDERS,
    SKIP_MODES,
    BlendFuncs,
    BlendMode,
    MapBuilder,
    SkipFuncs,
    SkipMode,
    blend_modes,
    register_blend,
    register_skip,
)

# Every module of this package is a mode file and registers itself on import: a new mode is a
# new file here, nothing else. The built-ins come first, in the order users see them (menus,
# --help, BLENDINGS); any other file follows in alphabetical order.
_BUILT_IN = ("composite", "maximum", "minimum", "average", "additive", "isosurface",
             "none", "block", "chebyshev", "anisotropic", "euclidean", "box", "line_integral", "transmission")
_FOUND = sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name != "registry" and not m.name.startswith("_"))
for _name in _BUILT_IN + tuple(n for n in _FOUND if n not in _BUILT_IN):
    importlib.import_module(f"{__name__}.{_name}")

#: Blendings, in registration order (PyVista's names plus warpvol's own).
BLENDINGS = tuple(BLEND_MODES)
#: Skip modes, in registration order.
SKIPS = tuple(SKIP_MODES)

__all__ = ["BLENDINGS", "BLEND_MODES", "DRR_MODES", "INTERPOLATIONS", "MAP_BUILDERS", "SKIPS", "SKIP_MODES", "BlendFuncs",
           "BlendMode", "MapBuilder", "SkipFuncs", "SkipMode", "blend_modes", "register_blend", "register_skip", "registry"]
