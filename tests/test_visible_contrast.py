"""The contrast half of the fall label (``dataset.min_visible_contrast``): the
statistic by hand, and on rendered falls over real LTD stills against the
composite minus the still it was composited on, read here from the file."""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # before anything imports OpenGL

import cv2
import numpy as np
import pytest

from thermalsynth_torch import load_config
from thermalsynth_torch.config import ConfigError
from thermalsynth_torch.contrast import visible_contrast
from thermalsynth_torch.dataset import ThermalSynthDataset
from thermalsynth_torch.sample import FallNotVisibleError, render_sample
from thermalsynth_torch.warp import water_warp_opencv

from conftest import LTD_DIR, REPO, reference_mismatches, sample_clips


def test_visible_contrast_by_hand():
    change = np.zeros((2, 3, 4), np.float32)
    mask = np.zeros((2, 3, 4), bool)
    change[0, 0, :3] = (30.0, -20.0, 5.0)  # a darker pixel counts by its magnitude
    mask[0, 0, :3] = True
    change[1, 2, :2] = (50.0, 45.0)
    mask[1, 2, :2] = True
    change[1, 1, 0] = 200.0  # outside the mask: not the person's
    # the n-th largest |change| of the person's pixels, the best frame
    assert visible_contrast(change, mask, 1) == 50.0
    assert visible_contrast(change, mask, 2) == 45.0
    assert visible_contrast(change, mask, 3) == 5.0  # only frame 0 has three pixels
    assert visible_contrast(change, mask, 4) == 0.0  # no frame has four
    with pytest.raises(ValueError, match="same"):
        visible_contrast(change, mask[:1], 2)
    with pytest.raises(ValueError, match="n_px"):
        visible_contrast(change, mask, 0)


def test_min_visible_contrast_is_validated():
    with pytest.raises(ConfigError, match="min_visible_contrast"):
        load_config(None, ["dataset.min_visible_contrast=-1"])


@pytest.fixture(scope="module")
def stills(tmp_path_factory):
    paths = sorted(LTD_DIR.glob("*.jpg"))
    if not paths:
        pytest.skip(f"real LTD frames not found in {LTD_DIR}")
    d = tmp_path_factory.mktemp("stills")
    for p in paths[:2]:
        cv2.imwrite(str(d / (p.stem + ".png")), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))
    return d


def _falls(stills, contrast: float, n: int, extra=()):
    # Mannequins over real stills: the faintest falls of the stand-in. Nothing drawn after the person
    # (reflections, ripples, distractors, sensor), so the composite minus the still is the person alone.
    cfg = load_config(REPO / "configs" / "quick.yaml", [
        "background.source=stills", f"background.path={stills}", "people.reflections=false",
        "ripples.enabled=false", "sensor.enabled=false", "distractors.gull_probability=0",
        "distractors.floating_probability=0", "distractors.boat_probability=0",
        "distractors.glint_probability=0", "people.bystander_ratio=0", "people.mannequin_ratio=1.0",
        "motion.fall_ratio=1.0", f"dataset.min_visible_contrast={contrast}", *extra])
    st = ThermalSynthDataset(cfg, split="test", num_samples=n)._worker()
    return cfg, [render_sample(cfg, st, np.random.default_rng([7, i]), seed=i, keep_full=True) for i in range(n)]


def _reference_contrast(cfg, stills, meta, comp) -> float:
    still = cv2.imread(str(stills / (meta.background_id.split("/")[-1] + ".png")), cv2.IMREAD_GRAYSCALE)
    bg = np.repeat(still[None].astype(np.float32), comp.shape[0], 0)
    # Outside the person and its JPEG blocks' ringing (8 px) the composite is the still, untouched.
    near = cv2.dilate(meta.mask.max(0).astype(np.uint8), np.ones((19, 19), np.uint8)) > 0
    assert np.array_equal(comp[:, ~near], bg[:, ~near])
    change = water_warp_opencv(comp - bg, cfg.warp.polygon, cfg.warp.height, cfg.warp.width)
    inside = water_warp_opencv(meta.mask, cfg.warp.polygon, cfg.warp.height, cfg.warp.width) > 0.5
    n = cfg.dataset.min_visible_px
    best = 0.0
    for d, m in zip(change, inside, strict=True):
        vals = np.sort(np.abs(d[m]))[::-1]
        if len(vals) >= n:
            best = max(best, float(vals[n - 1]))
    return best


def test_falls_stand_out_by_the_configured_levels(stills):
    cfg, on = _falls(stills, 40.0, 8)
    _, off = _falls(stills, 0.0, 8)
    for _, label, meta, comp in on:
        assert label == 1 and meta.visible_px >= cfg.dataset.min_visible_px
        assert meta.visible_contrast == pytest.approx(_reference_contrast(cfg, stills, meta, comp), abs=1e-3)
        assert meta.visible_contrast >= 40.0
    # The rule binds: without it some of the same draws are fainter, and those are the ones it redrew.
    faint = [i for i, (_, _, meta, comp) in enumerate(off) if meta.visible_contrast < 40.0]
    assert faint
    for i in faint:
        assert on[i][2].tries > off[i][2].tries
        assert off[i][2].visible_contrast == pytest.approx(_reference_contrast(cfg, stills, off[i][2], off[i][3]),
                                                           abs=1e-3)


def test_a_fall_that_cannot_show_is_a_clear_error(stills):
    with pytest.raises(FallNotVisibleError, match="min_visible_contrast"):
        _falls(stills, 255.0, 1, ["dataset.max_resample=3"])


def test_rule_off_streams_the_samples_from_before_it():
    # tests/data/default_falls_before_contrast_rule.npz: the first 4 test-split falls of configs/default.yaml
    # recorded by tests/record_reference.py at ed11230, before the rule (its max_resample was 100). With the rule
    # off the redraw loop, the extracted person draw and the contrast measurement draw nothing and change nothing.
    # The four hold mannequins, bystanders and falls redrawn up to 10 times (and the per-sample hashes of the
    # first 8 falls, here and at ed11230, were equal on one machine).
    # dataset.keep_fall_phase (on in default.yaml since) off: the redraws draw their phase as they did then; and
    # the 256 shared backgrounds of then (default.yaml now draws a new one per clip), drawn by every split alike
    # (default.yaml now keeps the splits' backgrounds apart), and water that mirrored nothing (default.yaml now
    # mirrors the far scene: background.scene_reflection).
    cfg = load_config(REPO / "configs" / "default.yaml", ["motion.fall_ratio=1.0", "dataset.min_visible_contrast=0",
                                                           "dataset.max_resample=100", "dataset.keep_fall_phase=false",
                                                           "background.n_clips=256", "dataset.background_cache=256",
                                                           "background.disjoint_splits=false",
                                                           "background.scene_reflection=[0.0, 0.0]"])
    clips, labels = sample_clips(ThermalSynthDataset(cfg, split="test", num_samples=4), 4)
    assert reference_mismatches(clips, labels, REPO / "tests" / "data" / "default_falls_before_contrast_rule.npz") == []
