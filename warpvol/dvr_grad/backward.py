"""Host side of the composite DVR gradients: validation, the launch and the chain to control points."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..camera import Camera
from ..march.adjoint import WRT, adjoint_kernel
from ..march.config import RenderConfig
from ..march.kernel import launch_dim
from ..march.params import ray_params
from .transfer_grad import control_point_gradient


def check_settings(s, wrt) -> None:
    """ValueError naming the setting a composite gradient cannot go through, and the fix."""
    if s.blending != "composite":
        raise NotImplementedError(
            f"gradients of blending={s.blending!r} are not implemented; composite DVR (blending='composite') "
            "is differentiable w.r.t. tf, volume and pose, and warpvol.DRR renders w.r.t. pose and volume")
    if s.resolved_shade:
        raise ValueError("the composite gradient has no adjoint for shading: render with shade=False")
    if s.gradient_opacity is not None:
        raise ValueError("the composite gradient has no adjoint for gradient opacity: render with "
                         "gradient_opacity=None")
    if s.jitter:
        raise ValueError("the composite gradient marches the unjittered lattice: render with jitter=False")
    if s.pixel != "float32":
        raise ValueError(f"gradients need float32 frames (pixel='float32'), got pixel={s.pixel!r}")
    if s.meshes:
        raise ValueError("the composite gradient has no adjoint for meshes (their colour lies under the volume's "
                         "pixel): render the gradient's frames with meshes=()")
    if s.interpolation != "exact" and ("volume" in wrt or "pose" in wrt):
        raise ValueError(
            f"gradients w.r.t. {' and '.join(w for w in wrt if w != 'tf')} go through the exact float32 trilinear "
            f"path only (its derivative is what the adjoint computes; texture filtering is not differentiated): "
            f"render with interpolation='exact' (this frame has interpolation={s.interpolation!r})")


def _device_image(a, shape, name, device):
    """A (H, W) vec4 device array from NumPy (H, W, 4) or a device array, checked."""
    if isinstance(a, wp.array):
        if a.shape != shape or a.dtype != wp.vec4:
            raise ValueError(f"{name} must be a {shape} wp.vec4 array, got {a.dtype.__name__} {a.shape}")
        return a
    a = np.asarray(a, dtype=np.float32)
    if a.shape != (*shape, 4) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {(*shape, 4)} finite numbers (dL/d premultiplied RGBA), got shape "
                         f"{a.shape}" + ("" if a.shape != (*shape, 4) else " with NaN or infinite values"))
    return wp.array(np.ascontiguousarray(a), dtype=wp.vec4, device=device)


def composite_backward(renderer, camera: Camera | None, grad_image, *, wrt=("tf",), image=None, settings=None,
                       **kwargs) -> dict:
    """Gradients of a loss L of a composite render, given dL/d(image), by the adjoint kernel.

    Args:
        renderer: The :class:`~warpvol.Renderer` of the forward render.
        camera: Its :class:`~warpvol.Camera` (the orbit of the volume when None, as ``render``).
        grad_image: dL/d(image), (H, W, 4) for the premultiplied float32 RGBA frame: NumPy or a
            (H, W) ``wp.vec4`` device array.
        wrt: Any of ``"tf"`` (the transfer function's colour and opacity values at its control
            points, and its table), ``"volume"`` (the voxel values, data units) and ``"pose"``
            (``(wx, wy, wz, tx, ty, tz)`` of :func:`~warpvol.dvr_grad.move_camera`).
        image: The forward frame (H, W, 4) or its device array; rendered again when omitted.
        settings, **kwargs: The forward's settings, as :meth:`Renderer.render`.

    Returns:
        A dict with, per what was asked: ``"color"`` (Kc, 3) and ``"opacity"`` (Ko,) dL/d(control
        point values) and ``"lut"`` (LUT_SIZE, 4) dL/d(table); ``"volume"`` (nz, ny, nx) float32;
        ``"pose"`` (6,) float64.

    Early termination: the adjoint stops at the sample where the forward stopped (its float32
    operations are the same), so it is the gradient of the image the forward made, with the
    truncation point held fixed; samples behind it get none. ``early_termination=None`` gives
    the gradient of the whole ray. Skipping: table and voxel gradients march every sample (a
    change can make an empty block visible; a transparent table entry gets the one-sided
    derivative towards opacity); a pose-only gradient skips as the forward does (the samples
    skipped have no opacity, so they add exactly nothing).

    Memory: the upstream gradient and the forward image (O(pixels)), the table gradient, the
    volume gradient when asked (O(volume)) and 6 float64; nothing grows with the samples.
    """
    wrt = (wrt,) if isinstance(wrt, str) else tuple(wrt)
    bad = [w for w in wrt if w not in WRT]
    if bad or not wrt:
        raise ValueError(f"wrt must name one or more of {', '.join(WRT)}, got {wrt!r}")
    s = renderer.frame_settings(settings, **kwargs)
    check_settings(s, wrt)
    cfg = s.config()
    if renderer.config(s) != cfg:  # the renderer's label map or channels ride in its frames
        raise ValueError("the composite gradient has no adjoint for label maps or channels: differentiate a "
                         "Renderer of the volume alone")
    cam = Camera.orbit(renderer.volume) if camera is None else camera
    if not isinstance(cam, Camera):
        raise TypeError(f"camera must be a warpvol.Camera, got {type(cam).__name__}")
    step = renderer.checked_step(s)
    shape = (s.height, s.width)
    dev = renderer.device
    g = _device_image(grad_image, shape, "grad_image", dev)
    if image is None:
        image = renderer.render_device(cam, s).image
    img = _device_image(image, shape, "image", dev)
    want_tf, want_vol, want_pose = "tf" in wrt, "volume" in wrt, "pose" in wrt
    skip = cfg.skip if not (want_tf or want_vol) else "none"
    # The adjoint of what check_settings lets through: the table's colour and opacity, unshaded, on
    # the rays the forward marched (clip planes and the crop box cut them as they cut the forward's).
    kern = adjoint_kernel(RenderConfig(blending="composite", interpolation=cfg.interpolation, skip=skip,
                                       early_termination=cfg.early_termination, clip_planes=cfg.clip_planes,
                                       crop_box=cfg.crop_box), wrt)
    grad_lut = wp.zeros(renderer.lut.shape[0], dtype=wp.vec4, device=dev) if want_tf else None
    grad_vol = wp.zeros(renderer.volume.shape, dtype=wp.float32, device=dev) if want_vol else None
    grad_pose = wp.zeros((1, 6), dtype=wp.float64, device=dev) if want_pose else None
    with renderer.lock:  # the LUT, skip maps and property struct of one transfer function
        pp = renderer.property_struct(s, step)
        maps = renderer.skip_maps(s, skip)
        vol = renderer.texture if cfg.interpolation == "texture" else renderer.values
        rp = ray_params(cam, s.width, s.height, renderer.geometry, step, s.seed, s.max_samples, clip=s.clipping)
        tf = renderer.tf
        wp.launch(kern, dim=launch_dim(shape),
                  inputs=[vol, rp, pp, maps, renderer.lut, img, g, grad_lut, grad_vol, grad_pose], device=dev)
    out = {}
    if want_tf:
        out["lut"] = grad_lut.numpy().astype(np.float64)
        out.update(control_point_gradient(tf, out["lut"]))
    if want_vol:
        out["volume"] = grad_vol.numpy()
    if want_pose:
        out["pose"] = grad_pose.numpy()[0]
    return out
