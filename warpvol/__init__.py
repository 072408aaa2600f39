"""warpvol: GPU volume ray casting in NVIDIA Warp, with distance-map empty-space skipping."""

from . import modes  # first: registers every blend and skip mode  # noqa: I001
from .camera import Camera, orbit_cameras
from .scene.channels import COMBINES, Channels
from .scene.labels import LabelColors, LabelMap, looks_like_labels, read_label_colors
from .drr import DRR, MU_WATER, DetectorCamera, hu_to_mu
from .scene.clip import ClipPlane, CropBox
from .pyvista_compare import ComparisonResult, PyVistaRenderer, compare, pyvista_render
from .image import composite, save_png, show, to_uint8
from .io import SUPPORTED_FORMATS, GeometryError, StoreError, describe, load, save_ome_zarr
from .frame import Frame, FrameStats
from .grad import render_grad
from .inputs import as_volume, sample_path
from .log import quiet_warp as _quiet_warp
from .march import RenderConfig
from .modes import BLENDINGS, INTERPOLATIONS, SKIPS
from .scene.mesh import Mesh
from .movie import MOVIE_FORMATS, write_movie, write_orbit
from .multiscale import Level, MultiscaleVolume, open_multiscale
from .renderer import Renderer, render
from .settings import PIXELS, Lighting, RenderSettings
from .scene.slices import SlicePlane, slice, slice_plane  # noqa: A004  (wv.slice, as the issue asks)
from .skipmaps import anisotropic_distance_maps, chebyshev_distance_map, euclidean_distance_map, occupancy_map
from .streaming import StreamingRenderer
from .transfer import LUT_SIZE, PRESETS, TransferFunction
from .volume import Volume

__version__ = "0.3.0"  # the one version number: pyproject.toml reads it (dynamic = ["version"])

_quiet_warp()  # no Warp banner, no "Module … load … took … ms" lines unless asked for (warpvol/log.py)


def __getattr__(name):
    # The viewer pulls in trame: imported on first use of wv.Viewer, not by `import warpvol`
    # (and not in __all__, so `from warpvol import *` works without the viewer extra).
    if name == "Viewer":
        from .viewer import Viewer  # noqa: PLC0415

        return Viewer
    if name == "DTYPES":  # the name before 0.3
        import warnings  # noqa: PLC0415

        warnings.warn("warpvol.DTYPES is now warpvol.PIXELS; DTYPES goes in 0.4", DeprecationWarning, stacklevel=2)
        return PIXELS
    raise AttributeError(f"module 'warpvol' has no attribute {name!r}")


__all__ = [
    "BLENDINGS",
    "COMBINES",
    "INTERPOLATIONS",
    "LUT_SIZE",
    "MU_WATER",
    "MOVIE_FORMATS",
    "PIXELS",
    "PRESETS",
    "SKIPS",
    "SUPPORTED_FORMATS",
    "Camera",
    "Channels",
    "DRR",
    "DetectorCamera",
    "ClipPlane",
    "ComparisonResult",
    "CropBox",
    "Frame",
    "FrameStats",
    "GeometryError",
    "LabelColors",
    "LabelMap",
    "Level",
    "Lighting",
    "Mesh",
    "MultiscaleVolume",
    "PyVistaRenderer",
    "RenderConfig",
    "RenderSettings",
    "Renderer",
    "SlicePlane",
    "StoreError",
    "StreamingRenderer",
    "TransferFunction",
    "Volume",
    "anisotropic_distance_maps",
    "as_volume",
    "chebyshev_distance_map",
    "compare",
    "composite",
    "describe",
    "euclidean_distance_map",
    "hu_to_mu",
    "load",
    "looks_like_labels",
    "occupancy_map",
    "open_multiscale",
    "orbit_cameras",
    "pyvista_render",
    "read_label_colors",
    "render",
    "render_grad",
    "sample_path",
    "save_ome_zarr",
    "save_png",
    "show",
    "slice",
    "slice_plane",
    "to_uint8",
    "write_movie",
    "write_orbit",
]
