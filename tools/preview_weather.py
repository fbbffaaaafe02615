"""A picture and numbers of thermalsynth_torch.weather (docs/img/weather.png, docs/weather.json).

    python tools/preview_weather.py --out docs/img/weather.png --json docs/weather.json

Rows: a procedural harbour clip of ``--config`` (its first frame), then each
real LTD frame of ``--real-dir`` (the frame repeated as a still clip). Columns:
as it is, through mist of 400 and 1,500 m visibility (LWIR ratio 0.65, the
gain restoring half the span), rain of 2 and 8 mm/h (1.25 levels per
sqrt(mm/h)), and the frame-to-frame difference of the 8 mm/h rain (128 + 8 x
levels, frames 0 and 1 at 25 FPS). Each tile is the warped 185x115 water
crop, 2x, beside the full frame. The JSON holds, per background and column:
the contrast of the water crop (standard deviation of its levels) in its
near, middle and far thirds of rows, and the mean absolute change between
the first two frames over the water pixels.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from thermalsynth_torch import load_config
from thermalsynth_torch.backgrounds import make_background_source
from thermalsynth_torch.imagefiles import read_grey
from thermalsynth_torch.scene import HarbourScene
from thermalsynth_torch.warp import water_homography, water_warp_opencv
from thermalsynth_torch.weather import WATER, WeatherParams, apply_weather, scene_distance_m

COLUMNS = (
    ("clear", WeatherParams()),
    ("mist 1500 m", WeatherParams(visibility_m=1500.0, lwir_ratio=0.65, restretch=0.5)),
    ("mist 400 m", WeatherParams(visibility_m=400.0, lwir_ratio=0.65, restretch=0.5)),
    ("rain 2 mm/h", WeatherParams(rain_mm_h=2.0, rain_levels=1.25, rain_seed=5)),
    ("rain 8 mm/h", WeatherParams(rain_mm_h=8.0, rain_levels=1.25, rain_seed=5)),
)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img
    cv2.rectangle(out, (0, out.shape[0] - 14), (out.shape[1], out.shape[0]), (0, 0, 0), -1)
    cv2.putText(out, text, (3, out.shape[0] - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def crop_stats(crops: np.ndarray, water: np.ndarray) -> dict[str, float]:
    """Contrast (std, levels) of the first crop's water pixels in its far, middle and near thirds of rows
    (row 0 is the far water) and the mean |frame 1 - frame 0| over them."""
    h = crops.shape[1]
    out = {}
    for name, (a, b) in (("far", (0, h // 3)), ("middle", (h // 3, 2 * h // 3)), ("near", (2 * h // 3, h))):
        m = water[a:b]
        out[f"std_{name}"] = float(crops[0, a:b][m].std()) if m.any() else float("nan")
    out["mean_abs_change"] = float(np.abs(crops[1] - crops[0])[water].mean()) if len(crops) > 1 else float("nan")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/quick.yaml")
    ap.add_argument("--real-dir", type=Path, default=Path("../shared/data/ltd"))
    ap.add_argument("--seed", type=int, default=3, help="the procedural clip drawn")
    ap.add_argument("--out", type=Path, default=Path("docs/img/weather.png"))
    ap.add_argument("--json", type=Path, default=Path("docs/weather.json"))
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    scene = HarbourScene.from_config(cfg)
    h, w = scene.frame_size
    geom = scene_distance_m(scene.camera, (h, w), scene.drop_m, scene.wall_batter_m, scene.occlusion_mask)
    hom = water_homography(cfg.warp.polygon, cfg.warp.height, cfg.warp.width)
    water = water_warp_opencv((geom.surface == WATER).astype(np.float32)[None], None, cfg.warp.height,
                              cfg.warp.width, homography=hom)[0] > 0.5
    bgs = [("procedural", make_background_source(cfg).clip(args.seed, 3).frames.astype(np.float32))]
    for f in sorted(args.real_dir.glob("*.jpg")) if args.real_dir.is_dir() else []:
        bgs.append((f.stem[:22], np.repeat(read_grey(f).astype(np.float32)[None], 3, axis=0)))
    stats: dict[str, dict] = {}
    rows = []
    for name, frames in bgs:
        tiles, stats[name] = [], {}
        for col, params in COLUMNS:
            out = apply_weather(frames, params, geom, cfg.background.frame_interval_s)
            crops = water_warp_opencv(np.ascontiguousarray(out, np.float32), None, cfg.warp.height, cfg.warp.width,
                                      homography=hom)
            stats[name][col] = crop_stats(crops, water)
            crop = cv2.resize(np.clip(crops[0], 0, 255).astype(np.uint8), None, fx=2, fy=2,
                              interpolation=cv2.INTER_NEAREST)
            crop = cv2.resize(crop, (int(round(crop.shape[1] * h / crop.shape[0])), h))
            tiles.append(_label(np.hstack([np.clip(out[0], 0, 255).astype(np.uint8), crop]), f"{name}: {col}"))
        last = apply_weather(frames, COLUMNS[-1][1], geom, cfg.background.frame_interval_s)
        diff = np.clip(128 + 8 * (last[1] - last[0] - (frames[1] - frames[0])), 0, 255).astype(np.uint8)
        tiles.append(_label(diff, "rain 8 mm/h: frame 1 - frame 0, 128 + 8x"))
        rows.append(np.hstack(tiles))
    sheet = np.vstack(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"columns": {c: p.as_dict() for c, p in COLUMNS}, "crop_stats": stats},
                                    indent=1) + "\n")
    for name, per in stats.items():
        print(name)
        for col, s in per.items():
            print(f"  {col:13s} " + "  ".join(f"{k} {v:6.2f}" for k, v in s.items()))
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]}) and {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
