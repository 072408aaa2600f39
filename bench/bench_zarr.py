"""Brick reads from OME-Zarr: zarr-python 3 against tensorstore, and warpvol's own read_brick (issue #20).

    python -m bench.bench_zarr --out bench/results/zarr-cpu      # 512³ uint16 (256 MiB), about 4 minutes
    python -m bench.bench_zarr --size 64 --reps 1                 # a smoke run

Writes a smooth-plus-noise 512³ uint16 volume (the noise keeps it from compressing much) with
``wv.save_ome_zarr`` in three layouts: OME-Zarr 0.5 sharded (64³ chunks in 256³ shards), 0.5
with one file per chunk, and 0.4 (zarr v2). Then reads every 64³ brick of level 0, per method:

* ``zarr``: ``zarr.open_array(...)[box]``, one brick after another;
* ``zarr_threads``: the same from 4 threads (zarr-python's own event loop does the I/O);
* ``ts``: tensorstore, ``store[box].read().result()`` one after another, no chunk cache;
* ``ts_batch``: tensorstore, every brick's read in flight at once (what a prefetch thread does);
* ``warpvol``: ``MultiscaleVolume.read_brick`` (tensorstore, brick list checked, no chunk cache),
  one after another;
* ``warpvol_apron``: the same with a 1-voxel apron (up to 27 chunks touched) and a chunk cache of a
  quarter of the volume (what a z-major sweep needs to decode each chunk about once).

Times are the median over ``--reps`` passes of the host clock per brick; the files were just
written, so they come from the page cache: this measures decoding and library overhead, not the
disk. Nothing here asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from itertools import product
from pathlib import Path

import numpy as np

import warpvol as wv

LAYOUTS = {"0.5-sharded": dict(version="0.5", shards=256), "0.5": dict(version="0.5", shards=None),
           "0.4": dict(version="0.4", shards=None)}


def volume(n: int) -> wv.Volume:
    z, y, x = np.ogrid[:n, :n, :n]
    smooth = (np.sin(x / 17.0) + np.cos(y / 23.0) + np.sin(z / 11.0)) * 5000 + 15000
    noise = np.random.default_rng(0).integers(0, 64, (n, n, n))
    return wv.Volume((smooth + noise).astype(np.uint16), spacing=(0.5, 0.5, 0.5))


def _timed(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run(size: int = 512, chunk: int = 64, reps: int = 3, root: Path | None = None) -> list[dict]:
    import tensorstore as ts
    import zarr

    vol = volume(size)
    rows = []
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        for layout, kw in LAYOUTS.items():
            shards = kw["shards"] if kw["shards"] is None else min(kw["shards"], size)
            t0 = time.perf_counter()
            path = wv.save_ome_zarr(vol, Path(tmp) / f"{layout}.ome.zarr", levels=1, chunks=chunk,
                                    version=kw["version"], shards=shards, progress=False)
            write_s = time.perf_counter() - t0
            stored = sum(f.stat().st_size for f in (path / "0").rglob("*") if f.is_file())
            g = size // chunk
            bricks = list(product(range(g), range(g), range(g)))
            boxes = [tuple(slice(i * chunk, (i + 1) * chunk) for i in b) for b in bricks]
            za = zarr.open_array(str(path / "0"), mode="r")
            driver = "zarr3" if kw["version"] == "0.5" else "zarr"
            nocache = ts.Context({"cache_pool": {"total_bytes_limit": 0}})
            ta = ts.open({"driver": driver, "kvstore": {"driver": "file", "path": str(path / "0")}}, read=True,
                         context=nocache).result()
            ms = wv.open_multiscale(path, cache_bytes=0)  # decodes every brick, as ts does
            # a cache of a quarter of the volume holds the previous layer of bricks a z-major sweep needs
            ms_apron = wv.open_multiscale(path, cache_bytes=size**3 * 2 // 4)

            def with_threads():
                with ThreadPoolExecutor(4) as ex:
                    list(ex.map(lambda box: za[box], boxes))

            def batch():
                futures = [ta[box].read() for box in boxes]
                for f in futures:
                    f.result()

            methods = {
                "zarr": lambda: [za[box] for box in boxes],
                "zarr_threads": with_threads,
                "ts": lambda: [ta[box].read().result() for box in boxes],
                "ts_batch": batch,
                "warpvol": lambda: [ms.read_brick(0, b) for b in bricks],
                "warpvol_apron": lambda: [ms_apron.read_brick(0, b, apron=1) for b in bricks],
            }
            # every method reads the same voxels
            b = bricks[len(bricks) // 2]
            ref = vol.data[boxes[len(bricks) // 2]]
            assert np.array_equal(za[boxes[len(bricks) // 2]], ref)
            assert np.array_equal(ta[boxes[len(bricks) // 2]].read().result(), ref)
            assert np.array_equal(ms.read_brick(0, b), ref)
            for name, fn in methods.items():
                fn()  # warm: opened handles, page cache
                seconds = _timed(fn, reps)
                ms_per = seconds * 1e3 / len(bricks)
                mb_s = len(bricks) * chunk**3 * 2 / seconds / 1e6
                rows.append({"layout": layout, "method": name, "bricks": len(bricks), "brick": chunk,
                             "ms_per_brick": round(ms_per, 3), "decoded_MB_s": round(mb_s, 1),
                             "write_s": round(write_s, 2), "stored_MiB": round(stored / 2**20, 1)})
                print(f"{layout:12s} {name:14s} {ms_per:7.2f} ms/brick  {mb_s:7.1f} MB/s decoded", flush=True)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=512, help="edge of the cubic test volume (default 512)")
    p.add_argument("--chunk", type=int, default=64, help="brick edge (default 64)")
    p.add_argument("--reps", type=int, default=3, help="passes per method; the median is kept (default 3)")
    p.add_argument("--tmp", type=Path, default=None, help="folder for the stores (default: the system's)")
    p.add_argument("--out", type=Path, default=None, help="folder to write zarr.json into")
    args = p.parse_args(argv)
    rows = run(args.size, args.chunk, args.reps, args.tmp)
    if args.out:
        import os
        import platform
        from importlib.metadata import version

        args.out.mkdir(parents=True, exist_ok=True)
        meta = {"size": args.size, "chunk": args.chunk, "reps": args.reps, "cpu": platform.processor() or
                platform.machine(), "cores": os.cpu_count(), "zarr": version("zarr"),
                "tensorstore": version("tensorstore")}
        (args.out / "zarr.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
