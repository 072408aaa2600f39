"""warpvol against PyVista (VTK's GPU ray caster), side by side: frame time and image agreement.

For every scene of :mod:`bench.scenes`, transfer function, image size and blending, both renderers
draw the same scene (same transfer-function control points, sample step, camera; PyVista set up by
:class:`warpvol.PyVistaRenderer`, see ``docs/pyvista.md``) over an orbit of
``frames`` cameras (:func:`bench.common.orbit`, one warm-up frame first). One record per
(scene, tf, size, blending, warpvol skip mode) holds the median ms per frame of

* ``warpvol_ms``: ``Renderer.render`` (kernel + copy to host), float32 frames,
* ``warpvol_kernel_ms``: ``render_device`` between ``wp.synchronize_device`` calls,
* ``warpvol_gpu_ms``: CUDA events around the kernels ``render_device`` launches (Warp's activity
  timing), and the host / launch / copy breakdown of :func:`bench.timing.measure` (``host_ms``,
  ``launch_ms``, ``copy_ms``),
* ``pyvista_ms``: PyVista render + screenshot (8-bit read-back),

the speedups ``pyvista_ms / warpvol_ms`` and ``pyvista_ms / warpvol_kernel_ms``, and PSNR / SSIM /
mean / max |Δ| of the first orbit camera's images (RGB on black, 0–1), plus the OpenGL renderer VTK
ran on (check it is the GPU, not llvmpipe). Side-by-side PNGs [warpvol | PyVista | |Δ|×4] go to
``out_dir``.

    python -m bench.bench_pyvista --device cuda:0 --data .bench-data --out bench/results/pyvista
    python -m bench.bench_pyvista --device cpu --small          # smoke test, tiny sizes
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

import warpvol as wv
from warpvol.metrics import metrics
from warpvol.pyvista_compare import ComparisonResult, PyVistaRenderer

from . import common, scenes
from .timing import measure

#: Image sizes and timing frames of the --small smoke test.
SMALL_SIZES = ((48, 48),)
SMALL_FRAMES = 3
SMALL_SYNTHETIC = 48

#: Blendings compared by default (the ones that mean the same in VTK and warpvol).
BLENDINGS = ("composite", "maximum")

#: warpvol settings timed against PyVista: the texture path without and with Chebyshev skipping.
WARPVOL_MODES = (dict(interpolation="texture", skip="none"), dict(interpolation="texture", skip="chebyshev"))


def _gl_renderer(plotter) -> str:
    try:
        for line in plotter.ren_win.ReportCapabilities().splitlines():
            if "renderer string" in line:
                return line.split(":", 1)[1].strip()
    except Exception:  # noqa: BLE001  (best effort)
        pass
    return "unknown"


def run(device=None, data_dir=None, sizes=((512, 512), (1024, 1024)), frames: int = 20, *, out_dir=None,
        scene_names=scenes.SCENES, blendings=BLENDINGS, modes=WARPVOL_MODES, synthetic_size=None,
        log=print) -> list[dict]:
    """Benchmark every scene / tf / size / blending / mode; returns JSON-ready records.

    Args:
        device: Warp device for warpvol (``"cuda:0"``, ``"cpu"``).
        data_dir: Folder with the scene files (:func:`bench.scenes.load_scene`).
        sizes: (width, height) pairs in pixels.
        frames: Orbit cameras per measurement (medians over these; ≥ 20 for real runs).
        out_dir: Where side-by-side PNGs go; none written when omitted.
        scene_names, blendings, modes: What to run (``modes``: warpvol ``interpolation``/``skip``).
        synthetic_size: Edge of the synthetic volume (default 1024).
        log: Called with one line per record (``None`` for silence).
    """
    device = str(wp.get_device(device))
    out_dir = None if out_dir is None else Path(out_dir)
    records = []
    for name in scene_names:
        t0 = time.perf_counter()
        vol, tfs = scenes.load_scene(name, data_dir, size=synthetic_size)
        load_s = time.perf_counter() - t0
        step = 0.5 * float(np.min(vol.spacing))
        cams = common.orbit(vol, frames)
        renderer = wv.Renderer(vol, next(iter(tfs.values())), device=device)
        for tf_name, tf in tfs.items():
            renderer.set_transfer_function(tf)
            for width, height in sizes:
                for blending in blendings:
                    base = wv.RenderSettings(width=width, height=height, blending=blending, step=step)
                    with PyVistaRenderer(vol, tf, base) as pvr:
                        pv_img = pvr.render(cams[0])
                        pv_ms = pvr.time(cams)
                        gl = _gl_renderer(pvr.plotter)
                    for mode in modes:
                        s = base.replace(**mode)
                        m = measure(renderer, cams, s)
                        w_img = common.rgb(renderer.render(cams[0], s))
                        res = ComparisonResult(warpvol_image=w_img, pyvista_image=pv_img,
                                               metrics=metrics(w_img, pv_img), warpvol_ms=m["frame_ms"],
                                               warpvol_kernel_ms=m["kernel_ms"], pyvista_ms=common.median(pv_ms))
                        timing = {k: v for k, v in m.items() if k not in ("frames", "frame_ms", "kernel_ms",
                                                                           "gpu_ms", "frame_ms_all",
                                                                           "kernel_ms_all", "gpu_ms_all")}
                        rec = dict(scene=name, dims=list(vol.dims), dtype=str(vol.dtype), tf=tf_name, width=width,
                                   height=height, blending=blending, step_mm=step, frames=len(cams), device=device,
                                   opengl_renderer=gl, load_s=load_s, block_size=s.block_size, **mode,
                                   warpvol_ms=res.warpvol_ms, warpvol_kernel_ms=res.warpvol_kernel_ms,
                                   pyvista_ms=res.pyvista_ms,
                                   speedup=res.pyvista_ms / res.warpvol_ms,
                                   speedup_kernel=res.pyvista_ms / res.warpvol_kernel_ms,
                                   warpvol_ms_all=m["frame_ms_all"], warpvol_kernel_ms_all=m["kernel_ms_all"],
                                   warpvol_gpu_ms=m["gpu_ms"], warpvol_gpu_ms_all=m["gpu_ms_all"],
                                   pyvista_ms_all=pv_ms, **timing, **res.metrics)
                        if out_dir is not None:
                            png = out_dir / f"{name}_{tf_name}_{width}x{height}_{blending}_{mode['skip']}.png"
                            rec["image"] = str(res.side_by_side(png))
                        records.append(rec)
                        if log:
                            log(f"{name:13s} {tf_name:14s} {width}x{height} {blending:9s} {mode['skip']:9s} "
                                f"warpvol {res.warpvol_ms:8.2f} ms (kernel {res.warpvol_kernel_ms:8.2f})  "
                                f"pyvista {res.pyvista_ms:8.2f} ms  x{rec['speedup']:.1f}  {res.summary()}")
        del renderer  # frees the device copy of the volume before the next scene
    return records


COLUMNS = ["scene", "tf", "width", "blending", "skip", "warpvol_ms", "warpvol_kernel_ms", "pyvista_ms", "speedup",
           "psnr", "ssim", "mean_abs", "max_abs"]


def main(argv=None) -> int:
    p = common.arg_parser(__doc__, "bench/results/pyvista", scenes.SCENES)
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    if args.small:
        sizes, frames, synth = SMALL_SIZES, args.frames or SMALL_FRAMES, SMALL_SYNTHETIC
    else:
        sizes, frames, synth = ((512, 512), (1024, 1024)), args.frames or 20, None
    out = Path(args.out)
    records = run(args.device, args.data, sizes, frames, out_dir=out / "images", scene_names=args.scenes or scenes.SCENES,
                  synthetic_size=synth)
    return common.finish(out, "bench_pyvista.json", records, COLUMNS, args.device, small=args.small, frames=frames)


if __name__ == "__main__":
    sys.exit(main())
