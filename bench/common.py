"""Helpers shared by the benchmark scripts: orbit cameras, JSON records, tables.

Frame timing is :func:`warpvol.compare.time_warpvol` (warpvol) and
:meth:`warpvol.compare.PyVistaRenderer.time` (PyVista).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
from pathlib import Path

import numpy as np
import warp as wp

import warpvol as wv

#: Elevation (degrees) of every benchmark orbit.
ELEVATION = 15.0
#: Azimuth (degrees) of the first orbit camera: the one images and errors are measured from.
AZIMUTH0 = 30.0


def orbit(volume: wv.Volume, frames: int, *, elevation: float = ELEVATION, zoom: float = 1.0,
          parallel_projection: bool = False) -> list[wv.Camera]:
    """``frames`` cameras from ``Camera.orbit`` with azimuths AZIMUTH0 + 360°·k/frames."""
    return [wv.Camera.orbit(volume, azimuth=AZIMUTH0 + 360.0 * k / frames, elevation=elevation, zoom=zoom,
                            parallel_projection=parallel_projection) for k in range(int(frames))]


def median(xs) -> float | None:
    return float(statistics.median(xs)) if len(xs) else None


def rgb(rgba: np.ndarray) -> np.ndarray:
    """(H, W, 4) premultiplied RGBA → (H, W, 3) float32 RGB on black."""
    return wv.composite(rgba)


def environment(device) -> dict:
    """Where the numbers come from: device name, Warp / Python / platform versions."""
    dev = wp.get_device(device)
    return {"device": str(dev), "device_name": getattr(dev, "name", str(dev)), "warp": wp.config.version,
            "warpvol": wv.__version__, "python": sys.version.split()[0], "platform": platform.platform()}


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None  # PSNR of identical images: inf → null
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x


def write_json(path, records: list[dict], meta: dict | None = None) -> Path:
    """Write ``{"meta": meta, "records": records}`` as strict JSON (non-finite floats → null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_json_safe({"meta": meta or {}, "records": records}), indent=1, allow_nan=False))
    return path


def table(records: list[dict], columns: list[str]) -> str:
    """A plain-text table of ``columns`` (floats to 4 significant digits)."""

    def fmt(v):
        if isinstance(v, float):
            return "inf" if math.isinf(v) else f"{v:.4g}"
        return "" if v is None else str(v)

    rows = [[fmt(r.get(c)) for c in columns] for r in records]
    widths = [max(len(c), *(len(row[i]) for row in rows)) if rows else len(c) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths)) for row in rows]
    return "\n".join(lines)


def arg_parser(doc: str, out_default: str, scene_choices=None) -> argparse.ArgumentParser:
    """The options every benchmark script takes: --device --data --out --small --frames [--scenes]."""
    try:
        from . import scenes  # noqa: PLC0415
    except ImportError:  # run as a script
        import scenes  # type: ignore[no-redef]  # noqa: PLC0415

    p = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    p.add_argument("--device", default=None, help="Warp device (default: Warp's)")
    p.add_argument("--data", default=str(scenes.DEFAULT_DATA), help="folder with the scene files")
    p.add_argument("--out", default=out_default, help="output folder")
    p.add_argument("--small", action="store_true", help="tiny sizes for a CPU smoke test")
    p.add_argument("--frames", type=int, default=None, help="orbit cameras per measurement (default 20)")
    if scene_choices is not None:
        p.add_argument("--scenes", nargs="+", default=None, choices=scene_choices)
    return p
