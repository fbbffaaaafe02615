"""Regions of interest: the person's box plus a margin, aligned to the JPEG grid.

Work outside the person's box is wasted on a foreground that is black there,
so every post-processing stage can run on a crop. A crop gives results equal
to the full frame inside it when (a) it is aligned to the codec's block grid
anchored at the frame origin, and (b) neighbourhood filters read their halo
from the full frame. :class:`Box` and :func:`roi_box` provide both.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import Tensor

JPEG_ALIGN = 16
"""Alignment of ROI corners, pixels: a 16x16 MCU covers both libjpeg's 8x8
greyscale blocks and kornia's 4:2:0 colour MCU, so either codec sees the same
blocks in a crop as in the full frame."""


@dataclasses.dataclass(frozen=True)
class Box:
    """Half-open pixel box ``[y0, y1) x [x0, x1)`` in frame coordinates."""

    y0: int
    y1: int
    x0: int
    x1: int

    def __post_init__(self) -> None:
        if not (0 <= self.y0 < self.y1 and 0 <= self.x0 < self.x1):
            raise ValueError(f"empty or negative box {self}")

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def area(self) -> int:
        return self.height * self.width

    def slices(self) -> tuple[slice, slice]:
        """``(rows, cols)`` slices for ``tensor[..., rows, cols]``."""
        return slice(self.y0, self.y1), slice(self.x0, self.x1)

    def crop(self, x: Tensor) -> Tensor:
        """``x[..., y0:y1, x0:x1]`` (a view)."""
        r, c = self.slices()
        return x[..., r, c]

    def grow(self, pad: int, frame_size: tuple[int, int]) -> Box:
        """The box grown by ``pad`` pixels on every side, clipped to the frame."""
        h, w = frame_size
        return Box(max(self.y0 - pad, 0), min(self.y1 + pad, h), max(self.x0 - pad, 0), min(self.x1 + pad, w))

    @staticmethod
    def full(frame_size: tuple[int, int]) -> Box:
        return Box(0, frame_size[0], 0, frame_size[1])


def union_of(boxes) -> Box | None:
    """The smallest box holding every box of ``boxes`` (``None`` entries ignored); None if none."""
    b = [x for x in boxes if x is not None]
    if not b:
        return None
    return Box(min(x.y0 for x in b), max(x.y1 for x in b), min(x.x0 for x in b), max(x.x1 for x in b))


def intersection(a: Box | None, b: Box | None) -> Box | None:
    """The overlap of ``a`` and ``b``, or None when either is None or they do not overlap."""
    if a is None or b is None:
        return None
    y0, y1, x0, x1 = max(a.y0, b.y0), min(a.y1, b.y1), max(a.x0, b.x0), min(a.x1, b.x1)
    return Box(y0, y1, x0, x1) if y0 < y1 and x0 < x1 else None


def polygon_box(polygon, frame_size: tuple[int, int]) -> Box | None:
    """Pixel box of an image polygon ``(N, 2)`` of (x, y) pixels, clipped to
    ``frame_size`` (H, W): every pixel centre inside the polygon lies inside
    it; None when the clipped box is empty."""
    p = np.asarray(polygon, np.float64)
    h, w = frame_size
    y0, y1 = max(int(np.floor(p[:, 1].min())), 0), min(int(np.ceil(p[:, 1].max())) + 1, h)
    x0, x1 = max(int(np.floor(p[:, 0].min())), 0), min(int(np.ceil(p[:, 0].max())) + 1, w)
    return Box(y0, y1, x0, x1) if y0 < y1 and x0 < x1 else None


def mask_bbox(mask: Tensor) -> Box | None:
    """Tight box of the nonzero pixels of ``mask`` ``(..., H, W)`` over all
    leading dims (all frames of a clip share one ROI); ``None`` if empty."""
    m = mask.reshape(-1, *mask.shape[-2:]).ne(0).any(dim=0)
    rows = torch.nonzero(m.any(dim=1)).flatten()
    if rows.numel() == 0:
        return None
    cols = torch.nonzero(m.any(dim=0)).flatten()
    return Box(int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)


def align_box(box: Box, frame_size: tuple[int, int], align: int = JPEG_ALIGN) -> Box:
    """Expand ``box`` outwards to multiples of ``align`` from the frame origin,
    clipped to the frame (an edge block of a frame whose size is not a multiple
    of ``align`` stays partial, exactly as the codec sees it in the full frame)."""
    h, w = frame_size
    y0 = (box.y0 // align) * align
    x0 = (box.x0 // align) * align
    y1 = min(-(-box.y1 // align) * align, h)
    x1 = min(-(-box.x1 // align) * align, w)
    return Box(y0, y1, x0, x1)


def roi_box(mask: Tensor, margin: int, align: int = JPEG_ALIGN) -> Box | None:
    """The person's ROI: tight box of ``mask`` ``(..., H, W)``, grown by
    ``margin`` pixels and aligned to the JPEG grid; ``None`` when the mask is empty."""
    frame_size = (mask.shape[-2], mask.shape[-1])
    tight = mask_bbox(mask)
    if tight is None:
        return None
    return align_box(tight.grow(margin, frame_size), frame_size, align)
