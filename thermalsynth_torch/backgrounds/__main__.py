"""Command line for background extraction (paper, section 3.1).

    python -m thermalsynth_torch.backgrounds extract --root DIR --cache DIR [--mask FILE] [--fps 1.0] [--no-progress]
    python -m thermalsynth_torch.backgrounds info --cache DIR [--list]
    python -m thermalsynth_torch.backgrounds measure-motion --root DIR [--max-clips N] [--frames-per-clip K]
        [--out report.json] [--mask FILE] [--folder-fps 25]

Exit codes: 0 success, 2 bad input (missing folder, bad mask, malformed
metadata.csv, empty cache ...), with a one-line message on stderr.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from .ltd import extract_backgrounds, load_index

PROG = "python -m thermalsynth_torch.backgrounds"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Extract and inspect LTD median backgrounds.")
    sub = p.add_subparsers(dest="command", required=True)

    ex = sub.add_parser("extract", help="sample LTD clips at 1 FPS, median the harbour area, cache as .npz")
    ex.add_argument("--root", required=True, type=Path, help="LTD folder (day folders YYYYMMDD, or 'Video Clips/')")
    ex.add_argument("--cache", required=True, type=Path, help="output cache folder (created; resumable)")
    ex.add_argument("--mask", type=Path, default=None,
                    help="harbour mask image, white = apply the median (default: whole frame)")
    ex.add_argument("--fps", type=float, default=1.0, help="sampling rate of videos in frames per second (default 1)")
    ex.add_argument("--no-progress", action="store_true", help="no progress bar")

    info = sub.add_parser("info", help="summarise a background cache")
    info.add_argument("--cache", required=True, type=Path, help="cache folder written by 'extract'")
    info.add_argument("--list", action="store_true", help="also list every clip")

    mm = sub.add_parser("measure-motion",
                        help="measure camera shake, gain breathing and noise on consecutive frames (full rate)")
    mm.add_argument("--root", required=True, type=Path,
                    help="LTD folder (day folders), a folder of videos / frame folders, a frame folder or a video")
    mm.add_argument("--max-clips", type=int, default=None, help="measure at most this many clips (default all)")
    mm.add_argument("--frames-per-clip", type=int, default=50,
                    help="consecutive frames read from the start of each clip (default 50, 2 s at 25 FPS)")
    mm.add_argument("--out", type=Path, default=None, help="write the per-pair report as JSON here")
    mm.add_argument("--mask", type=Path, default=None,
                    help="static-scene mask image, white = measured (default: quay and far band, no water)")
    mm.add_argument("--folder-fps", type=float, default=25.0,
                    help="frame rate of frame folders (default 25; the LTD 1 FPS release is not consecutive)")
    return p


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def _cmd_extract(args: argparse.Namespace) -> int:
    if not args.root.is_dir():
        return _fail(f"--root {args.root} is not an existing folder")
    if args.mask is not None and not args.mask.is_file():
        return _fail(f"--mask {args.mask} is not an existing file")
    if not args.fps > 0:
        return _fail(f"--fps must be > 0, got {args.fps}")
    if args.cache.exists() and not args.cache.is_dir():
        return _fail(f"--cache {args.cache} exists and is not a folder")
    try:
        summary = extract_backgrounds(args.root, args.cache, mask=args.mask, fps=args.fps,
                                      progress=not args.no_progress)
    except (FileNotFoundError, ValueError) as e:
        return _fail(str(e))
    print(summary)
    return 0


def _fmt_range(values: list[float], unit: str) -> str:
    return f"{min(values):.1f} .. {max(values):.1f} {unit}" if values else "unknown"


def _cmd_info(args: argparse.Namespace) -> int:
    try:
        index = load_index(args.cache)
    except (FileNotFoundError, ValueError) as e:
        return _fail(str(e))
    clips = index["clips"]
    starts = sorted(c["start"] for c in clips if c.get("start"))
    temps = [c["air_temperature_c"] for c in clips if c.get("air_temperature_c") is not None]
    size = index.get("frame_size")
    print(f"cache: {args.cache}")
    print(f"clips: {len(clips)}, frames: {index['total_frames']}")
    print(f"frame size (H, W): {tuple(size) if size else 'differs between clips'}")
    print(f"recorded: {starts[0] + ' .. ' + starts[-1] if starts else 'unknown'}")
    print(f"air temperature: {_fmt_range(temps, 'deg C')} ({len(temps)} of {len(clips)} clips known)")
    if args.list:
        for c in clips:
            t = c.get("air_temperature_c")
            print(f"  {c['clip_id']}  {c['n_frames']} frames  {c.get('start') or '-'}  "
                  f"{'-' if t is None else f'{t:.1f} deg C'}")
    return 0


def _fmt_pair(v: list[float] | None) -> str:
    return "-" if v is None else f"{v[0]:+.3f},{v[1]:+.3f}"


def _cmd_measure_motion(args: argparse.Namespace) -> int:
    import json
    import warnings

    import numpy as np

    from . import camera_motion as cm
    from .median import UnreadableClipError, load_harbour_mask, warn_unreadable

    if args.max_clips is not None and args.max_clips < 1:
        return _fail(f"--max-clips must be >= 1, got {args.max_clips}")
    if args.frames_per_clip < 2:
        return _fail(f"--frames-per-clip must be >= 2, got {args.frames_per_clip}")
    if not args.folder_fps > 0:
        return _fail(f"--folder-fps must be > 0, got {args.folder_fps}")
    if args.mask is not None and not args.mask.is_file():
        return _fail(f"--mask {args.mask} is not an existing file")
    if args.out is not None and args.out.is_dir():
        return _fail(f"--out {args.out} is a folder, expected a .json file name")
    try:
        clips = cm.discover_motion_clips(args.root)
    except (FileNotFoundError, ValueError) as e:
        return _fail(f"--root {e}")
    clips = clips[: args.max_clips]
    user_mask = None
    if args.mask is not None:
        try:
            user_mask = load_harbour_mask(args.mask, None)
        except (FileNotFoundError, ValueError) as e:
            return _fail(str(e))
    results = []
    print(f"{'clip':<32} {'fps':>5} {'pairs':>5} {'still':>6} {'drift px/f':>14} {'jitter px':>14} "
          f"{'gain_j':>7} {'off_j':>6} {'noise':>6}")
    for clip in clips:
        try:
            frames, fps = cm.read_consecutive_frames(clip, args.frames_per_clip, args.folder_fps)
        except UnreadableClipError as e:
            warn_unreadable(e)
            continue
        if user_mask is not None and user_mask.shape != frames.shape[1:]:
            return _fail(f"--mask {args.mask} is {user_mask.shape[::-1]} (W, H) but {clip.path} has frames "
                         f"{frames.shape[:0:-1]}")
        mask = user_mask if user_mask is not None else cm.static_mask(frames.shape[1:])
        try:
            pairs = cm.measure_frames(frames, mask)
        except ValueError as e:
            warn_unreadable(UnreadableClipError(clip.path, str(e)))
            continue
        summ = cm.summarize_clip(pairs)
        results.append({"clip_id": clip.clip_id, "path": str(clip.path), "fps": fps, "n_frames": len(frames),
                        "summary": summ, "pairs": [p.as_dict() for p in pairs]})
        if summ["n_valid"]:
            print(f"{clip.clip_id:<32} {fps:5.1f} {summ['n_valid']:>5} {summ['still_share']:6.0%} "
                  f"{_fmt_pair(summ['drift_px']):>14} {_fmt_pair(summ['jitter_px']):>14} "
                  f"{summ['gain_jitter']:7.4f} {summ['offset_jitter']:6.2f} {summ['noise_sigma']:6.2f}")
        else:
            print(f"{clip.clip_id:<32} {fps:5.1f} {0:>5}  no pair converged")
    if not results:
        return _fail(f"--root {args.root}: no clip could be measured (see the warnings above)")
    off_rate = [r["clip_id"] for r in results if abs(r["fps"] - 25.0) > 1.0]
    if off_rate:
        warnings.warn(f"{len(off_rate)} clip(s) are not 25 FPS (e.g. {off_rate[0]}); the sensor model is for "
                      "25 FPS frames, their shifts are per their own frame interval", stacklevel=1)
    suggestion = cm.suggest_sensor([r["summary"] for r in results])
    print()
    print("pointing offset between clips: not measurable from consecutive frames (not measured)")
    print(cm.sensor_yaml(suggestion), end="")
    if args.out is not None:
        report = {"root": str(args.root), "frames_per_clip": args.frames_per_clip,
                  "mask": str(args.mask) if args.mask else "default: quay and far band (harbour_masks)",
                  "still_px": cm.STILL_PX, "clips": results, "suggested_sensor": suggestion,
                  "over_clips": {k: {f"p{q}": float(np.percentile(v, q)) for q in (5, 50, 95)}
                                 for k in ("gain_jitter", "offset_jitter", "noise_sigma", "still_share")
                                 for v in [[r["summary"][k] for r in results if r["summary"]["n_valid"]]] if v}}
        try:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(report, indent=1))
        except OSError as e:
            return _fail(f"--out {args.out}: {e.strerror or e}")
        print(f"report: {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return {"extract": _cmd_extract, "info": _cmd_info,
            "measure-motion": _cmd_measure_motion}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
