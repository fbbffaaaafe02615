"""Train a fall detector on streamed synthetic clips.

Training arrives with a later issue (the Dataset and the trainer); for now this
entry point only says so.
"""
import sys

if __name__ == "__main__":
    print("train.py: training arrives with a later issue (ThermalSynthDataset and the trainer). "
          "For now run the image-pipeline demo: python -m thermalsynth_torch.demo", file=sys.stderr)
    raise SystemExit(0)
