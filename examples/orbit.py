"""Orbit the camera around a volume with one Renderer; write a contact sheet and the frame rate.

    python examples/orbit.py [FOLDER] --frames 36 --size 1024 1024 --device cuda:0
"""

import argparse
import time

import numpy as np

import warpvol as wv


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None)
    p.add_argument("--preset", default="ct-skin", choices=wv.PRESETS)
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--skip", default="auto", choices=("auto",) + wv.SKIPS)
    p.add_argument("--size", type=int, nargs=2, default=(512, 512), metavar=("W", "H"))
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="orbit.png", help="contact sheet of the frames")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    volume = wv.load(args.input or wv.sample_path())
    w, h = args.size
    # 8-bit frames on black: what a movie or a screen shows, a quarter of the float32 copy.
    renderer = wv.Renderer(volume, args.preset, device=args.device, skip=args.skip, width=w, height=h,
                           pixel="uint8", background=(0, 0, 0))
    cameras = [wv.Camera.orbit(volume, azimuth=a, elevation=15) for a in np.linspace(0, 360, args.frames,
                                                                                       endpoint=False)]
    renderer.render(cameras[0])  # builds the kernel and the skip maps
    t0 = time.perf_counter()
    frames = list(renderer.render_many(cameras))  # each frame is an array of its own
    dt = (time.perf_counter() - t0) * 1e3 / len(cameras)
    print(f"{len(cameras)} frames {w}x{h} on {renderer.device}: {dt:.2f} ms/frame, uint8 frames on the host")
    cols = int(np.ceil(np.sqrt(len(frames))))
    rows = int(np.ceil(len(frames) / cols))
    sheet = np.zeros((rows * h, cols * w, 4), np.uint8)
    for i, f in enumerate(frames):
        r, c = divmod(i, cols)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = f
    # save_png takes premultiplied floats; these frames are already on black (alpha 255).
    path = wv.save_png(args.output, sheet.astype(np.float32) / 255.0)
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(sheet.astype(np.float32) / 255.0)


if __name__ == "__main__":
    main()
