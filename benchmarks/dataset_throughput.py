"""Clips per second of ThermalSynthDataset, fall and no-fall separately, and
worker memory. Prints a table and writes benchmarks/results/dataset_throughput.json.

    python benchmarks/dataset_throughput.py [-n 300] [--long 10000] [--workers 0 1 2]

* one process (no DataLoader), ``motion.fall_ratio`` = 1 and = 0, and the
  default mix: clips/s and the median time of each stage (from the sample's
  ``timings_ms``);
* DataLoader with N workers over the mix;
* resident memory (RSS) of one worker after warm-up and after ``--long``
  clips (growth in MiB).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def run_inline(overrides: list[str], n: int) -> dict:
    cfg = load_config(None, overrides)
    ds = ThermalSynthDataset(cfg, num_samples=n + 5, return_meta=True)
    for i in range(5):  # warm-up: model build, GL context, caches
        ds.sample(10**6 + i)
    stages: dict[str, list[float]] = {}
    labels = []
    t0 = time.perf_counter()
    for i in range(n):
        _, y, meta = ds.sample(i)
        labels.append(int(y))
        for k, v in meta.get("timings_ms", {}).items():
            stages.setdefault(k, []).append(v)
    dt = time.perf_counter() - t0
    return {"clips_per_s": n / dt, "ms_per_clip": dt / n * 1e3, "fall_share": sum(labels) / n,
            "stage_ms_median": {k: statistics.median(v) for k, v in stages.items()},
            "stage_ms_mean": {k: statistics.fmean(v) for k, v in stages.items()}}


def run_loader(workers: int, n: int) -> dict:
    ds = ThermalSynthDataset(load_config(), num_samples=n)
    dl = torch.utils.data.DataLoader(ds, batch_size=32, num_workers=workers)
    it = iter(dl)
    next(it)  # warm-up batch (worker start, model build)
    t0 = time.perf_counter()
    count = 0
    for x, _ in it:
        count += len(x)
    dt = time.perf_counter() - t0
    return {"workers": workers, "clips_per_s": count / dt}


def run_memory(n_long: int) -> dict:
    ds = ThermalSynthDataset(load_config(), num_samples=n_long + 50)
    for i in range(50):
        ds.sample(i)
    before = rss_mib()
    t0 = time.perf_counter()
    for i in range(50, 50 + n_long):
        ds.sample(i)
    return {"clips": n_long, "rss_after_warmup_mib": before, "rss_after_mib": rss_mib(),
            "growth_mib": rss_mib() - before, "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=300)
    ap.add_argument("--long", type=int, default=0, help="clips for the memory run (0: skip)")
    ap.add_argument("--workers", type=int, nargs="*", default=[0, 1, 2])
    args = ap.parse_args()
    torch.set_num_threads(1)
    res = {"meta": {"torch": torch.__version__, "cpu_count": os.cpu_count(), "n": args.n}}
    res["inline"] = {
        "fall": run_inline(["motion.fall_ratio=1.0"], args.n),
        "no_fall": run_inline(["motion.fall_ratio=0.0"], args.n),
        "mix": run_inline([], args.n),
    }
    print(f"{'clips':10s} {'clips/s':>8s} {'ms/clip':>8s}   stage medians (ms)")
    for k, r in res["inline"].items():
        st = " ".join(f"{s}={v:.1f}" for s, v in r["stage_ms_median"].items())
        print(f"{k:10s} {r['clips_per_s']:8.1f} {r['ms_per_clip']:8.1f}   {st}")
    res["loader"] = [run_loader(w, args.n) for w in args.workers]
    for r in res["loader"]:
        print(f"DataLoader workers={r['workers']}: {r['clips_per_s']:.1f} clips/s")
    if args.long:
        res["memory"] = run_memory(args.long)
        m = res["memory"]
        print(f"RSS after warm-up {m['rss_after_warmup_mib']:.0f} MiB, after {m['clips']} clips "
              f"{m['rss_after_mib']:.0f} MiB (growth {m['growth_mib']:+.1f} MiB)")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "dataset_throughput.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
