"""A pool of measured phenotypes (rest bodies) shared by many clips, renewed on a schedule.

Building a new body costs: anny's rest body of a phenotype (blend shapes and
skeleton, ~13 ms per LOD) and the height measurement (~1-2 ms). With
``people.body_pool: P`` (> 0) a clip's people are taken from a pool of ``P``
phenotypes instead of each drawing a fresh one, and the rest bodies stay in
anny's cache (:meth:`~thermalsynth_torch.people.BodyModel.reserve_rest_cache`), so a
body is built once per pool generation instead of once per person.

Schedule. Sample ``index`` of split ``split_id`` belongs to pool generation
``g = index // people.body_pool_refresh``; slot ``j`` of that generation is
``sample_phenotype(default_rng([seed, split_id, POOL_TAG, g, j]))`` (height
measured), so samples stay a pure function of (config, seed, split, index)
for any number of loader workers; the split in the entropy keeps train, val
and test bodies apart. A person picks its slot with one draw
``rng.integers(P)`` from the sample's own generator (:func:`draw_slot`).

Memory: :class:`BodyPool` fills slots on first use and keeps the two most
recently used generations (a worker's blocks straddle at most one boundary
at a time), so it holds at most ``2 P`` phenotypes.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .people import BodyModel, Phenotype, sample_phenotype

POOL_TAG = 0xB0D7
"""Constant in every slot's entropy: keeps the pool's generators apart from the samples' ``[seed, split, index]``."""

KEPT_GENERATIONS = 2
"""Pool generations a :class:`BodyPool` holds (the current and the previous one)."""

MIN_REST_CACHE = 32
"""The rest-body cache size anny's wrapper has without a pool."""


def generation(index: int, refresh: int) -> int:
    """Pool generation of sample ``index`` (>= 0): ``index // refresh`` (``refresh`` clips per generation)."""
    if index < 0 or refresh < 1:
        raise ValueError(f"body pool: need index >= 0 and refresh >= 1, got index {index}, refresh {refresh}")
    return int(index) // int(refresh)


def slot_entropy(seed: int, split_id: int, gen: int, slot: int) -> list[int]:
    """The generator entropy of slot ``slot`` of generation ``gen``: ``[seed, split_id, POOL_TAG, gen, slot]``."""
    return [int(seed), int(split_id), POOL_TAG, int(gen), int(slot)]


def slot_phenotype(seed: int, split_id: int, gen: int, slot: int, body: BodyModel | None = None,
                   measure: bool = True) -> Phenotype:
    """The phenotype in slot ``slot`` of generation ``gen`` (``height_m`` measured unless ``measure`` is False)."""
    return sample_phenotype(np.random.default_rng(slot_entropy(seed, split_id, gen, slot)), body, measure=measure)


def draw_slot(rng: np.random.Generator, size: int) -> int:
    """A person's slot in a pool of ``size``: one draw from the sample's generator, uniform in [0, size)."""
    return int(rng.integers(size))


def rest_cache_size(size: int) -> int:
    """Rest bodies per LOD a pool of ``size`` needs cached: both kept generations, at least :data:`MIN_REST_CACHE`."""
    return max(MIN_REST_CACHE, KEPT_GENERATIONS * int(size))


class BodyPool:
    """The measured phenotypes of one worker's pool generations.

    ``size``: slots per generation (``people.body_pool``, >= 1); ``refresh``:
    clips per generation (``people.body_pool_refresh``, >= 1); ``seed``: the
    config's seed; ``body``: the worker's body model (measures the heights).
    Making one raises this process's rest-body cache to
    :func:`rest_cache_size`. ``measured`` counts the phenotypes drawn and
    measured so far (for benchmarks).
    """

    def __init__(self, size: int, refresh: int, seed: int, body: BodyModel | None = None) -> None:
        if size < 1 or refresh < 1:
            raise ValueError(f"body pool: need size >= 1 and refresh >= 1, got size {size}, refresh {refresh}")
        self.size, self.refresh, self.seed = int(size), int(refresh), int(seed)
        self.body = BodyModel() if body is None else body
        self.measured = 0
        # (split_id, generation) -> {slot: measured phenotype}; least recently used first.
        self._generations: OrderedDict[tuple[int, int], dict[int, Phenotype]] = OrderedDict()
        self.body.reserve_rest_cache(rest_cache_size(self.size))

    def phenotype(self, split_id: int, index: int, slot: int) -> Phenotype:
        """Slot ``slot`` of the generation of sample ``index`` of split ``split_id`` (drawn on first use)."""
        if not 0 <= slot < self.size:
            raise ValueError(f"body pool: slot {slot} outside [0, {self.size})")
        key = (int(split_id), generation(index, self.refresh))
        slots = self._generations.get(key)
        if slots is None:
            slots = self._generations[key] = {}
            while len(self._generations) > KEPT_GENERATIONS:
                self._generations.popitem(last=False)
        else:
            self._generations.move_to_end(key)
        phen = slots.get(slot)
        if phen is None:
            phen = slots[slot] = slot_phenotype(self.seed, key[0], key[1], slot, self.body)
            self.measured += 1
        return phen

    def generations(self) -> list[tuple[int, int]]:
        """The (split_id, generation) pairs held, least recently used first."""
        return list(self._generations)

    def __len__(self) -> int:
        """Phenotypes held (at most ``2 * size``)."""
        return sum(len(s) for s in self._generations.values())


__all__ = ["BodyPool", "KEPT_GENERATIONS", "MIN_REST_CACHE", "POOL_TAG", "draw_slot", "generation",
           "rest_cache_size", "slot_entropy", "slot_phenotype"]
