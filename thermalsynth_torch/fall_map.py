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

The scene map generalises it: one channel per class of :data:`MAP_CLASSES`
(the falling person, people not falling, and each kind of hard negative),
each that thing's pixels in the crop, as the sample's geometry puts them
there (:func:`scene_map`). ``train.fall_map_classes`` picks the channels
the head predicts, one output each; ``[fall]`` (the default) is the fall
map alone.

Pure functions (:func:`fall_map`, :func:`scene_map`, :func:`map_channels`,
:func:`fall_map_targets`, :func:`fall_map_loss`, :func:`fall_map_tap`) and two thin modules
(:class:`FallMapHead`, :class:`WithFallMap`, the detector with the head, for
DDP to wrap as one).
"""
from __future__ import annotations

from collections.abc import Sequence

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


MAP_CLASSES = ("fall", "person", "gull", "floating", "boat", "glint")
"""The channels of a sample's scene map (:func:`scene_map`): the falling
person (the fall map), any person who is not falling (the person of a no-fall
clip, bystanders), and the hard negatives of :mod:`~thermalsynth_torch.distractors`
by kind. ``train.fall_map_classes`` picks the ones the head learns."""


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


def scene_map(fall: np.ndarray, crop_masks: dict[str, np.ndarray | None], height: int, width: int) -> np.ndarray:
    """A sample's scene map: bool ``(len(MAP_CLASSES), height, width)``, channel
    ``c`` True where class ``MAP_CLASSES[c]`` shows in the warped crop in
    any frame. ``fall``: the fall map (:func:`fall_map`); ``crop_masks``: per
    other class, its pixels in the crop, bool ``(T, height, width)`` (or None /
    absent: nothing of it in view).

    >>> m = np.zeros((2, 3, 4), bool); m[1, 0, 0] = True
    >>> sm = scene_map(np.zeros((3, 4), bool), {"gull": m}, 3, 4)
    >>> sm.shape, np.argwhere(sm).tolist()
    ((6, 3, 4), [[2, 0, 0]])
    """
    unknown = set(crop_masks) - set(MAP_CLASSES[1:])
    if unknown:
        raise ValueError(f"scene_map: unknown classes {sorted(unknown)}; known: {', '.join(MAP_CLASSES[1:])}")
    out = np.zeros((len(MAP_CLASSES), height, width), bool)
    out[0] = fall
    for c, name in enumerate(MAP_CLASSES[1:], start=1):
        m = crop_masks.get(name)
        if m is not None:
            m = np.asarray(m, dtype=bool)
            if m.ndim != 3 or m.shape[1:] != (height, width):
                raise ValueError(f"scene_map: expected {name!r} crop pixels (T, {height}, {width}), got {m.shape}")
            out[c] = m.any(axis=0)
    return out


def map_channels(classes: bool | Sequence[str], field: str = "return_fall_map") -> tuple[int, ...] | None:
    """The scene-map channels (indices into :data:`MAP_CLASSES`) that ``classes``
    names, in its order; None for a bool (False: no map; True: the fall map
    alone, ``(H, W)``). Raises :class:`~thermalsynth_torch.config.ConfigError`
    naming ``field`` for an unknown, repeated or empty list of names.

    >>> map_channels(["fall", "gull"]), map_channels(True)
    ((0, 2), None)
    """
    if isinstance(classes, bool):
        return None
    if isinstance(classes, str) or not isinstance(classes, Sequence):
        raise ConfigError(f"{field}: expected True / False or a list of names of {', '.join(MAP_CLASSES)}, "
                          f"got {classes!r}")
    names = list(classes)
    bad = [c for c in names if c not in MAP_CLASSES]
    if bad or not names or len(set(names)) != len(names):
        why = (f"unknown {bad}" if bad else "empty" if not names else "a name repeated")
        raise ConfigError(f"{field}: {names!r}: {why}; expected distinct names of {', '.join(MAP_CLASSES)}")
    return tuple(MAP_CLASSES.index(c) for c in names)


def fall_map_targets(maps: Tensor, size: tuple[int, int]) -> Tensor:
    """Fall maps ``(B, H, W)`` or scene maps ``(B, C, H, W)`` (bool or {0, 1})
    -> targets ``(B, 1, h, w)`` or ``(B, C, h, w)`` float32 in {0, 1} on the
    head's grid ``size``: a cell is 1 where any of the crop pixels it covers
    (adaptive max pooling) is."""
    if maps.ndim not in (3, 4):
        raise ValueError(f"fall_map_targets: expected maps (B, H, W) or (B, C, H, W), got {tuple(maps.shape)}")
    m = maps.to(torch.float32)
    return F.adaptive_max_pool2d(m[:, None] if maps.ndim == 3 else m, size)


def fall_map_loss(logits: Tensor, targets: Tensor, pos_weight: float) -> Tensor:
    """The fall map's binary cross-entropy, the mean over every cell of the
    batch, a person's cells weighted ``pos_weight`` (> 0) against the others.
    ``logits`` and ``targets`` ``(B, maps, h, w)``."""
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
    logits ``(B, maps, h, w)`` of the last such pass (:meth:`forward`), one
    channel per map (``train.fall_map_classes``: the fall's alone, 1, or
    also those of :data:`MAP_CLASSES`' other things in the crop).

    The hook stays on ``model`` until :meth:`remove`: a ``copy.deepcopy`` of
    the model (an EMA copy) carries it too, and its passes would overwrite
    the features; remove the hook, or copy before the head is made."""

    def __init__(self, model: nn.Module, layer: str, input_shape: tuple[int, int, int], maps: int = 1) -> None:
        super().__init__()
        if not (isinstance(maps, int) and maps >= 1):
            raise ValueError(f"FallMapHead: maps must be an integer >= 1, got {maps!r}")
        self.layer, channels, self.size = fall_map_tap(model, layer, input_shape)
        self.conv = nn.Conv2d(channels, maps, 1)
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
    ``forward(x)`` -> ``(logits (B, classes), fall-map logits (B, maps, h, w))``."""

    def __init__(self, model: nn.Module, head: FallMapHead) -> None:
        super().__init__()
        self.model, self.head = model, head

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        logits = self.model(x)
        return logits, self.head()


__all__ = ["MAP_CLASSES", "FallMapHead", "WithFallMap", "fall_map", "fall_map_loss", "fall_map_tap",
           "fall_map_targets", "map_channels", "scene_map"]
