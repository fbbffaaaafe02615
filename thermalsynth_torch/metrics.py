"""Binary fall-detection metrics (paper 4.2): confusion matrix, accuracy,
sensitivity, specificity, and the threshold that reaches a target sensitivity.

Conventions, used everywhere in the evaluation:

- Labels are 0 (no fall) and 1 (fall); the positive class is *fall*.
- A sample is predicted a fall when its fall score is **at or above** the
  threshold: ``pred = score >= threshold``. (At threshold 0.5 on a softmax
  probability this differs from argmax only on an exact 0.5 tie.)
- The confusion matrix is ``[[TN, FP], [FN, TP]]``: rows are the true class
  (no fall, fall), columns the predicted class (no fall, fall).
- Rates are fractions in [0, 1]; a rate whose denominator is zero (no falls
  for sensitivity, no non-falls for specificity, no samples for accuracy) is
  ``nan``, which :func:`nan_to_none` turns into JSON ``null``.

One layout for every metrics JSON (the trainer's ``test_metrics.json``,
the ``metrics`` of evaluate's ``<dataset>_metrics.json`` and ``results.json``):
:data:`METRICS_KEYS`, made by :func:`metrics_from_confusion`.

Pure functions over numpy arrays or torch tensors; nothing here reads files.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

ArrayLike = Any  # numpy array, torch tensor, or a sequence of numbers

CM_ROWS = ("no fall", "fall")
"""Row (true) and column (predicted) order of :func:`confusion_matrix`."""
CM_LAYOUT = {"rows": "true " + ", ".join(CM_ROWS), "columns": "predicted " + ", ".join(CM_ROWS)}
"""How a metrics JSON file describes its ``confusion_matrix``."""

METRICS_KEYS = ("threshold", "n", "n_fall", "n_no_fall", "tp", "fn", "fp", "tn", "confusion_matrix", "accuracy",
                "sensitivity", "specificity", "loss")
"""The keys of a metrics dict (:func:`metrics_from_confusion`), in order."""


def _as_numpy(x: ArrayLike, name: str) -> np.ndarray:
    """1-D numpy view of a numpy array, torch tensor or sequence."""
    if hasattr(x, "detach"):  # torch tensor, without importing torch here
        x = x.detach().cpu().numpy()
    a = np.asarray(x)
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {a.shape}")
    return a


def _labels(labels: ArrayLike) -> np.ndarray:
    y = _as_numpy(labels, "labels")
    if y.size and not np.isin(y, (0, 1)).all():
        bad = np.unique(y[~np.isin(y, (0, 1))])[:5]
        raise ValueError(f"labels: expected 0 (no fall) or 1 (fall), got {bad.tolist()}")
    return y.astype(np.int64)


def _scores(scores: ArrayLike, n: int) -> np.ndarray:
    s = _as_numpy(scores, "scores").astype(np.float64)
    if s.shape[0] != n:
        raise ValueError(f"scores: {s.shape[0]} values for {n} labels")
    if not np.isfinite(s).all():
        raise ValueError("scores: contain nan or inf")
    return s


def predict(scores: ArrayLike, threshold: float) -> np.ndarray:
    """``1`` (fall) where ``score >= threshold``, else ``0``; int64."""
    s = _as_numpy(scores, "scores").astype(np.float64)
    return (s >= float(threshold)).astype(np.int64)


def confusion_matrix(labels: ArrayLike, preds: ArrayLike) -> np.ndarray:
    """``[[TN, FP], [FN, TP]]`` int64 counts (rows true, columns predicted)."""
    y = _labels(labels)
    p = _labels(preds)
    if y.shape != p.shape:
        raise ValueError(f"labels and predictions differ in length: {y.shape[0]} vs {p.shape[0]}")
    cm = np.zeros((2, 2), np.int64)
    np.add.at(cm, (y, p), 1)
    return cm


def _ratio(num: int, den: int) -> float:
    return float(num) / float(den) if den > 0 else float("nan")


def accuracy(cm: np.ndarray) -> float:
    """(TP + TN) / all samples (the diagonal's share of any ``K x K``
    matrix); ``nan`` for an empty matrix."""
    cm = np.asarray(cm)
    return _ratio(int(np.trace(cm)), int(cm.sum()))


def sensitivity(cm: np.ndarray) -> float:
    """TP / (TP + FN), the detected share of the falls; ``nan`` without falls."""
    cm = np.asarray(cm)
    return _ratio(int(cm[1, 1]), int(cm[1].sum()))


def specificity(cm: np.ndarray) -> float:
    """TN / (TN + FP), the share of non-falls left alone; ``nan`` without non-falls."""
    cm = np.asarray(cm)
    return _ratio(int(cm[0, 0]), int(cm[0].sum()))


def metrics_from_confusion(cm: ArrayLike, threshold: float | None, loss: float | None = None) -> dict:
    """The metrics dict (:data:`METRICS_KEYS`) of a confusion matrix.

    ``cm``: ``K x K`` counts, rows true, columns predicted, class 0 no fall and
    1 fall (:data:`CM_ROWS`; ``K`` > 2 only for a trainer with more outputs
    than labels). ``threshold``: the fall score at or above which a fall was
    predicted, or None where the prediction was the logits' argmax (the
    trainer's). ``loss``: mean cross-entropy of the logits, or None where not
    computed.

    ``tp`` / ``fn``: falls predicted fall / not fall; ``tn`` / ``fp``: no-fall
    clips predicted no fall / not no fall (with two classes, the 2x2 matrix
    ``[[tn, fp], [fn, tp]]``). Rates are fractions, ``nan`` where undefined.
    """
    cm = np.asarray(cm, dtype=np.int64)
    if cm.ndim != 2 or cm.shape[0] != cm.shape[1] or cm.shape[0] < 2:
        raise ValueError(f"confusion matrix: expected K x K with K >= 2, got shape {cm.shape}")
    tp, tn = int(cm[1, 1]), int(cm[0, 0])
    n_fall, n_no_fall = int(cm[1].sum()), int(cm[0].sum())
    return {
        "threshold": None if threshold is None else float(threshold),
        "n": int(cm.sum()),
        "n_fall": n_fall,
        "n_no_fall": n_no_fall,
        "tp": tp, "fn": n_fall - tp, "fp": n_no_fall - tn, "tn": tn,
        "confusion_matrix": cm.tolist(),
        "accuracy": accuracy(cm),
        "sensitivity": sensitivity(cm),
        "specificity": specificity(cm),
        "loss": None if loss is None else float(loss),
    }


def binary_metrics(labels: ArrayLike, scores: ArrayLike, threshold: float, loss: float | None = None) -> dict:
    """Everything the reports need for one dataset at one threshold: the
    metrics dict (:func:`metrics_from_confusion`) of ``pred = score >=
    threshold``."""
    y = _labels(labels)
    s = _scores(scores, y.shape[0])
    return metrics_from_confusion(confusion_matrix(y, predict(s, threshold)), threshold, loss)


@dataclasses.dataclass
class Metrics:
    """Mean loss and ``K x K`` confusion matrix (rows: true class, columns:
    predicted) of a model's decisions, summed over ranks (the trainer's
    validation and test); accuracy, sensitivity (recall of fall, class 1)
    and specificity (recall of no fall, class 0) follow from it.
    ``threshold``: the fall probability the decisions were made at (None:
    the argmax of a model of more classes)."""

    loss: float
    confusion: list[list[int]]
    threshold: float | None = None

    @property
    def count(self) -> int:
        return sum(map(sum, self.confusion))

    @property
    def accuracy(self) -> float:
        """Share of correct decisions; 0 for an empty set (it never improves on a model)."""
        return sum(self.confusion[k][k] for k in range(len(self.confusion))) / max(self.count, 1)

    def recall(self, k: int) -> float:
        """Share of class ``k`` predicted ``k``; ``nan`` without samples of ``k``."""
        row = self.confusion[k]
        return row[k] / sum(row) if sum(row) else float("nan")

    def as_dict(self) -> dict:
        """The metrics dict (:func:`metrics_from_confusion`, with :attr:`threshold`),
        JSON-ready (``nan`` as None)."""
        return nan_to_none(metrics_from_confusion(self.confusion, self.threshold, self.loss))


def threshold_for_sensitivity(labels: ArrayLike, scores: ArrayLike, target: float) -> float:
    """The highest threshold whose sensitivity is at least ``target``.

    With ``pred = score >= threshold``, sensitivity only changes at the fall
    scores, so the answer is a fall score: sort the falls' scores in
    decreasing order ``s_1 >= s_2 >= ...`` and take ``s_k`` with ``k`` the
    fewest detected falls that reach the target, ``k = ceil(target * n_fall)``
    (computed so that float error in ``target * n_fall`` cannot add a fall).
    Any higher threshold detects fewer than ``k`` falls. Ties are harmless:
    falls scoring exactly ``s_k`` are all detected. Non-fall scores do not
    enter (they set the specificity you then get).

    Raises ``ValueError`` for a target outside (0, 1] or when there is no fall.
    """
    if not 0.0 < float(target) <= 1.0:
        raise ValueError(f"target sensitivity must be in (0, 1], got {target}")
    y = _labels(labels)
    s = _scores(scores, y.shape[0])
    falls = np.sort(s[y == 1])[::-1]
    n = falls.shape[0]
    if n == 0:
        raise ValueError("cannot pick a threshold for a target sensitivity: the validation set has no falls")
    k = max(1, math.ceil(float(target) * n - 1e-9))
    k = min(k, n)
    return float(falls[k - 1])


def nan_to_none(value: Any) -> Any:
    """Recursively replace float ``nan`` (undefined rates) with ``None`` (JSON null)."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: nan_to_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [nan_to_none(v) for v in value]
    return value


def percent(value: float | None, digits: int = 2) -> str:
    """``0.987 -> "98.70"``; undefined (``nan``/``None``) -> ``"n/a"``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{100.0 * value:.{digits}f}"

