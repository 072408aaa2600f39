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

Run by ``python -m bench.run_gpu --only pyvista`` (its ``pyvista`` items).
"""

from __future__ import annotations

import time
from itertools import product

import numpy as np
import warp as wp

import warpvol as wv
from warpvol.metrics import metrics
from warpvol.pyvista_compare import ComparisonResult, PyVistaRenderer

from . import common, scenes
from .timing import measure

#: Blendings compared by default (the ones that mean the same in VTK and warpvol).
BLENDINGS = ("composite", "maximum")

#: warpvol settings timed against PyVista: the texture path without and with Chebyshev skipping.
WARPVOL_MODES = (dict(interpolation="texture", skip="none"), dict(interpolation="texture", skip="chebyshev"))


def gl_renderer(plotter) -> str:
    """The OpenGL renderer string of ``plotter``'s render window ("unknown" when VTK does not say)."""
    try:
        for line in plotter.ren_win.ReportCapabilities().splitlines():
            if "renderer string" in line:
                return line.split(":", 1)[1].strip()
    except Exception:  # noqa: BLE001  (best effort)
        pass
    return "unknown"


def run(b: common.Bench, scene: str, sizes=None, blendings=BLENDINGS, modes=WARPVOL_MODES) -> list[dict]:
    """Every tf / size / blending / mode of ``scene`` (``sizes``: (width, height) pairs, default
    ``b.size``); side-by-side PNGs go to ``b.images``. JSON-ready records."""
    device = str(wp.get_device(b.device))
    t0 = time.perf_counter()
    vol, tfs = scenes.load_scene(scene, b.data, size=48 if b.small else None)  # (the synthetic scene's edge)
    load_s = time.perf_counter() - t0
    step = 0.5 * float(np.min(vol.spacing))
    cams = common.orbit(vol, b.frames)
    renderer = wv.Renderer(vol, next(iter(tfs.values())), device=device)
    records = []
    for (tf_name, tf), (width, height), blending in product(tfs.items(), sizes or (b.size,), blendings):
        if renderer.tf.name != tf.name:
            renderer.set_transfer_function(tf)
        base = wv.RenderSettings(width=width, height=height, blending=blending, step=step)
        with PyVistaRenderer(vol, tf, base) as pvr:
            pv_img = pvr.render(cams[0])
            pv_ms = pvr.time(cams)
            gl = gl_renderer(pvr.plotter)
        for mode in modes:
            s = base.replace(**mode)
            m = measure(renderer, cams, s)
            w_img = wv.composite(renderer.render(cams[0], s))
            res = ComparisonResult(warpvol_image=w_img, pyvista_image=pv_img, metrics=metrics(w_img, pv_img),
                                   warpvol_ms=m.pop("frame_ms"), warpvol_kernel_ms=m.pop("kernel_ms"),
                                   pyvista_ms=common.median(pv_ms))
            rec = dict(scene=scene, dims=list(vol.dims), dtype=str(vol.dtype), tf=tf_name, width=width, height=height,
                       blending=blending, step_mm=step, frames=m.pop("frames"), device=device, opengl_renderer=gl,
                       load_s=load_s, block_size=s.block_size, **mode, warpvol_ms=res.warpvol_ms,
                       warpvol_kernel_ms=res.warpvol_kernel_ms, pyvista_ms=res.pyvista_ms,
                       speedup=res.pyvista_ms / res.warpvol_ms, speedup_kernel=res.pyvista_ms / res.warpvol_kernel_ms,
                       warpvol_ms_all=m.pop("frame_ms_all"), warpvol_kernel_ms_all=m.pop("kernel_ms_all"),
                       warpvol_gpu_ms=m.pop("gpu_ms"), warpvol_gpu_ms_all=m.pop("gpu_ms_all"), pyvista_ms_all=pv_ms,
                       **m, **res.metrics)
            if b.images is not None:
                png = b.images / f"{scene}_{tf_name}_{width}x{height}_{blending}_{mode['skip']}.png"
                rec["image"] = str(res.side_by_side(png))
            records.append(rec)
            b.say(f"{scene:13s} {tf_name:14s} {width}x{height} {blending:9s} {mode['skip']:9s} "
                  f"warpvol {res.warpvol_ms:8.2f} ms (kernel {res.warpvol_kernel_ms:8.2f})  "
                  f"pyvista {res.pyvista_ms:8.2f} ms  x{rec['speedup']:.1f}  {res.summary()}")
    return records
