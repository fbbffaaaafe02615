"""Water warp (paper section 4.3): the water polygon to a height x width rectangle.

The four polygon corners (x, y), in image pixels, are listed top-left,
top-right, bottom-right, bottom-left and map to the output pixel centres
(0, 0), (W-1, 0), (W-1, H-1), (0, H-1). For the LTD view the output is
185 (height) x 115 (width): the water trapezoid is taller than wide. The
frames of a clip become the channels.

:func:`water_warp` is the batched kornia version for tensors;
:func:`water_warp_opencv` is the ``cv2.warpPerspective`` reference.
Both sample bilinearly; pixels whose source lies outside the frame read 0
(``border="zeros"``) or the nearest edge pixel (``border="replicate"``, for a
shaken camera: a black seam that appears in one frame only would be a motion
cue no real camera shows). ``homography`` may be one (3, 3) matrix or one per
frame, (T, 3, 3) (the camera shake of ``thermalsynth_torch.sensor``).
"""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch
from torch import Tensor

from .checks import require_finite

MAX_CONDITION = 1e7
"""Largest accepted condition number of the (normalised) homography."""

MIN_AREA_PX = 16.0
"""Smallest accepted polygon area, square pixels."""


def _as_points(polygon: Sequence[Sequence[float]] | np.ndarray | Tensor) -> np.ndarray:
    p = np.asarray(polygon.detach().cpu() if isinstance(polygon, Tensor) else polygon, dtype=np.float64)
    if p.shape != (4, 2):
        raise ValueError(f"water polygon must be 4 points (x, y), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"water polygon has a non-finite coordinate: {p.tolist()}")
    return p


def validate_polygon(polygon, frame_size: tuple[int, int] | None = None) -> np.ndarray:
    """Check that the polygon is a usable quadrilateral; return it as ``(4, 2)`` float64.

    Rejected: non-finite coordinates, collinear triples, a crossed (bow-tie)
    or concave quadrilateral, an area under ``MIN_AREA_PX``, corners not in the
    order top-left, top-right, bottom-right, bottom-left (clockwise on screen),
    and a polygon that lies wholly outside a frame of ``frame_size`` (H, W).
    Polygons partly outside the frame are allowed (those pixels read 0).
    """
    p = _as_points(polygon)
    # z of the cross product at each corner: all > 0 means convex and clockwise
    # on screen (y down); mixed signs mean crossed or concave.
    cross = []
    for i in range(4):
        a, b, c = p[i - 1], p[i], p[(i + 1) % 4]
        cross.append((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]))
    cross = np.array(cross)
    scale = max(np.ptp(p[:, 0]), np.ptp(p[:, 1]), 1.0)
    if np.any(np.abs(cross) <= 1e-6 * scale**2):
        raise ValueError(f"water polygon {p.tolist()} is degenerate: three corners are collinear")
    if not (np.all(cross > 0) or np.all(cross < 0)):
        raise ValueError(f"water polygon {p.tolist()} is crossed or concave")
    if np.all(cross < 0):
        raise ValueError(
            f"water polygon {p.tolist()} runs counter-clockwise; list corners top-left, top-right, "
            "bottom-right, bottom-left"
        )
    area = 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))
    if area < MIN_AREA_PX:
        raise ValueError(f"water polygon {p.tolist()} has an area of {area:.3g} px^2 (< {MIN_AREA_PX})")
    if frame_size is not None:
        h, w = frame_size
        if p[:, 0].max() < 0 or p[:, 0].min() > w - 1 or p[:, 1].max() < 0 or p[:, 1].min() > h - 1:
            raise ValueError(f"water polygon {p.tolist()} lies wholly outside the {w}x{h} frame")
    return p


def _rect(height: int, width: int) -> np.ndarray:
    return np.array([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], dtype=np.float64)


def water_homography(polygon, height: int = 185, width: int = 115) -> np.ndarray:
    """3x3 float64 homography from image pixels to output pixels.

    Raises ``ValueError`` for a degenerate polygon or a badly conditioned map.
    """
    if height < 2 or width < 2:
        raise ValueError(f"warp output must be at least 2x2, got {height}x{width}")
    p = validate_polygon(polygon)
    m = cv2.getPerspectiveTransform(p.astype(np.float32), _rect(height, width).astype(np.float32))
    m = m.astype(np.float64)
    # Condition number on coordinates normalised to [0, 1] on both sides, so it
    # measures the shape of the map and not the pixel units.
    s_in = np.diag([1.0 / max(np.ptp(p[:, 0]), 1), 1.0 / max(np.ptp(p[:, 1]), 1), 1.0])
    s_out = np.diag([1.0 / (width - 1), 1.0 / (height - 1), 1.0])
    mn = s_out @ m @ np.linalg.inv(s_in)
    cond = np.linalg.cond(mn)
    if not np.isfinite(cond) or cond > MAX_CONDITION:
        raise ValueError(f"water polygon {p.tolist()} gives a badly conditioned homography (cond {cond:.3g})")
    return m


_BORDERS = {"zeros": cv2.BORDER_CONSTANT, "replicate": cv2.BORDER_REPLICATE}


def _per_frame(homography: np.ndarray, n_frames: int) -> np.ndarray:
    m = np.asarray(homography, dtype=np.float64)
    if m.shape == (3, 3):
        return np.broadcast_to(m, (n_frames, 3, 3))
    if m.shape != (n_frames, 3, 3):
        raise ValueError(f"homography must be (3, 3) or ({n_frames}, 3, 3) for {n_frames} frames, got {m.shape}")
    return m


def water_warp_opencv(frames: np.ndarray, polygon, height: int = 185, width: int = 115,
                      homography: np.ndarray | None = None, border: str = "zeros") -> np.ndarray:
    """Reference: ``cv2.warpPerspective`` of each frame, ``(T, H, W)`` -> ``(T, height, width)``.

    Bilinear, float32 result in the input's units. ``homography``:
    :func:`water_homography` of ``polygon`` when the caller keeps it
    (``polygon`` is then not read), (3, 3) or one per frame (T, 3, 3).
    ``border``: ``"zeros"`` or ``"replicate"``.
    """
    if border not in _BORDERS:
        raise ValueError(f"border must be one of {sorted(_BORDERS)}, got {border!r}")
    m = water_homography(polygon, height, width) if homography is None else homography
    frames = np.asarray(frames)
    require_finite("water_warp_opencv frames", frames)
    if frames.ndim == 2:
        frames = frames[None]
    ms = _per_frame(m, len(frames))
    out = [
        cv2.warpPerspective(np.asarray(f, np.float32), mt, (width, height), flags=cv2.INTER_LINEAR,
                            borderMode=_BORDERS[border], borderValue=0)
        for f, mt in zip(frames, ms, strict=True)
    ]
    return np.stack(out)


def water_warp(frames: Tensor, polygon, height: int = 185, width: int = 115,
               homography: np.ndarray | None = None, border: str = "zeros") -> Tensor:
    """Batched kornia warp: ``(..., T, H, W)`` -> ``(..., T, height, width)``.

    The frames of a clip stay as the channel dimension (paper: 185x115x3).
    Works on any float dtype and device; the homography is float64-built
    (or given, as for :func:`water_warp_opencv`).
    """
    from kornia.geometry.transform import warp_perspective

    if frames.ndim < 3:
        raise ValueError(f"water_warp expects (..., T, H, W), got shape {tuple(frames.shape)}")
    require_finite("water_warp frames", frames)
    if homography is None:
        homography = water_homography(polygon, height, width)
    if border not in _BORDERS:
        raise ValueError(f"border must be one of {sorted(_BORDERS)}, got {border!r}")
    lead = frames.shape[:-2]
    flat = frames.reshape(-1, 1, *frames.shape[-2:])
    work = flat if flat.dtype in (torch.float32, torch.float64) else flat.float()
    # One matrix per frame; a (3, 3) homography serves every frame of every clip.
    per_t = _per_frame(homography, frames.shape[-3]) if np.ndim(homography) == 3 else np.asarray(homography)
    m = torch.as_tensor(np.ascontiguousarray(per_t), dtype=torch.float32, device=frames.device).to(work.dtype)
    m = m.expand(work.shape[0], 3, 3) if m.ndim == 2 else m.repeat(work.shape[0] // m.shape[0], 1, 1)
    out = warp_perspective(work, m, (height, width), mode="bilinear",
                           padding_mode="zeros" if border == "zeros" else "border", align_corners=True)
    return out.to(frames.dtype).reshape(*lead, height, width)


def polygon_mask(polygon, frame_size: tuple[int, int]) -> np.ndarray:
    """``(H, W)`` bool mask of the pixels whose centres lie inside the polygon."""
    p = validate_polygon(polygon)
    mask = np.zeros(frame_size, dtype=np.uint8)
    cv2.fillPoly(mask, [np.round(p * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def warp_reach_mask(homography: np.ndarray, frame_size: tuple[int, int], height: int = 185,
                    width: int = 115) -> np.ndarray:
    """``(H, W)`` bool: the frame pixels the bilinear water warp can read.

    Each output pixel of the ``height`` x ``width`` sample reads the four
    frame pixels around the point ``homography`` maps it from (frame pixels
    -> sample pixels, as for :func:`water_warp_opencv`); the mask holds those
    pixels, grown by one pixel on every side so that the half-pixel centre
    conventions of OpenCV and kornia both fall inside. A frame whose pixels
    outside it are all zero warps to all zeros: what lies outside cannot
    reach the sample.
    """
    h, w = frame_size
    ys, xs = np.mgrid[0:height, 0:width]
    out_px = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)]).astype(np.float64)
    src = np.linalg.inv(np.asarray(homography, np.float64)) @ out_px
    with np.errstate(divide="ignore", invalid="ignore"):
        sx, sy = src[0] / src[2], src[1] / src[2]
    ok = np.isfinite(sx) & np.isfinite(sy) & (np.abs(sx) < 4 * w) & (np.abs(sy) < 4 * h)
    x0, y0 = np.floor(sx[ok]).astype(np.int64), np.floor(sy[ok]).astype(np.int64)
    reach = np.zeros((h + 4, w + 4), np.uint8)  # 2 px of padding: the corners' neighbours may fall just outside
    for dy in (-1, 0, 1, 2):
        for dx in (-1, 0, 1, 2):
            yy, xx = y0 + dy + 2, x0 + dx + 2
            inside = (yy >= 0) & (yy < h + 4) & (xx >= 0) & (xx < w + 4)
            reach[yy[inside], xx[inside]] = 1
    return reach[2:-2, 2:-2].astype(bool)
