"""What ``dataset.min_visible_contrast`` redraws: fall clips whose person
stands out of the water by less than the threshold, beside falls it keeps and
a real LTD frame's water (README, "What a fall label means").

    python tools/preview_faint_falls.py --real ../shared/data/ltd --out docs/img/faint_falls.png

The clips are val-split falls of ``--config`` drawn with the rule off (the
same draws the label rule on would redraw or keep); each tile is the warped
crop (three frames side by side) captioned with the sample's
``visible_contrast`` and ``visible_px``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from preview_vs_real import _label, write_sheet

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.imagefiles import list_images, read_grey
from thermalsynth_torch.sample import render_sample
from thermalsynth_torch.warp import water_warp_opencv


def _strip(frames: np.ndarray, caption: str) -> np.ndarray:
    strip = np.hstack([np.pad(np.clip(f, 0, 255), ((0, 0), (0, 4)), constant_values=255) for f in frames])
    return _label(strip.astype(np.uint8), caption)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, required=True, help="folder of real LTD frames")
    ap.add_argument("--config", default="default")
    ap.add_argument("--overrides", nargs="*", default=["motion.after_entry_weight=1.0"],
                    help="what kind of falls to show (default: seconds after entry, where most faint falls are)")
    ap.add_argument("--per-row", type=int, default=3, help="falls per row (faint row, kept row)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    base = load_config(args.config)
    threshold = base.dataset.min_visible_contrast or 16.0
    cfg = load_config(args.config, ["motion.fall_ratio=1", "dataset.min_visible_contrast=0", *args.overrides])
    ds = ThermalSynthDataset(cfg, split="val", num_samples=400)
    st = ds._worker()
    faint, kept = [], []
    for i in range(400):
        seed = ds.sample_seed(i)
        clip, _, meta = render_sample(cfg, st, np.random.default_rng(seed), seed=i, split_id=seed[1])
        row = faint if meta.visible_contrast < threshold else kept
        if len(row) < args.per_row:
            row.append(_strip(clip * 255.0, f"{meta.visible_contrast:.0f} lv, {meta.visible_px} px"))
        if len(faint) >= args.per_row and len(kept) >= args.per_row:
            break
    real = read_grey(list_images(args.real)[0]).astype(np.float32)
    real_strip = _strip(water_warp_opencv(np.repeat(real[None], 3, 0), cfg.warp.polygon), "real water, still")
    blank = np.full_like(real_strip, 255)
    rows = [np.hstack([real_strip, *faint] + [blank] * (args.per_row - len(faint))),
            np.hstack([blank, *kept] + [blank] * (args.per_row - len(kept)))]
    sheet = np.vstack(rows)
    title = _label(np.full((18, sheet.shape[1]), 255, np.uint8),
                   f"top: falls under {threshold:.0f} levels (redrawn by dataset.min_visible_contrast); "
                   "bottom: falls it keeps")
    print(write_sheet(args.out, np.vstack([title, sheet])) + f": {len(faint)} faint, {len(kept)} kept")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
