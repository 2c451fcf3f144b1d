"""Background-driver logic that SUMO does not have (SPEC §3), as pure numpy over vehicles.

- Stop-and-go: a per-vehicle telegraph desired speed (v_des, then 0 for the stop period of each
  cycle) with a random phase, rate-limited so SUMO never has to brake at emergency decel.
- Cooperation: SUMO never sees an ego that only partly overlaps a lane (SUMO issue #7496), so each
  step we decide who yields to it. A driver behind the ego in an adjacent lane perceives the ego when
  the ego's body reaches into its lane widened by λ_p on each side; it always yields when the ego's
  body overlaps its own lateral footprint, and otherwise with probability p_c, drawn again every step
  (authors' code). Yielding is IDM with the ego as the leader.
"""

from __future__ import annotations

import numpy as np


def desired_speed(t_s: float, v_des: np.ndarray, stop_go: np.ndarray, cycle_s: np.ndarray,
                  stop_s: np.ndarray, phase_s: np.ndarray) -> np.ndarray:
    """Target desired speed at time ``t_s``: 0 in the last ``stop_s`` seconds of each cycle."""
    in_cycle = np.mod(t_s + phase_s, cycle_s)
    stopping = stop_go & (in_cycle >= cycle_s - stop_s)
    return np.where(stopping, 0.0, v_des)


def ramp(current: np.ndarray, target: np.ndarray, max_change: float) -> np.ndarray:
    """Move ``current`` towards ``target`` by at most ``max_change``."""
    return current + np.minimum(np.maximum(target - current, -max_change), max_change)


def idm_accel(v: np.ndarray, v0: np.ndarray, gap_m: np.ndarray, v_lead: float | np.ndarray,
              delta: np.ndarray, headway_s: np.ndarray, min_gap_m: np.ndarray, accel: np.ndarray,
              decel: np.ndarray) -> np.ndarray:
    """Intelligent Driver Model acceleration behind a leader ``gap_m`` ahead."""
    dyn = v * headway_s + v * (v - v_lead) / (2.0 * np.sqrt(accel * decel))
    s_star = min_gap_m + np.maximum(dyn, 0.0)
    # a zero desired speed (stop phase) makes the free term 1: a = −a_max·(s*/h)², as the authors
    free = np.where(v0 > 0.05, np.minimum((v / np.maximum(v0, 0.05)) ** delta, 1e3), 1.0)
    return accel * (1.0 - free - (s_star / np.maximum(gap_m, 0.1)) ** 2)


def perceives(lane_center_y: np.ndarray, lane_width_m: float, percept_m: np.ndarray,
              ego_y_lo: float, ego_y_hi: float) -> np.ndarray:
    """The ego's body reaches into the driver's lane widened by λ_p on each side."""
    half = 0.5 * lane_width_m + percept_m
    return (ego_y_hi > lane_center_y - half) & (ego_y_lo < lane_center_y + half)


def footprint_overlap(y: np.ndarray, half_width_m: float, ego_y_lo: float, ego_y_hi: float) -> np.ndarray:
    """The ego's body overlaps the driver's own lateral footprint."""
    return (ego_y_hi > y - half_width_m) & (ego_y_lo < y + half_width_m)


def yielders(
    rng: np.random.Generator, *, x: np.ndarray, y: np.ndarray, lane: np.ndarray,
    lane_center_y: np.ndarray, p_coop: np.ndarray, percept_m: np.ndarray,
    ego_x: float, ego_lane: int, ego_y_lo: float, ego_y_hi: float,
    lane_width_m: float, half_width_m: float, coop_range_m: float, ego_y: float,
) -> np.ndarray:
    """Mask of the drivers that yield to the ego this step.

    Candidates are drivers in a lane adjacent to the ego's (the lane holding its centre), with their
    centre behind the ego's centre and within ``coop_range_m`` of it.
    """
    dx = ego_x - x
    dist = np.hypot(dx, ego_y - y)
    candidate = (np.abs(lane - ego_lane) == 1) & (dx > 0.0) & (dist <= coop_range_m)
    seen = candidate & perceives(lane_center_y, lane_width_m, percept_m, ego_y_lo, ego_y_hi)
    forced = seen & footprint_overlap(y, half_width_m, ego_y_lo, ego_y_hi)
    # one draw per vehicle every step, used or not, so the stream does not depend on who is a candidate
    draw = rng.random(len(x)) < p_coop
    return forced | (seen & draw)
