"""One procedural clip (:func:`procedural_harbour`: the static layer once,
then the water and the sensor noise per frame) and the background source
that serves them by index (:class:`ProceduralHarbourSource`)."""
from __future__ import annotations

import cv2
import numpy as np

from ...camera import LTD_HFOV_DEG, focal_from_hfov
from ..base import BackgroundClip
from .conditions import HarbourConditions, MeasuredLook, MirrorLook, ProceduralParams, sample_conditions, sample_look
from .drawing import draw_far_band, draw_pole, draw_quay, draw_wall, overlays, surface_grain
from .geometry import REF_H, REF_W, HarbourGeometry, layout
from .noise import sensor_noise
from .water import (
    draw_far_shore,
    mirrored_scene,
    near_std,
    point_glints,
    ripples,
    sample_waves,
    scene_mirror,
    scene_reflection,
    specular_glint,
    water_static,
    wave_texture,
)

__all__ = ["procedural_harbour", "ProceduralHarbourSource"]


def procedural_harbour(
    rng: np.random.Generator,
    frame_size: tuple[int, int] = (REF_H, REF_W),
    n_frames: int = 3,
    geometry: HarbourGeometry | None = None,
    params: ProceduralParams | None = None,
    conditions: HarbourConditions | None = None,
    return_occlusion: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Render one procedural harbour clip.

    Args:
        rng: the only source of randomness (the global RNG is never used).
        frame_size: ``(H, W)`` in pixels.
        n_frames: number of consecutive frames ``T`` (``dt_s`` apart, 1 s).
        geometry: scene layout for 384x288, scaled to ``frame_size``
            (default :class:`HarbourGeometry`).
        params: generator ranges (default :class:`ProceduralParams`).
        conditions: time and weather; sampled from ``rng`` when ``None``.

    Returns:
        ``uint8`` array ``(T, H, W)`` of 8-bit levels (white = warm). Frame
        ``t`` of a longer clip equals frame ``t`` of a shorter one drawn from
        the same generator state. With ``return_occlusion`` also a bool
        ``(H, W)`` mask of the near occluders drawn (pole, opaque wires,
        railing: coverage above one half), which hide a person behind them.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    geo = (geometry or HarbourGeometry()).scaled(frame_size)
    prm = params or ProceduralParams()
    cond = conditions if conditions is not None else sample_conditions(rng)
    look = sample_look(rng, prm, cond)
    lay = layout(geo)
    h, w = geo.height, geo.width

    img = np.full((h, w), look.asphalt, np.float32)  # water pixels are replaced per frame
    draw_far_band(rng, img, geo, look)
    draw_quay(rng, img, lay, geo, look)
    draw_wall(rng, img, lay, look)
    img[: max(1, int(round(geo.top_bar_height)))] = look.top_bar
    # What the water mirrors: the scene above it before the near overlays (pole, wires) are drawn.
    mirror_src = img[: int(np.ceil(geo.water_top_y))].copy() if prm.scene_reflection[1] > 0.0 else None
    pole_cover = draw_pole(rng, img, geo, look)
    a_ov, v_ov = overlays(rng, geo, look)
    water_base, streak_w = water_static(rng, lay, look)
    waves = sample_waves(rng, prm, lay)

    # Camera: vignetting and AGC jitter fold into one affine map per pixel.
    gain_map = (look.gain * (1.0 - look.vignetting * lay.vig_r2)).astype(np.float32)
    bias = np.float32(110.0 * (1.0 - look.gain) + look.offset)
    img.ravel()[lay.water_idx] = water_base  # so that the optics blur sees plausible water
    img = img * (1.0 - a_ov) + v_ov
    # Optics and bolometer smear every edge by about a pixel.
    img = cv2.GaussianBlur(img, (0, 0), look.blur)
    surface_grain(rng, img, lay, look)
    static = img * gain_map + bias
    idx = lay.water_idx
    a_w, v_w, g_w = a_ov.ravel()[idx], v_ov.ravel()[idx], gain_map.ravel()[idx]
    streak_amp = look.water_tex * (1.0 - waves.resolved) * streak_w
    chop_amp = look.water_tex * waves.resolved * np.float32(0.7)
    tex0 = wave_texture(waves, lay, 0.0)
    tex_scale = np.float32(look.water_tex / max(near_std(tex0, lay), 1e-3))

    noise_seed = int(rng.integers(0, 2**63 - 1))
    # look "measured": its draws come after every v1 draw (v1 stays bit-identical).
    meas = MeasuredLook.sample(rng, look) if prm.look == "measured" else None
    if meas is not None:  # a stronger near-to-far level change, same shape as water_static's
        far = look.water_far * np.exp(-lay.water_far / look.water_far_len)
        water_base = water_base + (meas.far_boost * far).astype(np.float32)
    mirror = None
    if mirror_src is not None:  # its draws come after all others (clips without it stay bit-identical)
        ml = MirrorLook.sample(rng, prm, look)
        draw_far_shore(rng, mirror_src, geo.water_top_y, float(geo.edge_x(geo.water_top_y)), look.sky,
                       (w / REF_W, h / REF_H))
        # the reference camera's pixels are square: its focal length in rows scales with the frame height
        focal = focal_from_hfov(REF_W, LTD_HFOV_DEG) * (h / REF_H)
        mirror = scene_mirror(mirror_src, lay, geo.water_top_y, geo.horizon_y, focal, look.sky,
                              geo.top_bar_height, ml.strength, ml.disp_px, ml.disp_x_px, ml.blur_px, waves.resolved)
    row_mean = None
    out = np.empty((n_frames, h, w), np.uint8)
    white = None
    for t in range(n_frames):
        # One child stream per frame keeps frame t independent of n_frames.
        frng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([noise_seed, t])))
        tex = tex0 if t == 0 else wave_texture(waves, lay, t * prm.dt_s)
        streak, chop, white = ripples(frng, lay, white, prm.dt_s)
        if meas is None:
            wave, chop_lv = tex * tex_scale, chop * chop_amp
            tex = wave + streak * streak_amp + chop_lv
            glint = specular_glint(tex * (1.0 / look.water_tex), look)
        else:
            wave = tex * (tex_scale * np.float32(meas.wave_gain))
            chop_lv = chop * (chop_amp * np.float32(meas.chop_gain))
            tex = wave + streak * streak_amp + chop_lv
            glint = specular_glint(tex * (1.0 / look.water_tex), look) * (chop > np.float32(meas.glint_break))
            glint += point_glints(white, lay, meas.speck_z, meas.speck_amp)
        if mirror is not None:
            # Only the facets a pixel resolves move the mirrored scene; the rest blur it (mirror.wide_seen).
            seen = mirrored_scene(mirror, (wave + chop_lv) * (1.0 / look.water_tex), chop * waves.resolved)
            refl, row_mean = scene_reflection(mirror, seen, row_mean)
            glint = glint + refl
        water = (water_base + tex + glint) * (1.0 - a_w) + v_w
        frame = static + sensor_noise(frng, (h, w), look.noise, look.noise_corr)
        frame.ravel()[idx] += water * g_w + bias - static.ravel()[idx]
        np.clip(frame, 0.0, 255.0, out=frame)
        out[t] = frame.astype(np.uint8)
    if return_occlusion:
        return out, (pole_cover > 0.5) | (a_ov > 0.5)
    return out


# --------------------------------------------------------------------------- source


class ProceduralHarbourSource:
    """Default background source: ``n_clips`` procedural harbour clips.

    Clip ``i`` is a pure function of ``(seed, i, n_frames, frame_size)``: it is
    drawn from ``numpy.random.Generator(PCG64(SeedSequence([seed, i])))``.
    ``clip_id`` is ``"procedural/{seed}/{i}"``; the sampled air temperature and
    timestamp come with the clip.
    """

    def __init__(
        self,
        n_clips: int = 256,
        frame_size: tuple[int, int] = (REF_H, REF_W),
        seed: int = 0,
        n_frames: int = 3,
        geometry: HarbourGeometry | None = None,
        params: ProceduralParams | None = None,
    ) -> None:
        if n_clips < 1:
            raise ValueError(f"n_clips must be >= 1, got {n_clips}")
        if n_frames < 1:
            raise ValueError(f"n_frames must be >= 1, got {n_frames}")
        self.n_clips = int(n_clips)
        self.frame_size = (int(frame_size[0]), int(frame_size[1]))
        self.seed = int(seed)
        self.n_frames = int(n_frames)
        self.geometry = geometry or HarbourGeometry()
        self.params = params or ProceduralParams()

    def __len__(self) -> int:
        return self.n_clips

    def rng(self, index: int) -> np.random.Generator:
        """The generator clip ``index`` is drawn from."""
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, int(index)])))

    def clip(self, index: int, n_frames: int | None = None) -> BackgroundClip:
        """Clip ``index`` with ``n_frames`` (default: the source's) consecutive frames."""
        if not 0 <= index < self.n_clips:
            raise IndexError(f"clip index {index} out of range [0, {self.n_clips})")
        t = self.n_frames if n_frames is None else int(n_frames)
        rng = self.rng(index)
        cond = sample_conditions(rng)
        frames, occlusion = procedural_harbour(rng, self.frame_size, t, self.geometry, self.params, cond,
                                               return_occlusion=True)
        return BackgroundClip(
            frames=frames,
            clip_id=f"procedural/{self.seed}/{index}",
            air_temperature_c=round(cond.air_temperature_c, 1),
            water_temperature_c=round(cond.water_temperature_c, 1),
            timestamp=cond.timestamp,
            occlusion=occlusion,
        )
