"""What one clip's weather and time look like: the generator ranges
(:class:`ProceduralParams`), the sampled date, time and temperatures
(:class:`HarbourConditions`, :func:`sample_conditions`) and the per-clip
8-bit levels they imply (:class:`Look`, :func:`sample_look`).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import math

import numpy as np

__all__ = ["ProceduralParams", "HarbourConditions", "sample_conditions", "Look", "sample_look", "MeasuredLook",
           "MirrorLook",
           "LOOKS"]

_LTD_START = _dt.datetime(2020, 5, 14)  # first LTD recording day
LOOKS = ("v1", "measured")
_LTD_DAYS = 352  # the LTD release spans about 8 months; sample any day of it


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
        look: ``"v1"`` (the generator as tuned by eye on four frames; the
            paper presets use it) or ``"measured"`` (ranges widened to cover
            the measured real range, docs/backgrounds.md: dark and bright
            water, cold-sky reflection gradient, sparse point glints, finer
            wave texture, per-frame glint flicker). ``"v1"`` draws exactly the
            numbers it always drew; ``"measured"`` takes extra draws only
            after all of v1's.
        scene_reflection: range of the strength of the mirrored far scene on
            the water (0 = none, 1 = the Fresnel reflectance of water at 10 um
            at each pixel's viewing angle; :class:`MirrorLook`). ``(0, 0)``
            (the default) draws nothing and leaves every clip as before.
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
    look: str = "v1"
    scene_reflection: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.look not in LOOKS:
            raise ValueError(f"look must be one of {LOOKS}, got {self.look!r}")
        lo, hi = self.scene_reflection
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi <= 2.0):
            raise ValueError(f"scene_reflection must be [lo, hi] with 0 <= lo <= hi <= 2, got {self.scene_reflection}")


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
class Look:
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


def sample_look(rng: np.random.Generator, prm: ProceduralParams, c: HarbourConditions) -> Look:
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
    return Look(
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


@dataclasses.dataclass(frozen=True)
class MeasuredLook:
    """Extra per-clip draws of ``ProceduralParams.look == "measured"``, taken
    after every draw of ``"v1"`` so that v1 clips stay bit-identical.

    Why (docs/backgrounds.md, "What makes the detector fire"): the real
    winter day and evening water has more pixel-scale chop (crop power at
    0.25..0.5 cycles/px up to 23 dB, 90th-percentile 8x8 local contrast up to
    35 levels) than v1 draws (p90 21 dB, 28 levels), and its glints are small
    specks (1.6..5 px per component, up to 33 per 1000 water px) where v1's
    contour glints join into long lines (median 5.8 px, p90 79 px). Such
    texture moving rigidly with a 0.5 px camera shake is what fires the
    quick detector.

    Attributes:
        wave_gain: multiplier of the resolved wave texture (0.8..1.4).
        chop_gain: multiplier of the pixel-scale chop (1..3.5).
        glint_break: chop level (stds) above which contour glints are kept,
            breaking the contours into short dashes (0.2..1.2).
        speck_z: threshold (stds of the AR(1) ripple field) above which a
            pixel is a point glint; 5..0.5 % of the water pixels (1.64..2.58).
        speck_amp: brightness of the point glints, levels (15..70), scaled
            down on calm water (few facets).
        far_boost: extra fraction (0..0.8) of v1's near-to-far water level
            change: the real frames' large-scale crop power (0.01..0.03
            cycles/px, 41.6..51.9 dB) reaches above v1's p90 (48.6 dB).
    """

    wave_gain: float
    chop_gain: float
    glint_break: float
    speck_z: float
    speck_amp: float
    far_boost: float

    @classmethod
    def sample(cls, rng: np.random.Generator, look: Look) -> MeasuredLook:
        calm = min(1.0, look.water_tex / 8.0)  # calm water: few facets, few glints
        return cls(
            wave_gain=_u(rng, (0.8, 1.4)),
            chop_gain=_u(rng, (1.0, 3.5)),
            glint_break=_u(rng, (0.2, 1.2)),
            speck_z=_u(rng, (1.64, 2.58)),
            speck_amp=_u(rng, (15.0, 70.0)) * calm,
            far_boost=_u(rng, (0.0, 0.8)),
        )


@dataclasses.dataclass(frozen=True)
class MirrorLook:
    """Per-clip draws of the mirrored far scene (``ProceduralParams.scene_reflection``),
    taken after every other draw of the clip so that clips without it stay
    bit-identical.

    Why (docs/backgrounds.md, "The mirrored far scene"): water at 10 um
    reflects 20 % of the scene at the near edge of the crop (77 degrees from
    the normal) and 70 % at its far edge (87 degrees), so the far water of the
    real frames shows the buildings across the harbour broken into horizontal
    bright dashes by the waves; without it a detector trained on procedural
    water has never seen bright static structure on dark water that is not a
    body.

    Attributes:
        strength: multiplier of the Fresnel reflectance (``scene_reflection`` range).
        disp_px: rows the reflected ray moves per unit along-view facet slope,
            px: a facet tilted by ``d`` radians turns the ray by ``2 d``, about
            ``2 f d`` rows (``f`` ~ 1000 px): log-uniform 0.5..16 px, a
            harbour from mirror-calm (the sharp far bands of the real winter
            frames) to choppy. It is drawn apart from the water texture: the
            far water's slopes, which set it, are not the near chop the texture
            std describes.
        disp_x_px: the same across the view, columns: 0.3..1 of ``disp_px``.
        blur_px: ``(x, y)`` blur of the mirrored scene, px (the facets a pixel
            averages over): 1..6 across, 0.5..4 along.
    """

    strength: float
    disp_px: float
    disp_x_px: float
    blur_px: tuple[float, float]

    @classmethod
    def sample(cls, rng: np.random.Generator, prm: ProceduralParams, look: Look) -> MirrorLook:
        disp = math.exp(_u(rng, (math.log(0.5), math.log(16.0))))
        return cls(
            strength=_u(rng, prm.scene_reflection),
            disp_px=disp,
            disp_x_px=disp * _u(rng, (0.3, 1.0)),
            blur_px=(_u(rng, (1.0, 6.0)), _u(rng, (0.5, 4.0))),
        )
