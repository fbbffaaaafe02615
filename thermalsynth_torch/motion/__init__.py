"""Procedural motions of one person at a harbour quay edge (paper 3.2 / 3.5).

The paper animates Mixamo characters in Unity ("walking, running, jumping,
falling, etc."); this package replaces those animations with small procedural,
physically plausible motions, sampled per clip and evaluated at ``T``
timestamps ``frame_interval_s`` apart. numpy only: the body mesh comes from
:mod:`thermalsynth_torch.people`, which uses the same pose convention
(:mod:`.pose`).

Layout: :mod:`.pose` (joints, the pose convention, rotations), :mod:`.skeleton`
(stick figure, forward kinematics, centre of mass), :mod:`.params` (kinds,
:class:`MotionParams`, :class:`MotionClip`, the builders' interface),
:mod:`.gait` (walk, run, stand, empty), :mod:`.quayside` (lean, sit, swim),
:mod:`.falls` (trip, slip, stumble, jump, dive), :mod:`.flight` (ballistic
flight, water contact, floating), :mod:`.geometry` (label geometry). Each kind
is a builder whose ``sample(rng, params, height, span)`` makes every random
draw and whose ``state(t)`` evaluates the motion at any time.

World frame (fixed)
-------------------
Metres, right-handed, Z up. The quay surface is the plane Z = 0 for X >= 0;
the stone edge is the line X = 0; the water is X < 0 with its surface at
Z = -drop (``MotionParams.drop_m`` > 0). The quay wall runs from the edge
(X = 0, Z = 0) down to its foot at (X = -wall_batter, Z = -drop)
(``MotionParams.wall_batter_m``, 0 = vertical wall; same as
``thermalsynth_torch.scene``). Y runs along the quay. Water is deep: what is
below Z = -drop is under water and hidden by the renderer's water plane.
``MotionClip.body_to_world[t]`` maps body-frame points (:mod:`.pose`) to world
points: ``p_world = R @ p_body + t``.

Motions
-------
Fall kinds (label 1, :data:`FALL_KINDS`, :mod:`.falls`): ``trip_topple``,
``slip_backwards``, ``jump_feet_first``, ``dive_head_first``,
``stumble_sideways``. No-fall kinds (label 0, :data:`NO_FALL_KINDS`): ``empty``
(no person: ``person_present`` is False, identity transforms, rest poses),
``walk``, ``run``, ``stand``, ``sit_edge`` (sitting on the edge stone, legs
dangling over the water, tucked forward where the wall is low or battered),
``lean_over`` (toes at the edge, bent forward at the hips over the water),
``walk_near_edge`` (0.3-0.8 m from the edge, parallel to it). In-water kind
(label 2 "in_water", :data:`IN_WATER_KINDS`): ``swim`` (already in the water:
treading water, or a head-up breaststroke along the quay; neither a fall nor a
person on the quay: the dataset decides how to map it; :func:`has_left_quay` is
True for it). Walking and running: IK legs, the stance foot planted (cadence
1.8-2.0 steps/s walking, 2.8-3.2 running, rising with speed and, at equal
speed, with shorter legs as sqrt(1.75 m / H)).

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
phase. The fourth phase, ``after_entry``, puts the frames up to a few seconds
after the COM entry (the body afloat: treading, still or limp, drifting and
bobbing; :class:`~.flight.Water`), as real annotations label a fall from the
edge to several seconds in the water (:data:`AFTER_ENTRY_S`). For longer
spacings (e.g. 0.2 s, to show more motion per sample, or a subsampled test
set) set ``frame_interval_s``, or ``frame_interval_range_s`` to draw the
spacing per clip (e.g. ``(1/30, 0.2)``).
"""
from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from .falls import Jump, SlipBackwards, StumbleSideways, TripTopple
from .gait import Empty, Stand, Walk
from .geometry import com_world, has_left_quay, keypoints_world, min_body_z, off_quay, quay_penetration
from .params import (
    AFTER_ENTRY_S,
    FALL_KINDS,
    FALL_PHASES,
    HARBOR_MANNEQUIN_FALL_FRAMES,
    IN_WATER_KINDS,
    LABEL_NAMES,
    MOTION_KINDS,
    MOTION_LABELS,
    NO_FALL_KINDS,
    Motion,
    MotionClip,
    MotionParams,
    shift_events,
    uniform,
    uniform_in,
    with_after_entry,
)
from .pose import (
    ARM_HANG_DEG,
    ELBOW_REST_DEG,
    JOINTS,
    Pose,
    PoseFrames,
    ankle_flex,
    array_to_pose,
    compose,
    elbow_bend,
    hip_abduct,
    hip_flex,
    knee_bend,
    matrix_to_rotvec,
    pose_arrays,
    pose_to_array,
    rest_pose,
    rotvec_to_matrix,
    shoulder_abduct,
    shoulder_flex,
    spine_bend,
    spine_side_bend,
    spine_twist,
    yaw_facing,
)
from .quayside import SIT_EDGE_HANGING_KEYPOINTS, Lean, Sit, Swim
from .skeleton import COM_HEIGHT_FRACTION, FOOT_KEYPOINTS, KEYPOINTS, SEGMENT_FRACTIONS, check_height, stick_figure

BUILDERS: dict[str, Callable[[np.random.Generator, MotionParams, float, float], Motion]] = {
    "trip_topple": TripTopple.sample,
    "slip_backwards": SlipBackwards.sample,
    "jump_feet_first": functools.partial(Jump.sample, dive=False),
    "dive_head_first": functools.partial(Jump.sample, dive=True),
    "stumble_sideways": StumbleSideways.sample,
    "empty": Empty.sample,
    "walk": functools.partial(Walk.sample, kind="walk"),
    "run": functools.partial(Walk.sample, kind="run"),
    "walk_near_edge": functools.partial(Walk.sample, kind="walk_near_edge"),
    "stand": Stand.sample,
    "sit_edge": Sit.sample,
    "lean_over": Lean.sample,
    "swim": Swim.sample,
}
"""Each kind's ``sample(rng, params, height_m, span_s)``: all of one motion's draws."""
assert set(BUILDERS) == set(MOTION_KINDS)


def _check_kind(kind: str) -> str:
    """The kind, or a ValueError naming it and listing the known kinds."""
    if kind not in BUILDERS:
        raise ValueError(f"unknown motion kind {kind!r}; known kinds: {', '.join(MOTION_KINDS)}")
    return kind


def _window_start(rng: np.random.Generator, p: MotionParams, events: Mapping[str, float], phase: str,
                  n_frames: int, dt: float) -> float:
    """Motion time of the first frame: one frame (chosen at random) falls inside ``phase``.

    ``after_entry``: a duration ``D`` is drawn from ``p.after_entry_s`` and every frame lies in
    ``[t_com_entry + p.AFTER_ENTRY_MIN_S, t_com_entry + D]`` (the first frame at the lower end
    when the frames span more than that window)."""
    if phase == "after_entry":
        lo = events["t_com_entry"] + p.AFTER_ENTRY_MIN_S
        hi = events["t_com_entry"] + uniform_in(rng, p.after_entry_s) - (n_frames - 1) * dt
        return uniform(rng, lo, max(hi, lo))
    if phase == "full":
        return events["t_onset"] - uniform(rng, 0.0, 0.5)
    if phase == "start":
        lo, hi = events["t_onset"], events["t_leave_quay"]
    elif phase == "mid_air":
        lo, hi = events["t_leave_quay"], events["t_water_contact"]
        if hi <= lo:
            hi = events["t_com_entry"]
    else:
        lo = events["t_water_contact"]
        hi = lo + p.splash_window_s
    anchor = uniform(rng, lo, max(hi, lo))
    k = int(rng.integers(n_frames))
    return anchor - k * dt


def sample_motion(kind: str, rng: np.random.Generator, params: MotionParams | None = None, n_frames: int = 3,
                  body_height_m: float = 1.75, *, phase: str | None = None) -> MotionClip:
    """Sample one motion of ``kind`` for a person ``body_height_m`` tall at ``n_frames`` frames.

    ``rng`` is the only randomness (same seed -> identical clip). ``phase``
    forces the fall phase (one of :data:`FALL_PHASES` or "full"; fall kinds
    only; otherwise drawn from ``params.fall_phase_weights``). Forcing
    ``after_entry`` also turns the after-entry body on
    (``MotionParams.after_entry_motion`` None -> True).
    """
    _check_kind(kind)
    p = MotionParams() if params is None else params
    if not isinstance(p, MotionParams):
        raise TypeError(f"params must be a MotionParams, got {type(p).__name__}")
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise ValueError(f"n_frames must be an integer >= 1, got {n_frames!r}")
    n_frames = int(n_frames)
    h = check_height(body_height_m)
    if phase is not None and phase not in FALL_PHASES + ("full",):
        raise ValueError(f"unknown fall phase {phase!r}; known: {', '.join(FALL_PHASES + ('full',))}")
    if phase == "after_entry" and p.after_entry_motion is None:
        p = dataclasses.replace(p, after_entry_motion=True)
    if p.frame_interval_range_s is not None:
        dt = uniform_in(rng, p.frame_interval_range_s)
    else:
        dt = float(p.frame_interval_s)
    span = (n_frames - 1) * dt
    motion = BUILDERS[kind](rng, p, h, span)
    used_phase: str | None = None
    t0 = 0.0
    if kind in FALL_KINDS:
        if phase is None:
            w = np.asarray(p.phase_weights, dtype=np.float64)
            phase = FALL_PHASES[int(rng.choice(len(FALL_PHASES), p=w / w.sum()))]
        used_phase = phase
        t0 = _window_start(rng, p, motion.events, phase, n_frames, dt)
    return _frames_of(motion, kind, t0, n_frames, dt, h, p, used_phase)


def _frames_of(motion: Motion, kind: str, t0: float, n_frames: int, dt: float, h: float, p: MotionParams,
               phase: str | None) -> MotionClip:
    """The clip of ``motion`` whose first frame is at motion time ``t0``."""
    times = t0 + dt * np.arange(n_frames)
    mats, poses = motion.states(times)
    events = shift_events(motion.events, t0)
    return MotionClip(kind=kind, times_s=times - t0, body_to_world=mats, poses=PoseFrames(poses),
                      events=events, body_height_m=h, frame_interval_s=dt, drop_m=float(p.drop_m),
                      wall_batter_m=float(p.wall_batter_m), phase=phase,
                      person_present=motion.person_present, info=dict(motion.info), source=motion)


def rewindow(clip: MotionClip, rng: np.random.Generator, params: MotionParams) -> MotionClip:
    """Other frames of the same fall: a new first frame drawn from ``rng`` in
    the clip's phase (as :func:`sample_motion` places it; the after-entry
    duration drawn anew), the body, its path and its frame interval kept."""
    if clip.source is None or clip.phase is None:
        raise ValueError(f"rewindow: a fall clip made by sample_motion is needed, got kind {clip.kind!r} "
                         f"phase {clip.phase!r}")
    n, dt = clip.n_frames, clip.frame_interval_s
    t0 = _window_start(rng, params, clip.source.events, clip.phase, n, dt)
    return _frames_of(clip.source, clip.kind, t0, n, dt, clip.body_height_m, params, clip.phase)


def draw_kind(rng: np.random.Generator, want_fall: bool, fall_kinds: Sequence[str], no_fall_kinds: Sequence[str],
              empty_ratio: float) -> str:
    """The motion kind of one clip, the dataset's only kind draw.

    Whether the clip is a fall is drawn by the caller (``rng.uniform() <
    fall_ratio``, once per clip), so that a fall draw redrawn after an
    invisible try stays a fall. ``want_fall``: one of ``fall_kinds``,
    uniformly. Otherwise ``"empty"`` (no person) with probability
    ``empty_ratio`` (in [0, 1]; one ``rng.uniform()`` is always drawn) or when
    ``no_fall_kinds`` is empty, else one of ``no_fall_kinds``, uniformly.

    >>> draw_kind(np.random.default_rng(0), True, ("trip_topple",), ("walk",), 0.2)
    'trip_topple'
    >>> draw_kind(np.random.default_rng(0), False, ("trip_topple",), (), 0.0)
    'empty'
    """
    if want_fall:
        return str(rng.choice(fall_kinds))
    if rng.uniform() < empty_ratio or not no_fall_kinds:
        return "empty"
    return str(rng.choice(no_fall_kinds))


__all__ = [
    "AFTER_ENTRY_S", "ARM_HANG_DEG", "BUILDERS", "COM_HEIGHT_FRACTION", "ELBOW_REST_DEG", "FALL_KINDS", "FALL_PHASES",
    "FOOT_KEYPOINTS", "HARBOR_MANNEQUIN_FALL_FRAMES", "IN_WATER_KINDS", "JOINTS", "KEYPOINTS", "LABEL_NAMES",
    "MOTION_KINDS", "MOTION_LABELS",
    "Motion", "MotionClip", "MotionParams", "NO_FALL_KINDS", "Pose", "PoseFrames", "SEGMENT_FRACTIONS",
    "SIT_EDGE_HANGING_KEYPOINTS", "ankle_flex", "array_to_pose", "com_world", "compose", "draw_kind", "elbow_bend",
    "has_left_quay", "hip_abduct", "hip_flex", "keypoints_world", "knee_bend", "matrix_to_rotvec", "min_body_z",
    "off_quay", "pose_arrays", "pose_to_array", "quay_penetration", "rest_pose", "rewindow", "rotvec_to_matrix",
    "sample_motion", "shoulder_abduct", "shoulder_flex", "spine_bend", "spine_side_bend", "spine_twist", "stick_figure",
    "with_after_entry", "yaw_facing",
]
