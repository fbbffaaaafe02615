"""Screen compositing of the foreground onto the background (paper Eq. 5)."""
from __future__ import annotations

from torch import Tensor

from .checks import require_finite


def screen_composite(fg: Tensor, bg: Tensor, white: float = 255.0) -> Tensor:
    """Eq. 5, ``C = 255 - (255 - F)(255 - B) / 255``, element-wise.

    ``fg`` and ``bg`` are broadcastable tensors in [0, ``white``] (8-bit levels
    by default). ``F = 0`` gives ``B`` exactly for integer-valued ``B``;
    ``F = white`` gives ``white``. The mode never darkens: ``C >= max(F, B)``.
    NaN or Inf in either input raises :class:`~thermalsynth_torch.checks.NonFiniteError`.
    """
    require_finite("screen_composite fg", fg)
    require_finite("screen_composite bg", bg)
    return screen_unchecked(fg, bg, white)


def screen_unchecked(fg: Tensor, bg: Tensor, white: float = 255.0) -> Tensor:
    """:func:`screen_composite` without the input checks, for a caller that has
    checked (or computed) both inputs itself."""
    return white - (white - fg) * (white - bg) / white
