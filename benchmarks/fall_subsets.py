"""Sensitivity of detectors on the hard fall subsets of the synthetic test
split: falls seen seconds after entry, cold mannequins (also split into those
seen after entry and those seen in the air or the splash) and the default fall
mix (``all_falls``), on the same clips
for every checkpoint, broken down by how much of the body the clip shows
(the label's visible pixels, ``dataset.min_visible_px`` = 12 at the floor), by
fall kind, by the phase the frames show (``SampleMeta.phase``) and by how
strongly it shows (the sample's ``visible_contrast``:
the 8-bit levels by which ``min_visible_px`` of the person's warped pixels
change the background, the quantity ``dataset.min_visible_contrast`` tests).
And the false alarms on no-fall clips that each hold one kind of hard
negative (``neg_*``: every clip has it, the others off; ``neg_none``: no hard
negative at all), the cases a small afloat body must be told from.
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
from thermalsynth_torch.distractors import KINDS as DISTRACTOR_KINDS  # noqa: E402

SUBSETS = {
    "all_falls": ["motion.fall_ratio=1.0"],
    "after_entry": ["motion.after_entry_weight=1.0", "motion.fall_ratio=1.0"],
    "mannequin": ["people.mannequin_ratio=1.0", "motion.fall_ratio=1.0"],
    "mannequin_after_entry": ["people.mannequin_ratio=1.0", "motion.fall_ratio=1.0", "motion.after_entry_weight=1.0"],
    "mannequin_before_entry": ["people.mannequin_ratio=1.0", "motion.fall_ratio=1.0", "motion.after_entry_weight=0.0"],
}
_NO_HARD_NEGATIVES = [f"distractors.{k}_probability=0.0" for k in DISTRACTOR_KINDS] + [
    "people.bystander_ratio=0.0", "people.reflections=false"]
NEGATIVE_SUBSETS = {
    "neg_none": ["motion.fall_ratio=0.0", *_NO_HARD_NEGATIVES],
    **{f"neg_{k}": ["motion.fall_ratio=0.0", *_NO_HARD_NEGATIVES, f"distractors.{k}_probability=1.0"]
       for k in DISTRACTOR_KINDS},
    "neg_bystanders": ["motion.fall_ratio=0.0", *_NO_HARD_NEGATIVES, "people.bystander_ratio=1.0",
                       "people.reflections=true"],
}
"""No-fall clips, each subset holding one kind of hard negative in every clip (the people of the no-fall
motions are there in all of them: ``motion.fall_ratio=0.0`` keeps the no-fall mix)."""
VISIBLE_BINS = ((12, 16), (16, 25), (25, 50), (50, 100), (100, None))
CONTRAST_BINS = ((0, 4), (4, 8), (8, 16), (16, 32), (32, None))


class TestSplitMeta(torch.utils.data.Dataset):
    """Map-style view of the first ``n`` samples of the test split: ``(clip, label, *fields(meta))``
    (a DataLoader's workers send only the fields, not the whole meta with its full-frame masks)."""

    def __init__(self, cfg, n: int) -> None:
        self.ds = ThermalSynthDataset(cfg, split="test", num_samples=n, return_meta=True)

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int):
        clip, label, meta = self.ds.sample(i)
        return (clip, label, *self.fields(meta))

    @staticmethod
    def fields(meta: dict) -> tuple:
        """Here: visible pixels, visible contrast (levels), motion kind, fall phase."""
        return int(meta["visible_px"]), float(meta["visible_contrast"]), str(meta["kind"]), str(meta["phase"])


def _bin_name(lo: int, hi: int | None) -> str:
    return f"{lo}-{hi}" if hi is not None else f">={lo}"


def _binned(found: np.ndarray, value: np.ndarray, bins) -> dict:
    out = {}
    for lo, hi in bins:
        sel = (value >= lo) & (value < (hi if hi is not None else np.inf))
        out[_bin_name(lo, hi)] = {"n": int(sel.sum()), "sensitivity": float(found[sel].mean()) if sel.any() else None}
    return out


def _by_value(found: np.ndarray, values) -> dict:
    vs = np.asarray(values)
    return {str(v): {"n": int((vs == v).sum()), "sensitivity": float(found[vs == v].mean())} for v in np.unique(vs)}


def sensitivity_table(found: np.ndarray, visible: np.ndarray, kinds,
                      contrast: np.ndarray | None = None, phases=None) -> dict:
    """Share of falls found, overall, per visible-pixel bin, per contrast bin (levels), per kind and per phase."""
    out = {"n": int(len(found)), "sensitivity": float(found.mean()) if len(found) else float("nan"),
           "by_visible_px": _binned(found, visible, VISIBLE_BINS), "by_kind": _by_value(found, kinds)}
    if contrast is not None:
        out["by_visible_contrast"] = _binned(found, contrast, CONTRAST_BINS)
    if phases is not None:
        out["by_phase"] = _by_value(found, phases)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoints", nargs="+", required=True, help="trainer checkpoints (.pt); the first's config "
                    "makes the clips")
    ap.add_argument("-n", type=int, default=600, help="clips per subset (default 600)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--subsets", nargs="+", default=[*SUBSETS, *NEGATIVE_SUBSETS],
                    choices=[*SUBSETS, *NEGATIVE_SUBSETS])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "fall_subsets.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    base = read_checkpoint(args.checkpoints[0])["config"]
    models = [load_detector(p, device="cpu") for p in args.checkpoints]
    result = {"meta": {"checkpoints": args.checkpoints, "n": args.n, "split": "test", "threshold": 0.5,
                       "clips_from": args.checkpoints[0]}, "subsets": {}}
    for name in args.subsets:
        overrides = {**SUBSETS, **NEGATIVE_SUBSETS}[name]
        cfg = config_with_overrides(base, overrides)
        loader = torch.utils.data.DataLoader(TestSplitMeta(cfg, args.n), batch_size=32, num_workers=args.workers)
        probs: list[list[np.ndarray]] = [[] for _ in models]
        labels, visible, contrast, kinds, phases = [], [], [], [], []
        t0 = time.perf_counter()
        with torch.inference_mode():
            for x, y, vis, con, kind, phase in loader:
                for j, m in enumerate(models):
                    probs[j].append(torch.softmax(m.model(x.float()), 1)[:, 1].double().numpy())
                labels += y.tolist()
                visible += vis.tolist()
                contrast += con.tolist()
                kinds += list(kind)
                phases += list(phase)
        lab, vis, con = np.asarray(labels), np.asarray(visible), np.asarray(contrast)
        fall = lab == 1
        seconds = time.perf_counter() - t0
        if name in NEGATIVE_SUBSETS:
            alarms = {path: float((np.concatenate(p)[lab == 0] >= 0.5).mean()) for path, p in
                      zip(args.checkpoints, probs, strict=True)}
            result["subsets"][name] = {"overrides": overrides, "n_no_fall": int((lab == 0).sum()),
                                       "seconds": seconds, "false_alarm_rate": alarms}
            print(f"\n{name} ({int((lab == 0).sum())} no-fall clips, {seconds:.0f} s): false alarms "
                  + ", ".join(f"{path} {a:.3f}" for path, a in alarms.items()))
            continue
        rows = {}
        for path, p in zip(args.checkpoints, probs, strict=True):
            found = np.concatenate(p)[fall] >= 0.5
            rows[path] = sensitivity_table(found, vis[fall], np.asarray(kinds)[fall], con[fall],
                                           np.asarray(phases)[fall])
        result["subsets"][name] = {"overrides": overrides, "n_fall": int(fall.sum()),
                                   "seconds": seconds, "checkpoints": rows}
        print(f"\n{name} ({int(fall.sum())} falls of {len(lab)} clips, {seconds:.0f} s)")
        for key, bins, unit in (("by_visible_px", VISIBLE_BINS, " px"), ("by_visible_contrast", CONTRAST_BINS, " lv")):
            print(" | ".join(["checkpoint", "all"] + [_bin_name(lo, hi) + unit for lo, hi in bins]))
            for path, r in rows.items():
                cells = [path, f"{r['sensitivity']:.3f} ({r['n']})"]
                for b in r[key].values():
                    cells.append("-" if b["sensitivity"] is None else f"{b['sensitivity']:.2f} ({b['n']})")
                print(" | ".join(cells))
        print("by phase: " + "; ".join(f"{path} " + ", ".join(f"{ph or '-'} {b['sensitivity']:.2f} ({b['n']})"
                                                            for ph, b in r["by_phase"].items())
                                       for path, r in rows.items()))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
