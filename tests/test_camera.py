import math

import numpy as np
import pytest

from thermalsynth_torch.camera import (LTD_GROUND_POINTS, LTD_IMAGE_POINTS, PinholeCamera, calibrate,
                                       focal_from_hfov)


def test_focal_from_table1_fov():
    assert focal_from_hfov(384, 21.7) == pytest.approx(192 / math.tan(math.radians(10.85)))
    assert focal_from_hfov(384, 21.7) == pytest.approx(1001.7, abs=0.1)
    with pytest.raises(ValueError, match="hfov"):
        focal_from_hfov(384, 180.0)


def test_pinhole_projection_by_hand():
    cam = PinholeCamera(384, 288, 1000.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    uv, z = cam.project(np.array([[1.0, -0.5, 10.0], [0.0, 0.0, -1.0]]))
    assert uv[0] == pytest.approx([192 + 100.0, 144 - 50.0])  # u = f X / Z + cx
    assert z[0] == 10.0 and np.isnan(uv[1]).all()  # behind the camera: no pixel


def test_ltd_calibration_reprojects_the_measured_points():
    cam, err = calibrate()
    assert err.max() < 3.0  # pixels, with the Table 1 focal length
    uv, z = cam.project(np.column_stack([LTD_GROUND_POINTS, np.zeros(4)]))
    assert np.allclose(np.linalg.norm(uv - np.array(LTD_IMAGE_POINTS), axis=1), err, atol=1e-6)
    assert (z > 0).all()
    c = cam.center
    assert 3.0 < abs(c[2]) < 7.0  # camera a few metres above the quay
    assert -25 < c[1] < -10  # behind the Y = 0 line


def test_solving_the_focal_length_does_not_increase_the_error():
    _, e0 = calibrate()
    cam, e1 = calibrate(solve_focal=True)
    assert np.sqrt((e1**2).mean()) <= np.sqrt((e0**2).mean()) + 1e-9
    assert 600 < cam.focal_px < 1600


def test_synthetic_camera_is_recovered_exactly():
    truth = PinholeCamera(384, 288, 1001.7, (1.9, 0.3, -0.2), (-2.0, 1.0, 30.0))
    ground = np.array([[0, 15], [0, 54.6], [12.8, 50.1], [12.4, 33.1], [6, 25]], dtype=np.float64)
    uv, z = truth.project(np.column_stack([ground, np.zeros(len(ground))]))
    assert (z > 0).all()
    cam, err = calibrate(uv, ground)
    assert err.max() < 0.01  # pixels; LM stops at its default tolerance
    assert np.allclose(cam.center, truth.center, atol=0.05)


def test_bad_correspondences():
    with pytest.raises(ValueError, match=">= 4"):
        calibrate(LTD_IMAGE_POINTS[:3], LTD_GROUND_POINTS[:3])
    with pytest.raises(ValueError, match="non-finite"):
        calibrate(((np.nan, 1.0),) + LTD_IMAGE_POINTS[1:], LTD_GROUND_POINTS)
