"""The moving water: travelling wave components in ground metres
(:func:`sample_waves`, :func:`wave_texture`), capillary ripples
(:func:`ripples`), the per-clip water base level (:func:`water_static`) and
specular glints (:func:`specular_glint`); levels are 8-bit, arrays are over the water
pixels ``(P,)`` of :class:`~.geometry.Layout`."""
from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from .conditions import Look, ProceduralParams
from .geometry import Layout
from .noise import smooth_noise

__all__ = ["Waves", "sample_waves", "wave_texture", "ripples", "water_static", "specular_glint", "point_glints",
           "near_std"]

_G = 9.81  # m/s^2, deep-water dispersion omega^2 = g k


@dataclasses.dataclass(frozen=True)
class Waves:
    """Static wave basis of one clip and its per-frame time weights."""

    cos_sin: np.ndarray  # (2N, P) attenuated cos(theta), sin(theta)
    amp: np.ndarray  # (N,) texture amplitude per component, levels
    omega: np.ndarray  # (N,) rad/s
    resolved: np.ndarray  # (P,) 0..1 fraction of wave amplitude the pixel resolves
    env_k: np.ndarray  # (M, 2) wave vectors of the gust envelope, rad/m
    env_phase: np.ndarray  # (M,)
    env_omega: np.ndarray  # (M,)
    env_depth: float


def sample_waves(rng: np.random.Generator, prm: ProceduralParams, lay: Layout) -> Waves:
    """Random wave components (wind-driven spectrum with a main direction).

    Each component is a travelling sinusoid in ground metres; its image-space
    frequency at every pixel (through the Jacobian) sets an anti-aliasing
    attenuation, so far water smooths out instead of showing moire.
    """
    n = prm.n_waves
    lam = np.exp(rng.uniform(np.log(prm.wave_length_m[0]), np.log(prm.wave_length_m[1]), n))
    k = 2.0 * np.pi / lam
    theta0 = rng.uniform(0.0, 2.0 * np.pi)
    ang = theta0 + rng.normal(0.0, 1.0, n)
    kx, ky = k * np.cos(ang), k * np.sin(ang)
    # Brightness follows surface slope; the slope spectrum of wind waves is
    # roughly flat in k, with a per-clip tilt. Perspective squeezes the
    # ground ~5x vertically near the camera, which turns these ripples into
    # the short horizontal dashes of the real LTD water.
    amp = lam ** rng.uniform(-0.2, 0.3)
    amp /= np.sqrt(0.5 * np.sum(amp**2))
    phase = rng.uniform(0.0, 2.0 * np.pi, n)
    # Phases theta = kx X + ky Y + phase and the squared image-space frequency
    # |J^T k|^2 (rad/px)^2 = k^T (J J^T) k are both linear in per-pixel
    # features, so each is one small product instead of many array passes.
    # einsum rather than @: these products are too small for BLAS threads,
    # which only spin and double the CPU time in parallel data loaders.
    k_lin = np.stack([kx, ky, phase], 1).astype(np.float32)
    k_quad = np.stack([kx * kx, 2.0 * kx * ky, ky * ky], 1).astype(np.float32)
    theta = np.einsum("nk,kp->np", k_lin, lay.water_feat)
    att = np.einsum("nk,kp->np", k_quad, lay.water_jjt)
    np.multiply(att, np.float32(-0.5 / 2.3**2), out=att)  # Nyquist is pi rad/px
    np.exp(att, out=att)
    amp32 = amp.astype(np.float32)
    resolved = np.sqrt(np.einsum("n,np->p", np.square(amp32), np.square(att)) / np.float32(np.sum(amp**2)))
    cos_sin = np.empty((2 * n, theta.shape[1]), np.float32)
    np.cos(theta, out=cos_sin[:n])
    np.sin(theta, out=cos_sin[n:])
    cos_sin[:n] *= att
    cos_sin[n:] *= att
    m = 2
    env_lam = rng.uniform(8.0, 30.0, m)
    env_ang = theta0 + rng.normal(0.0, 0.4, m)
    env_k = np.stack([np.cos(env_ang), np.sin(env_ang)], 1) * (2.0 * np.pi / env_lam)[:, None]
    drift = rng.uniform(0.5, 3.0, m)  # m/s: gust patches drift with the wind
    return Waves(
        cos_sin=cos_sin,
        amp=amp.astype(np.float32),
        omega=np.sqrt(_G * k).astype(np.float32),
        resolved=resolved.astype(np.float32),
        env_k=env_k.astype(np.float32),
        env_phase=rng.uniform(0.0, 2.0 * np.pi, m).astype(np.float32),
        env_omega=(drift * 2.0 * np.pi / env_lam).astype(np.float32),
        env_depth=float(rng.uniform(0.0, 0.45)),
    )


def wave_texture(waves: Waves, lay: Layout, t_s: float) -> np.ndarray:
    """Unit-std-ish water texture at time ``t_s`` seconds, (P,) float32."""
    wt = waves.omega * np.float32(t_s)
    weights = np.concatenate([waves.amp * np.cos(wt), waves.amp * np.sin(wt)]).astype(np.float32)
    tex = np.einsum("n,np->p", weights, waves.cos_sin)  # cos(th - wt) = cos th cos wt + sin th sin wt
    gx, gy = lay.water_xy
    env = np.zeros_like(tex)
    for kk, ph, om in zip(waves.env_k, waves.env_phase, waves.env_omega, strict=True):
        env += np.cos(kk[0] * gx + kk[1] * gy + (ph - om * np.float32(t_s)))
    return tex * (1.0 + waves.env_depth * 0.7 * env)


_RIPPLE_TAU_S = 0.3  # s, correlation time of capillary ripples


def ripples(
    rng: np.random.Generator, lay: Layout, prev: np.ndarray | None, dt_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ripple texture, both parts unit std, (P,): far-field streaks
    (horizontally stretched: perspective squeezes the unresolved waves
    vertically) and near-field fine chop (short horizontal dashes, a few px).

    Capillary ripples decorrelate within ~0.3 s, so the underlying white field
    is an AR(1) process over frames: practically new at 1 FPS, smooth at video
    rates. Returns ``(streak, chop, white)``; pass ``white`` back as ``prev``.
    """
    y0, y1, x0, x1 = lay.water_box
    white = rng.standard_normal((y1 - y0, x1 - x0), dtype=np.float32)
    if prev is not None:
        rho = math.exp(-dt_s / _RIPPLE_TAU_S)
        white = prev * np.float32(rho) + white * np.float32(math.sqrt(1.0 - rho * rho))
    streak = cv2.GaussianBlur(white, (0, 0), sigmaX=1.6, sigmaY=0.55).ravel()[lay.water_box_idx]
    chop = cv2.GaussianBlur(white, (0, 0), sigmaX=0.75, sigmaY=0.35).ravel()[lay.water_box_idx]
    # 1 / sqrt(4 pi sx sy): the std of blurred unit white noise
    return (
        streak * np.float32(math.sqrt(4.0 * math.pi * 1.6 * 0.55)),
        chop * np.float32(math.sqrt(4.0 * math.pi * 0.75 * 0.35)),
        white,
    )


def water_static(rng: np.random.Generator, lay: Layout, look: Look) -> tuple[np.ndarray, np.ndarray]:
    """Per-clip water base level (P,), levels, and the weight (0.5..1) of the
    far-field streaks."""
    base = look.asphalt - look.contrast
    far = look.water_far * np.exp(-lay.water_far / look.water_far_len)
    wall_refl = rng.uniform(-5.0, 25.0) * np.exp(-lay.water_wall_dist / rng.uniform(3.0, 10.0))
    slow = rng.uniform(1.0, 6.0) * rng.standard_normal() * (lay.water_xy[0] / 8.0)  # across-channel gradient
    # Slicks and wind patches: large areas of calmer or rougher water that
    # reflect a different part of the sky.
    y0, y1, x0, x1 = lay.water_box
    slicks = smooth_noise(rng, (y1 - y0, x1 - x0), (4, 2)).ravel()[lay.water_box_idx] * rng.uniform(2.0, 12.0)
    return (base + far + wall_refl + slow + slicks).astype(np.float32), np.float32(rng.uniform(0.5, 1.0))


def specular_glint(z: np.ndarray, look: Look) -> np.ndarray:
    """Specular reflections of warm surroundings, levels: bright where the
    facet slope ``z`` (texture in stds) is near ``glint_thr``, i.e. thin
    crinkled lines along a contour of the slope field. The expected value is
    removed so that the glints do not shift the water's mean level."""
    w, s0 = look.glint_width, look.glint_thr
    mean = w / math.sqrt(1.0 + w * w) * math.exp(-0.5 * s0 * s0 / (1.0 + w * w))
    return look.glint * (np.exp(np.square((z - s0) * (1.0 / w)) * np.float32(-0.5)) - np.float32(mean))


def near_std(tex: np.ndarray, lay: Layout) -> float:
    """Std of the texture over the near water (resolved waves), levels."""
    near = lay.water_xy[1] < 40.0
    sel = tex[near] if np.any(near) else tex
    return float(sel.std()) if sel.size else 1.0


def point_glints(white: np.ndarray, lay: Layout, z: float, amp: float) -> np.ndarray:
    """Small specular specks (look "measured"), levels over the water pixels (P,):
    where the AR(1) ripple field ``white`` (unit std, box-shaped) exceeds
    ``z`` stds, a speck of 1..4 px (horizontal dashes, as perspective squeezes
    the facets) of peak about ``amp`` levels. The field is the ripples' own,
    so the specks flicker at the ripples' 0.3 s correlation time and cost no
    random draw."""
    if amp <= 0.0:
        return np.zeros(lay.water_box_idx.shape, np.float32)
    hot = np.clip((white - np.float32(z)) * np.float32(2.0), 0.0, 1.0)
    hot = cv2.GaussianBlur(hot, (0, 0), sigmaX=0.8, sigmaY=0.4)
    return hot.ravel()[lay.water_box_idx] * np.float32(2.0 * amp)
