"""Evaluation: metrics against hand-computed matrices, threshold selection,
real-data readers against the dataset's own clips, the CLI and its bad input."""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch import nn

from thermalsynth_torch import load_config
from thermalsynth_torch.checkpoint import checkpoint_dict, load_detector
from thermalsynth_torch.dataset import ThermalSynthDataset
from thermalsynth_torch.evaluate import (
    DatasetResult,
    DatasetSpec,
    Scores,
    confusion_png,
    main,
    paper_column,
    results_tables,
)
from thermalsynth_torch.metrics import (
    accuracy,
    binary_metrics,
    confusion_matrix,
    nan_to_none,
    predict,
    sensitivity,
    specificity,
    threshold_for_sensitivity,
)
from thermalsynth_torch.models import build_model
from thermalsynth_torch.realdata import (
    ClassesFolder,
    DataError,
    FrameGeometry,
    SequencesFolder,
    read_stack_image,
    write_stack_image,
)

REPO = Path(__file__).resolve().parents[1]
N_SAMPLES = 8
LEVEL = 1.0 / 255.0


def tiny_net(num_classes: int, in_channels: int) -> nn.Module:
    """A small CNN for checkpoints in tests (AlexNet's file would be 230 MB)."""
    return nn.Sequential(nn.Conv2d(in_channels, 6, 7, stride=4), nn.ReLU(), nn.AdaptiveAvgPool2d(2),
                         nn.Flatten(), nn.Linear(24, num_classes))


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def synth():
    """Clips, labels and full-resolution composite frames of a few test-split samples."""
    from thermalsynth_torch.sample import render_sample

    cfg = load_config(None, ["background.n_clips=4"])
    ds = ThermalSynthDataset(cfg, split="test", return_meta=True)
    clips, labels, fulls = [], [], []
    for i in range(N_SAMPLES):
        clip, label, _meta, full = render_sample(cfg, ds._worker(), np.random.default_rng(ds.sample_seed(i)),
                                                 seed=i, keep_full=True)
        clips.append(clip)
        labels.append(label)
        fulls.append(full)
    assert 0 < sum(labels) < N_SAMPLES, "the fixture needs both classes"
    return {"cfg": cfg, "clips": np.stack(clips), "labels": np.array(labels), "fulls": fulls}


@pytest.fixture(scope="module")
def geometry(synth):
    return FrameGeometry.from_config(synth["cfg"])


def _write_classes(root: Path, images: list[np.ndarray], labels) -> Path:
    """``root/fall|no_fall/s<i>.png`` from (3, H, W) 8-bit frames."""
    for d in ("fall", "no_fall"):
        (root / d).mkdir(parents=True, exist_ok=True)
    for i, (img, y) in enumerate(zip(images, labels, strict=True)):
        write_stack_image(root / ("fall" if y else "no_fall") / f"s{i}.png", img)
    return root


@pytest.fixture(scope="module")
def classes_full(synth, tmp_path_factory):
    return _write_classes(tmp_path_factory.mktemp("if_full"), synth["fulls"], synth["labels"])


@pytest.fixture(scope="module")
def classes_cropped(synth, tmp_path_factory):
    return _write_classes(tmp_path_factory.mktemp("if_crop"), [c * 255.0 for c in synth["clips"]], synth["labels"])


def _write_sequence(root: Path, name: str, frames) -> None:
    d = root / name
    d.mkdir(parents=True)
    for k, f in enumerate(frames):
        cv2.imwrite(str(d / f"frame_{k}.png"), np.clip(np.rint(f), 0, 255).astype(np.uint8))


@pytest.fixture(scope="module")
def sequences(synth, tmp_path_factory):
    """Sequence ``a`` = samples 0-3 back to back, ``b`` = samples 4-7 (12 frames
    each), ``c`` = sample 0 again but with no labels row; fall intervals are
    the fall samples' frames."""
    root = tmp_path_factory.mktemp("dummy")
    rows = []
    for name, idx in (("a", range(0, 4)), ("b", range(4, 8))):
        _write_sequence(root, name, [f for i in idx for f in synth["fulls"][i]])
        rows += [(name, 3 * j, 3 * j + 2) for j, i in enumerate(idx) if synth["labels"][i]]
    _write_sequence(root, "c", synth["fulls"][0])
    _write_labels(root, rows)
    return root


def _write_labels(root: Path, rows) -> None:
    with open(root / "labels.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sequence", "start", "end"])
        w.writerows(rows)


@pytest.fixture(scope="module")
def checkpoint(synth, tmp_path_factory):
    """A trainer-format checkpoint of an untrained tiny model (fixed seed)."""
    torch.manual_seed(0)
    name = f"{__name__}:tiny_net"
    model = build_model(name, 2, 3)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    torch.save(checkpoint_dict("best", model.backbone, name, 2, 3, synth["cfg"], epoch=3), path)
    return path, model.eval()


def test_checkpoint_with_a_whole_detector_state_dict(checkpoint, synth, tmp_path):
    path, model = checkpoint
    ck = torch.load(path, weights_only=True)
    ck["model"] = {f"module.{k}": v for k, v in model.state_dict().items()}  # DDP-style, with "backbone."
    torch.save(ck, tmp_path / "whole.pt")
    loaded = load_detector(tmp_path / "whole.pt", ["eval.stride=2"], device="cpu")
    assert loaded.config.eval.stride == 2 and loaded.in_channels == 3
    x = torch.from_numpy(synth["clips"][:2])
    with torch.no_grad():
        assert torch.equal(loaded.model(x), model(x))


def _direct_scores(model, clips: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return torch.softmax(model(torch.from_numpy(clips)), 1)[:, 1].double().numpy()


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# --------------------------------------------------------------------------- metrics


def test_metrics_match_a_hand_computed_confusion_matrix():
    y = [0, 0, 0, 0, 1, 1, 1, 1, 1, 1]
    p = [0, 0, 0, 1, 0, 0, 1, 1, 1, 1]  # TN 3, FP 1, FN 2, TP 4
    cm = confusion_matrix(y, p)
    assert cm.tolist() == [[3, 1], [2, 4]]
    assert accuracy(cm) == pytest.approx(0.7)
    assert sensitivity(cm) == pytest.approx(4 / 6)
    assert specificity(cm) == pytest.approx(3 / 4)
    assert confusion_matrix(torch.tensor(y), torch.tensor(p)).tolist() == cm.tolist()
    scores = np.array([0.1, 0.2, 0.3, 0.5, 0.0, 0.49, 0.5, 0.6, 0.9, 1.0])
    assert predict(scores, 0.5).tolist() == p  # a score equal to the threshold is a fall
    m = binary_metrics(y, torch.tensor(scores), 0.5)
    assert (m["tn"], m["fp"], m["fn"], m["tp"], m["n_fall"], m["n_no_fall"]) == (3, 1, 2, 4, 6, 4)
    with pytest.raises(ValueError, match="labels"):
        confusion_matrix([0, 2], [0, 1])


def test_undefined_rates_are_nan_and_json_null():
    m = binary_metrics([0, 0, 0], [0.1, 0.7, 0.2], 0.5)
    assert math.isnan(m["sensitivity"]) and m["specificity"] == pytest.approx(2 / 3)
    assert nan_to_none(m)["sensitivity"] is None
    json.dumps(nan_to_none(m), allow_nan=False)
    e = binary_metrics([], [], 0.5)
    assert e["n"] == 0 and all(math.isnan(e[k]) for k in ("accuracy", "sensitivity", "specificity"))
    assert math.isnan(specificity(confusion_matrix([1, 1], [1, 0])))


def test_threshold_for_target_sensitivity_on_hand_made_scores():
    y = [1, 1, 1, 1, 1, 0, 0, 0]
    s = [0.9, 0.8, 0.8, 0.3, 0.1, 0.95, 0.5, 0.2]
    assert threshold_for_sensitivity(y, s, 0.2) == 0.9    # 1 of 5 falls
    assert threshold_for_sensitivity(y, s, 0.6) == 0.8    # 3 of 5 (the tie at 0.8 brings both)
    assert threshold_for_sensitivity(y, s, 0.5) == 0.8    # ceil(2.5) = 3
    assert threshold_for_sensitivity(y, s, 0.8) == 0.3
    assert threshold_for_sensitivity(y, s, 1.0) == 0.1
    for target in (0.2, 0.5, 0.6, 0.8, 1.0):
        thr = threshold_for_sensitivity(y, s, target)
        assert binary_metrics(y, s, thr)["sensitivity"] >= target
        assert binary_metrics(y, s, np.nextafter(thr, 2.0))["sensitivity"] < target  # the highest such
    # 0.28 * 25 is 7.000000000000001 in floats: still 7 of 25 falls, not 8.
    y25, s25 = [1] * 25, list(np.arange(25, 0, -1) / 25.0)
    assert threshold_for_sensitivity(y25, s25, 0.28) == s25[6]
    with pytest.raises(ValueError, match="no falls"):
        threshold_for_sensitivity([0, 0], [0.1, 0.2], 0.9)
    with pytest.raises(ValueError, match="target"):
        threshold_for_sensitivity(y, s, 0.0)


def test_paper_columns_by_name():
    assert paper_column("intentional_fall") == "intentional_fall"
    assert paper_column("LTD Intentional-Fall test") == "intentional_fall"
    assert paper_column("dummy") == paper_column("Mannequin") == "dummy"
    assert paper_column("synthetic") == "synthetic" and paper_column("harbour_b") is None


# --------------------------------------------------------------------------- readers


def test_full_frame_images_warp_to_the_dataset_clip(synth, classes_full, geometry):
    folder = ClassesFolder(classes_full, geometry)
    got = {s.ident: s for s in folder}
    assert len(got) == N_SAMPLES and folder.geometry_counts == {"warped": 3 * N_SAMPLES}
    for i in range(N_SAMPLES):
        s = got[f"{'fall' if synth['labels'][i] else 'no_fall'}/s{i}.png"]
        assert s.clip.shape == (3, 185, 115) and s.clip.dtype == np.float32
        assert s.label == synth["labels"][i]
        # The PNG rounds the composite to whole levels; the bilinear warp keeps that within half a level.
        assert np.abs(s.clip - synth["clips"][i]).max() <= LEVEL + 1e-6


def test_precropped_and_resized_images_reproduce_the_clip(synth, classes_cropped, geometry, tmp_path):
    folder = ClassesFolder(classes_cropped, geometry)
    got = {s.ident: s for s in folder}
    assert folder.geometry_counts == {"cropped": 3 * N_SAMPLES}
    for i in range(N_SAMPLES):
        s = got[f"{'fall' if synth['labels'][i] else 'no_fall'}/s{i}.png"]
        assert np.abs(s.clip - synth["clips"][i]).max() <= 0.5 * LEVEL + 1e-6
    # Twice the size by pixel repetition: INTER_AREA averages each 2x2 block back exactly.
    big = np.repeat(np.repeat(np.rint(synth["clips"][0] * 255), 2, axis=1), 2, axis=2)
    (tmp_path / "fall").mkdir()
    write_stack_image(tmp_path / "fall" / "big.png", big)
    folder = ClassesFolder(tmp_path, geometry)
    (s,) = list(folder)
    assert folder.geometry_counts == {"resized": 3}
    assert np.abs(s.clip - synth["clips"][0]).max() <= 0.5 * LEVEL + 1e-6


def test_channel_order_frame_t_is_red(tmp_path, geometry):
    frames = np.stack([np.full((185, 115), v, np.uint8) for v in (10, 20, 30)])
    # cv2 writes BGR arrays: the last channel is red, and holds frame t.
    cv2.imwrite(str(tmp_path / "x.png"), np.stack([frames[2], frames[1], frames[0]], axis=-1))
    assert read_stack_image(tmp_path / "x.png").reshape(3, -1)[:, 0].tolist() == [10, 20, 30]
    assert read_stack_image(tmp_path / "x.png", "bgr").reshape(3, -1)[:, 0].tolist() == [30, 20, 10]
    write_stack_image(tmp_path / "y.png", frames)
    assert cv2.imread(str(tmp_path / "y.png"))[0, 0].tolist() == [30, 20, 10]  # B, G, R


def test_sequence_stacks_and_labels(synth, sequences, geometry):
    # Stride 3 puts the stacks on the samples: they are the dataset's clips and labels.
    seq = SequencesFolder(sequences, geometry, stride=3)
    stacks = {s.ident: s for s in seq}
    assert sorted(stacks) == sorted([f"{n}:{3 * j}-{3 * j + 2}" for n in "ab" for j in range(4)] + ["c:0-2"])
    for n, idx in (("a", range(0, 4)), ("b", range(4, 8))):
        for j, i in enumerate(idx):
            s = stacks[f"{n}:{3 * j}-{3 * j + 2}"]
            assert s.label == synth["labels"][i]
            assert np.abs(s.clip - synth["clips"][i]).max() <= LEVEL + 1e-6
    assert stacks["c:0-2"].label == 0  # no labels row: no fall
    # Stride 1: 10 stacks per 12-frame sequence, a fall when any frame lies in an interval.
    fall_a = np.repeat(synth["labels"][0:4], 3).astype(bool)
    seq1 = SequencesFolder(sequences, geometry, stride=1)
    got = {s.ident: s.label for s in seq1}
    assert len(got) == 10 + 10 + 1
    assert [got[f"a:{i}-{i + 2}"] for i in range(10)] == [int(fall_a[i:i + 3].any()) for i in range(10)]
    seq_all = SequencesFolder(sequences, geometry, stride=1, min_overlap=3)
    got = {s.ident: s.label for s in seq_all}
    assert [got[f"a:{i}-{i + 2}"] for i in range(10)] == [int(fall_a[i:i + 3].all()) for i in range(10)]


def test_video_sequence(synth, tmp_path, geometry):
    frames = [np.clip(np.rint(f), 0, 255).astype(np.uint8) for i in (0, 1) for f in synth["fulls"][i]]
    w = cv2.VideoWriter(str(tmp_path / "v.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 5, (384, 288), isColor=False)
    if not w.isOpened():
        pytest.skip("no mp4 writer in this OpenCV build")
    for f in frames:
        w.write(f)
    w.release()
    _write_labels(tmp_path, [("v", 2, 3)])
    got = [(s.ident, s.label) for s in SequencesFolder(tmp_path, geometry)]
    assert got == [("v:0-2", 1), ("v:1-3", 1), ("v:2-4", 1), ("v:3-5", 1)]
    _write_labels(tmp_path, [("v", 2, 6)])  # the video has frames 0-5
    with pytest.raises(DataError, match="beyond its last frame 5"):
        list(SequencesFolder(tmp_path, geometry))


# --------------------------------------------------------------------------- CLI


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_scores_equal_the_model_on_the_dataset_clips(synth, classes_full, sequences, checkpoint, tmp_path,
                                                         capsys):
    path, model = checkpoint
    direct = _direct_scores(model, synth["clips"])
    # A threshold in the widest gap of the scores, so that rounding cannot flip a prediction.
    srt = np.sort(direct)
    gap = int(np.argmax(np.diff(srt)))
    thr = float(srt[gap:gap + 2].mean())
    rc, out, err = _run(["--checkpoint", path, "--data", classes_full, "--name", "intentional_fall",
                         "--data", sequences, "--name", "dummy", "--out", tmp_path, "--threshold", thr,
                         "eval.stride=3"], capsys)
    assert rc == 0, err
    m = json.loads((tmp_path / "intentional_fall_metrics.json").read_text())
    want = binary_metrics(synth["labels"], direct, thr)
    assert m["metrics"]["confusion_matrix"] == want["confusion_matrix"]
    assert m["metrics"]["accuracy"] == pytest.approx(want["accuracy"])
    with torch.no_grad():  # the mean cross-entropy of the logits (8-bit images: nearly the clips')
        loss = nn.functional.cross_entropy(model(torch.from_numpy(synth["clips"])),
                                           torch.from_numpy(synth["labels"]).long())
    assert m["metrics"]["loss"] == pytest.approx(float(loss), abs=2e-3)
    assert m["paper_column"] == "intentional_fall" and m["n_skipped"] == 0
    rows = {r["id"]: r for r in _read_csv(tmp_path / "intentional_fall_predictions.csv")}
    for i in range(N_SAMPLES):
        r = rows[f"{'fall' if synth['labels'][i] else 'no_fall'}/s{i}.png"]
        assert float(r["score"]) == pytest.approx(direct[i], abs=2e-3)
    d = json.loads((tmp_path / "dummy_metrics.json").read_text())
    assert d["metrics"]["n"] == 9 and d["stride"] == 3 and d["format"] == "sequences"
    assert d["metrics"]["n_fall"] == int(synth["labels"].sum())
    png = cv2.imread(str(tmp_path / "dummy_confusion.png"))
    assert png is not None and png.shape[2] == 3
    md = (tmp_path / "results.md").read_text()
    assert "## Table 2" in md and "## Table 3" in md and "| intentional_fall | intentional_fall | 8 |" in md
    assert "pred no fall" in out and "Table 2" in out


def test_cli_target_sensitivity_on_validation_folder(synth, classes_full, checkpoint, tmp_path, capsys):
    path, model = checkpoint
    rc, _, err = _run(["--checkpoint", path, "--data", classes_full, "--target-sensitivity", "1.0",
                       "--val-data", classes_full, "--out", tmp_path], capsys)
    assert rc == 0, err
    m = json.loads((tmp_path / f"{classes_full.name}_metrics.json").read_text())
    scores = [float(r["score"]) for r in _read_csv(tmp_path / f"{classes_full.name}_predictions.csv")
              if r["label"] == "1"]
    assert m["threshold_selection"]["mode"] == "target_sensitivity"
    assert m["metrics"]["threshold"] == pytest.approx(min(scores), abs=1e-6)
    assert m["metrics"]["sensitivity"] == 1.0


def test_cli_synthetic_test_split(synth, checkpoint, tmp_path, capsys):
    path, model = checkpoint
    rc, _, err = _run(["--checkpoint", path, "--synthetic-test", 2, "--out", tmp_path], capsys)
    assert rc == 0, err
    m = json.loads((tmp_path / "synthetic_metrics.json").read_text())
    assert m["metrics"]["n"] == 2 and m["metrics"]["n_fall"] == int(synth["labels"][:2].sum())
    rows = _read_csv(tmp_path / "synthetic_predictions.csv")
    assert [r["id"] for r in rows] == ["test:0", "test:1"]
    assert [float(r["score"]) for r in rows] == pytest.approx(_direct_scores(model, synth["clips"][:2]), abs=1e-5)


def test_results_tables_put_the_paper_beside_ours():
    def res(key, col, acc, sens, spec):
        m = {"n": 10, "n_fall": 5, "n_no_fall": 5, "tp": 4, "fn": 1, "fp": 0, "tn": 5, "threshold": 0.5,
             "accuracy": acc, "sensitivity": sens, "specificity": spec}
        return DatasetResult(key, DatasetSpec(key, None), col, Scores(np.zeros(0), np.zeros(0), []), m, {})

    md = results_tables("resnet18", [res("synthetic", "synthetic", 0.97, 0.96, 0.98),
                                     res("intentional_fall", "intentional_fall", 0.9, 0.8, float("nan")),
                                     res("harbour_b", None, 0.5, 0.5, 0.5)])
    lines = md.splitlines()
    assert "| Network | Synthetic | Intentional Fall | Dummy | harbour_b |" in lines
    assert "| ResNet-18 (ours) | 97.00 | 90.00 | — | 50.00 |" in lines
    assert "| ResNet-18 (paper) | 98.75 | 89.61 | 75.00 | — |" in lines
    assert "| ResNet-18 (ours) | 80.00 | n/a | — | — | 50.00 | 50.00 |" in lines
    assert "| ResNet-18 (paper) | 94.00 | 88.00 | 57.00 | 88.00 | — | — |" in lines
    assert "| AlexNet (paper) | 99.52 | 98.70 | 75.00 |" in results_tables("alexnet", [res("d", "dummy", 1, 1, 1)])


def test_confusion_png_colours_by_count(tmp_path):
    img = confusion_png(np.array([[50, 2], [0, 18]]), tmp_path / "cm.png", "test")
    assert np.array_equal(cv2.imread(str(tmp_path / "cm.png")), img)
    corner = lambda r, c: img[60 + r * 150 + 6, 130 + c * 150 + 6].astype(int).sum()  # noqa: E731
    assert corner(0, 0) < corner(1, 1) < corner(0, 1) <= corner(1, 0)  # darker = more


# --------------------------------------------------------------------------- bad input


def _copy_classes(src: Path, dst: Path) -> Path:
    for d in ("fall", "no_fall"):
        (dst / d).mkdir(parents=True)
        for p in sorted((src / d).iterdir()):
            (dst / d / p.name).write_bytes(p.read_bytes())
    return dst


def _copy_sequences(src: Path, dst: Path, rows) -> Path:
    for d in sorted(p for p in src.iterdir() if p.is_dir()):
        (dst / d.name).mkdir(parents=True)
        for p in d.iterdir():
            (dst / d.name / p.name).write_bytes(p.read_bytes())
    _write_labels(dst, rows)
    return dst


def _bad_unreadable(root):
    (root / "fall" / "broken.png").write_bytes(b"not an image at all" * 20)
    return "broken.png"


def _bad_truncated_png(root):
    p = root / "fall" / "trunc.png"
    src = next((root / "no_fall").iterdir()).read_bytes()
    p.write_bytes(src[: len(src) // 2])
    return "trunc.png"


def _bad_truncated_jpeg(root):
    p = root / "no_fall" / "trunc.jpg"
    rgb = (np.random.default_rng(0).uniform(0, 255, (185, 115, 3))).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", rgb)
    p.write_bytes(buf.tobytes()[: len(buf) * 2 // 3])
    return "trunc.jpg"


def _bad_grey(root):
    cv2.imwrite(str(root / "fall" / "grey.png"), np.zeros((185, 115), np.uint8))
    return "grey.png"


def _bad_rgba(root):
    cv2.imwrite(str(root / "no_fall" / "rgba.png"), np.zeros((185, 115, 4), np.uint8))
    return "rgba.png"


def _bad_empty_folder(root):
    for p in (root / "fall").iterdir():
        p.unlink()
    return "fall"


def _error_then_skip(argv: list, capsys, metrics_json: Path) -> tuple[str, str, dict]:
    """Bad input: exit 2 with a one-line error; with --skip-bad exit 0. Returns the
    error, the --skip-bad run's stderr and the metrics JSON it wrote."""
    rc, _, err = _run(argv, capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    rc, _, skip_err = _run(argv + ["--skip-bad"], capsys)
    assert rc == 0, skip_err
    return err, skip_err, json.loads(metrics_json.read_text())


@pytest.mark.parametrize("make_bad", [_bad_unreadable, _bad_truncated_png, _bad_truncated_jpeg, _bad_grey,
                                      _bad_rgba, _bad_empty_folder])
def test_bad_classes_input(make_bad, classes_cropped, checkpoint, tmp_path, capsys):
    root = _copy_classes(classes_cropped, tmp_path / "data")
    bad = make_bad(root)
    argv = ["--checkpoint", checkpoint[0], "--data", root, "--out", tmp_path / "out"]
    err, skip_err, m = _error_then_skip(argv, capsys, tmp_path / "out" / "data_metrics.json")
    assert bad in err and "error" in err
    assert m["n_skipped"] == 1 and bad in m["skipped"][0]["path"] and "skipped" in skip_err
    assert m["metrics"]["n"] == N_SAMPLES - (sum(1 for p in (classes_cropped / "fall").iterdir())
                                             if make_bad is _bad_empty_folder else 0)
    if make_bad is _bad_empty_folder:
        assert m["metrics"]["sensitivity"] is None


@pytest.mark.parametrize("row, expect", [
    (("missing_seq", 0, 2), "missing_seq"),
    (("a", 5, 4), "start 5 > end 4"),
    (("a", 10, 12), "beyond its last frame 11"),
    (("a", -1, 2), "negative"),
    (("a", "x", 2), "integers"),
])
def test_bad_labels(row, expect, sequences, checkpoint, tmp_path, capsys):
    root = _copy_sequences(sequences, tmp_path / "seq", [row])
    argv = ["--checkpoint", checkpoint[0], "--data", root, "--out", tmp_path / "out"]
    err, _, m = _error_then_skip(argv, capsys, tmp_path / "out" / "seq_metrics.json")
    assert expect in err and "labels.csv" in err
    assert m["n_skipped"] == 1
    # A missing sequence drops its row; a bad interval drops its whole sequence (10 stacks).
    assert m["metrics"]["n"] == (21 if row[0] == "missing_seq" else 11)


def test_bad_sequence_frame_and_empty_sequence(sequences, checkpoint, tmp_path, capsys):
    root = _copy_sequences(sequences, tmp_path / "seq", [])
    (root / "a" / "frame_4.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    (root / "empty").mkdir()
    argv = ["--checkpoint", checkpoint[0], "--data", root, "--out", tmp_path / "out"]
    rc, _, err = _run(argv, capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "empty" in err
    rc, _, err = _run(argv + ["--skip-bad"], capsys)
    assert rc == 0, err
    m = json.loads((tmp_path / "out" / "seq_metrics.json").read_text())
    assert m["n_skipped"] == 2 and m["stacks_skipped"] == 3  # frame 4 is in stacks 2-4, 3-5, 4-6
    assert m["metrics"]["n"] == 21 - 3


def test_empty_or_missing_data_folder(checkpoint, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for d in (tmp_path / "empty", tmp_path / "nowhere"):
        rc, _, err = _run(["--checkpoint", checkpoint[0], "--data", d, "--out", tmp_path / "o", "--skip-bad"],
                          capsys)
        assert rc == 2 and str(d) in err and len(err.strip().splitlines()) == 1


def test_bad_checkpoints(synth, tmp_path, capsys):
    rc, _, err = _run(["--checkpoint", tmp_path / "none.pt", "--synthetic-test", 1], capsys)
    assert rc == 2 and "none.pt" in err and "does not exist" in err
    torch.save({"model": {}, "model_name": "alexnet"}, tmp_path / "partial.pt")
    rc, _, err = _run(["--checkpoint", tmp_path / "partial.pt", "--synthetic-test", 1], capsys)
    assert rc == 2 and "partial.pt" in err and "num_classes, in_channels, config" in err
    (tmp_path / "junk.pt").write_bytes(b"junk")
    rc, _, err = _run(["--checkpoint", tmp_path / "junk.pt", "--synthetic-test", 1], capsys)
    assert rc == 2 and "junk.pt" in err
    torch.manual_seed(0)
    other = build_model(f"{__name__}:tiny_net", 2, 3)
    state = {k: v for k, v in other.state_dict().items() if "4." not in k}  # drop the linear layer
    torch.save({"model": state, "model_name": f"{__name__}:tiny_net", "num_classes": 2, "in_channels": 3,
                "config": synth["cfg"].to_dict()}, tmp_path / "unfit.pt")
    rc, _, err = _run(["--checkpoint", tmp_path / "unfit.pt", "--synthetic-test", 1], capsys)
    assert rc == 2 and "do not fit" in err and len(err.strip().splitlines()) == 1


def test_script_exit_code_and_one_line(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "evaluate.py"), "--checkpoint", str(tmp_path / "x.pt"),
                        "--data", str(tmp_path)], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"evaluate.py: error: {tmp_path / 'x.pt'}: checkpoint file does not exist"]


def test_cli_alarms_on_sequences(synth, sequences, checkpoint, tmp_path, capsys):
    # Threshold 0: every stack is a fall, so the events follow from the layout alone. Stride 3 puts
    # stacks on the samples: a fall sample j of a sequence is the interval 3j..3j+2, alarmed by its
    # own stack with delay 2 frames; all alarms of a sequence are one event (1 s gap), a false alarm
    # only in a sequence without falls (c, and a or b if they hold none).
    path, _ = checkpoint
    rc, out, err = _run(["--checkpoint", path, "--data", sequences, "--name", "dummy", "--out", tmp_path,
                         "--threshold", 0.0, "--fps", 25, "--alarm", "1/1", "eval.stride=3"], capsys)
    assert rc == 0, err
    a = json.loads((tmp_path / "dummy_alarms.json").read_text())
    rules = [(r["rule"]["k"], r["rule"]["n"]) for r in a["rules"]]
    assert rules == [(1, 1), (2, 3), (3, 5)]
    r = a["rules"][0]
    n_falls = int(synth["labels"].sum())
    assert r["n_falls"] == n_falls and r["n_detected"] == n_falls
    assert all(f["delay_s"] == pytest.approx(2 / 25.0) for f in r["falls"])
    no_fall_seqs = 1 + sum(int(not synth["labels"][idx].any()) for idx in (slice(0, 4), slice(4, 8)))
    assert r["n_false_alarms"] == no_fall_seqs
    outside = (12 + 12 + 3) - 3 * n_falls
    assert r["no_fall_footage_h"] == pytest.approx(outside / 25.0 / 3600.0)
    assert f"{n_falls} of {n_falls} falls raised an alarm" in out
    assert "## Alarms" in (tmp_path / "results.md").read_text()
    # Threshold 1: nothing fires, nothing is alarmed.
    rc, _, err = _run(["--checkpoint", path, "--data", sequences, "--out", tmp_path / "none", "--threshold", 1.0,
                       "--alarm", "2/3", "eval.stride=3"], capsys)
    assert rc == 0, err
    r = json.loads((tmp_path / "none" / f"{sequences.name}_alarms.json").read_text())["rules"][0]
    assert r["rule"]["k"] == 2 and r["rule"]["fps"] == pytest.approx(1.0 / synth["cfg"].motion.frame_interval_s)
    assert r["n_detected"] == 0 and r["n_false_alarms"] == 0 and r["false_alarms_per_hour"] == 0.0


@pytest.mark.parametrize("argv, match", [
    (["--alarm", "3/2"], "--alarm: "), (["--alarm", "x"], "K/N"), (["--fps", "0"], "--fps: "),
    (["--fps", "1e9"], "--fps: "), (["--alarm-gap", "-1"], "--alarm-gap: "), (["--alarm-gap", "nan"], "--alarm-gap: "),
])
def test_cli_bad_alarm_rule(argv, match, sequences, checkpoint, tmp_path, capsys):
    rc, _, err = _run(["--checkpoint", checkpoint[0], "--data", sequences, "--out", tmp_path, *argv], capsys)
    assert rc == 2 and match in err and len(err.strip().splitlines()) == 1


def test_cli_alarm_options_without_sequences_warn(classes_full, checkpoint, tmp_path, capsys):
    rc, _, err = _run(["--checkpoint", checkpoint[0], "--data", classes_full, "--out", tmp_path, "--alarm", "2/3"],
                      capsys)
    assert rc == 0 and "apply to sequences folders only" in err
    assert not list(tmp_path.glob("*_alarms.json"))
