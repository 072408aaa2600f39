"""PyVista-style arguments (cmap, clim, opacity, blending) on a volume file, e.g. an MIP.

    python examples/pyvista_style.py ../shared/data/volumes/HeadMRVolume.mhd --blending maximum --cmap bone
"""

import argparse

import warpvol as wv


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None)
    p.add_argument("--cmap", default="bone")
    p.add_argument("--clim", type=float, nargs=2, default=None)
    p.add_argument("--opacity", default="sigmoid")
    p.add_argument("--blending", default="maximum", choices=wv.BLENDINGS)
    p.add_argument("--size", type=int, nargs=2, default=(512, 512), metavar=("W", "H"))
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="pyvista_style.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    volume = wv.load(args.input or wv.sample_path())
    image = wv.render(volume, cmap=args.cmap, clim=args.clim, opacity=args.opacity, blending=args.blending,
                      width=args.size[0], height=args.size[1], device=args.device)
    path = wv.save_png(args.output, image)
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(image)


if __name__ == "__main__":
    main()
