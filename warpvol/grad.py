"""``render_grad``: one entry point for gradients, and the table of what supports which.

Supported today (docs/drr.md):

====================================  ==========================================  ============================
renderer                              differentiable w.r.t.                        how
====================================  ==========================================  ============================
:class:`DRR`                          ``"pose"`` (6 DoF, or dL/dR and dL/dt),      adjoint kernels that
                                      ``"volume"`` (mu voxel values)               re-march each ray
:class:`Renderer`, ``composite``,     ``"tf"`` (colour and opacity values at the   adjoint kernel that re-marches
``interpolation="exact"``, no         control points, and the table),              and inverts the blend front to
shading / gradient opacity / jitter   ``"volume"`` (voxel values), ``"pose"``      back (:mod:`warpvol.dvr_grad`)
:class:`Renderer`, ``composite``,     ``"tf"`` only                                the same, on the texture
``interpolation="texture"``
:class:`Renderer`, other blendings    nothing                                      refused with an error
====================================  ==========================================  ============================

Every path has O(pixels) memory (plus the table and the volume gradient when asked). A
``wp.Tape`` over the generic march would be silently wrong (Warp does not replay dynamic loops),
so whatever is not in the table raises instead.
"""

from __future__ import annotations

from .drr import DRR
from .drr import WRT as DRR_WRT
from .dvr_grad import WRT as COMPOSITE_WRT
from .dvr_grad import composite_backward
from .renderer import Renderer

#: What each renderer can differentiate.
GRADIENTS = {"DRR": DRR_WRT, "Renderer(blending='composite')": COMPOSITE_WRT}


def render_grad(renderer, cameras, grad_image, wrt=("pose",), **kwargs) -> dict:
    """dL/d(what ``wrt`` names) from dL/d(image) for a render of ``cameras``.

    ``renderer`` is a :class:`~warpvol.DRR` (see :meth:`DRR.backward` for the arguments and the
    returned dict) or a composite :class:`~warpvol.Renderer` (one :class:`~warpvol.Camera`;
    see :func:`warpvol.dvr_grad.composite_backward`). Anything else raises
    ``NotImplementedError`` naming what is supported.
    """
    if isinstance(renderer, DRR):
        return renderer.backward(cameras, grad_image, wrt=wrt, **kwargs)
    if isinstance(renderer, Renderer):
        return composite_backward(renderer, cameras, grad_image, wrt=wrt, **kwargs)
    raise NotImplementedError(
        f"no gradients for a {type(renderer).__name__}: differentiable are warpvol.DRR (w.r.t. "
        f"{', '.join(DRR_WRT)}) and a composite warpvol.Renderer (w.r.t. {', '.join(COMPOSITE_WRT)})")
