"""A picture of the splash and rings of thermalsynth_torch.ripples (docs/img/ripples.png).

    python tools/preview_ripples.py --out docs/img/ripples.png

Rows: a procedural harbour background, then a real LTD frame (grey). Columns:
the water at t = 0.1, 0.5, 1.5 and 3 s after a body entered it at
``--entry`` (world metres), full 384x288 frame (the water polygon outlined,
the disturbed box in red; top right: a 3x zoom of 80x24 pixels around the
entry point, below it the perturbation alone, 128 + 4 x levels) and the
warped 185x115 crop beside it. No person
is drawn: only the water's response (one RippleParams draw, ``--seed``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from thermalsynth_torch import load_config
from thermalsynth_torch.backgrounds.procedural import ProceduralHarbourSource
from thermalsynth_torch.imagefiles import read_grey
from thermalsynth_torch.ripples import RippleParams, add_ripples, ripple_box, ripple_patch
from thermalsynth_torch.scene import HarbourScene
from thermalsynth_torch.warp import water_homography, water_warp_opencv

TIMES_S = (0.1, 0.5, 1.5, 3.0)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img if img.ndim == 3 else cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_GRAY2BGR)
    cv2.rectangle(out, (0, out.shape[0] - 14), (out.shape[1], out.shape[0]), (0, 0, 0), -1)
    cv2.putText(out, text, (3, out.shape[0] - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, default=Path("../shared/data/ltd/20210210_clip_0_0000_img_5.jpg"))
    ap.add_argument("--entry", type=float, nargs=2, default=(-2.0, 24.0), help="entry point X Y, world metres")
    ap.add_argument("--seed", type=int, default=28, help="RippleParams draw (28: a large splash, 0.65 m rings)")
    ap.add_argument("--out", type=Path, default=Path("docs/img/ripples.png"))
    args = ap.parse_args(argv)
    cfg = load_config()
    scene = HarbourScene.from_config(cfg)
    h, w = scene.frame_size
    hom = water_homography(cfg.warp.polygon, cfg.warp.height, cfg.warp.width)
    p = RippleParams.sample(np.random.default_rng(args.seed))
    bgs = [("procedural", ProceduralHarbourSource(n_clips=1, frame_size=(h, w), seed=1).clip(0, 1).frames[0])]
    if args.real.is_file():
        bgs.append((args.real.stem[:22], read_grey(args.real)))
    poly = np.round(np.asarray(scene.water_polygon)).astype(np.int32)
    rows = []
    for name, bg in bgs:
        tiles = []
        for t in TIMES_S:
            frames = np.asarray(bg, np.float32)[None].copy()
            res = ripple_patch(scene, args.entry, [t], p)
            add_ripples(frames, res)
            full = cv2.cvtColor(np.clip(frames[0], 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
            cv2.polylines(full, [poly], True, (0, 200, 255), 1)
            b = ripple_box(scene, args.entry, [t], p)
            if b is not None:
                cv2.rectangle(full, (b.x0 - 1, b.y0 - 1), (b.x1, b.y1), (0, 0, 255), 1)
            crop = water_warp_opencv(frames, None, cfg.warp.height, cfg.warp.width, homography=hom)[0]
            crop = cv2.resize(np.clip(crop, 0, 255).astype(np.uint8), None, fx=2, fy=2,
                              interpolation=cv2.INTER_NEAREST)
            crop = cv2.resize(crop, (int(round(crop.shape[1] * h / crop.shape[0])), h))
            cx, cy = (int(v) for v in np.round(scene.camera.project(
                np.array([[args.entry[0], args.entry[1], -scene.drop_m]]))[0][0]))
            x0, y0 = int(np.clip(cx - 40, 0, w - 80)), int(np.clip(cy - 12, 0, h - 24))
            zoom = cv2.resize(np.clip(frames[0, y0:y0 + 24, x0:x0 + 80], 0, 255).astype(np.uint8), (240, 72),
                              interpolation=cv2.INTER_NEAREST)
            full[:72, w - 240:] = cv2.cvtColor(zoom, cv2.COLOR_GRAY2BGR)
            d = np.zeros((24, 80), np.float32)
            if res is not None:  # the perturbation alone, 4x levels around mid-grey
                pb = res[1]
                whole = np.zeros((h, w), np.float32)
                whole[pb.y0:pb.y1, pb.x0:pb.x1] = res[0][0]
                d = whole[y0:y0 + 24, x0:x0 + 80]
            dz = cv2.resize(np.clip(128.0 + 4.0 * d, 0, 255).astype(np.uint8), (240, 72),
                            interpolation=cv2.INTER_NEAREST)
            full[72:144, w - 240:] = cv2.cvtColor(dz, cv2.COLOR_GRAY2BGR)
            cv2.rectangle(full, (w - 241, 0), (w - 1, 144), (0, 200, 255), 1)
            peak = 0.0 if res is None else float(np.abs(res[0]).max())
            tiles.append(_label(full, f"{name}  t={t:g} s  max |d|={peak:.1f} lv"))
            tiles.append(_label(crop, "crop"))
            tiles.append(np.full((h, 4, 3), 255, np.uint8))
        rows.append(np.hstack(tiles[:-1]))
    sheet = np.vstack([np.pad(r, ((0, 4), (0, 0), (0, 0)), constant_values=255) for r in rows])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet)
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]}); wavelength {p.wavelength_m:.2f} m, ring "
          f"{p.ring_speed_m_s:.2f} m/s, splash {p.splash_diameter_m:.1f} m / {p.splash_duration_s:.2f} s, "
          f"bobbing {p.bob_period_s:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
