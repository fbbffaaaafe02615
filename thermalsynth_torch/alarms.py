"""From per-stack decisions to alarms: how a detector run over a video reads
to the person who watches the alarms (numpy only).

The paper scores stacks: every three-frame stack is a sample, and its
accuracy, sensitivity and specificity count stacks. A harbour watch counts
events: a fall raises an alarm or it does not, how late, and how many alarms
an hour of empty water raises. On a ``sequences`` folder (annotated fall
intervals in longer footage, :mod:`~thermalsynth_torch.realdata`) the two
differ most for the falls the stack metrics find worst: a body seconds after
entry is missed in many stacks of its interval and found in some.

Definitions (one sequence; frames ``0 .. n_frames - 1`` at ``fps``):

* Stack ``i`` holds frames ``starts[i] .. starts[i] + T - 1``; its decision
  can be made when its last frame arrives, its *decision frame*
  ``starts[i] + T - 1``. A stack is a *fall stack of an interval*
  ``[a, b]`` (inclusive, 0-based) when at least ``min_overlap`` of its frames
  lie in it (the reader's label rule).
* Alarm rule ``k`` of ``n`` (:class:`AlarmRule`): stack ``i`` *alarms* when
  at least ``k`` of the stacks ``i - n + 1 .. i`` (in the order of their
  first frames; fewer at the start of a sequence) are predicted falls. ``1``
  of ``1`` alarms on every predicted fall; ``2`` of ``3`` ignores a single
  firing stack (a glint that lasts one frame) at the price of about a stack
  of delay.
* Alarm events: alarming stacks whose decision frames lie at most
  ``gap_s * fps`` frames apart (rounded) belong to one event; a longer gap
  starts a new one. An event is *true* when one of its alarming stacks is a
  fall stack of some interval, else a *false alarm*.
* An interval is *detected* when one of its fall stacks alarms; its *delay*
  is the decision frame of the first such stack minus ``a``, in seconds (0
  or more: a fall stack has a frame in the interval, so its last frame is
  not before ``a``).
* False alarms per hour: false-alarm events over the hours of footage outside
  every interval (frames in no interval, over ``fps``); undefined (None) when
  there is no such footage.

Stacks left out (bad frames under ``skip_bad``) are simply absent: the
``k`` of ``n`` window runs over the stacks that were scored.
"""
from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence

import numpy as np

__all__ = ["AlarmRule", "SequenceDecisions", "alarming_stacks", "alarm_events", "score_alarms",
           "parse_alarm_rule"]


@dataclasses.dataclass(frozen=True)
class AlarmRule:
    """``k`` of the last ``n`` stacks predicted falls raise the alarm; alarms
    at most ``gap_s`` seconds apart are one event; the footage runs at ``fps``
    frames per second."""

    k: int = 1
    n: int = 1
    gap_s: float = 1.0
    fps: float = 25.0

    def __post_init__(self) -> None:
        if not (isinstance(self.n, int) and self.n >= 1):
            raise ValueError(f"alarm rule: n must be an integer >= 1, got {self.n!r}")
        if not (isinstance(self.k, int) and 1 <= self.k <= self.n):
            raise ValueError(f"alarm rule: k must be an integer in [1, n = {self.n}], got {self.k!r}")
        if not (math.isfinite(self.gap_s) and self.gap_s >= 0.0):
            raise ValueError(f"alarm rule: gap_s must be a finite number of seconds >= 0, got {self.gap_s!r}")
        if not (math.isfinite(self.fps) and self.fps > 0.0):
            raise ValueError(f"alarm rule: fps must be a finite frame rate > 0, got {self.fps!r}")

    @property
    def gap_frames(self) -> int:
        return int(round(self.gap_s * self.fps))

    def as_dict(self) -> dict:
        return {"k": self.k, "n": self.n, "gap_s": self.gap_s, "fps": self.fps}


def parse_alarm_rule(text: str) -> tuple[int, int]:
    """``"K/N"`` (``"2/3"``) -> ``(K, N)``; ValueError naming the text otherwise."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if not m:
        raise ValueError(f"alarm rule must be K/N (e.g. 1/1 or 2/3), got {text!r}")
    k, n = int(m.group(1)), int(m.group(2))
    if not 1 <= k <= n:
        raise ValueError(f"alarm rule K/N needs 1 <= K <= N, got {text!r}")
    return k, n


@dataclasses.dataclass(frozen=True)
class SequenceDecisions:
    """The scored stacks of one sequence: ``starts`` int (S,) first frames,
    ``fall_pred`` bool (S,) the detector's decisions, ``intervals`` the
    inclusive 0-based fall intervals, ``n_frames`` frames in the sequence,
    ``stack_frames`` frames per stack (T), ``min_overlap`` frames of a stack
    inside an interval that make it a fall stack."""

    name: str
    starts: np.ndarray
    fall_pred: np.ndarray
    intervals: Sequence[tuple[int, int]]
    n_frames: int
    stack_frames: int = 3
    min_overlap: int = 1

    def __post_init__(self) -> None:
        starts = np.asarray(self.starts, np.int64).reshape(-1)
        pred = np.asarray(self.fall_pred, bool).reshape(-1)
        if len(starts) != len(pred):
            raise ValueError(f"sequence {self.name!r}: {len(starts)} stack starts but {len(pred)} decisions")
        if len(starts) and (starts.min() < 0 or starts.max() + self.stack_frames > self.n_frames):
            raise ValueError(f"sequence {self.name!r}: a stack lies outside frames 0..{self.n_frames - 1}")
        for a, b in self.intervals:
            if not 0 <= a <= b < self.n_frames:
                raise ValueError(f"sequence {self.name!r}: interval {a}-{b} outside frames 0..{self.n_frames - 1}")
        order = np.argsort(starts, kind="stable")
        object.__setattr__(self, "starts", starts[order])
        object.__setattr__(self, "fall_pred", pred[order])

    def fall_stacks(self, interval: tuple[int, int]) -> np.ndarray:
        """bool (S,): the stacks with at least ``min_overlap`` frames in ``interval``."""
        a, b = interval
        first, last = self.starts, self.starts + self.stack_frames - 1
        overlap = np.minimum(last, b) - np.maximum(first, a) + 1
        return overlap >= self.min_overlap


def alarming_stacks(fall_pred: np.ndarray, k: int, n: int) -> np.ndarray:
    """bool (S,): stack ``i`` alarms when at least ``k`` of ``fall_pred[max(0, i - n + 1) : i + 1]`` are True."""
    p = np.asarray(fall_pred, bool).astype(np.int64)
    c = np.concatenate([[0], np.cumsum(p)])
    i = np.arange(len(p))
    return (c[i + 1] - c[np.maximum(i - n + 1, 0)]) >= k


def alarm_events(decision_frames: np.ndarray, alarming: np.ndarray, gap_frames: int) -> list[np.ndarray]:
    """Indices of the alarming stacks of each event, in order: a new event
    starts where the decision frame is more than ``gap_frames`` after the
    previous alarming stack's."""
    idx = np.flatnonzero(np.asarray(alarming, bool))
    if len(idx) == 0:
        return []
    frames = np.asarray(decision_frames, np.int64)[idx]
    cuts = np.flatnonzero(np.diff(frames) > gap_frames) + 1
    return np.split(idx, cuts)


def score_alarms(sequences: Sequence[SequenceDecisions], rule: AlarmRule) -> dict:
    """Event metrics of the module doc over every sequence: per fall
    (detected, delay), the false-alarm events, and the summary
    (``event_sensitivity`` in [0, 1] or None without falls,
    ``false_alarms_per_hour`` or None without footage outside the falls)."""
    per_fall, false_alarms = [], []
    frames_total, frames_no_fall = 0, 0
    for seq in sequences:
        t = seq.stack_frames
        decision = seq.starts + t - 1
        alarm = alarming_stacks(seq.fall_pred, rule.k, rule.n)
        any_fall = np.zeros(len(seq.starts), bool)
        in_fall = np.zeros(seq.n_frames, bool)
        for a, b in seq.intervals:
            fs = seq.fall_stacks((a, b))
            any_fall |= fs
            in_fall[a:b + 1] = True
            hit = np.flatnonzero(fs & alarm)
            per_fall.append({
                "sequence": seq.name, "start": int(a), "end": int(b), "detected": bool(len(hit)),
                "delay_s": float((decision[hit[0]] - a) / rule.fps) if len(hit) else None,
                "fall_stacks": int(fs.sum()), "alarming_stacks": int(len(hit)),
                "fired_stacks": int((fs & seq.fall_pred).sum())})
        for ev in alarm_events(decision, alarm, rule.gap_frames):
            if not any_fall[ev].any():
                false_alarms.append({"sequence": seq.name, "first_frame": int(decision[ev[0]]),
                                     "last_frame": int(decision[ev[-1]]), "alarming_stacks": int(len(ev))})
        frames_total += seq.n_frames
        frames_no_fall += int((~in_fall).sum())
    detected = [f for f in per_fall if f["detected"]]
    delays = np.array([f["delay_s"] for f in detected], np.float64)
    no_fall_h = frames_no_fall / rule.fps / 3600.0
    return {
        "rule": rule.as_dict(),
        "n_sequences": len(sequences),
        "n_falls": len(per_fall),
        "n_detected": len(detected),
        "event_sensitivity": len(detected) / len(per_fall) if per_fall else None,
        "delay_s": ({"median": float(np.median(delays)), "mean": float(delays.mean()), "max": float(delays.max())}
                    if len(delays) else None),
        "n_false_alarms": len(false_alarms),
        "footage_h": frames_total / rule.fps / 3600.0,
        "no_fall_footage_h": no_fall_h,
        "false_alarms_per_hour": len(false_alarms) / no_fall_h if frames_no_fall else None,
        "falls": per_fall,
        "false_alarm_events": false_alarms,
    }
