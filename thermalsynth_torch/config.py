"""One typed configuration tree, loaded from YAML and validated when loaded.

Every section is a frozen dataclass whose fields carry their constraints in
``metadata`` (``ge``/``gt``/``le``/``lt`` bounds, ``choices``, list lengths).
:func:`load_config` merges, in order, the built-in defaults, an optional YAML
file (a path, or the name of a config shipped with the package, see
:func:`shipped_configs`) and ``section.key=value`` overrides, and rejects an
unknown key, a wrong type or an out-of-range value with a :class:`ConfigError`
that names the key, the value and what is allowed.
"""
from __future__ import annotations

import dataclasses
import importlib.resources
import math
import os
import re
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from .postprocess import BLUR_SIGMA_121
from .shader import PAPER_BODY_TEMPERATURE_K


class ConfigError(ValueError):
    """A configuration value that cannot work; the message names key and value."""


def _f(default: Any = dataclasses.MISSING, *, factory: Any = None, **meta: Any) -> Any:
    """A dataclass field with validation metadata (``doc``, bounds, ``choices``)."""
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


# --------------------------------------------------------------------------- sections


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """Pinhole thermal camera of the scene (paper Table 1)."""

    width: int = _f(384, gt=0, doc="image width, pixels")
    height: int = _f(288, gt=0, doc="image height, pixels")
    hfov_deg: float = _f(21.7, gt=0.0, lt=180.0, doc="horizontal field of view, degrees")


@dataclasses.dataclass(frozen=True)
class ShaderConfig:
    """Stefan-Boltzmann thermal shader (paper Eq. 1-4).

    ``material`` names a Table 1 emissivity; ``material_emissivity`` overrides it
    when set. ``blend_factor`` weighs the side named by ``blend_factor_on``:
    with ``color`` (default) eps = f * eps_c + (1 - f) * eps_m.
    """

    temperature_k: float = _f(PAPER_BODY_TEMPERATURE_K, gt=0.0, le=10000.0, doc="body temperature, kelvin")
    material: str = _f("human_skin", doc="named material of Table 1 (see shader.MATERIAL_EMISSIVITY)")
    material_emissivity: float | None = _f(None, ge=0.0, le=1.0, doc="overrides `material`")
    blend_factor: float = _f(0.31, ge=0.0, le=1.0, doc="emissivity blend factor")
    blend_factor_on: str = _f("color", choices=("color", "material"), doc="which emissivity gets the factor")
    gain: float = _f(0.05, ge=0.0, le=100.0, doc="G of Eq. 4, 8-bit levels per W m^-2")
    level: float = _f(20.0, ge=-255.0, le=255.0, doc="L of Eq. 4, 8-bit levels")
    display: str = _f("paper", choices=("paper", "agc"),
                      doc="paper: Eq. 4 on the absolute radiance, screen-composited (Eq. 5); agc: the camera's "
                          "automatic gain, radiance above the scene's air temperature over the frame's median "
                          "level, composited over the background (thermalsynth_torch.display)")


@dataclasses.dataclass(frozen=True)
class PostprocessConfig:
    """Foreground degradation of paper section 3.4 (blur, noise, JPEG)."""

    blur_kernel: int = _f(3, ge=1, le=31, odd=True, doc="Gaussian kernel size, pixels (odd)")
    blur_sigma: float = _f(BLUR_SIGMA_121, ge=0.0, le=10.0, doc="Gaussian sigma, pixels; 0.849 gives [1,2,1]/4")
    noise_amount: float = _f(0.1, ge=0.0, le=1.0, doc="lerp weight of uniform noise on the person")
    noise_low: float = _f(0.0, ge=0.0, le=255.0, doc="lower end of the uniform noise, 8-bit levels")
    noise_high: float = _f(255.0, ge=0.0, le=255.0, doc="upper end of the uniform noise, 8-bit levels")
    jpeg_quality: int = _f(5, ge=1, le=100, doc="JPEG quality 1-100")
    jpeg_backend: str = _f("opencv", choices=("opencv", "kornia"), doc="libjpeg (exact) or kornia (differentiable)")
    roi_margin: int = _f(8, ge=1, le=256, doc="margin around the person box, pixels, before grid alignment")
    use_roi: bool = _f(True, doc="post-process only the person's region of interest")


@dataclasses.dataclass(frozen=True)
class BackgroundConfig:
    """Where background clips come from (paper section 3.1)."""

    source: str = _f("procedural", choices=("procedural", "folder", "stills", "ltd", "mixed"),
                     doc="background source kind (stills: every image of a folder is one clip, repeated T times; "
                         "mixed: the sources of background.mix)")
    path: str | None = _f(None, doc="folder of frames (folder, stills) or extracted cache (ltd)")
    n_clips: int = _f(256, gt=0, doc="number of procedural clips")
    frame_interval_s: float = _f(1.0, gt=0.0, le=10.0,
                                 doc="seconds between procedural frames: 1 = the paper's 1 FPS medians, "
                                     "0.04 = consecutive frames of the 25 FPS video the real test sets are cut from")
    seed: int = _f(0, ge=0, doc="seed of the procedural backgrounds")
    reuse: int = _f(1, ge=1, le=1024,
                    doc="source procedural (others ignore it, as they do n_clips): consecutive samples (index // "
                        "reuse) share one background draw, so that a worker whose index blocks (the Dataset's "
                        "block; train.py: the batch size) are a multiple of it makes each background once "
                        "(1: a draw per sample)")
    disjoint_splits: bool = _f(False, doc="source procedural (others ignore it): each split (train, val, test) "
                                          "draws its backgrounds from its own third of the n_clips indices, so "
                                          "that no test background is ever trained on (false: every split draws "
                                          "from all of them)")
    look: str = _f("v1", choices=("v1", "measured"),
                   doc="procedural water look: v1 (the generator tuned by eye on four frames, the paper presets) or "
                       "measured (finer chop, point glints, broken contour glints: covers the measured real range, "
                       "docs/backgrounds.md)")
    scene_reflection: tuple = _f((0.0, 0.0), range=True, ge=0.0, le=2.0,
                                 doc="procedural: strength range of the far scene mirrored on the water, drawn per "
                                     "clip (1 = water's Fresnel reflectance at 10 um at each pixel's viewing angle, "
                                     "20 % near to 70 % far; [0, 0]: none, every clip as before)")
    mix: tuple = _f((), mix=True,
                    doc="for source: mixed, a list of [source, weight] (procedural) or [source, weight, path] "
                        "(folder, stills, ltd): the share of clips each gives is its weight over the sum")


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """What the real camera adds to the whole clip (``thermalsynth_torch.sensor``):
    shake and drift of the frame, automatic-gain breathing, tone, sensor and
    fixed-pattern noise, blur and compression. Off (``enabled: false``) it
    draws nothing and changes nothing (the paper presets). Every range is
    ``[min, max]``, drawn uniformly per clip (gamma log-uniformly)."""

    enabled: bool = _f(False, doc="apply the sensor model to every clip")
    still_ratio: float = _f(0.25, ge=0.0, le=1.0, doc="share of clips with no shake at all")
    pointing_px: float = _f(1.5, ge=0.0, le=20.0,
                            doc="pointing offset shared by a clip's frames, uniform in +-this, pixels per axis")
    drift_px: float = _f(0.3, ge=0.0, le=10.0, doc="steady drift, uniform in +-this per frame, pixels per axis")
    jitter_px: float = _f(0.6, ge=0.0, le=10.0,
                          doc="per-frame shake: Gaussian, std uniform in [0, this], pixels per axis")
    gain_jitter: float = _f(0.02, ge=0.0, le=0.5, doc="automatic-gain breathing: relative gain std per frame")
    offset_jitter: float = _f(2.0, ge=0.0, le=50.0, doc="automatic-gain breathing: offset std per frame, 8-bit levels")
    brightness: tuple = _f((-12.0, 12.0), range=True, ge=-128.0, le=128.0, doc="clip brightness offset, 8-bit levels")
    contrast: tuple = _f((0.8, 1.25), range=True, gt=0.0, le=4.0, doc="clip contrast about level 128")
    gamma: tuple = _f((0.8, 1.25), range=True, gt=0.0, le=4.0, doc="clip display gamma (log-uniform)")
    noise_sigma: tuple = _f((0.5, 4.0), range=True, ge=0.0, le=64.0,
                            doc="temporal sensor noise std, 8-bit levels, new in every frame")
    fpn_sigma: tuple = _f((0.0, 1.5), range=True, ge=0.0, le=64.0,
                          doc="fixed-pattern noise (column and row offsets) std, 8-bit levels")
    blur_sigma: tuple = _f((0.0, 0.7), range=True, ge=0.0, le=5.0, doc="optics blur std, pixels of the crop")
    jpeg_ratio: float = _f(0.5, ge=0.0, le=1.0, doc="share of clips compressed by the recorder")
    jpeg_quality: tuple = _f((40.0, 95.0), range=True, ge=1.0, le=100.0, doc="recorder JPEG quality range")


@dataclasses.dataclass(frozen=True)
class WarpConfig:
    """Perspective warp of the water polygon (paper section 4.3).

    ``polygon`` lists the corners (x, y) in image pixels, clockwise from the
    top-left: top-left, top-right, bottom-right, bottom-left. The output is
    ``height`` x ``width`` pixels (185 x 115 for the LTD view: the water
    trapezoid is taller than wide).
    """

    polygon: tuple = _f(
        ((0.0, 106.0), (55.2, 106.0), (127.5, 287.0), (0.0, 287.0)),
        length=4,
        item_length=2,
        doc="water polygon corners (x, y), pixels",
    )
    height: int = _f(185, gt=1, doc="output height, pixels")
    width: int = _f(115, gt=1, doc="output width, pixels")
    backend: str = _f("opencv", choices=("opencv", "kornia"),
                      doc="warp of the samples: opencv (cv2.warpPerspective, the reference; 0.4 ms per clip) or "
                          "kornia (within 0.007 levels; 1.2 ms on one CPU core)")


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """The 3D harbour scene matched to the real camera (paper 3.2).

    World frame: metres, quay surface Z = 0 for X >= 0, stone edge X = 0,
    water X < 0 with its surface ``drop_m`` below the quay, Y along the quay.
    The camera pose is solved by plane-PnP from ``image_points`` (pixels) and
    ``ground_points`` (quay-plane metres); another harbour is another YAML.
    """

    image_points: tuple = _f(((100.0, 216.0), (68.0, 144.0), (258.0, 132.0), (320.0, 154.0)),
                             min_length=4, item_length=2, doc="image pixels (x, y) of the ground points")
    ground_points: tuple = _f(((0.0, 15.0), (0.0, 54.6), (12.8, 50.1), (12.4, 33.1)),
                              min_length=4, item_length=2, doc="quay-plane metres (X, Y)")
    solve_focal: bool = _f(True, doc="also solve the focal length (lowers the reprojection error)")
    drop_m: float = _f(2.5, gt=0.0, le=30.0, doc="quay surface to water surface, metres")
    wall_batter_m: float = _f(0.5, ge=0.0, le=10.0, doc="how far the quay wall's foot lies beyond the edge, metres")
    render_roi: bool = _f(True, doc="rasterise only the person's projected box (bit-identical to the full frame, "
                                    "4.6 instead of 7.1 ms per frame); false renders the full frame (the reference)")
    quay_y_range: tuple = _f((12.0, 58.0), range=True, doc="[Y min, Y max] of the quay where people appear, metres")
    occluder_polygons: tuple = _f(
        (
            ((172.0, 0.0), (189.0, 0.0), (198.0, 288.0), (178.0, 288.0)),  # lamp pole
            ((0.0, 274.0), (140.0, 268.0), (140.0, 281.0), (0.0, 287.0)),  # railing, bottom left
        ),
        doc="image-space polygons (pixels) of near occluders (pole, railing) over real backgrounds",
        points_of_points=True,
    )


@dataclasses.dataclass(frozen=True)
class PeopleConfig:
    """Bodies, clothing and their thermal parameters (part-based shading)."""

    preset: str = _f("part_based", choices=("part_based", "paper", "insulated"),
                     doc="paper: uniform emissivity 0.972 and 300.5 K on the whole figure; part_based: skin and "
                         "clothing temperatures from the ranges below; insulated: from the clip's air temperature "
                         "through the clothing's insulation, wet parts cooling after entry, mannequins "
                         "(thermalsynth_torch.display)")
    skin_temperature_k: float = _f(306.0, gt=0.0, le=400.0, doc="bare skin (head, hands), kelvin")
    clothing_temperature_k: tuple = _f((298.0, 303.0), range=True, gt=0.0, le=400.0,
                                       doc="[min, max] clothing surface temperature, kelvin")
    clothing_emissivity: tuple = _f((0.75, 0.95), range=True, ge=0.0, le=1.0,
                                    doc="[min, max] clothing emissivity (cotton 0.95; textiles 0.7-0.83)")
    skin_emissivity: float = _f(0.95, ge=0.0, le=1.0, doc="Table 1 human skin")
    lod: str = _f("auto", doc="mesh level of detail: auto (by projected size) or a topology name")
    contrast_range: tuple = _f((1.0, 1.0), range=True, gt=0.0, le=20.0,
                               doc="[min, max] per-clip multiplier of the shader gain G (log-uniform): people from "
                                   "faint to saturated; [1, 1] draws nothing")
    clothing_clo_cold: tuple = _f((1.5, 3.0), range=True, ge=0.0, le=6.0,
                                  doc="insulated: [min, max] clothing insulation at -10 C air and below, clo")
    clothing_clo_warm: tuple = _f((0.3, 1.0), range=True, ge=0.0, le=6.0,
                                  doc="insulated: [min, max] clothing insulation at 25 C air and above, clo "
                                      "(linear in between)")
    mannequin_ratio: float = _f(0.0, ge=0.0, le=1.0,
                                doc="insulated: share of fall clips with a mannequin at air temperature instead of "
                                    "a person (still a fall); 0 draws nothing")
    mannequin_offset_k: tuple = _f((-3.0, 3.0), range=True, ge=-30.0, le=30.0,
                                   doc="mannequin surface minus air temperature, kelvin")
    mannequin_emissivity: tuple = _f((0.85, 0.95), range=True, ge=0.0, le=1.0,
                                     doc="mannequin emissivity (plastics, fabric)")
    mannequin_articulation: tuple = _f((0.0, 0.4), range=True, ge=0.0, le=1.0,
                                       doc="how far a mannequin's limbs follow the fall's motion: 0 rigid "
                                           "(the rest pose in every frame), 1 the person's full motion")
    wet_time_constant_s: tuple = _f((1.0, 4.0), range=True, gt=0.0, le=600.0,
                                    doc="insulated: time constant of the cooling after the body enters the water, s")
    wet_residual: tuple = _f((0.2, 0.5), range=True, ge=0.0, le=1.0,
                             doc="insulated: fraction of the dry-minus-water temperature a wet surface keeps")
    bystander_ratio: float = _f(0.0, ge=0.0, le=1.0,
                                doc="share of clips with a person that also show 1..max_bystanders other people on "
                                    "the quay (motion.no_fall_kinds), drawn in the same pass; the label is the main "
                                    "person's; 0 draws nothing")
    max_bystanders: int = _f(3, ge=1, le=16, doc="most bystanders in one clip")
    reflections: bool = _f(False, doc="people above the water show mirrored in it (needs shader.display: agc)")
    water_reflectance: tuple = _f((0.05, 0.25), range=True, ge=0.0, le=1.0,
                                  doc="share of a person's contrast its reflection shows (1 - the water's "
                                      "emissivity at the camera's grazing angle), per clip")
    body_pool: int = _f(0, ge=0, le=100000,
                        doc="phenotypes (rest bodies) per pool generation that clips share, so a body is built "
                            "once per generation instead of once per person (thermalsynth_torch.body_pool); "
                            "0: every person draws a fresh phenotype")
    body_pool_refresh: int = _f(2000, ge=1, doc="clips (sample indices) per body-pool generation: sample i uses "
                                                "generation i // body_pool_refresh")


@dataclasses.dataclass(frozen=True)
class MotionConfig:
    """Motions and their sampling."""

    frame_interval_s: float = _f(0.04, gt=0.0, le=5.0,
                                 doc="time between the frames of a clip, seconds (0.04: consecutive 25 FPS frames, "
                                     "as the real test sets stack them)")
    fall_ratio: float = _f(0.5, ge=0.0, le=1.0, doc="share of fall (label 1) clips")
    empty_ratio: float = _f(0.2, ge=0.0, le=1.0, doc="share of no-fall clips with no person")
    fall_kinds: tuple = _f(("trip_topple", "slip_backwards", "jump_feet_first", "dive_head_first",
                            "stumble_sideways"), names=True, doc="fall motions to sample")
    no_fall_kinds: tuple = _f(("walk", "run", "stand", "sit_edge", "lean_over", "walk_near_edge"), names=True,
                              doc="no-fall motions with a person")
    # Ranges (the same names, units and bounds as motion.MotionParams, which copies them:
    # MotionParams.from_config)
    walk_speed_range_m_s: tuple = _f((1.0, 1.8), range=True, ge=0.1, le=3.0,
                                     doc="[min, max] walking speed (walk, walk_near_edge, trips, stumbles), m/s")
    run_speed_range_m_s: tuple = _f((2.5, 5.0), range=True, ge=1.5, le=10.0, doc="[min, max] running speed, m/s")
    walk_cadence_range_steps_s: tuple = _f((1.8, 2.0), range=True, ge=0.5, le=4.0,
                                           doc="walking cadence at the slowest and fastest walking speed, steps/s "
                                               "(x sqrt(1.75 m / height))")
    run_cadence_range_steps_s: tuple = _f((2.8, 3.2), range=True, ge=1.5, le=5.0,
                                          doc="running cadence at the slowest and fastest running speed, steps/s")
    jump_speed_range_m_s: tuple = _f((2.0, 4.0), range=True, ge=0.5, le=10.0,
                                     doc="[min, max] take-off speed of jumps and dives, m/s (x sqrt(height / 1.75 m) "
                                         "below 1.75 m)")
    jump_elevation_range_deg: tuple = _f((15.0, 55.0), range=True, ge=0.0, le=80.0,
                                         doc="[min, max] take-off direction above the horizontal, jumps, degrees")
    dive_elevation_range_deg: tuple = _f((5.0, 35.0), range=True, ge=-30.0, le=80.0,
                                         doc="[min, max] take-off direction above the horizontal, dives, degrees")
    jump_entry_pitch_range_deg: tuple = _f((-15.0, 20.0), range=True, ge=-45.0, le=60.0,
                                           doc="[min, max] body pitch at water entry, jumps (0: upright), degrees")
    dive_entry_pitch_range_deg: tuple = _f((100.0, 170.0), range=True, ge=45.0, le=200.0,
                                           doc="[min, max] body pitch at water entry, dives (90: horizontal, "
                                               "180: head down), degrees")
    float_depth_range: tuple = _f((0.25, 0.35), range=True, ge=0.1, le=0.5,
                                  doc="[min, max] depth of the centre of mass under the surface when floating, "
                                      "fraction of the body height")
    after_entry_weight: float = _f(0.0, ge=0.0, le=1.0,
                                   doc="share of fall clips in the after-entry phase (the body afloat, "
                                       "after_entry_s after the centre of mass entered the water); the other fall "
                                       "clips keep mid_air : splash = 0.5 : 0.3. 0: none (the paper's)")
    fall_window: str = _f("phase", choices=("phase", "full"),
                          doc="which frames of a fall a clip shows: phase, the frames around one moment of the "
                              "phase drawn (mid-air, splash, after entry); full, the whole fall from 0-0.5 s "
                              "before its onset on, as far as clip.n_frames reach (long clips: footage of a fall "
                              "for benchmarks/fall_alarms.py)")
    after_entry_s: tuple = _f((1.4, 5.7), range=True, ge=0.1, le=60.0,
                              doc="[min, max] of the after-entry duration drawn per clip, seconds after the centre "
                                  "of mass entered the water: the frames lie in [0.1 s, duration]. Default: the 22 "
                                  "harbour mannequin falls of jagob/harborfront-vad (2.28-6.24 s from the edge) "
                                  "minus 0.5-0.9 s from the edge to the entry")


@dataclasses.dataclass(frozen=True)
class DatasetConfig:
    """The streaming dataset."""

    min_visible_px: int = _f(12, ge=1, doc="warped water-region pixels of the person for a visible fall")
    min_visible_contrast: float = _f(0.0, ge=0.0, le=255.0,
                                     doc="8-bit levels by which min_visible_px of the person's warped pixels must "
                                         "change the background (post-processed and composited) in one frame for a "
                                         "visible fall; 0: off, pixels alone (the paper's rule); faint falls are "
                                         "redrawn, so raise max_resample with it (the shipped configs: 16 levels, "
                                         "200 tries)")
    max_resample: int = _f(20, ge=1, le=1000, doc="tries to draw a fall that is visible before giving up")
    after_entry_windows: int = _f(1, ge=1, le=100,
                                  doc="frame windows of one after-entry fall tried (each a try of max_resample) "
                                      "before a new fall is drawn when the body is not visible enough; 1: "
                                      "every try a new fall")
    keep_fall_phase: bool = _f(False, doc="a fall redrawn because it is not visible (too small, hidden, faint) "
                                          "keeps the phase of its first draw, so that the clips deliver the "
                                          "phase shares drawn (motion.after_entry_weight of the falls after "
                                          "entry), for the first half of max_resample tries (then drawn anew: "
                                          "a phase that cannot show against this background); false: every try "
                                          "draws its phase anew, and the phases seen least often (after entry) "
                                          "are delivered less often than drawn")
    generation_batch: int = _f(16, ge=1, le=256,
                               doc="consecutive samples a worker generates together, their bodies skinned in one "
                                   "anny call per round of tries (thermalsynth_torch.blocks); the samples and their "
                                   "order are the same for any value; 1: one sample at a time; memory grows "
                                   "with it: up to 8x as many finished samples wait behind a slow one (+121 MiB "
                                   "per worker at 16 without meta; with return_meta each also holds its "
                                   "full-frame masks, ~1.3 MB)")
    background_cache: int = _f(256, ge=0, le=100000,
                               doc="background clips kept per worker (LRU; 256 procedural clips ~ 85 MB)")
    epoch_size: int = _f(138000, ge=1, doc="samples per epoch (paper: 69,000 per class)")
    train_overrides: tuple = _f((), names=True,
                                doc="'section.key=value' overrides the training split's clips are made with, "
                                    "on top of the rest of the config (Config.for_split): a training mix "
                                    "other than the one validated and tested on, e.g. more hard negatives; "
                                    "not the sections that fix the sample's shape or the run (seed, train, "
                                    "eval, demo, clip, warp) nor dataset.epoch_size / train_overrides")


@dataclasses.dataclass(frozen=True)
class ClipConfig:
    """The samples: how many consecutive frames are stacked as channels."""

    n_frames: int = _f(3, ge=1, le=256, doc="frames per sample (the model's input channels: 3); longer clips, up to "
                                           "256 (10 s at 25 FPS), are footage for alarm benchmarks "
                                           "(motion.fall_window: full)")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Training protocol (paper 4.3). Momentum and weight decay are our choice
    (the paper states only SGD, lr 1e-3, batch 32, 20 epochs)."""

    model: str = _f("alexnet", doc="alexnet, resnet18, or a dotted path to an nn.Module factory")
    num_classes: int = _f(2, ge=2, doc="output classes")
    weights: str | None = _f(None, doc="local weights file for the backbone (never downloaded)")
    optimizer: str = _f("sgd", choices=("sgd", "adamw"), doc="sgd (the paper's) or adamw")
    lr: float = _f(1e-3, gt=0.0, le=10.0, doc="learning rate (the peak of a onecycle schedule)")
    lr_schedule: str = _f("constant", choices=("constant", "onecycle"),
                          doc="constant (the paper's) or onecycle: cosine warm-up from lr/25 over the first "
                              "warmup_fraction of all steps, then cosine decay to lr/250000 (as "
                              "torch.optim.lr_scheduler.OneCycleLR)")
    warmup_fraction: float = _f(0.15, gt=0.0, lt=1.0, doc="share of the steps spent warming up (onecycle)")
    momentum: float = _f(0.9, ge=0.0, lt=1.0, doc="SGD momentum (sgd only)")
    weight_decay: float = _f(0.0, ge=0.0, le=1.0, doc="L2 weight decay (sgd) or decoupled decay (adamw)")
    batch_size: int = _f(32, ge=1, le=65536, doc="samples per step (per process under DDP)")
    epochs: int = _f(20, ge=1, doc="epochs of dataset.epoch_size samples")
    passes: int | str = _f(1, ge=1, le=100, or_auto=True,
                           doc="training passes over each epoch's samples: the first streams them from the "
                               "generator and keeps them in memory (uint8, like the validation set), the others "
                               "replay them reshuffled; more than 1 trades fresh samples for speed where the "
                               "generator limits. auto: every fresh batch is trained on as it arrives and, while "
                               "the next one is not ready, the step trains on batches drawn from the epoch's "
                               "store, at most max_passes uses per clip on average (thermalsynth_torch.trainer)")
    max_passes: int = _f(8, ge=1, le=100, doc="passes: auto: at most this many steps per fresh batch (the first "
                                              "on the batch itself, the rest replayed); not read where "
                                              "replays_per_fresh is set")
    replays_per_fresh: int | None = _f(None, ge=0, le=99,
                                       doc="passes: auto: exactly this many replayed steps after every fresh "
                                           "batch but the epoch's last (replays_per_fresh x (fresh steps - 1) an "
                                           "epoch), so the run's steps do not depend on how fast the machine "
                                           "makes clips (the step waits for the generator where it is slower; "
                                           "the same steps on any machine); null: as many as fit while the "
                                           "next fresh batch is made, at most max_passes - 1")
    augment_gain: tuple = _f((1.0, 1.0), range=True, gt=0.0, le=4.0,
                             doc="photometric jitter of every training step's clips (thermalsynth_torch.augment): "
                                 "gain, log-uniform per clip and use; [1, 1] with the two below: off")
    augment_gamma: tuple = _f((1.0, 1.0), range=True, gt=0.0, le=4.0,
                              doc="photometric jitter: gamma, log-uniform per clip and use")
    augment_offset: tuple = _f((0.0, 0.0), range=True, ge=-128.0, le=128.0,
                               doc="photometric jitter: offset, uniform per clip and use, 8-bit levels")
    fall_map_weight: float = _f(0.0, ge=0.0, le=100.0,
                                doc="weight of the auxiliary fall-map loss (thermalsynth_torch.fall_map): a 1x1 "
                                    "convolution on the features of one layer (fall_map_layer) predicts which "
                                    "cells of the water crop hold the falling person's pixels, supervised by the "
                                    "sample's own mask; used in training only (the saved model is the detector "
                                    "alone); 0: off, the paper's cross-entropy only")
    fall_map_layer: str = _f("auto", doc="fall_map_weight > 0: the module whose output the fall map is read "
                                         "from, by its name in the detector (e.g. backbone.19); auto: the last "
                                         "module whose output is at least 1/8 of the input's height and width")
    fall_map_pos_weight: float = _f(10.0, gt=0.0, le=1000.0,
                                    doc="fall_map_weight > 0: weight of the person's cells against the others in "
                                        "the fall map's binary cross-entropy (a person covers a few of some 300)")
    fall_map_classes: tuple = _f(("fall",), names=True,
                                 doc="fall_map_weight > 0: the maps the head predicts, one channel each, from "
                                     "the sample's scene map (thermalsynth_torch.fall_map.MAP_CLASSES: fall, "
                                     "person (people not falling), gull, floating, boat, glint); [fall]: the "
                                     "fall map alone")
    val_size: int = _f(34596, ge=2, doc="fixed synthetic validation samples (paper: 17,298 per class)")
    test_size: int = _f(2000, ge=0, doc="synthetic test samples evaluated after training (0: skip)")
    test_checkpoint: str = _f("best", choices=("best", "last"),
                              doc="the model the test and the real-background scoring take: best (best.pt, the "
                                  "best validation accuracy; the paper's protocol) or last (last.pt, the end of "
                                  "the schedule: where a small validation split cannot tell epochs apart)")
    num_workers: int = _f(2, ge=0, le=256, doc="DataLoader workers per process")
    device: str = _f("auto", doc="auto, cpu, cuda or cuda:N")
    amp: bool = _f(False, doc="mixed precision: float16 autocast with loss scaling on CUDA, bfloat16 autocast on CPU")
    channels_last: bool = _f(False, doc="channels_last memory format of the model and its input (on a CPU 0.52-0.72x "
                                        "the time of small_cnn's training step, 0.77-0.90x ResNet-18's and AlexNet's: "
                                        "benchmarks/train_step.py); torch's CPU batch norm then computes its batch "
                                        "variance less exactly (README, 'What is approximate')")
    torch_threads: int | str = _f("auto", ge=1, le=4096, or_auto=True,
                                  doc="intra-op threads of the training process (its steps, validation and "
                                      "scoring; the DataLoader workers have one each); auto: on a CPU device "
                                      "the cores this process may use (divided among the ranks of one node) "
                                      "less train.num_workers, at least 1, so the step does not fight the "
                                      "workers for the cores; on CUDA torch's default")
    out_dir: str = _f("runs/default", doc="checkpoints, logs and the resolved config")
    log_every: int = _f(20, ge=1, doc="steps between progress-bar updates of loss and accuracy")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Evaluation on real footage (paper 4.1-4.2)."""

    threshold: float = _f(0.5, ge=0.0, le=1.0,
                          doc="fall probability at or above which a clip is a fall, in [0, 1]: evaluate.py, the "
                              "real-background report, and a training run's own validation and test split")
    target_sensitivity: float | None = _f(None, gt=0.0, le=1.0,
                                          doc="pick the threshold reaching this sensitivity on val")
    stride: int = _f(1, ge=1, doc="frames between three-frame stacks of a sequence")
    batch_size: int = _f(64, ge=1, doc="clips per forward pass")
    real_backgrounds: str | None = _f(None, doc="folder of real stills: after training, score the test split "
                                                "composited onto them, still and shaken "
                                                "(thermalsynth_torch.realeval); a relative path is read from the "
                                                "folder the run starts in; null: skip")
    real_samples: int = _f(1000, ge=1, doc="test-split samples per real-background condition")


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """The background and compositing demo (``python -m thermalsynth_torch.demo``)."""

    n_samples: int = _f(8, ge=1, le=256, doc="samples on the contact sheet")
    out: str = _f("demo_out", doc="output folder")


@dataclasses.dataclass(frozen=True)
class RipplesConfig:
    """The water's answer to a fall (``thermalsynth_torch.ripples``): a splash
    at the entry point, rings spreading from it, weak rings of the bobbing
    body; additive 8-bit levels on the water pixels. Off it draws nothing."""

    enabled: bool = _f(False, doc="add the splash and ripples to fall clips whose body has entered the water")
    wavelength_m: tuple = _f((0.2, 0.8), range=True, gt=0.02, le=20.0, doc="ring wavelength, metres (log-uniform)")
    ring_amplitude_levels: tuple = _f((3.0, 15.0), range=True, ge=0.0, le=50.0,
                                      doc="ring level amplitude at the start, 8-bit levels")
    splash_amplitude_levels: tuple = _f((15.0, 40.0), range=True, ge=0.0, le=50.0,
                                        doc="splash level amplitude, 8-bit levels")
    splash_diameter_m: tuple = _f((1.0, 3.0), range=True, gt=0.05, le=20.0, doc="splash diameter, metres")
    splash_duration_s: tuple = _f((0.3, 1.0), range=True, gt=0.01, le=10.0, doc="splash fade time, seconds")
    bob_period_s: tuple = _f((1.0, 2.5), range=True, gt=0.2, le=20.0, doc="period of the bobbing rings, seconds")
    bob_amplitude_levels: tuple = _f((0.5, 3.0), range=True, ge=0.0, le=50.0,
                                     doc="bobbing ring level amplitude, 8-bit levels")


@dataclasses.dataclass(frozen=True)
class DistractorConfig:
    """Hard negatives in the water crop (``thermalsynth_torch.distractors``): gulls,
    floating objects, boats, sun glints. ``<kind>_probability`` is the share of
    clips with one to ``max_per_clip`` objects of that kind; all 0 (the
    built-in default, the paper presets) draws nothing. Ranges ``[min, max]``
    are drawn uniformly per object; contrasts are 8-bit levels over the
    object's local background."""

    gull_probability: float = _f(0.0, ge=0.0, le=1.0, doc="share of clips with gulls")
    floating_probability: float = _f(0.0, ge=0.0, le=1.0, doc="share of clips with floating debris, balls, buoys")
    boat_probability: float = _f(0.0, ge=0.0, le=1.0, doc="share of clips with small boats")
    glint_probability: float = _f(0.0, ge=0.0, le=1.0, doc="share of clips with clusters of sun glints")
    max_per_clip: int = _f(2, ge=1, le=16, doc="most objects of one kind in a clip (1 to this, uniform)")
    gull_span_m: tuple = _f((0.9, 1.5), range=True, gt=0.0, le=3.0,
                            doc="gull wing span, metres (herring gull 1.2-1.5, black-headed gull 0.9-1.1)")
    gull_speed_m_s: tuple = _f((5.0, 15.0), range=True, ge=0.5, le=40.0,
                               doc="flying gull speed, m/s (landing: the lower half)")
    gull_altitude_m: tuple = _f((0.5, 6.0), range=True, ge=0.0, le=50.0,
                                doc="flying gull height over the water, metres (kept under the camera)")
    gull_land_ratio: float = _f(0.25, ge=0.0, le=1.0, doc="share of gulls gliding down and landing")
    gull_sit_ratio: float = _f(0.25, ge=0.0, le=1.0, doc="share of gulls sitting on the water (the rest fly)")
    gull_contrast: tuple = _f((30.0, 120.0), range=True, ge=-255.0, le=255.0, doc="gull body contrast, levels")
    floating_size_m: tuple = _f((0.2, 1.0), range=True, gt=0.0, le=5.0, doc="floating object size, metres")
    floating_drift_m_s: tuple = _f((0.0, 0.5), range=True, ge=0.0, le=5.0, doc="floating drift speed, m/s")
    floating_contrast: tuple = _f((-15.0, 25.0), range=True, ge=-255.0, le=255.0,
                                  doc="floating object contrast, levels (near water temperature)")
    floating_ambient_ratio: float = _f(0.0, ge=0.0, le=1.0,
                                       doc="share of floating objects shown by the camera's display at a temperature "
                                           "between the air's and the water's, like a cold mannequin afloat, instead "
                                           "of at floating_contrast over the water (needs shader.display: agc)")
    floating_ambient_mix: tuple = _f((0.0, 1.0), range=True, ge=0.0, le=1.0,
                                     doc="where such an object's temperature lies: air's (0) to water's (1)")
    floating_ambient_gain: tuple = _f((0.5, 2.0), range=True, gt=0.0, le=10.0,
                                      doc="such an object's multiplier of the display gain, log-uniform "
                                          "(as people.contrast_range gives people and mannequins)")
    boat_length_m: tuple = _f((3.0, 6.0), range=True, gt=0.5, le=30.0, doc="boat length, metres")
    boat_speed_m_s: tuple = _f((1.0, 4.0), range=True, ge=0.0, le=20.0, doc="boat speed, m/s")
    boat_hot_contrast: tuple = _f((40.0, 150.0), range=True, ge=-255.0, le=255.0,
                                  doc="boat engine and people contrast, levels")
    boat_hull_contrast: tuple = _f((-10.0, 15.0), range=True, ge=-255.0, le=255.0, doc="boat hull contrast, levels")
    boat_wake_contrast: tuple = _f((-20.0, 30.0), range=True, ge=-255.0, le=255.0,
                                   doc="boat wake contrast at the stern, levels (fades behind)")
    glint_size_px: tuple = _f((1.0, 3.0), range=True, gt=0.0, le=10.0, doc="glint diameter, pixels")
    glint_count: tuple = _f((5.0, 40.0), range=True, ge=1.0, le=500.0, doc="glints per cluster")
    glint_cluster_radius_m: tuple = _f((0.5, 4.0), range=True, gt=0.0, le=50.0,
                                       doc="glint cluster radius (std x 2 of the offsets), metres")
    glint_on_probability: float = _f(0.5, gt=0.0, le=1.0, doc="chance that a glint shines in a frame")
    glint_contrast: tuple = _f((40.0, 150.0), range=True, ge=-255.0, le=255.0, doc="glint contrast, levels")

    def __post_init__(self) -> None:
        if self.gull_land_ratio + self.gull_sit_ratio > 1.0:
            raise ConfigError(f"distractors.gull_sit_ratio: {self.gull_sit_ratio} plus distractors.gull_land_ratio "
                              f"{self.gull_land_ratio} is above 1")

    @property
    def active(self) -> bool:
        """Any kind switched on (only then does a sample draw distractors)."""
        return any(p > 0.0 for p in (self.gull_probability, self.floating_probability, self.boat_probability,
                                     self.glint_probability))


@dataclasses.dataclass(frozen=True)
class WeatherConfig:
    """Mist and rain over the whole clip (``thermalsynth_torch.weather``), after
    the people, reflections, ripples and distractors and before the sensor
    model; the label is decided before them. Both probabilities 0 (the
    built-in default, the paper presets) draw nothing. Ranges are drawn per
    clip: visibility and rain rate log-uniformly, the rest uniformly. Not
    calibrated against real misty or rainy frames (docs/backgrounds.md)."""

    mist_probability: float = _f(0.0, ge=0.0, le=1.0, doc="share of clips seen through mist")
    mist_visibility_m: tuple = _f((400.0, 4000.0), range=True, ge=50.0, le=100000.0,
                                  doc="meteorological (visible-band) visibility of the mist, metres (log-uniform)")
    mist_lwir_ratio: tuple = _f((0.3, 1.0), range=True, gt=0.0, le=2.0,
                                doc="8-14 um extinction over the visible band's (haze 0.3, fog of large drops 1)")
    mist_restretch: tuple = _f((0.0, 1.0), range=True, ge=0.0, le=1.0,
                               doc="how far the camera's gain restores the frame's span after the mist, 0..1")
    rain_probability: float = _f(0.0, ge=0.0, le=1.0, doc="share of clips with rain on the water")
    rain_rate_mm_h: tuple = _f((0.5, 10.0), range=True, gt=0.0, le=100.0, doc="rain rate, mm/h (log-uniform)")
    rain_levels: tuple = _f((1.0, 4.0), range=True, ge=0.0, le=20.0,
                            doc="the drops' speckle on the water for 1 mm/h at 80 deg incidence, std in 8-bit levels")

    @property
    def active(self) -> bool:
        """Mist or rain switched on (only then does a sample draw its weather)."""
        return self.mist_probability > 0.0 or self.rain_probability > 0.0


@dataclasses.dataclass(frozen=True)
class Config:
    """Root of the configuration tree."""

    seed: int = _f(0, ge=0, doc="master seed")
    camera: CameraConfig = _f(factory=CameraConfig)
    shader: ShaderConfig = _f(factory=ShaderConfig)
    postprocess: PostprocessConfig = _f(factory=PostprocessConfig)
    background: BackgroundConfig = _f(factory=BackgroundConfig)
    warp: WarpConfig = _f(factory=WarpConfig)
    sensor: SensorConfig = _f(factory=SensorConfig)
    clip: ClipConfig = _f(factory=ClipConfig)
    scene: SceneConfig = _f(factory=SceneConfig)
    people: PeopleConfig = _f(factory=PeopleConfig)
    motion: MotionConfig = _f(factory=MotionConfig)
    dataset: DatasetConfig = _f(factory=DatasetConfig)
    train: TrainConfig = _f(factory=TrainConfig)
    eval: EvalConfig = _f(factory=EvalConfig)
    demo: DemoConfig = _f(factory=DemoConfig)
    distractors: DistractorConfig = _f(factory=DistractorConfig)
    ripples: RipplesConfig = _f(factory=RipplesConfig)
    weather: WeatherConfig = _f(factory=WeatherConfig)

    def to_dict(self) -> dict:
        """Plain nested dict (lists for tuples), suitable for YAML/JSON."""
        return _to_plain(self)

    def for_split(self, split: str) -> Config:
        """The config the clips of ``split`` are made with: for ``"train"`` this
        one with ``dataset.train_overrides`` applied (validated at load time),
        itself for every other split and wherever there are none."""
        if split != "train" or not self.dataset.train_overrides:
            return self
        return _with_train_overrides(self)


# --------------------------------------------------------------------------- building


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [_to_plain(v) for v in obj]
    return obj


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_scalar(key: str, value: Any, tp: Any) -> Any:
    """Coerce/verify ``value`` to scalar type ``tp``; int is accepted for float."""
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r} ({type(value).__name__})")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r} ({type(value).__name__})")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r} ({type(value).__name__})")
        return value
    raise ConfigError(f"{key}: unsupported field type {_type_name(tp)}")  # pragma: no cover


def _check_bounds(key: str, value: Any, meta: Mapping[str, Any]) -> None:
    checks = (
        ("ge", lambda v, b: v >= b, ">="),
        ("gt", lambda v, b: v > b, ">"),
        ("le", lambda v, b: v <= b, "<="),
        ("lt", lambda v, b: v < b, "<"),
    )
    allowed = " and ".join(f"{sym} {meta[k]}" for k, _, sym in checks if k in meta)
    for k, ok, _ in checks:
        if k in meta and not ok(value, meta[k]):
            raise ConfigError(f"{key}: {value!r} is out of range; allowed: {allowed}")
    if meta.get("odd") and value % 2 != 1:
        raise ConfigError(f"{key}: {value!r} must be odd")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(map(repr, meta['choices']))}")


def _check_field(key: str, value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    if meta.get("or_auto"):
        if value == "auto":
            return "auto"
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer or 'auto', got {value!r}")
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        tp = args[0]
    if tp is tuple:
        if meta.get("range"):
            return _check_range(key, value, meta)
        if meta.get("names"):
            return _check_names(key, value)
        if meta.get("mix"):
            return _check_mix(key, value)
        if meta.get("points_of_points"):
            if not isinstance(value, (list, tuple)):
                raise ConfigError(f"{key}: expected a list of polygons, got {value!r}")
            return tuple(_check_points(f"{key}[{i}]", v, {"min_length": 3, "item_length": 2})
                         for i, v in enumerate(value))
        return _check_points(key, value, meta)
    value = _check_scalar(key, value, tp)
    _check_bounds(key, value, meta)
    return value


def _check_range(key: str, value: Any, meta: Mapping[str, Any]) -> tuple:
    """``[low, high]`` with ``low <= high``, each within the field's bounds."""
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ConfigError(f"{key}: expected [low, high], got {value!r}")
    lo, hi = (_check_scalar(f"{key}[{i}]", v, float) for i, v in enumerate(value))
    for i, v in enumerate((lo, hi)):
        _check_bounds(f"{key}[{i}]", v, meta)
    if lo > hi:
        raise ConfigError(f"{key}: low {lo} is above high {hi}")
    return (lo, hi)


MIX_SOURCES = ("procedural", "folder", "stills", "ltd")


def _check_mix(key: str, value: Any) -> tuple:
    """``[[source, weight], [source, weight, path], ...]`` -> a tuple of ``(source, weight, path or None)``."""
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f"{key}: expected a list of [source, weight] or [source, weight, path], got {value!r}")
    out = []
    for i, item in enumerate(value):
        k = f"{key}[{i}]"
        if not isinstance(item, (list, tuple)) or len(item) not in (2, 3):
            raise ConfigError(f"{k}: expected [source, weight] or [source, weight, path], got {item!r}")
        src, weight = item[0], _check_scalar(f"{k}[1]", item[1], float)
        if src not in MIX_SOURCES:
            raise ConfigError(f"{k}: unknown source {src!r}; allowed: {', '.join(MIX_SOURCES)}")
        if weight < 0:
            raise ConfigError(f"{k}: weight {weight} is negative")
        path = item[2] if len(item) == 3 else None
        if src != "procedural" and not isinstance(path, str):
            raise ConfigError(f"{k}: source {src!r} needs a path: [{src}, {weight}, /path/to/frames]")
        if src == "procedural" and path is not None:
            raise ConfigError(f"{k}: the procedural source takes no path, got {path!r}")
        out.append((src, weight, path))
    if out and sum(w for _, w, _ in out) <= 0:
        raise ConfigError(f"{key}: the weights sum to 0")
    return tuple(out)


def _check_names(key: str, value: Any) -> tuple:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{key}: expected a list of names, got {value!r}")
    return tuple(value)


def _check_points(key: str, value: Any, meta: Mapping[str, Any]) -> tuple:
    """A fixed-length list of fixed-length lists of finite numbers."""
    n, m = meta.get("length"), meta.get("item_length")
    lo = meta.get("min_length", 0)
    if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n) or len(value) < lo:
        what = f"{n}" if n is not None else f"at least {lo}"
        points = "[x, y]" if m == 2 else f"of {m} numbers"
        raise ConfigError(f"{key}: expected a list of {what} points {points}, got {value!r}")
    out = []
    for i, item in enumerate(value):
        if not isinstance(item, (list, tuple)) or (m is not None and len(item) != m):
            raise ConfigError(f"{key}[{i}]: expected {'[x, y]' if m == 2 else f'{m} numbers'}, got {item!r}")
        out.append(tuple(_check_scalar(f"{key}[{i}]", v, float) for v in item))
    return tuple(out)


def _build(cls: type, data: Mapping[str, Any], prefix: str) -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix or 'config'}: expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = prefix or "top level"
        raise ConfigError(
            f"{'.'.join(filter(None, [prefix, str(unknown[0])]))}: unknown key in {where}; "
            f"allowed keys: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _build(tp, data.get(name, {}) or {}, key)
        elif name in data:
            kwargs[name] = _check_field(key, data[name], tp, f.metadata)
    return cls(**kwargs)


def _deep_merge(base: dict, update: Mapping[str, Any], prefix: str = "") -> dict:
    out = dict(base)
    for k, v in update.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _deep_merge(dict(out[k]), v, f"{prefix}{k}.")
        elif isinstance(v, Mapping) and out.get(k) is not None:
            # an override into a section the file set to something else: replacing it would hide the file's error
            raise ConfigError(f"{prefix}{k}: expected a mapping, got {out[k]!r}")
        else:
            out[k] = v
    return out


class _ConfigLoader(yaml.SafeLoader):
    """YAML's safe loader that also reads ``1e-3`` and ``5E4`` as numbers:
    YAML 1.1, which PyYAML follows, wants a dot in a float (``1.0e-3``) and
    reads the rest as strings, which a float field would then refuse."""


_ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+)$"""),
    list("-+0123456789"))


def _load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_ConfigLoader)  # noqa: S506 - a SafeLoader subclass


def parse_override(text: str) -> dict:
    """``"section.key=value"`` -> nested dict; ``value`` is parsed as YAML."""
    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected section.key=value")
    path, raw = text.split("=", 1)
    parts = path.strip().split(".")
    if not all(parts):
        raise ConfigError(f"override {text!r}: empty key component")
    try:
        value = _load_yaml(raw) if raw.strip() else None
    except yaml.YAMLError as e:
        raise ConfigError(f"override {text!r}: value is not valid YAML ({e})") from None
    node: dict = {}
    cur = node
    for p in parts[:-1]:
        cur[p] = {}
        cur = cur[p]
    cur[parts[-1]] = value
    return node


def _validate_semantics(cfg: Config) -> None:
    """Checks that span several fields."""
    pp = cfg.postprocess
    if pp.noise_low > pp.noise_high:
        raise ConfigError(
            f"postprocess.noise_low: {pp.noise_low} is above postprocess.noise_high {pp.noise_high}"
        )
    from .shader import MATERIAL_EMISSIVITY  # local: shader imports torch

    if cfg.shader.material_emissivity is None and cfg.shader.material not in MATERIAL_EMISSIVITY:
        raise ConfigError(
            f"shader.material: {cfg.shader.material!r} is not a known material; "
            f"known: {', '.join(sorted(MATERIAL_EMISSIVITY))} (or set shader.material_emissivity)"
        )
    from .fall_map import map_channels  # local: fall_map imports torch

    map_channels(cfg.train.fall_map_classes, "train.fall_map_classes")
    if cfg.train.replays_per_fresh is not None and cfg.train.passes != "auto":
        raise ConfigError(f"train.replays_per_fresh: {cfg.train.replays_per_fresh} needs train.passes: auto (it "
                          f"sets how many replayed steps follow each fresh batch), got {cfg.train.passes!r}")
    if cfg.people.mannequin_ratio > 0 and cfg.people.preset != "insulated":
        raise ConfigError(f"people.mannequin_ratio: {cfg.people.mannequin_ratio} needs people.preset: insulated "
                          f"(a mannequin is at the air temperature of the scene), got {cfg.people.preset!r}")
    if cfg.people.mannequin_ratio > 0 and cfg.shader.display != "agc":
        raise ConfigError(f"people.mannequin_ratio: {cfg.people.mannequin_ratio} needs shader.display: agc (the "
                          f"paper's screen composite shows every body warmer than the scene), got "
                          f"{cfg.shader.display!r}")
    if cfg.distractors.floating_ambient_ratio > 0 and cfg.shader.display != "agc":
        raise ConfigError(f"distractors.floating_ambient_ratio: {cfg.distractors.floating_ambient_ratio} needs "
                          f"shader.display: agc (the level of an object at the air's temperature is the "
                          f"camera's display of it), got {cfg.shader.display!r}")
    if cfg.people.bystander_ratio > 0 and not cfg.motion.no_fall_kinds:
        raise ConfigError("people.bystander_ratio: bystanders take motion.no_fall_kinds, which is empty")
    if cfg.shader.display == "agc" and cfg.people.preset != "insulated":
        raise ConfigError(f"shader.display: 'agc' shows temperatures relative to the scene's air, which needs "
                          f"people.preset: insulated, got {cfg.people.preset!r}")
    if cfg.people.reflections and cfg.shader.display != "agc":
        raise ConfigError("people.reflections: true needs shader.display: agc (a reflection shows a share of the "
                          f"person's contrast over the scene), got {cfg.shader.display!r}")
    if cfg.background.source in ("folder", "stills", "ltd") and not cfg.background.path:
        raise ConfigError(f"background.path: required when background.source is {cfg.background.source!r}")
    bc = cfg.background
    if bc.source == "procedural" and bc.disjoint_splits and bc.n_clips < 3:
        raise ConfigError(f"background.n_clips: {bc.n_clips} cannot be split three ways "
                          "(background.disjoint_splits needs at least 3)")
    if cfg.background.source == "mixed" and not cfg.background.mix:
        raise ConfigError("background.mix: required when background.source is 'mixed', e.g. "
                          "[[procedural, 0.8], [stills, 0.2, /data/frames]]")
    from .warp import validate_polygon  # local: warp imports torch

    try:
        validate_polygon(cfg.warp.polygon, (cfg.camera.height, cfg.camera.width))
    except ValueError as e:
        raise ConfigError(f"warp.polygon: {e}") from None


TRAIN_OVERRIDE_FORBIDDEN = ("seed", "train", "eval", "demo", "clip", "warp", "dataset.epoch_size",
                            "dataset.train_overrides")
"""What ``dataset.train_overrides`` may not change: the sample's shape, the run, the epoch, itself."""


def _with_train_overrides(cfg: Config) -> Config:
    """``cfg`` with ``dataset.train_overrides`` applied (and emptied); each bad one
    raises a :class:`ConfigError` naming ``dataset.train_overrides[i]``."""
    data = cfg.to_dict()
    data["dataset"]["train_overrides"] = []
    for i, text in enumerate(cfg.dataset.train_overrides):
        key = f"dataset.train_overrides[{i}]"
        try:
            update = parse_override(text)
        except ConfigError as e:
            raise ConfigError(f"{key}: {e}") from None
        path = text.split("=", 1)[0].strip()
        if any(path == f or path.startswith(f + ".") for f in TRAIN_OVERRIDE_FORBIDDEN):
            raise ConfigError(f"{key}: {path!r} cannot differ between the splits (not allowed: "
                              f"{', '.join(TRAIN_OVERRIDE_FORBIDDEN)})")
        data = _deep_merge(data, update)
    try:
        return config_from_dict(data)
    except ConfigError as e:
        raise ConfigError(f"dataset.train_overrides {list(cfg.dataset.train_overrides)}: {e}") from None


def config_from_dict(data: Mapping[str, Any] | None) -> Config:
    """Build and validate a :class:`Config` from a (partial) nested mapping
    (the training split's ``dataset.train_overrides`` too)."""
    cfg = _build(Config, data or {}, "")
    _validate_semantics(cfg)
    if cfg.dataset.train_overrides:
        cfg.for_split("train")  # up front: a bad override fails at load time, not in a worker
    return cfg


# The repository's configs/ folder, installed under this name (pyproject.toml's package-dir).
_SHIPPED = "thermalsynth_torch.configs"


def shipped_configs() -> tuple[str, ...]:
    """Names of the configs shipped with the package, for :func:`load_config`.

    They are the repository's ``configs/*.yaml`` (installed as the package
    ``thermalsynth_torch.configs``), named without the ``.yaml``:

    >>> {"default", "quick", "paper_alexnet"} <= set(shipped_configs())
    True
    """
    folder = importlib.resources.files(_SHIPPED)
    return tuple(sorted(f.name[: -len(".yaml")] for f in folder.iterdir() if f.name.endswith(".yaml")))


def _config_text(path: str | os.PathLike) -> tuple[str, str]:
    """``(what, YAML text)`` of a config file or of a shipped config's name.

    An existing file wins; otherwise a bare name (no path separator, no
    ``.yaml`` / ``.yml``) is a shipped config, so ``--config quick`` works from
    any folder and ``--config configs/quick.yaml`` from the checkout.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ConfigError(f"config: expected a YAML path or a shipped config's name, got {type(path).__name__}")
    text = os.fspath(path)
    if Path(text).is_file():
        return f"config file {text!r}", Path(text).read_text()
    if Path(text).is_dir():
        raise ConfigError(f"config {text!r} is a folder, not a YAML file")
    names = shipped_configs()
    is_name = not any(sep in text for sep in ("/", os.sep)) and not text.endswith((".yaml", ".yml"))
    if is_name and text in names:
        folder = importlib.resources.files(_SHIPPED)
        return f"shipped config {text!r}", folder.joinpath(f"{text}.yaml").read_text()
    what = "is not a shipped config" if is_name else "does not exist"
    raise ConfigError(f"config {'' if is_name else 'file '}{text!r} {what}; shipped configs: {', '.join(names)}")


def _yaml_problem(e: yaml.YAMLError) -> str:
    """A YAML error on one line: what is wrong and where (line and column, 1-based)."""
    mark = getattr(e, "problem_mark", None)
    problem = getattr(e, "problem", None)
    if mark is None or problem is None:
        return " ".join(str(e).split())
    return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"


def load_config(path: str | os.PathLike | None = None, overrides: Sequence[str] = ()) -> Config:
    """Load ``path`` (YAML; missing keys take their defaults), apply overrides.

    ``path`` is a YAML file or the name of a shipped config (``"quick"``,
    ``"paper_alexnet"``, ...: :func:`shipped_configs`); ``None`` takes the
    built-in defaults (the paper's recipe with part-based appearance, what
    the ``paper_*`` presets start from; the shipped ``"default"`` adds the
    real-footage stand-in on top of them).

    Raises:
        ConfigError: missing file or unknown name, invalid YAML, unknown key, wrong type or out-of-range value.
    """
    data: dict = {}
    if path is not None:
        what, text = _config_text(path)
        try:
            loaded = _load_yaml(text)
        except yaml.YAMLError as e:
            raise ConfigError(f"{what} is not valid YAML: {_yaml_problem(e)}") from None
        if loaded is not None and not isinstance(loaded, Mapping):
            raise ConfigError(f"{what}: top level must be a mapping, got {type(loaded).__name__}")
        data = dict(loaded or {})
    if isinstance(overrides, (str, bytes)):
        raise ConfigError(f"overrides: expected a list of 'section.key=value' strings, got the string {overrides!r}")
    for ov in overrides:
        data = _deep_merge(data, parse_override(ov))
    return config_from_dict(data)
