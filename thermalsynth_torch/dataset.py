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

Labels come from the geometry, not from the motion's name: a clip is a fall
(1) when in some frame the body's centre of mass has left the quay (beyond
the edge, below the quay level) *and* at least ``dataset.min_visible_px``
person pixels are visible inside the warped water region. A fall motion whose
clip does not qualify is redrawn (same sample generator, bounded tries); a
no-fall motion is 0. See docs/dataset.md.

Skipped work (each equal to the full path): no rendering, shading or JPEG when
no person projects into the water polygon's box; rendering and
post-processing on the person's ROI only; background clips cached per worker.
"""
from __future__ import annotations

import collections
import dataclasses
import os
from typing import Any, Iterator

import numpy as np
import torch
from torch.utils.data import IterableDataset, get_worker_info

from .backgrounds import make_background_source
from .config import Config, ConfigError, load_config
from .postprocess import ForegroundPipeline
from .scene import HarbourScene
from .shader import ThermalShader
from .warp import water_homography

SPLITS = {"train": 0, "val": 1, "test": 2}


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


@dataclasses.dataclass
class _Worker:
    """Per-process state, built lazily inside the worker (never pickled)."""

    scene: HarbourScene
    source: Any
    body: Any
    shader: ThermalShader
    pipeline: ForegroundPipeline
    homography: np.ndarray
    bg_cache: collections.OrderedDict
    occluders: list
    pid: int


class ThermalSynthDataset(IterableDataset):
    """Streams ``(clip, label)``: ``clip`` float32 ``[T, H_out, W_out]`` in [0, 1]
    (``[3, 185, 115]`` by default), ``label`` int64 (0 no fall, 1 fall).

    Args:
        config: a :class:`~thermalsynth_torch.config.Config`, a YAML path, or None
            for the defaults.
        split: ``"train"``, ``"val"`` or ``"test"`` (separate seed domains).
        num_samples: samples per pass (default ``dataset.epoch_size``).
        return_meta: also yield a dict (masks, box, motion kind, body
            parameters, background id, seed).
        block: contiguous indices per worker turn (use the batch size to get
            the same batch order for any number of workers).
        epoch: epoch of the training stream (see :meth:`set_epoch`).
        start_batch: start this rank's batch sequence at batch ``k`` (of
            ``block`` samples) instead of 0, in the same order as the whole
            stream from there on, for any number of workers (mid-epoch resume).
        rank, world: this process's DDP rank and the number of ranks; both
            unset (default): from ``torch.distributed`` or the ``RANK`` /
            ``WORLD_SIZE`` environment, else 0 of 1.
    """

    def __init__(self, config: Config | str | None = None, split: str = "train", num_samples: int | None = None,
                 return_meta: bool = False, block: int = 1, epoch: int = 0, start_batch: int = 0,
                 rank: int | None = None, world: int | None = None) -> None:
        super().__init__()
        if not isinstance(config, Config):
            config = load_config(config)
        if split not in SPLITS:
            raise ConfigError(f"split: {split!r} is not one of {', '.join(SPLITS)}")
        if num_samples is not None and num_samples < 0:
            raise ConfigError(f"num_samples: expected >= 0, got {num_samples}")
        if block < 1:
            raise ConfigError(f"block: expected >= 1, got {block}")
        if (rank is None) != (world is None) or (world is not None and not 0 <= rank < world):
            raise ConfigError(f"rank, world: expected both unset or 0 <= rank < world, got {rank}, {world}")
        _validate_kinds(config)
        self.config = config
        self.split = split
        self.num_samples = config.dataset.epoch_size if num_samples is None else num_samples
        self.return_meta = return_meta
        self.block = block
        self.set_epoch(epoch, start_batch)
        self.rank, self.world = rank, world
        self._state: _Worker | None = None

    # ------------------------------------------------------------------ stream

    def set_epoch(self, epoch: int, start_batch: int = 0) -> None:
        """Use the indices of ``epoch`` (training split: fresh samples per
        epoch), from the rank's batch ``start_batch`` on (0: the whole epoch;
        a ``start_batch`` given to the constructor applies to its epoch only)."""
        if start_batch < 0:
            raise ConfigError(f"start_batch: expected >= 0, got {start_batch}")
        self.epoch = epoch
        self.start_batch = start_batch

    def __len__(self) -> int:
        return self.num_samples

    def _index_range(self) -> tuple[int, int]:
        start = self.epoch * self.num_samples if self.split == "train" else 0
        return start, start + self.num_samples

    def indices(self, worker: int = 0, n_workers: int = 1) -> Iterator[int]:
        """The sample indices loader worker ``worker`` of ``n_workers`` yields,
        in order (:func:`shard_blocks` of this process's rank)."""
        rank, world = _dist_rank_world() if self.rank is None else (self.rank, self.world)
        start, stop = self._index_range()
        for b in shard_blocks(-(-self.num_samples // self.block), rank, world, worker, n_workers, self.start_batch):
            yield from range(start + b * self.block, min(start + (b + 1) * self.block, stop))

    def __iter__(self):
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        for i in self.indices(wid, nw):
            yield self.sample(i)

    def __getstate__(self):
        # The per-worker state (GL context, body model, caches) never travels.
        d = dict(self.__dict__)
        d["_state"] = None
        return d

    # ------------------------------------------------------------------ one sample

    def _worker(self) -> _Worker:
        if self._state is None or self._state.pid != os.getpid():
            from .people import BodyModel
            from .sample import occluder_meshes

            cfg = self.config
            scene = HarbourScene.from_config(cfg)
            self._state = _Worker(
                scene=scene,
                source=make_background_source(cfg),
                body=BodyModel(),
                shader=ThermalShader.from_config(cfg.shader),
                pipeline=ForegroundPipeline.from_config(cfg.postprocess),
                homography=water_homography(cfg.warp.polygon, cfg.warp.height, cfg.warp.width),
                bg_cache=collections.OrderedDict(),
                occluders=occluder_meshes(scene),
                pid=os.getpid(),
            )
        return self._state

    def sample_seed(self, index: int) -> list[int]:
        """The entropy of sample ``index``: ``[seed, split_id, index]``."""
        return [self.config.seed, SPLITS[self.split], int(index)]

    def sample(self, index: int):
        """Sample ``index`` of this split (pure function of config, seed, split, index)."""
        from .sample import render_sample

        st = self._worker()
        rng = np.random.default_rng(self.sample_seed(index))
        clip, label, meta = render_sample(self.config, st, rng, seed=index)
        if not np.isfinite(clip).all():  # every stage checks its inputs: this is the last line of defence
            raise RuntimeError(f"sample {index} of split {self.split!r} (seed {self.sample_seed(index)}) holds "
                               "NaN or Inf; please report it with the config")
        clip_t = torch.from_numpy(clip)
        label_t = torch.tensor(label, dtype=torch.int64)
        if self.return_meta:
            meta["seed"] = self.sample_seed(index)
            meta["index"] = int(index)
            return clip_t, label_t, meta
        return clip_t, label_t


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
