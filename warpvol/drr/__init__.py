"""Differentiable digitally reconstructed radiographs (DRR): :class:`DetectorCamera`, :class:`DRR`.

See docs/drr.md: the geometry, mu from HU, and which gradients each path supports.
"""

from .camera import CONVENTIONS, DetectorCamera, euler_derivatives, euler_matrix
from .renderer import DRR, MU_WATER, OUTPUTS, WRT, hu_to_mu

__all__ = ["CONVENTIONS", "DRR", "MU_WATER", "OUTPUTS", "WRT", "DetectorCamera", "euler_derivatives", "euler_matrix",
           "hu_to_mu"]
