"""Joints, the pose convention and rotations: the one implementation the motions and the
body model (:mod:`thermalsynth_torch.people`) share.

Body frame
----------
Metres, origin on the floor midway between the feet in the standing rest pose,
+Z up, the person faces +Y, +X is the person's RIGHT side (the left hand is at
-X). Rest pose: standing, arms hanging down (upper arms :data:`ARM_HANG_DEG`
out to the side, elbows bent :data:`ELBOW_REST_DEG` forward, as the body model).

Pose convention
---------------
``Pose = dict[str, (rx, ry, rz)]``: axis-angle rotation vectors in radians at
the joints of :data:`JOINTS`, in BODY-FRAME axes of the rest pose, composed
along the chain as in SMPL (a joint's global rotation is its parent's global
rotation times its own; the pelvis is the root and carries no rotation: the
whole-body orientation is ``MotionClip.body_to_world``). Signs follow the
right-hand rule about the body axes; the helpers below produce them:

=========================  ===============  ======================================
helper                     vector           effect for a > 0
=========================  ===============  ======================================
``hip_flex(a)``            ``(+a, 0, 0)``   thigh swings forward (+Y) and up
``knee_bend(a)``           ``(-a, 0, 0)``   shin/foot swing backward (-Y) and up
``ankle_flex(a)``          ``(+a, 0, 0)``   dorsiflexion: toes up
``shoulder_flex(a)``       ``(+a, 0, 0)``   arm forward and up (pi/2: horizontal)
``elbow_bend(a)``          ``(+a, 0, 0)``   forearm forward and up
``spine_bend(a)``          ``(-a, 0, 0)``   trunk (or head, at "neck") bends forward
``shoulder_abduct(a, s)``  ``(0, +a, 0)``   left arm (s="l") out to -X and up;
                           ``(0, -a, 0)``   right arm (s="r") out to +X and up
``hip_abduct(a, s)``       same as above    leg sideways out
``spine_side_bend(a)``     ``(0, +a, 0)``   trunk leans to the person's right (+X)
``spine_twist(a)``         ``(0, 0, +a)``   chest turns to the person's left
=========================  ===============  ======================================

Why: R_x(+a) maps the hanging thigh (0, 0, -1) to (0, sin a, -cos a), forward;
R_x(-a) maps the upright trunk (0, 0, 1) to (0, sin a, cos a), forward;
R_y(+a) maps the hanging arm (0, 0, -1) to (-sin a, 0, -cos a), to the left.
:func:`compose` multiplies rotations: ``compose(a, b) = exp(a) @ exp(b)``, the
rightmost acting first, all about the rest-pose body axes.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

Vec3 = tuple[float, float, float]
Pose = dict[str, Vec3]

JOINTS: tuple[str, ...] = (
    "spine", "chest", "neck",
    "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
    "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle",
)
"""Joints a :data:`Pose` rotates (the body model maps each to an anny bone)."""
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINTS)}
"""Row of each joint in a ``(len(JOINTS), 3)`` pose array."""

ARM_HANG_DEG = 6.0
"""Rest pose: upper arms this far out from the vertical, degrees."""
ELBOW_REST_DEG = 12.0
"""Rest pose: elbow flexion, forearm forward, degrees."""

# --------------------------------------------------------------------------- rotations


def _rotvec_to_matrix_one(x: float, y: float, z: float) -> np.ndarray:
    """:func:`rotvec_to_matrix` of one vector in scalar arithmetic (numpy's per-call cost
    dominates at this size)."""
    th2 = x * x + y * y + z * z
    if th2 < 1e-8:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    d = 1.0 - b * th2
    bx, by, bz = b * x, b * y, b * z
    return np.array([[d + bx * x, bx * y - a * z, bx * z + a * y],
                     [bx * y + a * z, d + by * y, by * z - a * x],
                     [bx * z - a * y, by * z + a * x, d + bz * z]])


def rotvec_to_matrix(rotvec: np.ndarray | Sequence[float]) -> np.ndarray:
    """Axis-angle vectors ``(..., 3)`` (radians) -> rotation matrices ``(..., 3, 3)`` (Rodrigues).

    Written out element by element: this is the innermost call of motion
    sampling (tens of thousands per second), where building the skew matrix
    with ``np.stack`` cost three times as much. Below 1e-4 rad the Taylor
    series of sin(t)/t and (1 - cos t)/t^2 keeps full float64 precision.

    >>> np.round(rotvec_to_matrix([0.0, 0.0, math.pi / 2]) @ [1.0, 0.0, 0.0], 12) + 0.0
    array([0., 1., 0.])
    """
    v = np.asarray(rotvec, dtype=np.float64)
    if v.shape == (3,):
        return _rotvec_to_matrix_one(float(v[0]), float(v[1]), float(v[2]))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    th2 = x * x + y * y + z * z
    th = np.sqrt(th2)
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    # R = I + a K + b K^2 with K^2 = v v^T - |v|^2 I
    out = np.empty(v.shape[:-1] + (3, 3))
    bx, by, bz = b * x, b * y, b * z
    ax, ay, az = a * x, a * y, a * z
    d = 1.0 - b * th2
    out[..., 0, 0] = d + bx * x
    out[..., 1, 1] = d + by * y
    out[..., 2, 2] = d + bz * z
    out[..., 0, 1] = bx * y - az
    out[..., 1, 0] = bx * y + az
    out[..., 0, 2] = bx * z + ay
    out[..., 2, 0] = bx * z - ay
    out[..., 1, 2] = by * z - ax
    out[..., 2, 1] = by * z + ax
    return out


def matrix_to_rotvec(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> axis-angle vectors ``(..., 3)``, angle in [0, pi]."""
    r = np.asarray(matrix, dtype=np.float64)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(cos)
    w = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    sin = np.sin(th)
    scale = np.where(th < 1e-6, 0.5, th / (2.0 * np.where(sin < 1e-12, 1.0, sin)))
    out = w * scale[..., None]
    near_pi = th > math.pi - 1e-4
    if np.any(near_pi):
        # sin(theta) -> 0 loses the axis in w: read it off the symmetric part instead
        flat_r, flat_out = r.reshape(-1, 3, 3), out.reshape(-1, 3)
        for i in np.flatnonzero(near_pi.reshape(-1)):
            ri = flat_r[i]
            c = float(np.clip((np.trace(ri) - 1.0) / 2.0, -1.0, 1.0))
            b = (ri + ri.T) / 2.0 - c * np.eye(3)
            j = int(np.argmax(np.diag(b)))
            axis = b[:, j] / math.sqrt(max(b[j, j] * (1.0 - c), 1e-300))
            wi = np.array([ri[2, 1] - ri[1, 2], ri[0, 2] - ri[2, 0], ri[1, 0] - ri[0, 1]])
            if axis @ wi < 0:
                axis = -axis
            flat_out[i] = math.acos(c) * axis / np.linalg.norm(axis)
        out = flat_out.reshape(out.shape)
    return out


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Smallest rotation matrix taking direction ``u`` to direction ``v`` (any lengths)."""
    u = u / np.linalg.norm(u)
    v = v / np.linalg.norm(v)
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(np.dot(u, v))
    if s < 1e-12:
        return np.eye(3)
    return rotvec_to_matrix(axis / s * math.atan2(s, c))


def rot_x(a: float) -> np.ndarray:
    """Rotation matrix of ``a`` rad about +X."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation matrix of ``a`` rad about +Z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_facing(direction_xy: Sequence[float]) -> float:
    """Yaw (radians about world +Z) that turns the body's +Y (facing) to ``direction_xy``.

    >>> round(yaw_facing((-1.0, 0.0)), 6)  # facing the water (-X): a quarter turn left
    1.570796
    """
    dx, dy = float(direction_xy[0]), float(direction_xy[1])
    return math.atan2(-dx, dy)


# --------------------------------------------------------------------------- joint helpers


def _side_sign(side: str) -> float:
    key = str(side).lower()
    if key in ("l", "left"):
        return 1.0
    if key in ("r", "right"):
        return -1.0
    raise ValueError(f"side must be 'l'/'left' or 'r'/'right', got {side!r}")


def hip_flex(angle: float) -> Vec3:
    """Hip flexion by ``angle`` rad (> 0: thigh forward, +Y, and up); either side."""
    return (float(angle), 0.0, 0.0)


def knee_bend(angle: float) -> Vec3:
    """Knee flexion by ``angle`` rad (> 0: shin and foot backward, -Y, and up); either side."""
    return (-float(angle), 0.0, 0.0)


def ankle_flex(angle: float) -> Vec3:
    """Ankle dorsiflexion by ``angle`` rad (> 0: toes up; < 0: plantarflexion, toes down)."""
    return (float(angle), 0.0, 0.0)


def shoulder_flex(angle: float) -> Vec3:
    """Shoulder flexion by ``angle`` rad (> 0: arm forward and up; pi/2 horizontal, pi overhead)."""
    return (float(angle), 0.0, 0.0)


def elbow_bend(angle: float) -> Vec3:
    """Elbow flexion by ``angle`` rad on top of the rest pose's (> 0: forearm forward and up)."""
    return (float(angle), 0.0, 0.0)


def shoulder_abduct(angle: float, side: str) -> Vec3:
    """Shoulder abduction by ``angle`` rad (> 0: arm sideways out and up) for side "l" or "r".

    Left: ``(0, +a, 0)`` (hand to -X); right: ``(0, -a, 0)`` (hand to +X).
    """
    return (0.0, _side_sign(side) * float(angle), 0.0)


def hip_abduct(angle: float, side: str) -> Vec3:
    """Hip abduction by ``angle`` rad (> 0: leg sideways out) for side "l" or "r" (signs as the shoulder)."""
    return (0.0, _side_sign(side) * float(angle), 0.0)


def spine_bend(angle: float) -> Vec3:
    """Forward flexion by ``angle`` rad at "spine", "chest" or "neck" (> 0: bend forward)."""
    return (-float(angle), 0.0, 0.0)


def spine_side_bend(angle: float) -> Vec3:
    """Lateral flexion by ``angle`` rad (> 0: towards the person's right, +X)."""
    return (0.0, float(angle), 0.0)


def spine_twist(angle: float) -> Vec3:
    """Axial twist by ``angle`` rad about +Z (> 0: the chest turns to the person's left)."""
    return (0.0, 0.0, float(angle))


def compose(*rotvecs: Sequence[float]) -> Vec3:
    """One rotation vector for ``exp(r1) @ exp(r2) @ ...``: the last acts first, all about the
    rest-pose body axes.

    ``compose(shoulder_flex(f), shoulder_abduct(a, "l"))`` raises the left arm
    out by ``a``, then swings that raised arm forward/up by ``f`` about the
    body's X axis. The order matters: raising the arm out to the side (90 deg)
    and then flexing it by 90 deg points it forward, while flexing first and
    then abducting points it up and to the left:

    >>> arm = np.array([0.0, 0.0, -1.0])  # the hanging arm
    >>> side_then_forward = compose(shoulder_flex(math.pi / 2), shoulder_abduct(math.pi / 2, "l"))
    >>> np.round(rotvec_to_matrix(side_then_forward) @ arm, 6) + 0.0
    array([-1.,  0.,  0.])
    >>> forward_then_side = compose(shoulder_abduct(math.pi / 2, "l"), shoulder_flex(math.pi / 2))
    >>> np.round(rotvec_to_matrix(forward_then_side) @ arm, 6) + 0.0
    array([0., 1., 0.])
    """
    nonzero = [r for r in rotvecs if any(float(x) != 0.0 for x in r)]
    if len(nonzero) <= 1:
        return tuple(float(x) for x in nonzero[0]) if nonzero else (0.0, 0.0, 0.0)  # type: ignore[return-value]
    m = np.eye(3)
    for r in nonzero:
        m = m @ rotvec_to_matrix(np.asarray(r, dtype=np.float64))
    return tuple(float(x) for x in matrix_to_rotvec(m))  # type: ignore[return-value]


def rest_pose() -> Pose:
    """The rest pose: every joint at zero rotation."""
    return {j: (0.0, 0.0, 0.0) for j in JOINTS}


def pose_to_array(pose: Mapping[str, Sequence[float]]) -> np.ndarray:
    """Validate a :data:`Pose` -> ``(len(JOINTS), 3)`` float64 rotation vectors (zeros where absent)."""
    if not isinstance(pose, Mapping):
        raise TypeError(f"a pose must be a dict joint -> rotation vector, got {type(pose).__name__}")
    out = np.zeros((len(JOINTS), 3))
    for name, rotvec in pose.items():
        if name not in JOINT_INDEX:
            raise ValueError(f"unknown joint {name!r}; known joints: {', '.join(JOINTS)}")
        try:
            vec = np.asarray(rotvec, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"joint {name!r}: rotation vector must be 3 numbers, got {rotvec!r}") from err
        if vec.shape != (3,):
            raise ValueError(f"joint {name!r}: rotation vector must have length 3 (axis-angle, radians), "
                             f"got shape {vec.shape}")
        if not np.all(np.isfinite(vec)):
            raise ValueError(f"joint {name!r}: rotation vector must be finite, got {rotvec!r}")
        out[JOINT_INDEX[name]] = vec
    return out


def array_to_pose(arr: np.ndarray) -> Pose:
    """``(len(JOINTS), 3)`` rotation vectors -> a :data:`Pose` of Python floats."""
    return {j: (float(arr[i, 0]), float(arr[i, 1]), float(arr[i, 2])) for i, j in enumerate(JOINTS)}


class PoseFrames(Sequence[Pose]):
    """A clip's poses kept as the ``(T, len(JOINTS), 3)`` float64 array of rotation
    vectors (radians) the motion computed, read as :data:`Pose` dicts.

    Skinning and forward kinematics take the array (:func:`pose_arrays`);
    the dicts are made only when read. ``array_to_pose`` and ``pose_to_array``
    carry a float64 through a Python float unchanged, so either way gives the
    same numbers. The array is a read-only copy.
    """

    __slots__ = ("_arrays",)

    def __init__(self, arrays: np.ndarray) -> None:
        a = np.array(arrays, dtype=np.float64)
        if a.ndim != 3 or a.shape[1:] != (len(JOINTS), 3):
            raise ValueError(f"pose frames must be (T, {len(JOINTS)}, 3) rotation vectors, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("pose frames must be finite rotation vectors")
        a.setflags(write=False)
        self._arrays = a

    @property
    def arrays(self) -> np.ndarray:
        """(T, len(JOINTS), 3) float64, read-only."""
        return self._arrays

    def __len__(self) -> int:
        return len(self._arrays)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [array_to_pose(q) for q in self._arrays[i]]
        return array_to_pose(self._arrays[i])

    def __eq__(self, other: object) -> bool:
        if isinstance(other, PoseFrames):
            return bool(np.array_equal(self._arrays, other._arrays))
        if isinstance(other, Sequence) and not isinstance(other, (str, bytes)):
            return list(self) == list(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]  # compared by value, like the list it stands for

    def __repr__(self) -> str:
        return f"PoseFrames({len(self)} frames)"


def pose_arrays(poses: Sequence[Pose]) -> np.ndarray:
    """``(T, len(JOINTS), 3)`` float64 rotation vectors of ``poses``: the array of
    :class:`PoseFrames` as it is, or each :data:`Pose` dict validated (:func:`pose_to_array`)."""
    if isinstance(poses, PoseFrames):
        return poses.arrays
    return np.stack([pose_to_array(q) for q in poses])


# --------------------------------------------------------------------------- building poses (internal)


def pose_from(entries: Mapping[str, Sequence[float]]) -> np.ndarray:
    """Joint name -> rotation vector entries as a (J, 3) array (zeros elsewhere); unchecked, for
    the motions' own entries (:func:`pose_to_array` validates a user's pose)."""
    out = np.zeros((len(JOINTS), 3))
    for k, v in entries.items():
        out[JOINT_INDEX[k]] = v
    return out


def rot_xy(ax: float, ay: float) -> Vec3:
    """Rotation vector of R_x(ax) @ R_y(ay), in closed form (a hot path of every pose)."""
    if ay == 0.0 or ax == 0.0:
        return (float(ax), float(ay), 0.0)
    cx, sx, cy, sy = math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay)
    # R = [[cy, 0, sy], [sx sy, cx, -sx cy], [-cx sy, sx, cx cy]]
    cos = min(max((cy + cx + cx * cy - 1.0) / 2.0, -1.0), 1.0)
    th = math.acos(cos)
    w = (sx + sx * cy, sy + cx * sy, sx * sy)  # (R21 - R12, R02 - R20, R10 - R01)
    sin = math.sin(th)
    if sin < 1e-6:  # only at ax, ay = +-pi: leave it to the general routine
        return compose(hip_flex(ax), (0.0, ay, 0.0))
    k = th / (2.0 * sin)
    return (w[0] * k, w[1] * k, w[2] * k)


def arm(side: str, flex: float, abduct: float, elbow: float) -> dict[str, Vec3]:
    """Shoulder raised out by ``abduct`` then swung forward/up by ``flex``; elbow bend; radians."""
    return {f"{side}_shoulder": rot_xy(flex, shoulder_abduct(abduct, side)[1]),
            f"{side}_elbow": elbow_bend(elbow)}


def leg(side: str, flex: float, knee: float, ankle: float = 0.0, abduct: float = 0.0) -> dict[str, Vec3]:
    """Hip out by ``abduct`` then flexed by ``flex``, knee bend, ankle dorsiflexion; radians."""
    return {f"{side}_hip": rot_xy(flex, hip_abduct(abduct, side)[1]),
            f"{side}_knee": knee_bend(knee), f"{side}_ankle": ankle_flex(ankle)}


def other_side(side: str) -> str:
    """The other side: "l" <-> "r"."""
    return "r" if side == "l" else "l"


def smoothstep(x: float) -> float:
    """0 -> 1 on [0, 1] with zero slope at both ends."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def blend(a: np.ndarray, b: np.ndarray, w: float | np.ndarray) -> np.ndarray:
    """Per-joint geodesic blend of two poses ``(J, 3)``: ``w = 0`` -> a, 1 -> b (``w``: a number
    or one weight per joint)."""
    if np.ndim(w) == 0:
        if w <= 0.0:
            return a
        if w >= 1.0:
            return b
    ra, rb = rotvec_to_matrix(np.stack([a, b]))  # one call for both: the same matrices, 0.8x the time
    d = matrix_to_rotvec(np.swapaxes(ra, -1, -2) @ rb)
    return matrix_to_rotvec(ra @ rotvec_to_matrix(np.reshape(w, (-1, 1)) * d))


@dataclasses.dataclass(frozen=True, eq=False)
class Wiggle:
    """Sinusoidal joint wiggles ``amp * sin(2 pi freq t + phase)``: amplitude (J, 3) rad,
    frequency (J, 3) Hz, phase (J, 3) rad; :meth:`sample` draws the frequencies and phases."""

    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray

    @classmethod
    def sample(cls, rng: np.random.Generator, amps: Mapping[str, Sequence[float]],
               freq_hz: tuple[float, float]) -> Wiggle:
        """Wiggles of amplitude ``amps[joint]`` (rad per axis) at frequencies uniform in ``freq_hz``
        and uniform phases; three frequencies, then three phases, per joint in ``amps`` order."""
        amp, freq, phase = (np.zeros((len(JOINTS), 3)) for _ in range(3))
        for name, a in amps.items():
            j = JOINT_INDEX[name]
            amp[j] = a
            freq[j] = rng.uniform(freq_hz[0], freq_hz[1], 3)
            phase[j] = rng.uniform(0.0, 2.0 * math.pi, 3)
        return cls(amp, freq, phase)

    def __call__(self, t: float) -> np.ndarray:
        return self.amp * np.sin(2.0 * math.pi * self.freq * t + self.phase)
