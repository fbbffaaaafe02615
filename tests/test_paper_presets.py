"""The paper presets stream the same samples as before the real-footage stand-in
was added to configs/default.yaml (sensor model, calibrated gain, contrast
spread, 25 FPS water): all of it is off in the built-in defaults they take.

tests/data/paper_alexnet.npz holds the first two samples of each split of
configs/paper_alexnet.yaml as recorded by tests/record_reference.py at
ed11230 (OpenCV 5.1), whose code gave the per-sample SHA-256 hashes recorded
at 249af8b (the restructured tree, before the stand-in) on the machine of
that time. Hashes hold on one CPU and library build only (this AMD AVX2
machine did not reproduce them with any OpenCV 4.x or 5.x; 4.14 against 5.1
moves the last bits too: conftest.REFERENCE_MEAN_LEVELS), so the samples are
compared within that tolerance; a changed draw is tens of levels.
"""
import numpy as np
import pytest

from thermalsynth_torch import load_config

from conftest import REPO, reference_mismatches, split_clips

REFERENCE = REPO / "tests" / "data" / "paper_alexnet.npz"
PER_SPLIT = 2


def _paper_clips(name: str) -> tuple[np.ndarray, np.ndarray]:
    return split_clips(load_config(name), ("train", "val", "test"), PER_SPLIT)


@pytest.mark.parametrize("name", ["paper_alexnet", "paper_resnet18"])
def test_paper_presets_unchanged(name: str) -> None:
    cfg = load_config(name)
    assert not cfg.sensor.enabled and cfg.shader.gain == 0.05 and cfg.shader.level == 20.0
    assert cfg.people.contrast_range == (1.0, 1.0) and cfg.background.frame_interval_s == 1.0
    clips, labels = _paper_clips(name)
    assert reference_mismatches(clips, labels, REFERENCE) == []


def test_reference_comparison_sees_another_draw() -> None:
    # The tolerance lets float noise through, not another sample: the same clips shifted by one index
    # (another background, person and noise) fail on every clip.
    clips, labels = _paper_clips("paper_alexnet")
    bad = reference_mismatches(np.roll(clips, 1, axis=0), labels, REFERENCE)
    assert sum("mean |difference|" in b for b in bad) == len(clips)
