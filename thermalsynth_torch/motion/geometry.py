"""Label geometry: where a clip's body is relative to the quay (world frame of the package
docstring: quay Z = 0 for X >= 0, wall face from the edge down to X = -batter at Z = -drop)."""
from __future__ import annotations

import numpy as np

from .params import MotionClip
from .pose import pose_arrays
from .skeleton import check_height, com_body, forward_kinematics


def wall_x(z: np.ndarray, drop: float, batter: float) -> np.ndarray:
    """X of the quay wall face at height ``z`` (<= 0): 0 at the edge, -batter at the water line."""
    return -batter * np.clip(-np.asarray(z, dtype=np.float64) / drop, 0.0, 1.0)


def penetration(kp_world: np.ndarray, drop: float, batter: float) -> np.ndarray:
    """Depth (m, >= 0) of each keypoint inside the quay block above the water line."""
    x, z = kp_world[..., 0], kp_world[..., 2]
    depth = np.minimum(x - wall_x(z, drop, batter), -z)
    return np.where((z < 0) & (z > -drop), np.maximum(depth, 0.0), 0.0)


def com_world(clip: MotionClip, body_height_m: float | None = None) -> np.ndarray:
    """World centre-of-mass positions ``(T, 3)``, metres (the body-frame point (0, 0, 0.55 H))."""
    h = clip.body_height_m if body_height_m is None else check_height(body_height_m)
    m = np.asarray(clip.body_to_world, dtype=np.float64)
    return m[:, :3, :3] @ com_body(h) + m[:, :3, 3]


def keypoints_world(clip: MotionClip, body_height_m: float | None = None) -> np.ndarray:
    """World stick-figure keypoints ``(T, K, 3)`` (order ``KEYPOINTS``), metres."""
    h = clip.body_height_m if body_height_m is None else check_height(body_height_m)
    kp = forward_kinematics(pose_arrays(clip.poses), h)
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
    return penetration(keypoints_world(clip, body_height_m), clip.drop_m, clip.wall_batter_m).max(axis=1)
