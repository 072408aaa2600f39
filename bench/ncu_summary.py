"""Nsight Compute's march profile in numbers (issue #28): registers, occupancy, active lanes per warp,
instructions per lattice step, for each profiled launch of ``bench/gpu_session.sh``'s ``ncu`` part.

    python -m bench.ncu_summary RUN/march            # reads ncu_<name>_details.txt and march_ncu_<name>.json

A launch's lattice steps come from the stats frame the worker renders right after it (the same rays,
counted): *warp instructions per lattice step* = ``smsp__inst_executed.sum`` / (steps / 32), the
issue's measure; *thread instructions per step* = ``smsp__thread_inst_executed.sum`` / steps.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

FIELDS = {"Duration": "duration", "Registers Per Thread": "registers", "Achieved Occupancy": "achieved_occupancy",
          "Theoretical Occupancy": "theoretical_occupancy", "Avg. Active Threads Per Warp": "active_threads",
          "Warp Cycles Per Issued Instruction": "cycles_per_issue", "smsp__inst_executed.sum": "warp_inst",
          "smsp__thread_inst_executed.sum": "thread_inst", "Executed Ipc Active": "ipc"}


def parse_details(text: str) -> list[dict]:
    """One dict per profiled kernel launch of ``ncu --page details`` output."""
    launches, cur = [], None
    for line in text.splitlines():
        if "march_kernel" in line and "(" in line and "Context" in line:
            cur = {"kernel": line.strip().split()[0]}
            launches.append(cur)
            continue
        if cur is None:
            continue
        for label, key in FIELDS.items():
            if line.strip().startswith(label):
                parts = line.split()
                try:
                    val = float(parts[-1].replace(",", ""))
                except ValueError:
                    continue
                unit = parts[-2] if len(parts) >= 3 else ""
                if key == "duration":
                    val = val / 1000.0 if unit == "us" else val * 1000.0 if unit == "s" else val  # → ms
                cur[key] = val
    return launches


def summarise(folder: Path) -> list[dict]:
    out = []
    for details in sorted(Path(folder).glob("ncu_*_details.txt")):
        name = re.match(r"ncu_(.+)_details\.txt", details.name).group(1)
        launches = parse_details(details.read_text())
        stats = Path(folder) / f"march_ncu_{name}.json"
        counted = json.loads(stats.read_text())["records"] if stats.exists() else []
        # The worker profiles two launches per skip mode (warm-up, then the measured one), in its order.
        for k, rec in enumerate(counted):
            if 2 * k + 1 >= len(launches):
                break
            la = dict(launches[2 * k + 1])
            steps = rec["total_steps"]
            if steps and "warp_inst" in la:
                la["warp_inst_per_step"] = la["warp_inst"] / (steps / 32.0)
            if steps and "thread_inst" in la:
                la["thread_inst_per_step"] = la["thread_inst"] / steps
            out.append(dict(variant=name, skip=rec["skip"], scene=rec["scene"], tf=rec["tf"],
                            steps_per_ray=steps / rec["rays"], samples_per_ray=rec["total_samples"] / rec["rays"],
                            **{k2: v for k2, v in la.items() if k2 != "kernel"}))
    return out


def main(argv=None) -> int:
    import argparse  # noqa: PLC0415

    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("folder", type=Path, help="where gpu_session.sh's ncu part wrote ncu_*_details.txt")
    folder = ap.parse_args(argv).folder
    rows = summarise(folder)
    (folder / "ncu_summary.json").write_text(json.dumps(rows, indent=1))
    cols = ["variant", "skip", "duration", "registers", "achieved_occupancy", "active_threads", "ipc",
            "cycles_per_issue", "steps_per_ray", "samples_per_ray", "warp_inst_per_step", "thread_inst_per_step"]
    print(" ".join(f"{c[:14]:>14s}" for c in cols))
    for r in rows:
        print(" ".join(f"{r.get(c, ''):>14.4g}" if isinstance(r.get(c), float) else f"{str(r.get(c, '')):>14s}"
                       for c in cols))
    for src in sorted(folder.glob("ncu_*_source.csv.gz")):
        print(f"# {src.name}: source lines with the most warp-stall samples")
        try:
            for samples, share, where, text in top_lines(src):
                print(f"{samples:10.0f} {share:6.1%} {where:>8s}  {text}")
        except Exception as e:  # a summary, never the reason a run fails
            print(f"  (could not read: {e})")
    return 0



def top_lines(csv_gz: Path, n: int = 25) -> list[tuple]:
    """The ``n`` source lines with the most warp-stall samples in ``ncu --page source --csv`` output:
    (samples, share, location, source text)."""
    import csv  # noqa: PLC0415
    import gzip  # noqa: PLC0415

    with gzip.open(csv_gz, "rt", errors="replace") as f:
        lines = [ln for ln in f if ln.strip()]
    start = next((i for i, ln in enumerate(lines) if ln.startswith('"#"') or ln.startswith('"Line"')
                  or "Source" in ln.split(",")[0:3].__str__()), 0)
    rows = list(csv.reader(lines[start:]))
    if not rows:
        return []
    head = rows[0]
    col = next((i for i, h in enumerate(head) if "Stall Sampling (All" in h), None)
    if col is None:
        col = next((i for i, h in enumerate(head) if "Sampling" in h), None)
    src = next((i for i, h in enumerate(head) if h.strip() in ("Source", "Address Source")), 1)
    loc = 0
    if col is None:
        return [("columns:", 0, "", " | ".join(head))]
    vals = []
    for r in rows[1:]:
        try:
            vals.append((float(r[col].replace(",", "") or 0), r[loc], r[src] if src < len(r) else ""))
        except (ValueError, IndexError):
            continue
    total = sum(v[0] for v in vals) or 1.0
    vals.sort(key=lambda v: -v[0])
    return [(v[0], v[0] / total, v[1], v[2].strip()[:110]) for v in vals[:n]]


if __name__ == "__main__":
    sys.exit(main())
