"""The background traffic of one episode: the vehicle registry and the drivers layer SUMO does not have.

:class:`Traffic` owns, for the SUMO simulation it is given, every background vehicle of the episode (its
registry index, SUMO id, driver model and the drivers layer's own state: lateral offset and heading, who
yields, the commanded desired speed) and does, each step (SPEC §3):

- the authors' lateral PD for every car (SUMO keeps them on the lane centres);
- cooperation: who yields to the ego or to an intruding car (``drivers.yielders`` /
  ``drivers.intrusion_leaders``) gets ``setSpeed`` with IDM behind that leader, the rest are released;
- stop-and-go desired speeds, ramped and applied with ``setMaxSpeed``;
- the authors' lane changer, carried out by SUMO with ``changeLane`` (and the escape past the deadend);
- the refill of the through lanes at their upstream end.

:class:`~densesumo.world.World` drives it: ``reset(episode)``, then ``step(frame, ego, …)`` before each SUMO
step and ``observe(...)`` on what SUMO read back.
"""

from __future__ import annotations

import numpy as np

from densesumo import drivers as drv
from densesumo import geometry
from densesumo.config import ScenarioConfig, SumoConfig
from densesumo.episode import HARD_BRAKE_MPS2
from densesumo.net import SINGLE, RoadGeometry, SumoNames
from densesumo.scenario import Drivers, Episode, delta_grid, sample_drivers
from densesumo.sim import SumoSim
from densesumo.state import EgoState, Frame, lane_index

_LC_THROUGH = 0b1000000000  # 512: no own lane changes; TraCI requests respect others' gaps
_LC_NONE = 0
_SPEED_MODE_BG = 27  # 31 without "regard max decel": yielders may brake harder than comfortable
_CHANGE_LANE_S = 2.0
_REFILL_EVERY = 5
"""Steps between refill checks: a lane admits at most one car per ~0.9 s (≥ 4.5 m spacing at ≤ 5 m/s)."""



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


class Traffic:
    """The background vehicles of one episode at a time, in ``sim``."""

    def __init__(self, sim: SumoSim, cfg: ScenarioConfig, road: RoadGeometry, sumo_cfg: SumoConfig,
                 names: SumoNames = SINGLE) -> None:
        self.sim, self.cfg, self.road, self.sumo_cfg = sim, cfg, road, sumo_cfg
        self.names = names
        """SUMO ids and road copy of this scenario (``road`` holds its geometry in the copy's own frame)."""
        self._half_len = cfg.vehicle_length_m / 2.0
        self._lane_y = np.asarray(road.lane_center_y)
        self._delta_values = delta_grid(cfg)
        self._read_angles = any(a.startswith(("--lanechange.duration", "--lateral-resolution"))
                                for a in sumo_cfg.extra_args)
        """Headings other than +x exist only with continuous lane changes or the sublane model."""
        self.frame: Frame | None = None
        self.ego: EgoState | None = None

    def reset(self, episode: Episode, cfg: ScenarioConfig | None = None, names: SumoNames | None = None) -> None:
        """Register and insert the episode's vehicles (SUMO has just been started, or, in a simulation shared
        with other scenarios, the previous episode's vehicles removed; ``names``: this episode's ids)."""
        if cfg is not None:
            self.cfg = cfg
        if names is not None:
            self.names = names
        self.episode = ep = episode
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

    def step(self, frame: Frame, ego: EgoState, step_count: int, t_s: float, dt: float) -> None:
        """The drivers layer's commands for the coming SUMO step (``frame``: the last one's read)."""
        self.frame, self.ego = frame, ego
        cfg = self.cfg
        self._lateral(dt)
        self._cooperate(dt)
        self._stop_and_go(t_s, dt)
        if cfg.lanes > 2 or cfg.escape_past_deadend:  # a 2-lane road has only the escape beyond the deadend
            self._random_lane_changes(dt)
        if cfg.refill and step_count % _REFILL_EVERY == 0:
            self._refill()

    def observe(self, ego: EgoState):
        """Registry index, centre x, y, heading, speed, road lane and yielding flag of the vehicles near the
        ego (front bumper within ``context_radius_m`` of the ego's), read from SUMO with getters in registry
        order, with the drivers layer's lateral state added. Vehicles that left the network in the last
        SUMO step are dropped from the registry first."""
        for vid in self.sim.arrived():
            i = self._index.get(vid)
            if i is not None:
                self._alive[i] = self._yield[i] = self._ctrl[i] = False
        alive = np.flatnonzero(self._alive)
        pos, v, angle = self.sim.read_vehicles([self._ids[i] for i in alive], angles=self._read_angles)
        pos[:, 1] -= self.names.copy.y_offset_m  # into the road's own frame (exact: offsets are whole metres)
        xf, yf = ego.front(self._half_len)
        r = self.sumo_cfg.context_radius_m
        near = (pos[:, 0] - xf) ** 2 + (pos[:, 1] - yf) ** 2 <= r * r
        idx, pos, v, angle = alive[near], pos[near], v[near], angle[near]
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
        return idx, x, y, psi, v, lane, self._yield[idx]

    def indices(self, ids: list[str]) -> np.ndarray:
        """Registry indices of SUMO vehicle ids."""
        return np.fromiter((self._index[i] for i in ids), dtype=np.int64, count=len(ids))

    def ids(self, idx: np.ndarray) -> list[str]:
        return [self._ids[i] for i in idx]

    def alive_ids(self) -> list[str]:
        """SUMO ids of the vehicles still in the simulation."""
        return self.ids(np.flatnonzero(self._alive))

    def lateral(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lateral offset, heading offset, yielding) of registry vehicles ``idx``: what the drivers layer
        adds to SUMO's picture."""
        return self._lat_t[idx], self._lat_psi[idx], self._yield[idx].copy()

    def after_step(self, dt: float) -> None:
        self.courtesy.after(self._v_last, dt)

    def _lane_index(self, y: float) -> int:
        return lane_index(y, self._lane_y[0], self.road.lane_width_m)

    # --- registry ----------------------------------------------------------------------------
    def _register(self, new: Drivers) -> np.ndarray:
        start = self._n
        self.drivers = new if not self._n else self.drivers.concat(new)
        n_new = len(new)
        self._n = start + n_new
        idx = np.arange(start, start + n_new)
        self._ids.extend(self.names.vehicle(i) for i in idx)
        self._alive = np.concatenate([self._alive, np.ones(n_new, dtype=bool)])
        self._yield = np.concatenate([self._yield, np.zeros(n_new, dtype=bool)])
        self._ctrl = np.concatenate([self._ctrl, np.zeros(n_new, dtype=bool)])
        self._vmax_cmd = np.concatenate([self._vmax_cmd, new.v_des.copy()])
        self._lat_t = np.concatenate([self._lat_t, new.lat_offset_m])
        self._lat_psi = np.concatenate([self._lat_psi, new.lat_heading_rad])
        self._v_last = np.concatenate([self._v_last, np.zeros(n_new)])
        return idx

    def _insert(self, idx: np.ndarray, x_center: np.ndarray, lane: np.ndarray, speed: np.ndarray) -> None:
        d, road, names = self.drivers, self.road, self.names
        for i, xc, k, v in zip(idx, x_center, lane, speed, strict=True):
            vid = self._ids[i]
            self._index[vid] = int(i)
            front = xc + self._half_len
            if front <= road.approach_end_x or k == 0:
                lane_id, pos = names.approach_lane(k), min(front, road.approach_end_x)
            elif front >= road.exit_start_x:
                lane_id, pos = names.exit_lane(k - 1), front - road.exit_start_x
            else:  # on the short internal lane through the junction
                lane_id, pos = names.junction_lane(k - 1), front - road.approach_end_x
            through = k > 0
            self.sim.add_vehicle(
                vid, f"bg{d.delta_idx[i]}", names.route_through if through else names.route_approach, lane_id, pos,
                float(v), max_speed=float(d.v_des[i]), accel=float(d.accel[i]), decel=float(d.decel[i]),
                emergency_decel=self.cfg.emergency_decel_mps2, min_gap=float(d.min_gap_m[i]),
                tau=float(d.headway_s[i]), lc_mode=_LC_THROUGH if through else _LC_NONE,
                speed_mode=_SPEED_MODE_BG,
            )
            if not through:  # wait at the deadend rather than leave the network there
                self.sim.stop_at_lane_end(vid, names.copy.approach, 0, road.approach_end_x - 0.1)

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
            rear = self.sim.rear_vehicle(self.names.approach_lane(k))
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

    def driver_models(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """The true driver models of registry vehicles ``idx`` (privileged: for bounds such as
        ``sgan-mpc:perfect`` and for tests, never for a policy under evaluation)."""
        d = self.drivers
        return {"p_coop": d.p_coop[idx], "percept_m": d.percept_m[idx], "v0": self._vmax_cmd[idx],
                "accel": d.accel[idx], "decel": d.decel[idx], "headway_s": d.headway_s[idx],
                "min_gap_m": d.min_gap_m[idx], "delta": self._delta_values[d.delta_idx[idx]]}
