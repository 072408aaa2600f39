"""What label maps and channels cost against the plain frame (issue #23's target: labels and two
channels at most 1.5x the single-scalar frame).

On the 512×512×140 CT phantom at 1024², the median kernel time per frame over an orbit for:
``ct-bone`` alone; ``ct-bone`` with a label map over it (labels by thresholds: bone, soft tissue,
a ball), nearest and smooth; the label map alone; two channels (``ct-bone`` and ``ct-skin`` of the
same scan), additive, composite and maximum against the plain maximum. Chebyshev skipping throughout.

    python -m bench.bench_layers --device cuda:0 --data .bench-data --out bench/results/layers
    python -m bench.bench_layers --device cpu --small
"""

from __future__ import annotations

import sys

import numpy as np
import warp as wp

import warpvol as wv

from . import common, scenes
from .timing import measure


def threshold_labels(vol: wv.Volume) -> wv.LabelMap:
    hu = vol.data.astype(np.float32)
    labels = np.zeros(vol.shape, np.uint8)
    labels[(hu >= -200) & (hu < 300)] = 2
    labels[hu >= 300] = 1
    z, y, x = np.indices(vol.shape, sparse=True)
    c = np.array(vol.shape) / 2
    s = vol.spacing
    r2 = ((z - c[0]) * s[2]) ** 2 + ((y - c[1]) * s[1]) ** 2 + ((x - c[2]) * s[0]) ** 2
    labels[r2 < (0.12 * vol.length) ** 2] = 3
    colors = {1: (0.95, 0.9, 0.75, 0.6), 2: (0.85, 0.3, 0.25, 0.06), 3: (0.2, 0.6, 1.0, 0.5)}
    return wv.LabelMap(wv.Volume(labels, spacing=vol.spacing, origin=vol.origin, direction=vol.direction), colors)


def run(device=None, data_dir=None, scene="phantom512", size=(1024, 1024), frames: int = 20, log=print) -> list[dict]:
    device = str(wp.get_device(device))
    vol, tfs = scenes.load_scene(scene, data_dir)
    step = 0.5 * float(np.min(vol.spacing))
    cams = common.orbit(vol, frames)
    labels = threshold_labels(vol)
    bone, skin = tfs["ct-bone"], tfs["ct-skin"]
    variants = (
        ("plain", lambda: wv.Renderer(vol, bone, device=device), {}),
        ("labels over CT", lambda: wv.Renderer(vol, bone, labels=labels, device=device), {}),
        ("labels over CT smooth", lambda: wv.Renderer(vol, bone, labels=labels.with_sampling("smooth"),
                                                     device=device), {}),
        ("labels alone", lambda: wv.Renderer(labels, device=device), {}),
        ("2 channels additive", lambda: wv.Renderer(wv.Channels([vol, vol], [bone, skin]), device=device), {}),
        ("plain maximum", lambda: wv.Renderer(vol, bone, device=device), dict(blending="maximum")),
        ("2 channels maximum", lambda: wv.Renderer(wv.Channels([vol, vol], [bone, skin]), device=device),
         dict(blending="maximum")),
    )
    records = []
    for label, make, extra in variants:
        r = make()
        s = r.settings.replace(width=size[0], height=size[1], step=step, skip="chebyshev", block_size=8, **extra)
        r.render(cams[0], s)  # builds the kernel and the skip maps
        m = measure(r, cams, s, read_back=False, with_breakdown=False)
        cfg = r.config(s)
        records.append(dict(scene=scene, dims=list(vol.dims), variant=label, width=size[0], height=size[1],
                            step_mm=step, config=cfg.key(), left_out=list(cfg.left_out()), **m))
        if log:
            log(f"{label:24s} {records[-1]['kernel_ms']:8.3f} ms  samples {records[-1]['mean_samples']:7.1f}")
    base = {"maximum": next(r["kernel_ms"] for r in records if r["variant"] == "plain maximum"),
            "composite": records[0]["kernel_ms"]}
    for rec in records:
        rec["relative_to_plain"] = rec["kernel_ms"] / base["maximum" if "maximum" in rec["variant"] else "composite"]
    return records


COLUMNS = ["variant", "gpu_ms", "kernel_ms", "relative_to_plain", "mean_samples"]


def main(argv=None) -> int:
    p = common.arg_parser(__doc__, "bench/results/layers")
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    kw = dict(scene="sample128", size=(24, 24), frames=args.frames or 2) if args.small else dict(
        frames=args.frames or 20)
    records = run(args.device, args.data, **kw)
    return common.finish(args.out, "bench_layers.json", records, COLUMNS, args.device, small=args.small, **kw)


if __name__ == "__main__":
    sys.exit(main())
