"""The far scene mirrored on the procedural water (``background.scene_reflection``):
Fresnel reflectance against hand-computed values, the mirror's geometry on a
hand-built scene, the mean it leaves alone, and clips without it unchanged."""
from __future__ import annotations

import cmath
import math
from pathlib import Path

import numpy as np
import pytest

from thermalsynth_torch.backgrounds import make_background_source
from thermalsynth_torch.backgrounds.procedural import HarbourGeometry, ProceduralHarbourSource, ProceduralParams
from thermalsynth_torch.backgrounds.procedural.geometry import layout
from thermalsynth_torch.backgrounds.procedural.water import (
    WATER_INDEX_LWIR,
    draw_far_shore,
    fresnel_reflectance,
    mirrored_scene,
    scene_mirror,
    scene_reflection,
)
from thermalsynth_torch.config import ConfigError, load_config

QUICK = Path(__file__).resolve().parents[1] / "configs" / "quick.yaml"


def _fresnel_by_angles(theta_i: float, n: complex) -> float:
    """Textbook Fresnel with the complex refraction angle from Snell's law (another route than the module's)."""
    theta_t = cmath.asin(math.sin(theta_i) / n)
    ci, ct = math.cos(theta_i), cmath.cos(theta_t)
    rs = (ci - n * ct) / (ci + n * ct)
    rp = (n * ci - ct) / (n * ci + ct)
    return 0.5 * (abs(rs) ** 2 + abs(rp) ** 2)


def test_fresnel_reflectance_hand_values():
    n, k = WATER_INDEX_LWIR.real, WATER_INDEX_LWIR.imag
    normal = ((n - 1.0) ** 2 + k**2) / ((n + 1.0) ** 2 + k**2)  # 0.0102: water emits 99 % looking down
    assert fresnel_reflectance(np.array([1.0]))[0] == pytest.approx(normal, rel=1e-9)
    for deg in (30.0, 60.0, 77.0, 87.0):
        want = _fresnel_by_angles(math.radians(deg), WATER_INDEX_LWIR)
        assert fresnel_reflectance(np.array([math.cos(math.radians(deg))]))[0] == pytest.approx(want, rel=1e-9)
    assert fresnel_reflectance(np.array([0.0]))[0] == pytest.approx(1.0)
    cos_i = np.linspace(0.0, 1.0, 101)
    r = fresnel_reflectance(cos_i)
    assert np.all(np.isfinite(r)) and np.all(np.diff(r) < 0)  # more reflective the more grazing
    # the crop's near (77 deg) and far (87 deg) ends: about a fifth and two thirds
    assert 0.18 < _fresnel_by_angles(math.radians(77.0), WATER_INDEX_LWIR) < 0.25
    assert 0.6 < _fresnel_by_angles(math.radians(87.0), WATER_INDEX_LWIR) < 0.75


def _calm_mirror(scene: np.ndarray, geo: HarbourGeometry, strength: float = 1.0, resolved: float = 1.0):
    lay = layout(geo)
    return lay, scene_mirror(scene, lay, geo.water_top_y, geo.horizon_y, 1000.0, sky=0.0, top_row=0.0,
                             strength=strength, disp_px=5.0, disp_x_px=3.0, blur_px=(0.1, 0.1),
                             resolved=np.full(lay.water_idx.shape, resolved, np.float32))


def test_flat_mirror_puts_a_scene_row_at_its_mirror_row():
    geo = HarbourGeometry()
    scene = np.zeros((geo.height, geo.width), np.float32)
    r = 80  # a bright roof line 24 rows above the far shore line (104)
    scene[r] = 100.0
    lay, m = _calm_mirror(scene, geo)
    zero = np.zeros(lay.water_idx.shape, np.float32)
    seen = mirrored_scene(m, zero, zero)
    wy = lay.water_idx // geo.width
    rows = np.unique(wy)
    profile = np.array([seen[wy == y].mean() for y in rows])
    peak = rows[np.argmax(profile)]
    # pixel centre y + 0.5 mirrored about 104: row 2 * 104 - (y + 0.5) = 80 at y = 127.5
    assert peak in (127, 128)
    assert profile.max() > 40.0 and profile[np.abs(rows - 127.5) > 3].max() < 1.0
    # a facet slope of +1 std moves the mirrored row up by disp_px = 5: the same water row now sees row 75
    scene2 = np.zeros_like(scene)
    scene2[75] = 100.0
    _, m2 = _calm_mirror(scene2, geo)
    moved = mirrored_scene(m2, np.ones_like(zero), zero)
    assert np.array([moved[wy == y].mean() for y in rows])[np.searchsorted(rows, 127)] > 40.0
    # unresolved facets do not move it: with resolved = 0 the slope changes nothing
    _, m3 = _calm_mirror(scene2, geo, resolved=0.0)
    assert np.array_equal(mirrored_scene(m3, np.ones_like(zero), zero), mirrored_scene(m3, zero, zero))


def test_reflection_adds_structure_not_the_mean():
    geo = HarbourGeometry()
    lay, m = _calm_mirror(np.full((geo.height, geo.width), 120.0, np.float32), geo)
    zero = np.zeros(lay.water_idx.shape, np.float32)
    refl, row_mean = scene_reflection(m, mirrored_scene(m, zero, zero))
    wy = lay.water_idx // geo.width
    inner = (wy > wy.min() + 20) & (wy < wy.max() - 20)
    # a uniform scene: the reflection is the smooth Fresnel profile, which the row mean removes
    assert np.abs(refl[inner]).max() < 0.02 * float((m.weight * 120.0).max())
    # frames after the first keep frame 0's row means
    refl2, same = scene_reflection(m, mirrored_scene(m, zero, zero) + 10.0, row_mean)
    assert same is row_mean
    np.testing.assert_allclose(refl2 - refl, 10.0 * m.weight, atol=1e-4)


def test_off_draws_nothing_and_on_changes_only_the_water():
    off = ProceduralHarbourSource(n_clips=8, seed=3, params=ProceduralParams(look="measured", dt_s=0.04))
    zero = ProceduralHarbourSource(n_clips=8, seed=3, params=ProceduralParams(look="measured", dt_s=0.04,
                                                                             scene_reflection=(0.0, 0.0)))
    on = ProceduralHarbourSource(n_clips=8, seed=3, params=ProceduralParams(look="measured", dt_s=0.04,
                                                                           scene_reflection=(2.0, 2.0)))
    water = layout(HarbourGeometry()).regions == 1
    changed = 0
    for i in range(8):
        a, b, c = off.clip(i).frames, zero.clip(i).frames, on.clip(i).frames
        assert np.array_equal(a, b)
        assert np.array_equal(a[:, ~water], c[:, ~water])  # its draws come last: the rest of the clip is the same
        assert c.dtype == np.uint8
        changed += int(np.abs(a[:, water].astype(int) - c[:, water]).max() > 10)
    assert changed >= 6


def test_config_reaches_the_source_and_is_validated():
    cfg = load_config(QUICK)
    assert cfg.background.scene_reflection == (0.25, 1.5)
    src = make_background_source(cfg)
    assert src.params.scene_reflection == (0.25, 1.5)
    with pytest.raises(ConfigError, match="background.scene_reflection"):
        load_config(QUICK, ["background.scene_reflection=[1.0, 0.5]"])
    with pytest.raises(ConfigError, match="background.scene_reflection"):
        load_config(QUICK, ["background.scene_reflection=[0.5, 2.5]"])
    with pytest.raises(ValueError, match="scene_reflection"):
        ProceduralParams(scene_reflection=(-0.1, 0.5))


def test_far_shore_changes_only_the_rows_the_water_mirrors():
    geo = HarbourGeometry()
    edge = float(geo.edge_x(geo.water_top_y))
    rows = int(np.ceil(geo.water_top_y))
    seen_basin = seen_lines = 0
    for seed in range(20):
        scene = np.full((rows, geo.width), 150.0, np.float32)
        draw_far_shore(np.random.default_rng(seed), scene, geo.water_top_y, edge, sky=10.0, scale=(1.0, 1.0))
        changed = scene != 150.0
        ys, xs = np.nonzero(changed)
        assert ys.size > 0
        assert ys.min() >= geo.water_top_y - 31.0  # the 30 rows above the shore line, nothing higher
        assert np.all((scene >= 0.0) & (scene <= 255.0))
        # the basin: a block pulled towards the sky level (0..40 % of the way left), left of the edge + 60 px
        basin = scene[rows - 8 :, :40] <= 10.0 + 0.4 * 140.0 + 1e-3
        seen_basin += int(basin.mean() > 0.5)
        seen_lines += int(np.any(scene[:, : int(0.15 * geo.width)] > 150.0))
        assert xs.max() < 0.15 * geo.width + 200.0
    assert 4 <= seen_basin <= 16  # one half of the clips, give or take
    assert seen_lines >= 10
