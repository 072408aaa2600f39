"""Label maps: an integer volume drawn with one colour and opacity per label.

A :class:`LabelMap` is a segmentation (0 = background) on a grid, with a colour table: one
RGBA row per label, opacity per ``opacity_unit_distance`` mm as a transfer function's. The
renderer samples it nearest-neighbour (the label of the voxel whose centre is closest) and
composites the label's colour over the scalar volume's at each sample (a CT with its
segmentation in one ray), or alone. The table lives on the device: hiding, showing or
recolouring labels (:meth:`LabelMap.hide`, :meth:`~LabelMap.show`, :meth:`~LabelMap.recolor`,
then :meth:`warpvol.Renderer.set_labels`) uploads a few bytes and compiles nothing. Blocks whose
labels are all hidden are skipped (occupancy from each block's label range).

Default colours are matplotlib's ``tab20`` (the Tableau 20 palette), dark half first, repeated:
well known and free to ship. Slicer (``.ctbl`` / ``.txt``), ITK-SNAP (label description
``.txt``) and FreeSurfer (``*ColorLUT.txt``) tables load with :func:`read_label_colors`.

NumPy only (the float64 reference uses it): the device side is :mod:`warpvol.scene.layers`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .channels import Channels
from .label_colors import MAX_LABEL, LabelColors, read_label_colors
from ..transfer import TransferFunction, looks_like_labels  # looks_like_labels: wv.looks_like_labels
from ..volume import GRID_TOLERANCE_VOXELS, Volume, grid_offset_voxels

__all__ = ["MAX_LABEL", "SAMPLINGS", "LabelColors", "LabelMap", "default_label_colors", "looks_like_labels",
           "read_label_colors"]

#: How a label map is sampled (:class:`LabelMap`'s ``sampling``).
SAMPLINGS = ("nearest", "smooth")

# matplotlib's tab20 (Tableau 20), dark shades first then light ones; label k >= 1 takes entry (k - 1) % 20.
_TAB20 = ("1f77b4 ff7f0e 2ca02c d62728 9467bd 8c564b e377c2 7f7f7f bcbd22 17becf "
          "aec7e8 ffbb78 98df8a ff9896 c5b0d5 c49c94 f7b6d2 c7c7c7 dbdb8d 9edae5").split()
_PALETTE = np.array([[int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)] for h in _TAB20])


def default_label_colors(n: int) -> np.ndarray:
    """(n, 4) RGBA for labels 0 … n-1: label 0 transparent, the others ``tab20`` colours, opaque."""
    out = np.zeros((n, 4))
    if n > 1:
        out[1:, :3] = _PALETTE[(np.arange(1, n) - 1) % len(_PALETTE)]
        out[1:, 3] = 1.0
    return out


def _label(name: str, value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not 0 <= value <= MAX_LABEL:
        raise ValueError(f"{name} must be an integer label in 0..{MAX_LABEL}, got {value!r}")
    return int(value)


def _rgba(label: int, value) -> tuple:
    c = np.asarray(value, dtype=np.float64).reshape(-1)
    if c.size not in (3, 4) or not np.all(np.isfinite(c)) or np.any(c < 0) or np.any(c > 1):
        raise ValueError(f"the colour of label {label} must be (r, g, b) or (r, g, b, a) in 0..1, got {value!r}")
    return tuple(c.tolist()) + ((1.0,) if c.size == 3 else ())


def _label_volume(labels, spacing, origin) -> Volume:
    """``labels`` (a Volume, an integer array (z, y, x) or a path) as a Volume of uint16 labels."""
    if isinstance(labels, (str, Path)):
        from ..io import load  # noqa: PLC0415  (the readers are only needed for a path)

        labels = load(labels)
    if isinstance(labels, Volume):
        vol = labels
        if spacing is not None or origin is not None:
            raise ValueError("spacing/origin come from the label Volume itself; give them for an array only")
    else:
        data = np.asarray(labels)
        if data.ndim != 3:
            raise ValueError(f"a label map must be a 3-D integer array (z, y, x), got shape {data.shape}")
        vol = Volume(data, spacing=(1.0, 1.0, 1.0) if spacing is None else spacing,
                     origin=(0.0, 0.0, 0.0) if origin is None else origin)
    data = vol.data
    if data.dtype.kind not in "uib":
        if data.dtype.kind != "f" or not np.all(np.isfinite(data)) or not np.array_equal(data, np.round(data)):
            raise ValueError(f"a label map holds integer labels; got {data.dtype} values that are not all whole "
                             "numbers (a scalar volume goes in as the volume, the segmentation as labels=)")
    lo, hi = (float(data.min()), float(data.max())) if data.size else (0.0, 0.0)
    if lo < 0 or hi > MAX_LABEL:
        raise ValueError(f"labels must lie in 0..{MAX_LABEL}, got {lo:g}..{hi:g}; renumber them first, e.g. "
                         "np.unique(data, return_inverse=True)[1].reshape(data.shape)")
    if data.dtype != np.uint16:
        vol = Volume(data.astype(np.uint16), spacing=vol.spacing, origin=vol.origin, direction=vol.direction,
                     modality=vol.modality)
    return vol


class LabelMap:
    """A label volume and its per-label colour and opacity.

    Args:
        labels: A :class:`Volume` of integer labels, an integer array indexed (z, y, x), a
            path (NIfTI, NRRD, ... through :func:`warpvol.load`), or a LabelMap (its data, and its
            colours, names and hidden labels unless ``colors`` is given). Labels 0 … 65535; 0 is the
            background (transparent unless ``colors`` says otherwise).
        colors: ``None`` (defaults, :func:`default_label_colors`), a :class:`LabelColors`
            (:func:`read_label_colors`), a dict ``{label: (r, g, b[, a])}`` over the defaults,
            or an (n, 3 | 4) array of rows for labels 0 … n-1. Components in 0..1.
        opacity_unit_distance: The mm over which a label's opacity applies (as a
            :class:`TransferFunction`'s), default 1 mm.
        sampling: ``"nearest"`` (the label of the nearest voxel: blocky at voxel faces, exact)
            or ``"smooth"`` (the label whose indicator, interpolated trilinearly from the 8
            voxels around the sample, is largest: boundaries follow the half-way contour).
        spacing, origin: (x, y, z) mm of an array (as :class:`Volume`).
        names: Optional ``{label: name}`` (a :class:`LabelColors` brings its own).

    A LabelMap is immutable: :meth:`hide`, :meth:`show`, :meth:`only` and :meth:`recolor`
    return a new one sharing the label data (so :meth:`warpvol.Renderer.set_labels` uploads the
    table only).

    Attributes:
        volume: The labels as a uint16 :class:`Volume`.
        table: (n, 4) float64 RGBA of labels 0 … n-1 (n = 1 + the largest label in the data or
            the colours) with hidden labels' opacity 0: what the kernels read.
        hidden: The labels switched off.
        adopts_grid: True for a map made from a bare array (no ``spacing``/``origin``): drawn
            over a volume (``labels=``) it takes that volume's grid, so its shape must be the
            volume's. A map from a path or a :class:`Volume` keeps its own grid, which must match.
    """

    def __init__(self, labels, colors=None, *, opacity_unit_distance: float = 1.0, sampling: str = "nearest",
                 spacing=None, origin=None, names=None):
        self.volume = labels.volume if isinstance(labels, LabelMap) else _label_volume(labels, spacing, origin)
        if sampling not in SAMPLINGS:
            raise ValueError(f"unknown label sampling {sampling!r}; valid values are {', '.join(SAMPLINGS)}")
        self.sampling = sampling
        unit = float(opacity_unit_distance)
        if not np.isfinite(unit) or unit <= 0:
            raise ValueError(f"opacity_unit_distance must be a positive number of mm, got {opacity_unit_distance!r}")
        self.opacity_unit_distance = unit
        present = int(self.volume.data.max()) if self.volume.data.size else 0
        rows = {}
        self.names = dict(names or {})
        if isinstance(labels, LabelMap) and colors is None:  # a copy keeps the colours and names
            colors, self.names = labels._colors, {**labels.names, **self.names}
        if isinstance(colors, LabelColors):
            rows, self.names = dict(colors.colors), {**colors.names, **self.names}
        elif isinstance(colors, dict):
            rows = {_label("label", k): _rgba(k, v) for k, v in colors.items()}
        elif colors is not None:
            arr = np.asarray(colors, dtype=np.float64)
            if arr.ndim != 2 or arr.shape[1] not in (3, 4):
                raise ValueError(f"colors must be (n, 3) or (n, 4) rows for labels 0..n-1, got shape {arr.shape}")
            rows = {i: _rgba(i, row) for i, row in enumerate(arr)}
        n = max([present] + list(rows)) + 1
        colors_table = default_label_colors(n)
        for k, v in rows.items():
            colors_table[k] = v
        self._colors = colors_table
        self.hidden = labels.hidden if isinstance(labels, LabelMap) else frozenset()
        # An array given without spacing/origin has no geometry of its own: it takes the grid of
        # the volume it is drawn over (as_label_map), as an array given as labels= does.
        self.adopts_grid = labels.adopts_grid if isinstance(labels, LabelMap) else (
            not isinstance(labels, (Volume, str, Path)) and spacing is None and origin is None)

    # -- derived ------------------------------------------------------------------------------
    @property
    def table(self) -> np.ndarray:
        t = self._colors.copy()
        if self.hidden:
            t[sorted(self.hidden), 3] = 0.0
        return t

    @property
    def labels(self) -> tuple[int, ...]:
        """The labels present in the data (background included), sorted."""
        counts = np.bincount(self.volume.data.reshape(-1), minlength=1)
        return tuple(int(i) for i in np.flatnonzero(counts))

    @property
    def data(self) -> np.ndarray:
        return self.volume.data

    def color(self, label: int) -> tuple:
        """(r, g, b, a) of ``label`` (its own opacity, also while hidden)."""
        return tuple(self._colors[self._known(label)].tolist())

    def _known(self, label) -> int:
        label = _label("label", label)
        if label >= len(self._colors):
            raise ValueError(f"label {label} is beyond this map's table (labels 0..{len(self._colors) - 1})")
        return label

    # -- changed copies -----------------------------------------------------------------------
    def _copy(self, colors=None, hidden=None) -> LabelMap:
        out = object.__new__(LabelMap)
        out.__dict__.update(self.__dict__)
        out._colors = self._colors if colors is None else colors
        out.hidden = self.hidden if hidden is None else frozenset(hidden)
        return out

    def hide(self, *labels) -> LabelMap:
        """A copy with ``labels`` switched off (their opacity 0 in :attr:`table`)."""
        return self._copy(hidden=self.hidden | {self._known(k) for k in labels})

    def show(self, *labels) -> LabelMap:
        """A copy with ``labels`` switched back on (all of them when none are named)."""
        return self._copy(hidden=self.hidden - {self._known(k) for k in labels} if labels else ())

    def only(self, *labels) -> LabelMap:
        """A copy showing ``labels`` alone."""
        keep = {self._known(k) for k in labels}
        return self._copy(hidden=set(range(len(self._colors))) - keep)

    def with_sampling(self, sampling: str) -> LabelMap:
        """A copy sampled ``"nearest"`` or ``"smooth"`` (another kernel: the sampling is compiled in)."""
        if sampling not in SAMPLINGS:
            raise ValueError(f"unknown label sampling {sampling!r}; valid values are {', '.join(SAMPLINGS)}")
        out = self._copy()
        out.sampling = sampling
        return out

    def recolor(self, colors: dict) -> LabelMap:
        """A copy with ``{label: (r, g, b[, a])}`` changed (a: the label's opacity)."""
        table = self._colors.copy()
        for k, v in colors.items():
            table[self._known(k)] = _rgba(k, v)
        return self._copy(colors=table)

    def __repr__(self) -> str:
        nx, ny, nz = self.volume.dims
        return (f"LabelMap({nx}x{ny}x{nz}, {len(self.labels)} labels present, table of {len(self._colors)}, "
                f"{len(self.hidden)} hidden)")


def as_label_map(labels, volume: Volume | None = None) -> LabelMap:
    """``labels`` as a :class:`LabelMap` on ``volume``'s grid (an array, or a LabelMap made from
    a bare array, takes that grid).

    Raises:
        ValueError: The label map's shape is not the volume's, or its own grid (shape, spacing,
            origin, direction: a path's or a Volume's) is not the volume's.
    """
    if not isinstance(labels, LabelMap):
        if volume is not None and not isinstance(labels, (Volume, str, Path)):
            data = np.asarray(labels)
            labels = Volume(data, spacing=volume.spacing, origin=volume.origin, direction=volume.direction) \
                if data.ndim == 3 else data
        labels = LabelMap(labels)
    if volume is None:
        return labels
    lv = labels.volume
    if lv.shape != volume.shape:
        raise ValueError(f"the label map (shape (z, y, x) {lv.shape}) is not on the volume's grid (shape "
                         f"{volume.shape}): a segmentation drawn over a volume has one label per voxel of it; crop, "
                         "pad or resample the labels to the volume's shape")
    if getattr(labels, "adopts_grid", False):
        if not all(np.array_equal(getattr(lv, a), getattr(volume, a)) for a in ("spacing", "origin", "direction")):
            placed = labels._copy()  # the same label data (set_labels uploads the table only)
            placed.volume = Volume(lv.data, spacing=volume.spacing, origin=volume.origin,
                                   direction=volume.direction, modality=lv.modality)
            labels = placed
        return labels
    off = grid_offset_voxels(volume, lv)
    if not off <= GRID_TOLERANCE_VOXELS:
        apart = "" if off == float("inf") else f", voxel centres up to {off:.3g} voxel apart"
        raise ValueError(f"the label map ({lv.dims}, spacing {lv.spacing}, origin {lv.origin}) is not on the "
                         f"volume's grid ({volume.dims}, spacing {volume.spacing}, origin {volume.origin}{apart}; "
                         f"the tolerance is {GRID_TOLERANCE_VOXELS:g} voxel): give the labels as an array (they take "
                         "the volume's grid) if they are the same voxels, else resample them onto the volume's grid "
                         "first")
    return labels


def transparent_tf(volume: Volume):
    """A transfer function that draws nothing over ``volume``'s range: a label map's own scalar
    channel when it is rendered alone."""
    lo, hi = volume.value_range
    hi = hi if hi > lo else lo + 1.0
    return TransferFunction([(lo, (0.0, 0.0, 0.0)), (hi, (0.0, 0.0, 0.0))], [(lo, 0.0), (hi, 0.0)],
                            name="labels only")


def scene_inputs(volume, tf=None, labels=None):
    """(volume, tf, label map or None, channels or None) from what render / Renderer / the
    reference were handed: a :class:`LabelMap` alone draws the labels only, a
    :class:`~warpvol.Channels` brings channel 0 and its transfer function."""
    channels = None
    if isinstance(volume, Channels):
        channels, volume = volume, volume.volumes[0]
        tf = channels.tfs[0] if tf is None else tf
    if isinstance(volume, LabelMap):
        if labels is not None:
            raise ValueError("a LabelMap given as the volume is the label map: give labels= only with a scalar volume")
        labels, volume = volume, volume.volume
        tf = transparent_tf(volume) if tf is None else tf
    if labels is not None and isinstance(volume, Volume):  # else the caller places it once the volume is made
        labels = as_label_map(labels, volume)
    return volume, tf, labels, channels
