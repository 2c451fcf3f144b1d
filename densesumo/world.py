"""The co-simulation of one episode: SUMO traffic + our drivers layer + the bicycle ego (docs/benchmark.md,
"Scenario", "Background drivers", "Ego").

:class:`World` is what the Gymnasium env, the baselines and the tests drive. It never exposes libsumo:
each step returns a :class:`~densesumo.state.Frame` of numpy arrays. It owns the SUMO simulation
(``densesumo.sim``), the ego, the episode's outcome (``densesumo.episode``) and a
:class:`~densesumo.traffic.Traffic` — the background vehicles and the drivers layer.

Per step (0.2 s):
1. the ego moves (bicycle model, or SUMO itself for the rule-based ego);
2. drivers behind it in adjacent lanes decide whether to yield (``drivers.yielders``) and yielders get
   ``setSpeed(IDM with the ego as leader)``; the rest are released with ``setSpeed(-1)``;
3. stop-and-go desired speeds are ramped and applied with ``setMaxSpeed``; random lane changes are
   requested with ``changeLane``; the through lanes are refilled at their upstream end;
4. the ego is synced with ``moveToXY(keepRoute=2)`` (lane hint = the lane holding its centre) and
   ``setSpeed``; SUMO steps; the vehicles are read back with per-vehicle getters and those within
   ``context_radius_m`` of the ego form the frame.

A reset places the episode's scene (forced insertions: SUMO holds every car where it was put at once) and
its first frame is that scene at t = 0: the traffic's first move is the step with the ego's first action,
as in the authors' simulator. (Until issue 10 the first frame came after a SUMO step in which the
traffic moved with the ego held in place.)
"""

from __future__ import annotations

import math
from dataclasses import replace
from time import perf_counter

import numpy as np

from densesumo import geometry, kernels
from densesumo.config import EgoConfig, ScenarioConfig, SumoConfig, WorldModel, check_episode_scenario
from densesumo.ego import step_direct, step_jerk
from densesumo.episode import EpisodeTracker, road_failures, success_flags
from densesumo.fault import collision_class
from densesumo.net import SINGLE, RoadGeometry, SumoNames, load_geometry
from densesumo.scenario import Episode, sample_episode
from densesumo.sim import SumoSim, vtypes_xml
from densesumo.snapshot import EgoSnapshot, RoadSnapshot, Snapshot
from densesumo.state import Control, EgoState, Frame, Scene, Slots, lane_index
from densesumo.traffic import Courtesy, Traffic

__all__ = ["Courtesy", "Frame", "Traffic", "World", "min_distances", "vtypes_xml"]
EGO_MODES = ("external", "sumo")


class World:
    """One SUMO-backed episode at a time. Not thread-safe; one per process (libsumo)."""

    def __init__(self, scenario: ScenarioConfig | None = None, ego: EgoConfig | None = None,
                 sumo: SumoConfig | None = None, ego_mode: str = "external", *, shared_sim: SumoSim | None = None,
                 names: SumoNames = SINGLE) -> None:
        """``shared_sim``/``names``: one scenario slot of a simulation that runs several
        (:class:`~densesumo.batch.BatchWorld`) — the simulation is started once by its owner, episodes
        are begun and stepped in phases around its one ``simulationStep``; otherwise this world owns its
        simulation, starts it at its first episode and steps it itself. Either way, an episode begins by
        removing the last one's vehicles, never by reloading SUMO: each reload keeps ≈ 1.3 kB that SUMO
        never frees (+4.0 MB over 3,000 loads, closing and starting it again no better;
        ``python tools/mem_env.py --bare``), so a long run's memory would grow without bound."""
        if ego_mode not in EGO_MODES:
            raise ValueError(f"ego_mode={ego_mode!r}: must be one of {', '.join(EGO_MODES)}")
        self.cfg = scenario or ScenarioConfig()
        self.model: WorldModel = self.cfg.world_model
        """Fixed with this world: every geometry and SUMO setting below is read from it, not from an episode's
        scenario (which :meth:`reset` checks against it)."""
        self.ego_cfg = ego or EgoConfig()
        self.sumo_cfg = sumo or SumoConfig()
        self.ego_mode = ego_mode
        self.road: RoadGeometry = load_geometry(self.model.lanes, self.sumo_cfg.net_dir)
        self.shared = shared_sim is not None
        self.sim = shared_sim or SumoSim(vtypes_xml(self.model, self.ego_cfg, sumo_ego=ego_mode == "sumo"))
        self.names = names
        self._episodes = 0
        """Episodes begun (their vehicle ids get a fresh prefix each)."""
        self.traffic = Traffic(self.sim, self.cfg, self.road, self.sumo_cfg, names)
        self.tracker = EpisodeTracker(self.cfg)
        self._half_len = self.model.vehicle_length_m / 2.0
        self.timings: dict[str, float] | None = None
        """Set to ``{}`` to accumulate seconds per phase of :meth:`step` (tools/bench_env.py)."""
        self.frame: Frame | None = None
        self.episode: Episode | None = None

    # --- episode -----------------------------------------------------------------------------
    def reset(self, seed: int, scenario: ScenarioConfig | None = None) -> Frame:
        """Start the episode of ``seed``: everything about it follows from that integer.

        ``scenario`` replaces the configuration from this episode on (same lanes and IDM δ range). The
        first frame is the scene as placed, at t = 0, before anyone has moved (SUMO places forced
        insertions at once): a reset needs no SUMO step of its own, so a scenario slot of a shared
        simulation can start its next episode between two steps of the others. The previous episode's
        vehicles are removed first and the new episode's ids get a fresh prefix (``s<copy>e<n>.``).
        """
        if scenario is not None and scenario != self.cfg:
            check_episode_scenario(self.model, scenario)
            self.cfg = scenario
            self.tracker = EpisodeTracker(scenario)
        ep = sample_episode(seed, self.cfg, self.road)
        if not self.sim.running:  # (SUMO draws no random numbers here: its --seed changes nothing; batch.py)
            self.sim.start(self.road.path, 0, self.model.dt_s, self.sumo_cfg.extra_args)
            self.episode = None
        if self.episode is not None:  # leave nothing of the last episode in the simulation
            self.sim.remove_vehicles([*self.traffic.alive_ids(), self.names.ego])
        self._episodes += 1
        self.names = SumoNames(self.names.copy, prefix=f"s{self.names.copy.index}e{self._episodes}.")
        self.episode = ep
        self.traffic.reset(ep, self.cfg, self.names)
        self.ego = ep.ego
        front = ep.ego.front(self._half_len)
        names = self.names
        if self.ego_mode == "external":
            self.sim.add_ego("ego", names.route_approach, names.approach_lane(0), front[0], ep.ego.v, external=True,
                             vid=names.ego)
            self._sync_ego()
        else:
            self.sim.add_ego("ego_idm", names.route_through, names.approach_lane(0), front[0], ep.ego.v,
                             external=False, vid=names.ego)
            self._read_sumo_ego(jerk=0.0)
        self.step_count = 0
        frame = self._observe(self.traffic.observe(self.ego, arrivals=False))  # a fresh episode: nobody has left
        self.tracker.reset(frame.min_distance_m)
        return frame

    def step(self, control: tuple[float, float] = (0.0, 0.0), mode: Control | str = Control.JERK) -> Frame:
        """Advance 0.2 s. ``mode``: ``jerk`` (j, δ̇), ``direct`` (a, δ) or ``sumo`` (a SUMO-driven ego: the
        control is ignored)."""
        if self.shared:
            raise RuntimeError("a scenario slot of a shared simulation is stepped by its BatchWorld")
        self.begin_step(control, mode)
        self.sim_step()
        return self.finish_step()

    def sim_step(self) -> None:
        """SUMO's step between :meth:`begin_step` and :meth:`finish_step` (timed into ``timings``)."""
        timings = self.timings
        t1 = perf_counter() if timings is not None else 0.0
        self.sim.step()
        if timings is not None:
            timings["sumo_step"] = timings.get("sumo_step", 0.0) + perf_counter() - t1

    # --- the phases around SUMO's step (a shared simulation steps once for all its slots) ---------
    def begin_step(self, control: tuple[float, float] = (0.0, 0.0), mode: Control | str = Control.JERK) -> None:
        """Everything of :meth:`step` before SUMO's step: the ego moves, the drivers decide, the ego is synced."""
        self.move_ego(control, mode)
        self.drive_traffic()

    def move_ego(self, control: tuple[float, float] = (0.0, 0.0), mode: Control | str = Control.JERK) -> None:
        """The first part of :meth:`begin_step`: the ego's move (a BatchWorld then drives every slot's traffic
        at once)."""
        if self.frame is None or self.episode is None:
            raise RuntimeError("call reset(seed) before step()")
        if self.tracker.outcome is not None:
            raise RuntimeError(f"the episode has ended ({self.tracker.outcome}): reset before stepping")
        dt = self.model.dt_s
        if self.ego_mode == "external":
            if mode == Control.JERK:
                self.ego = step_jerk(self.ego, float(control[0]), float(control[1]), dt, self.ego_cfg)
            elif mode == Control.DIRECT:
                self.ego = step_direct(self.ego, float(control[0]), float(control[1]), dt, self.ego_cfg)
            else:
                raise ValueError(f"mode={mode!r}: an external ego takes 'jerk' or 'direct' control")
        self.step_count += 1

    def drive_traffic(self) -> None:
        """The second part of :meth:`begin_step`: the drivers layer's commands, then the ego's sync."""
        timings = self.timings
        t0 = perf_counter() if timings is not None else 0.0
        self.traffic.step(self.frame, self.ego, self.step_count, self.model.dt_s)
        self.sync_ego()
        if timings is not None:
            timings["drivers"] = timings.get("drivers", 0.0) + perf_counter() - t0

    def sync_ego(self) -> None:
        """Move the ego's SUMO vehicle to where the bicycle model has it (an external ego only)."""
        if self.ego_mode == "external":
            self._sync_ego()

    def finish_step(self, observed: tuple | None = None, min_distance_m: float | None = None) -> Frame:
        """Everything of :meth:`step` after SUMO's step: read, observe, decide the outcome. ``observed``,
        ``min_distance_m``: this slot's part of a BatchWorld's one read of all slots
        (``traffic.observe_slots``, taken after :meth:`read_ego`) and of :func:`min_distances`."""
        timings = self.timings
        t2 = perf_counter() if timings is not None else 0.0
        dt = self.model.dt_s
        if observed is None:
            self.read_ego()
        frame = self._observe(observed, min_distance_m)
        self.traffic.after_step(dt)
        if timings is not None:
            timings["read"] = timings.get("read", 0.0) + perf_counter() - t2
        in_target, aligned, strict_ok = success_flags(self.cfg, self.ego.y, self.ego.psi, frame.ego_lane, self.road)
        frame.outcome = self.tracker.update(
            in_target=in_target, aligned=aligned, min_distance_m=frame.min_distance_m, collision=frame.collision,
            deadend=frame.deadend, offroad=frame.offroad, jerk=self.ego.jerk, accel=self.ego.a,
            strict_ok=strict_ok, collision_class=self._collision_class(frame) if frame.collision else None,
        )
        return frame

    def read_ego(self) -> None:
        """After SUMO's step: a SUMO-driven ego's new state (an external ego is where the model put it)."""
        if self.ego_mode == "sumo":
            self._read_sumo_ego(jerk=None)

    def close(self) -> None:
        self.sim.close()

    # --- ego sync and reads ------------------------------------------------------------------
    def _sync_ego(self) -> None:
        ego = self.ego
        lane = min(max(self._lane_index(ego.y), 0), self.model.lanes - 1)
        xf, yf = ego.front(self._half_len)
        if lane == 0 and xf > self.road.approach_end_x:
            xf_hint = self.road.approach_end_x  # past the deadend: the episode ends this step
        else:
            xf_hint = xf
        edge, k = self.road.sumo_lane(lane, xf_hint)
        angle = (90.0 - math.degrees(ego.psi)) % 360.0
        names = self.names
        self.sim.move_ego(names.edge(edge), k, xf, yf + names.copy.y_offset_m, angle, ego.v, vid=names.ego)

    def _read_sumo_ego(self, jerk: float | None) -> None:
        xf, yf, angle, v, a = self.sim.ego_sumo_state(self.names.ego)
        yf -= self.names.copy.y_offset_m
        psi = math.radians(90.0 - angle)
        prev = self.ego
        j = (a - prev.a) / self.model.dt_s if jerk is None else jerk
        self.ego = replace(prev, x=xf - self._half_len * math.cos(psi), y=yf - self._half_len * math.sin(psi),
                           psi=psi, v=v, a=a, jerk=j, stalled=False)

    def _observe(self, observed: tuple | None = None, min_distance_m: float | None = None) -> Frame:
        idx, x, y, psi, v, lane, yielding = observed or self.traffic.observe(self.ego)
        ego = self.ego
        ego_lane = self._lane_index(ego.y)
        min_d = min_distances([ego], [(x, y, psi)], self.model)[0] if min_distance_m is None else min_distance_m
        deadend, offroad = road_failures(ego.x, ego.y, ego.psi, ego_lane, self.road, self._half_len)
        self.frame = Frame(
            step=self.step_count, time_s=self.step_count * self.model.dt_s, ego=ego, ego_lane=ego_lane,
            idx=idx, x=x, y=y, psi=psi, v=v, lane=lane, yielding=yielding,
            min_distance_m=min_d, collision=min_d <= 0.0, deadend=deadend, offroad=bool(offroad),
            outcome=None,
        )
        return self.frame

    def _collision_class(self, f: Frame) -> str:
        """Fault class of this step's collision, against the vehicle the ego touches (the nearest)."""
        e, m = self.ego, self.model
        d = geometry.circle_distance(e.x, e.y, e.psi, f.x, f.y, f.psi, m.vehicle_length_m, m.vehicle_width_m)
        j = int(np.argmin(d))
        return collision_class(e.x, e.y, e.psi, e.v, float(f.x[j]), float(f.y[j]), float(f.psi[j]), float(f.v[j]),
                               self.road.lane_center_y, self.road.lane_width_m, m.vehicle_length_m,
                               m.vehicle_width_m)

    def _lane_index(self, y: float) -> int:
        return lane_index(y, self.road.lane_center_y[0], self.road.lane_width_m)  # (Python floats: the same doubles)

    # --- the public picture (slow path: every vehicle, with getters) --------------------------
    def snapshot(self) -> Snapshot:
        """Every vehicle now, as :class:`~densesumo.snapshot.Snapshot` (read-only, SUMO-free)."""
        if self.frame is None:
            raise RuntimeError("call reset(seed) before snapshot()")
        ids, pos, v, angle = self.sim.read_all(self.names.prefix, self.names.ego)
        pos[:, 1] -= self.names.copy.y_offset_m
        t = self.traffic
        idx = t.indices(ids)
        lat_t, lat_psi, yielding = t.lateral(idx)
        psi_sumo = np.radians(90.0 - angle)
        y_lane = pos[:, 1] - self._half_len * np.sin(psi_sumo)
        n = len(ids)
        road, ego, m = self.road, self.ego, self.model
        target_y = road.target_y
        return Snapshot.make(
            self.frame.time_s, self.frame.step,
            EgoSnapshot(x=ego.x, y=ego.y, heading=ego.psi, speed=ego.v, lane=self._lane_index(ego.y),
                        lateral_offset=ego.y - target_y, length=m.vehicle_length_m, width=m.vehicle_width_m),
            RoadSnapshot(lane_centers=road.lane_center_y, lane_width=road.lane_width_m,
                         lane_end_x=road.deadend_x, target_lane=road.target_lane,
                         start_x=road.approach_start_x, end_x=road.exit_end_x),
            outcome=self.tracker.outcome,
            id=np.array(ids, dtype=str), x=pos[:, 0] - self._half_len * np.cos(psi_sumo),
            y=y_lane + lat_t, heading=psi_sumo + lat_psi, speed=v,
            lane=road.lane_of_y(y_lane), length=np.full(n, m.vehicle_length_m),
            width=np.full(n, m.vehicle_width_m), yielding=yielding,
            p_coop=t.drivers.p_coop[idx].copy(),
        )

    # --- the traffic's figures, as the env reports them --------------------------------------
    @property
    def courtesy(self):
        return self.traffic.courtesy

    @property
    def drivers(self):
        return self.traffic.drivers

    @property
    def lane_changes(self) -> int:
        return self.traffic.lane_changes

    @property
    def escapes(self) -> int:
        return self.traffic.escapes

    def driver_models(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """The true driver models of registry vehicles ``idx`` (``Traffic.driver_models``; privileged)."""
        return self.traffic.driver_models(idx)

    # --- diagnostics (slow paths, for tests and tools) ---------------------------------------
    def vehicle_ids(self, idx: np.ndarray) -> list[str]:
        return self.traffic.ids(idx)

    def read_all(self) -> dict[str, np.ndarray]:
        """Every background vehicle (centre x, y, speed, registry index), with per-vehicle getters."""
        ids, pos, v, angle = self.sim.read_all(self.names.prefix, self.names.ego)
        pos[:, 1] -= self.names.copy.y_offset_m
        psi = np.radians(90.0 - angle)
        idx = self.traffic.indices(ids)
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


def min_distances(egos: list[EgoState], cars: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                  model: WorldModel, scene: Scene | None = None) -> list[float]:
    """Smallest 3-circle distance from each ego to its scenario's cars (x, y, heading; inf if none), for
    several scenarios at once (``kernels.min_distances``; each ego's heading cosine and sine taken as
    alone). ``scene``: the same cars laid end to end."""
    if scene is None:
        sl = Slots([len(c[0]) for c in cars])
        x, y, psi = (sl.cat([c[j] for c in cars]) for j in range(3))
    else:
        sl, x, y, psi = scene.layout, scene.x, scene.y, scene.psi
    off = np.array(sl.off)
    ego_x, ego_y, cos, sin = np.array([(e.x, e.y, math.cos(e.psi), math.sin(e.psi)) for e in egos]).T
    radius, offset = geometry.circle_layout(model.vehicle_length_m, model.vehicle_width_m)
    return kernels.min_distances(off, x, y, psi, ego_x, ego_y, cos, sin, offset, radius).tolist()
