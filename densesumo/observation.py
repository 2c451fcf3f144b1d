"""The paper's observation (§III-D, SPEC §5): a 4 × 3 × (2F+1) occupancy grid and a 9-value ego vector.

Grid axes: channel × lane column × longitudinal cell.
- channels: 0 occupancy, 1 relative speed (Δv / 5, clipped to [−1, 1]), 2 lateral displacement
  (signed Δy / lane width), 3 relative heading (wrapped to [−π, π], / π);
- columns: 0 = the lane left of the ego's current lane, 1 = current, 2 = right;
- cells: F one-metre cells behind (index 0 = F m behind) and ahead (index 2F = F m ahead) of the ego's
  centre, which is cell F. A vehicle fills every cell whose centre lies within its body's extent
  along the road. The ego itself is drawn in the current column (occupancy 1, other channels 0).
- Cells that are not road — no lane there, or lane 0 beyond its end — read occupancy 1, the other
  channels 0: the deadend is a wall (as the authors drew it).

Ego vector (each scaled by its bound): [distance to deadend / 50 m (clipped to [0, 1]), in target
lane (0/1), lateral offset from the target-lane centre / lane width, heading / π, v / 10 m/s, a / 4,
δ / 0.6, last jerk / 4, last steering rate / 0.4].
"""

from __future__ import annotations

import math

import numpy as np

from densesumo import geometry
from densesumo.config import EgoConfig, ObservationConfig, ScenarioConfig
from densesumo.net import RoadGeometry
from densesumo.state import Frame, Scene

EGO_VECTOR_NAMES = ("deadend_distance", "in_target_lane", "lateral_offset", "heading", "speed", "accel",
                    "steer", "jerk", "steer_rate")
EGO_LOW = np.array([0, 0, -3, -1, 0, -1, -1, -1, -1], dtype=np.float32)
EGO_HIGH = np.array([1, 1, 3, 1, 3, 1, 1, 1, 1], dtype=np.float32)


class ObservationBuilder:
    """Builds the grid and ego vector from a :class:`~densesumo.state.Frame`, vectorised."""

    def __init__(self, road: RoadGeometry, scenario: ScenarioConfig, ego: EgoConfig,
                 cfg: ObservationConfig | None = None) -> None:
        self.road, self.scn, self.ego_cfg = road, scenario, ego
        self.cfg = cfg or ObservationConfig()
        f = self.cfg.fov_cells
        self.n_cells = 2 * f + 1
        self.cell_dx = (np.arange(self.n_cells) - f) * self.cfg.cell_m  # cell centres, relative to the ego
        self._cells = np.arange(self.n_cells)
        self.grid_shape = (4, 3, self.n_cells)
        self._len, self._wid = scenario.vehicle_length_m, scenario.vehicle_width_m
        self._accel_scale = max(abs(v) for v in ego.accel_mps2)
        self._steer_scale = max(abs(v) for v in ego.steer_rad)
        self._jerk_scale = max(abs(v) for v in ego.jerk_mps3)
        self._rate_scale = max(abs(v) for v in ego.steer_rate_radps)
        # a car covers at most this many cells (rotated by up to 90°)
        self._span = np.arange(math.ceil(2 * math.hypot(self._len, self._wid) / 2 / self.cfg.cell_m) + 1)

    def grid(self, frame: Frame) -> np.ndarray:
        return self.grids([frame])[0]

    def grids(self, frames: list[Frame], scene: Scene | None = None) -> np.ndarray:
        """The grids of several scenarios' frames at once, (K, 4, 3, 2F+1): each exactly its frame's grid
        (every value is elementwise in its own scenario's ego and cars). ``scene``: their cars laid end to
        end, if the caller holds them (``Scene.joined``)."""
        k = len(frames)
        g = np.zeros((k, *self.grid_shape), dtype=np.float32)
        road, cell, f = self.road, self.cfg.cell_m, self.cfg.fov_cells
        n = self.n_cells
        # walls: cells whose column's lane is not road there (cell j is at ego.x + (j − F)·cell) — before
        # the road's start, beyond its end, lane 0 beyond the deadend, no lane — and the ego's own body in
        # the current column: per scenario and column, the road cells first … last, then all at once
        first, last, body = [], [], []
        for frame in frames:
            ego = frame.ego
            j_start = math.ceil(f + (road.approach_start_x - ego.x) / cell)  # first cell on the road
            j_end = math.floor(f + (road.exit_end_x - ego.x) / cell)  # last cell on the road
            j_dead = math.floor(f + (road.deadend_x - ego.x) / cell)  # last cell of lane 0
            for lane in (frame.ego_lane + 1, frame.ego_lane, frame.ego_lane - 1):
                valid = 0 <= lane < road.lanes
                first.append(j_start if valid else n)
                last.append((j_dead if lane == 0 else j_end) if valid else -1)
            body.append(math.floor(geometry.half_extent_x(ego.psi, self._len, self._wid) / cell))
        j = self._cells
        wall = (j < np.array(first)[:, None]) | (j > np.array(last)[:, None])
        wall = wall.reshape(k, 3, n)
        wall[:, 1] |= np.abs(j - f) <= np.array(body)[:, None]
        g[:, 0] = wall
        # the others, all scenarios at once: each fills the cells whose centre lies within its extent along
        # the road, in its scenario's grid
        sc = Scene.joined(scene, frames)
        sl = sc.layout
        if not sl.bounds[-1]:
            return g
        of = sl.of
        x, lane, psi_all = sc.x, sc.lane, sc.psi
        if k == 1:
            e = frames[0].ego
            ego_x, ego_y, ego_v, ego_psi, ego_lane = e.x, e.y, e.v, e.psi, frames[0].ego_lane
        else:
            own = np.array([(fr.ego.x, fr.ego.y, fr.ego.v, fr.ego.psi) for fr in frames])[of]
            ego_x, ego_y, ego_v, ego_psi = own.T
            ego_lane = np.array([fr.ego_lane for fr in frames])[of]
        dx = x - ego_x
        col = 1 - (lane - ego_lane)
        near = (col >= 0) & (col <= 2) & (np.abs(dx) <= f * cell + self._len)
        if not near.any():
            return g
        dx, col, psi = dx[near], col[near], psi_all[near]
        straight = not psi.any()  # the usual case: SUMO's cars all head along +x
        ohx = self._len / 2 if straight else geometry.half_extent_x(psi, self._len, self._wid)
        lo = np.maximum(np.ceil(f + (dx - ohx) / cell), 0).astype(np.int64)
        hi = np.minimum(np.floor(f + (dx + ohx) / cell), n - 1).astype(np.int64)
        cells = lo[:, None] + self._span[None, :]
        veh, span = np.nonzero(cells <= hi[:, None])  # each covered cell's car (in the order of a mask's read)
        if not len(veh):
            return g
        flat = col[veh] * n + cells[veh, span]
        sel = (lambda a: a) if k == 1 else (lambda a: a[near])
        v, y = sc.v[near], sc.y[near]
        rel_v = (v - sel(ego_v)) * (1.0 / self.cfg.rel_speed_scale_mps)
        rel_v = np.minimum(np.maximum(rel_v, -1.0), 1.0)
        rel_y = (y - sel(ego_y)) * (1.0 / road.lane_width_m)
        if straight and k == 1:
            rel_h = np.full(len(dx), geometry.wrap_angle(-ego_psi) * (1.0 / math.pi))
        else:  # (a car heading along +x: ψ − ψ_ego is −ψ_ego exactly, as above)
            rel_h = geometry.wrap_angle(psi - sel(ego_psi)) * (1.0 / math.pi)
        # into the grids as one flat array: channel c of cell ``flat`` of slot s is at s·4·3·n + c·3·n + flat
        gf = g.reshape(-1)
        at = flat if k == 1 else of[near][veh] * (12 * n) + flat
        gf[at] = 1.0
        gf[at + 3 * n] = rel_v[veh]
        gf[at + 6 * n] = rel_y[veh]
        gf[at + 9 * n] = rel_h[veh]
        return g

    def ego_vector(self, frame: Frame) -> np.ndarray:
        return self.ego_vectors([frame])[0]

    def ego_vectors(self, frames: list[Frame]) -> np.ndarray:
        """The ego vectors of several frames at once, (K, 9) float32."""
        vec = np.array([self._ego_values(f) for f in frames], dtype=np.float32)
        return np.minimum(np.maximum(vec, EGO_LOW), EGO_HIGH)

    def _ego_values(self, frame: Frame) -> tuple[float, ...]:
        e, road = frame.ego, self.road
        x_front = e.x + 0.5 * self._len * math.cos(e.psi)
        return (
            (road.deadend_x - x_front) / self.cfg.deadend_scale_m,
            float(frame.ego_lane == road.target_lane),
            (e.y - road.target_y) / road.lane_width_m,
            float(geometry.wrap_angle(e.psi)) / math.pi,
            e.v / self.cfg.speed_scale_mps,
            e.a / self._accel_scale,
            e.delta / self._steer_scale,
            e.jerk / self._jerk_scale,
            e.steer_rate / self._rate_scale,
        )

    def __call__(self, frame: Frame) -> dict[str, np.ndarray]:
        return {"grid": self.grid(frame), "ego": self.ego_vector(frame)}
