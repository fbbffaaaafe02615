"""Readers for real test footage (paper 4.1): folders of three-frame images or
of frame sequences, turned into model clips ``(T, H_out, W_out)`` float32 in
[0, 1], the same form as :class:`~thermalsynth_torch.dataset.ThermalSynthDataset`.

Two layouts.

``classes``: ``ROOT/fall/*`` and ``ROOT/no_fall/*``, each file one 8-bit RGB
image whose three channels are three consecutive frames (the paper's form of
the Intentional Fall set). Channel order ``rgb`` (default): **R = frame t,
G = frame t+1, B = frame t+2** (as a viewer shows it; ``cv2.imread``, which
returns BGR, puts frame t in its last channel). ``bgr`` reverses it. A missing
class folder means no samples of that class; an existing but empty one is bad
input.

``sequences``: ``ROOT/<sequence>/`` folders of frames, or video files
``ROOT/<sequence>.mp4`` (also .avi, .mov, .mkv), and ``ROOT/labels.csv`` with
the header ``sequence,start,end``: fall intervals in frame indices, inclusive.
A sequence may have several rows or none (no fall). Frame index ``k`` is the
``k``-th frame, 0-based, of the folder in natural order of the file names
(``f2.png`` before ``f10.png``) or of the video. Stacks are frames
``(i, ..., i + T - 1)`` for ``i = 0, stride, 2 * stride, ...`` while the last
frame exists. A stack is a fall when at least ``min_overlap`` of its frames
(default 1: any frame) lie inside some fall interval. Frames may be 8-bit grey
or RGB (converted to grey, ITU-R 601 luma: exact for grey stored as RGB).

Frame offset convention (intervals "as published"). An optional ``offset``
column (integer, default 0, per row) states how the published frame numbers
map to the 0-based index above: **index = number + offset**, for ``start``
and ``end`` alike (1-based numbers: ``offset = -1``). The intervals must land
inside the sequence after the offset. The package ships the 22 harbour
mannequin falls of jagob/harborfront-vad (``src/data/harbor_mannequin.py``:
``ANOMALY_INTERVALS``, 25 FPS, inclusive) as
``thermalsynth_torch/data/harbor_mannequin_intervals.json``
(:func:`published_intervals`), with the ``offset=1`` its authors pass to their
``anomaly_intervals_to_frame_level_gt``. That function is not in the
published repository; ``offset = +1`` is read as index = number + 1 because
``fall_10`` starts at 0 (a 1-based reading, number - 1, would give frame -1)
and the authors' frame extraction numbers the video's frames from 0 with a
black first frame (their note "ignore first black frame" for 00000.jpg).
Check it against your copy: :func:`write_labels` (or
``python -m thermalsynth_torch.realdata labels ROOT [--offset N]``) writes
``ROOT/labels.csv`` for the sequences found in ROOT, with the offset column,
so a different convention is one number to change.

Geometry of every frame, by its size: the camera size (config ``camera``,
384 x 288) is warped with the config's water polygon to ``warp.height`` x
``warp.width`` exactly as the dataset does (``cv2.warpPerspective``, bilinear,
zeros outside); the model size (185 x 115) is taken as it is (already
cropped); any other size is resized to the model size (``cv2.INTER_AREA``
when shrinking both sides, else ``cv2.INTER_LINEAR``) and counted as
``resized`` in the report.

Bad input raises :class:`DataError` naming the file. With ``skip_bad`` it is
recorded in ``dataset.skipped`` instead and the item is left out: a bad image
(classes), a bad frame (the stacks that contain it), a sequence with a bad
interval or too few frames (the whole sequence), a labels row naming a
missing sequence (the row).

Which files are images or videos, their order and how a frame is decoded are
the rules of :mod:`~thermalsynth_torch.imagefiles`, shared with the
background readers.
"""
from __future__ import annotations

import collections
import contextlib
import csv
import dataclasses
from collections.abc import Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from .imagefiles import VIDEO_EXTENSIONS, ImageFileError, list_images, mode_name, natural_key, read_grey, read_image
from .warp import water_homography

CLASS_DIRS = {"no_fall": 0, "fall": 1}
LABELS_FILE = "labels.csv"
PUBLISHED_INTERVALS = {"harbor_mannequin": "harbor_mannequin_intervals.json"}
"""Interval sets shipped in ``thermalsynth_torch/data`` (:func:`published_intervals`)."""
FORMATS = ("classes", "sequences")
CHANNEL_ORDERS = ("rgb", "bgr")


class DataError(ValueError):
    """Bad real-data input; the message starts with the offending file."""


@dataclasses.dataclass(frozen=True)
class Skipped:
    """One item left out under ``skip_bad``: the file and why."""

    path: str
    reason: str


@dataclasses.dataclass
class Sample:
    """One model input: ``clip`` (T, H_out, W_out) float32 in [0, 1], ``label``
    0/1, ``ident`` (file, or ``sequence:first-last`` frame indices)."""

    clip: np.ndarray
    label: int
    ident: str


# --------------------------------------------------------------------------- files


def list_entries(folder: Path) -> tuple[list[Path], list[Path]]:
    """Image files of ``folder`` in natural order
    (:func:`~thermalsynth_torch.imagefiles.list_images`), and the other entries
    (hidden files, other extensions, subfolders), which are ignored."""
    images = list_images(folder)
    known = set(images)
    return images, sorted((p for p in folder.iterdir() if p not in known), key=lambda q: natural_key(q.name))


@contextlib.contextmanager
def _data_errors() -> Iterator[None]:
    """An unreadable image is bad input like any other: a :class:`DataError`
    (what ``skip_bad`` records and evaluate reports)."""
    try:
        yield
    except ImageFileError as e:
        raise DataError(str(e)) from None


def read_stack_image(path: Path, channel_order: str = "rgb") -> np.ndarray:
    """A three-frame image -> frames ``(3, H, W)`` uint8, frame t first.

    ``rgb``: R, G, B = t, t+1, t+2; ``bgr``: B, G, R = t, t+1, t+2.
    """
    with _data_errors():
        arr, mode = read_image(path)
    if mode != "RGB":
        raise DataError(f"{path}: {mode_name(mode)} image; expected 3 channels (RGB), "
                        "one consecutive frame per channel")
    frames = np.ascontiguousarray(arr.transpose(2, 0, 1))
    return frames if channel_order == "rgb" else frames[::-1].copy()


def write_stack_image(path: Path, frames: np.ndarray, channel_order: str = "rgb") -> None:
    """Inverse of :func:`read_stack_image`: frames ``(3, H, W)`` 8-bit levels to an
    RGB image (lossless for PNG). Values are rounded and clipped to [0, 255]."""
    f = np.clip(np.rint(np.asarray(frames, np.float64)), 0, 255).astype(np.uint8)
    if f.ndim != 3 or f.shape[0] != 3:
        raise ValueError(f"expected frames (3, H, W), got {f.shape}")
    if channel_order == "bgr":
        f = f[::-1]
    Image.fromarray(np.ascontiguousarray(f.transpose(1, 2, 0)), mode="RGB").save(path)


def read_video(path: Path) -> list[np.ndarray]:
    """All frames of a video as grey ``(H, W)`` uint8 (BGR -> grey, cv2 weights)."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise DataError(f"{path}: cannot open video")
    frames = []
    try:
        while True:
            ok, f = cap.read()
            if not ok:
                break
            frames.append(f if f.ndim == 2 else cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    finally:
        cap.release()
    if not frames:
        raise DataError(f"{path}: video has no readable frames")
    return frames


# --------------------------------------------------------------------------- geometry


@dataclasses.dataclass(frozen=True)
class FrameGeometry:
    """How a frame of any size becomes a model-input frame (see module doc)."""

    camera_hw: tuple[int, int]
    out_hw: tuple[int, int]
    homography: np.ndarray

    @classmethod
    def from_config(cls, cfg) -> FrameGeometry:
        m = water_homography(cfg.warp.polygon, cfg.warp.height, cfg.warp.width)
        return cls((cfg.camera.height, cfg.camera.width), (cfg.warp.height, cfg.warp.width), m)

    def kind(self, hw: tuple[int, int]) -> str:
        """``warped`` (camera size), ``cropped`` (model size) or ``resized``."""
        if tuple(hw) == self.camera_hw:
            return "warped"
        return "cropped" if tuple(hw) == self.out_hw else "resized"

    def to_model(self, frame: np.ndarray) -> np.ndarray:
        """Grey frame (H, W), 8-bit levels -> (H_out, W_out) float32 in [0, 1]."""
        h, w = self.out_hw
        kind = self.kind(frame.shape[:2])
        f = np.asarray(frame, np.float32)
        if kind == "warped":
            # Same call as the dataset's warp, so real and synthetic clips match.
            f = cv2.warpPerspective(f, self.homography, (w, h), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        elif kind == "resized":
            shrink = frame.shape[0] >= h and frame.shape[1] >= w
            f = cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
        return np.clip(f, 0.0, 255.0) * np.float32(1.0 / 255.0)


# --------------------------------------------------------------------------- datasets


class _Folder:
    """Shared bookkeeping: bad input raises or is recorded (``skip_bad``)."""

    format = ""

    def __init__(self, root: Path, geometry: FrameGeometry, n_frames: int, skip_bad: bool) -> None:
        self.root = Path(root)
        self.geometry = geometry
        self.n_frames = n_frames
        self.skip_bad = skip_bad
        self.skipped: list[Skipped] = []
        self.ignored: list[str] = []
        self.geometry_counts: collections.Counter = collections.Counter()
        self.stacks_skipped = 0

    def _bad(self, err: DataError, path: Path | str) -> None:
        if not self.skip_bad:
            raise err
        self.skipped.append(Skipped(str(path), str(err)))

    def _clip(self, frames: Sequence[np.ndarray]) -> np.ndarray:
        for f in frames:
            self.geometry_counts[self.geometry.kind(f.shape[:2])] += 1
        return np.stack([self.geometry.to_model(f) for f in frames]).astype(np.float32)

    def __iter__(self) -> Iterator[Sample]:  # pragma: no cover - abstract
        raise NotImplementedError


class ClassesFolder(_Folder):
    """``ROOT/fall/*`` and ``ROOT/no_fall/*`` three-frame images (module doc)."""

    format = "classes"

    def __init__(self, root: Path, geometry: FrameGeometry, n_frames: int = 3, skip_bad: bool = False,
                 channel_order: str = "rgb") -> None:
        super().__init__(root, geometry, n_frames, skip_bad)
        if channel_order not in CHANNEL_ORDERS:
            raise ValueError(f"channel_order must be one of {CHANNEL_ORDERS}, got {channel_order!r}")
        if n_frames != 3:
            raise DataError(f"{self.root}: classes images hold 3 frames, but the model takes {n_frames}")
        self.channel_order = channel_order
        self.files: list[tuple[Path, int]] = []
        self._scan()

    def _scan(self) -> None:
        present = [d for d in CLASS_DIRS if (self.root / d).is_dir()]
        if not present:
            raise DataError(f"{self.root}: no fall/ or no_fall/ subfolder (classes format)")
        for p in sorted(self.root.iterdir()):
            if p.name not in CLASS_DIRS:
                self.ignored.append(str(p))
        for d in present:
            images, other = list_entries(self.root / d)
            self.ignored += [str(p) for p in other]
            if not images:
                self._bad(DataError(f"{self.root / d}: folder holds no images"), self.root / d)
            self.files += [(p, CLASS_DIRS[d]) for p in images]

    def __iter__(self) -> Iterator[Sample]:
        for path, label in self.files:
            try:
                frames = read_stack_image(path, self.channel_order)
            except DataError as e:
                self._bad(e, path)
                continue
            yield Sample(self._clip(list(frames)), label, str(path.relative_to(self.root)))


@dataclasses.dataclass
class _Sequence:
    name: str
    source: Path  # folder or video file
    frames: list[Path] | None  # None for a video
    intervals: list[tuple[int, int, int]]  # (start, end, labels.csv line)


class SequencesFolder(_Folder):
    """``ROOT/<sequence>/`` frame folders or videos plus ``ROOT/labels.csv`` (module doc)."""

    format = "sequences"

    def __init__(self, root: Path, geometry: FrameGeometry, n_frames: int = 3, skip_bad: bool = False,
                 stride: int = 1, min_overlap: int = 1) -> None:
        super().__init__(root, geometry, n_frames, skip_bad)
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        if not 1 <= min_overlap <= n_frames:
            raise ValueError(f"min_overlap must be in [1, {n_frames}], got {min_overlap}")
        self.stride = stride
        self.min_overlap = min_overlap
        self.labels_path = self.root / LABELS_FILE
        self.sequences: dict[str, _Sequence] = {}
        self.frame_counts: dict[str, int] = {}  # frames of each sequence read so far (its stacks were made)
        self._scan()

    # ------------------------------------------------------------------ scan

    def _scan(self) -> None:
        if not self.labels_path.is_file():
            raise DataError(f"{self.labels_path}: missing (sequences format needs labels.csv)")
        for p in sorted(self.root.iterdir(), key=lambda q: natural_key(q.name)):
            if p.name.startswith(".") or p == self.labels_path:
                continue
            if p.is_dir():
                name, frames = p.name, list_images(p)
            elif p.is_file() and p.suffix.lower() in VIDEO_EXTENSIONS:
                name, frames = p.stem, None
            else:
                self.ignored.append(str(p))
                continue
            if name in self.sequences:
                raise DataError(f"{p}: sequence {name!r} given twice ({self.sequences[name].source})")
            self.sequences[name] = _Sequence(name, p, frames, [])
        if not self.sequences:
            raise DataError(f"{self.root}: no sequence folders or videos")
        self._read_labels()
        for seq in list(self.sequences.values()):
            if seq.frames is not None:
                try:
                    self._check_sequence(seq, len(seq.frames))
                except DataError as e:
                    self._drop(seq, e)

    def _read_labels(self) -> None:
        """Parse labels.csv into the sequences' intervals; check each row."""
        try:
            with open(self.labels_path, newline="") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError) as e:
            raise DataError(f"{self.labels_path}: cannot read ({e})") from None
        header = [h.strip().lower() for h in rows[0]] if rows else []
        if not {"sequence", "start", "end"} <= set(header):
            raise DataError(f"{self.labels_path}: header must be 'sequence,start,end', got {','.join(header)!r}")
        col = {k: header.index(k) for k in ("sequence", "start", "end")}
        if "offset" in header:
            col["offset"] = header.index("offset")
        bad_seqs: dict[str, DataError] = {}
        for line, row in enumerate(rows[1:], start=2):
            if not row or all(not c.strip() for c in row):
                continue
            where = f"{self.labels_path} line {line}"
            name = row[col["sequence"]].strip() if len(row) > col["sequence"] else ""
            try:
                start, end = self._parse_interval(row, col, where)
            except DataError as e:
                if name in self.sequences:
                    bad_seqs.setdefault(name, e)
                else:
                    self._bad(e, self.labels_path)
                continue
            if name not in self.sequences:
                self._bad(DataError(f"{where}: sequence {name!r} has no folder or video in {self.root}"),
                          self.labels_path)
                continue
            self.sequences[name].intervals.append((start, end, line))
        for name, err in bad_seqs.items():
            self._drop(self.sequences[name], err)

    @staticmethod
    def _parse_interval(row: list[str], col: dict, where: str) -> tuple[int, int]:
        """0-based inclusive (start, end) of one row: the published numbers plus ``offset``."""
        need = max(v for k, v in col.items() if k != "offset")
        if len(row) <= need:
            raise DataError(f"{where}: expected sequence,start,end, got {','.join(row)!r}")
        try:
            start, end = int(row[col["start"]].strip()), int(row[col["end"]].strip())
        except ValueError:
            raise DataError(f"{where}: start and end must be integers, got "
                            f"{row[col['start']]!r}, {row[col['end']]!r}") from None
        off_text = row[col["offset"]].strip() if "offset" in col and len(row) > col["offset"] else ""
        try:
            offset = int(off_text) if off_text else 0
        except ValueError:
            raise DataError(f"{where}: offset must be an integer, got {off_text!r}") from None
        if offset:
            if start + offset < 0 or end + offset < 0:
                raise DataError(f"{where}: interval {start}-{end} with offset {offset} starts before frame 0")
            start, end = start + offset, end + offset
        if start < 0 or end < 0:
            raise DataError(f"{where}: negative frame index in interval {start}-{end}")
        if start > end:
            raise DataError(f"{where}: start {start} > end {end}")
        return start, end

    def _check_sequence(self, seq: _Sequence, n: int) -> None:
        """Frame count against the model's T and the intervals (``n`` frames)."""
        if n == 0:
            raise DataError(f"{seq.source}: sequence holds no frames")
        if n < self.n_frames:
            raise DataError(f"{seq.source}: {n} frames, fewer than the {self.n_frames} of one stack")
        for start, end, line in seq.intervals:
            if end >= n:
                raise DataError(f"{self.labels_path} line {line}: interval {start}-{end} of {seq.name!r} "
                                f"ends beyond its last frame {n - 1} ({seq.source})")

    def _drop(self, seq: _Sequence, err: DataError) -> None:
        self._bad(err, seq.source)
        self.sequences.pop(seq.name, None)

    # ------------------------------------------------------------------ stacks

    def fall_frames(self, seq: _Sequence, n: int) -> np.ndarray:
        """``(n,)`` bool: frame inside some fall interval of ``seq``."""
        fall = np.zeros(n, bool)
        for start, end, _ in seq.intervals:
            fall[start:end + 1] = True
        return fall

    def stack_starts(self, n: int) -> range:
        """First frame of each stack of a sequence of ``n`` frames."""
        return range(0, n - self.n_frames + 1, self.stride)

    def _load(self, seq: _Sequence) -> list[np.ndarray | None] | None:
        """Decoded frames (``None`` for a bad frame under ``skip_bad``), or
        ``None`` when the whole sequence is dropped."""
        if seq.frames is None:
            try:
                frames: list = read_video(seq.source)
                self._check_sequence(seq, len(frames))
            except DataError as e:
                self._drop(seq, e)
                return None
            return frames
        frames = []
        for p in seq.frames:
            try:
                with _data_errors():
                    frames.append(read_grey(p))
            except DataError as e:
                self._bad(e, p)
                frames.append(None)
        sizes = collections.Counter(f.shape for f in frames if f is not None)
        if len(sizes) > 1:
            common = sizes.most_common(1)[0][0]
            for i, (p, f) in enumerate(zip(seq.frames, frames, strict=True)):
                if f is not None and f.shape != common:
                    self._bad(DataError(f"{p}: frame size {f.shape[1]}x{f.shape[0]} differs from the "
                                        f"sequence's {common[1]}x{common[0]}"), p)
                    frames[i] = None
        return frames

    def __iter__(self) -> Iterator[Sample]:
        t = self.n_frames
        for seq in list(self.sequences.values()):
            frames = self._load(seq)
            if frames is None:
                continue
            n = len(frames)
            self.frame_counts[seq.name] = n
            fall = self.fall_frames(seq, n)
            model = [None if f is None else self.geometry.to_model(f) for f in frames]
            for f in frames:
                if f is not None:
                    self.geometry_counts[self.geometry.kind(f.shape)] += 1
            for i in self.stack_starts(n):
                window = model[i:i + t]
                if any(f is None for f in window):
                    self.stacks_skipped += 1
                    continue
                label = int(fall[i:i + t].sum() >= self.min_overlap)
                yield Sample(np.stack(window).astype(np.float32), label, f"{seq.name}:{i}-{i + t - 1}")


# --------------------------------------------------------------------------- published intervals


def published_intervals(name: str = "harbor_mannequin") -> dict:
    """A shipped interval set (:data:`PUBLISHED_INTERVALS`): the JSON's ``source``,
    ``convention``, ``fps``, ``offset`` (index = number + offset) and ``intervals``,
    a list of ``[sequence, start, end]`` as published (inclusive)."""
    import importlib.resources
    import json

    if name not in PUBLISHED_INTERVALS:
        raise ValueError(f"unknown interval set {name!r}; known: {', '.join(PUBLISHED_INTERVALS)}")
    text = importlib.resources.files("thermalsynth_torch").joinpath("data", PUBLISHED_INTERVALS[name]).read_text()
    return json.loads(text)


def write_labels(root: Path, name: str = "harbor_mannequin", offset: int | None = None,
                 only_present: bool = True) -> Path:
    """Write ``root/labels.csv`` (``sequence,start,end,offset``) from a shipped interval set
    for the user's copy of its videos in ``root`` (folders of frames or videos named after the
    sequences, e.g. ``fall_01.mp4``). ``offset`` (index = number + offset) defaults to the
    set's; ``only_present`` keeps the rows whose sequence is in ``root`` (none found: an
    error naming the missing ones). Returns the path written."""
    root = Path(root)
    data = published_intervals(name)
    off = int(data["offset"] if offset is None else offset)
    rows = [(str(n), int(a), int(b)) for n, a, b in data["intervals"]]
    if only_present:
        if not root.is_dir():
            raise DataError(f"{root}: does not exist or is not a folder")
        present = {p.name if p.is_dir() else p.stem for p in root.iterdir()
                   if not p.name.startswith(".") and (p.is_dir() or p.suffix.lower() in VIDEO_EXTENSIONS)}
        kept = [r for r in rows if r[0] in present]
        if not kept:
            raise DataError(f"{root}: none of the sequences of {name!r} ({rows[0][0]} ... {rows[-1][0]}) "
                            f"is a folder or video here")
        rows = kept
    path = root / LABELS_FILE
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sequence", "start", "end", "offset"])
        w.writerows((n, a, b, off) for n, a, b in rows)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m thermalsynth_torch.realdata labels ROOT [--set NAME] [--offset N]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m thermalsynth_torch.realdata",
                                 description="Write ROOT/labels.csv (sequences layout) from a shipped set of "
                                             "published fall intervals, for your copy of its videos.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    lab = sub.add_parser("labels", help="write ROOT/labels.csv")
    lab.add_argument("root", type=Path, help="folder of the sequences (frame folders or videos named fall_01, ...)")
    lab.add_argument("--set", default="harbor_mannequin", choices=sorted(PUBLISHED_INTERVALS))
    lab.add_argument("--offset", type=int, default=None,
                     help="0-based frame index = published number + OFFSET (default: the set's; "
                          "harbor_mannequin: 1)")
    lab.add_argument("--all", action="store_true", help="write every interval, also of sequences not in ROOT")
    args = ap.parse_args(argv)
    try:
        path = write_labels(args.root, args.set, args.offset, only_present=not args.all)
    except DataError as e:
        ap.exit(2, f"error: {e}\n")
    print(path)
    return 0


def detect_format(root: Path) -> str:
    """``classes`` (fall/ or no_fall/ subfolder) or ``sequences`` (labels.csv)."""
    root = Path(root)
    if not root.exists():
        raise DataError(f"{root}: does not exist")
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    is_seq = (root / LABELS_FILE).is_file()
    is_cls = any((root / d).is_dir() for d in CLASS_DIRS)
    if is_seq and is_cls:
        raise DataError(f"{root}: has both labels.csv and fall/ or no_fall/; pass --format")
    if is_seq:
        return "sequences"
    if is_cls:
        return "classes"
    if not any(p for p in root.iterdir() if not p.name.startswith(".")):
        raise DataError(f"{root}: folder is empty")
    raise DataError(f"{root}: neither fall/ and no_fall/ subfolders (classes) nor labels.csv (sequences)")


def open_folder(root: Path, fmt: str, geometry: FrameGeometry, n_frames: int, skip_bad: bool = False,
                stride: int = 1, min_overlap: int = 1, channel_order: str = "rgb") -> _Folder:
    """A :class:`ClassesFolder` or :class:`SequencesFolder` for ``root``;
    ``fmt`` is ``classes``, ``sequences`` or ``auto`` (:func:`detect_format`)."""
    root = Path(root)
    if fmt == "auto":
        fmt = detect_format(root)
    elif not root.is_dir():
        raise DataError(f"{root}: does not exist or is not a folder")
    if fmt == "classes":
        return ClassesFolder(root, geometry, n_frames, skip_bad, channel_order)
    if fmt == "sequences":
        return SequencesFolder(root, geometry, n_frames, skip_bad, stride, min_overlap)
    raise ValueError(f"format must be classes, sequences or auto, got {fmt!r}")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
