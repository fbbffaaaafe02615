"""The camera display model, clothing insulation, wet cooling and mannequins
(thermalsynth_torch.display, people.preset: insulated, shader.display: agc)."""
import datetime as dt
import math

import numpy as np
import pytest
import torch

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.backgrounds.base import BackgroundClip
from thermalsynth_torch.backgrounds.folder import ltd_name_timestamp
from thermalsynth_torch.config import ConfigError
from thermalsynth_torch.display import (
    KELVIN,
    LTD_AIR_RANGE_C,
    MONTHLY_AIR_C,
    Appearance,
    ThermalConditions,
    agc_gain_factor,
    clothing_clo_range,
    clothing_surface_k,
    scene_relative_levels,
    wet_cooling_k,
)
from thermalsynth_torch.postprocess import degrade_and_composite

SIGMA = 5.6704e-8


def _clip(**kw) -> BackgroundClip:
    return BackgroundClip(np.full((1, 4, 4), 100, np.uint8), "t", **kw)


def test_clothing_surface_hand_computed():
    # (306.5 - T) / (2 clo * 0.155) = 9 (T - 273.15)  ->  T = 273.15 + 33.35 / (1 + 9 * 0.31)
    assert clothing_surface_k(273.15, 2.0, 306.5) == pytest.approx(273.15 + 33.35 / 3.79, abs=1e-9)
    assert clothing_surface_k(273.15, 0.0, 306.5) == pytest.approx(306.5)  # no clothing: the skin
    # more insulation -> colder surface, never below the air
    t = clothing_surface_k(263.15, np.array([0.5, 1.0, 2.0, 4.0]))
    assert np.all(np.diff(t) < 0) and np.all(t > 263.15)


def test_clo_range_follows_air():
    cold, warm = (1.5, 3.0), (0.3, 1.0)
    assert clothing_clo_range(-20.0, cold, warm) == cold
    assert clothing_clo_range(30.0, cold, warm) == pytest.approx(warm)
    mid = clothing_clo_range(7.5, cold, warm)
    assert mid == pytest.approx((0.9, 2.0))


def test_wet_cooling_hand_computed():
    dry, water, tau, r = 300.0, 280.0, 2.0, 0.3
    assert wet_cooling_k(dry, water, -1.0, tau, r) == dry
    assert wet_cooling_k(dry, water, 0.0, tau, r) == pytest.approx(dry)
    assert wet_cooling_k(dry, water, tau, tau, r) == pytest.approx(water + 20.0 * (r + (1 - r) / math.e))
    assert wet_cooling_k(dry, water, 1e6, tau, r) == pytest.approx(water + 20.0 * r)


def test_scene_relative_levels_hand_computed():
    air = 268.15  # -5 C
    t = torch.tensor([air, air + 10.0, air + 30.0], dtype=torch.float64)
    eps = torch.tensor([1.0, 1.0, 0.9], dtype=torch.float64)
    got = scene_relative_levels(eps, t, air, gain=1.2, level=4.0, base_level=90.0)
    want = [90.0 + 4.0 + 1.2 * (e * SIGMA * tt**4 + (1 - e) * SIGMA * air**4 - SIGMA * air**4)
            for e, tt in zip(eps.tolist(), t.tolist(), strict=True)]
    np.testing.assert_allclose(got.numpy(), np.clip(want, 0, 255), rtol=1e-10)
    assert got[0] == pytest.approx(94.0)  # at air temperature: the scene's level plus L


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.float16, torch.bfloat16])
def test_scene_relative_levels_monotone_and_finite(dtype):
    # -40 .. +50 C surfaces in scenes from -40 to +50 C, gains from tiny to huge
    temps = torch.linspace(233.15, 323.15, 500, dtype=torch.float64)
    for air in (233.15, 273.15, 323.15):
        for gain in (0.01, 1.0, 100.0):
            out = scene_relative_levels(torch.full_like(temps, 0.95).to(dtype), temps.to(dtype), air, gain, 0.0,
                                        128.0)
            assert out.dtype == dtype and torch.isfinite(out).all()
            assert (out >= 0).all() and (out <= 255).all()
            assert (out.double().diff() >= 0).all(), (air, gain)
    # extremes: 0 K, 10,000 K, emissivity 0 and 1
    t = torch.tensor([0.0, 1.0, 1e4, 300.0], dtype=dtype)
    for e in (0.0, 1.0):
        out = scene_relative_levels(torch.full_like(t, e), t, 300.0, 5.0, 0.0, 128.0)
        assert torch.isfinite(out).all()


def test_agc_gain_factor():
    cold_night = ThermalConditions(-5.0, 3.0, 23.0)
    assert agc_gain_factor(cold_night) == 1.0
    assert agc_gain_factor(ThermalConditions(25.0, 18.0, 2.0)) == pytest.approx(1 / (1 + 0.03 * 20))
    assert agc_gain_factor(ThermalConditions(-5.0, 3.0, 12.0)) == pytest.approx(1 / 1.3)
    assert agc_gain_factor(ThermalConditions(-5.0, 3.0, None)) == 1.0


def test_conditions_known_date_and_prior():
    c = ThermalConditions.of_clip(_clip(air_temperature_c=-7.5, water_temperature_c=3.0), np.random.default_rng(0))
    assert (c.air_c, c.water_c) == (-7.5, 3.0) and c.known == ("air", "water")
    feb = [ThermalConditions.of_clip(_clip(timestamp=dt.datetime(2021, 2, 13, 11, 23)), np.random.default_rng(i))
           for i in range(400)]
    assert np.median([c.air_c for c in feb]) == pytest.approx(MONTHLY_AIR_C[1], abs=0.8)
    assert all(c.hour == pytest.approx(11 + 23 / 60) for c in feb[:3])
    unknown = [ThermalConditions.of_clip(_clip(), np.random.default_rng(i)) for i in range(200)]
    airs = np.array([c.air_c for c in unknown])
    assert airs.min() >= LTD_AIR_RANGE_C[0] and airs.max() <= LTD_AIR_RANGE_C[1] and airs.std() > 8
    # always two draws, whatever is known: the generator ends in the same state
    r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
    ThermalConditions.of_clip(_clip(air_temperature_c=1.0), r1)
    ThermalConditions.of_clip(_clip(), r2)
    assert r1.uniform() == r2.uniform()


def test_ltd_name_timestamp():
    assert ltd_name_timestamp("20210213_clip_25_1123_img_5") == dt.datetime(2021, 2, 13, 11, 23)
    assert ltd_name_timestamp("20210210_clip_0_0000_img_5") == dt.datetime(2021, 2, 10, 0, 0)
    assert ltd_name_timestamp("frame_0001") is None
    assert ltd_name_timestamp("20211313_clip_0_0000") is None  # month 13


def test_appearance_person_and_mannequin():
    people = load_config("default", ["people.preset=insulated"]).people
    cond = ThermalConditions(-5.0, 3.0, 20.0)
    part = np.array([[[-1, 0, 1, 5]]])  # part ids: 0 head (skin), 1 torso
    for i in range(20):
        man = Appearance.sample(np.random.default_rng(i), people, cond, True)
        eps, temp = man.maps(part, [0], cond, None)
        assert np.all(np.abs(temp - cond.air_k) <= 3.0 + 1e-4)  # at air temperature, a few kelvin either way
        assert np.all((eps >= 0.85) & (eps <= 0.95))
        per = Appearance.sample(np.random.default_rng(i), people, cond, False)
        eps, temp = per.maps(part, [0], cond, None)
        assert temp[0, 0, 1] > temp[0, 0, 2] > cond.air_k + 3.0  # face warmer than clothing, both above air
    # wet: cools towards the water after entry, not before
    per = Appearance.sample(np.random.default_rng(0), people, cond, False)
    _, dry = per.maps(part, [0], cond, None)
    _, wet = per.maps(np.repeat(part, 3, 0), [0], cond, np.array([-0.5, 1.0, 30.0]))
    assert wet[0, 0, 1] == pytest.approx(dry[0, 0, 1])
    assert dry[0, 0, 1] > wet[1, 0, 1] > wet[2, 0, 1] > cond.water_k


def test_over_composite_can_darken_screen_cannot():
    bg = torch.full((1, 1, 16, 16), 150.0)
    mask = torch.zeros_like(bg)
    mask[..., 4:12, 4:12] = 1.0
    fg = 60.0 * mask  # premultiplied: a body colder than the water
    kw = dict(blur_kernel=1, blur_sigma=0.0, noise_amount=0.0, jpeg_quality=100, use_roi=False)
    over = degrade_and_composite(fg, mask, bg, composite="over", **kw)
    screen = degrade_and_composite(fg, mask, bg, composite="screen", **kw)
    assert float(over[..., 8, 8]) == pytest.approx(60.0, abs=2.0)
    assert float(screen[..., 8, 8]) >= 150.0
    assert float(over[..., 0, 0]) == 150.0  # off the person: the background
    roi = degrade_and_composite(fg, mask, bg, composite="over", **{**kw, "use_roi": True})
    torch.testing.assert_close(roi, over)
    with pytest.raises(ValueError, match="composite"):
        degrade_and_composite(fg, mask, bg, composite="add")


def test_config_needs_insulated():
    with pytest.raises(ConfigError, match="people.mannequin_ratio"):
        load_config("default", ["people.mannequin_ratio=0.5", "people.preset=part_based"])
    with pytest.raises(ConfigError, match="shader.display"):
        load_config("default", ["shader.display=agc", "people.preset=paper", "people.mannequin_ratio=0"])
    with pytest.raises(ConfigError, match="people.mannequin_ratio.*shader.display: agc"):
        load_config("default", ["shader.display=paper", "people.reflections=false"])
    with pytest.raises(ConfigError, match="people.bystander_ratio"):
        load_config("default", ["motion.no_fall_kinds=[]"])


@pytest.mark.parametrize("ratio", [0.0, 1.0])
def test_mannequins_are_falls(ratio):
    cfg = load_config("default", ["people.preset=insulated", "shader.display=agc", f"people.mannequin_ratio={ratio}",
                                  "motion.fall_ratio=0.5"])
    ds = ThermalSynthDataset(cfg, split="test", num_samples=6, return_meta=True)
    for i in range(6):
        clip, label, meta = ds.sample(i)
        assert torch.isfinite(clip).all()
        assert meta["mannequin"] == (ratio == 1.0 and int(label) == 1)
        assert meta["kind"] != "empty" or int(label) == 0
        assert LTD_AIR_RANGE_C[0] - 1 <= meta["air_c"] <= LTD_AIR_RANGE_C[1] + 1
        if meta["mannequin"]:
            assert int(label) == 1


def test_rigid_mannequin_pose_is_rest():
    from thermalsynth_torch.motion import sample_motion
    from thermalsynth_torch.sample import mannequin_poses

    m = sample_motion("trip_topple", np.random.default_rng(3), n_frames=3)
    rigid = mannequin_poses(m, 0.0)
    assert all(np.allclose(list(q.values()), 0.0) for q in rigid)
    full = mannequin_poses(m, 1.0)
    for a, b in zip(full, m.poses, strict=True):
        np.testing.assert_allclose(np.array(list(a.values())), np.array(list(b.values())), atol=1e-9)
    assert KELVIN == 273.15
