"""Several clips generated together in one worker, their bodies skinned in one call.

A clip's draw loop (:func:`~thermalsynth_torch.sample.render_sample_steps`)
is written as *steps*: a generator that yields a :class:`SkinRequest` where
it needs posed bodies and is sent back the meshes and the milliseconds they
took. :func:`run_now` serves each request at once (one clip at a time, what
:func:`~thermalsynth_torch.sample.render_sample` does); :func:`run_in_order`
keeps a window of clips in flight, advances them in turn and serves the
requests of a round in one
:meth:`~thermalsynth_torch.people.BodyModel.posed_meshes_many` call.
Each clip draws from its own generator and the batched skinning gives the
same vertices as one call per body, so a clip is the same either way (tests
check it, bit for bit).
"""
from __future__ import annotations

import dataclasses
import time
from collections.abc import Generator, Iterable, Iterator, Sequence
from typing import Any, TypeVar

from .people import BodyMesh, BodyModel, Phenotype, Pose

T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class SkinRequest:
    """One body to pose: ``phenotype`` in each of ``poses`` at ``lod``
    (:meth:`~thermalsynth_torch.people.BodyModel.posed_meshes`)."""

    phenotype: Phenotype
    poses: Sequence[Pose]
    lod: str | None


Steps = Generator[SkinRequest, tuple[list[BodyMesh], float], T]
"""Steps that return a ``T``: they yield requests and are sent ``(meshes, ms)``."""


def run_now(body: BodyModel, steps: Steps[T]) -> T:
    """Run ``steps`` to the end, serving each request as it comes (:func:`run_in_order`
    with nothing else in flight); its result."""
    return next(run_in_order(body, [steps], 1))


def run_in_order(body: BodyModel, steps: Iterable[Steps[Any]], window: int) -> Iterator[Any]:
    """The results of ``steps`` (taken lazily), in their order, with up to
    ``window`` unfinished ones in flight. Each round, every one in flight runs
    until its next request (a finished one makes room for the next steps),
    then the round's requests are served in one
    :meth:`~thermalsynth_torch.people.BodyModel.posed_meshes_many` call, each
    charged an equal share of its time. A clip that needs many tries does not
    shrink the rounds: later clips keep them full, and their results wait
    (at most ``8 * window`` of them) until the earlier ones are out. An error
    in any of them is raised here."""
    if window < 1:
        raise ValueError(f"window: expected >= 1, got {window}")
    source = iter(steps)
    live: dict[int, tuple[Steps[Any], tuple[list[BodyMesh], float] | None]] = {}
    done: dict[int, Any] = {}
    taken = emitted = 0
    more = True

    def top_up() -> list[int]:
        nonlocal taken, more
        new = []
        while more and len(live) < window and taken - emitted < 8 * window:
            nxt = next(source, None)
            if nxt is None:
                more = False
            else:
                live[taken] = (nxt, None)
                new.append(taken)
                taken += 1
        return new

    while True:
        requests: dict[int, SkinRequest] = {}
        todo = [*live, *top_up()]
        while todo:
            k = todo.pop(0)
            gen, reply = live[k]
            try:
                requests[k] = next(gen) if reply is None else gen.send(reply)
            except StopIteration as stop:
                done[k] = stop.value
                del live[k]
                todo += top_up()  # a finished clip makes room in this round already
        while emitted in done:
            yield done.pop(emitted)
            emitted += 1
        if not requests:
            if not live and not more:
                return
            continue
        t0 = time.perf_counter()
        served = body.posed_meshes_many([(r.phenotype, r.poses, r.lod) for r in requests.values()])
        share = (time.perf_counter() - t0) * 1e3 / len(requests)
        for (k, _), meshes in zip(requests.items(), served, strict=True):
            live[k] = (live[k][0], (meshes, share))


def run_together(body: BodyModel, steps: Sequence[Steps[Any]]) -> list[Any]:
    """All of ``steps`` in flight at once (:func:`run_in_order`); their results, in order."""
    return list(run_in_order(body, steps, max(len(steps), 1)))


__all__ = ["SkinRequest", "Steps", "run_in_order", "run_now", "run_together"]
