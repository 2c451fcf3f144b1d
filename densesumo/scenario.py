"""Sample one episode from a seed (SPEC §2): placement, drivers, the ego's start.

Everything random about an episode comes from one integer seed: a ``numpy.random.SeedSequence``
spawns the placement stream, the run-time stream (per-step p_c draws, lane changes, refills) and
SUMO's ``--seed``. No SUMO here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from densesumo.config import ScenarioConfig
from densesumo.ego import EgoState
from densesumo.net import RoadGeometry

IDM_DELTA_STEP = 0.05
"""SUMO takes IDM's δ only per vType, so δ is drawn on this grid; one vType per grid value."""


def delta_grid(cfg: ScenarioConfig) -> np.ndarray:
    lo, hi = cfg.idm_delta
    n = max(1, round((hi - lo) / IDM_DELTA_STEP) + 1)
    return np.linspace(lo, hi, n)


@dataclass
class Drivers:
    """Per-vehicle driver parameters, one array entry per background vehicle."""

    p_coop: np.ndarray
    """p_c: probability of yielding to a perceived ego, drawn again every step."""
    percept_m: np.ndarray
    """λ_p: lateral field-of-view offset on each side of the driver's lane."""
    v_des: np.ndarray
    delta_idx: np.ndarray
    """Index into :func:`delta_grid` (IDM δ)."""
    headway_s: np.ndarray
    min_gap_m: np.ndarray
    accel: np.ndarray
    decel: np.ndarray
    stop_go: np.ndarray
    cycle_s: np.ndarray
    stop_s: np.ndarray
    phase_s: np.ndarray

    def __len__(self) -> int:
        return len(self.p_coop)

    def concat(self, other: Drivers) -> Drivers:
        return Drivers(**{f.name: np.concatenate([getattr(self, f.name), getattr(other, f.name)])
                          for f in fields(self)})


def sample_drivers(rng: np.random.Generator, n: int, cfg: ScenarioConfig) -> Drivers:
    """Draw ``n`` drivers from the scenario's distributions."""
    if cfg.drivers == "cooperative":
        p_coop = np.ones(n)
    elif cfg.drivers == "aggressive":
        p_coop = np.zeros(n)
    else:
        p_coop = rng.uniform(0.0, 1.0, n)
    grid = delta_grid(cfg)
    delta = rng.uniform(*cfg.idm_delta, n)
    cycle = rng.uniform(*cfg.stop_go_cycle_s, n)
    return Drivers(
        p_coop=p_coop,
        percept_m=rng.uniform(*cfg.perception_offset_m, n),
        v_des=rng.uniform(*cfg.v_des_mps, n),
        delta_idx=np.abs(delta[:, None] - grid[None, :]).argmin(axis=1),
        headway_s=rng.uniform(*cfg.idm_time_headway_s, n),
        min_gap_m=rng.uniform(*cfg.idm_min_gap_m, n),
        accel=rng.uniform(*cfg.idm_accel_mps2, n),
        decel=rng.uniform(*cfg.idm_decel_mps2, n),
        stop_go=rng.uniform(0.0, 1.0, n) < cfg.stop_and_go,
        cycle_s=cycle,
        stop_s=rng.uniform(*cfg.stop_go_stop_s, n),
        # random initial phase per vehicle (the authors started all in phase: SPEC §3)
        phase_s=rng.uniform(0.0, 1.0, n) * cycle,
    )


@dataclass
class Episode:
    """One sampled episode: the initial scene and the streams that drive it."""

    seed: int
    sumo_seed: int
    ego: EgoState
    deadend_distance_m: float
    x: np.ndarray
    """Centre x of each background vehicle at the start."""
    lane: np.ndarray
    """Road lane of each background vehicle (0 = the lane that ends)."""
    speed: np.ndarray
    drivers: Drivers
    spawn_x: np.ndarray
    """Per road lane: centre x of the upstream end of the platoon, where refills enter (nan: none)."""
    rng: np.random.Generator
    """Run-time stream: per-step cooperation draws, random lane changes, refilled drivers and gaps."""


def sample_episode(seed: int, cfg: ScenarioConfig, road: RoadGeometry) -> Episode:
    """Lay out the platoon and the ego for ``seed`` (SPEC §2)."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r}: must be a non-negative integer")
    ss = np.random.SeedSequence(int(seed))
    s_place, s_run, s_sumo = ss.spawn(3)
    rng = np.random.default_rng(s_place)
    sumo_seed = int(np.random.default_rng(s_sumo).integers(0, 2**31 - 1))
    lanes, n = cfg.lanes, cfg.n_vehicles
    length = cfg.vehicle_length_m
    gap_lo, gap_hi = cfg.gap_range_m

    # Slots round-robin over the lanes, each lane laid from a common rear origin forwards (authors).
    slot_lane = np.arange(n) % lanes
    x_slot = np.empty(n)
    for k in range(lanes):
        idx = np.flatnonzero(slot_lane == k)
        x_slot[idx] = np.cumsum(length + rng.uniform(gap_lo, gap_hi, len(idx)))
    # The ego takes a lane-0 slot among the front-most `ego_front_slots` slots of the platoon.
    front = np.argsort(-x_slot, kind="stable")[: cfg.ego_front_slots]
    candidates = front[slot_lane[front] == 0]
    if len(candidates) == 0:  # a tiny platoon whose lane 0 is behind: take lane 0's front slot
        candidates = np.flatnonzero(slot_lane == 0)[-1:]
    ego_slot = int(rng.choice(candidates))

    s_d = float(rng.uniform(*cfg.deadend_distance_m))
    ego_x = road.deadend_x - s_d - length / 2.0
    shift = ego_x - x_slot[ego_slot]
    x_slot = x_slot + shift
    # No other vehicle between the ego and the deadend.
    keep = np.ones(n, dtype=bool)
    keep[ego_slot] = False
    keep &= ~((slot_lane == 0) & (x_slot > ego_x))
    x, lane = x_slot[keep], slot_lane[keep]
    speed = rng.uniform(*cfg.initial_speed_mps, len(x))
    drivers = sample_drivers(rng, len(x), cfg)

    spawn_x = np.full(lanes, np.nan)
    for k in range(1, lanes):
        in_lane = x[lane == k]
        spawn_x[k] = in_lane.min() if len(in_lane) else ego_x

    lat = float(rng.uniform(*cfg.ego_lateral_offset_m))
    ego = EgoState(
        x=ego_x,
        y=road.lane_center_y[0] + lat,
        psi=float(rng.uniform(*cfg.ego_heading_rad)),
        v=float(rng.uniform(*cfg.initial_speed_mps)),
        a=0.0,
        delta=0.0,
    )
    if not math.isfinite(ego.x):
        raise RuntimeError("ego placement failed")
    return Episode(
        seed=int(seed), sumo_seed=sumo_seed, ego=ego, deadend_distance_m=s_d, x=x, lane=lane,
        speed=speed, drivers=drivers, spawn_x=spawn_x, rng=np.random.default_rng(s_run),
    )
