"""Host-side checks of every number that reaches a kernel, against the type it has there.

Warp passes ``int`` as 32-bit and ``float`` as float32: a Python value outside that range would
wrap or overflow silently inside the kernel (``max_samples=2**32 + 5`` becomes 5). Every
setting that ends up in a kernel argument goes through one of these functions first, and the
error names the setting, the bad value and the range allowed.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

INT32_MAX = 2**31 - 1
FLOAT32_MAX = float(np.finfo(np.float32).max)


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
    lo, hi = max(lo, -FLOAT32_MAX), min(hi, FLOAT32_MAX)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ValueError(f"{name} must be a finite number in {bracket}{lo:g}, {hi:g}], got {value!r}")
    return v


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
