"""The :class:`Renderer` (device resources kept across frames) and the one-call :func:`render`."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from .camera import Camera
from .march import (
    BLENDINGS,
    MAX_ISOVALUES,
    SKIPS,
    RayParams,
    RenderConfig,
    ShadeParams,
    SkipParams,
    _check_choice,
    built_configs,
    get_kernel,
)
from .transfer import TransferFunction, _check_float32_domain
from .volume import Volume

#: Default early-ray-termination opacity: what lies behind adds less than half an 8-bit level.
DEFAULT_ERT = 1.0 - 1.0 / 512.0

#: Default cap on samples per ray; a smaller step is refused rather than left to run for hours.
DEFAULT_MAX_SAMPLES = 1 << 20

# Texture reads of normalised integer types come back in [0, 1] or [-1, 1].
_TEXTURE_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0, np.dtype(np.int16): 32767.0,
                  np.dtype(np.float32): 1.0}

_INT32_MAX = 2**31 - 1


def default_transfer_function(volume: Volume) -> TransferFunction:
    """``ct-bone`` for CT, ``mr-default`` over the value range otherwise."""
    if (volume.modality or "").upper() == "CT":
        return TransferFunction.preset("ct-bone")
    return TransferFunction.preset("mr-default", value_range=volume.value_range)


def resolve_transfer_function(volume: Volume, tf=None, cmap=None, clim=None, opacity=None,
                              opacity_unit_distance=None) -> TransferFunction:
    """A TransferFunction from either ``tf`` (object or preset name) or PyVista-style arguments."""
    pyvista_style = cmap is not None or clim is not None or opacity is not None
    if tf is not None and pyvista_style:
        raise ValueError("give either tf or cmap/clim/opacity, not both")
    unit = 1.0 if opacity_unit_distance is None else opacity_unit_distance
    if isinstance(tf, str):
        return TransferFunction.preset(tf, value_range=volume.value_range, opacity_unit_distance=unit)
    if tf is not None:
        if not isinstance(tf, TransferFunction):
            raise TypeError(f"tf must be a TransferFunction or a preset name, got {type(tf).__name__}")
        return tf
    if pyvista_style:
        return TransferFunction.from_pyvista(cmap, clim, "linear" if opacity is None else opacity,
                                             opacity_unit_distance=unit, value_range=volume.value_range)
    return default_transfer_function(volume)


@dataclass
class FrameStats:
    """Per-ray counts from the last render with ``stats=True``, arrays (H, W) int32.

    Attributes:
        samples: Volume samples evaluated (gradient and bisection reads not counted).
        lookups: Skip-map reads.
        steps: Lattice positions the march stopped at, sampled or skipped from: the work
            per ray that skipping reduces.
    """

    samples: np.ndarray
    lookups: np.ndarray
    steps: np.ndarray

    @property
    def mean_samples(self) -> float:
        return float(self.samples.mean())

    @property
    def mean_lookups(self) -> float:
        return float(self.lookups.mean())

    @property
    def mean_steps(self) -> float:
        return float(self.steps.mean())


def _isovalues(isovalue) -> tuple[float, ...]:
    if isovalue is None:
        raise ValueError("blending='isosurface' needs isovalue= (one value or a list of up to 4, data units)")
    vals = tuple(float(v) for v in np.atleast_1d(np.asarray(isovalue, dtype=np.float64)))
    if not 1 <= len(vals) <= MAX_ISOVALUES or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"isovalue must be 1 to {MAX_ISOVALUES} finite numbers, got {isovalue!r}")
    return vals


def _finite_positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _check_voxel_count(volume: Volume) -> None:
    nz, ny, nx = volume.shape
    if nz * ny * nx > _INT32_MAX:
        raise ValueError(
            f"volume {volume.dims} has {nz * ny * nx} voxels, over the 2**31 - 1 that 32-bit indexing reaches"
        )


def _device(device):
    """``wp.get_device(device)``, with an error that names the device and lists the valid ones."""
    try:
        return wp.get_device(device)
    except Exception as exc:  # Warp raises ValueError or RuntimeError depending on the name
        valid = ", ".join(repr(d.alias) for d in wp.get_devices())
        raise ValueError(f"unknown or unavailable device {device!r}; available devices are {valid}") from exc


def _index_box(volume: Volume) -> tuple[list[float], list[float]]:
    """The index-space box rays are clipped to: the voxel centres, ±0.5 on a single-voxel axis."""
    nx, ny, nz = volume.dims
    return ([(-0.5 if n == 1 else 0.0) for n in (nx, ny, nz)], [(0.5 if n == 1 else n - 1.0) for n in (nx, ny, nz)])


#: Block edge of the skip maps unless told otherwise (see :class:`Renderer`).
DEFAULT_BLOCK_SIZE = 4

#: What ``skip="auto"`` means per blending: skip where the transfer function makes blocks empty.
AUTO_SKIP = {"composite": "chebyshev", "isosurface": "chebyshev"}


def resolve_skip(skip: str, blending: str) -> str:
    """The concrete skip mode for a render: ``"auto"`` resolved by blending (:data:`AUTO_SKIP`)."""
    _check_choice("skip", skip, ("auto",) + SKIPS)
    if skip == "auto":
        return AUTO_SKIP.get(blending, "none")
    return skip


def _key(v):
    """A comparable stand-in for a render argument (floats as given); a fresh object, which
    compares unequal to everything, for what does not convert (validation then reports it)."""
    if v is None:
        return None
    try:
        return tuple(float(x) for x in np.ravel(v))
    except (TypeError, ValueError):
        return object()


def _longest_chord(volume: Volume) -> float:
    """The longest straight path (mm) through the box rays are clipped to: its longest diagonal."""
    lo, hi = _index_box(volume)
    edges = volume.index_to_world[:3, :3] * (np.asarray(hi) - np.asarray(lo))  # columns: box edges in mm
    signs = np.array([(1, 1, 1), (1, 1, -1), (1, -1, 1), (-1, 1, 1)], dtype=np.float64)
    return float(np.max(np.linalg.norm(signs @ edges.T, axis=1)))


class Renderer:
    """Renders one volume repeatedly, keeping its device resources.

    The volume is uploaded once (a ``wp.Texture3D`` for ``interpolation="texture"``, a float32
    ``wp.array3d`` for ``"exact"`` and for the skip maps); transfer-function changes rebuild only
    the lookup table and the skip maps.

    Args:
        volume: The :class:`Volume` to draw.
        tf: A :class:`TransferFunction` or preset name; the modality's default when omitted.
        device: Warp device (``"cpu"``, ``"cuda:0"``); Warp's default when omitted.
        skip: Default empty-space skipping mode: ``"auto"`` (the default) or one of
            :data:`warpvol.march.SKIPS`. ``"auto"`` is ``"chebyshev"`` for ``composite`` and
            ``isosurface``, ``"none"`` for the projections (``maximum``, ``minimum``,
            ``average``, ``additive``), whose window rarely leaves a block empty: measured on
            an H100, see docs/benchmarks.md.
        block_size: Edge of a skip block in voxels (2–16); 4 by default (measured: near the
            fastest frames, with skip maps rebuilt in under 1 ms after a transfer-function
            change, see docs/benchmarks.md).
        interpolation: Default interpolation, ``"texture"`` or ``"exact"``.
    """

    def __init__(self, volume: Volume, tf=None, *, device=None, skip: str = "auto", block_size: int = DEFAULT_BLOCK_SIZE,
                 interpolation: str = "texture"):
        if not isinstance(volume, Volume):
            raise TypeError(f"Renderer needs a warpvol.Volume, got {type(volume).__name__}")
        self.volume = volume
        self.device = _device(device)
        self.skip = _check_choice("skip", skip, ("auto",) + SKIPS)
        self.interpolation = interpolation
        RenderConfig(interpolation=interpolation)  # validates the name
        if isinstance(block_size, bool) or not isinstance(block_size, (int, np.integer)) or not 2 <= block_size <= 16:
            raise ValueError(f"block_size must be an integer in 2..16, got {block_size!r}")
        self.block_size = int(block_size)
        self._check_volume(volume)
        self._texture = None
        self._values = None
        self._skipmaps = None
        self._skip_key = None
        self._dummy_tex = None
        self._dummies = None
        self.tf = None
        self._lut = None
        self.stats: FrameStats | None = None
        self.depth: np.ndarray | None = None
        self.last_tf_update_ms: float | None = None
        # Per-volume ray set-up, the same every frame: computed once (host time per frame is
        # part of every frame's cost at hundreds of frames per second).
        w2i = volume.world_to_index[:3, :3]
        box_lo, box_hi = _index_box(volume)
        self._chord = _longest_chord(volume)
        self._w2i = wp.mat33d(*map(float, w2i.reshape(-1)))
        self._grad_w = wp.mat33(*map(float, w2i.T.reshape(-1)))
        self._origin = wp.vec3d(*map(float, volume.origin))
        self._box = (wp.vec3d(*box_lo), wp.vec3d(*box_hi))
        self._shade_cache = (None, None)
        self.set_transfer_function(resolve_transfer_function(volume, tf))

    # -- resources --------------------------------------------------------------------------
    @staticmethod
    def _check_volume(volume: Volume) -> None:
        _check_voxel_count(volume)
        if volume.data.dtype.kind == "f" and not np.all(np.isfinite(volume.data)):
            bad = int(np.count_nonzero(~np.isfinite(volume.data)))
            raise ValueError(
                f"volume holds {bad} NaN or infinite voxels; replace them first, e.g. "
                "np.nan_to_num(data, nan=data_min, posinf=data_max, neginf=data_min)"
            )

    @property
    def texture(self) -> wp.Texture3D:
        """The volume as a trilinear ``wp.Texture3D`` in its native dtype (made on first use)."""
        if self._texture is None:
            self._texture = wp.Texture3D(
                self.volume.data, filter_mode=wp.TextureFilterMode.LINEAR,
                address_mode=wp.TextureAddressMode.CLAMP, normalized_coords=False, device=self.device,
            )
        return self._texture

    @property
    def values(self) -> wp.array3d:
        """The volume as float32 ``wp.array3d`` (z, y, x) on the device (made on first use)."""
        if self._values is None:
            self._values = wp.array(self.volume.data.astype(np.float32, copy=False), dtype=wp.float32,
                                    device=self.device)
        return self._values

    def _dummy(self):
        if self._dummies is None:
            d = self.device
            self._dummies = dict(
                vol=wp.zeros((1, 1, 1), dtype=wp.float32, device=d),
                dist=wp.zeros((1, 1, 1), dtype=wp.uint8, device=d),
                octant=wp.zeros((8, 1, 1, 1), dtype=wp.uint8, device=d),
                stats=wp.zeros((1, 1, 3), dtype=wp.int32, device=d),
                depth=wp.zeros((1, 1), dtype=wp.float32, device=d),
            )
            self._dummy_tex = wp.Texture3D(np.zeros((2, 2, 2), np.float32), normalized_coords=False, device=d)
        return self._dummies

    def set_transfer_function(self, tf) -> None:
        """Swap the transfer function: re-bakes the LUT; skip maps rebuild on the next frame.

        ``last_tf_update_ms`` holds the time of the last LUT upload plus skip-map rebuild.
        """
        tf = resolve_transfer_function(self.volume, tf)
        _check_float32_domain(tf)
        self.tf = tf
        self._lut = wp.array(tf.lut(), dtype=wp.vec4, device=self.device)
        self._skip_key = None
        self._shade_cache = (None, None)  # its LUT scale and opacity exponent come from the tf

    def _skip_maps(self, blending: str, isovalues, anisotropic: bool):
        from .skipmaps import SkipMaps  # noqa: PLC0415

        if self._skipmaps is None:
            # Block min/max need the values once; a texture-only renderer does not keep them.
            src = self._values if self._values is not None else self.volume
            self._skipmaps = SkipMaps(src, self.block_size, device=self.device)
        key = (id(self.tf), blending, isovalues, anisotropic)
        if self._skip_key != key:
            wp.synchronize_device(self.device)
            t0 = time.perf_counter()
            self._skipmaps.update(self.tf, blending, isovalue=isovalues, anisotropic=anisotropic)
            wp.synchronize_device(self.device)
            self.last_tf_update_ms = (time.perf_counter() - t0) * 1e3
            self._skip_key = key
        return self._skipmaps

    # -- configuration ----------------------------------------------------------------------
    def config(self, *, blending="composite", interpolation=None, skip=None, shade=False, jitter=False,
               gradient_opacity=None, early_termination=DEFAULT_ERT, stats=False, depth=False) -> RenderConfig:
        """The :class:`RenderConfig` a render with these arguments uses."""
        return RenderConfig(
            blending=blending,
            interpolation=self.interpolation if interpolation is None else interpolation,
            skip=resolve_skip(self.skip if skip is None else skip, blending),
            shade=bool(shade),
            gradient_opacity=gradient_opacity is not None,
            jitter=bool(jitter),
            early_termination=early_termination is not None and early_termination < 1.0,
            stats=bool(stats),
            depth=bool(depth),
        )

    def prepare(self, *configs: RenderConfig) -> None:
        """Build every kernel the given configurations need before the first frame."""
        for cfg in configs:
            kernel = get_kernel(cfg)
            wp.load_module(kernel.module, device=self.device)

    @staticmethod
    def kernel_variants() -> dict[str, tuple[str, ...]]:
        """Every kernel built so far in this process: config key → what it leaves out."""
        return {cfg.key(): cfg.left_out() for cfg in built_configs()}

    def default_step(self) -> float:
        """Half the smallest voxel spacing, mm."""
        return 0.5 * float(np.min(self.volume.spacing))

    # -- rendering --------------------------------------------------------------------------
    def render_device(
        self,
        camera: Camera | None = None,
        *,
        width: int = 512,
        height: int = 512,
        blending: str = "composite",
        step: float | None = None,
        interpolation: str | None = None,
        skip: str | None = None,
        shade: bool = False,
        ambient: float = 0.1,
        diffuse: float = 0.7,
        specular: float = 0.2,
        specular_power: float = 10.0,
        light_direction=None,
        gradient_opacity=None,
        isovalue=None,
        jitter: bool = False,
        seed: int = 0,
        early_termination: float | None = DEFAULT_ERT,
        window=None,
        stats: bool = False,
        depth: bool = False,
        max_samples: int = DEFAULT_MAX_SAMPLES,
        out: wp.array | None = None,
    ) -> wp.array:
        """Render into a device array (H, W) of ``wp.vec4`` premultiplied RGBA; no host copy.

        Arguments are those of :meth:`render`; ``out`` reuses an output array of that shape.
        """
        cam = Camera.orbit(self.volume) if camera is None else camera
        if not isinstance(cam, Camera):
            raise TypeError(f"camera must be a warpvol.Camera, got {type(cam).__name__}")
        _check_choice("blending", blending, BLENDINGS)
        eye, du, dv, corner, parallel = cam.kernel_params(width, height)
        if early_termination is not None:
            early_termination = float(early_termination)
            if not 0.0 < early_termination <= 1.0:
                raise ValueError(f"early_termination must be in (0, 1] or None, got {early_termination!r}")
        cfg = self.config(blending=blending, interpolation=interpolation, skip=skip, shade=shade, jitter=jitter,
                          gradient_opacity=gradient_opacity, early_termination=early_termination, stats=stats,
                          depth=depth)
        vol = self.volume
        step = self.default_step() if step is None else _finite_positive("step", step)
        if isinstance(max_samples, bool) or not isinstance(max_samples, (int, np.integer)) or max_samples < 1:
            raise ValueError(f"max_samples must be a positive integer, got {max_samples!r}")
        # The longest chord through the box decides the worst ray; refuse before launching.
        chord = self._chord
        worst = chord / step + 2
        if worst > max_samples:
            raise ValueError(
                f"step {step:g} mm needs up to {worst:.3g} samples per ray across the {chord:.4g} mm diagonal of "
                f"the volume, over max_samples={max_samples}; use a larger step or raise max_samples"
            )
        isovalues = _isovalues(isovalue) if blending == "isosurface" else ()

        rp = RayParams()
        rp.eye, rp.du, rp.dv, rp.corner = (wp.vec3d(*map(float, v)) for v in (eye, du, dv, corner))
        rp.forward = wp.vec3d(*map(float, cam._basis[0]))
        rp.parallel = int(parallel)
        rp.w2i = self._w2i
        rp.origin = self._origin
        rp.box_lo, rp.box_hi = self._box
        rp.step = wp.float64(step)
        rp.seed = int(seed)
        rp.max_samples = int(max_samples)

        shade_key = (step, early_termination, _key(window), _key(gradient_opacity),
                     isovalues, _key(light_direction), _key(ambient), _key(diffuse), _key(specular),
                     _key(specular_power))
        if self._shade_cache[0] == shade_key:
            sp = self._shade_cache[1]
        else:
            sp = self._shade_params(step, early_termination, window, gradient_opacity, isovalues, light_direction,
                                    ambient, diffuse, specular, specular_power)
            self._shade_cache = (shade_key, sp)

        dummy = self._dummy()
        sk = SkipParams()
        sk.block_size = self.block_size
        sk.nblocks = wp.vec3i(1, 1, 1)
        dist, octant = dummy["dist"], dummy["octant"]
        if cfg.skip != "none":
            if blending == "average" and window is not None:
                raise ValueError("skipping with average blending uses the transfer-function domain as the window; "
                                 "pass window=None or skip='none'")
            maps = self._skip_maps(blending, isovalues, cfg.skip == "anisotropic")
            bz, by, bx = maps.shape
            sk.nblocks = wp.vec3i(bx, by, bz)
            if cfg.skip == "block":
                dist = maps.occupied
            elif cfg.skip == "chebyshev":
                dist = maps.distance
            else:
                octant = maps.aniso

        tex = self.texture if cfg.interpolation == "texture" else self._dummy_tex
        values = self.values if cfg.interpolation == "exact" else dummy["vol"]
        scale = _TEXTURE_SCALE.get(vol.data.dtype, 1.0)

        if out is None or out.shape != (height, width):
            out = wp.empty((height, width), dtype=wp.vec4, device=self.device)
        stats_arr = wp.zeros((height, width, 3), dtype=wp.int32, device=self.device) if stats else dummy["stats"]
        depth_arr = wp.empty((height, width), dtype=wp.float32, device=self.device) if cfg.depth else dummy["depth"]
        kernel = get_kernel(cfg)
        wp.launch(kernel, dim=(height, width), device=self.device,
                  inputs=[tex, values, scale, 0.0, rp, sp, sk, self._lut, dist, octant, out, stats_arr, depth_arr])
        self.depth = depth_arr.numpy() if cfg.depth else None
        if stats:
            s = stats_arr.numpy()
            self.stats = FrameStats(samples=s[..., 0], lookups=s[..., 1], steps=s[..., 2])
        return out

    def _shade_params(self, step, early_termination, window, gradient_opacity, isovalues, light_direction,
                      ambient, diffuse, specular, specular_power) -> ShadeParams:
        """The per-frame shading / transfer-function parameters, validated (cached between frames)."""
        tf = self.tf
        lo, hi = tf.domain
        sp = ShadeParams()
        sp.grad_w = self._grad_w
        if light_direction is None:
            sp.headlight = 1
            sp.light = wp.vec3(0.0, 0.0, 1.0)
        else:
            ld = np.asarray(light_direction, dtype=np.float64).reshape(3)
            if not np.all(np.isfinite(ld)) or np.linalg.norm(ld) == 0:
                raise ValueError(f"light_direction must be a finite non-zero vector, got {light_direction!r}")
            sp.headlight = 0
            sp.light = wp.vec3(*map(float, ld / np.linalg.norm(ld)))
        for name, v in (("ambient", ambient), ("diffuse", diffuse), ("specular", specular)):
            fv = float(v)
            if not (math.isfinite(fv) and fv >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        sp.ambient, sp.diffuse, sp.specular = float(ambient), float(diffuse), float(specular)
        sp.specular_power = _finite_positive("specular_power", specular_power)
        sp.lut_lo = float(lo)
        sp.lut_scale = float((self._lut.shape[0] - 1) / (hi - lo))
        # Capped so that float32 never sees inf (inf * 0 would be NaN); 1e30 already makes any
        # representable alpha > 0 opaque.
        sp.opacity_exponent = float(min(step / tf.opacity_unit_distance, 1.0e30))
        sp.ert = float(early_termination) if early_termination is not None else 2.0
        win = (lo, hi) if window is None else (float(window[0]), float(window[1]))
        if not (math.isfinite(win[0]) and math.isfinite(win[1]) and win[0] <= win[1]):
            raise ValueError(f"window must be (lo, hi) with lo <= hi, got {window!r}")
        sp.win_lo, sp.win_hi = win
        g = (0.0, 1.0) if gradient_opacity is None else tuple(float(x) for x in gradient_opacity)
        if len(g) != 2 or not g[0] < g[1]:
            raise ValueError(f"gradient_opacity must be (g_lo, g_hi) in data units per mm with g_lo < g_hi, got "
                             f"{gradient_opacity!r}")
        sp.grad_lo, sp.grad_hi = g
        iso4 = list(isovalues) + [0.0] * (MAX_ISOVALUES - len(isovalues))
        sp.isovalues = wp.vec4(*iso4)
        sp.n_iso = len(isovalues)

        return sp

    def render(self, camera: Camera | None = None, **kwargs) -> np.ndarray:
        """Render one frame.

        Args:
            camera: A :class:`Camera`; :meth:`Camera.orbit` of the volume when omitted.
            width, height: Image size in pixels.
            blending: ``composite``, ``maximum``, ``minimum``, ``average``, ``additive`` or
                ``isosurface``.
            step: Sample spacing along each ray in mm; half the smallest voxel spacing by default.
            interpolation: ``texture`` or ``exact``; the renderer's default when omitted.
            skip: Empty-space skipping mode (``"auto"`` or one of :data:`warpvol.march.SKIPS`);
                the renderer's default when omitted.
            shade: Gradient shading (composite, isosurface) with ``ambient``, ``diffuse``,
                ``specular``, ``specular_power`` (PyVista's names and defaults) and a headlight,
                or a light from ``light_direction`` (world vector pointing towards the light).
            gradient_opacity: (g_lo, g_hi): opacity scaled by a ramp of |gradient| in data units
                per mm, 0 below g_lo, 1 above g_hi (VTK's gradient opacity; composite only).
            isovalue: One value or up to four, data units, for ``blending="isosurface"``.
            jitter: Offset each pixel's lattice by a random fraction of a step (seeded by ``seed``).
            early_termination: Stop composite rays at this opacity; ``None`` or 1 disables.
            window: (lo, hi) data range for ``maximum``/``minimum``/``average``/``additive``
                (``average`` averages only samples inside it); the transfer-function domain by default.
            stats: Record per-ray sample and lookup counts in :attr:`stats`.
            depth: For ``isosurface``, keep the hit distance per pixel (mm along the ray from
                the eye, or from the image plane for parallel projection; inf where no hit) in
                :attr:`depth`, (H, W) float32.
            max_samples: Refuse steps that would need more samples per ray than this.

        Returns:
            (height, width, 4) float32 premultiplied RGBA; row 0 is the top of the image.
        """
        out = self.render_device(camera, **kwargs)
        return out.numpy().reshape(out.shape[0], out.shape[1], 4)


def render(volume: Volume, tf=None, camera: Camera | None = None, *, width: int = 512, height: int = 512,
           blending: str = "composite", step: float | None = None, interpolation: str = "texture",
           skip: str = "auto", block_size: int = DEFAULT_BLOCK_SIZE, device=None, cmap=None, clim=None, opacity=None,
           opacity_unit_distance: float | None = None, **kwargs) -> np.ndarray:
    """Render ``volume`` once and return (height, width, 4) premultiplied RGBA float32.

    ``tf`` is a :class:`TransferFunction` or preset name; alternatively give PyVista's ``cmap``,
    ``clim``, ``opacity`` and ``opacity_unit_distance``. Other keyword arguments are those of
    :meth:`Renderer.render`. For several frames of one volume, keep a :class:`Renderer`.
    """
    if not isinstance(volume, Volume):
        hint = "; wrap an array with warpvol.Volume(data, spacing=...)" if isinstance(volume, np.ndarray) else ""
        raise TypeError(f"render needs a warpvol.Volume, got {type(volume).__name__}{hint}")
    _check_voxel_count(volume)  # before the default transfer function scans the values
    tf = resolve_transfer_function(volume, tf, cmap, clim, opacity, opacity_unit_distance)
    r = Renderer(volume, tf, device=device, skip=skip, block_size=block_size, interpolation=interpolation)
    return r.render(camera, width=width, height=height, blending=blending, step=step, **kwargs)
