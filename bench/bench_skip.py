"""Empty-space skipping: frame time per skip mode and block size, and skip-map rebuild time.

For each scene / transfer function of :mod:`bench.scenes`, each block size B and each skip mode
(``none``, ``block``, ``chebyshev``, ``anisotropic``, ``euclidean``) one record holds the timings
of :func:`bench.timing.measure` over an orbit (``gpu_ms`` from CUDA events, ``kernel_ms`` and
``frame_ms`` on the host clock; texture interpolation, composite), the mean samples / lattice
steps / map lookups per ray (a separate stats frame of the first camera), the speed-up over
``none`` and the largest pixel difference from ``none`` (skipping keeps the lattice, so it must be
exactly 0: ``lossless``).

Rebuild records time :meth:`warpvol.skipmaps.SkipMaps.update` after a transfer-function change,
for the maps each skip mode needs, median of ``repeats`` alternations between the scene's transfer
functions, on the scenes and on a 512×512×255 volume made by stacking the 512 px phantom (the size
the issue's 2 ms target is stated for).

Run by ``python -m bench.run_gpu --only skip rebuild`` (its ``skip`` and ``rebuild`` items).
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import warp as wp

import warpvol as wv
from warpvol.march.registry import SKIP_MODES as REGISTRY
from warpvol.skipmaps import SkipMaps

from . import common, scenes
from .timing import measure

SKIP_MODES = tuple(REGISTRY)  # every registered skip mode
#: Modes that have maps to rebuild after a transfer-function change.
REBUILT = tuple(name for name, m in REGISTRY.items() if m.needs)


def _stack_to(vol: wv.Volume, nz: int) -> wv.Volume:
    """``vol`` repeated along z (mirrored, so there is no seam) to ``nz`` slices."""
    reps = [vol.data, vol.data[::-1]]
    data = np.concatenate([reps[i % 2] for i in range(-(-nz // vol.dims[2]))], axis=0)[:nz]
    return wv.Volume(np.ascontiguousarray(data), spacing=vol.spacing, modality=vol.modality)


def rebuild_times(vol: wv.Volume, tfs: dict, block_sizes, device, repeats: int = 20,
                  modes=REBUILT) -> list[dict]:
    """Median ms of ``SkipMaps.update`` after a transfer-function change, per B and skip mode."""
    out = []
    names = list(tfs)
    values = wp.array(vol.data.astype(np.float32), dtype=wp.float32, device=device)
    for B in block_sizes:
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        maps = SkipMaps(values, B, device=device)
        wp.synchronize_device(device)
        minmax_ms = (time.perf_counter() - t0) * 1e3
        for mode in modes:
            needs = REGISTRY[mode].needs
            maps.update(tfs[names[0]], needs=needs)  # warm-up: kernel load
            ts = []
            for k in range(repeats):
                tf = tfs[names[(k + 1) % len(names)]]
                wp.synchronize_device(device)
                t0 = time.perf_counter()
                maps.update(tf, needs=needs)
                wp.synchronize_device(device)
                ts.append((time.perf_counter() - t0) * 1e3)
            occ = maps.occupied.numpy()
            out.append(dict(kind="rebuild", dims=list(vol.dims), block_size=B, blocks=list(maps.shape), skip=mode,
                            needs=sorted(needs), rebuild_ms=statistics.median(ts), rebuild_ms_all=ts,
                            minmax_ms=minmax_ms, occupied_fraction=float(occ.mean())))
    return out


def _frame_record(r, cams, s, name, vol, tf_name, none) -> dict:
    img = r.render(cams[0], s)
    rec = dict(kind="frame", scene=name, dims=list(vol.dims), tf=tf_name, width=s.width, height=s.height,
               step_mm=s.step, block_size=s.block_size, skip=s.skip, rebuild_ms=r.last_tf_update_ms,
               **measure(r, cams, s, with_breakdown=False))
    if s.skip == "none":
        none[tf_name] = (img, rec)
    if tf_name in none:
        base_img, base = none[tf_name]
        rec["speedup_vs_none"] = base["kernel_ms"] / rec["kernel_ms"]
        if base["gpu_ms"] and rec["gpu_ms"]:
            rec["gpu_speedup_vs_none"] = base["gpu_ms"] / rec["gpu_ms"]
        rec["max_abs_vs_none"] = float(np.abs(img - base_img).max())
        rec["lossless"] = rec["max_abs_vs_none"] == 0.0
    return rec


def run(b: common.Bench, scene: str, modes=SKIP_MODES, repeats: int = 20, scene_rebuilds: bool = True) -> list[dict]:
    """Frame records of every tf / B / mode on ``scene``, then its rebuild records (see the module
    docstring); ``scene_rebuilds`` False leaves the rebuild times out."""
    device, (width, height) = str(wp.get_device(b.device)), b.size
    records = []
    vol, tfs = scenes.load_scene(scene, b.data)
    cams = common.orbit(vol, b.frames)
    none = {}  # tf name -> (image, record) without skipping: B does not enter such a render
    for B in b.block_sizes:
        r = wv.Renderer(vol, next(iter(tfs.values())), device=device, block_size=B)
        base = r.settings.replace(width=width, height=height, step=r.default_step())
        for tf_name, tf in tfs.items():
            r.set_transfer_function(tf)
            for mode in modes:
                if mode == "none" and tf_name in none:
                    continue
                rec = _frame_record(r, cams, base.replace(skip=mode), scene, vol, tf_name, none)
                records.append(rec)
                b.say(f"{scene:11s} {tf_name:13s} B={B:2d} {mode:11s} gpu {rec['gpu_ms'] or float('nan'):8.3f} "
                      f"host {rec['kernel_ms']:8.3f} ms  x{rec.get('speedup_vs_none', float('nan')):5.2f}  "
                      f"samples {rec['mean_samples']:7.1f}  steps {rec['mean_steps']:7.1f}  "
                      f"lookups {rec['mean_lookups']:6.1f}  |d| {rec.get('max_abs_vs_none', float('nan')):.1e}")
        del r
    for rec in rebuild_times(vol, tfs, b.block_sizes, device, repeats) if scene_rebuilds else ():
        records.append(dict(rec, scene=scene))
        b.say(f"{scene:11s} rebuild B={rec['block_size']:2d} {rec['skip']:11s} {rec['rebuild_ms']:8.3f} ms "
              f"(min/max once {rec['minmax_ms']:.2f} ms)")
    return records


def rebuild_stacked(b: common.Bench, scene: str = "phantom512", nz: int = 255, repeats: int = 20) -> list[dict]:
    """Rebuild times on ``scene`` stacked to ``nz`` slices (the phantom at 255: the issue's target size)."""
    vol, tfs = scenes.load_scene(scene, b.data)
    recs = rebuild_times(_stack_to(vol, nz), tfs, b.block_sizes, str(wp.get_device(b.device)), repeats)
    for rec in recs:
        rec.update(scene=f"{scene}x{nz}", stacked=True)
        b.say(f"{'x'.join(map(str, rec['dims']))} rebuild B={rec['block_size']:2d} {rec['skip']:11s} "
              f"{rec['rebuild_ms']:8.3f} ms")
    return recs
