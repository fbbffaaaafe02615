"""Detector architectures against accuracy and training speed on the same clips.

Generates ``--train`` training clips and ``--score`` clips of the
validation split of the default scene once (two DataLoader workers), then
trains each variant on them with the quick recipe (configs/quick.yaml's train
section: AdamW, onecycle, bfloat16 autocast on the CPU, batch 32) for
``--passes`` passes and scores it on the validation clips: accuracy,
sensitivity, specificity, sensitivity by visible warped person pixels (the
label's ``visible_px``), parameters, training samples/s. The validation split
(not the test split) because this benchmark is where the architecture is
chosen: the test split stays for reporting.
Prints a table and writes benchmarks/results/detector_variants.json.

    python benchmarks/detector_variants.py [--train 8000] [--score 1500] [--passes 6] [--seeds 0]
                                           [--variants previous pairs_half small_cnn full_res_first]
                                           [--cache clips.npz]

Variants (3x3 conv-BN-ReLU layers; ``P`` a 2x2 max pool):
* ``previous``: the small CNN before this benchmark — 8 full resolution, P,
  16, P, 32, P, 32, global max, linear;
* ``pairs_half``: ``previous`` with a second layer at 1/2 and 1/4;
* ``small_cnn``: :func:`thermalsynth_torch.models.small_cnn` (the default);
* ``full_res_first``: ``small_cnn``'s layers after a full-resolution first
  layer (8 channels) and a pool instead of its stride-2 one (eight layers).

The machine is shared: compare the samples/s of one run, as ratios.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402
from thermalsynth_torch.models import FallDetector, small_cnn  # noqa: E402
from thermalsynth_torch.models import GlobalMaxMean as _GlobalMaxMean  # noqa: E402
from thermalsynth_torch.models import conv_bn_relu as _conv  # noqa: E402
from thermalsynth_torch.trainer import autocast, learning_rate, make_optimizer  # noqa: E402

BATCH = 32
VIS_BINS = ((12, 25), (25, 50), (50, 100), (100, 200), (200, None))


def _max_head(c: int) -> list[nn.Module]:
    return [nn.AdaptiveMaxPool2d(1), nn.Flatten(), nn.Linear(c, 2)]


def build_variant(name: str) -> nn.Module:
    if name == "small_cnn":
        return small_cnn(2, 3)
    p = nn.MaxPool2d(2)
    if name == "previous":
        layers = [*_conv(3, 8), p, *_conv(8, 16), p, *_conv(16, 32), p, *_conv(32, 32), *_max_head(32)]
    elif name == "pairs_half":
        layers = [*_conv(3, 8), p, *_conv(8, 16), *_conv(16, 16), p, *_conv(16, 32), *_conv(32, 32), p,
                  *_conv(32, 32), *_max_head(32)]
    elif name == "full_res_first":
        layers = [*_conv(3, 8), p, *_conv(8, 16), *_conv(16, 16), p, *_conv(16, 32), *_conv(32, 32), p,
                  *_conv(32, 48), *_conv(48, 48), p, *_conv(48, 64), _GlobalMaxMean(), nn.Linear(128, 2)]
    else:
        raise SystemExit(f"--variants: unknown variant {name!r}")
    return nn.Sequential(*layers)


VARIANTS = ("previous", "pairs_half", "small_cnn", "full_res_first")


def _collate(batch):
    clips, labels, metas = zip(*batch, strict=True)
    return (torch.stack([(c * 255).round().to(torch.uint8) for c in clips]), torch.stack(labels),
            torch.tensor([m["visible_px"] for m in metas]))


def generate(split: str, n: int) -> dict[str, np.ndarray]:
    """``n`` clips of ``split`` as 8-bit levels, their labels and visible pixels."""
    ds = ThermalSynthDataset(load_config(), split=split, num_samples=n, return_meta=True, block=BATCH)
    dl = torch.utils.data.DataLoader(ds, batch_size=BATCH, num_workers=2, collate_fn=_collate,
                                     multiprocessing_context="fork")
    xs, ys, vs = zip(*dl, strict=True)
    return {"x": torch.cat(xs).numpy(), "y": torch.cat(ys).numpy(), "vis": torch.cat(vs).numpy()}


def train_and_score(name: str, seed: int, data: dict, passes: int) -> dict:
    tc = load_config(ROOT / "configs" / "quick.yaml").train
    torch.manual_seed(seed)
    model = FallDetector(build_variant(name), name, 2, 3)
    opt = make_optimizer(model, tc)
    device = torch.device("cpu")
    xtr, ytr = torch.from_numpy(data["train"]["x"]), torch.from_numpy(data["train"]["y"])
    per_pass = len(xtr) // BATCH
    total = passes * per_pass
    gen = torch.Generator().manual_seed(seed)
    step = 0
    t0 = time.perf_counter()
    model.train()
    for _ in range(passes):
        perm = torch.randperm(len(xtr), generator=gen)
        for b in range(per_pass):
            idx = perm[b * BATCH:(b + 1) * BATCH]
            for g in opt.param_groups:
                g["lr"] = learning_rate(tc, step, total)
            with autocast(device, tc.amp):
                loss = nn.functional.cross_entropy(model(xtr[idx].float() / 255).float(), ytr[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
    seconds = time.perf_counter() - t0
    model.eval()
    xte = torch.from_numpy(data["score"]["x"])
    with torch.no_grad(), autocast(device, tc.amp):
        pred = torch.cat([model(xte[i:i + 250].float() / 255).float().argmax(1)
                          for i in range(0, len(xte), 250)]).numpy()
    y, vis = data["score"]["y"], data["score"]["vis"]
    fall = y == 1
    by_vis = {}
    for lo, hi in VIS_BINS:
        sel = fall & (vis >= lo) & (vis < (hi or np.inf))
        by_vis[f"{lo}-{hi or ''}"] = {"n": int(sel.sum()),
                                      "sensitivity": float(pred[sel].mean()) if sel.any() else None}
    return {"variant": name, "seed": seed, "params": sum(p.numel() for p in model.parameters()),
            "accuracy": float((pred == y).mean()), "sensitivity": float(pred[fall].mean()),
            "specificity": float(1 - pred[~fall].mean()), "sensitivity_by_visible_px": by_vis,
            "train_seconds": seconds, "train_samples_per_s": total * BATCH / seconds}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", type=int, default=8000)
    ap.add_argument("--score", type=int, default=1500, help="validation clips to score on")
    ap.add_argument("--passes", type=int, default=6)
    ap.add_argument("--seeds", type=int, nargs="*", default=[0])
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--cache", type=Path, help="npz of the generated clips: read if it exists, else written")
    args = ap.parse_args()
    if args.cache and args.cache.suffix != ".npz":
        raise SystemExit(f"--cache {args.cache}: expected a file name ending in .npz")

    if args.cache and args.cache.exists():
        z = np.load(args.cache)
        data = {s: {k: z[f"{s}_{k}"] for k in ("x", "y", "vis")} for s in ("train", "score")}
        if len(data["train"]["y"]) != args.train or len(data["score"]["y"]) != args.score:
            raise SystemExit(f"--cache {args.cache}: holds {len(data['train']['y'])} / {len(data['score']['y'])} "
                             f"clips, not --train {args.train} / --score {args.score}")
    else:
        t0 = time.perf_counter()
        data = {"train": generate("train", args.train), "score": generate("val", args.score)}
        print(f"generated {args.train} training + {args.score} validation clips in {time.perf_counter() - t0:.0f} s")
        if args.cache:
            np.savez(args.cache, **{f"{s}_{k}": v for s, d in data.items() for k, v in d.items()})

    rows = []
    print(f"{'variant':16s} {'seed':>4s} {'params':>7s} {'acc %':>6s} {'sens %':>6s} {'spec %':>6s} "
          f"{'samples/s':>9s}   sensitivity by visible px " + " ".join(f"{lo}-{hi or ''}" for lo, hi in VIS_BINS))
    for seed in args.seeds:
        for name in args.variants:
            r = train_and_score(name, seed, data, args.passes)
            rows.append(r)
            bins = " ".join(f"{v['sensitivity']:.2f}" if v["sensitivity"] is not None else "-"
                            for v in r["sensitivity_by_visible_px"].values())
            print(f"{name:16s} {seed:4d} {r['params']:7d} {100 * r['accuracy']:6.2f} {100 * r['sensitivity']:6.2f} "
                  f"{100 * r['specificity']:6.2f} {r['train_samples_per_s']:9.0f}   {bins}", flush=True)
    ref = {r["seed"]: r["train_samples_per_s"] for r in rows if r["variant"] == "previous"}
    if ref:
        print("training speed relative to 'previous' (same seed): "
              + ", ".join(f"{r['variant']} {r['train_samples_per_s'] / ref[r['seed']]:.2f}x"
                          for r in rows if r["seed"] in ref))
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "detector_variants.json").write_text(json.dumps(
        {"meta": {"train": args.train, "scored_on": f"val split, {args.score} clips", "passes": args.passes,
                  "torch": torch.__version__,
                  "threads": torch.get_num_threads(), "recipe": "configs/quick.yaml train section"},
         "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
