import math

import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st

from thermalsynth_torch import load_config
from thermalsynth_torch.shader import (
    DTYPE_TOLERANCE,
    MATERIAL_EMISSIVITY,
    NATIVE_DTYPE_TOLERANCE,
    PAPER_BODY_TEMPERATURE_K,
    ThermalShader,
    blend_emissivity,
    color_emissivity,
    luminance,
    radiant_exitance,
    thermal_intensity,
    thermal_shade,
)

SIGMA = 5.6704e-8


def ref_pixel(rgb, eps_m=0.95, t=300.5, f=0.31, on="color", g=0.05, lev=20.0):
    """Paper Eq. 1-4 by hand, in Python floats."""
    lum = 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]
    eps_c = (1 - lum) * 0.15 + 0.84
    eps = f * eps_c + (1 - f) * eps_m if on == "color" else f * eps_m + (1 - f) * eps_c
    return min(max(eps * SIGMA * t**4 * g + lev, 0.0), 255.0)


def test_worked_example_white_albedo_gives_41_17():
    p = thermal_shade(torch.ones(1, 3, 1, 1, dtype=torch.float64))
    # 0.31 * 0.84 + 0.69 * 0.95 = 0.9159; 0.9159 * 5.6704e-8 * 300.5^4 = 423.48 W/m^2; *0.05 + 20
    assert p.item() == pytest.approx(41.174, abs=1e-3)
    assert p.item() == pytest.approx(ref_pixel((1, 1, 1)), rel=1e-12)
    # The defaults are the paper's body temperature (section 3.3), here and in the config.
    assert PAPER_BODY_TEMPERATURE_K == 300.5 and ThermalShader().temperature_k == 300.5
    assert load_config(None).shader.temperature_k == 300.5


def test_equations_2_and_3_by_hand():
    alb = torch.tensor([0.2, 0.5, 0.9], dtype=torch.float64).view(3, 1, 1)
    lum = 0.2126 * 0.2 + 0.7152 * 0.5 + 0.0722 * 0.9
    assert luminance(alb).item() == pytest.approx(lum, rel=1e-12)
    assert color_emissivity(torch.tensor(0.0)).item() == pytest.approx(0.99)
    assert color_emissivity(torch.tensor(1.0)).item() == pytest.approx(0.84)
    b = blend_emissivity(torch.tensor(0.84), 0.95, 0.31, "material")
    assert b.item() == pytest.approx(0.31 * 0.95 + 0.69 * 0.84)


def test_black_albedo_and_material_side_blend():
    p_black = thermal_shade(torch.zeros(3, 1, 1, dtype=torch.float64)).item()
    assert p_black == pytest.approx(ref_pixel((0, 0, 0)), rel=1e-12)
    assert p_black > 41.17  # darker colour -> higher emissivity -> brighter
    p = thermal_shade(torch.ones(3, 1, 1, dtype=torch.float64), blend_factor_on="material").item()
    assert p == pytest.approx(ref_pixel((1, 1, 1), on="material"), rel=1e-12)


def test_stefan_boltzmann_j_star():
    assert radiant_exitance(1.0, torch.tensor(300.5, dtype=torch.float64)).item() == pytest.approx(
        SIGMA * 300.5**4, rel=1e-12)
    assert radiant_exitance(0.5, torch.tensor(1000.0, dtype=torch.float64)).item() == pytest.approx(
        0.5 * SIGMA * 1e12, rel=1e-12)


def test_table1_materials_and_config():
    assert MATERIAL_EMISSIVITY["human_skin"] == 0.95 and MATERIAL_EMISSIVITY["water"] == 0.93
    assert MATERIAL_EMISSIVITY["snow"] == 0.90 and MATERIAL_EMISSIVITY["cotton"] == 0.95
    sh = ThermalShader.from_config(load_config(None, ["shader.material=snow"]).shader)
    assert sh.emissivity_material == 0.90
    out = sh(torch.ones(2, 3, 3, 4, 4))
    assert out.shape == (2, 3, 4, 4)
    assert out[0, 0, 0, 0].item() == pytest.approx(ref_pixel((1, 1, 1), eps_m=0.9), rel=1e-5)


def test_part_based_maps_per_pixel():
    alb = torch.ones(3, 2, 2, dtype=torch.float64)
    eps = torch.tensor([[0.95, 0.7], [0.95, 0.7]], dtype=torch.float64)
    temp = torch.tensor([[307.0, 307.0], [298.0, 298.0]], dtype=torch.float64)
    out = thermal_shade(alb, eps, temp)
    for (i, j) in [(0, 0), (0, 1), (1, 0), (1, 1)]:
        assert out[i, j].item() == pytest.approx(ref_pixel((1, 1, 1), eps[i, j].item(), temp[i, j].item()), rel=1e-12)
    assert out[0, 0] > out[1, 0] > out[1, 1]  # warmer skin above cooler cloth
    sh = ThermalShader()
    assert torch.allclose(sh(alb, eps, temp), out)


def test_saturation_clamps_to_8_bit_range():
    hot = thermal_intensity(torch.tensor(1.0, dtype=torch.float64), torch.tensor(2000.0, dtype=torch.float64))
    assert hot.item() == 255.0
    cold = thermal_intensity(torch.tensor(1.0, dtype=torch.float64), torch.tensor(1.0, dtype=torch.float64),
                             level=-50.0)
    assert cold.item() == 0.0


def test_bad_albedo_shape():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, H, W\)"):
        luminance(torch.ones(4, 5, 5))
    with pytest.raises(ValueError, match="temperature_k"):
        ThermalShader(temperature_k=0.0)


DTYPES = [torch.float16, torch.bfloat16, torch.float32, torch.float64]


@pytest.mark.parametrize("upcast", [True, False])
@pytest.mark.parametrize("dtype", DTYPES)
def test_dtype_sweep_within_tolerance_of_float64_and_finite_gradients(dtype, upcast):
    """Stress: 1 K..2000 K, emissivity 0 and 1, albedo 0 and 1, gain and level at their extremes.

    The float64 reference gets the same dtype-rounded inputs, so the error measured
    is the shader's own arithmetic.
    """
    tol = (DTYPE_TOLERANCE if upcast else NATIVE_DTYPE_TOLERANCE)[dtype]
    temps = torch.cat([torch.tensor([1.0, 10.0, 77.0, 300.5, 2000.0]), torch.linspace(1.0, 2000.0, 801)])
    for gain in (0.0, 0.05, 1.0, 100.0):
        for level in (-255.0, 0.0, 20.0, 255.0):
            for eps_m in (0.0, 0.5, 1.0):
                for a in (0.0, 0.5, 1.0):
                    alb = torch.full((3, 1, temps.numel()), a, dtype=dtype).requires_grad_(True)
                    t = temps.to(dtype).view(1, -1).requires_grad_(True)
                    ref = thermal_shade(alb.detach().double(), eps_m, t.detach().double(), gain=gain, level=level)
                    out = thermal_shade(alb, eps_m, t, gain=gain, level=level, upcast=upcast)
                    assert out.dtype == dtype and torch.isfinite(out).all()
                    err = (out.double() - ref).abs().max().item()
                    assert err <= tol, (gain, level, eps_m, a, err)
                    out.float().sum().backward()
                    assert torch.isfinite(alb.grad).all() and torch.isfinite(t.grad).all()


def test_float16_native_is_finite_where_t4_alone_overflows():
    t = torch.tensor([300.5, 1000.0, 2000.0], dtype=torch.float16)
    assert not torch.isfinite(t.float().pow(4).half()).any()  # T^4 itself overflows float16
    out = thermal_shade(torch.ones(3, 1, 3, dtype=torch.float16), 0.95, t.view(1, -1), upcast=False)
    assert torch.isfinite(out).all()
    assert out[0, 0].item() == pytest.approx(41.17, abs=0.1) and out[0, 2].item() == 255.0


@settings(max_examples=200, deadline=None)
@given(
    t=st.floats(1.0, 2000.0),
    eps=st.floats(0.0, 1.0),
    rgb=st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1)),
    gain=st.floats(0.0, 100.0),
    level=st.floats(-255.0, 255.0),
    dtype=st.sampled_from(DTYPES),
)
# float16 rounds the emissivity to 0.7651 (2e-4 off): 0.07 levels, had the reference not rounded it too
@example(t=93.5, eps=0.765271408038964, rgb=(0.0, 0.5, 0.390625), gain=46.375, level=0.0, dtype=torch.float16)
def test_hypothesis_matches_hand_reference(t, eps, rgb, gain, level, dtype):
    alb = torch.tensor(rgb, dtype=torch.float64).view(3, 1, 1)
    ref = ref_pixel(rgb, eps, t, g=gain, lev=level)
    out = thermal_shade(alb.to(dtype), eps, torch.tensor(t, dtype=dtype), gain=gain, level=level)
    assert math.isfinite(out.item())
    # The inputs themselves are rounded to dtype (the shader rounds a scalar emissivity
    # too), which moves the exact answer: compare with the float64 shader on the rounded
    # inputs, and float64 with the hand value.
    eps_rounded = float(torch.tensor(eps, dtype=dtype))
    ref_rounded = thermal_shade(alb.to(dtype).double(), eps_rounded, torch.tensor(t, dtype=dtype).double(),
                                gain=gain, level=level).item()
    assert abs(out.item() - ref_rounded) <= DTYPE_TOLERANCE[dtype]
    if dtype == torch.float64:
        assert out.item() == pytest.approx(ref, rel=1e-9, abs=1e-9)
