"""Stefan-Boltzmann thermal shader (paper section 3.3, Eq. 1-4).

Pipeline per pixel::

    L     = 0.2126 R + 0.7152 G + 0.0722 B                   (Eq. 2, albedo in [0, 1])
    eps_c = (1 - L) * 0.15 + 0.84                             (Eq. 3)
    eps   = f * eps_c + (1 - f) * eps_m   (f = 0.31 on the colour side by default)
    j*    = eps * sigma * T^4                                 (Eq. 1, W m^-2)
    p     = j* * G + L_level                                  (Eq. 4, 8-bit levels)

The paper says only that the two emissivities are "blended using a blend
factor of 0.31"; we give the factor to the colour emissivity by default, which
keeps the material value dominant (Table 1) and reproduces the worked example
p = 41.17 for a white albedo, eps_m = 0.95, T = 300.5 K. ``blend_factor_on =
"material"`` gives the other reading.

Emissivity and temperature may be per-pixel maps (part-based shading, the
paper's own future work); scalars broadcast. The display saturates: ``p`` is
clamped to [0, 255].

Numerics: sigma T^4 is 4.6e2 W m^-2 at 300 K but T^4 alone is 8e9, far past
float16's 65504. We evaluate it as ``(G sigma T_ref^4) * eps * (T / T_ref)^4``
with ``T_ref = 300.5 K``, so that the quantity raised to the fourth power is
about 1 for bodies near room temperature, and we cap T / T_ref where the output
saturates anyway, so that no dtype can overflow. Every dtype stays finite. 16-bit inputs
are computed in float32 by default and rounded once (``DTYPE_TOLERANCE``);
``upcast=False`` keeps every step in the 16-bit type (``NATIVE_DTYPE_TOLERANCE``).
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from .checks import require_finite

STEFAN_BOLTZMANN = 5.6704e-8
"""Stefan-Boltzmann constant sigma, W m^-2 K^-4 (as printed in the paper)."""

LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)
"""Rec. 709 luma weights of Eq. 2 for R, G, B."""

WHITE_EMISSIVITY = 0.84
"""Average colour emissivity of a white surface (Eq. 3)."""

BLACK_WHITE_SPREAD = 0.15
"""Emissivity difference between black and white surfaces (Eq. 3)."""

PAPER_BODY_TEMPERATURE_K = 300.5
"""Body temperature of the paper (section 3.3: "an average value of 300.5"), kelvin."""

T_REF_K = PAPER_BODY_TEMPERATURE_K
"""Reference temperature of the scaled Stefan-Boltzmann evaluation, kelvin. A
numerical choice, not a physical one: any value near body temperature keeps
T / T_ref about 1; it is set equal to the paper's body temperature."""

MATERIAL_EMISSIVITY: dict[str, float] = {
    # Table 1 of the paper (values from Kane et al.).
    "human_skin": 0.95,
    "cotton": 0.95,
    "asphalt": 0.95,
    "water": 0.93,
    "snow": 0.90,
    # The single uniform value the paper finally applied to whole figures (section 5).
    "paper_uniform": 0.972,
}

DTYPE_TOLERANCE: dict[torch.dtype, float] = {
    # Max abs error of ``thermal_shade`` against float64 on the same (rounded)
    # inputs, in 8-bit levels, over the validated parameter ranges, with the
    # default ``upcast=True`` (16-bit inputs computed in float32, rounded once):
    # half an output ulp for the 16-bit types. Checked by tests/test_shader.py.
    torch.float64: 1e-9,
    torch.float32: 5e-4,
    torch.float16: 0.07,
    torch.bfloat16: 0.51,
}

NATIVE_DTYPE_TOLERANCE: dict[torch.dtype, float] = {
    # The same with ``upcast=False`` (every operation in the 16-bit type).
    # Worst at the extremes (level -255, where p = X - 255 with X up to 510);
    # at the paper's G = 0.05, L = 20 the measured worst cases are 0.63 and 4.7.
    torch.float64: 1e-9,
    torch.float32: 5e-4,
    torch.float16: 2.0,
    torch.bfloat16: 12.0,
}

_HALF_TYPES = (torch.float16, torch.bfloat16)


def material_emissivity(name: str) -> float:
    """Emissivity in [0, 1] of a named material of Table 1."""
    try:
        return MATERIAL_EMISSIVITY[name]
    except KeyError:
        raise ValueError(
            f"unknown material {name!r}; known: {', '.join(sorted(MATERIAL_EMISSIVITY))}"
        ) from None


def luminance(albedo: Tensor) -> Tensor:
    """Eq. 2. ``albedo`` ``(..., 3, H, W)`` RGB in [0, 1] -> ``(..., H, W)`` in [0, 1]."""
    if albedo.ndim < 3 or albedo.shape[-3] != 3:
        raise ValueError(f"albedo must have shape (..., 3, H, W), got {tuple(albedo.shape)}")
    w = torch.tensor(LUMINANCE_WEIGHTS, dtype=albedo.dtype, device=albedo.device)
    return (albedo * w.view(3, 1, 1)).sum(dim=-3)


def color_emissivity(lum: Tensor) -> Tensor:
    """Eq. 3: luminance in [0, 1] -> colour emissivity in [0.84, 0.99]."""
    return (1.0 - lum) * BLACK_WHITE_SPREAD + WHITE_EMISSIVITY


def blend_emissivity(eps_color: Tensor, eps_material: Tensor | float, factor: float = 0.31,
                     factor_on: str = "color") -> Tensor:
    """Blend colour and material emissivities (both in [0, 1]).

    ``factor_on="color"``: ``factor * eps_color + (1 - factor) * eps_material``;
    ``factor_on="material"``: ``factor * eps_material + (1 - factor) * eps_color``.
    """
    if factor_on == "color":
        return factor * eps_color + (1.0 - factor) * eps_material
    if factor_on == "material":
        return factor * eps_material + (1.0 - factor) * eps_color
    raise ValueError(f"factor_on must be 'color' or 'material', got {factor_on!r}")


def radiant_exitance(emissivity: Tensor | float, temperature_k: Tensor | float) -> Tensor:
    """Eq. 1, j* = eps sigma T^4 in W m^-2, evaluated in the scaled form.

    Finite for every finite temperature in float32/float64; for float16/bfloat16
    prefer :func:`thermal_shade`, which caps the value where the display saturates.
    """
    t = torch.as_tensor(temperature_k)
    u = t / T_REF_K
    return emissivity * (STEFAN_BOLTZMANN * T_REF_K**4) * (u * u) * (u * u)


def thermal_intensity(emissivity: Tensor | float, temperature_k: Tensor | float, gain: float = 0.05,
                      level: float = 20.0, dtype: torch.dtype | None = None) -> Tensor:
    """Eq. 1 and 4: pixel value ``p`` in 8-bit levels, clamped to [0, 255].

    Args:
        emissivity: in [0, 1], scalar or map broadcastable against the temperature.
        temperature_k: absolute temperature in kelvin (>= 0), scalar or map; NaN, Inf
            or a negative value raise an error naming the argument.
        gain: G, 8-bit levels per W m^-2 (>= 0).
        level: L, 8-bit levels.
        dtype: computation and output dtype; default: the tensors' dtype.
    """
    eps = torch.as_tensor(emissivity)
    t = torch.as_tensor(temperature_k)
    require_finite("shader emissivity", eps)
    require_finite("shader temperature_k", t)
    if bool((t < 0).any()):
        raise ValueError(f"shader temperature_k: {int((t < 0).sum())} values below 0 K (min "
                         f"{float(t.min()):.6g}); expected absolute temperatures in kelvin")
    if dtype is None:
        dtype = torch.promote_types(eps.dtype, t.dtype)
        if not dtype.is_floating_point:
            dtype = torch.get_default_dtype()
    device = eps.device if eps.ndim else t.device
    eps = eps.to(device=device, dtype=dtype)
    t = t.to(device=device, dtype=dtype)

    # k * eps * u^4 is the radiance term in levels, k = G sigma T_ref^4.
    k = gain * STEFAN_BOLTZMANN * T_REF_K**4
    scale = eps * k
    # u^4 beyond about ``(255 - L) / scale`` saturates the display: cap u there so
    # that u^4 never overflows. The cap is detached: gradients of a saturated
    # pixel are zero anyway, and this keeps them finite where scale -> 0.
    finfo = torch.finfo(dtype)
    u_dtype_max = (finfo.max / 4.0) ** 0.25
    with torch.no_grad():
        # 2x margin: the cap's own rounding (4x the dtype's epsilon after ^4)
        # must not pull a saturated pixel below 255.
        headroom = (2.0 * (255.0 - level) + 2.0) / scale.clamp_min(finfo.tiny)
        u_sat = headroom.clamp(max=u_dtype_max**4) ** 0.25
        u_cap = torch.minimum(u_sat, torch.full_like(u_sat, u_dtype_max))
    u = torch.minimum(t / T_REF_K, u_cap)
    u2 = u * u
    p = scale * (u2 * u2) + level
    return p.clamp(0.0, 255.0)


def thermal_shade(albedo: Tensor, emissivity_material: Tensor | float = 0.95,
                  temperature_k: Tensor | float = PAPER_BODY_TEMPERATURE_K, blend_factor: float = 0.31,
                  blend_factor_on: str = "color", gain: float = 0.05, level: float = 20.0,
                  upcast: bool = True) -> Tensor:
    """Full shader: albedo ``(..., 3, H, W)`` in [0, 1] -> ``p`` ``(..., H, W)`` in 8-bit levels.

    ``emissivity_material`` and ``temperature_k`` are scalars or per-pixel maps
    broadcastable to ``(..., H, W)`` (part-based shading). The result has the
    dtype of ``albedo``. With ``upcast`` (default) float16/bfloat16 inputs are
    computed in float32 and rounded once (error: ``DTYPE_TOLERANCE``); without
    it every step runs in the 16-bit type (``NATIVE_DTYPE_TOLERANCE``), still
    finite thanks to the scaled, capped evaluation.
    """
    require_finite("shader albedo", albedo)
    out_dtype = albedo.dtype
    work = torch.float32 if (upcast and out_dtype in _HALF_TYPES) else out_dtype
    a = albedo.to(work)
    eps_c = color_emissivity(luminance(a))
    # Inputs are rounded to the caller's dtype first, as a tensor of it would be.
    eps_m = torch.as_tensor(emissivity_material, dtype=out_dtype, device=a.device).to(work)
    eps = blend_emissivity(eps_c, eps_m, blend_factor, blend_factor_on)
    t = torch.as_tensor(temperature_k, dtype=out_dtype, device=a.device).to(work)
    return thermal_intensity(eps, t, gain, level, dtype=work).to(out_dtype)


class ThermalShader(nn.Module):
    """Module form of :func:`thermal_shade` holding the shader settings.

    Build one from the config with :meth:`from_config`.
    """

    def __init__(self, emissivity_material: float = 0.95, temperature_k: float = PAPER_BODY_TEMPERATURE_K,
                 blend_factor: float = 0.31, blend_factor_on: str = "color", gain: float = 0.05,
                 level: float = 20.0) -> None:
        super().__init__()
        if temperature_k <= 0:
            raise ValueError(f"temperature_k must be > 0 K, got {temperature_k}")
        if not 0.0 <= emissivity_material <= 1.0:
            raise ValueError(f"emissivity_material must be in [0, 1], got {emissivity_material}")
        self.emissivity_material = emissivity_material
        self.temperature_k = temperature_k
        self.blend_factor = blend_factor
        self.blend_factor_on = blend_factor_on
        self.gain = gain
        self.level = level

    @classmethod
    def from_config(cls, cfg) -> ThermalShader:
        """From a :class:`~thermalsynth_torch.config.ShaderConfig`."""
        eps = cfg.material_emissivity
        if eps is None:
            eps = material_emissivity(cfg.material)
        return cls(eps, cfg.temperature_k, cfg.blend_factor, cfg.blend_factor_on, cfg.gain, cfg.level)

    def forward(self, albedo: Tensor, emissivity_map: Tensor | None = None,
                temperature_map: Tensor | None = None, gain_scale: float = 1.0) -> Tensor:
        """Albedo ``(..., 3, H, W)`` in [0, 1] -> 8-bit levels ``(..., H, W)``.

        Optional per-pixel maps replace the uniform material emissivity
        (in [0, 1]) and temperature (kelvin); ``gain_scale`` multiplies G for
        this call (a clip's contrast draw, ``people.contrast_range``).
        """
        eps = self.emissivity_material if emissivity_map is None else emissivity_map
        t = self.temperature_k if temperature_map is None else temperature_map
        return thermal_shade(albedo, eps, t, self.blend_factor, self.blend_factor_on, self.gain * gain_scale,
                             self.level)
