"""The checkpoint format: what the trainer writes and what ``--resume`` and
evaluate read back (one layout, one reader).

A checkpoint is a dict saved by :func:`torch.save` (plain data, so that a
``weights_only`` load reads it):

- ``format`` (:data:`CHECKPOINT_FORMAT`), ``kind``: ``"best"`` (model only)
  or ``"last"`` (resumable), ``torch_version``;
- the model (:data:`REQUIRED_KEYS`): ``model`` (the backbone's state dict;
  the normalisation of :class:`~thermalsynth_torch.models.FallDetector` has
  no parameters, so ``build_model(name, weights=FILE)`` loads it too),
  ``model_name`` (``train.model``), ``num_classes``, ``in_channels``
  (``clip.n_frames``) and ``config`` (the resolved config as a dict);
- the stream: ``epoch``, ``step``, ``global_step``, ``steps_per_epoch``,
  ``sample_position``, ``world_size``, ``num_workers``, ``best_val_acc``,
  ``best_epoch``; ``best`` also ``val`` (its validation metrics);
- ``last`` only: ``optimizer``, ``fall_map_head``, ``fall_map_layer`` and
  ``fall_map_classes`` (the training-only head's state dict, the module it
  reads and the maps it predicts, ``train.fall_map_classes``;
  :mod:`~thermalsynth_torch.fall_map`; None where ``train.fall_map_weight``
  is 0), ``scaler`` (None without loss scaling),
  ``position`` (:class:`~thermalsynth_torch.trainer.Position` as a dict) and
  ``rng`` (every rank's :func:`rng_state`, in rank order).

A checkpoint that lacks ``format`` but holds :data:`REQUIRED_KEYS` (another
trainer's) still evaluates; resuming needs this trainer's ``last``.
Files are written with :func:`atomic_save`: a crash never leaves a
half-written file under the final name.
"""
from __future__ import annotations

import dataclasses
import os
import pickle
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .config import Config, ConfigError, _deep_merge, config_from_dict, parse_override
from .distributed import SetupError, one_line, resolve_device
from .models import build_model

CHECKPOINT_FORMAT = "thermalsynth_torch.train/1"
REQUIRED_KEYS = ("model", "model_name", "num_classes", "in_channels", "config")
"""What every checkpoint holds to rebuild its model (with their types below)."""
_REQUIRED_TYPES = (("model", Mapping), ("model_name", str), ("num_classes", int), ("in_channels", int),
                   ("config", Mapping))


class CheckpointError(SetupError):
    """A checkpoint that cannot be read or does not fit; the message is one
    line starting with the file's path."""


# --------------------------------------------------------------------------- writing


def checkpoint_dict(kind: str, model: nn.Module, model_name: str, num_classes: int, in_channels: int,
                    config: Config, **fields: Any) -> dict:
    """A checkpoint of ``kind`` (``"best"`` or ``"last"``) of the backbone
    ``model``; ``fields``: the stream's and (``last``) the resumable state
    (module docstring)."""
    return {"format": CHECKPOINT_FORMAT, "kind": kind, "model_name": model_name, "num_classes": num_classes,
            "in_channels": in_channels, "model": model.state_dict(), "config": config.to_dict(),
            "torch_version": str(torch.__version__), **fields}


def atomic_save(obj: Any, path: Path) -> None:
    """``torch.save`` to a temporary file, then ``os.replace``: a crash never
    leaves a half-written checkpoint under the final name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(text: str, path: Path) -> None:
    """Write a text file atomically (tmp + ``os.replace``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def rng_state(device: torch.device) -> dict:
    """This process's torch RNG states (CPU, and the current CUDA device)."""
    st = {"torch": torch.get_rng_state()}
    if device.type == "cuda":
        st["cuda"] = torch.cuda.get_rng_state(device)
    return st


def set_rng_state(st: dict, device: torch.device) -> None:
    """Restore what :func:`rng_state` returned."""
    torch.set_rng_state(st["torch"])
    if device.type == "cuda" and "cuda" in st:
        torch.cuda.set_rng_state(st["cuda"], device)


# --------------------------------------------------------------------------- reading


def read_checkpoint(path: str | Path, trust: bool = False) -> dict:
    """The checkpoint dict at ``path``, checked for :data:`REQUIRED_KEYS`.
    ``trust``: allow a full (pickle) load where a weights-only load refuses."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: checkpoint file does not exist" if not p.exists() else f"{p}: not a file")
    with open(p, "rb") as f:
        head = f.read(4)
    # torch.save writes a zip archive (a legacy one, a pickle stream: PROTO opcode 0x80 first). Told apart here,
    # since a weights-only load refuses both a foreign file and a checkpoint holding unsafe objects with the same
    # UnpicklingError, and only the second is worth --trust-checkpoint.
    if not (zipfile.is_zipfile(p) or head[:1] == b"\x80"):
        raise CheckpointError(f"{p}: not a torch checkpoint (neither the zip archive torch.save writes nor a "
                              f"legacy pickle; it starts with {head!r})")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=not trust)
    except pickle.UnpicklingError as e:
        raise CheckpointError(f"{p}: a safe (weights-only) load refuses this checkpoint ({one_line(e)}); "
                              "pass --trust-checkpoint if you trust the file") from None
    except Exception as e:  # torch raises many types for a file that is not a checkpoint
        raise CheckpointError(f"{p}: not a readable torch checkpoint ({type(e).__name__}: "
                              f"{str(e).strip().splitlines()[0] if str(e).strip() else ''})") from None
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"{p}: checkpoint is a {type(ckpt).__name__}, expected a dict with keys "
                              f"{', '.join(REQUIRED_KEYS)}")
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise CheckpointError(f"{p}: checkpoint lacks key(s) {', '.join(missing)} "
                              f"(expected {', '.join(REQUIRED_KEYS)})")
    for key, tp in _REQUIRED_TYPES:
        if not isinstance(ckpt[key], tp) or isinstance(ckpt[key], bool):
            raise CheckpointError(f"{p}: checkpoint key {key!r} is a {type(ckpt[key]).__name__}, "
                                  f"expected {tp.__name__}")
    return ckpt


def read_resumable(path: str | Path) -> dict:
    """A ``last`` checkpoint of this trainer (:data:`CHECKPOINT_FORMAT`)."""
    ck = read_checkpoint(path)
    p = Path(path)
    if ck.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{p}: not a {CHECKPOINT_FORMAT} checkpoint")
    if ck.get("kind") != "last":
        raise CheckpointError(f"{p}: a {ck.get('kind')!r} checkpoint (no optimiser state); resume from last.pt")
    return ck


def config_with_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> Config:
    """A checkpoint's ``config`` with ``section.key=value`` overrides applied
    (as :func:`~thermalsynth_torch.config.load_config` applies them to a file)."""
    data = dict(data)
    for ov in overrides:
        data = _deep_merge(data, parse_override(ov))
    return config_from_dict(data)


@dataclasses.dataclass
class LoadedCheckpoint:
    """A rebuilt detector (eval mode, on ``device``) and its resolved config."""

    path: Path
    model: torch.nn.Module
    model_name: str
    num_classes: int
    in_channels: int
    config: Config
    device: torch.device


def _strip_prefixes(state: Mapping[str, Any]) -> dict:
    """Drop the wrappers' key prefixes (DDP ``module.``, ``torch.compile``'s
    ``_orig_mod.``) so a wrapped model's state dict loads into a bare one."""
    state = dict(state)
    for prefix in ("module.", "_orig_mod."):
        if state and all(k.startswith(prefix) for k in state):
            state = {k[len(prefix):]: v for k, v in state.items()}
    return state


def load_detector(path: str | Path, overrides: Sequence[str] = (), device: str = "auto",
                  trust: bool = False) -> LoadedCheckpoint:
    """Rebuild the detector of a checkpoint; ``overrides`` are
    ``section.key=value`` applied on top of the checkpoint's own config;
    ``device`` as ``--device`` (:func:`~thermalsynth_torch.distributed.resolve_device`)."""
    p = Path(path)
    ckpt = read_checkpoint(p, trust)
    try:
        cfg = config_with_overrides(ckpt["config"], overrides)
    except ConfigError as e:
        raise CheckpointError(f"{p}: config: {e}") from None
    try:
        model = build_model(ckpt["model_name"], ckpt["num_classes"], ckpt["in_channels"])
    except Exception as e:  # a custom factory may raise anything
        raise CheckpointError(f"{p}: cannot rebuild model {ckpt['model_name']!r}: {e}") from None
    state = _strip_prefixes(ckpt["model"])
    # The trainer saves the backbone's state dict; a whole FallDetector's state dict loads as well.
    target = model if any(k.startswith("backbone.") for k in state) else model.backbone
    missing, unexpected = target.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise CheckpointError(f"{p}: weights do not fit {ckpt['model_name']!r} with {ckpt['num_classes']} classes "
                              f"and {ckpt['in_channels']} input frames: {len(missing)} missing (e.g. "
                              f"{missing[:2]}), {len(unexpected)} unexpected keys (e.g. {unexpected[:2]})")
    if cfg.clip.n_frames != ckpt["in_channels"]:
        raise CheckpointError(f"{p}: config clip.n_frames {cfg.clip.n_frames} differs from the model's "
                              f"in_channels {ckpt['in_channels']}")
    dev = resolve_device(device, key="--device")
    model.to(dev).eval()
    return LoadedCheckpoint(p, model, ckpt["model_name"], ckpt["num_classes"], ckpt["in_channels"], cfg, dev)
