"""Several people in one clip, drawn in one pass, and their reflections on the water.

Hard negatives of the no-fall class (and busier falls): bystanders on the
quay (``people.bystander_ratio``) are rendered together with the clip's main
person in one pass per frame, each person's part ids offset by
``k * len(PARTS)`` so that the shading can tell them apart
(:func:`person_index`). With ``people.reflections`` every person above the
water also shows mirrored in it: the body mirrored about the water plane
``Z = -drop`` is rendered with the quay as occluder but without the water
plane (the mirror image lies under it), then shaded with a fraction
``people.water_reflectance`` of the person's contrast over the scene and
smeared by the waves (:func:`wave_smear`).
"""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from .camera import projected_box
from .people import PARTS
from .render import RenderMesh, get_worker_renderer
from .roi import JPEG_ALIGN, Box, align_box, union_of

N_PARTS = len(PARTS)


def person_index(part: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(who, local)`` of offset part ids: the person index (-1 off every
    person) and the part id within that person's body (-1 off)."""
    on = part >= 0
    return np.where(on, part // N_PARTS, -1), np.where(on, part % N_PARTS, -1)


def people_box(camera, frame_size: tuple[int, int], vertex_lists: Sequence[Sequence[np.ndarray]],
               margin_px: int) -> Box | None:
    """The JPEG-aligned box of every projected vertex of every person and frame, or None."""
    box = union_of([projected_box(camera, v, frame_size, margin_px) for vs in vertex_lists for v in vs])
    return None if box is None else align_box(box, frame_size, JPEG_ALIGN)


def render_people(st, frames_meshes: Sequence[Sequence[RenderMesh]], box: Box,
                  occluders: Sequence[RenderMesh]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render frame ``t``'s meshes ``frames_meshes[t]`` in one pass each inside
    ``box``; full-frame ``albedo`` (T, 3, H, W) in [0, 1], ``part`` (T, H, W)
    int16 (-1 off), ``mask`` (T, H, W) float32 in {0, 1}."""
    rend = get_worker_renderer()
    h, w = st.scene.frame_size
    t = len(frames_meshes)
    albedo = np.zeros((t, 3, h, w), np.float32)
    part = np.full((t, h, w), -1, np.int16)
    mask = np.zeros((t, h, w), np.float32)
    r, c = box.slices()
    for i, meshes in enumerate(frames_meshes):
        if not meshes:
            continue
        lay = rend.render_layers(st.scene.camera, list(meshes), occluders, roi=box, depth=False)  # ids only
        albedo[i][:, r, c] = lay.albedo
        part[i][r, c] = lay.part
        mask[i][r, c] = lay.mask
    return albedo, part, mask


def person_meshes(vertices_world: Sequence[np.ndarray], faces: np.ndarray, face_part: np.ndarray,
                  albedo_parts: np.ndarray, index: int, name: str) -> list[RenderMesh]:
    """One render mesh per frame of person ``index``: its parts' albedo, its
    part ids offset by ``index * len(PARTS)``."""
    fp = face_part.astype(np.int64)
    labels = (fp + index * N_PARTS).astype(np.int16)
    face_albedo = albedo_parts[fp]
    return [RenderMesh(v, faces, face_albedo, labels, name=f"{name} frame {i}") for i, v in enumerate(vertices_world)]


def mirror_on_water(vertices: np.ndarray, drop_m: float) -> np.ndarray | None:
    """The body mirrored about the water plane ``Z = -drop_m`` (metres), or None
    when part of it is under the surface (a body in the water: its mirror
    image would stand above the water, not in it)."""
    if float(vertices[:, 2].min()) < -drop_m:
        return None
    out = vertices.copy()
    out[:, 2] = -2.0 * drop_m - out[:, 2]
    return out


def reflection_occluders(occluders: Sequence[RenderMesh]) -> list[RenderMesh]:
    """The scene's occluders without the water plane (the mirror images lie under it)."""
    return [m for m in occluders if not m.name.startswith("water")]


def wave_smear(delta: np.ndarray, rng: np.random.Generator, frame_interval_s: float) -> np.ndarray:
    """A reflection broken up by the waves: each row shifted sideways by a
    travelling sine (amplitude 0.3-1.5 px, wavelength 3-9 rows, 0.5-2 Hz),
    then blurred more across than along the waves (sigma 0.5-1.0 px across,
    1.0-2.5 px down); ``delta`` (T, h, w) float32, 8-bit levels."""
    amp, lam, hz = rng.uniform(0.3, 1.5), rng.uniform(3.0, 9.0), rng.uniform(0.5, 2.0)
    sx, sy = rng.uniform(0.5, 1.0), rng.uniform(1.0, 2.5)
    phase0 = rng.uniform(0.0, 2.0 * np.pi)
    t, h, w = delta.shape
    out = np.empty_like(delta)
    xs = np.arange(w, dtype=np.float32)
    for i in range(t):
        shift = amp * np.sin(2.0 * np.pi * np.arange(h) / lam + phase0 + 2.0 * np.pi * hz * i * frame_interval_s)
        map_x = (xs[None, :] - shift[:, None]).astype(np.float32)
        map_y = np.repeat(np.arange(h, dtype=np.float32)[:, None], w, axis=1)
        warped = cv2.remap(delta[i], map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        out[i] = cv2.GaussianBlur(warped, (0, 0), sigmaX=sx, sigmaY=sy)
    return out


__all__ = ["N_PARTS", "mirror_on_water", "people_box", "person_index", "person_meshes", "reflection_occluders",
           "render_people", "wave_smear"]
