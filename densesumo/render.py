"""Top-down frames like the paper's Fig. 3 (PIL; no display needed).

Ego red; others green, more saturated the more cooperative (p_c = 0 is white: aggressive); the
deadend is a black car at the end of lane 0; dashed lane markings; a readout of the ego's state.
"""

from __future__ import annotations

import colorsys
import math

import numpy as np
from PIL import Image, ImageDraw

from densesumo.config import ScenarioConfig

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


def render_frame(frame, world, scenario: ScenarioConfig, title: str = "") -> np.ndarray:
    """An RGB image (H, W, 3) of the scene around the ego."""
    road = world.road
    lw = road.lane_width_m
    y_top = road.lane_center_y[-1] + lw / 2 + MARGIN_M
    y_bot = road.lane_center_y[0] - lw / 2 - MARGIN_M
    x0 = frame.ego.x - VIEW_BEHIND_M
    width = int((VIEW_BEHIND_M + VIEW_AHEAD_M) * PX_PER_M)
    height = int((y_top - y_bot) * PX_PER_M) + TEXT_PX
    img = Image.new("RGB", (width, height), (110, 150, 90))
    draw = ImageDraw.Draw(img)

    def to_px(x: float, y: float) -> tuple[float, float]:
        return (x - x0) * PX_PER_M, (y_top - y) * PX_PER_M

    x1 = x0 + VIEW_BEHIND_M + VIEW_AHEAD_M
    # asphalt: every lane to its end
    for k in range(road.lanes):
        end = road.deadend_x if k == 0 else road.exit_end_x
        yc = road.lane_center_y[k]
        if end > x0:
            a, b = to_px(max(x0, road.approach_start_x), yc + lw / 2), to_px(min(x1, end), yc - lw / 2)
            draw.rectangle([a, b], fill=(70, 70, 75))
    # markings: solid road edges, dashed lane lines
    for k in range(road.lanes + 1):
        yb = road.lane_center_y[0] - lw / 2 + k * lw
        edge = k in (0, road.lanes)
        xa, xb = x0, x1
        if k == 0:
            xb = min(x1, road.deadend_x)
        if edge:
            draw.line([to_px(xa, yb), to_px(xb, yb)], fill=(235, 235, 235), width=2)
        else:
            start = math.floor(xa / 6.0) * 6.0
            for xs in np.arange(start, xb, 6.0):
                draw.line([to_px(xs, yb), to_px(min(xs + 3.0, xb), yb)], fill=(235, 235, 235), width=2)
    if road.deadend_x < x1:  # after the lane drop the lowest road edge is lane 1's
        yb = road.lane_center_y[1] - lw / 2
        draw.line([to_px(road.deadend_x, yb), to_px(x1, yb)], fill=(235, 235, 235), width=2)
    L, W = scenario.vehicle_length_m, scenario.vehicle_width_m
    # the deadend: a black car at the end of lane 0
    _car(draw, to_px, road.deadend_x + L / 2, road.lane_center_y[0], 0.0, L, W, fill=(10, 10, 10))
    p_coop = world.drivers.p_coop
    for i, x, y, psi, yl in zip(frame.idx, frame.x, frame.y, frame.psi, frame.yielding, strict=True):
        if x0 - L < x < x1 + L:
            _car(draw, to_px, x, y, psi, L, W, fill=driver_color(p_coop[i]),
                 outline=(255, 200, 0) if yl else (40, 40, 40))
    e = frame.ego
    _car(draw, to_px, e.x, e.y, e.psi, L, W, fill=(242, 0, 0), outline=(255, 255, 255))
    t = e.y - road.lane_center_y[road.target_lane]
    text = (f"t={frame.time_s:5.1f}s  offset={t:+.2f}m  v={e.v:4.2f}m/s  a={e.a:+.2f}m/s2  "
            f"steer={e.delta:+.3f}rad  yielding={int(frame.yielding.sum())}")
    status = frame.outcome or ""
    draw.rectangle([0, height - TEXT_PX, width, height], fill=(20, 20, 20))
    draw.text((6, height - TEXT_PX + 3), text, fill=(255, 255, 255))
    draw.text((6, height - TEXT_PX + 18), f"{title}  {status}".strip(), fill=(255, 220, 120))
    return np.asarray(img)
