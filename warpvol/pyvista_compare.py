"""Side-by-side comparison with PyVista (VTK's GPU ray caster): same scene, images, metrics, timings.

:func:`compare` renders one scene with warpvol and with ``pyvista.Plotter.add_volume(mapper="gpu")``
and reports PSNR / SSIM / mean and max absolute difference (:mod:`warpvol.metrics`) and the median
frame times of both. :class:`PyVistaRenderer` keeps a PyVista plotter alive for many frames;
:func:`pyvista_render` is the one-shot form. Both take a :class:`~warpvol.RenderSettings` (or its
field names as keywords), so the two renderers are set up from one object.

Making PyVista draw *the same* scene means overriding several of its defaults; each one, what the
harness does about it, and what still differs by construction is described in ``docs/pyvista.md``.
The detailed benchmark timing (CUDA events, host/launch/copy breakdown) is in ``bench/timing.py``;
:func:`compare` only times whole frames on the host clock.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera, orbit_cameras
from .image import composite, to_uint8
from .metrics import median, metrics
from .modes.registry import BLEND_MODES
from .renderer import Renderer, resolve_transfer_function
from .settings import RenderSettings
from .transfer import TransferFunction
from .volume import Volume

__all__ = [
    "ComparisonResult",
    "PyVistaRenderer",
    "apply_camera",
    "compare",
    "pyvista_blendings",
    "pyvista_render",
]


def pyvista_blendings(same_only: bool = False) -> tuple[str, ...]:
    """Registered blendings the harness can ask VTK for (a ``BlendMode.pyvista``); with
    ``same_only``, those whose VTK counterpart means the same (``BlendMode.pyvista_same``)."""
    return tuple(name for name, m in BLEND_MODES.items()
                 if m.pyvista is not None and (m.pyvista_same or not same_only))


def __getattr__(name):
    if name == "PYVISTA_BLENDINGS":  # a constant before 0.3; new modes register their own mapping
        return pyvista_blendings()
    raise AttributeError(f"module 'warpvol.pyvista_compare' has no attribute {name!r}")


def _import_pyvista():
    try:
        import pyvista as pv  # noqa: PLC0415
    except ImportError as e:  # pragma: no cover - exercised only without pyvista
        raise ImportError("warpvol.pyvista_compare needs PyVista (pip install pyvista)") from e
    return pv


def apply_camera(plotter, camera: Camera) -> None:
    """Set ``plotter``'s camera to ``camera`` exactly: :meth:`warpvol.Camera.apply_to`."""
    camera.apply_to(plotter)


def _affine_to_mapper_range(volume: Volume, grid_scalars: np.ndarray):
    """The map data value → value the mapper sees, when PyVista rescaled the scalars (trap d)."""
    lo, hi = volume.value_range
    glo, ghi = float(np.nanmin(grid_scalars)), float(np.nanmax(grid_scalars))
    if np.isclose(glo, lo) and np.isclose(ghi, hi) and grid_scalars.dtype == volume.dtype:
        return None
    if hi <= lo:
        return None
    scale = (ghi - glo) / (hi - lo)
    return lambda v: glo + (np.asarray(v, dtype=np.float64) - lo) * scale


class PyVistaRenderer:
    """A live off-screen ``pyvista.Plotter`` drawing ``volume`` with warpvol's transfer function.

    Args:
        volume: The :class:`~warpvol.Volume`.
        tf: :class:`~warpvol.TransferFunction` or preset name (resolved as the Renderer does).
        settings: The :class:`~warpvol.RenderSettings` to match; the defaults when omitted. Used:
            ``width``, ``height``, ``blending`` (one of :func:`pyvista_blendings`), ``step``
            (warpvol's default when None), ``shade``, ``lighting``, ``isovalue``, ``background``
            (black when None).
        **kwargs: Setting fields (and the flat lighting names ``ambient``, ``diffuse``,
            ``specular``, ``specular_power``) applied to ``settings``.

    ``render(camera)`` returns (H, W, 3) float32 RGB in 0–1 (the 8-bit screenshot / 255).
    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, volume: Volume, tf=None, settings: RenderSettings | None = None, **kwargs):
        pv = _import_pyvista()
        s = RenderSettings.from_kwargs(settings, **kwargs)
        vtk_blend = s.mode.pyvista
        if vtk_blend is None:
            raise ValueError(f"blending {s.blending!r} has no VTK counterpart; PyVista draws "
                             f"{', '.join(pyvista_blendings())}")
        self.settings = s
        self.volume = volume
        self.tf = resolve_transfer_function(volume, tf)
        self.width, self.height = s.width, s.height
        self.blending = s.blending
        self.step = s.step_for(volume.spacing)

        self.plotter = pv.Plotter(off_screen=True, window_size=(self.width, self.height), lighting="none")
        self.plotter.disable_anti_aliasing()
        self.plotter.set_background(s.background if s.background is not None else (0.0, 0.0, 0.0))
        self.plotter.add_light(pv.Light(light_type="headlight"))
        self.actor = self.plotter.add_volume(volume.to_pyvista(), mapper="gpu",
                                             blending="composite" if vtk_blend == "isosurface" else vtk_blend,
                                             show_scalar_bar=False, reset_camera=False, render=False)
        mapper = self.actor.mapper
        self.mapper = mapper
        if vtk_blend == "isosurface":
            mapper.SetBlendModeToIsoSurface()
        mapper.SetAutoAdjustSampleDistances(False)
        if hasattr(mapper, "SetInteractiveAdjustSampleDistances"):
            mapper.SetInteractiveAdjustSampleDistances(False)
        mapper.SetLockSampleDistanceToInputSpacing(False)
        mapper.SetSampleDistance(self.step)
        mapper.SetImageSampleDistance(1.0)
        mapper.SetUseJittering(False)

        grid_scalars = np.asarray(mapper.dataset.active_scalars)
        self.value_map = _affine_to_mapper_range(volume, grid_scalars)
        self.prop = self._make_property(s)
        self.actor.SetProperty(self.prop)
        self._first = True

    def _make_property(self, s: RenderSettings):
        import vtk  # noqa: PLC0415  (comes with pyvista)

        tf: TransferFunction = self.tf
        fmap = self.value_map or (lambda v: np.asarray(v, dtype=np.float64))
        ctf = vtk.vtkColorTransferFunction()
        ctf.SetColorSpaceToRGB()
        ctf.SetClamping(True)
        for v, rgb in zip(fmap(tf.color_values), tf.colors):
            ctf.AddRGBPoint(float(v), *map(float, rgb))
        otf = vtk.vtkPiecewiseFunction()
        otf.SetClamping(True)
        for v, a in zip(fmap(tf.opacity_values), tf.opacities):
            otf.AddPoint(float(v), float(a))
        prop = vtk.vtkVolumeProperty()
        prop.SetColor(ctf)
        prop.SetScalarOpacity(otf)
        prop.SetScalarOpacityUnitDistance(tf.opacity_unit_distance)
        prop.SetInterpolationTypeToLinear()
        prop.SetIndependentComponents(True)
        prop.SetShade(bool(s.resolved_shade))
        light = s.lighting  # VTK's material defaults equal warpvol's, but set all four explicitly
        prop.SetAmbient(float(light.ambient))
        prop.SetDiffuse(float(light.diffuse))
        prop.SetSpecular(float(light.specular))
        prop.SetSpecularPower(float(light.specular_power))
        if s.mode.pyvista == "isosurface":
            iso = prop.GetIsoSurfaceValues()
            for i, v in enumerate(np.atleast_1d(fmap(np.asarray(s.isovalue)))):
                iso.SetValue(i, float(v))
        return prop

    # -- frames -----------------------------------------------------------------------------
    def _set_camera(self, camera: Camera) -> None:
        apply_camera(self.plotter, camera)

    def _frame(self) -> np.ndarray:
        if self._first:
            img = self.plotter.screenshot(return_img=True)  # first render (camera already marked set)
            self._first = False
        else:
            self.plotter.render()
            img = self.plotter.screenshot(return_img=True)
        return img

    def render(self, camera: Camera) -> np.ndarray:
        """One frame: (H, W, 3) float32 RGB in 0–1 on the background; row 0 is the top."""
        self._set_camera(camera)
        return self._frame()[..., :3].astype(np.float32) / 255.0

    def time(self, cameras, warmup: int = 1) -> list[float]:
        """Milliseconds per frame (render + 8-bit read-back) for each camera, after ``warmup`` frames."""
        cameras = list(cameras)
        for cam in cameras[:1] * int(warmup):
            self._set_camera(cam)
            self._frame()
        out = []
        for cam in cameras:
            self._set_camera(cam)
            t0 = time.perf_counter()
            self._frame()
            out.append((time.perf_counter() - t0) * 1e3)
        return out

    def close(self) -> None:
        if self.plotter is not None:
            self.plotter.close()
            self.plotter = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def pyvista_render(volume: Volume, tf, camera: Camera, settings: RenderSettings | None = None, *,
                   time_frames: int = 0, **kwargs):
    """Render one frame with PyVista's GPU ray caster, configured as warpvol would draw it.

    Arguments as :class:`PyVistaRenderer`. Returns (H, W, 3) float32 RGB in 0–1, or, with
    ``time_frames`` > 0, ``(image, ms)`` where ``ms`` lists the per-frame times (render + read-back)
    over :func:`warpvol.orbit_cameras` ``(volume, time_frames)`` after one warm-up frame.
    """
    with PyVistaRenderer(volume, tf, settings, **kwargs) as r:
        image = r.render(camera)
        if time_frames and time_frames > 0:
            return image, r.time(orbit_cameras(volume, int(time_frames)))
        return image


@dataclass
class ComparisonResult:
    """What :func:`compare` measured.

    Attributes:
        warpvol_image, pyvista_image: (H, W, 3) float32 RGB in 0–1 on black, for the given camera.
        metrics: ``psnr`` (dB), ``ssim``, ``mean_abs``, ``max_abs`` of warpvol vs PyVista.
        warpvol_ms: Median ms per frame of ``Renderer.render`` (kernel + copy to host).
        warpvol_kernel_ms: Median ms of ``render_device`` + device synchronisation.
        pyvista_ms: Median ms per frame of PyVista render + screenshot.
        *_ms_all: The per-frame times the medians come from (one per orbit camera).
        settings: The :class:`~warpvol.RenderSettings` fields (``dataclasses.asdict``), with\n            ``step_mm``, ``device``, ``frames`` and ``tf`` added.
    """

    warpvol_image: np.ndarray
    pyvista_image: np.ndarray
    metrics: dict
    warpvol_ms: float | None = None
    warpvol_kernel_ms: float | None = None
    pyvista_ms: float | None = None
    warpvol_ms_all: list = field(default_factory=list)
    warpvol_kernel_ms_all: list = field(default_factory=list)
    pyvista_ms_all: list = field(default_factory=list)
    settings: dict = field(default_factory=dict)

    @property
    def speedup(self) -> float | None:
        """PyVista ms / warpvol ms (both including the read-back)."""
        if not self.warpvol_ms or self.pyvista_ms is None:
            return None
        return self.pyvista_ms / self.warpvol_ms

    def side_by_side(self, path, gain: float = 4.0) -> Path:
        """Write a PNG: [warpvol | PyVista | |difference| × gain]; returns the path."""
        from PIL import Image  # noqa: PLC0415

        diff = np.clip(np.abs(self.warpvol_image - self.pyvista_image) * gain, 0.0, 1.0)
        h = self.warpvol_image.shape[0]
        gap = np.full((h, 4, 3), 0.5, dtype=np.float32)
        strip = np.concatenate([self.warpvol_image, gap, self.pyvista_image, gap, diff], axis=1)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(to_uint8(strip), mode="RGB").save(path)
        return path

    def summary(self) -> str:
        m = self.metrics
        parts = [f"PSNR {m['psnr']:.2f} dB", f"SSIM {m['ssim']:.4f}", f"mean|d| {m['mean_abs']:.4f}",
                 f"max|d| {m['max_abs']:.3f}"]
        if self.warpvol_ms is not None:
            parts.append(f"warpvol {self.warpvol_ms:.2f} ms (kernel {self.warpvol_kernel_ms:.2f})")
        if self.pyvista_ms is not None:
            parts.append(f"pyvista {self.pyvista_ms:.2f} ms")
        return ", ".join(parts)


def _frame_times(renderer: Renderer, cameras, s: RenderSettings) -> tuple[list, list]:
    """Host-clock ms per camera of ``render`` (with the copy) and of ``render_device`` + sync.

    One warm-up frame first (kernel build, skip maps). The benchmarks use ``bench.timing`` instead,
    which also records CUDA-event GPU time and a host / launch / copy breakdown.
    """
    import warp as wp  # noqa: PLC0415

    dev = renderer.device
    out = renderer.render_device(cameras[0], s).image
    wp.synchronize_device(dev)
    kernel, full = [], []
    for cam in cameras:
        t0 = time.perf_counter()
        renderer.render_device(cam, s, out=out)
        wp.synchronize_device(dev)
        kernel.append((time.perf_counter() - t0) * 1e3)
    for cam in cameras:
        t0 = time.perf_counter()
        renderer.render(cam, s)
        full.append((time.perf_counter() - t0) * 1e3)
    return full, kernel


def compare(volume: Volume, tf=None, camera: Camera | None = None, settings: RenderSettings | None = None, *,
            device=None, frames: int = 20, **kwargs) -> ComparisonResult:
    """Render ``volume`` with warpvol and with PyVista, compare the images and time both.

    Args:
        volume: The :class:`~warpvol.Volume`.
        tf: :class:`~warpvol.TransferFunction` or preset name; the modality's default when omitted.
        camera: A :class:`~warpvol.Camera`; ``Camera.orbit(volume)`` when omitted. The images and
            metrics are for this camera.
        settings: :class:`~warpvol.RenderSettings` for both renderers (a blending of
            ``pyvista_blendings(same_only=True)``: the others render but differ by definition).
            When omitted, the defaults with ``skip="none"``.
        device: Warp device for warpvol.
        frames: Timing frames: median over :func:`warpvol.orbit_cameras` ``(volume, frames)``
            after one warm-up frame; 0 skips timing.
        **kwargs: Setting fields applied to ``settings`` (``width``, ``height``, ``step``,
            ``interpolation``, ``skip``, ``shade``, ``ambient``, ..., ``isovalue``).
    """
    import dataclasses  # noqa: PLC0415

    camera = Camera.orbit(volume) if camera is None else camera
    tf = resolve_transfer_function(volume, tf)
    if settings is None:
        kwargs.setdefault("skip", "none")  # the plain march is what PyVista does
    s = RenderSettings.from_kwargs(settings, **kwargs)
    s = s.replace(step=s.step_for(volume.spacing), pixel="float32", stats=False, depth=False)
    renderer = Renderer(volume, tf, device=device, settings=s)
    warp_img = composite(renderer.render(camera))

    cams = orbit_cameras(volume, frames) if frames and frames > 0 else []
    full, kernel = _frame_times(renderer, cams, s) if cams else ([], [])
    with PyVistaRenderer(volume, tf, s) as pvr:
        pv_img = pvr.render(camera)
        pv_ms = pvr.time(cams) if cams else []

    info = dict(dataclasses.asdict(s), step_mm=s.step, device=str(renderer.device), frames=len(cams), tf=tf.name)
    return ComparisonResult(
        warpvol_image=warp_img.astype(np.float32),
        pyvista_image=pv_img,
        metrics=metrics(warp_img, pv_img),
        warpvol_ms=median(full),
        warpvol_kernel_ms=median(kernel),
        pyvista_ms=median(pv_ms),
        warpvol_ms_all=full,
        warpvol_kernel_ms_all=kernel,
        pyvista_ms_all=pv_ms,
        settings=info,
    )
