"""Preview what the Dataset streams: a contact sheet and a GIF per clip.

    thermalsynth-preview --config default --out DIR -n 32 [--split train] [section.key=value ...]
    python -m thermalsynth_torch.preview ...    (the same)

``--config`` takes the name of a shipped config (``default``, ``quick``,
``paper_alexnet``, ...) or a YAML file.

Per sample the contact sheet shows the first full frame with the water
polygon and the person's box drawn, the warped frames, and the warped clip as
an RGB image of three frames, with the label and motion kind printed. Each
clip also gets ``DIR/clip_XXXX.gif`` (the full frames, cropped around the
water region, then the warped frames).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .config import ConfigError, load_config
from .demo import pad_tile
from .distributed import program_name

if TYPE_CHECKING:  # the sample pipeline loads the renderer: imported when rendering, not for --help
    from .sample import SampleMeta


def _full_frames(ds, index: int):
    """Re-render sample ``index`` keeping the full composite frames (for display)."""
    from .sample import render_sample

    st = ds._worker()
    rng = np.random.default_rng(ds.sample_seed(index))
    return render_sample(ds.config, st, rng, seed=index, keep_full=True, split_id=ds.sample_seed(index)[1])


def _label_text(meta: SampleMeta) -> str:
    return f"{'FALL' if meta.label == 1 else 'no fall'} {meta.kind}"


def _tile(full: np.ndarray, warped: np.ndarray, meta: SampleMeta, polygon) -> np.ndarray:
    f0 = cv2.cvtColor(np.clip(full[0], 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    cv2.polylines(f0, [np.round(np.asarray(polygon) * 16).astype(np.int32)], True, (0, 220, 255), 1,
                  cv2.LINE_AA, shift=4)
    if meta.box is not None:
        y0, y1, x0, x1 = meta.box
        cv2.rectangle(f0, (x0, y0), (x1 - 1, y1 - 1), (0, 255, 0) if meta.label else (255, 160, 0), 1)
    colour = (0, 0, 255) if meta.label == 1 else (255, 255, 255)
    cv2.putText(f0, _label_text(meta), (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
    h = f0.shape[0]
    w8 = (np.clip(warped, 0, 1) * 255).astype(np.uint8)
    tiles = [f0]
    for f in w8:
        tiles.append(pad_tile(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR), h, gap=4))
    if len(w8) >= 3:
        tiles.append(pad_tile(np.ascontiguousarray(w8[:3][::-1].transpose(1, 2, 0)), h, gap=4))
    return np.concatenate(tiles, axis=1)


def _gif(path: Path, full: np.ndarray, warped: np.ndarray, polygon, duration_ms: int) -> None:
    from PIL import Image

    p = np.asarray(polygon)
    x1 = int(min(full.shape[2], np.ceil(p[:, 0].max()) + 40))
    frames = []
    for f, wf in zip(full, warped, strict=True):
        crop = np.clip(f[:, :x1], 0, 255).astype(np.uint8)
        wv = (np.clip(wf, 0, 1) * 255).astype(np.uint8)
        canvas = np.zeros((crop.shape[0], crop.shape[1] + wv.shape[1] + 4), np.uint8)
        canvas[:, : crop.shape[1]] = crop
        canvas[: wv.shape[0], crop.shape[1] + 4:] = wv
        frames.append(Image.fromarray(canvas))
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=duration_ms, loop=0)


def main(argv: list[str] | None = None) -> int:
    prog = program_name("python -m thermalsynth_torch.preview", "thermalsynth-preview")
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="shipped config name (quick, paper_alexnet, ...) or YAML file "
                                     "(default: the built-in defaults)")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("-n", type=int, default=32, help="number of clips")
    ap.add_argument("--split", default="train", choices=("train", "val", "test"))
    ap.add_argument("--start", type=int, default=0, help="first sample index")
    ap.add_argument("overrides", nargs="*", help="section.key=value")
    args = ap.parse_args(argv)
    try:
        from .dataset import ThermalSynthDataset

        cfg = load_config(args.config, args.overrides)
        if args.n < 1:
            raise ConfigError(f"-n: expected a positive number of clips, got {args.n}")
        ds = ThermalSynthDataset(cfg, split=args.split, return_meta=True)
    except ConfigError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)  # argparse's own errors start so too
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, summary = [], []
    t0 = time.perf_counter()
    for k in range(args.n):
        i = args.start + k
        warped, label, meta, full = _full_frames(ds, i)
        rows.append(_tile(full, warped, meta, cfg.warp.polygon))
        _gif(out / f"clip_{i:04d}.gif", full, warped, cfg.warp.polygon, int(cfg.motion.frame_interval_s * 1000))
        summary.append({"index": i, "label": label, "kind": meta.kind, "background": meta.background_id,
                        "box": meta.box, "lod": meta.lod})
    dt = time.perf_counter() - t0
    cols = 2
    w = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 4), (0, w - r.shape[1] + 4), (0, 0))) for r in rows]
    while len(rows) % cols:
        rows.append(np.zeros_like(rows[0]))
    grid = np.concatenate([np.concatenate(rows[i:i + cols], axis=1) for i in range(0, len(rows), cols)], axis=0)
    cv2.imwrite(str(out / "contact_sheet.png"), grid)
    (out / "preview.json").write_text(json.dumps(summary, indent=1))
    n_fall = sum(s["label"] for s in summary)
    print(f"wrote {out / 'contact_sheet.png'} and {args.n} GIFs: {n_fall} fall, {args.n - n_fall} no fall "
          f"({dt / args.n * 1e3:.0f} ms per clip including drawing)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
