"""Closed-form scenes: a volume, transfer function and camera whose exact image is known.

Along a ray the renderer composites ``a_k = 1 - (1 - alpha(v_k)) ** (step / unit)`` at
``t_k = k * step`` (a lattice anchored at the eye, or at the image plane for parallel projection),
clipped to the box of voxel centres, so its opacity is exactly ``1 - exp(-step * sum_k kappa(v_k))``
with ``kappa(v) = -ln(1 - alpha(v)) / unit`` per mm: a Riemann sum of the optical depth
``tau = integral kappa dt``, whose exact image is ``colour * (1 - exp(-tau))`` for a constant colour.

* :class:`BoxCase` (``analytic-box-parallel`` / ``analytic-box``): a constant 65³ float32 volume,
  1 mm spacing, constant colour and opacity, ``tau = kappa * L`` with ``L`` the chord of the ray
  through the box (float64, the reference's slab clipping :func:`warpvol.reference.clip_rays`).
  The parallel camera looks along +y, so every pixel inside has ``L = 64`` mm; the perspective one
  is the benchmarks' first orbit camera. Interpolation and the lookup table are exact for a
  constant field, so what is left is the lattice: ``N * s = L + e`` with ``e`` in (-s, s). Expected
  order **1** in the step (the optical depth jumps at the faces); with the parallel camera both
  faces lie on the lattice for every step 2^-k, so ``e = s`` exactly: one sample's opacity too many.
* :class:`LayerCase` (``analytic-layer``): the linear field ``v = z`` (exact under trilinear
  interpolation), opacity a tent in ``v`` (0 below 20, 0.05 per mm at 32, 0 from 44; control
  points on lookup-table entries), constant colour, seen from 60° elevation.
  ``tau = (K(v(t1)) - K(v(t0))) / (dv/dt)`` with ``K`` the closed-form integral of ``kappa``
  (:func:`opacity_depth`). Where the ray crosses the whole layer inside the box the integrand is
  continuous with kinks: order **2**; rays cut inside the layer by a side face keep an O(step)
  jump (order 1 over every pixel).

A sphere is left out on purpose: trilinear interpolation reproduces exactly only fields in
span{1, x, y, z, xy, yz, zx, xyz}, so a voxelised sphere differs from the analytic one by
O(h²/R), a step-independent floor that would hide the step convergence.

Used by ``tests/test_analytic.py`` and ``bench/bench_error.py``; :func:`fit_order` fits the
convergence orders. NumPy float64, sharing no code with the kernels.
"""

from __future__ import annotations

import math

import numpy as np

from .camera import Camera, orbit_cameras
from .reference import clip_rays
from .transfer import TransferFunction
from .volume import Volume

#: Azimuth (degrees) of the perspective cameras: the benchmarks' first orbit camera (bench.timing).
AZIMUTH = 30.0
#: Work (pixels × samples) above which the float64 lattice sum of the layer case is not evaluated.
LATTICE_BUDGET = 6e8


def _kappa_of_alpha(alpha, unit: float):
    """Extinction per mm of an opacity ``alpha`` per ``unit`` mm: -ln(1 - alpha) / unit."""
    return -np.log1p(-np.asarray(alpha, dtype=np.float64)) / unit


def kappa(tf: TransferFunction, values) -> np.ndarray:
    """Extinction (per mm) of the transfer function's exact piecewise-linear opacity at ``values``."""
    alpha = np.interp(np.asarray(values, dtype=np.float64), tf.opacity_values, tf.opacities)
    return _kappa_of_alpha(alpha, tf.opacity_unit_distance)


def opacity_depth(tf: TransferFunction, values) -> np.ndarray:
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


def clipped_rays(volume: Volume, camera: Camera, width: int, height: int):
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

    def __init__(self, volume: Volume, tf: TransferFunction, camera: Camera, color):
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
        vol = Volume(np.full((n, n, n), 0.5, dtype=np.float32), spacing=(spacing,) * 3)
        tf = TransferFunction([(0.0, color), (1.0, color)], [(0.0, alpha), (1.0, alpha)],
                                 opacity_unit_distance=unit, name="constant")
        if parallel:
            c = vol.center
            # The image plane 100 mm before the y = 0 face: both faces on the lattice of every step 2^-k.
            cam = Camera(position=(c[0], -100.0, c[2]), focal_point=tuple(c), view_up=(0.0, 0.0, 1.0),
                            parallel_projection=True, parallel_scale=0.625 * float(vol.extent_mm[2]))
            self.name = "analytic-box-parallel"
        else:
            cam = orbit_cameras(vol, 1, azimuth=AZIMUTH, elevation=15.0)[0]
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
        vol = Volume(data, spacing=(1.0, 1.0, 1.0))
        va, vm, vb = tent
        top = float(n - 1)
        # Control points at integers over [0, n - 1]: with n = 64 every one sits on a LUT entry
        # (entry i at i * 63 / 4095 = i / 65), so the table is exact.
        tf = TransferFunction([(0.0, color), (top, color)],
                                 [(0.0, 0.0), (va, 0.0), (vm, peak), (vb, 0.0), (top, 0.0)],
                                 opacity_unit_distance=unit, name="tent")
        cam = Camera.orbit(vol, azimuth=AZIMUTH, elevation=elevation)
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
