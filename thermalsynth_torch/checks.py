"""Input checks shared by the pipeline stages.

Every public stage function (shader, post-processing, compositing, warp)
rejects NaN and Inf inputs with :class:`NonFiniteError` naming the argument,
instead of letting one bad pixel turn a whole sample (or a training batch) into
NaN. Nothing is sanitised silently. On CUDA a check is one reduction and one
host synchronisation per call; on CPU it costs a sum over the input.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor


class NonFiniteError(ValueError):
    """An input holds NaN or Inf values."""


def require_finite(name: str, x: Tensor | np.ndarray | float | int | None) -> None:
    """Raise :class:`NonFiniteError` when ``x`` (tensor, array or number) holds NaN or Inf.

    The message names ``name``, how many values are bad and the index of the
    first one. Integer and bool inputs are finite by type and pass for free.
    """
    if x is None or isinstance(x, (bool, int)):
        return
    if isinstance(x, float):
        if not math.isfinite(x):
            raise NonFiniteError(f"{name}: {x} is NaN or Inf; expected a finite value")
        return
    if isinstance(x, Tensor):
        if not (x.is_floating_point() or x.is_complex()):
            return
        x = x.detach()
        # NaN and Inf survive a sum (Inf - Inf is NaN), and a sum is ~30x faster
        # than torch.isfinite on CPU; only a non-finite sum (or an overflow of
        # huge finite values) pays for the exact per-element test.
        acc = torch.float32 if x.dtype in (torch.float16, torch.bfloat16) else None
        if bool(torch.isfinite(x.sum(dtype=acc))):
            return
        bad = ~torch.isfinite(x)
        if not bool(bad.any()):
            return
        count, first = int(bad.sum()), tuple(int(i) for i in torch.nonzero(bad)[0].tolist())
    else:
        arr = np.asarray(x)
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.complexfloating)):
            return
        with np.errstate(over="ignore", invalid="ignore"):
            if np.isfinite(arr.sum(dtype=np.float32 if arr.dtype == np.float16 else None)):
                return
        bad = ~np.isfinite(arr)
        if not bad.any():
            return
        count, first = int(bad.sum()), tuple(int(i) for i in np.argwhere(bad)[0])
    total = int(bad.numel()) if isinstance(bad, Tensor) else int(bad.size)
    where = f" (first at index {first})" if first else ""
    raise NonFiniteError(f"{name}: {count} of {total} values are NaN or Inf{where}; expected finite values")


__all__ = ["NonFiniteError", "require_finite"]
