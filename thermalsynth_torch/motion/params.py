"""What the motions share: the kinds and labels, :class:`MotionParams` (how motions are
sampled), :class:`MotionClip` (one sampled motion) and the :class:`Motion` interface of
the builders."""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .pose import Pose, arm

if TYPE_CHECKING:  # the config imports nothing from here; only the annotation needs it
    from ..config import MotionConfig, SceneConfig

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
"""Every kind :func:`~thermalsynth_torch.motion.sample_motion` knows."""

LABEL_NAMES: dict[int, str] = {0: "no_fall", 1: "fall", 2: "in_water"}
MOTION_LABELS: dict[str, int] = {
    **{k: 1 for k in FALL_KINDS}, **{k: 0 for k in NO_FALL_KINDS}, **{k: 2 for k in IN_WATER_KINDS},
}
"""Label of each kind (see :data:`LABEL_NAMES`); the dataset decides the final
label from the rendering, these are the motion's intent."""

FALL_PHASES: tuple[str, ...] = ("start", "mid_air", "splash", "after_entry")
"""Parts of a fall the frames can cover (weights: ``MotionParams.fall_phase_weights``);
``sample_motion(..., phase="full")`` also starts the clip just before the onset.
``after_entry`` (seconds after the COM entered the water, the body afloat) is last, so
that a zero weight for it draws exactly what the three earlier phases drew before."""

HARBOR_MANNEQUIN_FALL_FRAMES: tuple[int, ...] = (
    64, 126, 88, 84, 146, 156, 101, 136, 71, 150, 96, 57, 75, 80, 77, 59, 105, 83, 85, 79, 137, 127,
)
"""Frames (25 FPS, inclusive ``end - start + 1``) of the 22 annotated mannequin falls of
jagob/harborfront-vad ``src/data/harbor_mannequin.py`` (fall_01 ... fall_22; the intervals
ship as ``thermalsynth_torch/data/harbor_mannequin_intervals.json``)."""

EDGE_TO_ENTRY_S: tuple[float, float] = (0.5, 0.9)
"""Time from the edge to the COM entering the water of a fall from a 1-2.5 m quay, seconds
(what the builders give: trips ~0.7-0.9 s, jumps and dives ~0.5-0.8 s)."""

AFTER_ENTRY_S: tuple[float, float] = (1.4, 5.7)
"""Default range of the after-entry duration, seconds after the COM entry: the annotated
falls last 57-156 frames = 2.28-6.24 s (median 3.46 s) from the edge; minus the longest
edge-to-entry time of :data:`EDGE_TO_ENTRY_S` from the shortest interval, and the shortest
from the longest: 2.28 - 0.9 = 1.38 s and 6.24 - 0.5 = 5.74 s, rounded to (1.4, 5.7)."""


def with_after_entry(weights: Sequence[float], after_entry_weight: float) -> tuple[float, ...]:
    """The four phase weights for a share ``after_entry_weight`` (in [0, 1]) of after-entry
    clips, the other phases keeping their odds among the rest: ``w_i (1 - a)`` for the first
    three, ``a * sum(w)`` for after_entry. ``a = 0`` gives the three weights exactly, then 0.

    >>> with_after_entry((0.0, 0.5, 0.3), 0.0)
    (0.0, 0.5, 0.3, 0.0)
    >>> with_after_entry((0.0, 0.5, 0.3), 0.5)
    (0.0, 0.25, 0.15, 0.4)
    """
    a = float(after_entry_weight)
    if not (math.isfinite(a) and 0.0 <= a <= 1.0):
        raise ValueError(f"after_entry_weight must be in [0, 1], got {after_entry_weight!r}")
    w = tuple(float(x) for x in weights[:3])
    if a == 0.0:
        return (*w, 0.0)
    return (*(x * (1.0 - a) for x in w), a * sum(w))

# --------------------------------------------------------------------------- parameters


@dataclasses.dataclass(frozen=True)
class MotionParams:
    """How motions are sampled. Metres, seconds, m/s, degrees where named ``_deg``.

    ``frame_interval_s`` (default 0.04 s = 25 FPS) is the spacing of the T
    frames: the real test sets stack three consecutive 25/30 FPS frames (see
    the package docstring); ``frame_interval_range_s`` draws it per clip
    instead. ``fall_phase_weights`` weigh which part of a fall the frames cover
    (:data:`FALL_PHASES`: onset on the quay, in the air, the splash and first
    ``splash_window_s`` in the water). ``quay_y_range`` is where along the quay
    people appear (the LTD camera sees Y ~ 15-55 m of edge), ``quay_x_range_m``
    how far from the edge people walk, run or stand, ``near_edge_x_range_m``
    the body origin's distance from the edge for ``walk_near_edge``,
    ``edge_gap_range_m`` the gap between the edge and the feet at a fall's
    onset, at ``lean_over`` and before jumps. ``wall_batter_m``: the quay wall's
    foot lies this far beyond the edge (as the scene's ``wall_batter_m``; pass
    it on, so no limb is put through a sloped wall).

    Gaits: speed ranges and the cadence (steps/s) at the low and high end of
    the speed range (scaled by sqrt(1.75 m / H) for shorter legs). Jumps:
    take-off speed (scaled down by sqrt(H / 1.75 m) for children), elevation
    above the horizontal, trunk lean at take-off and the pitch at water entry
    (jumps: about 0 = upright feet first; dives: 90 = horizontal, 180 =
    vertical head down). ``slip_speed_range_m_s``: the heels' slip that tips a
    ``slip_backwards`` body; ``stumble_speed_range_m_s``: the sideways stagger
    of ``stumble_sideways``. ``float_depth_range``: COM depth under the
    surface when floating, fraction of the height; ``water_stop_time_range_s``:
    time constant of the stop in the water; ``swim_x_range_m``: where swimmers
    are (X < 0); ``swim_speed_range_m_s``: breaststroke speed along the quay.
    Default phase weights, 3 frames at 0.04 s: "start" clips keep the COM
    above the quay level (``has_left_quay`` False), about half of "mid_air"
    ones and all "splash" ones have left it. ``fall_phase_weights`` takes
    three weights (after_entry 0, as before the phase existed) or four.

    After entry (the fourth phase, :data:`AFTER_ENTRY_S`): each clip draws a
    duration ``D`` from ``after_entry_s`` (seconds) and puts all its frames in
    ``[t_com_entry + AFTER_ENTRY_MIN_S, t_com_entry + D]``. The body afloat
    (drawn only when ``after_entry_motion`` is on: True, or None and the
    after_entry weight > 0, so that other configurations draw what they drew
    before): one of ``after_entry_variant_weights`` (``tread``: treading water,
    arms moving; ``still``: upright, arms and legs still; ``limp``: face down,
    limbs hanging), drifting at ``after_entry_drift_m_s`` (m/s, horizontal,
    away from or along the wall, reached with the stop's time constant),
    bobbing by ``after_entry_bob_m`` (amplitude, metres) at
    ``after_entry_bob_hz`` (Hz), the COM ``float_depth_range`` (fraction
    of the height) under the surface upright (head and shoulders out), and
    ``after_entry_limp_depth_range`` face down (the back at the surface).

    :meth:`from_config` builds it from the configuration tree.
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
    jump_entry_pitch_range_deg: tuple[float, float] = (-15.0, 20.0)
    dive_entry_pitch_range_deg: tuple[float, float] = (100.0, 170.0)
    slip_speed_range_m_s: tuple[float, float] = (0.4, 1.2)
    stumble_speed_range_m_s: tuple[float, float] = (0.6, 1.3)
    fall_phase_weights: tuple[float, ...] = (0.2, 0.5, 0.3)
    splash_window_s: float = 0.6
    float_depth_range: tuple[float, float] = (0.25, 0.35)
    water_stop_time_range_s: tuple[float, float] = (0.25, 0.45)
    swim_x_range_m: tuple[float, float] = (-8.0, -1.0)
    swim_speed_range_m_s: tuple[float, float] = (0.3, 0.8)
    after_entry_s: tuple[float, float] = AFTER_ENTRY_S
    after_entry_motion: bool | None = None
    after_entry_variant_weights: tuple[float, float, float] = (0.5, 0.25, 0.25)
    after_entry_drift_m_s: tuple[float, float] = (0.03, 0.3)
    after_entry_bob_m: tuple[float, float] = (0.015, 0.06)
    after_entry_bob_hz: tuple[float, float] = (0.3, 0.9)
    after_entry_limp_depth_range: tuple[float, float] = (0.0, 0.04)

    AFTER_ENTRY_MIN_S = 0.1
    """The first after-entry frame is at least this long after the COM entry, seconds."""
    AFTER_ENTRY_VARIANTS = ("tread", "still", "limp")

    @property
    def phase_weights(self) -> tuple[float, ...]:
        """``fall_phase_weights`` as one weight per :data:`FALL_PHASES` (three given: after_entry 0)."""
        w = tuple(float(x) for x in self.fall_phase_weights)
        return w + (0.0,) * (len(FALL_PHASES) - len(w))

    @property
    def after_entry_active(self) -> bool:
        """Whether falls draw the after-entry body (variant, drift, bob, depth)."""
        if self.after_entry_motion is not None:
            return bool(self.after_entry_motion)
        return self.phase_weights[FALL_PHASES.index("after_entry")] > 0.0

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
        for name, (lo, hi) in SPAN_BOUNDS.items():
            span(name, lo, hi)
        w = self.fall_phase_weights
        if (len(w) not in (3, len(FALL_PHASES)) or any(not math.isfinite(x) or x < 0 for x in w) or sum(w) <= 0):
            raise ValueError(f"MotionParams.fall_phase_weights must be 3 or {len(FALL_PHASES)} weights >= 0 "
                             f"with a positive sum (for {FALL_PHASES}), got {w!r}")
        v = self.after_entry_variant_weights
        if (len(v) != len(self.AFTER_ENTRY_VARIANTS) or any(not math.isfinite(x) or x < 0 for x in v)
                or sum(v) <= 0):
            raise ValueError(f"MotionParams.after_entry_variant_weights must be {len(self.AFTER_ENTRY_VARIANTS)} "
                             f"weights >= 0 with a positive sum (for {self.AFTER_ENTRY_VARIANTS}), got {v!r}")
        if self.after_entry_motion not in (None, True, False):
            raise ValueError(f"MotionParams.after_entry_motion must be None, True or False, "
                             f"got {self.after_entry_motion!r}")

    @classmethod
    def from_config(cls, motion: MotionConfig, scene: SceneConfig | None = None, **overrides: Any) -> MotionParams:
        """The parameters of ``motion`` (a ``config.MotionConfig``): every MotionConfig field that
        is also a MotionParams field (same name, same units), the quay's ``drop_m``,
        ``wall_batter_m`` and ``quay_y_range`` from ``scene`` (a ``config.SceneConfig``) when given,
        then ``overrides``. The one way the dataset turns its configuration into motions.
        ``motion.after_entry_weight`` (where the config has it) becomes the fourth phase weight
        (:func:`with_after_entry`; an override of ``fall_phase_weights`` with three weights gets
        it too)."""
        names = {f.name for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {f.name: getattr(motion, f.name) for f in dataclasses.fields(motion)
                                  if f.name in names}
        a = float(getattr(motion, "after_entry_weight", 0.0))
        w = overrides.pop("fall_phase_weights", cls.fall_phase_weights)
        if len(w) == 3 and a > 0.0:
            w = with_after_entry(w, a)
        kwargs["fall_phase_weights"] = w
        if scene is not None:
            kwargs.update(drop_m=scene.drop_m, wall_batter_m=scene.wall_batter_m,
                          quay_y_range=tuple(scene.quay_y_range))
        kwargs.update(overrides)
        return cls(**kwargs)


SPAN_BOUNDS: dict[str, tuple[float, float]] = {
    "walk_speed_range_m_s": (0.1, 3.0), "run_speed_range_m_s": (1.5, 10.0),
    "walk_cadence_range_steps_s": (0.5, 4.0), "run_cadence_range_steps_s": (1.5, 5.0),
    "quay_y_range": (-math.inf, math.inf), "quay_x_range_m": (0.3, math.inf),
    "near_edge_x_range_m": (0.15, math.inf), "edge_gap_range_m": (0.0, 1.0),
    "jump_speed_range_m_s": (0.5, 10.0), "jump_elevation_range_deg": (0.0, 80.0),
    "dive_elevation_range_deg": (-30.0, 80.0), "jump_lean_range_deg": (0.0, 80.0),
    "dive_lean_range_deg": (0.0, 85.0), "jump_entry_pitch_range_deg": (-45.0, 60.0),
    "dive_entry_pitch_range_deg": (45.0, 200.0), "slip_speed_range_m_s": (0.05, 3.0),
    "stumble_speed_range_m_s": (0.05, 3.0), "float_depth_range": (0.1, 0.5),
    "water_stop_time_range_s": (0.05, 3.0), "swim_x_range_m": (-math.inf, -0.2),
    "swim_speed_range_m_s": (0.0, 2.0), "after_entry_s": (0.1, 60.0),
    "after_entry_drift_m_s": (0.0, 2.0), "after_entry_bob_m": (0.0, 0.3), "after_entry_bob_hz": (0.05, 3.0),
    "after_entry_limp_depth_range": (-0.05, 0.2),
}
"""Allowed (low, high) bounds of each range field of :class:`MotionParams` (the
configuration's fields of the same names use the same bounds)."""


def uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """One uniform draw in [lo, hi)."""
    return float(rng.uniform(lo, hi))


def uniform_in(rng: np.random.Generator, r: Sequence[float]) -> float:
    """One uniform draw in the (low, high) range ``r``."""
    return float(rng.uniform(r[0], r[1]))


# --------------------------------------------------------------------------- the clip


class LazyEvents(Mapping[str, float]):
    """A motion's event times (seconds), some of them found only when first read.

    A fall's edge crossing and water contact are bisected over poses and
    forward kinematics (8 and 5 halvings), yet most fall tries are redrawn
    unseen before anything reads them: an after-entry window is placed from
    ``t_com_entry`` alone, and only the kept try's meta reads the edge
    crossing. ``known`` holds the times at hand, ``finders`` a function per
    other event (each called at most once, the result shared by every view),
    ``order`` is the iteration order of all keys. A finder draws nothing, so
    reading the times late or never leaves every sample as it was.
    :meth:`shifted` gives the same times on a clock whose zero is ``t0``
    seconds later (``float(t - t0)``). Pickled or copied, it is the plain
    dict of its times.
    """

    __slots__ = ("_times", "_finders", "_order", "_t0", "_shifted")

    def __init__(self, known: Mapping[str, float], finders: Mapping[str, Callable[[], float]],
                 order: Sequence[str]) -> None:
        self._times: dict[str, float] = dict(known)
        self._finders: dict[str, Callable[[], float]] = dict(finders)  # shared with the views
        self._order = tuple(order)
        self._t0: float | None = None
        self._shifted: dict[str, float] = {}  # a view's own times, made once: a NaN read twice is one object
        named = list(self._times) + list(self._finders)
        if sorted(named) != sorted(self._order) or len(set(self._order)) != len(self._order):
            raise ValueError(f"order {self._order} must name each event once, known ({sorted(self._times)}) "
                             f"and found ({sorted(self._finders)}) ones alike")

    def shifted(self, t0: float) -> LazyEvents:
        """The same events in seconds from ``t0`` (a view: what one finds, the other knows)."""
        if self._t0 is not None:  # (t - a) - b is not t - (a + b) in floating point: shift the motion's own
            raise ValueError("shifted: shift the motion's own events, not a view already shifted")
        view = object.__new__(LazyEvents)
        view._times, view._finders, view._order, view._t0 = self._times, self._finders, self._order, float(t0)
        view._shifted = {}
        return view

    def __getitem__(self, key: str) -> float:
        if self._t0 is not None and key in self._shifted:
            return self._shifted[key]
        if key not in self._times:
            # KeyError for a name that is no event; a finder that raises stays, to raise again
            self._times[key] = self._finders[key]()
            del self._finders[key]
        v = self._times[key]
        if self._t0 is None:
            return v
        self._shifted[key] = out = float(v - self._t0)
        return out

    def __iter__(self) -> Iterator[str]:
        return iter(self._order)

    def __len__(self) -> int:
        return len(self._order)

    def __repr__(self) -> str:
        return f"LazyEvents({dict(self)!r})"

    def __reduce__(self):
        # pickled (a meta sent from a DataLoader worker) or copied as the plain dict of its times:
        # the finders are closures over the motion
        return dict, (dict(self),)


def shift_events(events: Mapping[str, float], t0: float) -> Mapping[str, float]:
    """``events`` (seconds) counted from ``t0``: a view of a :class:`LazyEvents`, else a new dict."""
    if isinstance(events, LazyEvents):
        return events.shifted(t0)
    return {k: float(v - t0) for k, v in events.items()}


@dataclasses.dataclass(frozen=True, eq=False)
class MotionClip:
    """One sampled motion at ``T`` frames.

    ``times_s`` (T,) seconds from the first frame; ``body_to_world`` (T, 4, 4)
    float64 rigid transforms (body frame -> world, metres); ``poses`` T
    :data:`Pose` dicts (a :class:`~.pose.PoseFrames` from :func:`sample_motion`:
    the motion's array, read as dicts); ``events`` seconds on the same clock (may lie outside
    the clip): falls have ``t_onset`` (the fall starts: trip, slip, stumble,
    crouch), ``t_leave_quay`` (the feet lose the quay), ``t_cross_edge`` (the
    COM crosses X = 0), ``t_water_contact`` (the lowest keypoint reaches the
    water surface) and ``t_com_entry`` (the COM reaches it: end of the
    ballistic flight). ``phase`` is the fall phase the frames were placed in
    (None for other kinds). ``person_present`` is False for ``empty``.
    ``info`` holds the sampled scalars (speed, yaw, variant, ...). The
    motion's intended label is ``MOTION_LABELS[kind]``. ``source`` is the
    :class:`Motion` the frames were taken from (for
    :func:`~thermalsynth_torch.motion.rewindow`; not compared).
    """

    kind: str
    times_s: np.ndarray
    body_to_world: np.ndarray
    poses: Sequence[Pose]
    events: Mapping[str, float]
    body_height_m: float
    frame_interval_s: float
    drop_m: float
    wall_batter_m: float
    phase: str | None = None
    person_present: bool = True
    info: dict[str, float | str] = dataclasses.field(default_factory=dict)
    source: Motion | None = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def n_frames(self) -> int:
        return len(self.times_s)


# --------------------------------------------------------------------------- the builders' interface

State = tuple[np.ndarray, np.ndarray, np.ndarray]
"""A body at one time: rotation body -> world (3, 3), body origin in the world (3,), pose (J, 3)."""


class Motion:
    """Interface of a motion builder (a frozen dataclass per kind, as a torchvision v2
    transform splits ``_get_params`` from ``_transform``).

    ``sample(rng, params, height, span)`` (a classmethod) makes every random
    draw of one motion of a person ``height`` m tall whose frames span ``span``
    seconds; ``state(t)`` evaluates it at ``t`` seconds on the motion's own
    clock (falls: the onset is t = 0) without touching a generator, so the
    same draws give the same motion at any times. ``events`` (seconds on that
    clock) and ``info`` (the sampled scalars) go into the :class:`MotionClip`.
    """

    person_present = True

    @classmethod
    def sample(cls, rng: np.random.Generator, p: MotionParams, h: float, span: float) -> Motion:
        raise NotImplementedError

    def state(self, t: float) -> State:
        raise NotImplementedError

    @property
    def events(self) -> dict[str, float]:
        return {}

    @property
    def info(self) -> dict[str, float | str]:
        return {}

    def states(self, times: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Rigid transforms ``(T, 4, 4)`` and poses ``(T, J, 3)`` at ``times`` (seconds)."""
        mats = np.zeros((len(times), 4, 4))
        poses = []
        for i, t in enumerate(times):
            r, o, q = self.state(float(t))
            mats[i, :3, :3] = r
            mats[i, :3, 3] = o
            mats[i, 3, 3] = 1.0
            poses.append(q)
        return mats, np.stack(poses)


ArmRanges = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
"""(shoulder flexion, shoulder abduction, elbow bend) ranges of an arm, radians."""


def draw_arm(rng: np.random.Generator, side: str, ranges: ArmRanges) -> dict[str, tuple[float, float, float]]:
    """An arm of ``side`` ("l"/"r") with flexion, abduction and elbow bend drawn in that order
    from ``ranges`` (see :func:`~thermalsynth_torch.motion.pose.arm`)."""
    (f0, f1), (a0, a1), (e0, e1) = ranges
    return arm(side, uniform(rng, f0, f1), uniform(rng, a0, a1), uniform(rng, e0, e1))
