"""Sensitivity of detectors on the hard fall subsets of the synthetic test
split: falls seen seconds after entry, cold mannequins and the default fall
mix (``all_falls``), on the same clips
for every checkpoint, broken down by how much of the body the clip shows
(the label's visible pixels, ``dataset.min_visible_px`` = 12 at the floor) and
by fall kind, and by how strongly it shows (the sample's ``visible_contrast``:
the 8-bit levels by which ``min_visible_px`` of the person's warped pixels
change the background, the quantity ``dataset.min_visible_contrast`` tests).
Writes benchmarks/results/fall_subsets.json.

    python benchmarks/fall_subsets.py --checkpoints runs/quick/last.pt runs/quick_prev/last.pt [-n 600] [--workers 2]

The clips come from the first checkpoint's config with the subset's
overrides (``after_entry``: ``motion.after_entry_weight=1.0
motion.fall_ratio=1.0``; ``mannequin``: ``people.mannequin_ratio=1.0
motion.fall_ratio=1.0``; ``all_falls``: ``motion.fall_ratio=1.0``), the same overrides ``evaluate.py --synthetic-test``
takes; a clip counts as found when its fall probability is >= 0.5 (the
argmax of two classes, as the trainer's accuracy).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from thermalsynth_torch.checkpoint import config_with_overrides, load_detector, read_checkpoint  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402

SUBSETS = {
    "all_falls": ["motion.fall_ratio=1.0"],
    "after_entry": ["motion.after_entry_weight=1.0", "motion.fall_ratio=1.0"],
    "mannequin": ["people.mannequin_ratio=1.0", "motion.fall_ratio=1.0"],
}
VISIBLE_BINS = ((12, 16), (16, 25), (25, 50), (50, 100), (100, None))
CONTRAST_BINS = ((0, 4), (4, 8), (8, 16), (16, 32), (32, None))


class _Subset(torch.utils.data.Dataset):
    """Map-style view of the test split: ``(clip, label, visible_px, visible_contrast, kind)``."""

    def __init__(self, cfg, n: int) -> None:
        self.ds = ThermalSynthDataset(cfg, split="test", num_samples=n, return_meta=True)

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int):
        clip, label, meta = self.ds.sample(i)
        return clip, label, int(meta["visible_px"]), float(meta["visible_contrast"]), str(meta["kind"])


def _bin_name(lo: int, hi: int | None) -> str:
    return f"{lo}-{hi}" if hi is not None else f">={lo}"


def _binned(found: np.ndarray, value: np.ndarray, bins) -> dict:
    out = {}
    for lo, hi in bins:
        sel = (value >= lo) & (value < (hi if hi is not None else np.inf))
        out[_bin_name(lo, hi)] = {"n": int(sel.sum()), "sensitivity": float(found[sel].mean()) if sel.any() else None}
    return out


def sensitivity_table(found: np.ndarray, visible: np.ndarray, kinds: list[str],
                      contrast: np.ndarray | None = None) -> dict:
    """Share of falls found, overall, per visible-pixel bin, per contrast bin (levels) and per kind."""
    out = {"n": int(len(found)), "sensitivity": float(found.mean()) if len(found) else float("nan"),
           "by_visible_px": _binned(found, visible, VISIBLE_BINS), "by_kind": {}}
    if contrast is not None:
        out["by_visible_contrast"] = _binned(found, contrast, CONTRAST_BINS)
    ks = np.asarray(kinds)
    for k in sorted(set(kinds)):
        sel = ks == k
        out["by_kind"][k] = {"n": int(sel.sum()), "sensitivity": float(found[sel].mean())}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoints", nargs="+", required=True, help="trainer checkpoints (.pt); the first's config "
                    "makes the clips")
    ap.add_argument("-n", type=int, default=600, help="clips per subset (default 600)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--subsets", nargs="+", default=list(SUBSETS), choices=list(SUBSETS))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "fall_subsets.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    base = read_checkpoint(args.checkpoints[0])["config"]
    models = [load_detector(p, device="cpu") for p in args.checkpoints]
    result = {"meta": {"checkpoints": args.checkpoints, "n": args.n, "split": "test", "threshold": 0.5,
                       "clips_from": args.checkpoints[0]}, "subsets": {}}
    for name in args.subsets:
        cfg = config_with_overrides(base, SUBSETS[name])
        loader = torch.utils.data.DataLoader(_Subset(cfg, args.n), batch_size=32, num_workers=args.workers)
        probs: list[list[np.ndarray]] = [[] for _ in models]
        labels, visible, contrast, kinds = [], [], [], []
        t0 = time.perf_counter()
        with torch.inference_mode():
            for x, y, vis, con, kind in loader:
                for j, m in enumerate(models):
                    probs[j].append(torch.softmax(m.model(x.float()), 1)[:, 1].double().numpy())
                labels += y.tolist()
                visible += vis.tolist()
                contrast += con.tolist()
                kinds += list(kind)
        lab, vis, con = np.asarray(labels), np.asarray(visible), np.asarray(contrast)
        rows = {}
        for path, p in zip(args.checkpoints, probs, strict=True):
            found = np.concatenate(p)[lab == 1] >= 0.5
            rows[path] = sensitivity_table(found, vis[lab == 1], [k for k, lb in zip(kinds, lab, strict=True) if lb],
                                           con[lab == 1])
        result["subsets"][name] = {"overrides": SUBSETS[name], "n_fall": int((lab == 1).sum()),
                                   "seconds": time.perf_counter() - t0, "checkpoints": rows}
        print(f"\n{name} ({int((lab == 1).sum())} falls of {len(lab)} clips, {time.perf_counter() - t0:.0f} s)")
        for key, bins, unit in (("by_visible_px", VISIBLE_BINS, " px"), ("by_visible_contrast", CONTRAST_BINS, " lv")):
            print(" | ".join(["checkpoint", "all"] + [_bin_name(lo, hi) + unit for lo, hi in bins]))
            for path, r in rows.items():
                cells = [path, f"{r['sensitivity']:.3f} ({r['n']})"]
                for b in r[key].values():
                    cells.append("-" if b["sensitivity"] is None else f"{b['sensitivity']:.2f} ({b['n']})")
                print(" | ".join(cells))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
