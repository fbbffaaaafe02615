"""Where one worker's milliseconds go: cProfile over ``-n`` clips of the default
mix in one process (one torch thread, background cache warmed where the config keeps one), grouped by
pipeline stage and by function. Prints tables and writes
benchmarks/results/profile_worker.json; docs/profile.md is written from it.

    python benchmarks/profile_worker.py [-n 300] [--top 25] [--config C] [overrides ...]

``--config`` defaults to configs/default.yaml (the shipped default mix);
``builtin`` takes the built-in defaults the paper presets start from.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from dataset_throughput import warm_backgrounds  # noqa: E402

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=300)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--config", default=str(ROOT / "configs" / "default.yaml"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(None if args.config == "builtin" else args.config, args.overrides)
    ds = ThermalSynthDataset(cfg, num_samples=args.n, return_meta=True)
    for i in range(5):
        ds.sample(10**6 + i)
    warm_backgrounds(ds)

    # Unprofiled first: the stage split of the sample's own timers, and the true rate.
    stages: dict[str, float] = {}
    t0 = time.perf_counter()
    kinds = []
    for _, (_, y, meta) in ds.generate(range(args.n)):  # as a worker makes them (dataset.generation_batch)
        kinds.append(int(y))
        for k, v in meta["timings_ms"].items():
            stages[k] = stages.get(k, 0.0) + v / args.n
    wall = (time.perf_counter() - t0) / args.n * 1e3

    prof = cProfile.Profile()
    prof.enable()
    for _ in ds.generate(range(args.n, 2 * args.n)):
        pass
    prof.disable()
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())  # tottime over every function
    rows = []
    for (file, line, fn), (_, ncalls, tottime, cumtime, _) in st.stats.items():
        short = file.split("site-packages/")[-1].replace(str(ROOT) + "/", "")
        rows.append({"function": f"{short}:{line}({fn})", "calls_per_clip": ncalls / args.n,
                     "self_ms_per_clip": tottime / args.n * 1e3, "cum_ms_per_clip": cumtime / args.n * 1e3})
    by_self = sorted(rows, key=lambda r: -r["self_ms_per_clip"])[: args.top]
    by_cum = sorted((r for r in rows if "thermalsynth_torch" in r["function"]),
                    key=lambda r: -r["cum_ms_per_clip"])[: args.top]

    print(f"{args.n} clips, {wall:.1f} ms per clip unprofiled ({1e3 / wall:.1f} clips/s), "
          f"fall share {statistics.fmean(kinds):.2f}")
    print("stage ms per clip (sample timers): " + ", ".join(f"{k} {v:.1f}" for k, v in stages.items()))
    print(f"\nprofiled: {total / args.n * 1e3:.1f} ms per clip of self time\n")
    print(f"{'self ms/clip':>12s} {'calls/clip':>10s}  function")
    for r in by_self:
        print(f"{r['self_ms_per_clip']:12.2f} {r['calls_per_clip']:10.1f}  {r['function']}")
    print(f"\n{'cum ms/clip':>12s} {'calls/clip':>10s}  thermalsynth_torch function")
    for r in by_cum:
        print(f"{r['cum_ms_per_clip']:12.2f} {r['calls_per_clip']:10.1f}  {r['function']}")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "profile_worker.json").write_text(json.dumps(
        {"meta": {"n": args.n, "config": args.config, "overrides": args.overrides, "torch": torch.__version__},
         "ms_per_clip": wall, "stage_ms_per_clip": stages, "by_self": by_self, "by_cumulative": by_cum}, indent=1))


if __name__ == "__main__":
    main()
