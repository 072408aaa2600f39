"""Which kernel path takes which scene feature: one table per path, asked in one place.

Each kernel path declares a :class:`PathSupport` beside its kernel (the in-core march in
:mod:`warpvol.resources`, the streamed march in :mod:`warpvol.streaming.kernel`, sort-last
slabs in :mod:`warpvol.distributed.renderer`): for every feature of :data:`FEATURES` whether
it is taken (:data:`SUPPORTED`), taken another way (:class:`Instead`: the renderer falls back,
e.g. one launch per camera) or refused (:class:`Refused`, with what to do instead). A renderer
asks :meth:`PathSupport.check` before it allocates anything; every refusal reads
``"<path> do not take <feature> yet (<why>); <what to do>"``. Adding a scene feature to a
path is its entry here plus its kernel code.

Imports nothing of warpvol's: a ground floor every path can import.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["FEATURES", "SUPPORTED", "Feature", "Instead", "PathSupport", "Refused"]


@dataclass(frozen=True)
class Feature:
    """A scene feature a frame may use.

    ``used`` reads a :class:`~warpvol.RenderConfig` or a :class:`~warpvol.RenderSettings` (the
    fields both have: a path that switches a feature off in its config, as sort-last does with
    depth for composite, asks with the settings); ``label`` is how a message names it (a string
    or a function of what was asked)."""

    name: str
    used: Callable[[object], bool]
    label: str | Callable[[object], str]

    def text(self, what) -> str:
        return self.label(what) if callable(self.label) else self.label


def _on(field: str):
    # a config holds True / a count / a sampling name, settings hold the objects (None or () when unused)
    return lambda what: getattr(what, field, None) not in (None, False, 0, "", ())


#: Every feature a path declares, in the order a refusal names them.
FEATURES: dict[str, Feature] = {f.name: f for f in (
    Feature("blending", lambda w: w.blending != "composite", lambda w: f"blending={w.blending!r}"),
    Feature("texture", lambda w: w.interpolation == "texture", "interpolation='texture'"),
    Feature("stats", _on("stats"), "stats"),
    Feature("depth", _on("depth"), "depth"),
    Feature("batched", _on("batched"), "camera batches"),
    Feature("clip_planes", _on("clip_planes"), "clip_planes"),
    Feature("crop_box", _on("crop_box"), "crop_box"),
    Feature("meshes", _on("meshes"), "meshes"),
    Feature("labels", _on("labels"), "label maps"),
    Feature("channels", lambda w: getattr(w, "channels", 1) > 1, "channels"),
    Feature("slab", _on("slab"), "slab parts"),
)}

#: The path takes the feature in its kernel.
SUPPORTED = "supported"


@dataclass(frozen=True)
class Instead:
    """The path takes the feature another way (``how``); the renderer does the fallback."""

    how: str


@dataclass(frozen=True)
class Refused:
    """The path refuses the feature: ``remedy`` says what to do instead, ``why`` (optional) why.
    Features sharing one Refused are named together in one message."""

    remedy: str
    why: str = ""


class PathSupport:
    """One kernel path's table: ``label`` names the path in messages ("streamed volumes"),
    ``table`` maps every name of :data:`FEATURES` to :data:`SUPPORTED`, an :class:`Instead` or
    a :class:`Refused` (all of them: a new feature must be declared by every path)."""

    def __init__(self, name: str, label: str, table: dict):
        unknown = sorted(set(table) - set(FEATURES))
        missing = [f for f in FEATURES if f not in table]
        if unknown or missing:
            raise ValueError(f"the support table of {name} must declare exactly the features of "
                             f"warpvol.support.FEATURES: unknown {unknown}, missing {missing}")
        bad = [k for k, v in table.items() if not (v == SUPPORTED or isinstance(v, (Instead, Refused)))]
        if bad:
            raise ValueError(f"the support table of {name}: {bad} must be SUPPORTED, Instead or Refused")
        self.name, self.label, self.table = name, label, dict(table)

    def takes(self, feature: str) -> bool:
        """True when the kernel takes ``feature`` itself (not another way, not refused)."""
        return self.table[feature] == SUPPORTED

    def refused(self, what) -> list[str]:
        """The features ``what`` (a config or settings) uses that this path refuses, in table order."""
        return [f.name for f in FEATURES.values() if isinstance(self.table[f.name], Refused) and f.used(what)]

    def message(self, what, names) -> str:
        """The one refusal message, naming ``names`` (features sharing the first one's entry)."""
        entry = self.table[names[0]]
        why = f" ({entry.why})" if entry.why else ""
        labels = ", ".join(FEATURES[n].text(what) for n in names)
        return f"{self.label} do not take {labels} yet{why}; {entry.remedy}"

    def check(self, what) -> None:
        """ValueError (:meth:`message`) when ``what`` uses a feature this path refuses; the
        features refused for the same reason are named together."""
        names = self.refused(what)
        if names:
            first = self.table[names[0]]
            raise ValueError(self.message(what, [n for n in names if self.table[n] is first]))

    def instead(self, what) -> list[str]:
        """The features ``what`` uses that this path takes another way (:class:`Instead`)."""
        return [f.name for f in FEATURES.values() if isinstance(self.table[f.name], Instead) and f.used(what)]

    def check_kernel(self, cfg) -> None:
        """What a kernel factory asks: :meth:`check`, and ValueError when a feature the path takes
        another way reached the kernel (its renderer replaces those first)."""
        self.check(cfg)
        names = self.instead(cfg)
        if names:
            raise ValueError(f"the kernel of {self.name} does not build "
                             f"{', '.join(FEATURES[n].text(cfg) for n in names)}: "
                             f"{'; '.join(self.table[n].how for n in names)} (the renderer's frame config)")

    def __repr__(self) -> str:
        return f"PathSupport({self.name!r})"
