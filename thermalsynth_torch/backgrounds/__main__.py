"""Command line for background extraction (paper, section 3.1).

    python -m thermalsynth_torch.backgrounds extract --root DIR --cache DIR [--mask FILE] [--fps 1.0] [--no-progress]
    python -m thermalsynth_torch.backgrounds info --cache DIR [--list]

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


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return {"extract": _cmd_extract, "info": _cmd_info}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
