"""Background extraction (paper, section 3.1) and the background sources."""
from __future__ import annotations

import datetime as dt
import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from thermalsynth_torch.backgrounds import check_source
from thermalsynth_torch.backgrounds.base import BackgroundClip
from thermalsynth_torch.backgrounds.folder import ImageFolderSource, ResizedFramesWarning
from thermalsynth_torch.backgrounds.ltd import (
    LTDBackgroundSource,
    discover_ltd_clips,
    extract_backgrounds,
    read_ltd_metadata,
)
from thermalsynth_torch.backgrounds.median import (
    UnreadableClipError,
    UnreadableClipWarning,
    load_harbour_mask,
    median_background,
    read_frame_folder,
    sample_video_1fps,
)
from thermalsynth_torch.config import ConfigError, load_config

REPO = Path(__file__).resolve().parents[1]
LTD_FRAMES = Path(__file__).resolve().parents[2] / "shared" / "data" / "ltd"

# Synthetic harbour clip: 64x48, 5 FPS, 12 s.
H, W, FPS, DURATION_S = 48, 64, 5, 12
MASK_X = 32  # harbour mask = columns x < 32
RAMP = (slice(0, 10), slice(48, 64))  # outside the mask, brightness rises with time
BLOB_ROWS = slice(20, 28)
CODEC_TOL = 16  # max abs error of one decoded pixel (mp4v / MJPG at this size)

_yy, _xx = np.mgrid[0:H, 0:W]
BACKGROUND = (70 + 30 * np.sin(_xx / 5) + 20 * np.cos(_yy / 4)).astype(np.uint8)


def scene(k: int) -> np.ndarray:
    """Frame ``k``: static texture, a ramp outside the mask, and an 8x8 hot
    blob moving right 4 px/s (inside the mask for t < 6 s, outside after 8 s)."""
    t = k / FPS
    f = BACKGROUND.copy()
    f[RAMP] = int(40 + 15 * t)
    x0 = int(round(4 * t))
    f[BLOB_ROWS, x0 : x0 + 8] = 250
    return f


def write_video(path_no_ext: Path, frames: list[np.ndarray], fps: float = FPS) -> Path:
    """Write grey frames with mp4v (.mp4), or MJPG (.avi) where mp4v is missing."""
    path_no_ext.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape
    for fourcc, ext in (("mp4v", ".mp4"), ("MJPG", ".avi")):
        path = path_no_ext.with_suffix(ext)
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h), True)
        if not writer.isOpened():
            continue
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
        writer.release()
        cap = cv2.VideoCapture(str(path))
        ok = cap.isOpened() and cap.read()[0]
        cap.release()
        if ok:
            return path
        path.unlink()
    pytest.skip("no working cv2 video codec (mp4v, MJPG) in this OpenCV build")


def make_ltd_tree(root: Path, clip: str = "clip_25_1123", day: str = "20210213") -> Path:
    return write_video(root / day / clip, [scene(k) for k in range(FPS * DURATION_S)])


def write_mask(path: Path) -> Path:
    mask = np.zeros((H, W), np.uint8)
    mask[:, :MASK_X] = 255
    cv2.imwrite(str(path), mask)
    return path


METADATA = (
    " Folder name , Clip Name ,DateTime, Temperature ,Humidity,Precipitation,Dew Point,"
    "Wind Direction,Wind Speed,Sun Radiation Intensity,Min of sunshine latest 10 min\n"
    "20210213,clip_25_1123.mp4,13/02/2021 11:23,-3.5,81,0,-6.2,90,4.1,120,3\n"
    "20210213,clip_26_1153,13/02/2021 11:53,-3.1,80,0,-6.0,95,3.9,150,10\n"
)


# --------------------------------------------------------------------------- median


def test_median_odd_n_equals_np_median_inside_mask_raw_outside():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(7, 5, 6), dtype=np.uint8)
    mask = rng.random((5, 6)) < 0.5
    out = median_background(frames, mask)
    assert out.dtype == np.uint8 and out.shape == frames.shape
    expected = np.median(frames, axis=0)  # odd N: an exact integer level
    for n in range(7):
        np.testing.assert_array_equal(out[n][mask], expected[mask].astype(np.uint8))
        np.testing.assert_array_equal(out[n][~mask], frames[n][~mask])


def test_median_even_n_is_lower_median():
    frames = np.zeros((4, 1, 2), np.uint8)
    frames[:, 0, 0] = [40, 10, 30, 20]  # np.median = 25, lower median = 20
    frames[:, 0, 1] = [7, 7, 9, 9]  # np.median = 8, lower median = 7
    out = median_background(frames, np.ones((1, 2), bool))
    assert out[:, 0, 0].tolist() == [20] * 4
    assert out[:, 0, 1].tolist() == [7] * 4

    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, size=(6, 8, 9), dtype=np.uint8)
    out = median_background(frames, np.ones((8, 9), bool))
    np.testing.assert_array_equal(out[0], np.sort(frames, axis=0)[2])
    assert np.all(out[0] <= np.median(frames, axis=0))


def test_median_rejects_bad_inputs():
    frames = np.zeros((3, 4, 5), np.uint8)
    with pytest.raises(ValueError, match="mask"):
        median_background(frames, np.ones((5, 4), bool))
    with pytest.raises(ValueError, match="uint8"):
        median_background(frames.astype(np.float32), np.ones((4, 5), bool))


def test_load_harbour_mask(tmp_path):
    path = write_mask(tmp_path / "mask.png")
    mask = load_harbour_mask(path, (H, W))
    assert mask.dtype == bool and mask[:, :MASK_X].all() and not mask[:, MASK_X:].any()
    assert load_harbour_mask(None, (3, 4)).all()
    with pytest.raises(ValueError, match=r"mask\.png.*64x48.*100x50"):
        load_harbour_mask(path, (50, 100))


# --------------------------------------------------------------------------- reading


def test_sample_video_picks_frames_nearest_each_second(tmp_path):
    # Frame k is uniformly 10 + 4k, so each sampled level tells its source frame.
    path = write_video(tmp_path / "levels", [np.full((H, W), 10 + 4 * k, np.uint8) for k in range(60)])
    cap = cv2.VideoCapture(str(path))
    decoded = []  # reference: every frame, decoded sequentially
    while (res := cap.read())[0]:
        decoded.append(cv2.cvtColor(res[1], cv2.COLOR_BGR2GRAY))
    cap.release()
    assert len(decoded) == 60
    frames = sample_video_1fps(path)
    assert len(frames) == 12
    assert all(f.dtype == np.uint8 and f.shape == (H, W) for f in frames)
    for j, f in enumerate(frames):  # t = j s is frame 5 j at 5 FPS
        np.testing.assert_array_equal(f, decoded[5 * j])
    levels = np.array([f.mean() for f in frames])
    np.testing.assert_allclose(levels, 10 + 4 * np.arange(0, 60, 5), atol=4)
    half = sample_video_1fps(path, fps_out=0.5)
    assert len(half) == 6
    np.testing.assert_array_equal(half[1], decoded[10])


def test_sample_video_fractional_fps_rounds_to_nearest_frame(tmp_path):
    path = write_video(tmp_path / "slow", [np.full((H, W), 10 + 9 * k, np.uint8) for k in range(25)], fps=2.5)
    cap = cv2.VideoCapture(str(path))
    decoded = []
    while (res := cap.read())[0]:
        decoded.append(cv2.cvtColor(res[1], cv2.COLOR_BGR2GRAY))
    cap.release()
    frames = sample_video_1fps(path)
    # t = j s -> frame round(2.5 j), ties upwards; t = 10 s would be frame 25 (absent).
    picked = [0, 3, 5, 8, 10, 13, 15, 18, 20, 23]
    assert len(frames) == len(picked)
    for f, k in zip(frames, picked, strict=True):
        np.testing.assert_array_equal(f, decoded[k])


def test_unreadable_video_and_frames_raise_naming_the_file(tmp_path):
    bad = tmp_path / "garbage.mp4"
    bad.write_bytes(os.urandom(2000))
    with pytest.raises(UnreadableClipError, match="garbage.mp4"):
        sample_video_1fps(bad)
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "img_1.png"), BACKGROUND)
    (folder / "img_2.png").write_bytes(b"not a png")
    with pytest.raises(UnreadableClipError, match="img_2.png"):
        read_frame_folder(folder)


def test_read_frame_folder_natural_order(tmp_path):
    for k in (10, 2, 1):
        cv2.imwrite(str(tmp_path / f"image_{k}.png"), np.full((4, 5), k, np.uint8))
    assert [int(f[0, 0]) for f in read_frame_folder(tmp_path)] == [1, 2, 10]


# --------------------------------------------------------------------------- LTD tree


def test_discovery_layouts_and_names(tmp_path):
    (tmp_path / "Video Clips" / "20210213").mkdir(parents=True)
    (tmp_path / "Video Clips" / "20210213" / "clip_25_1123.mp4").write_bytes(b"x")
    (tmp_path / "20210401").mkdir()
    (tmp_path / "20210401" / "clip_0_0000.avi").write_bytes(b"x")
    (tmp_path / "20210401" / "clip_1_0002").mkdir()
    (tmp_path / "20210401" / "notes.txt").write_text("x")
    clips = discover_ltd_clips(tmp_path)
    assert [c.clip_id for c in clips] == ["20210213/clip_25_1123", "20210401/clip_0_0000", "20210401/clip_1_0002"]
    assert clips[0].start == dt.datetime(2021, 2, 13, 11, 23)
    assert [c.is_frame_folder for c in clips] == [False, False, True]


def test_extraction_removes_blob_in_mask_keeps_outside_and_order(tmp_path):
    make_ltd_tree(tmp_path / "ltd")
    summary = extract_backgrounds(tmp_path / "ltd", tmp_path / "cache", mask=write_mask(tmp_path / "m.png"),
                                  progress=False)
    assert summary.done == ["20210213/clip_25_1123"] and not summary.unreadable
    with np.load(tmp_path / "cache" / "20210213" / "clip_25_1123.npz") as z:
        frames = z["frames"]
    assert frames.dtype == np.uint8 and frames.shape == (DURATION_S, H, W)  # 1 FPS sampling

    inside = np.abs(frames[:, :, :MASK_X].astype(int) - BACKGROUND[None, :, :MASK_X])
    assert inside.max() <= CODEC_TOL and inside.mean() < 4
    # t = 2 s: the blob covered x 8..15 in the video; gone in the extracted frame.
    assert abs(frames[2, BLOB_ROWS, 8:16].mean() - BACKGROUND[BLOB_ROWS, 8:16].mean()) < 5
    # t = 10 s: blob at x 40..47, outside the mask: kept as recorded.
    assert frames[10, BLOB_ROWS, 40:48].mean() > 230
    assert frames[2, BLOB_ROWS, 40:48].mean() < 150
    ramp = frames[:, RAMP[0], RAMP[1]].mean(axis=(1, 2))
    assert np.all(np.diff(ramp) > 8)  # 15 levels per second, frame order kept

    index = json.loads((tmp_path / "cache" / "index.json").read_text())
    assert index["n_clips"] == 1 and index["frame_size"] == [H, W]
    assert index["clips"][0]["n_frames"] == DURATION_S and index["clips"][0]["start"] == "2021-02-13T11:23:00"


def test_extraction_without_mask_medians_whole_frame(tmp_path):
    make_ltd_tree(tmp_path / "ltd")
    extract_backgrounds(tmp_path / "ltd", tmp_path / "cache", progress=False)
    with np.load(tmp_path / "cache" / "20210213" / "clip_25_1123.npz") as z:
        frames = z["frames"]
    assert frames[10, BLOB_ROWS, 40:48].mean() < 150  # blob removed everywhere
    assert np.ptp(frames[:, RAMP[0], RAMP[1]].mean(axis=(1, 2))) < 1  # every frame identical


def test_extraction_is_resumable(tmp_path):
    make_ltd_tree(tmp_path / "ltd")
    make_ltd_tree(tmp_path / "ltd", clip="clip_26_1153")
    cache = tmp_path / "cache"
    first = extract_backgrounds(tmp_path / "ltd", cache, progress=False)
    assert len(first.done) == 2
    f25 = cache / "20210213" / "clip_25_1123.npz"
    mtime = f25.stat().st_mtime_ns

    second = extract_backgrounds(tmp_path / "ltd", cache, progress=False)
    assert second.done == [] and len(second.skipped_cached) == 2
    assert f25.stat().st_mtime_ns == mtime

    f25.unlink()
    third = extract_backgrounds(tmp_path / "ltd", cache, progress=False)
    assert third.done == ["20210213/clip_25_1123"] and third.skipped_cached == ["20210213/clip_26_1153"]
    assert f25.is_file() and third.n_indexed == 2
    assert not list(cache.rglob("*.tmp"))


def test_unreadable_clips_are_warned_and_skipped(tmp_path):
    root = tmp_path / "ltd"
    make_ltd_tree(root)
    (root / "20210213" / "clip_3_0400.mp4").write_bytes(os.urandom(4000))
    broken = root / "20210213" / "clip_4_0500"
    broken.mkdir()
    (broken / "img_0.jpg").write_bytes(b"\xff\xd8 truncated")
    with pytest.warns(UnreadableClipWarning) as record:
        summary = extract_backgrounds(root, tmp_path / "cache", progress=False)
    messages = " ".join(str(w.message) for w in record)
    assert "clip_3_0400.mp4" in messages and "img_0.jpg" in messages
    assert summary.done == ["20210213/clip_25_1123"]
    assert sorted(Path(p).name for p, _ in summary.unreadable) == ["clip_3_0400.mp4", "img_0.jpg"]
    assert "clip_3_0400.mp4" in str(summary)


def test_frame_folder_release_used_as_shipped(tmp_path):
    clip = tmp_path / "ltd" / "20210214" / "clip_1_0100"
    clip.mkdir(parents=True)
    for j in range(5):
        cv2.imwrite(str(clip / f"image_{j:04d}.png"), scene(5 * j))
    extract_backgrounds(tmp_path / "ltd", tmp_path / "cache", mask=write_mask(tmp_path / "m.png"), progress=False)
    with np.load(tmp_path / "cache" / "20210214" / "clip_1_0100.npz") as z:
        frames, fps = z["frames"], float(z["fps"])
    assert fps == 1.0 and frames.shape == (5, H, W)
    for j in range(5):  # lossless PNG: exact outside the mask
        np.testing.assert_array_equal(frames[j][:, MASK_X:], scene(5 * j)[:, MASK_X:])
    np.testing.assert_array_equal(frames[:, :, :MASK_X], np.broadcast_to(BACKGROUND[:, :MASK_X], (5, H, MASK_X)))


def test_mask_of_wrong_size_stops_the_run(tmp_path):
    make_ltd_tree(tmp_path / "ltd")
    cv2.imwrite(str(tmp_path / "small.png"), np.full((10, 10), 255, np.uint8))
    with pytest.raises(ValueError, match=r"small\.png.*10x10.*64x48"):
        extract_backgrounds(tmp_path / "ltd", tmp_path / "cache", mask=tmp_path / "small.png", progress=False)


# --------------------------------------------------------------------------- metadata


def test_read_ltd_metadata(tmp_path):
    assert read_ltd_metadata(tmp_path / "missing.csv") is None
    path = tmp_path / "metadata.csv"
    path.write_text(METADATA)
    meta = read_ltd_metadata(path)
    row = meta[("20210213", "clip_25_1123")]
    assert row["temperature_c"] == -3.5 and row["datetime"] == dt.datetime(2021, 2, 13, 11, 23)
    assert row["humidity"] == 81 and row["wind_speed"] == 4.1
    assert meta[("20210213", "clip_26_1153")]["temperature_c"] == -3.1

    path.write_text(METADATA + "20210213,clip_27_1223,13/02/2021 12:23,warm,80,0,-6,95,3.9,150,10\n")
    with pytest.raises(ValueError, match=r"metadata\.csv, line 4.*Temperature.*'warm'"):
        read_ltd_metadata(path)
    path.write_text(METADATA + "20210213,clip_27_1223,-3\n")
    with pytest.raises(ValueError, match=r"metadata\.csv, line 4: 3 fields"):
        read_ltd_metadata(path)
    path.write_text("Folder name,Clip Name,DateTime\n")
    with pytest.raises(ValueError, match="temperature"):
        read_ltd_metadata(path)


def test_metadata_temperature_and_timestamp_reach_the_source(tmp_path):
    root = tmp_path / "LTD"
    (root / "Video Clips").mkdir(parents=True)
    make_ltd_tree(root / "Video Clips")
    (root / "metadata.csv").write_text(METADATA)
    # root given as the dataset's "Video Clips" folder: metadata.csv is in its parent
    summary = extract_backgrounds(root / "Video Clips", tmp_path / "cache", progress=False)
    assert summary.metadata_path == root / "metadata.csv"

    source = LTDBackgroundSource(tmp_path / "cache", n_frames=3)
    assert len(source) == DURATION_S - 2 and source.frame_size == (H, W)
    clip = source.clip(5, 3)
    assert isinstance(clip, BackgroundClip)
    assert clip.clip_id == "20210213/clip_25_1123@5"
    assert clip.air_temperature_c == -3.5
    assert clip.timestamp == dt.datetime(2021, 2, 13, 11, 23, 5)
    assert clip.frames.shape == (3, H, W) and clip.frames.dtype == np.uint8


def test_source_windows_follow_cached_frames(tmp_path):
    make_ltd_tree(tmp_path / "ltd")
    make_ltd_tree(tmp_path / "ltd", clip="clip_26_1153")
    cache = tmp_path / "cache"
    extract_backgrounds(tmp_path / "ltd", cache, progress=False)
    source = LTDBackgroundSource(cache, n_frames=4, cache_clips=1)
    per_clip = DURATION_S - 3
    assert len(source) == 2 * per_clip
    with np.load(cache / "20210213" / "clip_26_1153.npz") as z:
        second = z["frames"]
    clip = source.clip(per_clip + 2)  # third window of the second clip
    assert clip.clip_id == "20210213/clip_26_1153@2" and clip.air_temperature_c is None
    np.testing.assert_array_equal(clip.frames, second[2:6])
    assert source.clip(per_clip - 1).clip_id == "20210213/clip_25_1123@8"  # last window stays inside clip 1
    assert source.clip(0, 2).frames.shape == (2, H, W)
    with pytest.raises(IndexError):
        source.clip(len(source))
    with pytest.raises(ValueError, match="n_frames"):
        source.clip(0, 5)


def test_source_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nothing_here.*extract"):
        LTDBackgroundSource(tmp_path / "nothing_here")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"index\.json.*extract"):
        LTDBackgroundSource(tmp_path / "empty")

    make_ltd_tree(tmp_path / "ltd")
    cache = tmp_path / "cache"
    extract_backgrounds(tmp_path / "ltd", cache, progress=False)
    index_path = cache / "index.json"
    index = json.loads(index_path.read_text())
    other = dict(index["clips"][0], clip_id="20210214/clip_0_0000", frame_size=[288, 384])
    index["clips"].append(other)
    index_path.write_text(json.dumps(index))
    with pytest.raises(ValueError, match=r"frame sizes differ.*clip_25_1123.*clip_0_0000"):
        LTDBackgroundSource(cache)


# --------------------------------------------------------------------------- CLI


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "thermalsynth_torch.backgrounds", *args],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=120,
    )


def test_cli_extract_info_and_bad_root(tmp_path):
    make_ltd_tree(tmp_path / "ltd")
    (tmp_path / "ltd" / "20210213" / "clip_9_0900.mp4").write_bytes(b"garbage")
    cache = tmp_path / "cache"
    res = _cli("extract", "--root", str(tmp_path / "ltd"), "--cache", str(cache),
               "--mask", str(write_mask(tmp_path / "m.png")), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "clips extracted: 1" in res.stdout and "unreadable: 1" in res.stdout
    assert "clip_9_0900.mp4" in res.stdout
    assert (cache / "20210213" / "clip_25_1123.npz").is_file()

    res = _cli("info", "--cache", str(cache), "--list")
    assert res.returncode == 0, res.stderr
    assert "clips: 1, frames: 12" in res.stdout and "20210213/clip_25_1123" in res.stdout

    res = _cli("extract", "--root", str(tmp_path / "no_such_root"), "--cache", str(cache))
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "no_such_root" in res.stderr

    res = _cli("info", "--cache", str(tmp_path / "no_cache"))
    assert res.returncode == 2 and "no_cache" in res.stderr


# --------------------------------------------------------------------------- image folders


def test_image_folder_grey_and_rgb_in_natural_order(tmp_path):
    rng = np.random.default_rng(2)
    grey = [rng.integers(0, 256, (6, 7), dtype=np.uint8) for _ in range(3)]
    colour = rng.integers(0, 256, (6, 7, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "f_1.png"), grey[0])
    cv2.imwrite(str(tmp_path / "f_2.png"), grey[1])
    cv2.imwrite(str(tmp_path / "f_10.png"), colour)  # after f_2 in natural order
    cv2.imwrite(str(tmp_path / "f_11.png"), grey[2])
    source = ImageFolderSource(tmp_path, n_frames=3)
    assert len(source) == 2 and source.frame_size == (6, 7)
    first, second = source.clip(0, 3), source.clip(1, 3)
    np.testing.assert_array_equal(first.frames[0], grey[0])
    np.testing.assert_array_equal(first.frames[1], grey[1])
    b, g, r = colour.astype(np.float64).transpose(2, 0, 1)  # cv2 writes BGR
    luma = 0.299 * r + 0.587 * g + 0.114 * b  # ITU-R 601
    assert np.abs(first.frames[2] - luma).max() <= 0.51
    np.testing.assert_array_equal(second.frames[2], grey[2])
    assert first.clip_id == f"{tmp_path.name}/f_1" and first.air_temperature_c is None


def test_image_folder_subfolders_are_separate_sequences(tmp_path):
    for seq, n in (("seq_a", 4), ("seq_b", 3), ("seq_c", 2)):
        (tmp_path / seq).mkdir()
        for k in range(n):
            cv2.imwrite(str(tmp_path / seq / f"{k}.png"), np.full((4, 4), 10 * ord(seq[-1]) % 256 + k, np.uint8))
    source = ImageFolderSource(tmp_path, n_frames=3)
    assert len(source) == 2 + 1  # seq_c is too short, no window crosses a folder
    ids = [source.clip(i).clip_id for i in range(len(source))]
    assert ids == ["seq_a/0", "seq_a/1", "seq_b/0"]
    for i in range(len(source)):
        f = source.clip(i).frames[:, 0, 0].astype(int)
        assert np.all(np.diff(f) == 1)  # consecutive frames of one folder


def test_image_folder_sizes(tmp_path):
    cv2.imwrite(str(tmp_path / "a_1.png"), np.zeros((6, 8), np.uint8))
    cv2.imwrite(str(tmp_path / "a_2.png"), np.zeros((6, 8), np.uint8))
    cv2.imwrite(str(tmp_path / "a_3.png"), np.full((12, 16), 200, np.uint8))
    with pytest.raises(ValueError, match=r"a_3\.png is 16x12.*a_1\.png is 8x6"):
        ImageFolderSource(tmp_path, n_frames=1)
    with pytest.warns(ResizedFramesWarning) as record:
        source = ImageFolderSource(tmp_path, n_frames=1, frame_size=(6, 8))
    assert source.frame_size == (6, 8) and source.clip(2).frames.shape == (1, 6, 8)
    assert source.clip(2).frames.min() == 200  # INTER_AREA of a flat image stays flat
    # Once per source, naming the first resized file, its size and the target size.
    assert len(record) == 1
    assert re.search(r"a_3\.png is 16x12 \(W x H\), resized to 8x6; 1 of 3 frames", str(record[0].message))


def test_image_folder_warns_once_for_many_resized_frames(tmp_path):
    for k in range(5):
        cv2.imwrite(str(tmp_path / f"f_{k}.png"), np.full((12, 16), 10 * k, np.uint8))
    with pytest.warns(ResizedFramesWarning) as record:
        source = ImageFolderSource(tmp_path, n_frames=3, frame_size=(6, 8))
    assert len(record) == 1 and "f_0.png is 16x12" in str(record[0].message) and "5 of 5" in str(record[0].message)
    assert [int(source.clip(i).frames[0, 0, 0]) for i in range(len(source))] == [0, 10, 20]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # frames of the target size: no warning
        ImageFolderSource(tmp_path, n_frames=3, frame_size=(12, 16))


def test_image_folder_errors(tmp_path):
    with pytest.raises(ValueError, match=r"holds no image files \(\.png, \.jpg"):
        ImageFolderSource(tmp_path)
    with pytest.raises(FileNotFoundError, match="missing_dir"):
        ImageFolderSource(tmp_path / "missing_dir")
    cv2.imwrite(str(tmp_path / "one.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(ValueError, match=r"has 3 frames \(longest has 1\)"):
        ImageFolderSource(tmp_path, n_frames=3)
    deep = tmp_path / "deep"
    deep.mkdir()
    cv2.imwrite(str(deep / "d.png"), np.full((4, 4), 1000, np.uint16))
    with pytest.raises(ValueError, match=r"d\.png: 16-bit image \(uint16 pixels\); expected 8-bit"):
        ImageFolderSource(tmp_path, n_frames=1)
    (deep / "d.png").write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"d\.png"):
        ImageFolderSource(tmp_path, n_frames=1)


def test_real_ltd_frames_through_image_folder():
    if not LTD_FRAMES.is_dir() or not list(LTD_FRAMES.glob("*.jpg")):
        pytest.skip(f"real LTD frames not found at {LTD_FRAMES}")
    singles = ImageFolderSource(LTD_FRAMES, n_frames=1)
    n = len(list(LTD_FRAMES.glob("*.jpg")))
    assert len(singles) == n and singles.frame_size == (288, 384)
    ids = [singles.clip(i).clip_id.split("/")[-1] for i in range(n)]
    assert ids == sorted(p.stem for p in LTD_FRAMES.glob("*.jpg"))
    frames = singles.clip(0).frames
    assert frames.dtype == np.uint8 and 20 < frames.mean() < 235 and frames.std() > 5
    triples = ImageFolderSource(LTD_FRAMES, n_frames=3)
    assert len(triples) == n - 2
    np.testing.assert_array_equal(triples.clip(1).frames[0], singles.clip(1).frames[0])


# --------------------------------------------------------------------------- up-front check


def _cfg(source: str, path: Path | str, n_frames: int = 3):
    return load_config(None, [f"background.source={source}", f"background.path={path}", f"clip.n_frames={n_frames}"])


def _one_line_error(fn, *args) -> str:
    with pytest.raises(ConfigError) as info:
        fn(*args)
    text = str(info.value)
    assert len(text.splitlines()) == 1, text
    return text


@pytest.mark.parametrize("source", ["folder", "ltd"])
def test_dataset_constructor_rejects_a_missing_background_path(source, tmp_path):
    from thermalsynth_torch.dataset import ThermalSynthDataset

    missing = tmp_path / "no_such_dir"
    # load_config has no business with the disk; the Dataset, in the parent, does.
    cfg = _cfg(source, missing)
    text = _one_line_error(ThermalSynthDataset, cfg)
    assert text.startswith("background.path: ") and str(missing) in text and "no such folder" in text
    if source == "folder":  # a file where the folder should be is named as such
        afile = tmp_path / "frame.png"
        afile.write_bytes(b"")
        text = _one_line_error(ThermalSynthDataset, _cfg(source, afile))
        assert text.startswith("background.path: ") and "a file, not a folder" in text


def test_dataset_constructor_rejects_a_folder_without_images(tmp_path):
    from thermalsynth_torch.dataset import ThermalSynthDataset

    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / ".hidden.png").write_bytes(b"x")
    text = _one_line_error(ThermalSynthDataset, _cfg("folder", tmp_path))
    assert text.startswith("background.path: ") and str(tmp_path) in text
    assert "holds no image files (.png, .jpg" in text


def test_dataset_constructor_rejects_an_empty_ltd_cache(tmp_path):
    from thermalsynth_torch.dataset import ThermalSynthDataset

    text = _one_line_error(ThermalSynthDataset, _cfg("ltd", tmp_path))
    assert text.startswith("background.path: ") and str(tmp_path) in text and "no clips cache" in text


def test_check_source_sequence_length_and_first_image(tmp_path):
    for k in range(2):
        cv2.imwrite(str(tmp_path / f"f_{k}.png"), np.zeros((4, 4), np.uint8))
    text = _one_line_error(check_source, _cfg("folder", tmp_path, n_frames=3))
    assert "no image sequence has 3 frames (longest has 2)" in text
    check_source(_cfg("folder", tmp_path, n_frames=2))
    # Cheap: only the first image is decoded; a bad later frame fails when the
    # source is built (in the worker), a bad first one fails up front.
    (tmp_path / "f_1.png").write_bytes(b"junk")
    check_source(_cfg("folder", tmp_path, n_frames=2))
    with pytest.raises(ValueError, match=r"f_1\.png"):
        ImageFolderSource(tmp_path, n_frames=2)
    (tmp_path / "f_0.png").write_bytes(b"junk")
    text = _one_line_error(check_source, _cfg("folder", tmp_path, n_frames=2))
    assert text.startswith("background.path: ") and "f_0.png: not a readable image" in text


def test_check_source_ltd_cache_windows(tmp_path):
    clip = tmp_path / "ltd" / "20210214" / "clip_1_0100"
    clip.mkdir(parents=True)
    for j in range(5):
        cv2.imwrite(str(clip / f"image_{j}.png"), scene(5 * j))
    extract_backgrounds(tmp_path / "ltd", tmp_path / "cache", progress=False)
    check_source(_cfg("ltd", tmp_path / "cache", n_frames=5))
    text = _one_line_error(check_source, _cfg("ltd", tmp_path / "cache", n_frames=6))
    assert "background.path: " in text and "no clip has 6 frames (longest has 5)" in text


def test_procedural_source_needs_no_check():
    check_source(load_config(None))  # nothing on disk to look at
