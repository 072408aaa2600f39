"""Two-channel "microscopy" in one ray: green and magenta channels, each with its own transfer
function, combined additively (composite) and as a two-channel maximum projection, side by side.

    python examples/channels.py --combine max
"""

import argparse

import numpy as np

import warpvol as wv


def blobs(seed: int, shape=(64, 64, 64), n=12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z, y, x = np.indices(shape)
    out = np.zeros(shape, np.float32)
    for _ in range(n):
        c = rng.uniform(0.15, 0.85, 3) * shape
        r = rng.uniform(2.5, 6.0)
        out += np.exp(-((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / (2 * r * r)).astype(np.float32)
    return (np.clip(out, 0, 1) * 255).astype(np.uint8)


def ramp(rgb) -> wv.TransferFunction:
    return wv.TransferFunction([(0, (0, 0, 0)), (255, rgb)], [(0, 0.0), (40, 0.0), (255, 0.5)])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--combine", default="additive", choices=wv.COMBINES)
    p.add_argument("--size", type=int, nargs=2, default=(384, 384), metavar=("W", "H"))
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="channels.png")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    green, magenta = blobs(1), blobs(2)
    scene = wv.Channels([green, magenta], [ramp((0.1, 1.0, 0.2)), ramp((1.0, 0.1, 0.9))], combine=args.combine,
                        spacing=(0.5, 0.5, 1.0))
    r = wv.Renderer(scene, device=args.device)
    cam = wv.Camera.orbit(r.volume, azimuth=35, elevation=20)
    w, h = args.size
    tiles = [r.render(cam, width=w, height=h, blending=b, pixel="uint8") for b in ("composite", "maximum")]
    path = wv.save_png(args.output, np.concatenate(tiles, axis=1))
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(np.concatenate(tiles, axis=1))


if __name__ == "__main__":
    main()
