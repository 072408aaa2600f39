"""Axial, coronal, sagittal and an oblique slice of a CT, with a CT window and with the 3-D render's
transfer function.

    python examples/slices.py [FOLDER] --window -160 240

Writes one PNG: the top row in grey levels (the window), the bottom row through the transfer
function. Axial is seen from the feet, coronal from the front (the patient's right on the image's
left), sagittal from the patient's left (docs/scene.md).
"""

import argparse

import numpy as np
from PIL import Image

import warpvol as wv


def tile(rgba, size):
    """A slice on a black square tile of ``size`` pixels, aspect kept (the slices differ in shape)."""
    img = Image.fromarray(wv.to_uint8(wv.composite(rgba)))
    scale = min(size[0] / img.size[0], size[1] / img.size[1])
    img = img.resize((max(1, int(img.size[0] * scale)), max(1, int(img.size[1] * scale))), Image.Resampling.BILINEAR)
    out = Image.new("RGB", size)
    out.paste(img, ((size[0] - img.size[0]) // 2, (size[1] - img.size[1]) // 2))
    return np.asarray(out)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None, help="DICOM folder or volume file (default: bundled sample)")
    p.add_argument("--window", type=float, nargs=2, default=(-160.0, 240.0), metavar=("LO", "HI"),
                   help="data range from black to white (default: a soft-tissue window, HU)")
    p.add_argument("--preset", default="ct-bone", choices=wv.PRESETS)
    p.add_argument("--size", type=int, nargs=2, default=(256, 256), metavar=("W", "H"), help="size of each tile")
    p.add_argument("--device", default=None, help="unused: slices are sampled on the host (kept for the examples' "
                                                    "common options)")
    p.add_argument("--output", default="slices.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    volume = wv.load(args.input or wv.sample_path())
    tf = wv.TransferFunction.preset(args.preset, value_range=volume.value_range)
    # An oblique plane through the centre, tilted 30 degrees from axial about the x axis.
    a = np.radians(30)
    views = ["axial", "coronal", "sagittal", (tuple(volume.center), (0.0, np.sin(a), np.cos(a)))]
    size = tuple(args.size)
    top = [tile(wv.slice(volume, v, window=args.window), size) for v in views]
    bottom = [tile(wv.slice(volume, v, tf=tf), size) for v in views]
    image = np.concatenate([np.concatenate(top, axis=1), np.concatenate(bottom, axis=1)], axis=0)
    rgba = np.concatenate([image / 255.0, np.ones(image.shape[:2] + (1,))], axis=-1)
    path = wv.save_png(args.output, rgba)
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(image)


if __name__ == "__main__":
    main()
