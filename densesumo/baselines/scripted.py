"""A simple scripted gap-seeking merge (docs/benchmark.md, "Background drivers" sanity check; the demo's ego before a
policy exists).

It noses the ego ``nose_m`` into the target lane and waits there, creeping towards the deadend. Once the
target-lane follower has stopped closing in (it yields) and there is room in front, it steers to the
target-lane centre. It reads only a :class:`~densesumo.state.Frame` and returns direct controls
(acceleration, steering angle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from densesumo.net import RoadGeometry
from densesumo.state import Frame


@dataclass
class GapSeeker:
    road: RoadGeometry
    nose_m: float = 0.3
    creep_mps: float = 1.0
    stop_before_m: float = 2.0
    min_rear_gap_m: float = 1.0
    min_front_gap_m: float = 1.0
    length_m: float = 4.0
    width_m: float = 1.8

    def __post_init__(self) -> None:
        self.committed = False

    def reset(self) -> None:
        self.committed = False

    def act(self, f: Frame) -> tuple[float, float]:
        e, road = f.ego, self.road
        half = self.length_m / 2
        target = road.target_lane
        y_lane = road.lane_center_y[target]
        front = e.x + half * math.cos(e.psi)
        queue = (f.lane == 0) & (f.x > e.x)  # lane-0 cars ahead of the ego queue at the lane end
        obstacle = min(road.deadend_x, (f.x[queue] - half).min()) if queue.any() else road.deadend_x
        to_end = obstacle - front
        in1 = f.lane == target
        rear_x, front_x = e.x - half, e.x + half
        behind = in1 & (f.x + half <= rear_x + 0.5)
        ahead = in1 & (f.x - half >= front_x - 0.5)
        beside = in1 & ~behind & ~ahead
        rear_gap = rear_x - (f.x[behind] + half).max() if behind.any() else 99.0
        fol_v = f.v[behind][np.argmax(f.x[behind])] if behind.any() else 0.0
        front_gap = (f.x[ahead] - half).min() - front_x if ahead.any() else 99.0
        lead_v = f.v[ahead][np.argmin(f.x[ahead])] if ahead.any() else 5.0
        if not self.committed and not beside.any() and rear_gap >= self.min_rear_gap_m \
                and front_gap >= self.min_front_gap_m and (fol_v < 0.5 or rear_gap > 8.0):
            self.committed = True
        if self.committed or f.ego_lane == target:
            y_ref = y_lane
            v_ref = min(lead_v, max(front_gap - 1.0, 0.0), 3.0)
        else:
            y_ref = y_lane - road.lane_width_m / 2 + self.nose_m - self.width_m / 2
            v_ref = self.creep_mps if to_end > self.stop_before_m + 1.0 else 0.0
            if front_gap < 2.0 and beside.any():
                v_ref = 0.0
        accel = float(np.clip(2.0 * (v_ref - e.v), -4.0, 2.0))
        if to_end < self.stop_before_m and f.ego_lane != target:
            accel = -4.0
        heading_ref = float(np.clip(0.5 * (y_ref - e.y), -0.3, 0.3))
        steer = float(np.clip(2.0 * (heading_ref - e.psi), -0.6, 0.6))
        return accel, steer
