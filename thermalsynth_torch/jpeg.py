"""JPEG compression artifacts (paper section 3.4, step 3): encode and decode.

Two interchangeable backends behind :func:`jpeg_codec`:

* ``"opencv"``: libjpeg through ``cv2.imencode``/``cv2.imdecode`` on a
  single-channel 8-bit image. Exact (what a camera's encoder does), not
  differentiable; the input is rounded to 8-bit levels first.
* ``"kornia"``: ``kornia.enhance.jpeg_codec_differentiable``, a differentiable
  model of the codec (grey replicated to RGB, luma read back). Gradients reach
  the input; the output approximates libjpeg (about 38-39 dB PSNR against it
  on LTD frames at quality 5).

Both take and return float tensors ``(..., H, W)`` in 8-bit levels [0, 255].

A black 8x8 block does not stay black: at quality 5 its DC coefficient
(-1024 after the level shift) quantises to a multiple of 160, and the block
decodes to about level 8. Composited with the screen mode that would lift the
whole background. :func:`jpeg_foreground` therefore keeps the decoded value
only in the 8x8 blocks that hold some of the person and sets every other
block back to exactly 0: background pixels away from the person are never
brightened, while the person's own blocks keep their ringing and blocking.
"""
from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from .checks import require_finite

JPEG_BACKENDS = ("opencv", "kornia")
BLOCK = 8


def _check_quality(quality: int) -> int:
    if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)) or not 1 <= int(quality) <= 100:
        raise ValueError(f"JPEG quality must be an integer in 1..100, got {quality!r}")
    return int(quality)


def jpeg_opencv(x: Tensor, quality: int = 5) -> Tensor:
    """libjpeg round trip of each ``(H, W)`` image of ``x`` ``(..., H, W)``
    (8-bit levels, rounded and clipped to uint8 first)."""
    quality = _check_quality(quality)
    if x.ndim < 2:
        raise ValueError(f"expected (..., H, W), got shape {tuple(x.shape)}")
    imgs = x.detach().to("cpu", torch.float32).round().clamp(0, 255).to(torch.uint8)
    flat = imgs.reshape(-1, *x.shape[-2:]).numpy()
    out = np.empty_like(flat)
    params = [int(cv2.IMWRITE_JPEG_QUALITY), quality]
    for i, img in enumerate(flat):
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img), params)
        if not ok:
            raise RuntimeError(f"cv2.imencode failed on an image of shape {img.shape}")
        out[i] = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return torch.from_numpy(out).reshape(x.shape).to(device=x.device, dtype=x.dtype)


def jpeg_kornia(x: Tensor, quality: int = 5) -> Tensor:
    """Differentiable round trip of each ``(H, W)`` image of ``x`` ``(..., H, W)``
    in 8-bit levels; the output keeps ``x``'s dtype and device."""
    from kornia.enhance import jpeg_codec_differentiable

    quality = _check_quality(quality)
    if x.ndim < 2:
        raise ValueError(f"expected (..., H, W), got shape {tuple(x.shape)}")
    flat = x.reshape(-1, 1, *x.shape[-2:])
    rgb = (flat / 255.0).clamp(0.0, 1.0).expand(-1, 3, -1, -1)
    q = torch.tensor([float(quality)], device=x.device, dtype=torch.float32)
    out = jpeg_codec_differentiable(rgb, q)
    # R = G = B in, so the chroma planes are ~0 and the luma is the mean.
    grey = out.mean(dim=1) * 255.0
    return grey.reshape(x.shape).to(x.dtype)


def jpeg_codec(x: Tensor, quality: int = 5, backend: str = "opencv") -> Tensor:
    """JPEG encode/decode ``x`` ``(..., H, W)`` (8-bit levels) with ``backend``.

    NaN or Inf raise :class:`~thermalsynth_torch.checks.NonFiniteError` (libjpeg
    would take NaN for level 0 and kornia would spread it over its 8x8 block)."""
    require_finite("jpeg input", x)
    if backend == "opencv":
        return jpeg_opencv(x, quality)
    if backend == "kornia":
        return jpeg_kornia(x, quality)
    raise ValueError(f"unknown JPEG backend {backend!r}; expected one of {', '.join(JPEG_BACKENDS)}")


def block_support(support: Tensor, block: int = BLOCK) -> Tensor:
    """``(..., H, W)`` bool: True on every pixel of each ``block`` x ``block``
    cell (anchored at the origin) that contains a nonzero of ``support``."""
    h, w = support.shape[-2:]
    s = support.reshape(-1, 1, h, w).ne(0).to(torch.float32)
    cells = F.max_pool2d(s, kernel_size=block, stride=block, ceil_mode=True)
    full = cells.repeat_interleave(block, dim=-2).repeat_interleave(block, dim=-1)[..., :h, :w]
    return full.reshape(support.shape).bool()


def jpeg_foreground(fg: Tensor, support: Tensor, quality: int = 5, backend: str = "opencv",
                    origin: tuple[int, int] = (0, 0)) -> Tensor:
    """JPEG artifacts on a foreground that is black outside ``support``.

    Args:
        fg: ``(..., H, W)`` foreground, 8-bit levels, 0 where there is no person.
        support: ``(..., H, W)``, nonzero where the person's (blurred, noisy)
            foreground is; blocks without support come back exactly 0.
        quality: 1..100.
        backend: ``"opencv"`` or ``"kornia"``.
        origin: frame coordinates (y, x) of ``fg[..., 0, 0]``: a crop must start
            on the 8x8 grid so its blocks are the frame's blocks.
    """
    if origin[0] % BLOCK or origin[1] % BLOCK:
        raise ValueError(f"crop origin {origin} is not on the {BLOCK}x{BLOCK} JPEG grid")
    coded = jpeg_codec(fg, quality, backend)
    keep = block_support(support)
    return torch.where(keep, coded, torch.zeros_like(coded))
