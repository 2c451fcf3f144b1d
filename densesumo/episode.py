"""Episode end and metrics (docs/benchmark.md, "Episode end and success rules"), as a small state machine with no
SUMO in it.

Every success rule is decided from one trajectory. An evaluation episode (``end_rule="strict"``) runs on
until the strict rule ends it, a failure, or the cap; a training episode (``end_rule="paper"``, the
default) ends at its own configurable hold rule (the centre in the target lane for 5 s, optionally aligned:
``success_offset_m`` / ``success_heading_rad``, the authors' training rule). The rules:

- ``strict`` (the headline): 25 consecutive steps (5 s) aligned — |offset from the target-lane centre|
  ≤ 0.5 m, |heading| ≤ 10°, the whole body inside the target lane — with no failure before;
- ``paper``: 25 consecutive steps with the centre in the target lane, no failure before (a failure after
  that step does not undo it);
- ``authors``: the authors' scoring (HighwayTraffic ``tests/results.py``, what the paper's RL numbers were
  computed with): the centre reached the target lane and the episode lasted at least 10 steps after that
  first merge (a collision later still counts), within their 200-step evaluation episodes;
- ``relaxed`` (the SGAN+MPC authors' rule): the centre reached the target lane before any failure;
  episodes of ≤ 5 steps are dropped when rates are computed.

M1 (time to merge) and M2 (minimum distance) are reported per rule over that rule's successes; M2 over
the part of the episode the rule's own episodes had: strict the whole episode, paper and authors up to
the paper's success step (their episodes ended there), relaxed up to the merge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from densesumo import geometry
from densesumo.config import ScenarioConfig
from densesumo.fault import at_fault

FAILURES = ("collision", "deadend", "offroad", "timeout")
OFFROAD_M = 1.5
"""How far beyond the outer lane centres the ego's centre may go before it is off the road."""
SUCCESS_RULES = ("strict", "paper", "authors", "relaxed")
STRICT_OFFSET_M = 0.5
STRICT_HEADING_RAD = math.radians(10.0)
RELAXED_MIN_STEPS = 6
"""The relaxed rule drops episodes of ≤ 5 steps."""
AUTHORS_AFTER_MERGE_STEPS = 10
"""The authors' scoring: at least this many steps survived after the first merge."""
AUTHORS_EPISODE_STEPS = 200
"""The authors' evaluation episodes lasted at most 200 steps (``enjoy.py --max-steps 200``)."""
HARD_BRAKE_MPS2 = 4.5
"""A yielding driver braking harder than this is beyond the drivers' comfortable range (docs/benchmark.md, "Episode
end and success rules")."""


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
    """(deadend, offroad) for the ego at centre (x, y), heading ``psi``, in ``lane`` (docs/benchmark.md, "Episode end
    and success rules"): the front
    bumper past the lane end while the centre is still in lane 0; the centre more than 1.5 m beyond the
    outer lane centres (lane 1 is the outer lane past the lane end)."""
    deadend = lane == 0 and x + half_length_m * math.cos(psi) > road.deadend_x
    low = road.lane_center_y[0 if x <= road.deadend_x else 1]
    offroad = (y < low - OFFROAD_M) or (y > road.lane_center_y[-1] + OFFROAD_M)
    return deadend, bool(offroad)


@dataclass
class EpisodeTracker:
    """Counts steps in the target lane, decides the outcome and every success rule (module docstring).

    - failure, terminated: collision, deadend, offroad (checked first, every step);
    - failure, truncated: timeout — never in the target lane within ``timeout_s``, or no success by
      the hard cap ``max_episode_s`` after having entered it;
    - success: ``cfg.end_rule`` held for ``success_hold_s`` consecutive steps — ``paper``: the centre in
      the target lane (``aligned`` steps, where the scenario asks for alignment too); ``strict``: aligned
      and wholly inside the target lane (:func:`strictly_inside`).
    """

    cfg: ScenarioConfig
    step: int = 0
    lane_steps: int = 0
    """Consecutive steps of the end rule (paper: the hold rule, strict: the strict rule)."""
    merge_step: int | None = None
    outcome: str | None = None
    min_distance_m: float = float("inf")
    max_abs_jerk: float = 0.0
    max_abs_accel: float = 0.0
    collision_class: str | None = None
    """Who was at fault, for a collision (``densesumo.fault``)."""
    centre_steps: int = 0
    """Consecutive steps with the centre in the target lane (the paper rule)."""
    strict_steps: int = 0
    paper_step: int | None = None
    strict_step: int | None = None
    min_distance_merge_m: float = float("inf")
    """The minimum distance up to the merge (the relaxed rule's M2)."""
    min_distance_paper_m: float = float("inf")
    """The minimum distance up to the paper rule's success step (the paper and authors' M2)."""

    def reset(self, min_distance_m: float) -> None:
        self.step, self.lane_steps, self.merge_step, self.outcome = 0, 0, None, None
        self.centre_steps = self.strict_steps = 0
        self.paper_step = self.strict_step = None
        self.collision_class = None
        self.min_distance_m = self.min_distance_merge_m = self.min_distance_paper_m = min_distance_m
        self.max_abs_jerk = self.max_abs_accel = 0.0

    def update(self, *, in_target: bool, min_distance_m: float, collision: bool, deadend: bool,
               offroad: bool, jerk: float, accel: float, aligned: bool | None = None,
               strict_ok: bool = False, collision_class: str | None = None) -> str | None:
        """Advance one step; return the outcome if the episode ends now.

        ``aligned``: this step counts for the training hold rule (None: the centre in the target lane);
        ``strict_ok``: this step's pose passes the strict rule (:func:`strictly_inside`)."""
        if self.outcome is not None:
            raise RuntimeError("the episode has ended: reset before stepping again")
        self.step += 1
        self.min_distance_m = min(self.min_distance_m, min_distance_m)
        if self.merge_step is None:
            self.min_distance_merge_m = self.min_distance_m
        if self.paper_step is None:
            self.min_distance_paper_m = self.min_distance_m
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
            hold = self.cfg.success_steps
            self.centre_steps = self.centre_steps + 1 if in_target else 0
            self.strict_steps = self.strict_steps + 1 if in_target and strict_ok else 0
            if self.paper_step is None and self.centre_steps >= hold:
                self.paper_step = self.step
            if self.strict_step is None and self.strict_steps >= hold:
                self.strict_step = self.step
            if self.cfg.end_rule == "strict":
                self.lane_steps = self.strict_steps
            elif in_target if aligned is None else aligned:
                self.lane_steps += 1
            else:
                self.lane_steps = 0
            if self.lane_steps >= hold:
                self.outcome = "success"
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

    @property
    def authors_success(self) -> bool:
        """Merged, and the episode lasted ``AUTHORS_AFTER_MERGE_STEPS`` more steps within the authors'
        200-step episodes (a failure after that does not undo it)."""
        if self.merge_step is None:
            return False
        needed = self.merge_step + AUTHORS_AFTER_MERGE_STEPS
        return needed <= AUTHORS_EPISODE_STEPS and (self.step >= needed or self.outcome == "success")

    def summary(self) -> dict[str, float | str | bool | None]:
        dt = self.cfg.dt_s
        return {
            "outcome": self.outcome,
            "is_success": self.outcome == "success",
            "strict_success": self.strict_step is not None,
            "paper_success": self.paper_step is not None,
            "authors_success": self.authors_success,
            "relaxed_success": self.merge_step is not None,
            "collision_class": self.collision_class,
            "ego_at_fault": None if self.collision_class is None else at_fault(self.collision_class),
            "merged": self.merge_step is not None,
            "time_to_merge": None if self.merge_step is None else self.merge_step * dt,
            "time_to_success": self.step * dt if self.outcome == "success" else None,
            "time_to_paper_success": None if self.paper_step is None else self.paper_step * dt,
            "time_to_strict_success": None if self.strict_step is None else self.strict_step * dt,
            "min_distance": self.min_distance_m,
            "min_distance_paper": self.min_distance_paper_m,
            "min_distance_merge": self.min_distance_merge_m,
            "max_abs_jerk": self.max_abs_jerk,
            "max_abs_accel": self.max_abs_accel,
            "steps": self.step,
        }
