"""Fit the display mapping (shader gain G and level L, Eq. 4) to real pedestrians.

Run ``python -m thermalsynth_torch.calibrate --frames DIR --out OUT``:

1. *Real side.* For every person annotated in the real frames of ``DIR``
   (default annotations: the shipped ``data/ltd_pedestrians.json``), the
   contrast statistic of :func:`~thermalsynth_torch.contrast.person_contrast`
   over the annotated box.
2. *Synthetic side.* People on the quay (the no-fall kinds of
   :data:`CALIBRATION_KINDS`, never a fall, never an empty clip) rendered by
   the sample pipeline over the same frames (``background.source=stills``),
   each measured by the same statistic over its rendered mask in frame 0 of
   the composite. The people are rendered **once** (albedo, part ids, mask);
   each candidate ``(G, L)`` only re-shades, post-processes and composites
   them, with the same thermal and noise draws, so the candidates differ in
   the display mapping alone.
3. *Fit.* A grid over G (log-spaced) and L, then a finer grid around the best
   cell, minimising the 1-D Wasserstein distance (or the squared differences of
   the 25/50/75 % quantiles) between the synthetic and the real contrasts.

It writes ``calibration.yaml`` (a config fragment with ``shader.gain`` and
``shader.level``; pass it as ``--config`` or copy its two keys into your own
config, or give the printed ``shader.gain=... shader.level=...`` overrides to
any command), ``calibration.json`` (both distributions, the fit, the loss
surfaces) and ``calibration.png`` (the distributions before and after the
fit, and the loss surface). docs/calibration.md has the method and the
numbers for the shared LTD frames.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.resources
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
import yaml

from .backgrounds.base import BackgroundClip
from .backgrounds.folder import ltd_name_timestamp
from .config import Config, ConfigError, config_from_dict, load_config
from .contrast import person_contrast
from .display import ThermalConditions
from .imagefiles import read_grey
from .people import sample_phenotype
from .roi import JPEG_ALIGN, Box, align_box
from .sample import PersonLayers, composite_person, draw_motion, person_layers, pose_person
from .shader import ThermalShader
from .worker import WorkerState

CALIBRATION_KINDS = ("walk", "stand", "walk_near_edge")
"""Motions of the synthetic people: on the quay and upright, like the annotated pedestrians."""

MIN_MASK_PX = 20
"""Synthetic people with fewer mask pixels in frame 0 are not measured (too few for a 90th percentile)."""

MIN_BOX_HEIGHT_PX = 14
"""People (real boxes, synthetic mask boxes) shorter than this, pixels, are not measured, as in the annotations."""

DEFAULT_GAINS = tuple(float(g) for g in np.geomspace(0.02, 1.0, 25))
"""Coarse grid of G, 8-bit levels per W m^-2 (log-spaced; the paper's 0.05 lies between two points)."""

DEFAULT_LEVELS = (0.0, 10.0, 20.0, 30.0, 45.0, 60.0)
"""Coarse grid of L, 8-bit levels."""

AGC_GAIN_RANGE = (0.1, 10.0)
"""The coarse log grid's ends of G for ``shader.display: agc``, where G weighs
the radiance *above the scene's air* (tens of W m^-2) instead of the absolute
radiance (hundreds), so the fitted values are larger."""

LOSSES = ("wasserstein", "quantiles")

QUANTILES = (0.25, 0.5, 0.75)

# Room around a person's aligned render box kept for its composite: the
# post-process ROI margin (8) plus the blur halo (1) plus the contrast ring
# (4) fit inside, with the crop's corner on the JPEG grid.
_CROP_PAD_PX = 32


# ------------------------------------------------------------------ real side


def load_annotations(path: str | Path | None = None) -> dict[str, list[dict]]:
    """Frame file name -> its annotated people (``{"name", "box": [x0, y0, x1, y1]}``,
    inclusive pixel bounds). ``None``: the shipped ``ltd_pedestrians.json``."""
    if path is None:
        text = importlib.resources.files("thermalsynth_torch").joinpath("data", "ltd_pedestrians.json").read_text()
    else:
        text = Path(path).read_text()
    data = json.loads(text)
    return {name: list(frame["people"]) for name, frame in data["frames"].items()}


def real_contrasts(frames_dir: str | Path, annotations: dict[str, list[dict]]) -> list[dict]:
    """One record per annotated person at least :data:`MIN_BOX_HEIGHT_PX` tall:
    ``{"frame", "name", "box", "contrast"}`` (contrast in 8-bit levels).

    Raises:
        FileNotFoundError: an annotated frame is not in ``frames_dir``.
    """
    out = []
    for frame_name, people in annotations.items():
        path = Path(frames_dir) / frame_name
        if not path.is_file():
            raise FileNotFoundError(f"{path}: annotated frame not found in {frames_dir}")
        frame = read_grey(path)
        for p in people:
            x0, y0, x1, y1 = p["box"]
            if y1 - y0 + 1 < MIN_BOX_HEIGHT_PX:
                continue
            out.append({"frame": frame_name, "name": p.get("name", ""), "box": list(p["box"]),
                        "contrast": person_contrast(frame, p["box"])})
    return out


# ------------------------------------------------------------------ synthetic side


@dataclasses.dataclass
class SyntheticPerson:
    """One rendered person, ready to be re-shaded: frame 0 only, cropped to a
    JPEG-aligned window around the person (``window``, frame pixels), so that
    a composite costs a few milliseconds instead of a full frame's.

    ``background`` (1, h, w) float32 8-bit levels and ``layers`` share the
    window; ``seed`` seeds the thermal draws and the noise of every composite.
    Inside the window the composite equals the full-frame composite except the
    post-process noise, which is keyed on crop coordinates (another draw of
    the same distribution).
    """

    frame: str
    kind: str
    window: Box
    background: np.ndarray
    layers: PersonLayers
    seed: int
    base_level: float = 0.0  # median of the whole frame, 8-bit levels: the agc display's base, as in the generator


def _window(box: Box, frame_size: tuple[int, int]) -> Box:
    return align_box(box.grow(_CROP_PAD_PX, frame_size), frame_size, JPEG_ALIGN)


def crop_person(layers: PersonLayers, frame: np.ndarray) -> tuple[Box, np.ndarray, PersonLayers]:
    """Frame 0 of ``layers`` and of ``frame`` (H, W) cropped to the person's
    window: ``(window in frame pixels, background (1, h, w) float32, layers)``."""
    h, w = frame.shape
    win = _window(layers.box, (h, w))
    r, c = win.slices()
    b = layers.box
    local = Box(b.y0 - win.y0, b.y1 - win.y0, b.x0 - win.x0, b.x1 - win.x0)
    crop = PersonLayers(np.ascontiguousarray(layers.albedo[:1, :, r, c]), np.ascontiguousarray(layers.part[:1, r, c]),
                        np.ascontiguousarray(layers.mask[:1, r, c]), local)
    return win, np.ascontiguousarray(frame[None, r, c], dtype=np.float32), crop


def _measurable(mask: np.ndarray) -> bool:
    """Frame-0 mask (H, W) big enough to measure (:data:`MIN_MASK_PX`, :data:`MIN_BOX_HEIGHT_PX`)."""
    m = mask > 0.5
    if int(m.sum()) < MIN_MASK_PX:
        return False
    rows = np.nonzero(m.any(axis=1))[0]
    return int(rows[-1] - rows[0] + 1) >= MIN_BOX_HEIGHT_PX


def calibration_config(cfg: Config, frames_dir: str | Path) -> Config:
    """``cfg`` with the real frames as still backgrounds, people on the quay
    only (:data:`CALIBRATION_KINDS`, no falls, no empty clips), one frame per
    clip (only frame 0 is measured) and no per-clip contrast draw
    (``people.contrast_range`` [1, 1]): the fit is of the base gain, which
    the contrast draw then spreads around."""
    data = cfg.to_dict()
    data["people"]["contrast_range"] = [1.0, 1.0]
    data["background"].update(source="stills", path=str(Path(frames_dir).resolve()))
    data["clip"]["n_frames"] = 1
    data["motion"].update(fall_ratio=0.0, empty_ratio=0.0, no_fall_kinds=list(CALIBRATION_KINDS))
    return config_from_dict(data)


def background_frames(st: WorkerState, frame_names: Sequence[str]) -> list[tuple[str, np.ndarray]]:
    """``(file stem, frame 0 uint8 (H, W))`` of the background clips of ``st``
    whose file name is in ``frame_names`` (clip ids end in the file's stem).

    Raises:
        ValueError: none matches.
    """
    stems = {Path(f).stem for f in frame_names}
    clips = (st.source.clip(i, 1) for i in range(len(st.source)))
    chosen = [(c.clip_id.rsplit("/", 1)[-1], c.frames[0]) for c in clips if c.clip_id.rsplit("/", 1)[-1] in stems]
    if not chosen:
        raise ValueError(f"no background frame matches the annotated frames {sorted(stems)}")
    return chosen


def draw_person(cfg: Config, st: WorkerState, rng: np.random.Generator) -> tuple[str, PersonLayers | None]:
    """One person of ``cfg.motion.no_fall_kinds``: ``(kind, full-frame layers)``,
    rendered by :func:`~thermalsynth_torch.sample.person_layers`, so ``None``
    (and no render) where the generator would not render it either: its box
    misses the water region's bounding box, which the samples never show."""
    kind = str(rng.choice(cfg.motion.no_fall_kinds))
    phen = sample_phenotype(rng)
    person = pose_person(cfg, st, kind, phen, draw_motion(cfg, rng, kind, phen))
    return kind, person_layers(cfg, st, person, st.scene.occlusion_mask, rng)


def render_people(cfg: Config, st: WorkerState, frame_names: Sequence[str], n: int, seed: int = 0,
                  max_draws_per_person: int = 50) -> list[SyntheticPerson]:
    """``n`` measurable synthetic people over the frames ``frame_names`` of
    ``st``'s background source (``cfg`` from :func:`calibration_config`).

    Each draw picks one of the frames and a person (:func:`draw_person`); one
    not rendered, or too small in frame 0 to measure (:data:`MIN_MASK_PX`,
    :data:`MIN_BOX_HEIGHT_PX`), is redrawn. Deterministic in ``seed``.

    Raises:
        ValueError: no background frame matches ``frame_names``, or fewer than
            ``n`` people after ``n * max_draws_per_person`` draws.
    """
    frames = background_frames(st, frame_names)
    people: list[SyntheticPerson] = []
    for i in range(n * max_draws_per_person):
        if len(people) == n:
            break
        rng = np.random.default_rng([seed, i])
        stem, frame = frames[int(rng.integers(len(frames)))]
        kind, layers = draw_person(cfg, st, rng)
        if layers is None or not _measurable(layers.mask[0]):
            continue
        win, bg, crop = crop_person(layers, frame)
        people.append(SyntheticPerson(stem, kind, win, bg, crop, int(rng.integers(2**31)), float(np.median(frame))))
    if len(people) < n:
        raise ValueError(f"only {len(people)} of {n} measurable people after {n * max_draws_per_person} draws")
    return people


def synthetic_contrasts(cfg: Config, st: WorkerState, people: Sequence[SyntheticPerson], gain: float,
                        level: float) -> np.ndarray:
    """Contrast (8-bit levels) of each person shaded with ``shader.gain = gain``
    and ``shader.level = level`` (everything else from ``cfg``), composited
    over its frame and measured over its mask; float64 (n,)."""
    shader = ThermalShader.from_config(dataclasses.replace(cfg.shader, gain=float(gain), level=float(level)))
    st_g = dataclasses.replace(st, shader=shader)
    out = np.empty(len(people))
    n_threads = torch.get_num_threads()
    # One thread: on crops of about 100 x 100 pixels, torch's thread start-up
    # costs more than it saves (9 instead of 45 ms a person on two busy cores).
    torch.set_num_threads(1)
    try:
        for k, p in enumerate(people):
            rng = np.random.default_rng(p.seed)
            cond = None
            if cfg.people.preset == "insulated":
                # the frame's own date (LTD file names carry it), the rest from the priors
                clip = BackgroundClip(p.background.astype(np.uint8), p.frame, timestamp=ltd_name_timestamp(p.frame))
                cond = ThermalConditions.of_clip(clip, rng)
            comp = composite_person(cfg, st_g, p.background, p.layers, rng, p.seed, cond=cond, base_level=p.base_level)
            out[k] = person_contrast(comp[0], p.layers.mask[0])
    finally:
        torch.set_num_threads(n_threads)
    return out


# ------------------------------------------------------------------ fit


def wasserstein_1d(a: Sequence[float], b: Sequence[float]) -> float:
    """1-D Wasserstein-1 distance between the empirical distributions of ``a``
    and ``b`` (any sizes): the integral over u in (0, 1) of the absolute
    difference of their quantile functions."""
    a, b = np.sort(np.asarray(a, np.float64)), np.sort(np.asarray(b, np.float64))
    if not len(a) or not len(b):
        raise ValueError("wasserstein_1d: both samples must be non-empty")
    u = np.union1d(np.arange(len(a) + 1) / len(a), np.arange(len(b) + 1) / len(b))
    mid, du = (u[:-1] + u[1:]) / 2, np.diff(u)
    qa = a[np.minimum((mid * len(a)).astype(np.int64), len(a) - 1)]
    qb = b[np.minimum((mid * len(b)).astype(np.int64), len(b) - 1)]
    return float(np.sum(np.abs(qa - qb) * du))


def quantile_loss(a: Sequence[float], b: Sequence[float]) -> float:
    """Sum of the squared differences of the :data:`QUANTILES` of ``a`` and ``b``, levels^2."""
    return float(np.sum((np.quantile(a, QUANTILES) - np.quantile(b, QUANTILES)) ** 2))


def distribution_loss(synthetic: Sequence[float], real: Sequence[float], loss: str = "wasserstein") -> float:
    if loss == "wasserstein":
        return wasserstein_1d(synthetic, real)
    if loss == "quantiles":
        return quantile_loss(synthetic, real)
    raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")


@dataclasses.dataclass
class GridSearch:
    """Losses of one grid: ``loss[i, j]`` for ``gains[i]``, ``levels[j]``."""

    gains: np.ndarray
    levels: np.ndarray
    loss: np.ndarray

    def best(self) -> tuple[int, int]:
        i, j = np.unravel_index(int(np.argmin(self.loss)), self.loss.shape)
        return int(i), int(j)


@dataclasses.dataclass
class Fit:
    """The fitted ``gain`` and ``level``, their ``loss``, and both grids searched."""

    gain: float
    level: float
    loss: float
    coarse: GridSearch
    fine: GridSearch


def _search(cfg, st, people, real, gains, levels, loss) -> GridSearch:
    grid = np.array([[distribution_loss(synthetic_contrasts(cfg, st, people, g, lv), real, loss) for lv in levels]
                     for g in gains])
    return GridSearch(np.asarray(gains, np.float64), np.asarray(levels, np.float64), grid)


def _between(values: np.ndarray, k: int, n: int, log: bool) -> np.ndarray:
    """``n`` points from the grid neighbour below ``values[k]`` to the one above (the ends where none)."""
    lo, hi = values[max(k - 1, 0)], values[min(k + 1, len(values) - 1)]
    if lo == hi:
        return np.array([lo])
    return np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)


def fit_display(cfg: Config, st: WorkerState, people: Sequence[SyntheticPerson], real: Sequence[float],
                gains: Sequence[float] = DEFAULT_GAINS, levels: Sequence[float] = DEFAULT_LEVELS,
                loss: str = "wasserstein", refine: int = 7) -> Fit:
    """Grid search of (G, L) minimising ``loss`` between the synthetic and the
    real contrasts, then a ``refine`` x ``refine`` grid spanning the best cell's
    neighbours (G log-spaced); ``refine < 2`` skips the second stage."""
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {LOSSES}, got {loss!r}")
    gains = np.sort(np.asarray(gains, np.float64))
    levels = np.sort(np.asarray(levels, np.float64))
    coarse = _search(cfg, st, people, real, gains, levels, loss)
    i, j = coarse.best()
    fine = coarse
    if refine >= 2:
        fine = _search(cfg, st, people, real, _between(gains, i, refine, True), _between(levels, j, refine, False),
                       loss)
    fi, fj = fine.best()
    return Fit(float(fine.gains[fi]), float(fine.levels[fj]), float(fine.loss[fi, fj]), coarse, fine)


# ------------------------------------------------------------------ picture


def _summary(x: Sequence[float]) -> dict:
    q = np.quantile(np.asarray(x, np.float64), (0.1, 0.25, 0.5, 0.75, 0.9))
    return {"n": len(x), "median": float(q[2]), "q25": float(q[1]), "q75": float(q[3]), "iqr": float(q[3] - q[1]),
            "p10": float(q[0]), "p90": float(q[4])}


def draw_calibration(rows: Sequence[tuple[str, Sequence[float], tuple[int, int, int]]], grid: GridSearch,
                     best: tuple[float, float], before: tuple[float, float]) -> np.ndarray:
    """The picture: left, a strip plot per row (``(label, contrasts, BGR colour)``)
    on one contrast axis (levels), each with its median (bar) and IQR (box);
    right, the coarse grid's loss (dark: low) with the fit (white ring) and
    the starting point (grey cross). BGR uint8."""
    h, wl, wr = 90 + 90 * len(rows), 640, 300
    img = np.full((h, wl + wr, 3), 255, np.uint8)
    font, lo, hi = cv2.FONT_HERSHEY_SIMPLEX, -20.0, 255.0
    x0, x1 = 40, wl - 20

    def xpix(v: float) -> int:
        return int(round(x0 + (np.clip(v, lo, hi) - lo) / (hi - lo) * (x1 - x0)))

    axis_y = h - 40
    cv2.line(img, (x0, axis_y), (x1, axis_y), (0, 0, 0), 1)
    for v in range(0, 256, 50):
        cv2.line(img, (xpix(v), axis_y), (xpix(v), axis_y + 5), (0, 0, 0), 1)
        cv2.putText(img, str(v), (xpix(v) - 10, axis_y + 20), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "person contrast, 8-bit levels (p90 inside - ring median)", (x0, h - 6), font, 0.42,
                (0, 0, 0), 1, cv2.LINE_AA)
    rng = np.random.default_rng(0)
    for k, (label, values, colour) in enumerate(rows):
        cy = 60 + 90 * k
        s = _summary(values)
        cv2.putText(img, f"{label}: median {s['median']:.0f}, IQR {s['q25']:.0f}-{s['q75']:.0f} (n={s['n']})",
                    (x0, cy - 30), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.rectangle(img, (xpix(s["q25"]), cy - 18), (xpix(s["q75"]), cy + 18), colour, 1)
        cv2.line(img, (xpix(s["median"]), cy - 22), (xpix(s["median"]), cy + 22), colour, 2)
        for v in values:
            cv2.circle(img, (xpix(v), int(cy + rng.uniform(-14, 14))), 3, colour, -1, cv2.LINE_AA)
    # Loss surface of the coarse grid: G along x (log), L along y (up).
    gx0, gy0, gw, gh = wl + 30, 40, wr - 60, h - 110
    n_g, n_l = grid.loss.shape
    finite = grid.loss[np.isfinite(grid.loss)]
    norm = (grid.loss - finite.min()) / max(float(np.ptp(finite)), 1e-9)
    cells = (255 * np.clip(norm, 0, 1) ** 0.5).astype(np.uint8)  # sqrt: detail near the minimum
    heat = cv2.applyColorMap(cells.T[::-1].copy(), cv2.COLORMAP_VIRIDIS)
    img[gy0:gy0 + gh, gx0:gx0 + gw] = cv2.resize(heat, (gw, gh), interpolation=cv2.INTER_NEAREST)
    lg = np.log(grid.gains)

    def gpix(g: float, lv: float) -> tuple[int, int]:
        fx = (np.log(g) - lg[0]) / max(lg[-1] - lg[0], 1e-9) * (n_g - 1)
        fy = (lv - grid.levels[0]) / max(grid.levels[-1] - grid.levels[0], 1e-9) * (n_l - 1)
        return int(gx0 + (fx + 0.5) / n_g * gw), int(gy0 + gh - (fy + 0.5) / n_l * gh)

    cv2.circle(img, gpix(*best), 7, (255, 255, 255), 2, cv2.LINE_AA)
    cv2.drawMarker(img, gpix(*before), (160, 160, 160), cv2.MARKER_CROSS, 12, 2)
    cv2.putText(img, "loss over (G, L)", (gx0, gy0 - 20), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"G {grid.gains[0]:.2g} .. {grid.gains[-1]:.2g} (log)", (gx0, gy0 + gh + 18), font, 0.4,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"L {grid.levels[0]:.0f} (bottom) .. {grid.levels[-1]:.0f} (top)", (gx0, gy0 + gh + 36),
                font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "o fit   + start", (gx0, gy0 + gh + 54), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


# ------------------------------------------------------------------ command


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m thermalsynth_torch.calibrate", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", required=True, help="folder of the real frames the annotations name")
    ap.add_argument("--annotations", help="annotation JSON (default: the shipped data/ltd_pedestrians.json)")
    ap.add_argument("--config", help="config to start from: shipped name or YAML file (default: built-in defaults)")
    ap.add_argument("--out", required=True, help="output folder (calibration.yaml, .json, .png)")
    ap.add_argument("-n", type=int, default=150, help="synthetic people to render (default 150)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the synthetic people")
    ap.add_argument("--gains", type=int, default=len(DEFAULT_GAINS),
                    help="points of the coarse log grid of G over 0.02..1.0 (shader.display agc: 0.1..10; "
                         "default 25)")
    ap.add_argument("--levels", type=_floats, default=list(DEFAULT_LEVELS),
                    help="coarse grid of L, comma-separated levels (default 0,10,20,30,45,60)")
    ap.add_argument("--refine", type=int, default=7, help="points per axis of the fine grid (< 2: none)")
    ap.add_argument("--loss", choices=LOSSES, default="wasserstein")
    ap.add_argument("overrides", nargs="*", help="section.key=value on top of --config")
    args = ap.parse_args(argv)
    try:
        if args.n < 1 or args.gains < 1 or not args.levels:
            raise ConfigError("-n and --gains must be positive and --levels non-empty")
        base = load_config(args.config, args.overrides)
        annotations = load_annotations(args.annotations)
        real_records = real_contrasts(args.frames, annotations)
        if not real_records:
            raise ConfigError("no annotated person is tall enough to measure")
        cfg = calibration_config(base, args.frames)
    except (ConfigError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    real = np.array([r["contrast"] for r in real_records])
    t0 = time.perf_counter()
    st = WorkerState.from_config(cfg)
    people = render_people(cfg, st, list(annotations), args.n, args.seed)
    t_render = time.perf_counter() - t0
    g0, l0 = cfg.shader.gain, cfg.shader.level
    before = synthetic_contrasts(cfg, st, people, g0, l0)
    g_lo, g_hi = AGC_GAIN_RANGE if cfg.shader.display == "agc" else (DEFAULT_GAINS[0], DEFAULT_GAINS[-1])
    gains = np.geomspace(g_lo, g_hi, args.gains)
    fit = fit_display(cfg, st, people, real, gains, args.levels, args.loss, args.refine)
    after = synthetic_contrasts(cfg, st, people, fit.gain, fit.level)
    t_fit = time.perf_counter() - t0 - t_render

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    gain, level = round(fit.gain, 4), round(fit.level, 2)
    overrides = f"shader.gain={gain} shader.level={level}"
    (out / "calibration.yaml").write_text(
        f"# Display mapping fitted by python -m thermalsynth_torch.calibrate to {len(real)} real pedestrians\n"
        f"# ({', '.join(annotations)}) against {len(people)} synthetic people; use as --config, copy the keys\n"
        f"# into your config, or pass the overrides: {overrides}\n"
        + yaml.safe_dump({"shader": {"gain": gain, "level": level}}, sort_keys=False))
    report = {
        "frames": str(Path(args.frames).resolve()), "loss": args.loss, "seed": args.seed,
        "real": {"summary": _summary(real), "people": real_records},
        "synthetic": {"n": len(people), "kinds": list(CALIBRATION_KINDS),
                      "people": [{"frame": p.frame, "kind": p.kind, "window": dataclasses.astuple(p.window)}
                                 for p in people],
                      "before": {"gain": g0, "level": l0, "summary": _summary(before),
                                 "loss": distribution_loss(before, real, args.loss), "contrast": before.tolist()},
                      "after": {"gain": fit.gain, "level": fit.level, "summary": _summary(after),
                                "loss": fit.loss, "contrast": after.tolist()}},
        "fit": {"gain": fit.gain, "level": fit.level, "overrides": overrides,
                "coarse": {"gains": fit.coarse.gains.tolist(), "levels": fit.coarse.levels.tolist(),
                           "loss": fit.coarse.loss.tolist()},
                "fine": {"gains": fit.fine.gains.tolist(), "levels": fit.fine.levels.tolist(),
                         "loss": fit.fine.loss.tolist()}},
        "seconds": {"render": t_render, "fit": t_fit},
    }
    (out / "calibration.json").write_text(json.dumps(report, indent=1))
    rows = [("real pedestrians", real, (40, 40, 200)),
            (f"synthetic, before (G={g0:g}, L={l0:g})", before, (150, 150, 150)),
            (f"synthetic, after (G={fit.gain:.3g}, L={fit.level:.3g})", after, (170, 110, 30))]
    cv2.imwrite(str(out / "calibration.png"), draw_calibration(rows, fit.coarse, (fit.gain, fit.level), (g0, l0)))
    sr, sb, sa = _summary(real), _summary(before), _summary(after)
    print(f"real pedestrians (n={sr['n']}): median {sr['median']:.1f}, IQR {sr['q25']:.1f}-{sr['q75']:.1f}")
    print(f"synthetic before (G={g0:g}, L={l0:g}, n={sb['n']}): median {sb['median']:.1f}, "
          f"IQR {sb['q25']:.1f}-{sb['q75']:.1f}")
    print(f"synthetic after  (G={fit.gain:.4g}, L={fit.level:.4g}): median {sa['median']:.1f}, "
          f"IQR {sa['q25']:.1f}-{sa['q75']:.1f}  ({args.loss} {fit.loss:.3g})")
    print(f"fit: {overrides}   (render {t_render:.0f} s, fit {t_fit:.0f} s; wrote {out}/calibration.yaml, "
          "calibration.json, calibration.png)")
    return 0


__all__ = ["CALIBRATION_KINDS", "DEFAULT_GAINS", "DEFAULT_LEVELS", "Fit", "GridSearch", "SyntheticPerson",
           "background_frames", "calibration_config", "crop_person", "distribution_loss", "draw_calibration",
           "draw_person", "fit_display", "load_annotations", "main", "person_contrast", "quantile_loss",
           "real_contrasts", "render_people", "synthetic_contrasts", "wasserstein_1d"]


if __name__ == "__main__":
    raise SystemExit(main())
