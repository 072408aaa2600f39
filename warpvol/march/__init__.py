"""Ray-march kernels, specialised per scene.

One Warp kernel is generated per :class:`RenderConfig` (a frozen, hashable description of what
the scene needs: blending, interpolation, skipping, shading, jitter, statistics, output type).
The kernel skeleton (:mod:`.kernel`) composes small ``wp.func``\\ s: ray set-up (:mod:`.rays`),
sampling, lookup and lighting (:mod:`.sampling`), skip arithmetic (:mod:`.skipping`), and the
functions of one blend mode and one skip mode from the registry (:mod:`warpvol.modes`). The
conventions the kernels follow are in :mod:`warpvol.conventions`.
"""

from ..conventions import MAX_ISOVALUES
from ..modes.registry import BLEND_MODES, INTERPOLATIONS, SKIP_MODES, BlendMode, SkipMode
from .config import RenderConfig
from .kernel import built_configs, get_kernel, jitter_offsets, launch_dim
from .params import PropertyParams, RayParams, ShadeParams
from .sampling import GRADIENT_NOISE


def __getattr__(name):
    # The name tuples are made once every mode file has registered (warpvol.modes).
    if name in ("BLENDINGS", "SKIPS"):
        from .. import modes  # noqa: PLC0415

        return getattr(modes, name)
    raise AttributeError(f"module 'warpvol.march' has no attribute {name!r}")


__all__ = ["BLENDINGS", "BLEND_MODES", "GRADIENT_NOISE", "INTERPOLATIONS", "MAX_ISOVALUES", "SKIPS",
           "SKIP_MODES", "BlendMode", "PropertyParams", "RayParams", "RenderConfig", "ShadeParams", "SkipMode",
           "built_configs", "get_kernel", "jitter_offsets", "launch_dim"]
