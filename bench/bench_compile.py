"""The viewer's compile stalls (issue #19, item 2): cold start and the first use of another blending.

    python -m bench.bench_compile --device cpu --out bench/results/compile-cpu

Each case runs in a fresh Python process with an empty Warp kernel cache (``WARP_CACHE_PATH``),
as a first-time user's machine has, on the bundled CT sample at 256²:

* ``cold_first_frame_s``: ``Session(...)`` and its first still frame (Warp's start, the march
  kernel and the skip-map kernels all compiled);
* ``stall_without_warmup_s``: then a change to ``blending="maximum"`` and the next frame, as 0.2
  did it (the kernel compiles inside that frame);
* ``stall_after_warmup_s``: the same change after the viewer's idle warm-up
  (:meth:`Session.warm_up_one` until done), and ``warmup_s`` what the warm-up took in the background;
* ``maximum_frame_s``: the next frame with that blending (what a frame costs once built);
* ``warm_start_first_frame_s``: a second process on the now-filled cache (every later start).

Host clock; one run of each (compiles dominate: seconds, not noise).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import warp as wp
wp.config.quiet = True
import warpvol as wv
from warpvol.cli import sample_path
from warpvol.viewer.session import Session
vol = wv.load(sample_path(), progress=False)
s = Session(vol, device=sys.argv[1], size=(256, 256))
s.frame("still")
out = {"first_frame_s": time.perf_counter() - t0}
if sys.argv[2] == "warm":
    t1 = time.perf_counter()
    while s.warm_up_pending():
        s.warm_up_one()
    out["warmup_s"] = time.perf_counter() - t1
if sys.argv[2] != "none":
    s.update(blending="maximum")
    t2 = time.perf_counter()
    s.frame("still")
    out["stall_s"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    s.frame("still")
    out["steady_s"] = time.perf_counter() - t3
print("RESULT " + json.dumps(out))
"""


def _child(device: str, mode: str, cache: str) -> dict:
    env = dict(os.environ, WARP_CACHE_PATH=cache)
    p = subprocess.run([sys.executable, "-c", CHILD, device, mode], env=env, capture_output=True, text=True,
                       timeout=900)
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if p.returncode or line is None:
        raise RuntimeError(f"child ({mode}) failed with {p.returncode}:\n{p.stdout}\n{p.stderr}")
    return json.loads(line[len("RESULT "):])


def run(device: str) -> dict:
    with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
        cold = _child(device, "stall", a)  # 0.2's behaviour: no warm-up
        warm = _child(device, "warm", b)  # the viewer now: idle warm-up, then the change
        again = _child(device, "none", b)  # a later start on the filled cache
    return {"device": device, "scene": "sample128", "size": 256,
            "cold_first_frame_s": cold["first_frame_s"], "stall_without_warmup_s": cold["stall_s"],
            "warmup_s": warm["warmup_s"], "stall_after_warmup_s": warm["stall_s"],
            "maximum_frame_s": warm["steady_s"],
            "warm_start_first_frame_s": again["first_frame_s"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default=None, help="folder for compile.json (default: print only)")
    args = ap.parse_args(argv)
    record = run(args.device)
    print(json.dumps(record, indent=1))
    if args.out:
        from . import common  # noqa: PLC0415

        path = common.write_json(Path(args.out) / "compile.json", [record], common.environment(args.device))
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
