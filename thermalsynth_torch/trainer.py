"""The training run (paper 3.5, 4.3): SGD or AdamW on clips streamed from
:class:`ThermalSynthDataset`, best-validation model kept, a synthetic test
split evaluated at the end, exact resume, DDP.

Stream. Epoch ``e`` reads the training indices ``[e * N, (e + 1) * N)``
(``N = dataset.epoch_size``) in blocks of ``train.batch_size``, sharded over
``W`` loader workers and ``R`` ranks by :func:`~thermalsynth_torch.dataset.shard_blocks`.
Every rank runs the same number of steps per epoch (:func:`steps_per_epoch`,
the smallest rank's count), so DDP never waits on a rank that ran out. The
dataset's ``start_batch`` restarts a rank's sequence at any batch ``k``: that
is how ``--resume`` continues mid-epoch exactly.

Files (rank 0 only) in ``train.out_dir``: ``last.pt`` (every epoch, and when
stopped early), ``best.pt`` (best validation accuracy; ``train.test_checkpoint`` says
which of the two the test scores; both in the format of
:mod:`~thermalsynth_torch.checkpoint`), ``log.jsonl`` (one line per epoch),
``test_metrics.json`` (the layout of :func:`~thermalsynth_torch.metrics.metrics_from_confusion`
under ``metrics``; with ``eval.real_backgrounds`` the report of
:func:`~thermalsynth_torch.realeval.evaluate_real_backgrounds` under
``real_backgrounds``), and TensorBoard events under ``tb/`` when
``torch.utils.tensorboard`` imports.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import queue
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader, get_worker_info

from .augment import PhotometricJitter
from .checkpoint import atomic_save, atomic_write_text, checkpoint_dict, read_checkpoint, rng_state, set_rng_state
from .config import Config, ConfigError
from .dataset import ThermalSynthDataset, shard_blocks
from .distributed import Dist, SetupError, one_line
from .fall_map import FallMapHead, WithFallMap, fall_map_loss, fall_map_targets
from .metrics import CM_LAYOUT, Metrics, nan_to_none
from .models import FallDetector, build_model

EXIT_OK, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 2, 130
#: Validation sets (per rank) up to this many bytes of uint8 clips are generated
#: once and kept in memory; larger ones are regenerated for every evaluation.
VAL_IN_MEMORY_MAX_BYTES = int(os.environ.get("THERMALSYNTH_VAL_IN_MEMORY_MAX_BYTES", 1 << 30))
REPLAY_MAX_BYTES = 16 << 30
"""Largest per-rank store of an epoch's clips for ``train.passes`` > 1."""
#: When set to a folder, every rank writes ``rank<r>.json`` there: the sample
#: indices (and a checksum of the clips) of each training step and of the
#: validation set. For tests and debugging of the stream.
DEBUG_ENV = "THERMALSYNTH_TRAIN_DEBUG"


# --------------------------------------------------------------------------- the stream


def steps_per_epoch(n_samples: int, block: int, world: int, n_workers: int) -> int:
    """Steps every rank runs per epoch: the smallest rank's batch count (DDP
    needs the same number of steps on every rank; the rest is dropped). A
    rank's batches are the blocks that :func:`shard_blocks` gives its
    ``n_workers`` workers (a short last block is a batch too)."""
    n_blocks = -(-n_samples // block)
    return min(sum(sum(1 for _ in shard_blocks(n_blocks, r, world, w, n_workers)) for w in range(n_workers))
               for r in range(world))


def shards_per_rank(cfg: Config) -> int:
    """Loader workers of a rank, each a shard of the stream (the loading
    process itself when ``train.num_workers`` is 0)."""
    return max(cfg.train.num_workers, 1)


class ClipStream(ThermalSynthDataset):
    """:class:`ThermalSynthDataset` that yields ``(clip, label, index)``, its
    rank given explicitly (not read from the environment), so that a stream
    can also be a whole split on one rank. ``block`` is the loader's batch
    size; ``start_batch`` restarts the rank's batch sequence (mid-epoch resume).
    With ``fall_map`` it yields ``(clip, label, index, fall_map)``
    (``train.fall_map_weight``; :mod:`~thermalsynth_torch.fall_map`): the
    fall map, or a list of scene-map classes (``train.fall_map_classes``)
    for those channels of the scene map.
    """

    def __init__(self, config: Config, split: str, num_samples: int, block: int, rank: int = 0, world: int = 1,
                 epoch: int = 0, start_batch: int = 0, fall_map: bool | Sequence[str] = False) -> None:
        super().__init__(config, split=split, num_samples=num_samples, block=block, epoch=epoch,
                         start_batch=start_batch, rank=rank, world=world, return_fall_map=fall_map)

    def __iter__(self):
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        stream = self.generate(self.indices(wid, nw))
        while True:
            # In the training process (num_workers 0) one thread while generating: the
            # per-sample ops are too small to gain from a second (35 ms either way on the
            # 2-core dev machine), and on shared cores OpenMP's spinning made them 5x slower.
            with torch_threads(1) if info is None else contextlib.nullcontext():
                item = next(stream, None)
            if item is None:
                return
            i, (clip, label, *fall_map) = item
            yield clip, label, torch.tensor(i, dtype=torch.int64), *fall_map


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block with ``n`` intra-op threads, restoring the count after."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def training_threads(tc, device: torch.device, cores: int | None = None, local_world: int | None = None) -> int | None:
    """Intra-op threads for the training process (``train.torch_threads``);
    None: leave torch's default (``auto`` on CUDA).

    ``auto`` on a CPU: the cores this process may use (``cores``, by default
    its CPU affinity), shared among the ``local_world`` ranks of the node
    (``LOCAL_WORLD_SIZE`` under torchrun), less ``train.num_workers``, at
    least 1. Each worker runs one thread, and a step whose threads outnumber
    the free cores waits, region by region, for the thread a worker has
    descheduled: with two workers on two cores the small CNN's step took
    1.4x as long with two threads as with one, 2.0x in channels_last
    (``benchmarks/train_step.py --load-workers 2``).
    """
    if tc.torch_threads != "auto":
        return int(tc.torch_threads)
    if device.type != "cpu":
        return None
    if cores is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if local_world is None:
        local_world = int(os.environ.get("LOCAL_WORLD_SIZE", "1"))
    return max(1, cores // max(local_world, 1) - tc.num_workers)


def make_loader(stream: ClipStream, cfg: Config, device: torch.device) -> DataLoader:
    """A DataLoader over ``stream`` with ``train.num_workers`` workers.

    The loader gets its own generator: otherwise every ``iter(loader)`` draws a
    worker seed from the global torch RNG and shifts the dropout masks, and a
    resumed run would no longer match the uninterrupted one.
    """
    nw = cfg.train.num_workers
    return DataLoader(stream, batch_size=stream.block, num_workers=nw, pin_memory=device.type == "cuda",
                      generator=torch.Generator().manual_seed(cfg.seed),
                      multiprocessing_context="fork" if nw > 0 else None)


class FreshBatches:
    """The loader's batches, fetched ahead by a background thread so that the
    training loop can ask whether the next one has arrived without waiting
    for it (``train.passes: auto``). At most ``depth`` batches wait in the
    queue (the loader's own prefetch comes on top); :meth:`close` stops the
    thread and closes the batch iterator, which shuts its workers down."""

    _END = object()

    def __init__(self, batches: Iterator, depth: int = 2) -> None:
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._batches = batches
        self._thread = threading.Thread(target=self._fill, name="thermalsynth-fresh-batches", daemon=True)
        self._thread.start()

    def _fill(self) -> None:
        try:
            for b in self._batches:
                if not self._put(b):
                    return
            self._put(self._END)
        except BaseException as e:  # the loader's error reaches the training loop, which re-raises it
            self._put(e)
        finally:
            close = getattr(self._batches, "close", None)
            if close is not None:
                close()

    def _put(self, item: Any) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def get(self, block: bool):
        """The next batch; None when ``block`` is False and none has arrived;
        StopIteration at the end of the stream; the loader's exception, raised."""
        try:
            item = self._q.get(block=block)
        except queue.Empty:
            return None
        if item is self._END:
            raise StopIteration
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=120.0)


class InlineBatches:
    """:class:`FreshBatches`' interface over batches made in the calling
    thread (no loader workers): every ``get`` waits for the next one."""

    def __init__(self, batches: Iterator) -> None:
        self._batches = batches

    def get(self, block: bool):
        return next(self._batches)

    def close(self) -> None:
        close = getattr(self._batches, "close", None)
        if close is not None:
            close()


class ReplayStore:
    """An epoch's clips in 8-bit levels for ``train.passes: auto``, and the
    batches replayed from them: replay walks the store in rounds, each a
    fresh permutation (drawn from ``generator``) of the clips stored when it
    began; clips that arrive meanwhile join the next round. So every clip is
    replayed about equally often, however late in the epoch it came."""

    def __init__(self, capacity: int, generator: torch.Generator) -> None:
        self.capacity, self.gen = capacity, generator
        self.x: Tensor | None = None
        self.y = torch.empty(capacity, dtype=torch.int64)
        self.idx = torch.empty(capacity, dtype=torch.int64)
        self.target: Tensor | None = None
        self.n = 0
        self._order = torch.empty(0, dtype=torch.int64)

    def __len__(self) -> int:
        return self.n

    def add(self, x: Tensor, y: Tensor, idx: Tensor, target: Tensor | None = None) -> None:
        """Keep a batch: ``x`` uint8 (B, T, H, W), labels and sample indices (B,),
        and the fall-map targets (B, C, h, w) in {0, 1} where the run has them
        (kept as bool: on the head's grid, a few hundred bytes a clip)."""
        b = len(y)
        if self.n + b > self.capacity:
            raise RuntimeError(f"replay store: {self.n} + {b} clips exceed its capacity of {self.capacity}")
        if self.x is None:
            self.x = torch.empty((self.capacity, *x.shape[1:]), dtype=torch.uint8)
        if self.n > 0 and (target is None) != (self.target is None):
            raise RuntimeError("replay store: every batch or none must come with fall-map targets")
        if target is not None and self.target is None:
            self.target = torch.zeros((self.capacity, *target.shape[1:]), dtype=torch.bool)
        self.x[self.n:self.n + b] = x
        self.y[self.n:self.n + b] = y
        self.idx[self.n:self.n + b] = idx
        if target is not None:
            self.target[self.n:self.n + b] = target.cpu() > 0.5
        self.n += b

    def batch(self, size: int) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """``size`` stored clips (uint8), labels, indices and fall-map targets
        (float32, None without); the next of the current round."""
        if self.n == 0:
            raise RuntimeError("replay store: empty")
        while len(self._order) < size:
            self._order = torch.cat([self._order, torch.randperm(self.n, generator=self.gen)])
        take, self._order = self._order[:size], self._order[size:]
        target = None if self.target is None else self.target[take].to(torch.float32)
        return self.x[take], self.y[take], self.idx[take], target


# --------------------------------------------------------------------------- optimiser


def seeded_generator(*entropy: int) -> torch.Generator:
    """A torch generator seeded with 64 bits of ``numpy.random.SeedSequence(entropy)``: the
    trainer's draws as a pure function of (seed, epoch, rank, ...), whatever the timing."""
    s = np.random.SeedSequence(list(entropy)).generate_state(2)
    return torch.Generator().manual_seed(int(s[0]) << 32 | int(s[1]))


def make_optimizer(model: nn.Module, tc) -> torch.optim.Optimizer:
    """``train.optimizer``: SGD with momentum (the paper's) or AdamW."""
    if tc.optimizer == "adamw":
        return torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    return torch.optim.SGD(model.parameters(), lr=tc.lr, momentum=tc.momentum, weight_decay=tc.weight_decay)


ONECYCLE_DIV, ONECYCLE_FINAL_DIV = 25.0, 1e4
"""OneCycleLR's defaults: start at lr / 25, end at lr / 25 / 1e4."""


def learning_rate(tc, step: int, total_steps: int) -> float:
    """Learning rate of optimiser step ``step`` (0-based) of ``total_steps``.

    ``constant``: ``train.lr``. ``onecycle``: cosine from ``lr / 25`` up to
    ``lr`` over the first ``warmup_fraction`` of the steps, then cosine down to
    ``lr / 25 / 1e4`` at the last step; the same values as
    ``torch.optim.lr_scheduler.OneCycleLR(max_lr=lr, total_steps=total_steps,
    pct_start=warmup_fraction)`` (tests compare them).
    """
    if tc.lr_schedule == "constant":
        return tc.lr
    start = tc.lr / ONECYCLE_DIV
    end = start / ONECYCLE_FINAL_DIV
    up_end = float(tc.warmup_fraction * total_steps) - 1.0
    down_end = float(total_steps - 1)

    def cos(a: float, b: float, frac: float) -> float:
        return b + (a - b) / 2.0 * (math.cos(math.pi * min(max(frac, 0.0), 1.0)) + 1.0)

    if step <= up_end:
        return cos(start, tc.lr, step / up_end if up_end > 0 else 1.0)
    return cos(tc.lr, end, (step - up_end) / (down_end - up_end) if down_end > up_end else 1.0)


# --------------------------------------------------------------------------- checks before training


def check_model(cfg: Config, load_weights: bool = True) -> FallDetector:
    """Build the model of ``train.model`` (and ``train.weights``) or fail clearly."""
    tc = cfg.train
    weights = tc.weights if load_weights else None
    if weights is not None and not Path(weights).is_file():
        raise SetupError(f"train.weights: file {weights!r} does not exist")
    try:
        return build_model(tc.model, tc.num_classes, cfg.clip.n_frames, weights)
    except FileNotFoundError as e:
        raise SetupError(f"train.weights: {e}") from None
    except ValueError as e:
        key = "train.weights" if "weights" in str(e) and weights else "train.model"
        raise SetupError(f"{key}: {one_line(e)}") from None
    except Exception as e:  # a user factory may fail in any way; name the key
        raise SetupError(f"train.model: {tc.model!r} failed to build: {type(e).__name__}: {one_line(e)}") from None


def check_data(cfg: Config) -> None:
    """Render one sample up front, so that a scene that cannot produce a clip
    fails now, in one line, and not in a loader worker after minutes of work.
    (A missing or empty ``background.path`` is the Dataset constructor's
    ``backgrounds.check_source`` error, a ``ConfigError`` naming the key.)"""
    try:
        ds = ThermalSynthDataset(cfg, split="val", num_samples=1)
        with torch_threads(1):
            clip, _ = ds.sample(0)
    except ConfigError as e:
        raise SetupError(one_line(e)) from None
    except Exception as e:
        raise SetupError(f"dataset: cannot render a sample: {type(e).__name__}: {one_line(e)}") from None
    want = (cfg.clip.n_frames, cfg.warp.height, cfg.warp.width)
    if tuple(clip.shape) != want:  # pragma: no cover - the dataset's contract
        raise SetupError(f"dataset: sample shape {tuple(clip.shape)} is not {want}")


def prepare_run(cfg: Config, d: Dist, load_weights: bool = True) -> FallDetector:
    """Seed, build the model and (rank 0) check the data source.
    ``load_weights`` False: a resumed run takes its weights from the checkpoint."""
    if cfg.train.passes == "auto" or cfg.train.passes > 1:
        per_rank = math.ceil(cfg.dataset.epoch_size / d.world) * cfg.clip.n_frames * cfg.warp.height * cfg.warp.width
        if per_rank > REPLAY_MAX_BYTES:
            raise SetupError(f"train.passes={cfg.train.passes}: an epoch of dataset.epoch_size="
                             f"{cfg.dataset.epoch_size} clips needs {per_rank / 2**30:.1f} GiB per process to "
                             f"replay (at most {REPLAY_MAX_BYTES / 2**30:.0f}); lower dataset.epoch_size")
    torch.manual_seed(cfg.seed)  # identical initial weights on every rank (DDP also broadcasts rank 0's)
    model = check_model(cfg, load_weights)
    torch.manual_seed(cfg.seed * 1000 + d.rank + 1)  # but dropout masks differ per rank
    if d.main:
        check_data(cfg)  # one sample is enough: every rank reads the same config and files
    return model


# --------------------------------------------------------------------------- evaluation


def to_uint8(x: Tensor) -> Tensor:
    """Clips in [0, 1] to 8-bit levels (how validation clips are stored)."""
    return (x * 255.0).round_().clamp_(0, 255).to(torch.uint8)


class EvalSet:
    """A fixed synthetic split seen by this rank: the rank's share of
    ``num_samples`` indices of ``split``. Kept in memory as uint8 when small
    enough (:data:`VAL_IN_MEMORY_MAX_BYTES`), else regenerated on every pass.
    Either way the model sees the same 8-bit-quantised clips."""

    def __init__(self, cfg: Config, split: str, num_samples: int, d: Dist, batch_size: int,
                 keep: bool | None = None) -> None:
        """``keep``: hold the clips in memory (None: when they fit in
        :data:`VAL_IN_MEMORY_MAX_BYTES`; False for a set read once)."""
        self.cfg, self.split, self.num_samples, self.d, self.batch_size = cfg, split, num_samples, d, batch_size
        per_rank = math.ceil(num_samples / d.world)
        self.nbytes = per_rank * cfg.clip.n_frames * cfg.warp.height * cfg.warp.width
        self.in_memory = self.nbytes <= VAL_IN_MEMORY_MAX_BYTES if keep is None else keep
        self._cache: list[tuple[Tensor, Tensor, Tensor]] | None = None

    def _stream(self) -> Iterator[tuple[Tensor, Tensor, Tensor]]:
        s = ClipStream(self.cfg, self.split, self.num_samples, self.batch_size, self.d.rank, self.d.world)
        for x, y, i in make_loader(s, self.cfg, self.d.device):
            yield to_uint8(x), y, i

    def generate(self, desc: str | None = None) -> None:
        """Render the in-memory copy now (a no-op for a regenerated set)."""
        if self.in_memory and self._cache is None:
            bar = progress(total=self.num_samples, desc=desc or f"{self.split} set", main=self.d.main)
            self._cache = []
            for b in self._stream():
                self._cache.append(b)
                bar.update(len(b[0]) * self.d.world)
            bar.close()

    def batches(self) -> Iterator[tuple[Tensor, Tensor, Tensor]]:
        """``(clips uint8, labels, indices)`` batches of this rank's share."""
        if self.in_memory:
            self.generate()
            yield from self._cache  # type: ignore[misc]
        else:
            yield from self._stream()

    def indices(self) -> list[int]:
        return [int(i) for _, _, b in (self._cache or []) for i in b]


@torch.no_grad()
def evaluate(model: nn.Module, data: EvalSet, d: Dist, amp: bool, channels_last: bool,
             desc: str = "val", threshold: float = 0.5) -> Metrics:
    """Loss and confusion matrix of ``model`` on ``data``, summed over ranks.

    A two-class model predicts a fall where ``softmax(logits)[:, 1] >=
    threshold`` (in [0, 1]; config ``eval.threshold``; compared in float64),
    the rule of ``evaluate.py`` and of the real-background report (which
    score float clips in float32, where these are the 8-bit clips, under
    autocast with ``train.amp``); a model of more classes, the argmax. The
    validation accuracy it gives picks ``best.pt`` (``--resume`` keeps
    ``eval.threshold``). The training accuracy of the epoch line stays the
    argmax's."""
    was_training = model.training
    model.eval()
    k = model.num_classes if isinstance(model, FallDetector) else 2
    cm = torch.zeros(k, k, dtype=torch.int64)
    loss_sum = torch.zeros((), dtype=torch.float64)
    bar = progress(total=data.num_samples, desc=desc, main=d.main)
    for xb, yb, _ in data.batches():
        for x8, y in zip(xb.split(data.batch_size), yb.split(data.batch_size), strict=True):
            x = prepare(x8.to(d.device, non_blocking=True).float().div_(255.0), channels_last)
            y = y.to(d.device)
            with autocast(d.device, amp):
                logits = model(x)
            loss_sum += nn.functional.cross_entropy(logits.float(), y, reduction="sum").item()
            pred = ((torch.softmax(logits.float(), dim=1)[:, 1].double() >= threshold).long() if k == 2
                    else logits.argmax(1))
            cm += torch.bincount(y.cpu() * k + pred.cpu(), minlength=k * k).view(k, k)
        bar.update(len(xb) * d.world)
    bar.close()
    model.train(was_training)
    cm, loss_sum = d.sum(cm), d.sum(loss_sum)
    n = int(cm.sum())
    return Metrics(loss=float(loss_sum) / max(n, 1), confusion=cm.tolist(), threshold=threshold if k == 2 else None)


# --------------------------------------------------------------------------- helpers


AMP_DTYPES = {"cuda": torch.float16, "cpu": torch.bfloat16}
"""``train.amp``'s autocast type per device: float16 with loss scaling on CUDA;
bfloat16 on CPU (same exponent range as float32, so no scaling; 1.5x the
small CNN's training steps per second on the 2-core development machine)."""


def autocast(device: torch.device, amp: bool):
    """Autocast to :data:`AMP_DTYPES` when ``train.amp``; a no-op otherwise."""
    if amp and device.type in AMP_DTYPES:
        return torch.autocast(device.type, dtype=AMP_DTYPES[device.type])
    return contextlib.nullcontext()


def prepare(x: Tensor, channels_last: bool) -> Tensor:
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x


def progress(total: int, desc: str, main: bool, initial: int = 0):
    """A tqdm bar in samples (its rate is samples/s) on rank 0; silent elsewhere."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="sample", unit_scale=False, dynamic_ncols=True,
                disable=not main, leave=False, file=sys.stderr, mininterval=1.0)


EARLIER_RUN_FILES = ("log.jsonl", "best.pt", "last.pt", "test_metrics.json")
EARLIER_RUN_DIRS = ("tb", "eval")
"""What a training run leaves in ``train.out_dir`` besides ``config.yaml``
(``tb``: TensorBoard scalars; ``eval``: ``evaluate.py``'s default output for
these checkpoints)."""


def clear_earlier_run(out_dir: Path) -> list[str]:
    """Remove an earlier run's outputs from ``out_dir`` before a fresh run (not
    ``--resume``) writes there; returns what was removed. Kept, the new run's
    ``log.jsonl`` would continue the earlier one's, and its ``best.pt``, test
    metrics and evaluations would stand beside the new model as if they were its."""
    gone = []
    for n in EARLIER_RUN_FILES:
        if (out_dir / n).is_file():
            (out_dir / n).unlink()
            gone.append(n)
    for n in EARLIER_RUN_DIRS:
        if (out_dir / n).is_dir():
            shutil.rmtree(out_dir / n)
            gone.append(f"{n}/")
    return gone


class RunLog:
    """``log.jsonl`` lines, TensorBoard scalars (when it imports) and console
    lines; everything is a no-op off rank 0."""

    def __init__(self, out_dir: Path, main: bool) -> None:
        self.main, self.path, self.tb = main, out_dir / "log.jsonl", None
        if not main:
            return
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SetupError(f"train.out_dir: {out_dir}: cannot create the output folder ({e.strerror})") from None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(out_dir / "tb"))
        except Exception:  # tensorboard is optional
            self.tb = None

    def epoch(self, rec: dict) -> None:
        if not self.main:
            return
        with self.path.open("a") as f:
            f.write(json.dumps(rec) + "\n")
        if self.tb is not None:
            for k, v in rec.items():
                if isinstance(v, (int, float)) and k != "epoch":
                    self.tb.add_scalar(k, v, rec["epoch"])
            self.tb.flush()
        self.say(f"epoch {rec['epoch']}: train loss {rec['train_loss']:.4f} acc {rec['train_acc']:.4f} | "
                 f"val loss {rec['val_loss']:.4f} acc {rec['val_acc']:.4f} | {rec['samples_per_s']:.1f} samples/s, "
                 f"{rec['seconds']:.0f} s (waiting for data {rec['data_wait_s']:.0f} s; training step alone "
                 f"{rec['step_samples_per_s']:.0f} samples/s; {rec['fresh_steps']} fresh steps, "
                 f"{rec['replayed_steps']} replayed)")

    def say(self, text: str) -> None:
        if self.main:
            print(text, flush=True)

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


# --------------------------------------------------------------------------- the trainer


@dataclasses.dataclass
class Position:
    """Where the training stream stands: ``step`` batches of ``epoch`` are done."""

    epoch: int = 0
    step: int = 0
    global_step: int = 0
    # Running sums of the epoch in progress (so that a resumed epoch logs the whole epoch).
    loss_sum: float = 0.0
    correct: int = 0
    seen: int = 0
    seconds: float = 0.0
    data_wait_s: float = 0.0
    # passes: auto: fresh batches trained on so far in the epoch, and replayed steps (step = fresh + replayed).
    fresh: int = 0
    replayed: int = 0


class Trainer:
    """One training run (or its continuation) on this rank."""

    def __init__(self, cfg: Config, d: Dist, model: FallDetector, resume: dict | None = None,
                 stop_after_steps: int | None = None, resume_path: str | None = None) -> None:
        tc = cfg.train
        self.cfg, self.d, self.tc = cfg, d, tc
        self.out = Path(tc.out_dir)
        self.amp = tc.amp and d.device.type in AMP_DTYPES
        self.model = model.to(d.device)
        if tc.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        # What the optimiser steps: the detector, with the fall-map head where train.fall_map_weight > 0
        # (training only: checkpoints keep the detector as its own model, and the head beside it).
        self.fall_map_head: FallMapHead | None = None
        trained: nn.Module = self.model
        if tc.fall_map_weight > 0:
            self.fall_map_head = FallMapHead(self.model, tc.fall_map_layer,
                                             (cfg.clip.n_frames, cfg.warp.height, cfg.warp.width),
                                             maps=len(tc.fall_map_classes)).to(d.device)
            trained = WithFallMap(self.model, self.fall_map_head)
        self.opt = make_optimizer(trained, tc)
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp and d.device.type == "cuda")
        self.jitter = PhotometricJitter.from_config(tc)
        # One epoch: ``passes`` passes over the stream's batches, the first streamed, the rest replayed.
        self.pass_steps = steps_per_epoch(cfg.dataset.epoch_size, tc.batch_size, d.world, shards_per_rank(cfg))
        # passes: auto: an epoch is its pass_steps fresh batches plus however many replayed steps fit
        # while they arrive; self.steps and the learning-rate schedule count the fresh ones.
        self.auto = tc.passes == "auto"
        self.steps = self.pass_steps * (1 if self.auto else tc.passes)
        self.total_steps = self.steps * tc.epochs
        self.pos = Position()
        self.best_val_acc, self.best_epoch = -1.0, -1
        self.stop_after_steps = stop_after_steps
        self.run_steps = 0  # steps done by this process (for --stop-after-steps)
        self.signal = 0  # a stop signal received during the epoch (single process)
        self._sums = torch.zeros(3, dtype=torch.float64, device=d.device)  # loss sum, correct, samples
        self.cleared = clear_earlier_run(self.out) if resume is None and d.main else []
        self.log = RunLog(self.out, d.main)
        self.debug: dict | None = {"rank": d.rank, "world": d.world, "train": []} \
            if os.environ.get(DEBUG_ENV) else None
        if resume is not None:
            self._restore(resume)
            if d.main and resume_path is not None:
                self._carry_best(Path(resume_path).parent)
        self.net: nn.Module = trained
        if d.on:
            self.net = nn.parallel.DistributedDataParallel(
                trained, device_ids=[d.device.index] if d.device.type == "cuda" else None)
        self.val = EvalSet(cfg, "val", tc.val_size, d, cfg.eval.batch_size)

    # ------------------------------------------------------------------ state

    def _restore(self, ck: dict) -> None:
        tc, d = self.tc, self.d
        # One rank reads its batches in the same order for any worker count; under DDP the order
        # depends on it, so a mid-epoch resume needs the same world and worker count.
        if ck["step"] > 0 and (ck["world_size"] != d.world
                               or (d.world > 1 and max(ck["num_workers"], 1) != shards_per_rank(self.cfg))):
            raise SetupError(
                f"--resume: the checkpoint was taken mid-epoch with world size {ck['world_size']} and "
                f"train.num_workers={ck['num_workers']}; resume with the same (this run: {d.world}, "
                f"{tc.num_workers}), or from an epoch-end last.pt")
        self.model.backbone.load_state_dict(ck["model"])
        if self.fall_map_head is not None:
            if ck.get("fall_map_head") is None:
                raise SetupError("--resume: the checkpoint was trained without the fall-map head "
                                 f"(train.fall_map_weight 0); this run has train.fall_map_weight="
                                 f"{tc.fall_map_weight}: resume with the checkpoint's own setting")
            ck_classes = tuple(ck.get("fall_map_classes") or ("fall",))  # checkpoints before the option: the fall's
            if ck_classes != tuple(tc.fall_map_classes):
                raise SetupError(f"--resume: the checkpoint's fall-map head predicts {list(ck_classes)}, this run's "
                                 f"train.fall_map_classes is {list(tc.fall_map_classes)}: resume with the "
                                 "checkpoint's own setting")
            if ck.get("fall_map_layer") != self.fall_map_head.layer:
                raise SetupError(f"--resume: the checkpoint's fall-map head reads {ck.get('fall_map_layer')!r}, "
                                 f"this run's train.fall_map_layer gives {self.fall_map_head.layer!r}: resume with "
                                 "the checkpoint's own setting")
            self.fall_map_head.load_state_dict(ck["fall_map_head"])
        elif ck.get("fall_map_head") is not None:
            raise SetupError("--resume: the checkpoint was trained with the fall-map head (train.fall_map_weight "
                             "> 0); this run has train.fall_map_weight=0: resume with the checkpoint's own setting")
        self.opt.load_state_dict(ck["optimizer"])
        if ck.get("scaler"):
            self.scaler.load_state_dict(ck["scaler"])
        self.pos = Position(**ck["position"])
        self.best_val_acc, self.best_epoch = ck["best_val_acc"], ck["best_epoch"]
        states = ck["rng"]
        set_rng_state(states[d.rank] if len(states) == d.world else states[0], d.device)

    def _carry_best(self, old_dir: Path) -> None:
        """A resumed run writing to a new ``train.out_dir`` starts from the old
        run's best.pt: the best model so far may be from before the resume."""
        src, dst = old_dir / "best.pt", self.out / "best.pt"
        if src.is_file() and not dst.exists() and src.resolve() != dst.resolve():
            self.out.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst.with_name(".best.pt.tmp"))
            os.replace(dst.with_name(".best.pt.tmp"), dst)

    def checkpoint(self, kind: str, **extra: Any) -> dict:
        """The checkpoint dict (``kind`` "last": resumable, "best": model only;
        :mod:`~thermalsynth_torch.checkpoint`)."""
        fields: dict[str, Any] = {
            "epoch": self.pos.epoch, "step": self.pos.step, "global_step": self.pos.global_step,
            "steps_per_epoch": self.steps, "sample_position": self.sample_position(),
            "best_val_acc": self.best_val_acc, "best_epoch": self.best_epoch,
            "world_size": self.d.world, "num_workers": self.tc.num_workers,
        }
        if kind == "last":
            fields.update({"optimizer": self.opt.state_dict(),
                           "fall_map_head": None if self.fall_map_head is None else self.fall_map_head.state_dict(),
                           "fall_map_layer": None if self.fall_map_head is None else self.fall_map_head.layer,
                           "fall_map_classes": None if self.fall_map_head is None else list(self.tc.fall_map_classes),
                           "scaler": self.scaler.state_dict() if self.scaler.is_enabled() else None,
                           "position": dataclasses.asdict(self.pos)})
        return checkpoint_dict(kind, self.model.backbone, self.tc.model, self.tc.num_classes,
                               self.cfg.clip.n_frames, self.cfg, **{**fields, **extra})

    def sample_position(self) -> int:
        """Index of the next training sample of the stream, counted over all
        ranks (epoch start + samples of the epoch consumed so far)."""
        # replay passes read no new samples
        streamed = self.pos.fresh if self.auto else min(self.pos.step, self.pass_steps)
        return self.pos.epoch * self.cfg.dataset.epoch_size + streamed * self.tc.batch_size * self.d.world

    def save_last(self) -> None:
        """``last.pt`` with every rank's RNG state (a collective: all ranks call it)."""
        states = self.d.gather(rng_state(self.d.device))
        if self.d.main:
            atomic_save(self.checkpoint("last", rng=states), self.out / "last.pt")
        self.d.barrier()

    # ------------------------------------------------------------------ loop

    def run(self) -> int:
        """Train to ``train.epochs``, then test the model of ``train.test_checkpoint``, with
        ``train.torch_threads`` intra-op threads (restored after). Returns the exit code."""
        threads = training_threads(self.tc, self.d.device)
        with contextlib.nullcontext() if threads is None else torch_threads(threads):
            return self._run()

    def _run(self) -> int:
        d, tc = self.d, self.tc
        replays = (f"{tc.replays_per_fresh} replayed steps after each but the epoch's last "
                   f"({tc.replays_per_fresh * max(self.steps - 1, 0)} replayed an epoch; passes: auto, "
                   f"replays_per_fresh: {tc.replays_per_fresh})"
                   if tc.replays_per_fresh is not None else
                   f"replayed steps while the generator works (passes: auto, at most {tc.max_passes} steps per "
                   f"fresh one)")
        steps = f"{self.steps} fresh steps of {tc.batch_size} per rank each, with {replays}" if self.auto \
            else f"{self.steps} steps of {tc.batch_size} per rank each"
        threads = torch.get_num_threads()
        self.log.say(f"training {tc.model} on {d.device} x{d.world} ({threads} intra-op thread{'s' * (threads > 1)}): "
                     f"epochs {self.pos.epoch}..{tc.epochs - 1}, "
                     f"{steps}; validation {tc.val_size} samples "
                     f"({'in memory' if self.val.in_memory else 'regenerated each time'}, "
                     f"{self.val.nbytes / 2**20:.0f} MiB per rank)")
        if tc.amp and not self.amp:
            self.log.say(f"train.amp: ignored on {d.device} (autocast is for CUDA and CPU)")
        if self.cleared:  # said here, after the printed config, where it is not scrolled away
            print(f"warning: {self.out}: a fresh run: the earlier run's {', '.join(self.cleared)} removed "
                  "(--resume continues a run)", file=sys.stderr, flush=True)
        if self.pos.epoch >= tc.epochs:
            self.log.say(f"nothing left to train: train.epochs = {tc.epochs} reached (raise it to train on)")
        if self.pos.epoch < tc.epochs:
            self.val.generate("val set (once)")
            if self.debug is not None:
                self.debug["val"] = self.val.indices()
        while self.pos.epoch < tc.epochs:
            with self.stop_signals():
                finished = self.train_epoch()
            if finished:
                self.end_epoch()
            elif not (self.stopping() or self.signal):  # pragma: no cover - the stream's contract
                raise RuntimeError(f"the training stream of epoch {self.pos.epoch} ended after {self.pos.step} "
                                   f"of {self.steps} steps")
            if self.stopping() or self.signal:
                if not finished:
                    self.save_last()
                why = f"signal {signal.Signals(self.signal).name}" if self.signal else "--stop-after-steps"
                self.log.say(f"stopped ({why}) after {self.run_steps} steps, at epoch {self.pos.epoch} step "
                             f"{self.pos.step}; continue with --resume {self.out / 'last.pt'}")
                self.write_debug()
                self.log.close()
                return 128 + self.signal if self.signal else EXIT_OK
        self.write_debug()
        self.test()
        self.log.close()
        return EXIT_OK

    @contextlib.contextmanager
    def stop_signals(self) -> Iterator[None]:
        """Single process: SIGINT/SIGTERM end the epoch after the current step,
        and :meth:`run` writes a mid-epoch last.pt (a second Ctrl-C aborts).
        Under DDP the default handlers stay: ranks would see the signal at
        different steps and could not agree on one checkpoint."""
        if self.d.on or threading.current_thread() is not threading.main_thread():
            yield
            return

        def handler(signum: int, frame: Any) -> None:
            if self.signal:
                raise KeyboardInterrupt
            self.signal = signum

        before = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in before.items():
                signal.signal(s, h)

    def stopping(self) -> bool:
        """``--stop-after-steps`` reached (all ranks agree: they step together)."""
        return self.stop_after_steps is not None and self.run_steps >= self.stop_after_steps

    def train_epoch(self) -> bool:
        """The rest of the current epoch; False when stopped early by
        ``--stop-after-steps`` or a signal (the caller writes the mid-epoch
        checkpoint).

        With ``train.passes`` > 1 the first pass keeps its batches (uint8) and
        the later passes replay them in a fresh order; a resumed epoch streams
        the first pass again, training only from where it stopped, so the
        store and the order are what the uninterrupted run had.
        """
        if self.auto:
            return self._train_epoch_auto()
        d, tc, pos = self.d, self.tc, self.pos
        replay = tc.passes > 1
        start = 0 if replay else pos.step
        stream, bar = self._epoch_start(start, self.steps, pos.step, f"epoch {pos.epoch}")
        store: list[tuple[Tensor, ...]] = []
        try:
            self._t_prev = time.perf_counter()
            for b, (x, y, idx, *fmap) in enumerate(self._batches(make_loader(stream, self.cfg, d.device)), start):
                if b >= self.pass_steps:
                    break  # this rank has a batch more than the smallest rank
                target = self._fall_map_targets(fmap)
                if replay:
                    store.append((to_uint8(x), y, idx) if target is None else (to_uint8(x), y, idx, target > 0.5))
                if b < pos.step:
                    continue  # rebuilding the store of a resumed epoch: trained on already
                if not self._train_batch(x, y, idx, bar, target) or self.signal:
                    return False
            if replay and len(store) < min(self.pass_steps, self.steps):
                return False  # the stream ended early (a stop signal)
            if replay:
                xs, ys, ids, *targets = (torch.cat(parts) for parts in zip(*store, strict=True))
                store.clear()
            for p in range(1, tc.passes):
                order = self._replay_order(len(ys), p)
                for j, chunk in enumerate(order.tensor_split(self.pass_steps)):
                    if p * self.pass_steps + j < pos.step:
                        continue
                    self._t_prev = time.perf_counter()
                    target = targets[0][chunk].float() if targets else None
                    if not self._train_batch(xs[chunk].float().div_(255.0), ys[chunk], ids[chunk], bar, target) \
                            or self.signal:
                        return False
        finally:
            bar.close()
            self.flush()
        return pos.step >= self.steps

    def _train_epoch_auto(self) -> bool:
        """The rest of the current epoch with ``train.passes: auto``: each fresh
        batch is trained on as it arrives (and kept, uint8); while the next is
        not ready the step trains on a batch of the store
        (:class:`ReplayStore`), so the step never waits for the generator,
        up to ``train.max_passes - 1`` replayed steps per fresh one. Under DDP
        the ranks agree every step (one all-reduce of a flag): a fresh step
        when every rank has its batch. Which steps are replayed depends on the
        speed of the generator against the step, so a run is not repeatable
        step by step (the samples are). With ``train.replays_per_fresh`` set,
        exactly that many replayed steps follow each fresh batch, the step
        waiting for the next one where the generator is slower: the same
        steps on any machine, so the same model where the floating-point
        kernels are the same. A resumed epoch streams its first ``fresh``
        batches again into the store, then goes on (with a store drawn from
        anew: not the uninterrupted run's replays)."""
        d, tc, pos = self.d, self.tc, self.pos
        stream, bar = self._epoch_start(0, self.pass_steps, pos.fresh, f"epoch {pos.epoch} (fresh)")
        store = ReplayStore(self.pass_steps * tc.batch_size,
                            seeded_generator(self.cfg.seed, pos.epoch, d.rank, pos.fresh, 0xA070))
        # The loader's iterator (and its forked workers) is made here, in the main thread; with no
        # workers nothing would run beside the step, so every step takes the next fresh batch.
        batches = self._batches(iter(make_loader(stream, self.cfg, d.device)))
        fresh = FreshBatches(batches) if tc.num_workers > 0 else InlineBatches(batches)
        skip, pending = pos.fresh, None
        try:
            self._t_prev = time.perf_counter()
            while pos.fresh < self.pass_steps and not self.signal:
                if skip:  # rebuilding the store of a resumed epoch: trained on already
                    x, y, idx, *fmap = fresh.get(block=True)
                    store.add(to_uint8(x), y, idx, self._fall_map_targets(fmap))
                    skip -= 1
                    self._t_prev = time.perf_counter()
                    continue
                if tc.replays_per_fresh is not None:
                    # A fixed schedule: the same steps whatever the speed of the generator (no rank vote needed).
                    go_fresh = pos.replayed >= tc.replays_per_fresh * pos.fresh
                else:
                    if pending is None:
                        pending = fresh.get(block=False)
                    may_replay = len(store) > 0 and pos.replayed < (tc.max_passes - 1) * pos.fresh
                    go_fresh = not may_replay or self._all_ranks(pending is not None)
                if go_fresh:
                    x, y, idx, *fmap = pending if pending is not None else fresh.get(block=True)
                    pending = None
                    target = self._fall_map_targets(fmap)
                    store.add(to_uint8(x), y, idx, target)
                    pos.fresh += 1
                    bar.update(len(y) * d.world)
                else:
                    xs, y, idx, target = store.batch(tc.batch_size)
                    x = xs.float().div_(255.0)
                    pos.replayed += 1
                if not self._train_batch(x, y, idx, bar, target) or self.signal:
                    return False
        except StopIteration:
            return False  # the stream ended early (a stop signal)
        finally:
            fresh.close()
            bar.close()
            self.flush()
        return pos.fresh >= self.pass_steps

    def _epoch_start(self, start_batch: int, total_steps: int, done_steps: int, desc: str):
        """The net in training mode, this rank's stream of the current epoch
        from batch ``start_batch``, and a progress bar over ``total_steps``
        steps (in clips of every rank) of which ``done_steps`` are done."""
        d, tc = self.d, self.tc
        stream = ClipStream(self.cfg, "train", self.cfg.dataset.epoch_size, tc.batch_size, d.rank, d.world,
                            epoch=self.pos.epoch, start_batch=start_batch, fall_map=self._map_request())
        self.net.train()
        per_step = tc.batch_size * d.world
        return stream, progress(total=total_steps * per_step, desc=desc, main=d.main, initial=done_steps * per_step)

    def _all_ranks(self, flag: bool) -> bool:
        """``flag`` on every rank (one all-reduce under DDP)."""
        if not self.d.on:
            return flag
        return int(self.d.sum(torch.tensor([0 if flag else 1], dtype=torch.int64))[0]) == 0

    def _replay_order(self, n: int, p: int) -> Tensor:
        """Permutation of the ``n`` stored samples for replay pass ``p`` (a
        function of seed, epoch, pass and rank only)."""
        return torch.randperm(n, generator=seeded_generator(self.cfg.seed, self.pos.epoch, p, self.d.rank))

    def _map_request(self) -> bool | list[str]:
        """What the stream yields for the head: nothing, or the scene-map channels of
        ``train.fall_map_classes`` (``[fall]``: the fall map, without the scene map's work)."""
        return False if self.fall_map_head is None else list(self.tc.fall_map_classes)

    def _fall_map_targets(self, fmap: list[Tensor]) -> Tensor | None:
        """A loader batch's fall maps (B, H, W), or scene-map channels (B, C, H, W), on the head's
        grid (B, C, h, w); None without the head."""
        if self.fall_map_head is None:
            return None
        return fall_map_targets(fmap[0], self.fall_map_head.size)

    def _train_batch(self, x: Tensor, y: Tensor, idx: Tensor, bar, target: Tensor | None = None) -> bool:
        """One step on this batch and its bookkeeping; False when a stop was asked for."""
        pos, tc, d = self.pos, self.tc, self.d
        t_data = time.perf_counter()
        pos.data_wait_s += t_data - self._t_prev
        self.step(x, y, target)
        if self.debug is not None:
            loss_sum, _, n = self.flush()
            self.debug["train"].append({"epoch": pos.epoch, "step": pos.step, "indices": idx.tolist(),
                                        "clip_sum": float(x.double().sum()), "loss": loss_sum / n,
                                        "fresh": pos.fresh, "replayed": pos.replayed})
        pos.step += 1
        pos.global_step += 1
        self.run_steps += 1
        t_now = time.perf_counter()
        pos.seconds += t_now - self._t_prev
        self._t_prev = t_now
        if not self.auto:  # passes: auto counts the fresh batches on its bar itself
            bar.update(len(y) * d.world)
        if pos.step % tc.log_every == 0 or pos.step == self.steps:
            loss_sum, correct, n = self.flush()
            if n:  # means over the steps since the last update
                bar.set_postfix(loss=f"{loss_sum / n:.4f}", acc=f"{correct / n:.3f}",
                                **({"replayed": pos.replayed} if self.auto else {}))
        return not (self.stopping() and not self._epoch_done())

    def _epoch_done(self) -> bool:
        return self.pos.fresh >= self.pass_steps if self.auto else self.pos.step >= self.steps

    def _batches(self, loader: DataLoader | Iterator) -> Iterator[tuple[Tensor, Tensor, Tensor]]:
        """The loader's batches (a loader or its iterator), ending early once a
        stop signal arrived (the step in progress completes first, so the
        checkpoint is consistent)."""
        it = iter(loader)
        while not self.signal:
            try:
                batch = next(it)
            except StopIteration:
                return
            except Exception:
                if self.signal:  # Ctrl-C reached the workers too: the loader reports them dead
                    return
                raise
            yield batch

    def step(self, x: Tensor, y: Tensor, fall_map_target: Tensor | None = None) -> None:
        """One SGD step; its loss and correct count go to the running sums
        (the label's cross-entropy: the fall map's loss, where there is one,
        is stepped on but not logged)."""
        d = self.d
        # The rate is a pure function of the step: a resumed run needs no scheduler state.
        # passes: auto: the schedule follows the fresh batches (the replayed steps between them keep the rate)
        at = self.pos.epoch * self.steps + max(self.pos.fresh - 1, 0) if self.auto else self.pos.global_step
        for group in self.opt.param_groups:
            group["lr"] = learning_rate(self.tc, at, self.total_steps)
        x = x.to(d.device, non_blocking=True)
        if not self.jitter.identity:
            # Drawn from (seed, epoch, rank, step): the same jitter on a rerun or a resume at any speed.
            x = self.jitter(x, seeded_generator(self.cfg.seed, self.pos.epoch, d.rank, self.pos.global_step, 0xA06))
        x = prepare(x, self.tc.channels_last)
        y = y.to(d.device, non_blocking=True)
        with autocast(d.device, self.amp):
            out = self.net(x)
            logits, map_logits = out if self.fall_map_head is not None else (out, None)
            loss = nn.functional.cross_entropy(logits.float(), y)
            total = loss if map_logits is None else loss + self.tc.fall_map_weight * fall_map_loss(
                map_logits, fall_map_target.to(d.device, non_blocking=True), self.tc.fall_map_pos_weight)
        self.opt.zero_grad(set_to_none=True)
        self.scaler.scale(total).backward()
        self.scaler.step(self.opt)
        self.scaler.update()
        # Summed on the device: reading them back every step would make CUDA wait.
        self._sums += torch.stack([loss.detach() * len(y), (logits.detach().argmax(1) == y).sum().float(),
                                   torch.tensor(float(len(y)), device=d.device)])

    def flush(self) -> tuple[float, int, int]:
        """Move the device-side running sums into :attr:`pos`; returns them
        (loss sum, correct, samples since the last flush)."""
        loss_sum, correct, n = self._sums.tolist()
        self._sums.zero_()
        self.pos.loss_sum += loss_sum
        self.pos.correct += int(correct)
        self.pos.seen += int(n)
        return loss_sum, int(correct), int(n)

    def end_epoch(self) -> None:
        """Validate, keep the best model, write last.pt and the epoch's log line."""
        d, pos = self.d, self.pos
        t0 = time.perf_counter()
        m = evaluate(self.model, self.val, d, self.amp, self.tc.channels_last, desc=f"val {pos.epoch}",
                     threshold=self.cfg.eval.threshold)
        val_s = time.perf_counter() - t0
        # Train figures summed over ranks.
        sums = d.sum(torch.tensor([pos.loss_sum, pos.correct, pos.seen], dtype=torch.float64))
        rec = {"epoch": pos.epoch, "global_step": pos.global_step,
               "train_loss": float(sums[0] / max(sums[2], 1)), "train_acc": float(sums[1] / max(sums[2], 1)),
               "train_samples": int(sums[2]), "val_loss": m.loss, "val_acc": m.accuracy,
               "val_sensitivity": nan_to_none(m.recall(1)), "val_specificity": nan_to_none(m.recall(0)),
               # samples/s of the whole stream, and of the training step alone (without the data wait):
               # the first below the second means the generator is the bottleneck.
               "samples_per_s": float(sums[2]) / max(pos.seconds, 1e-9),
               "step_samples_per_s": float(sums[2]) / max(pos.seconds - pos.data_wait_s, 1e-9),
               "seconds": pos.seconds, "data_wait_s": pos.data_wait_s, "val_seconds": val_s,
               "fresh_steps": pos.fresh if self.auto else min(pos.step, self.pass_steps),
               "replayed_steps": pos.replayed if self.auto else max(pos.step - self.pass_steps, 0),
               "lr": self.opt.param_groups[0]["lr"]}
        finished = pos.epoch
        improved = m.accuracy > self.best_val_acc
        if improved:
            self.best_val_acc, self.best_epoch = m.accuracy, finished
        self.pos = Position(epoch=finished + 1, step=0, global_step=pos.global_step)
        rec["best_val_acc"] = self.best_val_acc
        if improved and d.main:
            atomic_save(self.checkpoint("best", epoch=finished, val=m.as_dict()), self.out / "best.pt")
        self.save_last()
        self.log.epoch(rec)

    def test(self) -> None:
        """Evaluate the model of ``train.test_checkpoint`` (best.pt or last.pt)
        on ``train.test_size`` samples of split
        "test" (``metrics`` of test_metrics.json), then, with
        ``eval.real_backgrounds``, on the test split composited onto those
        real stills (``real_backgrounds``, :mod:`~thermalsynth_torch.realeval`)."""
        tc, d = self.tc, self.d
        tested = self.out / f"{tc.test_checkpoint}.pt"
        real = self.cfg.eval.real_backgrounds
        if tc.test_size == 0 and real is None:
            return
        d.barrier()
        if not tested.is_file():
            why = ("no epoch was validated" if tc.test_checkpoint == "best"
                   else "no training step was saved in this train.out_dir")
            self.log.say(f"no {tested} ({why}): test skipped")
            return
        ck = read_checkpoint(tested)
        self.model.backbone.load_state_dict(ck["model"])
        # best.pt's epoch is the epoch it was validated after; last.pt's the next one to run
        epoch = ck["epoch"] if tc.test_checkpoint == "best" else ck["epoch"] - 1
        out = {"split": "test", "checkpoint": str(tested), "test_checkpoint": tc.test_checkpoint,
               "model_name": tc.model, "epoch": epoch, "best_epoch": ck["best_epoch"],
               "best_val_acc": ck["best_val_acc"], "confusion_matrix_layout": CM_LAYOUT}
        if tc.test_size:
            data = EvalSet(self.cfg, "test", tc.test_size, d, self.cfg.eval.batch_size, keep=False)
            m = evaluate(self.model, data, d, self.amp, tc.channels_last, desc="test",
                         threshold=self.cfg.eval.threshold)
            out["metrics"] = m.as_dict()
            out["threshold"] = self.cfg.eval.threshold
            self.log.say(f"test ({m.count} samples, {tc.test_checkpoint} model, of epoch {epoch}, threshold "
                         f"{self.cfg.eval.threshold:g}): "
                         f"accuracy {m.accuracy:.4f}, "
                         f"sensitivity {m.recall(1):.4f}, specificity {m.recall(0):.4f}, "
                         f"confusion {m.confusion}")
        if real is not None and d.main:  # one process renders and scores them all
            rep = self.real_background_test(real)
            if rep is not None:
                out["real_backgrounds"] = rep
        if d.main:
            atomic_write_text(json.dumps(out, indent=2) + "\n", self.out / "test_metrics.json")

    def real_background_test(self, folder: str) -> dict | None:
        """The real-background report of the loaded model (None, with one
        warning line, when ``folder`` cannot be used: a configured folder a
        new user lacks must not fail a finished run)."""
        from .realeval import RealEvalError, evaluate_real_backgrounds, report_table
        from .sample import FallNotVisibleError

        if not Path(folder).is_dir():
            where = ("" if Path(folder).is_absolute() else
                     f" (a relative path is read from the folder the run started in, {Path.cwd()})")
            self.log.say(f"eval.real_backgrounds: {folder} does not exist{where}; real-background evaluation skipped")
            return None
        try:
            rep = evaluate_real_backgrounds(self.model, self.cfg, folder, self.cfg.eval.real_samples,
                                            self.cfg.eval.threshold, workers=self.tc.num_workers,
                                            device=self.d.device)
        except (RealEvalError, FallNotVisibleError) as e:
            # FallNotVisibleError: a real still too bright for dataset.min_visible_contrast (a still is
            # never redrawn); the synthetic test metrics are written all the same.
            self.log.say(f"eval.real_backgrounds: {one_line(e)}; real-background evaluation skipped")
            return None
        self.log.say(report_table(rep).rstrip("\n"))
        return rep

    def write_debug(self) -> None:
        """Per-rank stream record for tests (only when :data:`DEBUG_ENV` is set)."""
        if self.debug is None:
            return
        folder = Path(os.environ[DEBUG_ENV])
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(json.dumps(self.debug), folder / f"rank{self.d.rank}.json")
