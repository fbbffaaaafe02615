"""Clips generated together in a worker (``dataset.generation_batch``): clips
per second, resident memory and the samples themselves, for several batch
sizes in one session (one process per run, one torch thread, like one
DataLoader worker; background cache warm; the batch sizes take turns, so
that the machine's drift hits them alike). Prints a table and writes
benchmarks/results/generation_batch.json.

    python benchmarks/generation_batch.py [-n 160] [--sizes 1 16] [--rounds 2] [--config C] [overrides ...]

Each run also hashes its clips: the digests must agree between batch sizes
(the samples do not depend on it), and the script fails if they do not.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from child_run import run_child  # noqa: E402

MEASURE = r'''
import hashlib, json, os, resource, sys, time
os.environ["PYOPENGL_PLATFORM"] = "egl"
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, os.path.join(sys.argv[1], "benchmarks"))
import torch
torch.set_num_threads(1)
from dataset_throughput import warm_backgrounds
from thermalsynth_torch import load_config
from thermalsynth_torch.dataset import ThermalSynthDataset

def rss_mib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

n, size, config = int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
overrides = [*json.loads(sys.argv[5]), f"dataset.generation_batch={size}"]
cfg = load_config(None if config == "builtin" else config, overrides)
ds = ThermalSynthDataset(cfg, num_samples=n)
for i in range(5):
    ds.sample(10**6 + i)
warm_backgrounds(ds)
before = rss_mib()
digest = hashlib.sha1()
t0 = time.perf_counter()
for clip, label in ds:
    digest.update(clip.numpy().tobytes())
    digest.update(bytes([int(label)]))
wall = time.perf_counter() - t0
print(json.dumps({"clips_per_s": n / wall, "rss_before_mib": before, "rss_after_mib": rss_mib(),
                  "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "digest": digest.hexdigest()}))
'''


def measure(n: int, size: int, config: str, overrides: list[str]) -> dict:
    return run_child(MEASURE, [str(ROOT), str(n), str(size), config, json.dumps(overrides)],
                     f"generation_batch={size}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=160)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 16])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--config", default=str(ROOT / "configs" / "default.yaml"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    if Path(args.config).is_file():  # the runs start in a temporary folder: a relative path must not lose its way
        args.config = str(Path(args.config).resolve())
    runs: dict[int, list[dict]] = {s: [] for s in args.sizes}
    for r in range(args.rounds):
        for size in args.sizes if r % 2 == 0 else args.sizes[::-1]:
            runs[size].append(measure(args.n, size, args.config, args.overrides))
            print(size, {k: (round(v, 1) if isinstance(v, float) else v) for k, v in runs[size][-1].items()},
                  flush=True)
    digests = {d["digest"] for v in runs.values() for d in v}
    base = statistics.fmean(d["clips_per_s"] for d in runs[args.sizes[0]])
    rows = {s: {"clips_per_s": statistics.fmean(d["clips_per_s"] for d in v),
                "ratio": statistics.fmean(d["clips_per_s"] for d in v) / base,
                "max_rss_mib": max(d["max_rss_mib"] for d in v),
                "rss_growth_mib": statistics.fmean(d["rss_after_mib"] - d["rss_before_mib"] for d in v)}
            for s, v in runs.items()}
    print(f"\n{'generation_batch':>16s} {'clips/s':>8s} {'ratio':>6s} {'max RSS MiB':>12s} {'RSS growth MiB':>15s}"
          f"  ({args.n} clips, mean of {args.rounds} rounds)")
    for s, row in rows.items():
        print(f"{s:16d} {row['clips_per_s']:8.2f} {row['ratio']:6.2f} {row['max_rss_mib']:12.0f} "
              f"{row['rss_growth_mib']:15.1f}")
    print("samples identical across batch sizes:", len(digests) == 1)
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "generation_batch.json").write_text(json.dumps(
        {"config": args.config, "overrides": args.overrides, "n": args.n, "rounds": args.rounds, "runs": runs,
         "rows": rows, "identical": len(digests) == 1}, indent=1))
    if len(digests) != 1:
        raise SystemExit(f"the samples differ between batch sizes: {sorted(digests)}")


if __name__ == "__main__":
    main()
