"""Train a fall detector on synthetic thermal clips streamed from ThermalSynthDataset.

    python train.py --config configs/paper_alexnet.yaml [section.key=value ...] [--resume runs/x/last.pt]
    torchrun --nproc_per_node N train.py --config ...      # DDP (nccl on GPU, gloo on CPU)

See thermalsynth_torch/trainer.py for the stream and resume, thermalsynth_torch/checkpoint.py for the
checkpoint format; ``python -m thermalsynth_torch.train`` is the same command.
"""
import os
import sys

# The dataset's workers render with pyrender; EGL must be chosen before anything imports it.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch.train import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
