"""Error against run time: how far each sampling setting is from a converged image, and what it costs.

Two parts.

**Scenes** (:mod:`bench.scenes`, one transfer function each, :data:`SCENE_TFS`). For every scene a
converged reference image of the first orbit camera (:func:`bench.common.orbit` ``(vol, frames)[0]``)
is rendered once by the independent float64 NumPy reference
(:func:`warpvol.reference.render_reference`: exact trilinear, the transfer function's control
points evaluated exactly, no lookup table), with no
early ray termination and a step of ``min(spacing) / 16`` (:data:`REF_STEP_VOX`), at a small image
size (:data:`REF_SIZE`, or the sweep's size if smaller: the reference visits every sample of every
ray in NumPy). The errors of every setting are measured on its image at that size; its times at the
sweep's size. Then every
step (``steps_vox`` × the smallest spacing) × interpolation (texture, exact) × skip (none,
chebyshev) setting, with the renderer's default early termination, and the (texture, none) and
(exact, none) steps once more without it (:data:`NO_ERT`), is

* timed over the orbit with :func:`bench.timing.time_warpvol`: ``kernel_ms`` (``render_device``
  between synchronisations) and ``ms`` (``Renderer.render``, kernel + copy to host), medians;
* compared with the reference on the first camera's RGB on black (:func:`warpvol.composite`),
  rendered at the reference's size:
  ``mean_abs``, ``max_abs``, ``psnr``, ``ssim`` (:func:`warpvol.metrics.metrics`);
* counted once with ``stats=True``: ``mean_samples`` (volume samples per pixel, rays that miss
  included), ``mean_steps`` (lattice positions visited), ``mean_lookups`` (skip-map reads).

One more record per scene, flagged ``"default": True``, is ``Renderer.render(camera, width, height)``
with nothing else given: whatever the renderer does by default (today texture, no skipping, half a
voxel, early termination at 1 - 1/512).

Early termination at 1 - 1/512 drops up to 1/512 of the colour behind every saturated pixel, a
floor that the step cannot lower (on CPU at 32²: mean |d| stops near 2.5e-4 on phantom512 and
9e-5 on engine from a quarter voxel down); the no-ERT sweeps show the step convergence alone, and
their ``fit`` records hold its order against the reference. The reference has an error of its own,
so the errors of the finest sweep step (1/8 voxel, twice the reference step) are good to about
±50% where the error is first order in the step and ±25% where it is second order (see below).
Where a transfer function has kinks between lookup-table entries (the engine's; the CT presets'
points fall on the 1 HU entries), the renderer's table differs from the exact control points by
at most ``h / 4 * sum |slope change|`` per sample (``h``: the entry spacing), part of the error too.
On CUDA, texture sampling interpolates with the hardware's 8-bit fractional weights, so texture
errors can level off where exact ones keep falling; on CPU the two paths compute the same values.

**Analytic cases**, where the exact image is a closed form and the error is absolute. Along a ray
the renderer composites ``a_k = 1 - (1 - alpha(v_k)) ** (step / unit)`` at ``t_k = k * step`` (a
lattice anchored at the eye, or at the image plane for parallel projection), clipped to the box of
voxel centres, so its opacity is exactly ``1 - exp(-step * sum_k kappa(v_k))`` with
``kappa(v) = -ln(1 - alpha(v)) / unit`` per mm: a Riemann sum of the optical depth
``tau = integral kappa dt``, whose exact image is ``colour * (1 - exp(-tau))`` for a constant colour.

* ``analytic-box-parallel`` / ``analytic-box``: a constant 65³ float32 volume, 1 mm spacing, constant
  colour and opacity, ``tau = kappa * L`` with ``L`` the chord of the ray through the box (computed
  in float64 by the reference's slab clipping, :func:`warpvol.reference.clip_rays`). The parallel
  camera looks along +y, so every pixel inside has ``L = (n - 1) * spacing = 64`` mm; the
  perspective one is the first orbit camera.
  Interpolation and the lookup table are exact for a constant field, so what is left is the
  lattice: the ray holds ``floor(t1/s) - ceil(t0/s) + 1`` samples, an effective length
  ``N * s = L + e`` with ``e`` in (-s, s) depending on where the lattice falls on the two faces.
  Expected order **1** in the step: the optical depth jumps at the box faces. (With the parallel
  camera both faces lie on the lattice for every step here, so ``e = s`` exactly: one sample's
  opacity too many, on every pixel.) These records also hold ``lattice_max_abs``: warpvol against
  the lattice count itself, which should be float32 round-off.
* ``analytic-layer``: the linear field ``v = z`` (index units, exact under trilinear interpolation),
  opacity a tent in ``v`` (0 below 20, up to 0.05 per mm at 32, 0 again from 44; control points on
  lookup-table entries, so the table is exact too), constant colour, seen from 60° elevation.
  ``tau = (K(v(t1)) - K(v(t0))) / (dv/dt)`` with ``K`` the closed-form integral of ``kappa`` over
  value (:func:`opacity_depth`). Where the ray crosses the whole layer inside the box (``mean_abs``,
  ``max_abs``, ``psnr``: the pixels where ``kappa`` is 0 at both ends) the integrand is continuous
  with kinks, so the lattice sum converges at order **2**; pixels whose ray is cut inside the layer
  by a side face keep an O(step) jump (``max_abs_all`` over every pixel: order 1).

A sphere is left out on purpose: trilinear interpolation reproduces exactly only fields in
span{1, x, y, z, xy, yz, zx, xyz}, none with a spherical level set, so a voxelised sphere (binary or
distance field) differs from the analytic one by O(h²/R) in position, a step-independent floor that
would hide the step convergence; the lookup table adds a ramp at a hard opacity edge as well.

The steps of the analytic sweep run from 2 to 1/16 voxel (:data:`ANALYTIC_STEPS_VOX`); ``fit``
records hold the least-squares slope of log(error) against log(step) (``order``) next to the
expected one, and the local orders log2(e(s) / e(s/2)).

    python -m bench.bench_error --device cuda:0 --data .bench-data --out bench/results/error
    python -m bench.bench_error --device cpu --small          # smoke test, tiny sizes
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

import warp as wp

import warpvol as wv
from warpvol.metrics import max_abs, mean_abs, metrics, psnr
from warpvol.conventions import DEFAULT_ERT
from warpvol.reference import clip_rays, render_reference

from . import common, scenes
from .timing import time_warpvol

#: Sweep steps, in units of the smallest voxel spacing.
STEPS_VOX = (2.0, 1.0, 0.5, 0.25, 0.125)
#: Reference step, in units of the smallest voxel spacing.
REF_STEP_VOX = 1.0 / 16.0
#: Largest (width, height) of the float64 reference image, and so of the images errors are taken on.
REF_SIZE = (128, 128)
#: Interpolations and skip modes swept.
INTERPOLATIONS = ("texture", "exact")
SKIPS = ("none", "chebyshev")
#: (interpolation, skip) settings swept once more without early ray termination, which otherwise
#: leaves a floor of up to 1/512 per channel where rays saturate.
NO_ERT = (("texture", "none"), ("exact", "none"))
#: Scenes of a full run, and the transfer function each is drawn with.
DEFAULT_SCENES = ("phantom512", "sample128", "engine")
SCENE_TFS = {"phantom512": "ct-skin", "sample128": "ct-skin", "engine": "engine-ramp", "embryo": "embryo-ramp",
             "synthetic1024": "synthetic-ramp"}
#: Steps of the analytic sweep, voxels.
ANALYTIC_STEPS_VOX = (2.0, 1.0, 0.5, 0.25, 0.125, 0.0625)
#: Image size of the analytic cases in a full run (the closed form is NumPy, float64).
ANALYTIC_SIZE = (512, 512)

#: The --small smoke test.
SMALL_SIZE = (32, 32)
SMALL_FRAMES = 3
SMALL_SCENES = ("sample128",)
SMALL_ANALYTIC_SIZE = (48, 48)

#: Work (pixels × samples) above which the float64 lattice sum of the layer case is not evaluated.
LATTICE_BUDGET = 6e8


# ------------------------------------------------------------------------------------------
# Closed forms
# ------------------------------------------------------------------------------------------
def _kappa_of_alpha(alpha, unit: float):
    """Extinction per mm of an opacity ``alpha`` per ``unit`` mm: -ln(1 - alpha) / unit."""
    return -np.log1p(-np.asarray(alpha, dtype=np.float64)) / unit


def kappa(tf: wv.TransferFunction, values) -> np.ndarray:
    """Extinction (per mm) of the transfer function's exact piecewise-linear opacity at ``values``."""
    alpha = np.interp(np.asarray(values, dtype=np.float64), tf.opacity_values, tf.opacities)
    return _kappa_of_alpha(alpha, tf.opacity_unit_distance)


def opacity_depth(tf: wv.TransferFunction, values) -> np.ndarray:
    """``K(v) = integral from v_0 to v of kappa(u) du`` (value units × per mm), in closed form.

    ``kappa(u) = -ln(1 - alpha(u)) / unit`` with ``alpha`` the transfer function's piecewise-linear
    opacity (clamped beyond the end points, as the lookup table is); ``v_0`` is the first opacity
    control point. On a piece from ``p`` where ``alpha`` is linear with slope ``m != 0``, with
    ``y = 1 - alpha``, the integral to ``x`` is ``(H(y(x)) - H(y(p))) / (m unit)``,
    ``H(y) = y ln y - y``; on a flat piece it is ``kappa * (x - p)``. Needs alpha < 1.
    """
    xs = np.asarray(tf.opacity_values, dtype=np.float64)
    al = np.asarray(tf.opacities, dtype=np.float64)
    if np.any(al >= 1.0):
        raise ValueError("opacity_depth needs opacities below 1 (the optical depth is infinite)")
    unit = tf.opacity_unit_distance
    v = np.asarray(values, dtype=np.float64)
    out = np.minimum(v - xs[0], 0.0) * _kappa_of_alpha(al[0], unit)  # below the first point
    for j in range(len(xs) - 1):
        p, q, a0, a1 = xs[j], xs[j + 1], al[j], al[j + 1]
        x = np.clip(v, p, q)
        if a1 == a0:
            out = out + _kappa_of_alpha(a0, unit) * (x - p)
            continue
        m = (a1 - a0) / (q - p)
        y0 = 1.0 - a0
        y = 1.0 - (a0 + m * (x - p))
        out = out + ((y * np.log(y) - y) - (y0 * np.log(y0) - y0)) / (m * unit)
    return out + np.maximum(v - xs[-1], 0.0) * _kappa_of_alpha(al[-1], unit)


def clipped_rays(volume: wv.Volume, camera: wv.Camera, width: int, height: int):
    """The rays clipped to the box of voxel centres, float64: ``(oi, di, t0, t1, hit)``.

    The reference's clipping (:func:`warpvol.reference.clip_rays`): index-space origin and
    direction per pixel (H, W, 3), ``[t0, t1]`` in mm along the unit world direction, ``hit``
    where it is not empty.
    """
    return clip_rays(volume, camera, width, height)


def lattice_counts(t0, t1, hit, step: float):
    """(first lattice index k0, sample count N) of ``t_k = k * step`` inside ``[t0, t1]``."""
    k0 = np.ceil(t0 / step)
    n = np.where(hit, np.floor(t1 / step) - k0 + 1.0, 0.0)
    return k0, np.maximum(n, 0.0)


class AnalyticCase:
    """A volume, transfer function and camera whose exact image is a closed form.

    Subclasses give :meth:`optical_depth` (exact ``tau`` per pixel and the mask of pixels the
    headline errors are taken over) and :meth:`kappa_at` (extinction at index positions).
    """

    name = "analytic"
    expected_order = 1.0
    description = ""

    def __init__(self, volume: wv.Volume, tf: wv.TransferFunction, camera: wv.Camera, color):
        self.volume, self.tf, self.camera = volume, tf, camera
        self.color = np.asarray(color, dtype=np.float64)

    def optical_depth(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def kappa_at(self, p: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def image(self, tau) -> np.ndarray:
        """(H, W, 3) RGB on black of optical depth ``tau``: ``colour * (1 - exp(-tau))``."""
        return (self.color * -np.expm1(-np.asarray(tau))[..., None]).astype(np.float64)

    def exact(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """(exact RGB (H, W, 3), evaluation mask (H, W))."""
        tau, mask = self.optical_depth(width, height)
        return self.image(tau), mask

    def lattice_depth(self, width: int, height: int, step: float) -> np.ndarray | None:
        """``step * sum_k kappa(p(t_k))`` over the renderer's lattice, float64; None when too costly."""
        oi, di, t0, t1, hit = clipped_rays(self.volume, self.camera, width, height)
        k0, n = lattice_counts(t0, t1, hit, step)
        nmax = int(n.max()) if n.size else 0
        if width * height * nmax > LATTICE_BUDGET:
            return None
        tau = np.zeros((height, width))
        for k in range(nmax):
            inside = k < n
            t = (k0 + k) * step
            p = oi + di * t[..., None]
            tau += np.where(inside, self.kappa_at(p), 0.0)
        return tau * step


class BoxCase(AnalyticCase):
    """Constant volume and transfer function: ``tau = kappa * chord``; expected order 1."""

    expected_order = 1.0

    def __init__(self, n: int = 65, spacing: float = 1.0, *, color=(1.0, 0.7, 0.4), alpha: float = 0.06,
                 unit: float = 2.0, parallel: bool = True):
        vol = wv.Volume(np.full((n, n, n), 0.5, dtype=np.float32), spacing=(spacing,) * 3)
        tf = wv.TransferFunction([(0.0, color), (1.0, color)], [(0.0, alpha), (1.0, alpha)],
                                 opacity_unit_distance=unit, name="constant")
        if parallel:
            c = vol.center
            # The image plane 100 mm before the y = 0 face: both faces on the lattice of every step 2^-k.
            cam = wv.Camera(position=(c[0], -100.0, c[2]), focal_point=tuple(c), view_up=(0.0, 0.0, 1.0),
                            parallel_projection=True, parallel_scale=0.625 * float(vol.extent_mm[2]))
            self.name = "analytic-box-parallel"
        else:
            cam = common.orbit(vol, 1)[0]
            self.name = "analytic-box"
        super().__init__(vol, tf, cam, color)
        self.kappa = float(_kappa_of_alpha(alpha, unit))
        self.description = (f"{n}^3 constant, {spacing:g} mm, alpha {alpha:g} per {unit:g} mm, "
                            f"{'parallel along +y' if parallel else 'orbit camera'}")

    def optical_depth(self, width, height):
        _, _, t0, t1, hit = clipped_rays(self.volume, self.camera, width, height)
        tau = np.where(hit, self.kappa * (t1 - t0), 0.0)
        return tau, np.ones((height, width), dtype=bool)

    def kappa_at(self, p):
        return np.full(p.shape[:-1], self.kappa)

    def lattice_depth(self, width, height, step):
        _, _, t0, t1, hit = clipped_rays(self.volume, self.camera, width, height)
        _, n = lattice_counts(t0, t1, hit, step)
        return self.kappa * n * step


class LayerCase(AnalyticCase):
    """Linear field v = z with a tent of opacity in v: continuous extinction, expected order 2."""

    name = "analytic-layer"
    expected_order = 2.0

    def __init__(self, n: int = 64, *, color=(0.4, 0.8, 1.0), tent=(20.0, 32.0, 44.0), peak: float = 0.05,
                 unit: float = 1.0, elevation: float = 60.0):
        z = np.arange(n, dtype=np.float32)
        data = np.broadcast_to(z[:, None, None], (n, n, n)).copy()
        vol = wv.Volume(data, spacing=(1.0, 1.0, 1.0))
        va, vm, vb = tent
        top = float(n - 1)
        # Control points at integers over [0, n - 1]: with n = 64 every one sits on a LUT entry
        # (entry i at i * 63 / 4095 = i / 65), so the table is exact.
        tf = wv.TransferFunction([(0.0, color), (top, color)],
                                 [(0.0, 0.0), (va, 0.0), (vm, peak), (vb, 0.0), (top, 0.0)],
                                 opacity_unit_distance=unit, name="tent")
        cam = wv.Camera.orbit(vol, azimuth=common.AZIMUTH0, elevation=elevation)
        super().__init__(vol, tf, cam, color)
        self.description = (f"{n}^3 v = z, tent opacity {va:g}/{vm:g}/{vb:g} peak {peak:g} per {unit:g} mm, "
                            f"orbit camera at {elevation:g} deg")

    def optical_depth(self, width, height):
        """Exact tau, and the pixels whose ray crosses the whole layer inside the box."""
        oi, di, t0, t1, hit = clipped_rays(self.volume, self.camera, width, height)
        v0 = oi[..., 2] + di[..., 2] * t0
        v1 = oi[..., 2] + di[..., 2] * t1
        dv = di[..., 2]
        flat = np.abs(dv) < 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = (opacity_depth(self.tf, v1) - opacity_depth(self.tf, v0)) / dv
        tau = np.where(flat, kappa(self.tf, v0) * (t1 - t0), tau)
        tau = np.where(hit, tau, 0.0)
        clean = hit & (kappa(self.tf, v0) == 0.0) & (kappa(self.tf, v1) == 0.0) & (tau > 0.0)
        return tau, clean

    def kappa_at(self, p):
        return kappa(self.tf, p[..., 2])


def analytic_cases() -> list[AnalyticCase]:
    """The analytic cases of a run: box (parallel and perspective) and layer."""
    return [BoxCase(parallel=True), BoxCase(parallel=False), LayerCase()]


def fit_order(steps, errors) -> dict:
    """Least-squares slope of log(error) on log(step): ``{"order", "local_orders", "n"}``.

    Non-positive or non-finite errors are left out; ``order`` is NaN with fewer than two points.
    ``local_orders[i]`` is ``log(e_i / e_{i+1}) / log(s_i / s_{i+1})`` for successive steps.
    """
    s = np.asarray(steps, dtype=np.float64)
    e = np.asarray([np.nan if x is None else x for x in errors], dtype=np.float64)
    ok = np.isfinite(e) & (e > 0) & np.isfinite(s) & (s > 0)
    local = [float(np.log(e[i] / e[i + 1]) / np.log(s[i] / s[i + 1])) if ok[i] and ok[i + 1] else None
             for i in range(len(s) - 1)]
    if ok.sum() < 2:
        return {"order": math.nan, "local_orders": local, "n": int(ok.sum())}
    slope = np.polyfit(np.log(s[ok]), np.log(e[ok]), 1)[0]
    return {"order": float(slope), "local_orders": local, "n": int(ok.sum())}


def _masked(rgb, exact, mask) -> dict:
    if not mask.any():
        return {"mean_abs": math.nan, "max_abs": math.nan, "psnr": math.nan}
    a, b = rgb[mask], exact[mask]
    return {"mean_abs": mean_abs(a, b), "max_abs": max_abs(a, b), "psnr": psnr(a, b)}


def run_analytic(case: AnalyticCase, device=None, size=ANALYTIC_SIZE, steps_vox=ANALYTIC_STEPS_VOX,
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
            rgb = common.rgb(rgba).astype(np.float64)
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


# ------------------------------------------------------------------------------------------
# Scenes
# ------------------------------------------------------------------------------------------
def _stats(renderer, camera, kw) -> dict:
    renderer.render(camera, stats=True, **kw)
    s = renderer.stats
    return dict(mean_samples=s.mean_samples, mean_steps=s.mean_steps, mean_lookups=s.mean_lookups)


def run_scene(name: str, data_dir=None, device=None, size=(1024, 1024), frames: int = 20, *, tf_name=None,
              steps_vox=STEPS_VOX, interpolations=INTERPOLATIONS, skips=SKIPS, no_ert=NO_ERT,
              ref_step_vox=REF_STEP_VOX, ref_size=REF_SIZE, early_termination=DEFAULT_ERT, stats: bool = True,
              log=print) -> list[dict]:
    """Reference, default, sweep and fit records of one scene (arguments as :func:`run`)."""
    device = str(wp.get_device(device))
    width, height = size
    rw, rh = min(width, ref_size[0]), min(height, ref_size[1])
    t0 = time.perf_counter()
    vol, tfs = scenes.load_scene(name, data_dir)
    load_s = time.perf_counter() - t0
    tf_name = tf_name or SCENE_TFS.get(name) or next(iter(tfs))
    tf = tfs[tf_name]
    h = float(np.min(vol.spacing))
    cams = common.orbit(vol, frames)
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
        img = common.rgb(renderer.render(cams[0], **dict(kw, width=rw, height=rh)))  # at the reference's size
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
    settings = [(i, s, early_termination) for i in interpolations for s in skips]
    settings += [(i, s, None) for i, s in no_ert if (i, s, None) not in settings]
    for interp, skip, ert in settings:
        group = []
        for sv in steps_vox:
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


def run(device=None, data_dir=None, size=(1024, 1024), frames: int = 20, *, scene_names=DEFAULT_SCENES,
        steps_vox=STEPS_VOX, interpolations=INTERPOLATIONS, skips=SKIPS, no_ert=NO_ERT, ref_step_vox=REF_STEP_VOX,
        ref_size=REF_SIZE, early_termination=DEFAULT_ERT, stats: bool = True, analytic: bool = True,
        analytic_size=ANALYTIC_SIZE, analytic_steps_vox=ANALYTIC_STEPS_VOX, tfs: dict | None = None,
        log=print) -> list[dict]:
    """Error against run time for every scene and setting, then the analytic cases; JSON-ready records.

    Args:
        device: Warp device (``"cuda:0"``, ``"cpu"``).
        data_dir: Folder with the scene files (:func:`bench.scenes.load_scene`).
        size: (width, height) of the sweep's timings.
        frames: Orbit cameras per timing (medians over these; ≥ 20 for real runs).
        scene_names: Scenes to sweep (:data:`bench.scenes.SCENES`).
        steps_vox: Steps swept, in units of the smallest voxel spacing.
        interpolations, skips: The settings swept (with ``early_termination``).
        no_ert: (interpolation, skip) pairs swept again with no early termination; their
            convergence against the reference is fitted (``fit`` records, no expected order).
        ref_step_vox: Step of the reference image, voxels.
        ref_size: Largest (width, height) of the float64 reference image; errors are measured on
            images of ``min(size, ref_size)``.
        early_termination: Early ray termination of the sweep (the reference has none).
        stats: Also count samples per ray (one ``stats=True`` render per setting).
        analytic: Run the analytic cases; ``analytic_size`` and ``analytic_steps_vox`` set them up.
        tfs: ``{scene: tf_name}`` overriding :data:`SCENE_TFS`.
        log: Called with one line per record (``None`` for silence).

    Records have ``kind`` "reference", "sweep" (one per setting, and the renderer-default one with
    ``default`` True), "analytic" (one per case, interpolation and step) and "fit".
    """
    device = str(wp.get_device(device))
    tfs = dict(SCENE_TFS, **(tfs or {}))
    records = []
    for name in scene_names:
        records += run_scene(name, data_dir, device, size, frames, tf_name=tfs.get(name), steps_vox=steps_vox,
                             interpolations=interpolations, skips=skips, no_ert=no_ert, ref_step_vox=ref_step_vox,
                             ref_size=ref_size, early_termination=early_termination, stats=stats, log=log)
    if analytic:
        for case in analytic_cases():
            records += run_analytic(case, device, analytic_size, analytic_steps_vox, interpolations, log=log)
    return records


COLUMNS = ["scene", "interpolation", "skip", "step_vox", "early_termination", "default", "kernel_ms", "ms",
           "mean_samples", "mean_abs", "max_abs", "psnr"]
FIT_COLUMNS = ["scene", "interpolation", "skip", "metric", "order", "expected_order"]


def main(argv=None) -> int:
    p = common.arg_parser(__doc__, "bench/results/error", scenes.SCENES)
    p.add_argument("--no-analytic", action="store_true", help="leave out the analytic cases")
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    if args.small:
        size, frames, names, asize = SMALL_SIZE, args.frames or SMALL_FRAMES, SMALL_SCENES, SMALL_ANALYTIC_SIZE
    else:
        size, frames, names, asize = (1024, 1024), args.frames or 20, DEFAULT_SCENES, ANALYTIC_SIZE
    if args.scenes is not None:
        names = tuple(args.scenes)
    t0 = time.perf_counter()
    records = run(args.device, args.data, size, frames, scene_names=names, analytic=not args.no_analytic,
                  analytic_size=asize)
    out = Path(args.out)
    meta = dict(common.environment(args.device), small=args.small, frames=frames, size=list(size),
                analytic_size=list(asize), steps_vox=list(STEPS_VOX), ref_step_vox=REF_STEP_VOX,
                ref_size=list(REF_SIZE), reference="warpvol.reference.render_reference (float64 NumPy)",
                analytic_steps_vox=list(ANALYTIC_STEPS_VOX), early_termination=DEFAULT_ERT,
                run_s=time.perf_counter() - t0)
    path = common.write_json(out / "bench_error.json", records, meta=meta)
    print(common.table([r for r in records if r["kind"] in ("sweep", "analytic")], COLUMNS))
    fits = [r for r in records if r["kind"] == "fit"]
    if fits:
        print()
        print(common.table(fits, FIT_COLUMNS))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
