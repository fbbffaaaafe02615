"""Folders of image and video files: which files count, their order, and
reading one 8-bit frame.

Shared by every reader of frames on disk (background folders and the LTD
extraction in :mod:`~thermalsynth_torch.backgrounds`, the real test footage of
:mod:`~thermalsynth_torch.realdata`), so that a folder means the same frames
everywhere.

* Which files: :data:`IMAGE_EXTENSIONS` (:data:`VIDEO_EXTENSIONS` for videos),
  compared case-insensitively (``IMG_1.PNG`` counts); hidden files (``.name``,
  e.g. macOS ``._img.png`` companions) never count.
* Order: natural order of the file names, digit runs compared as numbers
  (``img_2`` before ``img_10``); :func:`natural_key`.
* Reading: Pillow decodes the whole file (so a truncated PNG or JPEG is an
  error, not a half-grey frame); only 8-bit grey (``L``) or RGB images are
  frames, RGB becomes grey with ITU-R 601 luma (exact for grey stored as RGB).
  Every failure is an :class:`ImageFileError` naming the file.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

__all__ = [
    "IMAGE_EXTENSIONS",
    "VIDEO_EXTENSIONS",
    "ImageFileError",
    "natural_key",
    "is_image_file",
    "list_images",
    "mode_name",
    "read_image",
    "read_grey",
]

#: File name endings (lower case) read as frames.
IMAGE_EXTENSIONS: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".pnm")
#: File name endings (lower case) read as videos, in order of preference when
#: one clip exists in several containers.
VIDEO_EXTENSIONS: tuple[str, ...] = (".mp4", ".avi", ".mkv", ".mov")

_DIGITS = re.compile(r"(\d+)")

# Pillow mode -> words for error messages.
_MODE_NAMES = {
    "RGBA": "4-channel RGBA", "LA": "2-channel grey+alpha", "P": "palette (1-channel indexed)",
    "PA": "palette+alpha", "CMYK": "4-channel CMYK", "1": "1-bit", "I;16": "16-bit", "I;16B": "16-bit",
    "I;16L": "16-bit", "I": "32-bit integer", "F": "32-bit float", "L": "1-channel greyscale",
    "YCbCr": "YCbCr", "LAB": "LAB", "HSV": "HSV",
}


class ImageFileError(ValueError):
    """An image file that cannot be read as an 8-bit frame.

    Attributes:
        path: the file.
        reason: what went wrong, in words.
    """

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def natural_key(name: str) -> tuple:
    """Sort key of a file name: digit runs compare as numbers, the rest
    case-insensitively; the name itself breaks ties (``a01`` / ``a1``), so the
    order never depends on the file system.

    >>> sorted(["img_10.png", "IMG_2.png", "img_1.png"], key=natural_key)
    ['img_1.png', 'IMG_2.png', 'img_10.png']
    """
    # re.split with a group alternates text and digits, so equal positions of
    # two keys always hold the same type.
    parts = _DIGITS.split(name)
    return tuple(int(t) if i % 2 else t.lower() for i, t in enumerate(parts)), name


def is_image_file(path: Path) -> bool:
    """``path`` is a regular, non-hidden file with an :data:`IMAGE_EXTENSIONS` ending."""
    return path.suffix.lower() in IMAGE_EXTENSIONS and not path.name.startswith(".") and path.is_file()


def list_images(folder: str | os.PathLike) -> list[Path]:
    """The image files directly in ``folder`` (:func:`is_image_file`), in natural order."""
    files = [p for p in Path(folder).iterdir() if is_image_file(p)]
    return sorted(files, key=lambda p: natural_key(p.name))


def mode_name(mode: str) -> str:
    """Words for a Pillow mode in error messages (``RGBA`` -> ``4-channel RGBA``)."""
    return _MODE_NAMES.get(mode, mode)


def read_image(path: str | os.PathLike) -> tuple[np.ndarray, str]:
    """Decode an 8-bit image fully: ``(uint8 array (H, W) or (H, W, C), Pillow mode)``.

    Raises :class:`ImageFileError` for a missing, unreadable, truncated or
    non-8-bit file (e.g. a 16-bit radiometric PNG / TIFF).
    """
    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            arr = np.asarray(im)
    except UnidentifiedImageError:
        raise ImageFileError(path, "not a readable image") from None
    except FileNotFoundError:
        raise ImageFileError(path, "no such file") from None
    except (OSError, SyntaxError, ValueError) as e:
        raise ImageFileError(path, f"cannot decode image ({e})") from None
    if arr.dtype != np.uint8:
        raise ImageFileError(path, f"{mode_name(mode)} image ({arr.dtype} pixels); expected 8-bit")
    return arr, mode


def read_grey(path: str | os.PathLike) -> np.ndarray:
    """One grey frame ``uint8 (H, W)``, 8-bit levels, from an 8-bit grey or RGB image.

    RGB is converted with ITU-R 601 luma (Pillow's ``convert("L")``: the weights
    sum to exactly one, so grey stored as RGB comes back unchanged).
    """
    arr, mode = read_image(path)
    if mode == "L":
        return arr
    if mode == "RGB":
        return np.asarray(Image.fromarray(arr, "RGB").convert("L"))
    raise ImageFileError(path, f"{mode_name(mode)} image; expected an 8-bit grey or RGB frame")
