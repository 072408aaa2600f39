"""Error against run time: how far each sampling setting is from a converged image, and what it costs.

**Scenes** (:mod:`bench.scenes`, one transfer function each, :data:`SCENE_TFS`). For every scene a
converged reference image of the first orbit camera is rendered once by the independent float64
NumPy reference (:func:`warpvol.reference.render_reference`: exact trilinear, the transfer
function's control points evaluated exactly, no lookup table), with no early ray termination and
a step of ``min(spacing) / 16``, at a small image size (:attr:`ErrorSweep.ref_size`, or the
sweep's size if smaller). Every step × interpolation (texture, exact) × skip (none, chebyshev)
setting, with the renderer's default early termination, and the (texture, none) and (exact, none)
steps once more without it, is timed over the orbit (:func:`bench.timing.time_warpvol`:
``kernel_ms``, and ``ms`` with the copy to host, medians), compared with the reference on the
first camera's RGB on black at the reference's size (``mean_abs``, ``max_abs``, ``psnr``, ``ssim``)
and counted once with ``stats=True`` (``mean_samples``, ``mean_steps``, ``mean_lookups``). One more
record per scene, ``"default": True``, is ``Renderer.render(camera, width, height)`` with nothing
else given.

Early termination at 1 - 1/512 drops up to 1/512 of the colour behind every saturated pixel, a
floor that the step cannot lower; the no-ERT sweeps show the step convergence alone, and their
``fit`` records hold its order against the reference. The reference has an error of its own, so the
errors of the finest step (1/8 voxel, twice the reference step) are good to about ±50% at first
order and ±25% at second order. Where a transfer function has kinks between lookup-table entries
(the engine's), the table differs from the exact control points by at most
``h / 4 * sum |slope change|`` per sample. On CUDA, texture sampling interpolates with 8-bit
fractional weights, so texture errors can level off where exact ones keep falling.

**Analytic cases** (:mod:`warpvol.analytic`: a constant box seen parallel and in perspective, and a
linear field with a tent of opacity), where the exact image is a closed form: every step from 2 to
1/16 voxel and both interpolations, errors against it, ``lattice_max_abs`` against the renderer's
lattice sum in float64 (float32 round-off), and ``fit`` records: the least-squares slope of
log(error) against log(step) next to the expected order (box 1, layer 2).

Run by ``python -m bench.run_gpu --only error``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import warp as wp

import warpvol as wv
from warpvol.analytic import AnalyticCase, analytic_cases, fit_order
from warpvol.conventions import DEFAULT_ERT
from warpvol.metrics import max_abs, mean_abs, metrics, psnr
from warpvol.reference import render_reference

from . import common, scenes
from .timing import time_warpvol

#: Transfer function each scene is drawn with.
SCENE_TFS = {"phantom512": "ct-skin", "sample128": "ct-skin", "engine": "engine-ramp", "embryo": "embryo-ramp",
             "synthetic1024": "synthetic-ramp"}
#: Interpolations of the sweeps.
INTERPOLATIONS = ("texture", "exact")
#: Steps of the analytic sweep, voxels.
ANALYTIC_STEPS_VOX = (2.0, 1.0, 0.5, 0.25, 0.125, 0.0625)


@dataclass(frozen=True)
class ErrorSweep:
    """What one error run sweeps (sizes and devices come from :class:`bench.common.Bench`)."""

    steps_vox: tuple[float, ...] = (2.0, 1.0, 0.5, 0.25, 0.125)
    """Sweep steps, in units of the smallest voxel spacing."""
    interpolations: tuple[str, ...] = INTERPOLATIONS
    skips: tuple[str, ...] = ("none", "chebyshev")
    no_ert: tuple[tuple[str, str], ...] = (("texture", "none"), ("exact", "none"))
    """(interpolation, skip) settings swept once more without early ray termination, which otherwise
    leaves a floor of up to 1/512 per channel where rays saturate; their convergence is fitted."""
    ref_step_vox: float = 1.0 / 16.0
    """Step of the reference image, voxels."""
    ref_size: tuple[int, int] = (128, 128)
    """Largest (width, height) of the float64 reference, and so of the images errors are taken on."""
    early_termination: float | None = DEFAULT_ERT
    """Early ray termination of the sweep (the reference has none)."""
    stats: bool = True
    """Also count samples per ray (one ``stats=True`` render per setting)."""
    analytic_size: tuple[int, int] = (512, 512)
    """Image size of the analytic cases (the closed form is NumPy, float64)."""


def _masked(rgb, exact, mask) -> dict:
    if not mask.any():
        return {"mean_abs": math.nan, "max_abs": math.nan, "psnr": math.nan}
    a, b = rgb[mask], exact[mask]
    return {"mean_abs": mean_abs(a, b), "max_abs": max_abs(a, b), "psnr": psnr(a, b)}


def run_analytic(case: AnalyticCase, device=None, size=(512, 512), steps_vox=ANALYTIC_STEPS_VOX,
                 interpolations=INTERPOLATIONS, log=print) -> list[dict]:
    """Render ``case`` at every step and interpolation, errors against the closed form; records
    (``kind="analytic"``) followed by the order fits (``kind="fit"``)."""
    device = str(wp.get_device(device))
    width, height = size
    renderer = wv.Renderer(case.volume, case.tf, device=device)
    exact, mask = case.exact(width, height)
    h = float(np.min(case.volume.spacing))
    lattices = {}
    records = []
    for interp in interpolations:
        for sv in steps_vox:
            step = sv * h
            t0 = time.perf_counter()
            rgba = renderer.render(case.camera, width=width, height=height, interpolation=interp, skip="none",
                                   step=step, early_termination=None)
            render_ms = (time.perf_counter() - t0) * 1e3
            rgb = wv.composite(rgba).astype(np.float64)
            if sv not in lattices:
                tau_lat = case.lattice_depth(width, height, step)
                lattices[sv] = None if tau_lat is None else case.image(tau_lat)
            lat = lattices[sv]
            rec = dict(kind="analytic", scene=case.name, case=case.description, tf=case.tf.name,
                       dims=list(case.volume.dims), width=width, height=height, device=device,
                       interpolation=interp, skip="none", step_vox=sv, step_mm=step, early_termination=None,
                       default=False, render_ms=render_ms, pixels=int(mask.sum()),
                       **_masked(rgb, exact, mask),
                       mean_abs_all=mean_abs(rgb, exact), max_abs_all=max_abs(rgb, exact),
                       lattice_max_abs=None if lat is None else max_abs(rgb, lat),
                       exact_max=float(exact.max()), expected_order=case.expected_order)
            records.append(rec)
            if log:
                lat_s = "" if lat is None else f"  vs lattice {rec['lattice_max_abs']:.2e}"
                log(f"{case.name:22s} {interp:8s} step {sv:7.4g} vox  mean|d| {rec['mean_abs']:.3e}  "
                    f"max|d| {rec['max_abs']:.3e}  all-pixel max|d| {rec['max_abs_all']:.3e}{lat_s}")
    metrics_fitted = ["mean_abs", "max_abs"] + (["max_abs_all"] if not mask.all() else [])
    for interp in interpolations:
        rs = [r for r in records if r["interpolation"] == interp]
        for metric in metrics_fitted:
            f = fit_order([r["step_vox"] for r in rs], [r[metric] for r in rs])
            expected = 1.0 if metric == "max_abs_all" else case.expected_order
            records.append(dict(kind="fit", scene=case.name, interpolation=interp, skip="none", metric=metric,
                                expected_order=expected, steps_vox=[r["step_vox"] for r in rs],
                                errors=[r[metric] for r in rs], **f))
            if log:
                log(f"{case.name:22s} {interp:8s} {metric:11s} order {f['order']:.3f} (expected {expected:g})")
    return records


def _stats(renderer, camera, kw) -> dict:
    renderer.render(camera, stats=True, **kw)
    s = renderer.stats
    return dict(mean_samples=s.mean_samples, mean_steps=s.mean_steps, mean_lookups=s.mean_lookups)


def run_scene(b: common.Bench, name: str, sweep: ErrorSweep = ErrorSweep()) -> list[dict]:
    """Reference, default, sweep and fit records of one scene (see the module docstring)."""
    device, (width, height), log, sw = str(wp.get_device(b.device)), b.size, b.log, sweep
    rw, rh = min(width, sw.ref_size[0]), min(height, sw.ref_size[1])
    ref_step_vox, stats = sw.ref_step_vox, sw.stats
    t0 = time.perf_counter()
    vol, tfs = scenes.load_scene(name, b.data)
    load_s = time.perf_counter() - t0
    tf_name = SCENE_TFS.get(name) or next(iter(tfs))
    tf = tfs[tf_name]
    h = float(np.min(vol.spacing))
    cams = common.orbit(vol, b.frames)
    renderer = wv.Renderer(vol, tf, device=device)
    base = dict(scene=name, tf=tf_name, dims=list(vol.dims), dtype=str(vol.dtype),
                spacing=[float(x) for x in vol.spacing], width=width, height=height, ref_width=rw, ref_height=rh,
                device=device, load_s=load_s)

    # The converged reference: the float64 NumPy ray caster, exact control points, no early stop.
    t0 = time.perf_counter()
    ref = render_reference(vol, tf, cams[0], width=rw, height=rh, step=ref_step_vox * h,
                           early_termination=None)[..., :3]  # on black: the premultiplied colour, float64
    ref_ms = (time.perf_counter() - t0) * 1e3
    records = [dict(base, kind="reference", renderer="warpvol.reference.render_reference (float64 NumPy)",
                    interpolation="float64 trilinear", skip="none", step_vox=ref_step_vox, step_mm=ref_step_vox * h,
                    early_termination=None, default=False, frames=1, ms=ref_ms, ref_max=float(ref.max()),
                    ref_mean=float(ref.mean()))]
    if log:
        log(f"{name:13s} reference: float64 NumPy, {rw}x{rh}, step {ref_step_vox:g} vox = {ref_step_vox * h:.4g} mm, "
            f"no ERT, {ref_ms / 1e3:.1f} s")

    def measure(kw: dict, **fields) -> dict:
        full, kernel = time_warpvol(renderer, cams, **kw)
        img = wv.composite(renderer.render(cams[0], **dict(kw, width=rw, height=rh)))  # at the reference's size
        rec = dict(base, kind="sweep", frames=len(cams), **fields, kernel_ms=common.median(kernel),
                   ms=common.median(full), kernel_ms_all=kernel, ms_all=full, **metrics(img, ref),
                   ref_step_vox=ref_step_vox)
        if stats:
            rec.update(_stats(renderer, cams[0], kw))
        if fields.get("skip") != "none":
            rec["skipmap_ms"] = renderer.last_tf_update_ms
        records.append(rec)
        if log:
            flag = "  (renderer default)" if fields.get("default") else ""
            samples = f"  {rec['mean_samples']:7.1f} samples/px" if stats else ""
            ert = "ERT" if fields["early_termination"] is not None else "no ERT"
            log(f"{name:13s} {fields['interpolation']:8s} {fields['skip']:9s} {ert:6s} "
                f"step {fields['step_vox']:6.4g} vox  "
                f"kernel {rec['kernel_ms']:9.3f} ms  ({rec['ms']:9.3f} with read-back)  "
                f"mean|d| {rec['mean_abs']:.3e}  max|d| {rec['max_abs']:.3e}  PSNR {rec['psnr']:.2f} dB"
                f"{samples}{flag}")
        return rec

    # The renderer's defaults, whatever they are: nothing but the image size is passed.
    default_ert = renderer.settings.early_termination
    measure(dict(width=width, height=height), interpolation=renderer.interpolation, skip=renderer.skip,
            step_vox=renderer.default_step() / h, step_mm=renderer.default_step(), early_termination=default_ert,
            default=True)
    settings = [(i, s, sw.early_termination) for i in sw.interpolations for s in sw.skips]
    settings += [(i, s, None) for i, s in sw.no_ert if (i, s, None) not in settings]
    for interp, skip, ert in settings:
        group = []
        for sv in sw.steps_vox:
            kw = dict(width=width, height=height, interpolation=interp, skip=skip, step=sv * h,
                      early_termination=ert)
            group.append(measure(kw, interpolation=interp, skip=skip, step_vox=sv, step_mm=sv * h,
                                 early_termination=ert, default=False))
        if ert is None:  # the reference's own scheme but for the step: its convergence
            for metric in ("mean_abs", "max_abs"):
                f = fit_order([r["step_vox"] for r in group], [r[metric] for r in group])
                records.append(dict(kind="fit", scene=name, tf=tf_name, interpolation=interp, skip=skip,
                                    early_termination=None, metric=metric, expected_order=None,
                                    steps_vox=[r["step_vox"] for r in group], errors=[r[metric] for r in group],
                                    **f))
    return records


def run(b: common.Bench, scene: str | None = None, sweep: ErrorSweep = ErrorSweep()) -> list[dict]:
    """Reference, sweep and fit records of ``scene``, or (``scene`` None) the analytic cases' records.

    Records have ``kind`` "reference", "sweep" (one per setting, and the renderer-default one with
    ``default`` True), "analytic" (one per case, interpolation and step) and "fit".
    """
    if scene is not None:
        return run_scene(b, scene, sweep)
    device = str(wp.get_device(b.device))
    return [rec for case in analytic_cases()
            for rec in run_analytic(case, device, sweep.analytic_size, ANALYTIC_STEPS_VOX, sweep.interpolations,
                                    log=b.log)]
