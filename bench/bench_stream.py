"""Streamed rendering of OME-Zarr volumes larger than the pool (issue #20 benchmarks), one call.

    python -m bench.bench_stream --device cuda:0 --tmp /local/disk --out bench/results/stream-gpu
    python -m bench.bench_stream --device cpu --small                      # a CPU smoke run (seconds)

Per synthetic store (2048³ uint8 = 8 GiB and 1024³ uint16 = 2 GiB by default; ``--small``: 96³
and 64³), written with ``wv.save_ome_zarr`` onto ``--tmp`` (the device's local disk), rendered at
``--res``² through a pool of ``--pool`` bytes (default 2 GiB):

* ``cold``: frames, bytes read and seconds until the first camera converges (empty pool);
* ``resident_ms``: the median frame time once converged (the still camera; ``render_device`` and a
  device synchronise, no host copy) and the frames per second it makes;
* ``jump``: frames, bytes and seconds to converge after a camera jump (azimuth + 90°);
* ``tf_edit_bytes``: bytes read to converge after a transfer-function edit that empties bricks
  (target 0: emptiness comes from the stored min/max);
* for the uint16 store, ``in_core_ms``: the in-core ``Renderer`` of level 0 (exact interpolation,
  the same skip mode) and ``streamed_lod0_ms``: the streamed frame at ``lod_factor=0`` (level 0
  everywhere, the same image as in-core when the pool holds it), and their ratio (target ≤ 1.5).

Targets (the issue): streamed ≤ 1.5× in-core once resident; 2048³ uint8 ≥ 30 frames/s at 1024²
after convergence; convergence ≤ 3 frames; 0 bytes after a tf edit that empties bricks. Nothing
here asserts a timing; ``stream.json`` holds every number.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import warp as wp

import warpvol as wv


def synthetic(n: int, dtype) -> wv.Volume:
    """A ball of radius 0.45 n with a smooth texture, zero outside (its empty chunks are not written),
    made a slab at a time (an 8 GiB volume never needs a float64 copy)."""
    data = np.zeros((n, n, n), dtype=dtype)
    top = np.iinfo(dtype).max
    y, x = np.ogrid[:n, :n]
    c, r = (n - 1) / 2, 0.45 * n
    for z in range(n):
        r2 = (x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2
        tex = 0.5 + 0.25 * (np.sin(x * (12.0 / n)) + np.cos(y * (9.0 / n) + z * (7.0 / n)))
        data[z] = np.where(r2 < r * r, tex * (0.3 + 0.7 * (1 - r2 / (r * r))) * top, 0).astype(dtype)
    return wv.Volume(data, spacing=(1.0, 1.0, 1.0))


def _sync_frame(r, cam, **kw):
    f = r.render_device(cam, **kw)
    wp.synchronize_device(r.device)
    return f


def _converge(r, cam, max_frames: int = 16, **kw) -> dict:
    b0, t0 = r.loader.bytes_read, time.perf_counter()
    r.render(cam, max_frames=max_frames, **kw)
    wp.synchronize_device(r.device)
    # bytes: the loader's count; frame_bytes / frame_bricks: what the frames' stats report (the same
    # once converged, as nothing is then in flight)
    return {"frames": r.frames_to_converge, "bytes": r.loader.bytes_read - b0, "frame_bytes": r.bytes_read,
            "frame_bricks": r.bricks_read,
            "seconds": round(time.perf_counter() - t0, 3), "coarse_pixels": r.coarse_pixels, "bias": r.bias}


def _median_ms(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times) * 1e3, 3)


def bench_store(name: str, vol: wv.Volume, tmp: Path, device: str, res: int, pool: str, reps: int,
                in_core: bool, chunks: int = 64) -> dict:
    t0 = time.perf_counter()
    path = wv.save_ome_zarr(vol, tmp / f"{name}.ome.zarr", chunks=chunks, progress=False)
    row = {"store": name, "dims": vol.dims, "dtype": str(vol.dtype), "write_s": round(time.perf_counter() - t0, 1)}
    ms = wv.open_multiscale(path)
    row["levels"] = len(ms)
    top = float(np.iinfo(vol.dtype).max)
    tf = wv.TransferFunction.from_pyvista("bone", clim=(0.0, top), opacity=[0.0, 0.0, 0.3, 0.6, 1.0])
    kw = dict(width=res, height=res, skip="block")
    r = wv.Renderer(ms, tf, device=device, memory_budget=pool, **kw)
    row.update(pool_bytes=r.pool.nbytes, pool_slots=r.pool.nslots, slot=r.pool.slot_shape)
    cam = wv.Camera.orbit(ms, azimuth=30.0, elevation=20.0)
    r.prepare(r.frame_settings())
    row["cold"] = _converge(r, cam)
    row["resident_ms"] = _median_ms(lambda: _sync_frame(r, cam), reps)
    row["resident_fps"] = round(1e3 / row["resident_ms"], 1)
    row["jump"] = _converge(r, wv.Camera.orbit(ms, azimuth=120.0, elevation=20.0))
    row["jump_resident_ms"] = _median_ms(lambda: _sync_frame(r, wv.Camera.orbit(ms, azimuth=120.0, elevation=20.0)),
                                         reps)
    r.set_transfer_function(wv.TransferFunction.from_pyvista("bone", clim=(0.0, top), opacity=[0, 0, 0, 0.5, 1.0]))
    row["tf_edit"] = _converge(r, wv.Camera.orbit(ms, azimuth=120.0, elevation=20.0))
    row["tf_edit_bytes"] = row["tf_edit"]["bytes"]
    r.close()
    if in_core:
        vol0 = ms.to_volume(0)
        inc = wv.Renderer(vol0, tf, device=device, interpolation="exact", **kw)
        row["in_core_ms"] = _median_ms(lambda: (inc.render_device(cam), wp.synchronize_device(inc.device)), reps)
        tex = wv.Renderer(vol0, tf, device=device, interpolation="texture", **kw)
        row["in_core_texture_ms"] = _median_ms(lambda: (tex.render_device(cam), wp.synchronize_device(tex.device)),
                                               reps)
        s0 = wv.Renderer(ms, tf, device=device, memory_budget=pool, lod_factor=0, **kw)
        row["lod0"] = _converge(s0, cam)
        row["streamed_lod0_ms"] = _median_ms(lambda: _sync_frame(s0, cam), reps)
        same = np.abs(s0.render(cam) - inc.render(cam)).max()
        row["lod0_max_abs_vs_in_core"] = float(same)
        row["streamed_over_in_core"] = round(row["streamed_lod0_ms"] / row["in_core_ms"], 3)
        s0.close()
        del vol0, inc, tex
    print(json.dumps(row), flush=True)
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default=None, help='Warp device (default: Warp\'s)')
    p.add_argument("--small", action="store_true", help="96³ uint8 and 64³ uint16 at 64², 16³ bricks: a smoke run")
    p.add_argument("--res", type=int, default=None, help="image edge in pixels (default 1024; 64 with --small)")
    p.add_argument("--pool", default=None, help="pool bytes (default '2 GiB'; '4 MiB' with --small)")
    p.add_argument("--chunks", type=int, default=None, help="brick edge of the stores (default 64; 16 with --small)")
    p.add_argument("--reps", type=int, default=10, help="frames timed per measurement, median kept (default 10)")
    p.add_argument("--only", choices=("uint8", "uint16"), default=None, help="one store only")
    p.add_argument("--tmp", type=Path, default=None, help="folder for the stores: the device's local disk")
    p.add_argument("--out", type=Path, default=None, help="folder to write stream.json into")
    args = p.parse_args(argv)
    sizes = {"uint8": 96, "uint16": 64} if args.small else {"uint8": 2048, "uint16": 1024}
    res = args.res or (64 if args.small else 1024)
    pool = args.pool or ("4 MiB" if args.small else "2 GiB")
    rows = []
    if args.tmp is not None:
        args.tmp.mkdir(parents=True, exist_ok=True)  # a folder on the device's disk that may not exist yet
    with tempfile.TemporaryDirectory(dir=args.tmp) as tmp:
        for name, dtype in (("uint8", np.uint8), ("uint16", np.uint16)):
            if args.only and name != args.only:
                continue
            vol = synthetic(sizes[name], dtype)
            rows.append(bench_store(f"{sizes[name]}-{name}", vol, Path(tmp), args.device, res, pool, args.reps,
                                    in_core=name == "uint16", chunks=args.chunks or (16 if args.small else 64)))
            del vol
    if args.out:
        import platform

        args.out.mkdir(parents=True, exist_ok=True)
        dev = wp.get_device(args.device)
        meta = {"device": str(dev), "name": getattr(dev, "name", ""), "res": res, "pool": pool, "reps": args.reps,
                "host": platform.node()}
        (args.out / "stream.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
