import numpy as np
import pytest

from thermalsynth_torch import ConfigError, ThermalSynthDataset, load_config, people
from thermalsynth_torch.body_pool import BodyPool
from thermalsynth_torch.people import sample_phenotype
from thermalsynth_torch.sample import draw_phenotype
from thermalsynth_torch.worker import WorkerState

# A pool of 4 bodies renewed every 4 clips: indices 3, 5 and 9 lie in
# generations 0, 1 and 2, so a worker holding two generations must evict.
POOL = ["background.n_clips=4", "motion.empty_ratio=0", "people.bystander_ratio=0.5",
        "people.body_pool=4", "people.body_pool_refresh=4"]


def reference_pool(seed: int, split_id: int, gen: int, size: int) -> list[people.Phenotype]:
    """The brief's schedule, written out: slot j = sample_phenotype(rng([seed, split, 0xB0D7, g, j]))."""
    return [sample_phenotype(np.random.default_rng([seed, split_id, 0xB0D7, gen, j])) for j in range(size)]


@pytest.fixture(scope="module")
def cfg():
    return load_config(None, POOL)


def test_same_index_same_sample_whatever_the_order(cfg):
    a = ThermalSynthDataset(cfg, num_samples=10, return_meta=True)
    first = {i: a.sample(i) for i in (5, 3, 9)}
    b = ThermalSynthDataset(cfg, num_samples=10, return_meta=True)
    for i in (9, 5):
        clip, label, meta = b.sample(i)
        np.testing.assert_array_equal(clip.numpy(), first[i][0].numpy())
        assert int(label) == int(first[i][1])
        assert meta["body"] == first[i][2]["body"]
        assert meta["n_bystanders"] == first[i][2]["n_bystanders"]
    # the pool held at most two generations at any time
    assert len(b._worker().body_pool.generations()) <= 2


def test_bodies_come_from_the_generation_pool_of_the_split(cfg):
    for split, split_id in (("train", 0), ("val", 1)):
        ds = ThermalSynthDataset(cfg, split=split, num_samples=10, return_meta=True)
        for i in (2, 6):
            body = ds.sample(i)[2]["body"]
            pool = reference_pool(cfg.seed, split_id, i // 4, 4)
            assert any(body == {f: getattr(p, f) for f in body} for p in pool), (split, i, body)
    train = {p.values() for g in range(3) for p in reference_pool(cfg.seed, 0, g, 4)}
    val = {p.values() for g in range(3) for p in reference_pool(cfg.seed, 1, g, 4)}
    assert not train & val


def test_a_pooled_body_takes_one_draw_from_the_sample_generator(cfg):
    st = WorkerState.from_config(cfg)
    rng, ref = np.random.default_rng(7), np.random.default_rng(7)
    phen = draw_phenotype(cfg, st, rng, index=13, split_id=2)
    slot = int(ref.integers(4))
    assert rng.uniform() == ref.uniform()
    want = reference_pool(cfg.seed, 2, 13 // 4, 4)[slot]
    assert phen == want and phen.height_m == want.height_m


def test_pool_off_draws_a_fresh_phenotype_and_builds_no_pool():
    cfg = load_config(None, ["background.n_clips=4"])
    st = WorkerState.from_config(cfg)
    phen = draw_phenotype(cfg, st, np.random.default_rng(3), index=5)
    assert phen == sample_phenotype(np.random.default_rng(3)) and st.body_pool is None


def test_pool_keeps_two_generations_and_its_bodies_in_the_rest_cache(monkeypatch):
    size = 40  # more than the 32 rest bodies kept without a pool
    body = people.BodyModel("notoes_collapse3pc")
    assert body.rest_cache_size == 32
    pool = BodyPool(size, refresh=10, seed=0, body=body)  # as the worker makes it: its own body model
    assert body.rest_cache_size == size + size  # room for two generations
    builds = []
    original = people._LodModel._build_rest
    monkeypatch.setattr(people._LodModel, "_build_rest", lambda self, p: builds.append(p) or original(self, p))
    phens = [pool.phenotype(0, 10**6, j) for j in range(size)]  # a generation no other test uses
    for p in phens:
        body.rest_mesh(p)
    assert len(builds) == size
    for p in phens:
        body.rest_mesh(p)
    assert len(builds) == size  # the second pass hit the cache for every body
    pool.phenotype(0, 5, 0)
    pool.phenotype(0, 15, 0)
    assert pool.generations() == [(0, 0), (0, 1)] and len(pool) == 2
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="rest cache size must be a positive integer"):
            body.reserve_rest_cache(bad)
    assert body.reserve_rest_cache(8) == 2 * size  # never shrinks


@pytest.mark.parametrize("override, field", [
    ("people.body_pool=-1", "people.body_pool"),
    ("people.body_pool=2.5", "people.body_pool"),
    ("people.body_pool_refresh=0", "people.body_pool_refresh"),
])
def test_bad_pool_values_are_refused(override, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_config(None, [override])
