"""After a fall leaves the quay: ballistic flight, the edge kick, water contact and floating;
:meth:`Fall.build` joins a fall kind's onset (:mod:`.falls`) with them.

Before leaving the quay the feet are on it. After leaving, the COM flies
ballistically under ``g`` (``z = z0 + vz t - g t^2 / 2``) with a constant
angular velocity, both taken from the motion at release, so the trajectory is
continuous (a trip leaves at ~2-3.5 m/s). Where that flight would swing a limb
through the quay edge, the edge kicks the body off (less spin, an outward
push; rare, recorded in ``info``). When the COM reaches the water surface the
body decelerates (critically damped, ``MotionParams.water_stop_time_range_s``,
a brief plunge) towards a floating depth (COM
``MotionParams.float_depth_range`` x H under the surface: head and shoulders
out), turns upright and treads water, bobbing.

Where the after-entry phase is on (``MotionParams.after_entry_active``), the
body afloat is drawn as well (:func:`afloat`, from a generator seeded by one
extra draw, so that configurations without it draw what they drew before):
treading, still, or limp face down; drifting, bobbing, at a depth of its own.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from .geometry import penetration
from .params import LazyEvents, Motion, MotionParams, State, uniform_in
from .pose import (
    blend,
    matrix_to_rotvec,
    rot_x,
    rot_z,
    rotvec_to_matrix,
    smoothstep,
    yaw_facing,
)
from .quayside import TreadPose
from .skeleton import com_body, forward_kinematics


@dataclasses.dataclass(frozen=True, eq=False)
class Ballistic:
    """COM ballistic flight under gravity with a constant world angular velocity ``w`` (rad/s)."""

    t0: float
    c0: np.ndarray
    v0: np.ndarray
    r0: np.ndarray
    w: np.ndarray
    g: float

    def com(self, t: float) -> np.ndarray:
        tau = t - self.t0
        return self.c0 + self.v0 * tau + np.array([0.0, 0.0, -0.5 * self.g * tau * tau])

    def vel(self, t: float) -> np.ndarray:
        return self.v0 + np.array([0.0, 0.0, -self.g * (t - self.t0)])

    def rot(self, t: float) -> np.ndarray:
        return rotvec_to_matrix(self.w * (t - self.t0)) @ self.r0

    def time_to_z(self, z: float) -> float:
        """Flight time until the COM descends to height ``z`` (below the start)."""
        vz, dz = float(self.v0[2]), float(self.c0[2] - z)
        return (vz + math.sqrt(max(vz * vz + 2.0 * self.g * dz, 0.0))) / self.g


@dataclasses.dataclass(frozen=True, eq=False)
class Water:
    """After the COM enters the water: critically damped stop towards a floating point
    (position and velocity continuous), the spin coasting out while the body turns to an
    upright floating orientation, and a small bob."""

    t0: float
    c0: np.ndarray
    v0: np.ndarray
    r0: np.ndarray
    w0: np.ndarray
    goal: np.ndarray
    tau_c: float
    r_float: np.ndarray
    tau_rot: float
    bob_amp: float
    bob_f: float
    drift: np.ndarray | None = None
    """Horizontal drift velocity (3,), m/s, reached with the stop's time constant; None: none."""

    HEADING_JITTER_RAD = (-0.3, 0.3)
    """Floating heading around the direction the body was going."""
    FLOAT_PITCH_RAD = (-0.1, 0.35)
    """Floating: leaning back (< 0) or forward from upright."""
    TURN_TIME_S = (0.4, 0.8)
    """Time constant of turning upright."""
    BOB_FRACTION, BOB_HZ = (0.01, 0.025), (0.4, 0.9)
    """Bobbing amplitude (fraction of the height) and frequency (Hz)."""
    WALL_CLEARANCE_HEIGHTS = 0.3
    """The floating COM at least this many heights beyond the wall's foot."""

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, t0: float, c0: np.ndarray,
               v0: np.ndarray, r0: np.ndarray, w0: np.ndarray) -> Water:
        """The water phase of a body entering at ``t0`` with COM ``c0``, velocity ``v0``,
        orientation ``r0`` and spin ``w0``."""
        tau_c = uniform_in(rng, p.water_stop_time_range_s)
        depth = uniform_in(rng, p.float_depth_range) * h
        clear = p.wall_batter_m + cls.WALL_CLEARANCE_HEIGHTS * h
        goal = np.array([min(c0[0] + v0[0] * tau_c, -clear), c0[1] + v0[1] * tau_c, -p.drop_m - depth])
        fwd, up = r0[:, 1], r0[:, 2]
        heading = fwd[:2] if np.linalg.norm(fwd[:2]) > 0.5 else up[:2]
        if np.linalg.norm(heading) < 1e-6:
            heading = np.array([-1.0, 0.0])
        yaw = yaw_facing(heading) + uniform_in(rng, cls.HEADING_JITTER_RAD)
        r_float = rot_z(yaw) @ rot_x(-uniform_in(rng, cls.FLOAT_PITCH_RAD))
        return cls(t0, c0.copy(), v0.copy(), r0.copy(), w0.copy(), goal, tau_c, r_float,
                   uniform_in(rng, cls.TURN_TIME_S), uniform_in(rng, cls.BOB_FRACTION) * h,
                   uniform_in(rng, cls.BOB_HZ))

    def com(self, t: float) -> np.ndarray:
        tau = max(t - self.t0, 0.0)
        a = self.c0 - self.goal
        b = self.v0 + a / self.tau_c
        e = math.exp(-tau / self.tau_c)
        c = self.goal + (a + b * tau) * e
        if self.drift is not None:
            c += self.drift * (tau - self.tau_c * (1.0 - e))
        c[2] += self.bob_amp * (1.0 - e) ** 2 * math.sin(2.0 * math.pi * self.bob_f * tau)
        return c

    def rot(self, t: float) -> np.ndarray:
        tau = max(t - self.t0, 0.0)
        td = 0.5 * self.tau_rot
        coast = rotvec_to_matrix(self.w0 * td * (1.0 - math.exp(-tau / td))) @ self.r0
        s = 1.0 - (1.0 + tau / self.tau_rot) * math.exp(-tau / self.tau_rot)
        return coast @ rotvec_to_matrix(s * matrix_to_rotvec(coast.T @ self.r_float))


@dataclasses.dataclass(frozen=True)
class Afloat:
    """The draws of the body afloat after entry (:func:`afloat`): ``variant`` (one of
    ``MotionParams.AFTER_ENTRY_VARIANTS``), COM ``depth_m`` under the surface, ``drift_m_s``
    (horizontal velocity (vx, vy), m/s, vx <= 0: away from or along the wall), bobbing
    ``bob_m`` (amplitude, metres) at ``bob_hz``, the face-down pitch ``pitch_rad`` (limp) and
    the limbs' ``pose`` (treading: the fall's own)."""

    variant: str
    depth_m: float
    drift_m_s: tuple[float, float]
    bob_m: float
    bob_hz: float
    pitch_rad: float
    pose: TreadPose | None

    LIMP_PITCH_RAD = (1.35, 1.6)
    """Limp: pitched forward from upright (pi/2: lying face down)."""
    STILL_WIGGLE_SCALE = 0.1
    """Still: the treading pose's wiggles scaled down to this (a little sway in the waves)."""
    LIMP_ARMS = ((1.0, 1.6), (0.1, 0.6), (0.1, 0.6))
    """Limp: arms hanging towards the bottom (shoulder flexion, abduction, elbow; rad)."""
    LIMP_HIP_RAD, LIMP_KNEE_RAD = (0.0, 0.35), (0.1, 0.6)
    LIMP_SPINE_RAD, LIMP_NECK_RAD = (0.0, 0.25), (0.2, 0.6)
    LIMP_WIGGLE_RAD = {"l_shoulder": (0.08, 0.05, 0.0), "r_shoulder": (0.08, 0.05, 0.0),
                       "l_elbow": (0.1, 0.0, 0.0), "r_elbow": (0.1, 0.0, 0.0),
                       "l_knee": (0.08, 0.0, 0.0), "r_knee": (0.08, 0.0, 0.0), "neck": (0.05, 0.03, 0.0)}
    LIMP_WIGGLE_HZ = (0.1, 0.35)
    """Limp: slow passive limb motion in the waves."""

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float) -> Afloat:
        w = np.asarray(p.after_entry_variant_weights, dtype=np.float64)
        variant = p.AFTER_ENTRY_VARIANTS[int(rng.choice(len(w), p=w / w.sum()))]
        limp = variant == "limp"
        depth = uniform_in(rng, p.after_entry_limp_depth_range if limp else p.float_depth_range) * h
        speed = uniform_in(rng, p.after_entry_drift_m_s)
        ang = math.pi / 2 + float(rng.uniform(0.0, math.pi))  # vx <= 0
        bob, bob_hz = uniform_in(rng, p.after_entry_bob_m), uniform_in(rng, p.after_entry_bob_hz)
        pitch, pose = 0.0, None
        if limp:
            pitch = uniform_in(rng, cls.LIMP_PITCH_RAD)
            pose = cls.limp_pose(rng)
        elif variant == "still":
            tp = TreadPose.sample(rng)
            pose = TreadPose(tp.base, dataclasses.replace(tp.wiggle, amp=tp.wiggle.amp * cls.STILL_WIGGLE_SCALE))
        return cls(variant, depth, (speed * math.cos(ang), speed * math.sin(ang)), bob, bob_hz, pitch, pose)

    @classmethod
    def limp_pose(cls, rng: np.random.Generator) -> TreadPose:
        """Face down, limbs hanging and slowly moved by the water (a :class:`TreadPose`: base + wiggle)."""
        return TreadPose.draw(rng, cls.LIMP_ARMS, cls.LIMP_HIP_RAD, cls.LIMP_KNEE_RAD, -0.4, cls.LIMP_SPINE_RAD,
                              cls.LIMP_NECK_RAD, cls.LIMP_WIGGLE_RAD, cls.LIMP_WIGGLE_HZ)

    def apply(self, water: Water, tread: TreadPose, drop_m: float) -> tuple[Water, TreadPose]:
        """The fall's water phase and pose with this body afloat."""
        goal = water.goal.copy()
        goal[2] = -drop_m - self.depth_m
        r_float = water.r_float
        if self.variant == "limp":
            yaw = math.atan2(r_float[1, 0], r_float[0, 0])
            r_float = rot_z(yaw) @ rot_x(-self.pitch_rad)
        water = dataclasses.replace(water, goal=goal, r_float=r_float, bob_amp=self.bob_m, bob_f=self.bob_hz,
                                    drift=np.array([self.drift_m_s[0], self.drift_m_s[1], 0.0]))
        return water, tread if self.pose is None else self.pose

    @property
    def info(self) -> dict[str, float | str]:
        return {"after_entry_variant": self.variant, "float_depth_m": self.depth_m,
                "drift_m_s": float(math.hypot(*self.drift_m_s)), "drift_x_m_s": self.drift_m_s[0],
                "drift_y_m_s": self.drift_m_s[1], "bob_m": self.bob_m, "bob_hz": self.bob_hz}


def first_negative(ts: np.ndarray, values: np.ndarray) -> float | None:
    """First time the sampled ``values`` turn negative, linearly interpolated, or None."""
    neg = np.flatnonzero(values < 0)
    if len(neg) == 0:
        return None
    i = int(neg[0])
    if i == 0:
        return float(ts[0])
    a, b = float(values[i - 1]), float(values[i])
    return float(ts[i - 1] + (ts[i] - ts[i - 1]) * a / (a - b))


def bisect_first(holds: Callable[[float], bool], lo: float, hi: float, steps: int) -> float:
    """The first time in [lo, hi] where ``holds`` becomes true (it holds at ``hi``),
    to ``(hi - lo) / 2**steps``: the right end of the final bracket."""
    for _ in range(steps):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if holds(mid) else (mid, hi)
    return hi


EDGE_KICKS = ((1.0, 0.0), (0.75, 0.4), (0.5, 0.8), (0.3, 1.2), (0.1, 1.6), (0.0, 2.2))
"""(spin kept, outward push m/s) tried in turn when a flight would clip the quay edge."""


class Onset(Protocol):
    """A fall kind's motion up to the release (:mod:`.falls`): the fall's onset is t = 0."""

    def pose(self, t: float) -> np.ndarray:
        """The pose (J, 3) at ``t``, also in the air (the flight's limbs)."""

    def place(self, t: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotation and body origin at ``t`` <= the release, for the pose ``q``."""


@dataclasses.dataclass(frozen=True, eq=False)
class Fall(Motion):
    """A fall: the kind's ``onset`` (valid up to ``t_leave``), the ballistic ``flight`` until
    ``t_entry``, then ``water`` while the pose blends (over ``tread_blend_s``) into treading
    water. Built by :meth:`build`."""

    onset: Onset
    height: float
    t_leave: float
    t_entry: float
    flight: Ballistic
    water: Water
    tread: TreadPose
    tread_blend_s: float
    fall_events: LazyEvents | dict[str, float]
    fall_info: dict[str, float | str]

    TREAD_BLEND_S = (0.3, 0.6)
    """From the flight's pose to treading water after the COM enters, seconds."""
    PROBE_STEP_S = 0.03
    """Flight poses are checked against the quay edge about this often."""

    @classmethod
    def build(cls, rng: np.random.Generator, p: MotionParams, h: float, *, t_leave: float, onset: Onset,
              info: dict[str, float | str], flight_w: np.ndarray | None = None) -> Fall:
        """Join ``onset`` with the ballistic flight and the water phase (the draws of the
        water phase and of the treading pose).

        The release state (COM position, velocity, spin) comes from the onset
        itself (or the spin ``flight_w``, rad/s), so the trajectory is
        continuous. When that flight would swing a limb through the quay edge
        or wall (a toppling body's feet swing back towards the quay), the edge
        is taken to kick the body off: the spin is reduced and an outward (-X)
        push added, in the first of :data:`EDGE_KICKS` steps that clears it.
        """
        cb = com_body(h)
        g, drop, batter = p.gravity_m_s2, p.drop_m, p.wall_batter_m

        def com_rot(t: float) -> tuple[np.ndarray, np.ndarray]:
            r, o = onset.place(t, onset.pose(t))
            return r @ cb + o, r

        hd = 1e-3
        c0, r0 = com_rot(t_leave)
        c1, r1 = com_rot(t_leave - hd)
        c2, _ = com_rot(t_leave - 2 * hd)
        v_rel = (3.0 * c0 - 4.0 * c1 + c2) / (2.0 * hd)
        w_rel = matrix_to_rotvec(r0 @ r1.T) / hd if flight_w is None else np.asarray(flight_w, dtype=np.float64)

        # the flight's poses do not depend on the flight, so their keypoints are computed once
        t_end = t_leave + Ballistic(t_leave, c0, v_rel, r0, w_rel, g).time_to_z(-drop)  # no push changes it
        t_probe = np.linspace(t_leave, t_end, max(int(math.ceil((t_end - t_leave) / cls.PROBE_STEP_S)), 1) + 1)[1:-1]
        kp_probe = forward_kinematics(np.stack([onset.pose(float(t)) for t in t_probe]), h) if len(t_probe) else None
        best: tuple[float, Ballistic, tuple[float, float], np.ndarray | None] | None = None
        for spin, push in EDGE_KICKS:
            cand = Ballistic(t_leave, c0, v_rel + np.array([-push, 0.0, 0.0]), r0, spin * w_rel, g)
            depth, world = 0.0, None
            if kp_probe is not None:
                rots = np.stack([cand.rot(float(t)) for t in t_probe])
                coms = np.stack([cand.com(float(t)) for t in t_probe])
                world = np.einsum("tij,tkj->tki", rots, kp_probe) + (coms - rots @ cb)[:, None, :]
                depth = float(penetration(world, drop, batter).max())
            if best is None or depth < best[0] - 1e-3:  # a kick must help to be taken
                best = (depth, cand, (spin, push), world)
            if depth < 0.005:
                break
        _, flight, kick, kp_flight = best
        t_entry = t_leave + flight.time_to_z(-drop)
        water = Water.sample(rng, p, h, t_entry, flight.com(t_entry), flight.vel(t_entry), flight.rot(t_entry),
                             flight.w)
        tread = TreadPose.sample(rng)
        fall = cls(onset, h, t_leave, t_entry, flight, water, tread, uniform_in(rng, cls.TREAD_BLEND_S), {}, {})
        float_info: dict[str, float | str] = {}
        if p.after_entry_active:
            # one extra draw seeds the afloat body's own generator: without the phase, none
            float_draws = Afloat.sample(np.random.default_rng(int(rng.integers(2 ** 63))), p, h)
            water, tread = float_draws.apply(water, tread, drop)
            fall = dataclasses.replace(fall, water=water, tread=tread)
            float_info = float_draws.info

        def lowest(ts: np.ndarray) -> np.ndarray:
            """Lowest keypoint height (m) at the times ``ts``."""
            states = [fall.state(float(t)) for t in ts]
            kp = forward_kinematics(np.stack([q for _, _, q in states]), h)
            return np.einsum("tij,tkj->tki", np.stack([r for r, _, _ in states]), kp)[:, :, 2].min(axis=1) \
                + np.stack([o for _, o, _ in states])[:, 2]

        def com_beyond_edge(t: float) -> bool:
            r, o, _ = fall.state(t)
            return float((r @ cb + o)[0]) < 0.0

        def find_cross() -> float:
            """The COM crosses the edge before the release (topples) or in the straight-line flight."""
            if c0[0] < 0.0:
                # bisected to ~1 ms (8 halvings): frames are 33-40 ms apart, and each step costs a pose
                return bisect_first(com_beyond_edge, 0.0, t_leave, 8)
            vx = float(flight.v0[0])
            t_cross = t_leave + float(c0[0]) / -vx if vx < 0.0 else None
            return math.nan if t_cross is None or t_cross > t_entry else t_cross

        def find_contact() -> float:
            """The lowest keypoint reaches the water: on the flight's probe keypoints, or before the
            release over a low wall; bisected to ~1 ms (5 halvings, a pose and forward kinematics each)."""
            t_contact = None
            if kp_flight is not None:
                low = kp_flight[:, :, 2].min(axis=1)
                ts = np.concatenate([[t_leave], t_probe, [t_entry]])
                vals = np.concatenate([lowest(np.array([t_leave])), low, lowest(np.array([t_entry]))]) + drop
                t_contact = first_negative(ts, vals)
            if t_contact is None or t_contact <= t_leave:
                ts = np.linspace(max(0.0, t_leave - 0.3), t_entry, 30)
                vals = lowest(ts) + drop
                t_contact = first_negative(ts, vals)
            if t_contact is not None and t_contact > ts[0]:
                # bisect the bracketing step, keeping the side where the body touches the water
                i = int(np.searchsorted(ts, t_contact))
                t_contact = bisect_first(lambda t: lowest(np.array([t]))[0] + drop < 0.0,
                                         float(ts[max(i - 1, 0)]), float(ts[min(i, len(ts) - 1)]), 5)
            return t_entry if t_contact is None else min(t_contact, t_entry)

        events = LazyEvents({"t_onset": 0.0, "t_leave_quay": t_leave, "t_com_entry": t_entry},
                            {"t_cross_edge": find_cross, "t_water_contact": find_contact},
                            ("t_onset", "t_leave_quay", "t_cross_edge", "t_water_contact", "t_com_entry"))
        info = dict(info)
        info.update({"release_speed_m_s": float(np.linalg.norm(flight.v0)),
                     "release_spin_rad_s": float(np.linalg.norm(flight.w)),
                     "edge_kick_push_m_s": kick[1], "edge_kick_spin_kept": kick[0],
                     "entry_speed_m_s": float(np.linalg.norm(flight.vel(t_entry)))})
        info.update(float_info)
        return dataclasses.replace(fall, fall_events=events, fall_info=info)

    def pose(self, t: float) -> np.ndarray:
        q = self.onset.pose(t)
        if t > self.t_entry:
            q = blend(q, self.tread(t), smoothstep((t - self.t_entry) / self.tread_blend_s))
        return q

    def state(self, t: float) -> State:
        q = self.pose(t)
        if t <= self.t_leave:
            r, o = self.onset.place(t, q)
            return r, o, q
        cb = com_body(self.height)
        if t < self.t_entry:
            r = self.flight.rot(t)
            return r, self.flight.com(t) - r @ cb, q
        r = self.water.rot(t)
        return r, self.water.com(t) - r @ cb, q

    @property
    def events(self) -> LazyEvents | dict[str, float]:
        return self.fall_events

    @property
    def info(self) -> dict[str, float | str]:
        return self.fall_info
