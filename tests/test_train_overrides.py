"""dataset.train_overrides: the training split's clips made with other values
(Config.for_split), the validation and test splits as configured, every bad
override refused at load time with its index named."""
import numpy as np
import pytest

from thermalsynth_torch import ConfigError, ThermalSynthDataset, load_config
from thermalsynth_torch.config import config_from_dict

BASE = ["distractors.gull_probability=0.1", "background.n_clips=4", "motion.fall_ratio=0.0",
        "motion.empty_ratio=1.0"]
GULLS = 'dataset.train_overrides=["distractors.gull_probability=1.0", "distractors.max_per_clip=1"]'


def test_for_split_applies_the_overrides_to_the_training_split_only():
    cfg = load_config(None, [*BASE, GULLS])
    train = cfg.for_split("train")
    assert train.distractors.gull_probability == 1.0 and train.distractors.max_per_clip == 1
    assert train.dataset.train_overrides == ()  # applied once, not again
    assert train.motion == cfg.motion and train.background == cfg.background  # nothing else moved
    assert cfg.for_split("val") is cfg and cfg.for_split("test") is cfg
    plain = load_config(None, BASE)
    assert plain.for_split("train") is plain


def test_round_trips_through_to_dict():
    cfg = load_config(None, [*BASE, GULLS])
    again = config_from_dict(cfg.to_dict())
    assert again == cfg and again.for_split("train") == cfg.for_split("train")


@pytest.mark.parametrize("override, match", [
    ('["train.lr=0.1"]', r"dataset.train_overrides\[0\]: 'train.lr' cannot differ"),
    ('["motion.fall_ratio=0.2", "warp.width=64"]', r"dataset.train_overrides\[1\]: 'warp.width' cannot differ"),
    ('["seed=3"]', r"dataset.train_overrides\[0\]: 'seed'"),
    ('["dataset.epoch_size=10"]', r"dataset.train_overrides\[0\]: 'dataset.epoch_size'"),
    ('["dataset.train_overrides=[]"]', r"dataset.train_overrides\[0\]: 'dataset.train_overrides'"),
    ('["clip.n_frames=5"]', r"'clip.n_frames' cannot differ"),
    ('["motion.kite=1"]', r"dataset.train_overrides .*motion.kite: unknown key"),
    ('["distractors.gull_probability=2"]', r"dataset.train_overrides .*distractors.gull_probability"),
    ('["distractors.gull_probability"]', r"dataset.train_overrides\[0\]: .*expected section.key=value"),
    ("[1, 2]", r"dataset.train_overrides: expected a list of names"),
])
def test_bad_overrides_fail_at_load_time_naming_the_entry(override, match):
    with pytest.raises(ConfigError, match=match):
        load_config(None, [f"dataset.train_overrides={override}"])


def _clips(cfg, split, n):
    ds = ThermalSynthDataset(cfg, split=split, num_samples=n, return_meta=True)
    return [ds.sample(i) for i in range(n)]


def test_training_clips_are_those_of_the_overridden_config_and_the_others_unchanged():
    with_override = load_config(None, [*BASE, GULLS])
    direct = load_config(None, [*BASE, "distractors.gull_probability=1.0", "distractors.max_per_clip=1"])
    plain = load_config(None, BASE)
    a, b = _clips(with_override, "train", 6), _clips(direct, "train", 6)
    for (ca, ya, ma), (cb, yb, mb) in zip(a, b, strict=True):
        assert np.array_equal(ca.numpy(), cb.numpy()) and ya == yb and ma["distractors"] == mb["distractors"]
    assert sum(m["distractors"]["gull"] == 1 for _, _, m in a) >= 5  # one gull in (nearly) every clip
    assert sum(m["distractors"]["gull"] > 0 for _, _, m in _clips(plain, "train", 6)) <= 3
    for split in ("val", "test"):
        for (ca, _, _), (cp, _, _) in zip(_clips(with_override, split, 3), _clips(plain, split, 3), strict=True):
            assert np.array_equal(ca.numpy(), cp.numpy())
