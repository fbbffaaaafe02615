"""Several people in a clip (people.bystander_ratio) and their reflections on the water (people.reflections)."""
import numpy as np
import pytest

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.config import ConfigError
from thermalsynth_torch.crowd import N_PARTS, mirror_on_water, person_index, reflection_occluders
from thermalsynth_torch.render import RenderMesh
from thermalsynth_torch.sample import render_sample
from thermalsynth_torch.worker import WorkerState

from conftest import water_pixels

# Stages drawn after the one switched (sensor, distractors) would see other random numbers: off.
BASE = ["people.preset=insulated", "shader.display=agc", "shader.gain=1.5", "shader.level=0", "sensor.enabled=false",
        "people.bystander_ratio=0", "people.reflections=false", "distractors.gull_probability=0",
        "distractors.floating_probability=0", "distractors.boat_probability=0", "distractors.glint_probability=0"]


def test_person_index_roundtrip():
    part = np.array([-1, 0, N_PARTS - 1, N_PARTS, 2 * N_PARTS + 3], np.int16)
    who, local = person_index(part)
    assert who.tolist() == [-1, 0, 0, 1, 2]
    assert local.tolist() == [-1, 0, N_PARTS - 1, 0, 3]


def test_mirror_on_water():
    v = np.array([[0.5, 20.0, 0.0], [0.5, 20.0, 1.8], [-0.2, 20.0, -2.4]], np.float32)
    m = mirror_on_water(v, 2.5)
    np.testing.assert_allclose(m[:, 2], [-5.0, -6.8, -2.6], atol=1e-6)  # z' = -2 d - z
    np.testing.assert_array_equal(m[:, :2], v[:, :2])
    assert mirror_on_water(v - np.array([0, 0, 0.2], np.float32), 2.5) is None  # a vertex under the surface


def test_reflection_occluders_drop_the_water_plane():
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    occ = [RenderMesh.solid(tri, [[0, 1, 2]], name="quay"), RenderMesh.solid(tri, [[0, 1, 2]], name="water")]
    assert [m.name for m in reflection_occluders(occ)] == ["quay"]


def test_reflections_need_agc():
    with pytest.raises(ConfigError, match="people.reflections"):
        load_config("default", ["people.reflections=true", "shader.display=paper", "people.mannequin_ratio=0"])


def test_bystanders_keep_the_label_and_kind():
    n = 6
    base = load_config("default", BASE)
    crowd = load_config("default", BASE + ["people.bystander_ratio=1.0", "people.max_bystanders=2"])
    a = ThermalSynthDataset(base, split="val", num_samples=n, return_meta=True)
    b = ThermalSynthDataset(crowd, split="val", num_samples=n, return_meta=True)
    seen = 0
    for i in range(n):
        _, la, ma = a.sample(i)
        _, lb, mb = b.sample(i)
        # the main person (and so the label) is drawn before the bystanders
        assert (int(la), ma["kind"], ma["visible_px"]) == (int(lb), mb["kind"], mb["visible_px"])
        assert ma["n_bystanders"] == 0
        if mb["kind"] != "empty":
            assert 1 <= mb["n_bystanders"] <= 2
            seen += 1
        else:
            assert mb["n_bystanders"] == 0
    assert seen >= 2


def test_reflections_lie_on_the_water():
    # fresh bodies (no body pool): the clips the bound below was counted on; the pool draws other people
    sitting = ["motion.fall_ratio=0.0", "motion.empty_ratio=0.0", "motion.no_fall_kinds=[sit_edge]",
               "people.body_pool=0"]
    on = load_config("default", BASE + ["people.reflections=true", *sitting])
    off = load_config("default", BASE + sitting)
    st_on, st_off = WorkerState.from_config(on), WorkerState.from_config(off)
    water = water_pixels(st_on)
    changed = 0
    for seed in range(6):
        *_, meta, full_on = render_sample(on, st_on, np.random.default_rng(seed), seed, keep_full=True)
        *_, _, full_off = render_sample(off, st_off, np.random.default_rng(seed), seed, keep_full=True)
        diff = np.abs(full_on - full_off).max(axis=0) > 0.5
        assert not (diff & ~water).any(), f"seed {seed}: reflection off the water"
        assert not (diff & (meta.mask.max(axis=0) > 0)).any(), "reflection over the person"
        changed += int(diff.any())
    # Legs hanging over the water show mirrored in it. (Of a person standing on the
    # quay the camera, on the same side, sees no reflection: the quay wall hides it.)
    assert changed >= 3, changed
