"""Hard-negative distractors (thermalsynth_torch.distractors): geometry against the
pinhole model, motion per frame, placement in the water polygon, levels over the
local background, no draw when off, seeding, config validation."""
import dataclasses
import math

import numpy as np
import pytest

from thermalsynth_torch import ConfigError, load_config
from thermalsynth_torch.config import DistractorConfig
from thermalsynth_torch.distractors import (
    KINDS,
    Boat,
    DistractorParams,
    Floating,
    Glint,
    Gull,
    distractor_mask,
    draw_distractors,
    ray_to_plane,
)
from thermalsynth_torch.scene import HarbourScene

DT = 0.04


@pytest.fixture(scope="module")
def scene():
    return HarbourScene.from_config(load_config())


def _on(*kinds, **extra):
    ov = [f"distractors.{k}_probability=1" for k in kinds] + [f"distractors.{k}={v}" for k, v in extra.items()]
    return load_config(None, ov).distractors


def _axis_point(scene, depth):
    """World point on the optical axis at camera depth ``depth`` metres."""
    cam = scene.camera
    return cam.center + depth * cam.R[2]


def _level_gull(scene, depth, **kw):
    """A flying gull on the optical axis, wings level and parallel to the image rows."""
    rx, ry = scene.camera.R[0, :2]
    heading = math.atan2(-rx, ry)  # its lateral axis (-sin h, cos h) along the camera's x axis
    p = _axis_point(scene, depth)
    args = dict(mode="fly", anchor=tuple(p), anchor_frame=0, heading_rad=heading, speed_m_s=0.0, span_m=0.4,
                contrast=100.0, flap_amp_deg=0.0)
    args.update(kw)
    return Gull(**args)


def _single(item, n=3):
    return DistractorParams((item,), n, DT)


def test_gull_width_is_span_f_over_z(scene):
    f = scene.camera.focal_px
    for depth in (15.0, 40.0, 120.0):
        g = _level_gull(scene, depth)
        (group,) = g.groups(scene, 0.0)
        uv = np.concatenate([p.uv for p in group])
        want = 0.4 * f / depth
        assert abs(np.ptp(uv[:, 0]) - want) < 0.1 * max(1.0, want / 10), depth  # the hull: exact up to roll
        m = distractor_mask(_single(g, 1), scene, occlusion=np.zeros(scene.frame_size, bool))[0]
        cols = np.flatnonzero(m.max(axis=0) > 0)
        touched = cols[-1] - cols[0] + 1
        assert want - 1.0 <= touched <= want + 2.0, (depth, touched, want)  # partial pixels at both tips


def test_ball_diameter_follows_distance(scene):
    f = scene.camera.focal_px
    for uv in ((40.0, 250.0), (30.0, 150.0)):
        p = ray_to_plane(scene, uv, -scene.drop_m)
        ball = Floating("ball", tuple(p), 0, 0.0, 0.0, 0.8, 20.0, bob_amp_m=0.0)
        (group,) = ball.groups(scene, 0.0)
        z = scene.camera.project(p[None])[1][0]
        assert np.ptp(group[0].uv[:, 0]) == pytest.approx(0.8 * f / z, rel=0.02)
        m = distractor_mask(_single(ball, 1), scene, occlusion=np.zeros(scene.frame_size, bool))[0]
        assert m.max(axis=0).sum() == pytest.approx(0.8 * f / z, abs=1.0)


def _centroid(m):
    ys, xs = np.nonzero(m)
    w = m[ys, xs]
    return np.array([(xs * w).sum(), (ys * w).sum()]) / w.sum()


@pytest.mark.parametrize("speed", [5.0, 15.0])
def test_gull_moves_speed_dt_per_frame(scene, speed):
    depth = 40.0
    g = _level_gull(scene, depth, speed_m_s=speed, heading_rad=_level_gull(scene, depth).heading_rad + math.pi / 2)
    # heading turned by 90 deg: it flies along the camera's x axis, its wings along the view
    pos = [g.position(k * DT) for k in range(3)]
    for a, b in zip(pos, pos[1:], strict=False):
        assert np.linalg.norm(b - a) == pytest.approx(speed * DT, rel=1e-9)
    m = distractor_mask(_single(g), scene, occlusion=np.zeros(scene.frame_size, bool))
    uv = scene.camera.project(np.array(pos))[0]
    shift = np.diff(np.array([_centroid(mk) for mk in m]), axis=0)
    assert np.allclose(shift, np.diff(uv, axis=0), atol=0.3)
    # Pinhole: a displacement parallel to the image plane moves by speed * dt * f / Z pixels.
    assert np.linalg.norm(shift, axis=1) == pytest.approx(speed * DT * scene.camera.focal_px / depth, rel=0.03)


def test_boat_moves_speed_dt_per_frame(scene):
    p = ray_to_plane(scene, (60.0, 230.0), -scene.drop_m)
    boat = Boat(tuple(p), 1, math.pi, 4.0, 4.0, 1.6, 0.6, 5.0, 100.0, (80.0,), (0.0,), 0.0, 8.0)
    pos = np.array([boat.position((k - 1) * DT) for k in range(3)])
    assert np.linalg.norm(np.diff(pos, axis=0), axis=1) == pytest.approx([4.0 * DT] * 2)
    m = distractor_mask(_single(boat), scene, occlusion=np.zeros(scene.frame_size, bool))
    shift = np.diff(np.array([_centroid(mk) for mk in m]), axis=0)
    want = np.diff(scene.camera.project(pos)[0], axis=0)
    assert np.allclose(shift, want, atol=0.3), (shift, want)
    assert np.abs(want).max() > 1.0  # the test sees a real motion


@pytest.mark.parametrize("kind", KINDS)
def test_every_object_is_seen_in_the_water_polygon(scene, kind):
    cfg = _on(kind)
    n_items = 0
    for seed in range(25):
        params = DistractorParams.sample(np.random.default_rng(seed), cfg, scene, 3, DT)
        assert params.kinds and set(params.kinds) == {kind}
        for item in params.items:
            n_items += 1
            m = distractor_mask(_single(item), scene)
            assert (m * scene.water_mask).sum(axis=(1, 2)).max() > 0.02, (seed, item)
            assert not (m * scene.occlusion_mask).any()  # hidden behind the railing and the pole
    assert n_items >= 25


def test_levels_are_relative_to_the_local_background(scene):
    g = _level_gull(scene, 15.0, contrast=70.0, wing_factor=0.5)
    ball = Floating("ball", tuple(ray_to_plane(scene, (40.0, 250.0), -scene.drop_m)), 0, 0.0, 0.0, 0.8, -12.0,
                    bob_amp_m=0.0)
    none = np.zeros(scene.frame_size, bool)
    for level in (60.0, 180.0):
        frames = np.full((1, *scene.frame_size), level, np.float32)
        out = draw_distractors(frames, _single(g, 1), scene, occlusion=none)
        assert out.max() == pytest.approx(level + 70.0, abs=1e-3)  # the fully covered body
        # Seen edge-on the wings cover parts of pixels: level + contrast x coverage, the wings' contrast
        # half the body's.
        cov = distractor_mask(_single(g, 1), scene, occlusion=none)[0]
        ratio = (out[0] - level)[cov > 0.05] / cov[cov > 0.05]
        assert ratio.min() == pytest.approx(35.0, abs=0.01) and ratio.max() == pytest.approx(70.0, abs=0.01)
        assert (np.abs(ratio - 35.0) < 0.01).sum() > 10
        out = draw_distractors(frames, _single(ball, 1), scene, occlusion=none)
        assert out.min() == pytest.approx(level - 12.0, abs=1e-3)
        assert out.max() == pytest.approx(level, abs=1e-3)
    # Over texture, the level follows the local mean (a +-10 checkerboard around 100 on the left half,
    # 200 on the right: the ball sits on the left).
    yy, xx = np.mgrid[: scene.frame_size[0], : scene.frame_size[1]]
    tex = np.where((yy + xx) % 2 == 0, 110.0, 90.0) + np.where(xx > 200, 100.0, 0.0)
    out = draw_distractors(tex[None].astype(np.float32), _single(ball, 1), scene, occlusion=none)
    m = distractor_mask(_single(ball, 1), scene, occlusion=none)[0]
    full = m > 0.999
    assert full.sum() > 20 and np.abs(out[0][full] - (100.0 - 12.0)).max() < 1.5
    assert np.array_equal(out[0][m == 0], tex[m == 0].astype(np.float32))  # nothing else changes


def test_sampled_contrasts_and_sizes_lie_in_the_ranges(scene):
    cfg = _on(*KINDS, max_per_clip=3)
    seen = set()
    for seed in range(30):
        for d in DistractorParams.sample(np.random.default_rng(seed), cfg, scene, 3, DT).items:
            seen.add(d.kind)
            if isinstance(d, Gull):
                assert Gull.CONTRAST[0] <= d.contrast <= Gull.CONTRAST[1]
                assert Gull.SPAN_M[0] <= d.span_m <= Gull.SPAN_M[1]
                if d.mode == "fly":
                    assert Gull.SPEED_M_S[0] <= d.speed_m_s <= Gull.SPEED_M_S[1]
            elif isinstance(d, Floating):
                assert Floating.CONTRAST[0] <= d.contrast <= Floating.CONTRAST[1]
                assert Floating.SIZE_M[0] <= d.size_m <= Floating.SIZE_M[1]
                assert d.anchor[2] == pytest.approx(-scene.drop_m)
            elif isinstance(d, Boat):
                assert all(Boat.HOT_CONTRAST[0] <= c <= Boat.HOT_CONTRAST[1]
                           for c in (d.engine_contrast, *d.people_contrast))
                assert Boat.HULL_CONTRAST[0] <= d.hull_contrast <= Boat.HULL_CONTRAST[1]
                assert Boat.LENGTH_M[0] <= d.length_m <= Boat.LENGTH_M[1]
                assert Boat.SPEED_M_S[0] <= d.speed_m_s <= Boat.SPEED_M_S[1]
                assert d.anchor[0] < -scene.wall_batter_m  # on the water, off the wall
            else:
                assert all(Glint.CONTRAST[0] <= c <= Glint.CONTRAST[1] for c in d.contrast)
                assert all(Glint.SIZE_PX[0] <= s <= Glint.SIZE_PX[1] for s in d.size_px)
    assert seen == set(KINDS)
    # The config's defaults are the documented class ranges.
    c = DistractorConfig()
    assert (c.gull_contrast, c.gull_span_m, c.gull_speed_m_s) == (Gull.CONTRAST, Gull.SPAN_M, Gull.SPEED_M_S)
    assert (c.floating_contrast, c.floating_size_m) == (Floating.CONTRAST, Floating.SIZE_M)
    assert (c.boat_hot_contrast, c.boat_hull_contrast, c.boat_length_m) == (
        Boat.HOT_CONTRAST, Boat.HULL_CONTRAST, Boat.LENGTH_M)
    assert (c.glint_contrast, c.glint_size_px) == (Glint.CONTRAST, Glint.SIZE_PX)


def test_glints_are_small_and_flicker(scene):
    cfg = _on("glint", glint_on_probability=0.5)
    none = np.zeros(scene.frame_size, bool)
    flicker = 0
    for seed in range(10):
        (g,) = DistractorParams.sample(np.random.default_rng(seed), dataclasses.replace(cfg, max_per_clip=1),
                                       scene, 3, DT).items
        lit = np.array(g.lit)
        flicker += int((lit.any(axis=0) & ~lit.all(axis=0)).sum())
        m = distractor_mask(_single(g), scene, occlusion=none)
        # Each lit glint is a disc of its diameter: an isolated one covers pi d^2 / 4 pixels.
        for k in range(3):
            groups = g.groups(scene, (k - g.anchor_frame) * DT, k)
            assert len(groups) <= lit[k].sum()
        assert m.max() <= 1.0
        one = Glint(g.anchor, 0, 0.0, 0.0, ((0.0, 0.0),), (2.0,), (100.0,), ((True,), (False,), (True,)))
        m1 = distractor_mask(_single(one), scene, occlusion=none)
        assert m1[0].sum() == pytest.approx(math.pi, abs=0.15) and m1[1].sum() == 0.0
    assert flicker > 0


def test_off_draws_nothing_and_changes_nothing(scene):
    cfg = load_config().distractors
    assert not cfg.active
    rng = np.random.default_rng(7)
    before = rng.bit_generator.state
    params = DistractorParams.sample(rng, cfg, scene, 3, DT)
    assert rng.bit_generator.state == before and params.items == ()
    frames = np.random.default_rng(0).uniform(0, 255, (3, *scene.frame_size)).astype(np.float32)
    out = draw_distractors(frames, params, scene)
    assert out is not frames and np.array_equal(out, frames)
    assert not distractor_mask(params, scene).any()


def test_reproducible_from_the_seed(scene):
    cfg = _on(*KINDS)
    frames = np.full((3, *scene.frame_size), 90.0, np.float32)
    a = DistractorParams.sample(np.random.default_rng(11), cfg, scene, 3, DT)
    b = DistractorParams.sample(np.random.default_rng(11), cfg, scene, 3, DT)
    c = DistractorParams.sample(np.random.default_rng(12), cfg, scene, 3, DT)
    assert a == b and a != c
    assert np.array_equal(draw_distractors(frames, a, scene), draw_distractors(frames, b, scene))
    assert a.counts() == {k: a.kinds.count(k) for k in KINDS} and sum(a.counts().values()) == len(a.items)


def test_hidden_by_occluders_and_by_a_nearer_person(scene):
    g = _level_gull(scene, 30.0)
    frames = np.full((1, *scene.frame_size), 100.0, np.float32)
    everywhere = np.ones(scene.frame_size, bool)
    assert np.array_equal(draw_distractors(frames, _single(g, 1), scene, occlusion=everywhere), frames)
    person = np.ones((1, *scene.frame_size), np.float32)
    none = np.zeros(scene.frame_size, bool)
    kw = dict(occlusion=none, person_mask=person)
    assert np.array_equal(draw_distractors(frames, _single(g, 1), scene, person_depth_m=np.array([20.0]), **kw),
                          frames)
    assert draw_distractors(frames, _single(g, 1), scene, person_depth_m=np.array([50.0]), **kw).max() > 150


def test_bad_input_raises(scene):
    cfg = _on("gull")
    with pytest.raises(ValueError, match="dt"):
        DistractorParams.sample(np.random.default_rng(0), cfg, scene, 3, 0.0)
    params = DistractorParams.sample(np.random.default_rng(0), cfg, scene, 3, DT)
    with pytest.raises(ValueError, match="frames"):
        draw_distractors(np.zeros((2, *scene.frame_size), np.float32), params, scene)


@pytest.mark.parametrize("override, field", [
    ("distractors.gull_probability=1.5", "distractors.gull_probability"),
    ("distractors.boat_probability=-0.1", "distractors.boat_probability"),
    ("distractors.max_per_clip=0", "distractors.max_per_clip"),
    ("distractors.gull_span_m=[0.5, 0.3]", "distractors.gull_span_m"),
    ("distractors.glint_size_px=[0, 2]", r"distractors.glint_size_px\[0\]"),
    ("distractors.boat_length_m=fast", "distractors.boat_length_m"),
    ("distractors.glint_on_probability=0", "distractors.glint_on_probability"),
    ("distractors.kite_probability=0.1", "distractors.kite_probability"),
])
def test_bad_config_names_the_field(override, field):
    with pytest.raises(ConfigError, match=field):
        load_config(None, [override])


def test_gull_mode_ratios_sum_to_at_most_one():
    with pytest.raises(ConfigError, match="distractors.gull_sit_ratio"):
        load_config(None, ["distractors.gull_land_ratio=0.7", "distractors.gull_sit_ratio=0.5"])
    assert load_config(None, ["distractors.gull_land_ratio=0.5", "distractors.gull_sit_ratio=0.5"])


def test_masks_per_kind_are_what_was_drawn_and_together_the_distractor_mask(scene):
    cfg = _on(*KINDS)
    frames = np.full((3, *scene.frame_size), 90.0, np.float32)
    seen = set()
    for seed in range(6):
        params = DistractorParams.sample(np.random.default_rng(seed), cfg, scene, 3, DT)
        out, masks = draw_distractors(frames, params, scene, return_masks=True)
        assert np.array_equal(out, draw_distractors(frames, params, scene))  # the masks change no pixel
        assert set(masks) <= set(params.kinds)
        for kind, m in masks.items():
            assert m.shape == frames.shape and m.dtype == np.float32 and 0.0 <= m.min() and m.max() <= 1.0
            assert m.any()
            # where the kind's coverage is whole, the frame shows the object, not the flat background
            # (unless a nearer object of another kind hides it)
            others = np.max([o for k, o in masks.items() if k != kind], axis=0) if len(masks) > 1 else 0.0
            whole = (m == 1.0) & (others == 0.0)
            assert (out[whole] != 90.0).mean() > 0.9
        seen |= set(masks)
        union = np.max(list(masks.values()), axis=0) if masks else np.zeros(frames.shape, np.float32)
        np.testing.assert_array_equal(union, distractor_mask(params, scene))
    assert seen == set(KINDS)


def test_ambient_floating_objects_take_the_display_level_not_the_water_contrast(scene):
    # distractors.floating_ambient_ratio: an object at a temperature between the air's and the water's, shown by
    # the agc display. By hand: level = base + L + G eps sigma (T^4 - T_air^4), T = air + mix (water - air).
    from thermalsynth_torch.distractors import AmbientDisplay

    air, water = 268.15, 277.15  # -5 C air over +4 C water: an object at the air's temperature is dark
    amb = AmbientDisplay(120.0, 0.0, 3.16, air, water, 0.95)
    assert amb.level_at(0.0) == pytest.approx(120.0)
    t = air + 0.5 * (water - air)
    assert amb.level_at(0.5) == pytest.approx(120.0 + 3.16 * 0.95 * 5.6704e-8 * (t**4 - air**4))
    assert amb.level_at(1.0) == pytest.approx(120.0 + 3.16 * 0.95 * 5.6704e-8 * (water**4 - air**4))
    # against the display's own (torch) formula, the person's shading uses it
    import torch

    from thermalsynth_torch.display import scene_relative_levels
    low = AmbientDisplay(60.0, 5.0, 3.16, air, water, 0.95)
    for mix, g in ((0.3, 1.0), (0.5, 1.3)):  # unclipped levels (the display clips to [0, 255])
        ref = scene_relative_levels(torch.tensor([0.95], dtype=torch.float64),
                                    torch.tensor([air + mix * (water - air)], dtype=torch.float64), air, 3.16 * g,
                                    5.0, 60.0)
        assert 0.0 < float(ref[0]) < 255.0
        assert low.level_at(mix, g) == pytest.approx(float(ref[0]), abs=1e-6)
    ball = Floating("ball", tuple(ray_to_plane(scene, (40.0, 250.0), -scene.drop_m)), 0, 0.0, 0.0, 0.8, 20.0,
                    bob_amp_m=0.0, ambient_mix=0.0)
    none = np.zeros(scene.frame_size, bool)
    m = distractor_mask(_single(ball, 1), scene, occlusion=none)[0]
    for water_level in (150.0, 200.0):  # the water's level does not move it: the display does
        frames = np.full((1, *scene.frame_size), water_level, np.float32)
        out = draw_distractors(frames, _single(ball, 1), scene, occlusion=none, ambient=amb)
        assert np.abs(out[0][m > 0.999] - 120.0).max() < 1e-3
        assert np.array_equal(out[0][m == 0], frames[0][m == 0])
    with pytest.raises(ValueError, match="floating_ambient_ratio"):
        draw_distractors(frames, _single(ball, 1), scene, occlusion=none)


def test_ambient_share_and_mix_range_are_honoured(scene):
    # the config itself refuses the share without the agc display (next test): the section alone here
    cfg = dataclasses.replace(_on("floating"), floating_ambient_ratio=0.4, floating_ambient_mix=(0.2, 0.6))
    rng = np.random.default_rng(0)
    objs = [o for _ in range(400) for o in DistractorParams.sample(rng, cfg, scene, 3, DT).items]
    mixes = [o.ambient_mix for o in objs if o.ambient_mix is not None]
    assert len(mixes) / len(objs) == pytest.approx(0.4, abs=0.05)
    assert 0.2 <= min(mixes) and max(mixes) <= 0.6
    gains = [o.ambient_gain for o in objs if o.ambient_mix is not None]
    assert 0.5 <= min(gains) and max(gains) <= 2.0 and float(np.median(gains)) == pytest.approx(1.0, rel=0.15)
    off = DistractorParams.sample(np.random.default_rng(0), _on("floating"), scene, 3, DT)
    assert all(o.ambient_mix is None for o in off.items)


def test_ambient_floating_objects_need_the_agc_display():
    with pytest.raises(ConfigError, match="distractors.floating_ambient_ratio"):
        load_config(None, ["distractors.floating_ambient_ratio=0.5", "distractors.floating_probability=0.2"])


def test_ambient_floating_objects_in_a_sample():
    # configs/quick.yaml with every clip holding floating objects at the ambient temperature: the sample draws
    # them from the clip's display; the label, the person and the other draws are those of the contrast mode's.
    from thermalsynth_torch.dataset import ThermalSynthDataset

    from conftest import REPO

    base = ["distractors.floating_probability=1", "motion.fall_ratio=0.5", "dataset.epoch_size=4"]
    mk = [ThermalSynthDataset(load_config(REPO / "configs" / "quick.yaml", base + extra), split="train",
                              num_samples=4, return_meta=True)
          for extra in ([], ["distractors.floating_ambient_ratio=1"])]
    changed = 0
    for i in range(4):
        (xa, ya, ma), (xb, yb, mb) = mk[0].sample(i), mk[1].sample(i)
        assert ya == yb and ma["tries"] == mb["tries"] and ma["visible_px"] == mb["visible_px"]
        assert ma["distractors"]["floating"] >= 1
        assert np.isfinite(xb.numpy()).all() and 0.0 <= float(xb.min()) and float(xb.max()) <= 1.0
        changed += not np.array_equal(xa.numpy(), xb.numpy())
    assert changed >= 3
