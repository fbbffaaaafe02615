"""Fall-detector networks (paper 3.5, 4.3): torchvision AlexNet and ResNet-18,
or any ``torch.nn.Module`` factory given by dotted path.

Inputs are clips ``(B, T, H, W)`` float in [0, 1] (the Dataset's output, the
T frames as channels). :class:`FallDetector` normalises them inside the model
(``(x - 0.5) / 0.25``, a documented choice: the paper states none), so that
training, evaluation and export all see the same preprocessing. Weights are
never downloaded: ``weights=None``, optionally a local state-dict file.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Callable

import torch
from torch import Tensor, nn

INPUT_MEAN = 0.5
INPUT_STD = 0.25
BUILTIN_MODELS = ("alexnet", "resnet18")


def _torchvision(name: str, num_classes: int, in_channels: int) -> nn.Module:
    import torchvision

    net = getattr(torchvision.models, name)(weights=None, num_classes=num_classes)
    if in_channels != 3:
        # Another frame count: replace the first convolution, same geometry.
        if name == "alexnet":
            c = net.features[0]
            net.features[0] = nn.Conv2d(in_channels, c.out_channels, c.kernel_size, c.stride, c.padding)
        else:
            c = net.conv1
            net.conv1 = nn.Conv2d(in_channels, c.out_channels, c.kernel_size, c.stride, c.padding, bias=False)
    return net


def resolve_factory(name: str) -> Callable[..., nn.Module]:
    """``"alexnet"``, ``"resnet18"``, or ``"package.module:function"`` /
    ``"package.module.function"`` returning an ``nn.Module`` when called with
    ``num_classes=`` and ``in_channels=``."""
    if name in BUILTIN_MODELS:
        return lambda num_classes, in_channels: _torchvision(name, num_classes, in_channels)
    mod_name, sep, attr = name.partition(":")
    if not sep:
        mod_name, _, attr = name.rpartition(".")
    if not mod_name or not attr:
        raise ValueError(f"model {name!r}: expected one of {', '.join(BUILTIN_MODELS)} or a dotted path "
                         "'package.module:factory'")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise ValueError(f"model {name!r}: cannot import module {mod_name!r} ({e})") from None
    fn = getattr(mod, attr, None)
    if not callable(fn):
        raise ValueError(f"model {name!r}: {mod_name!r} has no callable {attr!r}")
    return fn


class FallDetector(nn.Module):
    """Normalisation + backbone; ``forward`` maps clips in [0, 1] to logits ``(B, num_classes)``."""

    def __init__(self, backbone: nn.Module, name: str, num_classes: int, in_channels: int) -> None:
        super().__init__()
        self.backbone = backbone
        self.name = name
        self.num_classes = num_classes
        self.in_channels = in_channels

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected clips (B, {self.in_channels}, H, W), got {tuple(x.shape)}")
        return self.backbone((x - INPUT_MEAN) / INPUT_STD)


def build_model(name: str = "alexnet", num_classes: int = 2, in_channels: int = 3,
                weights: str | Path | None = None) -> FallDetector:
    """Build a detector; ``weights`` is an optional local state-dict file for the
    backbone (a torchvision checkpoint or one saved by :func:`torch.save`)."""
    if num_classes < 2:
        raise ValueError(f"num_classes must be >= 2, got {num_classes}")
    backbone = resolve_factory(name)(num_classes=num_classes, in_channels=in_channels)
    if not isinstance(backbone, nn.Module):
        raise ValueError(f"model {name!r}: the factory returned {type(backbone).__name__}, not an nn.Module")
    if weights is not None:
        p = Path(weights)
        if not p.is_file():
            raise FileNotFoundError(f"model weights file {str(p)!r} does not exist")
        state = torch.load(p, map_location="cpu", weights_only=True)
        if isinstance(state, dict) and "model" in state and isinstance(state["model"], dict):
            state = state["model"]
        missing, unexpected = backbone.load_state_dict(state, strict=False)
        if unexpected or len(missing) == len(backbone.state_dict()):
            raise ValueError(f"weights {str(p)!r} do not fit model {name!r}: "
                             f"{len(missing)} missing, {len(unexpected)} unexpected keys")
    return FallDetector(backbone, name, num_classes, in_channels)
