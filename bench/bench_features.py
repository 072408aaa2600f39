"""What each feature costs, and what leaving it out saves: one scene, one size, many configurations.

On the 512×512×140 CT phantom (``ct-skin`` and ``ct-bone``) at 1024², the median kernel time per frame
over an orbit for: unshaded and shaded composite, composite with gradient opacity, isosurface
(unshaded and shaded), MIP, texture and exact interpolation, jitter, per-ray statistics and no early
ray termination, each without skipping and with Chebyshev skipping. Each record names the kernel's
configuration and what the specialised kernel left out (:meth:`warpvol.RenderConfig.left_out`), and
the time of the first frame of a new configuration (kernel build or load, skip maps).

Run by ``python -m bench.run_gpu --only features``.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

import warpvol as wv

from . import common, scenes
from .timing import measure, ray_stats, time_warpvol

#: Bone surface of the phantom, HU.
ISOVALUE = 300.0

#: (label, tf name, render keyword arguments). Every variant runs with skip none and chebyshev.
VARIANTS = (
    ("composite", "ct-skin", {}),
    ("composite shaded", "ct-skin", dict(shade=True)),
    ("composite gradient opacity", "ct-skin", dict(gradient_opacity=(20.0, 200.0))),
    ("composite exact", "ct-skin", dict(interpolation="exact")),
    ("composite jitter", "ct-skin", dict(jitter=True)),
    ("composite stats", "ct-skin", dict(stats=True)),
    ("composite no ERT", "ct-skin", dict(early_termination=None)),
    ("composite bone", "ct-bone", {}),
    ("composite bone shaded", "ct-bone", dict(shade=True)),
    ("isosurface", "ct-bone", dict(blending="isosurface", isovalue=ISOVALUE, shade=False)),
    ("isosurface shaded", "ct-bone", dict(blending="isosurface", isovalue=ISOVALUE, shade=True)),
    ("maximum (MIP)", "ct-bone", dict(blending="maximum")),
    ("maximum exact", "ct-bone", dict(blending="maximum", interpolation="exact")),
)


def run(b: common.Bench, scene: str = "phantom512", variants=VARIANTS, skips=("none", "chebyshev")) -> list[dict]:
    """One record per variant and skip mode (see the module docstring)."""
    device, size = str(wp.get_device(b.device)), b.size
    vol, tfs = scenes.load_scene(scene, b.data)
    step = 0.5 * float(np.min(vol.spacing))
    cams = common.orbit(vol, b.frames)
    r = wv.Renderer(vol, tfs["ct-skin"], device=device, block_size=8)
    records = []
    for label, tf_name, extra in variants:
        if r.tf.name != tfs[tf_name].name:
            r.set_transfer_function(tfs[tf_name])
        for skip in skips:
            s = r.settings.replace(width=size[0], height=size[1], step=step, skip=skip, **extra)
            cfg = s.config()
            wp.synchronize_device(device)
            t0 = time.perf_counter()
            r.render(cams[0], s)
            first_ms = (time.perf_counter() - t0) * 1e3
            # The stats variant measures what counting costs, so it is timed with stats on;
            # measure() times every other variant without them.
            if extra.get("stats"):
                gpu = []
                _, kernel = time_warpvol(r, cams, read_back=False, gpu_ms=gpu, settings=s)
                m = dict(kernel_ms=common.median(kernel), kernel_ms_all=kernel, gpu_ms=common.median(gpu),
                         gpu_ms_all=gpu or None, **ray_stats(r, cams[0], s))
            else:
                m = measure(r, cams, s, read_back=False, with_breakdown=False)
            rec = dict(scene=scene, dims=list(vol.dims), variant=label, tf=tf_name, skip=skip, width=size[0],
                       height=size[1], step_mm=step, block_size=s.block_size, first_frame_ms=first_ms,
                       config=cfg.key(), left_out=list(cfg.left_out()), **m,
                       **{k: v for k, v in extra.items() if isinstance(v, (bool, int, float, str))})
            records.append(rec)
            b.say(f"{label:28s} {skip:9s} {rec['kernel_ms']:8.3f} ms  first {first_ms:8.1f} ms  "
                  f"samples {rec['mean_samples']:7.1f}  left out: {', '.join(rec['left_out'])}")
    base = {rec["skip"]: rec["kernel_ms"] for rec in records if rec["variant"] == "composite"}
    for rec in records:
        rec["relative_to_composite"] = rec["kernel_ms"] / base[rec["skip"]]
    return records
