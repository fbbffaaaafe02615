"""Random fields shared by the scene and the frames: smooth low-frequency
noise for large patches, and the per-frame sensor noise of the camera
(levels, float32)."""
from __future__ import annotations

import math
import statistics

import cv2
import numpy as np

__all__ = ["GAUSS_LUT", "smooth_noise", "sensor_noise"]


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """Low-frequency noise (std ~1) by bicubic upsampling of a coarse grid."""
    g = rng.standard_normal((cells[0] + 3, cells[1] + 3)).astype(np.float32)
    size = (shape[1] + 2 * shape[1] // cells[1], shape[0] + 2 * shape[0] // cells[0])
    # Bicubic to a quarter of the size, then bilinear: same look, a third of the time.
    small = cv2.resize(g, (max(size[0] // 4, 2), max(size[1] // 4, 2)), interpolation=cv2.INTER_CUBIC)
    big = cv2.resize(small, size, interpolation=cv2.INTER_LINEAR)
    oy, ox = shape[0] // cells[0], shape[1] // cells[1]
    return big[oy : oy + shape[0], ox : ox + shape[1]] / 0.8


# 256 equiprobable quantiles of N(0, 1): indexing them with random bytes is a
# much cheaper Gaussian sensor noise than standard_normal (8-bit output anyway).
GAUSS_LUT = np.array([statistics.NormalDist().inv_cdf((i + 0.5) / 256.0) for i in range(256)], np.float32)
GAUSS_LUT /= GAUSS_LUT.std()


def sensor_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float, corr_px: float) -> np.ndarray:
    """Per-frame sensor noise, levels, float32 (with +0.5 for rounding).

    Real LTD frames went through video compression, which leaves a noise floor
    that is spatially correlated (its power falls ~10x from low to high
    frequencies on flat asphalt): a Gaussian-blurred (``corr_px``) field of
    std ``sigma``, a weaker white part, and a faint row pattern (bolometer
    read-out)."""
    h, w = shape
    raw = np.frombuffer(rng.bytes(h * w + h), np.uint8)
    white = GAUSS_LUT[raw[: h * w]].reshape(h, w)
    noise = cv2.GaussianBlur(white, (0, 0), corr_px)
    # corr * c1 + white * c2: c1 gives the blurred part std sigma, c2 the white part 0.35 sigma
    noise *= np.float32(sigma * 2.0 * math.sqrt(math.pi) * corr_px)
    noise += white * np.float32(0.35 * sigma)
    noise += GAUSS_LUT[raw[h * w :]].reshape(h, 1) * np.float32(0.2 * sigma) + np.float32(0.5)
    return noise
