"""Helpers shared by the benchmark scripts: what a run is (:class:`Bench`), run metadata, JSON
records, tables.

Frame timing and the orbit cameras are in :mod:`bench.timing` (re-exported here for the scripts);
PyVista's side is :meth:`warpvol.PyVistaRenderer.time`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

import warpvol as wv

from . import scenes
from .timing import AZIMUTH0, ELEVATION, median, orbit  # noqa: F401  (the scripts' names for them)

_REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Bench:
    """What every benchmark function takes: where it runs, on what data, how big, where it logs."""

    device: str = "cuda:0"
    """Warp device the renderers run on."""
    data: str | Path | None = None
    """Folder with the scene files (:func:`bench.scenes.load_scene`); None: the default places."""
    size: tuple[int, int] = (1024, 1024)
    """(width, height) of the timed frames, pixels."""
    frames: int = 20
    """Orbit cameras per timing (medians over these)."""
    block_sizes: tuple[int, ...] = (2, 4, 8)
    """Skip-map block sizes swept, voxels."""
    small: bool = False
    """The CPU smoke run: tiny sizes, fewer repeats."""
    images: Path | None = None
    """Folder for side-by-side PNGs (None: none written)."""
    log: Callable[[str], None] | None = print
    """Called with one line per record; None for silence."""

    def say(self, msg: str) -> None:
        if self.log:
            self.log(msg)


#: The CPU smoke run's sizes (``run_gpu --small``).
SMALL = Bench(device="cpu", size=(32, 32), frames=2, block_sizes=(2, 4), small=True)


def _git() -> dict:
    """The commit the numbers come from, and whether the tree had uncommitted changes."""
    def run(*args):
        return subprocess.run(["git", *args], cwd=_REPO, capture_output=True, text=True, timeout=20).stdout.strip()

    forced = os.environ.get("WARPVOL_BENCH_GIT")  # gpu_session.sh: the device's copy of the tree has a
    if forced:                                       # .git of the session's first commit, not of this tree
        return dict(json.loads(Path(forced).read_text()), commit_source=forced)
    try:
        commit = run("rev-parse", "HEAD")
        if commit:
            return {"commit": commit, "dirty": bool(run("status", "--porcelain", "-uno"))}
    except (OSError, subprocess.SubprocessError):
        pass
    staged = scenes.DEFAULT_DATA / "git.json"  # a copy without .git: what bench.stage_data recorded
    if staged.exists():
        return dict(json.loads(staged.read_text()), commit_source=str(staged))
    return {"commit": None, "dirty": None}


def _gpu() -> dict:
    try:
        line = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total,clocks.max.sm",
                               "--format=csv,noheader"], capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError) as e:
        return {"nvidia_smi": f"unavailable: {e}"}
    parts = [p.strip() for p in line.splitlines()[0].split(",")] if line else []
    out = {"nvidia_smi": line}
    if len(parts) >= 2:
        out.update(gpu_name=parts[0], driver=parts[1])
    return out


def _versions() -> dict:
    out = {}
    try:
        import pyvista as pv  # noqa: PLC0415
        import vtk  # noqa: PLC0415

        out.update(pyvista=pv.__version__, vtk=vtk.vtkVersion.GetVTKVersion())
    except Exception as e:  # noqa: BLE001  (recorded, not fatal: the warpvol items still run)
        out["pyvista_error"] = repr(e)
    return out


def environment(device) -> dict:
    """Where the numbers come from: commit, device, GPU and driver, Warp / VTK / PyVista / Python
    versions, and every default (``dataclasses.asdict(RenderSettings())``)."""
    dev = wp.get_device(device)
    env = {"device": str(dev), "device_name": getattr(dev, "name", str(dev)), "warp": wp.config.version,
           "warpvol": wv.__version__, "python": sys.version.split()[0], "numpy": np.__version__,
           "platform": platform.platform()}
    env.update(_git())
    if dev.is_cuda:
        env.update(_gpu())
    env.update(_versions())
    env["defaults"] = dataclasses.asdict(wv.RenderSettings())
    return env


def json_safe(x):
    """``x`` made JSON-writable: NumPy scalars and paths as plain values, tuples as lists,
    non-finite floats as null."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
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
    path.write_text(json.dumps(json_safe({"meta": meta or {}, "records": records}), indent=1, allow_nan=False))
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


def arg_parser(doc: str, default_out: str):
    """The options the single-scene benchmarks share (bench_scene, bench_layers): ``--device``,
    ``--data``, ``--small`` (the CPU smoke run), ``--frames``, ``--out`` (default ``default_out``)."""
    import argparse  # noqa: PLC0415

    p = argparse.ArgumentParser(description=(doc or "").split("\n\n")[0])
    p.add_argument("--device", default=None, help="Warp device (default: Warp's)")
    p.add_argument("--data", default=None, help="folder with the scene files (python -m bench.stage_data)")
    p.add_argument("--small", action="store_true", help="the CPU smoke run: the bundled CT, tiny frames")
    p.add_argument("--frames", type=int, default=None, help="orbit cameras timed (default 20; 2 with --small)")
    p.add_argument("--out", type=Path, default=Path(default_out), help=f"folder for the JSON (default {default_out})")
    return p


def finish(out, filename: str, records: list[dict], columns: list[str], device, **meta) -> int:
    """Write ``records`` to ``out/filename`` with the environment and ``meta``, print their table; 0."""
    path = write_json(Path(out) / filename, records, {**environment(device), **meta})
    print(table(records, columns))
    print(f"wrote {path}")
    return 0
