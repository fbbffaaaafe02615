"""Clips per second of two revisions of this repository, alternating in one
session (the machine is shared: only ratios within one run mean anything).
The fall motions alone (``fall_motion``: motion draws of the fall kinds in
turn, no body or rendering), then fall, no-fall and the default mix clips,
the dataset's stream in one process each (one torch thread, like one
DataLoader worker), background cache warmed where there is one. Each revision reads its own
``--config`` (default ``configs/default.yaml``, the shipped default; ``builtin``
for the built-in defaults the paper presets start from). Writes
benchmarks/results/compare_revisions.json.

    python benchmarks/compare_revisions.py --before 16223d1 [--after WORKTREE] [-n 200] [--rounds 2] [--config C]
                                           [--together]

``--before`` is checked out into a temporary git worktree; ``--after``
defaults to this working tree. ``--together`` runs the two revisions at once,
one process each, one section at a time (both finish a section before the
next starts): the drift of a shared machine between minutes then reaches both
alike, at the cost of the two contending for the cores, caches and memory.
Their timed loops overlap only mostly (start-up and warm-up differ, and the
faster one ends first, leaving the other alone), which pulls the ratio
slightly towards 1.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import IO

ROOT = Path(__file__).resolve().parents[1]

MEASURE = r'''
import json, os, sys, time
os.environ["PYOPENGL_PLATFORM"] = "egl"
sys.path.insert(0, sys.argv[1])
import torch
torch.set_num_threads(1)
from thermalsynth_torch import load_config
from thermalsynth_torch.dataset import ThermalSynthDataset
from thermalsynth_torch.sample import _background
out = {}
cfg_path = None if sys.argv[3] == "builtin" else os.path.join(sys.argv[1], sys.argv[3])
sections = sys.argv[4].split(",")
if "fall_motion" in sections:
    # the fall motions alone (no body, no rendering): draws per second over the fall kinds in turn
    import numpy as np
    from thermalsynth_torch.motion import sample_motion
    from thermalsynth_torch.sample import motion_params
    cfg = load_config(cfg_path, [])
    params, kinds, rng = motion_params(cfg), cfg.motion.fall_kinds, np.random.default_rng(0)
    for i in range(10):
        sample_motion(kinds[i % len(kinds)], rng, params, cfg.clip.n_frames, 1.75)
    t0 = time.perf_counter()
    for i in range(int(sys.argv[2])):
        sample_motion(kinds[i % len(kinds)], rng, params, cfg.clip.n_frames, 1.75)
    out["fall_motion"] = int(sys.argv[2]) / (time.perf_counter() - t0)
for name, ov in (("fall", ["motion.fall_ratio=1.0"]), ("no_fall", ["motion.fall_ratio=0.0"]), ("mix", [])):
    if name not in sections:
        continue
    ds = ThermalSynthDataset(load_config(cfg_path, ov), num_samples=int(sys.argv[2]))
    for i in range(5):
        ds.sample(10**6 + i)
    st = ds._worker()
    for j in range(min(len(st.source), ds.config.dataset.background_cache)):  # nothing to warm without a cache
        _background(st, ds.config, j)
    t0 = time.perf_counter()
    for _ in ds:  # the stream a loader worker runs (a revision with dataset.generation_batch: clips together)
        pass
    out[name] = int(sys.argv[2]) / (time.perf_counter() - t0)
print(json.dumps(out))
'''
SECTIONS = ("fall_motion", "fall", "no_fall", "mix")


def _start(tree: Path, n: int, config: str,
           sections: tuple[str, ...] = SECTIONS) -> tuple[subprocess.Popen, IO[str]]:
    # stderr to a file, not a pipe: a process whose pipe is not read yet (the second of --together)
    # must not stall on a full one while it is timed
    err = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen([sys.executable, "-c", MEASURE, str(tree), str(n), config, ",".join(sections)],
                            stdout=subprocess.PIPE, stderr=err, text=True, cwd=tempfile.gettempdir(),
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    return proc, err


def _result(started: tuple[subprocess.Popen, IO[str]], tree: Path) -> dict:
    proc, err = started
    out, _ = proc.communicate()
    with err:
        err.seek(0)
        if proc.returncode:
            raise SystemExit(f"measuring {tree} failed:\n{err.read()[-2000:]}")
    return json.loads(out.strip().splitlines()[-1])


def measure(tree: Path, n: int, config: str) -> dict:
    return _result(_start(tree, n, config), tree)


def measure_together(trees: tuple[tuple[str, Path], ...], n: int, config: str) -> list[tuple[str, dict]]:
    # one section at a time, both revisions at once: each section of one is timed while the same
    # section of the other runs (a faster revision would otherwise meet the other's heavier sections)
    res: dict[str, dict] = {name: {} for name, _ in trees}
    for section in SECTIONS:
        started = [(name, tree, _start(tree, n, config, (section,))) for name, tree in trees]
        try:
            for name, tree, one in started:
                res[name].update(_result(one, tree))
        finally:  # one failed: stop the other before its worktree goes
            for _, _, (proc, _) in started:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    return list(res.items())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", required=True, help="git revision")
    ap.add_argument("--after", type=Path, default=ROOT, help="a working tree (default: this one)")
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--together", action="store_true",
                    help="run the two revisions at once, section by section, one process each (a machine "
                         "with >= 2 cores): both see the same drift of a shared machine, at the cost of their "
                         "contending with each other")
    ap.add_argument("--config", default="configs/default.yaml",
                    help="config path relative to each tree, or 'builtin' (default: configs/default.yaml)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(before), args.before],
                       check=True, capture_output=True)
        try:
            runs: dict[str, list[dict]] = {"before": [], "after": []}
            trees = (("before", before), ("after", args.after))
            for _ in range(args.rounds):
                if args.together:
                    done = measure_together(trees, args.n, args.config)
                else:
                    done = [(name, measure(tree, args.n, args.config)) for name, tree in trees]
                for name, res in done:
                    runs[name].append(res)
                    print(name, {k: round(v, 1) for k, v in res.items()}, flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(before)],
                           capture_output=True)
    mean = {k: {c: statistics.fmean(r[c] for r in v) for c in v[0]} for k, v in runs.items()}
    print(f"\n{'':12s} {'before':>8s} {'after':>8s} {'ratio':>6s}  (per second, mean of {args.rounds} rounds"
          f"{', the revisions together' if args.together else ''})")
    for c in mean["before"]:
        print(f"{c:12s} {mean['before'][c]:8.1f} {mean['after'][c]:8.1f} {mean['after'][c] / mean['before'][c]:6.2f}")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare_revisions.json").write_text(json.dumps(
        {"before": args.before, "after": str(args.after), "config": args.config, "n": args.n,
         "together": args.together, "runs": runs,
         "mean": mean}, indent=1))


if __name__ == "__main__":
    main()
