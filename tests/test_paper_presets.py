"""The paper presets stream the same samples as before the real-footage stand-in
was added to configs/default.yaml (sensor model, calibrated gain, contrast
spread, 25 FPS water): all of it is off in the built-in defaults they take.

The per-sample hashes below were recorded by tools/sample_hashes.py at commit
249af8b (the restructured tree, before the stand-in), configs/paper_alexnet.yaml.
"""
import hashlib

import numpy as np
import pytest
import torch

from thermalsynth_torch import ThermalSynthDataset, load_config

RECORDED = {
    "train": ["ded3cc631cb5641b", "eb65ad5ef5214c0d", "7912e07d57d70679"],
    "val": ["da806b7071c47f72", "d13a9dec97d294a5", "33c059e769200118"],
    "test": ["453dfade0e736de0", "d6196e479cc4cb5f", "8a9c8dddfc6b6b3c"],
}


@pytest.mark.parametrize("name", ["paper_alexnet", "paper_resnet18"])
def test_paper_presets_unchanged(name: str) -> None:
    cfg = load_config(name)
    assert not cfg.sensor.enabled and cfg.shader.gain == 0.05 and cfg.shader.level == 20.0
    assert cfg.people.contrast_range == (1.0, 1.0) and cfg.background.frame_interval_s == 1.0
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for split, want in RECORDED.items():
            ds = ThermalSynthDataset(cfg, split=split, num_samples=len(want))
            got = []
            for i in range(len(want)):
                clip, label = ds.sample(i)
                h = hashlib.sha256(np.ascontiguousarray(clip.numpy(), dtype=np.float32).tobytes())
                h.update(np.int64(label).tobytes())
                got.append(h.hexdigest()[:16])
            assert got == want, split
    finally:
        torch.set_num_threads(threads)
