"""What the scene map costs a worker: the same training samples of a config
made as the trainer asks for them (the fall map alone, ``return_fall_map=True``:
the scene map's warps skipped) and with every channel of the scene map
(``return_fall_map=list(MAP_CLASSES)``: the distractors' coverage kept per
kind and warped, the bystanders' pixels warped).

One process, one torch thread, like one DataLoader worker; the variants take
turns over the same chunks of indices (``--rounds`` rounds of ``--chunk``
samples each, each variant first every other round), so the machine's drift
falls on both alike; the samples are
checked to be the same in both. Prints a table and writes
benchmarks/results/scene_map_cost.json.

    python benchmarks/scene_map_cost.py [--config configs/quick.yaml] [--rounds 8] [--chunk 32]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import ThermalSynthDataset, load_config  # noqa: E402
from thermalsynth_torch.fall_map import MAP_CLASSES  # noqa: E402

VARIANTS = {"fall map alone (the trainer's request)": True, "every scene-map channel": list(MAP_CLASSES)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--chunk", type=int, default=32)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "scene_map_cost.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(args.config)
    n = args.rounds * args.chunk
    sets = {name: ThermalSynthDataset(cfg, split="train", num_samples=n, return_fall_map=req)
            for name, req in VARIANTS.items()}
    for ds in sets.values():
        ds.samples(range(n, n + 4))  # the worker's start (renderer, body model, body pool) outside the timing
    ms: dict[str, list[float]] = {name: [] for name in sets}
    clips: dict[str, list[torch.Tensor]] = {name: [] for name in sets}
    # the samples are the same whichever variant makes them: compared index by index below
    for r in range(args.rounds):
        idx = range(r * args.chunk, (r + 1) * args.chunk)
        order = list(sets.items())
        for name, ds in order if r % 2 == 0 else order[::-1]:  # each goes first every other round
            t0 = time.perf_counter()
            out = ds.samples(idx)
            ms[name].append((time.perf_counter() - t0) * 1e3 / args.chunk)
            clips[name] += [s[0] for s in out]
    a, b = (clips[name] for name in sets)
    same = all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    base = statistics.median(ms[next(iter(sets))])
    rows = [{"variant": name, "ms_per_clip": statistics.median(v), "ratio": statistics.median(v) / base,
             "rounds_ms": v} for name, v in ms.items()]
    print(f"| request | ms per clip (median of {args.rounds} rounds of {args.chunk}) | against the fall map alone |")
    print("| --- | ---: | ---: |")
    for row in rows:
        print(f"| {row['variant']} | {row['ms_per_clip']:.1f} | {row['ratio']:.3f} |")
    print(f"the same clips in both: {same}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"config": args.config, "rounds": args.rounds, "chunk": args.chunk,
                                    "torch": torch.__version__, "same_clips": same, "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")
    if not same:
        raise SystemExit("the scene map changed a sample")


if __name__ == "__main__":
    main()
