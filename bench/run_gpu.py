"""Every GPU measurement in one script, in parts that each fit one device call.

    python -m bench.stage_data                                    # once, here: → .bench-data
    python -m bench.run_gpu --data .bench-data --out $OUT --deadline 480   # everything, most important first
    python -m bench.run_gpu --out $OUT --only "frame" "skip"      # some items
    python -m bench.run_gpu --small --device cpu --out /tmp/x     # smoke test of the whole list

The work is a list of items (:func:`work_list`), issue #9's targets first: the uint8 frame on the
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
import sys
import tarfile
import tempfile
import time
import traceback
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
        env["opengl_renderer"] = bench_pyvista._gl_renderer(pl)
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


def scaling(device, sizes=(256, 512, 1024), image=(1024, 1024), frames: int = 20, log=print) -> list[dict]:
    """warpvol frame time against volume size: the synthetic blobs at n³, fixed world box."""
    out = []
    for n in sizes:
        vol, tfs = scenes.load_scene("synthetic1024", size=n)
        tf = next(iter(tfs.values()))
        cams = common.orbit(vol, frames)
        for skip in ("none", "chebyshev"):
            r = wv.Renderer(vol, tf, device=device, skip=skip)
            s = r.settings.replace(width=image[0], height=image[1], step=r.default_step())
            r.render(cams[0], s)
            m = measure(r, cams, s, read_back=False, with_breakdown=False)
            rec = dict(scene="synthetic", n=n, dims=list(vol.dims), skip=skip, width=image[0], height=image[1],
                       step_mm=s.step, block_size=s.block_size, rebuild_ms=r.last_tf_update_ms, **m)
            out.append(rec)
            log(f"synthetic {n:5d}^3 {skip:9s} {rec['kernel_ms']:8.3f} ms  gpu {rec['gpu_ms'] or float('nan'):8.3f}"
                f"  samples {rec['mean_samples']:.1f}")
            del r
    return out


def viewer(dev, data, scene: str, small: bool) -> list[dict]:
    """:func:`bench.bench_viewer.run` in this process, its record kept in ``bench_frame.json`` (kind
    ``viewer``: the device returns at most 8 files). The smoke run drags at 64² (1024² takes minutes
    on a 2-core CPU); its events, stills and edits are fewer but each one goes the same way."""
    from . import bench_viewer  # trame-rca: without it this item fails alone, the others still run

    kw = dict(size=64, events=6, stills=2, edits=2) if small else dict(size=1024)
    return [dict(bench_viewer.run(dev, data, scene, **kw), kind="viewer")]


def work_list(args, log, small: bool):
    """(name, output JSON, thunk) in the order the run does them: the headline numbers first, so a
    run cut short by the device's time limit still has them."""
    dev, data = args.device, args.data
    frames = 2 if small else 20
    size = (32, 32) if small else (1024, 1024)
    sizes = ((32, 32),) if small else ((512, 512), (1024, 1024))
    images = Path(tempfile.mkdtemp(prefix="warpvol-images-"))  # outside --out: only the tar travels
    B = (2, 4) if small else bench_skip.BLOCK_SIZES
    main_scene = "sample128" if small else "phantom512"

    def pv(name, sz=sizes, blendings=bench_pyvista.BLENDINGS):
        return lambda: bench_pyvista.run(dev, data, sz, frames, out_dir=images, scene_names=(name,),
                                         blendings=blendings, synthetic_size=48 if small else None, log=log)

    def skip(name):
        # The smoke test skips the rebuild timing of the 256³ scenes: minutes on a CPU, nothing new.
        return lambda: bench_skip.run(dev, data, size, frames, scene_names=(name,), block_sizes=B,
                                      rebuild_dims=None, repeats=3 if small else 20,
                                      scene_rebuilds=not small or name == main_scene, log=log)

    def err(name, analytic=False):
        asize = bench_error.SMALL_ANALYTIC_SIZE if small else bench_error.ANALYTIC_SIZE
        return lambda: bench_error.run(dev, data, (32, 32) if small else size, 3 if small else frames,
                                       scene_names=(name,) if name else (), analytic=analytic,
                                       analytic_size=asize, log=log)

    frame_kw = dict(bench_frame.SMALL) if small else dict(scene="phantom512", size=size, frames=frames)
    rebuild_scene = "sample128" if small else "phantom512"
    rebuild = (lambda: bench_skip.rebuild_stacked(data, B, dev, 3, 60, "sample128", log)) if small else (
        lambda: bench_skip.rebuild_stacked(data, B, dev, 20, 255, "phantom512", log))
    items = [(f"frame {main_scene}", "bench_frame.json", lambda: bench_frame.run(dev, data, log=log, **frame_kw)),
             (f"skip {main_scene}", "bench_skip.json", skip(main_scene)),
             (f"rebuild {rebuild_scene} stacked", "bench_skip.json", rebuild),
             ("skip embryo", "bench_skip.json", skip("embryo")),
             ("skip engine", "bench_skip.json", skip("engine")),
             (f"pyvista {main_scene}", "bench_pyvista.json", pv(main_scene)),
             ("features", "bench_features.json", lambda: bench_features.run(
                 dev, data, scene=main_scene, size=size, frames=frames, log=log)),
             (f"error {main_scene}", "bench_error.json", err(main_scene)),
             ("error analytic", "bench_error.json", err(None, analytic=True))]
    items.append(("viewer", "bench_frame.json", lambda: viewer(dev, data, main_scene, small)))
    if not small:
        items += [("pyvista embryo", "bench_pyvista.json", pv("embryo")),
                  ("pyvista engine", "bench_pyvista.json", pv("engine")),
                  ("skip body512", "bench_skip.json", skip("body512")),
                  ("pyvista phantom512 1920x1080", "bench_pyvista.json", pv("phantom512", ((1920, 1080),),
                                                                              ("composite",))),
                  ("pyvista body512", "bench_pyvista.json", pv("body512")),
                  ("pyvista sample128", "bench_pyvista.json", pv("sample128")),
                  ("error engine", "bench_error.json", err("engine")),
                  ("scaling", "bench_scaling.json", lambda: scaling(dev, (256, 512, 1024), size, frames, log=log)),
                  # 1024³ uint16 (2 GiB) once, at one size: it shows how the cost grows with size
                  ("pyvista synthetic1024", "bench_pyvista.json", pv("synthetic1024", ((1024, 1024),),
                                                                      ("composite",)))]
    else:
        items.append(("scaling", "bench_scaling.json", lambda: scaling(dev, (16, 32), size, frames, log=log)))
    return items, images, dict(size=list(size), frames=frames, block_sizes=list(B))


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
    items, images, settings = work_list(args, log, args.small)
    results: dict[str, list] = {}
    errors: list[dict] = []
    skipped = []
    missing: list[dict] = []
    for name, fname, thunk in items:
        if args.only and not any(name.startswith(o) for o in args.only):
            continue
        if args.deadline is not None and time.perf_counter() - start > args.deadline:
            skipped.append(name)
            continue
        recs = _guarded(name, thunk, log, errors, missing)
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
