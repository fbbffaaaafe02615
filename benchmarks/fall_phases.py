"""Which fall phases the clips deliver against the shares drawn, with and
without ``dataset.keep_fall_phase``, and what keeping them costs.

A fall that is not visible (too small, under the surface, hidden, too faint)
is redrawn. Without ``keep_fall_phase`` the redraw draws its phase anew, so
the phase least often visible (after entry: a 3-10 px head, or under the
surface, in most frame windows) reaches the clips less often than
``motion.after_entry_weight`` says. This renders ``-n`` fall clips
(``motion.fall_ratio=1.0``) of one config both ways, interleaved in one
process with one torch thread (the machine is shared: compare the two
columns of one run), and prints per variant the delivered phase shares, the
mannequin share, the draws per clip, the milliseconds per clip and the
label's visible pixels of the after-entry falls and of the rest. Writes benchmarks/results/fall_phases.json.

    python benchmarks/fall_phases.py [-n 200] [--config configs/quick.yaml] [overrides ...]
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402
from thermalsynth_torch.motion import FALL_PHASES  # noqa: E402
from thermalsynth_torch.sample import motion_params  # noqa: E402

VARIANTS = ("false", "true")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "fall_phases.json"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    torch.set_num_threads(1)
    sets = {}
    for v in VARIANTS:
        cfg = load_config(args.config, [*args.overrides, "motion.fall_ratio=1.0", f"dataset.keep_fall_phase={v}"])
        ds = ThermalSynthDataset(cfg, split="train", num_samples=args.n, return_meta=True)
        ds.sample(10**6)  # the renderer, the body model and a background built before the clock runs
        sets[v] = ds
    drawn = dict(zip(FALL_PHASES, _drawn_shares(sets["false"]), strict=True))
    rows: dict[str, list[dict]] = {v: [] for v in VARIANTS}
    for i in range(args.n):
        for v in VARIANTS:  # interleaved: the machine's drift hits both alike
            t0 = time.perf_counter()
            _, _, meta = sets[v].sample(i)
            rows[v].append({"ms": (time.perf_counter() - t0) * 1e3, "phase": meta["phase"], "tries": meta["tries"],
                            "mannequin": bool(meta["mannequin"]), "visible_px": int(meta["visible_px"])})
    report = {"config": args.config, "overrides": args.overrides, "n": args.n, "drawn_shares": drawn, "variants": {}}
    print(f"{args.n} fall clips of {args.config} {' '.join(args.overrides)}; phase shares drawn: "
          + ", ".join(f"{k} {v:.2f}" for k, v in drawn.items() if v > 0))
    print("| keep_fall_phase | mid_air | splash | after_entry | mannequins | draws per clip | ms per clip "
          "| visible px p10/p50/p90, after entry | others |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |")
    for v in VARIANTS:
        r = rows[v]
        phases = np.array([x["phase"] for x in r])
        px = np.array([x["visible_px"] for x in r])
        after = phases == "after_entry"
        rec = {"shares": {p: float((phases == p).mean()) for p in FALL_PHASES},
               "mannequin_share": float(np.mean([x["mannequin"] for x in r])),
               "tries_mean": float(np.mean([x["tries"] for x in r])),
               "ms_per_clip": float(np.mean([x["ms"] for x in r])),
               "visible_px_after_entry": _q(px[after]), "visible_px_other": _q(px[~after])}
        report["variants"][v] = rec
        s = rec["shares"]
        print(f"| {v} | {s['mid_air']:.3f} | {s['splash']:.3f} | {s['after_entry']:.3f} | "
              f"{rec['mannequin_share']:.3f} | {rec['tries_mean']:.2f} | {rec['ms_per_clip']:.0f} | "
              f"{_fmt(rec['visible_px_after_entry'])} | {_fmt(rec['visible_px_other'])} |")
    ratio = report["variants"]["true"]["ms_per_clip"] / report["variants"]["false"]["ms_per_clip"]
    report["time_ratio_true_over_false"] = ratio
    print(f"time per fall clip, kept / redrawn phases: {ratio:.2f}x")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


def _drawn_shares(ds: ThermalSynthDataset) -> list[float]:
    """The phase weights of the dataset's fall draws, normalised (what one draw picks)."""
    w = np.asarray(motion_params(ds.config).phase_weights, np.float64)
    return [float(x) for x in w / w.sum()]


def _q(x: np.ndarray) -> list[float] | None:
    return [float(v) for v in np.percentile(x, (10, 50, 90))] if len(x) else None


def _fmt(q: list[float] | None) -> str:
    return "-" if q is None else "/".join(f"{v:.0f}" for v in q)


if __name__ == "__main__":
    main()
