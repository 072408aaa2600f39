"""Render a DICOM series (the bundled CT head phantom by default) with a preset transfer function.

    python examples/render_dicom.py [FOLDER] --preset ct-bone --shade --device cuda:0
"""

import argparse

import warpvol as wv


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None, help="DICOM folder or volume file (default: bundled sample)")
    p.add_argument("--preset", default="ct-bone", choices=wv.PRESETS)
    p.add_argument("--shade", action="store_true")
    p.add_argument("--size", type=int, nargs=2, default=(512, 512), metavar=("W", "H"))
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="render_dicom.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    volume = wv.load(args.input or wv.sample_path())
    print(volume)
    camera = wv.Camera.orbit(volume, azimuth=30, elevation=15)
    image = wv.render(volume, args.preset, camera, width=args.size[0], height=args.size[1], shade=args.shade,
                      device=args.device)
    path = wv.save_png(args.output, image)
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(image)


if __name__ == "__main__":
    main()
