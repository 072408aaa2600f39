"""The frozen, hashable description of which kernel a frame needs."""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..modes.registry import BLEND_MODES, INTERPOLATIONS, RAYS, SKIP_MODES, blend_modes

#: Pixel types the kernel can write: float32 premultiplied RGBA, or RGBA8 packed in a uint32.
PIXELS = ("float32", "uint8")
OUTPUTS = PIXELS  # the name before 0.3
#: What a kernel of detector rays writes per pixel: one float32 (the DRR modes' value).
DETECTOR_PIXELS = ("scalar",)


def check_choice(name: str, value, valid) -> str:
    """``value`` if it is one of ``valid``, else ValueError listing them."""
    if not isinstance(value, str) or value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid values are {', '.join(valid)}")
    return value


@dataclass(frozen=True)
class RenderConfig:
    """What one render needs; each distinct value gets its own compiled kernel.

    Made from :class:`warpvol.RenderSettings` by ``settings.config()``. Every feature a
    configuration does not use is left out of its kernel at code-generation time
    (``wp.static``), so an unshaded composite kernel holds no gradient code, a MIP kernel no
    compositing, a texture kernel no software trilinear path, and so on.

    Attributes:
        blending: A registered blend mode (:data:`warpvol.BLENDINGS`).
        interpolation: ``"texture"`` or ``"exact"``.
        skip: A registered skip mode (:data:`warpvol.SKIPS`), never ``"auto"``.
        shade: Gradient shading (lit blend modes only).
        gradient_opacity: Gradient-magnitude opacity (composite only).
        jitter: Seeded random lattice offset per pixel.
        early_termination: Stop at an opacity threshold (modes that can).
        stats: Count samples, skip-map lookups and march steps per ray.
        depth: Write the isosurface hit distance per pixel.
        pixel: ``"float32"`` premultiplied RGBA or ``"uint8"`` RGBA8 (packed in a uint32); a
            DRR's ``"scalar"`` (one float32). ``RenderSettings.pixel``'s name (before 0.3.1:
            ``output``, still read as :attr:`output`).
        batched: One launch over N cameras (launch dim (N, H, W), rays from an array).
        labels: A label map in the ray (:class:`warpvol.LabelMap`) and how it is sampled:
            ``"nearest"`` or ``"smooth"``; ``""`` for none.
        channels: Channels read per sample (:class:`warpvol.Channels`), 1 to 4.
        combine: How channels combine (:data:`warpvol.scene.channels.COMBINES`); ``""`` for one channel.
        slab: Render one slab of a sort-last decomposition (:mod:`warpvol.march.slab`): the
            volume argument is a sub-array with its owned box; exact interpolation, no skipping.
        clip_planes: How many clip planes cut the rays (0..6; their values are ray parameters).
        crop_box: A crop box cuts the rays (its values are ray parameters).
        meshes: Opaque meshes end the rays and lie under the volume (warpvol/scene/mesh.py).
        rays: ``"camera"`` (a :class:`~warpvol.Camera`'s, RGBA pixels) or ``"detector"`` (a
            :class:`~warpvol.DetectorCamera`'s: a DRR mode, ``pixel="scalar"``, batched).
    """

    blending: str = "composite"
    interpolation: str = "texture"
    skip: str = "none"
    shade: bool = False
    gradient_opacity: bool = False
    jitter: bool = False
    early_termination: bool = True
    stats: bool = False
    depth: bool = False
    pixel: str = "float32"
    batched: bool = False
    slab: bool = False
    clip_planes: int = 0
    crop_box: bool = False
    meshes: bool = False
    # -- scene layers (warpvol/scene/layers.py): at their defaults a kernel holds none of their code
    labels: str = ""
    channels: int = 1
    combine: str = ""
    rays: str = "camera"

    def __post_init__(self):
        check_choice("rays", self.rays, RAYS)
        check_choice("blending", self.blending, tuple(blend_modes(self.rays)))
        check_choice("interpolation", self.interpolation, INTERPOLATIONS)
        check_choice("skip", self.skip, tuple(SKIP_MODES))
        check_choice("pixel", self.pixel, PIXELS if self.rays == "camera" else DETECTOR_PIXELS)
        if self.rays == "detector":
            check_detector(self)
        # Features a blend mode cannot use are switched off, so one scene never builds two
        # kernels that differ only in dead code.
        mode = self.mode
        if self.slab and (self.interpolation != "exact" or self.skip != "none" or self.batched):
            raise ValueError(f"a slab render samples with interpolation='exact', skip='none' and one camera, got "
                             f"interpolation={self.interpolation!r}, skip={self.skip!r}, batched={self.batched}")
        for flag, allowed in (("shade", mode.lit), ("gradient_opacity", mode.gradient_opacity),
                              ("early_termination", mode.early_termination), ("depth", mode.depth)):
            if not allowed:
                object.__setattr__(self, flag, False)
        check_layers(self)

    @property
    def output(self) -> str:
        """The pixel type under its name before 0.3.1 (``output`` now means a DRR's quantity only)."""
        return self.pixel

    @property
    def mode(self):
        return blend_modes(self.rays)[self.blending]

    @property
    def samples_gradient(self) -> bool:
        """True when the kernel evaluates the volume gradient."""
        return self.shade or self.gradient_opacity

    def left_out(self) -> tuple[str, ...]:
        """Names of the code paths this configuration's kernel does not contain.

        Every other registered blend and skip mode is one (its ``code_path``), besides the
        features switched off here.
        """
        out = []
        if not self.samples_gradient:
            out.append("gradients")
        if not self.shade:
            out.append("lighting")
        out += [m.code_path for name, m in blend_modes(self.rays).items() if name != self.blending]
        if not self.batched:
            out.append("camera batches")
        if not self.slab:
            out.append("slab clipping")
        out.append("exact trilinear" if self.interpolation == "texture" else "texture sampling")
        if SKIP_MODES[self.skip].build is None:
            out.append("skip maps")
        out += [m.code_path for name, m in SKIP_MODES.items() if name != self.skip and m.build is not None]
        for flag, name in (("jitter", "jitter"), ("early_termination", "early ray termination"),
                           ("stats", "statistics"), ("depth", "depth")):
            if not getattr(self, flag):
                out.append(name)
        out.append("8-bit encoding" if self.pixel == "float32" else "float32 output")
        if self.clip_planes == 0:
            out.append("clip planes")
        if not self.crop_box:
            out.append("crop box")
        if not self.meshes:
            out.append("meshes")
        if not self.labels:
            out.append("label maps")
        if self.channels == 1:
            out.append("channels")
        return tuple(out)

    def key(self) -> str:
        # The layer fields only when used: a plain scene's key is what it was before them.
        return ",".join(f"{f.name}={getattr(self, f.name)}" for f in fields(self)
                        if f.name not in _LAYER_DEFAULTS or getattr(self, f.name) != _LAYER_DEFAULTS[f.name])


_LAYER_DEFAULTS = {"labels": "", "channels": 1, "combine": "", "rays": "camera"}
LABEL_SAMPLINGS = ("nearest", "smooth")
COMBINES = ("additive", "max", "over")


def check_detector(cfg: RenderConfig) -> None:
    """ValueError unless a configuration of detector rays asks only for what they have: one
    float32 per pixel of a camera batch, the exact trilinear path, clip planes and a crop box."""
    if not cfg.batched or cfg.interpolation != "exact":
        raise ValueError("detector rays march a batch of views (batched=True) with interpolation='exact', got "
                         f"batched={cfg.batched}, interpolation={cfg.interpolation!r}")
    extra = [f for f in ("shade", "gradient_opacity", "jitter", "stats", "depth", "slab", "meshes")
             if getattr(cfg, f)] + (["labels"] if cfg.labels else []) + (["channels"] if cfg.channels != 1 else [])
    if extra:
        raise ValueError(f"detector rays (DRRs) have no {', '.join(extra)}; leave them at their defaults")


def check_layers(cfg: RenderConfig) -> None:
    """ValueError unless the label and channel fields are valid and the blending takes them."""
    mode = cfg.mode
    if cfg.labels:
        check_choice("label sampling", cfg.labels, LABEL_SAMPLINGS)
        if not mode.labels:
            takes = [n for n, m in BLEND_MODES.items() if m.labels]
            raise ValueError(f"blending={cfg.blending!r} cannot draw a label map; use {' or '.join(takes)}")
    if isinstance(cfg.channels, bool) or not isinstance(cfg.channels, int) or not 1 <= cfg.channels <= 4:
        raise ValueError(f"channels must be an int in 1..4, got {cfg.channels!r}")
    if cfg.channels > 1:
        check_choice("combine", cfg.combine, COMBINES)
        if not mode.channels:
            takes = [n for n, m in BLEND_MODES.items() if m.channels]
            raise ValueError(f"blending={cfg.blending!r} cannot combine channels; use one of {', '.join(takes)}")
    elif cfg.combine:
        raise ValueError(f"combine={cfg.combine!r} needs channels > 1")
