"""Does the detector fire on mirrored far scenes? (issue 13, item 3)

Empty procedural water, drawn with the checkpoint config's background
settings, once without the mirrored far scene (``background.scene_reflection
= [0, 0]``) and once with the given range (default that of
``configs/quick.yaml``); the same clips (same seed and index: the mirror's
draws come last, so only the water differs). Each clip's first frame is
water-warped with the checkpoint's polygon and fed as a still (the frame
three times; 8-bit levels rounded as the camera does). Any fall probability
over the threshold is a false alarm.

A detector that never saw the mirror while training and fires more with it
has learnt that bright static structure on dark water is a body.

Usage::

    python benchmarks/mirror_probe.py --checkpoint runs/quick/best.pt [--checkpoint OTHER ...] [--clips 200]

Prints a table and writes ``benchmarks/results/mirror_probe.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch.backgrounds.procedural import ProceduralHarbourSource, ProceduralParams  # noqa: E402
from thermalsynth_torch.checkpoint import load_detector  # noqa: E402
from thermalsynth_torch.warp import water_homography, water_warp_opencv  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "mirror_probe.json"
QUICK_MIRROR = (0.25, 1.5)
SEED = 7  # background seed of the probe clips: not the training seed 0


def empty_crops(params: ProceduralParams, n: int, hom: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(n, 3, h, w) float32 in [0, 1]: the first frame of clips 0..n-1, warped, three times."""
    src = ProceduralHarbourSource(n_clips=n, seed=SEED, params=params)
    out = np.empty((n, 3, *size), np.float32)
    for i in range(n):
        f = src.clip(i, 1).frames[0].astype(np.float32)
        c = water_warp_opencv(f[None], None, *size, homography=hom)[0]
        out[i] = np.clip(np.rint(c), 0.0, 255.0)[None] / 255.0
    return out


@torch.inference_mode()
def fall_probability(model: torch.nn.Module, x: np.ndarray, batch: int = 64) -> np.ndarray:
    p = [torch.softmax(model(torch.from_numpy(x[i:i + batch])).float(), 1)[:, 1] for i in range(0, len(x), batch)]
    return torch.cat(p).double().numpy()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", type=Path, action="append", required=True)
    ap.add_argument("--clips", type=int, default=200)
    ap.add_argument("--mirror", type=float, nargs=2, default=QUICK_MIRROR, metavar=("LO", "HI"))
    ap.add_argument("--threshold", type=float, default=0.5)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rows, crops = [], {}
    for ck_path in args.checkpoint:
        ck = load_detector(ck_path, device="cpu")
        bg, wc = ck.config.background, ck.config.warp
        size = (wc.height, wc.width)
        hom = water_homography(wc.polygon, *size)
        for name, rng in (("no mirror", (0.0, 0.0)), ("mirror", tuple(args.mirror))):
            params = ProceduralParams(dt_s=bg.frame_interval_s, look=bg.look, scene_reflection=rng)
            key = (bg.frame_interval_s, bg.look, rng, tuple(map(tuple, wc.polygon)), size)
            if key not in crops:
                crops[key] = empty_crops(params, args.clips, hom, size)
            p = fall_probability(ck.model, crops[key])
            rows.append({"checkpoint": str(ck_path), "trained_with_mirror": list(getattr(bg, "scene_reflection",
                                                                                        (0.0, 0.0))),
                         "water": name, "range": list(rng), "clips": int(len(p)), "mean_p": float(p.mean()),
                         "p90": float(np.quantile(p, 0.9)), "false_alarms": int((p > args.threshold).sum())})
    print("| checkpoint | trained with mirror | water | mean p | p90 | false alarms |")
    print("| --- | --- | --- | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['checkpoint']} | {r['trained_with_mirror']} | {r['water']} | {r['mean_p']:.3f} | "
              f"{r['p90']:.3f} | {r['false_alarms']}/{r['clips']} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"rows": rows, "threshold": args.threshold, "seed": SEED,
                                    "seconds": time.perf_counter() - t0}, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
