"""Turn one benchmark run's JSON into ``docs/benchmarks.md``: tables, plots and side-by-side images.

    python -m bench.report bench/results/<run> --docs docs

Reads ``bench_*.json`` (and ``images.tar``) from the run folder, writes the plots and the chosen
side-by-side images to ``<docs>/img/`` and the page to ``<docs>/benchmarks.md``, with issue #9's
targets judged met / not met (:mod:`bench.report_targets`); prints a README performance table and
writes it to ``<run>/readme_performance.md`` (or ``--snippet``). A hand-written
``NOTES.md`` in the run folder (what the numbers say, what limits them) goes at the top of the page.
"""

from __future__ import annotations

import argparse
import json
import sys
import tarfile
from collections import defaultdict
from pathlib import Path

from warpvol import __version__

from . import report_targets
from .report_march import section_features_before_after, section_march
from .report_targets import md_table


def _load(folder: Path, name: str):
    p = folder / name
    if not p.exists():
        return None, []
    d = json.loads(p.read_text())
    return d.get("meta", {}), d.get("records", [])


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def section_status(meta: dict, target_rows: list[dict], current: str) -> str:
    """A warning at the top when the run predates the code (its warpvol version differs) or left targets
    unmeasured, so a stale page never passes for a measurement of the code beside it."""
    ran = meta.get("warpvol")
    missing = [r["target"] for r in target_rows if r["met"] == "not measured"]
    if ran == current and not missing:
        return ""
    lines = []
    if ran != current:
        lines.append(f"every number on this page was measured with warpvol {ran or '(version not recorded)'}; "
                     f"the code beside it is warpvol {current}, and what changed since has not been measured "
                     "on a GPU.")
    if missing:
        lines.append(f"{len(missing)} of the {len(target_rows)} targets were not measured in this run: "
                     + "; ".join(missing) + ".")
    lines.append("`bash bench/gpu_session.sh` measures them all in one device call (see bench/README.md); "
                 "`python -m bench.report` then regenerates this page.")
    return "> **Status:** " + " ".join(lines)


def section_environment(meta: dict) -> str:
    keys = ("gpu_name", "driver", "device_name", "nvidia_smi", "opengl_renderer", "warp", "vtk", "pyvista", "warpvol",
            "python", "platform", "commit", "dirty")
    rows = [[k, meta.get(k)] for k in keys if meta.get(k) is not None]
    if meta.get("defaults"):
        d = meta["defaults"]
        rows.append(["defaults", ", ".join(f"{k}={v}" for k, v in d.items() if not isinstance(v, dict))])
    return "## Machine\n\n" + md_table(rows, ["", "value"])


def section_pyvista(recs: list[dict], img_dir: Path, tar_path: Path, docs: Path) -> str:
    if not recs:
        return ""
    rows = [[r["scene"], r["tf"], f"{r['width']}×{r['height']}", r["blending"], r["skip"], r["warpvol_ms"],
             r["warpvol_kernel_ms"], r.get("warpvol_gpu_ms"), r.get("copy_ms"), r["pyvista_ms"], r["speedup"],
             r["speedup_kernel"], r.get("psnr"), r.get("ssim"), r.get("mean_abs")] for r in recs]
    out = ["## warpvol against PyVista (VTK GPU ray cast mapper)",
           "Median ms per frame over a 20-camera orbit, same GPU, same run. *warpvol* is `Renderer.render` "
           "(float32 frame: kernel + copy to host), *kernel* is `render_device` alone (host clock), *GPU* its "
           "CUDA-event time, *copy* the device→host copy, *PyVista* is render + 8-bit screenshot. "
           "Speed-up = PyVista / warpvol. PSNR / SSIM / mean |Δ| between the two images (RGB on black, 0–1) at "
           "the first camera. The transfer function, sample distance and camera are matched as "
           "[pyvista.md](pyvista.md) describes.",
           md_table(rows, ["scene", "tf", "size", "blending", "warpvol skip", "warpvol ms", "kernel ms", "GPU ms",
                           "copy ms", "PyVista ms",
                           "speed-up", "speed-up (kernel)", "PSNR dB", "SSIM", "mean abs"])]
    # One composite image per scene (its first transfer function) and one MIP: enough to see
    # the agreement without filling the repository with pictures.
    wanted, seen = [], set()
    for r in recs:
        key = (r["scene"], r["blending"])
        if r["width"] == 512 and r["skip"] == "chebyshev" and key not in seen and (
                r["blending"] == "composite" or r["scene"] == "phantom512"):
            seen.add(key)
            wanted.append(Path(r.get("image", "")).name)
    if tar_path.exists():
        with tarfile.open(tar_path) as tar:
            names = set(tar.getnames())
            for name in wanted:
                if name in names:
                    (img_dir / name).write_bytes(tar.extractfile(name).read())
    # Without the tar (it stays out of the repository) the images extracted before still serve.
    out += [f"![{name}](img/{name})  \n*{name}: warpvol | PyVista | 4×|Δ|*" for name in wanted
            if name and (img_dir / name).exists()]
    return "\n\n".join(out)


def _ms(r: dict) -> float:
    """A frame's GPU time where CUDA events measured it, else its host-clock kernel time."""
    return r.get("gpu_ms") or r["kernel_ms"]


def section_skip(recs: list[dict], img_dir: Path) -> str:
    frames = [r for r in recs if r.get("kind") == "frame"]
    rebuild = [r for r in recs if r.get("kind") == "rebuild"]
    if not frames:
        return ""
    out = ["## Empty-space skipping",
           "Median ms per frame (composite, texture interpolation, step ½ voxel) over a 20-camera orbit at the "
           "stated size, per skip mode and block size B: *GPU* from CUDA events, *kernel* `render_device` on the "
           "host clock; the speed-up over none uses GPU ms where measured. Samples, steps and lookups are means "
           "per ray (every pixel, hits and misses). `max |Δ|` is the largest pixel difference from "
           "`skip=\"none\"`: the lattice is kept, so it must be 0."]
    by_scene = defaultdict(list)
    for r in frames:
        by_scene[(r["scene"], r["tf"])].append(r)
    rows = []
    for (scene, tf), rs in by_scene.items():
        for r in rs:
            rows.append([scene, tf, r["block_size"] if r["skip"] != "none" else "–", r["skip"], r.get("gpu_ms"),
                         r["kernel_ms"], r.get("gpu_speedup_vs_none") or r.get("speedup_vs_none"), r["mean_samples"],
                         r["mean_steps"], r.get("mean_lookups"), r.get("max_abs_vs_none")])
    out.append(md_table(rows, ["scene", "tf", "B", "skip", "GPU ms", "kernel ms", "speed-up", "samples/ray",
                               "steps/ray", "lookups/ray", "max |Δ|"]))
    # best per scene
    best_rows = []
    for (scene, tf), rs in by_scene.items():
        none = next((r for r in rs if r["skip"] == "none"), None)
        best = min(rs, key=_ms)
        best_rows.append([scene, tf, none and _ms(none), best["skip"], best["block_size"], _ms(best),
                          none and _ms(none) / _ms(best)])
    out.append("Best setting per scene (the seed's comparison, “ray casting only” against distance-map skipping; "
               "GPU ms where measured, else kernel ms):")
    out.append(md_table(best_rows, ["scene", "tf", "none ms", "best skip", "B", "best ms", "speed-up"]))
    plt = _plt()
    n = len(by_scene)
    cols = min(n, 3)
    rows_ = -(-n // cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(3.4 * cols, 2.8 * rows_), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, ((scene, tf), rs) in zip(axes.flat, by_scene.items()):
        none = next((r for r in rs if r["skip"] == "none"), None)
        for mode, mk in (("block", "s-"), ("chebyshev", "o-"), ("anisotropic", "^-"), ("euclidean", "d-")):
            pts = sorted((r["block_size"], _ms(r)) for r in rs if r["skip"] == mode)
            if pts:
                ax.plot(*zip(*pts), mk, label=mode)
        if none:
            ax.axhline(_ms(none), color="k", ls="--", lw=1, label="none")
        ax.set_xscale("log", base=2)
        ax.set_xlabel("block size B")
        ax.set_title(f"{scene} {tf}", fontsize=9)
        ax.set_ylim(bottom=0)
    for row in axes:
        row[0].set_ylabel("GPU ms / frame" if frames[0].get("gpu_ms") else "kernel ms / frame")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(img_dir / "skip_block_size.png", dpi=110)
    plt.close(fig)
    out.append("![frame time against block size](img/skip_block_size.png)")
    if rebuild:
        rows = [[r["scene"], "×".join(map(str, r["dims"])), r["block_size"],
                 r.get("skip") or ("anisotropic" if r.get("anisotropic") else "chebyshev"), r["rebuild_ms"],
                 r["minmax_ms"], r["occupied_fraction"]] for r in rebuild]
        out.append("### Rebuild after a transfer-function change\n\n`SkipMaps.update` for the maps each skip mode "
                   "needs (occupancy from the cached block min/max, then its distance map: Chebyshev, the 8 "
                   "one-sided anisotropic maps, or Euclidean), median of 20 changes; *min/max* is the one-off pass "
                   "over the volume.")
        out.append(md_table(rows, ["scene", "dims", "B", "skip", "rebuild ms", "min/max once ms",
                                   "occupied blocks"]))
    return "\n\n".join(out)


def section_features(recs: list[dict]) -> str:
    if not recs:
        return ""
    rows = [[r["variant"], r["skip"], r.get("gpu_ms"), r["kernel_ms"], r["relative_to_composite"], r["mean_samples"],
             r["first_frame_ms"], ", ".join(r["left_out"])] for r in recs]
    return "\n\n".join([
        "## What each feature costs (and what leaving it out saves)",
        f"{recs[0]['scene']} ({'×'.join(map(str, recs[0]['dims']))}) at {recs[0]['width']}×{recs[0]['height']}, "
        "median kernel ms per frame. *relative* is against unshaded composite with the same skip mode. Each "
        "configuration is its own specialised kernel; *left out* lists what its code does not contain; "
        "*first frame* includes building or loading that kernel.",
        md_table(rows, ["variant", "skip", "GPU ms", "kernel ms", "relative", "samples/ray", "first frame ms",
                        "left out"])])


def section_scaling(recs: list[dict]) -> str:
    if not recs:
        return ""
    rows = [[f"{r['n']}³", r["skip"], r.get("gpu_ms"), r["kernel_ms"], r["mean_samples"], r.get("rebuild_ms")]
            for r in recs]
    return "\n\n".join(["## Cost against volume size",
                        "Synthetic smooth blobs, n³ uint16 in the same world box (spacing 0.25·1024/n mm), "
                        f"{recs[0]['width']}×{recs[0]['height']}, step ½ voxel: samples per ray double with n.",
                        md_table(rows, ["volume", "skip", "GPU ms", "kernel ms", "samples/ray", "skip-map build ms"])])


def _ert(r) -> str:
    return "off" if r.get("early_termination") is None else "on"


def section_error(meta: dict, recs: list[dict], img_dir: Path) -> str:
    if not recs:
        return ""
    sweep = [r for r in recs if r.get("kind") == "sweep"]
    analytic = [r for r in recs if r.get("kind") == "analytic"]
    fits = [r for r in recs if r.get("kind") == "fit"]
    out = ["## Error against run time",
           "Each setting's image against a converged reference of the same scene at the first orbit camera, on the "
           "composited RGB (0–1). Runs from 2026-12-16 on take it from the independent float64 NumPy ray caster "
           "`warpvol.reference.render_reference` (control points evaluated exactly, no lookup table, step 1/16 voxel, "
           "no early termination) at `ref_width` × `ref_height` (128² unless the sweep is smaller), each setting's "
           "error on its image at that size; earlier runs used warpvol's own exact path. Time is the median kernel "
           "ms over the orbit. *ERT* is early ray termination (at opacity 1 − 1/512 when on). "
           "The default row is `Renderer(volume).render(camera)` with nothing else set."]
    if sweep:
        rows = [[r.get("scene"), r.get("interpolation"), r.get("skip"), _ert(r), r.get("step_vox"), r.get("kernel_ms"),
                 r.get("mean_abs"), r.get("max_abs"), r.get("psnr"), r.get("mean_samples"),
                 "default" if r.get("default") else ""] for r in sweep]
        out.append(md_table(rows, ["scene", "interpolation", "skip", "ERT", "step (voxel)", "kernel ms", "mean abs",
                                   "max abs", "PSNR dB", "samples/ray", ""]))
        plt = _plt()
        import matplotlib.ticker  # noqa: PLC0415

        matplotlib = sys.modules["matplotlib"]
        scenes_ = list(dict.fromkeys(r.get("scene") for r in sweep))
        fig, axes = plt.subplots(1, len(scenes_), figsize=(3.8 * len(scenes_), 3.3), squeeze=False)
        for ax, sc in zip(axes[0], scenes_):
            series = dict.fromkeys((r["interpolation"], r["skip"], _ert(r)) for r in sweep
                                   if r.get("scene") == sc and not r.get("default"))
            for interp, skip, ert in series:
                pts = sorted((r["kernel_ms"], r["mean_abs"]) for r in sweep if r.get("scene") == sc
                             and (r["interpolation"], r["skip"], _ert(r)) == (interp, skip, ert)
                             and not r.get("default") and r.get("kernel_ms") and r.get("mean_abs"))
                if pts:
                    ax.plot(*zip(*pts), "o-" if interp == "texture" else "s--", ms=4,
                            label=f"{interp}, {skip}, ERT {ert}")
            for r in sweep:
                if r.get("scene") == sc and r.get("default") and r.get("mean_abs"):
                    ax.plot([r["kernel_ms"]], [r["mean_abs"]], "k*", ms=10, label="default (as run)")
            ax.axhline(1 / 255, color="gray", ls=":", lw=1)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel("kernel ms / frame")
            ax.set_title(sc, fontsize=9)
        axes[0][0].set_ylabel("mean |error| vs converged reference")
        axes[0][0].legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(img_dir / "error_vs_time.png", dpi=110)
        plt.close(fig)
        out.append("![error against run time](img/error_vs_time.png)  \n*Dotted line: 1/255. Steps 2 … 1/8 voxel "
                   "from left to right.*")
    if analytic:
        out.append("### Analytic cases: error against a closed form")
        cases = list(dict.fromkeys((r["scene"], r.get("case", "")) for r in analytic))
        out.append("\n".join(f"- **{sc}**: {case}" for sc, case in cases))
        rows = [[r["scene"], r["interpolation"], r["step_vox"], r["mean_abs"], r["max_abs"], r.get("psnr"),
                 r.get("lattice_max_abs")] for r in analytic]
        out.append(md_table(rows, ["case", "interpolation", "step (voxel)", "mean abs", "max abs", "PSNR dB",
                                   "max abs vs float64 lattice sum"]))
        plt = _plt()
        fig, ax = plt.subplots(figsize=(4.6, 3.4))
        for sc, _ in cases:
            for interp, mk in (("texture", "o-"), ("exact", "s--")):
                pts = sorted((r["step_vox"], r["max_abs"]) for r in analytic
                             if r["scene"] == sc and r["interpolation"] == interp and r["max_abs"])
                if pts:
                    ax.plot(*zip(*pts), mk, ms=4, label=f"{sc}, {interp}")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("step (voxel)")
        ax.set_ylabel("max |error| vs closed form")
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(img_dir / "analytic_convergence.png", dpi=110)
        plt.close(fig)
        out.append("![convergence against the closed form](img/analytic_convergence.png)")
    if fits:
        out.append("### Measured convergence order (least-squares slope of log error against log step)")
        rows = [[r["scene"], r["interpolation"], r["skip"], _ert(r), r["metric"], r["order"], r.get("expected_order")]
                for r in fits]
        out.append(md_table(rows, ["scene", "interpolation", "skip", "ERT", "metric", "order", "expected"]))
    return "\n\n".join(out)


#: The sweep's variant that is the library's default (bench.bench_march.VARIANTS).
MARCH_DEFAULT = "tile8x4-box-libm"


def build(run_dir, docs_dir, images=None, snippet=None) -> Path:
    """Write ``<docs_dir>/benchmarks.md`` from ``run_dir``; ``images``: the run's images.tar, if not in run_dir
    (it is too large to keep in the repository). The README performance snippet goes to ``snippet``
    (default ``<run_dir>/readme_performance.md``)."""
    run_dir, docs_dir = Path(run_dir), Path(docs_dir)
    tar = Path(images) if images is not None else run_dir / "images.tar"
    img_dir = docs_dir / "img"
    img_dir.mkdir(parents=True, exist_ok=True)
    meta_pv, pv = _load(run_dir, "bench_pyvista.json")
    meta_sk, sk = _load(run_dir, "bench_skip.json")
    _, feat = _load(run_dir, "bench_features.json")
    _, scale = _load(run_dir, "bench_scaling.json")
    meta_err, err = _load(run_dir, "bench_error.json")
    meta_fr, frame = _load(run_dir, "bench_frame.json")
    meta = meta_fr or meta_pv or meta_sk or {}
    _, alone = _load(run_dir, "viewer.json")  # bench.bench_viewer's own file, when run on its own
    viewer = [r for r in frame if r.get("kind") == "viewer"] + [dict(r, kind="viewer") for r in alone]
    frame = [r for r in frame if r.get("kind") != "viewer"]
    target_rows = report_targets.targets(frame, sk, err, viewer)
    notes = run_dir / "NOTES.md"
    parts = ["# Benchmarks",
             f"Generated by `python -m bench.report {run_dir.as_posix()}` from the JSON in that folder "
             "(measured by `bench/run_gpu.py`). Do not edit by hand: edit the run's NOTES.md or the script.",
             section_status(meta, target_rows, __version__)]
    if notes.exists():
        parts.append(notes.read_text().strip())
    parts += [section_environment(meta), report_targets.section_targets(target_rows),
              report_targets.section_frame(frame + viewer), section_pyvista(pv, img_dir, tar, docs_dir),
              section_march(run_dir, MARCH_DEFAULT), section_skip(sk, img_dir), section_features(feat),
              section_features_before_after(run_dir), section_error(meta_err or {}, err, img_dir),
              section_scaling(scale)]
    errors = list({e["part"]: e for m in (meta_fr, meta_pv, meta_sk, meta_err) if m
                   for e in m.get("errors", [])}.values())
    if errors:
        parts.append("## Parts that failed in this run\n\n" + "\n".join(
            f"- {e['part']}: `{e['error'].strip().splitlines()[-1]}`" for e in errors))
    page = docs_dir / "benchmarks.md"
    page.write_text("\n\n".join(p for p in parts if p) + "\n")
    text = report_targets.readme_snippet(frame, target_rows, pv)
    Path(snippet or run_dir / "readme_performance.md").write_text(text)
    print(text)
    return page


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="folder of one run's JSON (bench/results/<run>)")
    p.add_argument("--docs", default="docs")
    p.add_argument("--images", default=None, help="the run's images.tar (default: in the run folder)")
    p.add_argument("--snippet", default=None, help="where the README table goes (default: in the run folder)")
    args = p.parse_args(argv)
    print(build(args.run, args.docs, args.images, args.snippet))
    return 0


if __name__ == "__main__":
    sys.exit(main())
