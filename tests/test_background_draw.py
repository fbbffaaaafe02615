"""Which background a sample gets: background.reuse (consecutive samples share
one keyed draw) and background.disjoint_splits (each split its own third of
the procedural indices)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from thermalsynth_torch import ConfigError, load_config
from thermalsynth_torch.dataset import SPLITS, ThermalSynthDataset
from thermalsynth_torch.sample import BACKGROUND_STREAM, background_cache_size, background_index

from conftest import LTD_DIR, REPO


def _cfg(*overrides: str):
    return load_config(None, list(overrides))


def test_index_is_the_keyed_draw_written_out():
    # reuse 4: samples 8..11 share key 2; the draw is default_rng([seed, split, key, stream]).integers
    cfg = _cfg("seed=7", "background.reuse=4")
    want = int(np.random.default_rng([7, 1, 2, BACKGROUND_STREAM]).integers(1000))
    assert [background_index(cfg, 1, i, 1000) for i in range(8, 12)] == [want] * 4
    # disjoint: a draw over the split's own indices, mapped back (split 2 of 10: 2, 5, 8)
    cfg = _cfg("seed=7", "background.disjoint_splits=true")
    j = int(np.random.default_rng([7, 2, 5, BACKGROUND_STREAM]).integers(3))
    assert background_index(cfg, 2, 5, 10) == (2, 5, 8)[j]


@pytest.mark.parametrize("n_clips", [3, 10, 11, 1_000_000])
def test_disjoint_splits_cover_their_own_third_only(n_clips):
    cfg = _cfg("background.disjoint_splits=true")
    seen = {}
    for name, s in SPLITS.items():
        got = {background_index(cfg, s, i, n_clips) for i in range(600)}
        assert all(0 <= g < n_clips and g % 3 == s for g in got), name
        seen[name] = got
    assert not (seen["train"] & seen["val"]) and not (seen["train"] & seen["test"])
    if n_clips <= 11:  # every index of a small third is reached
        for name, s in SPLITS.items():
            assert seen[name] == set(range(s, n_clips, 3)), name


def test_reuse_groups_consecutive_samples_only():
    cfg = _cfg("background.reuse=4")
    idx = [background_index(cfg, 0, i, 1_000_000) for i in range(40)]
    groups = [idx[k:k + 4] for k in range(0, 40, 4)]
    assert all(len(set(g)) == 1 for g in groups)
    assert len({g[0] for g in groups}) == 10  # a million indices: ten keys, ten backgrounds


def test_cache_keeps_the_draws_in_flight():
    none = "dataset.background_cache=0"
    assert background_cache_size(_cfg(none)) == 0
    assert background_cache_size(_cfg(none, "background.reuse=4", "dataset.generation_batch=16")) == 6
    assert background_cache_size(_cfg(none, "background.reuse=8", "dataset.generation_batch=17")) == 5
    assert background_cache_size(_cfg("background.reuse=4", "dataset.background_cache=64")) == 64
    # other sources ignore reuse, as they ignore n_clips
    assert background_cache_size(_cfg(none, "background.reuse=4", "background.source=stills",
                                      f"background.path={LTD_DIR}")) == 0


@pytest.mark.parametrize("bad, field", [
    (["background.reuse=0"], "background.reuse"),
    (["background.disjoint_splits=true", "background.n_clips=2"], "background.n_clips"),
])
def test_bad_values_name_the_field(bad, field):
    with pytest.raises(ConfigError, match=field):
        _cfg(*bad)


def test_samples_share_backgrounds_four_at_a_time_and_splits_apart():
    cfg = load_config(REPO / "configs" / "default.yaml", ["motion.fall_ratio=0", "motion.empty_ratio=1",
                                                           "background.reuse=4", "background.disjoint_splits=true"])
    ids = {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for split in ("train", "test"):
            ds = ThermalSynthDataset(cfg, split=split, num_samples=8, return_meta=True)
            together = list(ds.generate(range(8)))  # the worker's path: the shared draw comes from its cache
            alone = [ds.sample(i) for i in (1, 6)]  # one at a time, no cache
            for (i, (clip, _, _)), k in ((together[1], 0), (together[6], 1)):
                assert torch.equal(clip, alone[k][0]), i
            ids[split] = [m["background_id"] for _, (_, _, m) in together]
    finally:
        torch.set_num_threads(threads)
    for split, s in (("train", 0), ("test", 2)):
        got = ids[split]
        assert got[:4] == [got[0]] * 4 and got[4:] == [got[4]] * 4 and got[0] != got[4], split
        assert {int(g.rsplit("/", 1)[1]) % 3 for g in got} == {s}, split


def test_other_sources_draw_per_sample_as_before():
    if not LTD_DIR.is_dir():
        pytest.skip(f"{LTD_DIR} not present")
    base = ["background.source=stills", f"background.path={LTD_DIR}", "motion.fall_ratio=0"]
    plain = ThermalSynthDataset(_cfg(*base), split="test", num_samples=2)
    keyed = ThermalSynthDataset(_cfg(*base, "background.reuse=4", "background.disjoint_splits=true"), split="test",
                                num_samples=2)
    for i in range(2):
        assert torch.equal(plain.sample(i)[0], keyed.sample(i)[0])
