"""Which march kernels a viewer has built, what to build ahead of use, and what to call each.

Warp compiles a kernel variant the first time it is launched: 1–6 s each on a 2-core CPU with an
empty cache. A viewer is likely to need, besides the kernel of its first frame: every blending of
its menu, shading on for the lit ones, a crop box, and, for the samples-per-ray readout, each of
these with its counters (``stats``). :class:`KernelPlan` lists them most likely first;
:meth:`Session.warm_up_one` builds one at a time while the viewer is idle, and the page's chip
names the one a frame waits for (:func:`describe`).
"""

from __future__ import annotations

import dataclasses

from ..march import BLEND_MODES


def describe(cfg) -> str:
    """What a kernel draws, for the page's chip and the log: ``"maximum"``, ``"isosurface, shaded"``,
    ``"composite, cropped"``, ``"the samples-per-ray counter of maximum"``."""
    name = cfg.blending + (", shaded" if cfg.shade else "") + (", cropped" if cfg.crop_box else "")
    if getattr(cfg, "labels", ""):
        name += ", with labels"
    return f"the samples-per-ray counter of {name}" if cfg.stats else name


class KernelPlan:
    """The kernels built in this viewer and those still to build ahead of use.

    Args:
        config: ``config(quality, stats=False, **view_setting_changes)`` → the RenderConfig a frame
            of that quality would use with those settings changed (the session's).
    """

    def __init__(self, config):
        self._config = config
        self.built: set = set()
        self.failed: set = set()  # tried ahead and refused: a real frame reports why, not tried again
        self._queue: list | None = None  # made on first use: the first frame's settings come first
        self._urgent: list = []  # asked for by a readout: before the rest

    def reset(self) -> None:
        """A new volume: plan again (kernels already built stay built)."""
        self._queue = None

    def _try(self, quality, stats=False, **changes):
        try:
            return self._config(quality, stats=stats, **changes)
        except ValueError:  # a combination the settings refuse: never asked for, never built
            return None

    def _plan(self, blendings) -> list:
        lit = [b for b in blendings if BLEND_MODES[b].lit]
        now = [self._try("still"), self._try("interactive")]  # the current choice
        others = [self._try(q, blending=b, shade=False) for b in blendings for q in ("still", "interactive")]
        shaded = [self._try("still", blending=b, shade=True) for b in lit]
        counters = [self._try("still", True)] + [self._try("still", True, blending=b, shade=False) for b in blendings] \
            + [self._try("still", True, blending=b, shade=True) for b in lit]  # the readout's
        crop = [dataclasses.replace(k, crop_box=True) for k in now + counters[:1] if k is not None]  # a crop slider
        return [k for k in now + others + shaded + counters + crop if k is not None]

    def pending(self, blendings) -> bool:
        """Whether a kernel is left to build ahead (the plan is made on the first call)."""
        if self._queue is None:
            self._queue = list(dict.fromkeys(self._plan(blendings)))
        done = self.built | self.failed
        self._urgent = [k for k in self._urgent if k not in done]
        self._queue = [k for k in self._queue if k not in done]
        return bool(self._urgent or self._queue)

    def next(self):
        """The kernel :meth:`pop` gives next, or None."""
        return (self._urgent or self._queue or [None])[0]

    def pop(self):
        for q in (self._urgent, self._queue or []):
            if q:
                return q.pop(0)
        return None

    def first(self, cfg) -> None:
        """Build ``cfg`` before the rest (a readout waits for it)."""
        if cfg not in self.built and cfg not in self.failed and cfg not in self._urgent:
            self._urgent.append(cfg)
