"""Generator against trainer: clips per second of ThermalSynthDataset (fall and
no-fall separately, 0/1/2 DataLoader workers), the images per second that
training steps consume on the same machine, their ratio, end-to-end training
with on-the-fly data against the same loop fed from memory, and worker memory.
Prints tables and writes benchmarks/results/dataset_throughput.json.

    python benchmarks/dataset_throughput.py [-n 320] [--workers 0 1 2] [--long 10000]
                                            [--models small_cnn alexnet resnet18] [--steps 30] [--config C]

``--config``: configs/default.yaml (the shipped default mix) unless given;
``builtin`` for the built-in defaults the paper presets start from.

* inline: one process, no DataLoader; ``motion.fall_ratio`` = 1, = 0 and the
  default mix; clips/s and each stage's median ms (the sample's ``timings_ms``);
* loader: DataLoader with N workers for the same three mixes;
* trainer: SGD steps (batch 32, 3 x 185 x 115) on tensors already in memory,
  every core to the step (torch's default threads);
* ratio: generator clips/s with N workers over trainer images/s;
* end to end: the training step fed by a 2-worker DataLoader against the same
  steps fed from memory, on this one machine (they share its cores);
* memory: resident set of one process after warm-up and after ``--long`` clips.

The background cache (``dataset.background_cache``: 256 procedural clips in
the built-in default; none in the shipped configs, which draw from 1,000,000
backgrounds) is filled before timing where there is one: in training it is
full after the first minute of each worker, and the cold cost is printed
apart.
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

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402
from thermalsynth_torch.models import build_model  # noqa: E402

MIXES = {"fall": ["motion.fall_ratio=1.0"], "no_fall": ["motion.fall_ratio=0.0"], "mix": []}
MODEL_PATHS = {"small_cnn": "thermalsynth_torch.models:small_cnn", "alexnet": "alexnet", "resnet18": "resnet18"}
BATCH = 32


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def warm_backgrounds(ds: ThermalSynthDataset) -> float:
    """Fill this process's background cache; seconds it took."""
    from thermalsynth_torch.sample import _background

    st = ds._worker()
    t0 = time.perf_counter()
    for i in range(min(len(st.source), ds.config.dataset.background_cache)):
        _background(st, ds.config, i)
    return time.perf_counter() - t0


CONFIG: str | None = None
"""The config every measurement loads (``--config``; None: the built-in defaults)."""


def _worker_init(_: int) -> None:
    torch.set_num_threads(1)
    warm_backgrounds(torch.utils.data.get_worker_info().dataset)


def run_inline(overrides: list[str], n: int) -> dict:
    ds = ThermalSynthDataset(load_config(CONFIG, overrides), num_samples=n, return_meta=True)
    for i in range(5):  # model build, GL context
        ds.sample(10**6 + i)
    cold = warm_backgrounds(ds)
    stages: dict[str, list[float]] = {}
    labels, tries = [], []
    t0 = time.perf_counter()
    for _, (_, y, meta) in ds.generate(range(n)):  # as a worker makes them: dataset.generation_batch in flight
        labels.append(int(y))
        tries.append(meta["tries"])
        for k, v in meta.get("timings_ms", {}).items():
            stages.setdefault(k, []).append(v)
    dt = time.perf_counter() - t0
    return {"clips_per_s": n / dt, "ms_per_clip": dt / n * 1e3, "fall_share": sum(labels) / n,
            "mean_draws": statistics.fmean(tries), "background_cold_s": cold,
            "stage_ms_median": {k: statistics.median(v) for k, v in stages.items()},
            "stage_ms_mean_per_clip": {k: sum(v) / n for k, v in stages.items()}}


def run_loader(overrides: list[str], workers: int, n: int) -> dict:
    ds = ThermalSynthDataset(load_config(CONFIG, overrides), num_samples=n + BATCH * max(workers, 1), block=BATCH)
    if workers == 0:
        warm_backgrounds(ds)
    dl = torch.utils.data.DataLoader(ds, batch_size=BATCH, num_workers=workers,
                                     worker_init_fn=_worker_init if workers else None)
    it = iter(dl)
    for _ in range(max(workers, 1)):  # one warm-up batch per worker (start, model build, cache)
        next(it)
    t0 = time.perf_counter()
    count = sum(len(x) for x, _ in it)
    return {"workers": workers, "clips_per_s": count / (time.perf_counter() - t0), "clips": count}


def train_steps(model: torch.nn.Module, batches, steps: int) -> float:
    """Images per second of ``steps`` SGD steps over ``batches`` (an iterator)."""
    opt = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)
    model.train()

    def one(x, y):
        loss = torch.nn.functional.cross_entropy(model(x), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    x, y = next(batches)
    one(x, y)  # warm-up (allocator, kernels)
    t0 = time.perf_counter()
    seen = 0
    for _ in range(steps):
        x, y = next(batches)
        one(x, y)
        seen += len(y)
    return seen / (time.perf_counter() - t0)


def memory_batches(cfg, n_batches: int = 8):
    """Real clips, generated once, cycled (the trainer's in-memory feed)."""
    ds = ThermalSynthDataset(cfg, split="val", num_samples=BATCH * n_batches)
    xs, ys = zip(*(ds.sample(i) for i in range(BATCH * n_batches)), strict=True)
    x, y = torch.stack(xs), torch.stack(ys)

    def gen():
        while True:
            for b in range(n_batches):
                yield x[b * BATCH:(b + 1) * BATCH], y[b * BATCH:(b + 1) * BATCH]
    return gen()


def loader_batches(cfg, workers: int, n: int):
    ds = ThermalSynthDataset(cfg, num_samples=n, block=BATCH)
    dl = torch.utils.data.DataLoader(ds, batch_size=BATCH, num_workers=workers, worker_init_fn=_worker_init,
                                     multiprocessing_context="fork")
    it = iter(dl)
    for _ in range(workers):
        next(it)
    return it


def run_memory(n_long: int) -> dict:
    ds = ThermalSynthDataset(load_config(CONFIG), num_samples=n_long + 50)
    for i in range(50):
        ds.sample(i)
    before = rss_mib()
    t0 = time.perf_counter()
    for _ in ds.generate(range(50, 50 + n_long)):
        pass
    return {"clips": n_long, "rss_after_warmup_mib": before, "rss_after_mib": rss_mib(),
            "growth_mib": rss_mib() - before, "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=320, help="clips per generator measurement")
    ap.add_argument("--workers", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--models", nargs="*", default=list(MODEL_PATHS), choices=list(MODEL_PATHS))
    ap.add_argument("--steps", type=int, default=30, help="training steps per trainer measurement")
    ap.add_argument("--long", type=int, default=0, help="clips for the memory run (0: skip)")
    ap.add_argument("--config", default=str(ROOT / "configs" / "default.yaml"))
    args = ap.parse_args()
    global CONFIG
    CONFIG = None if args.config == "builtin" else args.config
    threads = torch.get_num_threads()
    cfg = load_config(CONFIG)
    res: dict = {"meta": {"torch": torch.__version__, "cpu_count": os.cpu_count(), "n": args.n, "config": args.config,
                          "trainer_threads": threads, "batch": BATCH}}

    torch.set_num_threads(1)  # the generator: one core per worker, as in the DataLoader
    res["inline"] = {k: run_inline(o, args.n) for k, o in MIXES.items()}
    print(f"\none process, background cache warm (cold fill: {res['inline']['mix']['background_cold_s']:.1f} s)")
    print(f"{'clips':8s} {'clips/s':>8s} {'ms/clip':>8s} {'draws':>6s}   stage ms per clip (mean)")
    for k, r in res["inline"].items():
        st = " ".join(f"{s}={v:.1f}" for s, v in r["stage_ms_mean_per_clip"].items())
        print(f"{k:8s} {r['clips_per_s']:8.1f} {r['ms_per_clip']:8.1f} {r['mean_draws']:6.2f}   {st}")

    res["loader"] = {k: [run_loader(o, w, args.n) for w in args.workers] for k, o in MIXES.items()}
    print("\nDataLoader clips/s by workers: " + " ".join(f"{w:>8d}" for w in args.workers))
    for k, rows in res["loader"].items():
        print(f"  {k:28s}" + " ".join(f"{r['clips_per_s']:8.1f}" for r in rows))

    torch.set_num_threads(threads)
    mem = memory_batches(cfg)
    res["trainer"] = {}
    for name in args.models:
        steps = args.steps if name != "resnet18" else max(args.steps // 3, 5)
        res["trainer"][name] = train_steps(build_model(MODEL_PATHS[name]), mem, steps)
    print(f"\ntrainer images/s (in memory, {threads} threads): "
          + " ".join(f"{k}={v:.1f}" for k, v in res["trainer"].items()))
    mix = {r["workers"]: r["clips_per_s"] for r in res["loader"]["mix"]}
    res["ratio"] = {m: {w: mix[w] / t for w in mix} for m, t in res["trainer"].items()}
    print("generator (mix) / trainer ratio by workers: " + " ".join(f"{w:>6d}" for w in mix))
    for m, row in res["ratio"].items():
        print(f"  {m:40s}" + " ".join(f"{row[w]:6.2f}" for w in mix))

    res["end_to_end"] = {}
    for name in [m for m in args.models if m != "resnet18"]:
        steps = args.steps
        fed = train_steps(build_model(MODEL_PATHS[name]), loader_batches(cfg, 2, BATCH * (steps + 4)), steps)
        memo = train_steps(build_model(MODEL_PATHS[name]), mem, steps)
        res["end_to_end"][name] = {"on_the_fly_2_workers": fed, "from_memory": memo, "ratio": fed / memo}
    print("\nend to end images/s: on the fly (2 workers) / from memory")
    for m, r in res["end_to_end"].items():
        print(f"  {m:10s} {r['on_the_fly_2_workers']:7.1f} / {r['from_memory']:7.1f} = {r['ratio']:.2f}")

    if args.long:
        torch.set_num_threads(1)
        res["memory"] = run_memory(args.long)
        m = res["memory"]
        print(f"\nRSS after warm-up {m['rss_after_warmup_mib']:.0f} MiB, after {m['clips']} clips "
              f"{m['rss_after_mib']:.0f} MiB (growth {m['growth_mib']:+.1f} MiB)")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "dataset_throughput.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
