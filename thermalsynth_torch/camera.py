"""Pinhole camera of the scene, calibrated against measured ground points.

Intrinsics follow the paper's Table 1 (384x288, horizontal FOV 21.7 deg, so
f = 192 / tan(10.85 deg) = 1001.7 px, principal point at the image centre).
The pose comes from plane-PnP on the quay-plane correspondences of the LTD
README (IPPE, then Levenberg-Marquardt refinement); :func:`calibrate` can also
search the focal length that minimises the reprojection error.

World frame: the quay plane is Z = 0, X runs across the quay (away from the
water), Y along it, metres; Z = X x Y. Camera frame: OpenCV (x right, y down,
z forward); pixel centres at integer coordinates (pixel ``[row r, col c]``
sees the ray that :meth:`PinholeCamera.project` maps to ``(u, v) = (c, r)``).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import cv2
import numpy as np

from .roi import Box

LTD_IMAGE_POINTS = ((100.0, 216.0), (68.0, 144.0), (258.0, 132.0), (320.0, 154.0))
"""Image pixels (x, y) of the measured ground points (LTD README)."""

LTD_GROUND_POINTS = ((0.0, 15.0), (0.0, 54.6), (12.8, 50.1), (12.4, 33.1))
"""Quay-plane metres (X, Y) of the same points; X = 0 is the stone edge."""

LTD_HFOV_DEG = 21.7
"""Horizontal field of view of the LTD camera, degrees (paper, Table 1)."""


def focal_from_hfov(width: int, hfov_deg: float) -> float:
    """Pinhole focal length in pixels from the image width and horizontal FOV."""
    if not 0.0 < hfov_deg < 180.0:
        raise ValueError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
    return (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)


@dataclasses.dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics ``K`` and pose (``R``, ``t``: world -> camera, metres)."""

    width: int
    height: int
    focal_px: float
    rvec: tuple[float, float, float]
    tvec: tuple[float, float, float]
    cx: float | None = None
    cy: float | None = None

    @property
    def K(self) -> np.ndarray:
        cx = self.width / 2.0 if self.cx is None else self.cx
        cy = self.height / 2.0 if self.cy is None else self.cy
        return np.array([[self.focal_px, 0.0, cx], [0.0, self.focal_px, cy], [0.0, 0.0, 1.0]])

    @property
    def R(self) -> np.ndarray:
        return cv2.Rodrigues(np.asarray(self.rvec, dtype=np.float64))[0]

    @property
    def t(self) -> np.ndarray:
        return np.asarray(self.tvec, dtype=np.float64)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world metres."""
        return -self.R.T @ self.t

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points ``(N, 3)`` -> image pixels ``(N, 2)`` and camera depth ``(N,)`` in metres.

        Points at or behind the camera (depth <= 0) get NaN pixels.
        """
        p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        cam = p @ self.R.T + self.t
        z = cam[:, 2]
        uv = np.full((len(p), 2), np.nan)
        front = z > 1e-9
        h = cam[front] @ self.K.T
        uv[front] = h[:, :2] / h[:, 2:3]
        return uv, z


def projected_box(camera: PinholeCamera, vertices_world: np.ndarray, frame_size: tuple[int, int],
                  margin: int = 0, znear: float = 0.05) -> Box | None:
    """Pixel box that holds every pixel the vertices' convex hull can cover.

    ``vertices_world`` (N, 3) world metres; ``frame_size`` is (height, width)
    pixels, ``margin`` pixels added on every side after the test for
    visibility, ``znear`` metres (the renderer's near plane). The box is
    clipped to the frame; ``None`` when nothing in front of ``znear`` projects
    into the frame.

    Only the part of the hull in front of the near plane is drawn. When some
    vertices are behind it, that part's corners also include points on the
    plane z = znear, whose camera x (and y) lie within the range of all the
    vertices; projecting that range at z = znear bounds them (conservatively,
    usually out to the frame edge) instead of letting points behind the camera
    wrap around to the other side.
    """
    h, w = frame_size
    if margin < 0:
        raise ValueError(f"projected_box: margin must be >= 0, got {margin}")
    p = np.asarray(vertices_world, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(p).all():
        raise ValueError("projected_box: vertices contain NaN or Inf")
    if len(p) == 0:
        return None
    cam = p @ camera.R.T + camera.t
    z = cam[:, 2]
    front = z >= znear
    if not front.any():
        return None
    K = camera.K
    f = np.array([K[0, 0], K[1, 1]])
    c = np.array([K[0, 2], K[1, 2]])
    uv = cam[front, :2] / z[front, None] * f + c
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    if not front.all():
        near = np.stack([cam[:, :2].min(axis=0), cam[:, :2].max(axis=0)]) / znear * f + c
        lo, hi = np.minimum(lo, near.min(axis=0)), np.maximum(hi, near.max(axis=0))
    # Pixel i covers u in [i - 0.5, i + 0.5) (OpenCV's integer pixel centres).
    x0, y0 = np.floor(lo + 0.5)
    x1, y1 = np.floor(hi + 0.5) + 1
    if x1 <= 0 or y1 <= 0 or x0 >= w or y0 >= h:
        return None
    x0, y0 = max(int(x0) - margin, 0), max(int(y0) - margin, 0)
    x1, y1 = min(int(min(x1, w)) + margin, w), min(int(min(y1, h)) + margin, h)
    return Box(y0, y1, x0, x1)


def above_surface_box(camera: PinholeCamera, vertices_world: np.ndarray, faces: np.ndarray,
                      frame_size: tuple[int, int], surface_z: float, margin: int = 0,
                      znear: float = 0.05) -> Box | None:
    """:func:`projected_box` of the faces of a mesh that reach above the plane
    Z = ``surface_z`` (world metres): every pixel those faces can cover, the
    parts of them under the plane included. Faces wholly under the plane are
    left out: an opaque surface there hides them from a camera above it.
    ``vertices_world`` (N, 3) metres, ``faces`` (F, 3) vertex indices; None
    when no face reaches above the plane or nothing projects into the frame.
    """
    v = np.asarray(vertices_world)
    f = np.asarray(faces)
    up = f[(v[:, 2] > surface_z)[f].any(axis=1)]
    if len(up) == 0:
        return None
    return projected_box(camera, v[up.ravel()], frame_size, margin, znear)


def _solve_pose(ground_xy: np.ndarray, image_xy: np.ndarray, K: np.ndarray):
    obj = np.column_stack([ground_xy, np.zeros(len(ground_xy))]).astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, image_xy, K, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ValueError("plane-PnP failed on the ground correspondences")
    ok, rvec, tvec = cv2.solvePnP(obj, image_xy, K, None, rvec, tvec, True, flags=cv2.SOLVEPNP_ITERATIVE)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
    err = np.linalg.norm(proj[:, 0] - image_xy, axis=1)
    return rvec.ravel(), tvec.ravel(), err


def calibrate(image_points: Sequence[Sequence[float]] = LTD_IMAGE_POINTS,
              ground_points: Sequence[Sequence[float]] = LTD_GROUND_POINTS, width: int = 384,
              height: int = 288, hfov_deg: float = LTD_HFOV_DEG, solve_focal: bool = False,
              focal_range: tuple[float, float] = (0.6, 1.6)) -> tuple[PinholeCamera, np.ndarray]:
    """Camera pose from >= 4 ground-plane correspondences; returns the camera and
    the per-point reprojection errors in pixels.

    With ``solve_focal`` the focal length is searched over ``focal_range`` times
    the FOV value (golden-section on the RMS error, after a coarse grid).
    """
    img = np.asarray(image_points, dtype=np.float64)
    gnd = np.asarray(ground_points, dtype=np.float64)
    if img.ndim != 2 or img.shape[1] != 2 or gnd.shape != img.shape or len(img) < 4:
        raise ValueError(f"need >= 4 matching (x, y) image and (X, Y) ground points, got {img.shape} and {gnd.shape}")
    if not (np.isfinite(img).all() and np.isfinite(gnd).all()):
        raise ValueError("ground correspondences contain a non-finite value")
    f0 = focal_from_hfov(width, hfov_deg)

    def rms(f: float) -> float:
        k = PinholeCamera(width, height, f, (0, 0, 0), (0, 0, 0)).K
        return float(np.sqrt(np.mean(_solve_pose(gnd, img, k)[2] ** 2)))

    f = f0
    if solve_focal:
        grid = np.linspace(focal_range[0] * f0, focal_range[1] * f0, 41)
        i = int(np.argmin([rms(g) for g in grid]))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        phi = (math.sqrt(5) - 1) / 2
        for _ in range(40):
            a, b = hi - phi * (hi - lo), lo + phi * (hi - lo)
            if rms(a) < rms(b):
                hi = b
            else:
                lo = a
        f = 0.5 * (lo + hi)
    k = PinholeCamera(width, height, f, (0, 0, 0), (0, 0, 0)).K
    rvec, tvec, err = _solve_pose(gnd, img, k)
    return PinholeCamera(width, height, float(f), tuple(map(float, rvec)), tuple(map(float, tvec))), err
