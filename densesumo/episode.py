"""Episode end and metrics (SPEC §7), as a small state machine with no SUMO in it.

Three success rules are reported for every episode:

- ``paper``: the episode ends in success — the centre in the target lane for 5 s without failure;
- ``strict`` (the headline): paper, and at the success step the ego is aligned (|offset from the
  target-lane centre| ≤ 0.5 m, |heading| ≤ 10°) with its whole body inside the target lane — not parked
  diagonally across the line;
- ``relaxed`` (the SGAN+MPC authors' rule): the centre reached the target lane before any failure ended
  the episode, even if a failure followed; episodes of ≤ 5 steps are dropped when rates are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from densesumo import geometry
from densesumo.config import ScenarioConfig
from densesumo.fault import at_fault

FAILURES = ("collision", "deadend", "offroad", "timeout")
OUTCOMES = ("success", *FAILURES)
SUCCESS_RULES = ("strict", "paper", "relaxed")
STRICT_OFFSET_M = 0.5
STRICT_HEADING_RAD = math.radians(10.0)
RELAXED_MIN_STEPS = 6
"""The relaxed rule drops episodes of ≤ 5 steps."""
HARD_BRAKE_MPS2 = 4.5
"""A yielding driver braking harder than this is beyond the drivers' comfortable range (SPEC §7)."""


def strictly_inside(offset_m: float, heading_rad: float, half_extent_y_m: float, lane_width_m: float) -> bool:
    """Aligned with the target lane and the whole body inside it (the strict rule's success step)."""
    return (abs(offset_m) <= STRICT_OFFSET_M and abs(heading_rad) <= STRICT_HEADING_RAD
            and abs(offset_m) + half_extent_y_m <= lane_width_m / 2.0)


def success_flags(cfg: ScenarioConfig, y: float, psi: float, lane: int, road) -> tuple[bool, bool, bool]:
    """(in the target lane, aligned by the training rule, strictly inside) for the ego's centre ``y``,
    heading ``psi`` and lane ``lane`` on ``road`` (a :class:`~densesumo.net.RoadGeometry`)."""
    in_target = lane == road.target_lane
    target_y = road.target_y
    aligned = in_target
    if cfg.success_offset_m is not None:
        aligned = aligned and abs(y - target_y) <= cfg.success_offset_m
    if cfg.success_heading_rad is not None:
        aligned = aligned and abs(geometry.wrap_angle(psi)) <= cfg.success_heading_rad
    wrapped = float(geometry.wrap_angle(psi))
    strict_ok = in_target and strictly_inside(
        y - target_y, wrapped, geometry.half_extent_y(wrapped, cfg.vehicle_length_m, cfg.vehicle_width_m),
        road.lane_width_m)
    return in_target, aligned, strict_ok


def road_failures(x: float, y: float, psi: float, lane: int, road, half_length_m: float) -> tuple[bool, bool]:
    """(deadend, offroad) for the ego at centre (x, y), heading ``psi``, in ``lane`` (SPEC §7): the front
    bumper past the lane end while the centre is still in lane 0; the centre more than 1.5 m beyond the
    outer lane centres (lane 1 is the outer lane past the lane end)."""
    deadend = lane == 0 and x + half_length_m * math.cos(psi) > road.deadend_x
    low = road.lane_center_y[0 if x <= road.deadend_x else 1]
    offroad = (y < low - 1.5) or (y > road.lane_center_y[-1] + 1.5)
    return deadend, bool(offroad)


@dataclass
class EpisodeTracker:
    """Counts steps in the target lane and decides the outcome.

    - failure, terminated: collision, deadend, offroad (checked first, every step);
    - failure, truncated: timeout — never in the target lane within ``timeout_s``, or no success by
      the hard cap ``max_episode_s`` after having entered it;
    - success: in the target lane for ``success_hold_s`` consecutive steps (``aligned`` steps, where the
      scenario asks for alignment too).
    """

    cfg: ScenarioConfig
    step: int = 0
    lane_steps: int = 0
    merge_step: int | None = None
    outcome: str | None = None
    min_distance_m: float = float("inf")
    max_abs_jerk: float = 0.0
    max_abs_accel: float = 0.0
    strict_success: bool = False
    collision_class: str | None = None
    """Who was at fault, for a collision (``densesumo.fault``)."""

    def reset(self, min_distance_m: float) -> None:
        self.step, self.lane_steps, self.merge_step, self.outcome = 0, 0, None, None
        self.strict_success = False
        self.collision_class = None
        self.min_distance_m = min_distance_m
        self.max_abs_jerk = self.max_abs_accel = 0.0

    def update(self, *, in_target: bool, min_distance_m: float, collision: bool, deadend: bool,
               offroad: bool, jerk: float, accel: float, aligned: bool | None = None,
               strict_ok: bool = False, collision_class: str | None = None) -> str | None:
        """Advance one step; return the outcome if the episode ends now.

        ``strict_ok``: this step's pose passes the strict rule (:func:`strictly_inside`)."""
        if self.outcome is not None:
            raise RuntimeError("the episode has ended: reset before stepping again")
        self.step += 1
        self.min_distance_m = min(self.min_distance_m, min_distance_m)
        self.max_abs_jerk = max(self.max_abs_jerk, abs(jerk))
        self.max_abs_accel = max(self.max_abs_accel, abs(accel))
        if collision:
            self.outcome = "collision"
            self.collision_class = collision_class
        elif deadend:
            self.outcome = "deadend"
        elif offroad:
            self.outcome = "offroad"
        else:
            if in_target and self.merge_step is None:
                self.merge_step = self.step
            if in_target if aligned is None else aligned:
                self.lane_steps += 1
            else:
                self.lane_steps = 0
            if self.lane_steps >= self.cfg.success_steps:
                self.outcome = "success"
                self.strict_success = bool(strict_ok)
            elif self.merge_step is None and self.step >= self.cfg.timeout_steps:
                self.outcome = "timeout"
            elif self.step >= self.cfg.max_steps:
                self.outcome = "timeout"
        return self.outcome

    @property
    def truncated(self) -> bool:
        return self.outcome == "timeout"

    @property
    def terminated(self) -> bool:
        return self.outcome is not None and self.outcome != "timeout"

    def summary(self) -> dict[str, float | str | bool | None]:
        dt = self.cfg.dt_s
        return {
            "outcome": self.outcome,
            "is_success": self.outcome == "success",
            "paper_success": self.outcome == "success",
            "strict_success": self.outcome == "success" and self.strict_success,
            "relaxed_success": self.merge_step is not None,
            "collision_class": self.collision_class,
            "ego_at_fault": None if self.collision_class is None else at_fault(self.collision_class),
            "merged": self.merge_step is not None,
            "time_to_merge": None if self.merge_step is None else self.merge_step * dt,
            "time_to_success": self.step * dt if self.outcome == "success" else None,
            "min_distance": self.min_distance_m,
            "max_abs_jerk": self.max_abs_jerk,
            "max_abs_accel": self.max_abs_accel,
            "steps": self.step,
        }
