"""Top-down frames like the paper's Fig. 3 (PIL; no display needed).

Ego red; others green, more saturated the more cooperative (p_c = 0 is white: aggressive); the
deadend is a black car at the end of lane 0; dashed lane markings; a readout of the ego's state.
"""

from __future__ import annotations

import colorsys
import math

import numpy as np
from PIL import Image, ImageDraw

from densesumo.snapshot import Snapshot

PX_PER_M = 10.0
VIEW_BEHIND_M, VIEW_AHEAD_M = 35.0, 45.0
MARGIN_M = 2.0
TEXT_PX = 34


def driver_color(p_coop: float) -> tuple[int, int, int]:
    r, g, b = colorsys.hsv_to_rgb(110 / 360, float(np.clip(p_coop, 0, 1)), 0.9)
    return int(255 * r), int(255 * g), int(255 * b)


def _car(draw: ImageDraw.ImageDraw, to_px, x: float, y: float, psi: float, length: float, width: float,
         fill, outline=(40, 40, 40)) -> None:
    c, s = math.cos(psi), math.sin(psi)
    hl, hw = length / 2, width / 2
    pts = [(x + c * dx - s * dy, y + s * dx + c * dy) for dx, dy in ((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw))]
    draw.polygon([to_px(px, py) for px, py in pts], fill=fill, outline=outline)


def render_frame(snap: Snapshot, title: str = "") -> np.ndarray:
    """An RGB image (H, W, 3) of the scene around the ego, from the env's public snapshot."""
    road = snap.road
    lw = road.lane_width
    centers = road.lane_centers
    lanes = len(centers)
    y_top = centers[-1] + lw / 2 + MARGIN_M
    y_bot = centers[0] - lw / 2 - MARGIN_M
    x0 = snap.ego.x - VIEW_BEHIND_M
    width = int((VIEW_BEHIND_M + VIEW_AHEAD_M) * PX_PER_M)
    height = int((y_top - y_bot) * PX_PER_M) + TEXT_PX
    img = Image.new("RGB", (width, height), (110, 150, 90))
    draw = ImageDraw.Draw(img)

    def to_px(x: float, y: float) -> tuple[float, float]:
        return (x - x0) * PX_PER_M, (y_top - y) * PX_PER_M

    x1 = x0 + VIEW_BEHIND_M + VIEW_AHEAD_M
    # asphalt: every lane to its end
    for k in range(lanes):
        end = road.lane_end_x if k == 0 else road.end_x
        yc = centers[k]
        if end > x0:
            a, b = to_px(max(x0, road.start_x), yc + lw / 2), to_px(min(x1, end), yc - lw / 2)
            draw.rectangle([a, b], fill=(70, 70, 75))
    # markings: solid road edges, dashed lane lines
    for k in range(lanes + 1):
        yb = centers[0] - lw / 2 + k * lw
        edge = k in (0, lanes)
        xa, xb = x0, x1
        if k == 0:
            xb = min(x1, road.lane_end_x)
        if edge:
            draw.line([to_px(xa, yb), to_px(xb, yb)], fill=(235, 235, 235), width=2)
        else:
            start = math.floor(xa / 6.0) * 6.0
            for xs in np.arange(start, xb, 6.0):
                draw.line([to_px(xs, yb), to_px(min(xs + 3.0, xb), yb)], fill=(235, 235, 235), width=2)
    if road.lane_end_x < x1:  # after the lane drop the lowest road edge is lane 1's
        yb = centers[1] - lw / 2
        draw.line([to_px(road.lane_end_x, yb), to_px(x1, yb)], fill=(235, 235, 235), width=2)
    e, v = snap.ego, snap.vehicles
    # the deadend: a black car at the end of lane 0 (the authors' blocker)
    _car(draw, to_px, road.lane_end_x + e.length / 2, centers[0], 0.0, e.length, e.width, fill=(10, 10, 10))
    for k in np.flatnonzero((v.x > x0 - v.length) & (v.x < x1 + v.length)):
        _car(draw, to_px, v.x[k], v.y[k], v.heading[k], v.length[k], v.width[k], fill=driver_color(v.p_coop[k]),
             outline=(255, 200, 0) if v.yielding[k] else (40, 40, 40))
    _car(draw, to_px, e.x, e.y, e.heading, e.length, e.width, fill=(242, 0, 0), outline=(255, 255, 255))
    text = (f"t={snap.time_s:5.1f}s  offset={e.lateral_offset:+.2f}m  v={e.speed:4.2f}m/s  "
            f"yielding={int(v.yielding.sum())}")
    status = snap.outcome or ""
    draw.rectangle([0, height - TEXT_PX, width, height], fill=(20, 20, 20))
    draw.text((6, height - TEXT_PX + 3), text, fill=(255, 255, 255))
    draw.text((6, height - TEXT_PX + 18), f"{title}  {status}".strip(), fill=(255, 220, 120))
    return np.asarray(img)
