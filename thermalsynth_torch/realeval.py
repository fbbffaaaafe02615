"""Real-background evaluation (issue 13): the synthetic test split composited
onto real stills, scored with the camera still and shaken.

Why. A detector trained on procedural backgrounds can score well on its own
test split and still raise alarms on real water: the quick model called every
no-fall clip over two of the four shared LTD frames a fall. This scores the
same people and motions as the synthetic test split, but over real frames, so
that what the background alone costs shows as a number beside the procedural
one.

How. Every image of a folder is one background clip, the still repeated
``clip.n_frames`` times (``background.source: stills``). The first ``N``
samples of split ``test`` are scored in two conditions, same indices, same
people (each sample rendered once, its composite warped in both:
:func:`score_conditions`):

- ``still``: ``sensor.enabled=false``; the background frames are identical
  (only the person moves);
- ``shaken``: the sensor model with shake only (:data:`SHAKE`): the whole
  frame, background and person, moves between frames by about 0.5 px, with
  no pointing offset, no gain breathing, no tone change, no noise, blur or
  compression. That is a camera on a pole in the wind, the probe of the issue.
  It is an ASSUMED shake, not one measured on LTD video (the shared frames are
  single stills); ``sensor.drift_px`` 0.5 px per frame per axis at most, plus
  Gaussian jitter of std up to 0.25 px.

Each condition reports the metrics layout of
:func:`~thermalsynth_torch.metrics.metrics_from_confusion` (decisions
``fall probability >= threshold``), the false-alarm rate on empty water
(``kind == "empty"``: no person in the clip), and breakdowns per background
(``background_id``) and per motion kind, whose counts sum to the total,
the fall clips per fall phase (mid-air, splash, after entry: the share
of each found, its sensitivity), and the no-fall clips per hard negative they
hold (gulls, floating objects, boats, glints, bystanders, or none: the share
of each called a fall). The hard negatives are synthetic even over a real
still: a false alarm where a clip holds none is the real background's (with
the people), one where it holds some may be the negatives' own.

Entry points: ``evaluate.py --real-backgrounds DIR`` and, at the end of
training, config ``eval.real_backgrounds``.
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, get_worker_info

from .backgrounds import check_source
from .blocks import run_in_order
from .config import Config, ConfigError, config_from_dict
from .dataset import ThermalSynthDataset
from .distractors import KINDS as DISTRACTOR_KINDS
from .evaluate import Scores, score_batches
from .metrics import binary_metrics, confusion_matrix, metrics_from_confusion, nan_to_none, percent, predict
from .motion import FALL_PHASES
from .sample import sensor_clip
from .trainer import torch_threads

SHAKE: dict[str, Any] = {
    "enabled": True, "still_ratio": 0.0, "pointing_px": 0.0, "drift_px": 0.5, "jitter_px": 0.25,
    "gain_jitter": 0.0, "offset_jitter": 0.0, "brightness": [0.0, 0.0], "contrast": [1.0, 1.0],
    "gamma": [1.0, 1.0], "noise_sigma": [0.0, 0.0], "fpn_sigma": [0.0, 0.0], "blur_sigma": [0.0, 0.0],
    "jpeg_ratio": 0.0,
}
"""``sensor`` section of the ``shaken`` condition: shake only (assumed, not measured; module docstring)."""

CONDITIONS: dict[str, dict[str, Any]] = {"still": {"enabled": False}, "shaken": SHAKE}
"""The ``sensor`` overrides of each condition, in report order."""

SHAKE_NOTE = ("assumed camera shake, not measured: drift uniform in +-0.5 px per frame per axis, Gaussian "
              "jitter of std uniform in [0, 0.25] px, no pointing offset; no gain, tone, noise, blur or JPEG")


class RealEvalError(ConfigError):
    """A real-background folder that cannot be used; one line naming it."""


# --------------------------------------------------------------------------- configs


def condition_config(cfg: Config, folder: str | os.PathLike, condition: str) -> Config:
    """``cfg`` with the backgrounds taken from the stills in ``folder``, the
    ``sensor`` section of ``condition`` (:data:`CONDITIONS`) and no mist or rain
    (``weather``: the frames are real, their weather too).

    Raises:
        RealEvalError: ``folder`` is missing, not a folder or holds no image.
    """
    data = cfg.to_dict()
    data["background"] = {**data["background"], "source": "stills", "path": os.fspath(folder)}
    data["sensor"] = {**data["sensor"], **CONDITIONS[condition]}
    # The real frames bring their own air: no synthetic mist or rain over them.
    data["weather"] = {**data["weather"], "mist_probability": 0.0, "rain_probability": 0.0}
    out = config_from_dict(data)
    try:
        check_source(out)
    except ConfigError as e:
        # check_source names background.path, which the user of this did not set.
        raise RealEvalError(f"real backgrounds: {str(e).removeprefix('background.path: ')}") from None
    return out


# --------------------------------------------------------------------------- scoring


class _MetaStream(ThermalSynthDataset):
    """The split's first ``num_samples`` samples as ``(clip, label, index,
    kind, background_id, phase, negatives)``: the meta fields the breakdowns
    need (the whole meta holds full-frame masks, too much to send from the
    workers); ``negatives`` is :func:`hard_negatives` of the meta.

    With ``also`` (configs that differ from this one in their ``sensor``
    section only, :func:`condition_config`) ``clip`` is (1 + len(also), T,
    H, W): this config's clip, then each of theirs, made from the same
    composite (:func:`~thermalsynth_torch.sample.sensor_clip`): each sample
    is rendered once for every condition, the clips the same to the bit as
    one stream per condition."""

    def __init__(self, cfg: Config, *, also: Sequence[Config] = (), **kwargs: Any) -> None:
        super().__init__(cfg, **kwargs)
        # compared as the split makes its clips (the training split's dataset.train_overrides applied)
        self.also = tuple(c.for_split(self.split) for c in also)
        for other in self.also:
            if {**other.to_dict(), "sensor": None} != {**self.config.to_dict(), "sensor": None}:
                raise ValueError("_MetaStream: the other conditions may differ in their sensor section only")

    def __iter__(self) -> Iterator[tuple]:
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        if not self.also:
            for i, (clip, label, meta) in self.generate(self.indices(wid, nw)):
                yield clip, label, i, meta["kind"], meta["background_id"], meta["phase"], hard_negatives(meta)
            return
        st = self._worker()

        def steps(i: int):
            clip, label, meta, comp = yield from self._sample_steps(st, i, keep_full=True)
            others = [sensor_clip(comp, st, c, meta.sensor_seed) for c in self.also]
            _, label_t, m = self._finish(i, clip, label, meta)
            for c, x in zip(self.also, others, strict=True):
                self._check_finite(i, x, f" under the sensor section {c.sensor}")
            return i, (torch.from_numpy(np.stack([clip, *others])), label_t, m)

        for i, (clips, label, meta) in run_in_order(st.body, (steps(i) for i in self.indices(wid, nw)),
                                                    self.config.dataset.generation_batch):
            yield clips, label, i, meta["kind"], meta["background_id"], meta["phase"], hard_negatives(meta)


HARD_NEGATIVES = (*DISTRACTOR_KINDS, "bystanders")
"""The hard negatives a clip's meta counts, in report order."""


def hard_negatives(meta: Mapping[str, Any]) -> str:
    """The hard negatives a sample holds (a :meth:`SampleMeta.as_dict
    <thermalsynth_torch.sample.SampleMeta.as_dict>`): the names of
    :data:`HARD_NEGATIVES` present joined by ``+``, ``""`` for none."""
    counts = meta.get("distractors") or {}
    present = [k for k in DISTRACTOR_KINDS if counts.get(k, 0) > 0]
    if meta.get("n_bystanders", 0) > 0:
        present.append("bystanders")
    return "+".join(present)


def _one_thread(_worker_id: int) -> None:
    # The per-sample ops are too small to gain from threads; spinning OpenMP
    # threads of several workers on shared cores slow them down (trainer.ClipStream).
    torch.set_num_threads(1)


@dataclasses.dataclass
class ClipScores:
    """Per-clip results of one condition, in index order."""

    index: np.ndarray  # int64 (N,)
    labels: np.ndarray  # int64 (N,)
    scores: np.ndarray  # float64 (N,), fall probability
    kinds: list[str]
    backgrounds: list[str]
    phases: list[str]  # a fall's phase (motion.FALL_PHASES), "" for every other kind
    negatives: list[str]  # hard_negatives() of each clip


def meta_loader(cfg: Config, split: str, n: int, batch_size: int, workers: int,
                also: Sequence[Config] = ()) -> DataLoader:
    """The first ``n`` samples of ``split`` under ``cfg`` as batches ``(x, y,
    index, kind, background_id, phase, negatives)`` from ``workers`` worker processes
    (one torch thread each; blocks of ``batch_size`` samples); with ``also``
    (configs differing in ``sensor`` only) ``x`` is (B, 1 + len(also), T, H, W),
    every condition's clips of the same samples (:class:`_MetaStream`)."""
    ds = _MetaStream(cfg, also=also, split=split, num_samples=n, return_meta=True, block=batch_size, rank=0,
                     world=1)
    return DataLoader(ds, batch_size=batch_size, num_workers=workers, worker_init_fn=_one_thread,
                      multiprocessing_context="fork" if workers > 0 else None)


def _rendered(loader: DataLoader, workers: int) -> Iterator[tuple]:
    """The loader's batches; without workers each is rendered here on one torch thread."""
    it = iter(loader)
    while True:
        with torch_threads(1) if workers == 0 else contextlib.nullcontext():
            batch = next(it, None)
        if batch is None:
            return
        yield batch


def score_clips(model: torch.nn.Module, cfg: Config, n: int, batch_size: int, workers: int,
                device: torch.device) -> ClipScores:
    """Fall probability of the first ``n`` test samples under ``cfg``
    (:func:`~thermalsynth_torch.evaluate.score_batches`), rendered by a
    DataLoader with ``workers`` workers (one torch thread each; blocks of
    ``batch_size`` samples), in index order."""
    return scores_of_batches(model, _rendered(meta_loader(cfg, "test", n, batch_size, workers), workers), device)


def score_conditions(model: torch.nn.Module, cfgs: Mapping[str, Config], n: int, batch_size: int, workers: int,
                     device: torch.device) -> dict[str, ClipScores]:
    """:func:`score_clips` of every config of ``cfgs`` (they may differ in
    their ``sensor`` section only), each sample rendered once for all of
    them (:class:`_MetaStream`): the same scores as one :func:`score_clips`
    per config, in about 1 / len(cfgs) of the rendering time."""
    if not cfgs:
        raise ValueError("score_conditions: no condition to score")
    names, first = list(cfgs), next(iter(cfgs.values()))
    loader = meta_loader(first, "test", n, batch_size, workers, also=[cfgs[c] for c in names[1:]])
    return dict(zip(names, _scores_per_condition(model, _rendered(loader, workers), len(names), device),
                    strict=True))


def scores_of_batches(model: torch.nn.Module, batches: Iterable[tuple], device: torch.device) -> ClipScores:
    """:class:`ClipScores` of ``model`` over the batches of :func:`meta_loader`
    (made once, they can be scored by several models), in index order."""
    return _scores_per_condition(model, ((x[:, None], *rest) for x, *rest in batches), 1, device)[0]


def _scores_per_condition(model: torch.nn.Module, batches: Iterable[tuple], n_conditions: int,
                          device: torch.device) -> list[ClipScores]:
    """:class:`ClipScores` of each condition over batches ``(x, y, index,
    kind, background_id, phase, negatives)`` whose ``x`` is (B, n_conditions,
    T, H, W), each condition's clips scored batch by batch, in index order."""
    meta: dict[int, tuple[str, str, str, str]] = {}
    parts: list[list[Scores]] = [[] for _ in range(n_conditions)]
    was_training = model.training
    model.eval()
    try:
        for x, y, i, k, b, ph, neg in batches:
            meta.update(zip(i.tolist(), zip(k, b, ph, neg, strict=True), strict=True))
            ids = [str(v) for v in i.tolist()]
            for j, part in enumerate(parts):
                part.append(score_batches(model, [(x[:, j], y.tolist(), ids)], device))
    finally:
        model.train(was_training)
    out = []
    for part in parts:
        index = np.asarray([int(v) for p in part for v in p.idents], np.int64)
        scores = np.concatenate([p.scores for p in part]) if part else np.zeros(0, np.float64)
        labels = np.concatenate([p.labels for p in part]) if part else np.zeros(0, np.int64)
        order = np.argsort(index, kind="stable")
        out.append(ClipScores(index[order], labels[order], scores[order],
                              *([meta[int(j)][f] for j in index[order]] for f in range(4))))
    return out


# --------------------------------------------------------------------------- report


def _group(labels: np.ndarray, pred: np.ndarray) -> dict:
    """``n``, correct count and accuracy, predicted-fall count and rate of a group."""
    n = int(len(labels))
    correct, falls = int((pred == labels).sum()), int(pred.sum())
    return {"n": n, "n_correct": correct, "accuracy": correct / n if n else None,
            "n_predicted_fall": falls, "predicted_fall_rate": falls / n if n else None}


def condition_report(cs: ClipScores, threshold: float) -> dict:
    """What one condition reports (module docstring): ``metrics``,
    ``false_alarm_empty``, ``per_background``, ``per_kind``,
    ``per_phase`` (the fall clips by the phase their frames show: every one
    is labelled a fall, so its ``accuracy`` is the phase's sensitivity) and
    ``per_hard_negative`` (the no-fall clips holding each of
    :data:`HARD_NEGATIVES`, a clip in every one it holds, and ``none``: those
    holding none; its ``predicted_fall_rate`` is the false-alarm rate)."""
    pred = predict(cs.scores, threshold)
    kinds, bgs = np.asarray(cs.kinds, dtype=object), np.asarray(cs.backgrounds, dtype=object)
    empty = kinds == "empty"
    fa = int(pred[empty].sum())
    per_bg = {}
    for b in sorted(set(cs.backgrounds)):
        sel = bgs == b
        e = sel & empty
        per_bg[b] = {**metrics_from_confusion(confusion_matrix(cs.labels[sel], pred[sel]), threshold),
                     "n_empty": int(e.sum()), "false_alarms_empty": int(pred[e].sum()),
                     "false_alarm_rate_empty": float(pred[e].mean()) if e.any() else None}
    per_kind = {}
    for k in sorted(set(cs.kinds)):
        sel = kinds == k
        per_kind[k] = {"label": int(cs.labels[sel][0]), **_group(cs.labels[sel], pred[sel])}
    phases = np.asarray(cs.phases, dtype=object)
    per_phase = {p: _group(cs.labels[sel], pred[sel]) for p in FALL_PHASES if (sel := phases == p).any()}
    held = [set(filter(None, v.split("+"))) for v in cs.negatives]
    no_fall = cs.labels == 0
    per_negative = {}
    for k in (*HARD_NEGATIVES, "none"):
        sel = no_fall & np.array([(not h) if k == "none" else (k in h) for h in held], bool)
        if sel.any():
            per_negative[k] = _group(cs.labels[sel], pred[sel])
    return nan_to_none({
        "metrics": binary_metrics(cs.labels, cs.scores, threshold),
        "false_alarm_empty": {"n": int(empty.sum()), "false_alarms": fa,
                              "rate": fa / int(empty.sum()) if empty.any() else None},
        "per_background": per_bg,
        "per_kind": per_kind,
        "per_phase": per_phase,
        "per_hard_negative": per_negative,
    })


def evaluate_real_backgrounds(model: torch.nn.Module, cfg: Config, folder: str | os.PathLike, n: int,
                              threshold: float = 0.5, batch_size: int | None = None, workers: int = 2,
                              device: torch.device | str = "cpu") -> dict:
    """Score ``model`` (clips in [0, 1] -> logits) on the first ``n`` test
    samples of ``cfg`` composited onto the stills of ``folder``, in every
    condition of :data:`CONDITIONS`; the JSON-ready report.

    ``threshold``: a fall where the fall probability is ``>=`` it;
    ``batch_size``: default ``eval.batch_size``.

    Raises:
        RealEvalError: ``folder`` is missing or holds no image (one line naming it).
    """
    if n < 1:
        raise RealEvalError(f"real backgrounds: need at least 1 sample, got {n}")
    cfgs = {c: condition_config(cfg, folder, c) for c in CONDITIONS}
    bs = cfg.eval.batch_size if batch_size is None else batch_size
    dev = torch.device(device)
    scores = score_conditions(model, cfgs, n, bs, workers, dev)  # each clip rendered once, warped still and shaken
    conditions = {c: condition_report(scores[c], threshold) for c in cfgs}
    return {"folder": os.fspath(folder), "split": "test", "n_samples": n, "threshold": float(threshold),
            "backgrounds": sorted(conditions["still"]["per_background"]),
            "shake": {"sensor": SHAKE, "note": SHAKE_NOTE}, "conditions": conditions}


def _pct(v: float | None) -> str:
    return percent(v, 1)


def report_table(rep: Mapping[str, Any]) -> str:
    """The report as Markdown tables: overall, per background, per motion
    kind, per fall phase and per hard negative, both conditions side by side
    (rates in %)."""
    conds = list(rep["conditions"])
    cs = rep["conditions"]
    out = [f"Real backgrounds {rep['folder']}: the first {rep['n_samples']} clips of the test split on "
           f"{len(rep['backgrounds'])} still(s), threshold {rep['threshold']:.4f}; shaken: {SHAKE_NOTE}.", "",
           "| condition | n | acc. | sens. | spec. | false alarms, empty water |",
           "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for c in conds:
        m, fa = cs[c]["metrics"], cs[c]["false_alarm_empty"]
        out.append(f"| {c} | {m['n']} | {_pct(m['accuracy'])} | {_pct(m['sensitivity'])} | "
                   f"{_pct(m['specificity'])} | {_pct(fa['rate'])} ({fa['false_alarms']}/{fa['n']}) |")
    heads = [f"{c} {h}" for h in ("acc.", "spec.", "FA empty") for c in conds]
    out += ["", "| background | n | " + " | ".join(heads) + " |", "| --- | ---: |" + " ---: |" * len(heads)]
    for b in rep["backgrounds"]:
        rows = [cs[c]["per_background"][b] for c in conds]
        cells = ([_pct(r["accuracy"]) for r in rows] + [_pct(r["specificity"]) for r in rows]
                 + [_pct(r["false_alarm_rate_empty"]) for r in rows])
        out.append(f"| {b} | {rows[0]['n']} | " + " | ".join(cells) + " |")
    heads = [f"{c} {h}" for h in ("pred. fall", "acc.") for c in conds]
    out += ["", "| motion kind | label | n | " + " | ".join(heads) + " |",
            "| --- | ---: | ---: |" + " ---: |" * len(heads)]
    for k in sorted(cs[conds[0]]["per_kind"]):
        rows = [cs[c]["per_kind"][k] for c in conds]
        cells = [_pct(r["predicted_fall_rate"]) for r in rows] + [_pct(r["accuracy"]) for r in rows]
        out.append(f"| {k} | {rows[0]['label']} | {rows[0]['n']} | " + " | ".join(cells) + " |")
    out += ["", "| fall phase | n | " + " | ".join(f"{c} found" for c in conds) + " |",
            "| --- | ---: |" + " ---: |" * len(conds)]
    for ph in cs[conds[0]]["per_phase"]:
        rows = [cs[c]["per_phase"][ph] for c in conds]
        out.append(f"| {ph} | {rows[0]['n']} | " + " | ".join(_pct(r["accuracy"]) for r in rows) + " |")
    out += ["", "| hard negative in a no-fall clip | n | " + " | ".join(f"{c} called a fall" for c in conds) + " |",
            "| --- | ---: |" + " ---: |" * len(conds)]
    for k in cs[conds[0]]["per_hard_negative"]:
        rows = [cs[c]["per_hard_negative"][k] for c in conds]
        out.append(f"| {k} | {rows[0]['n']} | " + " | ".join(_pct(r["predicted_fall_rate"]) for r in rows) + " |")
    return "\n".join(out) + "\n"


__all__ = ["CONDITIONS", "HARD_NEGATIVES", "SHAKE", "SHAKE_NOTE", "ClipScores", "RealEvalError", "condition_config",
           "condition_report", "evaluate_real_backgrounds", "hard_negatives", "report_table", "score_clips",
           "score_conditions"]
