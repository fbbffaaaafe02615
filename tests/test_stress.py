"""Stress tests: non-finite inputs, geometry at the limits (near plane, behind the
camera, kilometres away, fully occluded, partly outside the frame), extreme
bodies, and a long run of 10,000 samples through two DataLoader workers."""
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")  # before anything imports OpenGL

import hashlib
import math

import numpy as np
import pytest
import torch

from thermalsynth_torch import load_config
from thermalsynth_torch.camera import projected_box
from thermalsynth_torch.checks import NonFiniteError, require_finite
from thermalsynth_torch.composite import screen_composite
from thermalsynth_torch.dataset import ThermalSynthDataset
from thermalsynth_torch.jpeg import jpeg_codec
from thermalsynth_torch.motion import rest_pose
from thermalsynth_torch.people import Phenotype, years_to_age
from thermalsynth_torch.postprocess import ForegroundPipeline, degrade_and_composite, noise_lerp
from thermalsynth_torch.sample import Person, composite_person, person_layers, render_sample, warp_clip
from thermalsynth_torch.shader import ThermalShader, thermal_intensity, thermal_shade
from thermalsynth_torch.warp import water_warp, water_warp_opencv

POLY = [[0.0, 106.0], [55.2, 106.0], [127.5, 287.0], [0.0, 287.0]]
BAD = (math.nan, math.inf, -math.inf)


# --------------------------------------------------------------------------- NaN and Inf


def with_bad(shape, value, where=(0,), dtype=torch.float32, fill=100.0):
    x = torch.full(shape, fill, dtype=dtype)
    x[where] = value
    return x


def test_require_finite_names_the_input_and_the_first_bad_index():
    x = torch.zeros(2, 3, 4)
    x[1, 2, 3] = math.nan
    x[1, 2, 1] = math.inf
    with pytest.raises(NonFiniteError, match=r"bg: 2 of 24 values are NaN or Inf \(first at index \(1, 2, 1\)\)"):
        require_finite("bg", x)
    with pytest.raises(NonFiniteError, match="temperature"):
        require_finite("temperature", np.array([1.0, np.nan]))
    with pytest.raises(NonFiniteError, match="gain"):
        require_finite("gain", math.inf)
    require_finite("ints", torch.arange(5))  # integers cannot be NaN
    # huge but finite values overflow the quick sum: the exact test must clear them
    require_finite("huge", torch.full((4, 4), 3e38))
    require_finite("huge half", torch.full((64, 64), 65000.0, dtype=torch.float16))
    require_finite("huge array", np.full((4, 4), 1.7e308))
    with pytest.raises(NonFiniteError, match=r"half: 1 of 16"):
        require_finite("half", with_bad((4, 4), math.nan, (1, 1), dtype=torch.bfloat16))
    require_finite("ok", torch.ones(3, dtype=torch.float16))


@pytest.mark.parametrize("bad", BAD)
def test_shader_rejects_non_finite_maps(bad):
    albedo = torch.full((3, 4, 4), 0.5)
    with pytest.raises(NonFiniteError, match="albedo"):
        thermal_shade(with_bad((3, 4, 4), bad, (1, 2, 2), fill=0.5))
    with pytest.raises(NonFiniteError, match="temperature_k"):
        thermal_shade(albedo, 0.95, with_bad((4, 4), bad, (0, 3), fill=300.0))
    with pytest.raises(NonFiniteError, match="emissivity"):
        thermal_shade(albedo, with_bad((4, 4), bad, (2, 2), fill=0.9), 300.0)
    with pytest.raises(NonFiniteError, match="temperature_k"):
        ThermalShader()(albedo, torch.full((4, 4), 0.9), with_bad((4, 4), bad, (3, 3), fill=300.0))
    for dtype in (torch.float16, torch.bfloat16, torch.float64):
        with pytest.raises(NonFiniteError):
            thermal_intensity(0.9, with_bad((2, 2), bad, (0, 0), dtype=dtype, fill=300.0))


def test_shader_rejects_negative_kelvin_and_accepts_zero():
    with pytest.raises(ValueError, match=r"temperature_k: 1 values below 0 K \(min -3"):
        thermal_intensity(0.9, torch.tensor([300.0, -3.0]))
    p = thermal_intensity(0.9, torch.tensor([0.0]), gain=0.05, level=20.0)
    assert p.item() == pytest.approx(20.0)  # no radiance at 0 K: the level alone


@pytest.mark.parametrize("bad", BAD)
@pytest.mark.parametrize("backend", ["opencv", "kornia"])
def test_jpeg_rejects_non_finite_pixels(bad, backend):
    # libjpeg would read NaN as level 0 (a silent wrong result); kornia would
    # spread it over the whole 8x8 block.
    with pytest.raises(NonFiniteError, match="jpeg input"):
        jpeg_codec(with_bad((16, 16), bad, (3, 5)), 5, backend)


@pytest.mark.parametrize("bad", BAD)
def test_composite_and_pipeline_reject_non_finite_layers(bad):
    shape = (1, 3, 64, 64)
    fg, mask, bg = torch.zeros(shape), torch.zeros(shape), torch.full(shape, 90.0)
    fg[..., 20:30, 20:30], mask[..., 20:30, 20:30] = 60.0, 1.0
    with pytest.raises(NonFiniteError, match="screen_composite fg"):
        screen_composite(with_bad(shape, bad, (0, 1, 5, 5), fill=0.0), bg)
    with pytest.raises(NonFiniteError, match="screen_composite bg"):
        screen_composite(fg, with_bad(shape, bad, (0, 1, 5, 5), fill=90.0))
    # A NaN far outside the person's ROI would pass through the ROI path untouched:
    # the whole frame is checked.
    for name, args in (("bg", (fg, mask, with_bad(shape, bad, (0, 2, 63, 63), fill=90.0))),
                       ("fg", (with_bad(shape, bad, (0, 0, 0, 0), fill=0.0), mask, bg)),
                       ("mask", (fg, with_bad(shape, bad, (0, 0, 60, 1), fill=0.0), bg))):
        with pytest.raises(NonFiniteError, match=f"degrade_and_composite {name}"):
            degrade_and_composite(*args)
        with pytest.raises(NonFiniteError, match=name):
            ForegroundPipeline(use_roi=False)(*args)


@pytest.mark.parametrize("bad", BAD)
def test_warp_rejects_non_finite_frames(bad):
    frames = with_bad((3, 288, 384), bad, (2, 200, 10))  # inside the water polygon
    with pytest.raises(NonFiniteError, match="water_warp frames"):
        water_warp(frames, POLY)
    with pytest.raises(NonFiniteError, match="water_warp_opencv frames"):
        water_warp_opencv(frames.numpy(), POLY)


def test_noise_amount_zero_and_one_and_composite_at_the_extremes():
    fg = torch.rand(2, 3, 16, 24) * 255
    mask = torch.ones_like(fg)
    assert torch.equal(noise_lerp(fg, mask, 0.0, seed=3), fg)
    full = noise_lerp(fg, mask, 1.0, seed=3)
    assert torch.allclose(full, noise_lerp(torch.zeros_like(fg), mask, 1.0, seed=3), atol=1e-4)  # noise only
    assert torch.isfinite(full).all() and full.min() >= 0 and full.max() <= 255
    for f in (0.0, 255.0):
        for b in (0.0, 255.0):
            c = screen_composite(torch.tensor(f), torch.tensor(b)).item()
            assert c == 255.0 - (255.0 - f) * (255.0 - b) / 255.0 and 0.0 <= c <= 255.0


# --------------------------------------------------------------------------- geometry at the limits


@pytest.fixture(scope="module")
def worker():
    cfg = load_config(None, ["background.n_clips=4"])
    ds = ThermalSynthDataset(cfg, num_samples=4)
    return cfg, ds._worker()


def place(st, body_verts: np.ndarray, cam_offset, upright=True) -> np.ndarray:
    """Body-frame vertices (Z up, metres) put at ``cam_offset`` (x right, y down,
    z forward, metres) in the camera frame, standing up in the image."""
    cam = st.scene.camera
    # body X -> camera x, body Z (up) -> camera -y, body Y -> camera z
    to_cam = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) if upright else np.eye(3)
    v_cam = body_verts @ to_cam.T + np.asarray(cam_offset, np.float64)
    return (v_cam - cam.t) @ cam.R


def person_at(st, phen, world_verts: list[np.ndarray], lod="default") -> Person:
    mesh = st.body.posed_meshes(phen, [rest_pose()], lod)[0]
    return Person("stand", phen, None, lod, world_verts, mesh.faces, mesh.face_part)


def run_person(cfg, st, person, seed=1):
    """Render, shade, post-process, composite and warp one hand-placed person."""
    frames = np.full((len(person.vertices_world),) + st.scene.frame_size, 100.0, np.float32)
    occlusion = st.scene.occlusion_mask
    rng = np.random.default_rng(seed)
    layers = person_layers(cfg, st, person, occlusion, rng)
    if layers is None or not layers.mask.any():
        comp = frames
    else:
        comp = composite_person(cfg, st, frames, layers, rng, seed)
    clip = warp_clip(comp, st, cfg)
    assert np.isfinite(comp).all() and comp.min() >= 0 and comp.max() <= 255
    assert np.isfinite(clip).all() and clip.min() >= 0 and clip.max() <= 1
    return layers, comp, clip


@pytest.fixture(scope="module")
def adult(worker):
    cfg, st = worker
    phen = st.body.measure(Phenotype())
    verts = st.body.posed_meshes(phen, [rest_pose()], "default")[0].vertices.astype(np.float64)
    return phen, verts


def test_person_straddling_the_near_plane(worker, adult):
    cfg, st = worker
    phen, verts = adult
    # the body's centre plane 2 cm in front of the camera: half of it lies
    # behind the near plane (5 cm), the rest fills the frame
    v = place(st, verts - verts.mean(axis=0), (0.0, 0.0, 0.02))
    assert projected_box(st.scene.camera, v, st.scene.frame_size) is not None
    layers, comp, _ = run_person(cfg, st, person_at(st, phen, [v] * 3))
    assert layers is not None and layers.mask.mean() > 0.2  # a person at the lens covers the frame


def test_person_behind_the_camera_renders_nothing(worker, adult):
    cfg, st = worker
    phen, verts = adult
    v = place(st, verts - verts.mean(axis=0), (0.0, 0.0, -3.0))
    assert projected_box(st.scene.camera, v, st.scene.frame_size) is None
    layers, comp, clip = run_person(cfg, st, person_at(st, phen, [v] * 3))
    assert layers is None and np.all(comp == 100.0)


def test_person_kilometres_away_is_at_most_a_few_pixels(worker, adult):
    cfg, st = worker
    phen, verts = adult
    for offset in ((-5.0, 2000.0, 0.0), (-300.0, 5000.0, 50.0)):  # 2 km along the quay; 5 km, in the air
        v = verts + np.array(offset)
        box = projected_box(st.scene.camera, v, st.scene.frame_size, 0)
        assert box is None or (box.height <= 4 and box.width <= 4), (offset, box)
        layers, comp, _ = run_person(cfg, st, person_at(st, phen, [v] * 3))
        if layers is not None:
            assert layers.mask.sum(axis=(1, 2)).max() <= 4


def test_person_under_the_water_is_hidden_and_not_rendered_for_a_fall(worker, adult):
    cfg, st = worker
    phen, verts = adult
    # standing with the head 0.5 m under the point of the surface seen at pixel (40, 170):
    # it projects into the water region, and the surface hides all of it
    cam = st.scene.camera
    hit_cam = np.array(in_front_of_the_water(st, cfg.scene.drop_m, 40.0, 170.0, fraction=1.0))
    hit = (hit_cam - cam.t) @ cam.R
    top = np.array([verts[:, 0].mean(), verts[:, 1].mean(), verts[:, 2].max()])
    world = verts - top + hit + np.array([0.0, 0.0, -0.5])
    box = projected_box(cam, world, st.scene.frame_size, 0)
    assert box is not None and box.y0 > 106 and box.x0 < 129
    layers, comp, _ = run_person(cfg, st, person_at(st, phen, [world] * 3))
    assert layers is not None, "the box reaches the water region, so it is rendered"
    assert layers.mask.sum() == 0 and np.all(comp == 100.0)


def in_front_of_the_water(st, drop_m: float, u: float, v: float, fraction: float = 0.5) -> tuple[float, float, float]:
    """Camera-frame point on the ray of pixel (u, v), ``fraction`` of the way to
    where the ray meets the water surface (so the surface cannot hide it)."""
    cam = st.scene.camera
    ray_cam = np.array([(u - cam.K[0, 2]) / cam.K[0, 0], (v - cam.K[1, 2]) / cam.K[1, 1], 1.0])
    ray_world = cam.R.T @ ray_cam
    c = cam.center
    depth = (-drop_m - c[2]) / ray_world[2]  # camera z of the hit (ray_cam has z = 1)
    assert depth > 0
    return tuple(ray_cam * depth * fraction)


def test_person_partly_outside_the_frame(worker, adult):
    cfg, st = worker
    phen, verts = adult
    cam = st.scene.camera
    # centred on column 0 of row 220, inside the water region's box: the left half is outside
    v = place(st, verts - verts.mean(axis=0), in_front_of_the_water(st, cfg.scene.drop_m, 0.0, 220.0))
    box = projected_box(cam, v, st.scene.frame_size, 0)
    assert box is not None and box.x0 == 0
    layers, comp, _ = run_person(cfg, st, person_at(st, phen, [v] * 3))
    assert layers is not None
    cols = np.nonzero(layers.mask.any(axis=(0, 1)))[0]
    assert len(cols) and cols.min() == 0 and cols.max() < 384 // 2  # clipped at the edge, nothing wraps
    assert layers.mask[:, :, 0].sum() > 10 and np.all(comp[:, :, 0][layers.mask[:, :, 0] > 0] > 100.0)


@pytest.mark.parametrize("name,phen", [
    # the youngest and shortest the sampler draws (4 years, height quantile 0)
    ("small child", Phenotype(gender=0.2, age=years_to_age(4.0), height=0.0, weight=0.0, muscle=0.0,
                              proportions=0.0)),
    ("very tall heavy adult", Phenotype(gender=1.0, age=0.5, height=1.0, weight=1.0, muscle=1.0, proportions=1.0)),
])
def test_extreme_bodies_through_the_whole_sample(worker, monkeypatch, name, phen):
    import thermalsynth_torch.sample as sample

    cfg, st = worker
    measured = st.body.measure(phen)
    assert 0.5 < measured.height_m < 2.3, (name, measured.height_m)
    monkeypatch.setattr(sample, "sample_phenotype", lambda rng, *a, **k: measured)
    fall_cfg = load_config(None, ["background.n_clips=4", "motion.fall_ratio=1.0"])
    labels = []
    for i in range(6):
        clip, label, meta = render_sample(fall_cfg, st, np.random.default_rng([7, i]), seed=i)
        assert np.isfinite(clip).all() and 0 <= clip.min() and clip.max() <= 1, (name, i)
        assert meta.body.height_m == measured.height_m
        labels.append(label)
    assert all(labels), (name, labels)  # every fall drawn for this body is a visible fall


# --------------------------------------------------------------------------- the long run


class _Digest(torch.utils.data.IterableDataset):
    """Runs the dataset in the worker and hands back one small record per
    sample (index, label, finite, digest, person visible, worker RSS): 10,000 full clips
    through the loader's queues would measure the queues, not the generator."""

    def __init__(self, ds: ThermalSynthDataset) -> None:
        self.ds = ds

    def __iter__(self):
        worker = torch.utils.data.get_worker_info().id
        for i, (clip, label, meta) in enumerate(self.ds):
            x = clip.numpy()
            with open("/proc/self/statm") as f:
                rss = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
            yield {"index": meta["index"], "label": int(label), "finite": bool(np.isfinite(x).all()),
                   "digest": hashlib.sha1(x.tobytes()).hexdigest(), "person": meta["visible_px"] > 0,
                   "worker": worker, "worker_seen": i + 1, "rss_mib": rss}


def test_ten_thousand_samples_through_two_workers():
    n = int(os.environ.get("THERMALSYNTH_LONG_RUN", "10000"))
    ds = ThermalSynthDataset(load_config(), num_samples=n, return_meta=True)
    dl = torch.utils.data.DataLoader(_Digest(ds), batch_size=None, num_workers=2)
    recs = list(dl)
    assert len(recs) == n
    assert sorted(r["index"] for r in recs) == list(range(n))  # every index once: none lost, none twice
    assert all(r["finite"] for r in recs)
    # Clips without a visible person are their background, warped: with 256
    # backgrounds those repeat. Two clips showing a person never should.
    with_person = [r["digest"] for r in recs if r["person"]]
    assert len(with_person) > n // 3
    assert len(set(with_person)) == len(with_person)
    share = sum(r["label"] for r in recs) / n
    assert abs(share - 0.5) < 4 * math.sqrt(0.25 / n) + 0.01
    # Memory: per worker, the resident set after the first 2,000 of its clips
    # (background cache full, allocator warm) against its last record.
    for w in (0, 1):
        mine = [r for r in recs if r["worker"] == w] if n >= 4000 else []
        if not mine:
            continue
        warm = next(r["rss_mib"] for r in mine if r["worker_seen"] >= min(2000, len(mine) // 2))
        assert mine[-1]["rss_mib"] - warm < 64, (w, warm, mine[-1]["rss_mib"])
