"""``train.passes: auto``: fresh batches as they arrive, replayed batches of
the epoch's store while the generator works (thermalsynth_torch.trainer)."""
from __future__ import annotations

import json
import os
import threading
import time

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402
from test_train import debug_record, tiny  # noqa: E402

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch import train as T  # noqa: E402
from thermalsynth_torch.config import ConfigError  # noqa: E402
from thermalsynth_torch.trainer import DEBUG_ENV, ClipStream, FreshBatches, ReplayStore, learning_rate  # noqa: E402


def test_passes_accepts_auto_and_integers_only():
    assert load_config(None, ["train.passes=auto"]).train.passes == "auto"
    assert load_config(None, ["train.passes=3"]).train.passes == 3
    for bad in ("fast", "2.5", "true"):
        with pytest.raises(ConfigError, match=r"train\.passes.*integer or 'auto'"):
            load_config(None, [f"train.passes={bad}"])
    with pytest.raises(ConfigError, match=r"train\.passes"):
        load_config(None, ["train.passes=0"])
    with pytest.raises(ConfigError, match=r"train\.max_passes"):
        load_config(None, ["train.max_passes=0"])


def test_replay_store_walks_its_clips_in_reshuffled_rounds():
    store = ReplayStore(40, torch.Generator().manual_seed(0))
    x = torch.arange(20, dtype=torch.uint8).view(20, 1, 1, 1).expand(20, 3, 2, 2)
    store.add(x[:10], torch.arange(10) % 2, torch.arange(100, 110))
    first = torch.cat([store.batch(5)[2] for _ in range(2)])
    assert sorted(first.tolist()) == list(range(100, 110))  # one round: every stored clip once
    store.add(x[10:], torch.arange(10, 20) % 2, torch.arange(110, 120))
    xs, ys, ids, target = store.batch(20)
    assert target is None  # nothing but clips stored
    assert sorted(ids.tolist()) == list(range(100, 120))  # the next round holds the late clips too
    assert torch.equal(xs[:, 0, 0, 0].long(), ids - 100) and torch.equal(ys, ids % 2)  # rows stay together
    with pytest.raises(RuntimeError, match="capacity of 40"):
        store.add(x, torch.zeros(20, dtype=torch.int64), torch.zeros(20, dtype=torch.int64))
        store.add(x, torch.zeros(20, dtype=torch.int64), torch.zeros(20, dtype=torch.int64))
    with pytest.raises(RuntimeError, match="empty"):
        ReplayStore(4, torch.Generator()).batch(2)


def test_fresh_batches_do_not_wait_and_keep_order_and_errors():
    gate = threading.Event()

    def slow():
        gate.wait(5)
        yield from range(3)

    fb = FreshBatches(slow())
    assert fb.get(block=False) is None  # nothing has arrived: the caller can train on something else
    gate.set()
    assert [fb.get(block=True) for _ in range(3)] == [0, 1, 2]
    with pytest.raises(StopIteration):
        fb.get(block=True)
    fb.close()

    def broken():
        yield 1
        raise ValueError("worker 1 failed")

    fb = FreshBatches(broken())
    assert fb.get(block=True) == 1
    with pytest.raises(ValueError, match="worker 1 failed"):
        fb.get(block=True)
    fb.close()


def test_schedule_of_auto_follows_the_fresh_batches():
    tc = load_config(None, ["train.lr_schedule=onecycle", "train.passes=auto"]).train
    rates = [learning_rate(tc, k, 10) for k in range(10)]
    assert rates[0] == pytest.approx(tc.lr / 25) and max(rates) == pytest.approx(tc.lr, rel=0.05)


SLOW_S = 0.05


_real_generate = ClipStream.generate


def _delayed_generate(seconds):
    """``ClipStream.generate`` with ``seconds`` more per sample."""
    def generate(self, indices):
        for item in _real_generate(self, indices):
            time.sleep(seconds)
            yield item
    return generate


_slow_sample = _delayed_generate(SLOW_S)  # the generator slower than the tiny net's step: replays fill the gaps


def _fresh_and_replayed(steps, before=0):
    """Split a debug record into fresh and replayed steps (``before``: fresh batches done at its start)."""
    fresh, replayed = [], []
    for s in steps:
        if s["fresh"] > before:
            fresh.append(s)
            before = s["fresh"]
        else:
            replayed.append(s)
    return fresh, replayed


def test_auto_trains_every_fresh_clip_once_in_order_and_replays_only_clips_seen(tmp_path, monkeypatch):
    monkeypatch.setattr(ClipStream, "generate", _slow_sample)
    common = ("train.num_workers=2", "train.passes=auto", "train.max_passes=4", "train.epochs=1",
              "dataset.epoch_size=64", "train.lr=0.01")
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg"))
    assert T.main(tiny(tmp_path / "run", *common)) == 0
    steps = debug_record(tmp_path / "dbg")["train"]
    fresh, replayed = _fresh_and_replayed(steps)
    assert [i for s in fresh for i in s["indices"]] == list(range(64))  # each fresh clip once, in stream order
    assert 0 < len(replayed) <= 3 * len(fresh)  # the step did not wait for the generator, within max_passes
    for s in replayed:
        seen = set(range(s["fresh"] * 16))
        assert set(s["indices"]) <= seen  # only clips trained on already
    rec = json.loads((tmp_path / "run" / "log.jsonl").read_text().splitlines()[-1])
    assert rec["fresh_steps"] == 4 and rec["replayed_steps"] == len(replayed)
    assert rec["train_samples"] == 16 * len(steps)


def test_auto_with_no_workers_trains_on_fresh_batches_only(tmp_path, monkeypatch):
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg"))
    assert T.main(tiny(tmp_path / "run", "train.passes=auto", "train.epochs=1")) == 0
    steps = debug_record(tmp_path / "dbg")["train"]
    assert [i for s in steps for i in s["indices"]] == list(range(48)) and steps[-1]["replayed"] == 0


def test_auto_resumes_mid_epoch_with_the_fresh_clips_it_had_not_trained_on(tmp_path, monkeypatch):
    monkeypatch.setattr(ClipStream, "generate", _slow_sample)
    common = ("train.num_workers=2", "train.passes=auto", "train.max_passes=3", "train.epochs=1",
              "dataset.epoch_size=64", "train.lr=0.01")
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_part"))
    assert T.main(tiny(tmp_path / "part", *common) + ["--stop-after-steps", "3"]) == 0
    part = debug_record(tmp_path / "dbg_part")["train"]
    ck = torch.load(tmp_path / "part" / "last.pt", weights_only=True)
    done = ck["position"]["fresh"]
    assert ck["step"] == 3 and ck["sample_position"] == 16 * done and 1 <= done <= 3
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_resumed"))
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), f"train.out_dir={tmp_path / 'resumed'}"]) == 0
    resumed = debug_record(tmp_path / "dbg_resumed")["train"]
    fresh_a, _ = _fresh_and_replayed(part)
    fresh_b, replayed_b = _fresh_and_replayed(resumed, before=done)
    assert [i for s in fresh_a + fresh_b for i in s["indices"]] == list(range(64))
    for s in replayed_b:
        assert set(s["indices"]) <= set(range(s["fresh"] * 16))


def test_auto_under_ddp_keeps_the_ranks_in_step(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    repo, tests = Path(__file__).resolve().parents[1], Path(__file__).resolve().parent
    out, dbg = tmp_path / "ddp", tmp_path / "dbg"
    env = {**os.environ, DEBUG_ENV: str(dbg), "PYTHONPATH": os.pathsep.join([str(tests), str(repo)]),
           "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(repo / "train.py"), *tiny(out, "dataset.epoch_size=64", "train.batch_size=8", "train.epochs=1",
                                         "train.num_workers=1", "train.passes=auto", "train.max_passes=3",
                                         "eval.batch_size=8")]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    ranks = [debug_record(dbg, k)["train"] for k in (0, 1)]
    # one all-reduce per step decides fresh or replayed: both ranks take the same steps
    assert [(s["fresh"], s["replayed"]) for s in ranks[0]] == [(s["fresh"], s["replayed"]) for s in ranks[1]]
    fresh = []
    for steps in ranks:
        f, replayed = _fresh_and_replayed(steps)
        assert len(f) == 4  # 64 clips over 2 ranks of batch 8
        fresh.append([i for s in f for i in s["indices"]])
        for s in replayed:
            assert set(s["indices"]) <= set(fresh[-1])
    assert sorted(fresh[0] + fresh[1]) == list(range(64)) and not set(fresh[0]) & set(fresh[1])


def test_replays_per_fresh_gives_the_same_steps_and_model_at_any_generator_speed(tmp_path, monkeypatch):
    common = ("train.num_workers=2", "train.passes=auto", "train.replays_per_fresh=2", "train.epochs=1",
              "dataset.epoch_size=64", "train.lr=0.01")
    runs = {}
    for name, delay in (("fast", 0.0), ("slow", SLOW_S)):
        monkeypatch.setattr(ClipStream, "generate", _delayed_generate(delay))
        monkeypatch.setenv(DEBUG_ENV, str(tmp_path / f"dbg_{name}"))
        assert T.main(tiny(tmp_path / name, *common)) == 0
        steps = debug_record(tmp_path / f"dbg_{name}")["train"]
        weights = torch.load(tmp_path / name / "last.pt", weights_only=True)["model"]
        runs[name] = steps, weights
    (steps, weights), (steps_slow, weights_slow) = runs["fast"], runs["slow"]
    # each fresh batch (4 of 16 clips) is followed by exactly 2 replayed ones, but the last (the epoch ends there)
    assert [s["fresh"] for s in steps] == [1, 1, 1, 2, 2, 2, 3, 3, 3, 4]
    assert [s["replayed"] for s in steps] == [0, 1, 2, 2, 3, 4, 4, 5, 6, 6]
    assert [(s["indices"], s["loss"]) for s in steps] == [(s["indices"], s["loss"]) for s in steps_slow]
    assert weights.keys() == weights_slow.keys()
    assert all(torch.equal(weights[k], weights_slow[k]) for k in weights)
    with pytest.raises(ConfigError, match=r"train\.replays_per_fresh.*train\.passes: auto"):
        load_config(None, ["train.replays_per_fresh=2"])
