"""One sample, end to end: motion -> bodies -> render -> shade -> post-process -> warp.

:func:`render_sample` is what a dataset worker runs per sample. It takes the
worker's :class:`~thermalsynth_torch.worker.WorkerState` (scene, background
source, body model, shader, pipeline) and the sample's own generator, so that
a sample is a pure function of its seed; it returns the clip, the label and a
:class:`SampleMeta`.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np
import torch

from .backgrounds.base import BackgroundClip
from .blocks import SkinRequest, Steps, run_now
from .body_pool import draw_slot
from .camera import PinholeCamera, above_surface_box, projected_box
from .config import Config
from .contrast import visible_contrast
from .crowd import (
    mirror_on_water,
    people_box,
    person_index,
    person_meshes,
    reflection_occluders,
    render_people,
    wave_smear,
)
from .display import Appearance, ThermalConditions, agc_gain_factor, scene_relative_levels
from .distractors import KINDS as DISTRACTOR_KINDS
from .distractors import AmbientDisplay, DistractorParams, draw_distractors
from .fall_map import MAP_CLASSES, fall_map
from .fall_map import scene_map as scene_map_of
from .motion import (
    FALL_KINDS,
    MotionClip,
    MotionParams,
    com_world,
    draw_kind,
    has_left_quay,
    keypoints_world,
    pose_to_array,
    rest_pose,
    rewindow,
    sample_motion,
)
from .motion.pose import PoseFrames, blend, pose_arrays
from .people import PARTS, Phenotype, choose_lod, sample_phenotype
from .render import RenderMesh, get_worker_renderer
from .ripples import RippleParams, add_ripples, ripple_patch
from .roi import JPEG_ALIGN, Box, align_box, polygon_box, union_of
from .scene import HarbourScene
from .sensor import SensorParams, apply_sensor, log_uniform, shaken_homographies
from .shader import MATERIAL_EMISSIVITY, PAPER_BODY_TEMPERATURE_K, blend_emissivity, color_emissivity, luminance
from .warp import water_warp, water_warp_opencv
from .weather import WeatherParams, apply_weather
from .worker import WorkerState, occluder_meshes  # noqa: F401  (occluder_meshes: re-exported, it lived here)

PAPER_EMISSIVITY = MATERIAL_EMISSIVITY["paper_uniform"]
PAPER_TEMPERATURE_K = PAPER_BODY_TEMPERATURE_K
ROI_MARGIN_PX = 4


class FallNotVisibleError(RuntimeError):
    """A fall sample that stayed invisible in the water region after every retry."""


@dataclasses.dataclass
class Person:
    """What one person contributes to a clip."""

    kind: str
    phenotype: Phenotype
    motion: MotionClip | None  # None for a hand-placed body (tests)
    lod: str
    vertices_world: list[np.ndarray]  # T x (V, 3), metres
    faces: np.ndarray
    face_part: np.ndarray


# ------------------------------------------------------------------ appearance


def sample_clothing(rng: np.random.Generator, n_parts: int, parts: tuple[str, ...]) -> np.ndarray:
    """Albedo RGB in [0, 1] per body part: skin tones on head and hands,
    one colour for the top (torso and arms), one for the trousers, dark shoes."""
    skin = np.array([0.87, 0.68, 0.56]) * rng.uniform(0.35, 1.0) + rng.uniform(-0.03, 0.03, 3)
    top = rng.uniform(0.0, 1.0, 3) ** rng.uniform(0.7, 2.0)
    bottom = rng.uniform(0.0, 0.7, 3) ** rng.uniform(0.7, 2.0)
    shoes = np.full(3, rng.uniform(0.02, 0.4))
    by_name = {"head": skin, "hand": skin, "torso": top, "upper_arm": top,
               "lower_arm": top if rng.uniform() < 0.7 else skin,  # long or short sleeves
               "upper_leg": bottom, "lower_leg": bottom if rng.uniform() < 0.85 else skin, "foot": shoes}
    out = np.zeros((n_parts, 3), np.float32)
    for i, name in enumerate(parts):
        out[i] = np.clip(by_name.get(name, top), 0.0, 1.0)
    return out


def thermal_maps(cfg: Config, rng: np.random.Generator, part: np.ndarray, parts: tuple[str, ...]):
    """Per-pixel emissivity and temperature (kelvin) from the rendered part ids.

    ``paper`` preset: the uniform 0.972 / 300.5 K of the paper. ``part_based``:
    bare skin at ``people.skin_temperature_k`` with the Table 1 skin emissivity,
    clothing cooler, with a sampled textile emissivity.
    """
    pc = cfg.people
    if pc.preset == "paper":
        return np.full(part.shape, PAPER_EMISSIVITY, np.float32), np.full(part.shape, PAPER_TEMPERATURE_K, np.float32)
    skin_ids = [i for i, n in enumerate(parts) if n in ("head", "hand")]
    cloth_t = rng.uniform(*pc.clothing_temperature_k)
    cloth_e = rng.uniform(*pc.clothing_emissivity)
    skin = np.isin(part, skin_ids)
    eps = np.where(skin, pc.skin_emissivity, cloth_e).astype(np.float32)
    temp = np.where(skin, pc.skin_temperature_k, cloth_t).astype(np.float32)
    return eps, temp


def contrast_scale(cfg: Config, rng: np.random.Generator) -> float:
    """A clip's multiplier of the shader gain, log-uniform in
    ``people.contrast_range``; 1.0 without a draw when the range is one value
    (the paper presets), so their sample streams are unchanged."""
    return log_uniform(rng, cfg.people.contrast_range)


# ------------------------------------------------------------------ geometry


def _transform(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    return (v @ m[:3, :3].T + m[:3, 3]).astype(np.float32)


def _projected_height_px(camera: PinholeCamera, m: np.ndarray, height_m: float) -> float:
    pts = np.array([[0, 0, 0], [0, 0, height_m]], np.float64)
    uv, z = camera.project(_transform(m, pts))
    if not np.isfinite(uv).all():
        return 0.0
    return float(np.linalg.norm(uv[1] - uv[0]))


union_box = union_of
"""The smallest box holding every box given (:func:`~thermalsynth_torch.roi.union_of`)."""


def _intersects(a: Box, b: Box) -> bool:
    return a.y0 < b.y1 and b.y0 < a.y1 and a.x0 < b.x1 and b.x0 < a.x1


def water_box(scene: HarbourScene) -> Box:
    """Pixel box of the scene's water polygon (:func:`~thermalsynth_torch.roi.polygon_box`)."""
    return polygon_box(scene.water_polygon, scene.frame_size)


# ------------------------------------------------------------------ the sample


# The "start" phase of a fall (onset, still on the quay) never has the centre
# of mass off the quay in a 3-frame clip, so the label rule would redraw every
# such draw: the dataset gives it no weight and keeps the mid-air : splash odds
# of motion.MotionParams (0.5 : 0.3). A share motion.after_entry_weight of the
# falls goes to the after-entry phase (motion.with_after_entry, applied by
# MotionParams.from_config; 0: as before).
FALL_PHASE_WEIGHTS = (0.0, 0.5, 0.3)


def motion_params(cfg: Config) -> MotionParams:
    """The dataset's :class:`~thermalsynth_torch.motion.MotionParams` (fall phases :data:`FALL_PHASE_WEIGHTS`)."""
    # from_config adds the after_entry weight (motion.after_entry_weight) to these three
    return MotionParams.from_config(cfg.motion, cfg.scene, fall_phase_weights=FALL_PHASE_WEIGHTS)


def draw_motion(cfg: Config, rng: np.random.Generator, kind: str, phen: Phenotype,
                phase: str | None = None) -> MotionClip:
    """The motion of one person ``phen`` (cheap: no skinning yet); ``phase``
    forces a fall's phase (:data:`~thermalsynth_torch.motion.FALL_PHASES`;
    None: drawn from the phase weights); with ``motion.fall_window: full``
    every fall shows the whole fall (phase ``full``)."""
    if cfg.motion.fall_window == "full" and kind in FALL_KINDS:
        phase = "full"
    return sample_motion(kind, rng, motion_params(cfg), cfg.clip.n_frames, phen.height_m, phase=phase)


SUBMERGED_MARGIN_M = 0.25
"""How far (metres) the body surface may reach beyond its stick-figure keypoints
(joint centres; the trunk is ~0.15 m deep, the skull ~0.1 m round the head
point): :func:`stick_figure_submerged` leaves this much headroom."""


def stick_figure_submerged(motion: MotionClip, drop_m: float) -> bool:
    """True when every keypoint of every frame is more than :data:`SUBMERGED_MARGIN_M`
    under the water surface (Z = -``drop_m``): the water hides the whole body,
    so there is nothing to render (tests check the rendered mask is empty)."""
    if not motion.person_present:
        return False
    return bool(keypoints_world(motion)[:, :, 2].max() < -drop_m - SUBMERGED_MARGIN_M)


def fall_unseen(motion: MotionClip, drop_m: float) -> bool:
    """True when a fall motion has nothing the label could count: its centre
    of mass never leaves the quay, or the body is under the surface in every
    frame (:func:`stick_figure_submerged`); decided before any skinning."""
    return not has_left_quay(motion) or stick_figure_submerged(motion, drop_m)


def mannequin_poses(motion: MotionClip, articulation: float) -> PoseFrames:
    """A mannequin's poses: each joint a fraction ``articulation`` in [0, 1] of
    the way from the rest pose (0: rigid, the same rest pose in every frame)
    to the motion's (1: a person's motion); the body's path is the motion's."""
    rest = pose_to_array(rest_pose())
    return PoseFrames(np.stack([blend(rest, q, articulation) for q in pose_arrays(motion.poses)]))


def pose_person(cfg: Config, st: WorkerState, kind: str, phen: Phenotype, motion: MotionClip,
                articulation: float | None = None) -> Person:
    """Skin the body in every frame's pose and place it in the world; with
    ``articulation`` a mannequin's stiff poses (:func:`mannequin_poses`)."""
    return run_now(st.body, pose_person_steps(cfg, st, kind, phen, motion, articulation))


def skinned(request: SkinRequest, timer: _Timer | None) -> Steps[list]:
    """Steps (:mod:`.blocks`): the meshes of ``request``; the skinning's
    milliseconds (its share of a batched call) go to ``motion_and_body``,
    the time other clips ran meanwhile to none."""
    if timer is not None:
        timer.lap("motion_and_body")
    meshes, ms = yield request
    if timer is not None:
        timer.add("motion_and_body", ms)
    return meshes


def pose_person_steps(cfg: Config, st: WorkerState, kind: str, phen: Phenotype, motion: MotionClip,
                      articulation: float | None = None, timer: _Timer | None = None) -> Steps[Person]:
    """:func:`pose_person` as steps (:mod:`.blocks`): the skinning is
    requested, not run here."""
    if cfg.people.lod == "auto":
        px = max(_projected_height_px(st.scene.camera, m, phen.height_m) for m in motion.body_to_world)
        lod = choose_lod(px)
    else:
        lod = cfg.people.lod
    poses = motion.poses if articulation is None else mannequin_poses(motion, articulation)
    meshes = yield from skinned(SkinRequest(phen, poses, lod), timer)
    verts = [_transform(m, bm.vertices) for m, bm in zip(motion.body_to_world, meshes, strict=True)]
    return Person(kind, phen, motion, lod, verts, meshes[0].faces, meshes[0].face_part)


def _render_person(st: WorkerState, person: Person, albedo_parts: np.ndarray,
                   box: Box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render every frame of ``person`` in ``box``; full-frame arrays out."""
    rend = get_worker_renderer()
    h, w = st.scene.frame_size
    t = len(person.vertices_world)
    albedo = np.zeros((t, 3, h, w), np.float32)
    part = np.full((t, h, w), -1, np.int16)
    mask = np.zeros((t, h, w), np.float32)
    face_albedo = albedo_parts[person.face_part.astype(np.int64)]
    labels = person.face_part.astype(np.int16)
    r, c = box.slices()
    for i, v in enumerate(person.vertices_world):
        mesh = RenderMesh(v, person.faces, face_albedo, labels, name=f"person frame {i}")
        lay = rend.render_layers(st.scene.camera, [mesh], st.occluders, roi=box, depth=False)  # ids only
        albedo[i][:, r, c] = lay.albedo
        part[i][r, c] = lay.part
        mask[i][r, c] = lay.mask
    return albedo, part, mask


BACKGROUND_STREAM = 0xB6
"""Last entry of the entropy of a keyed background draw (:func:`background_index`),
which keeps it apart from every sample's own ``[seed, split, index]`` stream."""


def background_index(cfg: Config, split_id: int, index: int, n_clips: int) -> int:
    """The procedural background of sample ``index`` of split ``split_id`` (0 train, 1 val,
    2 test) under ``background.reuse`` / ``background.disjoint_splits``: drawn
    uniformly from ``numpy.random.default_rng([seed, split_id, index // reuse,
    BACKGROUND_STREAM])`` over ``[0, n_clips)``, or with disjoint splits over the
    indices congruent to ``split_id`` modulo 3. A function of the key alone, so
    samples that share a key share the background in any worker."""
    bc = cfg.background
    rng = np.random.default_rng([cfg.seed, int(split_id), int(index) // bc.reuse, BACKGROUND_STREAM])
    if not bc.disjoint_splits:
        return int(rng.integers(n_clips))
    own = (n_clips - split_id + 2) // 3  # how many of 0..n_clips-1 are congruent to split_id mod 3
    return int(rng.integers(own)) * 3 + int(split_id)


def background_cache_size(cfg: Config) -> int:
    """Clips a worker keeps: ``dataset.background_cache``, and with ``background.reuse``
    > 1 at least the backgrounds of the samples in flight (``dataset.generation_batch``)."""
    n = cfg.dataset.background_cache
    if cfg.background.source == "procedural" and cfg.background.reuse > 1:
        n = max(n, -(-cfg.dataset.generation_batch // cfg.background.reuse) + 2)
    return n


def _background(st: WorkerState, cfg: Config, index: int) -> BackgroundClip:
    """Background clip ``index`` through the worker's LRU cache (:func:`background_cache_size` clips)."""
    cache = st.bg_cache
    if index in cache:
        cache.move_to_end(index)
        return cache[index]
    clip = st.source.clip(index, cfg.clip.n_frames)
    keep = background_cache_size(cfg)
    if keep > 0:
        cache[index] = clip
        while len(cache) > keep:
            cache.popitem(last=False)
    return clip


def _warp_frames(frames: np.ndarray, st: WorkerState, cfg: Config, shift_px: np.ndarray | None = None) -> np.ndarray:
    """The water warp of ``frames``; with ``shift_px`` (T, 2) the camera shake
    rides in the homographies, with the edge pixels replicated (see warp.py)."""
    wc = cfg.warp
    hom, border = st.homography, "zeros"
    if shift_px is not None:
        hom, border = shaken_homographies(st.homography, shift_px), "replicate"
    if wc.backend == "kornia":
        return water_warp(torch.from_numpy(frames), None, wc.height, wc.width, homography=hom, border=border).numpy()
    return water_warp_opencv(frames, None, wc.height, wc.width, homography=hom, border=border)


TIMED_STAGES = ("background", "motion_and_body", "render", "shade", "postprocess", "warp")
"""The stages of :attr:`SampleMeta.timings_ms` (a stage a sample skips stays at 0.0 ms)."""


class _Timer:
    """Accumulates wall time per stage, milliseconds (the sample's ``timings_ms``)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = dict.fromkeys(TIMED_STAGES, 0.0)
        self._t = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.ms[stage] += (now - self._t) * 1e3
        self._t = now

    def add(self, stage: str, ms: float) -> None:
        """Charge ``ms`` to ``stage`` and restart the clock (after a pause
        whose wall time belongs to other clips)."""
        self.ms[stage] += ms
        self._t = time.perf_counter()


@dataclasses.dataclass
class PersonGeometry:
    """Where a posed person is: ``com_world`` (T, 3) float64, the centre of
    mass per frame, metres (the motion's, :func:`~thermalsynth_torch.motion.com_world`);
    ``min_z`` the lowest mesh vertex of any frame, metres; ``left_quay``:
    some frame has the centre of mass beyond the edge (X < 0) and below the
    quay level (Z < 0), the label's rule
    (:func:`~thermalsynth_torch.motion.has_left_quay`)."""

    com_world: np.ndarray
    min_z: float
    left_quay: bool


def person_geometry(person: Person) -> PersonGeometry:
    """The :class:`PersonGeometry` of ``person`` (its motion and its world vertices)."""
    min_z = float(min(v[:, 2].min() for v in person.vertices_world))
    return PersonGeometry(com_world(person.motion), min_z, has_left_quay(person.motion))


@dataclasses.dataclass
class PersonLayers:
    """A person's rendered layers, full frame ``(T, H, W)``: ``albedo`` (T, 3, H, W)
    in [0, 1], ``part`` ids (-1 off the person), ``mask`` in {0, 1} after the
    near occluders; ``box`` is the aligned region they were rendered in."""

    albedo: np.ndarray
    part: np.ndarray
    mask: np.ndarray
    box: Box
    albedo_parts: np.ndarray | None = None  # (len(PARTS), 3) clothing albedo the person was rendered with


SURFACE_SLACK_M = 0.05
"""How far under the water surface (metres) a face may still win the depth
test against it (the 24-bit depth buffer resolves ~3 mm at 50 m):
:func:`may_show_in_crop` counts such faces as above it."""


def may_show_in_crop(cfg: Config, st: WorkerState, person: Person, occlusion: np.ndarray) -> bool:
    """False only when no pixel of ``person`` can reach the warped sample in
    any frame: in every frame the box of its faces above the water surface
    (:func:`~thermalsynth_torch.camera.above_surface_box`, 1 px slack; every
    face where the body leaves the stretch the scene's meshes span) holds
    no pixel the warp reads (:meth:`~thermalsynth_torch.worker.WorkerState.warp_reach`)
    that ``occlusion`` (bool (H, W)) leaves open. A necessary condition for
    a visible pixel, decided without rendering; True is no promise."""
    h, w = st.scene.frame_size
    open_px = cv2.integral((st.warp_reach(cfg) & ~occlusion).view(np.uint8))
    # the surface and the quay hide what is under them only where their meshes reach: elsewhere every face counts
    x_lo, x_hi, y_lo, y_hi = st.scene.hidden_under_extent_m
    for v in person.vertices_world:
        covered = bool(x_lo <= v[:, 0].min() and v[:, 0].max() <= x_hi and y_lo <= v[:, 1].min()
                       and v[:, 1].max() <= y_hi)
        surface_z = -cfg.scene.drop_m - SURFACE_SLACK_M if covered else -np.inf
        b = above_surface_box(st.scene.camera, v, person.faces, (h, w), surface_z, margin=1)
        if b is not None and (open_px[b.y1, b.x1] - open_px[b.y0, b.x1] - open_px[b.y1, b.x0]
                              + open_px[b.y0, b.x0]) > 0:
            return True
    return False


def person_render_box(st: WorkerState, person: Person) -> Box | None:
    """The box ``person`` is rendered in: its projected vertices over all frames
    plus :data:`ROI_MARGIN_PX`, aligned to the JPEG grid; None when it misses
    the water region's box, where nothing of the person could reach the sample."""
    h, w = st.scene.frame_size
    box = union_box([projected_box(st.scene.camera, v, (h, w), ROI_MARGIN_PX) for v in person.vertices_world])
    if box is None or not _intersects(box, water_box(st.scene)):
        return None
    return align_box(box, (h, w), JPEG_ALIGN)


def _hide_occluded(part: np.ndarray, mask: np.ndarray, occlusion: np.ndarray, window: Box) -> None:
    """In place: the rendered ``mask`` (T, H, W) 0 and ``part`` -1 where the near
    occluders (``occlusion`` bool (H, W)) hide the person, inside the rendered
    ``window`` only: outside it both are already empty (0 and -1)."""
    r, c = window.slices()
    m = mask[:, r, c]
    m *= ~occlusion[r, c]
    part[:, r, c][m == 0] = -1


def person_layers(cfg: Config, st: WorkerState, person: Person, occlusion: np.ndarray,
                  rng: np.random.Generator, skip_unseen: bool = False) -> PersonLayers | None:
    """Clothing drawn from ``rng`` and the person rendered in every frame; ``None``
    (and no draw) when the projected box misses the water region, where nothing
    of the person could reach the warped sample. ``occlusion``: bool (H, W)
    near-occluder mask (pixels the person is hidden behind). With
    ``skip_unseen`` also ``None``, after the clothing draw, when
    :func:`may_show_in_crop` says no pixel can reach the sample (for a try
    that is redrawn unless it shows: the draws stay those of a render)."""
    h, w = st.scene.frame_size
    box = person_render_box(st, person)
    if box is None:
        return None
    albedo_parts = sample_clothing(rng, len(PARTS), PARTS)
    if skip_unseen and not may_show_in_crop(cfg, st, person, occlusion):
        return None
    window = box if cfg.scene.render_roi else Box(0, h, 0, w)
    albedo, part, mask = _render_person(st, person, albedo_parts, window)
    _hide_occluded(part, mask, occlusion, window)
    return PersonLayers(albedo, part, mask, box, albedo_parts)


def draw_phenotype(cfg: Config, st: WorkerState, rng: np.random.Generator, index: int = 0,
                   split_id: int = 0) -> Phenotype:
    """A person's body: a fresh :func:`~thermalsynth_torch.people.sample_phenotype`
    from ``rng``, or with ``people.body_pool`` > 0 one draw of a slot of the
    pool generation of sample ``index`` of split ``split_id``
    (:mod:`~thermalsynth_torch.body_pool`)."""
    if cfg.people.body_pool <= 0:
        return sample_phenotype(rng)
    pool = st.pool(cfg)
    return pool.phenotype(split_id, index, draw_slot(rng, pool.size))


def draw_bystanders(cfg: Config, st: WorkerState, rng: np.random.Generator, index: int = 0,
                    split_id: int = 0) -> list[Person]:
    """Other people on the quay (``people.bystander_ratio`` of the clips with a
    person; 1..``people.max_bystanders`` of ``motion.no_fall_kinds``), posed;
    no draw when the ratio is 0. Bodies by :func:`draw_phenotype` (sample
    ``index`` of split ``split_id``)."""
    return run_now(st.body, draw_bystanders_steps(cfg, st, rng, index, split_id))


def draw_bystanders_steps(cfg: Config, st: WorkerState, rng: np.random.Generator, index: int = 0,
                          split_id: int = 0, timer: _Timer | None = None) -> Steps[list[Person]]:
    """:func:`draw_bystanders` as steps (:mod:`.blocks`)."""
    pc, mc = cfg.people, cfg.motion
    if pc.bystander_ratio <= 0 or not mc.no_fall_kinds or rng.uniform() >= pc.bystander_ratio:
        return []
    out = []
    for _ in range(int(rng.integers(1, pc.max_bystanders + 1))):
        kind = str(rng.choice(mc.no_fall_kinds))
        phen = draw_phenotype(cfg, st, rng, index, split_id)
        out.append((yield from pose_person_steps(cfg, st, kind, phen, draw_motion(cfg, rng, kind, phen),
                                                timer=timer)))
    return out


def crowd_layers(cfg: Config, st: WorkerState, crowd: list[Person], main: PersonLayers | None,
                 occlusion: np.ndarray, rng: np.random.Generator) -> PersonLayers | None:
    """The layers of the main person ``crowd[0]`` (already rendered alone as
    ``main``, or None) and its bystanders, all drawn in one pass per frame,
    person ``k``'s part ids offset by ``k * len(PARTS)``; the main person keeps
    its clothing, each bystander draws its own. ``main`` when the crowd's box
    misses the water region."""
    h, w = st.scene.frame_size
    box = people_box(st.scene.camera, (h, w), [p.vertices_world for p in crowd], ROI_MARGIN_PX)
    if box is None or not _intersects(box, water_box(st.scene)):
        return main
    tables = [main.albedo_parts if k == 0 and main is not None else sample_clothing(rng, len(PARTS), PARTS)
              for k in range(len(crowd))]
    meshes = [person_meshes(p.vertices_world, p.faces, p.face_part, tables[k], k, f"person {k}")
              for k, p in enumerate(crowd)]
    per_frame = [[m[i] for m in meshes] for i in range(len(crowd[0].vertices_world))]
    window = box if cfg.scene.render_roi else Box(0, h, 0, w)
    albedo, part, mask = render_people(st, per_frame, window, st.occluders)
    _hide_occluded(part, mask, occlusion, window)
    return PersonLayers(albedo, part, mask, box)


REFLECTION_ALBEDO = 0.5
"""Grey albedo of a mirrored body: at a few per cent of the contrast, Eq. 2-3's
colour emissivity detail does not show."""


def add_reflections(cfg: Config, st: WorkerState, comp: np.ndarray, crowd: list[Person], looks: list[Appearance],
                    cond: ThermalConditions, t_wets: list[np.ndarray | None], people_mask: np.ndarray,
                    occlusion: np.ndarray, gain_scale: float, rng: np.random.Generator) -> np.ndarray:
    """``comp`` (T, H, W) 8-bit levels with the people's reflections on the
    water added (:mod:`~thermalsynth_torch.crowd`): each person above the
    water mirrored about it, rendered with the quay as occluder, shaded with a
    share ``people.water_reflectance`` (drawn from ``rng``) of its contrast
    over the scene (with the clip's ``gain_scale``), smeared by the waves;
    never over a person (``people_mask``) or a near occluder."""
    drop = cfg.scene.drop_m
    mirrored = [[mirror_on_water(v, drop) for v in p.vertices_world] for p in crowd]
    h, w = st.scene.frame_size
    box = people_box(st.scene.camera, (h, w), [[v for v in vs if v is not None] for vs in mirrored], ROI_MARGIN_PX)
    if box is None or not _intersects(box, water_box(st.scene)):
        return comp
    grey = np.full((len(PARTS), 3), REFLECTION_ALBEDO, np.float32)
    per_frame = []
    for i in range(comp.shape[0]):
        per_frame.append([person_meshes([mirrored[k][i]], p.faces, p.face_part, grey, k, f"reflection {k}")[0]
                          for k, p in enumerate(crowd) if mirrored[k][i] is not None])
    albedo, part, mask = render_people(st, per_frame, box, reflection_occluders(st.occluders))
    r, c = box.slices()
    keep = mask[:, r, c] * (1.0 - people_mask[:, r, c]) * ~occlusion[r, c]
    if not keep.any():
        return comp
    part_roi = np.where(keep > 0, part[:, r, c], -1).astype(np.int16)
    eps, temp = people_maps(cfg, rng, part_roi, looks, cond, t_wets)
    rho = float(rng.uniform(*cfg.people.water_reflectance))
    lev = shade_agc(st, np.ascontiguousarray(albedo[:, :, r, c]), eps, temp, cond, 128.0 - st.shader.level,
                    gain_scale)
    delta = wave_smear(((lev.numpy() - 128.0) * rho * keep).astype(np.float32), rng, cfg.motion.frame_interval_s)
    # the smear spreads a pixel or two: keep it off the people and the occluders it now reaches
    delta *= (1.0 - people_mask[:, r, c]) * ~occlusion[r, c]
    out = comp.copy()
    out[:, r, c] = np.clip(out[:, r, c] + delta, 0.0, 255.0)
    return out


def add_entry_ripples(cfg: Config, st: WorkerState, comp: np.ndarray, motion: MotionClip, t_wet_s: np.ndarray,
                      people_mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The composite ``comp`` (T, H, W) float32 8-bit levels with the splash
    and rings of the fall's entry (:mod:`~thermalsynth_torch.ripples`, ranges
    from ``cfg.ripples``, drawn from ``rng``) added on the water pixels, not
    over the people and occluders (``people_mask``, (T, H, W) in [0, 1]). The
    rings centre on the centre of mass of the frame nearest the entry (a
    floating body drifts at most ~1.7 m in the after-entry seconds)."""
    rc = cfg.ripples
    prm = RippleParams.sample(rng, wavelength_m=rc.wavelength_m, ring_amplitude_levels=rc.ring_amplitude_levels,
                              splash_amplitude_levels=rc.splash_amplitude_levels,
                              splash_diameter_m=rc.splash_diameter_m, splash_duration_s=rc.splash_duration_s,
                              bob_period_s=rc.bob_period_s, bob_amplitude_levels=rc.bob_amplitude_levels)
    entry = com_world(motion)[int(np.argmin(np.abs(t_wet_s))), :2]
    out = comp.copy()
    add_ripples(out, ripple_patch(st.scene, entry, t_wet_s, prm), occluder=people_mask)
    return out


def water_mask(layers: PersonLayers, st: WorkerState, cfg: Config) -> np.ndarray:
    """The person's pixels inside the warped water region, bool (T, height, width)."""
    return _warp_frames(layers.mask, st, cfg) > 0.5


def water_contrast(comp: np.ndarray, frames: np.ndarray, inside: np.ndarray, st: WorkerState, cfg: Config) -> float:
    """How strongly ``dataset.min_visible_px`` of the person's pixels show in
    the warped water region in one frame, 8-bit levels
    (:func:`~thermalsynth_torch.contrast.visible_contrast`): ``comp`` the
    composite with the person (T, H, W), ``frames`` the same background
    without, both full frames; ``inside`` the person's warped pixels
    (:func:`water_mask`, which the label's pixel count already took)."""
    change = _warp_frames(np.ascontiguousarray(comp - frames, dtype=np.float32), st, cfg)
    return visible_contrast(change, inside, cfg.dataset.min_visible_px)


SKIN_PART_IDS = [i for i, n in enumerate(PARTS) if n in ("head", "hand")]
"""Part ids of bare skin (head, hands)."""


def people_maps(cfg: Config, rng: np.random.Generator, part: np.ndarray, looks: list[Appearance] | None,
                cond: ThermalConditions | None, t_wets: list[np.ndarray | None]) -> tuple[np.ndarray, np.ndarray]:
    """Emissivity and temperature (kelvin) maps, float32 like ``part``, of
    several people whose part ids are offset per person
    (:func:`~thermalsynth_torch.crowd.person_index`): person ``k`` from
    ``looks[k]`` (``insulated``) or its own :func:`thermal_maps` draws."""
    who, local = person_index(part)
    eps = np.zeros(part.shape, np.float32)
    temp = np.zeros(part.shape, np.float32)
    for k, t_wet in enumerate(t_wets):
        if looks is not None:
            e, tk = looks[k].maps(local, SKIN_PART_IDS, cond, t_wet)
        else:
            e, tk = thermal_maps(cfg, rng, local, PARTS)
        sel = who == k
        eps[sel] = e[sel]
        temp[sel] = tk[sel]
    return eps, temp


def wet_times(motion: MotionClip | None) -> np.ndarray | None:
    """Seconds since the centre of mass entered the water, per frame (negative
    before), or None for a motion that never enters it."""
    if motion is None or not math.isfinite(motion.events.get("t_com_entry", math.nan)):
        return None
    return np.asarray(motion.times_s, np.float64) - float(motion.events["t_com_entry"])


def shade_agc(st: WorkerState, albedo: np.ndarray, eps_m: np.ndarray, temp: np.ndarray, cond: ThermalConditions,
              base_level: float, gain_scale: float) -> torch.Tensor:
    """The ``agc`` display of a person's ROI (:func:`~thermalsynth_torch.display.scene_relative_levels`):
    albedo (T, 3, h, w) in [0, 1], material emissivity and temperature (kelvin)
    maps (T, h, w) -> 8-bit levels (T, h, w); the emissivity blends colour and
    material as Eq. 2-3 do, the gain is the shader's times ``gain_scale`` and
    the conditions' :func:`~thermalsynth_torch.display.agc_gain_factor`."""
    sh = st.shader
    eps = blend_emissivity(color_emissivity(luminance(torch.from_numpy(albedo))), torch.from_numpy(eps_m),
                           sh.blend_factor, sh.blend_factor_on)
    return scene_relative_levels(eps, torch.from_numpy(temp), cond.air_k, sh.gain * gain_scale * agc_gain_factor(cond),
                                 sh.level, base_level)


def composite_person(cfg: Config, st: WorkerState, frames: np.ndarray, layers: PersonLayers,
                     rng: np.random.Generator, seed: int, timer: _Timer | None = None, *,
                     cond: ThermalConditions | None = None, looks: list[Appearance] | None = None,
                     t_wets: list[np.ndarray | None] | None = None, n_people: int = 1,
                     gain_scale: float | None = None, base_level: float | None = None) -> np.ndarray:
    """Shade the person (thermal maps drawn from ``rng``), post-process and
    composite onto ``frames`` (T, H, W) float32, 8-bit levels; the composite
    in 8-bit levels, same shape.

    ``people.preset: insulated`` shades each person ``k`` with ``looks[k]``
    (:class:`~thermalsynth_torch.display.Appearance`; one person's drawn under
    ``cond`` when None, ``cond`` itself from the priors when None), cooling
    after ``t_wets[k]`` (:func:`wet_times`); ``shader.display: agc`` shows
    them relative to the scene, over ``base_level`` (default: the median of
    ``frames[0]``; a caller holding a crop passes the full frame's), and
    composites them over the background. ``gain_scale``: the clip's contrast
    multiplier (drawn from ``rng`` when None, :func:`contrast_scale`). Layers
    of several people (:mod:`~thermalsynth_torch.crowd`: ``n_people``) give
    each person its own draws."""
    t, h, w = frames.shape
    r, c = layers.box.slices()
    if cfg.people.preset == "insulated":
        if cond is None:
            cond = ThermalConditions.of_clip(BackgroundClip(frames.astype(np.uint8), "frames"), rng)
        if looks is None:
            looks = [Appearance.sample(rng, cfg.people, cond, False)]
        eps, temp = people_maps(cfg, rng, layers.part[:, r, c], looks, cond, t_wets or [None] * len(looks))
    elif n_people > 1:
        eps, temp = people_maps(cfg, rng, layers.part[:, r, c], None, None, [None] * n_people)
    else:
        eps, temp = thermal_maps(cfg, rng, layers.part, PARTS)
        eps, temp = eps[:, r, c], temp[:, r, c]
    albedo = np.ascontiguousarray(layers.albedo[:, :, r, c])
    # Shade the ROI only: outside it the foreground is black by definition.
    p = torch.zeros((t, h, w), dtype=torch.float32)
    g = contrast_scale(cfg, rng) if gain_scale is None else gain_scale
    if cfg.shader.display == "agc":
        base = float(np.median(frames[0])) if base_level is None else base_level
        p[:, r, c] = shade_agc(st, albedo, np.ascontiguousarray(eps), np.ascontiguousarray(temp), cond, base, g)
    else:
        p[:, r, c] = st.shader(torch.from_numpy(albedo), torch.from_numpy(np.ascontiguousarray(eps)),
                               torch.from_numpy(np.ascontiguousarray(temp)), gain_scale=g)
    mask_t = torch.from_numpy(layers.mask)
    if timer is not None:
        timer.lap("shade")
    comp = st.pipeline((p * mask_t)[None], mask_t[None], torch.from_numpy(frames)[None], seed=seed)[0]
    if timer is not None:
        timer.lap("postprocess")
    return comp.numpy()


def _people_distance_m(st: WorkerState, crowd: list[Person], drawn: PersonLayers | None) -> np.ndarray | None:
    """How far each pixel of ``drawn`` is, metres: (T,) the centre of mass of one
    person, or (T, H, W) each person's own over that person's pixels (NaN off
    them); None without anyone drawn."""
    if drawn is None or not crowd:
        return None
    dist = np.stack([np.linalg.norm(com_world(p.motion) - st.scene.camera.center[None, :], axis=1) for p in crowd])
    if len(crowd) == 1:
        return dist[0]
    who, _ = person_index(drawn.part)
    frame = np.arange(len(drawn.part))[:, None, None]
    return np.where(who >= 0, dist[np.maximum(who, 0), np.broadcast_to(frame, who.shape)], np.nan)


def warp_clip(comp: np.ndarray, st: WorkerState, cfg: Config, sensor: SensorParams | None = None) -> np.ndarray:
    """Composite frames (T, H, W), 8-bit levels -> the sample (T, height, width) float32 in [0, 1].

    With ``sensor`` the camera's shake moves the whole composite inside the
    warp and the rest of the sensor model acts on the crops
    (:func:`~thermalsynth_torch.sensor.apply_sensor`)."""
    if sensor is None:
        crops = _warp_frames(comp, st, cfg)
    else:
        crops = apply_sensor(_warp_frames(comp, st, cfg, sensor.shift_px), sensor)
    return (np.clip(crops, 0.0, 255.0) * np.float32(1.0 / 255.0)).astype(np.float32, copy=False)


def sensor_clip(comp: np.ndarray, st: WorkerState, cfg: Config, sensor_seed: int) -> np.ndarray:
    """The sample under ``cfg``'s ``sensor`` section from its composite frames:
    ``comp`` (T, H, W) 8-bit levels, the full composite before the warp (what
    :func:`render_sample` returns with ``keep_full``), ``sensor_seed`` that
    sample's :attr:`SampleMeta.sensor_seed`. Nothing before the sensor
    reads ``cfg.sensor``, so a sample made under one sensor section gives,
    to the bit, the clip of the same sample under another: the real-background
    evaluation renders each clip once and warps it still and shaken
    (:mod:`~thermalsynth_torch.realeval`). float32 (T, height, width) in [0, 1]."""
    sensor = (SensorParams.sample(np.random.default_rng(sensor_seed), cfg.sensor, comp.shape[0])
              if cfg.sensor.enabled else None)
    return warp_clip(comp, st, cfg, sensor)


FALL_EVENTS = ("t_onset", "t_leave_quay", "t_cross_edge", "t_water_contact", "t_com_entry")
"""The events of a fall motion (``MotionClip.events``), the fixed keys of :attr:`SampleMeta.events`."""


@dataclasses.dataclass
class SampleMeta:
    """What :func:`render_sample` reports about one sample.

    ``label`` 0 / 1 as returned; ``kind`` the motion kind (``"empty"``: no
    person); ``background_id`` the background clip's id; ``mask`` (T, H, W)
    float32 in {0, 1}, the person's visible pixels in the full frames (zeros
    without one); ``box`` (y0, y1, x0, x1) the pixel bounds of the mask over
    all frames, None when it is empty; ``tries`` the draws it took (see
    ``dataset.max_resample``); ``visible_px`` the most person pixels inside
    the warped water region in one frame; ``visible_contrast`` the 8-bit
    levels by which that many of them change the background in one frame
    (:func:`water_contrast`; 0.0 without a person in the water region);
    ``timings_ms`` milliseconds per
    stage of :data:`TIMED_STAGES`; ``person_geometry`` of the posed person
    (None without one); ``body`` the phenotype, ``lod`` the mesh level of
    detail and ``events`` the motion's event times (seconds from the first
    frame, :data:`FALL_EVENTS` of a fall; a fall's edge crossing and water
    contact are searched when first read, a plain dict once pickled) when there is a person; ``mannequin``
    whether the fall is a cold mannequin, ``air_c`` / ``water_c`` the clip's
    thermal conditions, degrees C (``people.preset: insulated``; NaN
    otherwise); ``n_bystanders`` the other people drawn with the main one
    (``people.bystander_ratio``); ``distractors`` the hard negatives per kind
    (``thermalsynth_torch.distractors``); ``phase`` the fall phase the
    frames show (:data:`~thermalsynth_torch.motion.FALL_PHASES`: ``mid_air``,
    ``splash``, ``after_entry``; ``""`` for every other kind); ``fall_map``
    bool (H_out, W_out), the falling person's pixels in the warped crop in
    any frame, all False without a fall (:func:`~thermalsynth_torch.fall_map.fall_map`;
    without the camera shake's shift of at most a few pixels); ``sensor_seed``
    the seed of the sensor's own generator, drawn whether the sensor is on or
    not: ``SensorParams.sample(np.random.default_rng(sensor_seed), sensor_cfg, T)``
    gives the draws any ``sensor`` section would have made for this clip
    (:func:`sensor_clip`; not in :meth:`as_dict`). The dataset sets ``seed`` (the
    generator's entropy ``[seed, split_id, index]``) and ``index``.
    """

    label: int
    kind: str
    background_id: str
    mask: np.ndarray
    tries: int
    visible_px: int
    timings_ms: dict[str, float]
    visible_contrast: float = 0.0
    box: tuple[int, int, int, int] | None = None
    person_geometry: PersonGeometry | None = None
    body: Phenotype | None = None
    lod: str | None = None
    events: Mapping[str, float] = dataclasses.field(default_factory=dict)
    seed: tuple[int, ...] | None = None
    index: int | None = None
    sensor: SensorParams | None = None
    mannequin: bool = False
    air_c: float = math.nan
    water_c: float = math.nan
    n_bystanders: int = 0
    distractors: dict[str, int] = dataclasses.field(default_factory=dict)
    phase: str = ""
    fall_map: np.ndarray | None = None
    scene_map: np.ndarray | None = None
    weather: dict[str, float] = dataclasses.field(default_factory=dict)
    sensor_seed: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """The fields as a dict that ``torch.utils.data.default_collate`` batches.

        Every key is always there with a value of a fixed type and shape, so
        clips with and without a person mix in one batch. What is absent is
        written as: ``box`` int64 (4,) all -1 without a mask; ``person_geometry``
        ``com_world`` (T, 3) NaN, ``min_z`` NaN, ``left_quay`` False without a
        person; ``body`` NaN for every phenotype field without a person (and
        for an unmeasured ``height_m``); ``lod`` ``""`` without a person;
        ``events`` NaN for each of :data:`FALL_EVENTS` the motion lacks (every
        one but a fall's); ``seed`` int64 (3,) all -1 and ``index`` -1 when
        not set by the dataset. ``timings_ms`` holds every stage. ``sensor`` the
        sensor draws (:class:`~thermalsynth_torch.sensor.SensorParams`; the
        identity when the sensor model is off). ``mannequin`` False, ``air_c``
        and ``water_c`` NaN unless ``people.preset`` is ``insulated``; ``phase``
        ``""`` and ``fall_map`` all False without a fall; ``scene_map`` bool
        (len(MAP_CLASSES), height, width) (:func:`~thermalsynth_torch.fall_map.scene_map`;
        all False where the sample was made without it); ``weather`` the mist and
        rain drawn (:meth:`~thermalsynth_torch.weather.WeatherParams.as_dict`;
        all NaN without them).
        """
        t = self.mask.shape[0]
        geom = self.person_geometry
        body = dataclasses.asdict(self.body) if self.body is not None else {}
        return {
            "label": int(self.label), "kind": self.kind, "background_id": self.background_id, "mask": self.mask,
            "box": np.array(self.box if self.box is not None else (-1, -1, -1, -1), np.int64),
            "tries": int(self.tries), "visible_px": int(self.visible_px),
            "visible_contrast": float(self.visible_contrast),
            "timings_ms": {k: float(self.timings_ms.get(k, 0.0)) for k in TIMED_STAGES},
            "person_geometry": {
                "com_world": geom.com_world if geom is not None else np.full((t, 3), np.nan),
                "min_z": geom.min_z if geom is not None else math.nan,
                "left_quay": geom.left_quay if geom is not None else False},
            "body": {k: math.nan if body.get(k) is None else float(body[k]) for k in _BODY_KEYS},
            "lod": self.lod or "",
            "events": {k: float(self.events.get(k, math.nan)) for k in FALL_EVENTS},
            "seed": np.array(self.seed if self.seed is not None else (-1, -1, -1), np.int64),
            "index": -1 if self.index is None else int(self.index),
            "sensor": (self.sensor or SensorParams.identity(t)).as_dict(),
            "mannequin": bool(self.mannequin), "air_c": float(self.air_c), "water_c": float(self.water_c),
            "n_bystanders": int(self.n_bystanders), "phase": self.phase, "fall_map": self.fall_map,
            "scene_map": self.scene_map if self.scene_map is not None or self.fall_map is None
            else np.zeros((len(MAP_CLASSES), *self.fall_map.shape), bool),
            "distractors": {k: int(self.distractors.get(k, 0)) for k in DISTRACTOR_KINDS},
            "weather": {k: float(self.weather.get(k, math.nan)) for k in WEATHER_KEYS},
        }


_BODY_KEYS = tuple(f.name for f in dataclasses.fields(Phenotype))
WEATHER_KEYS = tuple(WeatherParams().as_dict())


DISTRACTOR_MAP_COVERAGE = 0.1
"""A crop pixel is in a hard negative's scene-map channel where the object's
warped coverage exceeds this share of it: a far gull covers no pixel by
half, nor by a quarter, yet changes the crop by 20-30 levels (contrasts of
100 levels and more); at a tenth the channel holds every pixel such a gull
changes by more than 12 levels (tested)."""


def _scene_crop_masks(st: WorkerState, cfg: Config, label: int, inside: np.ndarray | None,
                      layers: PersonLayers | None, drawn: PersonLayers | None,
                      distractor_masks: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The crop pixels of a scene map's other classes (:data:`~.fall_map.MAP_CLASSES`):
    the person who is not falling (a no-fall clip's main person, every
    bystander; warped like :func:`water_mask`) and each distractor kind's coverage
    (above :data:`DISTRACTOR_MAP_COVERAGE`)."""
    out = {kind: _warp_frames(m, st, cfg) > DISTRACTOR_MAP_COVERAGE for kind, m in distractor_masks.items()}
    person = inside if label == 0 else None
    if drawn is not None and drawn is not layers:
        # bystanders: the crowd's pixels whose part ids are past the main person's (crowd_layers)
        others = _warp_frames((drawn.part >= len(PARTS)).astype(np.float32), st, cfg) > 0.5
        person = others if person is None else person | others
    if person is not None:
        out["person"] = person
    return out


def _mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(y0, y1, x0, x1) bounds of the nonzero pixels of ``mask`` (T, H, W) over all frames; None if none."""
    nz = np.nonzero(mask.any(axis=0))
    if not len(nz[0]):
        return None
    return int(nz[0].min()), int(nz[0].max()) + 1, int(nz[1].min()), int(nz[1].max()) + 1


def _pose_and_render(cfg: Config, st: WorkerState, kind: str, phen: Phenotype, motion: MotionClip,
                     articulation: float | None, occlusion: np.ndarray, rng: np.random.Generator,
                     timer: _Timer) -> Steps[tuple]:
    """One try of the draw loop: the posed person, its geometry, its layers
    (None off the water), its pixels inside the warped water region
    (:func:`water_mask`; None off the water), their most in one frame and the label
    (steps, :mod:`.blocks`)."""
    person = yield from pose_person_steps(cfg, st, kind, phen, motion, articulation, timer)
    geom = person_geometry(person)
    timer.lap("motion_and_body")
    # a fall try that shows nothing is redrawn: it need not be rendered to know that
    layers = person_layers(cfg, st, person, occlusion, rng, skip_unseen=kind in FALL_KINDS)
    inside = None if layers is None else water_mask(layers, st, cfg)
    visible_px = 0 if inside is None else int(inside.sum(axis=(1, 2)).max())
    if layers is not None:
        timer.lap("render")
    label = int(geom.left_quay and visible_px >= cfg.dataset.min_visible_px)
    return person, geom, layers, inside, visible_px, label


def _draw_person(cfg: Config, st: WorkerState, rng: np.random.Generator, seed: int, split_id: int,
                 want_fall: bool, occlusion: np.ndarray, articulation: float | None, timer: _Timer, tries: int,
                 phase: str | None) -> Steps[tuple]:
    """The draw loop of :func:`render_sample` from try ``tries``: a person (or
    none) whose label is the one wanted, by the pixel half of the rule;
    ``(person, geom, layers, inside, visible_px, label, tries, phase)``
    (``inside``: :func:`_pose_and_render`'s; ``phase``: the first fall
    draw's phase, which later draws keep with ``dataset.keep_fall_phase``
    up to try ``dataset.max_resample // 2``; None before a fall is drawn); steps (:mod:`.blocks`)."""
    mc = cfg.motion
    person, geom, layers, inside, phen = None, None, None, None, None
    label, visible_px = 0, 0
    while True:
        tries += 1
        kind = draw_kind(rng, want_fall, mc.fall_kinds, mc.no_fall_kinds, mc.empty_ratio)
        if kind == "empty":
            person, geom, layers, inside = None, None, None, None
            break
        if phen is None:
            phen = draw_phenotype(cfg, st, rng, seed, split_id)
        # Redrawing the phase too would favour the phases most often visible (an after-entry body is under
        # the surface or a 3-10 px head in most frame windows) over the shares drawn. Kept up to half the
        # tries only (frame windows count too): a phase that cannot show against this background and these
        # conditions must not end the sample.
        # (phase is set only for a fall with dataset.keep_fall_phase on, so it alone says whether to keep)
        motion = draw_motion(cfg, rng, kind, phen, phase if tries <= cfg.dataset.max_resample // 2 else None)
        if want_fall and cfg.dataset.keep_fall_phase and phase is None:
            phase = motion.phase
        if want_fall and tries < cfg.dataset.max_resample and fall_unseen(motion, cfg.scene.drop_m):
            # Nothing of a fall to see (it never leaves the quay, or is under
            # the surface in every frame): redraw the motion (the body is not
            # to blame) before paying for skinning and rendering.
            timer.lap("motion_and_body")
            continue
        person, geom, layers, inside, visible_px, label = yield from _pose_and_render(
            cfg, st, kind, phen, motion, articulation, occlusion, rng, timer)
        windows = 1
        while (want_fall and label == 0 and motion.phase == "after_entry"
               and windows < cfg.dataset.after_entry_windows and tries < cfg.dataset.max_resample):
            # Seconds after entry most frame windows show nothing of the body (under the surface, behind the
            # quay edge): other frames of the same fall first, before paying for a whole new fall.
            windows += 1
            tries += 1
            motion = rewindow(motion, rng, motion_params(cfg))
            if fall_unseen(motion, cfg.scene.drop_m):
                timer.lap("motion_and_body")
                continue
            person, geom, layers, inside, visible_px, label = yield from _pose_and_render(
                cfg, st, kind, phen, motion, articulation, occlusion, rng, timer)
        if not want_fall or label == 1:
            break
        phen = None  # too small or hidden to see: the next try draws another body too
        if tries >= cfg.dataset.max_resample:
            also = (f", faint ones redrawn too (dataset.min_visible_contrast = {cfg.dataset.min_visible_contrast}"
                    " levels)" if cfg.dataset.min_visible_contrast > 0 else "")
            raise FallNotVisibleError(
                f"no visible fall after {tries} draws (dataset.max_resample){also}: check warp.polygon against "
                "scene.quay_y_range and the camera"
            )
    return person, geom, layers, inside, visible_px, label, tries, phase


def render_sample(cfg: Config, st: WorkerState, rng: np.random.Generator, seed: int, keep_full: bool = False,
                  split_id: int = 0, scene_map: bool = True):
    """One clip (:func:`render_sample_steps`, its bodies skinned as they are asked for)."""
    return run_now(st.body, render_sample_steps(cfg, st, rng, seed, keep_full, split_id, scene_map))


def render_sample_steps(cfg: Config, st: WorkerState, rng: np.random.Generator, seed: int, keep_full: bool = False,
                        split_id: int = 0, scene_map: bool = True) -> Steps[tuple]:
    """One clip, as steps (:mod:`.blocks`; :func:`render_sample` runs them):
    ``(clip float32 (T, H_out, W_out) in [0, 1], label, meta)`` with ``meta``
    a :class:`SampleMeta`; with ``keep_full`` also the full composite frames
    (T, H, W), 8-bit levels. ``seed``: the sample's index
    (>= 0; the dataset passes it), which seeds the post-processing and, with
    ``people.body_pool``, picks the body pool's generation; ``split_id``: the
    split (``dataset.SPLITS``) whose pool the bodies come from; ``scene_map``:
    fill ``meta.scene_map`` (:func:`~thermalsynth_torch.fall_map.scene_map`;
    False leaves it None and skips its warps: the sample is the same).

    Label rule: 1 when the person's centre of mass has left the quay in some
    frame (:func:`~thermalsynth_torch.motion.has_left_quay`: beyond the edge
    and below the quay level) and at least ``dataset.min_visible_px`` person
    pixels fall inside the warped water region in some frame; else 0. A fall
    draw that misses either is redrawn, at most ``dataset.max_resample``
    times, from the same generator. The first half of the rule needs only
    the motion, so a fall motion that fails it is redrawn before the body is
    skinned and rendered.
    With ``dataset.after_entry_windows`` > 1 an after-entry fall that is not
    visible enough first tries other frame windows of the same fall
    (:func:`~thermalsynth_torch.motion.rewindow`), each a try.
    With ``dataset.min_visible_contrast`` > 0 a fall must also show: that
    many of those pixels must change the background by at least so many
    8-bit levels in one frame once shaded, post-processed and composited
    (:func:`water_contrast`, before reflections, ripples, distractors and the
    sensor); a fainter one is redrawn (a new person and motion, the same
    background and conditions), each a try.
    With ``dataset.keep_fall_phase`` the redraws of a fall keep the phase
    of its first draw (mid-air, splash, after entry), so that the phases
    reach the clips in the shares drawn; from half of ``dataset.max_resample``
    tries on they draw it anew (a phase that cannot show here).
    The background is the sample's own draw, or with ``background.reuse`` /
    ``background.disjoint_splits`` (procedural source) :func:`background_index`
    of ``(split_id, seed // reuse)``; the sample's own draw is made either way,
    so that every later draw is the same in both modes.
    """
    timer = _Timer()
    mc = cfg.motion
    want_fall = bool(rng.uniform() < mc.fall_ratio)
    bg_index = int(rng.integers(len(st.source)))  # drawn in every mode: the sample's later draws stay the same
    if cfg.background.source == "procedural" and (cfg.background.reuse > 1 or cfg.background.disjoint_splits):
        bg_index = background_index(cfg, split_id, seed, len(st.source))
    bg = _background(st, cfg, bg_index)
    frames = bg.frames.astype(np.float32)
    t, h, w = frames.shape
    occlusion = st.scene.occlusion_mask if bg.occlusion is None else (bg.occlusion | st.scene.occlusion_mask)
    cond, mannequin, articulation = None, False, None
    if cfg.people.preset == "insulated":
        cond = ThermalConditions.of_clip(bg, rng)
        if want_fall and cfg.people.mannequin_ratio > 0 and rng.uniform() < cfg.people.mannequin_ratio:
            mannequin = True
            articulation = float(rng.uniform(*cfg.people.mannequin_articulation))
    timer.lap("background")

    tries, phase = 0, None
    while True:
        person, geom, layers, inside, visible_px, label, tries, phase = yield from _draw_person(
            cfg, st, rng, seed, split_id, want_fall, occlusion, articulation, timer, tries, phase)
        crowd = [] if person is None else [person, *(yield from draw_bystanders_steps(cfg, st, rng, seed, split_id,
                                                                                       timer))]
        drawn = crowd_layers(cfg, st, crowd, layers, occlusion, rng) if len(crowd) > 1 else layers
        mask = layers.mask if layers is not None else np.zeros((t, h, w), np.float32)
        t_wets = [wet_times(p.motion) for p in crowd]
        comp_np, looks, gain_scale = frames, None, None  # nothing of a person in view: the background as it is
        if drawn is not None and drawn.mask.any():
            if cfg.people.preset == "insulated":
                looks = [Appearance.sample(rng, cfg.people, cond, mannequin and k == 0) for k in range(len(crowd))]
                gain_scale = contrast_scale(cfg, rng)
            comp_np = composite_person(cfg, st, frames, drawn, rng, seed, timer, cond=cond, looks=looks,
                                       t_wets=t_wets, n_people=len(crowd), gain_scale=gain_scale)
        # Before reflections and ripples: what the person's own pixels show.
        contrast = water_contrast(comp_np, frames, inside, st, cfg) if visible_px else 0.0
        if not (want_fall and contrast < cfg.dataset.min_visible_contrast):
            break
        # Enough pixels, too faint to tell from the background after shading, blur, noise, JPEG and the
        # composite: no fall to see. Redrawn like a fall too small to see; the background stays, so that
        # how bright it is says nothing about the label.
        if tries >= cfg.dataset.max_resample:
            raise FallNotVisibleError(
                f"no fall showing dataset.min_visible_contrast = {cfg.dataset.min_visible_contrast} levels after "
                f"{tries} draws (dataset.max_resample): the background {bg.clip_id!r} leaves the person too faint"
            )
    if drawn is not None and drawn.mask.any():
        if cfg.people.reflections:
            comp_np = add_reflections(cfg, st, comp_np, crowd, looks, cond, t_wets, drawn.mask, occlusion,
                                      gain_scale, np.random.default_rng(int(rng.integers(2**63))))
        if cfg.ripples.enabled and label == 1 and t_wets[0] is not None:
            # Drawn after the person, like the reflections: switching ripples on leaves the person as it was.
            comp_np = add_entry_ripples(cfg, st, comp_np, person.motion, t_wets[0],
                                        np.maximum(drawn.mask, occlusion[None]),
                                        np.random.default_rng(int(rng.integers(2**63))))
    sensor = None
    # The sensor draws from a generator of its own, seeded whether it is on or not, so that
    # switching it on or off leaves every other draw as it was, the distractors after it
    # included (the still and shaken real-background conditions show the same gulls).
    sensor_seed = int(rng.integers(2**63))
    if cfg.sensor.enabled:
        sensor = SensorParams.sample(np.random.default_rng(sensor_seed), cfg.sensor, t)
    distractors, distractor_masks = None, {}
    if cfg.distractors.active:
        # Hard negatives (gulls, floating objects, boats, glints) from a generator of their own, after the
        # sensor's draw: switching them on leaves the person, the label and the sensor as they were.
        distractors = DistractorParams.sample(np.random.default_rng(int(rng.integers(2**63))), cfg.distractors,
                                              st.scene, t, cfg.motion.frame_interval_s, occlusion=occlusion)
        depth = None if geom is None else st.scene.camera.project(geom.com_world)[1]
        ambient = None
        if cond is not None and distractors.has_ambient:
            # the display of the person's shading (shade_agc) over the background's median; made only for a clip
            # that holds such objects (the median is a hot-path cost); each object brings its own gain multiplier
            ambient = AmbientDisplay(float(np.median(frames[0])), cfg.shader.level,
                                     cfg.shader.gain * agc_gain_factor(cond), cond.air_k, cond.water_k)
        drawn_d = draw_distractors(comp_np, distractors, st.scene, occlusion=occlusion,
                                   person_mask=None if drawn is None else drawn.mask, person_depth_m=depth,
                                   return_masks=scene_map, ambient=ambient)
        comp_np, distractor_masks = drawn_d if scene_map else (drawn_d, {})
    weather = None
    if cfg.weather.active:
        # Drawn last, from a generator of its own: switching the weather on leaves every other draw, the
        # label and its contrast as they were (the label is decided before the mist fades it).
        weather = WeatherParams.sample(np.random.default_rng(int(rng.integers(2**63))), cfg.weather)
        comp_np = apply_weather(comp_np, weather, st.weather_geometry(), cfg.motion.frame_interval_s,
                                None if drawn is None else drawn.mask, _people_distance_m(st, crowd, drawn), frames)
    clip = warp_clip(comp_np, st, cfg, sensor)
    timer.lap("warp")
    meta = SampleMeta(label=label, kind="empty" if person is None else person.kind, background_id=bg.clip_id,
                      mask=mask, tries=tries, visible_px=visible_px, timings_ms=timer.ms, person_geometry=geom,
                      visible_contrast=contrast,
                      sensor=sensor, sensor_seed=sensor_seed, mannequin=mannequin,
                      air_c=math.nan if cond is None else cond.air_c,
                      water_c=math.nan if cond is None else cond.water_c,
                      fall_map=fall_map(inside, label, cfg.warp.height, cfg.warp.width))
    if scene_map:
        meta.scene_map = scene_map_of(meta.fall_map, _scene_crop_masks(st, cfg, label, inside, layers, drawn,
                                                                       distractor_masks),
                                      cfg.warp.height, cfg.warp.width)
    meta.n_bystanders = max(len(crowd) - 1, 0)
    if distractors is not None:
        meta.distractors = distractors.counts()
    if weather is not None:
        meta.weather = weather.as_dict()
    if person is not None:
        meta.body = person.phenotype
        meta.lod = person.lod
        meta.events = person.motion.events  # a fall's crossing and contact found when read (LazyEvents)
        meta.phase = person.motion.phase or ""
        meta.box = _mask_box(mask)
    if keep_full:
        return clip, label, meta, comp_np
    return clip, label, meta
