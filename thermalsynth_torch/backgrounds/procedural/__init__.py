"""Embedded procedural harbour backgrounds: no download, no data files.

A stand-in for the LTD temporal-median backgrounds of the paper (section 3.1)
that draws the default LTD camera view (Aalborg harbour front, 384x288, white =
warm) from a handful of random numbers per clip:

* a far-background band (buildings across the harbour with window blocks, a
  dark sky strip, the bright housing bar along the top edge);
* the quay surface right of the stone edge (asphalt, subtle grain, paving lines
  drawn in ground-plane metres so that they converge in perspective, boxes and
  ground lamps), the sloping quay-wall strip left of the edge;
* the water left of the edge: a sum of travelling wave components laid out in
  ground-plane metres, advanced by ``omega * dt`` (deep-water dispersion,
  ``dt = 1 s`` between frames, the paper's 1 FPS sampling), anti-aliased per
  pixel, plus unresolved far-field ripple streaks and specular glints;
* a lamp pole, wires, the railing at the bottom, per-frame sensor noise, slight
  vignetting, and a per-clip global level/contrast (night or day, warm or cold
  water).

Everything is in 8-bit levels (0..255). One clip is a pure function of its
random generator, so :class:`ProceduralHarbourSource` clip ``i`` depends only
on ``(seed, i, n_frames, frame_size)``. The static layer is drawn once per clip;
each frame only re-renders the water pixels and adds noise, which keeps a
3-frame 384x288 clip at about 13 ms on one CPU core (~10 ms static layer,
~1.2 ms per frame).

The levels and contrasts were tuned against four real LTD frames (see
``benchmarks/procedural_vs_ltd.py`` and ``docs/backgrounds.md``); the scene is
a caricature, not a reconstruction: building layout, objects and wires are
random within plausible ranges.

Modules: ``geometry`` (pixel layout, quay-plane homography, region masks),
``conditions`` (generator ranges, sampled weather and time, per-clip levels),
``drawing`` (the static layer), ``water`` (waves, ripples, glints), ``noise``
(smooth noise, sensor noise), ``source`` (one clip, and the source class).
"""
from __future__ import annotations

from .conditions import HarbourConditions, ProceduralParams, sample_conditions
from .geometry import HarbourGeometry, harbour_masks
from .source import ProceduralHarbourSource, procedural_harbour

__all__ = [
    "HarbourGeometry",
    "HarbourConditions",
    "ProceduralParams",
    "ProceduralHarbourSource",
    "procedural_harbour",
    "harbour_masks",
    "sample_conditions",
]
