"""Evaluate a fall detector on real footage and the synthetic test split.

    python evaluate.py --checkpoint runs/default/best.pt \
        --data /data/intentional_fall --data /data/dummy --synthetic-test 2000 --out eval_out

See thermalsynth_torch/evaluate.py (``python evaluate.py --help``) for the
formats, the threshold rules and the outputs.
"""
import sys

from thermalsynth_torch.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
