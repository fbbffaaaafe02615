"""Threads inside each DataLoader worker: Mesa llvmpipe's rasteriser threads
(``LP_NUM_THREADS``) and OpenCV's pool (``cv2.setNumThreads``), against the
clips per second of a DataLoader with ``--workers`` workers (two: the quick
run's), and the samples themselves. Prints a table and writes
benchmarks/results/worker_threads.json.

    python benchmarks/worker_threads.py [-n 192] [--rounds 3] [--workers 2] [--train-steps K] [--config C]
                                        [overrides ...]

``--train-steps K`` also trains the config's model (one thread,
channels_last, AdamW) K steps on each batch of 16 in the loader's process,
as the quick run's step runs beside its two workers (3 steps of 32 per 32
fresh clips there: K = 3 here); the table is then written to
benchmarks/results/worker_threads_training.json.

Variants (one process each, taking turns so that the machine's drift hits
them alike; each worker's clips per second count from its first clip, stamped
in the worker when made, and the workers' rates are summed):

* ``threaded``: what the library did before: llvmpipe's default (a
  rasteriser thread per core, ``LP_NUM_THREADS`` = the core count) and
  OpenCV's (a thread per core; the library's ``cv2.setNumThreads(1)``
  around each fork is made a no-op in this variant);
* ``raster_1``: llvmpipe in the calling thread (``LP_NUM_THREADS=0``) only;
* ``opencv_1``: OpenCV's one thread only;
* ``library``: both, as ``gl_context`` and ``ThermalSynthDataset`` set them now.

Each run hashes its clips and labels; the digests must agree (the thread
counts change no pixel), and the script fails if they do not.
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
import cv2
import torch
from torch.utils.data import DataLoader, get_worker_info
from thermalsynth_torch import load_config
from thermalsynth_torch.dataset import ThermalSynthDataset

n, workers, config, overrides = int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], json.loads(sys.argv[5])
keep_cv2, train_steps = sys.argv[6] == "1", int(sys.argv[7])
if keep_cv2:  # the library's one OpenCV thread per worker undone (forked workers inherit the no-op)
    cv2.setNumThreads = lambda _n: None
cfg = load_config(config, overrides)
block = 16


class Stamped(ThermalSynthDataset):
    """Each sample with its worker and the wall time it was made (not when the loader handed it over: the
    loader's prefetching would count clips made during the start-up of the others)."""

    def __iter__(self):
        wid = get_worker_info().id
        for x, y in super().__iter__():
            yield x, y, torch.tensor([wid, time.time()], dtype=torch.float64)


ds = Stamped(cfg, num_samples=n, block=block)
step = None
if train_steps:  # the quick run's step beside the workers: its model, one thread, channels_last, AdamW
    from thermalsynth_torch.models import build_model
    torch.set_num_threads(1)
    model = build_model(cfg.train.model).to(memory_format=torch.channels_last).train()
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.train.lr)

    def step(x, y):
        opt.zero_grad()
        torch.nn.functional.cross_entropy(model(x.contiguous(memory_format=torch.channels_last)), y).backward()
        opt.step()
h = hashlib.sha256()
stamps = {}
for x, y, st in DataLoader(ds, batch_size=block, num_workers=workers):
    h.update(x.numpy().tobytes())
    h.update(y.numpy().tobytes())
    for wid, t in st.tolist():
        stamps.setdefault(int(wid), []).append(t)
    for _ in range(train_steps):
        step(x, y)
# each worker's rate from its first clip on (its start-up before it), summed: they run side by side
rate = sum((len(ts) - 1) / (ts[-1] - ts[0]) for ts in stamps.values())
print(json.dumps({"clips_per_s": rate, "digest": h.hexdigest()}))
'''

VARIANTS = {  # name: (LP_NUM_THREADS or None for the library's, keep OpenCV's own thread count)
    "threaded": (str(os.cpu_count() or 1), True),
    "raster_1": ("0", True),
    "opencv_1": (str(os.cpu_count() or 1), False),
    "library": (None, False),
}


def measure(variant: str, n: int, workers: int, config: str, overrides: list[str], train_steps: int) -> dict:
    lp, keep_cv2 = VARIANTS[variant]
    env = dict(os.environ)
    env.pop("LP_NUM_THREADS", None)
    if lp is not None:
        env["LP_NUM_THREADS"] = lp
    return run_child(MEASURE, [str(ROOT), str(n), str(workers), config, json.dumps(overrides),
                               "1" if keep_cv2 else "0", str(train_steps)], f"variant {variant}", env)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=192)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--train-steps", type=int, default=0,
                    help="training steps of the config's model on each batch of 16, in the loader's process")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    if Path(args.config).is_file():  # the runs start in a temporary folder
        args.config = str(Path(args.config).resolve())
    runs: dict[str, list[dict]] = {v: [] for v in args.variants}
    for r in range(args.rounds):
        for v in args.variants if r % 2 == 0 else args.variants[::-1]:
            runs[v].append(measure(v, args.n, args.workers, args.config, args.overrides, args.train_steps))
            print(f"round {r} {v:9s} {runs[v][-1]['clips_per_s']:6.2f} clips/s", flush=True)
    base = statistics.fmean(d["clips_per_s"] for d in runs[args.variants[0]])
    rows = {v: {"clips_per_s": statistics.fmean(d["clips_per_s"] for d in runs[v]),
                "min": min(d["clips_per_s"] for d in runs[v]), "max": max(d["clips_per_s"] for d in runs[v]),
                "ratio": statistics.fmean(d["clips_per_s"] for d in runs[v]) / base} for v in args.variants}
    digests = {d["digest"] for v in runs.values() for d in v}
    print(f"\n{'variant':>10s} {'clips/s':>8s} {'min':>6s} {'max':>6s} {'ratio':>6s}  ({args.workers} workers, "
          f"{args.n} clips, mean of {args.rounds} rounds, {os.cpu_count()} cores, {args.train_steps} training "
          "steps a batch beside them)")
    for v, row in rows.items():
        print(f"{v:>10s} {row['clips_per_s']:8.2f} {row['min']:6.2f} {row['max']:6.2f} {row['ratio']:6.2f}")
    print("samples identical across variants:", len(digests) == 1)
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / ("worker_threads.json" if not args.train_steps else "worker_threads_training.json")).write_text(json.dumps(
        {"config": args.config, "overrides": args.overrides, "n": args.n, "rounds": args.rounds,
         "workers": args.workers, "cores": os.cpu_count(), "train_steps": args.train_steps, "runs": runs, "rows": rows,
         "identical": len(digests) == 1}, indent=1))
    if len(digests) != 1:
        raise SystemExit(f"the samples differ between variants: {sorted(digests)}")


if __name__ == "__main__":
    main()
