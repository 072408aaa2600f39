"""Image metrics for comparing renders: PSNR, SSIM, mean and max absolute difference; and the
median that timings are reported as.

Every image function takes two (H, W, C) or (H, W) float images in 0–1 of the same shape; pure
NumPy.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["max_abs", "mean_abs", "median", "metrics", "psnr", "ssim"]


def median(values) -> float | None:
    """The median of the numbers in ``values`` that are not None; None when there are none.

    What every timing in warpvol (:func:`warpvol.compare`, the benchmarks) is reported as.
    """
    xs = [float(x) for x in values if x is not None]
    return float(np.median(xs)) if xs else None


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
