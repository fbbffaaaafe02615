"""Measure what the camera adds between consecutive real frames: shake and
drift of the whole frame, automatic-gain breathing, temporal noise.

The ranges of the ``sensor`` config section (:mod:`thermalsynth_torch.sensor`)
are assumptions until measured on real 25 FPS footage; this module measures
them on LTD-style videos (or folders of consecutive frames) at their full
frame rate.

Per pair of consecutive frames ``f0``, ``f1`` (8-bit levels), on the pixels of a
static-scene mask (default: the quay and the far band of
:func:`~thermalsynth_torch.backgrounds.procedural.harbour_masks`, never the
water, whose waves move by themselves), the model is::

    f1(x + s) = a * f0(x) + b + noise

* ``s = (dx, dy)``: content displacement from ``f0`` to ``f1``, pixels (the
  convention of ``SensorParams.shift_px``). Coarse by ``cv2.phaseCorrelate`` on
  the Hann-windowed, feathered masked frames, then refined by Gauss-Newton
  (Lucas-Kanade with ``a`` and ``b``, Tukey-weighted) on both frames blurred
  alike; the blur commutes with the shift and the affine level change, and it
  keeps the sensor noise out of the regressor (errors in variables would bias
  the gain towards 0). Sub-pixel resampling is an exact separable
  Catmull-Rom kernel (no 1/32 px table as in ``cv2.remap``).
* ``a``, ``b``: gain (dimensionless) and offset (8-bit levels) of ``f1``
  against ``f0``, about level 0 as in ``sensor.breathe``.
* noise: ``1.4826 * MAD`` of the unblurred residual, divided by
  ``sqrt(k + a**2)`` where ``k`` is the noise gain of the resampling kernel at
  the fractional shift (``k = 1`` for a whole-pixel shift, so the classic
  ``MAD / 0.6745 / sqrt(2)``).

Per clip (:func:`summarize_clip`): still share (``|s| < 0.05`` px), drift (mean
``s`` per frame), jitter (std of ``s`` about the drift, and the per-frame
position jitter ``std / sqrt(2)`` that the sensor model draws), gain and offset
breathing (RMS of ``a - 1`` and ``b`` over ``sqrt(2)``: the per-frame std of
independent gains/offsets that gives the same frame-to-frame changes), noise.
The pointing offset of a clip (where the camera points, shared by all its
frames) cannot be measured from consecutive frames and is not.
:func:`suggest_sensor` turns the clips into ``sensor.*`` values (percentiles
over clips), :func:`sensor_yaml` prints them.
"""
from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..imagefiles import VIDEO_EXTENSIONS, ImageFileError, list_images, natural_key, read_grey
from .ltd import discover_ltd_clips
from .median import UnreadableClipError, _to_grey

__all__ = [
    "STILL_PX",
    "PairMotion",
    "MotionClip",
    "static_mask",
    "shift_image",
    "resample_noise_gain",
    "measure_pair",
    "measure_frames",
    "summarize_clip",
    "suggest_sensor",
    "sensor_yaml",
    "discover_motion_clips",
    "read_consecutive_frames",
]

#: A pair is still when its shift is below this, pixels.
STILL_PX = 0.05
#: A clip counts as still (``sensor.still_ratio``) when at least this share of its pairs is still.
STILL_CLIP_SHARE = 0.9
_CATMULL_A = -0.5


# --------------------------------------------------------------------------- masks and resampling


def static_mask(frame_size: tuple[int, int], water_polygon: Sequence[Sequence[float]] | None = None,
                margin_px: float = 6.0) -> np.ndarray:
    """Static-scene pixels of an ``(H, W)`` frame: bool ``(H, W)``.

    Default: quay and far band of ``harbour_masks`` (the LTD geometry scaled
    to the frame). With ``water_polygon`` (corners (x, y) in pixels, e.g. the
    config's ``warp.polygon``): every pixel farther than ``margin_px`` from it.
    """
    h, w = (int(v) for v in frame_size)
    if water_polygon is not None:
        pts = np.asarray(water_polygon, np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3:
            raise ValueError(f"water_polygon must be >= 3 (x, y) corners, got shape {pts.shape}")
        water = np.zeros((h, w), np.uint8)
        cv2.fillPoly(water, [np.round(pts).astype(np.int32)], 1)
        r = max(int(math.ceil(margin_px)), 0)
        if r:
            water = cv2.dilate(water, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
        return water == 0
    from .procedural.geometry import harbour_masks  # local: only the default needs it

    m = harbour_masks(frame_size=(h, w))
    return m["quay"] | m["far"]


def _cubic_weights(t: float) -> np.ndarray:
    """Catmull-Rom weights of samples at offsets -1, 0, 1, 2 for a fraction ``t`` in [0, 1)."""
    a = _CATMULL_A
    d = np.abs(np.array([t + 1.0, t, 1.0 - t, 2.0 - t]))
    near = (a + 2.0) * d**3 - (a + 3.0) * d**2 + 1.0
    far = a * d**3 - 5.0 * a * d**2 + 8.0 * a * d - 4.0 * a
    return np.where(d <= 1.0, near, far)


def resample_noise_gain(shift_px: Sequence[float]) -> float:
    """Variance factor of white noise resampled by :func:`shift_image` at
    ``shift_px`` (1 for whole pixels, about 0.62 at (0.5, 0.5))."""
    k = 1.0
    for s in shift_px:
        w = _cubic_weights(float(s) - math.floor(float(s)))
        k *= float(np.sum(w * w))
    return k


def _shift_axis(img: np.ndarray, s: float, axis: int) -> np.ndarray:
    n = math.floor(s)
    w = _cubic_weights(s - n)
    pad = abs(n) + 3
    widths = [(0, 0), (0, 0)]
    widths[axis] = (pad, pad)
    p = np.pad(img, widths, mode="edge")
    size = img.shape[axis]
    out = np.zeros_like(img)
    for k, wk in zip(range(-1, 3), w, strict=True):
        start = pad + n + k
        out += wk * np.take(p, np.arange(start, start + size), axis=axis)
    return out


def shift_image(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """``out(x, y) = img(x + dx, y + dy)`` (float64), separable Catmull-Rom
    resampling, edges repeated: undoes a content displacement ``(dx, dy)``."""
    out = np.asarray(img, np.float64)
    return _shift_axis(_shift_axis(out, float(dx), 1), float(dy), 0)


# --------------------------------------------------------------------------- one pair


@dataclasses.dataclass(frozen=True)
class PairMotion:
    """Motion between two consecutive frames.

    ``dx``, ``dy``: content displacement, pixels; ``gain`` (dimensionless) and
    ``offset`` (8-bit levels): ``f1 = gain * f0 + offset`` after the shift;
    ``noise_sigma``: temporal noise std of one frame, 8-bit levels;
    ``response``: phase-correlation peak (0..1); ``converged``: the refinement
    converged (pairs that did not are left out of the summaries).
    """

    dx: float
    dy: float
    gain: float
    offset: float
    noise_sigma: float
    response: float
    converged: bool

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _phase_shift(f0: np.ndarray, f1: np.ndarray, mask: np.ndarray) -> tuple[float, float, float]:
    # Feathered mask: a sharp static mask edge would pull the peak towards 0.
    feather = cv2.GaussianBlur(mask.astype(np.float64), (0, 0), 4.0)
    win = cv2.createHanningWindow(f0.shape[::-1], cv2.CV_64F) * feather
    a0 = (f0 - f0[mask].mean()) * win
    a1 = (f1 - f1[mask].mean()) * win
    (dx, dy), response = cv2.phaseCorrelate(a0, a1)
    return float(dx), float(dy), float(response)


def _tukey(r: np.ndarray, scale: float) -> np.ndarray:
    c = 4.685 * max(scale, 1e-6)
    u = np.clip(np.abs(r) / c, 0.0, 1.0)
    return (1.0 - u * u) ** 2


def _robust_std(r: np.ndarray) -> float:
    return 1.4826 * float(np.median(np.abs(r - np.median(r))))


def measure_pair(f0: np.ndarray, f1: np.ndarray, mask: np.ndarray, blur_sigma: float = 1.5,
                 iterations: int = 30, max_shift_px: float = 8.0) -> PairMotion:
    """Shift, gain, offset and noise between frames ``f0`` and ``f1`` ((H, W),
    8-bit levels) on the static pixels ``mask`` (bool (H, W)). See the module
    docstring for the model."""
    f0 = np.asarray(f0, np.float64)
    f1 = np.asarray(f1, np.float64)
    mask = np.asarray(mask, bool)
    if f0.shape != f1.shape or f0.ndim != 2 or mask.shape != f0.shape:
        raise ValueError(f"measure_pair: frames {f0.shape}, {f1.shape} and mask {mask.shape} must be the same (H, W)")
    if mask.sum() < 500:
        raise ValueError(f"measure_pair: static mask has {int(mask.sum())} pixels, need at least 500")
    dx, dy, response = _phase_shift(f0, f1, mask)
    if not (abs(dx) <= max_shift_px and abs(dy) <= max_shift_px):
        dx, dy = 0.0, 0.0
    g0 = cv2.GaussianBlur(f0, (0, 0), blur_sigma) if blur_sigma > 0 else f0
    g1 = cv2.GaussianBlur(f1, (0, 0), blur_sigma) if blur_sigma > 0 else f1
    # Keep away from the frame edge (repeated pixels) and from the mask
    # boundary by the largest shift plus the kernels.
    margin = int(math.ceil(max_shift_px + 3.0 * blur_sigma + 3.0))
    valid = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=2).astype(bool)
    valid[:margin] = valid[-margin:] = False
    valid[:, :margin] = valid[:, -margin:] = False
    if valid.sum() < 300:
        raise ValueError("measure_pair: too few static pixels away from the frame edge")
    gy0, gx0 = np.gradient(g0)
    x0 = g0[valid]
    gain, offset, weights, converged = 1.0, 0.0, np.ones(int(valid.sum())), False
    for it in range(iterations):
        w1 = shift_image(g1, dx, dy)
        gy1, gx1 = np.gradient(w1)
        # Symmetric (ESM) gradient: converges faster and without bias.
        gx = 0.5 * (gx1[valid] + gain * gx0[valid])
        gy = 0.5 * (gy1[valid] + gain * gy0[valid])
        y = w1[valid]
        jac = np.stack([gx, gy, -x0, -np.ones_like(x0)], axis=1)
        sw = np.sqrt(weights)
        sol, *_ = np.linalg.lstsq(jac * sw[:, None], -y * sw, rcond=None)
        ddx, ddy, gain, offset = (float(v) for v in sol)
        dx += ddx
        dy += ddy
        if not (abs(dx) <= max_shift_px and abs(dy) <= max_shift_px and math.isfinite(gain)):
            break
        r = y + gx * ddx + gy * ddy - gain * x0 - offset
        weights = _tukey(r, _robust_std(r)) if it >= 1 else np.ones_like(r)
        if it >= 2 and math.hypot(ddx, ddy) < 1e-4:
            converged = True
            break
    raw = shift_image(f1, dx, dy)[valid] - gain * f0[valid] - offset
    noise = _robust_std(raw) / math.sqrt(resample_noise_gain((dx, dy)) + gain * gain)
    return PairMotion(dx=dx, dy=dy, gain=gain, offset=offset, noise_sigma=noise, response=response,
                      converged=converged)


def measure_frames(frames: Sequence[np.ndarray] | np.ndarray, mask: np.ndarray | None = None,
                   **kwargs: Any) -> list[PairMotion]:
    """:func:`measure_pair` for every pair of consecutive frames; ``mask``
    defaults to :func:`static_mask` of the frame size."""
    frames = list(frames)
    if len(frames) < 2:
        raise ValueError(f"measure_frames: need at least 2 consecutive frames, got {len(frames)}")
    if mask is None:
        mask = static_mask(np.asarray(frames[0]).shape[:2])
    return [measure_pair(a, b, mask, **kwargs) for a, b in zip(frames[:-1], frames[1:], strict=True)]


# --------------------------------------------------------------------------- summaries


def summarize_clip(pairs: Sequence[PairMotion]) -> dict[str, Any]:
    """One clip's motion (converged pairs only). Pixels per frame, 8-bit levels.

    ``drift_px`` (dx, dy): mean shift per frame; ``jitter_pair_px``: std of
    the shift about the drift, per axis; ``jitter_px``: the per-frame position
    jitter that gives it (``/ sqrt(2)``, the sensor model's ``jitter_px``
    std); ``gain_jitter`` / ``offset_jitter``: RMS of ``gain - 1`` /
    ``offset`` over ``sqrt(2)``; ``noise_sigma``: median per pair.
    """
    ok = [p for p in pairs if p.converged]
    out: dict[str, Any] = {"n_pairs": len(pairs), "n_valid": len(ok)}
    if not ok:
        return out
    s = np.array([[p.dx, p.dy] for p in ok])
    g = np.array([p.gain for p in ok])
    o = np.array([p.offset for p in ok])
    drift = s.mean(axis=0)
    jit = s.std(axis=0) if len(ok) > 1 else np.zeros(2)
    still = float(np.mean(np.hypot(s[:, 0], s[:, 1]) < STILL_PX))
    out.update(
        still_share=still,
        still_clip=still >= STILL_CLIP_SHARE,
        drift_px=[float(v) for v in drift],
        jitter_pair_px=[float(v) for v in jit],
        jitter_px=[float(v) / math.sqrt(2.0) for v in jit],
        shift_p95_px=float(np.percentile(np.hypot(s[:, 0], s[:, 1]), 95)),
        gain_mean=float(g.mean()),
        gain_jitter=float(np.sqrt(np.mean((g - 1.0) ** 2)) / math.sqrt(2.0)),
        offset_jitter=float(np.sqrt(np.mean(o**2)) / math.sqrt(2.0)),
        noise_sigma=float(np.median([p.noise_sigma for p in ok])),
        pointing_px=None,  # not measurable from consecutive frames
    )
    return out


def _pct(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(values, np.float64), q)) if len(values) else None


def suggest_sensor(summaries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """``sensor.*`` values from clip summaries (percentiles over clips).

    ``still_ratio``: share of still clips; ``drift_px`` / ``jitter_px`` (upper
    bounds of uniform draws in the model): 95th percentile over the moving
    clips of the larger axis; ``gain_jitter`` / ``offset_jitter`` (one std for
    every clip): median; ``noise_sigma``: [5th, 95th] percentile. ``None``
    where nothing was measured. ``pointing_px`` is never suggested.
    """
    ok = [s for s in summaries if s.get("n_valid", 0) > 0]
    moving = [s for s in ok if not s["still_clip"]]
    out: dict[str, Any] = {"n_clips": len(ok), "n_moving_clips": len(moving)}
    out["still_ratio"] = float(np.mean([s["still_clip"] for s in ok])) if ok else None
    out["drift_px"] = _pct([max(abs(v) for v in s["drift_px"]) for s in moving], 95)
    out["jitter_px"] = _pct([max(s["jitter_px"]) for s in moving], 95)
    out["gain_jitter"] = _pct([s["gain_jitter"] for s in ok], 50)
    out["offset_jitter"] = _pct([s["offset_jitter"] for s in ok], 50)
    noise = [s["noise_sigma"] for s in ok]
    out["noise_sigma"] = [_pct(noise, 5), _pct(noise, 95)] if noise else None
    out["pointing_px"] = None
    return out


def sensor_yaml(suggestion: dict[str, Any]) -> str:
    """The suggestion as a YAML fragment for a config's ``sensor`` section."""
    n, nm = suggestion["n_clips"], suggestion["n_moving_clips"]

    def v(x: Any, fmt: str = "{:.3g}") -> str:
        if x is None:
            return "null"
        if isinstance(x, list):
            return "[" + ", ".join(v(e, fmt) for e in x) + "]"
        return fmt.format(x)

    lines = [
        f"# measured on {n} clips ({nm} moving), pixels per frame / 8-bit levels",
        "sensor:",
        f"  still_ratio: {v(suggestion['still_ratio'])}  # share of clips with >= {STILL_CLIP_SHARE:.0%} "
        f"pairs still (|shift| < {STILL_PX} px)",
        "  # pointing_px: not measurable from consecutive frames; keep the configured value",
        f"  drift_px: {v(suggestion['drift_px'])}  # p95 over moving clips of |mean shift per frame|",
        f"  jitter_px: {v(suggestion['jitter_px'])}  # p95 over moving clips of the per-frame position std",
        f"  gain_jitter: {v(suggestion['gain_jitter'])}  # median over clips",
        f"  offset_jitter: {v(suggestion['offset_jitter'])}  # median over clips, levels",
        f"  noise_sigma: {v(suggestion['noise_sigma'])}  # p5..p95 over clips, levels",
    ]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- reading clips


@dataclasses.dataclass(frozen=True)
class MotionClip:
    """A clip to measure: ``clip_id`` (``YYYYMMDD/clip_<n>_<HHMM>`` for LTD
    trees, else the path relative to the root), ``path`` (video or folder)."""

    clip_id: str
    path: Path
    is_frame_folder: bool


def _is_video(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() in VIDEO_EXTENSIONS and not p.name.startswith(".")


def discover_motion_clips(root: str | os.PathLike) -> list[MotionClip]:
    """Clips under ``root``: a video file; an LTD tree (day folders, see
    :func:`~thermalsynth_torch.backgrounds.ltd.discover_ltd_clips`); a folder
    of frames; or a folder of videos and frame folders. Raises
    ``FileNotFoundError`` / ``ValueError`` naming ``root``."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"{root} does not exist")
    if root.is_file():
        if not _is_video(root):
            raise ValueError(f"{root} is not a video ({', '.join(VIDEO_EXTENSIONS)}) or a folder")
        return [MotionClip(root.name, root, False)]
    ltd = discover_ltd_clips(root)
    if ltd:
        return [MotionClip(c.clip_id, c.path, c.is_frame_folder) for c in ltd]
    if list_images(root):
        return [MotionClip(root.name or str(root), root, True)]
    clips = []
    for p in sorted(root.iterdir(), key=lambda q: natural_key(q.name)):
        if _is_video(p):
            clips.append(MotionClip(p.name, p, False))
        elif p.is_dir() and not p.name.startswith(".") and list_images(p):
            clips.append(MotionClip(p.name, p, True))
    if not clips:
        raise ValueError(f"{root}: no videos ({', '.join(VIDEO_EXTENSIONS)}), frame folders or LTD day folders")
    return clips


def read_consecutive_frames(clip: MotionClip, max_frames: int, folder_fps: float = 25.0
                            ) -> tuple[np.ndarray, float]:
    """The first ``max_frames`` consecutive frames of a clip, every frame
    (full rate), as uint8 ``(N, H, W)``, and the frame rate (FPS; from the
    video, ``folder_fps`` for frame folders). Raises ``UnreadableClipError``."""
    if max_frames < 2:
        raise ValueError(f"max_frames must be >= 2, got {max_frames}")
    frames: list[np.ndarray] = []
    if clip.is_frame_folder:
        for f in list_images(clip.path)[:max_frames]:
            try:
                img = read_grey(f)
            except ImageFileError as e:
                raise UnreadableClipError(e.path, e.reason) from None
            if frames and img.shape != frames[0].shape:
                raise UnreadableClipError(f, f"frame size {img.shape} differs from {frames[0].shape}")
            frames.append(img)
        fps = float(folder_fps)
    else:
        cap = cv2.VideoCapture(str(clip.path))
        try:
            if not cap.isOpened():
                raise UnreadableClipError(clip.path,
                                          "cv2.VideoCapture cannot open it (corrupt file or unsupported codec)")
            fps = float(cap.get(cv2.CAP_PROP_FPS))
            while len(frames) < max_frames:
                ok, frame = cap.read()
                if not ok or frame is None:
                    break
                frames.append(np.ascontiguousarray(_to_grey(frame)))
        except cv2.error as e:
            raise UnreadableClipError(clip.path, f"OpenCV error: {e}") from e
        finally:
            cap.release()
        if frames and frames[0].dtype != np.uint8:
            raise UnreadableClipError(clip.path, f"expected 8-bit frames, got {frames[0].dtype}")
    if len(frames) < 2:
        raise UnreadableClipError(clip.path, f"{len(frames)} frame(s) could be read, need at least 2 consecutive")
    return np.stack(frames).astype(np.uint8, copy=False), fps
