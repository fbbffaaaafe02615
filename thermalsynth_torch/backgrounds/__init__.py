"""Background sources (paper section 3.1): LTD temporal medians, image folders,
and the embedded procedural harbour.

:func:`make_background_source` builds the source a config names. Modules are
imported lazily so that importing the package stays cheap.
"""
from __future__ import annotations

from .base import BackgroundClip, BackgroundSource

__all__ = ["BackgroundClip", "BackgroundSource", "make_background_source"]


def make_background_source(cfg, n_frames: int | None = None, frame_size: tuple[int, int] | None = None):
    """The background source of ``cfg`` (a :class:`~thermalsynth_torch.config.Config`).

    ``frame_size`` (H, W) defaults to the camera's image size; ``n_frames`` to
    ``cfg.clip.n_frames``.
    """
    bg = cfg.background
    n_frames = cfg.clip.n_frames if n_frames is None else n_frames
    frame_size = (cfg.camera.height, cfg.camera.width) if frame_size is None else frame_size
    if bg.source == "procedural":
        from .procedural import ProceduralHarbourSource

        return ProceduralHarbourSource(n_clips=bg.n_clips, frame_size=frame_size, seed=bg.seed, n_frames=n_frames)
    if bg.source == "folder":
        from .folder import ImageFolderSource

        return ImageFolderSource(bg.path, n_frames=n_frames, frame_size=frame_size)
    if bg.source == "ltd":
        from .ltd import LTDBackgroundSource

        return LTDBackgroundSource(bg.path, n_frames=n_frames)
    raise ValueError(f"background.source: unknown source {bg.source!r}")
