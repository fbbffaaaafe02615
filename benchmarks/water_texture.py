"""How far the water texture itself strays from its neighbourhood, in the
warped crop the detector sees: real LTD frames against procedural
backgrounds. It is the scale ``dataset.min_visible_contrast`` is set against:
a person whose ``min_visible_px`` brightest pixels change the water by less
than what the waves do by themselves cannot be told from them.

    python benchmarks/water_texture.py [--real ../shared/data/ltd] [-n 16] [--config configs/quick.yaml]

Per crop (first frame of a clip): percentiles 50 / 90 / 99 of ``|crop -
median7x7(crop)|`` (8-bit levels) and percentiles 5 / 50 / 95 of the levels.
Writes benchmarks/results/water_texture.json.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402
from thermalsynth_torch.imagefiles import list_images, read_grey  # noqa: E402
from thermalsynth_torch.warp import water_warp_opencv  # noqa: E402


def texture_stats(crop: np.ndarray) -> dict:
    """Deviation from the 7x7 median and level percentiles of one crop (H, W), 8-bit levels."""
    c = np.clip(crop, 0.0, 255.0).astype(np.float32)
    dev = np.abs(c - cv2.medianBlur(c.round().astype(np.uint8), 7).astype(np.float32))
    p = np.percentile(dev, [50, 90, 99])
    lv = np.percentile(c, [5, 50, 95])
    return {"dev_p50": float(p[0]), "dev_p90": float(p[1]), "dev_p99": float(p[2]),
            "level_p5": float(lv[0]), "level_p50": float(lv[1]), "level_p95": float(lv[2])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", default=str(ROOT.parent / "shared" / "data" / "ltd"), help="folder of real frames")
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("-n", type=int, default=16, help="procedural background clips")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "water_texture.json"))
    args = ap.parse_args()
    cfg = load_config(args.config)
    w = cfg.warp

    def crop(frame: np.ndarray) -> np.ndarray:
        return water_warp_opencv(frame[None].astype(np.float32), w.polygon, w.height, w.width)[0]

    rows = {"real": {}, "procedural": {}}
    real = Path(args.real)
    if real.is_dir():
        for p in list_images(real):
            rows["real"][p.name] = texture_stats(crop(read_grey(p)))
    else:
        print(f"no real frames at {real}: procedural only")
    st = ThermalSynthDataset(cfg, split="test", num_samples=args.n)._worker()
    for i in range(min(args.n, len(st.source))):
        clip = st.source.clip(i, cfg.clip.n_frames)
        rows["procedural"][clip.clip_id] = texture_stats(crop(clip.frames[0]))
    print("source | crop | deviation from 7x7 median p50 / p90 / p99 | levels p5 / p50 / p95")
    for src, by in rows.items():
        for name, r in by.items():
            print(f"{src} | {name[:34]} | {r['dev_p50']:.1f} / {r['dev_p90']:.1f} / {r['dev_p99']:.1f} | "
                  f"{r['level_p5']:.0f} / {r['level_p50']:.0f} / {r['level_p95']:.0f}")
        if by:
            p90 = np.array([r["dev_p90"] for r in by.values()])
            print(f"{src}: p90 deviation over {len(by)} crops: median {np.median(p90):.1f}, "
                  f"range {p90.min():.1f}-{p90.max():.1f} levels")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"config": args.config, "rows": rows}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
