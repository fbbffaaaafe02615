"""Where a process runs: its device, and its rank in a DDP group launched by
``torchrun`` (nccl on CUDA, gloo on CPU); a world of one otherwise.

Errors found while setting up are :class:`SetupError`: one line naming the
config key, flag or file, raised on every rank alike (:func:`agree`), so that
no rank is left waiting at a collective while another one has given up.
"""
from __future__ import annotations

import dataclasses
import datetime
import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import torch
import torch.distributed as dist
from torch import Tensor

R = TypeVar("R")


class SetupError(Exception):
    """An input that cannot work, found before the work starts; the message is
    one line naming the config key, flag or file (the commands exit with 2)."""


def program_name(script: str, console: str) -> str:
    """The name a command was started by, for its usage and error lines:
    ``console`` (an installed console script, e.g. ``thermalsynth-train``)
    when ``sys.argv[0]`` is that script, else ``script`` (``train.py``;
    ``python -m thermalsynth_torch.train`` and a call from Python too)."""
    started = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return console if started == console else script


def one_line(e: BaseException | str) -> str:
    """The first line of an error message (worker tracebacks span many)."""
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


@dataclasses.dataclass
class Dist:
    """Where this process stands: rank, world size, device."""

    rank: int
    world: int
    local_rank: int
    device: torch.device

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def on(self) -> bool:
        return self.world > 1

    def barrier(self) -> None:
        if self.on:
            dist.barrier()

    def sum(self, t: Tensor) -> Tensor:
        """Sum over ranks (of a copy on this rank's device; ``t`` is left alone)."""
        if not self.on:
            return t
        t = t.to(self.device, copy=True)
        dist.all_reduce(t)
        return t.cpu()

    def gather(self, obj: Any) -> list:
        """``obj`` of every rank, in rank order, on every rank."""
        if not self.on:
            return [obj]
        out: list = [None] * self.world
        dist.all_gather_object(out, obj)
        return out


def resolve_device(spec: str, local_rank: int = 0, key: str = "train.device") -> torch.device:
    """``auto`` (CUDA when available), ``cpu``, ``cuda`` (the local rank's GPU)
    or ``cuda:N``; ``key`` names the setting in the error message."""
    if spec == "auto":
        spec = "cuda" if torch.cuda.is_available() else "cpu"
    if spec == "cpu":
        return torch.device("cpu")
    if spec == "cuda" or spec.startswith("cuda:"):
        if not torch.cuda.is_available():
            raise SetupError(f"{key}: {spec!r} requested but CUDA is not available (use auto or cpu)")
        if spec == "cuda":
            return torch.device("cuda", local_rank % torch.cuda.device_count())
        try:
            idx = int(spec.split(":", 1)[1])
        except ValueError:
            raise SetupError(f"{key}: {spec!r} is not cuda:N") from None
        if not 0 <= idx < torch.cuda.device_count():
            raise SetupError(f"{key}: {spec!r} but only {torch.cuda.device_count()} CUDA device(s)")
        return torch.device("cuda", idx)
    raise SetupError(f"{key}: {spec!r} is not one of auto, cpu, cuda, cuda:N")


def setup_distributed(device_spec: str) -> Dist:
    """Join the process group when launched by torchrun with WORLD_SIZE > 1
    (nccl on CUDA, gloo on CPU); otherwise a world of one. ``device_spec``:
    ``train.device`` (:func:`resolve_device`)."""
    world = int(os.environ.get("WORLD_SIZE", 1))
    rank, local_rank = int(os.environ.get("RANK", 0)), int(os.environ.get("LOCAL_RANK", 0))
    device = resolve_device(device_spec, local_rank)
    if world > 1 and not dist.is_initialized():
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo",
                                timeout=datetime.timedelta(minutes=30))
    return Dist(rank, world, local_rank, device)


def agree(d: Dist, fn: Callable[[], R]) -> R:
    """Run ``fn`` on every rank; when it fails on any rank with a
    :class:`SetupError`, raise that error on every rank (instead of leaving
    the others waiting at the next collective)."""
    result, error, crash = None, None, None
    try:
        result = fn()
    except SetupError as e:
        error = str(e)
    except Exception as e:  # a bug, not an input: this rank re-raises it, the others stop too
        error, crash = f"rank {d.rank} failed while preparing: {type(e).__name__}: {one_line(e)}", e
    errors = [e for e in d.gather(error) if e is not None]
    if crash is not None:
        raise crash
    if errors:
        raise SetupError(errors[0])
    return result  # type: ignore[return-value]


def cleanup(d: Dist | None) -> None:
    """Leave the process group (if this process joined one)."""
    if d is not None and d.on and dist.is_initialized():
        dist.destroy_process_group()
