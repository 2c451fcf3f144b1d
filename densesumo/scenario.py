"""Sample one episode from a seed (docs/benchmark.md, "Scenario"): placement, drivers, the ego's start.

Everything random about an episode comes from one integer seed: a ``numpy.random.SeedSequence``
spawns the placement stream, the run-time stream (per-step p_c draws, lane changes, refills) and
SUMO's ``--seed``. No SUMO here.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np

from densesumo import geometry
from densesumo.config import ScenarioConfig, WorldModel
from densesumo.ego import EgoState
from densesumo.net import RoadGeometry

IDM_DELTA_STEP = 0.05
"""SUMO takes IDM's δ only per vType, so δ is drawn on this grid; one vType per grid value."""


def delta_grid(model: WorldModel | ScenarioConfig) -> np.ndarray:
    """The IDM δ of each background vType (read-only: one array per δ range, kept; every refill asks)."""
    return _delta_grid(*model.idm_delta)


@functools.lru_cache(maxsize=16)
def _delta_grid(lo: float, hi: float) -> np.ndarray:
    n = max(1, round((hi - lo) / IDM_DELTA_STEP) + 1)
    grid = np.linspace(lo, hi, n)
    grid.setflags(write=False)
    return grid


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
    """Initial phase of the stop-and-go cycle: 0 (start in the go phase, authors) unless
    ``stop_and_go_phase="random"``."""
    lat_offset_m: np.ndarray
    """Initial lateral offset from the lane centre (left positive), relaxed by the authors' lateral PD."""
    lat_heading_rad: np.ndarray
    """Initial heading relative to the lane."""

    def __len__(self) -> int:
        return len(self.p_coop)

    def concat(self, other: Drivers) -> Drivers:
        return Drivers(**{f.name: np.concatenate([getattr(self, f.name), getattr(other, f.name)])
                          for f in fields(self)})


def sample_drivers(rng: np.random.Generator, n: int, cfg: ScenarioConfig) -> Drivers:
    """Draw ``n`` drivers from the scenario's distributions.

    The draws do not depend on the driver mode or on the stop-and-go options: the same stream gives the
    same drivers (speeds, IDM parameters, λ_p, stop-and-go flags) for cooperative, mixed and aggressive
    traffic, and only p_c differs — so the three columns of a table are paired comparisons.
    """
    u_coop = rng.uniform(0.0, 1.0, n)
    p_coop = {"cooperative": np.ones(n), "aggressive": np.zeros(n)}.get(cfg.drivers, u_coop)
    grid = delta_grid(cfg)
    delta = rng.uniform(*cfg.idm_delta, n)
    cycle = rng.uniform(*cfg.stop_go_cycle_s, n)
    d = Drivers(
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
        phase_s=rng.uniform(0.0, 1.0, n) * cycle,
        lat_offset_m=rng.uniform(*cfg.lateral_offset_m, n),
        lat_heading_rad=rng.uniform(*cfg.heading_rad, n),
    )
    if cfg.stop_and_go_phase == "go":  # every stop-and-go driver starts in its go phase (authors)
        d.phase_s = np.zeros(n)
    return d


@dataclass
class Episode:
    """One sampled episode: the initial scene and the streams that drive it."""

    seed: int
    sumo_seed: int
    ego: EgoState
    deadend_distance_m: float
    """s_D: ego centre to the centre of the authors' blocker; the lane ends s_D − l ahead of the ego's
    front bumper."""
    x: np.ndarray
    """Centre x of each background vehicle at the start."""
    lane: np.ndarray
    """Road lane of each background vehicle (0 = the lane that ends)."""
    speed: np.ndarray
    drivers: Drivers
    spawn_x: np.ndarray
    """Per road lane: centre x of the upstream end of the platoon, where refills enter (nan: none)."""
    rng: np.random.Generator
    """Run-time stream: per-step cooperation draws."""
    lane_change_rng: np.random.Generator
    """Run-time stream: random lane-change attempts."""
    lateral_rng: np.random.Generator
    """Run-time stream: the lateral controller's random bias."""
    refill_rng: np.random.Generator
    """Run-time stream: refilled drivers and their gaps."""


MAX_LATERAL_REDRAWS = 100


def sample_episode(seed: int, cfg: ScenarioConfig, road: RoadGeometry) -> Episode:
    """Lay out the platoon and the ego for ``seed`` (docs/benchmark.md, "Scenario").

    Slots are filled round-robin over the lanes; each lane is laid from a common rear origin forwards
    with centre spacings (l + gap_min)·U[1, 1.6] (authors). The ego takes one of the front-most
    ``ego_front_slots`` slots of lane 0; the authors' blocker sits s_D ahead of its centre and the
    lane ends at the blocker's rear. Lane-0 cars ahead of the ego stay (they queue at the lane end),
    except those that would overlap the blocker or lie beyond it. Lateral offsets and headings of the
    ego and every car are drawn again while the ego would start in a collision (the authors re-sampled
    scenes that are terminal at t = 0).
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r}: must be a non-negative integer")
    ss = np.random.SeedSequence(int(seed))
    s_place, s_run, s_sumo, s_lc, s_lat, s_refill = ss.spawn(6)
    rng = np.random.default_rng(s_place)
    sumo_seed = int(np.random.default_rng(s_sumo).integers(0, 2**31 - 1))
    lanes, n = cfg.lanes, cfg.n_vehicles
    length = cfg.vehicle_length_m
    gap_lo, gap_hi = cfg.gap_range_m

    slot_lane = np.arange(n) % lanes
    x_slot = np.empty(n)
    for k in range(lanes):
        idx = np.flatnonzero(slot_lane == k)
        x_slot[idx] = np.cumsum(length + rng.uniform(gap_lo, gap_hi, len(idx)))
    own = np.flatnonzero(slot_lane == 0)  # ascending x: the front-most slots are last
    ego_slot = int(rng.choice(own[-cfg.ego_front_slots:]))

    s_d = float(rng.uniform(*cfg.deadend_distance_m))
    ego_x = road.deadend_x + length / 2.0 - s_d
    x_slot = x_slot + (ego_x - x_slot[ego_slot])
    blocker_x = ego_x + s_d
    keep = np.ones(n, dtype=bool)
    keep[ego_slot] = False
    # authors: ego-lane slots within one slot spacing (l + gap_min) of the blocker's centre, or beyond it, go
    keep &= ~((slot_lane == 0) & (x_slot > blocker_x - (length + cfg.gap_min_m)))
    x, lane = x_slot[keep], slot_lane[keep]
    speed = rng.uniform(*cfg.initial_speed_mps, len(x))
    drivers = sample_drivers(rng, len(x), cfg)

    spawn_x = np.full(lanes, np.nan)
    for k in range(1, lanes):
        in_lane = x[lane == k]
        spawn_x[k] = in_lane.min() if len(in_lane) else ego_x

    lane_y = np.asarray(road.lane_center_y)
    for _ in range(MAX_LATERAL_REDRAWS):
        ego_lat = float(rng.uniform(*cfg.lateral_offset_m))
        ego_psi = float(rng.uniform(*cfg.heading_rad))
        d = geometry.circle_distance(ego_x, lane_y[0] + ego_lat, ego_psi, x, lane_y[lane] + drivers.lat_offset_m,
                                     drivers.lat_heading_rad, length, cfg.vehicle_width_m)
        if not len(d) or d.min() > 0.0:
            break
        drivers.lat_offset_m = rng.uniform(*cfg.lateral_offset_m, len(x))
        drivers.lat_heading_rad = rng.uniform(*cfg.heading_rad, len(x))
    else:
        raise RuntimeError(f"seed {seed}: no collision-free lateral start in {MAX_LATERAL_REDRAWS} draws")
    ego = EgoState(
        x=ego_x,
        y=float(lane_y[0] + ego_lat),
        psi=ego_psi,
        v=float(rng.uniform(*cfg.initial_speed_mps)),
        a=0.0,
        delta=0.0,
    )
    if not math.isfinite(ego.x):
        raise RuntimeError("ego placement failed")
    return Episode(
        seed=int(seed), sumo_seed=sumo_seed, ego=ego, deadend_distance_m=s_d, x=x, lane=lane,
        speed=speed, drivers=drivers, spawn_x=spawn_x, rng=np.random.default_rng(s_run),
        lane_change_rng=np.random.default_rng(s_lc), lateral_rng=np.random.default_rng(s_lat),
        refill_rng=np.random.default_rng(s_refill),
    )


def refill_past_end(episode: Episode, cfg: ScenarioConfig, road: RoadGeometry) -> bool:
    """Whether a through lane's refill spawn line lies with its front past the approach end: the known defect of
    benchmark version 3 (docs/fidelity.md, "Known defects"), where each refill stacks another car on the same
    spot in the junction. Only short platoons have it (N ≤ 30 on the seeds measured)."""
    front = episode.spawn_x[1:] + cfg.vehicle_length_m / 2.0
    return bool(np.any(front > road.approach_end_x))
