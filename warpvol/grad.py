"""``render_grad``: one entry point for gradients, and the table of what supports which.

Supported today (docs/drr.md):

=================  ==========================================  ==================================
renderer           differentiable w.r.t.                        how
=================  ==========================================  ==================================
:class:`DRR`       ``"pose"`` (6 DoF, or dL/dR and dL/dt),      hand-written adjoint kernels that
                   ``"volume"`` (mu voxel values)               re-march each ray; O(pixels) memory
:class:`Renderer`  nothing yet                                  refused with an error
=================  ==========================================  ==================================

The generic :class:`~warpvol.Renderer` (composite, MIP, isosurface, ... on the texture or the
exact path) has no adjoint: a ``wp.Tape`` over its march would be silently wrong (Warp does not
replay dynamic loops), so asking for its gradient raises instead.
"""

from __future__ import annotations

from .drr import DRR, WRT

#: What each renderer can differentiate.
GRADIENTS = {"DRR": WRT}


def render_grad(renderer, cameras, grad_image, wrt=("pose",), **kwargs) -> dict:
    """dL/d(what ``wrt`` names) from dL/d(image) for a render of ``cameras``.

    ``renderer`` is a :class:`~warpvol.DRR` (see :meth:`DRR.backward` for the arguments and the
    returned dict). Anything else raises ``NotImplementedError`` naming what is supported.
    """
    if isinstance(renderer, DRR):
        return renderer.backward(cameras, grad_image, wrt=wrt, **kwargs)
    blending = getattr(getattr(renderer, "settings", None), "blending", None)
    what = f"a {type(renderer).__name__}" + (f" (blending={blending!r})" if blending else "")
    raise NotImplementedError(
        f"no gradients for {what}: only warpvol.DRR renders are differentiable (w.r.t. "
        f"{', '.join(WRT)}); composite DVR gradients w.r.t. transfer-function control points are not "
        "implemented, and a wp.Tape over the march would give wrong gradients (Warp does not replay its "
        "dynamic loop). Render a DRR with warpvol.DRR(volume) and warpvol.DetectorCamera instead")
