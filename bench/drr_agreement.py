"""Image agreement of warpvol's DRR with DiffDRR's on the same CT, detector and pose (CPU is enough).

    python -m bench.drr_agreement --scene sample128 --size 128 --out bench/results/cpu-drr-2026-12-23

Both integrate mu = hu_to_mu(HU) (written into DiffDRR's density buffer) along the same rays
(bench_drr's pose k = 1, warpvol's camera by ``from_diffdrr``). Rows: DiffDRR's renderer and
points a ray, against warpvol on the CT as it is ("raw") and on the CT padded with one zero voxel
on every face ("padded": DiffDRR's grid_sample ramps to 0 over the half voxel beyond the outer
voxel centres, where warpvol's volume ends). Metrics: max and mean |difference| relative to
DiffDRR's max and mean, PSNR with DiffDRR's max as the peak, and the ratio of the image totals.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import warpvol as wv
from warpvol.drr import from_diffdrr

from . import common, scenes
from .bench_drr import _load, _poses


def diffdrr_image(volume, mu, renderer, geo, rot, trans, **kw):
    import torch  # noqa: PLC0415
    from diffdrr.data import read  # noqa: PLC0415
    from diffdrr.drr import DRR  # noqa: PLC0415
    from torchio import ScalarImage  # noqa: PLC0415

    t_mu = torch.from_numpy(np.ascontiguousarray(mu.transpose(2, 1, 0)))
    d = DRR(read(ScalarImage(tensor=t_mu[None], affine=volume.index_to_world), orientation="AP"),
            renderer=renderer, **geo)
    d.density = t_mu
    with torch.no_grad():
        img = d(torch.tensor([rot]), torch.tensor([trans]), parameterization="euler_angles", convention="ZXY", **kw)
    return img[0, 0].double().numpy()


def metrics(w, ref) -> dict:
    d = np.abs(w - ref)
    return dict(max_rel=float(d.max() / ref.max()), mean_rel=float(d.mean() / ref.mean()),
                psnr_db=float(10 * np.log10(ref.max() ** 2 / np.mean(d ** 2))), total_ratio=float(w.sum() / ref.sum()))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="sample128", choices=("phantom512", "sample128"))
    p.add_argument("--data", default=str(scenes.DEFAULT_DATA))
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--out", default="bench/results/drr")
    args = p.parse_args(argv)
    volume, scene = _load(args)
    mu = wv.hu_to_mu(volume.data)
    geo, poses = _poses(volume, args.size, 2)
    rot, trans = poses[1]
    cam = from_diffdrr(rot, trans, center=volume.center, **geo)
    origin = (volume.index_to_world @ np.array([-1.0, -1.0, -1.0, 1.0]))[:3]
    padded = wv.Volume(np.pad(mu, 1), spacing=volume.spacing, origin=origin, direction=volume.direction)
    ours = {"raw": wv.DRR(volume.with_data(mu), units="mu").render(cam).astype(np.float64),
            "padded": wv.DRR(padded, units="mu").render(cam).astype(np.float64)}
    records = []
    for renderer, kw in (("siddon", {}), ("trilinear", {}), ("trilinear", {"n_points": 4000})):
        ref = diffdrr_image(volume, mu, renderer, geo, rot, trans, **kw)
        for which, w in ours.items():
            settings = f"renderer={renderer}" + (f", n_points={kw['n_points']}" if kw else "")
            records.append(dict(diffdrr=settings, warpvol=which, **metrics(w, ref)))
            print(records[-1], flush=True)
    import diffdrr  # noqa: PLC0415

    meta = dict(common.environment("cpu"), scene=scene, size=args.size, pose=dict(rotation=rot, translation=trans),
                geometry=geo, warpvol_step_mm=wv.DRR(volume, units="hu").step, diffdrr_version=diffdrr.__version__)
    print(f"wrote {common.write_json(Path(args.out) / f'agreement-{scene}.json', records, meta)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
