"""The static layer of a clip, drawn once per clip in 8-bit levels (in
place on a float32 ``(H, W)`` image): far-background band and buildings, quay
surface and its objects, quay wall, lamp pole, the wire and railing overlays,
and the pixel-scale surface grain."""
from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

from .conditions import Look
from .geometry import REF_H, REF_W, HarbourGeometry, Layout
from .noise import GAUSS_LUT, smooth_noise

__all__ = ["draw_far_band", "draw_quay", "draw_wall", "draw_pole", "overlays", "surface_grain"]


def draw_far_band(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: Look) -> None:
    """Sky strip, buildings with window blocks across the harbour, the far
    end of the quay and the right-hand building with its dark roof; drawn in
    place (levels)."""
    h, w = img.shape
    sx, sy = w / REF_W, h / REF_H
    bottom = int(round(max(geo.water_top_y, geo.quay_far_y))) + 1
    img[:bottom] = look.sky
    # Back row: tall blocks; the one above the quay reaches nearly to the top bar.
    _building_row(rng, img, (0.0, w), lambda x: (22.0, 45.0) if x < 110.0 * sx else (10.0, 26.0), bottom,
                  look.far, (sx, sy), shop_p=0.5)
    # Front row across the harbour: lower, busier, with more contrast.
    _building_row(rng, img, (0.0, 115.0 * sx), lambda x: (44.0, 70.0), bottom, look.far + 10.0, (sx, sy), spread=32.0)
    _far_details(rng, img, geo, look, bottom)
    _draw_right_building(rng, img, geo, look)
    band = img[:bottom]
    band += smooth_noise(rng, band.shape, (3, 10)) * rng.uniform(3.0, 9.0)
    band += rng.standard_normal(band.shape, dtype=np.float32) * np.float32(rng.uniform(1.0, 4.0))


def _building_row(
    rng: np.random.Generator,
    img: np.ndarray,
    x_range: tuple[float, float],
    top_range: Callable[[float], tuple[float, float]],
    bottom: int,
    level: float,
    scale: tuple[float, float],
    spread: float = 24.0,
    shop_p: float = 0.0,
) -> None:
    """Side-by-side facade blocks from ``x_range[0]`` to ``x_range[1]`` px with
    tops drawn from ``top_range(x)`` (px in 384x288) and window grids."""
    sx, sy = scale
    x = x_range[0]
    while x < x_range[1]:
        bw = rng.uniform(12.0, 60.0) * sx
        top = rng.uniform(*top_range(x)) * sy
        lvl = level + rng.normal(0.0, spread)
        x0, x1, y0 = int(x), int(min(x_range[1], x + bw)), int(top)
        img[y0:bottom, x0:x1] = lvl
        if rng.uniform() < 0.85:
            _windows(rng, img[y0:bottom, x0:x1], lvl, scale, tall=False)
        if rng.uniform() < 0.5:  # eaves / balconies: thin bright lines
            yl = int(rng.uniform(y0 + 2, max(y0 + 3, bottom - 4)))
            img[yl : yl + max(1, int(sy)), x0:x1] = lvl + rng.uniform(15.0, 70.0)
        if rng.uniform() < shop_p:  # lit (warm) shop fronts: the brightest pixels of real frames
            ys0 = int(bottom - rng.uniform(14.0, 30.0) * sy)
            shop = img[ys0 : ys0 + int(rng.uniform(5.0, 14.0) * sy), x0:x1]
            _windows(rng, shop, float(rng.uniform(175.0, 255.0)) - 40.0, scale, tall=False)
        x += bw


def _far_details(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: Look, bottom: int) -> None:
    """The far end of the quay between the edge and the right building, and
    small warm/cold objects (boats, cars, lit doors) along the far shore."""
    h, w = img.shape
    sx, sy = w / REF_W, h / REF_H
    # far shore / boats: a darker band right above the water line, left of the edge
    yb0 = int(geo.water_top_y - rng.uniform(6.0, 14.0) * sy)
    x_edge = int(geo.edge_x(geo.water_top_y))
    img[yb0 : int(geo.water_top_y) + 1, :x_edge] += rng.normal(-15.0, 20.0)
    for _ in range(int(rng.integers(15, 40))):
        x = rng.uniform(0.0, geo.building_x)
        y = rng.uniform(55.0 * sy, bottom - 2)
        dw, dh = rng.uniform(1.0, 7.0) * sx, rng.uniform(1.0, 5.0) * sy
        lvl = float(np.clip(look.far + rng.normal(0.0, 45.0), 0.0, 255.0))
        cv2.rectangle(img, (int(x), int(y)), (int(x + dw), int(y + dh)), lvl, -1)


def _windows(rng: np.random.Generator, block: np.ndarray, lvl: float, scale: tuple[float, float], tall: bool) -> None:
    """Grid of window rectangles in a facade block (in place); ``tall``
    gives the ground-floor doors and shop windows of the right building."""
    bh, bw = block.shape
    sx, sy = scale
    pitch_x = rng.uniform(7.0, 14.0) * sx if not tall else rng.uniform(15.0, 22.0) * sx
    pitch_y = rng.uniform(7.0, 13.0) * sy
    win_w = pitch_x * rng.uniform(0.3, 0.6)
    win_h = pitch_y * rng.uniform(0.3, 0.6)
    cols = ((np.arange(bw) - rng.uniform(0, pitch_x)) % pitch_x) < win_w
    if tall:  # one storey: doors and shop windows span the block
        rows = np.arange(bh) < bh * rng.uniform(0.6, 1.0)
    else:
        rows = ((np.arange(bh) - rng.uniform(2, pitch_y)) % pitch_y) < win_h
    rows[: max(1, int(2 * sy))] = False
    # Lit or sun-warmed windows and frames show bright; glass reflecting the sky dark.
    wl = min(255.0, lvl + rng.uniform(-20.0, 110.0) if not tall else rng.uniform(175.0, 255.0))
    block[np.outer(rows, cols)] = wl


def _draw_right_building(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: Look) -> None:
    h, w = img.shape
    sx, sy = w / REF_W, h / REF_H
    bx = int(geo.building_x + rng.uniform(-6.0, 6.0) * sx)
    eave = int(rng.uniform(72.0, 82.0) * sy)
    base = int(geo.building_base_y)
    facade = look.far + rng.uniform(-15.0, 35.0)
    img[eave:base, bx:] = facade
    # Upper floors: ordinary windows; ground floor: tall doors and shop
    # windows, the warmest part of the facade in the real frames.
    ground = base - int(rng.uniform(30.0, 40.0) * sy)
    _windows(rng, img[eave + int(4 * sy) : ground - int(3 * sy), bx:], facade, (sx, sy), tall=False)
    _windows(rng, img[ground : base - int(3 * sy), bx:], facade, (sx, sy), tall=True)
    roof = np.array([[bx, eave], [bx + 12 * sx, eave - 6 * sy], [w, rng.uniform(14.0, 24.0) * sy], [w, eave]], np.int32)
    cv2.fillPoly(img, [roof], float(look.roof))
    img[eave : eave + max(1, int(2 * sy)), bx:] = facade + rng.uniform(10.0, 50.0)  # eave edge


def _gauss_line(dist_m: np.ndarray, foot_m: np.ndarray, width_m: float) -> np.ndarray:
    """Anti-aliased line profile (0..1) at ground distance ``dist_m`` from the
    line centre; thin far lines fade instead of aliasing."""
    width_px = width_m / np.maximum(foot_m, 1e-6)
    sigma = np.sqrt((width_px / 2.35) ** 2 + 0.25)
    peak = np.minimum(1.0, width_px / (2.5066 * sigma))
    return peak * np.exp(-0.5 * (dist_m / foot_m / sigma) ** 2)


def _sample_tile(tile: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear, wrap-around lookup of ``tile`` at texel coordinates ``(u, v)``, (N,)."""
    n = u.size
    cols = 512  # cv2.remap wants maps narrower than 32767 px
    rows = -(-n // cols)
    mu = np.zeros(rows * cols, np.float32)
    mv = np.zeros(rows * cols, np.float32)
    mu[:n], mv[:n] = u, v
    out = cv2.remap(tile, mu.reshape(rows, cols), mv.reshape(rows, cols), cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.ravel()[:n]


def draw_quay(rng: np.random.Generator, img: np.ndarray, lay: Layout, geo: HarbourGeometry, look: Look) -> None:
    """Asphalt with grain, patches and perspective paving lines (in place)."""
    h, w = img.shape
    gx, gy = lay.quay_xy
    fx, fy = lay.quay_fx, lay.quay_fy
    patches = smooth_noise(rng, (h, w), (5, 7)).ravel()[lay.quay_idx] * rng.uniform(2.0, 7.0)
    # Grain lives on the ground (texels of 0.15 m) so it shrinks with distance;
    # its amplitude fades where a pixel covers many texels.
    tile = rng.standard_normal((64, 64)).astype(np.float32)
    grain = _sample_tile(tile, gx / 0.15, gy / 0.15)
    grain *= (rng.uniform(0.5, 2.0) + 2.0 * look.sun) / np.sqrt(1.0 + (np.maximum(fx, fy) / 0.15) ** 2 * 0.3)
    val = look.asphalt + patches + grain
    val += rng.uniform(-0.15, 0.15) * np.clip(gy - 20.0, -20.0, 80.0)  # far quay seen at a grazing angle
    val += rng.uniform(-1.5, 1.5) * np.clip(gx - 5.0, -5.0, 10.0)  # shade of the buildings, wet patches
    # The promenade along the edge is paved differently from the quay.
    prom = rng.uniform(1.5, 4.5)
    val += rng.uniform(-15.0, 12.0) / (1.0 + np.exp(np.clip((gx - prom) / np.maximum(fx, 0.02), -30.0, 30.0)))
    # Lines along the quay (X = const) converge towards the vanishing point.
    lines = [(rng.uniform(0.1, 0.35), rng.uniform(-5.0, 35.0), 0.15)]  # kerb at the edge
    lines.append((prom, rng.uniform(5.0, 30.0), rng.uniform(0.06, 0.18)))  # bright promenade line
    for _ in range(int(rng.integers(0, 4))):
        lines.append((rng.uniform(0.8, 14.0), rng.uniform(-15.0, 25.0), rng.uniform(0.05, 0.2)))
    for x_m, amp, wid in lines:
        val += amp * _gauss_line(gx - x_m, fx, wid)
    pitch = rng.uniform(4.0, 12.0)
    joint_amp = rng.uniform(-6.0, 6.0)
    val += joint_amp * _gauss_line(((gy + rng.uniform(0, pitch)) % pitch) - 0.5 * pitch, fy, 0.1)
    img.ravel()[lay.quay_idx] = val
    _far_quay(rng, img, geo)
    _draw_quay_objects(rng, img, geo, look)


def _far_quay(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry) -> None:
    """The far end of the quay above ``quay_far_y``, between the edge and the
    right building: continues the first quay row upwards (in place) so that
    there is no seam, with a few dark and light specks (people, bollards)."""
    sy = img.shape[0] / REF_H
    y_q = int(math.ceil(geo.quay_far_y))
    y0 = int(geo.quay_far_y - rng.uniform(10.0, 18.0) * sy)
    x_b = int(geo.building_x)
    for y in range(max(y0, 0), y_q):
        x_a = int(math.ceil(geo.edge_x(y + 0.5) - 0.5))
        img[y, x_a:x_b] = img[y_q, x_a:x_b] + rng.normal(0.0, 3.0)
    for _ in range(int(rng.integers(3, 12))):
        y = int(rng.uniform(y0, y_q))
        x = int(rng.uniform(geo.edge_x(y), x_b))
        img[y : y + int(rng.integers(1, 4)), x : x + int(rng.integers(1, 3))] += rng.normal(0.0, 40.0)


def _draw_quay_objects(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: Look) -> None:
    """Boxes/benches, railing posts and ground lamps, sized by their
    distance (in place)."""
    hom_inv = np.linalg.inv(geo.homography())

    def to_img(x_m: float, y_m: float) -> tuple[float, float, float]:
        p = hom_inv @ np.array([x_m, y_m, 1.0])
        q = hom_inv @ np.array([x_m + 1.0, y_m, 1.0])
        a, b = p[:2] / p[2], q[:2] / q[2]
        return float(a[0]), float(a[1]), float(np.hypot(*(b - a)))  # px per metre

    for _ in range(int(rng.integers(2, 7))):
        x_i, y_i, ppm = to_img(rng.uniform(1.0, 4.5), rng.uniform(8.0, 70.0))
        bw, bh = rng.uniform(0.5, 1.2) * ppm, rng.uniform(0.5, 1.1) * ppm
        lvl = look.asphalt + rng.uniform(15.0, 75.0)
        p0, p1 = (int(x_i - bw / 2), int(y_i - bh)), (int(x_i + bw / 2), int(y_i))
        cv2.rectangle(img, p0, p1, float(lvl), -1)
        cv2.rectangle(img, p0, (p1[0], p0[1] + max(1, int(0.15 * bh))), float(lvl + rng.uniform(5.0, 30.0)), -1)
    # Railing posts along the edge, about 1 m tall.
    y_m, step, lvl = rng.uniform(12.0, 20.0), rng.uniform(4.0, 8.0), look.wall + rng.uniform(-15.0, 15.0)
    if rng.uniform() < 0.8:
        while y_m < 120.0:
            x_i, y_i, ppm = to_img(0.25, y_m)
            cv2.line(img, (int(x_i), int(y_i)), (int(x_i), int(y_i - 0.9 * ppm)), float(lvl), 1)
            y_m += step
    y_m = rng.uniform(3.0, 10.0)
    lamp_x, lamp_lvl, step = rng.uniform(0.8, 1.6), rng.uniform(150.0, 250.0), rng.uniform(9.0, 16.0)
    while y_m < 60.0:
        x_i, y_i, ppm = to_img(lamp_x, y_m)
        r = max(1, int(round(0.12 * ppm)))
        cv2.rectangle(img, (int(x_i) - r, int(y_i) - max(0, r // 2)), (int(x_i) + r, int(y_i)), float(lamp_lvl), -1)
        y_m += step


def draw_wall(rng: np.random.Generator, img: np.ndarray, lay: Layout, look: Look) -> None:
    """Sloping quay wall: lighter stone with a ledge near the edge, a shade
    ramp down to the water and a few fenders (in place)."""
    u, gy = lay.wall_u, lay.wall_y
    val = look.wall + rng.uniform(-20.0, 20.0) * (u - 0.5)
    val = val + rng.uniform(-10.0, 30.0) * (u < 0.18)
    for _ in range(int(rng.integers(2, 6))):
        y_k = rng.uniform(6.0, 70.0)
        hit = (np.abs(gy - y_k) < rng.uniform(0.3, 0.8)) & (u > 0.15) & (u < 0.9)
        val = val + rng.uniform(15.0, 55.0) * hit
    img.ravel()[lay.wall_idx] = val


def surface_grain(rng: np.random.Generator, img: np.ndarray, lay: Layout, look: Look) -> None:
    """Static pixel-scale texture of asphalt and stone (levels, in place):
    what stays after the paper's temporal median, stronger in sunshine.
    Added after the optics blur because the real residual spectrum of the
    quay is flat up to the pixel pitch."""
    h, w = img.shape
    raw = np.frombuffer(rng.bytes(h * w), np.uint8)
    amp = rng.uniform(0.2, 0.8) + 1.0 * look.sun
    for idx in (lay.quay_idx, lay.wall_idx):
        img.ravel()[idx] += GAUSS_LUT[raw[idx]] * np.float32(amp)


def draw_pole(rng: np.random.Generator, img: np.ndarray, geo: HarbourGeometry, look: Look) -> np.ndarray:
    """Lamp pole over the full height with cylinder shading and a bracket;
    returns its coverage (0..1 per pixel)."""
    h, w = img.shape
    sx, sy = w / REF_W, h / REF_H
    cx0 = geo.pole_x + rng.uniform(-2.0, 2.0) * sx
    hw0, hw1 = 0.5 * geo.pole_width, 0.5 * geo.pole_width * 1.35
    yy = np.arange(h, dtype=np.float32)[:, None] + 0.5
    cx = cx0 + geo.pole_slant * yy / h
    half = hw0 + (hw1 - hw0) * yy / h
    xs = np.arange(w, dtype=np.float32)[None, :] + 0.5
    rel = np.clip((xs - cx) / half, -1.0, 1.0)  # -1..1 across the pole
    cover = np.clip(half + 0.5 - np.abs(xs - cx), 0.0, 1.0)  # anti-aliased silhouette
    shade = look.pole + rng.uniform(3.0, 12.0) * np.cos(0.5 * np.pi * rel) - rng.uniform(0.0, 8.0) * rel
    img += cover * (shade - img)
    yb = rng.uniform(205.0, 222.0) * sy  # bracket / cable box
    cb = cx0 + geo.pole_slant * yb / h
    cv2.rectangle(img, (int(cb - 1.4 * hw1), int(yb)), (int(cb + 1.4 * hw1), int(yb + 3 * sy)),
                  float(look.pole + rng.uniform(-10, 25)), -1)
    return cover


def overlays(rng: np.random.Generator, geo: HarbourGeometry, look: Look) -> tuple[np.ndarray, np.ndarray]:
    """Wires and the bottom railing as an "over" layer: alpha ``A`` (0..1) and
    premultiplied value ``V`` (levels), composited as ``base * (1 - A) + V``.
    Kept separate so that they can be laid over the moving water every frame."""
    h, w = geo.height, geo.width
    sx, sy = w / REF_W, h / REF_H
    a_tot = np.zeros((h, w), np.float32)
    v_tot = np.zeros((h, w), np.float32)

    def over(alpha: np.ndarray, value: float) -> None:
        nonlocal a_tot, v_tot
        v_tot = value * alpha + v_tot * (1.0 - alpha)
        a_tot = alpha + a_tot * (1.0 - alpha)

    def lines(segs: list[tuple[float, float, float, float]], thick: int, opacity: float, value: float) -> None:
        m = np.zeros((h, w), np.uint8)
        for x0, y0, x1, y1 in segs:
            cv2.line(m, (int(x0 * sx * 16), int(y0 * sy * 16)), (int(x1 * sx * 16), int(y1 * sy * 16)), 255, thick,
                     cv2.LINE_AA, shift=4)
        over(m.astype(np.float32) * (opacity / 255.0), value)

    j = lambda s: float(rng.uniform(-s, s))  # noqa: E731 - jitter of hand-placed wires
    dark = [(205 + j(8), 0, 252 + j(8), 288), (230 + j(8), 0, 266 + j(8), 288)]
    lines(dark[: int(rng.integers(1, 3))], max(1, int(round(1.5 * sx))), rng.uniform(0.8, 1.0), look.wire_dark)
    light = [(20 + j(6), 0, 40 + j(6), 288)]
    for _ in range(int(rng.integers(2, 6))):
        light.append((rng.uniform(100, 125), 0, rng.uniform(60, 115), 288))
    if rng.uniform() < 0.6:  # guy wires of the pole
        light.append((geo.pole_x / sx, 215 + j(5), 215 + j(10), 100 + j(10)))
        light.append((geo.pole_x / sx, 215 + j(5), 150 + j(10), 105 + j(10)))
    if rng.uniform() < 0.7:  # mast on the right
        light.append((330 + j(5), 60, 332 + j(5), rng.uniform(160, 288)))
    lines(light, 1, rng.uniform(0.3, 0.6), look.wire_light)
    # Railing: dark bar along the bottom left with a bright top edge, lighter deck below.
    m = np.zeros((h, w), np.uint8)
    y0 = geo.railing_y + rng.uniform(-2.0, 2.0) * sy
    rail = np.array([[0, y0 + 4 * sy], [150 * sx, y0 - 2 * sy], [150 * sx, y0 + 4 * sy], [0, y0 + 10 * sy]]) * 16
    cv2.fillPoly(m, [rail.astype(np.int32)], 255, cv2.LINE_AA, shift=4)
    deck = np.array([[0, y0 + 10 * sy], [150 * sx, y0 + 4 * sy], [160 * sx, h], [0, h]]) * 16
    m2 = np.zeros((h, w), np.uint8)
    cv2.fillPoly(m2, [deck.astype(np.int32)], 255, cv2.LINE_AA, shift=4)
    over(m2.astype(np.float32) / 255.0, look.railing + rng.uniform(10.0, 40.0))
    over(m.astype(np.float32) / 255.0, look.railing)
    m3 = np.zeros((h, w), np.uint8)
    cv2.line(m3, (0, int(y0 + 4 * sy)), (int(150 * sx), int(y0 - 2 * sy)), 255, 1, cv2.LINE_AA)
    over(m3.astype(np.float32) / 255.0, look.railing + rng.uniform(40.0, 90.0))
    if rng.uniform() < 0.7:  # small post/box at the bottom left
        bx = rng.uniform(20.0, 45.0)
        m4 = np.zeros((h, w), np.uint8)
        cv2.rectangle(m4, (int(bx * sx), int(267 * sy)), (int((bx + 15) * sx), h), 255, -1)
        over(m4.astype(np.float32) / 255.0, look.railing + rng.uniform(30.0, 70.0))
    return a_tot, v_tot
