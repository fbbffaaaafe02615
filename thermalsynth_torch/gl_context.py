"""One process's offscreen GL context on pyrender, patched to rasterise exact colours.

This is the only module that touches pyrender's private names (its
renderer's framebuffer and camera hooks, the EGL platform's handles). What it
offers :mod:`~thermalsynth_torch.render`: a :class:`GLContext` that holds an
unmerged triangle mesh with per-vertex RGBA colours, rasterises it through a
:class:`~thermalsynth_torch.camera.PinholeCamera` into a window of the frame,
and reads back the window's RGBA8 colours and GL window depth.

How pyrender is changed
-----------------------
* Platform: EGL unless ``PYOPENGL_PLATFORM`` is already set (PyOpenGL fixes
  its platform at first import), imported only when a context is made.
  On Mesa's llvmpipe, rasterisation in the calling thread (``LP_NUM_THREADS``
  0 unless set).
* Framebuffer: single-sampled RGBA8 + 24-bit depth (pyrender's own is 4x MSAA
  with a linear resolve, which blends colours at edges); dithering off; the
  projection follows a settable GL viewport, a scissor rectangle limits
  clearing, drawing and the readback to a window.
* Vertex buffer: a new pose with the same or fewer vertices is written with
  ``glBufferSubData`` into the existing buffer instead of building a
  ``pyrender.Mesh`` per call (which re-creates the vertex array and re-uploads:
  8.7 against 4.6 ms per ROI render on llvmpipe with a 27k-face body).
* Context teardown destroys only this EGL context; pyrender's calls
  ``eglTerminate``, which kills every other context of the process (they all
  share one display).

Processes
---------
A GL driver initialised before ``fork`` cannot be used in the child (Mesa's
llvmpipe threads do not survive it and a new context there waits forever; GPU
drivers share the parent's device files). An ``os.register_at_fork`` hook,
installed with the first context, frees this process's contexts before every
fork; children start clean and the parent makes a new context on its next
render (~0.3 s). A context found in another process (inherited through fork)
is disarmed, never called. DataLoader workers whose parent never rendered pay
nothing.

Conventions
-----------
* Camera: OpenCV (x right, y down, z forward) in, pyrender wants the
  camera-to-world pose of an OpenGL camera (x right, y up, z backward), which
  is the OpenCV one with its y and z axes negated.
* Pixel centres: OpenCV puts them at integer coordinates, OpenGL at
  half-integers, so the GL principal point is ``(cx + 0.5, cy + 0.5)``: the
  pixel ``[row r, col c]`` of the readback samples the ray that
  ``camera.project`` maps to ``(u, v) = (c, r)``.
* GL window rectangles are ``(x, y, w, h)`` pixels with y counted from the
  bottom of the framebuffer; readbacks are returned top-down.
"""
from __future__ import annotations

import functools
import os
import weakref
from typing import Any

import numpy as np

from .camera import PinholeCamera
from .roi import Box

_VERTEX_FLOATS = 7
"""Floats per vertex of the mesh buffer: pyrender interleaves position (3) and
colour (4) when a primitive has only those two attributes."""

_OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Camera axes OpenCV (x right, y down, z forward) -> OpenGL (x right, y up, z backward)."""


def _import_pyrender():
    """Import pyrender (and OpenGL) with the EGL platform unless one is chosen.

    PyOpenGL fixes its platform at first import, so this must run before any
    other OpenGL import in the process; it is only called when a context is made.
    """
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    # Mesa's llvmpipe (EGL on a CPU) splits each draw over a thread per core by default. Our draws are
    # person-sized windows, and the parallelism is the DataLoader's workers, one per core: the split only
    # adds hand-offs and threads fighting the other workers for the cores (two workers alone: 1.06-1.13x
    # the clips with 0, 1.16-1.20x with OpenCV's one thread too; benchmarks/worker_threads.py). 0
    # rasterises in the calling thread; the pixels are the same. Mesa reads it when the first EGL display
    # is initialised; a value the user set wins; GPU drivers ignore it.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    _load_triton_first()
    import pyrender
    from OpenGL import GL

    return pyrender, GL


@functools.cache
def _load_triton_first() -> None:
    """Load triton (if installed) before the first GL context. Its library
    bundles an LLVM of its own; loaded after Mesa's llvmpipe has brought in
    the system's LLVM, it crashes the process (a segfault in libtriton.so,
    Mesa 22.3 / LLVM 15). anny pulls it in through torch._dynamo, so a
    process that rendered before its first body (a user's script, a forked
    worker of a parent that rendered) would die there."""
    try:
        from torch.utils._triton import has_triton_package

        has_triton_package()
    except Exception:  # no triton, or a torch without the helper: nothing to order
        pass


@functools.cache
def _exact_renderer_class():
    """pyrender.Renderer with a single-sample framebuffer, a settable viewport
    and scissor, and a raw readback of the scissor window (RGBA8, window depth)."""
    pyrender, gl = _import_pyrender()

    class ExactRenderer(pyrender.Renderer):
        def __init__(self, width: int, height: int) -> None:
            super().__init__(width, height)
            self.gl_viewport = (0, 0, width, height)  # x, y, w, h in GL window pixels (y up)
            self.gl_scissor = (0, 0, width, height)
            self.read_depth = True  # False: the readback's depth is None (one glReadPixels fewer)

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
            depth = None
            if self.read_depth:
                depth = np.frombuffer(gl.glReadPixels(x, y, w, h, gl.GL_DEPTH_COMPONENT, gl.GL_FLOAT),
                                      np.float32).reshape(h, w)[::-1]
            gl.glDisable(gl.GL_SCISSOR_TEST)
            # GL rows run bottom-up; the layers run top-down.
            return rgba.reshape(h, w, 4)[::-1], depth

    return ExactRenderer


_LIVE_CONTEXTS: weakref.WeakSet[GLContext] = weakref.WeakSet()
"""Contexts alive in this process, for the fork hook."""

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


def context_created_in(pid: int | None = None) -> bool:
    """True when a live :class:`GLContext` made in process ``pid`` (default:
    this one) exists in this process (no side effect).

    In a forked child, a context of the parent's pid would mean one survived
    the fork; the at-fork hook frees them, so this is False there.
    """
    pid = os.getpid() if pid is None else pid
    return any(ctx.pid == pid and ctx.osr is not None for ctx in list(_LIVE_CONTEXTS))


class GLContext:
    """The GL state of one process: an OffscreenRenderer (EGL context) with the
    exact renderer inside, a scene with one camera and one mesh node, and the
    reusable vertex buffer of that mesh.

    Making one creates the context (and imports pyrender); ``pid`` is the
    process that made it, ``osr`` the OffscreenRenderer (None once released).
    """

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
        # Unlit (RenderFlags.FLAT) with a white material: the colour buffer
        # holds the vertex colour unchanged.
        self.material = pyrender.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0),
                                                           doubleSided=True, alphaMode="OPAQUE")
        self.mesh_node = None
        self.primitive = None
        self.vertex_data: np.ndarray | None = None  # (capacity, 7) float32, interleaved like pyrender
        self.colours: np.ndarray | None = None  # the colour array last written into vertex_data
        self.flat = pyrender.RenderFlags.FLAT
        # (the last full render's camera, rectangles and primitive, its program): a render that
        # repeats them only redraws (:meth:`_redraw`)
        self._drawn: tuple[tuple, Any] | None = None
        _LIVE_CONTEXTS.add(self)

    # -- geometry

    def upload(self, positions: np.ndarray, colours: np.ndarray) -> None:
        """Put unmerged triangles in the mesh buffer: ``positions`` (3F, 3)
        float32 world metres, ``colours`` (3F, 4) float32 RGBA in [0, 1] per
        vertex (give each face its own three vertices to keep colours flat).

        A buffer with room is updated in place (glBufferSubData); only a larger
        mesh creates a new pyrender primitive, which uploads on the next render.
        The colours are copied only when another array object than the last one
        is passed: pass the same read-only array for the same colouring.
        """
        n = len(positions)
        # A primitive not yet in the context (no render since it was made) has
        # its data in pyrender's own copies: replace it rather than patch it.
        in_context = self.primitive is not None and self.primitive._vaid is not None
        if in_context and n <= len(self.vertex_data):
            data = self.vertex_data
            data[:n, :3] = positions
            if colours is not self.colours:
                data[:n, 3:] = colours
            self._sub_data(data[:n])
            self.primitive.positions = positions  # sets the draw count (n vertices)
        else:
            data = np.empty((n, _VERTEX_FLOATS), np.float32)
            data[:, :3] = positions
            data[:, 3:] = colours
            self._new_mesh(data)
        self.colours = colours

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
             depth: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Rasterise the current mesh over ``window`` (frame pixels) of the frame.

        The viewport and projection are the full frame's and a scissor
        rectangle limits the work to the window, so the result equals the same
        window of a full-frame draw bit for bit. ``znear``/``zfar`` are the
        clip planes, metres. Returns RGBA8 (h, w, 4) and GL window depth in
        [0, 1] (h, w), 1.0 where nothing was drawn (None with ``depth`` False:
        not read back).
        """
        H, W = camera.height, camera.width
        return self.rasterise(camera, znear, zfar, framebuffer=(W, H), viewport=(0, 0, W, H),
                              scissor=(window.x0, H - window.y1, window.width, window.height), depth=depth)

    def rasterise(self, camera: PinholeCamera, znear: float, zfar: float, framebuffer: tuple[int, int],
                  viewport: tuple[int, int, int, int], scissor: tuple[int, int, int, int],
                  principal_shift: tuple[float, float] = (0.0, 0.0),
                  depth: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Rasterise the current mesh with explicit GL rectangles.

        ``framebuffer`` (w, h) pixels; ``viewport`` and ``scissor`` GL window
        rectangles ``(x, y, w, h)`` (y up); ``principal_shift`` pixels added to
        the principal point. Returns the scissor window as in :meth:`draw`.
        Only :meth:`draw`'s rectangles keep an ROI equal to the full frame;
        others are for measuring why (``benchmarks/render_roi.py``). ``depth``
        False: the depth is not read back (None).
        """
        K = camera.K
        r = self.osr._renderer
        r.read_depth = depth
        def setup() -> tuple:
            # a new buffer has no vertex array until its first render: that render is a full one
            vaid = None if self.primitive is None else self.primitive._vaid
            return (K.tobytes(), camera.R.tobytes(), np.asarray(camera.t).tobytes(), znear, zfar,
                    tuple(framebuffer), tuple(viewport), tuple(principal_shift), id(self.primitive), vaid)

        if self._drawn is not None and self._drawn[0] == setup():
            return self._redraw(tuple(scissor), self._drawn[1])
        # +0.5: OpenCV pixel centres are integers, GL's are half-integers.
        cx, cy = K[0, 2] + 0.5 + principal_shift[0], K[1, 2] + 0.5 + principal_shift[1]
        r.gl_viewport, r.gl_scissor = tuple(viewport), tuple(scissor)
        self.osr.viewport_width, self.osr.viewport_height = framebuffer
        c = self.camera
        c.fx, c.fy, c.cx, c.cy, c.znear, c.zfar = K[0, 0], K[1, 1], cx, cy, znear, zfar
        self.scene.set_pose(self.cam_node, _opengl_camera_pose(camera))
        out = self.osr.render(self.scene, flags=self.flat)
        pyrender, _ = _import_pyrender()
        program = r._get_primitive_program(self.primitive, self.flat | pyrender.RenderFlags.OFFSCREEN,
                                           pyrender.constants.ProgramFlags.USE_MATERIAL)
        self._drawn = (setup(), program)
        return out

    def _redraw(self, scissor: tuple[int, int, int, int], program: Any) -> tuple[np.ndarray, np.ndarray]:
        """The forward pass of the last full render again, for the mesh buffer's
        current contents and ``scissor``: pyrender's own calls for this scene
        (one unlit, opaque, double-sided primitive, no lights) without its scene
        walk and uniform uploads, which it would repeat with the same values.
        The program keeps its uniforms (V, P, M, the material) from that render,
        so the pixels are those of a full render, bit for bit (tests check it)."""
        _, gl = _import_pyrender()
        r = self.osr._renderer
        self.osr._platform.make_current()
        r.gl_scissor = scissor
        r._configure_forward_pass_viewport(self.flat)
        gl.glClearColor(0.0, 0.0, 0.0, 0.0)
        gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT)
        gl.glEnable(gl.GL_MULTISAMPLE)
        program._bind()
        self.primitive._bind()
        gl.glEnable(gl.GL_BLEND)
        gl.glBlendFunc(gl.GL_ONE, gl.GL_ZERO)
        gl.glPolygonMode(gl.GL_FRONT_AND_BACK, gl.GL_FILL)
        gl.glDisable(gl.GL_CULL_FACE)
        gl.glDisable(gl.GL_PROGRAM_POINT_SIZE)
        gl.glDrawArraysInstanced(gl.GL_TRIANGLES, 0, len(self.primitive.positions), 1)
        self.primitive._unbind()
        program._unbind()
        gl.glFlush()
        out = r._read_main_framebuffer(self.scene, self.flat)
        self.osr._platform.make_uncurrent()
        return out

    def renderer_string(self) -> str:
        """The GL_RENDERER string of this context (e.g. "llvmpipe ..." or the GPU's name)."""
        _, gl = _import_pyrender()
        self.osr._platform.make_current()
        return gl.glGetString(gl.GL_RENDERER).decode()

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


def _opengl_camera_pose(camera: PinholeCamera) -> np.ndarray:
    """Camera-to-world 4x4 pose of the OpenGL camera (x right, y up, z back)."""
    R, t = camera.R, camera.t
    pose = np.eye(4)
    pose[:3, :3] = R.T
    pose[:3, 3] = -R.T @ t
    return pose @ _OPENGL_FROM_OPENCV


__all__ = ["GLContext", "context_created_in"]
