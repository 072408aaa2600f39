"""Empty-space skipping: frame time per skip mode and block size, and skip-map rebuild time.

For each scene / transfer function of :mod:`bench.scenes`, each block size B and each skip mode
(``none``, ``block``, ``chebyshev``, ``anisotropic``) one record holds the median kernel time per
frame over an orbit (``render_device`` between device synchronisations, texture interpolation,
composite), the mean samples / lattice steps / map lookups per ray (a stats-enabled frame of the
first camera), the speed-up over ``none`` and the largest pixel difference from ``none`` (skipping
keeps the lattice, so it should be 0 up to float rounding).

Rebuild records time :meth:`warpvol.skipmaps.SkipMaps.update` (occupancy + Chebyshev map, and with
the 8 anisotropic maps) after a transfer-function change, median of ``repeats`` alternations
between the scene's transfer functions, on the scenes and on a 512×512×255 volume made by stacking
the 512 px phantom (the size the issue's 2 ms target is stated for).

    python -m bench.bench_skip --device cuda:0 --data .bench-data --out bench/results/skip
    python -m bench.bench_skip --device cpu --small
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

try:
    from . import common, scenes
except ImportError:  # run as a script: python bench/bench_skip.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import common  # type: ignore[no-redef]
    import scenes  # type: ignore[no-redef]

import warp as wp

import warpvol as wv
from warpvol.compare import time_warpvol
from warpvol.skipmaps import SkipMaps

SKIP_MODES = ("none", "block", "chebyshev", "anisotropic")
BLOCK_SIZES = (2, 4, 8, 16)
SCENE_NAMES = ("phantom512", "body512", "embryo", "engine")


def _stack_to(vol: wv.Volume, nz: int) -> wv.Volume:
    """``vol`` repeated along z (mirrored, so there is no seam) to ``nz`` slices."""
    reps = [vol.data, vol.data[::-1]]
    data = np.concatenate([reps[i % 2] for i in range(-(-nz // vol.dims[2]))], axis=0)[:nz]
    return wv.Volume(np.ascontiguousarray(data), spacing=vol.spacing, modality=vol.modality)


def rebuild_times(vol: wv.Volume, tfs: dict, block_sizes, device, repeats: int = 20) -> list[dict]:
    """Median ms of ``SkipMaps.update`` after a transfer-function change, per B, plain and anisotropic."""
    out = []
    names = list(tfs)
    values = wp.array(vol.data.astype(np.float32), dtype=wp.float32, device=device)
    for B in block_sizes:
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        maps = SkipMaps(values, B, device=device)
        wp.synchronize_device(device)
        minmax_ms = (time.perf_counter() - t0) * 1e3
        for aniso in (False, True):
            maps.update(tfs[names[0]], anisotropic=aniso)  # warm-up: kernel load
            ts = []
            for k in range(repeats):
                tf = tfs[names[(k + 1) % len(names)]]
                wp.synchronize_device(device)
                t0 = time.perf_counter()
                maps.update(tf, anisotropic=aniso)
                wp.synchronize_device(device)
                ts.append((time.perf_counter() - t0) * 1e3)
            occ = maps.occupied.numpy()
            out.append(dict(kind="rebuild", dims=list(vol.dims), block_size=B, blocks=list(maps.shape),
                            anisotropic=aniso, rebuild_ms=statistics.median(ts), rebuild_ms_all=ts,
                            minmax_ms=minmax_ms, occupied_fraction=float(occ.mean())))
    return out


def run(device=None, data_dir=None, size=(1024, 1024), frames: int = 20, *, scene_names=SCENE_NAMES,
        block_sizes=BLOCK_SIZES, modes=SKIP_MODES, rebuild_dims=(512, 512, 255), repeats: int = 20,
        log=print) -> list[dict]:
    """All frame-time and rebuild records (see the module docstring)."""
    device = str(wp.get_device(device))
    width, height = size
    records = []
    for name in scene_names:
        vol, tfs = scenes.load_scene(name, data_dir)
        step = 0.5 * float(np.min(vol.spacing))
        cams = common.orbit(vol, frames)
        none = {}  # tf name -> (image, kernel ms) without skipping: B does not enter such a render
        for B in block_sizes:
            r = wv.Renderer(vol, next(iter(tfs.values())), device=device, block_size=B)
            for tf_name, tf in tfs.items():
                r.set_transfer_function(tf)
                for mode in modes:
                    if mode == "none" and tf_name in none:
                        continue
                    kw = dict(width=width, height=height, step=step, skip=mode)
                    img = r.render(cams[0], **kw)
                    gpu = []
                    _, kernel = time_warpvol(r, cams, read_back=False, gpu_ms=gpu, **kw)
                    r.render(cams[0], stats=True, **kw)
                    st = r.stats
                    rec = dict(kind="frame", scene=name, dims=list(vol.dims), tf=tf_name, width=width,
                               height=height, step_mm=step, block_size=B, skip=mode, frames=len(cams),
                               kernel_ms=common.median(kernel), kernel_ms_all=kernel,
                               gpu_ms=common.median(gpu), gpu_ms_all=gpu, mean_samples=st.mean_samples, mean_steps=st.mean_steps,
                               mean_lookups=st.mean_lookups, rebuild_ms=r.last_tf_update_ms)
                    if mode == "none":
                        none[tf_name] = (img, rec["kernel_ms"])
                    if tf_name in none:
                        rec["speedup_vs_none"] = none[tf_name][1] / rec["kernel_ms"]
                        rec["max_abs_vs_none"] = float(np.abs(img - none[tf_name][0]).max())
                    records.append(rec)
                    if log:
                        log(f"{name:11s} {tf_name:13s} B={B:2d} {mode:11s} {rec['kernel_ms']:8.3f} ms  "
                            f"x{rec.get('speedup_vs_none', float('nan')):5.2f}  samples {rec['mean_samples']:7.1f}  "
                            f"steps {rec['mean_steps']:7.1f}  |d| {rec.get('max_abs_vs_none', float('nan')):.1e}")
            del r
        for rec in rebuild_times(vol, tfs, block_sizes, device, repeats):
            rec.update(scene=name)
            records.append(rec)
            if log:
                log(f"{name:11s} rebuild B={rec['block_size']:2d} aniso={rec['anisotropic']!s:5s} "
                    f"{rec['rebuild_ms']:8.3f} ms (min/max once {rec['minmax_ms']:.2f} ms)")
    if rebuild_dims is not None and "phantom512" in scene_names:
        vol, tfs = scenes.load_scene("phantom512", data_dir)
        big = _stack_to(vol, rebuild_dims[2])
        for rec in rebuild_times(big, tfs, block_sizes, device, repeats):
            rec.update(scene="phantom512x255")
            records.append(rec)
            if log:
                log(f"{'512x512x255':11s} rebuild B={rec['block_size']:2d} aniso={rec['anisotropic']!s:5s} "
                    f"{rec['rebuild_ms']:8.3f} ms")
    return records


COLUMNS = ["scene", "tf", "block_size", "skip", "kernel_ms", "speedup_vs_none", "mean_samples", "mean_steps",
           "max_abs_vs_none"]
REBUILD_COLUMNS = ["scene", "dims", "block_size", "anisotropic", "rebuild_ms", "minmax_ms", "occupied_fraction"]


def main(argv=None) -> int:
    p = common.arg_parser(__doc__, "bench/results/skip", scenes.SCENES)
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    if args.small:
        kw = dict(size=(32, 32), frames=args.frames or 2, scene_names=args.scenes or ("sample128",),
                  block_sizes=(4, 8), rebuild_dims=None, repeats=3)
    else:
        kw = dict(frames=args.frames or 20, scene_names=args.scenes or SCENE_NAMES)
    records = run(args.device, args.data, **kw)
    path = common.write_json(Path(args.out) / "bench_skip.json", records,
                             meta=dict(common.environment(args.device), small=args.small, **{
                                 k: v for k, v in kw.items() if k in ("size", "frames")}))
    print(common.table([r for r in records if r["kind"] == "frame"], COLUMNS))
    print(common.table([r for r in records if r["kind"] == "rebuild"], REBUILD_COLUMNS))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
