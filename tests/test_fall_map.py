"""The fall map (thermalsynth_torch.fall_map): the target against the
sample's own mask put through the water warp, the pooled targets and the
loss against hand values, the layer it reads, and training with it (resume
included)."""
from __future__ import annotations

import math
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from test_train import debug_record, tiny, tiny_net  # noqa: E402

from thermalsynth_torch import ThermalSynthDataset, load_config  # noqa: E402
from thermalsynth_torch import train as T  # noqa: E402
from thermalsynth_torch.checkpoint import checkpoint_dict, load_detector  # noqa: E402
from thermalsynth_torch.config import ConfigError  # noqa: E402
from thermalsynth_torch.fall_map import (  # noqa: E402
    MAP_CLASSES,
    FallMapHead,
    WithFallMap,
    fall_map,
    fall_map_loss,
    fall_map_tap,
    fall_map_targets,
    map_channels,
    scene_map,
)
from thermalsynth_torch.models import FallDetector, build_model  # noqa: E402
from thermalsynth_torch.trainer import DEBUG_ENV, ReplayStore  # noqa: E402
from thermalsynth_torch.warp import water_warp_opencv  # noqa: E402


def test_fall_map_is_the_union_of_the_frames_for_a_fall_only():
    inside = np.zeros((3, 5, 4), bool)
    inside[0, 1, 1] = inside[2, 4, 3] = inside[1, 1, 1] = True
    m = fall_map(inside, 1, 5, 4)
    assert m.dtype == bool and sorted(map(tuple, np.argwhere(m).tolist())) == [(1, 1), (4, 3)]
    assert not fall_map(inside, 0, 5, 4).any()  # a person who did not fall marks nothing
    assert not fall_map(None, 1, 5, 4).any() and fall_map(None, 1, 5, 4).shape == (5, 4)
    with pytest.raises(ValueError, match=r"\(T, 6, 4\)"):
        fall_map(inside, 1, 6, 4)


def test_targets_mark_the_cell_that_covers_each_pixel():
    maps = torch.zeros((2, 185, 115), dtype=torch.bool)
    maps[0, 0, 0] = maps[0, 184, 114] = maps[0, 92, 57] = True
    t = fall_map_targets(maps, (23, 14))
    assert t.shape == (2, 1, 23, 14) and t.dtype == torch.float32
    # adaptive pooling: cell i of n over L pixels covers [floor(i L / n), ceil((i + 1) L / n))
    expected = {(0, 0), (22, 13)}
    for y, x in ((92, 57),):
        expected |= {(i, j) for i in range(23) for j in range(14)
                     if math.floor(i * 185 / 23) <= y < math.ceil((i + 1) * 185 / 23)
                     and math.floor(j * 115 / 14) <= x < math.ceil((j + 1) * 115 / 14)}
    assert {tuple(p) for p in torch.nonzero(t[0, 0]).tolist()} == expected
    assert t[1].sum() == 0
    with pytest.raises(ValueError, match=r"\(B, H, W\)"):
        fall_map_targets(maps[0], (23, 14))


def test_loss_is_the_weighted_binary_cross_entropy_by_hand():
    logits = torch.zeros((1, 1, 2, 2))
    target = torch.tensor([[[[1.0, 0.0], [0.0, 0.0]]]])
    # at logit 0 every cell costs ln 2: the one person cell pos_weight times
    assert float(fall_map_loss(logits, target, 10.0)) == pytest.approx((10 + 3) / 4 * math.log(2), rel=1e-6)
    logits[0, 0, 0, 0], logits[0, 0, 1, 1] = 3.0, -2.0
    by_hand = (10 * math.log1p(math.exp(-3.0)) + 2 * math.log(2) + math.log1p(math.exp(-2.0))) / 4
    assert float(fall_map_loss(logits, target, 10.0)) == pytest.approx(by_hand, rel=1e-6)
    with pytest.raises(ValueError, match="differ"):
        fall_map_loss(logits, target[..., :1], 10.0)
    with pytest.raises(ValueError, match="pos_weight"):
        fall_map_loss(logits, target, 0.0)


def test_the_layer_read_is_the_last_at_an_eighth_of_the_input_or_the_one_named():
    det = build_model("thermalsynth_torch.models:small_cnn", 2, 3)
    # small_cnn: the conv pair at 1/8 ends with the ReLU backbone.19 (23 x 14 of 185 x 115), then a pool to 1/16
    assert fall_map_tap(det, "auto", (3, 185, 115)) == ("backbone.19", 48, (23, 14))
    assert fall_map_tap(det, "backbone.12", (3, 185, 115)) == ("backbone.12", 32, (46, 29))
    with pytest.raises(ConfigError, match=r"train\.fall_map_layer: 'backbone\.99' is not a module"):
        fall_map_tap(det, "backbone.99", (3, 185, 115))
    with pytest.raises(ConfigError, match=r"train\.fall_map_layer: 'backbone\.25' outputs \(1, 2\), not a feature"):
        fall_map_tap(det, "backbone.25", (3, 185, 115))
    assert det.training  # the probe left the mode as it was
    # the probe is made where the model is (a model on CUDA would fail a CPU probe; meta stands in for it)
    assert fall_map_tap(build_model("thermalsynth_torch.models:small_cnn", 2, 3).to("meta"), "auto",
                        (3, 185, 115)) == ("backbone.19", 48, (23, 14))
    name, _, (h, w) = fall_map_tap(build_model("resnet18", 2, 3), "auto", (3, 185, 115))
    assert name.startswith("backbone.layer2") and (h, w) == (24, 15)


def test_head_reads_the_features_of_each_forward_pass():
    det = FallDetector(tiny_net(2, 3), "tiny", 2, 3).eval()
    head = FallMapHead(det, "auto", (3, 185, 115))
    both = WithFallMap(det, head)
    x = torch.rand(4, 3, 185, 115)
    logits, maps = both(x)
    feats = {}
    hook = dict(det.named_modules())[head.layer].register_forward_hook(lambda _m, _i, o: feats.__setitem__("f", o))
    det(x)
    hook.remove()
    assert logits.shape == (4, 2) and maps.shape == (4, 1, *head.size)
    torch.testing.assert_close(maps, head.conv(feats["f"]))
    with torch.no_grad():
        det(x[:2])
    assert head().shape[0] == 4  # a pass without gradients (validation, scoring) keeps no features
    head.remove()
    det(x[:1])
    assert head().shape[0] == 4  # removed: the model's passes no longer reach the head


def test_the_map_loss_trains_the_layers_up_to_the_one_read_and_not_the_classifier():
    det = FallDetector(tiny_net(2, 3), "tiny", 2, 3)
    both = WithFallMap(det, FallMapHead(det, "backbone.5", (3, 64, 48)))
    _, maps = both(torch.rand(2, 3, 64, 48))
    fall_map_loss(maps, torch.ones_like(maps), 10.0).backward()
    grads = {n: p.grad for n, p in both.named_parameters()}
    assert grads["model.backbone.0.weight"].abs().sum() > 0 and grads["head.conv.weight"].abs().sum() > 0
    assert grads["model.backbone.6.weight"] is None and grads["model.backbone.12.weight"] is None


def test_dataset_fall_map_is_the_meta_mask_through_the_water_warp():
    cfg = load_config("quick", ["motion.fall_ratio=0.5", "sensor.enabled=false"])
    ds = ThermalSynthDataset(cfg, split="val", return_fall_map=True, return_meta=True, num_samples=10)
    plain = ThermalSynthDataset(cfg, split="val", num_samples=10)
    wc = cfg.warp
    falls = 0
    for i in range(10):
        clip, label, fmap, meta = ds.sample(i)
        assert torch.equal(clip, plain.sample(i)[0])  # the option changes no sample
        assert fmap.dtype == torch.bool and fmap.shape == (wc.height, wc.width)
        assert np.array_equal(meta["fall_map"], fmap.numpy())
        warped = water_warp_opencv(meta["mask"].astype(np.float32), wc.polygon, wc.height, wc.width) > 0.5
        if int(label) == 1:
            falls += 1
            assert np.array_equal(fmap.numpy(), warped.any(axis=0))
            assert fmap.sum() >= cfg.dataset.min_visible_px
        else:
            assert not fmap.any()  # a person on the quay is no fall's pixel
    assert 0 < falls < 10


def test_scene_map_stacks_the_fall_map_and_the_union_of_each_class():
    fall = np.zeros((5, 4), bool)
    fall[2, 2] = True
    gull = np.zeros((3, 5, 4), bool)
    gull[0, 0, 1] = gull[2, 4, 0] = True
    person = np.zeros((3, 5, 4), bool)
    person[1, 3, 3] = True
    m = scene_map(fall, {"gull": gull, "person": person, "boat": None}, 5, 4)
    assert m.shape == (len(MAP_CLASSES), 5, 4) and m.dtype == bool
    at = {MAP_CLASSES[c]: sorted(map(tuple, np.argwhere(m[c]).tolist())) for c in range(len(MAP_CLASSES))}
    assert at == {"fall": [(2, 2)], "person": [(3, 3)], "gull": [(0, 1), (4, 0)], "floating": [], "boat": [],
                  "glint": []}
    with pytest.raises(ValueError, match="unknown classes.*'fish'"):
        scene_map(fall, {"fish": gull}, 5, 4)
    with pytest.raises(ValueError, match=r"'gull' crop pixels \(T, 6, 4\)"):
        scene_map(np.zeros((6, 4), bool), {"gull": gull}, 6, 4)


@pytest.mark.parametrize("bad, why", [(["fall", "fish"], "unknown"), ([], "empty"), (["gull", "gull"], "repeated"),
                                      ("fall", "expected True / False or a list")])
def test_map_channels_name_the_field_and_the_fault(bad, why):
    assert map_channels(["glint", "fall"]) == (5, 0) and map_channels(False) is None
    with pytest.raises(ConfigError, match=rf"train\.fall_map_classes: .*{why}"):
        map_channels(bad, "train.fall_map_classes")


def test_a_head_of_several_maps_and_its_targets():
    det = FallDetector(tiny_net(2, 3), "tiny", 2, 3)
    head = FallMapHead(det, "auto", (3, 185, 115), maps=4)
    _, maps = WithFallMap(det, head)(torch.rand(2, 3, 185, 115))
    assert maps.shape == (2, 4, *head.size)
    sm = torch.zeros((2, 4, 185, 115), dtype=torch.bool)
    sm[1, 3, 100, 50] = True
    t = fall_map_targets(sm, head.size)
    # each channel pooled as a fall map alone is (a pixel can sit in two overlapping cells)
    assert t.shape == maps.shape and t.sum() == t[1, 3].sum() >= 1
    torch.testing.assert_close(t[:, 3], fall_map_targets(sm[:, 3], head.size)[:, 0])
    assert float(fall_map_loss(maps.detach(), t, 30.0)) > 0
    with pytest.raises(ValueError, match="maps must be an integer >= 1"):
        FallMapHead(det, "auto", (3, 185, 115), maps=0)


def test_dataset_scene_map_marks_people_and_hard_negatives_where_they_are():
    cfg = load_config("quick", ["motion.fall_ratio=0.4", "distractors.gull_probability=0.5",
                                "distractors.floating_probability=0.5", "distractors.boat_probability=0.3",
                                "distractors.glint_probability=0.5"])
    n = 24
    ds = ThermalSynthDataset(cfg, split="val", return_fall_map=list(MAP_CLASSES), return_meta=True, num_samples=n)
    plain = ThermalSynthDataset(cfg, split="val", num_samples=n)
    two = ThermalSynthDataset(cfg, split="val", return_fall_map=["gull", "fall"], num_samples=n)
    fall_only = ThermalSynthDataset(cfg, split="val", return_fall_map=["fall"], num_samples=n)
    wc = cfg.warp
    shown = {c: 0 for c in MAP_CLASSES}
    for i in range(n):
        clip, label, sm, meta = ds.sample(i)
        assert torch.equal(clip, plain.sample(i)[0])  # the scene map changes no sample
        assert sm.dtype == torch.bool and sm.shape == (len(MAP_CLASSES), wc.height, wc.width)
        assert np.array_equal(sm[0].numpy(), meta["fall_map"]) and np.array_equal(meta["scene_map"], sm.numpy())
        assert torch.equal(two.sample(i)[2], sm[[2, 0]])  # the channels asked for, in that order
        assert torch.equal(fall_only.sample(i)[2], sm[[0]])  # made without the scene map's other channels
        warped = water_warp_opencv(meta["mask"].astype(np.float32), wc.polygon, wc.height, wc.width) > 0.5
        if int(label) == 0 and meta["n_bystanders"] == 0:
            # a person who does not fall: its own pixels in the crop, and nothing else is a person
            assert np.array_equal(sm[1].numpy(), warped.any(axis=0))
        if int(label) == 1 and meta["n_bystanders"] == 0:
            assert not sm[1].any()  # the falling person is the fall's, not a person's who does not fall
        for c, kind in enumerate(MAP_CLASSES[2:], start=2):
            if sm[c].any():
                assert meta["distractors"][kind] > 0  # no class pixels without its object
        shown = {c: shown[c] + int(sm[k].any()) for k, c in enumerate(MAP_CLASSES)}
    assert all(shown[c] > 0 for c in ("fall", "person", "gull", "floating", "glint")), shown


def test_a_hard_negative_channel_holds_the_pixels_the_object_changes():
    # The same samples with the gulls and without (their draws are their own generator's; the sensor model,
    # whose JPEG would spread a change over its blocks, off): every pixel a gull changes by more than 12 levels
    # lies in the gull channel or next to it, and a gull that shows has a channel.
    ov = ["sensor.enabled=false", "distractors.floating_probability=0", "distractors.boat_probability=0",
          "distractors.glint_probability=0"]
    on = ThermalSynthDataset(load_config("quick", ov + ["distractors.gull_probability=1"]), split="val",
                             num_samples=16, return_fall_map=["gull"])
    off = ThermalSynthDataset(load_config("quick", ov + ["distractors.gull_probability=0"]), split="val",
                              num_samples=16)
    import cv2

    shown = 0
    for i in range(16):
        clip, _, gull = on.sample(i)
        changed = ((clip - off.sample(i)[0]).abs() * 255 > 12).any(dim=0).numpy()
        near = cv2.dilate(gull[0].numpy().astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        if changed.any():
            shown += 1
            assert gull.any() and (changed & ~near).sum() <= max(2, 0.05 * changed.sum()), i
    assert shown >= 4


def test_config_validates_the_fall_map_fields():
    tc = load_config(None, ["train.fall_map_weight=0.5", "train.fall_map_pos_weight=3"]).train
    assert (tc.fall_map_weight, tc.fall_map_pos_weight, tc.fall_map_layer) == (0.5, 3.0, "auto")
    with pytest.raises(ConfigError, match=r"train\.fall_map_weight"):
        load_config(None, ["train.fall_map_weight=-1"])
    with pytest.raises(ConfigError, match=r"train\.fall_map_pos_weight"):
        load_config(None, ["train.fall_map_pos_weight=0"])


def test_training_with_the_fall_map_resumes_exactly_and_saves_the_detector_alone(tmp_path, monkeypatch, capsys):
    common = ("dataset.epoch_size=48", "train.num_workers=2", "train.passes=2", "train.lr=0.01",
              "train.fall_map_weight=1.0")
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_full"))
    assert T.main(tiny(tmp_path / "full", *common)) == 0
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_part"))
    assert T.main(tiny(tmp_path / "part", *common) + ["--stop-after-steps", "4"]) == 0
    ck = torch.load(tmp_path / "part" / "last.pt", weights_only=True)
    assert set(ck["fall_map_head"]) == {"conv.weight", "conv.bias"}
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_resumed"))
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), f"train.out_dir={tmp_path / 'resumed'}"]) == 0
    full = debug_record(tmp_path / "dbg_full")["train"]
    resumed = debug_record(tmp_path / "dbg_resumed")["train"]
    assert [s["indices"] for s in resumed] == [s["indices"] for s in full[4:]]
    assert [s["loss"] for s in resumed] == pytest.approx([s["loss"] for s in full[4:]], rel=1e-5)
    a = torch.load(tmp_path / "full" / "last.pt", weights_only=True)
    b = torch.load(tmp_path / "resumed" / "last.pt", weights_only=True)
    for k in a["model"]:
        torch.testing.assert_close(b["model"][k], a["model"][k], rtol=1e-5, atol=1e-6, msg=k)
    for k in a["fall_map_head"]:
        torch.testing.assert_close(b["fall_map_head"][k], a["fall_map_head"][k], rtol=1e-5, atol=1e-6, msg=k)
    # the saved model is the detector alone: it loads and scores like any other
    det = load_detector(tmp_path / "full" / "best.pt")
    assert det.model(torch.rand(2, 3, 185, 115)).shape == (2, 2)
    # the same run without the head sees the same clips and keeps no head
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg_off"))
    assert T.main(tiny(tmp_path / "off", *common[:-1])) == 0
    off = debug_record(tmp_path / "dbg_off")["train"]
    assert [s["indices"] for s in off] == [s["indices"] for s in full]
    assert torch.load(tmp_path / "off" / "last.pt", weights_only=True)["fall_map_head"] is None
    # a resume that switches the head on or off, or moves it to another layer, is refused, naming the field
    capsys.readouterr()
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), "train.fall_map_weight=0",
                   f"train.out_dir={tmp_path / 'bad'}"]) == 2
    assert "train.fall_map_weight" in capsys.readouterr().err
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), "train.fall_map_layer=backbone.2",
                   f"train.out_dir={tmp_path / 'bad'}"]) == 2
    err = capsys.readouterr().err
    assert "train.fall_map_layer" in err and "'backbone.8'" in err and "Traceback" not in err


def test_training_with_scene_map_classes_predicts_them_and_resumes_only_with_them(tmp_path, monkeypatch, capsys):
    common = ("dataset.epoch_size=32", "train.num_workers=0", "train.passes=1", "train.fall_map_weight=1.0",
              "train.fall_map_classes=[fall, person, floating]", "distractors.floating_probability=0.5")
    assert T.main(tiny(tmp_path / "part", *common) + ["--stop-after-steps", "2"]) == 0
    ck = torch.load(tmp_path / "part" / "last.pt", weights_only=True)
    assert ck["fall_map_head"]["conv.weight"].shape[0] == 3 and ck["fall_map_classes"] == ["fall", "person",
                                                                                           "floating"]
    assert T.resolve_config(T.parse_args(["--resume", str(tmp_path / "part" / "last.pt")]))[0].train \
        .fall_map_classes == ("fall", "person", "floating")
    capsys.readouterr()
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), "train.fall_map_classes=[fall]",
                   f"train.out_dir={tmp_path / 'bad'}"]) == 2
    err = capsys.readouterr().err
    assert "train.fall_map_classes" in err and "'person'" in err and "Traceback" not in err
    assert T.main(["--resume", str(tmp_path / "part" / "last.pt"), f"train.out_dir={tmp_path / 'resumed'}"]) == 0
    capsys.readouterr()
    assert T.main(tiny(tmp_path / "bad2", "train.fall_map_weight=1", "train.fall_map_classes=[fall, fish]")) == 2
    err = capsys.readouterr().err
    assert "train.fall_map_classes" in err and "fish" in err and "Traceback" not in err


def test_resuming_a_checkpoint_from_before_the_fall_map_warns_of_nothing(tmp_path, capsys):
    ck = checkpoint_dict("last", tiny_net(2, 3), "test_train.tiny_net", 2, 3, load_config())
    for key in ("fall_map_weight", "fall_map_layer", "fall_map_pos_weight"):
        del ck["config"]["train"][key]  # a checkpoint written before the keys existed
    torch.save(ck, tmp_path / "last.pt")
    cfg, _ = T.resolve_config(T.parse_args(["--resume", str(tmp_path / "last.pt")]))
    assert cfg.train.fall_map_weight == 0.0 and "fall_map" not in capsys.readouterr().err
    T.resolve_config(T.parse_args(["--resume", str(tmp_path / "last.pt"), "train.fall_map_pos_weight=3"]))
    assert "train.fall_map_pos_weight changed" in capsys.readouterr().err  # a key set away from its default is


def test_replay_store_takes_targets_for_every_batch_or_none():
    x = torch.zeros((4, 3, 2, 2), dtype=torch.uint8)
    y, idx = torch.zeros(4, dtype=torch.int64), torch.arange(4)
    store = ReplayStore(16, torch.Generator().manual_seed(0))
    store.add(x, y, idx)
    with pytest.raises(RuntimeError, match="every batch or none"):
        store.add(x, y, idx, torch.ones((4, 1, 2, 2)))
    store = ReplayStore(16, torch.Generator().manual_seed(0))
    store.add(x, y, idx, torch.ones((4, 1, 2, 2)))
    with pytest.raises(RuntimeError, match="every batch or none"):
        store.add(x, y, idx)
    assert store.batch(4)[3].shape == (4, 1, 2, 2) and bool((store.batch(4)[3] == 1).all())


def test_a_fall_map_layer_that_is_not_there_stops_the_run_before_training(tmp_path, capsys):
    assert T.main(tiny(tmp_path / "bad", "train.fall_map_weight=1", "train.fall_map_layer=backbone.99")) == 2
    err = capsys.readouterr().err
    assert "train.fall_map_layer: 'backbone.99' is not a module" in err and "Traceback" not in err


def test_training_with_the_fall_map_under_passes_auto(tmp_path, monkeypatch):
    # passes: auto keeps each fresh batch's targets in the replay store beside its clips
    import thermalsynth_torch.trainer as trainer_module
    seen = []
    real_loss = trainer_module.fall_map_loss

    def loss(logits, targets, pos_weight):
        seen.append(targets.detach().clone())
        return real_loss(logits, targets, pos_weight)

    monkeypatch.setattr(trainer_module, "fall_map_loss", loss)
    monkeypatch.setenv(DEBUG_ENV, str(tmp_path / "dbg"))
    assert T.main(tiny(tmp_path / "auto", "dataset.epoch_size=32", "train.epochs=1", "train.num_workers=1",
                       "train.passes=auto", "train.replays_per_fresh=2", "train.fall_map_weight=1.0",
                       "train.fall_map_layer=backbone.5")) == 0
    steps = debug_record(tmp_path / "dbg")["train"]
    # fresh, 2 replayed (from the store, with their targets), fresh: the epoch ends with its last fresh batch
    assert [s["replayed"] for s in steps] == [0, 1, 2, 2] and all(math.isfinite(s["loss"]) for s in steps)
    ck = torch.load(tmp_path / "auto" / "last.pt", weights_only=True)
    assert ck["fall_map_head"]["conv.weight"].shape == (1, 16, 1, 1)  # tiny_net's second block: 16 channels
    assert ck["fall_map_layer"] == "backbone.5"
    # every step's targets, the replayed ones too, are the maps of that step's samples on the head's grid
    ds = ThermalSynthDataset(load_config(tmp_path / "auto" / "config.yaml"), split="train", return_fall_map=True)
    maps = {i: ds.sample(i)[2] for s in steps for i in s["indices"]}
    assert len(seen) == len(steps)
    for s, got in zip(steps, seen, strict=True):
        want = fall_map_targets(torch.stack([maps[i] for i in s["indices"]]), tuple(got.shape[-2:]))
        assert torch.equal(got, want)
    assert any(m.any() for m in maps.values())  # falls among them: the check saw person cells


def test_doctests():
    import doctest

    from thermalsynth_torch import fall_map as module

    result = doctest.testmod(module)
    assert result.attempted >= 6 and result.failed == 0
