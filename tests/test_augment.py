"""Photometric jitter of training batches (thermalsynth_torch.augment, ``train.augment_*``)."""
from __future__ import annotations

import math
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402
from test_train import tiny  # noqa: E402

from thermalsynth_torch import load_config  # noqa: E402
from thermalsynth_torch import train as T  # noqa: E402
from thermalsynth_torch.augment import PhotometricJitter, photometric_jitter  # noqa: E402
from thermalsynth_torch.config import ConfigError  # noqa: E402


def test_kernel_matches_hand_computed_values():
    x = torch.tensor([0.25, 0.25, 0.81, 0.0]).view(4, 1, 1, 1)
    gain = torch.tensor([1.2, 2.0, 1.0, 1.0])
    gamma = torch.tensor([2.0, 0.5, 0.5, 1.0])
    offset = torch.tensor([-0.05, 0.1, 0.0, -0.2])
    out = photometric_jitter(x, gain, gamma, offset).flatten().tolist()
    # 0.25^2 * 1.2 - 0.05 = 0.025; 0.5 * 2 + 0.1 = 1.1 -> 1; sqrt(0.81) = 0.9; 0 - 0.2 -> 0
    assert out == pytest.approx([0.025, 1.0, 0.9, 0.0], abs=1e-6)


@pytest.mark.parametrize("dtype", [torch.float16, torch.float32, torch.float64])
def test_kernel_is_monotone_in_range_and_finite_at_the_extremes(dtype):
    x = torch.linspace(0.0, 1.0, 257, dtype=dtype).view(1, 1, 1, -1).expand(3, 2, 1, -1)
    out = photometric_jitter(x, torch.tensor([4.0, 0.01, 1.0]), torch.tensor([4.0, 0.25, 1e-3]),
                             torch.tensor([-0.5, 0.5, 0.0]))
    assert out.dtype == dtype and torch.isfinite(out).all()
    assert (out >= 0).all() and (out <= 1).all()
    assert (out.diff(dim=-1) >= 0).all()


def test_identity_draws_nothing_and_returns_the_batch():
    jitter = PhotometricJitter()
    assert jitter.identity
    g = torch.Generator().manual_seed(3)
    state = g.get_state()
    x = torch.rand(2, 3, 4, 5)
    assert jitter(x, g) is x and torch.equal(g.get_state(), state)


def test_draws_lie_in_their_ranges_and_repeat_with_the_generator():
    jitter = PhotometricJitter((0.8, 1.25), (0.5, 2.0), (-15.0, 15.0))
    gain, gamma, offset = jitter.draw(20000, torch.Generator().manual_seed(0))
    assert gain.min() >= 0.8 and gain.max() <= 1.25 and gamma.min() >= 0.5 and gamma.max() <= 2.0
    assert offset.abs().max() <= 15.0 / 255.0 + 1e-7
    # log-uniform: the median is the geometric mean of the ends (1.0 for both)
    assert float(gain.median()) == pytest.approx(1.0, abs=0.01)
    assert float(gamma.median()) == pytest.approx(1.0, abs=0.02)
    assert float(offset.mean() * 255) == pytest.approx(0.0, abs=0.2)
    again = jitter.draw(20000, torch.Generator().manual_seed(0))
    assert all(torch.equal(a, b) for a, b in zip((gain, gamma, offset), again, strict=True))
    x = torch.full((4, 3, 2, 2), 0.5)
    out = jitter(x, torch.Generator().manual_seed(1))
    assert not torch.equal(out, x) and torch.equal(out[:, 0], out[:, 2])  # one draw per clip, all its frames


def test_config_validates_the_ranges():
    tc = load_config(None, ["train.augment_gain=[0.8,1.25]", "train.augment_offset=[-10,10]"]).train
    assert PhotometricJitter.from_config(tc) == PhotometricJitter((0.8, 1.25), (1.0, 1.0), (-10.0, 10.0))
    assert PhotometricJitter.from_config(load_config(None).train).identity
    with pytest.raises(ConfigError, match=r"train\.augment_gain"):
        load_config(None, ["train.augment_gain=[0,1.25]"])
    with pytest.raises(ConfigError, match=r"train\.augment_gamma"):
        load_config(None, ["train.augment_gamma=[1.5,1.0]"])


def _weights(path):
    return torch.load(path / "last.pt", weights_only=True)["model"]


def test_training_with_jitter_is_repeatable_and_differs_from_without(tmp_path):
    jit = ("train.augment_gain=[0.5,2.0]", "train.augment_gamma=[0.5,2.0]", "train.augment_offset=[-30,30]",
           "train.epochs=1")
    for name, extra in (("a", jit), ("b", jit), ("plain", ("train.epochs=1",))):
        assert T.main(tiny(tmp_path / name, *extra)) == 0
    a, b, plain = (_weights(tmp_path / n) for n in ("a", "b", "plain"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], plain[k]) for k in a if a[k].is_floating_point())
    assert not any(math.isnan(float(v.float().sum())) for v in a.values())
