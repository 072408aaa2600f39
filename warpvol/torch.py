"""PyTorch wrappers of the DRR kernels (optional extra ``warpvol[torch]``; the core never imports torch).

* :func:`drr` — a ``torch.autograd.Function``: images (N, H, W) from a pose (R (N, 3, 3), t (N, 3)
  camera → world, any rotation parameterisation upstream) and optionally a mu volume; backward
  runs warpvol's adjoint kernels (memory O(pixels), and O(volume) for a volume gradient), never
  torch autograd over samples.
* :func:`composite_tf` — a ``torch.autograd.Function``: a composite DVR frame (H, W, 4) from the
  colour (Kc, 3) and opacity (Ko,) values at a transfer function's control points; backward runs
  the composite adjoint kernel (:mod:`warpvol.dvr_grad`). Frames cross through the host.
* :class:`DRR` — a ``torch.nn.Module`` shaped like DiffDRR's: ``DRR(volume, sdd, height, delx,
  width, dely, x0, y0)``, called as ``drr(rotations, translations, parameterization=
  "euler_angles", convention="ZXY")``, returning (N, 1, H, W).

Tensors cross to Warp without copies (``wp.from_torch``); the DRR and the tensors must be on the
same device (``"cpu"`` or ``"cuda:k"``). Poses are read to the host (12 numbers a view) to fill
the kernels' parameters.
"""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from .drr import DRR as _DRR
from .drr import DetectorCamera
from .drr.diffdrr import frame_matrix, from_diffdrr

__all__ = ["DRR", "composite_tf", "drr", "euler_zxy"]


def euler_zxy(rotations: torch.Tensor) -> torch.Tensor:
    """(N, 3) angles (rz, rx, ry) in radians → (N, 3, 3) ``Rz @ Rx @ Ry`` (differentiable)."""
    a, b, c = rotations.unbind(-1)
    one, zero = torch.ones_like(a), torch.zeros_like(a)

    def m(rows):
        return torch.stack([torch.stack(r, -1) for r in rows], -2)

    Rz = m([[a.cos(), -a.sin(), zero], [a.sin(), a.cos(), zero], [zero, zero, one]])
    Rx = m([[one, zero, zero], [zero, b.cos(), -b.sin()], [zero, b.sin(), b.cos()]])
    Ry = m([[c.cos(), zero, c.sin()], [zero, one, zero], [-c.sin(), zero, c.cos()]])
    return Rz @ Rx @ Ry


def _wp(tensor: torch.Tensor) -> wp.array:
    """The tensor's memory as a Warp array (no copy, no Warp-side gradient)."""
    return wp.from_torch(tensor.detach(), requires_grad=False)


def _wp_device(renderer: _DRR, tensor: torch.Tensor):
    dev = wp.device_from_torch(tensor.device)
    if dev != renderer.device:
        raise ValueError(f"tensors on {tensor.device} but the DRR is on {renderer.device}: make both the same "
                         "device (DRR(..., device=...) or tensor.to(...))")
    return dev


class _DRRFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, renderer, cameras, R, t, mu):
        cams = [cameras] if isinstance(cameras, DetectorCamera) else list(cameras)
        if R.shape != (len(cams), 3, 3) or t.shape != (len(cams), 3):
            raise ValueError(f"R must be ({len(cams)}, 3, 3) and t ({len(cams)}, 3) for {len(cams)} cameras, got "
                             f"{tuple(R.shape)} and {tuple(t.shape)}")
        _wp_device(renderer, R)
        if mu is not None:
            renderer.set_mu(_wp(mu.detach().contiguous().float()))
        views = renderer.views(cams, R.detach().double().cpu().numpy(), t.detach().double().cpu().numpy())
        shape = (len(cams), cams[0].height, cams[0].width)
        out = torch.empty(shape, dtype=torch.float32, device=R.device)
        renderer.render_device(cams, out=_wp(out), R=R.detach().double().cpu().numpy(),
                               t=t.detach().double().cpu().numpy())
        ctx.renderer, ctx.views, ctx.shape = renderer, views, shape
        ctx.pose_grad = R.requires_grad or t.requires_grad
        ctx.save_for_backward(out, mu if mu is not None else torch.empty(0), R)
        ctx.has_mu = mu is not None
        return out

    @staticmethod
    def backward(ctx, grad_out):
        out, mu, R = ctx.saved_tensors
        renderer = ctx.renderer
        if ctx.has_mu:  # the volume the forward saw (a later forward may have swapped it)
            renderer.set_mu(_wp(mu.detach().contiguous().float()))
        g = grad_out.contiguous().float()
        gpose = torch.zeros((ctx.shape[0], 12), dtype=torch.float64, device=g.device) if ctx.pose_grad else None
        gvol = None
        if ctx.has_mu and ctx.needs_input_grad[4]:
            gvol = torch.zeros(renderer.mu.shape, dtype=torch.float32, device=g.device)
        renderer.backward_device(ctx.views, ctx.shape, _wp(g), _wp(out),
                                 grad_pose=None if gpose is None else _wp(gpose),
                                 grad_volume=None if gvol is None else _wp(gvol))
        gR = gt = None
        if gpose is not None:
            gR = gpose[:, :9].reshape(-1, 3, 3).to(R.dtype)
            gt = gpose[:, 9:].to(R.dtype)
        if gvol is not None and mu.dtype != torch.float32:
            gvol = gvol.to(mu.dtype)
        return None, None, gR, gt, gvol


def drr(renderer: _DRR, cameras, R: torch.Tensor, t: torch.Tensor, mu: torch.Tensor | None = None) -> torch.Tensor:
    """(N, H, W) DRRs of ``renderer``'s volume (or of ``mu``, 1/mm) for ``cameras`` (their detector
    and pivot) at poses ``x_world = R (x_cam - pivot e_z) + t``; differentiable in R, t and mu."""
    return _DRRFunction.apply(renderer, cameras, R, t, mu)


class DRR(torch.nn.Module):
    """A DiffDRR-shaped module on warpvol's kernels.

    Args:
        volume: A :class:`warpvol.Volume` (or a path or array; HU unless ``units="mu"``).
        sdd, height, delx, width, dely, x0, y0: As :class:`warpvol.DetectorCamera` (DiffDRR's names).
        parallel, pivot: As :class:`warpvol.DetectorCamera`.
        frame: ``"warpvol"`` (default): poses as :class:`warpvol.DetectorCamera` takes them
            (``x = R (p - pivot e_z) + t``, rows towards camera +y). ``"diffdrr"``: the same
            numbers as DiffDRR's ``DRR(...)`` with those arguments takes, and the same picture
            (:func:`warpvol.drr.from_diffdrr`: ``x = R (A p + t)`` about DiffDRR's origin, the
            volume's centre; ``x0``, ``y0`` and the pixel axes as DiffDRR has them).
        orientation, reverse_x_axis: With ``frame="diffdrr"``: DiffDRR's ``read(...,
            orientation=)`` and ``DRR(..., reverse_x_axis=)``.
        **kwargs: For :class:`warpvol.DRR` (``units``, ``mu_water``, ``step``, ``skip``,
            ``output``, ``device``, ``spacing``, ...).

    Call: ``drr(rotations, translations, parameterization="euler_angles", convention="ZXY")``
    with (N, 3) tensors (radians, mm), or ``parameterization="matrix"`` with (N, 3, 3)
    rotations; returns (N, 1, H, W). ``mu=`` renders another attenuation volume (1/mm) of the
    same grid, differentiably (tomography).
    """

    def __init__(self, volume, sdd: float, height: int, delx: float, width: int | None = None,
                 dely: float | None = None, x0: float = 0.0, y0: float = 0.0, parallel: bool = False,
                 pivot: float = 0.0, frame: str = "warpvol", orientation="AP", reverse_x_axis: bool = True,
                 **kwargs):
        super().__init__()
        if frame not in ("warpvol", "diffdrr"):
            raise ValueError(f"frame must be 'warpvol' or 'diffdrr', got {frame!r}")
        self.renderer = _DRR(volume, **kwargs)
        self.frame, self._frame, self._center = frame, None, None
        if frame == "diffdrr":
            if pivot != 0.0 or parallel:
                raise ValueError("frame='diffdrr' has DiffDRR's cone beam and pose about the source: leave pivot=0 "
                                 "and parallel=False (or use frame='warpvol')")
            cam = from_diffdrr((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), sdd=sdd, height=height, delx=delx, width=width,
                               dely=dely, x0=x0, y0=y0, orientation=orientation, reverse_x_axis=reverse_x_axis)
            x0, y0 = cam.x0, cam.y0
            self._frame = torch.from_numpy(frame_matrix(orientation, reverse_x_axis))
            self._center = torch.from_numpy(np.asarray(self.renderer.volume.center, dtype=np.float64))
        self.camera = DetectorCamera(sdd=sdd, height=height, delx=delx, width=width, dely=dely, x0=x0, y0=y0,
                                     parallel=parallel, pivot=pivot)

    def forward(self, rotations: torch.Tensor, translations: torch.Tensor, parameterization: str = "euler_angles",
                convention: str = "ZXY", mu: torch.Tensor | None = None) -> torch.Tensor:
        if parameterization == "euler_angles":
            if convention != "ZXY":
                raise ValueError(f"convention must be 'ZXY' (the one warpvol implements), got {convention!r}")
            R = euler_zxy(rotations.reshape(-1, 3))
        elif parameterization == "matrix":
            R = rotations.reshape(-1, 3, 3)
        else:
            raise ValueError(f"parameterization must be 'euler_angles' or 'matrix', got {parameterization!r}")
        t = translations.reshape(-1, 3)
        if t.shape[0] != R.shape[0]:
            raise ValueError(f"{R.shape[0]} rotations but {t.shape[0]} translations")
        if self._frame is not None:  # DiffDRR's x = R (A M q + t) + centre, warpvol's q: R_w = R A M, t_w = R t + c
            t = (R @ t.to(R.dtype).unsqueeze(-1)).squeeze(-1) + self._center.to(R)
            R = R @ self._frame.to(R)
        cams = [self.camera] * R.shape[0]
        return drr(self.renderer, cams, R, t.to(R.dtype), mu).unsqueeze(1)




class _CompositeTF(torch.autograd.Function):
    @staticmethod
    def forward(ctx, renderer, camera, base, colors, opacities, settings):
        from .dvr_grad import with_values  # noqa: PLC0415

        tf = with_values(base, colors=colors.detach().double().cpu().numpy(),
                         opacities=opacities.detach().double().cpu().numpy())
        renderer.set_transfer_function(tf)
        img = renderer.render(camera, **settings)
        ctx.renderer, ctx.camera, ctx.tf, ctx.settings, ctx.image = renderer, camera, tf, settings, img
        return torch.from_numpy(img).to(colors.device)

    @staticmethod
    def backward(ctx, grad_out):
        from .dvr_grad import composite_backward  # noqa: PLC0415

        r = ctx.renderer
        if r.tf is not ctx.tf:  # the table the forward used (a later forward may have swapped it)
            r.set_transfer_function(ctx.tf)
        g = composite_backward(r, ctx.camera, grad_out.detach().float().cpu().numpy(), wrt="tf", image=ctx.image,
                               **ctx.settings)
        dev = grad_out.device
        return (None, None, None, torch.from_numpy(g["color"]).to(dev), torch.from_numpy(g["opacity"]).to(dev),
                None)


def composite_tf(renderer, camera, colors: torch.Tensor, opacities: torch.Tensor, base=None,
                 **settings) -> torch.Tensor:
    """A composite frame (H, W, 4, float32 premultiplied RGBA) of ``renderer`` through ``camera``
    with the transfer function ``base`` (the renderer's when None) given new colour (Kc, 3) and
    opacity (Ko,) values at its control points (in [0, 1]); differentiable in both. ``settings``
    as :meth:`warpvol.Renderer.render`. The renderer is left with the new transfer function."""
    base = renderer.tf if base is None else base
    if tuple(colors.shape) != base.colors.shape or tuple(opacities.shape) != base.opacities.shape:
        raise ValueError(f"colors must be {base.colors.shape} and opacities {base.opacities.shape} (the control "
                         f"points of {base.name!r}), got {tuple(colors.shape)} and {tuple(opacities.shape)}")
    return _CompositeTF.apply(renderer, camera, base, colors, opacities, settings)
