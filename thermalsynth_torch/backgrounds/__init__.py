"""Background sources (paper section 3.1): LTD temporal medians, image folders,
and the embedded procedural harbour.

:func:`make_background_source` builds the source a config names;
:func:`check_source` checks, cheaply and in the parent process, that it can be
built. Modules are imported lazily so that importing the package stays cheap.
"""
from __future__ import annotations

from .base import BackgroundClip, BackgroundSource

__all__ = ["BackgroundClip", "BackgroundSource", "check_source", "make_background_source"]


def make_background_source(cfg, n_frames: int | None = None, frame_size: tuple[int, int] | None = None):
    """The background source of ``cfg`` (a :class:`~thermalsynth_torch.config.Config`).

    ``frame_size`` (H, W) defaults to the camera's image size; ``n_frames`` to
    ``cfg.clip.n_frames``.
    """
    bg = cfg.background
    n_frames = cfg.clip.n_frames if n_frames is None else n_frames
    frame_size = (cfg.camera.height, cfg.camera.width) if frame_size is None else frame_size
    if bg.source == "mixed":
        from .mixed import MixedSource

        parts = [_make_one(bg, src, path, n_frames, frame_size) for src, _, path in bg.mix]
        names = [f"{k}.{src}" for k, (src, _, _) in enumerate(bg.mix)]
        return MixedSource(parts, [w for _, w, _ in bg.mix], names)
    return _make_one(bg, bg.source, bg.path, n_frames, frame_size)


def _make_one(bg, source: str, path: str | None, n_frames: int, frame_size: tuple[int, int]):
    if source == "procedural":
        from .procedural import ProceduralHarbourSource, ProceduralParams

        return ProceduralHarbourSource(n_clips=bg.n_clips, frame_size=frame_size, seed=bg.seed, n_frames=n_frames,
                                       params=ProceduralParams(dt_s=bg.frame_interval_s, look=bg.look,
                                                               scene_reflection=tuple(bg.scene_reflection)))
    if source in ("folder", "stills"):
        from .folder import ImageFolderSource

        return ImageFolderSource(path, n_frames=n_frames, frame_size=frame_size, stills=source == "stills")
    if source == "ltd":
        from .ltd import LTDBackgroundSource

        return LTDBackgroundSource(path, n_frames=n_frames)
    raise ValueError(f"background.source: unknown source {source!r}")


def check_source(cfg) -> None:
    """Fail now, in one line, where :func:`make_background_source` would fail
    later inside a loader worker: ``background.path`` is not a folder, holds no
    image files (``folder``; or no sequence of ``clip.n_frames`` of them, or its
    first image does not decode), or holds no clips cache (``ltd``; or no clip
    of ``clip.n_frames`` frames).

    Cheap: lists file names and reads at most one file (the first image, or the
    cache's ``index.json``); a bad frame further on still fails at its sample.

    Raises:
        ConfigError: ``"background.path: <path>: <what was expected>"``.
    """
    from ..config import ConfigError  # local: config imports torch

    bg = cfg.background
    entries = [(f"background.mix[{k}]", src, path) for k, (src, _, path) in enumerate(bg.mix)] \
        if bg.source == "mixed" else [("background.path", bg.source, bg.path)]
    for key, source, path in entries:
        try:
            if source in ("folder", "stills"):
                from .folder import check_image_folder

                check_image_folder(path, 1 if source == "stills" else cfg.clip.n_frames)
            elif source == "ltd":
                from .ltd import LTDBackgroundSource

                LTDBackgroundSource(path, n_frames=cfg.clip.n_frames)  # reads index.json only
        except (OSError, ValueError) as e:
            raise ConfigError(f"{key}: {str(e).strip()}") from None
