"""Per-worker offscreen renderer: exact per-face layers of the person mesh.

One OpenGL context per process (:func:`get_worker_renderer`), created lazily on
the first render inside whichever process renders (DataLoader workers), never
at import or construction. :func:`render_layers` rasterises the person meshes
and the occluders of a scene and returns numpy layers: person albedo, body-part
id, person mask, and the depth of the nearest surface. The GL context itself,
its fork safety and everything that touches pyrender's internals live in
:mod:`~thermalsynth_torch.gl_context`.

How the layers are made exact
-----------------------------
* One pass writes a **face id** per pixel: person face ``k`` (counted over all
  person meshes in order) is drawn in the RGB colour ``k + 1`` (24 bits),
  every occluder face in ``OCCLUDER_ID``, the background is 0. Shading is
  unlit with a white material, so the colour buffer holds the vertex colour
  unchanged; each face has its own three vertices (the mesh is unmerged), so
  no colour is interpolated between faces. Albedo and part are then looked up
  per pixel from the float32 face arrays: the albedo is *exactly* the face
  colour, with no 8-bit quantisation.
* The framebuffer is single-sampled and dithering is off, so the mask is
  binary and every id is one of the drawn ones (checked on every render).
* A region of interest is rasterised with the full-frame viewport and
  projection and a scissor rectangle: the arithmetic up to each pixel is that
  of the full frame, so an ROI render equals the same window of a full render
  bit for bit (albedo, part, mask and depth). An ROI-sized framebuffer would
  not be exact (window coordinates round differently; measured in
  ``benchmarks/render_roi.py``). Scissoring costs nothing extra: one
  framebuffer of the frame size serves ROIs of every size.

Conventions
-----------
* World frame: the project's (quay plane Z = 0, metres). Camera: OpenCV
  (x right, y down, z forward) via :class:`PinholeCamera`.
* Pixel centres at integer coordinates (OpenCV): layer pixel ``[row r, col
  c]`` samples the ray that ``camera.project`` maps to ``(u, v) = (c, r)``, so
  a point projecting to ``(u, v)`` lands in pixel ``(round(v), round(u))``.
* Depth is camera z in metres, from a 24-bit depth buffer: resolution
  ``z**2 / (znear * 2**24)`` metres, i.e. 0.5 mm at 20 m and 4 mm at 60 m
  with the default ``znear`` = 0.05 m.
"""
from __future__ import annotations

import dataclasses
import functools
import os
import weakref
from collections.abc import Sequence
from typing import Any

import numpy as np

from .camera import PinholeCamera
from .gl_context import GLContext
from .roi import Box

OCCLUDER_ID = 0xFFFFFF
"""Colour id of every occluder face (24-bit white); person ids are 1..OCCLUDER_ID-1."""

MAX_PERSON_FACES = OCCLUDER_ID - 1


# --------------------------------------------------------------------------- inputs and outputs


@dataclasses.dataclass(frozen=True, eq=False)
class RenderMesh:
    """A triangle mesh with one flat colour and one class label per face.

    ``vertices`` (V, 3) float32, world metres; ``faces`` (F, 3) int32 indices
    into ``vertices``; ``face_albedo`` (F, 3) float32 RGB in [0, 1];
    ``face_label`` (F,) int16 (e.g. body part 0..7). Arrays are converted to
    these dtypes and validated on construction; ``name`` appears in errors.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_albedo: np.ndarray
    face_label: np.ndarray
    name: str = "mesh"

    def __post_init__(self) -> None:
        set_ = functools.partial(object.__setattr__, self)
        set_("vertices", _checked_vertices(self.vertices, self.name))
        set_("faces", _checked_faces(self.faces, len(self.vertices), self.name))
        set_("face_albedo", _checked_albedo(self.face_albedo, len(self.faces), self.name))
        set_("face_label", _checked_labels(self.face_label, len(self.faces), self.name))

    @property
    def num_faces(self) -> int:
        return len(self.faces)

    @classmethod
    def solid(cls, vertices: np.ndarray, faces: np.ndarray, albedo: Sequence[float] = (1.0, 1.0, 1.0),
              label: int = 0, name: str = "mesh") -> RenderMesh:
        """A mesh with one albedo (RGB in [0, 1]) and one label on every face."""
        f = np.asarray(faces)
        n = len(f) if f.ndim == 2 else 0
        return cls(vertices, faces, np.tile(np.asarray(albedo, dtype=np.float32), (n, 1)),
                   np.full(n, label, dtype=np.int64), name)


def _checked_vertices(v: Any, name: str) -> np.ndarray:
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported below as non-finite
        v = np.ascontiguousarray(v, dtype=np.float32)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"RenderMesh {name!r}: vertices must be (V, 3), got {v.shape}")
    if v.size and not (np.isfinite(v.min()) and np.isfinite(v.max())):  # min/max propagate NaN and Inf
        bad = ~np.isfinite(v).all(axis=1)
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"RenderMesh {name!r}: vertex {i} is not finite as float32 ({v[i].tolist()}); "
                         f"{int(bad.sum())} bad vertices")
    return v


def _checked_faces(f: Any, n_vertices: int, name: str) -> np.ndarray:
    f = np.asarray(f)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"RenderMesh {name!r}: faces must be (F, 3), got {f.shape}")
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"RenderMesh {name!r}: faces must be integers, got {f.dtype}")
    if f.size and (f.min() < 0 or f.max() >= n_vertices):
        out = (f < 0) | (f >= n_vertices)
        if out.any():
            i, j = map(int, np.argwhere(out)[0])
            raise ValueError(f"RenderMesh {name!r}: faces[{i}, {j}] = {int(f[i, j])} is out of range "
                             f"[0, {n_vertices}) ({int(out.sum())} bad indices)")
    return np.ascontiguousarray(f, dtype=np.int32)


def _checked_albedo(a: Any, n_faces: int, name: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float32)
    if a.shape != (n_faces, 3):
        raise ValueError(f"RenderMesh {name!r}: face_albedo must be ({n_faces}, 3), got {a.shape}")
    if a.size and not (a.min() >= 0.0 and a.max() <= 1.0):  # NaN fails both
        bad = ~((a >= 0.0) & (a <= 1.0)).all(axis=1)
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"RenderMesh {name!r}: face_albedo[{i}] = {a[i].tolist()} is outside [0, 1]")
    return a


def _checked_labels(lab: Any, n_faces: int, name: str) -> np.ndarray:
    lab = np.asarray(lab)
    if lab.shape != (n_faces,):
        raise ValueError(f"RenderMesh {name!r}: face_label must be ({n_faces},), got {lab.shape}")
    if lab.size and not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(f"RenderMesh {name!r}: face_label must be integers, got {lab.dtype}")
    info = np.iinfo(np.int16)
    if lab.size and (lab.min() < info.min or lab.max() > info.max):
        raise ValueError(f"RenderMesh {name!r}: face_label outside int16 range")
    return np.ascontiguousarray(lab, dtype=np.int16)


@dataclasses.dataclass
class RenderLayers:
    """Layers of one render over ``box`` (h = box.height, w = box.width pixels).

    ``albedo`` (3, h, w) float32 RGB in [0, 1] of the visible person surface,
    0 elsewhere; ``part`` (h, w) int16 face label of the visible person
    surface, -1 where none; ``mask`` (h, w) float32 in {0, 1}, visible person;
    ``depth`` (h, w) float32 camera z in metres of the nearest surface (person
    or occluder), 0 where nothing was drawn (None when not asked for: the
    generator never reads it); ``box`` the frame window rendered.
    """

    albedo: np.ndarray
    part: np.ndarray
    mask: np.ndarray
    depth: np.ndarray | None
    box: Box


# --------------------------------------------------------------------------- ids and depth


@functools.lru_cache(maxsize=8)
def _id_colours(n_person: int, n_occluder: int) -> np.ndarray:
    """Per-vertex RGBA of the unmerged mesh, (3 (n_person + n_occluder), 4) float32:
    person face k -> colour id k + 1, occluder faces -> OCCLUDER_ID."""
    ids = np.concatenate([np.arange(1, n_person + 1, dtype=np.int64), np.full(n_occluder, OCCLUDER_ID)])
    rgb = np.stack([ids & 0xFF, (ids >> 8) & 0xFF, (ids >> 16) & 0xFF], axis=1).astype(np.float32) / 255.0
    rgba = np.concatenate([rgb, np.ones((len(ids), 1), np.float32)], axis=1)
    out = np.repeat(rgba, 3, axis=0)
    out.flags.writeable = False
    return out


def _decode_ids(rgba: np.ndarray) -> np.ndarray:
    """RGBA8 (h, w, 4) -> colour id (h, w) int32 (R | G << 8 | B << 16)."""
    # Reading the 4 bytes as one little-endian word is 3x faster than shifting channels.
    word = np.ascontiguousarray(rgba).view("<u4")[..., 0]
    return (word & 0xFFFFFF).astype(np.int32)


def _linear_depth(window_depth: np.ndarray, znear: float, zfar: float) -> np.ndarray:
    """GL window depth in [0, 1] -> camera z, metres (0 where cleared, i.e. 1.0).

    z = n f / (f - d (f - n)) for glDepthRange(0, 1); in float64 because the
    denominator cancels (about 12 out of 5000 at 40 m with the defaults).
    """
    out = np.zeros(window_depth.shape, np.float32)
    hit = window_depth < 1.0
    d = window_depth[hit].astype(np.float64)
    out[hit] = znear * zfar / (zfar - d * (zfar - znear))
    return out


# --------------------------------------------------------------------------- the renderer


class WorkerRenderer:
    """Renders :class:`RenderLayers` in this process with a lazily made GL context.

    Construction touches no GL. The first render creates the context (EGL by
    default: ``PYOPENGL_PLATFORM`` is set to ``egl`` unless already set) and
    records the pid; a render in another pid (after a fork) abandons the
    inherited context without touching it and makes a fresh one. The context
    is freed by :meth:`close`, when the renderer is garbage-collected, or at
    interpreter exit (``weakref.finalize``). DataLoader workers leave through
    ``os._exit``, where the driver frees the context with the process.

    One framebuffer of the frame size serves every ROI (see the module doc),
    so ROIs of any size reuse it; a camera of another frame size resizes it.
    """

    def __init__(self) -> None:
        self._holder: dict[str, GLContext] = {}
        self._finalizer: weakref.finalize | None = None

    def __reduce__(self):
        # A context cannot travel: a pickled renderer (e.g. inside a dataset sent
        # to spawned workers) arrives as a fresh one.
        return (WorkerRenderer, ())

    @property
    def has_context(self) -> bool:
        """True when this process holds a live GL context made by this renderer."""
        ctx = self._holder.get("ctx")
        return ctx is not None and ctx.osr is not None and ctx.pid == os.getpid()

    @property
    def context_pid(self) -> int | None:
        """Pid of the process that made the live context (None when there is none)."""
        ctx = self._holder.get("ctx")
        return None if ctx is None or ctx.osr is None else ctx.pid

    def _context(self, width: int, height: int) -> GLContext:
        ctx = self._holder.get("ctx")
        if ctx is not None and (ctx.pid != os.getpid() or ctx.osr is None):
            ctx.release()  # inherited through a fork, or freed before one: never reuse
            ctx = None
        if ctx is None:
            ctx = GLContext(width, height)
            self._holder["ctx"] = ctx
            if self._finalizer is None or not self._finalizer.alive:
                # The callback holds the dict, not self, so self can be collected.
                self._finalizer = weakref.finalize(self, _release_context, self._holder)
        return ctx

    def close(self) -> None:
        """Free the GL context (a later render makes a new one)."""
        if self._finalizer is not None:
            self._finalizer()  # runs _release_context once
            self._finalizer = None
        _release_context(self._holder)

    def render_layers(self, camera: PinholeCamera, meshes: Sequence[RenderMesh],
                      occluders: Sequence[RenderMesh] = (), roi: Box | None = None, znear: float = 0.05,
                      zfar: float = 5000.0, depth: bool = True) -> RenderLayers:
        """Render the person ``meshes`` behind/in front of ``occluders``.

        ``roi`` (frame pixels) restricts rasterisation and the layers to that
        window; the result equals the same window of a full-frame render.
        ``znear``/``zfar`` are the clip planes in metres. ``depth`` False
        leaves the layers' depth None and skips its readback (the ids, and so
        albedo, part and mask, are the same).
        """
        meshes, occluders = list(meshes), list(occluders)
        for m in meshes + occluders:
            if not isinstance(m, RenderMesh):
                raise TypeError(f"expected RenderMesh, got {type(m).__name__}")
        if not 0.0 < znear < zfar:
            raise ValueError(f"need 0 < znear < zfar, got znear={znear}, zfar={zfar}")
        frame = (camera.height, camera.width)
        box = Box.full(frame) if roi is None else roi
        if box.y1 > frame[0] or box.x1 > frame[1]:
            raise ValueError(f"roi {box} exceeds the {frame[1]}x{frame[0]} frame")
        n_person = sum(m.num_faces for m in meshes)
        if n_person > MAX_PERSON_FACES:
            raise ValueError(f"{n_person} person faces exceed the 24-bit id space ({MAX_PERSON_FACES})")
        n_occluder = sum(m.num_faces for m in occluders)
        if n_person + n_occluder == 0:
            return _empty_layers(box, depth)

        ctx = self._context(camera.width, camera.height)
        ctx.upload(_unmerged_positions(meshes + occluders), _id_colours(n_person, n_occluder))
        rgba, window_depth = ctx.draw(camera, box, znear, zfar, depth)
        return _layers_from_ids(_decode_ids(rgba), window_depth, meshes, n_person, box, znear, zfar)


def _release_context(holder: dict) -> None:
    ctx = holder.pop("ctx", None)
    if ctx is not None:
        ctx.release()


def _unmerged_positions(meshes: Sequence[RenderMesh]) -> np.ndarray:
    """(3 F_total, 3) float32: each face's own three vertices, meshes in order."""
    # np.take is ~6x faster than fancy indexing here.
    return np.concatenate([np.take(m.vertices, m.faces.ravel(), axis=0) for m in meshes], axis=0)


def _empty_layers(box: Box, depth: bool = True) -> RenderLayers:
    h, w = box.height, box.width
    return RenderLayers(np.zeros((3, h, w), np.float32), np.full((h, w), -1, np.int16),
                        np.zeros((h, w), np.float32), np.zeros((h, w), np.float32) if depth else None, box)


def _layers_from_ids(ids: np.ndarray, window_depth: np.ndarray | None, meshes: Sequence[RenderMesh], n_person: int,
                     box: Box, znear: float, zfar: float) -> RenderLayers:
    unexpected = (ids > n_person) & (ids != OCCLUDER_ID)
    if unexpected.any():
        # A driver that blends or rounds colours would land here.
        raise RuntimeError(f"renderer wrote {int(unexpected.sum())} pixels with ids outside the drawn ones "
                           f"(e.g. {int(ids[unexpected][0]):#08x}); colour ids are not exact on this GL")
    person = (ids >= 1) & (ids <= n_person)
    face = ids[person] - 1
    layers = _empty_layers(box, depth=False)
    if meshes:
        albedo = np.concatenate([m.face_albedo for m in meshes])
        labels = np.concatenate([m.face_label for m in meshes])
        layers.albedo[:, person] = albedo[face].T
        layers.part[person] = labels[face]
    layers.mask[person] = 1.0
    if window_depth is not None:
        layers.depth = _linear_depth(window_depth, znear, zfar)
    return layers


# --------------------------------------------------------------------------- per-process instance

_WORKER: tuple[int, WorkerRenderer] | None = None
"""(pid, renderer): the one piece of global state, the renderer of this process."""


def get_worker_renderer() -> WorkerRenderer:
    """The renderer of the calling process (a new one after a fork)."""
    global _WORKER
    pid = os.getpid()
    if _WORKER is None or _WORKER[0] != pid:
        _WORKER = (pid, WorkerRenderer())
    return _WORKER[1]


def has_worker_context() -> bool:
    """True when this process's worker renderer holds a GL context (no side effect)."""
    return _WORKER is not None and _WORKER[0] == os.getpid() and _WORKER[1].has_context


def render_layers(camera: PinholeCamera, meshes: Sequence[RenderMesh], occluders: Sequence[RenderMesh] = (),
                  roi: Box | None = None, znear: float = 0.05, zfar: float = 5000.0,
                  depth: bool = True) -> RenderLayers:
    """:meth:`WorkerRenderer.render_layers` on this process's renderer."""
    return get_worker_renderer().render_layers(camera, meshes, occluders, roi, znear, zfar, depth)


__all__ = ["OCCLUDER_ID", "RenderLayers", "RenderMesh", "WorkerRenderer", "get_worker_renderer",
           "has_worker_context", "render_layers"]
