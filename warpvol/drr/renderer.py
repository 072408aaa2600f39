"""The :class:`DRR` renderer: a CT (HU or mu) on the device, forward DRRs and their gradients."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..conventions import DEFAULT_BLOCK_SIZE, DEFAULT_MAX_SAMPLES, check_step, default_step, index_box, longest_chord
from ..inputs import as_volume
from ..march.adjoint import adjoint_kernel
from ..march.config import RenderConfig, check_choice
from ..march.detector import DetectorParams
from ..march.kernel import get_kernel, launch_dim
from ..march.params import PropertyParams
from ..march.scene_fields import fill_clip
from ..scene.clip import clip_planes_from, crop_box_from
from ..modes.registry import DRR_MODES, SKIP_MODES
from ..renderer import _device, check_volume
from .camera import DetectorCamera

#: Linear attenuation coefficient of water at 70 keV, 1/mm (NIST XCOM: mu/rho = 0.1929 cm²/g at
#: 70 keV, about the mean energy of a 120 kVp beam; at 60 keV 0.2059, at 80 keV 0.1837).
MU_WATER = 0.01929

#: What :class:`DRR` writes per pixel: its blend modes (:mod:`warpvol.modes.line_integral`).
OUTPUTS = tuple(DRR_MODES)
#: What :meth:`DRR.backward` can differentiate.
WRT = ("pose", "volume")


def hu_to_mu(hu, mu_water: float = MU_WATER) -> np.ndarray:
    """mu = mu_water * (1 + HU / 1000), 1/mm, clipped at 0 (air, -1000 HU, is 0: empty space).

    A single-energy linear model (water's attenuation scaled by the HU definition); bone comes
    out somewhat low compared with a spectrum-weighted model, which is fine for registration.
    """
    if not (np.isfinite(mu_water) and mu_water > 0):
        raise ValueError(f"mu_water must be a positive number of 1/mm, got {mu_water!r}")
    return np.maximum(mu_water * (1.0 + np.asarray(hu, dtype=np.float64) / 1000.0), 0.0).astype(np.float32)


class DRR:
    """Digitally reconstructed radiographs of one volume, with gradients.

    Args:
        volume: A :class:`~warpvol.Volume` (or what :func:`~warpvol.as_volume` accepts).
        units: ``"hu"``: the values are Hounsfield units, mu from :func:`hu_to_mu` with
            ``mu_water``; ``"mu"``: the values are already linear attenuation in 1/mm.
        mu_water: 1/mm, for ``units="hu"`` (default: water at 70 keV, :data:`MU_WATER`).
        step: Sample spacing along each ray, mm (default: half the smallest voxel spacing).
        skip: A registered skip mode (:data:`warpvol.SKIPS`) over the blocks where mu is not 0
            (air is 0): exact, the samples skipped add 0 to the image and to the pose gradient.
            ``"box"`` (default): each ray starts and ends at the box of those blocks, no lookups.
            ``"none"``: every sample. ``"chebyshev"`` and the other distance maps also jump over
            air inside that box; measured on an H100 (512², bench/results/h100-2026-12-23) the
            Chebyshev lookups were slower than the box alone (forward 2.64 against 1.54 ms): a
            line integral has no early termination, and a lookup costs about what the air
            sample it saves does.
        block_size: Skip-block edge in voxels (2..16).
        output: ``"line_integral"`` (sum of mu times step, DiffDRR's output) or
            ``"transmission"`` (Beer-Lambert ``exp(-line integral)``, a unit source).
        device: Warp device.
        clip_planes, crop_box: As :class:`~warpvol.RenderSettings`' (world mm): the rays' samples
            outside them are left out, in the forward and the gradients alike (e.g. the table
            under a patient, or one region's DRR); the lattice stays anchored at the source.

    The line integral of a ray is ``step * sum_k mu(x_k)`` over ``x_k = o + k * step * d``
    (k integer, ``o`` the source or the ray's start on the source plane) from ``o`` to the ray's
    detector pixel (a detector inside the volume ends the ray there), inside the box of voxel
    centres, ``mu`` trilinear between voxel centres: exact for linear ``mu``, and for a
    piecewise-linear one within O(step²) per kink crossed.
    """

    def __init__(self, volume, *, units: str = "hu", mu_water: float = MU_WATER, step: float | None = None,
                 skip: str = "box", block_size: int = DEFAULT_BLOCK_SIZE, output: str = "line_integral", device=None,
                 max_samples: int = DEFAULT_MAX_SAMPLES, spacing=None, origin=None, clip_planes=(), crop_box=None):
        volume = as_volume(volume, "DRR", spacing=spacing, origin=origin)
        check_volume(volume, "DRR")
        self.clip_planes, self.crop_box = clip_planes_from(clip_planes), crop_box_from(crop_box)
        if min(volume.shape) < 2:
            raise ValueError(f"a DRR needs at least 2 voxels on every axis, got shape {volume.shape}")
        if units not in ("hu", "mu"):
            raise ValueError(f"units must be 'hu' or 'mu', got {units!r}")
        if skip not in SKIP_MODES:
            raise ValueError(f"skip must be one of {', '.join(SKIP_MODES)}, got {skip!r}")
        if output not in OUTPUTS:
            raise ValueError(f"output must be one of {', '.join(OUTPUTS)}, got {output!r}")
        self.volume = volume
        self.device = _device(device)
        self.units, self.mu_water, self.skip, self.output = units, float(mu_water), skip, output
        self.block_size = int(block_size)
        self.step = default_step(volume.spacing) if step is None else float(step)
        if not (np.isfinite(self.step) and self.step > 0):
            raise ValueError(f"step must be a positive number of mm, got {step!r}")
        self.max_samples = int(max_samples)
        w2i = volume.world_to_index[:3, :3]
        self._w2i = wp.mat33d(*map(float, w2i.reshape(-1)))
        # What the skeleton's DRR modes read of the property struct: the step (the weight of one
        # sample, modes/line_integral.py) and the index → world gradient map (the pose adjoint).
        self._pp = PropertyParams()
        self._pp.opacity_exponent = float(np.float32(self.step))
        self._pp.grad_w = wp.mat33(*map(float, w2i.T.reshape(-1)))
        self._lut = wp.zeros(2, dtype=wp.vec4, device=self.device)  # no table: the modes read mu itself
        self._origin = wp.vec3d(*map(float, volume.origin))
        lo, hi = index_box(volume.dims)
        self._box = (wp.vec3d(*lo), wp.vec3d(*hi))
        data = volume.data if units == "mu" else hu_to_mu(volume.data, mu_water)
        data = np.ascontiguousarray(data, dtype=np.float32)
        if not np.all(np.isfinite(data)):
            raise ValueError("the volume holds NaN or infinite values; replace them first (np.nan_to_num)")
        self.mu = wp.array(data, dtype=wp.float32, device=self.device)
        self._maps = None

    # -- inputs -------------------------------------------------------------------------------
    def set_mu(self, mu) -> None:
        """Replace the attenuation volume (1/mm, same shape): a float32 wp.array or array-like.
        The skip map is rebuilt on the next skipping render."""
        arr = mu if isinstance(mu, wp.array) else wp.array(np.ascontiguousarray(mu, dtype=np.float32),
                                                             dtype=wp.float32, device=self.device)
        if arr.shape != self.mu.shape or arr.dtype != wp.float32:
            raise ValueError(f"mu must be float32 of shape {self.mu.shape}, got {arr.dtype} {arr.shape}")
        self.mu = arr
        self._maps = None

    def maps(self, skip: str):
        """The kernel argument of skip mode ``skip`` over the blocks where mu is not 0 (the
        ``nonzero`` occupancy rule): their bounding box and the mode's map. Built once per ``mu``
        and set of maps asked for."""
        mode = SKIP_MODES[check_choice("skip", skip, tuple(SKIP_MODES))]
        if mode.map_builder is None:
            return mode.maps()
        from ..skipmaps import NONZERO_RULE, SkipMaps  # noqa: PLC0415

        if self._maps is None:
            self._maps = SkipMaps(self.mu, self.block_size, device=self.device)
        sm = self._maps
        if sm.occupied is None or mode.map_builder.name not in sm.built:
            sm.update(None, rule=NONZERO_RULE, needs=set(sm.built) | mode.needs)
        return sm.struct(skip)

    def config(self, skip: str | None = None) -> RenderConfig:
        """The kernel configuration of a render with ``skip`` (the renderer's when None)."""
        return RenderConfig(rays="detector", blending=self.output, interpolation="exact",
                            skip=self.skip if skip is None else skip, batched=True, pixel="scalar",
                            early_termination=False, clip_planes=len(self.clip_planes),
                            crop_box=self.crop_box is not None)

    def views(self, cameras, R=None, t=None) -> wp.array:
        """The per-view kernel parameters for ``cameras`` (a DetectorCamera or a list of them);
        ``R`` (N, 3, 3) and ``t`` (N, 3) override each camera's pose when given."""
        cams = _camera_list(cameras)
        if R is not None:
            R = np.asarray(R, dtype=np.float64).reshape(len(cams), 3, 3)
            t = np.asarray(t, dtype=np.float64).reshape(len(cams), 3)
            if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
                raise ValueError("the pose (R, t) holds NaN or infinite values")
        check_step(self.step, longest_chord(self.volume.index_to_world, self.volume.dims), self.max_samples)
        out = []
        for i, cam in enumerate(cams):
            dp = DetectorParams()
            Ri = cam.matrix if R is None else R[i]
            ti = np.asarray(cam.translation) if R is None else t[i]
            dp.R = wp.mat33d(*map(float, Ri.reshape(-1)))
            dp.t = wp.vec3d(*map(float, ti))
            dp.pivot = wp.float64(cam.pivot)
            dp.sdd, dp.delx, dp.dely = wp.float64(cam.sdd), wp.float64(cam.delx), wp.float64(cam.dely)
            dp.x0, dp.y0 = wp.float64(cam.x0), wp.float64(cam.y0)
            dp.width, dp.height, dp.parallel = cam.width, cam.height, int(cam.parallel)
            dp.w2i, dp.origin = self._w2i, self._origin
            dp.box_lo, dp.box_hi = self._box
            dp.step = wp.float64(self.step)
            dp.max_samples = self.max_samples
            fill_clip(dp, self.clip_planes, self.crop_box)
            out.append(dp)
        return wp.array(out, dtype=DetectorParams, device=self.device)

    # -- forward ------------------------------------------------------------------------------
    def render_device(self, cameras, *, R=None, t=None, out: wp.array | None = None,
                      skip: str | None = None) -> wp.array:
        """DRRs of every camera into a (N, height, width) float32 device array."""
        cams = _camera_list(cameras)
        shape = (len(cams), cams[0].height, cams[0].width)
        if out is None:
            out = wp.empty(shape, dtype=wp.float32, device=self.device)
        elif out.shape != shape or out.dtype != wp.float32:
            raise ValueError(f"out must be a float32 array of shape {shape}, got {out.dtype} {out.shape}")
        cfg = self.config(skip)
        wp.launch(get_kernel(cfg), dim=launch_dim(shape),
                  inputs=[self.mu, self.views(cams, R, t), self._pp, self.maps(cfg.skip), self._lut, out, None, None],
                  device=self.device)
        return out

    def render(self, cameras, **kwargs) -> np.ndarray:
        """DRRs on the host: (height, width) for one camera, (N, height, width) for a list."""
        img = self.render_device(cameras, **kwargs).numpy()
        return img[0] if isinstance(cameras, DetectorCamera) else img

    # -- gradients ----------------------------------------------------------------------------
    def backward(self, cameras, grad_image, *, wrt=("pose",), image=None, R=None, t=None,
                 skip: str | None = None) -> dict:
        """Gradients of a loss L given dL/d(image), by the adjoint kernel (re-marching each ray).

        Args:
            cameras: The camera (or list) of the forward render.
            grad_image: dL/d(image), (H, W) or (N, H, W): NumPy or a float32 device array.
            wrt: Any of ``"pose"`` and ``"volume"``.
            image: The forward image (device array), needed for ``output="transmission"``;
                rendered again when omitted.
            R, t: Pose overrides, as :meth:`render_device`.
            skip: Override the renderer's skip mode for the pose gradient (the volume gradient
                always marches every sample: voxels in empty blocks get gradient too).

        Returns:
            A dict with, per what was asked: ``"pose"``: (N, 6) dL/d(rz, rx, ry, tx, ty, tz) in the
            cameras' convention; ``"R"`` (N, 3, 3) and ``"t"`` (N, 3): dL/dR and dL/dt of the
            camera → world map; ``"volume"``: (nz, ny, nx) dL/dmu (1/mm units of the mu volume;
            for ``units="hu"`` chain by ``mu_water / 1000`` where HU > -1000).

        Memory: O(pixels) for the upstream gradient and 12 float64 per view; O(volume) only for
        the volume gradient. Nothing grows with the number of samples.
        """
        wrt = (wrt,) if isinstance(wrt, str) else tuple(wrt)
        bad = [w for w in wrt if w not in WRT]
        if bad or not wrt:
            raise ValueError(f"wrt must name one or more of {', '.join(WRT)}, got {wrt!r}")
        cams = _camera_list(cameras)
        shape = (len(cams), cams[0].height, cams[0].width)
        g = grad_image
        if not isinstance(g, wp.array):
            g = np.asarray(g, dtype=np.float32)
            if g.size != int(np.prod(shape)) or not np.all(np.isfinite(g)):
                raise ValueError(f"grad_image must be {shape} finite numbers, got shape {g.shape}")
            g = wp.array(np.ascontiguousarray(g.reshape(shape)), dtype=wp.float32, device=self.device)
        elif g.shape != shape or g.dtype != wp.float32:
            raise ValueError(f"grad_image must be a float32 array of shape {shape}, got {g.dtype} {g.shape}")
        transmission = self.output == "transmission"
        if transmission and image is None:
            image = self.render_device(cams, R=R, t=t, skip=skip)
        views = self.views(cams, R, t)
        result = {}
        want_pose, want_volume = "pose" in wrt, "volume" in wrt
        gpose = wp.zeros((len(cams), 12), dtype=wp.float64, device=self.device) if want_pose else None
        gvol = wp.zeros(self.mu.shape, dtype=wp.float32, device=self.device) if want_volume else None
        self.backward_device(views, shape, g, image, grad_pose=gpose, grad_volume=gvol, skip=skip)
        if want_pose:
            gp = gpose.numpy()
            result["R"] = gp[:, :9].reshape(-1, 3, 3)
            result["t"] = gp[:, 9:].copy()
            result["pose"] = np.stack([c.pose_gradient(result["R"][i], result["t"][i]) for i, c in enumerate(cams)])
        if want_volume:
            result["volume"] = gvol.numpy()
        return result

    def backward_device(self, views: wp.array, shape, grad_image: wp.array, image: wp.array | None, *,
                        grad_pose: wp.array | None = None, grad_volume: wp.array | None = None,
                        skip: str | None = None) -> None:
        """The adjoint on device arrays only (for :mod:`warpvol.torch`): accumulates into
        ``grad_pose`` (N, 12) float64 (dL/dR row-major, then dL/dt) and / or ``grad_volume``."""
        # The pose gradient skips as the forward does; the volume gradient marches every sample
        # (voxels in air blocks get gradient too). ``image`` is read only for transmission.
        image = grad_image if image is None else image
        if grad_pose is not None:
            cfg = self.config(skip)
            wp.launch(adjoint_kernel(cfg, "pose"), dim=launch_dim(shape),
                      inputs=[self.mu, views, self._pp, self.maps(cfg.skip), self._lut, image, grad_image, None, None,
                              grad_pose], device=self.device)
        if grad_volume is not None:
            wp.launch(adjoint_kernel(self.config("none"), "volume"), dim=launch_dim(shape),
                      inputs=[self.mu, views, self._pp, self.maps("none"), self._lut, image, grad_image, None,
                              grad_volume, None], device=self.device)


def _camera_list(cameras) -> list[DetectorCamera]:
    cams = [cameras] if isinstance(cameras, DetectorCamera) else list(cameras)
    if not cams:
        raise ValueError("need at least one DetectorCamera")
    bad = next((c for c in cams if not isinstance(c, DetectorCamera)), None)
    if bad is not None:
        raise TypeError(f"cameras must be warpvol.DetectorCamera objects, got {type(bad).__name__}")
    sizes = {(c.height, c.width) for c in cams}
    if len(sizes) > 1:
        raise ValueError(f"cameras of one batch must share the detector size, got {sorted(sizes)}")
    return cams
