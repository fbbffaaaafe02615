"""Renderer cost: full 384x288 frame against person ROIs, where the time goes,
how to re-render a new mesh per frame, and whether an ROI equals the full frame.
Prints tables and writes benchmarks/results/render_roi.json.

    python benchmarks/render_roi.py [--repeats 50] [--trials 20]

Scene: the calibrated LTD camera, a closed ~14k-vertex / ~27k-face body
stand-in (a UV ellipsoid 1.75 m tall) on the quay, its vertices moved every
call (a new pose per frame, same topology), and occluders (quay plane, pole,
three boxes). Times are medians over ``--repeats`` calls, in milliseconds, on
whatever GL the EGL platform gives (the renderer string is recorded).

ROI formulations (``ROI_MODES``): the renderer's own, ``scissor`` (the
full-frame framebuffer, viewport and projection, with a scissor rectangle), is
exact: an ROI render equals the same window of a full render bit for bit. An
ROI-sized framebuffer is not, whether the principal point is shifted by
``(-x0, -y0)`` (``shift``) or the full-frame viewport is offset (``offset``):
window coordinates round differently, so depth differs at about half the
pixels (a few depth-buffer steps, up to ~2 cm at 40-70 m) and, where faces
interpenetrate (depth ties), ~2 % of the pixels show another face; the mask
agreed in every trial. Those two exist here only, for that measurement.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch import render as R  # noqa: E402
from thermalsynth_torch.camera import calibrate, projected_box  # noqa: E402
from thermalsynth_torch.roi import Box  # noqa: E402

LAYERS = ("albedo", "part", "mask", "depth")
ROI_MODES = ("scissor", "shift", "offset")
ZNEAR, ZFAR = 0.05, 5000.0  # the renderer's default clip planes, metres


def timed(fn, repeats: int) -> dict:
    """Median and interquartile range of ``fn()`` in ms (one warm-up call)."""
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    q = statistics.quantiles(ts, n=4) if len(ts) >= 4 else [min(ts), 0.0, max(ts)]
    return {"median_ms": statistics.median(ts), "iqr_ms": q[2] - q[0], "n": len(ts)}


def body_mesh(rng: np.random.Generator, centre=(3.0, 20.0, 0.875), noise: float = 0.0) -> R.RenderMesh:
    s = trimesh.creation.uv_sphere(count=[84, 84])  # 13778 vertices, 27552 faces
    v = s.vertices * (0.25, 0.2, 0.875)
    if noise:
        v = v * (1 + noise * rng.standard_normal(v.shape))
    return R.RenderMesh(v + centre, s.faces, rng.random((len(s.faces), 3)), rng.integers(0, 8, len(s.faces)), "body")


def occluders(rng: np.random.Generator) -> list[R.RenderMesh]:
    quay = trimesh.creation.box(extents=(20, 80, 0.02))
    quay.apply_translation((10, 40, -0.01))
    pole = trimesh.creation.cylinder(radius=0.1, height=6.0, sections=16)
    pole.apply_translation((4, 30, 3))
    out = [R.RenderMesh.solid(quay.vertices, quay.faces, label=10, name="quay"),
           R.RenderMesh.solid(pole.vertices, pole.faces, label=11, name="pole")]
    for i in range(3):
        b = trimesh.creation.box(extents=(0.5, 0.5, 1.2))
        b.apply_translation((rng.uniform(1, 8), rng.uniform(15, 35), 0.6))
        out.append(R.RenderMesh.solid(b.vertices, b.faces, label=12, name=f"box{i}"))
    return out


def centred_box(cam, mesh, w: int, h: int) -> Box:
    uv, _ = cam.project(mesh.vertices)
    cx, cy = np.nanmean(uv, axis=0)
    x0 = int(np.clip(round(cx - w / 2), 0, cam.width - w))
    y0 = int(np.clip(round(cy - h / 2), 0, cam.height - h))
    return Box(y0, y0 + h, x0, x0 + w)


class Poser:
    """A new set of vertex positions per call, same faces (a pose per frame)."""

    def __init__(self, mesh: R.RenderMesh, rng: np.random.Generator):
        self.base, self.mesh, self.rng, self.i = mesh.vertices.copy(), mesh, rng, 0

    def __call__(self) -> R.RenderMesh:
        self.i += 1
        sway = 0.02 * np.sin(self.i * 0.3) * (self.base[:, 2:3] - self.base[:, 2].min())
        v = self.base + np.concatenate([sway, np.zeros_like(sway), np.zeros_like(sway)], axis=1)
        m = self.mesh
        return R.RenderMesh(v, m.faces, m.face_albedo, m.face_label, m.name)


def render_roi(rend: R.WorkerRenderer, cam, meshes, occ, box: Box, mode: str) -> R.RenderLayers:
    """``rend.render_layers(cam, meshes, occ, roi=box)`` with the window
    rasterised the ``mode`` way (one of ``ROI_MODES``, see the module doc)."""
    if mode == "scissor":
        return rend.render_layers(cam, meshes, occ, roi=box)
    H, W = cam.height, cam.width
    n_person = sum(m.num_faces for m in meshes)
    ctx = rend._context(W, H)
    ctx.upload(R._unmerged_positions(meshes + occ), R._id_colours(n_person, sum(m.num_faces for m in occ)))
    fb = (box.width, box.height)  # an ROI-sized framebuffer
    if mode == "shift":
        rgba, wd = ctx.rasterise(cam, ZNEAR, ZFAR, fb, (0, 0, *fb), (0, 0, *fb), principal_shift=(-box.x0, -box.y0))
    elif mode == "offset":
        rgba, wd = ctx.rasterise(cam, ZNEAR, ZFAR, fb, (-box.x0, -(H - box.y1), W, H), (0, 0, *fb))
    else:
        raise ValueError(f"mode must be one of {ROI_MODES}, got {mode!r}")
    return R._layers_from_ids(R._decode_ids(rgba), wd, meshes, n_person, box, ZNEAR, ZFAR)


def bench_frame_vs_roi(cam, body, occ, repeats) -> dict:
    rend = R.get_worker_renderer()
    pose = Poser(body, np.random.default_rng(1))
    out = {}
    boxes = {"full 384x288": None, "roi 32x64": centred_box(cam, body, 32, 64),
             "roi 64x128": centred_box(cam, body, 64, 128)}
    for name, box in boxes.items():
        out[name] = timed(lambda box=box: rend.render_layers(cam, [pose()], occ, roi=box), repeats)
        out[name]["box"] = None if box is None else [box.y0, box.y1, box.x0, box.x1]
    return out


def bench_split(cam, body, occ, repeats, box: Box | None) -> dict:
    """Time each stage of render_layers separately (same calls, in order)."""
    rend = R.get_worker_renderer()
    pose = Poser(body, np.random.default_rng(2))
    window = Box.full((cam.height, cam.width)) if box is None else box
    ctx = rend._context(cam.width, cam.height)
    stages = {k: [] for k in ("RenderMesh (validate)", "unmerge (np.take)", "upload (glBufferSubData)",
                              "GL draw + readback", "decode layers")}
    n_person = body.num_faces
    colours = R._id_colours(n_person, sum(m.num_faces for m in occ))
    for i in range(repeats + 1):
        t = [time.perf_counter()]
        m = pose()
        t.append(time.perf_counter())
        pos = R._unmerged_positions([m] + occ)
        t.append(time.perf_counter())
        ctx.upload(pos, colours)
        t.append(time.perf_counter())
        rgba, wd = ctx.draw(cam, window, ZNEAR, ZFAR)
        t.append(time.perf_counter())
        R._layers_from_ids(R._decode_ids(rgba), wd, [m], n_person, window, ZNEAR, ZFAR)
        t.append(time.perf_counter())
        if i:  # the first call is a warm-up
            for k, a, b in zip(stages, t[:-1], t[1:], strict=True):
                stages[k].append((b - a) * 1e3)
    return {k: statistics.median(v) for k, v in stages.items()}


def bench_mesh_strategies(cam, body, occ, repeats) -> dict:
    """Re-rendering a new mesh: update the vertex buffer vs a new pyrender.Mesh."""
    rend = R.get_worker_renderer()
    pose = Poser(body, np.random.default_rng(3))
    box = centred_box(cam, body, 32, 64)
    out = {"update buffer in place (default)": timed(lambda: rend.render_layers(cam, [pose()], occ, roi=box),
                                                     repeats)}
    ctx = rend._context(cam.width, cam.height)

    def new_mesh():
        ctx.primitive = None  # forces a new pyrender.Primitive/Mesh; the old one is freed at render
        return rend.render_layers(cam, [pose()], occ, roi=box)

    out["new pyrender.Mesh per call"] = timed(new_mesh, repeats)

    def new_context():
        r = R.WorkerRenderer()
        r.render_layers(cam, [pose()], occ, roi=box)
        r.close()

    out["new context per call (OffscreenRenderer)"] = timed(new_context, max(3, repeats // 10))
    return out


def bench_viewport_strategies(cam, body, occ, repeats) -> dict:
    """ROI windows of changing size: scissor on one frame-size framebuffer vs
    an ROI-size framebuffer (pyrender re-allocates it when the size changes)."""
    rend = R.get_worker_renderer()
    pose = Poser(body, np.random.default_rng(4))
    a, b = centred_box(cam, body, 32, 64), centred_box(cam, body, 48, 96)
    flip = {"i": 0}

    def alternating(mode):
        def call():
            flip["i"] += 1
            return render_roi(rend, cam, [pose()], occ, a if flip["i"] % 2 else b, mode)
        return call

    return {"scissor, sizes alternate (default)": timed(alternating("scissor"), repeats),
            "ROI-size framebuffer, same size": timed(lambda: render_roi(rend, cam, [pose()], occ, a, "shift"),
                                                     repeats),
            "ROI-size framebuffer, sizes alternate": timed(alternating("shift"), repeats)}


def roi_exactness(cam, trials: int) -> dict:
    """Pixels where an ROI render differs from the full render, per formulation."""
    rend = R.get_worker_renderer()
    frame = (cam.height, cam.width)
    out = {}
    for surface, noise in (("smooth body", 0.0), ("lumpy body (faces interpenetrate)", 0.05)):
        rng = np.random.default_rng(5)
        res = {m: {"part": 0, "mask": 0, "albedo": 0, "depth": 0, "max_depth_diff_m": 0.0}
               for m in ROI_MODES}
        pixels = person = 0
        for _ in range(trials):
            body = body_mesh(rng, (rng.uniform(0.5, 9), rng.uniform(14, 45), 0.875), noise)
            occ = occluders(rng)
            full = rend.render_layers(cam, [body], occ)
            box = projected_box(cam, body.vertices, frame, margin=int(rng.integers(0, 9)))
            sl = box.slices()
            pixels += box.area
            person += int(full.mask[sl].sum())
            for mode, r in res.items():
                lay = render_roi(rend, cam, [body], occ, box, mode)
                for k in LAYERS:
                    ref, got = getattr(full, k)[..., sl[0], sl[1]], getattr(lay, k)
                    diff = ref != got
                    r[k] += int(diff.any(axis=0).sum() if diff.ndim == 3 else diff.sum())
                r["max_depth_diff_m"] = max(r["max_depth_diff_m"],
                                            float(np.abs(lay.depth - full.depth[sl]).max()))
        out[surface] = {"trials": trials, "roi_pixels": pixels, "person_pixels": person, "modes": res}
    return out


def gl_renderer_string() -> str:
    rend = R.get_worker_renderer()
    ctx = rend._holder.get("ctx")
    return "unknown" if ctx is None or ctx.osr is None else ctx.renderer_string()


def print_table(title: str, rows: dict) -> None:
    print(f"\n{title}")
    for k, v in rows.items():
        if isinstance(v, dict) and "median_ms" in v:
            print(f"  {k:44s} {v['median_ms']:8.2f} ms  (IQR {v['iqr_ms']:.2f}, n={v['n']})")
        else:
            print(f"  {k:44s} {v:8.2f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "render_roi.json")
    args = ap.parse_args()

    cam, _ = calibrate()
    rng = np.random.default_rng(0)
    body, occ = body_mesh(rng), occluders(rng)
    t0 = time.perf_counter()
    R.get_worker_renderer().render_layers(cam, [body], occ)
    first_ms = (time.perf_counter() - t0) * 1e3

    res = {
        "gl_renderer": gl_renderer_string(),
        "platform": {"python": platform.python_version(), "machine": platform.machine(),
                     "cpus": os.cpu_count(), "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM")},
        "mesh": {"person_vertices": int(len(body.vertices)), "person_faces": body.num_faces,
                 "occluder_faces": int(sum(m.num_faces for m in occ))},
        "first_render_ms (context + shaders + upload)": first_ms,
        "frame_vs_roi": bench_frame_vs_roi(cam, body, occ, args.repeats),
        "split_full_frame_ms": bench_split(cam, body, occ, args.repeats, None),
        "split_roi_32x64_ms": bench_split(cam, body, occ, args.repeats, centred_box(cam, body, 32, 64)),
        "new_mesh_per_call": bench_mesh_strategies(cam, body, occ, args.repeats),
        "roi_viewport": bench_viewport_strategies(cam, body, occ, args.repeats),
        "roi_exactness": roi_exactness(cam, args.trials),
    }
    print(f"GL: {res['gl_renderer']}; person {res['mesh']['person_vertices']} vertices / "
          f"{res['mesh']['person_faces']} faces, occluders {res['mesh']['occluder_faces']} faces")
    print(f"first render (context, shaders, upload): {first_ms:.0f} ms")
    print_table("render_layers per call (new vertex positions every call)", res["frame_vs_roi"])
    print_table("stages, full frame", res["split_full_frame_ms"])
    print_table("stages, ROI 32x64", res["split_roi_32x64_ms"])
    print_table("a new mesh per call (ROI 32x64)", res["new_mesh_per_call"])
    print_table("ROI windows of changing size", res["roi_viewport"])
    print("\nROI vs full frame: pixels that differ (of roi_pixels)")
    for surface, r in res["roi_exactness"].items():
        print(f"  {surface}: {r['trials']} scenes, {r['roi_pixels']} ROI px, {r['person_pixels']} person px")
        for mode, d in r["modes"].items():
            print(f"    {mode:8s} part {d['part']:5d}  mask {d['mask']:4d}  albedo {d['albedo']:5d}  "
                  f"depth {d['depth']:5d}  max |dz| {d['max_depth_diff_m'] * 1e3:.2f} mm")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"\nwrote {args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out}")
    R.get_worker_renderer().close()


if __name__ == "__main__":
    main()
