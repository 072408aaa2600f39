"""The card's floors for a frame: texture-sample rate and read-back bandwidth (issue #17).

    python -m bench.bench_texture --device cuda:0 --out $OUT

* ``texture``: one thread per pixel of a 1024² image marches a straight, coherent ray through a
  512×512×140 int16 ``wp.Texture3D`` (the phantom's size and dtype, random values: never zeros)
  with ``texture_sample`` and nothing else; samples per second is the ceiling no ray caster on
  that card passes. Rays run along x (texture rows, the cache-friendly order) and along z.
* ``readback``: a 1024² uint8 RGBA frame (4 MiB) device → pinned host, the copy every delivered
  frame pays.

GPU times are Warp's activity timing (events around the launch / memcpy), medians of 20.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import numpy as np
import warp as wp

from . import common
from .timing import gpu_activity_ms


@wp.kernel
def _march(tex: wp.Texture3D, n: int, axis: int, out: wp.array2d(dtype=float)):
    i, j = wp.tid()
    acc = float(0.0)
    for k in range(n):
        t = float(k) * 0.5 + 0.25  # half-voxel steps, as the renderer's default
        p = wp.vec3(t, float(j) * 0.5 + 0.5, float(i) * 0.137 + 0.5)  # along x
        if axis == 2:
            p = wp.vec3(float(j) * 0.5 + 0.5, float(i) * 0.5 + 0.5, t * 0.27)  # along z
        acc += wp.texture_sample(tex, p, dtype=float)
    out[i, j] = acc


def run(device: str, size: int = 1024, reps: int = 20) -> list[dict]:
    dev = wp.get_device(device)
    rng = np.random.default_rng(0)
    vol = rng.integers(-1000, 2000, size=(140, 512, 512), dtype=np.int16)
    tex = wp.Texture3D(vol, filter_mode=wp.TextureFilterMode.LINEAR, address_mode=wp.TextureAddressMode.CLAMP,
                       normalized_coords=False, device=dev)
    out = wp.zeros((size, size), dtype=float, device=dev)
    rows = []
    for axis, n in ((0, 1024), (2, 512)):
        launch = lambda: wp.launch(_march, (size, size), [tex, n, axis, out], device=dev)  # noqa: E731
        launch()
        wp.synchronize_device(dev)
        ms = statistics.median(gpu_activity_ms(launch) for _ in range(reps)) if dev.is_cuda else None
        samples = size * size * n
        rows.append(dict(kind="floor", name=f"texture_sample along {'xz'[axis // 2]}", gpu_ms=ms, samples=samples,
                         gsamples_per_s=samples / ms / 1e6 if ms else None,
                         note="int16 512x512x140 Texture3D, trilinear, coherent rays, 1024² threads"))
    img = wp.empty((size, size, 4), dtype=wp.uint8, device=dev)
    host = wp.empty((size, size, 4), dtype=wp.uint8, device="cpu", pinned=dev.is_cuda)
    copy = lambda: wp.copy(host, img)  # noqa: E731
    copy()
    wp.synchronize_device(dev)
    if dev.is_cuda:
        ms = statistics.median(gpu_activity_ms(copy, wp.TIMING_MEMCPY) for _ in range(reps))
        rows.append(dict(kind="floor", name="uint8 1024² read-back", gpu_ms=ms, bytes=img.capacity,
                         gbytes_per_s=img.capacity / ms / 1e6, note="device → pinned host, 4 MiB"))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--out", default="bench/results")
    ap.add_argument("--size", type=int, default=1024, help="image edge (threads per side)")
    args = ap.parse_args(argv)
    rows = run(args.device, size=args.size)
    print(common.table(rows, ["name", "gpu_ms", "gsamples_per_s", "gbytes_per_s"]))
    print(f"wrote {common.write_json(Path(args.out) / 'texture.json', rows, common.environment(args.device))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
