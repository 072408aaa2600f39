"""Viewer latency: a scripted drag and a transfer-function edit through the viewer's own handlers.

Mouse events go into trame-rca's ``RcaViewAdapter.on_interaction`` exactly as the page sends them;
the viewer's scheduler renders and encodes, and the time from each event to the encoded frame
reaching the push callback is recorded (the drag is paced: the next event leaves when the frame
for the last one has been pushed, so each number is one event's latency, not a queue). Also: the
full-quality still frame once the mouse rests, and a transfer-function edit (an opacity point
moved, LUT + skip maps rebuilt) to the next frame. Transport to a browser is not included; the
page's readout shows it.

    python -m bench.bench_viewer --device cuda:0 --scene phantom512 --size 1024 --out bench/results/viewer
    python -m bench.bench_viewer --device cpu --scene sample128 --size 256
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path

try:
    from . import common, scenes
except ImportError:  # run as a script: python bench/bench_viewer.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import common  # type: ignore[no-redef]
    import scenes  # type: ignore[no-redef]

import warp as wp
from trame_rca.utils import RcaViewAdapter

from warpvol.viewer.scheduler import FrameScheduler
from warpvol.viewer.session import Session
from warpvol.viewer.state import nodes_to_tf, tf_to_nodes
from warpvol.metrics import median as _median  # the one median (it drops None, as this did by hand)


async def _measure(session: Session, events: int, stills: int, edits: int) -> dict:
    pushed = asyncio.Event()
    scheduler = FrameScheduler(session, settle_s=0.05)
    adapter = RcaViewAdapter(session, "bench", scheduler=scheduler)
    adapter.push = lambda content, meta: pushed.set()  # replaces the websocket
    scheduler.set_push_callback(adapter.push)
    w, h = session.size

    async def one(send):
        pushed.clear()
        t0 = time.perf_counter()
        send()
        await pushed.wait()
        return (time.perf_counter() - t0) * 1e3, dict(session.timings)

    out = {"drag_ms": [], "drag_render_ms": [], "drag_encode_ms": [], "still_ms": [], "still_render_ms": [],
           "still_encode_ms": [], "tf_edit_ms": [], "tf_update_ms": []}
    adapter.on_interaction("bench", {"type": "LeftButtonPress", "x": w / 2, "y": h / 2})
    await asyncio.sleep(0.3)  # the press renders a frame too; not counted
    for i in range(events):
        x = w / 2 + 3 * (i + 1)
        ms, t = await one(lambda: adapter.on_interaction("bench", {"type": "MouseMove", "x": x, "y": h / 2 + i % 5}))
        if t.get("interactive"):
            out["drag_ms"].append(ms)
            out["drag_render_ms"].append(t["render_ms"])
            out["drag_encode_ms"].append(t["encode_ms"])
    adapter.on_interaction("bench", {"type": "LeftButtonRelease", "x": w / 2, "y": h / 2})
    for _ in range(stills):
        session.last_change = 0.0  # at rest: the scheduler draws the full-quality frame
        session.invalidate()  # (it skips a still of a view already on screen)
        ms, t = await one(scheduler.schedule_render)
        out["still_ms"].append(ms)
        out["still_render_ms"].append(t["render_ms"])
        out["still_encode_ms"].append(t["encode_ms"])
    color, opacity = tf_to_nodes(session.tf)
    lo, hi = session.tf.domain
    for i in range(edits):
        moved = [list(p) for p in opacity]
        k = len(moved) // 2
        moved[k][1] = min(1.0, max(0.0, moved[k][1] + (0.05 if i % 2 else -0.05)))

        def edit():
            session.set_tf(nodes_to_tf(color, moved, opacity_unit_distance=session.tf.opacity_unit_distance))
            scheduler.schedule_render()

        ms, t = await one(edit)
        out["tf_edit_ms"].append(ms)
        out["tf_update_ms"].append(t.get("tf_ms"))
        session.last_change = 0.0  # wait out the still frame after the edit: each edit starts at rest
        await one(scheduler.schedule_render)
    await scheduler.close()
    return out


def run(device, data, scene: str = "sample128", size: int = 1024, events: int = 60, stills: int = 10,
        edits: int = 10, interactive_scale: float = 0.5) -> dict:
    """One viewer record (medians in ms) for ``scene`` at ``size``² on ``device``, in this process."""
    volume, tfs = scenes.load_scene(scene, data)
    tf = next(iter(tfs.values()))
    session = Session(volume, tf, device=device, size=(size, size))
    session.settings = session.settings.replace(interactive_scale=interactive_scale)
    for quality in ("interactive", "still"):  # builds the kernels and skip maps outside the timing
        session.frame(quality)
    while session.warm_up_pending():  # the viewer builds its other kernels when idle: not during the timing
        session.warm_up_one()
    raw = asyncio.run(_measure(session, events, stills, edits))
    return {"scene": scene, "size": size, "tf": tf.name, "interactive_size": session.frame_settings("interactive").width,
            **{f"median_{k}": _median([v for v in vals if v is not None]) for k, vals in raw.items()},
            "frames": {k: len(v) for k, v in raw.items()}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default=None)
    p.add_argument("--scene", default="sample128", choices=scenes.SCENES)
    p.add_argument("--data", default=str(scenes.DEFAULT_DATA))
    p.add_argument("--size", type=int, default=1024, help="frame edge in pixels (default 1024)")
    p.add_argument("--events", type=int, default=60)
    p.add_argument("--stills", type=int, default=10)
    p.add_argument("--edits", type=int, default=10)
    p.add_argument("--interactive-scale", type=float, default=0.5,
                   help="frame size while dragging, as a fraction of --size (the viewer's default 0.5)")
    p.add_argument("--out", default=None, help="folder for viewer.json (default: print only)")
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    record = run(args.device, args.data, args.scene, args.size, args.events, args.stills, args.edits,
                 args.interactive_scale)
    print(json.dumps(record, indent=1))
    if args.out:
        path = common.write_json(Path(args.out) / "viewer.json", [record], common.environment(args.device))
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
