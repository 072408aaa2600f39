"""A plain NumPy float64 ray caster: the ground truth the tests hold the Warp kernels to.

Independent of the renderer: it imports nothing from :mod:`warpvol.renderer`,
:mod:`warpvol.march` or :mod:`warpvol.skipmaps`. It follows the conventions of
:mod:`warpvol.conventions` (box of the voxel centres, lattice anchored at the eye, opacity
correction, central-difference gradients) with its own code and none of the speed-ups:

* rays are clipped by its own slab test, in float64;
* colour and opacity are the transfer function's control points evaluated exactly
  (``np.interp``, clamped beyond the end points as VTK does), not the kernels' 4096-entry
  lookup table, so the two differ by the table's discretisation near a kink;
* interpolation is exact trilinear in float64, and every ray visits every lattice sample.

Slow: for small images only.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .conventions import GRADIENT_NOISE, index_box
from .settings import RenderSettings
from .transfer import TransferFunction
from .volume import Volume

__all__ = ["clip_rays", "evaluate", "ray_samples", "render_reference", "trilinear"]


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


def clip_rays(volume: Volume, camera: Camera, width: int, height: int):
    """Every pixel's ray clipped to the index box (:func:`warpvol.conventions.index_box`), float64.

    Returns:
        ``(oi, di, t0, t1, hit)``: index-space origin and direction per pixel (H, W, 3); the
        interval ``[t0, t1]`` (H, W) in mm along the unit world direction inside the box,
        measured from the eye (perspective, ``t >= 0``) or from the image plane (parallel, any
        ``t``), 0 where the ray misses; ``hit`` (H, W) bool where the interval is not empty.
    """
    origins, dirs = camera.rays(width, height)
    m = volume.world_to_index[:3, :3]
    oi = (origins - np.asarray(volume.origin)) @ m.T
    di = dirs @ m.T
    lo, hi = index_box(volume.dims)
    t0 = np.full((height, width), -np.inf if camera.parallel_projection else 0.0)
    t1 = np.full((height, width), np.inf)
    outside = np.zeros((height, width), dtype=bool)
    for a in range(3):  # slab test per axis; a ray parallel to a slab is in it or misses
        o, d = oi[..., a], di[..., a]
        zero = d == 0.0
        outside |= zero & ((o < lo[a]) | (o > hi[a]))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[a] - o) / d
            tb = (hi[a] - o) / d
        t0 = np.where(zero, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(zero, t1, np.minimum(t1, np.maximum(ta, tb)))
    hit = ~outside & (t0 <= t1)
    return oi, di, np.where(hit, t0, 0.0), np.where(hit, t1, 0.0), hit


def ray_samples(volume: Volume, camera: Camera, width: int, height: int, step: float, jitter=None):
    """Each pixel's first sample, step vector and sample count on the lattice ``(k + j) * step``.

    Args:
        step: Sample spacing in mm.
        jitter: (H, W) lattice offsets ``j`` in [0, 1), or None for 0.

    Returns:
        ``(p0, dstep, n, view)``: first sample (H, W, 3) and step vector (H, W, 3) in index
        space, sample count (H, W) int64, unit world vector towards the eye (H, W, 3).
    """
    oi, di, t0, t1, hit = clip_rays(volume, camera, width, height)
    j = np.zeros((height, width)) if jitter is None else np.asarray(jitter, dtype=np.float64)
    k0 = np.ceil(t0 / step - j)
    k1 = np.floor(t1 / step - j)
    n = np.where(hit & (k1 >= k0), k1 - k0 + 1, 0).astype(np.int64)
    ts = np.where(n > 0, (k0 + j) * step, 0.0)
    _, dirs = camera.rays(width, height)
    return oi + di * ts[..., None], di * step, n, -dirs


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


def _blinn_phong(rgb, grad, view, lighting):
    """Two-sided Blinn-Phong (VTK's), clamped to [0, 1]; ambient + diffuse where grad is 0."""
    L = lighting
    g = np.linalg.norm(grad, axis=-1, keepdims=True)
    flat = g[..., 0] < 1e-12
    nrm = np.where(g > 0, grad / np.where(g > 0, g, 1.0), 0.0)
    lvec = view if L.direction is None else np.broadcast_to(np.asarray(L.direction), view.shape)
    h = lvec + view
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    ndl = np.abs(np.sum(nrm * lvec, axis=-1, keepdims=True))
    ndh = np.abs(np.sum(nrm * h, axis=-1, keepdims=True))
    lit = rgb * (L.ambient + L.diffuse * ndl) + L.specular * ndh**L.specular_power
    return np.clip(np.where(flat[..., None], rgb * (L.ambient + L.diffuse), lit), 0.0, 1.0)


def _composite(ctx, s: RenderSettings):
    """Front-to-back compositing, with shading, gradient opacity and early termination."""
    data, tf, p0, dstep, n, view = ctx["data"], ctx["tf"], ctx["p0"], ctx["dstep"], ctx["n"], ctx["view"]
    expo = ctx["step"] / tf.opacity_unit_distance
    ert = s.early_termination
    ert = 2.0 if ert is None or ert >= 1.0 else ert
    acc = np.zeros(n.shape + (3,))
    alpha = np.zeros(n.shape)
    done = np.zeros(n.shape, dtype=bool)
    for i in range(int(n.max(initial=0))):
        live = (i < n) & ~done
        if not live.any():
            break
        p = p0[live] + dstep[live] * i
        rgba = evaluate(tf, trilinear(data, p))
        a, rgb = _corrected(rgba[:, 3], expo), rgba[:, :3]
        if s.resolved_shade or s.gradient_opacity is not None:
            g = _gradient_world(data, p, ctx["m"])
            if s.gradient_opacity is not None:
                g0, g1 = s.gradient_opacity
                a = a * np.clip((np.linalg.norm(g, axis=-1) - g0) / max(g1 - g0, 1e-20), 0.0, 1.0)
            if s.resolved_shade:
                rgb = _blinn_phong(rgb, g, view[live], s.lighting)
        w = (1.0 - alpha[live]) * a
        acc[live] += rgb * w[:, None]
        alpha[live] += w
        done[live] = alpha[live] >= ert
    return np.concatenate([acc, alpha[..., None]], axis=-1)


def _projection(ctx, s: RenderSettings):
    """Maximum, minimum and average projections through the table, and additive opacity."""
    data, tf, p0, dstep, n = ctx["data"], ctx["tf"], ctx["p0"], ctx["dstep"], ctx["n"]
    win_lo, win_hi = ctx["window"]
    expo = ctx["step"] / tf.opacity_unit_distance
    b = s.blending
    acc = np.full(n.shape, {"maximum": -np.inf, "minimum": np.inf}.get(b, 0.0))
    count = np.zeros(n.shape)
    for i in range(int(n.max(initial=0))):
        live = i < n
        v = trilinear(data, p0[live] + dstep[live] * i)
        if b == "maximum":
            acc[live] = np.maximum(acc[live], v)
        elif b == "minimum":
            acc[live] = np.minimum(acc[live], v)
        elif b == "average":  # only the values inside the window count
            inside = (v >= win_lo) & (v <= win_hi)
            acc[live] += np.where(inside, v, 0.0)
            count[live] += inside
        else:  # additive: corrected opacity weighted by the value's place in the window
            a = _corrected(evaluate(tf, v)[:, 3], expo)
            acc[live] += a * np.clip((v - win_lo) / max(win_hi - win_lo, 2e-38), 0.0, 1.0)
    out = np.zeros(n.shape + (4,))
    if b == "additive":
        sat = np.clip(acc, 0.0, 1.0) * (n > 0)
        out[..., :3] = sat[..., None]
        out[..., 3] = n > 0
        return out
    if b == "maximum":
        vm, mapped = np.maximum(acc, win_lo), n > 0
    elif b == "minimum":
        vm, mapped = np.minimum(acc, win_hi), n > 0
    else:
        mapped = count > 0
        vm = np.where(mapped, acc / np.maximum(count, 1), 0.0)
    rgba = evaluate(tf, np.where(mapped, vm, win_lo))
    a = np.clip(rgba[..., 3], 0.0, 1.0) * mapped
    out[..., :3], out[..., 3] = rgba[..., :3] * a[..., None], a
    return out


def _first_crossing(prev, v, isos):
    """(fraction in (0, 1] of the first isovalue crossing between samples, its isovalue)."""
    best_f = np.full(v.shape, 2.0)
    best_iso = np.zeros(v.shape)
    for iso in isos:
        cross = ~np.isnan(prev) & ((prev - iso) * (v - iso) <= 0) & (prev != v)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(cross, (iso - prev) / (v - prev), 2.0)
        better = f < best_f
        best_f = np.where(better, f, best_f)
        best_iso = np.where(better, iso, best_iso)
    return best_f, best_iso


def _isosurface(ctx, s: RenderSettings):
    """First crossing of any isovalue, refined by 20 bisections, coloured by the table at it."""
    data, tf, p0, dstep, n, view = ctx["data"], ctx["tf"], ctx["p0"], ctx["dstep"], ctx["n"], ctx["view"]
    isos = np.asarray(s.isovalue, dtype=np.float64)
    prev = np.full(n.shape, np.nan)
    done = np.zeros(n.shape, dtype=bool)
    out = np.zeros(n.shape + (4,))
    for i in range(int(n.max(initial=0))):
        live = (i < n) & ~done
        if not live.any():
            break
        p = p0[live] + dstep[live] * i
        v = trilinear(data, p)
        best_f, best_iso = _first_crossing(prev[live], v, isos)
        found = best_f <= 1.0
        if found.any():
            iso = best_iso[found]
            pa, pb = p[found] - dstep[live][found], p[found]
            fa = prev[live][found] - iso
            for _ in range(20):
                pm = 0.5 * (pa + pb)
                fm = trilinear(data, pm) - iso
                left = (fa * fm) <= 0
                pb = np.where(left[:, None], pm, pb)
                pa = np.where(left[:, None], pa, pm)
                fa = np.where(left, fa, fm)
            rgb = evaluate(tf, iso)[:, :3]
            if s.resolved_shade:
                g = _gradient_world(data, 0.5 * (pa + pb), ctx["m"])
                rgb = _blinn_phong(rgb, g, view[live][found], s.lighting)
            idx = np.flatnonzero(live)[found]
            out.reshape(-1, 4)[idx] = np.concatenate([rgb, np.ones((idx.size, 1))], axis=-1)
            done.reshape(-1)[idx] = True
        prev[live] = v
    return out


_MARCH = {"composite": _composite, "maximum": _projection, "minimum": _projection, "average": _projection,
          "additive": _projection, "isosurface": _isosurface}


def render_reference(volume: Volume, tf: TransferFunction | None = None, camera: Camera | None = None,
                     settings: RenderSettings | None = None, *, jitter=None, **kwargs) -> np.ndarray:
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

    Settings that only change how the kernels reach the image or encode it (``interpolation``,
    ``skip``, ``block_size``, ``dtype``, ``background``, ``stats``, ``depth``,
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
    if tf is None:
        tf = TransferFunction.default_for(volume)
    elif isinstance(tf, str):
        tf = TransferFunction.preset(tf, value_range=volume.value_range)
    camera = Camera.orbit(volume) if camera is None else camera
    step = s.step_for(volume.spacing)
    p0, dstep, n, view = ray_samples(volume, camera, s.width, s.height, step, jitter)
    # The kernels hold the window in float32: a voxel at a float32-rounded edge stays inside it.
    window = tuple(float(np.float32(w)) for w in (tf.domain if s.window is None else s.window))
    ctx = dict(data=np.ascontiguousarray(volume.data), tf=tf, p0=p0, dstep=dstep, n=n, view=view, step=step,
               window=window, m=volume.world_to_index[:3, :3])
    if s.blending not in _MARCH:  # a blend mode registered for the kernels but not written here
        raise NotImplementedError(f"the reference has no {s.blending!r} blending; it has {', '.join(_MARCH)}")
    return _MARCH[s.blending](ctx, s)
