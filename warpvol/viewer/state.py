"""Viewer settings: what the page's controls set, validated, and mapped onto render settings.

:class:`ViewSettings` holds one field per control. The render-facing fields carry the names of
``warpvol.RenderSettings`` (blending, step, interpolation, skip, block_size, shade, lighting,
isovalue, background), so :func:`render_settings` is a 1:1 mapping. Every value that arrives
from the browser goes through :meth:`ViewSettings.replace`, which raises ``ValueError`` with a
message fit for the page; the server never trusts the client.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from .. import limits
from ..march import BLENDINGS, INTERPOLATIONS, SKIPS
from ..transfer import PRESETS, TransferFunction

#: Colour maps offered in the editor's menu ("preset": the preset's own colours).
COLORMAPS = ("preset", "gray", "bone", "viridis", "magma", "inferno", "plasma", "coolwarm", "hot", "jet")

#: (lo, hi) of each numeric control; the slider spans it and the server refuses values outside.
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
CHOICES = {
    "blending": BLENDINGS,
    "interpolation": INTERPOLATIONS,
    "skip": ("auto",) + SKIPS,
    "preset": PRESETS,
    "cmap": COLORMAPS,
}


@dataclass(frozen=True)
class ViewSettings:
    """Everything the controls set. ``step_factor`` is the step in units of the smallest voxel
    spacing (0.5: the renderer's default); ``isovalue`` is in data units (None: the middle of the
    transfer function's domain); ``background`` is RGB in 0–1. While the mouse moves or a slider
    is dragged, frames render at ``interactive_scale`` of the size and ``interactive_step_factor``
    times the step."""

    preset: str = "ct-bone"
    cmap: str = "preset"
    blending: str = "composite"
    isovalue: float | None = None
    shade: bool = False
    ambient: float = 0.1
    diffuse: float = 0.7
    specular: float = 0.2
    specular_power: float = 10.0
    step_factor: float = 0.5
    interpolation: str = "texture"
    skip: str = "auto"
    block_size: int = 4
    background: tuple = (0.0, 0.0, 0.0)
    interactive_scale: float = 0.5
    interactive_step_factor: float = 2.0

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, check(f.name, getattr(self, f.name)))

    def replace(self, **changes) -> ViewSettings:
        """A validated copy; unknown names raise ValueError."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown viewer setting(s) {sorted(unknown)}")
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)


def check(name: str, value):
    """``value`` converted for setting ``name``, or ValueError saying what is allowed."""
    if name in CHOICES:
        if value not in CHOICES[name]:
            raise ValueError(f"{name} must be one of {', '.join(CHOICES[name])}; got {value!r}")
        return value
    if name == "shade":
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"shade must be true or false, got {value!r}")
        return bool(value)
    if name == "background":
        return parse_color(value)
    if name == "isovalue":
        return None if value is None else _number(name, value)
    lo, hi = LIMITS[name]
    v = _number(name, value)
    if not lo <= v <= hi:
        raise ValueError(f"{name} must lie in [{lo:g}, {hi:g}], got {v:g}")
    if name == "block_size":
        if v != int(v):
            raise ValueError(f"block_size must be an integer, got {value!r}")
        return int(v)
    return v


def _number(name, value) -> float:
    return limits.float32(name, value)  # the value ends up in a kernel argument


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


def render_settings(s: ViewSettings, width: int, height: int, *, default_step: float, tf_domain,
                    interactive: bool = False) -> dict:
    """The frame's render settings, named as ``warpvol.RenderSettings`` fields.

    Interactive frames are ``interactive_scale`` smaller (at least 16 px) with a
    ``interactive_step_factor`` larger step: coarse while moving, full quality at rest.
    """
    step = s.step_factor * 2.0 * default_step  # default_step is half the smallest spacing
    if interactive:
        width = max(16, round(width * s.interactive_scale))
        height = max(16, round(height * s.interactive_scale))
        step *= s.interactive_step_factor
    iso = s.isovalue if s.isovalue is not None else 0.5 * (tf_domain[0] + tf_domain[1])
    return dict(
        width=int(width), height=int(height), blending=s.blending, step=step,
        interpolation=s.interpolation, skip=s.skip, block_size=s.block_size, shade=s.shade,
        lighting=dict(ambient=s.ambient, diffuse=s.diffuse, specular=s.specular, specular_power=s.specular_power),
        isovalue=iso if s.blending == "isosurface" else None,
        background=s.background, pixel="uint8",
    )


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
