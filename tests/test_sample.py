"""The sample pipeline (sample.py): the label rule, the pre-checks that skip work, the metadata, the timings."""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # before anything imports OpenGL

import math

import numpy as np
import pytest
import torch

from thermalsynth_torch import load_config
from thermalsynth_torch.dataset import ThermalSynthDataset
from thermalsynth_torch.motion import FALL_KINDS, MotionParams, has_left_quay, sample_motion
from thermalsynth_torch.people import PHENOTYPE_FIELDS, sample_phenotype
from thermalsynth_torch.sample import (
    FALL_EVENTS,
    TIMED_STAGES,
    SampleMeta,
    may_show_in_crop,
    motion_params,
    person_geometry,
    person_layers,
    pose_person,
    render_sample,
    stick_figure_submerged,
    water_mask,
)
from thermalsynth_torch.warp import water_warp_opencv


@pytest.fixture(scope="module")
def worker():
    cfg = load_config(None, ["background.n_clips=4"])
    return cfg, ThermalSynthDataset(cfg, num_samples=4)._worker()


def render(cfg, st, seed: int):
    return render_sample(cfg, st, np.random.default_rng([11, seed]), seed=seed)


def test_labels_follow_geometry_and_no_nan():
    cfg = load_config(None, ["background.n_clips=8"])
    d = ThermalSynthDataset(cfg, num_samples=60, return_meta=True)
    n_fall = 0
    for i in range(60):
        x, y, meta = d.sample(i)
        assert torch.isfinite(x).all()
        geom = meta["person_geometry"]
        if int(y) == 1:
            n_fall += 1
            com = geom["com_world"]
            assert ((com[:, 0] < 0) & (com[:, 2] < 0)).any()  # beyond the edge and below the quay, in one frame
            # visible pixels, counted again from the full-frame mask through the polygon warp
            warped = water_warp_opencv(meta["mask"], cfg.warp.polygon, cfg.warp.height, cfg.warp.width)
            assert (warped > 0.5).sum(axis=(1, 2)).max() == meta["visible_px"] >= cfg.dataset.min_visible_px
        elif meta["kind"] in cfg.motion.no_fall_kinds:
            # no-fall bodies never go below quay level (legs of sit_edge hang over the wall, above the water)
            assert geom["min_z"] > -cfg.scene.drop_m
            if meta["kind"] != "sit_edge":
                assert geom["min_z"] >= -0.05
        else:
            assert meta["kind"] == "empty" and not meta["mask"].any()
    assert 15 <= n_fall <= 45  # balanced classes by default


def fall_motions(cfg, n: int, seed: int):
    """``n`` (phenotype, fall motion) pairs over every kind and phase."""
    rng = np.random.default_rng(seed)
    params = MotionParams(frame_interval_s=cfg.motion.frame_interval_s, drop_m=cfg.scene.drop_m,
                          wall_batter_m=cfg.scene.wall_batter_m, quay_y_range=tuple(cfg.scene.quay_y_range))
    for i in range(n):
        phen = sample_phenotype(rng)
        yield phen, sample_motion(FALL_KINDS[i % len(FALL_KINDS)], rng, params, cfg.clip.n_frames, phen.height_m)


def test_geometry_left_quay_is_the_motions_rule_in_one_frame(worker):
    # One rule for the pre-filter and the label: the centre of mass 0.55 H up
    # the body axis (not the mesh vertex mean, which the level of detail and
    # the vertex density move), beyond the edge and below the quay in one frame.
    cfg, st = worker
    left = 0
    for phen, motion in fall_motions(cfg, 40, seed=3):
        geom = person_geometry(pose_person(cfg, st, motion.kind, phen, motion))
        h, m = motion.body_height_m, motion.body_to_world
        com = np.array([f[:3, :3] @ [0.0, 0.0, 0.55 * h] + f[:3, 3] for f in m])
        assert np.allclose(geom.com_world, com)
        assert geom.left_quay == bool(((com[:, 0] < 0) & (com[:, 2] < 0)).any()) == has_left_quay(motion)
        left += geom.left_quay
    assert 5 <= left <= 35  # both outcomes occur over the fall phases


def test_stick_figure_submerged_only_when_the_rendered_body_is_hidden(worker):
    # The pre-check that skips rendering must never skip a body the renderer would show.
    cfg, st = worker
    rng = np.random.default_rng(5)
    params = MotionParams(wall_batter_m=cfg.scene.wall_batter_m, fall_phase_weights=(0.0, 0.0, 1.0),
                          splash_window_s=2.0)
    skipped = 0
    for i in range(40):
        phen = sample_phenotype(rng)
        motion = sample_motion(("jump_feet_first", "dive_head_first", "trip_topple")[i % 3], rng, params, 3,
                               phen.height_m)
        if not stick_figure_submerged(motion, cfg.scene.drop_m):
            continue
        skipped += 1
        person = pose_person(cfg, st, motion.kind, phen, motion)
        layers = person_layers(cfg, st, person, st.scene.occlusion_mask, np.random.default_rng(i))
        assert layers is None or layers.mask.sum() == 0, (i, motion.kind)
    assert skipped >= 5  # the window reaches 2 s into the water: many clips are under


def test_a_fall_try_skipped_unrendered_shows_no_pixel_and_keeps_the_draws(worker):
    # may_show_in_crop decides without rendering that a fall try shows nothing; it must never
    # say so of a body the renderer shows in the warped sample, with or without extra occluders
    # (a real background's own mask), and the skipped try must draw what a rendered one draws.
    cfg = load_config(None, ["background.n_clips=4", "motion.after_entry_weight=0.5"])
    _, st = worker
    params = motion_params(cfg)
    occluders = st.scene.occlusion_mask.copy()
    occluders[:, ::3] = True  # every third column hidden: parts of the crop are shut
    rng = np.random.default_rng(8)
    said_no = shown = 0
    for i in range(48):
        phen = sample_phenotype(rng)
        motion = sample_motion(FALL_KINDS[i % len(FALL_KINDS)], rng, params, 3, phen.height_m,
                               phase=("after_entry", "after_entry", "splash")[i % 3])
        if stick_figure_submerged(motion, cfg.scene.drop_m):
            continue
        person = pose_person(cfg, st, motion.kind, phen, motion)
        for occlusion in (st.scene.occlusion_mask, occluders):
            drawn, skipped = np.random.default_rng(i), np.random.default_rng(i)
            layers = person_layers(cfg, st, person, occlusion, drawn)
            may = may_show_in_crop(cfg, st, person, occlusion)
            visible = layers is not None and water_mask(layers, st, cfg).any()
            assert may or not visible, (i, motion.kind, motion.phase)
            shown += visible
            said_no += not may
            quick = person_layers(cfg, st, person, occlusion, skipped, skip_unseen=True)
            assert (quick is None) == (layers is None or not may)
            assert drawn.bit_generator.state == skipped.bit_generator.state  # the clothing draw is made either way
    assert said_no >= 8 and shown >= 8  # both answers occur


def test_fall_events_are_the_fall_motions_events(worker):
    cfg, _ = worker
    for _, motion in fall_motions(cfg, len(FALL_KINDS), seed=1):
        assert tuple(motion.events) == FALL_EVENTS


def test_meta_of_an_empty_clip_and_its_collatable_dict(worker):
    cfg, st = worker
    empty = load_config(None, ["background.n_clips=4", "motion.fall_ratio=0", "motion.empty_ratio=1"])
    clip, label, meta = render(empty, st, 0)
    assert isinstance(meta, SampleMeta) and label == meta.label == 0 and meta.kind == "empty"
    assert meta.box is None and meta.body is None and meta.person_geometry is None and meta.events == {}
    assert not meta.mask.any() and meta.tries == 1 and meta.visible_px == 0
    # skipped stages cost nothing; the ones that ran took some time
    assert [s for s in TIMED_STAGES if meta.timings_ms[s] == 0.0] == ["motion_and_body", "render", "shade",
                                                                       "postprocess"]
    d = meta.as_dict()
    assert d["box"].dtype == np.int64 and list(d["box"]) == [-1, -1, -1, -1]
    assert d["lod"] == "" and d["index"] == -1 and list(d["seed"]) == [-1, -1, -1]
    assert set(d["body"]) == set(PHENOTYPE_FIELDS) | {"height_m"} and all(math.isnan(v) for v in d["body"].values())
    assert set(d["events"]) == set(FALL_EVENTS) and all(math.isnan(v) for v in d["events"].values())
    g = d["person_geometry"]
    assert g["com_world"].shape == (3, 3) and np.isnan(g["com_world"]).all() and math.isnan(g["min_z"])
    assert g["left_quay"] is False and set(d["timings_ms"]) == set(TIMED_STAGES)


def test_meta_of_a_fall(worker):
    cfg, st = worker
    falls = load_config(None, ["background.n_clips=4", "motion.fall_ratio=1"])
    for seed in range(3):
        clip, label, meta = render(falls, st, seed)
        assert label == meta.label == 1 and meta.kind in FALL_KINDS and meta.tries >= 1
        ys, xs = np.nonzero(meta.mask.any(axis=0))
        assert meta.box == (ys.min(), ys.max() + 1, xs.min(), xs.max() + 1)
        d = meta.as_dict()
        assert list(d["box"]) == list(meta.box) and d["lod"] == meta.lod != ""
        assert d["body"]["height_m"] == meta.body.height_m and 0.5 < meta.body.height_m < 2.3
        assert [d["events"][k] for k in FALL_EVENTS] == [meta.events[k] for k in FALL_EVENTS]
        assert np.array_equal(d["person_geometry"]["com_world"], meta.person_geometry.com_world)
        assert all(meta.timings_ms[s] > 0 for s in TIMED_STAGES)
        # the same generator state gives the same sample
        again = render(falls, st, seed)
        assert np.array_equal(again[0], clip) and again[2].tries == meta.tries
