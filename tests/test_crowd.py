"""Several people in a clip (people.bystander_ratio) and their reflections on the water (people.reflections)."""
import cv2
import numpy as np
import pytest

from thermalsynth_torch import ThermalSynthDataset, load_config
from thermalsynth_torch.config import ConfigError
from thermalsynth_torch.crowd import N_PARTS, mirror_on_water, person_index, reflection_occluders
from thermalsynth_torch.render import RenderMesh
from thermalsynth_torch.sample import render_sample
from thermalsynth_torch.worker import WorkerState

BASE = ["people.preset=insulated", "shader.display=agc", "shader.gain=1.5", "shader.level=0", "sensor.enabled=false"]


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
        load_config("default", ["people.reflections=true", "shader.display=paper"])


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


def _water_pixels(st: WorkerState) -> np.ndarray:
    """Pixels whose ray meets the water plane beyond the wall foot, dilated by the smear (3 px)."""
    cam = st.scene.camera
    h, w = st.scene.frame_size
    ys, xs = np.mgrid[0:h, 0:w]
    # sample the water plane densely and splat its projection
    X, Y = np.meshgrid(np.linspace(-60.0, -0.5, 600), np.linspace(-20.0, 120.0, 1400))
    pts = np.stack([X.ravel(), Y.ravel(), np.full(X.size, -2.5)], 1)
    uv, z = cam.project(pts)
    ok = (z > 0) & np.isfinite(uv).all(1)
    uv = np.round(uv[ok]).astype(int)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    m = np.zeros((h, w), np.uint8)
    m[uv[inside, 1], uv[inside, 0]] = 1
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    return cv2.dilate(m, np.ones((7, 7), np.uint8)) > 0


def test_reflections_lie_on_the_water():
    on = load_config("default", BASE + ["people.reflections=true", "motion.fall_ratio=0.0", "motion.empty_ratio=0.0",
                                        "motion.no_fall_kinds=[sit_edge]"])
    off = load_config("default", BASE + ["motion.fall_ratio=0.0", "motion.empty_ratio=0.0",
                                         "motion.no_fall_kinds=[sit_edge]"])
    st_on, st_off = WorkerState.from_config(on), WorkerState.from_config(off)
    water = _water_pixels(st_on)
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
    assert changed >= 3
