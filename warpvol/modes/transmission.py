"""DRR mode ``transmission``: Beer-Lambert's ``exp(-I)`` of the line integral ``I`` (a unit
source), with its adjoint; the line integral's code (:mod:`.line_integral`) with that last step."""

from .line_integral import drr_mode
from .registry import register_blend

MODE = register_blend(drr_mode("transmission", transmission=True))
