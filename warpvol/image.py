"""Images out: premultiplied RGBA → background composite → 8-bit PNG."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _check_rgba(rgba) -> np.ndarray:
    """An (H, W, 4) premultiplied RGBA image as float32 in 0–1.

    Float images are taken as they are; uint8 images (``render(..., pixel="uint8")``: RGBA8 on
    the background, or premultiplied RGBA8 with ``background=None``) are divided by 255.
    """
    arr = np.asarray(rgba)
    if arr.ndim != 3 or arr.shape[2] != 4:
        raise ValueError(f"expected an (H, W, 4) RGBA image, got shape {arr.shape}")
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / np.float32(255.0)
    if arr.dtype.kind != "f":
        raise ValueError(f"expected float RGBA in 0..1 or uint8 RGBA in 0..255, got dtype {arr.dtype}")
    return arr.astype(np.float32, copy=False)


def composite(rgba, background=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Lay premultiplied RGBA over an opaque background colour.

    Args:
        rgba: (H, W, 4) premultiplied RGBA: floats in 0–1, or uint8 in 0–255.
        background: RGB in 0–1, or a Matplotlib colour name (``"white"``).

    Returns:
        (H, W, 3) float32 RGB in 0–1.
    """
    arr = _check_rgba(rgba)
    if isinstance(background, str):
        from matplotlib.colors import to_rgb  # noqa: PLC0415

        background = to_rgb(background)
    bg = np.asarray(background, dtype=np.float32).reshape(3)
    return np.clip(arr[..., :3] + (1.0 - arr[..., 3:4]) * bg, 0.0, 1.0)


def to_uint8(image) -> np.ndarray:
    """Round 0–1 floats to uint8 (values outside are clipped)."""
    return np.round(np.clip(np.asarray(image, dtype=np.float32), 0.0, 1.0) * 255.0).astype(np.uint8)


def save_png(path, rgba, background=(0.0, 0.0, 0.0)) -> Path:
    """Write a premultiplied RGBA render as an RGB PNG on ``background``; returns the path.

    ``rgba`` is a float frame (0–1) or a uint8 frame (``pixel="uint8"``, 0–255; one made on a
    background is opaque, so ``background`` does not change it). ``background=None`` keeps the
    alpha channel (un-premultiplied for the PNG). The PNG is written to a hidden file beside
    ``path`` and renamed when complete, so a failed write (a full disk) leaves no PNG behind.
    """
    from PIL import Image  # noqa: PLC0415

    arr = _check_rgba(rgba)
    path = Path(path)
    if background is None:
        a = arr[..., 3:4]
        rgb = np.where(a > 0, arr[..., :3] / np.maximum(a, 1e-12), 0.0)
        img = Image.fromarray(to_uint8(np.concatenate([rgb, a], axis=-1)), mode="RGBA")
    else:
        img = Image.fromarray(to_uint8(composite(arr, background)), mode="RGB")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial-{os.getpid()}.png")
    try:
        img.save(tmp, format="PNG")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def show(rgba, background=(0.0, 0.0, 0.0), title: str | None = None) -> None:
    """Show a premultiplied RGBA image (H, W, 4) in a Matplotlib window (blocks until closed)."""
    import matplotlib.pyplot as plt  # noqa: PLC0415  (optional: only for interactive use)

    plt.imshow(composite(rgba, background))
    plt.axis("off")
    if title:
        plt.title(title)
    plt.show()
