"""Benchmark scenes: the volumes and the transfer functions the benchmarks render.

``load_scene(name, data_dir)`` returns ``(Volume, {tf_name: TransferFunction})`` for each of
:data:`SCENES`. The real volumes are read from ``data_dir`` (a folder holding the files listed
below; ``/work/shared/data/volumes`` and ``<repo>/.bench-data`` both do); the bundled CT sample
comes with warpvol; the synthetic one is generated.

| name | volume | file in data_dir |
|---|---|---|
| ``phantom512`` | CT head phantom, 512×512×140 int16 HU, 0.451×0.451×1.0 mm | ``phantom512.npz`` (see :func:`make_cache`) |
| ``body512`` | human body (chest/abdomen) CT, 512×512×20 int16 HU, 0.977×0.977×2.0 mm | ``body512.npz`` (from ``ct_body_jpeg2000``) |
| ``embryo`` | 256³ uint8, very sparse, 1 mm | ``embryo_256x256x256_uint8.npz`` (key ``volume``) |
| ``engine`` | industrial CT, 256×256×128 uint8, 1 mm | ``engine_256x256x128_uint8.raw.gz`` (x fastest) |
| ``sample128`` | bundled CT head phantom, 128×128×28, 1.8×1.8×5.0 mm | (bundled DICOM) |
| ``synthetic1024`` | smooth blobs, 1024³ uint16 (``size=`` to shrink), 0.25 mm | (generated) |
"""

from __future__ import annotations

import functools
import gzip
import os
from pathlib import Path

import numpy as np

import warpvol as wv

#: Scene names :func:`load_scene` knows.
SCENES = ("phantom512", "body512", "embryo", "engine", "sample128", "synthetic1024")

#: Where the benchmarks look for data by default: ``<repo>/.bench-data`` (git-ignored).
DEFAULT_DATA = Path(__file__).resolve().parents[1] / ".bench-data"

#: The project's shared scans beside the repository; ``WARPVOL_TEST_DATA`` points elsewhere, as it
#: does for the tests (a folder that does not exist: run as a bare clone would).
SHARED_DATA = Path(os.environ.get("WARPVOL_TEST_DATA") or Path(__file__).resolve().parents[2] / "shared" / "data")
_DICOM = SHARED_DATA / "dicom"
#: The DICOM series the ``.npz`` caches hold (``phantom512.npz``, ``body512.npz``).
DICOM_SOURCES = {"phantom512": _DICOM / "ct_head_phantom_512px", "body512": _DICOM / "ct_body_jpeg2000"}
#: The file each scene from the shared ``volumes`` folder reads (:func:`find_file`).
SCENE_FILES = {"embryo": "embryo_256x256x256_uint8.npz", "engine": "engine_256x256x128_uint8.raw.gz"}


def make_cache(src_dicom, dst_npz) -> Path:
    """Load a DICOM series once and store it as a compressed ``.npz`` (keys volume, spacing,
    origin, direction; volume (z, y, x) in the series' dtype, HU for CT), so benchmarks skip the
    DICOM decode. Returns the path written."""
    vol = wv.load(src_dicom, progress=False)
    dst = Path(dst_npz)
    dst.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(dst, volume=vol.data, spacing=vol.spacing, origin=vol.origin, direction=vol.direction)
    return dst


def _ct_tfs() -> dict:
    return {name: wv.TransferFunction.preset(name) for name in ("ct-bone", "ct-skin")}


#: The scenes' own transfer functions: name → (colour points, opacity points), values in the data's units.
RAMPS = {
    "embryo-ramp": ([(0, (0.0, 0.0, 0.0)), (30, (0.55, 0.25, 0.20)), (60, (0.90, 0.60, 0.45)),
                     (120, (1.0, 0.90, 0.80)), (255, (1.0, 1.0, 1.0))],
                    [(0, 0.0), (20, 0.0), (40, 0.04), (80, 0.3), (255, 0.8)]),
    "engine-ramp": ([(0, (0.0, 0.0, 0.0)), (90, (0.45, 0.50, 0.60)), (150, (0.90, 0.85, 0.70)),
                     (200, (1.0, 0.55, 0.25)), (255, (1.0, 1.0, 1.0))],
                    [(0, 0.0), (90, 0.0), (110, 0.03), (150, 0.08), (200, 0.5), (255, 0.9)]),
    "synthetic-ramp": ([(0, (0.0, 0.0, 0.0)), (16000, (0.20, 0.35, 0.85)), (36000, (0.95, 0.60, 0.20)),
                        (65535, (1.0, 1.0, 0.9))],
                       [(0, 0.0), (12000, 0.0), (24000, 0.01), (40000, 0.05), (65535, 0.4)]),
}


def _ramp(name: str) -> dict:
    color, opacity = RAMPS[name]
    return {name: wv.TransferFunction(color=color, opacity=opacity, name=name)}


# (centre as a fraction of the box, sigma (x, y, z) as a fraction of the edge, peak 0–1)
_BLOBS = (
    ((0.50, 0.50, 0.50), (0.22, 0.22, 0.22), 0.55),
    ((0.30, 0.40, 0.60), (0.06, 0.10, 0.08), 0.45),
    ((0.70, 0.60, 0.35), (0.09, 0.05, 0.12), 0.50),
    ((0.45, 0.75, 0.70), (0.04, 0.04, 0.04), 0.60),
    ((0.62, 0.28, 0.55), (0.12, 0.03, 0.03), 0.40),
)


@functools.lru_cache(maxsize=1)  # 1024³ takes seconds and 2 GiB: the benchmarks ask for it twice
def synthetic_volume(size: int = 1024, spacing: float = 0.25, chunk: int = 32) -> wv.Volume:
    """``size``³ uint16 of smooth anisotropic Gaussian blobs (values up to ≈ 60000), x-fastest.

    Each blob is separable, so a slab of ``chunk`` z-slices is three small 1-D profiles and a few
    broadcast multiply-adds: 1024³ takes seconds and about ``chunk``·size²·4 bytes of scratch.
    Spacing is isotropic, in mm.
    """
    n = int(size)
    if n < 2:
        raise ValueError(f"size must be >= 2, got {size!r}")
    u = np.linspace(0.0, 1.0, n, dtype=np.float32)
    profiles = []
    for c, s, peak in _BLOBS:
        g = [np.exp(-0.5 * ((u - c[a]) / s[a]) ** 2).astype(np.float32) for a in range(3)]
        profiles.append((g[0], g[1] * np.float32(peak), g[2]))
    out = np.empty((n, n, n), dtype=np.uint16)
    scale = np.float32(65535.0 / 1.2)
    for z0 in range(0, n, chunk):
        z1 = min(n, z0 + chunk)
        acc = np.zeros((z1 - z0, n, n), dtype=np.float32)
        for gx, gy, gz in profiles:
            acc += gz[z0:z1, None, None] * (gy[:, None] * gx[None, :])[None]
        np.multiply(acc, scale, out=acc)
        np.clip(acc, 0.0, 65535.0, out=acc)
        out[z0:z1] = acc.astype(np.uint16)
    return wv.Volume(out, spacing=(spacing, spacing, spacing), metadata={"source": f"synthetic blobs {n}^3"})


class MissingData(FileNotFoundError):
    """A scene's data file is not here (a bare clone has none): the run names it and goes on."""


def find_file(filename: str, data_dir=None) -> Path:
    """``filename`` in ``data_dir``, else ``.bench-data``, else the shared ``volumes`` folder.

    Raises:
        MissingData: in none of them; the message names the file and every folder tried.
    """
    candidates = [Path(data_dir) / filename] if data_dir is not None else []
    candidates += [DEFAULT_DATA / filename, SHARED_DATA / "volumes" / filename]
    for p in candidates:
        if p.exists():
            return p
    raise MissingData(f"{filename} not found in {', '.join(str(c.parent) for c in candidates)}")


def load_scene(name: str, data_dir=None, *, size: int | None = None):
    """``(Volume, {tf_name: TransferFunction})`` for scene ``name`` (one of :data:`SCENES`).

    Args:
        name: Scene name.
        data_dir: Folder with the data files (see the module docstring); ``.bench-data`` and the
            shared data folder are tried after it.
        size: Edge length for ``synthetic1024`` (default 1024); ignored by the other scenes.
    """
    if name in DICOM_SOURCES:
        path = Path(data_dir or DEFAULT_DATA) / f"{name}.npz"
        if not path.exists():
            if not DICOM_SOURCES[name].exists():
                raise MissingData(f"{path} missing; build it with make_cache({DICOM_SOURCES[name]}, {path})")
            make_cache(DICOM_SOURCES[name], path)
        z = np.load(path)
        vol = wv.Volume(z["volume"], spacing=z["spacing"], origin=z["origin"], direction=z["direction"],
                        modality="CT", metadata={"source": str(path)})
        return vol, _ct_tfs()
    if name == "embryo":
        path = find_file(SCENE_FILES["embryo"], data_dir)
        return wv.Volume(np.load(path)["volume"], metadata={"source": str(path)}), _ramp("embryo-ramp")
    if name == "engine":
        path = find_file(SCENE_FILES["engine"], data_dir)
        with gzip.open(path, "rb") as f:
            raw = np.frombuffer(f.read(), dtype=np.uint8)
        return wv.Volume(raw.reshape(128, 256, 256), metadata={"source": str(path)}), _ramp("engine-ramp")
    if name == "sample128":
        return wv.load(wv.sample_path(), progress=False), _ct_tfs()
    if name == "synthetic1024":
        n = 1024 if size is None else int(size)
        return synthetic_volume(n, spacing=0.25 * 1024 / n), _ramp("synthetic-ramp")
    raise ValueError(f"unknown scene {name!r}; valid scenes are {', '.join(SCENES)}")
