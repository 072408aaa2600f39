"""Every per-frame choice of a render in one frozen, validated, hashable object.

:class:`RenderSettings` is what a frame is made from: image size, blending, step, skipping,
lighting (:class:`Lighting`), output type and so on. It is validated once, in
``__post_init__``: a bad value raises there, naming the field, the value and what is allowed,
before anything reaches a kernel. Defaults live here and nowhere else.

``render(**kwargs)`` and ``Renderer.render(**kwargs)`` build one from keyword arguments
(:meth:`RenderSettings.from_kwargs` also takes the flat lighting names PyVista uses:
``ambient``, ``diffuse``, ``specular``, ``specular_power``, ``light_direction``).
"""

from __future__ import annotations

import functools
import math
import os
import sys
import warnings
from dataclasses import dataclass, field, fields, replace

import numpy as np

from . import limits
from .conventions import (DEFAULT_BLOCK_SIZE, DEFAULT_ERT, DEFAULT_MAX_SAMPLES, MAX_BLOCK_SIZE, MAX_ISOVALUES,
                          MIN_BLOCK_SIZE, default_step)
from .scene.clip import clip_planes_from, crop_box_from
from .march.config import PIXELS, check_choice
from .scene.mesh import meshes_from
from .modes.registry import BLEND_MODES, INTERPOLATIONS, SKIP_MODES

__all__ = ["PIXELS", "Appearance", "Lighting", "Output", "RenderSettings", "Skipping"]


_LIGHTING_NAMES = {"ambient": "ambient", "diffuse": "diffuse", "specular": "specular",
                   "specular_power": "specular_power", "light_direction": "direction"}


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


def _optional_pair(name: str, value, *, ordered: str) -> tuple[float, float] | None:
    if value is None:
        return None
    a, b = limits.float32_vector(name, value, 2)
    if (ordered == "<=" and not a <= b) or (ordered == "<" and not a < b):
        raise ValueError(f"{name} must be (lo, hi) with lo {ordered} hi, got {value!r}")
    return a, b


def _background(value) -> tuple[float, float, float] | None:
    if value is None:
        return None
    if isinstance(value, str):
        from matplotlib.colors import to_rgb  # noqa: PLC0415  (only for colour names)

        try:
            value = to_rgb(value)
        except ValueError as exc:
            raise ValueError(f"background {value!r} is not a colour name; give (r, g, b) in 0..1 or a "
                             "Matplotlib colour name") from exc
    rgb = limits.float32_vector("background", value, 3)
    if not all(0.0 <= c <= 1.0 for c in rgb):
        raise ValueError(f"background must be (r, g, b) with components in 0..1, got {value!r}")
    return rgb


@dataclass(frozen=True)
class Lighting:
    """Blinn-Phong lighting with PyVista's names and defaults.

    Args:
        ambient, diffuse, specular: Coefficients >= 0.
        specular_power: Exponent > 0.
        direction: World vector pointing towards the light; ``None`` is a headlight (the light
            sits at the eye, as in PyVista's default).
    """

    ambient: float = 0.1
    diffuse: float = 0.7
    specular: float = 0.2
    specular_power: float = 10.0
    direction: tuple | None = None

    def __post_init__(self):
        for name in ("ambient", "diffuse", "specular"):
            _set(self, name, limits.float32(name, getattr(self, name), lo=0.0))
        _set(self, "specular_power", limits.positive("specular_power", self.specular_power))
        if self.direction is not None:
            d = limits.float32_vector("light_direction", self.direction, 3)
            n = math.sqrt(sum(x * x for x in d))
            if not (math.isfinite(n) and n > 0):
                raise ValueError(f"light_direction must be a finite non-zero vector, got {self.direction!r}")
            _set(self, "direction", tuple(x / n for x in d))


@dataclass(frozen=True)
class RenderSettings:
    """What one frame is made from. Frozen and hashable; :meth:`replace` makes a changed copy.

    Args:
        width, height: Image size in pixels (``width * height`` < 2**31).
        blending: A registered blend mode (:data:`warpvol.BLENDINGS`, one file each in
            :mod:`warpvol.modes`): ``composite``, ``maximum``, ``minimum``, ``average``,
            ``additive``, ``isosurface``, ``attenuation``.
        step: Sample spacing along each ray in mm; ``None`` is half the smallest voxel spacing.
        interpolation: ``"texture"`` (hardware trilinear on CUDA) or ``"exact"`` (float32
            software trilinear).
        skip: Empty-space skipping: ``"auto"`` (the blending's measured choice) or one of
            :data:`warpvol.SKIPS`.
        block_size: Edge of a skip block in voxels, 2..16.
        shade: Gradient (Blinn-Phong) shading for ``composite`` and ``isosurface``; ``None`` (the
            default): on for ``isosurface``, whose unshaded surface is a flat silhouette, off
            otherwise (PyVista's default). :attr:`resolved_shade` is what a frame uses.
        lighting: The :class:`Lighting` used when ``shade`` is on.
        gradient_opacity: (g_lo, g_hi) in data units per mm: opacity scaled by a ramp of
            |gradient|, 0 below g_lo and 1 above g_hi (VTK's gradient opacity; composite only).
        isovalue: One value or up to four, data units, for ``blending="isosurface"``.
        jitter: Offset each pixel's sample lattice by a random fraction of a step.
        seed: Seed of the jitter, 0..2**31-1.
        early_termination: Stop composite rays at this opacity in (0, 1]; ``None`` or 1 disables.
        window: (lo, hi) data range for the projections; the transfer-function domain if None.
        pixel: ``"float32"``: (H, W, 4) premultiplied RGBA float32, for analysis and error
            measurement. ``"uint8"``: (H, W, 4) 8-bit RGBA written by the kernel itself,
            composited on ``background`` (alpha 255), or premultiplied RGBA8 when
            ``background`` is None: for display, movies and anything sent over a wire (a
            quarter of the bytes to copy).
        background: RGB in 0..1 (or a colour name) that ``uint8`` frames are composited on.
        stats: Count samples, skip-map lookups and march steps per ray.
        depth: For ``isosurface``: the hit distance per pixel (mm along the ray).
        max_samples: Refuse steps that would need more samples per ray than this.
        lod_factor: Streamed volumes only (issue #20): a sample is drawn from the coarsest level
            whose voxels are at most ``lod_factor`` times the pixel footprint at its depth; 0 is
            always level 0 (full resolution), larger is coarser and faster. In-core frames ignore it.
        clip_planes: Up to 6 :class:`~warpvol.ClipPlane`\\ s or ``(point, normal)`` pairs, world
            mm; each keeps the half-space its normal points into (docs/scene.md).
        crop_box: A :class:`~warpvol.CropBox` (axis-aligned or oriented) or world bounds
            ``(xmin, xmax, ymin, ymax, zmin, zmax)`` mm; only what lies inside is drawn.
        meshes: Opaque :class:`~warpvol.Mesh`\\ es (or ``pyvista.PolyData``) inside the volume: rays
            stop at them and the volume is composited over their shaded colour (docs/scene.md).

    ``dtype=`` is the name ``pixel`` had before 0.3 (it also named the raw-file, volume and Warp
    types): still taken, with a DeprecationWarning, until 0.4.

    The derived sub-objects :attr:`appearance`, :attr:`skipping` and :attr:`output` are frozen
    too: each holds exactly what one consumer reads, so it is that consumer's cache key.
    """

    width: int = 512
    height: int = 512
    blending: str = "composite"
    step: float | None = None
    interpolation: str = "texture"
    skip: str = "auto"
    block_size: int = DEFAULT_BLOCK_SIZE
    shade: bool | None = None
    lighting: Lighting = field(default_factory=Lighting)
    gradient_opacity: tuple | None = None
    isovalue: tuple | None = None
    jitter: bool = False
    seed: int = 0
    early_termination: float | None = DEFAULT_ERT
    window: tuple | None = None
    pixel: str = "float32"
    background: tuple | None = (0.0, 0.0, 0.0)
    stats: bool = False
    depth: bool = False
    max_samples: int = DEFAULT_MAX_SAMPLES
    lod_factor: float = 1.0  # streaming (warpvol/streaming): not part of config(), appearance or skipping
    clip_planes: tuple = ()
    crop_box: object = None
    meshes: tuple = ()

    def __post_init__(self):
        w = limits.int32("width", self.width, lo=1)
        h = limits.int32("height", self.height, lo=1)
        if w * h > limits.INT32_MAX:
            raise ValueError(f"width * height = {w * h} pixels is over the 2**31 - 1 a launch can index")
        _set(self, "width", w)
        _set(self, "height", h)
        check_choice("blending", self.blending, tuple(BLEND_MODES))
        check_choice("interpolation", self.interpolation, INTERPOLATIONS)
        check_choice("skip", self.skip, ("auto",) + tuple(SKIP_MODES))
        check_choice("pixel", self.pixel, PIXELS)
        if self.step is not None:
            _set(self, "step", limits.positive("step", self.step))
        _set(self, "block_size", limits.int32("block_size", self.block_size, lo=MIN_BLOCK_SIZE, hi=MAX_BLOCK_SIZE))
        if not isinstance(self.lighting, Lighting):
            raise TypeError(f"lighting must be a warpvol.Lighting, got {type(self.lighting).__name__}")
        for name in ("shade", "jitter", "stats", "depth"):
            if name == "shade" and self.shade is None:
                continue
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
            _set(self, name, bool(getattr(self, name)))
        _set(self, "seed", limits.int32("seed", self.seed, lo=0))
        _set(self, "max_samples", limits.int32("max_samples", self.max_samples, lo=1))
        _set(self, "lod_factor", limits.float32("lod_factor", self.lod_factor, lo=0.0))
        if self.early_termination is not None:
            _set(self, "early_termination", limits.float32("early_termination", self.early_termination, lo=0.0,
                                                           hi=1.0, lo_open=True))
        _set(self, "window", _optional_pair("window", self.window, ordered="<="))
        _set(self, "gradient_opacity", _optional_pair("gradient_opacity", self.gradient_opacity, ordered="<"))
        _set(self, "background", _background(self.background))
        self._check_isovalue()
        _set(self, "clip_planes", clip_planes_from(self.clip_planes))  # warpvol/scene/clip.py
        _set(self, "crop_box", crop_box_from(self.crop_box))
        _set(self, "meshes", meshes_from(self.meshes))  # warpvol/scene/mesh.py
        # One image row is one stride of the (H, W) image (and of the (H, W, 3) stats array).
        w, h, fix = self.width, self.height, "use a smaller width"
        limits.check_strides(f"a {w}x{h} {self.pixel} frame", (h, w), self.pixel_bytes, fix)
        if self.stats:
            limits.check_strides(f"the stats of a {w}x{h} frame", (h, w, 3), 4, fix)

    def _check_isovalue(self):
        if self.isovalue is None:
            if self.mode.needs_isovalue:
                raise ValueError(f"blending={self.blending!r} needs isovalue= (one value or a list of up to "
                                 f"{MAX_ISOVALUES}, data units)")
            return
        items = self.isovalue if isinstance(self.isovalue, (tuple, list, np.ndarray)) else (self.isovalue,)
        try:
            # True would become 1.0: a flag passed where a value belongs is refused, not read as one.
            if any(isinstance(v, (bool, np.bool_, str, bytes)) for v in np.ravel(np.asarray(items, dtype=object))):
                raise TypeError
            vals = [float(v) for v in np.atleast_1d(np.asarray(items, dtype=np.float64)).reshape(-1)]
        except (TypeError, ValueError):
            vals = []
        if not 1 <= len(vals) <= MAX_ISOVALUES:
            raise ValueError(f"isovalue must be 1 to {MAX_ISOVALUES} finite numbers in data units (not True/False), "
                             f"got {self.isovalue!r}")
        _set(self, "isovalue", tuple(limits.float32("isovalue", v) for v in vals))

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def from_kwargs(cls, base: RenderSettings | None = None, **kwargs) -> RenderSettings:
        """``base`` (the defaults when None) with ``kwargs`` applied; see :meth:`replace`."""
        return (cls() if base is None else base).replace(**kwargs)

    def replace(self, **kwargs) -> RenderSettings:
        """A validated copy with ``kwargs`` changed.

        Besides the fields, takes PyVista's flat lighting names ``ambient``, ``diffuse``,
        ``specular``, ``specular_power`` and ``light_direction``. An unknown name raises
        TypeError listing the valid ones (a setting is applied or refused, never dropped).
        """
        if not kwargs:
            return self
        _deprecated_dtype(kwargs)
        light = {_LIGHTING_NAMES[k]: kwargs.pop(k) for k in list(kwargs) if k in _LIGHTING_NAMES}
        valid = {f.name for f in fields(self)}
        unknown = sorted(set(kwargs) - valid)
        if unknown:
            raise TypeError(f"unknown render setting(s) {', '.join(unknown)}; valid names are "
                            f"{', '.join(sorted(valid | set(_LIGHTING_NAMES)))}")
        if light:
            kwargs["lighting"] = replace(kwargs.get("lighting", self.lighting), **light)
        if isinstance(kwargs.get("isovalue"), (list, np.ndarray)):
            kwargs["isovalue"] = tuple(np.atleast_1d(kwargs["isovalue"]).tolist())
        for name in ("window", "gradient_opacity", "background"):
            if isinstance(kwargs.get(name), (list, np.ndarray)):
                kwargs[name] = tuple(np.ravel(kwargs[name]).tolist())
        return replace(self, **kwargs)

    # -- derived ----------------------------------------------------------------------------
    @property
    def pixel_bytes(self) -> int:
        """Bytes of one device pixel: 16 (float32 RGBA) or 4 (RGBA8 packed in a uint32)."""
        return 4 if self.pixel == "uint8" else 16

    @property
    def dtype(self) -> str:
        """Deprecated name of :attr:`pixel` (until 0.4)."""
        warnings.warn("RenderSettings.dtype is now RenderSettings.pixel; dtype goes in 0.4", DeprecationWarning,
                      stacklevel=2)
        return self.pixel

    def _derived(self, name, make):
        value = self.__dict__.get(name)
        if value is None:  # made once per settings object: these are on every frame's path
            value = make()
            object.__setattr__(self, name, value)
        return value

    @property
    def appearance(self) -> Appearance:
        """What the kernel's property struct is made of (besides the step and transfer function)."""
        return self._derived("_appearance", lambda: Appearance(
            self.lighting, self.early_termination, self.window, self.gradient_opacity, self.isovalue,
            self.background))

    @property
    def skipping(self) -> Skipping:
        """What the skip maps are built from: block edge, occupancy rule and the fields it reads."""
        def make():
            rule = self.mode.occupancy
            uses = set(rule.uses)
            return Skipping(self.block_size, rule, self.window if "window" in uses else None,
                            self.isovalue if "isovalue" in uses else None)

        return self._derived("_skipping", make)

    @property
    def output(self) -> Output:
        """The frame's size and pixel type."""
        return self._derived("_output", lambda: Output(self.width, self.height, self.pixel))

    @property
    def mode(self):
        """The blend mode's registry entry (:class:`warpvol.march.registry.BlendMode`)."""
        return BLEND_MODES[self.blending]

    @property
    def resolved_shade(self) -> bool:
        """The concrete shading: ``shade``, or for ``None`` on for isosurface only."""
        return self.blending == "isosurface" if self.shade is None else self.shade

    @property
    def resolved_skip(self) -> str:
        """The concrete skip mode: ``"auto"`` resolved by the blend mode's measured choice."""
        return self.mode.auto_skip if self.skip == "auto" else self.skip

    @property
    def clipping(self) -> tuple:
        """``(clip_planes, crop_box)``: what the ray parameters' clip values are made of."""
        return (self.clip_planes, self.crop_box)

    def step_for(self, spacing) -> float:
        """The step in mm for a volume of this spacing (x, y, z) mm."""
        return default_step(spacing) if self.step is None else self.step

    def config(self):
        """The :class:`~warpvol.march.RenderConfig` (which kernel) these settings need."""
        return self._derived("_config", self._make_config)

    def _make_config(self):
        from .march.config import RenderConfig  # noqa: PLC0415

        ert = self.early_termination
        return RenderConfig(
            blending=self.blending,
            interpolation=self.interpolation,
            skip=self.resolved_skip,
            shade=self.resolved_shade,
            gradient_opacity=self.gradient_opacity is not None,
            jitter=self.jitter,
            early_termination=ert is not None and ert < 1.0,
            stats=self.stats,
            depth=self.depth,
            pixel=self.pixel,
            clip_planes=len(self.clip_planes),
            crop_box=self.crop_box is not None,
            meshes=bool(self.meshes),
        )


def _user_stacklevel() -> int:
    """The ``stacklevel`` that points a warning at the first caller outside warpvol."""
    package = os.path.dirname(os.path.abspath(__file__))
    frame, level = sys._getframe(1), 1  # the frame calling warnings.warn
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package + os.sep):
        frame, level = frame.f_back, level + 1
    return level


def _deprecated_dtype(kwargs: dict) -> None:
    """``dtype=`` (the name before 0.3) becomes ``pixel=``, with a DeprecationWarning."""
    if "dtype" not in kwargs:
        return
    value = kwargs.pop("dtype")
    warnings.warn("the render setting dtype= is now pixel= (dtype also names raw-file and volume types); "
                  "dtype= goes in 0.4", DeprecationWarning, stacklevel=_user_stacklevel())
    if "pixel" in kwargs and kwargs["pixel"] != value:
        raise ValueError(f"give pixel= only (dtype={value!r} is its old name), not both")
    kwargs["pixel"] = value


_dataclass_init = RenderSettings.__init__


@functools.wraps(_dataclass_init)  # inspect.signature(RenderSettings) stays the fields'
def _init(self, *args, **kwargs):
    _deprecated_dtype(kwargs)
    _dataclass_init(self, *args, **kwargs)


RenderSettings.__init__ = _init  # RenderSettings(dtype=...) keeps working for one release


@dataclass(frozen=True)
class Appearance:
    """The settings the kernel's :class:`~warpvol.march.params.PropertyParams` are made of.

    :func:`warpvol.march.params.property_params` reads nothing else of the settings, so with the
    step (and the renderer's transfer function) this is a complete cache key for that struct.
    """

    lighting: Lighting
    early_termination: float | None
    window: tuple | None
    gradient_opacity: tuple | None
    isovalue: tuple | None
    background: tuple | None


@dataclass(frozen=True)
class Skipping:
    """What the skip maps of one block edge are built from (with the transfer function).

    ``occupancy`` is the blending's :class:`~warpvol.skipmaps.OccupancyRule`; ``window`` and
    ``isovalue`` are set only when the rule reads them, so blendings that share a rule share maps.
    """

    block_size: int
    occupancy: object
    window: tuple | None
    isovalue: tuple | None


@dataclass(frozen=True)
class Output:
    """A frame's size and pixel type (``"float32"`` or ``"uint8"``)."""

    width: int
    height: int
    pixel: str

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)
