"""Does the detector fire on camera motion alone? (issue 13's probe)

For every real still of a folder, the water crop (``warp.water_warp_opencv``
with the checkpoint config's polygon) is fed to the detector as a clip, with
no person in it, in these conditions (8-bit levels; the camera's output is
rounded to integers in [0, 255] as ``sensor.apply_sensor`` does):

* ``still``: the crop three times;
* ``shift_x_0_0.5_1``: the frame shifted by 0, 0.5 and 1.0 px in x across the
  three frames (``sensor.shaken_homographies``, border replicated), a camera
  on a pole in the wind;
* ``noise_2``, ``noise_6``: the still with independent Gaussian sensor noise
  of std 2 and 6 levels in every frame (``sensor.add_noise``);
* ``gain_0.97_1_1.03``: frames times 0.97, 1.0 and 1.03 (``sensor.breathe``),
  automatic gain breathing;
* ``darker_20``, ``brighter_20``: every frame 20 levels down or up (``sensor.tone``).

Every clip here is empty water: any fall probability above the threshold is a
false alarm, and one that the shift raises while noise and gain do not says
that the detector learnt "an edge that moves is a fall".

Usage::

    python benchmarks/motion_probe.py [--checkpoint runs/quick/last.pt] [--stills DIR]

Without ``--checkpoint`` it takes the newest ``runs/*/best.pt``. Prints a
table of fall probabilities (frame x condition) and writes
``benchmarks/results/motion_probe.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thermalsynth_torch.backgrounds import make_background_source  # noqa: E402
from thermalsynth_torch.checkpoint import load_detector  # noqa: E402
from thermalsynth_torch.realeval import condition_config  # noqa: E402
from thermalsynth_torch.sensor import add_noise, breathe, shaken_homographies, tone  # noqa: E402
from thermalsynth_torch.warp import water_homography, water_warp_opencv  # noqa: E402

DEFAULT_STILLS = ROOT.parent / "shared" / "data" / "ltd"
OUT = ROOT / "benchmarks" / "results" / "motion_probe.json"
NOISE_SEED = 0


def _shifted(dx: tuple[float, ...]) -> Callable:
    def make(frame: np.ndarray, hom: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        shift = np.array([[d, 0.0] for d in dx])
        return water_warp_opencv(np.repeat(frame[None], len(dx), 0), None, *size,
                                 homography=shaken_homographies(hom, shift), border="replicate")
    return make


def _on_still(fn: Callable[[np.ndarray], np.ndarray]) -> Callable:
    def make(frame: np.ndarray, hom: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        return fn(water_warp_opencv(np.repeat(frame[None], 3, 0), None, *size, homography=hom))
    return make


CONDITIONS: dict[str, tuple[str, Callable]] = {
    "still": ("the crop three times", _on_still(lambda x: x)),
    "shift_x_0_0.5_1": ("shifted 0, 0.5, 1.0 px in x (border replicated)", _shifted((0.0, 0.5, 1.0))),
    "noise_2": ("independent Gaussian noise, std 2 levels, per frame",
                _on_still(lambda x: add_noise(x, np.random.default_rng(NOISE_SEED), 2.0, 0.0))),
    "noise_6": ("independent Gaussian noise, std 6 levels, per frame",
                _on_still(lambda x: add_noise(x, np.random.default_rng(NOISE_SEED), 6.0, 0.0))),
    "gain_0.97_1_1.03": ("frames times 0.97, 1.0, 1.03",
                         _on_still(lambda x: breathe(x, np.array([0.97, 1.0, 1.03]), np.zeros(3)))),
    "darker_20": ("every frame -20 levels", _on_still(lambda x: tone(x, -20.0, 1.0, 1.0))),
    "brighter_20": ("every frame +20 levels", _on_still(lambda x: tone(x, 20.0, 1.0, 1.0))),
}
"""name -> (description, (frame uint8 (H, W), homography, (height, width)) -> crops (3, height, width) levels)."""


def newest_checkpoint() -> Path | None:
    found = sorted(ROOT.glob("runs/*/best.pt"), key=lambda p: p.stat().st_mtime)
    return found[-1] if found else None


@torch.inference_mode()
def probe(checkpoint: Path, stills: Path) -> dict:
    ck = load_detector(checkpoint, device="cpu")
    cfg = ck.config
    if cfg.clip.n_frames != 3:
        raise SystemExit(f"{checkpoint}: the probe's conditions are three-frame clips; the model takes "
                         f"{cfg.clip.n_frames}")
    source = make_background_source(condition_config(cfg, stills, "still"))
    wc = cfg.warp
    hom = water_homography(wc.polygon, wc.height, wc.width)
    names, clips = [], []
    for i in range(len(source)):
        bg = source.clip(i, 1)
        names.append(bg.clip_id)
        for _, make in CONDITIONS.values():
            crops = np.clip(np.rint(make(bg.frames[0], hom, (wc.height, wc.width))), 0.0, 255.0)
            clips.append(crops.astype(np.float32) / 255.0)
    x = torch.from_numpy(np.stack(clips))
    p = torch.softmax(ck.model(x).float(), dim=1)[:, 1].double().numpy().reshape(len(names), len(CONDITIONS))
    return {"checkpoint": str(checkpoint), "model_name": ck.model_name, "stills": str(stills),
            "threshold": cfg.eval.threshold,
            "conditions": {k: d for k, (d, _) in CONDITIONS.items()},
            "fall_probability": {n: dict(zip(CONDITIONS, map(float, row), strict=True))
                                 for n, row in zip(names, p, strict=True)},
            "mean_fall_probability": dict(zip(CONDITIONS, map(float, p.mean(0)), strict=True)),
            "false_alarms": dict(zip(CONDITIONS, map(int, (p >= cfg.eval.threshold).sum(0)), strict=True))}


def table(res: dict) -> str:
    conds = list(res["conditions"])
    out = ["| frame | " + " | ".join(conds) + " |", "| --- |" + " ---: |" * len(conds)]
    for name, row in res["fall_probability"].items():
        out.append(f"| {name} | " + " | ".join(f"{row[c]:.3f}" for c in conds) + " |")
    out.append("| mean | " + " | ".join(f"{res['mean_fall_probability'][c]:.3f}" for c in conds) + " |")
    out.append(f"| >= {res['threshold']} | " + " | ".join(f"{res['false_alarms'][c]}/{len(res['fall_probability'])}"
                                                        for c in conds) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: the newest runs/*/best.pt")
    ap.add_argument("--stills", type=Path, default=DEFAULT_STILLS, help="folder of real stills")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    ckpt = args.checkpoint or newest_checkpoint()
    if ckpt is None:
        ap.error("no runs/*/best.pt: train one (python train.py --config quick) or pass --checkpoint")
    t0 = time.perf_counter()
    res = probe(ckpt, args.stills)
    res["seconds"] = time.perf_counter() - t0
    print(f"fall probability of empty real water, {ckpt} on {args.stills}:")
    print(table(res))
    for k, d in res["conditions"].items():
        print(f"  {k}: {d}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
