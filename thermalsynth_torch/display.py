"""How warm a person looks against the scene: the camera's automatic-gain
display, clothing insulation, cold mannequins and wet cooling.

The paper's Eq. 4 maps a body's absolute radiant exitance to 8-bit levels with
one gain and level for every scene (``shader.display: paper``), and Eq. 5
screen-composites it, so a person is always brighter than what is behind it.
A thermal camera does not work that way: its automatic gain maps the *scene's*
temperature span onto the 8 bits, so what a person looks like depends on how
much warmer it is than its surroundings, and a mannequin at air temperature
is about as bright as the quay. ``shader.display: agc`` models that:

    level = m + L + G c (eps sigma T^4 + (1 - eps) sigma T_air^4 - sigma T_air^4)

with ``m`` the median level of the background frame (the camera's gain puts
most of the scene, which is at about air temperature, there), ``G`` and ``L``
the shader's gain (8-bit levels per W m^-2 of radiance *above the scene's*)
and level offset (8-bit levels), ``c`` the gain factor of the conditions
(:func:`agc_gain_factor`: a warm or sunny scene spans more kelvin, so each
kelvin gets fewer levels) and the reflected term the surroundings at air
temperature. The result is composited *over* the background (it may be
darker), not screened.

Surface temperatures (``people.preset: insulated``) follow the conditions
(:class:`ThermalConditions`): clothing between the skin and the air through
its insulation (:func:`clothing_surface_k`, clo drawn per clip, warmer
clothing on colder days), bare skin coupled to the air
(:data:`EXPOSED_SKIN_COUPLING`), mannequins at air temperature within a few
kelvin, and everything that went into the water cooling towards the water
temperature (:func:`wet_cooling_k`).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
from torch import Tensor

from .backgrounds.base import BackgroundClip
from .shader import STEFAN_BOLTZMANN, T_REF_K

KELVIN = 273.15
"""0 degrees Celsius in kelvin."""

LTD_AIR_RANGE_C = (-13.0, 30.0)
"""Air temperatures of the LTD recordings (about eight months, 2020-2021), degrees C:
the prior of a clip whose air temperature and date are unknown."""

MONTHLY_AIR_C = (0.5, 0.5, 2.5, 6.5, 11.0, 14.5, 16.5, 16.5, 13.5, 9.5, 5.5, 2.5)
"""Mean air temperature per month (January first) of the harbour's climate
(Aalborg, Denmark, 1991-2020 normals, rounded), degrees C: the prior's centre
when only the date is known (e.g. from an LTD file name)."""

MONTHLY_AIR_STD_C = 4.5
"""Spread of a day's air temperature about the month's mean, degrees C."""

WATER_LAG = (4.0, 0.6)
"""Harbour water temperature from the air when the source does not know it:
``water = 4 + 0.6 (air - 4)`` degrees C (a shallow harbour follows the air
with a damped swing), plus :data:`WATER_STD_C`, clipped to
:data:`WATER_RANGE_C`."""
WATER_STD_C = 2.0
WATER_RANGE_C = (0.5, 22.0)

SKIN_UNDER_CLOTHING_K = 306.0
"""Skin under clothing, kelvin (32.9 C; the inner side of the clothing's insulation): the
default of :func:`clothing_surface_k`; the generator passes ``people.skin_temperature_k``."""

EXPOSED_SKIN_COUPLING = (0.70, 0.85)
"""Bare skin (face, hands): ``T = air + k (skin - air)``, ``k`` uniform in this
range, so a face is about 25 C at 0 C air and 31 C at 25 C air."""

SURFACE_CONDUCTANCE_W_M2K = 9.0
"""Convective plus radiative heat transfer from a clothing surface to the air,
W m^-2 K^-1 (still to light air)."""

CLO_M2K_W = 0.155
"""One clo of clothing insulation, m^2 K W^-1."""

AGC_REFERENCE_AIR_C = 5.0
"""At or below this air temperature, without sun, the gain factor is 1: the
reference scene of the calibration (a cold LTD winter day)."""
AGC_WARM_PER_K = 0.03
"""Each kelvin of air above :data:`AGC_REFERENCE_AIR_C` widens the scene's span by 3 %."""
AGC_SUN = 0.3
"""A scene at full sun (noon) spans 30 % more: sun-warmed asphalt and walls."""


@dataclasses.dataclass(frozen=True)
class ThermalConditions:
    """The thermal conditions of one clip.

    ``air_c`` and ``water_c`` in degrees C, ``hour`` of day in [0, 24) or
    None when unknown; ``known`` names what came from the background source
    (the rest was drawn from the priors).
    """

    air_c: float
    water_c: float
    hour: float | None
    known: tuple[str, ...] = ()

    @classmethod
    def of_clip(cls, clip: BackgroundClip, rng: np.random.Generator) -> ThermalConditions:
        """The conditions of ``clip``: what its source knows (LTD ``metadata.csv``,
        the procedural conditions, a date in the file name), the rest drawn
        from ``rng``: the air from the month's climate when the date is known
        (:data:`MONTHLY_AIR_C`), else uniform over :data:`LTD_AIR_RANGE_C`; the
        water from the air (:data:`WATER_LAG`). Two draws always (air, water),
        whether used or not, so that what a source knows does not shift the
        clip's later draws."""
        u_air, z_water = float(rng.uniform()), float(rng.standard_normal())
        known = []
        if clip.air_temperature_c is not None and math.isfinite(clip.air_temperature_c):
            air = float(clip.air_temperature_c)
            known.append("air")
        elif clip.timestamp is not None:
            mean = MONTHLY_AIR_C[clip.timestamp.month - 1]
            # Inverse normal CDF of u_air, clipped to the LTD range.
            z = math.sqrt(2.0) * _erfinv(2.0 * min(max(u_air, 1e-9), 1.0 - 1e-9) - 1.0)
            air = float(np.clip(mean + MONTHLY_AIR_STD_C * z, *LTD_AIR_RANGE_C))
            known.append("date")
        else:
            air = LTD_AIR_RANGE_C[0] + u_air * (LTD_AIR_RANGE_C[1] - LTD_AIR_RANGE_C[0])
        water_known = getattr(clip, "water_temperature_c", None)
        if water_known is not None and math.isfinite(water_known):
            water = float(water_known)
            known.append("water")
        else:
            water = float(np.clip(WATER_LAG[0] + WATER_LAG[1] * (air - WATER_LAG[0]) + WATER_STD_C * z_water,
                                  *WATER_RANGE_C))
        return cls(air, water, clip.hour, tuple(known))

    @property
    def air_k(self) -> float:
        return self.air_c + KELVIN

    @property
    def water_k(self) -> float:
        return self.water_c + KELVIN


def _erfinv(y: float) -> float:
    """Inverse error function for y in (-1, 1) (float64, Newton on math.erf; exact to ~1e-12)."""
    x = 0.0
    for _ in range(60):
        err = math.erf(x) - y
        if abs(err) < 1e-13:
            break
        x -= err / (2.0 / math.sqrt(math.pi) * math.exp(-x * x))
    return x


def sun_factor(hour: float | None) -> float:
    """How high the sun stands at ``hour`` (0 at night, 1 at noon; 0 when unknown):
    ``max(0, sin(pi (hour - 6) / 12))``."""
    if hour is None:
        return 0.0
    return max(0.0, math.sin(math.pi * (float(hour) - 6.0) / 12.0))


def agc_gain_factor(cond: ThermalConditions) -> float:
    """The gain factor ``c`` in (0, 1] of the conditions: 1 for a cold scene
    without sun (the calibration's reference), smaller when the scene's span
    widens with warm air (:data:`AGC_WARM_PER_K`) and sun (:data:`AGC_SUN`)."""
    return 1.0 / (1.0 + AGC_WARM_PER_K * max(cond.air_c - AGC_REFERENCE_AIR_C, 0.0)
                  + AGC_SUN * sun_factor(cond.hour))


def clothing_surface_k(air_k: float | np.ndarray, clo: float | np.ndarray,
                       skin_k: float = SKIN_UNDER_CLOTHING_K) -> float | np.ndarray:
    """Steady clothing surface temperature, kelvin: the heat through the
    insulation (``clo`` clo, >= 0) equals the heat to the air,
    ``(skin - T) / (clo * 0.155) = h (T - air)``, so
    ``T = air + (skin - air) / (1 + h * 0.155 * clo)``; 0 clo is bare skin."""
    return air_k + (skin_k - air_k) / (1.0 + SURFACE_CONDUCTANCE_W_M2K * CLO_M2K_W * np.asarray(clo))


def clothing_clo_range(air_c: float, cold: tuple[float, float], warm: tuple[float, float]) -> tuple[float, float]:
    """The clo range of the day: ``cold`` at -10 C and below, ``warm`` at 25 C and
    above, linear in between."""
    w = float(np.clip((air_c + 10.0) / 35.0, 0.0, 1.0))
    return (cold[0] + w * (warm[0] - cold[0]), cold[1] + w * (warm[1] - cold[1]))


def wet_cooling_k(dry_k: np.ndarray | float, water_k: float, t_wet_s: np.ndarray | float, tau_s: float,
                  residual: float) -> np.ndarray:
    """Surface temperature, kelvin, ``t_wet_s`` seconds after going into water at
    ``water_k``: ``water + (dry - water) (r + (1 - r) exp(-t / tau))`` for
    ``t >= 0`` (the water film cools the surface with time constant ``tau_s``
    towards a floor a fraction ``r = residual`` of the way back to the dry
    temperature, the body still heating it from inside); ``dry_k`` for ``t < 0``."""
    t = np.asarray(t_wet_s, dtype=np.float64)
    k = residual + (1.0 - residual) * np.exp(-np.maximum(t, 0.0) / tau_s)
    return np.where(t >= 0.0, water_k + (np.asarray(dry_k, np.float64) - water_k) * k, dry_k)


def scene_relative_levels(emissivity: Tensor, temperature_k: Tensor, air_k: float, gain: float, level: float,
                          base_level: float) -> Tensor:
    """The ``agc`` display: 8-bit levels in [0, 255] of surfaces of
    ``emissivity`` (in [0, 1]) at ``temperature_k`` (kelvin) in a scene at
    ``air_k`` whose ambient shows at ``base_level``:
    ``base + level + gain (eps sigma T^4 + (1 - eps) sigma T_air^4 - sigma T_air^4)``.

    Monotone in the temperature for ``gain >= 0``; computed in float32 (float64
    for float64 input) in the scaled form ``sigma T_ref^4 (T / T_ref)^4`` with
    the temperature capped at 2 T_ref (601 K, far past saturation for any gain
    over 0.02), so every dtype stays finite; the result has the dtype of
    ``temperature_k``.
    """
    out_dtype = temperature_k.dtype
    work = torch.float64 if out_dtype == torch.float64 else torch.float32
    u = (temperature_k.to(work) / T_REF_K).clamp(0.0, 2.0)
    ua = min(max(air_k / T_REF_K, 0.0), 2.0)
    eps = emissivity.to(work)
    k = STEFAN_BOLTZMANN * T_REF_K**4
    delta = k * (eps * (u * u) * (u * u) + (1.0 - eps) * ua**4 - ua**4)
    return (base_level + level + gain * delta).clamp(0.0, 255.0).to(out_dtype)


@dataclasses.dataclass(frozen=True)
class Appearance:
    """One clip's thermal appearance of its person (``people.preset: insulated``),
    every draw made by :meth:`sample`.

    ``mannequin``: a cold body at ``mannequin_k`` (air temperature plus a few
    kelvin) with one emissivity ``mannequin_emissivity``; otherwise a person:
    clothing of ``clo`` clo at ``clothing_k`` with ``clothing_emissivity``,
    bare skin at ``skin_k``. ``wet_tau_s`` and ``wet_residual`` govern the
    cooling after the body enters the water (:func:`wet_cooling_k`).
    """

    mannequin: bool
    clo: float
    clothing_k: float
    clothing_emissivity: float
    skin_k: float
    skin_emissivity: float
    mannequin_k: float
    mannequin_emissivity: float
    wet_tau_s: float
    wet_residual: float

    @classmethod
    def sample(cls, rng: np.random.Generator, people, cond: ThermalConditions, mannequin: bool) -> Appearance:
        """Draw the appearance (``people``: a :class:`~thermalsynth_torch.config.PeopleConfig`).
        Always the same seven draws, so a mannequin and a person leave the
        sample's later draws alike."""
        lo, hi = clothing_clo_range(cond.air_c, people.clothing_clo_cold, people.clothing_clo_warm)
        clo = float(rng.uniform(lo, hi))
        cloth_e = float(rng.uniform(*people.clothing_emissivity))
        coupling = float(rng.uniform(*EXPOSED_SKIN_COUPLING))
        man_k = cond.air_k + float(rng.uniform(*people.mannequin_offset_k))
        man_e = float(rng.uniform(*people.mannequin_emissivity))
        tau = float(rng.uniform(*people.wet_time_constant_s))
        # a mannequin has no warmth of its own to keep a wet surface above the water's
        resid = 0.0 if mannequin else float(rng.uniform(*people.wet_residual))
        skin_core = float(people.skin_temperature_k)
        return cls(mannequin, clo, float(clothing_surface_k(cond.air_k, clo, skin_core)), cloth_e,
                   cond.air_k + coupling * (skin_core - cond.air_k), float(people.skin_emissivity), man_k, man_e,
                   tau, resid)

    def maps(self, part: np.ndarray, skin_ids: list[int], cond: ThermalConditions,
             t_wet_s: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel emissivity and temperature (kelvin), float32 ``(T, H, W)``,
        from the rendered part ids ``part`` (T, H, W) (-1 off the body);
        ``t_wet_s`` (T,) seconds since the body's centre of mass entered the
        water per frame (negative before; None: never)."""
        if self.mannequin:
            eps = np.full(part.shape, self.mannequin_emissivity, np.float32)
            temp = np.full(part.shape, self.mannequin_k, np.float64)
        else:
            skin = np.isin(part, skin_ids)
            eps = np.where(skin, self.skin_emissivity, self.clothing_emissivity).astype(np.float32)
            temp = np.where(skin, self.skin_k, self.clothing_k).astype(np.float64)
        if t_wet_s is not None:
            t = np.asarray(t_wet_s, np.float64).reshape(-1, *([1] * (part.ndim - 1)))
            temp = wet_cooling_k(temp, cond.water_k, t, self.wet_tau_s, self.wet_residual)
        return eps, temp.astype(np.float32)

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in dataclasses.asdict(self).items()}


__all__ = ["AGC_REFERENCE_AIR_C", "AGC_SUN", "AGC_WARM_PER_K", "Appearance", "CLO_M2K_W", "EXPOSED_SKIN_COUPLING",
           "KELVIN", "LTD_AIR_RANGE_C", "MONTHLY_AIR_C", "SKIN_UNDER_CLOTHING_K", "ThermalConditions",
           "agc_gain_factor", "clothing_clo_range", "clothing_surface_k", "scene_relative_levels", "sun_factor",
           "wet_cooling_k"]
