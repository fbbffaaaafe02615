"""The after-entry phase of falls (the body afloat) and published fall intervals read as published."""
from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
from PIL import Image

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.motion import (
    AFTER_ENTRY_S,
    BUILDERS,
    FALL_KINDS,
    FALL_PHASES,
    HARBOR_MANNEQUIN_FALL_FRAMES,
    MotionParams,
    com_world,
    has_left_quay,
    rewindow,
    sample_motion,
    with_after_entry,
)
from thermalsynth_torch.motion.skeleton import com_body
from thermalsynth_torch.realdata import DataError, FrameGeometry, SequencesFolder, published_intervals, write_labels

AFTER = MotionParams(fall_phase_weights=(0.0, 0.0, 0.0, 1.0))


def test_after_entry_is_the_last_phase_and_a_zero_weight_draws_as_before():
    assert FALL_PHASES[-1] == "after_entry" and FALL_PHASES[:3] == ("start", "mid_air", "splash")
    assert with_after_entry((0.0, 0.5, 0.3), 0.0) == (0.0, 0.5, 0.3, 0.0)
    assert with_after_entry((0.0, 0.5, 0.3), 0.25) == pytest.approx((0.0, 0.375, 0.225, 0.2))
    for kind in FALL_KINDS:
        a = sample_motion(kind, np.random.default_rng(7), MotionParams(fall_phase_weights=(0.0, 0.5, 0.3)))
        b = sample_motion(kind, np.random.default_rng(7), MotionParams(fall_phase_weights=(0.0, 0.5, 0.3, 0.0)))
        assert a.phase == b.phase and np.array_equal(a.body_to_world, b.body_to_world)
        assert "after_entry_variant" not in a.info  # no afloat draws without the phase


def test_from_config_adds_the_after_entry_weight():
    cfg = load_config(None, ["motion.after_entry_weight=0.5", "motion.after_entry_s=[2.0,3.0]"])
    p = MotionParams.from_config(cfg.motion, cfg.scene, fall_phase_weights=(0.0, 0.5, 0.3))
    assert p.phase_weights == pytest.approx((0.0, 0.25, 0.15, 0.4)) and p.after_entry_s == (2.0, 3.0)
    assert p.after_entry_active
    base = MotionParams.from_config(load_config(None).motion, fall_phase_weights=(0.0, 0.5, 0.3))
    assert base.fall_phase_weights == (0.0, 0.5, 0.3) and not base.after_entry_active


def test_default_duration_is_the_intervals_minus_the_flight():
    frames = np.array(HARBOR_MANNEQUIN_FALL_FRAMES)
    assert len(frames) == 22 and frames.min() == 57 and frames.max() == 156
    # 57 / 25 - 0.9 = 1.38 s and 156 / 25 - 0.5 = 5.74 s
    assert AFTER_ENTRY_S == (round(57 / 25 - 0.9, 1), round(156 / 25 - 0.5, 1)) == (1.4, 5.7)
    data = published_intervals("harbor_mannequin")
    assert [b - a + 1 for _, a, b in data["intervals"]] == list(frames)
    assert data["fps"] == 25 and data["offset"] == 1


@pytest.mark.parametrize("kind", FALL_KINDS)
def test_after_entry_frames_lie_after_the_entry_within_the_duration(kind):
    rng = np.random.default_rng(3)
    p = dataclasses.replace(AFTER, after_entry_s=(1.0, 2.5))
    for _ in range(6):
        m = sample_motion(kind, rng, p, 3)
        assert m.phase == "after_entry"
        since = m.times_s - m.events["t_com_entry"]
        assert since.min() >= p.AFTER_ENTRY_MIN_S - 1e-9 and since.max() <= 2.5 + 1e-9
        assert has_left_quay(m)
        # the COM is beyond the wall's foot, in the water
        com = com_world(m)
        assert np.all(com[:, 0] < -m.wall_batter_m) and np.all(com[:, 2] < -m.drop_m + 0.2)


def test_drift_bob_and_depth_within_their_ranges():
    """Long after the stop (exp(-t / tau) ~ 0) the COM moves at the drift velocity and bobs
    about the floating depth: checked on the state itself, against the drawn values."""
    p = AFTER
    h = 1.75
    seen = set()
    for seed in range(24):
        fall = BUILDERS[FALL_KINDS[seed % 5]](np.random.default_rng(seed), p, h, 0.08)
        info = fall.info
        seen.add(info["after_entry_variant"])
        assert p.after_entry_drift_m_s[0] <= info["drift_m_s"] <= p.after_entry_drift_m_s[1]
        assert info["drift_x_m_s"] <= 0.0  # away from or along the wall
        assert p.after_entry_bob_m[0] <= info["bob_m"] <= p.after_entry_bob_m[1]
        assert p.after_entry_bob_hz[0] <= info["bob_hz"] <= p.after_entry_bob_hz[1]
        depth_range = p.after_entry_limp_depth_range if info["after_entry_variant"] == "limp" \
            else p.float_depth_range
        assert depth_range[0] * h <= info["float_depth_m"] <= depth_range[1] * h
        t0 = fall.events["t_com_entry"] + 8.0

        def com(t, fall=fall):
            r, o, _ = fall.state(t)
            return r @ com_body(h) + o

        c0, c1 = com(t0), com(t0 + 1.0)
        assert c1[:2] - c0[:2] == pytest.approx([info["drift_x_m_s"], info["drift_y_m_s"]], abs=1e-3)
        zs = np.array([com(t0 + k * 0.01)[2] for k in range(int(200 / info["bob_hz"]) + 1)])
        mid = -p.drop_m - info["float_depth_m"]
        assert (zs.max() - mid) == pytest.approx(info["bob_m"], abs=2e-3)
        assert (mid - zs.min()) == pytest.approx(info["bob_m"], abs=2e-3)
    assert seen == {"tread", "still", "limp"}


def test_dataset_after_entry_clips_are_visible_falls():
    cfg = load_config(None, ["motion.after_entry_weight=1.0", "motion.fall_ratio=1.0", "background.n_clips=2"])
    ds = ThermalSynthDataset(cfg, split="train", return_meta=True)
    lo, hi = cfg.motion.after_entry_s
    dt = cfg.motion.frame_interval_s
    for i in range(3):
        _clip, label, meta = ds.sample(i)
        assert int(label) == 1 and meta["kind"] in FALL_KINDS
        assert meta["visible_px"] >= cfg.dataset.min_visible_px
        first = -meta["events"]["t_com_entry"]  # seconds from the entry to the first frame
        assert first >= MotionParams.AFTER_ENTRY_MIN_S - 1e-9
        assert first + (cfg.clip.n_frames - 1) * dt <= hi + 1e-9


def test_full_fall_window_shows_the_whole_fall_in_a_long_clip():
    # motion.fall_window: full (footage for benchmarks/fall_alarms.py): the clip starts 0-0.5 s before the
    # onset and runs on through the flight and the entry to the body afloat, whatever phase weights say.
    n = 60
    cfg = load_config(None, [f"clip.n_frames={n}", "motion.fall_window=full", "motion.after_entry_weight=0.4",
                             "motion.fall_ratio=1.0", "background.n_clips=2"])
    ds = ThermalSynthDataset(cfg, split="test", return_meta=True)
    dt = cfg.motion.frame_interval_s
    for i in range(2):
        clip, label, meta = ds.sample(i)
        ev = meta["events"]
        assert clip.shape[0] == n and int(label) == 1 and meta["phase"] == "full"
        assert 0.0 <= ev["t_onset"] <= 0.5 + 1e-9
        assert ev["t_onset"] < ev["t_leave_quay"] <= ev["t_com_entry"] < (n - 1) * dt
        # the person is in view, on the quay, in the first frame
        px = meta["mask"].reshape(n, -1).sum(axis=1)
        assert px[0] > 0
    # the default window is the phase one: three frames around one moment
    assert load_config(None).motion.fall_window == "phase"


def test_rewindow_keeps_the_fall_and_moves_the_frames_within_the_after_entry_window():
    p = dataclasses.replace(AFTER, after_entry_s=(1.0, 4.0))
    rng = np.random.default_rng(11)
    for kind in FALL_KINDS:
        m = sample_motion(kind, rng, p, 3)
        entry = m.times_s[0] - m.events["t_com_entry"]  # motion time of the first frame, from the entry
        starts = set()
        for _ in range(4):
            w = rewindow(m, rng, p)
            assert w.source is m.source and w.kind == m.kind and w.info == m.info and w.phase == "after_entry"
            since = w.times_s - w.events["t_com_entry"]
            assert since.min() >= p.AFTER_ENTRY_MIN_S - 1e-9 and since.max() <= 4.0 + 1e-9
            assert np.allclose(np.diff(w.times_s), m.frame_interval_s)
            # the same fall: the state at a frame's motion time is the source's state there
            t_abs = w.source.events["t_com_entry"] + since[1]
            r, o, _ = w.source.state(float(t_abs))
            assert np.allclose(w.body_to_world[1][:3, :3], r) and np.allclose(w.body_to_world[1][:3, 3], o)
            starts.add(round(float(since[0]), 6))
        assert len(starts | {round(float(entry), 6)}) > 1  # the frames moved
    with pytest.raises(ValueError, match="rewindow"):
        rewindow(sample_motion("walk", rng, p, 3), rng, p)


def test_after_entry_windows_keep_clips_visible_falls_and_reproducible():
    over = ["motion.after_entry_weight=1.0", "motion.fall_ratio=1.0", "background.n_clips=2",
            "dataset.after_entry_windows=4"]
    cfg = load_config(None, over)
    a = ThermalSynthDataset(cfg, split="train", return_meta=True)
    b = ThermalSynthDataset(cfg, split="train", return_meta=True)
    for i in (0, 1, 2):
        clip, label, meta = a.sample(i)
        again, _, meta_b = b.sample(i)
        assert int(label) == 1 and meta["visible_px"] >= cfg.dataset.min_visible_px
        assert np.array_equal(clip.numpy(), again.numpy()) and meta["tries"] == meta_b["tries"]
        first = -meta["events"]["t_com_entry"]
        assert MotionParams.AFTER_ENTRY_MIN_S - 1e-9 <= first <= cfg.motion.after_entry_s[1]


def test_keep_fall_phase_redraws_a_fall_in_the_phase_of_its_first_draw(monkeypatch):
    import thermalsynth_torch.sample as sample_module

    drawn: list[list[str]] = []
    forced: list[list[str | None]] = []  # the phase each fall draw was asked for
    real = sample_module.sample_motion

    def spy(kind, rng, params=None, n_frames=3, body_height_m=1.75, *, phase=None):
        clip = real(kind, rng, params, n_frames, body_height_m, phase=phase)
        if clip.phase is not None:  # a fall's draw (bystanders have none)
            drawn[-1].append(clip.phase)
            forced[-1].append(phase)
        return clip

    monkeypatch.setattr(sample_module, "sample_motion", spy)
    phases = {}
    for keep in (False, True):
        cfg = load_config(None, ["motion.after_entry_weight=0.5", "motion.fall_ratio=1.0", "background.n_clips=2",
                                 "dataset.max_resample=100", f"dataset.keep_fall_phase={str(keep).lower()}"])
        ds = ThermalSynthDataset(cfg, split="train", return_meta=True)
        phases[keep] = []
        for i in range(6):
            drawn.append([])
            forced.append([])
            _, label, meta = ds.sample(i)
            assert int(label) == 1 and meta["phase"] == drawn[-1][-1]
            phases[keep].append(drawn[-1])
            if keep:  # kept up to half of max_resample (100) tries, none of these samples needs more
                assert len(forced[-1]) <= 50 and forced[-1][1:] == [drawn[-1][0]] * (len(forced[-1]) - 1)
            else:
                assert set(forced[-1]) == {None}
    # Without it an invisible after-entry fall is redrawn as any phase: some sample switches phase
    # (the after-entry draws of these seeds are mostly not visible).
    assert any(len(set(p)) > 1 for p in phases[False])
    # With it every redraw keeps the first draw's phase, and the first draws are those drawn without it.
    assert all(len(set(p)) == 1 for p in phases[True])
    assert [p[0] for p in phases[True]] == [p[0] for p in phases[False]]
    assert any(p[0] == "after_entry" and len(p) > 1 for p in phases[True])


def test_keep_fall_phase_draws_the_phase_anew_after_half_the_tries(monkeypatch):
    """A phase that cannot show (here: after entry, whose 12 px are rare) stops being kept after
    max_resample // 2 tries, frame windows counted, so the sample ends in another phase instead of
    giving up."""
    import thermalsynth_torch.sample as sample_module

    tries: list[str | None] = []  # per try: the phase a fall draw asked for, or "window" for another window
    real_motion, real_window = sample_module.sample_motion, sample_module.rewindow

    def spy_motion(kind, rng, params=None, n_frames=3, body_height_m=1.75, *, phase=None):
        tries.append(phase)
        return real_motion(kind, rng, params, n_frames, body_height_m, phase=phase)

    def spy_window(clip, rng, params):
        tries.append("window")
        return real_window(clip, rng, params)

    monkeypatch.setattr(sample_module, "sample_motion", spy_motion)
    monkeypatch.setattr(sample_module, "rewindow", spy_window)
    MAX = 16
    for windows in (1, 4):
        cfg = load_config(None, ["motion.after_entry_weight=0.5", "motion.fall_ratio=1.0", "background.n_clips=2",
                                 f"dataset.max_resample={MAX}", "dataset.keep_fall_phase=true",
                                 "people.bystander_ratio=0", f"dataset.after_entry_windows={windows}"])
        ds = ThermalSynthDataset(cfg, split="train", return_meta=True)
        released = 0
        for i in range(12):
            tries.clear()
            _, label, meta = ds.sample(i)
            assert int(label) == 1 and meta["tries"] == len(tries)
            draws = [(k + 1, p) for k, p in enumerate(tries) if p != "window"]
            # draws at tries 2 .. max_resample // 2 ask for the first draw's phase, later ones for none
            assert all(p is not None for k, p in draws[1:] if k <= MAX // 2), (windows, tries)
            assert all(p is None for k, p in draws if k > MAX // 2), (windows, tries)
            released += any(k > MAX // 2 for k, _ in draws)
        assert released, f"no sample of these seeds drew a fall after half the tries ({windows} windows)"


# --------------------------------------------------------------------------- published intervals


def _frames(folder, n):
    folder.mkdir(parents=True)
    for i in range(n):
        Image.fromarray(np.full((8, 6), i % 256, np.uint8)).save(folder / f"{i:05d}.png")


GEOM = FrameGeometry((288, 384), (8, 6), np.eye(3))


def test_offset_column_maps_published_numbers_to_indices(tmp_path):
    _frames(tmp_path / "s", 6)
    with open(tmp_path / "labels.csv", "w", newline="") as fh:
        csv.writer(fh).writerows([["sequence", "start", "end", "offset"], ["s", 1, 2, 1]])
    got = {s.ident: s.label for s in SequencesFolder(tmp_path, GEOM, 3, stride=1, min_overlap=2)}
    # index = number + 1: frames 2-3 are the fall
    assert got == {"s:0-2": 0, "s:1-3": 1, "s:2-4": 1, "s:3-5": 0}
    with open(tmp_path / "labels.csv", "w", newline="") as fh:
        csv.writer(fh).writerows([["sequence", "start", "end", "offset"], ["s", 0, 1, -1]])
    with pytest.raises(DataError, match="offset -1 starts before frame 0"):
        SequencesFolder(tmp_path, GEOM, 3)
    with open(tmp_path / "labels.csv", "w", newline="") as fh:
        csv.writer(fh).writerows([["sequence", "start", "end", "offset"], ["s", 0, 1, "x"]])
    with pytest.raises(DataError, match="offset must be an integer"):
        SequencesFolder(tmp_path, GEOM, 3)


def test_shipped_intervals_round_trip_through_the_sequences_reader(tmp_path):
    # fall_10 is [0, 149] as published: frames 1-150 of the copy with offset 1
    _frames(tmp_path / "fall_10", 153)
    path = write_labels(tmp_path)
    rows = list(csv.reader(open(path)))
    assert rows == [["sequence", "start", "end", "offset"], ["fall_10", "0", "149", "1"]]
    seq = SequencesFolder(tmp_path, GEOM, 3, stride=1, min_overlap=3)
    got = {s.ident: s.label for s in seq}
    want = np.zeros(153, bool)
    want[1:151] = True
    assert got == {f"fall_10:{i}-{i + 2}": int(want[i:i + 3].all()) for i in range(151)}
    assert got["fall_10:0-2"] == 0 and got["fall_10:1-3"] == 1 and got["fall_10:148-150"] == 1
    assert got["fall_10:149-151"] == 0
    write_labels(tmp_path, offset=0)  # the same intervals read 0-based: one frame earlier
    got0 = {s.ident: s.label for s in SequencesFolder(tmp_path, GEOM, 3, stride=1, min_overlap=3)}
    assert got0["fall_10:0-2"] == 1 and got0["fall_10:148-150"] == 0
    with pytest.raises(DataError, match="none of the sequences"):
        write_labels(tmp_path / "fall_10")
