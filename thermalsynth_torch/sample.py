"""One sample, end to end: motion -> bodies -> render -> shade -> post-process -> warp.

:func:`render_sample` is what a dataset worker runs per sample. It takes the
worker's state (scene, background source, body model, shader, pipeline) and
the sample's own generator, so that a sample is a pure function of its seed.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import torch

from .roi import JPEG_ALIGN, Box, align_box
from .shader import MATERIAL_EMISSIVITY
from .warp import water_warp, water_warp_opencv

PAPER_EMISSIVITY = MATERIAL_EMISSIVITY["paper_uniform"]
PAPER_TEMPERATURE_K = 300.5
ROI_MARGIN_PX = 4


class FallNotVisibleError(RuntimeError):
    """A fall sample that stayed invisible in the water region after every retry."""


@dataclasses.dataclass
class Person:
    """What one person contributes to a clip."""

    kind: str
    phenotype: Any
    motion: Any
    lod: str
    vertices_world: list[np.ndarray]  # T x (V, 3)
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


def thermal_maps(cfg, rng: np.random.Generator, part: np.ndarray, parts: tuple[str, ...]):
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


# ------------------------------------------------------------------ geometry


def _transform(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    return (v @ m[:3, :3].T + m[:3, 3]).astype(np.float32)


def _projected_height_px(camera, m: np.ndarray, height_m: float) -> float:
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


def water_box(scene) -> Box:
    p = scene.water_polygon
    h, w = scene.frame_size
    return Box(max(int(np.floor(p[:, 1].min())), 0), min(int(np.ceil(p[:, 1].max())) + 1, h),
               max(int(np.floor(p[:, 0].min())), 0), min(int(np.ceil(p[:, 0].max())) + 1, w))


# ------------------------------------------------------------------ the sample


# The "start" phase of a fall (onset, still on the quay) never has the centre
# of mass off the quay in a 3-frame clip, so the label rule would redraw every
# such draw: the dataset gives it no weight and keeps the mid-air : splash odds
# of motion.MotionParams (0.5 : 0.3).
FALL_PHASE_WEIGHTS = (0.0, 0.5, 0.3)


def _draw_motion(cfg, rng: np.random.Generator, kind: str, phen):
    """The motion of one person ``phen`` (cheap: no skinning yet)."""
    from .motion import MotionParams, sample_motion

    mc = cfg.motion
    params = MotionParams(frame_interval_s=mc.frame_interval_s, drop_m=cfg.scene.drop_m,
                          wall_batter_m=cfg.scene.wall_batter_m, quay_y_range=tuple(cfg.scene.quay_y_range),
                          fall_phase_weights=FALL_PHASE_WEIGHTS)
    return sample_motion(kind, rng, params, cfg.clip.n_frames, phen.height_m)


SUBMERGED_MARGIN_M = 0.25
"""How far (metres) the body surface may reach beyond its stick-figure keypoints
(joint centres; the trunk is ~0.15 m deep, the skull ~0.1 m round the head
point): :func:`stick_figure_submerged` leaves this much headroom."""


def stick_figure_submerged(motion, drop_m: float) -> bool:
    """True when every keypoint of every frame is more than :data:`SUBMERGED_MARGIN_M`
    under the water surface (Z = -``drop_m``): the water hides the whole body,
    so there is nothing to render (tests check the rendered mask is empty)."""
    from .motion import keypoints_world

    if not motion.person_present:
        return False
    return bool(keypoints_world(motion)[:, :, 2].max() < -drop_m - SUBMERGED_MARGIN_M)


def _pose_person(cfg, st, kind: str, phen, motion) -> Person:
    """Skin the body in every frame's pose and place it in the world."""
    from .people import choose_lod

    if cfg.people.lod == "auto":
        px = max(_projected_height_px(st.scene.camera, m, phen.height_m) for m in motion.body_to_world)
        lod = choose_lod(px)
    else:
        lod = cfg.people.lod
    meshes = st.body.posed_meshes(phen, list(motion.poses), lod)
    verts = [_transform(m, bm.vertices) for m, bm in zip(motion.body_to_world, meshes)]
    return Person(kind, phen, motion, lod, verts, meshes[0].faces, meshes[0].face_part)


def occluder_meshes(scene) -> list:
    """The scene's static occluders as render meshes (built once per worker)."""
    from .render import RenderMesh

    return [RenderMesh.solid(m.vertices, m.faces, (0.0, 0.0, 0.0), m.label, m.name) for m in scene.meshes]


def _render_person(st, person: Person, albedo_parts: np.ndarray, box: Box):
    """Render every frame of ``person`` in ``box``; full-frame arrays out."""
    from .render import RenderMesh, get_worker_renderer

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


def _background(st, cfg, index: int):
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


def _warp_frames(frames: np.ndarray, st, cfg) -> np.ndarray:
    wc = cfg.warp
    if wc.backend == "kornia":
        return water_warp(torch.from_numpy(frames), None, wc.height, wc.width, homography=st.homography).numpy()
    return water_warp_opencv(frames, None, wc.height, wc.width, homography=st.homography)


class _Timer:
    """Accumulates wall time per stage, milliseconds (the sample's ``timings_ms``)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.ms[stage] = self.ms.get(stage, 0.0) + (now - self._t) * 1e3
        self._t = now


def _draw_kind(rng: np.random.Generator, mc, want_fall: bool) -> str:
    if want_fall:
        return str(rng.choice(mc.fall_kinds))
    if rng.uniform() < mc.empty_ratio or not mc.no_fall_kinds:
        return "empty"
    return str(rng.choice(mc.no_fall_kinds))


def person_geometry(person: Person) -> dict:
    """Mesh-based geometry per frame: ``com_world`` (T, 3) (vertex mean, metres),
    ``min_z`` (lowest vertex, metres) and ``left_quay`` (some frame's centre of
    mass beyond the edge, X < 0, and below the quay level, Z < 0)."""
    com = np.stack([v.mean(axis=0) for v in person.vertices_world]).astype(np.float64)
    min_z = float(min(v[:, 2].min() for v in person.vertices_world))
    left = bool(((com[:, 0] < 0.0) & (com[:, 2] < 0.0)).any())
    return {"com_world": com, "min_z": min_z, "left_quay": left}


@dataclasses.dataclass
class PersonLayers:
    """A person's rendered layers, full frame ``(T, H, W)``: ``albedo`` (T, 3, H, W)
    in [0, 1], ``part`` ids (-1 off the person), ``mask`` in {0, 1} after the
    near occluders; ``box`` is the aligned region they were rendered in."""

    albedo: np.ndarray
    part: np.ndarray
    mask: np.ndarray
    box: Box


def person_layers(cfg, st, person: Person, occlusion: np.ndarray, rng: np.random.Generator) -> PersonLayers | None:
    """Clothing drawn from ``rng`` and the person rendered in every frame; ``None``
    (and no draw) when the projected box misses the water region, where nothing
    of the person could reach the warped sample. ``occlusion``: bool (H, W)
    near-occluder mask (pixels the person is hidden behind)."""
    from .people import PARTS
    from .render import projected_box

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


def visible_water_px(layers: PersonLayers, st, cfg) -> int:
    """Most person pixels inside the warped water region in any one frame."""
    return int((_warp_frames(layers.mask, st, cfg) > 0.5).sum(axis=(1, 2)).max())


def composite_person(cfg, st, frames: np.ndarray, layers: PersonLayers, rng: np.random.Generator, seed: int,
                     timer: "_Timer | None" = None) -> np.ndarray:
    """Shade the person (thermal maps drawn from ``rng``), post-process and
    screen-composite onto ``frames`` (T, H, W) float32, 8-bit levels; the
    composite in 8-bit levels, same shape."""
    from .people import PARTS

    t, h, w = frames.shape
    eps, temp = thermal_maps(cfg, rng, layers.part, PARTS)
    r, c = layers.box.slices()
    # Shade the ROI only: outside it the foreground is black by definition.
    p = torch.zeros((t, h, w), dtype=torch.float32)
    p[:, r, c] = st.shader(torch.from_numpy(np.ascontiguousarray(layers.albedo[:, :, r, c])),
                           torch.from_numpy(np.ascontiguousarray(eps[:, r, c])),
                           torch.from_numpy(np.ascontiguousarray(temp[:, r, c])))
    mask_t = torch.from_numpy(layers.mask)
    if timer is not None:
        timer.lap("shade")
    comp = st.pipeline((p * mask_t)[None], mask_t[None], torch.from_numpy(frames)[None], seed=seed)[0]
    if timer is not None:
        timer.lap("postprocess")
    return comp.numpy()


def warp_clip(comp: np.ndarray, st, cfg) -> np.ndarray:
    """Composite frames (T, H, W), 8-bit levels -> the sample (T, height, width) float32 in [0, 1]."""
    return (np.clip(_warp_frames(comp, st, cfg), 0.0, 255.0) * np.float32(1.0 / 255.0)).astype(np.float32, copy=False)


def render_sample(cfg, st, rng: np.random.Generator, seed: int, keep_full: bool = False):
    """One clip: ``(clip float32 (T, H_out, W_out) in [0, 1], label, meta)``;
    with ``keep_full`` also the full composite frames (T, H, W), 8-bit levels.

    Label rule: 1 when the person's mesh centre of mass has left the quay in
    some frame (:func:`person_geometry`) and at least ``dataset.min_visible_px``
    person pixels fall inside the warped water region in some frame; else 0.
    A fall draw that misses either is redrawn, at most ``dataset.max_resample``
    times, from the same generator.
    """
    from .motion import has_left_quay
    from .people import sample_phenotype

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
        kind = _draw_kind(rng, mc, want_fall)
        if kind == "empty":
            person, layers = None, None
            break
        if phen is None:
            phen = sample_phenotype(rng)
        motion = _draw_motion(cfg, rng, kind, phen)
        if want_fall and tries < cfg.dataset.max_resample and (
                not has_left_quay(motion) or stick_figure_submerged(motion, cfg.scene.drop_m)):
            # Nothing of a fall to see (the stick figure never leaves the quay,
            # or is under the surface in every frame): redraw the motion (the
            # body is not to blame) before paying for skinning and rendering.
            timer.lap("motion_and_body")
            continue
        person = _pose_person(cfg, st, kind, phen, motion)
        geom = person_geometry(person)
        timer.lap("motion_and_body")
        layers = person_layers(cfg, st, person, occlusion, rng)
        visible_px = 0 if layers is None else visible_water_px(layers, st, cfg)
        if layers is not None:
            timer.lap("render")
        label = int(geom["left_quay"] and visible_px >= cfg.dataset.min_visible_px)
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
    clip = warp_clip(comp_np, st, cfg)
    timer.lap("warp")
    meta = {"label": label, "kind": "empty" if person is None else person.kind, "background_id": bg.clip_id,
            "mask": mask, "box": None, "tries": tries, "visible_px": visible_px, "person_geometry": geom,
            "timings_ms": timer.ms}
    if person is not None:
        meta["body"] = dataclasses.asdict(person.phenotype)
        meta["lod"] = person.lod
        meta["events"] = dict(getattr(person.motion, "events", {}) or {})
        nz = np.nonzero(mask.any(axis=0))
        if len(nz[0]):
            meta["box"] = (int(nz[0].min()), int(nz[0].max()) + 1, int(nz[1].min()), int(nz[1].max()) + 1)
    if keep_full:
        return clip, label, meta, comp_np
    return clip, label, meta
