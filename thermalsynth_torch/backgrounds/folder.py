"""Background frames from any folder of images (no LTD layout, no median).

Useful for already-extracted backgrounds, other cameras, or the real LTD test
frames.  Every folder (the root or any subfolder, at any depth) that directly
holds images is one *sequence*: its images in natural file-name order
(``img_2`` before ``img_10``) are consecutive frames.  Items are windows of
``n_frames`` consecutive frames that never cross a sequence boundary.

With ``stills=True`` every image is a clip of its own: the frame repeated
``n_frames`` times (a real still as a background clip; the sensor model,
``config.SensorConfig``, then adds the shake and noise a real video has).
"""
from __future__ import annotations

import datetime as _dt
import os
import re
import warnings
from pathlib import Path

import cv2
import numpy as np

from ..imagefiles import IMAGE_EXTENSIONS, list_images, natural_key, read_grey
from .base import BackgroundClip, consecutive_windows

__all__ = ["ImageFolderSource", "ResizedFramesWarning", "image_sequences", "check_image_folder"]


class ResizedFramesWarning(UserWarning):
    """Warned once per :class:`ImageFolderSource` whose frames are resized."""


def image_sequences(root: str | os.PathLike, n_frames: int) -> list[tuple[Path, list[Path]]]:
    """The sequences under ``root`` without reading a frame: ``(folder, its
    image files in natural order)`` for ``root`` and every subfolder (hidden
    ones skipped, depth first, natural order) that directly holds images.

    Raises:
        FileNotFoundError: ``root`` is not a folder.
        ValueError: no image files, or no sequence of ``n_frames`` frames
            (>= 1).
    """
    root = Path(root)
    if not root.is_dir():
        what = "a file, not a folder" if root.exists() else "no such folder"
        raise FileNotFoundError(f"{root}: {what} (expected a folder of images)")
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    sequences = []
    for dirpath, dirnames, _ in os.walk(root):
        # Sorting in place makes os.walk descend in natural order too.
        dirnames[:] = sorted((d for d in dirnames if not d.startswith(".")), key=natural_key)
        files = list_images(dirpath)
        if files:
            sequences.append((Path(dirpath), files))
    if not sequences:
        raise ValueError(f"{root}: holds no image files ({', '.join(IMAGE_EXTENSIONS)}), nor do its subfolders")
    longest = max(len(files) for _, files in sequences)
    if longest < n_frames:
        raise ValueError(
            f"{root}: no image sequence has {n_frames} frames (longest has {longest}); "
            "subfolders are separate sequences"
        )
    return sequences


def check_image_folder(root: str | os.PathLike, n_frames: int) -> None:
    """What :class:`ImageFolderSource` would refuse, found cheaply: the
    checks of :func:`image_sequences` plus decoding the first image (not
    every frame). Raises ``FileNotFoundError`` or ``ValueError`` naming the
    folder or file."""
    read_grey(image_sequences(root, n_frames)[0][1][0])


class ImageFolderSource:
    """Windows of consecutive greyscale frames read from a folder of images.

    Args:
        root: folder of 8-bit grey or RGB images (any of
            :data:`~thermalsynth_torch.imagefiles.IMAGE_EXTENSIONS`, read by
            :func:`~thermalsynth_torch.imagefiles.read_grey`).
        n_frames: window length (frames per clip), >= 1.
        frame_size: ``(H, W)`` to resize every frame to (``cv2.INTER_AREA``),
            with one :class:`ResizedFramesWarning` naming the first resized
            file, its size and the target size; ``None`` requires all frames
            to share one size.

    All frames are decoded once, at construction, and kept in memory as
    ``uint8`` (about H * W bytes per frame, 110 kB at 384x288).

    Raises:
        FileNotFoundError: ``root`` is not a folder.
        ValueError: no images, no sequence with ``n_frames`` frames, frames of
            different sizes (naming the first mismatching file), or a
            non-8-bit / unreadable image (naming the file; the
            :class:`~thermalsynth_torch.imagefiles.ImageFileError` raised is a
            ``ValueError``).
    """

    def __init__(
        self, root: str | os.PathLike, n_frames: int = 3, frame_size: tuple[int, int] | None = None,
        stills: bool = False,
    ) -> None:
        self.root = Path(root)
        if frame_size is not None and (len(frame_size) != 2 or min(frame_size) < 1):
            raise ValueError(f"frame_size must be (H, W) with positive sizes, got {frame_size!r}")
        self.n_frames = int(n_frames)
        self._target = None if frame_size is None else (int(frame_size[0]), int(frame_size[1]))
        self._reference: tuple[Path, tuple[int, int]] | None = None
        self._resized: list[tuple[Path, tuple[int, int]]] = []
        self.stills = bool(stills)

        sequences = image_sequences(self.root, 1 if self.stills else n_frames)
        self.sequence_names = [self._sequence_name(folder) for folder, _ in sequences]
        self._sequences = [np.stack([self._read(f) for f in files]) for _, files in sequences]
        self._stems = [[f.stem for f in files] for _, files in sequences]
        self._windows = [
            (s, start)
            for s, seq in enumerate(self._sequences)
            for start in (range(len(seq)) if self.stills else consecutive_windows(len(seq), self.n_frames))
        ]
        if self._resized:
            (path, (h, w)), (th, tw) = self._resized[0], self._target
            n, total = len(self._resized), sum(len(s) for s in self._sequences)
            warnings.warn(
                f"{path} is {w}x{h} (W x H), resized to {tw}x{th}; "
                f"{n} of {total} frames in {self.root} are resized",
                ResizedFramesWarning,
                stacklevel=2,
            )
        self.frame_size: tuple[int, int] = self._sequences[0].shape[1:]  # type: ignore[assignment]

    def _sequence_name(self, folder: Path) -> str:
        rel = folder.relative_to(self.root).as_posix()
        return self.root.name if rel == "." else rel

    def _read(self, path: Path) -> np.ndarray:
        img = read_grey(path)
        if self._target is not None:
            if img.shape != self._target:
                self._resized.append((path, img.shape))
                h, w = self._target
                img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            return img
        if self._reference is None:
            self._reference = (path, img.shape)
        elif img.shape != self._reference[1]:
            ref_path, (rh, rw) = self._reference
            raise ValueError(
                f"{path} is {img.shape[1]}x{img.shape[0]} (W x H) but {ref_path} is {rw}x{rh}; "
                "pass frame_size=(H, W) to resize all frames"
            )
        return img

    def __len__(self) -> int:
        return len(self._windows)

    def clip(self, index: int, n_frames: int | None = None) -> BackgroundClip:
        """Window ``index``: ``n_frames`` (default and at most ``self.n_frames``)
        consecutive frames, ``uint8 (n_frames, H, W)``, in file order.
        ``clip_id`` is ``"<sequence>/<first file stem>"``; no temperature is
        known for plain folders, and a timestamp only where the file name
        follows the LTD naming (:func:`ltd_name_timestamp`)."""
        n = self.n_frames if n_frames is None else int(n_frames)
        if not 1 <= n <= self.n_frames:
            raise ValueError(
                f"n_frames must be in [1, {self.n_frames}] for this source "
                f"(built with n_frames={self.n_frames}), got {n}"
            )
        if not 0 <= index < len(self._windows):
            raise IndexError(f"background window {index} out of range [0, {len(self._windows)})")
        s, start = self._windows[index]
        frames = (np.repeat(self._sequences[s][start : start + 1], n, axis=0) if self.stills
                  else self._sequences[s][start : start + n].copy())
        return BackgroundClip(
            frames=frames,
            clip_id=f"{self.sequence_names[s]}/{self._stems[s][start]}",
            timestamp=ltd_name_timestamp(self._stems[s][start]),
        )


_LTD_NAME = re.compile(r"^(\d{4})(\d{2})(\d{2})_clip_\d+_(\d{2})(\d{2})")


def ltd_name_timestamp(stem: str) -> _dt.datetime | None:
    """The recording date and time an LTD file name carries
    (``YYYYMMDD_clip_<n>_<HHMM>...``, e.g. ``20210213_clip_25_1123_img_5``:
    2021-02-13 11:23), or None for any other name or an impossible date."""
    m = _LTD_NAME.match(stem)
    if m is None:
        return None
    try:
        return _dt.datetime(*(int(g) for g in m.groups()))
    except ValueError:
        return None
