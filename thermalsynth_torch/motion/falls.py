"""The fall kinds' onsets: trip, slip and stumble (topples over the edge), jumps and dives.

* ``trip_topple``: walks towards the edge (up to 45 deg off square); at the
  onset the stance foot's toe is at the edge, the other foot steps forward into
  the void and the body topples forward over the caught toe;
* ``slip_backwards``: stands with the back to the water, heels at the edge; the
  heels slip off and the body falls backwards about them;
* ``jump_feet_first`` / ``dive_head_first``: stands facing the water, squats
  and pushes off the planted toes (take-off ``MotionParams.jump_speed_range_m_s``,
  scaled down for children by sqrt(H / 1.75 m); elevation
  ``jump_elevation_range_deg`` / ``dive_elevation_range_deg``), then enters
  feet first (pitch ``jump_entry_pitch_range_deg``) or head first
  (``dive_entry_pitch_range_deg``);
* ``stumble_sideways``: walks along the edge, staggers and rolls sideways over
  the water-side foot into the water.

Topples: the body turns about the toe / heels / foot at the edge as a rigid
inverted pendulum from the walking, slipping or staggering momentum, and is
released when the contact would have to pull (heels of a backward slip hold on
until 57-83 deg); the contact is dragged to the very edge by then. Jumps: the
COM follows a prescribed squat and push that ends at the take-off velocity,
the legs solved by IK with the toes planted. Each kind's ``sample`` draws the
onset and returns the whole :class:`~.flight.Fall` (onset, flight, water).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from .flight import Ballistic, Fall
from .gait import Gait, IdlePose, leg_ik
from .params import MotionParams, draw_arm, uniform, uniform_in
from .pose import (
    JOINT_INDEX,
    Wiggle,
    ankle_flex,
    arm,
    array_to_pose,
    blend,
    hip_flex,
    knee_bend,
    leg,
    other_side,
    pose_from,
    rot_x,
    rot_z,
    rotvec_to_matrix,
    smoothstep,
    spine_bend,
    spine_side_bend,
    yaw_facing,
)
from .quayside import facing_water_yaw
from .skeleton import KEYPOINT_INDEX, LEG_FRACTION, REST_KEYPOINTS, SEGMENT_FRACTIONS, com_body, forward_kinematics

_KI = KEYPOINT_INDEX

# --------------------------------------------------------------------------- toppling over an edge


@dataclasses.dataclass(frozen=True, eq=False)
class ToppleProfile:
    """Inverted pendulum about a ground contact: pitch angle theta(tau) on a grid (cubic Hermite)."""

    t: np.ndarray
    theta: np.ndarray
    rate: np.ndarray

    @classmethod
    def solve(cls, length: float, phi0: float, omega0: float, g: float, phi_r: float) -> ToppleProfile:
        """Rigid inverted pendulum of ``length`` (contact -> COM, m) from angle ``phi0`` (rad from
        the vertical, < 0: COM still behind the contact) at ``omega0`` rad/s until ``phi_r``."""
        phi = np.linspace(phi0, phi_r, 240)
        rate = np.sqrt(np.maximum(omega0**2 + 2.0 * g / length * (math.cos(phi0) - np.cos(phi)), 1e-8))
        inv = 1.0 / rate
        t = np.concatenate([[0.0], np.cumsum(np.diff(phi) * 0.5 * (inv[1:] + inv[:-1]))])
        return cls(t, phi - phi0, rate)

    def __call__(self, tau: float) -> float:
        if tau <= 0.0:
            return 0.0
        if tau >= self.t[-1]:
            return float(self.theta[-1] + self.rate[-1] * (tau - self.t[-1]))
        i = int(np.searchsorted(self.t, tau) - 1)
        i = min(max(i, 0), len(self.t) - 2)
        dt = self.t[i + 1] - self.t[i]
        s = (tau - self.t[i]) / dt
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return float(h00 * self.theta[i] + h10 * dt * self.rate[i] + h01 * self.theta[i + 1]
                     + h11 * dt * self.rate[i + 1])


@dataclasses.dataclass(frozen=True, eq=False)
class OnsetBlend:
    """Pose that follows ``before(t)`` before t = 0, then blends (from its pose at t = 0, over
    ``duration`` s) into ``base`` plus wiggles that start from zero."""

    before: Callable[[float], np.ndarray]
    frozen: np.ndarray
    base: np.ndarray
    wiggle: Wiggle
    duration: float

    @classmethod
    def create(cls, before: Callable[[float], np.ndarray], base: np.ndarray, wiggle: Wiggle,
               duration: float) -> OnsetBlend:
        return cls(before, before(0.0), base, wiggle, duration)

    def __call__(self, t: float) -> np.ndarray:
        if t <= 0.0:
            return self.before(t)
        return blend(self.frozen, self.base + self.wiggle(t) - self.wiggle(0.0), smoothstep(t / self.duration))


@dataclasses.dataclass(frozen=True, eq=False)
class Approach:
    """Where the body is before the onset: walking straight at ``speed`` along ``direction`` (with
    ``gait``'s bounce), the origin at ``origin_xy`` at t = 0, or standing still (``gait`` None)."""

    rot: np.ndarray
    origin_xy: np.ndarray
    direction: np.ndarray
    speed: float
    gait: Gait | None
    origin_z: float = 0.0

    def place(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self.gait is None:
            return self.rot, np.array([self.origin_xy[0], self.origin_xy[1], self.origin_z])
        _, z = self.gait.eval(t)
        xy = self.origin_xy + self.direction * self.speed * t
        return self.rot, np.array([xy[0], xy[1], z])


@dataclasses.dataclass(frozen=True, eq=False)
class Topple:
    """A topple about a contact on the quay (toe, heels or outer foot edge): the onset of a
    trip, slip or stumble.

    ``axis_body``: the body axis the topple turns about (unit, right-hand rule,
    positive theta tips the body over the edge); the contact is the mean of the
    body-frame keypoints ``pivot_kps``; ``p0_world``: where it is at the onset
    (t = 0), dragged towards the edge at ``to_edge`` m/s until the release
    ``t_leave``; it may slide (a stagger) at ``slide_vel`` decaying with
    ``slide_tau``.
    """

    height: float
    approach: Approach
    pose_core: OnsetBlend
    rot_yaw: np.ndarray
    axis_body: np.ndarray
    pivot_kps: tuple[str, ...]
    p0_world: np.ndarray
    profile: ToppleProfile
    t_leave: float
    to_edge: float
    slide_vel: np.ndarray
    slide_tau: float

    RELEASE_JITTER = (0.9, 1.2)
    """Factor on the angle where the contact would have to pull (the release)."""

    def pivot_body(self, q: np.ndarray) -> np.ndarray:
        return forward_kinematics(q, self.height)[[_KI[k] for k in self.pivot_kps]].mean(axis=0)

    @classmethod
    def fall(cls, rng: np.random.Generator, p: MotionParams, h: float, *, approach: Approach,
             pose_core: OnsetBlend, axis_body: np.ndarray, pivot_kps: tuple[str, ...], p0_world: np.ndarray,
             omega0: float, slide_vel: np.ndarray, slide_tau: float, info: dict[str, float | str],
             release_range: tuple[float, float] | None = None, contact_kps: Sequence[str] = (),
             slide_off: bool = False) -> Fall:
        """The topple from ``omega0`` rad/s, then flight and water.

        The contact is released when the pendulum's centripetal need exceeds
        gravity's radial pull (the contact would have to pull), with some
        jitter, or at an angle drawn from ``release_range`` (rad from the
        vertical). ``contact_kps``: the foot keypoints on the stone (the
        outermost is dragged to the edge, all of them with ``slide_off``).
        """
        g = p.gravity_m_s2
        cb = com_body(h)
        rot_yaw = approach.rot
        tip = np.cross(axis_body, [0.0, 0.0, 1.0])
        onset = cls(h, approach, pose_core, rot_yaw, axis_body, pivot_kps, p0_world, None, 0.0, 0.0, slide_vel,
                    slide_tau)
        r = cb - onset.pivot_body(pose_core(0.0))
        along, up = float(r @ tip), float(r @ np.array([0.0, 0.0, 1.0]))
        length = math.hypot(along, up)
        phi0 = math.atan2(along, up)
        # enough initial spin to carry the COM over the contact (the trip/slip/stagger impulse)
        need = 2.0 * g / length * max(1.0 - math.cos(phi0), 0.0) if phi0 < 0 else 0.0
        omega0 = max(omega0, math.sqrt(1.3 * need) if need > 0 else 0.0, 0.3)
        cos_r = (length * omega0**2 / g + 2.0 * math.cos(phi0)) / 3.0
        phi_r = math.acos(min(max(cos_r, -1.0), 1.0)) * uniform_in(rng, cls.RELEASE_JITTER)
        phi_r = min(max(phi_r, max(phi0, 0.0) + 0.25), 1.3)
        if release_range is not None:  # a contact that holds on (heels over the edge stone) longer
            phi_r = uniform_in(rng, release_range)
        prof = ToppleProfile.solve(length, phi0, omega0, g, phi_r)
        t_leave = float(prof.t[-1])
        # the loaded foot is dragged over the stone to the edge itself by the release (a foot let go
        # of behind the edge would drop through the corner): its outermost point (or, with
        # ``slide_off``, all of it: the heels slip off) ends at X = 0
        q0 = pose_core(0.0)
        kp0 = forward_kinematics(q0, h)[[_KI[k] for k in contact_kps]] - onset.pivot_body(q0)
        xs = float(p0_world[0]) + (rot_yaw @ kp0.T)[0]
        to_edge = max(float(xs.max() if slide_off else xs.min()) + 0.002, 0.0) / t_leave
        onset = dataclasses.replace(onset, profile=prof, t_leave=t_leave, to_edge=to_edge)
        info = dict(info)
        info.update({"topple_length_m": length, "phi0_rad": phi0, "omega0_rad_s": omega0, "phi_release_rad": phi_r})
        return Fall.build(rng, p, h, t_leave=t_leave, onset=onset, info=info)

    def contact(self, t: float) -> np.ndarray:
        t = max(t, 0.0)
        c = self.p0_world + np.array([-self.to_edge * min(t, self.t_leave), 0.0, 0.0])
        if self.slide_tau <= 0:
            return c
        return c + self.slide_vel * self.slide_tau * (1.0 - math.exp(-t / self.slide_tau))

    def pose(self, t: float) -> np.ndarray:
        return self.pose_core(t)

    def place(self, t: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if t < 0.0:
            return self.approach.place(t)
        rot = self.rot_yaw @ rotvec_to_matrix(self.axis_body * self.profile(t))
        return rot, self.contact(t) - rot @ self.pivot_body(q)


class TripTopple:
    """``trip_topple``: walks to the edge, the toe catches on it and the body topples forward into
    the water. Angles in radians unless named ``_DEG``."""

    MAX_HEADING_DEG = 45.0
    """Walking towards the edge up to this far off square, either way."""
    EDGE_GAP_SCALE = 0.5
    """The caught toe's gap from the edge: this times the drawn ``edge_gap_range_m``."""
    TOE_PLANTAR_RAD = (0.2, 0.6)
    """The caught foot's ankle extends by this."""
    STEP_HIP_RAD, STEP_KNEE_RAD, STEP_ANKLE_RAD, STEP_ABDUCT_RAD = (0.9, 1.5), (0.4, 1.1), (0.0, 0.3), (0.0, 0.2)
    """The other leg steps forward past the caught foot, into the void."""
    ARMS = ((0.8, 2.3), (0.1, 0.6), (0.1, 0.7))
    """Arms thrown forward to catch the fall."""
    SPINE_RAD, CHEST_RAD, NECK_UP_RAD = (-0.15, 0.3), (-0.1, 0.2), (0.0, 0.4)
    WIGGLE_RAD = {"l_shoulder": (0.35, 0.3, 0.1), "r_shoulder": (0.35, 0.3, 0.1), "l_elbow": (0.3, 0, 0),
                  "r_elbow": (0.3, 0, 0), "spine": (0.06, 0.04, 0.05)}
    WIGGLE_HZ = (1.2, 3.0)
    ONSET_S = (0.15, 0.3)
    """From the walking pose to the falling one, seconds."""
    SPIN_GAIN = (1.0, 1.4)
    """The caught toe turns the walking momentum into spin: omega0 = gain * speed / lever."""

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Fall:
        speed = uniform_in(rng, p.walk_speed_range_m_s)
        lead = str(rng.choice(["l", "r"]))
        # at the onset the lead foot is at mid-stance with its toe at the edge: the other foot
        # swings forward into the void and the body carries on over the caught toe
        gait = Gait.sample(rng, p, h, speed, False, 0.0)
        u_mid = gait.duty / 2.0
        gait = dataclasses.replace(gait, phase0=u_mid if lead == "l" else (u_mid - 0.5) % 1.0)
        alpha = math.radians(uniform(rng, -cls.MAX_HEADING_DEG, cls.MAX_HEADING_DEG))
        direction = np.array([-math.cos(alpha), math.sin(alpha)])
        yaw = yaw_facing(direction)
        rot_yaw = rot_z(yaw)
        toe = f"{lead}_toe"
        p0 = np.array([uniform_in(rng, p.edge_gap_range_m) * cls.EDGE_GAP_SCALE, uniform_in(rng, p.quay_y_range),
                       0.0])
        q_on, z_on = gait.eval(0.0)
        toe_on = rot_yaw @ forward_kinematics(q_on, h)[_KI[toe]]
        approach = Approach(rot_yaw, p0[:2] - toe_on[:2], direction, speed, gait)
        trail = other_side(lead)
        q = {k: tuple(v) for k, v in array_to_pose(q_on).items()}
        q[f"{lead}_ankle"] = tuple(np.add(q[f"{lead}_ankle"], ankle_flex(-uniform_in(rng, cls.TOE_PLANTAR_RAD))))
        q.update(leg(trail, uniform_in(rng, cls.STEP_HIP_RAD), uniform_in(rng, cls.STEP_KNEE_RAD),
                     ankle=uniform_in(rng, cls.STEP_ANKLE_RAD), abduct=uniform_in(rng, cls.STEP_ABDUCT_RAD)))
        for s in "lr":
            q.update(draw_arm(rng, s, cls.ARMS))
        q["spine"] = spine_bend(uniform_in(rng, cls.SPINE_RAD))
        q["chest"] = spine_bend(uniform_in(rng, cls.CHEST_RAD))
        q["neck"] = spine_bend(-uniform_in(rng, cls.NECK_UP_RAD))
        base = pose_from(q)
        wiggle = Wiggle.sample(rng, cls.WIGGLE_RAD, cls.WIGGLE_HZ)
        pose_core = OnsetBlend.create(gait.pose, base, wiggle, uniform_in(rng, cls.ONSET_S))
        gain = uniform_in(rng, cls.SPIN_GAIN)
        r_len = float(np.linalg.norm(com_body(h) - forward_kinematics(q_on, h)[_KI[toe]]))
        info = {"speed_m_s": speed, "yaw_rad": yaw, "lead": lead, "z_onset_m": z_on}
        return Topple.fall(rng, p, h, approach=approach, pose_core=pose_core, axis_body=np.array([-1.0, 0.0, 0.0]),
                           pivot_kps=(toe,), p0_world=p0, omega0=gain * speed / r_len, slide_vel=np.zeros(3),
                           slide_tau=0.0, info=info, contact_kps=(toe,))


class SlipBackwards:
    """``slip_backwards``: stands with the back to the water at the edge; the heels slip off, a
    fall backwards about them. Angles in radians unless named ``_DEG``."""

    MAX_HEADING_DEG = 30.0
    """Back to the water up to this far off square, either way."""
    EDGE_GAP_SCALE = 0.5
    HIP_RAD, KNEE_RAD, ANKLE_EXTRA_RAD = (0.1, 0.45), (0.1, 0.6), (0.05, 0.3)
    """Legs together, coming up a little as the feet go; the foot tilts toes-up (ankle = knee -
    hip + extra) relative to the pelvis, so toppling back about the heels lifts the toes."""
    ARMS = ((0.6, 2.6), (0.2, 1.0), (0.1, 0.9))
    """Arms thrown forward and up."""
    SPINE_RAD, NECK_RAD = (0.1, 0.4), (0.1, 0.5)
    """Trunk bent forward, chin tucked."""
    WIGGLE_RAD = {"l_shoulder": (0.45, 0.35, 0.1), "r_shoulder": (0.45, 0.35, 0.1),
                  "l_elbow": (0.35, 0, 0), "r_elbow": (0.35, 0, 0)}
    WIGGLE_HZ = (1.5, 3.5)
    ONSET_S = (0.3, 0.5)
    RELEASE_RAD = (1.0, 1.45)
    """The heels hold on over the edge stone until the body is this far from the vertical."""
    HEELS = ("l_heel", "r_heel")

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Fall:
        alpha = math.radians(uniform(rng, -cls.MAX_HEADING_DEG, cls.MAX_HEADING_DEG))
        yaw = yaw_facing((math.cos(alpha), math.sin(alpha)))  # back to the water
        rot_yaw = rot_z(yaw)
        idle = IdlePose.sample(rng)
        lateral = SEGMENT_FRACTIONS["hip_half_width"] * h * abs(math.sin(alpha))
        p0 = np.array([uniform_in(rng, p.edge_gap_range_m) * cls.EDGE_GAP_SCALE + lateral,
                       uniform_in(rng, p.quay_y_range), 0.0])
        heel_mid = forward_kinematics(idle(0.0), h)[[_KI[k] for k in cls.HEELS]].mean(axis=0)
        origin0 = p0 - rot_yaw @ heel_mid
        approach = Approach(rot_yaw, origin0[:2], np.zeros(2), 0.0, None, float(origin0[2]))
        q: dict[str, Sequence[float]] = {}
        hip, knee = uniform_in(rng, cls.HIP_RAD), uniform_in(rng, cls.KNEE_RAD)
        ankle = knee - hip + uniform_in(rng, cls.ANKLE_EXTRA_RAD)
        for s in "lr":
            q.update(draw_arm(rng, s, cls.ARMS))
            q.update(leg(s, hip, knee, ankle=ankle))
        q["spine"] = spine_bend(uniform_in(rng, cls.SPINE_RAD))
        q["neck"] = spine_bend(uniform_in(rng, cls.NECK_RAD))
        base = pose_from(q)
        wiggle = Wiggle.sample(rng, cls.WIGGLE_RAD, cls.WIGGLE_HZ)
        pose_core = OnsetBlend.create(idle, base, wiggle, uniform_in(rng, cls.ONSET_S))
        v_slip = uniform_in(rng, p.slip_speed_range_m_s)
        r_len = float(np.linalg.norm(com_body(h) - heel_mid))
        info = {"yaw_rad": yaw, "slip_speed_m_s": v_slip, "variant": idle.variant}
        return Topple.fall(rng, p, h, approach=approach, pose_core=pose_core, axis_body=np.array([1.0, 0.0, 0.0]),
                           pivot_kps=cls.HEELS, p0_world=p0, omega0=v_slip / r_len, slide_vel=np.zeros(3),
                           slide_tau=0.0, info=info, release_range=cls.RELEASE_RAD, contact_kps=cls.HEELS,
                           slide_off=True)


class StumbleSideways:
    """``stumble_sideways``: walks along the edge, staggers towards the water and rolls over the
    water-side foot. Angles in radians unless named ``_DEG``."""

    MAX_DRIFT_DEG = 8.0
    """Walking slightly towards the water, up to this much."""
    EDGE_GAP_SCALE = 0.7
    WATER_ARM = ((-0.2, 0.6), (0.8, 1.8), (0.1, 0.6))
    QUAY_ARM = ((-0.2, 0.6), (0.5, 1.5), (0.1, 0.6))
    """Arms thrown out; the water-side one higher."""
    QUAY_HIP_RAD, QUAY_KNEE_RAD, QUAY_ABDUCT_RAD = (0.1, 0.5), (0.2, 0.9), (0.1, 0.5)
    """The quay-side leg comes up and out."""
    SPINE_SIDE_RAD, NECK_SIDE_RAD = (0.05, 0.3), (0.0, 0.3)
    """Side bends towards the quay."""
    WIGGLE_HZ = (1.2, 3.0)
    ONSET_S = (0.15, 0.3)
    SLIDE_TAU_S = (0.15, 0.35)
    """The foot slides on with the walking speed, decaying with this time constant."""

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Fall:
        speed = uniform_in(rng, p.walk_speed_range_m_s)
        sign = 1.0 if rng.uniform() < 0.5 else -1.0  # walking along +Y or -Y
        # facing +Y the water (-X) is on the left; facing -Y it is on the right
        water_side = "l" if sign > 0 else "r"
        beta = math.radians(uniform(rng, 0.0, cls.MAX_DRIFT_DEG))
        direction = np.array([-math.sin(beta), sign * math.cos(beta)])
        yaw = yaw_facing(direction)
        rot_yaw = rot_z(yaw)
        gait = Gait.sample(rng, p, h, speed, False, 0.0)
        # the water-side foot is at mid-stance at the onset
        u_side = gait.duty / 2.0
        gait = dataclasses.replace(gait, phase0=u_side if water_side == "l" else (u_side - 0.5) % 1.0)
        # the roll is about the water-side foot (its heel-toe line: the stick figure's foot has
        # no width; the real outer edge is ~3 cm further out)
        foot = (f"{water_side}_heel", f"{water_side}_toe")
        q_on, _ = gait.eval(0.0)
        foot_edge = forward_kinematics(q_on, h)[[_KI[k] for k in foot]].mean(axis=0)
        p0 = np.array([uniform_in(rng, p.edge_gap_range_m) * cls.EDGE_GAP_SCALE, uniform_in(rng, p.quay_y_range),
                       0.0])
        approach = Approach(rot_yaw, p0[:2] - (rot_yaw @ foot_edge)[:2], direction, speed, gait)
        quay_side = other_side(water_side)
        lean_away = 1.0 if water_side == "l" else -1.0  # side bend towards the quay (+X is the right)
        q = {k: tuple(v) for k, v in array_to_pose(q_on).items()}
        q.update(draw_arm(rng, water_side, cls.WATER_ARM))
        q.update(draw_arm(rng, quay_side, cls.QUAY_ARM))
        q.update(leg(quay_side, uniform_in(rng, cls.QUAY_HIP_RAD), uniform_in(rng, cls.QUAY_KNEE_RAD),
                     abduct=uniform_in(rng, cls.QUAY_ABDUCT_RAD)))
        q["spine"] = spine_side_bend(lean_away * uniform_in(rng, cls.SPINE_SIDE_RAD))
        q["neck"] = spine_side_bend(lean_away * uniform_in(rng, cls.NECK_SIDE_RAD))
        base = pose_from(q)
        wiggle = Wiggle.sample(rng, {"l_shoulder": (0.3, 0.35, 0.1), "r_shoulder": (0.3, 0.35, 0.1),
                                     "l_elbow": (0.3, 0, 0), "r_elbow": (0.3, 0, 0),
                                     f"{quay_side}_hip": (0.2, 0.1, 0), f"{quay_side}_knee": (0.15, 0, 0)},
                               cls.WIGGLE_HZ)
        pose_core = OnsetBlend.create(gait.pose, base, wiggle, uniform_in(rng, cls.ONSET_S))
        v_side = uniform_in(rng, p.stumble_speed_range_m_s)
        r_len = float(np.linalg.norm(com_body(h) - foot_edge))
        axis = np.array([0.0, -1.0, 0.0]) if water_side == "l" else np.array([0.0, 1.0, 0.0])
        slide = np.array([direction[0], direction[1], 0.0]) * speed
        info = {"speed_m_s": speed, "yaw_rad": yaw, "water_side": water_side, "side_speed_m_s": v_side}
        slide_tau = uniform_in(rng, cls.SLIDE_TAU_S)
        return Topple.fall(rng, p, h, approach=approach, pose_core=pose_core, axis_body=axis, pivot_kps=foot,
                           p0_world=p0, omega0=v_side / r_len, slide_vel=slide, slide_tau=slide_tau, info=info,
                           contact_kps=foot)


# --------------------------------------------------------------------------- jumps and dives


def _hermite(t: float, t1: float, y0: float, y1: float, d1: float) -> float:
    """Cubic on [0, t1]: y(0) = y0, y'(0) = 0, y(t1) = y1, y'(t1) = d1."""
    s = min(max(t / t1, 0.0), 1.0)
    h00, h01, h11 = 2 * s**3 - 3 * s**2 + 1, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * y0 + h01 * y1 + h11 * t1 * d1


def _jump_takeoff_com(h: float, rot_yaw: np.ndarray, toe_world: np.ndarray, lean: float, plantar: float) -> np.ndarray:
    """COM at take-off: body straight, pitched ``lean`` forward, ankles plantarflexed ``plantar``,
    toes at ``toe_world``."""
    q = pose_from({**leg("l", 0.0, 0.0, ankle=-plantar), **leg("r", 0.0, 0.0, ankle=-plantar)})
    toe = forward_kinematics(q, h)[[_KI["l_toe"], _KI["r_toe"]]].mean(axis=0)
    return toe_world + rot_yaw @ rot_x(-lean) @ (com_body(h) - toe)


def _jump_squat_com(h: float, rot_yaw: np.ndarray, toe_world: np.ndarray, pitch_crouch: float, depth: float,
                    back: float) -> np.ndarray:
    """COM in a flat-footed squat: hips ``depth`` x leg length from the ankles, ``back`` x that
    distance behind them (towards the quay), trunk pitched ``pitch_crouch`` forward."""
    d = depth * LEG_FRACTION * h
    ankle = toe_world + rot_yaw @ (REST_KEYPOINTS[_KI["l_ankle"]] - REST_KEYPOINTS[_KI["l_toe"]]) * h
    fwd = rot_yaw @ np.array([0.0, 1.0, 0.0])
    hip = ankle - fwd * back * d + np.array([0.0, 0.0, d * math.sqrt(max(1.0 - back * back, 0.0))])
    return hip + rot_yaw @ rot_x(-pitch_crouch) @ (com_body(h) - REST_KEYPOINTS[_KI["pelvis"]] * h)


@dataclasses.dataclass(frozen=True, eq=False)
class JumpKinematics:
    """Stand, squat and push with both toes planted, then take off at ``v0``.

    The COM is prescribed (standing -> squat on a smoothstep; the push is a
    cubic from rest in the squat to the take-off point at ``v0``, so the flight
    continues it exactly: it rises first and, for a flat dive, tips forward
    late), the trunk pitch too (a cubic ending at the flight's spin rate), and
    the legs are solved by IK so the toes stay where they are: the feet flat
    in the squat, the heels rising during the push. Built by :meth:`create`.
    """

    h: float
    rot_yaw: np.ndarray
    idle: Callable[[float], np.ndarray]
    upper_crouch: np.ndarray
    upper_take: np.ndarray
    pitch_crouch: float
    lean: float
    plantar: float
    spin: float
    t_crouch: float
    v0: np.ndarray
    cb: np.ndarray
    toes: dict[str, np.ndarray]
    com_stand: np.ndarray
    com_take: np.ndarray
    com_crouch: np.ndarray
    t_push: float

    @classmethod
    def create(cls, h: float, rot_yaw: np.ndarray, toe_world: np.ndarray, idle: Callable[[float], np.ndarray],
               upper_crouch: np.ndarray, pitch_crouch: float, upper_take: np.ndarray, lean: float,
               plantar: float, t_crouch: float, v0: np.ndarray, spin: float, com_crouch: np.ndarray
               ) -> JumpKinematics:
        v0 = np.asarray(v0, dtype=np.float64)
        cb = com_body(h)
        hw = SEGMENT_FRACTIONS["hip_half_width"] * h
        toes = {s: toe_world + rot_yaw @ np.array([sx * hw, 0.0, 0.0]) for s, sx in (("l", -1.0), ("r", 1.0))}
        com_stand = toe_world + rot_yaw @ (cb - (REST_KEYPOINTS[_KI["l_toe"]] + REST_KEYPOINTS[_KI["r_toe"]]) * h
                                           / 2.0)
        com_take = _jump_takeoff_com(h, rot_yaw, toe_world, lean, plantar)
        com_crouch = np.asarray(com_crouch, dtype=np.float64)
        # as long as a push from rest at constant acceleration over that distance would take
        dist = float(np.linalg.norm(com_take - com_crouch))
        t_push = min(max(2.0 * dist / max(float(np.linalg.norm(v0)), 1e-6), 0.12), 0.6)
        return cls(h, rot_yaw, idle, upper_crouch, upper_take, pitch_crouch, lean, plantar, spin, t_crouch, v0, cb,
                   toes, com_stand, com_take, com_crouch, t_push)

    @property
    def t_leave(self) -> float:
        return self.t_crouch + self.t_push

    def pitch(self, t: float) -> float:
        if t <= 0.0:
            return 0.0
        if t <= self.t_crouch:
            return self.pitch_crouch * smoothstep(t / self.t_crouch)
        return _hermite(t - self.t_crouch, self.t_push, self.pitch_crouch, self.lean, self.spin)

    def foot_pitch(self, t: float) -> float:
        s = min(max((t - self.t_crouch) / self.t_push, 0.0), 1.0)
        return -(self.lean + self.plantar) * s * s  # heels rise late in the push

    def com(self, t: float) -> np.ndarray:
        if t <= 0.0:
            return self.com_stand
        if t <= self.t_crouch:
            return self.com_stand + (self.com_crouch - self.com_stand) * smoothstep(t / self.t_crouch)
        s = min((t - self.t_crouch) / self.t_push, 1.0)
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2  # Hermite: rest at the squat, v0 at take-off
        return self.com_crouch + h01 * (self.com_take - self.com_crouch) + h11 * self.t_push * self.v0

    def place(self, t: float, q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        rot = self.rot_yaw @ rot_x(-self.pitch(t))
        return rot, self.com(t) - rot @ self.cb

    def pose(self, t: float) -> np.ndarray:
        if t <= 0.0:
            return self.idle(t)
        if t <= self.t_crouch:
            q = blend(self.idle(0.0), self.upper_crouch, smoothstep(t / self.t_crouch))
        else:
            s = min((t - self.t_crouch) / self.t_push, 1.0)
            q = blend(self.upper_crouch, self.upper_take, s * s)
        rot, origin = self.place(t)
        theta, psi = self.pitch(t), self.foot_pitch(t)
        foot = rot_x(psi) @ (REST_KEYPOINTS[_KI["l_ankle"]] - REST_KEYPOINTS[_KI["l_toe"]]) * self.h
        thigh, shank = SEGMENT_FRACTIONS["thigh"] * self.h, SEGMENT_FRACTIONS["shank"] * self.h
        q = q.copy()
        for s in "lr":
            ankle_w = self.toes[s] + self.rot_yaw @ foot
            rel = rot.T @ (ankle_w - origin) - REST_KEYPOINTS[_KI[f"{s}_hip"]] * self.h
            alpha, kappa = leg_ik(float(rel[1]), float(rel[2]), thigh, shank)
            for name, vec in leg(s, alpha, kappa, ankle=psi + theta - alpha + kappa).items():
                q[JOINT_INDEX[name]] = vec
        return q


@dataclasses.dataclass(frozen=True, eq=False)
class JumpOnset:
    """The onset of a jump or dive: :class:`JumpKinematics` up to the take-off, then the flight
    pose (``flight_base`` plus wiggles), blended in over ``blend_s``."""

    kin: JumpKinematics
    q_take: np.ndarray
    flight_base: np.ndarray
    wiggle: Wiggle
    blend_s: float

    def pose(self, t: float) -> np.ndarray:
        t_leave = self.kin.t_leave
        if t <= t_leave:
            return self.kin.pose(t)
        tf = t - t_leave
        return blend(self.q_take, self.flight_base + self.wiggle(tf) - self.wiggle(0.0), smoothstep(tf / self.blend_s))

    def place(self, t: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.kin.place(t, q)


class Jump:
    """``jump_feet_first`` / ``dive_head_first``: stands facing the water at the edge, squats,
    pushes off and flies into the water. Angles in radians unless named ``_DEG``."""

    MAX_YAW_DEG = 25.0
    PLANTAR_RAD = (0.3, 0.6)
    """Ankles extended at take-off."""
    CROUCH_PITCH_RAD, CROUCH_SPINE_RAD = (0.25, 0.6), (0.0, 0.3)
    CROUCH_ARMS = ((0.5, 1.0), (0.0, 0.2), (0.1, 0.4))
    """Arms swung back in the squat (the flexion is negated)."""
    TAKEOFF_ARM_FLEX_RAD = {"dive": (2.6, 3.0), "jump": (1.0, 2.6)}
    TAKEOFF_ARM_REST = ((0.0, 0.3), (0.0, 0.3))
    """Take-off arms: flexion per kind (forward / overhead), then abduction and elbow bend."""
    SQUAT_DEPTH, SQUAT_BACK = (0.7, 0.85), (0.1, 0.35)
    """Squat: hips this many leg lengths from the ankles, this fraction of it behind them."""
    CROUCH_S = (0.3, 0.6)
    """Standing to the squat, seconds."""
    DIVE_NECK_RAD, DIVE_PIKE_RAD = (0.1, 0.4), (0.0, 0.6)
    DIVE_ARMS = ((2.8, 3.1), (0.0, 0.15), (0.0, 0.2))
    DIVE_KNEE_RAD, DIVE_POINT_RAD = (0.0, 0.25), (0.3, 0.7)
    JUMP_VARIANTS = ("straight", "straight", "tuck", "run")
    TUCK_HIP_RAD, TUCK_KNEE_RAD = (1.5, 1.9), (1.8, 2.2)
    TUCK_ARMS = ((0.8, 1.2), (0.1, 0.3), (1.4, 1.9))
    TUCK_SPINE_RAD = (0.3, 0.6)
    STRAIGHT_HIP_RAD, STRAIGHT_KNEE_RAD = (0.0, 0.3), (0.0, 0.3)
    ARM_STYLES = ("up", "out", "flail")
    STYLE_ARMS = {"up": ((2.5, 3.0), (0.0, 0.3), (0.0, 0.4)), "out": ((0.0, 0.6), (1.2, 1.7), (0.0, 0.5)),
                  "flail": ((0.6, 2.0), (0.3, 1.0), (0.2, 0.8))}
    WIGGLE_HZ = (1.0, 3.0)
    FLIGHT_BLEND_S = (0.15, 0.3)
    """From the take-off pose to the flight pose, seconds."""

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float, *,
               dive: bool = False) -> Fall:
        g = p.gravity_m_s2
        yaw = facing_water_yaw(rng, cls.MAX_YAW_DEG)
        rot_yaw = rot_z(yaw)
        pitch_axis = rot_yaw @ np.array([1.0, 0.0, 0.0])
        fwd = rot_yaw @ np.array([0.0, 1.0, 0.0])
        # take-off speed scales like a leg's (Froude): a child does not push off like an adult
        speed = uniform_in(rng, p.jump_speed_range_m_s) * min(1.0, math.sqrt(h / 1.75))
        elev = math.radians(uniform_in(rng, p.dive_elevation_range_deg if dive else p.jump_elevation_range_deg))
        v0 = fwd * speed * math.cos(elev) + np.array([0.0, 0.0, speed * math.sin(elev)])
        lean = math.radians(uniform_in(rng, p.dive_lean_range_deg if dive else p.jump_lean_range_deg))
        plantar = uniform_in(rng, cls.PLANTAR_RAD)
        idle = IdlePose.sample(rng)
        lateral = SEGMENT_FRACTIONS["hip_half_width"] * h * abs(math.cos(yaw))
        toe_world = np.array([uniform_in(rng, p.edge_gap_range_m) + lateral, uniform_in(rng, p.quay_y_range), 0.0])
        # upper body in the squat (arms swung back) and at take-off (forward / overhead)
        pitch_c = uniform_in(rng, cls.CROUCH_PITCH_RAD)
        uc: dict[str, Sequence[float]] = {"spine": spine_bend(uniform_in(rng, cls.CROUCH_SPINE_RAD))}
        ut: dict[str, Sequence[float]] = {}
        (cf, ca, ce), take_flex = cls.CROUCH_ARMS, cls.TAKEOFF_ARM_FLEX_RAD["dive" if dive else "jump"]
        for s in "lr":
            uc.update(arm(s, -uniform_in(rng, cf), uniform_in(rng, ca), uniform_in(rng, ce)))
            ut.update(draw_arm(rng, s, (take_flex, *cls.TAKEOFF_ARM_REST)))
        com_take = _jump_takeoff_com(h, rot_yaw, toe_world, lean, plantar)
        com_squat = _jump_squat_com(h, rot_yaw, toe_world, pitch_c, uniform_in(rng, cls.SQUAT_DEPTH),
                                    uniform_in(rng, cls.SQUAT_BACK))
        fl = Ballistic(0.0, com_take, v0, np.eye(3), np.zeros(3), g)
        pitch_entry = math.radians(uniform_in(rng, p.dive_entry_pitch_range_deg if dive
                                              else p.jump_entry_pitch_range_deg))
        omega = (pitch_entry - lean) / fl.time_to_z(-p.drop_m)  # reach the water at that pitch
        kin = JumpKinematics.create(h, rot_yaw, toe_world, idle, pose_from(uc), pitch_c, pose_from(ut), lean,
                                    plantar, uniform_in(rng, cls.CROUCH_S), v0, omega, com_squat)
        if dive:
            fq: dict[str, Sequence[float]] = {"neck": spine_bend(uniform_in(rng, cls.DIVE_NECK_RAD))}
            pike = uniform_in(rng, cls.DIVE_PIKE_RAD)
            for s in "lr":
                fq.update(draw_arm(rng, s, cls.DIVE_ARMS))
                fq.update(leg(s, pike, uniform_in(rng, cls.DIVE_KNEE_RAD), ankle=-uniform_in(rng, cls.DIVE_POINT_RAD)))
            amps: dict[str, Sequence[float]] = {"l_hip": (0.08, 0, 0), "r_hip": (0.08, 0, 0),
                                                "l_knee": (0.08, 0, 0), "r_knee": (0.08, 0, 0)}
            variant = "dive"
        else:
            variant = str(rng.choice(list(cls.JUMP_VARIANTS)))
            fq = {}
            if variant == "tuck":  # cannonball: knees hugged
                for s in "lr":
                    fq.update(leg(s, uniform_in(rng, cls.TUCK_HIP_RAD), uniform_in(rng, cls.TUCK_KNEE_RAD),
                                  ankle=-0.3))
                    fq.update(draw_arm(rng, s, cls.TUCK_ARMS))
                fq["spine"] = spine_bend(uniform_in(rng, cls.TUCK_SPINE_RAD))
                amps = {"l_shoulder": (0.05, 0.05, 0), "r_shoulder": (0.05, 0.05, 0)}
            else:
                for s in "lr":
                    fq.update(leg(s, uniform_in(rng, cls.STRAIGHT_HIP_RAD), uniform_in(rng, cls.STRAIGHT_KNEE_RAD),
                                  ankle=-0.3))
                    style = str(rng.choice(list(cls.ARM_STYLES)))
                    fq.update(draw_arm(rng, s, cls.STYLE_ARMS[style]))
                amps = {"l_shoulder": (0.3, 0.3, 0.1), "r_shoulder": (0.3, 0.3, 0.1), "l_elbow": (0.25, 0, 0),
                        "r_elbow": (0.25, 0, 0)}
                if variant == "run":  # running in the air
                    for s in "lr":
                        fq[f"{s}_hip"] = hip_flex(0.45)
                        fq[f"{s}_knee"] = knee_bend(0.8)
                    amps.update({"l_hip": (0.45, 0, 0), "r_hip": (0.45, 0, 0), "l_knee": (0.4, 0, 0),
                                 "r_knee": (0.4, 0, 0)})
        wiggle = Wiggle.sample(rng, amps, cls.WIGGLE_HZ)
        onset = JumpOnset(kin, kin.pose(kin.t_leave), pose_from(fq), wiggle, uniform_in(rng, cls.FLIGHT_BLEND_S))
        info = {"yaw_rad": yaw, "takeoff_speed_m_s": speed, "elevation_rad": elev, "lean_rad": lean,
                "variant": variant, "entry_pitch_rad": pitch_entry, "push_s": kin.t_push}
        return Fall.build(rng, p, h, t_leave=kin.t_leave, onset=onset, info=info, flight_w=-omega * pitch_axis)
