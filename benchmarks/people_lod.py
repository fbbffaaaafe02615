"""Levels of detail of the anny bodies: size, skinning time and silhouette error.

    python benchmarks/people_lod.py [--repeats 20] [--phenotypes 4] [--threads N]

For each LOD of thermalsynth_torch.people.LOD_LEVELS: vertex and face counts,
model load time (from anny's cache), the time of ``BodyModel.posed_meshes``
for a batch of 3 poses (median of --repeats runs; "new" = a phenotype not seen
before, so its blend shapes and rest skeleton are computed too, as for every
clip of the dataset; "cached" = the same phenotype again), and the silhouette
difference against the full mesh. Silhouettes: the meshes seen by a pinhole
camera (f = 1000 px, on the person's mid-height, looking horizontally at it
from the front, the side and 45 deg) at several distances (20 m and 60 m are
~85 px and ~30 px tall figures), every projected triangle filled with
cv2.fillConvexPoly at image scale (1/16 px vertex precision); reported: mask
IoU against the full mesh and the number of differing pixels (mean and worst
over phenotypes x poses x views). Prints a table and writes
benchmarks/results/people_lod.json.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch import people  # noqa: E402

FOCAL_PX = 1000.0
DISTANCES_M = (5.0, 8.0, 10.0, 12.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0)
VIEW_YAWS_DEG = (0.0, 45.0, 90.0)
_SHIFT = 4  # fillConvexPoly sub-pixel bits
JITTER_PX = 0.25  # reference: the full mesh moved by this much on screen


def bench_poses() -> list[people.Pose]:
    """Three frames of a fall: standing, tipping forward, tumbling."""
    r = math.radians
    return [
        {},
        {"spine": people.spine_bend(r(30)), "l_shoulder": people.shoulder_flex(r(100)),
         "r_shoulder": people.shoulder_flex(r(60)), "l_hip": people.hip_flex(r(30)),
         "l_knee": people.knee_bend(r(60))},
        {"spine": people.spine_bend(r(60)), "chest": people.spine_bend(r(20)),
         "l_shoulder": people.shoulder_abduct(r(120), "l"), "r_shoulder": people.shoulder_abduct(r(90), "r"),
         "l_elbow": people.elbow_bend(r(60)), "l_hip": people.hip_flex(r(80)),
         "r_hip": people.hip_flex(r(20)), "l_knee": people.knee_bend(r(100)),
         "r_knee": people.knee_bend(r(30)), "l_ankle": (r(-30), 0.0, 0.0)},
    ]


def silhouette(vertices: np.ndarray, faces: np.ndarray, centre: np.ndarray, yaw_deg: float,
               distance_m: float, size: int) -> np.ndarray:
    """uint8 (size, size) mask of a mesh seen from ``distance_m`` at ``yaw_deg`` (0 = front)."""
    yaw = math.radians(yaw_deg)
    view_dir = np.array([math.sin(yaw), math.cos(yaw), 0.0])  # camera sits at centre + d * view_dir
    forward = -view_dir
    right = np.cross(forward, [0.0, 0.0, 1.0])
    down = np.cross(forward, right)
    rel = vertices.astype(np.float64) - (centre + distance_m * view_dir)
    x, y, z = rel @ right, rel @ down, rel @ forward
    uv = np.stack([FOCAL_PX * x / z, FOCAL_PX * y / z], 1) + size / 2.0
    tri = np.round(uv[faces] * (1 << _SHIFT)).astype(np.int32)
    mask = np.zeros((size, size), np.uint8)
    for t in tri:
        cv2.fillConvexPoly(mask, t, 1, lineType=cv2.LINE_8, shift=_SHIFT)
    return mask


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--phenotypes", type=int, default=4)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "people_lod.json")
    args = parser.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    rng = np.random.default_rng(2024)
    body = people.BodyModel()
    load_s = {}
    for lod in people.LOD_LEVELS:  # first use builds (here: loads from anny's cache) the model
        t0 = time.perf_counter()
        body.vertex_part(lod)
        load_s[lod] = time.perf_counter() - t0
    phenotypes = [people.sample_phenotype(rng, body) for _ in range(args.phenotypes)]
    poses = bench_poses()

    rows = []
    meshes = {}
    for lod in people.LOD_LEVELS:
        meshes[lod] = [body.posed_meshes(ph, poses, lod=lod) for ph in phenotypes]
        fresh = iter(np.random.default_rng(7).uniform(0.05, 0.95, (args.repeats + 1, 6)))
        new_ms = median_ms(lambda fresh=fresh, lod=lod: body.posed_meshes(people.Phenotype(*next(fresh)), poses,
                                                                          lod=lod), args.repeats)
        cached_ms = median_ms(lambda lod=lod: body.posed_meshes(phenotypes[0], poses, lod=lod), args.repeats)
        m = meshes[lod][0][0]
        rows.append({"lod": lod, "vertices": int(m.vertices.shape[0]), "faces": int(m.faces.shape[0]),
                     "load_s": round(load_s[lod], 3), "posed3_new_ms": round(new_ms, 2),
                     "posed3_cached_ms": round(cached_ms, 2),
                     "height_m_mean": round(float(np.mean([ms[0].height_m for ms in meshes[lod]])), 4)})

    # Reference masks once; "jitter" = the full mesh moved sideways by JITTER_PX,
    # a sub-pixel placement change: LODs that differ less than it are negligible.
    full = meshes["default"]
    cases = []  # (phenotype i, pose j, yaw, distance, size, centre, ref mask)
    jitter = {}
    for d in DISTANCES_M:
        jit_diffs = []
        for i, ref_set in enumerate(full):
            for j, ref in enumerate(ref_set):
                centre = np.array([0.0, 0.0, ref.height_m / 2.0])
                size = int(FOCAL_PX * 2.8 / d) + 16
                for yaw in VIEW_YAWS_DEG:
                    a = silhouette(ref.vertices, ref.faces, centre, yaw, d, size).astype(bool)
                    cases.append((i, j, yaw, d, size, centre, a))
                    side = np.array([math.cos(math.radians(yaw)), -math.sin(math.radians(yaw)), 0.0])
                    moved = ref.vertices + side * (JITTER_PX * d / FOCAL_PX)
                    b = silhouette(moved, ref.faces, centre, yaw, d, size).astype(bool)
                    jit_diffs.append(int(np.logical_xor(a, b).sum()))
        jitter[f"{d:g}m"] = round(float(np.mean(jit_diffs)), 1)

    for row in rows:
        lod = row["lod"]
        keys = ("iou", "diff", "area", "area_ratio", "h")
        stats: dict[float, dict[str, list]] = {d: {k: [] for k in keys} for d in DISTANCES_M}
        for i, j, yaw, d, size, centre, a in cases:
            cand = meshes[lod][i][j]
            b = silhouette(cand.vertices, cand.faces, centre, yaw, d, size).astype(bool)
            union = np.logical_or(a, b).sum()
            st = stats[d]
            st["iou"].append(float(np.logical_and(a, b).sum() / union) if union else 1.0)
            st["diff"].append(int(np.logical_xor(a, b).sum()))
            st["area"].append(int(a.sum()))
            st["area_ratio"].append(float(b.sum() / max(int(a.sum()), 1)))
            st["h"].append(FOCAL_PX * full[i][0].height_m / d)
        row["silhouette"] = {
            f"{d:g}m": {
                "height_px_mean": round(float(np.mean(st["h"])), 1),
                "area_px_mean": round(float(np.mean(st["area"])), 1),
                "area_ratio_mean": round(float(np.mean(st["area_ratio"])), 4),
                "iou_mean": round(float(np.mean(st["iou"])), 4), "iou_min": round(float(np.min(st["iou"])), 4),
                "diff_px_mean": round(float(np.mean(st["diff"])), 1), "diff_px_max": int(np.max(st["diff"])),
                "jitter_diff_px_mean": jitter[f"{d:g}m"],
            }
            for d, st in stats.items()
        }

    head = f"{'lod':<22}{'verts':>7}{'faces':>7}{'load s':>8}{'new ms':>8}{'cach ms':>8}"
    head += "".join(f"{'IoU/dpx@' + k:>22}" for k in rows[0]["silhouette"])
    print(head)
    for row in rows:
        line = (f"{row['lod']:<22}{row['vertices']:>7}{row['faces']:>7}{row['load_s']:>8.2f}"
                f"{row['posed3_new_ms']:>8.2f}{row['posed3_cached_ms']:>8.2f}")
        for s in row["silhouette"].values():
            line += f"{s['iou_mean']:>9.4f}/{s['iou_min']:.3f}/{s['diff_px_mean']:>5.1f}"
        print(line)
    heights = {k: v["height_px_mean"] for k, v in rows[0]["silhouette"].items()}
    print("mean figure height px:", heights, "  (IoU mean/min/diff px mean per distance)")
    jitter_px = {k: v["jitter_diff_px_mean"] for k, v in rows[0]["silhouette"].items()}
    print(f"differing px of the full mesh moved {JITTER_PX} px:", jitter_px)

    # Rule: at each distance, the coarsest LOD whose mean differing pixels stay
    # below those of the JITTER_PX move of the full mesh.
    recommended = {}
    for key, h in heights.items():
        ok = [r["lod"] for r in rows
              if r["silhouette"][key]["diff_px_mean"] <= r["silhouette"][key]["jitter_diff_px_mean"]]
        recommended[key] = {"height_px": h, "coarsest_negligible_lod": ok[-1]}
        print(f"{key:>4} ({h:6.1f} px): coarsest LOD within the {JITTER_PX} px jitter: {ok[-1]}")

    result = {
        "description": __doc__.strip().splitlines()[0],
        "focal_px": FOCAL_PX, "distances_m": list(DISTANCES_M), "view_yaws_deg": list(VIEW_YAWS_DEG),
        "phenotypes": [ph.__dict__ for ph in phenotypes], "poses": [{k: list(v) for k, v in p.items()} for p in poses],
        "torch_threads": torch.get_num_threads(), "machine": platform.processor() or platform.machine(),
        "chosen_thresholds_px": [list(t) for t in people.LOD_THRESHOLDS_PX],
        "jitter_px": JITTER_PX,
        "recommended": recommended,
        "lods": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
