"""Derive the default LTD water polygon from the real frames and camera facts.

Right side: the stone quay edge, fitted by least squares through the image
points of the two X = 0 ground correspondences of the LTD README, (100, 216)
and (68, 144), and the two points read off the frames by eye, (47, 82) and
(128, 288). Top: the row where the far-harbour band ends and the water
begins, taken per real frame as the largest step of the smoothed mean level
of the leftmost 40 columns between rows 80 and 130, and the latest such row
over the frames (so that no far-band pixel enters the water region). Bottom:
the last image row. Left: the image border.

Writes docs/img/water_polygon.png (the polygon over the four real frames and
the warped 185x115 crops) and prints the polygon for configs/default.yaml.

    python tools/derive_water_polygon.py [--ltd ../shared/data/ltd]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch.backgrounds.procedural import HarbourGeometry  # noqa: E402
from thermalsynth_torch.camera import LTD_GROUND_POINTS, LTD_IMAGE_POINTS  # noqa: E402

# The image points of the X = 0 (stone edge) ground correspondences, and the
# two edge points read off the frames by eye (the procedural quay edge).
EDGE_POINTS = np.array(
    [p for p, (x_m, _) in zip(LTD_IMAGE_POINTS, LTD_GROUND_POINTS, strict=True) if x_m == 0.0]
    + list(HarbourGeometry().quay_edge),
    dtype=np.float64,
)


def fit_edge(points: np.ndarray) -> tuple[float, float]:
    """x = a * y + b through the points (least squares in x, as the edge is steep)."""
    a, b = np.polyfit(points[:, 1], points[:, 0], 1)
    return float(a), float(b)


def water_top_row(frame: np.ndarray, y_range=(80, 130), cols=40) -> int:
    prof = frame[:, :cols].astype(np.float64).mean(axis=1)
    prof = np.convolve(prof, np.ones(3) / 3, mode="same")
    y0, y1 = y_range
    step = np.abs(np.diff(prof[y0:y1]))
    return int(y0 + np.argmax(step) + 1)


def derive(frames: list[np.ndarray]) -> dict:
    h, w = frames[0].shape
    a, b = fit_edge(EDGE_POINTS)
    resid = EDGE_POINTS[:, 0] - (a * EDGE_POINTS[:, 1] + b)
    tops = [water_top_row(f) for f in frames]
    top = max(tops)
    bottom = h - 1
    poly = [[0.0, float(top)], [round(a * top + b, 1), float(top)],
            [round(a * bottom + b, 1), float(bottom)], [0.0, float(bottom)]]
    return {"polygon": poly, "edge_line_x_of_y": [a, b], "edge_fit_residual_px": resid.round(2).tolist(),
            "water_top_rows_per_frame": tops}


def overlay(frames, names, poly, out: Path) -> None:
    from thermalsynth_torch.warp import water_warp_opencv  # local: warp imports torch

    tiles = []
    for f, n in zip(frames, names, strict=True):
        rgb = cv2.cvtColor(f, cv2.COLOR_GRAY2BGR)
        cv2.polylines(rgb, [np.round(np.array(poly) * 16).astype(np.int32)], True, (0, 255, 255), 1,
                      cv2.LINE_AA, shift=4)
        for p in EDGE_POINTS:
            cv2.circle(rgb, tuple(int(v) for v in p), 3, (0, 0, 255), 1)
        warped = water_warp_opencv(f[None], poly)[0].clip(0, 255).astype(np.uint8)
        warped = cv2.cvtColor(warped, cv2.COLOR_GRAY2BGR)
        pad = np.zeros((rgb.shape[0], warped.shape[1] + 8, 3), np.uint8)
        pad[: warped.shape[0], 8:] = warped
        tile = np.concatenate([rgb, pad], axis=1)
        cv2.putText(tile, n[:15], (4, 282), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    row1 = np.concatenate(tiles[:2], axis=1)
    row2 = np.concatenate(tiles[2:4], axis=1)
    cv2.imwrite(str(out), np.concatenate([row1, row2], axis=0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ltd", default=str(ROOT.parent / "shared" / "data" / "ltd"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "water_polygon.png"))
    args = ap.parse_args()
    paths = sorted(Path(args.ltd).glob("*.jpg"))
    if not paths:
        raise SystemExit(f"no LTD frames (*.jpg) in {args.ltd}")
    frames = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
    res = derive(frames)
    overlay(frames, [p.stem for p in paths], res["polygon"], Path(args.out))
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
