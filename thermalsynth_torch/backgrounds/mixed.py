"""Several background sources in one, each giving a set share of the clips
(``background.source: mixed``), so that a user with a little real footage can
mix it in with the embedded procedural harbour.

The mixed source has :data:`N_SLOTS` clips. Source ``k`` owns a contiguous
run of slots whose length is its weight's share of :data:`N_SLOTS` (rounded
on the cumulative sum, so the runs tile the slots exactly), and slot ``s`` of
that run is the source's clip ``s mod len(source)``. A sample draws its slot
uniformly (as it draws the clip of any source), so the share of clips from
source ``k`` is its weight over the sum, to within 1 / N_SLOTS, and every clip
is a pure function of the slot: the seeding and sharding rules are unchanged.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .base import BackgroundClip, BackgroundSource

N_SLOTS = 4096
"""Clips of a mixed source (the weights' resolution is 1 / N_SLOTS)."""

__all__ = ["MixedSource", "N_SLOTS"]


class MixedSource:
    """``sources`` (each a :class:`~thermalsynth_torch.backgrounds.base.BackgroundSource`
    of the same frame size) sampled with ``weights`` (>= 0, sum > 0)."""

    def __init__(self, sources: Sequence[BackgroundSource], weights: Sequence[float],
                 names: Sequence[str] | None = None) -> None:
        if len(sources) == 0 or len(sources) != len(weights):
            raise ValueError(f"MixedSource: {len(sources)} sources but {len(weights)} weights")
        w = np.asarray(weights, dtype=np.float64)
        if not np.all(np.isfinite(w)) or (w < 0).any() or w.sum() <= 0:
            raise ValueError(f"MixedSource: weights must be finite, >= 0 and not all 0, got {list(weights)}")
        sizes = {tuple(s.frame_size) for s in sources}
        if len(sizes) != 1:
            raise ValueError(f"MixedSource: the sources' frame sizes differ: {sorted(sizes)}")
        self.sources = list(sources)
        self.names = list(names) if names is not None else [f"source{k}" for k in range(len(sources))]
        self.frame_size = tuple(sources[0].frame_size)
        self.bounds = np.rint(np.cumsum(w) / w.sum() * N_SLOTS).astype(np.int64)  # end slot of each run

    def __len__(self) -> int:
        return N_SLOTS

    def locate(self, index: int) -> tuple[int, int]:
        """``(source number, that source's clip index)`` of slot ``index``."""
        if not 0 <= index < N_SLOTS:
            raise IndexError(f"mixed background slot {index} out of range [0, {N_SLOTS})")
        k = int(np.searchsorted(self.bounds, index, side="right"))
        start = 0 if k == 0 else int(self.bounds[k - 1])
        return k, (index - start) % len(self.sources[k])

    def clip(self, index: int, n_frames: int) -> BackgroundClip:
        k, j = self.locate(index)
        c = self.sources[k].clip(j, n_frames)
        return dataclasses.replace(c, clip_id=f"{self.names[k]}:{c.clip_id}")
