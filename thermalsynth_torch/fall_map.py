"""The fall map: where in the water crop a fall shows, as an auxiliary
training target (``train.fall_map_weight``).

A clip's label is one bit, and the few pixels that carry it (a head afloat
covers a dozen of the crop's 21,275) are for the detector to find.
A synthetic sample knows them: the falling person's visible pixels in the
warped crop. The fall map is those pixels, over the clip's frames, for a
fall clip, and nothing for every other clip (a person walking on the quay
is not a fall, so not a fall's pixel). :class:`FallMapHead` reads the
features of one layer of the detector (a forward hook) and predicts, per
cell of that layer's grid, whether it holds such a pixel; its binary
cross-entropy, weighted by ``train.fall_map_weight``, is added to the
label's cross-entropy. The head is used in training only: the saved model
is the detector alone, and it scores clips as before.

Pure functions (:func:`fall_map`, :func:`fall_map_targets`,
:func:`fall_map_loss`, :func:`fall_map_tap`) and two thin modules
(:class:`FallMapHead`, :class:`WithFallMap`, the detector with the head, for
DDP to wrap as one).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from .config import ConfigError

AUTO_LAYER = "auto"
TAP_FRACTION = 8
"""``train.fall_map_layer: auto`` reads the last module whose output is at
least 1/8 of the input's height and width: fine enough to tell a head afloat
from the waves next to it, deep enough to have seen them."""


def fall_map(inside: np.ndarray | None, label: int, height: int, width: int) -> np.ndarray:
    """The fall map of one sample: bool ``(height, width)``, True where the
    falling person shows in the warped crop in any frame.

    ``inside``: the person's pixels in the crop, bool ``(T, height, width)``
    (``sample.water_mask``), or None without a person in the water region;
    ``label``: 1 for a fall. All False unless ``label`` is 1.

    >>> m = np.zeros((2, 3, 4), bool); m[0, 1, 2] = m[1, 2, 3] = True
    >>> np.argwhere(fall_map(m, 1, 3, 4)).tolist(), fall_map(m, 0, 3, 4).any()
    ([[1, 2], [2, 3]], np.False_)
    """
    if label != 1 or inside is None:
        return np.zeros((height, width), bool)
    m = np.asarray(inside, dtype=bool)
    if m.ndim != 3 or m.shape[1:] != (height, width):
        raise ValueError(f"fall_map: expected the person's crop pixels (T, {height}, {width}), got {m.shape}")
    return m.any(axis=0)


def fall_map_targets(maps: Tensor, size: tuple[int, int]) -> Tensor:
    """Fall maps ``(B, H, W)`` (bool or {0, 1}) -> targets ``(B, 1, h, w)``
    float32 in {0, 1} on the head's grid ``size``: a cell is 1 where any of
    the crop pixels it covers (adaptive max pooling) is."""
    if maps.ndim != 3:
        raise ValueError(f"fall_map_targets: expected maps (B, H, W), got {tuple(maps.shape)}")
    return F.adaptive_max_pool2d(maps.to(torch.float32)[:, None], size)


def fall_map_loss(logits: Tensor, targets: Tensor, pos_weight: float) -> Tensor:
    """The fall map's binary cross-entropy, the mean over every cell of the
    batch, a person's cells weighted ``pos_weight`` (> 0) against the others.
    ``logits`` and ``targets`` ``(B, 1, h, w)``."""
    if logits.shape != targets.shape:
        raise ValueError(f"fall_map_loss: logits {tuple(logits.shape)} and targets {tuple(targets.shape)} differ")
    if not pos_weight > 0:
        raise ValueError(f"fall_map_loss: pos_weight must be > 0, got {pos_weight}")
    # new_full fills on the logits' device: no host-to-device copy (and wait) every step
    return F.binary_cross_entropy_with_logits(logits.float(), targets.float(),
                                              pos_weight=logits.new_full((), float(pos_weight), dtype=torch.float32))


def _module_outputs(model: nn.Module, x: Tensor, names: list[str]) -> list[tuple[str, Tensor]]:
    """``(name, output)`` of the modules ``names`` of ``model`` in one
    forward pass of ``x`` (no gradients), in the order of their last calls;
    a module whose output is not a tensor is left out."""
    mods = dict(model.named_modules())
    seen: dict[str, Tensor] = {}
    hooks = []
    for name in names:
        def keep(_m, _i, out, name=name):
            if isinstance(out, Tensor):
                seen.pop(name, None)  # a module called twice (a shared ReLU) counts at its last call
                seen[name] = out
        hooks.append(mods[name].register_forward_hook(keep))
    try:
        with torch.no_grad():
            model(x)
    finally:
        for h in hooks:
            h.remove()
    return list(seen.items())


def fall_map_tap(model: nn.Module, layer: str, input_shape: tuple[int, int, int]) -> tuple[str, int, tuple[int, int]]:
    """The module the fall map reads: ``(name, channels, (h, w))`` of its
    output for clips of ``input_shape`` ``(T, H, W)``. ``layer``: a module's
    name in ``model`` (``dict(model.named_modules())``) or ``"auto"`` (the
    last module without children to output ``(B, C, h, w)`` with
    ``h >= H // 8`` and ``w >= W // 8``). One probe pass of the model.
    Raises :class:`~thermalsynth_torch.config.ConfigError` naming
    ``train.fall_map_layer`` where there is none or its output is not a
    feature map."""
    leaves = [n for n, m in model.named_modules() if n and not any(True for _ in m.children())]
    if layer != AUTO_LAYER and (not layer or layer not in dict(model.named_modules())):
        raise ConfigError(f"train.fall_map_layer: {layer!r} is not a module of the model; some are: "
                          f"{', '.join(leaves[-8:])}")
    was_training = model.training
    model.eval()  # no batch-norm statistics move in the probe
    p = next(model.parameters(), None)
    probe = torch.zeros((1, *input_shape), device=None if p is None else p.device,
                        dtype=None if p is None else p.dtype)
    try:
        outs = _module_outputs(model, probe, leaves if layer == AUTO_LAYER else [layer])
    finally:
        model.train(was_training)
    if layer != AUTO_LAYER:
        out = outs[0][1] if outs else None
        if out is None or out.ndim != 4:
            raise ConfigError(f"train.fall_map_layer: {layer!r} outputs "
                              f"{None if out is None else tuple(out.shape)}, not a feature map (B, C, h, w)")
        return layer, int(out.shape[1]), (int(out.shape[2]), int(out.shape[3]))
    hh, ww = input_shape[1] // TAP_FRACTION, input_shape[2] // TAP_FRACTION
    fine = [(n, o) for n, o in outs if o.ndim == 4 and o.shape[2] >= hh and o.shape[3] >= ww]
    if not fine:
        raise ConfigError(f"train.fall_map_layer: auto found no module with a feature map of at least "
                          f"{hh}x{ww}; name one")
    name, out = fine[-1]
    return name, int(out.shape[1]), (int(out.shape[2]), int(out.shape[3]))


class FallMapHead(nn.Module):
    """A 1x1 convolution on the output of module ``layer`` of ``model``
    (read by a forward hook at each forward pass of the model that records
    gradients: a training pass, not validation or scoring): the fall map's
    logits ``(B, 1, h, w)`` of the last such pass (:meth:`forward`).

    The hook stays on ``model`` until :meth:`remove`: a ``copy.deepcopy`` of
    the model (an EMA copy) carries it too, and its passes would overwrite
    the features; remove the hook, or copy before the head is made."""

    def __init__(self, model: nn.Module, layer: str, input_shape: tuple[int, int, int]) -> None:
        super().__init__()
        self.layer, channels, self.size = fall_map_tap(model, layer, input_shape)
        self.conv = nn.Conv2d(channels, 1, 1)
        self._features: Tensor | None = None
        # The hook holds a plain function, not the head: the model does not own its training head.
        store = self.__dict__

        def keep(_m, _i, out):
            if torch.is_grad_enabled():  # validation and scoring passes keep no activations alive
                store["_features"] = out
        self._hook = dict(model.named_modules())[self.layer].register_forward_hook(keep)

    def forward(self) -> Tensor:
        if self._features is None:
            raise RuntimeError("FallMapHead: no forward pass of the model yet")
        return self.conv(self._features)

    def remove(self) -> None:
        """Detach the hook from the model."""
        self._hook.remove()


class WithFallMap(nn.Module):
    """The detector and its fall-map head as one module (what DDP wraps):
    ``forward(x)`` -> ``(logits (B, classes), fall-map logits (B, 1, h, w))``."""

    def __init__(self, model: nn.Module, head: FallMapHead) -> None:
        super().__init__()
        self.model, self.head = model, head

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        logits = self.model(x)
        return logits, self.head()


__all__ = ["FallMapHead", "WithFallMap", "fall_map", "fall_map_loss", "fall_map_tap", "fall_map_targets"]
