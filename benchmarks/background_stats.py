"""Region statistics of the real LTD frames against procedural clips (issue 13, item 3).

Measured the same way on the real stills of ``../shared/data/ltd`` and on
procedural clips drawn with the default config's settings (``background.*``
of ``configs/default.yaml``: 25 FPS water, ``frame_interval_s = 0.04``), for
each procedural ``look`` given with ``--looks``. All levels are 8-bit.

Per frame:

* ``*_mean``: mean level of the regions ``water_near`` (open water, rows >= 200
  of 288), ``water_far`` (open water, rows < 160), ``quay`` and ``far`` (the
  band above the water: buildings and sky), from
  :func:`~thermalsynth_torch.backgrounds.procedural.harbour_masks`;
* ``crop_band_*``: power per radial frequency band of the water crop the
  detector sees (the 185x115 warp of ``warp.polygon``, mean removed,
  Hann-windowed FFT), as ``10 log10`` of the mean |F|^2 per band, dB
  (levels^2 per bin); bands in cycles/px of the crop;
* ``water_lc_med`` / ``water_lc_p90``: local contrast, the std in
  non-overlapping 8x8 windows lying wholly in the water, median and 90th
  percentile, levels;
* ``glint_density`` (components per 1000 water px) and ``glint_size``
  (mean component area, px): connected components (8-connected) of water
  pixels brighter than their 15x15 local median by more than ``GLINT_K``
  levels;
* ``glint_frac``: fraction of water pixels in such components;
* ``far_bands``: the horizontal bands of the far water (what a mirrored
  scene adds): in the crop's first ``FAR_CROP_ROWS`` rows (columns left of
  the quay wall), the std of the row means about their own 12-row Gaussian
  smooth, levels.

A look ``L+mirror`` is look ``L`` with ``scene_reflection`` of
``configs/default.yaml`` (the far scene mirrored on the water).

Per procedural clip (the real data are stills): ``dt_mad`` the mean absolute
difference between consecutive frames over the water, levels, and ``dt_corr``
their correlation over the water (detrended by the 15x15 local median).

Usage::

    python benchmarks/background_stats.py [--clips 200] [--looks v1,measured,measured+mirror]

Prints a table and writes ``docs/background_stats.json`` and
``docs/img/background_looks.png`` (real frames top row; procedural clips
0..3 of each look below, same seeds, not hand-picked; right half of each
tile: the 185x115 water crop of the frame).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch.backgrounds.procedural import (  # noqa: E402
    ProceduralHarbourSource,
    ProceduralParams,
    harbour_masks,
)
from thermalsynth_torch.warp import water_homography, water_warp_opencv  # noqa: E402

DEFAULT_LTD = ROOT.parent / "shared" / "data" / "ltd"
OUT = ROOT / "docs" / "background_stats.json"
POLYGON = [[0.0, 106.0], [55.2, 106.0], [127.5, 287.0], [0.0, 287.0]]  # warp.polygon of configs/default.yaml
CROP_HW = (185, 115)
BANDS = ((0.01, 0.03), (0.03, 0.06), (0.06, 0.12), (0.12, 0.25), (0.25, 0.5))  # cycles/px of the crop
NEAR_Y, FAR_Y = 200, 160  # rows of the 288-row frame splitting near and far water
GLINT_K = 20.0  # levels above the local median
MEDIAN_K = 15  # px, local median window
KEYS = ("water_near_mean", "water_far_mean", "quay_mean", "far_mean",
        *(f"crop_band_{lo:g}_{hi:g}" for lo, hi in BANDS),
        "water_lc_med", "water_lc_p90", "glint_density", "glint_size", "glint_frac", "far_bands")
TEMPORAL_KEYS = ("dt_mad", "dt_corr")
FAR_CROP_ROWS, FAR_CROP_COLS = 45, 90  # far water of the crop, left of the quay wall
MIRROR = (0.25, 1.5)  # background.scene_reflection of configs/default.yaml


def look_params(spec: str) -> ProceduralParams:
    """``"measured"`` -> that look; ``"measured+mirror"`` -> with the default config's scene reflection."""
    look, _, extra = spec.partition("+")
    if extra not in ("", "mirror"):
        raise ValueError(f"--looks: unknown suffix {extra!r} in {spec!r} (expected LOOK or LOOK+mirror)")
    return ProceduralParams(dt_s=0.04, look=look, scene_reflection=MIRROR if extra else (0.0, 0.0))


def far_bands(crop: np.ndarray) -> float:
    """Std of the far crop's row means about their 12-row Gaussian smooth, levels."""
    m = crop[:FAR_CROP_ROWS, :FAR_CROP_COLS].astype(np.float64).mean(1)
    smooth = cv2.GaussianBlur(m[:, None], (1, 0), sigmaX=0.1, sigmaY=12.0, borderType=cv2.BORDER_REFLECT)[:, 0]
    return float((m - smooth).std())


def load_real(folder: Path) -> tuple[list[str], np.ndarray]:
    """The real LTD frames of ``folder`` as uint8 ``(N, 288, 384)``."""
    paths = sorted(folder.glob("*.jpg"))
    if not paths:
        raise FileNotFoundError(f"no LTD frames (*.jpg) in {folder}")
    return [p.stem for p in paths], np.stack([cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths])


def band_powers(img: np.ndarray) -> dict[str, float]:
    """10 log10 of the mean |FFT|^2 (Hann window, mean removed) per radial band, dB."""
    h, w = img.shape
    p = img.astype(np.float64) - img.mean()
    win = np.outer(np.hanning(h), np.hanning(w))
    power = np.abs(np.fft.fft2(p * win)) ** 2 / (win**2).sum()
    fy, fx = np.meshgrid(np.fft.fftfreq(h), np.fft.fftfreq(w), indexing="ij")
    r = np.hypot(fy, fx)
    return {f"crop_band_{lo:g}_{hi:g}": float(10.0 * np.log10(power[(r >= lo) & (r < hi)].mean() + 1e-9))
            for lo, hi in BANDS}


def local_contrast(f: np.ndarray, mask: np.ndarray, n: int = 8) -> np.ndarray:
    """Std of every non-overlapping ``n x n`` window wholly inside ``mask``, levels."""
    h, w = f.shape
    hh, ww = h // n * n, w // n * n
    blocks = f[:hh, :ww].reshape(hh // n, n, ww // n, n).swapaxes(1, 2)
    inside = mask[:hh, :ww].reshape(hh // n, n, ww // n, n).swapaxes(1, 2).all((2, 3))
    return blocks[inside].reshape(-1, n * n).std(1)


def glints(frame: np.ndarray, mask: np.ndarray) -> tuple[float, float, float]:
    """(components per 1000 water px, mean component area px, fraction of water px) of
    pixels brighter than the local median by more than :data:`GLINT_K`."""
    med = cv2.medianBlur(frame, MEDIAN_K).astype(np.float32)
    hot = ((frame.astype(np.float32) - med > GLINT_K) & mask).astype(np.uint8)
    n, _, st, _ = cv2.connectedComponentsWithStats(hot, connectivity=8)
    areas = st[1:, cv2.CC_STAT_AREA]
    npx = int(mask.sum())
    return 1000.0 * (n - 1) / npx, float(areas.mean()) if len(areas) else 0.0, float(hot.sum() / npx)


def frame_stats(frame: np.ndarray, masks: dict[str, np.ndarray], hom: np.ndarray) -> dict[str, float]:
    """Every per-frame statistic (module docstring)."""
    f = frame.astype(np.float64)
    water = masks["water"]
    rows = np.arange(f.shape[0])[:, None]
    near, far = water & (rows >= NEAR_Y), water & (rows < FAR_Y)
    crop = water_warp_opencv(frame[None].astype(np.float32), None, *CROP_HW, homography=hom)[0]
    lc = local_contrast(f, water)
    gd, gs, gf = glints(frame, water)
    return {"water_near_mean": float(f[near].mean()), "water_far_mean": float(f[far].mean()),
            "quay_mean": float(f[masks["quay"]].mean()), "far_mean": float(f[masks["far"]].mean()),
            **band_powers(crop), "water_lc_med": float(np.median(lc)), "water_lc_p90": float(np.percentile(lc, 90)),
            "glint_density": gd, "glint_size": gs, "glint_frac": gf, "far_bands": far_bands(crop)}


def temporal_stats(frames: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """Consecutive-frame differences over the water, averaged over the pairs of a clip."""
    mads, cors = [], []
    for a, b in zip(frames[:-1], frames[1:], strict=True):
        da = (a.astype(np.float32) - cv2.medianBlur(a, MEDIAN_K))[mask]
        db = (b.astype(np.float32) - cv2.medianBlur(b, MEDIAN_K))[mask]
        mads.append(float(np.abs(a[mask].astype(np.float32) - b[mask]).mean()))
        cors.append(float(np.corrcoef(da, db)[0, 1]) if da.std() > 0 and db.std() > 0 else 1.0)
    return {"dt_mad": float(np.mean(mads)), "dt_corr": float(np.mean(cors))}


def summarise(v: list[float]) -> dict[str, float]:
    a = np.asarray(v, np.float64)
    return {"mean": float(a.mean()), "min": float(a.min()), "p10": float(np.percentile(a, 10)),
            "median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "max": float(a.max())}


def procedural_stats(look: str, n_clips: int, seed: int, masks: dict, hom: np.ndarray) -> dict:
    """Per-frame and per-clip statistics of ``n_clips`` procedural clips of ``look``."""
    src = ProceduralHarbourSource(n_clips=n_clips, seed=seed, n_frames=3,
                                  params=look_params(look))
    per_frame: dict[str, list[float]] = {k: [] for k in KEYS}
    per_clip: dict[str, list[float]] = {k: [] for k in TEMPORAL_KEYS}
    for i in range(n_clips):
        frames = src.clip(i).frames
        for k, v in frame_stats(frames[0], masks, hom).items():
            per_frame[k].append(v)
        for k, v in temporal_stats(frames, masks["water"]).items():
            per_clip[k].append(v)
    return {"per_frame": per_frame, "per_clip": per_clip}


def coverage(real: list[float], proc: list[float]) -> dict[str, float]:
    """Where the real values lie in the procedural distribution: the procedural
    percentile of each real value and the share of procedural frames inside [real min, real max]."""
    p = np.asarray(proc)
    return {"real_percentiles": [float((p < r).mean() * 100.0) for r in real],
            "share_inside_real_range": float(((p >= min(real)) & (p <= max(real))).mean())}


def table(res: dict) -> str:
    looks = list(res["procedural"])
    head = "| statistic | real (4 frames) | " + " | ".join(f"{lk} p10 / median / p90" for lk in looks) + " |"
    out = [head, "| --- | --- |" + " --- |" * len(looks)]
    for k in KEYS:
        real = ", ".join(f"{v:.1f}" if abs(v) >= 1 else f"{v:.3f}" for v in res["real"]["per_frame"][k])
        cells = []
        for lk in looks:
            s = res["procedural"][lk]["summary"][k]
            fmt = ".1f" if abs(s["median"]) >= 1 else ".3f"
            cells.append(f"{s['p10']:{fmt}} / {s['median']:{fmt}} / {s['p90']:{fmt}}")
        out.append(f"| {k} | {real} | " + " | ".join(cells) + " |")
    for k in TEMPORAL_KEYS:
        cells = [f"{s['p10']:.2f} / {s['median']:.2f} / {s['p90']:.2f}"
                 for s in (res["procedural"][lk]["summary"][k] for lk in looks)]
        out.append(f"| {k} (per clip) | n/a (stills) | " + " | ".join(cells) + " |")
    return "\n".join(out)


def preview(real: np.ndarray, looks: list[str], seed: int, hom: np.ndarray, path: Path) -> None:
    """Real frames (top row) and procedural clips 0..3 of each look, each tile
    the full frame beside its water crop, labelled."""
    def tile(f: np.ndarray, label: str) -> np.ndarray:
        crop = water_warp_opencv(f[None].astype(np.float32), None, *CROP_HW, homography=hom)[0]
        crop = cv2.resize(np.clip(crop, 0, 255).astype(np.uint8), (CROP_HW[1] * 288 // CROP_HW[0], 288))
        t = np.concatenate([f, np.full((288, 4), 255, np.uint8), crop], 1)
        cv2.putText(t, label, (4, 284), cv2.FONT_HERSHEY_SIMPLEX, 0.45, 255, 1)
        return np.pad(t, 3, constant_values=255)
    rows = [np.concatenate([tile(f, f"real {i}") for i, f in enumerate(real)], 1)]
    for look in looks:
        src = ProceduralHarbourSource(n_clips=4, seed=seed, params=look_params(look))
        rows.append(np.concatenate([tile(src.clip(i, 1).frames[0], f"{look} {i}") for i in range(len(real))], 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate(rows, 0))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clips", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--looks", default="v1,measured,measured+mirror",
                    help="comma-separated ProceduralParams.look values, each optionally +mirror")
    ap.add_argument("--ltd", type=Path, default=DEFAULT_LTD)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    names, real = load_real(args.ltd)
    masks = harbour_masks(frame_size=real.shape[1:])
    hom = water_homography(POLYGON, *CROP_HW)
    t0 = time.perf_counter()
    rs = [frame_stats(f, masks, hom) for f in real]
    res: dict = {"real": {"names": names, "per_frame": {k: [s[k] for s in rs] for k in KEYS}},
                 "settings": {"clips": args.clips, "seed": args.seed, "dt_s": 0.04, "bands_cycles_per_px": BANDS,
                              "glint_k_levels": GLINT_K, "median_px": MEDIAN_K, "near_row": NEAR_Y,
                              "far_row": FAR_Y, "polygon": POLYGON},
                 "procedural": {}}
    for look in args.looks.split(","):
        ps = procedural_stats(look, args.clips, args.seed, masks, hom)
        vals = {**ps["per_frame"], **ps["per_clip"]}
        res["procedural"][look] = {
            "summary": {k: summarise(v) for k, v in vals.items()},
            "coverage": {k: coverage(res["real"]["per_frame"][k], ps["per_frame"][k]) for k in KEYS},
        }
    res["seconds"] = time.perf_counter() - t0
    print(table(res))
    for look, r in res["procedural"].items():
        print(f"{look}: share of procedural frames inside the real [min, max]: "
              + ", ".join(f"{k} {c['share_inside_real_range']:.2f}" for k, c in r["coverage"].items()))
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    preview(real[:4], args.looks.split(","), args.seed, hom, ROOT / "docs" / "img" / "background_looks.png")
    print(f"wrote {args.out} in {res['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
