"""At the quay edge and in the water without falling: leaning over, sitting on the edge,
swimming (and the treading-water pose the falls end in)."""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .geometry import wall_x
from .params import Motion, MotionParams, State, draw_arm, uniform, uniform_in
from .pose import (
    JOINT_INDEX,
    Wiggle,
    arm,
    compose,
    leg,
    pose_from,
    rot_x,
    rot_z,
    shoulder_abduct,
    shoulder_flex,
    spine_bend,
    yaw_facing,
)
from .skeleton import (
    HIP_FRACTION,
    KEYPOINT_INDEX,
    SEGMENT_FRACTIONS,
    com_body,
    forward_kinematics,
    ground_origin,
)

SIT_EDGE_HANGING_KEYPOINTS: tuple[str, ...] = tuple(
    f"{s}_{k}" for s in ("l", "r") for k in ("knee", "ankle", "heel", "toe")
)
"""Keypoints of a ``sit_edge`` body that may hang below the quay level (over the water)."""


def facing_water_yaw(rng: np.random.Generator, max_dev_deg: float) -> float:
    """Yaw facing the water (-X), up to ``max_dev_deg`` degrees either way (one draw)."""
    a = math.radians(uniform(rng, -max_dev_deg, max_dev_deg))
    return yaw_facing((-math.cos(a), math.sin(a)))


@dataclasses.dataclass(frozen=True, eq=False)
class Lean(Motion):
    """``lean_over``: toes at the edge, bent forward at the hips (and spine) over the water,
    slowly rocking. Angles in radians; ``gap`` (m) from the edge to the toes."""

    height: float
    yaw: float
    hinge: float
    spine: float
    chest: float
    knee: float
    rock_amp: float
    rock_hz: float
    rock_phase: float
    variant: str
    point_side: str
    neck: float
    gap: float
    y: float
    wiggle: Wiggle

    MAX_YAW_DEG = 40.0
    """Heading off square to the edge, either way, degrees."""
    HINGE_RAD = (0.3, 0.95)
    """Hip hinge: the pelvis pitched forward, thighs vertical."""
    SPINE_RAD, CHEST_RAD = (0.0, 0.35), (0.0, 0.25)
    MAX_LEAN_RAD = 1.45
    """Hinge + spine + chest are scaled down to at most this (~83 deg of trunk lean)."""
    KNEE_RAD = (0.0, 0.35)
    ROCK_RAD, ROCK_HZ = (0.0, 0.08), (0.1, 0.4)
    """Rocking of the hinge: amplitude (rad) and frequency (Hz)."""
    VARIANTS = ("hang", "knees", "point")
    """Arms hanging plumb, hands on the knees, or one arm pointing at the water."""
    NECK_RAD = (-0.2, 0.4)
    TOE_CLEARANCE_M = 0.02
    """Added to the drawn edge gap: the toes stay on the stone."""
    WIGGLE_RAD = {"neck": (0.05, 0.05, 0.3), "l_shoulder": (0.08, 0.05, 0.0), "r_shoulder": (0.08, 0.05, 0.0)}
    WIGGLE_HZ = (0.1, 0.5)

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Lean:
        yaw = facing_water_yaw(rng, cls.MAX_YAW_DEG)
        hinge, spine, chest = uniform_in(rng, cls.HINGE_RAD), uniform_in(rng, cls.SPINE_RAD), uniform_in(
            rng, cls.CHEST_RAD)
        total = hinge + spine + chest
        if total > cls.MAX_LEAN_RAD:
            k = cls.MAX_LEAN_RAD / total
            hinge, spine, chest = hinge * k, spine * k, chest * k
        knee = uniform_in(rng, cls.KNEE_RAD)
        amp, f, ph = uniform_in(rng, cls.ROCK_RAD), uniform_in(rng, cls.ROCK_HZ), uniform(rng, 0.0, 2 * math.pi)
        variant = str(rng.choice(list(cls.VARIANTS)))
        point_side = str(rng.choice(["l", "r"]))
        neck = uniform_in(rng, cls.NECK_RAD)
        gap = uniform_in(rng, p.edge_gap_range_m) + cls.TOE_CLEARANCE_M
        y = uniform_in(rng, p.quay_y_range)
        wiggle = Wiggle.sample(rng, cls.WIGGLE_RAD, cls.WIGGLE_HZ)
        return cls(h, yaw, hinge, spine, chest, knee, amp, f, ph, variant, point_side, neck, gap, y, wiggle)

    def state(self, t: float) -> State:
        hinge = self.hinge + self.rock_amp * math.sin(2 * math.pi * self.rock_hz * t + self.rock_phase)
        lean = hinge + self.spine + self.chest
        knee = self.knee
        q: dict[str, Sequence[float]] = {}
        for s in "lr":
            q.update(leg(s, hinge + knee / 2.0, knee, ankle=knee / 2.0))  # thighs lean knee/2, feet flat
            if self.variant == "hang":
                q.update(arm(s, lean + 0.05, 0.08, 0.2))  # arms hang plumb
            elif self.variant == "knees":
                q.update(arm(s, lean - 0.45, 0.15, 0.25))
            else:
                raise_ = lean + (0.9 if s == self.point_side else 0.0)
                q.update(arm(s, raise_, 0.1, 0.15))
        q["spine"], q["chest"], q["neck"] = spine_bend(self.spine), spine_bend(self.chest), spine_bend(self.neck)
        pose = pose_from(q) + self.wiggle(t)
        rot = rot_z(self.yaw) @ rot_x(-hinge)
        # toes (the pair's midpoint) at the gap from the edge, both toes on the quay
        lateral = SEGMENT_FRACTIONS["hip_half_width"] * self.height * abs(math.cos(self.yaw))
        origin = ground_origin(rot, pose, self.height, ("l_toe", "r_toe"), (self.gap + lateral, self.y))
        return rot, origin, pose

    @property
    def info(self) -> dict[str, float | str]:
        return {"yaw_rad": self.yaw, "lean_rad": self.hinge + self.spine + self.chest, "variant": self.variant,
                "gap_m": self.gap}


@dataclasses.dataclass(frozen=True, eq=False)
class Sit(Motion):
    """``sit_edge``: sitting on the edge stone facing the water, thighs over the edge, shins
    hanging and kicking. Legs that would reach the water or the (battered) wall are tucked
    forward (``tuck`` < 1 scales the knee bend); angles in radians."""

    height: float
    yaw: float
    origin: np.ndarray
    hip_flex: float
    slump: float
    neck: float
    knees: tuple[float, float]
    kick_amp: float
    kick_hz: float
    kick_phase: tuple[float, float]
    variant: str
    arms: dict
    wiggle: Wiggle
    back: float
    tuck: float = 1.0

    MAX_YAW_DEG = 25.0
    SEAT_FRACTION = 0.05
    """Hip joints above the seat (the stone), fraction of the height."""
    BACK_THIGHS = (0.1, 0.3)
    """Pelvis set back from the edge, thigh lengths: knees and hanging shins clear the wall."""
    HIP_FLEX_JITTER_RAD = (-0.1, 0.1)
    """Hip flexion around pi/2 (thighs horizontal)."""
    SLUMP_RAD, NECK_RAD = (0.1, 0.45), (0.0, 0.5)
    KNEE_RAD = (1.1, 1.6)
    KICK_RAD, KICK_HZ = (0.0, 0.35), (0.3, 1.0)
    KNEE_BACK_RAD = 0.15
    """Shins no more than ~9 deg back towards the wall."""
    VARIANTS = ("lap", "lap", "behind")
    """Hands on the thighs, or leaning back on the hands."""
    LAP_ARMS = ((0.2, 0.5), (0.05, 0.2), (1.0, 1.4))
    BACK_SLUMP_RAD = -0.05
    """Trunk bend when leaning back on the hands."""
    FOOT_WATER_CLEARANCE_M = 0.15
    """Feet at least this far (or 0.3 drop, if less) above the water."""
    WIGGLE_HZ = (0.1, 0.4)

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Sit:
        yaw = facing_water_yaw(rng, cls.MAX_YAW_DEG)
        rot = rot_z(yaw)
        thigh = SEGMENT_FRACTIONS["thigh"] * h
        seat = cls.SEAT_FRACTION * h
        back = uniform_in(rng, cls.BACK_THIGHS) * thigh
        hip_flex0 = math.pi / 2 + uniform_in(rng, cls.HIP_FLEX_JITTER_RAD)
        slump, neck = uniform_in(rng, cls.SLUMP_RAD), uniform_in(rng, cls.NECK_RAD)
        knees = (uniform_in(rng, cls.KNEE_RAD), uniform_in(rng, cls.KNEE_RAD))
        kick_amp = uniform_in(rng, cls.KICK_RAD)
        kick_f, kick_ph = uniform_in(rng, cls.KICK_HZ), (uniform(rng, 0, 2 * math.pi), uniform(rng, 0, 2 * math.pi))
        variant = str(rng.choice(list(cls.VARIANTS)))
        arm_q: dict[str, Sequence[float]] = {}
        for s in "lr":
            if variant == "lap":
                arm_q.update(draw_arm(rng, s, cls.LAP_ARMS))
            else:  # leaning back on the hands, arms extended behind (solved below)
                arm_q.update(arm(s, -0.6, 0.25, 0.0))
        y = uniform_in(rng, p.quay_y_range)
        origin = np.array([back, y, seat]) - rot @ np.array([0.0, 0.0, HIP_FRACTION * h])
        wiggle = Wiggle.sample(rng, {"neck": (0.05, 0.05, 0.3),
                                     "spine": (0.03, 0.02, 0.03) if variant == "lap" else (0, 0, 0)}, cls.WIGGLE_HZ)
        sit = cls(h, yaw, origin, hip_flex0, slump if variant == "lap" else cls.BACK_SLUMP_RAD, neck, knees,
                  kick_amp, kick_f, kick_ph, variant, arm_q, wiggle, back)
        hang = np.array([KEYPOINT_INDEX[k] for k in SIT_EDGE_HANGING_KEYPOINTS])
        low = -p.drop_m + min(cls.FOOT_WATER_CLEARANCE_M, 0.3 * p.drop_m)

        def legs_clear(tuck: float) -> bool:
            """The most bent knees of the kick keep the feet above the water and off the wall."""
            kp = forward_kinematics(sit.pose_at(0.0, tuck, max(knees) + kick_amp), h)[hang] @ rot.T + origin
            return bool(kp[:, 2].min() >= low and np.all(kp[:, 0] <= wall_x(kp[:, 2], p.drop_m, p.wall_batter_m)
                                                         - 0.03))

        tuck = 1.0
        if not legs_clear(1.0):
            if not legs_clear(0.0):
                raise ValueError(f"sit_edge: drop_m={p.drop_m}, wall_batter_m={p.wall_batter_m} leave no room "
                                 f"for legs hanging over the edge")
            lo, hi = 0.0, 1.0
            for _ in range(20):
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if legs_clear(mid) else (lo, mid)
            tuck = lo
        sit = dataclasses.replace(sit, tuck=tuck)
        if variant == "behind":
            # hands on the stone: the arm swing back is solved so the hand tips are just above Z = 0
            def hand_z(ext: float) -> float:
                q = sit.pose_at(0.0, tuck)
                for s in "lr":
                    q[JOINT_INDEX[f"{s}_shoulder"]] = compose(shoulder_flex(-ext), shoulder_abduct(0.25, s))
                return float(forward_kinematics(q, h)[KEYPOINT_INDEX["l_hand"], 2] + origin[2])

            lo, hi = 0.0, 1.5
            for _ in range(30):
                mid = (lo + hi) / 2
                lo, hi = (mid, hi) if hand_z(mid) < 0.03 else (lo, mid)
            arm_q = dict(arm_q)
            for s in "lr":
                arm_q[f"{s}_shoulder"] = compose(shoulder_flex(-hi), shoulder_abduct(0.25, s))
            sit = dataclasses.replace(sit, arms=arm_q)
        return sit

    def pose_at(self, t: float, tuck: float, knee_fixed: float | None = None) -> np.ndarray:
        """The pose at ``t`` with the knee bend scaled by ``tuck`` (``knee_fixed``: both knees at
        that bend instead of kicking)."""
        q: dict[str, Sequence[float]] = dict(self.arms)
        for i, s in enumerate("lr"):
            k = self.knees[i] + self.kick_amp * math.sin(2 * math.pi * self.kick_hz * t + self.kick_phase[i]) \
                if knee_fixed is None else knee_fixed
            q.update(leg(s, self.hip_flex, min(max(k, 0.5), self.hip_flex + self.KNEE_BACK_RAD) * tuck, ankle=-0.3))
        q["spine"], q["neck"] = spine_bend(self.slump), spine_bend(self.neck)
        return pose_from(q) + self.wiggle(t)

    def state(self, t: float) -> State:
        return rot_z(self.yaw), self.origin, self.pose_at(t, self.tuck)

    @property
    def info(self) -> dict[str, float | str]:
        return {"yaw_rad": self.yaw, "variant": self.variant, "tuck": self.tuck, "back_m": self.back}


@dataclasses.dataclass(frozen=True, eq=False)
class TreadPose:
    """Treading water: arms sweeping out at water level, legs cycling; ``tread(t)`` -> pose (J, 3)."""

    base: np.ndarray
    wiggle: Wiggle

    ARMS = ((0.3, 0.7), (0.8, 1.3), (0.5, 1.1))
    HIP_RAD, KNEE_RAD = (0.3, 0.6), (0.6, 1.1)
    SPINE_RAD, NECK_RAD = (0.0, 0.2), (-0.3, 0.0)
    WIGGLE_RAD = {"l_shoulder": (0.2, 0.3, 0.0), "r_shoulder": (0.2, 0.3, 0.0),
                  "l_elbow": (0.3, 0.0, 0.0), "r_elbow": (0.3, 0.0, 0.0),
                  "l_hip": (0.3, 0.05, 0.0), "r_hip": (0.3, 0.05, 0.0),
                  "l_knee": (0.4, 0.0, 0.0), "r_knee": (0.4, 0.0, 0.0)}
    WIGGLE_HZ = (0.6, 1.3)

    @classmethod
    def sample(cls, rng: np.random.Generator) -> TreadPose:
        return cls.draw(rng, cls.ARMS, cls.HIP_RAD, cls.KNEE_RAD, -0.3, cls.SPINE_RAD, cls.NECK_RAD, cls.WIGGLE_RAD,
                        cls.WIGGLE_HZ)

    @classmethod
    def draw(cls, rng: np.random.Generator, arms, hip_rad, knee_rad, ankle_rad: float, spine_rad, neck_rad,
             wiggle_rad, wiggle_hz) -> TreadPose:
        """A pose in the water from these ranges (radians; ``arms`` as :func:`~.params.draw_arm`
        takes them), drawn arm and leg per side, then spine, neck and the wiggle."""
        q: dict[str, Sequence[float]] = {}
        for s in "lr":
            q.update(draw_arm(rng, s, arms))
            q.update(leg(s, uniform_in(rng, hip_rad), uniform_in(rng, knee_rad), ankle=ankle_rad))
        q["spine"] = spine_bend(uniform_in(rng, spine_rad))
        q["neck"] = spine_bend(uniform_in(rng, neck_rad))
        return cls(pose_from(q), Wiggle.sample(rng, wiggle_rad, wiggle_hz))

    def __call__(self, t: float) -> np.ndarray:
        return self.base + self.wiggle(t)


@dataclasses.dataclass(frozen=True, eq=False)
class Swim(Motion):
    """``swim``: already in the water, away from the wall: treading water or a head-up
    breaststroke along the quay (``velocity``, m/s), bobbing; the clip's middle has the COM at
    ``com0``."""

    height: float
    variant: str
    yaw: float
    pitch: float
    depth: float
    com0: np.ndarray
    velocity: np.ndarray
    bob_amp: float
    bob_hz: float
    bob_phase: float
    tread: TreadPose | None
    stroke_hz: float
    stroke_phase: float
    t_mid: float

    VARIANTS = ("tread", "swim")
    WALL_CLEARANCE_HEIGHTS = 0.8
    """The COM at least this many heights beyond the wall's foot: the arms clear the wall."""
    BOB_FRACTION, BOB_HZ = (0.01, 0.025), (0.4, 1.0)
    """Bobbing amplitude (fraction of the height) and frequency (Hz)."""
    TREAD_PITCH_RAD = (-0.1, 0.3)
    STROKE_DEPTH_FRACTION = (0.08, 0.14)
    """Breaststroke: COM depth under the surface, fraction of the height (head up)."""
    STROKE_PITCH_RAD = (1.0, 1.25)
    """Breaststroke: body pitched forward from upright."""
    STROKE_HZ = (0.6, 1.0)

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Swim:
        variant = str(rng.choice(list(cls.VARIANTS)))
        x = min(uniform_in(rng, p.swim_x_range_m), -p.wall_batter_m - cls.WALL_CLEARANCE_HEIGHTS * h)
        y = uniform_in(rng, p.quay_y_range)
        bob_a, bob_f = uniform_in(rng, cls.BOB_FRACTION) * h, uniform_in(rng, cls.BOB_HZ)
        bob_ph = uniform(rng, 0, 2 * math.pi)
        tread, stroke_f, stroke_ph = None, 0.0, 0.0
        if variant == "tread":
            depth = uniform_in(rng, p.float_depth_range) * h
            yaw = uniform(rng, -math.pi, math.pi)
            pitch = uniform_in(rng, cls.TREAD_PITCH_RAD)
            vel = np.zeros(3)
            tread = TreadPose.sample(rng)
        else:
            depth = uniform_in(rng, cls.STROKE_DEPTH_FRACTION) * h
            sign = 1.0 if rng.uniform() < 0.5 else -1.0
            yaw = yaw_facing((0.0, sign))
            pitch = uniform_in(rng, cls.STROKE_PITCH_RAD)
            vel = np.array([0.0, sign * uniform_in(rng, p.swim_speed_range_m_s), 0.0])
            stroke_f, stroke_ph = uniform_in(rng, cls.STROKE_HZ), uniform(rng, 0, 2 * math.pi)
        com0 = np.array([x, y, -p.drop_m - depth])
        return cls(h, variant, yaw, pitch, depth, com0, vel, bob_a, bob_f, bob_ph, tread, stroke_f, stroke_ph,
                   span / 2.0)

    def pose(self, t: float) -> np.ndarray:
        if self.tread is not None:
            return self.tread(t)
        c = math.sin(2 * math.pi * self.stroke_hz * t + self.stroke_phase)
        q: dict[str, Sequence[float]] = {"neck": spine_bend(-0.9)}  # head up out of the water
        for s in "lr":
            q.update(arm(s, 2.2 + 0.5 * c, 0.6 + 0.4 * c, 0.6 - 0.5 * c))
            q.update(leg(s, 0.5 + 0.4 * c, 1.2 + 0.8 * c, ankle=0.3, abduct=0.3 + 0.2 * c))
        return pose_from(q)

    def state(self, t: float) -> State:
        # upright and turned (tread) or pitched forward (breaststroke) about the body's X axis
        rot = rot_z(self.yaw) @ rot_x(-self.pitch)
        com = self.com0 + self.velocity * (t - self.t_mid)
        com[2] += self.bob_amp * math.sin(2 * math.pi * self.bob_hz * t + self.bob_phase)
        return rot, com - rot @ com_body(self.height), self.pose(t)

    @property
    def info(self) -> dict[str, float | str]:
        return {"variant": self.variant, "yaw_rad": self.yaw, "depth_m": self.depth}
