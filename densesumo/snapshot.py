"""The env's public, read-only picture of the world: what tools, metrics and exporters read.

``DenseMergeEnv.snapshot()`` returns a :class:`Snapshot`. It holds *every* background vehicle (not only
those near the ego), in the same coordinates as the SUMO net: x along the road, y across it (left
positive), headings in radians (0 = +x, counter-clockwise). Background positions include the lateral
offsets and headings that the drivers layer adds on top of SUMO's lane centres. Arrays are read-only.
No SUMO here: the fields are plain numbers and numpy arrays, stable across releases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class EgoSnapshot:
    x: float
    """Centre of the body (m)."""
    y: float
    heading: float
    """rad, 0 = along the road."""
    speed: float
    lane: int
    """Road lane holding the centre (0 = the lane that ends; −1 or L: off the road's side)."""
    lateral_offset: float
    """y − centre of the target lane (m): the t of the reward and the success rules."""
    length: float
    width: float


@dataclass(frozen=True)
class VehiclesSnapshot:
    id: np.ndarray
    """SUMO vehicle ids (str); an id is never reused within an episode."""
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    lane: np.ndarray
    """Road lane (0 = the lane that ends)."""
    length: np.ndarray
    width: np.ndarray
    yielding: np.ndarray
    """Yielded to the ego in the last step (bool)."""
    p_coop: np.ndarray
    """The driver's cooperativeness p_c (privileged: for tools, renders and datasets, not for policies)."""

    def __len__(self) -> int:
        return len(self.id)


@dataclass(frozen=True)
class RoadSnapshot:
    lane_centers: tuple[float, ...]
    """Centre-line y of road lane k (k = 0 rightmost)."""
    lane_width: float
    lane_end_x: float
    """Where lane 0 ends (the deadend)."""
    target_lane: int
    start_x: float
    end_x: float


@dataclass(frozen=True)
class Snapshot:
    time_s: float
    step: int
    ego: EgoSnapshot
    vehicles: VehiclesSnapshot
    road: RoadSnapshot
    outcome: str | None = None
    """How the episode ended, on its last step (success, collision, deadend, offroad, timeout)."""

    @staticmethod
    def make(time_s: float, step: int, ego: EgoSnapshot, road: RoadSnapshot, outcome: str | None = None,
             **vehicles: np.ndarray) -> Snapshot:
        if "p_coop" not in vehicles:
            vehicles["p_coop"] = np.full(len(vehicles["id"]), np.nan)
        return Snapshot(time_s, step, ego, VehiclesSnapshot(**{k: _frozen(v) for k, v in vehicles.items()}), road,
                        outcome)
