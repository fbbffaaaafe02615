"""The water's response to a body that fell in: splash, entry rings, bobbing rings (numpy only).

World frame of :mod:`thermalsynth_torch.scene`: metres, water surface the
plane Z = -drop_m for X < -wall_batter_m, Y along the quay. Everything here is
an *additive* perturbation in 8-bit levels (white = warm) of the frame pixels
whose ray meets that plane beyond the wall's foot, inside the scene's water
polygon and not behind a near occluder (pole, railing); it is exactly 0.0
everywhere else.

Why the water changes level in LWIR. The water's own temperature barely moves;
what the camera sees is emitted water (warm, emissivity ~0.98 at normal
incidence, falling at grazing angles) plus reflected sky (cold). At this
camera's grazing view (5-12 deg above the surface), a facet tilted towards the
camera raises the emissivity and lowers the sky reflection, so it is brighter;
one tilted away is darker. A ring of waves thus modulates the level with the
surface slope along the view direction, sign alternating across each crest
(:attr:`RippleParams.RING_AMPLITUDE_LEVELS`, a few to ~15 levels); the
lateral sides of a ring change the slope only at second order (the sampled
:attr:`~RippleParams.iso_share`). The splash (foam and spray at water
temperature, torn reflections) is a bright-and-dark turbulent patch 1-3 m
across that fades within 0.3-1.0 s; afterwards a floating, bobbing body keeps
sending weak rings at its bobbing period (1-2.5 s).

Waves are deep-water capillary-gravity waves, omega^2 = g k + (sigma / rho) k^3:
for wavelengths 0.2-0.8 m the crests move at the phase speed 0.56-1.12 m/s and
the ring (the wave packet's envelope) at the group speed 0.29-0.56 m/s
(:func:`group_speed`). Perspective squeezes the water 5-15x along the view
direction, so each wave component is attenuated by its image-space frequency
(a Gaussian pixel footprint of :data:`AA_SIGMA_PX`) instead of aliasing.

Speed: only the projected box of the disturbed disc is computed
(:func:`ripple_box`, :func:`ripple_patch`); a 3-frame clip costs well under
1 ms. Random draws: all in :meth:`RippleParams.sample`.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .roi import Box, intersection, polygon_box

__all__ = ["RippleParams", "entry_ripples", "ripple_patch", "ripple_box", "add_ripples", "group_speed",
           "phase_speed", "ring_radius_m", "water_points", "G", "SIGMA_RHO", "AA_SIGMA_PX", "CUTOFF_LEVELS"]

G = 9.81
"""Gravity, m/s^2."""
SIGMA_RHO = 7.4e-5
"""Surface tension over density of (sea) water, m^3/s^2 (0.074 N/m / 1000 kg/m^3)."""
AA_SIGMA_PX = 0.5
"""Standard deviation of the pixel footprint, pixels (box pixel 0.29 px plus the optics' blur):
a component of image frequency f rad/px keeps exp(-(AA_SIGMA_PX f)^2 / 2) of its amplitude."""
CUTOFF_LEVELS = 0.25
"""A component whose amplitude bound falls below this (levels; half the quantisation step) is not
computed: this bounds the disturbed disc, so far rings and late times cost nothing."""
RING_REF_M = 1.0
"""Ring radius at which :attr:`RippleParams.ring_amplitude` holds (the packet has formed), metres;
beyond it the amplitude falls as 1 / sqrt(radius x packet width) (energy over the annulus)."""
_BOX_SIDES = 32


def _omega(k):
    return np.sqrt(G * k + SIGMA_RHO * k**3)


def phase_speed(wavelength_m: float) -> float:
    """Crest speed omega / k of a deep-water capillary-gravity wave, m/s."""
    k = 2.0 * math.pi / wavelength_m
    return float(_omega(k) / k)


def group_speed(wavelength_m: float) -> float:
    """Envelope (ring) speed d omega / d k = (g + 3 (sigma/rho) k^2) / (2 omega), m/s."""
    k = 2.0 * math.pi / wavelength_m
    return float((G + 3.0 * SIGMA_RHO * k**2) / (2.0 * _omega(k)))


def _check_range(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    a, b = (float(v) for v in value)
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise ValueError(f"RippleParams.sample: {name} must be a [min, max] pair within [{lo}, {hi}], got {value}")
    return a, b


@dataclasses.dataclass(frozen=True)
class RippleParams:
    """Every random quantity of one fall's water disturbance (one :meth:`sample` call).

    Ring packet: ``wavelength_m`` (its carrier), ``ring_amplitude`` (levels at
    the start, before spreading), ``ring_damping_s`` (amplitude e-folding
    time), ``packet_crests`` (crests in the packet at first), ``packet_spread``
    (the packet's half-width grows by this times the group speed per second:
    dispersion), ``iso_share`` (share of the level that does not depend on the
    view direction), ``ring_phase`` (rad). Splash: ``splash_diameter_m``,
    ``splash_duration_s``, ``splash_amplitude`` (levels), ``splash_bias``
    (share of the splash that is net bright: foam and spray at water
    temperature over a sky-reflecting surface), ``splash_k`` (M, 2) rad/m,
    ``splash_omega`` (M,) rad/s and ``splash_phase`` (M,) rad: the turbulence's
    modes. Bobbing: ``bob_period_s``, ``bob_amplitude`` (levels),
    ``bob_decay_s`` (the bobbing's e-folding time), ``bob_reach_m`` (e-folding
    distance of the weak rings before the ambient chop hides them),
    ``bob_phase`` (rad).
    """

    wavelength_m: float
    ring_amplitude: float
    ring_damping_s: float
    packet_crests: float
    packet_spread: float
    iso_share: float
    ring_phase: float
    splash_diameter_m: float
    splash_duration_s: float
    splash_amplitude: float
    splash_bias: float
    splash_k: np.ndarray
    splash_omega: np.ndarray
    splash_phase: np.ndarray
    bob_period_s: float
    bob_amplitude: float
    bob_decay_s: float
    bob_reach_m: float
    bob_phase: float

    WAVELENGTH_M = (0.2, 0.8)
    """Ring carrier wavelength, metres (log-uniform); group speed 0.29-0.56 m/s, phase speed 0.56-1.12 m/s."""
    RING_AMPLITUDE_LEVELS = (3.0, 15.0)
    """Ring level amplitude on resolved water, near side, at radius RING_REF_M, 8-bit levels (uniform)."""
    RING_DAMPING_S = (3.0, 10.0)
    """Ring amplitude e-folding time, s (uniform): surfactants and the ambient chop, not viscosity."""
    PACKET_CRESTS = (2.0, 4.0)
    """Crests (half-widths of the packet in half wavelengths) at first (uniform)."""
    PACKET_SPREAD = (0.1, 0.3)
    """Packet half-width growth per second over the group speed (uniform): dispersion."""
    ISO_SHARE = (0.3, 0.7)
    """Share of the ring level independent of the view direction (uniform)."""
    SPLASH_DIAMETER_M = (1.0, 3.0)
    """Splash patch diameter, metres (uniform)."""
    SPLASH_DURATION_S = (0.3, 1.0)
    """Splash lifetime, seconds (uniform); it fades as (1 - t / duration)^2."""
    SPLASH_AMPLITUDE_LEVELS = (15.0, 40.0)
    """Splash peak level amplitude, 8-bit levels (uniform): foam (emissivity ~0.95) over water that at
    grazing view reflects 20-40 % of a sky some 20-40 K colder is several kelvin brighter."""
    SPLASH_BIAS = (0.3, 0.7)
    """Net-bright share of the splash (uniform): foam finer than a pixel still brightens it on average."""
    SPLASH_GRAIN_M = (0.3, 1.0)
    """Wavelength of the splash turbulence's modes, metres (uniform per mode): foam patches and the
    torn surface (a pixel spans 0.2-0.8 m along the view at 30-80 m, so finer grain averages out)."""
    SPLASH_BOIL_RAD_S = (2.0, 8.0)
    """Angular rate of the turbulence's modes, rad/s (uniform per mode, random sign)."""
    SPLASH_MODES = 12
    """Number of turbulence modes."""
    BOB_PERIOD_S = (1.0, 2.5)
    """Bobbing period, seconds (uniform): rings of wavelength g T^2 / 2 pi = 1.6-9.8 m."""
    BOB_AMPLITUDE_LEVELS = (0.5, 3.0)
    """Bobbing ring level amplitude, 8-bit levels (uniform)."""
    BOB_DECAY_S = (3.0, 20.0)
    """Bobbing e-folding time, seconds (uniform)."""
    BOB_REACH_M = (0.8, 2.5)
    """e-folding distance of the bobbing rings, metres (uniform)."""
    MAX_ABS_LEVELS = 50.0
    """Bound on the absolute value of the summed perturbation, 8-bit levels (the sum is clipped to it)."""

    @classmethod
    def sample(cls, rng: np.random.Generator, wavelength_m=WAVELENGTH_M, ring_amplitude_levels=RING_AMPLITUDE_LEVELS,
               splash_amplitude_levels=SPLASH_AMPLITUDE_LEVELS, splash_diameter_m=SPLASH_DIAMETER_M,
               splash_duration_s=SPLASH_DURATION_S, bob_period_s=BOB_PERIOD_S,
               bob_amplitude_levels=BOB_AMPLITUDE_LEVELS, amplitude_scale: float = 1.0) -> RippleParams:
        """Draw one disturbance; the ranges default to the class constants.

        ``amplitude_scale`` (>= 0) multiplies every level amplitude (after the
        draws: it changes no random number). The number of draws is the same
        for every argument value.
        """
        wl = _check_range("wavelength_m", wavelength_m, 0.02, 20.0)
        ra = _check_range("ring_amplitude_levels", ring_amplitude_levels, 0.0, cls.MAX_ABS_LEVELS)
        sa = _check_range("splash_amplitude_levels", splash_amplitude_levels, 0.0, cls.MAX_ABS_LEVELS)
        sd = _check_range("splash_diameter_m", splash_diameter_m, 0.05, 20.0)
        st = _check_range("splash_duration_s", splash_duration_s, 0.01, 10.0)
        bp = _check_range("bob_period_s", bob_period_s, 0.2, 20.0)
        ba = _check_range("bob_amplitude_levels", bob_amplitude_levels, 0.0, cls.MAX_ABS_LEVELS)
        if not (math.isfinite(amplitude_scale) and amplitude_scale >= 0.0):
            raise ValueError(f"RippleParams.sample: amplitude_scale must be >= 0, got {amplitude_scale}")
        u = rng.uniform
        m = cls.SPLASH_MODES
        lam = float(np.exp(u(math.log(wl[0]), math.log(wl[1]))))
        ring = dict(wavelength_m=lam, ring_amplitude=u(*ra), ring_damping_s=u(*cls.RING_DAMPING_S),
                    packet_crests=u(*cls.PACKET_CRESTS), packet_spread=u(*cls.PACKET_SPREAD),
                    iso_share=u(*cls.ISO_SHARE), ring_phase=u(0.0, 2.0 * math.pi))
        splash = dict(splash_diameter_m=u(*sd), splash_duration_s=u(*st), splash_amplitude=u(*sa),
                      splash_bias=u(*cls.SPLASH_BIAS))
        kk = 2.0 * np.pi / u(*cls.SPLASH_GRAIN_M, size=m)
        ang = u(0.0, 2.0 * np.pi, size=m)
        splash["splash_k"] = np.stack([kk * np.cos(ang), kk * np.sin(ang)], axis=1)
        splash["splash_omega"] = u(*cls.SPLASH_BOIL_RAD_S, size=m) * rng.choice((-1.0, 1.0), size=m)
        splash["splash_phase"] = u(0.0, 2.0 * np.pi, size=m)
        bob = dict(bob_period_s=u(*bp), bob_amplitude=u(*ba), bob_decay_s=u(*cls.BOB_DECAY_S),
                   bob_reach_m=u(*cls.BOB_REACH_M), bob_phase=u(0.0, 2.0 * math.pi))
        p = cls(**ring, **splash, **bob)
        return p.scaled(amplitude_scale) if amplitude_scale != 1.0 else p

    def scaled(self, factor: float) -> RippleParams:
        """The same disturbance with every level amplitude times ``factor``."""
        return dataclasses.replace(self, ring_amplitude=self.ring_amplitude * factor,
                                   splash_amplitude=self.splash_amplitude * factor,
                                   bob_amplitude=self.bob_amplitude * factor)

    # Derived quantities (metres, seconds).
    @property
    def k(self) -> float:
        return 2.0 * math.pi / self.wavelength_m

    @property
    def ring_speed_m_s(self) -> float:
        """Speed of the ring (the packet's envelope): the group speed of ``wavelength_m``, m/s."""
        return group_speed(self.wavelength_m)

    @property
    def crest_speed_m_s(self) -> float:
        """Speed of the crests inside the ring: the phase speed, m/s."""
        return phase_speed(self.wavelength_m)

    @property
    def ring_start_m(self) -> float:
        """Packet centre radius at entry: a quarter of the splash diameter, metres."""
        return 0.25 * self.splash_diameter_m

    @property
    def bob_k(self) -> float:
        """Wavenumber of the bobbing rings (deep-water gravity waves: omega^2 = g k), rad/m."""
        return (2.0 * math.pi / self.bob_period_s) ** 2 / G

    @property
    def bob_speed_m_s(self) -> float:
        """Group speed of the bobbing rings g / (2 omega), m/s: how fast their front spreads."""
        return G * self.bob_period_s / (4.0 * math.pi)


def ring_radius_m(params: RippleParams, t_s) -> np.ndarray:
    """Radius of the ring packet's centre (the first ring) at ``t_s`` seconds after entry, metres:
    ``ring_start_m + ring_speed_m_s * t`` (0 before entry)."""
    t = np.asarray(t_s, np.float64)
    return np.where(t >= 0.0, params.ring_start_m + params.ring_speed_m_s * np.maximum(t, 0.0), 0.0)


def _packet_half_width(p: RippleParams, t):
    return p.packet_crests * 0.5 * p.wavelength_m + p.packet_spread * p.ring_speed_m_s * t


def _ring_gain(p: RippleParams, t: float) -> float:
    """Amplitude bound of the ring at time t (levels): energy spread over the growing annulus, damping,
    a 0.15 s build-up while the cavity collapses."""
    rc, w = p.ring_start_m + p.ring_speed_m_s * t, _packet_half_width(p, t)
    spread = math.sqrt(RING_REF_M / max(rc, RING_REF_M) * _packet_half_width(p, 0.0) / w)
    return p.ring_amplitude * spread * math.exp(-t / p.ring_damping_s) * min(1.0, t / 0.15)


def _bob_start(p: RippleParams) -> float:
    return p.splash_duration_s


def _bob_extent(p: RippleParams, t: float) -> float:
    """Outer radius of the bobbing rings worth computing at time t, metres (0: none)."""
    tb = t - _bob_start(p)
    if tb <= 0.0 or p.bob_amplitude <= CUTOFF_LEVELS:
        return 0.0
    front = p.bob_speed_m_s * tb
    # log amplitude at radius r: -r / reach - (tb - r / c) / decay, linear in r: check both ends.
    c = p.bob_speed_m_s
    la = math.log(p.bob_amplitude / CUTOFF_LEVELS)
    slope = -1.0 / p.bob_reach_m + 1.0 / (c * p.bob_decay_s)
    at0 = -tb / p.bob_decay_s
    r_cut = front if slope >= 0.0 else min(front, max(0.0, (la + at0) / -slope))
    if max(at0, at0 + slope * front) + la <= 0.0:
        return 0.0
    return r_cut


def _extent(p: RippleParams, t: float) -> float:
    """Radius around the entry point outside which the perturbation is exactly 0 at time t, metres."""
    if not math.isfinite(t) or t < 0.0:
        return 0.0
    r = 0.0
    if t < p.splash_duration_s and p.splash_amplitude > CUTOFF_LEVELS:
        r = max(r, _splash_radius(p, t))
    if t > 0.0 and _ring_gain(p, t) > CUTOFF_LEVELS:
        r = max(r, p.ring_start_m + p.ring_speed_m_s * t + _packet_half_width(p, t))
    return max(r, _bob_extent(p, t))


def _splash_radius(p: RippleParams, t: float) -> float:
    return 0.5 * p.splash_diameter_m * (0.7 + 0.3 * min(t / p.splash_duration_s, 1.0))


def _frame_size(scene, frame_size) -> tuple[int, int]:
    fs = scene.frame_size if frame_size is None else (int(frame_size[0]), int(frame_size[1]))
    if fs != tuple(scene.frame_size):
        raise ValueError(f"ripples: frame_size {fs} differs from the scene camera's {tuple(scene.frame_size)}")
    return fs


def _entry(entry_xy) -> np.ndarray:
    e = np.asarray(entry_xy, np.float64).reshape(-1)
    if e.shape != (2,) or not np.isfinite(e).all():
        raise ValueError(f"ripples: entry_xy must be 2 finite world metres (X, Y), got {entry_xy!r}")
    return e


def _times(t_since_entry_s) -> np.ndarray:
    t = np.asarray(t_since_entry_s, np.float64).reshape(-1)
    if np.isnan(t).any():
        raise ValueError("ripples: t_since_entry_s contains NaN")
    return t


def _disc_box(scene, centre: np.ndarray, radius: float, frame_size) -> Box | None:
    from .camera import projected_box

    a = np.linspace(0.0, 2.0 * np.pi, _BOX_SIDES, endpoint=False)
    r = radius / math.cos(math.pi / _BOX_SIDES)  # the polygon circumscribes the circle
    pts = np.stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a), np.full_like(a, -scene.drop_m)], 1)
    return projected_box(scene.camera, pts, frame_size, margin=1)


def ripple_box(scene, entry_xy, t_since_entry_s, params: RippleParams, frame_size=None) -> Box | None:
    """Pixel box (frame coordinates) holding every non-zero pixel of :func:`entry_ripples` over all
    frames, or None when every frame is zero (before entry, long after, or out of view): the projected
    box of the largest disturbed disc (the discs share their centre), within the water polygon's box."""
    fs = _frame_size(scene, frame_size)
    entry, t = _entry(entry_xy), _times(t_since_entry_s)
    r = max((_extent(params, float(ti)) for ti in t), default=0.0)
    if r <= 0.0:
        return None
    return intersection(_disc_box(scene, entry, r, fs), polygon_box(scene.water_polygon, fs))


def water_points(scene, box: Box) -> dict[str, np.ndarray]:
    """Back-projection of the pixels of ``box`` onto the water plane Z = -drop_m.

    Returns (h, w) arrays: ``X``, ``Y`` world metres, ``J`` (h, w, 2, 2) the
    Jacobian d(X, Y) / d(u, v) in metres per pixel, ``view`` (h, w, 2) the unit
    horizontal direction from the water point to the camera, and ``valid``
    (bool): the ray goes down, meets the plane beyond the wall's foot
    (X < -wall_batter_m) without crossing the quay block, inside the water
    polygon and not behind a near occluder.
    """
    cam = scene.camera
    M = cam.R.T @ np.linalg.inv(cam.K)  # pixel (u, v, 1) -> world ray direction
    C = cam.center
    h = -scene.drop_m - C[2]
    v, u = np.mgrid[box.y0:box.y1, box.x0:box.x1].astype(np.float64)
    d = u[..., None] * M[:, 0] + v[..., None] * M[:, 1] + M[:, 2]
    dz = d[..., 2]
    down = dz < -1e-12
    s = np.where(down, h / np.where(down, dz, -1.0), 0.0)
    X = C[0] + s * d[..., 0]
    Y = C[1] + s * d[..., 1]
    # dP/du = h (m_u dz - d m_u,z) / dz^2 (and likewise for v), horizontal components only.
    dz2 = np.where(down, dz, -1.0) ** 2
    J = np.empty(u.shape + (2, 2))
    for j, m in enumerate((M[:, 0], M[:, 1])):
        for i in range(2):
            J[..., i, j] = h * (m[i] * dz - d[..., i] * m[2]) / dz2
    valid = down & (X < -scene.wall_batter_m)
    if C[2] > 0.0:
        # The ray crosses the quay level Z = 0 at X < 0: then the segment down to a water point beyond the
        # foot stays on the water side of the (straight) wall, so the quay hides nothing.
        s0 = np.where(down, -C[2] / np.where(down, dz, -1.0), 0.0)
        valid &= C[0] + s0 * d[..., 0] < 0.0
    valid &= scene.water_mask[box.y0:box.y1, box.x0:box.x1] & ~scene.occlusion_mask[box.y0:box.y1, box.x0:box.x1]
    vx, vy = C[0] - X, C[1] - Y
    n = np.maximum(np.hypot(vx, vy), 1e-9)
    return {"X": X, "Y": Y, "J": J, "view": np.stack([vx / n, vy / n], -1), "valid": valid}


def _aa(J: np.ndarray, kx, ky) -> np.ndarray:
    """Anti-aliasing gain of a component with world wave vector (kx, ky) rad/m at each pixel:
    image frequency |J^T k| rad/px through a Gaussian footprint of AA_SIGMA_PX. ``J`` (..., 2, 2);
    ``kx``, ``ky`` broadcast against ``J[..., 0, 0]``."""
    fu = J[..., 0, 0] * kx + J[..., 1, 0] * ky
    fv = J[..., 0, 1] * kx + J[..., 1, 1] * ky
    return np.exp(-0.5 * AA_SIGMA_PX**2 * (fu * fu + fv * fv))


def _hann(x: np.ndarray) -> np.ndarray:
    """Compact window: 1 at 0, 0 for |x| >= 1."""
    return np.where(np.abs(x) < 1.0, 0.5 + 0.5 * np.cos(np.pi * np.clip(x, -1.0, 1.0)), 0.0)


class _Field:
    """What every frame of one clip shares over the valid water pixels (1-D arrays): offsets from the
    entry point, radius, radial unit vector, its alignment with the view, and the anti-aliasing gains."""

    def __init__(self, p: RippleParams, g: dict, entry: np.ndarray, splash: bool, bob: bool) -> None:
        sel = g["valid"]
        J = g["J"][sel]
        self.dx, self.dy = g["X"][sel] - entry[0], g["Y"][sel] - entry[1]
        self.r = np.hypot(self.dx, self.dy)
        rs = np.maximum(self.r, 1e-6)
        rx, ry = self.dx / rs, self.dy / rs
        view = g["view"][sel]
        # r_hat . view: +1 on the ring's near side, where an outgoing crest's front faces the camera.
        self.look = p.iso_share + (1.0 - p.iso_share) * (rx * view[:, 0] + ry * view[:, 1])
        self.aa_ring = _aa(J, p.k * rx, p.k * ry)
        self.aa_bob = _aa(J, p.bob_k * rx, p.bob_k * ry) if bob else None
        if splash:  # only over the largest splash disc
            self.splash_on = np.nonzero(self.r < 0.5 * p.splash_diameter_m)[0]
            s = self.splash_on
            kx, ky = p.splash_k[:, 0], p.splash_k[:, 1]
            self.aa_splash = _aa(J[s, None], kx, ky)  # (S, M)
            self.splash_arg = self.dx[s, None] * kx + self.dy[s, None] * ky + p.splash_phase  # (S, M)


def _frame_levels(p: RippleParams, f: _Field, t: float) -> np.ndarray:
    """Perturbation of one frame at the field's pixels (levels, (P,) float64)."""
    r = f.r
    out = np.zeros(r.shape)
    # Ring packet: carrier at the crest speed under an envelope at the group speed; the level follows the
    # slope towards the camera, sin of the height's phase.
    a = _ring_gain(p, t) if t > 0.0 else 0.0
    if a > CUTOFF_LEVELS:
        rc, w = p.ring_start_m + p.ring_speed_m_s * t, _packet_half_width(p, t)
        on = np.abs(r - rc) < w
        if on.any():
            ro = r[on]
            phase = p.k * (ro - p.ring_start_m - p.crest_speed_m_s * t) + p.ring_phase
            out[on] += a * _hann((ro - rc) / w) * f.look[on] * np.sin(phase) * f.aa_ring[on]
    # Splash: turbulent modes (bounded by tanh), part net-bright foam, fading as (1 - t / duration)^2.
    if 0.0 <= t < p.splash_duration_s and p.splash_amplitude > CUTOFF_LEVELS:
        rs = _splash_radius(p, t)
        if len(f.splash_on):
            n = np.einsum("sm,sm->s", np.cos(f.splash_arg + p.splash_omega * t), f.aa_splash)
            n *= math.sqrt(2.0 / len(p.splash_k))  # unit variance where resolved
            fade = (1.0 - t / p.splash_duration_s) ** 2
            s = f.splash_on
            out[s] += (p.splash_amplitude * fade * _hann(r[s] / rs)
                       * (p.splash_bias + (1.0 - p.splash_bias) * np.tanh(n)))
    # Bobbing: a monochromatic outgoing wave emitted since the splash ended; the wave at radius r left the
    # body r / c ago, when the bobbing was stronger.
    re = _bob_extent(p, t)
    if re > 0.0 and f.aa_bob is not None:
        tb = t - _bob_start(p)
        c, k = p.bob_speed_m_s, p.bob_k
        front = c * tb
        on = r < min(front, re)
        if on.any():
            ro = r[on]
            amp = p.bob_amplitude * np.exp(-ro / p.bob_reach_m - (tb - ro / c) / p.bob_decay_s)
            taper = np.minimum((front - ro) / (math.pi / k), 1.0)  # over half a wavelength at the front
            omega = 2.0 * math.pi / p.bob_period_s
            out[on] += amp * taper * f.look[on] * np.sin(k * ro - omega * tb + p.bob_phase) * f.aa_bob[on]
    return np.clip(out, -RippleParams.MAX_ABS_LEVELS, RippleParams.MAX_ABS_LEVELS)


def ripple_patch(scene, entry_xy, t_since_entry_s, params: RippleParams,
                 frame_size=None) -> tuple[np.ndarray, Box] | None:
    """The perturbation inside :func:`ripple_box` only: ``(patch (T, h, w) float32 levels, box)``,
    or None when it is zero everywhere. Only the valid water pixels of the box are computed."""
    fs = _frame_size(scene, frame_size)
    entry, t = _entry(entry_xy), _times(t_since_entry_s)
    box = ripple_box(scene, entry, t, params, fs)
    if box is None:
        return None
    patch = np.zeros((len(t), box.height, box.width), np.float32)
    g = water_points(scene, box)
    if not g["valid"].any():
        return None
    splash = bool(((t >= 0.0) & (t < params.splash_duration_s)).any())
    bob = any(_bob_extent(params, float(ti)) > 0.0 for ti in t)
    f = _Field(params, g, entry, splash, bob)
    for i, ti in enumerate(t):
        if _extent(params, float(ti)) > 0.0:
            patch[i][g["valid"]] = _frame_levels(params, f, float(ti))
    return patch, box


def entry_ripples(scene, entry_xy, t_since_entry_s, params: RippleParams, frame_size=None) -> np.ndarray:
    """Splash, entry rings and bobbing rings of a body that entered the water at ``entry_xy``.

    ``scene``: a :class:`~thermalsynth_torch.scene.HarbourScene`;
    ``entry_xy`` (2,) world metres (X, Y) on the water plane;
    ``t_since_entry_s`` (T,) seconds since entry (negative: before, all zero);
    ``frame_size`` (H, W) must be the camera's (default). Returns (T, H, W)
    float32 additive 8-bit levels, exactly 0 off the disturbed water, bounded
    by :attr:`RippleParams.MAX_ABS_LEVELS`. Use :func:`ripple_patch` and
    :func:`add_ripples` to touch only the box that changes.
    """
    fs = _frame_size(scene, frame_size)
    t = _times(t_since_entry_s)
    out = np.zeros((len(t),) + fs, np.float32)
    res = ripple_patch(scene, entry_xy, t, params, fs)
    if res is not None:
        patch, b = res
        out[:, b.y0:b.y1, b.x0:b.x1] = patch
    return out


def add_ripples(frames: np.ndarray, patch_box: tuple[np.ndarray, Box] | None,
                occluder: np.ndarray | None = None) -> np.ndarray:
    """Adds a :func:`ripple_patch` result to ``frames`` (T, H, W) float levels in place and returns them.

    ``occluder`` (T, H, W) in [0, 1] (the person's mask): the water is hidden
    where it is 1 (the body lies over its own rings). The result is clipped to
    [0, 255] inside the box.
    """
    if patch_box is None:
        return frames
    patch, b = patch_box
    if frames.ndim != 3 or len(frames) != len(patch):
        raise ValueError(f"add_ripples: frames {frames.shape} do not match the patch's {len(patch)} frames")
    view = frames[:, b.y0:b.y1, b.x0:b.x1]
    add = patch if occluder is None else patch * (1.0 - occluder[:, b.y0:b.y1, b.x0:b.x1])
    np.clip(view + add, 0.0, 255.0, out=view)
    return frames
