"""Where things are in the default LTD view: the pixel layout of the
harbour (:class:`HarbourGeometry`), its quay-plane homography, the per-geometry
pixel sets every clip reuses (:func:`layout`) and the region masks for
statistics (:func:`harbour_masks`).

Image pixels: x right, y down, 384x288 reference frame; ground: quay-plane
metres (X across the quay away from the water, Y along it).
"""
from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from ...camera import LTD_GROUND_POINTS, LTD_IMAGE_POINTS

__all__ = ["REF_W", "REF_H", "HarbourGeometry", "Layout", "layout", "harbour_masks"]

REF_W, REF_H = 384, 288


@dataclasses.dataclass(frozen=True)
class HarbourGeometry:
    """Pixel layout of the default LTD view, in image pixels (x right, y down).

    Defaults are for the 384x288 LTD camera; :meth:`scaled` maps every pixel
    coordinate to another frame size (ground-plane metres stay as they are).

    Attributes:
        width, height: image size in pixels the coordinates refer to.
        water_top_y: row of the water's far (top) boundary, px.
        quay_edge: two points ``((x0, y0), (x1, y1))`` on the line where the
            quay surface meets the water (the stone edge), px.
        wall_width: width of the sloping quay-wall strip left of the edge at
            row ``wall_ref_y``, px; it shrinks linearly to 0 at ``horizon_y``.
        wall_ref_y: row at which ``wall_width`` is measured, px.
        horizon_y: row of the vanishing point of the lines along the quay, px
            (they meet near (36, 53); the quay-plane homography below puts
            it at (32, 64), within its ~8 px error).
        pole_x: centre of the lamp pole at the top of the image, px.
        pole_width: pole width at the top, px (it widens by 1.35x to the bottom).
        pole_slant: horizontal shift of the pole centre from top to bottom, px.
        top_bar_height: height of the bright camera-housing bar along the top, px.
        quay_far_y: far (top) boundary of the visible quay surface, px.
        building_x: left end of the right-hand building, px.
        building_base_y: bottom row of the right-hand building facade, px.
        railing_y: row of the railing bar at the left of the bottom edge, px.
        ground_image_points: four image points (px) of the quay-plane
            correspondences (LTD README, inverse perspective mapping;
            :data:`~thermalsynth_torch.camera.LTD_IMAGE_POINTS`).
        ground_plane_points: the same four points on the quay plane, metres
            (X across the quay away from the water, Y along it;
            :data:`~thermalsynth_torch.camera.LTD_GROUND_POINTS`).
    """

    width: int = REF_W
    height: int = REF_H
    water_top_y: float = 104.0
    quay_edge: tuple[tuple[float, float], tuple[float, float]] = ((47.0, 82.0), (128.0, 288.0))
    wall_width: float = 25.0
    wall_ref_y: float = 216.0
    horizon_y: float = 53.0
    pole_x: float = 180.0
    pole_width: float = 14.0
    pole_slant: float = 7.0
    top_bar_height: float = 6.0
    quay_far_y: float = 96.0
    building_x: float = 240.0
    building_base_y: float = 145.0
    railing_y: float = 276.0
    ground_image_points: tuple[tuple[float, float], ...] = LTD_IMAGE_POINTS
    ground_plane_points: tuple[tuple[float, float], ...] = LTD_GROUND_POINTS

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(H, W)`` in pixels."""
        return (self.height, self.width)

    def scaled(self, frame_size: tuple[int, int]) -> HarbourGeometry:
        """This geometry for an image of ``frame_size`` ``(H, W)`` px (x and y scale separately)."""
        h, w = int(frame_size[0]), int(frame_size[1])
        if (h, w) == (self.height, self.width):
            return self
        sx, sy = w / self.width, h / self.height

        def pt(p: tuple[float, float]) -> tuple[float, float]:
            return (p[0] * sx, p[1] * sy)

        return dataclasses.replace(
            self,
            width=w,
            height=h,
            water_top_y=self.water_top_y * sy,
            quay_edge=(pt(self.quay_edge[0]), pt(self.quay_edge[1])),
            wall_width=self.wall_width * sx,
            wall_ref_y=self.wall_ref_y * sy,
            horizon_y=self.horizon_y * sy,
            pole_x=self.pole_x * sx,
            pole_width=self.pole_width * sx,
            pole_slant=self.pole_slant * sx,
            top_bar_height=self.top_bar_height * sy,
            quay_far_y=self.quay_far_y * sy,
            building_x=self.building_x * sx,
            building_base_y=self.building_base_y * sy,
            railing_y=self.railing_y * sy,
            ground_image_points=tuple(pt(p) for p in self.ground_image_points),
        )

    def edge_x(self, y: np.ndarray | float) -> np.ndarray | float:
        """x (px) of the quay edge at row(s) ``y`` (px)."""
        (x0, y0), (x1, y1) = self.quay_edge
        return x0 + (np.asarray(y, np.float64) - y0) * (x1 - x0) / (y1 - y0)

    def wall_width_at(self, y: np.ndarray | float) -> np.ndarray | float:
        """Width (px) of the quay-wall strip at row(s) ``y``; perspective makes
        it grow linearly with the distance of the row below the horizon."""
        s = (np.asarray(y, np.float64) - self.horizon_y) / (self.wall_ref_y - self.horizon_y)
        return self.wall_width * np.clip(s, 0.0, None)

    def homography(self) -> np.ndarray:
        """3x3 image px -> quay-plane metres homography (float64)."""
        src = np.asarray(self.ground_image_points, np.float32)
        dst = np.asarray(self.ground_plane_points, np.float32)
        return cv2.getPerspectiveTransform(src, dst).astype(np.float64)


# --------------------------------------------------------------------------- static layout


@dataclasses.dataclass(frozen=True)
class Layout:
    """Everything about a geometry that does not depend on the clip (cached)."""

    regions: np.ndarray  # uint8 (H, W): 0 far, 1 water, 2 wall, 3 quay
    water_idx: np.ndarray  # flat indices of water pixels (P,)
    water_box: tuple[int, int, int, int]  # y0, y1, x0, x1 bounding the water
    water_box_idx: np.ndarray  # indices of the water pixels inside the box
    water_xy: np.ndarray  # (2, P) ground metres X, Y
    water_feat: np.ndarray  # (3, P) X, Y, 1: features for the wave phases
    water_jjt: np.ndarray  # (3, P) J J^T entries (a, b, c) of the image->ground Jacobian J, (m/px)^2
    water_far: np.ndarray  # (P,) px below water_top_y
    water_wall_dist: np.ndarray  # (P,) px from the wall strip
    quay_idx: np.ndarray
    quay_xy: np.ndarray  # (2, Q) metres
    quay_fx: np.ndarray  # (Q,) metres of X per px
    quay_fy: np.ndarray  # (Q,) metres of Y per px
    wall_idx: np.ndarray
    wall_u: np.ndarray  # 0 at the quay edge .. 1 at the water line
    wall_y: np.ndarray  # ground Y (m) of the edge point on the same row
    vig_r2: np.ndarray  # (H, W) squared normalised radius, 0 centre .. 1 corners


def _ground(hom: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground metres ``(X, Y)`` and Jacobian ``(4, N)`` of image points (px)."""
    u = hom[0, 0] * x + hom[0, 1] * y + hom[0, 2]
    v = hom[1, 0] * x + hom[1, 1] * y + hom[1, 2]
    w = hom[2, 0] * x + hom[2, 1] * y + hom[2, 2]
    # Guard the horizon: far points get clamped instead of exploding to inf.
    w = np.where(np.abs(w) < 1e-3, np.copysign(1e-3, w), w)
    gx, gy = u / w, v / w
    jac = np.stack(
        [
            (hom[0, 0] - gx * hom[2, 0]) / w,
            (hom[0, 1] - gx * hom[2, 1]) / w,
            (hom[1, 0] - gy * hom[2, 0]) / w,
            (hom[1, 1] - gy * hom[2, 1]) / w,
        ]
    )
    lim = 500.0
    return np.clip(gx, -lim, lim), np.clip(gy, -lim, lim), np.clip(jac, -lim, lim)


@functools.lru_cache(maxsize=8)
def layout(geo: HarbourGeometry) -> Layout:
    h, w = geo.height, geo.width
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    ex = np.asarray(geo.edge_x(yy[:, 0]))[:, None]
    ww = np.asarray(geo.wall_width_at(yy[:, 0]))[:, None]
    xc = xx + 0.5  # pixel centres, so thin strips cover whole pixels consistently
    below_water_top = yy >= geo.water_top_y
    water = below_water_top & (xc < ex - ww)
    wall = below_water_top & (xc >= ex - ww) & (xc < ex)
    quay = (yy >= geo.quay_far_y) & (xc >= ex) & ~((xx >= geo.building_x) & (yy < geo.building_base_y))
    regions = np.zeros((h, w), np.uint8)
    regions[water], regions[wall], regions[quay] = 1, 2, 3

    hom = geo.homography()
    w_idx = np.flatnonzero(water)
    wy, wx = np.divmod(w_idx, w)
    gx, gy, jac = _ground(hom, wx + 0.5, wy + 0.5)
    ys, xs = np.nonzero(water)
    box = (int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1) if ys.size else (0, 1, 0, 1)
    box_idx = (wy - box[0]) * (box[3] - box[2]) + (wx - box[2]) if ys.size else w_idx
    wall_dist = (ex - ww)[wy, 0] - (wx + 0.5)

    q_idx = np.flatnonzero(quay)
    qy, qx = np.divmod(q_idx, w)
    qgx, qgy, qjac = _ground(hom, qx + 0.5, qy + 0.5)

    l_idx = np.flatnonzero(wall)
    ly, lx = np.divmod(l_idx, w)
    u = (ex[ly, 0] - (lx + 0.5)) / np.maximum(ww[ly, 0], 1e-6)
    _, edge_gy, _ = _ground(hom, ex[ly, 0], ly + 0.5)

    r2 = (((xx + 0.5) / w - 0.5) ** 2 + ((yy + 0.5) / h - 0.5) ** 2) / 0.5

    def ro(a: np.ndarray, dtype=np.float32) -> np.ndarray:
        a = np.ascontiguousarray(a, dtype=dtype)
        a.flags.writeable = False
        return a

    return Layout(
        regions=ro(regions, np.uint8),
        water_idx=ro(w_idx, np.int64),
        water_box=box,
        water_box_idx=ro(box_idx, np.int64),
        water_xy=ro(np.stack([gx, gy])),
        water_feat=ro(np.stack([gx, gy, np.ones_like(gx)])),
        water_jjt=ro(
            np.stack([jac[0] ** 2 + jac[1] ** 2, jac[0] * jac[2] + jac[1] * jac[3], jac[2] ** 2 + jac[3] ** 2])
        ),
        water_far=ro(wy + 0.5 - geo.water_top_y),
        water_wall_dist=ro(np.maximum(wall_dist, 0.0)),
        quay_idx=ro(q_idx, np.int64),
        quay_xy=ro(np.stack([qgx, qgy])),
        quay_fx=ro(np.hypot(qjac[0], qjac[1])),
        quay_fy=ro(np.hypot(qjac[2], qjac[3])),
        wall_idx=ro(l_idx, np.int64),
        wall_u=ro(np.clip(u, 0.0, 1.0)),
        wall_y=ro(edge_gy),
        vig_r2=ro(r2),
    )


def harbour_masks(
    geometry: HarbourGeometry | None = None, frame_size: tuple[int, int] = (REF_H, REF_W)
) -> dict[str, np.ndarray]:
    """Boolean ``(H, W)`` region masks for statistics, shared by real and
    procedural frames.

    The masks keep a margin from every boundary so that a few pixels of error
    in the hand-measured geometry do not mix regions: ``"water"`` is open water
    (no wall strip, no railing), ``"quay"`` the quay surface near the edge
    (no far quay, no pole, no right-hand building), ``"far"`` the band above
    the water and quay (buildings and sky, no top bar).
    """
    geo = (geometry or HarbourGeometry()).scaled(frame_size)
    h, w = geo.height, geo.width
    sx, sy = w / REF_W, h / REF_H
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    ex = np.asarray(geo.edge_x(yy))
    ww = np.asarray(geo.wall_width_at(yy))
    bottom = geo.railing_y - 10.0 * sy
    water = (yy >= geo.water_top_y + 3.0 * sy) & (yy < bottom) & (xx + 0.5 < ex - ww - 3.0 * sx)
    pole_lo = geo.pole_x - 0.5 * geo.pole_width - 4.0 * sx
    pole_hi = geo.pole_x + geo.pole_slant + 0.7 * geo.pole_width + 4.0 * sx
    quay = (
        (yy >= geo.quay_far_y + 14.0 * sy)
        & (yy < bottom)
        & (xx >= ex + 6.0 * sx)
        & ~((xx >= pole_lo) & (xx <= pole_hi))
        & (xx < geo.building_x + 60.0 * sx)
    )
    far = (
        (yy >= geo.top_bar_height + 4.0 * sy)
        & (yy < geo.quay_far_y - 4.0 * sy)
        & ~((xx >= pole_lo) & (xx <= pole_hi))
    )
    return {"water": water, "quay": quay, "far": far}
