"""Device side of the scene layers: a label map and extra channels, for one :class:`Renderer`.

What a layered frame needs besides the plain renderer's resources (see
:mod:`warpvol.march.layers` for the kernel code and its conventions):

* the volume argument, a ``wp.struct`` holding channel 0 (the renderer's texture or array), the
  label array (uint16) and its table (one ``vec4`` per label, float32), channels 1 … 3 and their
  texture scales and per-step opacity exponents; cached per (interpolation, step);
* with channels, one lookup table holding every channel's table and a (lo, scale, window)
  row per channel (:func:`channel_lut`);
* the occupancy of the layers, OR-ed into the scalar volume's before the skip maps are built:
  a block is occupied by the label map where a label in its [min, max] range is visible (the
  table's opacity > 0), by channel k under channel k's table and the blending's rule.

A label toggle (:meth:`Layers.set_labels` with the same label data) copies the new table into
the same device array and drops the skip maps: no kernel, no struct, no recorded launch changes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from .labels import LabelMap, as_label_map
from ..march.layers import layer_struct
from ..resources import _TEXTURE_SCALE
from ..skipmaps.occupancy import LABELS_RULE, OPACITY_RULE, block_minmax, occupancy_from_minmax, upload_values
from ..transfer import LUT_SIZE, check_float32_domain, resolve_transfer_function

__all__ = ["Layers", "channel_lut", "label_occupancy", "set_channel_tfs", "set_labels"]


@wp.kernel
def _or_kernel(occ: wp.array3d(dtype=wp.uint8), other: wp.array3d(dtype=wp.uint8)):
    z, y, x = wp.tid()
    occ[z, y, x] = occ[z, y, x] | other[z, y, x]


def label_occupancy(bmin: wp.array, bmax: wp.array, table: np.ndarray) -> wp.array:
    """uint8 (bz, by, bx): 1 where a label of the block's [min, max] range has opacity > 0 in
    ``table`` ((n, 4) RGBA); from the label volume's block min/max (labels are exact in float32)."""
    return occupancy_from_minmax(bmin, bmax, None, LABELS_RULE, visible=np.asarray(table)[:, 3] > 0)


def channel_lut(tfs, windows=None) -> np.ndarray:
    """(C * LUT_SIZE + C, 4) float32: each channel's table, then one (lo, scale, window lo,
    window hi) row per channel (the window is the table's domain unless ``windows`` gives it)."""
    rows = []
    for k, tf in enumerate(tfs):
        lo, hi = check_float32_domain(tf)
        wlo, whi = (lo, hi) if windows is None or windows[k] is None else windows[k]
        rows.append((lo, (LUT_SIZE - 1) / (hi - lo), wlo, whi))
    return np.concatenate([tf.lut(LUT_SIZE) for tf in tfs] + [np.array(rows)]).astype(np.float32)


class Layers:
    """The label map and channels 1 … 3 of one renderer, on its device.

    Args:
        volume: The renderer's scalar volume (channel 0).
        labels: A :class:`LabelMap` on its grid, or None.
        channels: A :class:`~warpvol.Channels` whose channel 0 is ``volume``, or None.
        device: The renderer's Warp device.
    """

    def __init__(self, volume, labels: LabelMap | None, channels, device):
        self.volume, self.device = volume, device
        self.channels = channels
        self.n_channels = 1 if channels is None else len(channels)
        self.labels = None
        self._structs = {}  # (interpolation, step) → the volume struct
        self._channel_data = {}  # interpolation → channels 1 … as textures or float32 arrays
        self._minmax = {}  # block edge → [(bmin, bmax) of the labels or None, then of channels 1 …]
        self._lut = (None, None)
        self._label_array = self._label_table = None
        if labels is not None:
            self.set_labels(labels)

    # -- what the kernel is -------------------------------------------------------------------
    def config(self, cfg):
        """``cfg`` with the layers' fields: ``labels``, ``channels``, ``combine``."""
        return dataclasses.replace(cfg, labels=self.labels.sampling if self.labels is not None else "",
                                   channels=self.n_channels,
                                   combine=self.channels.combine if self.channels is not None else "")

    # -- labels -------------------------------------------------------------------------------
    def set_labels(self, labels: LabelMap) -> bool:
        """Take ``labels``' table (and its data when new); True when only the table changed."""
        table = np.ascontiguousarray(labels.table, dtype=np.float32)
        same_data = self.labels is not None and (labels.data is self.labels.data or (
            labels.data.shape == self.labels.data.shape and np.array_equal(labels.data, self.labels.data)))
        if same_data and self._label_table.shape[0] == len(table):
            self._label_table.assign(table)  # in place: the structs and recorded launches still hold it
            if labels.opacity_unit_distance != self.labels.opacity_unit_distance:
                self._structs.clear()  # their per-step label opacity exponent
            self.labels = labels
            return True
        self._label_array = wp.array(np.ascontiguousarray(labels.data), dtype=wp.uint16, device=self.device)
        self._label_table = wp.array(table, dtype=wp.vec4, device=self.device)
        self.labels = labels
        self._structs.clear()
        self._minmax.clear()
        return False

    # -- channels -----------------------------------------------------------------------------
    def set_channel_tfs(self, tfs) -> None:
        """New transfer functions for channels 1 … (channel 0's is the renderer's)."""
        self.channels = self.channels.with_tfs([self.channels.tfs[0], *tfs])
        self._lut = (None, None)
        self._structs.clear()  # their opacity exponents

    def lut(self, tf0):
        """The kernel's lookup-table argument with channels (None without: the renderer's own)."""
        if self.n_channels == 1:
            return None
        tfs = (tf0, *self.channels.tfs[1:])
        if self._lut[0] != tuple(id(t) for t in tfs):
            self._lut = (tuple(id(t) for t in tfs),
                         wp.array(channel_lut(tfs), dtype=wp.vec4, device=self.device))
        return self._lut[1]

    def _channel_arrays(self, interpolation: str):
        if interpolation not in self._channel_data:
            out = []
            for v in self.channels.volumes[1:]:
                data = np.ascontiguousarray(v.data)
                if interpolation == "texture":
                    tex = wp.Texture3D(data, filter_mode=wp.TextureFilterMode.LINEAR,
                                       address_mode=wp.TextureAddressMode.CLAMP, normalized_coords=False,
                                       device=self.device)
                    out.append((tex, _TEXTURE_SCALE.get(data.dtype, 1.0)))
                else:
                    out.append((wp.array(data.astype(np.float32), dtype=wp.float32, device=self.device), 1.0))
            self._channel_data[interpolation] = out
        return self._channel_data[interpolation]

    # -- the kernel's volume argument ---------------------------------------------------------
    def struct(self, cfg, base, step: float):
        """The volume argument of a layered kernel: ``base`` (the renderer's texture or array)
        with the label map and channels 1 … 3, for ``step`` mm."""
        key = (cfg.interpolation, step, id(base))
        st = self._structs.get(key)
        if st is None:
            st = layer_struct(cfg.interpolation, self.labels is not None, self.n_channels)()
            st.vol = base
            if self.labels is not None:
                st.labels, st.label_table = self._label_array, self._label_table
                st.label_exponent = float(min(step / self.labels.opacity_unit_distance, 1.0e30))
            if self.n_channels > 1:
                scales, exps = [1.0] * 4, [0.0] * 4
                for k, ((arr, scale), tf) in enumerate(zip(self._channel_arrays(cfg.interpolation),
                                                           self.channels.tfs[1:]), 1):
                    setattr(st, f"ch{k}", arr)
                    scales[k], exps[k] = scale, float(min(step / tf.opacity_unit_distance, 1.0e30))
                st.ch_vscale, st.ch_exponent = wp.vec4(*scales), wp.vec4(*exps)
            if len(self._structs) >= 8:
                self._structs.pop(next(iter(self._structs)))
            self._structs[key] = st
        return st

    # -- skipping -----------------------------------------------------------------------------
    def _block_ranges(self, B: int):
        if B not in self._minmax:
            ranges = [block_minmax(upload_values(self.labels.volume, self.device), B)
                      if self.labels is not None else None]
            if self.n_channels > 1:
                ranges += [block_minmax(upload_values(v, self.device), B) for v in self.channels.volumes[1:]]
            self._minmax[B] = ranges
        return self._minmax[B]

    def occupancy(self, skipping, isovalue=None):
        """``extra(occupied) -> occupied`` for :meth:`warpvol.skipmaps.SkipMaps.update`: ORs
        in the label map's and channels 1 …'s occupancy for ``skipping`` (block edge and rule)."""
        B, rule = skipping.block_size, skipping.occupancy

        def extra(occupied):
            ranges = self._block_ranges(B)
            more = []
            if ranges[0] is not None:
                if rule is not OPACITY_RULE:
                    raise ValueError(f"a label map skips by opacity; occupancy rule {rule.name!r} cannot take it")
                more.append(label_occupancy(*ranges[0], self.labels.table))
            for (bmin, bmax), tf in zip(ranges[1:], self.channels.tfs[1:] if self.channels else ()):
                more.append(occupancy_from_minmax(bmin, bmax, tf, rule, isovalue or skipping.isovalue))
            for occ in more:
                wp.launch(_or_kernel, dim=occupied.shape, inputs=[occupied, occ], device=occupied.device)
            return occupied

        return extra


# -- the Renderer's methods (renderer.py keeps only their names and docstrings) ----------------
def set_labels(renderer, labels) -> None:
    """:meth:`warpvol.Renderer.set_labels`."""
    layers = renderer.layers
    if layers is None or layers.labels is None:
        raise ValueError("this renderer has no label map; make it with labels= (or a LabelMap as the volume)")
    labels = as_label_map(labels, renderer.volume)
    with renderer.lock:
        layers.set_labels(labels)
        renderer._skip_keys.clear()


def set_channel_tfs(renderer, tfs) -> None:
    """:meth:`warpvol.Renderer.set_channel_transfer_functions`."""
    layers = renderer.layers
    if layers is None or layers.n_channels == 1:
        raise ValueError("this renderer has one channel; use set_transfer_function (or make it with wv.Channels)")
    tfs = list(tfs)
    if len(tfs) != layers.n_channels:
        raise ValueError(f"give {layers.n_channels} transfer functions, one per channel; got {len(tfs)}")
    tfs = [resolve_transfer_function(v, tf) for v, tf in zip(layers.channels.volumes, tfs)]
    with renderer.lock:
        layers.set_channel_tfs(tfs[1:])
        renderer.set_transfer_function(tfs[0])  # re-bakes the combined table, drops the skip maps
