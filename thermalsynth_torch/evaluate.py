"""Evaluate a trained fall detector on real footage and on the synthetic test
split (paper 4.1, 4.2, 5: Tables 2 and 3, Fig. 6).

``python evaluate.py --checkpoint FILE --data DIR ...`` (or ``python -m
thermalsynth_torch.evaluate``; see :func:`build_parser`); the checkpoint is
read by :func:`~thermalsynth_torch.checkpoint.load_detector`.
For each dataset it scores every clip with the fall probability
``softmax(logits)[:, 1]``, predicts a fall where that is ``>= threshold``
(:mod:`~thermalsynth_torch.metrics` conventions), and writes into ``--out``:

- ``<dataset>_metrics.json``: under ``metrics`` the layout every metrics
  file shares (:func:`~thermalsynth_torch.metrics.metrics_from_confusion`:
  counts, confusion matrix, accuracy, sensitivity, specificity as fractions,
  ``null`` where undefined, the threshold, the mean cross-entropy), how the
  threshold was chosen, skipped and ignored input, the paper's numbers;
- ``<dataset>_confusion.png``: the 2x2 confusion matrix like the paper's Fig. 6;
- ``<dataset>_predictions.csv``: one row per clip (id, label, score, pred);
- ``<dataset>_alarms.json`` (``sequences`` folders): the stacks read as a
  watch reads alarms (:mod:`~thermalsynth_torch.alarms`): per annotated fall
  whether it raised an alarm and how late, the false-alarm events and their
  rate per hour of footage outside the falls, under the rule ``--alarm K/N``
  (K of the last N stacks; events ``--alarm-gap`` seconds apart; ``--fps``)
  and under 1/1, 2/3 and 3/5;
- ``results.md`` / ``results.json``: Tables 2 and 3 in the paper's layout, our
  numbers beside the paper's, plus a per-dataset detail table;
- ``real_backgrounds.json`` / ``real_backgrounds.md`` with ``--real-backgrounds DIR``:
  the first ``--real-samples`` clips of the synthetic test split composited
  onto the stills of DIR, scored still and shaken, overall, per background and
  per motion kind, with the false-alarm rate on empty water
  (:mod:`~thermalsynth_torch.realeval`).

Threshold: ``--threshold T``; or ``--target-sensitivity S`` (or config
``eval.target_sensitivity``) with ``--val-data DIR|synthetic``: the highest
threshold whose sensitivity on the validation set is >= S
(:func:`~thermalsynth_torch.metrics.threshold_for_sensitivity`), then applied
unchanged to every test dataset; else config ``eval.threshold`` (0.5).

Exit status 0 on success, 2 with one ``evaluate.py: error: ...`` line for
bad input (naming the file; ``thermalsynth-evaluate: error: ...`` from the
installed console script) unless ``--skip-bad`` turns it into warnings.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import re
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from .alarms import AlarmRule, SequenceDecisions, parse_alarm_rule, score_alarms
from .checkpoint import LoadedCheckpoint, load_detector
from .config import Config, ConfigError
from .distributed import SetupError, program_name
from .metrics import CM_LAYOUT, CM_ROWS, binary_metrics, nan_to_none, percent, threshold_for_sensitivity
from .realdata import CHANNEL_ORDERS, DataError, FrameGeometry, Sample, open_folder

PAPER_COLUMNS = ("synthetic", "intentional_fall", "dummy")
COLUMN_TITLES = {"synthetic": "Synthetic", "intentional_fall": "Intentional Fall", "dummy": "Dummy"}
NETWORK_TITLES = {"alexnet": "AlexNet", "resnet18": "ResNet-18"}

PAPER_RESULTS: dict[str, dict[str, dict[str, float]]] = {
    # Tables 2 and 3 of the paper, fractions. Synthetic: accuracy only (Table 2).
    "alexnet": {
        "synthetic": {"accuracy": 0.9952},
        "intentional_fall": {"accuracy": 0.9870, "sensitivity": 1.0000, "specificity": 0.9800},
        "dummy": {"accuracy": 0.7500, "sensitivity": 0.4100, "specificity": 0.9800},
    },
    "resnet18": {
        "synthetic": {"accuracy": 0.9875},
        "intentional_fall": {"accuracy": 0.8961, "sensitivity": 0.9400, "specificity": 0.8800},
        "dummy": {"accuracy": 0.7500, "sensitivity": 0.5700, "specificity": 0.8800},
    },
}


class EvalError(Exception):
    """A problem that ends the run with exit status 2; one line, naming the file."""


# --------------------------------------------------------------------------- scoring


@dataclasses.dataclass
class Scores:
    """Per-clip fall probabilities, labels and ids of one dataset, in order,
    and the mean cross-entropy of the logits (None: not computed)."""

    scores: np.ndarray  # float64 (N,), fall probability in [0, 1]
    labels: np.ndarray  # int64 (N,)
    idents: list[str]
    loss: float | None = None


def _batches(samples: Iterable[Sample], batch_size: int) -> Iterator[tuple[torch.Tensor, list[int], list[str]]]:
    buf: list[Sample] = []
    for s in samples:
        buf.append(s)
        if len(buf) == batch_size:
            yield torch.from_numpy(np.stack([b.clip for b in buf])), [b.label for b in buf], [b.ident for b in buf]
            buf = []
    if buf:
        yield torch.from_numpy(np.stack([b.clip for b in buf])), [b.label for b in buf], [b.ident for b in buf]


@torch.inference_mode()
def score_batches(model: torch.nn.Module, batches: Iterable[tuple[torch.Tensor, Sequence[int], Sequence[str]]],
                  device: torch.device) -> Scores:
    """Fall probability ``softmax(logits)[:, 1]`` of every clip (float64)
    and the mean cross-entropy (as the trainer's validation loss)."""
    scores, labels, idents, loss_sum = [], [], [], 0.0
    for x, y, ids in batches:
        logits = model(x.to(device, torch.float32)).float()
        scores.append(torch.softmax(logits, dim=1)[:, 1].double().cpu().numpy())
        y = [int(v) for v in y]
        loss_sum += torch.nn.functional.cross_entropy(logits, torch.tensor(y, device=logits.device),
                                                      reduction="sum").item()
        labels += y
        idents += list(ids)
    s = np.concatenate(scores) if scores else np.zeros(0, np.float64)
    return Scores(s, np.asarray(labels, np.int64), idents, loss_sum / len(labels) if labels else None)


class _IndexedSynth(torch.utils.data.Dataset):
    """Map-style view of a split: ``(clip, label, index)``, so that a DataLoader
    with workers keeps each clip's index (its id in the predictions)."""

    def __init__(self, cfg: Config, split: str, n: int) -> None:
        from .dataset import ThermalSynthDataset

        self.ds = ThermalSynthDataset(cfg, split=split, num_samples=n)

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int):
        clip, label = self.ds.sample(i)
        return clip, label, i


def synthetic_batches(cfg: Config, split: str, n: int, batch_size: int, workers: int = 0):
    """Batches ``(clips, labels, ids)`` of the first ``n`` samples of a synthetic split."""
    loader = torch.utils.data.DataLoader(_IndexedSynth(cfg, split, n), batch_size=batch_size,
                                         num_workers=workers, shuffle=False)
    for x, y, idx in loader:
        yield x, y.tolist(), [f"{split}:{int(i)}" for i in idx]


# --------------------------------------------------------------------------- datasets


@dataclasses.dataclass
class DatasetSpec:
    """One dataset to evaluate: a folder (``root``) or the synthetic split (``root`` None)."""

    name: str
    root: Path | None
    format: str = "auto"
    n_synthetic: int = 0
    split: str = "test"


@dataclasses.dataclass
class DatasetResult:
    """What the reports need about one evaluated dataset."""

    key: str
    spec: DatasetSpec
    column: str | None
    scores: Scores
    metrics: dict
    info: dict
    alarms: list[dict] | None = None  # sequences: sequence_alarms under each rule, the chosen one first


def paper_column(name: str) -> str | None:
    """The paper's column for a dataset name: ``intentional_fall``, ``dummy``,
    ``synthetic`` or ``None`` (by substring, case and ``-``/space insensitive)."""
    n = re.sub(r"[\s\-]+", "_", name.strip().lower())
    if "intentional_fall" in n or "intentionalfall" in n or n == "if":
        return "intentional_fall"
    if "dummy" in n or "mannequin" in n:
        return "dummy"
    if "synthetic" in n or "thermalsynth" in n:
        return "synthetic"
    return None


def _file_key(name: str, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "dataset"
    key, k = base, 2
    while key in taken:
        key, k = f"{base}_{k}", k + 1
    taken.add(key)
    return key


def evaluate_folder(ck: LoadedCheckpoint, spec: DatasetSpec, skip_bad: bool, channel_order: str = "rgb",
                    min_overlap: int = 1, log=None) -> tuple[Scores, dict]:
    """Score one real-data folder; ``info`` holds the reader's bookkeeping."""
    cfg = ck.config
    folder = open_folder(spec.root, spec.format, FrameGeometry.from_config(cfg), ck.in_channels, skip_bad,
                         stride=cfg.eval.stride, min_overlap=min_overlap, channel_order=channel_order)
    sc = score_batches(ck.model, _batches(folder, cfg.eval.batch_size), ck.device)
    info = {
        "source": str(spec.root), "format": folder.format,
        "input_geometry": dict(folder.geometry_counts),
        "n_skipped": len(folder.skipped), "skipped": [dataclasses.asdict(s) for s in folder.skipped],
        "n_ignored": len(folder.ignored), "ignored": folder.ignored[:100],
    }
    if folder.format == "sequences":
        info.update(stride=cfg.eval.stride, min_overlap=min_overlap, stacks_skipped=folder.stacks_skipped,
                    n_sequences=len(folder.sequences), stack_frames=ck.in_channels,
                    sequence_frames={n: folder.frame_counts[n] for n in folder.sequences if n in folder.frame_counts},
                    intervals={n: [[a, b] for a, b, _ in q.intervals] for n, q in folder.sequences.items()})
    else:
        info.update(channel_order=channel_order)
    return sc, info


def evaluate_spec(ck: LoadedCheckpoint, spec: DatasetSpec, skip_bad: bool, channel_order: str,
                  min_overlap: int, workers: int) -> tuple[Scores, dict]:
    """Score a folder or the synthetic split."""
    if spec.root is None:
        from .sample import FallNotVisibleError

        try:
            sc = score_batches(ck.model, synthetic_batches(ck.config, spec.split, spec.n_synthetic,
                                                           ck.config.eval.batch_size, workers), ck.device)
        except FallNotVisibleError as e:
            raise EvalError(f"synthetic {spec.split} split: {e}") from None
        return sc, {"source": f"ThermalSynthDataset(split={spec.split!r}, num_samples={spec.n_synthetic})",
                    "format": "synthetic", "n_skipped": 0, "skipped": []}
    return evaluate_folder(ck, spec, skip_bad, channel_order, min_overlap)


def sequence_alarms(sc: Scores, info: Mapping[str, Any], threshold: float, rules: Sequence[AlarmRule]) -> list[dict]:
    """Alarm events (:mod:`~thermalsynth_torch.alarms`) of a scored ``sequences``
    folder under each rule: stacks are predicted falls where the score is
    ``>= threshold``; ``info`` is :func:`evaluate_folder`'s (frames and intervals
    of every sequence, the stack length and overlap rule)."""
    starts: dict[str, list[int]] = {n: [] for n in info["sequence_frames"]}
    preds: dict[str, list[bool]] = {n: [] for n in info["sequence_frames"]}
    for ident, score in zip(sc.idents, sc.scores, strict=True):
        name, _, span = ident.rpartition(":")
        starts[name].append(int(span.split("-")[0]))
        preds[name].append(bool(score >= threshold))
    seqs = [SequenceDecisions(n, np.array(starts[n], np.int64), np.array(preds[n], bool),
                              [tuple(iv) for iv in info["intervals"].get(n, [])], n_frames,
                              info["stack_frames"], info["min_overlap"])
            for n, n_frames in info["sequence_frames"].items()]
    return [score_alarms(seqs, rule) for rule in rules]


MAX_FPS = 10000.0
"""Highest ``--fps`` taken (thermal cameras run at 9-60 FPS)."""

ALARM_RULES = ((1, 1), (2, 3), (3, 5))
"""k-of-n rules every sequences report lists beside the chosen one (``--alarm``)."""


def _alarm_rules(args: argparse.Namespace, cfg: Config) -> list[AlarmRule]:
    """The chosen rule (``--alarm``, ``--alarm-gap``, ``--fps``) first, then :data:`ALARM_RULES`."""
    fps = args.fps if args.fps is not None else 1.0 / cfg.motion.frame_interval_s
    try:
        k, n = parse_alarm_rule(args.alarm)
    except ValueError as e:
        raise EvalError(f"--alarm: {e}") from None
    if not (math.isfinite(args.alarm_gap) and args.alarm_gap >= 0.0):
        raise EvalError(f"--alarm-gap: expected a number of seconds >= 0, got {args.alarm_gap!r}")
    if not (math.isfinite(fps) and 0.0 < fps <= MAX_FPS):
        raise EvalError(f"--fps: expected a frame rate in (0, {MAX_FPS:g}] frames per second, got {fps!r}")
    return [AlarmRule(k, n, args.alarm_gap, fps)] + [AlarmRule(a, b, args.alarm_gap, fps) for a, b in ALARM_RULES
                                                     if (a, b) != (k, n)]


def _alarm_options_given(args: argparse.Namespace) -> bool:
    return args.alarm != "1/1" or args.alarm_gap != 1.0 or args.fps is not None


# --------------------------------------------------------------------------- threshold


def choose_threshold(ck: LoadedCheckpoint, args: argparse.Namespace) -> tuple[float, dict]:
    """The decision threshold and a record of how it was chosen (module doc)."""
    if args.threshold is not None:
        return args.threshold, {"mode": "fixed", "source": "--threshold"}
    target = args.target_sensitivity if args.target_sensitivity is not None else ck.config.eval.target_sensitivity
    if target is None:
        return ck.config.eval.threshold, {"mode": "fixed", "source": "config eval.threshold"}
    if not args.val_data:
        raise EvalError("a target sensitivity needs --val-data DIR or --val-data synthetic")
    if args.val_data == "synthetic":
        spec = DatasetSpec("synthetic_val", None, n_synthetic=args.val_samples, split="val")
    else:
        spec = DatasetSpec(Path(args.val_data).name, Path(args.val_data), args.val_format)
    sc, info = evaluate_spec(ck, spec, args.skip_bad, args.channel_order, args.min_overlap, args.workers)
    _report_skips(f"validation {spec.name}", info)
    try:
        thr = threshold_for_sensitivity(sc.labels, sc.scores, target)
    except ValueError as e:
        raise EvalError(f"{info['source']}: {e}") from None
    val = nan_to_none(binary_metrics(sc.labels, sc.scores, thr, sc.loss))
    return thr, {"mode": "target_sensitivity", "target_sensitivity": target, "validation": info["source"],
                 "validation_metrics": val, "validation_skipped": info.get("n_skipped", 0)}


# --------------------------------------------------------------------------- reports


def _blues(v: float) -> tuple[int, int, int]:
    """White -> dark blue colour scale for ``v`` in [0, 1], as BGR."""
    stops = np.array([[247, 251, 255], [107, 174, 214], [8, 48, 107]], np.float64)  # RGB
    x = min(max(v, 0.0), 1.0) * 2
    i = min(int(x), 1)
    rgb = stops[i] + (stops[i + 1] - stops[i]) * (x - i)
    return int(rgb[2]), int(rgb[1]), int(rgb[0])


def _text(img: np.ndarray, s: str, center: tuple[int, int], scale: float, color=(0, 0, 0), thick: int = 1) -> None:
    font = cv2.FONT_HERSHEY_SIMPLEX
    (w, h), _ = cv2.getTextSize(s, font, scale, thick)
    cv2.putText(img, s, (int(center[0] - w / 2), int(center[1] + h / 2)), font, scale, color, thick, cv2.LINE_AA)


def confusion_png(cm: np.ndarray, path: Path, title: str) -> np.ndarray:
    """Draw the 2x2 matrix like the paper's Fig. 6 (rows true, columns
    predicted, counts and row shares, colour by count, colour bar); BGR image."""
    cell, left, top, bar = 150, 130, 60, 60
    h, w = top + 2 * cell + 80, left + 2 * cell + bar + 60
    img = np.full((h, w, 3), 255, np.uint8)
    vmax = max(int(cm.max()), 1)
    names = ("No fall", "Fall")
    for r in range(2):
        row_total = int(cm[r].sum())
        for c in range(2):
            v = int(cm[r, c])
            x0, y0 = left + c * cell, top + r * cell
            cv2.rectangle(img, (x0, y0), (x0 + cell, y0 + cell), _blues(v / vmax), -1)
            ink = (255, 255, 255) if v / vmax > 0.5 else (0, 0, 0)
            _text(img, str(v), (x0 + cell // 2, y0 + cell // 2 - 12), 1.1, ink, 2)
            share = f"{100.0 * v / row_total:.1f}%" if row_total else "n/a"
            _text(img, share, (x0 + cell // 2, y0 + cell // 2 + 28), 0.55, ink, 1)
        _text(img, names[r], (left - 45, top + r * cell + cell // 2), 0.55)
        _text(img, names[r], (left + r * cell + cell // 2, top + 2 * cell + 18), 0.55)
    cv2.rectangle(img, (left, top), (left + 2 * cell, top + 2 * cell), (0, 0, 0), 1)
    _text(img, "Predicted label", (left + cell, top + 2 * cell + 50), 0.6)
    _text(img, title, (w // 2, 25), 0.6, thick=1)
    # Vertical axis title: draw horizontally, then rotate into place.
    lab = np.full((24, 2 * cell, 3), 255, np.uint8)
    _text(lab, "True label", (cell, 11), 0.6)
    img[top:top + 2 * cell, 8:32] = cv2.rotate(lab, cv2.ROTATE_90_COUNTERCLOCKWISE)
    bx = left + 2 * cell + 25
    for y in range(2 * cell):
        img[top + y, bx:bx + 18] = _blues(1.0 - y / (2 * cell - 1))
    cv2.rectangle(img, (bx, top), (bx + 18, top + 2 * cell), (0, 0, 0), 1)
    _text(img, str(vmax), (bx + 9, top - 10), 0.45)
    _text(img, "0", (bx + 9, top + 2 * cell + 12), 0.45)
    if not cv2.imwrite(str(path), img):
        raise EvalError(f"{path}: cannot write the confusion-matrix image")
    return img


def confusion_text(name: str, m: Mapping[str, Any]) -> str:
    """The confusion matrix and rates of one dataset as printable lines."""
    lines = [
        f"{name}: {m['n']} samples ({m['n_fall']} fall, {m['n_no_fall']} no fall), threshold {m['threshold']:.4f}",
        f"{'':16}{'pred no fall':>14}{'pred fall':>12}",
        f"{'  true no fall':16}{m['tn']:>14}{m['fp']:>12}",
        f"{'  true fall':16}{m['fn']:>14}{m['tp']:>12}",
        f"  accuracy {percent(m['accuracy'])}%  sensitivity {percent(m['sensitivity'])}%  "
        f"specificity {percent(m['specificity'])}%",
    ]
    return "\n".join(lines)


def _network_title(model_name: str) -> str:
    return NETWORK_TITLES.get(model_name, model_name)


def _cell(d: Mapping[str, Any] | None, key: str) -> str:
    if not d or key not in d:
        return "—"
    v = d[key]
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else percent(v)


def results_tables(model_name: str, results: Sequence[DatasetResult]) -> str:
    """Markdown: the paper's Table 2 (accuracy) and Table 3 (sensitivity,
    specificity) with our row beside the paper's, then per-dataset details.

    Datasets not mapped to a paper column get their own columns (paper: —);
    when two datasets map to one column the first fills it, the rest become
    extra columns.
    """
    ours: dict[str, dict] = {}
    extra: list[tuple[str, dict]] = []
    for r in results:
        if r.column and r.column not in ours:
            ours[r.column] = r.metrics
        else:
            extra.append((r.key, r.metrics))
    paper = PAPER_RESULTS.get(model_name, {})
    net = _network_title(model_name)
    rows = [(f"{net} (ours)", ours, dict(extra))]
    if paper:
        rows.append((f"{net} (paper)", paper, {}))
    out = ["## Table 2: accuracy (%)", ""]
    cols = [COLUMN_TITLES[c] for c in PAPER_COLUMNS] + [k for k, _ in extra]
    out += ["| Network | " + " | ".join(cols) + " |", "| --- |" + " ---: |" * len(cols)]
    for label, main, ext in rows:
        cells = [_cell(main.get(c), "accuracy") for c in PAPER_COLUMNS] + [_cell(ext.get(k), "accuracy")
                                                                           for k, _ in extra]
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    out += ["", "## Table 3: sensitivity and specificity (%)", ""]
    t3 = ["intentional_fall", "dummy"]
    heads = [f"{COLUMN_TITLES[c]} {s}" for c in t3 for s in ("Sens.", "Spec.")]
    heads += [f"{k} {s}" for k, _ in extra for s in ("Sens.", "Spec.")]
    out += ["| Network | " + " | ".join(heads) + " |", "| --- |" + " ---: |" * len(heads)]
    for label, main, ext in rows:
        cells = [_cell(main.get(c), m) for c in t3 for m in ("sensitivity", "specificity")]
        cells += [_cell(ext.get(k), m) for k, _ in extra for m in ("sensitivity", "specificity")]
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    if not paper:
        out += ["", f"(The paper reports no numbers for model {model_name!r}.)"]
    out += ["", "## Per dataset", "",
            "| dataset | paper column | n | fall | no fall | TP | FN | FP | TN | threshold | acc. | sens. | spec. "
            "| skipped |",
            "| --- | --- |" + " ---: |" * 12]
    for r in results:
        m = r.metrics
        out.append(f"| {r.key} | {r.column or '—'} | {m['n']} | {m['n_fall']} | {m['n_no_fall']} | {m['tp']} | "
                   f"{m['fn']} | {m['fp']} | {m['tn']} | {m['threshold']:.4f} | {_cell(m, 'accuracy')} | "
                   f"{_cell(m, 'sensitivity')} | {_cell(m, 'specificity')} | {r.info.get('n_skipped', 0)} |")
    out += ["", "Rates in %; n/a: undefined (no sample of that class). Confusion matrices: rows true "
            f"({', '.join(CM_ROWS)}), columns predicted; fall predicted where softmax fall probability >= threshold."]
    out += alarm_table(results)
    return "\n".join(out) + "\n"


def _seconds(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f} s"


def alarm_text(a: Mapping[str, Any]) -> str:
    """One line: the alarm events of a sequences dataset under one rule."""
    r = a["rule"]
    fa_h = a["false_alarms_per_hour"]
    delay = a["delay_s"]
    return (f"alarms ({r['k']} of {r['n']} stacks, events {r['gap_s']:g} s apart, {r['fps']:g} FPS): "
            f"{a['n_detected']} of {a['n_falls']} falls raised an alarm"
            + (f", median delay {delay['median']:.2f} s (max {delay['max']:.2f} s)" if delay else "")
            + f"; {a['n_false_alarms']} false alarm{'' if a['n_false_alarms'] == 1 else 's'} in "
            f"{a['no_fall_footage_h'] * 60:.2f} min outside the falls"
            + (f" ({fa_h:.1f} per hour)" if fa_h is not None else ""))


def alarm_table(results: Sequence[DatasetResult]) -> list[str]:
    """Markdown rows of the alarm events of every sequences dataset, one per rule."""
    rows = [r for r in results if r.alarms]
    if not rows:
        return []
    out = ["", "## Alarms (sequences: events, not stacks; thermalsynth_torch.alarms)", "",
           "| dataset | rule (k of n) | falls | alarmed | event sens. | median delay | max delay | false alarms "
           "| footage outside falls | false alarms per hour |",
           "| --- | --- |" + " ---: |" * 8]
    for r in rows:
        for a in r.alarms:
            d, fa_h = a["delay_s"], a["false_alarms_per_hour"]
            out.append(f"| {r.key} | {a['rule']['k']} of {a['rule']['n']} | {a['n_falls']} | {a['n_detected']} | "
                       f"{_cell(a, 'event_sensitivity')} | {_seconds(d and d['median'])} | "
                       f"{_seconds(d and d['max'])} | {a['n_false_alarms']} | "
                       f"{a['no_fall_footage_h'] * 60:.2f} min | {'n/a' if fa_h is None else f'{fa_h:.1f}'} |")
    out += ["", "An alarm: k of the last n stacks predicted falls; alarms at most the gap apart are one event; a fall "
            "is alarmed when one of its stacks alarms (delay: that stack's last frame after the fall's first), an "
            "event with no fall stack is a false alarm."]
    return out


def _write_predictions(path: Path, sc: Scores, threshold: float) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["id", "label", "score", "pred"])
        for i, y, s in zip(sc.idents, sc.labels, sc.scores, strict=True):
            w.writerow([i, int(y), f"{s:.6f}", int(s >= threshold)])


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(nan_to_none(obj), indent=2, allow_nan=False) + "\n")


# --------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=_prog(),
        description="Evaluate a fall detector on real footage (classes or sequences folders) and on the "
                    "synthetic test split; writes metrics JSON, confusion-matrix PNGs and the paper's "
                    "Tables 2 and 3.")
    p.add_argument("--checkpoint", required=True, help="trainer checkpoint (.pt)")
    p.add_argument("--data", action="append", default=[], metavar="DIR", help="test folder (repeatable)")
    p.add_argument("--name", action="append", default=[], metavar="NAME",
                   help="name of each --data in order (intentional_fall, dummy, ... map to the paper's columns); "
                        "default: the folder name")
    p.add_argument("--format", choices=("auto", "classes", "sequences"), default="auto",
                   help="layout of every --data folder (auto: fall/ or no_fall/ -> classes, labels.csv -> sequences; "
                        "labels.csv rows sequence,start,end[,offset]: inclusive frame numbers, 0-based index = "
                        "number + offset, e.g. the published harbour mannequin intervals: python -m "
                        "thermalsynth_torch.realdata labels ROOT)")
    p.add_argument("--channel-order", choices=CHANNEL_ORDERS, default="rgb",
                   help="classes images: rgb = R,G,B hold frames t,t+1,t+2; bgr reverses")
    p.add_argument("--min-overlap", type=int, default=1, metavar="K",
                   help="sequences: a stack is a fall when >= K of its frames lie in a fall interval (default 1)")
    p.add_argument("--alarm", default="1/1", metavar="K/N",
                   help="sequences: an alarm where K of the last N stacks are falls (default 1/1); the report "
                        "also lists 1/1, 2/3 and 3/5 (thermalsynth_torch.alarms)")
    p.add_argument("--alarm-gap", type=float, default=1.0, metavar="S",
                   help="sequences: alarms at most S seconds apart are one alarm event (default 1)")
    p.add_argument("--fps", type=float, default=None, metavar="F",
                   help="sequences: frame rate of the footage (default: 1 / config motion.frame_interval_s)")
    p.add_argument("--synthetic-test", type=int, default=0, metavar="N",
                   help="also evaluate N samples of the synthetic test split")
    p.add_argument("--real-backgrounds", default=None, metavar="DIR",
                   help="also score the synthetic test split composited onto every still image of DIR, with the "
                        "camera still and shaken (thermalsynth_torch.realeval)")
    p.add_argument("--real-samples", type=int, default=None, metavar="N",
                   help="test-split clips per --real-backgrounds condition (default: config eval.real_samples, "
                        "1000)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--threshold", type=_unit_float, default=None, metavar="T",
                   help="fall where the fall probability >= T (default: config eval.threshold)")
    g.add_argument("--target-sensitivity", type=_unit_float, default=None, metavar="S",
                   help="pick the highest threshold with sensitivity >= S on --val-data")
    p.add_argument("--val-data", default=None, metavar="DIR|synthetic", help="validation set for the threshold")
    p.add_argument("--val-format", choices=("auto", "classes", "sequences"), default="auto")
    p.add_argument("--val-samples", type=int, default=1000, metavar="N", help="synthetic validation samples")
    p.add_argument("--out", default=None, metavar="DIR", help="output folder (default: <checkpoint dir>/eval)")
    p.add_argument("--skip-bad", action="store_true", help="skip bad input with a warning instead of failing")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:N")
    p.add_argument("--workers", type=int, default=None,
                   help="DataLoader workers for the synthetic split (default 0) and the real-background "
                        "composites (default 2)")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="allow a full (pickle) load of a checkpoint a weights-only load refuses")
    p.add_argument("overrides", nargs="*", metavar="section.key=value",
                   help="config overrides on top of the checkpoint's config (e.g. eval.stride=3)")
    return p


def _unit_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {v}")
    return v


def _specs(args: argparse.Namespace) -> list[DatasetSpec]:
    if args.name and len(args.name) != len(args.data):
        raise EvalError(f"--name given {len(args.name)} times for {len(args.data)} --data folders")
    specs = [DatasetSpec(args.name[i] if args.name else Path(d).resolve().name, Path(d), args.format)
             for i, d in enumerate(args.data)]
    if args.synthetic_test:
        specs.insert(0, DatasetSpec("synthetic", None, n_synthetic=args.synthetic_test))
    return specs


def _prog() -> str:
    """The name this command was started by (``evaluate.py`` or ``thermalsynth-evaluate``)."""
    return program_name("evaluate.py", "thermalsynth-evaluate")


def _warn(msg: str) -> None:
    print(f"{_prog()}: warning: {msg}", file=sys.stderr)


def _report_skips(key: str, info: Mapping[str, Any]) -> None:
    skipped = info.get("skipped", [])
    for s in skipped[:20]:
        _warn(f"{key}: skipped {s['reason']}")
    if len(skipped) > 20:
        _warn(f"{key}: ... and {len(skipped) - 20} more")
    if info.get("n_ignored"):
        _warn(f"{key}: ignored {info['n_ignored']} entries that are not images, videos or class folders "
              f"(e.g. {info['ignored'][0]})")
    if skipped or info.get("stacks_skipped"):
        _warn(f"{key}: {len(skipped)} bad item(s) skipped" +
              (f", {info['stacks_skipped']} stack(s) left out" if info.get("stacks_skipped") else ""))


def run(args: argparse.Namespace) -> int:
    """Evaluate every dataset; write the reports. Returns the exit status."""
    if args.synthetic_test < 0 or args.val_samples < 1 or (args.workers or 0) < 0:
        raise EvalError("--synthetic-test, --val-samples and --workers must be >= 0 (--val-samples >= 1)")
    if args.real_samples is not None and args.real_samples < 1:
        raise EvalError(f"--real-samples must be >= 1, got {args.real_samples}")
    specs = _specs(args)
    if not specs and not args.real_backgrounds:
        raise EvalError("nothing to evaluate: give --data DIR, --synthetic-test N and/or --real-backgrounds DIR")
    ck = load_detector(args.checkpoint, args.overrides, args.device, args.trust_checkpoint)
    if args.real_backgrounds:
        from .realeval import CONDITIONS, RealEvalError, condition_config

        try:  # a missing folder fails now, not after the other datasets
            condition_config(ck.config, args.real_backgrounds, next(iter(CONDITIONS)))
        except RealEvalError as e:
            raise EvalError(f"--real-backgrounds: {str(e).removeprefix('real backgrounds: ')}") from None
    real_workers = 2 if args.workers is None else args.workers
    args.workers = args.workers or 0  # the synthetic split's default (choose_threshold reads it too)
    if not 1 <= args.min_overlap <= ck.in_channels:
        raise EvalError(f"--min-overlap must be in [1, {ck.in_channels}], got {args.min_overlap}")
    out = Path(args.out) if args.out else ck.path.parent / "eval"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise EvalError(f"{out}: cannot create the output folder ({e.strerror})") from None
    rules = _alarm_rules(args, ck.config)  # bad --alarm / --fps fail before any scoring
    threshold, thr_info = choose_threshold(ck, args)
    print(f"{ck.path}: {_network_title(ck.model_name)}, threshold {threshold:.4f} ({thr_info['mode']})")
    results, taken = [], set()
    for spec in specs:
        key = _file_key(spec.name, taken)
        sc, info = evaluate_spec(ck, spec, args.skip_bad, args.channel_order, args.min_overlap, args.workers)
        _report_skips(key, info)
        if len(sc.labels) == 0:
            msg = f"{info['source']}: no usable samples"
            if not args.skip_bad:
                raise EvalError(msg)
            _warn(f"{msg}; dataset left out")
            continue
        m = binary_metrics(sc.labels, sc.scores, threshold, sc.loss)
        for cls, count in (("fall", m["n_fall"]), ("no-fall", m["n_no_fall"])):
            if count == 0:
                _warn(f"{key}: no {cls} samples; {'sensitivity' if cls == 'fall' else 'specificity'} is undefined")
        col = paper_column(spec.name)
        res = DatasetResult(key, spec, col, sc, m, info)
        results.append(res)
        print(confusion_text(key, m))
        if info.get("format") == "sequences":
            res.alarms = sequence_alarms(sc, info, threshold, rules)
            print(alarm_text(res.alarms[0]))
            _write_json(out / f"{key}_alarms.json", {
                "dataset": key, "checkpoint": str(ck.path), "threshold": threshold,
                "threshold_selection": thr_info, "rules": res.alarms})
        title = f"{_network_title(ck.model_name)} ({key})"
        confusion_png(np.asarray(m["confusion_matrix"]), out / f"{key}_confusion.png", title)
        _write_predictions(out / f"{key}_predictions.csv", sc, threshold)
        _write_json(out / f"{key}_metrics.json", {
            "dataset": key, "name": spec.name, "paper_column": col, "checkpoint": str(ck.path),
            "model_name": ck.model_name, "metrics": m, "threshold_selection": thr_info,
            "confusion_matrix_layout": CM_LAYOUT,
            "paper": PAPER_RESULTS.get(ck.model_name, {}).get(col) if col else None, **info,
        })
    if _alarm_options_given(args) and not any(r.alarms for r in results):
        _warn("--alarm, --alarm-gap and --fps apply to sequences folders only, and none was evaluated")
    if args.real_backgrounds:
        _real_backgrounds(ck, args, threshold, thr_info, out, real_workers)
    if not specs:
        print(f"\nwrote {out}")
        return 0
    if not results:
        raise EvalError("no dataset had usable samples")
    tables = results_tables(ck.model_name, results)
    (out / "results.md").write_text(tables)
    _write_json(out / "results.json", {
        "checkpoint": str(ck.path), "model_name": ck.model_name, "threshold": threshold,
        "threshold_selection": thr_info,
        "datasets": {r.key: {"paper_column": r.column, "metrics": r.metrics, "n_skipped": r.info.get("n_skipped", 0),
                             **({"alarms": r.alarms[0]} if r.alarms else {})}
                     for r in results},
        "paper": PAPER_RESULTS.get(ck.model_name),
    })
    print()
    print(tables, end="")
    print(f"\nwrote {out}")
    return 0


def _real_backgrounds(ck: LoadedCheckpoint, args: argparse.Namespace, threshold: float, thr_info: dict,
                      out: Path, workers: int) -> None:
    """``--real-backgrounds``: score, print the tables, write ``real_backgrounds.json`` / ``.md``."""
    from .realeval import evaluate_real_backgrounds, report_table

    n = ck.config.eval.real_samples if args.real_samples is None else args.real_samples
    rep = evaluate_real_backgrounds(ck.model, ck.config, args.real_backgrounds, n, threshold,
                                    workers=workers, device=ck.device)
    table = report_table(rep)
    print()
    print(table, end="")
    (out / "real_backgrounds.md").write_text(table)
    _write_json(out / "real_backgrounds.json", {"checkpoint": str(ck.path), "model_name": ck.model_name,
                                                "threshold_selection": thr_info,
                                                "confusion_matrix_layout": CM_LAYOUT, **rep})


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text or type(e).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit status (2 with one error line on bad input)."""
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (EvalError, DataError, ConfigError, SetupError) as e:
        print(f"{_prog()}: error: {_one_line(e)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
