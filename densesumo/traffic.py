"""The background traffic of one episode: the vehicle registry and the drivers layer SUMO does not have.

:class:`Traffic` owns, for the SUMO simulation it is given, every background vehicle of the episode (its
registry index, SUMO id, driver model and the drivers layer's own state: lateral offset and heading, who
yields, the commanded desired speed) and does, each step (docs/benchmark.md, "Background drivers"):

- the authors' lateral PD for every car (SUMO keeps them on the lane centres);
- cooperation: who yields to the ego or to an intruding car (``drivers.yielders`` /
  ``drivers.intrusion_leaders``) gets ``setSpeed`` with IDM behind that leader, the rest are released;
- stop-and-go desired speeds, ramped and applied with ``setMaxSpeed``;
- the authors' lane changer, carried out by SUMO with ``changeLane`` (and the escape past the deadend);
- the refill of the through lanes at their upstream end.

:class:`~densesumo.world.World` drives it: ``reset(episode)``, then ``step(frame, ego, …)`` before each SUMO
step and ``observe(...)`` on what SUMO read back. Both are the one-scenario case of :func:`step_slots` and
:func:`observe_slots` (:func:`read_scene`), which a :class:`~densesumo.batch.BatchWorld` calls for all its slots
at once: one numpy pass per phase over the vehicles of every slot, each slot getting exactly what it would
get alone. The per-step draws come from each episode's own streams (the cooperation's, the lane changer's and
the lateral PD's), continued in ``densesumo.kernels`` from the episode's PCG64 generators: the same doubles in
the same order.
"""

from __future__ import annotations

import itertools

import numpy as np

from densesumo import drivers as drv
from densesumo import kernels
from densesumo.config import ScenarioConfig, SumoConfig
from densesumo.episode import HARD_BRAKE_MPS2
from densesumo.net import SINGLE, RoadGeometry, SumoNames
from densesumo.scenario import Drivers, Episode, delta_grid, sample_drivers
from densesumo.sim import SumoSim
from densesumo.state import EgoState, Frame, Scene, Slots, lane_index

_LC_THROUGH = 0b1000000000  # 512: no own lane changes; TraCI requests respect others' gaps
_LC_NONE = 0
_SPEED_MODE_BG = 27  # 31 without "regard max decel": yielders may brake harder than comfortable
_CHANGE_LANE_S = 2.0
_REFILL_EVERY = 5
"""Steps between refill checks: a lane admits at most one car per ~0.9 s (≥ 4.5 m spacing at ≤ 5 m/s)."""
_GENERATIONS = itertools.count()
_STREAMS = ("rng", "lane_change_rng", "lateral_rng")
"""The episode's run-time streams, rows of ``Traffic._streams_of``: cooperation (per car, then per pair), lane
changer (per car), lateral PD (per registry car)."""
_COOP, _LANE_CHANGE, _LATERAL = range(3)


class Courtesy:
    """How hard the background drivers braked while yielding to the ego (docs/benchmark.md, "Episode end and success
    rules" courtesy figures)."""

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
        self.model = cfg.world_model
        """Fixed with the traffic (``config.WorldModel``): lanes, vehicle size, δ grid, emergency deceleration."""
        self._half_len = self.model.vehicle_length_m / 2.0
        self._lane_y = np.asarray(road.lane_center_y)
        self._delta_values = delta_grid(self.model)
        self._read_angles = any(a.startswith(("--lanechange.duration", "--lateral-resolution"))
                                for a in sumo_cfg.extra_args)
        """Headings other than +x exist only with continuous lane changes or the sublane model."""
        self.frame: Frame | None = None
        self.ego: EgoState | None = None
        self._streams_of: tuple[np.ndarray, int] = (np.zeros((1, len(_STREAMS), 4), dtype=np.uint64), 0)
        """(array, row): the row of a (K, 3, 4) array of PCG64 states (``kernels.pcg64_state``) that holds this
        scenario's run-time streams (``_STREAMS``); a BatchWorld gives its slots the rows of one array."""
        self._models_cache: tuple | None = None
        self._read_cache: tuple | None = None
        self._joined: dict[str, tuple[list[np.ndarray], np.ndarray]] = {}
        """Kept by the first scenario of a group: per registry field, the views its scenarios were handed and the
        array they are views of (:func:`_joined`)."""
        self._group_key = self._settings()

    def _settings(self) -> tuple:
        """What scenarios passed to :func:`step_slots` in one group must share."""
        c = self.cfg
        return (self.model, c.coop_range_m, c.background_intrusion, c.lateral_kp, c.lateral_kd, c.lateral_bias_m,
                c.lateral_accel_max_mps2, c.stop_go_ramp_mps2, c.lane_change_rate_per_s, c.lane_change_gap_m,
                c.escape_past_deadend, c.ego_lane_changes, self.sumo_cfg.context_radius_m, self.road.lane_width_m)

    def reset(self, episode: Episode, cfg: ScenarioConfig | None = None, names: SumoNames | None = None) -> None:
        """Register and insert the episode's vehicles (SUMO has just been started, or, in a simulation shared
        with other scenarios, the previous episode's vehicles removed; ``names``: this episode's ids)."""
        if cfg is not None:
            self.cfg = cfg
            self._group_key = self._settings()
        if names is not None:
            self.names = names
        self.episode = ep = episode
        # the run-time streams drawn every step, continued in the kernels from the generators' states (exactly
        # the doubles the generators would give, in the same order)
        base, row = self._streams_of
        base[row] = [kernels.pcg64_state(getattr(ep, name)) for name in _STREAMS]
        self._n = 0
        self._generation = next(_GENERATIONS)
        """Changes with every registration (process-wide): concatenations of the registry's driver models
        are kept until it changes (``_live_generation``: also with every departure)."""
        self._ids: list[str] = []
        self._index: dict[str, int] = {}
        self._alive = np.zeros(0, dtype=bool)
        self._live: tuple[np.ndarray, list[str]] | None = None
        """(registry indices, SUMO ids) of the vehicles alive, kept until ``_alive`` changes."""
        self._yield = np.zeros(0, dtype=bool)
        self._ctrl = np.zeros(0, dtype=bool)
        self._vmax_cmd = np.zeros(0)
        self._lat_t = np.zeros(0)
        self._lat_psi = np.zeros(0)
        self._v_last = np.zeros(0)
        self._insert(self._register(ep.drivers), ep.x, ep.lane, ep.speed)
        self._v_last[:] = ep.speed
        self._next_spacing = self.model.vehicle_length_m + ep.refill_rng.uniform(*self.cfg.gap_range_m,
                                                                                  self.model.lanes)
        self.courtesy = Courtesy()
        self.lane_changes = 0
        self.escapes = 0

    def step(self, frame: Frame, ego: EgoState, step_count: int, dt: float) -> None:
        """The drivers layer's commands for the coming SUMO step (``frame``: the last one's read)."""
        step_slots([self], [frame], [ego], [step_count], dt)

    def observe(self, ego: EgoState, arrivals: bool = True):
        """Registry index, centre x, y, heading, speed, road lane and yielding flag of the vehicles near the
        ego (front bumper within ``context_radius_m`` of the ego's), read from SUMO with getters in registry
        order, with the drivers layer's lateral state added. Vehicles that left the network in the last
        SUMO step are dropped from the registry first (``arrivals=False``: not looked for, see
        :func:`read_scene`). (``observe_slots`` with one scenario.)"""
        return observe_slots([self], [ego], arrivals=arrivals)[0]

    def indices(self, ids: list[str]) -> np.ndarray:
        """Registry indices of SUMO vehicle ids."""
        return np.fromiter((self._index[i] for i in ids), dtype=np.int64, count=len(ids))

    def ids(self, idx: np.ndarray) -> list[str]:
        return [self._ids[i] for i in idx]

    def alive_ids(self) -> list[str]:
        """SUMO ids of the vehicles still in the simulation."""
        return list(self._live_ids()[1])

    def _live_ids(self) -> tuple[np.ndarray, list[str]]:
        """(registry indices, SUMO ids) of the vehicles still in the simulation (do not modify)."""
        if self._live is None:
            idx = np.flatnonzero(self._alive)
            self._live = idx, list(map(self._ids.__getitem__, idx.tolist()))
        return self._live

    def _gone(self, idx) -> None:
        """Registry vehicles ``idx`` left the simulation."""
        self._alive[idx] = self._yield[idx] = self._ctrl[idx] = False
        self._live = None
        self._live_generation = next(_GENERATIONS)

    def lateral(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lateral offset, heading offset, yielding) of registry vehicles ``idx``: what the drivers layer
        adds to SUMO's picture."""
        return self._lat_t[idx], self._lat_psi[idx], self._yield[idx].copy()

    def after_step(self, dt: float) -> None:
        self.courtesy.after(self._v_last, dt)

    def _lane_index(self, y: float) -> int:
        return lane_index(y, self.road.lane_center_y[0], self.road.lane_width_m)  # (Python floats: the same doubles)

    # --- registry ----------------------------------------------------------------------------
    def _register(self, new: Drivers) -> np.ndarray:
        start = self._n
        self.drivers = new if not self._n else self.drivers.concat(new)
        n_new = len(new)
        self._n = start + n_new
        idx = np.arange(start, start + n_new)
        self._ids.extend(self.names.vehicle(i) for i in idx)
        self._alive = np.concatenate([self._alive, np.ones(n_new, dtype=bool)])
        self._live = None
        self._yield = np.concatenate([self._yield, np.zeros(n_new, dtype=bool)])
        self._ctrl = np.concatenate([self._ctrl, np.zeros(n_new, dtype=bool)])
        self._vmax_cmd = np.concatenate([self._vmax_cmd, new.v_des.copy()])
        self._lat_t = np.concatenate([self._lat_t, new.lat_offset_m])
        self._lat_psi = np.concatenate([self._lat_psi, new.lat_heading_rad])
        self._v_last = np.concatenate([self._v_last, np.zeros(n_new)])
        self._generation = self._live_generation = next(_GENERATIONS)
        return idx

    def _insert(self, idx: np.ndarray, x_center: np.ndarray, lane: np.ndarray, speed: np.ndarray) -> None:
        d, road, names = self.drivers, self.road, self.names
        rows = zip(*(a.tolist() for a in (idx, x_center, lane, speed, d.delta_idx[idx], d.v_des[idx], d.accel[idx],
                                          d.decel[idx], d.min_gap_m[idx], d.headway_s[idx])), strict=True)
        for i, xc, k, v, delta_idx, v_des, accel, decel, min_gap, headway in rows:
            vid = self._ids[i]
            self._index[vid] = i
            front = xc + self._half_len
            if front <= road.approach_end_x or k == 0:
                lane_id, pos = names.approach_lane(k), min(front, road.approach_end_x)
            elif front >= road.exit_start_x:
                lane_id, pos = names.exit_lane(k - 1), front - road.exit_start_x
            else:  # on the short internal lane through the junction
                lane_id, pos = names.junction_lane(k - 1), front - road.approach_end_x
            through = k > 0
            self.sim.add_vehicle(
                vid, f"bg{delta_idx}", names.route_through if through else names.route_approach, lane_id, pos,
                v, max_speed=v_des, accel=accel, decel=decel, emergency_decel=self.model.emergency_decel_mps2,
                min_gap=min_gap, tau=headway, lc_mode=_LC_THROUGH if through else _LC_NONE, speed_mode=_SPEED_MODE_BG,
            )
            if not through:  # wait at the deadend rather than leave the network there
                self.sim.stop_at_lane_end(vid, names.copy.approach, 0, road.approach_end_x - 0.1)

    def _refill(self) -> None:
        """Keep the through lanes dense: add a vehicle behind each lane's last one at its spawn line."""
        ep, cfg = self.episode, self.cfg
        for k in range(1, self.model.lanes):
            rear = self.sim.rear_vehicle(self.names.approach_lane(k))
            spawn_x = ep.spawn_x[k]
            if rear is None:
                if cfg.refill_sees_junction:  # the car that has just left the approach still covers its end
                    ahead = (self.sim.rear_vehicle(self.names.junction_lane(k - 1))
                             or self.sim.rear_vehicle(self.names.exit_lane(k - 1)))
                    if ahead is not None and spawn_x > self._behind(ahead, k):
                        continue
                x_new, v_new = spawn_x, float(np.mean(cfg.initial_speed_mps))
            else:
                x_new, v_new = self._behind(rear, k), rear[2]
                if x_new < spawn_x:
                    continue
            idx = self._register(sample_drivers(ep.refill_rng, 1, cfg))
            self._insert(idx, np.array([x_new]), np.array([k]), np.array([v_new]))
            self._v_last[idx] = v_new
            self._next_spacing[k] = self.model.vehicle_length_m + ep.refill_rng.uniform(*cfg.gap_range_m)

    def _behind(self, car: tuple[str, float, float], k: int) -> float:
        """The centre x of the next refill car of lane ``k`` behind ``car`` (its id, front x, speed)."""
        return car[1] - self._half_len - self._next_spacing[k]

    def driver_models(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """The true driver models of registry vehicles ``idx`` (privileged: for bounds such as
        ``sgan-mpc:perfect`` and for tests, never for a policy under evaluation)."""
        d = self.drivers
        return {"p_coop": d.p_coop[idx], "percept_m": d.percept_m[idx], "v0": self._vmax_cmd[idx],
                "accel": d.accel[idx], "decel": d.decel[idx], "headway_s": d.headway_s[idx],
                "min_gap_m": d.min_gap_m[idx], "delta": self._delta_values[d.delta_idx[idx]]}


# --- the drivers layer, for one scenario or several at once ---------------------------------------
_DRIVER_FIELDS = ("p_coop", "percept_m", "delta_idx", "headway_s", "min_gap_m", "accel", "decel", "stop_go",
                  "v_des", "cycle_s", "stop_s", "phase_s")


class _Registries:
    """The registries of K scenarios end to end (driver models cached until one of them registers cars)."""

    def __init__(self, ts: list[Traffic]) -> None:
        self.ts = ts
        key = tuple(t._generation for t in ts)
        hit = ts[0]._models_cache  # kept by the first scenario of the group
        if hit is None or hit[0] != key:
            slots = Slots([t._n for t in ts])
            models = {f: slots.cat([getattr(t.drivers, f) for t in ts]) for f in _DRIVER_FIELDS}
            models["delta"] = slots.cat([t._delta_values[t.drivers.delta_idx] for t in ts])
            hit = ts[0]._models_cache = (key, slots, models)
        self.slots, self.d = hit[1], hit[2]
        base = ts[0]._streams_of[0]
        self._gathered = not (base.shape[0] == len(ts) and all(
            t._streams_of[0] is base and t._streams_of[1] == i for i, t in enumerate(ts)))
        self.states = np.stack([t._streams_of[0][t._streams_of[1]] for t in ts]) if self._gathered else base
        """The scenarios' stream states, (K, 3, 4): their BatchWorld's own array when they are its slots in
        order, else gathered (and written back by :meth:`done`)."""
        self.alive = _joined(ts, self.slots, "_alive")
        self.ctrl = _joined(ts, self.slots, "_ctrl")
        self.vmax = _joined(ts, self.slots, "_vmax_cmd")

    def see(self, sc: Scene) -> None:
        """The scenes of this step (``sc``: their cars laid end to end) and what every phase takes from them:
        each car's position in the end-to-end registries (``g``), the scenes' layout as an array (``off``) and
        each scenario's ego (x, y, v, ψ)."""
        self.sc = sc
        self.g = sc.idx + sc.layout.starts(self.slots)
        self.off = np.asarray(sc.layout.off)
        self.ego = np.array([(t.ego.x, t.ego.y, t.ego.v, t.ego.psi) for t in self.ts])

    def done(self) -> None:
        """The step's draws are made: gathered stream states go back to their scenarios."""
        if self._gathered:
            for t, st in zip(self.ts, self.states, strict=True):
                base, row = t._streams_of
                base[row] = st

    def ids(self, g: np.ndarray) -> list[str]:
        """SUMO ids of registry positions ``g`` (of the end-to-end registries)."""
        ts = self.ts
        slot = self.slots.of[g]
        local = g - self.slots.off[slot]
        return [ts[s]._ids[i] for s, i in zip(slot.tolist(), local.tolist(), strict=True)]


def _kept(ts: list[Traffic], name: str) -> np.ndarray | None:
    """The array that the scenarios' registry arrays ``name`` are all views of, in order, if they still are
    (handed out by the last :func:`_joined` or :func:`_spread`; a registration or a reset replaces them)."""
    hit = ts[0]._joined.get(name)
    if hit is not None and len(hit[0]) == len(ts) and all(getattr(t, name) is view
                                                          for t, view in zip(ts, hit[0], strict=True)):
        return hit[1]
    return None


def _joined(ts: list[Traffic], slots: Slots, name: str) -> np.ndarray:
    """The scenarios' registry arrays ``name`` laid end to end (``slots``: their registries' layout): the kept
    array they are views of, else joined anew and each scenario handed its view of it — so that writes into
    the joined array are writes into theirs."""
    kept = _kept(ts, name)
    return kept if kept is not None else _spread(ts, slots, name, slots.cat([getattr(t, name) for t in ts]))


def _spread(ts: list[Traffic], slots: Slots, name: str, a: np.ndarray) -> np.ndarray:
    """Make ``a`` (registries laid end to end) the scenarios' registry arrays ``name``: copied into the kept
    array they are views of, else split into views of ``a``. Returns the array they are views of now."""
    kept = _kept(ts, name)
    if kept is not None and kept.shape == a.shape and kept.dtype == a.dtype:
        kept[:] = a
        return kept
    views = slots.split(a)
    for t, view in zip(ts, views, strict=True):
        setattr(t, name, view)
    ts[0]._joined[name] = (views, a)
    return a


def observe_slots(ts: list[Traffic], egos: list[EgoState], arrivals: bool = True) -> list[tuple]:
    """:meth:`Traffic.observe` of each scenario ``ts[i]`` around its ego ``egos[i]``, with one read of all
    their vehicles (they share one SUMO simulation) and one numpy pass over them; each result is exactly
    what it would be alone (elementwise operations, each scenario's own offsets)."""
    return read_scene(ts, egos, arrivals).parts()


def read_scene(ts: list[Traffic], egos: list[EgoState], arrivals: bool = True) -> Scene:
    """:func:`observe_slots`, its results laid end to end (a :class:`~densesumo.state.Scene`). ``arrivals=False``:
    the vehicles that left in SUMO's last step are not looked for (the first read of an episode: none of its
    cars can have, and the list holds the vehicles of the episodes a shared simulation has just ended)."""
    t0 = ts[0]
    sim = t0.sim
    arrived = sim.arrived() if arrivals else ()
    if arrived:
        by_prefix = {t.names.prefix: t for t in ts}  # an id is its episode's prefix (up to the '.') + name
        for vid in arrived:
            t = by_prefix.get(vid[:vid.find(".") + 1])
            i = None if t is None else t._index.get(vid)
            if i is not None:
                t._gone(i)
    lay = _ReadLayout.of(ts)
    rs, reg = lay.read, lay.registries
    pos, v, angle = sim.read_vehicles(lay.ids, angles=t0._read_angles)
    per_slot = np.array([(t.names.copy.y_offset_m, t._half_len, *e.front(t._half_len))
                         for t, e in zip(ts, egos, strict=True)])
    near, x, y_lane, lane, psi_sumo = _near_cars(pos, angle, rs.of, per_slot, t0)
    local = lay.local[near]  # registry index within its scenario
    g = local + lay.reg_start[near]  # and in the registries laid end to end
    ns = Slots(np.bincount(rs.of[near], minlength=rs.k).tolist())
    v = v[near]
    psi = _joined(ts, reg, "_lat_psi")[g]
    psi = psi if psi_sumo is None else psi_sumo + psi
    y = y_lane + _joined(ts, reg, "_lat_t")[g]
    yielding = _joined(ts, reg, "_yield")[g]
    _joined(ts, reg, "_v_last")[g] = v  # (into every scenario's own array: they are views of the joined one)
    return Scene(ns, local, x, y, psi, v, lane, yielding)


def _near_cars(pos: np.ndarray, angle: np.ndarray | None, slot: np.ndarray, per_slot: np.ndarray,
               t: Traffic) -> tuple[np.ndarray, ...]:
    """The read cars near their ego (``kernels.near_cars``: front bumpers ``pos`` in SUMO's frame, each car's
    scenario ``slot``, ``per_slot`` its y offset, half length and ego front bumper): (their indices, centre
    x, the lane's y — SUMO's lateral position; the drivers layer's offset comes on top —, road lane, and
    SUMO's heading, or None where every car heads along +x)."""
    road = t.road
    near, x, y_lane, lane = kernels.near_cars(pos, slot, per_slot, t.sumo_cfg.context_radius_m,
                                              road.lane_center_y[0], road.lane_width_m)
    if angle is None or np.all(angle[near] == 90.0):  # the usual case without the sublane model
        return near, x, y_lane, lane, None
    # turning cars (continuous lane changes or the sublane model): the centre is behind the front bumper along
    # the heading (``angle``: SUMO's degrees)
    psi_sumo = np.radians(90.0 - angle[near])
    half = per_slot[slot[near], 1]
    x = pos[near, 0] - half * np.cos(psi_sumo)
    y_lane = (pos[near, 1] - per_slot[slot[near], 0]) - half * np.sin(psi_sumo)
    return near, x, y_lane, road.lane_of_y(y_lane), psi_sumo


class _ReadLayout:
    """What the read of several scenarios' vehicles needs that changes only when a car enters or leaves one
    of them: the ids in reading order and each one's scenario, registry index and offsets (kept by the
    first scenario until a registry changes)."""

    def __init__(self, ts: list[Traffic]) -> None:
        live = [t._live_ids() for t in ts]
        self.ids = list(itertools.chain.from_iterable(ids for _, ids in live))
        self.read = Slots([len(a) for a, _ in live])
        self.registries = Slots([t._n for t in ts])
        self.local = np.concatenate([a for a, _ in live])
        self.reg_start = self.registries.off[self.read.of]

    @classmethod
    def of(cls, ts: list[Traffic]) -> _ReadLayout:
        key = tuple(t._live_generation for t in ts)
        hit = ts[0]._read_cache
        if hit is None or hit[0] != key:
            hit = ts[0]._read_cache = (key, cls(ts))
        return hit[1]


def step_slots(ts: list[Traffic], frames: list[Frame], egos: list[EgoState], step_counts: list[int],
               dt: float, scene: Scene | None = None) -> None:
    """The drivers layer's commands for the coming SUMO step of each scenario ``ts[i]`` (its last read
    ``frames[i]``, its ego ``egos[i]``), in one numpy pass per phase over all their vehicles.

    Every scenario's commands are exactly those it would get alone: every operation is elementwise or
    grouped by scenario, each scenario draws from its own streams in its own order, and the ego's
    trigonometry is done per scenario as alone. Scenarios whose settings differ are passed in groups.
    ``scene``: the frames' vehicles laid end to end, if the caller holds them (``Scene.joined``).
    """
    groups: dict[tuple, list[int]] = {}
    for i, t in enumerate(ts):
        groups.setdefault(t._group_key, []).append(i)
    for members in groups.values():
        g_ts = [ts[i] for i in members]
        for t, i in zip(g_ts, members, strict=True):
            t.frame, t.ego = frames[i], egos[i]
        reg = _Registries(g_ts)
        reg.see(Scene.joined(scene, [frames[i] for i in members]))
        _lateral(reg, dt)
        _cooperate(reg, dt)
        _stop_and_go(reg, [step_counts[i] * dt for i in members], dt)
        cfg = g_ts[0].cfg
        if g_ts[0].model.lanes > 2 or cfg.escape_past_deadend or cfg.ego_lane_changes:  # on 2 lanes only lane 0 ↔ 1
            _random_lane_changes(reg, dt)
        reg.done()
        for t, i in zip(g_ts, members, strict=True):
            if t.cfg.refill and step_counts[i] % _REFILL_EVERY == 0:
                t._refill()


def _lateral(reg: _Registries, dt: float) -> None:
    """The authors' lateral PD for every background car (SUMO keeps them on the lane centres)."""
    ts, sl = reg.ts, reg.slots
    cfg = ts[0].cfg
    u = kernels.uniforms(reg.states, _LATERAL, np.asarray(sl.off))
    lat_t, lat_psi = drv.lateral_step(
        _joined(ts, sl, "_lat_t"), _joined(ts, sl, "_lat_psi"), _joined(ts, sl, "_v_last"), u, dt,
        cfg.lateral_kp, cfg.lateral_kd, cfg.lateral_bias_m, cfg.lateral_accel_max_mps2,
    )
    _spread(ts, sl, "_lat_t", lat_t)
    _spread(ts, sl, "_lat_psi", lat_psi)


def _cooperate(reg: _Registries, dt: float) -> None:
    """Decide and command who yields this step: to the ego (``Traffic._yield``) or to an intruding car.

    A driver whose leader is the ego or an intruding car of an adjacent lane (the authors' leader
    selection, ``drivers.yielders`` / ``drivers.intrusion_leaders``) gets ``setSpeed`` with IDM behind
    that leader; SUMO still bounds it by its own safe speed. The others are released.
    """
    ts, d = reg.ts, reg.d
    t0 = ts[0]
    cfg, model, road, sim = t0.cfg, t0.model, t0.road, t0.sim
    length, width = model.vehicle_length_m, model.vehicle_width_m
    frames = [t.frame for t in ts]
    sc, g, off, ego = reg.sc, reg.g, reg.off, reg.ego
    fs = sc.layout
    n = fs.bounds[-1]
    now = np.zeros(len(reg.alive), dtype=bool)
    ctrl = np.zeros(len(reg.alive), dtype=bool)
    if n:
        x, y, psi, v, lane = sc.x, sc.y, sc.psi, sc.v, sc.lane
        alive = reg.alive[g]
        # each scenario's draws from its own stream, in its own order: p_c per car, then per pair (drawn where
        # a car intrudes, else jumped over: ``kernels.pair_draws``)
        reach = drv.reach_constants(length, width)
        to_ego, gap, intruded = kernels.yielders(
            off, g, x, y, psi, lane, t0._lane_y, d["p_coop"], d["percept_m"], kernels.uniforms(reg.states, _COOP, off),
            ego, road.lane_width_m, length, width, cfg.coop_range_m, *reach)
        to_other = other = None
        if cfg.background_intrusion:
            u, u_off, drawn = kernels.pair_draws(reg.states, _COOP, off, intruded)
            if drawn.any():
                other, d_other = kernels.intrusion_leaders(
                    off, drawn, u, u_off, x, y, psi, lane, t0._lane_y, d["p_coop"][g], d["percept_m"][g],
                    road.lane_width_m, length, width, cfg.coop_range_m, *reach)
                to_other = (other >= 0) & (d_other < gap)
                to_ego &= ~to_other
                gap = np.where(to_other, d_other, gap)
        to_ego &= alive
        follow = to_ego if to_other is None else (to_ego | to_other) & alive
        if follow.any():
            yg = g[follow]
            vf = v[follow]
            v_lead = ego[fs.of[follow], 2]
            if to_other is not None:
                v_lead = np.where(to_other[follow], v[np.maximum(other[follow], 0)], v_lead)
            # headway = body distance to the leader, as the authors' leader selection measures it
            acc = drv.idm_accel(vf, reg.vmax[yg], gap[follow], v_lead, d["delta"][yg], d["headway_s"][yg],
                                d["min_gap_m"][yg], d["accel"][yg], d["decel"][yg])
            acc = np.minimum(np.maximum(acc, -model.emergency_decel_mps2), d["accel"][yg])
            sim.set_speeds(reg.ids(yg), np.maximum(vf + acc * dt, 0.0).tolist())
            ctrl[yg] = True
            now[g[to_ego]] = True
            if to_ego.any():
                for i in fs.having(to_ego):
                    part = slice(fs.off[i], fs.off[i + 1])
                    te = to_ego[part]
                    local = frames[i].idx[te]
                    ts[i].courtesy.before(local, v[part][te], ts[i].drivers.decel[local])
    released = np.flatnonzero(reg.ctrl & ~ctrl & reg.alive)
    if len(released):
        sim.release_speeds(reg.ids(released))
    _spread(ts, reg.slots, "_yield", now)
    reg.ctrl = _spread(ts, reg.slots, "_ctrl", ctrl)


def _stop_and_go(reg: _Registries, t_s: list[float], dt: float) -> None:
    d = reg.d
    sg = np.flatnonzero(d["stop_go"] & reg.alive)
    if not len(sg):
        return
    t = reg.slots.per_element(t_s)
    t = t[sg]
    target = drv.desired_speed(t, d["v_des"][sg], d["stop_go"][sg], d["cycle_s"][sg], d["stop_s"][sg], d["phase_s"][sg])
    old = reg.vmax[sg]
    new = drv.ramp(old, target, reg.ts[0].cfg.stop_go_ramp_mps2 * dt)
    changed = np.abs(new - old) > 1e-12
    if changed.any():
        ch = sg[changed]
        reg.vmax[ch] = new[changed]  # (into every scenario's own array: reg.vmax is what they are views of)
        reg.ts[0].sim.set_max_speeds(reg.ids(ch), new[changed].tolist())


def _random_lane_changes(reg: _Registries, dt: float) -> None:
    """The authors' lane changer (docs/benchmark.md, "Background drivers"), carried out by SUMO.

    Between the through lanes; and, for a target-lane car wholly past the lane end, to the right:
    the authors' deadend was a parked car in a lane that went on, so the lane beyond it stayed empty
    and their target-lane traffic could leave into it (their blocker being the rear car it must
    clear by the acceptance gap). Our lane ends, so such a car leaves the simulation instead
    (``escapes``): for the traffic left in the target lane, the same thing.
    """
    ts = reg.ts
    t0 = ts[0]
    cfg, model, road, sim = t0.cfg, t0.model, t0.road, t0.sim
    half = t0._half_len
    frames = [t.frame for t in ts]
    sc, g, off = reg.sc, reg.g, reg.off
    fs = sc.layout
    n = fs.bounds[-1]
    if not n:
        return
    x = sc.x
    u = kernels.uniforms(reg.states, _LANE_CHANGE, off)
    # only cars whose side-lane neighbours are surely in the frame (context radius) may change; the ego and
    # the authors' blocker (stopped, just past the lane end) of each scenario are there to be seen
    inner_m = t0.sumo_cfg.context_radius_m - 2.0 * cfg.lane_change_gap_m
    target = kernels.scene_lane_changes(
        off, g, x, sc.lane, sc.v, reg.alive, reg.ctrl, reg.vmax, u, cfg.lane_change_rate_per_s * dt, reg.ego[:, 0],
        np.array([f.ego_lane for f in frames]), reg.ego[:, 2], inner_m, cfg.escape_past_deadend, road.target_lane,
        half, road.deadend_x, model.lanes - 1, cfg.lane_change_gap_m, model.vehicle_length_m, cfg.ego_lane_changes)
    leave = target == 0
    if leave.any():
        gone = g[leave]
        sim.remove_vehicles(reg.ids(gone))
        for i in fs.having(leave):
            t = ts[i]
            local = frames[i].idx[leave[fs.off[i]:fs.off[i + 1]]]
            t._gone(local)
            t.escapes += len(local)
    pick = target >= 1
    if not pick.any():
        return
    on_exit = x[pick] + half > road.approach_end_x
    sumo_idx = np.where(on_exit, target[pick] - 1, target[pick])
    sim.change_lanes(reg.ids(g[pick]), sumo_idx.tolist(), _CHANGE_LANE_S)
    for i in fs.having(pick):
        ts[i].lane_changes += int(pick[fs.off[i]:fs.off[i + 1]].sum())
