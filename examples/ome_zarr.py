"""Convert a DICOM series (the bundled CT head phantom by default) to OME-Zarr and render two of its levels.

    python examples/ome_zarr.py [FOLDER] --store head.ome.zarr --device cuda:0

Needs the zarr extra (pip install 'warpvol[zarr]'). The store gets a 2x mean pyramid and per-brick
min/max (as `warpvol convert FOLDER head.ome.zarr` writes it); level 0 and level 1 are rendered side
by side, each read whole (in core) from the store. See docs/large-volumes.md.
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
    p.add_argument("--size", type=int, nargs=2, default=(512, 512), metavar=("W", "H"), help="size of each view")
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="ome_zarr.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    volume = wv.load(args.input or wv.sample_path())
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(args.store) if args.store else Path(tmp) / "scan.ome.zarr"
        wv.save_ome_zarr(volume, store, chunks=32, overwrite=bool(args.store))
        ms = wv.load(store)  # a MultiscaleVolume: nothing read yet
        print(ms.describe())
        camera = wv.Camera.orbit(ms, azimuth=30, elevation=15)
        views = [wv.render(ms.to_volume(k), "ct-bone", camera, width=args.size[0], height=args.size[1],
                           device=args.device) for k in (0, 1)]
    path = wv.save_png(args.output, np.concatenate(views, axis=1))
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(np.concatenate(views, axis=1))


if __name__ == "__main__":
    main()
