"""Transfer functions: data value → colour and opacity, baked to a lookup table.

A :class:`TransferFunction` holds piecewise-linear colour and opacity control points in data
units (HU for CT). The renderer never evaluates the control points directly: it samples a
lookup table (LUT) of :data:`LUT_SIZE` evenly spaced entries over the control points' range,
with linear interpolation between entries and clamping outside. The NumPy reference
(:mod:`warpvol.reference`) evaluates the control points themselves instead, in float64, so the
two differ by the table's discretisation near kinks (at most ``|slope change| * h / 4`` for an
entry spacing ``h``). Opacity is given per ``opacity_unit_distance`` millimetres of travel and
corrected per step as ``1 - (1 - alpha) ** (step / opacity_unit_distance)``, which is VTK's convention.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .conventions import MAX_LABEL
from .log import logger
from .volume import Volume

#: Entries in the baked lookup table (1 HU per entry over −1024…3071).
LUT_SIZE = 4096

#: Opacity strings understood the way PyVista's ``add_volume(opacity=...)`` understands them.
PYVISTA_OPACITY_STRINGS = (
    "linear", "linear_r", "geom", "geom_r", "sigmoid", "sigmoid_r", "foreground",
    *(f"sigmoid_{i}" for i in (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 15, 20)),
    *(f"sigmoid_{i}_r" for i in range(3, 11)),
)

# Presets in HU (CT) or as fractions of the value range (``relative=True``, for MR and others).
# Each entry: colour points (value, (r, g, b)), opacity points (value, alpha per mm).
_PRESETS = {
    "ct-bone": dict(
        color=[(-1024, (0.0, 0.0, 0.0)), (150, (0.73, 0.25, 0.30)), (400, (0.91, 0.82, 0.56)), (3071, (1.0, 1.0, 1.0))],
        opacity=[(-1024, 0.0), (150, 0.0), (400, 0.3), (1000, 0.8), (3071, 0.9)],
    ),
    "ct-skin": dict(
        color=[(-1024, (0.0, 0.0, 0.0)), (-500, (0.55, 0.25, 0.15)), (-100, (0.93, 0.75, 0.62)),
               (200, (0.93, 0.75, 0.62)), (400, (0.95, 0.92, 0.85)), (3071, (1.0, 1.0, 1.0))],
        opacity=[(-1024, 0.0), (-500, 0.0), (-250, 0.25), (200, 0.25), (300, 0.05), (400, 0.5), (1000, 0.9),
                 (3071, 0.9)],
    ),
    "ct-soft-tissue": dict(
        color=[(-1024, (0.0, 0.0, 0.0)), (-160, (0.55, 0.15, 0.10)), (40, (0.85, 0.45, 0.35)),
               (240, (1.0, 0.85, 0.75)), (3071, (1.0, 1.0, 1.0))],
        opacity=[(-1024, 0.0), (-160, 0.0), (40, 0.05), (240, 0.15), (3071, 0.2)],
    ),
    "ct-lung": dict(
        color=[(-1024, (0.0, 0.0, 0.0)), (-950, (0.30, 0.45, 0.85)), (-700, (0.75, 0.80, 0.95)),
               (-400, (0.95, 0.70, 0.70)), (3071, (1.0, 1.0, 1.0))],
        opacity=[(-1024, 0.0), (-950, 0.0), (-800, 0.02), (-550, 0.06), (-400, 0.0), (3071, 0.0)],
    ),
    "mr-default": dict(
        relative=True,
        color=[(0.0, (0.0, 0.0, 0.0)), (0.25, (0.55, 0.35, 0.30)), (0.6, (0.95, 0.85, 0.75)), (1.0, (1.0, 1.0, 1.0))],
        opacity=[(0.0, 0.0), (0.15, 0.0), (0.5, 0.1), (1.0, 0.4)],
    ),
    "gray-ramp": dict(
        relative=True,
        color=[(0.0, (0.0, 0.0, 0.0)), (1.0, (1.0, 1.0, 1.0))],
        opacity=[(0.0, 0.0), (1.0, 1.0)],
    ),
}

#: Names accepted by :meth:`TransferFunction.preset`.
PRESETS = tuple(_PRESETS)


def _points(name: str, points, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Split control points [(value, payload), ...] into sorted value and payload arrays."""
    if points is None or len(points) == 0:
        raise ValueError(f"{name} needs at least one control point, got {points!r}")
    try:
        values = np.array([float(p[0]) for p in points], dtype=np.float64)
        rows = [np.atleast_1d(np.asarray(p[1], dtype=np.float64)).reshape(-1) for p in points]
    except (TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"{name} control points must be (value, {'alpha' if width == 1 else '(r, g, b)'}) pairs, "
                         f"got {points!r}") from exc
    odd = next((p for p, row in zip(points, rows) if row.size != width), None)
    if odd is not None:
        raise ValueError(f"{name} control points need {width} component(s) after the value, got {odd!r}")
    payload = np.array(rows)
    if not np.all(np.isfinite(values)) or not np.all(np.isfinite(payload)):
        raise ValueError(f"{name} control points must be finite, got {points!r}")
    if np.any(np.diff(values) <= 0):
        raise ValueError(f"{name} control point values must be strictly increasing, got {values.tolist()}")
    if np.any(payload < 0) or np.any(payload > 1):
        raise ValueError(f"{name} components must lie in [0, 1], got {payload.min()}…{payload.max()}")
    return values, payload


class TransferFunction:
    """Piecewise-linear colour and opacity over data values.

    Args:
        color: Control points ``[(value, (r, g, b)), ...]``, value in data units, colour in 0–1,
            values strictly increasing.
        opacity: Control points ``[(value, alpha), ...]``, alpha in 0–1 per
            ``opacity_unit_distance`` of travel.
        opacity_unit_distance: The distance in mm over which ``alpha`` applies (VTK's and
            PyVista's ``opacity_unit_distance``), default 1 mm. A sample step of ``ds`` mm uses
            ``1 - (1 - alpha) ** (ds / opacity_unit_distance)``.
        name: A label for reports.

    Values below the first or above the last control point take the end values (clamping), as
    VTK does.
    """

    def __init__(self, color, opacity, *, opacity_unit_distance: float = 1.0, name: str | None = None):
        self.color_values, self.colors = _points("color", color, 3)
        self.opacity_values, opacities = _points("opacity", opacity, 1)
        self.opacities = opacities[:, 0]
        unit = float(opacity_unit_distance)
        if not np.isfinite(unit) or unit <= 0:
            raise ValueError(f"opacity_unit_distance must be a positive number of mm, got {opacity_unit_distance!r}")
        self.opacity_unit_distance = unit
        self.name = name or "custom"

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def preset(cls, name: str, value_range: Sequence[float] | None = None, **kwargs) -> TransferFunction:
        """A named preset (see :data:`PRESETS`).

        Args:
            name: One of :data:`PRESETS`. CT presets are in HU; ``mr-default`` and ``gray-ramp``
                are given as fractions of ``value_range``.
            value_range: (min, max) data range used by the relative presets; (0, 1) when omitted.
            **kwargs: Passed to the constructor (``opacity_unit_distance``).
        """
        if name not in _PRESETS:
            raise ValueError(f"unknown preset {name!r}; valid presets are {', '.join(PRESETS)}")
        spec = _PRESETS[name]
        color, opacity = spec["color"], spec["opacity"]
        if spec.get("relative"):
            lo, hi = (0.0, 1.0) if value_range is None else (float(value_range[0]), float(value_range[1]))
            if not hi > lo:
                hi = lo + 1.0
            color = [(lo + f * (hi - lo), c) for f, c in color]
            opacity = [(lo + f * (hi - lo), a) for f, a in opacity]
        return cls(color, opacity, name=name, **kwargs)

    @classmethod
    def default_for(cls, volume, **kwargs) -> TransferFunction:
        """The default for ``volume``: :func:`default_preset` (``ct-bone`` in HU for CT, else
        ``mr-default`` over the value range).

        Args:
            volume: A :class:`warpvol.Volume` (its ``modality``, ``value_range`` and values are read).
            **kwargs: Passed to the constructor (``opacity_unit_distance``).
        """
        return cls.preset(default_preset(volume), value_range=volume.value_range, **kwargs)

    @classmethod
    def from_pyvista(
        cls,
        cmap=None,
        clim: Sequence[float] | None = None,
        opacity="linear",
        *,
        opacity_unit_distance: float = 1.0,
        n_colors: int = 256,
        value_range: Sequence[float] | None = None,
    ) -> TransferFunction:
        """Build a transfer function the way PyVista's ``add_volume`` arguments describe one.

        Args:
            cmap: A Matplotlib colormap name, a ``Colormap``, or a list of colours (names or RGB
                in 0–1); ``"viridis"`` when omitted, like PyVista.
            clim: (min, max) data range the colormap and opacity span; ``value_range`` when omitted.
            opacity: One of PyVista's strings (:data:`PYVISTA_OPACITY_STRINGS`), a scalar, or a
                list/array of values in 0–1 spread evenly over ``clim``.
            opacity_unit_distance: mm over which the opacity applies (default 1 mm).
            n_colors: Number of colour and opacity control points over ``clim``.
            value_range: The data range, used when ``clim`` is omitted.
        """
        if clim is None:
            if value_range is None:
                raise ValueError("from_pyvista needs clim or value_range")
            clim = value_range
        try:
            values = np.asarray(clim, dtype=np.float64).reshape(-1)
            if isinstance(clim, (str, bytes)) or any(isinstance(v, (bool, np.bool_)) for v in clim):
                raise TypeError
        except (TypeError, ValueError):
            values = np.array([])
        if values.shape != (2,) or not np.all(np.isfinite(values)) or values[1] < values[0]:
            raise ValueError(f"clim must be (min, max): two finite numbers with min <= max, got {clim!r}")
        lo, hi = float(values[0]), float(values[1])
        if hi == lo:
            hi = lo + 1.0
        n = int(n_colors)
        if n < 2:
            raise ValueError(f"n_colors must be >= 2, got {n_colors!r}")
        alpha = _opacity_values(opacity, n)  # checked first: the colormap may import PyVista
        rgb = _cmap_colors(cmap, n)
        values = np.linspace(lo, hi, n)
        return cls(
            list(zip(values, rgb)),
            list(zip(values, alpha)),
            opacity_unit_distance=opacity_unit_distance,
            name=f"pyvista:{cmap if isinstance(cmap, str) else 'custom'}",
        )

    # -- queries ----------------------------------------------------------------------------
    @property
    def domain(self) -> tuple[float, float]:
        """(lo, hi): the data range the LUT spans (all control points), data units."""
        lo = min(self.color_values[0], self.opacity_values[0])
        hi = max(self.color_values[-1], self.opacity_values[-1])
        if hi <= lo:
            hi = lo + 1.0
        return float(lo), float(hi)

    def evaluate(self, values) -> np.ndarray:
        """Exact piecewise-linear RGBA at ``values`` (float64, shape values.shape + (4,))."""
        v = np.asarray(values, dtype=np.float64)
        out = np.empty(v.shape + (4,))
        for c in range(3):
            out[..., c] = np.interp(v, self.color_values, self.colors[:, c])
        out[..., 3] = np.interp(v, self.opacity_values, self.opacities)
        return out

    def lut(self, size: int = LUT_SIZE) -> np.ndarray:
        """The baked table: shape (size, 4) float32 RGBA; entry ``i`` is at
        ``lo + i * (hi - lo) / (size - 1)`` over :attr:`domain`."""
        lo, hi = self.domain
        return self.evaluate(np.linspace(lo, hi, int(size))).astype(np.float32)

    def adjust_range(self, value_range: Sequence[float]) -> TransferFunction:
        """The same function over ``value_range`` only, as VTK's ``AdjustRange``: control points
        outside it are dropped and one is put at each end with the value the function has there
        (the end value beyond the last point), so :attr:`domain` is ``value_range``.

        The viewer's editor shows a preset this way over the data's range: a CT preset spans
        -1024…3071 HU, a scan often far less. Inside ``value_range`` the two agree exactly.
        """
        lo, hi = (float(v) for v in value_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise ValueError(f"value_range must be finite (lo, hi) with lo < hi, got {value_range!r}")
        ends = self.evaluate([lo, hi])

        def cut(values, payload, end_payload):
            inside = [(float(v), p) for v, p in zip(values, payload) if lo < v < hi]
            return [(lo, end_payload[0]), *inside, (hi, end_payload[1])]

        color = cut(self.color_values, [tuple(c) for c in self.colors], [tuple(e[:3]) for e in ends])
        opacity = cut(self.opacity_values, [float(a) for a in self.opacities], [float(e[3]) for e in ends])
        return TransferFunction(color, opacity, opacity_unit_distance=self.opacity_unit_distance, name=self.name)

    def __repr__(self) -> str:
        lo, hi = self.domain
        return (
            f"TransferFunction({self.name!r}, domain=[{lo:.6g}, {hi:.6g}], "
            f"opacity_unit_distance={self.opacity_unit_distance:g} mm)"
        )


def default_preset(volume) -> str:
    """The preset a volume opens in: ``ct-bone`` for CT, else ``mr-default``.

    CT is the ``Modality`` (DICOM, or ``Volume(modality=...)``) when there is one; a volume
    without it (a ``.mha``, ``.nii``, ``.npy``, an array) counts as CT when its values look like
    Hounsfield units (:func:`hounsfield_evidence`). Any other modality (MR, PT, US, ...; "OT"
    counts as none) is believed over the values. The choice and its reason go to the "warpvol"
    logger.
    """
    modality = (volume.modality or "").strip().upper()
    if modality == "CT":
        name, why = "ct-bone", "modality CT"
    elif modality and modality not in ("OT", "UNKNOWN"):
        name, why = "mr-default", f"modality {modality}"
    else:
        evidence = hounsfield_evidence(volume)
        name, why = ("ct-bone", evidence) if evidence.startswith("HU-like") else ("mr-default", evidence)
    logger.debug("default transfer function %s: %s", name, why)
    if not modality or modality in ("OT", "UNKNOWN", "SEG"):
        if looks_like_labels(volume):  # the label mode, offered (docs/labels.md)
            logger.info("the volume holds few integer values and looks like a label map: wv.LabelMap(volume) "
                        "(warpvol render --as-labels) draws one colour per label")
    return name


def hounsfield_evidence(volume, max_samples: int = 1 << 21) -> str:
    """Why ``volume``'s values do or do not look like CT in Hounsfield units (starts "HU-like"
    when they do): at least 1 % of the voxels are air (-1200…-800 HU) and at least 1 % water or
    soft tissue (-200…300 HU), and no value lies outside -32768…32767. A strided sample of at
    most ``max_samples`` voxels is counted."""
    lo, hi = volume.value_range
    if lo > -800 or lo < -32768 or hi > 32767 or hi < -200:
        return f"values {lo:g}…{hi:g} are not HU-like (no air at -1000, or beyond int16)"
    data = volume.data
    stride = max(1, int(np.ceil((data.size / max_samples) ** (1 / 3))))
    v = data[::stride, ::stride, ::stride]
    air = float(np.mean((v >= -1200) & (v <= -800)))
    soft = float(np.mean((v >= -200) & (v <= 300)))
    share = f"{100 * air:.0f} % air, {100 * soft:.0f} % water/soft tissue"
    if air >= 0.01 and soft >= 0.01:
        return f"HU-like values {lo:g}…{hi:g} ({share})"
    return f"values {lo:g}…{hi:g} are not HU-like ({share})"


def check_float32_domain(tf: TransferFunction) -> tuple[float, float]:
    """The LUT domain (lo, hi) as the float32 kernels hold it, or ValueError.

    Both ends must round to finite float32 values (3.4028235e38, float32's largest value as
    NumPy prints it, is accepted as that value) and span enough that (LUT_SIZE - 1) / (hi - lo)
    stays finite in float32 (about 1.2e-35 data units).
    """
    from .limits import FLOAT32_MAX, fits_float32, to_float32_range  # noqa: PLC0415

    lo, hi = tf.domain
    if not (fits_float32(lo) and fits_float32(hi)):
        raise ValueError(
            f"transfer function control points span [{lo!r}, {hi!r}], beyond float32's range of "
            f"±{FLOAT32_MAX:.8g} that the lookup table is indexed in; move the points (or rescale the data) "
            "into that range"
        )
    lo, hi = to_float32_range(lo), to_float32_range(hi)
    if not (LUT_SIZE - 1) / (hi - lo) <= FLOAT32_MAX:
        raise ValueError(
            f"transfer function control points span [{lo!r}, {hi!r}], {hi - lo!r} data units: too narrow for the "
            f"float32 lookup, which needs at least {(LUT_SIZE - 1) / FLOAT32_MAX:.2g} data units; widen it"
        )
    return lo, hi


_check_float32_domain = check_float32_domain  # the name before 0.3, for code written against it


def _cmap_colors(cmap, n: int) -> np.ndarray:
    """n RGB colours (0–1) from a Matplotlib colormap name/object or a list of colours."""
    if cmap is None:
        cmap = "viridis"
    if isinstance(cmap, (list, tuple, np.ndarray)) and not isinstance(cmap, str):
        from matplotlib.colors import LinearSegmentedColormap, to_rgb  # noqa: PLC0415

        colors = [to_rgb(c) for c in cmap]
        if len(colors) == 1:
            colors = colors * 2
        cmap = LinearSegmentedColormap.from_list("warpvol", colors)
    if isinstance(cmap, str):
        from pyvista.plotting.colors import get_cmap_safe  # noqa: PLC0415

        cmap = get_cmap_safe(cmap)
    return np.asarray(cmap(np.linspace(0.0, 1.0, n)))[:, :3]


def _opacity_values(opacity, n: int) -> np.ndarray:
    """n opacities in 0–1 from a PyVista opacity string, scalar or array."""
    if isinstance(opacity, str):
        if opacity not in PYVISTA_OPACITY_STRINGS:
            raise ValueError(f"unknown opacity {opacity!r}; valid strings are {', '.join(PYVISTA_OPACITY_STRINGS)}")
        from pyvista import opacity_transfer_function  # noqa: PLC0415

        return opacity_transfer_function(opacity, n).astype(np.float64) / 255.0
    arr = np.atleast_1d(np.asarray(opacity, dtype=np.float64))
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"opacity must be a string, a scalar or a 1-D list of values, got {opacity!r}")
    if not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
        raise ValueError(f"opacity values must lie in [0, 1], got {arr.min()}…{arr.max()}")
    if arr.size == 1:
        return np.full(n, arr[0])
    return np.interp(np.linspace(0, 1, n), np.linspace(0, 1, arr.size), arr)


def default_transfer_function(volume, **kwargs) -> TransferFunction:
    """``ct-bone`` for CT (by modality, or by HU-like values without one), ``mr-default`` over
    the value range otherwise (an alias of :meth:`TransferFunction.default_for`)."""
    return TransferFunction.default_for(volume, **kwargs)


def resolve_transfer_function(volume, tf=None, cmap=None, clim=None, opacity=None,
                              opacity_unit_distance=None) -> TransferFunction:
    """A TransferFunction from either ``tf`` (object or preset name) or PyVista-style arguments.

    ``opacity_unit_distance`` applies to whichever transfer function results (the default one
    too); with a TransferFunction object it must match the object's own value.
    """
    pyvista_style = cmap is not None or clim is not None or opacity is not None
    if tf is not None and pyvista_style:
        raise ValueError("give either tf or cmap/clim/opacity, not both")
    unit = {} if opacity_unit_distance is None else {"opacity_unit_distance": opacity_unit_distance}
    if isinstance(tf, str):
        return TransferFunction.preset(tf, value_range=volume.value_range, **unit)
    if tf is not None:
        if not isinstance(tf, TransferFunction):
            raise TypeError(f"tf must be a TransferFunction or a preset name, got {type(tf).__name__}")
        if unit and float(opacity_unit_distance) != tf.opacity_unit_distance:
            raise ValueError(f"opacity_unit_distance={opacity_unit_distance!r} conflicts with the transfer "
                             f"function's own {tf.opacity_unit_distance:g} mm; set it on the TransferFunction")
        return tf
    if pyvista_style:
        return TransferFunction.from_pyvista(cmap, clim, "linear" if opacity is None else opacity,
                                             value_range=volume.value_range, **unit)
    return default_transfer_function(volume, **unit)


def looks_like_labels(volume, max_labels: int = 64, max_samples: int = 1 << 21) -> bool:
    """True for a volume that is probably a segmentation: integer values, all in 0..65535, with
    at least 2 and at most ``max_labels`` distinct values (counted on an even subsample of up to
    ``max_samples`` voxels, so a rare label may be missed but a scan is never read twice).

    The CLI and :func:`warpvol.render` use it to offer the label mode (``labels=``) for such data.
    """
    data = volume.data if isinstance(volume, Volume) else np.asarray(volume)
    if data.dtype.kind not in "ui" or data.size == 0:
        return False
    stride = max(1, int(np.ceil((data.size / max_samples) ** (1 / 3))))
    sub = data[::stride, ::stride, ::stride] if data.ndim == 3 else data.reshape(-1)[::stride]
    lo, hi = int(sub.min()), int(sub.max())
    if lo < 0 or hi > MAX_LABEL:
        return False
    return 2 <= np.count_nonzero(np.bincount(sub.reshape(-1).astype(np.int64) - lo)) <= max_labels
