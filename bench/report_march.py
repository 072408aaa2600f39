"""The benchmark page's march sections (issue #28), from ``<run>/march/bench_march.json`` and the
feature tables of the run and of its baseline (``<run>/baseline/bench_features.json``)."""

from __future__ import annotations

import json
from pathlib import Path

from .report_targets import md_table


def _records(path: Path) -> list[dict]:
    return json.loads(path.read_text()).get("records", []) if path.exists() else []


def section_march(run_dir: Path, chosen: str) -> str:
    """GPU ms per scene x skip mode for every variant of the sweep against the baseline."""
    recs = _records(Path(run_dir) / "march" / "bench_march.json")
    if not recs:
        return ""
    variants = list(dict.fromkeys(r["variant"] for r in recs))
    by = {(r["variant"], r["scene"], r["tf"], r["skip"]): r for r in recs}
    keys = list(dict.fromkeys((r["scene"], r["tf"], r["skip"]) for r in recs))
    rows = []
    for scene, tf, skip in keys:
        base = by.get(("baseline", scene, tf, skip))
        cur = by.get((chosen, scene, tf, skip))
        row = [scene, tf, skip]
        row += [by[(v, scene, tf, skip)]["gpu_ms"] if (v, scene, tf, skip) in by else None for v in variants]
        speed = base["gpu_ms"] / cur["gpu_ms"] if base and cur and base.get("gpu_ms") and cur.get("gpu_ms") else None
        row += [speed, cur.get("speedup_vs_none") if cur else None, cur["mean_samples"] if cur else None,
                cur["mean_steps"] if cur else None, cur.get("max_abs_diff") if cur else None]
        rows.append(row)
    w, h = recs[0]["width"], recs[0]["height"]
    return "\n\n".join([
        "## The march per scene and skip mode (before / after)",
        f"`bench/bench_march.py`, {w}×{h} uint8, texture interpolation, composite, GPU ms per frame (Warp's "
        "activity timing, median over the orbit). *baseline* is ad0571d's warpvol in the same call; the other "
        f"columns are the rework's variants (tile = the pixels one warp marches, box = rays clipped to the "
        f"occupied blocks' box). *× base* and the last columns are for **{chosen}** (the default): its speed-up "
        "over the baseline, `auto`'s (or the row's mode's) speed-up over `none`, samples and lattice steps per "
        "ray, and the largest difference of its float32 image from the baseline's.",
        md_table(rows, ["scene", "tf", "skip", *variants, "× base", "× none", "samples/ray", "steps/ray",
                        "max |Δ|"])])


def section_features_before_after(run_dir: Path) -> str:
    """The feature table of the run beside the baseline's (same card, same call)."""
    cur = _records(Path(run_dir) / "bench_features.json")
    base = {(r["variant"], r["skip"]): r for r in _records(Path(run_dir) / "baseline" / "bench_features.json")}
    if not cur or not base:
        return ""
    rows = []
    for r in cur:
        b = base.get((r["variant"], r["skip"]))
        bg, cg = (b or {}).get("gpu_ms"), r.get("gpu_ms")
        rows.append([r["variant"], r["skip"], bg, cg, bg / cg if bg and cg else None])
    return "\n\n".join(["## Features before / after", "GPU ms per frame of each feature's kernel, baseline "
                        "(ad0571d) and now, same card and call (`bench_features`).",
                        md_table(rows, ["variant", "skip", "baseline GPU ms", "GPU ms", "speed-up"])])
