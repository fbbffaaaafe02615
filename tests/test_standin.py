"""The stand-in's extra layers reach the samples where they should and nowhere
else: ripples on the water of fall clips only, distractors without touching
the label or the person."""
import numpy as np

from thermalsynth_torch import load_config
from thermalsynth_torch.sample import render_sample
from thermalsynth_torch.worker import WorkerState

from conftest import water_pixels

# Stages drawn after the one switched (the sensor, the distractors) would see
# other random numbers: they are off, so the pair differs in the switched layer only.
OFF = ["sensor.enabled=false", "people.reflections=false", "distractors.gull_probability=0",
       "distractors.floating_probability=0", "distractors.boat_probability=0", "distractors.glint_probability=0"]
BASE = ["people.preset=insulated", "shader.display=agc", "shader.gain=3.0", "shader.level=0", *OFF]


def _pair(on: list[str], off: list[str], seeds, extra=()):
    a, b = load_config("default", BASE + list(extra) + on), load_config("default", BASE + list(extra) + off)
    sa, sb = WorkerState.from_config(a), WorkerState.from_config(b)
    for seed in seeds:
        ra = render_sample(a, sa, np.random.default_rng(seed), seed, keep_full=True)
        rb = render_sample(b, sb, np.random.default_rng(seed), seed, keep_full=True)
        yield sa, ra, rb


def test_ripples_only_on_the_water_of_falls():
    changed = 0
    for st, (_, la, ma, fa), (_, lb, mb, fb) in _pair(["ripples.enabled=true"], ["ripples.enabled=false"], range(5),
                                                       ["motion.fall_ratio=1.0", "motion.after_entry_weight=0.5",
                                                        # the clips the count below was made on
                                                        "dataset.after_entry_windows=1",
                                                        "dataset.keep_fall_phase=false"]):
        assert (la, ma.kind) == (lb, mb.kind) and la == 1
        diff = np.abs(fa - fb).max(axis=0) > 0.5
        assert not (diff & ~water_pixels(st)).any()
        changed += int(diff.any())
    assert changed >= 3
    # no fall, no ripples: identical clips
    for _, (ca, *_), (cb, *_) in _pair(["ripples.enabled=true"], ["ripples.enabled=false"], range(3),
                                       ["motion.fall_ratio=0.0"]):
        np.testing.assert_array_equal(ca, cb)


def test_distractors_keep_label_and_person():
    on = ["distractors.gull_probability=1.0", "distractors.boat_probability=1.0"]
    drawn = 0
    for _, (_, la, ma, _fa), (_, lb, mb, _fb) in _pair(on, [], range(4)):
        assert (la, ma.kind, ma.visible_px) == (lb, mb.kind, mb.visible_px)
        np.testing.assert_array_equal(ma.mask, mb.mask)
        drawn += sum(ma.distractors.values())
        assert sum(mb.distractors.values()) == 0
    assert drawn >= 4
