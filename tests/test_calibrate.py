"""Calibration of the display mapping against real pedestrians (thermalsynth_torch.calibrate)."""
import dataclasses
import json

import cv2
import numpy as np
import pytest

from thermalsynth_torch import calibrate as C
from thermalsynth_torch.backgrounds import make_background_source
from thermalsynth_torch.config import load_config
from thermalsynth_torch.contrast import person_contrast
from thermalsynth_torch.postprocess import ForegroundPipeline
from thermalsynth_torch.sample import composite_person
from thermalsynth_torch.worker import WorkerState

from conftest import LTD_DIR

# ------------------------------------------------------------------ the statistic on hand-built frames


def test_contrast_box_hand_built():
    """A box x 20..29, y 30..59 (inclusive) at 200 with 20 hot pixels (6.7 %,
    under the 90th percentile) on a background of 100, whose 1-4 px ring holds
    a 'wire' column at 250 (30 of its 384 pixels); beyond the ring everything
    is 0, so a wider ring sees it."""
    f = np.zeros((100, 80))
    f[25:65, 15:35] = 100.0  # the ring (y 26..63, x 16..33) and one more pixel
    f[30:60, 20:30] = 200.0
    f[30, 20:30] = f[31, 20:30] = 255.0
    f[30:60, 31] = 250.0
    assert person_contrast(f, (20, 30, 29, 59)) == 100.0
    assert person_contrast(f, (20, 30, 29, 59), ring_px=(6, 12)) == 200.0


def test_contrast_mask_hand_built():
    f = np.full((100, 80), 100.0)
    yy, xx = np.mgrid[:100, :80]
    mask = ((yy - 45) / 15.0) ** 2 + ((xx - 25) / 5.0) ** 2 <= 1.0  # upright ellipse, bbox y 30..60, x 20..30
    f[mask] = 200.0
    f[30:61, 20:31][~mask[30:61, 20:31]] = 0.0  # in the bbox, off the mask: neither person nor ring
    f[20:28, :] = 160.0  # a bright band 3-10 px above the bbox: 38 of the 400 ring pixels
    assert person_contrast(f, mask) == 100.0
    assert person_contrast(f, mask.astype(np.float32)) == 100.0
    # The box version counts the off-mask zeros (22 % of the bbox) as the person's.
    assert person_contrast(f, mask, q=10) == 100.0
    assert person_contrast(f, (20, 30, 30, 60), q=10) == -100.0


# ------------------------------------------------------------------ distribution losses


def test_wasserstein_against_scipy():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(3)
    for na, nb in ((7, 150), (24, 24), (1, 5), (13, 8)):
        a, b = rng.normal(90, 20, na), rng.gamma(3, 15, nb)
        assert C.wasserstein_1d(a, b) == pytest.approx(stats.wasserstein_distance(a, b), rel=1e-12, abs=1e-12)
    assert C.wasserstein_1d([0.0, 0.0], [1.0]) == 1.0
    assert C.quantile_loss([1, 2, 3, 4, 5], [3, 4, 5, 6, 7]) == pytest.approx(3 * 4.0)


# ------------------------------------------------------------------ the shipped annotations


def test_annotations_load_and_lie_in_the_frame():
    cfg = load_config(None)
    ann = C.load_annotations()
    assert ann, "no annotated frame"
    for name, people in ann.items():
        assert name.endswith(".jpg") and people
        for p in people:
            x0, y0, x1, y1 = p["box"]
            assert 0 <= x0 <= x1 < cfg.camera.width and 0 <= y0 <= y1 < cfg.camera.height, (name, p)
            assert y1 - y0 + 1 >= C.MIN_BOX_HEIGHT_PX
            # The ring around the box stays inside the frame too.
            assert x0 >= 4 and y0 >= 4 and x1 + 4 < cfg.camera.width and y1 + 4 < cfg.camera.height


def test_real_pedestrians_stand_out(ltd_frames):
    recs = C.real_contrasts(LTD_DIR, C.load_annotations())
    c = np.array([r["contrast"] for r in recs])
    assert len(c) == 7
    # Real people in the 2021-02-13 frame are near-white against the quay.
    assert c.min() > 60 and 85 <= np.median(c) <= 100


# ------------------------------------------------------------------ the synthetic side


@pytest.fixture(scope="module")
def procedural_stills(tmp_path_factory):
    """Two procedural harbour frames written as still images (no real data needed)."""
    d = tmp_path_factory.mktemp("stills")
    src = make_background_source(load_config(None), n_frames=1)
    names = []
    for i in range(2):
        names.append(f"harbour_{i}.png")
        cv2.imwrite(str(d / names[-1]), src.clip(i, 1).frames[0])
    return d, names


@pytest.fixture(scope="module")
def calibration_state(procedural_stills):
    d, names = procedural_stills
    cfg = C.calibration_config(load_config(None), d)
    return cfg, WorkerState.from_config(cfg), names


def test_calibration_config_draws_only_quay_people(calibration_state, procedural_stills):
    cfg, st, names = calibration_state
    assert cfg.motion.fall_ratio == 0 and cfg.motion.empty_ratio == 0
    assert set(cfg.motion.no_fall_kinds) == set(C.CALIBRATION_KINDS)
    assert cfg.background.source == "stills" and cfg.clip.n_frames == 1
    assert len(C.background_frames(st, names)) == 2
    with pytest.raises(ValueError, match="no background frame"):
        C.background_frames(st, ["nowhere.jpg"])
    # From a config with a per-clip contrast draw: the fit is of the base gain, the draw is off.
    shipped = load_config("default")
    assert shipped.people.contrast_range[0] < shipped.people.contrast_range[1]
    cal = C.calibration_config(shipped, procedural_stills[0])
    assert cal.people.contrast_range == (1.0, 1.0) and cal.shader.gain == shipped.shader.gain


def test_crop_composite_equals_full_frame(calibration_state):
    """Without the noise (keyed on crop coordinates) the cropped composite is
    the full-frame composite inside the window, bit for bit."""
    cfg, st, names = calibration_state
    cfg0 = load_config(None, ["postprocess.noise_amount=0"])
    st0 = dataclasses.replace(st, pipeline=ForegroundPipeline.from_config(cfg0.postprocess))
    frame = C.background_frames(st, names)[0][1]
    for i in range(40):
        _, layers = C.draw_person(cfg, st, np.random.default_rng([7, i]))
        if layers is not None and layers.mask[0].sum() > 0:
            break
    else:
        pytest.fail("no person rendered in 40 draws")
    full = composite_person(cfg, st0, frame[None].astype(np.float32), layers, np.random.default_rng(1), 5)
    win, bg, crop = C.crop_person(layers, frame)
    part = composite_person(cfg, st0, bg, crop, np.random.default_rng(1), 5)
    r, c = win.slices()
    assert win.y0 % 16 == 0 and win.x0 % 16 == 0
    np.testing.assert_array_equal(part[0], full[0, r, c])
    assert person_contrast(part[0], crop.mask[0]) == person_contrast(full[0], layers.mask[0])


def test_fit_recovers_a_known_display_mapping(calibration_state):
    """'Real' people: one set of synthetic people shown with G* = 0.3, L* = 20;
    the fit, from the default config (G = 0.05), over another set."""
    cfg, st, names = calibration_state
    assert cfg.shader.gain == 0.05
    truth = C.render_people(cfg, st, names, 24, seed=1)
    real = C.synthetic_contrasts(cfg, st, truth, 0.3, 20.0)
    people = C.render_people(cfg, st, names, 24, seed=0)
    before = C.wasserstein_1d(C.synthetic_contrasts(cfg, st, people, cfg.shader.gain, cfg.shader.level), real)
    fit = C.fit_display(cfg, st, people, real, np.geomspace(0.02, 1.0, 13), (0.0, 20.0, 40.0), refine=5)
    assert fit.gain == pytest.approx(0.3, rel=0.15)
    assert fit.loss < 0.2 * before
    assert fit.loss == pytest.approx(fit.fine.loss.min()) and fit.fine.loss.min() <= fit.coarse.loss.min()


def test_fit_recovers_a_known_agc_mapping(procedural_stills):
    """The same with the camera's automatic-gain display (shader.display: agc,
    people.preset: insulated): G* = 3.0, L* = 10 recovered from G = 1.0."""
    d, names = procedural_stills
    cfg = C.calibration_config(load_config(None, ["people.preset=insulated", "shader.display=agc",
                                                  "shader.gain=1.0", "shader.level=0"]), d)
    st = WorkerState.from_config(cfg)
    truth = C.render_people(cfg, st, names, 24, seed=1)
    real = C.synthetic_contrasts(cfg, st, truth, 3.0, 10.0)
    people = C.render_people(cfg, st, names, 24, seed=0)
    before = C.wasserstein_1d(C.synthetic_contrasts(cfg, st, people, cfg.shader.gain, cfg.shader.level), real)
    fit = C.fit_display(cfg, st, people, real, np.geomspace(*C.AGC_GAIN_RANGE, 13), (0.0, 10.0, 30.0), refine=5)
    assert fit.gain == pytest.approx(3.0, rel=0.2)
    assert fit.level == pytest.approx(10.0, abs=5.0)
    assert fit.loss < 0.2 * before


# ------------------------------------------------------------------ the command


def test_cli_end_to_end(ltd_frames, tmp_path):
    rc = C.main(["--frames", str(LTD_DIR), "--out", str(tmp_path), "-n", "12", "--gains", "5",
                 "--levels", "0,20", "--refine", "0"])
    assert rc == 0
    for f in ("calibration.yaml", "calibration.json", "calibration.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    rep = json.loads((tmp_path / "calibration.json").read_text())
    cfg = load_config(tmp_path / "calibration.yaml")
    assert (cfg.shader.gain, cfg.shader.level) == (pytest.approx(rep["fit"]["gain"], abs=1e-4), rep["fit"]["level"])
    assert rep["real"]["summary"]["n"] == 7 and len(rep["synthetic"]["after"]["contrast"]) == 12
    assert np.array(rep["fit"]["coarse"]["loss"]).shape == (5, 2)
    assert rep["synthetic"]["after"]["loss"] <= rep["synthetic"]["before"]["loss"] + 1e-9
    img = cv2.imread(str(tmp_path / "calibration.png"))
    assert img is not None and img.shape[1] > img.shape[0]


def test_cli_missing_frames_is_a_one_line_error(tmp_path, capsys):
    assert C.main(["--frames", str(tmp_path / "none"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "annotated frame not found" in err
