"""The 3D harbour scene matched to the real camera (paper section 3.2).

World frame: metres, right-handed, Z up. The quay surface is Z = 0 for
X >= 0, the stone edge is the line X = 0, Y runs along the quay. The quay wall
drops from the edge to the water surface at Z = -drop, its foot lying
``wall_batter`` metres beyond the edge (the real wall is not vertical: a
vertical wall puts the visible water line up to 25 px off in the LTD frames;
drop 2.5 m with a 0.5 m batter fits four water-line points read off the
frames with 3 px RMS, see docs/scene.md). Water is X < -batter.

The camera comes from plane-PnP on measured ground correspondences
(:func:`thermalsynth_torch.camera.calibrate`). Occluders:

* the quay block and the water surface, as meshes: the body below the water
  surface, or behind the quay edge, is hidden by the renderer's depth test;
* near occluders in image space (the lamp pole, wires, railing): a per-pixel
  mask that hides the person wherever they are, because they stand between
  the camera and any place a person can be.

A scene is configuration (:class:`~thermalsynth_torch.config.SceneConfig`):
another harbour or camera is another YAML file.
"""
from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from .camera import PinholeCamera, calibrate
from .warp import polygon_mask, validate_polygon

QUAY_LABEL = 100
WATER_LABEL = 101


@dataclasses.dataclass(frozen=True)
class SceneMesh:
    """A static occluder mesh in world metres."""

    name: str
    vertices: np.ndarray  # float32 (V, 3)
    faces: np.ndarray  # int32 (F, 3)
    label: int


def quay_block(drop_m: float, batter_m: float, y_range=(-100.0, 400.0), depth_m: float = 80.0) -> SceneMesh:
    """The quay as a solid prism: top at Z = 0 (X >= 0), sloped wall from the
    edge (X = 0, Z = 0) to its foot (X = -batter, Z = -drop), then down to the
    harbour bottom. Its top sits 2 mm below Z = 0 so that feet standing on the
    quay are not lost to depth fighting."""
    y0, y1 = y_range
    top = -0.002
    bottom = -drop_m - 20.0
    # Cross-section in (X, Z), counter-clockwise seen from +Y.
    xs = np.array([[0.0, top], [-batter_m, -drop_m], [-batter_m, bottom], [depth_m, bottom], [depth_m, top]])
    n = len(xs)
    verts = [[x, y, z] for y in (y0, y1) for x, z in xs]
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + i], [j, n + j, n + i]]
    for i in range(1, n - 1):  # the two end caps
        faces += [[0, i + 1, i], [n, n + i, n + i + 1]]
    return SceneMesh("quay", np.array(verts, np.float32), np.array(faces, np.int32), QUAY_LABEL)


def water_surface(drop_m: float, batter_m: float, y_range=(-100.0, 400.0), extent_m: float = 400.0) -> SceneMesh:
    """The water surface at Z = -drop for X < -batter, opaque: what is under it is not seen."""
    y0, y1 = y_range
    x0, x1 = -batter_m - extent_m, -batter_m
    z = -drop_m
    v = np.array([[x0, y0, z], [x1, y0, z], [x0, y1, z], [x1, y1, z]], np.float32)
    f = np.array([[0, 1, 2], [1, 3, 2], [0, 2, 1], [1, 2, 3]], np.int32)  # both sides
    return SceneMesh("water", v, f, WATER_LABEL)


@dataclasses.dataclass(frozen=True)
class HarbourScene:
    """Camera, occluder meshes, the 2D near-occluder mask and the water polygon."""

    camera: PinholeCamera
    reprojection_error_px: np.ndarray
    drop_m: float
    wall_batter_m: float
    quay_y_range: tuple[float, float]
    meshes: tuple[SceneMesh, ...]
    occlusion_mask: np.ndarray  # bool (H, W): near occluders in image space
    water_polygon: np.ndarray  # (4, 2) image pixels
    water_mask: np.ndarray  # bool (H, W)

    @property
    def frame_size(self) -> tuple[int, int]:
        return self.camera.height, self.camera.width

    @functools.cached_property
    def hidden_under_extent_m(self) -> tuple[float, float, float, float]:
        """``(x_lo, x_hi, y_lo, y_hi)`` world metres: where the meshes together
        hide everything under Z = -drop (the water surface for X < -batter, the
        solid quay block from its foot on): X over their union, Y over the span
        they share."""
        x = [float(f(m.vertices[:, 0])) for m in self.meshes for f in (np.min, np.max)]
        y_lo = max(float(m.vertices[:, 1].min()) for m in self.meshes)
        y_hi = min(float(m.vertices[:, 1].max()) for m in self.meshes)
        return min(x), max(x), y_lo, y_hi

    @classmethod
    def from_config(cls, cfg) -> HarbourScene:
        """From a :class:`~thermalsynth_torch.config.Config` (camera, scene, warp)."""
        sc = cfg.scene
        cam, err = calibrate(sc.image_points, sc.ground_points, cfg.camera.width, cfg.camera.height,
                             cfg.camera.hfov_deg, solve_focal=sc.solve_focal)
        frame = (cfg.camera.height, cfg.camera.width)
        occ = np.zeros(frame, np.uint8)
        for poly in sc.occluder_polygons:
            cv2.fillPoly(occ, [np.round(np.asarray(poly) * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
        poly = validate_polygon(cfg.warp.polygon, frame)
        return cls(cam, err, sc.drop_m, sc.wall_batter_m, tuple(sc.quay_y_range),
                   (quay_block(sc.drop_m, sc.wall_batter_m), water_surface(sc.drop_m, sc.wall_batter_m)),
                   occ.astype(bool), poly, polygon_mask(poly, frame))
