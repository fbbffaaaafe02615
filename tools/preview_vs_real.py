"""A picture of what a config streams beside a real LTD frame (README, docs).

    python tools/preview_vs_real.py --real ../shared/data/ltd --out docs/img/default_vs_paper.png

Top row: a real LTD frame, then the first frame of one fall clip of each
config (full 384x288 composite, the water polygon outlined); bottom row: the
three warped frames of the real frame's water (repeated) and of each clip.
The clips are the same split index for every config, so the motion and body
are the same where the configs draw them alike. A config may carry overrides
after a colon, comma-separated, e.g. ``default:people.mannequin_ratio=1.0``
(a mannequin fall) or ``default:motion.after_entry_weight=1.0`` (seconds after
entry); ``--titles`` names the columns.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.imagefiles import list_images, read_grey
from thermalsynth_torch.sample import render_sample
from thermalsynth_torch.warp import water_warp_opencv


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_GRAY2BGR)
    cv2.rectangle(out, (0, out.shape[0] - 16), (out.shape[1], out.shape[0]), (0, 0, 0), -1)
    cv2.putText(out, text, (4, out.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def write_sheet(path: Path, sheet: np.ndarray) -> str:
    """Write a contact sheet (8-bit, grey or BGR), making its folder; the line to print."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), sheet):
        raise OSError(f"could not write {path} (is the extension an image format OpenCV writes?)")
    return f"wrote {path} ({sheet.shape[1]}x{sheet.shape[0]})"


def _fall_clip(config: str, index: int, split: str = "val") -> tuple[np.ndarray, np.ndarray]:
    name, _, extra = config.partition(":")
    cfg = load_config(name, ["motion.fall_ratio=1", *[o for o in extra.split(",") if o]])
    ds = ThermalSynthDataset(cfg, split=split, num_samples=index + 1)
    st = ds._worker()
    clip, _, _, full = render_sample(cfg, st, np.random.default_rng(ds.sample_seed(index)), seed=index,
                                     keep_full=True, split_id=ds.sample_seed(index)[1])
    return full, clip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--real", type=Path, required=True, help="folder of real LTD frames")
    ap.add_argument("--frame", type=int, default=1, help="which real frame (natural order)")
    ap.add_argument("--configs", nargs="+", default=["default", "paper_alexnet"])
    ap.add_argument("--index", type=int, default=8, help="val-split index of the fall clip shown")
    ap.add_argument("--titles", nargs="+", help="column titles (default: the config specs)")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    titles = args.titles or list(args.configs)
    if len(titles) != len(args.configs):
        ap.error("--titles needs one title per config")
    real = read_grey(list_images(args.real)[args.frame]).astype(np.float32)
    cfg0 = load_config(args.configs[0].partition(":")[0])
    poly = np.array(cfg0.warp.polygon, np.float32)
    top = [_label(real, f"real {list_images(args.real)[args.frame].stem[:20]}")]
    crops = [water_warp_opencv(np.repeat(real[None], 3, 0), cfg0.warp.polygon)]
    for name, title in zip(args.configs, titles, strict=True):
        full, clip = _fall_clip(name, args.index)
        top.append(_label(np.clip(full[0], 0, 255), f"{title}: a fall, frame 0"))
        crops.append(np.clip(clip * 255.0, 0, 255))
    for img in top:
        cv2.polylines(img, [np.round(poly).astype(np.int32)], True, (0, 200, 255), 1)
    bottom = []
    for c, name in zip(crops, ["real water, still"] + titles, strict=True):
        strip = np.hstack([np.pad(f, ((0, 0), (0, 4)), constant_values=255) for f in c]).astype(np.uint8)
        strip = cv2.resize(strip, (384, int(round(strip.shape[0] * 384 / strip.shape[1]))))
        bottom.append(_label(strip, name))
    print(write_sheet(args.out, np.vstack([np.hstack(top), np.hstack(bottom)])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
