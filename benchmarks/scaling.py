"""How the time per clip grows with the frame count, the camera image size and
the number of people. Prints tables and writes benchmarks/results/scaling.json.

    python benchmarks/scaling.py [-n 150] [--frames 1 3 6 12] [--scales 0.5 1 2] [--people 1 2 4 8]

* frames: ``clip.n_frames`` (the default mix, one process, background cache warm);
* image size: the camera at ``scale`` x 384 x 288, with every pixel coordinate
  of the config (calibration points, water polygon, occluders) scaled along,
  so the scene is the same; the sample stays 185 x 115;
* people: the Dataset puts one person in a clip; for N people the per-person
  stages are timed directly: N bodies skinned in 3 poses and rendered together
  in one pass per frame, in the union of their boxes.

Worker memory (resident set after warm-up and after 10,000 clips) is in
benchmarks/dataset_throughput.py ``--long`` and tests/test_stress.py.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from dataset_throughput import warm_backgrounds  # noqa: E402


def ms_per_clip(overrides: list[str], n: int) -> dict:
    ds = ThermalSynthDataset(load_config(None, overrides), num_samples=n, return_meta=True)
    for i in range(3):
        ds.sample(10**6 + i)
    warm_backgrounds(ds)
    ts, stages = [], {}
    for i in range(n):
        t0 = time.perf_counter()
        _, _, meta = ds.sample(i)
        ts.append((time.perf_counter() - t0) * 1e3)
        for k, v in meta["timings_ms"].items():
            stages[k] = stages.get(k, 0.0) + v / n
    return {"ms_median": statistics.median(ts), "ms_mean": statistics.fmean(ts), "stage_ms_mean": stages}


def scaled_overrides(scale: float) -> list[str]:
    d = load_config().to_dict()

    def pts(p):
        return json.dumps([[round(x * scale, 3), round(y * scale, 3)] for x, y in p])

    return [f"camera.width={round(384 * scale)}", f"camera.height={round(288 * scale)}",
            f"scene.image_points={pts(d['scene']['image_points'])}", f"warp.polygon={pts(d['warp']['polygon'])}",
            "scene.occluder_polygons=" + json.dumps([json.loads(pts(p)) for p in d["scene"]["occluder_polygons"]])]


def people_cost(n_people: int, repeats: int) -> dict:
    """Skin ``n_people`` bodies (3 poses each) and render them together, 3 frames."""
    from thermalsynth_torch.camera import projected_box
    from thermalsynth_torch.motion import MotionParams, sample_motion
    from thermalsynth_torch.people import sample_phenotype
    from thermalsynth_torch.render import RenderMesh, get_worker_renderer
    from thermalsynth_torch.sample import occluder_meshes, pose_person, union_box

    ds = ThermalSynthDataset(load_config(), num_samples=1)
    st = ds._worker()
    cfg = ds.config
    rng = np.random.default_rng(0)
    params = MotionParams(wall_batter_m=cfg.scene.wall_batter_m)
    skin_ms, render_ms = [], []
    rend = get_worker_renderer()
    occ = occluder_meshes(st.scene)
    frame = st.scene.frame_size
    for r in range(repeats + 1):
        drawn = []
        for _ in range(n_people):
            phen = sample_phenotype(rng)
            drawn.append((phen, sample_motion("walk", rng, params, 3, phen.height_m)))
        t0 = time.perf_counter()
        people = [pose_person(cfg, st, "walk", phen, m) for phen, m in drawn]
        t1 = time.perf_counter()
        box = union_box([projected_box(st.scene.camera, v, frame, 4) for p in people for v in p.vertices_world])
        for f in range(3):
            meshes = [RenderMesh(p.vertices_world[f], p.faces, np.full((len(p.faces), 3), 0.5, np.float32),
                                 p.face_part.astype(np.int16), name=f"person {i}") for i, p in enumerate(people)]
            rend.render_layers(st.scene.camera, meshes, occ, roi=box)
        t2 = time.perf_counter()
        if r:  # the first round builds models and the context
            skin_ms.append((t1 - t0) * 1e3)
            render_ms.append((t2 - t1) * 1e3)
    return {"people": n_people, "skin_ms": statistics.median(skin_ms), "render_ms": statistics.median(render_ms)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=150)
    ap.add_argument("--frames", type=int, nargs="*", default=[1, 3, 6, 12])
    ap.add_argument("--scales", type=float, nargs="*", default=[0.5, 1.0, 2.0])
    ap.add_argument("--people", type=int, nargs="*", default=[1, 2, 4, 8])
    args = ap.parse_args()
    torch.set_num_threads(1)
    res: dict = {"meta": {"torch": torch.__version__, "cpu_count": os.cpu_count(), "n": args.n}}

    res["frames"] = {t: ms_per_clip([f"clip.n_frames={t}"], args.n) for t in args.frames}
    print("frames per clip   ms/clip (median, mean)   stage ms per clip")
    for t, r in res["frames"].items():
        st = " ".join(f"{k}={v:.1f}" for k, v in r["stage_ms_mean"].items())
        print(f"{t:15d}   {r['ms_median']:7.1f} {r['ms_mean']:7.1f}   {st}")

    res["image_size"] = {}
    for s in args.scales:
        res["image_size"][f"{round(384 * s)}x{round(288 * s)}"] = ms_per_clip(scaled_overrides(s), args.n)
    print("\ncamera image   ms/clip (median, mean)   stage ms per clip")
    for k, r in res["image_size"].items():
        st = " ".join(f"{a}={v:.1f}" for a, v in r["stage_ms_mean"].items())
        print(f"{k:12s}   {r['ms_median']:7.1f} {r['ms_mean']:7.1f}   {st}")

    res["people"] = [people_cost(p, 10) for p in args.people]
    print("\npeople   skin ms (3 poses)   render ms (3 frames)")
    for r in res["people"]:
        print(f"{r['people']:6d}   {r['skin_ms']:17.1f}   {r['render_ms']:19.1f}")

    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "scaling.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
