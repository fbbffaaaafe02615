"""ThermalSynthDataset: fall / no-fall clips rendered on the fly (paper 3.2-3.5, 4.3).

Each sample is rendered when a worker asks for it: an ``anny`` body with a
sampled phenotype and clothing, posed along a procedural motion at ``T``
timestamps, rasterised by the worker's own pyrender context (region of
interest only), shaded by the Stefan-Boltzmann shader with part-based
emissivity and temperature, blurred, noised, JPEG-compressed, screen-composited
onto a background clip, and the water polygon warped to ``T x 185 x 115``.

Seeding. Sample ``i`` of a split is a pure function of (config, seed, split, i):
its generator is ``numpy.random.default_rng([seed, split_id, i])``. A worker
``w`` of ``W`` in DDP rank ``r`` of ``R`` takes the indices whose block
``i // block`` is congruent to ``r * W + w`` modulo ``R * W``: workers and
ranks never repeat each other, their union is the same set whatever ``W`` and
``R`` are, and with ``block`` equal to the DataLoader's batch size the batches
even arrive in the same order for any number of workers. Splits ``train``,
``val`` and ``test`` are separate seed domains; ``set_epoch(e)`` moves the
training stream to fresh indices.

Epochs and live workers. The epoch and start batch live in a small
shared-memory tensor made in the constructor: loader workers (fork, spawn or
forkserver, persistent or not) inherit it and read it at each ``__iter__``,
so a ``set_epoch`` in the parent between passes reaches them. With
``auto_epoch=True`` every pass after the first moves on to the next epoch by
itself, for loops (and frameworks such as Lightning) that never call
``set_epoch`` on an iterable dataset.

Labels come from the geometry, not from the motion's name: a clip is a fall
(1) when in some frame the body's centre of mass has left the quay (beyond
the edge, below the quay level) *and* at least ``dataset.min_visible_px``
person pixels are visible inside the warped water region (with
``dataset.min_visible_contrast`` > 0, that many of them also changing the
background by so many 8-bit levels once composited). A fall motion whose
clip does not qualify is redrawn (same sample generator, bounded tries); a
no-fall motion is 0. The README's "The Dataset" section has the whole rule.

Skipped work (each equal to the full path): no rendering, shading or JPEG when
no person projects into the water polygon's box; rendering and
post-processing on the person's ROI only; background clips cached per worker
(with ``background.reuse`` > 1 consecutive samples share one keyed background
draw, so a worker makes each background once when its blocks are a multiple
of it; the samples are the same in any worker).
"""
from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import IterableDataset, get_worker_info

from .backgrounds import check_source
from .blocks import run_in_order
from .config import Config, ConfigError, config_from_dict, load_config
from .fall_map import MAP_CLASSES, map_channels
from .sample import render_sample, render_sample_steps
from .worker import WorkerState

SPLITS = {"train": 0, "val": 1, "test": 2}

MAX_AUTO_EPOCH_WORKERS = 256
"""Loader workers per process that ``auto_epoch`` can count passes for."""


FALL_CHANNEL = (MAP_CLASSES.index("fall"),)
"""``map_channels(["fall"])``: the scene map's fall channel alone, which is the fall map."""


def _dist_rank_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def shard_blocks(n_blocks: int, rank: int, world: int, worker: int, n_workers: int,
                 start_batch: int = 0) -> Iterator[int]:
    """Block numbers (in order) that loader worker ``worker`` of DDP rank
    ``rank`` reads, when the rank's batch sequence starts at batch
    ``start_batch`` (0: the whole stream; k: mid-epoch resume).

    The rank's batch ``k`` is block ``(k // W) * R * W + r * W + k % W``, the
    ``W`` workers' blocks taken in turn (as a DataLoader does). Worker ``w``
    serves batches ``k = start_batch + w + j * W``: a fixed residue
    ``(start_batch + w) % W`` of the rank's shards and rows from
    ``(start_batch + w) // W`` on. At ``start_batch = 0`` worker ``w`` of rank
    ``r`` simply takes the blocks congruent to ``r * W + w`` modulo ``R * W``.
    """
    if not (0 <= rank < world and 0 <= worker < n_workers and start_batch >= 0):
        raise ValueError(f"bad shard: rank {rank} of {world}, worker {worker} of {n_workers}, "
                         f"start batch {start_batch}")
    shift = start_batch + worker
    b = (shift // n_workers) * world * n_workers + rank * n_workers + shift % n_workers
    while b < n_blocks:
        yield b
        b += world * n_workers


class ThermalSynthDataset(IterableDataset):
    """Streams ``(clip, label)``: ``clip`` float32 ``[T, H_out, W_out]`` in [0, 1]
    (``[3, 185, 115]`` by default), ``label`` int64 (0 no fall, 1 fall).

    Args:
        config: a :class:`~thermalsynth_torch.config.Config`, a YAML path (or
            a shipped config's name), a nested dict of sections (validated
            like a YAML file), or None for the defaults.
        split: ``"train"``, ``"val"`` or ``"test"`` (separate seed domains);
            ``"train"`` makes its clips with ``dataset.train_overrides``
            applied (:meth:`Config.for_split
            <thermalsynth_torch.config.Config.for_split>`; ``self.config``
            is that config).
        num_samples: samples per pass (default ``dataset.epoch_size``).
        return_meta: also yield a dict, :meth:`SampleMeta.as_dict()
            <thermalsynth_torch.sample.SampleMeta.as_dict>` (masks, box,
            motion kind, body parameters, background id, seed, index), which
            ``default_collate`` batches (absent values are -1, NaN or ``""``).
        return_fall_map: also yield the sample's fall map, bool
            ``[H_out, W_out]``: the falling person's pixels in the crop in
            any frame, all False without a fall
            (:func:`~thermalsynth_torch.fall_map.fall_map`; the target of
            ``train.fall_map_weight``). With ``return_meta`` too the items
            are ``(clip, label, fall_map, meta)``. A sequence of names of
            :data:`~thermalsynth_torch.fall_map.MAP_CLASSES` instead (such as
            ``("fall", "person", "gull")``): those channels of the sample's
            scene map, bool ``[len(names), H_out, W_out]``
            (:func:`~thermalsynth_torch.fall_map.scene_map`;
            ``train.fall_map_classes``).
        block: contiguous indices per worker turn (use the batch size to get
            the same batch order for any number of workers).
        epoch: epoch of the training stream (see :meth:`set_epoch`).
        start_batch: start this rank's batch sequence at batch ``k`` (of
            ``block`` samples) instead of 0, in the same order as the whole
            stream from there on, for any number of workers (mid-epoch resume).
        rank, world: this process's DDP rank and the number of ranks; both
            unset (default): from ``torch.distributed`` or the ``RANK`` /
            ``WORLD_SIZE`` environment, else 0 of 1.
        auto_epoch: each pass over the dataset after the first (each new
            ``iter(loader)``, in every loader worker) takes the next epoch:
            pass ``p`` after ``set_epoch(e)`` (or the constructor) streams
            epoch ``e + p``, from ``start_batch`` at ``p = 0`` and from batch 0
            after. For frameworks that never call :meth:`set_epoch` on an
            iterable dataset (Lightning). Off: every pass streams the epoch
            last set.
    """

    def __init__(self, config: Config | str | None = None, split: str = "train", num_samples: int | None = None,
                 return_meta: bool = False, block: int = 1, epoch: int = 0, start_batch: int = 0,
                 rank: int | None = None, world: int | None = None, auto_epoch: bool = False,
                 return_fall_map: bool | Sequence[str] = False) -> None:
        super().__init__()
        if isinstance(config, Mapping):
            config = config_from_dict(dict(config))
        elif not isinstance(config, Config):
            config = load_config(config)
        if split not in SPLITS:
            raise ConfigError(f"split: {split!r} is not one of {', '.join(SPLITS)}")
        if num_samples is not None and num_samples < 0:
            raise ConfigError(f"num_samples: expected >= 0, got {num_samples}")
        if block < 1:
            raise ConfigError(f"block: expected >= 1, got {block}")
        if (rank is None) != (world is None) or (world is not None and not 0 <= rank < world):
            raise ConfigError(f"rank, world: expected both unset or 0 <= rank < world, got {rank}, {world}")
        config = config.for_split(split)  # the training split's dataset.train_overrides
        _validate_kinds(config)
        check_source(config)  # a bad background.path fails here, not in a worker
        self.config = config
        self.split = split
        self.num_samples = config.dataset.epoch_size if num_samples is None else num_samples
        self.return_meta = return_meta
        self.return_fall_map = return_fall_map
        self._map_channels = map_channels(return_fall_map)
        # the scene map's warps only where something reads more of it than the fall map, its channel 0
        self._scene_map = return_meta or self._map_channels not in (None, FALL_CHANNEL)
        self.block = block
        self.rank, self.world = rank, world
        self.auto_epoch = auto_epoch
        # [epoch, start_batch, passes begun by loader worker 0, 1, ...] in shared
        # memory: persistent workers hold their own copy of the dataset, this
        # tensor is the one thing they share with the parent.
        self._shared = torch.zeros(2 + MAX_AUTO_EPOCH_WORKERS, dtype=torch.int64).share_memory_()
        self.set_epoch(epoch, start_batch)
        self._state: WorkerState | None = None
        _one_opencv_thread_in_forked_children()  # before a DataLoader forks its workers
        _import_worker_modules()

    # ------------------------------------------------------------------ stream

    def set_epoch(self, epoch: int, start_batch: int = 0) -> None:
        """Use the indices of ``epoch`` (training split: fresh samples per
        epoch), from the rank's batch ``start_batch`` on (0: the whole epoch;
        a ``start_batch`` given to the constructor applies to its epoch only).
        Loader workers that are already running (``persistent_workers``) see
        it at their next pass; with ``auto_epoch`` the pass count restarts."""
        if start_batch < 0:
            raise ConfigError(f"start_batch: expected >= 0, got {start_batch}")
        self._shared[0] = epoch
        self._shared[1] = start_batch
        self._shared[2:] = 0

    @property
    def epoch(self) -> int:
        """The epoch last set (:meth:`set_epoch`); ``auto_epoch`` passes add to it."""
        return int(self._shared[0])

    @property
    def start_batch(self) -> int:
        return int(self._shared[1])

    def __len__(self) -> int:
        return self.num_samples

    def _index_range(self, epoch: int | None = None) -> tuple[int, int]:
        start = (self.epoch if epoch is None else epoch) * self.num_samples if self.split == "train" else 0
        return start, start + self.num_samples

    def indices(self, worker: int = 0, n_workers: int = 1, epoch: int | None = None,
                start_batch: int | None = None) -> Iterator[int]:
        """The sample indices loader worker ``worker`` of ``n_workers`` yields,
        in order (:func:`shard_blocks` of this process's rank), for ``epoch``
        from ``start_batch`` (default: as last set by :meth:`set_epoch`)."""
        rank, world = _dist_rank_world() if self.rank is None else (self.rank, self.world)
        start, stop = self._index_range(epoch)
        first = self.start_batch if start_batch is None else start_batch
        for b in shard_blocks(-(-self.num_samples // self.block), rank, world, worker, n_workers, first):
            yield from range(start + b * self.block, min(start + (b + 1) * self.block, stop))

    def _begin_pass(self, worker: int) -> tuple[int, int]:
        """(epoch, start_batch) of the pass loader worker ``worker`` begins now."""
        epoch, start_batch = self.epoch, self.start_batch
        if self.auto_epoch:
            if worker >= MAX_AUTO_EPOCH_WORKERS:
                raise RuntimeError(f"auto_epoch counts passes for {MAX_AUTO_EPOCH_WORKERS} loader workers, "
                                   f"this is worker {worker}")
            # Only worker ``worker`` writes its slot: no lock, and every worker
            # counts every pass, so all agree on the pass number.
            passes = int(self._shared[2 + worker])
            self._shared[2 + worker] = passes + 1
            if passes:
                epoch, start_batch = epoch + passes, 0
        return epoch, start_batch

    def __iter__(self) -> Iterator:
        # Not a generator: the epoch is read when the loader (or worker) asks
        # for the iterator, before the pass's first sample is requested.
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        epoch, start_batch = self._begin_pass(wid)
        return (s for _, s in self.generate(self.indices(wid, nw, epoch, start_batch)))

    def generate(self, indices: Iterable[int]) -> Iterator[tuple[int, Any]]:
        """``(index, sample)`` for each of ``indices``, in order, up to
        ``dataset.generation_batch`` of them in flight at a time, their bodies
        skinned together (:func:`~thermalsynth_torch.blocks.run_in_order`):
        the same samples as :meth:`sample` one at a time. A subclass that
        redefines :meth:`sample` has it called for each index."""
        if type(self).sample is not ThermalSynthDataset.sample:
            yield from ((i, self.sample(i)) for i in indices)
            return
        st = self._worker()

        def steps(i: int):
            out = yield from self._sample_steps(st, i)
            return i, self._finish(i, *out)

        yield from run_in_order(st.body, (steps(i) for i in indices), self.config.dataset.generation_batch)

    def __getstate__(self):
        # The per-worker state (GL context, body model, caches) never travels.
        d = dict(self.__dict__)
        d["_state"] = None
        return d

    # ------------------------------------------------------------------ one sample

    def _worker(self) -> WorkerState:
        if self._state is None or self._state.pid != os.getpid():
            if get_worker_info() is not None and cv2.getNumThreads() != 1:
                # A worker started fresh (spawn, forkserver); a forked one has its one thread already
                # (_one_opencv_thread_in_forked_children), and must not be told again.
                cv2.setNumThreads(1)
            self._state = WorkerState.from_config(self.config)
        return self._state

    def sample_seed(self, index: int) -> list[int]:
        """The entropy of sample ``index``: ``[seed, split_id, index]``."""
        return [self.config.seed, SPLITS[self.split], int(index)]

    def sample(self, index: int):
        """Sample ``index`` of this split (pure function of config, seed, split, index)."""
        st = self._worker()
        rng = np.random.default_rng(self.sample_seed(index))
        return self._finish(index, *render_sample(self.config, st, rng, seed=index, split_id=SPLITS[self.split],
                                                  scene_map=self._scene_map))

    def samples(self, indices: Sequence[int]) -> list:
        """Samples ``indices`` of this split (:meth:`generate`)."""
        return [s for _, s in self.generate(indices)]

    def _sample_steps(self, st: WorkerState, index: int, keep_full: bool = False):
        """:func:`~thermalsynth_torch.sample.render_sample_steps` of sample ``index`` of this split."""
        return render_sample_steps(self.config, st, np.random.default_rng(self.sample_seed(index)), seed=index,
                                   keep_full=keep_full, split_id=SPLITS[self.split], scene_map=self._scene_map)

    def _check_finite(self, index: int, clip: np.ndarray, under: str = "") -> None:
        # every stage checks its inputs: this is the last line of defence
        if not np.isfinite(clip).all():
            raise RuntimeError(f"sample {index} of split {self.split!r} (seed {self.sample_seed(index)}) holds "
                               f"NaN or Inf{under}; please report it with the config")

    def _finish(self, index: int, clip: np.ndarray, label: int, meta):
        self._check_finite(index, clip)
        clip_t = torch.from_numpy(clip)
        label_t = torch.tensor(label, dtype=torch.int64)
        out: tuple = (clip_t, label_t)
        if self._map_channels == FALL_CHANNEL:
            out += (torch.from_numpy(meta.fall_map[None]),)  # the scene map's channel 0, made or not
        elif self._map_channels is not None:
            out += (torch.from_numpy(np.ascontiguousarray(meta.scene_map[list(self._map_channels)])),)
        elif self.return_fall_map:
            out += (torch.from_numpy(meta.fall_map),)
        if self.return_meta:
            meta.seed = tuple(self.sample_seed(index))
            meta.index = int(index)
            out += (meta.as_dict(),)
        return out


def _import_worker_modules() -> None:
    """Import here what every worker's first sample would import: anny (with
    torch._dynamo and triton) and kornia, 2.2 s on the 2-core development
    machine with its file cache warm (4.6 s cold). DataLoader workers forked
    from this process then inherit them instead of importing them again at
    every loader start (the validation's, each epoch's, the test's, the real
    composites'): two workers' first batch of the quick config 5.0 -> 3.2 s
    (benchmarks/worker_startup.py). pyrender and OpenGL stay out of this
    process (a parent of forked workers must not hold a GL driver;
    ``gl_context``); each worker imports them. Modules already imported cost
    nothing."""
    import anny  # noqa: F401
    import kornia  # noqa: F401


_FORK_HOOK_INSTALLED = False


def _one_opencv_thread_in_forked_children() -> None:
    """Fork this process's children with one OpenCV thread (once per process).

    As torch gives each DataLoader worker one intra-op thread: OpenCV's pool
    would start a thread per core in every worker to split blurs and warps of
    a few hundred rows, and the workers would fight for the cores
    (benchmarks/worker_threads.py; the pixels are the same with any count).
    The count is set in the parent just before the fork and restored in it
    just after: ``cv2.setNumThreads`` called in a forked child whose parent's
    pool had run can wait forever for the parent's pool threads, which the
    child does not have.
    """
    global _FORK_HOOK_INSTALLED
    if _FORK_HOOK_INSTALLED:
        return
    saved: list[int] = []

    def before() -> None:
        saved.append(cv2.getNumThreads())
        cv2.setNumThreads(1)

    def after_in_parent() -> None:
        cv2.setNumThreads(saved.pop())

    os.register_at_fork(before=before, after_in_parent=after_in_parent)
    _FORK_HOOK_INSTALLED = True


def _validate_kinds(cfg: Config) -> None:
    from .motion import FALL_KINDS, NO_FALL_KINDS

    for key, kinds, known in (("motion.fall_kinds", cfg.motion.fall_kinds, FALL_KINDS),
                              ("motion.no_fall_kinds", cfg.motion.no_fall_kinds, NO_FALL_KINDS)):
        for k in kinds:
            if k not in known:
                raise ConfigError(f"{key}: unknown motion kind {k!r}; known: {', '.join(known)}")
    if cfg.motion.fall_ratio > 0 and not cfg.motion.fall_kinds:
        raise ConfigError("motion.fall_kinds: empty, but motion.fall_ratio > 0")
    if cfg.motion.fall_ratio < 1 and cfg.motion.empty_ratio < 1 and not cfg.motion.no_fall_kinds:
        raise ConfigError("motion.no_fall_kinds: empty, but no-fall clips with people are requested")
