"""The paper's observation (§III-D, docs/benchmark.md, "Observation"): a 4 × 3 × (2F+1) occupancy grid and a 9-value
ego vector.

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

from densesumo import geometry, kernels
from densesumo.config import EgoConfig, ObservationConfig, ScenarioConfig
from densesumo.net import RoadGeometry
from densesumo.state import Frame, Scene

EGO_VECTOR_NAMES = ("deadend_distance", "in_target_lane", "lateral_offset", "heading", "speed", "accel",
                    "steer", "jerk", "steer_rate")
GRID_CHANNELS = 4
"""The grid's channels: occupancy, relative speed, lateral displacement, relative heading."""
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
        self.grid_shape = (GRID_CHANNELS, 3, self.n_cells)
        model = scenario.world_model  # (fixed with the env: the bodies every frame is drawn with)
        self._len, self._wid = model.vehicle_length_m, model.vehicle_width_m
        self._accel_scale = max(abs(v) for v in ego.accel_mps2)
        self._steer_scale = max(abs(v) for v in ego.steer_rad)
        self._jerk_scale = max(abs(v) for v in ego.jerk_mps3)
        self._rate_scale = max(abs(v) for v in ego.steer_rate_radps)
        # a car covers at most this many cells (rotated by up to 90°)
        self._max_span = math.ceil(2 * math.hypot(self._len, self._wid) / 2 / self.cfg.cell_m) + 1

    def grid(self, frame: Frame) -> np.ndarray:
        return self.grids([frame])[0]

    def grids(self, frames: list[Frame], scene: Scene | None = None) -> np.ndarray:
        """The grids of several scenarios' frames at once, (K, 4, 3, 2F+1): each exactly its frame's grid
        (every value is elementwise in its own scenario's ego and cars). ``scene``: their cars laid end to
        end, if the caller holds them (``Scene.joined``)."""
        k = len(frames)
        g = np.zeros((k, *self.grid_shape), dtype=np.float32)
        road, cfg = self.road, self.cfg
        sc = Scene.joined(scene, frames)
        ego_x, ego_y, ego_v, ego_psi = np.array([(fr.ego.x, fr.ego.y, fr.ego.v, fr.ego.psi) for fr in frames]).T
        ego_lane, off = np.array([fr.ego_lane for fr in frames]), sc.layout.off
        kernels.fill_grids(g, off, sc.x, sc.y, sc.v, sc.psi, sc.lane, ego_x, ego_y, ego_v, ego_psi, ego_lane,
                           road.lanes, cfg.fov_cells, cfg.cell_m, cfg.fov_cells * cfg.cell_m + self._len,
                           self._max_span, self._len, self._wid, road.approach_start_x, road.exit_end_x,
                           road.deadend_x, 1.0 / cfg.rel_speed_scale_mps, 1.0 / road.lane_width_m, 1.0 / math.pi,
                           cfg.occupancy == "fraction")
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
