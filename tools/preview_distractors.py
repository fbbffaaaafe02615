"""Preview of the hard-negative distractors (thermalsynth_torch.distractors): each kind drawn over
procedural and real LTD backgrounds, warped to the water crop, side by side.

Rows: backgrounds (procedural clips, then the real frames of ../shared/data/ltd/*.jpg, each repeated
as a 3-frame clip); columns: none, gull, floating, boat, glint, all four; each cell shows the three
frames of the clip's crop, 185 x 115 each. Run: python tools/preview_distractors.py [--out PATH]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from thermalsynth_torch.backgrounds.procedural import ProceduralHarbourSource
from thermalsynth_torch.config import load_config
from thermalsynth_torch.distractors import KINDS, DistractorParams, draw_distractors
from thermalsynth_torch.scene import HarbourScene
from thermalsynth_torch.warp import water_homography, water_warp_opencv

REPO = Path(__file__).resolve().parents[1]
LTD = REPO.parent / "shared" / "data" / "ltd"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "img" / "distractors.png"))
    ap.add_argument("--procedural", type=int, default=2, help="procedural backgrounds (rows)")
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()

    base = load_config()
    scene = HarbourScene.from_config(base)
    wc = base.warp
    hom = water_homography(wc.polygon, wc.height, wc.width)
    dt, n = base.motion.frame_interval_s, base.clip.n_frames
    src = ProceduralHarbourSource(n_clips=64, seed=0, n_frames=n, frame_size=scene.frame_size)
    picks = (5, 17, 30, 44)[: args.procedural]
    backgrounds = [(f"procedural {i}", src.clip(i).frames.astype(np.float32)) for i in picks]
    for p in sorted(LTD.glob("*.jpg")):
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).astype(np.float32)
        backgrounds.append((p.stem[:8], np.repeat(img[None], n, axis=0)))
    columns = ("none", *KINDS, "all")
    cells = []
    for r, (_, frames) in enumerate(backgrounds):
        row = []
        for c, col in enumerate(columns):
            kinds = () if col == "none" else KINDS if col == "all" else (col,)
            cfg = load_config(None, [f"distractors.{k}_probability=1" for k in kinds])
            rng = np.random.default_rng([args.seed, r, c])
            params = DistractorParams.sample(rng, cfg.distractors, scene, n, dt)
            crops = water_warp_opencv(draw_distractors(frames, params, scene), None, wc.height, wc.width,
                                      homography=hom)
            cell = np.concatenate([np.clip(f, 0, 255) for f in crops], axis=1)
            row.append(np.pad(cell, ((0, 4), (0, 8)), constant_values=255))
        cells.append(np.concatenate(row, axis=1))
    sheet = np.concatenate(cells, axis=0).astype(np.uint8)
    head = np.full((22, sheet.shape[1]), 255, np.uint8)
    cw = 3 * wc.width + 8
    for c, col in enumerate(columns):
        cv2.putText(head, f"{col} (3 frames)", (c * cw + 4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, 0, 1, cv2.LINE_AA)
    left = np.full((sheet.shape[0] + 22, 96), 255, np.uint8)
    for r, (name, _) in enumerate(backgrounds):
        cv2.putText(left, name, (2, 22 + r * (wc.height + 4) + 90), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 0, 1,
                    cv2.LINE_AA)
    out = np.concatenate([left, np.concatenate([head, sheet], axis=0)], axis=1)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(args.out, out)
    print(f"wrote {args.out} ({out.shape[1]} x {out.shape[0]})")


if __name__ == "__main__":
    main()
