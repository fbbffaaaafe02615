"""Picture of falls as a watch sees them (docs/img/fall_alarms.png): 6-s footage over a real LTD still,
eight of its warped frames, and under them the detector's fall probability stack by stack with the annotated
fall interval and the alarms of the 1-of-1 and 3-of-5 rules (benchmarks/fall_alarms.py, the same footage).

    python tools/preview_fall_alarm.py --checkpoint runs/quick/last.pt [--real-backgrounds ../shared/data/ltd]

Rows: the first fall of a person and of a mannequin in the test split's footage, and the first no-fall
sequence (searched over the first --search ones) in which a hard negative raises a false alarm.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from fall_alarms import STACK, _Footage, _stack_scores, fall_interval, footage_overrides  # noqa: E402

from thermalsynth_torch.alarms import alarming_stacks  # noqa: E402
from thermalsynth_torch.checkpoint import config_with_overrides, load_detector  # noqa: E402
from thermalsynth_torch.realeval import condition_config  # noqa: E402

THUMBS = 8
PLOT_H = 150
LABEL_H = 22
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _row(clip: np.ndarray, scores: np.ndarray, interval: tuple[int, int] | None, title: str) -> np.ndarray:
    """One row: a title, THUMBS warped frames (8-bit grey), the score plot under them."""
    t, h, w = clip.shape
    width = THUMBS * w
    ks = np.linspace(0, t - 1, THUMBS).round().astype(int)
    strip = np.concatenate([np.clip(clip[k] * 255.0, 0, 255).astype(np.uint8) for k in ks], axis=1)
    strip = cv2.cvtColor(strip, cv2.COLOR_GRAY2BGR)
    plot = np.full((PLOT_H, width, 3), 255, np.uint8)

    def x_of(frame: float) -> int:
        return int(round(frame / (t - 1) * (width - 1)))

    def y_of(p: float) -> int:
        return int(round((1.0 - p) * (PLOT_H - 31))) + 5

    if interval is not None:
        cv2.rectangle(plot, (x_of(interval[0]), 0), (x_of(interval[1]), PLOT_H - 1), (215, 215, 255), -1)
    cv2.line(plot, (0, y_of(0.5)), (width - 1, y_of(0.5)), (160, 160, 160), 1)
    last = np.arange(len(scores)) + STACK - 1
    pts = np.stack([[x_of(f) for f in last], [y_of(p) for p in scores]], axis=1).astype(np.int32)
    cv2.polylines(plot, [pts], False, (0, 0, 0), 1, cv2.LINE_AA)
    for row, (k, n, colour) in enumerate(((1, 1, (0, 0, 200)), (3, 5, (200, 0, 0)))):
        y = PLOT_H - 20 + 9 * row
        for i in np.flatnonzero(alarming_stacks(scores >= 0.5, k, n)):
            cv2.line(plot, (x_of(last[i]), y), (x_of(last[i]), y + 6), colour, 1)
        cv2.putText(plot, f"{k}/{n}", (2, y + 6), FONT, 0.3, colour, 1, cv2.LINE_AA)
    for k in ks:  # where each thumbnail sits on the time axis
        cv2.line(plot, (x_of(k), 0), (x_of(k), 3), (0, 0, 0), 1)
    label = np.full((LABEL_H, width, 3), 255, np.uint8)
    cv2.putText(label, title, (4, 15), FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([label, strip, plot], axis=0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--real-backgrounds", default=str(ROOT.parent / "shared" / "data" / "ltd"))
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--search", type=int, default=40, help="sequences searched for each row (default 40)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "fall_alarms.png"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    ck = load_detector(args.checkpoint, device="cpu")
    fps = 1.0 / ck.config.motion.frame_interval_s
    base = condition_config(ck.config, args.real_backgrounds, "still").to_dict()
    long = footage_overrides(args.frames)
    rows = []
    wanted = (("person", "1.0", lambda lab, mq, sc: lab == 1 and not mq),
              ("mannequin", "1.0", lambda lab, mq, sc: lab == 1 and mq),
              ("no fall, a false alarm", "0.0", lambda lab, mq, sc: lab == 0 and bool((sc >= 0.5).any())))
    for name, ratio, ok in wanted:
        ds = _Footage(config_with_overrides(base, [*long, f"motion.fall_ratio={ratio}"]), args.search)
        for i in range(args.search):
            clip, label, t_leave, _t_entry, mannequin, what = ds[i]
            with torch.inference_mode():
                scores = _stack_scores(ck.model, clip)
            if not ok(int(label), mannequin, scores):
                continue
            interval = fall_interval(t_leave, fps, args.frames) if int(label) else None
            title = (f"{name}: test footage {i} ({what}), {args.frames / fps:.0f} s over real stills; "
                     "red band: the annotated fall; line: fall probability per stack (grey: 0.5); ticks: alarms")
            rows.append(_row(clip.numpy(), scores, interval, title))
            print(f"{name}: sequence {i} ({what}), max probability {scores.max():.2f}")
            break
        else:
            print(f"{name}: none in the first {args.search} sequences")
    if not rows:
        return 1
    sheet = np.concatenate([np.pad(r, ((0, 6), (0, 0), (0, 0)), constant_values=255) for r in rows], axis=0)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(args.out, sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
