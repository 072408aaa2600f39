"""The march's cost per skip mode and scene, before and after, in one call (issue #28).

    python -m bench.bench_march --device cuda:0 --data .bench-data --out OUT [--baseline .baseline]
    python -m bench.bench_march --device cpu --small --out /tmp/m        # the CPU smoke run

The parent runs one worker process per *variant* (a set of environment variables: the march's
knobs ``WARPVOL_TILE`` and ``WARPVOL_OCC_BOX`` of :mod:`warpvol.march.kernel`, or ``PYTHONPATH``
pointing at an older warpvol, ``--baseline``), so each variant compiles its own kernels and
nothing of one leaks into another. A worker renders every scene × transfer function × skip mode
at the frame size over an orbit and records, per row: the GPU time of the march (Warp's activity
timing, median over the orbit), the mean samples / lookups / lattice steps per ray (a stats frame
of the first camera), ``render`` of a uint8 frame to the host (host clock) and ``render_many``'s
frames per second for the phantom. Its first camera's float32 image goes to an ``.npz``; the
parent compares every variant's images with the first variant's (max |Δ|, pixels off by more than
1e-4) and writes ``bench_march.json`` and a table. Nothing here asserts a timing.

``--ncu`` makes a worker render only the phantom (ct-skin, ``auto`` then ``none``): the launches
Nsight Compute profiles (``bench/gpu_session.sh``'s ``march`` part), with Warp's line info on.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: (scene, transfer function) rows; ``sparse`` is generated (:func:`sparse_scene`).
ROWS = (("phantom512", "ct-skin"), ("phantom512", "ct-bone"), ("embryo", "embryo-ramp"),
        ("engine", "engine-ramp"), ("sparse", "sparse-ramp"))
SKIPS = ("none", "auto", "block", "anisotropic")
#: name → environment of a worker. The first is the reference. ``tile8x4-box-libm`` is the library's
#: default (march.kernel.TILE, OCC_BOX, sampling's libdevice opacity correction); the others pin one
#: knob each back, so each column is one step of the rework.
VARIANTS = {
    "row32-nobox": {"WARPVOL_TILE": "1x32", "WARPVOL_OCC_BOX": "0", "WARPVOL_FAST_ALPHA": "0"},
    "tile8x4-nobox": {"WARPVOL_TILE": "8x4", "WARPVOL_OCC_BOX": "0", "WARPVOL_FAST_ALPHA": "0"},
    "row32-box": {"WARPVOL_TILE": "1x32", "WARPVOL_OCC_BOX": "1", "WARPVOL_FAST_ALPHA": "0"},
    "tile8x4-box": {"WARPVOL_TILE": "8x4", "WARPVOL_OCC_BOX": "1", "WARPVOL_FAST_ALPHA": "0"},
    "tile8x4-box-libm": {"WARPVOL_TILE": "8x4", "WARPVOL_OCC_BOX": "1", "WARPVOL_FAST_ALPHA": "1"},
    "tile4x8-box-libm": {"WARPVOL_TILE": "4x8", "WARPVOL_OCC_BOX": "1", "WARPVOL_FAST_ALPHA": "1"},
    "tile8x4-box-libm-r40": {"WARPVOL_TILE": "8x4", "WARPVOL_OCC_BOX": "1", "WARPVOL_FAST_ALPHA": "1",
                             "WARPVOL_MAX_REGS": "40"},
}


def sparse_scene(n: int = 384):
    """``n``³ uint8, a few small balls in air (about 1 % of the voxels): where skipping must pay."""
    import warpvol as wv  # noqa: PLC0415

    rng = np.random.default_rng(28)
    data = np.zeros((n, n, n), np.uint8)
    for _ in range(12):
        c = rng.uniform(0.15, 0.85, 3) * n
        rad = rng.uniform(0.03, 0.07) * n
        lo = np.maximum(np.floor(c - rad).astype(int), 0)
        hi = np.minimum(np.ceil(c + rad).astype(int) + 1, n)
        z, y, x = np.ogrid[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]]  # the ball's own box only
        ball = (x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2 <= rad * rad
        data[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]][ball] = rng.integers(120, 250)
    tf = wv.TransferFunction(color=[(0, (0, 0, 0)), (120, (0.9, 0.5, 0.3)), (255, (1, 1, 0.8))],
                             opacity=[(0, 0.0), (60, 0.0), (120, 0.3), (255, 0.9)], name="sparse-ramp")
    return wv.Volume(data, spacing=(1.0, 1.0, 1.0)), {"sparse-ramp": tf}


def _scene(name, data, small):
    if name == "sparse":
        return sparse_scene(24 if small else 384)
    from . import scenes  # noqa: PLC0415

    if small:  # the smoke run: the bundled sample for the phantom, nothing for the other scans
        if name != "phantom512":
            raise FileNotFoundError(f"{name} is not part of the small run")
        return scenes.load_scene("sample128")
    return scenes.load_scene(name, data)


def worker(args) -> None:
    import warp as wp  # noqa: PLC0415

    if args.ncu:
        wp.config.lineinfo = True
    import warpvol as wv  # noqa: PLC0415

    from .timing import gpu_activity_ms, orbit  # noqa: PLC0415

    dev = wp.get_device(args.device)
    w, h = (32, 32) if args.small else (args.size, args.size)
    frames = 2 if args.small else args.frames
    records, images = [], {}
    rows = [("phantom512", "ct-skin")] if args.ncu else ROWS
    loaded = {}
    for scene, tf_name in rows:
        try:
            if scene not in loaded:
                loaded[scene] = _scene(scene, args.data, args.small)
            vol, tfs = loaded[scene]
        except FileNotFoundError as e:
            print(f"!! {scene}: {e}", flush=True)
            continue
        if tf_name not in tfs:
            continue
        cams = orbit(vol, frames)
        r = wv.Renderer(vol, tfs[tf_name], device=args.device, width=w, height=h, pixel="uint8")
        for skip in (("auto", "none") if args.ncu else SKIPS):
            s = r.frame_settings(skip=skip)
            out = r.render_device(cams[0], s).image  # compiles, builds the maps
            wp.synchronize_device(dev)
            if args.ncu:
                r.render_device(cams[0], s, out=out)  # the profiled launch
                wp.synchronize_device(dev)
                r.render(cams[0], s.replace(stats=True))  # the same rays counted (a launch ncu leaves alone)
                st = r.stats
                records.append(dict(scene=scene, tf=tf_name, skip=skip, width=w, height=h, rays=w * h,
                                    total_steps=int(np.asarray(st.steps).sum()),
                                    total_samples=int(np.asarray(st.samples).sum()),
                                    total_lookups=int(np.asarray(st.lookups).sum())))
                continue
            gpu = [gpu_activity_ms(lambda c=c: r.render_device(c, s, out=out)) for c in cams] if dev.is_cuda else []
            host = []
            for c in cams:
                wp.synchronize_device(dev)
                t0 = time.perf_counter()
                r.render(c, s)
                host.append((time.perf_counter() - t0) * 1e3)
            img = r.render(cams[0], s.replace(pixel="float32", stats=True))
            st = r.stats
            rec = dict(scene=scene, tf=tf_name, skip=skip, resolved_skip=s.config().skip, width=w, height=h,
                       gpu_ms=statistics.median(gpu) if gpu else None, gpu_ms_all=gpu,
                       render_ms=statistics.median(host), mean_samples=st.mean_samples,
                       mean_lookups=st.mean_lookups, mean_steps=st.mean_steps,
                       total_steps=int(np.asarray(st.steps).sum()), rays=w * h)
            if scene == "phantom512" and skip == "auto":
                list(r.render_many(cams[:2], s))  # warm
                wp.synchronize_device(dev)
                t0 = time.perf_counter()
                n = 0
                for _ in range(3):
                    for _img in r.render_many(cams, s, reuse_buffers=True):
                        n += 1
                rec["render_many_fps"] = n / (time.perf_counter() - t0)
            images[f"{scene}|{tf_name}|{skip}"] = img
            records.append(rec)
            print(f"{args.variant:16s} {scene:11s} {tf_name:12s} {skip:12s} gpu {rec['gpu_ms'] or 0:8.3f} ms  "
                  f"render {rec['render_ms']:8.3f} ms  samples {st.mean_samples:7.2f} steps {st.mean_steps:7.2f}",
                  flush=True)
    out = Path(args.out)
    (out / f"march_{args.variant}.json").write_text(json.dumps(dict(variant=args.variant, records=records,
                                                                     warp=wp.__version__, file=wv.__file__)))
    np.savez_compressed(Path(args.images or out) / f"march_{args.variant}_images.npz", **images)


def compare(out: Path, names: list[str], images: Path | None = None) -> list[dict]:
    """Every variant's rows with its images compared to the first variant's."""
    images = Path(images or out)
    ref_imgs = np.load(images / f"march_{names[0]}_images.npz")
    rows = []
    for name in names:
        path = out / f"march_{name}.json"
        if not path.exists():
            continue
        recs = json.loads(path.read_text())["records"]
        imgs = np.load(images / f"march_{name}_images.npz")
        for rec in recs:
            key = f"{rec['scene']}|{rec['tf']}|{rec['skip']}"
            if key in ref_imgs.files and key in imgs.files:
                d = np.abs(imgs[key].astype(np.float64) - ref_imgs[key])
                rec.update(max_abs_diff=float(d.max()), pixels_off_1e4=int((d.max(axis=-1) > 1e-4).sum()))
            rec["variant"] = name
            rows.append(rec)
    # Skipping pays: auto's speed-up over none, per variant and row.
    by = {(r["variant"], r["scene"], r["tf"], r["skip"]): r for r in rows}
    for r in rows:
        none = by.get((r["variant"], r["scene"], r["tf"], "none"))
        if none and r["gpu_ms"] and none["gpu_ms"]:
            r["speedup_vs_none"] = none["gpu_ms"] / r["gpu_ms"]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--data", default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--small", action="store_true")
    ap.add_argument("--baseline", default=None, help="a folder holding an older warpvol package, run first")
    ap.add_argument("--variants", nargs="*", default=None, help=f"names from {', '.join(VARIANTS)}")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--variant", default="current", help=argparse.SUPPRESS)
    ap.add_argument("--ncu", action="store_true")
    ap.add_argument("--images", default=None, help="where the images go (default: --out; they are large)")
    args = ap.parse_args(argv)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    if args.images:
        Path(args.images).mkdir(parents=True, exist_ok=True)
    if args.worker:
        worker(args)
        return 0
    plan = []
    if args.baseline:
        base = str(Path(args.baseline).resolve())
        plan.append(("baseline", {"WARPVOL_BENCH_IMPORT": base}))
    plan += [(n, VARIANTS[n]) for n in (args.variants if args.variants is not None else VARIANTS)]
    for name, env in plan:
        cmd = [sys.executable, "-m", "bench.bench_march", "--worker", "--variant", name, "--device", args.device,
               "--out", args.out, "--size", str(args.size), "--frames", str(args.frames)]
        cmd += ["--data", args.data] if args.data else []
        cmd += ["--small"] if args.small else []
        cmd += ["--images", args.images] if args.images else []
        e = dict(os.environ, **env)
        t0 = time.perf_counter()
        rc = subprocess.run(cmd, env=e).returncode
        print(f"# variant {name}: exit {rc}, {time.perf_counter() - t0:.0f} s", flush=True)
    names = [n for n, _ in plan if (Path(args.out) / f"march_{n}.json").exists()]
    if not names:
        print("no variant produced results", file=sys.stderr)
        return 1
    rows = compare(Path(args.out), names, args.images)
    from .common import environment, write_json  # noqa: PLC0415

    write_json(Path(args.out) / "bench_march.json", rows, environment(args.device))
    print(f"{'variant':16s} {'scene':11s} {'tf':12s} {'skip':12s} {'gpu ms':>8s} {'x none':>6s} {'render':>7s} "
          f"{'samples':>7s} {'steps':>7s} {'max|d|':>8s}")
    for r in rows:
        print(f"{r['variant']:16s} {r['scene']:11s} {r['tf']:12s} {r['skip']:12s} {r['gpu_ms'] or 0:8.3f} "
              f"{r.get('speedup_vs_none', 0):6.2f} {r['render_ms']:7.2f} {r['mean_samples']:7.2f} "
              f"{r['mean_steps']:7.2f} {r.get('max_abs_diff', float('nan')):8.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
