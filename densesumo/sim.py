"""The only module that talks to SUMO. Everything above it sees numpy arrays and strings.

A simulation runs in libsumo (SUMO linked into this process: no sockets, the fast path). libsumo holds one
simulation per process (SUMO issues #7694, #11804: starting a second one silently restarts the first), so a
second :class:`SumoSim` that starts while another in the same process runs gets its own SUMO subprocess,
driven over TraCI — the same SUMO and the same calls, hence the same episodes, only slower (every call a
socket round trip). That lets an evaluation env live beside a training env, and gymnasium's ``check_env``
(which makes a second env) pass. The TraCI connection is a fallback, never the hot path of a vector env.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from itertools import chain
from types import SimpleNamespace

import libsumo
import numpy as np
import traci
from libsumo import _libsumo as _lib

from densesumo.config import EgoConfig, WorldModel
from densesumo.scenario import delta_grid

EGO_ID = "ego"

_running: SumoSim | None = None
"""The instance holding this process's libsumo simulation, if any."""

_CALLS = ("vehicle_add", "vehicle_moveTo", "vehicle_moveToXY", "vehicle_setMaxSpeed", "vehicle_setAccel",
          "vehicle_setDecel", "vehicle_setEmergencyDecel", "vehicle_setMinGap", "vehicle_setTau",
          "vehicle_setLaneChangeMode", "vehicle_setSpeedMode", "vehicle_setStop", "vehicle_setSpeed",
          "vehicle_changeLane", "vehicle_remove", "vehicle_getPosition", "vehicle_getSpeed", "vehicle_getAngle",
          "lane_getLastStepVehicleIDs")
"""The per-vehicle calls of the hot path, taken from libsumo's SWIG layer (its Python wrappers cost as much
again) or from a TraCI connection's domains."""


def _libsumo_calls() -> SimpleNamespace:
    return SimpleNamespace(**{name: getattr(_lib, name) for name in _CALLS})


def _traci_calls(conn) -> SimpleNamespace:
    calls = {}
    for name in _CALLS:
        domain, method = name.split("_", 1)
        calls[name] = getattr(getattr(conn, domain), method)
    return SimpleNamespace(**calls)


def _sumo_binary() -> str:
    """The ``sumo`` binary of the eclipse-sumo wheel (or SUMO_HOME), for a TraCI connection."""
    import sumolib

    return sumolib.checkBinary("sumo")


class SumoError(RuntimeError):
    """SUMO could not do what was asked; the message says what and why."""


SUMO_FAILURES = (libsumo.TraCIException, libsumo.FatalTraCIError, traci.TraCIException, traci.FatalTraCIError,
                 SumoError)
"""What a SUMO that fails raises to its caller (libsumo's or TraCI's errors, or ours)."""


def libsumo_in_use() -> bool:
    """Whether a simulation of this process holds libsumo (another one would run over TraCI: :class:`SumoSim`)."""
    return _running is not None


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
    """One SUMO simulation: in libsumo, or over TraCI when this process's libsumo already runs another one (the
    module docstring). The worlds start it once and run every episode in it (``World.reset``); :meth:`start` on
    a running one reloads it."""

    _labels = 0

    def __init__(self, additional_xml: str) -> None:
        self._additional = additional_xml
        self._started = False
        self._api = None  # the libsumo module or a TraCI connection, while started
        self._f = None  # the per-vehicle calls of ``_api``
        self._placed = False  # the ego was placed (moveToXY) since the last step

    @property
    def backend(self) -> str | None:
        """``"libsumo"``, ``"traci"``, or None while not started."""
        if not self._started:
            return None
        return "libsumo" if self._api is libsumo else "traci"

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self, net_file: str, seed: int, dt_s: float, extra_args: Sequence[str] = ()) -> None:
        """(Re)start the simulation on ``net_file`` with SUMO ``--seed seed``."""
        global _running
        # SUMO reads the vTypes only while it loads: the file lives just that long, so nothing is left
        # behind even when the process is killed (over TraCI SUMO loads after answering the load command: the
        # file stays until it has answered the next one)
        tmp = tempfile.mkdtemp(prefix="densesumo_")
        types = os.path.join(tmp, "types.add.xml")
        with open(types, "w") as f:
            f.write(self._additional)
        args = ["-n", net_file, "-a", types, "--seed", str(int(seed)), *base_options(dt_s), *extra_args]
        try:
            if self._started:
                self._api.load(args)
            elif _running is None:
                libsumo.start(["sumo", *args])
                self._api, self._f, _running = libsumo, _libsumo_calls(), self
            else:
                self._start_traci(args)
            self._started = True
            self._placed = False
            self._api.route.add("r_through", ["approach", "exit"])
            self._api.route.add("r_approach", ["approach"])
        except (libsumo.TraCIException, traci.TraCIException, traci.FatalTraCIError, OSError) as exc:
            self._release()
            raise SumoError(f"SUMO failed to start with {args}: {exc}") from exc
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def _start_traci(self, args: list[str]) -> None:
        SumoSim._labels += 1
        label = f"densesumo-{os.getpid()}-{SumoSim._labels}"
        with contextlib.redirect_stdout(io.StringIO()):  # traci prints "Retrying in 1 seconds" while SUMO starts
            traci.start([_sumo_binary(), *args], label=label)
        self._api = traci.getConnection(label)
        self._f = _traci_calls(self._api)

    def _release(self) -> None:
        global _running
        if self._api is not None and self._api is not libsumo:
            try:
                self._api.close()
            except Exception:  # the SUMO subprocess is gone already
                pass
        self._api = self._f = None
        self._started = False
        if _running is self:
            _running = None

    def add_routes(self, names) -> None:
        """The two routes of a road copy other than copy 0 (``densesumo.net.SumoNames``)."""
        self._api.route.add(names.route_through, [names.copy.approach, names.copy.exit])
        self._api.route.add(names.route_approach, [names.copy.approach])

    def close(self) -> None:
        if self._started and self._api is libsumo:
            try:
                if self._placed:
                    # libsumo keeps an ego placed by moveToXY until the next step; closed before it, the next
                    # simulation of this process steps a freed vehicle (a segfault, 5 of 6 seeds measured:
                    # reset a jerk env, close it, reset and step a control="sumo" env)
                    libsumo.simulationStep()
                libsumo.close()
            except Exception:  # already closed by SUMO itself (e.g. at interpreter exit)
                pass
        self._release()

    @property
    def running(self) -> bool:
        return self._started

    # --- vehicles ----------------------------------------------------------------------------
    def add_vehicle(self, vid: str, type_id: str, route: str, lane_id: str, pos_m: float, speed: float,
                    *, max_speed: float, accel: float, decel: float, emergency_decel: float,
                    min_gap: float, tau: float, lc_mode: int, speed_mode: int) -> None:
        """Insert a background vehicle with its front bumper at ``pos_m`` on ``lane_id``, forced."""
        # the SWIG functions themselves (a reset adds every car: libsumo's wrappers would cost a third more)
        self._f.vehicle_add(vid, route, typeID=type_id, departSpeed=f"{speed:.6f}")
        # add + moveTo forces insertion even at gaps SUMO would deem unsafe (dense start, docs/benchmark.md,
        # "Background drivers")
        self._f.vehicle_moveTo(vid, lane_id, pos_m)
        self._f.vehicle_setMaxSpeed(vid, max_speed)
        self._f.vehicle_setAccel(vid, accel)
        self._f.vehicle_setDecel(vid, decel)
        self._f.vehicle_setEmergencyDecel(vid, emergency_decel)
        self._f.vehicle_setMinGap(vid, min_gap)
        self._f.vehicle_setTau(vid, tau)
        self._f.vehicle_setLaneChangeMode(vid, lc_mode)
        self._f.vehicle_setSpeedMode(vid, speed_mode)

    def stop_at_lane_end(self, vid: str, edge: str, lane_index: int, pos_m: float) -> None:
        """Make a vehicle wait at the end of a dead-end lane instead of leaving the network there."""
        self._f.vehicle_setStop(vid, edge, pos=pos_m, laneIndex=lane_index, duration=1e6)

    def add_ego(self, type_id: str, route: str, lane_id: str, pos_m: float, speed: float,
                *, external: bool, vid: str = EGO_ID) -> None:
        """Insert the ego; ``external`` = driven by our bicycle model (speed and lane-change mode 0)."""
        self._api.vehicle.add(vid, route, typeID=type_id, departSpeed=f"{speed:.6f}")
        self._api.vehicle.moveTo(vid, lane_id, pos_m)
        if external:
            # mode 31 would apply SUMO's accel limits to the reported speed (notes §1)
            self._api.vehicle.setSpeedMode(vid, 0)
            self._api.vehicle.setLaneChangeMode(vid, 0)

    def move_ego(self, edge: str, lane_index: int, x_front: float, y_front: float, angle_deg: float,
                 speed: float, vid: str = EGO_ID) -> None:
        """Place the ego's front bumper; the edge/lane hint decides which SUMO lane holds it."""
        self._f.vehicle_moveToXY(vid, edge, lane_index, x_front, y_front, angle_deg, keepRoute=2)
        self._placed = True
        self._f.vehicle_setSpeed(vid, speed)

    def ego_sumo_state(self, vid: str = EGO_ID) -> tuple[float, float, float, float, float]:
        """(x_front, y_front, angle_deg, speed, accel) of a SUMO-driven ego."""
        vehicle = self._api.vehicle
        x, y = vehicle.getPosition(vid)
        return x, y, vehicle.getAngle(vid), vehicle.getSpeed(vid), vehicle.getAcceleration(vid)

    def set_speeds(self, ids: Iterable[str], speeds: Iterable[float]) -> None:
        set_speed = self._f.vehicle_setSpeed
        for vid, s in zip(ids, speeds, strict=True):
            set_speed(vid, s)

    def release_speeds(self, ids: Iterable[str]) -> None:
        set_speed = self._f.vehicle_setSpeed
        for vid in ids:
            set_speed(vid, -1.0)

    def set_max_speeds(self, ids: Iterable[str], speeds: Iterable[float]) -> None:
        set_max = self._f.vehicle_setMaxSpeed
        for vid, s in zip(ids, speeds, strict=True):
            set_max(vid, s)

    def change_lanes(self, ids: Iterable[str], lane_indices: Iterable[int], duration_s: float) -> None:
        change = self._f.vehicle_changeLane
        for vid, k in zip(ids, lane_indices, strict=True):
            change(vid, int(k), duration_s)

    def remove_vehicles(self, ids: Iterable[str]) -> None:
        remove = self._f.vehicle_remove  # the SWIG function: a reset in a shared simulation removes ~60 cars
        for vid in ids:
            remove(vid)

    def rear_vehicle(self, lane_id: str) -> tuple[str, float, float] | None:
        """(id, front-bumper x, speed) of the rear-most vehicle on ``lane_id``, or None."""
        ids = self._f.lane_getLastStepVehicleIDs(lane_id)  # (the SWIG functions: each refill of each lane calls them)
        if not ids:
            return None
        vid = ids[0]
        return vid, self._f.vehicle_getPosition(vid)[0], self._f.vehicle_getSpeed(vid)

    # --- stepping and reading ----------------------------------------------------------------
    def step(self) -> None:
        self._api.simulationStep()
        self._placed = False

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
        get_pos, get_speed, get_angle = self._f.vehicle_getPosition, self._f.vehicle_getSpeed, self._f.vehicle_getAngle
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
        ids = [v for v in self._api.vehicle.getIDList() if v != ego and v.startswith(prefix)]
        pos = np.array([self._api.vehicle.getPosition(v) for v in ids], dtype=np.float64).reshape(-1, 2)
        speed = np.array([self._api.vehicle.getSpeed(v) for v in ids], dtype=np.float64)
        angle = np.array([self._api.vehicle.getAngle(v) for v in ids], dtype=np.float64)
        return ids, pos, speed, angle

    def accelerations(self, ids: Sequence[str]) -> np.ndarray:
        return np.array([self._api.vehicle.getAcceleration(v) for v in ids], dtype=np.float64)

    def arrived(self) -> tuple[str, ...]:
        return self._api.simulation.getArrivedIDList()

    def collisions(self) -> list[tuple[str, str]]:
        return [(c.collider, c.victim) for c in self._api.simulation.getCollisions()]

    def teleports(self) -> int:
        return self._api.simulation.getStartingTeleportNumber()

    def time_s(self) -> float:
        return self._api.simulation.getTime()


def vtypes_xml(model: WorldModel, ego: EgoConfig, sumo_ego: bool = False) -> str:
    """vTypes: one IDM type per δ grid value (SUMO sets δ per type only), the ego types.

    With a SUMO-driven ego (``sumo_ego``) the background drivers' own LC2013 cooperative speed
    adjustment is switched off (``lcCooperativeSpeed=0``): otherwise they would slow down for the
    ego's strategic lane-change wish whatever their p_c, a cooperation channel the bicycle ego never
    gets. (With the bicycle ego nobody has such a wish, so the setting changes nothing there.)
    """
    l, w = model.vehicle_length_m, model.vehicle_width_m
    extra = ' lcCooperativeSpeed="0"' if sumo_ego else ""
    lines = ["<additional>"]
    for k, delta in enumerate(delta_grid(model)):
        lines.append(
            f'  <vType id="bg{k}" carFollowModel="IDM" delta="{delta:.4f}" length="{l}" width="{w}" '
            f'emergencyDecel="{model.emergency_decel_mps2}" speedDev="0" speedFactor="1" '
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
