"""A plain NumPy float64 ray caster: the ground truth the tests hold the Warp kernels to.

Independent of the renderer: it imports nothing from :mod:`warpvol.renderer`,
:mod:`warpvol.march` or :mod:`warpvol.skipmaps`, and of the modes only the registry. Each blend
mode's own part, ``BlendMode.reference`` (beside the mode's kernel code in its file, in NumPy
only), is handed a :class:`RayMarch`: this module's rays, samples, exact transfer function,
gradients and lighting. It follows the conventions of
:mod:`warpvol.conventions` (box of the voxel centres, lattice anchored at the eye, opacity
correction, central-difference gradients) with its own code and none of the speed-ups:

* rays are clipped by its own slab test, in float64, and by the settings' clip planes and crop
  box (:func:`clip_to_scene`, world space); meshes end them at the nearest triangle, found by
  brute force (Möller–Trumbore over every triangle, :func:`mesh_hits`): the rays are in
  :mod:`warpvol.reference_rays`;
* colour and opacity are the transfer function's control points evaluated exactly
  (``np.interp``, clamped beyond the end points as VTK does), not the kernels' 4096-entry
  lookup table, so the two differ by the table's discretisation near a kink;
* interpolation is exact trilinear in float64, and every ray visits every lattice sample.

Slow: for small images only.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .conventions import GRADIENT_NOISE
from .modes.registry import BLEND_MODES
from .reference_rays import _blinn_phong, clip_rays, clip_to_scene, mesh_hits, ray_samples
from .scene.labels import scene_inputs
from .settings import RenderSettings
from .transfer import TransferFunction
from .volume import Volume

__all__ = ["RayMarch", "clip_rays", "clip_to_scene", "mesh_hits", "evaluate", "ray_samples", "render_reference", "trilinear"]


def evaluate(tf: TransferFunction, values) -> np.ndarray:
    """RGBA of ``tf``'s piecewise-linear control points at ``values``, float64.

    Returns an array of shape ``values.shape + (4,)``: colour in 0–1 and opacity per
    ``tf.opacity_unit_distance``. Values beyond the first or last control point take the end
    values (``np.interp`` clamps), as VTK does.
    """
    v = np.asarray(values, dtype=np.float64)
    out = np.empty(v.shape + (4,))
    for c in range(3):
        out[..., c] = np.interp(v, tf.color_values, tf.colors[:, c])
    out[..., 3] = np.interp(v, tf.opacity_values, tf.opacities)
    return out


def trilinear(data: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of ``data`` (z, y, x) at index positions ``p`` (..., 3) = (x, y, z).

    Positions are clamped to the grid; the result is float64 of shape ``p.shape[:-1]``. Only
    the eight corners are read and converted, so a large integer volume is never copied.
    """
    nz, ny, nx = data.shape
    flat = data.reshape(-1)
    out_shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    idx, frac = [], []
    for a, n in enumerate((nx, ny, nz)):
        x = np.clip(p[:, a], 0.0, n - 1.0)
        i0 = np.minimum(np.floor(x).astype(np.int64), max(n - 2, 0))
        idx.append((i0, np.minimum(i0 + 1, n - 1)))
        frac.append(x - i0)
    (x0, x1), (y0, y1), (z0, z1) = idx
    fx, fy, fz = frac

    def at(z, y, x):
        return flat[(z * ny + y) * nx + x].astype(np.float64)

    def lerp(a, b, t):
        return a + (b - a) * t

    c00 = lerp(at(z0, y0, x0), at(z0, y0, x1), fx)
    c10 = lerp(at(z0, y1, x0), at(z0, y1, x1), fx)
    c01 = lerp(at(z1, y0, x0), at(z1, y0, x1), fx)
    c11 = lerp(at(z1, y1, x0), at(z1, y1, x1), fx)
    return lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz).reshape(out_shape)


def _corrected(alpha, exponent: float):
    """Opacity over one step: ``1 - (1 - alpha) ** exponent``, exact at alpha 0 and 1."""
    a = np.clip(alpha, 0.0, 1.0)
    with np.errstate(divide="ignore"):
        out = -np.expm1(exponent * np.log1p(-a))
    return np.where(a >= 1.0, 1.0, np.where(a <= 0.0, 0.0, out))


def _gradient_world(data, p, m):
    """World-space gradient (per mm) by central differences one voxel apart in index space."""
    e = np.eye(3)
    parts = []
    for a in range(3):
        hi, lo = trilinear(data, p + e[a]), trilinear(data, p - e[a])
        d = (hi - lo) * 0.5
        # The convention of the kernels: a difference within rounding noise of the samples is 0.
        parts.append(np.where(np.abs(d) <= GRADIENT_NOISE * np.maximum(np.abs(hi), np.abs(lo)), 0.0, d))
    return np.stack(parts, axis=-1) @ m  # (m^T g) for row vectors


class RayMarch:
    """One scene's rays in float64: what a blend mode's ``reference(ray, settings)`` works with.

    Attributes:
        shape: (H, W) of the image.
        n: (H, W) int64 lattice samples per ray (0 where the ray misses).
        steps: The most samples any ray has.
        dstep: (H, W, 3) index-space step vector per ray.
        view: (H, W, 3) unit world vector towards the eye.
        step: The step in mm.
        window: The projections' (lo, hi) value window (the table's domain when unset), as the
            kernels hold it in float32.
        tf: The :class:`TransferFunction` (evaluated exactly, not through a table).
        data: The volume's (z, y, x) array.
    """

    def __init__(self, volume: Volume, tf: TransferFunction, camera: Camera, s: RenderSettings, jitter=None,
                 t_max=None, *, labels=None, channels=None):
        self.step = s.step_for(volume.spacing)
        self.p0, self.dstep, self.n, self.view = ray_samples(volume, camera, s.width, s.height, self.step, jitter,
                                                             s.clipping, t_max)
        self.shape = self.n.shape
        self.steps = int(self.n.max(initial=0))
        self.data = np.ascontiguousarray(volume.data)
        self.tf = tf
        self.lighting = s.lighting
        self._m = volume.world_to_index[:3, :3]
        # The kernels hold the window in float32: a voxel at a float32-rounded edge stays inside it.
        self.window = tuple(float(np.float32(w)) for w in (tf.domain if s.window is None else s.window))
        # Scene layers: a label map (warpvol.LabelMap) and channels 1 … 3 (warpvol.Channels).
        self.labels = labels
        self.channel_data = [] if channels is None else [np.ascontiguousarray(v.data) for v in channels.volumes[1:]]
        self.channel_tfs = [] if channels is None else list(channels.tfs[1:])
        self.combine = None if channels is None else channels.combine
        self.channels = 1 + len(self.channel_data)

    def positions(self, i: int, live) -> np.ndarray:
        """(k, 3) index positions of sample ``i`` of the rays where ``live`` (H, W) is True."""
        return self.p0[live] + self.dstep[live] * i

    def value(self, p) -> np.ndarray:
        """Exact trilinear values at index positions ``p`` (..., 3)."""
        return trilinear(self.data, p)

    def rgba(self, values) -> np.ndarray:
        """The transfer function's RGBA at ``values`` (control points, exactly)."""
        return evaluate(self.tf, values)

    def corrected(self, alpha) -> np.ndarray:
        """Opacity over one step: ``1 - (1 - alpha) ** (step / opacity_unit_distance)``."""
        return _corrected(alpha, self.step / self.tf.opacity_unit_distance)

    def classify(self, p) -> np.ndarray:
        """(k, 4) colour (straight RGB) and step-corrected opacity of the samples at ``p``: the
        table's, or the channels' combined and the label map's over them (:mod:`warpvol.scene.labels`)."""
        rgba = self.rgba(self.value(p))
        a = self.corrected(rgba[..., 3])
        if self.channels == 1 and self.labels is None:
            return np.concatenate([rgba[..., :3], a[..., None]], axis=-1)
        P, A = rgba[..., :3] * a[..., None], a
        for data, tf in zip(self.channel_data, self.channel_tfs):
            ck = evaluate(tf, trilinear(data, p))
            ak = _corrected(ck[..., 3], self.step / tf.opacity_unit_distance)
            P, A = _fold(self.combine, P, A, ck[..., :3] * ak[..., None], ak)
        if self.labels is not None:
            pick = _smooth_label if self.labels.sampling == "smooth" else _nearest
            cl = self.labels.table[pick(self.labels.data, p)]
            al = _corrected(cl[..., 3], self.step / self.labels.opacity_unit_distance)
            P, A = cl[..., :3] * al[..., None] + (1.0 - al[..., None]) * P, al + (1.0 - al) * A
        with np.errstate(invalid="ignore", divide="ignore"):
            rgb = np.where(A[..., None] > 0, P / A[..., None], 0.0)
        return np.concatenate([rgb, A[..., None]], axis=-1)

    def channel_projection(self, largest: bool) -> np.ndarray:
        """(H, W, 4) maximum (``largest``) or minimum projection of each channel through its own
        table and window (the settings' for channel 0, its table's domain for the others), combined."""
        datas, tfs = [self.data] + self.channel_data, [self.tf] + self.channel_tfs
        acc = np.full((len(datas),) + self.shape, -np.inf if largest else np.inf)
        for i in range(self.steps):
            live = i < self.n
            p = self.positions(i, live)
            for k, data in enumerate(datas):
                v = trilinear(data, p)
                acc[k][live] = np.maximum(acc[k][live], v) if largest else np.minimum(acc[k][live], v)
        hit = self.n > 0
        P, A = np.zeros(self.shape + (3,)), np.zeros(self.shape)
        for k, tf in enumerate(tfs):
            lo, hi = self.window if k == 0 else tuple(float(np.float32(w)) for w in tf.domain)
            v = np.maximum(acc[k], lo) if largest else np.minimum(acc[k], hi)
            rgba = evaluate(tf, np.where(hit, v, lo))
            a = np.clip(rgba[..., 3], 0.0, 1.0) * hit
            P, A = _fold(self.combine, P, A, rgba[..., :3] * a[..., None], a)
        return np.concatenate([P, A[..., None]], axis=-1)

    def gradient(self, p) -> np.ndarray:
        """World-space gradient per mm at index positions ``p`` (central differences)."""
        return _gradient_world(self.data, p, self._m)

    def shade(self, rgb, grad, view) -> np.ndarray:
        """Two-sided Blinn-Phong of ``rgb`` with the settings' lighting."""
        return _blinn_phong(rgb, grad, view, self.lighting)

    def mapped(self, values, valid) -> np.ndarray:
        """(H, W, 4) premultiplied RGBA of the table at ``values`` where ``valid``, 0 elsewhere."""
        rgba = evaluate(self.tf, np.where(valid, values, self.window[0]))
        a = np.clip(rgba[..., 3], 0.0, 1.0) * valid
        out = np.zeros(self.shape + (4,))
        out[..., :3], out[..., 3] = rgba[..., :3] * a[..., None], a
        return out


def _fold(combine, P, A, p, a):
    """One more channel's premultiplied colour ``p`` and opacity ``a`` into (P, A) (warpvol.scene.channels)."""
    if combine == "additive":
        return P + p, 1.0 - (1.0 - A) * (1.0 - a)
    if combine == "over":
        return P + (1.0 - A)[..., None] * p, A + (1.0 - A) * a
    return np.maximum(P, p), np.maximum(A, a)


def _smooth_label(data, p):
    """Per position: the label with the largest trilinear weight among the 8 voxels around it,
    ties to the smaller label; positions clamped as :func:`trilinear`'s."""
    nz, ny, nx = data.shape
    p = p.reshape(-1, 3)
    base, frac = [], []
    for a, n in enumerate((nx, ny, nz)):
        x = np.clip(p[:, a], 0.0, n - 1.0)
        i0 = np.minimum(np.floor(x).astype(np.int64), max(n - 2, 0))
        base.append((i0, n))
        frac.append(x - i0)
    labs, ws = [], []
    for c in range(8):
        d = [(c >> a) & 1 for a in range(3)]
        i = [np.minimum(base[a][0] + d[a], base[a][1] - 1) for a in range(3)]
        labs.append(data[i[2], i[1], i[0]].astype(np.int64))
        ws.append(np.prod([frac[a] if d[a] else 1.0 - frac[a] for a in range(3)], axis=0))
    labs, ws = np.stack(labs), np.stack(ws)  # (8, k)
    totals = np.stack([np.sum(ws * (labs == labs[c]), axis=0) for c in range(8)])
    # Largest total, then the smallest label: sort key total desc, label asc.
    best = np.lexsort((labs, -totals), axis=0)[0]
    return labs[best, np.arange(labs.shape[1])]


def _nearest(data, p):
    """Values of the voxels nearest index positions ``p`` (..., 3) = (x, y, z): round half up, clamped."""
    idx = [np.clip(np.floor(p[..., a] + 0.5).astype(np.int64), 0, n - 1)
           for a, n in enumerate(data.shape[::-1])]
    return data[idx[2], idx[1], idx[0]]


def render_reference(volume: Volume, tf: TransferFunction | None = None, camera: Camera | None = None,
                     settings: RenderSettings | None = None, *, jitter=None, labels=None, **kwargs) -> np.ndarray:
    """Reference render of ``volume``: (height, width, 4) float64 premultiplied RGBA.

    Args:
        volume: The :class:`Volume`.
        tf: A :class:`TransferFunction` or a preset name (relative presets over the volume's
            value range); :meth:`TransferFunction.default_for` the volume when omitted.
        camera: A :class:`Camera`; :meth:`Camera.orbit` of the volume when omitted.
        settings: :class:`RenderSettings` (defaults and validation come from there); ``kwargs``
            are applied to it with :meth:`RenderSettings.from_kwargs`, which also takes the flat
            lighting names ``ambient``, ``diffuse``, ``specular``, ``specular_power`` and
            ``light_direction``.
        jitter: (height, width) lattice offsets in [0, 1) (see
            :func:`warpvol.march.jitter_offsets` for a jittered kernel's); needed when the
            settings ask for ``jitter``. A bool is taken as the ``jitter`` setting.
        labels: A :class:`~warpvol.LabelMap` (or integer array on the volume's grid) drawn over
            the volume; ``volume`` may also be a LabelMap (labels alone) or a
            :class:`~warpvol.Channels`.

    Settings that only change how the kernels reach the image or encode it (``interpolation``,
    ``skip``, ``block_size``, ``pixel``, ``background``, ``stats``, ``depth``,
    ``max_samples``) are ignored: the result is always the exact float64 image. Every ray visits
    every lattice sample in NumPy, so give a small ``width`` and ``height`` (the settings' default
    is 512 × 512).
    """
    if isinstance(jitter, (bool, np.bool_)):
        kwargs["jitter"], jitter = bool(jitter), None
    if settings is not None and not isinstance(settings, RenderSettings):
        raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(settings).__name__}")
    s = RenderSettings.from_kwargs(settings, **kwargs)
    shape = (s.height, s.width)
    if jitter is None and s.jitter:
        raise ValueError("jitter=True needs the offsets: pass "
                         "jitter=warpvol.march.jitter_offsets(seed, height, width)")
    if jitter is not None and np.shape(jitter) != shape:
        raise ValueError(f"jitter must be an array of shape (height, width) = {shape}, got {np.shape(jitter)}")
    volume, tf, labels, channels = scene_inputs(volume, tf, labels)
    if tf is None:
        tf = TransferFunction.default_for(volume)
    elif isinstance(tf, str):
        tf = TransferFunction.preset(tf, value_range=volume.value_range)
    camera = Camera.orbit(volume) if camera is None else camera
    mode = BLEND_MODES[s.blending]
    if (labels is not None and not mode.labels) or (channels is not None and not mode.channels):
        what = "a label map" if labels is not None and not mode.labels else "channels"
        raise ValueError(f"blending={s.blending!r} cannot draw {what}")
    if not s.meshes:
        return mode.reference(RayMarch(volume, tf, camera, s, jitter, labels=labels, channels=channels), s)
    # Meshes: the rays end at the nearest triangle and the volume's pixel lies over its colour.
    t_mesh, under = mesh_hits(*camera.rays(s.width, s.height), s.meshes, camera.parallel_projection, s.lighting)
    img = mode.reference(RayMarch(volume, tf, camera, s, jitter, t_mesh, labels=labels, channels=channels), s)
    return img + (1.0 - img[..., 3:]) * under
