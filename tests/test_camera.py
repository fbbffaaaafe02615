import math

import numpy as np
import pytest

from thermalsynth_torch.camera import (
    LTD_GROUND_POINTS,
    LTD_IMAGE_POINTS,
    PinholeCamera,
    above_surface_box,
    calibrate,
    focal_from_hfov,
    projected_box,
)
from thermalsynth_torch.roi import Box

FRAME = (288, 384)  # (height, width) pixels


def corners(x, y, z) -> np.ndarray:
    """The 8 corners of the axis-aligned box with the given (lo, hi) ranges."""
    return np.array([[a, b, c] for a in x for b in y for c in z], np.float64)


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


def test_projected_box_by_hand():
    # Identity pose, f = 500, principal point (192, 144): u = 500 x / z + 192.
    # x in [0.2, 0.6], z in [4, 5]: u from 500 * 0.2 / 5 + 192 = 212 to
    # 500 * 0.6 / 4 + 192 = 267; y in [-0.3, 0.1]: v from 106.5 to 156.5.
    # Pixel i covers [i - 0.5, i + 0.5), so v = 106.5 is in row 107.
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    pts = corners((0.2, 0.6), (-0.3, 0.1), (4.0, 5.0))
    assert projected_box(cam, pts, FRAME) == Box(107, 158, 212, 268)
    assert projected_box(cam, pts, FRAME, margin=3) == Box(104, 161, 209, 271)
    # The pose is applied: a camera 1 m behind the world origin sees the box 1 m farther.
    back = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    assert projected_box(back, pts - (0, 0, 1), FRAME) == Box(107, 158, 212, 268)
    # A margin never leaves the frame.
    assert projected_box(cam, corners((0.0, 0.1), (0.0, 0.1), (1.0, 2.0)), FRAME, margin=500) == Box.full(FRAME)


def test_above_surface_box_keeps_the_faces_reaching_above_by_hand():
    # Identity pose (world z is depth here), f = 500, principal point (192, 144). Face 0 lies
    # wholly under the plane z = 4.5 and is left out; face 1 crosses it and counts whole,
    # its vertex under the plane included: x 0.2..0.6 over z 4..5 gives u 212..267 (as above).
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    v = np.array([[-0.9, -0.2, 4.0], [-0.8, -0.2, 4.1], [-0.9, -0.1, 4.2],  # under
                  [0.6, 0.0, 4.0], [0.2, 0.0, 5.0], [0.4, 0.1, 5.0]])  # across
    f = np.array([[0, 1, 2], [3, 4, 5]])
    assert above_surface_box(cam, v, f, FRAME, 4.5) == Box(144, 155, 212, 268)
    assert above_surface_box(cam, v, f, FRAME, 4.5) == projected_box(cam, v[3:], FRAME)
    assert above_surface_box(cam, v, f, FRAME, 3.9) == projected_box(cam, v, FRAME)  # both reach above
    assert above_surface_box(cam, v, f, FRAME, 5.0) is None  # nothing above (z > 5 is strict)


def test_projected_box_across_the_near_plane_by_hand():
    # x in [0.9, 1.1], y in [-0.1, 0.1], z from -5 (behind) to 5. In front:
    # u from 500 * 0.9 / 5 + 192 = 282; the part near z = znear = 0.05 reaches
    # u = 500 * 0.9 / 0.05 + 192 >> 384 and v far past both edges. Projecting
    # the points behind the camera instead would wrap to u < 192.
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert projected_box(cam, corners((0.9, 1.1), (-0.1, 0.1), (-5.0, 5.0)), FRAME) == Box(0, 288, 282, 384)


def test_projected_box_behind_outside_and_far():
    cam = PinholeCamera(384, 288, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    cube = corners((-0.5, 0.5), (-0.5, 0.5), (-0.5, 0.5))
    assert projected_box(cam, cube + (0, 0, -5), FRAME, 4) is None  # behind the camera
    assert projected_box(cam, cube + (0, 0, 0.04 - 0.5), FRAME) is None  # z <= 0.04: all nearer than znear = 0.05
    assert projected_box(cam, cube + (30, 0, 5), FRAME, 4) is None  # beside the frame
    assert projected_box(cam, np.zeros((0, 3)), FRAME) is None
    b = projected_box(cam, cube + (1.8, 0, 5), FRAME, 0)  # partly right of the frame
    # u from 500 * 1.3 / 5.5 + 192 = 310.18 -> column 310; clipped at the right edge.
    assert b == Box(int(np.floor(144 - 250 / 4.5 + 0.5)), int(np.floor(144 + 250 / 4.5 + 0.5)) + 1, 310, 384)
    assert projected_box(cam, cube + (1.8, 0, 5), FRAME, 8).x0 == b.x0 - 8
    far = projected_box(cam, cube * [0.5, 1.75, 0.5] + (0, 0, 5000.0), FRAME, 2)  # 5 km away
    assert far is not None and far.width <= 6 and far.height <= 6
    with pytest.raises(ValueError, match="NaN"):
        projected_box(cam, np.array([[0, 0, np.nan]]), FRAME)
    with pytest.raises(ValueError, match="margin"):
        projected_box(cam, cube + (0, 0, 5), FRAME, -1)
