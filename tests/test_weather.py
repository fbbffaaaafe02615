"""Mist and rain (thermalsynth_torch.weather): Koschmieder's law by hand, the scene's distances
against cv2.projectPoints, the rain's speckle (water only, its correlation over frames, its size),
the draws and the config, and what switching the weather on changes in a sample (the pixels only)."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from thermalsynth_torch import ConfigError, load_config
from thermalsynth_torch.dataset import ThermalSynthDataset
from thermalsynth_torch.realeval import condition_config
from thermalsynth_torch.scene import HarbourScene
from thermalsynth_torch.weather import (
    FAR,
    KOSCHMIEDER,
    QUAY,
    RING_LIFE_S,
    WATER,
    WeatherParams,
    apply_mist,
    apply_weather,
    mist_transmittance,
    rain_speckle,
    scene_distance_m,
)

from conftest import REPO


@pytest.fixture(scope="module")
def scene():
    return HarbourScene.from_config(load_config())


@pytest.fixture(scope="module")
def geom(scene):
    return scene_distance_m(scene.camera, scene.frame_size, scene.drop_m, scene.wall_batter_m, scene.occlusion_mask)


def test_transmittance_is_koschmieder_by_hand():
    beta = KOSCHMIEDER / 1000.0 * 0.5  # 1 km visibility, half the visible band's extinction
    got = mist_transmittance(np.array([0.0, 100.0, 1000.0]), beta)
    np.testing.assert_allclose(got, [1.0, math.exp(-0.1956), math.exp(-1.956)], rtol=1e-6)
    assert WeatherParams(visibility_m=1000.0, lwir_ratio=0.5).extinction_per_m == pytest.approx(beta)
    with pytest.raises(ValueError, match="extinction_per_m"):
        mist_transmittance(np.ones(3), float("nan"))


def test_mist_mixes_each_pixel_with_the_air_at_the_median():
    # 5 x 5 frame: levels 0..240 step 10; median 120. tau 0.5 everywhere: f -> 120 + (f - 120) / 2.
    f = (np.arange(25, dtype=np.float32) * 10).reshape(1, 5, 5)
    out = apply_mist(f, np.full((5, 5), 0.5, np.float32), restretch=0.0)
    # the median is read on every third pixel of every third row: levels 0, 30, 150, 180 -> 90
    np.testing.assert_allclose(out, 90.0 + (f - 90.0) * 0.5, atol=1e-4)
    far = np.ones((5, 5), np.float32)
    far[0, 0] = 0.0  # a pixel that keeps nothing of itself shows the air
    assert apply_mist(f, far, 0.0)[0, 0, 0] == pytest.approx(90.0)


def test_restretch_gives_back_the_span(scene):
    rng = np.random.default_rng(0)
    f = np.clip(rng.normal(100, 20, (2, 90, 120)), 0, 255).astype(np.float32)
    tau = np.full((90, 120), 0.4, np.float32)

    def span(x):
        lo, hi = np.percentile(x[::3, ::3], (1, 99))
        return hi - lo

    none, full = apply_mist(f, tau, 0.0), apply_mist(f, tau, 1.0)
    assert span(none[0]) == pytest.approx(0.4 * span(f[0]), rel=1e-3)
    assert span(full[0]) == pytest.approx(span(f[0]), rel=1e-3)
    half = apply_mist(f, tau, 0.5)
    assert span(half[0]) == pytest.approx(math.sqrt(0.4) * span(f[0]), rel=1e-3)
    with pytest.raises(ValueError, match="restretch"):
        apply_mist(f, tau, 1.5)


def _project(scene, pts):
    cam = scene.camera
    uv, _ = cv2.projectPoints(np.asarray(pts, np.float64), np.asarray(cam.rvec, np.float64),
                              np.asarray(cam.tvec, np.float64), cam.K, None)
    return uv[:, 0]


@pytest.mark.parametrize("point,surface", [((-1.5, 20.0, -2.5), WATER), ((-2.0, 30.0, -2.5), WATER),
                                           ((-3.0, 70.0, -2.5), WATER), ((3.0, 25.0, 0.0), QUAY),
                                           ((8.0, 40.0, 0.0), QUAY), ((2.0, 60.0, 0.0), QUAY)])
def test_distances_match_the_pinhole_projection(scene, geom, point, surface):
    # The distance of a world point on the water or the quay top lies within the map's values around the
    # pixel cv2.projectPoints puts it in (a pixel spans a range of distances at these grazing angles).
    assert scene.drop_m == 2.5
    u, v = _project(scene, [point])[0]
    c, r = int(round(u)), int(round(v))
    assert 1 <= c < scene.frame_size[1] - 1 and 1 <= r < scene.frame_size[0] - 1 and not scene.occlusion_mask[r, c]
    near = geom.distance_m[r - 1:r + 2, c - 1:c + 2]
    true = float(np.linalg.norm(np.asarray(point) - scene.camera.center))
    assert near.min() - 1e-3 <= true <= near.max() + 1e-3
    assert geom.surface[r, c] == surface
    if surface == WATER:
        # its cosine to the vertical, from the world point: the camera's height over it over the distance
        cos_true = (scene.camera.center[2] - point[2]) / true
        cos_near = geom.cos_incidence[r - 1:r + 2, c - 1:c + 2]
        assert cos_near.min() - 1e-4 <= cos_true <= cos_near.max() + 1e-4


def test_the_wall_between_the_edge_and_the_water(scene, geom):
    # A point on the sloped wall (X = batter / drop * Z), halfway down: the map sees the wall there (quay
    # label, its distance), not the water behind it.
    k = scene.wall_batter_m / scene.drop_m
    point = np.array([k * -1.25, 22.0, -1.25])
    u, v = _project(scene, [point])[0]
    c, r = int(round(u)), int(round(v))
    near = geom.distance_m[r - 1:r + 2, c - 1:c + 2]
    true = float(np.linalg.norm(point - scene.camera.center))
    assert near.min() - 1e-3 <= true <= near.max() + 1e-3
    assert geom.surface[r, c] == QUAY


def test_the_sky_and_the_far_shore_end_at_500_m_and_occluders_are_near(scene, geom):
    assert geom.surface[0].tolist().count(FAR) > 0  # the top row looks over the harbour
    assert geom.distance_m.max() == pytest.approx(500.0)
    assert np.all(geom.distance_m[scene.occlusion_mask] == 5.0)
    assert not np.any(geom.rain_amplitude[geom.surface != WATER])
    assert np.all(geom.rain_amplitude[geom.surface == WATER] > 0)


def test_rain_speckle_is_on_the_water_only_and_carries_over_by_the_ring_life(geom):
    amp, ring = geom.rain_amplitude, geom.ring_px
    s = rain_speckle(np.random.default_rng(0), 3, 0.04, amp, ring, 4.0, 2.0)
    assert s.shape == (3,) + amp.shape and s.dtype == np.float32
    assert not np.any(s[:, amp == 0])
    # correlation of consecutive frames: exp(-dt / ring life) (the blur is the same linear map for both)
    flat = np.ones((200, 200), np.float32)
    for dt in (0.04, 1.0):
        x = rain_speckle(np.random.default_rng(1), 2, dt, flat, np.full_like(flat, 0.5), 1.0, 1.0)
        r = float(np.corrcoef(x[0].ravel(), x[1].ravel())[0, 1])
        assert r == pytest.approx(math.exp(-dt / RING_LIFE_S), abs=0.03)
    # the standard deviation: levels * sqrt(rate) * amplitude, for rings under a pixel, over three and between
    for ring_px in (0.5, 2.0, 4.0):
        x = rain_speckle(np.random.default_rng(2), 1, 0.04, flat * 0.5, np.full_like(flat, ring_px), 9.0, 2.0)
        assert float(x[0, 20:-20, 20:-20].std()) == pytest.approx(2.0 * 3.0 * 0.5, rel=0.04)
    with pytest.raises(ValueError, match="dt_s"):
        rain_speckle(np.random.default_rng(0), 2, 0.0, flat, flat, 1.0, 1.0)


def test_people_pixels_are_as_far_as_the_person(geom):
    f = np.full((1,) + geom.distance_m.shape, 100.0, np.float32)
    far = np.argwhere(geom.surface == FAR)[0]
    f[0, far[0], far[1]] = 200.0
    mask = np.zeros_like(f)
    p = WeatherParams(visibility_m=500.0, lwir_ratio=1.0)
    beta = p.extinction_per_m
    plain = apply_weather(f, p, geom, 0.04)
    mask[0, far[0], far[1]] = 1.0
    person = apply_weather(f, p, geom, 0.04, mask, np.array([20.0]))
    assert plain[0, far[0], far[1]] == pytest.approx(100.0 + 100.0 * math.exp(-beta * 500.0), abs=1e-3)
    assert person[0, far[0], far[1]] == pytest.approx(100.0 + 100.0 * math.exp(-beta * 20.0), abs=1e-3)


def test_each_person_is_as_far_as_itself_and_the_gain_reads_the_background(geom):
    # two people's pixels, 10 m and 40 m away, over the far sky (500 m)
    far = np.argwhere(geom.surface == FAR)[:2]
    f = np.full((1,) + geom.distance_m.shape, 100.0, np.float32)
    mask = np.zeros_like(f)
    dist = np.full_like(f, np.nan)
    for (r, c), d in zip(far, (10.0, 40.0), strict=True):
        f[0, r, c], mask[0, r, c], dist[0, r, c] = 200.0, 1.0, d
    p = WeatherParams(visibility_m=800.0, lwir_ratio=1.0)
    out = apply_weather(f, p, geom, 0.04, mask, dist)
    for (r, c), d in zip(far, (10.0, 40.0), strict=True):
        assert out[0, r, c] == pytest.approx(100.0 + 100.0 * math.exp(-p.extinction_per_m * d), abs=1e-3)
    # with the gain restretching, read on the background: the people do not move the rest of the frame
    rng = np.random.default_rng(0)
    bg = rng.uniform(60, 140, f.shape).astype(np.float32)
    with_people = bg.copy()
    with_people[0, 100:140, 200:230] = 250.0
    q = WeatherParams(visibility_m=600.0, lwir_ratio=1.0, restretch=1.0)
    a = apply_weather(bg, q, geom, 0.04, reference=bg)
    b = apply_weather(with_people, q, geom, 0.04, reference=bg)
    rest = np.ones(f.shape, bool)
    rest[0, 100:140, 200:230] = False
    assert np.array_equal(a[rest], b[rest])
    assert not np.array_equal(apply_weather(with_people, q, geom, 0.04)[rest], a[rest])


def test_draws_honour_the_probabilities_and_ranges():
    cfg = load_config(None, ["weather.mist_probability=0.3", "weather.rain_probability=0.6",
                             "weather.mist_visibility_m=[500, 2000]", "weather.rain_rate_mm_h=[1, 4]"]).weather
    rng = np.random.default_rng(0)
    draws = [WeatherParams.sample(rng, cfg) for _ in range(3000)]
    mist = [d.visibility_m for d in draws if d.visibility_m is not None]
    rain = [d.rain_mm_h for d in draws if d.rain_mm_h is not None]
    assert len(mist) / 3000 == pytest.approx(0.3, abs=0.03) and len(rain) / 3000 == pytest.approx(0.6, abs=0.03)
    assert 500 <= min(mist) and max(mist) <= 2000 and 1 <= min(rain) and max(rain) <= 4
    # log-uniform: the median is the geometric mean
    assert float(np.median(mist)) == pytest.approx(1000.0, rel=0.1)
    assert WeatherParams.sample(np.random.default_rng(5), cfg) == WeatherParams.sample(np.random.default_rng(5), cfg)


@pytest.mark.parametrize("override,match", [
    ("weather.mist_probability=1.5", "weather.mist_probability"),
    ("weather.mist_visibility_m=[10, 100]", r"weather.mist_visibility_m\[0\]"),
    ("weather.rain_rate_mm_h=[5, 1]", "weather.rain_rate_mm_h"),
    ("weather.mist_restretch=[0, 2]", r"weather.mist_restretch\[1\]"),
])
def test_bad_weather_config_names_the_field(override, match):
    with pytest.raises(ConfigError, match=match):
        load_config(None, [override])


def test_weather_changes_the_pixels_only(tmp_path):
    base = ["motion.fall_ratio=0.6", "dataset.epoch_size=6"]
    off = ThermalSynthDataset(load_config(REPO / "configs" / "quick.yaml", base), split="train", num_samples=6,
                              return_meta=True)
    on = ThermalSynthDataset(load_config(REPO / "configs" / "quick.yaml", base + [
        "weather.mist_probability=1", "weather.rain_probability=1"]), split="train", num_samples=6, return_meta=True)
    changed = 0
    for i in range(6):
        xa, ya, ma = off.sample(i)
        xb, yb, mb = on.sample(i)
        assert ya == yb
        for key in ("tries", "visible_px", "visible_contrast", "kind", "phase", "background_id"):
            assert ma[key] == mb[key], key
        assert np.array_equal(ma["sensor"]["shift_px"], mb["sensor"]["shift_px"])
        assert ma["distractors"] == mb["distractors"]
        assert all(math.isnan(v) for v in ma["weather"].values())
        assert mb["weather"]["mist_visibility_m"] > 0 and mb["weather"]["rain_mm_h"] > 0
        changed += not np.array_equal(xa.numpy(), xb.numpy())
        again = on.sample(i)[0]
        assert np.array_equal(again.numpy(), xb.numpy())
    assert changed == 6


def test_real_background_conditions_add_no_weather(tmp_path):
    folder = tmp_path / "stills"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.full((288, 384), 90, np.uint8))
    cfg = load_config(REPO / "configs" / "quick.yaml", ["weather.mist_probability=1", "weather.rain_probability=1"])
    for condition in ("still", "shaken"):
        w = condition_config(cfg, folder, condition).weather
        assert w.mist_probability == 0.0 and w.rain_probability == 0.0
