"""Every GPU measurement in one script, in parts that each fit one device call.

    python -m bench.run_gpu --part skip     --out $OUT   # bench_skip + bench_features
    python -m bench.run_gpu --part pyvista  --out $OUT   # bench_pyvista (+ 1920x1080) + size scaling
    python -m bench.run_gpu --part error    --out $OUT   # bench_error
    python -m bench.run_gpu --part all --small --device cpu --out /tmp/x   # smoke test

Each part writes one JSON per benchmark straight under ``--out`` (the device returns at most 8
files), with the environment (GPU name, driver, Warp / VTK / PyVista versions) in its ``meta``.
A scene that fails is logged with its error and the rest go on, so one bad scene does not cost the
run. Side-by-side PNGs are packed into ``images.tar``.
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--part", choices=("skip", "pyvista", "error", "all"), required=True)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--data", default=str(scenes.DEFAULT_DATA))
    p.add_argument("--out", required=True)
    p.add_argument("--small", action="store_true", help="tiny sizes, for a CPU smoke test")
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log_file = (out / f"log_{args.part}.txt").open("a")

    def log(msg):
        print(msg, flush=True)
        log_file.write(msg + "\n")
        log_file.flush()

    env = environment(args.device)
    log(f"environment: {env}")
    parts = ("skip", "pyvista", "error") if args.part == "all" else (args.part,)
    small = args.small
    frames = 2 if small else 20
    size = (32, 32) if small else (1024, 1024)
    for part in parts:
        errors: list[dict] = []
        if part == "skip":
            names = ("sample128",) if small else bench_skip.SCENE_NAMES
            recs = []
            for name in names:
                recs += _guarded(f"skip {name}", lambda name=name: bench_skip.run(
                    args.device, args.data, size, frames, scene_names=(name,),
                    block_sizes=(4, 8) if small else bench_skip.BLOCK_SIZES,
                    rebuild_dims=None if small else (512, 512, 255), repeats=3 if small else 20, log=log),
                    log, errors)
                # after every scene, so a run cut short by the device's time limit still returns them
                common.write_json(out / "bench_skip.json", recs,
                                  meta=dict(env, size=size, frames=frames, errors=errors))
            errors = []
            recs = _guarded("features", lambda: bench_features.run(
                args.device, args.data, scene="sample128" if small else "phantom512", size=size, frames=frames,
                log=log), log, errors)
            common.write_json(out / "bench_features.json", recs,
                              meta=dict(env, size=size, frames=frames, errors=errors))
        elif part == "pyvista":
            names = ("sample128",) if small else scenes.SCENES
            sizes = ((32, 32),) if small else ((512, 512), (1024, 1024))
            images = Path(tempfile.mkdtemp(prefix="warpvol-images-"))  # outside --out: only the tar travels
            recs = []
            meta = dict(env, sizes=sizes, frames=frames, errors=errors)
            if not small:
                recs += _guarded("pyvista phantom512 1920x1080", lambda: bench_pyvista.run(
                    args.device, args.data, ((1920, 1080),), frames, out_dir=images, scene_names=("phantom512",),
                    blendings=("composite",), log=log), log, errors)
            for name in names:
                # 1024³ uint16 (2 GiB) once, at one size: it is there to show how cost grows with size
                big = name == "synthetic1024" and not small
                recs += _guarded(f"pyvista {name}", lambda name=name, big=big: bench_pyvista.run(
                    args.device, args.data, ((1024, 1024),) if big else sizes, frames, out_dir=images,
                    scene_names=(name,), blendings=("composite",) if big else bench_pyvista.BLENDINGS,
                    synthetic_size=48 if small else None, log=log), log, errors)
                common.write_json(out / "bench_pyvista.json", recs, meta=meta)
                _pack_images(images, out / "images.tar")
            scale = _guarded("scaling", lambda: scaling(args.device, (16, 32) if small else (256, 512, 1024),
                                                        size, frames, log=log), log, errors)
            common.write_json(out / "bench_pyvista.json", recs, meta=meta)
            common.write_json(out / "bench_scaling.json", scale, meta=dict(env, size=size, frames=frames))
        elif part == "error":
            try:
                from . import bench_error
            except ImportError:
                import bench_error  # type: ignore[no-redef]
            argv_e = ["--device", args.device, "--data", args.data, "--out", str(out)] + (["--small"] if small else [])
            _guarded("error", lambda: bench_error.main(argv_e), log, errors)
        if errors:
            log(f"{len(errors)} failures in part {part}")
    log_file.close()
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
