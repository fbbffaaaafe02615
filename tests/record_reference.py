"""Record the reference clips a sample-stability test compares with
(conftest.reference_mismatches): the first ``-n`` samples of each ``--split``
of a config, as 8-bit levels (rounded) with their labels.

    python tests/record_reference.py --config paper_alexnet --split train val test -n 2 \
        --out tests/data/paper_alexnet.npz

Run it at the revision whose samples the test is to hold (a git worktree of
it on PYTHONPATH); the reference then says "the same samples as that
revision", within the tolerance of float differences between machines.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from thermalsynth_torch import load_config  # noqa: E402

from conftest import split_clips  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--config-name", help="how the file names the config (default: --config as given)")
    ap.add_argument("--split", nargs="+", default=["test"])
    ap.add_argument("-n", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    cfg = load_config(args.config, args.overrides)
    clips, labels = split_clips(cfg, args.split, args.n)
    levels = np.round(np.clip(clips, 0.0, 1.0) * 255.0).astype(np.uint8)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, clips=levels, labels=labels, splits=np.repeat(args.split, args.n),
                        config=args.config_name or args.config, overrides=np.array(args.overrides, dtype=str))
    print(f"{args.out}: {len(levels)} clips, labels {labels.tolist()}, "
          f"{args.out.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
