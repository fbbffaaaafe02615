"""Preview of the scene map (thermalsynth_torch.fall_map.scene_map): samples of the quick config,
each as its middle frame's water crop (grey) beside the same crop with the scene map's classes
outlined in colour.

Colours: fall red, person (not falling) yellow, gull cyan, floating green, boat blue, glint
magenta. The hard negatives' probabilities are raised (0.5 each) so that most samples show some.
Run: python tools/preview_scene_map.py [--out docs/img/scene_map.png] [-n 12]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import torch

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.fall_map import MAP_CLASSES

REPO = Path(__file__).resolve().parents[1]
COLOURS = {"fall": (0, 0, 255), "person": (0, 220, 255), "gull": (255, 255, 0), "floating": (0, 200, 0),
           "boat": (255, 80, 0), "glint": (255, 0, 255)}
"""BGR outline colour per class of :data:`MAP_CLASSES`."""


def overlay(crop: np.ndarray, sm: np.ndarray) -> np.ndarray:
    """The crop (H, W) in [0, 1] as BGR with each class's pixels outlined (one-pixel contours)."""
    img = cv2.cvtColor((np.clip(crop, 0, 1) * 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    for c, name in enumerate(MAP_CLASSES):
        m = sm[c].astype(np.uint8)
        if m.any():
            contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(img, contours, -1, COLOURS[name], 1)
    return img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "img" / "scene_map.png"))
    ap.add_argument("-n", type=int, default=12, help="samples")
    ap.add_argument("--scale", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config("quick", [f"distractors.{k}_probability=0.5" for k in ("gull", "floating", "boat", "glint")]
                      + ["people.bystander_ratio=0.5"])
    ds = ThermalSynthDataset(cfg, split="val", num_samples=args.n, return_fall_map=list(MAP_CLASSES),
                             return_meta=True)
    tiles = []
    for clip, label, sm, meta in (s for _, s in ds.generate(range(args.n))):
        grey = cv2.cvtColor((clip[1].numpy() * 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        pair = np.concatenate([grey, np.full((grey.shape[0], 4, 3), 255, np.uint8), overlay(clip[1].numpy(),
                                                                                             sm.numpy())], 1)
        pair = cv2.resize(pair, None, fx=args.scale, fy=args.scale, interpolation=cv2.INTER_NEAREST)
        title = np.full((18, pair.shape[1], 3), 255, np.uint8)
        cv2.putText(title, f"{meta['kind']} {'FALL' if int(label) else 'no fall'}", (4, 13),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(np.pad(np.concatenate([title, pair], 0), ((0, 6), (0, 6), (0, 0)), constant_values=255))
    cols = 6
    rows = [np.concatenate(tiles[i:i + cols] + [np.full_like(tiles[0], 255)] * (cols - len(tiles[i:i + cols])), 1)
            for i in range(0, len(tiles), cols)]
    sheet = np.concatenate(rows, 0)
    legend = np.full((22, sheet.shape[1], 3), 255, np.uint8)
    x = 6
    for name in MAP_CLASSES:
        cv2.rectangle(legend, (x, 6), (x + 12, 16), COLOURS[name], -1)
        cv2.putText(legend, name, (x + 16, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        x += 30 + 9 * len(name)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), np.concatenate([legend, sheet], 0))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
