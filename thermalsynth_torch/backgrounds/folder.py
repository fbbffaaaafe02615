"""Background frames from any folder of images (no LTD layout, no median).

Useful for already-extracted backgrounds, other cameras, or the real LTD test
frames.  Every folder (the root or any subfolder, at any depth) that directly
holds images is one *sequence*: its images in natural file-name order
(``img_2`` before ``img_10``) are consecutive frames.  Items are windows of
``n_frames`` consecutive frames that never cross a sequence boundary.
"""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .base import BackgroundClip, consecutive_windows
from .median import IMAGE_EXTENSIONS, list_images, natural_key, read_grey_image

__all__ = ["ImageFolderSource"]


def _sequence_folders(root: Path) -> list[Path]:
    """``root`` and its subfolders (hidden ones skipped), depth first, natural order."""
    folders = []
    for dirpath, dirnames, _ in os.walk(root):
        # Sorting in place makes os.walk descend in natural order too.
        dirnames[:] = sorted((d for d in dirnames if not d.startswith(".")), key=natural_key)
        folders.append(Path(dirpath))
    return folders


class ImageFolderSource:
    """Windows of consecutive greyscale frames read from a folder of images.

    Args:
        root: folder of 8-bit greyscale or colour images (png, jpg, jpeg, bmp,
            tif); colour is converted with ``cv2.COLOR_BGR2GRAY``.
        n_frames: window length (frames per clip), >= 1.
        frame_size: ``(H, W)`` to resize every frame to (``cv2.INTER_AREA``);
            ``None`` requires all frames to share one size.

    All frames are decoded once, at construction, and kept in memory as
    ``uint8`` (about H * W bytes per frame, 110 kB at 384x288).

    Raises:
        FileNotFoundError: ``root`` is not a folder.
        ValueError: no images, no sequence with ``n_frames`` frames, frames of
            different sizes (naming the first mismatching file), or a
            non-8-bit / unreadable image (naming the file; the
            ``UnreadableClipError`` raised is a ``ValueError``).
    """

    def __init__(
        self, root: str | os.PathLike, n_frames: int = 3, frame_size: tuple[int, int] | None = None
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"background image folder not found: {self.root}")
        if n_frames < 1:
            raise ValueError(f"n_frames must be >= 1, got {n_frames}")
        if frame_size is not None and (len(frame_size) != 2 or min(frame_size) < 1):
            raise ValueError(f"frame_size must be (H, W) with positive sizes, got {frame_size!r}")
        self.n_frames = int(n_frames)
        self._target = None if frame_size is None else (int(frame_size[0]), int(frame_size[1]))
        self._reference: tuple[Path, tuple[int, int]] | None = None

        self.sequence_names: list[str] = []
        self._sequences: list[np.ndarray] = []
        self._stems: list[list[str]] = []
        for folder in _sequence_folders(self.root):
            files = list_images(folder)
            if files:
                self.sequence_names.append(self._sequence_name(folder))
                self._sequences.append(np.stack([self._read(f) for f in files]))
                self._stems.append([f.stem for f in files])
        if not self._sequences:
            raise ValueError(
                f"no images ({', '.join(IMAGE_EXTENSIONS)}) in {self.root} or its subfolders"
            )
        self._windows = [
            (s, start)
            for s, seq in enumerate(self._sequences)
            for start in consecutive_windows(len(seq), self.n_frames)
        ]
        if not self._windows:
            longest = max(len(s) for s in self._sequences)
            raise ValueError(
                f"no image sequence in {self.root} has {self.n_frames} frames "
                f"(longest has {longest}); subfolders are separate sequences"
            )
        self.frame_size: tuple[int, int] = self._sequences[0].shape[1:]  # type: ignore[assignment]

    def _sequence_name(self, folder: Path) -> str:
        rel = folder.relative_to(self.root).as_posix()
        return self.root.name if rel == "." else rel

    def _read(self, path: Path) -> np.ndarray:
        img = read_grey_image(path)
        if self._target is not None:
            if img.shape != self._target:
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
        ``clip_id`` is ``"<sequence>/<first file stem>"``; no temperature or
        timestamp is known for plain folders."""
        n = self.n_frames if n_frames is None else int(n_frames)
        if not 1 <= n <= self.n_frames:
            raise ValueError(
                f"n_frames must be in [1, {self.n_frames}] for this source (built with n_frames={self.n_frames}), got {n}"
            )
        if not 0 <= index < len(self._windows):
            raise IndexError(f"background window {index} out of range [0, {len(self._windows)})")
        s, start = self._windows[index]
        return BackgroundClip(
            frames=self._sequences[s][start : start + n].copy(),
            clip_id=f"{self.sequence_names[s]}/{self._stems[s][start]}",
        )
