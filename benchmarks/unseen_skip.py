"""What skipping the render of fall tries that cannot show saves
(:func:`thermalsynth_torch.sample.may_show_in_crop`): the same clips made with
the rule on and off, alternating in one process (the machine is shared: only
the ratios of one run mean anything), one torch thread like one DataLoader
worker. Counts the rendered person tries, times the samples' render stage and
the whole clip, and checks that both ways give the same clips, bit for bit.
Prints a table and writes benchmarks/results/unseen_skip.json.

    python benchmarks/unseen_skip.py [-n 120] [--rounds 3] [--config configs/quick.yaml] [overrides ...]

``-n`` clips per round and mode (falls only: ``motion.fall_ratio=1``, and the
config's own mix).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch import load_config, sample  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402

RULE = sample.may_show_in_crop


def run(ds: ThermalSynthDataset, first: int, n: int, skip: bool) -> dict:
    """``n`` clips from index ``first`` with the rule on or off."""
    sample.may_show_in_crop = RULE if skip else (lambda *args: True)
    renders = [0]
    person_layers = sample.person_layers

    def counted(*args, **kw):
        out = person_layers(*args, **kw)
        renders[0] += out is not None
        return out

    sample.person_layers = counted
    digest, render_ms = hashlib.sha256(), 0.0
    t0 = time.perf_counter()
    try:
        for _, (x, y, meta) in ds.generate(range(first, first + n)):
            digest.update(x.numpy().tobytes())
            digest.update(int(y).to_bytes(8, "little"))
            render_ms += meta["timings_ms"]["render"]
    finally:
        sample.person_layers, sample.may_show_in_crop = person_layers, RULE
    wall = time.perf_counter() - t0
    return {"ms_per_clip": wall / n * 1e3, "render_ms_per_clip": render_ms / n, "renders_per_clip": renders[0] / n,
            "sha256": digest.hexdigest()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    torch.set_num_threads(1)
    results: dict = {"config": args.config, "overrides": args.overrides, "n": args.n, "rounds": args.rounds}
    print(f"{'clips':8s} {'rule':4s} {'ms/clip':>8s} {'render ms':>9s} {'renders':>8s}   (per clip, mean of rounds)")
    for name, extra in (("falls", ["motion.fall_ratio=1.0"]), ("mix", [])):
        ds = ThermalSynthDataset(load_config(args.config, args.overrides + extra), num_samples=args.n, return_meta=True)
        for i in range(3):
            ds.sample(10**6 + i)  # the renderer and the body model made before the clock runs
        rows = {"on": [], "off": []}
        for r in range(args.rounds):
            for mode in (("on", "off") if r % 2 == 0 else ("off", "on")):
                rows[mode].append(run(ds, r * args.n, args.n, mode == "on"))
        same = all(a["sha256"] == b["sha256"] for a, b in zip(rows["on"], rows["off"], strict=True))
        if not same:
            raise SystemExit(f"{name}: the clips differ with the rule on and off")
        summary = {}
        for mode, rs in rows.items():
            summary[mode] = {k: statistics.fmean(x[k] for x in rs) for k in ("ms_per_clip", "render_ms_per_clip",
                                                                             "renders_per_clip")}
            s = summary[mode]
            print(f"{name:8s} {mode:4s} {s['ms_per_clip']:8.1f} {s['render_ms_per_clip']:9.2f} "
                  f"{s['renders_per_clip']:8.2f}")
        ratio = summary["on"]["ms_per_clip"] / summary["off"]["ms_per_clip"]
        fewer = summary["on"]["renders_per_clip"] / summary["off"]["renders_per_clip"]
        print(f"{name:8s} on/off time {ratio:.3f}, renders {fewer:.3f}; clips identical")
        results[name] = {**summary, "time_ratio_on_off": ratio, "render_ratio_on_off": fewer, "identical": same,
                         "rounds": {m: rs for m, rs in rows.items()}}
    out = ROOT / "benchmarks" / "results" / "unseen_skip.json"
    out.write_text(json.dumps(results, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
