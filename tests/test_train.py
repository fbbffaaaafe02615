"""The trainer: stream arithmetic, a short run that learns, exact resume,
2-process DDP on gloo, and inputs that must fail before training (exit 2).

Runs render real samples, so sizes are tiny (tens of clips); the learning run
makes people bright and no-fall clips empty so that a few hundred clips are
enough to learn.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch import train as T  # noqa: E402
from thermalsynth_torch.checkpoint import checkpoint_dict, load_detector  # noqa: E402
from thermalsynth_torch.config import ConfigError  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset, shard_blocks  # noqa: E402
from thermalsynth_torch.metrics import METRICS_KEYS, Metrics  # noqa: E402
from thermalsynth_torch.models import build_model  # noqa: E402
from thermalsynth_torch.trainer import (
    DEBUG_ENV,
    EXIT_BAD_INPUT,
    Trainer,
    autocast,
    learning_rate,
    make_optimizer,  # noqa: E402
    steps_per_epoch,
)

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
TINY_NET = "test_train.tiny_net"  # importable: pytest puts tests/ on sys.path (PYTHONPATH for subprocesses)


def tiny_net(num_classes: int, in_channels: int) -> nn.Module:
    """A small batch-normalised CNN (trains in a fraction of AlexNet's time);
    its dropout makes an exact resume depend on the restored RNG state."""
    def block(i: int, o: int) -> list[nn.Module]:
        return [nn.Conv2d(i, o, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(o), nn.ReLU()]

    return nn.Sequential(*block(in_channels, 8), *block(8, 16), *block(16, 32), nn.AdaptiveMaxPool2d(1),
                         nn.Flatten(), nn.Dropout(0.3), nn.Linear(32, num_classes))


def tiny(out: Path, *extra: str) -> list[str]:
    """Overrides of a tiny run writing to ``out``."""
    return [f"train.out_dir={out}", f"train.model={TINY_NET}", "dataset.epoch_size=48", "train.batch_size=16",
            "train.val_size=16", "train.test_size=0", "train.epochs=2", "train.num_workers=0",
            "train.device=cpu", "eval.batch_size=16", *extra]


def debug_record(folder: Path, rank: int = 0) -> dict:
    return json.loads((folder / f"rank{rank}.json").read_text())


# --------------------------------------------------------------------------- stream arithmetic (no rendering)


@pytest.mark.parametrize("world", [1, 2, 3])
@pytest.mark.parametrize("workers", [1, 2, 3])
def test_shard_blocks_at_zero_is_the_documented_residue(world, workers):
    n_blocks = 29
    for rank in range(world):
        for w in range(workers):
            assert list(shard_blocks(n_blocks, rank, world, w, workers)) == \
                [b for b in range(n_blocks) if b % (world * workers) == rank * workers + w]


def round_robin(worker_streams: list[list[int]]) -> list[int]:
    """How a DataLoader interleaves its workers' batches (in turn, skipping the exhausted)."""
    out, its = [], [iter(s) for s in worker_streams]
    active = list(range(len(its)))
    while active:
        for w in list(active):
            try:
                out.append(next(its[w]))
            except StopIteration:
                active.remove(w)
    return out


@pytest.mark.parametrize("world,workers", [(1, 1), (1, 3), (2, 1), (2, 2), (3, 2)])
def test_restart_at_any_batch_continues_the_rank_sequence(world, workers):
    n_blocks = 23
    for rank in range(world):
        full = round_robin([list(shard_blocks(n_blocks, rank, world, w, workers)) for w in range(workers)])
        assert sorted(full) == [b for b in range(n_blocks) if b // workers % world == rank]
        for start in range(len(full) + 1):
            resumed = round_robin([list(shard_blocks(n_blocks, rank, world, w, workers, start))
                                   for w in range(workers)])
            assert resumed == full[start:], (rank, start)


def test_single_rank_order_does_not_depend_on_workers():
    seqs = [round_robin([list(shard_blocks(17, 0, 1, w, nw, 5)) for w in range(nw)]) for nw in (1, 2, 4)]
    assert seqs[0] == seqs[1] == seqs[2] == list(range(5, 17))


def test_steps_per_epoch_is_the_smallest_rank():
    assert steps_per_epoch(100, 10, 1, 2) == 10
    assert steps_per_epoch(101, 10, 1, 2) == 11  # the short last batch is kept on one rank
    # 11 blocks over 2 ranks x 1 worker: rank 0 gets 6, rank 1 gets 5.
    assert steps_per_epoch(101, 10, 2, 1) == 5


class IndexStream(ThermalSynthDataset):
    """The dataset's sharding with the sample replaced by its index (no rendering)."""

    def sample(self, index: int):
        return torch.tensor(index)


@pytest.mark.parametrize("n,block,world,workers", [(100, 10, 1, 2), (101, 10, 2, 1), (37, 4, 3, 2),
                                                   (50, 7, 2, 3), (5, 8, 2, 2), (64, 8, 1, 0)])
def test_steps_per_epoch_is_what_a_dataloader_yields(n, block, world, workers):
    cfg = load_config()
    counts, seen = [], []
    for rank in range(world):
        loader = torch.utils.data.DataLoader(IndexStream(cfg, "val", n, block=block, rank=rank, world=world),
                                             batch_size=block, num_workers=workers,
                                             multiprocessing_context="fork" if workers else None)
        batches = list(loader)
        counts.append(len(batches))
        seen += [int(i) for b in batches for i in b]
    assert sorted(seen) == list(range(n))  # the ranks' batches cover the split once
    assert steps_per_epoch(n, block, world, max(workers, 1)) == min(counts)


@pytest.mark.parametrize("total,warmup", [(100, 0.15), (937, 0.3), (7, 0.5)])
def test_onecycle_rate_is_torchs_onecyclelr(total, warmup):
    cfg = load_config(None, ["train.lr_schedule=onecycle", "train.lr=0.003", f"train.warmup_fraction={warmup}"])
    p = nn.Parameter(torch.zeros(1))
    opt = torch.optim.SGD([p], lr=0.003)
    ref = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=0.003, total_steps=total, pct_start=warmup,
                                              cycle_momentum=False)
    for step in range(total):
        assert learning_rate(cfg.train, step, total) == pytest.approx(opt.param_groups[0]["lr"], rel=1e-12)
        opt.step()
        ref.step()
    const = load_config(None, ["train.lr=0.02"]).train
    assert learning_rate(const, 0, 10) == learning_rate(const, 9, 10) == 0.02


def test_amp_on_cpu_is_bfloat16_autocast():
    a, b = torch.randn(4, 4), torch.randn(4, 4)
    with autocast(torch.device("cpu"), True):
        assert torch.mm(a, b).dtype == torch.bfloat16
    with autocast(torch.device("cpu"), False):
        assert torch.mm(a, b).dtype == torch.float32


def test_optimizer_choice():
    net = tiny_net(2, 3)
    for name, cls in (("sgd", torch.optim.SGD), ("adamw", torch.optim.AdamW)):
        tc = load_config(None, [f"train.optimizer={name}", "train.weight_decay=0.01"]).train
        opt = make_optimizer(net, tc)
        assert type(opt) is cls and opt.param_groups[0]["weight_decay"] == 0.01


def test_metrics_from_confusion():
    m = Metrics(loss=0.5, confusion=[[8, 2], [1, 9]])
    assert m.accuracy == pytest.approx(17 / 20)
    assert m.recall(1) == pytest.approx(0.9) and m.recall(0) == pytest.approx(0.8)
    d = m.as_dict()
    assert tuple(d) == METRICS_KEYS
    assert (d["tn"], d["fp"], d["fn"], d["tp"], d["n"], d["loss"], d["threshold"]) == (8, 2, 1, 9, 20, 0.5, None)
    assert Metrics(0.0, [[3, 0], [0, 0]]).as_dict()["sensitivity"] is None
    # three outputs, labels 0 / 1: a fall predicted as class 2 is a missed fall, a no-fall one a false alarm
    d = Metrics(0.1, [[5, 1, 2], [1, 6, 3], [0, 0, 0]]).as_dict()
    assert (d["tn"], d["fp"], d["fn"], d["tp"]) == (5, 3, 4, 6) and d["accuracy"] == pytest.approx(11 / 18)


# --------------------------------------------------------------------------- training runs


def test_short_run_learns_and_writes_its_files(tmp_path, capsys):
    out = tmp_path / "run"
    # Bright people and empty no-fall clips: learnable from a few hundred clips.
    args = tiny(out, "dataset.epoch_size=192", "train.epochs=2", "train.lr=0.02", "train.val_size=64",
                "train.test_size=64", "train.num_workers=2", "eval.batch_size=32", "shader.gain=1.0",
                "motion.empty_ratio=1.0")
    # An earlier run's files in the folder: a fresh run replaces them, not continues them.
    (out / "eval").mkdir(parents=True)
    (out / "eval" / "synthetic_metrics.json").write_text("{}")
    (out / "log.jsonl").write_text('{"epoch": 7}\n')
    (out / "best.pt").write_bytes(b"an earlier model")
    assert T.main(args) == 0
    printed, err = capsys.readouterr()
    assert f"warning: {out}: a fresh run: the earlier run's log.jsonl, best.pt, eval/ removed" in err
    assert not (out / "eval").exists()
    assert "train:" in printed and TINY_NET in printed  # the resolved config is printed ...
    saved = load_config(out / "config.yaml")  # ... and saved, loadable
    assert saved.train.model == TINY_NET and saved.shader.gain == 1.0
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [0, 1]
    for key in ("train_loss", "train_acc", "val_loss", "val_acc", "samples_per_s", "seconds"):
        assert all(isinstance(r[key], float) for r in log), key
    assert log[1]["train_loss"] < log[0]["train_loss"]
    assert max(r["val_acc"] for r in log) > 0.6
    test = json.loads((out / "test_metrics.json").read_text())
    m = test["metrics"]
    assert m["n"] == 64 and sum(map(sum, m["confusion_matrix"])) == 64 and m["threshold"] == 0.5
    assert m["accuracy"] > 0.6 and m["tp"] + m["tn"] == round(m["accuracy"] * 64)
    for key in ("sensitivity", "specificity"):
        assert 0.0 <= m[key] <= 1.0
    best = torch.load(out / "best.pt", weights_only=True)
    assert best["kind"] == "best" and best["best_val_acc"] == max(r["val_acc"] for r in log)
    # best.pt's "model" loads as weights of the same model, and evaluate rebuilds the same detector from it.
    net = build_model(TINY_NET, 2, 3, weights=out / "best.pt").eval()
    loaded = load_detector(out / "best.pt", device="cpu")
    assert loaded.model_name == TINY_NET and loaded.config.to_dict() == saved.to_dict()
    x = torch.rand(4, 3, 185, 115)
    with torch.no_grad():
        assert torch.equal(loaded.model(x), net(x))
    # evaluate scores the same 64 test clips (float, not 8-bit, at threshold 0.5): one metrics layout.
    from thermalsynth_torch import evaluate as E
    assert E.main(["--checkpoint", str(out / "best.pt"), "--synthetic-test", "64", "--device", "cpu",
                   "--out", str(tmp_path / "eval")]) == 0
    ev = json.loads((tmp_path / "eval" / "synthetic_metrics.json").read_text())
    assert ev["metrics"].keys() == m.keys() == set(METRICS_KEYS)
    assert ev["confusion_matrix_layout"] == test["confusion_matrix_layout"]
    assert ev["metrics"]["n"] == 64 and ev["metrics"]["threshold"] == 0.5
    assert abs(ev["metrics"]["tp"] + ev["metrics"]["tn"] - m["tp"] - m["tn"]) <= 2
    assert ev["metrics"]["loss"] == pytest.approx(m["loss"], abs=0.02)


@pytest.mark.parametrize("optim", [("train.lr=0.01",),
                                   ("train.optimizer=adamw", "train.lr_schedule=onecycle", "train.lr=0.003"),
                                   ("train.amp=true", "train.lr=0.01")])
def test_resume_continues_the_same_stream_exactly(tmp_path, monkeypatch, optim):
    # 3 steps per epoch, 2 workers; stopping after 4 steps leaves epoch 1 at step 1,
    # an odd step with two workers (the restart must shift which worker goes first).
    # AdamW's moments and the onecycle rate (a function of the step) must carry over too.
    common = ("dataset.epoch_size=48", "train.num_workers=2", *optim)
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_full"))
    assert T.main(tiny(tmp_path / "full", *common)) == 0
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_part"))
    assert T.main(tiny(tmp_path / "part", *common) + ["--stop-after-steps", "4"]) == 0
    ck = torch.load(tmp_path / "part" / "last.pt", weights_only=True)
    assert (ck["epoch"], ck["step"], ck["sample_position"]) == (1, 1, 48 + 16)
    assert {"model", "optimizer", "rng", "config", "best_val_acc", "position"} <= set(ck)
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_resumed"))
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), f"train.out_dir={tmp_path / 'resumed'}"]) == 0

    full = debug_record(tmp_path / "dbg_full")["train"]
    part = debug_record(tmp_path / "dbg_part")["train"]
    resumed = debug_record(tmp_path / "dbg_resumed")["train"]
    assert len(full) == 6 and len(part) == 4 and len(resumed) == 2
    assert [s["indices"] for s in part] == [s["indices"] for s in full[:4]]
    # The first batch after resume is the one the uninterrupted run saw next: same indices, same pixels ...
    assert resumed[0]["indices"] == full[4]["indices"] == list(range(64, 80))
    assert resumed[0]["clip_sum"] == full[4]["clip_sum"]
    assert [s["indices"] for s in resumed] == [s["indices"] for s in full[4:]]
    # ... and the same model state: losses and final weights match.
    assert [s["loss"] for s in resumed] == pytest.approx([s["loss"] for s in full[4:]], rel=1e-5)
    a = torch.load(tmp_path / "full" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "resumed" / "last.pt", weights_only=True)["model"]
    for k in a:
        torch.testing.assert_close(b[k], a[k], rtol=1e-5, atol=1e-6, msg=k)


def test_replay_passes_reshuffle_the_streamed_epoch_and_resume_exactly(tmp_path, monkeypatch):
    # 48 clips, batch 16: 3 streamed steps then 3 replayed per epoch; stop inside the replay.
    common = ("dataset.epoch_size=48", "train.num_workers=2", "train.passes=2", "train.lr=0.01")
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_full"))
    assert T.main(tiny(tmp_path / "full", *common)) == 0
    full = debug_record(tmp_path / "dbg_full")["train"]
    assert len(full) == 12
    for e in range(2):
        steps = full[6 * e: 6 * e + 6]
        streamed = [i for s in steps[:3] for i in s["indices"]]
        replayed = [i for s in steps[3:] for i in s["indices"]]
        assert streamed == list(range(48 * e, 48 * e + 48))  # the epoch's fresh samples, in stream order
        assert sorted(replayed) == streamed and replayed != streamed  # each once more, reshuffled
    assert [i for s in full[3:6] for i in s["indices"]] != [i - 48 for s in full[9:12] for i in s["indices"]]

    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_part"))
    assert T.main(tiny(tmp_path / "part", *common) + ["--stop-after-steps", "4"]) == 0
    ck = torch.load(tmp_path / "part" / "last.pt", weights_only=True)
    assert (ck["epoch"], ck["step"], ck["sample_position"]) == (0, 4, 48)
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_resumed"))
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), f"train.out_dir={tmp_path / 'resumed'}"]) == 0
    resumed = debug_record(tmp_path / "dbg_resumed")["train"]
    # The store is rebuilt from the stream, so the replayed batches are the same clips in the same order.
    assert [s["indices"] for s in resumed] == [s["indices"] for s in full[4:]]
    assert [s["clip_sum"] for s in resumed] == [s["clip_sum"] for s in full[4:]]
    assert [s["loss"] for s in resumed] == pytest.approx([s["loss"] for s in full[4:]], rel=1e-5)


def test_replay_store_too_large_is_refused_before_training(tmp_path, capsys):
    code = T.main(tiny(tmp_path / "big", "train.passes=2", "dataset.epoch_size=300000"))
    assert code == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "train.passes=2" in err and "dataset.epoch_size" in err and "GiB" in err


def test_sigterm_finishes_the_step_and_writes_a_mid_epoch_checkpoint(tmp_path, monkeypatch):
    real_step = Trainer.step

    def step(self, x, y, *target):  # the signal arrives in the middle of the second step
        if self.pos.step == 1:
            os.kill(os.getpid(), signal.SIGTERM)
        real_step(self, x, y, *target)

    monkeypatch.setattr(Trainer, "step", step)
    before = signal.getsignal(signal.SIGTERM)
    assert T.main(tiny(tmp_path / "run", "dataset.epoch_size=64", "train.epochs=1")) == 128 + signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before  # handlers restored
    ck = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert (ck["epoch"], ck["step"], ck["sample_position"]) == (0, 2, 32)


def test_test_checkpoint_last_scores_the_last_epochs_model(tmp_path):
    out = tmp_path / "run"
    assert T.main(tiny(out, "train.test_size=16", "train.test_checkpoint=last")) == 0
    test = json.loads((out / "test_metrics.json").read_text())
    assert test["test_checkpoint"] == "last" and Path(test["checkpoint"]) == out / "last.pt"
    assert test["epoch"] == 1  # the second (last) of train.epochs=2
    # The confusion is last.pt's own on the first 16 test clips, counted here from its predictions.
    ck = load_detector(out / "last.pt", device="cpu")
    ds = ThermalSynthDataset(ck.config, split="test", num_samples=16)
    confusion = [[0, 0], [0, 0]]
    with torch.no_grad():
        for i in range(16):
            x, y = ds.sample(i)
            confusion[int(y)][int(ck.model(x[None]).argmax(1))] += 1
    assert test["metrics"]["confusion_matrix"] == confusion
    with pytest.raises(ConfigError, match="test_checkpoint"):
        load_config(None, ["train.test_checkpoint=first"])


def test_ddp_two_processes_on_gloo(tmp_path):
    out, dbg = tmp_path / "ddp", tmp_path / "dbg"
    env = {**os.environ, DEBUG_ENV: str(dbg), "PYTHONPATH": os.pathsep.join([str(TESTS), str(REPO)]),
           "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           str(REPO / "train.py"), *tiny(out, "dataset.epoch_size=64", "train.batch_size=8", "train.epochs=1",
                                         "train.val_size=16", "train.test_size=16",
                                         "eval.batch_size=8")]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    ck = torch.load(out / "last.pt", weights_only=True)
    assert ck["world_size"] == 2 and ck["epoch"] == 1 and len(ck["rng"]) == 2
    assert (out / "best.pt").is_file() and (out / "test_metrics.json").is_file()
    assert json.loads((out / "test_metrics.json").read_text())["metrics"]["n"] == 16
    ranks = [debug_record(dbg, r) for r in (0, 1)]
    seen = [[i for s in rec["train"] for i in s["indices"]] for rec in ranks]
    assert len(seen[0]) == len(seen[1]) == 32  # 4 steps of 8 on each rank
    assert not set(seen[0]) & set(seen[1])
    assert sorted(seen[0] + seen[1]) == list(range(64))
    val = [set(rec["val"]) for rec in ranks]
    assert not val[0] & val[1] and val[0] | val[1] == set(range(16))
    assert r.stdout.count("train:\n") == 1  # only rank 0 prints the config


# --------------------------------------------------------------------------- inputs that cannot work


@pytest.mark.parametrize("override,names", [
    ("train.model=no_such_model", ["train.model", "no_such_model"]),
    ("train.model=no_such_pkg.factory", ["train.model", "no_such_pkg"]),
    ("train.weights={missing}", ["train.weights", "missing.pt"]),
    ("background.source=folder background.path={empty}", ["background.path", "empty_bg"]),
    ("train.device=cuda:7", ["train.device"]),
])
def test_bad_input_exits_2_before_training(tmp_path, capsys, override, names):
    (tmp_path / "empty_bg").mkdir()
    extra = override.format(missing=tmp_path / "missing.pt", empty=tmp_path / "empty_bg").split()
    assert T.main(tiny(tmp_path / "run", *extra)) == 2
    printed, err = capsys.readouterr()
    err = err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("train.py: error:"), err
    assert printed == ""  # checked before the resolved config is printed
    for name in names:
        assert name in err
    assert not (tmp_path / "run" / "last.pt").exists()


def test_cli_exit_code_and_message(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), str(REPO)])}
    for args, name in ((tiny(tmp_path / "run", "train.model=no_such_model"), "train.model"),
                       (["--config", str(tmp_path / "nope.yaml")], "nope.yaml"),
                       (["train.lr=-1"], "train.lr"),
                       (["--resume", str(tmp_path / "nope.pt")], "nope.pt")):
        r = subprocess.run([sys.executable, str(REPO / "train.py"), *args], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (args, r.stderr)
        assert name in r.stderr.strip().splitlines()[-1]
        assert r.stdout == ""  # the error comes before any config is printed


@pytest.mark.parametrize("module,usage", [("thermalsynth_torch.train", "usage: train.py"),
                                          ("thermalsynth_torch.evaluate", "usage: evaluate.py")])
def test_python_m_entry_points_print_usage(tmp_path, module, usage):
    r = subprocess.run([sys.executable, "-m", module, "--help"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(usage) and "--help" in r.stdout


def test_resume_refuses_a_changed_batch_size(tmp_path, capsys):
    ck = tmp_path / "last.pt"
    torch.save(checkpoint_dict("last", tiny_net(2, 3), TINY_NET, 2, 3, load_config()), ck)
    assert T.main(["--resume", str(ck), "train.batch_size=8"]) == 2
    assert "train.batch_size" in capsys.readouterr().err
    torch.save(checkpoint_dict("best", tiny_net(2, 3), TINY_NET, 2, 3, load_config()), ck)
    assert T.main(["--resume", str(ck)]) == 2
    assert "resume from last.pt" in capsys.readouterr().err


def test_resume_refuses_a_changed_eval_threshold(tmp_path, capsys):
    # the threshold decides the validation accuracy that picks best.pt: a resumed run must keep it
    ck = tmp_path / "last.pt"
    torch.save(checkpoint_dict("last", tiny_net(2, 3), TINY_NET, 2, 3, load_config()), ck)
    assert T.main(["--resume", str(ck), "eval.threshold=0.3"]) == 2
    assert "eval.threshold" in capsys.readouterr().err


def test_a_run_validates_and_tests_at_the_eval_threshold(tmp_path):
    # eval.threshold 0: every clip at or above it, so the run's validation and test split call every clip a fall
    out = tmp_path / "run"
    assert T.main(tiny(out, "eval.threshold=0.0", "train.epochs=1", "train.test_size=16")) == 0
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    epochs = [r for r in log if "val_acc" in r]
    assert epochs and all(r["val_sensitivity"] == 1.0 and r["val_specificity"] == 0.0 for r in epochs), epochs
    test = json.loads((out / "test_metrics.json").read_text())
    m = test["metrics"]
    assert test["threshold"] == 0.0 and m["tn"] == 0 and m["fn"] == 0 and m["tp"] + m["fp"] == 16, m
    assert m["threshold"] == 0.0  # the metrics say the threshold they were decided at, as evaluate.py's do


def test_an_out_dir_that_is_a_file_is_one_error_line(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("not a folder")
    assert T.main(tiny(f)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("train.py: error: train.out_dir: ") and str(f) in err[0], err


def test_resume_sees_the_moved_small_cnn_as_the_same_model(tmp_path):
    # A checkpoint of configs/quick.yaml from before small_cnn moved to models.py names the old path.
    old = load_config(REPO / "configs" / "quick.yaml", ["train.model=thermalsynth_torch.train:small_cnn"])
    ck = tmp_path / "last.pt"
    torch.save(checkpoint_dict("last", nn.Linear(1, 1), old.train.model, 2, 3, old), ck)
    # (quick.yaml names another model now; the new path of the same one is given as an override)
    cfg, _ = T.resolve_config(T.parse_args(["--resume", str(ck), "--config", str(REPO / "configs" / "quick.yaml"),
                                            "train.model=thermalsynth_torch.models:small_cnn"]))
    assert cfg.train.model == "thermalsynth_torch.models:small_cnn"
    with pytest.raises(T.SetupError, match="train.model"):
        T.resolve_config(T.parse_args(["--resume", str(ck), "train.model=resnet18"]))


def test_a_still_too_bright_for_the_contrast_rule_skips_the_real_scoring(tmp_path, monkeypatch):
    # A real still is never redrawn, so with dataset.min_visible_contrast a bright one can make every fall
    # too faint to count: the real-background scoring gives up (FallNotVisibleError, raised where it would be,
    # inside evaluate_real_backgrounds) and says so in one line instead of failing the finished run.
    import types

    from thermalsynth_torch import realeval
    from thermalsynth_torch.sample import FallNotVisibleError
    from thermalsynth_torch.trainer import Trainer

    def too_faint(*_a, **_k):
        raise FallNotVisibleError("no fall showing dataset.min_visible_contrast = 16.0 levels after 200 draws")

    monkeypatch.setattr(realeval, "evaluate_real_backgrounds", too_faint)
    said: list[str] = []
    cfg = load_config(None)
    fake = types.SimpleNamespace(log=types.SimpleNamespace(say=said.append), cfg=cfg, tc=cfg.train, model=None,
                                 d=types.SimpleNamespace(device="cpu"))
    assert Trainer.real_background_test(fake, str(tmp_path)) is None
    assert len(said) == 1 and "min_visible_contrast" in said[0] and "skipped" in said[0]


class _FixedLogits(torch.nn.Module):
    """Returns the logits of the clip index held in each clip's first pixel."""

    def __init__(self, logits: torch.Tensor) -> None:
        super().__init__()
        self.logits = logits

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.logits[(x[:, 0, 0, 0] * 255).round().long()]


class _Clips:
    """The duck type trainer.evaluate reads: clips whose first pixel is their index."""

    def __init__(self, labels: list[int]) -> None:
        self.num_samples, self.batch_size = len(labels), 4
        self.x = torch.zeros(len(labels), 3, 8, 8, dtype=torch.uint8)
        self.x[:, 0, 0, 0] = torch.arange(len(labels), dtype=torch.uint8)
        self.y = torch.tensor(labels)

    def batches(self):
        yield self.x, self.y, torch.arange(self.num_samples)


def test_evaluate_decides_at_the_eval_threshold_like_evaluate_py():
    from thermalsynth_torch import trainer as T_trainer
    from thermalsynth_torch.distributed import Dist
    from thermalsynth_torch.metrics import confusion_matrix, predict

    # fall probabilities 0.1, 0.3, 0.5, 0.7, 0.9 (logits [0, log(p / (1 - p))]), labels by hand
    p = torch.tensor([0.1, 0.3, 0.5, 0.7, 0.9], dtype=torch.float64)
    logits = torch.stack([torch.zeros(5, dtype=torch.float64), torch.log(p / (1 - p))], 1).float()
    labels = [0, 1, 1, 0, 1]
    d = Dist(0, 1, 0, torch.device("cpu"))
    for thr, want in [(0.25, [[1, 1], [0, 3]]), (0.6, [[1, 1], [2, 1]]), (0.95, [[2, 0], [3, 0]])]:
        m = T_trainer.evaluate(_FixedLogits(logits), _Clips(labels), d, amp=False, channels_last=False,
                               threshold=thr)
        assert m.confusion == want, thr
        # the same decisions as evaluate.py's rule (metrics.predict over the softmax fall probability)
        assert m.confusion == confusion_matrix(labels, predict(p.numpy(), thr)).tolist()
    # 0.5 itself: a tie at exactly 0.5 is a fall (>=), where argmax would have said no fall
    m = T_trainer.evaluate(_FixedLogits(logits), _Clips(labels), d, amp=False, channels_last=False)
    assert m.confusion == [[1, 1], [1, 2]]


@pytest.mark.parametrize("script,usage", [("thermalsynth-train", "usage: thermalsynth-train"),
                                          ("thermalsynth-evaluate", "usage: thermalsynth-evaluate"),
                                          ("thermalsynth-preview", "usage: thermalsynth-preview")])
def test_console_scripts_name_themselves(tmp_path, script, usage):
    # the installed console scripts (pip install of this project) print their own names, not train.py's
    exe = Path(sys.executable).parent / script
    if not exe.is_file():
        pytest.skip(f"{script} is not installed beside {sys.executable}")
    r = subprocess.run([str(exe), "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(usage), r.stdout[:200]
    if script == "thermalsynth-train":
        r = subprocess.run([str(exe), "train.lr=-1"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("thermalsynth-train: error:")
