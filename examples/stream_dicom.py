"""Convert a DICOM series (the bundled CT head phantom by default) to OME-Zarr and render it streamed.

    python examples/stream_dicom.py [FOLDER] --store head.ome.zarr --budget "2 MiB" --device cuda:0

Needs the zarr extra (pip install 'warpvol[zarr]'). The store is read a brick at a time through a
pool of ``--budget`` bytes on the device (``wv.Renderer(store, memory_budget=...)``): the PNG shows,
left to right, the frames as the bricks arrive (the first from the coarsest level only) and the
converged one. A budget too small for the view's bricks at full detail is reported (with the
budget it needs) and the script exits with an error. See docs/large-volumes.md.
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

import warpvol as wv


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None, help="DICOM folder or volume file (default: bundled sample)")
    p.add_argument("--store", default=None, help="OME-Zarr store to write (default: a temporary folder)")
    p.add_argument("--budget", default="2 MiB",
                   help="bytes of the brick pool on the device (default 2 MiB: 131 bricks with their aprons, of the "
                        "sample pyramid's 165: enough for this view at full detail)")
    p.add_argument("--size", type=int, nargs=2, default=(384, 384), metavar=("W", "H"), help="size of each view")
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="stream_dicom.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    volume = wv.load(args.input or wv.sample_path())
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(args.store) if args.store else Path(tmp) / "scan.ome.zarr"
        wv.save_ome_zarr(volume, store, chunks=16, overwrite=bool(args.store), progress=False)
        ms = wv.load(store)  # a MultiscaleVolume: metadata only
        r = wv.Renderer(ms, "ct-bone", device=args.device, memory_budget=args.budget, width=args.size[0],
                        height=args.size[1], shade=True)
        camera = wv.Camera.orbit(ms, azimuth=30, elevation=15)
        views = []
        for _ in range(8):  # progressive: each frame uses the bricks resident now and asks for more
            frame = r.render_device(camera)
            views.append(frame.numpy())
            print(f"frame {len(views)}: {frame.coarse_pixels} pixels from coarser levels than wanted, "
                  f"{r.pool.resident} bricks resident, {r.loader.bytes_read} bytes read")
            if not r.refining:
                break
            r.wait_for_bricks()  # a viewer would draw on and take them as they come
        short = r.shortfall(frame)  # not at full detail: the budget is too small for this view
        r.close()
        if short:
            raise SystemExit(f"not converged at full detail after {len(views)} frames: {short}")
        print(f"converged after {len(views)} frames at full detail; pool {r.pool.nbytes} bytes "
              f"({r.pool.nslots} bricks of {ms.levels[0].nbricks} at level 0)")
    strip = np.concatenate(views, axis=1)
    path = wv.save_png(args.output, strip)
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(strip)


if __name__ == "__main__":
    main()
