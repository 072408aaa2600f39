"""The Dask path's overhead against one Renderer, and where a sort-last frame's time goes (issue #21).

    python -m bench.bench_distributed                              # CPU smoke run: 48³, 64², 1 worker
    python -m bench.bench_distributed --size 256 --image 512 --device cuda --out bench/results/distributed-gpu

One volume, one camera orbit. Measured per frame (median over ``--frames``):

* ``renderer``: :meth:`Renderer.render` in this process (``interpolation="exact"``, no early
  termination: what the slabs do), the baseline;
* ``sort_last_p{P}``: :meth:`DistributedRenderer.render` with P slabs on the workers, split from
  Dask's task stream into ``render`` (the slowest slab task's compute), ``composite`` (the "over"
  tasks' compute) and ``transfer`` (the rest of the frame's wall time: scheduling, moving the
  partials between workers and the result to this process);
* ``frames``: frame-parallel (:func:`warpvol.distributed.orbit_frames`), wall time per frame of the
  whole orbit against :meth:`Renderer.render_many`.

With one worker, ``sort_last_p1 - renderer`` is the Dask overhead of a frame. Nothing asserts a
timing; on the 2-core CI machine the numbers are a smoke test, not a measurement.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import warpvol as wv


def _volume(n: int) -> wv.Volume:
    z, y, x = np.mgrid[0:n, 0:n, 0:n].astype(np.float32) / n
    data = np.sin(9 * x) + np.cos(7 * y) + np.sin(11 * z) + 0.5 * (x + y)
    return wv.Volume(data.astype(np.float32))


def _tf() -> wv.TransferFunction:
    return wv.TransferFunction([(-3, (0.1, 0.2, 1.0)), (0, (0.9, 0.9, 0.3)), (3.5, (1.0, 0.3, 0.0))],
                               [(-3, 0.0), (0, 0.02), (3.5, 0.2)])


def _median_ms(values) -> float:
    return round(statistics.median(values) * 1e3, 3)


def bench_sort_last(client, vol, tf, cams, parts, image, device):
    from distributed import get_task_stream

    from warpvol.distributed import DistributedRenderer

    dr = DistributedRenderer(client, vol, tf, parts=parts, device=device, brick=max(vol.shape[0] // 4, 8),
                             width=image, height=image, early_termination=None)
    dr.render(cams[0])  # kernels built, slabs resident
    walls, renders, composites = [], [], []
    for cam in cams:
        with get_task_stream(client) as ts:
            t0 = time.perf_counter()
            dr.render(cam)
            walls.append(time.perf_counter() - t0)
        slab = [_compute(t) for t in ts.data if str(t["key"]).startswith("warpvol-slab")]
        over = [_compute(t) for t in ts.data if str(t["key"]).startswith("warpvol-over")]
        renders.append(max(slab))
        composites.append(sum(over))
    wall, render, composite = _median_ms(walls), _median_ms(renders), _median_ms(composites)
    return {"parts": parts, "wall_ms": wall, "render_ms": render, "composite_ms": composite,
            "transfer_ms": round(wall - render - composite, 3)}


def _compute(task) -> float:
    return sum(s["stop"] - s["start"] for s in task["startstops"] if s["action"] == "compute")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=48, help="volume edge, voxels")
    p.add_argument("--image", type=int, default=64, help="image edge, pixels")
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--parts", type=int, nargs="+", default=None, help="slab counts (default: 1 and 2)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--scheduler", default=None, help="a running scheduler instead of a LocalCluster")
    p.add_argument("--out", default=None, help="folder for results.json")
    args = p.parse_args(argv)

    from distributed import Client, LocalCluster

    from warpvol.distributed import orbit_frames

    vol, tf = _volume(args.size), _tf()
    cams = wv.orbit_cameras(vol, args.frames)
    r = wv.Renderer(vol, tf, device=args.device, interpolation="exact", early_termination=None,
                    width=args.image, height=args.image)
    r.render(cams[0])
    times = []
    for cam in cams:
        t0 = time.perf_counter()
        r.render(cam)
        times.append(time.perf_counter() - t0)
    result = {"size": args.size, "image": args.image, "frames": args.frames, "device": args.device,
              "workers": args.workers, "renderer_ms": _median_ms(times)}
    cluster = None
    if args.scheduler:
        client = Client(args.scheduler)
    else:
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        result["sort_last"] = [bench_sort_last(client, vol, tf, cams, P, args.image, args.device)
                               for P in (args.parts or [1, 2])]
        s = r.frame_settings(pixel="uint8")
        list(orbit_frames(client, vol, tf, cams[:2], s, device=args.device))  # resident renderers
        t0 = time.perf_counter()
        list(orbit_frames(client, vol, tf, cams, s, device=args.device))
        result["frames_ms_per_frame"] = round((time.perf_counter() - t0) * 1e3 / len(cams), 3)
        t0 = time.perf_counter()
        list(r.render_many(cams, s))
        result["render_many_ms_per_frame"] = round((time.perf_counter() - t0) * 1e3 / len(cams), 3)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    print(f"{args.size}³ volume, {args.image}² image on {args.device}, {args.workers} worker(s)")
    print(f"  Renderer.render            {result['renderer_ms']:9.2f} ms")
    for row in result["sort_last"]:
        print(f"  sort-last P={row['parts']}             {row['wall_ms']:9.2f} ms  (render {row['render_ms']:.2f}, "
              f"composite {row['composite_ms']:.2f}, transfer/scheduling {row['transfer_ms']:.2f})")
    print(f"  frame-parallel             {result['frames_ms_per_frame']:9.2f} ms/frame  (render_many "
          f"{result['render_many_ms_per_frame']:.2f})")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(result, indent=2))
        print(f"wrote {(out / 'results.json').resolve()}")
    return result


if __name__ == "__main__":
    main()
