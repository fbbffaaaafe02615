"""Detector networks: the small CNN's architecture, factories by dotted path
(including the old path of the moved small CNN)."""
from __future__ import annotations

import pytest
import torch

from thermalsynth_torch import models as M


def test_small_cnn_shapes_parameters_and_head():
    net = M.small_cnn(num_classes=3, in_channels=1)
    assert net(torch.rand(2, 1, 185, 115)).shape == (2, 3)
    # width 8: seven 3x3 convolutions without bias 3-16-16-32-32-48-48-64, a batch norm (2 per
    # channel) after each, and a linear layer on max + mean of 64 channels.
    chans = [3, 16, 16, 32, 32, 48, 48, 64]
    convs = sum(9 * a * b for a, b in zip(chans, chans[1:], strict=False))
    expected = convs + 2 * sum(chans[1:]) + (2 * 64 * 2 + 2)
    assert sum(p.numel() for p in M.small_cnn().parameters()) == expected == 79538
    # the stride-2 first layer (93 x 58), then three pools: 46 x 29, 23 x 14, 11 x 7
    assert M.small_cnn()[:-2](torch.rand(1, 3, 185, 115)).shape == (1, 64, 11, 7)
    x = torch.randn(2, 5, 4, 3)
    assert torch.equal(M.GlobalMaxMean()(x), torch.cat([x.flatten(2).max(2).values, x.flatten(2).mean(2)], 1))


def test_small_cnn_full_res_keeps_the_first_layer_at_input_resolution():
    net = M.small_cnn_full_res(num_classes=3, in_channels=1)
    assert net(torch.rand(2, 1, 185, 115)).shape == (2, 3)
    # width 8: eight 3x3 convolutions without bias 3-8-16-16-32-32-48-48-64, batch norms, the same head.
    chans = [3, 8, 16, 16, 32, 32, 48, 48, 64]
    convs = sum(9 * a * b for a, b in zip(chans, chans[1:], strict=False))
    expected = convs + 2 * sum(chans[1:]) + (2 * 64 * 2 + 2)
    assert sum(p.numel() for p in M.small_cnn_full_res().parameters()) == expected == 80490
    first = M.small_cnn_full_res()[:3]
    assert first(torch.rand(1, 3, 185, 115)).shape == (1, 8, 185, 115)  # no stride before the first ReLU
    # then four pools: 92 x 57, 46 x 28, 23 x 14, 11 x 7
    assert M.small_cnn_full_res()[:-2](torch.rand(1, 3, 185, 115)).shape == (1, 64, 11, 7)
    # a one-pixel spot reaches the output of the first layer (the stride-2 layer of small_cnn sees
    # only every other centre, so a spot's response there depends on its parity)
    x = torch.zeros(1, 3, 185, 115)
    x[..., 101, 57] = 1.0
    conv = M.small_cnn_full_res()[0]
    assert conv(x)[..., 100:103, 56:59].abs().sum() > 0 and conv(x)[..., :95, :].abs().sum() == 0
    assert M.resolve_factory("thermalsynth_torch.models:small_cnn_full_res") is M.small_cnn_full_res


@pytest.mark.parametrize("name", ["thermalsynth_torch.models:small_cnn", "thermalsynth_torch.train:small_cnn",
                                  "thermalsynth_torch.train.small_cnn"])
def test_small_cnn_by_new_and_old_dotted_path(name):
    assert M.resolve_factory(name) is M.small_cnn
    torch.manual_seed(0)
    a = M.build_model(name, 2, 3)
    torch.manual_seed(0)
    b = M.small_cnn(2, 3)
    assert a.name == name and a.backbone.state_dict().keys() == b.state_dict().keys()
    for k, v in b.state_dict().items():
        assert torch.equal(a.backbone.state_dict()[k], v), k


def test_unknown_factory_names_the_model():
    with pytest.raises(ValueError, match="no_such_pkg"):
        M.resolve_factory("no_such_pkg.factory")
    with pytest.raises(ValueError, match="no callable 'nope'"):
        M.resolve_factory("thermalsynth_torch.models:nope")
