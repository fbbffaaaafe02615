"""The sensor model (thermalsynth_torch.sensor): camera shake inside the warp, tone,
breathing, noise, blur, compression, and its place in the sample pipeline."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.checks import NonFiniteError
from thermalsynth_torch.config import SensorConfig
from thermalsynth_torch.sensor import (
    SensorParams,
    add_noise,
    apply_sensor,
    breathe,
    jpeg_roundtrip,
    shaken_homographies,
    tone,
)
from thermalsynth_torch.warp import water_homography, water_warp, water_warp_opencv

POLY = ((0.0, 106.0), (55.2, 106.0), (127.5, 287.0), (0.0, 287.0))


def _scene_frame(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = cv2.GaussianBlur(rng.uniform(0, 255, (288, 384)).astype(np.float32), (0, 0), 3.0)
    f[150:160, 40:44] = 250.0  # a warm object in the water region
    return f


def test_shake_equals_moving_the_frame() -> None:
    # An integer content shift d is exact for a translation: warping the moved
    # frame with H equals warping the frame with H @ T(d), away from the border.
    frame = _scene_frame()
    d = np.array([[2.0, -3.0], [0.0, 0.0], [-1.0, 1.0]])
    moved = np.stack([cv2.warpAffine(frame, np.float32([[1, 0, dx], [0, 1, dy]]), (384, 288),
                                     flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for dx, dy in d])
    h = water_homography(POLY, 185, 115)
    want = water_warp_opencv(moved, None, homography=h, border="replicate")
    got = water_warp_opencv(np.repeat(frame[None], 3, 0), None, homography=shaken_homographies(h, d),
                            border="replicate")
    np.testing.assert_allclose(got[:, :-4, 4:], want[:, :-4, 4:], atol=1e-3)
    assert np.abs(got[0] - got[1]).max() > 10.0  # it did move


def test_kornia_per_frame_homographies_match_opencv() -> None:
    import torch

    frames = np.stack([_scene_frame(i) for i in range(3)])
    h = shaken_homographies(water_homography(POLY, 185, 115), np.array([[0.3, 0.7], [0.0, 0.0], [-0.6, 0.2]]))
    ref = water_warp_opencv(frames, None, homography=h, border="replicate")
    got = water_warp(torch.from_numpy(frames), None, homography=h, border="replicate").numpy()
    assert np.abs(got - ref)[:, 1:-1, 1:-1].max() < 0.05
    batched = water_warp(torch.from_numpy(np.stack([frames, frames])), None, homography=h, border="replicate")
    np.testing.assert_allclose(batched[1].numpy(), got, atol=1e-5)


def test_replicate_border_has_no_black_seam() -> None:
    frame = np.full((288, 384), 120.0, np.float32)
    h = shaken_homographies(water_homography(POLY, 185, 115), np.array([[1.5, -1.5]]))
    assert water_warp_opencv(frame[None], None, homography=h, border="replicate").min() == pytest.approx(120.0)
    assert water_warp_opencv(frame[None], None, homography=h, border="zeros").min() < 100.0
    with pytest.raises(ValueError, match="border"):
        water_warp_opencv(frame[None], None, homography=h, border="wrap")
    with pytest.raises(ValueError, match=r"\(2, 3, 3\)"):
        water_warp_opencv(np.stack([frame, frame]), None, homography=np.tile(np.eye(3), (3, 1, 1)))


def test_tone_breathe_by_hand() -> None:
    x = np.array([[[0.0, 64.0, 255.0]]], np.float32)
    np.testing.assert_array_equal(tone(x, 0.0, 1.0, 1.0), x)
    # 255 * (64/255)^2 = 16.063; (16.063 - 128) * 1.5 + 128 + 10 = -29.906
    np.testing.assert_allclose(tone(x, 10.0, 1.5, 2.0)[0, 0, 1], (255 * (64 / 255) ** 2 - 128) * 1.5 + 138, rtol=1e-6)
    y = breathe(np.ones((2, 1, 2), np.float32) * 100, np.array([1.1, 0.9]), np.array([-2.0, 3.0]))
    np.testing.assert_allclose(y[:, 0, 0], [108.0, 93.0])
    g = tone(np.linspace(0, 255, 256, dtype=np.float32)[None, None], 0.0, 1.0, 0.7)
    assert np.all(np.diff(g[0, 0]) > 0)  # monotone


def test_noise_statistics_and_fixed_pattern() -> None:
    rng = np.random.default_rng(0)
    x = np.zeros((3, 185, 115), np.float32)
    n = add_noise(x, rng, 4.0, 0.0)
    assert n.std() == pytest.approx(4.0, rel=0.03)
    assert abs(np.corrcoef(n[0].ravel(), n[1].ravel())[0, 1]) < 0.02  # new in every frame
    f = add_noise(x, np.random.default_rng(1), 0.0, 2.0)
    np.testing.assert_array_equal(f[0], f[2])  # fixed pattern: the same in every frame
    assert f[0].std() == pytest.approx(2.0 * np.sqrt(2.0), rel=0.15)  # column + row offsets


def test_jpeg_roundtrip_is_libjpeg() -> None:
    x = np.clip(_scene_frame()[:185, :115], 0, 255).astype(np.uint8)[None]
    ok, buf = cv2.imencode(".jpg", x[0], [cv2.IMWRITE_JPEG_QUALITY, 30])
    np.testing.assert_array_equal(jpeg_roundtrip(x, 30)[0], cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE))


def test_params_draws() -> None:
    sc = SensorConfig(enabled=True)
    a = SensorParams.sample(np.random.default_rng(5), sc, 3)
    b = SensorParams.sample(np.random.default_rng(5), sc, 3)
    for k, v in a.as_dict().items():
        np.testing.assert_array_equal(v, b.as_dict()[k])
    still = SensorParams.sample(np.random.default_rng(5), SensorConfig(still_ratio=1.0), 3)
    np.testing.assert_array_equal(still.shift_px, 0.0)
    draws = [SensorParams.sample(np.random.default_rng(i), sc, 3) for i in range(300)]
    assert all(sc.brightness[0] <= p.brightness <= sc.brightness[1] for p in draws)
    assert all(sc.gamma[0] <= p.gamma <= sc.gamma[1] for p in draws)
    assert all(p.jpeg_quality == 0 or sc.jpeg_quality[0] <= p.jpeg_quality <= sc.jpeg_quality[1] for p in draws)
    moving = [p for p in draws if np.abs(p.shift_px).max() > 0]
    assert 0.6 < len(moving) / len(draws) < 0.9  # still_ratio 0.25
    # frame-to-frame motion: drift + jitter, bounded by a few pixels
    steps = np.concatenate([np.abs(np.diff(p.shift_px, axis=0)).ravel() for p in moving])
    assert np.median(steps) < 1.0 and steps.max() < 4.0


def test_apply_sensor_identity_and_range() -> None:
    x = np.clip(_scene_frame()[:185, :115], 0, 255).round()[None].repeat(3, 0)
    np.testing.assert_array_equal(apply_sensor(x, SensorParams.identity(3)), x)
    p = SensorParams.sample(np.random.default_rng(0), SensorConfig(enabled=True, noise_sigma=(30.0, 30.0)), 3)
    y = apply_sensor(x, p)
    assert y.dtype == np.float32 and y.min() >= 0 and y.max() <= 255 and np.all(y == np.round(y))
    with pytest.raises(NonFiniteError):
        apply_sensor(np.full((3, 4, 4), np.nan, np.float32), p)


@pytest.fixture(scope="module")
def pair():
    off = load_config("default", ["background.n_clips=4", "sensor.enabled=false"])
    on = load_config("default", ["background.n_clips=4", "sensor.enabled=true"])
    return (ThermalSynthDataset(off, split="val", num_samples=24, return_meta=True),
            ThermalSynthDataset(on, split="val", num_samples=24, return_meta=True))


def test_sensor_draws_last_in_the_sample(pair) -> None:
    off, on = pair
    for i in range(8):
        a, b = off.sample(i), on.sample(i)
        assert int(a[1]) == int(b[1]) and a[2]["kind"] == b[2]["kind"]
        np.testing.assert_array_equal(a[2]["mask"], b[2]["mask"])  # same scene, same person
        assert np.abs(a[0].numpy() - b[0].numpy()).mean() > 0.5 / 255  # but not the same pixels
        np.testing.assert_array_equal(a[2]["sensor"]["shift_px"], 0.0)


def test_shake_moves_background_and_person_together(pair) -> None:
    # The sample with shake only equals the shaken warp of the unshaken composite:
    # background and person ride on one homography per frame.
    from thermalsynth_torch.sample import render_sample, warp_clip

    shake_only = ["sensor.enabled=true", "sensor.still_ratio=0", "sensor.gain_jitter=0", "sensor.offset_jitter=0",
                  "sensor.brightness=[0,0]", "sensor.contrast=[1,1]", "sensor.gamma=[1,1]", "sensor.noise_sigma=[0,0]",
                  "sensor.fpn_sigma=[0,0]", "sensor.blur_sigma=[0,0]", "sensor.jpeg_ratio=0",
                  "background.n_clips=4", "motion.fall_ratio=1"]
    cfg = load_config("default", shake_only)
    ds = ThermalSynthDataset(cfg, split="val", num_samples=4)
    st = ds._worker()
    clip, label, meta, comp = render_sample(cfg, st, np.random.default_rng([0, 1, 2]), seed=2, keep_full=True)
    assert label == 1 and np.abs(meta.sensor.shift_px).max() > 0
    h = shaken_homographies(st.homography, meta.sensor.shift_px)
    want = np.clip(np.rint(water_warp_opencv(comp, None, homography=h, border="replicate")), 0, 255) / 255.0
    np.testing.assert_allclose(clip, want, atol=1e-6)
    mask_warp = water_warp_opencv(meta.mask, None, homography=h, border="replicate")
    assert (mask_warp > 0.5).any()  # the person is in the shaken crop too
    assert not np.array_equal(clip, warp_clip(comp, st, cfg))


def test_no_two_empty_clips_alike() -> None:
    # default.yaml keeps the splits' backgrounds apart: of 3 the training split has one
    cfg = load_config("default", ["background.n_clips=3", "sensor.enabled=true", "motion.fall_ratio=0",
                                  "motion.empty_ratio=1"])
    ds = ThermalSynthDataset(cfg, split="train", num_samples=12, return_meta=True)
    samples = [ds.sample(i) for i in range(12)]
    assert len({meta["background_id"] for _, _, meta in samples}) == 1
    assert len({clip.numpy().tobytes() for clip, _, _ in samples}) == 12  # one background, twelve different clips
