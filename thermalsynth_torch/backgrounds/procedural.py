"""Embedded procedural harbour backgrounds: no download, no data files.

A stand-in for the LTD temporal-median backgrounds of the paper (section 3.1)
that draws the default LTD camera view (Aalborg harbour front, 384x288, white =
warm) from a handful of random numbers per clip:

* a far-background band (buildings across the harbour with window blocks, a
  dark sky strip, the bright housing bar along the top edge);
* the quay surface right of the stone edge (asphalt, subtle grain, paving lines
  drawn in ground-plane metres so that they converge in perspective, boxes and
  ground lamps), the sloping quay-wall strip left of the edge;
* the water left of the edge: a sum of travelling wave components laid out in
  ground-plane metres, advanced by ``omega * dt`` (deep-water dispersion,
  ``dt = 1 s`` between frames, the paper's 1 FPS sampling), anti-aliased per
  pixel, plus unresolved far-field ripple streaks and specular glints;
* a lamp pole, wires, the railing at the bottom, per-frame sensor noise, slight
  vignetting, and a per-clip global level/contrast (night or day, warm or cold
  water).

Everything is in 8-bit levels (0..255). One clip is a pure function of its
random generator, so :class:`ProceduralHarbourSource` clip ``i`` depends only
on ``(seed, i, n_frames, frame_size)``. The static layer is drawn once per clip;
each frame only re-renders the water pixels and adds noise, which keeps a
3-frame 384x288 clip at about 13 ms on one CPU core (~10 ms static layer,
~1.2 ms per frame).

The levels and contrasts were tuned against four real LTD frames (see
``benchmarks/procedural_vs_ltd.py`` and ``docs/backgrounds.md``); the scene is
a caricature, not a reconstruction: building layout, objects and wires are
random within plausible ranges.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import functools
import math
import statistics
from typing import Callable

import cv2
import numpy as np

from .base import BackgroundClip

__all__ = [
    "HarbourGeometry",
    "HarbourConditions",
    "ProceduralParams",
    "ProceduralHarbourSource",
    "procedural_harbour",
    "harbour_masks",
    "sample_conditions",
]

_REF_W, _REF_H = 384, 288
_G = 9.81  # m/s^2, deep-water dispersion omega^2 = g k
_LTD_START = _dt.datetime(2020, 5, 14)  # first LTD recording day
_LTD_DAYS = 352  # the LTD release spans about 8 months; sample any day of it


# --------------------------------------------------------------------------- geometry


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
            correspondences (LTD README, inverse perspective mapping).
        ground_plane_points: the same four points on the quay plane, metres
            (X across the quay away from the water, Y along it).
    """

    width: int = _REF_W
    height: int = _REF_H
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
    ground_image_points: tuple[tuple[float, float], ...] = ((100.0, 216.0), (68.0, 144.0), (258.0, 132.0), (320.0, 154.0))
    ground_plane_points: tuple[tuple[float, float], ...] = ((0.0, 15.0), (0.0, 54.6), (12.8, 50.1), (12.4, 33.1))

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(H, W)`` in pixels."""
        return (self.height, self.width)

    def scaled(self, frame_size: tuple[int, int]) -> "HarbourGeometry":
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


# --------------------------------------------------------------------------- parameters


@dataclasses.dataclass(frozen=True)
class ProceduralParams:
    """Tunable ranges of the generator. Levels are 8-bit (0..255); ``(lo, hi)``
    pairs are uniform ranges sampled once per clip unless noted.

    Attributes:
        asphalt_level: mean level of the quay asphalt.
        contrast_bias: mean quay-minus-water contrast before the weather terms, levels.
        contrast_sun: extra contrast at full sun on a clear day (sun-warmed quay), levels.
        contrast_per_kelvin: contrast change per K of air-minus-water temperature, levels/K.
        contrast_clear: contrast change from overcast (0) to clear sky (1): clear
            skies reflect cold into the water, levels.
        contrast_noise: std of the unexplained part of the contrast, levels.
        contrast_range: hard clip of the contrast, levels.
        water_texture: range of the water texture std (wave + ripple), levels;
            the wind speed picks a value inside it.
        n_waves: number of travelling wave components.
        wave_length_m: wavelength range of the wave components, metres.
        dt_s: time between frames, seconds (1 FPS like the paper's sampling).
        sensor_noise: per-frame Gaussian sensor noise std range, levels.
        vignetting: fractional gain loss at the image corners.
        gain: global gain range around level 110 (camera AGC jitter).
        offset: global offset range, levels.
    """

    asphalt_level: tuple[float, float] = (86.0, 116.0)
    contrast_bias: float = 0.0
    contrast_sun: float = 35.0
    contrast_per_kelvin: float = 2.5
    contrast_clear: float = 30.0
    contrast_noise: float = 10.0
    contrast_range: tuple[float, float] = (-50.0, 60.0)
    water_texture: tuple[float, float] = (1.0, 25.0)
    n_waves: int = 32
    wave_length_m: tuple[float, float] = (0.12, 2.5)
    dt_s: float = 1.0
    sensor_noise: tuple[float, float] = (0.7, 1.8)
    vignetting: tuple[float, float] = (0.0, 0.08)
    gain: tuple[float, float] = (0.92, 1.08)
    offset: tuple[float, float] = (-6.0, 6.0)


@dataclasses.dataclass(frozen=True)
class HarbourConditions:
    """Weather and time of one clip; they drive the sampled levels.

    Attributes:
        timestamp: local date and time of the first frame.
        air_temperature_c: air temperature, degrees C (about -5..25).
        water_temperature_c: harbour water temperature, degrees C (1..18).
        wind_speed_ms: wind speed, m/s (0..15); roughens the water.
        cloud_cover: 0 (clear) .. 1 (overcast).
        daylight: 0 (night) .. 1 (sun high); a smooth sun-elevation proxy.
    """

    timestamp: _dt.datetime
    air_temperature_c: float
    water_temperature_c: float
    wind_speed_ms: float
    cloud_cover: float
    daylight: float

    @property
    def hour(self) -> float:
        """Time of day in hours [0, 24)."""
        t = self.timestamp
        return t.hour + t.minute / 60.0 + t.second / 3600.0


def _daylight(day_of_year: int, hour: float) -> float:
    """Sun-elevation proxy in [0, 1] at Aalborg (57 N): day length 7..17.6 h,
    solar noon about 13:00 local time."""
    day_len = 12.0 + 5.3 * math.sin(2.0 * math.pi * (day_of_year - 80) / 365.0)
    x = (hour - 13.0) / (0.5 * day_len)
    if abs(x) >= 1.0:
        return 0.0
    peak = 0.55 + 0.45 * day_len / 17.3  # winter sun stays low
    return peak * math.cos(0.5 * math.pi * x)


def sample_conditions(rng: np.random.Generator) -> HarbourConditions:
    """Draw a plausible date/time and weather for the Aalborg harbour front.

    The date falls inside the LTD recording period; the air temperature follows
    Danish monthly means with a diurnal cycle and weather noise, clipped to
    -5..25 C; the water temperature lags the season (about 2.5..15.5 C).
    """
    day = float(rng.uniform(0.0, _LTD_DAYS))
    hour = float(rng.uniform(0.0, 24.0))
    ts = _LTD_START + _dt.timedelta(days=int(day), seconds=int(hour * 3600.0))
    doy = ts.timetuple().tm_yday
    season = math.cos(2.0 * math.pi * (doy - 20) / 365.0)  # +1 mid-January
    cloud = float(rng.beta(0.8, 0.8))
    diurnal = (2.0 + 3.0 * (1.0 - cloud)) * math.cos(2.0 * math.pi * (hour - 15.0) / 24.0)
    air = 9.0 - 8.0 * season + diurnal + float(rng.normal(0.0, 3.0))
    water = 9.0 - 6.5 * math.cos(2.0 * math.pi * (doy - 50) / 365.0) + float(rng.normal(0.0, 0.7))
    wind = float(np.clip(rng.weibull(2.0) * 6.0, 0.0, 15.0))
    return HarbourConditions(
        timestamp=ts,
        air_temperature_c=float(np.clip(air, -5.0, 25.0)),
        water_temperature_c=float(np.clip(water, 1.0, 18.0)),
        wind_speed_ms=wind,
        cloud_cover=cloud,
        daylight=_daylight(doy, ts.hour + ts.minute / 60.0),
    )


@dataclasses.dataclass(frozen=True)
class _Look:
    """Per-clip levels (8-bit) derived from the conditions plus noise."""

    sun: float  # daylight 0..1 of the conditions
    asphalt: float
    contrast: float  # quay minus water, levels
    water_far: float  # level change of the water towards its far edge
    water_far_len: float  # decay of that change, px below water_top_y
    water_tex: float  # texture std, levels
    glint: float  # glint strength, levels
    glint_thr: float  # slope (texture stds) of the facets that reflect warm surroundings
    glint_width: float  # width of that slope band, texture stds
    wall: float
    pole: float
    sky: float
    top_bar: float
    far: float
    roof: float
    wire_dark: float
    wire_light: float
    railing: float
    noise: float
    noise_corr: float  # correlation length of the sensor noise, px
    blur: float
    vignetting: float
    gain: float
    offset: float


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    return float(rng.uniform(r[0], r[1]))


def _sample_look(rng: np.random.Generator, prm: ProceduralParams, c: HarbourConditions) -> _Look:
    """Levels of one clip. Why the terms: a sunny quay is warmer than water; a
    clear sky reflects cold into the (grazing-view) water and cools asphalt at
    night, which leaves the massive stone wall and the pole relatively warm."""
    clear = 1.0 - c.cloud_cover
    night = 1.0 - min(1.0, c.daylight / 0.3)
    asphalt = _u(rng, prm.asphalt_level)
    contrast = (
        prm.contrast_bias
        + prm.contrast_sun * c.daylight * (0.4 + 0.6 * clear)
        + prm.contrast_per_kelvin * (c.air_temperature_c - c.water_temperature_c)
        + prm.contrast_clear * (clear - 0.5)
        + float(rng.normal(0.0, prm.contrast_noise))
    )
    contrast = float(np.clip(contrast, *prm.contrast_range))
    lo, hi = prm.water_texture
    tex = lo + (hi - lo) * (c.wind_speed_ms / 12.0) ** 1.5 * float(rng.uniform(0.6, 1.3))
    glint = c.daylight * (0.5 + clear) * float(rng.uniform(40.0, 110.0)) + float(rng.uniform(0.0, 25.0))
    glint *= min(1.0, tex / 15.0)  # calm water has few facets steep enough to reflect
    warm_fixtures = night * (0.5 + 0.5 * clear)
    top = float(np.clip(155.0 + 60.0 * rng.uniform() + 60.0 * c.daylight, 140.0, 255.0))
    return _Look(
        sun=c.daylight,
        asphalt=asphalt,
        contrast=contrast,
        water_far=float(45.0 - 120.0 * clear + rng.normal(0.0, 20.0)),
        water_far_len=_u(rng, (25.0, 90.0)),
        water_tex=float(np.clip(tex, lo, hi)),
        glint=glint,
        glint_thr=_u(rng, (0.6, 1.8)),
        glint_width=_u(rng, (0.15, 0.45)),
        wall=asphalt + float(np.clip(5.0 + 65.0 * warm_fixtures + rng.normal(0.0, 12.0), -15.0, 90.0)),
        pole=asphalt + float(np.clip(5.0 + 70.0 * warm_fixtures + rng.normal(0.0, 12.0), -10.0, 95.0)),
        sky=float(np.clip(95.0 * c.cloud_cover**4 + rng.normal(-4.0, 6.0), -10.0, 100.0)),
        top_bar=top,
        far=_u(rng, (125.0, 175.0)),
        roof=_u(rng, (15.0, 100.0)),
        wire_dark=_u(rng, (0.0, 30.0)),
        wire_light=_u(rng, (150.0, 215.0)),
        railing=_u(rng, (60.0, 115.0)),
        noise=_u(rng, prm.sensor_noise),
        noise_corr=_u(rng, (0.8, 1.3)),
        blur=_u(rng, (0.5, 0.9)),
        vignetting=_u(rng, prm.vignetting),
        gain=_u(rng, prm.gain),
        offset=_u(rng, prm.offset),
    )


# --------------------------------------------------------------------------- static layout


@dataclasses.dataclass(frozen=True)
class _Layout:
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
def _layout(geo: HarbourGeometry) -> _Layout:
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

    return _Layout(
        regions=ro(regions, np.uint8),
        water_idx=ro(w_idx, np.int64),
        water_box=box,
        water_box_idx=ro(box_idx, np.int64),
        water_xy=ro(np.stack([gx, gy])),
        water_feat=ro(np.stack([gx, gy, np.ones_like(gx)])),
        water_jjt=ro(np.stack([jac[0] ** 2 + jac[1] ** 2, jac[0] * jac[2] + jac[1] * jac[3], jac[2] ** 2 + jac[3] ** 2])),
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


def harbour_masks(geometry: HarbourGeometry | None = None, frame_size: tuple[int, int] = (_REF_H, _REF_W)) -> dict[str, np.ndarray]:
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
    sx, sy = w / _REF_W, h / _REF_H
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
    far = (yy >= geo.top_bar_height + 4.0 * sy) & (yy < geo.quay_far_y - 4.0 * sy) & ~((xx >= pole_lo) & (xx <= pole_hi))
    return {"water": water, "quay": quay, "far": far}


# --------------------------------------------------------------------------- static layer


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """Low-frequency noise (std ~1) by bicubic upsampling of a coarse grid."""
    g = rng.standard_normal((cells[0] + 3, cells[1] + 3)).astype(np.float32)
    size = (shape[1] + 2 * shape[1] // cells[1], shape[0] + 2 * shape[0] // cells[0])
    # Bicubic to a quarter of the size, then bilinear: same look, a third of the time.
    small = cv2.resize(g, (max(size[0] // 4, 2), max(size[1] // 4, 2)), interpolation=cv2.INTER_CUBIC)
    big = cv2.resize(small, size, interpolation=cv2.INTER_LINEAR)
    oy, ox = shape[0] // cells[0], shape[1] // cells[1]
    return big[oy : oy + shape[0], ox : ox + shape[1]] / 0.8


def _draw_far_band(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: _Look) -> None:
    """Sky strip, buildings with window blocks across the harbour, the far
    end of the quay and the right-hand building with its dark roof; drawn in
    place (levels)."""
    h, w = img.shape
    sx, sy = w / _REF_W, h / _REF_H
    bottom = int(round(max(geo.water_top_y, geo.quay_far_y))) + 1
    img[:bottom] = look.sky
    # Back row: tall blocks; the one above the quay reaches nearly to the top bar.
    _building_row(rng, img, (0.0, w), lambda x: (22.0, 45.0) if x < 110.0 * sx else (10.0, 26.0), bottom, look.far, (sx, sy), shop_p=0.5)
    # Front row across the harbour: lower, busier, with more contrast.
    _building_row(rng, img, (0.0, 115.0 * sx), lambda x: (44.0, 70.0), bottom, look.far + 10.0, (sx, sy), spread=32.0)
    _far_details(rng, img, geo, look, bottom)
    _draw_right_building(rng, img, geo, look)
    band = img[:bottom]
    band += _smooth_noise(rng, band.shape, (3, 10)) * rng.uniform(3.0, 9.0)
    band += rng.standard_normal(band.shape, dtype=np.float32) * np.float32(rng.uniform(1.0, 4.0))


def _building_row(
    rng: np.random.Generator,
    img: np.ndarray,
    x_range: tuple[float, float],
    top_range: Callable[[float], tuple[float, float]],
    bottom: int,
    level: float,
    scale: tuple[float, float],
    spread: float = 24.0,
    shop_p: float = 0.0,
) -> None:
    """Side-by-side facade blocks from ``x_range[0]`` to ``x_range[1]`` px with
    tops drawn from ``top_range(x)`` (px in 384x288) and window grids."""
    sx, sy = scale
    x = x_range[0]
    while x < x_range[1]:
        bw = rng.uniform(12.0, 60.0) * sx
        top = rng.uniform(*top_range(x)) * sy
        lvl = level + rng.normal(0.0, spread)
        x0, x1, y0 = int(x), int(min(x_range[1], x + bw)), int(top)
        img[y0:bottom, x0:x1] = lvl
        if rng.uniform() < 0.85:
            _windows(rng, img[y0:bottom, x0:x1], lvl, scale, tall=False)
        if rng.uniform() < 0.5:  # eaves / balconies: thin bright lines
            yl = int(rng.uniform(y0 + 2, max(y0 + 3, bottom - 4)))
            img[yl : yl + max(1, int(sy)), x0:x1] = lvl + rng.uniform(15.0, 70.0)
        if rng.uniform() < shop_p:  # lit (warm) shop fronts: the brightest pixels of real frames
            ys0 = int(bottom - rng.uniform(14.0, 30.0) * sy)
            shop = img[ys0 : ys0 + int(rng.uniform(5.0, 14.0) * sy), x0:x1]
            _windows(rng, shop, float(rng.uniform(175.0, 255.0)) - 40.0, scale, tall=False)
        x += bw


def _far_details(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: _Look, bottom: int) -> None:
    """The far end of the quay between the edge and the right building, and
    small warm/cold objects (boats, cars, lit doors) along the far shore."""
    h, w = img.shape
    sx, sy = w / _REF_W, h / _REF_H
    # far shore / boats: a darker band right above the water line, left of the edge
    yb0 = int(geo.water_top_y - rng.uniform(6.0, 14.0) * sy)
    x_edge = int(geo.edge_x(geo.water_top_y))
    img[yb0 : int(geo.water_top_y) + 1, :x_edge] += rng.normal(-15.0, 20.0)
    for _ in range(int(rng.integers(15, 40))):
        x = rng.uniform(0.0, geo.building_x)
        y = rng.uniform(55.0 * sy, bottom - 2)
        dw, dh = rng.uniform(1.0, 7.0) * sx, rng.uniform(1.0, 5.0) * sy
        lvl = float(np.clip(look.far + rng.normal(0.0, 45.0), 0.0, 255.0))
        cv2.rectangle(img, (int(x), int(y)), (int(x + dw), int(y + dh)), lvl, -1)


def _windows(rng: np.random.Generator, block: np.ndarray, lvl: float, scale: tuple[float, float], tall: bool) -> None:
    """Grid of window rectangles in a facade block (in place); ``tall``
    gives the ground-floor doors and shop windows of the right building."""
    bh, bw = block.shape
    sx, sy = scale
    pitch_x = rng.uniform(7.0, 14.0) * sx if not tall else rng.uniform(15.0, 22.0) * sx
    pitch_y = rng.uniform(7.0, 13.0) * sy
    win_w = pitch_x * rng.uniform(0.3, 0.6)
    win_h = pitch_y * rng.uniform(0.3, 0.6)
    cols = ((np.arange(bw) - rng.uniform(0, pitch_x)) % pitch_x) < win_w
    if tall:  # one storey: doors and shop windows span the block
        rows = np.arange(bh) < bh * rng.uniform(0.6, 1.0)
    else:
        rows = ((np.arange(bh) - rng.uniform(2, pitch_y)) % pitch_y) < win_h
    rows[: max(1, int(2 * sy))] = False
    # Lit or sun-warmed windows and frames show bright; glass reflecting the sky dark.
    wl = min(255.0, lvl + rng.uniform(-20.0, 110.0) if not tall else rng.uniform(175.0, 255.0))
    block[np.outer(rows, cols)] = wl


def _draw_right_building(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: _Look) -> None:
    h, w = img.shape
    sx, sy = w / _REF_W, h / _REF_H
    bx = int(geo.building_x + rng.uniform(-6.0, 6.0) * sx)
    eave = int(rng.uniform(72.0, 82.0) * sy)
    base = int(geo.building_base_y)
    facade = look.far + rng.uniform(-15.0, 35.0)
    img[eave:base, bx:] = facade
    # Upper floors: ordinary windows; ground floor: tall doors and shop
    # windows, the warmest part of the facade in the real frames.
    ground = base - int(rng.uniform(30.0, 40.0) * sy)
    _windows(rng, img[eave + int(4 * sy) : ground - int(3 * sy), bx:], facade, (sx, sy), tall=False)
    _windows(rng, img[ground : base - int(3 * sy), bx:], facade, (sx, sy), tall=True)
    roof = np.array([[bx, eave], [bx + 12 * sx, eave - 6 * sy], [w, rng.uniform(14.0, 24.0) * sy], [w, eave]], np.int32)
    cv2.fillPoly(img, [roof], float(look.roof))
    img[eave : eave + max(1, int(2 * sy)), bx:] = facade + rng.uniform(10.0, 50.0)  # eave edge


def _gauss_line(dist_m: np.ndarray, foot_m: np.ndarray, width_m: float) -> np.ndarray:
    """Anti-aliased line profile (0..1) at ground distance ``dist_m`` from the
    line centre; thin far lines fade instead of aliasing."""
    width_px = width_m / np.maximum(foot_m, 1e-6)
    sigma = np.sqrt((width_px / 2.35) ** 2 + 0.25)
    peak = np.minimum(1.0, width_px / (2.5066 * sigma))
    return peak * np.exp(-0.5 * (dist_m / foot_m / sigma) ** 2)


def _sample_tile(tile: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear, wrap-around lookup of ``tile`` at texel coordinates ``(u, v)``, (N,)."""
    n = u.size
    cols = 512  # cv2.remap wants maps narrower than 32767 px
    rows = -(-n // cols)
    mu = np.zeros(rows * cols, np.float32)
    mv = np.zeros(rows * cols, np.float32)
    mu[:n], mv[:n] = u, v
    out = cv2.remap(tile, mu.reshape(rows, cols), mv.reshape(rows, cols), cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.ravel()[:n]


def _draw_quay(rng: np.random.Generator, img: np.ndarray, lay: _Layout, geo: HarbourGeometry, look: _Look) -> None:
    """Asphalt with grain, patches and perspective paving lines (in place)."""
    h, w = img.shape
    gx, gy = lay.quay_xy
    fx, fy = lay.quay_fx, lay.quay_fy
    patches = _smooth_noise(rng, (h, w), (5, 7)).ravel()[lay.quay_idx] * rng.uniform(2.0, 7.0)
    # Grain lives on the ground (texels of 0.15 m) so it shrinks with distance;
    # its amplitude fades where a pixel covers many texels.
    tile = rng.standard_normal((64, 64)).astype(np.float32)
    grain = _sample_tile(tile, gx / 0.15, gy / 0.15)
    grain *= (rng.uniform(0.5, 2.0) + 2.0 * look.sun) / np.sqrt(1.0 + (np.maximum(fx, fy) / 0.15) ** 2 * 0.3)
    val = look.asphalt + patches + grain
    val += rng.uniform(-0.15, 0.15) * np.clip(gy - 20.0, -20.0, 80.0)  # far quay seen at a grazing angle
    val += rng.uniform(-1.5, 1.5) * np.clip(gx - 5.0, -5.0, 10.0)  # shade of the buildings, wet patches
    # The promenade along the edge is paved differently from the quay.
    prom = rng.uniform(1.5, 4.5)
    val += rng.uniform(-15.0, 12.0) / (1.0 + np.exp(np.clip((gx - prom) / np.maximum(fx, 0.02), -30.0, 30.0)))
    # Lines along the quay (X = const) converge towards the vanishing point.
    lines = [(rng.uniform(0.1, 0.35), rng.uniform(-5.0, 35.0), 0.15)]  # kerb at the edge
    lines.append((prom, rng.uniform(5.0, 30.0), rng.uniform(0.06, 0.18)))  # bright promenade line
    for _ in range(int(rng.integers(0, 4))):
        lines.append((rng.uniform(0.8, 14.0), rng.uniform(-15.0, 25.0), rng.uniform(0.05, 0.2)))
    for x_m, amp, wid in lines:
        val += amp * _gauss_line(gx - x_m, fx, wid)
    pitch = rng.uniform(4.0, 12.0)
    joint_amp = rng.uniform(-6.0, 6.0)
    val += joint_amp * _gauss_line(((gy + rng.uniform(0, pitch)) % pitch) - 0.5 * pitch, fy, 0.1)
    img.ravel()[lay.quay_idx] = val
    _far_quay(rng, img, geo)
    _draw_quay_objects(rng, img, geo, look)


def _far_quay(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry) -> None:
    """The far end of the quay above ``quay_far_y``, between the edge and the
    right building: continues the first quay row upwards (in place) so that
    there is no seam, with a few dark and light specks (people, bollards)."""
    sy = img.shape[0] / _REF_H
    y_q = int(math.ceil(geo.quay_far_y))
    y0 = int(geo.quay_far_y - rng.uniform(10.0, 18.0) * sy)
    x_b = int(geo.building_x)
    for y in range(max(y0, 0), y_q):
        x_a = int(math.ceil(geo.edge_x(y + 0.5) - 0.5))
        img[y, x_a:x_b] = img[y_q, x_a:x_b] + rng.normal(0.0, 3.0)
    for _ in range(int(rng.integers(3, 12))):
        y = int(rng.uniform(y0, y_q))
        x = int(rng.uniform(geo.edge_x(y), x_b))
        img[y : y + int(rng.integers(1, 4)), x : x + int(rng.integers(1, 3))] += rng.normal(0.0, 40.0)


def _draw_quay_objects(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: _Look) -> None:
    """Boxes/benches, railing posts and ground lamps, sized by their
    distance (in place)."""
    hom_inv = np.linalg.inv(geo.homography())

    def to_img(x_m: float, y_m: float) -> tuple[float, float, float]:
        p = hom_inv @ np.array([x_m, y_m, 1.0])
        q = hom_inv @ np.array([x_m + 1.0, y_m, 1.0])
        a, b = p[:2] / p[2], q[:2] / q[2]
        return float(a[0]), float(a[1]), float(np.hypot(*(b - a)))  # px per metre

    for _ in range(int(rng.integers(2, 7))):
        x_i, y_i, ppm = to_img(rng.uniform(1.0, 4.5), rng.uniform(8.0, 70.0))
        bw, bh = rng.uniform(0.5, 1.2) * ppm, rng.uniform(0.5, 1.1) * ppm
        lvl = look.asphalt + rng.uniform(15.0, 75.0)
        p0, p1 = (int(x_i - bw / 2), int(y_i - bh)), (int(x_i + bw / 2), int(y_i))
        cv2.rectangle(img, p0, p1, float(lvl), -1)
        cv2.rectangle(img, p0, (p1[0], p0[1] + max(1, int(0.15 * bh))), float(lvl + rng.uniform(5.0, 30.0)), -1)
    # Railing posts along the edge, about 1 m tall.
    y_m, step, lvl = rng.uniform(12.0, 20.0), rng.uniform(4.0, 8.0), look.wall + rng.uniform(-15.0, 15.0)
    if rng.uniform() < 0.8:
        while y_m < 120.0:
            x_i, y_i, ppm = to_img(0.25, y_m)
            cv2.line(img, (int(x_i), int(y_i)), (int(x_i), int(y_i - 0.9 * ppm)), float(lvl), 1)
            y_m += step
    y_m = rng.uniform(3.0, 10.0)
    lamp_x, lamp_lvl, step = rng.uniform(0.8, 1.6), rng.uniform(150.0, 250.0), rng.uniform(9.0, 16.0)
    while y_m < 60.0:
        x_i, y_i, ppm = to_img(lamp_x, y_m)
        r = max(1, int(round(0.12 * ppm)))
        cv2.rectangle(img, (int(x_i) - r, int(y_i) - max(0, r // 2)), (int(x_i) + r, int(y_i)), float(lamp_lvl), -1)
        y_m += step


def _draw_wall(rng: np.random.Generator, img: np.ndarray, lay: _Layout, look: _Look) -> None:
    """Sloping quay wall: lighter stone with a ledge near the edge, a shade
    ramp down to the water and a few fenders (in place)."""
    u, gy = lay.wall_u, lay.wall_y
    val = look.wall + rng.uniform(-20.0, 20.0) * (u - 0.5)
    val = val + rng.uniform(-10.0, 30.0) * (u < 0.18)
    for _ in range(int(rng.integers(2, 6))):
        y_k = rng.uniform(6.0, 70.0)
        hit = (np.abs(gy - y_k) < rng.uniform(0.3, 0.8)) & (u > 0.15) & (u < 0.9)
        val = val + rng.uniform(15.0, 55.0) * hit
    img.ravel()[lay.wall_idx] = val


def _surface_grain(rng: np.random.Generator, img: np.ndarray, lay: _Layout, look: _Look) -> None:
    """Static pixel-scale texture of asphalt and stone (levels, in place):
    what stays after the paper's temporal median, stronger in sunshine.
    Added after the optics blur because the real residual spectrum of the
    quay is flat up to the pixel pitch."""
    h, w = img.shape
    raw = np.frombuffer(rng.bytes(h * w), np.uint8)
    amp = rng.uniform(0.2, 0.8) + 1.0 * look.sun
    for idx in (lay.quay_idx, lay.wall_idx):
        img.ravel()[idx] += _GAUSS_LUT[raw[idx]] * np.float32(amp)


def _draw_pole(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: _Look) -> np.ndarray:
    """Lamp pole over the full height with cylinder shading and a bracket;
    returns its coverage (0..1 per pixel)."""
    h, w = img.shape
    sx, sy = w / _REF_W, h / _REF_H
    cx0 = geo.pole_x + rng.uniform(-2.0, 2.0) * sx
    hw0, hw1 = 0.5 * geo.pole_width, 0.5 * geo.pole_width * 1.35
    yy = np.arange(h, dtype=np.float32)[:, None] + 0.5
    cx = cx0 + geo.pole_slant * yy / h
    half = hw0 + (hw1 - hw0) * yy / h
    xs = np.arange(w, dtype=np.float32)[None, :] + 0.5
    rel = np.clip((xs - cx) / half, -1.0, 1.0)  # -1..1 across the pole
    cover = np.clip(half + 0.5 - np.abs(xs - cx), 0.0, 1.0)  # anti-aliased silhouette
    shade = look.pole + rng.uniform(3.0, 12.0) * np.cos(0.5 * np.pi * rel) - rng.uniform(0.0, 8.0) * rel
    img += cover * (shade - img)
    yb = rng.uniform(205.0, 222.0) * sy  # bracket / cable box
    cb = cx0 + geo.pole_slant * yb / h
    cv2.rectangle(img, (int(cb - 1.4 * hw1), int(yb)), (int(cb + 1.4 * hw1), int(yb + 3 * sy)), float(look.pole + rng.uniform(-10, 25)), -1)
    return cover


def _overlays(rng: np.random.Generator, geo: HarbourGeometry, look: _Look) -> tuple[np.ndarray, np.ndarray]:
    """Wires and the bottom railing as an "over" layer: alpha ``A`` (0..1) and
    premultiplied value ``V`` (levels), composited as ``base * (1 - A) + V``.
    Kept separate so that they can be laid over the moving water every frame."""
    h, w = geo.height, geo.width
    sx, sy = w / _REF_W, h / _REF_H
    a_tot = np.zeros((h, w), np.float32)
    v_tot = np.zeros((h, w), np.float32)

    def over(alpha: np.ndarray, value: float) -> None:
        nonlocal a_tot, v_tot
        v_tot = value * alpha + v_tot * (1.0 - alpha)
        a_tot = alpha + a_tot * (1.0 - alpha)

    def lines(segs: list[tuple[float, float, float, float]], thick: int, opacity: float, value: float) -> None:
        m = np.zeros((h, w), np.uint8)
        for x0, y0, x1, y1 in segs:
            cv2.line(m, (int(x0 * sx * 16), int(y0 * sy * 16)), (int(x1 * sx * 16), int(y1 * sy * 16)), 255, thick, cv2.LINE_AA, shift=4)
        over(m.astype(np.float32) * (opacity / 255.0), value)

    j = lambda s: float(rng.uniform(-s, s))  # noqa: E731 - jitter of hand-placed wires
    dark = [(205 + j(8), 0, 252 + j(8), 288), (230 + j(8), 0, 266 + j(8), 288)]
    lines(dark[: int(rng.integers(1, 3))], max(1, int(round(1.5 * sx))), rng.uniform(0.8, 1.0), look.wire_dark)
    light = [(20 + j(6), 0, 40 + j(6), 288)]
    for _ in range(int(rng.integers(2, 6))):
        light.append((rng.uniform(100, 125), 0, rng.uniform(60, 115), 288))
    if rng.uniform() < 0.6:  # guy wires of the pole
        light.append((geo.pole_x / sx, 215 + j(5), 215 + j(10), 100 + j(10)))
        light.append((geo.pole_x / sx, 215 + j(5), 150 + j(10), 105 + j(10)))
    if rng.uniform() < 0.7:  # mast on the right
        light.append((330 + j(5), 60, 332 + j(5), rng.uniform(160, 288)))
    lines(light, 1, rng.uniform(0.3, 0.6), look.wire_light)
    # Railing: dark bar along the bottom left with a bright top edge, lighter deck below.
    m = np.zeros((h, w), np.uint8)
    y0 = geo.railing_y + rng.uniform(-2.0, 2.0) * sy
    rail = np.array([[0, y0 + 4 * sy], [150 * sx, y0 - 2 * sy], [150 * sx, y0 + 4 * sy], [0, y0 + 10 * sy]]) * 16
    cv2.fillPoly(m, [rail.astype(np.int32)], 255, cv2.LINE_AA, shift=4)
    deck = np.array([[0, y0 + 10 * sy], [150 * sx, y0 + 4 * sy], [160 * sx, h], [0, h]]) * 16
    m2 = np.zeros((h, w), np.uint8)
    cv2.fillPoly(m2, [deck.astype(np.int32)], 255, cv2.LINE_AA, shift=4)
    over(m2.astype(np.float32) / 255.0, look.railing + rng.uniform(10.0, 40.0))
    over(m.astype(np.float32) / 255.0, look.railing)
    m3 = np.zeros((h, w), np.uint8)
    cv2.line(m3, (0, int(y0 + 4 * sy)), (int(150 * sx), int(y0 - 2 * sy)), 255, 1, cv2.LINE_AA)
    over(m3.astype(np.float32) / 255.0, look.railing + rng.uniform(40.0, 90.0))
    if rng.uniform() < 0.7:  # small post/box at the bottom left
        bx = rng.uniform(20.0, 45.0)
        m4 = np.zeros((h, w), np.uint8)
        cv2.rectangle(m4, (int(bx * sx), int(267 * sy)), (int((bx + 15) * sx), h), 255, -1)
        over(m4.astype(np.float32) / 255.0, look.railing + rng.uniform(30.0, 70.0))
    return a_tot, v_tot


# --------------------------------------------------------------------------- water


@dataclasses.dataclass(frozen=True)
class _Waves:
    """Static wave basis of one clip and its per-frame time weights."""

    cos_sin: np.ndarray  # (2N, P) attenuated cos(theta), sin(theta)
    amp: np.ndarray  # (N,) texture amplitude per component, levels
    omega: np.ndarray  # (N,) rad/s
    resolved: np.ndarray  # (P,) 0..1 fraction of wave amplitude the pixel resolves
    env_k: np.ndarray  # (M, 2) wave vectors of the gust envelope, rad/m
    env_phase: np.ndarray  # (M,)
    env_omega: np.ndarray  # (M,)
    env_depth: float


def _sample_waves(rng: np.random.Generator, prm: ProceduralParams, lay: _Layout) -> _Waves:
    """Random wave components (wind-driven spectrum with a main direction).

    Each component is a travelling sinusoid in ground metres; its image-space
    frequency at every pixel (through the Jacobian) sets an anti-aliasing
    attenuation, so far water smooths out instead of showing moire.
    """
    n = prm.n_waves
    lam = np.exp(rng.uniform(np.log(prm.wave_length_m[0]), np.log(prm.wave_length_m[1]), n))
    k = 2.0 * np.pi / lam
    theta0 = rng.uniform(0.0, 2.0 * np.pi)
    ang = theta0 + rng.normal(0.0, 1.0, n)
    kx, ky = k * np.cos(ang), k * np.sin(ang)
    # Brightness follows surface slope; the slope spectrum of wind waves is
    # roughly flat in k, with a per-clip tilt. Perspective squeezes the
    # ground ~5x vertically near the camera, which turns these ripples into
    # the short horizontal dashes of the real LTD water.
    amp = lam ** rng.uniform(-0.2, 0.3)
    amp /= np.sqrt(0.5 * np.sum(amp**2))
    phase = rng.uniform(0.0, 2.0 * np.pi, n)
    # Phases theta = kx X + ky Y + phase and the squared image-space frequency
    # |J^T k|^2 (rad/px)^2 = k^T (J J^T) k are both linear in per-pixel
    # features, so each is one small product instead of many array passes.
    # einsum rather than @: these products are too small for BLAS threads,
    # which only spin and double the CPU time in parallel data loaders.
    k_lin = np.stack([kx, ky, phase], 1).astype(np.float32)
    k_quad = np.stack([kx * kx, 2.0 * kx * ky, ky * ky], 1).astype(np.float32)
    theta = np.einsum("nk,kp->np", k_lin, lay.water_feat)
    att = np.einsum("nk,kp->np", k_quad, lay.water_jjt)
    np.multiply(att, np.float32(-0.5 / 2.3**2), out=att)  # Nyquist is pi rad/px
    np.exp(att, out=att)
    amp32 = amp.astype(np.float32)
    resolved = np.sqrt(np.einsum("n,np->p", np.square(amp32), np.square(att)) / np.float32(np.sum(amp**2)))
    cos_sin = np.empty((2 * n, theta.shape[1]), np.float32)
    np.cos(theta, out=cos_sin[:n])
    np.sin(theta, out=cos_sin[n:])
    cos_sin[:n] *= att
    cos_sin[n:] *= att
    m = 2
    env_lam = rng.uniform(8.0, 30.0, m)
    env_ang = theta0 + rng.normal(0.0, 0.4, m)
    env_k = np.stack([np.cos(env_ang), np.sin(env_ang)], 1) * (2.0 * np.pi / env_lam)[:, None]
    drift = rng.uniform(0.5, 3.0, m)  # m/s: gust patches drift with the wind
    return _Waves(
        cos_sin=cos_sin,
        amp=amp.astype(np.float32),
        omega=np.sqrt(_G * k).astype(np.float32),
        resolved=resolved.astype(np.float32),
        env_k=env_k.astype(np.float32),
        env_phase=rng.uniform(0.0, 2.0 * np.pi, m).astype(np.float32),
        env_omega=(drift * 2.0 * np.pi / env_lam).astype(np.float32),
        env_depth=float(rng.uniform(0.0, 0.45)),
    )


def _wave_texture(waves: _Waves, lay: _Layout, t_s: float) -> np.ndarray:
    """Unit-std-ish water texture at time ``t_s`` seconds, (P,) float32."""
    wt = waves.omega * np.float32(t_s)
    weights = np.concatenate([waves.amp * np.cos(wt), waves.amp * np.sin(wt)]).astype(np.float32)
    tex = np.einsum("n,np->p", weights, waves.cos_sin)  # cos(th - wt) = cos th cos wt + sin th sin wt
    gx, gy = lay.water_xy
    env = np.zeros_like(tex)
    for kk, ph, om in zip(waves.env_k, waves.env_phase, waves.env_omega):
        env += np.cos(kk[0] * gx + kk[1] * gy + (ph - om * np.float32(t_s)))
    return tex * (1.0 + waves.env_depth * 0.7 * env)


_RIPPLE_TAU_S = 0.3  # s, correlation time of capillary ripples


def _ripples(
    rng: np.random.Generator, lay: _Layout, prev: np.ndarray | None, dt_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ripple texture, both parts unit std, (P,): far-field streaks
    (horizontally stretched: perspective squeezes the unresolved waves
    vertically) and near-field fine chop (short horizontal dashes, a few px).

    Capillary ripples decorrelate within ~0.3 s, so the underlying white field
    is an AR(1) process over frames: practically new at 1 FPS, smooth at video
    rates. Returns ``(streak, chop, white)``; pass ``white`` back as ``prev``.
    """
    y0, y1, x0, x1 = lay.water_box
    white = rng.standard_normal((y1 - y0, x1 - x0), dtype=np.float32)
    if prev is not None:
        rho = math.exp(-dt_s / _RIPPLE_TAU_S)
        white = prev * np.float32(rho) + white * np.float32(math.sqrt(1.0 - rho * rho))
    streak = cv2.GaussianBlur(white, (0, 0), sigmaX=1.6, sigmaY=0.55).ravel()[lay.water_box_idx]
    chop = cv2.GaussianBlur(white, (0, 0), sigmaX=0.75, sigmaY=0.35).ravel()[lay.water_box_idx]
    # 1 / sqrt(4 pi sx sy): the std of blurred unit white noise
    return (
        streak * np.float32(math.sqrt(4.0 * math.pi * 1.6 * 0.55)),
        chop * np.float32(math.sqrt(4.0 * math.pi * 0.75 * 0.35)),
        white,
    )


def _water_static(rng: np.random.Generator, lay: _Layout, look: _Look) -> tuple[np.ndarray, np.ndarray]:
    """Per-clip water base level (P,), levels, and the weight (0.5..1) of the
    far-field streaks."""
    base = look.asphalt - look.contrast
    far = look.water_far * np.exp(-lay.water_far / look.water_far_len)
    wall_refl = rng.uniform(-5.0, 25.0) * np.exp(-lay.water_wall_dist / rng.uniform(3.0, 10.0))
    slow = rng.uniform(1.0, 6.0) * rng.standard_normal() * (lay.water_xy[0] / 8.0)  # across-channel gradient
    # Slicks and wind patches: large areas of calmer or rougher water that
    # reflect a different part of the sky.
    y0, y1, x0, x1 = lay.water_box
    slicks = _smooth_noise(rng, (y1 - y0, x1 - x0), (4, 2)).ravel()[lay.water_box_idx] * rng.uniform(2.0, 12.0)
    return (base + far + wall_refl + slow + slicks).astype(np.float32), np.float32(rng.uniform(0.5, 1.0))


# --------------------------------------------------------------------------- clip


def procedural_harbour(
    rng: np.random.Generator,
    frame_size: tuple[int, int] = (_REF_H, _REF_W),
    n_frames: int = 3,
    geometry: HarbourGeometry | None = None,
    params: ProceduralParams | None = None,
    conditions: HarbourConditions | None = None,
    return_occlusion: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Render one procedural harbour clip.

    Args:
        rng: the only source of randomness (the global RNG is never used).
        frame_size: ``(H, W)`` in pixels.
        n_frames: number of consecutive frames ``T`` (``dt_s`` apart, 1 s).
        geometry: scene layout for 384x288, scaled to ``frame_size``
            (default :class:`HarbourGeometry`).
        params: generator ranges (default :class:`ProceduralParams`).
        conditions: time and weather; sampled from ``rng`` when ``None``.

    Returns:
        ``uint8`` array ``(T, H, W)`` of 8-bit levels (white = warm). Frame
        ``t`` of a longer clip equals frame ``t`` of a shorter one drawn from
        the same generator state. With ``return_occlusion`` also a bool
        ``(H, W)`` mask of the near occluders drawn (pole, opaque wires,
        railing: coverage above one half), which hide a person behind them.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    geo = (geometry or HarbourGeometry()).scaled(frame_size)
    prm = params or ProceduralParams()
    cond = conditions if conditions is not None else sample_conditions(rng)
    look = _sample_look(rng, prm, cond)
    lay = _layout(geo)
    h, w = geo.height, geo.width

    img = np.full((h, w), look.asphalt, np.float32)  # water pixels are replaced per frame
    _draw_far_band(rng, img, geo, look)
    _draw_quay(rng, img, lay, geo, look)
    _draw_wall(rng, img, lay, look)
    img[: max(1, int(round(geo.top_bar_height)))] = look.top_bar
    pole_cover = _draw_pole(rng, img, geo, look)
    a_ov, v_ov = _overlays(rng, geo, look)
    water_base, streak_w = _water_static(rng, lay, look)
    waves = _sample_waves(rng, prm, lay)

    # Camera: vignetting and AGC jitter fold into one affine map per pixel.
    gain_map = (look.gain * (1.0 - look.vignetting * lay.vig_r2)).astype(np.float32)
    bias = np.float32(110.0 * (1.0 - look.gain) + look.offset)
    img.ravel()[lay.water_idx] = water_base  # so that the optics blur sees plausible water
    img = img * (1.0 - a_ov) + v_ov
    # Optics and bolometer smear every edge by about a pixel.
    img = cv2.GaussianBlur(img, (0, 0), look.blur)
    _surface_grain(rng, img, lay, look)
    static = img * gain_map + bias
    idx = lay.water_idx
    a_w, v_w, g_w = a_ov.ravel()[idx], v_ov.ravel()[idx], gain_map.ravel()[idx]
    streak_amp = look.water_tex * (1.0 - waves.resolved) * streak_w
    chop_amp = look.water_tex * waves.resolved * np.float32(0.7)
    tex0 = _wave_texture(waves, lay, 0.0)
    tex_scale = np.float32(look.water_tex / max(_near_std(tex0, lay), 1e-3))

    noise_seed = int(rng.integers(0, 2**63 - 1))
    out = np.empty((n_frames, h, w), np.uint8)
    white = None
    for t in range(n_frames):
        # One child stream per frame keeps frame t independent of n_frames.
        frng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([noise_seed, t])))
        tex = tex0 if t == 0 else _wave_texture(waves, lay, t * prm.dt_s)
        streak, chop, white = _ripples(frng, lay, white, prm.dt_s)
        tex = tex * tex_scale + streak * streak_amp + chop * chop_amp
        glint = _glint(tex * (1.0 / look.water_tex), look)
        water = (water_base + tex + glint) * (1.0 - a_w) + v_w
        frame = static + _sensor_noise(frng, (h, w), look.noise, look.noise_corr)
        frame.ravel()[idx] += water * g_w + bias - static.ravel()[idx]
        np.clip(frame, 0.0, 255.0, out=frame)
        out[t] = frame.astype(np.uint8)
    if return_occlusion:
        return out, (pole_cover > 0.5) | (a_ov > 0.5)
    return out


def _glint(z: np.ndarray, look: _Look) -> np.ndarray:
    """Specular reflections of warm surroundings, levels: bright where the
    facet slope ``z`` (texture in stds) is near ``glint_thr``, i.e. thin
    crinkled lines along a contour of the slope field. The expected value is
    removed so that the glints do not shift the water's mean level."""
    w, s0 = look.glint_width, look.glint_thr
    mean = w / math.sqrt(1.0 + w * w) * math.exp(-0.5 * s0 * s0 / (1.0 + w * w))
    return look.glint * (np.exp(np.square((z - s0) * (1.0 / w)) * np.float32(-0.5)) - np.float32(mean))


# 256 equiprobable quantiles of N(0, 1): indexing them with random bytes is a
# much cheaper Gaussian sensor noise than standard_normal (8-bit output anyway).
_GAUSS_LUT = np.array([statistics.NormalDist().inv_cdf((i + 0.5) / 256.0) for i in range(256)], np.float32)
_GAUSS_LUT /= _GAUSS_LUT.std()


def _sensor_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float, corr_px: float) -> np.ndarray:
    """Per-frame sensor noise, levels, float32 (with +0.5 for rounding).

    Real LTD frames went through video compression, which leaves a noise floor
    that is spatially correlated (its power falls ~10x from low to high
    frequencies on flat asphalt): a Gaussian-blurred (``corr_px``) field of
    std ``sigma``, a weaker white part, and a faint row pattern (bolometer
    read-out)."""
    h, w = shape
    raw = np.frombuffer(rng.bytes(h * w + h), np.uint8)
    white = _GAUSS_LUT[raw[: h * w]].reshape(h, w)
    noise = cv2.GaussianBlur(white, (0, 0), corr_px)
    # corr * c1 + white * c2: c1 gives the blurred part std sigma, c2 the white part 0.35 sigma
    noise *= np.float32(sigma * 2.0 * math.sqrt(math.pi) * corr_px)
    noise += white * np.float32(0.35 * sigma)
    noise += _GAUSS_LUT[raw[h * w :]].reshape(h, 1) * np.float32(0.2 * sigma) + np.float32(0.5)
    return noise


def _near_std(tex: np.ndarray, lay: _Layout) -> float:
    """Std of the texture over the near water (resolved waves), levels."""
    near = lay.water_xy[1] < 40.0
    sel = tex[near] if np.any(near) else tex
    return float(sel.std()) if sel.size else 1.0


# --------------------------------------------------------------------------- source


class ProceduralHarbourSource:
    """Default background source: ``n_clips`` procedural harbour clips.

    Clip ``i`` is a pure function of ``(seed, i, n_frames, frame_size)``: it is
    drawn from ``numpy.random.Generator(PCG64(SeedSequence([seed, i])))``.
    ``clip_id`` is ``"procedural/{seed}/{i}"``; the sampled air temperature and
    timestamp come with the clip.
    """

    def __init__(
        self,
        n_clips: int = 256,
        frame_size: tuple[int, int] = (_REF_H, _REF_W),
        seed: int = 0,
        n_frames: int = 3,
        geometry: HarbourGeometry | None = None,
        params: ProceduralParams | None = None,
    ) -> None:
        if n_clips < 1:
            raise ValueError(f"n_clips must be >= 1, got {n_clips}")
        if n_frames < 1:
            raise ValueError(f"n_frames must be >= 1, got {n_frames}")
        self.n_clips = int(n_clips)
        self.frame_size = (int(frame_size[0]), int(frame_size[1]))
        self.seed = int(seed)
        self.n_frames = int(n_frames)
        self.geometry = geometry or HarbourGeometry()
        self.params = params or ProceduralParams()

    def __len__(self) -> int:
        return self.n_clips

    def rng(self, index: int) -> np.random.Generator:
        """The generator clip ``index`` is drawn from."""
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, int(index)])))

    def clip(self, index: int, n_frames: int | None = None) -> BackgroundClip:
        """Clip ``index`` with ``n_frames`` (default: the source's) consecutive frames."""
        if not 0 <= index < self.n_clips:
            raise IndexError(f"clip index {index} out of range [0, {self.n_clips})")
        t = self.n_frames if n_frames is None else int(n_frames)
        rng = self.rng(index)
        cond = sample_conditions(rng)
        frames, occlusion = procedural_harbour(rng, self.frame_size, t, self.geometry, self.params, cond,
                                               return_occlusion=True)
        return BackgroundClip(
            frames=frames,
            clip_id=f"procedural/{self.seed}/{index}",
            air_temperature_c=round(cond.air_temperature_c, 1),
            timestamp=cond.timestamp,
            occlusion=occlusion,
        )
