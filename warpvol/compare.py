"""Side-by-side comparison with PyVista (VTK's GPU ray caster): same scene, images, metrics, timings.

:func:`compare` renders one scene with warpvol and with ``pyvista.Plotter.add_volume(mapper="gpu")``
and reports PSNR / SSIM / mean and max absolute difference and the median frame times of both.
:class:`PyVistaRenderer` keeps a PyVista plotter alive for many frames; :func:`pyvista_render` is
the one-shot form. The metric functions (:func:`psnr`, :func:`ssim`, :func:`mean_abs`,
:func:`max_abs`) take (H, W, C) or (H, W) float images in 0–1.

Making PyVista draw *the same* scene takes more than passing the same arguments to
``add_volume``: its defaults differ from warpvol's in several places that change the picture. Each
one and what this module does about it is listed in :data:`PYVISTA_TRAPS` (checked against
PyVista 0.49 / VTK 9.7; ``pyvista/plotting/plotter.py``, ``lookup_table.py``, ``tools.py``,
``mapper.py`` and VTK's ``vtkVolumeShaderComposer.h`` / ``vtkOpenGLVolumeOpacityTable.cxx``).
In short: the harness hands VTK our control points directly (a fresh ``vtkVolumeProperty`` with a
``vtkColorTransferFunction`` and a ``vtkPiecewiseFunction``), turns on linear interpolation, sets
the opacity unit distance, fixes the sample distance, uses one headlight, no MSAA, no scalar bar,
and sets the camera exactly after the volume is added (:func:`apply_camera`; never
``reset_camera``).

What still differs by construction, and so bounds the agreement (see ``tests/test_compare.py``):

* Sample placement: VTK starts each ray one step inside the box of voxel centres (where the ray
  enters the proxy box) and steps from there; warpvol uses a lattice anchored at the eye. Both
  integrate the same smooth field; the difference is O(step) near the box faces.
* Early ray termination: VTK stops at opacity 1 − 1/255, warpvol at 1 − 1/512.
* Transfer-function tables: VTK bakes ≥ 1024 entries over the *data* range (texel-centred, so up
  to half an entry of shift); warpvol 4096 entries over the transfer-function domain.
* Shading: VTK's headlight model is Phong, ``ks · max(r·v, 0)^p`` with ``r`` the reflected light
  vector, and a flat (zero-gradient) sample gets only ``ka · colour``; the lit colour is clamped
  to [0, 1] per sample. warpvol uses Blinn-Phong ``ks · |n·h|^p`` and ``(ka + kd) · colour`` for
  flat samples. Diffuse and ambient terms agree; highlights do not.
* ``average`` and ``additive`` blending mean different things (VTK: opacity-weighted normalised
  scalar, grey; warpvol: see :meth:`warpvol.Renderer.render`); compare ``composite``,
  ``maximum`` and ``minimum`` only.
* 8-bit read-back: PyVista's image is quantised to 1/255.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .camera import Camera, _rotate
from .image import composite, to_uint8
from .renderer import Renderer, resolve_transfer_function
from .transfer import TransferFunction
from .volume import Volume

__all__ = [
    "PYVISTA_BLENDINGS",
    "PYVISTA_TRAPS",
    "ComparisonResult",
    "PyVistaRenderer",
    "apply_camera",
    "compare",
    "max_abs",
    "mean_abs",
    "metrics",
    "orbit_cameras",
    "psnr",
    "pyvista_render",
    "ssim",
    "time_warpvol",
]

#: Blendings the harness can ask VTK for; only composite / maximum / minimum mean the same in both.
PYVISTA_BLENDINGS = ("composite", "maximum", "minimum", "average", "additive", "isosurface")

#: Every default of PyVista's volume path that would make its picture differ from warpvol's for the
#: same nominal scene, and how :class:`PyVistaRenderer` handles it.
PYVISTA_TRAPS = (
    # (a)
    "Opacity arrays are 0-255, not 0-1: add_volume builds a 256-entry pyvista.LookupTable whose table "
    "is uint8. LookupTable.apply_opacity writes an opacity array of exactly n_colors values straight "
    "into that uint8 column (so values in 0-1 become 0 or 1 out of 255, i.e. invisible), and "
    "pyvista.opacity_transfer_function returns 0-255 (and rescales a shorter array that leaves 0-1 with "
    "normalize()). LookupTable.to_opacity_tf then divides by 255 and clips at max_clip=0.998, and the "
    "colours are 8-bit too. Handled: the LUT is bypassed; our colour and opacity control points go "
    "into a vtkColorTransferFunction (RGB space) and a vtkPiecewiseFunction unchanged, in data units.",
    # (b)
    "opacity_unit_distance defaults to mesh.length / (mean(mesh.dimensions) - 1) (about one voxel "
    "diagonal), not 1 mm. Handled: SetScalarOpacityUnitDistance(tf.opacity_unit_distance).",
    # (c)
    "Sample distance: VTK's vtkGPUVolumeRayCastMapper auto-adjusts sample and image sample distances "
    "by default; PyVista 0.49's wrapper turns AutoAdjustSampleDistances off, which leaves VTK's fixed "
    "SampleDistance of 1.0 world unit (1 mm here, whatever the voxel size). Handled: "
    "AutoAdjustSampleDistancesOff, LockSampleDistanceToInputSpacingOff, SetSampleDistance(step), "
    "SetImageSampleDistance(1), UseJitteringOff; InteractiveAdjustSampleDistancesOff where the mapper "
    "has it (the smart mapper; off-screen still renders never trigger the interactive path).",
    # (d)
    "8-bit rescaling of scalars: PyVista releases up to about 0.37 clipped non-uint8 scalars to clim "
    "and rescaled them to uint8 inside add_volume (pyvista/pyvista#3170), so transfer-function points "
    "had to be given in 0-255. 0.49 passes the array through unchanged (plotter.py: volume[title] = "
    "scalars). Handled: after add_volume the harness reads back the mapper's input scalars; if their "
    "range is not the volume's it maps every control point through the same affine map.",
    # (e) interpolation
    "Interpolation: add_volume never sets the property's interpolation type, and vtkVolumeProperty "
    "defaults to NEAREST; warpvol is trilinear. Handled: SetInterpolationTypeToLinear.",
    # (e) lookup-table observer
    "The PyVista VolumeProperty watches its LookupTable and re-applies the 256-entry 8-bit LUT "
    "whenever the table is modified (e.g. by clim or cmap changes), overwriting transfer functions "
    "set on actor.prop. Handled: the actor gets a fresh vtkVolumeProperty that nothing observes.",
    # (e) clim
    "clim only sets the LookupTable's range (the docstring's [0, 256] default for uint8 is not what the "
    "code does: it uses the data min/max); the GPU mapper itself bakes its transfer-function textures "
    "over the data's scalar range (ColorRangeType SCALAR). Handled: irrelevant once the LUT is "
    "bypassed; control points are in data units and VTK clamps outside them, as warpvol does.",
    # (e) resolution
    "resolution= sets the spacing only for a bare NumPy array; an ImageData keeps its own spacing, "
    "origin and direction matrix. Handled: Volume.to_pyvista() passes an ImageData with all three.",
    # (e) blend mode names
    "Blend-mode names: PyVista maps 'composite', 'maximum', 'minimum', 'average', 'additive' to VTK's "
    "COMPOSITE / MAXIMUM_INTENSITY / MINIMUM_INTENSITY / AVERAGE_INTENSITY / ADDITIVE blends and has no "
    "isosurface name. VTK's average and additive are opacity-weighted normalised scalars shown in grey "
    "(additive with a linear opacity*step/unit correction), not warpvol's. Handled: isosurface is set "
    "with SetBlendModeToIsoSurface and the property's IsoSurfaceValues; only composite / maximum / "
    "minimum are expected to agree.",
    # (e) lighting
    "Lighting: Plotter() defaults to a 5-light 'light kit', which puts VTK's volume shader on its "
    "multi-light path (light ambient colours, no headlight model). Handled: Plotter(lighting='none') "
    "plus one pv.Light(light_type='headlight'), which selects VTK's default-lighting shader (light at "
    "the eye, two-sided as vtkRenderer's TwoSidedLighting default). VTK's material defaults are "
    "ambient 0.1, diffuse 0.7, specular 0.2, power 10 (warpvol's too), and PyVista leaves ambient unset; "
    "the harness sets all four explicitly. Remaining difference: VTK's specular term is Phong "
    "(r.v)^p, warpvol's Blinn-Phong |n.h|^p.",
    # (e) camera
    "Camera: the first add_volume resets the camera to PyVista's default view (unless "
    "reset_camera=False), and the first screenshot resets it again unless camera.is_set. Setting "
    "position via pyvista.Camera resets the clipping range before the focal point moves. Handled: "
    "add_volume(reset_camera=False), then apply_camera() after the volume is in place (marks the "
    "camera set, ResetCameraClippingRange() last); reset_camera is never called.",
    # (e) projection switch
    "plotter.disable_parallel_projection() moves the camera along its view direction to "
    "parallel_scale / sin(view_angle / 2) (and enable_parallel_projection overwrites parallel_scale "
    "from the distance), to keep the framing; warpvol.Camera.apply_to calls them, so after it a "
    "perspective camera sits at the wrong distance. pyvista.Camera also caches the flag in Python, so "
    "a bare vtkCamera.SetParallelProjection leaves camera.parallel_projection stale. Handled: "
    "apply_camera() sets plotter.camera.parallel_projection (flag only) and then position, focal "
    "point, view up, view angle and parallel scale.",
    # (e) scalar bar / MSAA / background
    "add_volume adds a scalar bar by default (drawn into the image) and the theme renders with 8x MSAA "
    "(multi_samples=8). Handled: show_scalar_bar=False, disable_anti_aliasing() (0 samples), background set explicitly "
    "(black by default, so the screenshot equals premultiplied RGB).",
    # (e) copies
    "add_volume copies the dataset (cell_data_to_point_data) and stores the scalars again under a new "
    "name, so host memory is about twice the volume while the plotter lives; VTK then uploads its own "
    "3-D texture. Handled: nothing to do; noted for large volumes.",
    # (e) ERT
    "Early ray termination: VTK's shader stops at opacity 1 - 1/255; warpvol's default is 1 - 1/512. "
    "Handled: not adjustable in VTK; the difference is below one 8-bit level of the 1/255 read-back.",
)

_LIGHTING_KWARGS = ("shade", "ambient", "diffuse", "specular", "specular_power")


# ------------------------------------------------------------------------------------------
# Metrics
# ------------------------------------------------------------------------------------------
def _pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} vs {b.shape}")
    if a.ndim not in (2, 3):
        raise ValueError(f"expected (H, W) or (H, W, C) images, got shape {a.shape}")
    return a, b


def mean_abs(a, b) -> float:
    """Mean absolute difference over all pixels and channels (images in 0–1)."""
    a, b = _pair(a, b)
    return float(np.mean(np.abs(a - b)))


def max_abs(a, b) -> float:
    """Largest absolute difference of any pixel channel (images in 0–1)."""
    a, b = _pair(a, b)
    return float(np.max(np.abs(a - b)))


def psnr(a, b, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB, ``10 log10(peak² / MSE)``; ``inf`` for identical images."""
    a, b = _pair(a, b)
    mse = float(np.mean((a - b) ** 2))
    if mse == 0.0:
        return math.inf
    return 10.0 * math.log10(peak * peak / mse)


def _gaussian_taps(sigma: float, radius: int) -> np.ndarray:
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def _filter_valid(img: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """Separable 'valid' correlation of (H, W, C) with a symmetric 1-D kernel along H and W."""
    n = taps.size
    h, w = img.shape[:2]
    rows = sum(taps[i] * img[i:h - n + 1 + i] for i in range(n))
    return sum(taps[i] * rows[:, i:w - n + 1 + i] for i in range(n))


def ssim(a, b, peak: float = 1.0, sigma: float = 1.5, radius: int = 5) -> float:
    """Structural similarity (Wang, Bovik, Sheikh & Simoncelli 2004), mean over pixels and channels.

    The standard form: an 11×11 Gaussian window (σ = 1.5, ``radius`` 5), K1 = 0.01, K2 = 0.03,
    dynamic range ``peak``, statistics over the windows that fit inside the image ('valid'), each
    channel separately; pure NumPy. Returns 1.0 for identical images.
    """
    a, b = _pair(a, b)
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    n = 2 * int(radius) + 1
    if a.shape[0] < n or a.shape[1] < n:
        raise ValueError(f"ssim needs images of at least {n}x{n} pixels, got {a.shape[1]}x{a.shape[0]}")
    taps = _gaussian_taps(float(sigma), int(radius))
    c1 = (0.01 * peak) ** 2
    c2 = (0.03 * peak) ** 2
    mu_a = _filter_valid(a, taps)
    mu_b = _filter_valid(b, taps)
    var_a = _filter_valid(a * a, taps) - mu_a * mu_a
    var_b = _filter_valid(b * b, taps) - mu_b * mu_b
    cov = _filter_valid(a * b, taps) - mu_a * mu_b
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2))
    return float(np.mean(s))


def metrics(a, b) -> dict:
    """``{"psnr", "ssim", "mean_abs", "max_abs"}`` between two images in 0–1 (PSNR in dB)."""
    return {"psnr": psnr(a, b), "ssim": ssim(a, b), "mean_abs": mean_abs(a, b), "max_abs": max_abs(a, b)}


# ------------------------------------------------------------------------------------------
# Cameras
# ------------------------------------------------------------------------------------------
def orbit_cameras(camera: Camera, n: int) -> list[Camera]:
    """``n`` cameras turned about ``camera``'s focal point by 360°·k/n around its (orthogonal) up axis.

    The first is ``camera`` itself; distance, view angle, projection and parallel scale are kept.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    _, _, up = camera.basis()
    focal = np.asarray(camera.focal_point)
    offset = np.asarray(camera.position) - focal
    out = []
    for k in range(int(n)):
        pos = focal + _rotate(offset, up, 360.0 * k / n)
        out.append(replace(camera, position=tuple(pos), view_up=tuple(up)))
    return out


# ------------------------------------------------------------------------------------------
# PyVista side
# ------------------------------------------------------------------------------------------
def _import_pyvista():
    try:
        import pyvista as pv  # noqa: PLC0415
    except ImportError as e:  # pragma: no cover - exercised only without pyvista
        raise ImportError("warpvol.compare needs PyVista (pip install pyvista)") from e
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
        width, height: Image size in pixels.
        blending: One of :data:`PYVISTA_BLENDINGS`.
        step: Sample distance along the ray in mm; warpvol's default (half the smallest spacing)
            when omitted.
        shade, ambient, diffuse, specular, specular_power: Lighting, warpvol's names and defaults.
        isovalue: Value(s) for ``blending="isosurface"`` (data units).
        background: RGB in 0–1.

    ``render(camera)`` returns (H, W, 3) float32 RGB in 0–1 (the 8-bit screenshot / 255).
    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, volume: Volume, tf=None, *, width: int = 512, height: int = 512,
                 blending: str = "composite", step: float | None = None, shade: bool = False,
                 ambient: float = 0.1, diffuse: float = 0.7, specular: float = 0.2,
                 specular_power: float = 10.0, isovalue=None, background=(0.0, 0.0, 0.0)):
        pv = _import_pyvista()
        if blending not in PYVISTA_BLENDINGS:
            raise ValueError(f"unknown blending {blending!r}; valid values are {', '.join(PYVISTA_BLENDINGS)}")
        self.volume = volume
        self.tf = resolve_transfer_function(volume, tf)
        self.width, self.height = int(width), int(height)
        self.blending = blending
        self.step = 0.5 * float(np.min(volume.spacing)) if step is None else float(step)
        if not (math.isfinite(self.step) and self.step > 0):
            raise ValueError(f"step must be a positive number of mm, got {step!r}")

        self.plotter = pv.Plotter(off_screen=True, window_size=(self.width, self.height), lighting="none")
        self.plotter.disable_anti_aliasing()
        self.plotter.set_background(tuple(float(c) for c in background))
        self.plotter.add_light(pv.Light(light_type="headlight"))
        vtk_blend = "composite" if blending == "isosurface" else blending
        self.actor = self.plotter.add_volume(volume.to_pyvista(), mapper="gpu", blending=vtk_blend,
                                             show_scalar_bar=False, reset_camera=False, render=False)
        mapper = self.actor.mapper
        self.mapper = mapper
        if blending == "isosurface":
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
        self.prop = self._make_property(shade, ambient, diffuse, specular, specular_power, isovalue)
        self.actor.SetProperty(self.prop)
        self._first = True

    def _make_property(self, shade, ambient, diffuse, specular, specular_power, isovalue):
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
        prop.SetShade(bool(shade))
        prop.SetAmbient(float(ambient))
        prop.SetDiffuse(float(diffuse))
        prop.SetSpecular(float(specular))
        prop.SetSpecularPower(float(specular_power))
        if self.blending == "isosurface":
            if isovalue is None:
                raise ValueError("blending='isosurface' needs isovalue=")
            iso = prop.GetIsoSurfaceValues()
            for i, v in enumerate(np.atleast_1d(fmap(np.atleast_1d(isovalue)))):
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


def pyvista_render(volume: Volume, tf, camera: Camera, *, width: int, height: int,
                   blending: str = "composite", step: float | None = None, shade: bool = False,
                   ambient: float = 0.1, diffuse: float = 0.7, specular: float = 0.2,
                   specular_power: float = 10.0, isovalue=None, background=(0.0, 0.0, 0.0),
                   time_frames: int = 0):
    """Render one frame with PyVista's GPU ray caster, configured as warpvol would draw it.

    Arguments as :class:`PyVistaRenderer`. Returns (H, W, 3) float32 RGB in 0–1, or, with
    ``time_frames`` > 0, ``(image, ms)`` where ``ms`` lists the per-frame times (render + read-back)
    over :func:`orbit_cameras` ``(camera, time_frames)`` after one warm-up frame.
    """
    with PyVistaRenderer(volume, tf, width=width, height=height, blending=blending, step=step, shade=shade,
                         ambient=ambient, diffuse=diffuse, specular=specular, specular_power=specular_power,
                         isovalue=isovalue, background=background) as r:
        image = r.render(camera)
        if time_frames and time_frames > 0:
            return image, r.time(orbit_cameras(camera, int(time_frames)))
        return image


# ------------------------------------------------------------------------------------------
# One-call comparison
# ------------------------------------------------------------------------------------------
@dataclass
class ComparisonResult:
    """What :func:`compare` measured.

    Attributes:
        warpvol_image, pyvista_image: (H, W, 3) float32 RGB in 0–1 on black, for the given camera.
        metrics: ``psnr`` (dB), ``ssim``, ``mean_abs``, ``max_abs`` of warpvol vs PyVista.
        warpvol_ms: Median ms per frame of ``Renderer.render`` (kernel + copy to host).
        warpvol_kernel_ms: Median ms of ``render_device`` + ``wp.synchronize_device``.
        pyvista_ms: Median ms per frame of PyVista render + screenshot.
        *_ms_all: The per-frame times the medians come from (one per orbit camera).
        settings: width, height, blending, step (mm), device, frames and the warpvol arguments.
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


def _median(xs) -> float | None:
    return float(statistics.median(xs)) if xs else None


def time_warpvol(renderer: Renderer, cameras, *, warmup: int = 1, read_back: bool = True, gpu_ms: list | None = None,
                 **render_kwargs) -> tuple[list, list]:
    """Per-camera frame times of ``renderer`` in ms: ``(with copy to host, kernel only)``.

    Kernel times are ``render_device`` between two ``wp.synchronize_device`` calls, into one
    reused output array (host set-up and launch included); the others are ``Renderer.render``
    (kernel + ``.numpy()``), empty when ``read_back`` is False. ``warmup`` frames of the first
    camera run first (kernel build, skip maps). On a CUDA device, a list passed as ``gpu_ms``
    receives the GPU's own time of each of those frames (CUDA events around ``render_device``).
    """
    import warp as wp  # noqa: PLC0415

    cameras = list(cameras)
    dev = renderer.device
    out = None
    for cam in cameras[:1] * int(warmup):
        out = renderer.render_device(cam, out=out, **render_kwargs).image
        if read_back:
            out.numpy()
    wp.synchronize_device(dev)
    events = gpu_ms is not None and wp.get_device(dev).is_cuda
    if events:
        start, end = wp.Event(dev, enable_timing=True), wp.Event(dev, enable_timing=True)
    kernel = []
    for cam in cameras:
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        if events:
            wp.record_event(start)
        out = renderer.render_device(cam, out=out, **render_kwargs).image
        if events:
            wp.record_event(end)
        wp.synchronize_device(dev)
        kernel.append((time.perf_counter() - t0) * 1e3)
        if events:
            gpu_ms.append(wp.get_event_elapsed_time(start, end))
    full = []
    for cam in cameras if read_back else ():
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        renderer.render(cam, **render_kwargs)
        full.append((time.perf_counter() - t0) * 1e3)
    return full, kernel


def compare(volume: Volume, tf=None, camera: Camera | None = None, *, width: int = 512, height: int = 512,
            blending: str = "composite", step: float | None = None, device=None, frames: int = 20,
            isovalue=None, **render_kwargs) -> ComparisonResult:
    """Render ``volume`` with warpvol and with PyVista, compare the images and time both.

    Args:
        volume: The :class:`~warpvol.Volume`.
        tf: :class:`~warpvol.TransferFunction` or preset name; the modality's default when omitted.
        camera: A :class:`~warpvol.Camera`; ``Camera.orbit(volume)`` when omitted. The images and
            metrics are for this camera.
        width, height: Image size in pixels.
        blending: ``composite``, ``maximum`` or ``minimum`` (others render but differ by definition).
        step: Sample distance in mm for both renderers; half the smallest spacing by default.
        device: Warp device for warpvol.
        frames: Timing frames: median over :func:`orbit_cameras` ``(camera, frames)`` after one
            warm-up frame; 0 skips timing.
        isovalue: For ``blending="isosurface"``.
        **render_kwargs: Passed to :meth:`warpvol.Renderer.render` (``interpolation``, ``skip``,
            ``early_termination``, ...); ``shade``, ``ambient``, ``diffuse``, ``specular``,
            ``specular_power`` go to PyVista as well.
    """
    camera = Camera.orbit(volume) if camera is None else camera
    tf = resolve_transfer_function(volume, tf)
    skip = render_kwargs.pop("skip", "none")
    interpolation = render_kwargs.pop("interpolation", "texture")
    renderer = Renderer(volume, tf, device=device, skip=skip, interpolation=interpolation)
    step = renderer.default_step() if step is None else float(step)
    kw = dict(width=width, height=height, blending=blending, step=step, **render_kwargs)
    if blending == "isosurface":
        kw["isovalue"] = isovalue
    warp_img = composite(renderer.render(camera, **kw))
    lighting = {k: render_kwargs[k] for k in _LIGHTING_KWARGS if k in render_kwargs}

    cams = orbit_cameras(camera, frames) if frames and frames > 0 else []
    full, kernel = time_warpvol(renderer, cams, **kw) if cams else ([], [])
    with PyVistaRenderer(volume, tf, width=width, height=height, blending=blending, step=step,
                         isovalue=isovalue, **lighting) as pvr:
        pv_img = pvr.render(camera)
        pv_ms = pvr.time(cams) if cams else []

    settings = dict(width=width, height=height, blending=blending, step_mm=step, device=str(renderer.device),
                    frames=len(cams), interpolation=interpolation, skip=skip, tf=tf.name,
                    **{k: v for k, v in render_kwargs.items() if isinstance(v, (bool, int, float, str, type(None)))})
    return ComparisonResult(
        warpvol_image=warp_img.astype(np.float32),
        pyvista_image=pv_img,
        metrics=metrics(warp_img, pv_img),
        warpvol_ms=_median(full),
        warpvol_kernel_ms=_median(kernel),
        pyvista_ms=_median(pv_ms),
        warpvol_ms_all=full,
        warpvol_kernel_ms_all=kernel,
        pyvista_ms_all=pv_ms,
        settings=settings,
    )
