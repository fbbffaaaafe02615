"""background.source: mixed — several sources with weights."""
from __future__ import annotations

import collections

import cv2
import numpy as np
import pytest
from torch.utils.data import DataLoader

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.backgrounds import make_background_source
from thermalsynth_torch.backgrounds.mixed import N_SLOTS, MixedSource
from thermalsynth_torch.config import ConfigError


@pytest.fixture(scope="module")
def stills(tmp_path_factory):
    d = tmp_path_factory.mktemp("stills")
    for i, level in enumerate((40, 200)):
        cv2.imwrite(str(d / f"still_{i}.png"), np.full((288, 384), level, np.uint8))
    return d


def _mixed(stills, w_proc: float, w_still: float, extra=()):
    return load_config("default", ["background.source=mixed", "background.n_clips=3",
                                   f"background.mix=[[procedural, {w_proc}], [stills, {w_still}, {stills}]]",
                                   *extra])


def test_slots_honour_the_weights(stills) -> None:
    src = make_background_source(_mixed(stills, 0.7, 0.3))
    assert isinstance(src, MixedSource) and len(src) == N_SLOTS
    owners = collections.Counter(src.locate(i)[0] for i in range(N_SLOTS))
    assert owners[0] == round(0.7 * N_SLOTS) and owners[1] == N_SLOTS - owners[0]
    # each source's clips are used evenly within its run
    per_clip = collections.Counter(src.locate(i) for i in range(N_SLOTS) if src.locate(i)[0] == 1)
    assert set(per_clip) == {(1, 0), (1, 1)} and abs(per_clip[(1, 0)] - per_clip[(1, 1)]) <= 1
    still = src.clip(N_SLOTS - 1, 3)
    assert still.clip_id.startswith("1.stills:") and np.unique(still.frames).size == 1


def test_samples_follow_the_weights(stills) -> None:
    cfg = _mixed(stills, 0.25, 0.75, ["motion.fall_ratio=0", "motion.empty_ratio=1"])
    ds = ThermalSynthDataset(cfg, split="train", num_samples=200, return_meta=True)
    ids = [ds.sample(i)[2]["background_id"] for i in range(200)]
    share = np.mean([b.startswith("1.stills") for b in ids])
    assert 0.65 < share < 0.85  # 0.75 +- 2.4 sigma of 200 draws


def test_same_samples_for_any_worker_count(stills) -> None:
    cfg = _mixed(stills, 0.5, 0.5, ["motion.fall_ratio=0", "motion.empty_ratio=0.5", "sensor.enabled=true"])
    ds = ThermalSynthDataset(cfg, split="val", num_samples=12, block=4)
    one = [b for b, _ in DataLoader(ds, batch_size=4, num_workers=0)]
    two = [b for b, _ in DataLoader(ds, batch_size=4, num_workers=2)]
    assert len(one) == len(two) == 3
    for a, b in zip(one, two, strict=True):
        assert np.array_equal(a.numpy(), b.numpy())


@pytest.mark.parametrize("mix, msg", [
    ("[[procedural, 1.0], [stills, 1.0]]", r"background.mix\[1\]: source 'stills' needs a path"),
    ("[[clouds, 1.0]]", r"background.mix\[0\]: unknown source 'clouds'"),
    ("[[procedural, -1.0]]", r"background.mix\[0\]: weight -1.0 is negative"),
    ("[[procedural, 0.0]]", "background.mix: the weights sum to 0"),
    ("[[procedural, 1.0, /x]]", r"background.mix\[0\]: the procedural source takes no path"),
])
def test_bad_mix_is_one_line(mix: str, msg: str) -> None:
    with pytest.raises(ConfigError, match=msg):
        load_config("default", ["background.source=mixed", f"background.mix={mix}"])


def test_mixed_needs_a_mix_and_checks_paths_up_front(tmp_path) -> None:
    with pytest.raises(ConfigError, match="background.mix: required"):
        load_config("default", ["background.source=mixed"])
    cfg = load_config("default", ["background.source=mixed",
                                  f"background.mix=[[procedural, 1.0], [folder, 1.0, {tmp_path / 'nope'}]]"])
    with pytest.raises(ConfigError, match=r"background.mix\[1\]: .*nope.*no such folder"):
        ThermalSynthDataset(cfg, split="train", num_samples=4)
