"""Viewer settings: what the page's controls set, validated, and the frames' render settings.

:class:`ViewSettings` wraps the library's :class:`~warpvol.RenderSettings` (blending, step,
interpolation, skip, block size, shading and lighting, isovalue, background: its fields, its
defaults and its checks) and adds what only a viewer has: the preset and colour-map menus and how
coarse frames are while the user moves. Controls are read by name (``settings.ambient``,
``settings.blending``); :meth:`ViewSettings.replace` routes each change to its place. Every value
from the browser goes through it, and a refusal is a ``ValueError`` with a message for the page:
the server never trusts the client.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from .. import limits
from ..settings import RenderSettings
from ..transfer import PRESETS, TransferFunction

#: Colour maps offered in the editor's menu ("preset": the preset's own colours).
COLORMAPS = ("preset", "gray", "bone", "viridis", "magma", "inferno", "plasma", "coolwarm", "hot", "jet")

#: (lo, hi) of each slider: the page cannot ask for more than its control offers, and the server
#: refuses values outside (a subset of what RenderSettings accepts).
LIMITS = {
    "ambient": (0.0, 1.0),
    "diffuse": (0.0, 1.0),
    "specular": (0.0, 1.0),
    "specular_power": (1.0, 128.0),
    "step_factor": (0.1, 4.0),
    "block_size": (2, 16),
    "interactive_scale": (0.1, 1.0),
    "interactive_step_factor": (1.0, 8.0),
}
#: Controls that are RenderSettings fields (or its flat lighting names), read and set through it.
RENDER_CONTROLS = ("blending", "interpolation", "skip", "block_size", "shade", "isovalue", "background",
                   "ambient", "diffuse", "specular", "specular_power", "step", "crop_box")
_LIGHT = ("ambient", "diffuse", "specular", "specular_power")


def _frame_defaults() -> RenderSettings:
    return RenderSettings(pixel="uint8")  # what a page shows: 8-bit frames written by the kernel


@dataclass(frozen=True)
class ViewSettings:
    """What the controls set: the frames' :class:`RenderSettings` and the viewer's own choices.

    Attributes:
        render: The render settings of every frame (its width, height and step are set per
            frame: the widget's size, coarser while moving).
        preset: The transfer-function preset shown in the menu (None: none chosen yet).
        cmap: The colour map of the editor's colour points (``"preset"``: the preset's own).
        interactive_scale: Frame size while moving, as a fraction of the still frame's.
        interactive_step_factor: Step while moving, as a multiple of the still frame's.
    """

    render: RenderSettings = field(default_factory=_frame_defaults)
    preset: str | None = None
    cmap: str = "preset"
    interactive_scale: float = 0.5
    interactive_step_factor: float = 2.0

    def __post_init__(self):
        if not isinstance(self.render, RenderSettings):
            raise ValueError(f"render must be a warpvol.RenderSettings, got {type(self.render).__name__}")
        if self.preset is not None and self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {', '.join(PRESETS)}; got {self.preset!r}")
        if self.cmap not in COLORMAPS:
            raise ValueError(f"cmap must be one of {', '.join(COLORMAPS)}; got {self.cmap!r}")
        for name in ("interactive_scale", "interactive_step_factor"):
            object.__setattr__(self, name, in_range(name, getattr(self, name)))

    def __getattr__(self, name):
        """A control's value, read from the render settings (``settings.ambient``...)."""
        if name.startswith("__") or name not in RENDER_CONTROLS:
            raise AttributeError(name)
        r = self.render
        if name in _LIGHT:
            return getattr(r.lighting, name)
        if name == "shade":
            return r.resolved_shade
        if name == "isovalue":
            return None if r.isovalue is None else r.isovalue[0]
        return getattr(r, name)

    def replace(self, **changes) -> ViewSettings:
        """A validated copy; ValueError (with a message for the page) on a bad or unknown name."""
        own = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - own - set(RENDER_CONTROLS))
        if unknown:
            raise ValueError(f"unknown viewer setting(s) {unknown}")
        render = {k: check(k, changes.pop(k)) for k in list(changes) if k in RENDER_CONTROLS}
        if render:
            try:
                changes["render"] = changes.get("render", self.render).replace(**render)
            except TypeError as exc:  # RenderSettings says TypeError for a wrong kind of value
                raise ValueError(str(exc)) from exc
        return replace(self, **changes)

    def fields(self) -> dict:
        """The fields, not expanded (``render`` stays a RenderSettings)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def in_range(name: str, value) -> float:
    lo, hi = LIMITS[name]
    v = limits.float32(name, value)
    if not lo <= v <= hi:
        raise ValueError(f"{name} must lie in [{lo:g}, {hi:g}], got {v:g}")
    return v


def check(name: str, value):
    """A control's value as the page sent it, converted for RenderSettings (which checks the rest)."""
    if name in LIMITS:  # sliders: their own range first
        v = in_range(name, value)
        if name == "block_size":
            if v != int(v):
                raise ValueError(f"block_size must be an integer, got {value!r}")
            return int(v)
        return v
    if name == "shade" and not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"shade must be true or false, got {value!r}")
    if name == "background":
        return parse_color(value)
    if name == "isovalue":
        return None if value is None else limits.float32(name, value)
    return value


def parse_color(value) -> tuple:
    """'#rrggbb' (the colour picker's) or an RGB triple in 0–1 → (r, g, b) floats."""
    if isinstance(value, str):
        s = value.strip()
        if len(s) in (7, 9) and s[0] == "#":  # '#rrggbbaa' from some pickers: alpha ignored
            try:
                return tuple(int(s[i:i + 2], 16) / 255.0 for i in (1, 3, 5))
            except ValueError:
                pass
        raise ValueError(f"background must be a colour like '#1a2b3c', got {value!r}")
    try:
        rgb = tuple(float(c) for c in value)
    except (TypeError, ValueError):
        rgb = ()
    if len(rgb) != 3 or not all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in rgb):
        raise ValueError(f"background must be 3 numbers in [0, 1], got {value!r}")
    return rgb


def to_hex(rgb) -> str:
    return "#" + "".join(f"{round(255 * c):02x}" for c in rgb)


def frame_settings(s: ViewSettings, width: int, height: int, step: float, interactive: bool = False) -> RenderSettings:
    """The :class:`RenderSettings` of one frame: ``s.render`` at this size and ``step`` (mm);
    interactive frames are ``interactive_scale`` smaller (at least 16 px) with an
    ``interactive_step_factor`` longer step: coarse while moving, full quality at rest."""
    if interactive:
        width = max(16, round(width * s.interactive_scale))
        height = max(16, round(height * s.interactive_scale))
        step *= s.interactive_step_factor
    return s.render.replace(width=int(width), height=int(height), step=step, pixel="uint8")


# -- transfer function <-> the colour/opacity editor's nodes ------------------------------------
def tf_to_nodes(tf: TransferFunction) -> tuple[list, list]:
    """(color_nodes, opacity_nodes) as trame-color-opacity-editor takes them, in data units:
    ``[[value, [r, g, b]], ...]`` and ``[[value, alpha], ...]``."""
    color = [[float(v), [float(c) for c in rgb]] for v, rgb in zip(tf.color_values, tf.colors)]
    opacity = [[float(v), float(a)] for v, a in zip(tf.opacity_values, tf.opacities)]
    return color, opacity


def nodes_to_tf(color_nodes, opacity_nodes, *, opacity_unit_distance=1.0, name="custom") -> TransferFunction:
    """A TransferFunction from the editor's nodes; ValueError (from the constructor) on bad input."""
    def pairs(label, nodes):
        if not isinstance(nodes, (list, tuple)) or len(nodes) < 1:
            raise ValueError(f"{label} points must be a non-empty list, got {nodes!r}")
        try:
            return sorted(((float(n[0]), n[1]) for n in nodes), key=lambda p: p[0])
        except (TypeError, ValueError, IndexError) as exc:
            raise ValueError(f"{label} points must be [value, ...] pairs, got {nodes!r}") from exc

    color = [(v, tuple(c)[:3] if isinstance(c, (list, tuple)) else c) for v, c in pairs("colour", color_nodes)]
    return TransferFunction(color, pairs("opacity", opacity_nodes), opacity_unit_distance=opacity_unit_distance,
                            name=name)


def colormap_nodes(cmap: str, domain, n: int = 9) -> list:
    """``n`` colour nodes sampling a Matplotlib colour map over ``domain``."""
    from matplotlib import colormaps  # noqa: PLC0415

    lo, hi = domain
    cm = colormaps[cmap]
    return [[float(lo + t * (hi - lo)), [float(c) for c in cm(t)[:3]]] for t in np.linspace(0.0, 1.0, n)]


# -- what the page shows of the volume: histogram, labels --------------------------------------------
def histogram(volume, domain, bins: int = 128) -> list:
    """Log-scaled voxel counts over the transfer-function domain, [[value, 0..1], ...] for the editor."""
    import numpy as np  # noqa: PLC0415

    data = volume.data[::2, ::2, ::2] if volume.data.size > 2**24 else volume.data  # a sample is plenty
    counts, edges = np.histogram(data, bins=bins, range=domain)
    h = np.log1p(counts.astype(np.float64))
    h /= max(h.max(), 1e-12)
    return [[float(0.5 * (a + b)), float(c)] for a, b, c in zip(edges[:-1], edges[1:], h)]


def label_state(session) -> dict:
    """The "labels shown" list: every label present but the background, named and coloured."""
    lm = session.labels
    if lm is None:
        return dict(label_items=[], labels_visible=[])
    present = [k for k in lm.labels if k != 0][:256]
    items = [dict(value=k, title=f"{k} {lm.names.get(k, '')}".strip(), props=dict(color=to_hex(lm.color(k)[:3])))
             for k in present]
    return dict(label_items=items, labels_visible=[k for k in present if k not in lm.hidden])
