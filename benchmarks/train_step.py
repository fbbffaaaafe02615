"""The training step on a CPU: torch's default (contiguous, NCHW) memory
format against ``train.channels_last`` (and with ``--amp`` bfloat16 autocast,
``train.amp``), with 1 and 2 intra-op threads, for
the quick recipe's step (``small_cnn``, the fall-map head where the config
has one, AdamW, batch 32 of 3 x 185 x 115) and optionally AlexNet / ResNet-18.
Prints a table and writes benchmarks/results/train_step.json.

    python benchmarks/train_step.py [--config configs/quick.yaml] [--models small_cnn]
                                    [--threads 1 2] [--steps 20] [--rounds 5] [--load-workers 0 2] [--amp]

``--load-workers N``: the same rounds again while N processes (one torch
thread each, like DataLoader workers) make clips of the config's training
split, as the quick run's two workers do beside its step; each load gets
its own rows. ``--amp``: every (model, threads, format) also under bfloat16
autocast, as ``train.amp`` trains on a CPU (fast where the CPU has bfloat16
instructions, ``avx512_bf16`` or AMX; emulated, and slower, where not: the
JSON records which).

Each round times ``--steps`` steps of every (model, threads, format) in
turn, after warm-up steps, on the same batch: the machine is shared, so the
variants are compared as ratios of their medians over the rounds. One
forward and backward pass also runs in both formats from the same weights,
and the largest difference of the logits and of the gradients is printed
(the two formats run other convolution kernels, so they agree to rounding,
not bit for bit).
"""
from __future__ import annotations

import argparse
import copy
import json
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.fall_map import FallMapHead, WithFallMap, fall_map_loss  # noqa: E402
from thermalsynth_torch.models import build_model  # noqa: E402
from thermalsynth_torch.trainer import autocast, make_optimizer, prepare  # noqa: E402

CPU = torch.device("cpu")
MODEL_PATHS = {"small_cnn": "thermalsynth_torch.models:small_cnn", "alexnet": "alexnet", "resnet18": "resnet18"}


class Step:
    """The trainer's step (``Trainer.step`` without its bookkeeping) for one model and memory format."""

    def __init__(self, cfg, model_path: str, channels_last: bool, state: dict | None = None,
                 amp: bool = False) -> None:
        tc = cfg.train
        self.tc, self.channels_last, self.amp = tc, channels_last, amp
        torch.manual_seed(0)
        self.model = build_model(model_path, tc.num_classes, cfg.clip.n_frames)
        if state is not None:
            self.model.load_state_dict(state)
        if channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.head = None
        net: nn.Module = self.model
        if tc.fall_map_weight > 0:
            self.head = FallMapHead(self.model, tc.fall_map_layer, (cfg.clip.n_frames, cfg.warp.height,
                                                                    cfg.warp.width))
            net = WithFallMap(self.model, self.head)
        self.net = net
        self.opt = make_optimizer(net, tc)
        self.model.train()

    def forward_loss(self, x: torch.Tensor, y: torch.Tensor,
                     target: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """The logits and the loss the step descends (the label's cross-entropy and the fall map's)."""
        with autocast(CPU, self.amp):
            out = self.net(prepare(x, self.channels_last))
        logits, maps = out if self.head is not None else (out, None)
        logits = logits.float()
        loss = nn.functional.cross_entropy(logits, y)
        if maps is not None:
            loss = loss + self.tc.fall_map_weight * fall_map_loss(maps.float(), target, self.tc.fall_map_pos_weight)
        return logits, loss

    def __call__(self, x: torch.Tensor, y: torch.Tensor, target: torch.Tensor | None) -> torch.Tensor:
        logits, loss = self.forward_loss(x, y, target)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return logits.detach()


def make_clips(config: str, worker: int, stop) -> None:
    """A load: one process making the config's training clips (one torch thread) until ``stop`` is set."""
    torch.set_num_threads(1)
    from thermalsynth_torch.dataset import ThermalSynthDataset
    ds = ThermalSynthDataset(config, split="train", epoch=worker)
    for _ in ds:
        if stop.is_set():
            return


def timed_rounds(variants, steps: dict, data: dict, args) -> dict[tuple, list[float]]:
    times: dict[tuple, list[float]] = {v: [] for v in variants}
    for _ in range(args.rounds):
        for v in variants:
            torch.set_num_threads(v[1])
            t0 = time.perf_counter()
            for _ in range(args.steps):
                steps[v](*data[v])
            times[v].append((time.perf_counter() - t0) / args.steps)
    return times


def batch(cfg, head: FallMapHead | None, batch_size: int) -> tuple:
    g = torch.Generator().manual_seed(1)
    x = torch.randint(0, 256, (batch_size, cfg.clip.n_frames, cfg.warp.height, cfg.warp.width),
                      generator=g).float() / 255
    y = torch.randint(0, 2, (batch_size,), generator=g)
    target = None if head is None else (torch.rand(batch_size, 1, *head.size, generator=g) < 0.02).float()
    return x, y, target


def agreement(cfg, model_path: str) -> dict:
    """One forward and backward pass from the same weights in both formats: the
    largest differences of the logits and of the gradients. (Not the weights
    after an AdamW step: its first step moves each weight by about the
    learning rate times the sign of its gradient, so a gradient within
    rounding of zero flips that by twice the learning rate.)"""
    base = Step(cfg, model_path, False)
    other = Step(cfg, model_path, True, state=copy.deepcopy(base.model.state_dict()))
    if base.head is not None:
        other.head.load_state_dict(base.head.state_dict())
    x, y, target = batch(cfg, base.head, cfg.train.batch_size)
    grads, logits = [], []
    for s in (base, other):
        s.opt.zero_grad(set_to_none=True)
        torch.manual_seed(2)  # the same dropout masks (AlexNet) in both
        lg, loss = s.forward_loss(x, y, target)
        loss.backward()
        logits.append(lg.detach())
        grads.append({n: p.grad for n, p in s.model.named_parameters()})
    dg = max(float((g - grads[0][n]).abs().max()) for n, g in grads[1].items())
    return {"logits_max_abs_diff": float((logits[0] - logits[1]).abs().max()),
            "logits_max_abs": float(logits[0].abs().max()), "grad_max_abs_diff": dg,
            "grad_max_abs": max(float(g.abs().max()) for g in grads[0].values())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("--models", nargs="+", default=["small_cnn"], choices=list(MODEL_PATHS))
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--load-workers", type=int, nargs="+", default=[0])
    ap.add_argument("--load-warmup", type=float, default=20.0, help="seconds the load runs before timing")
    ap.add_argument("--amp", action="store_true", help="also time each variant under bfloat16 autocast")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "train_step.json")
    args = ap.parse_args()
    cfg = load_config(args.config)
    variants = [(m, t, cl, amp) for m in args.models for t in args.threads for amp in (False, True)[:1 + args.amp]
                for cl in (False, True)]
    steps = {v: Step(cfg, MODEL_PATHS[v[0]], v[2], amp=v[3]) for v in variants}
    data = {v: batch(cfg, s.head, cfg.train.batch_size) for v, s in steps.items()}
    for v in variants:
        torch.set_num_threads(v[1])
        for _ in range(args.warmup):
            steps[v](*data[v])
    rows = []
    print(f"| model | threads | memory format | autocast | clip-making processes beside it | ms per step (median of "
          f"{args.rounds}) | samples/s | time against contiguous float32 |")
    print("| --- | ---: | --- | --- | ---: | ---: | ---: | ---: |")
    for load in args.load_workers:
        stop = mp.get_context("fork").Event()
        procs = [mp.get_context("fork").Process(target=make_clips, args=(args.config, w, stop), daemon=True)
                 for w in range(load)]
        for p in procs:
            p.start()
        if load:
            time.sleep(args.load_warmup)  # the workers past their start (anny, the renderer, the body pool)
        times = timed_rounds(variants, steps, data, args)
        stop.set()
        for p in procs:
            p.join(timeout=60)
            if p.is_alive():
                p.terminate()
        for v in variants:
            m, t, cl, amp = v
            med = statistics.median(times[v])
            ref = statistics.median(times[(m, t, False, False)])
            row = {"model": m, "threads": t, "channels_last": cl, "amp": amp, "load_workers": load,
                   "ms_per_step": 1000 * med, "samples_per_s": cfg.train.batch_size / med, "time_ratio": med / ref,
                   "rounds_ms": [1000 * x for x in times[v]]}
            rows.append(row)
            print(f"| {m} | {t} | {'channels_last' if cl else 'contiguous'} | {'bfloat16' if amp else '-'} | {load} "
                  f"| {row['ms_per_step']:.1f} | {row['samples_per_s']:.0f} | {row['time_ratio']:.3f} |")
    torch.set_num_threads(1)
    agree = {m: agreement(cfg, MODEL_PATHS[m]) for m in args.models}
    for m, a in agree.items():
        print(f"{m}: one step from the same weights, contiguous against channels_last: logits differ by at most "
              f"{a['logits_max_abs_diff']:.2e} (largest logit {a['logits_max_abs']:.2f}), gradients by "
              f"{a['grad_max_abs_diff']:.2e} (largest gradient {a['grad_max_abs']:.2e})")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        "config": args.config, "fall_map_weight": cfg.train.fall_map_weight, "batch_size": cfg.train.batch_size,
        "torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "bf16_instructions": bool(torch.ops.mkldnn._is_mkldnn_bf16_supported()),
        "steps_per_round": args.steps, "rounds": args.rounds, "rows": rows, "agreement": agree}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
