"""The GPU path in one run: EGL renderer, post-processing on CUDA against the
CPU, and whether the on-the-fly generator keeps a GPU busy in training.

Usage (on the GPU machine, from the repository root; under ten minutes)::

    bash benchmarks/gpu_check.sh                  # full sizes; --require-nvidia when nvidia-smi exists
    bash benchmarks/gpu_check.sh --quick          # tiny sizes (a 2-core CPU machine: ~2-3 min)
    .venv/bin/python benchmarks/gpu_check.py [--quick] [--device auto|cuda|cpu] [--require-nvidia]
        [--workers N] [--batches 32 256] [--only render,postprocess,train] [--out PATH]

Prints one table (check, item, value, verdict) and writes
``benchmarks/results/gpu_check.json`` (``--quick``: ``gpu_check_<device>_quick.json``).
Each check runs in its own ``try`` with a time limit (SIGALRM), so a failing
or slow check is one FAIL/TIMEOUT row and the others still run.

1. ``render``: the worker renderer (``render.get_worker_renderer``) on the
   platform of ``PYOPENGL_PLATFORM`` (egl): GL vendor / renderer / version
   strings (``--require-nvidia`` fails the check unless they name NVIDIA);
   ms per frame for N frames of a 27,552-face body (new vertices every frame,
   the default config's occluders), full frame and ROI by scissor. Pinhole
   consistency as in tests/test_render.py (no CPU reference can run on the
   same machine): silhouette box of a person-sized box on the quay (LTD
   camera, several positions) against the box of its projected vertices, max
   deviation in pixels (tolerance 1 px: pixel c samples u = c); interior
   points inside the mask; a square with edges at known sub-pixel u, v gives
   exactly columns 101..200, rows 51..120; the ROI render equals the full
   render's window bit for bit; depth within the mesh's z range.
2. ``postprocess``: ``ForegroundPipeline`` (blur, person noise, JPEG,
   composite: the default config's settings and composite) on the same inputs
   and seeds on CPU and CUDA, full frames (T = 3, 288 x 384) and stacked
   person ROIs (96 x 64), JPEG backend ``kornia`` (all torch, on the device)
   and ``opencv`` (libjpeg on the CPU between the GPU stages). Reports the max
   |CPU - CUDA| of the 8-bit-rounded outputs, the share of pixels differing by
   more than 1 level and frames/s on each device for batch 1 and 64.
   Asserted: at most 0.1 % of pixels differ by more than 1 level. The max is
   reported, not asserted: float sums in the blur and the DCT differ between
   devices in the last bits, and rounding before JPEG quantisation (quality
   5: steps of up to ~160 on a coefficient) can flip one coefficient, which
   moves a whole 8 x 8 block by many levels.
3. ``train``: AlexNet and ResNet-18 (``models.build_model``, what train.py
   builds; input [B, 3, 185, 115]), SGD lr 1e-3 momentum 0.9 (the paper
   preset), for each batch size: (gen) the DataLoader alone (default config,
   ``ThermalSynthDataset(block=B)``, ``num_workers`` = CPU cores - 1,
   persistent workers, pin_memory), clips/s after every worker delivered a
   batch; (b) training fed by that loader, images/s over a fixed number of
   steps; (a) the same steps fed from memory (the clips the loader produced,
   held on the device); ratio (b)/(a): 1 means the generator keeps the GPU
   busy. Model warm-up (cudnn, allocator) runs on memory batches first.

Without CUDA every CUDA row says "cuda: not available"; ``train`` then runs
on the CPU (``--device cpu``).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import signal
import statistics
import sys
import time
import traceback
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # before anything imports OpenGL

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# anny pulls in triton (anny -> roma -> torch._dynamo -> libtriton.so, its own LLVM). Loading that after
# Mesa's llvmpipe made a GL context in the same process segfaults (seen with Mesa 22.3 / LLVM 15), and the
# loader workers forked after the render check would do exactly that: so it is loaded first, here.
with contextlib.suppress(ImportError):
    import anny  # noqa: E402, F401

from thermalsynth_torch import load_config  # noqa: E402

FRAME = (288, 384)  # (height, width) pixels
NA = "cuda: not available"
HULL_TOL_PX = 0.02
"""A pixel centre this close to a silhouette edge may fall either side: GL snaps vertices to a sub-pixel
grid (8 bits on NVIDIA, 1/256 px; llvmpipe likewise) and computes in float32, camera.project in float64."""
ROWS: list[tuple[str, str, str, str]] = []  # (check, item, value, verdict)


def row(check: str, item: str, value, verdict: str = "") -> None:
    ROWS.append((check, item, str(value), verdict))
    print(f"  [{check}] {item}: {value} {verdict}", flush=True)


class CheckTimeout(Exception):
    pass


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise :class:`CheckTimeout` in the main thread after ``seconds`` (SIGALRM)."""
    def handler(signum, frame):
        raise CheckTimeout(f"time limit of {seconds:.0f} s reached")
    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, max(seconds, 1.0))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


# --------------------------------------------------------------------------- 1. renderer


def gl_strings() -> dict:
    """GL vendor, renderer and version of this process's worker renderer (context made by a render)."""
    from thermalsynth_torch.gl_context import _import_pyrender
    from thermalsynth_torch.render import get_worker_renderer

    ctx = get_worker_renderer()._holder.get("ctx")
    if ctx is None or ctx.osr is None:
        return {}
    _, gl = _import_pyrender()
    ctx.osr._platform.make_current()
    return {k: gl.glGetString(getattr(gl, f"GL_{k.upper()}")).decode() for k in ("vendor", "renderer", "version")}


def body_mesh(rng: np.random.Generator, centre=(3.0, 20.0, 0.875)):
    """A person-sized lumpy ellipsoid, 27,552 faces (the full anny mesh's order), random albedo and parts."""
    import trimesh

    from thermalsynth_torch.render import RenderMesh

    s = trimesh.creation.uv_sphere(count=[84, 84])
    v = s.vertices * (0.25, 0.2, 0.875) + centre
    return RenderMesh(v, s.faces, rng.random((len(s.faces), 3)), rng.integers(0, 8, len(s.faces)), "body")


def box_mesh(extents, centre, seed=0):
    import trimesh

    from thermalsynth_torch.render import RenderMesh

    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    rng = np.random.default_rng(seed)
    return RenderMesh(m.vertices, m.faces, rng.random((len(m.faces), 3)), np.arange(len(m.faces)) % 8, "box")


def hull_mismatch_px(mask: np.ndarray, uv: np.ndarray) -> tuple[int, float]:
    """Pixels where ``mask`` and the convex hull of ``uv`` (pixel centres at integers) disagree, and the
    largest distance of such a pixel centre from the hull's boundary, pixels (0.0 when none)."""
    import cv2

    hull = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    h, w = mask.shape
    ys, xs = np.mgrid[0:h, 0:w]
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    # Inside a convex polygon: on one side of every edge.
    e0, e1 = hull, np.roll(hull, -1, axis=0)
    cross = (e1[:, 0] - e0[:, 0])[None] * (pts[:, 1:2] - e0[None, :, 1]) \
        - (e1[:, 1] - e0[:, 1])[None] * (pts[:, 0:1] - e0[None, :, 0])
    inside = ((cross >= 0).all(axis=1) | (cross <= 0).all(axis=1)).reshape(h, w)
    bad = np.argwhere(inside != (mask > 0))
    if len(bad) == 0:
        return 0, 0.0
    c = hull.astype(np.float32).reshape(-1, 1, 2)
    dist = max(abs(cv2.pointPolygonTest(c, (float(x), float(y)), True)) for y, x in bad)
    return len(bad), float(dist)


def pinhole_deviation(n_positions: int) -> dict:
    """Rendered silhouettes against camera.project (see the module doc); deviations in pixels."""
    from thermalsynth_torch.camera import PinholeCamera, calibrate
    from thermalsynth_torch.render import RenderMesh, render_layers

    cam = calibrate()[0]
    rng = np.random.default_rng(1)
    size = np.array([0.5, 0.4, 1.75])
    bbox_dev, hull_dev, hull_px, inside, depth_ok = 0.0, 0.0, 0, 1.0, True
    for i in range(n_positions):
        # The first is tests/test_render.py's position; its bounding box is checked to 1 px there.
        X, Y = (3.0, 25.0) if i == 0 else (rng.uniform(0.5, 8.0), rng.uniform(15.0, 40.0))
        mesh = box_mesh(size, (X, Y, size[2] / 2))
        lay = render_layers(cam, [mesh])
        uv, z = cam.project(mesh.vertices)
        if i == 0:
            ys, xs = np.nonzero(lay.mask)
            lo, hi = uv.min(axis=0), uv.max(axis=0)
            bbox_dev = max(abs(xs.min() - lo[0]), abs(xs.max() - hi[0]), abs(ys.min() - lo[1]),
                           abs(ys.max() - hi[1]))
        n_bad, d_bad = hull_mismatch_px(lay.mask, uv)
        hull_px += n_bad
        hull_dev = max(hull_dev, d_bad)
        inner = (X, Y, size[2] / 2) + (rng.random((200, 3)) - 0.5) * size * 0.6
        px = np.round(cam.project(inner)[0]).astype(int)
        inside = min(inside, float(lay.mask[px[:, 1], px[:, 0]].mean()))
        d = lay.depth[lay.mask > 0]
        depth_ok &= bool(d.min() >= z.min() - 1e-3 and d.max() <= z.max() + 1e-3)
    # Pixel-centre convention: edges at u = 100.3, 200.2, v = 50.3, 120.2 -> columns 101..200, rows 51..120.
    sq_cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), cx=190.0, cy=140.0)
    zq = 10.0
    x0, x1 = (100.3 - 190.0) * zq / 500.0, (200.2 - 190.0) * zq / 500.0
    y0, y1 = (50.3 - 140.0) * zq / 500.0, (120.2 - 140.0) * zq / 500.0
    sq = RenderMesh.solid(np.array([(x0, y0, zq), (x1, y0, zq), (x1, y1, zq), (x0, y1, zq)]),
                          [[0, 1, 2], [0, 2, 3]], label=1)
    ys, xs = np.nonzero(render_layers(sq_cam, [sq]).mask)
    got = (int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max()))
    sq_dev = max(abs(a - b) for a, b in zip(got, (101, 200, 51, 120), strict=True))
    return {"bbox_dev_px": float(bbox_dev), "hull_mismatch_pixels": int(hull_px), "hull_mismatch_max_px": hull_dev,
            "interior_in_mask": inside, "depth_in_range": depth_ok, "square_edges": got,
            "square_max_dev_px": int(sq_dev)}


def check_render(args) -> dict:
    from thermalsynth_torch.camera import calibrate, projected_box
    from thermalsynth_torch.render import RenderMesh, get_worker_renderer
    from thermalsynth_torch.scene import HarbourScene
    from thermalsynth_torch.worker import occluder_meshes

    out: dict = {"PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM")}
    rend = get_worker_renderer()
    cam = calibrate()[0]
    rng = np.random.default_rng(0)
    body = body_mesh(rng)
    occ = occluder_meshes(HarbourScene.from_config(load_config("default")))
    t0 = time.perf_counter()
    rend.render_layers(cam, [body], occ)
    out["first_render_s"] = time.perf_counter() - t0
    out.update(gl_strings())
    gl_id = f"{out.get('vendor', '?')} | {out.get('renderer', '?')} | {out.get('version', '?')}"
    nvidia = "nvidia" in (out.get("vendor", "") + out.get("renderer", "")).lower()
    out["nvidia"] = nvidia
    verdict = "ok" if nvidia else ("FAIL (not NVIDIA)" if args.require_nvidia else "note: not NVIDIA")
    row("render", "GL vendor | renderer | version", gl_id, verdict)

    roi = projected_box(cam, body.vertices, FRAME, margin=8)
    n = args.render_frames
    for name, box in (("full frame", None), ("ROI by scissor", roi)):
        ts = []
        for i in range(n):
            sway = 0.02 * np.sin(i * 0.3) * (body.vertices[:, 2:3] - body.vertices[:, 2].min())
            v = body.vertices + np.concatenate([sway, np.zeros_like(sway), np.zeros_like(sway)], axis=1)
            m = RenderMesh(v, body.faces, body.face_albedo, body.face_label, "body")  # a new pose each frame
            t0 = time.perf_counter()
            rend.render_layers(cam, [m], occ, roi=box)
            ts.append(time.perf_counter() - t0)
        ms = statistics.median(ts) * 1e3
        out[f"ms_per_frame_{'full' if box is None else 'roi'}"] = ms
        row("render", f"ms/frame, {name} ({n} frames, {body.num_faces} faces + occluders)", f"{ms:.2f}")
    full = rend.render_layers(cam, [body], occ)
    part = rend.render_layers(cam, [body], occ, roi=roi)
    r, c = roi.slices()
    same = all(np.array_equal(getattr(part, k), getattr(full, k)[..., r, c])
               for k in ("albedo", "part", "mask", "depth"))
    out["roi_equals_full"] = same
    row("render", "ROI render == full render window (albedo, part, mask, depth)", same, "ok" if same else "FAIL")

    p = pinhole_deviation(args.pinhole_positions)
    out["pinhole"] = p
    hull_ok = p["hull_mismatch_max_px"] <= HULL_TOL_PX
    ok = hull_ok and p["bbox_dev_px"] <= 1.0 and p["square_max_dev_px"] == 0 and p["interior_in_mask"] == 1.0 \
        and p["depth_in_range"]
    row("render", f"pinhole: mask vs hull of projected vertices, {args.pinhole_positions} boxes: pixels off; "
        f"max dist of one from the edge, px (tol {HULL_TOL_PX})",
        f"{p['hull_mismatch_pixels']}; {p['hull_mismatch_max_px']:.4f}", "ok" if hull_ok else "FAIL")
    row("render", "pinhole: bbox dev px (tol 1); square cols/rows (expect 101,200,51,120); interior in mask; "
        "depth in range", f"{p['bbox_dev_px']:.3f}; {p['square_edges']}; {p['interior_in_mask']:.3f}; "
        f"{p['depth_in_range']}", "ok" if ok else "FAIL")
    out["ok"] = bool(ok and same and (nvidia or not args.require_nvidia))
    return out


# --------------------------------------------------------------------------- 2. post-processing


def postprocess_inputs(b: int, t: int, h: int, w: int, seed: int = 0):
    """Foreground (person ellipses, 20-160 levels, 0 off them), mask, smooth background (50-150 levels), seeds."""
    g = torch.Generator().manual_seed(seed)
    yy = torch.arange(h, dtype=torch.float32).view(1, 1, h, 1)
    xx = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w)
    cy = (0.3 + 0.4 * torch.rand(b, 1, 1, 1, generator=g)) * h + torch.arange(t).view(1, t, 1, 1) * 0.7
    cx = (0.3 + 0.4 * torch.rand(b, 1, 1, 1, generator=g)) * w
    ry, rx = max(h * 0.25, 4.0) * (0.5 + torch.rand(b, 1, 1, 1, generator=g)), max(w * 0.06, 2.0)
    mask = ((((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2) <= 1.0).float()
    fg = mask * (20.0 + 140.0 * torch.rand(b, t, h, w, generator=g))
    low = torch.nn.functional.interpolate(torch.rand(b, t, 6, 8, generator=g), size=(h, w), mode="bilinear",
                                          align_corners=False)
    bg = 50.0 + 100.0 * low
    seeds = torch.randint(0, 2**31 - 1, (b,), generator=g, dtype=torch.int64)
    return fg, mask, bg, seeds


def time_call(fn, device: torch.device, min_repeats: int, max_s: float) -> float:
    """Median seconds per call of ``fn`` (one warm-up call first)."""
    fn()
    sync(device)
    ts: list[float] = []
    t_end = time.perf_counter() + max_s
    while len(ts) < min_repeats or (time.perf_counter() < t_end and len(ts) < 50):
        t0 = time.perf_counter()
        fn()
        sync(device)
        ts.append(time.perf_counter() - t0)
        if time.perf_counter() > t_end and len(ts) >= 1:
            break
    return statistics.median(ts)


def check_postprocess(args) -> dict:
    from thermalsynth_torch.postprocess import ForegroundPipeline, composite_mode

    cfg = load_config("default")
    comp = composite_mode(cfg.shader)
    cuda = torch.cuda.is_available()
    out: dict = {"composite": comp, "cpu_threads": torch.get_num_threads(), "cases": {}}
    shapes = {"full frames 3x288x384": (3, *FRAME), "stacked ROIs 3x96x64": (3, 96, 64)}
    all_ok = True
    for backend in ("kornia", "opencv"):
        pipe = ForegroundPipeline.from_config(cfg.postprocess, comp)
        pipe.params["jpeg_backend"] = backend
        pipe.use_roi = False  # the inputs are frames or already-cut ROIs
        for sname, (t, h, w) in shapes.items():
            # Agreement on the largest batch; throughput on every batch size.
            fg, mask, bg, seeds = postprocess_inputs(max(args.pp_batches), t, h, w)
            key = f"{backend} | {sname}"
            res: dict = {}
            ref = pipe(fg, mask, bg, seeds).round()
            if cuda:
                dev = torch.device("cuda")
                got = pipe(fg.to(dev), mask.to(dev), bg.to(dev), seeds.to(dev)).round().cpu()
                diff = (got - ref).abs()
                res.update(max_abs_levels=float(diff.max()), share_gt1=float((diff > 1).float().mean()),
                           share_gt0=float((diff > 0).float().mean()))
                ok = res["share_gt1"] <= 1e-3
                all_ok &= ok
                row("postprocess", f"{key}: cpu vs cuda max |diff| levels; share >1 level; share >0 (B={len(fg)})",
                    f"{res['max_abs_levels']:.0f}; {100 * res['share_gt1']:.4f} %; {100 * res['share_gt0']:.4f} %",
                    "ok (<=0.1 % >1 level)" if ok else "FAIL (>0.1 % of pixels >1 level)")
            else:
                row("postprocess", f"{key}: cpu vs cuda agreement", NA)
            for b in args.pp_batches:
                for dname in ("cpu", "cuda"):
                    if dname == "cuda" and not cuda:
                        row("postprocess", f"{key}: frames/s cuda B={b}", NA)
                        continue
                    dev = torch.device(dname)
                    x = [a[:b].to(dev) for a in (fg, mask, bg, seeds)]
                    s = time_call(lambda x=x, pipe=pipe: pipe(*x), dev, args.pp_repeats, args.pp_seconds)
                    fps = b * t / s
                    res[f"fps_{dname}_b{b}"] = fps
                    row("postprocess", f"{key}: frames/s {dname} B={b}", f"{fps:.0f}")
            out["cases"][key] = res
    out["ok"] = bool(all_ok)
    return out


# --------------------------------------------------------------------------- 3. training throughput


def _worker_init(_: int) -> None:
    torch.set_num_threads(1)
    ds = torch.utils.data.get_worker_info().dataset
    from thermalsynth_torch.sample import _background

    st = ds._worker()  # body model, scene, GL context come at the first sample; backgrounds now
    for i in range(min(len(st.source), ds.config.dataset.background_cache)):
        _background(st, ds.config, i)


def make_loader(cfg, batch: int, workers: int):
    from thermalsynth_torch.dataset import ThermalSynthDataset

    ds = ThermalSynthDataset(cfg, split="train", block=batch)
    kw = dict(persistent_workers=True, prefetch_factor=2, worker_init_fn=_worker_init,
              multiprocessing_context="fork") if workers > 0 else {}
    return torch.utils.data.DataLoader(ds, batch_size=batch, num_workers=workers,
                                       pin_memory=torch.cuda.is_available(), **kw)


def sgd_step_fn(model, opt):
    def step(x, y):
        loss = torch.nn.functional.cross_entropy(model(x), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return step


def timed_steps(step, batches, steps: int, max_s: float, device: torch.device) -> dict:
    """Images/s over ``steps`` steps (fewer when ``max_s`` runs out) from the iterator ``batches``."""
    sync(device)
    t0 = time.perf_counter()
    seen = done = 0
    for _ in range(steps):
        x, y = next(batches)
        x, y = x.to(device, non_blocking=True), y.to(device, non_blocking=True)
        step(x, y)
        seen += len(y)
        done += 1
        if time.perf_counter() - t0 > max_s:
            break
    sync(device)
    dt = time.perf_counter() - t0
    return {"images_per_s": seen / dt, "steps": done, "seconds": dt}


def memory_feed(x: torch.Tensor, y: torch.Tensor, batch: int):
    """Batches cut from clips held on the device, in a fixed shuffled order, cycled."""
    n = len(x) // batch * batch
    perm = torch.randperm(len(x), generator=torch.Generator().manual_seed(0))[:n].to(x.device)
    while True:
        for i in range(0, n, batch):
            idx = perm[i:i + batch]
            yield x[idx], y[idx]


def build_bodies() -> float:
    """Build every LOD's anny model in this process; seconds. Forked loader workers inherit them instead of
    each building its own, and on a fresh machine (empty ``$ANNY_CACHE_DIR``) the one cold build, which
    uses Warp, runs here rather than in 15 workers racing for the cache."""
    from thermalsynth_torch.people import LOD_LEVELS, _lod_model

    t0 = time.perf_counter()
    for lod in LOD_LEVELS:
        _lod_model(lod, "cpu")
    return time.perf_counter() - t0


def check_train(args, device: torch.device, deadline: float) -> dict:
    from thermalsynth_torch.models import build_model

    cfg = load_config("default", args.overrides)
    workers = args.workers
    out: dict = {"device": str(device), "workers": workers, "batches": {}}
    out["body_models_s"] = build_bodies()
    row("train", "anny body models built in the parent (every LOD; inherited by the workers)",
        f"{out['body_models_s']:.1f} s")
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
    else:
        row("train", "device", f"cpu ({NA})")
    for batch in args.batches:
        if time.perf_counter() > deadline - 10:
            row("train", f"B={batch}", "skipped: out of time", "TIMEOUT")
            continue
        res: dict = {}
        out["batches"][batch] = res
        loader = make_loader(cfg, batch, workers)
        it = iter(loader)
        t0 = time.perf_counter()
        xs, ys = [], []
        # Warm-up: every worker starts, builds its state, fills its background cache, delivers a batch.
        for _ in range(max(workers, 1)):
            x, y = next(it)
            xs.append(x)
            ys.append(y)
        res["loader_start_s"] = time.perf_counter() - t0
        row("train", f"B={batch}: loader start, {workers} workers (first batch from each)",
            f"{res['loader_start_s']:.1f} s")
        # Models built and warmed up (cudnn autotune, allocator) before the generator is timed, so that
        # nothing lets the loader's prefetch buffer refill between the generator and the on-the-fly runs.
        warm = (torch.cat(xs).to(device), torch.cat(ys).to(device))
        models = {}
        for name in args.models:
            torch.manual_seed(0)
            model = build_model(name, 2, cfg.clip.n_frames).to(device).train()
            step = sgd_step_fn(model, torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9))
            timed_steps(step, memory_feed(*warm, min(batch, len(warm[1]))), args.warmup_steps, 1e9, device)
            models[name] = step
        # The generator alone; its clips become the in-memory feed.
        t0 = time.perf_counter()
        clips = n_gen = 0
        while n_gen < args.gen_batches and time.perf_counter() - t0 < args.gen_seconds:
            x, y = next(it)
            clips += len(y)
            n_gen += 1
            if sum(len(a) for a in ys) < args.pool:
                xs.append(x)
                ys.append(y)
        gen = clips / (time.perf_counter() - t0)
        res["generator_clips_per_s"] = gen
        row("train", f"B={batch}: generator alone, clips/s ({n_gen} batches)", f"{gen:.1f}")
        x_mem = torch.cat(xs)[: args.pool].to(device)
        y_mem = torch.cat(ys)[: args.pool].to(device)
        res["memory_pool_clips"] = len(y_mem)
        # (b) every model on the fly, right after the generator (its prefetch buffer drained), then (a).
        for name, step in models.items():
            if time.perf_counter() > deadline - 5:
                row("train", f"B={batch} {name}: on the fly", "skipped: out of time", "TIMEOUT")
                continue
            res[name] = {"on_the_fly": timed_steps(step, it, args.steps, args.variant_seconds, device)}
        # The workers end before the memory-fed runs, so that they take no core from the main process.
        del it, loader
        for name, step in models.items():
            if name not in res or time.perf_counter() > deadline - 5:
                row("train", f"B={batch} {name}: from memory", "skipped: out of time", "TIMEOUT")
                continue
            memr = timed_steps(step, memory_feed(x_mem, y_mem, min(batch, len(y_mem))), args.steps,
                               args.variant_seconds, device)
            fly = res[name]["on_the_fly"]
            ratio = fly["images_per_s"] / memr["images_per_s"]
            res[name].update(memory=memr, ratio_b_over_a=ratio)
            row("train", f"B={batch} {name}: (a) from memory, images/s ({memr['steps']} steps)",
                f"{memr['images_per_s']:.1f}")
            row("train", f"B={batch} {name}: (b) on the fly, images/s ({fly['steps']} steps)",
                f"{fly['images_per_s']:.1f}")
            row("train", f"B={batch} {name}: ratio (b)/(a)", f"{ratio:.3f}",
                "generator keeps up" if ratio >= 0.9 else "generator limits training")
        del models, warm, x_mem, y_mem
        if device.type == "cuda":
            torch.cuda.empty_cache()
    out["ok"] = True
    return out


# --------------------------------------------------------------------------- driver


def run_check(name: str, limit: float, fn, results: dict) -> None:
    print(f"== {name} (limit {limit:.0f} s)", flush=True)
    t0 = time.perf_counter()
    try:
        with time_limit(limit):
            res = fn()
        status = "ok" if res.get("ok", True) else "FAIL"
    except CheckTimeout as e:
        res, status = {"error": str(e)}, "TIMEOUT"
        row(name, "check", str(e), "TIMEOUT")
    except Exception as e:  # one failing check must not stop the others
        res, status = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}, "FAIL"
        row(name, "check", f"{type(e).__name__}: {e}".splitlines()[0][:200], "FAIL")
        traceback.print_exc()
    res["status"], res["seconds"] = status, time.perf_counter() - t0
    results[name] = res


def print_table() -> None:
    heads = ("check", "item", "value", "verdict")
    widths = [max(len(h), *(len(r[i]) for r in ROWS)) for i, h in enumerate(heads)]
    line = "  ".join("-" * w for w in widths)
    print("\n" + "  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True)))
    print(line)
    for r in ROWS:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)))
    print(line, flush=True)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (CPU test of the script)")
    ap.add_argument("--device", default="auto", choices=("auto", "cuda", "cpu"), help="device for the training check")
    ap.add_argument("--require-nvidia", action="store_true", help="fail the render check unless GL is NVIDIA's")
    ap.add_argument("--only", default="render,postprocess,train", help="comma-separated checks to run")
    ap.add_argument("--workers", type=int, default=None, help="DataLoader workers (default: CPU cores - 1)")
    ap.add_argument("--batches", type=int, nargs="+", default=None, help="training batch sizes (default 32 256)")
    ap.add_argument("--models", nargs="+", default=["alexnet", "resnet18"])
    ap.add_argument("--budget", type=float, default=560.0, help="seconds for all checks together")
    ap.add_argument("--out", default=None, help="JSON path (default benchmarks/results/gpu_check.json)")
    a = ap.parse_args(argv)
    cores = os.cpu_count() or 1
    a.workers = max(cores - 1, 1) if a.workers is None else a.workers
    if a.quick:
        a.batches = a.batches or [4, 8]
        a.render_frames, a.pinhole_positions = 10, 3
        a.pp_batches, a.pp_repeats, a.pp_seconds = [1, 4], 1, 1.0
        a.gen_batches, a.gen_seconds, a.pool = 3, 20.0, 16
        a.steps, a.warmup_steps, a.variant_seconds = 3, 1, 10.0
        a.overrides = ["background.n_clips=4"]  # a small background cache fills fast
        a.limits = {"render": 60, "postprocess": 60, "train": 150}
    else:
        a.batches = a.batches or [32, 256]
        a.render_frames, a.pinhole_positions = 200, 10
        a.pp_batches, a.pp_repeats, a.pp_seconds = [1, 64], 3, 3.0
        a.gen_batches, a.gen_seconds, a.pool = 10**6, 20.0, 1024
        # One H100 + 16 cores, estimated: render ~10 s, postprocess ~40 s, train ~300 s (cold anny build
        # ~50 s; per batch size: loader start 15-30 s, generator 20 s, 2 x 25 s on the fly, 2 x <= 25 s
        # from memory): about 6 min with start-up, inside the 560 s budget and the .sh's 590 s timeout.
        a.steps, a.warmup_steps, a.variant_seconds = 300, 5, 25.0
        a.overrides = []
        a.limits = {"render": 60, "postprocess": 90, "train": 420}
    return a


def main(argv=None) -> int:
    args = parse_args(argv)
    # All cores to the main process (CPU post-processing, CPU training); loader workers take one each.
    torch.set_num_threads(os.cpu_count() or 1)
    t_start = time.perf_counter()
    cuda = torch.cuda.is_available()
    device = torch.device("cuda" if (args.device == "auto" and cuda) else ("cpu" if args.device == "auto"
                                                                            else args.device))
    if device.type == "cuda" and not cuda:
        print("--device cuda asked for but CUDA is not available", file=sys.stderr)
        return 2
    results: dict = {"host": platform.node(), "python": sys.version.split()[0], "torch": torch.__version__,
                     "cuda_available": cuda, "gpu": torch.cuda.get_device_name(0) if cuda else None,
                     "cpu_cores": os.cpu_count(), "quick": args.quick, "args": {k: v for k, v in vars(args).items()},
                     "checks": {}}
    row("env", "torch | cuda | gpu", f"{torch.__version__} | {torch.version.cuda} | "
        f"{torch.cuda.get_device_name(0) if cuda else NA}")
    row("env", "CPU cores | DataLoader workers | training device", f"{os.cpu_count()} | {args.workers} | {device}")
    only = set(args.only.split(","))
    checks = [("render", lambda: check_render(args)),
              ("postprocess", lambda: check_postprocess(args)),
              ("train", lambda: check_train(args, device, t_start + args.budget))]
    for name, fn in checks:
        if name not in only:
            continue
        left = args.budget - (time.perf_counter() - t_start)
        if left < 5:
            row(name, "check", "skipped: total budget spent", "TIMEOUT")
            results["checks"][name] = {"status": "TIMEOUT"}
            continue
        run_check(name, min(args.limits[name], left), fn, results["checks"])
    results["total_s"] = time.perf_counter() - t_start
    results["table"] = [dict(zip(("check", "item", "value", "verdict"), r, strict=True)) for r in ROWS]
    row("env", "total seconds", f"{results['total_s']:.0f}")
    print_table()
    out = Path(args.out) if args.out else ROOT / "benchmarks" / "results" / (
        f"gpu_check_{device.type}_quick.json" if args.quick else "gpu_check.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1, default=str))
    print(f"wrote {out}")
    bad = [k for k, v in results["checks"].items() if v.get("status") != "ok"]
    if bad:
        print(f"checks not ok: {', '.join(bad)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
