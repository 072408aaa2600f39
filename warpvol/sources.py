"""Where a :class:`~warpvol.Renderer`'s voxels come from: the volume-source protocol and its registry.

A renderer keeps the frame paths (settings, transfer function, rays, launch, frames) and
asks its *source* for the rest. Two sources implement :class:`VolumeSource`: the in-core
resources (:class:`warpvol.resources.InCoreSource`: the volume's texture or float32 copy and
its skip maps) and the brick stream (:class:`warpvol.streaming.source.BrickStream`: a pool of
bricks and page tables over a :class:`~warpvol.MultiscaleVolume`).

The renderer does not import the streaming package: a kind of source other than in-core
registers itself here (:func:`register_source`, which :mod:`warpvol.streaming` calls when it
is imported, as ``import warpvol`` does) with the rule that says which inputs it takes, and
:func:`claimed_source` asks the registered rules. Imports nothing of warpvol's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

__all__ = ["SourceDoors", "SourceKind", "VolumeSource", "claimed_source", "register_source"]


class VolumeSource(Protocol):
    """What a :class:`~warpvol.Renderer` asks of its source (a description; nothing inherits it).

    Attributes:
        support: The kernel path's :class:`~warpvol.support.PathSupport` (what it takes).
        volume: Level-0 geometry (a :class:`~warpvol.Volume`, or a multiscale level).
        value_source: What transfer-function defaults read (the volume, or a sample of it).
        value_scale: What the kernel's samples are multiplied by to give data values.
        progressive: True when frames refine over time (``render`` then repeats frames
            until ``refining`` is False, and the viewer draws one frame at a time).
        refining: True while data the last frame asked for is still arriving.
        last_tf_update_ms: Time of the last skip-map rebuild (None where there is none).
        exports: Attribute names the renderer hands on to the source (``r.pool`` of a stream);
            ``absent``: why a name the other source has is missing (``r.texture`` of a stream).
        frame_options: Per call (``"render"``, ``"render_device"``), keyword arguments the
            source takes besides the settings' fields (``max_bricks`` for a stream).

    Besides the methods below: ``still(r, camera, settings, kwargs, options)`` (the frame and
    stats ``render`` returns), ``after_still(r, options)``, ``wait_for_bricks()``, ``close()``, and
    where its table takes camera batches, ``batch(r, cameras, settings)`` (one launch).
    """

    support: object
    progressive: bool

    def options(self, call: str, kwargs: dict) -> dict:
        """The keyword arguments of ``call`` that are the source's, popped from ``kwargs`` and checked."""

    def frame_config(self, cfg):
        """The config the kernel runs (features taken :class:`~warpvol.support.Instead` replaced)."""

    def kernel(self, cfg):
        """The compiled kernel of ``cfg`` (for :meth:`~warpvol.Renderer.prepare`)."""

    def changed_tf(self) -> None:
        """The transfer function changed: skip maps and brick emptiness rebuild next frame."""

    def begin_frame(self, r, s, cfg, step, cam, shape, options):
        """Before the launch, with the renderer's lock held: ``(volume argument, skip struct, clip)``."""

    def launch(self, cfg, shape, args) -> None:
        """Launch ``cfg``'s kernel over ``shape`` with ``args``."""

    def end_frame(self, out, s, stats, depth, options):
        """After the launch (lock held): the :class:`~warpvol.Frame` to return."""


@dataclass(frozen=True)
class SourceKind:
    """A registered kind of source: ``claims(volume, memory_budget)`` says whether it takes
    the renderer's input; ``open(volume, device=..., lock=..., memory_budget=..., **options)``
    makes one (``options``: the renderer's keyword arguments named in ``takes``, e.g.
    ``workers``); ``defaults``: setting fields it changes when the caller gives no settings;
    ``support``: what its kernel path takes."""

    name: str
    claims: Callable[[object, object], bool]
    open: Callable
    takes: tuple = ()
    defaults: tuple = ()  # (field, value) pairs
    support: object = None  # its kernel path's PathSupport (warpvol/support.py)


_KINDS: dict[str, SourceKind] = {}


def register_source(kind: SourceKind) -> None:
    """Add (or replace, by name) a kind of source the renderer can be built over."""
    _KINDS[kind.name] = kind


def claimed_source(volume, memory_budget) -> SourceKind | None:
    """The registered kind that takes ``volume`` (None: the in-core source)."""
    for kind in _KINDS.values():
        if kind.claims(volume, memory_budget):
            return kind
    return None


class SourceDoors:
    """The :class:`~warpvol.Renderer`'s doors onto its ``source`` (a base of the renderer):
    what every source answers, and the names a source hands on."""

    def __getattr__(self, name):
        # Only for names not found on the renderer: what its source hands on (r.texture in core,
        # r.pool of a stream), and why the other source's names are missing.
        source = self.__dict__.get("source")
        if source is not None and name in source.exports:
            return getattr(source, name)
        why = None if source is None else source.absent.get(name)
        raise AttributeError(why or f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def last_tf_update_ms(self) -> float | None:
        """Time of the last skip-map rebuild after a transfer-function change (in core)."""
        return self.source.last_tf_update_ms

    @property
    def progressive(self) -> bool:
        """True when frames refine as data arrives (a stream): :meth:`render` repeats frames until
        converged, and an interactive caller draws one :meth:`render_device` frame at a time."""
        return self.source.progressive

    @property
    def refining(self) -> bool:
        """True while data the last frame asked for is still arriving (another frame will be
        sharper); always False in core."""
        return self.source.refining

    def wait_for_bricks(self) -> int:
        """Wait for the bricks being read and put them in the pool (the next frame uses them);
        returns how many arrived (0 in core: nothing is read after the upload)."""
        return self.source.wait_for_bricks()

    def close(self) -> None:
        """Stop a stream's prefetch threads (nothing to stop in core)."""
        self.source.close()

    def _options(self, call: str, kwargs: dict) -> tuple[dict, dict]:
        """(the source's options of ``call``, the setting fields left)."""
        kwargs = dict(kwargs)
        return self.source.options(call, kwargs), kwargs
