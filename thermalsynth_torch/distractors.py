"""Hard negatives for the no-fall class: things in the water crop that move or
shine but are not a person falling (issue 13, item 5). numpy only.

Kinds (:data:`KINDS`):

* ``gull``: a small warm bird (body ~38-41 C) flying across the crop, gliding
  down and landing on the water, or sitting and bobbing on it;
* ``floating``: debris (a plank), a ball or a buoy on the water surface,
  near water temperature, bobbing and drifting slowly;
* ``boat``: a small boat (hull near water level) with a warm engine and
  0-2 seated people, moving through the crop with a wake;
* ``glint``: a cluster of specular sun/sky glints on the water: 1-3 px bright
  spots that appear and vanish from frame to frame.

Geometry. Every object lives in the world frame of
:mod:`thermalsynth_torch.scene` (metres, quay surface Z = 0 for X >= 0, stone
edge X = 0, water surface Z = -drop for X < -batter, Y along the quay) and is
projected with the scene's pinhole camera, so its size and speed in pixels
follow its distance (a 0.4 m gull is 12 px wide at 35 m, 1.6 px at 260 m).
Each object is one or more convex 3D point sets (ellipsoids, an ellipsoid's
cap above the water, boxes, flat strips on the water); the silhouette of a
convex set is the convex hull of its projected points, rasterised with
supersampled (anti-aliased) coverage, 4 x 4 to 16 x 16 samples a pixel (more
for thinner shapes, so a far wing does not flicker). Glints are sized in
pixels (a specular highlight is as small as the optics allow), placed at a
projected world point. An object is anchored at a point drawn uniformly over
the water crop (the unit square of the warp mapped to ``scene.water_polygon``)
in one frame of the clip (``anchor_frame``), and redrawn (at most
:data:`MAX_TRIES` times) until its centre falls in the water polygon, clear of
the near occluders, in some frame: they are hard negatives only when seen.
Frame ``k`` is at time ``(k - anchor_frame) * dt`` seconds from the anchor
(``dt`` = ``motion.frame_interval_s``).

Levels. Appearance is a contrast, 8-bit levels, relative to the object's
local background level: the mean of the input frame over the object's box
(grown by 3-12 px) outside the object's own coverage, taken per frame before
any distractor is drawn, so the objects fit any background (procedural or
real). A pixel becomes ``frame * (1 - a) + (local + contrast) * a`` with
``a`` the coverage; the contrast ranges are the class constants
(``Gull.CONTRAST`` ...) and the config's defaults. Near occluders
(``scene.occlusion_mask``) hide objects, and so does a person nearer the
camera (``person_mask`` / ``person_depth_m``).

Random draws: :meth:`DistractorParams.sample` makes every one, and none when
every probability of :class:`~thermalsynth_torch.config.DistractorConfig` is
0 (the built-in default); :func:`draw_distractors` and
:func:`distractor_mask` are pure.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import cv2
import numpy as np

KINDS = ("gull", "floating", "boat", "glint")
"""Distractor kinds, in the order :meth:`DistractorParams.sample` draws them."""

MAX_TRIES = 20
"""Anchor draws per object before it is dropped (centre never in the visible water)."""

_MAX_SAMPLES = 200_000
"""Most coverage samples of one part in one frame (caps supersampling of big near shapes)."""


# --------------------------------------------------------------------------- geometry helpers


@dataclasses.dataclass(frozen=True)
class Part:
    """One convex piece of an object in one frame: ``uv`` (N, 2) image pixels whose
    convex hull is the silhouette, ``contrast`` 8-bit levels over the local
    background, ``depth`` camera z of its centre, metres."""

    uv: np.ndarray
    contrast: float
    depth: float


STEFAN_BOLTZMANN = 5.6704e-8
"""W m^-2 K^-4, the shader's value (kept here: this module is numpy only)."""


@dataclasses.dataclass(frozen=True)
class AmbientDisplay:
    """How the camera's ``agc`` display shows a surface at a given temperature in
    one clip (:func:`~thermalsynth_torch.display.scene_relative_levels` in numpy):
    ``base_level`` the level of the scene's ambient (the background's median,
    as the person's shading takes it), ``level`` the shader's offset (8-bit levels),
    ``gain`` 8-bit levels per W m^-2 above the scene's (the shader's gain times
    the conditions' gain factor), ``air_k`` and ``water_k`` kelvin,
    ``emissivity`` of the object's surface in [0, 1]."""

    base_level: float
    level: float
    gain: float
    air_k: float
    water_k: float
    emissivity: float = 0.95

    def level_at(self, mix: float, gain_scale: float = 1.0) -> float:
        """8-bit level (unclipped) of a surface ``mix`` in [0, 1] of the way from the air's
        temperature to the water's, the gain times ``gain_scale``."""
        t = self.air_k + float(mix) * (self.water_k - self.air_k)
        radiance = self.emissivity * STEFAN_BOLTZMANN * (t**4 - self.air_k**4)
        return self.base_level + self.level + self.gain * gain_scale * radiance


def _water_z(scene) -> float:
    return -float(scene.drop_m)


def _project_part(scene, pts: np.ndarray, contrast: float, centre: np.ndarray) -> Part | None:
    """World points -> a :class:`Part`; None when any point is near or behind the camera."""
    uv, z = scene.camera.project(pts)
    if not (z > 0.1).all():
        return None
    depth = float(scene.camera.project(np.asarray(centre, np.float64)[None])[1][0])
    return Part(uv, float(contrast), depth)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ellipsoid_points(centre, radii, yaw: float = 0.0, z_min: float | None = None,
                     n_rings: int = 7, n_around: int = 16) -> np.ndarray:
    """Points on an ellipsoid (world metres; ``radii`` along its own x (heading
    ``yaw``, radians from +X), y, z), or only its cap above ``z_min`` (what of
    a floating body shows above the water: the cap's bottom ring lies on the
    plane, so the projected hull is the cap's silhouette). (N, 3)."""
    rx, ry, rz = radii
    c = np.asarray(centre, np.float64)
    s0 = -1.0 if z_min is None else float(np.clip((z_min - c[2]) / rz, -1.0, 1.0))
    s = np.linspace(s0, 1.0, n_rings)
    a = np.linspace(0.0, 2 * math.pi, n_around, endpoint=False)
    ring = np.sqrt(np.clip(1.0 - s**2, 0.0, None))
    p = np.stack([np.outer(ring, np.cos(a)) * rx, np.outer(ring, np.sin(a)) * ry,
                  np.repeat(s[:, None] * rz, n_around, axis=1)], axis=-1).reshape(-1, 3)
    return p @ _rot_z(yaw).T + c


def prism_points(centre_xy, footprint: np.ndarray, yaw: float, z0: float, z1: float) -> np.ndarray:
    """A vertical prism: ``footprint`` (M, 2) metres in the object's frame
    (x along ``yaw``), from ``z0`` to ``z1`` (world Z), at world ``centre_xy``. (2M, 3)."""
    f = np.asarray(footprint, np.float64)
    r = _rot_z(yaw)[:2, :2]
    xy = f @ r.T + np.asarray(centre_xy, np.float64)[:2]
    return np.concatenate([np.c_[xy, np.full(len(xy), z0)], np.c_[xy, np.full(len(xy), z1)]])


def _box(length: float, width: float) -> np.ndarray:
    return np.array([[-length / 2, -width / 2], [length / 2, -width / 2], [length / 2, width / 2],
                     [-length / 2, width / 2]])


def _polygon_to_unit(scene) -> np.ndarray:
    """Homography from the unit square (0, 0)-(1, 1) to ``scene.water_polygon``
    (top-left, top-right, bottom-right, bottom-left): uniform (a, b) is uniform over the warped crop."""
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    return cv2.getPerspectiveTransform(unit, np.asarray(scene.water_polygon, np.float32)).astype(np.float64)


def _crop_point(scene, a: float, b: float) -> np.ndarray:
    h = _polygon_to_unit(scene)
    p = h @ np.array([a, b, 1.0])
    return p[:2] / p[2]


def ray_to_plane(scene, uv, z_plane: float) -> np.ndarray | None:
    """The world point where the ray of pixel ``uv`` meets the plane Z = ``z_plane``; None if it does not (ahead)."""
    cam = scene.camera
    d_cam = np.array([(uv[0] - cam.K[0, 2]) / cam.focal_px, (uv[1] - cam.K[1, 2]) / cam.focal_px, 1.0])
    d = cam.R.T @ d_cam
    c = cam.center
    if abs(d[2]) < 1e-12:
        return None
    s = (z_plane - c[2]) / d[2]
    return None if s <= 0.5 else c + s * d


MIN_SIZE_PX = 2.0
"""Smallest projected size (gull span, floating size, boat length) of a drawn object, pixels."""


def _visible_at(scene, occlusion: np.ndarray, p_world: np.ndarray, size_m: float = 0.0) -> bool:
    """Does world point ``p_world`` project into the water mask, clear of ``occlusion``, with an object
    of ``size_m`` metres at least :data:`MIN_SIZE_PX` pixels across?"""
    uv, z = scene.camera.project(np.asarray(p_world, np.float64)[None])
    if not z[0] > 0.1 or not np.isfinite(uv).all() or size_m * scene.camera.focal_px / z[0] < MIN_SIZE_PX * (
            size_m > 0):
        return False
    c, r = int(round(uv[0, 0])), int(round(uv[0, 1]))
    h, w = scene.water_mask.shape
    return 0 <= r < h and 0 <= c < w and bool(scene.water_mask[r, c]) and not bool(occlusion[r, c])


def _heading_toward_quay_ok(x: float, half_x: float, batter: float) -> bool:
    """An object on the water whose footprint reaches ``half_x`` metres across X
    stays off the wall (its foot is at X = -batter)."""
    return x + half_x <= -batter - 0.05


def _u(rng: np.random.Generator, lohi: Sequence[float]) -> float:
    """One uniform draw in [lo, hi]; none for a one-value range."""
    lo, hi = float(lohi[0]), float(lohi[1])
    return lo if lo == hi else float(rng.uniform(lo, hi))


# --------------------------------------------------------------------------- kinds


@dataclasses.dataclass(frozen=True)
class Gull:
    """A gull: ``mode`` ``fly`` (level flight, flapping), ``land`` (glide down at
    ``glide_deg``, touch down at ``anchor`` (on the water) at time ``t_land_s``,
    wings folded after) or ``sit`` (on the water, bobbing, drifting).

    ``anchor`` world metres at the anchor frame's time (fly, sit) or the
    touchdown point (land); ``heading_rad`` from +X; ``speed_m_s`` over the
    water; ``span_m`` wing tip to tip (body length 0.4 x span);
    ``contrast`` of the body, 8-bit levels (wings ``wing_factor`` x it: the
    feathers insulate); flapping ``flap_hz``, ``flap_amp_deg``,
    ``flap_phase``; bobbing ``bob_amp_m``, ``bob_period_s``, ``bob_phase``.
    """

    CONTRAST = (30.0, 120.0)
    """Body over the local background, 8-bit levels (a 38-41 C body against 0-20 C water)."""
    SPAN_M = (0.9, 1.5)
    SPEED_M_S = (5.0, 15.0)
    ALTITUDE_M = (0.5, 6.0)

    mode: str
    anchor: tuple[float, float, float]
    anchor_frame: int
    heading_rad: float
    speed_m_s: float
    span_m: float
    contrast: float
    wing_factor: float = 0.8
    flap_hz: float = 4.0
    flap_amp_deg: float = 35.0
    flap_phase: float = 0.0
    glide_deg: float = 15.0
    t_land_s: float = 0.0
    bob_amp_m: float = 0.02
    bob_period_s: float = 2.0
    bob_phase: float = 0.0
    kind: str = "gull"

    @classmethod
    def sample(cls, rng: np.random.Generator, cfg, scene, n_frames: int, dt: float,
               occlusion: np.ndarray) -> Gull | None:
        """One gull (every draw here); None when no anchor is seen after :data:`MAX_TRIES`."""
        r = rng.uniform()
        mode = "land" if r < cfg.gull_land_ratio else "sit" if r < cfg.gull_land_ratio + cfg.gull_sit_ratio else "fly"
        span = _u(rng, cfg.gull_span_m)
        contrast = _u(rng, cfg.gull_contrast)
        wing_factor = float(rng.uniform(0.6, 1.0))
        flap_hz, flap_amp, flap_phase = float(rng.uniform(3.0, 5.0)), float(rng.uniform(20.0, 45.0)), \
            float(rng.uniform(0, 2 * math.pi))
        heading = float(rng.uniform(0, 2 * math.pi))
        if mode == "fly":
            speed = _u(rng, cfg.gull_speed_m_s)
        elif mode == "land":
            lo, hi = cfg.gull_speed_m_s
            speed = _u(rng, (lo, 0.5 * (lo + hi)))  # a landing gull slows down
        else:
            speed = float(rng.uniform(0.0, 0.3))  # paddling / drifting
        glide = float(rng.uniform(8.0, 25.0))
        t_land = float(rng.uniform(-n_frames * dt, n_frames * dt))
        bob_amp, bob_period, bob_phase = float(rng.uniform(0.005, 0.03)), float(rng.uniform(1.0, 3.0)), \
            float(rng.uniform(0, 2 * math.pi))
        cam_z = float(scene.camera.center[2])
        for _ in range(MAX_TRIES):
            k0 = int(rng.integers(n_frames))
            a, b = float(rng.uniform()), float(rng.uniform())
            alt = _u(rng, cfg.gull_altitude_m) if mode == "fly" else 0.0
            z_plane = min(_water_z(scene) + alt, cam_z - 0.3)
            p = ray_to_plane(scene, _crop_point(scene, a, b), z_plane)
            if p is None or (p[2] < 0.0 and not _heading_toward_quay_ok(p[0], 0.5 * span, scene.wall_batter_m)):
                continue
            g = cls(mode, tuple(map(float, p)), k0, heading, speed, span, contrast, wing_factor, flap_hz, flap_amp,
                    flap_phase, glide, t_land, bob_amp, bob_period, bob_phase)
            if any(_visible_at(scene, occlusion, g.position((k - k0) * dt),
                                  span if mode == "fly" else 0.4 * span) for k in range(n_frames)):
                return g
        return None

    @property
    def direction(self) -> np.ndarray:
        return np.array([math.cos(self.heading_rad), math.sin(self.heading_rad), 0.0])

    def _body_dims(self) -> tuple[float, float, float]:
        s = self.span_m
        return 0.2 * s, 0.06 * s, 0.06 * s  # body half-length, half-width, half-height, metres

    def on_water(self, t: float) -> bool:
        return self.mode == "sit" or (self.mode == "land" and t >= self.t_land_s)

    def position(self, t: float) -> np.ndarray:
        """Body centre, world metres, ``t`` seconds after the anchor frame."""
        a = np.asarray(self.anchor, np.float64)
        v = self.direction * self.speed_m_s
        hz = self._body_dims()[2]
        if self.mode == "fly":
            return a + v * t
        bob = self.bob_amp_m * math.sin(2 * math.pi * t / self.bob_period_s + self.bob_phase)
        if self.mode == "sit":
            return a + v * t + np.array([0.0, 0.0, 0.8 * hz + bob])  # a gull rides high
        tau = t - self.t_land_s
        if tau >= 0.0:
            return a + np.array([0.0, 0.0, 0.8 * hz + bob])
        climb = math.tan(math.radians(self.glide_deg)) * self.speed_m_s * (-tau)
        return a + v * tau + np.array([0.0, 0.0, 0.8 * hz + climb])

    def flap_rad(self, t: float) -> float:
        """Wing angle above the horizontal, radians (small and steady in a glide)."""
        amp = self.flap_amp_deg if self.mode == "fly" else 0.2 * self.flap_amp_deg
        return math.radians(amp) * math.sin(2 * math.pi * self.flap_hz * t + self.flap_phase)

    def groups(self, scene, t: float) -> list[tuple[Part, ...]]:
        c = self.position(t)
        lx, ly, lz = self._body_dims()
        water = _water_z(scene) if self.on_water(t) else None
        parts = []
        body = _project_part(scene, ellipsoid_points(c, (lx, ly, lz), self.heading_rad, z_min=water), self.contrast, c)
        if not self.on_water(t):
            # Two flat tapered wings from the shoulders to the tips (span/2 out
            # from the centre along the lateral axis at flap angle 0), rotated
            # about the body axis by the flap angle; 2 % of the span thick.
            s, th = self.span_m, self.flap_rad(t)
            fwd = self.direction
            lat = np.array([-fwd[1], fwd[0], 0.0])
            up = np.array([0.0, 0.0, 1.0])
            chord, thick = 0.22 * s, 0.01 * s
            for side in (1.0, -1.0):
                out = side * (math.cos(th) * lat) + math.sin(th) * up
                normal = np.cross(fwd, out)
                root = c + side * ly * lat
                tip = root + (0.5 * s - ly) * out
                quad = [root + 0.5 * chord * fwd, root - 0.5 * chord * fwd, tip + 0.2 * chord * fwd,
                        tip - 0.2 * chord * fwd]
                pts = np.array([q + e * thick * normal for q in quad for e in (-1.0, 1.0)])
                parts.append(_project_part(scene, pts, self.contrast * self.wing_factor, c))
        parts.append(body)  # the warm body over the wings
        return [tuple(p for p in parts if p is not None)]


@dataclasses.dataclass(frozen=True)
class Floating:
    """A floating object: ``shape`` ``ball`` (a sphere of diameter ``size_m``),
    ``buoy`` (an upright ellipsoid, ``size_m`` tall) or ``debris`` (a flat plank
    ``size_m`` long, ``width_m`` wide, ``freeboard_m`` out of the water, yawed
    ``heading_rad``); it drifts at ``drift_m_s`` along ``heading_rad`` and bobs
    ``bob_amp_m`` with period ``bob_period_s``; ``contrast`` near 0 (water
    temperature, a few kelvin either way), 8-bit levels. With ``ambient_mix``
    (``distractors.floating_ambient_ratio`` of them) it is instead at the
    temperature that fraction of the way from the air's to the water's, shown
    by the camera's display (:class:`AmbientDisplay`) with the gain times
    ``ambient_gain`` (the clip's contrast multiplier a person gets): in winter,
    over water warmer than the air, as dark as a cold mannequin afloat."""

    CONTRAST = (-15.0, 25.0)
    SIZE_M = (0.2, 1.0)
    DRIFT_M_S = (0.0, 0.5)

    shape: str
    anchor: tuple[float, float, float]
    anchor_frame: int
    heading_rad: float
    drift_m_s: float
    size_m: float
    contrast: float
    width_m: float = 0.2
    freeboard_m: float = 0.05
    bob_amp_m: float = 0.03
    bob_period_s: float = 2.5
    bob_phase: float = 0.0
    ambient_mix: float | None = None
    ambient_gain: float = 1.0
    kind: str = "floating"

    @classmethod
    def sample(cls, rng: np.random.Generator, cfg, scene, n_frames: int, dt: float,
               occlusion: np.ndarray) -> Floating | None:
        shape = ("ball", "buoy", "debris")[int(rng.integers(3))]
        size = _u(rng, cfg.floating_size_m)
        contrast = _u(rng, cfg.floating_contrast)
        heading = float(rng.uniform(0, 2 * math.pi))
        drift = _u(rng, cfg.floating_drift_m_s)
        width, freeboard = size * float(rng.uniform(0.15, 0.5)), float(rng.uniform(0.03, 0.1))
        bob = (float(rng.uniform(0.01, 0.06)), float(rng.uniform(1.5, 4.0)), float(rng.uniform(0, 2 * math.pi)))
        mix, gain = None, 1.0  # drawn only when the share is on: the stream of the objects is as before at 0
        if cfg.floating_ambient_ratio > 0.0 and rng.uniform() < cfg.floating_ambient_ratio:
            mix = _u(rng, cfg.floating_ambient_mix)
            lo, hi = cfg.floating_ambient_gain
            gain = float(lo) if hi <= lo else float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        for _ in range(MAX_TRIES):
            k0 = int(rng.integers(n_frames))
            a, b = float(rng.uniform()), float(rng.uniform())
            p = ray_to_plane(scene, _crop_point(scene, a, b), _water_z(scene))
            if p is None or not _heading_toward_quay_ok(p[0], 0.5 * size, scene.wall_batter_m):
                continue
            f = cls(shape, tuple(map(float, p)), k0, heading, drift, size, contrast, width, freeboard, *bob, mix, gain)
            if any(_visible_at(scene, occlusion, f.position((k - k0) * dt), size) for k in range(n_frames)):
                return f
        return None

    def position(self, t: float) -> np.ndarray:
        """Waterline centre, world metres, with the bob as Z offset."""
        d = np.array([math.cos(self.heading_rad), math.sin(self.heading_rad), 0.0])
        bob = self.bob_amp_m * math.sin(2 * math.pi * t / self.bob_period_s + self.bob_phase)
        return np.asarray(self.anchor, np.float64) + d * self.drift_m_s * t + np.array([0.0, 0.0, bob])

    def groups(self, scene, t: float) -> list[tuple[Part, ...]]:
        c = self.position(t)
        w = _water_z(scene)
        r = 0.5 * self.size_m
        if self.shape == "ball":
            pts = ellipsoid_points(c + [0, 0, 0.2 * r], (r, r, r), z_min=w)  # floats with 60 % of it out
        elif self.shape == "buoy":
            pts = ellipsoid_points(c + [0, 0, 0.3 * r], (0.4 * r, 0.4 * r, r), z_min=w)
        else:
            pts = prism_points(c, _box(self.size_m, self.width_m), self.heading_rad, w,
                               w + max(self.freeboard_m + (c[2] - w), 0.01))
        p = _project_part(scene, pts, self.contrast, c)
        return [(p,)] if p is not None else []


@dataclasses.dataclass(frozen=True)
class Boat:
    """A small boat: a pointed hull ``length_m`` x ``beam_m``, ``freeboard_m``
    above the water, near water level (``hull_contrast``); a warm outboard
    engine at the stern (``engine_contrast``) and ``n_people`` seated people
    (``people_contrast``); a wake (two arms at the Kelvin angle 19.5 deg from
    the stern and a turbulent strip, ``wake_contrast`` fading with distance)
    ``wake_length_m`` long. It moves at ``speed_m_s`` along ``heading_rad``;
    ``anchor`` is the hull centre on the water at the anchor frame."""

    HOT_CONTRAST = (40.0, 150.0)
    """Engine and people over the local background, 8-bit levels."""
    HULL_CONTRAST = (-10.0, 15.0)
    WAKE_CONTRAST = (-20.0, 30.0)
    LENGTH_M = (3.0, 6.0)
    SPEED_M_S = (1.0, 4.0)

    anchor: tuple[float, float, float]
    anchor_frame: int
    heading_rad: float
    speed_m_s: float
    length_m: float
    beam_m: float
    freeboard_m: float
    hull_contrast: float
    engine_contrast: float
    people_contrast: tuple[float, ...]
    people_at: tuple[float, ...]  # along the hull, fraction of the length from the centre (+: bow)
    wake_contrast: float
    wake_length_m: float
    kind: str = "boat"

    @property
    def n_people(self) -> int:
        return len(self.people_contrast)

    @classmethod
    def sample(cls, rng: np.random.Generator, cfg, scene, n_frames: int, dt: float,
               occlusion: np.ndarray) -> Boat | None:
        length = _u(rng, cfg.boat_length_m)
        beam = length * float(rng.uniform(0.35, 0.45))
        freeboard = float(rng.uniform(0.4, 0.8))
        speed = _u(rng, cfg.boat_speed_m_s)
        # Half the boats run along the quay (harbour traffic), the rest any way.
        if rng.uniform() < 0.5:
            heading = (0.5 if rng.uniform() < 0.5 else 1.5) * math.pi + float(rng.uniform(-0.17, 0.17))
        else:
            heading = float(rng.uniform(0, 2 * math.pi))
        hull = _u(rng, cfg.boat_hull_contrast)
        engine = _u(rng, cfg.boat_hot_contrast)
        n_people = int(rng.integers(3))
        people = tuple(_u(rng, cfg.boat_hot_contrast) for _ in range(n_people))
        at = tuple(float(v) for v in rng.uniform(-0.3, 0.2, n_people))
        wake = _u(rng, cfg.boat_wake_contrast) * min(1.0, speed / 2.0)  # a slow boat leaves less wake
        wake_len = length * float(rng.uniform(1.0, 3.0))
        half_x = 0.5 * (abs(math.cos(heading)) * length + abs(math.sin(heading)) * beam)
        for _ in range(MAX_TRIES):
            k0 = int(rng.integers(n_frames))
            a, b = float(rng.uniform()), float(rng.uniform())
            p = ray_to_plane(scene, _crop_point(scene, a, b), _water_z(scene))
            if p is None or not _heading_toward_quay_ok(p[0], half_x + 0.5, scene.wall_batter_m):
                continue
            boat = cls(tuple(map(float, p)), k0, heading, speed, length, beam, freeboard, hull, engine, people, at,
                       wake, wake_len)
            if any(_visible_at(scene, occlusion, boat.position((k - k0) * dt), length)
                   for k in range(n_frames)):
                return boat
        return None

    @property
    def direction(self) -> np.ndarray:
        return np.array([math.cos(self.heading_rad), math.sin(self.heading_rad), 0.0])

    def position(self, t: float) -> np.ndarray:
        return np.asarray(self.anchor, np.float64) + self.direction * self.speed_m_s * t

    def groups(self, scene, t: float) -> list[tuple[Part, ...]]:
        c = self.position(t)
        w = _water_z(scene)
        L, B, yaw = self.length_m, self.beam_m, self.heading_rad
        fwd = self.direction
        parts: list[Part | None] = []
        # Wake: flat strips on the water behind the stern, in 3 segments whose
        # contrast fades linearly (steady in the boat's frame).
        if self.wake_contrast != 0.0 and self.speed_m_s > 0.0:
            z = w + 0.005
            stern = c - 0.5 * L * fwd
            kelvin = math.radians(19.5)
            seg = self.wake_length_m / 3
            for i in range(3):
                cw = self.wake_contrast * (1.0 - i / 3.0)
                for side in (1.0, -1.0):
                    ang = yaw + math.pi + side * kelvin
                    d = np.array([math.cos(ang), math.sin(ang), 0.0])
                    base = stern + side * 0.5 * B * np.array([-fwd[1], fwd[0], 0.0])
                    mid = base + d * seg * (i + 0.5)
                    parts.append(_project_part(scene, prism_points(mid, _box(seg, 0.4), ang, z, z), cw, mid))
                if i == 0:
                    mid = stern - fwd * 0.4 * L
                    parts.append(_project_part(scene, prism_points(mid, _box(0.8 * L, 0.7 * B), yaw, z, z),
                                               self.wake_contrast, mid))
        hull = np.array([[-L / 2, -B / 2], [L / 4, -B / 2], [L / 2, 0.0], [L / 4, B / 2], [-L / 2, B / 2]])
        parts.append(_project_part(scene, prism_points(c, hull, yaw, w, w + self.freeboard_m), self.hull_contrast, c))
        top = w + self.freeboard_m
        eng = c - fwd * (0.5 * L + 0.15)
        parts.append(_project_part(scene, prism_points(eng, _box(0.35, 0.35), yaw, w + 0.1, top + 0.35),
                                   self.engine_contrast, eng))
        for at, pc in zip(self.people_at, self.people_contrast, strict=True):
            pos = c + fwd * at * L
            parts.append(_project_part(scene, prism_points(pos, _box(0.3, 0.45), yaw, top - 0.1, top + 0.75), pc, pos))
        return [tuple(p for p in parts if p is not None)]


@dataclasses.dataclass(frozen=True)
class Glint:
    """A cluster of specular glints on the water: ``offsets_m`` (N, 2) world X, Y
    of each glint from ``anchor`` (on the water), drifting with the current at
    ``drift_m_s`` along ``heading_rad``; glint ``i`` is lit in frame ``k`` when
    ``lit[k][i]``, a disc of ``size_px[i]`` pixels across at ``contrast[i]``
    levels over its own local background."""

    CONTRAST = (40.0, 150.0)
    SIZE_PX = (1.0, 3.0)
    COUNT = (5.0, 40.0)
    CLUSTER_RADIUS_M = (0.5, 4.0)

    anchor: tuple[float, float, float]
    anchor_frame: int
    heading_rad: float
    drift_m_s: float
    offsets_m: tuple[tuple[float, float], ...]
    size_px: tuple[float, ...]
    contrast: tuple[float, ...]
    lit: tuple[tuple[bool, ...], ...]  # (T, N)
    kind: str = "glint"

    @classmethod
    def sample(cls, rng: np.random.Generator, cfg, scene, n_frames: int, dt: float,
               occlusion: np.ndarray) -> Glint | None:
        n = int(round(_u(rng, cfg.glint_count)))
        radius = _u(rng, cfg.glint_cluster_radius_m)
        offsets = rng.normal(0.0, 0.5 * radius, (n, 2))
        size = rng.uniform(*cfg.glint_size_px, n) if cfg.glint_size_px[0] < cfg.glint_size_px[1] \
            else np.full(n, cfg.glint_size_px[0])
        lo, hi = cfg.glint_contrast
        contrast = rng.uniform(lo, hi, n) if lo < hi else np.full(n, lo)
        lit = rng.uniform(size=(n_frames, n)) < cfg.glint_on_probability
        heading, drift = float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(0.0, 0.3))
        for _ in range(MAX_TRIES):
            k0 = int(rng.integers(n_frames))
            a, b = float(rng.uniform()), float(rng.uniform())
            p = ray_to_plane(scene, _crop_point(scene, a, b), _water_z(scene))
            if p is None or p[0] > -scene.wall_batter_m - 0.05:
                continue
            lit_k = lit.copy()
            lit_k[k0, 0] = True  # the anchor's glint shines in the anchor frame: the cluster is seen
            off = offsets.copy()
            off[0] = 0.0
            g = cls(tuple(map(float, p)), k0, heading, drift, tuple(map(tuple, off.tolist())),
                    tuple(size.tolist()), tuple(contrast.tolist()), tuple(map(tuple, lit_k.tolist())))
            if _visible_at(scene, occlusion, p):
                return g
        return None

    def position(self, t: float) -> np.ndarray:
        d = np.array([math.cos(self.heading_rad), math.sin(self.heading_rad), 0.0])
        return np.asarray(self.anchor, np.float64) + d * self.drift_m_s * t

    def groups(self, scene, t: float, k: int) -> list[tuple[Part, ...]]:
        c = self.position(t)
        off = np.asarray(self.offsets_m, np.float64)
        pts = np.c_[c[0] + off[:, 0], c[1] + off[:, 1], np.full(len(off), c[2])]
        on_water = pts[:, 0] <= -scene.wall_batter_m
        uv, z = scene.camera.project(pts)
        a = np.linspace(0.0, 2 * math.pi, 8, endpoint=False)
        # A regular octagon of circumradius R has area 2 sqrt(2) R^2: R so that it equals the disc's area.
        unit = np.c_[np.cos(a), np.sin(a)] * math.sqrt(math.pi / (2 * math.sqrt(2)))
        out = []
        for i in np.flatnonzero(np.asarray(self.lit[k], bool) & on_water & (z > 0.1)):
            out.append((Part(uv[i] + 0.5 * self.size_px[i] * unit, float(self.contrast[i]), float(z[i])),))
        return out


Distractor = Gull | Floating | Boat | Glint
_CLASSES = {"gull": Gull, "floating": Floating, "boat": Boat, "glint": Glint}


@dataclasses.dataclass(frozen=True)
class DistractorParams:
    """The distractors of one clip: ``items`` (far ones are drawn first, per
    frame), ``n_frames`` frames ``dt`` seconds apart."""

    items: tuple[Distractor, ...]
    n_frames: int
    dt: float

    @classmethod
    def none(cls, n_frames: int, dt: float) -> DistractorParams:
        return cls((), int(n_frames), float(dt))

    @classmethod
    def sample(cls, rng: np.random.Generator, cfg, scene, n_frames: int, dt: float,
               occlusion: np.ndarray | None = None) -> DistractorParams:
        """Every draw of the clip's distractors. For each kind of :data:`KINDS` whose
        ``cfg.<kind>_probability`` (:class:`~thermalsynth_torch.config.DistractorConfig`)
        is > 0: one uniform draw, and with that probability 1 to
        ``cfg.max_per_clip`` objects of the kind (uniform), each drawn by its
        class's ``sample``. A kind with probability 0 draws nothing, so all
        zero draws nothing at all. ``occlusion`` bool (H, W): pixels where the
        objects are hidden (default ``scene.occlusion_mask``)."""
        if n_frames < 1:
            raise ValueError(f"n_frames must be >= 1, got {n_frames}")
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive number of seconds, got {dt}")
        occ = scene.occlusion_mask if occlusion is None else np.asarray(occlusion, bool)
        items: list[Distractor] = []
        for kind in KINDS:
            p = float(getattr(cfg, f"{kind}_probability"))
            if p <= 0.0 or not rng.uniform() < p:
                continue
            for _ in range(int(rng.integers(1, cfg.max_per_clip + 1))):
                obj = _CLASSES[kind].sample(rng, cfg, scene, n_frames, dt, occ)
                if obj is not None:
                    items.append(obj)
        return cls(tuple(items), int(n_frames), float(dt))

    @property
    def has_ambient(self) -> bool:
        """Some floating object is at the ambient temperature (it needs the clip's :class:`AmbientDisplay`)."""
        return any(getattr(d, "ambient_mix", None) is not None for d in self.items)

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(d.kind for d in self.items)

    def counts(self) -> dict[str, int]:
        """Objects per kind, every kind of :data:`KINDS` listed (for the sample's meta)."""
        return {k: self.kinds.count(k) for k in KINDS}


# --------------------------------------------------------------------------- raster


def _convex_hull(uv: np.ndarray) -> np.ndarray:
    """Counter-clockwise (on screen, y down: the cross products below are >= 0 inside) hull, (M, 2)."""
    hull = cv2.convexHull(np.asarray(uv, np.float32).reshape(-1, 1, 2), clockwise=False)[:, 0].astype(np.float64)
    return hull


def part_coverage(uv: np.ndarray, frame_size: tuple[int, int]) -> tuple[tuple[slice, slice], np.ndarray] | None:
    """Anti-aliased coverage in [0, 1] of the convex hull of ``uv`` (N, 2) pixels:
    ``((rows, cols), cov)`` over its pixel box, None when it misses the frame
    or has no area. Pixel ``[r, c]`` covers ``[c - 0.5, c + 0.5) x [r - 0.5, r + 0.5)``;
    S x S samples a pixel, S from 4 to 16 so that the hull's thinnest width gets
    >= 4 samples across."""
    # Parts cover ~40 pixels and are drawn ~20 times a clip: the cost is numpy's per-call overhead, so
    # scalars stay Python floats and each step is one call (the same floating-point operations as a
    # plain np.roll / np.clip version: the coverage is the same to the bit).
    h, w = frame_size
    if not np.isfinite(uv).all():
        return None
    p = _convex_hull(uv)
    if len(p) < 3:
        return None
    q = np.concatenate((p[1:], p[:1]))  # the next vertex of each
    area2 = float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))
    if abs(area2) < 1e-9:
        return None
    if area2 < 0:  # make the inside the side where the cross products are >= 0
        p = p[::-1]
        q = np.concatenate((p[1:], p[:1]))
    e = q - p
    lo, hi = p.min(axis=0).tolist(), p.max(axis=0).tolist()
    x0, y0 = max(math.floor(lo[0] + 0.5), 0), max(math.floor(lo[1] + 0.5), 0)
    x1, y1 = min(math.floor(hi[0] + 0.5) + 1, w), min(math.floor(hi[1] + 0.5) + 1, h)
    if x1 <= x0 or y1 <= y0:
        return None
    # The hull's width: the smallest over its edges of the farthest vertex from the edge's line.
    n = np.stack((-e[:, 1], e[:, 0]), axis=1) / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
    width = float(np.abs(np.einsum("ijk,ik->ij", p[None, :, :] - p[:, None, :], n)).max(axis=1).min())
    s = min(max(math.ceil(4.0 / max(width, 1e-3)), 4), 16)
    npx = (y1 - y0) * (x1 - x0)
    s = max(1, min(s, int(math.sqrt(_MAX_SAMPLES / npx))))
    off = (np.arange(s) + 0.5) / s - 0.5
    xs = (np.arange(x0, x1)[:, None] + off[None, :]).ravel()
    ys = (np.arange(y0, y1)[:, None] + off[None, :]).ravel()
    # A convex hull cuts each sample row in one interval [lo, hi]: each edge's
    # half-plane ex (y - ay) - ey (x - ax) >= 0 bounds x from one side (ey != 0)
    # or holds for the whole row or none of it (ey == 0). Two comparisons per
    # sample instead of one per edge.
    lo = np.full(len(ys), -np.inf)
    hi = np.full(len(ys), np.inf)
    for (ax, ay), (ex, ey) in zip(p.tolist(), e.tolist(), strict=True):
        if ey == 0.0:
            hi[ex * (ys - ay) < 0.0] = -np.inf
            continue
        bound = ax + ex * (ys - ay) / ey
        if ey > 0.0:
            np.minimum(hi, bound, out=hi)
        else:
            np.maximum(lo, bound, out=lo)
    # xs rises along the row, so the samples inside row i are xs[first[i]:stop[i]]; count
    # them per pixel column (s samples each) without the (rows x samples) boolean array.
    first = xs.searchsorted(lo, side="left")
    stop = np.maximum(xs.searchsorted(hi, side="right"), first)
    col = np.arange(0, (x1 - x0) * s, s)
    # at most s: min(stop, col + s) - max(first, col) spans one pixel's samples
    per_row = np.maximum(np.minimum(stop[:, None], col + s) - np.maximum(first[:, None], col), 0)
    counts = per_row.reshape(y1 - y0, s, x1 - x0).sum(axis=1)
    cov = (counts / float(s * s)).astype(np.float32)
    if not cov.any():
        return None
    return (slice(y0, y1), slice(x0, x1)), cov


def _groups_at(d: Distractor, scene, k: int, dt: float) -> list[tuple[Part, ...]]:
    t = (k - d.anchor_frame) * dt
    return d.groups(scene, t, k) if isinstance(d, Glint) else d.groups(scene, t)


def _frame_layers(params: DistractorParams, scene, k: int, occlusion: np.ndarray,
                  person_mask: np.ndarray | None, person_depth_m: np.ndarray | None):
    """Per group, far first: its object's kind, its parts' (slices, visible coverage, contrast) and the object."""
    h, w = scene.frame_size
    groups = []
    for d in params.items:
        for g in _groups_at(d, scene, k, params.dt):
            layers = []
            for part in g:
                pc = part_coverage(part.uv, (h, w))
                if pc is None:
                    continue
                sl, cov = pc
                cov = cov * ~occlusion[sl]
                if person_mask is not None and person_depth_m is not None and part.depth > person_depth_m[k]:
                    cov = cov * (1.0 - person_mask[k][sl])
                layers.append((sl, cov, part.contrast))
            if layers:
                depth = min(p.depth for p in g)
                groups.append((depth, d.kind, layers, d))
    groups.sort(key=lambda x: -x[0])
    return [(kind, layers, d) for _, kind, layers, d in groups]


def _local_level(frame: np.ndarray, layers) -> float:
    """Mean of ``frame`` over the group's box grown by 3-12 px, outside the group's own coverage."""
    h, w = frame.shape
    y0 = min(sl[0].start for sl, _, _ in layers)
    y1 = max(sl[0].stop for sl, _, _ in layers)
    x0 = min(sl[1].start for sl, _, _ in layers)
    x1 = max(sl[1].stop for sl, _, _ in layers)
    m = int(np.clip(0.25 * max(y1 - y0, x1 - x0), 3, 12))
    Y0, Y1, X0, X1 = max(y0 - m, 0), min(y1 + m, h), max(x0 - m, 0), min(x1 + m, w)
    own = np.zeros((Y1 - Y0, X1 - X0), np.float32)
    for sl, cov, _ in layers:
        r, c = slice(sl[0].start - Y0, sl[0].stop - Y0), slice(sl[1].start - X0, sl[1].stop - X0)
        own[r, c] = np.maximum(own[r, c], cov)
    weight = 1.0 - own
    region = frame[Y0:Y1, X0:X1]
    sw = float(weight.sum())
    return float((region * weight).sum() / sw) if sw > 1e-6 else float(region.mean())


def _check_frames(frames: np.ndarray, params: DistractorParams, scene) -> np.ndarray:
    f = np.asarray(frames)
    if f.ndim != 3 or f.shape[1:] != tuple(scene.frame_size):
        raise ValueError(f"frames must be (T, {scene.frame_size[0]}, {scene.frame_size[1]}), got {f.shape}")
    if f.shape[0] != params.n_frames:
        raise ValueError(f"frames has {f.shape[0]} frames, the distractors were drawn for {params.n_frames}")
    return f


def draw_distractors(frames: np.ndarray, params: DistractorParams, scene, occlusion: np.ndarray | None = None,
                     person_mask: np.ndarray | None = None, person_depth_m: np.ndarray | None = None,
                     return_masks: bool = False, ambient: AmbientDisplay | None = None
                     ) -> np.ndarray | tuple[np.ndarray, dict[str, np.ndarray]]:
    """``frames`` (T, H, W), 8-bit levels, with the distractors drawn: a new
    float32 array clipped to [0, 255] (the input when there are none, copied).

    Each group (an object, or one glint) is painted far to near over its local
    background level of the input frame (module docstring); ``occlusion``
    bool (H, W) hides them (default ``scene.occlusion_mask``); ``person_mask``
    (T, H, W) in [0, 1] with ``person_depth_m`` (T,) camera depth of the person,
    metres, hides the parts behind the person. With ``return_masks`` also
    each drawn kind's visible coverage, ``{kind: (T, H, W) float32 in [0, 1]}``
    (the largest over its parts; kinds with nothing in view left out), from the
    same rasters: what :func:`distractor_mask` gives for all kinds together.
    Floating objects with an ``ambient_mix`` take their level from ``ambient``
    (:class:`AmbientDisplay`), not from their contrast over the water; a
    ValueError when there are such objects and no ``ambient``.
    """
    f = _check_frames(frames, params, scene)
    if ambient is None and params.has_ambient:
        raise ValueError("floating objects at the ambient temperature (distractors.floating_ambient_ratio) need "
                         "the clip's display (ambient=AmbientDisplay(...)) to be drawn")
    out = f.astype(np.float32, copy=True)
    masks: dict[str, np.ndarray] = {}
    if params.items:
        occ = scene.occlusion_mask if occlusion is None else np.asarray(occlusion, bool)
        for k in range(params.n_frames):
            src = f[k].astype(np.float32)
            for kind, layers, obj in _frame_layers(params, scene, k, occ, person_mask, person_depth_m):
                mix = getattr(obj, "ambient_mix", None)
                level = _local_level(src, layers) if mix is None else None
                m = None
                if return_masks:
                    m = masks.get(kind)
                    if m is None:
                        m = masks[kind] = np.zeros(f.shape, np.float32)
                for sl, cov, contrast in layers:
                    value = level + contrast if mix is None else ambient.level_at(mix, obj.ambient_gain)
                    out[k][sl] = out[k][sl] * (1.0 - cov) + np.float32(value) * cov
                    if m is not None:
                        np.maximum(m[k][sl], cov, out=m[k][sl])
        np.clip(out, 0.0, 255.0, out=out)
        masks = {kind: m for kind, m in masks.items() if m.any()}  # hidden whole (occluders, the person)
    return (out, masks) if return_masks else out


def distractor_mask(params: DistractorParams, scene, occlusion: np.ndarray | None = None,
                    person_mask: np.ndarray | None = None, person_depth_m: np.ndarray | None = None) -> np.ndarray:
    """Coverage of all distractors (the largest over overlapping parts), (T, H, W) float32 in [0, 1]."""
    h, w = scene.frame_size
    out = np.zeros((params.n_frames, h, w), np.float32)
    occ = scene.occlusion_mask if occlusion is None else np.asarray(occlusion, bool)
    for k in range(params.n_frames):
        for _, layers, _ in _frame_layers(params, scene, k, occ, person_mask, person_depth_m):
            for sl, cov, _ in layers:
                out[k][sl] = np.maximum(out[k][sl], cov)
    return out
