#!/usr/bin/env bash
# Runs ON the GPU machine (issue #23): the scene benchmark and the scene features checked on cuda:0.
# warp-lang travels as an .xz tar of the installed package in two parts (no warp-clang: no CPU kernels
# there); part00 is sent ahead (cp to /root/parts), part01 comes in this call's .whl/big:
#   run carry=[".whl/big/warp.tar.xz.part00"] command='mkdir -p /root/parts && cp .whl/big/*part00 /root/parts/'
#   run carry=[".whl/big/warp.tar.xz.part01", ".bench-data"] command='bash bench/scene_gpu.sh'
set -u
site=/root/site
if [ ! -f $site/.installed ]; then
  mkdir -p $site
  cat /root/parts/warp.tar.xz.part00 .whl/big/warp.tar.xz.part01 | python3 -c "import sys, tarfile; \
tarfile.open(fileobj=sys.stdin.buffer, mode='r|xz').extractall(sys.argv[1], filter='fully_trusted')" $site \
    || { echo "broken warp.tar.xz: part00 missing (the machine went cold?)"; exit 3; }
  touch $site/.installed
fi
export PYTHONPATH=$site:$PWD PYTHONUNBUFFERED=1
python3 -c "import warp; print('warp', warp.__version__)"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
# Kernels against the float64 reference on the GPU: clip planes, an oriented box and two meshes, every blending.
timeout 200 python3 - <<'PY' 2>&1 | tee "$OUT/scene_cuda_check.txt"
import numpy as np, warpvol as wv
from warpvol.reference import render_reference
from bench.bench_scene import sphere
rng = np.random.default_rng(0)
data = rng.random((12, 13, 14)).astype(np.float32)
vol = wv.Volume(data, spacing=(1.0, 1.2, 0.9), origin=(1, 2, 3))
tf = wv.TransferFunction([(0, (1, 0, 0)), (1, (0, 0, 1))], [(0, 0.0), (0.3, 0.0), (1, 0.6)])
c = np.asarray(vol.center)
q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
kw = dict(width=24, height=20, clip_planes=[(tuple(c), (0.3, 1, 0.2))], crop_box=wv.CropBox(tuple(c), (5, 5, 4), axes=q),
          meshes=[sphere(2.5, c + 1, 16, 12), sphere(1.5, c - 2, 8, 6)])
for par in (False, True):
    cam = wv.Camera.orbit(vol, azimuth=30, elevation=20, parallel_projection=par)
    for b in wv.BLENDINGS:
        extra = dict(isovalue=0.5) if b == "isosurface" else {}
        for interp in ("exact",):
            got = wv.render(vol, tf, cam, device="cuda:0", interpolation=interp, blending=b, **kw, **extra)
            ref = render_reference(vol, tf, cam, blending=b, **kw, **extra)
            err = float(np.abs(got - ref).max())
            print(f"parallel={par} {b:12s} {interp:8s} max |kernel - reference| = {err:.2e}", "OK" if err < (1e-4 if interp == "exact" else 2e-2) else "FAIL")
PY
mkdir -p "$OUT/scene"
timeout ${BENCH_S:-420} python3 -m bench.bench_scene --device cuda:0 --data .bench-data --out "$OUT/scene" --frames ${FRAMES:-10}
