"""Real-background evaluation (thermalsynth_torch.realeval, evaluate.py
--real-backgrounds, eval.real_backgrounds at the end of training): a fixed-rule
detector's report against the same rule applied by hand to the same clips."""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch import nn

from thermalsynth_torch import evaluate as E
from thermalsynth_torch import load_config
from thermalsynth_torch import train as T
from thermalsynth_torch.checkpoint import checkpoint_dict
from thermalsynth_torch.dataset import ThermalSynthDataset
from thermalsynth_torch.models import INPUT_MEAN, INPUT_STD, build_model
from thermalsynth_torch.realeval import CONDITIONS, RealEvalError, condition_config, evaluate_real_backgrounds

RULE = "test_realeval.brightness_rule"  # importable: pytest puts tests/ on sys.path
N = 24
GAIN = 1e4
LTD = Path(__file__).resolve().parents[2] / "shared" / "data" / "ltd"
NO_FALL_KINDS = set(load_config(None).motion.no_fall_kinds) | {"empty"}


class BrightnessRule(nn.Module):
    """Fall logit ``GAIN * (mean(x) - threshold)``, no-fall logit 0: a fall
    exactly where the (normalised) clip's mean is at or above ``threshold``."""

    def __init__(self) -> None:
        super().__init__()
        self.threshold = nn.Parameter(torch.zeros((), dtype=torch.float64), requires_grad=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d = (x.double().mean(dim=(1, 2, 3)) - self.threshold) * GAIN
        return torch.stack([torch.zeros_like(d), d], 1).float()


def brightness_rule(num_classes: int = 2, in_channels: int = 3) -> nn.Module:
    return BrightnessRule()


def write_stills(folder: Path) -> Path:
    """Two textured 384 x 288 stills of a similar mean (the person, not the
    background alone, decides the rule)."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(5)
    for name, mean in (("harbour_a", 95.0), ("harbour_b", 100.0)):
        tex = cv2.GaussianBlur(rng.normal(0.0, 40.0, (288, 384)), (0, 0), 2.0)
        cv2.imwrite(str(folder / f"{name}.png"), np.clip(mean + tex, 0, 255).astype(np.uint8))
    return folder


def base_config():
    # More empty clips than the default, so that a few turn up among N; gulls and
    # glints in some, so that the hard-negative breakdown has groups to count.
    return load_config(None, ["motion.empty_ratio=0.5", "distractors.gull_probability=0.3",
                              "distractors.glint_probability=0.3"])


def rule_mean(clip: np.ndarray) -> float:
    """What :class:`BrightnessRule` sees of a clip: the mean of the detector's normalised input."""
    return float(((clip.astype(np.float64) - INPUT_MEAN) / INPUT_STD).mean())


@pytest.fixture(scope="module")
def by_hand(tmp_path_factory):
    """The stills, the clips of every condition rendered sample by sample, a
    threshold between the clip means, and a checkpoint of the rule with it."""
    tmp = tmp_path_factory.mktemp("realeval")
    folder = write_stills(tmp / "stills")
    cfg = base_config()
    clips = {}
    for c in CONDITIONS:
        ds = ThermalSynthDataset(condition_config(cfg, folder, c), split="test", num_samples=N, return_meta=True)
        clips[c] = []
        for i in range(N):
            clip, label, meta = ds.sample(i)
            clips[c].append((clip.numpy(), int(label), meta["kind"], meta["background_id"], meta["phase"],
                             {k for k, v in meta["distractors"].items() if v} | ({"bystanders"} if meta["n_bystanders"]
                                                                                 else set())))
    means = np.array([rule_mean(x) for c in CONDITIONS for x, *_ in clips[c]])
    s = np.sort(means)
    gaps = np.diff(s)[N // 2: 3 * N // 2]  # the widest gap in the middle half
    j = N // 2 + int(np.argmax(gaps))
    thr = float((s[j] + s[j + 1]) / 2)
    assert np.abs(means - thr).min() > 20.0 / GAIN, "no clear gap for the rule's threshold"
    model = build_model(RULE, 2, 3)
    model.backbone.threshold.fill_(thr)
    ck = tmp / "rule.pt"
    torch.save(checkpoint_dict("best", model.backbone, RULE, 2, 3, cfg, epoch=0, best_val_acc=0.0), ck)
    return {"folder": folder, "clips": clips, "threshold": thr, "checkpoint": ck, "tmp": tmp}


def hand_report(rows, thr):
    """Confusion matrix, empty-water false alarms, per-group (n, correct) and,
    per hard negative held by a no-fall clip, (n, called a fall) by hand."""
    cm = np.zeros((2, 2), np.int64)
    fa, n_empty, per_bg, per_kind, per_phase, per_neg = 0, 0, {}, {}, {}, {}
    for clip, label, kind, bg, phase, held in rows:
        pred = int(rule_mean(clip) >= thr)
        cm[label, pred] += 1
        if kind == "empty":
            n_empty += 1
            fa += pred
        for d, key in ((per_bg, bg), (per_kind, kind), (per_phase, phase)):
            n, ok = d.get(key, (0, 0))
            d[key] = (n + 1, ok + int(pred == label))
        if label == 0:
            for key in held or {"none"}:
                n, f = per_neg.get(key, (0, 0))
                per_neg[key] = (n + 1, f + pred)
    per_phase.pop("", None)  # not a fall
    return cm, fa, n_empty, per_bg, per_kind, per_phase, per_neg


def test_report_equals_the_rule_applied_by_hand(by_hand, capsys):
    out = by_hand["tmp"] / "eval"
    rc = E.main(["--checkpoint", str(by_hand["checkpoint"]), "--real-backgrounds", str(by_hand["folder"]),
                 "--real-samples", str(N), "--device", "cpu", "--workers", "2", "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    rep = json.loads((out / "real_backgrounds.json").read_text())
    assert rep["n_samples"] == N and rep["threshold"] == 0.5 and list(rep["conditions"]) == list(CONDITIONS)
    assert rep["backgrounds"] == ["stills/harbour_a", "stills/harbour_b"]
    for c, res in rep["conditions"].items():
        cm, fa, n_empty, per_bg, per_kind, per_phase, per_neg = hand_report(by_hand["clips"][c],
                                                                             by_hand["threshold"])
        assert 0 < cm[:, 1].sum() < N and 0 < cm[1].sum() < N, "the rule must predict, and the clips hold, both"
        m = res["metrics"]
        assert m["confusion_matrix"] == cm.tolist(), c
        assert (m["tn"], m["fp"], m["fn"], m["tp"]) == (cm[0, 0], cm[0, 1], cm[1, 0], cm[1, 1])
        assert m["accuracy"] == pytest.approx(np.trace(cm) / N)
        assert res["false_alarm_empty"] == {"n": n_empty, "false_alarms": fa, "rate": fa / n_empty}
        assert {b: (r["n"], r["tp"] + r["tn"]) for b, r in res["per_background"].items()} == per_bg
        assert {k: (r["n"], r["n_correct"]) for k, r in res["per_kind"].items()} == per_kind
        assert {k: (r["n"], r["n_correct"]) for k, r in res["per_phase"].items()} == per_phase
        assert {k: (r["n"], r["n_predicted_fall"]) for k, r in res["per_hard_negative"].items()} == per_neg
        assert {"gull", "glint", "none"} <= set(res["per_hard_negative"]), "the clips hold gulls, glints and neither"
        with_some = sum(1 for _, label, _, _, _, held in by_hand["clips"][c] if label == 0 and held)
        assert res["per_hard_negative"]["none"]["n"] + with_some == m["tn"] + m["fp"]  # "none" is the rest
        # every fall clip has its phase, every other none: the phases count the falls
        assert sum(r["n"] for r in res["per_phase"].values()) == m["tp"] + m["fn"] > 0
        assert set(res["per_phase"]) <= {"mid_air", "splash", "after_entry"}
        # The breakdowns add up to the whole.
        for part in (res["per_background"], res["per_kind"]):
            assert sum(r["n"] for r in part.values()) == m["n"] == N
        assert sum(r["tp"] + r["tn"] for r in res["per_background"].values()) == m["tp"] + m["tn"]
        assert sum(r["n_correct"] for r in res["per_kind"].values()) == m["tp"] + m["tn"]
        assert sum(r["n_predicted_fall"] for r in res["per_kind"].values()) == m["tp"] + m["fp"]
        assert sum(r["false_alarms_empty"] for r in res["per_background"].values()) == fa
        assert all(r["label"] == int(k not in NO_FALL_KINDS) for k, r in res["per_kind"].items())
    # Same indices in both conditions: the same people, labels and kinds.
    kinds = [{k: r["n"] for k, r in res["per_kind"].items()} for res in rep["conditions"].values()]
    assert kinds[0] == kinds[1]
    table = (out / "real_backgrounds.md").read_text()
    assert table in printed
    for name in [*rep["backgrounds"], *rep["conditions"]["still"]["per_kind"], *CONDITIONS,
                 *rep["conditions"]["still"]["per_phase"], *rep["conditions"]["still"]["per_hard_negative"]]:
        assert f"| {name} |" in table


def test_still_frames_are_one_still_and_shaken_ones_move(by_hand):
    # empty water without a hard negative: nothing in it moves of itself (gulls fly, glints flicker)
    empty = {c: [x for x, _, kind, _, _, held in rows if kind == "empty" and not held]
             for c, rows in by_hand["clips"].items()}
    assert empty["still"] and len(empty["still"]) == len(empty["shaken"])
    for still, shaken in zip(empty["still"], empty["shaken"], strict=True):
        assert all(np.array_equal(still[0], f) for f in still[1:])
        assert not np.array_equal(shaken[0], shaken[1]) and not np.array_equal(shaken[1], shaken[2])
        # A sub-pixel shake of the same still: small changes, the same picture.
        assert 0.0 < np.abs(shaken - still).mean() < 8.0 / 255.0
    # Labels, kinds, phases and the hard negatives held do not depend on the condition.
    same = [[(r[1], r[2], r[4], r[5]) for r in by_hand["clips"][c]] for c in ("still", "shaken")]
    assert any(r[5] for r in by_hand["clips"]["still"])
    assert same[0] == same[1]


def test_missing_or_empty_folder_is_one_line_naming_it(by_hand, tmp_path, capsys):
    empty = tmp_path / "no_images"
    empty.mkdir()
    (empty / "notes.txt").write_text("not an image")
    for folder, what in ((tmp_path / "missing", "no such folder"), (empty, "holds no image files")):
        with pytest.raises(RealEvalError, match=f"{folder}: {what}"):
            condition_config(base_config(), folder, "still")
        rc = E.main(["--checkpoint", str(by_hand["checkpoint"]), "--real-backgrounds", str(folder),
                     "--device", "cpu", "--out", str(tmp_path / "eval")])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and err[0].startswith("evaluate.py: error: --real-backgrounds: ")
        assert str(folder) in err[0] and what in err[0]


def tiny_net(num_classes: int, in_channels: int) -> nn.Module:
    return nn.Sequential(nn.Conv2d(in_channels, 4, 5, stride=4), nn.ReLU(), nn.AdaptiveMaxPool2d(1),
                         nn.Flatten(), nn.Linear(4, num_classes))


def tiny_run(out: Path, *extra: str) -> list[str]:
    return [f"train.out_dir={out}", "train.model=test_realeval.tiny_net", "dataset.epoch_size=16",
            "train.batch_size=16", "train.val_size=16", "train.test_size=16", "train.epochs=1",
            "train.num_workers=0", "train.device=cpu", "eval.batch_size=16", "eval.real_samples=16", *extra]


def test_end_of_training_scores_the_real_backgrounds(by_hand, tmp_path, capsys):
    out = tmp_path / "run"
    assert T.main(tiny_run(out, f"eval.real_backgrounds={by_hand['folder']}")) == 0
    printed = capsys.readouterr().out
    test = json.loads((out / "test_metrics.json").read_text())
    assert test["metrics"]["n"] == 16
    rep = test["real_backgrounds"]
    assert rep["n_samples"] == 16 and rep["folder"] == str(by_hand["folder"])
    for res in rep["conditions"].values():
        assert res["metrics"]["n"] == 16 and sum(r["n"] for r in res["per_kind"].values()) == 16
    assert "| shaken | 16 |" in printed and "stills/harbour_b" in printed


def test_end_of_training_without_the_folder_warns_once_and_finishes(tmp_path, capsys):
    out, missing = tmp_path / "run", tmp_path / "ltd"
    assert T.main(tiny_run(out, f"eval.real_backgrounds={missing}", "train.test_size=0")) == 0
    lines = capsys.readouterr().out.splitlines()
    assert f"eval.real_backgrounds: {missing} does not exist; real-background evaluation skipped" in lines
    assert sum("real-background evaluation skipped" in line for line in lines) == 1
    test = json.loads((out / "test_metrics.json").read_text())
    assert "real_backgrounds" not in test and "metrics" not in test  # test_size 0: neither part ran


def test_a_missing_relative_real_folder_says_where_it_was_looked_for(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert T.main(tiny_run(tmp_path / "run", "eval.real_backgrounds=no_ltd_here", "train.test_size=0")) == 0
    lines = capsys.readouterr().out.splitlines()
    want = (f"eval.real_backgrounds: no_ltd_here does not exist (a relative path is read from the folder the run "
            f"started in, {tmp_path}); real-background evaluation skipped")
    assert want in lines


def test_config_keys_are_validated():
    with pytest.raises(Exception, match="eval.real_samples"):
        load_config(None, ["eval.real_samples=0"])
    with pytest.raises(Exception, match="eval.real_backgrounds"):
        load_config(None, ["eval.real_backgrounds=3"])
    assert load_config(None).eval.real_backgrounds is None


@pytest.mark.skipif(not LTD.is_dir(), reason="needs ../shared/data/ltd (the four shared LTD frames)")
def test_the_four_shared_ltd_frames_are_four_backgrounds():
    model = build_model(RULE, 2, 3)
    rep = evaluate_real_backgrounds(model, base_config(), LTD, 16, workers=0, batch_size=8)
    stems = sorted(f"ltd/{p.stem}" for p in LTD.glob("*.jpg"))
    assert len(stems) == 4 and set(rep["backgrounds"]) <= set(stems)
    for res in rep["conditions"].values():
        assert sum(r["n"] for r in res["per_background"].values()) == 16


@pytest.mark.parametrize("workers", [0, 2])
def test_one_render_for_both_conditions_gives_each_conditions_clips_to_the_bit(by_hand, workers):
    # each sample rendered once and warped still and shaken (realeval._MetaStream with also=...) must give the
    # clips of one dataset per condition, sample by sample (the fixture's); and the scores of score_clips
    from thermalsynth_torch.realeval import meta_loader, score_clips, score_conditions

    cfgs = {c: condition_config(base_config(), by_hand["folder"], c) for c in CONDITIONS}
    names = list(CONDITIONS)
    seen = 0
    for x, y, i, k, b, ph, _ in meta_loader(cfgs[names[0]], "test", N, 8, workers,
                                            also=[cfgs[c] for c in names[1:]]):
        assert x.shape[1] == len(names)
        for row, idx in enumerate(i.tolist()):
            for j, c in enumerate(names):
                clip, label, kind, bg, phase, _ = by_hand["clips"][c][idx]
                assert np.array_equal(x[row, j].numpy(), clip), (c, idx)
                assert (int(y[row]), k[row], b[row], ph[row]) == (label, kind, bg, phase)
            seen += 1
    assert seen == N
    assert not np.array_equal(by_hand["clips"]["still"][0][0], by_hand["clips"]["shaken"][0][0])  # they differ
    model = build_model(RULE, 2, 3)
    model.backbone.threshold.fill_(by_hand["threshold"])
    joint = score_conditions(model, cfgs, N, 8, workers, torch.device("cpu"))
    for c in names:
        alone = score_clips(model, cfgs[c], N, 8, workers, torch.device("cpu"))
        assert np.array_equal(joint[c].scores, alone.scores) and np.array_equal(joint[c].index, alone.index)
        assert (joint[c].kinds, joint[c].phases, joint[c].negatives) == (alone.kinds, alone.phases, alone.negatives)


def test_conditions_that_differ_beyond_the_sensor_are_refused(by_hand):
    from thermalsynth_torch.realeval import meta_loader

    still = condition_config(base_config(), by_hand["folder"], "still")
    other = condition_config(load_config(None, ["motion.empty_ratio=0.9"]), by_hand["folder"], "shaken")
    with pytest.raises(ValueError, match="sensor section only"):
        meta_loader(still, "test", 4, 4, 0, also=[other])
