"""The adjoint skeleton: the forward's twin, re-marching its lattice for the gradients.

One kernel per (:class:`~warpvol.march.config.RenderConfig`, ``wrt``). It sets up each ray with
the forward's ray set-up (:func:`~warpvol.march.kernel.ray_parts`), walks the same lattice with
the same skip mode (:func:`~warpvol.march.kernel.skip_parts`), samples through the same float32
operations, and per sample calls the blend mode's adjoint functions
(:class:`~warpvol.modes.registry.AdjointFuncs`): the mode says dL/d(value) and adds its own
gradients (a table's); the skeleton chains dL/d(value) to the voxels (``"volume"``, trilinear
weights) and to the pose (``"pose"``, through the trilinear gradient and the ray kind's frame:
:data:`POSES`). Nothing is stored per sample: memory is the gradients' own.

No ``wp.Tape``: Warp's tape does not replay dynamic loops (Warp's differentiability guide,
"Dynamic loops"), and the march is one.
"""

# No ``from __future__ import annotations``: Warp reads the annotations of the closures below.

from dataclasses import dataclass

import warp as wp

from ..frame import pixel_type
from .config import RenderConfig
from .derivatives import scatter_trilinear, trilinear_gradient
from .detector import DetectorParams, detector_ray
from .kernel import KERNEL_OPTIONS, ray_parts, sampling_parts, skip_parts, tile_pixel
from .params import PropertyParams, RayParams
from .rays import pixel_plane

#: What an adjoint kernel can differentiate: the transfer function's table, the voxels, the pose.
WRT = ("tf", "volume", "pose")


@dataclass(frozen=True)
class Pose:
    """How a ray kind's pose gradient accumulates, per ray: ``state`` (a ``wp.struct``),
    ``init(r, c, rp, t_first) -> State``, ``add(st, gw, i, tau) -> State`` (``gw``: dL/dx of the
    sample at lattice index ``i``, ``tau`` mm along the ray, world units) and ``write(st,
    grad_pose, k)`` (atomic adds into row ``k``)."""

    state: type
    init: object
    add: object
    write: object


@wp.struct
class CameraPose:
    """A :class:`~warpvol.Camera`'s rigid motion (``move_camera``): rotation vector, translation."""

    omega: wp.vec3
    t: wp.vec3
    base: wp.vec3d  # the sample's offset from the eye is base + dworld * tau (world mm)
    dworld: wp.vec3d


@wp.func
def _camera_init(r: int, c: int, rp: RayParams, t_first: wp.float64) -> CameraPose:
    st = CameraPose()
    plane = pixel_plane(r, c, rp)  # the ray ray_world makes: its offset from the eye and direction
    st.dworld = rp.forward
    st.base = plane
    if rp.parallel == 0:
        st.dworld = wp.normalize(plane)
        st.base = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    return st


@wp.func
def _camera_add(st: CameraPose, gw: wp.vec3, i: int, tau: wp.float64) -> CameraPose:
    rel = wp.vec3(st.base + st.dworld * tau)
    st.t = st.t + gw
    st.omega = st.omega + wp.cross(rel, gw)
    return st


@wp.func
def _camera_write(st: CameraPose, grad_pose: wp.array2d(dtype=wp.float64), k: int):
    for q in range(3):
        wp.atomic_add(grad_pose, k, q, wp.float64(st.omega[q]))
        wp.atomic_add(grad_pose, k, 3 + q, wp.float64(st.t[q]))


@wp.struct
class DetectorPose:
    """A :class:`~warpvol.DetectorCamera`'s pose (camera → world ``x = R c + t``): dL/dR, dL/dt."""

    R: wp.mat33
    t: wp.vec3
    c0: wp.vec3  # the sample in camera coordinates about the pivot: c0 + cstep * i
    cstep: wp.vec3


@wp.func
def _detector_init(r: int, c: int, dp: DetectorParams, t_first: wp.float64) -> DetectorPose:
    st = DetectorPose()
    oc, dc, t_end = detector_ray(r, c, dp)
    st.c0 = wp.vec3(oc + dc * t_first)
    st.cstep = wp.vec3(dc * dp.step)
    return st


@wp.func
def _detector_add(st: DetectorPose, gw: wp.vec3, i: int, tau: wp.float64) -> DetectorPose:
    st.t = st.t + gw
    st.R = st.R + wp.outer(gw, st.c0 + st.cstep * float(i))
    return st


@wp.func
def _detector_write(st: DetectorPose, grad_pose: wp.array2d(dtype=wp.float64), k: int):
    for q in range(3):
        for s in range(3):
            wp.atomic_add(grad_pose, k, 3 * q + s, wp.float64(st.R[q, s]))
        wp.atomic_add(grad_pose, k, 9 + q, wp.float64(st.t[q]))


#: The pose gradient of each ray kind: a camera's (6 per view: rotation vector, translation) and a
#: detector's (12 per view: dL/dR row-major, then dL/dt).
POSES = {"camera": Pose(CameraPose, _camera_init, _camera_add, _camera_write),
         "detector": Pose(DetectorPose, _detector_init, _detector_add, _detector_write)}

_KERNELS: dict = {}


def adjoint_kernel(cfg: RenderConfig, wrt) -> wp.Kernel:
    """The adjoint of ``cfg``'s forward for the gradients ``wrt`` (cached). Launched over
    :func:`~warpvol.march.kernel.launch_dim` of the image, with ``(vol, rays, pp, maps, lut,
    image, grad_image, grad_lut, grad_volume, grad_pose)``: the forward's arguments, its image
    and dL/d(image), and the gradients to add into (None for those not asked)."""
    wrt = frozenset((wrt,) if isinstance(wrt, str) else wrt)
    bad = sorted(wrt - set(WRT))
    if bad or not wrt:
        raise ValueError(f"wrt must name one or more of {', '.join(WRT)}, got {sorted(wrt)!r}")
    if cfg.mode.adjoint is None:
        raise NotImplementedError(f"blending={cfg.blending!r} has no adjoint")
    if cfg.skip != "none" and wrt & {"tf", "volume"}:
        raise ValueError(f"table and voxel gradients reach samples in empty blocks (skip={cfg.skip!r}): march it "
                         "without skipping (skip='none')")
    if cfg.interpolation != "exact" and wrt & {"volume", "pose"}:
        raise ValueError("voxel and pose gradients need the exact (float32 trilinear) path")
    key = (cfg, wrt)
    if key not in _KERNELS:
        _KERNELS[key] = _make(cfg, wrt)
    return _KERNELS[key]


def _make(cfg: RenderConfig, wrt: frozenset) -> wp.Kernel:
    parts = sampling_parts(cfg)
    VolT, value = parts.VolT, parts.value
    blend = cfg.mode
    af = blend.adjoint(parts, wrt)
    sk = skip_parts(cfg, blend.inspects_empty)
    MapsT = sk.MapsT
    RaysT, setup = ray_parts(cfg)
    pose = POSES[cfg.rays]
    batched, stops = cfg.batched, cfg.early_termination
    wrt_volume, wrt_pose = "volume" in wrt, "pose" in wrt
    pixel = pixel_type(cfg.pixel)
    ImgT = wp.array3d(dtype=pixel) if batched else wp.array2d(dtype=pixel)

    @wp.kernel(enable_backward=False, module="unique", **KERNEL_OPTIONS)
    def adjoint(vol: VolT, rays: RaysT, pp: PropertyParams, maps: MapsT, lut: wp.array(dtype=wp.vec4),
                image: ImgT, grad_image: ImgT, grad_lut: wp.array(dtype=wp.vec4),
                grad_volume: wp.array3d(dtype=wp.float32), grad_pose: wp.array2d(dtype=wp.float64)):
        if wp.static(batched):
            k, tile, lane = wp.tid()
            rp = rays[k]
        else:
            tile, lane = wp.tid()
            k = int(0)
            rp = rays
        W = image.shape[wp.static(2 if batched else 1)]
        r, c = tile_pixel(tile, lane, W)
        if r >= image.shape[wp.static(1 if batched else 0)] or c >= W:
            return
        if wp.static(batched):
            st = wp.static(af.init)(image[k, r, c], grad_image[k, r, c], pp)
        else:
            st = wp.static(af.init)(image[r, c], grad_image[r, c], pp)
        if st.live == 0:
            return  # no gradient flows through this pixel: no march
        p0, dstep, n, view, t_first = wp.static(setup)(r, c, rp, wp.float64(0.0))
        ps = wp.static(pose.init)(r, c, rp, t_first)
        # the forward's range and jumps (the same skip mode's start and lookup)
        ctx, inv, i, i_end = wp.static(sk.start)(maps, p0, dstep, n, 0)
        next_lookup = int(0)
        while i < i_end:
            p = p0 + dstep * float(i)
            if wp.static(sk.lookups):
                if i >= next_lookup:
                    jump, next_lookup = wp.static(sk.lookup)(maps, p, dstep, inv, ctx, i)
                    if jump != 0:
                        i = i + jump
                        continue
            v = value(vol, p, pp)
            st = wp.static(af.sample)(st, v, p, pp, lut, grad_lut)
            if wp.static(wrt_volume):
                if st.dv != 0.0:
                    scatter_trilinear(grad_volume, p, st.dv)
            if wp.static(wrt_pose):
                gw = pp.grad_w * trilinear_gradient(vol, p) * st.dv  # dL/dx, world, per mm
                ps = wp.static(pose.add)(ps, gw, i, t_first + wp.float64(i) * rp.step)
            if wp.static(stops):
                if st.done != 0:
                    break  # where the forward stopped: the gradient of the image it made
            i += 1
        if wp.static(wrt_pose):
            wp.static(pose.write)(ps, grad_pose, k)

    return adjoint
