"""The per-worker renderer and its GL context: pinhole agreement with
camera.project, exact per-face layers, occlusion, ROI == full frame, buffer
reuse, DataLoader workers (fork and spawn), projected boxes against rendered
pixels."""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # before anything imports OpenGL

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from thermalsynth_torch import gl_context
from thermalsynth_torch.camera import PinholeCamera, calibrate, projected_box
from thermalsynth_torch.gl_context import context_created_in
from thermalsynth_torch.render import RenderMesh, WorkerRenderer, get_worker_renderer, render_layers
from thermalsynth_torch.roi import Box

LAYERS = ("albedo", "part", "mask", "depth")
FRAME = (288, 384)  # (height, width) pixels


# --------------------------------------------------------------------------- helpers


def ltd_camera() -> PinholeCamera:
    return calibrate()[0]


def synthetic_camera() -> PinholeCamera:
    """Off-centre principal point and a tilted pose, so that a swapped axis,
    a mirrored image or a wrong principal point all move the silhouette."""
    return PinholeCamera(384, 288, 800.0, (0.15, -0.2, 0.05), (0.3, -0.4, 2.0), cx=170.3, cy=160.8)


def box_mesh(extents, centre, name="box", seed=0) -> RenderMesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    rng = np.random.default_rng(seed)
    return RenderMesh(m.vertices, m.faces, rng.random((len(m.faces), 3)), np.arange(len(m.faces)) % 8, name)


def blob_mesh(rng: np.random.Generator, centre, radii=(0.25, 0.2, 0.87), subdivisions=4, noise=0.05,
              name="blob") -> RenderMesh:
    """A lumpy ellipsoid; the noise makes faces interpenetrate (depth ties)."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = s.vertices * np.asarray(radii) * (1 + noise * rng.standard_normal(s.vertices.shape)) + np.asarray(centre)
    return RenderMesh(v, s.faces, rng.random((len(s.faces), 3)), rng.integers(0, 8, len(s.faces)), name)


def quad(corners, label=9, albedo=(0.5, 0.5, 0.5), name="quad") -> RenderMesh:
    return RenderMesh.solid(np.asarray(corners, np.float64), [[0, 1, 2], [0, 2, 3]], albedo, label, name)


def points_in_camera(camera: PinholeCamera, cam_points) -> np.ndarray:
    """World points from camera-frame points (OpenCV axes, metres)."""
    return (np.asarray(cam_points, np.float64) - camera.t) @ camera.R


def quay_scene(rng):
    """LTD camera, a lumpy person on the quay and a few occluder boxes."""
    cam = ltd_camera()
    person = blob_mesh(rng, (rng.uniform(0.5, 8), rng.uniform(20, 40), 0.87))
    quay = quad([(0, 0, 0), (20, 0, 0), (20, 80, 0), (0, 80, 0)], label=10, name="quay")
    occ = [quay] + [box_mesh((0.4, 0.4, rng.uniform(0.5, 3)), (rng.uniform(0, 8), rng.uniform(15, 40), 0.5),
                             name=f"occ{i}") for i in range(3)]
    return cam, [person], occ


# --------------------------------------------------------------------------- pinhole agreement


def _check_pinhole_agreement(cam: PinholeCamera, mesh: RenderMesh, inner_points: np.ndarray):
    lay = render_layers(cam, [mesh])
    uv, z = cam.project(mesh.vertices)
    assert (z > 0).all() and np.isfinite(uv).all()
    # Interior points project inside the silhouette: their pixels are person.
    uv_in, _ = cam.project(inner_points)
    px = np.round(uv_in).astype(int)
    assert lay.mask[px[:, 1], px[:, 0]].all()
    # Silhouette bbox == projected vertex bbox within 1 px (pixel c samples u = c).
    ys, xs = np.nonzero(lay.mask)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    assert abs(xs.min() - lo[0]) <= 1 and abs(xs.max() - hi[0]) <= 1
    assert abs(ys.min() - lo[1]) <= 1 and abs(ys.max() - hi[1]) <= 1
    # Depth of the visible surface lies within the mesh's depth range.
    d = lay.depth[lay.mask > 0]
    assert d.min() >= z.min() - 1e-3 and d.max() <= z.max() + 1e-3
    return lay


def test_pinhole_agreement_ltd_camera_person_box_on_the_quay():
    cam = ltd_camera()
    assert 3.5 < cam.center[2] < 5.5  # the camera is ~4.4 m above the quay
    X, Y, size = 3.0, 25.0, np.array([0.5, 0.4, 1.75])
    mesh = box_mesh(size, (X, Y, size[2] / 2))
    rng = np.random.default_rng(1)
    inner = (X, Y, size[2] / 2) + (rng.random((200, 3)) - 0.5) * size * 0.6
    lay = _check_pinhole_agreement(cam, mesh, inner)
    ys, _ = np.nonzero(lay.mask)
    # The feet are lower in the image than the head: the frame is not flipped.
    feet, _ = cam.project(np.array([[X, Y, 0.0]]))
    head, _ = cam.project(np.array([[X, Y, 1.75]]))
    assert feet[0, 1] > head[0, 1]
    assert abs(ys.max() - feet[0, 1]) < 3 and abs(ys.min() - head[0, 1]) < 3


def test_pinhole_agreement_synthetic_camera_tetrahedron():
    cam = synthetic_camera()
    # Upper-left of the image, so that a mirror in x or y is caught.
    tet_cam = np.array([[-0.9, -0.6, 5.0], [-0.4, -0.7, 5.5], [-0.6, -0.1, 5.2], [-0.6, -0.45, 4.6]])
    v = points_in_camera(cam, tet_cam)
    mesh = RenderMesh(v, [[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]], np.full((4, 3), 0.5), np.arange(4))
    w = np.random.default_rng(2).dirichlet(np.ones(4), 100)
    inner = (0.1 + 0.6 * w) @ v  # barycentric weights >= 0.1 summing to 1: inside, away from the faces
    _check_pinhole_agreement(cam, mesh, inner)


def test_pixel_centres_follow_opencv_integer_convention():
    # A square facing the camera with edges at u = 100.3, 200.2 and v = 50.3, 120.2:
    # pixel centres at integers give columns 101..200, rows 51..120 exactly
    # (GL's half-integer centres would give 100..199 and 50..119).
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), cx=190.0, cy=140.0)
    z = 10.0
    u0, u1, v0, v1 = 100.3, 200.2, 50.3, 120.2
    x0, x1 = (u0 - 190.0) * z / 500.0, (u1 - 190.0) * z / 500.0
    y0, y1 = (v0 - 140.0) * z / 500.0, (v1 - 140.0) * z / 500.0
    sq = quad([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)], label=1)
    lay = render_layers(cam, [sq])
    ys, xs = np.nonzero(lay.mask)
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (101, 200, 51, 120)
    assert lay.mask.sum() == 100 * 70
    assert np.allclose(lay.depth[lay.mask > 0], z, atol=2e-3)


# --------------------------------------------------------------------------- exact layers


def test_two_adjacent_faces_keep_exact_albedo_and_part():
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    v = np.array([(-1, -1, 8), (1, -1, 8), (1, 1, 8), (-1, 1, 8)], np.float64)
    colours = np.array([[0.1234567, 0.5, 0.987654], [0.3, 0.7777777, 0.0100001]], np.float32)
    mesh = RenderMesh(v, [[0, 1, 2], [0, 2, 3]], colours, [3, 5])
    lay = render_layers(cam, [mesh])
    assert set(np.unique(lay.part)) == {-1, 3, 5}
    assert set(np.unique(lay.mask)) == {0.0, 1.0}
    assert ((lay.part >= 0) == (lay.mask == 1)).all()
    for label, colour in zip((3, 5), colours, strict=True):
        sel = lay.part == label
        assert sel.sum() > 1000
        assert (lay.albedo[:, sel] == colour[:, None]).all()  # bit-exact float32, no 8-bit step
    assert (lay.albedo[:, lay.mask == 0] == 0).all()
    # Face 0 is the half with x > y (image up-right of the diagonal), face 1 the other.
    assert lay.part[144 - 40, 192 + 40] == 3 and lay.part[144 + 40, 192 - 40] == 5
    assert lay.albedo.dtype == np.float32 and lay.part.dtype == np.int16 and lay.depth.dtype == np.float32


def test_every_pixel_names_one_face_of_a_large_mesh():
    # 81920 faces: ids use all three colour bytes. Every face has its own colour,
    # so a pixel's albedo identifies the face, whose label must be the pixel's part.
    rng = np.random.default_rng(3)
    s = trimesh.creation.icosphere(subdivisions=6)
    n = len(s.faces)
    albedo = rng.random((n, 3)).astype(np.float32)
    labels = rng.integers(0, 8, n)
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    mesh = RenderMesh(s.vertices * 1.5 + (0, 0, 4.0), s.faces, albedo, labels)
    lay = render_layers(cam, [mesh])
    sel = lay.mask > 0
    assert sel.sum() > 20000
    keys = {tuple(a): i for i, a in enumerate(albedo)}
    faces = np.array([keys[tuple(a)] for a in lay.albedo[:, sel].T])
    assert (labels[faces] == lay.part[sel]).all()
    assert faces.max() >= 65536  # ids with a third byte are decoded too
    # Each pixel lies on the face it names: inside that face's projected bbox.
    uv, _ = cam.project(mesh.vertices[mesh.faces[faces]].reshape(-1, 3))
    uv = uv.reshape(-1, 3, 2)
    rows, cols = np.nonzero(sel)
    px = np.stack([cols, rows], axis=1)
    assert ((px >= uv.min(axis=1) - 1) & (px <= uv.max(axis=1) + 1)).all()


def test_occluder_in_front_hides_the_person_and_behind_does_not():
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    person = quad([(-1, -1, 10), (1, -1, 10), (1, 1, 10), (-1, 1, 10)], label=2, albedo=(0.8, 0.6, 0.4))
    # A wall over the lower half of the person (y > 0 is down), 2 m nearer.
    wall = quad([(-3, 0, 8), (3, 0, 8), (3, 3, 8), (-3, 3, 8)], label=7, albedo=(0.1, 0.1, 0.1), name="wall")
    behind = quad([(-3, -3, 12), (3, -3, 12), (3, 3, 12), (-3, 3, 12)], label=7, name="backdrop")
    lay = render_layers(cam, [person], [wall, behind])
    upper, lower = (slice(100, 135), slice(160, 225)), (slice(150, 185), slice(160, 225))
    assert (lay.mask[upper] == 1).all() and (lay.part[upper] == 2).all()
    assert np.allclose(lay.depth[upper], 10.0, atol=2e-3)
    assert (lay.mask[lower] == 0).all() and (lay.part[lower] == -1).all()
    assert (lay.albedo[:, lower[0], lower[1]] == 0).all()
    assert np.allclose(lay.depth[lower], 8.0, atol=2e-3)  # depth is the nearest surface, person or not
    # Backdrop only: not person, but it has depth; outside everything depth is 0.
    side = (slice(100, 135), slice(80, 120))
    assert (lay.mask[side] == 0).all() and np.allclose(lay.depth[side], 12.0, atol=3e-3)
    assert lay.depth[0, 0] == 0 and lay.part[0, 0] == -1
    # The same person in front of the wall is visible everywhere.
    near = quad([(-1, -1, 6), (1, -1, 6), (1, 1, 6), (-1, 1, 6)], label=2)
    lay2 = render_layers(cam, [near], [wall, behind])
    assert lay2.mask.sum() == pytest.approx((1000 / 6) ** 2, rel=0.03)
    assert (lay2.part[lay2.mask > 0] == 2).all()


def test_invalid_meshes_are_rejected_with_the_mesh_name():
    v = np.zeros((4, 3))
    with pytest.raises(ValueError, match=r"'torso'.*faces\[1, 2\] = 4 is out of range \[0, 4\)"):
        RenderMesh(v, [[0, 1, 2], [1, 2, 4]], np.zeros((2, 3)), [0, 0], "torso")
    bad = v.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"'arm'.*vertex 2 is not finite"):
        RenderMesh(bad, [[0, 1, 2]], np.zeros((1, 3)), [0], "arm")
    with pytest.raises(ValueError, match="not finite"):
        RenderMesh(v + [1e39, 0, 0], [[0, 1, 2]], np.zeros((1, 3)), [0])  # overflows float32
    with pytest.raises(ValueError, match=r"face_albedo\[0\].*outside \[0, 1\]"):
        RenderMesh(v, [[0, 1, 2]], [[1.5, 0, 0]], [0])
    with pytest.raises(ValueError, match=r"face_label must be \(1,\)"):
        RenderMesh(v, [[0, 1, 2]], np.zeros((1, 3)), [0, 1])
    with pytest.raises(ValueError, match="roi"):
        render_layers(ltd_camera(), [box_mesh((1, 1, 1), (3, 25, 0.5))], roi=Box(0, 300, 0, 10))


# --------------------------------------------------------------------------- ROI == full frame


def test_roi_render_equals_the_full_render_inside_the_roi():
    rng = np.random.default_rng(4)
    boxes = [Box(0, 17, 0, 23), Box(280, 288, 300, 384), Box(0, 288, 383, 384), Box(0, 1, 0, 384),
             Box.full(FRAME)]
    checked = 0
    for trial in range(6):
        cam, meshes, occ = quay_scene(rng)
        full = render_layers(cam, meshes, occ)
        assert full.mask.sum() > 50
        pb = projected_box(cam, meshes[0].vertices, FRAME, margin=int(rng.integers(0, 9)))
        rand = []
        for _ in range(4):
            y0, x0 = int(rng.integers(0, FRAME[0] - 1)), int(rng.integers(0, FRAME[1] - 1))
            rand.append(Box(y0, int(rng.integers(y0 + 1, FRAME[0] + 1)), x0, int(rng.integers(x0 + 1, FRAME[1] + 1))))
        for box in [pb] + rand + boxes[trial % len(boxes):][:2]:
            roi = render_layers(cam, meshes, occ, roi=box)
            assert roi.box == box and roi.mask.shape == (box.height, box.width)
            for k in LAYERS:
                a, b = getattr(full, k)[..., box.y0:box.y1, box.x0:box.x1], getattr(roi, k)
                assert np.array_equal(a, b), (k, box, int((a != b).sum()))
            checked += 1
    assert checked >= 40


# --------------------------------------------------------------------------- lifecycle and workers


def test_context_is_lazy_per_process_and_reusable():
    r = WorkerRenderer()
    assert not r.has_context and r.context_pid is None  # construction touches no GL
    cam, meshes, occ = quay_scene(np.random.default_rng(5))
    a = r.render_layers(cam, meshes, occ)
    assert r.has_context and r.context_pid == os.getpid()
    r.close()
    assert not r.has_context
    b = r.render_layers(cam, meshes, occ)  # a fresh context after close
    for k in LAYERS:
        assert np.array_equal(getattr(a, k), getattr(b, k))
    # Fewer faces reuse the buffer; more faces make a new one; results stay right.
    small = r.render_layers(cam, [box_mesh((0.5, 0.4, 1.75), (3, 25, 0.875))])
    big = r.render_layers(cam, meshes + [box_mesh((0.5, 0.4, 1.75), (3, 25, 0.875))], occ)
    assert small.mask.sum() > 0 and big.mask.sum() >= small.mask.sum()
    r.close()
    assert get_worker_renderer() is get_worker_renderer()


def test_buffer_reused_with_other_face_roles_matches_a_fresh_context():
    # The same number of faces, coloured differently (a mesh moves from the
    # people to the occluders and back): the buffer is updated in place, and
    # the ids must follow the new roles exactly.
    cam, meshes, occ = quay_scene(np.random.default_rng(7))
    other = box_mesh((0.5, 0.4, 1.75), (3, 25, 0.875), name="other")
    r = WorkerRenderer()
    fresh = WorkerRenderer()
    try:
        for people, occluders in [(meshes + [other], occ), (meshes, [other] + occ), (meshes + [other], occ)]:
            got = r.render_layers(cam, people, occluders)
            ref = fresh.render_layers(cam, people, occluders)
            fresh.close()
            assert got.mask.sum() > 0
            for k in LAYERS:
                assert np.array_equal(getattr(got, k), getattr(ref, k)), k
    finally:
        r.close()
        fresh.close()


def test_a_redraw_equals_a_full_pyrender_pass(monkeypatch):
    # Renders that repeat the last one's camera and buffer only redraw (GLContext._redraw); they
    # must equal a full pyrender pass in a fresh context bit for bit: new vertices of the same
    # topology, other ROIs, another camera in between and a larger mesh that needs a new buffer.
    redraws = []
    real = gl_context.GLContext._redraw
    monkeypatch.setattr(gl_context.GLContext, "_redraw", lambda self, *a: redraws.append(1) or real(self, *a))
    rng = np.random.default_rng(12)
    r, fresh = WorkerRenderer(), WorkerRenderer()
    try:
        for trial in range(10):
            cam, meshes, occ = quay_scene(rng)
            if trial == 4:
                cam = synthetic_camera()
            if trial == 7:
                meshes = [blob_mesh(rng, (3.0, 30.0, 0.87), subdivisions=5)]  # more faces than the buffer holds
            box = projected_box(cam, meshes[0].vertices, FRAME, margin=int(rng.integers(0, 9))) or Box.full(FRAME)
            got = r.render_layers(cam, meshes, occ, roi=box)
            ref = fresh.render_layers(cam, meshes, occ, roi=box)
            fresh.close()  # the next one is a full pass again
            for k in LAYERS:
                assert np.array_equal(getattr(got, k), getattr(ref, k)), (trial, k)
    finally:
        r.close()
        fresh.close()
    # the first render, the camera's change and back, and the new buffer are full passes
    assert len(redraws) == 6


def test_layers_without_depth_are_the_same_ids_and_skip_its_readback(monkeypatch):
    # The generator never reads the depth layer: depth=False leaves it None and does not read it back,
    # in a full pass and in a redraw alike; albedo, part and mask are those of a render with depth.
    from OpenGL import GL

    reads = []
    real = GL.glReadPixels
    monkeypatch.setattr(GL, "glReadPixels", lambda *a: reads.append(a[4]) or real(*a))
    rng = np.random.default_rng(5)
    r, ref_r = WorkerRenderer(), WorkerRenderer()
    try:
        for trial in range(4):
            cam, meshes, occ = quay_scene(rng)
            box = projected_box(cam, meshes[0].vertices, FRAME, margin=4) or Box.full(FRAME)
            reads.clear()
            got = r.render_layers(cam, meshes, occ, roi=box, depth=False)
            assert reads == [GL.GL_RGBA], trial  # the colour ids only
            ref = ref_r.render_layers(cam, meshes, occ, roi=box)
            assert got.depth is None and ref.depth is not None and ref.depth.max() > 0.0
            for k in ("albedo", "part", "mask"):
                assert np.array_equal(getattr(got, k), getattr(ref, k)), (trial, k)
        assert r.render_layers(cam, [], [], roi=box, depth=False).depth is None  # nothing to draw
    finally:
        r.close()
        ref_r.close()


class RenderItems(torch.utils.data.IterableDataset):
    """Renders scene ``i`` for each ``i`` of this worker's share of ``seeds``,
    with ``renderer`` or else the worker's own (:func:`render_layers`)."""

    def __init__(self, seeds, renderer: WorkerRenderer | None = None):
        self.seeds = list(seeds)
        self.renderer = renderer

    def __iter__(self):
        info = torch.utils.data.get_worker_info()
        wid, n = (0, 1) if info is None else (info.id, info.num_workers)
        rend = self.renderer or get_worker_renderer()
        ctx_pid_at_start = rend.context_pid  # the parent's pid if a context was inherited
        parent_ctx_survived = context_created_in(os.getppid())
        for s in self.seeds[wid::n]:
            cam, meshes, occ = quay_scene(np.random.default_rng(s))
            lay = rend.render_layers(cam, meshes, occ)
            yield {"seed": s, "pid": os.getpid(), "ctx_pid": rend.context_pid,
                   "ctx_pid_at_start": -1 if ctx_pid_at_start is None else ctx_pid_at_start,
                   "parent_ctx_survived": parent_ctx_survived,
                   **{k: getattr(lay, k) for k in LAYERS}}


def _loader_check_main() -> None:
    """Run in a fresh interpreter by test_dataloader_workers_render_in_their_own_contexts."""
    from thermalsynth_torch import render as R

    out = {"pyrender_at_start": "pyrender" in sys.modules,
           "ctx_at_start": R.has_worker_context() or context_created_in()}
    seeds = list(range(10, 16))

    def run(ctx_name, renderer=None):
        dl = torch.utils.data.DataLoader(RenderItems(seeds, renderer), batch_size=None, num_workers=2,
                                         multiprocessing_context=ctx_name)
        return {int(item["seed"]): item for item in dl}

    got = run("fork")
    out["pyrender_after_fork_workers"] = "pyrender" in sys.modules
    out["ctx_after_fork_workers"] = R.has_worker_context() or context_created_in()
    parent = {}
    for s in seeds:
        cam, meshes, occ = quay_scene(np.random.default_rng(s))
        parent[s] = R.render_layers(cam, meshes, occ)
    shared = WorkerRenderer()
    shared.render_layers(*quay_scene(np.random.default_rng(0)))  # a parent context in this object

    def compare(items):
        return {"seeds": sorted(items) == seeds,
                "equal": all(np.array_equal(items[s][k].numpy(), getattr(parent[s], k)) for s in seeds
                             for k in LAYERS),
                "worker_pids": sorted({int(i["pid"]) for i in items.values()}),
                "own_ctx": all(int(i["ctx_pid"]) == int(i["pid"]) for i in items.values()),
                "ctx_pids_at_start": sorted({int(i["ctx_pid_at_start"]) for i in items.values()}),
                "parent_ctx_survived": any(bool(i["parent_ctx_survived"]) for i in items.values())}

    out["fork_clean"] = compare(got)
    out["fork_module_after_parent_ctx"] = compare(run("fork"))  # the parent's worker renderer has a context
    out["fork_shared_renderer"] = compare(run("fork", shared))  # the same object, used after fork
    out["spawn"] = compare(run("spawn"))
    out["parent_pid"] = os.getpid()
    # Forking freed the parent's contexts (Mesa's threads do not survive fork);
    # the parent makes new ones on its next render, with the same results.
    out["parent_ctx_pid_after_forks"] = shared.context_pid
    again = {s: shared.render_layers(*quay_scene(np.random.default_rng(s))) for s in seeds}
    out["parent_again_equal"] = all(np.array_equal(getattr(again[s], k), getattr(parent[s], k))
                                    for s in seeds for k in LAYERS)
    out["parent_ctx_pid"] = shared.context_pid
    out["mask_px"] = int(sum(parent[s].mask.sum() for s in seeds))
    print("RESULT " + json.dumps(out))
    # Exit with two parent contexts alive: the finalizers must free them cleanly.


def test_dataloader_workers_render_in_their_own_contexts():
    tests_dir = str(Path(__file__).resolve().parent)
    code = f"import sys; sys.path.insert(0, {tests_dir!r}); import test_render; test_render._loader_check_main()"
    path = os.pathsep.join([str(Path(tests_dir).parent), os.environ.get("PYTHONPATH", "")])
    env = dict(os.environ, PYTHONPATH=path)
    # Own session, so that workers left by a failure are killed with it.
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        stdout, stderr = "", "timed out after 120 s (a worker deadlocked?)"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    assert proc.returncode == 0, stderr[-3000:]
    for bad in ("Traceback", "Exception ignored", "Segmentation", "Fatal Python error"):
        assert bad not in stderr, stderr[-3000:]
    line = [ln for ln in stdout.splitlines() if ln.startswith("RESULT ")][-1]
    out = json.loads(line[len("RESULT "):])
    # The parent made no context (and did not even import pyrender) before its workers.
    assert not out["pyrender_at_start"] and not out["ctx_at_start"]
    assert not out["pyrender_after_fork_workers"] and not out["ctx_after_fork_workers"]
    assert out["mask_px"] > 400
    for mode in ("fork_clean", "fork_module_after_parent_ctx", "fork_shared_renderer", "spawn"):
        res = out[mode]
        assert res["seeds"] and res["equal"] and res["own_ctx"], (mode, res)
        assert len(res["worker_pids"]) == 2 and out["parent_pid"] not in res["worker_pids"], (mode, res)
    # No worker starts with a context, even when the parent held one at fork
    # time; each made its own (own_ctx above).
    for mode in ("fork_clean", "fork_module_after_parent_ctx", "fork_shared_renderer", "spawn"):
        assert out[mode]["ctx_pids_at_start"] == [-1] and not out[mode]["parent_ctx_survived"], (mode, out[mode])
    assert out["parent_ctx_pid_after_forks"] is None
    assert out["parent_again_equal"] and out["parent_ctx_pid"] == out["parent_pid"]


def test_llvmpipe_rasterises_in_the_calling_thread_unless_told_and_the_pixels_are_the_same():
    # gl_context sets LP_NUM_THREADS=0 by default (benchmarks/worker_threads.py); a value the user set wins,
    # and the thread count changes no pixel of any layer.
    tests_dir = str(Path(__file__).resolve().parent)
    code = (f"import sys, os, hashlib, json; sys.path.insert(0, {tests_dir!r})\n"
            "import numpy as np, test_render\n"
            "from thermalsynth_torch.render import render_layers\n"
            "h = hashlib.sha256()\n"
            "for s in range(3):\n"
            "    lay = render_layers(*test_render.quay_scene(np.random.default_rng(s)))\n"
            "    for k in test_render.LAYERS: h.update(np.ascontiguousarray(getattr(lay, k)).tobytes())\n"
            "print('RESULT ' + json.dumps({'lp': os.environ.get('LP_NUM_THREADS'), 'digest': h.hexdigest()}))\n")
    out = {}
    for lp in (None, "2", "0"):
        env = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"}
        env["PYTHONPATH"] = os.pathsep.join([str(Path(tests_dir).parent), os.environ.get("PYTHONPATH", "")])
        if lp is not None:
            env["LP_NUM_THREADS"] = lp
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
        assert r.returncode == 0, r.stderr[-2000:]
        out[lp] = json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")][-1][7:])
    assert out[None]["lp"] == "0" and out["2"]["lp"] == "2" and out["0"]["lp"] == "0"
    assert out[None]["digest"] == out["2"]["digest"] == out["0"]["digest"]


# --------------------------------------------------------------------------- projected_box vs rendered pixels


def test_projected_box_straddling_the_camera_plane_does_not_wrap():
    # A beam from 5 m behind the camera to 5 m in front, 1 m to the right:
    # its visible part runs from u = cx + f/5 off the right edge. Dropping or
    # naively projecting the vertices behind would miss it or wrap to the left.
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    beam = trimesh.creation.box(extents=(0.2, 0.2, 10.0))
    beam.apply_translation((1.0, 0.0, 0.0))
    mesh = RenderMesh.solid(beam.vertices, beam.faces, label=1)
    box = projected_box(cam, beam.vertices, FRAME, 0)
    lay = render_layers(cam, [mesh])
    ys, xs = np.nonzero(lay.mask)
    assert len(xs) > 0 and xs.max() == 383
    assert box is not None and box.x1 == 384 and box.x0 > 192
    assert box.x0 <= xs.min() and box.y0 <= ys.min() and box.y1 > ys.max()


def test_projected_box_contains_every_rendered_pixel():
    rng = np.random.default_rng(6)
    cam = synthetic_camera()
    for trial in range(20):
        centre = points_in_camera(cam, [rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-2, 12)])[0]
        mesh = blob_mesh(rng, centre, radii=rng.uniform(0.2, 2.0, 3), subdivisions=2, noise=0.1)
        box = projected_box(cam, mesh.vertices, FRAME, 0)
        lay = render_layers(cam, [mesh])
        drawn = lay.depth > 0
        if box is None:
            assert not drawn.any(), trial
            continue
        inside = np.zeros(FRAME, bool)
        inside[box.slices()] = True
        assert not (drawn & ~inside).any(), (trial, box)


def test_a_process_that_rendered_first_can_still_load_the_body_model():
    # triton (pulled in by anny through torch._dynamo) bundles its own LLVM and segfaulted when loaded
    # after Mesa's llvmpipe; the renderer loads it before its first context.
    code = ("import os; os.environ['PYOPENGL_PLATFORM'] = 'egl'; import numpy as np\n"
            "from thermalsynth_torch.camera import PinholeCamera\n"
            "from thermalsynth_torch.render import RenderMesh, render_layers\n"
            "cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))\n"
            "tri = RenderMesh(np.array([[-1, -1, 5], [1, -1, 5], [0, 1, 5]], np.float32), np.array([[0, 1, 2]]),\n"
            "                 np.ones((1, 3), np.float32), np.zeros(1, np.int16))\n"
            "print('mask', int(render_layers(cam, [tri]).mask.sum()))\n"
            "import anny\n"
            "print('anny ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       cwd=str(Path(__file__).resolve().parents[1]))
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    assert "anny ok" in r.stdout and int(r.stdout.split("mask ")[1].split()[0]) > 0
