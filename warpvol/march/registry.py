"""Moved to :mod:`warpvol.modes.registry` in 0.3 (a mode is one file in :mod:`warpvol.modes`);
this alias goes in 0.4."""

from ..modes.registry import *  # noqa: F401, F403
from ..modes.registry import BLEND_MODES, INTERPOLATIONS, MAP_BUILDERS, SKIP_MODES  # noqa: F401
