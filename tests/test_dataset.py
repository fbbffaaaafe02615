"""ThermalSynthDataset: determinism, sharding, epochs in live workers, collatable metadata, bad configs."""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import cv2
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, default_collate

from thermalsynth_torch import ConfigError, load_config
from thermalsynth_torch.dataset import ThermalSynthDataset


@pytest.fixture(scope="module")
def ds():
    return ThermalSynthDataset(load_config(None, ["background.n_clips=8"]), num_samples=24, return_meta=True)


def test_shards_partition_the_split_for_any_worker_and_rank_count():
    cfg = load_config(None)
    for world in (1, 2, 3):
        for n_workers in (1, 2, 5):
            for block in (1, 4):
                parts = []
                for r in range(world):
                    for w in range(n_workers):
                        got = list(ThermalSynthDataset(cfg, num_samples=37, block=block, epoch=1, rank=r,
                                                       world=world).indices(w, n_workers))
                        # the documented rule: blocks congruent to r * W + w modulo R * W, in order
                        assert got == [i for i in range(37, 74)
                                       if ((i - 37) // block) % (world * n_workers) == r * n_workers + w]
                        parts.append(got)
                assert sorted(i for p in parts for i in p) == list(range(37, 74))
    # block = batch size: worker w gets whole batches w, w + W, ...
    two = ThermalSynthDataset(cfg, num_samples=16, block=4, rank=0, world=1)
    assert list(two.indices(1, 2)) == [4, 5, 6, 7, 12, 13, 14, 15]
    # rank 1 of 2 with 2 workers per rank: blocks 2 and 3 modulo 4
    assert list(ThermalSynthDataset(cfg, num_samples=16, block=2, rank=1, world=2).indices(0, 2)) == [4, 5, 12, 13]


def test_start_batch_continues_the_stream_where_it_left_off():
    cfg = load_config(None)
    full = list(ThermalSynthDataset(cfg, num_samples=30, block=4).indices())
    resumed = ThermalSynthDataset(cfg, num_samples=30, block=4, start_batch=3)
    assert list(resumed.indices()) == full[12:]
    resumed.set_epoch(1)  # the next epoch is whole again
    assert list(resumed.indices()) == [i + 30 for i in full]
    resumed.set_epoch(1, start_batch=7)  # the last, short block
    assert list(resumed.indices()) == [58, 59]


@pytest.mark.parametrize("kwargs, names", [({"start_batch": -1}, "start_batch: expected >= 0, got -1"),
                                           ({"rank": 2, "world": 2}, "rank, world: .* got 2, 2"),
                                           ({"rank": 0}, "rank, world: expected both unset")])
def test_bad_shard_arguments_are_refused(kwargs, names):
    with pytest.raises(ConfigError, match=names):
        ThermalSynthDataset(load_config(None), **kwargs)


class IndexOnly(ThermalSynthDataset):
    """The dataset's stream with each sample replaced by its index: the
    epoch and sharding logic in real loader workers, without rendering."""

    def sample(self, index: int) -> int:
        return index


def epoch_indices(e: int, n: int) -> list[int]:
    return list(range(e * n, (e + 1) * n))


def test_set_epoch_reaches_persistent_workers(ds):
    n = 4
    d = ThermalSynthDataset(ds.config, num_samples=n, return_meta=True)
    dl = DataLoader(d, batch_size=None, num_workers=2, persistent_workers=True)
    e0 = {m["index"]: x for x, _, m in dl}
    d.set_epoch(1)
    e1 = {m["index"]: x for x, _, m in dl}
    assert sorted(e0) == epoch_indices(0, n) and sorted(e1) == epoch_indices(1, n)
    fresh = {m["index"]: x for x, _, m in DataLoader(ThermalSynthDataset(ds.config, num_samples=n, return_meta=True,
                                                                         epoch=1), batch_size=None, num_workers=2)}
    assert sorted(fresh) == sorted(e1) and all(torch.equal(fresh[i], e1[i]) for i in e1)
    assert not any(torch.equal(e0[i], e1[i + n]) for i in e0)


# spawn starts a fresh interpreter per worker (slow): persistent workers only
@pytest.mark.parametrize("context, persistent", [("fork", True), ("fork", False), ("spawn", True)])
def test_set_epoch_and_auto_epoch_in_live_workers(context, persistent):
    cfg = load_config(None)
    n, block = 12, 2

    def loader(d):
        return DataLoader(d, batch_size=block, num_workers=2, persistent_workers=persistent,
                          multiprocessing_context=context)

    d = IndexOnly(cfg, num_samples=n, block=block)
    dl = loader(d)
    passes = []
    for e in (0, 1, 3):
        d.set_epoch(e)
        passes.append(torch.cat(list(dl)).tolist())
    # the same batches a one-process stream of that epoch gives
    want = [list(IndexOnly(cfg, num_samples=n, block=block, epoch=e)) for e in (0, 1, 3)]
    assert passes == want and [sorted(p) for p in passes] == [epoch_indices(e, n) for e in (0, 1, 3)]

    # auto_epoch: no set_epoch, each pass moves on; the constructor's start_batch applies to the first pass only
    auto = IndexOnly(cfg, num_samples=n, block=block, epoch=2, start_batch=3, auto_epoch=True)
    dl = loader(auto)
    got = [torch.cat(list(dl)).tolist() for _ in range(3)]
    assert got[0] == list(IndexOnly(cfg, num_samples=n, block=block, epoch=2, start_batch=3))
    assert got[1:] == [list(IndexOnly(cfg, num_samples=n, block=block, epoch=e)) for e in (3, 4)]
    auto.set_epoch(7)  # restarts the count
    assert sorted(torch.cat(list(dl)).tolist()) == epoch_indices(7, n)


def test_auto_epoch_in_process():
    d = IndexOnly(load_config(None), num_samples=5, auto_epoch=True)
    assert [sorted(d) for _ in range(3)] == [epoch_indices(e, 5) for e in range(3)]
    assert d.epoch == 0  # the epoch last set; the passes add to it
    assert list(IndexOnly(load_config(None), num_samples=5)) == list(IndexOnly(load_config(None), num_samples=5))


def test_dataset_pickles_and_copies_outside_a_loader():
    import copy
    import pickle

    d = IndexOnly(load_config(None), num_samples=6, epoch=2)
    for twin in (pickle.loads(pickle.dumps(d)), copy.deepcopy(d)):
        assert list(twin) == list(d) == epoch_indices(2, 6)
        twin.set_epoch(3)  # a copy has its own epoch
        assert d.epoch == 2


def test_meta_batches_through_default_collate_with_workers():
    # half the no-fall clips empty: batches mix empty water and people
    cfg = load_config(None, ["background.n_clips=8", "motion.empty_ratio=0.5"])
    d = ThermalSynthDataset(cfg, num_samples=16, return_meta=True, block=4)
    batches = list(DataLoader(d, batch_size=4, num_workers=2))
    assert len(batches) == 4
    kinds = [k for _, _, m in batches for k in m["kind"]]
    assert "empty" in kinds and any(k != "empty" for k in kinds)
    for x, y, m in batches:
        assert x.shape == (4, 3, 185, 115) and torch.equal(m["label"], y)
        assert m["mask"].shape == (4, 3, 288, 384) and m["box"].shape == (4, 4) and m["seed"].shape == (4, 3)
        assert m["person_geometry"]["com_world"].shape == (4, 3, 3)
        for j, kind in enumerate(m["kind"]):
            person = kind != "empty"
            assert bool(torch.isfinite(m["body"]["height_m"][j])) == person
            assert (m["lod"][j] != "") == person
            assert bool(torch.isfinite(m["person_geometry"]["com_world"][j]).all()) == person
            has_mask = bool(m["mask"][j].any())
            assert bool((m["box"][j] >= 0).all()) == has_mask and bool((m["box"][j] == -1).all()) != has_mask
            assert torch.equal(m["seed"][j], torch.tensor(d.sample_seed(int(m["index"][j]))))
            fall_events = torch.isfinite(m["events"]["t_com_entry"][j])
            assert bool(fall_events) == (kind in cfg.motion.fall_kinds)


def test_sample_shapes_types_and_meta(ds):
    x, y, meta = ds.sample(0)
    assert x.dtype == torch.float32 and tuple(x.shape) == (3, 185, 115)
    assert y.dtype == torch.int64 and int(y) in (0, 1)
    assert 0.0 <= float(x.min()) and float(x.max()) <= 1.0
    for key in ("mask", "box", "kind", "background_id", "seed", "index", "label", "tries", "visible_px",
                "visible_contrast", "person_geometry", "timings_ms", "body", "lod", "events"):
        assert key in meta
    assert meta["mask"].shape == (3, 288, 384) and meta["index"] == 0 and list(meta["seed"]) == ds.sample_seed(0)
    default_collate([meta, ds.sample(1)[2]])  # no None anywhere


def test_same_seed_same_bytes_and_new_instance(ds):
    fresh = ThermalSynthDataset(ds.config, num_samples=24, return_meta=True)
    clips = []
    for i in range(6):
        a, b, c = ds.sample(i), ds.sample(i), fresh.sample(i)
        assert torch.equal(a[0], b[0]) and torch.equal(a[0], c[0]) and int(a[1]) == int(c[1])
        assert np.array_equal(a[2]["mask"], c[2]["mask"])
        clips.append(a[0])
    # Different indices give different clips (two may share a background and both show no one).
    distinct = {c.numpy().tobytes() for c in clips}
    assert len(distinct) >= 5


def test_splits_and_epochs_are_separate_seed_domains(ds):
    val = ThermalSynthDataset(ds.config, split="val", num_samples=24)
    assert ds.sample_seed(3) != val.sample_seed(3)
    assert not torch.equal(val.sample(3)[0], ds.sample(3)[0])
    e0 = ThermalSynthDataset(ds.config, num_samples=10)
    e1 = ThermalSynthDataset(ds.config, num_samples=10, epoch=1)
    assert e0._index_range() == (0, 10) and e1._index_range() == (10, 20)
    assert val._index_range() == (0, 24)  # validation never moves with the epoch


def test_workers_disjoint_and_identical_to_single_process(ds):
    n = 8
    base = ThermalSynthDataset(ds.config, num_samples=n, return_meta=True)
    single = {m["index"]: (x, y) for x, y, m in base}
    assert sorted(single) == list(range(n))
    dl = DataLoader(ThermalSynthDataset(ds.config, num_samples=n, return_meta=True), batch_size=None,
                    num_workers=2)
    seen = {}
    for x, y, m in dl:
        assert m["index"] not in seen  # no worker repeats another
        seen[m["index"]] = (x, y)
    assert sorted(seen) == list(range(n))
    for i in range(n):
        assert torch.equal(seen[i][0], single[i][0]) and int(seen[i][1]) == int(single[i][1])


def test_batch_order_independent_of_worker_count(ds):
    def batches(workers):
        d = ThermalSynthDataset(ds.config, num_samples=8, block=4)
        return [b[0] for b in DataLoader(d, batch_size=4, num_workers=workers)]

    a, b = batches(0), batches(2)
    assert len(a) == len(b) == 2 and all(torch.equal(p, q) for p, q in zip(a, b, strict=True))


@pytest.mark.parametrize(
    "override, msg",
    [
        ("scene.drop_m=0", "scene.drop_m"),
        ("clip.n_frames=0", "clip.n_frames"),
        ("motion.fall_kinds=[cannonball]", "unknown motion kind 'cannonball'"),
        ("warp.polygon=[[0,0],[1,1],[2,2],[0,3]]", "warp.polygon"),
    ],
)
def test_bad_configs(override, msg):
    with pytest.raises(ConfigError, match=msg):
        ThermalSynthDataset(load_config(None, [override]))


def test_a_dict_of_sections_is_a_config_like_a_yaml_file():
    d = ThermalSynthDataset({"clip": {"n_frames": 2}, "dataset": {"epoch_size": 7}})
    assert d.config == load_config(None, ["clip.n_frames=2", "dataset.epoch_size=7"]) and len(d) == 7
    with pytest.raises(ConfigError, match="clip.n_frames"):
        ThermalSynthDataset({"clip": {"n_frames": 0}})
    with pytest.raises(ConfigError, match="config: expected a YAML path or a shipped config's name, got int"):
        ThermalSynthDataset(3)


def test_constructing_the_dataset_creates_no_gl_context():
    import subprocess
    import sys

    code = (
        "import os; os.environ['PYOPENGL_PLATFORM'] = 'egl'\n"
        "import sys\n"
        "from thermalsynth_torch.dataset import ThermalSynthDataset\n"
        "from thermalsynth_torch import render\n"
        "d = ThermalSynthDataset(None, num_samples=2)\n"
        "assert d._state is None and not render.has_worker_context()\n"
        "assert 'pyrender' not in sys.modules and 'OpenGL' not in sys.modules\n"
        # what every worker's first sample imports, so that forked workers inherit it (dataset._import_worker_modules)
        "assert 'anny' in sys.modules and 'kornia' in sys.modules\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr


class _OpenCVThreadProbe(ThermalSynthDataset):
    """Yields the OpenCV thread count once the dataset has set up its worker state."""

    def __iter__(self):
        self._worker()
        yield torch.tensor(cv2.getNumThreads())


def test_dataloader_workers_run_opencv_on_one_thread_and_the_samples_do_not_depend_on_it():
    cfg = load_config(None, ["background.n_clips=8"])
    before = cv2.getNumThreads()
    got = [int(x) for x in DataLoader(_OpenCVThreadProbe(cfg, num_samples=2), batch_size=None, num_workers=1)]
    assert got == [1]  # as torch gives each worker one intra-op thread
    _OpenCVThreadProbe(cfg, num_samples=2)._worker()
    assert cv2.getNumThreads() == before  # the process that is not a worker keeps its own pool
    ds = ThermalSynthDataset(cfg, num_samples=4)
    try:
        cv2.setNumThreads(1)
        one = [ds.sample(i)[0] for i in range(4)]
        cv2.setNumThreads(4)
        four = [ds.sample(i)[0] for i in range(4)]
    finally:
        cv2.setNumThreads(before)
    assert all(torch.equal(a, b) for a, b in zip(one, four, strict=True))
