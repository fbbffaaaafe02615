"""camera_motion: recover known shifts, gain/offset changes and noise from
synthetic consecutive frames, through the module, a video, a frame folder
and the CLI.

The reference frames are shifted in the Fourier domain (an exact band-limited
sub-pixel shift of a periodic texture, cropped away from its wrap-around), so
the truth does not depend on the resampling kernel the module uses. The water
region gets a fresh texture in every frame (waves moving by themselves): the
static mask must keep it out.
"""
from __future__ import annotations

import contextlib
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from thermalsynth_torch.backgrounds import camera_motion as cm
from thermalsynth_torch.backgrounds.__main__ import main
from thermalsynth_torch.backgrounds.procedural.geometry import harbour_masks

H, W = 288, 384
PH, PW = 320, 416  # periodic canvas, cropped to (H, W)
POSITIONS = [(0.0, 0.0), (0.3, -0.45), (1.1, -0.2), (1.1, -0.2), (0.35, 0.6), (-0.27, 1.33)]
GAINS = [1.0, 1.01, 0.985, 1.0, 1.02, 0.995]
OFFSETS = [0.0, 2.0, -1.5, 0.7, 3.0, -0.8]
SIGMA = 2.0


def _spectrum(rng: np.random.Generator, wavelength: float = 6.0) -> np.ndarray:
    fy = np.fft.fftfreq(PH)[:, None]
    fx = np.fft.fftfreq(PW)[None, :]
    f = np.hypot(fx, fy)
    return np.fft.fft2(rng.standard_normal((PH, PW))) * np.exp(-(f * wavelength) ** 2) / (f + 0.01)


def _render(spec: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """The texture with its content displaced by (sx, sy) pixels."""
    fy = np.fft.fftfreq(PH)[:, None]
    fx = np.fft.fftfreq(PW)[None, :]
    return np.real(np.fft.ifft2(spec * np.exp(-2j * np.pi * (fx * sx + fy * sy))))[:H, :W]


def make_frames() -> np.ndarray:
    """uint8 (6, H, W): the POSITIONS, GAINS, OFFSETS and SIGMA above."""
    rng = np.random.default_rng(13)
    spec = _spectrum(rng)
    scale = 22.0 / _render(spec, 0, 0).std()
    water = harbour_masks(frame_size=(H, W))["water"]
    out = []
    for (sx, sy), g, o in zip(POSITIONS, GAINS, OFFSETS, strict=True):
        scene = 120.0 + scale * _render(spec, sx, sy)
        waves = _render(_spectrum(rng), 0.0, 0.0)
        waves = 120.0 + 22.0 * waves / waves.std()
        f = g * np.where(water, waves, scene) + o + rng.standard_normal((H, W)) * SIGMA
        assert 0 < f.min() and f.max() < 255  # no clipping, or the gain would not be linear
        out.append(np.rint(f).astype(np.uint8))
    return np.stack(out)


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return make_frames()


def _truth(i: int) -> tuple[float, float, float, float]:
    dx = POSITIONS[i + 1][0] - POSITIONS[i][0]
    dy = POSITIONS[i + 1][1] - POSITIONS[i][1]
    a = GAINS[i + 1] / GAINS[i]
    return dx, dy, a, OFFSETS[i + 1] - a * OFFSETS[i]


def _check_pairs(pairs: list) -> None:
    assert len(pairs) == len(POSITIONS) - 1
    for i, p in enumerate(pairs):
        dx, dy, a, b = _truth(i)
        assert p.converged
        assert abs(p.dx - dx) < 0.05 and abs(p.dy - dy) < 0.05, (i, p, dx, dy)
        assert abs(p.gain / a - 1.0) < 0.005, (i, p.gain, a)
        assert abs(p.offset - b) < 0.5, (i, p.offset, b)
        # 8-bit rounding adds 1/12 level^2 to the noise variance.
        assert abs(p.noise_sigma / np.hypot(SIGMA, 12 ** -0.5) - 1.0) < 0.15, (i, p.noise_sigma)


def test_pairs_recover_known_motion(frames: np.ndarray) -> None:
    _check_pairs(cm.measure_frames(frames))


def test_water_is_excluded_by_the_default_mask(frames: np.ndarray) -> None:
    water = harbour_masks(frame_size=(H, W))["water"]
    assert not (cm.static_mask((H, W)) & water).any()
    # On the water alone the shift is meaningless: the default mask is what makes it right.
    p = cm.measure_pair(frames[1], frames[2], water)
    dx, dy, _, _ = _truth(1)
    assert abs(p.dx - dx) + abs(p.dy - dy) > 0.05 or abs(p.noise_sigma - SIGMA) > 1.0


def test_static_mask_from_polygon() -> None:
    poly = ((0.0, 106.0), (55.2, 106.0), (127.5, 287.0), (0.0, 287.0))
    m = cm.static_mask((H, W), water_polygon=poly, margin_px=6)
    assert not m[200, 10] and not m[200, 60] and m[200, 200] and m[50, 10]


def test_shift_image_and_noise_gain() -> None:
    ramp = np.tile(np.arange(40.0), (30, 1))
    assert np.allclose(cm.shift_image(ramp, 0.25, 0.0)[:, 5:-5], ramp[:, 5:-5] + 0.25)  # cubic is exact on lines
    assert cm.resample_noise_gain((2.0, -1.0)) == pytest.approx(1.0)
    # Catmull-Rom at t = 0.5: weights (-1/16, 9/16, 9/16, -1/16), sum of squares 41/64 per axis.
    assert cm.resample_noise_gain((0.5, 0.5)) == pytest.approx((41 / 64) ** 2)


def test_summary_and_suggestion(frames: np.ndarray) -> None:
    s = cm.summarize_clip(cm.measure_frames(frames))
    steps = np.diff(np.asarray(POSITIONS), axis=0)
    assert s["n_valid"] == 5
    assert s["still_share"] == pytest.approx(0.2)  # one pair of (1.1, -0.2) twice
    assert not s["still_clip"]
    assert np.allclose(s["drift_px"], steps.mean(axis=0), atol=0.02)
    assert np.allclose(s["jitter_pair_px"], steps.std(axis=0), atol=0.03)
    assert np.allclose(s["jitter_px"], np.asarray(s["jitter_pair_px"]) / np.sqrt(2))
    a = np.array([_truth(i)[2] for i in range(5)])
    assert s["gain_jitter"] == pytest.approx(np.sqrt(np.mean((a - 1) ** 2) / 2), rel=0.1)
    assert s["pointing_px"] is None
    sug = cm.suggest_sensor([s, s])
    assert sug["still_ratio"] == 0.0 and sug["pointing_px"] is None
    assert sug["drift_px"] == pytest.approx(np.abs(s["drift_px"]).max())
    text = cm.sensor_yaml(sug)
    assert "sensor:" in text and "pointing_px: not measurable" in text


def _write_folder(frames: np.ndarray, folder: Path) -> Path:
    folder.mkdir(parents=True)
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"frame_{i}.png"), f)
    return folder


def test_frame_folder_and_video(frames: np.ndarray, tmp_path: Path) -> None:
    folder = _write_folder(frames, tmp_path / "seq")
    clips = cm.discover_motion_clips(folder)
    got, fps = cm.read_consecutive_frames(clips[0], 100)
    assert fps == 25.0 and np.array_equal(got, frames)
    _check_pairs(cm.measure_frames(got))

    video = tmp_path / "20210210" / "clip_0_1200.mkv"  # an LTD tree
    video.parent.mkdir()
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 25.0, (W, H), True)
    if not writer.isOpened():
        pytest.skip("no FFV1 encoder in this OpenCV build; the frame folder covers the reader")
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    writer.release()
    clips = cm.discover_motion_clips(tmp_path)
    assert [c.clip_id for c in clips] == ["20210210/clip_0_1200"]
    got, fps = cm.read_consecutive_frames(clips[0], 4)
    assert fps == pytest.approx(25.0) and got.shape == (4, H, W)
    assert np.abs(got.astype(int) - frames[:4]).max() <= 1  # FFV1 is lossless up to colour conversion
    got, _ = cm.read_consecutive_frames(clips[0], 100)
    _check_pairs(cm.measure_frames(got))


def test_cli_end_to_end(frames: np.ndarray, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    folder = _write_folder(frames, tmp_path / "seq")
    out = tmp_path / "report.json"
    assert main(["measure-motion", "--root", str(folder), "--frames-per-clip", "6", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "sensor:" in text and "noise_sigma:" in text and "pointing" in text
    report = json.loads(out.read_text())
    (clip,) = report["clips"]
    assert clip["n_frames"] == 6 and len(clip["pairs"]) == 5
    for i, p in enumerate(clip["pairs"]):
        dx, dy, _, _ = _truth(i)
        assert abs(p["dx"] - dx) < 0.05 and abs(p["dy"] - dy) < 0.05
    assert report["suggested_sensor"]["noise_sigma"][0] == pytest.approx(SIGMA, rel=0.15)


@pytest.mark.parametrize("args, needle", [
    (["--root", "{tmp}/missing"], "{tmp}/missing does not exist"),
    (["--root", "{tmp}/empty"], "{tmp}/empty: no videos"),
    (["--root", "{tmp}/note.txt"], "{tmp}/note.txt is not a video"),
    (["--root", "{tmp}/empty", "--frames-per-clip", "1"], "--frames-per-clip must be >= 2, got 1"),
    (["--root", "{tmp}/bad.mp4"], "--root {tmp}/bad.mp4: no clip could be measured"),
])
def test_cli_bad_input_one_line(tmp_path: Path, capsys: pytest.CaptureFixture, args: list, needle: str) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "note.txt").write_text("x")
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    with pytest.warns(UserWarning) if "bad.mp4" in args[1] else _no_warning():
        rc = main(["measure-motion", *[a.replace("{tmp}", str(tmp_path)) for a in args]])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("python -m thermalsynth_torch.backgrounds: error: ")
    assert needle.replace("{tmp}", str(tmp_path)) in err[0], err


def test_cli_module_entry_point(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "thermalsynth_torch.backgrounds", "measure-motion", "--root",
                        str(tmp_path / "missing")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "missing does not exist" in r.stderr


def _no_warning():
    return contextlib.nullcontext()
