"""A DataLoader's start: the seconds from creating the loader's iterator to its
first batch (``--workers`` forked workers, the quick config), with the
modules every worker's first sample imports (anny, kornia) imported in the
parent when the dataset is made (``dataset._import_worker_modules``, the
library's way) against imported by each worker itself. A training run starts
such a loader for its validation set, each epoch, the test split and each
real-background condition. Prints a table and writes
benchmarks/results/worker_startup.json.

    python benchmarks/worker_startup.py [--rounds 3] [--workers 2] [--config C] [overrides ...]

One process per run, the two ways taking turns; each run hashes its first
batch, which must not depend on the way.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from child_run import run_child  # noqa: E402

MEASURE = r'''
import hashlib, json, os, sys, time
os.environ["PYOPENGL_PLATFORM"] = "egl"
sys.path.insert(0, sys.argv[1])
t_start = time.perf_counter()
import torch
from torch.utils.data import DataLoader
import thermalsynth_torch.dataset as D
from thermalsynth_torch import load_config

workers, config, overrides, parent_imports = int(sys.argv[2]), sys.argv[3], json.loads(sys.argv[4]), sys.argv[5] == "1"
if not parent_imports:
    D._import_worker_modules = lambda: None
cfg = load_config(config, overrides)
t0 = time.perf_counter()
ds = D.ThermalSynthDataset(cfg, num_samples=16 * workers, block=16)
t1 = time.perf_counter()
x, y = next(iter(DataLoader(ds, batch_size=16, num_workers=workers)))
t2 = time.perf_counter()
h = hashlib.sha256(x.numpy().tobytes() + y.numpy().tobytes()).hexdigest()
print(json.dumps({"dataset_s": t1 - t0, "first_batch_s": t2 - t1, "total_s": t2 - t_start, "digest": h}))
'''

WAYS = {"workers_import": False, "parent_imports": True}


def measure(way: str, workers: int, config: str, overrides: list[str]) -> dict:
    return run_child(MEASURE, [str(ROOT), str(workers), config, json.dumps(overrides), "1" if WAYS[way] else "0"],
                     way)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    if Path(args.config).is_file():  # the runs start in a temporary folder
        args.config = str(Path(args.config).resolve())
    runs: dict[str, list[dict]] = {w: [] for w in WAYS}
    for r in range(args.rounds):
        for w in list(WAYS) if r % 2 == 0 else list(WAYS)[::-1]:
            runs[w].append(measure(w, args.workers, args.config, args.overrides))
            print(f"round {r} {w:15s} " + " ".join(f"{k} {v:.2f}" for k, v in runs[w][-1].items() if k != "digest"),
                  flush=True)
    rows = {w: {k: statistics.fmean(d[k] for d in v) for k in ("dataset_s", "first_batch_s", "total_s")}
            for w, v in runs.items()}
    digests = {d["digest"] for v in runs.values() for d in v}
    print(f"\n{'':15s} {'dataset s':>10s} {'first batch s':>14s} {'process s':>10s}  ({args.workers} workers, "
          f"mean of {args.rounds} rounds, {os.cpu_count()} cores)")
    for w, row in rows.items():
        print(f"{w:15s} {row['dataset_s']:10.2f} {row['first_batch_s']:14.2f} {row['total_s']:10.2f}")
    print("first batches identical:", len(digests) == 1)
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "worker_startup.json").write_text(json.dumps(
        {"config": args.config, "overrides": args.overrides, "rounds": args.rounds, "workers": args.workers,
         "cores": os.cpu_count(), "runs": runs, "rows": rows, "identical": len(digests) == 1}, indent=1))
    if len(digests) != 1:
        raise SystemExit(f"the first batches differ: {sorted(digests)}")


if __name__ == "__main__":
    main()
