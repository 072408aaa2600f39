"""Per-frame kernel parameters (``wp.struct``\\ s) and the host code that fills them.

Everything here is computed on the host once per change, not once per frame: the renderer
caches the structs and rebuilds one only when what it depends on changed.
"""

from __future__ import annotations

import warp as wp

from ..conventions import MAX_ISOVALUES
from .scene_fields import CLIP_FIELDS, MESH_FIELDS, fill_clip


@wp.struct
class RayParams:
    """Ray generation and clipping, float64 (see :meth:`warpvol.Camera.kernel_params`)."""

    eye: wp.vec3d
    du: wp.vec3d
    dv: wp.vec3d
    corner: wp.vec3d
    forward: wp.vec3d
    parallel: int
    w2i: wp.mat33d  # world → index, linear part
    origin: wp.vec3d  # world position of voxel (0, 0, 0)
    box_lo: wp.vec3d  # index-space box
    box_hi: wp.vec3d
    step: wp.float64  # mm
    seed: int
    max_samples: int
    # Clip planes, crop box and meshes (march/scene_fields.py): read only by kernels that use them.
    __annotations__.update(CLIP_FIELDS)
    __annotations__.update(MESH_FIELDS)


@wp.struct
class PropertyParams:
    """How samples become colour: VTK's volume property and what goes with it, float32.

    The transfer function's table position (``lut_lo``, ``lut_scale``) and opacity correction,
    lighting, gradient opacity, isovalues, the projections' value window and early termination
    (all from :class:`warpvol.settings.Appearance`), plus the volume's own gradient map and
    texture scale and the background uint8 frames are composited on. One struct per
    (appearance, step, transfer function); the camera lives in :class:`RayParams`.
    """

    grad_w: wp.mat33  # index-space gradient → world-space gradient (w2i transposed)
    light: wp.vec3  # unit vector towards the light; ignored when headlight
    headlight: int
    ambient: float
    diffuse: float
    specular: float
    specular_power: float
    lut_lo: float
    lut_scale: float  # (LUT_SIZE - 1) / (hi - lo)
    opacity_exponent: float  # step / opacity_unit_distance
    ert: float  # early-termination opacity
    win_lo: float  # value window for maximum / minimum / average / additive
    win_hi: float
    grad_lo: float  # gradient-opacity ramp, data units per mm
    grad_hi: float
    isovalues: wp.vec4
    n_iso: int
    vscale: float  # texture reads of normalised integers → data units
    background: wp.vec3  # uint8 output: composited on this colour
    has_background: int  # 0: premultiplied RGBA8


#: The name before 0.3 (it holds far more than shading); removed in 0.4.
ShadeParams = PropertyParams


def ray_params(camera, width: int, height: int, geometry, step: float, seed: int, max_samples: int,
               rp: RayParams | None = None, clip=((), None)) -> RayParams:
    """Fill a RayParams for ``camera``; ``geometry`` is the renderer's per-volume (w2i, origin, box).

    Passing the ``rp`` of the previous frame with the same step, seed and sample cap refills only
    the camera's fields (host time per frame counts at hundreds of frames per second); a launch
    copies its arguments, so refilling after a launch never changes a frame in flight. ``clip``:
    the settings' ``(clip_planes, crop_box)``.
    """
    if rp is None or rp._frame_key != (id(geometry), step, seed, max_samples, clip):
        rp = RayParams()
        rp.w2i, rp.origin, (rp.box_lo, rp.box_hi) = geometry.w2i, geometry.origin, geometry.box
        rp.step = wp.float64(step)
        rp.seed = int(seed)
        rp.max_samples = int(max_samples)
        fill_clip(rp, *clip)
        object.__setattr__(rp, "_frame_key", (id(geometry), step, seed, max_samples, clip))
    eye, du, dv, corner, parallel = camera.kernel_params(width, height)
    rp.eye, rp.du, rp.dv, rp.corner = eye, du, dv, corner
    rp.forward = wp.vec3d(*camera.direction)
    rp.parallel = int(parallel)
    return rp


def property_params(appearance, tf, lut_size: int, geometry, step: float, vscale: float) -> PropertyParams:
    """Fill a PropertyParams from a :class:`~warpvol.settings.Appearance` and a transfer function.

    It reads nothing of the settings but ``appearance``, so ``(appearance, step)`` is a complete
    cache key for one renderer's transfer function.
    """
    from ..transfer import check_float32_domain  # noqa: PLC0415

    a = appearance
    lo, hi = check_float32_domain(tf)  # the domain as float32 holds it
    pp = PropertyParams()
    pp.grad_w = geometry.grad_w
    light = a.lighting
    pp.headlight = int(light.direction is None)
    pp.light = wp.vec3(0.0, 0.0, 1.0) if light.direction is None else wp.vec3(*light.direction)
    pp.ambient, pp.diffuse, pp.specular = light.ambient, light.diffuse, light.specular
    pp.specular_power = light.specular_power
    pp.lut_lo = float(lo)
    pp.lut_scale = float((lut_size - 1) / (hi - lo))
    # Capped so that float32 never sees inf (inf * 0 would be NaN); 1e30 already makes any
    # representable alpha > 0 opaque.
    pp.opacity_exponent = float(min(step / tf.opacity_unit_distance, 1.0e30))
    ert = a.early_termination
    pp.ert = float(ert) if ert is not None else 2.0
    pp.win_lo, pp.win_hi = (lo, hi) if a.window is None else a.window
    pp.grad_lo, pp.grad_hi = (0.0, 1.0) if a.gradient_opacity is None else a.gradient_opacity
    iso = a.isovalue or ()
    pp.isovalues = wp.vec4(*(list(iso) + [0.0] * (MAX_ISOVALUES - len(iso))))
    pp.n_iso = len(iso)
    pp.vscale = float(vscale)
    bg = a.background
    pp.has_background = int(bg is not None)
    pp.background = wp.vec3(*(bg if bg is not None else (0.0, 0.0, 0.0)))
    return pp


class VolumeGeometry:
    """What every ray of one volume shares: world → index map, origin, clip box, gradient map."""

    def __init__(self, volume):
        from ..conventions import index_box, longest_chord  # noqa: PLC0415

        w2i = volume.world_to_index[:3, :3]
        lo, hi = index_box(volume.dims)
        self.w2i = wp.mat33d(*map(float, w2i.reshape(-1)))
        self.grad_w = wp.mat33(*map(float, w2i.T.reshape(-1)))
        self.origin = wp.vec3d(*map(float, volume.origin))
        self.box = (wp.vec3d(*lo), wp.vec3d(*hi))
        #: The longest straight path (mm) through the clip box: its longest diagonal.
        self.chord = longest_chord(volume.index_to_world, volume.dims)
