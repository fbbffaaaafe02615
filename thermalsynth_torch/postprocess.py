"""Foreground post-processing and compositing (paper section 3.4).

Applied to the synthetic foreground only (a shaded person on black, in 8-bit
levels), in the paper's order:

1. :func:`gaussian_blur` -- 3x3 Gaussian (kornia); the default sigma
   (``BLUR_SIGMA_121``) makes the kernel exactly the binomial [1, 2, 1] / 4.
2. :func:`noise_lerp` -- ``F + a * m * (U - F)`` with ``U`` uniform in
   [low, high] levels and ``m`` the person mask: noise on the person only.
   ``U`` is a counter-based hash of (seed, frame, y, x), so a crop draws the
   very numbers the full frame would, and a sample's noise depends on its seed
   alone, whatever the worker.
3. :func:`~thermalsynth_torch.jpeg.jpeg_foreground` -- JPEG at quality 5,
   blocks without person reset to 0.
4. :func:`~thermalsynth_torch.composite.screen_composite` -- Eq. 5.

:func:`degrade_and_composite` runs the chain on the person's ROI only (box
plus margin aligned to the 16x16 grid) with results equal to the full frame
inside it; outside it the output is the background, bit for bit.
All tensors are ``(B, T, H, W)`` (any leading dims work), float, CPU or CUDA.
"""
from __future__ import annotations

import functools
import inspect
import math

import torch
from torch import Tensor, nn

from .checks import require_finite
from .composite import screen_unchecked
from .jpeg import jpeg_foreground
from .roi import Box, roi_box

_MASK32 = 0xFFFFFFFF

BLUR_SIGMA_121 = 0.8493218
"""Gaussian sigma, pixels, that makes kornia's 3x3 kernel exactly [1, 2, 1] / 4
in float32: exp(-1 / (2 sigma^2)) = 1/2, i.e. sigma = 1 / sqrt(2 ln 2), to 7 decimals."""


@functools.lru_cache(maxsize=16)
def _power_of_two_taps(kernel_size: int, sigma: float) -> tuple[float, ...] | None:
    """kornia's float32 1D Gaussian taps (what :func:`gaussian_blur` convolves with)
    when every one is a power of two, as the default [1, 2, 1] / 4 is; else None."""
    from kornia.filters import get_gaussian_kernel1d

    taps = get_gaussian_kernel1d(kernel_size, float(sigma)).reshape(-1).tolist()
    return tuple(taps) if all(t > 0.0 and math.frexp(t)[0] == 0.5 for t in taps) else None


def _blur_by_slices(flat: Tensor, taps: tuple[float, ...], border: str) -> Tensor:
    """The separable blur of ``flat`` (N, 1, H, W) as sums of shifted slices, along W then H.

    With power-of-two taps every product is exact, so only the order of the
    additions could differ from kornia's conv2d: the taps are summed in kernel
    order, as conv2d does on the CPU (tests compare the two bit for bit). A
    3x3 blur of a person's ROI took 0.08 against 0.5-1.8 ms through kornia,
    whose kernel set-up and conv2d call dominate at this size. On CUDA the
    same exact float32 sums run (no TF32 convolution), so the result may
    differ from cuDNN's by its rounding, not from the CPU's."""
    r = len(taps) // 2
    h, w = flat.shape[-2:]
    p = torch.nn.functional.pad(flat, (r, r, r, r), mode=border)
    acc = p[..., :, 0:w] * taps[0]
    for k in range(1, len(taps)):
        acc = acc + p[..., :, k:k + w] * taps[k]
    out = acc[..., 0:h, :] * taps[0]
    for k in range(1, len(taps)):
        out = out + acc[..., k:k + h, :] * taps[k]
    return out


def gaussian_blur(x: Tensor, kernel_size: int = 3, sigma: float = BLUR_SIGMA_121) -> Tensor:
    """Gaussian blur of each ``(H, W)`` image of ``x`` ``(..., H, W)``.

    Borders are reflected. ``sigma == 0`` or ``kernel_size == 1`` returns ``x``.
    Kernels whose taps are powers of two (the default [1, 2, 1] / 4) are applied
    as shifted sums of slices, kornia's result to the bit; others through kornia.
    """
    from kornia.filters import gaussian_blur2d

    if kernel_size < 1 or kernel_size % 2 == 0:
        raise ValueError(f"blur kernel_size must be a positive odd integer, got {kernel_size}")
    if sigma < 0:
        raise ValueError(f"blur sigma must be >= 0, got {sigma}")
    if sigma == 0 or kernel_size == 1:
        return x
    h, w = x.shape[-2:]
    flat = x.reshape(-1, 1, h, w)
    # reflect padding needs at least pad+1 pixels; tiny crops fall back to replicate.
    border = "reflect" if min(h, w) > kernel_size // 2 else "replicate"
    taps = _power_of_two_taps(kernel_size, float(sigma)) if x.dtype == torch.float32 else None
    if taps is not None:
        return _blur_by_slices(flat, taps, border).reshape(x.shape)
    out = gaussian_blur2d(flat, (kernel_size, kernel_size), (sigma, sigma), border_type=border)
    return out.reshape(x.shape)


def _mix32(x: Tensor) -> Tensor:
    """A 32-bit integer finaliser (lowbias32) on int64 tensors holding uint32."""
    x = x ^ (x >> 16)
    x = (x * 0x7FEB352D) & _MASK32
    x = x ^ (x >> 15)
    x = (x * 0x846CA68B) & _MASK32
    return x ^ (x >> 16)


def hash_uniform(seed: Tensor | int, frame: Tensor, y: Tensor, x: Tensor) -> Tensor:
    """Uniform numbers in [0, 1) as a pure function of integer (seed, frame, y, x).

    All arguments broadcast; the result is float32 on their device. Counter-based,
    so any crop of the frame reproduces the full-frame values.
    """
    seed = torch.as_tensor(seed, dtype=torch.int64, device=frame.device) & _MASK32
    h = _mix32(seed ^ 0x9E3779B9)
    h = _mix32(h ^ (frame.to(torch.int64) & _MASK32))
    h = _mix32(h ^ (y.to(torch.int64) & _MASK32))
    h = _mix32(h ^ (x.to(torch.int64) & _MASK32))
    return (h >> 8).to(torch.float32) * (1.0 / (1 << 24))


def noise_lerp(fg: Tensor, mask: Tensor, amount: float, seed: Tensor | int = 0, low: float = 0.0,
               high: float = 255.0, origin: tuple[int, int] = (0, 0)) -> Tensor:
    """Lerp the foreground towards uniform noise on the person only.

    Args:
        fg: ``(B, T, H, W)`` foreground, 8-bit levels.
        mask: broadcastable to ``fg``, person coverage in [0, 1].
        amount: lerp weight in [0, 1]; 0 returns ``fg``.
        seed: int, or int64 tensor ``(B,)`` (one seed per sample).
        low, high: range of the uniform noise, 8-bit levels.
        origin: frame coordinates (y, x) of ``fg[..., 0, 0]`` when ``fg`` is a crop.
    """
    if not 0.0 <= amount <= 1.0:
        raise ValueError(f"noise amount must be in [0, 1], got {amount}")
    if low > high:
        raise ValueError(f"noise low {low} is above high {high}")
    if amount == 0.0:
        return fg
    if fg.ndim != 4:
        raise ValueError(f"noise_lerp expects (B, T, H, W), got shape {tuple(fg.shape)}")
    b, t, h, w = fg.shape
    dev = fg.device
    seeds = torch.as_tensor(seed, dtype=torch.int64, device=dev).reshape(-1, 1, 1, 1)
    if seeds.shape[0] not in (1, b):
        raise ValueError(f"noise seed must be a scalar or have one value per sample ({b}), got {seeds.shape[0]}")
    fr = torch.arange(t, device=dev).view(1, t, 1, 1)
    yy = torch.arange(origin[0], origin[0] + h, device=dev).view(1, 1, h, 1)
    xx = torch.arange(origin[1], origin[1] + w, device=dev).view(1, 1, 1, w)
    u = hash_uniform(seeds, fr, yy, xx).to(fg.dtype)
    noise = low + (high - low) * u
    return fg + (amount * mask.to(fg.dtype)) * (noise - fg)


def degrade_foreground(fg: Tensor, mask: Tensor, seed: Tensor | int = 0, blur_kernel: int = 3,
                       blur_sigma: float = BLUR_SIGMA_121, noise_amount: float = 0.1, noise_low: float = 0.0,
                       noise_high: float = 255.0, jpeg_quality: int = 5, jpeg_backend: str = "opencv",
                       origin: tuple[int, int] = (0, 0)) -> Tensor:
    """Blur, noise and JPEG (steps 1-3) on a full frame or an aligned crop.

    ``fg`` and ``mask`` are ``(B, T, H, W)``; a crop's blur halo must already be
    included by the caller (see :func:`degrade_and_composite`).
    """
    require_finite("degrade_foreground fg", fg)
    require_finite("degrade_foreground mask", mask)
    return _degrade(fg, mask, seed, blur_kernel, blur_sigma, noise_amount, noise_low, noise_high, jpeg_quality,
                    jpeg_backend, origin)


def _degrade(fg: Tensor, mask: Tensor, seed: Tensor | int, blur_kernel: int, blur_sigma: float,
             noise_amount: float, noise_low: float, noise_high: float, jpeg_quality: int, jpeg_backend: str,
             origin: tuple[int, int]) -> Tensor:
    """:func:`degrade_foreground` on inputs the caller has checked."""
    x = gaussian_blur(fg, blur_kernel, blur_sigma)
    x = noise_lerp(x, mask, noise_amount, seed, noise_low, noise_high, origin)
    # The support is the blurred foreground: the blur spreads the person one
    # pixel past its mask, and those pixels must reach the codec.
    support = (x > 0) | (mask > 0)
    return jpeg_foreground(x, support, jpeg_quality, jpeg_backend, origin)


_DEGRADE_DEFAULTS = {k: v.default for k, v in inspect.signature(degrade_foreground).parameters.items()
                     if k not in ("fg", "mask", "seed", "origin")}
"""The post-processing settings :func:`degrade_and_composite` fills in (blur, noise, JPEG)."""


COMPOSITES = ("screen", "over")
"""How the degraded foreground meets the background: ``screen`` (Eq. 5, never
darker than the background) or ``over`` (premultiplied alpha,
``C = B (1 - a) + F'`` with ``a`` the mask blurred like the foreground and
``F'`` the degraded premultiplied foreground: a person colder than the
background shows darker; the ``agc`` display)."""


def _composite(x: Tensor, mask: Tensor, bg: Tensor, mode: str, blur_kernel: int, blur_sigma: float) -> Tensor:
    """``x`` (degraded foreground) onto ``bg``; ``mask`` the unblurred coverage (``over`` only)."""
    if mode == "screen":
        return screen_unchecked(x, bg)
    alpha = gaussian_blur(mask, blur_kernel, blur_sigma)
    return (bg * (1.0 - alpha) + x).clamp(0.0, 255.0)


def degrade_and_composite(fg: Tensor, mask: Tensor, bg: Tensor, seed: Tensor | int = 0,
                          use_roi: bool = True, roi_margin: int = 8, composite: str = "screen", **params) -> Tensor:
    """Post-process the foreground and composite it onto ``bg`` (``composite``:
    one of :data:`COMPOSITES`; ``screen`` is the paper's Eq. 5).

    Args:
        fg: ``(B, T, H, W)`` shaded foreground, 8-bit levels, 0 off the person.
        mask: ``(B, T, H, W)`` person coverage in [0, 1].
        bg: ``(B, T, H, W)`` background, 8-bit levels.
        seed: noise seed(s), see :func:`noise_lerp`.
        use_roi: process only the ROI (union box over the batch); equal to the
            full-frame result, and exactly ``bg`` outside the ROI.
        roi_margin: pixels added around the person before grid alignment.
        **params: :func:`degrade_foreground` settings.

    Returns:
        ``(B, T, H, W)`` composite, 8-bit levels (float).
    """
    if fg.shape != mask.shape or fg.shape != bg.shape:
        raise ValueError(
            f"fg, mask and bg must have one shape, got {tuple(fg.shape)}, {tuple(mask.shape)}, {tuple(bg.shape)}"
        )
    # Checked here on the whole frame, once: the ROI path would skip a NaN
    # outside the person's box and hand the caller a background that still
    # holds it. The steps below then run unchecked.
    for name, t in (("fg", fg), ("mask", mask), ("bg", bg)):
        require_finite(f"degrade_and_composite {name}", t)
    if composite not in COMPOSITES:
        raise ValueError(f"composite must be one of {COMPOSITES}, got {composite!r}")
    frame = (fg.shape[-2], fg.shape[-1])
    p = {**_DEGRADE_DEFAULTS, **params}
    if not use_roi:
        return _composite(_degrade(fg, mask, seed, origin=(0, 0), **p), mask, bg, composite, p["blur_kernel"],
                          p["blur_sigma"])
    box = roi_box(mask, roi_margin)
    if box is None:
        # Nothing of the person is in view: no blur, noise or JPEG to do.
        return bg.clone()
    halo = p["blur_kernel"] // 2
    outer = box.grow(halo, frame)
    inner = Box(box.y0 - outer.y0, box.y1 - outer.y0, box.x0 - outer.x0, box.x1 - outer.x0)
    fg_box = inner.crop(gaussian_blur(outer.crop(fg), p["blur_kernel"], p["blur_sigma"]))
    x = _degrade(fg_box, box.crop(mask), seed, origin=(box.y0, box.x0), **{**p, "blur_kernel": 1, "blur_sigma": 0.0})
    out = bg.clone()
    r, c = box.slices()
    if composite == "screen":
        out[..., r, c] = screen_unchecked(x, box.crop(bg))
    else:
        alpha = inner.crop(gaussian_blur(outer.crop(mask), p["blur_kernel"], p["blur_sigma"]))
        out[..., r, c] = (box.crop(bg) * (1.0 - alpha) + x).clamp(0.0, 255.0)
    return out


def composite_mode(shader_cfg) -> str:
    """The composite of a :class:`~thermalsynth_torch.config.ShaderConfig`'s
    display: ``over`` for ``agc`` (a person may be darker than the scene),
    the paper's ``screen`` otherwise."""
    return "over" if shader_cfg.display == "agc" else "screen"


class ForegroundPipeline(nn.Module):
    """Module form of :func:`degrade_and_composite` holding the config settings."""

    def __init__(self, blur_kernel: int = 3, blur_sigma: float = BLUR_SIGMA_121, noise_amount: float = 0.1,
                 noise_low: float = 0.0, noise_high: float = 255.0, jpeg_quality: int = 5,
                 jpeg_backend: str = "opencv", roi_margin: int = 8, use_roi: bool = True,
                 composite: str = "screen") -> None:
        super().__init__()
        if composite not in COMPOSITES:
            raise ValueError(f"composite must be one of {COMPOSITES}, got {composite!r}")
        self.composite = composite
        self.params = dict(blur_kernel=blur_kernel, blur_sigma=blur_sigma, noise_amount=noise_amount,
                           noise_low=noise_low, noise_high=noise_high, jpeg_quality=jpeg_quality,
                           jpeg_backend=jpeg_backend)
        self.roi_margin = roi_margin
        self.use_roi = use_roi

    @classmethod
    def from_config(cls, cfg, composite: str = "screen") -> ForegroundPipeline:
        """From a :class:`~thermalsynth_torch.config.PostprocessConfig` (``composite``:
        see :data:`COMPOSITES`; :func:`composite_mode` gives the config's)."""
        return cls(cfg.blur_kernel, cfg.blur_sigma, cfg.noise_amount, cfg.noise_low, cfg.noise_high,
                   cfg.jpeg_quality, cfg.jpeg_backend, cfg.roi_margin, cfg.use_roi, composite)

    def forward(self, fg: Tensor, mask: Tensor, bg: Tensor, seed: Tensor | int = 0) -> Tensor:
        return degrade_and_composite(fg, mask, bg, seed, self.use_roi, self.roi_margin, self.composite,
                                     **self.params)
