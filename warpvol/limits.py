"""Host-side checks of every number that reaches a kernel, against the type it has there.

Warp passes ``int`` as 32-bit and ``float`` as float32: a Python value outside that range would
wrap or overflow silently inside the kernel (``max_samples=2**32 + 5`` becomes 5). Every
setting that ends up in a kernel argument goes through one of these functions first, and the
error names the setting, the bad value and the range allowed.
"""

from __future__ import annotations

import math
import numbers
import os

import numpy as np

INT32_MAX = 2**31 - 1
FLOAT32_MAX = float(np.finfo(np.float32).max)
#: float64 values below this in magnitude round to a finite float32: 3.4028235e38 (how NumPy
#: prints float32's largest value, and what users type) is a little above FLOAT32_MAX but is
#: float32's largest value once rounded, so it is accepted as that value.
FLOAT32_ROUNDS_FINITE = 2.0**128 - 2.0**103


def fits_float32(value: float) -> bool:
    """True when ``value`` is finite and rounds to a finite float32."""
    return math.isfinite(value) and abs(value) < FLOAT32_ROUNDS_FINITE


def to_float32_range(value: float) -> float:
    """``value`` (which :func:`fits_float32`) clamped to ±FLOAT32_MAX: what float32 rounds it to there."""
    return max(-FLOAT32_MAX, min(FLOAT32_MAX, value))


def check_strides(what: str, shape, itemsize: int, fix: str) -> None:
    """Refuse an array whose byte strides do not fit int32, before it is allocated.

    Warp keeps an array's strides in bytes as 32-bit ints: a (2, 11600, 11600) array of vec4
    has a first stride of 2152960000 bytes, which wraps, and a kernel writing to its second
    frame then writes somewhere else in memory (or crashes). Offsets themselves are 64-bit, so
    the total size may exceed 2**31 bytes, and an axis of length 1 is never stepped along.
    """
    shape = tuple(int(n) for n in shape)
    stride = int(itemsize)
    for axis in range(len(shape) - 1, -1, -1):
        if shape[axis] > 1 and stride > INT32_MAX:
            dims = "x".join(map(str, shape))
            raise ValueError(f"{what}: a {dims} array of {itemsize}-byte items steps {stride} bytes along axis {axis}, "
                             f"over the {INT32_MAX} (2**31 - 1) that Warp's 32-bit array strides reach; {fix}")
        stride *= shape[axis]


def int32(name: str, value, lo: int = -(2**31), hi: int = INT32_MAX) -> int:
    """``value`` as a Python int in ``lo..hi`` (inside int32), or ValueError naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")
    v = int(value)
    lo, hi = max(lo, -(2**31)), min(hi, INT32_MAX)
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be an integer in {lo}..{hi} (a 32-bit kernel argument), got {value!r}")
    return v


def float32(name: str, value, *, lo: float = -FLOAT32_MAX, hi: float = FLOAT32_MAX, lo_open: bool = False) -> float:
    """``value`` as a finite float in [lo, hi] (or (lo, hi] with ``lo_open``) that float32 holds."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, (bool, np.bool_, str)):
        v = math.nan
    if fits_float32(v):
        v = to_float32_range(v)
    lo, hi = max(lo, -FLOAT32_MAX), min(hi, FLOAT32_MAX)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ValueError(f"{name} must be a finite number in {bracket}{_bound(lo)}, {_bound(hi)}], got {value!r}")
    return v


def _bound(x: float) -> str:
    """A range end as users read it: float32's largest value as NumPy prints it (3.4028235e+38),
    not as {:g} rounds it (3.40282e+38, which a value just above it seems to fit)."""
    return f"{x:.8g}" if abs(x) == FLOAT32_MAX else f"{x:g}"


def positive(name: str, value, hi: float = FLOAT32_MAX) -> float:
    """A finite float32 value > 0."""
    return float32(name, value, lo=0.0, hi=hi, lo_open=True)


def float32_vector(name: str, value, n: int) -> tuple[float, ...]:
    """``n`` finite float32 numbers as a tuple."""
    try:
        items = [float(x) for x in np.ravel(np.asarray(value, dtype=np.float64))]
    except (TypeError, ValueError):
        items = []
    if len(items) != n:
        raise ValueError(f"{name} must be {n} finite numbers, got {value!r}")
    return tuple(float32(f"{name}[{i}]", x) for i, x in enumerate(items))


def _available_memory() -> int | None:
    """Bytes of memory available now, or None when the system does not say.

    Linux's MemAvailable counts the page cache the kernel would drop (free pages alone can be
    a small part of it after files were read); elsewhere the free pages sysconf reports.
    """
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None


def fits_in_memory(nbytes: int) -> bool:
    """True when an array of ``nbytes`` takes at most half the memory available now (True if unknown)."""
    available = _available_memory()
    return available is None or nbytes <= available // 2


def check_lazy_array(source, who: str) -> None:
    """Refuse a chunked (dask, zarr) array that is about to be read whole but needs more than half
    the memory available (rather than an out-of-memory crash part way through reading it)."""
    module = (type(source).__module__ or "").split(".")[0]
    if module not in ("dask", "zarr") or not hasattr(source, "nbytes"):
        return
    nbytes = int(source.nbytes)
    if not fits_in_memory(nbytes):
        raise MemoryError(
            f"{who}: the {module} array {tuple(source.shape)} {source.dtype} is {nbytes / 2**30:.1f} GiB, more than "
            "half the memory available, and would be read whole into a Volume; open it with "
            "wv.open_multiscale(array, spacing=...) to read it a brick at a time, or write it as OME-Zarr with a "
            "pyramid (wv.save_ome_zarr, warpvol convert) and render a coarser level")
