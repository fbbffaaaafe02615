"""How much a person stands out from what is around them: the contrast
statistic that calibrates the display mapping against real pedestrians.

Definition (one number per person and frame, 8-bit levels): the
``q``-th percentile (default 90) of the levels inside the person's region
minus the median of a ring of pixels ``ring_px`` = (1, 4) pixels outside the
region's bounding box. The percentile and the median make it robust to a few
hot pixels and to a thin wire crossing the ring. For a real pedestrian the
region is a tight annotated box (the box's own background pixels fall below
the 90th percentile as long as the person fills more than a tenth of it); for
a synthetic person it is the rendered mask, measured over the composite
frame, with the ring around the mask's bounding box, so both are the same
measurement of the same kind of image.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def ring_mask(frame_size: tuple[int, int], box: Sequence[int], ring_px: tuple[int, int] = (1, 4)) -> np.ndarray:
    """Bool (H, W) mask of the pixels whose Chebyshev distance to the
    inclusive box ``(x0, y0, x1, y1)`` is in ``[ring_px[0], ring_px[1]]``,
    clipped to the frame.

    >>> int(ring_mask((20, 20), (5, 5, 5, 5), (1, 1)).sum())
    8
    """
    h, w = int(frame_size[0]), int(frame_size[1])
    x0, y0, x1, y1 = (int(v) for v in box)
    lo, hi = int(ring_px[0]), int(ring_px[1])
    if not (0 <= x0 <= x1 < w and 0 <= y0 <= y1 < h):
        raise ValueError(f"box {tuple(box)} is not inside a {w}x{h} frame (x0 <= x1 < W, y0 <= y1 < H)")
    if not 1 <= lo <= hi:
        raise ValueError(f"ring_px must satisfy 1 <= inner <= outer, got {ring_px}")
    ys, xs = np.mgrid[0:h, 0:w]
    dx = np.maximum(np.maximum(x0 - xs, xs - x1), 0)
    dy = np.maximum(np.maximum(y0 - ys, ys - y1), 0)
    d = np.maximum(dx, dy)
    return (d >= lo) & (d <= hi)


def person_contrast(frame: np.ndarray, region: np.ndarray | Sequence[int], q: float = 90.0,
                    ring_px: tuple[int, int] = (1, 4)) -> float:
    """Contrast of one person in one frame, 8-bit levels (may be negative).

    ``frame``: (H, W) 8-bit levels. ``region``: an inclusive box
    ``(x0, y0, x1, y1)`` or a bool / {0, 1} (H, W) mask of the person's pixels
    (its ring is taken around the mask's bounding box and excludes the mask).
    """
    f = np.asarray(frame, dtype=np.float64)
    if f.ndim != 2:
        raise ValueError(f"person_contrast: frame must be (H, W), got shape {f.shape}")
    reg = np.asarray(region)
    if reg.ndim == 2:
        if reg.shape != f.shape:
            raise ValueError(f"person_contrast: mask shape {reg.shape} differs from the frame's {f.shape}")
        m = reg > 0.5
        if not m.any():
            raise ValueError("person_contrast: the mask is empty")
        rows, cols = np.nonzero(m.any(axis=1))[0], np.nonzero(m.any(axis=0))[0]
        box = (cols[0], rows[0], cols[-1], rows[-1])
        inside = f[m]
        ring = ring_mask(f.shape, box, ring_px) & ~m
    else:
        if reg.shape != (4,):
            raise ValueError("person_contrast: region must be a box (x0, y0, x1, y1) or an (H, W) mask, "
                             f"got shape {reg.shape}")
        x0, y0, x1, y1 = (int(v) for v in reg)
        inside = f[y0:y1 + 1, x0:x1 + 1].ravel()
        ring = ring_mask(f.shape, (x0, y0, x1, y1), ring_px)
    if not ring.any():
        raise ValueError("person_contrast: the ring around the region lies outside the frame")
    return float(np.percentile(inside, q) - np.median(f[ring]))


def visible_contrast(change: np.ndarray, mask: np.ndarray, n_px: int) -> float:
    """How strongly at least ``n_px`` of the person's pixels show in one frame,
    8-bit levels (>= 0): the largest, over frames, of the ``n_px``-th largest
    absolute level change ``|change|`` inside ``mask``; 0.0 when no frame has
    ``n_px`` masked pixels.

    ``change``: (T, H, W) the composite minus the background without the
    person, 8-bit levels (what the person adds, post-processing and
    compositing included); ``mask``: (T, H, W) bool, the person's pixels.
    Unlike :func:`person_contrast` this needs the background without the
    person, which only a synthetic clip has: it is the label's test of
    whether a fall can be seen at all (``dataset.min_visible_contrast``).

    >>> c = np.zeros((1, 4, 4)); c[0, 0, :3] = (30.0, -20.0, 5.0)
    >>> visible_contrast(c, c != 0, 2)
    20.0
    """
    d = np.abs(np.asarray(change, dtype=np.float64))
    m = np.asarray(mask, dtype=bool)
    if d.ndim != 3 or m.shape != d.shape:
        raise ValueError(f"visible_contrast: change and mask must be the same (T, H, W), got {d.shape} and {m.shape}")
    if n_px < 1:
        raise ValueError(f"visible_contrast: n_px must be >= 1, got {n_px}")
    best = 0.0
    for dt, mt in zip(d, m, strict=True):
        vals = dt[mt]
        if vals.size >= n_px:
            best = max(best, float(np.partition(vals, vals.size - n_px)[vals.size - n_px]))
    return best


__all__ = ["person_contrast", "ring_mask", "visible_contrast"]
