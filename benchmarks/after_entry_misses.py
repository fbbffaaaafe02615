"""Which falls seen seconds after entry a model misses: the after-entry falls
among the first ``-n`` clips of the test split, composited onto the real
stills of ``--folder`` (the still condition of ``realeval``) and over the
procedural backgrounds, found or not at ``--threshold``, split by their
visible pixels and their contrast in the water crop (``SampleMeta.visible_px``,
``visible_contrast``: the label's own measures) and by people against cold
mannequins. Prints tables and writes benchmarks/results/after_entry_misses.json.

    python benchmarks/after_entry_misses.py --checkpoint runs/quick/last.pt [-n 1000] [--folder ../shared/data/ltd]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.utils.data import DataLoader  # noqa: E402

from thermalsynth_torch.checkpoint import load_detector  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402
from thermalsynth_torch.realeval import condition_config  # noqa: E402

PX_BINS = ((12, 20), (20, 30), (30, 50), (50, 10**6))
CONTRAST_BINS = ((16, 25), (25, 40), (40, 60), (60, 10**6))


def after_entry_falls(model: torch.nn.Module, cfg, n: int, workers: int) -> list[dict]:
    """Score, visible pixels, contrast (levels), mannequin flag of every after-entry fall of the first n test clips."""
    ds = ThermalSynthDataset(cfg, split="test", num_samples=n, return_meta=True, block=32)
    out = []
    for x, _, m in DataLoader(ds, batch_size=32, num_workers=workers):
        with torch.inference_mode():
            p = torch.softmax(model(x), 1)[:, 1].double().numpy()
        for j, phase in enumerate(m["phase"]):
            if phase == "after_entry":
                out.append({"index": int(m["index"][j]), "score": float(p[j]), "visible_px": int(m["visible_px"][j]),
                            "contrast": float(m["visible_contrast"][j]), "mannequin": bool(m["mannequin"][j])})
    return out


def table(rows: list[dict], threshold: float) -> dict:
    found = np.array([r["score"] >= threshold for r in rows])
    mq = np.array([r["mannequin"] for r in rows])
    px = np.array([r["visible_px"] for r in rows])
    con = np.array([r["contrast"] for r in rows])

    def share(sel: np.ndarray) -> dict:
        return {"n": int(sel.sum()), "found": float(found[sel].mean()) if sel.any() else None}

    return {"all": share(np.ones(len(rows), bool)), "people": share(~mq), "mannequins": share(mq),
            "by_visible_px": {f"{lo}-{hi}": share((px >= lo) & (px < hi)) for lo, hi in PX_BINS},
            "by_contrast": {f"{lo}-{hi}": {"people": share(~mq & (con >= lo) & (con < hi)),
                                           "mannequins": share(mq & (con >= lo) & (con < hi))}
                            for lo, hi in CONTRAST_BINS},
            "median_contrast": {"people": float(np.median(con[~mq])) if (~mq).any() else None,
                                "mannequins": float(np.median(con[mq])) if mq.any() else None},
            "misses": int((~found).sum()), "misses_mannequins": int((~found & mq).sum()),
            "misses_below_40_levels": int((~found & (con < 40)).sum())}


def _pct(d: dict) -> str:
    return "-" if d["found"] is None else f"{100 * d['found']:.1f} % of {d['n']}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("-n", type=int, default=1000)
    ap.add_argument("--folder", default=str(ROOT.parent / "shared" / "data" / "ltd"))
    ap.add_argument("--threshold", type=float, default=0.5)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    ck = load_detector(args.checkpoint, device="cpu")
    model = ck.model.eval()
    sets = {"real_still": condition_config(ck.config, args.folder, "still"), "procedural": ck.config}
    res = {}
    for name, cfg in sets.items():
        rows = after_entry_falls(model, cfg, args.n, args.workers)
        res[name] = {"summary": table(rows, args.threshold), "falls": rows}
    print(f"after-entry falls among the first {args.n} test clips, found at threshold {args.threshold}\n")
    print("| | " + " | ".join(sets) + " |\n| --- |" + " ---: |" * len(sets))
    for key in ("all", "people", "mannequins"):
        print(f"| {key} | " + " | ".join(_pct(res[s]["summary"][key]) for s in sets) + " |")
    for lo, hi in PX_BINS:
        print(f"| {lo}-{hi if hi < 10**6 else ''} visible px | "
              + " | ".join(_pct(res[s]["summary"]["by_visible_px"][f"{lo}-{hi}"]) for s in sets) + " |")
    for lo, hi in CONTRAST_BINS:
        for who in ("people", "mannequins"):
            print(f"| contrast {lo}-{hi if hi < 10**6 else ''} levels, {who} | "
                  + " | ".join(_pct(res[s]["summary"]["by_contrast"][f"{lo}-{hi}"][who]) for s in sets) + " |")
    for s in sets:
        sm = res[s]["summary"]
        print(f"\n{s}: {sm['misses']} misses, {sm['misses_mannequins']} of them mannequins, "
              f"{sm['misses_below_40_levels']} below 40 levels of contrast")
    out = ROOT / "benchmarks" / "results" / "after_entry_misses.json"
    out.write_text(json.dumps({"checkpoint": args.checkpoint, "n": args.n, "threshold": args.threshold,
                               "folder": args.folder, "results": res}, indent=1) + "\n")
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
