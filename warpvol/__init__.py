"""warpvol: GPU volume ray casting in NVIDIA Warp, with Chebyshev empty-space skipping."""

from .camera import Camera
from .image import composite, save_png, to_uint8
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
    "Camera",
    "FrameStats",
    "RenderConfig",
    "Renderer",
    "TransferFunction",
    "Volume",
    "composite",
    "render",
    "save_png",
    "to_uint8",
]
