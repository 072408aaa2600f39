"""Issue #9's and #10's targets against one run, the one-frame section of the page, the README snippet,
and the Markdown tables :mod:`bench.report` writes.

Used by :mod:`bench.report`. Every target row says met / not met / not measured, the number it
was judged on, and what limits it, read from the per-frame breakdown of :mod:`bench.timing`
(host set-up, GPU march, copy) or from the ray statistics.
"""

from __future__ import annotations

import math


def _f(v, digits=3):
    """A number for a table: 3 significant digits, ∞, or – for missing."""
    if v is None:
        return "–"
    if isinstance(v, float):
        if math.isinf(v):
            return "∞"
        return f"{v:.{digits}g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def _cell(v) -> str:
    return _f(v).replace("|", "\\|")  # a bare | inside a cell (|Δ|) would split it


def md_table(rows: list[list], header: list[str]) -> str:
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


#: The targets of issues #9, #10 and #17 and their limits (ms, ×, frames/s or a fraction); the rows
#: below judge each against its limit here, and the items of ``bench.run_gpu`` name the ones they measure.
TARGETS = {
    "frame": 0.75,  # uint8 frame to host, ms median
    "gpu": 0.35,  # GPU time of the march, ms
    "pyvista": 40.0,  # PyVista's frame time over warpvol's
    "throughput": 1500.0,  # render_many orbit, uint8 frames/s
    "host_work": 0.1,  # host ms per render_device
    "default_error": 1 / 255,  # mean error of the default settings against the converged reference
    "skip_speedup": 3.0,  # GPU time of no skipping over the best skip mode
    "lossless": 0.0,  # max |Δ| of a skipped frame against none (the records' ``lossless``)
    "rebuild_chebyshev": 1.0,  # skip-map rebuild, 512×512×255, B = 4, ms
    "rebuild_anisotropic": 2.0,
    "viewer_drag": 6.0,  # mouse event → encoded frame while dragging, ms median
    "viewer_still": 15.0,  # full-quality still frame, ms
    "viewer_tf": 8.0,  # transfer-function edit → new frame, ms
}
T = TARGETS


def _one(recs, **match):
    return next((r for r in recs if all(r.get(k) == v for k, v in match.items())), None)


def _limit_of_frame(r: dict) -> str:
    """Which part of a delivered frame is the largest, from its breakdown."""
    if not r or r.get("frame_ms") is None:
        return "–"
    parts = {"GPU march": r.get("gpu_ms"), "device→host copy": r.get("copy_ms"),
             "host set-up (Python, launch included)": r.get("host_ms")}
    known = {k: v for k, v in parts.items() if v is not None}
    rest = r["frame_ms"] - sum(known.values())
    if rest > 0:
        known["rest (host array, synchronisation)"] = rest
    name, ms = max(known.items(), key=lambda kv: kv[1])
    shares = ", ".join(f"{k} {_f(v)}" for k, v in known.items())
    cpu = "; no CUDA events: on the CPU the march runs inside the launch" if r.get("gpu_ms") is None else ""
    return f"{name}: {_f(ms)} of {_f(r['frame_ms'])} ms ({shares}{cpu})"


def _row(target, measured, ok, limit) -> dict:
    return dict(target=target, measured=measured, met="not measured" if ok is None else ("met" if ok else "not met"),
                limit=limit)


def _unmeasured(target: str) -> dict:
    """A target this run has no numbers for: listed, so a missing part never looks like a met one."""
    return _row(target, "–", None, "–")


def targets(frame: list[dict], skip: list[dict], err: list[dict], viewer: list[dict] = ()) -> list[dict]:
    """One row per target of issues #9 and #10 (see the module docstring)."""
    rows = []
    u8 = _one(frame, kind="frame", dtype="uint8")
    pv = _one(frame, kind="pyvista")
    many = _one(frame, kind="render_many", reuse_buffers=True)
    if u8:
        rows.append(_row(f"uint8 frame to host ≤ {_f(T['frame'])} ms median ({u8['scene']}, {u8['tf']}, "
                         f"{u8['width']}×{u8['height']})",
                         f"render {_f(u8['frame_ms'])} ms; render_many {_f(many and many['per_frame_ms'])} ms a frame",
                         u8["frame_ms"] <= T["frame"], _limit_of_frame(u8)))
        rows.append(_row(f"GPU time ≤ {_f(T['gpu'])} ms (CUDA events around the march)", f"{_f(u8.get('gpu_ms'))} ms",
                         None if u8.get("gpu_ms") is None else u8["gpu_ms"] <= T["gpu"],
                         f"samples/ray {_f(u8.get('mean_samples'))}, steps/ray {_f(u8.get('mean_steps'))}, "
                         f"lookups/ray {_f(u8.get('mean_lookups'))}"))
    else:
        rows += [_unmeasured(f"uint8 frame to host ≤ {_f(T['frame'])} ms median"),
                 _unmeasured(f"GPU time ≤ {_f(T['gpu'])} ms (CUDA events around the march)")]
    if pv and u8 and pv.get("ratio"):
        rows.append(_row(f"≥ {_f(T['pyvista'])}× PyVista's frame (uint8 render, same scene and cameras)",
                         f"{_f(pv['ratio'])}× ({_f(pv['pyvista_ms'])} vs {_f(u8['frame_ms'])} ms); render_many "
                         f"{_f(pv['ratio_render_many'])}×", pv["ratio"] >= T["pyvista"], _limit_of_frame(u8)))
    else:
        rows.append(_unmeasured(f"≥ {_f(T['pyvista'])}× PyVista's frame"))
    thr = _one(frame, kind="throughput", reuse_buffers=True) or _one(frame, kind="throughput")
    if thr:
        rows.append(_row(f"render_many orbit ≥ {_f(T['throughput'])} uint8 frames/s on the host",
                         f"{_f(thr['fps'])} frames/s over {thr['frames']} frames (reuse_buffers={thr['reuse_buffers']})",
                         thr["fps"] >= T["throughput"], f"per frame {_f(thr['ms_per_frame'])} ms against GPU "
                         f"{_f(u8 and u8.get('gpu_ms'))} ms + copy {_f(u8 and u8.get('copy_ms'))} ms"))
    else:
        rows.append(_unmeasured(f"render_many orbit ≥ {_f(T['throughput'])} uint8 frames/s on the host"))
    hw = _one(frame, kind="host_work")
    if hw:
        rows.append(_row(f"≤ {_f(T['host_work'])} ms host work per render_device", f"busy {_f(hw['host_busy_ms'])} ms, idle "
                         f"{_f(hw['host_idle_ms'])} ms", hw["host_busy_ms"] <= T["host_work"],
                         f"launch {_f(u8 and u8.get('launch_ms'))} ms of the idle host set-up {_f(u8 and u8.get('host_ms'))} ms"))
    else:
        rows.append(_unmeasured(f"≤ {_f(T['host_work'])} ms host work per render_device"))
    default = [r for r in err if r.get("kind") == "sweep" and r.get("default")]
    if default:
        worst = max(default, key=lambda r: r["mean_abs"])
        rows.append(_row("default settings within 1/255 mean error of the converged reference",
                         f"{_f(worst['mean_abs'])} ({worst.get('scene')}); 1/255 = 3.9e-3",
                         worst["mean_abs"] <= T["default_error"], "step and interpolation (see the error sweep)"))
    return rows + _skip_targets(skip) + _viewer_targets(viewer)


def _skip_targets(skip: list[dict]) -> list[dict]:
    rows = []
    for scene, tf in (("phantom512", "ct-bone"), ("embryo", None)):
        cands = [r for r in skip if r.get("kind") == "frame" and r.get("scene") == scene and r.get("skip") != "none"
                 and (tf is None or r.get("tf") == tf) and r.get("gpu_speedup_vs_none")]
        if not cands:
            rows.append(_unmeasured(f"skipping ≥ {_f(T['skip_speedup'])}× GPU time over none, {scene}" + (f" {tf}" if tf else "")))
            continue
        best = max(cands, key=lambda r: r["gpu_speedup_vs_none"])
        none = _one(skip, kind="frame", scene=scene, tf=best["tf"], skip="none")
        cut = none["mean_samples"] / best["mean_samples"] if none and best["mean_samples"] else None
        rows.append(_row(f"skipping ≥ {_f(T['skip_speedup'])}× GPU time over none, {scene} {best['tf']}",
                         f"best {_f(best['gpu_speedup_vs_none'])}× ({best['skip']}, B = {best['block_size']}; GPU "
                         f"{_f(none and none.get('gpu_ms'))} → {_f(best.get('gpu_ms'))} ms)",
                         best["gpu_speedup_vs_none"] >= T["skip_speedup"],
                         f"samples/ray cut {_f(cut)}×; steps/ray {_f(best['mean_steps'])}, lookups/ray "
                         f"{_f(best['mean_lookups'])} remain"))
    lossless = [r for r in skip if "lossless" in r]
    if lossless:
        rows.append(_row("skipping is lossless (max |Δ| = 0 against none)", f"{sum(r['lossless'] for r in lossless)}"
                         f" of {len(lossless)} rows", all(r["lossless"] for r in lossless), "–"))
    for mode, limit in (("chebyshev", T["rebuild_chebyshev"]), ("anisotropic", T["rebuild_anisotropic"]),
                        ("euclidean", None)):
        r = next((x for x in skip if x.get("kind") == "rebuild" and x.get("block_size") == 4 and _stacked(x)
                  and _rebuild_mode(x) == mode), None)
        if r:
            big = r["dims"][2] >= 255
            rows.append(_row(f"skip-map rebuild, {'×'.join(map(str, r['dims']))}, B = 4, {mode}"
                             + (f" ≤ {limit:g} ms" if limit else " (no target)"),
                             f"{_f(r['rebuild_ms'])} ms", r["rebuild_ms"] <= limit if limit and big else None,
                             "occupancy + distance transform passes"))
        elif limit:
            rows.append(_unmeasured(f"skip-map rebuild, 512×512×255, B = 4, {mode} ≤ {limit:g} ms"))
    return rows


def _rebuild_mode(r: dict) -> str:
    # Runs of warpvol 0.1 named the mode by an ``anisotropic`` flag (no Euclidean map then).
    return r.get("skip") or ("anisotropic" if r.get("anisotropic") else "chebyshev")


def _stacked(r: dict) -> bool:
    # 0.1 runs marked the stacked phantom only by its scene name.
    return bool(r.get("stacked")) or str(r.get("scene", "")).endswith("x255")


def _viewer_targets(viewer: list[dict]) -> list[dict]:
    v = next((x for x in viewer if x.get("median_drag_ms") is not None), None)
    if v is None:
        return [_unmeasured(f"viewer: mouse event → encoded frame ≤ {_f(T['viewer_drag'])} ms median while dragging"),
                _unmeasured(f"viewer: full-quality still frame ≤ {_f(T['viewer_still'])} ms"),
                _unmeasured(f"viewer: transfer-function edit → new frame ≤ {_f(T['viewer_tf'])} ms, skip-map rebuild included")]
    where = f"{v['scene']}, {v['size']}², drag frames {v['interactive_size']}²"
    return [_row(f"viewer: mouse event → encoded frame ≤ {_f(T['viewer_drag'])} ms median while dragging ({where})",
                 f"{_f(v['median_drag_ms'])} ms", v["median_drag_ms"] <= T["viewer_drag"],
                 f"render {_f(v['median_drag_render_ms'])} ms, encode {_f(v['median_drag_encode_ms'])} ms"),
            _row(f"viewer: full-quality still frame ≤ {_f(T['viewer_still'])} ms ({v['scene']}, {v['size']}²)",
                 f"{_f(v['median_still_ms'])} ms", v["median_still_ms"] <= T["viewer_still"],
                 f"render {_f(v['median_still_render_ms'])} ms, encode {_f(v['median_still_encode_ms'])} ms"),
            _row(f"viewer: transfer-function edit → new frame ≤ {_f(T['viewer_tf'])} ms, skip-map rebuild included",
                 f"{_f(v['median_tf_edit_ms'])} ms", v["median_tf_edit_ms"] <= T["viewer_tf"],
                 f"transfer function + skip maps {_f(v['median_tf_update_ms'])} ms")]


def section_targets(rows: list[dict]) -> str:
    if not rows:
        return ""
    return "\n\n".join(["## Targets of issues #9 and #10",
                        "Judged on this run's numbers; *limited by* names the largest part of the frame from "
                        "its breakdown (GPU march from CUDA events, the device→host copy from CUDA events "
                        "around a `wp.copy` into pinned memory, the host set-up on the host clock with the "
                        "GPU idle).",
                        md_table([[r["target"], r["measured"], r["met"], r["limit"]] for r in rows],
                                 ["target", "measured", "met?", "limited by"])])


def section_frame(recs: list[dict]) -> str:
    """One frame to host memory, render_many, throughput, host work, checks, viewer."""
    r0 = next((x for x in recs if "scene" in x and x["kind"] != "viewer"), None)
    if r0 is None:
        return ""
    out = ["## One frame to host memory",
           f"{r0['scene']} ({'×'.join(map(str, r0['dims']))}), `{r0['tf']}`, {r0['width']}×{r0['height']}, "
           f"{r0['frames']}-camera orbit, default settings (skip `{r0['skip']}` → `{r0.get('resolved_skip')}`, "
           f"B = {r0['block_size']}). *frame* is `Renderer.render` on the host clock; *GPU* is CUDA events "
           "Warp records around the kernels `render_device` launches; *host*, *launch* and *copy* are the per-frame breakdown."]
    rows = [[x["dtype"], x["frame_ms"], x.get("gpu_ms"), x.get("host_ms"), x.get("launch_ms"), x.get("copy_ms"),
             x.get("mean_samples"), x.get("mean_steps"), x.get("mean_lookups")] for x in recs if x["kind"] == "frame"]
    out.append(md_table(rows, ["dtype", "frame ms", "GPU ms", "host ms", "launch ms", "copy ms", "samples/ray",
                               "steps/ray", "lookups/ray"]))
    rows = [[f"render_many uint8, reuse_buffers={x['reuse_buffers']}", x["per_frame_ms"], x["single_ms"], None]
            for x in recs if x["kind"] == "render_many"]
    rows += [[f"orbit of {x['frames']} frames, reuse_buffers={x['reuse_buffers']}", x["ms_per_frame"], None, x["fps"]]
             for x in recs if x["kind"] == "throughput"]
    rows += [[f"render_batch of {x['batch']} cameras in one launch", x["per_frame_ms"], None, 1e3 / x["per_frame_ms"]]
             for x in recs if x["kind"] == "batch"]
    rows += [["captured graph, one per frame (prototype)", x["frame_ms"], None, 1e3 / x["frame_ms"]]
             for x in recs if x["kind"] == "graph"]
    out.append(md_table(rows, ["frames to host, uint8", "ms per frame", "one-camera call ms", "frames/s"]))
    out.append("*ms per frame* is the median interval between successive frames of one call over the orbit (the "
               "march of frame k + 1 overlaps the copy of frame k); a *one-camera call* also allocates its two "
               "device and two pinned buffers and a copy stream. *render_batch* is the whole call over N, its "
               "frames copied at once. The *captured graph* replays one `wp.capture_launch` per frame (camera "
               "copied in from pinned memory, the march, the frame copied out) and is compared with the "
               "recorded launch that `render` uses; the checks below compare both with single `render` frames.")
    for x in recs:
        if x["kind"] == "graph":
            out.append(f"Host time to fill the camera and launch the graph: {_f(x['host_ms'])} ms.")
    for x in recs:
        if x["kind"] == "host_work":
            out.append(f"Host work per `render_device` ({x['calls']} calls, same `out`, no synchronisation inside): "
                       f"{_f(x['host_busy_ms'])} ms with the GPU busy, {_f(x['host_idle_ms'])} ms idle.")
        if x["kind"] == "pyvista":
            out.append(f"PyVista, same scene and orbit: {_f(x['pyvista_ms'])} ms per frame, "
                       f"{_f(x['ratio'])}× warpvol's uint8 `render`, {_f(x['ratio_render_many'])}× its "
                       f"`render_many` frame; PSNR {_f(x['psnr'])} dB, SSIM {_f(x['ssim'])}.")
    checks = [[x["check"], x["max_lsb"], "pass" if x["passed"] else "FAIL"] for x in recs if x["kind"] == "check"]
    if checks:
        out.append(md_table(checks, ["check", "max LSB difference", "result"]))
    failed = [x for x in recs if x["kind"] == "error"]
    if failed:
        out.append("Parts that failed: " + "; ".join(
            f"{x['part']} (`{x['error'].strip().splitlines()[-1]}`)" for x in failed) + ".")
    viewer = [x for x in recs if x["kind"] == "viewer"]
    if viewer:
        keys = [k for k in viewer[0] if k not in ("kind", "source") and not isinstance(viewer[0][k], (list, dict))]
        out.append("### Viewer (`bench/bench_viewer.py`)\n\n" + md_table([[x.get(k) for k in keys] for x in viewer],
                                                                          keys))
    return "\n\n".join(out)


def readme_snippet(frame: list[dict], rows: list[dict], pyvista: list[dict]) -> str:
    """A short performance table for the README (the lead pastes it)."""
    lines = ["| measurement | value |", "|---|---|"]
    for x in frame:
        if x["kind"] == "frame":
            lines.append(f"| `render(dtype=\"{x['dtype']}\")`, frame to host | {_f(x['frame_ms'])} ms "
                         f"(GPU {_f(x.get('gpu_ms'))} ms) |")
        elif x["kind"] == "throughput" and x["reuse_buffers"]:
            lines.append(f"| `render_many` orbit, uint8 | {_f(x['fps'])} frames/s |")
        elif x["kind"] == "pyvista":
            lines.append(f"| PyVista, same scene | {_f(x['pyvista_ms'])} ms ({_f(x['ratio'])}× slower) |")
    for r in pyvista:
        if r.get("width") == 1024 and r.get("blending") == "composite" and r.get("skip") == "chebyshev":
            lines.append(f"| {r['scene']} {r['tf']} vs PyVista (float32 frame) | {_f(r['speedup'])}×, "
                         f"PSNR {_f(r.get('psnr'))} dB |")
    lines += ["", "| target (issues #9, #10) | measured | met? |", "|---|---|---|"]
    lines += [f"| {r['target']} | {r['measured']} | {r['met']} |" for r in rows]
    return "\n".join(lines) + "\n"
