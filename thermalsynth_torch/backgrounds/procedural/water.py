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
           "near_std", "WATER_INDEX_LWIR", "fresnel_reflectance", "SceneMirror", "scene_mirror", "mirrored_scene",
           "scene_reflection", "MIRROR_MEAN_ROWS", "draw_far_shore"]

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


# --------------------------------------------------------------------------- mirrored scene

#: Complex refractive index of water near 10 um (Hale & Querry 1973: n = 1.218, k = 0.051),
#: the middle of a microbolometer's 8-14 um band.
WATER_INDEX_LWIR = complex(1.218, 0.051)


def fresnel_reflectance(cos_i: np.ndarray, index: complex = WATER_INDEX_LWIR) -> np.ndarray:
    """Unpolarised Fresnel reflectance (0..1) of a flat water surface for
    incidence cosines ``cos_i`` (1 = looking straight down, 0 = grazing).

    At 10 um water reflects about 1 % looking straight down and most of the
    scene at grazing angles, which is why the far water of the harbour shows
    the buildings across it.
    """
    c = np.clip(np.asarray(cos_i, np.float64), 0.0, 1.0)
    ct = np.sqrt(index * index - (1.0 - c * c) + 0j)
    rs = (c - ct) / (c + ct)
    rp = (index * index * c - ct) / (index * index * c + ct)
    return 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)


@dataclasses.dataclass(frozen=True)
class SceneMirror:
    """The far scene as the water of one clip mirrors it (static per clip).

    ``source`` holds rows ``0..water_top_y`` of the static layer above the water
    (buildings, far shore, sky), blurred, ``(R, W)`` levels; the rows of the
    camera housing are replaced by the sky. A water pixel at row ``y`` sees the
    scene row ``2 * water_top_y - y`` of its own column (a flat mirror about the
    far shore line: exact for a vertical facade standing at the far shore),
    moved by ``disp_px`` rows per unit of the along-view facet slope and
    ``disp_x_px`` columns per unit of the across-view slope, because a tilted
    facet turns the reflected ray. Facets too small for a pixel to resolve
    (far water) do not move it but average it: there the pixel sees
    ``wide_seen``, the scene blurred by the spread of the slopes at its unmoved
    mirror position, in the share ``1 - resolved``.
    """

    source: np.ndarray  # (R, W) float32 levels
    wide_seen: np.ndarray  # (P,) float32 levels: the scene blurred by the slope spread, at the unmoved mirror rows
    resolved: np.ndarray  # (P,) float32 0..1 share of the slopes the pixel resolves
    col: np.ndarray  # (P,) float32 column of each water pixel (centre), px
    row: np.ndarray  # (P,) float32 mirrored row, px
    weight: np.ndarray  # (P,) float32 strength times Fresnel reflectance
    row_of: np.ndarray  # (P,) int64 index of the pixel's image row among the water rows
    disp_px: float
    disp_x_px: float
    top_row: float  # first scene row (below the camera housing)


def draw_far_shore(rng: np.random.Generator, scene: np.ndarray, water_top_y: float, x_edge: float, sky: float,
                   scale: tuple[float, float]) -> None:
    """What the water mirrors right above its far end, into the scene rows
    (in place, levels): with probability one half the harbour basin going on
    beyond the shore line (8..30 rows from the shore line up, left of the quay
    edge plus 0..60 px, pulled to 0..40 % of its way from the sky level: water
    that itself reflects the sky), then 2..8 horizontal features of the far
    shore (quay edges, moored hulls, a lit promenade, railings), 1..4 rows
    thick in the 30 rows above the shore line, 20..200 px long, each
    ``N(+20, 40)`` levels off the scene behind it.

    Why: the real winter frames' far water shows bright bands on dark water
    (the std of the crop's far row means about their smooth, ``far_bands`` of
    ``benchmarks/background_stats.py``: 10.0 and 13.4 levels) that the far
    band of blocks and windows drawn for the direct view cannot give its mirror
    (procedural p90 4.1 levels without the mirror).
    """
    sx, sy = scale
    h, w = scene.shape
    if rng.uniform() < 0.5:
        y0 = max(0, int(water_top_y - rng.uniform(8.0, 30.0) * sy))
        xb = min(w, int(x_edge + rng.uniform(0.0, 60.0) * sx))
        band = scene[y0:, :xb]
        band[:] = np.float32(sky) + (band - np.float32(sky)) * np.float32(rng.uniform(0.0, 0.4))
    for _ in range(int(rng.integers(2, 9))):
        y0 = int(water_top_y - rng.uniform(1.0, 30.0) * sy)
        y1 = min(h, y0 + max(1, int(round(rng.uniform(1.0, 4.0) * sy))))
        x0 = int(rng.uniform(0.0, 0.15) * w)  # the far water lies at the left; mirrored columns are its own
        x1 = min(w, x0 + int(rng.uniform(20.0, 200.0) * sx))
        if y0 < 0 or y0 >= y1:
            continue
        seg = scene[y0:y1, x0:x1]
        np.clip(seg + np.float32(rng.normal(20.0, 40.0)), 0.0, 255.0, out=seg)


def scene_mirror(img: np.ndarray, lay: Layout, water_top_y: float, horizon_y: float, focal_px: float,
                 sky: float, top_row: float, strength: float, disp_px: float, disp_x_px: float,
                 blur_px: tuple[float, float], resolved: np.ndarray) -> SceneMirror:
    """Build the mirror of one clip from the static layer ``img`` (levels, ``(H, W)``
    or its rows above the water).

    ``strength`` (0..) scales the Fresnel reflectance at each pixel's viewing
    angle (the camera's depression angle below the horizon row ``horizon_y``,
    pinhole focal length ``focal_px`` in rows); ``disp_px`` / ``disp_x_px``
    are the row / column shifts per unit facet slope; ``blur_px`` ``(x, y)``
    the blur of the mirrored scene, px; ``resolved`` ``(P,)`` the share (0..1)
    of the wave slopes each water pixel resolves (:class:`Waves`).
    """
    w = img.shape[1]
    rows = int(math.ceil(water_top_y))
    wy, wx = np.divmod(lay.water_idx, w)
    # Only the columns the water can reach (its own, moved by up to 4 slope stds, plus the blur
    # kernels' 4-sigma radius) are blurred: about half the frame's width.
    wide_x = max(disp_x_px, blur_px[0])
    reach = int(math.ceil(4.0 * disp_x_px + 4.0 * wide_x)) + 2
    cols = min(w, int(wx.max()) + 1 + reach) if wx.size else w
    src = np.array(img[:rows, :cols], np.float32)
    src[: int(math.ceil(top_row))] = np.float32(sky)
    wide = cv2.GaussianBlur(src, (0, 0), sigmaX=wide_x, sigmaY=max(disp_px, blur_px[1]),
                            borderType=cv2.BORDER_REPLICATE)
    src = cv2.GaussianBlur(src, (0, 0), sigmaX=max(blur_px[0], 0.1), sigmaY=max(blur_px[1], 0.1),
                           borderType=cv2.BORDER_REPLICATE)
    # The water's rows are contiguous; the reflectance depends on the row only.
    y_min = int(wy.min()) if wy.size else 0
    row_of = wy - y_min
    yc_rows = np.arange(int(row_of.max()) + 1 if wy.size else 1) + y_min + 0.5
    cos_i = np.sin(np.arctan2(np.maximum(yc_rows - horizon_y, 0.0), focal_px))
    weight = (strength * fresnel_reflectance(cos_i)).astype(np.float32)[row_of]
    col = wx.astype(np.float32)
    row = (2.0 * water_top_y - (wy + 0.5)).astype(np.float32)
    wide_seen = _bilinear(wide, np.clip(row, np.float32(top_row), np.float32(rows - 1)), col)
    return SceneMirror(source=src, wide_seen=wide_seen, resolved=np.asarray(resolved, np.float32),
                       col=col, row=row,
                       weight=weight, row_of=row_of.astype(np.int64), disp_px=float(disp_px),
                       disp_x_px=float(disp_x_px), top_row=float(top_row))


def _bilinear(img: np.ndarray, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``img`` ``(R, W)`` sampled at rows ``r`` and columns ``c`` already clamped to it."""
    rows, w = img.shape
    r0 = np.minimum(r.astype(np.int64), rows - 2)
    c0 = np.minimum(c.astype(np.int64), w - 2)
    fr, fc = r - r0, c - c0
    flat = img.ravel()
    i0 = r0 * w + c0
    top = flat[i0] + (flat[i0 + 1] - flat[i0]) * fc
    bot = flat[i0 + w] + (flat[i0 + w + 1] - flat[i0 + w]) * fc
    return top + (bot - top) * fr


def mirrored_scene(m: SceneMirror, slope: np.ndarray, slope_x: np.ndarray) -> np.ndarray:
    """Reflected scene levels at the water pixels, ``(P,)`` float32, for the
    resolved facet slope fields ``slope`` (along the view) and ``slope_x``
    (across it), in units of the clip's slope std, ``(P,)``: the mirrored
    position moved by the slopes, sampled bilinearly and clamped to the scene
    (above its top the sky, below its bottom the far shore line, beyond its
    sides its edge columns), mixed with the unmoved wide mirror by the
    pixel's unresolved share."""
    rows, w = m.source.shape
    lo_r, hi_r = np.float32(m.top_row), np.float32(rows - 1)
    r = np.clip(m.row - np.float32(m.disp_px) * slope, lo_r, hi_r)
    c = np.clip(m.col + np.float32(m.disp_x_px) * slope_x, np.float32(0.0), np.float32(w - 1))
    sharp = _bilinear(m.source, r, c)
    return m.wide_seen + (sharp - m.wide_seen) * m.resolved


#: Rows over which the mirror's mean level is smoothed before it is removed, px (Gaussian std):
#: bands thinner than this (the mirrored floors, roofs and far shore line) stay, the near-to-far
#: level change (already in :func:`water_static`) goes.
MIRROR_MEAN_ROWS = 12.0


def scene_reflection(m: SceneMirror, seen: np.ndarray, row_mean: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The reflection's level change at the water pixels, ``(P,)`` float32, for
    mirrored levels ``seen`` (:func:`mirrored_scene`), less its mean level per
    image row smoothed over :data:`MIRROR_MEAN_ROWS` rows: the water's level
    from near to far is already set by :func:`water_static` (the sky's cold
    reflection included), so the mirror adds the structure of the scene (its
    bands and blobs), not a second copy of that gradient. Pass the ``row_mean``
    returned for the first frame back for the others, so that the frames
    differ by the waves only."""
    term = m.weight * seen
    if row_mean is None:
        n = np.bincount(m.row_of).astype(np.float64)
        s = np.bincount(m.row_of, weights=term)
        half = int(math.ceil(3.0 * MIRROR_MEAN_ROWS))
        k = np.exp(-0.5 * (np.arange(-half, half + 1) / MIRROR_MEAN_ROWS) ** 2)
        # a weighted mean (sums over counts) so that the first and last rows are not pulled to 0
        row_mean = (np.convolve(s, k, "same") / np.maximum(np.convolve(n, k, "same"), 1e-9)).astype(np.float32)
    return term - row_mean[m.row_of], row_mean
