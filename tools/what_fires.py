"""What makes the trained detector fire on real empty water (issue 13, item 3).

Every clip here is empty: the water crop of a real still (or of a procedural
frame) as three frames, the probe of ``benchmarks/motion_probe.py``. Shake is
a constant drift of ``a`` px per frame in direction ``phi`` (frames displaced
by ``-v, 0, +v``, border replicated; ``sensor.shaken_homographies``), the
model of the ``shaken`` condition of ``realeval`` (drift up to 0.5 px per
frame per axis).

* shake sweep: fall probability against ``a`` (0..1.5 px/frame), worst and
  mean over 8 directions, per real frame;
* occlusion: with the worst 0.5 px/frame shake of the frame that fires most,
  a 12x12 patch of the crop (all three frames) is replaced by its mean;
  ``dp`` is the change of the fall probability;
* swaps (full frame, before the warp, water = the generator's water pixels):
  real water into procedural frames and procedural water into real frames,
  real water blurred (texture removed), glints removed (clipped to the 15x15
  local median + 20 levels), wall strip from a procedural frame;
* sweeps with that shake: brightness offset, gamma, water texture contrast
  around the local mean, synthetic point glints added.

Usage::

    OMP_NUM_THREADS=1 python tools/what_fires.py [--checkpoint runs/quick/last.pt]

Writes ``docs/what_fires.json`` and ``docs/img/what_fires.png``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch.backgrounds.procedural import HarbourGeometry, ProceduralHarbourSource, ProceduralParams  # noqa: E402,I001
from thermalsynth_torch.backgrounds.procedural.geometry import layout  # noqa: E402
from thermalsynth_torch.checkpoint import load_detector  # noqa: E402
from thermalsynth_torch.sensor import shaken_homographies  # noqa: E402
from thermalsynth_torch.warp import water_homography, water_warp_opencv  # noqa: E402

STILLS = ROOT.parent / "shared" / "data" / "ltd"
OUT_JSON = ROOT / "docs" / "what_fires.json"
OUT_PNG = ROOT / "docs" / "img" / "what_fires.png"
AMPS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5)  # px per frame
DIRS = np.deg2rad(np.arange(0, 360, 45))
PATCH = 12


class Probe:
    """The detector and the water warp of a checkpoint; ``p(frames, shake)`` -> fall probabilities."""

    def __init__(self, checkpoint: Path) -> None:
        self.ck = load_detector(checkpoint, device="cpu")
        wc = self.ck.config.warp
        self.size = (wc.height, wc.width)
        self.hom = water_homography(wc.polygon, *self.size)
        self.n_forward = 0

    def crops(self, frame: np.ndarray, v: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """(3, h, w) float32 levels: ``frame`` moved by -v, 0, +v px."""
        shift = np.array([[-v[0], -v[1]], [0.0, 0.0], [v[0], v[1]]])
        c = water_warp_opencv(np.repeat(frame[None].astype(np.float32), 3, 0), None, *self.size,
                              homography=shaken_homographies(self.hom, shift), border="replicate")
        return np.clip(np.rint(c), 0.0, 255.0)

    @torch.inference_mode()
    def score(self, clips: list[np.ndarray]) -> np.ndarray:
        x = torch.from_numpy(np.stack(clips).astype(np.float32) / 255.0)
        self.n_forward += len(clips)
        return torch.softmax(self.ck.model(x).float(), 1)[:, 1].double().numpy()


def shake_v(a: float, phi: float) -> tuple[float, float]:
    return (a * float(np.cos(phi)), a * float(np.sin(phi)))


def tone(frame: np.ndarray, offset: float = 0.0, gamma: float = 1.0) -> np.ndarray:
    f = 255.0 * (frame.astype(np.float32) / 255.0) ** gamma + offset
    return np.clip(f, 0, 255).astype(np.uint8)


def deglint(frame: np.ndarray, water: np.ndarray, k: float = 20.0) -> np.ndarray:
    med = cv2.medianBlur(frame, 15).astype(np.float32)
    f = frame.astype(np.float32)
    out = np.where(water & (f > med + k), med + k, f)
    return out.astype(np.uint8)


def texture_gain(frame: np.ndarray, water: np.ndarray, g: float) -> np.ndarray:
    f = frame.astype(np.float32)
    mean = cv2.GaussianBlur(f, (0, 0), 4.0)
    out = np.where(water, mean + g * (f - mean), f)
    return np.clip(out, 0, 255).astype(np.uint8)


def add_glints(frame: np.ndarray, water: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` point glints (1..3 px blobs, +40..+100 levels) at random water pixels."""
    rng = np.random.default_rng(seed)
    f = frame.astype(np.float32)
    ys, xs = np.nonzero(water)
    pick = rng.choice(len(ys), n, replace=False) if n else []
    for i in pick:
        r = int(rng.integers(0, 2))
        f[ys[i] - r : ys[i] + r + 1, xs[i] : xs[i] + 1 + int(rng.integers(0, 3))] += rng.uniform(40.0, 100.0)
    return np.clip(f, 0, 255).astype(np.uint8)


def run(checkpoint: Path, stills: Path, n_proc: int = 8) -> dict:
    probe = Probe(checkpoint)
    paths = sorted(stills.glob("*.jpg"))
    names = [p.stem for p in paths]
    real = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
    lay = layout(HarbourGeometry())
    water = lay.regions == 1
    wall = lay.regions == 2
    src = ProceduralHarbourSource(n_clips=n_proc, seed=123, params=ProceduralParams(dt_s=0.04))
    proc = [src.clip(i, 1).frames[0] for i in range(n_proc)]
    res: dict = {"checkpoint": str(checkpoint), "frames": names}

    # 1. shake sweep: every frame x amplitude x direction
    clips = [probe.crops(f, shake_v(a, d)) for f in real for a in AMPS for d in DIRS]
    p = probe.score(clips).reshape(len(real), len(AMPS), len(DIRS))
    res["shake_sweep"] = {"amps_px_per_frame": AMPS,
                          "max_over_dirs": {n: p[i].max(1).tolist() for i, n in enumerate(names)},
                          "mean_over_dirs": {n: p[i].mean(1).tolist() for i, n in enumerate(names)}}
    a_ref = AMPS.index(0.5)
    worst = int(np.argmax(p[:, a_ref].max(1)))
    phi = float(DIRS[int(np.argmax(p[worst, a_ref]))])
    v_ref = shake_v(0.5, phi)
    res["reference"] = {"frame": names[worst], "shake_px_per_frame": v_ref,
                        "p": float(p[worst, a_ref].max())}
    # worst direction per frame at 0.5 px, used by the sweeps
    v_of = [shake_v(0.5, float(DIRS[int(np.argmax(p[i, a_ref]))])) for i in range(len(real))]

    # 2. occlusion of the worst frame
    base = probe.crops(real[worst], v_ref)
    h, w = probe.size
    occl, boxes = [], []
    for y in range(0, h - PATCH + 1, PATCH):
        for x in range(0, w - PATCH + 1, PATCH):
            c = base.copy()
            c[:, y : y + PATCH, x : x + PATCH] = c[:, y : y + PATCH, x : x + PATCH].mean()
            occl.append(c)
            boxes.append((y, x))
    p0 = float(probe.score([base])[0])
    dp = probe.score(occl) - p0
    dmap = np.zeros((h // PATCH, w // PATCH))
    for (y, x), d in zip(boxes, dp, strict=True):
        dmap[y // PATCH, x // PATCH] = d
    res["occlusion"] = {"frame": names[worst], "p_unoccluded": p0, "patch_px": PATCH, "dp_map": dmap.tolist(),
                        "most_negative": sorted(((float(d), int(y), int(x)) for (y, x), d in
                                                 zip(boxes, dp, strict=True)))[:5]}

    # 3. swaps and edits (each with its frame's worst 0.5 px shake, and still)
    def both(frames_v: list[tuple[np.ndarray, tuple[float, float]]]) -> tuple[list[float], list[float]]:
        sh = probe.score([probe.crops(f, v) for f, v in frames_v])
        st = probe.score([probe.crops(f) for f, _ in frames_v])
        return sh.tolist(), st.tolist()

    def paste(dst: np.ndarray, srcf: np.ndarray, m: np.ndarray) -> np.ndarray:
        out = dst.copy()
        out[m] = srcf[m]
        return out

    swaps: dict[str, dict] = {}
    swaps["real"] = dict(zip(("shaken", "still"), both(list(zip(real, v_of, strict=True))), strict=True))
    rows = [(paste(r, q, water), v) for r, v in zip(real, v_of, strict=True) for q in proc]
    sh, st = both(rows)
    swaps["real_with_procedural_water"] = {"shaken": np.reshape(sh, (len(real), -1)).mean(1).tolist(),
                                           "still": np.reshape(st, (len(real), -1)).mean(1).tolist()}
    rows = [(paste(q, r, water), v) for r, v in zip(real, v_of, strict=True) for q in proc]
    sh, st = both(rows)
    swaps["procedural_with_real_water"] = {"shaken": np.reshape(sh, (len(real), -1)).mean(1).tolist(),
                                           "still": np.reshape(st, (len(real), -1)).mean(1).tolist()}
    rows = [(paste(r, q, wall), v) for r, v in zip(real, v_of, strict=True) for q in proc[:4]]
    sh, st = both(rows)
    swaps["real_with_procedural_wall"] = {"shaken": np.reshape(sh, (len(real), -1)).mean(1).tolist(),
                                          "still": np.reshape(st, (len(real), -1)).mean(1).tolist()}
    blur = [paste(r, cv2.GaussianBlur(r, (0, 0), 3.0), water) for r in real]
    swaps["real_water_blurred"] = dict(zip(("shaken", "still"), both(list(zip(blur, v_of, strict=True))),
                                           strict=True))
    dg = [deglint(r, water) for r in real]
    swaps["real_glints_removed"] = dict(zip(("shaken", "still"), both(list(zip(dg, v_of, strict=True))),
                                            strict=True))
    swaps["procedural_alone"] = {"shaken": [float(np.mean(probe.score([probe.crops(q, v) for q in proc])))
                                            for v in v_of]}
    src_m = ProceduralHarbourSource(n_clips=n_proc, seed=123, params=ProceduralParams(dt_s=0.04, look="measured"))
    proc_m = [src_m.clip(i, 1).frames[0] for i in range(n_proc)]
    swaps["procedural_measured_alone"] = {"shaken": [float(np.mean(probe.score([probe.crops(q, v) for q in proc_m])))
                                                     for v in v_of]}
    res["swaps"] = swaps

    # 4. sweeps with each frame's worst 0.5 px shake
    sweeps = {"brightness": ((-40, -20, 0, 20, 40), lambda f, x: tone(f, offset=x)),
              "gamma": ((0.6, 0.8, 1.0, 1.25, 1.6), lambda f, x: tone(f, gamma=x)),
              "water_texture_gain": ((0.0, 0.5, 1.0, 1.5, 2.0), lambda f, x: texture_gain(f, water, x)),
              "added_point_glints": ((0, 50, 150, 400), lambda f, x: add_glints(f, water, int(x)))}
    res["sweeps"] = {}
    for key, (vals, fn) in sweeps.items():
        q = probe.score([probe.crops(fn(f, x), v) for f, v in zip(real, v_of, strict=True) for x in vals])
        res["sweeps"][key] = {"values": list(vals),
                              "p": {n: q.reshape(len(real), len(vals))[i].tolist() for i, n in enumerate(names)}}
    res["n_forward"] = probe.n_forward
    res["_viz"] = (base, dmap, real[worst])
    return res


def picture(res: dict, path: Path) -> None:
    """Crop (frame 0) of the frame that fires, the occlusion map over it, and
    the shake sweep (probability against px/frame, one line per frame)."""
    base, dmap, _ = res["_viz"]
    h, w = base.shape[1:]
    s = 3
    crop = cv2.resize(base[0].astype(np.uint8), (w * s, h * s), interpolation=cv2.INTER_NEAREST)
    diff = cv2.resize(np.abs(base[2] - base[0]).clip(0, 255).astype(np.uint8) * 3, (w * s, h * s),
                      interpolation=cv2.INTER_NEAREST)
    heat = np.clip(-dmap / max(1e-6, -dmap.min()), 0, 1)
    heat = cv2.resize((heat * 255).astype(np.uint8), (w // PATCH * PATCH * s, h // PATCH * PATCH * s),
                      interpolation=cv2.INTER_NEAREST)
    heat_full = np.zeros((h * s, w * s), np.uint8)
    heat_full[: heat.shape[0], : heat.shape[1]] = heat
    col = cv2.applyColorMap(heat_full, cv2.COLORMAP_JET)
    over = cv2.addWeighted(cv2.cvtColor(crop, cv2.COLOR_GRAY2BGR), 0.55, col, 0.45, 0)
    # plot
    ph, pw = h * s, 420
    plot = np.full((ph, pw, 3), 255, np.uint8)
    x0, y0, x1, y1 = 50, 30, pw - 20, ph - 50
    cv2.rectangle(plot, (x0, y0), (x1, y1), (0, 0, 0), 1)
    amps = res["shake_sweep"]["amps_px_per_frame"]
    colors = [(200, 0, 0), (0, 150, 0), (0, 0, 220), (150, 0, 150)]
    for i, (n, ys) in enumerate(res["shake_sweep"]["max_over_dirs"].items()):
        pts = [(int(x0 + (x1 - x0) * a / amps[-1]), int(y1 - (y1 - y0) * p)) for a, p in zip(amps, ys, strict=True)]
        cv2.polylines(plot, [np.array(pts, np.int32)], False, colors[i % 4], 2)
        cv2.putText(plot, n[:8] + n[-11:-6], (x0 + 8, y0 + 18 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    colors[i % 4], 1)
    yt = int(y1 - (y1 - y0) * 0.5)
    cv2.line(plot, (x0, yt), (x1, yt), (160, 160, 160), 1)
    for a in amps:
        cv2.putText(plot, f"{a:g}", (int(x0 + (x1 - x0) * a / amps[-1]) - 6, y1 + 16), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, (0, 0, 0), 1)
    cv2.putText(plot, "shake px/frame (worst of 8 dirs)", (x0, y1 + 36), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    cv2.putText(plot, "P(fall)", (4, y0 - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    cv2.putText(plot, "1", (x0 - 14, y0 + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    cv2.putText(plot, "0", (x0 - 14, y1 + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    panels = [cv2.cvtColor(crop, cv2.COLOR_GRAY2BGR), cv2.cvtColor(diff, cv2.COLOR_GRAY2BGR), over, plot]
    titles = ["crop, frame 0", "|frame2-frame1| x3", "occlusion: P drop", ""]
    for im, t in zip(panels, titles, strict=True):
        cv2.putText(im, t, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1)
    gap = np.full((ph, 6, 3), 255, np.uint8)
    out = np.concatenate([x for pnl in panels for x in (pnl, gap)][:-1], 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=ROOT / "runs" / "quick" / "last.pt")
    ap.add_argument("--stills", type=Path, default=STILLS)
    ap.add_argument("--out", type=Path, default=OUT_JSON)
    ap.add_argument("--png", type=Path, default=OUT_PNG)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    res = run(args.checkpoint, args.stills)
    picture(res, args.png)
    res.pop("_viz")
    res["seconds"] = time.perf_counter() - t0
    print(json.dumps({k: res[k] for k in ("reference", "shake_sweep", "swaps")}, indent=1))
    for k, v in res["sweeps"].items():
        print(k, v["values"], {n[:17]: [round(x, 3) for x in ps] for n, ps in v["p"].items()})
    occ = res["occlusion"]
    print("occlusion most negative (dp, y, x):", occ["most_negative"], "p0", occ["p_unoccluded"])
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {args.out}, {args.png}; {res['n_forward']} forward passes in {res['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
