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
from typing import Any

import numpy as np
import torch

from .backgrounds.base import BackgroundClip
from .camera import PinholeCamera, projected_box
from .config import Config
from .motion import MotionClip, MotionParams, com_world, draw_kind, has_left_quay, keypoints_world, sample_motion
from .people import PARTS, Phenotype, choose_lod, sample_phenotype
from .render import RenderMesh, get_worker_renderer
from .roi import JPEG_ALIGN, Box, align_box
from .scene import HarbourScene
from .sensor import SensorParams, apply_sensor, log_uniform, shaken_homographies
from .shader import MATERIAL_EMISSIVITY, PAPER_BODY_TEMPERATURE_K
from .warp import water_warp, water_warp_opencv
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


def union_box(boxes: list[Box | None]) -> Box | None:
    b = [x for x in boxes if x is not None]
    if not b:
        return None
    return Box(min(x.y0 for x in b), max(x.y1 for x in b), min(x.x0 for x in b), max(x.x1 for x in b))


def _intersects(a: Box, b: Box) -> bool:
    return a.y0 < b.y1 and b.y0 < a.y1 and a.x0 < b.x1 and b.x0 < a.x1


def water_box(scene: HarbourScene) -> Box:
    p = scene.water_polygon
    h, w = scene.frame_size
    return Box(max(int(np.floor(p[:, 1].min())), 0), min(int(np.ceil(p[:, 1].max())) + 1, h),
               max(int(np.floor(p[:, 0].min())), 0), min(int(np.ceil(p[:, 0].max())) + 1, w))


# ------------------------------------------------------------------ the sample


# The "start" phase of a fall (onset, still on the quay) never has the centre
# of mass off the quay in a 3-frame clip, so the label rule would redraw every
# such draw: the dataset gives it no weight and keeps the mid-air : splash odds
# of motion.MotionParams (0.5 : 0.3). A share motion.after_entry_weight of the
# falls goes to the after-entry phase (motion.with_after_entry, applied by
# MotionParams.from_config; 0: as before).
FALL_PHASE_WEIGHTS = (0.0, 0.5, 0.3)


def draw_motion(cfg: Config, rng: np.random.Generator, kind: str, phen: Phenotype) -> MotionClip:
    """The motion of one person ``phen`` (cheap: no skinning yet)."""
    # from_config adds the after_entry weight (motion.after_entry_weight) to these three
    params = MotionParams.from_config(cfg.motion, cfg.scene, fall_phase_weights=FALL_PHASE_WEIGHTS)
    return sample_motion(kind, rng, params, cfg.clip.n_frames, phen.height_m)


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


def pose_person(cfg: Config, st: WorkerState, kind: str, phen: Phenotype, motion: MotionClip) -> Person:
    """Skin the body in every frame's pose and place it in the world."""
    if cfg.people.lod == "auto":
        px = max(_projected_height_px(st.scene.camera, m, phen.height_m) for m in motion.body_to_world)
        lod = choose_lod(px)
    else:
        lod = cfg.people.lod
    meshes = st.body.posed_meshes(phen, list(motion.poses), lod)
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
        lay = rend.render_layers(st.scene.camera, [mesh], st.occluders, roi=box)
        albedo[i][:, r, c] = lay.albedo
        part[i][r, c] = lay.part
        mask[i][r, c] = lay.mask
    return albedo, part, mask


def _background(st: WorkerState, cfg: Config, index: int) -> BackgroundClip:
    """Background clip ``index`` through the worker's LRU cache (``dataset.background_cache`` clips)."""
    cache = st.bg_cache
    if index in cache:
        cache.move_to_end(index)
        return cache[index]
    clip = st.source.clip(index, cfg.clip.n_frames)
    if cfg.dataset.background_cache > 0:
        cache[index] = clip
        while len(cache) > cfg.dataset.background_cache:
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


def person_layers(cfg: Config, st: WorkerState, person: Person, occlusion: np.ndarray,
                  rng: np.random.Generator) -> PersonLayers | None:
    """Clothing drawn from ``rng`` and the person rendered in every frame; ``None``
    (and no draw) when the projected box misses the water region, where nothing
    of the person could reach the warped sample. ``occlusion``: bool (H, W)
    near-occluder mask (pixels the person is hidden behind)."""
    h, w = st.scene.frame_size
    box = union_box([projected_box(st.scene.camera, v, (h, w), ROI_MARGIN_PX) for v in person.vertices_world])
    if box is None or not _intersects(box, water_box(st.scene)):
        return None
    box = align_box(box, (h, w), JPEG_ALIGN)
    albedo_parts = sample_clothing(rng, len(PARTS), PARTS)
    albedo, part, mask = _render_person(st, person, albedo_parts, box if cfg.scene.render_roi else Box(0, h, 0, w))
    mask *= ~occlusion
    part[mask == 0] = -1
    return PersonLayers(albedo, part, mask, box)


def visible_water_px(layers: PersonLayers, st: WorkerState, cfg: Config) -> int:
    """Most person pixels inside the warped water region in any one frame."""
    return int((_warp_frames(layers.mask, st, cfg) > 0.5).sum(axis=(1, 2)).max())


def composite_person(cfg: Config, st: WorkerState, frames: np.ndarray, layers: PersonLayers,
                     rng: np.random.Generator, seed: int, timer: _Timer | None = None) -> np.ndarray:
    """Shade the person (thermal maps drawn from ``rng``), post-process and
    screen-composite onto ``frames`` (T, H, W) float32, 8-bit levels; the
    composite in 8-bit levels, same shape."""
    t, h, w = frames.shape
    eps, temp = thermal_maps(cfg, rng, layers.part, PARTS)
    r, c = layers.box.slices()
    # Shade the ROI only: outside it the foreground is black by definition.
    p = torch.zeros((t, h, w), dtype=torch.float32)
    p[:, r, c] = st.shader(torch.from_numpy(np.ascontiguousarray(layers.albedo[:, :, r, c])),
                           torch.from_numpy(np.ascontiguousarray(eps[:, r, c])),
                           torch.from_numpy(np.ascontiguousarray(temp[:, r, c])),
                           gain_scale=contrast_scale(cfg, rng))
    mask_t = torch.from_numpy(layers.mask)
    if timer is not None:
        timer.lap("shade")
    comp = st.pipeline((p * mask_t)[None], mask_t[None], torch.from_numpy(frames)[None], seed=seed)[0]
    if timer is not None:
        timer.lap("postprocess")
    return comp.numpy()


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
    the warped water region in one frame; ``timings_ms`` milliseconds per
    stage of :data:`TIMED_STAGES`; ``person_geometry`` of the posed person
    (None without one); ``body`` the phenotype, ``lod`` the mesh level of
    detail and ``events`` the motion's event times (seconds from the first
    frame, :data:`FALL_EVENTS` of a fall) when there is a person. The dataset
    sets ``seed`` (the generator's entropy ``[seed, split_id, index]``) and
    ``index``.
    """

    label: int
    kind: str
    background_id: str
    mask: np.ndarray
    tries: int
    visible_px: int
    timings_ms: dict[str, float]
    box: tuple[int, int, int, int] | None = None
    person_geometry: PersonGeometry | None = None
    body: Phenotype | None = None
    lod: str | None = None
    events: dict[str, float] = dataclasses.field(default_factory=dict)
    seed: tuple[int, ...] | None = None
    index: int | None = None
    sensor: SensorParams | None = None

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
        identity when the sensor model is off).
        """
        t = self.mask.shape[0]
        geom = self.person_geometry
        body = dataclasses.asdict(self.body) if self.body is not None else {}
        return {
            "label": int(self.label), "kind": self.kind, "background_id": self.background_id, "mask": self.mask,
            "box": np.array(self.box if self.box is not None else (-1, -1, -1, -1), np.int64),
            "tries": int(self.tries), "visible_px": int(self.visible_px),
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
        }


_BODY_KEYS = tuple(f.name for f in dataclasses.fields(Phenotype))


def _mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(y0, y1, x0, x1) bounds of the nonzero pixels of ``mask`` (T, H, W) over all frames; None if none."""
    nz = np.nonzero(mask.any(axis=0))
    if not len(nz[0]):
        return None
    return int(nz[0].min()), int(nz[0].max()) + 1, int(nz[1].min()), int(nz[1].max()) + 1


def render_sample(cfg: Config, st: WorkerState, rng: np.random.Generator, seed: int, keep_full: bool = False):
    """One clip: ``(clip float32 (T, H_out, W_out) in [0, 1], label, meta)``
    with ``meta`` a :class:`SampleMeta`; with ``keep_full`` also the full
    composite frames (T, H, W), 8-bit levels.

    Label rule: 1 when the person's centre of mass has left the quay in some
    frame (:func:`~thermalsynth_torch.motion.has_left_quay`: beyond the edge
    and below the quay level) and at least ``dataset.min_visible_px`` person
    pixels fall inside the warped water region in some frame; else 0. A fall
    draw that misses either is redrawn, at most ``dataset.max_resample``
    times, from the same generator. The first half of the rule needs only
    the motion, so a fall motion that fails it is redrawn before the body is
    skinned and rendered.
    """
    timer = _Timer()
    mc = cfg.motion
    want_fall = bool(rng.uniform() < mc.fall_ratio)
    bg_index = int(rng.integers(len(st.source)))
    bg = _background(st, cfg, bg_index)
    frames = bg.frames.astype(np.float32)
    t, h, w = frames.shape
    occlusion = st.scene.occlusion_mask if bg.occlusion is None else (bg.occlusion | st.scene.occlusion_mask)
    timer.lap("background")

    person, geom, layers, phen = None, None, None, None
    label, visible_px, tries = 0, 0, 0
    while True:
        tries += 1
        kind = draw_kind(rng, want_fall, mc.fall_kinds, mc.no_fall_kinds, mc.empty_ratio)
        if kind == "empty":
            person, layers = None, None
            break
        if phen is None:
            phen = sample_phenotype(rng)
        motion = draw_motion(cfg, rng, kind, phen)
        if want_fall and tries < cfg.dataset.max_resample and (
                not has_left_quay(motion) or stick_figure_submerged(motion, cfg.scene.drop_m)):
            # Nothing of a fall to see (it never leaves the quay, or is under
            # the surface in every frame): redraw the motion (the body is not
            # to blame) before paying for skinning and rendering.
            timer.lap("motion_and_body")
            continue
        person = pose_person(cfg, st, kind, phen, motion)
        geom = person_geometry(person)
        timer.lap("motion_and_body")
        layers = person_layers(cfg, st, person, occlusion, rng)
        visible_px = 0 if layers is None else visible_water_px(layers, st, cfg)
        if layers is not None:
            timer.lap("render")
        label = int(geom.left_quay and visible_px >= cfg.dataset.min_visible_px)
        if not want_fall or label == 1:
            break
        phen = None  # too small or hidden to see: the next try draws another body too
        if tries >= cfg.dataset.max_resample:
            raise FallNotVisibleError(
                f"no visible fall after {tries} draws (dataset.max_resample): check warp.polygon against "
                "scene.quay_y_range and the camera"
            )
    if layers is not None and layers.mask.any():
        comp_np = composite_person(cfg, st, frames, layers, rng, seed, timer)
        mask = layers.mask
    else:
        comp_np = frames  # nothing of a person in view: the background as it is
        mask = np.zeros((t, h, w), np.float32)
    sensor = None
    if cfg.sensor.enabled:
        # Drawn last, from a generator of its own, so that switching the sensor
        # model on or off leaves every other draw of the sample as it was.
        sensor = SensorParams.sample(np.random.default_rng(int(rng.integers(2**63))), cfg.sensor, t)
    clip = warp_clip(comp_np, st, cfg, sensor)
    timer.lap("warp")
    meta = SampleMeta(label=label, kind="empty" if person is None else person.kind, background_id=bg.clip_id,
                      mask=mask, tries=tries, visible_px=visible_px, timings_ms=timer.ms, person_geometry=geom,
                      sensor=sensor)
    if person is not None:
        meta.body = person.phenotype
        meta.lod = person.lod
        meta.events = dict(person.motion.events)
        meta.box = _mask_box(mask)
    if keep_full:
        return clip, label, meta, comp_np
    return clip, label, meta
