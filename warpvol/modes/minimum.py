"""``minimum``: minimum-intensity projection through the transfer function (the mirror of
:mod:`.maximum`, whose code it shares)."""

from ..skipmaps.occupancy import MINIMUM_RULE
from .maximum import extreme_build, extreme_reference
from .registry import BlendMode, register_blend

MODE = register_blend(BlendMode("minimum", extreme_build(False), extreme_reference(False), occupancy=MINIMUM_RULE,
                                pyvista="minimum", pyvista_same=True, code_path="minimum projection",
                                channels=True))
