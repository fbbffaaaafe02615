"""What the training recipe can still buy against what more clips buy, on the
clips of one config, scored on its validation split and on the real composites.

Generates once (two DataLoader workers, one torch thread each) ``--train``
training clips of ``--config`` (epoch 0 of its training split), ``--score``
clips of its validation split, and ``--real`` clips of its test split
composited onto the real frames of ``--real-dir`` under the ``still`` and
``shaken`` conditions of ``evaluate.py --real-backgrounds``
(:mod:`thermalsynth_torch.realeval`). Then trains each variant on them with
the config's recipe (optimizer, learning rate and schedule, weight decay,
batch) on the schedule of ``train.passes: auto`` with
``train.replays_per_fresh``: each training clip streamed once in order, each
fresh batch followed by that many batches replayed from the clips seen so far,
the learning rate following the fresh batches. One epoch: the onecycle runs
over this one store (the quick run has two, 20,000 clips).

Variants (``--variants``):

* ``base``: the config's model and recipe;
* ``photo``: each training batch with a per-clip gain (x0.8-1.25), gamma
  (x0.8-1.25) and offset (+-15.3 levels) before the step: the trainer's
  ``train.augment_*`` (:mod:`thermalsynth_torch.augment`);
* ``shift`` (this benchmark only): each training clip moved by up to 3 px each way (edges repeated);
* ``photo_shift``: both; ``flip``: half the clips mirrored left-right (puts
  the quay on the other side: not a view the camera has);
* ``width12``: ``small_cnn`` at width 12 (1.5x the channels, 2.2x the
  parameters); ``full_res``: ``small_cnn_full_res``;
* ``wd05``: weight decay 0.05 instead of the config's;
* ``ema``: the ``base`` training, scored also with exponential moving
  averages of its weights and batch-norm statistics (decays 0.99, 0.995,
  0.998 per step; ``torch.optim.swa_utils.AveragedModel``): rows ``ema_raw``
  (the run's own weights: the ``base`` row's, bit for bit) and ``ema0.99``
  ... (their training seconds include the three averages' updates);
* ``hard_replay``: half of each replayed batch drawn with probability in
  proportion to each seen clip's last loss (from its fresh step or its last
  replay), half uniformly as in ``base``: the replays spent on the clips the
  model gets wrong (prioritised replay), the steps the same;
* ``hard_replay_is``: the same draws, each replayed clip's loss weighted by
  the chance a uniform draw gives it against the chance the mixed draw gave
  it (the importance weights of prioritised replay, normalised to at most 1
  in the batch), so the expected gradient is the uniform one's;
* ``replays4``: 4 replayed batches after each fresh one instead of the
  config's ``train.replays_per_fresh``: more steps on the same clips;
* ``fall_map`` / ``fall_map3``: the auxiliary fall-map loss
  (``train.fall_map_weight`` 1 or 3, :mod:`thermalsynth_torch.fall_map`: a
  1x1 conv on the detector's features at 1/8 of the input predicts where the
  falling person's pixels are), the steps the same;
* ``fall_map10``: ``train.fall_map_weight`` 10; ``fall_map3_pw30`` /
  ``fall_map3_pw100`` / ``fall_map10_pw30``: weight 3 or 10 with
  ``train.fall_map_pos_weight`` 30 or 100;
* ``fall_map_quarter``: the fall map read at 1/4 of the input (``small_cnn``'s
  ``backbone.12``, 32 channels) instead of 1/8; ``fall_map_last`` /
  ``fall_map3_last``: read at 1/16 (``backbone.23``, the 64 channels the
  classifier's global pooling reads), weight 1 or 3; ``fall_map_pw3`` /
  ``fall_map_pw30`` / ``fall_map_pw100``: ``train.fall_map_pos_weight`` 3, 30 or 100 instead of the
  config's; ``fall_map_lr6`` / ``fall_map_lr15``: the fall map with
  ``train.lr`` 0.006 or 0.0015; ``fall_map_width12``: the fall map on
  ``small_cnn`` at width 12; ``fall_map_pw30_r4``: pos weight 30 with 4
  replayed batches after each fresh one instead of the config's;
  ``fall_map_pw30_cl``: pos weight 30 in channels_last (``train.channels_last``,
  as the quick config trains; the other variants train in the default
  layout); ``fall_map_pw30_cl_bf16``: the same with bfloat16 autocast
  (``train.amp``) in training; ``fall_map_pw30_full_res``: ``fall_map_pw30_cl``
  on ``small_cnn_full_res``; ``scene_map_pw30``: ``fall_map_pw30_cl`` with the
  head predicting every channel of the scene map
  (``train.fall_map_classes``: the falling person, people not falling, gulls,
  floating objects, boats, glints; :func:`~thermalsynth_torch.fall_map.scene_map`)
  instead of the fall's alone; ``person_map_pw30``: the fall's and the people
  not falling; every variant is scored in
  float32, as ``evaluate.py`` scores;
* ``focal``: the focal loss (gamma 2: each clip's cross-entropy times
  (1 - p_true)^2) instead of the cross-entropy, the steps the same;
* ``data_half`` / ``data_quarter``: the first 1/2 or 1/4 of the training clips
  with proportionally more replays, so the same steps as ``base`` on less
  data: how accuracy grows with the number of distinct clips.

Prints a table and writes ``--out`` (default
benchmarks/results/recipe_variants.json).

    python benchmarks/recipe_variants.py [--config configs/quick.yaml] [--train 10000] [--score 1500]
        [--real 1000] [--real-dir ../shared/data/ltd] [--seeds 0] [--variants base photo ...] [--cache DIR]
        [--also-val DIR] [--set KEY=VALUE ...] [--train-set KEY=VALUE ...] [--save DIR]

``--train-set`` (repeatable) changes the training clips only, through the
config's ``dataset.train_overrides`` (the validation and real-composite clips
stay the config's; a ``--cache`` of the same config without them can lend
its val / still / shaken files, e.g. by symlinks, since they are the same).
``--set`` (repeatable) changes the config every clip set is made with, e.g.
``--set background.n_clips=256 --set dataset.background_cache=256`` (the
backgrounds before this stop: 256 procedural clips shared by every split);
a ``--cache`` records the config and overrides it was made with and refuses
others. ``--also-val DIR`` scores the validation clips of another cache too
(as ``val_other``).

``--cache DIR`` keeps the generated clips (``{set}_x.npy``, ``{set}_y.npy``,
``{set}_meta.json``; 0.64 GB per 10,000 clips) and reads them back when they
are there. The machine is shared: the training seconds are for ratios within
one run.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch.augment import PhotometricJitter  # noqa: E402
from thermalsynth_torch.checkpoint import checkpoint_dict  # noqa: E402
from thermalsynth_torch.config import Config  # noqa: E402
from thermalsynth_torch.dataset import ThermalSynthDataset  # noqa: E402
from thermalsynth_torch.fall_map import (  # noqa: E402
    MAP_CLASSES,
    FallMapHead,
    WithFallMap,
    fall_map_loss,
    fall_map_targets,
    map_channels,
)
from thermalsynth_torch.models import FallDetector, build_model, small_cnn, small_cnn_full_res  # noqa: E402
from thermalsynth_torch.realeval import condition_config  # noqa: E402
from thermalsynth_torch.trainer import autocast, learning_rate, make_optimizer, prepare  # noqa: E402

VARIANTS: dict[str, dict] = {
    "base": {},
    "photo": {"augment": ("photo",)},
    "shift": {"augment": ("shift",)},
    "photo_shift": {"augment": ("photo", "shift")},
    "flip": {"augment": ("flip",)},
    "width12": {"model": lambda: small_cnn(2, 3, width=12)},
    "full_res": {"model": lambda: small_cnn_full_res(2, 3)},
    "wd05": {"weight_decay": 0.05},
    "ema": {"ema": (0.99, 0.995, 0.998)},
    "hard_replay": {"replay": "loss"},
    "hard_replay_is": {"replay": "loss", "importance_weights": True},
    "focal": {"focal_gamma": 2.0},
    "fall_map": {"fall_map_weight": 1.0},
    "fall_map3": {"fall_map_weight": 3.0},
    "fall_map_quarter": {"fall_map_weight": 1.0, "fall_map_layer": "backbone.12"},
    "fall_map_last": {"fall_map_weight": 1.0, "fall_map_layer": "backbone.23"},
    "fall_map3_last": {"fall_map_weight": 3.0, "fall_map_layer": "backbone.23"},
    "fall_map_pw3": {"fall_map_weight": 1.0, "fall_map_pos_weight": 3.0},
    "fall_map_pw30": {"fall_map_weight": 1.0, "fall_map_pos_weight": 30.0},
    "fall_map10": {"fall_map_weight": 10.0},
    "fall_map3_pw30": {"fall_map_weight": 3.0, "fall_map_pos_weight": 30.0},
    "fall_map3_pw100": {"fall_map_weight": 3.0, "fall_map_pos_weight": 100.0},
    "fall_map10_pw30": {"fall_map_weight": 10.0, "fall_map_pos_weight": 30.0},
    "fall_map_pw30_r4": {"fall_map_weight": 1.0, "fall_map_pos_weight": 30.0, "replays": 4},
    "fall_map_pw30_cl": {"fall_map_weight": 1.0, "fall_map_pos_weight": 30.0, "channels_last": True},
    "fall_map_pw30_cl_bf16": {"fall_map_weight": 1.0, "fall_map_pos_weight": 30.0, "channels_last": True,
                              "amp": True},
    "fall_map_pw100": {"fall_map_weight": 1.0, "fall_map_pos_weight": 100.0},
    "fall_map_lr6": {"fall_map_weight": 1.0, "lr": 0.006},
    "fall_map_lr15": {"fall_map_weight": 1.0, "lr": 0.0015},
    "fall_map_width12": {"fall_map_weight": 1.0, "model": lambda: small_cnn(2, 3, width=12)},
    "scene_map_pw30": {"fall_map_weight": 1.0, "fall_map_pos_weight": 30.0, "channels_last": True,
                       "map_classes": MAP_CLASSES},
    "person_map_pw30": {"fall_map_weight": 1.0, "fall_map_pos_weight": 30.0, "channels_last": True,
                        "map_classes": ("fall", "person")},
    "fall_map_pw30_full_res": {"fall_map_weight": 1.0, "fall_map_pos_weight": 30.0, "channels_last": True,
                               "model": lambda: small_cnn_full_res(2, 3)},
    "replays4": {"replays": 4},
    "data_half": {"data_share": 2},
    "data_quarter": {"data_share": 4},
}
SHIFT_PX = 3
CPU = torch.device("cpu")
PHOTO = PhotometricJitter(gain=(0.8, 1.25), gamma=(0.8, 1.25), offset_levels=(-0.06 * 255, 0.06 * 255))
"""``photo``: ``train.augment_gain: [0.8, 1.25]``, ``augment_gamma: [0.8, 1.25]``, ``augment_offset: [-15.3, 15.3]``."""


# --------------------------------------------------------------------------- clips


def _collate(batch):
    clips, labels, *fall_maps, metas = zip(*batch, strict=True)
    return (torch.stack([(torch.as_tensor(c) * 255).round().to(torch.uint8) for c in clips]),
            torch.as_tensor(labels),
            [(m["kind"], m["phase"], bool(m["mannequin"]), int(m["visible_px"]), float(m["visible_contrast"]))
             for m in metas], *(torch.stack(f) for f in fall_maps))


def _one_thread(_worker_id: int) -> None:
    torch.set_num_threads(1)


def generate(cfg: Config, split: str, n: int, fall_maps: bool = False, scene_maps: bool = False) -> tuple:
    """``n`` clips of ``split`` as uint8 levels (N, T, H, W), their labels and
    ``(kind, phase, mannequin, visible_px, visible_contrast)``; with
    ``fall_maps`` also their fall maps, bool (N, H, W); with ``scene_maps``
    their scene maps instead, bool (N, len(MAP_CLASSES), H, W)."""
    ds = ThermalSynthDataset(cfg, split=split, num_samples=n, return_meta=True, block=32,
                             return_fall_map=list(MAP_CLASSES) if scene_maps else fall_maps)
    dl = torch.utils.data.DataLoader(ds, batch_size=32, num_workers=2, collate_fn=_collate,
                                     multiprocessing_context="fork", worker_init_fn=_one_thread)
    xs, ys, metas, fms = [], [], [], []
    for x, y, m, *fm in dl:
        xs.append(x)
        ys.append(y)
        metas += m
        fms += fm
    out = (torch.cat(xs).numpy(), torch.cat(ys).numpy(), metas)
    return (*out, torch.cat(fms).numpy()) if fall_maps or scene_maps else out


def cache_files(folder: Path, name: str) -> list[Path]:
    """The clips, labels and metadata files of set ``name`` in a ``--cache``
    folder (and the fall maps of the training set)."""
    return [folder / f"{name}_{k}" for k in ("x.npy", "y.npy", "meta.json", *(("fall_map.npy",) * (name == "train")))]


def scene_maps(cfg: Config, args: argparse.Namespace, sets: dict) -> np.ndarray:
    """The training clips' scene maps, bits packed along the last axis (N, C, H, ceil(W / 8)):
    from ``--cache`` (``train_scene_map.npy``) or made by generating the training clips again,
    which must give the same clips (the scene map draws nothing)."""
    path = None if args.cache is None else args.cache / "train_scene_map.npy"
    w = sets["train"][0].shape[-1]
    if path is not None and path.exists():
        packed = np.load(path)
        if packed.shape[:2] != (args.train, len(MAP_CLASSES)) or not np.array_equal(
                np.unpackbits(packed[:, 0], axis=-1, count=w).astype(bool), sets["train"][3]):
            raise SystemExit(f"--cache {args.cache}: {path.name} holds {packed.shape[:2]} maps that are not the "
                             f"{args.train} training clips' x {len(MAP_CLASSES)} classes: delete it to make them again")
        return packed
    t0 = time.perf_counter()
    x, y, _, maps = generate(cfg, "train", args.train, scene_maps=True)
    if not (np.array_equal(x, sets["train"][0]) and np.array_equal(y, sets["train"][1])
            and np.array_equal(maps[:, 0], sets["train"][3])):
        raise SystemExit("the training clips made with scene maps differ from those without: the scene map "
                         "must not change a sample")
    packed = np.packbits(maps, axis=-1)
    print(f"generated the scene maps of {args.train} training clips in {time.perf_counter() - t0:.0f} s "
          "(the same clips as without)", flush=True)
    if path is not None:
        tmp = path.with_name(path.stem + ".tmp.npy")
        np.save(tmp, packed)
        os.replace(tmp, path)  # an interrupted run leaves no half-written cache
    return packed


def read_cached(files: list[Path]) -> tuple:
    return (np.load(files[0]), np.load(files[1]), json.loads(files[2].read_text()), *map(np.load, files[3:]))


def clip_sets(cfg: Config, args: argparse.Namespace) -> dict[str, tuple[np.ndarray, np.ndarray, list]]:
    """The training, validation and (where ``--real-dir`` exists) real-composite sets, from the cache or made."""
    # the library's own mechanism: the training split applies dataset.train_overrides, the others do not
    train_cfg = load_config(args.config, [*args.overrides, "dataset.train_overrides="
                                          + json.dumps(args.train_overrides)]) if args.train_overrides else cfg
    todo = {"train": (train_cfg, "train", args.train), "val": (cfg, "val", args.score)}
    if Path(args.real_dir).is_dir():
        for cond in ("still", "shaken"):
            todo[cond] = (condition_config(cfg, args.real_dir, cond), "test", args.real)
    else:
        print(f"--real-dir {args.real_dir}: not a folder; scoring on the validation split only")
    if args.cache is not None:
        made_with = {"config": str(Path(args.config).resolve()), "overrides": list(args.overrides)}
        if args.train_overrides:
            made_with["train_overrides"] = list(args.train_overrides)
        stamp = args.cache / "made_with.json"
        if stamp.exists() and json.loads(stamp.read_text()) != made_with:
            raise SystemExit(f"--cache {args.cache}: its clips were made with {stamp.read_text().strip()}, "
                             f"not {json.dumps(made_with)}: use another --cache")
        args.cache.mkdir(parents=True, exist_ok=True)
        stamp.write_text(json.dumps(made_with))
    out = {}
    for name, (c, split, n) in todo.items():
        files = cache_files(args.cache, name) if args.cache else None
        if files and all(f.exists() for f in files):
            out[name] = read_cached(files)
            if len(out[name][1]) != n:
                raise SystemExit(f"--cache {args.cache}: {name} holds {len(out[name][1])} clips, not {n}")
        else:
            t0 = time.perf_counter()
            out[name] = generate(c, split, n, fall_maps=name == "train")
            print(f"generated {n} {name} clips in {time.perf_counter() - t0:.0f} s", flush=True)
            if files:
                args.cache.mkdir(parents=True, exist_ok=True)
                x, y, meta, *fall_map = out[name]
                np.save(files[0], x)
                np.save(files[1], y)
                files[2].write_text(json.dumps(meta))
                for f, a in zip(files[3:], fall_map, strict=True):
                    np.save(f, a)
    return out


# --------------------------------------------------------------------------- augmentation


def augment(x: torch.Tensor, kinds: tuple[str, ...], gen: torch.Generator) -> torch.Tensor:
    """``x`` (B, T, H, W) in [0, 1] with the ``kinds`` of augmentation drawn per clip from ``gen``."""
    n = x.shape[0]
    if "flip" in kinds:
        x = torch.where((torch.rand(n, generator=gen) < 0.5)[:, None, None, None], x.flip(-1), x)
    if "photo" in kinds:
        x = PHOTO(x, gen)
    if "shift" in kinds:
        h, w = x.shape[-2:]
        padded = F.pad(x, (SHIFT_PX,) * 4, mode="replicate")
        dy, dx = (torch.randint(0, 2 * SHIFT_PX + 1, (n,), generator=gen) for _ in range(2))
        x = torch.stack([padded[i, :, dy[i]:dy[i] + h, dx[i]:dx[i] + w] for i in range(n)])
    return x


# --------------------------------------------------------------------------- train and score


def train_and_score(name: str, seed: int, cfg: Config, sets: dict, save: Path | None = None) -> list[dict]:
    """Train variant ``name`` with ``seed`` on ``sets["train"]`` and score it on the
    other sets; with ``save`` also write its detector there as a checkpoint
    ``evaluate.py`` reads (``{name}_seed{seed}.pt``; the config's own model only)."""
    spec = VARIANTS[name]
    tc = cfg.train
    for key in ("weight_decay", "lr", "fall_map_pos_weight"):
        if key in spec:
            tc = dataclasses.replace(tc, **{key: spec[key]})
    replays = spec.get("replays", tc.replays_per_fresh if tc.replays_per_fresh is not None else 4)
    share = spec.get("data_share", 1)
    torch.manual_seed(seed)
    if "model" in spec:
        model = FallDetector(spec["model"](), name, tc.num_classes, cfg.clip.n_frames)
    else:
        model = build_model(tc.model, tc.num_classes, cfg.clip.n_frames)
    head = None
    trained: nn.Module = model
    channels = map_channels(spec.get("map_classes", True))
    if "fall_map_weight" in spec:
        head = FallMapHead(model, spec.get("fall_map_layer", "auto"), tuple(sets["train"][0].shape[1:]),
                           maps=1 if channels is None else len(channels))
        trained = WithFallMap(model, head)
    channels_last, amp = spec.get("channels_last", False), spec.get("amp", False)
    if channels_last:
        trained = trained.to(memory_format=torch.channels_last)
    opt = make_optimizer(trained, tc)
    averages = {f"ema{d:g}": AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(d), use_buffers=True)
                for d in spec.get("ema", ())}
    x_all, y_all, _, fall_maps = sets["train"]
    n_clips = len(y_all) // share
    x, y = torch.from_numpy(x_all[:n_clips]), torch.from_numpy(y_all[:n_clips])
    if head is not None and channels is not None:
        w = x_all.shape[-1]
        packed = sets["train_scene_map"]
        targets = torch.cat([fall_map_targets(torch.from_numpy(np.unpackbits(
            packed[i:i + 500][:, list(channels)], axis=-1, count=w).astype(bool)), head.size) > 0.5
            for i in range(0, n_clips, 500)])
    elif head is not None:
        targets = torch.cat([fall_map_targets(torch.from_numpy(fall_maps[i:i + 1000]), head.size) > 0.5
                             for i in range(0, n_clips, 1000)])  # in chunks: 0.2 GB of maps, not 0.85 as float32
    b = tc.batch_size
    fresh = n_clips // b
    per_fresh = (1 + replays) * share  # the same steps as base on 1/share of the clips
    gen = torch.Generator().manual_seed(seed + 1000)
    last_loss = torch.zeros(n_clips)
    model.train()
    t0 = time.perf_counter()
    for f in range(fresh):
        for group in opt.param_groups:
            group["lr"] = learning_rate(tc, f, fresh)
        for r in range(per_fresh):
            weights = None
            if r == 0:
                idx = torch.arange(f * b, (f + 1) * b)
            elif spec.get("replay") == "loss":
                half = b // 2
                by_loss = torch.multinomial(last_loss[:(f + 1) * b] + 1e-6, b - half, replacement=True,
                                            generator=gen)
                idx = torch.cat([torch.randint(0, (f + 1) * b, (half,), generator=gen), by_loss])
                if spec.get("importance_weights"):
                    # the batch is a draw from the mixture q_i = (1/N + p_i) / 2: weight 1/(N q_i), at most 1
                    p_loss = last_loss[:(f + 1) * b] + 1e-6
                    p_loss = p_loss / p_loss.sum()
                    w = 1.0 / (0.5 + 0.5 * len(p_loss) * p_loss[idx])
                    weights = w / w.max()
            else:
                idx = torch.randint(0, (f + 1) * b, (b,), generator=gen)
            xb = x[idx].float() / 255
            if "augment" in spec:
                xb = augment(xb, spec["augment"], gen)
            xb = prepare(xb, channels_last)
            with autocast(CPU, amp):
                if head is None:
                    logits = model(xb)
                else:
                    logits, maps = trained(xb)
            logits = logits.float()
            per_clip = nn.functional.cross_entropy(logits, y[idx], reduction="none")
            last_loss[idx] = per_clip.detach()
            if "focal_gamma" in spec:
                # focal loss: (1 - p_true)^gamma down-weights the clips already got right
                per_clip = per_clip * (1 - torch.exp(-per_clip)) ** spec["focal_gamma"]
            loss = per_clip.mean() if weights is None else (per_clip * weights).sum() / weights.sum()
            if head is not None:
                loss = loss + spec["fall_map_weight"] * fall_map_loss(maps.float(), targets[idx].float(),
                                                                      tc.fall_map_pos_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            for avg in averages.values():
                avg.update_parameters(model)
    seconds = time.perf_counter() - t0
    if save is not None and "model" not in spec:
        save.mkdir(parents=True, exist_ok=True)
        torch.save(checkpoint_dict("best", model.backbone, tc.model, tc.num_classes, cfg.clip.n_frames, cfg, epoch=0,
                                   best_val_acc=0.0), save / f"{name}_seed{seed}.pt")
    rows = []
    for label, net in [(f"{name}_raw" if averages else name, model), *averages.items()]:
        rows.append(score(net, label, seed, sets, {"train_clips": n_clips, "steps": fresh * per_fresh,
                                                   "train_seconds": seconds}))
    return rows


def score(model: nn.Module, name: str, seed: int, sets: dict, extra: dict) -> dict:
    row = {"variant": name, "seed": seed, "params": sum(p.numel() for p in model.parameters()), **extra}
    model.eval()
    with torch.no_grad():
        for set_name, clips in sets.items():
            if set_name in ("train", "train_scene_map"):
                continue
            xs, ys, metas = clips
            xt = torch.from_numpy(xs)
            prob = torch.cat([torch.softmax(model(xt[i:i + 250].float() / 255), 1)[:, 1]
                              for i in range(0, len(xt), 250)]).numpy()
            row[set_name] = scores(prob >= 0.5, ys, metas)
    return row


def scores(pred: np.ndarray, y: np.ndarray, metas: list) -> dict:
    """Accuracy, sensitivity, specificity, the after-entry and mannequin falls found, false alarms on empty water."""
    fall = y == 1
    kind = np.array([m[0] for m in metas])
    phase = np.array([m[1] for m in metas])
    mannequin = np.array([m[2] for m in metas], bool)

    def share(sel: np.ndarray) -> float | None:
        return float(pred[sel].mean()) if sel.any() else None
    alarms = share(~fall)
    return {"accuracy": float((pred == y).mean()), "sensitivity": share(fall),
            "specificity": None if alarms is None else 1 - alarms,
            "after_entry_found": share(fall & (phase == "after_entry")), "mannequin_found": share(fall & mannequin),
            "n_after_entry": int((fall & (phase == "after_entry")).sum()), "n_mannequin": int((fall & mannequin).sum()),
            "false_alarms_empty": int(pred[kind == "empty"].sum()), "n_empty": int((kind == "empty").sum())}


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "quick.yaml"))
    ap.add_argument("--train", type=int, default=10000)
    ap.add_argument("--score", type=int, default=1500, help="validation clips")
    ap.add_argument("--real", type=int, default=1000, help="real-composite clips per condition")
    ap.add_argument("--real-dir", default=str(ROOT.parent / "shared" / "data" / "ltd"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--also-val", type=Path, metavar="DIR",
                    help="also score the validation clips of another --cache DIR (as val_other): e.g. those of "
                         "the config without the overrides")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for every clip set (repeatable); a --cache remembers them")
    ap.add_argument("--train-set", dest="train_overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for the training clips only (repeatable), after the --set ones: the "
                         "validation and real-composite clips stay those of the config (e.g. more hard negatives "
                         "in training, scored on the config's own mix)")
    ap.add_argument("--save", type=Path, metavar="DIR",
                    help="keep each trained detector as DIR/{variant}_seed{seed}.pt (evaluate.py reads it; its "
                         "config is the one the clips were made with)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "recipe_variants.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(args.config, args.overrides)
    sets = clip_sets(cfg, args)
    if any("map_classes" in VARIANTS[v] for v in args.variants):
        sets["train_scene_map"] = scene_maps(cfg, args, sets)
    if args.also_val is not None:
        files = cache_files(args.also_val, "val")
        if not all(f.is_file() for f in files):
            raise SystemExit(f"--also-val {args.also_val}: needs val_x.npy, val_y.npy and val_meta.json there")
        sets["val_other"] = read_cached(files)
    torch.set_num_threads(2)
    cols = [s for s in ("val", "val_other", "still", "shaken") if s in sets]
    print(f"{'variant':13s} seed  steps  train s | " + " | ".join(
        f"{c}: acc sens spec after mann FA" for c in cols), flush=True)
    rows = []
    for seed in args.seeds:
        for name in args.variants:
            for r in train_and_score(name, seed, cfg, sets, args.save):
                r["overrides"] = list(args.overrides)
                if args.train_overrides:
                    r["train_overrides"] = list(args.train_overrides)
                rows.append(r)
                cells = [" ".join(_pct(r[c][k]) for k in ("accuracy", "sensitivity", "specificity",
                                                            "after_entry_found", "mannequin_found"))
                         + f" {r[c]['false_alarms_empty']}/{r[c]['n_empty']}" for c in cols]
                print(f"{r['variant']:13s} {seed:4d} {r['steps']:6d} {r['train_seconds']:8.0f} | "
                      + " | ".join(cells), flush=True)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps({"meta": {
                "config": args.config, "overrides": args.overrides, "train_overrides": args.train_overrides,
                "also_val": None if args.also_val is None else str(args.also_val), "train": args.train,
                "score_val": args.score, "real": args.real,
                "real_dir": args.real_dir if "still" in sets else None, "torch": torch.__version__,
                "threads": torch.get_num_threads(), "threshold": 0.5}, "rows": rows}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
