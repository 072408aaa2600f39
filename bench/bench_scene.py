"""What clip planes, crop boxes and meshes cost (issue #23): each against the plain frame, one scene.

On the 512×512×140 CT phantom (``ct-skin``) at 1024², the median kernel time per frame over an
orbit for: the plain frame; one clip plane through the centre; six planes (a box); an axis-aligned
and an oriented crop box (the same 60 % of each axis); an opaque sphere mesh of ~1 k and ~100 k
triangles inside the head; a plane and the 100 k mesh together. Each with ``skip="none"`` and the
blending's automatic skip mode. The first-frame time includes the mesh's BVH build (``wp.Mesh``).

    python -m bench.bench_scene --device cuda:0 --data .bench-data --out bench/results/scene
    python -m bench.bench_scene --device cpu --small
"""

from __future__ import annotations

import sys
import time

import numpy as np
import warp as wp

import warpvol as wv

from . import common, scenes
from .timing import measure


def sphere(radius: float, centre, n_theta: int, n_phi: int) -> wv.Mesh:
    """A UV sphere of 2 n_theta (n_phi - 1) triangles (NumPy: the GPU machine has no VTK)."""
    th = np.linspace(0, 2 * np.pi, n_theta, endpoint=False)
    ph = np.linspace(0, np.pi, n_phi + 1)[1:-1]
    ring = np.stack([np.outer(np.sin(ph), np.cos(th)), np.outer(np.sin(ph), np.sin(th)),
                     np.outer(np.cos(ph), np.ones_like(th))], -1).reshape(-1, 3)
    pts = np.concatenate([[(0, 0, 1)], ring, [(0, 0, -1)]]) * radius + np.asarray(centre)
    idx = 1 + np.arange(len(ph) * n_theta).reshape(len(ph), n_theta)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.zeros(n_theta, int), idx[0], nxt[0]], -1),
             np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3), np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3),
             np.stack([np.full(n_theta, len(pts) - 1), nxt[-1], idx[-1]], -1)]
    return wv.Mesh(pts, np.concatenate(faces))


def variants(vol):
    c = np.asarray(vol.center)
    b = np.asarray(vol.bounds).reshape(3, 2)
    half = 0.3 * (b[:, 1] - b[:, 0])
    box = wv.CropBox(tuple(c), tuple(half))
    q = np.array([[np.cos(0.5), np.sin(0.5), 0.0], [-np.sin(0.5), np.cos(0.5), 0.0], [0.0, 0.0, 1.0]])
    turned = wv.CropBox(tuple(c), tuple(half), axes=q)
    r = 0.25 * float(np.min(b[:, 1] - b[:, 0]))
    small, big = sphere(r, c, 24, 21), sphere(r, c, 224, 224)
    plane = [(tuple(c), (-1.0, 0.0, 0.0))]
    return (("plain", {}), ("1 plane", dict(clip_planes=plane)), ("6 planes", dict(clip_planes=box.planes())),
            ("crop box", dict(crop_box=box)), ("oriented crop box", dict(crop_box=turned)),
            (f"mesh {small.n_faces} tris", dict(meshes=[small])), (f"mesh {big.n_faces} tris", dict(meshes=[big])),
            (f"1 plane + mesh {big.n_faces} tris", dict(clip_planes=plane, meshes=[big])))


def run(device=None, data_dir=None, scene="phantom512", size=(1024, 1024), frames: int = 20,
        skips=("none", "auto"), log=print) -> list[dict]:
    device = str(wp.get_device(device))
    vol, tfs = scenes.load_scene(scene, data_dir)
    cams = common.orbit(vol, frames)
    r = wv.Renderer(vol, tfs["ct-skin"], device=device)
    records = []
    for label, extra in variants(vol):
        for skip in skips:
            s = r.settings.replace(width=size[0], height=size[1], skip=skip, **extra)
            wp.synchronize_device(device)
            t0 = time.perf_counter()
            r.render(cams[0], s)
            first_ms = (time.perf_counter() - t0) * 1e3
            m = measure(r, cams, s, read_back=False, with_breakdown=False)
            rec = dict(scene=scene, dims=list(vol.dims), variant=label, skip=s.resolved_skip, width=size[0],
                       height=size[1], first_frame_ms=first_ms, config=s.config().key(), **m)
            records.append(rec)
            if log:
                log(f"{label:30s} {s.resolved_skip:9s} {rec['kernel_ms']:8.3f} ms  first {first_ms:8.1f} ms  "
                    f"samples {rec['mean_samples']:7.1f}")
    base = {rec["skip"]: rec["kernel_ms"] for rec in records if rec["variant"] == "plain"}
    for rec in records:
        rec["relative_to_plain"] = rec["kernel_ms"] / base[rec["skip"]]
        rec["extra_ms"] = rec["kernel_ms"] - base[rec["skip"]]
    return records


COLUMNS = ["variant", "skip", "gpu_ms", "kernel_ms", "extra_ms", "relative_to_plain", "mean_samples", "first_frame_ms"]


def main(argv=None) -> int:
    p = common.arg_parser(__doc__, "bench/results/scene")
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    if args.small:
        kw = dict(scene="sample128", size=(24, 24), frames=args.frames or 2)
    else:
        kw = dict(frames=args.frames or 20)
    records = run(args.device, args.data, **kw)
    return common.finish(args.out, "bench_scene.json", records, COLUMNS, args.device, small=args.small, **kw)


if __name__ == "__main__":
    sys.exit(main())
