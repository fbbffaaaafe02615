"""Does another decision threshold help? Several checkpoints scored on the
same clips: the validation split (where a threshold may be chosen), the
synthetic test split, and the test split composited onto real stills, camera
still and shaken (:mod:`thermalsynth_torch.realeval`), each at a sweep of
fall-probability thresholds and at the one with the best validation
accuracy. Prints a table per checkpoint and writes
benchmarks/results/threshold_sweep.json (per-clip scores in the .npz beside
it, for other analyses: phases, kinds, backgrounds).

    python benchmarks/threshold_sweep.py --checkpoints runs/quick/last.pt runs/quick_rerun2/last.pt
        [--val 1000] [--test 2000] [--real 1000] [--real-backgrounds ../shared/data/ltd] [--workers 2]
        [overrides ...]

The clips come from the first checkpoint's config plus ``overrides`` (as
``evaluate.py`` takes them), so every checkpoint sees the same clips.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from thermalsynth_torch.checkpoint import config_with_overrides, load_detector  # noqa: E402
from thermalsynth_torch.metrics import binary_metrics  # noqa: E402
from thermalsynth_torch.realeval import condition_config, meta_loader  # noqa: E402

THRESHOLDS = tuple(round(0.05 * k, 2) for k in range(1, 20))


def score_set(models: list[torch.nn.Module], cfg, split: str, n: int, workers: int) -> dict[str, np.ndarray]:
    """Fall probabilities (models x n) of the split's first ``n`` clips, with their labels and meta, index order."""
    loader = meta_loader(cfg, split, n, 32, workers)
    scores: list[list[np.ndarray]] = [[] for _ in models]
    cols: dict[str, list] = {"labels": [], "index": [], "kinds": [], "phases": [], "backgrounds": []}
    with torch.no_grad():
        for x, y, i, kind, bg, phase, _negatives in loader:
            for j, m in enumerate(models):
                scores[j].append(torch.softmax(m(x.float()), dim=1)[:, 1].double().numpy())
            for key, v in zip(cols, (y.tolist(), i.tolist(), list(kind), list(phase), list(bg)), strict=True):
                cols[key] += v
    order = np.argsort(np.asarray(cols["index"]), kind="stable")
    out = {k: np.asarray(v)[order] for k, v in cols.items()}
    out["scores"] = np.stack([np.concatenate(s) for s in scores])[:, order]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoints", nargs="+", required=True)
    ap.add_argument("--val", type=int, default=1000)
    ap.add_argument("--test", type=int, default=2000)
    ap.add_argument("--real", type=int, default=1000)
    ap.add_argument("--real-backgrounds", default=str(ROOT.parent / "shared" / "data" / "ltd"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "threshold_sweep.json"))
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cks = [load_detector(p, device="cpu") for p in args.checkpoints]
    models = [ck.model.eval() for ck in cks]
    cfg = config_with_overrides(cks[0].config.to_dict(), args.overrides)
    sets = {"val": (cfg, "val", args.val), "test": (cfg, "test", args.test)}
    if args.real and Path(args.real_backgrounds).is_dir():
        for c in ("still", "shaken"):
            sets[f"real_{c}"] = (condition_config(cfg, args.real_backgrounds, c), "test", args.real)
    data = {}
    for name, (c, split, n) in sets.items():
        t0 = time.perf_counter()
        data[name] = score_set(models, c, split, n, args.workers)
        print(f"{name}: {n} clips scored in {time.perf_counter() - t0:.0f} s", flush=True)

    report = {"checkpoints": args.checkpoints, "overrides": args.overrides, "sets": {k: len(v["labels"])
              for k, v in data.items()}, "models": {}}
    for j, path in enumerate(args.checkpoints):
        val = data["val"]
        val_acc = [binary_metrics(val["labels"], val["scores"][j], t)["accuracy"] for t in THRESHOLDS]
        # the best validation accuracy; among equals the threshold nearest 0.5
        best = max(range(len(THRESHOLDS)), key=lambda k: (round(val_acc[k], 9), -abs(THRESHOLDS[k] - 0.5)))
        rec = {"val_accuracy_by_threshold": dict(zip(map(str, THRESHOLDS), val_acc, strict=True)),
               "best_val_threshold": THRESHOLDS[best], "at": {}}
        print(f"\n{path}: validation accuracy by threshold "
              + " ".join(f"{t:.2f}:{a * 100:.1f}" for t, a in zip(THRESHOLDS, val_acc, strict=True)))
        print("| threshold | " + " | ".join(f"{k} acc / sens / spec" for k in data) + " | FA empty real water, "
              "still / shaken |")
        print("| ---: |" + " --- |" * (len(data) + 1))
        for t in sorted({0.2, 0.3, 0.5, 0.7, THRESHOLDS[best]}):
            row, cells = {}, []
            for k, d in data.items():
                m = binary_metrics(d["labels"], d["scores"][j], t)
                row[k] = {"accuracy": m["accuracy"], "sensitivity": m["sensitivity"],
                          "specificity": m["specificity"]}
                cells.append(f"{m['accuracy'] * 100:.1f} / {m['sensitivity'] * 100:.1f} / "
                             f"{m['specificity'] * 100:.1f}")
            fa = []
            for k in ("real_still", "real_shaken"):
                if k in data:
                    e = data[k]["kinds"] == "empty"
                    fa.append(f"{int((data[k]['scores'][j][e] >= t).sum())}/{int(e.sum())}")
                    row[k]["false_alarms_empty"] = int((data[k]["scores"][j][e] >= t).sum())
            rec["at"][str(t)] = row
            mark = " (best on validation)" if t == THRESHOLDS[best] else ""
            print(f"| {t:.2f}{mark} | " + " | ".join(cells) + f" | {', '.join(fa) or '-'} |")
        report["models"][path] = rec
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    np.savez_compressed(out.with_suffix(".npz"), **{f"{k}_{f}": v for k, d in data.items() for f, v in d.items()})
    print(f"\nwrote {out} and {out.with_suffix('.npz')}")


if __name__ == "__main__":
    main()
