"""On the quay: walking and running (feet planted by leg IK), standing, and the empty clip."""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .params import Motion, MotionParams, State, draw_arm, uniform, uniform_in
from .pose import JOINTS, Wiggle, arm, leg, other_side, pose_from, rot_z, spine_bend, spine_twist, yaw_facing
from .skeleton import LEG_FRACTION, SEGMENT_FRACTIONS


def leg_ik(y: float, z: float, thigh: float, shank: float) -> tuple[float, float]:
    """Sagittal two-link IK: ankle at (y forward, z up) from the hip -> (hip flexion, knee bend), rad.

    The knee points forward; an unreachable target is clamped to the reach.
    """
    d = min(max(math.hypot(y, z), 0.25 * (thigh + shank)), 0.9999 * (thigh + shank))
    interior = math.acos(max(-1.0, min(1.0, (thigh**2 + shank**2 - d * d) / (2 * thigh * shank))))
    toward = math.atan2(y, -z)
    lift = math.acos(max(-1.0, min(1.0, (thigh**2 + d * d - shank**2) / (2 * thigh * d))))
    return toward + lift, math.pi - interior


@dataclasses.dataclass(frozen=True)
class GaitStyle:
    """Ranges a gait's style is drawn from. ``duty``: stance fraction of a stride (None: from the
    speed, running); ``clearance``: ankle lift in swing, fraction of the height; arm swing
    amplitude, elbow bend, forward trunk lean and chest counter-twist amplitude, radians."""

    duty: tuple[float, float] | None
    clearance: tuple[float, float]
    arm_swing_rad: tuple[float, float]
    elbow_rad: tuple[float, float]
    lean_rad: tuple[float, float]
    twist_rad: tuple[float, float]


WALKING = GaitStyle(duty=(0.58, 0.62), clearance=(0.04, 0.06), arm_swing_rad=(0.2, 0.4), elbow_rad=(0.05, 0.35),
                    lean_rad=(0.02, 0.08), twist_rad=(0.03, 0.08))
RUNNING = GaitStyle(duty=None, clearance=(0.10, 0.17), arm_swing_rad=(0.45, 0.8), elbow_rad=(1.2, 1.6),
                    lean_rad=(0.08, 0.2), twist_rad=(0.05, 0.15))
CADENCE_JITTER = (0.97, 1.03)
"""Per-person factor on the cadence that the speed and leg length give."""


@dataclasses.dataclass(frozen=True)
class Gait:
    """Walking or running gait in the body frame, feet planted by IK.

    Each leg's stance foot moves back relative to the hip at the body's speed
    (planted; when the stride would exceed the leg's reach, the excursion is
    capped and the foot slides slightly), the swing foot swings forward on a
    cosine profile lifted by ``clearance``. Walking: the pelvis rides on the
    stance legs (compass gait, stance knees ~20 deg at mid-stance). Running:
    a spring-mass bounce in stance and a ballistic flight phase between steps.
    ``eval`` returns the pose and the body origin's height (the stance ankle
    stays at ankle height above the ground).
    """

    height: float
    speed: float
    cadence: float  # steps per second
    duty: float  # stance fraction of a stride
    clearance: float  # ankle lift in swing, m
    phase0: float  # left leg's stride phase at t = 0, [0, 1): 0 = its heel strike
    arm_amp: float
    elbow: float
    lean: float
    twist: float
    running: bool
    g: float

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, height: float, speed: float, running: bool,
               phase0: float) -> Gait:
        """A walking or running gait at ``speed`` m/s for a person ``height`` m tall."""
        # cadence grows with speed and, at a given speed, with shorter legs (Froude scaling)
        froude = math.sqrt(1.75 / height)
        if running:
            lo_v, hi_v = p.run_speed_range_m_s
            c_lo, c_hi = p.run_cadence_range_steps_s
        else:
            lo_v, hi_v = p.walk_speed_range_m_s
            c_lo, c_hi = p.walk_cadence_range_steps_s
        x = 0.5 if hi_v <= lo_v else min(max((speed - lo_v) / (hi_v - lo_v), 0.0), 1.0)
        cadence = (c_lo + (c_hi - c_lo) * x) * froude * uniform_in(rng, CADENCE_JITTER)
        style = RUNNING if running else WALKING
        if style.duty is None:
            duty = min(max(0.42 - 0.04 * (speed - 2.5), 0.28), 0.42)  # shorter stance, faster
        else:
            duty = uniform_in(rng, style.duty)
        return cls(height, speed, cadence, duty, uniform_in(rng, style.clearance) * height, phase0,
                   arm_amp=uniform_in(rng, style.arm_swing_rad), elbow=uniform_in(rng, style.elbow_rad),
                   lean=uniform_in(rng, style.lean_rad), twist=uniform_in(rng, style.twist_rad), running=running,
                   g=p.gravity_m_s2)

    @property
    def period(self) -> float:
        return 2.0 / self.cadence

    @property
    def leg(self) -> float:
        return LEG_FRACTION * self.height

    @property
    def excursion(self) -> float:
        cap = (0.9 if self.running else 0.75) * self.leg
        return min(self.speed * self.duty * self.period, cap)

    def _leg_track(self, u: float) -> tuple[bool, float, float]:
        """Stride phase -> (stance?, ankle y relative to the hip, lift) in metres."""
        e = self.excursion
        if u < self.duty:
            return True, e / 2.0 - e * u / self.duty, 0.0
        s = (u - self.duty) / (1.0 - self.duty)
        return False, -e / 2.0 + e * (1.0 - math.cos(math.pi * s)) / 2.0, self.clearance * math.sin(math.pi * s)

    def _hip_height(self, u_l: float, tracks: dict[str, tuple[bool, float, float]]) -> float:
        """Vertical hip-to-ankle distance of the stance leg(s), m."""
        reach = 0.995 * self.leg
        if not self.running:
            d = 0.985 * self.leg
            for stance, y, _ in tracks.values():
                if stance:
                    d = min(d, math.sqrt(max(reach**2 - y * y, 1e-6)))
            return d
        t_step = self.period / 2.0
        t_st = self.duty * self.period
        t_fl = max(t_step - t_st, 0.0)
        v_up = self.g * t_fl / 2.0
        bounce = v_up * t_st / math.pi  # stance compression matching the take-off speed
        d0 = math.sqrt(max((0.99 * self.leg) ** 2 - (self.excursion / 2.0) ** 2, 1e-6))
        tau = ((2.0 * u_l) % 1.0) * t_step
        if tau < t_st:
            return d0 - bounce * math.sin(math.pi * tau / t_st)
        tf = tau - t_st
        return d0 + v_up * tf - self.g * tf * tf / 2.0

    def pose(self, t: float) -> np.ndarray:
        """The pose (J, 3) at ``t`` seconds."""
        return self.eval(t)[0]

    def eval(self, t: float) -> tuple[np.ndarray, float]:
        """Pose (J, 3) and body origin height (m) at ``t`` seconds."""
        h = self.height
        thigh, shank = SEGMENT_FRACTIONS["thigh"] * h, SEGMENT_FRACTIONS["shank"] * h
        u_l = (t / self.period + self.phase0) % 1.0
        phases = {"l": u_l, "r": (u_l + 0.5) % 1.0}
        tracks = {s: self._leg_track(u) for s, u in phases.items()}
        d = self._hip_height(u_l, tracks)
        e2 = max(self.excursion / 2.0, 1e-6)
        q: dict[str, Sequence[float]] = {}
        for s, (_, y, lift) in tracks.items():
            alpha, kappa = leg_ik(y, -(d - lift), thigh, shank)
            q.update(leg(s, alpha, kappa, ankle=kappa - alpha))  # ankle keeps the foot level
            swing = max(-1.0, min(1.0, y / e2))  # +1: this foot forward
            # the arm swings against the same-side leg
            q.update(arm(s, -self.arm_amp * swing, math.radians(6.0), self.elbow
                         + 0.4 * self.arm_amp * max(0.0, -swing)))
        swing_l = max(-1.0, min(1.0, tracks["l"][1] / e2))
        q["spine"] = spine_bend(self.lean)
        q["chest"] = spine_twist(self.twist * swing_l)
        q["neck"] = spine_bend(-0.5 * self.lean)
        return pose_from(q), d - self.leg  # origin height: stance ankle at ankle height


@dataclasses.dataclass(frozen=True, eq=False)
class IdlePose:
    """Standing still: an arm variant plus slow sway and looking around; ``idle(t)`` -> pose (J, 3)."""

    variant: str
    base: np.ndarray
    sway: Wiggle

    VARIANTS = ("hang", "hang", "hips", "phone", "behind")
    """Arm variants, drawn uniformly (hanging arms twice as likely)."""
    ARMS = {
        "hang": ((-0.1, 0.15), (0.0, 0.12), (0.0, 0.3)),
        "hips": ((-0.3, 0.0), (0.5, 0.8), (1.2, 1.7)),  # hands on the hips
        "phone": ((0.4, 0.8), (0.0, 0.2), (1.4, 1.9)),  # the hand holding a phone
        "phone_free": ((-0.1, 0.1), (0.0, 0.1), (0.0, 0.3)),  # the other arm
        "behind": ((-0.6, -0.35), (0.1, 0.25), (0.6, 1.0)),  # hands behind the back
    }
    """Arm ranges of each variant, radians (see :data:`~.params.ArmRanges`)."""
    PHONE_NECK_RAD = (0.3, 0.6)
    """Looking down at the phone: neck bend, radians."""
    SWAY_RAD = {"spine": (0.02, 0.03, 0.05), "neck": (0.08, 0.05, 0.4),
                "l_shoulder": (0.05, 0.03, 0.0), "r_shoulder": (0.05, 0.03, 0.0)}
    """Sway and looking around: wiggle amplitudes per joint axis, radians."""
    SWAY_HZ = (0.05, 0.3)

    @classmethod
    def sample(cls, rng: np.random.Generator) -> IdlePose:
        variant = str(rng.choice(list(cls.VARIANTS)))
        q: dict[str, Sequence[float]] = {}
        if variant == "phone":
            s = str(rng.choice(["l", "r"]))
            q.update(draw_arm(rng, s, cls.ARMS["phone"]))
            q.update(draw_arm(rng, other_side(s), cls.ARMS["phone_free"]))
            q["neck"] = spine_bend(uniform_in(rng, cls.PHONE_NECK_RAD))
        else:
            for s in "lr":
                q.update(draw_arm(rng, s, cls.ARMS[variant]))
        return cls(variant, pose_from(q), Wiggle.sample(rng, cls.SWAY_RAD, cls.SWAY_HZ))

    def __call__(self, t: float) -> np.ndarray:
        return self.base + self.sway(t)


@dataclasses.dataclass(frozen=True)
class Empty(Motion):
    """No person: identity transforms, rest poses, ``person_present`` False."""

    person_present = False

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Empty:
        return cls()

    def state(self, t: float) -> State:
        return np.eye(3), np.zeros(3), np.zeros((len(JOINTS), 3))


def straight_path(rng: np.random.Generator, p: MotionParams, speed: float, span: float,
                  x_range: Sequence[float], max_dev_rad: float, away_only: bool) -> tuple[np.ndarray, np.ndarray]:
    """A path along the quay: position at the clip's middle (x, y) and the unit direction (x, y).

    Mostly along +/-Y, up to ``max_dev_rad`` off (towards the quay only with
    ``away_only``); the deviation and the middle are chosen so the whole clip
    stays within ``x_range`` (metres from the edge).
    """
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    dev = uniform(rng, 0.0, max_dev_rad)
    dx = math.sin(dev) * (1.0 if away_only or rng.uniform() < 0.5 else -1.0)
    travel = speed * span
    if travel > 0 and abs(dx) * travel > x_range[1] - x_range[0]:
        # a long clip would leave the range across the quay: run closer to parallel
        dx = math.copysign((x_range[1] - x_range[0]) / travel, dx)
    half = abs(dx) * travel / 2.0
    x_mid = uniform(rng, x_range[0] + half, max(x_range[1] - half, x_range[0] + half))
    y_mid = uniform_in(rng, p.quay_y_range)
    d = np.array([dx, sign * math.sqrt(max(1.0 - dx * dx, 0.0))])
    return np.array([x_mid, y_mid]), d / np.linalg.norm(d)


@dataclasses.dataclass(frozen=True, eq=False)
class Walk(Motion):
    """Walking or running in a straight line along the quay at constant speed (kinds "walk",
    "run", "walk_near_edge"); the clip's middle frame is at ``mid`` (x, y)."""

    kind: str
    speed: float
    gait: Gait
    mid: np.ndarray
    direction: np.ndarray
    yaw: float
    t_mid: float

    MAX_DEVIATION_DEG = 20.0
    """Heading off the quay's direction (either way), degrees."""
    NEAR_EDGE_MAX_DEVIATION_DEG = 2.0
    """``walk_near_edge``: heading off the edge's direction (away from the water only), degrees."""

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float, *,
               kind: str = "walk") -> Walk:
        running = kind == "run"
        speed = uniform_in(rng, p.run_speed_range_m_s if running else p.walk_speed_range_m_s)
        phase0 = uniform(rng, 0.0, 1.0)
        gait = Gait.sample(rng, p, h, speed, running, phase0)
        if kind == "walk_near_edge":
            mid, d = straight_path(rng, p, speed, span, p.near_edge_x_range_m,
                                   math.radians(cls.NEAR_EDGE_MAX_DEVIATION_DEG), True)
        else:
            mid, d = straight_path(rng, p, speed, span, p.quay_x_range_m, math.radians(cls.MAX_DEVIATION_DEG), False)
        return cls(kind, speed, gait, mid, d, yaw_facing(d), span / 2.0)

    def state(self, t: float) -> State:
        q, z = self.gait.eval(t)
        xy = self.mid + self.direction * self.speed * (t - self.t_mid)
        return rot_z(self.yaw), np.array([xy[0], xy[1], z]), q

    @property
    def info(self) -> dict[str, float | str]:
        return {"speed_m_s": self.speed, "yaw_rad": self.yaw, "cadence_steps_s": self.gait.cadence,
                "x_mid_m": float(self.mid[0]), "y_mid_m": float(self.mid[1])}


@dataclasses.dataclass(frozen=True, eq=False)
class Stand(Motion):
    """Standing somewhere on the quay, any heading, an arm variant, swaying."""

    idle: IdlePose
    x: float
    y: float
    yaw: float

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Stand:
        idle = IdlePose.sample(rng)
        x, y = uniform_in(rng, p.quay_x_range_m), uniform_in(rng, p.quay_y_range)
        return cls(idle, x, y, uniform(rng, -math.pi, math.pi))

    def state(self, t: float) -> State:
        return rot_z(self.yaw), np.array([self.x, self.y, 0.0]), self.idle(t)

    @property
    def info(self) -> dict[str, float | str]:
        return {"yaw_rad": self.yaw, "variant": self.idle.variant}
