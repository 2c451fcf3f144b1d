"""Frozen, validated configuration: the scenario (paper Table I), the ego, and the reward.

Defaults equal the paper's main experiment: 3 lanes, N = 60, gap_min 0.5 m, mixed drivers, no
stop-and-go (E1). Every field is checked in ``__post_init__``; a bad value raises ``ValueError`` naming
the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

DriverMode = Literal["cooperative", "mixed", "aggressive"]
DRIVER_MODES: tuple[str, ...] = ("cooperative", "mixed", "aggressive")


def _plain(value: Any) -> Any:
    """numpy scalars (``np.int64(60)``, ``np.float32(0.5)``) as the Python numbers they stand for."""
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, (tuple, list)):
        return tuple(_plain(v) for v in value) if isinstance(value, tuple) else [_plain(v) for v in value]
    return value


def _normalise(cfg: Any) -> None:
    """Replace numpy scalars in a frozen config's fields by Python numbers (before validation)."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        plain = _plain(value)
        if plain is not value:
            object.__setattr__(cfg, f.name, plain)


def _check_number(name: str, value: Any, lo: float, hi: float, *, integer: bool = False) -> None:
    kind = "an integer" if integer else "a number"
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
        raise ValueError(f"{name}={value!r}: must be {kind} in [{lo}, {hi}]")
    if math.isnan(value) or not lo <= value <= hi:
        raise ValueError(f"{name}={value!r}: must be {kind} in [{lo}, {hi}]")


def _check_range(name: str, value: Any, lo: float, hi: float) -> None:
    if not (isinstance(value, (tuple, list)) and len(value) == 2):
        raise ValueError(f"{name}={value!r}: must be a (low, high) pair within [{lo}, {hi}]")
    _check_number(f"{name}[0]", value[0], lo, hi)
    _check_number(f"{name}[1]", value[1], lo, hi)
    if value[0] > value[1]:
        raise ValueError(f"{name}={tuple(value)!r}: low > high (reversed range); allowed within [{lo}, {hi}]")


@dataclass(frozen=True)
class ScenarioConfig:
    """One episode's distribution: paper Table I plus the authors' unstated numbers (docs/benchmark.md, "Scenario",
    "Background drivers").

    Ranges are ``(low, high)`` of a uniform draw, per vehicle unless said otherwise. The fields of
    :class:`WorldModel` (lanes, the vehicle size, dt, IDM δ, the emergency deceleration) are fixed with the env
    that is made with this scenario (:attr:`world_model`); the others may vary per episode.
    """

    lanes: int = 3
    """Lanes on the approach edge, L ∈ {2, 3}; the ego starts in lane 0, which ends."""
    n_vehicles: int = 60
    """N, vehicles at the start including the ego, in [1, 100]."""
    drivers: DriverMode = "mixed"
    """Cooperativeness p_c: cooperative = 1, aggressive = 0, mixed = U[0, 1] per vehicle."""
    stop_and_go: float = 0.0
    """Fraction (probability per vehicle) of stop-and-go drivers: 0 for E1, 0.5 for E2."""
    gap_min_m: float = 0.5
    """Minimum initial bumper-to-bumper gap; each gap ~ U[gap_min, 1.6·(l + gap_min) − l]."""
    v_des_mps: tuple[float, float] = (2.0, 5.0)
    initial_speed_mps: tuple[float, float] = (1.0, 2.0)
    deadend_distance_m: tuple[float, float] = (5.0, 40.0)
    """s_D, from the ego's centre to the centre of the authors' 4 m blocker; the end of lane 0 is the
    blocker's rear, so the free distance ahead of the ego's front bumper is s_D − l (U[1, 36] m)."""
    perception_offset_m: tuple[float, float] = (-0.15, 0.15)
    """λ_p: widens (or narrows) each driver's lateral field of view on each side of its lane."""
    dt_s: float = 0.2
    vehicle_length_m: float = 4.0
    vehicle_width_m: float = 1.8
    # IDM, per vehicle (authors' ranges); δ is quantised to 0.05 (SUMO sets it per vType only).
    idm_delta: tuple[float, float] = (3.5, 4.5)
    idm_time_headway_s: tuple[float, float] = (1.0, 2.0)
    idm_min_gap_m: tuple[float, float] = (1.0, 3.0)
    idm_accel_mps2: tuple[float, float] = (2.5, 3.5)
    idm_decel_mps2: tuple[float, float] = (1.5, 2.5)
    emergency_decel_mps2: float = 9.0
    # stop-and-go (docs/benchmark.md, "Background drivers")
    stop_go_cycle_s: tuple[float, float] = (12.5, 17.5)
    stop_go_stop_s: tuple[float, float] = (7.0, 9.0)
    stop_and_go_phase: Literal["go", "random"] = "go"
    """``go``: every stop-and-go driver starts its cycle in the go phase (authors); ``random``: at a
    random point of its cycle."""
    stop_go_ramp_mps2: float = 1.5
    """Rate limit on the commanded desired speed: a step change makes SUMO brake at emergency decel."""
    # cooperation (docs/benchmark.md, "Background drivers")
    coop_range_m: float = 50.0
    """Drivers whose centre is behind the ego's centre and within this distance consider yielding."""
    background_intrusion: bool = True
    """Drivers also take an intruding background car of an adjacent lane as their leader, by the same
    rule as the ego (authors' leader selection; matters while the initial lateral offsets relax)."""
    # random lane changes between the through lanes (3 lanes only)
    lane_change_rate_per_s: float = 0.022
    """Random lane-change attempts per vehicle and second (authors: p = 0.04 every 9th draw at 5 Hz ≈
    0.022/s); an attempt is carried out only where the authors' changer accepts it (docs/benchmark.md, "Background
    drivers")."""
    lane_change_gap_m: float = 12.0
    """Authors' acceptance gap: the side lane's leader at least this far ahead (rear to rear) and its
    follower this far behind (front to front), i.e. ≈ 8 m bumper gaps for 4 m cars."""
    ego_lane_changes: bool = False
    """Cars of lane 0 (the ego's lane, which ends) may change into lane 1 by the same changer, as the authors'
    could (their lane 0 went on: nothing kept its cars from leaving it)."""
    escape_past_deadend: bool = True
    """A target-lane car wholly past the lane end may change right, by the authors' changer, into the
    lane their blocker left empty beyond it; ours ends, so the car leaves the simulation (docs/benchmark.md,
    "Difficulty fingerprint" and
    README: without it the E2 traffic is harder than the authors')."""
    lateral_kp: float = 3.0
    """Authors' lateral PD of the background cars: a_lat = −kp·(t + bias·U) − kd·v_t, |a_lat| ≤ max."""
    lateral_kd: float = 2.0
    lateral_bias_m: float = 0.2
    """Authors' random bias term (U ~ U[0, 1] per step): it pulls ≈ 0.1 m to the right on average."""
    lateral_accel_max_mps2: float = 1.034
    """3.5·sin(0.3) m/s² (authors)."""
    # episode
    ego_front_slots: int = 11
    """The ego takes one of the front-most this many slots of its own lane (lane 0; authors)."""
    lateral_offset_m: tuple[float, float] = (-0.75, 0.75)
    """Initial lateral offset from the lane centre, the ego and every background car (authors)."""
    heading_rad: tuple[float, float] = (-0.1, 0.1)
    """Initial heading relative to the lane, the ego and every background car (authors)."""
    refill: bool = True
    """Keep the through lanes dense: spawn vehicles at each lane's upstream platoon end (docs/benchmark.md,
    "Scenario")."""
    refill_sees_junction: bool = False
    """With the lane's approach edge empty, the refill also looks for the lane's rear car in the junction and on
    the exit, and spawns a car only where it has room behind it: the fix of a known defect of benchmark version
    3, off there (docs/fidelity.md, "Known defects": a spawn line past the lane end stacks cars in the junction,
    one within a car length of it overlaps the car that has just left the approach; short platoons only)."""
    timeout_s: float = 40.0
    success_hold_s: float = 5.0
    max_episode_s: float = 80.0
    """Hard cap for an ego that entered the target lane but keeps leaving it (reported as timeout)."""
    success_offset_m: float | None = None
    """If set, a success step must also have |lateral offset from the target-lane centre| ≤ this. The
    authors trained with such an alignment rule (0.15 m, 10°) and evaluated without it (the default)."""
    success_heading_rad: float | None = None
    """If set, a success step must also have |heading| ≤ this."""
    end_rule: Literal["paper", "strict"] = "paper"
    """What ends a successful episode (``densesumo.episode``): ``paper`` — the centre in the target lane for
    ``success_hold_s`` (aligned too where ``success_offset_m`` / ``success_heading_rad`` are set: training);
    ``strict`` — aligned and wholly inside the target lane for ``success_hold_s`` (evaluation: every rule is
    then decided from the one run)."""

    def __post_init__(self) -> None:
        _normalise(self)
        _check_number("lanes", self.lanes, 2, 3, integer=True)
        _check_number("n_vehicles", self.n_vehicles, 1, 100, integer=True)
        if self.drivers not in DRIVER_MODES:
            raise ValueError(f"drivers={self.drivers!r}: must be one of {', '.join(DRIVER_MODES)}")
        _check_number("stop_and_go", self.stop_and_go, 0.0, 1.0)
        _check_number("gap_min_m", self.gap_min_m, 0.0, 50.0)
        _check_range("v_des_mps", self.v_des_mps, 0.1, 30.0)
        _check_range("initial_speed_mps", self.initial_speed_mps, 0.0, 30.0)
        _check_range("deadend_distance_m", self.deadend_distance_m, 1.0, 500.0)
        _check_range("perception_offset_m", self.perception_offset_m, -1.5, 1.5)
        _check_number("dt_s", self.dt_s, 0.01, 1.0)
        _check_number("vehicle_length_m", self.vehicle_length_m, 1.0, 20.0)
        _check_number("vehicle_width_m", self.vehicle_width_m, 0.5, 3.0)
        _check_range("idm_delta", self.idm_delta, 1.0, 10.0)
        _check_range("idm_time_headway_s", self.idm_time_headway_s, 0.1, 10.0)
        _check_range("idm_min_gap_m", self.idm_min_gap_m, 0.1, 20.0)
        _check_range("idm_accel_mps2", self.idm_accel_mps2, 0.1, 10.0)
        _check_range("idm_decel_mps2", self.idm_decel_mps2, 0.1, 10.0)
        _check_number("emergency_decel_mps2", self.emergency_decel_mps2, self.idm_decel_mps2[1], 20.0)
        _check_range("stop_go_cycle_s", self.stop_go_cycle_s, 1.0, 600.0)
        _check_range("stop_go_stop_s", self.stop_go_stop_s, 0.0, 600.0)
        if self.stop_go_stop_s[1] >= self.stop_go_cycle_s[0]:
            raise ValueError(
                f"stop_go_stop_s={self.stop_go_stop_s!r}: the stop period must be shorter than the "
                f"cycle {self.stop_go_cycle_s!r}"
            )
        if self.stop_and_go_phase not in ("go", "random"):
            raise ValueError(f"stop_and_go_phase={self.stop_and_go_phase!r}: must be 'go' or 'random'")
        _check_number("stop_go_ramp_mps2", self.stop_go_ramp_mps2, 0.1, 10.0)
        _check_number("coop_range_m", self.coop_range_m, 0.0, 500.0)
        _check_number("lane_change_rate_per_s", self.lane_change_rate_per_s, 0.0, 1.0 / self.dt_s)
        _check_number("lane_change_gap_m", self.lane_change_gap_m, 0.0, 200.0)
        _check_number("lateral_kp", self.lateral_kp, 0.0, 100.0)
        _check_number("lateral_kd", self.lateral_kd, 0.0, 100.0)
        _check_number("lateral_bias_m", self.lateral_bias_m, -1.5, 1.5)
        _check_number("lateral_accel_max_mps2", self.lateral_accel_max_mps2, 0.0, 20.0)
        _check_number("ego_front_slots", self.ego_front_slots, 1, 100, integer=True)
        _check_range("lateral_offset_m", self.lateral_offset_m, -1.5, 1.5)
        _check_range("heading_rad", self.heading_rad, -0.5, 0.5)
        if not isinstance(self.ego_lane_changes, bool):
            raise ValueError(f"ego_lane_changes={self.ego_lane_changes!r}: must be True or False")
        if not isinstance(self.escape_past_deadend, bool):
            raise ValueError(f"escape_past_deadend={self.escape_past_deadend!r}: must be True or False")
        if not isinstance(self.background_intrusion, bool):
            raise ValueError(f"background_intrusion={self.background_intrusion!r}: must be True or False")
        if not isinstance(self.refill, bool):
            raise ValueError(f"refill={self.refill!r}: must be True or False")
        if not isinstance(self.refill_sees_junction, bool):
            raise ValueError(f"refill_sees_junction={self.refill_sees_junction!r}: must be True or False")
        _check_number("timeout_s", self.timeout_s, self.dt_s, 3600.0)
        _check_number("success_hold_s", self.success_hold_s, self.dt_s, 600.0)
        _check_number("max_episode_s", self.max_episode_s, self.timeout_s, 7200.0)
        if self.success_offset_m is not None:
            _check_number("success_offset_m", self.success_offset_m, 0.0, 5.0)
        if self.success_heading_rad is not None:
            _check_number("success_heading_rad", self.success_heading_rad, 0.0, math.pi)
        if self.end_rule not in ("paper", "strict"):
            raise ValueError(f"end_rule={self.end_rule!r}: must be 'paper' or 'strict'")

    # derived, in steps of dt
    @property
    def timeout_steps(self) -> int:
        return round(self.timeout_s / self.dt_s)

    @property
    def success_steps(self) -> int:
        return round(self.success_hold_s / self.dt_s)

    @property
    def max_steps(self) -> int:
        return round(self.max_episode_s / self.dt_s)

    @property
    def gap_range_m(self) -> tuple[float, float]:
        """Bumper-to-bumper initial gap range: centre spacing (l + gap_min)·U[1, 1.6] (authors)."""
        l = self.vehicle_length_m
        return self.gap_min_m, 1.6 * (l + self.gap_min_m) - l

    @property
    def world_model(self) -> WorldModel:
        """The :class:`WorldModel` an env made with this scenario fixes (its fields: :data:`FIXED_FIELDS`)."""
        return WorldModel(**{name: getattr(self, name) for name in FIXED_FIELDS})

    def replace(self, **changes: Any) -> ScenarioConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class WorldModel:
    """What an env fixes when it is made and no episode may change: the road (lanes), the vehicle model every
    layer shares (SUMO's vTypes, the collision circles, the observation's bodies), SUMO's step, and the vTypes'
    IDM δ grid and emergency deceleration. The world, the traffic, the observation and SUMO's vTypes take
    theirs from :attr:`ScenarioConfig.world_model` when they are made and read these values from it only; a
    per-episode scenario (``reset(options={"scenario": ...})``, a curriculum) varies the rest of a
    :class:`ScenarioConfig` and is refused (:func:`check_episode_scenario`) if it differs here."""

    lanes: int
    vehicle_length_m: float
    vehicle_width_m: float
    dt_s: float
    idm_delta: tuple[float, float]
    emergency_decel_mps2: float


FIXED_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(WorldModel))
"""The :class:`ScenarioConfig` fields that make its :class:`WorldModel`."""


def check_episode_scenario(model: WorldModel, episode: ScenarioConfig) -> None:
    """Refuse a per-episode scenario whose world model differs from the env's ``model``."""
    for name in FIXED_FIELDS:
        a, b = getattr(model, name), getattr(episode, name)
        if a != b:
            raise ValueError(f"{name}={b!r}: a per-episode scenario must keep {name} (the env was made with "
                             f"{a!r}); make another env for it")


@dataclass(frozen=True)
class EgoConfig:
    """Kinematic bicycle ego (paper §III-B; authors' limits)."""

    l_front_m: float = 1.5
    l_rear_m: float = 1.5
    jerk_mps3: tuple[float, float] = (-4.0, 2.0)
    steer_rate_radps: tuple[float, float] = (-0.4, 0.4)
    accel_mps2: tuple[float, float] = (-4.0, 3.5)
    steer_rad: tuple[float, float] = (-0.6, 0.6)

    def __post_init__(self) -> None:
        _normalise(self)
        _check_number("l_front_m", self.l_front_m, 0.1, 10.0)
        _check_number("l_rear_m", self.l_rear_m, 0.1, 10.0)
        _check_range("jerk_mps3", self.jerk_mps3, -100.0, 100.0)
        _check_range("steer_rate_radps", self.steer_rate_radps, -10.0, 10.0)
        _check_range("accel_mps2", self.accel_mps2, -20.0, 20.0)
        _check_range("steer_rad", self.steer_rad, -1.5, 1.5)


@dataclass(frozen=True)
class RewardConfig:
    """Reward constants (paper §III-E, values from the authors' code; docs/benchmark.md, "Reward")."""

    form: Literal["potential", "per_step"] = "potential"
    """``potential``: r = Φ_t − Φ_{t−1} − costs (authors); ``per_step``: r = Φ_t − costs (paper's equation)."""
    v_des_mps: float = 5.0
    v_cost: float = 2.5
    t_cost: float = 10.0
    phi_cost: float = 1.0
    end_cost: float = 1.0
    jerk_cost: float = 0.001
    steer_rate_cost: float = 0.01
    stall_penalty: float = 2.0
    stall_on_stop_only: bool = False
    """False (the authors' code, the paper presets): ``stall_penalty`` is charged on every step on which braking would
    take v below 0 without easing (a ≤ the previous a), so a standstill held on the brake costs it each step; True
    (a recipe's option): only on the step a moving ego comes to a stop, so that waiting costs nothing
    (docs/ablation.md, "The creep")."""
    terminal_reward: float = 100.0
    shield_penalty: float = 0.1
    """With the env's ``shield=True`` (training with the shield in the loop): cost of each step on which
    the shield replaced the policy's action, so that the policy does not lean on it."""
    collision_penalty: float = 100.0
    """The terminal reward of a collision is −collision_penalty (the authors: every failure −terminal_reward,
    100); above 100 a crash costs more than a dead end or a timeout (the ``e1-collision-200`` preset)."""
    courtesy_cost: float = 0.0
    """Cost per m/s² by which a driver yielding to the ego brakes harder than its comfortable deceleration
    (its IDM b), each step; 0 (off) in the paper presets."""

    def __post_init__(self) -> None:
        _normalise(self)
        if self.form not in ("potential", "per_step"):
            raise ValueError(f"form={self.form!r}: must be 'potential' or 'per_step'")
        if not isinstance(self.stall_on_stop_only, bool):
            raise ValueError(f"stall_on_stop_only={self.stall_on_stop_only!r}: must be True or False")
        for f in dataclasses.fields(self):
            if f.name not in ("form", "stall_on_stop_only"):
                _check_number(f.name, getattr(self, f.name), 0.0, 1e4)


OCCUPANCY = ("binary", "fraction")
"""The occupancy channel's encodings (:attr:`ObservationConfig.occupancy`): the paper's first."""


@dataclass(frozen=True)
class ObservationConfig:
    """Occupancy grid (paper §III-D): F one-metre cells ahead and behind the ego (docs/benchmark.md, "Observation")."""

    fov_cells: int = 50
    cell_m: float = 1.0
    rel_speed_scale_mps: float = 5.0
    deadend_scale_m: float = 50.0
    speed_scale_mps: float = 10.0
    occupancy: str = "binary"
    """The occupancy channel: ``"binary"`` (the paper's: 1 where a cell's centre lies within a body) or
    ``"fraction"`` (the share of each cell's length that bodies and walls cover, at most 1: a gap shorter than a
    cell shows; a recipe's option, docs/benchmark.md, "Observation")."""

    def __post_init__(self) -> None:
        _normalise(self)
        if self.occupancy not in OCCUPANCY:
            raise ValueError(f"occupancy={self.occupancy!r}: one of {', '.join(map(repr, OCCUPANCY))}")
        _check_number("fov_cells", self.fov_cells, 1, 500, integer=True)
        _check_number("cell_m", self.cell_m, 0.1, 10.0)
        _check_number("rel_speed_scale_mps", self.rel_speed_scale_mps, 0.1, 100.0)
        _check_number("deadend_scale_m", self.deadend_scale_m, 1.0, 1000.0)
        _check_number("speed_scale_mps", self.speed_scale_mps, 0.1, 100.0)


@dataclass(frozen=True)
class SumoConfig:
    """How SUMO is run (docs/benchmark.md, "Background drivers"). No sublane model: it costs 4–10x and does not help
    (SUMO #7496)."""

    net_dir: str = ""
    """Folder with ``merge_<L>lane.net.xml``; empty = the nets shipped in ``sumo_nets/``."""
    extra_args: tuple[str, ...] = field(default_factory=tuple)
    context_radius_m: float = 65.0
    """Vehicles read each step: within this distance of the ego (grid ±50 m, cooperation 50 m)."""

    def __post_init__(self) -> None:
        _normalise(self)
        _check_number("context_radius_m", self.context_radius_m, 10.0, 5000.0)
