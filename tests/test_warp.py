import cv2
import numpy as np
import pytest
import torch

from thermalsynth_torch import load_config
from thermalsynth_torch.warp import (
    polygon_mask,
    validate_polygon,
    warp_reach_mask,
    water_homography,
    water_warp,
    water_warp_opencv,
)

POLY = load_config().warp.polygon


def test_corners_map_to_rectangle_corners():
    m = water_homography(POLY, 185, 115)
    got = cv2.perspectiveTransform(np.array(POLY, dtype=np.float64)[None], m)[0]
    assert np.allclose(got, [[0, 0], [114, 0], [114, 184], [0, 184]], atol=1e-6)


def test_a_marked_corner_pixel_lands_in_the_output_corner():
    img = np.zeros((288, 384), np.float32)
    for (x, y), v in zip(POLY, (50, 100, 150, 200), strict=True):
        img[int(round(y)), int(round(x))] = v
    out = water_warp(torch.from_numpy(img)[None], POLY)[0].numpy()
    assert out[0, 0] == pytest.approx(50, abs=1)
    assert out[-1, 0] == pytest.approx(200, abs=1)
    # non-integer corners (55.2, 127.5) blend neighbours: the peak sits in the corner
    assert out[0, -1] > 30 and out[-1, -1] > 30
    assert np.unravel_index(np.argmax(out[:5, -5:]), (5, 5)) == (0, 4)


def test_kornia_agrees_with_opencv_on_real_frames(ltd_frames):
    frames = np.stack(ltd_frames)
    ref = water_warp_opencv(frames, POLY)
    got = water_warp(torch.from_numpy(frames).float(), POLY).numpy()
    assert ref.shape == got.shape == (4, 185, 115)
    assert np.abs(ref - got).max() < 0.05  # 8-bit levels


def test_batched_shapes_dtypes():
    x = torch.rand(2, 3, 288, 384, dtype=torch.float64) * 255
    y = water_warp(x, POLY)
    assert y.shape == (2, 3, 185, 115) and y.dtype == torch.float64
    assert torch.allclose(water_warp(x[1], POLY), y[1])
    h = water_warp(x.half(), POLY)
    assert h.dtype == torch.float16 and (h.double() - y).abs().max() < 0.5


def test_partly_outside_polygon_reads_zero_outside():
    poly = [[-50.0, -20.0], [100.0, -20.0], [100.0, 100.0], [-50.0, 100.0]]
    img = np.full((1, 120, 160), 100.0, np.float32)
    out = water_warp(torch.from_numpy(img), poly, 60, 75)[0].numpy()
    ref = water_warp_opencv(img, poly, 60, 75)[0]
    assert out[0, 0] == 0 and out[-1, -1] == pytest.approx(100)
    assert np.abs(out - ref).max() < 0.05


@pytest.mark.parametrize(
    "poly, msg",
    [
        ([[0, 0], [10, 10], [20, 20], [0, 30]], "collinear"),
        ([[0, 0], [10, 0], [0, 10], [10, 10]], "crossed or concave"),
        ([[0, 0], [10, 0], [2, 2], [0, 10]], "crossed or concave"),
        ([[0, 0], [0, 10], [10, 10], [10, 0]], "counter-clockwise"),
        ([[0, 0], [2, 0], [2, 2], [0, 2]], "area"),
        ([[0, 0], [10, 0], [10, 10]], "4 points"),
        ([[0, 0], [10, 0], [10, float("nan")], [0, 10]], "non-finite"),
        ([[500, 500], [600, 500], [600, 600], [500, 600]], "wholly outside"),
        ([[0, 0], [100, 0], [100, 1e-4 + 1e-6], [0, 1e-4]], "collinear|area|conditioned"),
    ],
)
def test_degenerate_polygons_are_errors(poly, msg):
    with pytest.raises(ValueError, match=msg):
        validate_polygon(poly, (288, 384))
        water_homography(poly)


def test_badly_conditioned_homography_is_rejected():
    # Convex but nearly a triangle: one corner almost on the opposite side's line.
    poly = [[0.0, 0.0], [100.0, 0.0], [50.00001, 49.99999], [0.0, 100.0]]
    with pytest.raises(ValueError, match="collinear|conditioned"):
        water_homography(poly)


def test_polygon_mask_matches_area():
    m = polygon_mask(POLY, (288, 384))
    x = np.array(POLY)
    area = 0.5 * abs(np.dot(x[:, 0], np.roll(x[:, 1], -1)) - np.dot(x[:, 1], np.roll(x[:, 0], -1)))
    assert abs(m.sum() - area) / area < 0.03
    assert m[200, 10] and not m[200, 200] and not m[50, 10]


def test_pixels_outside_the_warp_reach_never_reach_the_sample():
    # The skip rule of fall tries (sample.may_show_in_crop) rests on this: a frame that is
    # bright everywhere outside the mask and dark inside warps to exact zeros, by either backend.
    cfg = load_config(None)
    wc = cfg.warp
    frame_size = (288, 384)
    hom = water_homography(wc.polygon, wc.height, wc.width)
    reach = warp_reach_mask(hom, frame_size, wc.height, wc.width)
    outside = (~reach).astype(np.float32)[None] * 255.0
    assert not water_warp_opencv(outside, None, wc.height, wc.width, homography=hom).any()
    assert not water_warp(torch.from_numpy(outside), None, wc.height, wc.width, homography=hom).any()
    # ...and it is the polygon's pixels and a thin rim, not the frame
    inside = polygon_mask(wc.polygon, frame_size)
    assert reach[inside].all()
    grown = cv2.dilate(inside.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    assert not reach[~grown].any()
    # every pixel it holds well inside the polygon does reach the sample
    eroded = cv2.erode(inside.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    ys, xs = np.nonzero(eroded)
    pick = np.random.default_rng(0).choice(len(ys), 20, replace=False)
    for y, x in zip(ys[pick], xs[pick], strict=True):
        one = np.zeros((1, *frame_size), np.float32)
        one[0, y, x] = 255.0
        assert water_warp_opencv(one, None, wc.height, wc.width, homography=hom).any(), (y, x)
