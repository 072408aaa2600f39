"""DRR forward and forward + backward (pose) timings and peak memory, warpvol vs DiffDRR.

    python -m bench.bench_drr --device cuda:0 --out bench/results/drr-h100      # GPU, 512² of phantom512
    python -m bench.bench_drr --device cpu --small --out /tmp/drr-smoke          # CPU smoke test
    python -m bench.bench_drr --device cpu --size 128 --repeats 3 --isolate --scene sample128 --out ...

Rows: (library, settings, batch, detector): median ms of a forward DRR and of forward + backward
w.r.t. the pose, and peak memory during forward + backward (GPU: warpvol's Warp mempool high-water
mark, DiffDRR's torch.cuda.max_memory_allocated; CPU: the process's RSS before and its high-water
mark after one forward + backward, ``ru_maxrss``, which is the row's own only with ``--isolate``,
one process per row). DiffDRR rows come only where ``import diffdrr`` works (its default renderer,
siddon, and trilinear, its faster documented one, at its default 500 points a ray); otherwise the
meta says why. Both render the same picture: the same mu (``hu_to_mu`` of the HU, written into
DiffDRR's density buffer) along the same rays (DiffDRR's poses, warpvol's cameras by
``from_diffdrr``); tests/test_diffdrr_compare.py holds the images equal. Nothing here asserts
timings.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

import warpvol as wv
from warpvol.drr import from_diffdrr

from . import scenes
from . import common

#: The skip modes measured: the distance map, and the occupied box alone (the default). Before
#: "box" was a skip mode (ad0571d, measured as the baseline) the DRR's "none" was that box.
DRR_SKIPS = ("chebyshev", "box" if "box" in wv.SKIPS else "none")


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


def _poses(volume, size, batch, sdd=1020.0, sod=600.0):
    """DiffDRR poses (rotation, translation), its AP view from ``sod`` mm, a little different per view,
    and the detector that covers the volume: the same rays for both libraries (``from_diffdrr``)."""
    extent = float(np.max(volume.index_to_world[:3, :3] @ (np.asarray(volume.dims) - 1.0)))
    geo = dict(sdd=sdd, height=size, delx=1.1 * extent * sdd / sod / size)
    poses = [((0.05 * k, 0.02 * k, -0.03 * k), (2.0 * k, sod - 1.0 * k, 0.5 * k)) for k in range(batch)]
    return geo, poses


def _cameras(volume, size, batch):
    geo, poses = _poses(volume, size, batch)
    return [from_diffdrr(r, t, center=volume.center, **geo) for r, t in poses]


def _rss_mib():
    """(current RSS, the process's high-water mark) in MiB (Linux)."""
    import resource  # noqa: PLC0415

    with open("/proc/self/statm") as f:
        cur = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    return cur / 2**20, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10


def _peak(run_once, dev_is_cuda):
    """CPU memory of one forward + backward: the RSS before it, the process's high-water mark
    (``ru_maxrss``) before and after, and the largest RSS a thread polling ``/proc/self/statm``
    every 0.5 ms saw during it (the high-water mark alone hides a run below the set-up's own peak).
    Meaningful only with a process to the row (--isolate)."""
    if dev_is_cuda:
        return None
    import threading  # noqa: PLC0415

    cur, hw0 = _rss_mib()
    seen, stop = [cur], threading.Event()

    def poll():
        while not stop.is_set():
            seen.append(_rss_mib()[0])
            time.sleep(0.0005)

    th = threading.Thread(target=poll, daemon=True)
    th.start()
    try:
        run_once()
    finally:
        stop.set()
        th.join()
    _, hw1 = _rss_mib()
    polled = max(seen)
    growth = max(polled, hw1 if hw1 > hw0 else cur) - cur
    return dict(rss_before_mib=cur, maxrss_before_mib=hw0, maxrss_after_mib=hw1, polled_peak_mib=polled,
                growth_mib=growth)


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

    forward()  # compile (or load) the kernels before the memory is read
    forward_backward()
    rss = _peak(forward_backward, dev.is_cuda)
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
        peak_note = "CPU: see rss" if rss else "not measured on this device"
    fb = _median_ms(forward_backward, repeats, sync)
    samples = int(np.ceil(float(np.linalg.norm(volume.extent_mm)) / drr.step))
    return dict(library="warpvol", settings=f"skip={skip}, step={drr.step:g} mm", batch=batch, size=size,
                forward_ms=fwd, forward_backward_ms=fb, peak_mib=peak, peak_note=peak_note, rss=rss,
                samples_per_ray_max=samples)


def bench_diffdrr(volume, size, batch, renderer, device, repeats):
    """DiffDRR on the same mu (written into its density buffer: its own HU rescaling would integrate
    another function), the same rays (from_diffdrr's cameras for its poses)."""
    import torch  # noqa: PLC0415
    from diffdrr.data import read  # noqa: PLC0415
    from diffdrr.drr import DRR  # noqa: PLC0415
    from torchio import ScalarImage  # noqa: PLC0415

    tdev = torch.device("cuda" if str(device).startswith("cuda") else "cpu")
    mu = torch.from_numpy(np.ascontiguousarray(wv.hu_to_mu(volume.data).transpose(2, 1, 0)))
    subject = read(ScalarImage(tensor=mu[None], affine=volume.index_to_world), orientation="AP")
    geo, poses = _poses(volume, size, batch)
    drr = DRR(subject, renderer=renderer, **geo)
    drr.density = mu
    drr = drr.to(tdev)
    rot = torch.tensor([r for r, _ in poses], dtype=torch.float32, device=tdev)
    trans = torch.tensor([t for _, t in poses], dtype=torch.float32, device=tdev)
    sync = (lambda: torch.cuda.synchronize()) if tdev.type == "cuda" else (lambda: None)

    def forward():
        with torch.no_grad():
            drr(rot, trans, parameterization="euler_angles", convention="ZXY")

    def forward_backward():
        r = rot.clone().requires_grad_(True)
        t = trans.clone().requires_grad_(True)
        drr(r, t, parameterization="euler_angles", convention="ZXY").mean().backward()
        r.grad.cpu()

    rss = _peak(forward_backward, tdev.type == "cuda")
    fwd = _median_ms(forward, repeats, sync)
    peak = None
    if tdev.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
        forward_backward()
        sync()
        peak = torch.cuda.max_memory_allocated() / 2**20
    dims = np.asarray(volume.dims)
    samples = int(dims.sum() + 3) if renderer == "siddon" else 500
    return dict(library="diffdrr", settings=f"renderer={renderer}", batch=batch, size=size, forward_ms=fwd,
                forward_backward_ms=_median_ms(forward_backward, repeats, sync), peak_mib=peak,
                peak_note="torch.cuda.max_memory_allocated" if peak is not None else "CPU: see rss", rss=rss,
                samples_per_ray_max=samples, torch_threads=torch.get_num_threads())


def _row(spec: dict, volume, device, repeats) -> dict:
    if spec["library"] == "warpvol":
        return bench_warpvol(volume, spec["size"], spec["batch"], spec["skip"], device, repeats)
    return bench_diffdrr(volume, spec["size"], spec["batch"], spec["renderer"], device or "cpu", repeats)


def _isolated(spec: dict, args) -> dict:
    """Run one row in a fresh interpreter, so its RSS high-water mark is its own."""
    cmd = [sys.executable, "-m", "bench.bench_drr", "--row", json.dumps(spec), "--scene", args.scene, "--data",
           args.data, "--repeats", str(args.repeats)] + (["--device", args.device] if args.device else [])
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1],
                         timeout=args.row_timeout)
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("ROW ")]
    if res.returncode != 0 or not lines:
        raise RuntimeError(f"row process failed (rc {res.returncode}): {res.stderr.strip()[-800:]}")
    return json.loads(lines[-1][4:])


def _load(args):
    try:
        volume, _ = scenes.load_scene(args.scene, args.data)
        return volume, args.scene
    except scenes.MissingData:
        volume, _ = scenes.load_scene("sample128", args.data)
        return volume, "sample128"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default=None, help="Warp device (default: Warp's)")
    p.add_argument("--data", default=str(scenes.DEFAULT_DATA), help="folder with the scene files")
    p.add_argument("--out", default="bench/results/drr", help="output folder")
    p.add_argument("--small", action="store_true", help="tiny sizes for a CPU smoke test")
    p.add_argument("--size", type=int, default=None, help="detector edge in pixels (default 512; 32 with --small)")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--batches", default=None, help="comma-separated batch sizes (default 1,8; 1,2 with --small)")
    p.add_argument("--scene", default="phantom512", choices=("phantom512", "sample128"),
                   help="phantom512 falls back to sample128 when its data is missing")
    p.add_argument("--isolate", action="store_true",
                   help="each row in its own process (CPU: its peak RSS is then its own)")
    p.add_argument("--row-timeout", type=float, default=1800.0, help="seconds per isolated row")
    p.add_argument("--no-diffdrr", action="store_true", help="warpvol rows only")
    p.add_argument("--row", default=None, help=argparse.SUPPRESS)  # internal: one row, printed as JSON
    args = p.parse_args(argv)
    args.repeats = args.repeats or (3 if args.small else 20)
    if args.row is not None:
        volume, _ = _load(args)
        print("ROW " + json.dumps(common.json_safe(_row(json.loads(args.row), volume, args.device, args.repeats))))
        return 0
    size = args.size or (32 if args.small else 512)
    batches = [int(b) for b in args.batches.split(",")] if args.batches else ([1, 2] if args.small else [1, 8])
    volume, scene = _load(args)
    records, notes = [], {}
    try:
        import diffdrr  # noqa: PLC0415

        import torch  # noqa: PLC0415
        import torchio  # noqa: PLC0415

        notes.update(diffdrr_version=diffdrr.__version__, torch_version=torch.__version__,
                     torchio_version=torchio.__version__, torch_threads=torch.get_num_threads())
        renderers = () if args.no_diffdrr else ("siddon", "trilinear")
    except ImportError as exc:
        notes["diffdrr"] = f"not measured: {exc}"
        renderers = ()
    specs = []
    for batch in batches:
        specs += [dict(library="warpvol", skip=skip, batch=batch, size=size) for skip in DRR_SKIPS]
        specs += [dict(library="diffdrr", renderer=r, batch=batch, size=size) for r in renderers]
    for spec in specs:
        try:
            rec = _isolated(spec, args) if args.isolate else _row(spec, volume, args.device, args.repeats)
            records.append(rec)
            print(common.table([rec], COLS), flush=True)
        except Exception as exc:  # noqa: BLE001 - a failed comparison is reported, not hidden
            if spec["library"] == "warpvol":
                raise
            notes[f"diffdrr {spec['renderer']} batch {spec['batch']}"] = f"failed: {type(exc).__name__}: {exc}"
    for r in records:
        if r.get("rss"):
            # what one forward + backward took above the RSS it started from (polled, or the
            # high-water mark where it rose), and the process's peak
            # (not ru_maxrss itself: a child's starts at its parent's RSS at fork on Linux)
            r["peak_rss_mib"] = r["rss"]["rss_before_mib"] + r["rss"]["growth_mib"]
            r["fb_rss_growth_mib"] = r["rss"]["growth_mib"]
    meta = dict(common.environment(args.device), scene=scene, notes=notes, isolated=args.isolate,
                cpu_count=os.cpu_count())
    print(common.table(records, COLS + ["peak_rss_mib", "fb_rss_growth_mib"]))
    print(f"wrote {common.write_json(Path(args.out) / 'drr.json', records, meta)}")
    return 0


COLS = ["library", "settings", "batch", "size", "forward_ms", "forward_backward_ms", "peak_mib"]


if __name__ == "__main__":
    raise SystemExit(main())
