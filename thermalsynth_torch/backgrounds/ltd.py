"""LTD (Long-term Thermal Drift) backgrounds: discovery, extraction cache, source.

Paper, section 3.1: each 2-minute clip of the fixed harbour camera is sampled at
1 FPS and the temporal median replaces the harbour area; the extracted frames
keep their recording order.  Extraction is slow (298 hours of video), so it runs
once, resumably, into a cache folder of one compressed ``.npz`` per clip, and
:class:`LTDBackgroundSource` serves windows of consecutive cached frames.

Accepted layouts (``root`` may also hold a ``Video Clips/`` top folder, the
dataset's own name, with the day folders inside)::

    <root>/<YYYYMMDD>/clip_<n>_<HHMM>.mp4      (.avi, .mkv, .mov too)
    <root>/<YYYYMMDD>/clip_<n>_<HHMM>/          folder of frames, already 1 FPS
    <root>/metadata.csv  or  <root>/../metadata.csv   (optional weather data)

Cache layout::

    <cache>/<YYYYMMDD>/clip_<n>_<HHMM>.npz     frames uint8 (N, H, W) + metadata
    <cache>/index.json                          every cached clip, see write_index
"""
from __future__ import annotations

import collections
import csv
import dataclasses
import datetime as _dt
import json
import math
import os
import re
import tempfile
import warnings
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from ..imagefiles import VIDEO_EXTENSIONS, natural_key
from .base import BackgroundClip
from .median import (
    UnreadableClipError,
    load_harbour_mask,
    median_background,
    read_frame_folder,
    sample_video_1fps,
    stack_frames,
    warn_unreadable,
)

__all__ = [
    "VIDEO_EXTENSIONS",
    "FOLDER_FPS",
    "LTDClip",
    "discover_ltd_clips",
    "read_ltd_metadata",
    "find_ltd_metadata",
    "ExtractionSummary",
    "extract_backgrounds",
    "write_index",
    "load_index",
    "LTDBackgroundSource",
]

#: Frame rate of the frame-folder release (clips shipped already sampled at 1 FPS).
FOLDER_FPS = 1.0
DATASET_TOP_FOLDER = "Video Clips"
INDEX_NAME = "index.json"
INDEX_FORMAT = "thermalsynth-ltd-backgrounds"
INDEX_VERSION = 1

_DATE_DIR = re.compile(r"^\d{8}$")
_CLIP_NAME = re.compile(r"^clip_(\d+)_(\d{2})(\d{2})$", re.IGNORECASE)


# --------------------------------------------------------------------------- discovery


@dataclasses.dataclass(frozen=True)
class LTDClip:
    """One LTD clip found on disk.

    Attributes:
        folder: day folder name ``YYYYMMDD``.
        name: clip name without extension, ``clip_<n>_<HHMM>``.
        path: the video file or the folder of frames.
        is_frame_folder: ``True`` for a folder of (1 FPS) frames.
        start: recording start parsed from ``folder`` and ``name`` (local time,
            minute resolution).
    """

    folder: str
    name: str
    path: Path
    is_frame_folder: bool
    start: _dt.datetime

    @property
    def clip_id(self) -> str:
        """``"<YYYYMMDD>/clip_<n>_<HHMM>"``, stable across runs and machines."""
        return f"{self.folder}/{self.name}"

    @property
    def number(self) -> int:
        """The ``<n>`` of ``clip_<n>_<HHMM>``."""
        return int(_CLIP_NAME.match(self.name).group(1))  # type: ignore[union-attr]


def parse_clip_start(folder: str, name: str) -> _dt.datetime | None:
    """Start time from ``YYYYMMDD`` and ``clip_<n>_<HHMM>``; ``None`` if they do not parse."""
    m = _CLIP_NAME.match(name)
    if not (_DATE_DIR.match(folder) and m):
        return None
    try:
        day = _dt.datetime.strptime(folder, "%Y%m%d")
        return day.replace(hour=int(m.group(2)), minute=int(m.group(3)))
    except ValueError:  # e.g. 20211332 or clip_0_2575
        return None


def _day_folder_parents(root: Path) -> list[Path]:
    parents = [root]
    top = root / DATASET_TOP_FOLDER
    if top.is_dir():
        parents.append(top)
    return parents


def _clip_in_day_folder(day: Path, entry: Path) -> LTDClip | None:
    is_dir = entry.is_dir()
    if is_dir:
        name = entry.name
    elif entry.suffix.lower() in VIDEO_EXTENSIONS:
        name = entry.stem
    else:
        return None  # notes, thumbnails, csv files ...
    if not _CLIP_NAME.match(name):
        return None
    start = parse_clip_start(day.name, name)
    if start is None:
        warnings.warn(f"ignoring {entry}: date/time in its name is not a valid YYYYMMDD / HHMM", stacklevel=3)
        return None
    return LTDClip(folder=day.name, name=name, path=entry, is_frame_folder=is_dir, start=start)


def discover_ltd_clips(root: str | os.PathLike) -> list[LTDClip]:
    """Every clip of an LTD-style tree under ``root`` (see module docstring).

    Sorted by start time, then clip number.  When the same clip exists twice
    (video and frame folder, or two containers), the frame folder wins (it is
    already sampled), then the order of
    :data:`~thermalsynth_torch.imagefiles.VIDEO_EXTENSIONS` (``.mp4`` first).
    """
    root = Path(root)
    found: dict[str, LTDClip] = {}

    def rank(c: LTDClip) -> int:
        return -1 if c.is_frame_folder else VIDEO_EXTENSIONS.index(c.path.suffix.lower())

    for parent in _day_folder_parents(root):
        for day in sorted(parent.iterdir(), key=lambda p: p.name):
            if not (day.is_dir() and _DATE_DIR.match(day.name)):
                continue
            for entry in sorted(day.iterdir(), key=lambda p: natural_key(p.name)):
                clip = _clip_in_day_folder(day, entry)
                if clip is None:
                    continue
                old = found.get(clip.clip_id)
                if old is None or rank(clip) < rank(old):
                    found[clip.clip_id] = clip
    return sorted(found.values(), key=lambda c: (c.start, c.number, c.folder))


# --------------------------------------------------------------------------- metadata

# Normalised header (lower case, single spaces) -> key in the returned dicts.
_METADATA_KEYS = {
    "folder name": "folder_name",
    "clip name": "clip_name",
    "datetime": "datetime",
    "temperature": "temperature_c",
    "humidity": "humidity",
    "precipitation": "precipitation",
    "precipitation latest 10 min": "precipitation",
    "dew point": "dew_point_c",
    "wind direction": "wind_direction_deg",
    "wind speed": "wind_speed",
    "sun radiation intensity": "sun_radiation_w_m2",
    "min of sunshine latest 10 min": "sunshine_min_latest_10_min",
}
_REQUIRED_METADATA = ("folder name", "clip name", "temperature")
# Day first, as in the dataset (Danish); ISO is tried first.
_DATETIME_FORMATS = (
    "%d/%m/%Y %H:%M:%S", "%d/%m/%Y %H:%M", "%d/%m/%y %H:%M:%S", "%d/%m/%y %H:%M",
    "%d-%m-%Y %H:%M:%S", "%d-%m-%Y %H:%M", "%d.%m.%Y %H:%M:%S", "%d.%m.%Y %H:%M",
    "%Y/%m/%d %H:%M:%S", "%Y/%m/%d %H:%M",
)
_MISSING = {"", "nan", "na", "n/a", "null", "none", "-"}


def _norm_header(h: str) -> str:
    return " ".join(h.replace("\ufeff", "").split()).lower()


def _parse_number(text: str) -> float | None:
    """Float from a CSV cell; ``None`` for an empty/missing cell; ``ValueError`` otherwise."""
    t = text.strip()
    if t.lower() in _MISSING:
        return None
    v = float(t.replace(",", "."))  # decimal comma from Danish spreadsheets
    return None if math.isnan(v) else v


def _parse_datetime(text: str) -> _dt.datetime | None:
    t = text.strip()
    if t.lower() in _MISSING:
        return None
    try:
        return _dt.datetime.fromisoformat(t)
    except ValueError:
        pass
    for fmt in _DATETIME_FORMATS:
        try:
            return _dt.datetime.strptime(t, fmt)
        except ValueError:
            continue
    raise ValueError(f"unrecognised date/time {t!r} (expected ISO or day-first dd/mm/yyyy HH:MM[:SS])")


def _strip_clip_ext(name: str) -> str:
    stem, ext = os.path.splitext(name)
    return stem if ext.lower() in VIDEO_EXTENSIONS else name


def _sniff_delimiter(header_line: str) -> str:
    # Spreadsheets with a decimal comma export ';'-separated CSV.
    return ";" if header_line.count(";") > header_line.count(",") else ","


def read_ltd_metadata(csv_path: str | os.PathLike) -> dict[tuple[str, str], dict[str, Any]] | None:
    """Read the LTD ``metadata.csv`` (weather per clip).

    Returns:
        ``{(folder_name, clip_name): row}`` where ``clip_name`` has no extension
        and ``row`` holds ``"temperature_c"`` (air temperature, deg C, or
        ``None`` when the cell is empty), ``"datetime"`` (``datetime`` or
        ``None``), the other weather columns as floats (``None`` when empty)
        under snake_case keys, and ``"line"`` (CSV line number).  ``None`` when
        the file does not exist: the metadata is optional.

    Raises:
        ValueError: naming the file (and line) for a missing required column
            (Folder name, Clip Name, Temperature), a row with the wrong number
            of fields, or a cell that is not a number / date.
    """
    csv_path = Path(csv_path)
    if not csv_path.is_file():
        return None
    with open(csv_path, newline="", encoding="utf-8-sig") as fh:
        first = fh.readline()
        fh.seek(0)
        reader = csv.reader(fh, delimiter=_sniff_delimiter(first))
        header = next(reader, None)
        if header is None:
            raise ValueError(f"{csv_path}: empty metadata file (expected a header line)")
        names = [_norm_header(h) for h in header]
        missing = [c for c in _REQUIRED_METADATA if c not in names]
        if missing:
            raise ValueError(
                f"{csv_path}: missing column(s) {missing}; header is {[h.strip() for h in header]}"
            )
        keys = [_METADATA_KEYS.get(n, n.replace(" ", "_")) for n in names]
        result: dict[tuple[str, str], dict[str, Any]] = {}
        for fields in reader:
            line = reader.line_num
            if not fields or all(not f.strip() for f in fields):
                continue
            if len(fields) != len(header):
                raise ValueError(
                    f"{csv_path}, line {line}: {len(fields)} fields but the header has {len(header)}"
                )
            row = _parse_metadata_row(csv_path, line, header, names, keys, fields)
            result.setdefault((row["folder_name"], row["clip_name"]), row)
    return result


def _parse_metadata_row(
    csv_path: Path, line: int, header: list[str], names: list[str], keys: list[str], fields: list[str]
) -> dict[str, Any]:
    row: dict[str, Any] = {"line": line}
    for column, name, key, cell in zip(header, names, keys, fields, strict=True):
        column = column.replace("\ufeff", "").strip()
        if key in ("folder_name", "clip_name"):
            value: Any = cell.strip()
            if not value:
                raise ValueError(f"{csv_path}, line {line}: empty {column!r}")
            if key == "clip_name":
                value = _strip_clip_ext(value)
        elif key == "datetime":
            try:
                value = _parse_datetime(cell)
            except ValueError as e:
                raise ValueError(f"{csv_path}, line {line}: column {column!r}: {e}") from None
        elif name in _METADATA_KEYS:
            try:
                value = _parse_number(cell)
            except ValueError:
                unit = " in deg C" if key == "temperature_c" else ""
                raise ValueError(
                    f"{csv_path}, line {line}: column {column!r} must be a number{unit}, got {cell.strip()!r}"
                ) from None
        else:  # columns this module does not know: kept verbatim
            value = cell.strip()
        row[key] = value
    row.setdefault("datetime", None)
    return row


def find_ltd_metadata(root: str | os.PathLike) -> Path | None:
    """``metadata.csv`` in ``root`` or its parent (root may be ``Video Clips/``)."""
    root = Path(root)
    for cand in (root / "metadata.csv", root.parent / "metadata.csv"):
        if cand.is_file():
            return cand
    return None


# --------------------------------------------------------------------------- extraction


@dataclasses.dataclass
class ExtractionSummary:
    """What one :func:`extract_backgrounds` run did.

    Attributes:
        cache_dir: the cache folder.
        index_path: ``cache_dir/index.json``.
        done: clip ids extracted by this run.
        skipped_cached: clip ids whose cache file already existed.
        unreadable: ``(path, reason)`` of clips skipped because they could not be read.
        n_indexed: clips listed in the index after the run (all cached clips).
        metadata_path: the ``metadata.csv`` used, if any.
    """

    cache_dir: Path
    index_path: Path
    done: list[str] = dataclasses.field(default_factory=list)
    skipped_cached: list[str] = dataclasses.field(default_factory=list)
    unreadable: list[tuple[str, str]] = dataclasses.field(default_factory=list)
    n_indexed: int = 0
    metadata_path: Path | None = None

    def __str__(self) -> str:
        lines = [
            f"clips extracted: {len(self.done)}, skipped (already cached): {len(self.skipped_cached)}, "
            f"unreadable: {len(self.unreadable)}",
            f"cache: {self.cache_dir} ({self.n_indexed} clips indexed in {self.index_path.name})",
            f"metadata: {self.metadata_path if self.metadata_path else 'none (no air temperatures)'}",
        ]
        lines += [f"  unreadable: {p}: {r}" for p, r in self.unreadable]
        return "\n".join(lines)


def cache_path(cache_dir: Path, clip_id: str) -> Path:
    """Cache file of ``"<YYYYMMDD>/clip_<n>_<HHMM>"``: ``cache_dir/<YYYYMMDD>/clip_<n>_<HHMM>.npz``."""
    return cache_dir / f"{clip_id}.npz"


def _atomic_savez(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` via a temporary file + ``os.replace``, so an
    interrupted run never leaves a truncated file that resuming would skip."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _atomic_write_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _read_clip_frames(clip: LTDClip, fps: float) -> tuple[np.ndarray, float]:
    """Sampled frames ``uint8 (N, H, W)`` and their rate in FPS."""
    if clip.is_frame_folder:
        # Frame folders are the 1 FPS release: used as shipped.
        return stack_frames(read_frame_folder(clip.path)), FOLDER_FPS
    try:
        return stack_frames(sample_video_1fps(clip.path, fps)), fps
    except cv2.error as e:  # decoder failures surface as cv2.error in some builds
        raise UnreadableClipError(clip.path, f"OpenCV error: {e}") from e


def _mask_for(mask: np.ndarray | None, mask_name: str, frame_size: tuple[int, int]) -> np.ndarray:
    if mask is None:
        return np.ones(frame_size, dtype=bool)
    if mask.shape != frame_size:
        raise ValueError(
            f"harbour mask {mask_name} is {mask.shape[1]}x{mask.shape[0]} (W x H) but the frames are "
            f"{frame_size[1]}x{frame_size[0]}; draw the mask at the frame resolution"
        )
    return mask


def _resolve_mask(mask: str | os.PathLike | np.ndarray | None) -> tuple[np.ndarray | None, str]:
    if mask is None:
        return None, ""
    if isinstance(mask, np.ndarray):
        if mask.ndim != 2:
            raise ValueError(f"harbour mask array must be (H, W), got shape {mask.shape}")
        return mask.astype(bool), "<array>"
    return load_harbour_mask(mask, None), str(mask)


def extract_backgrounds(
    root: str | os.PathLike,
    cache_dir: str | os.PathLike,
    mask: str | os.PathLike | np.ndarray | None = None,
    fps: float = 1.0,
    progress: bool = True,
) -> ExtractionSummary:
    """Extract median backgrounds of every LTD clip under ``root`` into ``cache_dir``.

    Per clip: sample at ``fps`` (videos; frame folders are used as shipped at
    1 FPS), apply :func:`median_background` inside ``mask``, write
    ``cache_dir/<YYYYMMDD>/<clip>.npz`` atomically with ``frames`` (uint8
    ``(N, H, W)``), ``clip_id``, ``start`` (ISO date-time), ``fps``,
    ``air_temperature_c`` (deg C, NaN when unknown), ``source`` and
    ``mask_applied``.  Then ``cache_dir/index.json`` is rewritten.

    Resumable: a clip whose cache file exists is skipped (delete the file to
    redo it).  Unreadable clips are skipped with an
    :class:`~.median.UnreadableClipWarning` naming the file and listed in the
    summary.

    Args:
        root: LTD tree (see module docstring).
        cache_dir: output folder, created if needed.
        mask: harbour mask image path (white = apply the median), a bool
            ``(H, W)`` array, or ``None`` for the whole frame.
        fps: sampling rate for videos, frames per second (paper: 1).
        progress: show a tqdm progress bar.

    Raises:
        FileNotFoundError: ``root`` or the mask file does not exist.
        ValueError: no clips under ``root``, malformed ``metadata.csv``, or a
            mask whose size differs from the frames (a wrong mask is a setup
            error, not a bad clip, so it stops the run).
    """
    root, cache_dir = Path(root), Path(cache_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"LTD root folder not found: {root}")
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be a positive number of frames per second, got {fps!r}")
    mask_arr, mask_name = _resolve_mask(mask)
    clips = discover_ltd_clips(root)
    if not clips:
        raise ValueError(
            f"no LTD clips found under {root}: expected <root>/[{DATASET_TOP_FOLDER}/]<YYYYMMDD>/"
            f"clip_<n>_<HHMM>{{{','.join(VIDEO_EXTENSIONS)}}} files or clip_<n>_<HHMM>/ frame folders"
        )
    meta_path = find_ltd_metadata(root)
    metadata = read_ltd_metadata(meta_path) if meta_path else None
    cache_dir.mkdir(parents=True, exist_ok=True)
    summary = ExtractionSummary(cache_dir=cache_dir, index_path=cache_dir / INDEX_NAME, metadata_path=meta_path)

    for clip in tqdm(clips, desc="LTD backgrounds", unit="clip", disable=not progress):
        out = cache_path(cache_dir, clip.clip_id)
        if out.exists():
            summary.skipped_cached.append(clip.clip_id)
            continue
        try:
            frames, clip_fps = _read_clip_frames(clip, fps)
        except UnreadableClipError as e:
            warn_unreadable(e)
            summary.unreadable.append((str(e.path), e.reason))
            continue
        m = _mask_for(mask_arr, mask_name, frames.shape[1:])
        temp = _metadata_temperature(metadata, clip)
        _atomic_savez(
            out,
            frames=median_background(frames, m),
            clip_id=np.array(clip.clip_id),
            start=np.array(clip.start.isoformat()),
            fps=np.array(clip_fps, dtype=np.float64),
            air_temperature_c=np.array(np.nan if temp is None else temp, dtype=np.float64),
            source=np.array(str(clip.path)),
            mask_applied=np.array(mask_arr is not None),
        )
        summary.done.append(clip.clip_id)

    temps = {c.clip_id: t for c in clips if (t := _metadata_temperature(metadata, c)) is not None}
    summary.n_indexed = len(write_index(cache_dir, temperatures=temps)["clips"])
    return summary


def _metadata_temperature(metadata: dict | None, clip: LTDClip) -> float | None:
    if not metadata:
        return None
    row = metadata.get((clip.folder, clip.name))
    return None if row is None else row.get("temperature_c")


# --------------------------------------------------------------------------- index


def _npz_entry(cache_dir: Path, path: Path) -> dict[str, Any]:
    """Index entry of one cache file, reading the frames' shape from the .npy
    header only (no decompression of the frames)."""
    with zipfile.ZipFile(path) as zf:
        with zf.open("frames.npy") as fh:
            fmt = np.lib.format
            version = fmt.read_magic(fh)
            read_header = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
            shape, _, dtype = read_header(fh)
    with np.load(path, allow_pickle=False) as z:
        temp = float(z["air_temperature_c"])
        entry = {
            "clip_id": str(z["clip_id"]),
            "file": path.relative_to(cache_dir).as_posix(),
            "n_frames": int(shape[0]),
            "frame_size": [int(shape[1]), int(shape[2])],
            "fps": float(z["fps"]),
            "start": str(z["start"]) or None,
            "air_temperature_c": None if math.isnan(temp) else temp,
            "source": str(z["source"]),
            "mask_applied": bool(z["mask_applied"]),
        }
    if dtype != np.uint8 or len(shape) != 3:
        raise ValueError(f"frames are {dtype} {shape}, expected uint8 (N, H, W)")
    return entry


def write_index(cache_dir: str | os.PathLike, temperatures: dict[str, float] | None = None) -> dict[str, Any]:
    """Rebuild ``cache_dir/index.json`` from the cache files themselves.

    ``temperatures`` (clip id -> deg C) overrides the temperature stored in a
    cache file, so adding ``metadata.csv`` later needs no re-extraction.

    Index format::

        {"format": "thermalsynth-ltd-backgrounds", "version": 1,
         "n_clips": int, "total_frames": int,
         "frame_size": [H, W] or null when clips differ,
         "clips": [{"clip_id", "file", "n_frames", "frame_size": [H, W], "fps",
                    "start": ISO date-time, "air_temperature_c": deg C or null,
                    "source", "mask_applied"}, ...]}   sorted by start, clip id
    """
    cache_dir = Path(cache_dir)
    temperatures = temperatures or {}
    entries = []
    for path in sorted(cache_dir.rglob("*.npz"), key=lambda p: natural_key(p.as_posix())):
        try:
            entry = _npz_entry(cache_dir, path)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
            warnings.warn(f"ignoring damaged cache file {path} ({e}); delete it and run extract again", stacklevel=2)
            continue
        if entry["clip_id"] in temperatures:
            entry["air_temperature_c"] = float(temperatures[entry["clip_id"]])
        entries.append(entry)
    entries.sort(key=lambda e: (e["start"] or "", natural_key(e["clip_id"])))
    sizes = {tuple(e["frame_size"]) for e in entries}
    index = {
        "format": INDEX_FORMAT,
        "version": INDEX_VERSION,
        "n_clips": len(entries),
        "total_frames": sum(e["n_frames"] for e in entries),
        "frame_size": list(next(iter(sizes))) if len(sizes) == 1 else None,
        "clips": entries,
    }
    _atomic_write_text(cache_dir / INDEX_NAME, json.dumps(index, indent=1) + "\n")
    return index


def _run_extract_hint(cache_dir: Path) -> str:
    return f"run `python -m thermalsynth_torch.backgrounds extract --root <LTD folder> --cache {cache_dir}` first"


def load_index(cache_dir: str | os.PathLike) -> dict[str, Any]:
    """Read ``cache_dir/index.json``; clear errors when it is missing or empty."""
    cache_dir = Path(cache_dir)
    if not cache_dir.is_dir():
        raise FileNotFoundError(
            f"{cache_dir}: no such folder (expected a background clips cache); {_run_extract_hint(cache_dir)}"
        )
    path = cache_dir / INDEX_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{cache_dir}: no clips cache (no {INDEX_NAME}); {_run_extract_hint(cache_dir)}")
    try:
        index = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON ({e}); {_run_extract_hint(cache_dir)} again") from e
    if not isinstance(index, dict) or index.get("format") != INDEX_FORMAT or not isinstance(index.get("clips"), list):
        raise ValueError(f"{path} is not a {INDEX_FORMAT} index; {_run_extract_hint(cache_dir)}")
    if not index["clips"]:
        raise ValueError(f"background cache {cache_dir} holds no clips; {_run_extract_hint(cache_dir)}")
    return index


# --------------------------------------------------------------------------- source


class LTDBackgroundSource:
    """Extracted LTD backgrounds served as windows of consecutive frames.

    Item ``i`` is one window of ``n_frames`` consecutive cached frames of one
    clip (windows overlap and never cross clips); over all clips there are
    ``sum(max(N_clip - n_frames + 1, 0))`` windows.  Clips are decoded lazily
    and the last ``cache_clips`` decoded clips are kept (LRU).

    Attributes:
        frame_size: ``(H, W)`` shared by every cached clip.
        n_frames: window length the indices are defined for.
    """

    def __init__(self, cache_dir: str | os.PathLike, n_frames: int = 3, cache_clips: int = 4) -> None:
        if n_frames < 1:
            raise ValueError(f"n_frames must be >= 1, got {n_frames}")
        self.cache_dir = Path(cache_dir)
        self.n_frames = int(n_frames)
        self._cache_clips = max(int(cache_clips), 1)
        self._entries: list[dict[str, Any]] = load_index(self.cache_dir)["clips"]
        self.frame_size = self._common_frame_size(self._entries)
        counts = [max(e["n_frames"] - self.n_frames + 1, 0) for e in self._entries]
        self._offsets = np.cumsum([0] + counts)
        if self._offsets[-1] == 0:
            longest = max(e["n_frames"] for e in self._entries)
            raise ValueError(
                f"background cache {self.cache_dir}: no clip has {self.n_frames} frames (longest has {longest})"
            )
        self._decoded: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()

    def _common_frame_size(self, entries: Iterable[dict[str, Any]]) -> tuple[int, int]:
        first = None
        for e in entries:
            size = tuple(int(v) for v in e["frame_size"])
            if first is None:
                first = (e["clip_id"], size)
            elif size != first[1]:
                raise ValueError(
                    f"background cache {self.cache_dir}: frame sizes differ, {first[0]} is {first[1]} (H, W) "
                    f"but {e['clip_id']} is {size}; keep clips of one camera resolution per cache folder"
                )
        assert first is not None  # load_index refuses an empty index
        return first[1]  # type: ignore[return-value]

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def _locate(self, index: int) -> tuple[int, int]:
        if not 0 <= index < len(self):
            raise IndexError(f"background window {index} out of range [0, {len(self)})")
        k = int(np.searchsorted(self._offsets, index, side="right")) - 1
        return k, int(index - self._offsets[k])

    def _frames(self, k: int) -> np.ndarray:
        if k in self._decoded:
            self._decoded.move_to_end(k)
            return self._decoded[k]
        e = self._entries[k]
        path = self.cache_dir / e["file"]
        if not path.is_file():
            raise FileNotFoundError(
                f"cache file {path} listed in {INDEX_NAME} is missing; {_run_extract_hint(self.cache_dir)} again"
            )
        with np.load(path, allow_pickle=False) as z:
            frames = z["frames"]
        expected = (e["n_frames"], *self.frame_size)
        if frames.dtype != np.uint8 or frames.shape != expected:
            raise ValueError(
                f"cache file {path} holds {frames.dtype} {frames.shape}, index says uint8 {expected}; "
                f"{_run_extract_hint(self.cache_dir)} again"
            )
        self._decoded[k] = frames
        while len(self._decoded) > self._cache_clips:
            self._decoded.popitem(last=False)
        return frames

    def clip(self, index: int, n_frames: int | None = None) -> BackgroundClip:
        """Window ``index``: ``n_frames`` (default and at most ``self.n_frames``)
        consecutive background frames, ``uint8 (n_frames, H, W)``, with the
        clip's air temperature (deg C, or ``None``) and the timestamp of the
        window's first frame (clip start + start index / fps seconds)."""
        n = self.n_frames if n_frames is None else int(n_frames)
        if not 1 <= n <= self.n_frames:
            raise ValueError(
                f"n_frames must be in [1, {self.n_frames}] for this source "
                f"(built with n_frames={self.n_frames}), got {n}"
            )
        k, start = self._locate(index)
        e = self._entries[k]
        frames = self._frames(k)[start : start + n].copy()  # copy: callers may edit in place
        ts = None
        if e.get("start"):
            ts = _dt.datetime.fromisoformat(e["start"]) + _dt.timedelta(seconds=start / float(e["fps"]))
        return BackgroundClip(
            frames=frames,
            clip_id=f"{e['clip_id']}@{start}",
            air_temperature_c=e.get("air_temperature_c"),
            timestamp=ts,
        )
