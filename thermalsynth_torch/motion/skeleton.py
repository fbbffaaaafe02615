"""The stick figure: segment fractions, keypoints, forward kinematics, the centre of mass.

Physics and label geometry use :func:`stick_figure`, a forward-kinematics
skeleton with segment lengths as fractions of the body height ``H``
(Drillis & Contini / Winter anthropometry, :data:`SEGMENT_FRACTIONS`): leg (hip
joint to floor) 0.530, torso + head 0.470, thigh 0.245, shank 0.246, ankle
height 0.039, foot 0.145 (heel 0.035 behind, toe 0.110 ahead of the ankle),
upper arm 0.188, forearm 0.145, hand 0.108, shoulder height 0.818, shoulder
half-width 0.129, hip-joint half-spacing 0.055. The centre of mass (COM) is
the body-frame point (0, 0, 0.55 H), carried rigidly by the pelvis: limb
articulation moves the true COM by a few centimetres, which is ignored, so
the ballistic flight of :mod:`.flight` is exact for this point.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from .pose import ARM_HANG_DEG, ELBOW_REST_DEG, JOINT_INDEX, pose_to_array, rotvec_to_matrix

SEGMENT_FRACTIONS: dict[str, float] = {
    "leg": 0.530, "torso_head": 0.470, "thigh": 0.245, "shank": 0.246, "ankle_height": 0.039,
    "foot": 0.145, "heel_behind_ankle": 0.035, "toe_ahead_of_ankle": 0.110,
    "upper_arm": 0.188, "forearm": 0.145, "hand": 0.108, "shoulder_height": 0.818,
    "shoulder_half_width": 0.129, "hip_half_width": 0.055, "neck_base_height": 0.830,
    "head_centre_height": 0.935,
}
"""Segment lengths and heights as fractions of the body height (see the module docstring)."""

COM_HEIGHT_FRACTION = 0.55
"""Centre of mass: body-frame point (0, 0, 0.55 H), rigid with the pelvis."""

LEG_FRACTION = SEGMENT_FRACTIONS["thigh"] + SEGMENT_FRACTIONS["shank"]
"""Hip joint to ankle, fraction of the height."""
HIP_FRACTION = SEGMENT_FRACTIONS["leg"]
"""Hip joints' height above the floor in the rest pose, fraction of the height."""


def _rest_keypoints() -> dict[str, np.ndarray]:
    """Rest-pose keypoints in the body frame, fractions of the height."""
    f = SEGMENT_FRACTIONS
    kp: dict[str, np.ndarray] = {}
    kp["pelvis"] = np.array([0.0, 0.0, HIP_FRACTION])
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
        kp[f"{s}_hip"] = np.array([hx, 0.0, HIP_FRACTION])
        kp[f"{s}_knee"] = np.array([hx, 0.0, HIP_FRACTION - f["thigh"]])
        kp[f"{s}_ankle"] = np.array([hx, 0.0, f["ankle_height"]])
        kp[f"{s}_heel"] = np.array([hx, -f["heel_behind_ankle"], 0.0])
        kp[f"{s}_toe"] = np.array([hx, f["toe_ahead_of_ankle"], 0.0])
    return kp


_REST_KP = _rest_keypoints()
KEYPOINTS: tuple[str, ...] = tuple(_REST_KP)
"""Stick-figure keypoints returned by :func:`stick_figure`."""
KEYPOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(KEYPOINTS)}
"""Row of each keypoint in a ``(..., len(KEYPOINTS), 3)`` array."""
REST_KEYPOINTS = np.stack([_REST_KP[k] for k in KEYPOINTS])
"""Rest-pose keypoints ``(K, 3)``, body frame, fractions of the height."""

FOOT_KEYPOINTS: tuple[str, ...] = ("l_heel", "l_toe", "r_heel", "r_toe")
_FOOT = np.array([KEYPOINT_INDEX[k] for k in FOOT_KEYPOINTS])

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
_KI = KEYPOINT_INDEX


def _chain_levels() -> tuple[tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray], ...]:
    """:data:`_CHAIN` grouped by depth below the pelvis (4 levels for 13 joints):
    per level (joints, their parents or None at the root, for each carried
    keypoint its joint's row in the level, its pivot, the keypoint, its rest
    offset from the pivot in fractions of the height)."""
    depth: dict[str, int] = {}
    for j, p, _, _ in _CHAIN:
        depth[j] = 0 if p is None else depth[p] + 1
    levels = []
    for d in range(max(depth.values()) + 1):
        rows = [c for c in _CHAIN if depth[c[0]] == d]
        owner = [i for i, (_, _, _, ch) in enumerate(rows) for _ in ch]
        pivots = [_KI[piv] for _, _, piv, ch in rows for _ in ch]
        carried = [_KI[c] for _, _, _, ch in rows for c in ch]
        levels.append((np.array([JOINT_INDEX[j] for j, _, _, _ in rows]),
                       None if d == 0 else np.array([JOINT_INDEX[p] for _, p, _, _ in rows]),
                       np.array(owner), np.array(pivots), np.array(carried),
                       REST_KEYPOINTS[carried] - REST_KEYPOINTS[pivots]))
    return tuple(levels)


_CHAIN_LEVELS = _chain_levels()


def check_height(body_height_m: float) -> float:
    """The body height as a float, metres, or a ValueError outside [0.5, 2.5] m."""
    try:
        h = float(body_height_m)
    except (TypeError, ValueError) as err:
        raise ValueError(f"body_height_m must be a number in metres, got {body_height_m!r}") from err
    if not (math.isfinite(h) and 0.5 <= h <= 2.5):
        raise ValueError(f"body_height_m must be in [0.5, 2.5] m, got {body_height_m!r}")
    return h


def forward_kinematics(pose_arr: np.ndarray, height: float) -> np.ndarray:
    """Rotation vectors ``(..., J, 3)`` -> body-frame keypoints ``(..., K, 3)`` in metres."""
    pose_arr = np.asarray(pose_arr, dtype=np.float64)
    batch = pose_arr.shape[:-2]
    local = rotvec_to_matrix(pose_arr)
    pts = np.broadcast_to(REST_KEYPOINTS * height, batch + REST_KEYPOINTS.shape).copy()
    glob = np.empty(local.shape)
    # One level of the tree at a time (every joint of a level in one matmul): this runs
    # ~20 times per sampled fall, mostly on single poses, where numpy's per-call overhead
    # is the cost, so 4 levels instead of 13 joints take 0.65x the time.
    for joints, parents, owner, pivots, carried, offsets in _CHAIN_LEVELS:
        g = local[..., joints, :, :] if parents is None else glob[..., parents, :, :] @ local[..., joints, :, :]
        glob[..., joints, :, :] = g
        pts[..., carried, :] = pts[..., pivots, :] + (g[..., owner, :, :] @ (offsets * height)[:, :, None])[..., 0]
    return pts


def stick_figure(pose: Mapping[str, Sequence[float]], body_height_m: float) -> dict[str, np.ndarray]:
    """Body-frame keypoints (metres, :data:`KEYPOINTS`) of ``pose`` for a person ``body_height_m`` tall.

    Same joint conventions as the body model; missing joints are at rest.

    >>> kp = stick_figure({}, 1.75)
    >>> round(float(kp["head_top"][2]), 3), round(float(kp["pelvis"][2]), 4)
    (1.75, 0.9275)
    """
    h = check_height(body_height_m)
    pts = forward_kinematics(pose_to_array(pose), h)
    return {k: pts[i].copy() for i, k in enumerate(KEYPOINTS)}


def com_body(height: float) -> np.ndarray:
    """The COM in the body frame (metres): 0.55 H above the floor, rigid with the pelvis."""
    return np.array([0.0, 0.0, COM_HEIGHT_FRACTION * height])


def ground_origin(rot: np.ndarray, pose_arr: np.ndarray, height: float, anchor_kp: Sequence[str],
                  anchor_world_xy: Sequence[float]) -> np.ndarray:
    """Body origin that puts the mean of ``anchor_kp`` at ``anchor_world_xy`` and the lowest foot
    keypoint on the quay surface (Z = 0)."""
    kp = forward_kinematics(pose_arr, height) @ rot.T
    a = kp[[_KI[k] for k in anchor_kp]].mean(axis=0)
    z = -kp[_FOOT, 2].min()
    return np.array([anchor_world_xy[0] - a[0], anchor_world_xy[1] - a[1], z])
