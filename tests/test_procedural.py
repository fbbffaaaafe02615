"""Procedural harbour backgrounds: determinism, shape, motion, and statistics
against the four real LTD frames (levels are 8-bit)."""
from __future__ import annotations

import dataclasses
import datetime as dt
from pathlib import Path

import cv2
import numpy as np
import pytest

from thermalsynth_torch.backgrounds.base import BackgroundClip
from thermalsynth_torch.backgrounds.procedural import (
    HarbourGeometry,
    ProceduralHarbourSource,
    ProceduralParams,
    harbour_masks,
    procedural_harbour,
)
from thermalsynth_torch.camera import LTD_GROUND_POINTS, LTD_IMAGE_POINTS

REAL_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "ltd"
N_STATS = 48  # clips drawn for the statistics tests (~1 s); generation speed: benchmarks/procedural_vs_ltd.py


@pytest.fixture(scope="module")
def real_frames() -> np.ndarray:
    paths = sorted(REAL_DIR.glob("*.jpg"))
    if not paths:
        pytest.skip(f"real LTD frames not found in {REAL_DIR}")
    return np.stack([cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths])


@pytest.fixture(scope="module")
def source() -> ProceduralHarbourSource:
    return ProceduralHarbourSource(n_clips=N_STATS, seed=0)


@pytest.fixture(scope="module")
def clips(source: ProceduralHarbourSource) -> list[BackgroundClip]:
    return [source.clip(i) for i in range(len(source))]


@pytest.fixture(scope="module")
def masks() -> dict[str, np.ndarray]:
    return harbour_masks()


def _contrast(frame: np.ndarray, m: dict[str, np.ndarray]) -> float:
    """mean(quay) - mean(water), levels."""
    f = frame.astype(np.float64)
    return float(f[m["quay"]].mean() - f[m["water"]].mean())


def _emd(a: np.ndarray, b: np.ndarray) -> float:
    """Earth mover's distance between the grey-level histograms of two frame stacks, levels."""
    ha = np.bincount(a.ravel(), minlength=256) / a.size
    hb = np.bincount(b.ravel(), minlength=256) / b.size
    return float(np.abs(np.cumsum(ha) - np.cumsum(hb)).sum())


# --------------------------------------------------------------------------- API and determinism


def test_same_seed_and_index_give_identical_bytes() -> None:
    a = ProceduralHarbourSource(n_clips=8, seed=3).clip(5, 3)
    b = ProceduralHarbourSource(n_clips=8, seed=3).clip(5, 3)
    assert a.frames.tobytes() == b.frames.tobytes()
    assert (a.clip_id, a.air_temperature_c, a.timestamp) == (b.clip_id, b.air_temperature_c, b.timestamp)


def test_different_index_or_seed_gives_different_clips() -> None:
    src = ProceduralHarbourSource(n_clips=8, seed=3)
    other_seed = ProceduralHarbourSource(n_clips=8, seed=4)
    f5 = src.clip(5).frames
    assert not np.array_equal(f5, src.clip(6).frames)
    assert not np.array_equal(f5, other_seed.clip(5).frames)


def test_clip_does_not_depend_on_call_order_or_global_rng() -> None:
    src = ProceduralHarbourSource(n_clips=8, seed=1)
    first = src.clip(2).frames.copy()
    src.clip(7)
    np.random.seed(123)
    state = np.random.get_state()[1].copy()
    again = src.clip(2).frames
    assert np.array_equal(first, again)
    assert np.array_equal(state, np.random.get_state()[1]), "the global numpy RNG was used"


def test_longer_clip_extends_shorter_one() -> None:
    src = ProceduralHarbourSource(n_clips=4, seed=0)
    assert np.array_equal(src.clip(1, 5).frames[:3], src.clip(1, 3).frames)


def test_pure_function_of_generator_state() -> None:
    a = procedural_harbour(np.random.default_rng(11), n_frames=2)
    b = procedural_harbour(np.random.default_rng(11), n_frames=2)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("frame_size,n_frames", [((288, 384), 3), ((144, 192), 1), ((240, 320), 4)])
def test_shape_dtype_range(frame_size: tuple[int, int], n_frames: int) -> None:
    src = ProceduralHarbourSource(n_clips=3, frame_size=frame_size, seed=2, n_frames=n_frames)
    for i in range(len(src)):
        c = src.clip(i)
        assert isinstance(c, BackgroundClip)
        assert c.frames.dtype == np.uint8 and c.frames.shape == (n_frames, *frame_size)
        assert c.frames.std() > 20.0, "frame is nearly flat"
        assert c.clip_id == f"procedural/2/{i}"
        assert -5.0 <= c.air_temperature_c <= 25.0
        assert isinstance(c.timestamp, dt.datetime) and 0.0 <= c.hour < 24.0


def test_len_default_n_frames_and_bounds() -> None:
    src = ProceduralHarbourSource(n_clips=5, seed=0, n_frames=2)
    assert len(src) == 5 and src.frame_size == (288, 384)
    assert src.clip(4).frames.shape[0] == 2
    with pytest.raises(IndexError):
        src.clip(5)
    with pytest.raises(IndexError):
        src.clip(-1)


def test_no_float_errors_and_saturation_is_rare() -> None:
    # Overflow or NaN in the float pipeline would be silently clipped to 0/255.
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        frames = np.concatenate([ProceduralHarbourSource(n_clips=12, seed=9).clip(i).frames for i in range(12)])
    assert (frames == 255).mean() < 0.01
    assert (frames == 0).mean() < 0.05


def test_sampled_conditions_vary(clips: list[BackgroundClip]) -> None:
    temps = [c.air_temperature_c for c in clips]
    hours = [c.hour for c in clips]
    assert np.std(temps) > 3.0 and min(hours) < 6.0 and max(hours) > 18.0


# --------------------------------------------------------------------------- geometry


def test_geometry_is_frozen_and_scales() -> None:
    g = HarbourGeometry()
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.water_top_y = 0.0  # type: ignore[misc]
    assert g.scaled((288, 384)) is g
    h = g.scaled((144, 768))
    assert (h.height, h.width) == (144, 768)
    assert h.water_top_y == pytest.approx(52.0)
    assert h.edge_x(108.0) == pytest.approx(2.0 * g.edge_x(216.0))
    assert h.pole_x == pytest.approx(2.0 * g.pole_x)
    # The default quay edge passes within the README's +-4 px of the measured edge points (68, 144), (100, 216).
    assert g.edge_x(144.0) == pytest.approx(68.0, abs=4.0)
    assert g.edge_x(216.0) == pytest.approx(100.0, abs=4.0)
    assert g.wall_width_at(216.0) == pytest.approx(25.0)


def test_homography_maps_the_measured_points_to_the_quay_plane() -> None:
    g = HarbourGeometry()
    img = np.array(LTD_IMAGE_POINTS, np.float64)[:, None, :]
    ground = cv2.perspectiveTransform(img, g.homography())[:, 0]
    np.testing.assert_allclose(ground, LTD_GROUND_POINTS, atol=1e-3)
    # Scaled to half size, half-size pixels land on the same metres.
    half = g.scaled((144, 192))
    np.testing.assert_allclose(cv2.perspectiveTransform(img / 2.0, half.homography())[:, 0], LTD_GROUND_POINTS,
                               atol=1e-3)


def test_masks_are_disjoint_and_placed() -> None:
    m = harbour_masks()
    assert set(m) == {"water", "quay", "far"}
    total = m["water"].astype(int) + m["quay"] + m["far"]
    assert total.max() == 1
    ys, xs = np.nonzero(m["water"])
    assert ys.min() >= 104 and xs.max() < 128  # left of the quay edge, below the water top
    ys, xs = np.nonzero(m["quay"])
    assert xs.min() > 47 and ys.min() > 96
    assert 0.05 < m["water"].mean() < 0.25 and 0.1 < m["quay"].mean() < 0.4
    assert harbour_masks(frame_size=(144, 192))["water"].shape == (144, 192)


# --------------------------------------------------------------------------- motion


def test_waves_move_but_static_scene_only_changes_by_noise(
    clips: list[BackgroundClip], masks: dict[str, np.ndarray]
) -> None:
    water_diff, quay_diff = [], []
    for c in clips[:16]:
        d = np.abs(c.frames[1].astype(np.float32) - c.frames[0])
        water_diff.append(d[masks["water"]].mean())
        quay_diff.append(d[masks["quay"]].mean())
    water_diff, quay_diff = np.array(water_diff), np.array(quay_diff)
    assert np.all(quay_diff < 3.0), "static quay changes by more than sensor noise"
    assert np.median(water_diff) > 4.0 * np.median(quay_diff)
    assert np.mean(water_diff > 1.5 * quay_diff) > 0.9


def test_water_motion_is_continuous_in_time(masks: dict[str, np.ndarray]) -> None:
    # The waves are travelling sinusoids advanced by omega * dt: at video rate
    # (dt = 0.04 s) consecutive frames nearly repeat, at the paper's 1 FPS the
    # short ripples have moved on. Fresh per-frame noise would fail the first.
    near = masks["water"] & (np.arange(288)[:, None] > 200)

    def corr(dt_s: float) -> float:
        src = ProceduralHarbourSource(n_clips=8, seed=5, params=ProceduralParams(dt_s=dt_s))
        c = [np.corrcoef(*(f.astype(np.float64)[near] for f in src.clip(i, 2).frames))[0, 1] for i in range(8)]
        return float(np.median(c))

    fast, slow = corr(0.04), corr(1.0)
    assert fast > 0.6
    assert slow < fast - 0.3


# --------------------------------------------------------------------------- statistics


def test_water_is_darker_than_quay_on_average(clips: list[BackgroundClip], masks: dict[str, np.ndarray]) -> None:
    c = np.array([_contrast(clip.frames[0], masks) for clip in clips])
    assert c.mean() > 3.0
    assert 0.55 < np.mean(c > 0) < 0.97  # warm-water nights (like 2021-02-10) exist but are the minority


def test_grey_levels_close_to_real(clips: list[BackgroundClip], real_frames: np.ndarray) -> None:
    proc = np.stack([c.frames[0] for c in clips])
    assert abs(proc.mean() - real_frames.mean()) < 8.0
    assert abs(proc.std(axis=(1, 2)).mean() - real_frames.std(axis=(1, 2)).mean()) < 8.0
    # The real frames disagree with each other by ~13 levels (EMD); the
    # pooled procedural histogram must be closer to the pooled real one.
    assert _emd(proc, real_frames) < 6.0
    assert abs(np.median(proc) - np.median(real_frames)) < 10.0


def test_region_levels_close_to_real(
    clips: list[BackgroundClip], real_frames: np.ndarray, masks: dict[str, np.ndarray]
) -> None:
    real_c = np.array([_contrast(f, masks) for f in real_frames])
    proc_c = np.array([_contrast(c.frames[0], masks) for c in clips])
    # Every real contrast lies inside the procedural spread, and the means agree.
    assert proc_c.min() < real_c.min() + 15.0 and proc_c.max() > real_c.max() - 10.0
    assert abs(proc_c.mean() - real_c.mean()) < 15.0
    for region, tol in (("quay", 8.0), ("water", 15.0), ("far", 10.0)):
        r = np.mean([f[masks[region]].mean() for f in real_frames])
        p = np.mean([c.frames[0][masks[region]].mean() for c in clips])
        assert abs(p - r) < tol, f"{region}: procedural {p:.1f} vs real {r:.1f}"


def test_water_texture_strength_close_to_real(clips: list[BackgroundClip], real_frames: np.ndarray) -> None:
    def hp_std(f: np.ndarray) -> float:
        """Std of the high-pass residual (sigma 2 px) in a near open-water patch, levels."""
        x = f.astype(np.float32)
        return float((x - cv2.GaussianBlur(x, (0, 0), 2.0))[210:258, 4:52].std())

    real = np.median([hp_std(f) for f in real_frames])
    proc = np.array([hp_std(c.frames[0]) for c in clips])
    assert 0.5 * real < np.median(proc) < 2.0 * real
    assert proc.min() < 6.0 and proc.max() > 15.0  # calm and choppy clips both occur


def test_occlusion_mask_covers_the_drawn_pole_and_railing():
    clip = ProceduralHarbourSource(n_clips=4).clip(2)
    occ = clip.occlusion
    assert occ is not None and occ.shape == clip.frames.shape[1:] and occ.dtype == bool
    assert occ[:, 170:200].any(axis=1).all()  # the pole spans every row
    assert occ[275:, :100].mean() > 0.5  # the railing at the bottom left
    assert occ[120:250, 10:60].mean() < 0.1  # open water is not occluded


# --------------------------------------------------------------------------- look "measured" (issue 13, item 3)

V1_SHA256 = "7ce5afb58e85fe2a57a1ddc9b6e2e440e0734e41465b0948d94042cad8e715af"
"""sha256 of clips 0..7 (seed 3, dt 0.04 s) drawn by the generator before look existed (commit 2a3a2b4)."""


def _clips_bytes(params: ProceduralParams) -> bytes:
    src = ProceduralHarbourSource(n_clips=8, seed=3, params=params)
    return b"".join(src.clip(i).frames.tobytes() for i in range(8))


def test_look_v1_default_is_bit_identical_to_before() -> None:
    import hashlib

    assert ProceduralParams().look == "v1"
    assert hashlib.sha256(_clips_bytes(ProceduralParams(dt_s=0.04))).hexdigest() == V1_SHA256


def test_look_rejects_unknown_name() -> None:
    with pytest.raises(ValueError, match="look"):
        ProceduralParams(look="v2")


def _glint_stats(frame: np.ndarray, water: np.ndarray) -> tuple[float, float]:
    """(components per 1000 water px, mean area px) of pixels > 15x15 median + 20 levels."""
    med = cv2.medianBlur(frame, 15).astype(np.float32)
    hot = ((frame.astype(np.float32) - med > 20.0) & water).astype(np.uint8)
    n, _, st, _ = cv2.connectedComponentsWithStats(hot, connectivity=8)
    areas = st[1:, cv2.CC_STAT_AREA]
    return 1000.0 * (n - 1) / water.sum(), float(areas.mean()) if len(areas) else 0.0


def test_look_measured_changes_only_the_water_in_the_intended_direction(masks: dict[str, np.ndarray]) -> None:
    """Same clips, v1 and measured: the measured draws come after v1's, so
    everything but the water is identical; the water gets more pixel-scale
    contrast (std of the 2-px high-pass) and more, smaller glints."""
    n = 24
    v1 = ProceduralHarbourSource(n_clips=n, seed=5, params=ProceduralParams(dt_s=0.04))
    me = ProceduralHarbourSource(n_clips=n, seed=5, params=ProceduralParams(dt_s=0.04, look="measured"))
    water = masks["water"]
    not_water = ~cv2.dilate(water.astype(np.uint8), np.ones((31, 31), np.uint8)).astype(bool)
    hp_v1, hp_me, dens, size = [], [], [], []
    for i in range(n):
        a, b = v1.clip(i).frames, me.clip(i).frames
        np.testing.assert_array_equal(a[:, masks["quay"]], b[:, masks["quay"]])
        np.testing.assert_array_equal(a[:, not_water & masks["far"]], b[:, not_water & masks["far"]])
        for f, acc in ((a[0], hp_v1), (b[0], hp_me)):
            x = f.astype(np.float32)
            acc.append(float((x - cv2.GaussianBlur(x, (0, 0), 2.0))[water].std()))
        (d0, s0), (d1, s1) = _glint_stats(a[0], water), _glint_stats(b[0], water)
        dens.append(d1 - d0)
        if s0 > 0 and s1 > 0:
            size.append(np.log(s1 / s0))
    assert np.median(np.subtract(hp_me, hp_v1)) > 0.5  # levels
    assert np.median(dens) > 0.0
    assert np.median(size) < 0.0


def test_background_look_config_reaches_the_source() -> None:
    from thermalsynth_torch.backgrounds import make_background_source
    from thermalsynth_torch.config import Config, ConfigError, config_from_dict

    data = Config().to_dict()
    assert data["background"]["look"] == "v1"
    data["background"]["look"] = "measured"
    assert make_background_source(config_from_dict(data)).params.look == "measured"
    data["background"]["look"] = "fancy"
    with pytest.raises(ConfigError, match="look"):
        config_from_dict(data)
