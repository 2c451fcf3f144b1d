"""The only module that talks to SUMO (libsumo). Everything above it sees numpy arrays and strings.

libsumo holds one simulation per process (SUMO issues #7694, #11804): starting a second one silently
restarts the first. :class:`SumoSim` therefore refuses to start while another instance in the same
process is running, with an error that says what to do instead.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from itertools import chain

import libsumo as traci
import numpy as np
from libsumo import _libsumo as _lib

from densesumo.config import EgoConfig, ScenarioConfig
from densesumo.scenario import delta_grid

TraCIException = traci.TraCIException
EGO_ID = "ego"

_running: SumoSim | None = None


class SumoError(RuntimeError):
    """SUMO could not do what was asked; the message says what and why."""


def sumo_version() -> str:
    import sumolib

    return str(getattr(sumolib, "__version__", "")) or traci.__name__


def base_options(dt_s: float) -> list[str]:
    """SUMO options of the benchmark (docs/benchmark.md, "Background drivers").

    ``--step-method.ballistic``: a car moves by the mean of its old and new speed × dt, as the authors' point
    masses (x += v·dt + ½a·dt²); SUMO's default Euler update moves it by its new speed × dt, so a car that
    brakes to a stop within a step does not move in it, where the authors' covers v·dt/2. Benchmark
    version 3; measured: the dense-start ceiling 6.2 % → 5.1 % on 1,300 seeds (authors 5.0 %).
    """
    return [
        "--step-length", f"{dt_s}",
        "--step-method.ballistic", "true",
        "--time-to-teleport", "-1",
        "--collision.action", "warn",
        "--collision.mingap-factor", "0",
        "--collision.check-junctions", "true",
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
    ]


class SumoSim:
    """One libsumo simulation, restarted per episode with ``load`` (same process, new seed)."""

    def __init__(self, additional_xml: str) -> None:
        self._additional = additional_xml
        self._started = False

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self, net_file: str, seed: int, dt_s: float, extra_args: Sequence[str] = ()) -> None:
        """(Re)start the simulation on ``net_file`` with SUMO ``--seed seed``."""
        global _running
        if _running is not None and _running is not self:
            raise SumoError(
                "libsumo runs one simulation per process and another densesumo environment in this "
                "process is still running: close() it first, or run each env in its own process "
                "(gymnasium AsyncVectorEnv / stable-baselines3 SubprocVecEnv)."
            )
        # SUMO reads the vTypes only while it loads: the file lives just that long, so nothing is left
        # behind even when the process is killed
        tmp = tempfile.mkdtemp(prefix="densesumo_")
        types = os.path.join(tmp, "types.add.xml")
        with open(types, "w") as f:
            f.write(self._additional)
        args = ["-n", net_file, "-a", types, "--seed", str(int(seed)), *base_options(dt_s), *extra_args]
        try:
            if self._started:
                traci.load(args)
            else:
                traci.start(["sumo", *args])
        except TraCIException as exc:
            self._started = False
            _running = None
            raise SumoError(f"SUMO failed to start with {args}: {exc}") from exc
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        self._started = True
        _running = self
        traci.route.add("r_through", ["approach", "exit"])
        traci.route.add("r_approach", ["approach"])

    def add_routes(self, names) -> None:
        """The two routes of a road copy other than copy 0 (``densesumo.net.SumoNames``)."""
        traci.route.add(names.route_through, [names.copy.approach, names.copy.exit])
        traci.route.add(names.route_approach, [names.copy.approach])

    def close(self) -> None:
        global _running
        if self._started:
            try:
                traci.close()
            except Exception:  # already closed by SUMO itself (e.g. at interpreter exit)
                pass
            self._started = False
        if _running is self:
            _running = None

    @property
    def running(self) -> bool:
        return self._started

    # --- vehicles ----------------------------------------------------------------------------
    def add_vehicle(self, vid: str, type_id: str, route: str, lane_id: str, pos_m: float, speed: float,
                    *, max_speed: float, accel: float, decel: float, emergency_decel: float,
                    min_gap: float, tau: float, lc_mode: int, speed_mode: int) -> None:
        """Insert a background vehicle with its front bumper at ``pos_m`` on ``lane_id``, forced."""
        # the SWIG functions themselves (a reset adds every car: libsumo's wrappers would cost a third more)
        _lib.vehicle_add(vid, route, typeID=type_id, departSpeed=f"{speed:.6f}")
        # add + moveTo forces insertion even at gaps SUMO would deem unsafe (dense start, docs/benchmark.md,
        # "Background drivers")
        _lib.vehicle_moveTo(vid, lane_id, pos_m)
        _lib.vehicle_setMaxSpeed(vid, max_speed)
        _lib.vehicle_setAccel(vid, accel)
        _lib.vehicle_setDecel(vid, decel)
        _lib.vehicle_setEmergencyDecel(vid, emergency_decel)
        _lib.vehicle_setMinGap(vid, min_gap)
        _lib.vehicle_setTau(vid, tau)
        _lib.vehicle_setLaneChangeMode(vid, lc_mode)
        _lib.vehicle_setSpeedMode(vid, speed_mode)

    def stop_at_lane_end(self, vid: str, edge: str, lane_index: int, pos_m: float) -> None:
        """Make a vehicle wait at the end of a dead-end lane instead of leaving the network there."""
        _lib.vehicle_setStop(vid, edge, pos=pos_m, laneIndex=lane_index, duration=1e6)

    def add_ego(self, type_id: str, route: str, lane_id: str, pos_m: float, speed: float,
                *, external: bool, vid: str = EGO_ID) -> None:
        """Insert the ego; ``external`` = driven by our bicycle model (speed and lane-change mode 0)."""
        traci.vehicle.add(vid, route, typeID=type_id, departSpeed=f"{speed:.6f}")
        traci.vehicle.moveTo(vid, lane_id, pos_m)
        if external:
            # mode 31 would apply SUMO's accel limits to the reported speed (notes §1)
            traci.vehicle.setSpeedMode(vid, 0)
            traci.vehicle.setLaneChangeMode(vid, 0)

    def move_ego(self, edge: str, lane_index: int, x_front: float, y_front: float, angle_deg: float,
                 speed: float, vid: str = EGO_ID) -> None:
        """Place the ego's front bumper; the edge/lane hint decides which SUMO lane holds it."""
        _lib.vehicle_moveToXY(vid, edge, lane_index, x_front, y_front, angle_deg, keepRoute=2)
        _lib.vehicle_setSpeed(vid, speed)

    def ego_sumo_state(self, vid: str = EGO_ID) -> tuple[float, float, float, float, float]:
        """(x_front, y_front, angle_deg, speed, accel) of a SUMO-driven ego."""
        x, y = traci.vehicle.getPosition(vid)
        return (x, y, traci.vehicle.getAngle(vid), traci.vehicle.getSpeed(vid), traci.vehicle.getAcceleration(vid))

    def set_speeds(self, ids: Iterable[str], speeds: Iterable[float]) -> None:
        set_speed = _lib.vehicle_setSpeed
        for vid, s in zip(ids, speeds, strict=True):
            set_speed(vid, s)

    def release_speeds(self, ids: Iterable[str]) -> None:
        set_speed = _lib.vehicle_setSpeed
        for vid in ids:
            set_speed(vid, -1.0)

    def set_max_speeds(self, ids: Iterable[str], speeds: Iterable[float]) -> None:
        set_max = _lib.vehicle_setMaxSpeed
        for vid, s in zip(ids, speeds, strict=True):
            set_max(vid, s)

    def change_lanes(self, ids: Iterable[str], lane_indices: Iterable[int], duration_s: float) -> None:
        change = _lib.vehicle_changeLane
        for vid, k in zip(ids, lane_indices, strict=True):
            change(vid, int(k), duration_s)

    def remove_vehicles(self, ids: Iterable[str]) -> None:
        remove = _lib.vehicle_remove  # the SWIG function: a reset in a shared simulation removes ~60 cars
        for vid in ids:
            remove(vid)

    def rear_vehicle(self, lane_id: str) -> tuple[str, float, float] | None:
        """(id, front-bumper x, speed) of the rear-most vehicle on ``lane_id``, or None."""
        ids = _lib.lane_getLastStepVehicleIDs(lane_id)  # (the SWIG functions: each refill of each lane calls them)
        if not ids:
            return None
        vid = ids[0]
        return vid, _lib.vehicle_getPosition(vid)[0], _lib.vehicle_getSpeed(vid)

    # --- stepping and reading ----------------------------------------------------------------
    def step(self) -> None:
        traci.simulationStep()

    def read_vehicles(self, ids: Sequence[str],
                      angles: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Front-bumper positions (n, 2), speeds (n,) and SUMO angles in degrees (n,) of ``ids``, in that order.

        ``angles=False``: the angles are not read and come back as None — every car heads along +x (90°):
        what SUMO reports on these straight roads whenever lane changes are instantaneous (no
        ``--lanechange.duration``, no sublane model; measured: 236,490 of 236,490 reads).

        Per-vehicle getters in a fixed order: the cheapest full read measured (``docs/performance.md``), cheaper
        than a context subscription, which SUMO pays twice — inside ``simulationStep`` (1.2–1.3× slower
        with it on) and again converting its result dicts.
        """
        n = len(ids)
        if n == 0:
            return np.empty((0, 2)), np.empty(0), np.empty(0) if angles else None
        # the SWIG functions themselves: libsumo's Python wrappers around them cost as much again
        get_pos, get_speed, get_angle = _lib.vehicle_getPosition, _lib.vehicle_getSpeed, _lib.vehicle_getAngle
        # (x, y) tuples flattened straight into the array: a third cheaper than np.array of the tuples
        pos = np.fromiter(chain.from_iterable(map(get_pos, ids)), dtype=np.float64, count=2 * n).reshape(n, 2)
        speed = np.fromiter(map(get_speed, ids), dtype=np.float64, count=n)
        if not angles:
            return pos, speed, None
        angle = np.fromiter(map(get_angle, ids), dtype=np.float64, count=n)
        return pos, speed, angle

    def read_all(self, prefix: str = "", ego: str = EGO_ID) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
        """Every vehicle whose id starts with ``prefix``, but the ego, with getters (slow; for the snapshot,
        tests and diagnostics)."""
        ids = [v for v in traci.vehicle.getIDList() if v != ego and v.startswith(prefix)]
        pos = np.array([traci.vehicle.getPosition(v) for v in ids], dtype=np.float64).reshape(-1, 2)
        speed = np.array([traci.vehicle.getSpeed(v) for v in ids], dtype=np.float64)
        angle = np.array([traci.vehicle.getAngle(v) for v in ids], dtype=np.float64)
        return ids, pos, speed, angle

    def accelerations(self, ids: Sequence[str]) -> np.ndarray:
        return np.array([traci.vehicle.getAcceleration(v) for v in ids], dtype=np.float64)

    def arrived(self) -> tuple[str, ...]:
        return traci.simulation.getArrivedIDList()

    def collisions(self) -> list[tuple[str, str]]:
        return [(c.collider, c.victim) for c in traci.simulation.getCollisions()]

    def teleports(self) -> int:
        return traci.simulation.getStartingTeleportNumber()

    def time_s(self) -> float:
        return traci.simulation.getTime()

    def lane_of(self, vid: str) -> str:
        return traci.vehicle.getLaneID(vid)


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
