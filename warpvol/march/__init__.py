"""Ray-march kernels, specialised per scene.

One Warp kernel is generated per :class:`RenderConfig` (a frozen, hashable description of what
the scene needs: blending, interpolation, skipping, shading, jitter, statistics, output type).
The kernel skeleton (:mod:`.kernel`) composes small ``wp.func``\\ s: ray set-up (:mod:`.rays`),
sampling, lookup and lighting (:mod:`.sampling`), a blend mode (:mod:`.blend`) and a skip mode
(:mod:`.skip`), both registered by name (:mod:`.registry`). The conventions the kernels follow
are in :mod:`warpvol.conventions`.
"""

from ..conventions import MAX_ISOVALUES
from . import blend, skip  # noqa: F401  (registers the modes)
from .config import RenderConfig
from .kernel import built_configs, get_kernel, jitter_offsets
from .params import RayParams, ShadeParams
from .registry import BLEND_MODES, INTERPOLATIONS, SKIP_MODES, BlendMode, SkipMode
from .sampling import GRADIENT_NOISE

#: Blendings, in registration order (PyVista's names plus ``"isosurface"``).
BLENDINGS = tuple(BLEND_MODES)
#: Skip modes, in registration order.
SKIPS = tuple(SKIP_MODES)

__all__ = ["BLENDINGS", "BLEND_MODES", "GRADIENT_NOISE", "INTERPOLATIONS", "MAX_ISOVALUES", "SKIPS",
           "SKIP_MODES", "BlendMode", "RayParams", "RenderConfig", "ShadeParams", "SkipMode", "built_configs",
           "get_kernel", "jitter_offsets"]
