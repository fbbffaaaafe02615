"""Train a fall detector on clips streamed from :class:`ThermalSynthDataset`
(paper 3.5, 4.3): the command line of :class:`~thermalsynth_torch.trainer.Trainer`.

    python train.py --config configs/paper_alexnet.yaml [section.key=value ...] [--resume CKPT]
    python -m thermalsynth_torch.train ...          (the same, from an installed package)
    torchrun --nproc_per_node N train.py ...         (DDP: nccl on GPU, gloo on CPU)

The stream, the files written and resume: :mod:`~thermalsynth_torch.trainer`;
the checkpoint format: :mod:`~thermalsynth_torch.checkpoint`. The resolved
config is printed once every input has been checked, and saved as
``config.yaml`` in ``train.out_dir``.

Exit codes: 0 done, 2 an input that cannot work (a one-line message naming the
key or file, printed before training starts), 130 / 143 stopped by SIGINT /
SIGTERM (single process: the step in progress completes and a mid-epoch
``last.pt`` is written first).
"""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

# The dataset's workers render with pyrender; EGL must be chosen before pyrender is imported.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import yaml  # noqa: E402

from .checkpoint import atomic_write_text, config_with_overrides, read_resumable  # noqa: E402
from .config import Config, ConfigError, load_config  # noqa: E402
from .distributed import Dist, SetupError, agree, cleanup, one_line, program_name, setup_distributed  # noqa: E402
from .models import canonical_model_name  # noqa: E402
from .trainer import EXIT_BAD_INPUT, EXIT_INTERRUPTED, Trainer, prepare_run  # noqa: E402

#: Config keys that may change on ``--resume`` without breaking the stream.
RESUME_FREE_KEYS = ("train.epochs", "train.out_dir", "train.device", "train.log_every", "train.test_size",
                    "train.num_workers", "train.amp", "train.channels_last", "train.torch_threads", "eval.")
#: Config keys whose change makes ``--resume`` meaningless (refused).
#: (``eval.threshold`` decides the validation accuracy that picks best.pt: a resumed run must compare
#: its epochs with the earlier ones' by the same rule.)
RESUME_FIXED_KEYS = ("seed", "train.batch_size", "dataset.epoch_size", "train.model", "train.num_classes",
                     "clip.n_frames", "eval.threshold")


def _prog() -> str:
    """The name this command was started by (``train.py`` or ``thermalsynth-train``)."""
    return program_name("train.py", "thermalsynth-train")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog=_prog(),
        description="Train a fall detector on streamed synthetic thermal clips.",
        epilog="Overrides are section.key=value (YAML values), e.g. train.epochs=5 train.model=resnet18. "
               "Multi-GPU / multi-process: torchrun --nproc_per_node N train.py ...")
    p.add_argument("--config", help="YAML config (default: the built-in defaults; with --resume: the "
                                    "checkpoint's config)")
    p.add_argument("--resume", metavar="CKPT", help="continue from a last.pt (same sample stream)")
    p.add_argument("--stop-after-steps", type=int, metavar="N",
                   help="stop after N training steps of this run, writing a mid-epoch last.pt")
    p.add_argument("overrides", nargs="*", metavar="section.key=value")
    args = p.parse_args(argv)
    if args.stop_after_steps is not None and args.stop_after_steps < 1:
        p.error("--stop-after-steps must be >= 1")
    return args


def resolve_config(args: argparse.Namespace) -> tuple[Config, dict | None]:
    """The run's config and, with ``--resume``, the checkpoint.

    With ``--resume`` the checkpoint's config is the base (``--config`` replaces
    it); overrides apply on top. Changing a key that defines the stream or the
    model (:data:`RESUME_FIXED_KEYS`) is refused; other changes are reported.
    A factory's move (:data:`~thermalsynth_torch.models.MOVED_FACTORIES`) is
    no change of ``train.model``.
    """
    ck = None
    if args.resume:
        try:
            ck = read_resumable(args.resume)
        except SetupError as e:
            raise SetupError(f"--resume: {e}") from None
    if ck is not None and args.config is None:
        cfg = config_with_overrides(ck["config"], args.overrides)
    else:
        cfg = load_config(args.config, args.overrides)
    if ck is not None:
        old, new = flat_keys(ck["config"]), flat_keys(cfg.to_dict())
        for flat in (old, new):
            if "train.model" in flat:
                flat["train.model"] = canonical_model_name(flat["train.model"])
        # A key the checkpoint predates, at its built-in default, is what the old run did: no change.
        defaults = flat_keys(load_config(None).to_dict())
        for key in sorted(k for k in new if old.get(k) != new[k] and (k in old or new[k] != defaults.get(k))):
            if key.startswith(RESUME_FIXED_KEYS):
                raise SetupError(f"{key}: {old.get(key)!r} in the checkpoint, {new[key]!r} now; resume needs the "
                                 "same value")
            if not key.startswith(RESUME_FREE_KEYS):
                print(f"warning: {key} changed since the checkpoint ({old.get(key)!r} -> {new[key]!r}): the "
                      "resumed run sees different samples than the uninterrupted one would", file=sys.stderr)
    return cfg, ck


def flat_keys(d: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flat_keys(v, key + "."))
        else:
            out[key] = v
    return out


class _ConfigDumper(yaml.SafeDumper):
    """Sections as blocks, lists (points, ranges, names) on one line."""


_ConfigDumper.add_representer(
    list, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True))


def config_yaml(cfg: Config) -> str:
    """The resolved config as YAML (loads back with :func:`load_config`)."""
    return yaml.dump(cfg.to_dict(), Dumper=_ConfigDumper, sort_keys=False, width=120)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point (also ``thermalsynth-train``); returns the exit code."""
    args = parse_args(argv)
    d: Dist | None = None
    try:
        cfg, ck = resolve_config(args)
        d = setup_distributed(cfg.train.device)
        model = agree(d, lambda: prepare_run(cfg, d, load_weights=ck is None))
        trainer = Trainer(cfg, d, model, resume=ck, stop_after_steps=args.stop_after_steps,
                          resume_path=args.resume)
    except (SetupError, ConfigError) as e:
        print(f"{_prog()}: error: {one_line(e)}", file=sys.stderr)
        cleanup(d)
        return EXIT_BAD_INPUT
    # Everything that can be checked before training is: now show what runs.
    if d.main:
        print(config_yaml(cfg), end="", flush=True)
        atomic_write_text(config_yaml(cfg), Path(cfg.train.out_dir) / "config.yaml")
    try:
        return trainer.run()
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        cleanup(d)


if __name__ == "__main__":
    sys.exit(main())
