"""What the real-footage stand-in costs per clip: the paper's settings against
configs/default.yaml's additions, one at a time (cumulative), on the same sample indices.

    python benchmarks/standin_cost.py -n 150

One process, one torch thread, the background cache warmed first; the
variants alternate sample by sample so that a busy machine slows them alike.
Prints ms per clip (mean) and the stage that changes, and the ratio to the
paper settings; writes benchmarks/results/standin_cost.json.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from thermalsynth_torch import ThermalSynthDataset, load_config

# configs/default.yaml's additions, switched off from the last to the first.
DISTRACTORS = ["distractors.gull_probability=0", "distractors.floating_probability=0",
               "distractors.boat_probability=0", "distractors.glint_probability=0"]
CROWD = ["people.bystander_ratio=0", "people.reflections=false"]
AFTER_ENTRY = ["motion.after_entry_weight=0", "ripples.enabled=false"]
DISPLAY = ["people.preset=part_based", "shader.display=paper", "shader.gain=0.3", "shader.level=20",
           "people.mannequin_ratio=0"]
LOOK = ["background.look=v1"]
PREVIOUS = DISTRACTORS + CROWD + AFTER_ENTRY + DISPLAY + LOOK  # the previous configs/default.yaml
PAPER = [*PREVIOUS, "sensor.enabled=false", "people.contrast_range=[1,1]", "background.frame_interval_s=1.0",
         "shader.gain=0.05"]
VARIANTS = {
    "paper settings (G 0.05, 1 FPS, no sensor)": PAPER,
    "+ calibrated gain and contrast spread": [*PREVIOUS, "sensor.enabled=false", "background.frame_interval_s=1.0"],
    "+ 25 FPS water": [*PREVIOUS, "sensor.enabled=false"],
    "+ sensor model (previous default)": PREVIOUS,
    "+ measured water look": DISTRACTORS + CROWD + AFTER_ENTRY + DISPLAY,
    "+ agc display, insulated people, mannequins": DISTRACTORS + CROWD + AFTER_ENTRY,
    "+ after-entry falls and ripples": DISTRACTORS + CROWD,
    "+ bystanders and reflections": DISTRACTORS,
    "+ distractors (configs/default.yaml)": [],
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=150, help="timed clips per variant")
    ap.add_argument("--warm", type=int, default=30, help="untimed clips per variant first")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "standin_cost.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    sets = {name: ThermalSynthDataset(load_config("default", ["background.n_clips=32", *ov]), split="train",
                                      num_samples=args.warm + args.n, return_meta=True)
            for name, ov in VARIANTS.items()}
    for i in range(args.warm):
        for ds in sets.values():
            ds.sample(i)
    total = {k: 0.0 for k in sets}
    stages = {k: {} for k in sets}
    tries = {k: 0 for k in sets}
    for i in range(args.warm, args.warm + args.n):
        for name, ds in sets.items():
            t0 = time.perf_counter()
            meta = ds.sample(i)[2]
            total[name] += time.perf_counter() - t0
            tries[name] += int(meta["tries"])
            for st, ms in meta["timings_ms"].items():
                stages[name][st] = stages[name].get(st, 0.0) + ms / args.n
    base = total[next(iter(total))]
    rows = []
    print(f"{'variant':45s} {'ms/clip':>8s} {'ratio':>6s}  warp+sensor ms  draws/clip")
    for name in sets:
        ms = total[name] / args.n * 1e3
        rows.append({"variant": name, "ms_per_clip": ms, "ratio": total[name] / base,
                     "draws_per_clip": tries[name] / args.n,
                     "stages_ms": {k: round(v, 3) for k, v in stages[name].items()}})
        print(f"{name:45s} {ms:8.1f} {total[name] / base:6.2f}  {stages[name].get('warp', float('nan')):14.2f}"
              f"  {tries[name] / args.n:10.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"n": args.n, "rows": rows, "numpy": np.__version__}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
