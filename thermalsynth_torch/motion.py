"""Procedural motions of one person at a harbour quay edge (paper 3.2 / 3.5).

The paper animates Mixamo characters in Unity ("walking, running, jumping,
falling, etc."); this module replaces those animations with small procedural,
physically plausible motions, sampled per clip and evaluated at ``T``
timestamps ``frame_interval_s`` apart. numpy only: the body mesh comes from
:mod:`thermalsynth_torch.people`, which implements the same pose convention.

World frame (fixed)
-------------------
Metres, right-handed, Z up. The quay surface is the plane Z = 0 for X >= 0;
the stone edge is the line X = 0; the water is X < 0 with its surface at
Z = -drop (``MotionParams.drop_m`` > 0). The quay wall runs from the edge
(X = 0, Z = 0) down to its foot at (X = -wall_batter, Z = -drop)
(``MotionParams.wall_batter_m``, 0 = vertical wall; same as
``thermalsynth_torch.scene``). Y runs along the quay. Water is deep: what is
below Z = -drop is under water and hidden by the renderer's water plane.

Body frame (fixed, same as :mod:`thermalsynth_torch.people`)
------------------------------------------------------------
Metres, origin on the floor midway between the feet in the standing rest pose,
+Z up, the person faces +Y, +X is the person's RIGHT side (the left hand is at
-X). Rest pose: standing, arms hanging down (upper arms :data:`ARM_HANG_DEG`
out to the side, elbows bent :data:`ELBOW_REST_DEG` forward, as the body model).
``MotionClip.body_to_world[t]`` maps body-frame points to world points:
``p_world = R @ p_body + t``.

Pose convention
---------------
``Pose = dict[str, (rx, ry, rz)]``: axis-angle rotation vectors in radians at
the joints of :data:`JOINTS`, in BODY-FRAME axes of the rest pose, composed
along the chain as in SMPL (a joint's global rotation is its parent's global
rotation times its own; the pelvis is the root and carries no rotation: the
whole-body orientation is ``body_to_world``). Signs follow the right-hand rule
about the body axes; the helpers below produce them:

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

Stick figure and body proportions
---------------------------------
Physics and label geometry use :func:`stick_figure`, a forward-kinematics
skeleton with segment lengths as fractions of the body height ``H``
(Drillis & Contini / Winter anthropometry, :data:`SEGMENT_FRACTIONS`): leg (hip
joint to floor) 0.530, torso + head 0.470, thigh 0.245, shank 0.246, ankle
height 0.039, foot 0.145 (heel 0.035 behind, toe 0.110 ahead of the ankle),
upper arm 0.188, forearm 0.145, hand 0.108, shoulder height 0.818, shoulder
half-width 0.129, hip-joint half-spacing 0.055. The centre of mass (COM) is
the body-frame point (0, 0, 0.55 H), carried rigidly by the pelvis: limb
articulation moves the true COM by a few centimetres, which is ignored, so
the ballistic flight below is exact for this point.

Motions
-------
Fall kinds (label 1, :data:`FALL_KINDS`):

* ``trip_topple``: walks towards the edge (up to 45 deg off square); at the
  onset the stance foot's toe is at the edge, the other foot steps forward into
  the void and the body topples forward over the caught toe;
* ``slip_backwards``: stands with the back to the water, heels at the edge; the
  heels slip off and the body falls backwards about them;
* ``jump_feet_first`` / ``dive_head_first``: stands facing the water, squats
  and pushes off the planted toes (take-off 2-4 m/s, scaled down for children
  by sqrt(H / 1.75 m); elevation 15-55 deg for jumps, 5-35 deg for dives), then
  enters feet first (pitch -15..20 deg) or head first (100-170 deg);
* ``stumble_sideways``: walks along the edge, staggers and rolls sideways over
  the water-side foot into the water.

No-fall kinds (label 0, :data:`NO_FALL_KINDS`): ``empty`` (no person:
``person_present`` is False, identity transforms, rest poses), ``walk``,
``run``, ``stand``, ``sit_edge`` (sitting on the edge stone, legs dangling over
the water, tucked forward where the wall is low or battered), ``lean_over``
(toes at the edge, bent forward at the hips over the water), ``walk_near_edge``
(0.3-0.8 m from the edge, parallel to it). In-water kind (label 2 "in_water",
:data:`IN_WATER_KINDS`): ``swim`` (already in the water: treading water, or a
head-up breaststroke along the quay; neither a fall nor a person on the quay:
the dataset decides how to map it; :func:`has_left_quay` is True for it).

Physics
-------
Before leaving the quay the feet are on it. Walking and running: IK legs, the
stance foot planted (cadence 1.8-2.0 steps/s walking, 2.8-3.2 running, rising
with speed and, at equal speed, with shorter legs as sqrt(1.75 m / H)).
Topples: the body turns about the toe / heels / foot at the edge as a rigid
inverted pendulum from the walking, slipping or staggering momentum, and is
released when the contact would have to pull (heels of a backward slip hold on
until 57-83 deg); the contact is dragged to the very edge by then. Jumps: the
COM follows a prescribed squat and push that ends at the take-off velocity,
the legs solved by IK with the toes planted. After leaving, the COM flies
ballistically under ``g`` (``z = z0 + vz t - g t^2 / 2``) with a constant
angular velocity, both taken from the motion at release, so the trajectory is
continuous (a trip leaves at ~2-3.5 m/s). Where that flight would swing a limb
through the quay edge, the edge kicks the body off (less spin, an outward
push; rare, recorded in ``info``). When the COM reaches the water surface the
body decelerates (critically damped, 0.25-0.45 s, a brief plunge) towards a
floating depth (COM 0.25-0.35 H under the surface: head and shoulders out),
turns upright and treads water, bobbing.

No-fall rule (what tests and the dataset may rely on): no stick-figure
keypoint of a no-fall body goes below Z = -0.05 m, except the leg keypoints of
``sit_edge`` (:data:`SIT_EDGE_HANGING_KEYPOINTS`), which hang over the water
(X < 0, in front of the wall) and stay above the water surface Z = -drop; the
COM of a no-fall body never leaves the quay (:func:`has_left_quay` is False).

Frame interval
--------------
Default ``frame_interval_s = 0.04`` s (25 FPS). The real test samples (the
Intentional Fall and Dummy sets, paper 4.1) stack three CONSECUTIVE frames of
25/30 FPS thermal video (Table 1), and the paper's own synthetic samples are
three consecutive frames of Unity animations: the person moves only a few
pixels between the stacked channels, and a classifier that learns from the
colour fringes of 0.2 s spacing would see a different signal at test time.
The LTD backgrounds are 1 FPS (paper 3.1), but they only set how the
background changes between channels, not the person. A fall from a 1-2.5 m
quay lasts ~0.5-0.9 s from release to water entry, so short spacing cannot
"miss" it by itself: the fall phase (``start`` / ``mid_air`` / ``splash``) is
sampled explicitly and the T frames are placed around an anchor inside that
phase. For longer spacings (e.g. 0.2 s, to show more motion per sample, or a
subsampled test set) set ``frame_interval_s``, or ``frame_interval_range_s``
to draw the spacing per clip (e.g. ``(1/30, 0.2)``).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping, Sequence

import numpy as np

Vec3 = tuple[float, float, float]
Pose = dict[str, Vec3]

# --------------------------------------------------------------------------- kinds and labels

FALL_KINDS: tuple[str, ...] = (
    "trip_topple", "slip_backwards", "jump_feet_first", "dive_head_first", "stumble_sideways",
)
"""Motions that end in the water (label 1)."""

NO_FALL_KINDS: tuple[str, ...] = (
    "empty", "walk", "run", "stand", "sit_edge", "lean_over", "walk_near_edge",
)
"""Motions that stay on the quay, or no person (label 0)."""

IN_WATER_KINDS: tuple[str, ...] = ("swim",)
"""A person already in the water (label 2, "in_water")."""

MOTION_KINDS: tuple[str, ...] = FALL_KINDS + NO_FALL_KINDS + IN_WATER_KINDS
"""Every kind :func:`sample_motion` knows."""

LABEL_NAMES: dict[int, str] = {0: "no_fall", 1: "fall", 2: "in_water"}
MOTION_LABELS: dict[str, int] = {
    **{k: 1 for k in FALL_KINDS}, **{k: 0 for k in NO_FALL_KINDS}, **{k: 2 for k in IN_WATER_KINDS},
}
"""Label of each kind (see :data:`LABEL_NAMES`); the dataset decides the final
label from the rendering, these are the motion's intent."""

FALL_PHASES: tuple[str, ...] = ("start", "mid_air", "splash")
"""Parts of a fall the frames can cover (weights: ``MotionParams.fall_phase_weights``);
``sample_motion(..., phase="full")`` also starts the clip just before the onset."""

# --------------------------------------------------------------------------- skeleton

JOINTS: tuple[str, ...] = (
    "spine", "chest", "neck",
    "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
    "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle",
)
"""Joints a :data:`Pose` rotates (same names and order as ``people.JOINTS``)."""
_JI = {name: i for i, name in enumerate(JOINTS)}

ARM_HANG_DEG = 6.0
"""Rest pose: upper arms this far out from the vertical (as ``people.ARM_HANG_DEG``)."""
ELBOW_REST_DEG = 12.0
"""Rest pose: elbow flexion, forearm forward (as ``people.ELBOW_REST_DEG``)."""

SEGMENT_FRACTIONS: dict[str, float] = {
    "leg": 0.530, "torso_head": 0.470, "thigh": 0.245, "shank": 0.246, "ankle_height": 0.039,
    "foot": 0.145, "heel_behind_ankle": 0.035, "toe_ahead_of_ankle": 0.110,
    "upper_arm": 0.188, "forearm": 0.145, "hand": 0.108, "shoulder_height": 0.818,
    "shoulder_half_width": 0.129, "hip_half_width": 0.055, "neck_base_height": 0.830,
    "head_centre_height": 0.935,
}
"""Segment lengths and heights as fractions of the body height (documented above)."""

COM_HEIGHT_FRACTION = 0.55
"""Centre of mass: body-frame point (0, 0, 0.55 H), rigid with the pelvis."""

_LEG = SEGMENT_FRACTIONS["thigh"] + SEGMENT_FRACTIONS["shank"]  # hip joint -> ankle, fraction of H
_HIP_Z = SEGMENT_FRACTIONS["leg"]
_ANKLE_Z = SEGMENT_FRACTIONS["ankle_height"]


def _rest_keypoints() -> dict[str, np.ndarray]:
    """Rest-pose keypoints in the body frame, fractions of the height."""
    f = SEGMENT_FRACTIONS
    kp: dict[str, np.ndarray] = {}
    kp["pelvis"] = np.array([0.0, 0.0, _HIP_Z])
    kp["spine"] = np.array([0.0, 0.0, 0.600])
    kp["chest"] = np.array([0.0, 0.0, 0.720])
    kp["neck"] = np.array([0.0, 0.0, f["neck_base_height"]])
    kp["head"] = np.array([0.0, 0.010, f["head_centre_height"]])
    kp["head_top"] = np.array([0.0, 0.0, 1.0])
    hang, elb = math.radians(ARM_HANG_DEG), math.radians(ELBOW_REST_DEG)
    for s, sx in (("l", -1.0), ("r", 1.0)):
        sh = np.array([sx * f["shoulder_half_width"], 0.0, f["shoulder_height"]])
        upper = np.array([sx * math.sin(hang), 0.0, -math.cos(hang)])
        # the forearm is the upper-arm direction bent forward by the rest elbow flexion
        fore = np.array([sx * math.sin(hang) * math.cos(elb), math.sin(elb), -math.cos(hang) * math.cos(elb)])
        fore /= np.linalg.norm(fore)
        kp[f"{s}_shoulder"] = sh
        kp[f"{s}_elbow"] = sh + f["upper_arm"] * upper
        kp[f"{s}_wrist"] = kp[f"{s}_elbow"] + f["forearm"] * fore
        kp[f"{s}_hand"] = kp[f"{s}_wrist"] + f["hand"] * fore
        hx = sx * f["hip_half_width"]
        kp[f"{s}_hip"] = np.array([hx, 0.0, _HIP_Z])
        kp[f"{s}_knee"] = np.array([hx, 0.0, _HIP_Z - f["thigh"]])
        kp[f"{s}_ankle"] = np.array([hx, 0.0, _ANKLE_Z])
        kp[f"{s}_heel"] = np.array([hx, -f["heel_behind_ankle"], 0.0])
        kp[f"{s}_toe"] = np.array([hx, f["toe_ahead_of_ankle"], 0.0])
    return kp


_REST_KP = _rest_keypoints()
KEYPOINTS: tuple[str, ...] = tuple(_REST_KP)
"""Stick-figure keypoints returned by :func:`stick_figure`."""
_KI = {name: i for i, name in enumerate(KEYPOINTS)}
_REST = np.stack([_REST_KP[k] for k in KEYPOINTS])

# (joint, parent joint or None for the pelvis, pivot keypoint, keypoints the joint's segment carries)
_CHAIN: tuple[tuple[str, str | None, str, tuple[str, ...]], ...] = (
    ("spine", None, "spine", ("chest",)),
    ("chest", "spine", "chest", ("neck", "l_shoulder", "r_shoulder")),
    ("neck", "chest", "neck", ("head", "head_top")),
    ("l_shoulder", "chest", "l_shoulder", ("l_elbow",)),
    ("l_elbow", "l_shoulder", "l_elbow", ("l_wrist", "l_hand")),
    ("r_shoulder", "chest", "r_shoulder", ("r_elbow",)),
    ("r_elbow", "r_shoulder", "r_elbow", ("r_wrist", "r_hand")),
    ("l_hip", None, "l_hip", ("l_knee",)),
    ("l_knee", "l_hip", "l_knee", ("l_ankle",)),
    ("l_ankle", "l_knee", "l_ankle", ("l_heel", "l_toe")),
    ("r_hip", None, "r_hip", ("r_knee",)),
    ("r_knee", "r_hip", "r_knee", ("r_ankle",)),
    ("r_ankle", "r_knee", "r_ankle", ("r_heel", "r_toe")),
)
_CHAIN_IDX = tuple(
    (_JI[j], None if p is None else _JI[p], _KI[piv], np.array([_KI[c] for c in ch]),
     _REST[[_KI[c] for c in ch]] - _REST[_KI[piv]])
    for j, p, piv, ch in _CHAIN
)

SIT_EDGE_HANGING_KEYPOINTS: tuple[str, ...] = tuple(
    f"{s}_{k}" for s in ("l", "r") for k in ("knee", "ankle", "heel", "toe")
)
"""Keypoints of a ``sit_edge`` body that may hang below the quay level (over the water)."""

FOOT_KEYPOINTS: tuple[str, ...] = ("l_heel", "l_toe", "r_heel", "r_toe")
_FOOT = np.array([_KI[k] for k in FOOT_KEYPOINTS])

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


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_facing(direction_xy: Sequence[float]) -> float:
    """Yaw (radians about world +Z) that turns the body's +Y (facing) to ``direction_xy``."""
    dx, dy = float(direction_xy[0]), float(direction_xy[1])
    return math.atan2(-dx, dy)


# --------------------------------------------------------------------------- pose helpers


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
    rest-pose body axes. ``compose(shoulder_flex(f), shoulder_abduct(a, "l"))`` raises the left
    arm out by ``a``, then swings that raised arm forward/up by ``f`` about the body's X axis."""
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
    """A :data:`Pose` -> ``(len(JOINTS), 3)`` float64 rotation vectors (zeros where absent)."""
    out = np.zeros((len(JOINTS), 3))
    for name, vec in pose.items():
        if name not in _JI:
            raise ValueError(f"unknown joint {name!r}; known joints: {', '.join(JOINTS)}")
        v = np.asarray(vec, dtype=np.float64)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"joint {name!r}: rotation vector must be 3 finite numbers, got {vec!r}")
        out[_JI[name]] = v
    return out


def array_to_pose(arr: np.ndarray) -> Pose:
    """``(len(JOINTS), 3)`` rotation vectors -> a :data:`Pose` of Python floats."""
    return {j: (float(arr[i, 0]), float(arr[i, 1]), float(arr[i, 2])) for i, j in enumerate(JOINTS)}


# --------------------------------------------------------------------------- forward kinematics


def _fk(pose_arr: np.ndarray, height: float) -> np.ndarray:
    """Rotation vectors ``(..., J, 3)`` -> body-frame keypoints ``(..., K, 3)`` in metres."""
    pose_arr = np.asarray(pose_arr, dtype=np.float64)
    batch = pose_arr.shape[:-2]
    local = rotvec_to_matrix(pose_arr)
    pts = np.broadcast_to(_REST * height, batch + _REST.shape).copy()
    glob: dict[int, np.ndarray] = {}
    for j, parent, pivot, children, offsets in _CHAIN_IDX:
        g = local[..., j, :, :] if parent is None else glob[parent] @ local[..., j, :, :]
        glob[j] = g
        # (c, 3) @ (..., 3, 3)^T: the segment's rest offsets turned by g (matmul, not
        # einsum: this loop runs ~30 times per sampled fall)
        pts[..., children, :] = pts[..., pivot, None, :] + (offsets * height) @ np.swapaxes(g, -1, -2)
    return pts


def stick_figure(pose: Mapping[str, Sequence[float]], body_height_m: float) -> dict[str, np.ndarray]:
    """Body-frame keypoints (metres, :data:`KEYPOINTS`) of ``pose`` for a person ``body_height_m`` tall.

    Same joint conventions as the body model; missing joints are at rest.
    """
    h = _check_height(body_height_m)
    pts = _fk(pose_to_array(pose), h)
    return {k: pts[i].copy() for i, k in enumerate(KEYPOINTS)}


def _com_body(height: float) -> np.ndarray:
    """The COM in the body frame (metres): 0.55 H above the floor, rigid with the pelvis."""
    return np.array([0.0, 0.0, COM_HEIGHT_FRACTION * height])


# --------------------------------------------------------------------------- parameters


@dataclasses.dataclass(frozen=True)
class MotionParams:
    """How motions are sampled. Metres, seconds, m/s, degrees where named ``_deg``.

    ``frame_interval_s`` (default 0.04 s = 25 FPS) is the spacing of the T
    frames: the real test sets stack three consecutive 25/30 FPS frames (see
    the module docstring); ``frame_interval_range_s`` draws it per clip
    instead. ``fall_phase_weights`` weigh which part of a fall the frames cover
    (:data:`FALL_PHASES`: onset on the quay, in the air, the splash and first
    ``splash_window_s`` in the water). ``quay_y_range`` is where along the quay
    people appear (the LTD camera sees Y ~ 15-55 m of edge), ``quay_x_range_m``
    how far from the edge people walk, run or stand, ``near_edge_x_range_m``
    the body origin's distance from the edge for ``walk_near_edge``,
    ``edge_gap_range_m`` the gap between the edge and the feet at a fall's
    onset, at ``lean_over`` and before jumps. ``wall_batter_m``: the quay wall's
    foot lies this far beyond the edge (as the scene's ``wall_batter_m``; pass
    it on, so no limb is put through a sloped wall). Jumps: take-off speed,
    elevation above the horizontal and trunk lean at take-off; dives also the
    pitch at water entry (90 = horizontal, 180 = vertical head down).
    ``float_depth_range``: COM depth under the surface when floating, fraction
    of the height; ``water_stop_time_range_s``: time constant of the stop in
    the water; ``swim_x_range_m``: where swimmers are (X < 0). Default phase
    weights, 3 frames at 0.04 s: "start" clips keep the COM above the quay
    level (:func:`has_left_quay` False), about half of "mid_air" ones and all
    "splash" ones have left it. ``kind_weights``: ``((kind, weight), ...)`` for
    :func:`sample_kind` (unnamed kinds weigh 1).
    """

    frame_interval_s: float = 0.04
    frame_interval_range_s: tuple[float, float] | None = None
    drop_m: float = 2.5
    wall_batter_m: float = 0.0
    gravity_m_s2: float = 9.81
    walk_speed_range_m_s: tuple[float, float] = (1.0, 1.8)
    run_speed_range_m_s: tuple[float, float] = (2.5, 5.0)
    walk_cadence_range_steps_s: tuple[float, float] = (1.8, 2.0)
    run_cadence_range_steps_s: tuple[float, float] = (2.8, 3.2)
    quay_y_range: tuple[float, float] = (12.0, 58.0)
    quay_x_range_m: tuple[float, float] = (0.8, 12.0)
    near_edge_x_range_m: tuple[float, float] = (0.3, 0.8)
    edge_gap_range_m: tuple[float, float] = (0.0, 0.15)
    jump_speed_range_m_s: tuple[float, float] = (2.0, 4.0)
    jump_elevation_range_deg: tuple[float, float] = (15.0, 55.0)
    dive_elevation_range_deg: tuple[float, float] = (5.0, 35.0)
    jump_lean_range_deg: tuple[float, float] = (10.0, 35.0)
    dive_lean_range_deg: tuple[float, float] = (30.0, 60.0)
    dive_entry_pitch_range_deg: tuple[float, float] = (100.0, 170.0)
    fall_phase_weights: tuple[float, float, float] = (0.2, 0.5, 0.3)
    splash_window_s: float = 0.6
    float_depth_range: tuple[float, float] = (0.25, 0.35)
    water_stop_time_range_s: tuple[float, float] = (0.25, 0.45)
    swim_x_range_m: tuple[float, float] = (-8.0, -1.0)
    kind_weights: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"MotionParams.{name} must be a finite number > 0, got {v!r}")

        def span(name: str, lo: float = -math.inf, hi: float = math.inf) -> None:
            v = getattr(self, name)
            try:
                a, b = (float(x) for x in v)
            except (TypeError, ValueError) as err:
                raise ValueError(f"MotionParams.{name} must be a (low, high) pair, got {v!r}") from err
            if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
                raise ValueError(f"MotionParams.{name} must satisfy {lo} <= low <= high <= {hi}, got {v!r}")

        for name in ("frame_interval_s", "drop_m", "gravity_m_s2", "splash_window_s"):
            positive(name)
        if not (isinstance(self.wall_batter_m, (int, float)) and 0.0 <= self.wall_batter_m < math.inf):
            raise ValueError(f"MotionParams.wall_batter_m must be >= 0, got {self.wall_batter_m!r}")
        if self.frame_interval_range_s is not None:
            span("frame_interval_range_s", 1e-6)
        span("walk_speed_range_m_s", 0.1, 3.0)
        span("run_speed_range_m_s", 1.5, 10.0)
        span("walk_cadence_range_steps_s", 0.5, 4.0)
        span("run_cadence_range_steps_s", 1.5, 5.0)
        span("quay_y_range")
        span("quay_x_range_m", 0.3)
        span("near_edge_x_range_m", 0.15)
        span("edge_gap_range_m", 0.0, 1.0)
        span("jump_speed_range_m_s", 0.5, 10.0)
        span("jump_elevation_range_deg", 0.0, 80.0)
        span("dive_elevation_range_deg", -30.0, 80.0)
        span("jump_lean_range_deg", 0.0, 80.0)
        span("dive_lean_range_deg", 0.0, 85.0)
        span("dive_entry_pitch_range_deg", 45.0, 200.0)
        span("float_depth_range", 0.1, 0.5)
        span("water_stop_time_range_s", 0.05, 3.0)
        span("swim_x_range_m", -math.inf, -0.2)
        w = self.fall_phase_weights
        if (len(w) != len(FALL_PHASES) or any(not math.isfinite(x) or x < 0 for x in w) or sum(w) <= 0):
            raise ValueError(f"MotionParams.fall_phase_weights must be {len(FALL_PHASES)} weights >= 0 "
                             f"with a positive sum (for {FALL_PHASES}), got {w!r}")
        for item in self.kind_weights:
            if len(item) != 2 or item[0] not in MOTION_KINDS or not (item[1] >= 0 and math.isfinite(item[1])):
                raise ValueError(f"MotionParams.kind_weights: bad entry {item!r}; want (kind, weight >= 0) "
                                 f"with kind one of {', '.join(MOTION_KINDS)}")

    def kind_weight(self, kind: str) -> float:
        return float(dict(self.kind_weights).get(kind, 1.0))


# --------------------------------------------------------------------------- the clip


@dataclasses.dataclass(frozen=True, eq=False)
class MotionClip:
    """One sampled motion at ``T`` frames.

    ``times_s`` (T,) seconds from the first frame; ``body_to_world`` (T, 4, 4)
    float64 rigid transforms (body frame -> world, metres); ``poses`` T
    :data:`Pose` dicts; ``events`` seconds on the same clock (may lie outside
    the clip): falls have ``t_onset`` (the fall starts: trip, slip, stumble,
    crouch), ``t_leave_quay`` (the feet lose the quay), ``t_cross_edge`` (the
    COM crosses X = 0), ``t_water_contact`` (the lowest keypoint reaches the
    water surface) and ``t_com_entry`` (the COM reaches it: end of the
    ballistic flight). ``phase`` is the fall phase the frames were placed in
    (None for other kinds). ``person_present`` is False for ``empty``.
    ``info`` holds the sampled scalars (speed, yaw, variant, ...).
    """

    kind: str
    label: int
    times_s: np.ndarray
    body_to_world: np.ndarray
    poses: list[Pose]
    events: dict[str, float]
    body_height_m: float
    frame_interval_s: float
    drop_m: float
    wall_batter_m: float
    phase: str | None = None
    person_present: bool = True
    info: dict[str, float | str] = dataclasses.field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.times_s)


# --------------------------------------------------------------------------- small tools

_State = tuple[np.ndarray, np.ndarray, np.ndarray]  # R (3, 3), origin (3,), pose (J, 3)


def _smoothstep(x: float) -> float:
    """0 -> 1 on [0, 1] with zero slope at both ends."""
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    """One uniform draw in [lo, hi)."""
    return float(rng.uniform(lo, hi))


def _urange(rng: np.random.Generator, r: Sequence[float]) -> float:
    """One uniform draw in the (low, high) range ``r``."""
    return float(rng.uniform(r[0], r[1]))


def _blend(a: np.ndarray, b: np.ndarray, w: float | np.ndarray) -> np.ndarray:
    """Per-joint geodesic blend of two poses ``(J, 3)``: ``w = 0`` -> a, 1 -> b (``w``: a number
    or one weight per joint)."""
    if np.ndim(w) == 0:
        if w <= 0.0:
            return a
        if w >= 1.0:
            return b
    ra, rb = rotvec_to_matrix(a), rotvec_to_matrix(b)
    d = matrix_to_rotvec(np.swapaxes(ra, -1, -2) @ rb)
    return matrix_to_rotvec(ra @ rotvec_to_matrix(np.reshape(w, (-1, 1)) * d))


def _pose(entries: Mapping[str, Sequence[float]]) -> np.ndarray:
    """Joint name -> rotation vector entries as a (J, 3) array (zeros elsewhere)."""
    out = np.zeros((len(JOINTS), 3))
    for k, v in entries.items():
        out[_JI[k]] = v
    return out


def _rot_xy(ax: float, ay: float) -> Vec3:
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


def _arm(side: str, flex: float, abduct: float, elbow: float) -> dict[str, Vec3]:
    """Shoulder raised out by ``abduct`` then swung forward/up by ``flex``; elbow bend; radians."""
    return {f"{side}_shoulder": _rot_xy(flex, shoulder_abduct(abduct, side)[1]),
            f"{side}_elbow": elbow_bend(elbow)}


def _leg(side: str, flex: float, knee: float, ankle: float = 0.0, abduct: float = 0.0) -> dict[str, Vec3]:
    """Hip out by ``abduct`` then flexed by ``flex``, knee bend, ankle dorsiflexion; radians."""
    return {f"{side}_hip": _rot_xy(flex, hip_abduct(abduct, side)[1]),
            f"{side}_knee": knee_bend(knee), f"{side}_ankle": ankle_flex(ankle)}


def _other(side: str) -> str:
    """The other side: "l" <-> "r"."""
    return "r" if side == "l" else "l"


class _Osc:
    """Random sinusoidal joint wiggles: amplitude (J, 3) rad, frequency Hz, phase rad."""

    def __init__(self, rng: np.random.Generator, amps: Mapping[str, Sequence[float]],
                 freq_hz: tuple[float, float]) -> None:
        self.amp = np.zeros((len(JOINTS), 3))
        self.freq = np.zeros((len(JOINTS), 3))
        self.phase = np.zeros((len(JOINTS), 3))
        for name, a in amps.items():
            j = _JI[name]
            self.amp[j] = a
            self.freq[j] = rng.uniform(freq_hz[0], freq_hz[1], 3)
            self.phase[j] = rng.uniform(0.0, 2.0 * math.pi, 3)

    def __call__(self, t: float) -> np.ndarray:
        return self.amp * np.sin(2.0 * math.pi * self.freq * t + self.phase)


def _wall_x(z: np.ndarray, drop: float, batter: float) -> np.ndarray:
    """X of the quay wall face at height ``z`` (<= 0): 0 at the edge, -batter at the water line."""
    return -batter * np.clip(-np.asarray(z, dtype=np.float64) / drop, 0.0, 1.0)


# --------------------------------------------------------------------------- gait


def _leg_ik(y: float, z: float, thigh: float, shank: float) -> tuple[float, float]:
    """Sagittal two-link IK: ankle at (y forward, z up) from the hip -> (hip flexion, knee bend), rad.

    The knee points forward; an unreachable target is clamped to the reach.
    """
    d = min(max(math.hypot(y, z), 0.25 * (thigh + shank)), 0.9999 * (thigh + shank))
    interior = math.acos(max(-1.0, min(1.0, (thigh**2 + shank**2 - d * d) / (2 * thigh * shank))))
    toward = math.atan2(y, -z)
    lift = math.acos(max(-1.0, min(1.0, (thigh**2 + d * d - shank**2) / (2 * thigh * d))))
    return toward + lift, math.pi - interior


@dataclasses.dataclass(frozen=True)
class _Gait:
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

    @property
    def period(self) -> float:
        return 2.0 / self.cadence

    @property
    def leg(self) -> float:
        return _LEG * self.height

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

    def eval(self, t: float) -> tuple[np.ndarray, float]:
        h = self.height
        thigh, shank = SEGMENT_FRACTIONS["thigh"] * h, SEGMENT_FRACTIONS["shank"] * h
        u_l = (t / self.period + self.phase0) % 1.0
        phases = {"l": u_l, "r": (u_l + 0.5) % 1.0}
        tracks = {s: self._leg_track(u) for s, u in phases.items()}
        d = self._hip_height(u_l, tracks)
        e2 = max(self.excursion / 2.0, 1e-6)
        q: dict[str, Sequence[float]] = {}
        for s, (_, y, lift) in tracks.items():
            alpha, kappa = _leg_ik(y, -(d - lift), thigh, shank)
            q.update(_leg(s, alpha, kappa, ankle=kappa - alpha))  # ankle keeps the foot level
            swing = max(-1.0, min(1.0, y / e2))  # +1: this foot forward
            # the arm swings against the same-side leg
            q.update(_arm(s, -self.arm_amp * swing, math.radians(6.0), self.elbow
                          + 0.4 * self.arm_amp * max(0.0, -swing)))
        swing_l = max(-1.0, min(1.0, tracks["l"][1] / e2))
        q["spine"] = spine_bend(self.lean)
        q["chest"] = spine_twist(self.twist * swing_l)
        q["neck"] = spine_bend(-0.5 * self.lean)
        return _pose(q), d - self.leg  # origin height: stance ankle at ankle height


def _sample_gait(rng: np.random.Generator, p: MotionParams, height: float, speed: float,
                 running: bool, phase0: float) -> _Gait:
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
    cadence = (c_lo + (c_hi - c_lo) * x) * froude * _u(rng, 0.97, 1.03)
    if running:
        duty = min(max(0.42 - 0.04 * (speed - 2.5), 0.28), 0.42)
        return _Gait(height, speed, cadence, duty, _u(rng, 0.10, 0.17) * height, phase0,
                     arm_amp=_u(rng, 0.45, 0.8), elbow=_u(rng, 1.2, 1.6), lean=_u(rng, 0.08, 0.2),
                     twist=_u(rng, 0.05, 0.15), running=True, g=p.gravity_m_s2)
    return _Gait(height, speed, cadence, _u(rng, 0.58, 0.62), _u(rng, 0.04, 0.06) * height, phase0,
                 arm_amp=_u(rng, 0.2, 0.4), elbow=_u(rng, 0.05, 0.35), lean=_u(rng, 0.02, 0.08),
                 twist=_u(rng, 0.03, 0.08), running=False, g=p.gravity_m_s2)


# --------------------------------------------------------------------------- standing


def _idle_pose(rng: np.random.Generator) -> tuple[Callable[[float], np.ndarray], str]:
    """Standing still: an arm variant plus slow sway and looking around."""
    variant = str(rng.choice(["hang", "hang", "hips", "phone", "behind"]))
    q: dict[str, Sequence[float]] = {}
    if variant == "hang":
        for s in "lr":
            q.update(_arm(s, _u(rng, -0.1, 0.15), _u(rng, 0.0, 0.12), _u(rng, 0.0, 0.3)))
    elif variant == "hips":
        for s in "lr":
            q.update(_arm(s, _u(rng, -0.3, 0.0), _u(rng, 0.5, 0.8), _u(rng, 1.2, 1.7)))
    elif variant == "phone":
        s = str(rng.choice(["l", "r"]))
        q.update(_arm(s, _u(rng, 0.4, 0.8), _u(rng, 0.0, 0.2), _u(rng, 1.4, 1.9)))
        q.update(_arm(_other(s), _u(rng, -0.1, 0.1), _u(rng, 0.0, 0.1), _u(rng, 0.0, 0.3)))
        q["neck"] = spine_bend(_u(rng, 0.3, 0.6))
    else:  # hands behind the back
        for s in "lr":
            q.update(_arm(s, _u(rng, -0.6, -0.35), _u(rng, 0.1, 0.25), _u(rng, 0.6, 1.0)))
    base = _pose(q)
    osc = _Osc(rng, {"spine": (0.02, 0.03, 0.05), "neck": (0.08, 0.05, 0.4),
                     "l_shoulder": (0.05, 0.03, 0.0), "r_shoulder": (0.05, 0.03, 0.0)}, (0.05, 0.3))
    return (lambda t: base + osc(t)), variant


def _ground_origin(rot: np.ndarray, pose_arr: np.ndarray, height: float, anchor_kp: Sequence[str],
                   anchor_world_xy: Sequence[float]) -> np.ndarray:
    """Body origin that puts the mean of ``anchor_kp`` at ``anchor_world_xy`` and the lowest foot
    keypoint on the quay surface (Z = 0)."""
    kp = _fk(pose_arr, height) @ rot.T
    a = kp[[_KI[k] for k in anchor_kp]].mean(axis=0)
    z = -kp[_FOOT, 2].min()
    return np.array([anchor_world_xy[0] - a[0], anchor_world_xy[1] - a[1], z])


# --------------------------------------------------------------------------- motions


@dataclasses.dataclass
class _Motion:
    """A motion as a function of time (seconds on the motion's own clock)."""

    state: Callable[[float], _State]
    events: dict[str, float]
    info: dict[str, float | str]
    person_present: bool = True


def _builder_empty(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
    """No person: identity transforms, rest poses, ``person_present`` False."""
    rest = np.zeros((len(JOINTS), 3))
    return _Motion(lambda t: (np.eye(3), np.zeros(3), rest), {}, {}, person_present=False)


def _straight_path(rng: np.random.Generator, p: MotionParams, speed: float, span: float,
                   x_range: Sequence[float], max_dev_rad: float, away_only: bool) -> tuple[np.ndarray, np.ndarray]:
    """A path along the quay: position at the clip's middle (x, y) and the unit direction (x, y).

    Mostly along +/-Y, up to ``max_dev_rad`` off (towards the quay only with
    ``away_only``); the deviation and the middle are chosen so the whole clip
    stays within ``x_range`` (metres from the edge).
    """
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    dev = _u(rng, 0.0, max_dev_rad)
    dx = math.sin(dev) * (1.0 if away_only or rng.uniform() < 0.5 else -1.0)
    travel = speed * span
    if travel > 0 and abs(dx) * travel > x_range[1] - x_range[0]:
        # a long clip would leave the range across the quay: run closer to parallel
        dx = math.copysign((x_range[1] - x_range[0]) / travel, dx)
    half = abs(dx) * travel / 2.0
    x_mid = _u(rng, x_range[0] + half, max(x_range[1] - half, x_range[0] + half))
    y_mid = _urange(rng, p.quay_y_range)
    d = np.array([dx, sign * math.sqrt(max(1.0 - dx * dx, 0.0))])
    return np.array([x_mid, y_mid]), d / np.linalg.norm(d)


def _builder_gait(kind: str) -> Callable[..., _Motion]:
    def build(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
        """Walking or running in a straight line along the quay at constant speed."""
        running = kind == "run"
        speed = _urange(rng, p.run_speed_range_m_s if running else p.walk_speed_range_m_s)
        gait = _sample_gait(rng, p, h, speed, running, _u(rng, 0.0, 1.0))
        if kind == "walk_near_edge":
            mid, d = _straight_path(rng, p, speed, span, p.near_edge_x_range_m, math.radians(2.0), True)
        else:
            mid, d = _straight_path(rng, p, speed, span, p.quay_x_range_m, math.radians(20.0), False)
        yaw = yaw_facing(d)
        rot = _rot_z(yaw)
        t_mid = span / 2.0

        def state(t: float) -> _State:
            q, z = gait.eval(t)
            xy = mid + d * speed * (t - t_mid)
            return rot, np.array([xy[0], xy[1], z]), q

        info = {"speed_m_s": speed, "yaw_rad": yaw, "cadence_steps_s": gait.cadence,
                "x_mid_m": float(mid[0]), "y_mid_m": float(mid[1])}
        return _Motion(state, {}, info)

    return build


def _builder_stand(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
    """Standing somewhere on the quay, any heading, an arm variant, swaying."""
    pose_fn, variant = _idle_pose(rng)
    x, y = _urange(rng, p.quay_x_range_m), _urange(rng, p.quay_y_range)
    yaw = _u(rng, -math.pi, math.pi)
    rot = _rot_z(yaw)
    origin = np.array([x, y, 0.0])
    return _Motion(lambda t: (rot, origin, pose_fn(t)), {}, {"yaw_rad": yaw, "variant": variant})


def _facing_water_yaw(rng: np.random.Generator, max_dev_deg: float) -> float:
    """Yaw facing the water (-X), up to ``max_dev_deg`` degrees either way."""
    a = math.radians(_u(rng, -max_dev_deg, max_dev_deg))
    return yaw_facing((-math.cos(a), math.sin(a)))


def _builder_lean(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
    """Toes at the edge, bent forward at the hips (and spine) over the water, slowly rocking."""
    yaw = _facing_water_yaw(rng, 40.0)
    rot_yaw = _rot_z(yaw)
    hinge0 = _u(rng, 0.3, 0.95)  # hip hinge: pelvis pitched forward, thighs stay vertical
    spine, chest = _u(rng, 0.0, 0.35), _u(rng, 0.0, 0.25)
    total = hinge0 + spine + chest
    if total > 1.45:  # never more than ~83 deg of trunk lean
        k = 1.45 / total
        hinge0, spine, chest = hinge0 * k, spine * k, chest * k
    knee = _u(rng, 0.0, 0.35)
    amp, f, ph = _u(rng, 0.0, 0.08), _u(rng, 0.1, 0.4), _u(rng, 0.0, 2 * math.pi)
    variant = str(rng.choice(["hang", "knees", "point"]))
    point_side = str(rng.choice(["l", "r"]))
    neck = _u(rng, -0.2, 0.4)
    gap = _urange(rng, p.edge_gap_range_m) + 0.02
    y = _urange(rng, p.quay_y_range)
    osc = _Osc(rng, {"neck": (0.05, 0.05, 0.3), "l_shoulder": (0.08, 0.05, 0.0),
                     "r_shoulder": (0.08, 0.05, 0.0)}, (0.1, 0.5))
    lateral = SEGMENT_FRACTIONS["hip_half_width"] * h * abs(math.cos(yaw))

    def state(t: float) -> _State:
        hinge = hinge0 + amp * math.sin(2 * math.pi * f * t + ph)
        lean = hinge + spine + chest
        q: dict[str, Sequence[float]] = {}
        for s in "lr":
            q.update(_leg(s, hinge + knee / 2.0, knee, ankle=knee / 2.0))  # thighs lean knee/2, feet flat
            if variant == "hang":
                q.update(_arm(s, lean + 0.05, 0.08, 0.2))  # arms hang plumb
            elif variant == "knees":
                q.update(_arm(s, lean - 0.45, 0.15, 0.25))
            else:
                raise_ = lean + (0.9 if s == point_side else 0.0)
                q.update(_arm(s, raise_, 0.1, 0.15))
        q["spine"], q["chest"], q["neck"] = spine_bend(spine), spine_bend(chest), spine_bend(neck)
        pose = _pose(q) + osc(t)
        rot = rot_yaw @ _rot_x(-hinge)
        # toes (the pair's midpoint) at the gap from the edge, both toes on the quay
        origin = _ground_origin(rot, pose, h, ("l_toe", "r_toe"), (gap + lateral, y))
        return rot, origin, pose

    info = {"yaw_rad": yaw, "lean_rad": hinge0 + spine + chest, "variant": variant, "gap_m": gap}
    return _Motion(state, {}, info)


def _builder_sit(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
    """Sitting on the edge stone facing the water, thighs over the edge, shins hanging and kicking."""
    yaw = _facing_water_yaw(rng, 25.0)
    rot = _rot_z(yaw)
    thigh = SEGMENT_FRACTIONS["thigh"] * h
    seat = 0.05 * h  # hip joints above the seat (the stone)
    # pelvis set back from the edge so the knees and hanging shins are clear of the wall
    back = _u(rng, 0.1, 0.3) * thigh
    hip_flex0 = math.pi / 2 + _u(rng, -0.1, 0.1)
    slump, neck = _u(rng, 0.1, 0.45), _u(rng, 0.0, 0.5)
    knees = (_u(rng, 1.1, 1.6), _u(rng, 1.1, 1.6))
    kick_amp = _u(rng, 0.0, 0.35)
    kick_f, kick_ph = _u(rng, 0.3, 1.0), (_u(rng, 0, 2 * math.pi), _u(rng, 0, 2 * math.pi))
    knee_max = hip_flex0 + 0.15  # shins no more than ~9 deg back towards the wall
    variant = str(rng.choice(["lap", "lap", "behind"]))
    arm_q: dict[str, Sequence[float]] = {}
    for s in "lr":
        if variant == "lap":
            arm_q.update(_arm(s, _u(rng, 0.2, 0.5), _u(rng, 0.05, 0.2), _u(rng, 1.0, 1.4)))  # hands on the thighs
        else:  # leaning back on the hands, arms extended behind
            arm_q.update(_arm(s, -0.6, 0.25, 0.0))
    y = _urange(rng, p.quay_y_range)
    origin = np.array([back, y, seat]) - rot @ np.array([0.0, 0.0, _HIP_Z * h])
    osc = _Osc(rng, {"neck": (0.05, 0.05, 0.3), "spine": (0.03, 0.02, 0.03) if variant == "lap" else (0, 0, 0)},
               (0.1, 0.4))
    slump_used = slump if variant == "lap" else -0.05
    hang = np.array([_KI[k] for k in SIT_EDGE_HANGING_KEYPOINTS])
    low = -p.drop_m + min(0.15, 0.3 * p.drop_m)

    def pose_at(t: float, tuck: float, knee_fixed: float | None = None) -> np.ndarray:
        q: dict[str, Sequence[float]] = dict(arm_q)
        for i, s in enumerate("lr"):
            k = knees[i] + kick_amp * math.sin(2 * math.pi * kick_f * t + kick_ph[i]) if knee_fixed is None \
                else knee_fixed
            q.update(_leg(s, hip_flex0, min(max(k, 0.5), knee_max) * tuck, ankle=-0.3))
        q["spine"], q["neck"] = spine_bend(slump_used), spine_bend(neck)
        return _pose(q) + osc(t)

    def legs_clear(tuck: float) -> bool:
        """The most bent knees of the kick keep the feet above the water and off the wall."""
        kp = _fk(pose_at(0.0, tuck, max(knees) + kick_amp), h)[hang] @ rot.T + origin
        return bool(kp[:, 2].min() >= low and np.all(kp[:, 0] <= _wall_x(kp[:, 2], p.drop_m, p.wall_batter_m) - 0.03))

    # legs that would reach the water or the (battered) wall are tucked forward: less knee bend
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
    if variant == "behind":
        # hands on the stone: the arm swing back is solved so the hand tips are just above Z = 0
        def hand_z(ext: float) -> float:
            q = pose_at(0.0, tuck)
            for s in "lr":
                q[_JI[f"{s}_shoulder"]] = compose(shoulder_flex(-ext), shoulder_abduct(0.25, s))
            return float(_fk(q, h)[_KI["l_hand"], 2] + origin[2])

        lo, hi = 0.0, 1.5
        for _ in range(30):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if hand_z(mid) < 0.03 else (lo, mid)
        for s in "lr":
            arm_q[f"{s}_shoulder"] = compose(shoulder_flex(-hi), shoulder_abduct(0.25, s))

    def state(t: float) -> _State:
        return rot, origin, pose_at(t, tuck)

    info = {"yaw_rad": yaw, "variant": variant, "tuck": tuck, "back_m": back}
    return _Motion(state, {}, info)


def _tread_pose(rng: np.random.Generator) -> Callable[[float], np.ndarray]:
    """Treading water: arms sweeping out at water level, legs cycling."""
    q: dict[str, Sequence[float]] = {}
    for s in "lr":
        q.update(_arm(s, _u(rng, 0.3, 0.7), _u(rng, 0.8, 1.3), _u(rng, 0.5, 1.1)))
        q.update(_leg(s, _u(rng, 0.3, 0.6), _u(rng, 0.6, 1.1), ankle=-0.3))
    q["spine"] = spine_bend(_u(rng, 0.0, 0.2))
    q["neck"] = spine_bend(_u(rng, -0.3, 0.0))
    base = _pose(q)
    osc = _Osc(rng, {"l_shoulder": (0.2, 0.3, 0.0), "r_shoulder": (0.2, 0.3, 0.0),
                     "l_elbow": (0.3, 0.0, 0.0), "r_elbow": (0.3, 0.0, 0.0),
                     "l_hip": (0.3, 0.05, 0.0), "r_hip": (0.3, 0.05, 0.0),
                     "l_knee": (0.4, 0.0, 0.0), "r_knee": (0.4, 0.0, 0.0)}, (0.6, 1.3))
    return lambda t: base + osc(t)


def _builder_swim(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
    """Already in the water, away from the wall: treading water or a head-up breaststroke."""
    variant = str(rng.choice(["tread", "swim"]))
    surface = -p.drop_m
    x = min(_urange(rng, p.swim_x_range_m), -p.wall_batter_m - 0.8 * h)  # arms clear of the wall
    y = _urange(rng, p.quay_y_range)
    cb = _com_body(h)
    bob_a, bob_f, bob_ph = _u(rng, 0.01, 0.025) * h, _u(rng, 0.4, 1.0), _u(rng, 0, 2 * math.pi)
    if variant == "tread":
        depth = _urange(rng, p.float_depth_range) * h
        yaw = _u(rng, -math.pi, math.pi)
        rot = _rot_z(yaw) @ _rot_x(-_u(rng, -0.1, 0.3))
        vel = np.zeros(3)
        pose_fn = _tread_pose(rng)
    else:  # breaststroke along the quay, head up: body pitched forward, COM just under the surface
        depth = _u(rng, 0.08, 0.14) * h
        sign = 1.0 if rng.uniform() < 0.5 else -1.0
        yaw = yaw_facing((0.0, sign))
        rot = _rot_z(yaw) @ _rot_x(-_u(rng, 1.0, 1.25))
        vel = np.array([0.0, sign * _u(rng, 0.3, 0.8), 0.0])
        f, ph = _u(rng, 0.6, 1.0), _u(rng, 0, 2 * math.pi)

        def pose_fn(t: float) -> np.ndarray:
            c = math.sin(2 * math.pi * f * t + ph)
            q: dict[str, Sequence[float]] = {"neck": spine_bend(-0.9)}  # head up out of the water
            for s in "lr":
                q.update(_arm(s, 2.2 + 0.5 * c, 0.6 + 0.4 * c, 0.6 - 0.5 * c))
                q.update(_leg(s, 0.5 + 0.4 * c, 1.2 + 0.8 * c, ankle=0.3, abduct=0.3 + 0.2 * c))
            return _pose(q)

    com0 = np.array([x, y, surface - depth])

    def state(t: float) -> _State:
        com = com0 + vel * (t - span / 2.0)
        com[2] += bob_a * math.sin(2 * math.pi * bob_f * t + bob_ph)
        return rot, com - rot @ cb, pose_fn(t)

    return _Motion(state, {}, {"variant": variant, "yaw_rad": yaw, "depth_m": depth})


# --------------------------------------------------------------------------- falls: flight and water


@dataclasses.dataclass(frozen=True)
class _Ballistic:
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


@dataclasses.dataclass(frozen=True)
class _Water:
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

    def com(self, t: float) -> np.ndarray:
        tau = max(t - self.t0, 0.0)
        a = self.c0 - self.goal
        b = self.v0 + a / self.tau_c
        e = math.exp(-tau / self.tau_c)
        c = self.goal + (a + b * tau) * e
        c[2] += self.bob_amp * (1.0 - e) ** 2 * math.sin(2.0 * math.pi * self.bob_f * tau)
        return c

    def rot(self, t: float) -> np.ndarray:
        tau = max(t - self.t0, 0.0)
        td = 0.5 * self.tau_rot
        coast = rotvec_to_matrix(self.w0 * td * (1.0 - math.exp(-tau / td))) @ self.r0
        s = 1.0 - (1.0 + tau / self.tau_rot) * math.exp(-tau / self.tau_rot)
        return coast @ rotvec_to_matrix(s * matrix_to_rotvec(coast.T @ self.r_float))


def _sample_water(rng: np.random.Generator, p: MotionParams, h: float, t0: float, c0: np.ndarray,
                  v0: np.ndarray, r0: np.ndarray, w0: np.ndarray) -> _Water:
    tau_c = _urange(rng, p.water_stop_time_range_s)
    depth = _urange(rng, p.float_depth_range) * h
    clear = p.wall_batter_m + 0.3 * h  # float clear of the wall
    goal = np.array([min(c0[0] + v0[0] * tau_c, -clear), c0[1] + v0[1] * tau_c, -p.drop_m - depth])
    fwd, up = r0[:, 1], r0[:, 2]
    heading = fwd[:2] if np.linalg.norm(fwd[:2]) > 0.5 else up[:2]
    if np.linalg.norm(heading) < 1e-6:
        heading = np.array([-1.0, 0.0])
    yaw = yaw_facing(heading) + _u(rng, -0.3, 0.3)
    r_float = _rot_z(yaw) @ _rot_x(-_u(rng, -0.1, 0.35))
    return _Water(t0, c0.copy(), v0.copy(), r0.copy(), w0.copy(), goal, tau_c, r_float,
                  _u(rng, 0.4, 0.8), _u(rng, 0.01, 0.025) * h, _u(rng, 0.4, 0.9))


def _first_negative(ts: np.ndarray, values: np.ndarray) -> float | None:
    """First time the sampled ``values`` turn negative, linearly interpolated, or None."""
    neg = np.flatnonzero(values < 0)
    if len(neg) == 0:
        return None
    i = int(neg[0])
    if i == 0:
        return float(ts[0])
    a, b = float(values[i - 1]), float(values[i])
    return float(ts[i - 1] + (ts[i] - ts[i - 1]) * a / (a - b))


def _bisect_first(holds: Callable[[float], bool], lo: float, hi: float, steps: int) -> float:
    """The first time in [lo, hi] where ``holds`` becomes true (it holds at ``hi``),
    to ``(hi - lo) / 2**steps``: the right end of the final bracket."""
    for _ in range(steps):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if holds(mid) else (mid, hi)
    return hi


def _penetration(kp_world: np.ndarray, drop: float, batter: float) -> np.ndarray:
    """Depth (m, >= 0) of each keypoint inside the quay block above the water line."""
    x, z = kp_world[..., 0], kp_world[..., 2]
    depth = np.minimum(x - _wall_x(z, drop, batter), -z)
    return np.where((z < 0) & (z > -drop), np.maximum(depth, 0.0), 0.0)


_EDGE_KICKS = ((1.0, 0.0), (0.75, 0.4), (0.5, 0.8), (0.3, 1.2), (0.1, 1.6), (0.0, 2.2))
"""(spin kept, outward push m/s) tried in turn when a flight would clip the quay edge."""


def _build_fall(rng: np.random.Generator, p: MotionParams, h: float, *, t_leave: float,
                pre: Callable[[float, np.ndarray], tuple[np.ndarray, np.ndarray]],
                pose_core: Callable[[float], np.ndarray], info: dict[str, float | str],
                flight_w: np.ndarray | None = None) -> _Motion:
    """Join a kind's pre-release motion (``pre(t, pose) -> (R, origin)``, valid up to
    ``t_leave``; the fall's onset is t = 0) with the ballistic flight and the water phase.

    The release state (COM position, velocity, spin) comes from the motion
    itself, so the trajectory is continuous. When that flight would swing a
    limb through the quay edge or wall (a toppling body's feet swing back
    towards the quay), the edge is taken to kick the body off: the spin is
    reduced and an outward (-X) push added, in the first of
    :data:`_EDGE_KICKS` steps that clears it.
    """
    cb = _com_body(h)
    g, drop, batter = p.gravity_m_s2, p.drop_m, p.wall_batter_m

    def com_rot(t: float) -> tuple[np.ndarray, np.ndarray]:
        r, o = pre(t, pose_core(t))
        return r @ cb + o, r

    hd = 1e-3
    c0, r0 = com_rot(t_leave)
    c1, r1 = com_rot(t_leave - hd)
    c2, _ = com_rot(t_leave - 2 * hd)
    v_rel = (3.0 * c0 - 4.0 * c1 + c2) / (2.0 * hd)
    w_rel = matrix_to_rotvec(r0 @ r1.T) / hd if flight_w is None else np.asarray(flight_w, dtype=np.float64)

    # the flight's poses do not depend on the flight, so their keypoints are computed once
    t_end = t_leave + _Ballistic(t_leave, c0, v_rel, r0, w_rel, g).time_to_z(-drop)  # no push changes it
    t_probe = np.linspace(t_leave, t_end, max(int(math.ceil((t_end - t_leave) / 0.03)), 1) + 1)[1:-1]
    kp_probe = _fk(np.stack([pose_core(float(t)) for t in t_probe]), h) if len(t_probe) else None
    best: tuple[float, _Ballistic, tuple[float, float], np.ndarray | None] | None = None
    for spin, push in _EDGE_KICKS:
        cand = _Ballistic(t_leave, c0, v_rel + np.array([-push, 0.0, 0.0]), r0, spin * w_rel, g)
        depth, world = 0.0, None
        if kp_probe is not None:
            rots = np.stack([cand.rot(float(t)) for t in t_probe])
            coms = np.stack([cand.com(float(t)) for t in t_probe])
            world = np.einsum("tij,tkj->tki", rots, kp_probe) + (coms - rots @ cb)[:, None, :]
            depth = float(_penetration(world, drop, batter).max())
        if best is None or depth < best[0] - 1e-3:  # a kick must help to be taken
            best = (depth, cand, (spin, push), world)
        if depth < 0.005:
            break
    _, flight, kick, kp_flight = best
    t_entry = t_leave + flight.time_to_z(-drop)
    water = _sample_water(rng, p, h, t_entry, flight.com(t_entry), flight.vel(t_entry), flight.rot(t_entry),
                          flight.w)
    tread = _tread_pose(rng)
    d_w = _u(rng, 0.3, 0.6)

    def pose(t: float) -> np.ndarray:
        q = pose_core(t)
        if t > t_entry:
            q = _blend(q, tread(t), _smoothstep((t - t_entry) / d_w))
        return q

    def state(t: float) -> _State:
        q = pose(t)
        if t <= t_leave:
            r, o = pre(t, q)
            return r, o, q
        if t < t_entry:
            r = flight.rot(t)
            return r, flight.com(t) - r @ cb, q
        r = water.rot(t)
        return r, water.com(t) - r @ cb, q

    def lowest(ts: np.ndarray) -> np.ndarray:
        """Lowest keypoint height (m) at the times ``ts``."""
        states = [state(float(t)) for t in ts]
        kp = _fk(np.stack([q for _, _, q in states]), h)
        return np.einsum("tij,tkj->tki", np.stack([r for r, _, _ in states]), kp)[:, :, 2].min(axis=1) \
            + np.stack([o for _, o, _ in states])[:, 2]

    def com_beyond_edge(t: float) -> bool:
        r, o, _ = state(t)
        return float((r @ cb + o)[0]) < 0.0

    # Both event times are bisected to ~1 ms (8 and 5 halvings of their brackets): frames are
    # 33-40 ms apart, and each step costs a pose and forward kinematics.
    # The COM crosses the edge before the release (topples) or in the straight-line flight.
    if c0[0] < 0.0:
        t_cross: float | None = _bisect_first(com_beyond_edge, 0.0, t_leave, 8)
    else:
        vx = float(flight.v0[0])
        t_cross = t_leave + float(c0[0]) / -vx if vx < 0.0 else None
        if t_cross is not None and t_cross > t_entry:
            t_cross = None
    # water contact: on the flight's probe keypoints, or before the release over a low wall
    t_contact = None
    if kp_flight is not None:
        low = kp_flight[:, :, 2].min(axis=1)
        ts = np.concatenate([[t_leave], t_probe, [t_entry]])
        vals = np.concatenate([lowest(np.array([t_leave])), low, lowest(np.array([t_entry]))]) + drop
        t_contact = _first_negative(ts, vals)
    if t_contact is None or t_contact <= t_leave:
        ts = np.linspace(max(0.0, t_leave - 0.3), t_entry, 30)
        vals = lowest(ts) + drop
        t_contact = _first_negative(ts, vals)
    if t_contact is not None and t_contact > ts[0]:
        # bisect the bracketing step, keeping the side where the body touches the water
        i = int(np.searchsorted(ts, t_contact))
        t_contact = _bisect_first(lambda t: lowest(np.array([t]))[0] + drop < 0.0,
                                  float(ts[max(i - 1, 0)]), float(ts[min(i, len(ts) - 1)]), 5)
    events = {"t_onset": 0.0, "t_leave_quay": t_leave, "t_cross_edge": math.nan if t_cross is None else t_cross,
              "t_water_contact": t_entry if t_contact is None else min(t_contact, t_entry),
              "t_com_entry": t_entry}
    info = dict(info)
    info.update({"release_speed_m_s": float(np.linalg.norm(flight.v0)),
                 "release_spin_rad_s": float(np.linalg.norm(flight.w)),
                 "edge_kick_push_m_s": kick[1], "edge_kick_spin_kept": kick[0],
                 "entry_speed_m_s": float(np.linalg.norm(flight.vel(t_entry)))})
    return _Motion(state, events, info)


# --------------------------------------------------------------------------- falls: toppling over an edge


@dataclasses.dataclass(frozen=True)
class _Topple:
    """Inverted pendulum about a ground contact: pitch angle theta(tau) on a grid (cubic Hermite)."""

    t: np.ndarray
    theta: np.ndarray
    rate: np.ndarray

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


def _topple_profile(length: float, phi0: float, omega0: float, g: float, phi_r: float) -> _Topple:
    """Rigid inverted pendulum of ``length`` (contact -> COM, m) from angle ``phi0`` (rad from the
    vertical, < 0: COM still behind the contact) at ``omega0`` rad/s until ``phi_r``."""
    phi = np.linspace(phi0, phi_r, 240)
    rate = np.sqrt(np.maximum(omega0**2 + 2.0 * g / length * (math.cos(phi0) - np.cos(phi)), 1e-8))
    inv = 1.0 / rate
    t = np.concatenate([[0.0], np.cumsum(np.diff(phi) * 0.5 * (inv[1:] + inv[:-1]))])
    return _Topple(t, phi - phi0, rate)


def _pivot_fall(rng: np.random.Generator, p: MotionParams, h: float, *, rot_yaw: np.ndarray,
                axis_body: np.ndarray, pivot_body: Callable[[np.ndarray], np.ndarray], p0_world: np.ndarray,
                pre_before: Callable[[float], tuple[np.ndarray, np.ndarray]], pose_core: Callable[[float], np.ndarray],
                omega0: float, slide_vel: np.ndarray, slide_tau: float, info: dict[str, float | str],
                release_range: tuple[float, float] | None = None,
                contact_kps: Sequence[str] = (), slide_off: bool = False) -> _Motion:
    """A topple about a contact on the quay (toe, heels or outer foot edge), then flight and water.

    ``axis_body``: the body axis the topple turns about (unit, right-hand rule,
    positive theta tips the body over the edge); ``pivot_body(pose)``: the
    contact in the body frame; ``p0_world``: where it is at the onset (t = 0);
    ``contact_kps``: the foot keypoints on the stone (the outermost is dragged to the edge,
    all of them with ``slide_off``).
    The contact may slide (a stagger) at ``slide_vel`` decaying with ``slide_tau``.
    The contact is released when the pendulum's centripetal need exceeds gravity's
    radial pull (the contact would have to pull), with some jitter, or at an
    angle drawn from ``release_range`` (rad from the vertical).
    """
    g = p.gravity_m_s2
    cb = _com_body(h)
    tip = np.cross(axis_body, [0.0, 0.0, 1.0])
    r = cb - pivot_body(pose_core(0.0))
    along, up = float(r @ tip), float(r @ np.array([0.0, 0.0, 1.0]))
    length = math.hypot(along, up)
    phi0 = math.atan2(along, up)
    # enough initial spin to carry the COM over the contact (the trip/slip/stagger impulse)
    need = 2.0 * g / length * max(1.0 - math.cos(phi0), 0.0) if phi0 < 0 else 0.0
    omega0 = max(omega0, math.sqrt(1.3 * need) if need > 0 else 0.0, 0.3)
    cos_r = (length * omega0**2 / g + 2.0 * math.cos(phi0)) / 3.0
    phi_r = math.acos(min(max(cos_r, -1.0), 1.0)) * _u(rng, 0.9, 1.2)
    phi_r = min(max(phi_r, max(phi0, 0.0) + 0.25), 1.3)
    if release_range is not None:  # a contact that holds on (heels over the edge stone) longer
        phi_r = _urange(rng, release_range)
    prof = _topple_profile(length, phi0, omega0, g, phi_r)
    t_leave = float(prof.t[-1])
    # the loaded foot is dragged over the stone to the edge itself by the release (a foot let go
    # of behind the edge would drop through the corner): its outermost point (or, with
    # ``slide_off``, all of it: the heels slip off) ends at X = 0
    q0 = pose_core(0.0)
    kp0 = _fk(q0, h)[[_KI[k] for k in contact_kps]] - pivot_body(q0)
    xs = float(p0_world[0]) + (rot_yaw @ kp0.T)[0]
    to_edge = max(float(xs.max() if slide_off else xs.min()) + 0.002, 0.0) / t_leave

    def contact(t: float) -> np.ndarray:
        t = max(t, 0.0)
        c = p0_world + np.array([-to_edge * min(t, t_leave), 0.0, 0.0])
        if slide_tau <= 0:
            return c
        return c + slide_vel * slide_tau * (1.0 - math.exp(-t / slide_tau))

    def pre(t: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if t < 0.0:
            return pre_before(t)
        rot = rot_yaw @ rotvec_to_matrix(axis_body * prof(t))
        return rot, contact(t) - rot @ pivot_body(q)

    info = dict(info)
    info.update({"topple_length_m": length, "phi0_rad": phi0, "omega0_rad_s": omega0, "phi_release_rad": phi_r})
    return _build_fall(rng, p, h, t_leave=t_leave, pre=pre, pose_core=pose_core, info=info)


def _onset_blend(pre_pose: Callable[[float], np.ndarray], fall_pose: Callable[[float], np.ndarray],
                 duration: float) -> Callable[[float], np.ndarray]:
    """Pose that follows ``pre_pose`` before t = 0, then blends (frozen at t = 0) into ``fall_pose``."""
    frozen = pre_pose(0.0)

    def pose(t: float) -> np.ndarray:
        if t <= 0.0:
            return pre_pose(t)
        return _blend(frozen, fall_pose(t), _smoothstep(t / duration))
    return pose


def _builder_trip(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
    """Walks to the edge, the toe catches on it and the body topples forward into the water."""
    speed = _urange(rng, p.walk_speed_range_m_s)
    lead = str(rng.choice(["l", "r"]))
    # at the onset the lead foot is at mid-stance with its toe at the edge: the other foot
    # swings forward into the void and the body carries on over the caught toe
    gait = _sample_gait(rng, p, h, speed, False, 0.0)
    u_mid = gait.duty / 2.0
    gait = dataclasses.replace(gait, phase0=u_mid if lead == "l" else (u_mid - 0.5) % 1.0)
    alpha = math.radians(_u(rng, -45.0, 45.0))
    direction = np.array([-math.cos(alpha), math.sin(alpha)])
    yaw = yaw_facing(direction)
    rot_yaw = _rot_z(yaw)
    toe = f"{lead}_toe"
    p0 = np.array([_urange(rng, p.edge_gap_range_m) * 0.5, _urange(rng, p.quay_y_range), 0.0])
    q_on, z_on = gait.eval(0.0)
    toe_on = rot_yaw @ _fk(q_on, h)[_KI[toe]]
    origin_on_xy = p0[:2] - toe_on[:2]

    def pre_before(t: float) -> tuple[np.ndarray, np.ndarray]:
        _, z = gait.eval(t)
        xy = origin_on_xy + direction * speed * t
        return rot_yaw, np.array([xy[0], xy[1], z])

    trail = _other(lead)
    q = {k: tuple(v) for k, v in array_to_pose(q_on).items()}
    q[f"{lead}_ankle"] = tuple(np.add(q[f"{lead}_ankle"], ankle_flex(-_u(rng, 0.2, 0.6))))
    # the other leg steps forward past the caught foot, into the void, to try to catch the fall
    q.update(_leg(trail, _u(rng, 0.9, 1.5), _u(rng, 0.4, 1.1), ankle=_u(rng, 0.0, 0.3),
                  abduct=_u(rng, 0.0, 0.2)))
    for s in "lr":  # arms thrown forward to catch the fall
        q.update(_arm(s, _u(rng, 0.8, 2.3), _u(rng, 0.1, 0.6), _u(rng, 0.1, 0.7)))
    q["spine"] = spine_bend(_u(rng, -0.15, 0.3))
    q["chest"] = spine_bend(_u(rng, -0.1, 0.2))
    q["neck"] = spine_bend(-_u(rng, 0.0, 0.4))
    base = _pose(q)
    osc = _Osc(rng, {"l_shoulder": (0.35, 0.3, 0.1), "r_shoulder": (0.35, 0.3, 0.1), "l_elbow": (0.3, 0, 0),
                     "r_elbow": (0.3, 0, 0), "spine": (0.06, 0.04, 0.05)}, (1.2, 3.0))
    fall_pose = lambda t: base + osc(t) - osc(0.0)  # noqa: E731 -- wiggles start from the base
    pose_core = _onset_blend(lambda t: gait.eval(t)[0], fall_pose, _u(rng, 0.15, 0.3))
    gain = _u(rng, 1.0, 1.4)  # the caught toe turns the walking momentum into spin
    r_len = float(np.linalg.norm(_com_body(h) - _fk(q_on, h)[_KI[toe]]))
    info = {"speed_m_s": speed, "yaw_rad": yaw, "lead": lead, "z_onset_m": z_on}
    return _pivot_fall(rng, p, h, rot_yaw=rot_yaw, axis_body=np.array([-1.0, 0.0, 0.0]),
                       pivot_body=lambda qq: _fk(qq, h)[_KI[toe]], p0_world=p0, pre_before=pre_before,
                       pose_core=pose_core, omega0=gain * speed / r_len, slide_vel=np.zeros(3), slide_tau=0.0,
                       info=info, contact_kps=(toe,))


def _builder_slip(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
    """Stands with the back to the water at the edge; the heels slip off, a fall backwards."""
    alpha = math.radians(_u(rng, -30.0, 30.0))
    yaw = yaw_facing((math.cos(alpha), math.sin(alpha)))  # back to the water
    rot_yaw = _rot_z(yaw)
    idle, variant = _idle_pose(rng)
    heels = ("l_heel", "r_heel")
    lateral = SEGMENT_FRACTIONS["hip_half_width"] * h * abs(math.sin(alpha))
    p0 = np.array([_urange(rng, p.edge_gap_range_m) * 0.5 + lateral, _urange(rng, p.quay_y_range), 0.0])

    def heel_mid(qq: np.ndarray) -> np.ndarray:
        kp = _fk(qq, h)
        return kp[[_KI[k] for k in heels]].mean(axis=0)

    origin0 = p0 - rot_yaw @ heel_mid(idle(0.0))

    def pre_before(t: float) -> tuple[np.ndarray, np.ndarray]:
        return rot_yaw, origin0

    q: dict[str, Sequence[float]] = {}
    # legs together (both heels stay on the edge), coming up a little as the feet go; the foot
    # tilts toes-up relative to the pelvis, so toppling back about the heels lifts the toes
    hip, knee = _u(rng, 0.1, 0.45), _u(rng, 0.1, 0.6)
    ankle = knee - hip + _u(rng, 0.05, 0.3)
    for s in "lr":  # arms thrown forward and up
        q.update(_arm(s, _u(rng, 0.6, 2.6), _u(rng, 0.2, 1.0), _u(rng, 0.1, 0.9)))
        q.update(_leg(s, hip, knee, ankle=ankle))
    q["spine"] = spine_bend(_u(rng, 0.1, 0.4))
    q["neck"] = spine_bend(_u(rng, 0.1, 0.5))  # chin tucked
    base = _pose(q)
    osc = _Osc(rng, {"l_shoulder": (0.45, 0.35, 0.1), "r_shoulder": (0.45, 0.35, 0.1),
                     "l_elbow": (0.35, 0, 0), "r_elbow": (0.35, 0, 0)}, (1.5, 3.5))
    pose_core = _onset_blend(idle, lambda t: base + osc(t) - osc(0.0), _u(rng, 0.3, 0.5))
    v_slip = _u(rng, 0.4, 1.2)
    r_len = float(np.linalg.norm(_com_body(h) - heel_mid(idle(0.0))))
    info = {"yaw_rad": yaw, "slip_speed_m_s": v_slip, "variant": variant}
    return _pivot_fall(rng, p, h, rot_yaw=rot_yaw, axis_body=np.array([1.0, 0.0, 0.0]), pivot_body=heel_mid,
                       p0_world=p0, pre_before=pre_before, pose_core=pose_core, omega0=v_slip / r_len,
                       slide_vel=np.zeros(3), slide_tau=0.0, info=info, release_range=(1.0, 1.45),
                       contact_kps=heels, slide_off=True)


def _builder_stumble(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
    """Walks along the edge, staggers towards the water and rolls over the water-side foot."""
    speed = _urange(rng, p.walk_speed_range_m_s)
    sign = 1.0 if rng.uniform() < 0.5 else -1.0  # walking along +Y or -Y
    # facing +Y the water (-X) is on the left; facing -Y it is on the right
    water_side = "l" if sign > 0 else "r"
    beta = math.radians(_u(rng, 0.0, 8.0))  # drifting slightly towards the water
    direction = np.array([-math.sin(beta), sign * math.cos(beta)])
    yaw = yaw_facing(direction)
    rot_yaw = _rot_z(yaw)
    gait = _sample_gait(rng, p, h, speed, False, 0.0)
    # the water-side foot is at mid-stance at the onset
    u_side = gait.duty / 2.0
    gait = dataclasses.replace(gait, phase0=u_side if water_side == "l" else (u_side - 0.5) % 1.0)

    def foot_edge(qq: np.ndarray) -> np.ndarray:
        # the roll is about the water-side foot (its heel-toe line: the stick figure's foot has
        # no width; the real outer edge is ~3 cm further out)
        kp = _fk(qq, h)
        return (kp[_KI[f"{water_side}_heel"]] + kp[_KI[f"{water_side}_toe"]]) / 2.0

    q_on, _ = gait.eval(0.0)
    p0 = np.array([_urange(rng, p.edge_gap_range_m) * 0.7, _urange(rng, p.quay_y_range), 0.0])
    origin_on_xy = p0[:2] - (rot_yaw @ foot_edge(q_on))[:2]

    def pre_before(t: float) -> tuple[np.ndarray, np.ndarray]:
        _, z = gait.eval(t)
        xy = origin_on_xy + direction * speed * t
        return rot_yaw, np.array([xy[0], xy[1], z])

    quay_side = _other(water_side)
    lean_away = 1.0 if water_side == "l" else -1.0  # side bend towards the quay (+X is the right)
    q = {k: tuple(v) for k, v in array_to_pose(q_on).items()}
    q.update(_arm(water_side, _u(rng, -0.2, 0.6), _u(rng, 0.8, 1.8), _u(rng, 0.1, 0.6)))
    q.update(_arm(quay_side, _u(rng, -0.2, 0.6), _u(rng, 0.5, 1.5), _u(rng, 0.1, 0.6)))
    q.update(_leg(quay_side, _u(rng, 0.1, 0.5), _u(rng, 0.2, 0.9), abduct=_u(rng, 0.1, 0.5)))
    q["spine"] = spine_side_bend(lean_away * _u(rng, 0.05, 0.3))
    q["neck"] = spine_side_bend(lean_away * _u(rng, 0.0, 0.3))
    base = _pose(q)
    osc = _Osc(rng, {"l_shoulder": (0.3, 0.35, 0.1), "r_shoulder": (0.3, 0.35, 0.1), "l_elbow": (0.3, 0, 0),
                     "r_elbow": (0.3, 0, 0), f"{quay_side}_hip": (0.2, 0.1, 0),
                     f"{quay_side}_knee": (0.15, 0, 0)}, (1.2, 3.0))
    pose_core = _onset_blend(lambda t: gait.eval(t)[0], lambda t: base + osc(t) - osc(0.0), _u(rng, 0.15, 0.3))
    v_side = _u(rng, 0.6, 1.3)
    r_len = float(np.linalg.norm(_com_body(h) - foot_edge(q_on)))
    axis = np.array([0.0, -1.0, 0.0]) if water_side == "l" else np.array([0.0, 1.0, 0.0])
    slide = np.array([direction[0], direction[1], 0.0]) * speed
    info = {"speed_m_s": speed, "yaw_rad": yaw, "water_side": water_side, "side_speed_m_s": v_side}
    return _pivot_fall(rng, p, h, rot_yaw=rot_yaw, axis_body=axis, pivot_body=foot_edge, p0_world=p0,
                       pre_before=pre_before, pose_core=pose_core, omega0=v_side / r_len, slide_vel=slide,
                       slide_tau=_u(rng, 0.15, 0.35), info=info,
                       contact_kps=(f"{water_side}_heel", f"{water_side}_toe"))


# --------------------------------------------------------------------------- falls: jumps and dives


def _hermite(t: float, t1: float, y0: float, y1: float, d1: float) -> float:
    """Cubic on [0, t1]: y(0) = y0, y'(0) = 0, y(t1) = y1, y'(t1) = d1."""
    s = min(max(t / t1, 0.0), 1.0)
    h00, h01, h11 = 2 * s**3 - 3 * s**2 + 1, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * y0 + h01 * y1 + h11 * t1 * d1


class _JumpKinematics:
    """Stand, squat and push with both toes planted, then take off at ``v0``.

    The COM is prescribed (standing -> squat on a smoothstep; the push is a
    cubic from rest in the squat to the take-off point at ``v0``, so the flight
    continues it exactly: it rises first and, for a flat dive, tips forward
    late), the trunk pitch too (a cubic ending at the flight's spin rate), and
    the legs are solved by IK so the toes stay where they are: the feet flat
    in the squat, the heels rising during the push.
    """

    def __init__(self, h: float, rot_yaw: np.ndarray, toe_world: np.ndarray, idle: Callable[[float], np.ndarray],
                 upper_crouch: np.ndarray, pitch_crouch: float, upper_take: np.ndarray, lean: float,
                 plantar: float, t_crouch: float, v0: np.ndarray, spin: float, com_crouch: np.ndarray):
        self.h, self.rot_yaw, self.idle = h, rot_yaw, idle
        self.upper_crouch, self.upper_take = upper_crouch, upper_take
        self.pitch_crouch, self.lean, self.plantar, self.spin = pitch_crouch, lean, plantar, spin
        self.t_crouch, self.v0 = t_crouch, np.asarray(v0, dtype=np.float64)
        self.cb = _com_body(h)
        hw = SEGMENT_FRACTIONS["hip_half_width"] * h
        self.toes = {s: toe_world + rot_yaw @ np.array([sx * hw, 0.0, 0.0]) for s, sx in (("l", -1.0), ("r", 1.0))}
        self.com_stand = toe_world + rot_yaw @ (self.cb - (_REST[_KI["l_toe"]] + _REST[_KI["r_toe"]]) * h / 2.0)
        self.com_take = _jump_takeoff_com(h, rot_yaw, toe_world, lean, plantar)
        self.com_crouch = np.asarray(com_crouch, dtype=np.float64)
        # as long as a push from rest at constant acceleration over that distance would take
        dist = float(np.linalg.norm(self.com_take - self.com_crouch))
        self.t_push = min(max(2.0 * dist / max(float(np.linalg.norm(self.v0)), 1e-6), 0.12), 0.6)

    @property
    def t_leave(self) -> float:
        return self.t_crouch + self.t_push

    def pitch(self, t: float) -> float:
        if t <= 0.0:
            return 0.0
        if t <= self.t_crouch:
            return self.pitch_crouch * _smoothstep(t / self.t_crouch)
        return _hermite(t - self.t_crouch, self.t_push, self.pitch_crouch, self.lean, self.spin)

    def foot_pitch(self, t: float) -> float:
        s = min(max((t - self.t_crouch) / self.t_push, 0.0), 1.0)
        return -(self.lean + self.plantar) * s * s  # heels rise late in the push

    def com(self, t: float) -> np.ndarray:
        if t <= 0.0:
            return self.com_stand
        if t <= self.t_crouch:
            return self.com_stand + (self.com_crouch - self.com_stand) * _smoothstep(t / self.t_crouch)
        s = min((t - self.t_crouch) / self.t_push, 1.0)
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2  # Hermite: rest at the squat, v0 at take-off
        return self.com_crouch + h01 * (self.com_take - self.com_crouch) + h11 * self.t_push * self.v0

    def place(self, t: float, q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        rot = self.rot_yaw @ _rot_x(-self.pitch(t))
        return rot, self.com(t) - rot @ self.cb

    def pose(self, t: float) -> np.ndarray:
        if t <= 0.0:
            return self.idle(t)
        if t <= self.t_crouch:
            q = _blend(self.idle(0.0), self.upper_crouch, _smoothstep(t / self.t_crouch))
        else:
            s = min((t - self.t_crouch) / self.t_push, 1.0)
            q = _blend(self.upper_crouch, self.upper_take, s * s)
        rot, origin = self.place(t)
        theta, psi = self.pitch(t), self.foot_pitch(t)
        foot = _rot_x(psi) @ (_REST[_KI["l_ankle"]] - _REST[_KI["l_toe"]]) * self.h
        thigh, shank = SEGMENT_FRACTIONS["thigh"] * self.h, SEGMENT_FRACTIONS["shank"] * self.h
        q = q.copy()
        for s in "lr":
            ankle_w = self.toes[s] + self.rot_yaw @ foot
            rel = rot.T @ (ankle_w - origin) - _REST[_KI[f"{s}_hip"]] * self.h
            alpha, kappa = _leg_ik(float(rel[1]), float(rel[2]), thigh, shank)
            for name, vec in _leg(s, alpha, kappa, ankle=psi + theta - alpha + kappa).items():
                q[_JI[name]] = vec
        return q


def _jump_takeoff_com(h: float, rot_yaw: np.ndarray, toe_world: np.ndarray, lean: float, plantar: float) -> np.ndarray:
    """COM at take-off: body straight, pitched ``lean`` forward, ankles plantarflexed ``plantar``,
    toes at ``toe_world``."""
    q = _pose({**_leg("l", 0.0, 0.0, ankle=-plantar), **_leg("r", 0.0, 0.0, ankle=-plantar)})
    toe = _fk(q, h)[[_KI["l_toe"], _KI["r_toe"]]].mean(axis=0)
    return toe_world + rot_yaw @ _rot_x(-lean) @ (_com_body(h) - toe)


def _jump_squat_com(h: float, rot_yaw: np.ndarray, toe_world: np.ndarray, pitch_crouch: float, depth: float,
                    back: float) -> np.ndarray:
    """COM in a flat-footed squat: hips ``depth`` x leg length from the ankles, ``back`` x that
    distance behind them (towards the quay), trunk pitched ``pitch_crouch`` forward."""
    d = depth * _LEG * h
    ankle = toe_world + rot_yaw @ (_REST[_KI["l_ankle"]] - _REST[_KI["l_toe"]]) * h
    fwd = rot_yaw @ np.array([0.0, 1.0, 0.0])
    hip = ankle - fwd * back * d + np.array([0.0, 0.0, d * math.sqrt(max(1.0 - back * back, 0.0))])
    return hip + rot_yaw @ _rot_x(-pitch_crouch) @ (_com_body(h) - _REST[_KI["pelvis"]] * h)


def _builder_jump(kind: str) -> Callable[..., _Motion]:
    dive = kind == "dive_head_first"

    def build(rng: np.random.Generator, p: MotionParams, h: float, span: float) -> _Motion:
        """Stands facing the water at the edge, squats, pushes off and flies into the water."""
        g = p.gravity_m_s2
        yaw = _facing_water_yaw(rng, 25.0)
        rot_yaw = _rot_z(yaw)
        pitch_axis = rot_yaw @ np.array([1.0, 0.0, 0.0])
        fwd = rot_yaw @ np.array([0.0, 1.0, 0.0])
        # take-off speed scales like a leg's (Froude): a child does not push off like an adult
        speed = _urange(rng, p.jump_speed_range_m_s) * min(1.0, math.sqrt(h / 1.75))
        elev = math.radians(_urange(rng, p.dive_elevation_range_deg if dive else p.jump_elevation_range_deg))
        v0 = fwd * speed * math.cos(elev) + np.array([0.0, 0.0, speed * math.sin(elev)])
        lean = math.radians(_urange(rng, p.dive_lean_range_deg if dive else p.jump_lean_range_deg))
        plantar = _u(rng, 0.3, 0.6)
        idle, _ = _idle_pose(rng)
        lateral = SEGMENT_FRACTIONS["hip_half_width"] * h * abs(math.cos(yaw))
        toe_world = np.array([_urange(rng, p.edge_gap_range_m) + lateral, _urange(rng, p.quay_y_range), 0.0])
        # upper body in the squat (arms swung back) and at take-off (forward / overhead)
        pitch_c = _u(rng, 0.25, 0.6)
        uc: dict[str, Sequence[float]] = {"spine": spine_bend(_u(rng, 0.0, 0.3))}
        ut: dict[str, Sequence[float]] = {}
        for s in "lr":
            uc.update(_arm(s, -_u(rng, 0.5, 1.0), _u(rng, 0.0, 0.2), _u(rng, 0.1, 0.4)))
            ut.update(_arm(s, _u(rng, 2.6, 3.0) if dive else _u(rng, 1.0, 2.6), _u(rng, 0.0, 0.3), _u(rng, 0.0, 0.3)))
        com_take = _jump_takeoff_com(h, rot_yaw, toe_world, lean, plantar)
        com_squat = _jump_squat_com(h, rot_yaw, toe_world, pitch_c, _u(rng, 0.7, 0.85), _u(rng, 0.1, 0.35))
        fl = _Ballistic(0.0, com_take, v0, np.eye(3), np.zeros(3), g)
        if dive:
            pitch_entry = math.radians(_urange(rng, p.dive_entry_pitch_range_deg))
        else:
            pitch_entry = math.radians(_u(rng, -15.0, 20.0))
        omega = (pitch_entry - lean) / fl.time_to_z(-p.drop_m)  # reach the water at that pitch
        kin = _JumpKinematics(h, rot_yaw, toe_world, idle, _pose(uc), pitch_c, _pose(ut), lean, plantar,
                              _u(rng, 0.3, 0.6), v0, omega, com_squat)
        t_leave = kin.t_leave

        if dive:
            fq: dict[str, Sequence[float]] = {"neck": spine_bend(_u(rng, 0.1, 0.4))}
            pike = _u(rng, 0.0, 0.6)
            for s in "lr":
                fq.update(_arm(s, _u(rng, 2.8, 3.1), _u(rng, 0.0, 0.15), _u(rng, 0.0, 0.2)))
                fq.update(_leg(s, pike, _u(rng, 0.0, 0.25), ankle=-_u(rng, 0.3, 0.7)))
            amps: dict[str, Sequence[float]] = {"l_hip": (0.08, 0, 0), "r_hip": (0.08, 0, 0),
                                                "l_knee": (0.08, 0, 0), "r_knee": (0.08, 0, 0)}
            variant = "dive"
        else:
            variant = str(rng.choice(["straight", "straight", "tuck", "run"]))
            fq = {}
            if variant == "tuck":  # cannonball: knees hugged
                for s in "lr":
                    fq.update(_leg(s, _u(rng, 1.5, 1.9), _u(rng, 1.8, 2.2), ankle=-0.3))
                    fq.update(_arm(s, _u(rng, 0.8, 1.2), _u(rng, 0.1, 0.3), _u(rng, 1.4, 1.9)))
                fq["spine"] = spine_bend(_u(rng, 0.3, 0.6))
                amps = {"l_shoulder": (0.05, 0.05, 0), "r_shoulder": (0.05, 0.05, 0)}
            else:
                for s in "lr":
                    fq.update(_leg(s, _u(rng, 0.0, 0.3), _u(rng, 0.0, 0.3), ankle=-0.3))
                    arms = str(rng.choice(["up", "out", "flail"]))
                    if arms == "up":
                        fq.update(_arm(s, _u(rng, 2.5, 3.0), _u(rng, 0.0, 0.3), _u(rng, 0.0, 0.4)))
                    elif arms == "out":
                        fq.update(_arm(s, _u(rng, 0.0, 0.6), _u(rng, 1.2, 1.7), _u(rng, 0.0, 0.5)))
                    else:
                        fq.update(_arm(s, _u(rng, 0.6, 2.0), _u(rng, 0.3, 1.0), _u(rng, 0.2, 0.8)))
                amps = {"l_shoulder": (0.3, 0.3, 0.1), "r_shoulder": (0.3, 0.3, 0.1), "l_elbow": (0.25, 0, 0),
                        "r_elbow": (0.25, 0, 0)}
                if variant == "run":  # running in the air
                    for s in "lr":
                        fq[f"{s}_hip"] = hip_flex(0.45)
                        fq[f"{s}_knee"] = knee_bend(0.8)
                    amps.update({"l_hip": (0.45, 0, 0), "r_hip": (0.45, 0, 0), "l_knee": (0.4, 0, 0),
                                 "r_knee": (0.4, 0, 0)})
        flight_base = _pose(fq)
        osc = _Osc(rng, amps, (1.0, 3.0))
        d_fl = _u(rng, 0.15, 0.3)
        q_take = kin.pose(t_leave)

        def pose_core(t: float) -> np.ndarray:
            if t <= t_leave:
                return kin.pose(t)
            tf = t - t_leave
            return _blend(q_take, flight_base + osc(tf) - osc(0.0), _smoothstep(tf / d_fl))

        info = {"yaw_rad": yaw, "takeoff_speed_m_s": speed, "elevation_rad": elev, "lean_rad": lean,
                "variant": variant, "entry_pitch_rad": pitch_entry, "push_s": kin.t_push}
        return _build_fall(rng, p, h, t_leave=t_leave, pre=kin.place, pose_core=pose_core, info=info,
                           flight_w=-omega * pitch_axis)

    return build


_BUILDERS: dict[str, Callable[..., _Motion]] = {
    "trip_topple": _builder_trip,
    "slip_backwards": _builder_slip,
    "jump_feet_first": _builder_jump("jump_feet_first"),
    "dive_head_first": _builder_jump("dive_head_first"),
    "stumble_sideways": _builder_stumble,
    "empty": _builder_empty,
    "walk": _builder_gait("walk"),
    "run": _builder_gait("run"),
    "walk_near_edge": _builder_gait("walk_near_edge"),
    "stand": _builder_stand,
    "sit_edge": _builder_sit,
    "lean_over": _builder_lean,
    "swim": _builder_swim,
}
assert set(_BUILDERS) == set(MOTION_KINDS)

# --------------------------------------------------------------------------- sampling


def _check_height(body_height_m: float) -> float:
    """The body height as a float, metres, or a ValueError outside [0.5, 2.5] m."""
    try:
        h = float(body_height_m)
    except (TypeError, ValueError) as err:
        raise ValueError(f"body_height_m must be a number in metres, got {body_height_m!r}") from err
    if not (math.isfinite(h) and 0.5 <= h <= 2.5):
        raise ValueError(f"body_height_m must be in [0.5, 2.5] m, got {body_height_m!r}")
    return h


def _check_kind(kind: str) -> str:
    """The kind, or a ValueError naming it and listing the known kinds."""
    if kind not in _BUILDERS:
        raise ValueError(f"unknown motion kind {kind!r}; known kinds: {', '.join(MOTION_KINDS)}")
    return kind


def _window_start(rng: np.random.Generator, p: MotionParams, events: Mapping[str, float], phase: str,
                  n_frames: int, dt: float) -> float:
    """Motion time of the first frame: one frame (chosen at random) falls inside ``phase``."""
    if phase == "full":
        return events["t_onset"] - _u(rng, 0.0, 0.5)
    if phase == "start":
        lo, hi = events["t_onset"], events["t_leave_quay"]
    elif phase == "mid_air":
        lo, hi = events["t_leave_quay"], events["t_water_contact"]
        if hi <= lo:
            hi = events["t_com_entry"]
    else:
        lo = events["t_water_contact"]
        hi = lo + p.splash_window_s
    anchor = _u(rng, lo, max(hi, lo))
    k = int(rng.integers(n_frames))
    return anchor - k * dt


def sample_motion(kind: str, rng: np.random.Generator, params: MotionParams | None = None, n_frames: int = 3,
                  body_height_m: float = 1.75, *, phase: str | None = None) -> MotionClip:
    """Sample one motion of ``kind`` for a person ``body_height_m`` tall at ``n_frames`` frames.

    ``rng`` is the only randomness (same seed -> identical clip). ``phase``
    forces the fall phase (one of :data:`FALL_PHASES` or "full"; fall kinds
    only; otherwise drawn from ``params.fall_phase_weights``).
    """
    _check_kind(kind)
    p = MotionParams() if params is None else params
    if not isinstance(p, MotionParams):
        raise TypeError(f"params must be a MotionParams, got {type(p).__name__}")
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise ValueError(f"n_frames must be an integer >= 1, got {n_frames!r}")
    n_frames = int(n_frames)
    h = _check_height(body_height_m)
    if phase is not None and phase not in FALL_PHASES + ("full",):
        raise ValueError(f"unknown fall phase {phase!r}; known: {', '.join(FALL_PHASES + ('full',))}")
    if p.frame_interval_range_s is not None:
        dt = _urange(rng, p.frame_interval_range_s)
    else:
        dt = float(p.frame_interval_s)
    span = (n_frames - 1) * dt
    motion = _BUILDERS[kind](rng, p, h, span)
    used_phase: str | None = None
    t0 = 0.0
    if kind in FALL_KINDS:
        if phase is None:
            w = np.asarray(p.fall_phase_weights, dtype=np.float64)
            phase = FALL_PHASES[int(rng.choice(len(FALL_PHASES), p=w / w.sum()))]
        used_phase = phase
        t0 = _window_start(rng, p, motion.events, phase, n_frames, dt)
    times = t0 + dt * np.arange(n_frames)
    mats = np.zeros((n_frames, 4, 4))
    poses: list[Pose] = []
    for i, t in enumerate(times):
        r, o, q = motion.state(float(t))
        mats[i, :3, :3] = r
        mats[i, :3, 3] = o
        mats[i, 3, 3] = 1.0
        poses.append(array_to_pose(q))
    events = {k: float(v - t0) for k, v in motion.events.items()}
    return MotionClip(kind=kind, label=MOTION_LABELS[kind], times_s=times - t0, body_to_world=mats, poses=poses,
                      events=events, body_height_m=h, frame_interval_s=dt, drop_m=float(p.drop_m),
                      wall_batter_m=float(p.wall_batter_m), phase=used_phase,
                      person_present=motion.person_present, info=dict(motion.info))


def sample_kind(rng: np.random.Generator, fall_ratio: float = 0.5, params: MotionParams | None = None,
                in_water_ratio: float = 0.0) -> str:
    """Draw a kind: "swim" with probability ``in_water_ratio``, else a fall kind with probability
    ``fall_ratio``, else a no-fall kind; within a group by ``params.kind_weights``."""
    p = MotionParams() if params is None else params
    for name, v in (("fall_ratio", fall_ratio), ("in_water_ratio", in_water_ratio)):
        if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
            raise ValueError(f"{name} must be in [0, 1], got {v!r}")
    u = rng.uniform()
    if u < in_water_ratio:
        group = IN_WATER_KINDS
    elif rng.uniform() < fall_ratio:
        group = FALL_KINDS
    else:
        group = NO_FALL_KINDS
    w = np.array([p.kind_weight(k) for k in group])
    if w.sum() <= 0:
        raise ValueError(f"MotionParams.kind_weights gives zero weight to every kind of {group}")
    return str(group[int(rng.choice(len(group), p=w / w.sum()))])


# --------------------------------------------------------------------------- label geometry


def com_world(clip: MotionClip, body_height_m: float | None = None) -> np.ndarray:
    """World centre-of-mass positions ``(T, 3)``, metres (the body-frame point (0, 0, 0.55 H))."""
    h = clip.body_height_m if body_height_m is None else _check_height(body_height_m)
    m = np.asarray(clip.body_to_world, dtype=np.float64)
    return m[:, :3, :3] @ _com_body(h) + m[:, :3, 3]


def keypoints_world(clip: MotionClip, body_height_m: float | None = None) -> np.ndarray:
    """World stick-figure keypoints ``(T, K, 3)`` (order :data:`KEYPOINTS`), metres."""
    h = clip.body_height_m if body_height_m is None else _check_height(body_height_m)
    kp = _fk(np.stack([pose_to_array(q) for q in clip.poses]), h)
    m = np.asarray(clip.body_to_world, dtype=np.float64)
    return np.einsum("tij,tkj->tki", m[:, :3, :3], kp) + m[:, None, :3, 3]


def off_quay(clip: MotionClip, body_height_m: float | None = None) -> np.ndarray:
    """Per frame ``(T,)`` bool: the COM is beyond the edge (X < 0) and below the quay level (Z < 0),
    where nothing on the quay can hold it. False for every frame of an empty clip."""
    if not clip.person_present:
        return np.zeros(clip.n_frames, dtype=bool)
    c = com_world(clip, body_height_m)
    return (c[:, 0] < 0.0) & (c[:, 2] < 0.0)


def has_left_quay(clip: MotionClip, body_height_m: float | None = None) -> bool:
    """True when some frame has the COM beyond the edge (X < 0) and below the quay level (Z < 0):
    the person is falling or in the water. A sitting or leaning person's COM stays above Z = 0."""
    return bool(off_quay(clip, body_height_m).any())


def min_body_z(clip: MotionClip, body_height_m: float | None = None) -> np.ndarray:
    """Approximate lowest body point per frame ``(T,)``: the lowest stick-figure keypoint's Z, metres."""
    return keypoints_world(clip, body_height_m)[:, :, 2].min(axis=1)


def quay_penetration(clip: MotionClip, body_height_m: float | None = None) -> np.ndarray:
    """Per frame ``(T,)``: how deep (metres, >= 0) the deepest keypoint lies inside the quay block
    above the water line (below Z = 0, on the quay side of the wall face, above Z = -drop)."""
    if not clip.person_present:
        return np.zeros(clip.n_frames)
    return _penetration(keypoints_world(clip, body_height_m), clip.drop_m, clip.wall_batter_m).max(axis=1)


__all__ = [
    "ARM_HANG_DEG", "COM_HEIGHT_FRACTION", "ELBOW_REST_DEG", "FALL_KINDS", "FALL_PHASES", "FOOT_KEYPOINTS",
    "IN_WATER_KINDS", "JOINTS", "KEYPOINTS", "LABEL_NAMES", "MOTION_KINDS", "MOTION_LABELS", "NO_FALL_KINDS",
    "SEGMENT_FRACTIONS", "SIT_EDGE_HANGING_KEYPOINTS", "MotionClip", "MotionParams", "Pose", "ankle_flex",
    "array_to_pose", "com_world", "compose", "elbow_bend", "has_left_quay", "hip_abduct", "hip_flex",
    "keypoints_world", "knee_bend", "matrix_to_rotvec", "min_body_z", "off_quay", "pose_to_array",
    "quay_penetration", "rest_pose", "rotvec_to_matrix", "sample_kind", "sample_motion", "shoulder_abduct",
    "shoulder_flex", "spine_bend", "spine_side_bend", "spine_twist", "stick_figure", "yaw_facing",
]
