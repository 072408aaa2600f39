"""DRR forward and forward + backward (pose) timings and peak memory, warpvol vs DiffDRR.

    python -m bench.bench_drr --device cuda:0 --out bench/results/drr-h100      # GPU, 512² of phantom512
    python -m bench.bench_drr --device cpu --small --out /tmp/drr-smoke          # CPU smoke test

Rows: (library, settings, batch, detector): median ms of a forward DRR and of forward + backward
w.r.t. the pose, and peak device memory during forward + backward (warpvol: Warp's mempool high
water mark; DiffDRR: torch.cuda.max_memory_allocated; None on CPU). DiffDRR rows come only where
``import diffdrr`` works (its default renderer, siddon, and trilinear, its faster documented one);
otherwise the meta says why. Nothing here asserts timings.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import warp as wp

import warpvol as wv

from . import scenes
from . import common


def _median_ms(fn, repeats, sync):
    fn()
    sync()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync()
        out.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(out))


def _cameras(volume, size, batch, sdd=1020.0, sod=600.0):
    extent = float(np.max(volume.index_to_world[:3, :3] @ (np.asarray(volume.dims) - 1.0)))
    delx = 1.1 * extent * sdd / sod / size
    base = wv.DetectorCamera.facing(volume.center, sod=sod, sdd=sdd, height=size, delx=delx,
                                    rotation=(0.0, -np.pi / 2, 0.0))
    return [base.with_pose(base.pose + np.array([0.05 * k, 0.02 * k, -0.03 * k, 2.0 * k, -1.0 * k, 0.5 * k]))
            for k in range(batch)]


def bench_warpvol(volume, size, batch, skip, device, repeats):
    drr = wv.DRR(volume, units="hu", skip=skip, device=device)
    cams = _cameras(volume, size, batch)
    dev = drr.device
    shape = (batch, size, size)
    out = wp.empty(shape, dtype=wp.float32, device=dev)
    grad = wp.full(shape, 1.0 / (size * size), dtype=wp.float32, device=dev)
    sync = lambda: wp.synchronize_device(dev)  # noqa: E731

    def forward():
        drr.render_device(cams, out=out)

    def forward_backward():
        drr.render_device(cams, out=out)
        gpose = wp.zeros((batch, 12), dtype=wp.float64, device=dev)
        drr.backward_device(drr.views(cams), shape, grad, out, grad_pose=gpose)
        gpose.numpy()  # the pose gradient reaches the host, as an optimiser needs it

    fwd = _median_ms(forward, repeats, sync)
    peak = None
    if dev.is_cuda and wp.is_mempool_enabled(dev):
        sync()
        base = wp.get_mempool_used_mem_current(dev)
        forward_backward()
        sync()
        # The process's high-water mark (the volume, skip maps and earlier rows included): an upper bound.
        peak = wp.get_mempool_used_mem_high(dev) / 2**20
        peak_note = f"mempool high-water mark of the process (in use before this row: {base / 2**20:.1f} MiB)"
    else:
        peak_note = "not measured on this device"
    fb = _median_ms(forward_backward, repeats, sync)
    return dict(library="warpvol", settings=f"skip={skip}, step={drr.step:g} mm", batch=batch, size=size,
                forward_ms=fwd, forward_backward_ms=fb, peak_mib=peak, peak_note=peak_note)


def bench_diffdrr(volume, size, batch, renderer, device, repeats):
    import torch  # noqa: PLC0415
    from diffdrr.data import read  # noqa: PLC0415
    from diffdrr.drr import DRR  # noqa: PLC0415
    from torchio import ScalarImage  # noqa: PLC0415

    tdev = torch.device("cuda" if str(device).startswith("cuda") else "cpu")
    affine = np.eye(4)
    affine[:3, :3] = np.diag(volume.spacing)
    image = ScalarImage(tensor=torch.tensor(volume.data.transpose(2, 1, 0)[None].astype(np.float32)), affine=affine)
    subject = read(image)
    extent = float(np.max(np.asarray(volume.spacing) * (np.asarray(volume.dims) - 1.0)))
    drr = DRR(subject, sdd=1020.0, height=size, delx=1.1 * extent * 1020.0 / 600.0 / size,
              renderer=renderer).to(tdev)
    rot = torch.zeros(batch, 3, device=tdev)
    trans = torch.tensor([[0.0, 600.0, 0.0]] * batch, device=tdev)
    sync = (lambda: torch.cuda.synchronize()) if tdev.type == "cuda" else (lambda: None)

    def forward():
        with torch.no_grad():
            drr(rot, trans, parameterization="euler_angles", convention="ZXY")

    def forward_backward():
        r = rot.clone().requires_grad_(True)
        t = trans.clone().requires_grad_(True)
        drr(r, t, parameterization="euler_angles", convention="ZXY").mean().backward()
        r.grad.cpu()

    fwd = _median_ms(forward, repeats, sync)
    peak = None
    if tdev.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
        forward_backward()
        sync()
        peak = torch.cuda.max_memory_allocated() / 2**20
    fb = _median_ms(forward_backward, repeats, sync)
    return dict(library="diffdrr", settings=f"renderer={renderer}", batch=batch, size=size, forward_ms=fwd,
                forward_backward_ms=fb, peak_mib=peak, peak_note="torch.cuda.max_memory_allocated")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default=None, help="Warp device (default: Warp's)")
    p.add_argument("--data", default=str(scenes.DEFAULT_DATA), help="folder with the scene files")
    p.add_argument("--out", default="bench/results/drr", help="output folder")
    p.add_argument("--small", action="store_true", help="tiny sizes for a CPU smoke test")
    p.add_argument("--size", type=int, default=None, help="detector edge in pixels (default 512; 32 with --small)")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--scene", default="phantom512", choices=("phantom512", "sample128"),
                   help="phantom512 falls back to sample128 when its data is missing")
    args = p.parse_args(argv)
    size = args.size or (32 if args.small else 512)
    repeats = args.repeats or (3 if args.small else 20)
    try:
        volume, _ = scenes.load_scene(args.scene, args.data)
        scene = args.scene
    except scenes.MissingData:
        volume, _ = scenes.load_scene("sample128", args.data)
        scene = "sample128"
    records, notes = [], {}
    for batch in (1, 8) if not args.small else (1, 2):
        for skip in ("chebyshev", "none"):
            records.append(bench_warpvol(volume, size, batch, skip, args.device, repeats))
        try:
            import diffdrr  # noqa: F401, PLC0415
        except ImportError as exc:
            notes["diffdrr"] = f"not measured: {exc}"
            continue
        for renderer in ("siddon", "trilinear"):
            try:
                records.append(bench_diffdrr(volume, size, batch, renderer, args.device or "cpu", repeats))
            except Exception as exc:  # noqa: BLE001 - a failed comparison is reported, not hidden
                notes[f"diffdrr {renderer} batch {batch}"] = f"failed: {type(exc).__name__}: {exc}"
    cols = ["library", "settings", "batch", "size", "forward_ms", "forward_backward_ms", "peak_mib"]
    meta = dict(common.environment(args.device), scene=scene, notes=notes)
    print(common.table(records, cols))
    print(f"wrote {common.write_json(Path(args.out) / 'drr.json', records, meta)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
