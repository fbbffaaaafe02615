"""Fall-detector networks (paper 3.5, 4.3): torchvision AlexNet and ResNet-18,
:func:`small_cnn` and :func:`small_cnn_full_res` for CPU runs, or any ``torch.nn.Module`` factory given by
dotted path.

Inputs are clips ``(B, T, H, W)`` float in [0, 1] (the Dataset's output, the
T frames as channels). :class:`FallDetector` normalises them inside the model
(``(x - 0.5) / 0.25``, a documented choice: the paper states none), so that
training, evaluation and export all see the same preprocessing. Weights are
never downloaded: ``weights=None``, optionally a local state-dict file.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor, nn

INPUT_MEAN = 0.5
INPUT_STD = 0.25
BUILTIN_MODELS = ("alexnet", "resnet18")
#: Factories that moved, by their old dotted path: checkpoints and configs
#: written before the move name them so, and must still build.
MOVED_FACTORIES = {
    "thermalsynth_torch.train:small_cnn": "thermalsynth_torch.models:small_cnn",
    "thermalsynth_torch.train.small_cnn": "thermalsynth_torch.models:small_cnn",
}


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
    ``num_classes=`` and ``in_channels=`` (an old path of a moved factory,
    :data:`MOVED_FACTORIES`, gives the factory at its new place)."""
    name = canonical_model_name(name)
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


def canonical_model_name(name: str) -> str:
    """``train.model`` with an old path of a moved factory replaced by the new
    one (so that a resumed run does not see the move as a change of model)."""
    return MOVED_FACTORIES.get(name, name)


def conv_bn_relu(in_ch: int, out_ch: int, stride: int = 1) -> list[nn.Module]:
    """A 3x3 convolution (no bias: the batch norm has one), batch norm, ReLU."""
    return [nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False), nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=True)]


class GlobalMaxMean(nn.Module):
    """``(B, C, H, W)`` -> ``(B, 2C)``: each channel's maximum over the image,
    then its mean."""

    def forward(self, x: Tensor) -> Tensor:
        return torch.cat([x.amax(dim=(2, 3)), x.mean(dim=(2, 3))], dim=1)


def _small_cnn_rest(w: int, num_classes: int) -> list[nn.Module]:
    """The layers :func:`small_cnn` and :func:`small_cnn_full_res` share, after
    the first ``2 w`` channels at half the input resolution."""
    conv = conv_bn_relu
    return [*conv(2 * w, 2 * w), nn.MaxPool2d(2), *conv(2 * w, 4 * w), *conv(4 * w, 4 * w), nn.MaxPool2d(2),
            *conv(4 * w, 6 * w), *conv(6 * w, 6 * w), nn.MaxPool2d(2),
            *conv(6 * w, 8 * w), GlobalMaxMean(), nn.Linear(16 * w, num_classes)]


def small_cnn(num_classes: int = 2, in_channels: int = 3, width: int = 8) -> nn.Module:
    """A small batch-normalised CNN for CPU runs (``train.model:
    thermalsynth_torch.models:small_cnn``, configs/quick.yaml).

    Seven 3x3 conv-BN-ReLU layers: a stride-2 first layer (no full-resolution
    activations, which cost more memory traffic than arithmetic on a CPU),
    then pairs at 1/2, 1/4 and 1/8 of the input and one at 1/16, so that the
    receptive field (~100 input pixels) takes in the water around a person;
    the head joins each channel's global maximum (a fall is a small local
    event that an average over the water region would dilute) with its mean.
    About 80k parameters at width 8.

    ``benchmarks/detector_variants.py`` (8,000 training clips, six passes of
    the quick recipe, 1,500 validation clips, seeds 0 and 1): 92.8 / 91.6 %
    accuracy at 1.15x the training speed of the previous four-layer version
    with a max-only head (90.1 / 89.8 %); a full-resolution first layer and a
    pool instead of the stride 2 gives 93.9 / 93.7 % at 0.75x. In
    configs/quick.yaml (20,000 fresh clips): 96.7 and 96.45 % on the test
    split (two seeds), against 94.95 % for the previous version.
    """
    return nn.Sequential(*conv_bn_relu(in_channels, 2 * width, stride=2), *_small_cnn_rest(width, num_classes))


def small_cnn_full_res(num_classes: int = 2, in_channels: int = 3, width: int = 8) -> nn.Module:
    """:func:`small_cnn` with its stride-2 first layer replaced by a
    full-resolution 3x3 conv-BN-ReLU of ``width`` channels and a 2x2 max pool
    (``train.model: thermalsynth_torch.models:small_cnn_full_res``). The first
    layer sees every input pixel at its own resolution, so a body of a dozen
    warped pixels (a head afloat seconds after entry) is not halved before the
    first non-linearity.

    ``benchmarks/detector_variants.py`` (variant ``full_res_first``, the same
    layers): 93.9 / 93.7 % validation accuracy (seeds 0 / 1) against 92.8 /
    91.6 % for :func:`small_cnn`, sensitivity 15 / 54 / 75 % against
    11 / 48 / 70 % for falls of 12-25 / 25-50 / 50-100 visible pixels, at
    0.62x the training speed on a CPU. About 80k parameters at width 8.
    In the quick recipe of the real-footage stand-in (``train.passes: auto``)
    it did worse than :func:`small_cnn` (89.75 against 91.35 % on the
    synthetic test split; 7 against 1 false alarm in 97 empty clips of shaken
    real water), so configs/quick.yaml keeps :func:`small_cnn`.
    """
    return nn.Sequential(*conv_bn_relu(in_channels, width), nn.MaxPool2d(2), *conv_bn_relu(width, 2 * width),
                         *_small_cnn_rest(width, num_classes))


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
