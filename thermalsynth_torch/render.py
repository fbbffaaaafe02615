"""Per-worker offscreen renderer: exact per-face layers of the person mesh.

One OpenGL context per process (:func:`get_worker_renderer`), created lazily on
the first render inside whichever process renders (DataLoader workers), never
at import or construction. :func:`render_layers` rasterises the person meshes
and the occluders of a scene and returns numpy layers: person albedo, body-part
id, person mask, and the depth of the nearest surface.

How the layers are made exact
-----------------------------
* One pass writes a **face id** per pixel: person face ``k`` (counted over all
  person meshes in order) is drawn in the RGB colour ``k + 1`` (24 bits),
  every occluder face in ``OCCLUDER_ID``, the background is 0. Shading is
  pyrender's unlit ``RenderFlags.FLAT`` program with a white material, so the
  colour buffer holds the vertex colour unchanged; each face has its own three
  vertices (the mesh is unmerged), so no colour is interpolated between faces.
  Albedo and part are then looked up per pixel from the float32 face arrays:
  the albedo is *exactly* the face colour, with no 8-bit quantisation.
* The framebuffer is single-sampled (pyrender's own is 4x MSAA with a linear
  resolve, which blends ids at edges) and dithering is off, so the mask is
  binary and every id is one of the drawn ones (checked on every render).
* A region of interest is rasterised with the full-frame viewport and
  projection and a scissor rectangle: the arithmetic up to each pixel is that
  of the full frame, so an ROI render equals the same window of a full render
  bit for bit (albedo, part, mask and depth). An ROI-sized framebuffer is
  not exact, whether the principal point is shifted by ``(-x0, -y0)``
  (``roi_mode="shift"``) or the viewport is offset (``"offset"``): window
  coordinates round differently, so depth differs at about half the pixels
  (a few depth-buffer steps, up to ~2 cm at 40-70 m) and, where faces
  interpenetrate (depth ties), ~2 % of the pixels show another face; the mask
  agreed in every trial (``benchmarks/render_roi.py``). Those modes are kept
  for that measurement only. Scissoring costs nothing extra: one
  framebuffer of the frame size serves ROIs of every size.
* The mesh buffer is reused: a new pose (same or fewer faces) is written with
  ``glBufferSubData`` into the existing vertex buffer instead of building a
  pyrender.Mesh per call (which re-creates the vertex array and re-uploads:
  8.7 against 4.6 ms per ROI render on llvmpipe with a 27k-face body).

Processes
---------
A GL driver initialised before ``fork`` cannot be used in the child (Mesa's
llvmpipe threads do not survive it and a new context there waits forever; GPU
drivers share the parent's device files). An ``os.register_at_fork`` hook,
installed with the first context, frees this process's contexts before every
fork; children start clean and the parent makes a new context on its next
render (~0.3 s). DataLoader workers whose parent never rendered pay nothing.

Conventions
-----------
* World frame: the project's (quay plane Z = 0, metres). Camera: OpenCV
  (x right, y down, z forward) via :class:`PinholeCamera`; pyrender wants the
  camera-to-world pose of an OpenGL camera (x right, y up, z backward), which
  is the OpenCV one with its y and z axes negated.
* Pixel centres: OpenCV puts them at integer coordinates, OpenGL at
  half-integers. The GL principal point is ``(cx + 0.5, cy + 0.5)``, so layer
  pixel ``[row r, col c]`` samples the ray that ``camera.project`` maps to
  ``(u, v) = (c, r)``: a point projecting to ``(u, v)`` lands in pixel
  ``(round(v), round(u))``.
* Depth is camera z in metres, from a 24-bit depth buffer: resolution
  ``z**2 / (znear * 2**24)`` metres, i.e. 0.5 mm at 20 m and 4 mm at 60 m
  with the default ``znear`` = 0.05 m.
"""
from __future__ import annotations

import dataclasses
import functools
import os
import weakref
from typing import Any, Sequence

import numpy as np

from .camera import PinholeCamera
from .roi import Box

OCCLUDER_ID = 0xFFFFFF
"""Colour id of every occluder face (24-bit white); person ids are 1..OCCLUDER_ID-1."""

MAX_PERSON_FACES = OCCLUDER_ID - 1

_OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Camera axes OpenCV (x right, y down, z forward) -> OpenGL (x right, y up, z backward)."""

_VERTEX_FLOATS = 7
"""pyrender interleaves position (3) and colour (4) floats per vertex when a
primitive has only those two attributes."""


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
              label: int = 0, name: str = "mesh") -> "RenderMesh":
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
    or occluder), 0 where nothing was drawn; ``box`` the frame window rendered.
    """

    albedo: np.ndarray
    part: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    box: Box


# --------------------------------------------------------------------------- projected box


def projected_box(camera: PinholeCamera, vertices_world: np.ndarray, frame_size: tuple[int, int],
                  margin: int = 0, znear: float = 0.05) -> Box | None:
    """Pixel box that holds every pixel the vertices' convex hull can cover.

    ``frame_size`` is (height, width) pixels, ``margin`` pixels added on every
    side after the test for visibility, ``znear`` metres (the renderer's near
    plane). ``None`` when nothing in front of ``znear`` projects into the frame.

    Only the part of the hull in front of the near plane is drawn. When some
    vertices are behind it, that part's corners also include points on the
    plane z = znear, whose camera x (and y) lie within the range of all the
    vertices; projecting that range at z = znear bounds them (conservatively,
    usually out to the frame edge) instead of letting points behind the camera
    wrap around to the other side.
    """
    h, w = frame_size
    if margin < 0:
        raise ValueError(f"projected_box: margin must be >= 0, got {margin}")
    p = np.asarray(vertices_world, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(p).all():
        raise ValueError("projected_box: vertices contain NaN or Inf")
    if len(p) == 0:
        return None
    cam = p @ camera.R.T + camera.t
    z = cam[:, 2]
    front = z >= znear
    if not front.any():
        return None
    K = camera.K
    f = np.array([K[0, 0], K[1, 1]])
    c = np.array([K[0, 2], K[1, 2]])
    uv = cam[front, :2] / z[front, None] * f + c
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    if not front.all():
        near = np.stack([cam[:, :2].min(axis=0), cam[:, :2].max(axis=0)]) / znear * f + c
        lo, hi = np.minimum(lo, near.min(axis=0)), np.maximum(hi, near.max(axis=0))
    # Pixel i covers u in [i - 0.5, i + 0.5) (integer centres, see module doc).
    x0, y0 = np.floor(lo + 0.5)
    x1, y1 = np.floor(hi + 0.5) + 1
    if x1 <= 0 or y1 <= 0 or x0 >= w or y0 >= h:
        return None
    x0, y0 = max(int(x0) - margin, 0), max(int(y0) - margin, 0)
    x1, y1 = min(int(min(x1, w)) + margin, w), min(int(min(y1, h)) + margin, h)
    return Box(y0, y1, x0, x1)


# --------------------------------------------------------------------------- GL side


def _import_pyrender():
    """Import pyrender (and OpenGL) with the EGL platform unless one is chosen.

    PyOpenGL fixes its platform at first import, so this must run before any
    other OpenGL import in the process; it is only called when a context is made.
    """
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import pyrender
    from OpenGL import GL

    return pyrender, GL


@functools.lru_cache(maxsize=None)
def _exact_renderer_class():
    """pyrender.Renderer with a single-sample framebuffer, a settable viewport
    and scissor, and a raw readback of the scissor window (RGBA8, window depth)."""
    pyrender, gl = _import_pyrender()

    class ExactRenderer(pyrender.Renderer):
        def __init__(self, width: int, height: int) -> None:
            super().__init__(width, height)
            self.gl_viewport = (0, 0, width, height)  # x, y, w, h in GL window pixels (y up)
            self.gl_scissor = (0, 0, width, height)

        def _get_camera_matrices(self, scene):
            # The projection follows the GL viewport, not the framebuffer size.
            cam_node = scene.main_camera_node
            P = cam_node.camera.get_projection_matrix(width=self.gl_viewport[2], height=self.gl_viewport[3])
            return np.linalg.inv(scene.get_pose(cam_node)), P

        def _configure_main_framebuffer(self):
            dims = (self.viewport_width, self.viewport_height)
            if self._main_fb is not None and self._main_fb_dims == dims:
                return
            self._delete_main_framebuffer()
            self._main_cb, self._main_db = gl.glGenRenderbuffers(2)
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, self._main_cb)
            gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_RGBA8, *dims)
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, self._main_db)
            gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_DEPTH_COMPONENT24, *dims)
            self._main_fb = gl.glGenFramebuffers(1)
            gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, self._main_fb)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_RENDERBUFFER,
                                         self._main_cb)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_DEPTH_ATTACHMENT, gl.GL_RENDERBUFFER,
                                         self._main_db)
            status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
            if status != gl.GL_FRAMEBUFFER_COMPLETE:
                raise RuntimeError(f"offscreen framebuffer {dims} incomplete (status {status:#x})")
            self._main_fb_dims = dims

        def _delete_main_framebuffer(self):
            if self._main_fb is not None:
                gl.glDeleteFramebuffers(1, [self._main_fb])
            if self._main_cb is not None:
                gl.glDeleteRenderbuffers(2, [self._main_cb, self._main_db])
            self._main_fb = self._main_cb = self._main_db = None
            self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
            self._main_fb_dims = (None, None)

        def _configure_forward_pass_viewport(self, flags):
            self._configure_main_framebuffer()
            gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, self._main_fb)
            gl.glViewport(*self.gl_viewport)
            # glClear honours the scissor too, so only the window is cleared.
            gl.glEnable(gl.GL_SCISSOR_TEST)
            gl.glScissor(*self.gl_scissor)
            gl.glDisable(gl.GL_DITHER)  # ids must be written exactly
            gl.glEnable(gl.GL_DEPTH_TEST)
            gl.glDepthMask(gl.GL_TRUE)
            gl.glDepthFunc(gl.GL_LESS)
            gl.glDepthRange(0.0, 1.0)

        def _read_main_framebuffer(self, scene, flags):
            x, y, w, h = self.gl_scissor
            gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, self._main_fb)
            gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
            rgba = np.frombuffer(gl.glReadPixels(x, y, w, h, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE), np.uint8)
            depth = np.frombuffer(gl.glReadPixels(x, y, w, h, gl.GL_DEPTH_COMPONENT, gl.GL_FLOAT), np.float32)
            gl.glDisable(gl.GL_SCISSOR_TEST)
            # GL rows run bottom-up; the layers run top-down.
            return rgba.reshape(h, w, 4)[::-1], depth.reshape(h, w)[::-1]

    return ExactRenderer


_LIVE_CONTEXTS: "weakref.WeakSet[_GLContext]" = weakref.WeakSet()
"""Contexts alive in this process, for the fork hook (part of the per-worker renderer)."""

_FORK_HOOK = {"pid": None}


def _release_all_before_fork() -> None:
    """os.register_at_fork(before=...): free this process's contexts and EGL displays.

    A child cannot use a GL driver initialised in its parent: Mesa's llvmpipe
    threads do not survive fork (a new context in the child waits for them
    forever) and GPU drivers share the parent's device files. Tearing the
    driver state down before the fork lets the child start clean; the parent
    makes a new context on its next render.
    """
    pid = os.getpid()
    displays = []
    for ctx in list(_LIVE_CONTEXTS):
        if ctx.pid != pid or ctx.osr is None:
            continue
        displays.append(getattr(ctx.osr._platform, "_egl_display", None))
        try:
            ctx.release()
        except Exception:  # a fork hook must not raise; the child disarms what is left
            pass
    # All contexts first, then the displays they share: eglTerminate frees the
    # driver's screen and joins its threads (a no-op on a terminated display).
    for display in displays:
        if display is None:
            continue
        try:
            from OpenGL import EGL

            EGL.eglTerminate(display)
        except Exception:
            pass


def _ensure_fork_hook() -> None:
    if _FORK_HOOK["pid"] is None:  # handlers are inherited by children, so once per tree
        os.register_at_fork(before=_release_all_before_fork)
        _FORK_HOOK["pid"] = os.getpid()


class _GLContext:
    """The GL state of one process: an OffscreenRenderer (EGL context) with the
    exact renderer inside, a scene with one camera and one mesh node, and the
    reusable vertex buffer of that mesh."""

    def __init__(self, width: int, height: int) -> None:
        pyrender, _ = _import_pyrender()
        _ensure_fork_hook()
        self.pid = os.getpid()
        self.osr = pyrender.OffscreenRenderer(width, height)
        # OffscreenRenderer made its context current and a plain Renderer that
        # owns no GL object yet; swap in the exact one.
        self.osr._renderer = _exact_renderer_class()(width, height)
        if hasattr(self.osr._platform, "_egl_display"):
            # pyrender's EGL delete calls eglTerminate, which kills every other
            # context of the process on the same display (all share one).
            self.osr._platform.delete_context = functools.partial(_destroy_egl_context, self.osr._platform)
        self.scene = pyrender.Scene(bg_color=(0.0, 0.0, 0.0, 0.0), ambient_light=(0.0, 0.0, 0.0))
        self.camera = pyrender.IntrinsicsCamera(1.0, 1.0, 0.0, 0.0)
        self.cam_node = self.scene.add(self.camera, pose=np.eye(4))
        self.material = pyrender.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0),
                                                           doubleSided=True, alphaMode="OPAQUE")
        self.mesh_node = None
        self.primitive = None
        self.vertex_data: np.ndarray | None = None  # (capacity, 7) float32, interleaved like pyrender
        self.layout: tuple[int, int] | None = None  # (person faces, occluder faces) coloured in vertex_data
        self.flat = pyrender.RenderFlags.FLAT
        _LIVE_CONTEXTS.add(self)

    # -- geometry

    def upload(self, positions: np.ndarray, n_person_faces: int) -> None:
        """Put the unmerged triangle ``positions`` (3F, 3) float32 world metres in
        the mesh buffer; the first ``n_person_faces`` faces are person faces.

        A buffer with room is updated in place (glBufferSubData); only a larger
        mesh creates a new pyrender primitive, which uploads on the next render.
        """
        n = len(positions)
        layout = (n_person_faces, n // 3 - n_person_faces)
        # A primitive not yet in the context (no render since it was made) has
        # its data in pyrender's own copies: replace it rather than patch it.
        in_context = self.primitive is not None and self.primitive._vaid is not None
        if in_context and n <= len(self.vertex_data):
            data = self.vertex_data
            data[:n, :3] = positions
            if layout != self.layout:
                data[:n, 3:] = _id_colours(*layout)
            self._sub_data(data[:n])
            self.primitive.positions = positions  # sets the draw count (n vertices)
        else:
            data = np.empty((n, _VERTEX_FLOATS), np.float32)
            data[:, :3] = positions
            data[:, 3:] = _id_colours(*layout)
            self._new_mesh(data)
        self.layout = layout

    def _new_mesh(self, data: np.ndarray) -> None:
        pyrender, _ = _import_pyrender()
        if self.mesh_node is not None:
            self.scene.remove_node(self.mesh_node)  # its buffers are freed on the next render
        self.primitive = pyrender.Primitive(positions=data[:, :3], color_0=data[:, 3:], material=self.material,
                                            mode=pyrender.constants.GLTF.TRIANGLES)
        self.mesh_node = self.scene.add(pyrender.Mesh([self.primitive]))
        self.vertex_data = data

    def _sub_data(self, rows: np.ndarray) -> None:
        _, gl = _import_pyrender()
        self.osr._platform.make_current()
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, self.primitive._buffers[0])
        gl.glBufferSubData(gl.GL_ARRAY_BUFFER, 0, rows.nbytes, rows)
        gl.glBindBuffer(gl.GL_ARRAY_BUFFER, 0)

    # -- one render

    def draw(self, camera: PinholeCamera, window: Box, znear: float, zfar: float,
             roi_mode: str) -> tuple[np.ndarray, np.ndarray]:
        """Rasterise the current mesh; RGBA8 (h, w, 4) and window depth in [0, 1] (h, w)."""
        H, W = camera.height, camera.width
        K = camera.K
        # +0.5: OpenCV pixel centres are integers, GL's are half-integers.
        cx, cy = K[0, 2] + 0.5, K[1, 2] + 0.5
        r = self.osr._renderer
        gl_y0 = H - window.y1  # GL window rows count from the bottom
        if roi_mode == "scissor":
            fb = (W, H)
            r.gl_viewport = (0, 0, W, H)
            r.gl_scissor = (window.x0, gl_y0, window.width, window.height)
        elif roi_mode == "shift":
            fb = (window.width, window.height)
            cx, cy = cx - window.x0, cy - window.y0
            r.gl_viewport = r.gl_scissor = (0, 0, *fb)
        elif roi_mode == "offset":
            fb = (window.width, window.height)
            r.gl_viewport = (-window.x0, -gl_y0, W, H)
            r.gl_scissor = (0, 0, *fb)
        else:
            raise ValueError(f"unknown roi_mode {roi_mode!r}")
        self.osr.viewport_width, self.osr.viewport_height = fb
        c = self.camera
        c.fx, c.fy, c.cx, c.cy, c.znear, c.zfar = K[0, 0], K[1, 1], cx, cy, znear, zfar
        self.scene.set_pose(self.cam_node, _opengl_camera_pose(camera))
        return self.osr.render(self.scene, flags=self.flat)

    # -- lifetime

    def release(self) -> None:
        """Free the context in the process that made it; elsewhere only forget it."""
        osr, self.osr = self.osr, None
        if osr is None:
            return
        if os.getpid() == self.pid:
            osr.delete()
        else:
            _disarm(osr)


def _destroy_egl_context(platform: Any) -> None:
    """Destroy only this EGL context; the display stays initialised until exit."""
    from OpenGL import EGL

    if platform._egl_display is not None and platform._egl_context is not None:
        EGL.eglMakeCurrent(platform._egl_display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
        EGL.eglDestroyContext(platform._egl_display, platform._egl_context)
    platform._egl_context = None
    platform._egl_display = None


def _disarm(osr: Any) -> None:
    """Make a context inherited through fork inert without calling GL: its ids
    belong to the parent and, in the child's own context, would name the
    child's objects. pyrender's __del__ methods then fail quietly."""
    if getattr(osr, "_renderer", None) is not None:
        osr._renderer.delete = lambda: None
    osr._platform = None
    osr._renderer = None


def _release_context(holder: dict) -> None:
    ctx = holder.pop("ctx", None)
    if ctx is not None:
        ctx.release()


def _opengl_camera_pose(camera: PinholeCamera) -> np.ndarray:
    """Camera-to-world 4x4 pose of the OpenGL camera (x right, y up, z back)."""
    R, t = camera.R, camera.t
    pose = np.eye(4)
    pose[:3, :3] = R.T
    pose[:3, 3] = -R.T @ t
    return pose @ _OPENGL_FROM_OPENCV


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
        self._holder: dict[str, _GLContext] = {}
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

    def _context(self, width: int, height: int) -> _GLContext:
        ctx = self._holder.get("ctx")
        if ctx is not None and (ctx.pid != os.getpid() or ctx.osr is None):
            ctx.release()  # inherited through a fork, or freed before one: never reuse
            ctx = None
        if ctx is None:
            ctx = _GLContext(width, height)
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
                      zfar: float = 5000.0, *, roi_mode: str = "scissor") -> RenderLayers:
        """Render the person ``meshes`` behind/in front of ``occluders``.

        ``roi`` (frame pixels) restricts rasterisation and the layers to that
        window; the result equals the same window of a full-frame render.
        ``znear``/``zfar`` are the clip planes in metres. ``roi_mode`` other than
        "scissor" is for measurements only (see the module doc).
        """
        if roi_mode not in ("scissor", "shift", "offset"):
            raise ValueError(f"roi_mode must be 'scissor', 'shift' or 'offset', got {roi_mode!r}")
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
        if n_person + sum(m.num_faces for m in occluders) == 0:
            return _empty_layers(box)

        ctx = self._context(camera.width, camera.height)
        ctx.upload(_unmerged_positions(meshes + occluders), n_person)
        rgba, window_depth = ctx.draw(camera, box, znear, zfar, roi_mode)
        return _layers_from_ids(_decode_ids(rgba), window_depth, meshes, n_person, box, znear, zfar)


def _unmerged_positions(meshes: Sequence[RenderMesh]) -> np.ndarray:
    """(3 F_total, 3) float32: each face's own three vertices, meshes in order."""
    # np.take is ~6x faster than fancy indexing here.
    return np.concatenate([np.take(m.vertices, m.faces.ravel(), axis=0) for m in meshes], axis=0)


def _empty_layers(box: Box) -> RenderLayers:
    h, w = box.height, box.width
    return RenderLayers(np.zeros((3, h, w), np.float32), np.full((h, w), -1, np.int16),
                        np.zeros((h, w), np.float32), np.zeros((h, w), np.float32), box)


def _layers_from_ids(ids: np.ndarray, window_depth: np.ndarray, meshes: Sequence[RenderMesh], n_person: int,
                     box: Box, znear: float, zfar: float) -> RenderLayers:
    unexpected = (ids > n_person) & (ids != OCCLUDER_ID)
    if unexpected.any():
        # A driver that blends or rounds colours would land here.
        raise RuntimeError(f"renderer wrote {int(unexpected.sum())} pixels with ids outside the drawn ones "
                           f"(e.g. {int(ids[unexpected][0]):#08x}); colour ids are not exact on this GL")
    person = (ids >= 1) & (ids <= n_person)
    face = ids[person] - 1
    layers = _empty_layers(box)
    if meshes:
        albedo = np.concatenate([m.face_albedo for m in meshes])
        labels = np.concatenate([m.face_label for m in meshes])
        layers.albedo[:, person] = albedo[face].T
        layers.part[person] = labels[face]
    layers.mask[person] = 1.0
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


def context_created_in(pid: int | None = None) -> bool:
    """True when a live GL context made in process ``pid`` (default: this one)
    by any :class:`WorkerRenderer` exists in this process (no side effect).

    In a forked child, a context of the parent's pid would mean one survived
    the fork; the at-fork hook frees them, so this is False there.
    """
    pid = os.getpid() if pid is None else pid
    return any(ctx.pid == pid and ctx.osr is not None for ctx in list(_LIVE_CONTEXTS))


def render_layers(camera: PinholeCamera, meshes: Sequence[RenderMesh], occluders: Sequence[RenderMesh] = (),
                  roi: Box | None = None, znear: float = 0.05, zfar: float = 5000.0) -> RenderLayers:
    """:meth:`WorkerRenderer.render_layers` on this process's renderer."""
    return get_worker_renderer().render_layers(camera, meshes, occluders, roi, znear, zfar)


__all__ = ["OCCLUDER_ID", "RenderLayers", "RenderMesh", "WorkerRenderer", "context_created_in",
           "get_worker_renderer", "has_worker_context", "projected_box", "render_layers"]
