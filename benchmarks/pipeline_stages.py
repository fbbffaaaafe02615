"""Run time against error for the 2D pipeline stages, each variant against its
reference in the same run. Prints a table and writes benchmarks/results/pipeline_stages.json.

    python benchmarks/pipeline_stages.py [--repeats 30] [--device cpu|cuda]

Stages: thermal shader (float16/bfloat16/float32 against float64), JPEG q5
(kornia against libjpeg; region of interest against full frame), blur+noise+JPEG+
composite (ROI against full frame), water warp (kornia against OpenCV; warping
the composite against compositing already-warped layers), and the whole clip
(the default, fastest configuration against the all-reference one: full-frame
rendering, full mesh, full-frame post-processing; same seeds). Errors are in
8-bit levels. Frames are the real LTD frames when ../shared/data/ltd exists,
else procedural ones. Rendering alone: benchmarks/render_roi.py and
benchmarks/people_lod.py.
"""
from __future__ import annotations

import argparse
import functools
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.composite import screen_composite  # noqa: E402
from thermalsynth_torch.jpeg import jpeg_kornia, jpeg_opencv  # noqa: E402
from thermalsynth_torch.postprocess import degrade_and_composite, degrade_foreground  # noqa: E402
from thermalsynth_torch.shader import thermal_shade  # noqa: E402
from thermalsynth_torch.warp import water_warp, water_warp_opencv  # noqa: E402


def timed(fn, repeats: int) -> tuple[float, float, object]:
    """(median ms, interquartile range ms, last result)."""
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        ts.append((time.perf_counter() - t0) * 1e3)
    q = statistics.quantiles(ts, n=4) if len(ts) >= 4 else [min(ts), 0, max(ts)]
    return statistics.median(ts), q[2] - q[0], out


def errors(a, b) -> dict:
    a = torch.as_tensor(a).double().cpu()
    b = torch.as_tensor(b).double().cpu()
    d = (a - b).abs()
    mse = float((d**2).mean())
    return {"max_abs": float(d.max()), "mean_abs": float(d.mean()),
            "psnr_db": float("inf") if mse == 0 else 10 * np.log10(255**2 / mse)}


def frames_for_bench() -> np.ndarray:
    ltd = sorted((ROOT.parent / "shared" / "data" / "ltd").glob("*.jpg"))
    if len(ltd) >= 3:
        import cv2

        return np.stack([cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in ltd[:3]])
    from thermalsynth_torch.backgrounds import make_background_source

    return make_background_source(load_config()).clip(0, 3).frames


def person(frames_shape, device):
    t, h, w = frames_shape
    mask = torch.zeros(1, t, h, w, device=device)
    for i in range(t):
        mask[0, i, 150 + 12 * i: 200 + 12 * i, 80 - 5 * i: 95 - 5 * i] = 1
    return mask


REFERENCE_CLIP = ["scene.render_roi=false", "people.lod=default", "postprocess.use_roi=false"]
"""The all-reference clip: full-frame rendering, the full mesh at every distance,
post-processing of the full frame (JPEG and warp are libjpeg and OpenCV in both)."""


def whole_clip(n: int) -> list[dict]:
    """Default (fast) against all-reference clips of the same indices: ms per
    clip (median over clips) and the error of the warped samples, in levels."""
    import os

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from dataset_throughput import warm_backgrounds

    from thermalsynth_torch.dataset import ThermalSynthDataset

    runs = {}
    # "full mesh" isolates the level of detail: rendering and post-processing
    # on the ROI are bit-identical, so any error left in "default" is the LOD's.
    for name, ov in (("reference", REFERENCE_CLIP), ("default, full mesh", ["people.lod=default"]),
                     ("default", [])):
        ds = ThermalSynthDataset(load_config(None, ["motion.fall_ratio=1.0", *ov]), split="val", num_samples=n)
        for i in range(3):
            ds.sample(10**6 + i)  # model build, GL context
        warm_backgrounds(ds)  # the background cache, full as in a long run
        ts, clips = [], []
        for i in range(n):
            t0 = time.perf_counter()
            x, _ = ds.sample(i)
            ts.append((time.perf_counter() - t0) * 1e3)
            clips.append(x)
        q = statistics.quantiles(ts, n=4)
        runs[name] = (statistics.median(ts), q[2] - q[0], torch.stack(clips) * 255.0)
    ref = runs["reference"][2]
    return [{"stage": f"whole fall clip ({n} clips)",
             "variant": f"{name}{' (reference)' if name == 'reference' else ''}",
             "ms": ms, "iqr": iqr, **errors(out, ref)} for name, (ms, iqr, out) in runs.items()]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--clips", type=int, default=60, help="clips of the whole-clip comparison")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    dev = torch.device(args.device)
    torch.set_num_threads(1)
    cfg = load_config()
    bg_np = frames_for_bench()
    bg = torch.from_numpy(bg_np).float().to(dev)[None]  # (1, 3, H, W)
    mask = person(bg_np.shape, dev)
    rows = []

    # Shader: a 3-frame full-resolution albedo clip.
    g = torch.Generator().manual_seed(0)
    alb = torch.rand(3, 3, *bg_np.shape[1:], generator=g, dtype=torch.float64).to(dev)
    ms_ref, iqr_ref, ref = timed(lambda: thermal_shade(alb), args.repeats)
    rows.append({"stage": "shader", "variant": "float64 (reference)", "ms": ms_ref, "iqr": iqr_ref,
                 **errors(ref, ref)})
    for dt in (torch.float32, torch.float16, torch.bfloat16):
        for up in (True, False):
            if dt == torch.float32 and not up:
                continue
            a = alb.to(dt)
            ms, iqr, out = timed(functools.partial(thermal_shade, a, upcast=up), args.repeats)
            name = f"{str(dt).split('.')[-1]}{'' if dt == torch.float32 else (' upcast' if up else ' native')}"
            rows.append({"stage": "shader", "variant": name, "ms": ms, "iqr": iqr, **errors(out, ref)})

    # JPEG q5 on full frames: libjpeg reference vs kornia.
    ms_cv, iqr_cv, ref = timed(lambda: jpeg_opencv(bg, 5), args.repeats)
    rows.append({"stage": "jpeg q5 (3 frames)", "variant": "opencv libjpeg (reference)", "ms": ms_cv,
                 "iqr": iqr_cv, **errors(ref, ref)})
    ms, iqr, out = timed(lambda: jpeg_kornia(bg, 5), max(args.repeats // 3, 3))
    rows.append({"stage": "jpeg q5 (3 frames)", "variant": "kornia differentiable", "ms": ms, "iqr": iqr,
                 **errors(out, ref)})

    # Foreground chain (blur, noise, JPEG, composite): ROI against full frame.
    fg = 41.17 * mask
    for be in ("opencv", "kornia"):
        reps = args.repeats if be == "opencv" else max(args.repeats // 3, 3)
        chain = functools.partial(degrade_and_composite, fg, mask, bg, 1, jpeg_backend=be)
        ms_f, iqr_f, full = timed(functools.partial(chain, use_roi=False), reps)
        ms_r, iqr_r, roi = timed(functools.partial(chain, use_roi=True), reps)
        rows.append({"stage": f"blur+noise+jpeg+screen ({be})", "variant": "full frame (reference)", "ms": ms_f,
                     "iqr": iqr_f, **errors(full, full)})
        rows.append({"stage": f"blur+noise+jpeg+screen ({be})", "variant": "region of interest", "ms": ms_r,
                     "iqr": iqr_r, **errors(roi, full)})

    # Water warp: OpenCV reference vs kornia.
    poly = cfg.warp.polygon
    ms_cv, iqr_cv, ref = timed(lambda: water_warp_opencv(bg_np, poly), args.repeats)
    rows.append({"stage": "water warp (3 frames)", "variant": "opencv warpPerspective (reference)", "ms": ms_cv,
                 "iqr": iqr_cv, **errors(ref, ref)})
    ms, iqr, out = timed(lambda: water_warp(bg[0], poly), args.repeats)
    rows.append({"stage": "water warp (3 frames)", "variant": "kornia warp_perspective", "ms": ms, "iqr": iqr,
                 **errors(out, ref)})

    # Warp order: the pipeline composites at camera resolution, then warps; the
    # alternative warps the degraded foreground and the background apart and
    # screens them at 185 x 115 (screen is not linear, so interpolation differs).
    def composite_then_warp():
        return water_warp(degrade_and_composite(fg, mask, bg, 1)[0], poly)

    def warp_then_composite():
        return screen_composite(water_warp(degrade_foreground(fg, mask, 1)[0], poly), water_warp(bg[0], poly))

    ms_a, iqr_a, ref = timed(composite_then_warp, args.repeats)
    ms_b, iqr_b, out = timed(warp_then_composite, args.repeats)
    rows.append({"stage": "composite/warp order", "variant": "composite, then warp (reference)", "ms": ms_a,
                 "iqr": iqr_a, **errors(ref, ref)})
    rows.append({"stage": "composite/warp order", "variant": "warp layers, then composite", "ms": ms_b,
                 "iqr": iqr_b, **errors(out, ref)})

    rows += whole_clip(args.clips)

    print(f"{'stage':34s} {'variant':36s} {'ms':>8s} {'iqr':>7s} {'max err':>9s} {'mean err':>9s} {'PSNR dB':>8s}")
    for r in rows:
        print(f"{r['stage']:34s} {r['variant']:36s} {r['ms']:8.2f} {r['iqr']:7.2f} {r['max_abs']:9.4f} "
              f"{r['mean_abs']:9.5f} {r['psnr_db']:8.1f}")
    out_dir = ROOT / "benchmarks" / "results"
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = {"device": str(dev), "torch": torch.__version__, "threads": torch.get_num_threads(),
            "frame_shape": list(bg_np.shape), "repeats": args.repeats}
    (out_dir / "pipeline_stages.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
