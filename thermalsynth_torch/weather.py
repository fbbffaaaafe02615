"""Mist and rain over the whole clip: what the air and the falling rain do to
the scene between the surfaces and the camera, after everything in it (the
background, the people, their reflections, the ripples, the distractors) is
drawn and before the sensor model.

* **Mist** (haze, fog) attenuates what lies behind it and radiates at the air
  temperature itself (Koschmieder's law): a pixel whose surface is ``d``
  metres away keeps ``tau = exp(-beta d)`` of its own radiance and gets
  ``1 - tau`` of the air's. ``beta`` is the extinction in the camera's band:
  the visible-band extinction of a meteorological visibility ``V``
  (``3.912 / V``, the 2 % contrast threshold) times a ratio for 8-14 um
  (:attr:`WeatherParams.lwir_ratio`; thermal cameras see through haze far
  better than the eye, through fog of large droplets about as badly). The
  air's level is the frame's median, where the camera's automatic gain puts
  the scene at air temperature (:mod:`~thermalsynth_torch.display`). The
  gain then stretches the flattened scene back, in part
  (:attr:`WeatherParams.restretch`): near surfaces keep their contrast,
  the far harbour fades into the air.
* **Rain** roughens the water: each drop's impact sends out a ring of
  capillary waves some centimetres across that tilts the surface and so
  changes how much of the (colder) sky the water mirrors. At this camera's
  resolution a ring is at most 1.7 px in radius on the crop's nearest water
  and far ones average out inside a pixel, but grazing water mirrors more
  (:func:`~thermalsynth_torch.backgrounds.procedural.water.fresnel_reflectance`),
  so each tilt shows more there. The impacts come and go over a ring's
  life (:data:`RING_LIFE_S`): a speckle that changes a little from one 25 FPS
  frame to the next and is new at 1 FPS, on the water only. It is the
  kind of change between frames that is not a fall.

Distances come from the scene's geometry (:func:`scene_distance_m`: the
quay top, the sloped wall and the water surface seen through the camera;
rays that meet none end at the far shore, :data:`FAR_SHORE_M`), the people's
from their centre of mass. What is left out, and why: rain's own extinction
at 8-14 um (a few per cent over the 36-250 m to the crop's water), drops falling past
the lens, wet surfaces cooling towards the wet-bulb temperature (the quay's
level is the background's business) and the near occluders' own distance (they
are given :data:`NEAR_OCCLUDER_M`). Not calibrated against real misty or rainy
LTD frames: none is in ``../shared/data/ltd/``; the ranges of
:class:`~thermalsynth_torch.config.WeatherConfig` are documented guesses
(docs/backgrounds.md, "Mist and rain").
"""
from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np

from .backgrounds.procedural.water import fresnel_reflectance
from .camera import PinholeCamera
from .sensor import log_uniform

KOSCHMIEDER = 3.912
"""``-ln(0.02)``: the visible-band extinction times the meteorological visibility."""

FAR_SHORE_M = 500.0
"""Where a ray that meets no quay or water ends, metres (the Limfjord at Aalborg is
about 500 m wide): the far shore and the sky above it."""

NEAR_OCCLUDER_M = 5.0
"""The distance given to the near occluders' pixels (pole, wires, railing), metres."""

RING_LIFE_S = 0.5
"""How long a drop's ring shows, seconds: the speckle's correlation time."""

RING_RADIUS_M = 0.06
"""A ring's typical radius over its life, metres: sets how many pixels one covers
(a few near the camera) and how many rings one far pixel averages."""

REFERENCE_INCIDENCE_DEG = 80.0
"""The incidence (from the vertical) at which ``weather.rain_levels`` is the speckle's
standard deviation for 1 mm/h; about the water 40 m out from this camera."""

WATER, QUAY, FAR = 0, 1, 2
"""Labels of :func:`scene_distance_m`'s surface map."""


@dataclasses.dataclass(frozen=True)
class WeatherParams:
    """One clip's weather, drawn by :meth:`sample`.

    ``visibility_m``: meteorological visibility of the mist, metres (None: no
    mist); ``lwir_ratio``: 8-14 um extinction over visible-band extinction;
    ``restretch``: in [0, 1], how far the automatic gain restores the frame's
    span (0: not at all, 1: fully); ``rain_mm_h``: rain rate, mm/h (None: no
    rain); ``rain_levels``: the speckle's standard deviation for 1 mm/h at
    :data:`REFERENCE_INCIDENCE_DEG`, 8-bit levels (it grows with the square
    root of the rate: the impacts' count); ``rain_seed``: the speckle's own
    generator."""

    visibility_m: float | None = None
    lwir_ratio: float = 1.0
    restretch: float = 0.0
    rain_mm_h: float | None = None
    rain_levels: float = 0.0
    rain_seed: int = 0

    @classmethod
    def sample(cls, rng: np.random.Generator, cfg) -> WeatherParams:
        """Draw from ``cfg`` (:class:`~thermalsynth_torch.config.WeatherConfig`):
        mist in ``mist_probability`` of the clips (visibility log-uniform), rain
        in ``rain_probability`` (rate log-uniform), independently. Every draw is
        made whichever of them happens (a one-value range draws nothing), so
        neither moves the other's draws."""
        mist = bool(rng.uniform() < cfg.mist_probability)
        vis = log_uniform(rng, cfg.mist_visibility_m)
        ratio = float(rng.uniform(*cfg.mist_lwir_ratio))
        restretch = float(rng.uniform(*cfg.mist_restretch))
        rain = bool(rng.uniform() < cfg.rain_probability)
        rate = log_uniform(rng, cfg.rain_rate_mm_h)
        levels = float(rng.uniform(*cfg.rain_levels))
        seed = int(rng.integers(2**63))
        return cls(vis if mist else None, ratio, restretch, rate if rain else None, levels, seed)

    @property
    def active(self) -> bool:
        return self.visibility_m is not None or self.rain_mm_h is not None

    @property
    def extinction_per_m(self) -> float:
        """``beta``, 1/m, in the camera's band (0 without mist)."""
        return 0.0 if self.visibility_m is None else KOSCHMIEDER / self.visibility_m * self.lwir_ratio

    def as_dict(self) -> dict[str, float]:
        """For the sample's meta: NaN for the mist's fields without mist (its
        extinction 0) and for the rain's without rain."""
        nan = math.nan
        return {"mist_visibility_m": nan if self.visibility_m is None else self.visibility_m,
                "mist_extinction_per_m": self.extinction_per_m,
                "mist_restretch": nan if self.visibility_m is None else self.restretch,
                "rain_mm_h": nan if self.rain_mm_h is None else self.rain_mm_h,
                "rain_levels": nan if self.rain_mm_h is None else self.rain_levels}


# --------------------------------------------------------------------------- geometry


@dataclasses.dataclass(frozen=True)
class SceneDistances:
    """Per pixel of the frame (H, W): ``distance_m`` float32, metres along the
    ray to the surface it shows; ``surface`` uint8 (:data:`WATER`, :data:`QUAY`,
    :data:`FAR`); ``cos_incidence`` float32, the ray's cosine to the vertical
    (where it meets the water; 1 elsewhere); ``rain_amplitude`` and
    ``ring_px``: :func:`rain_amplitude` of these for the camera's focal
    length (static, so made once with the rest)."""

    distance_m: np.ndarray
    surface: np.ndarray
    cos_incidence: np.ndarray
    rain_amplitude: np.ndarray
    ring_px: np.ndarray


def scene_distance_m(camera: PinholeCamera, frame_size: tuple[int, int], drop_m: float, batter_m: float,
                     occlusion: np.ndarray | None = None, far_m: float = FAR_SHORE_M) -> SceneDistances:
    """Where each pixel's ray (through its centre) first meets the scene of
    :mod:`~thermalsynth_torch.scene`: the quay top (Z = 0, X >= 0), the wall
    sloping from the edge (X = 0, Z = 0) to its foot (X = -``batter_m``, Z =
    -``drop_m``) or the water (Z = -``drop_m``, X <= -``batter_m``); at most
    ``far_m`` metres. Pixels of ``occlusion`` (bool (H, W)) are
    :data:`NEAR_OCCLUDER_M` away."""
    h, w = frame_size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(camera.K).T @ camera.R  # R^T K^-1 p, row form
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    c = camera.center
    dx, dz = rays[..., 0], rays[..., 2]
    inf = np.full((h, w), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_top = np.where(dz < 0, -c[2] / dz, np.inf)
        s_top = np.where((s_top > 0) & (c[0] + s_top * dx >= 0.0), s_top, inf)
        s_water = np.where(dz < 0, (-drop_m - c[2]) / dz, np.inf)
        s_water = np.where((s_water > 0) & (c[0] + s_water * dx <= -batter_m), s_water, inf)
        # the wall's plane: X = (batter / drop) Z for Z in [-drop, 0]
        k = batter_m / drop_m
        den = dx - k * dz
        s_wall = np.where(np.abs(den) > 1e-12, -(c[0] - k * c[2]) / den, np.inf)
        z_wall = c[2] + s_wall * dz
        s_wall = np.where((s_wall > 0) & (z_wall >= -drop_m) & (z_wall <= 0.0), s_wall, inf)
    s = np.minimum(np.minimum(s_top, s_wall), s_water)
    surface = np.where(s == s_water, WATER, QUAY).astype(np.uint8)
    surface[~np.isfinite(s) | (s > far_m)] = FAR
    dist = np.minimum(s, far_m)
    cos_i = np.where(surface == WATER, np.abs(dz), 1.0)
    if occlusion is not None:
        dist = np.where(occlusion, min(NEAR_OCCLUDER_M, far_m), dist)
        surface = np.where(occlusion, QUAY, surface).astype(np.uint8)  # the pole and wires are not water
    dist, cos_i = dist.astype(np.float32), cos_i.astype(np.float32)
    amp, ring_px = rain_amplitude(dist, surface, cos_i, camera.focal_px)
    return SceneDistances(dist, surface, cos_i, amp, ring_px)


# --------------------------------------------------------------------------- kernels


def mist_transmittance(distance_m: np.ndarray, extinction_per_m: float) -> np.ndarray:
    """Koschmieder's transmittance ``exp(-beta d)`` in (0, 1], float32, for
    distances in metres and ``beta`` in 1/m (>= 0)."""
    if not (extinction_per_m >= 0.0 and math.isfinite(extinction_per_m)):
        raise ValueError(f"extinction_per_m must be a finite number >= 0, got {extinction_per_m!r}")
    return np.exp(-np.float32(extinction_per_m) * np.asarray(distance_m, np.float32))


STATS_STRIDE = 3
"""The median and the span of :func:`apply_mist` are read on every third pixel of
every third row: the camera's gain statistics, not exact order statistics."""


def _span(frame: np.ndarray) -> float:
    lo, hi = np.percentile(frame[::STATS_STRIDE, ::STATS_STRIDE], (1.0, 99.0))
    return float(hi - lo)


def apply_mist(frames: np.ndarray, transmittance: np.ndarray, restretch: float,
               reference: np.ndarray | None = None) -> np.ndarray:
    """``frames`` (T, H, W) 8-bit levels seen through mist of per-pixel
    ``transmittance`` ((H, W) or (T, H, W), in (0, 1]): each frame becomes
    ``m + (f - m) tau`` about its median ``m`` (the air's level), then the
    automatic gain stretches it about ``m`` by ``(span before / span after) ** restretch``
    (span: 1st to 99th percentile; both read on :data:`STATS_STRIDE` of
    ``reference`` (T, H, W), default ``frames``, and its span after the mist
    on ``reference`` through the same mist; ``restretch`` in [0, 1]).
    float32, clipped to [0, 255]."""
    if not 0.0 <= restretch <= 1.0:
        raise ValueError(f"restretch must be in [0, 1], got {restretch!r}")
    f = np.asarray(frames, np.float32)
    tau = np.broadcast_to(np.asarray(transmittance, np.float32), f.shape)
    out = np.empty_like(f)
    ref = f if reference is None else np.asarray(reference, np.float32)
    for i in range(len(f)):
        m = np.float32(np.median(ref[i][::STATS_STRIDE, ::STATS_STRIDE]))
        g = np.subtract(f[i], m, out=out[i])
        g *= tau[i]
        if restretch > 0.0:
            after = _span((ref[i] - m) * tau[i])
            if after > 1e-6:
                g *= np.float32((_span(ref[i]) / after) ** restretch)
        g += m
    return np.clip(out, 0.0, 255.0, out=out)


def ring_sensitivity(cos_incidence: np.ndarray) -> np.ndarray:
    """How much a small tilt of the water changes its mirrored share at these
    incidence cosines, relative to :data:`REFERENCE_INCIDENCE_DEG`: the slope of
    the Fresnel reflectance over the incidence angle, float32, >= 0."""
    th = np.arccos(np.clip(np.asarray(cos_incidence, np.float64), 0.0, 1.0))
    d = 1e-3

    def slope(t: np.ndarray) -> np.ndarray:
        return np.abs(fresnel_reflectance(np.cos(np.clip(t + d, 0, math.pi / 2)))
                      - fresnel_reflectance(np.cos(np.clip(t - d, 0, math.pi / 2)))) / (2 * d)

    return (slope(th) / slope(np.array(math.radians(REFERENCE_INCIDENCE_DEG)))).astype(np.float32)


def rain_amplitude(distance_m: np.ndarray, surface: np.ndarray, cos_incidence: np.ndarray,
                   focal_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel (H, W) of a :func:`scene_distance_m` map: the speckle's
    standard deviation per ``rain_levels`` per sqrt(mm/h) (0 off the water),
    and a ring's radius in pixels. A pixel whose water footprint
    (``d^2 / (f^2 cos i)`` m^2) holds many rings averages them (the standard
    deviation falls with the square root of their number); one smaller than a
    ring shows it whole. Both float32."""
    d = np.maximum(np.asarray(distance_m, np.float64), 1e-3)
    cos_i = np.maximum(np.asarray(cos_incidence, np.float64), 1e-3)
    footprint = d * d / (focal_px * focal_px * cos_i)
    averaging = np.minimum(1.0, np.sqrt(math.pi * RING_RADIUS_M**2 / footprint))
    amp = np.where(surface == WATER, ring_sensitivity(cos_i) * averaging, 0.0)
    return amp.astype(np.float32), (RING_RADIUS_M * focal_px / d).astype(np.float32)


def rain_speckle(rng: np.random.Generator, n_frames: int, dt_s: float, amplitude: np.ndarray,
                 ring_px: np.ndarray, rate_mm_h: float, levels: float) -> np.ndarray:
    """The rain's speckle on the water, (T, H, W) float32 8-bit levels (zero
    where ``amplitude`` is): white noise that carries over from frame to frame
    by ``exp(-dt / RING_LIFE_S)`` (an AR(1) process: new at 1 FPS, 92 % the
    same at 25 FPS), blurred to the ring size (0.6 px where rings are under a
    pixel, 2 px where they span several; blended between by ``ring_px``),
    each blur scaled to unit standard deviation, times ``amplitude *
    levels * sqrt(rate_mm_h)``."""
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
    rows = np.flatnonzero(amplitude.any(axis=1))
    cols = np.flatnonzero(amplitude.any(axis=0))
    out = np.zeros((n_frames,) + amplitude.shape, np.float32)
    if len(rows) == 0 or rate_mm_h <= 0 or levels <= 0:
        return out
    sl = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    amp = amplitude[sl] * np.float32(levels * math.sqrt(rate_mm_h))
    near = np.clip((ring_px[sl] - 1.0) / 2.0, 0.0, 1.0)  # 0 at rings of 1 px or less, 1 at 3 px and more
    s_fine, s_coarse, corr = _blur_statistics()
    # the blend of two correlated unit fields: back to unit standard deviation
    norm = 1.0 / np.sqrt((1.0 - near) ** 2 + near**2 + 2.0 * near * (1.0 - near) * corr)
    amp = amp * norm.astype(np.float32)
    rho = math.exp(-dt_s / RING_LIFE_S)
    white = None
    for t in range(n_frames):
        new = rng.standard_normal(amp.shape, dtype=np.float32)
        white = new if white is None else white * np.float32(rho) + new * np.float32(math.sqrt(1.0 - rho * rho))
        fine = cv2.GaussianBlur(white, (0, 0), FINE_SIGMA_PX) * np.float32(1.0 / s_fine)
        coarse = cv2.GaussianBlur(white, (0, 0), COARSE_SIGMA_PX) * np.float32(1.0 / s_coarse)
        out[t][sl] = amp * (fine + near * (coarse - fine))
    return out


FINE_SIGMA_PX, COARSE_SIGMA_PX = 0.6, 2.0
"""The speckle's blurs where rings are under a pixel and where they span three or more."""


@functools.lru_cache(maxsize=1)
def _blur_statistics() -> tuple[float, float, float]:
    """The standard deviations of unit white noise after OpenCV's two blurs (its own
    kernels: the continuous formula is 5 % off at 0.6 px) and the correlation of the two."""
    imp = np.zeros((41, 41), np.float32)
    imp[20, 20] = 1.0
    a = cv2.GaussianBlur(imp, (0, 0), FINE_SIGMA_PX).astype(np.float64)
    b = cv2.GaussianBlur(imp, (0, 0), COARSE_SIGMA_PX).astype(np.float64)
    sa, sb = math.sqrt(float((a * a).sum())), math.sqrt(float((b * b).sum()))
    return sa, sb, float((a * b).sum()) / (sa * sb)


def apply_weather(frames: np.ndarray, params: WeatherParams, geom: SceneDistances, dt_s: float,
                  people_mask: np.ndarray | None = None, people_distance_m: np.ndarray | None = None,
                  reference: np.ndarray | None = None) -> np.ndarray:
    """``frames`` (T, H, W) 8-bit levels under ``params``: the rain's speckle
    on the water where no person covers it, then the mist over everything.
    ``people_mask`` (T, H, W) in [0, 1] and ``people_distance_m``, metres,
    (T,) (one person) or (T, H, W) (each person's pixels their own distance):
    the people's pixels are that far, not as far as the scene behind them.
    ``reference`` (T, H, W): the frames the camera's gain statistics are read
    on (the background without the people and objects, so that a person
    walking in does not move the whole frame; default ``frames``). float32 in
    [0, 255]; ``frames`` itself when ``params`` holds neither."""
    if not params.active:
        return frames
    out = np.asarray(frames, np.float32)
    t = out.shape[0]
    if params.rain_mm_h is not None:
        speckle = rain_speckle(np.random.default_rng(params.rain_seed), t, dt_s, geom.rain_amplitude, geom.ring_px,
                               params.rain_mm_h, params.rain_levels)
        if people_mask is not None:
            speckle *= 1.0 - np.asarray(people_mask, np.float32)
        out = np.clip(out + speckle, 0.0, 255.0)
    if params.visibility_m is not None:
        tau = mist_transmittance(geom.distance_m, params.extinction_per_m)
        if people_mask is not None and people_distance_m is not None and np.any(people_mask):
            pm = np.asarray(people_mask, np.float32)
            pd = np.asarray(people_distance_m, np.float32)
            nz = np.flatnonzero(pm.any(axis=(0, 1)))
            rows = np.flatnonzero(pm.any(axis=(0, 2)))
            sl = (slice(rows[0], rows[-1] + 1), slice(nz[0], nz[-1] + 1))
            tau = np.repeat(tau[None], len(pm), axis=0)
            for k in range(len(pm)):
                d_k = pd[k][sl] if pd.ndim == 3 else pd[k]
                near = mist_transmittance(np.minimum(geom.distance_m[sl], np.nan_to_num(d_k, nan=np.inf)),
                                          params.extinction_per_m)
                tau[k][sl] += (near - tau[k][sl]) * pm[k][sl]
        out = apply_mist(out, tau, params.restretch, reference)
    return out
