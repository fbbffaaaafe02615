"""Frame reading, 1 FPS sampling and the temporal median of background extraction.

Paper, section 3.1: every 2-minute LTD clip is first sampled coarsely at 1 FPS,
then the per-pixel temporal median over all sampled frames replaces the harbour
area, so people and boats vanish there while waves, wires and clouds outside
the harbour mask keep moving from frame to frame.

All frames here are ``uint8`` greyscale, 8-bit thermal levels 0..255 (white =
warm), arrays ``(H, W)`` or stacks ``(N, H, W)``.

Even ``N`` rule: the median is the *lower median*, the ``(N // 2)``-th smallest
of the ``N`` values (0-based index ``(N - 1) // 2``).  It equals ``np.median``
for odd ``N``; for even ``N`` it is the smaller of the two middle values.  It is
always a level that was actually observed at that pixel, so no rounding rule is
needed and no blend of two different scene states is invented.
"""
from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ..imagefiles import IMAGE_EXTENSIONS, ImageFileError, list_images, read_grey

__all__ = [
    "UnreadableClipError",
    "UnreadableClipWarning",
    "lower_median",
    "median_background",
    "read_frame_folder",
    "sample_video_1fps",
    "load_harbour_mask",
    "warn_unreadable",
    "stack_frames",
]


class UnreadableClipError(ValueError):
    """A clip (video file, frame folder or one of its images) cannot be read.

    Attributes:
        path: the file or folder that failed.
        reason: what went wrong, in words.
    """

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"cannot read {self.path}: {reason}")


class UnreadableClipWarning(UserWarning):
    """Warned when a batch job skips an unreadable clip instead of stopping."""


# --------------------------------------------------------------------------- median


def lower_median(stack: np.ndarray, axis: int = 0) -> np.ndarray:
    """Exact lower median of ``stack`` along ``axis`` (see the module docstring).

    ``np.partition`` selects the order statistic without a full sort and keeps
    the dtype, so ``uint8`` input gives ``uint8`` output.
    """
    n = stack.shape[axis]
    if n < 1:
        raise ValueError("lower_median needs at least one value along the axis")
    k = (n - 1) // 2
    return np.take(np.partition(stack, k, axis=axis), k, axis=axis)


def median_background(frames: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Remove moving objects inside ``mask`` by a per-pixel temporal median.

    Args:
        frames: ``uint8`` ``(N, H, W)``, the sampled frames of one clip in
            recording order, 8-bit levels.
        mask: ``bool`` ``(H, W)``; ``True`` = harbour area, replaced by the
            median; ``False`` = kept as recorded.

    Returns:
        ``uint8`` ``(N, H, W)``: output frame ``n`` holds the lower median over
        all ``N`` frames inside the mask and frame ``n`` itself outside it, so
        the frame order (and motion outside the mask) is kept.
    """
    if not isinstance(frames, np.ndarray) or frames.dtype != np.uint8 or frames.ndim != 3:
        raise ValueError(
            "median_background: frames must be a uint8 array (N, H, W), got "
            f"{type(frames).__name__} {getattr(frames, 'dtype', None)} {getattr(frames, 'shape', None)}"
        )
    if frames.shape[0] < 1:
        raise ValueError("median_background: needs at least one frame, got N = 0")
    mask = np.asarray(mask)
    if mask.dtype != np.bool_ or mask.shape != frames.shape[1:]:
        raise ValueError(
            f"median_background: mask must be bool {frames.shape[1:]} (H, W) like the frames, "
            f"got {mask.dtype} {mask.shape}"
        )
    out = frames.copy()
    if mask.any():
        # Only the masked pixels are partitioned: (N, K) instead of (N, H, W).
        out[:, mask] = lower_median(frames[:, mask], axis=0)[None, :]
    return out


# --------------------------------------------------------------------------- frame folders


def read_frame_folder(folder: str | os.PathLike) -> list[np.ndarray]:
    """Read a folder of frames (one clip already sampled, e.g. at 1 FPS).

    Images directly in ``folder`` (:func:`~thermalsynth_torch.imagefiles.list_images`)
    are read in natural file-name order (the frame number in the name), as
    ``uint8`` ``(H, W)`` greyscale
    (:func:`~thermalsynth_torch.imagefiles.read_grey`).  Raises
    :class:`UnreadableClipError` for a missing/empty folder, an unreadable image
    or images of different sizes.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise UnreadableClipError(folder, "not a folder")
    files = list_images(folder)
    if not files:
        raise UnreadableClipError(folder, f"no image files ({', '.join(IMAGE_EXTENSIONS)}) in the folder")
    frames = []
    for f in files:
        try:
            img = read_grey(f)
        except ImageFileError as e:
            raise UnreadableClipError(e.path, e.reason) from None
        if frames and img.shape != frames[0].shape:
            raise UnreadableClipError(
                f, f"frame size {img.shape} (H, W) differs from {frames[0].shape} of {files[0].name}"
            )
        frames.append(img)
    return frames


# --------------------------------------------------------------------------- video


def _to_grey(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 2:
        return frame
    if frame.shape[2] == 1:
        return frame[:, :, 0]
    code = cv2.COLOR_BGRA2GRAY if frame.shape[2] == 4 else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(frame, code)


def _nearest_index(t_s: float, fps: float) -> int:
    # Round half up (not banker's rounding) so ties always pick the later frame
    # consistently.
    return int(math.floor(t_s * fps + 0.5))


def sample_video_1fps(path: str | os.PathLike, fps_out: float = 1.0) -> list[np.ndarray]:
    """Sample a video at ``fps_out`` frames per second (1 FPS in the paper).

    Picks, for ``t = 0, 1/fps_out, 2/fps_out, ...`` seconds, the frame whose
    timestamp ``index / FPS`` is nearest to ``t`` (FPS from ``CAP_PROP_FPS``),
    for every ``t`` whose nearest frame exists.  A 12 s clip at 5 FPS gives 12
    frames at 1 FPS.  An ``fps_out`` above the video's FPS returns every frame
    once (frames are never repeated).

    Returns:
        list of ``uint8`` ``(H, W)`` greyscale frames (BGR converted with
        ``COLOR_BGR2GRAY``), in recording order.

    Raises:
        UnreadableClipError: cv2 cannot open the file, its FPS is unknown (0),
            or no frame could be decoded.
    """
    path = Path(path)
    if not (fps_out > 0 and math.isfinite(fps_out)):
        raise ValueError(f"fps_out must be a positive number of frames per second, got {fps_out!r}")
    if not path.is_file():
        raise UnreadableClipError(path, "no such file")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise UnreadableClipError(path, "cv2.VideoCapture cannot open it (corrupt file or unsupported codec)")
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        if not (fps > 0 and math.isfinite(fps)):
            raise UnreadableClipError(
                path, f"unknown frame rate (CAP_PROP_FPS = {fps}); cannot sample at {fps_out} FPS"
            )
        frames: list[np.ndarray] = []
        index = 0
        j = 0
        target = _nearest_index(0.0, fps)
        # Sequential grab() rather than seeking: seeking is inexact with many
        # codecs, and grab() skips the colour conversion of unused frames.
        while cap.grab():
            if index == target:
                ok, frame = cap.retrieve()
                if not ok or frame is None:
                    raise UnreadableClipError(path, f"frame {index} could not be decoded")
                frames.append(np.ascontiguousarray(_to_grey(frame)))
                while target <= index:  # fps_out > FPS would repeat a frame; skip instead
                    j += 1
                    target = _nearest_index(j / fps_out, fps)
            index += 1
    finally:
        cap.release()
    if not frames:
        raise UnreadableClipError(path, "no frames could be decoded")
    if frames[0].dtype != np.uint8:
        raise UnreadableClipError(path, f"expected 8-bit frames, got {frames[0].dtype}")
    return frames


# --------------------------------------------------------------------------- mask


def load_harbour_mask(path: str | os.PathLike | None, frame_size: tuple[int, int] | None) -> np.ndarray:
    """Read the harbour mask: white (> 127) = apply the median, black = keep.

    Args:
        path: mask image (8-bit grey or RGB, any of
            :data:`~thermalsynth_torch.imagefiles.IMAGE_EXTENSIONS`), or
            ``None`` for the whole frame.
        frame_size: ``(H, W)`` of the frames the mask is for; ``None`` skips the
            size check (only allowed with a ``path``).

    Returns:
        ``bool`` ``(H, W)`` mask.
    """
    if path is None:
        if frame_size is None:
            raise ValueError("load_harbour_mask: frame_size is needed when no mask file is given")
        return np.ones(tuple(frame_size), dtype=bool)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"harbour mask file not found: {path}")
    try:
        grey = read_grey(path)
    except ImageFileError as e:
        raise ValueError(f"harbour mask {path}: {e.reason}") from e
    if frame_size is not None and grey.shape != tuple(frame_size):
        h, w = grey.shape
        fh, fw = frame_size
        raise ValueError(
            f"harbour mask {path} is {w}x{h} (W x H) but the frames are {fw}x{fh}; "
            "draw the mask at the frame resolution"
        )
    return grey > 127


def warn_unreadable(err: UnreadableClipError, what: str = "clip") -> None:
    """Warn (``UnreadableClipWarning``) that ``what`` at ``err.path`` is skipped."""
    warnings.warn(f"skipping unreadable {what} {err.path}: {err.reason}", UnreadableClipWarning, stacklevel=3)


def stack_frames(frames: Sequence[np.ndarray]) -> np.ndarray:
    """Stack ``(H, W)`` frames into a contiguous ``uint8`` ``(N, H, W)`` array."""
    return np.ascontiguousarray(np.stack(frames).astype(np.uint8, copy=False))
