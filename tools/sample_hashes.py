"""Hash the first N samples of each split: the "nothing changed" check of a refactor.

    python tools/sample_hashes.py --config configs/default.yaml -n 200 --out hashes.json
    python tools/sample_hashes.py --config configs/default.yaml -n 200 --against hashes.json

Each split's hash is the SHA-256 over, for every sample in index order, the
clip's float32 bytes and its int64 label. ``--against`` compares with a saved
file and exits 1 (naming the split and the first differing index) when any
split differs. One process, ``torch.set_num_threads(1)``: the samples are a
pure function of (config, seed, split, index), so the worker count does not
matter.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import torch

from thermalsynth_torch import ThermalSynthDataset, load_config


def split_hashes(config: str, n: int, overrides: list[str]) -> dict:
    cfg = load_config(config, overrides)
    out: dict = {}
    for split in ("train", "val", "test"):
        ds = ThermalSynthDataset(cfg, split=split, num_samples=n)
        total = hashlib.sha256()
        per_sample = []
        for i in range(n):
            clip, label = ds.sample(i)[:2]
            h = hashlib.sha256(np.ascontiguousarray(clip.numpy(), dtype=np.float32).tobytes())
            h.update(np.int64(label).tobytes())
            per_sample.append(h.hexdigest()[:16])
            total.update(h.digest())
        out[split] = {"sha256": total.hexdigest(), "samples": per_sample}
        print(f"{split:5s} {total.hexdigest()}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/default.yaml")
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--against", type=Path)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    got = split_hashes(args.config, args.n, args.overrides)
    if args.out:
        args.out.write_text(json.dumps(got, indent=1))
    if args.against:
        want = json.loads(args.against.read_text())
        bad = 0
        for split, rec in want.items():
            if got[split]["sha256"] != rec["sha256"]:
                bad += 1
                have, recorded = got[split]["samples"], rec["samples"]
                if len(have) != len(recorded):
                    print(f"{split}: {len(have)} samples hashed, {len(recorded)} recorded "
                          f"(run with -n {len(recorded)})")
                    continue
                differs = [a != b for a, b in zip(have, recorded, strict=True)]
                print(f"{split}: differs ({sum(differs)} of {len(recorded)} samples, "
                      f"first at index {differs.index(True)})")
        if bad:
            return 1
        print("all splits identical")
    return 0


if __name__ == "__main__":
    sys.exit(main())
