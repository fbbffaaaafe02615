"""Common types of every background source.

A background source serves *clips*: ``T`` consecutive greyscale frames of the
real (or procedural) scene, 8-bit levels, in the order they were recorded, so
that waves, wires and clouds move consistently across the frames of a sample
(paper, section 3.1).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
from typing import Protocol

import numpy as np


@dataclasses.dataclass(frozen=True)
class BackgroundClip:
    """``T`` consecutive background frames and what is known about them.

    Attributes:
        frames: ``uint8`` array ``(T, H, W)``, 8-bit thermal levels (white = warm).
        clip_id: stable identifier of the clip (used in sample metadata).
        air_temperature_c: air temperature in degrees Celsius, when known
            (from LTD ``metadata.csv``), else ``None``.
        timestamp: recording date and time of the first frame, when known.
        occlusion: optional bool ``(H, W)``: pixels where something near the
            camera (pole, wires, railing) hides whatever stands behind it; a
            source that draws its own occluders (the procedural one) knows them.
        water_temperature_c: harbour water temperature in degrees Celsius,
            when known (the procedural conditions), else ``None``.
    """

    frames: np.ndarray
    clip_id: str
    air_temperature_c: float | None = None
    timestamp: _dt.datetime | None = None
    occlusion: np.ndarray | None = None
    water_temperature_c: float | None = None

    def __post_init__(self) -> None:
        f = self.frames
        if not isinstance(f, np.ndarray) or f.dtype != np.uint8 or f.ndim != 3:
            raise ValueError(
                f"BackgroundClip {self.clip_id!r}: frames must be a uint8 array (T, H, W), "
                f"got {type(f).__name__} {getattr(f, 'dtype', None)} shape {getattr(f, 'shape', None)}"
            )
        if f.shape[0] < 1:
            raise ValueError(f"BackgroundClip {self.clip_id!r}: needs at least one frame")

    @property
    def hour(self) -> float | None:
        """Time of day in hours [0, 24), when the timestamp is known."""
        if self.timestamp is None:
            return None
        t = self.timestamp
        return t.hour + t.minute / 60.0 + t.second / 3600.0


class BackgroundSource(Protocol):
    """Anything that can hand out background clips by index.

    ``len(source)`` is the number of distinct clips; ``source.clip(i, n_frames)``
    returns clip ``i`` (``0 <= i < len(source)``) with ``n_frames`` consecutive
    frames, all of shape ``frame_size`` ``(H, W)``.
    """

    frame_size: tuple[int, int]

    def __len__(self) -> int: ...

    def clip(self, index: int, n_frames: int) -> BackgroundClip: ...


def consecutive_windows(n_total: int, n_frames: int) -> list[int]:
    """Start indices of every window of ``n_frames`` consecutive frames in a
    sequence of ``n_total`` frames (frame order is kept, windows overlap)."""
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    return list(range(0, max(n_total - n_frames + 1, 0)))
