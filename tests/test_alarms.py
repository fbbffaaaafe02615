"""Alarm events from stack decisions (thermalsynth_torch.alarms), against
hand-worked timelines."""
import numpy as np
import pytest

from thermalsynth_torch.alarms import (
    AlarmRule,
    SequenceDecisions,
    alarm_events,
    alarming_stacks,
    parse_alarm_rule,
    score_alarms,
)


def _seq(fired, intervals, n_frames=None, name="s", t=3, min_overlap=1, starts=None):
    fired = np.array(fired, bool)
    starts = np.arange(len(fired)) if starts is None else np.asarray(starts)
    n = int(starts.max()) + t if n_frames is None else n_frames
    return SequenceDecisions(name, starts, fired, intervals, n, t, min_overlap)


def test_k_of_n_window():
    p = [1, 0, 1, 1, 0, 0, 1, 0, 0, 0]
    assert alarming_stacks(p, 1, 1).tolist() == [bool(v) for v in p]
    # stack i alarms when >= 2 of stacks i-2..i fired (fewer at the start)
    assert alarming_stacks(p, 2, 3).astype(int).tolist() == [0, 0, 1, 1, 1, 0, 0, 0, 0, 0]
    assert alarming_stacks(p, 3, 3).astype(int).tolist() == [0] * 10
    assert alarming_stacks(p, 1, 4).astype(int).tolist() == [1] * 10  # stack 9's window 6-9 holds stack 6


def test_events_split_at_gaps():
    frames = np.array([2, 3, 4, 10, 11, 40])
    ev = alarm_events(frames, np.ones(6, bool), gap_frames=5)
    assert [e.tolist() for e in ev] == [[0, 1, 2], [3, 4], [5]]
    assert [e.tolist() for e in alarm_events(frames, np.ones(6, bool), gap_frames=6)] == [[0, 1, 2, 3, 4], [5]]
    assert alarm_events(frames, np.zeros(6, bool), 5) == []


def test_detection_delay_and_false_alarms_by_hand():
    # 100 stacks of 3 frames (frames 0-101) at 25 FPS; a fall in frames 40-59.
    fired = np.zeros(100, bool)
    fired[[10, 11]] = True   # a glint: one false alarm (frames 12-13)
    fired[[50, 52, 53]] = True  # the fall: first firing stack 50, decision frame 52
    fired[[80]] = True       # another lone false alarm
    seq = _seq(fired, [(40, 59)])
    r = score_alarms([seq], AlarmRule(1, 1, gap_s=0.2, fps=25.0))
    assert r["n_falls"] == 1 and r["n_detected"] == 1 and r["event_sensitivity"] == 1.0
    f = r["falls"][0]
    assert f["delay_s"] == pytest.approx((52 - 40) / 25.0)
    assert f["fall_stacks"] == 22  # starts 38..59 have a frame in 40-59
    assert f["fired_stacks"] == 3 and f["alarming_stacks"] == 3
    assert [(e["first_frame"], e["last_frame"]) for e in r["false_alarm_events"]] == [(12, 13), (82, 82)]
    no_fall_frames = 102 - 20
    assert r["no_fall_footage_h"] == pytest.approx(no_fall_frames / 25.0 / 3600.0)
    assert r["false_alarms_per_hour"] == pytest.approx(2 / (no_fall_frames / 25.0 / 3600.0))
    # 2 of 3: the lone stacks no longer alarm, the fall does, two stacks later
    r2 = score_alarms([seq], AlarmRule(2, 3, gap_s=0.2, fps=25.0))
    assert r2["n_detected"] == 1 and r2["falls"][0]["delay_s"] == pytest.approx((52 + 2 - 40) / 25.0)
    # the glint pair (10, 11) makes stacks 11 and 12 alarm: one event
    assert [(e["first_frame"], e["last_frame"]) for e in r2["false_alarm_events"]] == [(13, 14)]
    # 3 of 3: nothing fires three times in a row -> the fall is missed, no false alarm
    r3 = score_alarms([seq], AlarmRule(3, 3, gap_s=0.2, fps=25.0))
    assert r3["n_detected"] == 0 and r3["falls"][0]["delay_s"] is None and r3["delay_s"] is None
    assert r3["n_false_alarms"] == 0 and r3["false_alarms_per_hour"] == 0.0


def test_an_alarm_running_on_past_the_fall_is_not_a_false_alarm():
    fired = np.zeros(60, bool)
    fired[18:30] = True  # from inside the fall (frames 10-20) to well after it
    r = score_alarms([_seq(fired, [(10, 20)])], AlarmRule(1, 1, 1.0, 25.0))
    assert r["n_detected"] == 1 and r["n_false_alarms"] == 0
    # a firing 16 frames after that event, beyond a 0.2 s (5-frame) gap, is its own (false) event
    fired[45] = True
    r = score_alarms([_seq(fired, [(10, 20)])], AlarmRule(1, 1, 0.2, 25.0))
    assert r["n_false_alarms"] == 1 and r["false_alarm_events"][0]["first_frame"] == 47
    # with no gap at all every stack after the fall's last one (starts 21-29) is an event of its own
    r = score_alarms([_seq(fired, [(10, 20)])], AlarmRule(1, 1, 0.0, 25.0))
    assert r["n_detected"] == 1 and r["n_false_alarms"] == 9 + 1


def test_min_overlap_and_stride():
    # stride 3: stacks at 0, 3, 6, ...; interval 7-8 touches stack 6 (frames 6-8) by 2 frames, stack 3 not at all
    starts = np.arange(0, 30, 3)
    fired = np.zeros(len(starts), bool)
    fired[2] = True
    seq = _seq(fired, [(7, 8)], starts=starts)
    assert score_alarms([seq], AlarmRule())["n_detected"] == 1
    seq3 = _seq(fired, [(7, 8)], starts=starts, min_overlap=3)
    r = score_alarms([seq3], AlarmRule())
    assert r["falls"][0]["fall_stacks"] == 0 and r["n_detected"] == 0 and r["n_false_alarms"] == 1


def test_several_sequences_and_no_footage_outside_falls():
    a = _seq([0, 1, 0], [(0, 4)])          # the whole sequence is the fall
    b = _seq([0, 0, 0, 0], [(1, 2), (4, 5)])  # two falls, both missed
    r = score_alarms([a, b], AlarmRule(1, 1, 1.0, 30.0))
    assert r["n_falls"] == 3 and r["n_detected"] == 1 and r["event_sensitivity"] == pytest.approx(1 / 3)
    assert r["falls"][0]["delay_s"] == pytest.approx((1 + 2 - 0) / 30.0)
    assert r["no_fall_footage_h"] == pytest.approx(2 / 30.0 / 3600.0)  # frames 0 and 3 of b
    only_fall = score_alarms([a], AlarmRule())
    assert only_fall["false_alarms_per_hour"] is None and only_fall["no_fall_footage_h"] == 0.0
    assert score_alarms([], AlarmRule())["event_sensitivity"] is None


@pytest.mark.parametrize("kw, match", [
    ({"k": 0}, "k must be"), ({"k": 3, "n": 2}, "k must be"), ({"n": 0}, "n must be"),
    ({"gap_s": -1.0}, "gap_s"), ({"gap_s": float("nan")}, "gap_s"), ({"fps": 0.0}, "fps"),
    ({"fps": float("inf")}, "fps"),
])
def test_bad_rules(kw, match):
    with pytest.raises(ValueError, match=match):
        AlarmRule(**kw)


def test_parse_rule_and_bad_sequences():
    assert parse_alarm_rule("2/3") == (2, 3) and parse_alarm_rule(" 1 / 1 ") == (1, 1)
    for bad in ("2", "3/2", "0/1", "a/b", "1/1/1"):
        with pytest.raises(ValueError, match="K/N"):
            parse_alarm_rule(bad)
    with pytest.raises(ValueError, match="outside frames"):
        _seq([1, 0], [(0, 9)], n_frames=4)
    with pytest.raises(ValueError, match="stack lies outside"):
        _seq([1, 0], [], n_frames=3)
    with pytest.raises(ValueError, match="2 stack starts but 3 decisions"):
        SequenceDecisions("s", np.array([0, 1]), np.array([1, 0, 1], bool), [], 10)
