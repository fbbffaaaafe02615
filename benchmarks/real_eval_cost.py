"""The real-background evaluation's cost: each test clip rendered once and
warped still and shaken (``realeval.score_conditions``, the library's way
since this stop) against rendered once per condition (``score_clips`` per
condition, the way before), over the stills of ``--folder`` with the quick
config, one model (the quick run's ``last.pt`` when ``--checkpoint`` is
given, else the untrained ``small_cnn``: the model's share is the same both
ways). The two ways take turns for ``--rounds`` rounds in one process, after one warm-up; every
round checks that both give the same scores to the bit. Prints a table and
writes benchmarks/results/real_eval_cost.json.

    python benchmarks/real_eval_cost.py [-n 200] [--rounds 2] [--workers 2] [--folder ../shared/data/ltd]
                                        [--checkpoint runs/quick/last.pt]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.checkpoint import load_detector  # noqa: E402
from thermalsynth_torch.models import build_model  # noqa: E402
from thermalsynth_torch.realeval import CONDITIONS, condition_config, score_clips, score_conditions  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--folder", default=str(ROOT.parent / "shared" / "data" / "ltd"))
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(args.config)
    cfgs = {c: condition_config(cfg, args.folder, c) for c in CONDITIONS}
    model = (load_detector(args.checkpoint, device="cpu").model if args.checkpoint
             else build_model(cfg.train.model, 2, 3)).eval()
    dev = torch.device("cpu")
    ways = {
        "per_condition": lambda: {c: score_clips(model, cfgs[c], args.n, 32, args.workers, dev) for c in cfgs},
        "one_render": lambda: score_conditions(model, cfgs, args.n, 32, args.workers, dev),
    }
    score_conditions(model, cfgs, 4, 32, args.workers, dev)  # warm: stills read, modules imported, caches made
    seconds: dict[str, list[float]] = {w: [] for w in ways}
    for r in range(args.rounds):
        got = {}
        for w, fn in ways.items():
            t0 = time.perf_counter()
            got[w] = fn()
            seconds[w].append(time.perf_counter() - t0)
            print(f"round {r}: {w} {seconds[w][-1]:.1f} s", flush=True)
        for c in cfgs:
            a, b = got["per_condition"][c], got["one_render"][c]
            if not (np.array_equal(a.scores, b.scores) and np.array_equal(a.index, b.index)):
                raise SystemExit(f"round {r}: the two ways differ on condition {c}")
    med = {w: statistics.median(s) for w, s in seconds.items()}
    print(f"\n{args.n} test clips x {len(cfgs)} conditions, {args.workers} workers, {args.rounds} rounds "
          "(the same scores to the bit every round)\n")
    print("| way | seconds (median) | clips scored per second | ratio |\n| --- | ---: | ---: | ---: |")
    for w in ways:
        print(f"| {w} | {med[w]:.1f} | {args.n * len(cfgs) / med[w]:.1f} | {med[w] / med['per_condition']:.2f} |")
    out = ROOT / "benchmarks" / "results" / "real_eval_cost.json"
    out.write_text(json.dumps({"n": args.n, "conditions": list(cfgs), "workers": args.workers,
                               "rounds": args.rounds, "folder": args.folder, "checkpoint": args.checkpoint,
                               "seconds": seconds, "median_s": med, "same_scores": True,
                               "torch": torch.__version__}, indent=1) + "\n")
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
