"""Every GPU measurement in one script, in parts that each fit one device call.

    python -m bench.run_gpu --out $OUT --deadline 480            # everything, most important first
    python -m bench.run_gpu --out $OUT --only "skip" "features"  # some items
    python -m bench.run_gpu --small --device cpu --out /tmp/x    # smoke test

The work is a list of items (:func:`work_list`), the headline numbers first (the 512 px phantom
against PyVista, its skip modes, feature costs and error sweep), then the other scenes. After
each item its benchmark's JSON under ``--out`` is rewritten (one file per benchmark: the device
returns at most 8), with the environment (GPU name, driver, Warp / VTK / PyVista versions) in
its ``meta``, so a run cut short still returns what it measured; ``--deadline`` stops starting new
items. An item that fails is logged with its error and the rest go on. Side-by-side PNGs are
packed into ``images.tar``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tarfile
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

try:
    from . import bench_features, bench_pyvista, bench_skip, common, scenes
except ImportError:  # run as a script
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import bench_features  # type: ignore[no-redef]
    import bench_pyvista  # type: ignore[no-redef]
    import bench_skip  # type: ignore[no-redef]
    import common  # type: ignore[no-redef]
    import scenes  # type: ignore[no-redef]

import warp as wp

import warpvol as wv
from warpvol.compare import time_warpvol


def environment(device) -> dict:
    """common.environment plus the driver, the GPU's memory and the VTK / PyVista versions and GL renderer."""
    env = common.environment(device)
    try:
        env["nvidia_smi"] = subprocess.run(
            ["nvidia-smi", "--query-gpu=name,driver_version,memory.total,clocks.max.sm", "--format=csv,noheader"],
            capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError) as e:
        env["nvidia_smi"] = f"unavailable: {e}"
    try:
        import pyvista as pv
        import vtk

        env["pyvista"], env["vtk"] = pv.__version__, vtk.vtkVersion.GetVTKVersion()
        pl = pv.Plotter(off_screen=True, window_size=(16, 16))
        pl.add_mesh(pv.Sphere())
        pl.screenshot(return_img=True)
        env["opengl_renderer"] = bench_pyvista._gl_renderer(pl)
        pl.close()
    except Exception as e:  # noqa: BLE001  (recorded, not fatal)
        env["pyvista_error"] = repr(e)
    return env


def _guarded(name, fn, log, errors):
    t0 = time.perf_counter()
    try:
        out = fn()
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
    """warpvol kernel time against volume size: the synthetic blobs at n³, fixed world box."""
    out = []
    for n in sizes:
        vol, tfs = scenes.load_scene("synthetic1024", size=n)
        tf = next(iter(tfs.values()))
        cams = common.orbit(vol, frames)
        for skip in ("none", "chebyshev"):
            r = wv.Renderer(vol, tf, device=device, skip=skip)
            kw = dict(width=image[0], height=image[1])
            r.render(cams[0], **kw)
            _, kernel = time_warpvol(r, cams, read_back=False, **kw)
            r.render(cams[0], stats=True, **kw)
            rec = dict(scene="synthetic", n=n, dims=list(vol.dims), skip=skip, width=image[0], height=image[1],
                       step_mm=r.default_step(), kernel_ms=common.median(kernel), kernel_ms_all=kernel,
                       mean_samples=r.stats.mean_samples, rebuild_ms=r.last_tf_update_ms)
            out.append(rec)
            log(f"synthetic {n:5d}^3 {skip:9s} {rec['kernel_ms']:8.3f} ms  samples {rec['mean_samples']:.1f}")
            del r
    return out


def work_list(args, log, small: bool):
    """(name, output JSON, thunk) in the order the run does them: the headline numbers first, so a
    run cut short by the device's time limit still has them."""
    try:
        from . import bench_error
    except ImportError:
        import bench_error  # type: ignore[no-redef]

    dev, data = args.device, args.data
    frames = 2 if small else 20
    size = (32, 32) if small else (1024, 1024)
    sizes = ((32, 32),) if small else ((512, 512), (1024, 1024))
    images = Path(tempfile.mkdtemp(prefix="warpvol-images-"))  # outside --out: only the tar travels
    B = (4, 8) if small else bench_skip.BLOCK_SIZES
    main_scene = "sample128" if small else "phantom512"

    def pv(name, sz=sizes, blendings=bench_pyvista.BLENDINGS):
        return lambda: bench_pyvista.run(dev, data, sz, frames, out_dir=images, scene_names=(name,),
                                         blendings=blendings, synthetic_size=48 if small else None, log=log)

    def skip(name, rebuild=None):
        return lambda: bench_skip.run(dev, data, size, frames, scene_names=(name,), block_sizes=B,
                                      rebuild_dims=rebuild, repeats=3 if small else 20, log=log)

    def err(name, analytic=False):
        asize = bench_error.SMALL_ANALYTIC_SIZE if small else bench_error.ANALYTIC_SIZE
        return lambda: bench_error.run(dev, data, (32, 32) if small else size, 3 if small else frames,
                                       scene_names=(name,) if name else (), analytic=analytic,
                                       analytic_size=asize, log=log)

    def rebuild_512x512x255():
        vol, tfs = scenes.load_scene("phantom512", data)
        recs = bench_skip.rebuild_times(bench_skip._stack_to(vol, 255), tfs, B, dev)
        for r in recs:
            r["scene"] = "phantom512x255"
            log(f"512x512x255 rebuild B={r['block_size']:2d} aniso={r['anisotropic']!s:5s} {r['rebuild_ms']:8.3f} ms")
        return recs

    items = [(f"pyvista {main_scene}", "bench_pyvista.json", pv(main_scene)),
             (f"skip {main_scene}", "bench_skip.json", skip(main_scene)),
             ("features", "bench_features.json", lambda: bench_features.run(
                 dev, data, scene=main_scene, size=size, frames=frames, log=log)),
             (f"error {main_scene}", "bench_error.json", err(main_scene)),
             ("error analytic", "bench_error.json", err(None, analytic=True))]
    if not small:
        items += [("pyvista embryo", "bench_pyvista.json", pv("embryo")),
                  ("pyvista engine", "bench_pyvista.json", pv("engine")),
                  ("skip embryo", "bench_skip.json", skip("embryo")),
                  ("skip engine", "bench_skip.json", skip("engine")),
                  ("skip body512", "bench_skip.json", skip("body512")),
                  ("pyvista phantom512 1920x1080", "bench_pyvista.json", pv("phantom512", ((1920, 1080),),
                                                                              ("composite",))),
                  ("pyvista body512", "bench_pyvista.json", pv("body512")),
                  ("pyvista sample128", "bench_pyvista.json", pv("sample128")),
                  ("error engine", "bench_error.json", err("engine")),
                  ("rebuild 512x512x255", "bench_skip.json", rebuild_512x512x255),
                  ("scaling", "bench_scaling.json", lambda: scaling(dev, (256, 512, 1024), size, frames, log=log)),
                  # 1024³ uint16 (2 GiB) once, at one size: it shows how the cost grows with size
                  ("pyvista synthetic1024", "bench_pyvista.json", pv("synthetic1024", ((1024, 1024),),
                                                                      ("composite",)))]
    else:
        items.append(("scaling", "bench_scaling.json", lambda: scaling(dev, (16, 32), size, frames, log=log)))
    return items, images, dict(size=size, frames=frames)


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
    for name, fname, thunk in items:
        if args.only and not any(name.startswith(o) for o in args.only):
            continue
        if args.deadline is not None and time.perf_counter() - start > args.deadline:
            skipped.append(name)
            continue
        recs = _guarded(name, thunk, log, errors)
        results.setdefault(fname, []).extend(recs)
        meta = dict(env, **settings, errors=[e for e in errors], not_run=skipped)
        common.write_json(out / fname, results[fname], meta=meta)
        if fname == "bench_pyvista.json":
            _pack_images(images, out / "images.tar")
    for fname, recs in results.items():  # the final meta: every error and skipped item
        common.write_json(out / fname, recs, meta=dict(env, **settings, errors=errors, not_run=skipped))
    log(f"done in {time.perf_counter() - start:.0f} s; failed: {[e['part'] for e in errors]}; not run: {skipped}")
    log_file.close()
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
