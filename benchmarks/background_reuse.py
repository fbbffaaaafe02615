"""What ``background.reuse`` saves and what it costs in distinct backgrounds.

Time: one process (one torch thread, like one DataLoader worker) makes the
same sample indices of ``--config``'s training split under each ``--reuse``
value, in chunks of ``--chunk`` indices taking turns (the order reversed every
other round), so that the machine's drift falls on every variant alike; the
samples' own stage timers say where the time went. ``reuse`` 1 is a
background per sample; ``background.disjoint_splits`` is the config's (it
changes which backgrounds, not what they cost).

Diversity (no rendering: :func:`~thermalsynth_torch.sample.background_index`
alone): distinct backgrounds among the first ``--train`` training samples, and
how many of the first ``--test`` test samples have a background some of those
training samples have, with the splits disjoint and shared.

    python benchmarks/background_reuse.py [--config configs/quick.yaml] [--rounds 10] [--chunk 32]
        [--reuse 1 4] [--train 20000] [--test 2000] [--out benchmarks/results/background_reuse.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.dataset import SPLITS, ThermalSynthDataset  # noqa: E402
from thermalsynth_torch.sample import background_index  # noqa: E402


def diversity(cfg, n_train: int, n_test: int) -> dict:
    n = cfg.background.n_clips
    train = [background_index(cfg, SPLITS["train"], i, n) for i in range(n_train)]
    test = [background_index(cfg, SPLITS["test"], i, n) for i in range(n_test)]
    seen = set(train)
    return {"distinct_train_backgrounds": len(seen), "train_samples": n_train,
            "test_samples_on_a_training_background": sum(t in seen for t in test), "test_samples": n_test}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--chunk", type=int, default=32)
    ap.add_argument("--reuse", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--train", type=int, default=20000)
    ap.add_argument("--test", type=int, default=2000)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "background_reuse.json")
    args = ap.parse_args()
    torch.set_num_threads(1)

    rows = {}
    for k in args.reuse:
        cfg = load_config(args.config, [f"background.reuse={k}"])
        apart = load_config(args.config, [f"background.reuse={k}", "background.disjoint_splits=true"])
        shared = load_config(args.config, [f"background.reuse={k}", "background.disjoint_splits=false"])
        ds = ThermalSynthDataset(cfg, num_samples=10**9, return_meta=True)
        for i in range(3):  # GL context, body model, pool: not part of the timing
            ds.sample(10**8 + i)
        rows[k] = {"reuse": k, "ds": ds, "seconds": 0.0, "stages_ms": {}, "falls": 0,
                   "diversity": {"disjoint_splits": diversity(apart, args.train, args.test),
                                 "shared_splits": diversity(shared, args.train, args.test)}}
    order = list(rows)
    for r in range(args.rounds):
        for k in order if r % 2 == 0 else order[::-1]:
            row = rows[k]
            t0 = time.perf_counter()
            for _, (_, y, meta) in row["ds"].generate(range(r * args.chunk, (r + 1) * args.chunk)):
                row["falls"] += int(y)
                for s, v in meta["timings_ms"].items():
                    row["stages_ms"][s] = row["stages_ms"].get(s, 0.0) + v
            row["seconds"] += time.perf_counter() - t0
    n = args.rounds * args.chunk
    base = rows[order[0]]["seconds"]
    out_rows = []
    print(f"{n} training samples per variant, chunks of {args.chunk} taking turns; {args.config}")
    print(f"{'reuse':>5s} {'ms/clip':>8s} {'ratio':>6s} {'background ms':>13s} {'distinct bg / train':>20s} "
          f"{'test on a train bg (disjoint / shared)':>40s}")
    for k in order:
        row = rows[k]
        ms = row["seconds"] / n * 1e3
        stages = {s: v / n for s, v in row["stages_ms"].items()}
        d, s = row["diversity"]["disjoint_splits"], row["diversity"]["shared_splits"]
        print(f"{k:5d} {ms:8.1f} {row['seconds'] / base:6.3f} {stages.get('background', 0.0):13.1f} "
              f"{d['distinct_train_backgrounds']:>9d} / {d['train_samples']:<8d} "
              f"{d['test_samples_on_a_training_background']:>17d} / {s['test_samples_on_a_training_background']}"
              f" of {d['test_samples']}")
        out_rows.append({"reuse": k, "ms_per_clip": ms, "time_ratio_to_first": row["seconds"] / base,
                         "stages_ms_per_clip": stages, "fall_share": row["falls"] / n, **row["diversity"]})
    meta = {"config": args.config, "rounds": args.rounds, "chunk": args.chunk, "samples_per_variant": n,
            "torch_threads": 1, "machine": platform.processor() or platform.machine(),
            "date": time.strftime("%Y-%m-%d")}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"meta": meta, "rows": out_rows}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
