"""The headline numbers of issue #9: one frame delivered to host memory, orbit throughput, host work.

On one scene (the 512×512×140 phantom, ``ct-skin``, 1024², a 20-camera orbit, default settings:
``skip="auto"``, B = the default block size) the records are

* ``kind="frame"``: ``Renderer.render(cam, dtype=...)`` for ``uint8`` and ``float32``: host-clock
  ms per delivered frame (``frame_ms``), GPU ms (CUDA events), and the breakdown of
  :func:`bench.timing.measure` (host set-up, launch, copy);
* ``kind="render_many"``: frames from ``render_many`` (uint8): the median interval between
  successive frames over the orbit (``per_frame_ms``), the latency of a one-camera call
  (``single_ms``, which also allocates render_many's buffers and stream), for ``reuse_buffers``
  False and True;
* ``kind="throughput"``: ``render_many`` over ``orbit_frames`` cameras (default 200): frames/s;
* ``kind="pyvista"``: PyVista's frame ms on the same scene and camera path, its ratio to warpvol's
  uint8 ``render`` and ``render_many`` frames, and the image metrics of the first camera;
* ``kind="host_work"``: host ms per ``render_device`` call with the GPU busy (back to back) and
  idle (synchronised before each call);
* ``kind="batch"``: ``render_batch`` of all cameras in one launch (dim (N, H, W)), uint8: ms
  per frame (host clock of the whole call / N), against ``render_many`` on the same cameras;
* ``kind="graph"``: a prototype, not a library path: one captured graph per frame (camera
  copied from a pinned host struct, the batched kernel with N = 1, the frame copied to a
  pinned host buffer), replayed with ``wp.capture_launch``; ms per delivered frame and host ms
  to fill the camera and launch. It answers whether graph capture would pay over the
  recorded launch that ``render_device`` replays;
* ``kind="check"``: the uint8 frame against ``to_uint8(composite(float_frame))`` (max LSB
  difference), and ``render_many`` frames against single ``render`` calls (must be equal).

Run by ``python -m bench.run_gpu --only frame`` (its ``frame`` item).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import warp as wp

import warpvol as wv
from warpvol.frame import pixel_type, rgba_view
from warpvol.march import kernel as _kernel
from warpvol.march.kernel import get_kernel

# Older warpvols (a baseline run, WARPVOL_BENCH_IMPORT) launch over the image itself.
launch_dim = getattr(_kernel, "launch_dim", tuple)
from warpvol.march.params import RayParams, ray_params
from warpvol.metrics import metrics

from . import common, scenes
from .timing import host_work, measure, median


def _render_many_times(r, cams, s, reuse: bool) -> dict:
    """Median interval between frames of one ``render_many`` over ``cams``, and one-camera latency."""
    for _ in r.render_many(cams[:2], s, reuse_buffers=reuse):  # warm-up: buffers, kernel
        pass
    wp.synchronize_device(r.device)
    stamps = [time.perf_counter()]
    for img in r.render_many(cams, s, reuse_buffers=reuse):
        img[0, 0]  # noqa: B018  (touch the frame, as a consumer would)
        stamps.append(time.perf_counter())
    per = [(b - a) * 1e3 for a, b in zip(stamps, stamps[1:])]
    single = []
    for cam in cams:
        wp.synchronize_device(r.device)
        t0 = time.perf_counter()
        for _ in r.render_many([cam], s, reuse_buffers=reuse):
            pass
        single.append((time.perf_counter() - t0) * 1e3)
    return dict(per_frame_ms=median(per), per_frame_ms_all=per, single_ms=median(single), single_ms_all=single,
                total_ms=(stamps[-1] - stamps[0]) * 1e3)


def _throughput(r, cams, s, reuse: bool) -> dict:
    for _ in r.render_many(cams[:2], s, reuse_buffers=reuse):
        pass
    wp.synchronize_device(r.device)
    t0 = time.perf_counter()
    n = 0
    for img in r.render_many(cams, s, reuse_buffers=reuse):
        img[0, 0]  # noqa: B018
        n += 1
    dt = time.perf_counter() - t0
    return dict(frames=n, seconds=dt, fps=n / dt, ms_per_frame=dt * 1e3 / n)


def _max_lsb(images, references) -> int:
    """Largest difference, in 8-bit steps, between paired uint8 images."""
    return max(int(np.abs(a.astype(np.int16) - b.astype(np.int16)).max()) for a, b in zip(images, references))


def _equal_check(name, images, r, cams, s8) -> dict:
    """``kind="check"`` record: ``images`` (one per camera) against single ``render`` calls."""
    diff = _max_lsb(images, [r.render(c, s8) for c in cams])
    return dict(kind="check", check=f"{name} == render", frames=len(images), max_lsb=diff, passed=diff == 0)


def checks(r, cams, s8, s32, n: int = 5) -> list[dict]:
    """uint8 frames against the float path, and render_many against single renders."""
    bg = s8.background
    f32 = r.render(cams[0], s32)
    u8 = r.render(cams[0], s8)
    ref = wv.to_uint8(wv.composite(f32, bg))
    lsb = np.abs(u8[..., :3].astype(np.int16) - ref.astype(np.int16))
    out = [dict(kind="check", check="uint8 vs to_uint8(composite(float32))", max_lsb=int(lsb.max()),
                frac_pixels_differing=float(np.mean(lsb.max(axis=-1) > 0)),
                alpha_all_255=bool(np.all(u8[..., 3] == 255)) if bg is not None else None,
                passed=bool(lsb.max() <= 1))]
    singles = [r.render(c, s8) for c in cams[:n]]
    for reuse in (False, True):
        # A reused buffer is only valid until the next frame is asked for: copy each one first.
        many = [img.copy() for img in r.render_many(cams[:n], s8, reuse_buffers=reuse)]
        diff = _max_lsb(many, singles)
        out.append(dict(kind="check", check=f"render_many(reuse_buffers={reuse}) == render", frames=len(singles),
                        max_lsb=diff, passed=diff == 0 and len(many) == len(singles)))
    return out


def _frames(r, cams, s8, s32, base, log) -> list[dict]:
    out = []
    for s in (s8, s32):
        rec = dict(base, kind="frame", path="render", dtype=s.pixel, **measure(r, cams, s))
        out.append(rec)
        log(f"render {s.pixel:7s} {rec['frame_ms']:8.3f} ms/frame  gpu {rec['gpu_ms'] or float('nan'):7.3f}  "
            f"host {rec['host_ms']:.3f} launch {rec['launch_ms']:.3f} copy {rec['copy_ms']:.3f}  "
            f"samples/ray {rec['mean_samples']:.1f}")
    return out


def _many(r, cams, orbit, s8, base, log) -> list[dict]:
    out = []
    for reuse in (False, True):
        rec = dict(base, kind="render_many", dtype="uint8", reuse_buffers=reuse, **_render_many_times(r, cams, s8, reuse))
        out.append(rec)
        log(f"render_many uint8 reuse={reuse!s:5s} {rec['per_frame_ms']:8.3f} ms/frame  single {rec['single_ms']:.3f} ms")
    for reuse in (False, True):
        rec = dict(base, kind="throughput", dtype="uint8", reuse_buffers=reuse, **_throughput(r, orbit, s8, reuse))
        out.append(rec)
        log(f"throughput uint8 reuse={reuse!s:5s} {rec['fps']:8.1f} frames/s over {rec['frames']} frames")
    return out


def _batch(r, cams, s8, base, log) -> list[dict]:
    """render_batch over ``cams``: ms per frame, and a check of its frames against single renders."""
    r.render_batch(cams[:2], s8)  # warm-up: the batched kernel
    times = []
    for _ in range(3):
        wp.synchronize_device(r.device)
        t0 = time.perf_counter()
        imgs = r.render_batch(cams, s8)
        times.append((time.perf_counter() - t0) * 1e3 / len(cams))
    rec = dict(base, kind="batch", dtype="uint8", batch=len(cams), per_frame_ms=median(times), per_frame_ms_all=times)
    log(f"render_batch uint8 N={len(cams)} {rec['per_frame_ms']:8.3f} ms/frame")
    return [rec, dict(base, **_equal_check(f"render_batch(N={len(cams)})", imgs[:5], r, cams[:5], s8))]


def _graph(r, cams, s8, base, log) -> list[dict]:
    """The captured-graph prototype of the module docstring (camera in, frame out, one replay)."""
    dev = wp.get_device(r.device)
    cfg = dataclasses.replace(s8.config(), batched=True)
    step = r.checked_step(s8)
    sp, maps, vol = r.launch_inputs(s8, cfg, step)
    pixel = pixel_type(cfg.pixel)

    def rays(cam):
        return ray_params(cam, s8.width, s8.height, r.geometry, step, s8.seed, s8.max_samples)

    host_rays = wp.array([rays(cams[0])], dtype=RayParams, device="cpu", pinned=dev.is_cuda)
    dev_rays = wp.empty(1, dtype=RayParams, device=dev)
    out = wp.empty((1, s8.height, s8.width), dtype=pixel, device=dev)
    host_out = wp.empty(out.shape, dtype=pixel, device="cpu", pinned=dev.is_cuda)
    kernel, args = get_kernel(cfg), [vol, dev_rays, sp, maps, r.lut, out, None, None]
    wp.copy(dev_rays, host_rays)  # wp.empty memory is stale on CUDA: never march from it
    wp.launch(kernel, dim=launch_dim(out.shape), inputs=args, device=dev)  # loads the module outside the capture
    wp.synchronize_device(dev)
    with wp.ScopedCapture(device=dev) as cap:
        wp.copy(dev_rays, host_rays)
        wp.launch(kernel, dim=launch_dim(out.shape), inputs=args, device=dev)
        wp.copy(host_out, out)
    slot, pixels = host_rays.numpy(), host_out.numpy()
    frame, host, kept = [], [], []
    for k, cam in enumerate(cams * 2):
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        slot[0] = rays(cam).numpy_value()
        wp.capture_launch(cap.graph)
        t1 = time.perf_counter()
        wp.synchronize_device(dev)
        img = rgba_view(pixels[0]).copy()  # a new host array, as render returns
        frame.append((time.perf_counter() - t0) * 1e3)
        host.append((t1 - t0) * 1e3)
        if k < 5:
            kept.append(img)
    rec = dict(base, kind="graph", dtype="uint8", frame_ms=median(frame), host_ms=median(host),
               frame_ms_all=frame, host_ms_all=host)
    log(f"graph replay uint8 {rec['frame_ms']:8.3f} ms/frame  host {rec['host_ms']:.4f} ms")
    return [rec, dict(base, **_equal_check("captured graph", kept, r, (cams * 2)[:len(kept)], s8))]


def _guard(name, fn, records, log) -> None:
    """Run one part and log its checks; a failure becomes a ``kind="error"`` record so the other parts
    still count."""
    try:
        out = fn()
    except Exception:  # noqa: BLE001
        import traceback  # noqa: PLC0415

        msg = traceback.format_exc()
        log(f"!! bench_frame {name} failed\n{msg}")
        records.append(dict(kind="error", part=name, error=msg))
        return
    for rec in out:
        if rec["kind"] == "check":
            log(f"check {rec['check']}: max {rec['max_lsb']} LSB  {'ok' if rec['passed'] else 'FAILED'}")
    records += out


def run(b: common.Bench, scene: str = "phantom512", tf_name: str = "ct-skin", frames: int | None = None,
        orbit_frames: int = 200, host_calls: int = 200, pyvista: bool = True) -> list[dict]:
    """Every record of the module docstring (``frames``: orbit cameras, default ``b.frames``); a part
    that fails leaves a ``kind="error"`` record."""
    device, size, log = str(wp.get_device(b.device)), b.size, b.say
    vol, tfs = scenes.load_scene(scene, b.data)
    cams = common.orbit(vol, frames or b.frames)
    r = wv.Renderer(vol, tfs[tf_name], device=device)
    s32 = r.settings.replace(width=size[0], height=size[1], step=r.default_step(), pixel="float32")
    s8 = s32.replace(pixel="uint8")
    base = dict(scene=scene, dims=list(vol.dims), tf=tf_name, width=size[0], height=size[1], step_mm=s32.step,
                skip=s32.skip, resolved_skip=s32.resolved_skip, block_size=s32.block_size, frames=len(cams))
    records = []

    def host():
        rec = dict(base, kind="host_work", dtype="uint8", **host_work(r, cams[0], s8, host_calls))
        log(f"host work per render_device: busy {rec['host_busy_ms']:.4f} ms, idle {rec['host_idle_ms']:.4f} ms")
        return [rec]

    _guard("frames", lambda: _frames(r, cams, s8, s32, base, log), records, log)
    _guard("render_many", lambda: _many(r, cams, common.orbit(vol, orbit_frames), s8, base, log), records, log)
    _guard("render_batch", lambda: _batch(r, cams, s8, base, log), records, log)
    _guard("graph", lambda: _graph(r, cams, s8, base, log), records, log)
    _guard("host work", host, records, log)
    _guard("checks", lambda: [dict(base, **rec) for rec in checks(r, cams, s8, s32)], records, log)
    if pyvista:
        _guard("pyvista", lambda: [_pyvista(vol, tfs[tf_name], r, cams, s32, s8, base, records, log)], records, log)
    return records


def _pyvista(vol, tf, r, cams, s32, s8, base, records, log) -> dict:
    from warpvol.pyvista_compare import PyVistaRenderer  # noqa: PLC0415

    with PyVistaRenderer(vol, tf, s32) as pvr:
        pv_img = pvr.render(cams[0])
        pv_ms = pvr.time(cams)
    w_img = r.render(cams[0], s8)[..., :3].astype(np.float32) / 255.0
    u8 = next((x["frame_ms"] for x in records if x["kind"] == "frame" and x["dtype"] == "uint8"), None)
    many = next((x["per_frame_ms"] for x in records if x["kind"] == "render_many" and not x["reuse_buffers"]), None)
    pv = common.median(pv_ms)
    rec = dict(base, kind="pyvista", pyvista_ms=pv, pyvista_ms_all=pv_ms, warpvol_uint8_ms=u8,
               warpvol_render_many_ms=many, ratio=u8 and pv / u8, ratio_render_many=many and pv / many,
               **metrics(w_img, pv_img))
    log(f"pyvista {pv:8.3f} ms/frame: x{rec['ratio'] or float('nan'):.1f} of warpvol render uint8, "
        f"x{rec['ratio_render_many'] or float('nan'):.1f} of render_many; PSNR {rec['psnr']:.1f} dB")
    return rec
