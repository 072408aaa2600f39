"""Render on a Dask cluster: a sort-last frame over the workers, checked against one process,
and a frame-parallel orbit movie (docs/distributed.md).

    python examples/distributed_orbit.py [FOLDER] --workers 2 --size 512 512
    python examples/distributed_orbit.py --scheduler tcp://head:8786 --device cuda

Without ``--scheduler`` it starts a LocalCluster of ``--workers`` single-thread processes.
Writes a PNG (the sort-last frame beside the single-process one) and an orbit GIF next to it.
"""

import argparse
from pathlib import Path

import numpy as np

import warpvol as wv


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None)
    p.add_argument("--preset", default="ct-skin", choices=wv.PRESETS)
    p.add_argument("--workers", type=int, default=2, help="LocalCluster workers (without --scheduler)")
    p.add_argument("--scheduler", default=None, help="a running scheduler's address instead of a LocalCluster")
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--size", type=int, nargs=2, default=(256, 256), metavar=("W", "H"))
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="distributed.png", help="the sort-last frame beside the single-process one")
    p.add_argument("--headless", action="store_true", help="only write the files, show no window")
    args = p.parse_args()

    from distributed import Client, LocalCluster

    from warpvol.distributed import DistributedRenderer

    volume = wv.load(args.input or wv.sample_path())
    w, h = args.size
    cluster = None
    if args.scheduler:
        client = Client(args.scheduler)
    else:
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        # Sort-last: each worker renders its slab; early termination off, so it equals one process.
        dr = DistributedRenderer(client, volume, args.preset, device=args.device, brick=32, width=w, height=h,
                                 early_termination=None)
        cam = wv.Camera.orbit(volume, azimuth=30, elevation=15)
        split = dr.render(cam)
        single = wv.Renderer(volume, args.preset, device=args.device, interpolation="exact", width=w, height=h,
                             early_termination=None).render(cam)
        print(f"{dr!r}: max |sort-last - single process| = {np.abs(split - single).max():.2e}")
        path = wv.save_png(args.output, np.concatenate([split, single], axis=1))
        print(f"wrote {path.resolve()}")
        # Frame-parallel movie: whole frames on the workers, in order into the GIF.
        movie = wv.write_orbit(volume, Path(args.output).with_suffix(".gif"), args.preset, frames=args.frames,
                               width=w - w % 2, height=h - h % 2, device=args.device, client=client,
                               progress=False)
        print(f"wrote {movie.resolve()}")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if not args.headless:
        wv.show(np.concatenate([split, single], axis=1))


if __name__ == "__main__":
    main()
