"""Differentiable digitally reconstructed radiographs (DRR): :class:`DetectorCamera`, :class:`DRR`.

See docs/drr.md: the geometry, mu from HU, and which gradients each path supports.
"""

from .camera import CONVENTIONS, DetectorCamera, euler_derivatives, euler_matrix
from .diffdrr import from_diffdrr, matrix_to_zxy
from .renderer import DRR, MU_WATER, OUTPUTS, WRT, hu_to_mu

__all__ = ["CONVENTIONS", "DRR", "MU_WATER", "OUTPUTS", "WRT", "DetectorCamera", "euler_derivatives", "euler_matrix",
           "from_diffdrr", "hu_to_mu", "matrix_to_zxy"]
