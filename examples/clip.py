"""Cut a CT open: a clip plane through the middle of the head and a crop box, beside the uncut render.

    python examples/clip.py [FOLDER] --device cuda:0

Writes one PNG of three tiles: the plain render, the head with its left half (the image's right: the
camera faces the patient) cut away by a plane, and only what lies inside a box.
"""

import argparse

import numpy as np

import warpvol as wv


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None, help="DICOM folder or volume file (default: bundled sample)")
    p.add_argument("--preset", default="ct-bone", choices=wv.PRESETS)
    p.add_argument("--size", type=int, nargs=2, default=(384, 384), metavar=("W", "H"), help="size of each tile")
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="clip.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    volume = wv.load(args.input or wv.sample_path())
    c = np.asarray(volume.center)
    renderer = wv.Renderer(volume, args.preset, device=args.device, width=args.size[0], height=args.size[1],
                           shade=True)
    camera = wv.Camera.orbit(volume, azimuth=20, elevation=10, zoom=1.6)  # the front, a little turned
    # Keep x <= centre: the patient's right half (LPS: +x is the patient's left).
    plane = wv.ClipPlane(point=tuple(c), normal=(-1.0, 0.0, 0.0))
    # A box around the centre, 60 % of the volume on each axis (world bounds, mm).
    b = np.asarray(volume.bounds).reshape(3, 2)
    half = 0.3 * (b[:, 1] - b[:, 0])
    box = wv.CropBox.from_bounds([v for lo, hi in zip(c - half, c + half) for v in (lo, hi)])
    tiles = [renderer.render(camera), renderer.render(camera, clip_planes=[plane]),
             renderer.render(camera, crop_box=box)]
    image = np.concatenate(tiles, axis=1)
    path = wv.save_png(args.output, image)
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(image)


if __name__ == "__main__":
    main()
