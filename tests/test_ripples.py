"""Splash and rings of a body in the water (thermalsynth_torch.ripples): geometry on the water plane,
the ring's speed against the capillary-gravity dispersion, decay, bounds, seeding, extreme inputs."""
from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from thermalsynth_torch.config import load_config
from thermalsynth_torch.ripples import RippleParams, add_ripples, entry_ripples, ring_radius_m, ripple_box, ripple_patch
from thermalsynth_torch.scene import HarbourScene

T3 = np.arange(3) / 25.0


@pytest.fixture(scope="module")
def scene():
    return HarbourScene.from_config(load_config())


@pytest.fixture(scope="module")
def plane(scene):
    """Every pixel's ray met with the water plane, computed here from K, R, t: X, Y (H, W) metres, NaN
    where the ray does not go down."""
    cam = scene.camera
    h, w = scene.frame_size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(cam.K).T @ cam.R  # R^T K^-1 [u v 1]
    c = -cam.R.T @ cam.t
    s = (-scene.drop_m - c[2]) / rays[..., 2]
    s[rays[..., 2] >= 0] = np.nan
    return c[0] + s * rays[..., 0], c[1] + s * rays[..., 1]


def _params(seed=0, **over):
    return dataclasses.replace(RippleParams.sample(np.random.default_rng(seed)), **over)


def _cg(lam):
    """Group speed by a central difference of omega(k) = sqrt(g k + (sigma/rho) k^3), m/s."""
    def om(k):
        return math.sqrt(9.81 * k + 7.4e-5 * k**3)
    k, dk = 2 * math.pi / lam, 1e-4
    return (om(k + dk) - om(k - dk)) / (2 * dk)


def test_group_speed_of_the_stated_wavelengths():
    lo, hi = RippleParams.WAVELENGTH_M
    assert RippleParams.sample(np.random.default_rng(1)).ring_speed_m_s == pytest.approx(
        _cg(RippleParams.sample(np.random.default_rng(1)).wavelength_m), rel=1e-6)
    # Deep-water gravity waves: c_g = sqrt(g lam / 2 pi) / 2 (capillarity adds < 2 % at 0.2 m).
    assert _cg(lo) == pytest.approx(0.5 * math.sqrt(9.81 * lo / (2 * math.pi)), rel=0.02)
    assert 0.28 < _cg(lo) < _cg(hi) < 0.57


def test_zero_before_entry_and_far_away(scene, plane):
    p = _params()
    assert not entry_ripples(scene, (-2.0, 30.0), [-2.0, -0.5, -1e-3], p).any()
    assert ripple_box(scene, (-2.0, 30.0), [-2.0, -0.5, -1e-3], p) is None
    # Out of view: beyond the top of the water polygon and far across the harbour.
    assert not entry_ripples(scene, (-2.0, 5000.0), 1.0 + T3, p).any()
    assert not entry_ripples(scene, (-3000.0, 30.0), 1.0 + T3, p).any()
    # Nothing beyond the ring packet's outer edge (no bobbing here): ring start + c_g t + half-width.
    p = _params(bob_amplitude=0.0)
    t = 2.0 + T3
    out = entry_ripples(scene, (-2.0, 30.0), t, p)
    X, Y = plane
    r = np.hypot(X + 2.0, Y - 30.0)
    for i, ti in enumerate(t):
        edge = 0.25 * p.splash_diameter_m + _cg(p.wavelength_m) * ti * (1 + p.packet_spread) \
            + p.packet_crests * p.wavelength_m / 2
        nz = out[i] != 0
        assert nz.sum() > 20, "the ring is in view"
        assert r[nz].max() <= edge + 1e-6
        inner = ring_radius_m(p, ti) - (edge - ring_radius_m(p, ti))
        assert r[nz].min() >= inner - 1e-6


def test_ring_radius_grows_at_the_group_speed(scene, plane):
    """The ring's centre, measured on the water plane (radial bins of the squared perturbation),
    moves at the group speed of its wavelength."""
    lam = 0.8
    p = _params(wavelength_m=lam, splash_amplitude=0.0, bob_amplitude=0.0, iso_share=1.0, packet_spread=0.05,
                ring_damping_s=100.0, ring_amplitude=15.0)
    X, Y = plane
    entry = (-4.0, 22.0)
    r = np.hypot(X - entry[0], Y - entry[1])
    ts = np.array([1.5, 3.5, 5.5, 7.5])
    out = entry_ripples(scene, entry, ts, p)
    centres = []
    for i in range(len(ts)):
        nz = out[i] != 0
        bins = np.round(r[nz] / 0.1).astype(int)
        e = np.bincount(bins, out[i][nz].astype(np.float64) ** 2) / np.maximum(np.bincount(bins), 1)
        rb = np.arange(len(e)) * 0.1
        centres.append((rb * e).sum() / e.sum())
    slope = np.polyfit(ts, centres, 1)[0]
    assert slope == pytest.approx(_cg(lam), rel=0.1)
    assert centres[0] == pytest.approx(0.25 * p.splash_diameter_m + _cg(lam) * ts[0], abs=0.25)


def test_amplitude_decays(scene):
    entry = (-2.5, 25.0)
    ring = _params(splash_amplitude=0.0, bob_amplitude=0.0)
    peaks = [np.abs(entry_ripples(scene, entry, [t], ring)).max() for t in (0.5, 1.0, 2.0, 4.0, 8.0)]
    assert peaks[0] > 1.0 and all(a > b for a, b in zip(peaks, peaks[1:], strict=False)), peaks
    splash = _params(ring_amplitude=0.0, bob_amplitude=0.0, splash_duration_s=0.8)
    means = [np.abs(entry_ripples(scene, entry, [t], splash)).sum() for t in (0.02, 0.2, 0.4, 0.6)]
    assert means[0] > 0 and all(a > b for a, b in zip(means, means[1:], strict=False)), means
    assert not entry_ripples(scene, entry, [0.81], splash).any()
    bob = _params(ring_amplitude=0.0, splash_amplitude=0.0, bob_amplitude=3.0, bob_decay_s=5.0, bob_reach_m=2.0)
    late = [np.abs(entry_ripples(scene, entry, [t], bob)).max() for t in (6.0, 12.0, 24.0)]
    assert late[0] > 0.25 and late[0] > late[1] > late[2], late


def test_nothing_on_the_quay_or_outside_the_water_polygon(scene, plane):
    X, _ = plane
    poly = np.asarray(scene.water_polygon, np.float32).reshape(-1, 1, 2)
    for seed, entry in enumerate([(-0.6, 20.0), (-0.6, 50.0), (-5.0, 16.0), (-2.0, 40.0)]):
        p = RippleParams.sample(np.random.default_rng(seed))
        out = entry_ripples(scene, entry, np.array([0.05, 0.6, 3.0, 8.0]), p)
        nz = np.argwhere((out != 0).any(axis=0))
        assert len(nz) > 0
        assert (X[nz[:, 0], nz[:, 1]] < -scene.wall_batter_m).all(), "on the wall or the quay"
        inside = [cv2.pointPolygonTest(poly, (float(c), float(r)), True) for r, c in nz]
        assert min(inside) >= -0.5, "outside the water polygon"
        assert not scene.occlusion_mask[nz[:, 0], nz[:, 1]].any(), "over a near occluder"


def test_reproducible_from_the_seed_and_draws_fixed():
    a, b = RippleParams.sample(np.random.default_rng(7)), RippleParams.sample(np.random.default_rng(7))
    assert a.wavelength_m == b.wavelength_m and np.array_equal(a.splash_k, b.splash_k)
    assert RippleParams.sample(np.random.default_rng(8)).wavelength_m != a.wavelength_m
    # The number of draws does not depend on the ranges (a one-value range still draws).
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    RippleParams.sample(r1)
    c = RippleParams.sample(r2, wavelength_m=(0.5, 0.5), bob_period_s=(2.0, 2.0), amplitude_scale=0.5)
    assert r1.random() == r2.random()
    assert c.wavelength_m == pytest.approx(0.5)


def test_reproducible_output(scene):
    p = RippleParams.sample(np.random.default_rng(11))
    a = entry_ripples(scene, (-2.0, 30.0), 0.2 + T3, p)
    assert np.array_equal(a, entry_ripples(scene, (-2.0, 30.0), 0.2 + T3, p))
    q = RippleParams.sample(np.random.default_rng(12))
    assert not np.array_equal(a, entry_ripples(scene, (-2.0, 30.0), 0.2 + T3, q))


def test_bounded_by_the_stated_levels(scene):
    worst = 0.0
    for seed in range(12):
        p = RippleParams.sample(np.random.default_rng(seed), amplitude_scale=3.0)
        out = entry_ripples(scene, (-1.5, 20.0 + 3 * seed), np.array([0.0, 0.05, 0.3, 1.0, 2.5]), p)
        worst = max(worst, np.abs(out).max())
        ring = entry_ripples(scene, (-1.5, 20.0), [1.0, 2.0], dataclasses.replace(p, splash_amplitude=0.0,
                                                                                 bob_amplitude=0.0))
        assert np.abs(ring).max() <= p.ring_amplitude + 1e-4
    assert 0 < worst <= RippleParams.MAX_ABS_LEVELS
    p = RippleParams.sample(np.random.default_rng(0))
    ring = entry_ripples(scene, (-1.5, 20.0), [1.0], dataclasses.replace(p, splash_amplitude=0.0, bob_amplitude=0.0))
    assert ring.min() < -0.5 < 0.5 < ring.max(), "a ring is bright and dark"


@pytest.mark.parametrize("t", [[0.0], [1e4], [0.0, 1e-9, 1e4], [np.inf, -np.inf, 0.0], [1e12]])
def test_finite_for_extreme_inputs(scene, t):
    p = RippleParams.sample(np.random.default_rng(2), amplitude_scale=5.0)
    for entry in [(-2.0, 30.0), (-1e6, 1e6), (-0.5000001, 12.0), (-2.0, -50.0)]:
        out = entry_ripples(scene, entry, t, p)
        assert out.shape == (len(t),) + scene.frame_size and out.dtype == np.float32
        assert np.isfinite(out).all() and np.abs(out).max() <= RippleParams.MAX_ABS_LEVELS
    assert not entry_ripples(scene, (-2.0, 30.0), [1e4], p).any(), "long gone"


def test_patch_and_add_match_the_full_frame(scene):
    p = RippleParams.sample(np.random.default_rng(4))
    t = 0.4 + T3
    full = entry_ripples(scene, (-2.0, 28.0), t, p)
    res = ripple_patch(scene, (-2.0, 28.0), t, p)
    patch, b = res
    assert (full != 0).any() and not full[:, :b.y0].any() and not full[:, b.y1:].any()
    assert not full[:, :, :b.x0].any() and not full[:, :, b.x1:].any()
    assert b.height * b.width < 0.1 * full[0].size, "only a box is computed"
    frames = np.full((3,) + scene.frame_size, 100.0, np.float32)
    add_ripples(frames, res)
    np.testing.assert_array_equal(frames, np.clip(100.0 + full, 0, 255))
    occ = np.ones_like(frames)
    base = np.full_like(frames, 100.0)
    np.testing.assert_array_equal(add_ripples(base, res, occ), 100.0)


def test_bad_input_is_named(scene):
    p = RippleParams.sample(np.random.default_rng(0))
    with pytest.raises(ValueError, match="entry_xy"):
        entry_ripples(scene, (np.nan, 1.0), [0.1], p)
    with pytest.raises(ValueError, match="frame_size"):
        entry_ripples(scene, (-2.0, 30.0), [0.1], p, frame_size=(100, 100))
    with pytest.raises(ValueError, match="t_since_entry_s"):
        entry_ripples(scene, (-2.0, 30.0), [np.nan], p)
    with pytest.raises(ValueError, match="wavelength_m"):
        RippleParams.sample(np.random.default_rng(0), wavelength_m=(0.8, 0.2))
