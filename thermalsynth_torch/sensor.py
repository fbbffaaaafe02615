"""What the real camera adds to the scene: shake and drift, automatic-gain
breathing, tone, sensor and fixed-pattern noise, optics blur and video
compression (domain randomisation of the whole clip).

Why. Real LTD footage is 25 FPS video from a camera on a pole: consecutive
frames move by a fraction of a pixel to about a pixel in the wind, the
camera's automatic gain breathes by a few levels from frame to frame, every
frame carries its own sensor noise, and the recorder compresses it. The
paper's 1 FPS temporal medians carry none of that, and neither did our
procedural clips, whose quay, wall, wires and pole never moved between frames:
a detector trained on them learns that an edge that moves is a fall (a real
still shifted by 0, 0.5 and 1 px across its three frames read as a fall with
probability 0.95).

Where it acts. The shake moves the whole composite frame, background and
person together (a point on the quay stays on the quay), and is applied inside
the water warp as one homography per frame (:func:`shaken_homographies`), so
it costs nothing beyond the warp and never resamples twice. Everything else
acts on the warped crops ``(T, 185, 115)``, 8-bit levels, which is where the
pixels the detector sees are (six times fewer than the full frame).

Layout (as kornia's filters): pure kernels over numpy arrays
(:func:`shaken_homographies`, :func:`tone`, :func:`breathe`,
:func:`add_noise`, :func:`blur`, :func:`jpeg_roundtrip`); one frozen
:class:`SensorParams` holding a clip's draws, all drawn in
:meth:`SensorParams.sample`; :func:`apply_sensor` runs the chain. Ranges and
their units are the fields of ``config.SensorConfig``.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import cv2
import numpy as np

from .checks import require_finite


def shaken_homographies(homography: np.ndarray, shift_px: np.ndarray) -> np.ndarray:
    """Per-frame warp homographies for a camera whose image moved by ``shift_px``.

    ``homography``: (3, 3) image pixels -> output pixels (:func:`warp.water_homography`).
    ``shift_px``: (T, 2) image-content displacement ``(dx, dy)`` of each frame,
    pixels. A frame whose content moved by ``d`` is ``shaken(x) = frame(x - d)``,
    so its crop is the unshaken crop of ``H @ T(d)``. Returns (T, 3, 3) float64.

    >>> h = shaken_homographies(np.eye(3), np.array([[0.5, -1.0]]))
    >>> h[0, :2, 2].tolist()
    [0.5, -1.0]
    """
    shift = np.asarray(shift_px, dtype=np.float64)
    if shift.ndim != 2 or shift.shape[1] != 2:
        raise ValueError(f"shaken_homographies: shift_px must be (T, 2), got shape {shift.shape}")
    require_finite("shaken_homographies shift_px", shift)
    trans = np.tile(np.eye(3), (len(shift), 1, 1))
    trans[:, 0, 2] = shift[:, 0]
    trans[:, 1, 2] = shift[:, 1]
    return np.asarray(homography, dtype=np.float64)[None] @ trans


def tone(x: np.ndarray, brightness: float, contrast: float, gamma: float) -> np.ndarray:
    """Display tone of a whole clip: ``255 (x/255)^gamma``, then contrast about
    mid-grey 128 and a brightness offset. ``x`` in 8-bit levels [0, 255]
    (float); brightness in levels, contrast and gamma dimensionless (> 0).
    Result float32, not clipped."""
    y = x.astype(np.float32, copy=True)
    if gamma != 1.0:
        np.clip(y, 0.0, 255.0, out=y)
        y = np.float32(255.0) * np.power(y * np.float32(1.0 / 255.0), np.float32(gamma))
    if contrast != 1.0 or brightness != 0.0:
        y = (y - np.float32(128.0)) * np.float32(contrast) + np.float32(128.0 + brightness)
    return y


def breathe(x: np.ndarray, gain: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Automatic-gain breathing: frame ``t`` of ``x`` (T, H, W), 8-bit levels,
    becomes ``gain[t] * x[t] + offset[t]`` (gain dimensionless, offset levels)."""
    g = np.asarray(gain, np.float32).reshape(-1, 1, 1)
    o = np.asarray(offset, np.float32).reshape(-1, 1, 1)
    return x * g + o


def add_noise(x: np.ndarray, rng: np.random.Generator, sigma: float, fpn_sigma: float) -> np.ndarray:
    """Sensor noise, 8-bit levels: independent Gaussian noise of std ``sigma``
    in every pixel of every frame, plus fixed-pattern noise (a column offset
    and a row offset of std ``fpn_sigma`` each, the same in every frame, as a
    microbolometer's uncorrected column and row gains leave)."""
    t, h, w = x.shape
    y = x
    if sigma > 0.0:
        y = y + rng.standard_normal((t, h, w), dtype=np.float32) * np.float32(sigma)
    if fpn_sigma > 0.0:
        cols = rng.standard_normal(w, dtype=np.float32) * np.float32(fpn_sigma)
        rows = rng.standard_normal(h, dtype=np.float32) * np.float32(fpn_sigma)
        y = y + cols[None, None, :] + rows[None, :, None]
    return y


def blur(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian optics blur of each frame, std ``sigma`` pixels (0: unchanged),
    reflected border."""
    if sigma <= 0.0:
        return x
    k = 2 * int(np.ceil(3.0 * sigma)) + 1
    return np.stack([cv2.GaussianBlur(np.asarray(f, np.float32), (k, k), sigma, borderType=cv2.BORDER_REFLECT)
                     for f in x])


def jpeg_roundtrip(x: np.ndarray, quality: int) -> np.ndarray:
    """Each frame of ``x`` (T, H, W) uint8 encoded and decoded by libjpeg at
    ``quality`` (1-100): the recorder's compression. uint8 out."""
    out = np.empty_like(x)
    for i, f in enumerate(x):
        ok, buf = cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:
            raise RuntimeError(f"jpeg_roundtrip: libjpeg failed to encode a {f.shape} frame at quality {quality}")
        out[i] = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return out


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    lo, hi = float(r[0]), float(r[1])
    return lo if hi <= lo else float(rng.uniform(lo, hi))


def log_uniform(rng: np.random.Generator, r: tuple[float, float]) -> float:
    """Log-uniform in ``[lo, hi]`` (both > 0); ``lo`` without a draw when the
    range is one value, so a degenerate range leaves the stream untouched."""
    lo, hi = float(r[0]), float(r[1])
    return lo if hi <= lo else float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


@dataclasses.dataclass(frozen=True)
class SensorParams:
    """The sensor draws of one clip (units as in ``config.SensorConfig``).

    ``shift_px`` (T, 2) content displacement per frame, pixels; ``gain`` (T,)
    and ``offset`` (T,) levels: breathing; ``brightness`` (levels),
    ``contrast``, ``gamma``: the clip's tone; ``noise_sigma``, ``fpn_sigma``
    levels; ``blur_sigma`` pixels; ``jpeg_quality`` 0 for none, else 1-100;
    ``noise_seed`` seeds the noise fields.
    """

    shift_px: np.ndarray
    gain: np.ndarray
    offset: np.ndarray
    brightness: float = 0.0
    contrast: float = 1.0
    gamma: float = 1.0
    noise_sigma: float = 0.0
    fpn_sigma: float = 0.0
    blur_sigma: float = 0.0
    jpeg_quality: int = 0
    noise_seed: int = 0

    @classmethod
    def identity(cls, n_frames: int) -> SensorParams:
        return cls(np.zeros((n_frames, 2)), np.ones(n_frames), np.zeros(n_frames))

    @classmethod
    def sample(cls, rng: np.random.Generator, sc: Any, n_frames: int) -> SensorParams:
        """Every draw of a clip, in one place. ``sc``: a ``config.SensorConfig``.

        Shake: with probability ``still_ratio`` none; else the frames share a
        pointing offset (uniform in ±``pointing_px``, per axis), move with a
        constant drift (uniform in ±``drift_px`` per frame, per axis, centred on
        the middle frame) and jitter independently (Gaussian, its std uniform
        in [0, ``jitter_px``]).
        """
        t = int(n_frames)
        shift = np.zeros((t, 2))
        if rng.uniform() >= sc.still_ratio:
            d0 = rng.uniform(-1.0, 1.0, 2) * sc.pointing_px
            v = rng.uniform(-1.0, 1.0, 2) * sc.drift_px
            sj = rng.uniform(0.0, 1.0) * sc.jitter_px
            steps = np.arange(t, dtype=np.float64) - (t - 1) / 2.0
            shift = d0[None] + steps[:, None] * v[None] + rng.standard_normal((t, 2)) * sj
        gain = 1.0 + rng.standard_normal(t) * sc.gain_jitter
        offset = rng.standard_normal(t) * sc.offset_jitter
        gamma = log_uniform(rng, sc.gamma)
        jpeg_q = int(round(_u(rng, sc.jpeg_quality))) if rng.uniform() < sc.jpeg_ratio else 0
        return cls(shift_px=shift, gain=gain, offset=offset,
                   brightness=_u(rng, sc.brightness), contrast=_u(rng, sc.contrast), gamma=gamma,
                   noise_sigma=_u(rng, sc.noise_sigma), fpn_sigma=_u(rng, sc.fpn_sigma),
                   blur_sigma=_u(rng, sc.blur_sigma), jpeg_quality=jpeg_q,
                   noise_seed=int(rng.integers(2**63)))

    def as_dict(self) -> dict:
        """Fixed-shape values for sample metadata (``default_collate`` batches
        them): float64 arrays, floats and ints."""
        return {f.name: (np.asarray(v, np.float64) if isinstance(v, np.ndarray) else v)
                for f in dataclasses.fields(self) for v in [getattr(self, f.name)]}


def apply_sensor(crops: np.ndarray, p: SensorParams) -> np.ndarray:
    """The sensor chain after the (shaken) warp: tone, breathing, blur,
    noise, rounding to 8 bits, compression.

    ``crops``: (T, H, W) float, 8-bit levels. Returns float32 (T, H, W) in
    8-bit levels, integers in [0, 255] (the camera's output is 8-bit).
    """
    require_finite("apply_sensor crops", crops)
    y = tone(crops, p.brightness, p.contrast, p.gamma)
    y = breathe(y, p.gain, p.offset)
    y = blur(y, p.blur_sigma)
    y = add_noise(y, np.random.default_rng(p.noise_seed), p.noise_sigma, p.fpn_sigma)
    q = np.clip(np.rint(y), 0.0, 255.0).astype(np.uint8)
    if p.jpeg_quality > 0:
        q = jpeg_roundtrip(q, p.jpeg_quality)
    return q.astype(np.float32)


__all__ = ["SensorParams", "add_noise", "apply_sensor", "blur", "breathe", "jpeg_roundtrip",
           "shaken_homographies", "tone"]
