"""Background and compositing demo: the whole 2D chain on a synthetic silhouette.

    python -m thermalsynth_torch.demo [--config NAME|FILE] [--out DIR] [-n N]
                                      [--background DIR] [section.key=value ...]

Takes the configured background source (the embedded procedural harbour by
default, or ``--background DIR``, a folder of frames), draws a person-like
silhouette (head, torso, arms, legs; clothing colours per part, warmer bare
skin) that steps off the quay edge and drops into the water over the clip's
frames, shades it (part-based emissivity and temperature maps), blurs, adds
noise, JPEG-compresses, screen-composites and warps the water polygon. Writes
``contact_sheet.png`` (per sample: the first frame with the water polygon,
the warped frames, and the warped clip as an RGB image of its three frames)
and ``summary.json``.

The silhouette is a 2D stand-in for the 3D renderer, which arrives with the
Dataset; its only purpose here is to exercise the image pipeline.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from time import perf_counter

import cv2
import numpy as np
import torch

from .backgrounds import check_source, make_background_source
from .config import Config, ConfigError, load_config
from .postprocess import ForegroundPipeline
from .shader import MATERIAL_EMISSIVITY, ThermalShader
from .warp import water_warp

SKIN = 0
CLOTH = 1


def silhouette_frames(rng: np.random.Generator, frame_size: tuple[int, int], n_frames: int,
                      edge: tuple[tuple[float, float], tuple[float, float]]):
    """A person stepping off the quay edge, as per-frame albedo, part and mask maps.

    Returns ``albedo`` (T, 3, H, W) in [0, 1], ``part`` (T, H, W) int (0 skin,
    1 cloth, -1 none) and ``mask`` (T, H, W) in {0, 1}.
    """
    h, w = frame_size
    (x0, y0), (x1, y1) = edge
    s = rng.uniform(0.45, 0.9)
    foot_y = y0 + s * (y1 - y0)
    foot_x = x0 + (foot_y - y0) * (x1 - x0) / (y1 - y0) + rng.uniform(2, 8)
    height = 0.28 * (foot_y - 40.0) * rng.uniform(0.85, 1.1)  # px, grows towards the camera
    shirt = rng.uniform(0, 1, 3)
    trousers = rng.uniform(0, 0.6, 3)
    skin = np.array([0.85, 0.65, 0.55]) * rng.uniform(0.6, 1.0)
    albedo = np.zeros((n_frames, 3, h, w), np.float32)
    part = np.full((n_frames, h, w), -1, np.int16)
    # Ballistic drop: walks 1/3 of a body height towards the water, then falls.
    vx = -rng.uniform(0.15, 0.35) * height
    for t in range(n_frames):
        tt = t / max(n_frames - 1, 1)
        cx = foot_x + vx * tt * 2
        cy = foot_y + 0.5 * 1.6 * height * tt**2
        ang = -75.0 * tt**1.5 * rng.choice([1, 1, -1])
        rot = cv2.getRotationMatrix2D((float(cx), float(cy - height / 2)), ang, 1.0)
        thick = max(int(round(height * 0.09)), 1)
        arm = max(thick - 1, 1)
        strokes = (  # (from, to) in body heights right of and up from the feet, width in pixels, albedo, part
            ((-0.06, 0.0), (-0.03, 0.47), thick, trousers, CLOTH),
            ((0.06, 0.0), (0.03, 0.47), thick, trousers, CLOTH),
            ((0.0, 0.47), (0.0, 0.82), int(thick * 2.2), shirt, CLOTH),
            ((-0.1, 0.8), (-0.2 - 0.1 * tt, 0.5 + 0.4 * tt), arm, shirt, CLOTH),
            ((0.1, 0.8), (0.2 + 0.1 * tt, 0.5 + 0.4 * tt), arm, shirt, CLOTH),
        )
        for a, b, width, colour, pid in strokes:
            line = cv2.line(np.zeros((h, w), np.uint8), _pixel(rot, cx, cy, height, a), _pixel(rot, cx, cy, height, b),
                            1, width)
            _paint(albedo[t], part[t], line, colour, pid)
        head = cv2.circle(np.zeros((h, w), np.uint8), _pixel(rot, cx, cy, height, (0.0, 0.92)),
                          max(int(round(height * 0.07)), 1), 1, -1)
        _paint(albedo[t], part[t], head, skin, SKIN)
    mask = (part >= 0).astype(np.float32)
    return albedo, part, mask


def _pixel(rot: np.ndarray, cx: float, cy: float, height: float, d: tuple[float, float]) -> tuple[int, int]:
    """Pixel (x, y) of body point ``d``: body heights right of and up from the feet at ``(cx, cy)``, then
    rotated by the 2 x 3 matrix ``rot``."""
    v = rot @ np.array([cx + d[0] * height, cy - d[1] * height, 1.0])
    return int(round(v[0])), int(round(v[1]))


def _paint(albedo: np.ndarray, part: np.ndarray, stroke: np.ndarray, colour: np.ndarray, pid: int) -> None:
    """Paint the nonzero pixels of ``stroke`` (H, W): ``colour`` (3,) into ``albedo`` (3, H, W), ``pid`` into
    ``part`` (H, W); a later stroke covers an earlier one."""
    sel = stroke > 0
    albedo[:, sel] = colour[:, None]
    part[sel] = pid


def _edge_from_polygon(polygon) -> tuple[tuple[float, float], tuple[float, float]]:
    """The polygon's right side (top-right to bottom-right) is the quay edge."""
    return tuple(polygon[1]), tuple(polygon[2])


def render_samples(cfg: Config, n: int) -> list[dict]:
    """Composite ``n`` demo samples; returns dicts of numpy arrays and timings.

    ``ms`` is the wall time of shading, post-processing, compositing and the
    warp of one sample, milliseconds, after an untimed warm-up run.
    """
    source = make_background_source(cfg)
    shader = ThermalShader.from_config(cfg.shader)
    pipeline = ForegroundPipeline.from_config(cfg.postprocess)
    frame_size = (cfg.camera.height, cfg.camera.width)
    t_frames = cfg.clip.n_frames
    out = []
    for i in range(n):
        rng = np.random.default_rng([cfg.seed, i])
        clip = source.clip(i % len(source), t_frames)
        albedo, part, mask = silhouette_frames(rng, frame_size, t_frames, _edge_from_polygon(cfg.warp.polygon))
        args = (cfg, shader, pipeline, albedo, part, mask, clip.frames, i)
        if i == 0:
            # Untimed warm-up: the first call pays one-off costs (thread pools, kernel and
            # codec set-up) that would dominate the median of a few samples.
            _shade_and_composite(*args)
        t0 = perf_counter()
        comp, warped = _shade_and_composite(*args)
        dt = perf_counter() - t0
        out.append({"composite": comp.numpy(), "warped": warped.numpy(), "background": clip.frames,
                    "clip_id": clip.clip_id, "ms": dt * 1e3})
    return out


def _shade_and_composite(cfg: Config, shader: ThermalShader, pipeline: ForegroundPipeline, albedo: np.ndarray,
                         part: np.ndarray, mask: np.ndarray, background: np.ndarray, seed: int):
    """The timed chain of one sample: shade, degrade, composite onto ``background``, warp.

    Returns the composite (T, H, W) and the warped clip (T, h, w), 8-bit levels.
    """
    part_t = torch.from_numpy(part)
    # Part-based maps: bare skin warmer than clothing, cotton emissivity for cloth.
    eps = torch.where(part_t == SKIN, MATERIAL_EMISSIVITY["human_skin"], MATERIAL_EMISSIVITY["cotton"])
    temp = torch.where(part_t == SKIN, cfg.shader.temperature_k + 3.0, cfg.shader.temperature_k - 4.0)
    fg = shader(torch.from_numpy(albedo), eps.float(), temp.float()) * torch.from_numpy(mask)
    bg = torch.from_numpy(background).float()
    comp = pipeline(fg[None], torch.from_numpy(mask)[None], bg[None], seed=seed)[0]
    return comp, water_warp(comp, cfg.warp.polygon, cfg.warp.height, cfg.warp.width)


def contact_sheet(samples: list[dict], polygon) -> np.ndarray:
    """One row per sample: frame 0 with the polygon | warped frames | warped RGB stack."""
    rows = []
    for s in samples:
        comp = s["composite"].clip(0, 255).astype(np.uint8)
        warped = s["warped"].clip(0, 255).astype(np.uint8)
        full = cv2.cvtColor(comp[0], cv2.COLOR_GRAY2BGR)
        cv2.polylines(full, [np.round(np.array(polygon) * 16).astype(np.int32)], True, (0, 220, 255), 1,
                      cv2.LINE_AA, shift=4)
        cv2.putText(full, s["clip_id"][-24:], (4, full.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (255, 255, 255), 1, cv2.LINE_AA)
        h = full.shape[0]
        tiles = [full]
        for f in warped:
            tiles.append(pad_tile(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR), h))
        if len(warped) >= 3:
            tiles.append(pad_tile(np.ascontiguousarray(warped[:3][::-1].transpose(1, 2, 0)), h))
        rows.append(np.concatenate(tiles, axis=1))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0))) for r in rows]
    return np.concatenate(rows, axis=0)


def pad_tile(img: np.ndarray, h: int, gap: int = 6) -> np.ndarray:
    """A BGR tile ``img`` placed on a black ``h``-row canvas after a ``gap``-pixel margin."""
    out = np.zeros((h, img.shape[1] + gap, 3), np.uint8)
    out[: img.shape[0], gap:] = img[:h]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m thermalsynth_torch.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="shipped config name (quick, paper_alexnet, ...) or YAML file "
                                     "(default: the built-in defaults)")
    ap.add_argument("--out", help="output folder (default: demo.out of the config)")
    ap.add_argument("-n", type=int, help="number of samples (default: demo.n_samples)")
    ap.add_argument("--background", help="folder of background frames (sets background.source=folder)")
    ap.add_argument("overrides", nargs="*", help="section.key=value")
    args = ap.parse_args(argv)
    overrides = list(args.overrides)
    if args.background:
        overrides += ["background.source=folder", f"background.path={args.background}"]
    try:
        cfg = load_config(args.config, overrides)
        check_source(cfg)  # the one-line background.path error, before any frame is read
        n = args.n if args.n is not None else cfg.demo.n_samples
        if n < 1:
            raise ConfigError(f"-n: expected a positive number of samples, got {n}")
        samples = render_samples(cfg, n)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out or cfg.demo.out)
    out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / "contact_sheet.png"), contact_sheet(samples, cfg.warp.polygon))
    ms = [s["ms"] for s in samples]
    summary = {"n": n, "background": cfg.background.source, "clip_ids": [s["clip_id"] for s in samples],
               "pipeline_ms_median": float(np.median(ms)), "warped_shape": list(samples[0]["warped"].shape)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {out / 'contact_sheet.png'} ({n} samples, shade+post-process+composite+warp "
          f"{summary['pipeline_ms_median']:.1f} ms median per clip after a warm-up run)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
