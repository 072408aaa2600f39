"""warpvol: GPU volume ray casting in NVIDIA Warp, with Chebyshev empty-space skipping."""

from .camera import Camera
from .image import composite, save_png, to_uint8
from .io import SUPPORTED_FORMATS, GeometryError, describe, load
from .march import BLENDINGS, INTERPOLATIONS, SKIPS, RenderConfig
from .renderer import FrameStats, Renderer, render
from .transfer import LUT_SIZE, PRESETS, TransferFunction
from .volume import Volume

__version__ = "0.1.0"

__all__ = [
    "BLENDINGS",
    "INTERPOLATIONS",
    "LUT_SIZE",
    "PRESETS",
    "SKIPS",
    "SUPPORTED_FORMATS",
    "Camera",
    "FrameStats",
    "GeometryError",
    "RenderConfig",
    "Renderer",
    "TransferFunction",
    "Volume",
    "composite",
    "describe",
    "load",
    "render",
    "save_png",
    "to_uint8",
]
