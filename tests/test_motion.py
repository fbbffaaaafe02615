"""Procedural motions at the quay edge (thermalsynth_torch.motion): conventions, physics, rules."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from thermalsynth_torch import motion as M
from thermalsynth_torch.motion import (
    FALL_KINDS,
    IN_WATER_KINDS,
    JOINTS,
    KEYPOINTS,
    MOTION_KINDS,
    MOTION_LABELS,
    NO_FALL_KINDS,
    SIT_EDGE_HANGING_KEYPOINTS,
    MotionParams,
    com_world,
    draw_kind,
    has_left_quay,
    keypoints_world,
    min_body_z,
    quay_penetration,
    sample_motion,
    stick_figure,
)
from thermalsynth_torch.motion.pose import rot_xy

KI = {k: i for i, k in enumerate(KEYPOINTS)}
FEET = [KI[k] for k in ("l_heel", "l_toe", "r_heel", "r_toe")]
HEIGHTS = (1.0, 1.3, 1.75, 2.0)
DROPS = (1.0, 1.5, 2.0, 2.5)


def _clip(kind, seed, height=1.75, drop=1.5, n=3, batter=0.0, dt=0.04, phase=None):
    p = MotionParams(drop_m=drop, wall_batter_m=batter, frame_interval_s=dt)
    return sample_motion(kind, np.random.default_rng(seed), p, n, height, phase=phase)


def _cases(kinds, n_seeds):
    """(kind, seed, height, drop) over many seeds, heights 1.0-2.0 m and drops 1-2.5 m."""
    return [(k, s, HEIGHTS[s % len(HEIGHTS)], DROPS[(s // 2) % len(DROPS)]) for k in kinds for s in range(n_seeds)]


def _assert_rigid(m):
    assert m.dtype == np.float64 and m.shape[1:] == (4, 4)
    assert np.all(np.isfinite(m))
    r = m[:, :3, :3]
    assert np.allclose(r @ np.swapaxes(r, 1, 2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(r), 1.0, atol=1e-9)
    assert np.allclose(m[:, 3], [0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------- every kind


@pytest.mark.parametrize("kind", MOTION_KINDS)
def test_every_kind_samples_finite_rigid_clips(kind):
    for seed in range(12):
        h, drop = HEIGHTS[seed % 4], DROPS[seed // 3 % 4]
        n = (1, 3, 7)[seed % 3]
        c = _clip(kind, seed, h, drop, n=n)
        assert c.kind == kind
        assert c.n_frames == n and c.times_s.shape == (n,) and c.body_to_world.shape == (n, 4, 4)
        assert np.allclose(c.times_s, 0.04 * np.arange(n))
        _assert_rigid(c.body_to_world)
        assert len(c.poses) == n
        for q in c.poses:
            assert set(q) == set(JOINTS)
            assert all(len(v) == 3 and all(math.isfinite(x) for x in v) for v in q.values())
        assert c.person_present == (kind != "empty")
        assert c.body_height_m == h and c.drop_m == drop
        assert all(math.isfinite(v) for v in c.events.values())
        assert np.all(np.isfinite(keypoints_world(c)))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(MOTION_KINDS), seed=st.integers(0, 2**32 - 1), height=st.floats(1.0, 2.0),
       drop=st.floats(0.8, 3.0), n=st.integers(1, 6), dt=st.floats(0.01, 0.5))
def test_any_seed_height_and_drop_gives_a_rigid_clip(kind, seed, height, drop, n, dt):
    c = _clip(kind, seed, height, drop, n=n, dt=dt)
    _assert_rigid(c.body_to_world)
    assert np.all(np.isfinite(keypoints_world(c)))


def test_labels_and_kind_groups():
    assert FALL_KINDS == ("trip_topple", "slip_backwards", "jump_feet_first", "dive_head_first", "stumble_sideways")
    assert NO_FALL_KINDS == ("empty", "walk", "run", "stand", "sit_edge", "lean_over", "walk_near_edge")
    assert IN_WATER_KINDS == ("swim",)
    assert MOTION_KINDS == FALL_KINDS + NO_FALL_KINDS + IN_WATER_KINDS and len(set(MOTION_KINDS)) == 13
    assert set(M.BUILDERS) == set(MOTION_KINDS)
    assert {MOTION_LABELS[k] for k in FALL_KINDS} == {1}
    assert {MOTION_LABELS[k] for k in NO_FALL_KINDS} == {0}
    assert MOTION_LABELS["swim"] == 2 and M.LABEL_NAMES[2] == "in_water"


def test_same_seed_same_clip_and_other_seed_other_clip():
    for kind in MOTION_KINDS:
        a, b = _clip(kind, 7, n=5), _clip(kind, 7, n=5)
        assert np.array_equal(a.body_to_world, b.body_to_world) and np.array_equal(a.times_s, b.times_s)
        assert a.poses == b.poses and a.events == b.events and a.info == b.info and a.phase == b.phase
        if kind != "empty":
            assert not np.array_equal(a.body_to_world, _clip(kind, 8, n=5).body_to_world)


def test_only_the_given_generator_is_used():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    for kind in MOTION_KINDS:
        _clip(kind, 1)
    draw_kind(np.random.default_rng(0), False, FALL_KINDS, NO_FALL_KINDS, 0.2)
    assert np.array_equal(np.random.get_state()[1], before)


# --------------------------------------------------------------------------- falls


@pytest.mark.parametrize("kind,seed,height,drop", _cases(FALL_KINDS, 8))
def test_fall_crosses_the_edge_and_ends_floating(kind, seed, height, drop):
    c = _clip(kind, seed, height, drop, n=150, dt=0.04, phase="full")  # 6 s from before the onset
    com = com_world(c)
    assert com[0, 0] > 0.0 and com[0, 2] > 0.0  # starts on the quay
    # beyond the edge AND below the quay level in the same frame, from some frame after the
    # feet leave the quay on: once off, the body never comes back over the quay
    off = (com[:, 0] < 0) & (com[:, 2] < 0)
    assert off.any() and has_left_quay(c)
    first = int(np.argmax(off))
    assert c.times_s[first] >= c.events["t_leave_quay"] - 1e-9
    assert off[first:].all()
    assert np.array_equal(M.off_quay(c), off)
    # after the splash: deep water, away from the wall, head out, not sinking or flying off
    assert com[-1, 0] < -0.2
    assert -drop - 0.45 * height < com[-1, 2] < -drop - 0.15 * height
    assert keypoints_world(c)[-1, KI["head_top"], 2] > -drop
    assert np.abs(np.diff(com[-25:], axis=0)).max() < 0.05  # settled (< 1.25 m/s)


@pytest.mark.parametrize("kind,seed,height,drop", _cases(FALL_KINDS, 6))
def test_fall_flight_is_ballistic(kind, seed, height, drop):
    dt, g = 0.02, 9.81
    c = _clip(kind, seed, height, drop, n=100, dt=dt, phase="full")
    ev = c.events
    fly = (c.times_s > ev["t_leave_quay"]) & (c.times_s < ev["t_com_entry"])
    idx = np.flatnonzero(fly)
    assert len(idx) >= 8, "a 1-2.5 m drop gives at least ~0.2 s of flight"
    com = com_world(c)[idx]
    d2 = com[2:] - 2 * com[1:-1] + com[:-2]
    assert np.allclose(d2[:, 2], -g * dt * dt, atol=1e-9)  # z = z0 + vz t - g t^2 / 2
    assert np.allclose(d2[:, :2], 0.0, atol=1e-9)  # no horizontal force in the air
    # and the body keeps spinning at one rate (constant angular velocity)
    r = c.body_to_world[idx, :3, :3]
    steps = M.matrix_to_rotvec(r[1:] @ np.swapaxes(r[:-1], 1, 2))
    assert np.allclose(steps, steps[0], atol=1e-9)


@pytest.mark.parametrize("kind", FALL_KINDS)
def test_fall_events_are_ordered(kind):
    for seed in range(10):
        ev = _clip(kind, seed, HEIGHTS[seed % 4], DROPS[seed % 4], n=3).events
        assert ev["t_onset"] <= ev["t_leave_quay"] < ev["t_com_entry"]
        assert ev["t_onset"] <= ev["t_cross_edge"] <= ev["t_com_entry"]
        assert ev["t_leave_quay"] - 0.3 <= ev["t_water_contact"] <= ev["t_com_entry"]


@pytest.mark.parametrize("kind", FALL_KINDS)
def test_fall_phase_places_a_frame_in_that_phase(kind):
    for seed in range(8):
        for n in (1, 3):
            c = _clip(kind, seed, n=n, phase="start")
            ev, t = c.events, c.times_s
            assert c.phase == "start" and np.any((t >= ev["t_onset"] - 1e-9) & (t <= ev["t_leave_quay"] + 1e-9))
            c = _clip(kind, seed, n=n, phase="mid_air")
            ev, t = c.events, c.times_s
            assert np.any((t >= ev["t_leave_quay"] - 1e-9) & (t <= ev["t_water_contact"] + 1e-9))
            c = _clip(kind, seed, n=n, phase="splash", drop=2.0)
            ev, t = c.events, c.times_s
            assert np.any(t >= ev["t_water_contact"] - 1e-9)
            assert min_body_z(c).min() < -2.0 + 1e-6  # the body is in the water


def test_fall_phase_mix_follows_the_weights():
    p = MotionParams(fall_phase_weights=(0.0, 1.0, 0.0))
    rng = np.random.default_rng(0)
    assert {sample_motion("trip_topple", rng, p).phase for _ in range(10)} == {"mid_air"}
    p = MotionParams(fall_phase_weights=(1.0, 1.0, 1.0, 1.0))
    rng = np.random.default_rng(0)
    assert {sample_motion("jump_feet_first", rng, p).phase for _ in range(40)} == set(M.FALL_PHASES)


@pytest.mark.parametrize("kind,seed,height,drop", _cases(FALL_KINDS, 6))
def test_feet_on_the_quay_until_they_leave_it(kind, seed, height, drop):
    c = _clip(kind, seed, height, drop, n=80, dt=0.02, phase="full")
    kp = keypoints_world(c)
    before = c.times_s < c.events["t_leave_quay"] - 1e-6
    assert before.any()
    feet = kp[before][:, FEET]
    # at every frame some foot point rests on the quay surface (Z = 0, X >= 0): the toe,
    # heels or foot the body turns about, or both feet while standing and squatting; the
    # contact is dragged to the edge by the release and may overhang it by a few cm then
    on_quay = (np.abs(feet[..., 2]) < 0.01) & (feet[..., 0] > -0.08)
    assert on_quay.any(axis=1).all()
    # before the onset nothing stands beyond the edge (a swinging foot may pass over it)
    first = kp[c.times_s <= c.events["t_onset"] + 1e-9][:, FEET]
    assert np.all(first[..., 0][first[..., 2] < 0.01] >= 0.0)


@pytest.mark.parametrize("kind,seed,height,drop", _cases(MOTION_KINDS, 4))
@pytest.mark.parametrize("batter", [0.0, 0.2])
def test_no_limb_goes_through_the_quay(kind, seed, height, drop, batter):
    phase = "full" if kind in FALL_KINDS else None
    c = _clip(kind, seed, height, drop, n=120, dt=0.04, batter=batter * drop, phase=phase)
    assert quay_penetration(c).max() < 0.03


def test_dive_enters_head_first_and_jump_feet_first():
    for seed in range(10):
        for kind, head_first in (("dive_head_first", True), ("jump_feet_first", False)):
            c = _clip(kind, seed, drop=2.0, n=200, dt=0.02, phase="full")
            i = int(np.searchsorted(c.times_s, c.events["t_water_contact"]))
            kp = keypoints_world(c)[i]
            head, feet = kp[KI["head_top"], 2], kp[FEET, 2].min()
            assert (head < feet) == head_first, (kind, seed, head, feet)


def test_topples_rotate_the_right_way_before_release():
    # trip: forward over the toes (head towards the water); slip: backwards (face to the sky)
    for seed in range(6):
        for kind, sign in (("trip_topple", -1.0), ("slip_backwards", -1.0)):
            c = _clip(kind, seed, n=60, dt=0.02, phase="full")
            kp = keypoints_world(c)
            i = int(np.searchsorted(c.times_s, c.events["t_leave_quay"])) - 1
            j = int(np.searchsorted(c.times_s, c.events["t_onset"]))
            head_dx = kp[i, KI["head_top"], 0] - kp[j, KI["head_top"], 0]
            assert sign * head_dx > 0.2, (kind, seed, head_dx)  # the head went out over the water
            fwd = c.body_to_world[i, :3, 1]  # the person's facing direction
            facing_water = fwd[0] < 0
            assert facing_water == (kind == "trip_topple")


# --------------------------------------------------------------------------- no-fall kinds


@pytest.mark.parametrize("kind,seed,height,drop", _cases([k for k in NO_FALL_KINDS if k != "empty"], 8))
def test_no_fall_bodies_stay_at_quay_level(kind, seed, height, drop):
    c = _clip(kind, seed, height, drop, n=40, dt=0.1)
    kp = keypoints_world(c)
    assert not has_left_quay(c)
    hang = np.zeros(len(KEYPOINTS), dtype=bool)
    if kind == "sit_edge":
        hang[[KI[k] for k in SIT_EDGE_HANGING_KEYPOINTS]] = True
        legs = kp[:, hang]
        low = legs[..., 2] < -0.05
        assert low.any()  # the legs do hang over the edge
        assert np.all(legs[..., 0][low] < 0.0)  # over the water, in front of the wall
        assert legs[..., 2].min() > -drop  # never in the water
    assert kp[:, ~hang, 2].min() >= -0.05


@pytest.mark.parametrize("kind", ["walk", "stand", "lean_over", "walk_near_edge"])
def test_feet_stand_on_the_quay(kind):
    for seed in range(8):
        c = _clip(kind, seed, HEIGHTS[seed % 4], n=30, dt=0.05)
        feet = keypoints_world(c)[:, FEET]
        assert np.allclose(feet[..., 2].min(axis=1), 0.0, atol=0.01)
        assert feet[..., 0].min() >= 0.0


@pytest.mark.parametrize("kind,lo,hi", [("walk", 1.0, 1.8), ("run", 2.5, 5.0), ("walk_near_edge", 1.0, 1.8)])
def test_walking_speed_matches_displacement(kind, lo, hi):
    speeds = []
    for seed in range(10):
        c = _clip(kind, seed, HEIGHTS[seed % 4], n=26, dt=0.1)
        o = c.body_to_world[:, :3, 3]
        d = o[-1, :2] - o[0, :2]
        v = np.linalg.norm(d) / (c.times_s[-1] - c.times_s[0])
        assert v == pytest.approx(c.info["speed_m_s"], rel=1e-9)
        assert lo <= v <= hi
        speeds.append(v)
        u = d / np.linalg.norm(d)
        fwd = c.body_to_world[:, :2, 1]  # facing direction in the world, horizontal
        assert np.allclose(fwd @ u, 1.0, atol=1e-9)  # faces where it goes
        assert abs(u[1]) > math.cos(math.radians(20.5))  # along the quay
    assert max(speeds) - min(speeds) > 0.2 * (hi - lo)  # speed varies


def test_cadence_is_tied_to_speed():
    walk = [_clip("walk", s) for s in range(30)]
    run = [_clip("run", s) for s in range(30)]
    for c in walk:
        assert 1.8 * 0.97 <= c.info["cadence_steps_s"] <= 2.0 * 1.03
    for c in run:
        assert 2.8 * 0.97 <= c.info["cadence_steps_s"] <= 3.2 * 1.03
    v = np.array([c.info["speed_m_s"] for c in walk])
    f = np.array([c.info["cadence_steps_s"] for c in walk])
    assert np.corrcoef(v, f)[0, 1] > 0.8


def test_gait_swings_the_legs():
    c = _clip("walk", 3, n=21, dt=0.05)  # one second: about one stride
    kp = keypoints_world(c)
    rot = c.body_to_world[:, :3, :3]
    rel = np.einsum("tji,tj->ti", rot, kp[:, KI["l_ankle"]] - kp[:, KI["l_hip"]])  # body frame
    assert np.ptp(rel[:, 1]) > 0.3  # the ankle swings > 30 cm fore-aft relative to the hip
    lift = kp[:, KI["l_ankle"], 2] - kp[:, KI["l_ankle"], 2].min()
    assert lift.max() > 0.04


def test_walk_near_edge_is_near_the_edge():
    p = MotionParams()
    for seed in range(10):
        c = _clip("walk_near_edge", seed, n=20, dt=0.1)
        x = c.body_to_world[:, 0, 3]
        assert np.all((x >= p.near_edge_x_range_m[0] - 1e-9) & (x <= p.near_edge_x_range_m[1] + 1e-9))


def test_sit_edge_sits_on_the_edge():
    for seed in range(10):
        h = HEIGHTS[seed % 4]
        c = _clip("sit_edge", seed, h, n=5)
        kp = keypoints_world(c)
        pelvis, knees = kp[:, KI["pelvis"]], kp[:, [KI["l_knee"], KI["r_knee"]]]
        assert np.allclose(pelvis[:, 2], 0.05 * h)  # hips on the stone
        assert np.all((pelvis[:, 0] > 0) & (pelvis[:, 0] < 0.35 * 0.245 * h + 1e-9))
        assert np.all(knees[..., 0] < 0)  # thighs over the edge
        assert not has_left_quay(c)


def test_sit_edge_tucks_its_legs_over_a_low_wall():
    for seed in range(10):
        c = _clip("sit_edge", seed, 2.0, drop=0.5, n=20, dt=0.1)
        assert min_body_z(c).min() > -0.5
    with pytest.raises(ValueError, match="sit_edge"):
        _clip("sit_edge", 0, 2.0, drop=0.03)


def test_lean_over_bends_over_the_water():
    for seed in range(10):
        c = _clip("lean_over", seed, n=5)
        kp = keypoints_world(c)
        toes = kp[:, [KI["l_toe"], KI["r_toe"]], 0]
        assert np.all((toes >= 0.0) & (toes < 0.5))  # feet at the edge
        assert np.all(kp[:, KI["head_top"], 0] < toes.min(axis=1) - 0.1)  # head out over the water
        assert np.all(kp[:, KI["head_top"], 2] > 0.3)


def test_empty_has_no_person():
    c = _clip("empty", 0, n=3)
    assert not c.person_present and MOTION_LABELS[c.kind] == 0 and not has_left_quay(c)
    assert np.array_equal(c.body_to_world, np.broadcast_to(np.eye(4), (3, 4, 4)))


def test_swim_is_in_the_water_with_the_head_out():
    for seed in range(10):
        drop = DROPS[seed % 4]
        c = _clip("swim", seed, HEIGHTS[seed % 4], drop, n=20, dt=0.1)
        kp = keypoints_world(c)
        assert MOTION_LABELS[c.kind] == 2 and has_left_quay(c)
        assert np.all(com_world(c)[:, 2] < -drop)
        assert np.all(kp[:, KI["head_top"], 2] > -drop)
        assert np.all(kp[..., 0] < 0)


# --------------------------------------------------------------------------- geometry helpers


def _placed(com_positions, height=1.75, drop=2.0, batter=0.0):
    """A clip of standing rest poses whose COM sits at ``com_positions`` (T, 3)."""
    com = np.asarray(com_positions, dtype=np.float64)
    m = np.broadcast_to(np.eye(4), (len(com), 4, 4)).copy()
    m[:, :3, 3] = com - [0.0, 0.0, 0.55 * height]
    return M.MotionClip("stand", np.arange(len(com)) * 0.04, m, [M.rest_pose()] * len(com), {}, height, 0.04,
                        drop, batter)


def test_quay_penetration_follows_the_battered_wall():
    # feet 1 m below the edge, ~0.5 m out: clear of a vertical wall, the right foot inside a wall
    # whose foot lies 1 m out at the water line (2 m down)
    com = [[-0.5, 0.0, -1.0 + 0.55 * 1.75]]
    assert quay_penetration(_placed(com, batter=0.0)).max() == 0.0
    # the right foot, 0.055 H to the right (+X) of the origin, is 0.055 H inside the face (X = -0.5 there)
    assert quay_penetration(_placed(com, batter=1.0)).max() == pytest.approx(0.055 * 1.75, abs=1e-9)
    assert quay_penetration(_placed(com, batter=1.0)).max() > 0.05
    assert quay_penetration(_placed([[-0.5, 0.0, -4.0 + 0.55 * 1.75]], batter=1.0)).max() == 0.0  # under water


def test_has_left_quay_needs_beyond_the_edge_and_below_the_quay_level():
    assert not has_left_quay(_placed([[1.0, 0.0, 0.9], [-0.5, 0.0, 0.3]]))  # over the water, above the quay
    assert not has_left_quay(_placed([[0.5, 0.0, -0.2]]))  # below the quay level but on the quay side
    assert has_left_quay(_placed([[1.0, 0.0, 0.9], [-0.3, 0.0, -0.1]]))
    assert list(M.off_quay(_placed([[1.0, 0.0, 0.9], [-0.3, 0.0, -0.1]]))) == [False, True]
    assert quay_penetration(_placed([[0.5, 0.0, -0.2]])).max() > 0.1  # its feet are in the stone


def test_com_and_lowest_point_helpers():
    c = _clip("stand", 2, 1.6, n=4)
    assert np.allclose(com_world(c)[:, 2], 0.55 * 1.6)
    assert np.allclose(min_body_z(c), 0.0, atol=1e-9)
    assert np.allclose(com_world(c, 2.0)[:, 2], 1.1)  # the height can be overridden
    c = _clip("trip_topple", 2, n=3, phase="splash", drop=2.0)
    assert has_left_quay(c) and np.all(M.off_quay(c) == ((com_world(c)[:, 0] < 0) & (com_world(c)[:, 2] < 0)))


# --------------------------------------------------------------------------- stick figure and conventions


def _moved(pose, key, h=1.75):
    return stick_figure(pose, h)[key] - stick_figure({}, h)[key]


def test_rest_stick_figure():
    h = 1.8
    kp = stick_figure(M.rest_pose(), h)
    pts = np.stack(list(kp.values()))
    assert pts[:, 2].min() == pytest.approx(0.0, abs=1e-12)  # feet on the floor
    assert kp["head_top"][2] == pytest.approx(h)
    mid = (kp["l_ankle"] + kp["r_ankle"]) / 2
    assert mid[:2] == pytest.approx([0.0, 0.0])  # origin midway between the feet
    assert kp["l_hand"][0] < 0 < kp["r_hand"][0]  # +X is the right side
    assert kp["l_toe"][1] > kp["l_heel"][1]  # facing +Y
    assert kp["pelvis"][2] == pytest.approx(0.53 * h) and kp["neck"][2] > kp["l_shoulder"][2] - 0.05
    leg = np.linalg.norm(kp["l_hip"] - kp["l_knee"]) + np.linalg.norm(kp["l_knee"] - kp["l_ankle"])
    assert leg + kp["l_ankle"][2] == pytest.approx(0.53 * h)


def test_sign_conventions_on_the_stick_figure():
    a = 0.6
    d = _moved({"l_hip": M.hip_flex(a)}, "l_toe")
    assert d[1] > 0.2 and d[2] > 0  # foot forward and up
    assert np.allclose(_moved({"l_hip": M.hip_flex(a)}, "r_toe"), 0)  # the other leg stays
    d = _moved({"l_knee": M.knee_bend(a)}, "l_ankle")
    assert d[1] < -0.2 and d[2] > 0  # foot backward and up
    d = _moved({"spine": M.spine_bend(a)}, "head_top")
    assert d[1] > 0.3 and d[2] < 0  # head forward
    d = _moved({"neck": M.spine_bend(a)}, "head_top")
    assert d[1] > 0.05
    for side, sign in (("l", -1), ("r", 1)):
        d = _moved({f"{side}_shoulder": M.shoulder_abduct(a, side)}, f"{side}_hand")
        assert sign * d[0] > 0.2 and d[2] > 0  # left hand to -X, right hand to +X, both up
        d = _moved({f"{side}_shoulder": M.shoulder_flex(a)}, f"{side}_hand")
        assert d[1] > 0.2 and d[2] > 0
        d = _moved({f"{side}_elbow": M.elbow_bend(a)}, f"{side}_hand")
        assert d[1] > 0.1 and d[2] > 0
        d = _moved({f"{side}_hip": M.hip_abduct(a, side)}, f"{side}_ankle")
        assert sign * d[0] > 0.2
    assert _moved({"l_ankle": M.ankle_flex(a)}, "l_toe")[2] > 0.03  # toes up
    assert _moved({"spine": M.spine_side_bend(a)}, "head_top")[0] > 0.3  # to the right
    assert _moved({"spine": M.spine_twist(a)}, "r_shoulder")[1] > 0.05  # chest turns left
    assert M.shoulder_abduct(a, "left") == M.shoulder_abduct(a, "l") == (0.0, a, 0.0)
    assert M.shoulder_abduct(a, "R") == (0.0, -a, 0.0)
    with pytest.raises(ValueError, match="side"):
        M.shoulder_abduct(a, "middle")


def test_elbow_bends_about_the_raised_arm():
    # the chain composes: with the arm raised out sideways the elbow still bends the forearm forward
    q = {"l_shoulder": M.shoulder_abduct(math.pi / 2, "l"), "l_elbow": M.elbow_bend(1.0)}
    kp, kp0 = stick_figure(q, 1.75), stick_figure({"l_shoulder": q["l_shoulder"]}, 1.75)
    assert kp["l_hand"][1] - kp0["l_hand"][1] > 0.15
    assert np.allclose(kp["l_elbow"], kp0["l_elbow"])


def _fk_one_joint_at_a_time(pose_arr, h):
    """Reference forward kinematics: one pose, joint by joint down the chain, each
    global rotation the parent's times the local one (no grouping by level)."""
    from thermalsynth_torch.motion import skeleton as sk

    pts = {k: sk.REST_KEYPOINTS[i] * h for i, k in enumerate(sk.KEYPOINTS)}
    rest = {k: sk.REST_KEYPOINTS[i] * h for i, k in enumerate(sk.KEYPOINTS)}
    glob = {}
    for joint, parent, pivot, carried in sk._CHAIN:
        local = M.rotvec_to_matrix(pose_arr[JOINTS.index(joint)])
        glob[joint] = local if parent is None else glob[parent] @ local
        for c in carried:
            pts[c] = pts[pivot] + glob[joint] @ (rest[c] - rest[pivot])
    return np.stack([pts[k] for k in sk.KEYPOINTS])


def test_forward_kinematics_matches_the_joint_by_joint_chain():
    # the kinematics runs a level of the tree at a time; the reference walks it joint by joint
    from thermalsynth_torch.motion.skeleton import forward_kinematics

    rng = np.random.default_rng(5)
    poses = rng.normal(0.0, 0.8, (6, 4, len(JOINTS), 3))
    got = forward_kinematics(poses, 1.62)
    assert got.shape == (6, 4, len(M.KEYPOINTS), 3)
    for idx in np.ndindex(6, 4):
        want = _fk_one_joint_at_a_time(poses[idx], 1.62)
        np.testing.assert_allclose(got[idx], want, atol=1e-12)
        np.testing.assert_allclose(forward_kinematics(poses[idx], 1.62), want, atol=1e-12)  # unbatched


def test_helpers_match_the_body_model():
    people = pytest.importorskip("thermalsynth_torch.people")
    assert tuple(people.JOINTS) == JOINTS
    assert people.ARM_HANG_DEG == M.ARM_HANG_DEG and people.ELBOW_REST_DEG == M.ELBOW_REST_DEG
    for name in ("hip_flex", "knee_bend", "shoulder_flex", "elbow_bend", "spine_bend"):
        assert getattr(people, name)(0.7) == getattr(M, name)(0.7)
    for side in ("l", "r"):
        assert people.shoulder_abduct(0.7, side) == M.shoulder_abduct(0.7, side)


def test_rotation_helpers():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(200, 3))
    v *= (rng.uniform(0, math.pi - 1e-3, 200) / np.linalg.norm(v, axis=1))[:, None]
    r = M.rotvec_to_matrix(v)
    assert np.allclose(M.matrix_to_rotvec(r), v, atol=1e-8)
    near_pi = np.array([[math.pi, 0, 0], [0, 0, math.pi], [math.pi / math.sqrt(2), math.pi / math.sqrt(2), 0]])
    assert np.allclose(M.rotvec_to_matrix(M.matrix_to_rotvec(M.rotvec_to_matrix(near_pi))),
                       M.rotvec_to_matrix(near_pi), atol=1e-9)
    a, b = (0.3, -0.2, 0.5), (0.0, 1.1, -0.4)
    assert np.allclose(M.rotvec_to_matrix(M.compose(a, b)), M.rotvec_to_matrix(a) @ M.rotvec_to_matrix(b))
    for ax, ay in rng.uniform(-3.1, 3.1, (100, 2)):
        assert np.allclose(M.rotvec_to_matrix(rot_xy(ax, ay)),
                           M.rotvec_to_matrix((ax, 0, 0)) @ M.rotvec_to_matrix((0, ay, 0)), atol=1e-9)
    assert M.yaw_facing((0, 1)) == 0.0
    r = M.rotvec_to_matrix((0, 0, M.yaw_facing((-1, 0))))
    assert np.allclose(r @ [0, 1, 0], [-1, 0, 0])  # facing the water


# --------------------------------------------------------------------------- sampling kinds and errors


def test_draw_kind_groups_and_empty_share():
    quay = tuple(k for k in NO_FALL_KINDS if k != "empty")
    rng = np.random.default_rng(0)
    falls = [draw_kind(rng, True, FALL_KINDS, quay, 0.2) for _ in range(2000)]
    assert set(falls) == set(FALL_KINDS)
    counts = np.array([falls.count(k) for k in FALL_KINDS])
    assert np.all(np.abs(counts / 2000 - 1 / len(FALL_KINDS)) < 0.04)  # uniform; 4 sigma is 0.036
    no_falls = [draw_kind(rng, False, FALL_KINDS, quay, 0.2) for _ in range(2000)]
    assert set(no_falls) == set(quay) | {"empty"}
    assert abs(no_falls.count("empty") / 2000 - 0.2) < 0.036  # 4 sigma of a binomial share
    assert "empty" not in {draw_kind(rng, False, FALL_KINDS, quay, 0.0) for _ in range(300)}
    assert {draw_kind(rng, False, FALL_KINDS, quay, 1.0) for _ in range(50)} == {"empty"}
    assert {draw_kind(rng, False, FALL_KINDS, (), 0.0) for _ in range(50)} == {"empty"}
    assert {draw_kind(rng, False, FALL_KINDS, ("walk",), 0.0) for _ in range(50)} == {"walk"}
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    assert ([draw_kind(a, i % 2 == 0, FALL_KINDS, quay, 0.2) for i in range(40)]
            == [draw_kind(b, i % 2 == 0, FALL_KINDS, quay, 0.2) for i in range(40)])


def test_unknown_kind_names_it_and_lists_the_known_ones():
    with pytest.raises(ValueError) as err:
        sample_motion("moonwalk", np.random.default_rng(0))
    msg = str(err.value)
    assert "moonwalk" in msg and all(k in msg for k in MOTION_KINDS)


@pytest.mark.parametrize("n", [0, -1, 2.5, True, "3"])
def test_bad_frame_count(n):
    with pytest.raises(ValueError, match="n_frames"):
        sample_motion("walk", np.random.default_rng(0), MotionParams(), n)


@pytest.mark.parametrize("field,value", [("frame_interval_s", 0.0), ("frame_interval_s", -0.04),
                                         ("frame_interval_s", float("nan")), ("drop_m", 0.0), ("drop_m", -1.5),
                                         ("gravity_m_s2", 0.0), ("wall_batter_m", -0.1),
                                         ("walk_speed_range_m_s", (1.8, 1.0)), ("fall_phase_weights", (0, 0, 0)),
                                         ("frame_interval_range_s", (0.0, 0.1))])
def test_bad_params(field, value):
    with pytest.raises(ValueError, match=field):
        MotionParams(**{field: value})


def test_other_bad_arguments():
    rng = np.random.default_rng(0)
    for h in (0.0, -1.0, 3.0, float("nan")):
        with pytest.raises(ValueError, match="body_height_m"):
            sample_motion("walk", rng, None, 3, h)
    with pytest.raises(ValueError, match="phase"):
        sample_motion("trip_topple", rng, None, 3, phase="landing")
    with pytest.raises(TypeError, match="MotionParams"):
        sample_motion("walk", rng, {"drop_m": 2.0})
    with pytest.raises(ValueError, match="joint"):
        stick_figure({"tail": (0, 0, 0)}, 1.7)
    with pytest.raises(ValueError, match="joint"):
        stick_figure({"l_knee": (0, 0)}, 1.7)


def test_frame_interval_range_draws_the_spacing():
    p = MotionParams(frame_interval_range_s=(1 / 30, 0.2))
    dts = []
    for seed in range(20):
        c = sample_motion("walk", np.random.default_rng(seed), p, 3)
        assert 1 / 30 <= c.frame_interval_s <= 0.2
        assert np.allclose(np.diff(c.times_s), c.frame_interval_s)
        dts.append(c.frame_interval_s)
    assert np.ptp(dts) > 0.05
    assert sample_motion("walk", np.random.default_rng(0)).frame_interval_s == MotionParams().frame_interval_s


# --------------------------------------------------------------------------- configuration and builders


def test_from_config_reaches_the_motion():
    from thermalsynth_torch.config import load_config

    cfg = load_config(None)
    p = MotionParams.from_config(cfg.motion, cfg.scene)
    assert p.drop_m == cfg.scene.drop_m and p.wall_batter_m == cfg.scene.wall_batter_m
    assert p.quay_y_range == tuple(cfg.scene.quay_y_range) and p.frame_interval_s == cfg.motion.frame_interval_s
    # the defaults of both trees agree, so the default config gives the default parameters
    assert MotionParams.from_config(cfg.motion) == MotionParams()
    assert MotionParams.from_config(cfg.motion, fall_phase_weights=(0.0, 1.0, 0.0)).fall_phase_weights == (0, 1, 0)
    cfg = load_config(None, ["motion.walk_speed_range_m_s=[0.5, 0.5]", "motion.dive_entry_pitch_range_deg=[120, 120]",
                             "motion.float_depth_range=[0.4, 0.4]", "motion.jump_entry_pitch_range_deg=[-5, -5]",
                             "scene.drop_m=1.8"])
    p = MotionParams.from_config(cfg.motion, cfg.scene)
    assert p.drop_m == 1.8 and p.walk_speed_range_m_s == (0.5, 0.5)
    walk = sample_motion("walk", np.random.default_rng(0), p, 3)
    assert walk.info["speed_m_s"] == 0.5 and walk.drop_m == 1.8
    dive = sample_motion("dive_head_first", np.random.default_rng(0), p, 3)
    assert dive.info["entry_pitch_rad"] == pytest.approx(math.radians(120.0))
    jump = sample_motion("jump_feet_first", np.random.default_rng(0), p, 3)
    assert jump.info["entry_pitch_rad"] == pytest.approx(math.radians(-5.0))
    # floating: the COM settles 0.4 H under the surface (plus a bob of at most 0.025 H)
    c = sample_motion("trip_topple", np.random.default_rng(3), p, 200, phase="full")
    assert com_world(c)[-1, 2] == pytest.approx(-1.8 - 0.4 * 1.75, abs=0.03 * 1.75)


def test_config_ranges_are_checked_like_the_params():
    from thermalsynth_torch.config import ConfigError, load_config

    with pytest.raises(ConfigError, match="walk_speed_range_m_s"):
        load_config(None, ["motion.walk_speed_range_m_s=[1.8, 1.0]"])
    with pytest.raises(ConfigError, match="float_depth_range"):
        load_config(None, ["motion.float_depth_range=[0.2, 0.9]"])
    # every range the configuration passes on has the bounds MotionParams checks
    import dataclasses

    from thermalsynth_torch.config import MotionConfig

    shared = [f for f in dataclasses.fields(MotionConfig) if f.name in M.params.SPAN_BOUNDS]
    assert len(shared) >= 8
    for f in shared:
        assert (f.metadata["ge"], f.metadata["le"]) == M.params.SPAN_BOUNDS[f.name], f.name


@pytest.mark.parametrize("kind", MOTION_KINDS)
def test_builder_sample_draws_and_state_evaluates(kind):
    p, h, span = MotionParams(wall_batter_m=0.3), 1.6, 0.08
    a = M.BUILDERS[kind](np.random.default_rng(5), p, h, span)
    rng = np.random.default_rng(5)
    b = M.BUILDERS[kind](rng, p, h, span)
    after = rng.bit_generator.state
    # same seed -> the same parameters (compared through what they evaluate to)
    assert a.events == b.events and a.info == b.info and a.person_present == b.person_present
    times = np.array([-0.3, 0.0, 0.04, 0.5, 1.0, 2.5])
    ma, qa = a.states(times)
    mb, qb = b.states(times)
    assert np.array_equal(ma, mb) and np.array_equal(qa, qb)
    assert ma.shape == (6, 4, 4) and qa.shape == (6, len(JOINTS), 3)
    assert np.all(np.isfinite(ma)) and np.all(np.isfinite(qa))
    # state draws nothing and does not depend on the order of the times
    assert rng.bit_generator.state == after
    mr, qr = a.states(times[::-1])
    assert np.array_equal(mr[::-1], ma) and np.array_equal(qr[::-1], qa)
    r, o, q = a.state(0.04)
    assert np.array_equal(r, ma[2, :3, :3]) and np.array_equal(o, ma[2, :3, 3]) and np.array_equal(q, qa[2])


def test_builder_dataclasses_are_frozen():
    import dataclasses

    walk = M.BUILDERS["walk"](np.random.default_rng(0), MotionParams(), 1.75, 0.08)
    with pytest.raises(dataclasses.FrozenInstanceError):
        walk.speed = 3.0
    fall = M.BUILDERS["trip_topple"](np.random.default_rng(0), MotionParams(), 1.75, 0.08)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fall.t_leave = 0.0
    assert fall.events["t_leave_quay"] == fall.t_leave


def test_lazy_events_find_once_shared_by_views_and_shift_like_floats():
    import copy
    import pickle

    from thermalsynth_torch.motion.params import LazyEvents, shift_events

    calls = []

    def find():
        calls.append(1)
        return 2.5

    ev = LazyEvents({"a": np.float64(1.25), "c": 7.0}, {"b": find}, ("a", "b", "c"))
    view = ev.shifted(0.75)
    assert ev["a"] == 1.25 and view["c"] == 6.25 and calls == []  # known times find nothing
    assert view["b"] == 1.75 and calls == [1]
    assert ev["b"] == 2.5 and dict(view) == {"a": 0.5, "b": 1.75, "c": 6.25} and calls == [1]  # found once
    assert list(ev) == ["a", "b", "c"] and len(ev) == 3 and ev == {"a": 1.25, "b": 2.5, "c": 7.0}
    assert type(view["a"]) is float and view["a"] == float(np.float64(1.25) - 0.75)
    assert shift_events({"a": np.float64(1.25)}, 0.75) == {"a": 0.5}
    lazy = LazyEvents({}, {"x": lambda: 3.0}, ("x",)).shifted(1.0)
    for copied in (pickle.loads(pickle.dumps(lazy)), copy.deepcopy(lazy)):  # a closure does not pickle: the times do
        assert type(copied) is dict and copied == {"x": 2.0}
    with pytest.raises(KeyError):
        ev["d"]
    nan_view = LazyEvents({}, {"x": lambda: math.nan}, ("x",)).shifted(1.0)
    assert nan_view["x"] is nan_view["x"] and nan_view == nan_view  # one NaN object, as a dict holds
    tries = []

    def flaky():
        tries.append(1)
        if len(tries) == 1:
            raise RuntimeError("first try fails")
        return 4.0

    ev2 = LazyEvents({}, {"y": flaky}, ("y",))
    with pytest.raises(RuntimeError):
        ev2["y"]
    assert ev2["y"] == 4.0 and dict(ev2) == {"y": 4.0}  # a finder that raised is not lost
    with pytest.raises(ValueError, match="already shifted"):
        view.shifted(1.0)
    with pytest.raises(ValueError, match="each event once"):
        LazyEvents({"z": 0.0}, {"b": find}, ("a", "b"))


@pytest.mark.parametrize("kind", FALL_KINDS)
def test_fall_contact_and_crossing_are_searched_only_when_read(kind, monkeypatch):
    from thermalsynth_torch.motion import flight

    searches = []
    bisect = flight.bisect_first
    monkeypatch.setattr(flight, "bisect_first", lambda *a, **k: searches.append(1) or bisect(*a, **k))
    for seed in range(4):
        searches.clear()
        # an after-entry window is placed from the COM's entry alone: no bisection while sampling
        c = _clip(kind, seed, phase="after_entry")
        assert searches == []
        lazy = dict(c.events)
        assert len(searches) >= 1  # the water contact is bisected when read (and a topple's edge crossing)
        # the times found late are those found at once: same seed, read right after building
        p = MotionParams(drop_m=1.5, frame_interval_s=0.04, after_entry_motion=True)
        rng = np.random.default_rng(seed)
        fall = M.BUILDERS[kind](rng, p, 1.75, 0.08)
        t0 = c.source.events["t_com_entry"] - c.events["t_com_entry"]
        assert fall.events["t_water_contact"] - t0 == pytest.approx(lazy["t_water_contact"], abs=1e-12)
        assert math.isnan(lazy["t_cross_edge"]) == math.isnan(fall.events["t_cross_edge"])


def test_pose_frames_read_as_the_dicts_and_give_the_motion_array_unchanged():
    from thermalsynth_torch.motion.pose import PoseFrames, array_to_pose, pose_arrays, pose_to_array

    c = _clip("trip_topple", 3, phase="mid_air")
    assert isinstance(c.poses, PoseFrames) and len(c.poses) == 3
    dicts = [array_to_pose(q) for q in c.poses.arrays]
    assert c.poses == dicts and dicts == list(c.poses) and c.poses[1] == dicts[1] and c.poses[1:] == dicts[1:]
    # the dicts' round trip is exact, so skinning and kinematics may take the array itself
    assert np.array_equal(pose_arrays(dicts), c.poses.arrays)
    assert np.array_equal(np.stack([pose_to_array(q) for q in c.poses]), pose_arrays(c.poses))
    assert pose_arrays(c.poses) is c.poses.arrays and not c.poses.arrays.flags.writeable
    assert c.poses != [dicts[0]] and PoseFrames(c.poses.arrays) == c.poses
    with pytest.raises(ValueError, match="rotation vectors, got shape"):
        PoseFrames(np.zeros((2, 3)))
    bad = c.poses.arrays.copy()
    bad[1, 4, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        PoseFrames(bad)


def test_doctests():
    import doctest

    from thermalsynth_torch.motion import pose, skeleton

    for mod in (M, pose, skeleton):
        result = doctest.testmod(mod)
        assert result.attempted > 0 and result.failed == 0, mod.__name__
