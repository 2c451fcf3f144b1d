"""The co-simulation of one episode: SUMO traffic + our drivers layer + the bicycle ego (SPEC §2–§4).

:class:`World` is what the Gymnasium env, the baselines and the tests drive. It never exposes libsumo:
each step returns a :class:`Frame` of numpy arrays.

Per step (0.2 s):
1. the ego moves (bicycle model, or SUMO itself for the rule-based ego);
2. drivers behind it in adjacent lanes decide whether to yield (``drivers.yielders``) and yielders get
   ``setSpeed(IDM with the ego as leader)``; the rest are released with ``setSpeed(-1)``;
3. stop-and-go desired speeds are ramped and applied with ``setMaxSpeed``; random lane changes are
   requested with ``changeLane``; the through lanes are refilled at their upstream end;
4. the ego is synced with ``moveToXY(keepRoute=2)`` (lane hint = the lane holding its centre) and
   ``setSpeed``; SUMO steps; nearby vehicles are read from the ego's context subscription.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from time import perf_counter

import numpy as np

from densesumo import drivers as drv
from densesumo import geometry
from densesumo.config import EgoConfig, ScenarioConfig, SumoConfig
from densesumo.ego import EgoState, step_direct, step_jerk
from densesumo.episode import HARD_BRAKE_MPS2, EpisodeTracker, strictly_inside
from densesumo.fault import collision_class
from densesumo.net import APPROACH, EXIT, RoadGeometry, load_geometry
from densesumo.scenario import Drivers, Episode, delta_grid, sample_drivers, sample_episode
from densesumo.sim import SumoSim
from densesumo.snapshot import EgoSnapshot, RoadSnapshot, Snapshot

EGO_MODES = ("external", "sumo")
CONTROL_MODES = ("jerk", "direct", "none")
_LC_THROUGH = 0b1000000000  # 512: no own lane changes; TraCI requests respect others' gaps
_LC_NONE = 0
_SPEED_MODE_BG = 27  # 31 without "regard max decel": yielders may brake harder than comfortable
_CHANGE_LANE_S = 2.0
_REFILL_EVERY = 5
"""Steps between refill checks: a lane admits at most one car per ~0.9 s (≥ 4.5 m spacing at ≤ 5 m/s)."""


@dataclass
class Frame:
    """State after a step. ``others`` arrays hold the vehicles near the ego (context radius)."""

    step: int
    time_s: float
    ego: EgoState
    ego_lane: int
    """Road lane holding the ego's centre (−1 / L: off the road's side)."""
    idx: np.ndarray
    """Registry index of each nearby vehicle (into :attr:`World.drivers`)."""
    x: np.ndarray
    """Centre x."""
    y: np.ndarray
    psi: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    yielding: np.ndarray
    """Which nearby vehicles yielded to the ego in this step (decided before it)."""
    min_distance_m: float
    collision: bool
    deadend: bool
    offroad: bool
    outcome: str | None


def vtypes_xml(cfg: ScenarioConfig, ego: EgoConfig, sumo_ego: bool = False) -> str:
    """vTypes: one IDM type per δ grid value (SUMO sets δ per type only), the ego types.

    With a SUMO-driven ego (``sumo_ego``) the background drivers' own LC2013 cooperative speed
    adjustment is switched off (``lcCooperativeSpeed=0``): otherwise they would slow down for the
    ego's strategic lane-change wish whatever their p_c, a cooperation channel the bicycle ego never
    gets. (With the bicycle ego nobody has such a wish, so the setting changes nothing there.)
    """
    l, w = cfg.vehicle_length_m, cfg.vehicle_width_m
    extra = ' lcCooperativeSpeed="0"' if sumo_ego else ""
    lines = ["<additional>"]
    for k, delta in enumerate(delta_grid(cfg)):
        lines.append(
            f'  <vType id="bg{k}" carFollowModel="IDM" delta="{delta:.4f}" length="{l}" width="{w}" '
            f'emergencyDecel="{cfg.emergency_decel_mps2}" speedDev="0" speedFactor="1" '
            f'maxSpeed="50" laneChangeModel="LC2013"{extra} color="0,200,0"/>'
        )
    brake = -ego.accel_mps2[0]
    # followers keep gaps from the leader's decel: give the ego its real braking ability (SMARTS does)
    lines.append(
        f'  <vType id="ego" length="{l}" width="{w}" accel="{ego.accel_mps2[1]}" decel="{brake}" '
        f'emergencyDecel="{brake}" speedDev="0" speedFactor="1" maxSpeed="50" minGap="0.5" '
        f'color="255,0,0"/>'
    )
    lines.append(
        f'  <vType id="ego_idm" carFollowModel="IDM" length="{l}" width="{w}" accel="2.5" decel="2.5" '
        f'emergencyDecel="{brake}" tau="1.0" minGap="1.0" delta="4" speedDev="0" speedFactor="1" '
        f'maxSpeed="5" laneChangeModel="LC2013" color="255,0,0"/>'
    )
    lines.append("</additional>\n")
    return "\n".join(lines)


class Courtesy:
    """How hard the background drivers braked while yielding to the ego (SPEC §7 courtesy figures)."""

    def __init__(self) -> None:
        self.max_decel_mps2 = 0.0
        self.step_excess_mps2 = 0.0
        """How much harder than its comfortable deceleration a yielder braked in the last step (m/s²)."""
        self.yielded: set[int] = set()
        self._idx = np.zeros(0, dtype=np.int64)
        self._v = np.zeros(0)

    def before(self, idx: np.ndarray, v: np.ndarray, comfortable: np.ndarray) -> None:
        """The drivers ``idx`` yield in this step, at speeds ``v``, with these comfortable decelerations."""
        self._idx, self._v, self._comfort = idx, v, comfortable
        self.yielded.update(idx.tolist())

    def after(self, speed_by_index: np.ndarray, dt: float) -> None:
        """The step is done: ``speed_by_index`` holds every registry vehicle's last read speed."""
        self.step_excess_mps2 = 0.0
        if len(self._idx):
            decel = (self._v - speed_by_index[self._idx]) / dt
            self.max_decel_mps2 = max(self.max_decel_mps2, float(decel.max()))
            self.step_excess_mps2 = float(np.maximum(decel - self._comfort, 0.0).max())
            self._idx = np.zeros(0, dtype=np.int64)

    @property
    def n_yielders(self) -> int:
        return len(self.yielded)

    def summary(self) -> dict[str, float | int | bool]:
        return {"max_yield_decel": self.max_decel_mps2, "hard_brake": self.max_decel_mps2 > HARD_BRAKE_MPS2,
                "n_yielders": self.n_yielders}


class World:
    """One SUMO-backed episode at a time. Not thread-safe; one per process (libsumo)."""

    def __init__(self, scenario: ScenarioConfig | None = None, ego: EgoConfig | None = None,
                 sumo: SumoConfig | None = None, ego_mode: str = "external") -> None:
        if ego_mode not in EGO_MODES:
            raise ValueError(f"ego_mode={ego_mode!r}: must be one of {', '.join(EGO_MODES)}")
        self.cfg = scenario or ScenarioConfig()
        self.ego_cfg = ego or EgoConfig()
        self.sumo_cfg = sumo or SumoConfig()
        self.ego_mode = ego_mode
        self.road: RoadGeometry = load_geometry(self.cfg.lanes, self.sumo_cfg.net_dir)
        self.sim = SumoSim(vtypes_xml(self.cfg, self.ego_cfg, sumo_ego=ego_mode == "sumo"))
        self.tracker = EpisodeTracker(self.cfg)
        self._half_len = self.cfg.vehicle_length_m / 2.0
        self._lane_y = np.asarray(self.road.lane_center_y)
        self._delta_values = delta_grid(self.cfg)
        self.timings: dict[str, float] | None = None
        """Set to ``{}`` to accumulate seconds per phase of :meth:`step` (tools/bench_env.py)."""
        self.frame: Frame | None = None
        self.episode: Episode | None = None

    # --- registry of background vehicles -----------------------------------------------------
    def _register(self, new: Drivers) -> np.ndarray:
        start = self._n
        self.drivers = new if not self._n else self.drivers.concat(new)
        n_new = len(new)
        self._n = start + n_new
        idx = np.arange(start, start + n_new)
        self._ids.extend(f"v{i}" for i in idx)
        self._alive = np.concatenate([self._alive, np.ones(n_new, dtype=bool)])
        self._yield = np.concatenate([self._yield, np.zeros(n_new, dtype=bool)])
        self._ctrl = np.concatenate([self._ctrl, np.zeros(n_new, dtype=bool)])
        self._vmax_cmd = np.concatenate([self._vmax_cmd, new.v_des.copy()])
        self._lat_t = np.concatenate([self._lat_t, new.lat_offset_m])
        self._lat_psi = np.concatenate([self._lat_psi, new.lat_heading_rad])
        self._v_last = np.concatenate([self._v_last, np.zeros(n_new)])
        return idx

    def _insert(self, idx: np.ndarray, x_center: np.ndarray, lane: np.ndarray, speed: np.ndarray) -> None:
        d, road = self.drivers, self.road
        for i, xc, k, v in zip(idx, x_center, lane, speed, strict=True):
            vid = self._ids[i]
            self._index[vid] = int(i)
            front = xc + self._half_len
            if front <= road.approach_end_x or k == 0:
                lane_id, pos = f"{APPROACH}_{k}", min(front, road.approach_end_x)
            elif front >= road.exit_start_x:
                lane_id, pos = f"{EXIT}_{k - 1}", front - road.exit_start_x
            else:  # on the short internal lane through the junction
                lane_id, pos = f":drop_0_{k - 1}", front - road.approach_end_x
            through = k > 0
            self.sim.add_vehicle(
                vid, f"bg{d.delta_idx[i]}", "r_through" if through else "r_approach", lane_id, pos,
                float(v), max_speed=float(d.v_des[i]), accel=float(d.accel[i]), decel=float(d.decel[i]),
                emergency_decel=self.cfg.emergency_decel_mps2, min_gap=float(d.min_gap_m[i]),
                tau=float(d.headway_s[i]), lc_mode=_LC_THROUGH if through else _LC_NONE,
                speed_mode=_SPEED_MODE_BG,
            )
            if not through:  # wait at the deadend rather than leave the network there
                self.sim.stop_at_lane_end(vid, APPROACH, 0, road.approach_end_x - 0.1)

    # --- episode -----------------------------------------------------------------------------
    def reset(self, seed: int, scenario: ScenarioConfig | None = None) -> Frame:
        """Start the episode of ``seed``: everything about it follows from that integer.

        ``scenario`` replaces the configuration from this episode on (same lanes and IDM δ range).
        """
        if scenario is not None and scenario != self.cfg:
            if scenario.lanes != self.cfg.lanes or scenario.idm_delta != self.cfg.idm_delta:
                raise ValueError("a per-episode scenario must keep lanes and idm_delta")
            self.cfg = scenario
            self.tracker = EpisodeTracker(scenario)
        ep = sample_episode(seed, self.cfg, self.road)
        self.episode = ep
        self.sim.start(self.road.path, ep.sumo_seed, self.cfg.dt_s, self.sumo_cfg.extra_args)
        self._n = 0
        self._ids: list[str] = []
        self._index: dict[str, int] = {}
        self._alive = np.zeros(0, dtype=bool)
        self._yield = np.zeros(0, dtype=bool)
        self._ctrl = np.zeros(0, dtype=bool)
        self._vmax_cmd = np.zeros(0)
        self._lat_t = np.zeros(0)
        self._lat_psi = np.zeros(0)
        self._v_last = np.zeros(0)
        self._insert(self._register(ep.drivers), ep.x, ep.lane, ep.speed)
        self._v_last[:] = ep.speed
        self._next_spacing = self.cfg.vehicle_length_m + ep.refill_rng.uniform(*self.cfg.gap_range_m, self.cfg.lanes)
        self.courtesy = Courtesy()
        self.lane_changes = 0
        self.escapes = 0
        self.ego = ep.ego
        front = ep.ego.front(self._half_len)
        if self.ego_mode == "external":
            self.sim.add_ego("ego", "r_approach", f"{APPROACH}_0", front[0], ep.ego.v, external=True)
            self._sync_ego()
        else:
            self.sim.add_ego("ego_idm", "r_through", f"{APPROACH}_0", front[0], ep.ego.v, external=False)
        self.sim.subscribe_context(self.sumo_cfg.context_radius_m)
        self.step_count = 0
        self.sim.step()
        if self.ego_mode == "sumo":
            self._read_sumo_ego(jerk=0.0)
        frame = self._observe()
        self.tracker.reset(frame.min_distance_m)
        return frame

    def step(self, control: tuple[float, float] = (0.0, 0.0), mode: str = "jerk") -> Frame:
        """Advance 0.2 s. ``mode``: ``jerk`` (j, δ̇), ``direct`` (a, δ) or ``none`` (SUMO-driven ego)."""
        if self.frame is None or self.episode is None:
            raise RuntimeError("call reset(seed) before step()")
        if self.tracker.outcome is not None:
            raise RuntimeError(f"the episode has ended ({self.tracker.outcome}): reset before stepping")
        cfg, dt = self.cfg, self.cfg.dt_s
        if self.ego_mode == "external":
            if mode == "jerk":
                self.ego = step_jerk(self.ego, float(control[0]), float(control[1]), dt, self.ego_cfg)
            elif mode == "direct":
                self.ego = step_direct(self.ego, float(control[0]), float(control[1]), dt, self.ego_cfg)
            else:
                raise ValueError(f"mode={mode!r}: an external ego takes 'jerk' or 'direct' control")
        self.step_count += 1
        t_s = self.step_count * dt
        timings = self.timings
        t0 = perf_counter() if timings is not None else 0.0
        for vid in self.sim.arrived():
            i = self._index.get(vid)
            if i is not None:
                self._alive[i] = False
                self._yield[i] = False
                self._ctrl[i] = False
        self._lateral(dt)
        self._cooperate(dt)
        self._stop_and_go(t_s, dt)
        if cfg.lanes > 2 or cfg.escape_past_deadend:  # a 2-lane road has only the escape beyond the deadend
            self._random_lane_changes(dt)
        if cfg.refill and self.step_count % _REFILL_EVERY == 0:
            self._refill()
        if self.ego_mode == "external":
            self._sync_ego()
        if timings is not None:
            t1 = perf_counter()
            timings["drivers"] = timings.get("drivers", 0.0) + t1 - t0
        self.sim.step()
        if timings is not None:
            t2 = perf_counter()
            timings["sumo_step"] = timings.get("sumo_step", 0.0) + t2 - t1
        if self.ego_mode == "sumo":
            self._read_sumo_ego(jerk=None)
        frame = self._observe()
        self.courtesy.after(self._v_last, dt)
        if timings is not None:
            timings["read"] = timings.get("read", 0.0) + perf_counter() - t2
        in_target = frame.ego_lane == self.road.target_lane
        aligned = in_target
        if cfg.success_offset_m is not None:
            t = self.ego.y - self._lane_y[self.road.target_lane]
            aligned = aligned and abs(t) <= cfg.success_offset_m
        if cfg.success_heading_rad is not None:
            aligned = aligned and abs(geometry.wrap_angle(self.ego.psi)) <= cfg.success_heading_rad
        psi = float(geometry.wrap_angle(self.ego.psi))
        strict_ok = in_target and strictly_inside(
            self.ego.y - self._lane_y[self.road.target_lane], psi,
            geometry.half_extent_y(psi, cfg.vehicle_length_m, cfg.vehicle_width_m), self.road.lane_width_m)
        frame.outcome = self.tracker.update(
            in_target=in_target, aligned=aligned, min_distance_m=frame.min_distance_m, collision=frame.collision,
            deadend=frame.deadend, offroad=frame.offroad, jerk=self.ego.jerk, accel=self.ego.a,
            strict_ok=strict_ok, collision_class=self._collision_class(frame) if frame.collision else None,
        )
        return frame

    def close(self) -> None:
        self.sim.close()

    # --- the drivers layer -------------------------------------------------------------------
    def _cooperate(self, dt: float) -> None:
        """Decide and command who yields this step: to the ego (``self._yield``) or to an intruding car.

        A driver whose leader is the ego or an intruding car of an adjacent lane (the authors' leader
        selection, ``drivers.yielders`` / ``drivers.intrusion_leaders``) gets ``setSpeed`` with IDM behind
        that leader; SUMO still bounds it by its own safe speed. The others are released.
        """
        f, ego, d, cfg = self.frame, self.ego, self.drivers, self.cfg
        ego_lane = self._lane_index(ego.y)
        now = np.zeros_like(self._yield)
        ctrl = np.zeros_like(self._yield)
        if len(f.idx):
            idx = f.idx
            alive = self._alive[idx]
            hy = geometry.half_extent_y(ego.psi, cfg.vehicle_length_m, cfg.vehicle_width_m)
            lane_c = self._lane_y[np.minimum(np.maximum(f.lane, 0), cfg.lanes - 1)]
            common = dict(x=f.x, y=f.y, psi=f.psi, lane=f.lane, lane_center_y=lane_c, p_coop=d.p_coop[idx],
                          percept_m=d.percept_m[idx], lane_width_m=self.road.lane_width_m,
                          length_m=cfg.vehicle_length_m, width_m=cfg.vehicle_width_m, coop_range_m=cfg.coop_range_m)
            lead_dist = drv.LeaderDistance(f.x, f.y, f.psi, f.lane, cfg.vehicle_length_m, cfg.vehicle_width_m)
            to_ego, gap = drv.yielders(
                self.episode.rng, ego_x=ego.x, ego_y=ego.y, ego_psi=ego.psi, ego_lane=ego_lane,
                ego_y_lo=ego.y - hy, ego_y_hi=ego.y + hy, lead_dist=lead_dist, **common)
            v_lead = np.full(len(idx), ego.v)
            if cfg.background_intrusion:
                other, d_other = drv.intrusion_leaders(self.episode.rng, lead_dist=lead_dist, **common)
                to_other = (other >= 0) & (d_other < gap)
                to_ego &= ~to_other
                gap = np.where(to_other, d_other, gap)
                v_lead = np.where(to_other, f.v[np.maximum(other, 0)], v_lead)
            else:
                to_other = np.zeros(len(idx), dtype=bool)
            to_ego &= alive
            follow = (to_ego | to_other) & alive
            if follow.any():
                yi = idx[follow]
                v = f.v[follow]
                # headway = body distance to the leader, as the authors' leader selection measures it
                acc = drv.idm_accel(
                    v, self._vmax_cmd[yi], gap[follow], v_lead[follow], self._delta_values[d.delta_idx[yi]],
                    d.headway_s[yi], d.min_gap_m[yi], d.accel[yi], d.decel[yi],
                )
                acc = np.minimum(np.maximum(acc, -cfg.emergency_decel_mps2), d.accel[yi])
                self.sim.set_speeds([self._ids[i] for i in yi], np.maximum(v + acc * dt, 0.0).tolist())
                ctrl[yi] = True
                now[idx[to_ego]] = True
                if to_ego.any():
                    self.courtesy.before(idx[to_ego], f.v[to_ego], d.decel[idx[to_ego]])
        released = np.flatnonzero(self._ctrl & ~ctrl & self._alive)
        if len(released):
            self.sim.release_speeds([self._ids[i] for i in released])
        self._yield = now
        self._ctrl = ctrl

    def _lateral(self, dt: float) -> None:
        """The authors' lateral PD for every background car (SUMO keeps them on the lane centres)."""
        cfg, ep = self.cfg, self.episode
        u = ep.lateral_rng.random(self._n)
        self._lat_t, self._lat_psi = drv.lateral_step(
            self._lat_t, self._lat_psi, self._v_last, u, dt, cfg.lateral_kp, cfg.lateral_kd,
            cfg.lateral_bias_m, cfg.lateral_accel_max_mps2,
        )

    def _stop_and_go(self, t_s: float, dt: float) -> None:
        d = self.drivers
        sg = np.flatnonzero(d.stop_go & self._alive)
        if not len(sg):
            return
        target = drv.desired_speed(t_s, d.v_des[sg], d.stop_go[sg], d.cycle_s[sg], d.stop_s[sg], d.phase_s[sg])
        old = self._vmax_cmd[sg]
        new = drv.ramp(old, target, self.cfg.stop_go_ramp_mps2 * dt)
        changed = np.abs(new - old) > 1e-12
        if changed.any():
            ch = sg[changed]
            self._vmax_cmd[ch] = new[changed]
            self.sim.set_max_speeds([self._ids[i] for i in ch], new[changed].tolist())

    def _random_lane_changes(self, dt: float) -> None:
        """The authors' lane changer (SPEC §3a), carried out by SUMO.

        Between the through lanes; and, for a target-lane car wholly past the lane end, to the right:
        the authors' deadend was a parked car in a lane that went on, so the lane beyond it stayed empty
        and their target-lane traffic could leave into it (their blocker being the rear car it must
        clear by the acceptance gap). Our lane ends there, so such a car leaves the simulation instead
        (``escapes``): for the traffic left in the target lane, the same thing.
        """
        f, cfg, road = self.frame, self.cfg, self.road
        n = len(f.idx)
        if not n:
            return
        attempt = self.episode.lane_change_rng.random(n) < cfg.lane_change_rate_per_s * dt
        # only cars whose side-lane neighbours are surely in the frame (context radius) may change
        inner = np.abs(f.x - self.ego.x) < self.sumo_cfg.context_radius_m - 2.0 * cfg.lane_change_gap_m
        movable = inner & self._alive[f.idx] & ~self._ctrl[f.idx]
        lowest = np.where(cfg.escape_past_deadend & (f.lane == road.target_lane)
                          & (f.x - self._half_len > road.deadend_x), 0, 1)
        # the ego and the authors' blocker (stopped, just past the lane end) are there to be seen
        blocker_x = road.deadend_x + self._half_len
        x = np.append(f.x, [self.ego.x, blocker_x])
        lane = np.append(f.lane, [f.ego_lane, 0])
        v = np.append(f.v, [self.ego.v, 0.0])
        target = drv.lane_change_targets(
            x=x, lane=lane, v=v, v_des=np.append(self._vmax_cmd[f.idx], [0.0, 0.0]),
            attempt=np.append(attempt, [False, False]), movable=np.append(movable, [False, False]),
            lane_lo=np.append(lowest, [1, 1]), lane_hi=cfg.lanes - 1, gap_m=cfg.lane_change_gap_m,
            length_m=cfg.vehicle_length_m,
        )[:n]
        leave = target == 0
        if leave.any():
            gone = f.idx[leave]
            self.sim.remove_vehicles([self._ids[i] for i in gone])
            self._alive[gone] = False
            self._yield[gone] = self._ctrl[gone] = False
            self.escapes += int(leave.sum())
        pick = target >= 1
        if not pick.any():
            return
        on_exit = f.x[pick] + self._half_len > road.approach_end_x
        sumo_idx = np.where(on_exit, target[pick] - 1, target[pick])
        self.sim.change_lanes([self._ids[i] for i in f.idx[pick]], sumo_idx.tolist(), _CHANGE_LANE_S)
        self.lane_changes += int(pick.sum())

    def _refill(self) -> None:
        """Keep the through lanes dense: add a vehicle behind each lane's last one at its spawn line."""
        ep, cfg = self.episode, self.cfg
        for k in range(1, cfg.lanes):
            rear = self.sim.rear_vehicle(f"{APPROACH}_{k}")
            spawn_x = ep.spawn_x[k]
            if rear is None:
                x_new, v_new = spawn_x, float(np.mean(cfg.initial_speed_mps))
            else:
                x_new = rear[1] - self._half_len - self._next_spacing[k]
                v_new = rear[2]
                if x_new < spawn_x:
                    continue
            idx = self._register(sample_drivers(ep.refill_rng, 1, cfg))
            self._insert(idx, np.array([x_new]), np.array([k]), np.array([v_new]))
            self._v_last[idx] = v_new
            self._next_spacing[k] = cfg.vehicle_length_m + ep.refill_rng.uniform(*cfg.gap_range_m)

    # --- ego sync and reads ------------------------------------------------------------------
    def _sync_ego(self) -> None:
        ego = self.ego
        lane = min(max(self._lane_index(ego.y), 0), self.cfg.lanes - 1)
        xf, yf = ego.front(self._half_len)
        if lane == 0 and xf > self.road.approach_end_x:
            xf_hint = self.road.approach_end_x  # past the deadend: the episode ends this step
        else:
            xf_hint = xf
        edge, k = self.road.sumo_lane(lane, xf_hint)
        angle = (90.0 - math.degrees(ego.psi)) % 360.0
        self.sim.move_ego(edge, k, xf, yf, angle, ego.v)

    def _read_sumo_ego(self, jerk: float | None) -> None:
        xf, yf, angle, v, a = self.sim.ego_sumo_state()
        psi = math.radians(90.0 - angle)
        prev = self.ego
        j = (a - prev.a) / self.cfg.dt_s if jerk is None else jerk
        self.ego = replace(prev, x=xf - self._half_len * math.cos(psi), y=yf - self._half_len * math.sin(psi),
                           psi=psi, v=v, a=a, jerk=j, stalled=False)

    def _observe(self) -> Frame:
        ids, pos, v, angle = self.sim.read_context()
        index = self._index
        idx = np.fromiter((index[i] for i in ids), dtype=np.int64, count=len(ids))
        if np.all(angle == 90.0):  # the usual case without the sublane model: everyone heads along +x
            x = pos[:, 0] - self._half_len
            y_lane = pos[:, 1]
            psi = self._lat_psi[idx]
        else:
            psi_sumo = np.radians(90.0 - angle)
            x = pos[:, 0] - self._half_len * np.cos(psi_sumo)
            y_lane = pos[:, 1] - self._half_len * np.sin(psi_sumo)
            psi = psi_sumo + self._lat_psi[idx]
        lane = self.road.lane_of_y(y_lane)  # the lane SUMO holds it in; the offset does not change it
        y = y_lane + self._lat_t[idx]
        self._v_last[idx] = v
        ego = self.ego
        ego_lane = self._lane_index(ego.y)
        min_d = self._min_distance(ego, x, y, psi)
        xf = ego.x + self._half_len * math.cos(ego.psi)
        deadend = ego_lane == 0 and xf > self.road.deadend_x
        low_lane = 0 if ego.x <= self.road.deadend_x else 1
        offroad = (ego.y < self._lane_y[low_lane] - 1.5) or (ego.y > self._lane_y[-1] + 1.5)
        yielding = self._yield[idx]
        self.frame = Frame(
            step=self.step_count, time_s=self.step_count * self.cfg.dt_s, ego=ego, ego_lane=ego_lane,
            idx=idx, x=x, y=y, psi=psi, v=v, lane=lane, yielding=yielding,
            min_distance_m=min_d, collision=min_d <= 0.0, deadend=deadend, offroad=bool(offroad),
            outcome=None,
        )
        return self.frame

    def _collision_class(self, f: Frame) -> str:
        """Fault class of this step's collision, against the vehicle the ego touches (the nearest)."""
        e, cfg = self.ego, self.cfg
        d = geometry.circle_distance(e.x, e.y, e.psi, f.x, f.y, f.psi, cfg.vehicle_length_m, cfg.vehicle_width_m)
        j = int(np.argmin(d))
        return collision_class(e.x, e.y, e.psi, e.v, float(f.x[j]), float(f.y[j]), float(f.psi[j]), float(f.v[j]),
                               self.road.lane_center_y, self.road.lane_width_m, cfg.vehicle_length_m,
                               cfg.vehicle_width_m)

    def _lane_index(self, y: float) -> int:
        """Road lane holding lateral position ``y`` (scalar version of RoadGeometry.lane_of_y)."""
        return math.floor((y - self._lane_y[0]) / self.road.lane_width_m + 0.5)

    def _min_distance(self, ego: EgoState, x: np.ndarray, y: np.ndarray, psi: np.ndarray) -> float:
        """Smallest 3-circle distance from the ego to the others (inf if none), exactly.

        Only cars inside a box around the ego can be nearer than 5.9 m (a centre offset of ≥ 10 m
        along x or ≥ 6 m along y leaves ≥ 10 − 2·1.111 − 2·0.909 m); the rest are looked at only if the
        box is empty or holds nobody that near.
        """
        if not len(x):
            return float("inf")
        box = (np.abs(x - ego.x) < 10.0) & (np.abs(y - ego.y) < 6.0)
        if box.any():
            d = geometry.circle_distance(ego.x, ego.y, ego.psi, x[box], y[box], psi[box],
                                         self.cfg.vehicle_length_m, self.cfg.vehicle_width_m)
            m = float(d.min())
            if m < 5.9:
                return m
        d = geometry.circle_distance(ego.x, ego.y, ego.psi, x, y, psi, self.cfg.vehicle_length_m,
                                     self.cfg.vehicle_width_m)
        return float(d.min())

    # --- the public picture (slow path: every vehicle, with getters) --------------------------
    def snapshot(self) -> Snapshot:
        """Every vehicle now, as :class:`~densesumo.snapshot.Snapshot` (read-only, SUMO-free)."""
        if self.frame is None:
            raise RuntimeError("call reset(seed) before snapshot()")
        ids, pos, v, angle = self.sim.read_all()
        idx = np.fromiter((self._index[i] for i in ids), dtype=np.int64, count=len(ids))
        psi_sumo = np.radians(90.0 - angle)
        y_lane = pos[:, 1] - self._half_len * np.sin(psi_sumo)
        n = len(ids)
        road, ego, cfg = self.road, self.ego, self.cfg
        target_y = self._lane_y[road.target_lane]
        return Snapshot.make(
            self.frame.time_s, self.frame.step,
            EgoSnapshot(x=ego.x, y=ego.y, heading=ego.psi, speed=ego.v, lane=self._lane_index(ego.y),
                        lateral_offset=ego.y - target_y, length=cfg.vehicle_length_m, width=cfg.vehicle_width_m),
            RoadSnapshot(lane_centers=road.lane_center_y, lane_width=road.lane_width_m,
                         lane_end_x=road.deadend_x, target_lane=road.target_lane,
                         start_x=road.approach_start_x, end_x=road.exit_end_x),
            outcome=self.tracker.outcome,
            id=np.array(ids, dtype=str), x=pos[:, 0] - self._half_len * np.cos(psi_sumo),
            y=y_lane + self._lat_t[idx], heading=psi_sumo + self._lat_psi[idx], speed=v,
            lane=road.lane_of_y(y_lane), length=np.full(n, cfg.vehicle_length_m),
            width=np.full(n, cfg.vehicle_width_m), yielding=self._yield[idx].copy(),
            p_coop=self.drivers.p_coop[idx].copy(),
        )

    def driver_models(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """The true driver models of registry vehicles ``idx`` (privileged: for bounds such as
        ``sgan-mpc:perfect`` and for tests, never for a policy under evaluation)."""
        d = self.drivers
        return {"p_coop": d.p_coop[idx], "percept_m": d.percept_m[idx], "v0": self._vmax_cmd[idx],
                "accel": d.accel[idx], "decel": d.decel[idx], "headway_s": d.headway_s[idx],
                "min_gap_m": d.min_gap_m[idx], "delta": self._delta_values[d.delta_idx[idx]]}

    # --- diagnostics (slow paths, for tests and tools) ---------------------------------------
    def vehicle_ids(self, idx: np.ndarray) -> list[str]:
        return [self._ids[i] for i in idx]

    def read_all(self) -> dict[str, np.ndarray]:
        """Every background vehicle (centre x, y, speed, registry index), with per-vehicle getters."""
        ids, pos, v, angle = self.sim.read_all()
        psi = np.radians(90.0 - angle)
        idx = np.array([self._index[i] for i in ids], dtype=np.int64)
        return {
            "idx": idx,
            "x": pos[:, 0] - self._half_len * np.cos(psi),
            "y": pos[:, 1] - self._half_len * np.sin(psi),
            "v": v,
            "accel": self.sim.accelerations(ids),
        }

    def sumo_collisions(self) -> list[tuple[str, str]]:
        return self.sim.collisions()

    def sumo_teleports(self) -> int:
        return self.sim.teleports()
