"""Photometric jitter of training batches (``train.augment_*``).

The generator draws a clip's tone once (``sensor.brightness``, ``contrast``,
``gamma``); under ``train.passes`` > 1 or ``auto`` the same stored clip is
trained on several times. The jitter gives each use of a clip its own gain,
gamma and offset, so the replays are not the same images again.

:func:`photometric_jitter` is the pure kernel, :meth:`PhotometricJitter.draw`
holds the random draws, :class:`PhotometricJitter` joins the two.
"""
from __future__ import annotations

import dataclasses
import math

import torch
from torch import Tensor


def photometric_jitter(x: Tensor, gain: Tensor, gamma: Tensor, offset: Tensor) -> Tensor:
    """``clamp(x ** gamma * gain + offset, 0, 1)`` per clip.

    ``x`` float (B, T, H, W) in [0, 1]; ``gain`` and ``gamma`` (B,), > 0;
    ``offset`` (B,) in units of the full range (1 = 255 levels). Monotone in
    ``x`` for every clip, and finite for finite input.
    """
    shape = (-1,) + (1,) * (x.ndim - 1)
    g, gm, o = (t.to(x.dtype).reshape(shape) for t in (gain, gamma, offset))
    return (x.clamp(0.0, 1.0) ** gm * g + o).clamp(0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class PhotometricJitter:
    """Per-clip ``gain`` (log-uniform in its range), ``gamma`` (log-uniform) and
    ``offset`` (uniform, 8-bit levels), drawn from a given generator."""

    gain: tuple[float, float] = (1.0, 1.0)
    gamma: tuple[float, float] = (1.0, 1.0)
    offset_levels: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_config(cls, tc) -> PhotometricJitter:
        return cls(tuple(tc.augment_gain), tuple(tc.augment_gamma), tuple(tc.augment_offset))

    @property
    def identity(self) -> bool:
        """True when every range is the identity: nothing is drawn or changed."""
        return self.gain == (1.0, 1.0) and self.gamma == (1.0, 1.0) and self.offset_levels == (0.0, 0.0)

    def draw(self, n: int, generator: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
        """``(gain, gamma, offset)``, each float32 (n,); offset in units of the full range."""
        def log_uniform(lo: float, hi: float) -> Tensor:
            return torch.empty(n).uniform_(math.log(lo), math.log(hi), generator=generator).exp()
        gain = log_uniform(*self.gain)
        gamma = log_uniform(*self.gamma)
        lo, hi = self.offset_levels
        offset = torch.empty(n).uniform_(lo / 255.0, hi / 255.0, generator=generator)
        return gain, gamma, offset

    def __call__(self, x: Tensor, generator: torch.Generator) -> Tensor:
        """``x`` (B, T, H, W) in [0, 1] jittered per clip (``x`` itself when :attr:`identity`)."""
        if self.identity:
            return x
        gain, gamma, offset = self.draw(x.shape[0], generator)
        return photometric_jitter(x, gain.to(x.device), gamma.to(x.device), offset.to(x.device))


__all__ = ["PhotometricJitter", "photometric_jitter"]
