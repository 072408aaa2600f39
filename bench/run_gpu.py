"""Every GPU measurement in one script, in parts that each fit one device call.

    python -m bench.stage_data                                    # once, here: → .bench-data
    python -m bench.run_gpu --data .bench-data --out $OUT --deadline 480   # everything, most important first
    python -m bench.run_gpu --out $OUT --only "frame" "skip"      # some items
    python -m bench.run_gpu --small --device cpu --out /tmp/x     # smoke test of the whole list

The work is one table of items (:func:`items`: name, function, arguments, the targets it measures),
issue #9's targets first: the uint8 frame on the
512 px phantom delivered to host memory with PyVista in the same run, ``render_many`` throughput
and host work (:mod:`bench.bench_frame`), every skip mode × block size and the skip-map rebuilds at
512×512×255 (:mod:`bench.bench_skip`), then PyVista on the phantom, feature costs, the error
sweep, the other scenes and the scaling. After each item its benchmark's JSON under ``--out`` is
rewritten (one file per benchmark, at most 8 files in all: the device returns no more), with the
environment (commit, GPU name, driver, Warp / VTK / PyVista versions, every default) in its
``meta``, so a run cut short still returns what it measured; ``--deadline`` stops starting new
items. An item that fails is logged with its error and the rest go on; one whose data file is
missing is logged with the file's name and listed in ``meta["missing_data"]``. Side-by-side PNGs are
packed into ``images.tar``. A summary table of the headline numbers and checks is printed last.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tarfile
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

import warpvol as wv

from . import bench_error, bench_features, bench_frame, bench_pyvista, bench_skip, common, scenes
from .timing import measure


def environment(device) -> dict:
    """:func:`bench.common.environment` plus the OpenGL renderer VTK draws with (GPU, not llvmpipe?)."""
    env = common.environment(device)
    try:
        import pyvista as pv

        pl = pv.Plotter(off_screen=True, window_size=(16, 16))
        pl.add_mesh(pv.Sphere())
        pl.screenshot(return_img=True)
        env["opengl_renderer"] = bench_pyvista.gl_renderer(pl)
        pl.close()
    except Exception as e:  # noqa: BLE001  (recorded, not fatal)
        env["pyvista_error"] = repr(e)
    return env


def _guarded(name, fn, log, errors, missing):
    t0 = time.perf_counter()
    try:
        out = fn()
    except scenes.MissingData as e:  # not a failure: this machine lacks the scan (a bare clone has none)
        log(f"-- {name}: not run, {e}")
        missing.append(dict(part=name, missing=str(e)))
        return []
    except Exception:  # noqa: BLE001  (keep going: the other scenes still count)
        msg = traceback.format_exc()
        log(f"!! {name} failed after {time.perf_counter() - t0:.1f} s\n{msg}")
        errors.append(dict(part=name, error=msg))
        return []
    log(f"-- {name}: {time.perf_counter() - t0:.1f} s")
    return out


def _pack_images(folder: Path, tar_path: Path, budget: int = 14 << 20) -> None:
    """(Re)write ``tar_path`` with the side-by-side PNGs in ``folder``: one file back from the device.

    The device returns files up to 16 MiB: 512² images go first, then the larger ones while the
    total stays under ``budget`` bytes.
    """
    if not folder.exists():
        return
    pngs = sorted(folder.glob("*.png"), key=lambda p: ("_512x512_" not in p.name, p.name))
    total = 0
    with tarfile.open(tar_path, "w") as tar:
        for png in pngs:
            size = png.stat().st_size
            if total + size > budget:
                continue
            tar.add(png, arcname=png.name)
            total += size


def scaling(b: common.Bench, sizes=(256, 512, 1024)) -> list[dict]:
    """warpvol frame time against volume size: the synthetic blobs at n³, fixed world box."""
    out = []
    for n in sizes:
        vol, tfs = scenes.load_scene("synthetic1024", size=n)
        cams = common.orbit(vol, b.frames)
        for skip in ("none", "chebyshev"):
            r = wv.Renderer(vol, next(iter(tfs.values())), device=b.device, skip=skip)
            s = r.settings.replace(width=b.size[0], height=b.size[1], step=r.default_step())
            r.render(cams[0], s)
            m = measure(r, cams, s, read_back=False, with_breakdown=False)
            rec = dict(scene="synthetic", n=n, dims=list(vol.dims), skip=skip, width=s.width, height=s.height,
                       step_mm=s.step, block_size=s.block_size, rebuild_ms=r.last_tf_update_ms, **m)
            out.append(rec)
            b.say(f"synthetic {n:5d}^3 {skip:9s} {rec['kernel_ms']:8.3f} ms  gpu {rec['gpu_ms'] or float('nan'):8.3f}"
                  f"  samples {rec['mean_samples']:.1f}")
            del r
    return out


def viewer(b: common.Bench, scene: str) -> list[dict]:
    """:func:`bench.bench_viewer.run` in this process, its record kept in ``bench_frame.json`` (kind
    ``viewer``: the device returns at most 8 files). The smoke run drags at 64² (1024² takes minutes
    on a 2-core CPU); its events, stills and edits are fewer but each one goes the same way."""
    from . import bench_viewer  # trame-rca: without it this item fails alone, the others still run

    kw = dict(size=64, events=6, stills=2, edits=2) if b.small else dict(size=1024)
    return [dict(bench_viewer.run(b.device, b.data, scene, **kw), kind="viewer")]


@dataclass(frozen=True)
class Item:
    """One row of the work table."""

    name: str
    """What ``--only`` matches and the log names."""
    output: str
    """The JSON file under ``--out`` its records join."""
    fn: Callable[..., list[dict]]
    """Called as ``fn(bench, **args)``; returns JSON-ready records."""
    args: dict = field(default_factory=dict)
    targets: tuple[str, ...] = ()
    """Keys of :data:`bench.report_targets.TARGETS` judged on its records."""


def items(small: bool) -> list[Item]:
    """The work table, in the order the run does it: the headline numbers first, so a run cut short by
    the device's time limit still has them. ``small``: the CPU smoke run's scenes and sizes."""
    main = "sample128" if small else "phantom512"
    F, S, P, E = "bench_frame.json", "bench_skip.json", "bench_pyvista.json", "bench_error.json"
    frame = dict(scene="sample128", frames=3, orbit_frames=6, host_calls=5) if small else dict(scene="phantom512")
    # The smoke run skips the rebuild timing of the 256³ scenes: minutes on a CPU, nothing new.
    skip = dict(repeats=3, scene_rebuilds=False) if small else {}
    sweep = bench_error.ErrorSweep(analytic_size=(48, 48) if small else (512, 512))
    pv = {} if small else dict(sizes=((512, 512), (1024, 1024)))
    table = [
        Item(f"frame {main}", F, bench_frame.run, frame, ("frame", "gpu", "pyvista", "throughput", "host_work")),
        Item(f"skip {main}", S, bench_skip.run, {**skip, "scene": main, "scene_rebuilds": True},
             ("skip_speedup", "lossless")),
        Item(f"rebuild {main} stacked", S, bench_skip.rebuild_stacked,
             dict(scene=main, nz=60, repeats=3) if small else dict(scene=main, nz=255, repeats=20),
             ("rebuild_chebyshev", "rebuild_anisotropic")),
        Item("skip embryo", S, bench_skip.run, dict(scene="embryo", **skip), ("skip_speedup", "lossless")),
        Item("skip engine", S, bench_skip.run, dict(scene="engine", **skip), ("lossless",)),
        Item(f"pyvista {main}", P, bench_pyvista.run, dict(scene=main, **pv)),
        Item("features", "bench_features.json", bench_features.run, dict(scene=main)),
        Item(f"error {main}", E, bench_error.run, dict(scene=main, sweep=sweep), ("default_error",)),
        Item("error analytic", E, bench_error.run, dict(sweep=sweep)),
        Item("viewer", F, viewer, dict(scene=main), ("viewer_drag", "viewer_still", "viewer_tf")),
    ]
    if small:
        return table + [Item("scaling", "bench_scaling.json", scaling, dict(sizes=(16, 32)))]
    return table + [
        Item("pyvista embryo", P, bench_pyvista.run, dict(scene="embryo", **pv)),
        Item("pyvista engine", P, bench_pyvista.run, dict(scene="engine", **pv)),
        Item("skip body512", S, bench_skip.run, dict(scene="body512"), ("lossless",)),
        Item("pyvista phantom512 1920x1080", P, bench_pyvista.run,
             dict(scene="phantom512", sizes=((1920, 1080),), blendings=("composite",))),
        Item("pyvista body512", P, bench_pyvista.run, dict(scene="body512", **pv)),
        Item("pyvista sample128", P, bench_pyvista.run, dict(scene="sample128", **pv)),
        Item("error engine", E, bench_error.run, dict(scene="engine", sweep=sweep)),
        Item("scaling", "bench_scaling.json", scaling, dict(sizes=(256, 512, 1024))),
        # 1024³ uint16 (2 GiB) once, at one size: it shows how the cost grows with size
        Item("pyvista synthetic1024", P, bench_pyvista.run,
             dict(scene="synthetic1024", sizes=((1024, 1024),), blendings=("composite",)))]


def summary(results: dict) -> str:
    """The headline numbers and every correctness check, as a short table."""
    rows = []
    for r in results.get("bench_frame.json", []):
        k = r.get("kind")
        if k == "frame":
            rows.append(dict(what=f"render {r['dtype']} (host frame)", ms=r["frame_ms"], gpu_ms=r["gpu_ms"],
                             note=f"host {r['host_ms']:.3f} launch {r['launch_ms']:.3f} copy {r['copy_ms']:.3f}"))
        elif k == "render_many":
            rows.append(dict(what=f"render_many uint8 reuse={r['reuse_buffers']}", ms=r["per_frame_ms"]))
        elif k == "throughput":
            rows.append(dict(what=f"orbit {r['frames']} frames reuse={r['reuse_buffers']}", ms=r["ms_per_frame"],
                             note=f"{r['fps']:.1f} frames/s"))
        elif k == "batch":
            rows.append(dict(what=f"render_batch uint8 N={r['batch']}", ms=r["per_frame_ms"]))
        elif k == "graph":
            rows.append(dict(what="captured graph uint8 (prototype)", ms=r["frame_ms"],
                             note=f"host {r['host_ms']:.4f} ms"))
        elif k == "host_work":
            rows.append(dict(what="render_device host work (busy/idle)", ms=r["host_busy_ms"],
                             note=f"idle {r['host_idle_ms']:.4f} ms"))
        elif k == "pyvista":
            rows.append(dict(what="PyVista frame", ms=r["pyvista_ms"],
                             note=f"x{r['ratio']:.2f} of render uint8" if r.get("ratio") else ""))
        elif k == "error":
            rows.append(dict(what=f"bench_frame part {r['part']}", ok="FAILED",
                             note=r["error"].strip().splitlines()[-1][:60]))
        elif k == "check":
            rows.append(dict(what=f"check: {r['check']}", note=f"max {r['max_lsb']} LSB",
                             ok="ok" if r["passed"] else "FAILED"))
    frames = [r for r in results.get("bench_skip.json", []) if r.get("kind") == "frame" and "lossless" in r]
    if frames:
        bad = [r for r in frames if not r["lossless"]]
        rows.append(dict(what=f"check: skipping lossless ({len(frames)} rows)", ok="ok" if not bad else "FAILED",
                         note="" if not bad else f"max |d| {max(r['max_abs_vs_none'] for r in bad):.2e}"))
    for r in results.get("bench_skip.json", []):
        if r.get("kind") == "rebuild" and r.get("stacked"):
            rows.append(dict(what=f"rebuild {'x'.join(map(str, r['dims']))} B={r['block_size']} {r['skip']}",
                             ms=r["rebuild_ms"]))
    return common.table(rows, ["what", "ms", "gpu_ms", "ok", "note"])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--data", default=str(scenes.DEFAULT_DATA))
    p.add_argument("--out", required=True)
    p.add_argument("--small", action="store_true", help="tiny sizes, for a CPU smoke test")
    p.add_argument("--deadline", type=float, default=None,
                   help="seconds after which no new item starts (what is done is already written)")
    p.add_argument("--only", nargs="+", default=None, help="run only the items whose name starts with these")
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    start = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log_file = (out / "log.txt").open("a")

    def log(msg):
        print(msg, flush=True)
        log_file.write(msg + "\n")
        log_file.flush()

    env = environment(args.device)
    log(f"environment: {env}")
    images = Path(tempfile.mkdtemp(prefix="warpvol-images-"))  # outside --out: only the tar travels
    size = common.SMALL if args.small else common.Bench()
    b = dataclasses.replace(size, device=args.device, data=args.data, images=images, log=log)
    settings = dict(size=list(b.size), frames=b.frames, block_sizes=list(b.block_sizes), small=b.small)
    results: dict[str, list] = {}
    errors: list[dict] = []
    skipped = []
    missing: list[dict] = []
    for item in items(b.small):
        name, fname = item.name, item.output
        if args.only and not any(name.startswith(o) for o in args.only):
            continue
        if args.deadline is not None and time.perf_counter() - start > args.deadline:
            skipped.append(name)
            continue
        recs = _guarded(name, lambda: item.fn(b, **item.args), log, errors, missing)
        results.setdefault(fname, []).extend(recs)
        meta = dict(env, **settings, errors=[e for e in errors], not_run=skipped, missing_data=missing)
        common.write_json(out / fname, results[fname], meta=meta)
        if fname == "bench_pyvista.json":
            _pack_images(images, out / "images.tar")
    for fname, recs in results.items():  # the final meta: every error and skipped item
        common.write_json(out / fname, recs, meta=dict(env, **settings, errors=errors, not_run=skipped,
                                                       missing_data=missing))
    log(f"done in {time.perf_counter() - start:.0f} s; failed: {[e['part'] for e in errors]}; not run: {skipped}; "
        f"data missing: {[m['part'] for m in missing]}")
    try:
        log("\n" + summary(results))
    except Exception:  # noqa: BLE001  (a missing field must not cost the results already written)
        log(f"!! summary failed\n{traceback.format_exc()}")
    log_file.close()
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
