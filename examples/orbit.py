"""Orbit the camera around a volume with one Renderer and report the time per frame.

    python examples/orbit.py [FOLDER] --frames 36 --size 1024 1024 --device cuda:0
"""

import argparse
import time

import numpy as np
import warp as wp

import warpvol as wv
from warpvol.cli import sample_path


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("input", nargs="?", default=None)
    p.add_argument("--preset", default="ct-skin", choices=wv.PRESETS)
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--skip", default="chebyshev", choices=wv.SKIPS)
    p.add_argument("--size", type=int, nargs=2, default=(512, 512), metavar=("W", "H"))
    p.add_argument("--device", default=None)
    p.add_argument("--output", default="orbit.png", help="contact sheet of the frames")
    p.add_argument("--headless", action="store_true", help="only write the PNG, show no window")
    args = p.parse_args()

    wp.config.log_level = wp.LOG_WARNING
    volume = wv.load(args.input or sample_path())
    renderer = wv.Renderer(volume, args.preset, device=args.device, skip=args.skip)
    w, h = args.size
    cameras = [wv.Camera.orbit(volume, azimuth=a) for a in np.linspace(0, 360, args.frames, endpoint=False)]
    out = renderer.render_device(cameras[0], width=w, height=h)  # builds the kernel
    frames, times = [], []
    for cam in cameras:
        wp.synchronize_device(renderer.device)
        t0 = time.perf_counter()
        renderer.render_device(cam, width=w, height=h, out=out)
        wp.synchronize_device(renderer.device)
        times.append((time.perf_counter() - t0) * 1e3)
        frames.append(out.numpy().reshape(h, w, 4))
    print(f"{len(cameras)} frames {w}x{h} on {renderer.device}: median {np.median(times):.2f} ms/frame "
          f"(kernel + launch, no host copy)")
    cols = int(np.ceil(np.sqrt(len(frames))))
    rows = int(np.ceil(len(frames) / cols))
    sheet = np.zeros((rows * h, cols * w, 4), np.float32)
    for i, f in enumerate(frames):
        r, c = divmod(i, cols)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = f
    path = wv.save_png(args.output, sheet)
    print(f"wrote {path.resolve()}")
    if not args.headless:
        wv.show(sheet)


if __name__ == "__main__":
    main()
